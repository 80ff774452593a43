//! The truncated modal solution (the lowest k modes, `modes: {"count": k}`) through the
//! pipeline: it converges to the exact (all-modes) solution as k grows, it reports what the
//! modes leave out of the initial state, and bad selections are refused with pointers.

mod common;

use excavator_dyn::events::{Event, ModesEvent};
use excavator_dyn::pipeline::Outcome;
use excavator_dyn::solutions::exact::ExactMethod;
use serde_json::json;

/// A fixed-free chain of n masses (non-proportional damping) with a smooth initial
/// displacement and a velocity kick, as a `matrices` request in triplet form.
fn chain_request(n: usize, modes: serde_json::Value) -> String {
    chain_request_with(n, modes, json!({"method": "none"}), 1.0)
}

fn chain_request_with(
    n: usize,
    modes: serde_json::Value,
    direct: serde_json::Value,
    t_end: f64,
) -> String {
    let (mut mr, mut mc, mut mv) = (vec![], vec![], vec![]);
    let (mut kr, mut kc, mut kv) = (vec![], vec![], vec![]);
    let (mut fr, mut fc, mut fv) = (vec![], vec![], vec![]);
    let push = |r: &mut Vec<usize>, c: &mut Vec<usize>, v: &mut Vec<f64>, i, j, x| {
        r.push(i);
        c.push(j);
        v.push(x);
    };
    for i in 0..n {
        push(
            &mut mr,
            &mut mc,
            &mut mv,
            i,
            i,
            50.0 * (1.0 + 0.3 * (i as f64).sin()),
        );
        let ks = 2.0e5 * (1.0 + 0.2 * (1.7 * i as f64).cos());
        let cs = if i % 3 == 0 { 60.0 } else { 5.0 };
        // Spring and damper between i − 1 (or ground) and i.
        push(&mut kr, &mut kc, &mut kv, i, i, ks);
        push(&mut fr, &mut fc, &mut fv, i, i, cs);
        if i > 0 {
            push(&mut kr, &mut kc, &mut kv, i - 1, i - 1, ks);
            push(&mut kr, &mut kc, &mut kv, i - 1, i, -ks);
            push(&mut kr, &mut kc, &mut kv, i, i - 1, -ks);
            push(&mut fr, &mut fc, &mut fv, i - 1, i - 1, cs);
            push(&mut fr, &mut fc, &mut fv, i - 1, i, -cs);
            push(&mut fr, &mut fc, &mut fv, i, i - 1, -cs);
        }
    }
    let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
    let displacement: serde_json::Map<String, serde_json::Value> = (0..n)
        .map(|i| {
            let s = (i as f64 + 1.0) / n as f64;
            (names[i].clone(), json!(1e-3 * (1.2 * s).sin()))
        })
        .collect();
    let mut req = json!({
        "model": {"kind": "matrices", "coordinates": names,
                  "M": {"rows": mr, "cols": mc, "values": mv},
                  "F": {"rows": fr, "cols": fc, "values": fv},
                  "K": {"rows": kr, "cols": kc, "values": kv}},
        "initial": {"displacement": displacement, "velocity": {"x10": 0.002}},
        "sampling": {"t_end_s": t_end, "interval_s": 0.01},
        "direct": direct
    });
    if !modes.is_null() {
        req["modes"] = modes;
    }
    req.to_string()
}

fn exact_samples(events: &[Event]) -> Vec<Vec<f64>> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Sample(s) => Some(s.exact.clone()),
            _ => None,
        })
        .collect()
}

fn modes_event(events: &[Event]) -> &ModesEvent {
    events
        .iter()
        .find_map(|e| match e {
            Event::Modes(m) => Some(m),
            _ => None,
        })
        .expect("a modes event")
}

/// max |q − q_ref| / max |q_ref| over every sample and coordinate.
fn rel_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    diff / scale
}

#[test]
fn truncated_modal_converges_to_exact_as_k_grows() {
    let n = 150;
    let (events, outcome) = common::run_json(&chain_request(n, json!("all")));
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    assert_eq!(modes_event(&events).exact_method, ExactMethod::ComplexModes);
    assert!(modes_event(&events).partial.is_none());
    let reference = exact_samples(&events);
    let mut last = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for k in [5, 20, 60, 120, 149] {
        let (events, outcome) = common::run_json(&chain_request(n, json!({"count": k})));
        assert_eq!(outcome, Outcome::Completed { verdict: None }, "k = {k}");
        let modes = modes_event(&events);
        assert_eq!(modes.exact_method, ExactMethod::TruncatedModal);
        assert_eq!(modes.normal.len(), k);
        let partial = modes.partial.as_ref().expect("partial path");
        assert_eq!((partial.count, partial.dofs), (k, n));
        assert!(partial.max_normal_residual < 1e-10, "{partial:?}");
        let tr = modes.truncation.as_ref().expect("truncation");
        let err = rel_diff(&exact_samples(&events), &reference);
        println!(
            "k = {k:3}: error {err:.3e}, residual q0 {:.3e}, v0 {:.3e}, complex {:.1e}",
            tr.displacement_residual, tr.velocity_residual, partial.max_complex_residual
        );
        assert!(
            err < last.0,
            "k = {k}: error {err:e} did not fall below {:e}",
            last.0
        );
        assert!(tr.displacement_residual <= last.1 && tr.velocity_residual <= last.2);
        last = (err, tr.displacement_residual, tr.velocity_residual);
    }
    // With all but one mode the truncated solution is the exact one to a few 1e-4 at most.
    assert!(last.0 < 1e-2, "k = n − 1: {:e}", last.0);
}

#[test]
fn default_selection_follows_the_size() {
    // Up to 200 DOF every mode; above, the lowest 50.
    let (events, _) = common::run_json(&chain_request(200, serde_json::Value::Null));
    assert!(modes_event(&events).partial.is_none());
    let (events, outcome) = common::run_json(&chain_request(201, serde_json::Value::Null));
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    let m = modes_event(&events);
    assert_eq!(m.normal.len(), 50);
    assert_eq!(m.exact_method, ExactMethod::TruncatedModal);
    // A count of n is every mode.
    let (events, _) = common::run_json(&chain_request(30, json!({"count": 30})));
    assert!(modes_event(&events).partial.is_none());
}

#[test]
fn bad_selections_are_refused_with_pointers() {
    for (modes, pointer) in [
        (json!({"count": 0}), "/modes/count"),
        (json!({"count": 31}), "/modes/count"),
    ] {
        let v = common::violations(&chain_request(30, modes));
        assert_eq!(v[0].0, pointer, "{v:?}");
    }
    for bad in [json!("some"), json!({"count": 3, "extra": 1}), json!(5)] {
        let v = common::violations(&chain_request(30, bad.clone()));
        assert!(v[0].0.starts_with("/modes"), "{bad}: {v:?}");
    }
}

#[test]
fn the_excavator_runs_on_partial_modes_too() {
    let mut req = excavator_dyn::examples::default_request(80.0);
    req.modes = Some(excavator_dyn::model::ModesSelection::Lowest(
        excavator_dyn::model::ModeCount { count: 4 },
    ));
    let (events, outcome) = common::run_request(req);
    assert!(matches!(outcome, Outcome::Completed { .. }), "{outcome:?}");
    let m = modes_event(&events);
    assert_eq!(m.normal.len(), 4);
    assert!(m.complex.iter().all(|c| c.mode.residual.is_some()));
}

/// Peak resident set size of this process [bytes] (Linux: VmHWM).
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn a_20000_dof_run_holds_no_dense_matrix() {
    // Sparse only: no n × n array anywhere (one would be 3.2 GB); the truncated modal
    // solution on 50 modes and the sparse generalized-α cross-check, streamed.
    let n = 20_000;
    let json = chain_request_with(
        n,
        json!({"count": 50}),
        json!({"method": "generalized-alpha", "rho_inf": 1.0}),
        0.2,
    );
    let prepared = excavator_dyn::pipeline::prepare_bytes(
        json.as_bytes(),
        &excavator_dyn::model::Limits::default(),
    )
    .expect("valid");
    let sys = &prepared.assembled.system;
    assert!(!sys.has_dense());
    assert_eq!((sys.m.nrows(), sys.k.ncols()), (0, 0));
    let mut samples = 0usize;
    let mut summary = None;
    let outcome = prepared.run(&excavator_dyn::pipeline::Control::unlimited(), &mut |e| {
        match e {
            Event::Sample(s) => {
                assert_eq!(s.exact.len(), n);
                samples += 1;
            }
            Event::Summary(s) => summary = Some(s),
            _ => {}
        }
        std::ops::ControlFlow::Continue(())
    });
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    assert_eq!(samples, 21);
    let s = summary.expect("summary");
    let solver = s.solver.as_ref().expect("direct stats");
    assert_eq!(solver.linear_solver, "sparse-faer-lu");
    let diff = s.crosscheck.as_ref().expect("crosscheck").max_rel_diff;
    println!(
        "20000 DOF: wall {:.2} s, truncated vs direct {diff:.3e}",
        s.wall_time_s
    );
    assert!(diff.is_finite());
    if let Some(peak) = peak_rss_bytes() {
        println!("peak RSS {:.0} MiB", peak as f64 / (1 << 20) as f64);
        assert!(peak < 1 << 30, "peak RSS {peak} bytes");
    }
}
