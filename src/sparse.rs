//! Sparse square matrices by compressed columns (faer's `SparseColMat`): how M, F and K of a
//! large system are held and multiplied on the large-n path, in O(nnz) memory and work.
//! Built from the request's triplets (repeated positions summed, explicit zeros dropped) or
//! from a dense matrix.

use faer::sparse::{SparseColMat, SparseColMatRef, Triplet};
use nalgebra::DMatrix;

/// An n × n sparse matrix.
#[derive(Debug, Clone)]
pub struct SparseMatrix {
    inner: SparseColMat<usize, f64>,
}

/// Equal when the same entries are stored with the same values.
impl PartialEq for SparseMatrix {
    fn eq(&self, other: &Self) -> bool {
        self.n() == other.n() && self.entries().eq(other.entries())
    }
}

impl SparseMatrix {
    /// From (row, column, value) entries; repeated positions are summed and entries that sum
    /// to exactly zero are dropped. Indices must be below n (checked by the caller).
    ///
    /// # Panics
    /// When an index is out of range (a programming error: the request is validated first).
    pub fn from_triplets(n: usize, entries: impl IntoIterator<Item = (usize, usize, f64)>) -> Self {
        let triplets: Vec<Triplet<usize, usize, f64>> = entries
            .into_iter()
            .map(|(i, j, v)| Triplet::new(i, j, v))
            .collect();
        let summed = SparseColMat::try_new_from_triplets(n, n, &triplets)
            .expect("triplet indices are validated before assembly");
        // Drop the positions whose sum is exactly zero (a pattern entry with no value).
        let s = summed.as_ref();
        let mut kept = Vec::with_capacity(s.compute_nnz());
        for j in 0..n {
            for (i, &v) in s.row_idx_of_col(j).zip(s.val_of_col(j)) {
                if v != 0.0 {
                    kept.push(Triplet::new(i, j, v));
                }
            }
        }
        SparseMatrix {
            inner: SparseColMat::try_new_from_triplets(n, n, &kept)
                .expect("indices of a valid matrix"),
        }
    }

    /// The non-zeros of a dense square matrix.
    pub fn from_dense(m: &DMatrix<f64>) -> Self {
        let n = m.nrows();
        let mut entries = Vec::new();
        for j in 0..m.ncols() {
            for i in 0..n {
                if m[(i, j)] != 0.0 {
                    entries.push((i, j, m[(i, j)]));
                }
            }
        }
        Self::from_triplets(n, entries)
    }

    /// The n × n identity.
    pub fn identity(n: usize) -> Self {
        Self::from_triplets(n, (0..n).map(|i| (i, i, 1.0)))
    }

    /// The dimension n.
    pub fn n(&self) -> usize {
        self.inner.nrows()
    }

    /// Stored non-zeros.
    pub fn nnz(&self) -> usize {
        self.inner.as_ref().compute_nnz()
    }

    /// The faer view (for factorizations).
    pub fn as_faer(&self) -> SparseColMatRef<'_, usize, f64> {
        self.inner.as_ref()
    }

    /// Entry (i, j), zero when not stored.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.inner.get(i, j).copied().unwrap_or(0.0)
    }

    /// Every stored entry as (row, column, value), column by column.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let s = self.inner.as_ref();
        (0..self.n()).flat_map(move |j| {
            s.row_idx_of_col(j)
                .zip(s.val_of_col(j))
                .map(move |(i, &v)| (i, j, v))
        })
    }

    /// Every stored entry sorted by row, then column (the order responses carry).
    pub fn entries_by_row(&self) -> Vec<(usize, usize, f64)> {
        let mut e: Vec<_> = self.entries().collect();
        e.sort_by_key(|&(i, j, _)| (i, j));
        e
    }

    /// out = A x.
    pub fn mul_vec(&self, x: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        self.mul_add(1.0, x, out);
    }

    /// out += α A x.
    pub fn mul_add(&self, alpha: f64, x: &[f64], out: &mut [f64]) {
        let s = self.inner.as_ref();
        let (col_ptr, row_idx, val) = (s.col_ptr(), s.row_idx(), s.val());
        for (j, &xj) in x.iter().enumerate() {
            if xj == 0.0 {
                continue;
            }
            let a = alpha * xj;
            for p in col_ptr[j]..col_ptr[j + 1] {
                out[row_idx[p]] += val[p] * a;
            }
        }
    }

    /// A x as a new vector.
    pub fn times(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.n()];
        self.mul_vec(x, &mut out);
        out
    }

    /// α A + β B on the union of the two patterns.
    pub fn combine(alpha: f64, a: &SparseMatrix, beta: f64, b: &SparseMatrix) -> SparseMatrix {
        let n = a.n();
        let entries = a
            .entries()
            .map(|(i, j, v)| (i, j, alpha * v))
            .chain(b.entries().map(|(i, j, v)| (i, j, beta * v)));
        // Keep the union pattern even where values cancel: a factorization of the sum
        // reuses it for every coefficient.
        let triplets: Vec<Triplet<usize, usize, f64>> =
            entries.map(|(i, j, v)| Triplet::new(i, j, v)).collect();
        SparseMatrix {
            inner: SparseColMat::try_new_from_triplets(n, n, &triplets)
                .expect("indices of valid matrices"),
        }
    }

    /// The dense copy (small systems only).
    pub fn to_dense(&self) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(self.n(), self.n());
        for (i, j, v) in self.entries() {
            m[(i, j)] += v;
        }
        m
    }

    /// Largest |entry|.
    pub fn amax(&self) -> f64 {
        self.inner.val().iter().fold(0.0, |a, v| a.max(v.abs()))
    }

    /// ‖A‖_∞, the largest absolute row sum.
    pub fn norm_inf(&self) -> f64 {
        let mut rows = vec![0.0f64; self.n()];
        for (i, _, v) in self.entries() {
            rows[i] += v.abs();
        }
        rows.into_iter().fold(0.0, f64::max)
    }

    /// The diagonal.
    pub fn diagonal(&self) -> Vec<f64> {
        (0..self.n()).map(|i| self.get(i, i)).collect()
    }

    /// Positions (i, j) whose mirror differs by more than `tol` (at most `limit` of them).
    pub fn asymmetries(&self, tol: f64, limit: usize) -> Vec<(usize, usize, f64, f64)> {
        let mut out = Vec::new();
        for (i, j, v) in self.entries() {
            if i < j || (i > j && self.inner.get(j, i).is_none()) {
                let mirror = self.get(j, i);
                let (lo, hi) = if i < j { (i, j) } else { (j, i) };
                if (v - mirror).abs() > tol {
                    let (a, b) = if i < j { (v, mirror) } else { (mirror, v) };
                    out.push((lo, hi, a, b));
                    if out.len() >= limit {
                        break;
                    }
                }
            }
        }
        out
    }

    /// Whether any entry lies off the diagonal.
    pub fn off_diagonal_entries(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.entries()
            .filter(|&(i, j, _)| i != j)
            .map(|(i, j, _)| (i, j))
    }
}

/// x · y.
pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

/// ‖x‖₂.
pub fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triplets_sum_and_products_match_dense() {
        let s = SparseMatrix::from_triplets(
            3,
            [
                (0, 0, 2.0),
                (0, 0, 1.0),
                (1, 2, -1.0),
                (2, 1, -1.0),
                (2, 2, 4.0),
                (1, 0, 0.0),
            ],
        );
        assert_eq!(s.nnz(), 4, "repeated summed, zero dropped");
        let d = s.to_dense();
        assert_eq!(d[(0, 0)], 3.0);
        let x = [1.0, 2.0, -3.0];
        let y = s.times(&x);
        let yd = &d * nalgebra::DVector::from_column_slice(&x);
        for i in 0..3 {
            assert!((y[i] - yd[i]).abs() < 1e-15);
        }
        assert!(s.asymmetries(0.0, 10).is_empty());
        let a = SparseMatrix::from_triplets(2, [(0, 1, 1.0)]);
        assert_eq!(a.asymmetries(0.0, 10), vec![(0, 1, 1.0, 0.0)]);
        let c = SparseMatrix::combine(2.0, &s, -1.0, &SparseMatrix::identity(3));
        assert_eq!(c.get(0, 0), 5.0);
        assert_eq!(c.get(1, 1), -1.0);
        assert_eq!(SparseMatrix::from_dense(&d), s);
    }
}
