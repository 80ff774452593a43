//! `POST /v1/sweeps` and `POST /v1/measurements` through the real server on port 0, and
//! the hostile-request corpus of `tests/hostile/corpus.json` against every POST endpoint.

mod common;

use common::raw_post;
use excavator_dyn::service::{self, Config, ServerHandle};
use reqwest::header::{ACCEPT, CONTENT_TYPE};
use reqwest::{Client, StatusCode};
use serde_json::Value;

struct Server {
    base: String,
    client: Client,
    _handle: ServerHandle,
}

async fn start() -> Server {
    let config = Config {
        addr: "127.0.0.1:0".into(),
        ..Config::default()
    };
    let (addr, handle) = service::spawn(config).await.expect("the server starts");
    Server {
        base: format!("http://{addr}"),
        client: Client::new(),
        _handle: handle,
    }
}

impl Server {
    async fn post_raw(&self, path: &str, ct: &str, body: Vec<u8>) -> reqwest::Response {
        let mut req = self.client.post(format!("{}{path}", self.base)).body(body);
        if !ct.is_empty() {
            req = req.header(CONTENT_TYPE, ct);
        }
        req.send().await.expect("request sent")
    }

    async fn lines(&self, path: &str, body: &str) -> (StatusCode, Vec<Value>) {
        let r = self
            .post_raw(path, "application/json", body.as_bytes().to_vec())
            .await;
        let status = r.status();
        let text = r.text().await.unwrap();
        let lines = text
            .lines()
            .map(|l| serde_json::from_str(l).expect("NDJSON line"))
            .collect();
        (status, lines)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sweep_streams_cases_and_a_summary() {
    let s = start().await;
    let (status, lines) = s
        .lines(
            "/v1/sweeps",
            include_str!("../api/examples/sweep-paper-80-90c.json"),
        )
        .await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(lines[0]["event"], "sweep");
    let cases: Vec<&Value> = lines.iter().filter(|l| l["event"] == "case").collect();
    assert_eq!(cases.len(), 2);
    for c in &cases {
        assert!(c["summary"]["coordinates"]["theta3"]["period_s"].is_number());
        assert!(c["modes"].as_array().unwrap().len() >= 4);
    }
    assert_eq!(lines.last().unwrap()["event"], "sweep_summary");

    // One JSON document when asked.
    let r = s
        .client
        .post(format!("{}/v1/sweeps", s.base))
        .header(CONTENT_TYPE, "application/json")
        .header(ACCEPT, "application/json")
        .body(include_str!("../api/examples/sweep-paper-80-90c.json"))
        .send()
        .await
        .unwrap();
    let doc: Value = r.json().await.unwrap();
    assert_eq!(doc["events"].as_array().unwrap().len(), 4);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sweep_refusals_are_problems_with_pointers() {
    let s = start().await;
    let r = s
        .post_raw(
            "/v1/sweeps",
            "application/json",
            br#"{"base":{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]}},"vary":{"/model/M/0/0":[1,-2]}}"#.to_vec(),
        )
        .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["pointer"], "/base/model/M");
    assert!(p["errors"][0]["detail"]
        .as_str()
        .unwrap()
        .contains("case 1"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn measurement_reconstructs_and_refuses_bad_rows() {
    let s = start().await;
    let mut csv = String::from("t,c1,c3\n");
    for k in 0..200 {
        let t = k as f64 * 0.01;
        let w = 2.0 * std::f64::consts::PI * 2.7 * t;
        csv.push_str(&format!(
            "{t},{},{}\n",
            1e-4 * (-t).exp() * w.cos(),
            2.654 + 0.05 * (-t).exp() * w.sin()
        ));
    }
    let body = serde_json::json!({ "csv": csv }).to_string();
    let (status, lines) = s.lines("/v1/measurements", &body).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(lines[0]["event"], "measurement");
    assert_eq!(lines.len(), 202);
    let theta3 = lines[1]["theta"]["theta3"].as_f64().unwrap();
    // 2.654 m is the pose's length to the millimetre (0.1 mm ≈ 2e-4 rad of boom).
    assert!(
        theta3.abs() < 2e-4,
        "c3 = 2.654 m is the pose: θ3 ≈ 0, got {theta3}"
    );
    let sum = lines.last().unwrap();
    let period = sum["coordinates"]["theta3"]["period_s"].as_f64().unwrap();
    assert!((period - 1.0 / 2.7).abs() < 0.01, "period {period}");

    let bad = serde_json::json!({ "csv": "t,c3\n0,2.6\n0.01,9.0\n" }).to_string();
    let r = s
        .post_raw("/v1/measurements", "application/json", bad.into_bytes())
        .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["errors"][0]["pointer"], "/series/1/c3");

    let big = vec![b' '; 2 << 20];
    let r = s
        .post_raw("/v1/measurements", "application/json", big)
        .await;
    assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE);
}

/// (name, content type, body, expected status, pointer an error must start with).
type Case = (String, String, Vec<u8>, u16, Option<String>);

/// At least 60 hostile or malformed requests (tests/hostile/corpus.json) plus generated
/// ones (deep nesting, a 10 MB string, a 2 MB body): each gets the documented 4xx problem
/// document on every POST endpoint, and the server keeps answering.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_corpus_gets_problem_documents() {
    let s = start().await;
    let corpus: Vec<Value> =
        serde_json::from_str(include_str!("hostile/corpus.json")).expect("corpus parses");
    assert!(corpus.len() >= 60, "{} cases", corpus.len());
    let mut cases: Vec<Case> = corpus
        .iter()
        .map(|c| {
            (
                c["name"].as_str().unwrap().to_string(),
                c["content_type"].as_str().unwrap().to_string(),
                c["body"].as_str().unwrap().as_bytes().to_vec(),
                c["status"].as_u64().unwrap() as u16,
                c.get("pointer").and_then(|p| p.as_str()).map(String::from),
            )
        })
        .collect();
    // Deeply nested but grammatical JSON of the wrong shape: 422 at the top…
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    cases.push((
        "deep-nesting".into(),
        "application/json".into(),
        deep.into_bytes(),
        422,
        None,
    ));
    // …and inside the model (its tag is looked for in the first element: 422 there too).
    let deep = format!(
        r#"{{"model":{}{}}}"#,
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    cases.push((
        "deep-model".into(),
        "application/json".into(),
        deep.into_bytes(),
        422,
        None,
    ));
    // Deep objects: serde's recursion limit ends the parse (400), no stack overflow.
    let deep = format!(
        r#"{{"model":{}1{}}}"#,
        r#"{"a":"#.repeat(100_000),
        "}".repeat(100_000)
    );
    cases.push((
        "deep-objects".into(),
        "application/json".into(),
        deep.into_bytes(),
        400,
        None,
    ));
    let huge = format!(r#"{{"schema_version":"{}"}}"#, "x".repeat(10 << 20));
    cases.push((
        "10MB-string".into(),
        "application/json".into(),
        huge.into_bytes(),
        413,
        None,
    ));
    let padded = format!("{}{}", " ".repeat(2 << 20), "{}");
    cases.push((
        "2MB-whitespace".into(),
        "application/json".into(),
        padded.into_bytes(),
        413,
        None,
    ));

    for (name, ct, body, status, pointer) in &cases {
        for path in ["/v1/runs", "/v1/modes", "/v1/validate"] {
            if *status == 413 {
                // The server answers before the body is in and closes: read it off the wire.
                let (code, ctype) = raw_post(&s.base, path, body).await;
                assert_eq!(code, 413, "{name} on {path}");
                assert_eq!(ctype, "application/problem+json", "{name} on {path}");
                continue;
            }
            let r = s.post_raw(path, ct, body.clone()).await;
            assert_eq!(r.status().as_u16(), *status, "{name} on {path}");
            let ctype = r.headers()[CONTENT_TYPE].to_str().unwrap().to_string();
            assert_eq!(ctype, "application/problem+json", "{name} on {path}");
            let p: Value = r.json().await.unwrap();
            assert_eq!(p["status"].as_u64(), Some(*status as u64), "{name}");
            assert!(p["type"].is_string() && p["title"].is_string() && p["detail"].is_string());
            if let Some(ptr) = pointer {
                let errors = p["errors"].as_array().unwrap();
                assert!(
                    errors
                        .iter()
                        .any(|e| e["pointer"].as_str().unwrap().starts_with(ptr.as_str())),
                    "{name}: no error at {ptr}: {p}"
                );
            }
        }
    }
    let r = s
        .client
        .get(format!("{}/healthz", s.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "the server still answers");
}
