//! The lowest undamped modes of a large sparse system: shift-invert block Lanczos on
//! K φ = ω² M φ (docs/model.md §7).
//!
//! - The shift σ is placed below the whole spectrum: σ = −ρ·10⁻¹⁰, −ρ·10⁻⁸, … (ρ the
//!   largest K_ii / M_ii) until the sparse Cholesky factorization of K − σM succeeds, which
//!   proves K − σM positive definite. Every ω² − σ is then positive and the largest
//!   eigenvalues θ = 1/(ω² − σ) of the operator (K − σM)⁻¹ M are the lowest ω², also when K
//!   is singular (rigid-body modes) or indefinite (a statically unstable direction).
//! - The operator is self-adjoint in the M inner product; the Krylov basis is built in
//!   blocks of [`BLOCK`] vectors (so that an eigenvalue of multiplicity up to [`BLOCK`] is
//!   found with all its copies) and fully reorthogonalized (classical Gram-Schmidt, twice).
//!   Memory: the basis, O(m n) for m ≤ [`max_dimension`] vectors, plus the factor.
//! - The Ritz pairs of the projected matrix are accepted when the residual bound
//!   ‖(K − σM)⁻¹Mx − θx‖_M ≤ [`TOLERANCE`]·θ holds for every wanted pair; the Ritz vectors
//!   are then refined by a Rayleigh-Ritz step on K and M themselves (the frequencies get
//!   the Rayleigh quotient's squared accuracy), mass-normalized, and each pair's backward error
//!   ‖Kφ − ω²Mφ‖ / ((‖K‖ + |ω²|‖M‖)‖φ‖) is reported (∞-norms of K and M).
//!
//! The loop calls a progress hook with the fraction done; returning `false` stops it.

use super::AnalysisError;
use crate::sparse::{dot, SparseMatrix};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::Side;
use nalgebra::DMatrix;

/// Block size of the Krylov basis: the largest multiplicity found reliably.
pub const BLOCK: usize = 4;

/// Basis vectors per product when the Ritz vectors are formed.
const RITZ_PANEL: usize = 32;

/// Accepted relative residual bound of a Ritz pair of the shift-inverted operator.
pub const TOLERANCE: f64 = 1e-11;

/// Shifts tried, as multiples of −ρ (ρ = max K_ii / M_ii), lowest magnitude first.
const SHIFTS: [f64; 9] = [1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6];

/// Largest Krylov dimension for `count` modes of an n-DOF system.
pub fn max_dimension(count: usize, n: usize) -> usize {
    (8 * count + 20 * BLOCK).max(count + 40).min(n)
}

/// The lowest modes found.
#[derive(Debug, Clone)]
pub struct LowestModes {
    /// ω², ascending.
    pub omega2: Vec<f64>,
    /// Mass-normalized shapes as columns, n × count.
    pub shapes: DMatrix<f64>,
    /// Backward error ‖Kφ − ω²Mφ‖ / ((‖K‖ + |ω²|‖M‖)‖φ‖) of each mode.
    pub residuals: Vec<f64>,
    /// The shift σ of the factorization.
    pub shift: f64,
    /// Dimension of the Krylov basis at convergence.
    pub krylov_dimension: usize,
    /// Operator applications (one sparse triangular solve pair each).
    pub operator_applications: usize,
}

/// The `count` lowest modes of K φ = ω² M φ (K, M symmetric, M positive definite).
/// `progress(fraction)` is called in the loop; `false` stops with [`AnalysisError::Stopped`].
pub fn lowest_modes(
    k: &SparseMatrix,
    m: &SparseMatrix,
    count: usize,
    progress: &dyn Fn(f64) -> bool,
) -> Result<LowestModes, AnalysisError> {
    let n = k.n();
    if count == 0 || count > n {
        return Err(AnalysisError::Eigen(format!(
            "{count} modes asked of a system of {n} coordinates"
        )));
    }
    let (llt, shift) = factorize_below_spectrum(k, m)?;
    let op = |x: &[f64], out: &mut Vec<f64>| {
        m.mul_vec(x, out);
        let view = faer::MatMut::from_column_major_slice_mut(out.as_mut_slice(), n, 1);
        llt.solve_in_place(view);
    };

    let max_dim = max_dimension(count, n);
    let b = BLOCK.min(n);
    let mut rng = SplitMix(0x2018_0516);
    // The basis (M-orthonormal columns) and the projected matrix H by columns:
    // Op q_c = Σ_i h[c][i] q_i, h[c] as long as the basis when column c was processed.
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(max_dim + b);
    let mut h: Vec<Vec<f64>> = Vec::with_capacity(max_dim);
    let mut scratch = vec![0.0; n];
    for _ in 0..b {
        let mut w = rng.vector(n);
        if !orthonormalize(&mut w, &basis, m, &mut scratch).0 {
            break;
        }
        basis.push(w);
    }
    let mut applications = 0usize;
    let mut last_check = 0usize;
    let mut processed = 0usize;
    loop {
        // Extend: apply the operator to the next unprocessed basis vector.
        if processed < basis.len() && processed < max_dim {
            let mut w = vec![0.0; n];
            op(&basis[processed], &mut w);
            applications += 1;
            let (ok, mut coeffs, beta) = orthonormalize(&mut w, &basis, m, &mut scratch);
            if ok {
                coeffs.push(beta);
                basis.push(w);
            } else if basis.len() < n {
                // The Krylov space is invariant: continue it with a fresh direction
                // (coefficient 0 in H, so the Arnoldi relation still holds).
                loop {
                    let mut fresh = rng.vector(n);
                    let (ok, _, _) = orthonormalize(&mut fresh, &basis, m, &mut scratch);
                    if ok {
                        coeffs.push(0.0);
                        basis.push(fresh);
                        break;
                    }
                    if basis.len() >= n {
                        break;
                    }
                }
            }
            h.push(coeffs);
            processed += 1;
        }
        let exhausted = processed >= basis.len() || processed >= max_dim;
        let due =
            processed >= count && (processed - last_check >= (processed / 8).max(b) || exhausted);
        if !due {
            if !progress(0.9 * processed as f64 / max_dim as f64) {
                return Err(AnalysisError::Stopped);
            }
            continue;
        }
        last_check = processed;
        let p = processed;
        // Symmetric projected matrix H_p (rows and columns of the processed vectors).
        let hp = faer::Mat::<f64>::from_fn(p, p, |i, j| {
            let hij = h[j].get(i).copied().unwrap_or(0.0);
            let hji = h[i].get(j).copied().unwrap_or(0.0);
            0.5 * (hij + hji)
        });
        let eig = hp
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| AnalysisError::Eigen(format!("projected eigenproblem: {e:?}")))?;
        let (theta, y) = (eig.S().column_vector(), eig.U());
        // Residual bound of Ritz pair (θ, Q_p y): ‖H[p.., 0..p] y‖₂.
        let tail_rows = basis.len() - p;
        let residual = |col: usize| -> f64 {
            let mut s = 0.0;
            for r in 0..tail_rows {
                let row = p + r;
                let v: f64 = (0..p)
                    .map(|j| h[j].get(row).copied().unwrap_or(0.0) * y[(j, col)])
                    .sum();
                s += v * v;
            }
            s.sqrt()
        };
        // faer sorts θ ascending: the wanted pairs are the last `count`.
        let wanted: Vec<usize> = (p - count..p).rev().collect();
        let converged = wanted
            .iter()
            .filter(|&&c| residual(c) <= TOLERANCE * theta[c].abs())
            .count();
        if converged == count || exhausted {
            if converged < count && processed < n {
                return Err(AnalysisError::Eigen(format!(
                    "shift-invert Lanczos did not converge: {converged} of {count} modes within \
                     a Krylov basis of {processed} vectors"
                )));
            }
            // Ritz vectors X = Q_p Y (n × count) by faer products (blocked, SIMD) over
            // panels of RITZ_PANEL basis vectors, so that the copy of Q is one panel.
            let mut xq = faer::Mat::<f64>::zeros(n, count);
            for start in (0..p).step_by(RITZ_PANEL) {
                let end = (start + RITZ_PANEL).min(p);
                let q = faer::Mat::<f64>::from_fn(n, end - start, |i, j| basis[start + j][i]);
                let yw = faer::Mat::<f64>::from_fn(end - start, count, |j, col| {
                    y[(start + j, wanted[col])]
                });
                faer::linalg::matmul::matmul(
                    xq.as_mut(),
                    faer::Accum::Add,
                    q.as_ref(),
                    yw.as_ref(),
                    1.0,
                    faer::Par::Seq,
                );
            }
            drop(basis);
            let x = DMatrix::<f64>::from_fn(n, count, |i, col| xq[(i, col)]);
            drop(xq);
            if !progress(0.95) {
                return Err(AnalysisError::Stopped);
            }
            let (omega2, shapes, residuals) = rayleigh_ritz(k, m, &x)?;
            return Ok(LowestModes {
                omega2,
                shapes,
                residuals,
                shift,
                krylov_dimension: processed,
                operator_applications: applications,
            });
        }
        let fraction = (processed as f64 / max_dim as f64).max(converged as f64 / count as f64);
        if !progress(0.9 * fraction) {
            return Err(AnalysisError::Stopped);
        }
    }
}

/// Cholesky of K − σM for the first σ of [`SHIFTS`] that makes it positive definite.
fn factorize_below_spectrum(
    k: &SparseMatrix,
    m: &SparseMatrix,
) -> Result<(Llt<usize, f64>, f64), AnalysisError> {
    let rho = k
        .diagonal()
        .iter()
        .zip(m.diagonal())
        .filter(|(_, mi)| *mi > 0.0)
        .map(|(ki, mi)| ki.abs() / mi)
        .fold(0.0, f64::max);
    let rho = if rho > 0.0 && rho.is_finite() {
        rho
    } else {
        1.0
    };
    // One pattern (the union of K's and M's) and one symbolic factorization for all shifts.
    let pattern = SparseMatrix::combine(1.0, k, 1.0, m);
    let symbolic = SymbolicLlt::try_new(pattern.as_faer().symbolic(), Side::Lower)
        .map_err(|e| AnalysisError::Eigen(format!("symbolic factorization: {e:?}")))?;
    for s in SHIFTS {
        let sigma = -s * rho;
        let a = SparseMatrix::combine(1.0, k, -sigma, m);
        // `combine` keeps the union pattern, so the symbolic factorization applies.
        if let Ok(llt) = Llt::try_new_with_symbolic(symbolic.clone(), a.as_faer(), Side::Lower) {
            return Ok((llt, sigma));
        }
    }
    Err(AnalysisError::Eigen(format!(
        "no shift down to σ = {:e} makes K − σM positive definite",
        -SHIFTS[SHIFTS.len() - 1] * rho
    )))
}

/// M-orthogonalize w against the basis (classical Gram-Schmidt, twice) and normalize it.
/// Returns (kept, the coefficients ⟨w, q_i⟩_M, the M-norm after orthogonalization); `kept`
/// is false when w lay in the span of the basis to rounding.
fn orthonormalize(
    w: &mut [f64],
    basis: &[Vec<f64>],
    m: &SparseMatrix,
    mw: &mut [f64],
) -> (bool, Vec<f64>, f64) {
    m.mul_vec(w, mw);
    let norm0 = dot(w, mw).max(0.0).sqrt();
    let mut coeffs = vec![0.0; basis.len()];
    for _pass in 0..2 {
        let c: Vec<f64> = basis.iter().map(|q| dot(q, mw)).collect();
        for (q, &cj) in basis.iter().zip(&c) {
            if cj != 0.0 {
                w.iter_mut().zip(q).for_each(|(wi, qi)| *wi -= cj * qi);
            }
        }
        coeffs.iter_mut().zip(&c).for_each(|(a, b)| *a += b);
        m.mul_vec(w, mw);
    }
    let norm = dot(w, mw).max(0.0).sqrt();
    if norm.is_nan() || norm <= 1e-10 * norm0 || !norm.is_finite() {
        return (false, coeffs, norm);
    }
    w.iter_mut().for_each(|v| *v /= norm);
    (true, coeffs, norm)
}

/// ω² ascending, the mass-normalized shapes (columns), each pair's backward error.
type RitzPairs = (Vec<f64>, DMatrix<f64>, Vec<f64>);

/// Rayleigh-Ritz on span(X) with K and M: ω² ascending, mass-normalized shapes, residuals.
fn rayleigh_ritz(
    k: &SparseMatrix,
    m: &SparseMatrix,
    x: &DMatrix<f64>,
) -> Result<RitzPairs, AnalysisError> {
    let (n, c) = x.shape();
    let mut kx = DMatrix::<f64>::zeros(n, c);
    let mut mx = DMatrix::<f64>::zeros(n, c);
    for j in 0..c {
        k.mul_vec(x.column(j).as_slice(), kx.column_mut(j).as_mut_slice());
        m.mul_vec(x.column(j).as_slice(), mx.column_mut(j).as_mut_slice());
    }
    let kr = x.tr_mul(&kx);
    let mr = x.tr_mul(&mx);
    let kr = (&kr + kr.transpose()) * 0.5;
    let mr = (&mr + mr.transpose()) * 0.5;
    // Reduce the small pencil by Cholesky of Mr, as the dense path does.
    let chol = nalgebra::Cholesky::new(mr)
        .ok_or_else(|| AnalysisError::Eigen("the Ritz basis is not M-independent".into()))?;
    let l = chol.l();
    let linv = l
        .clone()
        .try_inverse()
        .ok_or_else(|| AnalysisError::Eigen("the Ritz basis is not M-independent".into()))?;
    let b = &linv * kr * linv.transpose();
    let b = (&b + b.transpose()) * 0.5;
    let eig = b.symmetric_eigen();
    let mut order: Vec<usize> = (0..c).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    // Φ = X L⁻ᵀ W (ΦᵀMΦ = I).
    let t = linv.transpose() * &eig.eigenvectors;
    let mut shapes = DMatrix::<f64>::zeros(n, c);
    let mut omega2 = Vec::with_capacity(c);
    let mut residuals = Vec::with_capacity(c);
    let (mut kp, mut mp) = (vec![0.0; n], vec![0.0; n]);
    let (k_norm, m_norm) = (k.norm_inf(), m.norm_inf());
    for (col, &j) in order.iter().enumerate() {
        let tj = t.column(j);
        let mut phi = x * tj;
        let dom = phi
            .iter()
            .enumerate()
            .fold(
                (0, 0.0f64),
                |b, (i, v)| if v.abs() > b.1 { (i, v.abs()) } else { b },
            )
            .0;
        if phi[dom] < 0.0 {
            phi.neg_mut();
        }
        k.mul_vec(phi.as_slice(), &mut kp);
        m.mul_vec(phi.as_slice(), &mut mp);
        let w2 = dot(phi.as_slice(), &kp) / dot(phi.as_slice(), &mp);
        let r: f64 = kp
            .iter()
            .zip(&mp)
            .map(|(a, b)| (a - w2 * b).powi(2))
            .sum::<f64>()
            .sqrt();
        let scale = (k_norm + w2.abs() * m_norm) * crate::sparse::norm(phi.as_slice());
        residuals.push(if scale > 0.0 { r / scale } else { r });
        omega2.push(w2);
        shapes.set_column(col, &phi);
    }
    Ok((omega2, shapes, residuals))
}

/// A small deterministic generator (SplitMix64) for the start block: the same request gives
/// the same modes, bit for bit.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    fn vector(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.next()).collect()
    }
}
