//! Excavator assembly: M, F, K by exact linearization (docs/model.md §2-4), statics and
//! chamber pressures (§6), the `winkler` ground law and the `complete` linearization (§10).
//!
//! One generic kinematics ([`Chain`]) evaluated with dual numbers gives J_ti, ω_i and i_ci
//! exactly; with hyper-dual numbers it gives the gravity Hessian and the Hessians of the
//! cylinder lengths. Nothing is differenced.

use super::kinematics::{Chain, G, P};
use super::{
    Chamber, CylinderGeometry, Derived, ExcavatorAssembly, GroundSprings, OilProperties,
    PoseGeometry, StaticReactions,
};
use crate::error::{human, Violation};
use crate::model::excavator::{
    Attachment, ClearanceReading, Cylinder, ExcavatorModel, Footprint, GroundLaw,
    KineticEnergyForm, LinearizationForm,
};
use crate::system::LinearSystem;
use nalgebra::DMatrix;
use num_dual::{Dual64, HyperDual64};

/// The coordinate names, in matrix order (docs/model.md §1).
pub const COORDINATES: [&str; 6] = ["theta0", "theta1", "theta2", "theta3", "theta4", "theta5"];

/// The coordinate the `winkler` ground law appends after `theta5`: horizontal displacement of
/// the L1 mass centre [m] (docs/model.md §10).
pub const X1: &str = "x1";

/// Index of `x1` in the matrices of a `winkler` model.
pub const X1_INDEX: usize = 6;

/// One mass point at rest with its Jacobian rows J_t = ∂r_t/∂q.
#[derive(Debug, Clone, PartialEq)]
pub struct MassPoint {
    pub mass: f64,
    pub at: P<f64>,
    pub dx_dq: [f64; 6],
    pub dz_dq: [f64; 6],
}

/// First-order kinematics at q = 0: every mass point's Jacobian rows and the ω_i.
pub struct Linearization {
    /// Every mass point, in [`Chain::masses`] order.
    pub points: Vec<MassPoint>,
    /// ω_i = ∂φ_i/∂q for L1 … L5.
    pub omega: [[f64; 6]; 5],
    /// Cylinder lengths c3, c4, c5 at the pose [m].
    pub lengths: [f64; 3],
    /// ∂c_i/∂q for the three cylinders; i_ci is the entry of the joint it drives.
    pub dc_dq: [[f64; 6]; 3],
}

/// J_ti, ω_i, c_i and ∂c_i/∂q at q = 0 by forward-mode dual numbers (one pass per q_j).
pub fn linearize(chain: &Chain) -> Option<Linearization> {
    let rest = chain.masses(&[0.0; 6])?;
    let mut points: Vec<_> = rest
        .iter()
        .map(|(m, p)| MassPoint {
            mass: *m,
            at: *p,
            dx_dq: [0.0; 6],
            dz_dq: [0.0; 6],
        })
        .collect();
    let mut omega = [[0.0; 6]; 5];
    let mut lengths = [0.0; 3];
    let mut dc_dq = [[0.0; 6]; 3];
    for j in 0..6 {
        let mut q = [Dual64::from(0.0); 6];
        q[j] = Dual64::from(0.0).derivative();
        for (pt, (_, p)) in points.iter_mut().zip(chain.masses(&q)?) {
            pt.dx_dq[j] = p.x.eps;
            pt.dz_dq[j] = p.z.eps;
        }
        for (w, phi) in omega.iter_mut().zip(chain.frames(&q).phi) {
            w[j] = phi.eps;
        }
        for i in 0..3 {
            let c = chain.cylinder_length(i, &q)?;
            lengths[i] = c.re;
            dc_dq[i][j] = c.eps;
        }
    }
    Some(Linearization {
        points,
        omega,
        lengths,
        dc_dq,
    })
}

/// K_grav: the Hessian of g Σ m z(q) at q = 0 by hyper-dual numbers (eq. 8 with
/// 1 − cos θ ≈ θ²/2 is exactly this second-order term).
pub fn gravity_hessian(chain: &Chain) -> Option<DMatrix<f64>> {
    let mut h = DMatrix::zeros(6, 6);
    for j in 0..6 {
        for k in j..6 {
            let mut q = [HyperDual64::from(0.0); 6];
            q[j] = q[j].derivative1();
            q[k] = q[k].derivative2();
            let v = chain.gravity_potential(&q)?.eps1eps2;
            h[(j, k)] = v;
            h[(k, j)] = v;
        }
    }
    Some(h)
}

/// The Hessian ∂²c_i/∂q² of cylinder i's pin-to-pin length at q = 0 by hyper-dual numbers
/// (exact for any attachment the chain knows: pins, four-bar linkage, moment arm).
pub fn cylinder_length_hessian(chain: &Chain, i: usize) -> Option<DMatrix<f64>> {
    let mut h = DMatrix::zeros(6, 6);
    for j in 0..6 {
        for k in j..6 {
            let mut q = [HyperDual64::from(0.0); 6];
            q[j] = q[j].derivative1();
            q[k] = q[k].derivative2();
            let v = chain.cylinder_length(i, &q)?.eps1eps2;
            h[(j, k)] = v;
            h[(k, j)] = v;
        }
    }
    Some(h)
}

/// Eq. 12, first line: k_c = A1²E/(A1(c − c_p) + V1) + A2²E/(A2(c_k − c) + V2) [N/m].
pub fn cylinder_stiffness(cyl: &Cylinder, c: f64, e: f64) -> f64 {
    let (a1, a2) = (cyl.head_area_m2(), cyl.rod_area_m2());
    a1 * a1 * e / head_volume(cyl, c) + a2 * a2 * e / rod_volume(cyl, c)
}

/// Oil volume of the head chamber at length c: A1(c − c_p) + V1 [m³].
pub fn head_volume(cyl: &Cylinder, c: f64) -> f64 {
    cyl.head_area_m2() * (c - cyl.c_min_m) + cyl.dead_volume_head_m3
}

/// Oil volume of the rod chamber at length c: A2(c_k − c) + V2 [m³].
pub fn rod_volume(cyl: &Cylinder, c: f64) -> f64 {
    cyl.rod_area_m2() * (cyl.c_max_m - c) + cyl.dead_volume_rod_m3
}

/// Eq. 16: b_c = π η l d² / (D − d)² · [3 + ¾ d/(D − d)] [N·s/m], with d = D − clearance
/// and the gap term (D − d) read as the model says (diametral: the clearance; radial: half).
pub fn cylinder_damping(cyl: &Cylinder, eta: f64) -> f64 {
    let d = cyl.bore_m - cyl.clearance_m;
    let gap = match cyl.clearance_reading {
        ClearanceReading::Diametral => cyl.clearance_m,
        ClearanceReading::Radial => 0.5 * cyl.clearance_m,
    };
    std::f64::consts::PI * eta * cyl.piston_length_m * d * d / (gap * gap) * (3.0 + 0.75 * d / gap)
}

/// Largest accepted condition number of an excavator's assembled M.
const MAX_MASS_CONDITION: f64 = 1e12;

/// Every field can be finite and positive while the machine is out of any physical scale
/// (a mass-centre offset of 1e10 m beside members of a few metres, an inertia of 1e46 kg m²):
/// M then loses its definiteness to rounding, or an entry overflows. Refuse such a model
/// here, with its pointer, rather than let the analysis fail after the stream has started.
fn check_assembled(sys: &LinearSystem, at: &str) -> Result<(), Vec<Violation>> {
    for (name, m) in [("M", &sys.m), ("F", &sys.f), ("K", &sys.k)] {
        if m.iter().any(|v| !v.is_finite()) {
            return Err(vec![Violation::new(
                at,
                format!("the assembled {name} has a non-finite entry: a dimension, mass or inertia is out of any physical scale"),
            )]);
        }
    }
    // 6 × 6: the eigenvalues are cheap. A condition number past 1e12 leaves fewer than four
    // significant digits to the integrator's Newton solves (the 16 t machine's is about 1e3).
    let eig = sys.m.clone().symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if !(lo > 0.0 && hi / lo <= MAX_MASS_CONDITION) {
        let why = if lo > 0.0 {
            format!(
                "its condition number {} exceeds {MAX_MASS_CONDITION:e}",
                human(hi / lo)
            )
        } else {
            "it is not positive definite".to_string()
        };
        return Err(vec![Violation::new(
            at,
            format!(
                "the assembled mass matrix M has eigenvalues {} … {}: {why}; a mass, inertia or mass-centre offset is out of any physical scale",
                human(lo),
                human(hi)
            ),
        )]);
    }
    Ok(())
}

/// Validate and assemble an excavator. `at` is the model's pointer (`/model`).
pub fn assemble(
    model: &ExcavatorModel,
    at: &str,
) -> Result<(LinearSystem, ExcavatorAssembly), Vec<Violation>> {
    model.validate(at)?;
    super::kinematics::check_pose(model, at)?;
    let oil = model.oil.resolve(&format!("{at}/oil"))?;
    let (e, eta) = (oil.bulk_modulus_pa, oil.viscosity_pa_s);
    let chain = Chain::new(model);
    let internal = |what: &str| vec![Violation::new(at, format!("{what} at the pose"))];
    let lin = linearize(&chain).ok_or_else(|| internal("the kinematics cannot be evaluated"))?;
    let k_grav = gravity_hessian(&chain)
        .ok_or_else(|| internal("the gravity Hessian cannot be evaluated"))?;
    let mut derived = Vec::new();
    let mut row = |name: &str, value: f64, unit: &str, source: String| {
        derived.push(Derived {
            name: name.to_string(),
            value,
            unit: unit.to_string(),
            source,
        })
    };

    let winkler = model.support.ground_law == GroundLaw::Winkler;
    let n_dofs = if winkler { 7 } else { 6 };
    let mut notes = Vec::new();

    // M: Σ m J_tᵀJ_t + J_y ω ᵀω (docs/model.md §2, eqs. 6-7) and the slew block M22.
    let mut m = DMatrix::<f64>::zeros(n_dofs, n_dofs);
    for pt in &lin.points {
        let (jx, jz) = (&pt.dx_dq, &pt.dz_dq);
        for r in 0..6 {
            for c in 0..6 {
                m[(r, c)] += pt.mass * (jx[r] * jx[c] + jz[r] * jz[c]);
            }
        }
    }
    for i in 0..5 {
        let w = match model.kinetic_energy {
            KineticEnergyForm::RigidBody => lin.omega[i],
            KineticEnergyForm::JointRate => {
                let mut w = [0.0; 6];
                w[[1, 1, 3, 4, 5][i]] = 1.0;
                w
            }
        };
        for r in 0..6 {
            for c in 0..6 {
                m[(r, c)] += chain.j_y[i] * w[r] * w[c];
            }
        }
    }
    let axis = chain.slew_axis_x();
    // Every mass but L1's (index 0) turns with the platform.
    let m22: f64 = (1..5).map(|i| chain.j_z[i]).sum::<f64>()
        + lin
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != 0)
            .map(|(_, pt)| pt.mass * (pt.at.x - axis).powi(2))
            .sum::<f64>();
    m[(2, 2)] = m22;
    if winkler {
        // x1 moves every mass point by (1, 0) and turns nothing: M_xx = Σ m, M_xj = Σ m ∂x/∂q_j.
        let x = X1_INDEX;
        m[(x, x)] = lin.points.iter().map(|pt| pt.mass).sum::<f64>();
        for j in 0..6 {
            let v: f64 = lin.points.iter().map(|pt| pt.mass * pt.dx_dq[j]).sum();
            m[(x, j)] = v;
            m[(j, x)] = v;
        }
    }
    let total_mass = chain.total_mass();
    row(
        "m_total",
        total_mass,
        "kg",
        "Σ m_i, members and lumped masses".into(),
    );
    row(
        "M22",
        m22,
        "kg·m²",
        "docs/model.md §2: Σ_{i≥2} (J_iz + m_i ρ_i²)".into(),
    );

    // Ground (eqs. 11, 14).
    let s = &model.support;
    let a = s.half_gauge_m();
    let (k_o, k_src) = match (s.k_o_n_per_m, s.reaction_modulus_n_per_m3, s.soil) {
        (Some(k), _, _) => (k, "given".to_string()),
        (None, e_ro, soil) => {
            let (e_ro, what) = match (e_ro, soil) {
                (Some(e), _) => (e, "E_ro given".to_string()),
                (None, Some(soil)) => {
                    let (lo, hi) = soil.range_n_per_m3();
                    (
                        soil.reaction_modulus_n_per_m3(),
                        format!(
                            "E_ro mid-range of {soil:?} ({}-{} N/m³, Bowles Table 9-1)",
                            human(lo),
                            human(hi)
                        ),
                    )
                }
                (None, None) => (0.0, String::new()),
            };
            let tracks = match s.footprint {
                Footprint::PerTrack => 1.0,
                Footprint::BothTracks => 2.0,
            };
            let a1 = tracks * s.bearing_length_m.unwrap_or(0.0) * s.shoe_width_m;
            row("E_ro", e_ro, "N/m³", what);
            row(
                "A_1",
                a1,
                "m²",
                format!("{:?}: bearing length × shoe width × {tracks}", s.footprint),
            );
            (e_ro * a1, "eq. 11: E_ro · A_1".to_string())
        }
    };
    let (b_o, b_src) = match (s.b_o_ns_per_m, s.damping_modulus_s) {
        (Some(b), _) => (b, "given".to_string()),
        (None, e_po) => (
            2.0 * k_o * e_po.unwrap_or(0.0),
            "eq. 14: 2 · k_o · E_po".to_string(),
        ),
    };
    row("k_o", k_o, "N/m", k_src);
    row("b_o", b_o, "N·s/m", b_src);
    row("a", a, "m", "track gauge / 2".into());
    let mut k = DMatrix::<f64>::zeros(n_dofs, n_dofs);
    let mut f = DMatrix::<f64>::zeros(n_dofs, n_dofs);
    k[(0, 0)] = 2.0 * k_o;
    f[(0, 0)] = 2.0 * b_o;
    let h = s.centre_height_m;
    match s.ground_law {
        GroundLaw::TwoSprings => {
            k[(1, 1)] = 2.0 * k_o * a * a;
            f[(1, 1)] = 2.0 * b_o * a * a;
            if s.tangential_stiffness_n_per_m.is_some() {
                notes.push("support.tangential_stiffness_n_per_m is used by the winkler ground law only: the two_springs ground has no tangential spring".into());
            }
        }
        GroundLaw::Winkler => {
            // Each shoe s ∈ [±a − w/2, ±a + w/2] presses on E_ro L per unit width with
            // penetration θ0 + s θ1; its centre-bottom point (±a, −h) moves x1 + h θ1
            // horizontally against k_t (docs/model.md §10).
            let w = s.shoe_width_m;
            let (k_t, kt_src) = match s.tangential_stiffness_n_per_m {
                Some(k) => (k, "given".to_string()),
                None => (k_o, "default: k_o".to_string()),
            };
            let rocking = a * a + w * w / 12.0;
            let x = X1_INDEX;
            k[(1, 1)] = 2.0 * k_o * rocking + 2.0 * k_t * h * h;
            k[(1, x)] = 2.0 * k_t * h;
            k[(x, 1)] = 2.0 * k_t * h;
            k[(x, x)] = 2.0 * k_t;
            f[(1, 1)] = 2.0 * b_o * rocking;
            row("k_t", k_t, "N/m", kt_src);
            row(
                "K_ground_11",
                k[(1, 1)],
                "N·m/rad",
                "winkler shoes: 2 k_o (a² + w²/12) + 2 k_t h²".into(),
            );
            row(
                "K_ground_1x",
                k[(1, x)],
                "N/rad",
                "winkler shoes: 2 k_t h (θ1-x1 coupling)".into(),
            );
            row(
                "K_ground_xx",
                k[(x, x)],
                "N/m",
                "winkler shoes: 2 k_t".into(),
            );
            notes.push(format!(
                "ground_law winkler: the coordinate x1 (horizontal displacement of the L1 mass centre, m) follows theta5; each track is a rigid shoe of width {w} m, its bottom h = {h} m below the L1 mass centre, on a Winkler foundation (rocking term k_o w²/12) with a tangential spring k_t = {k_t:.4e} N/m (docs/model.md §10)"
            ));
        }
    }

    // Oil.
    row("E_u", e, "Pa", oil.bulk_modulus_source.clone());
    row("eta", eta, "Pa·s", oil.viscosity_source.clone());
    if let Some(rho) = oil.density_kg_m3 {
        row("rho", rho, "kg/m³", "875 [1 − 6.5e-4 (T − 15 °C)]".into());
    }

    // Slew motor (eq. 12, second line; eq. 15).
    let sl = &model.slew;
    let d21 = match (
        sl.displacement_m3_per_rad,
        sl.motor_displacement_m3_per_rad,
        sl.gear_ratio,
    ) {
        (Some(d), _, _) => d,
        (None, Some(d), Some(g)) => d * g,
        _ => 0.0,
    };
    let k2 = 2.0 * d21 * d21 * e / sl.duct_volume_m3;
    let b2 = match (sl.damping_nms_per_rad, sl.damping_ratio) {
        (Some(b), _) => b,
        (None, z) => 2.0 * z.unwrap_or(0.0) * (k2 * m22).sqrt(),
    };
    row(
        "d_21",
        d21,
        "m³/rad",
        "slew displacement at the platform (motor × gear ratio)".into(),
    );
    row("k_2", k2, "N·m/rad", "eqs. 10, 12: 2 d21² E_u / V21".into());
    row("b_2", b2, "N·m·s/rad", "given, or 2ζ√(k_2 M22)".into());
    k[(2, 2)] += k2;
    f[(2, 2)] += b2;

    // Cylinders (eqs. 10, 12, 15, 16) and their chambers.
    let grad_v: Vec<f64> = (0..6)
        .map(|j| {
            G * lin
                .points
                .iter()
                .map(|pt| pt.mass * pt.dz_dq[j])
                .sum::<f64>()
        })
        .collect();
    let mut chambers = Vec::new();
    // n_c F_c per cylinder: the static force of all the cylinders of a joint (pushing +).
    let mut held = [0.0; 3];
    for (i, (key, cyl)) in model.cylinders.iter().into_iter().enumerate() {
        let joint = i + 3;
        let n = cyl.count as f64;
        let c = lin.lengths[i];
        let ic = lin.dc_dq[i][joint];
        let kc = cylinder_stiffness(cyl, c, e);
        let bc = cylinder_damping(cyl, eta);
        let geom = match cyl.attachment {
            Attachment::Pins { .. } => "pins",
            Attachment::FourBar(_) => "four-bar linkage",
            Attachment::MomentArm { .. } => "given moment arm",
        };
        row(
            &format!("c{joint}"),
            c,
            "m",
            format!("{key} cylinder length at the pose ({geom})"),
        );
        row(
            &format!("i_c{joint}"),
            ic,
            "m/rad",
            format!("∂c{joint}/∂θ{joint}, exact (dual numbers, {geom})"),
        );
        row(
            &format!("k_c{joint}"),
            kc,
            "N/m",
            "eq. 12: A1²E/(A1(c−c_p)+V1) + A2²E/(A2(c_k−c)+V2)".into(),
        );
        row(
            &format!("b_c{joint}"),
            bc,
            "N·s/m",
            format!("eq. 16, {:?} reading of D − d", cyl.clearance_reading),
        );
        row(
            &format!("k_{joint}"),
            ic * ic * n * kc,
            "N·m/rad",
            format!("eq. 10: i_c² · n_c · k_c, n_c = {n}"),
        );
        row(
            &format!("b_{joint}"),
            ic * ic * n * bc,
            "N·m·s/rad",
            format!("eq. 15: i_c² · n_c · b_c, n_c = {n}"),
        );
        k[(joint, joint)] += ic * ic * n * kc;
        f[(joint, joint)] += ic * ic * n * bc;

        // Static holding force: F·i_c = ∂E_p,g/∂θ (virtual work), F > 0 pushes (head side).
        let (a1, a2) = (cyl.head_area_m2(), cyl.rod_area_m2());
        let force = grad_v[joint] / ic / n;
        held[i] = n * force;
        let (p_head, p_rod) = if force >= 0.0 {
            (force / a1, 0.0)
        } else {
            (0.0, -force / a2)
        };
        let (v1, v2) = (head_volume(cyl, c), rod_volume(cyl, c));
        chambers.push(Chamber {
            name: format!("{key} head"),
            coordinate: joint,
            static_pressure_pa: p_head,
            dp_per_rad: -e * a1 * ic / v1,
            area_m2: a1,
            relief_pa: cyl.relief_setting_pa(),
        });
        chambers.push(Chamber {
            name: format!("{key} rod"),
            coordinate: joint,
            static_pressure_pa: p_rod,
            dp_per_rad: e * a2 * ic / v2,
            area_m2: a2,
            relief_pa: cyl.relief_setting_pa(),
        });
        row(
            &format!("p_{joint}1"),
            p_head,
            "Pa",
            "static head pressure: (∂E_p,g/∂θ)/(i_c n_c A1) when pushing".into(),
        );
        row(
            &format!("p_{joint}2"),
            p_rod,
            "Pa",
            "static rod pressure: −(∂E_p,g/∂θ)/(i_c n_c A2) when pulling".into(),
        );
        let frac = (c - cyl.c_min_m) / (cyl.c_max_m - cyl.c_min_m);
        if !(0.05..=0.95).contains(&frac) {
            notes.push(format!(
                "the {key} cylinder is at {:.0} % of its stroke at the pose: its stiffness (eq. 12) is dominated by one chamber's dead volume",
                100.0 * frac
            ));
        }
    }
    for r in 0..6 {
        for c in 0..6 {
            k[(r, c)] += k_grav[(r, c)];
        }
    }
    for j in 0..6 {
        row(
            &format!("K_grav_{j}{j}"),
            k_grav[(j, j)],
            if j == 0 { "N/m" } else { "N·m/rad" },
            "Hessian of g Σ m z(q) at q = 0 (eq. 8), exact (hyper-dual)".into(),
        );
    }

    // The two terms of the complete linearization (docs/model.md §10), reported either way.
    let weight = G * total_mass;
    let mut k_geo = DMatrix::<f64>::zeros(6, 6);
    for (i, nf) in held.iter().enumerate() {
        let hess = cylinder_length_hessian(&chain, i)
            .ok_or_else(|| internal("the cylinder length Hessian cannot be evaluated"))?;
        k_geo -= hess * *nf;
    }
    let k_offset = -weight * h;
    let mut shares = Vec::new();
    for j in 3..6 {
        row(
            &format!("K_geo_{j}{j}"),
            k_geo[(j, j)],
            "N·m/rad",
            format!(
                "geometric stiffness of the preloaded cylinder: −n_c F_c ∂²c{j}/∂θ{j}², F_c the static force (pushing +), Hessian exact (hyper-dual)"
            ),
        );
        shares.push(format!(
            "K_geo_{j}{j} = {:.4e} N·m/rad ({:+.2} % of K{j}{j})",
            k_geo[(j, j)],
            100.0 * k_geo[(j, j)] / k[(j, j)]
        ));
    }
    row(
        "K_offset_11",
        k_offset,
        "N·m/rad",
        format!("−W h: the ground reactions act h = {h} m below the L1 mass centre"),
    );
    shares.push(format!(
        "K_offset_11 = −W h = {k_offset:.4e} N·m/rad ({:+.4} % of K11)",
        100.0 * k_offset / k[(1, 1)]
    ));
    let included = match model.linearization {
        LinearizationForm::Complete => {
            for r in 0..6 {
                for c in 0..6 {
                    k[(r, c)] += k_geo[(r, c)];
                }
            }
            k[(1, 1)] += k_offset;
            "included (linearization \"complete\")"
        }
        LinearizationForm::Paper => {
            "not included (linearization \"paper\"; \"complete\" adds them)"
        }
    };
    notes.push(format!(
        "the two terms the paper's linearization omits (docs/model.md §10), {included}: {}",
        shares.join(", ")
    ));

    // Statics (docs/model.md §6).
    let moment: f64 = lin.points.iter().map(|pt| G * pt.mass * pt.at.x).sum();
    let xt = s.tipping_line_m();
    let (mut stab, mut over) = (0.0, 0.0);
    for pt in &lin.points {
        let arm = G * pt.mass * (xt - pt.at.x);
        if arm >= 0.0 {
            stab += arm;
        } else {
            over -= arm;
        }
    }
    let statics = StaticReactions {
        weight_n: weight,
        near_track_n: weight / 2.0 + moment / (2.0 * a),
        far_track_n: weight / 2.0 - moment / (2.0 * a),
        tipping_line_x_m: xt,
        stabilizing_moment_nm: stab,
        overturning_moment_nm: over,
        stability_ratio: if over > 0.0 {
            stab / over
        } else {
            f64::INFINITY
        },
    };
    if statics.statically_unstable() {
        notes.push(format!(
            "statically unstable: the static stability ratio is {:.3} and the far track carries {:.0} N at rest (the machine tips over statically when the ratio is below 1 or the far track's reaction below 0); the linear results describe small motion about a rest state that real, unilateral ground cannot hold and are flagged (summary.stability.statically_unstable); run with \"nonlinear\": {{}} to see it tip",
            statics.stability_ratio, statics.far_track_n
        ));
    }
    let k_min = k.clone().symmetric_eigenvalues().min();
    if k_min < 0.0 {
        notes.push(format!(
            "K is indefinite (smallest eigenvalue {}): the pose is statically unstable, gravity's negative stiffness outweighs the springs",
            human(k_min)
        ));
    }
    let decoupled = (0..n_dofs).all(|j| {
        j == 2
            || [&m, &f, &k]
                .iter()
                .all(|x| x[(2, j)] == 0.0 && x[(j, 2)] == 0.0)
    });
    if decoupled {
        notes.push("theta2 (slew) is decoupled from the in-plane coordinates: M, F, K are block-diagonal {theta2} ⊕ the rest (docs/model.md §2)".into());
    }
    let mut coordinates: Vec<String> = COORDINATES.iter().map(|s| s.to_string()).collect();
    if winkler {
        coordinates.push(X1.to_string());
    }
    let system = LinearSystem {
        sparse: None,
        coordinates,
        m,
        f,
        k,
    };
    check_assembled(&system, at)?;
    let drawing = chain
        .drawing(&[0.0; 6])
        .ok_or_else(|| internal("the kinematics cannot be evaluated"))?;
    let names = ["boom", "stick", "bucket"];
    let mass_x = lin.points.iter().map(|pt| pt.mass * pt.at.x).sum::<f64>() / total_mass;
    let mass_z = lin.points.iter().map(|pt| pt.mass * pt.at.z).sum::<f64>() / total_mass;
    let geometry = PoseGeometry {
        joints_m: drawing.joints,
        angles_rad: drawing.phi.to_vec(),
        cylinders: drawing
            .cylinders
            .into_iter()
            .zip(names)
            .filter_map(|(c, name)| {
                c.map(|c| CylinderGeometry {
                    name: name.into(),
                    base_m: c.base,
                    rod_m: c.rod,
                    linkage_m: c.linkage,
                })
            })
            .collect(),
        mass_centre_m: [mass_x, mass_z],
        half_gauge_m: a,
        shoe_width_m: s.shoe_width_m,
        ground_z_m: -h,
    };
    let assembly = ExcavatorAssembly {
        geometry,
        total_mass_kg: total_mass,
        derived,
        statics,
        ground: GroundSprings {
            k_o_n_per_m: k_o,
            b_o_ns_per_m: b_o,
            half_gauge_m: a,
        },
        chambers,
        oil: OilProperties {
            bulk_modulus_pa: e,
            viscosity_pa_s: eta,
            temperature_c: oil.temperature_c,
            source: oil.source,
        },
        notes,
    };
    Ok((system, assembly))
}
