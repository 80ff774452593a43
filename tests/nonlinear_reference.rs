//! The nonlinear model's equations of motion (docs/model.md §10) against a second,
//! independent Lagrangian, state by state, in milliseconds.
//!
//! The reference writes every energy of the nonlinear machine out again from the request's
//! fields: the kinetic energy from finite-difference velocities of each member's mass centre
//! and rotation (the chain of tests/common/machine.rs, at any q, with x1 added), gravity,
//! the Winkler shoes by their own integral of ½ κ δ₊², the chambers' oil energy
//! E (V ln(V/m) − V + m) with their rest pressures from the statics, the tangential springs
//! and the end stops ½ n k δ². The accelerations of `NonlinearModel::rhs` must then satisfy
//! Lagrange's equations d/dt ∂T/∂q̇ − ∂T/∂q + ∂V/∂q = Q, with Q the forces that have no
//! potential (the tangential contact, the dampers), at states that visit every branch: at
//! rest, moving, the far track lifted, the near track in partial contact, the stick cylinder
//! in its stroke-end stop, a chamber cavitating, a relief valve open, a shoe slipping, every
//! damper on. `observe` must report the same energies, reactions, pressures and flows.
//!
//! The long runs of tests/nonlinear.rs check what these equations do over time; this file
//! checks the equations themselves, so that a wrong term fails here at once.

mod common;

use common::machine::{Machine, G};
use excavator_dyn::assembly::nonlinear::chambers::{
    RELIEF_OVERRIDE_FRACTION, RELIEF_RATED_PISTON_SPEED_M_S,
};
use excavator_dyn::assembly::nonlinear::{
    NonlinearModel, ANCHORS_AT, CHAMBERS_AT, NCH, NQ, NSTATES, STOP_DAMPING_S_PER_M,
    STOP_STIFFNESS_N_PER_M,
};
use excavator_dyn::assembly::{self, ExcavatorAssembly};
use excavator_dyn::model::excavator::ExcavatorModel;
use excavator_dyn::model::{Limits, Model, NonlinearSettings};
use nalgebra::{DMatrix, DVector};

/// d/de f(e) at e = 0, fourth-order central difference with step h.
fn diff(h: f64, f: impl Fn(f64) -> f64) -> f64 {
    (8.0 * (f(h) - f(-h)) - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h)
}

/// In-plane q (x1, z1 = θ0, θ1, θ3, θ4, θ5) → the chain's q (θ0…θ5, slew θ2 = 0).
fn chain_q(q: &[f64]) -> [f64; 6] {
    [q[1], q[2], 0.0, q[3], q[4], q[5]]
}

fn shifted(q: &[f64], dir: &[f64], e: f64) -> [f64; NQ] {
    std::array::from_fn(|k| q[k] + e * dir[k])
}

fn unit(k: usize) -> [f64; NQ] {
    std::array::from_fn(|j| if j == k { 1.0 } else { 0.0 })
}

/// ∫ f over [lo, hi] by Simpson's rule: exact for the polynomials of degree ≤ 3 it is given.
fn simpson(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    (hi - lo) / 6.0 * (f(lo) + 4.0 * f(0.5 * (lo + hi)) + f(hi))
}

/// The part of [lo, hi] where the linear function d(s) is positive (None when empty).
fn where_positive(lo: f64, hi: f64, d: impl Fn(f64) -> f64) -> Option<(f64, f64)> {
    let (a, b) = (d(lo), d(hi));
    match (a > 0.0, b > 0.0) {
        (true, true) => Some((lo, hi)),
        (false, false) => None,
        _ => {
            let root = lo + (hi - lo) * a / (a - b);
            Some(if a > 0.0 { (lo, root) } else { (root, hi) })
        }
    }
}

/// The nonlinear machine's energies and forces written out again.
struct Reference<'a> {
    m: Machine<'a>,
    settings: NonlinearSettings,
    /// Ground spring per track, its damper, half gauge, shoe width, depth of the shoe
    /// bottom below O1, tangential stiffness.
    k_o: f64,
    b_o: f64,
    a: f64,
    w: f64,
    h: f64,
    kt: f64,
    /// Penetration of each shoe at rest (near, far): its static reaction / k_o.
    rest_depth: [f64; 2],
    /// Chamber order: boom head, boom rod, stick head, stick rod, bucket head, bucket rod.
    rest_volume: [f64; NCH],
    rest_pressure: [f64; NCH],
    bulk: f64,
}

impl<'a> Reference<'a> {
    fn new(
        model: &'a ExcavatorModel,
        asm: &ExcavatorAssembly,
        settings: NonlinearSettings,
    ) -> Self {
        let m = Machine::new(model, asm.oil.bulk_modulus_pa, asm.oil.viscosity_pa_s);
        for i in 0..3 {
            assert_eq!(
                m.cylinder(i).mass_kg,
                0.0,
                "the reference lumps no cylinder mass"
            );
        }
        let (k_o, b_o, a) = m.ground();
        let (near, far) = m.static_reactions();
        assert!(
            near > 0.0 && far > 0.0,
            "the default machine rests on both tracks"
        );
        let s = &model.support;
        let kt = settings
            .tangential_stiffness_n_per_m
            .or(s.tangential_stiffness_n_per_m)
            .unwrap_or(k_o);
        let mut rest_volume = [0.0; NCH];
        let mut rest_pressure = [0.0; NCH];
        let pb = settings.base_pressure_pa;
        for i in 0..3 {
            let (vh, vr) = m.volumes(i);
            rest_volume[2 * i] = vh;
            rest_volume[2 * i + 1] = vr;
            // Statics by virtual work: n F ∂c/∂θ = ∂V_g/∂θ; the unloaded chamber at the
            // base pressure, the loaded one carries the force on top of it.
            let force = m.gravity_gradient(i + 3) / m.transmission(i) / m.count(i);
            let (a1, a2) = (m.head_area(i), m.rod_area(i));
            let (ph, pr) = if force >= 0.0 {
                ((force + pb * a2) / a1, pb)
            } else {
                (pb, (-force + pb * a1) / a2)
            };
            rest_pressure[2 * i] = ph;
            rest_pressure[2 * i + 1] = pr;
        }
        Reference {
            settings,
            k_o,
            b_o,
            a,
            w: s.shoe_width_m,
            h: s.centre_height_m,
            kt,
            rest_depth: [near / k_o, far / k_o],
            rest_volume,
            rest_pressure,
            bulk: asm.oil.bulk_modulus_pa,
            m,
        }
    }

    /// The state at rest with deviations q and rates v, the anchors where the shoes stand.
    fn state(&self, q: [f64; NQ], v: [f64; NQ]) -> Vec<f64> {
        let mut y = vec![0.0; NSTATES];
        y[..NQ].copy_from_slice(&q);
        y[NQ..2 * NQ].copy_from_slice(&v);
        for j in 0..NCH {
            y[CHAMBERS_AT + j] = self.rest_pressure[j] / self.bulk;
        }
        for i in 0..2 {
            y[ANCHORS_AT + i] = self.shoe_point(&q, self.centre(i))[0] - self.centre(i);
        }
        y
    }

    /// The same state with each tangential spring stretched to `fraction` of what its
    /// contact can hold (|fraction| < 1: both shoes stick).
    fn stretched(&self, mut y: Vec<f64>, fraction: f64) -> Vec<f64> {
        for i in 0..2 {
            let cap = self.settings.friction_coefficient
                * self.reaction(&y[..NQ], &y[NQ..2 * NQ], i)
                / self.kt;
            y[ANCHORS_AT + i] -= fraction * cap;
        }
        y
    }

    fn centre(&self, shoe: usize) -> f64 {
        [self.a, -self.a][shoe]
    }

    /// A point of L1 at local (s, z) in the global plane: O1 moved by (x1, z1), turned by θ1.
    fn l1_point(&self, q: &[f64], local: [f64; 2]) -> [f64; 2] {
        let pose = self.m.pose(&chain_q(q));
        let (sin, cos) = pose.phi[0].sin_cos();
        [
            q[0] + pose.joint[0][0] + cos * local[0] - sin * local[1],
            pose.joint[0][1] + sin * local[0] + cos * local[1],
        ]
    }

    /// The bottom of a shoe at local s across the tracks.
    fn shoe_point(&self, q: &[f64], s: f64) -> [f64; 2] {
        self.l1_point(q, [s, -self.h])
    }

    /// Penetration of shoe i at s below its unloaded ground.
    fn penetration(&self, q: &[f64], i: usize, s: f64) -> f64 {
        (-self.h + self.rest_depth[i]) - self.shoe_point(q, s)[1]
    }

    fn edges(&self, i: usize) -> (f64, f64) {
        (self.centre(i) - 0.5 * self.w, self.centre(i) + 0.5 * self.w)
    }

    /// The ground's force per unit width at s, κ (δ + 2 E_po δ̇) with δ̇ along the rates v;
    /// it acts only where δ > 0 and it is positive ([`Self::bearing`]).
    fn load(&self, q: &[f64], v: &[f64], i: usize, s: f64) -> f64 {
        let two_e_po = if self.settings.dampers {
            self.b_o / self.k_o
        } else {
            0.0
        };
        let rate = diff(1e-4, |e| self.penetration(&shifted(q, v, e), i, s));
        self.k_o / self.w * (self.penetration(q, i, s) + two_e_po * rate)
    }

    /// The part of shoe i the ground pushes on: δ > 0 and the load positive (both linear
    /// in s, so each bounds an interval).
    fn bearing(&self, q: &[f64], v: &[f64], i: usize) -> Option<(f64, f64)> {
        let (lo, hi) = self.edges(i);
        let (lo, hi) = where_positive(lo, hi, |s| self.penetration(q, i, s))?;
        where_positive(lo, hi, |s| self.load(q, v, i, s))
    }

    /// Vertical reaction of shoe i.
    fn reaction(&self, q: &[f64], v: &[f64], i: usize) -> f64 {
        self.bearing(q, v, i)
            .map_or(0.0, |(lo, hi)| simpson(lo, hi, |s| self.load(q, v, i, s)))
    }

    fn shoe_energy(&self, q: &[f64], i: usize) -> f64 {
        let kappa = self.k_o / self.w;
        let (lo, hi) = self.edges(i);
        match where_positive(lo, hi, |s| self.penetration(q, i, s)) {
            None => 0.0,
            Some((lo, hi)) => simpson(lo, hi, |s| 0.5 * kappa * self.penetration(q, i, s).powi(2)),
        }
    }

    /// Stretch of shoe i's tangential spring and the part the contact holds (±μN/k_t).
    fn tangential(&self, y: &[f64], i: usize) -> (f64, f64) {
        let q = &y[..NQ];
        let c = self.centre(i);
        let stretch = self.shoe_point(q, c)[0] - c - y[ANCHORS_AT + i];
        let cap =
            self.settings.friction_coefficient * self.reaction(q, &y[NQ..2 * NQ], i) / self.kt;
        (stretch, stretch.clamp(-cap, cap))
    }

    fn weight(&self) -> f64 {
        G * self.m.model.members.iter().map(|m| m.mass_kg).sum::<f64>()
    }

    /// The combined mass centre, global (X, Z).
    fn mass_centre(&self, q: &[f64]) -> [f64; 2] {
        let pose = self.m.pose(&chain_q(q));
        let members = &self.m.model.members;
        let total: f64 = members.iter().map(|m| m.mass_kg).sum();
        let at = |d: usize| {
            (0..5)
                .map(|i| members[i].mass_kg * self.m.centre(&pose, i)[d])
                .sum::<f64>()
                / total
        };
        [at(0) + q[0], at(1)]
    }

    /// The tipping line: the near track's outer edge, global (X, Z).
    fn tipping_edge(&self, q: &[f64]) -> [f64; 2] {
        self.l1_point(q, [self.a + 0.5 * self.w, -self.h])
    }

    fn length(&self, q: &[f64], i: usize) -> f64 {
        self.m.length(i, &chain_q(q))
    }

    /// Chamber volumes of cylinder i at length c.
    /// Chamber volumes of cylinder i at length c: never below a thousandth of the dead
    /// volume (docs/model.md §10: a piston driven that far has left any physical range).
    fn volumes(&self, i: usize, c: f64) -> (f64, f64) {
        let cyl = self.m.cylinder(i);
        let (h, r) = self.raw_volumes(i, c);
        (
            h.max(1e-3 * cyl.dead_volume_head_m3),
            r.max(1e-3 * cyl.dead_volume_rod_m3),
        )
    }

    fn raw_volumes(&self, i: usize, c: f64) -> (f64, f64) {
        let cyl = self.m.cylinder(i);
        (
            self.m.head_area(i) * (c - cyl.c_min_m) + cyl.dead_volume_head_m3,
            self.m.rod_area(i) * (cyl.c_max_m - c) + cyl.dead_volume_rod_m3,
        )
    }

    /// Oil in chamber j (content s) at volume v: pressure, energy, whether a void is open.
    fn chamber(&self, j: usize, s: f64, v: f64) -> (f64, f64, bool) {
        let m = self.rest_volume[j] * s.exp();
        if self.settings.cavitation && v >= m {
            return (0.0, 0.0, true);
        }
        let e = self.bulk;
        (e * (m / v).ln(), e * (v * (v / m).ln() - v + m), false)
    }

    /// How far cylinder i is driven into a stop at length c (positive: past c_max).
    fn overtravel(&self, i: usize, c: f64) -> f64 {
        let cyl = self.m.cylinder(i);
        (c - cyl.c_max_m).max(0.0) - (cyl.c_min_m - c).max(0.0)
    }

    /// One cylinder's stop force at length c and rate ċ (positive pushing), Hunt-Crossley.
    fn stop_force(&self, i: usize, c: f64, c_dot: f64) -> f64 {
        if !self.settings.end_stops {
            return 0.0;
        }
        let d = self.overtravel(i, c);
        let lambda = if self.settings.dampers {
            STOP_DAMPING_S_PER_M
        } else {
            0.0
        };
        let rate = c_dot * d.signum();
        -d * STOP_STIFFNESS_N_PER_M * (1.0 + lambda * rate).max(0.0)
    }

    fn kinetic(&self, q: &[f64], v: &[f64]) -> f64 {
        let model = self.m.model;
        (0..5)
            .map(|i| {
                let at = |e: f64| self.m.pose(&chain_q(&shifted(q, v, e)));
                let vx = v[0] + diff(1e-3, |e| self.m.centre(&at(e), i)[0]);
                let vz = diff(1e-3, |e| self.m.centre(&at(e), i)[1]);
                let omega = diff(1e-3, |e| at(e).phi[i]);
                let member = &model.members[i];
                0.5 * member.mass_kg * (vx * vx + vz * vz) + 0.5 * member.j_y_kg_m2 * omega * omega
            })
            .sum()
    }

    fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let t = |v: &[f64; NQ]| self.kinetic(q, v);
        let single: Vec<f64> = (0..NQ).map(|j| t(&unit(j))).collect();
        DMatrix::from_fn(NQ, NQ, |j, k| {
            if j == k {
                2.0 * single[j]
            } else {
                t(&shifted(&unit(j), &unit(k), 1.0)) - single[j] - single[k]
            }
        })
    }

    /// Potential energy above rest: gravity, the shoes, the oil, the stops; with the
    /// tangential springs when `springs` (they are conservative only while they stick).
    fn potential(&self, y: &[f64], springs: bool) -> f64 {
        let q = &y[..NQ];
        let rest = [0.0; NQ];
        let mut u = self.m.gravity_potential(&chain_q(q)) - self.m.gravity_potential(&[0.0; 6]);
        for i in 0..2 {
            u += self.shoe_energy(q, i) - self.shoe_energy(&rest, i);
            if springs && self.settings.friction_coefficient > 0.0 {
                u += 0.5 * self.kt * self.tangential(y, i).1.powi(2);
            }
        }
        for i in 0..3 {
            let (c, c0) = (self.length(q, i), self.length(&rest, i));
            let (vh, vr) = self.volumes(i, c);
            let (vh0, vr0) = self.volumes(i, c0);
            let (rh, rr) = self.raw_volumes(i, c);
            for (j, vol, raw, vol0) in [(2 * i, vh, rh, vh0), (2 * i + 1, vr, rr, vr0)] {
                let s0 = self.rest_pressure[j] / self.bulk;
                // Below the floor the pressure holds, and does work on the swept volume.
                let (p, _, _) = self.chamber(j, y[CHAMBERS_AT + j], vol);
                u += self.m.count(i) * p * (vol - raw);
                u += self.m.count(i)
                    * (self.chamber(j, y[CHAMBERS_AT + j], vol).1 - self.chamber(j, s0, vol0).1);
            }
            if self.settings.end_stops {
                u += 0.5 * self.m.count(i) * STOP_STIFFNESS_N_PER_M * self.overtravel(i, c).powi(2);
            }
        }
        u
    }

    /// The generalized forces without a potential: the tangential contact, piston friction
    /// (eq. 16), the stops' damping, the ground's damping.
    fn nonconservative(&self, y: &[f64]) -> [f64; NQ] {
        let (q, v) = (&y[..NQ], &y[NQ..2 * NQ]);
        let mut out = [0.0; NQ];
        for (k, o) in out.iter_mut().enumerate() {
            let dir = unit(k);
            for i in 0..2 {
                let c = self.centre(i);
                if self.settings.friction_coefficient > 0.0 {
                    let dx = diff(1e-4, |e| self.shoe_point(&shifted(q, &dir, e), c)[0]);
                    *o += -self.kt * self.tangential(y, i).1 * dx;
                }
                if self.settings.dampers {
                    // The damping share of the ground's load: the whole load where it
                    // pushes, less its elastic part where δ > 0, on ∂Z/∂q_k.
                    let dz = |s: f64| diff(1e-4, |e| self.shoe_point(&shifted(q, &dir, e), s)[1]);
                    if let Some((lo, hi)) = self.bearing(q, v, i) {
                        *o += simpson(lo, hi, |s| self.load(q, v, i, s) * dz(s));
                    }
                    let (lo, hi) = self.edges(i);
                    if let Some((lo, hi)) = where_positive(lo, hi, |s| self.penetration(q, i, s)) {
                        *o -= simpson(lo, hi, |s| self.load(q, &[0.0; NQ], i, s) * dz(s));
                    }
                }
            }
            for i in 0..3 {
                let dc = diff(1e-4, |e| self.length(&shifted(q, &dir, e), i));
                let c = self.length(q, i);
                let c_dot = diff(1e-4, |e| self.length(&shifted(q, v, e), i));
                let b_c = if self.settings.dampers {
                    self.m.friction(i)
                } else {
                    0.0
                };
                let stop_damping = self.stop_force(i, c, c_dot) - self.stop_force(i, c, 0.0);
                *o += self.m.count(i) * (-b_c * c_dot + stop_damping) * dc;
            }
        }
        out
    }

    /// Lagrange's equations at y: M(q), and the right side d/dt... moved over:
    /// M q̈ = ∂T/∂q − (∂(M q̇)/∂q) q̇ − ∂V/∂q + Q.
    fn lagrange(&self, y: &[f64]) -> (DMatrix<f64>, DVector<f64>) {
        let (q, v) = (&y[..NQ], &y[NQ..2 * NQ]);
        let mass = self.mass_matrix(q);
        let vv = DVector::from_column_slice(v);
        let mut rhs = DVector::from(self.nonconservative(y).to_vec());
        for k in 0..NQ {
            let dir = unit(k);
            rhs[k] += diff(1e-3, |e| self.kinetic(&shifted(q, &dir, e), v));
            rhs[k] -= diff(1e-3, |e| (self.mass_matrix(&shifted(q, v, e)) * &vv)[k]);
            rhs[k] -= diff(1e-5, |e| {
                let mut z = y.to_vec();
                z[k] += e;
                self.potential(&z, false)
            });
        }
        (mass, rhs)
    }
}

fn default_model() -> (ExcavatorModel, ExcavatorAssembly) {
    let req = excavator_dyn::examples::default_request(80.0);
    let asm = assembly::assemble(&req.model, &Limits::default()).unwrap();
    let Model::Excavator(m) = req.model else {
        unreachable!("the default is an excavator")
    };
    (*m, asm.excavator.unwrap())
}

/// Conservative settings: every damper and relief off (the tangential contact is applied
/// as a force, so friction stays on).
fn conservative() -> NonlinearSettings {
    NonlinearSettings {
        dampers: false,
        relief: false,
        ..NonlinearSettings::default()
    }
}

fn close(what: &str, code: f64, reference: f64, tol: f64) {
    assert!(
        (code - reference).abs() <= tol,
        "{what}: model {code:e}, reference {reference:e} (difference {:e}, allowed {tol:e})",
        (code - reference).abs()
    );
}

/// Every check at state y: Lagrange's equations, the energies, the reactions, the
/// chambers, the anchors. Returns the worst relative residual of Lagrange's equations.
fn check_state(label: &str, r: &Reference, nl: &NonlinearModel, y: &[f64]) -> f64 {
    let mut dy = vec![0.0; NSTATES];
    nl.rhs(y, &mut dy)
        .unwrap_or_else(|| panic!("{label}: the model refuses the state"));
    let (q, v) = (&y[..NQ], &y[NQ..2 * NQ]);
    for k in 0..NQ {
        assert_eq!(dy[k], v[k], "{label}: q̇[{k}]");
    }
    // M a against the reference's forces, component by component. Each is scaled by the
    // largest term that enters it (a weight on a lever, an oil spring, a stop), so the
    // tolerance reads as a relative error of the force balance.
    let (mass, forces) = r.lagrange(y);
    let acc = DVector::from_column_slice(&dy[NQ..2 * NQ]);
    let inertia = &mass * &acc;
    let weight = r.weight();
    let mut worst: f64 = 0.0;
    for k in 0..NQ {
        // A weight on a 1 m lever is the floor of the scale: the forces of a state close to
        // rest are small beside the terms that cancel in them.
        let scale = forces[k].abs().max(inertia[k].abs()).max(weight);
        let rel = (inertia[k] - forces[k]).abs() / scale;
        worst = worst.max(rel);
        assert!(
            rel <= 1e-6,
            "{label}: Lagrange's equation for q[{k}]: M a = {:e}, forces {:e} (relative {rel:e})\na = {acc}",
            inertia[k],
            forces[k]
        );
    }
    let o = nl.observe(y).expect("observable");
    let kinetic = r.kinetic(q, v);
    close(
        &format!("{label}: kinetic energy"),
        o.kinetic_j,
        kinetic,
        1e-8 * kinetic + 1e-9,
    );
    let potential = r.potential(y, true);
    // Potential energy: the terms cancel to a small sum; scale by the weight × 1 m.
    close(
        &format!("{label}: potential energy"),
        o.potential_j,
        potential,
        1e-9 * weight,
    );
    for i in 0..2 {
        let n = r.reaction(q, v, i);
        let side = ["near", "far"][i];
        let code = [o.near_track_n, o.far_track_n][i];
        close(
            &format!("{label}: {side} track reaction"),
            code,
            n,
            1e-9 * weight,
        );
        // The anchors relax at the excess stretch over the relaxation time; without
        // friction they stay where they are.
        let (stretch, held) = r.tangential(y, i);
        let rate = if r.settings.friction_coefficient > 0.0 {
            (stretch - held) / nl.friction_relaxation_s
        } else {
            0.0
        };
        close(
            &format!("{label}: {side} anchor rate"),
            dy[ANCHORS_AT + i],
            rate,
            1e-9 * (1.0 + rate.abs()),
        );
    }
    let (lo, hi) = r.edges(1);
    let deepest = r.penetration(q, 1, lo).max(r.penetration(q, 1, hi));
    close(
        &format!("{label}: far penetration"),
        o.far_penetration_m,
        deepest,
        1e-12,
    );
    for i in 0..3 {
        let c = r.length(q, i);
        let (vh, vr) = r.volumes(i, c);
        let cyl = r.m.cylinder(i);
        for (j, vol, area) in [
            (2 * i, vh, r.m.head_area(i)),
            (2 * i + 1, vr, r.m.rod_area(i)),
        ] {
            let (p, _, void) = r.chamber(j, y[CHAMBERS_AT + j], vol);
            close(
                &format!("{label}: chamber {j} pressure"),
                o.pressures_pa[j],
                p,
                1e-9 * p.abs().max(1e5),
            );
            assert_eq!(o.cavitating[j], void, "{label}: chamber {j} cavitating");
            let set = cyl.relief_setting_pa();
            let flow = if r.settings.relief && p > set {
                let gain = r.m.count(i) * area * RELIEF_RATED_PISTON_SPEED_M_S
                    / (RELIEF_OVERRIDE_FRACTION * set);
                gain * (p - set)
            } else {
                0.0
            };
            close(
                &format!("{label}: chamber {j} relief flow"),
                o.relief_flows_m3_s[j],
                flow,
                1e-9 * flow.abs() + 1e-15,
            );
            close(
                &format!("{label}: chamber {j} content rate"),
                dy[CHAMBERS_AT + j],
                -flow / vol,
                1e-9 * (flow / vol).abs() + 1e-15,
            );
        }
        let stop = r.m.count(i) * r.stop_force(i, c, 0.0).abs();
        close(
            &format!("{label}: cylinder {i} stop force"),
            o.stop_forces_n[i],
            stop,
            1e-6 * stop + 1e-6,
        );
    }
    let (edge, cm) = (r.tipping_edge(q), r.mass_centre(q));
    for (d, name) in ["X", "Z"].iter().enumerate() {
        close(
            &format!("{label}: tipping edge {name}"),
            o.tipping_edge[d],
            edge[d],
            1e-12,
        );
        close(
            &format!("{label}: mass centre {name}"),
            o.mass_centre[d],
            cm[d],
            1e-12,
        );
    }
    println!("{label}: Lagrange's equations hold to {worst:.1e}");
    worst
}

fn model_with(
    m: &ExcavatorModel,
    asm: &ExcavatorAssembly,
    settings: &NonlinearSettings,
) -> NonlinearModel {
    NonlinearModel::new(m, asm, settings, "/model").expect("the default machine")
}

/// In-plane deviations and rates of a machine in motion (every coordinate moving).
const MOVING_Q: [f64; NQ] = [0.004, -0.002, 0.0005, 0.01, -0.015, 0.02];
const MOVING_V: [f64; NQ] = [0.05, -0.03, 0.02, 0.1, -0.2, 0.3];

#[test]
fn at_rest_the_machine_is_in_equilibrium_on_both_tracks() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    let y = r.state([0.0; NQ], [0.0; NQ]);
    // The model's own rest state is the reference's.
    let own = nl.initial_state(&[0.0; NQ], &[0.0; NQ]);
    for (k, (a, b)) in own.iter().zip(&y).enumerate() {
        close(
            &format!("rest state [{k}]"),
            *a,
            *b,
            // The reference's statics come from central differences (h = 1e-6: ~1e-10).
            1e-8 * b.abs().max(1e-9),
        );
    }
    check_state("at rest", &r, &nl, &y);
    // The far ground's stiffness, which turns its reaction into a penetration for the
    // lift-off interpolation, is k_o.
    for shoe in &nl.shoes {
        close(
            "shoe stiffness",
            shoe.stiffness_n_per_m(),
            r.k_o,
            1e-9 * r.k_o,
        );
    }
    let o = nl.observe(&y).unwrap();
    let (near, far) = r.m.static_reactions();
    close("near reaction at rest", o.near_track_n, near, 1e-9 * near);
    close("far reaction at rest", o.far_track_n, far, 1e-9 * near);
    let own = nl.observe(&own).unwrap();
    // Measured from rest: zero up to the round-off of its sum (terms of ~1e5 J).
    assert!(
        own.potential_j.abs() < 1e-6,
        "potential at rest {}",
        own.potential_j
    );
    assert_eq!(own.kinetic_j, 0.0);
}

#[test]
fn a_moving_machine_follows_lagranges_equations() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    let y = r.stretched(r.state(MOVING_Q, MOVING_V), 0.5);
    check_state("moving", &r, &nl, &y);
    // The same with every damper and relief on: piston friction, ground damping, the stops'
    // damping enter as forces.
    let undamped = accelerations(&nl, &y);
    // Without friction: no tangential force, and the anchors do not move.
    let frictionless = Reference::new(
        &m,
        &asm,
        NonlinearSettings {
            friction_coefficient: 0.0,
            ..conservative()
        },
    );
    check_state(
        "moving, no friction",
        &frictionless,
        &model_with(&m, &asm, &frictionless.settings),
        &y,
    );
    let r = Reference::new(&m, &asm, NonlinearSettings::default());
    let nl = model_with(&m, &asm, &r.settings);
    check_state("moving, damped", &r, &nl, &y);
    // The dampers matter here far beyond the tolerance of the check.
    let damped = accelerations(&nl, &y);
    let change = (0..NQ)
        .map(|k| (damped[k] - undamped[k]).abs())
        .fold(0.0, f64::max)
        / undamped.iter().map(|a| a.abs()).fold(0.0, f64::max);
    assert!(
        change > 1e-2,
        "the dampers change the accelerations by {change:e} only"
    );
}

fn accelerations(nl: &NonlinearModel, y: &[f64]) -> Vec<f64> {
    let mut dy = vec![0.0; NSTATES];
    nl.rhs(y, &mut dy).expect("a state of the model");
    dy[NQ..2 * NQ].to_vec()
}

#[test]
fn far_track_lifted_and_near_track_in_partial_contact() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    // Tilted towards the near track, raised until the near shoe's inner edge leaves the
    // ground: the far shoe is in the air, the near one bears on its outer part only.
    let mut q = MOVING_Q;
    q[2] = -0.03;
    q[1] = 0.03;
    let y = r.state(q, MOVING_V);
    let (lo, hi) = r.edges(0);
    assert!(
        r.penetration(&q, 0, hi) > 0.0 && r.penetration(&q, 0, lo) < 0.0,
        "the near shoe is in partial contact"
    );
    let (lo, hi) = r.edges(1);
    assert!(
        r.penetration(&q, 1, lo).max(r.penetration(&q, 1, hi)) < 0.0,
        "the far shoe has lifted"
    );
    check_state("far lifted, near partial", &r, &nl, &y);
    let o = nl.observe(&y).unwrap();
    assert!(o.far_lifted() && o.far_lift_m() > 0.0);
    let r = Reference::new(&m, &asm, NonlinearSettings::default());
    let nl = model_with(&m, &asm, &r.settings);
    check_state("far lifted, near partial, damped", &r, &nl, &y);
}

/// The joint angle θ(i+3) that drives cylinder i `depth` past c_max (`beyond_max`) or
/// below c_min, by bisection on the reference's length; None when that lies beyond ±0.8 rad.
/// The first crossing from the pose is taken.
fn into_stop(r: &Reference, i: usize, beyond_max: bool, depth: f64) -> Option<f64> {
    let cyl = r.m.cylinder(i);
    let target = if beyond_max {
        cyl.c_max_m + depth
    } else {
        cyl.c_min_m - depth
    };
    let at = |t: f64| {
        let mut q = [0.0; NQ];
        q[i + 3] = t;
        r.length(&q, i) - target
    };
    // Step out from the pose both ways (the length need not be monotonic over ±0.8 rad)
    // to the first sign change.
    let start = at(0.0).signum();
    let (mut lo, mut hi) = (0.0, f64::NAN);
    'search: for k in 1..=80 {
        for dir in [1.0, -1.0] {
            let t = dir * 0.01 * k as f64;
            if at(t).signum() != start {
                (lo, hi) = (t - dir * 0.01, t);
                break 'search;
            }
        }
    }
    if hi.is_nan() {
        return None;
    }
    Some(bisect(lo, hi, at))
}

#[test]
fn every_cylinder_into_each_stroke_end_it_can_reach() {
    let (m, asm) = default_model();
    let conservative_r = Reference::new(&m, &asm, conservative());
    let damped_r = Reference::new(&m, &asm, NonlinearSettings::default());
    let mut visited = Vec::new();
    for i in 0..3 {
        for beyond_max in [false, true] {
            let Some(t) = into_stop(&conservative_r, i, beyond_max, 0.004) else {
                continue;
            };
            let mut q = MOVING_Q;
            q[i + 3] = t;
            let end = if beyond_max { "c_max" } else { "c_min" };
            for r in [&conservative_r, &damped_r] {
                let nl = model_with(&m, &asm, &r.settings);
                if nl.observe(&r.state(q, MOVING_V)).is_none() {
                    continue; // the linkage cannot close there
                }
                let over = r.overtravel(i, r.length(&q, i));
                assert!(
                    (over.abs() - 0.004).abs() < 1e-3,
                    "4 mm into the stop: {over}"
                );
                // Moving into the stop and out of it (with the dampers on, Hunt-Crossley).
                for sign in [1.0, -1.0] {
                    let mut v = MOVING_V;
                    v[i + 3] *= sign;
                    let label = format!(
                        "cylinder {i} past {end}, dampers {}, rate {:+}",
                        r.settings.dampers,
                        v[i + 3]
                    );
                    check_state(&label, r, &nl, &r.state(q, v));
                }
                let o = nl.observe(&r.state(q, MOVING_V)).unwrap();
                assert!(
                    o.stop_forces_n[i] > 1e6,
                    "the stop carries {} N",
                    o.stop_forces_n[i]
                );
                visited.push((i, beyond_max));
            }
        }
    }
    println!("stops visited (cylinder, beyond c_max): {visited:?}");
    assert!(
        visited.iter().any(|v| v.1) && visited.iter().any(|v| !v.1),
        "both ends"
    );
    assert!(visited.iter().any(|v| v.0 == 0), "the boom's two cylinders");
}

#[test]
fn a_piston_driven_past_its_dead_volume_holds_the_volume_floor() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    // The boom 1.2 dead-volume lengths past c_max: its rod chambers sit on the floor.
    let cyl = r.m.cylinder(0);
    let depth = 1.2 * cyl.dead_volume_rod_m3 / r.m.rod_area(0);
    let mut q = MOVING_Q;
    q[3] = into_stop(&r, 0, true, depth).expect("the boom reaches c_max");
    let (_, rod) = r.volumes(0, r.length(&q, 0));
    assert_eq!(
        rod,
        1e-3 * cyl.dead_volume_rod_m3,
        "the rod volume is floored"
    );
    check_state(
        "boom rod on its volume floor",
        &r,
        &nl,
        &r.state(q, MOVING_V),
    );
}

#[test]
fn a_cavitating_chamber_and_an_open_relief_valve() {
    let (m, asm) = default_model();
    let r = Reference::new(
        &m,
        &asm,
        NonlinearSettings {
            dampers: false,
            ..NonlinearSettings::default()
        },
    );
    let nl = model_with(&m, &asm, &r.settings);
    let mut y = r.state(MOVING_Q, MOVING_V);
    // Stick rod: oil taken out until a void opens. Boom rod (two cylinders) and stick
    // head: oil pushed in until their pressures are 20 % above the relief setting.
    y[CHAMBERS_AT + 3] -= 0.05;
    for (i, j) in [(0, 1), (1, 2)] {
        let (head, rod) = r.volumes(i, r.length(&MOVING_Q, i));
        let vol = if j % 2 == 0 { head } else { rod };
        let set = r.m.cylinder(i).relief_setting_pa();
        y[CHAMBERS_AT + j] = 1.2 * set / r.bulk + (vol / r.rest_volume[j]).ln();
    }
    check_state(
        "cavitating stick rod, boom rod and stick head relieving",
        &r,
        &nl,
        &y,
    );
    let o = nl.observe(&y).unwrap();
    // (The bucket rod, expanded by θ5 at this state, cavitates too.)
    assert!(
        o.cavitating[3] && !o.cavitating[1] && !o.cavitating[2],
        "{:?}",
        o.cavitating
    );
    for j in [1, 2] {
        assert!(o.relief_flows_m3_s[j] > 0.0, "chamber {j} relieves");
    }
}

#[test]
fn a_slipping_shoe_carries_mu_times_its_reaction() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    let mut y = r.state(MOVING_Q, MOVING_V);
    // The near anchor 5 cm behind: far more than μN / k_t, so the near shoe slides.
    y[ANCHORS_AT] -= 0.05;
    let (stretch, held) = r.tangential(&y, 0);
    assert!(
        stretch > held && held > 0.0,
        "the near shoe slips: stretch {stretch}, held {held}"
    );
    check_state("near shoe slipping", &r, &nl, &y);
    // The far anchor 5 cm ahead: the far shoe slides the other way.
    let mut y = r.state(MOVING_Q, MOVING_V);
    y[ANCHORS_AT + 1] += 0.05;
    let (stretch, held) = r.tangential(&y, 1);
    assert!(
        stretch < held && held < 0.0,
        "the far shoe slips back: {stretch}, {held}"
    );
    check_state("far shoe slipping back", &r, &nl, &y);
}

/// q tilted by θ1 with z1 set so that shoe `i`'s centre line touches its ground.
fn touching_at_centre(r: &Reference, theta1: f64, i: usize) -> [f64; NQ] {
    let mut q = MOVING_Q;
    q[2] = theta1;
    q[1] = 0.0;
    // The penetration falls one for one as z1 rises.
    q[1] = r.penetration(&q, i, r.centre(i));
    q
}

#[test]
fn tilted_towards_the_far_track_it_bears_on_the_far_shoes_outer_half() {
    let (m, asm) = default_model();
    for settings in [conservative(), NonlinearSettings::default()] {
        let r = Reference::new(&m, &asm, settings);
        let nl = model_with(&m, &asm, &r.settings);
        let q = touching_at_centre(&r, 0.002, 1);
        let (lo, hi) = r.edges(1);
        assert!(r.penetration(&q, 1, lo) > 0.0 && r.penetration(&q, 1, hi) < 0.0);
        let (lo, hi) = r.edges(0);
        assert!(
            r.penetration(&q, 0, lo).max(r.penetration(&q, 0, hi)) < 0.0,
            "near lifted"
        );
        check_state(
            &format!("far partial, dampers {}", r.settings.dampers),
            &r,
            &nl,
            &r.state(q, MOVING_V),
        );
    }
}

/// The angle by which the mass centre has passed the tipping line, about the edge [rad]
/// (the reference's).
fn beyond(r: &Reference, q: &[f64]) -> f64 {
    let (cm, edge) = (r.mass_centre(q), r.tipping_edge(q));
    (cm[0] - edge[0]).atan2(cm[1] - edge[1])
}

/// The root of f between lo and hi, where f changes sign, by bisection.
fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let low = f(lo).signum();
    assert!(f(hi).signum() != low, "f changes sign in [{lo}, {hi}]");
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if f(mid).signum() == low {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[test]
fn tipping_the_energy_margin_and_where_the_integration_ends() {
    let (m, asm) = default_model();
    let r = Reference::new(&m, &asm, conservative());
    let nl = model_with(&m, &asm, &r.settings);
    let weight = r.weight();
    close("weight", nl.weight_n(), weight, 1e-9 * weight);
    // Tilted about the near edge (θ1 < 0) until the mass centre is `target` past the line.
    let tilt_to = |target: f64| {
        bisect(-1.2, 0.0, |t| {
            let mut q = [0.0; NQ];
            q[2] = t;
            beyond(&r, &q) - target
        })
    };
    // z1 = 0 at the tilts past the line: the far shoe is high in the air.
    let mut states = vec![
        ("rest", [0.0; NQ]),
        ("moving", MOVING_Q),
        (
            "far lifted, centre inside",
            touching_at_centre(&r, -0.03, 0),
        ),
        (
            "0.08 rad past the line",
            [0.0, 0.0, tilt_to(0.08), 0.0, 0.0, 0.0],
        ),
        (
            "0.12 rad past the line",
            [0.0, 0.0, tilt_to(0.12), 0.0, 0.0, 0.0],
        ),
    ];
    // Past the line but pressed into the ground (far shoe in contact): not tipped.
    let mut pressed = states[4].1;
    pressed[1] = -3.0;
    states.push(("past the line, far shoe in the ground", pressed));
    for (label, q) in &states {
        let y = r.state(*q, MOVING_V);
        let (cm, edge) = nl.mass_centre_and_edge(&y).expect("evaluable");
        let o = nl.observe(&y).expect("observable");
        for d in 0..2 {
            close(
                &format!("{label}: mass centre"),
                cm[d],
                o.mass_centre[d],
                1e-12,
            );
            close(&format!("{label}: edge"), edge[d], o.tipping_edge[d], 1e-12);
        }
        let far = r.reaction(q, &MOVING_V, 1);
        let (lo, hi) = r.edges(1);
        let deepest = r.penetration(q, 1, lo).max(r.penetration(q, 1, hi));
        assert_eq!(o.far_lifted(), far <= 0.0, "{label}: far lifted");
        close(
            &format!("{label}: far lift"),
            o.far_lift_m(),
            (-deepest).max(0.0),
            1e-12,
        );
        let past = beyond(&r, q);
        assert_eq!(
            o.tipped(),
            far <= 0.0 && past >= 0.0,
            "{label}: tipped ({past} rad past)"
        );
        // Housner: lifting the weight until the mass centre is over the edge, less T.
        let (dx, dz) = (cm[0] - edge[0], cm[1] - edge[1]);
        let margin = weight * (dx.hypot(dz) - dz) - r.kinetic(q, &MOVING_V);
        close(
            &format!("{label}: energy margin"),
            o.energy_margin_to_tipping_j(weight),
            margin,
            1e-9 * weight,
        );
        let ends = q[2].abs() > 1.2 || (deepest < 0.0 && past > 0.1);
        assert_eq!(nl.lies_over(&y), ends, "{label}: lies over");
        println!(
            "{label}: {past:.3} rad past the line, tipped {}, lies over {ends}",
            o.tipped()
        );
    }
    assert!(nl.lies_over(&r.state(states[4].1, [0.0; NQ])));
    assert!(!nl.lies_over(&r.state(states[3].1, [0.0; NQ])));
    // Past the largest tilt the integration ends, whichever way and wherever the far shoe.
    for t in [-1.25, 1.25] {
        let mut q = [0.0; NQ];
        q[2] = t;
        q[1] = -3.0;
        assert!(nl.lies_over(&r.state(q, [0.0; NQ])), "tilt {t}");
    }
    let mut q = [0.0; NQ];
    q[2] = 1.15;
    assert!(
        !nl.lies_over(&r.state(q, [0.0; NQ])),
        "tilted 1.15 rad the other way"
    );
}

#[test]
fn a_moment_arm_cylinder_in_the_nonlinear_model() {
    use excavator_dyn::model::excavator::Attachment;
    let (base, asm) = default_model();
    let r0 = Reference::new(&base, &asm, conservative());
    // The stick cylinder as a moment arm of 0.9 times its transmission at the pose.
    let mut model = base.clone();
    model.cylinders.stick.attachment = Attachment::MomentArm {
        moment_arm_m: -0.9 * r0.m.transmission(1),
        length_m: r0.m.length(1, &[0.0; 6]),
    };
    let (_, asm) = excavator_dyn::assembly::excavator::assemble(&model, "/model")
        .expect("the moment-arm machine assembles");
    for settings in [conservative(), NonlinearSettings::default()] {
        let r = Reference::new(&model, &asm, settings);
        let nl = model_with(&model, &asm, &r.settings);
        let y = r.stretched(r.state(MOVING_Q, MOVING_V), 0.5);
        check_state(
            &format!("moment-arm stick, dampers {}", r.settings.dampers),
            &r,
            &nl,
            &y,
        );
    }
}
