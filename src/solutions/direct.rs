//! Direct implicit integration at the requested output times. PLACEHOLDER — issue 3.

use super::SolveError;
use crate::model::{DirectSettings, Sampling};
use crate::system::LinearSystem;
use schemars::JsonSchema;
use serde::Serialize;
use std::ops::ControlFlow;

/// Solver statistics of one direct run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct DirectStats {
    pub method: String,
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps (error-test failures).
    pub rejected_steps: usize,
    /// Newton iterations.
    pub newton_iterations: usize,
    /// Newton convergence failures.
    pub newton_failures: usize,
    /// Factorizations of the Newton matrix (linear-solver setups).
    pub factorizations: usize,
    /// Right-hand-side evaluations.
    pub rhs_evaluations: usize,
    /// Jacobian evaluations.
    pub jacobian_evaluations: usize,
    /// The step limit in force.
    pub max_steps: usize,
}

/// Integrate from y0 = [q(0), q̇(0)] and call `on_sample(k, t_k, y_k)` for every sample
/// of `sampling` in order, as soon as the integrator has passed it. `on_sample` returning
/// `Break` stops the integration with `SolveError::Stopped`.
pub fn integrate(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut dyn FnMut(usize, f64, &[f64]) -> ControlFlow<()>,
) -> Result<DirectStats, SolveError> {
    let _ = (sys, y0, settings, sampling, max_steps, on_sample);
    todo!("issue 3")
}
