//! The lowest undamped modes of a large sparse system: shift-invert block Lanczos on
//! K φ = ω² M φ (docs/model.md §7).
//!
//! - The shift σ is placed below the whole spectrum: σ = −ρ·10⁻¹⁰, −ρ·10⁻⁸, … (ρ the
//!   largest K_ii / M_ii) until the sparse Cholesky factorization of K − σM succeeds, which
//!   proves K − σM positive definite. Every ω² − σ is then positive and the largest
//!   eigenvalues θ = 1/(ω² − σ) of the operator (K − σM)⁻¹ M are the lowest ω², also when K
//!   is singular (rigid-body modes) or indefinite (a statically unstable direction).
//!   When that first shift lies far below the modes found relative to their span (ratio
//!   (ω²_max − σ)/(ω²_min − σ) > 10⁶, as with a rigid-body mode), rounding would leave
//!   residuals of ε times that ratio, so the search is repeated once with σ just below the
//!   lowest mode found (10⁻⁴ of the span).
//! - The operator is self-adjoint in the M inner product; the Krylov basis is built in
//!   blocks of [`BLOCK`] vectors (so that an eigenvalue of multiplicity up to [`BLOCK`] is
//!   found with all its copies) and fully reorthogonalized: block classical Gram-Schmidt,
//!   twice, a block at a time (two faer products per pass, so the basis is read once per
//!   block), then within the block.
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
    let shifts = Shifts::new(k, m)?;
    let (llt, shift) = shifts.below_spectrum()?;
    let first = krylov(k, m, count, &llt, shift, progress)?;
    drop(llt);
    // Rounding in the operator leaves each Ritz pair a residual of about ε·θ_max/θ_j,
    // θ_j = 1/(ω_j² − σ). A shift far below the wanted spectrum relative to its width
    // (a rigid-body mode at ω² = 0 with the tiny first shift) makes that ratio κ large:
    // search again with σ just below the lowest mode found, at SPAN_SHIFT of the span.
    let lowest = first.omega2[0];
    let span = first.omega2[count - 1] - lowest;
    let kappa = (first.omega2[count - 1] - shift) / (lowest - shift);
    if kappa > MAX_SPREAD && span > 0.0 {
        let sigma = lowest - SPAN_SHIFT * span;
        if let Some(llt) = shifts.at(sigma) {
            let reported = std::cell::Cell::new(0.0f64);
            let again = krylov(k, m, count, &llt, sigma, &|f| {
                reported.set(reported.get().max(f));
                progress(reported.get())
            })?;
            return Ok(LowestModes {
                operator_applications: first.operator_applications + again.operator_applications,
                ..again
            });
        }
    }
    Ok(first)
}

/// Above this ratio (ω²_max − σ)/(ω²_min − σ) of the modes found, the search is repeated
/// with a shift closer to the spectrum (residuals of ε times the ratio).
const MAX_SPREAD: f64 = 1e6;

/// The second shift's distance below the lowest mode, as a fraction of the modes' span:
/// the ratio is then about 1/SPAN_SHIFT.
const SPAN_SHIFT: f64 = 1e-4;

/// Shift-invert Lanczos with the factor `llt` of K − σM.
fn krylov(
    k: &SparseMatrix,
    m: &SparseMatrix,
    count: usize,
    llt: &Llt<usize, f64>,
    shift: f64,
    progress: &dyn Fn(f64) -> bool,
) -> Result<LowestModes, AnalysisError> {
    let n = k.n();
    let op = |x: &[f64], out: &mut [f64]| {
        m.mul_vec(x, out);
        let view = faer::MatMut::from_column_major_slice_mut(out, n, 1);
        llt.solve_in_place(view);
    };

    let max_dim = max_dimension(count, n);
    let b = BLOCK.min(n);
    let mut rng = SplitMix(0x2018_0516);
    // The basis (M-orthonormal columns, stored column-major in one buffer) and the
    // projected matrix H by columns: Op q_c = Σ_i h[c][i] q_i, h[c] as long as the basis
    // when column c was processed.
    let mut basis = Basis::new(n, max_dim + b);
    let mut h: Vec<Vec<f64>> = Vec::with_capacity(max_dim);
    let mut scratch = vec![0.0; n];
    for _ in 0..b {
        let mut w = rng.vector(n);
        if !basis.orthonormalize(&mut w, m, &mut scratch).0 {
            break;
        }
        basis.push(&w);
    }
    let mut applications = 0usize;
    let mut last_check = 0usize;
    let mut processed = 0usize;
    loop {
        // Extend: apply the operator to the next block of unprocessed basis vectors and
        // orthogonalize the block against the basis at once (two matrix products per
        // pass read the basis once for the whole block), then within the block.
        if processed < basis.len() && processed < max_dim {
            let cols = (basis.len() - processed).min(max_dim - processed).min(b);
            let base = basis.len();
            let mut block = vec![0.0; n * cols];
            let mut m_block = vec![0.0; n * cols];
            let mut norm0 = Vec::with_capacity(cols);
            for i in 0..cols {
                let (w, mw) = (
                    &mut block[i * n..(i + 1) * n],
                    &mut m_block[i * n..(i + 1) * n],
                );
                op(basis.column(processed + i), w);
                m.mul_vec(w, mw);
                norm0.push(dot(w, mw).max(0.0).sqrt());
            }
            applications += cols;
            let c = basis.project(0, &mut block, &mut m_block, m);
            for i in 0..cols {
                let w = &mut block[i * n..(i + 1) * n];
                scratch.copy_from_slice(&m_block[i * n..(i + 1) * n]);
                let mut coeffs = c[i * base..(i + 1) * base].to_vec();
                coeffs.extend(basis.project(base, w, &mut scratch, m));
                let (ok, beta) = normalize(w, &scratch, norm0[i]);
                if ok {
                    coeffs.push(beta);
                    basis.push(w);
                } else if basis.len() < n {
                    // The Krylov space is invariant: continue it with a fresh direction
                    // (coefficient 0 in H, so the Arnoldi relation still holds).
                    loop {
                        let mut fresh = rng.vector(n);
                        let (ok, _, _) = basis.orthonormalize(&mut fresh, m, &mut scratch);
                        if ok {
                            coeffs.push(0.0);
                            basis.push(&fresh);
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
            // Ritz vectors X = Q_p Y (n × count): one faer product (blocked, SIMD).
            let yw = faer::Mat::<f64>::from_fn(p, count, |j, col| y[(j, wanted[col])]);
            let mut xq = faer::Mat::<f64>::zeros(n, count);
            faer::linalg::matmul::matmul(
                xq.as_mut(),
                faer::Accum::Replace,
                basis.first(p),
                yw.as_ref(),
                1.0,
                faer::Par::Seq,
            );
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

/// Cholesky factorizations of K − σM, one symbolic analysis (of the union of K's and M's
/// patterns) for every σ.
struct Shifts<'a> {
    k: &'a SparseMatrix,
    m: &'a SparseMatrix,
    symbolic: SymbolicLlt<usize>,
}

impl<'a> Shifts<'a> {
    fn new(k: &'a SparseMatrix, m: &'a SparseMatrix) -> Result<Self, AnalysisError> {
        let pattern = SparseMatrix::combine(1.0, k, 1.0, m);
        let symbolic = SymbolicLlt::try_new(pattern.as_faer().symbolic(), Side::Lower)
            .map_err(|e| AnalysisError::Eigen(format!("symbolic factorization: {e:?}")))?;
        Ok(Shifts { k, m, symbolic })
    }

    /// The factor of K − σM, `None` when it is not positive definite.
    fn at(&self, sigma: f64) -> Option<Llt<usize, f64>> {
        let a = SparseMatrix::combine(1.0, self.k, -sigma, self.m);
        // `combine` keeps the union pattern, so the symbolic factorization applies.
        Llt::try_new_with_symbolic(self.symbolic.clone(), a.as_faer(), Side::Lower).ok()
    }

    /// The factor for the first σ of [`SHIFTS`] that makes K − σM positive definite.
    fn below_spectrum(&self) -> Result<(Llt<usize, f64>, f64), AnalysisError> {
        let (k, m) = (self.k, self.m);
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
        for s in SHIFTS {
            let sigma = -s * rho;
            if let Some(llt) = self.at(sigma) {
                return Ok((llt, sigma));
            }
        }
        Err(AnalysisError::Eigen(format!(
            "no shift down to σ = {:e} makes K − σM positive definite",
            -SHIFTS[SHIFTS.len() - 1] * rho
        )))
    }
}

/// M-orthonormal basis vectors, column-major in one buffer (grown as vectors are added),
/// so that the Gram-Schmidt projections are two matrix-vector products.
struct Basis {
    n: usize,
    data: Vec<f64>,
}

impl Basis {
    fn new(n: usize, capacity: usize) -> Self {
        // The whole basis is reserved at once: address space only, as pages become
        // resident when a vector is written, and no vector is ever moved.
        Basis {
            n,
            data: Vec::with_capacity(n * capacity),
        }
    }

    fn len(&self) -> usize {
        self.data.len() / self.n.max(1)
    }

    fn column(&self, j: usize) -> &[f64] {
        &self.data[j * self.n..(j + 1) * self.n]
    }

    fn push(&mut self, w: &[f64]) {
        self.data.extend_from_slice(w);
    }

    /// The first `p` columns as a faer view (n × p).
    fn first(&self, p: usize) -> faer::MatRef<'_, f64> {
        faer::MatRef::from_column_major_slice(&self.data[..p * self.n], self.n, p)
    }

    /// Block classical Gram-Schmidt, two passes, of the columns of `w` (n × cols,
    /// column-major) against the basis columns `start..`: C = Qᵀ(Mw), w −= Q C. `mw` holds
    /// M w on entry and on return. Returns the summed C (column-major, one column of
    /// ⟨w, q_i⟩_M per column of w).
    fn project(&self, start: usize, w: &mut [f64], mw: &mut [f64], m: &SparseMatrix) -> Vec<f64> {
        let (n, len) = (self.n, self.len());
        let cols = w.len() / n.max(1);
        let rows = len - start;
        let mut total = vec![0.0; rows * cols];
        if rows == 0 {
            return total;
        }
        let q = faer::MatRef::from_column_major_slice(&self.data[start * n..len * n], n, rows);
        let mut c = faer::Mat::<f64>::zeros(rows, cols);
        for _pass in 0..2 {
            let mwv = faer::MatRef::from_column_major_slice(&mw[..], n, cols);
            faer::linalg::matmul::matmul(
                c.as_mut(),
                faer::Accum::Replace,
                q.transpose(),
                mwv,
                1.0,
                faer::Par::Seq,
            );
            let wv = faer::MatMut::from_column_major_slice_mut(&mut w[..], n, cols);
            faer::linalg::matmul::matmul(wv, faer::Accum::Add, q, c.as_ref(), -1.0, faer::Par::Seq);
            for j in 0..cols {
                for i in 0..rows {
                    total[j * rows + i] += c[(i, j)];
                }
                m.mul_vec(&w[j * n..(j + 1) * n], &mut mw[j * n..(j + 1) * n]);
            }
        }
        total
    }

    /// M-orthogonalize w against the whole basis (classical Gram-Schmidt, twice) and
    /// normalize it. Returns (kept, the coefficients ⟨w, q_i⟩_M, the M-norm after
    /// orthogonalization).
    fn orthonormalize(
        &self,
        w: &mut [f64],
        m: &SparseMatrix,
        mw: &mut [f64],
    ) -> (bool, Vec<f64>, f64) {
        m.mul_vec(w, mw);
        let norm0 = dot(w, mw).max(0.0).sqrt();
        let coeffs = self.project(0, w, mw, m);
        let (kept, norm) = normalize(w, mw, norm0);
        (kept, coeffs, norm)
    }
}

/// Normalize an orthogonalized w (`mw` = M w) to unit M-norm. Returns (kept, its M-norm
/// before); `kept` is false when orthogonalization left less than 10⁻¹⁰ of `norm0`, the
/// norm before it: w lay in the span of the basis to rounding.
fn normalize(w: &mut [f64], mw: &[f64], norm0: f64) -> (bool, f64) {
    let norm = dot(w, mw).max(0.0).sqrt();
    if norm.is_nan() || norm <= 1e-10 * norm0 || !norm.is_finite() {
        return (false, norm);
    }
    w.iter_mut().for_each(|v| *v /= norm);
    (true, norm)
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
    let xv = crate::linalg::real_view(x);
    let kr = crate::linalg::times(xv.transpose(), crate::linalg::real_view(&kx));
    let mr = crate::linalg::times(xv.transpose(), crate::linalg::real_view(&mx));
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
    let all = crate::linalg::times(xv, crate::linalg::real_view(&t));
    let mut shapes = DMatrix::<f64>::zeros(n, c);
    let mut omega2 = Vec::with_capacity(c);
    let mut residuals = Vec::with_capacity(c);
    let (mut kp, mut mp) = (vec![0.0; n], vec![0.0; n]);
    let (k_norm, m_norm) = (k.norm_inf(), m.norm_inf());
    for (col, &j) in order.iter().enumerate() {
        let mut phi = all.column(j).into_owned();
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
