//! The excavator model against independent references: the paper's and docs/model.md §9's
//! numbers, published spec-sheet figures, finite differences of the nonlinear kinematics,
//! and the validation rules with their pointers.

use excavator_dyn::assembly::excavator::{assemble, gravity_hessian, linearize};
use excavator_dyn::assembly::kinematics::{
    lift_chart_point, working_range, Chain, LiftChartSettings,
};
use excavator_dyn::error::{InputError, Violation};
use excavator_dyn::examples;
use excavator_dyn::model::excavator::{Attachment, ExcavatorModel, Payload};
use excavator_dyn::model::oil::{Oil, OilGrade};
use excavator_dyn::model::{Model, RunRequest};
use excavator_dyn::system::LinearSystem;
use nalgebra::DMatrix;

fn default_model(t: f64) -> ExcavatorModel {
    match examples::default_request(t).model {
        Model::Excavator(m) => *m,
        Model::Matrices(_) => panic!("the default is an excavator"),
    }
}

fn build(m: &ExcavatorModel) -> (LinearSystem, excavator_dyn::assembly::ExcavatorAssembly) {
    match assemble(m, "/model") {
        Ok(x) => x,
        Err(v) => panic!("the model should assemble: {v:?}"),
    }
}

fn derived(asm: &excavator_dyn::assembly::ExcavatorAssembly, name: &str) -> f64 {
    asm.derived
        .iter()
        .find(|d| d.name == name)
        .map(|d| d.value)
        .unwrap_or_else(|| panic!("derived row {name} missing"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Violations of a model that must be rejected.
fn violations(m: &ExcavatorModel) -> Vec<Violation> {
    match assemble(m, "/model") {
        Ok(_) => panic!("the model should have been rejected"),
        Err(v) => v,
    }
}

fn has(v: &[Violation], pointer: &str, needle: &str) -> bool {
    v.iter()
        .any(|x| x.pointer == pointer && x.detail.contains(needle))
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let (sys, _) = build(&default_model(80.0));
    let scale = sys.m.amax();
    // Σ m JᵀJ + J ωᵀω is symmetric by construction: only rounding may differ.
    assert!((&sys.m - sys.m.transpose()).amax() <= 1e-12 * scale);
    assert!(sys.m.clone().cholesky().is_some(), "M must be SPD");
    let k = &sys.k;
    assert!(
        (k - k.transpose()).amax() <= 1e-12 * k.amax(),
        "K symmetric"
    );
}

#[test]
fn mass_of_theta0_is_the_machine_mass() {
    let (sys, asm) = build(&default_model(80.0));
    // θ0 translates every mass vertically with unit rate: M00 = Σ m = 16 000 kg (the paper's).
    assert!(
        rel(sys.m[(0, 0)], 16_000.0) < 1e-12,
        "M00 = {}",
        sys.m[(0, 0)]
    );
    assert!(rel(asm.total_mass_kg, 16_000.0) < 1e-12);
}

#[test]
fn slew_block_is_decoupled() {
    let (sys, _) = build(&default_model(80.0));
    for (name, x) in [("M", &sys.m), ("F", &sys.f), ("K", &sys.k)] {
        for j in (0..6).filter(|&j| j != 2) {
            assert_eq!(x[(2, j)], 0.0, "{name}[theta2, {j}]");
            assert_eq!(x[(j, 2)], 0.0, "{name}[{j}, theta2]");
        }
        assert!(x[(2, 2)] > 0.0, "{name}[theta2, theta2] positive");
    }
    assert!(
        sys.blocks().contains(&vec![2]),
        "{{theta2}} is its own block"
    );
}

#[test]
fn ground_springs_and_dampers_follow_eqs_11_and_14() {
    let m = default_model(80.0);
    let (sys, asm) = build(&m);
    // k_o = E_ro · A1 = 5.5e8 · 3.16 · 0.5 = 8.69e8 N/m, b_o = 2 k_o E_po (docs/model.md §9.2).
    let (k_o, b_o, a) = (8.69e8, 8.69e6, 0.995);
    assert!(rel(asm.ground.k_o_n_per_m, k_o) < 1e-12);
    assert!(rel(asm.ground.b_o_ns_per_m, b_o) < 1e-12);
    assert_eq!(asm.ground.half_gauge_m, a);
    let kg = gravity_hessian(&Chain::new(&m)).expect("hessian");
    assert!(rel(sys.k[(0, 0)] - kg[(0, 0)], 2.0 * k_o) < 1e-12);
    assert!(rel(sys.k[(1, 1)] - kg[(1, 1)], 2.0 * k_o * a * a) < 1e-12);
    assert!(rel(sys.f[(0, 0)], 2.0 * b_o) < 1e-12);
    assert!(rel(sys.f[(1, 1)], 2.0 * b_o * a * a) < 1e-12);
    // The two springs are symmetric about O: no θ0-θ1 coupling.
    assert_eq!(sys.k[(0, 1)], 0.0);
    assert_eq!(sys.f[(0, 1)], 0.0);
}

#[test]
fn gravity_hessian_matches_finite_differences() {
    let m = default_model(80.0);
    let chain = Chain::new(&m);
    let h = gravity_hessian(&chain).expect("hessian");
    let v = |q: [f64; 6]| chain.gravity_potential(&q).expect("potential");
    let step = 1e-3;
    let scale = h.amax();
    for j in 0..6 {
        for k in 0..6 {
            let at = |sj: f64, sk: f64| {
                let mut q = [0.0; 6];
                q[j] += sj * step;
                q[k] += sk * step;
                v(q)
            };
            let fd = (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0))
                / (4.0 * step * step);
            // Central differences are O(h²) = 1e-6 accurate relative to the largest entry.
            assert!(
                (fd - h[(j, k)]).abs() <= 1e-6 * scale,
                "H[{j}][{k}] = {} vs FD {fd}",
                h[(j, k)]
            );
        }
    }
    // The boom stands up in an inverted-pendulum pose: gravity softens θ1 and θ3.
    assert!(h[(1, 1)] < 0.0 && h[(3, 3)] < 0.0);
}

#[test]
fn transmission_functions_and_jacobians_match_finite_differences() {
    let m = default_model(80.0);
    let chain = Chain::new(&m);
    let (_, asm) = build(&m);
    let lin = linearize(&chain).expect("linearize");
    let step = 1e-5;
    for i in 0..3 {
        let joint = i + 3;
        let c = |s: f64| {
            let mut q = [0.0; 6];
            q[joint] = s;
            chain.cylinder_length(i, &q).expect("length")
        };
        let fd = (c(step) - c(-step)) / (2.0 * step);
        let ic = derived(&asm, &format!("i_c{joint}"));
        assert!(rel(ic, fd) < 1e-6, "i_c{joint} = {ic} vs FD {fd}");
    }
    // J_t of every mass point, which M is built from.
    for j in 0..6 {
        let at = |s: f64| {
            let mut q = [0.0; 6];
            q[j] = s;
            chain.masses(&q).expect("masses")
        };
        let (plus, minus) = (at(step), at(-step));
        for (n, pt) in lin.points.iter().enumerate() {
            let (jx, jz) = (&pt.dx_dq, &pt.dz_dq);
            let fx = (plus[n].1.x - minus[n].1.x) / (2.0 * step);
            let fz = (plus[n].1.z - minus[n].1.z) / (2.0 * step);
            assert!((fx - jx[j]).abs() < 1e-6 * (1.0 + fx.abs()), "dx{n}/dq{j}");
            assert!((fz - jz[j]).abs() < 1e-6 * (1.0 + fz.abs()), "dz{n}/dq{j}");
        }
    }
}

#[test]
fn cylinder_lengths_at_the_pose() {
    let (_, asm) = build(&default_model(80.0));
    // docs/model.md §9.2 check values, ±1 mm.
    for (name, want) in [("c3", 2.654), ("c4", 1.981), ("c5", 2.109)] {
        let got = derived(&asm, name);
        assert!((got - want).abs() <= 1e-3, "{name} = {got}, want {want}");
    }
}

#[test]
fn static_holding_pressures_are_near_10_mpa() {
    let (_, asm) = build(&default_model(80.0));
    let p = |name: &str| {
        asm.chambers
            .iter()
            .find(|c| c.name == name)
            .unwrap_or_else(|| panic!("chamber {name}"))
            .clone()
    };
    // docs/model.md §9.2: near 10 MPa, boom head side and stick rod side; far below relief.
    for name in ["boom head", "stick rod"] {
        let pa = p(name).static_pressure_pa;
        assert!((7e6..13e6).contains(&pa), "{name}: {pa} Pa");
    }
    assert_eq!(p("boom rod").static_pressure_pa, 0.0);
    assert_eq!(p("stick head").static_pressure_pa, 0.0);
    // Raising the boom (θ3 > 0) extends C3 (i_c3 > 0): the head chamber expands, pressure
    // falls; Δp/Δθ = −E A1 i_c / V1 (docs/model.md §6).
    let m = default_model(80.0);
    let cyl = &m.cylinders.boom;
    let v1 = cyl.head_area_m2() * (derived(&asm, "c3") - cyl.c_min_m) + cyl.dead_volume_head_m3;
    let want = -1.4e9 * cyl.head_area_m2() * derived(&asm, "i_c3") / v1;
    assert!(rel(p("boom head").dp_per_rad, want) < 1e-12);
    assert!(p("boom rod").dp_per_rad > 0.0);
}

#[test]
fn static_reactions_balance_the_weight() {
    let (_, asm) = build(&default_model(80.0));
    let s = &asm.statics;
    assert!(rel(s.near_track_n + s.far_track_n, 16_000.0 * 9.81) < 1e-12);
    // The manipulator side carries more; the far track still carries load at rest.
    assert!(s.near_track_n > s.far_track_n && s.far_track_n > 0.0);
    assert!(
        s.stability_ratio > 1.0,
        "stable at rest: {}",
        s.stability_ratio
    );
}

#[test]
fn working_range_matches_the_spec_sheet() {
    let wr = working_range(&default_model(80.0), 1.0).expect("range");
    // Cat 315C, 2.6 m stick (docs/model.md §9.1, §9.6): within 5 %.
    assert!(
        rel(wr.reach_at_ground_m, 8.74) < 0.05,
        "reach {}",
        wr.reach_at_ground_m
    );
    assert!(
        rel(wr.dig_depth_m, 6.055) < 0.05,
        "depth {}",
        wr.dig_depth_m
    );
    assert!(
        rel(wr.cutting_height_m, 8.91) < 0.05,
        "height {}",
        wr.cutting_height_m
    );
    // The joint ranges the strokes allow (docs/model.md §9.6: about −51.5…54.5° boom,
    // −114…2° stick): within 2°.
    let [boom, stick, _] = wr.joint_ranges_deg;
    assert!(
        (boom[0] + 51.5).abs() < 2.0 && (boom[1] - 54.5).abs() < 2.0,
        "{boom:?}"
    );
    assert!(
        (stick[0] + 114.0).abs() < 2.0 && (stick[1] - 2.0).abs() < 2.0,
        "{stick:?}"
    );
}

#[test]
fn lift_chart_matches_the_spec_sheet() {
    let m = default_model(80.0);
    let settings = LiftChartSettings::default();
    // Over-side, tipping-limited, 75 % rule, tipping line at the track edge 1.245 m.
    for (r, h, published) in [
        (4.5, 0.0, 3650.0),
        (6.0, 0.0, 2400.0),
        (7.5, 0.0, 1650.0),
        (4.5, 3.0, 4300.0),
        (6.0, 3.0, 2650.0),
        (6.0, 4.5, 2800.0),
    ] {
        let p = lift_chart_point(&m, r, h, &settings).expect("reachable");
        assert!(
            rel(p.rated_load_kg, published) < 0.05,
            "({r}, {h}): {} kg vs {published}",
            p.rated_load_kg
        );
    }
    // At the track centreline the chart comes out 27-32 % low (docs/model.md §9.6).
    let centre = LiftChartSettings {
        tipping_line_x_m: Some(0.995),
        ..LiftChartSettings::default()
    };
    let p = lift_chart_point(&m, 6.0, 0.0, &centre).expect("reachable");
    assert!(
        (0.65..0.75).contains(&(p.rated_load_kg / 2400.0)),
        "{}",
        p.rated_load_kg
    );
}

#[test]
fn oil_properties_at_80_and_90_c() {
    // docs/model.md §9.2: η = 0.0093 / 0.0071 Pa s (VG46, Walther), E_u = paper Table 1.
    for (t, eta, e) in [(80.0, 0.0093, 1.4e9), (90.0, 0.0071, 1.2e9)] {
        let oil = Oil::graded(OilGrade::Vg46, t)
            .resolve("/model/oil")
            .expect("oil");
        assert!(
            rel(oil.viscosity_pa_s, eta) < 0.02,
            "η({t}) = {}",
            oil.viscosity_pa_s
        );
        assert!(
            rel(oil.bulk_modulus_pa, e) < 0.005,
            "E_u({t}) = {}",
            oil.bulk_modulus_pa
        );
        let (_, asm) = build(&default_model(t));
        assert_eq!(asm.oil.bulk_modulus_pa, oil.bulk_modulus_pa);
        assert!(asm.oil.source.contains("Walther"));
    }
}

#[test]
fn temperature_outside_the_bulk_modulus_law_is_rejected() {
    let m = default_model(50.0);
    let v = violations(&m);
    assert!(
        has(&v, "/model/oil/temperature_c", "outside 60-100 °C"),
        "{v:?}"
    );
    // Giving E_u directly lifts the restriction: η still comes from the grade at 50 °C.
    let mut m = m;
    m.oil.bulk_modulus_pa = Some(1.6e9);
    let (_, asm) = build(&m);
    assert_eq!(asm.oil.bulk_modulus_pa, 1.6e9);
    assert!(asm.oil.viscosity_pa_s > 0.0093, "thicker than at 80 °C");
}

#[test]
fn boom_mode_frequency_and_damping() {
    let (sys, _) = build(&default_model(80.0));
    // K φ = ω² M φ through Cholesky of M; ζ = φᵀFφ/(2ω) for mass-normalized φ.
    let l = sys.m.clone().cholesky().expect("SPD").l();
    let li = l.clone().try_inverse().expect("invertible");
    let eig = (&li * &sys.k * li.transpose()).symmetric_eigen();
    let phis: DMatrix<f64> = li.transpose() * &eig.eigenvectors;
    // The boom mode: the one whose strain energy sits mostly in the boom cylinders' spring.
    let share = |c: usize| phis[(3, c)].powi(2) * sys.k[(3, 3)] / eig.eigenvalues[c];
    let j = (0..6)
        .max_by(|&a, &b| share(a).total_cmp(&share(b)))
        .expect("six modes");
    assert!(share(j) > 0.5, "a mode dominated by theta3 exists");
    let omega = eig.eigenvalues[j].sqrt();
    let phi = phis.column(j);
    let zeta = (phi.transpose() * &sys.f * phi)[(0, 0)] / (2.0 * omega);
    let hz = omega / (2.0 * std::f64::consts::PI);
    // What the model gives (M, K, F are pinned entrywise by tests/assembly_reference.rs);
    // the bands are the rounding of the quoted figures. J_y left out of M gives 2.77 Hz.
    assert!((hz - 2.6799).abs() <= 5e-4, "boom mode {hz} Hz");
    assert!((zeta - 0.04553).abs() <= 5e-5, "boom ζ = {zeta}");
}

#[test]
fn indefinite_stiffness_is_computed_and_flagged() {
    let mut m = default_model(80.0);
    // Almost no ground stiffness: gravity's inverted pendulum about O wins on θ1.
    m.support.reaction_modulus_n_per_m3 = None;
    m.support.k_o_n_per_m = Some(1e3);
    let (sys, asm) = build(&m);
    assert!(sys.k.clone().symmetric_eigenvalues().min() < 0.0);
    assert!(
        asm.notes.iter().any(|n| n.contains("indefinite")),
        "{:?}",
        asm.notes
    );
    let (_, asm) = build(&default_model(80.0));
    assert!(!asm.notes.iter().any(|n| n.contains("indefinite")));
}

#[test]
fn payload_adds_its_mass() {
    let mut m = default_model(80.0);
    m.payload = Some(Payload::LoadedBucket {
        mass_kg: 1540.0,
        t_m: [0.62, 0.12],
        j_y_kg_m2: 450.0,
        j_z_kg_m2: 450.0,
    });
    let (sys, asm) = build(&m);
    assert!(rel(asm.total_mass_kg, 17_000.0) < 1e-12);
    assert!(rel(sys.m[(0, 0)], 17_000.0) < 1e-12);
    m.payload = Some(Payload::PointMass {
        mass_kg: 500.0,
        at_m: [0.6, 0.2],
    });
    assert!(rel(build(&m).1.total_mass_kg, 16_500.0) < 1e-12);
}

#[test]
fn non_positive_mass_and_inertia_are_rejected() {
    let mut m = default_model(80.0);
    m.members[2].mass_kg = -3.0;
    m.members[3].j_y_kg_m2 = 0.0;
    let v = violations(&m);
    assert!(
        has(&v, "/model/members/2/mass_kg", "must be positive, got -3"),
        "{v:?}"
    );
    assert!(
        has(&v, "/model/members/3/j_y_kg_m2", "must be positive, got 0"),
        "{v:?}"
    );
}

#[test]
fn non_finite_numbers_are_rejected() {
    let mut m = default_model(80.0);
    m.members[1].t_m[0] = f64::NAN;
    m.cylinders.stick.bore_m = f64::INFINITY;
    let v = violations(&m);
    assert!(
        has(&v, "/model/members/1/t_m/0", "finite number, got NaN"),
        "{v:?}"
    );
    assert!(
        has(
            &v,
            "/model/cylinders/stick/bore_m",
            "finite number, got inf"
        ),
        "{v:?}"
    );
    // JSON cannot carry NaN; an out-of-range literal is a value error at its field.
    let text = examples::EXCAVATOR_16T_JSON.replacen("\"mass_kg\": 5200", "\"mass_kg\": 1e400", 1);
    match RunRequest::parse(text.as_bytes()) {
        Err(InputError::Schema(v)) => {
            assert_eq!(v[0].pointer, "/model/members/0/mass_kg", "{v:?}");
            assert!(v[0].detail.contains("number out of range"), "{v:?}");
        }
        other => panic!("expected a schema error, got {other:?}"),
    }
}

#[test]
fn cylinder_outside_its_stroke_at_the_pose_is_rejected() {
    let mut m = default_model(80.0);
    m.pose_deg.theta3 = 60.0; // the boom cylinder allows up to ≈ 54.5°
    let v = violations(&m);
    assert!(
        has(
            &v,
            "/model/pose_deg/theta3",
            "outside its stroke [1.62, 2.813] m"
        ),
        "{v:?}"
    );
}

#[test]
fn unreachable_linkage_is_rejected() {
    let mut m = default_model(80.0);
    if let Attachment::FourBar(fb) = &mut m.cylinders.bucket.attachment {
        fb.connecting_link_m = 0.03; // |GK| ≈ 0.64 m > 0.589 + 0.03
    }
    let v = violations(&m);
    assert!(
        has(&v, "/model/cylinders/bucket/attachment", "cannot close"),
        "{v:?}"
    );
}

#[test]
fn tipping_line_inside_the_gauge_is_rejected() {
    let mut m = default_model(80.0);
    m.support.tipping_line_x_m = Some(0.9);
    let v = violations(&m);
    assert!(
        has(&v, "/model/support/tipping_line_x_m", "inside the gauge"),
        "{v:?}"
    );
}

#[test]
fn payload_without_a_bucket_is_rejected() {
    let mut m = default_model(80.0);
    m.members[4].mass_kg = 0.0;
    m.payload = Some(Payload::PointMass {
        mass_kg: 1000.0,
        at_m: [0.6, 0.2],
    });
    let v = violations(&m);
    assert!(has(&v, "/model/payload", "needs a bucket"), "{v:?}");
}

#[test]
fn rod_not_thinner_than_bore_is_rejected() {
    let mut m = default_model(80.0);
    m.cylinders.boom.rod_m = 0.110;
    let v = violations(&m);
    assert!(
        has(&v, "/model/cylinders/boom/rod_m", "thinner than the bore"),
        "{v:?}"
    );
}

#[test]
fn unknown_fields_are_rejected_with_their_pointer() {
    let text = examples::EXCAVATOR_16T_JSON.replacen(
        "\"gauge_m\": 1.990",
        "\"gauge_m\": 1.990, \"gauge_mm\": 1990",
        1,
    );
    match RunRequest::parse(text.as_bytes()) {
        Err(InputError::Schema(v)) => {
            assert!(
                v.iter().any(|x| x.pointer == "/model/support/gauge_mm"
                    && x.detail.contains("unknown field")),
                "{v:?}"
            );
        }
        other => panic!("expected a schema error, got {other:?}"),
    }
}

#[test]
fn embedded_example_parses_and_is_fully_tagged() {
    let req = RunRequest::parse(examples::EXCAVATOR_16T_JSON.as_bytes()).expect("parses");
    let Model::Excavator(m) = &req.model else {
        panic!("excavator")
    };
    // The paper's case (Table 1), stated here and not read back from the file: 16 000 kg,
    // pose 35°, 0°, −120°, E_ro = 5.5e8 N/m³, E_po = 0.005 s, oil at 80 °C; the machine's
    // track gauge 1.99 m (Cat 315C); 10 s sampled every 5 ms.
    let total: f64 = m.members.iter().map(|x| x.mass_kg).sum();
    assert_eq!(total, 16_000.0);
    assert_eq!(
        (m.pose_deg.theta3, m.pose_deg.theta4, m.pose_deg.theta5),
        (35.0, 0.0, -120.0)
    );
    assert_eq!(m.support.reaction_modulus_n_per_m3, Some(5.5e8));
    assert_eq!(m.support.damping_modulus_s, Some(0.005));
    assert_eq!(m.support.gauge_m, 1.99);
    assert_eq!(m.oil.temperature_c, Some(80.0));
    assert_eq!(
        (req.sampling.t_end_s, req.sampling.interval_s),
        (10.0, 0.005)
    );
    // The names list what by_name serves, and nothing else is served.
    for n in examples::names() {
        let ex = examples::by_name(n).unwrap_or_else(|| panic!("{n}"));
        let Model::Excavator(x) = &ex.model else {
            panic!("{n}: excavator")
        };
        let t = if n.ends_with("90c") { 90.0 } else { 80.0 };
        assert_eq!(x.oil.temperature_c, Some(t), "{n}");
    }
    assert_eq!(examples::by_name("excavator-16t"), None);
    assert_eq!(
        req.initial.as_ref().map(|i| i.velocity.get("theta3")),
        Some(Some(&-2.0))
    );
    // Every number of the model is covered by a provenance entry (its pointer or a parent's).
    let doc = serde_json::to_value(m.as_ref()).expect("serializes");
    let mut leaves = Vec::new();
    fn walk(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
        match v {
            serde_json::Value::Object(o) => {
                for (k, x) in o.iter().filter(|(k, _)| k.as_str() != "provenance") {
                    walk(x, format!("{at}/{k}"), out);
                }
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(x, format!("{at}/{i}"), out);
                }
            }
            _ => out.push(at),
        }
    }
    walk(&doc, String::new(), &mut leaves);
    for leaf in &leaves {
        let covered = m
            .provenance
            .keys()
            .any(|k| leaf == k || leaf.starts_with(&format!("{k}/")));
        assert!(covered, "{leaf} has no provenance tag");
    }
    assert!(m.provenance["/cylinders/boom/clearance_m"].starts_with("[CAL]"));
}

#[test]
fn requests_at_80_and_90_c_differ_only_in_the_oil() {
    let (a, mut b) = (
        examples::default_request(80.0),
        examples::default_request(90.0),
    );
    assert_ne!(a, b);
    if let (Model::Excavator(x), Model::Excavator(y)) = (&a.model, &mut b.model) {
        assert_eq!(y.oil.temperature_c, Some(90.0));
        y.oil = x.oil.clone();
    }
    assert_eq!(a, b);
}

#[test]
fn alternative_inputs_give_the_same_physics() {
    let base = default_model(80.0);
    let (sys0, asm0) = build(&base);
    // Slew: motor displacement × gear ratio is the platform displacement (eq. 12).
    let mut m = base.clone();
    m.slew.displacement_m3_per_rad = None;
    m.slew.motor_displacement_m3_per_rad = Some(1.906e-4);
    m.slew.gear_ratio = Some(10.0);
    m.slew.damping_nms_per_rad = None;
    m.slew.damping_ratio = Some(0.1);
    let (sys, _) = build(&m);
    assert!(rel(sys.k[(2, 2)], sys0.k[(2, 2)]) < 1e-12);
    let b2 = 2.0 * 0.1 * (sys.k[(2, 2)] * sys.m[(2, 2)]).sqrt();
    assert!(rel(sys.f[(2, 2)], b2) < 1e-12);
    // Ground: k_o and b_o given directly reproduce eqs. 11 and 14.
    let mut m = base.clone();
    m.support.reaction_modulus_n_per_m3 = None;
    m.support.damping_modulus_s = None;
    m.support.k_o_n_per_m = Some(asm0.ground.k_o_n_per_m);
    m.support.b_o_ns_per_m = Some(asm0.ground.b_o_ns_per_m);
    assert_eq!(build(&m).0, sys0);
    // A soil preset: medium-dense sand, mid-range of 9.6-80 MN/m³ (Bowles).
    let mut m = base.clone();
    m.support.reaction_modulus_n_per_m3 = None;
    m.support.soil = Some(excavator_dyn::model::excavator::Soil::MediumDenseSand);
    assert!(rel(build(&m).1.ground.k_o_n_per_m, 44.8e6 * 1.58) < 1e-12);
    // Both tracks' footprint doubles the ground stiffness (docs/model.md §9.5.2).
    let mut m = base.clone();
    m.support.footprint = excavator_dyn::model::excavator::Footprint::BothTracks;
    assert!(
        rel(
            build(&m).1.ground.k_o_n_per_m,
            2.0 * asm0.ground.k_o_n_per_m
        ) < 1e-12
    );
    // A radial reading of eq. 16's gap gives about 8× the damping (docs/model.md §9.5.3).
    let mut m = base.clone();
    m.cylinders.boom.clearance_reading = excavator_dyn::model::excavator::ClearanceReading::Radial;
    let ratio = derived(&build(&m).1, "b_c3") / derived(&asm0, "b_c3");
    assert!((7.9..8.0).contains(&ratio), "radial/diametral = {ratio}");
    // Eq. 6's joint-rate form changes M but keeps it SPD and the total mass.
    let mut m = base;
    m.kinetic_energy = excavator_dyn::model::excavator::KineticEnergyForm::JointRate;
    let (sys, _) = build(&m);
    assert!(sys.m.clone().cholesky().is_some());
    assert!(rel(sys.m[(0, 0)], 16_000.0) < 1e-12);
    assert!((&sys.m - &sys0.m).amax() > 1.0, "the two forms differ");
}

#[test]
fn schema_is_generated_from_the_types() {
    let schema = serde_json::to_value(schemars::schema_for!(RunRequest)).expect("schema");
    let text = schema.to_string();
    for field in [
        "pose_deg",
        "clearance_reading",
        "provenance",
        "four_bar",
        "j_y_kg_m2",
    ] {
        assert!(text.contains(field), "schema lacks {field}");
    }
}

#[test]
fn provenance_notes_must_carry_a_tag() {
    let mut m = default_model(80.0);
    m.provenance
        .insert("/members/0/mass_kg".into(), "from a brochure".into());
    let v = violations(&m);
    assert!(
        has(
            &v,
            "/model/provenance/~1members~10~1mass_kg",
            "must start with one of [PUB]"
        ),
        "{v:?}"
    );
}

/// Found by fuzzing: every field finite and positive, the machine out of any physical scale
/// (M loses its definiteness to rounding). Refused at validation, not after the stream starts.
#[test]
fn machine_out_of_any_physical_scale_is_refused_before_running() {
    let cases = [
        (
            r#""t_m": [0.60, 0.25], "mass_kg": 540"#,
            r#""t_m": [0.60, 1e10], "mass_kg": 540"#,
        ),
        (
            r#""mass_kg": 810, "j_y_kg_m2": 650"#,
            r#""mass_kg": 810, "j_y_kg_m2": 6.5e46"#,
        ),
    ];
    for (from, to) in cases {
        assert!(examples::EXCAVATOR_16T_JSON.contains(from), "{from}");
        let text = examples::EXCAVATOR_16T_JSON.replacen(from, to, 1);
        let req = RunRequest::parse(text.as_bytes()).expect("the shape is valid");
        match excavator_dyn::pipeline::prepare(req, &Default::default()) {
            // Refused as a whole machine, or (beyond 1e12 in SI units) at the field itself.
            Err(InputError::Invalid(v)) => assert!(
                (v[0].pointer == "/model" && v[0].detail.contains("out of any physical scale"))
                    || (v[0].pointer.starts_with("/model/members/")
                        && v[0].detail.contains("plausible magnitude")),
                "{v:?}"
            ),
            other => panic!("{to}: expected a refusal, got {:?}", other.map(|_| ())),
        }
    }
}

/// docs/model.md §4: at the pose each cylinder must lie inside its stroke, on both sides, and
/// each chamber must hold oil (eq. 12 divides by its volume): a cylinder at its stroke end
/// with no dead volume there is refused at that dead volume.
#[test]
fn the_pose_is_checked_against_both_stroke_ends_and_the_chamber_volumes() {
    let base = default_model(80.0);
    let (_, asm) = build(&base);
    let c3 = derived(&asm, "c3");
    let mut m = base.clone();
    m.cylinders.boom.c_min_m = c3 + 0.01;
    let v = violations(&m);
    assert!(
        has(&v, "/model/pose_deg/theta3", "outside its stroke"),
        "{v:?}"
    );
    let mut m = base.clone();
    m.cylinders.boom.c_max_m = c3 - 0.01;
    let v = violations(&m);
    assert!(
        has(&v, "/model/pose_deg/theta3", "outside its stroke"),
        "{v:?}"
    );
    // At the stroke end exactly, with a dead volume: accepted; without: refused there.
    let mut m = base.clone();
    m.cylinders.boom.c_min_m = c3;
    build(&m);
    m.cylinders.boom.dead_volume_head_m3 = 0.0;
    let v = violations(&m);
    assert!(
        has(
            &v,
            "/model/cylinders/boom/dead_volume_head_m3",
            "holds no oil"
        ),
        "{v:?}"
    );
    let mut m = base.clone();
    m.cylinders.boom.c_max_m = c3;
    build(&m);
    m.cylinders.boom.dead_volume_rod_m3 = 0.0;
    let v = violations(&m);
    assert!(
        has(
            &v,
            "/model/cylinders/boom/dead_volume_rod_m3",
            "holds no oil"
        ),
        "{v:?}"
    );
}

/// A bucket of next to no mass and inertia leaves M with a condition number past 1e12 (fewer
/// than four significant digits for the integrator's Newton solves): refused at the model,
/// naming the condition number, though every input is within its own bounds.
#[test]
fn an_ill_conditioned_mass_matrix_is_refused_with_its_condition_number() {
    let mut m = default_model(80.0);
    m.members[4].mass_kg = 1e-9;
    m.members[4].j_y_kg_m2 = 1e-12;
    m.members[4].j_z_kg_m2 = Some(1e-12);
    let v = violations(&m);
    println!("{v:?}");
    assert!(has(&v, "/model", "its condition number"), "{v:?}");
}

/// The notes say what holds: at θ2 = 0 the planar machine's slew is decoupled from the
/// in-plane coordinates (every M, F, K entry between them is zero), and a cylinder outside
/// 5-95 % of its stroke is named with its fraction.
#[test]
fn notes_state_the_slew_decoupling_and_a_cylinder_near_its_stroke_end() {
    let base = default_model(80.0);
    let (sys, asm) = build(&base);
    let decoupled = (0..6).filter(|&j| j != 2).all(|j| {
        [&sys.m, &sys.f, &sys.k]
            .iter()
            .all(|x| x[(2, j)] == 0.0 && x[(j, 2)] == 0.0)
    });
    assert!(decoupled);
    assert!(
        asm.notes
            .iter()
            .any(|n| n.contains("theta2 (slew) is decoupled")),
        "{:?}",
        asm.notes
    );
    // The paper's pose has the stick cylinder almost retracted (1 % of its stroke), the
    // boom's well inside.
    let stroke_notes: Vec<&String> = asm
        .notes
        .iter()
        .filter(|n| n.contains("of its stroke"))
        .collect();
    assert_eq!(stroke_notes.len(), 1, "{stroke_notes:?}");
    assert!(
        stroke_notes[0].starts_with("the stick cylinder is at 1 % of its stroke"),
        "{stroke_notes:?}"
    );
    let c3 = derived(&asm, "c3");
    let mut m = base.clone();
    let stroke = m.cylinders.boom.c_max_m - m.cylinders.boom.c_min_m;
    m.cylinders.boom.c_min_m = c3 - 0.03 * stroke;
    m.cylinders.boom.c_max_m = m.cylinders.boom.c_min_m + stroke;
    let (_, asm) = build(&m);
    assert!(
        asm.notes
            .iter()
            .any(|n| n.contains("the boom cylinder is at 3 % of its stroke")),
        "{:?}",
        asm.notes
    );
}
