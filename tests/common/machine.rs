//! A second, independent description of the excavator for the tests: the planar chain of
//! docs/model.md §1-2 written out again from the request's fields (its own rotations, its
//! own four-bar closure by the law of cosines, its own chamber areas and volumes), and the
//! model's energies — kinetic, potential, dissipated — as plain functions of (q, q̇).
//! M, K and F then follow by finite differences of these energies, with no dual numbers and
//! nothing shared with `src/assembly/` but the input data.
//!
//! Scope: the default machine's kind — rigid-body kinetic energy, pinned boom and stick
//! cylinders, a four-bar bucket linkage, no cylinder masses lumped at the pins (the default
//! machine's member masses already include them), no payload.

use excavator_dyn::model::excavator::{
    Attachment, ClearanceReading, Cylinder, ExcavatorModel, LinkSide, Pin,
};
use nalgebra::DMatrix;
use std::f64::consts::PI;

pub const G: f64 = 9.81;

/// A point of the X-Z plane.
pub type V2 = [f64; 2];

fn add(a: V2, b: V2) -> V2 {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm(a: V2) -> f64 {
    a[0].hypot(a[1])
}

/// The local vector v turned by φ (counter-clockwise, X right, Z up).
fn turn(phi: f64, v: V2) -> V2 {
    let (s, c) = phi.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// d/ds f(s) at s = 0 by the fourth-order central difference with h = 1e-3: truncation
/// h⁴ f⁽⁵⁾/30 and round-off ε|f|/h both near 1e-12 of the rate for this machine.
pub fn rate(f: impl Fn(f64) -> f64) -> f64 {
    let h = 1e-3;
    (8.0 * (f(h) - f(-h)) - (f(2.0 * h) - f(-2.0 * h))) / (12.0 * h)
}

/// The chain at one q: joints O1…O5 and absolute angles φ1…φ5 (docs/model.md §2).
pub struct Pose {
    pub joint: [V2; 5],
    pub phi: [f64; 5],
}

pub struct Machine<'a> {
    pub model: &'a ExcavatorModel,
    /// Bulk modulus and viscosity of the oil [Pa], [Pa·s].
    pub e: f64,
    pub eta: f64,
}

impl<'a> Machine<'a> {
    pub fn new(model: &'a ExcavatorModel, e: f64, eta: f64) -> Self {
        assert!(model.payload.is_none(), "the reference has no payload");
        Machine { model, e, eta }
    }

    pub fn pose(&self, q: &[f64; 6]) -> Pose {
        let m = &self.model.members;
        let p = &self.model.pose_deg;
        let phi1 = q[1];
        let phi3 = phi1 + p.theta3.to_radians() + q[3];
        let phi4 = phi3 + p.theta4.to_radians() + q[4];
        let phi5 = phi4 + p.theta5.to_radians() + q[5];
        let phi = [phi1, phi1, phi3, phi4, phi5];
        let mut joint = [[0.0, q[0]]; 5];
        for i in 1..5 {
            joint[i] = add(joint[i - 1], turn(phi[i - 1], m[i - 1].s_m));
        }
        Pose { joint, phi }
    }

    fn at(pose: &Pose, pin: &Pin) -> V2 {
        let i = pin.member.index();
        add(pose.joint[i], turn(pose.phi[i], pin.at_m))
    }

    /// Mass centre of member i, in the plane.
    pub fn centre(&self, pose: &Pose, i: usize) -> V2 {
        add(pose.joint[i], turn(pose.phi[i], self.model.members[i].t_m))
    }

    /// Cylinder i of the request: 0 boom, 1 stick, 2 bucket.
    pub fn cylinder(&self, i: usize) -> &Cylinder {
        let c = &self.model.cylinders;
        [&c.boom, &c.stick, &c.bucket][i]
    }

    /// The base end of cylinder i (0 boom, 1 stick, 2 bucket) and its rod end: the rod pin,
    /// or the four-bar's joint J, where the connecting and the guide link meet.
    fn ends(&self, pose: &Pose, i: usize) -> (V2, V2) {
        match &self.cylinder(i).attachment {
            Attachment::Pins { base, rod } => (Self::at(pose, base), Self::at(pose, rod)),
            Attachment::FourBar(fb) => {
                // Triangle G-J-K: the angle at G from the law of cosines, J on the given side.
                let g = Self::at(pose, &fb.guide_pivot);
                let k = Self::at(pose, &fb.bucket_pin);
                let gk = sub(k, g);
                let d = norm(gk);
                let (gj, jk) = (fb.guide_link_m, fb.connecting_link_m);
                let beta = ((gj * gj + d * d - jk * jk) / (2.0 * gj * d)).acos();
                let side = match fb.j_side {
                    LinkSide::Left => 1.0,
                    LinkSide::Right => -1.0,
                };
                let dir = gk[1].atan2(gk[0]) + side * beta;
                let j = add(g, [gj * dir.cos(), gj * dir.sin()]);
                (Self::at(pose, &fb.base), j)
            }
            // No pins: the cylinder's mass sits at the joint it drives.
            Attachment::MomentArm { .. } => (pose.joint[i + 2], pose.joint[i + 2]),
        }
    }

    /// The bucket's tooth tip in the plane at q (L5's s from O5).
    pub fn tip(&self, q: &[f64; 6]) -> V2 {
        let pose = self.pose(q);
        add(pose.joint[4], turn(pose.phi[4], self.model.members[4].s_m))
    }

    /// Pin-to-pin length of cylinder i at q; a moment-arm cylinder's is c0 + r θ.
    pub fn length(&self, i: usize, q: &[f64; 6]) -> f64 {
        if let Attachment::MomentArm {
            moment_arm_m,
            length_m,
        } = &self.cylinder(i).attachment
        {
            return length_m + moment_arm_m * q[i + 3];
        }
        let (base, rod) = self.ends(&self.pose(q), i);
        norm(sub(rod, base))
    }

    /// The cylinders' masses, lumped half at each end (n_c cylinders each): (mass, point in
    /// the plane). Every cylinder end turns with the platform.
    fn lumped(&self, pose: &Pose) -> Vec<(f64, V2)> {
        (0..3)
            .filter(|&i| self.cylinder(i).mass_kg > 0.0)
            .flat_map(|i| {
                let half = 0.5 * self.cylinder(i).mass_kg * self.count(i);
                let (base, rod) = self.ends(pose, i);
                [(half, base), (half, rod)]
            })
            .collect()
    }

    /// ∂c_i/∂θ_(i+3) at the pose by central differences.
    pub fn transmission(&self, i: usize) -> f64 {
        let h = 1e-6;
        let at = |s: f64| {
            let mut q = [0.0; 6];
            q[i + 3] = s;
            self.length(i, &q)
        };
        (at(h) - at(-h)) / (2.0 * h)
    }

    pub fn head_area(&self, i: usize) -> f64 {
        let c = self.cylinder(i);
        PI * c.bore_m * c.bore_m / 4.0
    }

    pub fn rod_area(&self, i: usize) -> f64 {
        let c = self.cylinder(i);
        PI * (c.bore_m * c.bore_m - c.rod_m * c.rod_m) / 4.0
    }

    /// Oil volumes of the head and rod chambers at the pose [m³].
    pub fn volumes(&self, i: usize) -> (f64, f64) {
        let c = self.cylinder(i);
        let len = self.length(i, &[0.0; 6]);
        (
            self.head_area(i) * (len - c.c_min_m) + c.dead_volume_head_m3,
            self.rod_area(i) * (c.c_max_m - len) + c.dead_volume_rod_m3,
        )
    }

    /// Oil-column stiffness of one cylinder at the pose, eq. 12 [N/m].
    pub fn oil_stiffness(&self, i: usize) -> f64 {
        let (v1, v2) = self.volumes(i);
        let (a1, a2) = (self.head_area(i), self.rod_area(i));
        self.e * (a1 * a1 / v1 + a2 * a2 / v2)
    }

    /// Piston friction of one cylinder, eq. 16 [N·s/m].
    pub fn friction(&self, i: usize) -> f64 {
        let c = self.cylinder(i);
        let d = c.bore_m - c.clearance_m;
        let gap = match c.clearance_reading {
            ClearanceReading::Diametral => c.clearance_m,
            ClearanceReading::Radial => c.clearance_m / 2.0,
        };
        PI * self.eta * c.piston_length_m * d * d / (gap * gap) * (3.0 + 0.75 * d / gap)
    }

    pub fn count(&self, i: usize) -> f64 {
        self.cylinder(i).count as f64
    }

    /// Ground spring and damper under one track (eqs. 11, 14) and a = gauge / 2.
    pub fn ground(&self) -> (f64, f64, f64) {
        let s = &self.model.support;
        let k_o = s.reaction_modulus_n_per_m3.expect("E_ro given")
            * s.bearing_length_m.expect("bearing length given")
            * s.shoe_width_m;
        let b_o = 2.0 * k_o * s.damping_modulus_s.expect("E_po given");
        (k_o, b_o, s.gauge_m / 2.0)
    }

    /// Slew stiffness 2 d² E / V and damping (eq. 12, second line).
    pub fn slew(&self) -> (f64, f64) {
        let s = &self.model.slew;
        let d = s
            .displacement_m3_per_rad
            .expect("platform displacement given");
        (
            2.0 * d * d * self.e / s.duct_volume_m3,
            s.damping_nms_per_rad.expect("slew damping given"),
        )
    }

    /// 3-D position (X, Y, Z) of member i's mass centre: the in-plane chain, then the slew
    /// θ2 about the vertical axis through O2 for every member but the undercarriage.
    pub fn centre_3d(&self, q: &[f64; 6], i: usize) -> [f64; 3] {
        let pose = self.pose(q);
        let c = self.centre(&pose, i);
        if i == 0 {
            return [c[0], 0.0, c[1]];
        }
        Self::slewed(&pose, q, c)
    }

    /// A point of the upper structure, in the plane at q, turned by θ2 about the slew axis
    /// (vertical, through O2).
    fn slewed(pose: &Pose, q: &[f64; 6], c: V2) -> [f64; 3] {
        let axis = pose.joint[1][0];
        let rho = c[0] - axis;
        [axis + rho * q[2].cos(), rho * q[2].sin(), c[1]]
    }

    /// Kinetic energy at the pose for coordinate rates v: each member's mass-centre velocity
    /// and in-plane rotation rate by finite differences along v ([`rate`]), plus J_z θ̇2² for
    /// the members that slew.
    pub fn kinetic_energy(&self, v: &[f64; 6]) -> f64 {
        let at = |s: f64| -> [f64; 6] { std::array::from_fn(|j| s * v[j]) };
        let mut t = 0.0;
        for (i, member) in self.model.members.iter().enumerate() {
            let velocity: [f64; 3] =
                std::array::from_fn(|k| rate(|s| self.centre_3d(&at(s), i)[k]));
            let omega_y = rate(|s| self.pose(&at(s)).phi[i]);
            let speed2: f64 = velocity.iter().map(|x| x * x).sum();
            t += 0.5 * member.mass_kg * speed2 + 0.5 * member.j_y_kg_m2 * omega_y * omega_y;
            if i > 0 {
                t += 0.5 * member.j_z_kg_m2.unwrap_or(0.0) * v[2] * v[2];
            }
        }
        let lumped = self.lumped(&self.pose(&[0.0; 6]));
        for (k, (mass, _)) in lumped.iter().enumerate() {
            let velocity: [f64; 3] = std::array::from_fn(|d| {
                rate(|s| {
                    let q = at(s);
                    let pose = self.pose(&q);
                    Self::slewed(&pose, &q, self.lumped(&pose)[k].1)[d]
                })
            });
            t += 0.5 * mass * velocity.iter().map(|x| x * x).sum::<f64>();
        }
        t
    }

    /// Gravity potential g Σ m z [J].
    pub fn gravity_potential(&self, q: &[f64; 6]) -> f64 {
        let pose = self.pose(q);
        (0..5)
            .map(|i| G * self.model.members[i].mass_kg * self.centre(&pose, i)[1])
            .chain(self.lumped(&pose).iter().map(|(m, p)| G * m * p[1]))
            .sum()
    }

    /// Potential energy of the linear model above its rest value: gravity, the two ground
    /// springs with deflections θ0 ± aθ1, the oil columns ½ n k_c (c − c_pose)², the slew
    /// drive ½ k_2 θ2².
    pub fn potential(&self, q: &[f64; 6]) -> f64 {
        let (k_o, _, a) = self.ground();
        let mut v = self.gravity_potential(q) - self.gravity_potential(&[0.0; 6]);
        v += 0.5 * k_o * ((q[0] + a * q[1]).powi(2) + (q[0] - a * q[1]).powi(2));
        for i in 0..3 {
            let dc = self.length(i, q) - self.length(i, &[0.0; 6]);
            v += 0.5 * self.count(i) * self.oil_stiffness(i) * dc * dc;
        }
        v += 0.5 * self.slew().0 * q[2] * q[2];
        v
    }

    /// Rayleigh dissipation function at rates v: ground dampers on θ̇0 ± aθ̇1, piston
    /// friction on each cylinder's rate of extension ([`rate`] along v), slew.
    pub fn dissipation(&self, v: &[f64; 6]) -> f64 {
        let (_, b_o, a) = self.ground();
        let mut d = 0.5 * b_o * ((v[0] + a * v[1]).powi(2) + (v[0] - a * v[1]).powi(2));
        for i in 0..3 {
            let extension = rate(|s| self.length(i, &std::array::from_fn(|j| s * v[j])));
            d += 0.5 * self.count(i) * self.friction(i) * extension * extension;
        }
        d += 0.5 * self.slew().1 * v[2] * v[2];
        d
    }

    /// The matrix of a quadratic form in the rates by polarization:
    /// X_jj = 2 E(e_j), X_jk = E(e_j + e_k) − E(e_j) − E(e_k).
    pub fn polarize(form: impl Fn(&[f64; 6]) -> f64) -> DMatrix<f64> {
        let e = |j: usize| -> [f64; 6] { std::array::from_fn(|k| if k == j { 1.0 } else { 0.0 }) };
        let single: Vec<f64> = (0..6).map(|j| form(&e(j))).collect();
        DMatrix::from_fn(6, 6, |j, k| {
            if j == k {
                2.0 * single[j]
            } else {
                let v: [f64; 6] = std::array::from_fn(|i| e(j)[i] + e(k)[i]);
                form(&v) - single[j] - single[k]
            }
        })
    }

    pub fn mass_matrix(&self) -> DMatrix<f64> {
        Self::polarize(|v| self.kinetic_energy(v))
    }

    pub fn damping_matrix(&self) -> DMatrix<f64> {
        Self::polarize(|v| self.dissipation(v))
    }

    /// Hessian of the potential at q = 0 by central second differences, Richardson-
    /// extrapolated (error O(h⁴)).
    pub fn stiffness_matrix(&self) -> DMatrix<f64> {
        let hess = |h: f64| {
            DMatrix::from_fn(6, 6, |j, k| {
                let at = |sj: f64, sk: f64| {
                    let mut q = [0.0; 6];
                    q[j] += sj * h;
                    q[k] += sk * h;
                    self.potential(&q)
                };
                (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * h * h)
            })
        };
        let h = 1e-3;
        (hess(h / 2.0) * 4.0 - hess(h)) / 3.0
    }

    /// ∂(g Σ m z)/∂θ_j at the pose by central differences.
    pub fn gravity_gradient(&self, j: usize) -> f64 {
        let h = 1e-6;
        let at = |s: f64| {
            let mut q = [0.0; 6];
            q[j] = s;
            self.gravity_potential(&q)
        };
        (at(h) - at(-h)) / (2.0 * h)
    }

    /// Static track reactions (near at X = +a, far at X = −a) from the moment balance of
    /// the weights about the undercarriage centre.
    pub fn static_reactions(&self) -> (f64, f64) {
        let pose = self.pose(&[0.0; 6]);
        let (_, _, a) = self.ground();
        let lumped = self.lumped(&pose);
        let w: f64 = self
            .model
            .members
            .iter()
            .map(|m| G * m.mass_kg)
            .sum::<f64>()
            + lumped.iter().map(|(m, _)| G * m).sum::<f64>();
        let moment: f64 = (0..5)
            .map(|i| G * self.model.members[i].mass_kg * self.centre(&pose, i)[0])
            .chain(lumped.iter().map(|(m, p)| G * m * p[0]))
            .sum();
        (w / 2.0 + moment / (2.0 * a), w / 2.0 - moment / (2.0 * a))
    }
}

/// The state matrix A = [[0, I], [−M⁻¹K, −M⁻¹F]] of M q̈ + F q̇ + K q = 0.
pub fn state_matrix(m: &DMatrix<f64>, f: &DMatrix<f64>, k: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    let mi = m.clone().try_inverse().expect("M invertible");
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    a.view_mut((0, n), (n, n)).fill_with_identity();
    a.view_mut((n, 0), (n, n)).copy_from(&(-&mi * k));
    a.view_mut((n, n), (n, n)).copy_from(&(-&mi * f));
    a
}

/// States y(k·dt), k = 0…count−1, by repeated multiplication with e^{A dt}: a reference
/// that shares nothing with the modal superposition of `src/solutions/`.
pub fn propagate(a: &DMatrix<f64>, y0: &[f64], dt: f64, count: usize) -> Vec<Vec<f64>> {
    let step = (a * dt).exp();
    let mut y = nalgebra::DVector::from_column_slice(y0);
    let mut out = Vec::with_capacity(count);
    for _ in 0..count {
        out.push(y.as_slice().to_vec());
        y = &step * y;
    }
    out
}
