//! The linear model's options for the like-for-like comparison with the nonlinear one
//! (docs/model.md §10): the `winkler` ground law (seven coordinates, `x1` appended) and the
//! `complete` linearization (geometric stiffness of the preloaded cylinders, −W h in K11),
//! each against references computed here independently of the assembly: the closed forms of
//! the shoes, quadrature of the shoes' energy, finite differences of the nonlinear chain.

mod common;

use common::*;
use excavator_dyn::assembly::excavator::assemble;
use excavator_dyn::assembly::kinematics::{Chain, G};
use excavator_dyn::assembly::ExcavatorAssembly;
use excavator_dyn::events::{Event, SystemEvent};
use excavator_dyn::examples::default_request;
use excavator_dyn::model::excavator::{ExcavatorModel, GroundLaw, LinearizationForm};
use excavator_dyn::model::{DirectMethod, Model, RunRequest};
use excavator_dyn::system::LinearSystem;
use std::io::Write;
use std::process::{Command, Stdio};

const X: usize = 6;

fn model_of(req: &RunRequest) -> ExcavatorModel {
    match &req.model {
        Model::Excavator(m) => (**m).clone(),
        Model::Matrices(_) => panic!("the default is an excavator"),
    }
}

fn request(ground: GroundLaw, lin: LinearizationForm) -> RunRequest {
    let mut req = default_request(80.0);
    if let Model::Excavator(m) = &mut req.model {
        m.support.ground_law = ground;
        m.linearization = lin;
    }
    req
}

fn build(ground: GroundLaw, lin: LinearizationForm) -> (LinearSystem, ExcavatorAssembly) {
    let m = model_of(&request(ground, lin));
    assemble(&m, "/model").unwrap_or_else(|v| panic!("assembles: {v:?}"))
}

fn derived(asm: &ExcavatorAssembly, name: &str) -> f64 {
    asm.derived
        .iter()
        .find(|d| d.name == name)
        .map(|d| d.value)
        .unwrap_or_else(|| panic!("derived row {name} missing"))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn system_event(events: &[Event]) -> &SystemEvent {
    events
        .iter()
        .find_map(|e| match e {
            Event::System(s) => Some(s),
            _ => None,
        })
        .expect("system event")
}

/// The default machine's ground, from its input fields (k_o = E_ro L w per track).
struct Ground {
    k_o: f64,
    b_o: f64,
    a: f64,
    w: f64,
    h: f64,
}

fn ground(m: &ExcavatorModel) -> Ground {
    let s = &m.support;
    let k_o = s.reaction_modulus_n_per_m3.unwrap() * s.bearing_length_m.unwrap() * s.shoe_width_m;
    Ground {
        k_o,
        b_o: 2.0 * k_o * s.damping_modulus_s.unwrap(),
        a: s.gauge_m / 2.0,
        w: s.shoe_width_m,
        h: s.centre_height_m,
    }
}

#[test]
fn winkler_ground_stiffness_and_damping_are_the_shoes_closed_forms() {
    let m = model_of(&default_request(80.0));
    let g = ground(&m);
    let (two, _) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let (wk, asm) = build(GroundLaw::Winkler, LinearizationForm::Paper);
    assert_eq!(wk.coordinates.len(), 7);
    assert_eq!(wk.coordinates[X], "x1");
    assert_eq!(&wk.coordinates[..6], &two.coordinates[..]);
    let k_t = g.k_o; // the default tangential stiffness
    assert!(rel(derived(&asm, "k_t"), k_t) < 1e-15);
    // The ground's part of K and F, with every other entry unchanged.
    let mut dk = nalgebra::DMatrix::<f64>::zeros(7, 7);
    dk[(1, 1)] = 2.0 * g.k_o * g.w * g.w / 12.0 + 2.0 * k_t * g.h * g.h;
    dk[(1, X)] = 2.0 * k_t * g.h;
    dk[(X, 1)] = 2.0 * k_t * g.h;
    dk[(X, X)] = 2.0 * k_t;
    let mut df = nalgebra::DMatrix::<f64>::zeros(7, 7);
    df[(1, 1)] = 2.0 * g.b_o * g.w * g.w / 12.0;
    for r in 0..7 {
        for c in 0..7 {
            let (k2, f2) = if r < 6 && c < 6 {
                (two.k[(r, c)], two.f[(r, c)])
            } else {
                (0.0, 0.0)
            };
            let (ek, ef) = (k2 + dk[(r, c)], f2 + df[(r, c)]);
            assert!(
                (wk.k[(r, c)] - ek).abs() <= 1e-12 * ek.abs().max(1.0),
                "K[{r}][{c}] = {} vs {ek}",
                wk.k[(r, c)]
            );
            assert!(
                (wk.f[(r, c)] - ef).abs() <= 1e-12 * ef.abs().max(1.0),
                "F[{r}][{c}] = {} vs {ef}",
                wk.f[(r, c)]
            );
        }
    }
    // θ0 and θ1 keep the paper's diagonal: 2 k_o, 2 b_o, and K11 = 2 k_o (a² + w²/12) + 2 k_t h².
    let kg = excavator_dyn::assembly::excavator::gravity_hessian(&Chain::new(&m)).unwrap();
    assert!(rel(wk.k[(0, 0)] - kg[(0, 0)], 2.0 * g.k_o) < 1e-12);
    let k11 = 2.0 * g.k_o * (g.a * g.a + g.w * g.w / 12.0) + 2.0 * k_t * g.h * g.h;
    assert!(rel(wk.k[(1, 1)] - kg[(1, 1)], k11) < 1e-12);
    assert!(rel(wk.f[(1, 1)], 2.0 * g.b_o * (g.a * g.a + g.w * g.w / 12.0)) < 1e-12);

    // A given k_t replaces k_o in the tangential terms only.
    let mut mk = model_of(&request(GroundLaw::Winkler, LinearizationForm::Paper));
    mk.support.tangential_stiffness_n_per_m = Some(1.0e8);
    let (sk, _) = assemble(&mk, "/model").expect("assembles");
    assert!(rel(sk.k[(X, X)], 2.0e8) < 1e-15);
    assert!(rel(sk.k[(1, X)], 2.0e8 * g.h) < 1e-15);
    let k11 = 2.0 * g.k_o * (g.a * g.a + g.w * g.w / 12.0) + 2.0e8 * g.h * g.h;
    assert!(rel(sk.k[(1, 1)] - kg[(1, 1)], k11) < 1e-12);
}

/// The same entries from the shoes' elastic energy itself: ½ ∫ (k_o/w) δ(s)² ds across each
/// shoe (midpoint rule, δ = θ0 + s θ1 to first order) plus ½ k_t (x1 + h θ1)² per shoe,
/// differentiated twice by central differences. The w²/12 comes out of the integral.
#[test]
fn winkler_ground_stiffness_matches_quadrature_of_the_shoe_energy() {
    let m = model_of(&default_request(80.0));
    let g = ground(&m);
    let k_t = 3.0e8;
    let energy = |q: [f64; 3]| {
        let (z, th, x) = (q[0], q[1], q[2]);
        let cells = 2000;
        let ds = g.w / cells as f64;
        let mut v = 0.0;
        for c in [g.a, -g.a] {
            for i in 0..cells {
                let s = c - g.w / 2.0 + (i as f64 + 0.5) * ds;
                let d = z + s * th;
                v += 0.5 * g.k_o / g.w * d * d * ds;
            }
            let u = x + g.h * th;
            v += 0.5 * k_t * u * u;
        }
        v
    };
    let step = [1e-4, 1e-4, 1e-4];
    let hess = |i: usize, j: usize| {
        let at = |si: f64, sj: f64| {
            let mut q = [0.0; 3];
            q[i] += si * step[i];
            q[j] += sj * step[j];
            energy(q)
        };
        (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0)) / (4.0 * step[i] * step[j])
    };
    let mut mk = m.clone();
    mk.support.ground_law = GroundLaw::Winkler;
    mk.support.tangential_stiffness_n_per_m = Some(k_t);
    let (sys, _) = assemble(&mk, "/model").expect("assembles");
    let kg = excavator_dyn::assembly::excavator::gravity_hessian(&Chain::new(&m)).unwrap();
    let idx = [0, 1, X];
    for (i, &r) in idx.iter().enumerate() {
        for (j, &c) in idx.iter().enumerate() {
            let grav = if r < 6 && c < 6 { kg[(r, c)] } else { 0.0 };
            let k = sys.k[(r, c)] - grav;
            let q = hess(i, j);
            // Midpoint quadrature of a quadratic: exact up to (ds)²/12 per cell, 1e-7 here.
            assert!(
                (k - q).abs() <= 1e-6 * k.abs().max(q.abs()).max(1.0),
                "K_ground[{r}][{c}] = {k:.6e} vs quadrature {q:.6e}"
            );
        }
    }
}

#[test]
fn winkler_mass_matrix_gains_the_x1_row_from_the_chain() {
    let m = model_of(&default_request(80.0));
    let (two, _) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let (wk, asm) = build(GroundLaw::Winkler, LinearizationForm::Paper);
    for r in 0..6 {
        for c in 0..6 {
            assert_eq!(wk.m[(r, c)], two.m[(r, c)], "M[{r}][{c}] unchanged");
        }
    }
    // Every mass point moves by (1, 0) with x1: M_xx = Σ m, the machine's 16 000 kg.
    assert!(rel(wk.m[(X, X)], 16_000.0) < 1e-12);
    assert!(rel(wk.m[(X, X)], asm.total_mass_kg) < 1e-12);
    // M_xj = Σ m ∂x/∂q_j by central differences of the nonlinear chain's positions.
    let chain = Chain::new(&m);
    let sum_mx = |q: [f64; 6]| -> f64 {
        chain
            .masses(&q)
            .expect("masses")
            .iter()
            .map(|(mass, p)| mass * p.x)
            .sum()
    };
    let step = 1e-6;
    let scale = wk.m[(X, X)];
    for j in 0..6 {
        let mut qp = [0.0; 6];
        let mut qm = [0.0; 6];
        qp[j] = step;
        qm[j] = -step;
        let fd = (sum_mx(qp) - sum_mx(qm)) / (2.0 * step);
        assert!(
            (wk.m[(X, j)] - fd).abs() <= 1e-6 * scale,
            "M[x1][{j}] = {} vs FD {fd}",
            wk.m[(X, j)]
        );
        assert_eq!(wk.m[(X, j)], wk.m[(j, X)], "symmetric");
    }
    // θ0 lifts, θ2 slews: neither moves a mass horizontally in the plane.
    assert_eq!(wk.m[(X, 0)], 0.0);
    assert_eq!(wk.m[(X, 2)], 0.0);
    // Rotating about O moves each point by (−z, x) θ1: M_x,θ1 = −Σ m z.
    let rest = chain.masses(&[0.0; 6]).expect("masses");
    let first_moment_z: f64 = rest.iter().map(|(mass, p)| mass * p.z).sum();
    assert!(rel(wk.m[(X, 1)], -first_moment_z) < 1e-12);
    assert!(wk.m.clone().cholesky().is_some(), "M stays SPD");
    // The slew block stays decoupled.
    assert!(wk.blocks().contains(&vec![2]));
}

/// Static force per cylinder and ∂²c/∂θ² both by finite differences of the nonlinear chain.
#[test]
fn geometric_stiffness_matches_finite_differences_of_the_cylinder_length() {
    let m = model_of(&default_request(80.0));
    let chain = Chain::new(&m);
    let (_, asm) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let counts = [
        m.cylinders.boom.count,
        m.cylinders.stick.count,
        m.cylinders.bucket.count,
    ];
    for (i, count) in counts.iter().enumerate() {
        let j = i + 3;
        let at = |s: f64| {
            let mut q = [0.0; 6];
            q[j] = s;
            q
        };
        let d = 1e-4;
        let c = |s: f64| chain.cylinder_length(i, &at(s)).expect("length");
        let v = |s: f64| chain.gravity_potential(&at(s)).expect("potential");
        let dc = (c(d) - c(-d)) / (2.0 * d);
        let ddc = (c(d) - 2.0 * c(0.0) + c(-d)) / (d * d);
        let dv = (v(d) - v(-d)) / (2.0 * d);
        // n F dc/dθ = dV_g/dθ (virtual work): F > 0 pushes.
        let n_force = dv / dc;
        let expected = -n_force * ddc;
        let got = derived(&asm, &format!("K_geo_{j}{j}"));
        // Central second differences at d = 1e-4 are good to ~1e-6 relative here.
        assert!(
            (got - expected).abs() <= 1e-4 * expected.abs(),
            "K_geo_{j}{j} = {got:.6e} vs FD {expected:.6e} (n = {count})"
        );
    }
}

#[test]
fn complete_linearization_adds_the_geometric_stiffness_and_minus_w_h() {
    let m = model_of(&default_request(80.0));
    for ground_law in [GroundLaw::TwoSprings, GroundLaw::Winkler] {
        let (paper, asm) = build(ground_law, LinearizationForm::Paper);
        let (complete, asm_c) = build(ground_law, LinearizationForm::Complete);
        assert_eq!(paper.m, complete.m);
        assert_eq!(paper.f, complete.f);
        let w_h = G * 16_000.0 * m.support.centre_height_m; // 78 480 N·m/rad
        assert!(rel(derived(&asm, "K_offset_11"), -w_h) < 1e-12);
        assert!(rel(complete.k[(1, 1)] - paper.k[(1, 1)], -w_h) < 1e-9);
        for j in 3..6 {
            let geo = derived(&asm, &format!("K_geo_{j}{j}"));
            assert_eq!(geo, derived(&asm_c, &format!("K_geo_{j}{j}")));
            let dk = complete.k[(j, j)] - paper.k[(j, j)];
            assert!(rel(dk, geo) < 1e-9, "ΔK{j}{j} = {dk} vs K_geo {geo}");
        }
        // Nothing else moves beyond round-off of the exact Hessians (rigid motions of a
        // cylinder's two pins do not change its length).
        let scale = paper.k.amax();
        for r in 0..paper.dofs() {
            for c in 0..paper.dofs() {
                if r == c && (r == 1 || (3..6).contains(&r)) {
                    continue;
                }
                assert!(
                    (complete.k[(r, c)] - paper.k[(r, c)]).abs() <= 1e-12 * scale,
                    "{ground_law:?}: K[{r}][{c}] changed"
                );
            }
        }
        // Either way, the system event's notes say whether the terms are in K.
        let said = |a: &ExcavatorAssembly| {
            a.notes
                .iter()
                .find(|n| n.contains("K_geo_33"))
                .cloned()
                .expect("a note on the omitted terms")
        };
        assert!(said(&asm).contains("not included"));
        assert!(said(&asm_c).contains("included (linearization \"complete\")"));
    }
    // docs/model.md §10 says: about +0.3 % of K33 and +0.5 % of K44 on the default machine.
    let (paper, asm) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let r33 = derived(&asm, "K_geo_33") / paper.k[(3, 3)];
    let r44 = derived(&asm, "K_geo_44") / paper.k[(4, 4)];
    assert!((0.0025..0.0035).contains(&r33), "K_geo_33 / K33 = {r33}");
    assert!((0.0040..0.0060).contains(&r44), "K_geo_44 / K44 = {r44}");
}

#[test]
fn seven_coordinate_run_agrees_with_the_direct_method() {
    let mut req = request(GroundLaw::Winkler, LinearizationForm::Complete);
    req.direct.method = DirectMethod::Bdf;
    req.direct.rtol = 1e-8;
    req.direct.atol = 1e-10;
    let (events, _) = run_request(req);
    let sys = system_event(&events);
    assert_eq!(sys.coordinates.last().map(String::as_str), Some("x1"));
    assert_eq!(sys.units[X], "m");
    assert_eq!(sys.blocks.len(), 2, "{:?}", sys.blocks);
    let s = summary(&events);
    let d = s.crosscheck.as_ref().expect("direct ran").max_rel_diff;
    assert!(d <= 1e-5, "winkler + complete, bdf rtol 1e-8: {d}");
    let x1 = &s.coordinates["x1"];
    assert!(x1.peak > 0.0 && x1.crosscheck_rel_diff.unwrap() <= 1e-5);
    let st = s.stability.as_ref().expect("excavator");
    assert!(
        st.lift_off,
        "the paper's disturbance lifts the far track here too"
    );
    for e in &events {
        if let Event::Sample(x) = e {
            assert_eq!(x.exact.len(), 7);
            assert_eq!(x.direct.as_ref().map(Vec::len), Some(7));
        }
    }
}

#[test]
fn x1_takes_initial_conditions_only_under_the_winkler_ground() {
    let mut json: serde_json::Value =
        serde_json::to_value(request(GroundLaw::Winkler, LinearizationForm::Paper)).unwrap();
    json["initial"]["displacement"]["x1"] = 1e-4.into();
    json["direct"]["method"] = "none".into();
    json["sampling"]["t_end_s"] = 0.5.into();
    let (events, _) = run_json(&json.to_string());
    let s = summary(&events);
    assert!(s.coordinates["x1"].peak >= 1e-4 * (1.0 - 1e-12));
    json["model"]["support"]["ground_law"] = "two_springs".into();
    let v = violations(&json.to_string());
    assert!(
        v.iter().any(|(p, _)| p == "/initial/displacement/x1"),
        "{v:?}"
    );
}

#[test]
fn tangential_stiffness_must_be_positive() {
    let mut json: serde_json::Value =
        serde_json::to_value(request(GroundLaw::Winkler, LinearizationForm::Paper)).unwrap();
    json["model"]["support"]["tangential_stiffness_n_per_m"] = (-1.0).into();
    let v = violations(&json.to_string());
    assert!(
        v.iter()
            .any(|(p, d)| p == "/model/support/tangential_stiffness_n_per_m"
                && d.contains("positive")),
        "{v:?}"
    );
    json["model"]["support"]["ground_law"] = "springs".into();
    let v = violations(&json.to_string());
    assert!(
        v.iter().any(|(p, _)| p.starts_with("/model/support")),
        "{v:?}"
    );
}

#[test]
fn defaults_are_the_paper_model_and_serialize_as_before() {
    let req = default_request(80.0);
    let m = model_of(&req);
    assert_eq!(m.support.ground_law, GroundLaw::TwoSprings);
    assert_eq!(m.linearization, LinearizationForm::Paper);
    let doc = serde_json::to_value(&req).unwrap();
    assert!(doc["model"]["support"].get("ground_law").is_none());
    assert!(doc["model"].get("linearization").is_none());
    let (sys, _) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    assert_eq!(sys.coordinates.len(), 6);
}

/// The real CLI streams seven coordinates, each sample seven values.
#[test]
fn cli_runs_the_winkler_model() {
    let mut json: serde_json::Value =
        serde_json::to_value(request(GroundLaw::Winkler, LinearizationForm::Complete)).unwrap();
    json["sampling"]["t_end_s"] = 0.2.into();
    let mut child = Command::new(env!("CARGO_BIN_EXE_excavator-dyn"))
        .args(["run", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(json.to_string().as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("JSON"))
        .collect();
    assert_eq!(lines[0]["coordinates"].as_array().unwrap().len(), 7);
    assert_eq!(lines[1]["units"][X], "m");
    let samples: Vec<_> = lines.iter().filter(|l| l["event"] == "sample").collect();
    assert_eq!(samples.len(), 41);
    assert!(samples
        .iter()
        .all(|s| s["exact"].as_array().unwrap().len() == 7));
    let summary = lines.last().unwrap();
    assert_eq!(summary["event"], "summary");
    assert!(summary["coordinates"]["x1"]["peak"].as_f64().unwrap() > 0.0);
}

// ------------------------------------------------------------ where the linear model holds

fn stability(events: &[Event]) -> &excavator_dyn::events::StabilitySummary {
    summary(events).stability.as_ref().expect("excavator")
}

fn linear_run(boom_rate: f64, t_end_s: f64, interval_s: f64) -> Vec<Event> {
    let mut req = default_request(80.0);
    req.direct.method = DirectMethod::None;
    req.sampling.t_end_s = t_end_s;
    req.sampling.interval_s = interval_s;
    let ic = req.initial.get_or_insert_with(Default::default);
    ic.velocity.insert("theta3".into(), boom_rate);
    run_request(req).0
}

/// The nonlinear model's rest pressures, written out here: of each cylinder's chambers the
/// unloaded one at p_b, the loaded one at p_static + p_b A_other / A (docs/model.md §10).
fn reference_rest_pressures(m: &ExcavatorModel, asm: &ExcavatorAssembly, pb: f64) -> Vec<f64> {
    let mut out = Vec::new();
    for (i, (_, cyl)) in m.cylinders.iter().into_iter().enumerate() {
        let (a1, a2) = (cyl.head_area_m2(), cyl.rod_area_m2());
        let (head, rod) = (&asm.chambers[2 * i], &asm.chambers[2 * i + 1]);
        assert!(head.name.ends_with("head") && rod.name.ends_with("rod"));
        if rod.static_pressure_pa > 0.0 {
            out.extend([pb, rod.static_pressure_pa + pb * a1 / a2]);
        } else {
            out.extend([head.static_pressure_pa + pb * a2 / a1, pb]);
        }
    }
    out
}

/// The default run, sampled finely over its first 10 ms, against the first instant found
/// here from the streamed samples themselves.
#[test]
fn linear_valid_until_is_the_first_sample_out_of_range() {
    let m = model_of(&default_request(80.0));
    let (_, asm) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let rest = reference_rest_pressures(&m, &asm, 0.5e6);
    let events = linear_run(-2.0, 0.01, 1e-5);
    let mut first: Option<(f64, Vec<String>)> = None;
    for e in &events {
        let Event::Sample(s) = e else { continue };
        let mut out = Vec::new();
        if s.far_track_n.expect("excavator") <= 0.0 {
            out.push("lift_off: far track".to_string());
        }
        for (j, ch) in asm.chambers.iter().enumerate() {
            let p = rest[j] + ch.dp_per_rad * s.exact[ch.coordinate];
            if p <= 0.0 {
                out.push(format!("cavitation: {}", ch.name));
            } else if p >= 34.3e6 {
                out.push(format!("relief: {}", ch.name));
            }
        }
        if !out.is_empty() {
            first = Some((s.t, out));
            break;
        }
    }
    let (t, what) = first.expect("the paper's disturbance leaves the linear range");
    let st = stability(&events);
    assert_eq!(st.linear_valid_until_s, Some(t));
    assert_eq!(
        st.linear_valid_reason.as_deref(),
        Some(what.join("; ").as_str())
    );
    // The boom rod chamber (no load at rest, 0.5 MPa) cavitates within 0.1 ms; the far track
    // lifts at about 1.5 ms.
    assert!(t < 2e-4, "{t}");
    assert_eq!(what, ["cavitation: boom rod"]);
    assert!(st.linear_valid_note.contains("\"nonlinear\": {}"));

    // At the default sampling (5 ms) it is the first sample after the start, with every
    // limit already passed there.
    let events = linear_run(-2.0, 10.0, 0.005);
    let st = stability(&events);
    assert_eq!(st.linear_valid_until_s, Some(0.005));
    let reason = st.linear_valid_reason.as_deref().unwrap();
    assert!(reason.contains("lift_off") && reason.contains("cavitation: boom rod"));
}

#[test]
fn linear_valid_until_is_null_for_a_tiny_disturbance() {
    let st = stability(&linear_run(-2e-4, 10.0, 0.005)).clone();
    assert_eq!(st.linear_valid_until_s, None);
    assert_eq!(st.linear_valid_reason, None);
    assert!(st.linear_valid_note.contains("stays in its range"));
    assert!(!st.lift_off);
}

/// The response is linear in the disturbance, so the scale at which the first limit is
/// reached follows from one run's extremes: 3 % below it the run stays in range, 3 % above
/// it does not, and the reason names the chamber (or the track) that sets the limit.
#[test]
fn linear_range_threshold_follows_from_linearity() {
    let m = model_of(&default_request(80.0));
    let (_, asm) = build(GroundLaw::TwoSprings, LinearizationForm::Paper);
    let rest = reference_rest_pressures(&m, &asm, 0.5e6);
    let events = linear_run(-2.0, 10.0, 0.005);
    let s = summary(&events);
    let st = s.stability.as_ref().unwrap();
    let mut limits = vec![(
        st.lift_off_scale.unwrap(),
        "lift_off: far track".to_string(),
    )];
    for (j, p) in s.pressures.iter().enumerate() {
        let (lo, hi) = (p.min_pa - p.static_pa, p.max_pa - p.static_pa);
        if lo < 0.0 {
            limits.push((rest[j] / -lo, format!("cavitation: {}", p.name)));
        }
        if hi > 0.0 {
            limits.push(((34.3e6 - rest[j]) / hi, format!("relief: {}", p.name)));
        }
    }
    let (scale, why) = limits
        .iter()
        .cloned()
        .fold((f64::INFINITY, String::new()), |a, b| {
            if b.0 < a.0 {
                b
            } else {
                a
            }
        });
    assert_eq!(why, "cavitation: boom rod");
    let below = stability(&linear_run(-2.0 * scale * 0.97, 10.0, 0.005)).clone();
    assert_eq!(
        below.linear_valid_until_s, None,
        "{:?}",
        below.linear_valid_reason
    );
    let above = stability(&linear_run(-2.0 * scale * 1.03, 10.0, 0.005)).clone();
    assert!(above.linear_valid_until_s.is_some());
    assert_eq!(above.linear_valid_reason.as_deref(), Some(why.as_str()));
}

/// A given relief setting is the one checked: the boom head rests at 10.05 MPa (9.78 MPa
/// static plus the base pressure's share); with its relief at 10.1 MPa a disturbance of
/// 0.12 % of the paper's (+0.08 MPa in the head, −0.35 MPa in the rod) opens it before
/// anything cavitates or lifts.
#[test]
fn a_lower_relief_setting_is_reached_first() {
    let mut req = default_request(80.0);
    req.direct.method = DirectMethod::None;
    let ic = req.initial.get_or_insert_with(Default::default);
    ic.velocity.insert("theta3".into(), -2.0 * 1.2e-3);
    if let Model::Excavator(m) = &mut req.model {
        m.cylinders.boom.relief_pa = Some(10.1e6);
    }
    let st = stability(&run_request(req.clone()).0).clone();
    assert_eq!(
        st.linear_valid_reason.as_deref(),
        Some("relief: boom head"),
        "{st:?}"
    );
    assert!(st.linear_valid_until_s.unwrap() > 0.0);
    // The default setting is not reached by the same disturbance.
    if let Model::Excavator(m) = &mut req.model {
        m.cylinders.boom.relief_pa = None;
    }
    let st = stability(&run_request(req).0).clone();
    assert_eq!(st.linear_valid_until_s, None, "{st:?}");
}

fn unstable_request() -> RunRequest {
    let mut req = default_request(80.0);
    req.direct.method = DirectMethod::None;
    req.sampling.t_end_s = 1.0;
    // A heavy load at the bucket, 9 m out: the overturning moment beats the stabilizing one.
    if let Model::Excavator(m) = &mut req.model {
        m.payload = Some(excavator_dyn::model::excavator::Payload::PointMass {
            mass_kg: 6000.0,
            at_m: [0.5, 0.0],
        });
    }
    req
}

#[test]
fn statically_unstable_machine_is_accepted_and_flagged() {
    let req = unstable_request();
    let (_, asm) = assemble(&model_of(&req), "/model").expect("accepted by validation");
    let st = &asm.statics;
    // The stability ratio from its definition, about the tipping line.
    assert!(st.stability_ratio < 1.0, "ratio {}", st.stability_ratio);
    assert!(st.far_track_n < 0.0);
    let (events, _) = run_request(req.clone());
    let flags = stability(&events);
    assert!(flags.statically_unstable);
    assert!(system_event(&events)
        .notes
        .iter()
        .any(|n| n.contains("statically unstable")));
    // The default machine is not flagged.
    let st = stability(&linear_run(-2.0, 0.1, 0.005)).clone();
    assert!(!st.statically_unstable && st.static_stability_ratio > 1.0);
    // The CLI's validation accepts it too.
    let json = serde_json::to_string(&req).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_excavator-dyn"))
        .args(["validate", "-"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(json.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The real service: a `winkler` + `complete` run streams seven coordinates and the range
/// check; a negative tangential stiffness is a 422 naming its pointer.
#[tokio::test]
async fn service_runs_the_winkler_model_and_reports_the_range() {
    use excavator_dyn::service::{self, Config};
    let config = Config {
        addr: "127.0.0.1:0".into(),
        ..Config::default()
    };
    let (addr, _handle) = service::spawn(config).await.expect("the server starts");
    let url = format!("http://{addr}/v1/runs");
    let mut json =
        serde_json::to_value(request(GroundLaw::Winkler, LinearizationForm::Complete)).unwrap();
    json["sampling"]["t_end_s"] = 0.5.into();
    let client = reqwest::Client::new();
    let post = |body: String| {
        client
            .post(&url)
            .header("content-type", "application/json")
            .body(body)
            .send()
    };
    let r = post(json.to_string()).await.expect("sent");
    assert_eq!(r.status().as_u16(), 200);
    let text = r.text().await.unwrap();
    let events: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(events[1]["coordinates"][X], "x1");
    let st = &events.last().unwrap()["stability"];
    assert_eq!(st["linear_valid_until_s"], 0.005);
    assert!(st["linear_valid_reason"]
        .as_str()
        .unwrap()
        .contains("cavitation: boom rod"));
    assert_eq!(st["statically_unstable"], false);
    json["model"]["support"]["tangential_stiffness_n_per_m"] = (-5.0).into();
    let r = post(json.to_string()).await.expect("sent");
    assert_eq!(r.status().as_u16(), 422);
    let p: serde_json::Value = r.json().await.unwrap();
    assert!(
        p.to_string()
            .contains("/model/support/tangential_stiffness_n_per_m"),
        "{p}"
    );
}
