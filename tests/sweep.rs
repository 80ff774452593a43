//! Sweeps: the paper's temperature study and its trend, shards, and validation.

use excavator_dyn::model::Limits;
use excavator_dyn::pipeline::Control;
use excavator_dyn::sweep::{self, Shard, SweepEvent};
use std::ops::ControlFlow;

const OIL_SWEEP: &str = include_str!("../api/examples/sweep-oil-temperature.json");

fn run(bytes: &[u8], shard: Option<Shard>) -> Vec<SweepEvent> {
    let prepared = sweep::prepare(bytes, &Limits::default(), shard).expect("valid sweep");
    let mut out = Vec::new();
    prepared.run(2, &Control::unlimited(), &mut |e| {
        out.push(e);
        ControlFlow::Continue(())
    });
    out
}

fn cases(events: &[SweepEvent]) -> Vec<&sweep::CaseEvent> {
    let mut c: Vec<_> = events
        .iter()
        .filter_map(|e| match e {
            SweepEvent::Case(c) => Some(&**c),
            _ => None,
        })
        .collect();
    c.sort_by_key(|c| c.index);
    c
}

#[test]
fn boom_period_and_peak_grow_with_oil_temperature() {
    let events = run(OIL_SWEEP.as_bytes(), None);
    let cases = cases(&events);
    assert_eq!(cases.len(), 9, "60 … 100 °C in 5 K steps");
    let boom: Vec<(f64, f64)> = cases
        .iter()
        .map(|c| {
            let mode = c
                .modes
                .iter()
                .find(|m| m.dominant_coordinate == 3 && m.period_s.is_some())
                .expect("a boom mode");
            (mode.period_s.unwrap(), c.summary.coordinates["theta3"].peak)
        })
        .collect();
    for w in boom.windows(2) {
        assert!(w[1].0 > w[0].0, "boom period must grow: {boom:?}");
        assert!(w[1].1 > w[0].1, "boom peak must grow: {boom:?}");
    }
    assert!(matches!(events.last(), Some(SweepEvent::SweepSummary(s)) if s.cases == 9));
}

#[test]
fn shards_concatenate_to_the_whole() {
    let whole = run(OIL_SWEEP.as_bytes(), None);
    let mut joined = Vec::new();
    for i in 0..4 {
        let part = run(OIL_SWEEP.as_bytes(), Some(Shard { index: i, count: 4 }));
        for c in cases(&part) {
            assert_eq!(c.index % 4, i);
            joined.push(c.clone());
        }
    }
    joined.sort_by_key(|c| c.index);
    let whole: Vec<_> = cases(&whole).into_iter().cloned().collect();
    assert_eq!(joined.len(), whole.len());
    for (a, b) in joined.iter().zip(&whole) {
        assert_eq!(a.index, b.index);
        assert_eq!(a.values, b.values);
        assert_eq!(a.modes, b.modes);
    }
}

#[test]
fn paper_study_80_vs_90() {
    let events = run(
        include_bytes!("../api/examples/sweep-paper-80-90c.json"),
        None,
    );
    let c = cases(&events);
    assert_eq!(c.len(), 2);
    let (cold, hot) = (&c[0].summary, &c[1].summary);
    for name in ["theta0", "theta1", "theta3", "theta4"] {
        assert!(hot.coordinates[name].period_s > cold.coordinates[name].period_s);
        assert!(hot.coordinates[name].rms > cold.coordinates[name].rms);
    }
}

#[test]
fn bad_sweeps_are_refused_with_pointers() {
    let base =
        r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0.1]],"K":[[1]]}}"#;
    for (vary, pointer, reason) in [
        (
            r#"{"/model/M/0/0": [1, -1]}"#,
            "/base/model/M",
            "positive definite",
        ),
        (r#"{"/nope/x": [1]}"#, "/vary/~1nope~1x", "does not exist"),
        (
            r#"{"/sampling/t_end_s": []}"#,
            "/vary/~1sampling~1t_end_s",
            "at least one value",
        ),
        (
            r#"{"/sampling/t_end_s": {"from": 1, "to": 2, "steps": 2000}}"#,
            "/vary",
            "max_sweep_cases",
        ),
        // Counted before anything is expanded: no 6·10¹⁶-element allocation.
        (
            r#"{"/sampling/t_end_s": {"from": 1, "to": 2, "steps": 63688327157236080}}"#,
            "/vary",
            "max_sweep_cases",
        ),
        (
            r#"{"/a": {"from": 1, "to": 2, "steps": 4294967296}, "/b": {"from": 1, "to": 2, "steps": 4294967296}}"#,
            "/vary",
            "more than 2^64",
        ),
    ] {
        let body = format!(r#"{{"base": {base}, "vary": {vary}}}"#);
        let err = sweep::prepare(body.as_bytes(), &Limits::default(), None)
            .err()
            .unwrap_or_else(|| panic!("accepted {body}"));
        let v = err.violations();
        assert!(
            v.iter()
                .any(|x| x.pointer == pointer && x.detail.contains(reason)),
            "{vary}: expected {pointer} …{reason}…, got {v:?}"
        );
    }
}
