//! Direct integration of M q̈ + F q̇ + K q = 0 at the requested output times: the
//! cross-check of the exact modal solution (docs/model.md §7).
//!
//! The problem ("a linear second-order system") and the methods are kept apart:
//! - [`first_order`]: the mass-matrix first-order form y = [q, q̇],
//!   blkdiag(I, M) ẏ = [q̇, −K q − F q̇], as closures over the non-zeros of K, F, M (and,
//!   for a small system, the explicit form ẏ = [q̇, −M⁻¹(K q + F q̇)]);
//! - [`adaptive`]: diffsol's BDF, TR-BDF2 and ESDIRK34 on that form, streaming samples;
//! - [`generalized_alpha`]: Chung-Hulbert generalized-α on the second-order form, fixed step.
//!
//! Adding a backend (e.g. the sparse faer path) touches [`adaptive`] only.

mod adaptive;
mod block_lu;
mod dense_block_lu;
mod first_order;
mod flush;
mod generalized_alpha;
#[cfg(test)]
mod newton_fixture;
mod sparse_equations;

use super::SolveError;
use crate::model::{DirectMethod, DirectSettings, Sampling};
use crate::system::LinearSystem;
use schemars::JsonSchema;
use serde::Serialize;
use std::ops::ControlFlow;

/// The sample callback: `on_sample(k, t_k, y_k)`, `Break` to stop the run.
pub type SampleFn<'a> = dyn FnMut(usize, f64, &[f64]) -> ControlFlow<()> + 'a;

/// Solver statistics of one direct run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct DirectStats {
    pub method: String,
    /// Linear algebra of the Newton / effective-matrix solves: `dense-nalgebra-lu`
    /// (partial pivoting) or `sparse-faer-lu` (large sparse systems).
    pub linear_solver: String,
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
///
/// Sample 0 is y0 itself, handed over before the first step. `max_steps` bounds the number
/// of accepted steps (diffsol's default of 5000 is too few for 10 s at rtol 1e-8); reaching
/// it is `SolveError::StepLimit`. `DirectMethod::None` is a setup error: the pipeline does not
/// integrate at all then.
pub fn integrate(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut SampleFn<'_>,
) -> Result<DirectStats, SolveError> {
    check_inputs(sys, y0, sampling)?;
    // Subnormals are flushed to zero while the method runs (see `flush`): far ahead of a
    // wave most of the state underflows, and subnormal arithmetic is 5-30× slower. Not with
    // a subnormal atol, whose weights would then vanish.
    let _flush = settings.atol.is_normal().then(flush::FlushSubnormals::new);
    match settings.method {
        DirectMethod::Bdf | DirectMethod::TrBdf2 | DirectMethod::Esdirk34 => {
            adaptive::integrate(sys, y0, settings, sampling, max_steps, on_sample)
        }
        DirectMethod::GeneralizedAlpha => {
            generalized_alpha::integrate(sys, y0, settings, sampling, max_steps, on_sample)
        }
        DirectMethod::None => Err(SolveError::Setup(
            "direct method `none` has nothing to integrate".into(),
        )),
    }
}

fn check_inputs(sys: &LinearSystem, y0: &[f64], sampling: &Sampling) -> Result<(), SolveError> {
    let n = sys.dofs();
    if n == 0 {
        return Err(SolveError::Setup("the system has no coordinates".into()));
    }
    let sparse = sys.to_sparse();
    for (name, s) in [("M", &sparse.m), ("F", &sparse.f), ("K", &sparse.k)] {
        if s.n() != n {
            return Err(SolveError::Setup(format!(
                "{name} is {0}×{0}, expected {n}×{n}",
                s.n()
            )));
        }
    }
    for (name, m) in [("M", &sys.m), ("F", &sys.f), ("K", &sys.k)] {
        if !sys.has_dense() {
            break;
        }
        if m.nrows() != n || m.ncols() != n {
            return Err(SolveError::Setup(format!(
                "{name} is {}×{}, expected {n}×{n}",
                m.nrows(),
                m.ncols()
            )));
        }
        if m.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::Setup(format!("{name} is not finite")));
        }
    }
    if y0.len() != 2 * n {
        return Err(SolveError::Setup(format!(
            "the initial state has {} entries, expected {}",
            y0.len(),
            2 * n
        )));
    }
    if y0.iter().any(|v| !v.is_finite()) {
        return Err(SolveError::Setup("the initial state is not finite".into()));
    }
    let interval_ok = sampling.interval_s.is_finite() && sampling.interval_s > 0.0;
    let end_ok = sampling.t_end_s.is_finite() && sampling.t_end_s >= 0.0;
    if !(interval_ok && end_ok) {
        return Err(SolveError::Setup(format!(
            "sampling needs a positive interval and a non-negative end, got interval {} s, end {} s",
            sampling.interval_s, sampling.t_end_s
        )));
    }
    Ok(())
}

/// Hands samples to the caller in order and turns `Break` into `SolveError::Stopped`.
struct SampleSink<'s> {
    on_sample: &'s mut SampleFn<'s>,
    /// Index of the next sample to emit.
    next: usize,
    count: usize,
}

impl SampleSink<'_> {
    fn emit(&mut self, t: f64, y: &[f64]) -> Result<(), SolveError> {
        if y.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::NonFinite { t });
        }
        let k = self.next;
        self.next += 1;
        match (self.on_sample)(k, t, y) {
            ControlFlow::Continue(()) => Ok(()),
            ControlFlow::Break(()) => Err(SolveError::Stopped),
        }
    }

    fn done(&self) -> bool {
        self.next >= self.count
    }
}
