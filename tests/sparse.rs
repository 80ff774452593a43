//! The sparse (triplet) form of the `matrices` model, large systems end to end, and the
//! per-stage timings of the summary.

mod common;

use common::*;
use excavator_dyn::events::{Event, MODE_SHAPES_REPORTED};
use excavator_dyn::model::matrices::Matrix;
use excavator_dyn::model::{Limits, RunRequest};
use excavator_dyn::pipeline::{self, Outcome};
use serde_json::{json, Value};

/// TWO_DOF with every matrix as triplets; K[0][0] = 40 is sent as 30 + 10 (summed).
const TWO_DOF_TRIPLETS: &str = r#"{
  "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
            "M": {"rows": [0, 1], "cols": [0, 1], "values": [1, 2]},
            "F": {"rows": [0, 0, 1, 1], "cols": [0, 1, 0, 1], "values": [0.4, -0.1, -0.1, 0.3]},
            "K": {"rows": [0, 0, 1, 1, 0], "cols": [0, 1, 0, 1, 0], "values": [30, -10, -10, 20, 10]}},
  "initial": {"displacement": {"x1": 0.01}},
  "sampling": {"t_end_s": 5, "interval_s": 0.01}
}"#;

fn samples(events: &[Event]) -> Vec<(f64, Vec<f64>, Option<Vec<f64>>)> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Sample(s) => Some((s.t, s.exact.clone(), s.direct.clone())),
            _ => None,
        })
        .collect()
}

#[test]
fn triplets_give_the_same_run_as_dense_rows() {
    let (dense, o1) = run_json(TWO_DOF);
    let (sparse, o2) = run_json(TWO_DOF_TRIPLETS);
    assert_eq!(o1, Outcome::Completed { verdict: None });
    assert_eq!(o2, o1);
    let (a, b) = (samples(&dense), samples(&sparse));
    assert_eq!(a.len(), 501);
    // The same matrices, so the same numbers to the last bit.
    assert_eq!(a, b);
}

/// A violation at `pointer` whose detail contains `needle`.
fn assert_violation(json: &str, pointer: &str, needle: &str) {
    let v = violations(json);
    assert!(
        v.iter().any(|(p, d)| p == pointer && d.contains(needle)),
        "expected {pointer} ({needle}), got {v:?}"
    );
}

fn with_k(k: &str) -> String {
    TWO_DOF_TRIPLETS.replace(
        r#""K": {"rows": [0, 0, 1, 1, 0], "cols": [0, 1, 0, 1, 0], "values": [30, -10, -10, 20, 10]}"#,
        &format!(r#""K": {k}"#),
    )
}

#[test]
fn triplet_errors_name_the_entry() {
    assert_violation(
        &with_k(r#"{"rows": [0, 1, 2], "cols": [0, 1, 0], "values": [1, 2, 3]}"#),
        "/model/K/rows/2",
        "out of range",
    );
    assert_violation(
        &with_k(r#"{"rows": [0, 1], "cols": [0, 1, 1], "values": [1, 2]}"#),
        "/model/K/cols",
        "as many entries as values",
    );
    assert_violation(
        &with_k(r#"{"rows": [0, -1], "cols": [0, 1], "values": [1, 2]}"#),
        "/model/K/rows/1",
        "",
    );
    assert_violation(
        &with_k(r#"{"rows": [0], "cols": [0], "values": [1], "size": 2}"#),
        "/model/K/size",
        "unknown field",
    );
    assert_violation(&with_k(r#""dense""#), "/model/K", "a matrix");
    // An asymmetric M given as triplets is refused like a dense one.
    let asym = TWO_DOF_TRIPLETS.replace(
        r#""M": {"rows": [0, 1], "cols": [0, 1], "values": [1, 2]}"#,
        r#""M": {"rows": [0, 1, 0], "cols": [0, 1, 1], "values": [1, 2, 0.5]}"#,
    );
    assert_violation(&asym, "/model/M/0/1", "symmetric");
}

/// A fixed-free chain of n masses with dampers on every third link (non-proportional), as
/// triplets; a unit velocity kick at the middle mass.
fn chain(n: usize, t_end: f64) -> Value {
    let (mut m, mut f, mut k) = (Vec::new(), Vec::new(), Vec::new());
    let push = |t: &mut Vec<(usize, usize, f64)>, i, j, v| t.push((i, j, v));
    for i in 0..n {
        let ki = 2e5 * (1.0 + 0.3 * ((i * 7) % 5) as f64 / 5.0);
        let ci = if i % 3 == 0 { 400.0 } else { 0.0 };
        push(&mut m, i, i, 50.0 * (1.0 + 0.2 * (i % 4) as f64));
        push(&mut k, i, i, ki);
        push(&mut f, i, i, ci);
        if i > 0 {
            // The link between i-1 and i (its stiffness and damper counted at both ends).
            push(&mut k, i - 1, i - 1, ki);
            push(&mut k, i - 1, i, -ki);
            push(&mut k, i, i - 1, -ki);
            push(&mut f, i - 1, i - 1, ci);
            push(&mut f, i - 1, i, -ci);
            push(&mut f, i, i - 1, -ci);
        }
    }
    let triplets = |t: Vec<(usize, usize, f64)>| {
        json!({
            "rows": t.iter().map(|e| e.0).collect::<Vec<_>>(),
            "cols": t.iter().map(|e| e.1).collect::<Vec<_>>(),
            "values": t.iter().map(|e| e.2).collect::<Vec<_>>(),
        })
    };
    let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
    json!({
        "model": {"kind": "matrices", "coordinates": names,
                  "M": triplets(m), "F": triplets(f), "K": triplets(k)},
        "initial": {"velocity": {format!("x{}", n / 2): 1.0}},
        "sampling": {"t_end_s": t_end, "interval_s": 0.005},
        "direct": {"method": "bdf", "rtol": 1e-9, "atol": 1e-12},
        // Every mode (the default above 200 DOF is the lowest 50): the exact reference.
        "modes": "all"
    })
}

#[test]
fn a_300_dof_sparse_chain_runs_end_to_end() {
    let req: RunRequest = serde_json::from_value(chain(300, 0.2)).expect("parses");
    let prepared = pipeline::prepare(req, &Limits::default()).expect("valid");
    let (events, outcome) = pipeline::collect(&prepared, &pipeline::Control::unlimited());
    assert_eq!(outcome, Outcome::Completed { verdict: None });

    let Some(Event::System(system)) = events.get(1) else {
        panic!("second event is not `system`")
    };
    // Above 100 DOF the matrices come back as their non-zeros.
    match &system.m {
        Matrix::Triplets(t) => assert_eq!(t.values.len(), 300),
        other => panic!("M is not sent as triplets: {other:?}"),
    }
    let Some(Event::Modes(modes)) = events.get(2) else {
        panic!("third event is not `modes`")
    };
    assert_eq!(modes.normal.len(), 300);
    assert_eq!(modes.complex.len(), 300);
    for (j, m) in modes.normal.iter().enumerate() {
        let expected = if j < MODE_SHAPES_REPORTED { 300 } else { 0 };
        assert_eq!(m.mode.shape.len(), expected, "shape of mode {j}");
        // Above 100 DOF the shape is not repeated by name.
        assert!(m.shape_by_coordinate.is_empty());
    }

    let s = summary(&events);
    let solver = s.solver.as_ref().expect("direct statistics");
    assert_eq!(solver.linear_solver, "sparse-faer-lu");
    // Against the largest displacement anywhere: coordinates the wave has barely reached
    // are at the atol level and make the per-coordinate cross-check figure large.
    let (mut diff, mut scale) = (0.0_f64, 0.0_f64);
    for (_, exact, direct) in samples(&events) {
        let direct = direct.expect("direct samples");
        for (e, d) in exact.iter().zip(&direct) {
            diff = diff.max((e - d).abs());
            scale = scale.max(e.abs());
        }
    }
    println!(
        "300-DOF chain: direct vs exact {:.2e} of the largest displacement; timings {:?}",
        diff / scale,
        s.timings
    );
    assert!(diff / scale < 1e-6, "direct vs exact {:e}", diff / scale);
}

/// A run on the partial path never needs M, F, K densely: above 200 DOF the system is
/// validated and held by its non-zeros only, and its direct solution is the one the dense
/// copies gave ("all" modes keep them).
#[test]
fn partial_runs_keep_no_dense_copies() {
    let all: RunRequest = serde_json::from_value(chain(300, 0.1)).expect("parses");
    let mut partial = chain(300, 0.1);
    partial["modes"] = json!({"count": 20});
    let partial: RunRequest = serde_json::from_value(partial).expect("parses");
    let dense = pipeline::prepare(all, &Limits::default()).expect("valid");
    let sparse = pipeline::prepare(partial, &Limits::default()).expect("valid");
    assert!(dense.assembled.system.has_dense());
    assert!(!sparse.assembled.system.has_dense());
    assert_eq!(sparse.assembled.system.m.len(), 0, "no n × n copy");
    let run = |p: &pipeline::Prepared| {
        let (events, outcome) = pipeline::collect(p, &pipeline::Control::unlimited());
        assert_eq!(outcome, Outcome::Completed { verdict: None });
        samples(&events)
            .into_iter()
            .map(|(_, _, d)| d.expect("direct samples"))
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(&dense), run(&sparse));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        for (u, v) in x.iter().zip(y) {
            assert!((u - v).abs() <= 1e-12 * u.abs().max(1e-9), "{u} vs {v}");
        }
    }
}

/// Where the time went, checked by what ran, not by how long it took: every stage that did
/// work has a clock reading, a stage that did not run reads exactly 0, and the stages,
/// being disjoint intervals inside the run, sum to no more than its wall time.
#[test]
fn timings_account_for_the_run() {
    let direct = |method: &str| {
        let mut req: serde_json::Value = serde_json::from_str(TWO_DOF).unwrap();
        req["direct"] = serde_json::json!({ "method": method });
        let (events, _) = run_json(&req.to_string());
        summary(&events).clone()
    };
    for (method, ran) in [("bdf", true), ("none", false)] {
        let s = direct(method);
        let t = &s.timings;
        let stages = [
            ("normal_modes_s", t.normal_modes_s),
            ("complex_modes_s", t.complex_modes_s),
            ("exact_setup_s", t.exact_setup_s),
            ("exact_sampling_s", t.exact_sampling_s),
            ("classical_s", t.classical_s),
            ("indicators_s", t.indicators_s),
            ("output_s", t.output_s),
        ];
        for (name, v) in stages {
            assert!(
                v > 0.0,
                "{method}: {name} = {v}: the stage ran but was not timed"
            );
        }
        assert!(t.assembly_s > 0.0, "{t:?}");
        assert_eq!(t.direct_s > 0.0, ran, "{method}: direct_s = {}", t.direct_s);
        if !ran {
            assert_eq!(t.direct_s, 0.0);
        }
        // The run's own stages follow one another; the direct integration runs beside them
        // on its own thread (`Timings`: the stages with it can add up to more than the wall
        // time), so it is bounded by the wall time on its own.
        let bound = s.wall_time_s * 1.001 + 1e-6;
        let sum: f64 = stages.iter().map(|(_, v)| v).sum::<f64>();
        assert!(
            sum <= bound,
            "{method}: stages {sum} s > wall time {} s",
            s.wall_time_s
        );
        assert!(
            t.direct_s <= bound,
            "{method}: direct_s {} s > wall time {} s",
            t.direct_s,
            s.wall_time_s
        );
    }
}
