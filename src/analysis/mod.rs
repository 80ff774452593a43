//! Stage 3: modes of the linear system (MODEL.md §7).
//!
//! Undamped normal modes from K φ = ω² M φ (Cholesky reduction + symmetric eigen), and
//! complex modes of the state matrix A = [[0, I], [-M⁻¹K, -M⁻¹F]] (faer's general eigen).
//! PLACEHOLDER — to be written (issue 3).

use crate::system::LinearSystem;
use nalgebra::{DMatrix, DVector};
use num_complex::Complex64;
use schemars::JsonSchema;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error("M is not positive definite")]
    MassNotPositiveDefinite,
    #[error("eigen-decomposition failed: {0}")]
    Eigen(String),
}

/// One undamped normal mode.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NormalMode {
    /// ω² (negative for a statically unstable direction of K).
    pub omega_squared: f64,
    /// Natural circular frequency ω [rad/s] (0 when ω² ≤ 0).
    pub omega_rad_s: f64,
    pub frequency_hz: f64,
    /// Period [s]; null when ω² ≤ 0.
    pub period_s: Option<f64>,
    /// Modal damping ratio ζ = φᵀFφ / (2ω) (mass-normalized φ); null when ω = 0.
    pub damping_ratio: Option<f64>,
    /// Mass-normalized shape, in coordinate order.
    pub shape: Vec<f64>,
    /// Index of the coordinate with the largest |shape| entry.
    pub dominant_coordinate: usize,
}

/// All undamped normal modes, ascending ω².
#[derive(Debug, Clone, PartialEq)]
pub struct NormalModes {
    pub modes: Vec<NormalMode>,
    /// Φ, mass-normalized shapes as columns (ΦᵀMΦ = I).
    pub shapes: DMatrix<f64>,
    /// ΦᵀFΦ.
    pub modal_damping: DMatrix<f64>,
    /// ‖offdiag(ΦᵀFΦ)‖_F / ‖diag(ΦᵀFΦ)‖_F: 0 for proportional damping.
    pub nonproportionality: f64,
    /// True when K has a negative eigenvalue relative to M (statically unstable).
    pub k_indefinite: bool,
}

/// What a complex mode is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ModeKind {
    /// A conjugate pair with Re λ < 0.
    Underdamped,
    /// A real eigenvalue λ < 0.
    Overdamped,
    /// λ = 0 (a rigid-body direction).
    Neutral,
    /// Re λ > 0: the motion grows.
    Unstable,
}

/// One complex mode: a conjugate pair (reported once, Im λ > 0) or a real eigenvalue.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ComplexMode {
    pub re: f64,
    pub im: f64,
    /// |λ| / 2π [Hz].
    pub frequency_hz: f64,
    /// |Im λ| / 2π [Hz].
    pub damped_frequency_hz: f64,
    /// -Re λ / |λ|.
    pub damping_ratio: f64,
    /// -1 / Re λ [s]; null when Re λ ≥ 0.
    pub time_constant_s: Option<f64>,
    /// 2π / |Im λ| [s]; null for a real eigenvalue.
    pub period_s: Option<f64>,
    /// Coordinate with the largest displacement part of the eigenvector.
    pub dominant_coordinate: usize,
    /// Mode complexity in [0, 1]: 0 for a real (classical) shape, 1 for a travelling wave.
    pub complexity: f64,
    pub kind: ModeKind,
}

/// The complex eigen-decomposition of the state matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct ComplexModes {
    /// One entry per pair or real eigenvalue, ascending frequency.
    pub modes: Vec<ComplexMode>,
    /// All 2n eigenvalues.
    pub eigenvalues: DVector<Complex64>,
    /// Eigenvectors as columns, 2n × 2n.
    pub vectors: DMatrix<Complex64>,
    /// 2-norm condition number estimate of the eigenvector matrix.
    pub condition_number: f64,
}

/// Undamped normal modes: K φ = ω² M φ by Cholesky reduction.
pub fn normal_modes(sys: &LinearSystem) -> Result<NormalModes, AnalysisError> {
    let _ = sys;
    todo!("issue 3")
}

/// Complex modes of the first-order state matrix.
pub fn complex_modes(sys: &LinearSystem) -> Result<ComplexModes, AnalysisError> {
    let _ = sys;
    todo!("issue 3")
}
