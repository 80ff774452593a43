//! The nonlinear model (docs/model.md §10) against the limits it must reproduce: its own
//! linearization at small disturbances, energy conservation through lift-off and
//! touch-down, Housner's rigid-block overturning rate, static tipping, the linear closed
//! form of the lift-off scale; the paper's own case; hostile inputs.

use excavator_dyn::assembly::nonlinear::{NonlinearModel, NQ};
use excavator_dyn::assembly::{self, kinematics::G};
use excavator_dyn::critical::{self, CriticalStreamEvent};
use excavator_dyn::events::{Event, NonlinearSummary, SummaryEvent};
use excavator_dyn::model::excavator::{GroundLaw, LinearizationForm, Payload};
use excavator_dyn::model::{Limits, Model, NonlinearSettings, RunRequest};
use excavator_dyn::pipeline::{self, Control, Outcome};
use excavator_dyn::solutions::nonlinear::{integrate_until, Tolerances};
use std::ops::ControlFlow;

fn paper(temperature_c: f64) -> RunRequest {
    excavator_dyn::examples::default_request(temperature_c)
}

fn excavator(req: &mut RunRequest) -> &mut excavator_dyn::model::ExcavatorModel {
    match &mut req.model {
        Model::Excavator(m) => m,
        Model::Matrices(_) => unreachable!(),
    }
}

/// Scale the paper's disturbance (θ̇3 = −2 rad/s).
fn with_boom_rate(mut req: RunRequest, rate: f64) -> RunRequest {
    let mut ic = excavator_dyn::model::InitialConditions::default();
    ic.velocity.insert("theta3".into(), rate);
    req.initial = Some(ic);
    req
}

fn run(req: RunRequest) -> (Vec<Event>, SummaryEvent) {
    let prepared = pipeline::prepare(req, &Limits::default()).expect("valid request");
    let (events, outcome) = pipeline::collect(&prepared, &Control::unlimited());
    assert!(
        matches!(outcome, Outcome::Completed { .. }),
        "run did not complete: {outcome:?}"
    );
    let summary = match events.last() {
        Some(Event::Summary(s)) => (**s).clone(),
        other => panic!("last event {other:?}"),
    };
    (events, summary)
}

fn nonlinear(s: &SummaryEvent) -> &NonlinearSummary {
    s.nonlinear.as_ref().expect("nonlinear summary")
}

/// The like-for-like linear model: Winkler ground, complete linearization.
fn like_for_like(mut req: RunRequest) -> RunRequest {
    let m = excavator(&mut req);
    m.support.ground_law = GroundLaw::Winkler;
    m.linearization = LinearizationForm::Complete;
    req
}

/// Max over samples and in-plane coordinates of |q_nl − q_lin| / max |q_lin|, computed here
/// from the streamed samples (not the summary's own figure).
fn streamed_rel_diff(events: &[Event]) -> f64 {
    let mut diff: Vec<f64> = Vec::new();
    let mut scale: Vec<f64> = Vec::new();
    let mut names: Vec<String> = Vec::new();
    for e in events {
        match e {
            Event::Run(r) => {
                names = r.coordinates.clone();
                diff = vec![0.0; names.len()];
                scale = vec![0.0; names.len()];
            }
            Event::Sample(s) => {
                let nl = s
                    .nonlinear
                    .as_ref()
                    .expect("every sample has the nonlinear model");
                for i in 0..names.len() {
                    diff[i] = diff[i].max((nl.q[i] - s.exact[i]).abs());
                    scale[i] = scale[i].max(s.exact[i].abs());
                }
            }
            _ => {}
        }
    }
    (0..names.len())
        .filter(|&i| names[i] != "theta2" && scale[i] > 0.0)
        .map(|i| diff[i] / scale[i])
        .fold(0.0, f64::max)
}

#[test]
fn small_disturbances_tend_to_the_complete_linearization() {
    // MODEL limit 1: relief and the cavitation floor off, the nonlinear solution tends to the
    // linear model with the same (Winkler) ground and the complete linearization, and the
    // difference falls in proportion to the disturbance (it is the quadratic remainder).
    let settings = NonlinearSettings {
        relief: false,
        cavitation: false,
        rtol: 1e-9,
        atol: 1e-14,
        ..NonlinearSettings::default()
    };
    let mut diffs = Vec::new();
    for scale in [0.01, 0.005] {
        let mut req = like_for_like(with_boom_rate(paper(80.0), -2.0 * scale));
        req.nonlinear = Some(settings.clone());
        req.sampling.t_end_s = 3.0;
        let (events, summary) = run(req);
        let streamed = streamed_rel_diff(&events);
        let reported = nonlinear(&summary).vs_linear.max_rel_diff;
        assert!(
            (streamed - reported).abs() <= 1e-9 + 1e-6 * reported,
            "summary vs_linear {reported} against the streamed samples' {streamed}"
        );
        assert!(
            streamed <= 1e-2,
            "scale {scale}: relative difference {streamed}"
        );
        assert!(!nonlinear(&summary).lift_off, "no lift-off at this scale");
        diffs.push(streamed);
    }
    let ratio = diffs[0] / diffs[1];
    println!("relative differences {diffs:?}, ratio {ratio}");
    assert!(
        (ratio - 2.0).abs() <= 0.4,
        "halving the disturbance should halve the relative difference: {diffs:?} (ratio {ratio})"
    );
}

/// Energy T + V over a run of the library model (every dissipative law off).
fn energy_drift(scale: f64) -> (f64, f64, usize, usize) {
    let req = paper(80.0);
    let asm = assembly::assemble(&req.model, &Limits::default()).unwrap();
    let Model::Excavator(m) = &req.model else {
        unreachable!()
    };
    let settings = NonlinearSettings {
        dampers: false,
        relief: false,
        friction_coefficient: 0.0,
        ..NonlinearSettings::default()
    };
    let nl = NonlinearModel::new(m, asm.excavator.as_ref().unwrap(), &settings, "/model").unwrap();
    let mut v0 = [0.0; NQ];
    v0[3] = -2.0 * scale;
    let y0 = nl.initial_state(&[0.0; NQ], &v0);
    let e0 = {
        let o = nl.observe(&y0).unwrap();
        o.kinetic_j + o.potential_j
    };
    let (mut worst, mut lifts, mut landings, mut lifted) = (0.0f64, 0, 0, false);
    let tol = Tolerances {
        rtol: 1e-11,
        atol: 1e-15,
    };
    integrate_until(&nl, &y0, tol, 10.0, 5_000_000, &mut |_t, y| {
        let o = nl.observe(y).unwrap();
        worst = worst.max((o.kinetic_j + o.potential_j - e0).abs());
        if o.far_lifted() != lifted {
            if o.far_lifted() {
                lifts += 1;
            } else {
                landings += 1;
            }
            lifted = o.far_lifted();
        }
        false
    })
    .unwrap();
    (worst / e0, e0, lifts, landings)
}

#[test]
fn energy_is_conserved_through_lift_off_and_touch_down() {
    // MODEL limit 2: with every damper, relief and friction off, T + V is conserved. The
    // disturbance lifts the far track and lets it land again without tipping.
    let (drift, e0, lifts, landings) = energy_drift(0.12);
    println!("energy {e0} J, relative drift {drift:e}, {lifts} lift-offs, {landings} landings");
    assert!(
        lifts >= 1 && landings >= 1,
        "{lifts} lift-offs, {landings} landings"
    );
    assert!(drift <= 1e-6, "relative drift of T + V: {drift:e}");
}

/// The rigid-block limit: joints locked, ground 1000 × stiffer, no damping; the machine set
/// rocking about the near track's outer edge at rate ω.
fn rigid_block(omega: f64) -> (bool, f64) {
    let mut req = paper(80.0);
    let m = excavator(&mut req);
    let e = m.support.reaction_modulus_n_per_m3.unwrap();
    m.support.reaction_modulus_n_per_m3 = Some(1000.0 * e);
    let asm = assembly::assemble(&req.model, &Limits::default()).unwrap();
    let Model::Excavator(m) = &req.model else {
        unreachable!()
    };
    let settings = NonlinearSettings {
        dampers: false,
        relief: false,
        ..NonlinearSettings::default()
    };
    let mut nl =
        NonlinearModel::new(m, asm.excavator.as_ref().unwrap(), &settings, "/model").unwrap();
    nl.locked_joints = true;
    // Rotation about the edge E at Ω = −ω (the far side rises): v = Ω × (P − E).
    let [ex, ez] = nl.tipping_edge;
    let om = -omega;
    let v0 = [-om * (0.0 - ez), om * (0.0 - ex), om, 0.0, 0.0, 0.0];
    let y0 = nl.initial_state(&[0.0; NQ], &v0);
    let mut tipped = false;
    let tol = Tolerances {
        rtol: 1e-9,
        atol: 1e-12,
    };
    let mut tilt = 0.0f64;
    integrate_until(&nl, &y0, tol, 6.0, 5_000_000, &mut |_t, y| {
        tilt = tilt.max(y[2].abs());
        tipped |= nl.observe(y).unwrap().tipped();
        tipped
    })
    .unwrap();
    (tipped, tilt)
}

#[test]
fn a_rigid_block_overturns_above_housners_rate_and_not_below() {
    // Housner (1963): ω_c² = 2 m g R (1 − cos α) / I_O, R the distance from the edge to the
    // mass centre, α its angle from the vertical, I_O the inertia about the edge. Computed
    // here from the default machine's members at rest, independently of the model.
    let req = paper(80.0);
    let Model::Excavator(m) = &req.model else {
        unreachable!()
    };
    let chain = assembly::kinematics::Chain::new(m);
    let points = chain.masses(&[0.0; 6]).unwrap();
    let mtot: f64 = points.iter().map(|p| p.0).sum();
    let edge = (
        m.support.gauge_m / 2.0 + m.support.shoe_width_m / 2.0,
        -m.support.centre_height_m,
    );
    let (cx, cz) = points.iter().fold((0.0, 0.0), |(x, z), (mi, p)| {
        (x + mi * p.x / mtot, z + mi * p.z / mtot)
    });
    let r = ((cx - edge.0).powi(2) + (cz - edge.1).powi(2)).sqrt();
    let alpha = ((edge.0 - cx) / r).asin();
    let i_o: f64 = points
        .iter()
        .map(|(mi, p)| mi * ((p.x - edge.0).powi(2) + (p.z - edge.1).powi(2)))
        .sum::<f64>()
        + chain.j_y.iter().sum::<f64>();
    let omega_c = (2.0 * mtot * G * r * (1.0 - alpha.cos()) / i_o).sqrt();
    println!(
        "Housner: R = {r:.4} m, α = {:.2}°, I_O = {i_o:.0} kg m², ω_c = {omega_c:.5} rad/s",
        alpha.to_degrees()
    );
    let (below, tilt_below) = rigid_block(0.97 * omega_c);
    let (above, _) = rigid_block(1.03 * omega_c);
    assert!(!below, "0.97 ω_c tipped (max tilt {tilt_below})");
    assert!(
        tilt_below > 0.3 * alpha,
        "0.97 ω_c should rock far: max tilt {tilt_below}"
    );
    assert!(above, "1.03 ω_c did not tip");
}

/// The payload (a point mass at the bucket's mass centre) that brings the static stability
/// ratio to `ratio`, by the moment balance about the tipping line (independent of the
/// assembly), and the assembled ratio for it.
fn payload_for_ratio(req: &RunRequest, ratio: f64) -> (f64, f64) {
    let Model::Excavator(m) = &req.model else {
        unreachable!()
    };
    let chain = assembly::kinematics::Chain::new(m);
    let points = chain.masses(&[0.0; 6]).unwrap();
    let xt = m.support.tipping_line_m();
    let (mut stab, mut over) = (0.0, 0.0);
    for (mi, p) in &points {
        let arm = mi * (xt - p.x);
        if arm >= 0.0 {
            stab += arm
        } else {
            over -= arm
        }
    }
    let bucket = points[4].1;
    let mass = (stab / ratio - over) / (bucket.x - xt);
    let mut loaded = req.clone();
    excavator(&mut loaded).payload = Some(Payload::PointMass {
        mass_kg: mass,
        at_m: m.members[4].t_m,
    });
    let asm = assembly::assemble(&loaded.model, &Limits::default()).unwrap();
    (mass, asm.excavator.unwrap().statics.stability_ratio)
}

fn at_rest_with_payload(mut req: RunRequest, ratio: f64) -> (SummaryEvent, f64) {
    let (mass, assembled) = payload_for_ratio(&req, ratio);
    assert!(
        (assembled - ratio).abs() < 1e-6,
        "payload {mass} kg gives ratio {assembled}, not {ratio}"
    );
    let m = excavator(&mut req);
    m.payload = Some(Payload::PointMass {
        mass_kg: mass,
        at_m: m.members[4].t_m,
    });
    // Loads that bring a 16 t machine to its tipping limit hold the stick rod chamber above
    // the 34.3 MPa relief at rest (a real machine could not lift them); the question here is
    // tipping, so the valves are set out of the way.
    for cyl in [
        &mut m.cylinders.boom,
        &mut m.cylinders.stick,
        &mut m.cylinders.bucket,
    ] {
        cyl.relief_pa = Some(200e6);
    }
    req.initial = Some(Default::default());
    req.nonlinear = Some(NonlinearSettings::default());
    req.direct.method = excavator_dyn::model::DirectMethod::None;
    (run(req).1, mass)
}

#[test]
fn static_tipping_on_stiff_ground_follows_the_stability_ratio() {
    // MODEL limit 4: on ground 100 × stiffer a payload bringing the static stability ratio
    // to 0.97 tips the undisturbed machine within 10 s; one at 1.03 does not.
    let mut stiff = paper(80.0);
    let e = excavator(&mut stiff)
        .support
        .reaction_modulus_n_per_m3
        .unwrap();
    excavator(&mut stiff).support.reaction_modulus_n_per_m3 = Some(100.0 * e);
    let (tips, m1) = at_rest_with_payload(stiff.clone(), 0.97);
    let (stands, m2) = at_rest_with_payload(stiff, 1.03);
    println!("payloads {m1:.0} kg (0.97) and {m2:.0} kg (1.03)");
    assert!(nonlinear(&tips).tipped, "ratio 0.97 did not tip");
    assert!(!nonlinear(&stands).tipped, "ratio 1.03 tipped");
    // The linear results of the statically unstable machine are flagged.
    assert!(tips.stability.as_ref().unwrap().static_stability_ratio < 1.0);
}

#[test]
fn on_the_default_ground_the_effective_tipping_threshold_lies_above_one() {
    // Under one compliant Winkler shoe the resultant stays inside the outer edge, so the
    // machine tips at a static ratio above 1. Bisect the ratio between 1.0 (tips) and 1.6.
    let req = paper(80.0);
    let tips = |ratio: f64| nonlinear(&at_rest_with_payload(req.clone(), ratio).0).tipped;
    let (mut lo, mut hi) = (1.0, 1.6);
    assert!(tips(lo), "ratio 1.0 must tip on compliant ground");
    assert!(!tips(hi), "ratio 1.6 must stand");
    while hi - lo > 0.01 {
        let mid = 0.5 * (lo + hi);
        if tips(mid) {
            lo = mid
        } else {
            hi = mid
        }
    }
    println!("effective static tipping threshold on the default ground: {lo:.3} … {hi:.3}");
    assert!(lo > 1.0);
}

fn critical_summary(req: &RunRequest) -> critical::CriticalSummary {
    let bytes = serde_json::to_vec(req).unwrap();
    let study = critical::prepare(&bytes, &Limits::default()).expect("valid study");
    let mut summary = None;
    let mut probes = 0;
    let outcome = study.run(&Control::unlimited(), &mut |ev| {
        match ev {
            CriticalStreamEvent::Probe(_) => probes += 1,
            CriticalStreamEvent::CriticalSummary(s) => summary = Some(s),
            _ => {}
        }
        ControlFlow::Continue(())
    });
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    let s = summary.expect("critical_summary");
    assert_eq!(s.probes, probes);
    s
}

#[test]
fn the_lift_off_scale_agrees_with_the_linear_closed_form() {
    // Lift-off begins before the model leaves its linear range: with the cavitation floor
    // and relief off, the bisected scale agrees with the linear closed form (same ground law,
    // complete linearization) within 2 %.
    let mut req = like_for_like(paper(80.0));
    req.nonlinear = Some(NonlinearSettings {
        relief: false,
        cavitation: false,
        ..NonlinearSettings::default()
    });
    req.sampling.t_end_s = 3.0;
    let s = critical_summary(&req);
    let (nl, lin) = (s.lift_off_scale.unwrap(), s.lift_off_scale_linear.unwrap());
    println!(
        "lift-off scale: nonlinear {nl:.4}, linear {lin:.4}; tipping {:?}",
        s.tipping_scale
    );
    assert!(
        (nl / lin - 1.0).abs() <= 0.02,
        "nonlinear {nl} vs linear {lin}"
    );
    // With the floor and relief on, the boom rod chamber (unloaded at rest) cavitates before
    // the far track lifts: see the closing test below for what changes.
    req.nonlinear = Some(NonlinearSettings::default());
    let on = critical_summary(&req);
    println!(
        "with cavitation and relief: lift-off scale {:?}, tipping scale {:?}",
        on.lift_off_scale, on.tipping_scale
    );
    assert!(on.lift_off_scale.is_some());
}

#[test]
fn the_papers_case_at_80_and_90_c() {
    for temperature in [80.0, 90.0] {
        let mut req = paper(temperature);
        req.nonlinear = Some(NonlinearSettings::default());
        let (events, summary) = run(req);
        let nl = nonlinear(&summary);
        let relief = 34.3e6;
        let overshoot = 0.1 * relief * 1.5;
        for e in &events {
            if let Event::Sample(s) = e {
                if let Some(n) = &s.nonlinear {
                    assert!(n.far_track_n >= 0.0 && n.near_track_n >= 0.0);
                    for p in &n.chamber_pressures_pa {
                        assert!(*p >= 0.0 && *p <= relief + overshoot, "pressure {p}");
                    }
                }
            }
        }
        for c in &nl.chambers {
            assert!(c.min_pa >= 0.0 && c.max_pa <= relief + overshoot, "{c:?}");
        }
        println!(
            "{temperature} °C: lift-off {} at {:?}, max lift {:.3} m, max tilt {:.3} rad, tipped {} at {:?}, energy margin {:.0} J, linear margin {:.2}",
            nl.lift_off,
            nl.lift_off_intervals.first().map(|i| i.start_s),
            nl.max_lift_m,
            nl.max_tilt_rad,
            nl.tipped,
            nl.tipping_time_s,
            nl.energy_margin_to_tipping_j,
            summary.stability.as_ref().unwrap().margin
        );
        assert!(nl.lift_off, "the paper's disturbance lifts the far track");
        assert!(nl.crosscheck.max_rel_diff < 1e-3, "{:?}", nl.crosscheck);
    }
}

#[test]
fn hostile_nonlinear_inputs_are_refused_with_pointers() {
    let cases: Vec<(serde_json::Value, &str)> = vec![
        (
            serde_json::json!({"friction_coefficient": -0.5}),
            "/nonlinear/friction_coefficient",
        ),
        (
            serde_json::json!({"friction_coefficient": 1e300}),
            "/nonlinear/friction_coefficient",
        ),
        (
            serde_json::json!({"tangential_stiffness_n_per_m": 1e300}),
            "/nonlinear/tangential_stiffness_n_per_m",
        ),
        (
            serde_json::json!({"base_pressure_pa": -1}),
            "/nonlinear/base_pressure_pa",
        ),
        (serde_json::json!({"rtol": 1e-300}), "/nonlinear/rtol"),
        (serde_json::json!({"atol": 0}), "/nonlinear/atol"),
        (serde_json::json!({"relief": "yes"}), "/nonlinear/relief"),
        (serde_json::json!({"unknown": 1}), "/nonlinear"),
    ];
    for (settings, pointer) in cases {
        let mut doc = serde_json::to_value(paper(80.0)).unwrap();
        doc["nonlinear"] = settings.clone();
        let err = pipeline::prepare_bytes(&serde_json::to_vec(&doc).unwrap(), &Limits::default())
            .err()
            .unwrap_or_else(|| panic!("{settings} accepted"));
        let pointers: Vec<String> = err.violations().iter().map(|v| v.pointer.clone()).collect();
        assert!(
            pointers.iter().any(|p| p.starts_with(pointer)),
            "{settings}: {pointers:?}"
        );
    }
    // A relief setting below the static pressure (about 10 MPa in the boom head).
    let mut doc = serde_json::to_value(paper(80.0)).unwrap();
    doc["model"]["cylinders"]["boom"]["relief_pa"] = serde_json::json!(5e6);
    doc["nonlinear"] = serde_json::json!({});
    let err = pipeline::prepare_bytes(&serde_json::to_vec(&doc).unwrap(), &Limits::default())
        .expect_err("refused");
    assert!(err
        .violations()
        .iter()
        .any(|v| v.pointer == "/model/cylinders/boom/relief_pa"
            && v.detail.contains("static pressure")));
    // A matrices model with `nonlinear`.
    let doc = serde_json::json!({"model": {"kind": "matrices", "coordinates": ["x"],
        "M": [[1.0]], "F": [[0.1]], "K": [[1.0]]}, "nonlinear": {}});
    let err = pipeline::prepare_bytes(&serde_json::to_vec(&doc).unwrap(), &Limits::default())
        .expect_err("refused");
    assert!(err.violations().iter().any(|v| v.pointer == "/nonlinear"));
    // Criteria on the nonlinear model without it.
    let mut doc = serde_json::to_value(paper(80.0)).unwrap();
    doc["criteria"] = serde_json::json!({"no_tipping": true});
    let err = pipeline::prepare_bytes(&serde_json::to_vec(&doc).unwrap(), &Limits::default())
        .expect_err("refused");
    assert!(err
        .violations()
        .iter()
        .any(|v| v.pointer == "/criteria/no_tipping"));
    // Huge scales in a critical study.
    for (field, value) in [("max_scale", 1e300), ("max_scale", -1.0)] {
        let mut doc = serde_json::to_value(paper(80.0)).unwrap();
        doc[field] = serde_json::json!(value);
        let err = critical::prepare(&serde_json::to_vec(&doc).unwrap(), &Limits::default())
            .expect_err("refused");
        assert!(
            err.violations().iter().any(|v| v.pointer == "/max_scale"),
            "{value}"
        );
    }
}

#[test]
fn criteria_on_the_nonlinear_model_pass_and_fail() {
    // The paper's disturbance tips the machine: no_tipping fails, and max_lift_m fails below
    // the lift it reaches; a disturbance below the lift-off scale passes both.
    let mut big = paper(80.0);
    big.nonlinear = Some(NonlinearSettings::default());
    big.criteria = Some(excavator_dyn::model::Criteria {
        no_tipping: Some(true),
        max_lift_m: Some(0.01),
        ..Default::default()
    });
    let (_, s) = run(big);
    let v = s.verdict.as_ref().unwrap();
    assert!(!v.passed);
    let by = |n: &str| v.criteria.iter().find(|c| c.name == n).unwrap().clone();
    assert!(!by("no_tipping").passed && by("no_tipping").value == Some(1.0));
    let lift = nonlinear(&s).max_lift_m;
    assert!(!by("max_lift_m").passed && by("max_lift_m").value == Some(lift));
    let mut small = with_boom_rate(paper(80.0), -0.02);
    small.nonlinear = Some(NonlinearSettings::default());
    small.criteria = Some(excavator_dyn::model::Criteria {
        no_tipping: Some(true),
        max_lift_m: Some(0.0),
        ..Default::default()
    });
    let (_, s) = run(small);
    let v = s.verdict.as_ref().unwrap();
    assert!(v.passed, "{v:?}");
}

/// The shipped `api/examples/excavator-16t-nonlinear.json` is the default request plus
/// `"nonlinear": {}` and the `no_tipping` criterion, and its verdict is the summary's
/// `tipped`.
#[test]
fn the_shipped_nonlinear_example_is_the_default_request_with_the_nonlinear_model() {
    let shipped = RunRequest::parse(include_bytes!(
        "../api/examples/excavator-16t-nonlinear.json"
    ))
    .expect("parses");
    let mut expected = paper(80.0);
    expected.nonlinear = Some(NonlinearSettings::default());
    expected.criteria = Some(excavator_dyn::model::Criteria {
        no_tipping: Some(true),
        ..Default::default()
    });
    assert_eq!(shipped, expected);

    let (_, summary) = run(shipped);
    let tipped = nonlinear(&summary).tipped;
    let verdict = summary.verdict.clone().expect("verdict");
    assert_eq!(verdict.criteria.len(), 1);
    assert_eq!(verdict.criteria[0].name, "no_tipping");
    assert_eq!(verdict.passed, !tipped, "{verdict:?}");
}

/// What one integration of the paper's machine gives, for the regularization study.
#[derive(Debug, Clone, Copy)]
struct Outline {
    lift_off_s: Option<f64>,
    tipping_s: Option<f64>,
    max_lift_m: f64,
    max_pressure_pa: f64,
    max_slide_m: f64,
}

fn outline(rate: f64, relaxation_s: f64, relief_gain_factor: f64) -> Outline {
    let req = paper(80.0);
    let asm = assembly::assemble(&req.model, &Limits::default()).unwrap();
    let Model::Excavator(m) = &req.model else {
        unreachable!()
    };
    let settings = NonlinearSettings::default();
    let mut nl =
        NonlinearModel::new(m, asm.excavator.as_ref().unwrap(), &settings, "/model").unwrap();
    nl.friction_relaxation_s = relaxation_s;
    for c in nl.chambers.iter_mut() {
        c.relief_gain *= relief_gain_factor;
    }
    let mut v0 = [0.0; NQ];
    v0[3] = rate;
    let y0 = nl.initial_state(&[0.0; NQ], &v0);
    let mut o = Outline {
        lift_off_s: None,
        tipping_s: None,
        max_lift_m: 0.0,
        max_pressure_pa: 0.0,
        max_slide_m: 0.0,
    };
    let tol = Tolerances {
        rtol: 1e-9,
        atol: 1e-12,
    };
    integrate_until(&nl, &y0, tol, 4.0, 5_000_000, &mut |t, y| {
        let ob = nl.observe(y).unwrap();
        if ob.far_lifted() && o.lift_off_s.is_none() {
            o.lift_off_s = Some(t);
        }
        o.max_lift_m = o.max_lift_m.max(ob.far_lift_m());
        o.max_pressure_pa = ob
            .pressures_pa
            .iter()
            .fold(o.max_pressure_pa, |a, p| a.max(*p));
        o.max_slide_m = o.max_slide_m.max(ob.q[0].abs());
        if ob.tipped() {
            o.tipping_s = Some(t);
        }
        ob.tipped()
    })
    .unwrap();
    o
}

#[test]
fn the_regularizations_change_no_reported_number_that_matters() {
    // docs/model.md §10: two laws are regularized rather than switched. A sliding shoe's
    // anchor relaxes with τ = 1 ms (elasto-plastic friction), and a relief valve's flow grows
    // linearly over 10 % of its setting. Ten times sharper (τ = 0.1 ms; 1 % override) must
    // leave what a user reads (lift-off and tipping instants, lift, peak pressure, slide) within
    // 1 %, at a rate that rocks the machine and at the paper's, which tips it. Measured: τ
    // moves the tipping instant by 1e-4 relative and the lift by 5e-8; the 1 % override moves
    // the tipping instant by 0.3 % and the lift by 0.2 %, and lowers the peak pressure from
    // 1.8 % above the setting to 0.2 %.
    for rate in [-1.0, -2.0] {
        let base = outline(rate, 1e-3, 1.0);
        let sharp_friction = outline(rate, 1e-4, 1.0);
        let sharp_relief = outline(rate, 1e-3, 10.0);
        println!("θ̇3 = {rate} rad/s: base {base:?}\n  τ = 0.1 ms {sharp_friction:?}\n  1 % override {sharp_relief:?}");
        let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs());
        for (what, v) in [
            ("τ = 0.1 ms", sharp_friction),
            ("1 % override", sharp_relief),
        ] {
            assert_eq!(
                base.tipping_s.is_some(),
                v.tipping_s.is_some(),
                "{what}: the verdict"
            );
            if let (Some(a), Some(b)) = (base.tipping_s, v.tipping_s) {
                assert!(rel(a, b) < 0.01, "{what}: tipping at {a} vs {b} s");
            }
            let (a, b) = (base.lift_off_s.unwrap(), v.lift_off_s.unwrap());
            assert!((a - b).abs() < 1e-4, "{what}: lift-off at {a} vs {b} s");
            if base.tipping_s.is_none() {
                assert!(
                    rel(base.max_lift_m, v.max_lift_m) < 0.01,
                    "{what}: lift {} vs {} m",
                    base.max_lift_m,
                    v.max_lift_m
                );
            }
            assert!(
                rel(base.max_slide_m, v.max_slide_m) < 0.01,
                "{what}: slide {} vs {} m",
                base.max_slide_m,
                v.max_slide_m
            );
        }
        // The override sets the peak pressure: 10 % of the setting at the valve's rated flow,
        // 1 % with the sharper valve; both stay below the setting plus that band.
        let relief = 34.3e6;
        assert!(
            base.max_pressure_pa <= relief * 1.15,
            "{}",
            base.max_pressure_pa
        );
        assert!(
            sharp_relief.max_pressure_pa <= relief * 1.015,
            "{}",
            sharp_relief.max_pressure_pa
        );
    }
}
