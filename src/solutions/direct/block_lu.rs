//! The Newton matrix of the first-order form solved by block elimination.
//!
//! Every implicit method hands its linear solver N = blkdiag(I, M) − c J with
//! J = [[0, I], [−K, −F]] (see [`super::sparse_equations`]), that is
//!
//!   N = [[I, −c I], [c K, M + c F]].
//!
//! Eliminating the first block row leaves the n × n Schur complement
//! S = N₂₂ + c N₂₁ = M + c F + c² K, so that N x = b is
//!
//!   S x₂ = b₂ − N₂₁ b₁,   x₁ = b₁ + c x₂.
//!
//! S has the pattern of M ∪ F ∪ K: half the order of N and a third of its non-zeros, so
//! faer's sparse LU of S (symbolic analysis once, numeric refactorization at each new c)
//! and its solves cost a fraction of those of the 2n × 2n N, which diffsol's
//! `FaerSparseLU` factorizes. The block form is checked on every matrix handed over
//! (N₁₁ = I, N₁₂ = −c I exactly, nothing else in the first block rows); a matrix that is
//! not of that form is factorized whole by diffsol's `FaerSparseLU` instead.

use diffsol::{FaerContext, FaerSparseMat, FaerVec, Matrix, MatrixCommon, Vector};
use diffsol_la::error::{LinearSolverError, MatrixError};
use diffsol_la::{Context, FaerSparseLU, LaError, LinearOp, LinearSolver};
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::lu::{factorize_symbolic_lu, LuRef, NumericLu, SymbolicLu};
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
use faer::{Conj, Mat, Par};
use std::cell::RefCell;

type M = FaerSparseMat<f64>;
type V = FaerVec<f64>;

/// Sparse LU of the Schur complement of N's first block (see the module docs).
#[derive(Default)]
pub struct BlockSchurLu {
    /// The block form found in N's pattern, or `None` (then `full` serves).
    block: Option<Block>,
    /// Whether the last matrix had the block form in its values too.
    block_active: bool,
    /// diffsol's LU of the whole N, for matrices not of the block form.
    full: Option<FaerSparseLU<f64>>,
    /// The last numeric factorization failed (a singular S).
    failed: bool,
}

/// Where the blocks of N lie in its value array, and S with its LU.
struct Block {
    /// Half the order of N.
    n: usize,
    /// N itself (its pattern, the values of the last linearisation).
    a: M,
    /// Value index of N₁₁'s (i, i), i < n.
    diag11: Vec<usize>,
    /// Value index of N₁₂'s (i, n + i), i < n.
    diag12: Vec<usize>,
    /// Value indices of every other entry in the first n rows (must hold 0).
    other_top: Vec<usize>,
    /// N₂₁ by columns j < n: `n21_start[j]..n21_start[j + 1]` index `n21_row` (rows of
    /// the second block, 0-based) and `n21_src` (value index in N).
    n21_start: Vec<usize>,
    n21_row: Vec<usize>,
    n21_src: Vec<usize>,
    /// N₂₁'s values of the last linearisation (in `n21_row` order).
    n21_val: Vec<f64>,
    /// For each entry of N₂₂ and of N₂₁: (value index in N, value index in S).
    to_s_22: Vec<(usize, usize)>,
    to_s_21: Vec<(usize, usize)>,
    /// S = N₂₂ + c N₂₁, pattern of both.
    s: SparseColMat<usize, f64>,
    /// c of the last linearisation (−N₁₂'s diagonal).
    c: f64,
    symbolic: SymbolicLu<usize>,
    numeric: NumericLu<usize, f64>,
    factor_scratch: MemBuffer,
    solve_scratch: RefCell<MemBuffer>,
    /// The right-hand side of the S solve.
    rhs: RefCell<Mat<f64>>,
}

impl Block {
    /// The block form of a 2n × 2n pattern, or `None` if it has none.
    fn from_pattern(pattern: &SymbolicSparseColMat<usize>, ctx: FaerContext) -> Option<Block> {
        let order = pattern.nrows();
        if order != pattern.ncols() || order == 0 || order % 2 != 0 || ctx.nbatch() != 1 {
            return None;
        }
        let n = order / 2;
        let (mut diag11, mut diag12) = (vec![usize::MAX; n], vec![usize::MAX; n]);
        let mut other_top = Vec::new();
        let mut n21_start = vec![0];
        let (mut n21_row, mut n21_src) = (Vec::new(), Vec::new());
        let mut s_entries: Vec<(usize, usize)> = Vec::new();
        let mut n22: Vec<(usize, usize, usize)> = Vec::new();
        let col_ptr = pattern.col_ptr();
        let row_idx = pattern.row_idx();
        for j in 0..order {
            for (k, &i) in row_idx
                .iter()
                .enumerate()
                .take(col_ptr[j + 1])
                .skip(col_ptr[j])
            {
                match (i < n, j < n) {
                    (true, true) if i == j => diag11[i] = k,
                    (true, false) if j - n == i => diag12[i] = k,
                    (true, _) => other_top.push(k),
                    (false, true) => {
                        n21_row.push(i - n);
                        n21_src.push(k);
                        s_entries.push((i - n, j));
                    }
                    (false, false) => {
                        n22.push((i - n, j - n, k));
                        s_entries.push((i - n, j - n));
                    }
                }
            }
            if j < n {
                n21_start.push(n21_row.len());
            }
        }
        if diag11.contains(&usize::MAX) || diag12.contains(&usize::MAX) {
            return None;
        }
        let triplets: Vec<Triplet<usize, usize, f64>> = s_entries
            .iter()
            .map(|&(i, j)| Triplet::new(i, j, 0.0))
            .collect();
        // Duplicates (an entry in both N₂₁ and N₂₂) are summed into one: the pattern is the
        // union.
        let s = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets).ok()?;
        let position = |i: usize, j: usize| -> usize {
            let sref = s.symbolic();
            let start = sref.col_ptr()[j];
            let rows = &sref.row_idx()[start..sref.col_ptr()[j + 1]];
            start
                + rows
                    .binary_search(&i)
                    .expect("S holds every entry of N₂₁ and N₂₂")
        };
        let to_s_22 = n22.iter().map(|&(i, j, k)| (k, position(i, j))).collect();
        let mut to_s_21 = Vec::with_capacity(n21_row.len());
        for j in 0..n {
            for e in n21_start[j]..n21_start[j + 1] {
                to_s_21.push((n21_src[e], position(n21_row[e], j)));
            }
        }
        let symbolic = factorize_symbolic_lu(s.symbolic(), Default::default()).ok()?;
        let par = Par::Seq;
        let factor_scratch =
            MemBuffer::new(symbolic.factorize_numeric_lu_scratch::<f64>(par, Default::default()));
        let solve_scratch = RefCell::new(MemBuffer::new(
            symbolic
                .solve_in_place_scratch::<f64>(1, par)
                .or(symbolic.solve_transpose_in_place_scratch::<f64>(1, par)),
        ));
        let a = M::new_from_sparsity(order, order, Some(pattern.clone()), ctx);
        Some(Block {
            n,
            a,
            diag11,
            diag12,
            other_top,
            n21_val: vec![0.0; n21_row.len()],
            n21_start,
            n21_row,
            n21_src,
            to_s_22,
            to_s_21,
            s,
            c: 0.0,
            symbolic,
            numeric: NumericLu::new(),
            factor_scratch,
            solve_scratch,
            rhs: RefCell::new(Mat::zeros(n, 1)),
        })
    }

    /// Take N's values: if they have the block form, form S and factorize it (`Some(ok)`);
    /// `None` if they do not.
    fn factorize(&mut self) -> Option<bool> {
        let vals = self.a.inner()[0].val();
        let c = -vals[self.diag12[0]];
        let block_form = self.diag11.iter().all(|&k| vals[k] == 1.0)
            && self.diag12.iter().all(|&k| vals[k] == -c)
            && self.other_top.iter().all(|&k| vals[k] == 0.0);
        if !block_form {
            return None;
        }
        self.c = c;
        let s_vals = self.s.val_mut();
        s_vals.iter_mut().for_each(|v| *v = 0.0);
        for &(k, p) in &self.to_s_22 {
            s_vals[p] += vals[k];
        }
        for &(k, p) in &self.to_s_21 {
            s_vals[p] += c * vals[k];
        }
        for (dst, &k) in self.n21_val.iter_mut().zip(&self.n21_src) {
            *dst = vals[k];
        }
        let ok = self
            .symbolic
            .factorize_numeric_lu(
                &mut self.numeric,
                self.s.as_ref(),
                Par::Seq,
                MemStack::new(&mut self.factor_scratch),
                Default::default(),
            )
            .is_ok();
        Some(ok)
    }

    /// x ← N⁻¹ x (or N⁻ᵀ x).
    fn solve(&self, x: &mut [f64], transpose: bool) {
        let n = self.n;
        let c = self.c;
        let (x1, x2) = x.split_at_mut(n);
        let mut rhs = self.rhs.borrow_mut();
        let r = rhs.col_mut(0).try_as_col_major_mut().expect("a column");
        let r = r.as_slice_mut();
        if transpose {
            // Nᵀ = [[I, N₂₁ᵀ], [−c I, N₂₂ᵀ]]: Sᵀ x₂ = b₂ + c b₁, x₁ = b₁ − N₂₁ᵀ x₂.
            for ((r, &b2), &b1) in r.iter_mut().zip(x2.iter()).zip(x1.iter()) {
                *r = b2 + c * b1;
            }
        } else {
            r.copy_from_slice(x2);
            for (j, &b1) in x1.iter().enumerate() {
                if b1 != 0.0 {
                    for e in self.n21_start[j]..self.n21_start[j + 1] {
                        r[self.n21_row[e]] -= self.n21_val[e] * b1;
                    }
                }
            }
        }
        let lu = LuRef::new_unchecked(&self.symbolic, &self.numeric);
        let mut scratch = self.solve_scratch.borrow_mut();
        let stack = MemStack::new(&mut scratch);
        if transpose {
            lu.solve_transpose_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, stack);
        } else {
            lu.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, stack);
        }
        let r = rhs.col(0).try_as_col_major().expect("a column").as_slice();
        x2.copy_from_slice(r);
        if transpose {
            for (j, x1j) in x1.iter_mut().enumerate() {
                let mut acc = 0.0;
                for e in self.n21_start[j]..self.n21_start[j + 1] {
                    acc += self.n21_val[e] * x2[self.n21_row[e]];
                }
                *x1j -= acc;
            }
        } else {
            for (x1, &x2) in x1.iter_mut().zip(x2.iter()) {
                *x1 += c * x2;
            }
        }
    }
}

impl BlockSchurLu {
    fn full_solver(&mut self) -> &mut FaerSparseLU<f64> {
        self.full.get_or_insert_with(FaerSparseLU::default)
    }

    /// Whether the last matrix was solved by block elimination (for tests and statistics).
    #[cfg(test)]
    fn used_block(&self) -> bool {
        self.block_active
    }

    fn solve_impl(&self, x: &mut V, transpose: bool) -> Result<(), LaError> {
        if self.failed {
            return Err(LaError::LinearSolverError(LinearSolverError::LuSolveFailed));
        }
        if self.block_active {
            let block = self.block.as_ref().ok_or(LaError::LinearSolverError(
                LinearSolverError::LuNotInitialized,
            ))?;
            if x.len() != 2 * block.n || x.context().nbatch() != 1 {
                return Err(LaError::MatrixError(MatrixError::Other(format!(
                    "a right-hand side of {} entries for a matrix of order {}",
                    x.len(),
                    2 * block.n
                ))));
            }
            let col = x
                .inner_mut()
                .col_mut(0)
                .try_as_col_major_mut()
                .expect("a column");
            block.solve(col.as_slice_mut(), transpose);
            return Ok(());
        }
        let full = self.full.as_ref().ok_or(LaError::LinearSolverError(
            LinearSolverError::LuNotInitialized,
        ))?;
        if transpose {
            full.solve_transpose_in_place(x)
        } else {
            full.solve_in_place(x)
        }
    }
}

impl LinearSolver<M> for BlockSchurLu {
    fn set_sparsity<C: LinearOp<T = f64, V = V, M = M, C = FaerContext>>(&mut self, op: &C) {
        self.block = op
            .sparsity()
            .and_then(|pattern| Block::from_pattern(&pattern, *op.context()));
        self.full = None;
        self.block_active = false;
        self.failed = false;
        if self.block.is_none() {
            self.full_solver().set_sparsity(op);
        }
    }

    fn set_linearisation<C: LinearOp<T = f64, V = V, M = M, C = FaerContext>>(&mut self, op: &C) {
        self.failed = false;
        if let Some(block) = self.block.as_mut() {
            op.matrix_inplace(&mut block.a);
            match block.factorize() {
                Some(ok) => {
                    self.block_active = true;
                    self.failed = !ok;
                    return;
                }
                None => self.block_active = false,
            }
            if self.full.is_none() {
                self.full_solver().set_sparsity(op);
            }
        }
        self.full_solver().set_linearisation(op);
    }

    fn solve_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, false)
    }

    fn solve_transpose_in_place(&self, x: &mut V) -> Result<(), LaError> {
        self.solve_impl(x, true)
    }
}

#[cfg(test)]
mod tests {
    use super::super::dense_block_lu::Fixed;
    use super::super::newton_fixture::{assert_solves, newton};
    use super::*;
    use nalgebra::DMatrix;

    fn sparse(a: &DMatrix<f64>, keep: impl Fn(usize, usize) -> bool) -> M {
        let mut idx = Vec::new();
        let mut val = Vec::new();
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                if a[(i, j)] != 0.0 || keep(i, j) {
                    idx.push((i, j));
                    val.push(a[(i, j)]);
                }
            }
        }
        M::try_from_triplets(a.nrows(), a.ncols(), idx, val, FaerContext::default()).unwrap()
    }

    fn check(solver: &BlockSchurLu, a: &DMatrix<f64>) {
        assert_solves::<M, _>(solver, a, FaerContext::default());
    }

    #[test]
    fn block_elimination_solves_the_newton_matrix() {
        let mut solver = BlockSchurLu::default();
        let a = newton(0.01);
        solver.set_sparsity(&Fixed(&sparse(&a, |_, _| false)));
        for c in [0.01, 0.37, 2.0] {
            let a = newton(c);
            solver.set_linearisation(&Fixed(&sparse(&a, |_, _| false)));
            assert!(solver.used_block());
            check(&solver, &a);
        }
    }

    #[test]
    fn a_matrix_without_the_block_form_is_factorized_whole() {
        // Same pattern with an extra stored entry in the first block rows: the pattern still
        // has the block form, the values do not once that entry is non-zero.
        let keep = |i: usize, j: usize| i == 0 && j == 1;
        let a = newton(0.2);
        let mut solver = BlockSchurLu::default();
        solver.set_sparsity(&Fixed(&sparse(&a, keep)));
        solver.set_linearisation(&Fixed(&sparse(&a, keep)));
        assert!(solver.used_block());
        check(&solver, &a);
        let mut b = a.clone();
        b[(0, 1)] = 0.25;
        solver.set_linearisation(&Fixed(&sparse(&b, keep)));
        assert!(!solver.used_block());
        check(&solver, &b);
        // And a pattern without N₁₂'s diagonal has no block form at all.
        let mut d = a.clone();
        d[(2, 5)] = 0.0;
        d[(2, 2)] = 4.0;
        let mut solver = BlockSchurLu::default();
        solver.set_sparsity(&Fixed(&sparse(&d, |_, _| false)));
        solver.set_linearisation(&Fixed(&sparse(&d, |_, _| false)));
        assert!(!solver.used_block());
        check(&solver, &d);
    }
}
