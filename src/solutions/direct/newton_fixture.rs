//! The Newton matrix of a small coupled system, for the tests of the block eliminations
//! (`block_lu`, `dense_block_lu`).

use diffsol::{Matrix, Vector};
use diffsol_la::LinearSolver;
use nalgebra::{DMatrix, DVector};

/// N = [[I, −cI], [cK, M + cF]] for a coupled 3-DOF system with non-symmetric F.
pub(super) fn newton(c: f64) -> DMatrix<f64> {
    let m = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 3.0]);
    let f = DMatrix::from_row_slice(3, 3, &[0.3, -0.2, 0.0, 0.1, 0.2, 0.0, 0.0, 0.4, 0.1]);
    let k = DMatrix::from_row_slice(3, 3, &[5.0, -2.0, 0.0, -2.0, 3.0, -1.0, 0.0, -1.0, 1.0]);
    let mut a = DMatrix::zeros(6, 6);
    for i in 0..3 {
        a[(i, i)] = 1.0;
        a[(i, 3 + i)] = -c;
    }
    a.view_mut((3, 0), (3, 3)).copy_from(&(k * c));
    a.view_mut((3, 3), (3, 3)).copy_from(&(m + f * c));
    a
}

/// N = [[I, −cI], [cK, M + cF]] for a coupled n-DOF chain (M, K tridiagonal, F
/// non-symmetric), for solvers that take another path above some order.
pub(super) fn newton_of(n: usize, c: f64) -> DMatrix<f64> {
    let band = |diag: f64, upper: f64, lower: f64| {
        DMatrix::from_fn(n, n, |i, j| match j as isize - i as isize {
            0 => diag + 0.1 * i as f64,
            1 => upper,
            -1 => lower,
            _ => 0.0,
        })
    };
    let (m, f, k) = (
        band(2.0, 0.5, 0.5),
        band(0.3, -0.2, 0.1),
        band(5.0, -2.0, -2.0),
    );
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    for i in 0..n {
        a[(i, i)] = 1.0;
        a[(i, n + i)] = -c;
    }
    a.view_mut((n, 0), (n, n)).copy_from(&(k * c));
    a.view_mut((n, n), (n, n)).copy_from(&(m + f * c));
    a
}

/// `solver`, set to the matrix `a`, solves a x = b and aᵀ x = b: residuals below 1e-12.
pub(super) fn assert_solves<M, S>(solver: &S, a: &DMatrix<f64>, ctx: M::C)
where
    M: Matrix<T = f64>,
    S: LinearSolver<M>,
{
    let pattern = [1.0, -2.0, 0.5, 3.0, 0.0, -1.5];
    let b = DVector::from_fn(a.nrows(), |i, _| {
        pattern[i % pattern.len()] + 0.01 * i as f64
    });
    for transpose in [false, true] {
        let mut x = M::V::from_slice(b.as_slice(), ctx.clone());
        if transpose {
            solver.solve_transpose_in_place(&mut x).unwrap();
        } else {
            solver.solve_in_place(&mut x).unwrap();
        }
        let x = DVector::from_vec(x.clone_as_vec());
        let r = if transpose {
            a.transpose() * &x
        } else {
            a * &x
        } - &b;
        assert!(r.amax() < 1e-12, "transpose {transpose}: residual {r}");
    }
}
