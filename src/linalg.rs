//! Dense linear algebra shared by validation, analysis and the exact solution: the system's
//! matrices are nalgebra types (small, readable code), the O(n³) work runs in faer
//! (blocked, parallel: at n = 2000 faer's Cholesky, triangular solves and symmetric eigen
//! take a fraction of a second where nalgebra's unblocked kernels take many seconds).

use faer::linalg::solvers::{Llt, PartialPivLu, Solve};
use faer::{Mat, MatRef, Side};
use nalgebra::DMatrix;
use num_complex::Complex64;

/// nalgebra → faer (a copy).
pub fn to_faer(m: &DMatrix<f64>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// faer → nalgebra (a copy).
pub fn to_nalgebra(m: MatRef<'_, f64>) -> DMatrix<f64> {
    DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
}

/// A faer view of a complex nalgebra matrix, without a copy (both are column-major).
pub fn faer_view(m: &DMatrix<Complex64>) -> MatRef<'_, Complex64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

/// A faer view of a real nalgebra matrix, without a copy (both are column-major).
pub fn real_view(m: &DMatrix<f64>) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

/// out = a · b by faer's sequential product (blocked, SIMD); the caller's thread does
/// the work, so that concurrent runs do not contend for a pool.
pub fn product(out: faer::MatMut<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    faer::linalg::matmul::matmul(out, faer::Accum::Replace, a, b, 1.0, faer::Par::Seq);
}

/// a · b as a new nalgebra matrix (see [`product`]).
pub fn times(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> DMatrix<f64> {
    let mut out = DMatrix::<f64>::zeros(a.nrows(), b.ncols());
    let (r, c) = out.shape();
    product(
        faer::MatMut::from_column_major_slice_mut(out.as_mut_slice(), r, c),
        a,
        b,
    );
    out
}

/// Cholesky factor M = L Lᵀ of a symmetric matrix (its lower triangle is read); `None`
/// when M is not positive definite.
pub fn cholesky(m: &DMatrix<f64>) -> Option<Llt<f64>> {
    to_faer(m).llt(Side::Lower).ok()
}

/// The 1-norm condition number κ₁(A) = ‖A‖₁ ‖A⁻¹‖₁ of a square complex matrix, with
/// ‖A⁻¹‖₁ estimated from its LU factors by Higham's refinement of Hager's method (the
/// estimator behind LAPACK's `zgecon`): a handful of solves, O(n²) each, instead of an
/// SVD (35 s at 4000 × 4000 on two cores). The estimate is a lower bound, in practice
/// within a factor of 3 of the true value; +∞ when the factors are singular.
pub fn condition_1norm(a: MatRef<'_, Complex64>, lu: &PartialPivLu<Complex64>) -> f64 {
    let n = a.nrows();
    if n == 0 {
        return 1.0;
    }
    let norm_a = (0..n)
        .map(|j| a.col(j).iter().map(|z| z.norm()).sum::<f64>())
        .fold(0.0, f64::max);
    let inv_norm = inverse_1norm_estimate(n, lu);
    if !inv_norm.is_finite() {
        return f64::INFINITY;
    }
    norm_a * inv_norm
}

fn col_1norm(x: &Mat<Complex64>) -> f64 {
    x.col(0).iter().map(|z| z.norm()).sum()
}

/// Estimate ‖A⁻¹‖₁ (Higham 1988, Algorithm 4.1, complex form as in LAPACK's `zlacn2`).
fn inverse_1norm_estimate(n: usize, lu: &PartialPivLu<Complex64>) -> f64 {
    let finite = |x: &Mat<Complex64>| {
        x.col(0)
            .iter()
            .all(|z| z.re.is_finite() && z.im.is_finite())
    };
    let mut x = Mat::<Complex64>::from_fn(n, 1, |_, _| Complex64::new(1.0 / n as f64, 0.0));
    lu.solve_in_place(x.as_mut());
    if !finite(&x) {
        return f64::INFINITY;
    }
    let mut est = col_1norm(&x);
    let mut last_j = usize::MAX;
    for _ in 0..5 {
        // ξ = sign(x), z = A⁻ᴴ ξ: the subgradient; move to the unit vector it favours.
        let mut z = Mat::<Complex64>::from_fn(n, 1, |i, _| {
            let v = x[(i, 0)];
            let r = v.norm();
            if r > 0.0 {
                v / r
            } else {
                Complex64::new(1.0, 0.0)
            }
        });
        lu.solve_adjoint_in_place(z.as_mut());
        if !finite(&z) {
            return f64::INFINITY;
        }
        let (j, _) = (0..n).fold((0, f64::NEG_INFINITY), |best, i| {
            let v = z[(i, 0)].norm();
            if v > best.1 {
                (i, v)
            } else {
                best
            }
        });
        if j == last_j {
            break;
        }
        last_j = j;
        x = Mat::<Complex64>::zeros(n, 1);
        x[(j, 0)] = Complex64::new(1.0, 0.0);
        lu.solve_in_place(x.as_mut());
        if !finite(&x) {
            return f64::INFINITY;
        }
        let next = col_1norm(&x);
        if next <= est {
            break;
        }
        est = next;
    }
    // Higham's alternating test vector guards against the rare matrices where the
    // iteration stalls at a poor local maximum.
    let mut alt = Mat::<Complex64>::from_fn(n, 1, |i, _| {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        let denom = if n > 1 { (n - 1) as f64 } else { 1.0 };
        Complex64::new(sign * (1.0 + i as f64 / denom), 0.0)
    });
    lu.solve_in_place(alt.as_mut());
    if !finite(&alt) {
        return f64::INFINITY;
    }
    est.max(2.0 * col_1norm(&alt) / (3.0 * n as f64))
}

/// Systems of fewer DOFs than this gain nothing from faer's thread pool.
pub const PARALLEL_FROM_DOFS: usize = 64;

/// For a process that analyses one system of `n` DOFs (the command line): below
/// [`PARALLEL_FROM_DOFS`] faer runs sequentially, so that the process does not start a
/// thread pool (one thread per CPU, and their wake-ups) for microseconds of work. A server,
/// which keeps its pool, leaves the global setting alone.
pub fn threads_for(n: usize) {
    if n < PARALLEL_FROM_DOFS {
        faer::set_global_parallelism(faer::Par::Seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the exact ‖A⁻¹‖₁ of small matrices (an explicit inverse).
    #[test]
    fn condition_estimate_matches_explicit_inverse() {
        let cases: Vec<Mat<Complex64>> = vec![
            Mat::from_fn(3, 3, |i, j| {
                Complex64::new(
                    [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.0, 0.1, 1e-4]][i][j],
                    0.0,
                )
            }),
            Mat::from_fn(5, 5, |i, j| {
                Complex64::new(1.0 / (i + j + 1) as f64, 0.1 * (i as f64 - j as f64))
            }),
            Mat::from_fn(4, 4, |i, j| {
                if i == j {
                    Complex64::new(1.0, 0.0)
                } else if j == i + 1 {
                    Complex64::new(0.0, 1e3)
                } else {
                    Complex64::new(0.0, 0.0)
                }
            }),
        ];
        for a in cases {
            let n = a.nrows();
            let lu = a.partial_piv_lu();
            let inv = lu.solve(Mat::<Complex64>::identity(n, n));
            let norm1 = |m: MatRef<'_, Complex64>| {
                (0..n)
                    .map(|j| m.col(j).iter().map(|z| z.norm()).sum::<f64>())
                    .fold(0.0, f64::max)
            };
            let exact = norm1(a.as_ref()) * norm1(inv.as_ref());
            let est = condition_1norm(a.as_ref(), &lu);
            assert!(
                est <= exact * (1.0 + 1e-10) && est >= exact / 3.0,
                "estimate {est:e} vs exact {exact:e}"
            );
        }
    }

    #[test]
    fn singular_matrix_is_infinitely_ill_conditioned() {
        let a = Mat::<Complex64>::from_fn(2, 2, |_, _| Complex64::new(1.0, 0.0));
        assert_eq!(
            condition_1norm(a.as_ref(), &a.partial_piv_lu()),
            f64::INFINITY
        );
    }
}
