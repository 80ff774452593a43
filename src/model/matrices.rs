//! The `matrices` model: any linear second-order system M·q̈ + F·q̇ + K·q = 0.

use super::bounds;
use crate::error::{Checker, Violation};
use crate::sparse::SparseMatrix;
use crate::system::{LinearSystem, SparseSystem, DENSE_COPY_MAX_DOFS};
use nalgebra::DMatrix;
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// M, F and K, each dense (an array of rows) or sparse (triplets), with one name per
/// coordinate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatricesModel {
    /// Coordinate names, unique, in matrix order.
    #[schemars(length(min = 1), extend("uniqueItems" = true), inner(length(min = 1)))]
    pub coordinates: Vec<String>,
    /// Mass matrix, n×n, symmetric positive definite.
    #[serde(rename = "M")]
    pub m: Matrix,
    /// Damping matrix, n×n.
    #[serde(rename = "F")]
    pub f: Matrix,
    /// Stiffness matrix, n×n.
    #[serde(rename = "K")]
    pub k: Matrix,
}

/// An n×n matrix, n the number of coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Matrix {
    /// Dense: n rows of n numbers.
    #[schemars(transform = bounds::finite)]
    Dense(Vec<Vec<f64>>),
    /// Sparse, in coordinate (triplet) form: what large models are sent as.
    Triplets(Triplets),
}

/// Entry (rows\[k\], cols\[k\]) = values\[k\], indices from 0 in coordinate order; entries not
/// listed are zero and repeated positions are summed (the usual COO convention). Both
/// triangles of a symmetric matrix are listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Triplets {
    /// Row index of each entry, from 0.
    #[serde(deserialize_with = "bounds::whole_vec")]
    #[schemars(inner(range(max = u64::MAX)))]
    pub rows: Vec<usize>,
    /// Column index of each entry, from 0.
    #[serde(deserialize_with = "bounds::whole_vec")]
    #[schemars(inner(range(max = u64::MAX)))]
    pub cols: Vec<usize>,
    /// The entries.
    #[schemars(transform = bounds::finite)]
    pub values: Vec<f64>,
}

/// By the JSON type: an array is the dense form, an object the triplets. (An untagged
/// derive would try both and say only "did not match any variant", losing the pointer.)
impl<'de> Deserialize<'de> for Matrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::value::{MapAccessDeserializer, SeqAccessDeserializer};
        use serde::de::{MapAccess, SeqAccess, Visitor};
        struct MatrixVisitor;
        impl<'de> Visitor<'de> for MatrixVisitor {
            type Value = Matrix;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a matrix: an array of rows, or an object {\"rows\", \"cols\", \"values\"}",
                )
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<Matrix, A::Error> {
                Vec::<Vec<f64>>::deserialize(SeqAccessDeserializer::new(seq)).map(Matrix::Dense)
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Matrix, A::Error> {
                Triplets::deserialize(MapAccessDeserializer::new(map)).map(Matrix::Triplets)
            }
        }
        d.deserialize_any(MatrixVisitor)
    }
}

impl Matrix {
    /// The dense form of `m` (what responses carry for small systems).
    pub fn dense(m: &DMatrix<f64>) -> Matrix {
        Matrix::Dense(
            (0..m.nrows())
                .map(|i| m.row(i).iter().copied().collect())
                .collect(),
        )
    }

    /// The non-zeros of `m` by rows.
    pub fn triplets(m: &DMatrix<f64>) -> Matrix {
        let mut t = Triplets {
            rows: Vec::new(),
            cols: Vec::new(),
            values: Vec::new(),
        };
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                if m[(i, j)] != 0.0 {
                    t.rows.push(i);
                    t.cols.push(j);
                    t.values.push(m[(i, j)]);
                }
            }
        }
        Matrix::Triplets(t)
    }

    /// The non-zeros of a sparse matrix by rows.
    pub fn from_sparse(m: &SparseMatrix) -> Matrix {
        let entries = m.entries_by_row();
        Matrix::Triplets(Triplets {
            rows: entries.iter().map(|e| e.0).collect(),
            cols: entries.iter().map(|e| e.1).collect(),
            values: entries.iter().map(|e| e.2).collect(),
        })
    }

    /// Check the shape against n and build the matrix by its non-zeros (large systems: no
    /// n × n array); violations under `p`.
    fn build_sparse(&self, p: &str, n: usize, c: &mut Checker) -> Option<SparseMatrix> {
        match self {
            // A dense request of this size is checked as dense rows, then kept sparse.
            Matrix::Dense(_) => self.build(p, n, c).map(|m| SparseMatrix::from_dense(&m)),
            Matrix::Triplets(t) => {
                let len = t.values.len();
                let mut ok = true;
                for (key, got) in [("rows", t.rows.len()), ("cols", t.cols.len())] {
                    if got != len {
                        c.push(
                            format!("{p}/{key}"),
                            format!("must have as many entries as values ({len}), got {got}"),
                        );
                        ok = false;
                    }
                }
                if !ok {
                    return None;
                }
                for k in 0..len {
                    let (i, j, v) = (t.rows[k], t.cols[k], t.values[k]);
                    ok &= c.finite(&format!("{p}/values/{k}"), v);
                    for (key, idx) in [("rows", i), ("cols", j)] {
                        if idx >= n {
                            c.push(
                                format!("{p}/{key}/{k}"),
                                format!(
                                    "index {idx} is out of range: {n} coordinates, 0 … {}",
                                    n - 1
                                ),
                            );
                            ok = false;
                        }
                    }
                    if c.violations.len() >= MAX_REPORTED {
                        return None;
                    }
                }
                ok.then(|| {
                    SparseMatrix::from_triplets(
                        n,
                        (0..len).map(|k| (t.rows[k], t.cols[k], t.values[k])),
                    )
                })
            }
        }
    }

    /// Check the shape against n and build the matrix; violations under `p`.
    fn build(&self, p: &str, n: usize, c: &mut Checker) -> Option<DMatrix<f64>> {
        match self {
            Matrix::Dense(rows) => {
                if rows.len() != n {
                    c.push(
                        p,
                        format!(
                            "must have {n} rows (one per coordinate), got {}",
                            rows.len()
                        ),
                    );
                    return None;
                }
                let mut ok = true;
                for (i, row) in rows.iter().enumerate() {
                    if row.len() != n {
                        c.push(
                            format!("{p}/{i}"),
                            format!("must have {n} entries, got {}", row.len()),
                        );
                        ok = false;
                        continue;
                    }
                    for (j, v) in row.iter().enumerate() {
                        ok &= c.finite(&format!("{p}/{i}/{j}"), *v);
                    }
                }
                ok.then(|| DMatrix::from_fn(n, n, |i, j| rows[i][j]))
            }
            Matrix::Triplets(t) => {
                let len = t.values.len();
                let mut ok = true;
                for (key, got) in [("rows", t.rows.len()), ("cols", t.cols.len())] {
                    if got != len {
                        c.push(
                            format!("{p}/{key}"),
                            format!("must have as many entries as values ({len}), got {got}"),
                        );
                        ok = false;
                    }
                }
                if !ok {
                    return None;
                }
                let mut m = DMatrix::zeros(n, n);
                for k in 0..len {
                    let (i, j, v) = (t.rows[k], t.cols[k], t.values[k]);
                    let mut entry_ok = c.finite(&format!("{p}/values/{k}"), v);
                    for (key, idx) in [("rows", i), ("cols", j)] {
                        if idx >= n {
                            c.push(
                                format!("{p}/{key}/{k}"),
                                format!(
                                    "index {idx} is out of range: {n} coordinates, 0 … {}",
                                    n - 1
                                ),
                            );
                            entry_ok = false;
                        }
                    }
                    if entry_ok {
                        m[(i, j)] += v;
                    }
                    ok &= entry_ok;
                    if c.violations.len() >= MAX_REPORTED {
                        return None;
                    }
                }
                ok.then_some(m)
            }
        }
    }
}

impl MatricesModel {
    /// The large-system path of [`MatricesModel::to_system`]: M, F, K by their non-zeros
    /// only, checked without any n × n array (symmetry entry by entry, definiteness by a
    /// sparse Cholesky factorization, the size and condition of M from its diagonal: κ(M) ≥
    /// max Mᵢᵢ / min Mᵢᵢ).
    fn to_sparse_system(
        &self,
        at: &str,
        n: usize,
        mut c: Checker,
    ) -> Result<LinearSystem, Vec<Violation>> {
        let m = self.m.build_sparse(&format!("{at}/M"), n, &mut c);
        let f = self.f.build_sparse(&format!("{at}/F"), n, &mut c);
        let k = self.k.build_sparse(&format!("{at}/K"), n, &mut c);
        let (Some(m), Some(f), Some(k)) = (m, f, k) else {
            return Err(c.violations);
        };
        if !c.is_empty() {
            return Err(c.violations);
        }
        let scale = m.amax().max(f64::MIN_POSITIVE);
        for (i, j, a, b) in m.asymmetries(1e-12 * scale, MAX_REPORTED) {
            c.push(
                format!("{at}/M/{i}/{j}"),
                format!("M must be symmetric: M[{i}][{j}] = {a} but M[{j}][{i}] = {b}"),
            );
        }
        if c.is_empty() {
            let diag = m.diagonal();
            let (lo, hi) = diag.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &d| {
                (lo.min(d), hi.max(d))
            });
            if m.as_faer().sp_cholesky(faer::Side::Lower).is_err() || lo <= 0.0 {
                c.push(
                    format!("{at}/M"),
                    "M must be positive definite (its sparse Cholesky factorization breaks down)",
                );
            } else if lo < MIN_MASS_PIVOT {
                c.push(
                    format!("{at}/M"),
                    format!(
                        "M is too small to be a mass matrix: its smallest diagonal entry is \
                         {lo:.3e}, below {MIN_MASS_PIVOT:e} (SI units)"
                    ),
                );
            } else if hi / lo > MAX_MASS_CONDITION {
                c.push(
                    format!("{at}/M"),
                    format!(
                        "M is too close to singular: its condition number is at least {:.3e}, \
                         above {MAX_MASS_CONDITION:e}",
                        hi / lo
                    ),
                );
            }
        }
        c.into_result()?;
        Ok(LinearSystem::sparse_only(
            self.coordinates.clone(),
            SparseSystem { m, f, k },
        ))
    }
}

/// Largest accepted condition number of M (as for the excavator's): beyond, fewer than
/// four significant digits survive M⁻¹.
const MAX_MASS_CONDITION: f64 = 1e12;

/// Smallest accepted pivot of M's Cholesky factor [kg or kg·m²]: a mass matrix this small
/// makes M⁻¹K overflow.
const MIN_MASS_PIVOT: f64 = 1e-12;

/// Violations reported for one matrix before the check stops (a million bad entries would
/// otherwise make a million-line answer).
const MAX_REPORTED: usize = 100;

impl MatricesModel {
    /// Check shapes, finiteness, symmetry and definiteness of M; build the system.
    /// `at` is the pointer of the model in the request (e.g. `/model`).
    pub fn to_system(&self, at: &str, max_dofs: usize) -> Result<LinearSystem, Vec<Violation>> {
        self.to_system_dense_up_to(at, max_dofs, DENSE_COPY_MAX_DOFS)
    }

    /// As [`MatricesModel::to_system`], with dense copies (and the dense checks) only up to
    /// `dense_max` DOFs (at most [`DENSE_COPY_MAX_DOFS`]); above, the system is validated
    /// and held by its non-zeros.
    pub fn to_system_dense_up_to(
        &self,
        at: &str,
        max_dofs: usize,
        dense_max: usize,
    ) -> Result<LinearSystem, Vec<Violation>> {
        let mut c = Checker::default();
        let n = self.coordinates.len();
        if n == 0 {
            c.push(
                format!("{at}/coordinates"),
                "must name at least one coordinate",
            );
            return Err(c.violations);
        }
        if n > max_dofs {
            c.push(
                format!("{at}/coordinates"),
                format!("{n} coordinates exceed the limit max_dofs = {max_dofs}"),
            );
            return Err(c.violations);
        }
        // Duplicates by a set of the names seen (a scan of the earlier names each time is
        // O(n²): 0.3 s at 20 000 coordinates).
        let mut seen = std::collections::HashSet::with_capacity(n);
        for (i, name) in self.coordinates.iter().enumerate() {
            if name.is_empty() {
                c.push(format!("{at}/coordinates/{i}"), "must not be empty");
            }
            if !seen.insert(name.as_str()) {
                c.push(
                    format!("{at}/coordinates/{i}"),
                    format!("duplicate coordinate name {name:?}"),
                );
            }
        }
        if n > dense_max.min(DENSE_COPY_MAX_DOFS) {
            return self.to_sparse_system(at, n, c);
        }
        let m = self.m.build(&format!("{at}/M"), n, &mut c);
        let f = self.f.build(&format!("{at}/F"), n, &mut c);
        let k = self.k.build(&format!("{at}/K"), n, &mut c);
        let (Some(m), Some(f), Some(k)) = (m, f, k) else {
            return Err(c.violations);
        };
        if !c.is_empty() {
            return Err(c.violations);
        }
        let scale = m.amax().max(f64::MIN_POSITIVE);
        'symmetry: for i in 0..n {
            for j in (i + 1)..n {
                if c.violations.len() >= MAX_REPORTED {
                    break 'symmetry;
                }
                if (m[(i, j)] - m[(j, i)]).abs() > 1e-12 * scale {
                    c.push(
                        format!("{at}/M/{i}/{j}"),
                        format!(
                            "M must be symmetric: M[{i}][{j}] = {} but M[{j}][{i}] = {}",
                            m[(i, j)],
                            m[(j, i)]
                        ),
                    );
                }
            }
        }
        let factor = if c.is_empty() {
            crate::linalg::cholesky(&m)
        } else {
            None
        };
        if let Some(llt) = &factor {
            // κ(M) ≥ (max Lᵢᵢ / min Lᵢᵢ)²: a cheap lower bound from the factor, as the
            // excavator's M is bounded (its eigenvalues there, 6 × 6).
            let l = llt.L();
            let pivots = (0..n).map(|i| l[(i, i)] * l[(i, i)]);
            let (lo, hi) = pivots.fold((f64::INFINITY, 0.0f64), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            });
            if lo < MIN_MASS_PIVOT {
                c.push(
                    format!("{at}/M"),
                    format!(
                        "M is too small to be a mass matrix: its smallest Cholesky pivot is \
                         {lo:.3e}, below {MIN_MASS_PIVOT:e} (SI units)"
                    ),
                );
            } else if hi / lo > MAX_MASS_CONDITION {
                c.push(
                    format!("{at}/M"),
                    format!(
                        "M is too close to singular: its condition number is at least {:.3e}, \
                         above {MAX_MASS_CONDITION:e}",
                        hi / lo
                    ),
                );
            }
        }
        if c.is_empty() && factor.is_none() {
            let smallest = crate::linalg::to_faer(&m)
                .self_adjoint_eigenvalues(faer::Side::Lower)
                .ok()
                .and_then(|v| v.first().copied())
                .unwrap_or(f64::NAN);
            c.push(
                format!("{at}/M"),
                format!(
                    "M must be positive definite (smallest eigenvalue {})",
                    crate::error::human(smallest)
                ),
            );
        }
        c.into_result()?;
        Ok(LinearSystem {
            sparse: None,
            coordinates: self.coordinates.clone(),
            m,
            f,
            k,
        })
    }
}
