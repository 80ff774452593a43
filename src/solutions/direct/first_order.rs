//! The first-order mass-matrix form of M q̈ + F q̇ + K q = 0 with y = [q, q̇] (2n states):
//!
//!   blkdiag(I, M) ẏ = f(y) = [q̇, −K q − F q̇],
//!
//! M is never inverted. f is linear, so its Jacobian is f itself applied to v. Products run
//! over the stored non-zeros only (compressed rows), without value-dependent branches:
//! that makes them O(nnz) and lets diffsol's NaN probing find the true sparsity pattern when
//! a sparse backend is used.

use crate::system::LinearSystem;
use nalgebra::DMatrix;

/// A square matrix by compressed rows: `row_start[i]..row_start[i + 1]` index `cols`/`vals`.
#[derive(Debug, Clone)]
struct Csr {
    row_start: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

impl Csr {
    fn from_dense(m: &DMatrix<f64>) -> Csr {
        let mut row_start = vec![0];
        let (mut cols, mut vals) = (Vec::new(), Vec::new());
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                if m[(i, j)] != 0.0 {
                    cols.push(j);
                    vals.push(m[(i, j)]);
                }
            }
            row_start.push(cols.len());
        }
        Csr {
            row_start,
            cols,
            vals,
        }
    }

    /// Σ_j a_ij x_j for row i.
    #[inline]
    fn row_dot(&self, i: usize, x: &[f64]) -> f64 {
        let r = self.row_start[i]..self.row_start[i + 1];
        self.cols[r.clone()]
            .iter()
            .zip(&self.vals[r])
            .map(|(&j, &a)| a * x[j])
            .sum()
    }

    fn nnz(&self) -> usize {
        self.vals.len()
    }
}

/// The operators of the first-order form, shared by the rhs, its Jacobian and the mass.
#[derive(Debug, Clone)]
pub(super) struct FirstOrderForm {
    n: usize,
    m: Csr,
    f: Csr,
    k: Csr,
}

impl FirstOrderForm {
    pub(super) fn new(sys: &LinearSystem) -> FirstOrderForm {
        FirstOrderForm {
            n: sys.dofs(),
            m: Csr::from_dense(&sys.m),
            f: Csr::from_dense(&sys.f),
            k: Csr::from_dense(&sys.k),
        }
    }

    /// Number of states 2n.
    pub(super) fn nstates(&self) -> usize {
        2 * self.n
    }

    /// Fraction of non-zeros of the 2n × 2n Newton matrix blkdiag(I, M) − hγ J (upper
    /// bound): decides between the dense and the sparse backend.
    pub(super) fn newton_density(&self) -> f64 {
        let n = self.n as f64;
        let nnz = self.n + self.n + self.k.nnz() + self.m.nnz() + self.f.nnz();
        nnz as f64 / (4.0 * n * n)
    }

    /// out = f(x) = [x_v, −K x_q − F x_v]; also the Jacobian-vector product (f is linear).
    pub(super) fn apply(&self, x: &[f64], out: &mut [f64]) {
        let n = self.n;
        let (xq, xv) = x.split_at(n);
        let (oq, ov) = out.split_at_mut(n);
        oq.copy_from_slice(xv);
        for (i, o) in ov.iter_mut().enumerate() {
            *o = -self.k.row_dot(i, xq) - self.f.row_dot(i, xv);
        }
    }

    /// out = blkdiag(I, M) v + β out (diffsol's mass gemv convention).
    pub(super) fn mass_gemv(&self, v: &[f64], beta: f64, out: &mut [f64]) {
        let n = self.n;
        let (vq, vv) = v.split_at(n);
        let (oq, ov) = out.split_at_mut(n);
        // β = 0 must overwrite rather than scale: `out` may hold anything, NaN included.
        if beta == 0.0 {
            oq.copy_from_slice(vq);
            for (i, o) in ov.iter_mut().enumerate() {
                *o = self.m.row_dot(i, vv);
            }
        } else {
            for (o, &x) in oq.iter_mut().zip(vq) {
                *o = x + beta * *o;
            }
            for (i, o) in ov.iter_mut().enumerate() {
                *o = self.m.row_dot(i, vv) + beta * *o;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apply_and_mass_match_dense_products() {
        let sys = LinearSystem {
            coordinates: vec!["a".into(), "b".into()],
            m: DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
            f: DMatrix::from_row_slice(2, 2, &[0.3, -0.1, -0.1, 0.2]),
            k: DMatrix::from_row_slice(2, 2, &[5.0, -2.0, -2.0, 3.0]),
        };
        let form = FirstOrderForm::new(&sys);
        let x = [1.0, -2.0, 0.5, 0.25];
        let mut out = [0.0; 4];
        form.apply(&x, &mut out);
        // −K q − F v by hand.
        let expect = [
            0.5,
            0.25,
            -(5.0 * 1.0 - 2.0 * -2.0) - (0.3 * 0.5 - 0.1 * 0.25),
            -(-2.0 * 1.0 + 3.0 * -2.0) - (-0.1 * 0.5 + 0.2 * 0.25),
        ];
        for (a, b) in out.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        }
        let mut y = [1.0, 1.0, 1.0, 1.0];
        form.mass_gemv(&x, 2.0, &mut y);
        let expect = [
            3.0,
            0.0,
            2.0 * 0.5 + 0.5 * 0.25 + 2.0,
            0.5 * 0.5 + 0.25 + 2.0,
        ];
        for (a, b) in y.iter().zip(expect) {
            assert!((a - b).abs() < 1e-15, "{a} vs {b}");
        }
    }
}
