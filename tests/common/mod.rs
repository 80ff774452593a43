//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod hostile;
pub mod machine;

use excavator_dyn::events::{Event, SummaryEvent};
use excavator_dyn::model::{Limits, RunRequest};
use excavator_dyn::pipeline::{self, Control, Outcome};
use excavator_dyn::system::LinearSystem;
use nalgebra::DMatrix;

/// A 2-DOF, non-proportionally damped system with a displaced start.
pub const TWO_DOF: &str = r#"{
  "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
            "M": [[1, 0], [0, 2]],
            "F": [[0.4, -0.1], [-0.1, 0.3]],
            "K": [[40, -10], [-10, 20]]},
  "initial": {"displacement": {"x1": 0.01}},
  "sampling": {"t_end_s": 5, "interval_s": 0.01}
}"#;

/// A 6-DOF chain of masses and springs to ground at both ends, with dampers that are not
/// proportional to M or K (the excavator has 6 DOFs; 12 states).
pub fn chain6() -> LinearSystem {
    let n = 6;
    let masses = [120.0, 80.0, 60.0, 45.0, 30.0, 20.0];
    let springs = [9.0e4, 6.0e4, 4.5e4, 3.0e4, 2.0e4, 1.5e4, 1.0e4];
    let dampers = [300.0, 40.0, 150.0, 20.0, 90.0, 10.0, 60.0];
    let mut m = DMatrix::zeros(n, n);
    let mut k = DMatrix::zeros(n, n);
    let mut f = DMatrix::zeros(n, n);
    for i in 0..n {
        m[(i, i)] = masses[i];
        k[(i, i)] = springs[i] + springs[i + 1];
        f[(i, i)] = dampers[i] + dampers[i + 1];
        if i + 1 < n {
            k[(i, i + 1)] = -springs[i + 1];
            k[(i + 1, i)] = -springs[i + 1];
            f[(i, i + 1)] = -dampers[i + 1];
            f[(i + 1, i)] = -dampers[i + 1];
        }
    }
    LinearSystem {
        sparse: None,
        coordinates: (0..n).map(|i| format!("theta{i}")).collect(),
        m,
        f,
        k,
    }
}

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

/// POST over a plain socket, tolerating the server closing before the body is written;
/// returns the status code and content type. `base` is `http://host:port` or `host:port`.
pub async fn raw_post(base: &str, path: &str, body: &[u8]) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let addr = base.trim_start_matches("http://").to_string();
    let mut sock = tokio::net::TcpStream::connect(&addr)
        .await
        .expect("connects");
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    sock.write_all(head.as_bytes())
        .await
        .expect("headers go out");
    let _ = sock.write_all(body).await; // may fail once the server has answered
    let mut buf = Vec::new();
    let _ = sock.read_to_end(&mut buf).await;
    let text = String::from_utf8_lossy(&buf);
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let ctype = text
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            k.eq_ignore_ascii_case("content-type")
                .then(|| v.trim().to_string())
        })
        .unwrap_or_default();
    (code, ctype)
}
