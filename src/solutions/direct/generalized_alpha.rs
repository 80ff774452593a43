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
//! matrix S = (1−α_m) M + (1−α_f) γ h F + (1−α_f) β h² K, factorized once.

use super::{DirectStats, SampleFn, SampleSink};
use crate::model::{DirectSettings, Sampling};
use crate::solutions::SolveError;
use crate::system::LinearSystem;
use nalgebra::DVector;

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

    let mut q = DVector::from_column_slice(&y0[..n]);
    let mut v = DVector::from_column_slice(&y0[n..]);
    let chol = nalgebra::Cholesky::new(sys.m.clone())
        .ok_or_else(|| SolveError::Setup("M is not positive definite".into()))?;
    let mut a = chol.solve(&(-(&sys.f * &v) - &sys.k * &q));

    let s = &sys.m * (1.0 - alpha_m)
        + &sys.f * ((1.0 - alpha_f) * gamma * h)
        + &sys.k * ((1.0 - alpha_f) * beta * h * h);
    let lu = s.lu();
    if !lu.is_invertible() {
        return Err(SolveError::Setup(
            "the generalized-α effective matrix is singular".into(),
        ));
    }

    let mut stats = DirectStats {
        method: settings.method.name().to_string(),
        linear_solver: "dense-nalgebra-lu".to_string(),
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
    while !sink.done() {
        for _ in 0..steps_per_sample {
            if steps >= max_steps {
                return Err(SolveError::StepLimit {
                    limit: max_steps,
                    t: steps as f64 * h,
                });
            }
            // Predictors: the parts of q_{n+1}, v_{n+1} known before a_{n+1}.
            let q_pred = &q + &v * h + &a * ((0.5 - beta) * h * h);
            let v_pred = &v + &a * ((1.0 - gamma) * h);
            let rhs = -(&sys.m * (&a * alpha_m)
                + &sys.f * (&v_pred * (1.0 - alpha_f) + &v * alpha_f)
                + &sys.k * (&q_pred * (1.0 - alpha_f) + &q * alpha_f));
            let a_next = lu.solve(&rhs).ok_or_else(|| SolveError::Integrator {
                t: steps as f64 * h,
                message: "singular effective matrix".into(),
            })?;
            q = q_pred + &a_next * (beta * h * h);
            v = v_pred + &a_next * (gamma * h);
            a = a_next;
            steps += 1;
            stats.steps = steps;
            stats.rhs_evaluations = steps;
        }
        y[..n].copy_from_slice(q.as_slice());
        y[n..].copy_from_slice(v.as_slice());
        let t = sampling.time(sink.next);
        sink.emit(t, &y)?;
    }
    Ok(stats)
}
