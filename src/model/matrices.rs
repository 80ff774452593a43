//! The `matrices` model: any linear second-order system M·q̈ + F·q̇ + K·q = 0.

use crate::error::{Checker, Violation};
use crate::system::LinearSystem;
use nalgebra::DMatrix;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// M, F and K as dense row-major arrays, with one name per coordinate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MatricesModel {
    /// Coordinate names, unique, in matrix order.
    pub coordinates: Vec<String>,
    /// Mass matrix, n×n, symmetric positive definite.
    #[serde(rename = "M")]
    pub m: Vec<Vec<f64>>,
    /// Damping matrix, n×n.
    #[serde(rename = "F")]
    pub f: Vec<Vec<f64>>,
    /// Stiffness matrix, n×n.
    #[serde(rename = "K")]
    pub k: Vec<Vec<f64>>,
}

impl MatricesModel {
    /// Check shapes, finiteness, symmetry and definiteness of M; build the system.
    /// `at` is the pointer of the model in the request (e.g. `/model`).
    pub fn to_system(&self, at: &str, max_dofs: usize) -> Result<LinearSystem, Vec<Violation>> {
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
        for (i, name) in self.coordinates.iter().enumerate() {
            if name.is_empty() {
                c.push(format!("{at}/coordinates/{i}"), "must not be empty");
            }
            if self.coordinates[..i].contains(name) {
                c.push(
                    format!("{at}/coordinates/{i}"),
                    format!("duplicate coordinate name {name:?}"),
                );
            }
        }
        let mut mats = Vec::new();
        for (key, rows) in [("M", &self.m), ("F", &self.f), ("K", &self.k)] {
            let p = format!("{at}/{key}");
            if rows.len() != n {
                c.push(
                    &p,
                    format!(
                        "must have {n} rows (one per coordinate), got {}",
                        rows.len()
                    ),
                );
                continue;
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
            if ok {
                mats.push((key, DMatrix::from_fn(n, n, |i, j| rows[i][j])));
            }
        }
        if !c.is_empty() || mats.len() != 3 {
            return Err(c.violations);
        }
        let k = mats
            .pop()
            .map(|(_, m)| m)
            .unwrap_or_else(|| DMatrix::zeros(n, n));
        let f = mats
            .pop()
            .map(|(_, m)| m)
            .unwrap_or_else(|| DMatrix::zeros(n, n));
        let m = mats
            .pop()
            .map(|(_, m)| m)
            .unwrap_or_else(|| DMatrix::zeros(n, n));
        let scale = m.amax().max(f64::MIN_POSITIVE);
        for i in 0..n {
            for j in (i + 1)..n {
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
        if c.is_empty() && m.clone().cholesky().is_none() {
            let smallest = m.clone().symmetric_eigenvalues().min();
            c.push(
                format!("{at}/M"),
                format!("M must be positive definite (smallest eigenvalue {smallest:.6e})"),
            );
        }
        c.into_result()?;
        Ok(LinearSystem {
            coordinates: self.coordinates.clone(),
            m,
            f,
            k,
        })
    }
}
