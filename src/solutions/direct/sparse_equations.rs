//! The first-order form handed to diffsol as its matrices: the Jacobian
//! J = [[0, I], [−K, −F]] and the mass blkdiag(I, M) are built once from the sparse M, F, K
//! and given to the solver with their sparsity patterns, so nothing is probed (the closure
//! builder finds patterns by feeding NaN through the right-hand side, O(n²) time and
//! memory). The system is linear: f(y) = J y, and the Jacobian is never re-evaluated.

use super::first_order::FirstOrderForm;
use crate::system::SparseSystem;
use diffsol::op::OpStatistics;
use diffsol::{
    ConstantOp, FaerContext, FaerSparseMat, FaerVec, LinearOp, Matrix, NonLinearOp,
    NonLinearOpJacobian, OdeEquations, OdeEquationsRef, Op, ParameterisedOp, UnitCallable, Vector,
    VectorCommon,
};
use faer::sparse::{SparseColMat, SymbolicSparseColMat, Triplet};
use std::cell::RefCell;

type M = FaerSparseMat<f64>;
type V = FaerVec<f64>;

/// blkdiag(I, M) ẏ = J y for y = [q, q̇].
pub(super) struct SparseLinearOde {
    nstates: usize,
    /// The products of f and of the mass by compressed rows (no fill of the output, no
    /// scatter): what the solver calls once per Newton iteration.
    form: FirstOrderForm,
    jac: M,
    jac_pattern: SymbolicSparseColMat<usize>,
    mass: M,
    mass_pattern: SymbolicSparseColMat<usize>,
    y0: Vec<f64>,
    ctx: FaerContext,
    stats: RefCell<OpStatistics>,
}

/// A diffsol sparse matrix and its pattern from (row, column, value) entries.
fn matrix(
    n: usize,
    entries: Vec<(usize, usize, f64)>,
    ctx: &FaerContext,
) -> Result<(M, SymbolicSparseColMat<usize>), String> {
    let triplets: Vec<Triplet<usize, usize, f64>> = entries
        .iter()
        .map(|&(i, j, v)| Triplet::new(i, j, v))
        .collect();
    let canonical = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets)
        .map_err(|e| format!("sparse matrix: {e:?}"))?;
    let pattern = canonical
        .symbolic()
        .to_owned()
        .map_err(|e| format!("{e:?}"))?;
    // The same entries in the canonical (column-major, sorted) order, so that diffsol's
    // matrix has exactly this pattern.
    let s = canonical.as_ref();
    let mut indices = Vec::with_capacity(s.compute_nnz());
    let mut values = Vec::with_capacity(s.compute_nnz());
    for j in 0..n {
        for (i, &v) in s.row_idx_of_col(j).zip(s.val_of_col(j)) {
            indices.push((i, j));
            values.push(v);
        }
    }
    let m = M::try_from_triplets(n, n, indices, values, *ctx)
        .map_err(|e| format!("sparse matrix: {e}"))?;
    Ok((m, pattern))
}

impl SparseLinearOde {
    pub(super) fn new(
        sys: &SparseSystem,
        form: &FirstOrderForm,
        y0: &[f64],
    ) -> Result<Self, String> {
        let n = sys.dofs();
        let ctx = FaerContext::default();
        let mut jac = Vec::with_capacity(n + sys.k.nnz() + sys.f.nnz());
        jac.extend((0..n).map(|i| (i, n + i, 1.0)));
        jac.extend(sys.k.entries().map(|(i, j, v)| (n + i, j, -v)));
        jac.extend(sys.f.entries().map(|(i, j, v)| (n + i, n + j, -v)));
        let mut mass = Vec::with_capacity(n + sys.m.nnz());
        mass.extend((0..n).map(|i| (i, i, 1.0)));
        mass.extend(sys.m.entries().map(|(i, j, v)| (n + i, n + j, v)));
        let (jac, jac_pattern) = matrix(2 * n, jac, &ctx)?;
        let (mass, mass_pattern) = matrix(2 * n, mass, &ctx)?;
        Ok(SparseLinearOde {
            nstates: 2 * n,
            form: form.clone(),
            jac,
            jac_pattern,
            mass,
            mass_pattern,
            y0: y0.to_vec(),
            ctx,
            stats: RefCell::new(OpStatistics::default()),
        })
    }
}

pub(super) struct Rhs<'a>(&'a SparseLinearOde);
pub(super) struct Mass<'a>(&'a SparseLinearOde);
pub(super) struct Init<'a>(&'a SparseLinearOde);

macro_rules! op {
    ($t:ty, $eqn:ident) => {
        impl Op for $t {
            type M = M;
            type V = V;
            type T = f64;
            type C = FaerContext;
            fn context(&self) -> &FaerContext {
                &self.$eqn().ctx
            }
            fn nstates(&self) -> usize {
                self.$eqn().nstates
            }
            fn nout(&self) -> usize {
                self.$eqn().nstates
            }
            fn nparams(&self) -> usize {
                0
            }
            fn statistics(&self) -> OpStatistics {
                self.$eqn().stats.borrow().clone()
            }
        }
    };
}

impl Rhs<'_> {
    fn eqn(&self) -> &SparseLinearOde {
        self.0
    }
}
impl Mass<'_> {
    fn eqn(&self) -> &SparseLinearOde {
        self.0
    }
}
impl Init<'_> {
    fn eqn(&self) -> &SparseLinearOde {
        self.0
    }
}
impl SparseLinearOde {
    fn eqn(&self) -> &SparseLinearOde {
        self
    }
}

op!(Rhs<'_>, eqn);
op!(Mass<'_>, eqn);
op!(Init<'_>, eqn);
op!(SparseLinearOde, eqn);

impl NonLinearOp for Rhs<'_> {
    fn call_inplace(&self, x: &V, _t: f64, y: &mut V) {
        self.0.stats.borrow_mut().increment_call();
        self.0
            .form
            .apply(x.inner().col_as_slice(0), y.inner_mut().col_as_slice_mut(0));
    }
}

impl NonLinearOpJacobian for Rhs<'_> {
    fn jac_mul_inplace(&self, _x: &V, _t: f64, v: &V, y: &mut V) {
        self.0.stats.borrow_mut().increment_jac_mul();
        self.0
            .form
            .apply(v.inner().col_as_slice(0), y.inner_mut().col_as_slice_mut(0));
    }
    fn jacobian_inplace(&self, _x: &V, _t: f64, y: &mut M) {
        self.0.stats.borrow_mut().increment_matrix();
        y.copy_from(&self.0.jac);
    }
    fn jacobian_sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        Some(self.0.jac_pattern.clone())
    }
}

impl LinearOp for Mass<'_> {
    fn gemv_inplace(&self, x: &V, _t: f64, beta: f64, y: &mut V) {
        self.0.form.mass_gemv(
            x.inner().col_as_slice(0),
            beta,
            y.inner_mut().col_as_slice_mut(0),
        );
    }
    fn matrix_inplace(&self, _t: f64, y: &mut M) {
        y.copy_from(&self.0.mass);
    }
    fn sparsity(&self) -> Option<SymbolicSparseColMat<usize>> {
        Some(self.0.mass_pattern.clone())
    }
}

impl ConstantOp for Init<'_> {
    fn call_inplace(&self, _t: f64, y: &mut V) {
        y.copy_from(&V::from_slice(&self.0.y0, self.0.ctx));
    }
}

impl<'a> OdeEquationsRef<'a> for SparseLinearOde {
    type Rhs = Rhs<'a>;
    type Mass = Mass<'a>;
    type Init = Init<'a>;
    type Root = ParameterisedOp<'a, UnitCallable<M>>;
    type Out = ParameterisedOp<'a, UnitCallable<M>>;
    type Reset = ParameterisedOp<'a, UnitCallable<M>>;
}

impl OdeEquations for SparseLinearOde {
    fn rhs(&self) -> Rhs<'_> {
        Rhs(self)
    }
    fn mass(&self) -> Option<Mass<'_>> {
        Some(Mass(self))
    }
    fn init(&self) -> Init<'_> {
        Init(self)
    }
    fn set_params(&mut self, _p: &V) {}
    fn get_params(&self, _p: &mut V) {}
}
