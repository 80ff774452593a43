//! The paper's findings on the default machine (docs/model.md §9; Janošević et al. 2018, §4.1)
//! and the cross-check of every direct method against the exact modal solution.

mod common;

use common::*;
use excavator_dyn::events::{Event, ModesEvent, SummaryEvent};
use excavator_dyn::examples::default_request;
use excavator_dyn::model::DirectMethod;

fn default_run(temperature_c: f64, method: DirectMethod, rtol: f64) -> Vec<Event> {
    let mut req = default_request(temperature_c);
    req.direct.method = method;
    req.direct.rtol = rtol;
    req.direct.atol = rtol * 1e-2;
    run_request(req).0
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

fn crosscheck(s: &SummaryEvent) -> f64 {
    s.crosscheck.as_ref().expect("direct ran").max_rel_diff
}

#[test]
fn damping_time_is_about_four_seconds_at_80c() {
    let events = default_run(80.0, DirectMethod::None, 1e-8);
    let s = summary(&events);
    let dt = |c: &str| s.coordinates[c].damping_time_s.expect("damped within 10 s");
    for c in ["theta0", "theta1", "theta3", "theta4"] {
        // Paper §4.1: "approximately the same and it amounts to 4 s".
        assert!(
            (3.0..=5.0).contains(&dt(c)),
            "{c}: damping time {} s",
            dt(c)
        );
    }
    // "Only the generalized boom coordinate … has a longer damping period": the linear model
    // does not reproduce that, and cannot. After the first second only the boom mode is left
    // (2.68 Hz, ζ = 0.0455: decay rate ζω = 0.77 1/s; the stick and bucket modes, ζ ≥ 0.16
    // at 12-17 Hz, have died out), so θ0, θ1, θ3 are each a fixed multiple of one decaying
    // cosine; each one's peak falls on the same first crest of that mode (0.09-0.095 s), so
    // |q|/peak is nearly the same function of time for all three and their last sample above
    // 5 % is the same: 3.855 s (sample 771 at 5 ms). θ4's peak holds more of the stick mode:
    // its last exceedance is one sample earlier.
    for c in ["theta0", "theta1", "theta3"] {
        assert_eq!(dt(c), 3.855, "{c}");
    }
    assert_eq!(dt("theta4"), 3.85);
}

#[test]
fn hotter_oil_gives_longer_periods_and_larger_amplitudes() {
    let cold = default_run(80.0, DirectMethod::None, 1e-8);
    let hot = default_run(90.0, DirectMethod::None, 1e-8);
    let (c, h) = (summary(&cold), summary(&hot));
    for name in ["theta0", "theta1", "theta3", "theta4"] {
        let (pc, ph) = (
            c.coordinates[name].period_s.expect("oscillates at 80 °C"),
            h.coordinates[name].period_s.expect("oscillates at 90 °C"),
        );
        assert!(
            ph > pc,
            "{name}: period {ph} s at 90 °C not above {pc} s at 80 °C"
        );
        let (rc, rh) = (c.coordinates[name].rms, h.coordinates[name].rms);
        assert!(rh > rc, "{name}: RMS {rh} at 90 °C not above {rc} at 80 °C");
    }
}

#[test]
fn default_machine_is_damped_at_both_temperatures() {
    for t in [80.0, 90.0] {
        let events = default_run(t, DirectMethod::None, 1e-8);
        let m = modes(&events);
        assert!(m.stable, "{t} °C: not every Re λ < 0");
        assert!(m.complex.iter().all(|c| c.mode.re < 0.0));
    }
}

/// docs/model.md §9.7: with the paper's disturbance (θ̇3 = −2 rad/s) the far track lifts off
/// in this linear model: stopping a manipulator with ~1.3·10⁵ N·m·s
/// of angular momentum in a quarter of the 0.37 s boom period takes a ground moment of
/// ~2 MN·m, while the far track carries 60 kN statically. What this test holds instead: the
/// lift-off flag agrees with the margin, and — the response being linear in the initial
/// state — the reported `lift_off_scale` is exactly the disturbance at which the far track
/// just unloads (5 % below it: still down; 5 % above: lifted).
#[test]
fn lift_off_scale_separates_lifting_from_holding_disturbances() {
    let events = default_run(80.0, DirectMethod::None, 1e-8);
    let st = summary(&events).stability.clone().expect("excavator");
    assert_eq!(st.lift_off, st.margin <= 0.0);
    let scale = st.lift_off_scale.expect("the far track unloads");
    assert!(scale > 0.0 && scale < 1.0, "scale {scale}");
    for (factor, lifts) in [(0.95, false), (1.05, true)] {
        let mut req = default_request(80.0);
        req.direct.method = DirectMethod::None;
        let ic = req.initial.get_or_insert_with(Default::default);
        ic.velocity.insert("theta3".into(), -2.0 * scale * factor);
        let s = summary(&run_request(req).0)
            .stability
            .clone()
            .expect("excavator");
        assert_eq!(s.lift_off, lifts, "factor {factor}: margin {}", s.margin);
        // Linear response: the margin moves as 1 − factor·(1 − margin at scale 1 ⇒ 0).
        assert!(
            (s.margin - (1.0 - factor)).abs() < 1e-6,
            "margin {}",
            s.margin
        );
    }
}

#[test]
fn bdf_at_rtol_1e8_agrees_with_exact_within_1e5() {
    let events = default_run(80.0, DirectMethod::Bdf, 1e-8);
    let d = crosscheck(summary(&events));
    assert!(d <= 1e-5, "bdf rtol 1e-8: {d}");
}

#[test]
fn every_diffsol_method_at_rtol_1e10_agrees_within_1e6() {
    for m in [
        DirectMethod::Bdf,
        DirectMethod::TrBdf2,
        DirectMethod::Esdirk34,
    ] {
        let events = default_run(80.0, m, 1e-10);
        let d = crosscheck(summary(&events));
        assert!(d <= 1e-6, "{} rtol 1e-10: {d}", m.name());
    }
}

#[test]
fn generalized_alpha_converges_at_second_order_on_the_default_machine() {
    let mut errs = Vec::new();
    for step in [1e-3, 5e-4, 2.5e-4] {
        let mut req = default_request(80.0);
        req.sampling.t_end_s = 2.0;
        req.direct.method = DirectMethod::GeneralizedAlpha;
        req.direct.step_s = Some(step);
        let events = run_request(req).0;
        errs.push(crosscheck(summary(&events)));
    }
    for w in errs.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (3.2..=4.8).contains(&ratio),
            "error ratio {ratio} ({errs:?})"
        );
    }
}
