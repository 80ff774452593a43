//! The numbers users act on, against references computed in the test: the track reactions
//! by their own formula (docs/model.md §6) from states propagated by the matrix exponential
//! of the independently assembled system (tests/common/machine.rs), the cross-check from the
//! two streamed solutions, the chamber pressures from Δc and the chamber volumes, the
//! per-coordinate indicators from the streamed samples, and every acceptance criterion on
//! both sides of its limit.

mod common;

use common::machine::{propagate, state_matrix, Machine};
use common::*;
use excavator_dyn::events::{Event, ModesEvent, SampleEvent, SummaryEvent};
use excavator_dyn::examples::default_request;
use excavator_dyn::model::{Criteria, DirectMethod, Limits, Model, RunRequest};
use excavator_dyn::pipeline::{self, Control, Outcome};
use excavator_dyn::report::{verdict, IndicatorSummary, RELATIVE_FLOOR};
use nalgebra::DMatrix;
use std::sync::OnceLock;

/// The default machine's run (θ̇3(0) = −2 rad/s, 10 s at 5 ms, BDF at rtol 1e-8), streamed
/// once for the whole file, and the reference states y(t_k) = e^{A t_k} y0.
struct Run {
    events: Vec<Event>,
    outcome: Outcome,
    reference: Vec<Vec<f64>>,
    m: DMatrix<f64>,
    f: DMatrix<f64>,
    k: DMatrix<f64>,
}

fn request() -> RunRequest {
    let mut req = default_request(80.0);
    req.direct.method = DirectMethod::Bdf;
    req
}

fn model(req: &RunRequest) -> &excavator_dyn::model::excavator::ExcavatorModel {
    match &req.model {
        Model::Excavator(m) => m,
        Model::Matrices(_) => unreachable!("the default is an excavator"),
    }
}

/// E_u and η of the run, from the `system` event (the oil law has its own tests).
fn oil(events: &[Event]) -> (f64, f64) {
    let oil = events
        .iter()
        .find_map(|e| match e {
            Event::System(s) => s.oil.clone(),
            _ => None,
        })
        .expect("an excavator's system event names its oil");
    (oil.bulk_modulus_pa, oil.viscosity_pa_s)
}

fn run() -> &'static Run {
    static RUN: OnceLock<Run> = OnceLock::new();
    RUN.get_or_init(|| {
        let req = request();
        let prepared = pipeline::prepare(req.clone(), &Limits::default()).expect("valid");
        let (events, outcome) = pipeline::collect(&prepared, &Control::unlimited());
        let (e, eta) = oil(&events);
        let machine = Machine::new(model(&req), e, eta);
        let (m, f, k) = (
            machine.mass_matrix(),
            machine.damping_matrix(),
            machine.stiffness_matrix(),
        );
        let mut y0 = vec![0.0; 12];
        y0[6 + 3] = -2.0;
        assert_eq!(prepared.y0, y0, "the paper's disturbance θ̇3(0) = −2 rad/s");
        let reference = propagate(
            &state_matrix(&m, &f, &k),
            &y0,
            req.sampling.interval_s,
            prepared.samples(),
        );
        Run {
            events,
            outcome,
            reference,
            m,
            f,
            k,
        }
    })
}

fn samples(events: &[Event]) -> Vec<&SampleEvent> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Sample(s) => Some(s),
            _ => None,
        })
        .collect()
}

fn modes(events: &[Event]) -> &ModesEvent {
    events
        .iter()
        .find_map(|e| match e {
            Event::Modes(m) => Some(m),
            _ => None,
        })
        .expect("modes event")
}

fn machine(events: &[Event]) -> Machine<'static> {
    static REQ: OnceLock<RunRequest> = OnceLock::new();
    let req = REQ.get_or_init(request);
    let (e, eta) = oil(events);
    Machine::new(model(req), e, eta)
}

/// R±(t) = R±,static − k_o (θ0 ± a θ1) − b_o (θ̇0 ± a θ̇1), docs/model.md §6.
fn reactions(mach: &Machine, y: &[f64]) -> (f64, f64) {
    let (near0, far0) = mach.static_reactions();
    let (k_o, b_o, a) = mach.ground();
    let (q0, q1, v0, v1) = (y[0], y[1], y[6], y[7]);
    (
        near0 - k_o * (q0 + a * q1) - b_o * (v0 + a * v1),
        far0 - k_o * (q0 - a * q1) - b_o * (v0 - a * v1),
    )
}

#[test]
fn streamed_states_are_the_matrix_exponential_solution() {
    let r = run();
    assert_eq!(r.outcome, Outcome::Completed { verdict: None });
    let s = samples(&r.events);
    assert_eq!(s.len(), r.reference.len());
    for i in 0..6 {
        let scale = r.reference.iter().map(|y| y[i].abs()).fold(0.0, f64::max);
        if i == 2 {
            // The slew is not excited and its block is decomposed on its own: exactly at
            // rest (the reference's finite-difference M couples it at 1e-11, so it moves
            // by 1e-13 there).
            assert!(s.iter().all(|x| x.exact[2] == 0.0), "theta2 moved");
            continue;
        }
        let worst = s
            .iter()
            .zip(&r.reference)
            .map(|(s, y)| (s.exact[i] - y[i]).abs())
            .fold(0.0, f64::max);
        println!(
            "theta{i}: max |q| {scale:.4e}, streamed vs e^(At) y0 {:.1e} of it",
            worst / scale
        );
        assert!(
            worst <= 1e-6 * scale,
            "theta{i}: streamed exact differs from e^(At) y0 by {worst:e} (max |q| {scale:e})"
        );
    }
    // The reference system itself: M, F, K of the energies (tests/assembly_reference.rs
    // pins them to the assembled ones).
    assert!(r.m[(0, 0)] > 0.0 && r.f[(0, 0)] > 0.0 && r.k[(0, 0)] > 0.0);
}

#[test]
fn far_track_reaction_follows_its_own_formula() {
    let r = run();
    let mach = machine(&r.events);
    let s = samples(&r.events);
    let far: Vec<f64> = r.reference.iter().map(|y| reactions(&mach, y).1).collect();
    let (_, far_static) = mach.static_reactions();
    let swing = far
        .iter()
        .map(|f| (f - far_static).abs())
        .fold(0.0, f64::max);
    // Per sample, the streamed far_track_n.
    for (x, want) in s.iter().zip(&far) {
        let got = x.far_track_n.expect("an excavator's sample carries R_far");
        assert!(
            (got - want).abs() <= 1e-6 * swing,
            "t = {}: far track {got} N, reference {want} N",
            x.t
        );
    }
    // The damper term is not a detail: without it the minimum moves by far more than the
    // tolerance (so a reaction that dropped it could not pass).
    let (k_o, _, a) = mach.ground();
    let spring_only = r
        .reference
        .iter()
        .map(|y| far_static - k_o * (y[0] - a * y[1]))
        .fold(f64::INFINITY, f64::min);
    let (k_min, far_min) =
        far.iter().enumerate().fold(
            (0, f64::INFINITY),
            |acc, (k, &f)| if f < acc.1 { (k, f) } else { acc },
        );
    assert!(
        (spring_only - far_min).abs() > 1e-3 * swing,
        "{spring_only} vs {far_min}"
    );

    let st = summary(&r.events).stability.clone().expect("excavator");
    assert!((st.far_track_static_n - far_static).abs() <= 1e-9 * far_static);
    assert!(
        (st.far_track_min_n - far_min).abs() <= 1e-6 * swing,
        "min {} vs {far_min}",
        st.far_track_min_n
    );
    assert_eq!(st.far_track_min_time_s, s[k_min].t);
    let margin = far_min / far_static;
    println!(
        "far track: static {far_static:.1} N, min {far_min:.1} N at {} s, margin {margin:.4}, swing {swing:.4e} N; spring term alone {spring_only:.1} N",
        s[k_min].t
    );
    assert!(
        (st.margin - margin).abs() <= 1e-6 * margin.abs(),
        "margin {} vs {margin}",
        st.margin
    );
    // docs/model.md §9: the paper's disturbance lifts the far track in the linear model,
    // margin about −19 (the reaction swings by about 1.2 MN against 60 kN at rest).
    assert!((-19.3..-19.2).contains(&margin), "margin {margin}");
    assert!(st.lift_off);
    let scale = far_static / (far_static - far_min);
    let got = st.lift_off_scale.expect("unloads");
    assert!((got - scale).abs() <= 1e-6 * scale, "{got} vs {scale}");
}

#[test]
fn near_track_maximum_follows_its_own_formula() {
    let r = run();
    let mach = machine(&r.events);
    let near: Vec<f64> = r.reference.iter().map(|y| reactions(&mach, y).0).collect();
    let (near_static, _) = mach.static_reactions();
    let near_max = near.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let swing = near_max - near_static;
    let st = summary(&r.events).stability.clone().expect("excavator");
    assert!(
        (st.near_track_max_n - near_max).abs() <= 1e-6 * swing,
        "near max {} vs {near_max}",
        st.near_track_max_n
    );
    println!("near track: static {near_static:.1} N, max {near_max:.1} N");
    // The near track takes what the far track gives up, and more: it carries the weight.
    assert!(near_max > near_static && swing > 1e6, "{near_max}");
}

#[test]
fn crosscheck_is_recomputed_from_the_two_streamed_solutions() {
    let r = run();
    let s = samples(&r.events);
    let sum = summary(&r.events);
    let names = ["theta0", "theta1", "theta2", "theta3", "theta4", "theta5"];
    let max_exact: Vec<f64> = (0..6)
        .map(|i| s.iter().map(|x| x.exact[i].abs()).fold(0.0, f64::max))
        .collect();
    let floor = RELATIVE_FLOOR * max_exact.iter().copied().fold(0.0, f64::max);
    let mut worst: f64 = 0.0;
    for (i, name) in names.iter().enumerate() {
        let diff = s
            .iter()
            .map(|x| (x.direct.as_ref().expect("direct ran")[i] - x.exact[i]).abs())
            .fold(0.0, f64::max);
        let rel = diff / max_exact[i].max(floor);
        worst = worst.max(rel);
        let got = sum.coordinates[*name].crosscheck_rel_diff.expect("direct");
        assert!(
            (got - rel).abs() <= 1e-12 * rel.max(1e-300),
            "{name}: {got:e} vs {rel:e}"
        );
    }
    let c = sum.crosscheck.as_ref().expect("direct ran");
    assert_eq!(c.method, "bdf");
    assert!(
        (c.max_rel_diff - worst).abs() <= 1e-12 * worst,
        "{:e} vs {worst:e}",
        c.max_rel_diff
    );
    // docs/model.md §7: below 1e-5 at rtol 1e-8 on the default model — and not trivially
    // (the two methods are independent: they differ by more than round-off).
    println!("cross-check bdf rtol 1e-8: {worst:.3e}");
    assert!(worst < 1e-5 && worst > 1e-9, "{worst:e}");
}

/// Each chamber's summary against Δp = ∓E·A·Δc/V from the streamed exact solution.
fn pressures_follow_the_volume_change(events: &[Event]) {
    let mach = machine(events);
    let s = samples(events);
    let sum = summary(events);
    assert_eq!(sum.pressures.len(), 6);
    for (i, key) in ["boom", "stick", "bucket"].iter().enumerate() {
        let joint = i + 3;
        let ic = mach.transmission(i);
        let (v1, v2) = mach.volumes(i);
        let (a1, a2) = (mach.head_area(i), mach.rod_area(i));
        let force = mach.gravity_gradient(joint) / (ic * mach.count(i));
        let statics = if force >= 0.0 {
            [force / a1, 0.0]
        } else {
            [0.0, -force / a2]
        };
        for (side, p0, sign, area, volume) in [
            ("head", statics[0], -1.0, a1, v1),
            ("rod", statics[1], 1.0, a2, v2),
        ] {
            // Δp = ∓E·A·Δc/V with Δc = i_c·Δθ (the head chamber shrinks as the rod extends).
            let p: Vec<f64> = s
                .iter()
                .map(|x| p0 + sign * mach.e * area * ic * x.exact[joint] / volume)
                .collect();
            let (lo, hi) = p
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            let change = (hi - p0).abs().max((lo - p0).abs());
            let name = format!("{key} {side}");
            let got = sum
                .pressures
                .iter()
                .find(|x| x.name == name)
                .unwrap_or_else(|| panic!("{name}"));
            let tol = 1e-6 * change;
            assert!(
                (got.static_pa - p0).abs() <= 1e-6 * p0.abs().max(1.0),
                "{name} static"
            );
            assert!(
                (got.min_pa - lo).abs() <= tol,
                "{name}: min {} vs {lo}",
                got.min_pa
            );
            assert!(
                (got.max_pa - hi).abs() <= tol,
                "{name}: max {} vs {hi}",
                got.max_pa
            );
            assert!(
                (got.max_abs_change_pa - change).abs() <= tol,
                "{name}: change {} vs {change}",
                got.max_abs_change_pa
            );
            println!("{name}: static {p0:.4e} Pa, min {lo:.4e}, max {hi:.4e}, change {change:.4e}");
            // Every chamber's pressure moves (a frozen pressure would report no change).
            assert!(change > 1e6, "{name}: {change} Pa");
        }
    }
}

#[test]
fn chamber_pressures_follow_the_volume_change() {
    let r = run();
    let sum = summary(&r.events);
    pressures_follow_the_volume_change(&r.events);
    // docs/model.md §10: the paper's case drives the boom head to about 78 MPa and the rod
    // chamber to about −290 MPa in the linear model.
    let boom = |n: &str| sum.pressures.iter().find(|x| x.name == n).unwrap();
    assert!(
        (75e6..81e6).contains(&boom("boom head").max_pa),
        "{:?}",
        boom("boom head")
    );
    assert!(
        (-300e6..-280e6).contains(&boom("boom rod").min_pa),
        "{:?}",
        boom("boom rod")
    );
}

#[test]
fn coordinate_indicators_follow_from_the_samples() {
    let r = run();
    let s = samples(&r.events);
    let sum = summary(&r.events);
    let threshold = request().damping_threshold;
    for (i, name) in ["theta0", "theta1", "theta3", "theta4", "theta5"]
        .iter()
        .enumerate()
        .map(|(k, n)| ([0, 1, 3, 4, 5][k], n))
    {
        let c = &sum.coordinates[*name];
        let (k_peak, peak) = s.iter().enumerate().fold((0, 0.0), |acc, (k, x)| {
            if x.exact[i].abs() > acc.1 {
                (k, x.exact[i].abs())
            } else {
                acc
            }
        });
        assert_eq!(c.peak, peak, "{name} peak");
        assert_eq!(c.peak_time_s, s[k_peak].t, "{name} peak time");
        let rms = (s.iter().map(|x| x.exact[i].powi(2)).sum::<f64>() / s.len() as f64).sqrt();
        assert!(
            (c.rms - rms).abs() <= 1e-12 * rms,
            "{name} rms {} vs {rms}",
            c.rms
        );
        // Damping time: the last sample with |q| above threshold × peak (docs/model.md §7).
        let last = s
            .iter()
            .rev()
            .find(|x| x.exact[i].abs() > threshold * peak)
            .expect("exceeds at the peak");
        // Still above at the last sample: not damped within the run, no time.
        let end = s.last().expect("samples").t;
        if last.t == end {
            assert!(c.not_damped_within_run, "{name}");
            assert_eq!(c.damping_time_s, None, "{name} damping time");
        } else {
            assert!(!c.not_damped_within_run, "{name}");
            assert_eq!(c.damping_time_s, Some(last.t), "{name} damping time");
        }
    }
}

/// The indicators of a summary, as the verdict sees them.
fn indicators(s: &SummaryEvent) -> IndicatorSummary {
    IndicatorSummary {
        coordinates: s.coordinates.clone(),
        crosscheck_max_rel_diff: s.crosscheck.as_ref().map(|c| c.max_rel_diff),
        classical: s.classical_modal.clone(),
        stability: s.stability.clone(),
        pressures: s.pressures.clone(),
    }
}

/// Every Re λ < 0 and the smallest damping ratio −Re λ/|λ|, from nalgebra's Schur
/// decomposition of the reference state matrix.
fn eigen_reference(r: &Run) -> (bool, f64) {
    let lambda = state_matrix(&r.m, &r.f, &r.k).complex_eigenvalues();
    let stable = lambda.iter().all(|l| l.re < 0.0);
    let zeta = lambda
        .iter()
        .map(|l| -l.re / l.norm())
        .fold(f64::INFINITY, f64::min);
    (stable, zeta)
}

#[test]
fn each_criterion_passes_and_fails_on_the_right_side_of_its_limit() {
    let r = run();
    let sum = summary(&r.events);
    let ind = indicators(sum);
    let st = sum.stability.as_ref().expect("excavator");
    let modes = modes(&r.events);
    let min_zeta = modes
        .complex
        .iter()
        .map(|m| m.mode.damping_ratio)
        .fold(f64::INFINITY, f64::min);
    let (stable_ref, zeta_ref) = eigen_reference(r);
    assert!(stable_ref && modes.stable);
    assert!(
        (min_zeta - zeta_ref).abs() <= 1e-6 * zeta_ref,
        "{min_zeta} vs {zeta_ref}"
    );
    // The worst damping time over the coordinates: θ0, θ1 and θ3 share it (see paper.rs).
    let worst_dt = sum
        .coordinates
        .values()
        .map(|c| c.damping_time_s.expect("damped within the run"))
        .fold(0.0, f64::max);
    let crosscheck = sum.crosscheck.as_ref().unwrap().max_rel_diff;
    // The static ratio from the moments of the weights about the tipping line.
    let mach = machine(&r.events);
    let pose = mach.pose(&[0.0; 6]);
    let xt = model(&request()).support.tipping_line_m();
    let (mut stab, mut over) = (0.0, 0.0);
    for i in 0..5 {
        let arm =
            common::machine::G * mach.model.members[i].mass_kg * (xt - mach.centre(&pose, i)[0]);
        if arm >= 0.0 {
            stab += arm;
        } else {
            over -= arm;
        }
    }
    let ratio = stab / over;
    assert!(
        (st.static_stability_ratio - ratio).abs() <= 1e-9 * ratio,
        "{} vs {ratio}",
        st.static_stability_ratio
    );

    // (criterion, the value it must report, at_least)
    type Set = fn(&mut Criteria, f64);
    let numeric: [(&str, Set, f64, bool); 5] = [
        (
            "min_stability_margin",
            |c, l| c.min_stability_margin = Some(l),
            st.margin,
            true,
        ),
        (
            "min_static_stability_ratio",
            |c, l| c.min_static_stability_ratio = Some(l),
            st.static_stability_ratio,
            true,
        ),
        (
            "max_damping_time_s",
            |c, l| c.max_damping_time_s = Some(l),
            worst_dt,
            false,
        ),
        (
            "max_crosscheck_rel_diff",
            |c, l| c.max_crosscheck_rel_diff = Some(l),
            crosscheck,
            false,
        ),
        (
            "min_damping_ratio",
            |c, l| c.min_damping_ratio = Some(l),
            min_zeta,
            true,
        ),
    ];
    for (name, set, value, at_least) in numeric {
        let nudge = 1e-9 * value.abs();
        // The limit at the value passes (≥ and ≤ include it); just beyond it fails, on the
        // side the comparison says; just inside passes.
        for (limit, passes) in [
            (value, true),
            (value + nudge, !at_least),
            (value - nudge, at_least),
        ] {
            let mut c = Criteria::default();
            set(&mut c, limit);
            let v = verdict(&c, &ind, min_zeta, true, None);
            assert_eq!(v.criteria.len(), 1, "{name}");
            let got = &v.criteria[0];
            assert_eq!(got.name, name);
            assert_eq!(got.value, Some(value), "{name} reports its value");
            assert_eq!(got.limit, limit);
            assert_eq!(
                got.passed, passes,
                "{name}: value {value:e}, limit {limit:e}"
            );
            assert_eq!(v.passed, passes);
        }
    }
    // The flags: lift-off happened here (fails), stability holds (passes).
    let flags = Criteria {
        no_lift_off: Some(true),
        require_stable: Some(true),
        ..Criteria::default()
    };
    let v = verdict(&flags, &ind, min_zeta, true, None);
    let by = |n: &str| v.criteria.iter().find(|c| c.name == n).unwrap().clone();
    assert!(!by("no_lift_off").passed && by("no_lift_off").value == Some(1.0));
    assert!(by("require_stable").passed && by("require_stable").value == Some(0.0));
    assert!(!v.passed, "one failed criterion fails the verdict");
    let v = verdict(&flags, &ind, min_zeta, false, None);
    assert!(
        !v.criteria
            .iter()
            .find(|c| c.name == "require_stable")
            .unwrap()
            .passed
    );
    // `false` asks for nothing.
    let off = Criteria {
        no_lift_off: Some(false),
        require_stable: Some(false),
        ..Criteria::default()
    };
    let v = verdict(&off, &ind, min_zeta, false, None);
    assert!(v.criteria.is_empty() && v.passed);
}

/// The verdict of real runs: every criterion at once, set to pass, then each set to fail.
#[test]
fn criteria_in_a_request_decide_the_outcome() {
    let r = run();
    let sum = summary(&r.events);
    let st = sum.stability.as_ref().unwrap();
    let worst_dt = sum
        .coordinates
        .values()
        .map(|c| c.damping_time_s.expect("damped within the run"))
        .fold(0.0, f64::max);
    let crosscheck = sum.crosscheck.as_ref().unwrap().max_rel_diff;
    let min_zeta = modes(&r.events)
        .complex
        .iter()
        .map(|m| m.mode.damping_ratio)
        .fold(f64::INFINITY, f64::min);
    // factor < 1: every limit on the passing side; > 1: on the failing side (the margin is
    // negative here, so dividing by the factor moves its limit the right way).
    assert!(st.margin < 0.0);
    let all = |factor: f64| Criteria {
        min_stability_margin: Some(st.margin / factor),
        min_static_stability_ratio: Some(st.static_stability_ratio * factor),
        max_damping_time_s: Some(worst_dt / factor),
        max_crosscheck_rel_diff: Some(crosscheck / factor),
        min_damping_ratio: Some(min_zeta * factor),
        require_stable: Some(true),
        ..Criteria::default()
    };
    let mut req = request();
    req.criteria = Some(all(0.99));
    let (events, outcome) = run_request(req.clone());
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(true)
        }
    );
    let v = summary(&events).verdict.clone().unwrap();
    assert!(v.passed && v.criteria.len() == 6, "{v:?}");
    // 1 % beyond each limit, and lift-off refused.
    req.criteria = Some(Criteria {
        no_lift_off: Some(true),
        require_stable: None,
        ..all(1.01)
    });
    let (events, outcome) = run_request(req);
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(false)
        }
    );
    let v = summary(&events).verdict.clone().unwrap();
    assert_eq!(v.criteria.len(), 6);
    for c in &v.criteria {
        assert!(!c.passed, "{} should fail: {c:?}", c.name);
    }
}

/// Below the lift-off scale the far track stays down: `no_lift_off` passes and the margin
/// is what linearity says.
#[test]
fn no_lift_off_passes_below_the_lift_off_scale() {
    let scale = summary(&run().events)
        .stability
        .as_ref()
        .unwrap()
        .lift_off_scale
        .unwrap();
    let mut req = request();
    req.direct.method = DirectMethod::None;
    req.initial
        .as_mut()
        .unwrap()
        .velocity
        .insert("theta3".into(), -2.0 * scale * 0.5);
    req.criteria = Some(Criteria {
        no_lift_off: Some(true),
        ..Criteria::default()
    });
    let (events, outcome) = run_request(req);
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(true)
        }
    );
    let s = summary(&events);
    let st = s.stability.as_ref().unwrap();
    assert!(!st.lift_off && (st.margin - 0.5).abs() < 1e-6, "{st:?}");
    let c = &s.verdict.as_ref().unwrap().criteria[0];
    assert_eq!(
        (c.name.as_str(), c.value, c.passed),
        ("no_lift_off", Some(0.0), true)
    );
}

/// A decaying triangle wave through the peaks (t_k, A₀(−r)^k), t_k = P/4 + kP/2: linear
/// between peaks, so the linear interpolation of each zero crossing is exact, and every
/// crossing falls (P/2)/(1 + r) after its peak, P/2 apart; the mean spacing, doubled, is P
/// to rounding. Sampled off the grid of the peaks, so each crossing lies inside a step. The
/// peak, its time, the RMS and the damping time are recomputed by their definitions.
#[test]
fn signal_indicators_follow_their_definitions_on_an_exact_signal() {
    let (p, r, a0, dt): (f64, f64, f64, f64) = (0.4, 0.8, 0.05, 0.0037);
    let peak_t = |k: i32| p / 4.0 + f64::from(k) * p / 2.0;
    let peak_a = |k: i32| a0 * (-r).powi(k);
    let q_at = |t: f64| {
        let k = ((t - p / 4.0) / (p / 2.0)).floor() as i32;
        let (t0, t1) = (peak_t(k), peak_t(k + 1));
        peak_a(k) + (peak_a(k + 1) - peak_a(k)) * (t - t0) / (t1 - t0)
    };
    let t: Vec<f64> = (0..1600).map(|i| f64::from(i) * dt).collect();
    let q: Vec<f64> = t.iter().map(|&t| q_at(t)).collect();
    let threshold = 0.05;
    let s = excavator_dyn::report::signal_indicators(&t, &q, threshold, 0.0);

    let (i_peak, peak) = q
        .iter()
        .map(|v| v.abs())
        .enumerate()
        .fold((0, 0.0), |b, (i, v)| if v > b.1 { (i, v) } else { b });
    assert_eq!(s.peak, peak);
    assert_eq!(s.peak_time_s, t[i_peak]);
    let rms = (q.iter().map(|v| v * v).sum::<f64>() / q.len() as f64).sqrt();
    assert!((s.rms - rms).abs() <= 1e-12 * rms, "rms {} vs {rms}", s.rms);
    let last_above = t
        .iter()
        .zip(&q)
        .rfind(|(_, v)| v.abs() > threshold * peak)
        .map(|(&t, _)| t)
        .unwrap();
    assert_eq!(s.damping_time_s, last_above);
    let period = s.period_s.expect("a period");
    assert!(
        (period - p).abs() <= 1e-9 * p,
        "period {period} s against the exact {p} s"
    );
}

// --- The indicators on constructed signals, against their definitions (docs/model.md §7):
// the cases the machine's run never produces (ties, a band against noise, three crossings
// only, crossings after the damping time, a coordinate that does not move).

fn signal(f: impl Fn(f64) -> f64, dt: f64, n: usize) -> (Vec<f64>, Vec<f64>) {
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    let q = t.iter().map(|&t| f(t)).collect();
    (t, q)
}

/// The zero crossings as docs/model.md §7 defines them, written out here: the linear
/// interpolation between the two samples that straddle zero, counted once the signal has
/// gone past ±band on the other side (never the first side it reaches).
fn reference_crossings(t: &[f64], q: &[f64], band: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let (mut side, mut pending, mut last) = (0, None, None::<(f64, f64)>);
    for (&t, &q) in t.iter().zip(q) {
        if let Some((t0, q0)) = last {
            if q0.signum() != q.signum() || q == 0.0 {
                pending = Some(t0 + (t - t0) * q0 / (q0 - q));
            }
        }
        let now = if q > band {
            1
        } else if q < -band {
            -1
        } else {
            side
        };
        if now != side {
            if side != 0 {
                out.extend(pending.take());
            }
            side = now;
        }
        if q != 0.0 {
            last = Some((t, q));
        }
    }
    out
}

fn reference_period(crossings: &[f64], damping_time: f64) -> Option<f64> {
    let used: Vec<f64> = crossings
        .iter()
        .copied()
        .filter(|&c| c <= damping_time)
        .collect();
    (used.len() >= 3).then(|| 2.0 * (used[used.len() - 1] - used[0]) / (used.len() - 1) as f64)
}

#[test]
fn a_band_against_noise_counts_each_crossing_once_where_it_happens() {
    // A damped sine (curved between samples, so where the interpolation is taken matters)
    // with a ripple at 40× its frequency that crosses zero many times near each true
    // crossing; band 0.2 (of 1) lets only the true crossings count.
    let f = |t: f64| {
        (-0.3 * t).exp() * (2.0 * std::f64::consts::PI * 1.3 * t + 0.4).sin()
            + 0.03 * (2.0 * std::f64::consts::PI * 52.0 * t).sin()
    };
    let (t, q) = signal(f, 0.0011, 6000);
    let band = 0.2;
    let s = excavator_dyn::report::signal_indicators(&t, &q, 0.05, band);
    let crossings = reference_crossings(&t, &q, band);
    let want = reference_period(&crossings, s.damping_time_s).expect("a period");
    let got = s.period_s.expect("a period");
    println!(
        "band {band}: {} crossings, period {got} s (reference {want} s)",
        crossings.len()
    );
    assert!((got - want).abs() <= 1e-12 * want, "{got} vs {want}");
    // The ripple's crossings are not counted: the period is the sine's, 1/1.3 s, to the
    // sampling and the ripple.
    assert!((got - 1.0 / 1.3).abs() < 0.01, "{got}");
    // Without the band the ripple's crossings count and the period is the ripple's.
    let raw = excavator_dyn::report::signal_indicators(&t, &q, 0.05, 0.0);
    let all = reference_crossings(&t, &q, 0.0);
    let raw_want = reference_period(&all, raw.damping_time_s).expect("a period");
    println!(
        "band 0: {} crossings, period {:?} s",
        all.len(),
        raw.period_s
    );
    assert!(
        all.len() > 2 * crossings.len(),
        "{} vs {}",
        all.len(),
        crossings.len()
    );
    assert!((raw.period_s.unwrap() - raw_want).abs() <= 1e-12 * raw_want);
}

#[test]
fn ties_thresholds_and_the_fewest_crossings_follow_the_definitions() {
    // The peak is the first sample of largest |q|: a later tie does not move its time.
    let t = [0.0, 1.0, 2.0, 3.0, 4.0];
    let s = excavator_dyn::report::signal_indicators(&t, &[0.0, 1.0, -1.0, 1.0, 0.5], 0.05, 0.0);
    assert_eq!((s.peak, s.peak_time_s), (1.0, 1.0));
    // The damping time is the last sample strictly above threshold × peak (0.5 × 1 = 0.5,
    // exactly representable): a sample at exactly 0.5 is not above it.
    let s = excavator_dyn::report::signal_indicators(&t, &[1.0, 0.5, 0.25, 0.5, 0.0], 0.5, 0.0);
    assert_eq!(s.damping_time_s, 0.0);
    // Three crossings are the fewest that give a period; two give none.
    let f = |t: f64| (std::f64::consts::PI * t - 0.5).sin(); // zeros at (k π + 0.5)/π
    let (t3, q3) = signal(f, 0.01, 250); // t < 2.5: zeros near 0.16, 1.16 and 2.16
    let c = reference_crossings(&t3, &q3, 0.0);
    assert_eq!(c.len(), 3, "{c:?}");
    let s = excavator_dyn::report::signal_indicators(&t3, &q3, 0.0, 0.0);
    let p = s.period_s.expect("three crossings give a period");
    assert!((p - 2.0).abs() < 1e-3, "{p}");
    let s = excavator_dyn::report::signal_indicators(&t3[..200], &q3[..200], 0.0, 0.0);
    assert_eq!(s.period_s, None, "two crossings give no period");
}

#[test]
fn crossings_after_the_damping_time_do_not_set_the_period() {
    // 2 Hz decaying below 5 % of its peak by t ≈ 3 s, then a residue at 7 Hz: the period
    // is the 2 Hz motion's, not the residue's.
    let f = |t: f64| {
        if t < 3.0 {
            (-t).exp() * (4.0 * std::f64::consts::PI * t + 0.3).sin()
        } else {
            1e-4 * (14.0 * std::f64::consts::PI * t).sin()
        }
    };
    let (t, q) = signal(f, 0.001, 8000);
    let s = excavator_dyn::report::signal_indicators(&t, &q, 0.05, 0.0);
    assert!(s.damping_time_s < 3.0, "{}", s.damping_time_s);
    let p = s.period_s.expect("a period");
    assert!((p - 0.5).abs() < 2e-3, "{p}");
}

#[test]
fn relative_differences_use_the_floor_and_never_divide_by_zero() {
    use excavator_dyn::report::Indicators;
    let names = vec!["a".to_string(), "b".to_string(), "c".to_string()];
    let mut ind = Indicators::new(names, 0.05, true, None);
    // a moves by up to 2, b barely (1e-12), c not at all; the classical solution is off by
    // 1e-6 on a, 1e-13 on b and 3e-14 on c, the direct one by 2e-6 on a only.
    for k in 0..100 {
        let t = k as f64 * 0.01;
        let s = (7.0 * t).sin();
        let exact = [2.0 * s, 1e-12 * s, 0.0];
        let direct = [exact[0] + 2e-6 * s, exact[1], 0.0];
        let classical = [exact[0] - 1e-6 * s, exact[1] + 1e-13 * s, 3e-14 * s];
        ind.push(t, &exact, Some(&direct), &classical);
    }
    let sum = ind.finish();
    let max_a = (0..100)
        .map(|k| (2.0 * (7.0 * k as f64 * 0.01).sin()).abs())
        .fold(0.0, f64::max);
    let max_s = max_a / 2.0;
    let floor = RELATIVE_FLOOR * max_a;
    let close = |got: f64, want: f64| (got - want).abs() <= 1e-9 * want;
    let c = &sum.coordinates;
    // a against its own maximum; b against the floor (its maximum is below it); c has no
    // motion at all, so its difference is taken against the floor too.
    assert!(
        close(c["a"].classical_rel_diff, 1e-6 * max_s / max_a),
        "{:?}",
        c["a"]
    );
    assert!(
        close(c["b"].classical_rel_diff, 1e-13 * max_s / floor),
        "{:?}",
        c["b"]
    );
    assert!(
        close(c["c"].classical_rel_diff, 3e-14 * max_s / floor),
        "{:?}",
        c["c"]
    );
    assert!(close(
        c["a"].crosscheck_rel_diff.unwrap(),
        2e-6 * max_s / max_a
    ));
    assert_eq!(c["b"].crosscheck_rel_diff, Some(0.0));
    assert!(close(sum.classical.max_rel_diff, 1e-13 * max_s / floor));

    // Nothing moves anywhere: no scale at all, the difference is reported as it is.
    let mut ind = Indicators::new(vec!["x".into()], 0.05, false, None);
    for k in 0..10 {
        ind.push(k as f64, &[0.0], None, &[1e-15]);
    }
    let sum = ind.finish();
    assert_eq!(sum.coordinates["x"].classical_rel_diff, 1e-15);
    assert_eq!(sum.coordinates["x"].crosscheck_rel_diff, None);
}

#[test]
fn rest_pressures_keep_the_force_with_the_unloaded_chamber_at_the_base_pressure() {
    use excavator_dyn::assembly::Chamber;
    let chamber = |name: &str, p: f64, area: f64| Chamber {
        name: name.into(),
        coordinate: 3,
        static_pressure_pa: p,
        dp_per_rad: 0.0,
        area_m2: area,
        relief_pa: 35e6,
    };
    let pb = 0.5e6;
    let (a1, a2) = (0.0113, 0.0064);
    // A pushing cylinder (head loaded) and a pulling one (rod loaded).
    for (p1, p2) in [(9e6, 0.0), (0.0, 4e6)] {
        let pair = [chamber("head", p1, a1), chamber("rod", p2, a2)];
        let rest = excavator_dyn::report::rest_pressures(&pair, pb);
        let force = p1 * a1 - p2 * a2;
        let kept = rest[0] * a1 - rest[1] * a2;
        assert!(
            (kept - force).abs() <= 1e-9 * force.abs(),
            "{rest:?}: {kept} vs {force}"
        );
        let unloaded = if force >= 0.0 { rest[1] } else { rest[0] };
        assert_eq!(unloaded, pb, "{rest:?}");
    }
}

/// The default run mirrored (θ̇3(0) = +2 rad/s): in a linear model every deviation changes
/// sign, so the loaded chambers' largest change is now on the low side, and the summary's
/// largest change must come from the minimum. Nothing moving at all (no disturbance): the
/// far track stays at its static reaction, margin 1, no lift-off scale, and every
/// indicator is zero.
#[test]
fn mirrored_and_still_runs_follow_the_same_definitions() {
    let mut req = request();
    req.direct.method = DirectMethod::None;
    req.initial
        .as_mut()
        .unwrap()
        .velocity
        .insert("theta3".into(), 2.0);
    let (events, outcome) = run_request(req.clone());
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    pressures_follow_the_volume_change(&events);
    let sum = summary(&events);
    let head = sum
        .pressures
        .iter()
        .find(|p| p.name == "boom head")
        .unwrap();
    assert!(
        head.static_pa - head.min_pa > head.max_pa - head.static_pa,
        "the boom head's largest change is below its static pressure: {head:?}"
    );

    req.initial.as_mut().unwrap().velocity.clear();
    req.initial.as_mut().unwrap().displacement.clear();
    let (events, outcome) = run_request(req);
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    let sum = summary(&events);
    let st = sum.stability.as_ref().unwrap();
    assert_eq!(st.far_track_min_n, st.far_track_static_n, "{st:?}");
    assert_eq!(
        (st.margin, st.lift_off, st.lift_off_scale),
        (1.0, false, None)
    );
    for (name, c) in &sum.coordinates {
        assert_eq!((c.peak, c.rms, c.period_s), (0.0, 0.0, None), "{name}");
        assert_eq!(c.classical_rel_diff, 0.0, "{name}");
    }
    for p in &sum.pressures {
        assert_eq!(
            (p.min_pa, p.max_pa, p.max_abs_change_pa),
            (p.static_pa, p.static_pa, 0.0)
        );
    }
}

/// Proportional damping (F = αM + βK): the classical modal solution of eq. 18 is then exact,
/// so the reported classical difference is round-off; with the damping made
/// nonproportional it is not (docs/model.md §7).
#[test]
fn classical_difference_is_round_off_exactly_when_damping_is_proportional() {
    let m = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.5]];
    let k = [[60.0, -20.0, 0.0], [-20.0, 50.0, -30.0], [0.0, -30.0, 40.0]];
    let (alpha, beta) = (0.3, 0.004);
    let mut f = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            f[i][j] = alpha * m[i][j] + beta * k[i][j];
        }
    }
    let req = |f: [[f64; 3]; 3]| -> RunRequest {
        serde_json::from_value(serde_json::json!({
            "model": {"kind": "matrices", "coordinates": ["x1", "x2", "x3"], "M": m, "F": f, "K": k},
            "initial": {"displacement": {"x1": 0.01}, "velocity": {"x3": -0.2}},
            "sampling": {"t_end_s": 5.0, "interval_s": 0.01},
            "direct": {"method": "none"}
        }))
        .expect("a request")
    };
    let classical = |req: RunRequest| {
        let (events, outcome) = run_request(req);
        assert_eq!(outcome, Outcome::Completed { verdict: None });
        summary(&events).classical_modal.max_rel_diff
    };
    let proportional = classical(req(f));
    f[0][1] += 0.2;
    f[1][0] += 0.2;
    let not = classical(req(f));
    println!("classical vs exact: proportional {proportional:e}, not {not:e}");
    assert!(proportional < 1e-10, "{proportional:e}");
    assert!(not > 1e-3, "{not:e}");
}
