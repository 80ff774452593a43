//! The first-order mass-matrix form of M q̈ + F q̇ + K q = 0 with y = [q, q̇] (2n states):
//!
//!   blkdiag(I, M) ẏ = f(y) = [q̇, −K q − F q̇],
//!
//! M is not inverted on this form. f is linear, so its Jacobian is f itself applied to v.
//! Products run over the stored non-zeros only (compressed rows), without value-dependent
//! branches: that makes them O(nnz) and lets diffsol's NaN probing find the true sparsity
//! pattern when a sparse backend is used.
//!
//! A small system (up to [`DENSE_ROWS_MAX_DOFS`]) also has the explicit form
//! ẏ = A y = [q̇, −M⁻¹(K q + F q̇)], M⁻¹[K F] from a Cholesky factorization of M, once: with
//! no mass matrix the implicit methods skip the mass product of every Newton iteration (the
//! default machine's direct integration, 4 200 of them, 8 % fewer instructions).

use crate::sparse::SparseMatrix;
use crate::system::SparseSystem;

/// A square matrix by compressed rows: `row_start[i]..row_start[i + 1]` index `cols`/`vals`.
#[derive(Debug, Clone)]
struct Csr {
    row_start: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

impl Csr {
    fn from_sparse(m: &SparseMatrix) -> Csr {
        let mut row_start = vec![0];
        let (mut cols, mut vals) = (Vec::with_capacity(m.nnz()), Vec::with_capacity(m.nnz()));
        let entries = m.entries_by_row();
        let mut next = 0;
        for i in 0..m.n() {
            while next < entries.len() && entries[next].0 == i {
                cols.push(entries[next].1);
                vals.push(entries[next].2);
                next += 1;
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

/// Systems of at most this many DOFs also hold their rows dense: the rhs and the mass then
/// run over contiguous rows with no column indices (the default machine's direct
/// integration applies them some 8 000 times).
const DENSE_ROWS_MAX_DOFS: usize = 64;

/// Row-major copies of a small system's operators.
#[derive(Debug, Clone)]
struct DenseRows {
    /// [K F], n × 2n: row i dotted with y = [q, q̇] is (K q + F q̇)_i.
    kf: Vec<f64>,
    /// M, n × n.
    m: Vec<f64>,
    /// −M⁻¹[K F], n × 2n by columns: q̈ of the explicit form is Σ_j y_j · column j; `None`
    /// when the Cholesky factorization of M breaks down (M not positive definite).
    explicit: Option<Vec<f64>>,
    /// How `explicit` is applied ([`column_sum_for`] n).
    column_sum: ColumnSum,
}

impl DenseRows {
    fn new(n: usize, m: &Csr, f: &Csr, k: &Csr) -> DenseRows {
        let (mut kf, mut md) = (vec![0.0; 2 * n * n], vec![0.0; n * n]);
        let scatter = |a: &Csr, out: &mut [f64], width: usize, offset: usize| {
            for i in 0..n {
                for e in a.row_start[i]..a.row_start[i + 1] {
                    out[width * i + offset + a.cols[e]] += a.vals[e];
                }
            }
        };
        scatter(k, &mut kf, 2 * n, 0);
        scatter(f, &mut kf, 2 * n, n);
        scatter(m, &mut md, n, 0);
        let explicit = nalgebra::DMatrix::from_row_slice(n, n, &md)
            .cholesky()
            .map(|chol| {
                let x = chol.solve(&nalgebra::DMatrix::from_row_slice(n, 2 * n, &kf));
                x.iter().map(|v| -v).collect::<Vec<f64>>()
            })
            .filter(|columns| columns.iter().all(|v| v.is_finite()));
        DenseRows {
            kf,
            m: md,
            explicit,
            column_sum: column_sum_for(n),
        }
    }
}

/// out = Σ_j y_j · column j of an n × 2n matrix stored by columns: the explicit form's q̈.
type ColumnSum = fn(columns: &[f64], y: &[f64], out: &mut [f64]);

/// [`ColumnSum`] at a fixed n: the n sums stay in registers while the columns stream by.
/// Each sum runs in the order of a row-by-row dot product and from its start, −0.0 (f64's
/// `Sum`): the bits of `dot`, in a third of its instructions (the default machine's
/// direct integration applies the explicit form ~4 200 times).
fn column_sum<const N: usize>(columns: &[f64], y: &[f64], out: &mut [f64]) {
    let mut acc = [0.0; N];
    column_sum_any(columns, y, &mut acc);
    out.copy_from_slice(&acc);
}

/// [`ColumnSum`] at any n (inlined into [`column_sum`], where n is a constant).
#[inline(always)]
fn column_sum_any(columns: &[f64], y: &[f64], out: &mut [f64]) {
    out.fill(-0.0);
    for (column, &yj) in columns.chunks_exact(out.len()).zip(y) {
        for (a, &c) in out.iter_mut().zip(column) {
            *a += c * yj;
        }
    }
}

/// The [`ColumnSum`] for n.
fn column_sum_for(n: usize) -> ColumnSum {
    match n {
        1 => column_sum::<1>,
        2 => column_sum::<2>,
        3 => column_sum::<3>,
        4 => column_sum::<4>,
        5 => column_sum::<5>,
        6 => column_sum::<6>,
        7 => column_sum::<7>,
        8 => column_sum::<8>,
        _ => column_sum_any,
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// The operators of the first-order form, shared by the rhs, its Jacobian and the mass.
#[derive(Debug, Clone)]
pub(super) struct FirstOrderForm {
    n: usize,
    m: Csr,
    f: Csr,
    k: Csr,
    /// Up to [`DENSE_ROWS_MAX_DOFS`].
    dense: Option<DenseRows>,
}

impl FirstOrderForm {
    pub(super) fn new(sys: &SparseSystem) -> FirstOrderForm {
        let n = sys.dofs();
        let (m, f, k) = (
            Csr::from_sparse(&sys.m),
            Csr::from_sparse(&sys.f),
            Csr::from_sparse(&sys.k),
        );
        let dense = (n <= DENSE_ROWS_MAX_DOFS).then(|| DenseRows::new(n, &m, &f, &k));
        FirstOrderForm { n, m, f, k, dense }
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
        if let Some(d) = &self.dense {
            for (o, row) in ov.iter_mut().zip(d.kf.chunks_exact(2 * n)) {
                *o = -dot(row, x);
            }
            return;
        }
        for (i, o) in ov.iter_mut().enumerate() {
            *o = -self.k.row_dot(i, xq) - self.f.row_dot(i, xv);
        }
    }

    /// Whether the system has the explicit form ẏ = A y (see the module docs).
    pub(super) fn has_explicit(&self) -> bool {
        self.dense.as_ref().is_some_and(|d| d.explicit.is_some())
    }

    /// out = A x = [x_v, −M⁻¹(K x_q + F x_v)], the explicit form's rhs and its Jacobian's
    /// product; [`Self::apply`] for a system without it.
    pub(super) fn apply_explicit(&self, x: &[f64], out: &mut [f64]) {
        let Some((columns, sum)) = self
            .dense
            .as_ref()
            .and_then(|d| Some((d.explicit.as_ref()?, d.column_sum)))
        else {
            return self.apply(x, out);
        };
        let n = self.n;
        let (oq, ov) = out.split_at_mut(n);
        oq.copy_from_slice(&x[n..]);
        sum(columns, x, ov);
    }

    /// ẏ at y: [q̇, M⁻¹(−K q − F q̇)]. diffsol starts a mass-matrix problem from f(y) as if
    /// it were ẏ, which is off by M; for a heavy system (M of 100 kg against K of 1e6 N/m)
    /// BDF's first difference is then so wrong that its step shrinks to nothing at t = 0.
    /// The start is corrected with this rate (docs/model.md §7). M is symmetric positive
    /// definite, so conjugate gradients with a Jacobi preconditioner over the stored
    /// non-zeros solve it in O(nnz) per iteration, with no dense work.
    pub(super) fn initial_rate(&self, y: &[f64]) -> Vec<f64> {
        let n = self.n;
        let mut rate = vec![0.0; 2 * n];
        self.apply(y, &mut rate);
        let b = rate[n..].to_vec();
        let diag: Vec<f64> = (0..n)
            .map(|i| {
                let r = self.m.row_start[i]..self.m.row_start[i + 1];
                self.m.cols[r.clone()]
                    .iter()
                    .zip(&self.m.vals[r])
                    .find(|(&j, _)| j == i)
                    .map_or(1.0, |(_, &v)| if v > 0.0 { v } else { 1.0 })
            })
            .collect();
        let b_norm = dot(&b, &b).sqrt();
        let mut x: Vec<f64> = b.iter().zip(&diag).map(|(b, d)| b / d).collect();
        if b_norm == 0.0 {
            rate[n..].copy_from_slice(&x);
            return rate;
        }
        let mx = |x: &[f64]| (0..n).map(|i| self.m.row_dot(i, x)).collect::<Vec<f64>>();
        let mut r: Vec<f64> = b.iter().zip(mx(&x)).map(|(b, m)| b - m).collect();
        let mut z: Vec<f64> = r.iter().zip(&diag).map(|(r, d)| r / d).collect();
        let mut p = z.clone();
        let mut rz = dot(&r, &z);
        for _ in 0..(2 * n + 20) {
            if dot(&r, &r).sqrt() <= 1e-14 * b_norm {
                break;
            }
            let mp = mx(&p);
            let pmp = dot(&p, &mp);
            if pmp.is_nan() || pmp <= 0.0 {
                break;
            }
            let alpha = rz / pmp;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * mp[i];
                z[i] = r[i] / diag[i];
            }
            let rz_next = dot(&r, &z);
            let beta = rz_next / rz;
            rz = rz_next;
            for i in 0..n {
                p[i] = z[i] + beta * p[i];
            }
        }
        if x.iter().all(|v| v.is_finite()) {
            rate[n..].copy_from_slice(&x);
        }
        rate
    }

    /// The first step for a method of order `order`, by the rule diffsol applies (Hairer,
    /// Nørsett and Wanner I, §II.4) but on the true rates of `initial_rate`, in diffsol's
    /// weighted RMS norm (weights atol + rtol |y0|).
    /// `f0` is `initial_rate(y0)`, which the caller already has.
    pub(super) fn initial_step(
        &self,
        y0: &[f64],
        f0: &[f64],
        rtol: f64,
        atol: f64,
        order: usize,
    ) -> f64 {
        let norm = |v: &[f64]| {
            let s: f64 = v
                .iter()
                .zip(y0)
                .map(|(v, y)| (v / (atol + rtol * y.abs())).powi(2))
                .sum();
            (s / v.len() as f64).sqrt()
        };
        let (d0, d1) = (norm(y0), norm(f0));
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        let y1: Vec<f64> = y0.iter().zip(f0).map(|(y, f)| y + h0 * f).collect();
        let f1 = self.initial_rate(&y1);
        let df: Vec<f64> = f1.iter().zip(f0).map(|(a, b)| a - b).collect();
        let d2 = norm(&df) / h0;
        let max_d = d1.max(d2);
        let h1 = if max_d < 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / max_d).powf(1.0 / (1.0 + order as f64))
        };
        (100.0 * h0).min(h1)
    }

    /// out = blkdiag(I, M) v + β out (diffsol's mass gemv convention).
    pub(super) fn mass_gemv(&self, v: &[f64], beta: f64, out: &mut [f64]) {
        let n = self.n;
        let (vq, vv) = v.split_at(n);
        let (oq, ov) = out.split_at_mut(n);
        let m_row = |i: usize| match &self.dense {
            Some(d) => dot(&d.m[n * i..n * (i + 1)], vv),
            None => self.m.row_dot(i, vv),
        };
        // β = 0 must overwrite rather than scale: `out` may hold anything, NaN included.
        if beta == 0.0 {
            oq.copy_from_slice(vq);
            for (i, o) in ov.iter_mut().enumerate() {
                *o = m_row(i);
            }
        } else {
            for (o, &x) in oq.iter_mut().zip(vq) {
                *o = x + beta * *o;
            }
            for (i, o) in ov.iter_mut().enumerate() {
                *o = m_row(i) + beta * *o;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::system::LinearSystem;
    use nalgebra::DMatrix;

    /// A coupled 3-DOF system from its M, F, K by rows.
    fn three_dofs(m: [f64; 9], f: [f64; 9], k: [f64; 9]) -> LinearSystem {
        LinearSystem {
            sparse: None,
            coordinates: vec!["a".into(), "b".into(), "c".into()],
            m: DMatrix::from_row_slice(3, 3, &m),
            f: DMatrix::from_row_slice(3, 3, &f),
            k: DMatrix::from_row_slice(3, 3, &k),
        }
    }

    #[test]
    fn initial_rate_solves_the_mass() {
        // M a = −K q − F v for a coupled 3 × 3 system, checked by multiplying back.
        let sys = three_dofs(
            [200.0, 30.0, 0.0, 30.0, 50.0, 5.0, 0.0, 5.0, 1.0],
            [0.3, -0.1, 0.0, -0.1, 0.2, 0.0, 0.0, 0.0, 0.1],
            [4e6, -1e6, 0.0, -1e6, 2e6, -1e5, 0.0, -1e5, 1e5],
        );
        let form = FirstOrderForm::new(&sys.to_sparse());
        let y = [1.0, -0.5, 0.25, 2.0, 0.0, -1.0];
        let rate = form.initial_rate(&y);
        assert_eq!(&rate[..3], &y[3..]);
        let mut f = [0.0; 6];
        form.apply(&y, &mut f);
        let ma = &sys.m * nalgebra::DVector::from_column_slice(&rate[3..]);
        for i in 0..3 {
            assert!(
                (ma[i] - f[3 + i]).abs() <= 1e-12 * f[3 + i].abs().max(1.0),
                "{ma} vs {f:?}"
            );
        }
    }

    /// The explicit form summed column by column gives the bits of row-by-row dot
    /// products (the order of each row's additions and its start, −0.0, are kept), also
    /// where a row sums to zero: the direct solution does not change with the layout.
    #[test]
    fn the_explicit_form_has_the_bits_of_row_dot_products() {
        let sys = three_dofs(
            [200.0, 30.0, 0.0, 30.0, 50.0, 0.0, 0.0, 0.0, 1.0],
            [0.3, -0.1, 0.0, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0],
            [4e6, -1e6, 0.0, -1e6, 2e6, 0.0, 0.0, 0.0, 0.0],
        );
        let form = FirstOrderForm::new(&sys.to_sparse());
        let columns = form
            .dense
            .as_ref()
            .and_then(|d| d.explicit.clone())
            .expect("explicit");
        let n = 3;
        for y in [
            [1.0, -0.5, 0.25, 2.0, 0.0, -1.0],
            [1e-3, 7.0, -0.0, -3.5, 1e5, 0.0],
            // Every product of the decoupled row −0.0: the sum keeps the sign of its start.
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        ] {
            let mut a = [0.0; 6];
            form.apply_explicit(&y, &mut a);
            for i in 0..n {
                let row: Vec<f64> = (0..2 * n).map(|j| columns[j * n + i]).collect();
                assert_eq!(
                    a[n + i].to_bits(),
                    dot(&row, &y).to_bits(),
                    "row {i} of {y:?}"
                );
            }
            // The third coordinate is decoupled: its rate is a signed zero, as before.
            assert_eq!(a[n + 2], 0.0);
        }
    }

    /// The explicit form's rates are M⁻¹ of the mass-matrix form's: checked by multiplying
    /// back. Without a positive definite M there is no explicit form.
    #[test]
    fn the_explicit_form_applies_the_inverse_mass() {
        let mut sys = three_dofs(
            [200.0, 30.0, 0.0, 30.0, 50.0, 5.0, 0.0, 5.0, 1.0],
            [0.3, -0.1, 0.0, 0.2, 0.2, 0.0, 0.0, 0.4, 0.1],
            [4e6, -1e6, 0.0, -1e6, 2e6, -1e5, 0.0, -1e5, 1e5],
        );
        let form = FirstOrderForm::new(&sys.to_sparse());
        assert!(form.has_explicit());
        let y = [1.0, -0.5, 0.25, 2.0, 0.0, -1.0];
        let (mut a, mut f) = ([0.0; 6], [0.0; 6]);
        form.apply_explicit(&y, &mut a);
        form.apply(&y, &mut f);
        assert_eq!(&a[..3], &y[3..]);
        let ma = &sys.m * nalgebra::DVector::from_column_slice(&a[3..]);
        for i in 0..3 {
            assert!(
                (ma[i] - f[3 + i]).abs() <= 1e-12 * f[3 + i].abs().max(1.0),
                "{ma} vs {f:?}"
            );
        }
        sys.m[(2, 2)] = -1.0;
        let form = FirstOrderForm::new(&sys.to_sparse());
        assert!(!form.has_explicit());
        form.apply_explicit(&y, &mut a);
        form.apply(&y, &mut f);
        assert_eq!(a, f);
    }

    #[test]
    fn apply_and_mass_match_dense_products() {
        let sys = LinearSystem {
            sparse: None,
            coordinates: vec!["a".into(), "b".into()],
            m: DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]),
            f: DMatrix::from_row_slice(2, 2, &[0.3, -0.1, -0.1, 0.2]),
            k: DMatrix::from_row_slice(2, 2, &[5.0, -2.0, -2.0, 3.0]),
        };
        let form = FirstOrderForm::new(&sys.to_sparse());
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
