//! The linear second-order system M·q̈ + F·q̇ + K·q = 0 (paper eq. 17): the hand-over
//! between assembly and the solution methods. Nothing below this type knows whether the
//! matrices came from an excavator or from a user.

use crate::sparse::SparseMatrix;
use nalgebra::DMatrix;
use std::borrow::Cow;

/// Largest system whose M, F, K are also held densely: every mode can then be computed
/// (`"all"`). Above, only their non-zeros exist (memory O(nnz)).
pub const DENSE_COPY_MAX_DOFS: usize = 2000;

/// M, F and K by their non-zeros: what the large-n path (partial modes, truncated modal
/// solution, sparse direct methods) works on, in O(nnz) memory.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseSystem {
    pub m: SparseMatrix,
    pub f: SparseMatrix,
    pub k: SparseMatrix,
}

impl SparseSystem {
    pub fn dofs(&self) -> usize {
        self.m.n()
    }
}

/// A linear, time-invariant, homogeneous second-order system with named coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearSystem {
    /// Coordinate names, in matrix order (`theta0` … `theta5` for an excavator).
    pub coordinates: Vec<String>,
    /// Mass (inertia) matrix M, symmetric positive definite.
    pub m: DMatrix<f64>,
    /// Damping (resistance-force) matrix F.
    pub f: DMatrix<f64>,
    /// Stiffness matrix K (may be indefinite: a statically unstable pose).
    pub k: DMatrix<f64>,
    /// The non-zeros of a system held sparse only (see [`LinearSystem::sparse_only`]):
    /// `m`, `f` and `k` are then empty (0 × 0). `None` for a dense system.
    pub sparse: Option<SparseSystem>,
}

impl LinearSystem {
    /// Number of degrees of freedom n (the state has 2n entries: q then q̇).
    pub fn dofs(&self) -> usize {
        self.coordinates.len()
    }

    /// A dense system.
    pub fn dense(
        coordinates: Vec<String>,
        m: DMatrix<f64>,
        f: DMatrix<f64>,
        k: DMatrix<f64>,
    ) -> LinearSystem {
        LinearSystem {
            coordinates,
            m,
            f,
            k,
            sparse: None,
        }
    }

    /// A system held by its non-zeros only (no dense copies): above
    /// [`DENSE_COPY_MAX_DOFS`], or for a run that never needs them (partial modes, sparse
    /// direct methods; see `analysis::dense_copy_max_dofs`).
    pub fn sparse_only(coordinates: Vec<String>, sparse: SparseSystem) -> LinearSystem {
        let empty = || DMatrix::zeros(0, 0);
        LinearSystem {
            coordinates,
            m: empty(),
            f: empty(),
            k: empty(),
            sparse: Some(sparse),
        }
    }

    /// Whether `m`, `f`, `k` hold the dense matrices (false for a system held sparse only).
    pub fn has_dense(&self) -> bool {
        self.sparse.is_none()
    }

    /// The non-zeros of M, F and K (borrowed for a sparse system, built from the dense
    /// matrices otherwise).
    pub fn to_sparse(&self) -> Cow<'_, SparseSystem> {
        match &self.sparse {
            Some(s) => Cow::Borrowed(s),
            None => Cow::Owned(SparseSystem {
                m: SparseMatrix::from_dense(&self.m),
                f: SparseMatrix::from_dense(&self.f),
                k: SparseMatrix::from_dense(&self.k),
            }),
        }
    }

    /// Index of a coordinate by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.coordinates.iter().position(|c| c == name)
    }

    /// Groups of coordinates that are coupled through M, F or K (connected components of
    /// the union of their sparsity patterns). For the excavator: {theta2} and the rest.
    pub fn blocks(&self) -> Vec<Vec<usize>> {
        let n = self.dofs();
        let sparse = self.to_sparse();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], i: usize) -> usize {
            let mut r = i;
            while p[r] != r {
                r = p[r];
            }
            let mut j = i;
            while p[j] != r {
                let next = p[j];
                p[j] = r;
                j = next;
            }
            r
        }
        let couplings = sparse
            .m
            .off_diagonal_entries()
            .chain(sparse.f.off_diagonal_entries())
            .chain(sparse.k.off_diagonal_entries());
        for (i, j) in couplings {
            let (a, b) = (find(&mut parent, i), find(&mut parent, j));
            if a != b {
                parent[a] = b;
            }
        }
        // Groups in order of their first coordinate (a map from root to group: O(n)).
        let mut group_of_root: Vec<usize> = vec![usize::MAX; n];
        let mut groups: Vec<Vec<usize>> = Vec::new();
        for i in 0..n {
            let r = find(&mut parent, i);
            if group_of_root[r] == usize::MAX {
                group_of_root[r] = groups.len();
                groups.push(Vec::new());
            }
            groups[group_of_root[r]].push(i);
        }
        groups
    }
}
