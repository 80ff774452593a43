//! `POST /v1/sweeps` and `POST /v1/measurements` through the real server on port 0, and
//! the hostile-request corpus of `tests/hostile/corpus.json` against every POST endpoint.

mod common;

use common::{hostile, raw_post};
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

    // The server answers 413 before the body is in and closes, so a client that is still
    // writing may see a broken pipe: read the answer off the wire instead.
    let big = vec![b' '; 2 << 20];
    let (code, ctype) = raw_post(&s.base, "/v1/measurements", &big).await;
    assert_eq!(code, StatusCode::PAYLOAD_TOO_LARGE.as_u16());
    assert_eq!(ctype, "application/problem+json");
}

/// The hostile corpus (tests/common/hostile.rs: tests/hostile/corpus.json, generated deep and
/// huge bodies, broken excavator requests): each case gets the documented 4xx problem
/// document on every POST endpoint it applies to, and the server keeps answering.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_corpus_gets_problem_documents() {
    let s = start().await;
    let mut sent = std::collections::BTreeMap::new();
    for case in hostile::cases() {
        for path in hostile::ENDPOINTS {
            let Some(c) = hostile::adapt(&case, path) else {
                continue;
            };
            *sent.entry(path).or_insert(0) += 1;
            let name = &c.name;
            if c.status == 413 {
                // The server answers before the body is in and closes: read it off the wire.
                let (code, ctype) = raw_post(&s.base, path, &c.body).await;
                assert_eq!(code, 413, "{name} on {path}");
                assert_eq!(ctype, "application/problem+json", "{name} on {path}");
                continue;
            }
            let r = s.post_raw(path, &c.content_type, c.body.clone()).await;
            assert_eq!(r.status().as_u16(), c.status, "{name} on {path}");
            let ctype = r.headers()[CONTENT_TYPE].to_str().unwrap().to_string();
            assert_eq!(ctype, "application/problem+json", "{name} on {path}");
            let p: Value = r.json().await.unwrap();
            assert_eq!(p["status"].as_u64(), Some(c.status as u64), "{name}");
            assert!(p["type"].is_string() && p["title"].is_string() && p["detail"].is_string());
            if let Some(ptr) = &c.pointer {
                let errors = p["errors"].as_array().unwrap();
                assert!(
                    errors
                        .iter()
                        .any(|e| hostile::pointer_matches(e["pointer"].as_str().unwrap(), ptr)),
                    "{name} on {path}: no error at {ptr}: {p}"
                );
            }
        }
    }
    // Every endpoint got its share, the measurement endpoint the model faults among them.
    println!("hostile requests per endpoint: {sent:?}");
    assert!(sent.values().all(|&n| n >= 30), "{sent:?}");
    let r = s
        .client
        .get(format!("{}/healthz", s.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "the server still answers");
}
