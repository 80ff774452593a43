//! The HTTP service end to end: the real server on port 0 (in-process through
//! `service::spawn`, or the built binary for signals and memory), a real HTTP client.

use excavator_dyn::model::Limits;
use excavator_dyn::service::{self, openapi, reference, Config, ServerHandle};
use reqwest::header::{ACCEPT, AUTHORIZATION, CONTENT_TYPE};
use reqwest::{Client, Response, StatusCode};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_excavator-dyn");

/// The small 2-DOF system of the fast tests.
fn two_dof(t_end_s: f64, interval_s: f64, method: &str) -> Value {
    json!({
        "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
                  "M": [[1, 0], [0, 1]],
                  "F": [[0.4, -0.1], [-0.1, 0.3]],
                  "K": [[40, -10], [-10, 20]]},
        "initial": {"displacement": {"x1": 0.01}},
        "sampling": {"t_end_s": t_end_s, "interval_s": interval_s},
        "direct": {"method": method}
    })
}

fn small() -> Value {
    two_dof(2.0, 0.01, "bdf")
}

/// A run that takes seconds and streams 10⁶ samples.
fn long_run() -> Value {
    two_dof(1000.0, 0.001, "none")
}

struct Server {
    base: String,
    client: Client,
    handle: ServerHandle,
}

async fn start(config: Config) -> Server {
    let config = Config {
        addr: "127.0.0.1:0".into(),
        ..config
    };
    let (addr, handle) = service::spawn(config).await.expect("the server starts");
    Server {
        base: format!("http://{addr}"),
        client: Client::new(),
        handle,
    }
}

async fn start_default() -> Server {
    start(Config::default()).await
}

impl Server {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    async fn post(&self, path: &str, body: &Value, accept: Option<&str>) -> Response {
        let mut req = self
            .client
            .post(self.url(path))
            .header(CONTENT_TYPE, "application/json")
            .body(body.to_string());
        if let Some(a) = accept {
            req = req.header(ACCEPT, a);
        }
        req.send().await.expect("request sent")
    }

    async fn get(&self, path: &str) -> Response {
        self.client
            .get(self.url(path))
            .send()
            .await
            .expect("request sent")
    }

    async fn metric(&self, name: &str) -> f64 {
        let text = self.get("/metrics").await.text().await.expect("metrics");
        metric_value(&text, name)
    }
}

fn metric_value(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no metric {name} in\n{text}"))
}

fn content_type(r: &Response) -> String {
    r.headers()
        .get(CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

/// A refusal: the status, problem+json, and the document.
async fn problem(r: Response, status: u16) -> Value {
    assert_eq!(r.status().as_u16(), status, "status");
    assert_eq!(content_type(&r), "application/problem+json");
    assert!(r.headers().contains_key("x-request-id"));
    let p: Value = r.json().await.expect("a problem document");
    assert_eq!(p["status"], status);
    p
}

fn ndjson(text: &str) -> Vec<Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).expect("one JSON event per line"))
        .collect()
}

fn names(events: &[Value]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for e in events {
        let n = e["event"].as_str().unwrap_or("?").to_string();
        if n != "sample" || out.last().map(String::as_str) != Some("sample") {
            out.push(n);
        }
    }
    out
}

// ---------------------------------------------------------------- operations endpoints

#[tokio::test]
async fn health_readiness_metrics_and_request_ids() {
    let s = start_default().await;
    let r = s.get("/healthz").await;
    assert_eq!(r.status(), StatusCode::OK);
    let generated = r.headers()["x-request-id"].to_str().unwrap().to_string();
    assert_eq!(generated.len(), 36, "a UUID: {generated}");
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "ok");
    assert_eq!(s.get("/readyz").await.status(), StatusCode::OK);

    let r = s
        .client
        .get(s.url("/v1/limits"))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-request-id"], "abc-123");

    let r = s.get("/metrics").await;
    assert!(content_type(&r).starts_with("text/plain"));
    let text = r.text().await.unwrap();
    for family in [
        "excavator_dyn_http_requests_total",
        "excavator_dyn_runs_in_flight",
        "excavator_dyn_run_duration_seconds",
        "excavator_dyn_samples_streamed_total",
        "excavator_dyn_runs_rejected_capacity_total",
    ] {
        assert!(text.contains(&format!("# TYPE {family}")), "{family}");
    }
    assert!(
        text.contains("excavator_dyn_http_requests_total{route=\"/healthz\",status=\"200\"} 1"),
        "{text}"
    );
}

#[tokio::test]
async fn limits_are_published_as_configured() {
    let limits = Limits {
        max_samples: 1234,
        ..Limits::default()
    };
    let s = start(Config {
        limits: limits.clone(),
        ..Config::default()
    })
    .await;
    let got: Limits = s.get("/v1/limits").await.json().await.unwrap();
    assert_eq!(got, limits);
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    assert_eq!(doc["x-limits"]["max_samples"], 1234);
    assert!(doc["paths"]["/v1/runs"]["post"]["description"]
        .as_str()
        .unwrap()
        .contains("at most 1234 samples"));
}

#[tokio::test]
async fn openapi_document_describes_every_route() {
    let s = start_default().await;
    let doc: Value = s.get("/openapi.json").await.json().await.unwrap();
    assert_eq!(doc["openapi"], "3.1.0");
    for path in [
        "/v1/runs",
        "/v1/modes",
        "/v1/validate",
        "/v1/examples",
        "/v1/examples/{name}",
        "/v1/limits",
        "/openapi.json",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(doc["paths"].get(path).is_some(), "{path} is documented");
    }
    let run = &doc["paths"]["/v1/runs"]["post"];
    for media in [
        "application/x-ndjson",
        "text/event-stream",
        "application/json",
        "text/csv",
    ] {
        assert!(run["responses"]["200"]["content"].get(media).is_some());
    }
    for status in ["400", "401", "406", "413", "415", "422", "503"] {
        assert!(run["responses"].get(status).is_some(), "{status}");
    }
    for schema in ["RunRequest", "Event", "Problem", "Limits"] {
        assert!(
            doc["components"]["schemas"].get(schema).is_some(),
            "{schema}"
        );
    }
    // Every $ref resolves inside the document.
    let text = doc.to_string();
    for piece in text.split("\"$ref\":\"#/").skip(1) {
        let pointer = format!("/{}", &piece[..piece.find('"').unwrap()]);
        assert!(doc.pointer(&pointer).is_some(), "dangling $ref {pointer}");
    }
    // The live document of a default server is the committed one.
    let committed: Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("api/openapi.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(
        doc, committed,
        "api/openapi.json differs from /openapi.json"
    );
}

/// `api/openapi.json` and `api/request.schema.json` are generated from the Rust types;
/// this fails when the committed copies are stale.
fn pretty(value: &Value) -> String {
    serde_json::to_string_pretty(value).unwrap() + "\n"
}

/// The examples at the end of docs/request.md are requests the service accepts.
#[test]
fn request_reference_examples_are_valid_requests() {
    let base = serde_json::to_value(excavator_dyn::examples::default_request(80.0)).unwrap();
    for (what, json, fragment) in reference::EXAMPLES {
        let mut value: Value = serde_json::from_str(json).expect(what);
        if fragment {
            let mut whole = base.clone();
            for (k, v) in value.as_object().unwrap() {
                whole[k] = v.clone();
            }
            value = whole;
        }
        let bytes = serde_json::to_vec(&value).unwrap();
        if let Err(e) = excavator_dyn::pipeline::prepare_bytes(&bytes, &Limits::default()) {
            panic!("{what}: {e:?}");
        }
    }
}

#[test]
fn committed_api_documents_are_current() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let update = std::env::var_os("UPDATE_API").is_some();
    for (path, text) in [
        (
            "api/openapi.json",
            pretty(&openapi::document(&Config::default().published())),
        ),
        (
            "api/request.schema.json",
            pretty(&openapi::request_schema()),
        ),
        ("docs/request.md", reference::request_reference()),
    ] {
        let file = root.join(path);
        if update {
            std::fs::write(&file, &text).unwrap();
            continue;
        }
        let committed = std::fs::read_to_string(&file).unwrap_or_default();
        assert!(
            committed == text,
            "{path} is out of date with the Rust types; regenerate it with\n    \
             UPDATE_API=1 cargo test --release --test service committed_api_documents_are_current\n\
             and commit it"
        );
    }
}

// ---------------------------------------------------------------- refusals

#[tokio::test]
async fn malformed_json_is_400_with_line_and_column() {
    let s = start_default().await;
    let r = s
        .client
        .post(s.url("/v1/runs"))
        .header(CONTENT_TYPE, "application/json")
        .body("{\n  \"model\": {,\n}")
        .send()
        .await
        .unwrap();
    let p = problem(r, 400).await;
    assert_eq!(p["line"], 2);
    assert_eq!(p["column"], 13);
}

#[tokio::test]
async fn schema_and_physics_violations_are_422_with_pointers() {
    let s = start_default().await;
    let mut unknown = small();
    unknown["sampling"]["t_end"] = json!(3);
    let p = problem(s.post("/v1/runs", &unknown, None).await, 422).await;
    assert_eq!(p["errors"][0]["pointer"], "/sampling/t_end", "{p}");
    assert!(p["errors"][0]["detail"].as_str().unwrap().contains("t_end"));

    let mut negative = small();
    negative["sampling"]["interval_s"] = json!(-0.01);
    let p = problem(s.post("/v1/validate", &negative, None).await, 422).await;
    let pointers: Vec<&str> = p["errors"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["pointer"].as_str())
        .collect();
    assert!(pointers.contains(&"/sampling/interval_s"), "{p}");

    let mut unknown_coordinate = small();
    unknown_coordinate["initial"]["displacement"] = json!({"x9": 1.0});
    let p = problem(s.post("/v1/modes", &unknown_coordinate, None).await, 422).await;
    assert_eq!(p["errors"][0]["pointer"], "/initial/displacement/x9");
}

/// `?report=body`: a page checking as its user types gets 200 with the verdict and the
/// same problem a run would get; the transport's own refusals keep their status.
#[tokio::test]
async fn validate_reports_in_the_body_on_request() {
    let s = start_default().await;
    let r = s.post("/v1/validate?report=body", &small(), None).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().await.unwrap(), json!({ "valid": true }));
    let mut negative = small();
    negative["sampling"]["interval_s"] = json!(-0.01);
    let refused = problem(s.post("/v1/validate", &negative, None).await, 422).await;
    let r = s.post("/v1/validate?report=body", &negative, None).await;
    assert_eq!(r.status(), StatusCode::OK);
    let report = r.json::<Value>().await.unwrap();
    assert_eq!(report["valid"], false);
    assert_eq!(
        report["problem"], refused,
        "the same problem as without the option"
    );
    let wrong_type = reqwest::Client::new()
        .post(s.url("/v1/validate?report=body"))
        .header("content-type", "text/plain")
        .body("{}")
        .send()
        .await
        .unwrap();
    assert_eq!(wrong_type.status(), StatusCode::UNSUPPORTED_MEDIA_TYPE);
}

#[tokio::test]
async fn too_many_samples_is_422_naming_the_limit() {
    let s = start(Config {
        limits: Limits {
            max_samples: 1000,
            ..Limits::default()
        },
        ..Config::default()
    })
    .await;
    let p = problem(
        s.post("/v1/runs", &two_dof(100.0, 0.01, "bdf"), None).await,
        422,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("max_samples"), "{p}");
    assert_eq!(p["errors"][0]["pointer"], "/sampling");
}

#[tokio::test]
async fn wrong_content_type_is_415() {
    let s = start_default().await;
    for ct in [Some("text/plain"), None] {
        let mut req = s.client.post(s.url("/v1/runs")).body(small().to_string());
        if let Some(ct) = ct {
            req = req.header(CONTENT_TYPE, ct);
        }
        problem(req.send().await.unwrap(), 415).await;
    }
}

#[tokio::test]
async fn oversized_body_is_413() {
    let s = start(Config {
        limits: Limits {
            max_body_bytes: 1024,
            ..Limits::default()
        },
        ..Config::default()
    })
    .await;
    let mut big = small();
    big["model"]["coordinates"] = json!(vec!["x"; 2000]);
    let p = problem(s.post("/v1/runs", &big, None).await, 413).await;
    assert!(p["detail"]
        .as_str()
        .unwrap()
        .contains("max_body_bytes = 1024"));
    assert_eq!(s.post("/v1/validate", &small(), None).await.status(), 204);
}

#[tokio::test]
async fn unacceptable_media_type_is_406() {
    let s = start_default().await;
    problem(s.post("/v1/runs", &small(), Some("image/png")).await, 406).await;
    problem(s.post("/v1/modes", &small(), Some("text/csv")).await, 406).await;
}

#[tokio::test]
async fn unknown_paths_methods_and_examples_are_problems() {
    let s = start_default().await;
    problem(s.get("/v2/nothing").await, 404).await;
    let p = problem(s.get("/v1/examples/no-such-machine").await, 404).await;
    assert!(p["detail"].as_str().unwrap().contains("excavator-16t-80c"));
    let r = s.get("/v1/runs").await;
    assert_eq!(r.headers()["allow"], "POST");
    problem(r, 405).await;
    let r = s.client.delete(s.url("/healthz")).send().await.unwrap();
    problem(r, 405).await;
}

#[tokio::test]
async fn api_keys_guard_v1_only() {
    let s = start(Config {
        api_keys: vec!["k1".into(), "k2".into()],
        ..Config::default()
    })
    .await;
    let r = s.get("/v1/limits").await;
    assert_eq!(r.headers()["www-authenticate"], "Bearer");
    problem(r, 401).await;
    let wrong = s
        .client
        .get(s.url("/v1/limits"))
        .header(AUTHORIZATION, "Bearer k3")
        .send()
        .await
        .unwrap();
    problem(wrong, 401).await;
    let right = s
        .client
        .post(s.url("/v1/validate"))
        .header(AUTHORIZATION, "Bearer k2")
        .header(CONTENT_TYPE, "application/json")
        .body(small().to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(right.status(), StatusCode::NO_CONTENT);
    for open in ["/healthz", "/readyz", "/metrics", "/openapi.json"] {
        assert_eq!(s.get(open).await.status(), StatusCode::OK, "{open}");
    }
}

#[tokio::test]
async fn cors_allows_the_configured_origins() {
    let s = start(Config {
        cors_origins: vec!["https://app.example".into()],
        ..Config::default()
    })
    .await;
    let r = s
        .client
        .get(s.url("/v1/limits"))
        .header("origin", "https://app.example")
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.headers()["access-control-allow-origin"],
        "https://app.example"
    );
    let r = s
        .client
        .get(s.url("/v1/limits"))
        .header("origin", "https://elsewhere.example")
        .send()
        .await
        .unwrap();
    assert!(!r.headers().contains_key("access-control-allow-origin"));
}

// ---------------------------------------------------------------- examples

#[tokio::test]
async fn examples_are_listed_and_runnable_requests() {
    let s = start_default().await;
    let list: Value = s.get("/v1/examples").await.json().await.unwrap();
    let list = list.as_array().unwrap();
    assert!(!list.is_empty());
    for e in list {
        let href = e["href"].as_str().unwrap();
        assert!(!e["title"].as_str().unwrap().is_empty());
        let r = s.get(href).await;
        assert_eq!(r.status(), StatusCode::OK, "{href}");
        let request: Value = r.json().await.unwrap();
        assert_eq!(
            s.post("/v1/validate", &request, None).await.status(),
            StatusCode::NO_CONTENT,
            "{href} validates"
        );
        // And runs to its summary: every sample it promises, the machine's indicators.
        let r = s.post("/v1/runs", &request, None).await;
        assert_eq!(r.status(), StatusCode::OK, "{href} runs");
        let events = ndjson(&r.text().await.unwrap());
        let run = &events[0];
        let last = events.last().unwrap();
        assert_eq!(last["event"], "summary", "{href}: {last}");
        let samples = events.iter().filter(|e| e["event"] == "sample").count();
        assert_eq!(samples as u64, run["samples"].as_u64().unwrap(), "{href}");
        assert_eq!(last["samples"], run["samples"]);
        if request["model"]["kind"] == "excavator" {
            assert!(last["stability"]["margin"].is_number(), "{href}: {last}");
            assert_eq!(
                last["pressures"].as_array().map(Vec::len),
                Some(6),
                "{href}"
            );
        }
    }
}

// ---------------------------------------------------------------- streams

#[tokio::test]
async fn ndjson_samples_equal_the_cli_output() {
    let s = start_default().await;
    let r = s.post("/v1/runs", &small(), None).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(content_type(&r), "application/x-ndjson");
    let text = r.text().await.unwrap();
    let events = ndjson(&text);
    assert_eq!(
        names(&events),
        ["run", "system", "modes", "static", "sample", "summary"]
    );
    assert_eq!(events[0]["samples"], 201);

    let dir = std::env::temp_dir().join(format!("excavator-dyn-service-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("small.json");
    std::fs::write(&file, small().to_string()).unwrap();
    let cli = Command::new(BIN).arg("run").arg(&file).output().unwrap();
    assert!(cli.status.success());
    let samples = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| l.starts_with("{\"event\":\"sample\""))
            .map(String::from)
            .collect()
    };
    let http = samples(&text);
    assert_eq!(http.len(), 201);
    assert_eq!(
        http,
        samples(&String::from_utf8_lossy(&cli.stdout)),
        "HTTP and CLI samples are byte for byte the same"
    );
}

#[tokio::test]
async fn the_same_stream_in_sse_json_and_csv() {
    let s = start_default().await;
    let r = s
        .post("/v1/runs", &small(), Some("text/event-stream"))
        .await;
    assert_eq!(content_type(&r), "text/event-stream");
    let sse = r.text().await.unwrap();
    let messages: Vec<&str> = sse.split("\n\n").filter(|m| !m.is_empty()).collect();
    assert_eq!(messages.len(), 4 + 201 + 1);
    for m in &messages {
        let (event, data) = m.split_once('\n').unwrap();
        let name = event.strip_prefix("event: ").unwrap();
        let data: Value = serde_json::from_str(data.strip_prefix("data: ").unwrap()).unwrap();
        assert_eq!(data["event"], name);
    }

    let r = s.post("/v1/runs", &small(), Some("application/json")).await;
    assert_eq!(content_type(&r), "application/json");
    let doc: Value = r.json().await.unwrap();
    let events = doc["events"].as_array().unwrap();
    assert_eq!(events.len(), 4 + 201 + 1);
    assert_eq!(events.last().unwrap()["event"], "summary");

    let r = s.post("/v1/runs", &small(), Some("text/csv")).await;
    assert_eq!(content_type(&r), "text/csv");
    let csv = r.text().await.unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("t,exact.x1,exact.x2,direct.x1,direct.x2")
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201);
    // The row at t = 1 s is the sample event at t = 1 s.
    let sample = events
        .iter()
        .find(|e| e["event"] == "sample" && e["t"] == 1.0)
        .unwrap();
    assert_eq!(rows[100][0], 1.0);
    assert_eq!(rows[100][1], sample["exact"][0].as_f64().unwrap());
    assert_eq!(rows[100][4], sample["direct"][1].as_f64().unwrap());
}

#[tokio::test]
async fn modes_streams_the_header_events_only() {
    let s = start_default().await;
    for accept in [None, Some("application/json")] {
        let r = s.post("/v1/modes", &small(), accept).await;
        assert_eq!(r.status(), StatusCode::OK);
        let events = match accept {
            None => ndjson(&r.text().await.unwrap()),
            Some(_) => r.json::<Value>().await.unwrap()["events"]
                .as_array()
                .unwrap()
                .clone(),
        };
        assert_eq!(names(&events), ["run", "system", "modes", "static"]);
    }
}

/// Streaming, not gathering, shown by order and counts: the first chunk (the `run` event)
/// is in the client's hands while the computation is still in flight and has streamed only
/// a fraction of its 400 001 samples — it cannot run ahead of a reader that does not read
/// (the bounded channel and the socket buffers hold a few thousand) — and reading on brings
/// every sample, then the summary.
#[tokio::test]
async fn first_byte_arrives_long_before_the_end() {
    let s = start_default().await;
    let mut r = s
        .post("/v1/runs", &two_dof(200.0, 0.0005, "bdf"), None)
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let first = r.chunk().await.unwrap().expect("a first chunk");
    assert!(first.starts_with(b"{\"event\":\"run\""));
    assert_eq!(s.handle.runs_in_flight(), 1, "still computing");
    // Not reading: the computation stalls once the buffers are full. Wait until the
    // counter stops moving (a gathering server would have streamed everything by now).
    let mut streamed = s.metric("excavator_dyn_samples_streamed_total").await;
    loop {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let now = s.metric("excavator_dyn_samples_streamed_total").await;
        if now == streamed {
            break;
        }
        streamed = now;
    }
    assert_eq!(s.handle.runs_in_flight(), 1, "held by the reader");
    assert!(
        streamed < 0.5 * 400_001.0,
        "{streamed} of 400 001 samples streamed before the client read on"
    );
    let mut lines = first.iter().filter(|&&b| b == b'\n').count();
    let mut progress = ProgressCount::default();
    progress.feed(&first);
    let mut tail = first.to_vec();
    while let Some(c) = r.chunk().await.unwrap() {
        lines += c.iter().filter(|&&b| b == b'\n').count();
        progress.feed(&c);
        tail.extend_from_slice(&c);
        if tail.len() > 8192 {
            tail.drain(..tail.len() - 4096);
        }
    }
    assert!(
        String::from_utf8_lossy(&tail).contains("\"event\":\"summary\""),
        "the run completes"
    );
    // A long run may carry `progress` lines (at most one per 0.5 s) beside its events.
    assert_eq!(lines - progress.n, 4 + 400_001 + 1);
}

/// The `progress` events of a stream read chunk by chunk (one may straddle two chunks).
#[derive(Default)]
struct ProgressCount {
    carry: Vec<u8>,
    n: usize,
}

impl ProgressCount {
    const TAG: &'static [u8] = b"\"event\":\"progress\"";

    fn feed(&mut self, chunk: &[u8]) {
        let mut buf = std::mem::take(&mut self.carry);
        let old = buf.len();
        buf.extend_from_slice(chunk);
        let k = Self::TAG.len();
        if buf.len() >= k {
            self.n += (0..=buf.len() - k)
                .filter(|&i| i + k > old && buf[i] == b'"' && buf[i..].starts_with(Self::TAG))
                .count();
        }
        self.carry = buf[buf.len().saturating_sub(k - 1)..].to_vec();
    }
}

/// Poll until `f` holds (the server's side of a disconnect is asynchronous).
async fn eventually(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let until = Instant::now() + timeout;
    while !f() {
        assert!(
            Instant::now() < until,
            "{what} did not happen within {timeout:?}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test]
async fn a_client_that_goes_away_stops_its_run() {
    let s = start_default().await;
    let mut r = s.post("/v1/runs", &long_run(), None).await;
    assert!(r.chunk().await.unwrap().is_some());
    assert_eq!(s.handle.runs_in_flight(), 1);
    drop(r);
    eventually("the run stopped", Duration::from_secs(5), || {
        s.handle.runs_in_flight() == 0
    })
    .await;
    assert_eq!(
        s.metric("excavator_dyn_runs_total{outcome=\"cancelled\"}")
            .await,
        1.0
    );
    let streamed = s.metric("excavator_dyn_samples_streamed_total").await;
    assert!(
        streamed < 1e6,
        "abandoned before the end: {streamed} samples"
    );
}

#[tokio::test]
async fn a_busy_server_refuses_with_503_and_retry_after() {
    let s = start(Config {
        max_concurrent_runs: 1,
        ..Config::default()
    })
    .await;
    // Held open and not read: the computation waits on the full channel, permit in hand.
    let mut first = s.post("/v1/runs", &long_run(), None).await;
    assert!(first.chunk().await.unwrap().is_some());
    let second = s.post("/v1/runs", &small(), None).await;
    assert_eq!(second.headers()["retry-after"], "1");
    let p = problem(second, 503).await;
    assert!(p["detail"]
        .as_str()
        .unwrap()
        .contains("max_concurrent_runs"));
    assert_eq!(
        s.metric("excavator_dyn_runs_rejected_capacity_total").await,
        1.0
    );
    // Validation needs no permit.
    assert_eq!(
        s.post("/v1/validate", &small(), None).await.status(),
        StatusCode::NO_CONTENT
    );
    drop(first);
    eventually("the permit came back", Duration::from_secs(5), || {
        s.handle.runs_in_flight() == 0
    })
    .await;
    assert_eq!(
        s.post("/v1/runs", &small(), None).await.status(),
        StatusCode::OK
    );
}

impl Server {
    /// POST a run in a task of its own: its status, when its body ended, and the body.
    fn spawn_run(&self, body: Value) -> tokio::task::JoinHandle<(StatusCode, Instant, String)> {
        let request = self
            .client
            .post(self.url("/v1/runs"))
            .header(CONTENT_TYPE, "application/json")
            .body(body.to_string());
        tokio::spawn(async move {
            let r = request.send().await.expect("request sent");
            let status = r.status();
            let text = r.text().await.expect("body");
            (status, Instant::now(), text)
        })
    }

    /// Wait until the metric `name` reads `value`.
    async fn metric_becomes(&self, name: &str, value: f64) {
        let until = Instant::now() + Duration::from_secs(10);
        while self.metric(name).await != value {
            assert!(Instant::now() < until, "{name} did not become {value}");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
}

#[tokio::test]
async fn a_full_server_queues_runs_in_arrival_order_and_refuses_beyond_the_queue() {
    let s = start(Config {
        max_concurrent_runs: 1,
        max_queued_runs: 2,
        max_queue_wait: Duration::from_secs(60),
        ..Config::default()
    })
    .await;
    // Held open and not read: the computation waits on the full channel, permit in hand.
    let mut first = s.post("/v1/runs", &long_run(), None).await;
    assert!(first.chunk().await.unwrap().is_some());
    let a = s.spawn_run(two_dof(2.0, 0.01, "bdf"));
    s.metric_becomes("excavator_dyn_runs_queued", 1.0).await;
    let b = s.spawn_run(two_dof(3.0, 0.01, "bdf"));
    s.metric_becomes("excavator_dyn_runs_queued", 2.0).await;
    // Every place taken: 503 at once, saying so.
    let refused = s.post("/v1/runs", &small(), None).await;
    assert_eq!(refused.headers()["retry-after"], "1");
    let p = problem(refused, 503).await;
    assert!(
        p["detail"].as_str().unwrap().contains("max_queued_runs"),
        "{p}"
    );
    // A modes request waits in the same queue: refused too.
    problem(s.post("/v1/modes", &small(), None).await, 503).await;
    assert_eq!(
        s.metric("excavator_dyn_runs_rejected_capacity_total").await,
        2.0
    );
    // The permit comes back: the waiting runs get it in the order they came.
    drop(first);
    let (a, b) = (a.await.unwrap(), b.await.unwrap());
    assert_eq!(
        (a.0, b.0),
        (StatusCode::OK, StatusCode::OK),
        "{} {}",
        a.2,
        b.2
    );
    for (run, t_end) in [(&a, 2.0), (&b, 3.0)] {
        let last: Value = serde_json::from_str(run.2.lines().last().unwrap()).unwrap();
        assert_eq!(last["event"], "summary", "{}", run.2);
        assert!(run.2.contains(&format!("\"t_end_s\":{t_end:?}")));
    }
    assert!(
        a.1 < b.1,
        "one permit: the first to wait ran first, the second after it"
    );
    assert_eq!(s.metric("excavator_dyn_runs_queued").await, 0.0);
    assert_eq!(
        s.metric("excavator_dyn_runs_queue_timeouts_total").await,
        0.0
    );
}

#[tokio::test]
async fn a_queued_run_is_refused_when_its_wait_runs_out_or_the_server_drains() {
    let s = start(Config {
        max_concurrent_runs: 1,
        max_queued_runs: 4,
        max_queue_wait: Duration::from_millis(300),
        drain_grace: Duration::ZERO,
        drain_timeout: Duration::from_millis(200),
        ..Config::default()
    })
    .await;
    let mut first = s.post("/v1/runs", &long_run(), None).await;
    assert!(first.chunk().await.unwrap().is_some());
    let waited = s.post("/v1/runs", &small(), None).await;
    let p = problem(waited, 503).await;
    assert!(p["type"].as_str().unwrap().ends_with("/capacity"), "{p}");
    assert_eq!(
        s.metric("excavator_dyn_runs_queue_timeouts_total").await,
        1.0
    );
    assert_eq!(s.metric("excavator_dyn_runs_queued").await, 0.0);
    // A body larger than the queue's memory budget is refused at once, not queued.
    let s2 = start(Config {
        max_concurrent_runs: 1,
        max_queued_runs: 4,
        queue_budget_bytes: 64,
        ..Config::default()
    })
    .await;
    let mut held = s2.post("/v1/runs", &long_run(), None).await;
    assert!(held.chunk().await.unwrap().is_some());
    problem(s2.post("/v1/runs", &small(), None).await, 503).await;
    assert_eq!(
        s2.metric("excavator_dyn_runs_queue_timeouts_total").await,
        0.0
    );
    drop(held);
    // Draining: a waiting run is told so at once.
    let s3 = start(Config {
        max_concurrent_runs: 1,
        max_queued_runs: 4,
        max_queue_wait: Duration::from_secs(60),
        drain_grace: Duration::ZERO,
        drain_timeout: Duration::from_millis(200),
        ..Config::default()
    })
    .await;
    let mut held = s3.post("/v1/runs", &long_run(), None).await;
    assert!(held.chunk().await.unwrap().is_some());
    let queued = s3.spawn_run(small());
    s3.metric_becomes("excavator_dyn_runs_queued", 1.0).await;
    s3.handle.shutdown();
    let (status, _, text) = queued.await.unwrap();
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{text}");
    assert!(text.contains("shutdown"), "{text}");
    drop(held);
    drop(first);
}

#[tokio::test]
async fn a_client_that_stops_reading_loses_its_run_at_the_stall_timeout() {
    let s = start(Config {
        max_concurrent_runs: 1,
        stall_timeout: Duration::from_millis(500),
        ..Config::default()
    })
    .await;
    let mut r = s.post("/v1/runs", &long_run(), None).await;
    assert!(r.chunk().await.unwrap().is_some());
    // Not reading: the socket buffers and the channel fill, the computation waits, and
    // after the stall timeout it stops and gives its permit back (wall time is 120 s).
    eventually("the permit came back", Duration::from_secs(10), || {
        s.handle.runs_in_flight() == 0
    })
    .await;
    // Counted where it was seen first: the run's stream, or the connection's writes.
    let stalled = s.metric("excavator_dyn_runs_stalled_total").await
        + s.metric("excavator_dyn_connections_closed_total{reason=\"write-stall\"}")
            .await;
    assert!(stalled >= 1.0, "{stalled}");
    assert_eq!(
        s.post("/v1/runs", &small(), None).await.status(),
        StatusCode::OK
    );
    // The stalled response was cut off: what is left of it ends, one way or another.
    while let Ok(Some(_)) = r.chunk().await {}
}

#[tokio::test]
async fn shutdown_ends_open_streams_after_the_drain_timeout() {
    let s = start(Config {
        drain_timeout: Duration::from_millis(300),
        drain_grace: Duration::ZERO,
        ..Config::default()
    })
    .await;
    let mut r = s.post("/v1/runs", &long_run(), None).await;
    assert!(r.chunk().await.unwrap().is_some());
    let Server { handle, base, .. } = s;
    handle.shutdown();
    // Read the stream to its end, slowly enough that it cannot finish in time.
    let mut tail = Vec::new();
    while let Some(c) = r.chunk().await.unwrap() {
        tail.extend_from_slice(&c);
        if tail.len() > 1 << 16 {
            tail.drain(..tail.len() - 4096);
        }
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    let text = String::from_utf8_lossy(&tail);
    let last: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["event"], "error");
    assert_eq!(last["kind"], "shutdown");
    tokio::time::timeout(Duration::from_secs(5), handle.wait())
        .await
        .expect("the server stops")
        .unwrap();
    assert!(
        Client::new()
            .get(format!("{base}/healthz"))
            .send()
            .await
            .is_err(),
        "no longer accepting"
    );
}

#[tokio::test]
async fn shutdown_lets_short_runs_finish() {
    let s = start(Config {
        drain_timeout: Duration::from_secs(20),
        drain_grace: Duration::ZERO,
        ..Config::default()
    })
    .await;
    let mut r = s.post("/v1/runs", &two_dof(20.0, 0.001, "bdf"), None).await;
    assert!(r.chunk().await.unwrap().is_some());
    s.handle.shutdown();
    let text = r.text().await.unwrap();
    assert!(text.trim_end().ends_with('}'));
    let last: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(
        last["event"], "summary",
        "completed within the drain timeout"
    );
    s.handle.wait().await.unwrap();
}

// ---------------------------------------------------------------- the binary

/// `excavator-dyn serve` as a child process; its address comes from its startup log line.
struct Child_ {
    child: Child,
    addr: SocketAddr,
}

fn serve_binary(extra: &[&str]) -> Child_ {
    let mut child = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--log-format", "json"])
        .args(extra)
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let addr = loop {
        let line = lines.next().expect("a startup log line").unwrap();
        if let Some(i) = line.find("listening on http://") {
            let rest = &line[i + "listening on http://".len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == ':'))
                .unwrap_or(rest.len());
            break rest[..end].parse().unwrap();
        }
    };
    // Keep draining the log so that the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    Child_ { child, addr }
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

#[tokio::test]
async fn a_million_samples_stream_in_bounded_memory() {
    let mut server = serve_binary(&[]);
    let pid = server.child.id();
    let client = Client::new();
    let url = format!("http://{}/v1/runs", server.addr);
    let before = rss_kib(pid);
    let started = Instant::now();
    let mut r = client
        .post(url)
        .header(CONTENT_TYPE, "application/json")
        .body(long_run().to_string())
        .send()
        .await
        .unwrap();
    let (mut bytes, mut lines, mut peak) = (0usize, 0usize, before);
    let mut progress = ProgressCount::default();
    let mut tail = Vec::new();
    while let Some(c) = r.chunk().await.unwrap() {
        bytes += c.len();
        lines += c.iter().filter(|&&b| b == b'\n').count();
        progress.feed(&c);
        tail.extend_from_slice(&c);
        if tail.len() > 8192 {
            tail.drain(..tail.len() - 4096);
        }
        peak = peak.max(rss_kib(pid));
    }
    let elapsed = started.elapsed();
    assert!(String::from_utf8_lossy(&tail).contains("\"event\":\"summary\""));
    assert_eq!(lines - progress.n, 4 + 1_000_001 + 1);
    eprintln!(
        "{bytes} bytes in {:.2} s; server RSS {before} KiB before, {peak} KiB peak",
        elapsed.as_secs_f64()
    );
    // Measured: +1.6 to +4.8 MiB. Keeping every sample (O(N)) adds about 35 MiB over
    // these 10⁶ samples, buffering the NDJSON text far more: 8 MiB separates the two.
    assert!(
        peak - before < 8 * 1024,
        "RSS grew by {} KiB while streaming",
        peak - before
    );
    let _ = server.child.kill();
    let _ = server.child.wait();
}

#[tokio::test]
async fn sigterm_stops_the_binary_gracefully() {
    // The stream must outlast grace + timeout (0.7 s): this reader takes ≥ 1 ms a chunk over
    // the ~88 MB of 10⁶ samples in ≥ 2 700 chunks (7.4 s measured). With the default grace
    // of 5 s the margin was only that of the timer's rounding.
    let mut server = serve_binary(&["--drain-grace-s", "0.5", "--drain-timeout-s", "0.2"]);
    let client = Client::new();
    let base = format!("http://{}", server.addr);
    assert_eq!(
        client
            .get(format!("{base}/readyz"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    let mut r = client
        .post(format!("{base}/v1/runs"))
        .header(CONTENT_TYPE, "application/json")
        .body(long_run().to_string())
        .send()
        .await
        .unwrap();
    assert!(r.chunk().await.unwrap().is_some());
    let killed = Command::new("kill")
        .args(["-TERM", &server.child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    // The last few KiB of the stream: the final event may arrive split over two reads.
    let (mut tail, mut total) = (Vec::new(), 0usize);
    let ended = loop {
        match r.chunk().await {
            Ok(Some(c)) => {
                total += c.len();
                tail.extend_from_slice(&c);
                if tail.len() > 8192 {
                    tail.drain(..tail.len() - 4096);
                }
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            end => break end,
        }
    };
    assert!(
        String::from_utf8_lossy(&tail).contains("\"kind\":\"shutdown\""),
        "the open stream ends with a shutdown error event; it ended with {ended:?} after \
         {total} bytes: {}",
        String::from_utf8_lossy(&tail[tail.len().saturating_sub(300)..])
    );
    let started = Instant::now();
    let status = loop {
        if let Some(s) = server.child.try_wait().unwrap() {
            break s;
        }
        assert!(started.elapsed() < Duration::from_secs(10), "still running");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "exit status {status}");
}
