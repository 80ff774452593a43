//! Helpers shared by the integration tests.
#![allow(dead_code)]

use excavator_dyn::events::{Event, SummaryEvent};
use excavator_dyn::model::{Limits, RunRequest};
use excavator_dyn::pipeline::{self, Control, Outcome};

/// A 2-DOF, non-proportionally damped system with a displaced start.
pub const TWO_DOF: &str = r#"{
  "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
            "M": [[1, 0], [0, 2]],
            "F": [[0.4, -0.1], [-0.1, 0.3]],
            "K": [[40, -10], [-10, 20]]},
  "initial": {"displacement": {"x1": 0.01}},
  "sampling": {"t_end_s": 5, "interval_s": 0.01}
}"#;

pub fn run_request(req: RunRequest) -> (Vec<Event>, Outcome) {
    let prepared = pipeline::prepare(req, &Limits::default()).expect("valid request");
    pipeline::collect(&prepared, &Control::unlimited())
}

pub fn run_json(json: &str) -> (Vec<Event>, Outcome) {
    run_request(RunRequest::parse(json.as_bytes()).expect("parses"))
}

pub fn summary(events: &[Event]) -> &SummaryEvent {
    match events.last() {
        Some(Event::Summary(s)) => s,
        other => panic!("last event is not a summary: {other:?}"),
    }
}

/// Violations (pointer, detail) of a refused request.
pub fn violations(json: &str) -> Vec<(String, String)> {
    let err = match pipeline::prepare_bytes(json.as_bytes(), &Limits::default()) {
        Ok(_) => panic!("expected a refusal for {json}"),
        Err(e) => e,
    };
    err.violations()
        .into_iter()
        .map(|v| (v.pointer, v.detail))
        .collect()
}
