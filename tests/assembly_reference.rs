//! The default machine's M, K and F assembled a second way (tests/common/machine.rs): the
//! kinetic energy of each member from finite-difference velocities of its mass centre and
//! its rotation, the potential energy's Hessian by finite differences, the Rayleigh
//! dissipation function likewise — compared entry by entry with `src/assembly/` at 1e-6,
//! so that a dropped inertia, a missing term or a wrong factor cannot pass. Then the
//! statics and chamber gains the indicators use, and the modes at bands as narrow as the
//! model allows.

mod common;

use common::machine::Machine;
use excavator_dyn::analysis::normal_modes;
use excavator_dyn::assembly::excavator::assemble;
use excavator_dyn::assembly::ExcavatorAssembly;
use excavator_dyn::examples;
use excavator_dyn::model::excavator::ExcavatorModel;
use excavator_dyn::model::Model;
use excavator_dyn::system::LinearSystem;
use nalgebra::DMatrix;

fn default_model(temperature_c: f64) -> ExcavatorModel {
    match examples::default_request(temperature_c).model {
        Model::Excavator(m) => *m,
        Model::Matrices(_) => unreachable!("the default is an excavator"),
    }
}

fn build(m: &ExcavatorModel) -> (LinearSystem, ExcavatorAssembly) {
    assemble(m, "/model").expect("the default machine assembles")
}

/// Entry by entry: |code − reference| ≤ 1e-6 |reference|, plus 1e-11 of the entry's
/// diagonal scale √(X_jj X_kk) for the entries that are zero (the finite differences leave
/// round-off of about 1e-13 of that scale there).
fn assert_entrywise(name: &str, code: &DMatrix<f64>, reference: &DMatrix<f64>) {
    let mut worst: f64 = 0.0;
    for j in 0..6 {
        for k in 0..6 {
            let (a, b) = (code[(j, k)], reference[(j, k)]);
            let scale = (reference[(j, j)] * reference[(k, k)]).abs().sqrt();
            let tol = 1e-6 * b.abs() + 1e-11 * scale;
            assert!(
                (a - b).abs() <= tol,
                "{name}[{j}][{k}]: assembled {a:e}, reference {b:e} (difference {:e}, allowed {tol:e})\ncode\n{code}\nreference\n{reference}",
                (a - b).abs()
            );
            if b != 0.0 && b.abs() > 1e-9 * scale {
                worst = worst.max((a - b).abs() / b.abs());
            }
        }
    }
    println!("{name}: worst relative difference {worst:.1e}");
}

fn reference<'a>(model: &'a ExcavatorModel, asm: &ExcavatorAssembly) -> Machine<'a> {
    // E_u and η from the oil law, which tests/excavator_model.rs checks against the paper's
    // Table 1 and the Walther relation.
    Machine::new(model, asm.oil.bulk_modulus_pa, asm.oil.viscosity_pa_s)
}

#[test]
fn mass_matrix_is_the_kinetic_energy_of_the_members() {
    for t in [80.0, 90.0] {
        let model = default_model(t);
        let (sys, asm) = build(&model);
        assert_entrywise("M", &sys.m, &reference(&model, &asm).mass_matrix());
    }
}

#[test]
fn stiffness_matrix_is_the_hessian_of_the_potential() {
    for t in [80.0, 90.0] {
        let model = default_model(t);
        let (sys, asm) = build(&model);
        assert_entrywise("K", &sys.k, &reference(&model, &asm).stiffness_matrix());
    }
}

#[test]
fn damping_matrix_is_the_dissipation_function() {
    for t in [80.0, 90.0] {
        let model = default_model(t);
        let (sys, asm) = build(&model);
        assert_entrywise("F", &sys.f, &reference(&model, &asm).damping_matrix());
    }
}

#[test]
fn every_member_inertia_counts() {
    // Each J_y and J_z enters M: removing one from the reference moves an entry of M by far
    // more than the 1e-6 the comparison allows (the smallest, the bucket's J_y = 150 kg·m²,
    // is 40 % of M55).
    let model = default_model(80.0);
    let (sys, asm) = build(&model);
    for i in 0..5 {
        for axis in ["y", "z"] {
            let mut m = model.clone();
            match axis {
                "y" => m.members[i].j_y_kg_m2 = 0.0,
                _ if i == 0 => continue, // the undercarriage does not slew
                _ => m.members[i].j_z_kg_m2 = Some(0.0),
            }
            let r = Machine::new(&m, asm.oil.bulk_modulus_pa, asm.oil.viscosity_pa_s);
            let diff = (&sys.m - r.mass_matrix()).amax();
            let inertia = match axis {
                "y" => model.members[i].j_y_kg_m2,
                _ => model.members[i].j_z_kg_m2.unwrap_or(0.0),
            };
            assert!(
                (diff - inertia).abs() <= 1e-6 * inertia,
                "J_{axis} of member {i}: M moves by {diff}, the inertia is {inertia}"
            );
        }
    }
}

#[test]
fn static_reactions_and_chamber_gains_follow_from_the_geometry() {
    let model = default_model(80.0);
    let (_, asm) = build(&model);
    let r = reference(&model, &asm);
    let (near, far) = r.static_reactions();
    let s = &asm.statics;
    assert!(
        (s.near_track_n - near).abs() <= 1e-9 * near,
        "{} vs {near}",
        s.near_track_n
    );
    assert!(
        (s.far_track_n - far).abs() <= 1e-9 * near,
        "{} vs {far}",
        s.far_track_n
    );
    // Default machine: about 60 kN on the far track at rest (docs/model.md §9).
    assert!((59e3..61e3).contains(&far), "far track {far} N");
    let (k_o, b_o, a) = r.ground();
    assert_eq!(asm.ground.k_o_n_per_m, k_o);
    assert_eq!(asm.ground.b_o_ns_per_m, b_o);
    assert_eq!(asm.ground.half_gauge_m, a);

    for (i, key) in ["boom", "stick", "bucket"].iter().enumerate() {
        let joint = i + 3;
        let ic = r.transmission(i);
        let (v1, v2) = r.volumes(i);
        let (a1, a2) = (r.head_area(i), r.rod_area(i));
        // Holding force by virtual work: F · i_c · n = ∂(g Σ m z)/∂θ_joint.
        let force = r.gravity_gradient(joint) / (ic * r.count(i));
        let (p_head, p_rod) = if force >= 0.0 {
            (force / a1, 0.0)
        } else {
            (0.0, -force / a2)
        };
        let chamber = |side: &str| {
            asm.chambers
                .iter()
                .find(|c| c.name == format!("{key} {side}"))
                .unwrap_or_else(|| panic!("{key} {side}"))
        };
        let (head, rod) = (chamber("head"), chamber("rod"));
        assert_eq!((head.coordinate, rod.coordinate), (joint, joint));
        let p_scale = p_head.max(p_rod);
        assert!(
            (head.static_pressure_pa - p_head).abs() <= 1e-6 * p_scale,
            "{key} head"
        );
        assert!(
            (rod.static_pressure_pa - p_rod).abs() <= 1e-6 * p_scale,
            "{key} rod"
        );
        // Δp = −E A1 Δc / V1 in the head, +E A2 Δc / V2 in the rod, Δc = i_c Δθ.
        let (g_head, g_rod) = (-r.e * a1 * ic / v1, r.e * a2 * ic / v2);
        assert!(
            (head.dp_per_rad - g_head).abs() <= 1e-6 * g_head.abs(),
            "{key} head gain"
        );
        assert!(
            (rod.dp_per_rad - g_rod).abs() <= 1e-6 * g_rod.abs(),
            "{key} rod gain"
        );
    }
}

/// The modes the `modes` event reports (complex modes of the state matrix). Since M, K, F
/// are pinned to the reference at 1e-6, the bands only absorb the rounding of the figures
/// quoted here: ±0.0005 Hz on a frequency, ±0.00005 on a damping ratio. A change of any
/// input of the default machine or of the model moves at least one out (J_y left out of M:
/// stick 11.95 → 15.24 Hz, boom 2.680 → 2.766 Hz).
#[test]
fn modes_of_the_default_machine() {
    let (sys, _) = build(&default_model(80.0));
    let complex = excavator_dyn::analysis::complex_modes(&sys).expect("modes");
    let under: Vec<_> = complex
        .modes
        .iter()
        .filter(|m| m.damped_frequency_hz > 0.0)
        .map(|m| {
            (
                sys.coordinates[m.dominant_coordinate].as_str(),
                m.frequency_hz,
                m.damping_ratio,
            )
        })
        .collect();
    let want = [
        ("theta2", 1.3155, 0.01625),
        ("theta3", 2.6802, 0.04552),
        ("theta4", 11.9506, 0.15571),
        ("theta5", 16.7507, 0.34898),
    ];
    assert_eq!(under.len(), want.len(), "{under:?}");
    for ((name, hz, zeta), (w_name, w_hz, w_zeta)) in under.iter().zip(want) {
        assert_eq!(*name, w_name, "{under:?}");
        assert!((hz - w_hz).abs() <= 5e-4, "{name}: {hz} Hz, want {w_hz}");
        assert!(
            (zeta - w_zeta).abs() <= 5e-5,
            "{name}: ζ = {zeta}, want {w_zeta}"
        );
    }
    // The other four are over-damped (the ground and the stiff oil columns).
    assert_eq!(complex.modes.len(), 8);
    // The undamped boom mode (normal modes, K φ = ω² M φ) sits 0.0003 Hz below its damped
    // counterpart's |λ|/2π.
    let normal = normal_modes(&sys).expect("SPD");
    let boom = normal
        .modes
        .iter()
        .find(|m| sys.coordinates[m.dominant_coordinate] == "theta3")
        .expect("a boom mode");
    assert!(
        (boom.frequency_hz - 2.6799).abs() <= 5e-4,
        "{}",
        boom.frequency_hz
    );
}

/// The slew axis is vertical through O2; on the default machine O2 sits above O1 (L1's
/// s = (0, 0.47) m), so a slew term measured from x = 0 instead of the axis would go unseen.
/// With O2 moved 0.12 m off O1 every matrix must still be the reference's.
#[test]
fn an_off_centre_slew_axis_is_taken_where_it_is() {
    let mut model = default_model(80.0);
    model.members[0].s_m[0] = 0.12;
    let (sys, asm) = build(&model);
    let r = reference(&model, &asm);
    assert_entrywise("M", &sys.m, &r.mass_matrix());
    assert_entrywise("K", &sys.k, &r.stiffness_matrix());
    assert_entrywise("F", &sys.f, &r.damping_matrix());
    // The platform carries the manipulator with it: every turning mass keeps its distance
    // to the axis, so M22 is the centred machine's (and a slew term taken about O1 instead
    // of O2 would have changed it).
    let centred = build(&default_model(80.0)).0;
    assert!(
        (sys.m[(2, 2)] - centred.m[(2, 2)]).abs() <= 1e-12 * centred.m[(2, 2)],
        "M22 {} vs {}",
        sys.m[(2, 2)],
        centred.m[(2, 2)]
    );
}

/// docs/model.md §6: statically unstable when the static stability ratio is below 1 or the
/// far track would have to pull; exactly 1 and exactly 0 N are the limits, still standing.
#[test]
fn statically_unstable_means_ratio_below_one_or_a_pulling_far_track() {
    let (_, asm) = build(&default_model(80.0));
    let base = asm.statics.clone();
    assert!(!base.statically_unstable(), "{base:?}");
    let with = |ratio: f64, far: f64| {
        let mut s = base.clone();
        s.stability_ratio = ratio;
        s.far_track_n = far;
        s.statically_unstable()
    };
    assert!(with(0.9, 1e4));
    assert!(with(1.5, -1.0));
    assert!(with(0.9, -1.0));
    assert!(!with(1.0, 1e4));
    assert!(!with(1.5, 0.0));
    assert!(!with(f64::INFINITY, 1e4));
}

/// The derived table is what a reviewer checks the assembly by: its per-joint stiffness and
/// damping rows (eqs. 10, 15) and the gravity Hessian's diagonal must add up to the
/// assembled K and F diagonals of the cylinder joints; the pose drawing's mass centre must be
/// the one the track reactions follow from.
#[test]
fn the_derived_table_adds_up_to_the_assembled_matrices() {
    let model = default_model(80.0);
    let (sys, asm) = build(&model);
    let row = |name: &str| {
        asm.derived
            .iter()
            .find(|d| d.name == name)
            .unwrap_or_else(|| panic!("no derived row {name}"))
            .value
    };
    for j in 3..6 {
        let k = row(&format!("k_{j}")) + row(&format!("K_grav_{j}{j}"));
        let b = row(&format!("b_{j}"));
        println!(
            "joint {j}: k {k:e} vs K {:e}, b {b:e} vs F {:e}",
            sys.k[(j, j)],
            sys.f[(j, j)]
        );
        assert!(
            (k - sys.k[(j, j)]).abs() <= 1e-9 * sys.k[(j, j)].abs(),
            "K_{j}{j}"
        );
        assert!(
            (b - sys.f[(j, j)]).abs() <= 1e-9 * sys.f[(j, j)].abs(),
            "F_{j}{j}"
        );
    }
    // The drawing's mass centre carries the weight's moment about the track centre, which
    // splits the weight between the tracks: near − far = W x_c / a (docs/model.md §6).
    let st = &asm.statics;
    let a = asm.geometry.half_gauge_m;
    let x_c = (st.near_track_n - st.far_track_n) * a / st.weight_n;
    let got = asm.geometry.mass_centre_m[0];
    println!("mass centre x: drawing {got} m, from the reactions {x_c} m");
    assert!((got - x_c).abs() <= 1e-9 * x_c.abs(), "{got} vs {x_c}");
}

/// The cylinders' own masses (none on the default machine), lumped half at each end: the
/// base pin, and the rod pin or the four-bar's joint J (docs/model.md §2). Every matrix and
/// the static reactions must still be the reference's, and M must change by more than the
/// tolerance, so that a lost or misplaced half cannot pass.
#[test]
fn cylinder_masses_count_at_both_ends() {
    let mut model = default_model(80.0);
    model.cylinders.boom.mass_kg = 160.0; // n_c = 2 on this machine
    model.cylinders.stick.mass_kg = 190.0;
    model.cylinders.bucket.mass_kg = 95.0; // through the four-bar
    let (sys, asm) = build(&model);
    let r = reference(&model, &asm);
    assert_entrywise("M", &sys.m, &r.mass_matrix());
    assert_entrywise("K", &sys.k, &r.stiffness_matrix());
    assert_entrywise("F", &sys.f, &r.damping_matrix());
    let (near, far) = r.static_reactions();
    let st = &asm.statics;
    assert!(
        (st.near_track_n - near).abs() <= 1e-9 * near,
        "near {} vs {near}",
        st.near_track_n
    );
    assert!(
        (st.far_track_n - far).abs() <= 1e-9 * far.abs(),
        "far {} vs {far}",
        st.far_track_n
    );
    let bare = build(&default_model(80.0)).0;
    for j in [2, 3, 4, 5] {
        assert!(
            (sys.m[(j, j)] - bare.m[(j, j)]).abs() > 1e-4 * bare.m[(j, j)],
            "M{j}{j} {} vs {}",
            sys.m[(j, j)],
            bare.m[(j, j)]
        );
    }
}

/// The four-bar's joint J closes on the side the model names (docs/model.md §2): with the
/// other side (the default machine's is left) the bucket linkage is another mechanism, and
/// the assembly must still be the reference's for it. On the right the bucket cylinder is
/// 2.537 m long at the pose, past the default's 2.5 m stroke: the test lengthens it.
#[test]
fn the_four_bar_closes_on_the_side_it_is_given() {
    use excavator_dyn::model::excavator::{Attachment, LinkSide};
    let mut model = default_model(80.0);
    let Attachment::FourBar(fb) = &mut model.cylinders.bucket.attachment else {
        panic!("the default bucket cylinder drives a four-bar");
    };
    fb.j_side = match fb.j_side {
        LinkSide::Left => LinkSide::Right,
        LinkSide::Right => LinkSide::Left,
    };
    model.cylinders.bucket.c_max_m = 2.6;
    match assemble(&model, "/model") {
        Ok((sys, asm)) => {
            let r = reference(&model, &asm);
            assert_entrywise("M", &sys.m, &r.mass_matrix());
            assert_entrywise("K", &sys.k, &r.stiffness_matrix());
            assert_entrywise("F", &sys.f, &r.damping_matrix());
        }
        Err(v) => panic!("{v:?}"),
    }
}

/// A cylinder given by its moment arm instead of pins (c = c0 + r θ, its mass at the joint it
/// drives): the stick cylinder so described, with a mass, against the reference.
#[test]
fn a_moment_arm_cylinder_is_assembled_by_its_arm() {
    use excavator_dyn::model::excavator::Attachment;
    let base = default_model(80.0);
    let (_, asm) = build(&base);
    let r0 = reference(&base, &asm);
    let mut model = base.clone();
    model.cylinders.stick.attachment = Attachment::MomentArm {
        moment_arm_m: -0.9 * r0.transmission(1),
        length_m: r0.length(1, &[0.0; 6]),
    };
    model.cylinders.stick.mass_kg = 190.0;
    let (sys, asm) = build(&model);
    let r = reference(&model, &asm);
    assert_entrywise("M", &sys.m, &r.mass_matrix());
    assert_entrywise("K", &sys.k, &r.stiffness_matrix());
    assert_entrywise("F", &sys.f, &r.damping_matrix());
}

/// The working range (docs/model.md §9.6) against the reference kinematics: each joint range
/// ends where its cylinder reaches a stroke end, and the envelope of the tooth tip over the
/// same grid of the three ranges (reach at ground level by linear interpolation of the
/// crossings, depth and height) is the reference's to round-off.
#[test]
fn the_working_range_follows_the_strokes_and_the_tip_envelope() {
    use excavator_dyn::assembly::kinematics::working_range;
    let model = default_model(80.0);
    let (_, asm) = build(&model);
    let r = reference(&model, &asm);
    let step = 2.0;
    let wr = working_range(&model, step).expect("a range");
    let pose = [
        model.pose_deg.theta3,
        model.pose_deg.theta4,
        model.pose_deg.theta5,
    ];
    let cyl = [
        &model.cylinders.boom,
        &model.cylinders.stick,
        &model.cylinders.bucket,
    ];
    let mut ranges = [(0.0, 0.0); 3];
    for i in 0..3 {
        let [lo, hi] = wr.joint_ranges_deg[i];
        ranges[i] = ((lo - pose[i]).to_radians(), (hi - pose[i]).to_radians());
        for th in [ranges[i].0, ranges[i].1] {
            let mut q = [0.0; 6];
            q[i + 3] = th;
            let c = r.length(i, &q);
            let to_end = (c - cyl[i].c_min_m).abs().min((c - cyl[i].c_max_m).abs());
            assert!(
                to_end < 1e-9,
                "cylinder {i} at {th} rad: {c} m, stroke [{}, {}]",
                cyl[i].c_min_m,
                cyl[i].c_max_m
            );
        }
    }
    let grid = |(lo, hi): (f64, f64)| {
        let n = (((hi - lo).to_degrees() / step).ceil() as usize).max(1);
        (0..=n).map(move |k| lo + (hi - lo) * k as f64 / n as f64)
    };
    let ground = -model.support.centre_height_m;
    let axis = r.pose(&[0.0; 6]).joint[1][0];
    let (mut reach, mut low, mut high) = (f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for t3 in grid(ranges[0]) {
        for t5 in grid(ranges[2]) {
            let mut prev: Option<[f64; 2]> = None;
            for t4 in grid(ranges[1]) {
                let tip = r.tip(&[0.0, 0.0, 0.0, t3, t4, t5]);
                low = low.min(tip[1]);
                high = high.max(tip[1]);
                if let Some(p) = prev {
                    let (a, b) = (p[1] - ground, tip[1] - ground);
                    if a * b <= 0.0 && a != b {
                        reach = reach.max(p[0] + (tip[0] - p[0]) * a / (a - b) - axis);
                    }
                }
                prev = Some(tip);
            }
        }
    }
    println!(
        "reach {} m (reference {reach}), depth {} m ({}), height {} m ({})",
        wr.reach_at_ground_m,
        wr.dig_depth_m,
        ground - low,
        wr.cutting_height_m,
        high - ground
    );
    assert!((wr.reach_at_ground_m - reach).abs() < 1e-9, "reach");
    assert!((wr.dig_depth_m - (ground - low)).abs() < 1e-9, "depth");
    assert!(
        (wr.cutting_height_m - (high - ground)).abs() < 1e-9,
        "height"
    );
}

/// Over-side lift chart points (docs/model.md §9.6) against the reference kinematics and
/// statics: at the boom and stick angles reported, O5 is at the requested radius and height;
/// the tipping load is the restoring moment of every mass about the tipping line (the
/// bucket's centre at O5 + the curled offset) over the load's arm; the rated load is its
/// rating fraction; the stroke flag is the cylinders' lengths against their strokes.
#[test]
fn lift_chart_points_follow_the_reference_kinematics_and_moments() {
    use excavator_dyn::assembly::kinematics::{lift_chart_point, LiftChartSettings};
    let model = default_model(80.0);
    let (_, asm) = build(&model);
    let r = reference(&model, &asm);
    let settings = LiftChartSettings::default();
    let xt = model.support.tipping_line_m();
    let axis = r.pose(&[0.0; 6]).joint[1][0];
    let pose = [model.pose_deg.theta3, model.pose_deg.theta4];
    let mut outside = 0;
    for (radius, height) in [
        (4.5, 0.0),
        (6.0, 0.0),
        (7.5, 0.0),
        (4.5, 3.0),
        (6.0, 4.5),
        (3.0, -2.0),
        (7.0, 2.5),
    ] {
        let p = lift_chart_point(&model, radius, height, &settings).expect("reachable");
        let q = [
            0.0,
            0.0,
            0.0,
            (p.boom_deg - pose[0]).to_radians(),
            (p.stick_deg - pose[1]).to_radians(),
            0.0,
        ];
        let at = r.pose(&q);
        let o5 = at.joint[4];
        let want = [axis + radius, height - model.support.centre_height_m];
        assert!(
            (o5[0] - want[0]).abs() < 1e-9 && (o5[1] - want[1]).abs() < 1e-9,
            "({radius}, {height}): O5 at {o5:?}, wanted {want:?}"
        );
        let restoring: f64 = (0..5)
            .map(|i| {
                let x = if i == 4 {
                    o5[0] + settings.bucket_offset_m[0]
                } else {
                    r.centre(&at, i)[0]
                };
                model.members[i].mass_kg * (xt - x)
            })
            .sum();
        let tipping = restoring / (o5[0] - xt);
        assert!(
            (p.tipping_load_kg - tipping).abs() <= 1e-9 * tipping.abs(),
            "({radius}, {height}): {} vs {tipping}",
            p.tipping_load_kg
        );
        assert_eq!(
            p.rated_load_kg,
            settings.rating_fraction * p.tipping_load_kg
        );
        let cyl = [&model.cylinders.boom, &model.cylinders.stick];
        let within = (0..2).all(|i| {
            let c = r.length(i, &q);
            c >= cyl[i].c_min_m && c <= cyl[i].c_max_m
        });
        assert_eq!(p.within_strokes, within, "({radius}, {height})");
        outside += usize::from(!within);
    }
    println!("{outside} of the points lie outside a stroke");
    // Beyond the reach of boom and stick together, and inside the tipping line: no point.
    assert!(lift_chart_point(&model, 12.0, 0.0, &settings).is_none());
    assert!(lift_chart_point(&model, 0.5, 1.0, &settings).is_none());
}
