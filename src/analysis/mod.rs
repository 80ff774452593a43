//! Stage 3: modes of the linear system (docs/model.md §7).
//!
//! - [`normal_modes`]: undamped normal modes from K φ = ω² M φ. The symmetric-definite
//!   pencil is reduced by Cholesky (M = L Lᵀ) to the standard symmetric problem
//!   L⁻¹ K L⁻ᵀ w = ω² w and solved by faer's `self_adjoint_eigen`; φ = L⁻ᵀ w is then
//!   mass-normalized by construction. (faer's QZ `generalized_eigen` is avoided on purpose:
//!   see docs/model.md §7.6.)
//! - [`complex_modes`]: eigenvalues and eigenvectors of the first-order state matrix
//!   A = [[0, I], [-M⁻¹K, -M⁻¹F]] by faer's real non-symmetric `Mat::eigen`. M⁻¹ is never
//!   formed: M⁻¹K and M⁻¹F come from Cholesky solves.
//! - [`lowest_normal_modes`] and [`projected_complex_modes`]: the partial path for large
//!   sparse systems, the lowest k normal modes by shift-invert Lanczos ([`lanczos`]) and the
//!   complex modes of the system projected onto them (M, F, K → I, ΦᵀFΦ, Ω²), each pair with
//!   its residual in the full quadratic eigenproblem.

pub mod lanczos;

use crate::linalg;
use crate::system::{LinearSystem, SparseSystem};
use faer::linalg::solvers::Solve;
use nalgebra::{DMatrix, DVector};
use num_complex::Complex64;
use schemars::JsonSchema;
use serde::Serialize;

/// Up to this many DOFs a run computes every mode densely by default; above, the lowest
/// [`DEFAULT_PARTIAL_MODES`] by Lanczos.
pub const DENSE_MODES_MAX_DOFS: usize = 200;

/// Modes of the partial path when the request does not say.
pub const DEFAULT_PARTIAL_MODES: usize = 50;

/// Largest system for which `"all"` modes may be asked: the dense decomposition of the
/// 2n × 2n state matrix costs O(n³) time and O(n²) memory (26 s and 1.35 GB at 2000 DOF).
pub const ALL_MODES_MAX_DOFS: usize = crate::system::DENSE_COPY_MAX_DOFS;

/// Which modes a run computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModesPlan {
    /// Every mode, densely; the exact solution superposes all of them.
    All,
    /// The lowest k by Lanczos; the exact solution is the truncated modal one.
    Lowest(usize),
}

/// The plan for a request's `modes` and n DOFs (the count is checked against n before).
pub fn modes_plan(selection: Option<crate::model::ModesSelection>, n: usize) -> ModesPlan {
    use crate::model::ModesSelection;
    match selection {
        Some(ModesSelection::All(_)) => ModesPlan::All,
        Some(ModesSelection::Lowest(c)) if c.count >= n => ModesPlan::All,
        Some(ModesSelection::Lowest(c)) => ModesPlan::Lowest(c.count),
        None if n <= DENSE_MODES_MAX_DOFS => ModesPlan::All,
        None => ModesPlan::Lowest(DEFAULT_PARTIAL_MODES.min(n)),
    }
}

/// Up to how many DOFs a run with this `modes` selection keeps dense copies of M, F, K: the
/// dense path needs them (up to [`ALL_MODES_MAX_DOFS`]); the partial path and the sparse
/// direct methods do not, so beyond [`DENSE_MODES_MAX_DOFS`] it holds the non-zeros only
/// (no O(n²) copies, no dense checks: 0.3 s at 2000 DOF).
pub fn dense_copy_max_dofs(selection: Option<crate::model::ModesSelection>, n: usize) -> usize {
    match modes_plan(selection, n) {
        ModesPlan::All => crate::system::DENSE_COPY_MAX_DOFS,
        ModesPlan::Lowest(_) => DENSE_MODES_MAX_DOFS,
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnalysisError {
    #[error("M is not positive definite")]
    MassNotPositiveDefinite,
    #[error("eigen-decomposition failed: {0}")]
    Eigen(String),
    #[error("stopped by the caller")]
    Stopped,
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
    /// Backward error ‖Kφ − ω²Mφ‖ / ((‖K‖ + |ω²|‖M‖)‖φ‖) (∞-norms), given for modes found
    /// by the partial (Lanczos) path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual: Option<f64>,
}

/// All undamped normal modes, ascending ω².
#[derive(Debug, Clone, PartialEq)]
pub struct NormalModes {
    pub modes: Vec<NormalMode>,
    /// Φ, mass-normalized shapes as columns (ΦᵀMΦ = I).
    pub shapes: DMatrix<f64>,
    /// ΦᵀFΦ.
    pub modal_damping: DMatrix<f64>,
    /// ‖offdiag(ΦᵀFΦ)‖_F / ‖diag(ΦᵀFΦ)‖_F: 0 for proportional damping. 0 as well when F = 0;
    /// +∞ when the diagonal vanishes but the off-diagonal part does not.
    pub nonproportionality: f64,
    /// True when K has a negative eigenvalue relative to M (statically unstable).
    pub k_indefinite: bool,
    /// How the partial path found them; `None` for the dense (all-modes) path.
    pub partial: Option<PartialModesInfo>,
}

/// How the lowest modes of a large system were found.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PartialModesInfo {
    /// `shift-invert-lanczos`: block Lanczos on (K − σM)⁻¹M with full reorthogonalization.
    pub normal_method: String,
    /// How the complex modes were found: `normal-mode-projection` (the damped system
    /// projected onto the normal modes; exact for proportional damping, otherwise as good as
    /// each pair's `residual` says).
    pub complex_method: String,
    /// Modes computed (the lowest), of `dofs`.
    pub count: usize,
    pub dofs: usize,
    /// Shift σ [rad²/s²] of the sparse Cholesky factorization of K − σM (below every ω²).
    pub shift: f64,
    /// Dimension of the Krylov basis at convergence.
    pub krylov_dimension: usize,
    /// Sparse solves with the factor.
    pub operator_applications: usize,
    /// Largest normal-mode residual (backward error) ‖Kφ − ω²Mφ‖ / ((‖K‖ + |ω²|‖M‖)‖φ‖).
    pub max_normal_residual: f64,
    /// Largest complex-mode residual ‖(λ²M + λF + K)v‖ / ((|λ|²‖M‖ + |λ|‖F‖ + ‖K‖)‖v‖).
    pub max_complex_residual: f64,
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
    /// Computed on the displacement part v of the eigenvector as 1 − |Σ vᵢ²| / Σ |vᵢ|²:
    /// invariant to the arbitrary complex scaling of v, 0 exactly when all entries share
    /// one phase (up to sign), 1 when v = a + i b with a ⟂ b and |a| = |b|.
    pub complexity: f64,
    pub kind: ModeKind,
    /// Backward error ‖(λ²M + λF + K)v‖ / ((|λ|²‖M‖ + |λ|‖F‖ + ‖K‖)‖v‖) in the full system
    /// (∞-norms), given for
    /// complex modes of the partial path (projected onto the normal modes).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual: Option<f64>,
    /// Column of this mode's eigenvector in [`ComplexModes::vectors`].
    #[serde(skip)]
    #[schemars(skip)]
    pub column: usize,
}

/// The complex eigen-decomposition of the state matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct ComplexModes {
    /// One entry per pair or real eigenvalue, ascending frequency.
    pub modes: Vec<ComplexMode>,
    /// All 2n eigenvalues, ascending |λ| (a conjugate pair adjacent, Im λ > 0 first).
    pub eigenvalues: DVector<Complex64>,
    /// Eigenvectors as columns, 2n × 2n, each scaled to unit 2-norm (so that the condition
    /// number below measures the basis, not the arbitrary column scaling).
    pub vectors: DMatrix<Complex64>,
    /// 1-norm condition number κ₁ = ‖V‖₁‖V⁻¹‖₁ of the eigenvector matrix, ‖V⁻¹‖₁ estimated
    /// from its LU factors as LAPACK's `zgecon` does (+∞ when V is singular, i.e. a
    /// defective matrix with a rank-deficient basis).
    pub condition_number: f64,
}

/// Relative size below which |ω²| counts as zero, against the largest |ω²|: the symmetric
/// eigen-solver's absolute error is a few ε·‖L⁻¹KL⁻ᵀ‖, so smaller values are noise.
const OMEGA2_ZERO_REL: f64 = 1e-12;

/// The same on the partial path (see [`lowest_normal_modes`]): 50 ε.
const PARTIAL_OMEGA2_ZERO_REL: f64 = 50.0 * f64::EPSILON;

/// Undamped normal modes: K φ = ω² M φ by Cholesky reduction (faer: blocked and parallel,
/// a fraction of a second at n = 2000).
pub fn normal_modes(sys: &LinearSystem) -> Result<NormalModes, AnalysisError> {
    use faer::linalg::triangular_solve::{
        solve_lower_triangular_in_place, solve_upper_triangular_in_place,
    };
    let n = sys.dofs();
    check_shapes(sys)?;
    let chol = linalg::cholesky(&sys.m).ok_or(AnalysisError::MassNotPositiveDefinite)?;
    let l = chol.L();
    let par = faer::get_global_parallelism();
    // B = L⁻¹ K L⁻ᵀ = L⁻¹ (L⁻¹ Kᵀ)ᵀ, symmetrized against rounding.
    let mut x = linalg::to_faer(&sys.k).transpose().to_owned();
    solve_lower_triangular_in_place(l, x.as_mut(), par);
    let mut b = x.transpose().to_owned();
    solve_lower_triangular_in_place(l, b.as_mut(), par);
    let b = faer::Mat::<f64>::from_fn(n, n, |i, j| 0.5 * (b[(i, j)] + b[(j, i)]));
    let eig = b
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|e| AnalysisError::Eigen(format!("{e:?}")))?;
    // faer sorts the eigenvalues ascending.
    let omega2: Vec<f64> = eig.S().column_vector().iter().copied().collect();
    // Φ = L⁻ᵀ W: ΦᵀMΦ = Wᵀ L⁻¹ L Lᵀ L⁻ᵀ W = I, mass-normalized without rescaling.
    let mut phi_f = eig.U().to_owned();
    solve_upper_triangular_in_place(l.transpose(), phi_f.as_mut(), par);
    let modal_damping_f = phi_f.transpose() * linalg::to_faer(&sys.f) * &phi_f;
    let mut phi = linalg::to_nalgebra(phi_f.as_ref());
    let mut modal_damping = linalg::to_nalgebra(modal_damping_f.as_ref());
    // Deterministic sign: the largest entry of every shape is positive (and ΦᵀFΦ follows).
    for j in 0..n {
        let dom = argmax_abs(phi.column(j).iter().copied());
        if phi[(dom, j)] < 0.0 {
            phi.column_mut(j).neg_mut();
            modal_damping.column_mut(j).neg_mut();
            modal_damping.row_mut(j).neg_mut();
        }
    }

    let scale = omega2.iter().fold(0.0_f64, |a, &v| a.max(v.abs()));
    let zero_tol = OMEGA2_ZERO_REL * scale;

    let modes = mode_list(&omega2, &phi, &modal_damping, zero_tol, None);

    Ok(NormalModes {
        modes,
        nonproportionality: nonproportionality(&modal_damping),
        shapes: phi,
        modal_damping,
        k_indefinite: omega2.iter().any(|&v| v < -zero_tol),
        partial: None,
    })
}

/// The mode list from ω², Φ and ΦᵀFΦ (with each mode's residual on the partial path).
fn mode_list(
    omega2: &[f64],
    phi: &DMatrix<f64>,
    modal_damping: &DMatrix<f64>,
    zero_tol: f64,
    residuals: Option<&[f64]>,
) -> Vec<NormalMode> {
    (0..omega2.len())
        .map(|j| {
            let w2 = omega2[j];
            let omega = if w2 > zero_tol { w2.sqrt() } else { 0.0 };
            let shape: Vec<f64> = phi.column(j).iter().copied().collect();
            NormalMode {
                omega_squared: w2,
                omega_rad_s: omega,
                frequency_hz: omega / (2.0 * std::f64::consts::PI),
                period_s: (omega > 0.0).then(|| 2.0 * std::f64::consts::PI / omega),
                damping_ratio: (omega > 0.0).then(|| modal_damping[(j, j)] / (2.0 * omega)),
                dominant_coordinate: argmax_abs(shape.iter().copied()),
                shape,
                residual: residuals.map(|r| r[j]),
            }
        })
        .collect()
}

/// The lowest `count` undamped normal modes of a sparse system by shift-invert Lanczos
/// ([`lanczos`]); ΦᵀFΦ over them. `progress(fraction)` returning `false` stops the search.
pub fn lowest_normal_modes(
    sys: &SparseSystem,
    count: usize,
    progress: &dyn Fn(f64) -> bool,
) -> Result<NormalModes, AnalysisError> {
    let found = lanczos::lowest_modes(&sys.k, &sys.m, count, progress)?;
    let n = sys.dofs();
    let phi = found.shapes;
    let mut f_phi = DMatrix::<f64>::zeros(n, count);
    for j in 0..count {
        sys.f
            .mul_vec(phi.column(j).as_slice(), f_phi.column_mut(j).as_mut_slice());
    }
    let modal_damping = phi.tr_mul(&f_phi);
    // |ω²| counts as zero against the top of the spectrum (max K_ii / M_ii bounds it from
    // below). The Rayleigh quotients of the Lanczos vectors carry an absolute error of a few
    // ε·λ_max, far below the dense solver's: [`PARTIAL_OMEGA2_ZERO_REL`] keeps the lowest
    // bending modes of a stiff finite-element model (cond K ≈ 10¹⁴) from being called zero.
    let top = sys
        .k
        .diagonal()
        .iter()
        .zip(sys.m.diagonal())
        .filter(|(_, mi)| *mi > 0.0)
        .map(|(ki, mi)| ki.abs() / mi)
        .chain(found.omega2.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    let zero_tol = PARTIAL_OMEGA2_ZERO_REL * top;
    let modes = mode_list(
        &found.omega2,
        &phi,
        &modal_damping,
        zero_tol,
        Some(&found.residuals),
    );
    Ok(NormalModes {
        modes,
        nonproportionality: nonproportionality(&modal_damping),
        shapes: phi,
        modal_damping,
        k_indefinite: found.omega2.iter().any(|&v| v < -zero_tol),
        partial: Some(PartialModesInfo {
            normal_method: "shift-invert-lanczos".into(),
            complex_method: "normal-mode-projection".into(),
            count,
            dofs: n,
            shift: found.shift,
            krylov_dimension: found.krylov_dimension,
            operator_applications: found.operator_applications,
            max_normal_residual: found.residuals.iter().fold(0.0, |a, &r| a.max(r)),
            max_complex_residual: 0.0,
        }),
    })
}

/// The damped system projected onto its computed normal modes: q = Φ u gives
/// ü + ΦᵀFΦ u̇ + Ω² u = 0 (ΦᵀMΦ = I), a dense 2k-state system with coordinates
/// `mode1` … `modek`.
pub fn projected_system(normal: &NormalModes) -> LinearSystem {
    let k = normal.shapes.ncols();
    LinearSystem {
        sparse: None,
        coordinates: (1..=k).map(|j| format!("mode{j}")).collect(),
        m: DMatrix::identity(k, k),
        f: normal.modal_damping.clone(),
        k: DMatrix::from_diagonal(&DVector::from_iterator(
            k,
            normal.modes.iter().map(|m| m.omega_squared),
        )),
    }
}

/// Complex modes of the projected system ([`projected_system`]), each described in the full
/// system: its displacement part v = Φ z decides the dominant coordinate and the complexity,
/// and its backward error ‖(λ²M + λF + K)v‖ / ((|λ|²‖M‖ + |λ|‖F‖ + ‖K‖)‖v‖) says how far the
/// projection is from an eigenpair of the full system (0 to rounding for proportional
/// damping). `normal.partial.max_complex_residual` is updated. The eigenvectors stay in
/// modal coordinates (2k × 2k).
pub fn projected_complex_modes(
    sys: &SparseSystem,
    normal: &mut NormalModes,
    reduced: &LinearSystem,
) -> Result<ComplexModes, AnalysisError> {
    let mut complex = complex_modes(reduced)?;
    let k = reduced.dofs();
    let n = sys.dofs();
    let phi = linalg::real_view(&normal.shapes);
    // The modes' shapes Φ z, real and imaginary parts, for all modes by two products.
    let z = &complex.vectors;
    let z_re = DMatrix::from_fn(k, z.ncols(), |i, j| z[(i, j)].re);
    let z_im = DMatrix::from_fn(k, z.ncols(), |i, j| z[(i, j)].im);
    let (shapes_re, shapes_im) = (
        linalg::times(phi, linalg::real_view(&z_re)),
        linalg::times(phi, linalg::real_view(&z_im)),
    );
    let mut worst = 0.0f64;
    let (m_norm, f_norm, k_norm) = (sys.m.norm_inf(), sys.f.norm_inf(), sys.k.norm_inf());
    for mode in complex.modes.iter_mut() {
        let (re, im) = (shapes_re.column(mode.column), shapes_im.column(mode.column));
        let (re, im) = (re.as_slice(), im.as_slice());
        let v: Vec<Complex64> = re
            .iter()
            .zip(im)
            .map(|(&a, &b)| Complex64::new(a, b))
            .collect();
        mode.dominant_coordinate = argmax_abs(v.iter().map(|c| c.norm()));
        mode.complexity = complexity(&v);
        let lam = complex.eigenvalues[mode.column];
        let apply = |a: &crate::sparse::SparseMatrix| -> Vec<Complex64> {
            let (ar, ai) = (a.times(re), a.times(im));
            ar.into_iter()
                .zip(ai)
                .map(|(x, y)| Complex64::new(x, y))
                .collect()
        };
        let (mv, fv, kv) = (apply(&sys.m), apply(&sys.f), apply(&sys.k));
        let cnorm = |x: &[Complex64]| x.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
        let r: Vec<Complex64> = (0..n)
            .map(|i| lam * lam * mv[i] + lam * fv[i] + kv[i])
            .collect();
        let scale = (lam.norm_sqr() * m_norm + lam.norm() * f_norm + k_norm) * cnorm(&v);
        let res = if scale > 0.0 {
            cnorm(&r) / scale
        } else {
            cnorm(&r)
        };
        worst = worst.max(res);
        mode.residual = Some(res);
    }
    if let Some(p) = normal.partial.as_mut() {
        p.max_complex_residual = worst;
    }
    Ok(complex)
}

/// ‖offdiag(C)‖_F / ‖diag(C)‖_F of the modal damping C = ΦᵀFΦ (see [`NormalModes`]).
fn nonproportionality(modal_damping: &DMatrix<f64>) -> f64 {
    let n = modal_damping.nrows();
    let (mut diag2, mut off2) = (0.0, 0.0);
    for i in 0..n {
        for j in 0..n {
            let v2 = modal_damping[(i, j)].powi(2);
            if i == j {
                diag2 += v2;
            } else {
                off2 += v2;
            }
        }
    }
    if off2 == 0.0 {
        0.0
    } else if diag2 == 0.0 {
        f64::INFINITY
    } else {
        (off2 / diag2).sqrt()
    }
}

/// The first-order state matrix A = [[0, I], [-M⁻¹K, -M⁻¹F]] (2n × 2n), with M⁻¹K and M⁻¹F
/// obtained by Cholesky solves. Shared by the complex modes and the exact solution.
pub fn state_matrix(sys: &LinearSystem) -> Result<DMatrix<f64>, AnalysisError> {
    let n = sys.dofs();
    check_shapes(sys)?;
    let chol = linalg::cholesky(&sys.m).ok_or(AnalysisError::MassNotPositiveDefinite)?;
    let mk = chol.solve(linalg::to_faer(&sys.k));
    let mf = chol.solve(linalg::to_faer(&sys.f));
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        a[(i, n + i)] = 1.0;
        for j in 0..n {
            a[(n + i, j)] = -mk[(i, j)];
            a[(n + i, n + j)] = -mf[(i, j)];
        }
    }
    if a.iter().any(|v| !v.is_finite()) {
        return Err(AnalysisError::Eigen(
            "the state matrix is not finite".into(),
        ));
    }
    Ok(a)
}

/// Eigen-decomposition of the state matrix one coupled block at a time: where M, F and K
/// are block-diagonal (the excavator's slew coordinate), each block's modes are computed on
/// its own, so a mode of one block has exact zeros in every other block instead of
/// round-off (which would otherwise show as a spurious response of an unexcited
/// coordinate), and the cost falls from (2n)³ to Σ (2n_b)³.
fn block_eigen(
    a: &DMatrix<f64>,
    blocks: &[Vec<usize>],
    n: usize,
) -> Result<(Vec<Complex64>, DMatrix<Complex64>), AnalysisError> {
    let nn = 2 * n;
    let mut vals = Vec::with_capacity(nn);
    let mut vecs = DMatrix::<Complex64>::zeros(nn, nn);
    for block in blocks {
        // State indices of the block: its displacements, then its velocities.
        let idx: Vec<usize> = block
            .iter()
            .copied()
            .chain(block.iter().map(|i| n + i))
            .collect();
        let m = idx.len();
        let sub = faer::Mat::<f64>::from_fn(m, m, |i, j| a[(idx[i], idx[j])]);
        let eig = sub
            .eigen()
            .map_err(|e| AnalysisError::Eigen(format!("{e:?}")))?;
        let (u, s) = (eig.U(), eig.S().column_vector());
        for j in 0..m {
            let col = vals.len();
            vals.push(s[j]);
            for (i, &row) in idx.iter().enumerate() {
                vecs[(row, col)] = u[(i, j)];
            }
        }
    }
    Ok((vals, vecs))
}

/// Complex modes of the first-order state matrix.
///
/// Classification tolerances (documented because they decide what a user is told):
/// - `noise` = 1000 ε ‖A‖_F, the absolute eigenvalue error of a backward-stable solver on
///   a well-conditioned eigenvalue. |λ| ≤ noise is neutral; Re λ > noise is unstable, so an
///   undamped oscillator (Re λ = ±1e-16) is reported as underdamped with ζ = 0, not unstable.
/// - |Im λ| ≤ 1e-6 |λ| + noise counts as real. A defective (critically damped) double
///   eigenvalue splits into λ ± O(√ε |λ|) under rounding; such a split pair is reported as
///   two real eigenvalues, not as an oscillation with a 10⁸-second period.
pub fn complex_modes(sys: &LinearSystem) -> Result<ComplexModes, AnalysisError> {
    let n = sys.dofs();
    let a = state_matrix(sys)?;
    let nn = 2 * n;
    let (raw_vals, u) = block_eigen(&a, &sys.blocks(), n)?;
    if raw_vals
        .iter()
        .any(|v| !v.re.is_finite() || !v.im.is_finite())
    {
        return Err(AnalysisError::Eigen("non-finite eigenvalue".into()));
    }
    let mut order: Vec<usize> = (0..nn).collect();
    order.sort_by(|&i, &j| {
        let (li, lj) = (raw_vals[i], raw_vals[j]);
        li.norm()
            .total_cmp(&lj.norm())
            .then(lj.im.total_cmp(&li.im))
    });
    let eigenvalues = DVector::from_iterator(nn, order.iter().map(|&j| raw_vals[j]));
    // Reorder in place: at 2000 DOF each copy of the basis is 256 MB.
    let mut vectors = u;
    permute_columns(&mut vectors, &order);
    for mut col in vectors.column_iter_mut() {
        let norm = col.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
        if norm > 0.0 {
            col.iter_mut().for_each(|c| *c /= norm);
        }
    }

    let view = linalg::faer_view(&vectors);
    let condition_number = linalg::condition_1norm(view, &view.partial_piv_lu());

    let noise = 1000.0 * f64::EPSILON * a.norm();
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut modes = Vec::new();
    for j in 0..nn {
        let lam = eigenvalues[j];
        let mag = lam.norm();
        let is_real = lam.im.abs() <= 1e-6 * mag + noise;
        if !is_real && lam.im < 0.0 {
            continue; // the conjugate of a pair already (or later) reported with Im > 0
        }
        let v = vectors.column(j);
        let disp: Vec<Complex64> = v.iter().take(n).copied().collect();
        let kind = if mag <= noise {
            ModeKind::Neutral
        } else if lam.re > noise {
            ModeKind::Unstable
        } else if is_real {
            ModeKind::Overdamped
        } else {
            ModeKind::Underdamped
        };
        let damping_ratio = if mag > noise {
            (-lam.re / mag).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        modes.push(ComplexMode {
            re: lam.re,
            im: if is_real { 0.0 } else { lam.im },
            frequency_hz: mag / two_pi,
            damped_frequency_hz: if is_real { 0.0 } else { lam.im.abs() / two_pi },
            damping_ratio: if kind == ModeKind::Underdamped {
                damping_ratio.max(0.0)
            } else {
                damping_ratio
            },
            time_constant_s: (lam.re < 0.0).then(|| -1.0 / lam.re),
            period_s: (!is_real).then(|| two_pi / lam.im.abs()),
            dominant_coordinate: argmax_abs(disp.iter().map(|c| c.norm())),
            complexity: complexity(&disp),
            kind,
            residual: None,
            column: j,
        });
    }
    modes.sort_by(|x, y| x.frequency_hz.total_cmp(&y.frequency_hz));

    Ok(ComplexModes {
        modes,
        eigenvalues,
        vectors,
        condition_number,
    })
}

/// Column j of the result is column `order[j]` of the input, done by swaps (no copy).
fn permute_columns(m: &mut DMatrix<Complex64>, order: &[usize]) {
    let len = order.len();
    // at[c]: the original index of the column now in place c; place[o]: where original o is.
    let mut at: Vec<usize> = (0..len).collect();
    let mut place: Vec<usize> = (0..len).collect();
    for (j, &want) in order.iter().enumerate() {
        let cur = place[want];
        if cur != j {
            m.swap_columns(j, cur);
            let displaced = at[j];
            at[cur] = displaced;
            place[displaced] = cur;
            at[j] = want;
            place[want] = j;
        }
    }
}

/// 1 − |Σ vᵢ²| / Σ |vᵢ|², clamped to [0, 1] against rounding; 0 for a zero vector.
fn complexity(v: &[Complex64]) -> f64 {
    let sum_sq: Complex64 = v.iter().map(|c| c * c).sum();
    let sum_abs2: f64 = v.iter().map(|c| c.norm_sqr()).sum();
    if sum_abs2 == 0.0 {
        0.0
    } else {
        (1.0 - sum_sq.norm() / sum_abs2).clamp(0.0, 1.0)
    }
}

fn argmax_abs(values: impl Iterator<Item = f64>) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, v) in values.enumerate() {
        if v.abs() > best.1 {
            best = (i, v.abs());
        }
    }
    best.0
}

fn check_shapes(sys: &LinearSystem) -> Result<(), AnalysisError> {
    let n = sys.dofs();
    for (name, m) in [("M", &sys.m), ("F", &sys.f), ("K", &sys.k)] {
        if m.nrows() != n || m.ncols() != n {
            return Err(AnalysisError::Eigen(format!(
                "{name} is {}×{}, expected {n}×{n}",
                m.nrows(),
                m.ncols()
            )));
        }
        if m.iter().any(|v| !v.is_finite()) {
            return Err(AnalysisError::Eigen(format!("{name} is not finite")));
        }
    }
    if n == 0 {
        return Err(AnalysisError::Eigen("the system has no coordinates".into()));
    }
    Ok(())
}
