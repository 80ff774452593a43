//! The dense Newton matrix solved by block elimination: [`super::block_lu`]'s method for
//! the small systems that the dense backend integrates.
//!
//! N = [[I, −c I], [N₂₁, N₂₂]] is solved through its n × n Schur complement S = N₂₂ + c N₂₁
//! (mass-matrix form: N₂₁ = c K, N₂₂ = M + c F, S = M + c F + c² K; explicit form ẏ = A y:
//! N₂₁ = c M⁻¹K, N₂₂ = I + c M⁻¹F, S = I + c M⁻¹F + c² M⁻¹K):
//!
//!   S x₂ = b₂ − N₂₁ b₁,   x₁ = b₁ + c x₂     (Nᵀ: Sᵀ x₂ = b₂ + c b₁, x₁ = b₁ − N₂₁ᵀ x₂).
//!
//! S is factorized with partial pivoting: for n ≤ [`STACK_LU_MAX_DOFS`] by nalgebra's LU of
//! a fixed-size `SMatrix` (on the stack, its loops unrolled by the compiler: the default
//! machine's 6 × 6 S solves in a fifth of the instructions of the general LU), above by
//! diffsol's own dense LU, the one that factorized the whole 2n × 2n N before (the same
//! algorithm: diffsol's is nalgebra's, copied). Either way an eighth of the factorization's
//! work of N and a quarter of each solve's; the Newton solve was the largest part of the
//! default run's direct integration. A matrix not of the block form (checked exactly, on
//! every matrix handed over) is factorized whole, as before.

use diffsol::{
    Matrix, MatrixCommon, NalgebraContext, NalgebraLU, NalgebraMat, NalgebraVec, Vector,
    VectorCommon,
};
use diffsol_la::error::LinearSolverError;
use diffsol_la::{Context, LaError, LinearOp, LinearSolver};
use nalgebra::{Const, DimMin, SMatrix, SVector, LU};
use std::cell::RefCell;

type M = NalgebraMat<f64>;
type V = NalgebraVec<f64>;

/// A matrix as an operator, for diffsol's LU to take S (and the block eliminations' tests
/// their matrices).
pub(super) struct Fixed<'a, A>(pub(super) &'a A);

impl<A: Matrix> LinearOp for Fixed<'_, A> {
    type T = A::T;
    type V = A::V;
    type M = A;
    type C = A::C;
    fn nrows(&self) -> usize {
        self.0.nrows()
    }
    fn ncols(&self) -> usize {
        self.0.ncols()
    }
    fn context(&self) -> &A::C {
        self.0.context()
    }
    fn matrix_inplace(&self, y: &mut A) {
        y.copy_from(self.0);
    }
    fn sparsity(&self) -> Option<A::Sparsity> {
        self.0
            .sparsity()
            .map(|s| diffsol_la::MatrixSparsityRef::to_owned(&s))
    }
}

/// Orders of S factorized at a fixed size (nalgebra's LU of an `SMatrix`).
const STACK_LU_MAX_DOFS: usize = 8;

/// S, its LU and N₂₁ of an order-N block on the stack: the whole solve in fixed-size
/// loops. The transposed solves, which nalgebra's LU does not offer, factorize Sᵀ (they are
/// off the integration's path).
struct StackLu<const N: usize>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    s: SMatrix<f64, N, N>,
    lu: LU<f64, Const<N>, Const<N>>,
    n21: SMatrix<f64, N, N>,
}

/// [`StackLu`] whatever its order.
trait SmallLu {
    /// Factorize the column-major n × n `s`; keep `n21` (also column-major).
    fn factor(&mut self, s: &[f64], n21: &[f64]);
    /// x ← N⁻¹ x (or N⁻ᵀ x), as [`Block::solve`]; `false` when S is singular.
    fn solve(&self, x: &mut [f64], c: f64, transpose: bool) -> bool;
}

impl<const N: usize> SmallLu for StackLu<N>
where
    Const<N>: DimMin<Const<N>, Output = Const<N>>,
{
    fn factor(&mut self, s: &[f64], n21: &[f64]) {
        self.s = SMatrix::from_column_slice(s);
        self.n21 = SMatrix::from_column_slice(n21);
        self.lu = self.s.lu();
    }

    fn solve(&self, x: &mut [f64], c: f64, transpose: bool) -> bool {
        let (x1, x2) = x.split_at_mut(N);
        let b1 = SVector::<f64, N>::from_column_slice(x1);
        let mut r = SVector::<f64, N>::from_column_slice(x2);
        let solved = if transpose {
            r += b1 * c;
            let solved = self.s.transpose().lu().solve_mut(&mut r);
            for (j, x1j) in x1.iter_mut().enumerate() {
                *x1j -= self.n21.column(j).dot(&r);
            }
            solved
        } else {
            // Column by column, in the order of the general solve (the same roundings).
            for (j, &b1j) in b1.iter().enumerate() {
                r -= self.n21.column(j) * b1j;
            }
            let solved = self.lu.solve_mut(&mut r);
            for (x1, &x2) in x1.iter_mut().zip(r.iter()) {
                *x1 += c * x2;
            }
            solved
        };
        x2.copy_from_slice(r.as_slice());
        solved
    }
}

/// A [`StackLu`] of order n, for n ≤ [`STACK_LU_MAX_DOFS`].
fn stack_lu(n: usize) -> Option<Box<dyn SmallLu>> {
    fn boxed<const N: usize>() -> Option<Box<dyn SmallLu>>
    where
        Const<N>: DimMin<Const<N>, Output = Const<N>>,
    {
        let s = SMatrix::<f64, N, N>::identity();
        Some(Box::new(StackLu {
            s,
            lu: s.lu(),
            n21: SMatrix::zeros(),
        }))
    }
    match n {
        1 => boxed::<1>(),
        2 => boxed::<2>(),
        3 => boxed::<3>(),
        4 => boxed::<4>(),
        5 => boxed::<5>(),
        6 => boxed::<6>(),
        7 => boxed::<7>(),
        8 => boxed::<8>(),
        _ => None,
    }
}

/// S's LU: on the stack up to [`STACK_LU_MAX_DOFS`], diffsol's dense one above.
enum SchurLu {
    Stack(Box<dyn SmallLu>),
    /// With the right-hand side of its solves.
    Dense(NalgebraLU<f64>, RefCell<V>),
}

/// The block elimination's state: N's last values, S, its LU, and N₂₁ for the solves.
struct Block {
    n: usize,
    a: M,
    s: M,
    s_lu: SchurLu,
    n21: M,
    c: f64,
}

impl Block {
    fn new(order: usize, ctx: NalgebraContext) -> Option<Block> {
        if order == 0 || order % 2 != 0 || ctx.nbatch() != 1 {
            return None;
        }
        let n = order / 2;
        let s = M::zeros(n, n, ctx);
        let stack = (n <= STACK_LU_MAX_DOFS).then(|| stack_lu(n)).flatten();
        let s_lu = match stack {
            Some(lu) => SchurLu::Stack(lu),
            None => {
                let mut lu = NalgebraLU::default();
                lu.set_sparsity(&Fixed(&s));
                SchurLu::Dense(lu, RefCell::new(V::zeros(n, ctx)))
            }
        };
        Some(Block {
            n,
            a: M::zeros(order, order, ctx),
            n21: M::zeros(n, n, ctx),
            s,
            s_lu,
            c: 0.0,
        })
    }

    /// Take N's values (already in `a`): if they have the block form, form S and factorize
    /// it (`true`); `false` if they do not.
    fn factorize(&mut self) -> bool {
        let n = self.n;
        let a = self.a.inner();
        let c = -a[(0, n)];
        for j in 0..n {
            for i in 0..n {
                let (n11, n12) = if i == j { (1.0, -c) } else { (0.0, 0.0) };
                if a[(i, j)] != n11 || a[(i, n + j)] != n12 {
                    return false;
                }
            }
        }
        self.c = c;
        let (s, n21) = (self.s.inner_mut(), self.n21.inner_mut());
        for j in 0..n {
            for i in 0..n {
                let v21 = a[(n + i, j)];
                n21[(i, j)] = v21;
                s[(i, j)] = a[(n + i, n + j)] + c * v21;
            }
        }
        match &mut self.s_lu {
            SchurLu::Stack(lu) => lu.factor(self.s.inner().as_slice(), self.n21.inner().as_slice()),
            SchurLu::Dense(lu, _) => lu.set_linearisation(&Fixed(&self.s)),
        }
        true
    }

    /// x ← N⁻¹ x (or N⁻ᵀ x).
    fn solve(&self, x: &mut [f64], transpose: bool) -> Result<(), LaError> {
        let (n, c) = (self.n, self.c);
        let (lu, rhs) = match &self.s_lu {
            SchurLu::Stack(lu) => {
                return if lu.solve(x, c, transpose) {
                    Ok(())
                } else {
                    Err(LaError::LinearSolverError(LinearSolverError::LuSolveFailed))
                };
            }
            SchurLu::Dense(lu, rhs) => (lu, rhs),
        };
        let (x1, x2) = x.split_at_mut(n);
        // N₂₁ by columns (column-major storage).
        let n21 = self.n21.inner().as_slice().chunks_exact(n);
        let mut rhs = rhs.borrow_mut();
        {
            let r = rhs.inner_mut().as_mut_slice();
            if transpose {
                for ((r, &b2), &b1) in r.iter_mut().zip(x2.iter()).zip(x1.iter()) {
                    *r = b2 + c * b1;
                }
            } else {
                r.copy_from_slice(x2);
                for (col, &b1) in n21.clone().zip(x1.iter()) {
                    for (r, &v) in r.iter_mut().zip(col) {
                        *r -= v * b1;
                    }
                }
            }
        }
        if transpose {
            lu.solve_transpose_in_place(&mut rhs)?;
        } else {
            lu.solve_in_place(&mut rhs)?;
        }
        x2.copy_from_slice(rhs.inner().as_slice());
        if transpose {
            for (col, x1j) in n21.zip(x1.iter_mut()) {
                let dot: f64 = col.iter().zip(x2.iter()).map(|(v, x)| v * x).sum();
                *x1j -= dot;
            }
        } else {
            for (x1, &x2) in x1.iter_mut().zip(x2.iter()) {
                *x1 += c * x2;
            }
        }
        Ok(())
    }
}

/// Dense LU of the Schur complement of N's first block (see the module docs).
#[derive(Default)]
pub struct DenseBlockLu {
    /// `None` for a matrix of odd order or batched states (then `full` serves).
    block: Option<Block>,
    /// Whether the last matrix had the block form.
    block_active: bool,
    /// diffsol's LU of the whole N, for matrices not of the block form.
    full: Option<NalgebraLU<f64>>,
}

impl DenseBlockLu {
    /// Whether the last matrix was solved by block elimination (for tests).
    #[cfg(test)]
    fn used_block(&self) -> bool {
        self.block_active
    }

    fn full_solver<C: LinearOp<T = f64, V = V, M = M, C = NalgebraContext>>(
        &mut self,
        op: &C,
    ) -> &mut NalgebraLU<f64> {
        self.full.get_or_insert_with(|| {
            let mut lu = NalgebraLU::default();
            lu.set_sparsity(op);
            lu
        })
    }

    fn solve_impl(&self, x: &mut V, transpose: bool) -> Result<(), LaError> {
        match (&self.block, &self.full) {
            (Some(block), _) if self.block_active => {
                if x.inner().nrows() != 2 * block.n || x.inner().ncols() != 1 {
                    return Err(LaError::LinearSolverError(LinearSolverError::LuSolveFailed));
                }
                block.solve(x.inner_mut().as_mut_slice(), transpose)
            }
            (_, Some(full)) if transpose => full.solve_transpose_in_place(x),
            (_, Some(full)) => full.solve_in_place(x),
            _ => Err(LaError::LinearSolverError(
                LinearSolverError::LuNotInitialized,
            )),
        }
    }
}

impl LinearSolver<M> for DenseBlockLu {
    fn set_sparsity<C: LinearOp<T = f64, V = V, M = M, C = NalgebraContext>>(&mut self, op: &C) {
        self.block = (op.nrows() == op.ncols())
            .then(|| Block::new(op.nrows(), *op.context()))
            .flatten();
        self.full = None;
        self.block_active = false;
    }

    fn set_linearisation<C: LinearOp<T = f64, V = V, M = M, C = NalgebraContext>>(
        &mut self,
        op: &C,
    ) {
        if let Some(block) = self.block.as_mut() {
            op.matrix_inplace(&mut block.a);
            if block.factorize() {
                self.block_active = true;
                return;
            }
        }
        self.block_active = false;
        self.full_solver(op).set_linearisation(op);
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
    use super::super::newton_fixture::{assert_solves, newton, newton_of};
    use super::*;
    use nalgebra::DMatrix;

    fn mat(a: &DMatrix<f64>) -> M {
        let ctx = NalgebraContext::default();
        let mut m = M::zeros(a.nrows(), a.ncols(), ctx);
        m.inner_mut().copy_from(a);
        m
    }

    fn check(solver: &DenseBlockLu, a: &DMatrix<f64>) {
        assert_solves::<M, _>(solver, a, NalgebraContext::default());
    }

    #[test]
    fn block_elimination_solves_the_newton_matrix() {
        let mut solver = DenseBlockLu::default();
        solver.set_sparsity(&Fixed(&mat(&newton(0.01))));
        for c in [0.01, 0.37, 2.0] {
            let a = newton(c);
            solver.set_linearisation(&Fixed(&mat(&a)));
            assert!(solver.used_block());
            check(&solver, &a);
        }
    }

    /// S on the stack (every fixed order, the largest included) and by diffsol's LU above.
    #[test]
    fn both_lus_of_the_schur_complement_solve_it() {
        for n in [1, 2, 6, STACK_LU_MAX_DOFS, STACK_LU_MAX_DOFS + 1, 20] {
            let mut solver = DenseBlockLu::default();
            solver.set_sparsity(&Fixed(&mat(&newton_of(n, 0.1))));
            let stack = matches!(
                solver.block.as_ref().map(|b| &b.s_lu),
                Some(SchurLu::Stack(_))
            );
            assert_eq!(stack, n <= STACK_LU_MAX_DOFS, "n = {n}");
            for c in [0.01, 0.37, 2.0] {
                let a = newton_of(n, c);
                solver.set_linearisation(&Fixed(&mat(&a)));
                assert!(solver.used_block(), "n = {n}");
                check(&solver, &a);
            }
        }
    }

    /// A singular S is refused by either LU, not solved into infinities.
    #[test]
    fn a_singular_schur_complement_is_refused() {
        for n in [3, STACK_LU_MAX_DOFS + 2] {
            let mut a = newton_of(n, 0.0);
            a.view_mut((n, n), (n, n)).fill(0.0);
            let mut solver = DenseBlockLu::default();
            solver.set_sparsity(&Fixed(&mat(&a)));
            solver.set_linearisation(&Fixed(&mat(&a)));
            assert!(solver.used_block());
            let mut x = V::from_slice(&vec![1.0; 2 * n], NalgebraContext::default());
            assert!(solver.solve_in_place(&mut x).is_err(), "n = {n}");
        }
    }

    #[test]
    fn a_matrix_without_the_block_form_is_factorized_whole() {
        let mut solver = DenseBlockLu::default();
        let a = newton(0.2);
        solver.set_sparsity(&Fixed(&mat(&a)));
        for (i, j) in [(0, 1), (2, 2), (1, 4)] {
            let mut b = a.clone();
            b[(i, j)] += 0.25;
            solver.set_linearisation(&Fixed(&mat(&b)));
            assert!(!solver.used_block(), "({i}, {j})");
            check(&solver, &b);
        }
        // And back to the block form.
        solver.set_linearisation(&Fixed(&mat(&a)));
        assert!(solver.used_block());
        check(&solver, &a);
    }
}
