//! Exact solution y(t) = Σ c_j v_j e^{λ_j t}, or e^{A t} y0 when the basis is ill-conditioned
//! (docs/model.md §7, "exact modal solution"). This is the reference the direct methods are
//! checked against, so both evaluations are exact up to rounding: no time stepping error.

use super::SolveError;
use crate::analysis::{self, ComplexModes, NormalModes};
use crate::sparse::dot;
use crate::system::{LinearSystem, SparseSystem};
use faer::linalg::solvers::Solve;
use nalgebra::{DMatrix, DVector};
use num_complex::Complex64;
use schemars::JsonSchema;
use serde::Serialize;

/// How the exact solution is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ExactMethod {
    /// Superposition of complex modes.
    ComplexModes,
    /// Matrix exponential e^{A t} (eigenvector basis ill-conditioned).
    MatrixExponential,
    /// The truncated modal solution: the system projected onto its lowest k normal modes,
    /// solved exactly there, q = Φ u (large systems; `truncation` says what it leaves out).
    TruncatedModal,
}

/// What the truncated modal solution leaves out of the initial state.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Truncation {
    /// Normal modes superposed, of `dofs`.
    pub modes: usize,
    pub dofs: usize,
    /// ‖q(0) − Φ Φᵀ M q(0)‖_M / ‖q(0)‖_M: the part of the initial displacement the modes
    /// cannot represent (0 when q(0) = 0).
    pub displacement_residual: f64,
    /// The same for the initial velocity q̇(0).
    pub velocity_residual: f64,
}

/// Modal superposition: the coordinates c = V⁻¹ y0 of the initial state in the eigenbasis.
///
/// For a real system the modes come in conjugate pairs whose contributions are conjugate,
/// so only one member of each pair is kept, with weight 2 (half the work). On a uniform
/// grid the modal factors are advanced by the recurrence e^{λ(t+h)} = e^{λt}·e^{λh}
/// (complex products instead of exponentials), re-anchored by direct exponentials every
/// [`REANCHOR`] samples so that rounding cannot accumulate.
struct Modal {
    lambda: Vec<Complex64>,
    /// Columns w_j c_j v_j (w_j = 2 for a kept pair member, 1 for a real mode), so that
    /// y(t) = Re Σ_j (w_j c_j v_j) e^{λ_j t}: their real and imaginary parts, column after
    /// column (2n each), plain slices for the per-sample sum.
    vectors_re: Vec<f64>,
    vectors_im: Vec<f64>,
    /// 2n.
    rows: usize,
    /// Cache of the last evaluation: t, e^{λ_j t}, the step h and e^{λ_j h}, samples since
    /// the last direct evaluation.
    cache: Option<ModalCache>,
}

struct ModalCache {
    t: f64,
    factors: Vec<Complex64>,
    step: Option<(f64, Vec<Complex64>)>,
    since_anchor: usize,
}

/// Samples between direct evaluations of the modal exponentials.
const REANCHOR: usize = 64;

/// Propagation by the matrix exponential, with the last state cached so that a monotonic
/// uniform grid costs one exponential and one matrix-vector product per sample.
struct Exponential {
    a: DMatrix<f64>,
    y0: DVector<f64>,
    /// (t, y(t)) of the last evaluation.
    last: Option<(f64, DVector<f64>)>,
    /// (Δt, e^{A Δt}) of the last forward increment.
    step: Option<(f64, DMatrix<f64>)>,
}

enum Evaluation {
    Modal(Modal),
    Exponential(Exponential),
    Truncated(Box<Truncated>),
}

/// The exact solution of the projected system z = [u, u̇] (2k states), mapped back by Φ.
struct Truncated {
    shapes: DMatrix<f64>,
    reduced: ExactSolution,
    z: Vec<f64>,
    truncation: Truncation,
}

/// The exact response of the homogeneous system from y0 = [q(0), q̇(0)].
pub struct ExactSolution {
    eval: Evaluation,
    /// The initial state: the solution at t = 0 by definition, returned as given rather
    /// than re-summed from the modes (which leaves round-off, ~1e-18, where y0 is 0).
    y0: Vec<f64>,
}

/// Two increments closer than this share one e^{A Δt}: SAME_STEP_REL · (|Δt| + |t|). A time t
/// is itself only known to an ulp of t, so sample times k·Δt differ from their neighbours
/// by Δt ± a few ulp(t), far more than ulp(Δt). Reusing the cached exponential shifts the
/// state by at most that much in time (|ẏ|·4ε·|t|); the shift does not accumulate because
/// the state is re-anchored at the requested t each time and Σ (Δt_cached − Δt_k) telescopes.
const SAME_STEP_REL: f64 = 4.0 * f64::EPSILON;

impl ExactSolution {
    /// Build the exact solution. Uses the matrix exponential when the eigenvector condition
    /// number exceeds `max_condition` (the modal coordinates c = V⁻¹ y0 then lose about
    /// log10 κ digits), or when V cannot be factorized at all. The modal error is about
    /// κ·ε relative, so `max_condition` ≈ 1e4 … 1e5 keeps the promised 1e-10; a defective
    /// (critically damped) eigenvalue gives κ ≈ 1e8 and always takes the fallback then.
    pub fn new(
        sys: &LinearSystem,
        modes: &ComplexModes,
        y0: &[f64],
        max_condition: f64,
    ) -> Result<ExactSolution, SolveError> {
        let nn = 2 * sys.dofs();
        if y0.len() != nn {
            return Err(SolveError::Setup(format!(
                "the initial state has {} entries, expected {nn}",
                y0.len()
            )));
        }
        if y0.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::Setup("the initial state is not finite".into()));
        }
        if modes.vectors.nrows() != nn
            || modes.vectors.ncols() != nn
            || modes.eigenvalues.len() != nn
        {
            return Err(SolveError::Setup(
                "the complex modes do not belong to this system".into(),
            ));
        }
        let well_conditioned =
            modes.condition_number.is_finite() && modes.condition_number <= max_condition;
        if well_conditioned {
            if let Some(modal) = Modal::new(modes, y0) {
                return Ok(ExactSolution {
                    eval: Evaluation::Modal(modal),
                    y0: y0.to_vec(),
                });
            }
        }
        let a = analysis::state_matrix(sys).map_err(|e| SolveError::Setup(e.to_string()))?;
        Ok(ExactSolution {
            eval: Evaluation::Exponential(Exponential {
                a,
                y0: DVector::from_column_slice(y0),
                last: None,
                step: None,
            }),
            y0: y0.to_vec(),
        })
    }

    /// The truncated modal solution of a large system on its computed normal modes
    /// (`normal.shapes`, ΦᵀMΦ = I): u(0) = ΦᵀM q(0), u̇(0) = ΦᵀM q̇(0), the projected system
    /// `reduced` (see `analysis::projected_system`) solved exactly from there, q = Φ u,
    /// q̇ = Φ u̇. O(k n) memory, O(k n) per sample.
    pub fn truncated(
        sys: &SparseSystem,
        normal: &NormalModes,
        reduced: &LinearSystem,
        reduced_modes: &ComplexModes,
        y0: &[f64],
        max_condition: f64,
    ) -> Result<ExactSolution, SolveError> {
        let n = sys.dofs();
        let phi = &normal.shapes;
        let k = phi.ncols();
        if y0.len() != 2 * n || phi.nrows() != n || reduced.dofs() != k {
            return Err(SolveError::Setup(
                "the modes do not belong to this system".into(),
            ));
        }
        if y0.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::Setup("the initial state is not finite".into()));
        }
        // Project one half of y0 (displacement or velocity): coordinates and residual.
        let project = |x: &[f64]| -> (Vec<f64>, f64) {
            let mx = sys.m.times(x);
            let u: Vec<f64> = (0..k).map(|j| dot(phi.column(j).as_slice(), &mx)).collect();
            let norm2 = dot(x, &mx);
            if norm2 <= 0.0 {
                return (u, 0.0);
            }
            let mut r = x.to_vec();
            for (j, &uj) in u.iter().enumerate() {
                r.iter_mut()
                    .zip(phi.column(j).iter())
                    .for_each(|(ri, p)| *ri -= uj * p);
            }
            let res2 = dot(&r, &sys.m.times(&r)).max(0.0);
            (u, (res2 / norm2).sqrt())
        };
        let (u0, displacement_residual) = project(&y0[..n]);
        let (v0, velocity_residual) = project(&y0[n..]);
        let z0: Vec<f64> = u0.into_iter().chain(v0).collect();
        let inner = ExactSolution::new(reduced, reduced_modes, &z0, max_condition)?;
        Ok(ExactSolution {
            eval: Evaluation::Truncated(Box::new(Truncated {
                shapes: phi.clone(),
                reduced: inner,
                z: vec![0.0; 2 * k],
                truncation: Truncation {
                    modes: k,
                    dofs: n,
                    displacement_residual,
                    velocity_residual,
                },
            })),
            y0: y0.to_vec(),
        })
    }

    pub fn method(&self) -> ExactMethod {
        match self.eval {
            Evaluation::Modal(_) => ExactMethod::ComplexModes,
            Evaluation::Exponential(_) => ExactMethod::MatrixExponential,
            Evaluation::Truncated(_) => ExactMethod::TruncatedModal,
        }
    }

    /// What a truncated modal solution leaves out (`None` for the full solutions).
    pub fn truncation(&self) -> Option<&Truncation> {
        match &self.eval {
            Evaluation::Truncated(t) => Some(&t.truncation),
            _ => None,
        }
    }

    /// The state [q, q̇] at time t (2n entries) into `out`. Any t is allowed (also t < 0 and
    /// out of order); `&mut self` because the exponential path caches its last state.
    ///
    /// # Panics
    /// When `out` does not have 2n entries (a programming error, not user input).
    pub fn state_at(&mut self, t: f64, out: &mut [f64]) {
        // The truncated solution starts from the projection of y0, not y0 itself.
        if t == 0.0 && !matches!(self.eval, Evaluation::Truncated(_)) {
            out.copy_from_slice(&self.y0);
            return;
        }
        match &mut self.eval {
            Evaluation::Modal(m) => m.state_at(t, out),
            Evaluation::Exponential(e) => e.state_at(t, out),
            Evaluation::Truncated(tr) => tr.state_at(t, out),
        }
    }
}

impl Modal {
    fn new(modes: &ComplexModes, y0: &[f64]) -> Option<Modal> {
        // V c = y0 by faer's partial-pivoting LU (fast at large 2n); a singular V shows up
        // as non-finite c and sends the caller to the matrix exponential.
        let nn = y0.len();
        let v = crate::linalg::faer_view(&modes.vectors);
        let mut rhs = faer::Mat::<Complex64>::from_fn(nn, 1, |i, _| Complex64::new(y0[i], 0.0));
        v.partial_piv_lu().solve_in_place(rhs.as_mut());
        let c: Vec<Complex64> = (0..nn).map(|i| rhs[(i, 0)]).collect();
        if c.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
            return None;
        }
        // Keep one member of each conjugate pair: λ_j with Im > 0 whose conjugate is also
        // an eigenvalue (to rounding); real eigenvalues are kept as they are.
        let lam = &modes.eigenvalues;
        let scale = lam.iter().map(|l| l.norm()).fold(0.0, f64::max).max(1.0);
        let tol = 1e-9 * scale;
        let mut keep = Vec::new();
        let mut used = vec![false; nn];
        for j in 0..nn {
            if used[j] {
                continue;
            }
            used[j] = true;
            if lam[j].im.abs() <= tol {
                keep.push((j, 1.0));
                continue;
            }
            let partner = (0..nn).find(|&k| !used[k] && (lam[k] - lam[j].conj()).norm() <= tol);
            match partner {
                Some(k) => {
                    used[k] = true;
                    let top = if lam[j].im > 0.0 { j } else { k };
                    keep.push((top, 2.0));
                }
                // No partner (not a real system's spectrum): keep it alone.
                None => keep.push((j, 1.0)),
            }
        }
        let scaled_vectors = DMatrix::from_fn(nn, keep.len(), |i, col| {
            let (j, w) = keep[col];
            modes.vectors[(i, j)] * c[j] * w
        });
        Some(Modal {
            lambda: keep.iter().map(|&(j, _)| lam[j]).collect(),
            vectors_re: scaled_vectors.iter().map(|v| v.re).collect(),
            vectors_im: scaled_vectors.iter().map(|v| v.im).collect(),
            rows: nn,
            cache: None,
        })
    }

    /// Bring the cached e^{λ_j t} of every kept mode to t, by recurrence on a repeated step.
    fn advance(&mut self, t: f64) {
        let direct = |lambda: &[Complex64], t: f64| -> Vec<Complex64> {
            lambda.iter().map(|l| (l * t).exp()).collect()
        };
        let next = match self.cache.take() {
            Some(mut c) if t > c.t && c.since_anchor < REANCHOR => {
                let h = t - c.t;
                let same = c
                    .step
                    .as_ref()
                    .is_some_and(|(h0, _)| (h - h0).abs() <= 1e-12 * (h0.abs() + t.abs()));
                if !same {
                    c.step = Some((h, direct(&self.lambda, h)));
                }
                if let Some((_, e)) = &c.step {
                    for (f, e) in c.factors.iter_mut().zip(e) {
                        *f *= e;
                    }
                }
                c.t = t;
                c.since_anchor += 1;
                c
            }
            old => ModalCache {
                t,
                factors: direct(&self.lambda, t),
                step: old.and_then(|c| c.step),
                since_anchor: 0,
            },
        };
        self.cache = Some(next);
    }

    fn state_at(&mut self, t: f64, out: &mut [f64]) {
        let nn = self.rows;
        assert_eq!(out.len(), nn, "state length");
        out.iter_mut().for_each(|v| *v = 0.0);
        self.advance(t);
        let Some(cache) = &self.cache else { return };
        let columns = self
            .vectors_re
            .chunks_exact(nn)
            .zip(self.vectors_im.chunks_exact(nn));
        for ((re, im), e) in columns.zip(&cache.factors) {
            for ((o, vr), vi) in out.iter_mut().zip(re).zip(im) {
                // Re(v e) without forming the complex product.
                *o += vr * e.re - vi * e.im;
            }
        }
    }
}

impl Truncated {
    fn state_at(&mut self, t: f64, out: &mut [f64]) {
        let k = self.shapes.ncols();
        let n = self.shapes.nrows();
        assert_eq!(out.len(), 2 * n, "state length");
        self.reduced.state_at(t, &mut self.z);
        // [q v] = Φ [u v]: one product (n × k by k × 2), out holding q then v.
        crate::linalg::product(
            faer::MatMut::from_column_major_slice_mut(out, n, 2),
            crate::linalg::real_view(&self.shapes),
            faer::MatRef::from_column_major_slice(&self.z, k, 2),
        );
    }
}

impl Exponential {
    fn state_at(&mut self, t: f64, out: &mut [f64]) {
        assert_eq!(out.len(), self.y0.len(), "state length");
        let y = match self.last.take() {
            Some((t_last, y_last)) if t >= t_last => {
                let dt = t - t_last;
                if dt == 0.0 {
                    y_last
                } else {
                    let step = match self.step.take() {
                        Some((h, e)) if (dt - h).abs() <= SAME_STEP_REL * (h.abs() + t.abs()) => {
                            (h, e)
                        }
                        _ => (dt, (&self.a * dt).exp()),
                    };
                    let y = &step.1 * y_last;
                    self.step = Some(step);
                    y
                }
            }
            // Backwards or first call: from y0 directly, e^{A t} y0.
            _ => (&self.a * t).exp() * &self.y0,
        };
        out.copy_from_slice(y.as_slice());
        self.last = Some((t, y));
    }
}
