//! diffsol's adaptive implicit methods (BDF, TR-BDF2, ESDIRK34) on the first-order
//! mass-matrix form (a small system with an SPD M: the explicit form ẏ = A y, no mass
//! matrix), streaming the samples as the integrator passes them.
//!
//! Backend: dense `NalgebraMat` + `NalgebraLU` (partial pivoting) for small or dense
//! systems, the problem given as closures; `FaerSparseMat` + [`BlockSchurLu`] (faer's sparse
//! LU of the n × n Schur complement M + cF + c²K of the Newton matrix) when the system is
//! large and sparse, the problem given as its matrices ([`SparseLinearOde`]: no pattern
//! probing, nothing of size n × n). diffsol's
//! dense `FaerLU` is deliberately not used: it pivots fully and is ~10× slower per
//! factorization at n = 2000 (docs/model.md §7.6).

use super::block_lu::BlockSchurLu;
use super::dense_block_lu::DenseBlockLu;
use super::first_order::FirstOrderForm;
use super::sparse_equations::SparseLinearOde;
use super::{DirectStats, SampleFn, SampleSink};
use crate::model::{DirectMethod, DirectSettings, Sampling};
use crate::solutions::SolveError;
use crate::system::{LinearSystem, SparseSystem};
use diffsol::error::OdeSolverError;
use diffsol::{
    DiffsolError, FaerSparseMat, FaerVec, NalgebraMat, NalgebraVec, OdeBuilder, OdeEquations,
    OdeSolverMethod, OdeSolverProblem, OdeSolverState, OdeSolverStopReason, Op, Tableau, Vector,
    VectorCommon,
};

/// From this many states on, a sparse enough system goes to the sparse backend: below it a
/// dense LU of the 2n × 2n Newton matrix costs microseconds and wins.
const SPARSE_MIN_STATES: usize = 200;
/// Largest fill of the Newton matrix for which the sparse backend is chosen.
const SPARSE_MAX_DENSITY: f64 = 0.1;

pub(super) fn integrate(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut SampleFn<'_>,
) -> Result<DirectStats, SolveError> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(settings.rtol) && positive(settings.atol)) {
        return Err(SolveError::Setup(format!(
            "rtol and atol must be positive, got {} and {}",
            settings.rtol, settings.atol
        )));
    }
    let sparse = sys.to_sparse();
    let form = FirstOrderForm::new(&sparse);
    let large = form.nstates() >= SPARSE_MIN_STATES && form.newton_density() <= SPARSE_MAX_DENSITY;
    if large || !sys.has_dense() {
        run_sparse(&sparse, &form, y0, settings, sampling, max_steps, on_sample)
    } else if form.has_explicit() {
        run_dense_explicit(&form, y0, settings, sampling, max_steps, on_sample)
    } else {
        run_dense(&form, y0, settings, sampling, max_steps, on_sample)
    }
}

/// The sparse backend on the matrices themselves (see [`SparseLinearOde`]).
fn run_sparse(
    sys: &SparseSystem,
    form: &FirstOrderForm,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut SampleFn<'_>,
) -> Result<DirectStats, SolveError> {
    let eqn = SparseLinearOde::new(sys, form, y0).map_err(SolveError::Setup)?;
    let mut problem = OdeBuilder::<FaerSparseMat<f64>>::new()
        .rtol(settings.rtol)
        .atol([settings.atol])
        .build_from_eqn(eqn)
        .map_err(|e| SolveError::Setup(format!("diffsol problem: {e}")))?;
    problem.ode_options.max_number_timesteps = max_steps;
    problem.ode_options.update_rhs_jacobian_after_steps = usize::MAX;
    // The step-size factor err^(−1/(k+1)) of the textbook controller, SciPy's BDF's, rather
    // than diffsol's damped err^(−0.5/(k+1)): on the 600-DOF chain of
    // `bench/compare_scipy.py` 907 steps instead of 1126 for a global error of 7.1e-6
    // against the exact solution (diffsol's default 2.3e-6, SciPy BDF's own 8.6e-6 in 858
    // steps at the same rtol and atol).
    problem.ode_options.pi_control_integral = 1.0;
    let mut stats = DirectStats {
        method: settings.method.name().to_string(),
        linear_solver: "sparse-faer-lu".to_string(),
        max_steps,
        ..DirectStats::default()
    };
    let setup = |e: DiffsolError| SolveError::Setup(format!("diffsol solver: {e}"));
    let result = match settings.method {
        // The true starting rate, as on the dense backend (see `start_from_true_rate`).
        DirectMethod::Bdf => {
            let mut state = problem.bdf_state::<BlockSchurLu>().map_err(setup)?;
            start_from_true_rate(&mut state, form, y0, settings, 1);
            let solver = problem.bdf_solver::<BlockSchurLu>(state).map_err(setup)?;
            drive(
                solver, &problem, y0, sampling, max_steps, on_sample, &mut stats,
            )
        }
        DirectMethod::TrBdf2 => {
            let tableau = Tableau::<f64>::tr_bdf2();
            let mut state = problem
                .rk_state_and_consistent::<BlockSchurLu>(&tableau)
                .map_err(setup)?;
            start_from_true_rate(&mut state, form, y0, settings, tableau.order());
            let solver = problem
                .tr_bdf2_solver::<BlockSchurLu>(state)
                .map_err(setup)?;
            drive(
                solver, &problem, y0, sampling, max_steps, on_sample, &mut stats,
            )
        }
        DirectMethod::Esdirk34 => {
            let tableau = Tableau::<f64>::esdirk34();
            let mut state = problem
                .rk_state_and_consistent::<BlockSchurLu>(&tableau)
                .map_err(setup)?;
            start_from_true_rate(&mut state, form, y0, settings, tableau.order());
            let solver = problem
                .esdirk34_solver::<BlockSchurLu>(state)
                .map_err(setup)?;
            drive(
                solver, &problem, y0, sampling, max_steps, on_sample, &mut stats,
            )
        }
        other => Err(SolveError::Setup(format!(
            "`{}` is not an adaptive diffsol method",
            other.name()
        ))),
    };
    result.map(|()| stats)
}

/// Build the problem on one backend and run the chosen method. A macro rather than a
/// generic function: diffsol's method constructors carry backend-specific bounds that do
/// not abstract cleanly over `M: Matrix`.
macro_rules! backend_runner {
    // The mass-matrix form.
    ($name:ident, $mat:ty, $ls:ty, $label:literal) => {
        backend_runner!($name, $mat, $ls, $label, |form, builder| builder
            .rhs_implicit(
                |x, _p, _t, y| form.apply(x, y),
                |_x, _p, _t, v, y| form.apply(v, y),
            )
            .mass(|v, _p, _t, beta, y| form.mass_gemv(v, beta, y)));
    };
    // The form `$rhs` gives the builder.
    ($name:ident, $mat:ty, $ls:ty, $label:literal, |$form:ident, $b:ident| $rhs:expr) => {
        fn $name(
            $form: &FirstOrderForm,
            y0: &[f64],
            settings: &DirectSettings,
            sampling: &Sampling,
            max_steps: usize,
            on_sample: &mut SampleFn<'_>,
        ) -> Result<DirectStats, SolveError> {
            let form = $form;
            let nstates = form.nstates();
            let $b = OdeBuilder::<$mat>::new()
                .rtol(settings.rtol)
                .atol([settings.atol]);
            let mut problem = $rhs
                .init(|_p, _t, y| y.copy_from_slice(y0), nstates)
                .build()
                .map_err(|e| SolveError::Setup(format!("diffsol problem: {e}")))?;
            problem.ode_options.max_number_timesteps = max_steps;
            // The Jacobian is constant: evaluate it once. (BDF still refactorizes the Newton matrix
            // when its step size changes; that is the `factorizations` count.)
            problem.ode_options.update_rhs_jacobian_after_steps = usize::MAX;

            let mut stats = DirectStats {
                method: settings.method.name().to_string(),
                linear_solver: $label.to_string(),
                max_steps,
                ..DirectStats::default()
            };
            let setup = |e: DiffsolError| SolveError::Setup(format!("diffsol solver: {e}"));
            let result = match settings.method {
                // Every method starts from the true rate ẏ = blkdiag(I, M)⁻¹ f(y0), not
                // f(y0) (see `FirstOrderForm::initial_rate`), with its first step sized on it.
                DirectMethod::Bdf => {
                    let mut state = problem.bdf_state::<$ls>().map_err(setup)?;
                    start_from_true_rate(&mut state, form, y0, settings, 1);
                    let solver = problem.bdf_solver::<$ls>(state).map_err(setup)?;
                    drive(
                        solver, &problem, y0, sampling, max_steps, on_sample, &mut stats,
                    )
                }
                DirectMethod::TrBdf2 | DirectMethod::Esdirk34 => {
                    let tableau = if settings.method == DirectMethod::TrBdf2 {
                        Tableau::<f64>::tr_bdf2()
                    } else {
                        Tableau::<f64>::esdirk34()
                    };
                    let mut state = problem
                        .rk_state_and_consistent::<$ls>(&tableau)
                        .map_err(setup)?;
                    start_from_true_rate(&mut state, form, y0, settings, tableau.order());
                    let solver = problem
                        .sdirk_solver::<$ls, _>(state, tableau)
                        .map_err(setup)?;
                    drive(
                        solver, &problem, y0, sampling, max_steps, on_sample, &mut stats,
                    )
                }
                other => Err(SolveError::Setup(format!(
                    "`{}` is not an adaptive diffsol method",
                    other.name()
                ))),
            };
            result.map(|()| stats)
        }
    };
}

backend_runner!(
    run_dense,
    NalgebraMat<f64>,
    DenseBlockLu,
    "dense-nalgebra-lu"
);

// The explicit form ẏ = A y of a small system: no mass matrix (see `first_order`).
backend_runner!(
    run_dense_explicit,
    NalgebraMat<f64>,
    DenseBlockLu,
    "dense-nalgebra-lu",
    |form, builder| builder.rhs_implicit(
        |x, _p, _t, y| form.apply_explicit(x, y),
        |_x, _p, _t, v, y| form.apply_explicit(v, y),
    )
);

/// diffsol starts a mass-matrix problem from f(y0) as if it were ẏ; replace it by the true
/// rate and the first step sized on it (a heavy M otherwise drives the first step to zero).
fn start_from_true_rate<V, S>(
    state: &mut S,
    form: &FirstOrderForm,
    y0: &[f64],
    settings: &DirectSettings,
    order: usize,
) where
    V: Vector<T = f64>,
    S: OdeSolverState<V>,
{
    let s = state.as_mut();
    let rate = form.initial_rate(y0);
    s.dy.copy_from(&V::from_slice(&rate, s.dy.context().clone()));
    *s.h = form.initial_step(y0, &rate, settings.rtol, settings.atol, order);
}

/// A state's values in place (diffsol's `Vector` only copies them out, which per step and
/// per sample was an allocation each). The states here are never batched: one column.
pub(super) trait Values: Vector<T = f64> {
    fn values(&self) -> &[f64];
}

impl Values for NalgebraVec<f64> {
    fn values(&self) -> &[f64] {
        self.inner().as_slice()
    }
}

impl Values for FaerVec<f64> {
    fn values(&self) -> &[f64] {
        self.inner().col_as_slice(0)
    }
}

/// Step the solver to the last sample, emitting every sample it passes (interpolated by the
/// method's own dense output), and collect the statistics (also on failure, for the log).
fn drive<'a, Eqn, S>(
    mut solver: S,
    problem: &'a OdeSolverProblem<Eqn>,
    y0: &[f64],
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut SampleFn<'_>,
    stats: &mut DirectStats,
) -> Result<(), SolveError>
where
    Eqn: OdeEquations<T = f64> + 'a,
    Eqn::V: Values,
    S: OdeSolverMethod<'a, Eqn>,
{
    let count = sampling.count();
    let mut sink = SampleSink {
        on_sample,
        next: 0,
        count,
    };
    sink.emit(0.0, y0)?;
    let t_end = sampling.time(count - 1);
    let outcome = if sink.done() {
        Ok(())
    } else {
        solver
            .set_stop_time(t_end)
            .map_err(|e| SolveError::Setup(format!("stop time {t_end} s: {e}")))?;
        step_loop(&mut solver, sampling, max_steps, &mut sink)
    };

    let s = solver.get_statistics();
    stats.steps = s.number_of_steps;
    stats.rejected_steps = s.number_of_error_test_failures;
    stats.newton_iterations = s.number_of_nonlinear_solver_iterations;
    stats.newton_failures = s.number_of_nonlinear_solver_fails;
    stats.factorizations = s.number_of_linear_solver_setups;
    let rhs = problem.eqn.rhs().statistics();
    stats.rhs_evaluations = rhs.number_of_calls;
    stats.jacobian_evaluations = rhs.number_of_matrix_evals;
    outcome
}

fn step_loop<'a, Eqn, S>(
    solver: &mut S,
    sampling: &Sampling,
    max_steps: usize,
    sink: &mut SampleSink<'_>,
) -> Result<(), SolveError>
where
    Eqn: OdeEquations<T = f64> + 'a,
    Eqn::V: Values,
    S: OdeSolverMethod<'a, Eqn>,
{
    // The interpolated sample, written in place.
    let mut at_sample = solver.state().y.clone();
    loop {
        let reason = solver.step().map_err(|e| {
            let t = solver.state().t;
            match e {
                DiffsolError::OdeSolverError(OdeSolverError::TooManyTimesteps { time, .. }) => {
                    SolveError::StepLimit {
                        limit: max_steps,
                        t: time,
                    }
                }
                _ if !all_finite(solver.state().y.values()) => SolveError::NonFinite { t },
                other => SolveError::Integrator {
                    t,
                    message: other.to_string(),
                },
            }
        })?;
        let state = solver.state();
        let t_now = state.t;
        if !all_finite(state.y.values()) {
            return Err(SolveError::NonFinite { t: t_now });
        }
        let reached_end = matches!(reason, OdeSolverStopReason::TstopReached);
        while !sink.done() {
            let t_k = sampling.time(sink.next);
            if t_k > t_now && !reached_end {
                break;
            }
            if t_k >= t_now {
                sink.emit(t_k, solver.state().y.values())?;
            } else {
                solver
                    .interpolate_inplace(t_k, &mut at_sample)
                    .map_err(|e| SolveError::Integrator {
                        t: t_k,
                        message: format!("interpolation: {e}"),
                    })?;
                sink.emit(t_k, at_sample.values())?;
            }
        }
        if sink.done() {
            return Ok(());
        }
        if reached_end {
            // Only reachable if the sample grid and the stop time disagree.
            return Err(SolveError::Integrator {
                t: t_now,
                message: "stopped before the last sample".into(),
            });
        }
    }
}

fn all_finite(y: &[f64]) -> bool {
    y.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use std::ops::ControlFlow;

    /// A heavy, stiff, coupled 3-DOF system with non-proportional damping.
    fn system() -> LinearSystem {
        LinearSystem {
            sparse: None,
            coordinates: vec!["a".into(), "b".into(), "c".into()],
            m: DMatrix::from_row_slice(3, 3, &[200.0, 30.0, 0.0, 30.0, 50.0, 5.0, 0.0, 5.0, 1.0]),
            f: DMatrix::from_row_slice(
                3,
                3,
                &[900.0, -100.0, 0.0, -100.0, 200.0, 0.0, 0.0, 0.0, 3.0],
            ),
            k: DMatrix::from_row_slice(3, 3, &[4e6, -1e6, 0.0, -1e6, 2e6, -1e5, 0.0, -1e5, 1e5]),
        }
    }

    /// The explicit form (no mass matrix) and the mass-matrix form are the same problem: every
    /// method's samples agree within what the tolerances allow (BDF's to 3e-7 of the peak,
    /// TR-BDF2's, of order 2, to 7e-6).
    #[test]
    fn the_explicit_and_the_mass_matrix_forms_agree() {
        let sys = system();
        let form = FirstOrderForm::new(&sys.to_sparse());
        assert!(form.has_explicit());
        let y0 = [0.01, -0.02, 0.005, 0.0, 0.1, 0.0];
        let sampling = Sampling {
            t_end_s: 0.5,
            interval_s: 0.01,
        };
        for method in [
            DirectMethod::Bdf,
            DirectMethod::TrBdf2,
            DirectMethod::Esdirk34,
        ] {
            let settings = DirectSettings {
                method,
                rtol: 1e-8,
                atol: 1e-11,
                ..DirectSettings::default()
            };
            let run = |explicit: bool| {
                let mut samples: Vec<Vec<f64>> = Vec::new();
                let mut on = |_k: usize, _t: f64, y: &[f64]| {
                    samples.push(y.to_vec());
                    ControlFlow::Continue(())
                };
                let stats = if explicit {
                    run_dense_explicit(&form, &y0, &settings, &sampling, 1_000_000, &mut on)
                } else {
                    run_dense(&form, &y0, &settings, &sampling, 1_000_000, &mut on)
                }
                .unwrap_or_else(|e| panic!("{method:?}, explicit {explicit}: {e}"));
                assert!(stats.steps > 0);
                samples
            };
            let (explicit, mass) = (run(true), run(false));
            assert_eq!(explicit.len(), sampling.count());
            assert_eq!(explicit.len(), mass.len());
            let peak = y0[..3].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let worst = explicit
                .iter()
                .zip(&mass)
                .flat_map(|(a, b)| a[..3].iter().zip(&b[..3]).map(|(a, b)| (a - b).abs()))
                .fold(0.0f64, f64::max);
            // The global difference of two runs at rtol (docs/model.md §7.4): 10²-10³ × rtol.
            assert!(
                worst <= 1e3 * settings.rtol * peak,
                "{method:?}: {worst:e} of {peak}"
            );
        }
    }
}
