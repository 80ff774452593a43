//! Stage 4: the responses q(t).
//!
//! - [`exact`]: the exact modal solution from complex modes, with the matrix-exponential
//!   fallback when the eigenvector basis is ill-conditioned — the reference;
//! - [`classical`]: the paper's classical modal superposition (eq. 18);
//! - [`direct`]: direct implicit integration (diffsol BDF / TR-BDF2 / ESDIRK34 on the
//!   mass-matrix first-order form; generalized-α on the second-order form).

pub mod classical;
pub mod direct;
pub mod exact;
pub mod nonlinear;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the integrator failed at t = {t} s: {message}")]
    Integrator { t: f64, message: String },
    #[error("the step limit of {limit} steps was reached at t = {t} s")]
    StepLimit { limit: usize, t: f64 },
    #[error("the solution is no longer finite at t = {t} s")]
    NonFinite { t: f64 },
    #[error("stopped by the caller")]
    Stopped,
    #[error("{0}")]
    Setup(String),
}
