//! Generalized-α (Chung & Hulbert 1993) on the second-order form M a + F v + K q = 0, with
//! a fixed step and the user's spectral radius at infinite frequency ρ∞:
//!
//!   α_m = (2ρ∞ − 1)/(ρ∞ + 1),  α_f = ρ∞/(ρ∞ + 1),
//!   γ = ½ − α_m + α_f,  β = ¼ (1 − α_m + α_f)²,
//!
//! balance at the intermediate points  M a_{n+1−α_m} + F v_{n+1−α_f} + K q_{n+1−α_f} = 0
//! (x_{n+1−α} = (1−α) x_{n+1} + α x_n) with the Newmark updates
//!
//!   q_{n+1} = q_n + h v_n + h² [(½ − β) a_n + β a_{n+1}],
//!   v_{n+1} = v_n + h [(1 − γ) a_n + γ a_{n+1}].
//!
//! Second-order accurate, unconditionally stable, with high-frequency dissipation set by
//! ρ∞ (ρ∞ = 1 is the trapezoidal rule: no dissipation, energy conserved exactly for
//! F = 0). The system is linear, so each step is one solve with the constant effective
//! matrix S = (1−α_m) M + (1−α_f) γ h F + (1−α_f) β h² K, factorized once (one step size:
//! one factorization), densely for small systems and by faer's sparse LU for large ones
//! (memory O(nnz of the factors), no n × n array).

use super::{DirectStats, SampleFn, SampleSink};
use crate::model::{DirectSettings, Sampling};
use crate::solutions::SolveError;
use crate::sparse::SparseMatrix;
use crate::system::{LinearSystem, SparseSystem};
use faer::linalg::solvers::Solve;
use nalgebra::{DMatrix, DVector};

/// How far interval / h may be from a whole number (relative) for the outputs to coincide
/// with steps.
const WHOLE_STEPS_REL: f64 = 1e-9;

pub(super) fn integrate(
    sys: &LinearSystem,
    y0: &[f64],
    settings: &DirectSettings,
    sampling: &Sampling,
    max_steps: usize,
    on_sample: &mut SampleFn<'_>,
) -> Result<DirectStats, SolveError> {
    let rho = settings.rho_inf;
    if !(0.0..=1.0).contains(&rho) {
        return Err(SolveError::Setup(format!(
            "rho_inf must lie in [0, 1], got {rho}"
        )));
    }
    let h = settings.step_s.unwrap_or(sampling.interval_s / 10.0);
    if !(h.is_finite() && h > 0.0) {
        return Err(SolveError::Setup(format!(
            "the step must be positive, got {h} s"
        )));
    }
    let ratio = sampling.interval_s / h;
    let steps_per_sample = ratio.round();
    if steps_per_sample < 1.0 || (ratio - steps_per_sample).abs() > WHOLE_STEPS_REL * ratio {
        return Err(SolveError::Setup(format!(
            "the sample interval {} s is not a whole multiple of the step {h} s",
            sampling.interval_s
        )));
    }
    let steps_per_sample = steps_per_sample as usize;
    // The step that makes the samples fall exactly on steps.
    let h = sampling.interval_s / steps_per_sample as f64;

    let n = sys.dofs();
    let alpha_m = (2.0 * rho - 1.0) / (rho + 1.0);
    let alpha_f = rho / (rho + 1.0);
    let gamma = 0.5 - alpha_m + alpha_f;
    let beta = 0.25 * (1.0 - alpha_m + alpha_f).powi(2);
    let c_m = 1.0 - alpha_m;
    let c_f = (1.0 - alpha_f) * gamma * h;
    let c_k = (1.0 - alpha_f) * beta * h * h;
    let ops = if n >= SPARSE_MIN_DOFS || !sys.has_dense() {
        Operators::sparse(&sys.to_sparse(), c_m, c_f, c_k)?
    } else {
        Operators::dense(sys, c_m, c_f, c_k)?
    };

    let mut q = y0[..n].to_vec();
    let mut v = y0[n..].to_vec();
    // a(0) from M a = −F v − K q.
    let mut a = ops.solve_m(&axpy2(
        -1.0,
        &ops.mul(Which::F, &v),
        -1.0,
        &ops.mul(Which::K, &q),
    ))?;

    let mut stats = DirectStats {
        method: settings.method.name().to_string(),
        linear_solver: ops.label().to_string(),
        factorizations: 1,
        jacobian_evaluations: 1,
        max_steps,
        ..DirectStats::default()
    };
    let count = sampling.count();
    let mut sink = SampleSink {
        on_sample,
        next: 0,
        count,
    };
    let mut y = y0.to_vec();
    sink.emit(0.0, &y)?;

    let mut steps = 0usize;
    let (mut q_pred, mut v_pred) = (vec![0.0; n], vec![0.0; n]);
    let (mut xf, mut xk) = (vec![0.0; n], vec![0.0; n]);
    while !sink.done() {
        for _ in 0..steps_per_sample {
            if steps >= max_steps {
                return Err(SolveError::StepLimit {
                    limit: max_steps,
                    t: steps as f64 * h,
                });
            }
            // Predictors: the parts of q_{n+1}, v_{n+1} known before a_{n+1}.
            for i in 0..n {
                q_pred[i] = q[i] + h * v[i] + (0.5 - beta) * h * h * a[i];
                v_pred[i] = v[i] + (1.0 - gamma) * h * a[i];
                xf[i] = (1.0 - alpha_f) * v_pred[i] + alpha_f * v[i];
                xk[i] = (1.0 - alpha_f) * q_pred[i] + alpha_f * q[i];
            }
            let ma = ops.mul(Which::M, &a);
            let fv = ops.mul(Which::F, &xf);
            let kq = ops.mul(Which::K, &xk);
            let rhs: Vec<f64> = (0..n).map(|i| -(alpha_m * ma[i] + fv[i] + kq[i])).collect();
            let a_next = ops.solve_s(&rhs).map_err(|_| SolveError::Integrator {
                t: steps as f64 * h,
                message: "singular effective matrix".into(),
            })?;
            for i in 0..n {
                q[i] = q_pred[i] + beta * h * h * a_next[i];
                v[i] = v_pred[i] + gamma * h * a_next[i];
            }
            a = a_next;
            steps += 1;
            stats.steps = steps;
            stats.rhs_evaluations = steps;
        }
        y[..n].copy_from_slice(&q);
        y[n..].copy_from_slice(&v);
        let t = sampling.time(sink.next);
        sink.emit(t, &y)?;
    }
    Ok(stats)
}

/// From this many DOFs on (or for a system held sparse only) the effective matrix is
/// factorized sparse (faer); below, densely (nalgebra, partial pivoting).
const SPARSE_MIN_DOFS: usize = 100;

#[derive(Clone, Copy)]
enum Which {
    M,
    F,
    K,
}

/// α x + β y.
fn axpy2(alpha: f64, x: &[f64], beta: f64, y: &[f64]) -> Vec<f64> {
    x.iter().zip(y).map(|(a, b)| alpha * a + beta * b).collect()
}

/// Products with M, F, K and the two solves (M for a(0), S each step), dense or sparse.
enum Operators {
    Dense {
        m: DMatrix<f64>,
        f: DMatrix<f64>,
        k: DMatrix<f64>,
        chol: nalgebra::Cholesky<f64, nalgebra::Dyn>,
        lu: nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>,
    },
    Sparse {
        sys: Box<SparseSystem>,
        chol: faer::sparse::linalg::solvers::Llt<usize, f64>,
        lu: faer::sparse::linalg::solvers::Lu<usize, f64>,
    },
}

impl Operators {
    fn dense(sys: &LinearSystem, c_m: f64, c_f: f64, c_k: f64) -> Result<Operators, SolveError> {
        let chol = nalgebra::Cholesky::new(sys.m.clone())
            .ok_or_else(|| SolveError::Setup("M is not positive definite".into()))?;
        let s = &sys.m * c_m + &sys.f * c_f + &sys.k * c_k;
        let lu = s.lu();
        if !lu.is_invertible() {
            return Err(SolveError::Setup(
                "the generalized-α effective matrix is singular".into(),
            ));
        }
        Ok(Operators::Dense {
            m: sys.m.clone(),
            f: sys.f.clone(),
            k: sys.k.clone(),
            chol,
            lu,
        })
    }

    /// One sparse LU of S = c_m M + c_f F + c_k K for the whole run (one step size).
    fn sparse(sys: &SparseSystem, c_m: f64, c_f: f64, c_k: f64) -> Result<Operators, SolveError> {
        let chol = sys
            .m
            .as_faer()
            .sp_cholesky(faer::Side::Lower)
            .map_err(|_| SolveError::Setup("M is not positive definite".into()))?;
        let mf = SparseMatrix::combine(c_m, &sys.m, c_f, &sys.f);
        let s = SparseMatrix::combine(1.0, &mf, c_k, &sys.k);
        let lu = s.as_faer().sp_lu().map_err(|_| {
            SolveError::Setup("the generalized-α effective matrix is singular".into())
        })?;
        Ok(Operators::Sparse {
            sys: Box::new(sys.clone()),
            chol,
            lu,
        })
    }

    fn label(&self) -> &'static str {
        match self {
            Operators::Dense { .. } => "dense-nalgebra-lu",
            Operators::Sparse { .. } => "sparse-faer-lu",
        }
    }

    fn mul(&self, which: Which, x: &[f64]) -> Vec<f64> {
        match self {
            Operators::Dense { m, f, k, .. } => {
                let a = match which {
                    Which::M => m,
                    Which::F => f,
                    Which::K => k,
                };
                (a * DVector::from_column_slice(x)).as_slice().to_vec()
            }
            Operators::Sparse { sys, .. } => match which {
                Which::M => sys.m.times(x),
                Which::F => sys.f.times(x),
                Which::K => sys.k.times(x),
            },
        }
    }

    fn solve_m(&self, rhs: &[f64]) -> Result<Vec<f64>, SolveError> {
        match self {
            Operators::Dense { chol, .. } => Ok(chol
                .solve(&DVector::from_column_slice(rhs))
                .as_slice()
                .to_vec()),
            Operators::Sparse { chol, .. } => Ok(sparse_solve(chol, rhs)),
        }
    }

    fn solve_s(&self, rhs: &[f64]) -> Result<Vec<f64>, ()> {
        let x = match self {
            Operators::Dense { lu, .. } => lu
                .solve(&DVector::from_column_slice(rhs))
                .ok_or(())?
                .as_slice()
                .to_vec(),
            Operators::Sparse { lu, .. } => sparse_solve(lu, rhs),
        };
        if x.iter().all(|v| v.is_finite()) {
            Ok(x)
        } else {
            Err(())
        }
    }
}

fn sparse_solve(solver: &impl Solve<f64>, rhs: &[f64]) -> Vec<f64> {
    let mut x = rhs.to_vec();
    let n = x.len();
    solver.solve_in_place(faer::MatMut::from_column_major_slice_mut(&mut x, n, 1));
    x
}
