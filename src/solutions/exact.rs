//! Exact solution y(t) = Σ c_j v_j e^{λ_j t}, or e^{A t} y0 when the basis is ill-conditioned.
//! PLACEHOLDER — issue 3.

use super::SolveError;
use crate::analysis::ComplexModes;
use crate::system::LinearSystem;
use schemars::JsonSchema;
use serde::Serialize;

/// How the exact solution is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ExactMethod {
    /// Superposition of complex modes.
    ComplexModes,
    /// Matrix exponential e^{A t} (eigenvector basis ill-conditioned).
    MatrixExponential,
}

/// The exact response of the homogeneous system from y0 = [q(0), q̇(0)].
pub struct ExactSolution {}

impl ExactSolution {
    /// Build the exact solution. Uses the matrix exponential when the eigenvector condition
    /// number exceeds `max_condition`.
    pub fn new(
        sys: &LinearSystem,
        modes: &ComplexModes,
        y0: &[f64],
        max_condition: f64,
    ) -> Result<ExactSolution, SolveError> {
        let _ = (sys, modes, y0, max_condition);
        todo!("issue 3")
    }

    pub fn method(&self) -> ExactMethod {
        todo!("issue 3")
    }

    /// The state [q, q̇] at time t (2n entries) into `out`.
    pub fn state_at(&mut self, t: f64, out: &mut [f64]) {
        let _ = (t, out);
        todo!("issue 3")
    }
}
