//! Integration of the nonlinear excavator (docs/model.md §10) by diffsol's BDF, with exact
//! Jacobians: diffsol assembles the dense Jacobian column by column from Jacobian-vector
//! products, and each product is one evaluation of the right-hand side in dual numbers.
//!
//! The contact, cavitation, relief and end-stop laws are continuous in the state (their
//! derivatives jump where a contact opens or a valve cracks), so the integrator needs no
//! event to stay correct: its error control shortens the step across each kink. What that
//! costs in accuracy is measured on every run by integrating a second time at 100 × tighter
//! tolerances (`summary.nonlinear.crosscheck`).
//!
//! The integration is driven sample by sample ([`Advance::advance_to`]), so that the
//! pipeline can interleave it with the linear solutions and stream in constant memory.

use super::SolveError;
use crate::assembly::nonlinear::{NonlinearModel, NQ, NSTATES};
use diffsol::error::OdeSolverError;
use diffsol::{
    DiffsolError, NalgebraLU, NalgebraMat, OdeBuilder, OdeEquations, OdeSolverMethod,
    OdeSolverStopReason, Op, Vector,
};
use num_dual::Dual64;
use schemars::JsonSchema;
use serde::Serialize;
use std::cell::Cell;
use std::time::Instant;

/// Tolerances of one integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerances {
    pub rtol: f64,
    pub atol: f64,
}

impl Tolerances {
    /// The cross-check's: 100 × tighter.
    pub fn tighter(self) -> Tolerances {
        Tolerances {
            rtol: self.rtol / 100.0,
            atol: self.atol / 100.0,
        }
    }
}

/// Solver statistics and where the time went.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct NonlinearSolverStats {
    pub method: String,
    pub rtol: f64,
    pub atol: f64,
    pub steps: usize,
    pub rejected_steps: usize,
    pub newton_iterations: usize,
    pub newton_failures: usize,
    /// Factorizations of the Newton matrix.
    pub factorizations: usize,
    pub rhs_evaluations: usize,
    /// Jacobian evaluations (each is 20 Jacobian-vector products in dual numbers).
    pub jacobian_evaluations: usize,
    /// Seconds in right-hand-side evaluations.
    pub rhs_s: f64,
    /// Seconds in Jacobian-vector products (the exact Jacobians).
    pub jacobian_s: f64,
    /// Seconds in the integrator itself: Newton iterations, factorizations and solves of
    /// the 20 × 20 Newton matrix, error control, interpolation.
    pub integrator_s: f64,
}

/// A nonlinear integration that can be advanced to the next output time.
pub trait Advance {
    /// Integrate up to `t` (not before the previous call's), calling `on_step(t_i, y_i)` for
    /// every accepted internal step on the way, and return the state at `t`; `None` once
    /// the integration has ended early (the machine lies over:
    /// [`NonlinearModel::lies_over`]).
    fn advance_to(
        &mut self,
        t: f64,
        on_step: &mut dyn FnMut(f64, &[f64]),
    ) -> Result<Option<Vec<f64>>, SolveError>;

    /// The time the integration ended early, if it did.
    fn ended_at(&self) -> Option<f64>;

    /// Statistics so far.
    fn stats(&self) -> NonlinearSolverStats;
}

/// Build the problem for `model` from `y0` (the state layout of
/// [`crate::assembly::nonlinear`]) and hand a stepper to `f`.
pub fn with_stepper<R>(
    model: &NonlinearModel,
    y0: &[f64],
    tol: Tolerances,
    t_end: f64,
    max_steps: usize,
    f: impl FnOnce(&mut dyn Advance) -> R,
) -> Result<R, SolveError> {
    let rhs_s = Cell::new(0.0);
    let jac_s = Cell::new(0.0);
    let mut problem = OdeBuilder::<NalgebraMat<f64>>::new()
        .rtol(tol.rtol)
        .atol([tol.atol])
        .rhs_implicit(
            |x, _p, _t, y| {
                let clock = Instant::now();
                if model.rhs(x, y).is_none() {
                    y.iter_mut().for_each(|v| *v = f64::NAN);
                }
                rhs_s.set(rhs_s.get() + clock.elapsed().as_secs_f64());
            },
            |x, _p, _t, v, y| {
                let clock = Instant::now();
                let xd: Vec<Dual64> = x.iter().zip(v).map(|(a, b)| Dual64::new(*a, *b)).collect();
                let mut out = [Dual64::from(0.0); NSTATES];
                if model.rhs(&xd, &mut out).is_some() {
                    for (yi, o) in y.iter_mut().zip(out) {
                        *yi = o.eps;
                    }
                } else {
                    y.iter_mut().for_each(|v| *v = f64::NAN);
                }
                jac_s.set(jac_s.get() + clock.elapsed().as_secs_f64());
            },
        )
        .init(|_p, _t, y| y.copy_from_slice(y0), NSTATES)
        .build()
        .map_err(|e| SolveError::Setup(format!("diffsol problem: {e}")))?;
    problem.ode_options.max_number_timesteps = max_steps;
    let solver = problem
        .bdf::<NalgebraLU<f64>>()
        .map_err(|e| SolveError::Setup(format!("diffsol solver: {e}")))?;
    let mut stepper = Stepper {
        solver,
        model,
        problem: &problem,
        tol,
        t_end,
        max_steps,
        started: None,
        ended: None,
        reached_end: false,
        clock: Instant::now(),
        busy_s: 0.0,
        rhs_s: &rhs_s,
        jac_s: &jac_s,
    };
    stepper
        .solver
        .set_stop_time(t_end)
        .map_err(|e| SolveError::Setup(format!("stop time {t_end} s: {e}")))?;
    Ok(f(&mut stepper))
}

struct Stepper<'a, Eqn, S>
where
    Eqn: OdeEquations<T = f64>,
{
    solver: S,
    model: &'a NonlinearModel,
    problem: &'a diffsol::OdeSolverProblem<Eqn>,
    tol: Tolerances,
    t_end: f64,
    max_steps: usize,
    started: Option<()>,
    ended: Option<f64>,
    reached_end: bool,
    clock: Instant,
    busy_s: f64,
    rhs_s: &'a Cell<f64>,
    jac_s: &'a Cell<f64>,
}

impl<'a, Eqn, S> Stepper<'a, Eqn, S>
where
    Eqn: OdeEquations<T = f64, V = diffsol::NalgebraVec<f64>> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    fn step(&mut self) -> Result<(), SolveError> {
        let reason = self.solver.step().map_err(|e| {
            let t = self.solver.state().t;
            match e {
                DiffsolError::OdeSolverError(OdeSolverError::TooManyTimesteps { time, .. }) => {
                    SolveError::StepLimit {
                        limit: self.max_steps,
                        t: time,
                    }
                }
                other => SolveError::Integrator {
                    t,
                    message: format!("nonlinear model: {other}"),
                },
            }
        })?;
        if matches!(reason, OdeSolverStopReason::TstopReached) {
            self.reached_end = true;
        }
        let state = self.solver.state();
        if state.y.clone_as_vec().iter().any(|v| !v.is_finite()) {
            return Err(SolveError::NonFinite { t: state.t });
        }
        Ok(())
    }
}

impl<'a, Eqn, S> Advance for Stepper<'a, Eqn, S>
where
    Eqn: OdeEquations<T = f64, V = diffsol::NalgebraVec<f64>> + 'a,
    S: OdeSolverMethod<'a, Eqn>,
{
    fn advance_to(
        &mut self,
        t: f64,
        on_step: &mut dyn FnMut(f64, &[f64]),
    ) -> Result<Option<Vec<f64>>, SolveError> {
        if self.started.is_none() {
            self.started = Some(());
            self.clock = Instant::now();
            let y0 = self.solver.state().y.clone_as_vec();
            on_step(self.solver.state().t, &y0);
        }
        let clock = Instant::now();
        let t = t.min(self.t_end);
        let out = loop {
            if let Some(end) = self.ended {
                if t > end {
                    break None;
                }
            }
            let now = self.solver.state().t;
            if t <= now || self.reached_end {
                let y = if t >= now {
                    self.solver.state().y.clone_as_vec()
                } else {
                    self.solver
                        .interpolate(t)
                        .map_err(|e| SolveError::Integrator {
                            t,
                            message: format!("interpolation: {e}"),
                        })?
                        .clone_as_vec()
                };
                break Some(y);
            }
            if self.ended.is_some() {
                break None;
            }
            self.step()?;
            let state = self.solver.state();
            let y = state.y.clone_as_vec();
            on_step(state.t, &y);
            if self.model.lies_over(&y) {
                self.ended = Some(state.t);
            }
        };
        self.busy_s += clock.elapsed().as_secs_f64();
        Ok(out)
    }

    fn ended_at(&self) -> Option<f64> {
        self.ended
    }

    fn stats(&self) -> NonlinearSolverStats {
        let s = self.solver.get_statistics();
        let rhs = self.problem.eqn.rhs().statistics();
        let (rhs_s, jacobian_s) = (self.rhs_s.get(), self.jac_s.get());
        NonlinearSolverStats {
            method: "bdf".into(),
            rtol: self.tol.rtol,
            atol: self.tol.atol,
            steps: s.number_of_steps,
            rejected_steps: s.number_of_error_test_failures,
            newton_iterations: s.number_of_nonlinear_solver_iterations,
            newton_failures: s.number_of_nonlinear_solver_fails,
            factorizations: s.number_of_linear_solver_setups,
            rhs_evaluations: rhs.number_of_calls,
            jacobian_evaluations: rhs.number_of_matrix_evals,
            rhs_s,
            jacobian_s,
            integrator_s: (self.busy_s - rhs_s - jacobian_s).max(0.0),
        }
    }
}

/// Integrate to `t_end` without samples, calling `on_step` at every accepted step; stops
/// early when `on_step` returns true (a probe of the critical study that has its answer).
pub fn integrate_until(
    model: &NonlinearModel,
    y0: &[f64],
    tol: Tolerances,
    t_end: f64,
    max_steps: usize,
    on_step: &mut dyn FnMut(f64, &[f64]) -> bool,
) -> Result<NonlinearSolverStats, SolveError> {
    with_stepper(model, y0, tol, t_end, max_steps, |s| {
        let done = Cell::new(false);
        let mut wrapped = |t: f64, y: &[f64]| {
            if !done.get() {
                done.set(on_step(t, y));
            }
        };
        // Advance in slices so that a probe with its answer stops at the next slice.
        let slices = 200;
        for k in 1..=slices {
            let t = t_end * k as f64 / slices as f64;
            match s.advance_to(t, &mut wrapped)? {
                Some(_) if !done.get() => {}
                _ => break,
            }
        }
        Ok(s.stats())
    })?
}

/// The in-plane part of the number of states, for callers that map coordinates.
pub const PLANAR_STATES: usize = NQ;
