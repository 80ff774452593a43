//! The linear second-order system M·q̈ + F·q̇ + K·q = 0 (paper eq. 17): the hand-over
//! between assembly and the solution methods. Nothing below this type knows whether the
//! matrices came from an excavator or from a user.

use crate::sparse::SparseMatrix;
use nalgebra::DMatrix;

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
}

impl LinearSystem {
    /// Number of degrees of freedom n (the state has 2n entries: q then q̇).
    pub fn dofs(&self) -> usize {
        self.coordinates.len()
    }

    /// The non-zeros of M, F and K.
    pub fn sparse(&self) -> SparseSystem {
        SparseSystem {
            m: SparseMatrix::from_dense(&self.m),
            f: SparseMatrix::from_dense(&self.f),
            k: SparseMatrix::from_dense(&self.k),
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
        for i in 0..n {
            for j in 0..n {
                if i != j
                    && (self.m[(i, j)] != 0.0 || self.f[(i, j)] != 0.0 || self.k[(i, j)] != 0.0)
                {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    if a != b {
                        parent[a] = b;
                    }
                }
            }
        }
        let mut groups: Vec<Vec<usize>> = Vec::new();
        let mut root_of_group: Vec<usize> = Vec::new();
        for i in 0..n {
            let r = find(&mut parent, i);
            match root_of_group.iter().position(|&g| g == r) {
                Some(g) => groups[g].push(i),
                None => {
                    root_of_group.push(r);
                    groups.push(vec![i]);
                }
            }
        }
        groups
    }
}
