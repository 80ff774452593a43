//! The nonlinear excavator (docs/model.md §10): the same machine as the linear assembly, but
//! with nothing linearized in the plane of the manipulator.
//!
//! - Exact kinematics at every instant: the chain of [`Chain`] evaluated at the current q
//!   (not only at rest), the undercarriage L1 a free planar body (x1, z1 = θ0, θ1), the joints
//!   θ3…θ5 as deviations from the pose.
//! - M(q) and the velocity terms from the same kinetic energy as the linear M:
//!   T = ½ Σ m |ṙ|² + ½ Σ J_y φ̇², so the generalized inertia force is
//!   Σ m J_pᵀ (J_p q̈ + q̇ᵀ H_p q̇) + Σ J_y ω ωᵀ q̈ (φ is linear in q, ω constant); J_p by dual
//!   numbers, q̇ᵀ H_p q̇ by one hyper-dual pass along q̇.
//! - Gravity unexpanded: Q = −g Σ m ∂z_p/∂q.
//! - Ground: unilateral Winkler shoes with stick/slip tangential contact ([`ground`]).
//! - Cylinders: chamber pressures from their oil content with cavitation and relief
//!   ([`chambers`]), the eq. 16 friction as a viscous force on the piston, end stops.
//! - Slew θ2 is not part of this model: large slew is a three-dimensional problem. The
//!   output takes θ2 from the linear block, which is decoupled (docs/model.md §2).
//!
//! Everything is generic over [`Scalar`], so the integrator's Jacobian-vector products are
//! exact (dual numbers through the whole right-hand side, the M(q) solve included).
//!
//! State layout ([`NSTATES`] = 20): q (x1, z1, θ1, θ3, θ4, θ5), q̇, the six chambers' oil
//! content s (boom head, boom rod, stick head, stick rod, bucket head, bucket rod: the order
//! of the `static` event's chambers), and the two tangential anchors (near, far track).

pub mod chambers;
pub mod ground;

use super::excavator::{cylinder_damping, head_volume, rod_volume};
use super::kinematics::{Chain, Scalar, G, P};
use super::ExcavatorAssembly;
use crate::error::Violation;
use crate::model::excavator::{ExcavatorModel, KineticEnergyForm};
use crate::model::NonlinearSettings;
use chambers::ChamberLaw;
use ground::Shoe;
use num_dual::{Dual, HyperDual};

/// In-plane generalized coordinates, in state order.
pub const PLANAR: [&str; NQ] = ["x1", "theta0", "theta1", "theta3", "theta4", "theta5"];
/// Number of in-plane generalized coordinates.
pub const NQ: usize = 6;
/// Number of chambers (two per cylinder).
pub const NCH: usize = 6;
/// Offset of the chambers' oil content in the state.
pub const CHAMBERS_AT: usize = 2 * NQ;
/// Offset of the tangential anchors in the state.
pub const ANCHORS_AT: usize = 2 * NQ + NCH;
/// Length of the state vector.
pub const NSTATES: usize = 2 * NQ + NCH + 2;

/// End-stop contact stiffness per cylinder [N/m]: steel on steel through the cushion, two
/// orders above the oil column's stiffness (about 1e7 N/m), so that the stop, not the oil,
/// sets the limit.
pub const STOP_STIFFNESS_N_PER_M: f64 = 1e9;
/// Hunt-Crossley damping of the end stops [s/m]: F = k δ (1 + λ δ̇), λ = 1.5 (1 − e) / v
/// gives a coefficient of restitution e ≈ 0.5 at an impact speed of 0.5 m/s.
pub const STOP_DAMPING_S_PER_M: f64 = 1.5;
/// Relaxation time of the sliding tangential anchor [s] (elasto-plastic friction): while a
/// shoe slides its force is exactly μN and the spring's excess stretch relaxes with this
/// time constant; 1 ms is far below every period of the machine (see docs/model.md §10 for
/// its measured effect).
pub const FRICTION_RELAXATION_S: f64 = 1e-3;
/// Once the machine has tipped (its mass centre past the tipping line with the far track in
/// the air), the integration follows it this much further [rad] and stops: the fall itself,
/// with booms and buckets meeting the ground, is not modelled.
pub const FOLLOW_AFTER_TIPPING_RAD: f64 = 0.1;
/// The integration stops at this tilt in any case [rad] (70°).
pub const MAX_TILT_RAD: f64 = 1.2;

/// One cylinder group (n identical cylinders in parallel) of the nonlinear model.
#[derive(Debug, Clone, PartialEq)]
pub struct CylinderLaw {
    /// `boom`, `stick`, `bucket`.
    pub name: String,
    pub count: f64,
    pub head_area_m2: f64,
    pub rod_area_m2: f64,
    pub c_min_m: f64,
    pub c_max_m: f64,
    pub dead_head_m3: f64,
    pub dead_rod_m3: f64,
    /// Eq. 16 viscous friction b_c per cylinder [N·s/m] (0 with dampers off).
    pub damping_ns_per_m: f64,
    /// End-stop stiffness per cylinder [N/m] (0 with end stops off).
    pub stop_stiffness_n_per_m: f64,
    /// Hunt-Crossley λ [s/m] (0 with dampers off).
    pub stop_damping_s_per_m: f64,
    /// Static force per cylinder at rest [N] (positive pushing).
    pub static_force_n: f64,
}

impl CylinderLaw {
    /// Head chamber volume at length c, before the floor.
    fn raw_head_volume<D: Scalar>(&self, c: D) -> D {
        (c - self.c_min_m) * self.head_area_m2 + self.dead_head_m3
    }
    /// Rod chamber volume at length c, before the floor.
    fn raw_rod_volume<D: Scalar>(&self, c: D) -> D {
        (-c + self.c_max_m) * self.rod_area_m2 + self.dead_rod_m3
    }
    fn head_volume<D: Scalar>(&self, c: D) -> D {
        floor_volume(self.raw_head_volume(c), self.dead_head_m3)
    }
    fn rod_volume<D: Scalar>(&self, c: D) -> D {
        floor_volume(self.raw_rod_volume(c), self.dead_rod_m3)
    }

    /// End-stop force per cylinder at length c and rate ċ [N], positive pushing.
    fn stop_force<D: Scalar>(&self, c: D, c_dot: D) -> D {
        let zero = D::from(0.0);
        if self.stop_stiffness_n_per_m == 0.0 {
            return zero;
        }
        let hc = |delta: D, rate: D| {
            let damp = rate * self.stop_damping_s_per_m + 1.0;
            if damp.re() > 0.0 {
                delta * damp * self.stop_stiffness_n_per_m
            } else {
                zero
            }
        };
        if c.re() < self.c_min_m {
            hc(-c + self.c_min_m, -c_dot)
        } else if c.re() > self.c_max_m {
            -hc(c - self.c_max_m, c_dot)
        } else {
            zero
        }
    }

    /// Elastic energy of the end stops at length c [J] (all n cylinders).
    fn stop_energy(&self, c: f64) -> f64 {
        let d = (self.c_min_m - c).max(0.0) + (c - self.c_max_m).max(0.0);
        0.5 * self.count * self.stop_stiffness_n_per_m * d * d
    }
}

/// A chamber volume never below a thousandth of its dead volume (a piston driven that far
/// into its stop has left any physical range; the floor keeps the logarithm finite).
fn floor_volume<D: Scalar>(v: D, dead: f64) -> D {
    let min = 1e-3 * dead.max(1e-9);
    if v.re() < min {
        D::from(min)
    } else {
        v
    }
}

/// The machine's nonlinear equations of motion, ready to be evaluated at any state.
#[derive(Debug, Clone)]
pub struct NonlinearModel {
    chain: Chain,
    kinetic: KineticEnergyForm,
    pub cylinders: [CylinderLaw; 3],
    pub chambers: [ChamberLaw; NCH],
    /// Near (X = +a, manipulator side) and far track.
    pub shoes: [Shoe; 2],
    pub tangential_stiffness_n_per_m: f64,
    pub friction_coefficient: f64,
    /// Relaxation time of the sliding anchors [s] (`FRICTION_RELAXATION_S`; a field so
    /// that its effect can be measured).
    pub friction_relaxation_s: f64,
    /// Joints θ3…θ5 held fixed (the rigid-block limit): only x1, z1, θ1 move.
    pub locked_joints: bool,
    pub total_mass_kg: f64,
    /// The tipping line: the near track's outer edge, in L1's frame (s, z) [m].
    pub tipping_edge: [f64; 2],
    /// Gravity potential at rest [J].
    rest_gravity_j: f64,
    /// Cylinder lengths at rest [m].
    rest_lengths: [f64; 3],
    /// Whether the rest state is a static equilibrium (false when the far track carries
    /// nothing at rest: the machine then starts level on its near track and moves).
    pub rest_is_equilibrium: bool,
}

/// What one evaluation of the dynamics gives.
struct Dynamics<D> {
    /// M(q) (in-plane).
    mass: [[D; NQ]; NQ],
    /// Generalized forces less the velocity terms: M q̈ = force.
    force: [D; NQ],
    /// Time derivatives of the chamber states and anchors.
    chamber_rates: [D; NCH],
    anchor_rates: [D; 2],
}

/// Chain coordinates [θ0, θ1, θ2, θ3, θ4, θ5] from the in-plane q (θ2 = 0: slew is not in
/// the plane).
fn chain_q<D: Scalar>(q: &[D]) -> [D; 6] {
    [q[1], q[2], D::from(0.0), q[3], q[4], q[5]]
}

/// Absolute-angle rates ω_i = ∂φ_i/∂q in in-plane coordinates.
fn omegas(form: KineticEnergyForm) -> [[f64; NQ]; 5] {
    let mut w = [[0.0; NQ]; 5];
    match form {
        KineticEnergyForm::RigidBody => {
            // φ1 = φ2 = θ1, φ3 = θ1 + θ3, φ4 = φ3 + θ4, φ5 = φ4 + θ5.
            for (i, wi) in w.iter_mut().enumerate() {
                wi[2] = 1.0;
                for (j, x) in wi.iter_mut().enumerate().skip(3) {
                    if j < i + 2 && i >= 2 {
                        *x = 1.0;
                    }
                }
            }
        }
        KineticEnergyForm::JointRate => {
            w[0][2] = 1.0;
            w[1][2] = 1.0;
            w[2][3] = 1.0;
            w[3][4] = 1.0;
            w[4][5] = 1.0;
        }
    }
    w
}

/// Solve the symmetric positive definite system A x = b on the index set `free` by
/// Cholesky, generic over dual numbers; entries outside `free` get 0.
#[allow(clippy::needless_range_loop)] // the textbook index form reads as the algorithm
fn cholesky_solve<D: Scalar>(a: &[[D; NQ]; NQ], b: &[D; NQ], free: &[usize]) -> Option<[D; NQ]> {
    let n = free.len();
    let zero = D::from(0.0);
    let mut l = [[zero; NQ]; NQ];
    for i in 0..n {
        for j in 0..=i {
            let mut sum = a[free[i]][free[j]];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            if i == j {
                if sum.re() <= 0.0 || !sum.re().is_finite() {
                    return None;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    let mut y = [zero; NQ];
    for i in 0..n {
        let mut sum = b[free[i]];
        for k in 0..i {
            sum -= l[i][k] * y[k];
        }
        y[i] = sum / l[i][i];
    }
    let mut x = [zero; NQ];
    for i in (0..n).rev() {
        let mut sum = y[i];
        for k in i + 1..n {
            sum -= l[k][i] * x[k];
        }
        x[i] = sum / l[i][i];
    }
    let mut out = [zero; NQ];
    for (i, &f) in free.iter().enumerate() {
        out[f] = x[i];
    }
    Some(out)
}

/// What a user reads at one instant (f64).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// In-plane q (x1, z1, θ1, θ3, θ4, θ5), deviations from rest.
    pub q: [f64; NQ],
    /// Vertical reactions of the near and far track [N] (≥ 0).
    pub near_track_n: f64,
    pub far_track_n: f64,
    /// Largest penetration of the far shoe [m]; negative: its clearance above the ground.
    pub far_penetration_m: f64,
    /// Chamber pressures [Pa], in chamber order.
    pub pressures_pa: [f64; NCH],
    /// Relief flows out of each chamber [m³/s].
    pub relief_flows_m3_s: [f64; NCH],
    /// Whether each chamber is on its cavitation floor.
    pub cavitating: [bool; NCH],
    /// Whether each cylinder is on an end stop, and its stop force (all n) [N].
    pub stop_forces_n: [f64; 3],
    /// Combined mass centre and the tipping edge, global (X, Z) [m].
    pub mass_centre: [f64; 2],
    pub tipping_edge: [f64; 2],
    /// Kinetic and potential energy (relative to rest) [J].
    pub kinetic_j: f64,
    pub potential_j: f64,
}

impl Observation {
    /// The far track has lifted: it carries nothing.
    pub fn far_lifted(&self) -> bool {
        self.far_track_n <= 0.0
    }

    /// Lift of the far shoe's lowest point above the ground [m] (0 in contact).
    pub fn far_lift_m(&self) -> f64 {
        (-self.far_penetration_m).max(0.0)
    }

    /// Past the point of no return: the combined mass centre beyond the tipping line with
    /// the far track off the ground.
    pub fn tipped(&self) -> bool {
        self.far_lifted() && self.mass_centre[0] >= self.tipping_edge[0]
    }

    /// Energy still missing to tip [J]: lifting the weight W to put the mass centre over the
    /// edge, W (R − z_rel), less the kinetic energy (Housner's balance, all motion counted
    /// as if it went into rocking). Negative: enough energy to tip.
    pub fn energy_margin_to_tipping_j(&self, weight_n: f64) -> f64 {
        let dx = self.mass_centre[0] - self.tipping_edge[0];
        let dz = self.mass_centre[1] - self.tipping_edge[1];
        weight_n * (dx.hypot(dz) - dz) - self.kinetic_j
    }
}

impl NonlinearModel {
    /// Build the nonlinear model of a validated, assembled machine. Violations (a relief
    /// setting the chamber exceeds at rest, a chain that cannot be evaluated) carry pointers
    /// under `at` (`/model`).
    pub fn new(
        model: &ExcavatorModel,
        asm: &ExcavatorAssembly,
        settings: &NonlinearSettings,
        at: &str,
    ) -> Result<NonlinearModel, Vec<Violation>> {
        let chain = Chain::new(model);
        let e = asm.oil.bulk_modulus_pa;
        let eta = asm.oil.viscosity_pa_s;
        let internal = |what: &str| vec![Violation::new(at, format!("{what} at the pose"))];
        let rest = [0.0; 6];
        let (_, lengths) = chain
            .masses_and_lengths(&rest)
            .ok_or_else(|| internal("the kinematics cannot be evaluated"))?;
        // Static forces: F_i i_c n = ∂V_g/∂θ_j (virtual work), with the exact gradient.
        let mut dv = [0.0; 6];
        let mut dc = [[0.0; 6]; 3];
        for j in 0..6 {
            let mut q = [num_dual::Dual64::from(0.0); 6];
            q[j] = q[j].derivative();
            dv[j] = chain
                .gravity_potential(&q)
                .ok_or_else(|| internal("the gravity gradient cannot be evaluated"))?
                .eps;
            let (_, cl) = chain
                .masses_and_lengths(&q)
                .ok_or_else(|| internal("the cylinder lengths cannot be evaluated"))?;
            for i in 0..3 {
                dc[i][j] = cl[i].eps;
            }
        }
        let mut violations = Vec::new();
        let mut cylinders = Vec::with_capacity(3);
        let mut chambers = Vec::with_capacity(NCH);
        let pb = settings.base_pressure_pa;
        for (i, (key, cyl)) in model.cylinders.iter().into_iter().enumerate() {
            let n = cyl.count as f64;
            let (a1, a2) = (cyl.head_area_m2(), cyl.rod_area_m2());
            let ic = dc[i][i + 3];
            let force = dv[i + 3] / ic / n;
            // The unloaded chamber sits at the base pressure; the loaded one carries the
            // static force on top of what the base pressure pushes back.
            let (p_head, p_rod) = if force >= 0.0 {
                ((force + pb * a2) / a1, pb)
            } else {
                (pb, (-force + pb * a1) / a2)
            };
            let relief = cyl.relief_setting_pa();
            for (side, p) in [("head", p_head), ("rod", p_rod)] {
                if settings.relief && p >= relief {
                    violations.push(Violation::new(
                        format!("{at}/cylinders/{key}/relief_pa"),
                        format!(
                            "the relief setting {:.2} MPa is below the {key} {side} chamber's static pressure {:.2} MPa (base pressure included): the valve would stand open at rest",
                            relief / 1e6,
                            p / 1e6
                        ),
                    ));
                }
            }
            let c = lengths[i];
            for (side, p, v0, area) in [
                ("head", p_head, head_volume(cyl, c), a1),
                ("rod", p_rod, rod_volume(cyl, c), a2),
            ] {
                chambers.push(ChamberLaw {
                    name: format!("{key} {side}"),
                    bulk_modulus_pa: e,
                    rest_volume_m3: v0,
                    rest_pressure_pa: p,
                    relief_pa: settings.relief.then_some(relief),
                    relief_gain: ChamberLaw::relief_gain_for(area, n, relief),
                    cavitation: settings.cavitation,
                });
            }
            cylinders.push(CylinderLaw {
                name: key.to_string(),
                count: n,
                head_area_m2: a1,
                rod_area_m2: a2,
                c_min_m: cyl.c_min_m,
                c_max_m: cyl.c_max_m,
                dead_head_m3: cyl.dead_volume_head_m3,
                dead_rod_m3: cyl.dead_volume_rod_m3,
                damping_ns_per_m: if settings.dampers {
                    cylinder_damping(cyl, eta)
                } else {
                    0.0
                },
                stop_stiffness_n_per_m: if settings.end_stops {
                    STOP_STIFFNESS_N_PER_M
                } else {
                    0.0
                },
                stop_damping_s_per_m: if settings.dampers {
                    STOP_DAMPING_S_PER_M
                } else {
                    0.0
                },
                static_force_n: force,
            });
        }
        if !violations.is_empty() {
            return Err(violations);
        }
        let g = &asm.ground;
        let s = &model.support;
        let (k_o, a, w, h) = (
            g.k_o_n_per_m,
            g.half_gauge_m,
            s.shoe_width_m,
            s.centre_height_m,
        );
        let st = &asm.statics;
        // A machine levelled on its site: each track's ground carries its static reaction
        // with the undercarriage level. A far track that carries nothing at rest touches its
        // ground unloaded, and the near one carries the weight.
        let rest_is_equilibrium = st.far_track_n > 0.0 && st.near_track_n > 0.0;
        let (d_near, d_far) = if rest_is_equilibrium {
            (st.near_track_n / k_o, st.far_track_n / k_o)
        } else if st.far_track_n <= 0.0 {
            (st.weight_n / k_o, 0.0)
        } else {
            (0.0, st.weight_n / k_o)
        };
        let two_e_po = if settings.dampers && k_o > 0.0 {
            g.b_o_ns_per_m / k_o
        } else {
            0.0
        };
        let shoe = |centre: f64, depth0: f64| Shoe {
            centre_m: centre,
            width_m: w,
            depth_m: h,
            kappa: k_o / w,
            two_e_po,
            ground_z_m: -h + depth0,
        };
        let mut nl = NonlinearModel {
            total_mass_kg: chain.total_mass(),
            chain,
            kinetic: model.kinetic_energy,
            cylinders: cylinders
                .try_into()
                .map_err(|_| internal("three cylinders"))?,
            chambers: chambers.try_into().map_err(|_| internal("six chambers"))?,
            shoes: [shoe(a, d_near), shoe(-a, d_far)],
            tangential_stiffness_n_per_m: settings
                .tangential_stiffness_n_per_m
                .or(s.tangential_stiffness_n_per_m)
                .unwrap_or(k_o),
            friction_coefficient: settings.friction_coefficient,
            friction_relaxation_s: FRICTION_RELAXATION_S,
            locked_joints: false,
            tipping_edge: [a + 0.5 * w, -h],
            rest_gravity_j: 0.0,
            rest_lengths: lengths,
            rest_is_equilibrium,
        };
        nl.rest_gravity_j = nl
            .chain
            .gravity_potential(&[0.0; 6])
            .ok_or_else(|| internal("the gravity potential cannot be evaluated"))?;
        Ok(nl)
    }

    /// The state at rest, with the initial deviations `q0` and rates `v0` (in-plane order).
    pub fn initial_state(&self, q0: &[f64; NQ], v0: &[f64; NQ]) -> Vec<f64> {
        let mut y = vec![0.0; NSTATES];
        y[..NQ].copy_from_slice(q0);
        y[NQ..2 * NQ].copy_from_slice(v0);
        for (j, ch) in self.chambers.iter().enumerate() {
            y[CHAMBERS_AT + j] = ch.rest_state();
        }
        y
    }

    /// The in-plane coordinates that move (all, or x1, z1, θ1 with the joints locked).
    fn free(&self) -> &'static [usize] {
        if self.locked_joints {
            &[0, 1, 2]
        } else {
            &[0, 1, 2, 3, 4, 5]
        }
    }

    /// The dynamics at state y: M(q), the forces and the rates of the internal states.
    fn dynamics<D: Scalar>(&self, y: &[D]) -> Option<Dynamics<D>> {
        let zero = D::from(0.0);
        let (q, v) = (&y[..NQ], &y[NQ..2 * NQ]);
        let cq = chain_q(q);
        // Chain coordinate index of each in-plane coordinate (x1 is not a chain coordinate).
        const CHAIN_OF: [Option<usize>; NQ] = [None, Some(0), Some(1), Some(3), Some(4), Some(5)];

        // Positions, J_p and ∂c/∂q: one dual pass per in-plane coordinate.
        let (rest_points, lengths) = self.chain.masses_and_lengths(&cq)?;
        let np = rest_points.len();
        let mut jx = vec![[zero; NQ]; np];
        let mut jz = vec![[zero; NQ]; np];
        let mut dc = [[zero; NQ]; 3];
        for (k, ci) in CHAIN_OF.iter().enumerate() {
            match ci {
                None => {
                    for row in jx.iter_mut() {
                        row[k] = D::from(1.0);
                    }
                }
                Some(ci) => {
                    let mut dq = cq.map(Dual::<D, f64>::from_re);
                    dq[*ci].eps = D::from(1.0);
                    let (pts, cl) = self.chain.masses_and_lengths(&dq)?;
                    for (p, (_, pt)) in pts.iter().enumerate() {
                        jx[p][k] = pt.x.eps;
                        jz[p][k] = pt.z.eps;
                    }
                    for i in 0..3 {
                        dc[i][k] = cl[i].eps;
                    }
                }
            }
        }
        // q̇ᵀ H_p q̇ along the chain coordinates (x1 enters linearly: no curvature).
        let mut hq = cq.map(HyperDual::<D, f64>::from_re);
        for (k, ci) in CHAIN_OF.iter().enumerate() {
            if let Some(ci) = ci {
                hq[*ci].eps1 = v[k];
                hq[*ci].eps2 = v[k];
            }
        }
        let (hpts, _) = self.chain.masses_and_lengths(&hq)?;

        // M(q) = Σ m J_pᵀ J_p + Σ J_y ω ωᵀ; force = −Σ m J_pᵀ (q̇ᵀ H_p q̇) − ∇V_g + the rest.
        let mut mass = [[zero; NQ]; NQ];
        let mut force = [zero; NQ];
        for p in 0..np {
            let m = rest_points[p].0;
            let (ax, az) = (hpts[p].1.x.eps1eps2, hpts[p].1.z.eps1eps2);
            for r in 0..NQ {
                for c in 0..NQ {
                    mass[r][c] += (jx[p][r] * jx[p][c] + jz[p][r] * jz[p][c]) * m;
                }
                force[r] -= (jx[p][r] * ax + jz[p][r] * az) * m;
                force[r] -= jz[p][r] * (G * m);
            }
        }
        for (i, w) in omegas(self.kinetic).iter().enumerate() {
            let jy = self.chain.j_y[i];
            for r in 0..NQ {
                for c in 0..NQ {
                    if w[r] != 0.0 && w[c] != 0.0 {
                        mass[r][c] += D::from(jy * w[r] * w[c]);
                    }
                }
            }
        }

        // Cylinders: chambers, eq. 16 friction, end stops.
        let mut chamber_rates = [zero; NCH];
        for (i, cyl) in self.cylinders.iter().enumerate() {
            let c = lengths[i];
            let c_dot = (0..NQ).fold(zero, |acc, k| acc + dc[i][k] * v[k]);
            let (vh, vr) = (cyl.head_volume(c), cyl.rod_volume(c));
            let (ch, cr) = (&self.chambers[2 * i], &self.chambers[2 * i + 1]);
            let sh = y[CHAMBERS_AT + 2 * i];
            let sr = y[CHAMBERS_AT + 2 * i + 1];
            let (ph, pr) = (ch.pressure(sh, vh), cr.pressure(sr, vr));
            chamber_rates[2 * i] = -ch.relief_flow(ph) / vh;
            chamber_rates[2 * i + 1] = -cr.relief_flow(pr) / vr;
            let per = ph * cyl.head_area_m2 - pr * cyl.rod_area_m2 - c_dot * cyl.damping_ns_per_m
                + cyl.stop_force(c, c_dot);
            let total = per * cyl.count;
            for k in 0..NQ {
                force[k] += total * dc[i][k];
            }
        }

        // Ground: both shoes, vertical Winkler resultants and tangential stick/slip.
        let (x1, z1, th) = (q[0], q[1], q[2]);
        let (vx, vz, w1) = (v[0], v[1], v[2]);
        let _ = vx;
        let (sin, cos) = th.sin_cos();
        let mut anchor_rates = [zero; 2];
        for (i, shoe) in self.shoes.iter().enumerate() {
            let contact = shoe.contact(z1, th, vz, w1);
            let n = contact.force;
            let h = shoe.depth_m;
            let c = shoe.centre_m;
            let mut fx = zero;
            if self.friction_coefficient > 0.0 {
                let kt = self.tangential_stiffness_n_per_m;
                let stretch = x1 + cos * c + sin * h - c - y[ANCHORS_AT + i];
                let cap = n * (self.friction_coefficient / kt);
                let held = if stretch.re() > cap.re() {
                    cap
                } else if stretch.re() < -cap.re() {
                    -cap
                } else {
                    stretch
                };
                fx = -held * kt;
                anchor_rates[i] = (stretch - held) * (1.0 / self.friction_relaxation_s);
            }
            force[0] += fx;
            force[1] += n;
            force[2] += cos * contact.moment_s + sin * n * h + (cos * h - sin * c) * fx;
        }

        Some(Dynamics {
            mass,
            force,
            chamber_rates,
            anchor_rates,
        })
    }

    /// ẏ = f(y): the right-hand side handed to the integrator (explicit form: diffsol's mass
    /// matrix cannot depend on the state, so M(q) q̈ = Q is solved here, by Cholesky).
    /// None where the state has left the model (a linkage that cannot close, M not positive
    /// definite).
    pub fn rhs<D: Scalar>(&self, y: &[D], dy: &mut [D]) -> Option<()> {
        let d = self.dynamics(y)?;
        let acc = cholesky_solve(&d.mass, &d.force, self.free())?;
        let free = self.free();
        for k in 0..NQ {
            dy[k] = if free.contains(&k) {
                y[NQ + k]
            } else {
                D::from(0.0)
            };
            dy[NQ + k] = acc[k];
        }
        dy[CHAMBERS_AT..CHAMBERS_AT + NCH].copy_from_slice(&d.chamber_rates);
        dy[ANCHORS_AT..ANCHORS_AT + 2].copy_from_slice(&d.anchor_rates);
        Some(())
    }

    /// The combined mass centre and the tipping edge at state y, global (X, Z) [m] (cheap:
    /// positions only).
    pub fn mass_centre_and_edge(&self, y: &[f64]) -> Option<([f64; 2], [f64; 2])> {
        let q = &y[..NQ];
        let (points, _) = self.chain.masses_and_lengths(&chain_q(q))?;
        let mtot: f64 = points.iter().map(|p| p.0).sum();
        let (mut x, mut z) = (0.0, 0.0);
        for (m, p) in &points {
            x += m * p.x / mtot;
            z += m * p.z / mtot;
        }
        let (sin, cos) = q[2].sin_cos();
        let [es, ez] = self.tipping_edge;
        Some((
            [x + q[0], z],
            [q[0] + es * cos - ez * sin, q[1] + es * sin + ez * cos],
        ))
    }

    /// The machine is lying over: tipped and rotated [`FOLLOW_AFTER_TIPPING_RAD`] past the
    /// point of no return, or tilted past [`MAX_TILT_RAD`]. The integration ends there.
    pub fn lies_over(&self, y: &[f64]) -> bool {
        if y[2].abs() > MAX_TILT_RAD {
            return true;
        }
        let Some((cm, edge)) = self.mass_centre_and_edge(y) else {
            return true;
        };
        let far_clear = self.shoes[1].max_penetration(y[1], y[2]) < 0.0;
        let beyond = (cm[0] - edge[0]).atan2(cm[1] - edge[1]);
        far_clear && beyond > FOLLOW_AFTER_TIPPING_RAD
    }

    /// The total weight [N].
    pub fn weight_n(&self) -> f64 {
        G * self.total_mass_kg
    }

    /// Everything a user reads at state y.
    pub fn observe(&self, y: &[f64]) -> Option<Observation> {
        let d = self.dynamics(y)?;
        let (q, v) = (&y[..NQ], &y[NQ..2 * NQ]);
        let cq = chain_q(q);
        let (points, lengths) = self.chain.masses_and_lengths(&cq)?;
        let mut kinetic = 0.0;
        for r in 0..NQ {
            for c in 0..NQ {
                kinetic += 0.5 * v[r] * d.mass[r][c] * v[c];
            }
        }
        let (x1, z1, th) = (q[0], q[1], q[2]);
        let mtot: f64 = points.iter().map(|p| p.0).sum();
        let cm = points.iter().fold(P { x: 0.0, z: 0.0 }, |acc, (m, p)| P {
            x: acc.x + m * p.x / mtot,
            z: acc.z + m * p.z / mtot,
        });
        let gravity = G * points.iter().map(|(m, p)| m * p.z).sum::<f64>() - self.rest_gravity_j;
        let (sin, cos) = th.sin_cos();
        let [es, ez] = self.tipping_edge;
        let edge = [x1 + es * cos - ez * sin, z1 + es * sin + ez * cos];
        let mut potential = gravity;
        let mut reactions = [0.0; 2];
        for (i, shoe) in self.shoes.iter().enumerate() {
            reactions[i] = shoe.contact(z1, th, v[1], v[2]).force;
            potential += shoe.energy(z1, th) - shoe.energy(0.0, 0.0);
            if self.friction_coefficient > 0.0 {
                let kt = self.tangential_stiffness_n_per_m;
                let c = shoe.centre_m;
                let stretch = x1 + cos * c + sin * shoe.depth_m - c - y[ANCHORS_AT + i];
                let cap = reactions[i] * self.friction_coefficient / kt;
                let held = stretch.clamp(-cap, cap);
                potential += 0.5 * kt * held * held;
            }
        }
        let mut pressures = [0.0; NCH];
        let mut flows = [0.0; NCH];
        let mut cavitating = [false; NCH];
        let mut stops = [0.0; 3];
        for (i, cyl) in self.cylinders.iter().enumerate() {
            let c = lengths[i];
            let rest = self.rest_lengths[i];
            for (j, vol, raw, vol0) in [
                (
                    2 * i,
                    cyl.head_volume(c),
                    cyl.raw_head_volume(c),
                    cyl.head_volume(rest),
                ),
                (
                    2 * i + 1,
                    cyl.rod_volume(c),
                    cyl.raw_rod_volume(c),
                    cyl.rod_volume(rest),
                ),
            ] {
                let ch = &self.chambers[j];
                let s = y[CHAMBERS_AT + j];
                pressures[j] = ch.pressure(s, vol);
                flows[j] = ch.relief_flow(pressures[j]);
                let m = ch.rest_volume_m3 * s.exp();
                cavitating[j] = ch.cavitation && vol >= m;
                // Below the volume floor the pressure holds: its work on the volume swept
                // beyond the floor is stored too (docs/model.md §10.3).
                let beyond_floor = pressures[j] * (vol - raw);
                potential += cyl.count
                    * (ch.energy(s, vol) + beyond_floor - ch.energy(ch.rest_state(), vol0));
            }
            potential += cyl.stop_energy(c);
            stops[i] = cyl.count * cyl.stop_force(c, 0.0).abs();
        }
        let mut out = [0.0; NQ];
        out.copy_from_slice(q);
        Some(Observation {
            q: out,
            near_track_n: reactions[0],
            far_track_n: reactions[1],
            far_penetration_m: self.shoes[1].max_penetration(z1, th),
            pressures_pa: pressures,
            relief_flows_m3_s: flows,
            cavitating,
            stop_forces_n: stops,
            mass_centre: [cm.x + x1, cm.z],
            tipping_edge: edge,
            kinetic_j: kinetic,
            potential_j: potential,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_spd_system_on_a_subset() {
        let mut a = [[0.0; NQ]; NQ];
        for (i, row) in a.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x = if i == j { 4.0 + i as f64 } else { 0.5 };
            }
        }
        let b = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let x = cholesky_solve(&a, &b, &[0, 1, 2, 3, 4, 5]).unwrap();
        for i in 0..NQ {
            let r: f64 = (0..NQ).map(|j| a[i][j] * x[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-12);
        }
        let x = cholesky_solve(&a, &b, &[0, 1, 2]).unwrap();
        assert_eq!(&x[3..], &[0.0; 3]);
        for i in 0..3 {
            let r: f64 = (0..3).map(|j| a[i][j] * x[j]).sum::<f64>() - b[i];
            assert!(r.abs() < 1e-12);
        }
    }
}
