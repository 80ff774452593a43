//! Planar kinematics of the chain (eq. 4 with exact rotations), written once, generic over
//! num-dual's [`DualNum`], so that the same code gives positions (f64), exact Jacobians
//! J_ti = ∂r_ti/∂q, ω_i and i_ci = ∂c_i/∂θ_i (dual numbers) and the gravity Hessian
//! (hyper-dual numbers).
//!
//! Frames: global X-Z, origin at the L1 mass centre at rest; s_0 = (0, θ0). Absolute
//! in-plane angles φ1 = φ2 = θ1, φ3 = φ2 + θ3o + θ3, φ4 = φ3 + θ4o + θ4, φ5 = φ4 + θ5o + θ5;
//! R(φ)(x, z) = (x cos φ − z sin φ, x sin φ + z cos φ). The slew θ2 does not move anything
//! in the plane (to first order it is decoupled, docs/model.md §2).
//!
//! Beside the linearization, the same chain gives the machine's published checks
//! (docs/model.md §9.6): the joint ranges the strokes allow, the working range and the
//! over-side lift chart.

use crate::error::{Checker, Violation};
use crate::model::excavator::{Attachment, ExcavatorModel, LinkSide, Payload};
use num_dual::DualNum;

/// Every mass point (m, position) and the three cylinder lengths at one q.
pub type MassesAndLengths<D> = (Vec<(f64, P<D>)>, [D; 3]);

/// Standard gravity [m/s²].
pub const G: f64 = 9.81;

/// Any real or (hyper-)dual scalar the chain can be evaluated with.
pub trait Scalar: DualNum<f64> + Copy {}
impl<T: DualNum<f64> + Copy> Scalar for T {}

/// A point or vector in the X-Z plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct P<D> {
    pub x: D,
    pub z: D,
}

impl<D: Scalar> P<D> {
    fn add(self, o: P<D>) -> P<D> {
        P {
            x: self.x + o.x,
            z: self.z + o.z,
        }
    }
    fn sub(self, o: P<D>) -> P<D> {
        P {
            x: self.x - o.x,
            z: self.z - o.z,
        }
    }
    fn scale(self, k: D) -> P<D> {
        P {
            x: self.x * k,
            z: self.z * k,
        }
    }
    fn norm(self) -> D {
        (self.x * self.x + self.z * self.z).sqrt()
    }
}

/// R(φ)·v, v a constant local vector.
fn rot<D: Scalar>(phi: D, v: [f64; 2]) -> P<D> {
    let (s, c) = phi.sin_cos();
    P {
        x: c * v[0] - s * v[1],
        z: s * v[0] + c * v[1],
    }
}

/// Where a lumped mass sits.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Location {
    /// On member i at local (x, z) from its joint.
    Member(usize, [f64; 2]),
    /// At the joint J of cylinder i's four-bar linkage.
    LinkJ(usize),
    /// At the joint O_i.
    Joint(usize),
}

#[derive(Debug, Clone, PartialEq)]
enum CylGeom {
    Pins {
        base: (usize, [f64; 2]),
        rod: (usize, [f64; 2]),
    },
    FourBar {
        base: (usize, [f64; 2]),
        g: (usize, [f64; 2]),
        gj: f64,
        jk: f64,
        k: (usize, [f64; 2]),
        left: bool,
    },
    Arm {
        arm: f64,
        length: f64,
    },
}

/// The chain's geometry and masses, ready to be evaluated at any q.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    s: [[f64; 2]; 5],
    t: [[f64; 2]; 5],
    /// Member masses m_i [kg] (L5 replaced by a loaded bucket where the payload says so).
    pub mass: [f64; 5],
    /// J_iy [kg m²].
    pub j_y: [f64; 5],
    /// J_iz [kg m²] (0 for L1, unused).
    pub j_z: [f64; 5],
    /// θ3o, θ4o, θ5o [rad].
    pub pose_rad: [f64; 3],
    cylinders: [CylGeom; 3],
    /// (c_min, c_max) per cylinder [m].
    pub strokes: [(f64, f64); 3],
    points: Vec<(f64, Location)>,
}

/// One cylinder as drawn: base pin, rod pin (the four-bar's J) and, for a four-bar
/// linkage, its guide pivot G, joint J and bucket pin K [m].
#[derive(Debug, Clone, PartialEq)]
pub struct DrawnCylinder {
    pub base: [f64; 2],
    pub rod: [f64; 2],
    pub linkage: Option<[[f64; 2]; 3]>,
}

/// The chain as drawn at one q ([`Chain::drawing`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Drawing {
    /// O1 … O5, then the tooth tip [m].
    pub joints: Vec<[f64; 2]>,
    /// φ1 … φ5 [rad].
    pub phi: [f64; 5],
    /// Boom, stick, bucket; None for a cylinder given by its moment arm.
    pub cylinders: Vec<Option<DrawnCylinder>>,
}

/// The chain evaluated at one q.
#[derive(Debug, Clone, Copy)]
pub struct Frames<D> {
    /// Joints O1 … O5 (O1 the L1 mass centre).
    pub origin: [P<D>; 5],
    /// Absolute angles φ1 … φ5.
    pub phi: [D; 5],
    /// The bucket's tooth tip (end of s5).
    pub tip: P<D>,
}

impl Chain {
    /// The chain of a model, payload included. The model must have passed the number checks
    /// of [`ExcavatorModel::validate`] (finite values).
    pub fn new(model: &ExcavatorModel) -> Chain {
        Self::build(model, true)
    }

    /// The chain without the payload (lift chart: the load is what is being computed).
    pub fn empty_bucket(model: &ExcavatorModel) -> Chain {
        Self::build(model, false)
    }

    fn build(model: &ExcavatorModel, with_payload: bool) -> Chain {
        let m = &model.members;
        let mut t = m.clone().map(|x| x.t_m);
        let mut mass = m.clone().map(|x| x.mass_kg);
        let mut j_y = m.clone().map(|x| x.j_y_kg_m2);
        let mut j_z = m.clone().map(|x| x.j_z_kg_m2.unwrap_or(0.0));
        j_z[0] = 0.0;
        let mut points = Vec::new();
        match (&model.payload, with_payload) {
            (Some(Payload::PointMass { mass_kg, at_m }), true) => {
                points.push((*mass_kg, Location::Member(4, *at_m)))
            }
            (
                Some(Payload::LoadedBucket {
                    mass_kg,
                    t_m,
                    j_y_kg_m2,
                    j_z_kg_m2,
                }),
                true,
            ) => {
                mass[4] = *mass_kg;
                t[4] = *t_m;
                j_y[4] = *j_y_kg_m2;
                j_z[4] = *j_z_kg_m2;
            }
            _ => {}
        }
        let pin = |p: &crate::model::excavator::Pin| (p.member.index(), p.at_m);
        let mut cylinders = Vec::with_capacity(3);
        let mut strokes = [(0.0, 0.0); 3];
        for (i, (_, cyl)) in model.cylinders.iter().into_iter().enumerate() {
            strokes[i] = (cyl.c_min_m, cyl.c_max_m);
            let half = 0.5 * cyl.mass_kg * cyl.count as f64;
            let geom = match &cyl.attachment {
                Attachment::Pins { base, rod } => CylGeom::Pins {
                    base: pin(base),
                    rod: pin(rod),
                },
                Attachment::FourBar(fb) => CylGeom::FourBar {
                    base: pin(&fb.base),
                    g: pin(&fb.guide_pivot),
                    gj: fb.guide_link_m,
                    jk: fb.connecting_link_m,
                    k: pin(&fb.bucket_pin),
                    left: fb.j_side == LinkSide::Left,
                },
                Attachment::MomentArm {
                    moment_arm_m,
                    length_m,
                } => CylGeom::Arm {
                    arm: *moment_arm_m,
                    length: *length_m,
                },
            };
            if half > 0.0 {
                let (a, b) = match &geom {
                    CylGeom::Pins { base, rod } => (
                        Location::Member(base.0, base.1),
                        Location::Member(rod.0, rod.1),
                    ),
                    CylGeom::FourBar { base, .. } => {
                        (Location::Member(base.0, base.1), Location::LinkJ(i))
                    }
                    // No pins given: both halves at the joint the cylinder drives.
                    CylGeom::Arm { .. } => (Location::Joint(i + 2), Location::Joint(i + 2)),
                };
                points.push((half, a));
                points.push((half, b));
            }
            cylinders.push(geom);
        }
        let cylinders: [CylGeom; 3] = match cylinders.try_into() {
            Ok(c) => c,
            Err(_) => unreachable!("three cylinders by construction"),
        };
        Chain {
            s: m.clone().map(|x| x.s_m),
            t,
            mass,
            j_y,
            j_z,
            pose_rad: model.pose_deg.radians(),
            cylinders,
            strokes,
            points,
        }
    }

    /// Joints and absolute angles at q (eq. 4).
    pub fn frames<D: Scalar>(&self, q: &[D; 6]) -> Frames<D> {
        let [o3, o4, o5] = self.pose_rad;
        let phi1 = q[1];
        let phi3 = phi1 + q[3] + o3;
        let phi4 = phi3 + q[4] + o4;
        let phi5 = phi4 + q[5] + o5;
        let phi = [phi1, phi1, phi3, phi4, phi5];
        let zero = D::from(0.0);
        let mut origin = [P { x: zero, z: q[0] }; 5];
        for i in 1..5 {
            origin[i] = origin[i - 1].add(rot(phi[i - 1], self.s[i - 1]));
        }
        let tip = origin[4].add(rot(phi[4], self.s[4]));
        Frames { origin, phi, tip }
    }

    /// A point fixed to member i, at local (x, z) from its joint.
    pub fn point<D: Scalar>(f: &Frames<D>, member: usize, local: [f64; 2]) -> P<D> {
        f.origin[member].add(rot(f.phi[member], local))
    }

    /// The four-bar joint J of cylinder i, or None when the linkage cannot close.
    fn link_j<D: Scalar>(&self, i: usize, f: &Frames<D>) -> Option<P<D>> {
        let CylGeom::FourBar {
            g, gj, jk, k, left, ..
        } = &self.cylinders[i]
        else {
            return None;
        };
        let pg = Self::point(f, g.0, g.1);
        let d = Self::point(f, k.0, k.1).sub(pg);
        let dist = d.norm();
        let r = dist.re();
        if !(r <= gj + jk && r >= (gj - jk).abs() && r > 0.0) {
            return None;
        }
        // Circle intersection: distance a along G→K, h off the line.
        let a = (dist * dist + gj * gj - jk * jk) / (dist * 2.0);
        let h2 = a * a * -1.0 + gj * gj;
        let h = if h2.re() > 0.0 {
            h2.sqrt()
        } else {
            D::from(0.0)
        };
        let u = d.scale(dist.recip());
        let n = if *left {
            P { x: -u.z, z: u.x }
        } else {
            P { x: u.z, z: -u.x }
        };
        Some(pg.add(u.scale(a)).add(n.scale(h)))
    }

    /// |GK| of cylinder i's four-bar linkage at q (for messages).
    pub fn linkage_span(&self, i: usize, q: &[f64; 6]) -> Option<f64> {
        let CylGeom::FourBar { g, k, .. } = &self.cylinders[i] else {
            return None;
        };
        let f = self.frames(q);
        Some(
            Self::point(&f, k.0, k.1)
                .sub(Self::point(&f, g.0, g.1))
                .norm(),
        )
    }

    /// Pin-to-pin length c_i of cylinder i (0 boom, 1 stick, 2 bucket) at q; None where the
    /// bucket linkage cannot close.
    pub fn cylinder_length<D: Scalar>(&self, i: usize, q: &[D; 6]) -> Option<D> {
        let f = self.frames(q);
        match &self.cylinders[i] {
            CylGeom::Pins { base, rod } => Some(
                Self::point(&f, rod.0, rod.1)
                    .sub(Self::point(&f, base.0, base.1))
                    .norm(),
            ),
            CylGeom::FourBar { base, .. } => {
                let j = self.link_j(i, &f)?;
                Some(j.sub(Self::point(&f, base.0, base.1)).norm())
            }
            CylGeom::Arm { arm, length } => Some(q[i + 3] * *arm + *length),
        }
    }

    /// What a drawing of the machine needs at q: the joints O1 … O5 and the tooth tip,
    /// the members' absolute angles, and per cylinder (boom, stick, bucket) its two pins
    /// and, for a four-bar linkage, the guide pivot G, the joint J and the bucket pin K.
    /// None where the bucket linkage cannot close. A cylinder given by its moment arm has
    /// no pins to draw.
    pub fn drawing(&self, q: &[f64; 6]) -> Option<Drawing> {
        let f = self.frames(q);
        let xz = |p: P<f64>| [p.x, p.z];
        let mut cylinders = Vec::with_capacity(3);
        for (i, c) in self.cylinders.iter().enumerate() {
            cylinders.push(match c {
                CylGeom::Pins { base, rod } => Some(DrawnCylinder {
                    base: xz(Self::point(&f, base.0, base.1)),
                    rod: xz(Self::point(&f, rod.0, rod.1)),
                    linkage: None,
                }),
                CylGeom::FourBar { base, g, k, .. } => {
                    let j = xz(self.link_j(i, &f)?);
                    Some(DrawnCylinder {
                        base: xz(Self::point(&f, base.0, base.1)),
                        rod: j,
                        linkage: Some([
                            xz(Self::point(&f, g.0, g.1)),
                            j,
                            xz(Self::point(&f, k.0, k.1)),
                        ]),
                    })
                }
                CylGeom::Arm { .. } => None,
            });
        }
        let mut joints: Vec<[f64; 2]> = f.origin.iter().map(|p| xz(*p)).collect();
        joints.push(xz(f.tip));
        Some(Drawing {
            joints,
            phi: f.phi,
            cylinders,
        })
    }

    /// Every mass point (m, position) at q: the five member centres first, then lumped
    /// cylinder halves and a point payload. None where the bucket linkage cannot close.
    pub fn masses<D: Scalar>(&self, q: &[D; 6]) -> Option<Vec<(f64, P<D>)>> {
        let f = self.frames(q);
        let mut out: Vec<(f64, P<D>)> = (0..5)
            .map(|i| (self.mass[i], Self::point(&f, i, self.t[i])))
            .collect();
        for (m, loc) in &self.points {
            let p = match loc {
                Location::Member(i, local) => Self::point(&f, *i, *local),
                Location::LinkJ(i) => self.link_j(*i, &f)?,
                Location::Joint(i) => f.origin[*i],
            };
            out.push((*m, p));
        }
        Some(out)
    }

    /// Every mass point (as [`Chain::masses`]) and the three cylinder lengths at q, from one
    /// evaluation of the frames (the nonlinear model needs both at every step).
    pub fn masses_and_lengths<D: Scalar>(&self, q: &[D; 6]) -> Option<MassesAndLengths<D>> {
        let f = self.frames(q);
        let mut out: Vec<(f64, P<D>)> = (0..5)
            .map(|i| (self.mass[i], Self::point(&f, i, self.t[i])))
            .collect();
        for (m, loc) in &self.points {
            let p = match loc {
                Location::Member(i, local) => Self::point(&f, *i, *local),
                Location::LinkJ(i) => self.link_j(*i, &f)?,
                Location::Joint(i) => f.origin[*i],
            };
            out.push((*m, p));
        }
        let mut lengths = [D::from(0.0); 3];
        for (i, c) in lengths.iter_mut().enumerate() {
            *c = match &self.cylinders[i] {
                CylGeom::Pins { base, rod } => Self::point(&f, rod.0, rod.1)
                    .sub(Self::point(&f, base.0, base.1))
                    .norm(),
                CylGeom::FourBar { base, .. } => self
                    .link_j(i, &f)?
                    .sub(Self::point(&f, base.0, base.1))
                    .norm(),
                CylGeom::Arm { arm, length } => q[i + 3] * *arm + *length,
            };
        }
        Some((out, lengths))
    }

    /// Gravity potential E_p,g = g Σ m z(q) (eq. 8's last term, exact).
    pub fn gravity_potential<D: Scalar>(&self, q: &[D; 6]) -> Option<D> {
        let ms = self.masses(q)?;
        Some(
            ms.iter()
                .fold(D::from(0.0), |acc, (m, p)| acc + p.z * (G * m)),
        )
    }

    /// Total mass [kg].
    pub fn total_mass(&self) -> f64 {
        self.mass.iter().sum::<f64>() + self.points.iter().map(|p| p.0).sum::<f64>()
    }

    /// X of the slew axis (through O2) at rest [m].
    pub fn slew_axis_x(&self) -> f64 {
        self.frames(&[0.0; 6]).origin[1].x
    }

    /// Range of θ_i (deviation from the pose, rad) over which cylinder i (0 boom, 1 stick,
    /// 2 bucket) stays inside its stroke (and its linkage closes), found by stepping out from
    /// the pose and bisecting the boundary; the other joints at the pose.
    pub fn joint_range(&self, i: usize) -> Option<(f64, f64)> {
        let (lo, hi) = self.strokes[i];
        let ok = |th: f64| {
            let mut q = [0.0; 6];
            q[i + 3] = th;
            self.cylinder_length(i, &q)
                .is_some_and(|c| c >= lo - 1e-12 && c <= hi + 1e-12)
        };
        if !ok(0.0) {
            return None;
        }
        let step = 0.5f64.to_radians();
        let edge = |dir: f64| {
            let mut good = 0.0;
            while ok(good + dir * step) && good.abs() < std::f64::consts::PI {
                good += dir * step;
            }
            let mut bad = good + dir * step;
            for _ in 0..60 {
                let mid = 0.5 * (good + bad);
                if ok(mid) {
                    good = mid;
                } else {
                    bad = mid;
                }
            }
            good
        };
        Some((edge(-1.0), edge(1.0)))
    }
}

/// Working range of the manipulator (docs/model.md §9.6), distances from the slew axis,
/// heights from the ground.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkingRange {
    /// Largest horizontal distance of the tooth tip with the tip at ground level [m].
    pub reach_at_ground_m: f64,
    /// Depth of the lowest tip position below ground [m].
    pub dig_depth_m: f64,
    /// Height of the highest tip position above ground [m].
    pub cutting_height_m: f64,
    /// Relative joint angles [deg] the strokes allow: [min, max] for boom, stick, bucket.
    pub joint_ranges_deg: [[f64; 2]; 3],
}

/// Sweep boom, stick and bucket over the joint ranges their strokes allow (grid of
/// `step_deg`, crossings of the ground interpolated linearly) and report the envelope.
/// None when a cylinder is outside its stroke at the pose.
pub fn working_range(model: &ExcavatorModel, step_deg: f64) -> Option<WorkingRange> {
    let chain = Chain::empty_bucket(model);
    let mut ranges = [(0.0, 0.0); 3];
    for (i, r) in ranges.iter_mut().enumerate() {
        *r = chain.joint_range(i)?;
    }
    let ground = -model.support.centre_height_m;
    let axis = chain.slew_axis_x();
    let grid = |(lo, hi): (f64, f64)| {
        let n = (((hi - lo).to_degrees() / step_deg).ceil() as usize).max(1);
        (0..=n)
            .map(|k| lo + (hi - lo) * k as f64 / n as f64)
            .collect::<Vec<f64>>()
    };
    let (g3, g4, g5) = (grid(ranges[0]), grid(ranges[1]), grid(ranges[2]));
    let mut reach = f64::NEG_INFINITY;
    let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
    for &t3 in &g3 {
        for &t5 in &g5 {
            let mut prev: Option<P<f64>> = None;
            for &t4 in &g4 {
                let tip = chain.frames(&[0.0, 0.0, 0.0, t3, t4, t5]).tip;
                low = low.min(tip.z);
                high = high.max(tip.z);
                if let Some(p) = prev {
                    let (a, b) = (p.z - ground, tip.z - ground);
                    if a * b <= 0.0 && a != b {
                        let x = p.x + (tip.x - p.x) * a / (a - b);
                        reach = reach.max(x - axis);
                    }
                }
                prev = Some(tip);
            }
        }
    }
    let deg = |i: usize, (lo, hi): (f64, f64)| {
        [
            (chain.pose_rad[i] + lo).to_degrees(),
            (chain.pose_rad[i] + hi).to_degrees(),
        ]
    };
    Some(WorkingRange {
        reach_at_ground_m: reach,
        dig_depth_m: ground - low,
        cutting_height_m: high - ground,
        joint_ranges_deg: [deg(0, ranges[0]), deg(1, ranges[1]), deg(2, ranges[2])],
    })
}

/// How the lift chart is computed (docs/model.md §9.6, SAE J1097 / ISO 10567).
#[derive(Debug, Clone, PartialEq)]
pub struct LiftChartSettings {
    /// The curled bucket's mass centre relative to O5, global (x outward, z up) [m].
    pub bucket_offset_m: [f64; 2],
    /// Rated load as a fraction of the static tipping load (0.75).
    pub rating_fraction: f64,
    /// Tipping line X [m]; the model's when None.
    pub tipping_line_x_m: Option<f64>,
}

impl Default for LiftChartSettings {
    fn default() -> Self {
        LiftChartSettings {
            bucket_offset_m: [0.05, -0.30],
            rating_fraction: 0.75,
            tipping_line_x_m: None,
        }
    }
}

/// One point of the over-side lift chart.
#[derive(Debug, Clone, PartialEq)]
pub struct LiftPoint {
    /// Load radius from the slew axis [m].
    pub radius_m: f64,
    /// Height of the load point O5 above ground [m].
    pub height_m: f64,
    /// Static tipping load [kg].
    pub tipping_load_kg: f64,
    /// Rated load = rating fraction × tipping load [kg].
    pub rated_load_kg: f64,
    /// Relative boom and stick angles of the inverse kinematics [deg].
    pub boom_deg: f64,
    pub stick_deg: f64,
    /// Whether boom and stick cylinders stay inside their strokes there.
    pub within_strokes: bool,
}

/// Over-side lift chart point: the load hangs at the bucket pin O5, placed at `radius_m`
/// from the slew axis and `height_m` above ground by the two-link inverse kinematics of boom
/// and stick (elbow up); the (empty, curled) bucket's mass centre sits at O5 + the settings'
/// offset. Tipping load = restoring moment of all masses about the tipping line / load arm.
/// None when the point is out of reach or the load arm is not beyond the tipping line.
pub fn lift_chart_point(
    model: &ExcavatorModel,
    radius_m: f64,
    height_m: f64,
    settings: &LiftChartSettings,
) -> Option<LiftPoint> {
    let chain = Chain::empty_bucket(model);
    let rest = chain.frames(&[0.0; 6]);
    let o3 = rest.origin[2];
    let target = P {
        x: chain.slew_axis_x() + radius_m,
        z: height_m - model.support.centre_height_m,
    };
    let (s3, s4) = (chain.s[2], chain.s[3]);
    let (l3, l4) = (s3[0].hypot(s3[1]), s4[0].hypot(s4[1]));
    let d = target.sub(o3);
    let dist = d.norm();
    if dist > l3 + l4 || dist < (l3 - l4).abs() {
        return None;
    }
    let alpha = ((l3 * l3 + dist * dist - l4 * l4) / (2.0 * l3 * dist)).acos();
    let chord3 = d.z.atan2(d.x) + alpha;
    let o4 = P {
        x: o3.x + l3 * chord3.cos(),
        z: o3.z + l3 * chord3.sin(),
    };
    let chord4 = (target.z - o4.z).atan2(target.x - o4.x);
    let phi3 = chord3 - s3[1].atan2(s3[0]);
    let phi4 = chord4 - s4[1].atan2(s4[0]);
    let [p3, p4, _] = chain.pose_rad;
    let q = [0.0, 0.0, 0.0, phi3 - p3, phi4 - phi3 - p4, 0.0];
    let within_strokes = (0..2).all(|i| {
        let (lo, hi) = chain.strokes[i];
        chain
            .cylinder_length(i, &q)
            .is_some_and(|c| c >= lo && c <= hi)
    });
    let mut masses = chain.masses(&q)?;
    let o5 = chain.frames(&q).origin[4];
    masses[4].1 = P {
        x: o5.x + settings.bucket_offset_m[0],
        z: o5.z + settings.bucket_offset_m[1],
    };
    let xt = settings
        .tipping_line_x_m
        .unwrap_or_else(|| model.support.tipping_line_m());
    let arm = o5.x - xt;
    if arm <= 0.0 {
        return None;
    }
    let restoring: f64 = masses.iter().map(|(m, p)| m * (xt - p.x)).sum();
    let tipping = restoring / arm;
    Some(LiftPoint {
        radius_m,
        height_m,
        tipping_load_kg: tipping,
        rated_load_kg: settings.rating_fraction * tipping,
        boom_deg: phi3.to_degrees(),
        stick_deg: (phi4 - phi3).to_degrees(),
        within_strokes,
    })
}

/// The geometry of a validated model at its pose: each cylinder's length within its stroke,
/// the bucket linkage closed, and oil in both chambers (eq. 12). It lives beside the
/// kinematics that computes it; `at` is the model's pointer (`/model`). Call it after
/// [`ExcavatorModel::validate`], which checks that every number it uses is finite.
pub fn check_pose(model: &ExcavatorModel, at: &str) -> Result<(), Vec<Violation>> {
    let mut checker = Checker::default();
    let c = &mut checker;
    let chain = Chain::new(model);
    let q = [0.0; 6];
    let angles = ["theta3", "theta4", "theta5"];
    for (i, (key, cyl)) in model.cylinders.iter().into_iter().enumerate() {
        let p = format!("{at}/cylinders/{key}");
        match chain.cylinder_length(i, &q) {
            None => {
                let detail = match &cyl.attachment {
                    Attachment::FourBar(fb) => {
                        let d = chain.linkage_span(i, &q).unwrap_or(f64::NAN);
                        format!(
                            "the linkage cannot close at the pose ({} = {}°): |GK| = {d:.4} m but the links give {:.4} … {:.4} m",
                            angles[i],
                            [model.pose_deg.theta3, model.pose_deg.theta4, model.pose_deg.theta5][i],
                            (fb.guide_link_m - fb.connecting_link_m).abs(),
                            fb.guide_link_m + fb.connecting_link_m
                        )
                    }
                    _ => "the cylinder length cannot be computed at the pose".to_string(),
                };
                c.push(format!("{p}/attachment"), detail);
            }
            Some(len) => {
                let tol = 1e-9;
                if len < cyl.c_min_m - tol || len > cyl.c_max_m + tol {
                    let pose = [
                        model.pose_deg.theta3,
                        model.pose_deg.theta4,
                        model.pose_deg.theta5,
                    ][i];
                    c.push(
                        format!("{at}/pose_deg/{}", angles[i]),
                        format!(
                            "at {pose}° the {key} cylinder would be {len:.4} m long, outside its stroke [{}, {}] m",
                            cyl.c_min_m, cyl.c_max_m
                        ),
                    );
                } else {
                    let head = cyl.head_area_m2() * (len - cyl.c_min_m) + cyl.dead_volume_head_m3;
                    let rod = cyl.rod_area_m2() * (cyl.c_max_m - len) + cyl.dead_volume_rod_m3;
                    for (side, v) in [("head", head), ("rod", rod)] {
                        if v <= 0.0 {
                            c.push(
                                format!("{p}/dead_volume_{side}_m3"),
                                format!("the {side} chamber holds no oil at the pose (cylinder at its stroke end): eq. 12 needs a dead volume"),
                            );
                        }
                    }
                }
            }
        }
    }
    checker.into_result()
}
