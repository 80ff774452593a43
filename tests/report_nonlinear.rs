//! The nonlinear model's indicators (src/report/nonlinear.rs, docs/model.md §10) against
//! their definitions, on constructed sequences of observations whose answers are known in
//! closed form: a far-track contact function linear between steps (lift-off and touch-down
//! at exact times), the first tipped step, Housner's energy margin, trapezoidal cavitation
//! time, relief volume and stop contact time, the per-coordinate differences with their
//! floor, and the notes. The long runs of tests/nonlinear.rs check the same numbers on the
//! real machine; these run in microseconds and fail at the first wrong term.

use excavator_dyn::assembly::nonlinear::{Observation, NCH, NQ};
use excavator_dyn::report::nonlinear::{NonlinearIndicators, NonlinearSetup, MAX_INTERVALS};
use excavator_dyn::report::RELATIVE_FLOOR;
use excavator_dyn::solutions::nonlinear::NonlinearSolverStats;

/// Ground stiffness under the far track [N/m].
const K_FAR: f64 = 1e8;
const WEIGHT: f64 = 1.6e5;

fn setup(rest_is_equilibrium: bool) -> NonlinearSetup {
    NonlinearSetup {
        coordinates: ["theta0", "theta1", "theta2", "theta3"]
            .map(String::from)
            .to_vec(),
        chambers: (0..NCH)
            .map(|j| (format!("chamber {j}"), 1e6 * (j + 1) as f64, Some(30e6)))
            .collect(),
        cylinders: ["boom", "stick", "bucket"].map(String::from).to_vec(),
        weight_n: WEIGHT,
        far_stiffness_n_per_m: K_FAR,
        rest_is_equilibrium,
    }
}

/// An observation with the far track's contact function g [m]: the reaction K g while
/// g > 0, the clearance −g once lifted; nothing else happening.
fn observation(g: f64) -> Observation {
    Observation {
        q: [0.0; NQ],
        near_track_n: 1e5,
        far_track_n: (K_FAR * g).max(0.0),
        far_penetration_m: g,
        pressures_pa: [1e6; NCH],
        relief_flows_m3_s: [0.0; NCH],
        cavitating: [false; NCH],
        stop_forces_n: [0.0; 3],
        mass_centre: [0.5, 1.0],
        tipping_edge: [1.5, -0.5],
        kinetic_j: 0.0,
        potential_j: 0.0,
    }
}

fn finish(ind: NonlinearIndicators) -> excavator_dyn::events::NonlinearSummary {
    ind.finish(
        None,
        1e-6,
        NonlinearSolverStats::default(),
        NonlinearSolverStats::default(),
    )
}

fn close(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol,
        "{what}: {got} against {want} (allowed {tol:e})"
    );
}

#[test]
fn lift_off_and_touch_down_are_placed_where_the_contact_function_crosses_zero() {
    // g(t) = 4 mm (1 − t) up to t = 1.5, 4 mm (t − 2) after: linear on every step (the
    // kink falls on a step), zero at t = 1 and t = 2, lowest at 1.5 (2 mm of lift). The
    // steps (0.3 s) straddle both crossings, so only interpolation finds 1 and 2.
    let g = |t: f64| 0.004 * if t <= 1.5 { 1.0 - t } else { t - 2.0 };
    let mut ind = NonlinearIndicators::new(setup(true));
    let mut near_max: f64 = 0.0;
    let mut tilt_max: f64 = 0.0;
    for k in 0..9 {
        let t = 0.3 * k as f64;
        let mut o = observation(g(t));
        o.near_track_n = 1e5 * (1.0 + (2.0 * t).sin());
        o.q[2] = 0.01 * (3.0 * t).cos();
        near_max = near_max.max(o.near_track_n);
        tilt_max = tilt_max.max(o.q[2].abs());
        ind.on_step(t, &o);
    }
    let s = finish(ind);
    assert!(s.lift_off);
    assert_eq!(s.lift_off_intervals.len(), 1, "{:?}", s.lift_off_intervals);
    let iv = &s.lift_off_intervals[0];
    close("lift-off", iv.start_s, 1.0, 1e-12);
    close("touch-down", iv.end_s.expect("landed"), 2.0, 1e-12);
    close("interval's lift", iv.max_lift_m, 0.002, 1e-15);
    close("max lift", s.max_lift_m, 0.002, 1e-15);
    assert_eq!(s.far_track_min_n, 0.0);
    close("near track max", s.near_track_max_n, near_max, 0.0);
    close("max tilt", s.max_tilt_rad, tilt_max, 0.0);
    assert!(!s.tipped && s.tipping_time_s.is_none());
    // Every interval is listed: no note says otherwise; only the slew note is there.
    assert_eq!(s.notes.len(), 1, "{:?}", s.notes);
    assert!(s.notes[0].starts_with("slew (theta2)"));
    // No lift-off: the far track's minimum is its smallest reaction.
    let mut ind = NonlinearIndicators::new(setup(true));
    for k in 0..5 {
        ind.on_step(k as f64, &observation(0.001 * (5 - k) as f64));
    }
    let s = finish(ind);
    assert!(!s.lift_off && s.lift_off_intervals.is_empty() && s.max_lift_m == 0.0);
    close("far track min", s.far_track_min_n, K_FAR * 0.001, 1e-6);
}

#[test]
fn an_interval_still_open_at_the_end_and_a_machine_lifted_from_the_start() {
    let mut ind = NonlinearIndicators::new(setup(false));
    for k in 0..4 {
        ind.on_step(k as f64, &observation(-0.001 * (k + 1) as f64));
    }
    let s = ind.finish(
        Some(3.0),
        1e-6,
        NonlinearSolverStats::default(),
        NonlinearSolverStats::default(),
    );
    assert_eq!(s.lift_off_intervals.len(), 1);
    let iv = &s.lift_off_intervals[0];
    assert_eq!((iv.start_s, iv.end_s), (0.0, None));
    close("lift", iv.max_lift_m, 0.004, 1e-15);
    assert!(!s.rest_is_equilibrium);
    assert_eq!(s.integration_ended_s, Some(3.0));
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("carries nothing at rest")),
        "{:?}",
        s.notes
    );
    assert!(
        s.notes
            .iter()
            .any(|n| n.contains("lies over at t = 3.000 s")),
        "{:?}",
        s.notes
    );
}

#[test]
fn at_most_max_intervals_are_listed_and_the_rest_are_counted() {
    let mut ind = NonlinearIndicators::new(setup(true));
    let n = MAX_INTERVALS + 1;
    for k in 0..=2 * n {
        // Contact on even steps, lifted on odd ones: n intervals.
        let g = if k % 2 == 0 { 0.001 } else { -0.001 };
        ind.on_step(k as f64, &observation(g));
    }
    let s = finish(ind);
    assert_eq!(s.lift_off_intervals.len(), MAX_INTERVALS);
    let note = format!("{n} lift-off intervals, the first {MAX_INTERVALS} listed");
    assert!(s.notes.contains(&note), "{:?}", s.notes);
    // g ±1 mm between steps 1 s apart: each crossing halfway.
    close("first start", s.lift_off_intervals[0].start_s, 0.5, 1e-12);
    close(
        "first end",
        s.lift_off_intervals[0].end_s.unwrap(),
        1.5,
        1e-12,
    );
}

#[test]
fn tipping_is_the_first_step_past_the_line_and_the_energy_margin_is_housners() {
    let mut ind = NonlinearIndicators::new(setup(true));
    let edge = [1.5, -0.5];
    let mut margin = f64::INFINITY;
    let mut first_tipped = None;
    for k in 0..8 {
        let t = 0.1 * k as f64;
        // Lifted from step 2; the mass centre moves out past the edge at step 5.
        let mut o = observation(if k >= 2 { -0.01 * k as f64 } else { 0.001 });
        o.mass_centre = [0.9 + 0.15 * k as f64, 1.0 - 0.02 * k as f64];
        o.tipping_edge = edge;
        o.kinetic_j = 5e3 * (1.0 + k as f64);
        // W (R − Δz) − T: the lift of the mass centre to the top of its arc about the edge,
        // less the kinetic energy.
        let (dx, dz) = (o.mass_centre[0] - edge[0], o.mass_centre[1] - edge[1]);
        margin = margin.min(WEIGHT * ((dx * dx + dz * dz).sqrt() - dz) - o.kinetic_j);
        if first_tipped.is_none() && k >= 2 && dx >= 0.0 {
            first_tipped = Some(t);
        }
        ind.on_step(t, &o);
    }
    let s = finish(ind);
    assert!(s.tipped);
    assert_eq!(first_tipped, Some(0.4));
    close("tipping time", s.tipping_time_s.unwrap(), 0.4, 1e-12);
    close(
        "energy margin",
        s.energy_margin_to_tipping_j,
        margin,
        1e-9 * margin.abs(),
    );
}

#[test]
fn chamber_times_and_volumes_are_trapezoids_over_the_steps() {
    let mut ind = NonlinearIndicators::new(setup(true));
    // Steps at 0, 0.5, 1, 1.5 s. Chamber 1 cavitates at steps 1 and 2 (time: ¼ + ½ + ¼ =
    // 1 s); chamber 4's relief flow is 2t m³/s (volume ∫0..1.5 = 2.25 m³, exact for a
    // trapezoid); the stick's stop carries 1, 3, 0, 0 MN (contact ½ + ¼ = 0.75 s).
    let stick = [1e6, 3e6, 0.0, 0.0];
    for (k, stick) in stick.into_iter().enumerate() {
        let t = 0.5 * k as f64;
        let mut o = observation(0.001);
        o.cavitating[1] = k == 1 || k == 2;
        o.relief_flows_m3_s[4] = 2.0 * t;
        o.stop_forces_n[1] = stick;
        for j in 0..NCH {
            o.pressures_pa[j] = 1e6 * (j as f64 + 1.0) * (1.0 + 0.3 * (t + j as f64).sin());
        }
        ind.on_step(t, &o);
    }
    let s = finish(ind);
    for (j, c) in s.chambers.iter().enumerate() {
        let p: Vec<f64> = (0..4)
            .map(|k| 1e6 * (j as f64 + 1.0) * (1.0 + 0.3 * (0.5 * k as f64 + j as f64).sin()))
            .collect();
        close(
            "min pressure",
            c.min_pa,
            p.iter().copied().fold(f64::INFINITY, f64::min),
            0.0,
        );
        close(
            "max pressure",
            c.max_pa,
            p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            0.0,
        );
        assert_eq!(c.name, format!("chamber {j}"));
        close("static pressure", c.static_pa, 1e6 * (j + 1) as f64, 0.0);
        assert_eq!(c.relief_pa, Some(30e6));
        close(
            "cavitation time",
            c.cavitation_s,
            if j == 1 { 1.0 } else { 0.0 },
            1e-12,
        );
        close(
            "relief volume",
            c.relief_volume_m3,
            if j == 4 { 2.25 } else { 0.0 },
            1e-12,
        );
    }
    let stops: Vec<(f64, f64)> = s
        .end_stops
        .iter()
        .map(|e| (e.contact_s, e.max_force_n))
        .collect();
    assert_eq!(stops, vec![(0.0, 0.0), (0.75, 3e6), (0.0, 0.0)]);
    assert_eq!(s.end_stops[1].name, "stick");
}

#[test]
fn differences_are_relative_to_the_reference_peak_with_a_floor() {
    let mut ind = NonlinearIndicators::new(setup(true));
    // Nonlinear a, linear b: θ0 differs by at most 0.3 against a peak of 2 (0.15); θ1 is
    // exactly equal; θ2 (slew) differs but is left out; θ3's reference is 1e-12 of the
    // largest peak, so the floor 1e-8 × 2 scales it.
    let a = [
        [1.0, 0.5, 9.0, 1e-12],
        [-2.3, -0.5, 9.0, 3e-12],
        [0.1, 0.0, 9.0, 0.0],
    ];
    let b = [
        [1.2, 0.5, 0.0, 1e-12],
        [-2.0, -0.5, 0.0, 1e-12],
        [0.0, 0.0, 0.0, 0.0],
    ];
    // The tighter run reached only the first two samples.
    let tight = [[1.0, 0.25, 0.0, 1e-12], [-2.2, -0.5, 0.0, 3e-12]];
    for k in 0..3 {
        ind.on_sample(&a[k], &b[k], tight.get(k).map(|x| &x[..]));
    }
    let s = finish(ind);
    let v = &s.vs_linear.coordinates;
    assert!(!v.contains_key("theta2") && !s.crosscheck.coordinates.contains_key("theta2"));
    close("theta0 vs linear", v["theta0"], 0.3 / 2.0, 1e-15);
    assert_eq!(v["theta1"], 0.0);
    close(
        "theta3 vs linear",
        v["theta3"],
        2e-12 / (RELATIVE_FLOOR * 2.0),
        1e-12,
    );
    close("worst vs linear", s.vs_linear.max_rel_diff, 0.15, 1e-15);
    let c = &s.crosscheck.coordinates;
    close("theta0 crosscheck", c["theta0"], 0.1 / 2.2, 1e-15);
    close("theta1 crosscheck", c["theta1"], 0.25 / 0.5, 1e-15);
    assert_eq!(c["theta3"], 0.0);
    close("worst crosscheck", s.crosscheck.max_rel_diff, 0.5, 1e-15);
    assert!(s.crosscheck.note.contains("rtol = 1e-6") && s.crosscheck.note.contains("1e-8"));
}

#[test]
fn a_coordinate_whose_reference_is_zero_throughout_reports_its_absolute_difference() {
    // Every reference zero: no peak to scale by and no floor; the difference is reported
    // as it is (not 0/0).
    let mut ind = NonlinearIndicators::new(setup(true));
    for k in 0..3 {
        let a = [0.5 * k as f64, 0.0, 0.0, 0.0];
        ind.on_sample(&a, &[0.0; 4], Some(&[0.0; 4]));
    }
    let s = finish(ind);
    assert_eq!(s.vs_linear.coordinates["theta0"], 1.0);
    assert_eq!(s.vs_linear.coordinates["theta1"], 0.0);
    assert_eq!(s.crosscheck.max_rel_diff, 1.0);
}
