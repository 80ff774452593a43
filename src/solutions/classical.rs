//! The paper's classical modal superposition (eq. 18): q = Φ u, modal equations decoupled
//! by dropping the off-diagonal part of ΦᵀFΦ. Exact only for proportional damping; it is
//! reported as the paper's method, with its error against the exact solution.

use crate::analysis::NormalModes;
use crate::system::LinearSystem;
use nalgebra::DMatrix;

/// One decoupled modal equation ü + c u̇ + k u = 0 (c = 2ζω = (ΦᵀFΦ)_jj, k = ω²), solved
/// in closed form as u(t) = e^{αt} [u0 C(t) + (u̇0 − α u0) S(t)] with α = −c/2 and
/// - under-damped (β² = k − c²/4 > 0): C = cos βt, S = sin βt / β;
/// - critically damped (β = 0): C = 1, S = t;
/// - over-damped or ω² < 0 (β² < 0, β := √(c²/4 − k)): C = cosh βt, S = sinh βt / β.
///
/// This form is continuous through critical damping (no 1/(r1 − r2) cancellation) and also
/// covers ω² ≤ 0 (rigid-body drift, statically unstable growth).
#[derive(Debug, Clone)]
struct ModalOscillator {
    alpha: f64,
    /// β² (signed as above: > 0 oscillatory, < 0 hyperbolic).
    beta_sq: f64,
    u0: f64,
    /// u̇0 − α u0.
    w0: f64,
}

impl ModalOscillator {
    /// (e^{αt} C(t), e^{αt} S(t)).
    fn basis(&self, t: f64) -> (f64, f64) {
        if self.beta_sq > 0.0 {
            let b = self.beta_sq.sqrt();
            let e = (self.alpha * t).exp();
            (e * (b * t).cos(), e * (b * t).sin() / b)
        } else if self.beta_sq < 0.0 {
            let b = (-self.beta_sq).sqrt();
            let bt = (b * t).abs();
            if bt < 1.0 {
                // sinh and cosh directly: no overflow here, and no cancellation.
                let e = (self.alpha * t).exp();
                (e * (b * t).cosh(), e * (b * t).sinh() / b)
            } else {
                // e^{αt} cosh βt from the two exponentials, which keeps e^{(α−β)t} → 0
                // finite where cosh βt alone would overflow; |βt| ≥ 1 bounds the cancellation.
                let ep = ((self.alpha + b) * t).exp();
                let em = ((self.alpha - b) * t).exp();
                (0.5 * (ep + em), 0.5 * (ep - em) / b)
            }
        } else {
            ((self.alpha * t).exp(), (self.alpha * t).exp() * t)
        }
    }

    fn displacement(&self, t: f64) -> f64 {
        let (c, s) = self.basis(t);
        self.u0 * c + self.w0 * s
    }

    /// (u, u̇) at t in closed form: u̇ = u0 (α e^{αt}C − β² e^{αt}S) + w0 (α e^{αt}S + e^{αt}C)
    /// (C' = −β² S, S' = C in every regime). u is [`ModalOscillator::displacement`]'s.
    fn state(&self, t: f64) -> [f64; 2] {
        let (c, s) = self.basis(t);
        let a = self.alpha;
        [
            self.u0 * c + self.w0 * s,
            self.u0 * (a * c - self.beta_sq * s) + self.w0 * (a * s + c),
        ]
    }

    /// The exact transition matrix over h, row-major: (u, u̇)(t + h) = Φ(h) (u, u̇)(t). Its
    /// columns are the closed-form responses to (1, 0) and (0, 1):
    /// Φ = [[e^{αh}C − α e^{αh}S, e^{αh}S], [−k e^{αh}S, e^{αh}C + α e^{αh}S]], k = α² + β².
    fn transition(&self, h: f64) -> [f64; 4] {
        let (c, s) = self.basis(h);
        let a = self.alpha;
        let k = a * a + self.beta_sq;
        [c - a * s, s, -k * s, c + a * s]
    }
}

/// Samples between closed-form evaluations of the oscillators on a uniform grid.
const REANCHOR: usize = 64;

/// Two increments closer than this (relative to |h| + |t|) share one transition matrix:
/// sample times k·Δt differ from their neighbours by Δt ± a few ulp(t).
const SAME_STEP_REL: f64 = 4.0 * f64::EPSILON;

/// The oscillators' states at the last grid time, and the step they advance by.
#[derive(Debug, Clone)]
struct GridCache {
    t: f64,
    /// (u_j, u̇_j) at t.
    states: Vec<[f64; 2]>,
    /// The step h and every oscillator's Φ(h).
    step: Option<(f64, Vec<[f64; 4]>)>,
    since_anchor: usize,
}

/// Classical modal superposition from the undamped normal modes.
pub struct ClassicalModal {
    shapes: DMatrix<f64>,
    oscillators: Vec<ModalOscillator>,
    /// [`ClassicalModal::displacement_on_grid`]'s recurrence state.
    grid: Option<GridCache>,
}

impl ClassicalModal {
    /// Modal initial conditions u(0) = ΦᵀM q(0), u̇(0) = ΦᵀM q̇(0) (ΦᵀMΦ = I). `y0` is
    /// [q(0), q̇(0)]; entries beyond its length count as zero, so a short slice cannot panic.
    pub fn new(sys: &LinearSystem, modes: &NormalModes, y0: &[f64]) -> ClassicalModal {
        let n = sys.dofs();
        let get = |i: usize| y0.get(i).copied().unwrap_or(0.0);
        let q0: Vec<f64> = (0..n).map(get).collect();
        let v0: Vec<f64> = (0..n).map(|i| get(n + i)).collect();
        // Φᵀ (M q): two sparse matrix-vector products, not the n³ product ΦᵀM.
        let sparse = sys.to_sparse();
        let m = &sparse.m;
        let u0 = modes
            .shapes
            .tr_mul(&nalgebra::DVector::from_vec(m.times(&q0)));
        let ud0 = modes
            .shapes
            .tr_mul(&nalgebra::DVector::from_vec(m.times(&v0)));
        let nm = modes.shapes.ncols();
        let oscillators = (0..nm)
            .map(|j| {
                let c = modes.modal_damping[(j, j)];
                let k = modes.modes.get(j).map_or(0.0, |m| m.omega_squared);
                let alpha = -0.5 * c;
                let beta_sq = k - 0.25 * c * c;
                // β² within rounding of zero is critical damping: the oscillatory and
                // hyperbolic forms both tend to the critical one there.
                let beta_sq = if beta_sq.abs() <= 1e-14 * (k.abs() + 0.25 * c * c) {
                    0.0
                } else {
                    beta_sq
                };
                ModalOscillator {
                    alpha,
                    beta_sq,
                    u0: u0[j],
                    w0: ud0[j] - alpha * u0[j],
                }
            })
            .collect();
        ClassicalModal {
            shapes: modes.shapes.clone(),
            oscillators,
            grid: None,
        }
    }

    /// The displacements q(t) = Φ u(t) (n entries) into `out`.
    ///
    /// # Panics
    /// When `out` does not have n entries (a programming error, not user input).
    pub fn displacement_at(&self, t: f64, out: &mut [f64]) {
        assert_eq!(out.len(), self.shapes.nrows(), "displacement length");
        superpose(
            &self.shapes,
            self.oscillators.iter().map(|o| o.displacement(t)),
            out,
        );
    }

    /// The same displacements as [`ClassicalModal::displacement_at`], for times that
    /// increase in equal steps (a run's sample grid): each oscillator's (u, u̇) is advanced
    /// by its exact transition matrix Φ(h) (four products instead of an exponential and a
    /// sine and cosine), and taken again in closed form every [`REANCHOR`] samples, on any
    /// other step, or backwards, so that rounding cannot accumulate.
    ///
    /// # Panics
    /// When `out` does not have n entries (a programming error, not user input).
    pub fn displacement_on_grid(&mut self, t: f64, out: &mut [f64]) {
        assert_eq!(out.len(), self.shapes.nrows(), "displacement length");
        let oscillators = &self.oscillators;
        let anchored = |t: f64, step: Option<(f64, Vec<[f64; 4]>)>| GridCache {
            t,
            states: oscillators.iter().map(|o| o.state(t)).collect(),
            step,
            since_anchor: 0,
        };
        let grid = match self.grid.take() {
            Some(mut g) if t > g.t && g.since_anchor < REANCHOR => {
                let h = t - g.t;
                let same = g
                    .step
                    .as_ref()
                    .is_some_and(|(h0, _)| (h - h0).abs() <= SAME_STEP_REL * (h0.abs() + t.abs()));
                if same {
                    if let Some((_, phi)) = &g.step {
                        for (x, p) in g.states.iter_mut().zip(phi) {
                            *x = [p[0] * x[0] + p[1] * x[1], p[2] * x[0] + p[3] * x[1]];
                        }
                    }
                    g.t = t;
                    g.since_anchor += 1;
                    g
                } else {
                    // A new step: closed form here, its transition matrices for the next.
                    let phi = oscillators.iter().map(|o| o.transition(h)).collect();
                    anchored(t, Some((h, phi)))
                }
            }
            old => anchored(t, old.and_then(|g| g.step)),
        };
        superpose(&self.shapes, grid.states.iter().map(|x| x[0]), out);
        self.grid = Some(grid);
    }
}

/// out = Σ_j u_j φ_j: the modal displacements `u` (one per oscillator, in order) times the
/// mode shapes (the columns of `shapes`), summed in the same order for every caller.
fn superpose(shapes: &DMatrix<f64>, u: impl Iterator<Item = f64>, out: &mut [f64]) {
    let n = out.len();
    if n >= crate::linalg::PARALLEL_FROM_DOFS {
        // One faer product (n × k by k × 1): blocked and SIMD, 0.19 → 0.03 s for 101
        // samples of 50 modes at 20 000 DOF. Small systems keep the loop below, without a
        // product's dispatch (and this copy of u) per sample.
        let u: Vec<f64> = u.take(shapes.ncols()).collect();
        let k = u.len();
        crate::linalg::product(
            faer::MatMut::from_column_major_slice_mut(out, n, 1),
            crate::linalg::real_view(shapes).subcols(0, k),
            faer::MatRef::from_column_major_slice(&u, k, 1),
        );
        return;
    }
    out.iter_mut().for_each(|v| *v = 0.0);
    if n == 0 {
        return;
    }
    for (u, shape) in u.zip(shapes.as_slice().chunks_exact(n)) {
        for (o, phi) in out.iter_mut().zip(shape) {
            *o += phi * u;
        }
    }
}
