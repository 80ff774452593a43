//! The hostile-request corpus against the real release server process: every case gets its
//! documented 4xx problem document on every POST endpoint, pass after pass, the server keeps
//! answering, and its resident memory returns to the level it had after the warm-up.
//!
//! `cargo test --release --test hostile_memory -- --nocapture` prints the RSS of each pass.

mod common;

use common::hostile::{self, Case};

use reqwest::header::CONTENT_TYPE;
use reqwest::{Client, StatusCode};
use serde_json::Value;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_excavator-dyn");

/// Passes of the whole corpus after the warm-up (every case on every endpoint it applies to).
const PASSES: usize = 24;

/// Guards against a hung server (a failure, not a timing assertion).
const HANG: Duration = Duration::from_secs(120);

/// Log lines of the child kept for the failure report.
const LOG_TAIL: usize = 20;

/// `excavator-dyn serve` as a child process, killed when dropped (also on a panic, when the
/// tail of its log is printed).
struct ServerProcess {
    child: Child,
    addr: SocketAddr,
    log: Arc<Mutex<VecDeque<String>>>,
}

impl ServerProcess {
    fn start() -> ServerProcess {
        let mut cmd = Command::new(BIN);
        cmd.args(["serve", "--addr", "127.0.0.1:0", "--log-format", "json"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        // The documented defaults, whatever the environment of the test says.
        for (key, _) in std::env::vars_os() {
            let k = key.to_string_lossy();
            if k.starts_with("EXCAVATOR_DYN_") || k == "RUST_LOG" {
                cmd.env_remove(&key);
            }
        }
        let mut child = cmd.spawn().expect("the server binary starts");
        let stderr = child.stderr.take().expect("piped stderr");
        let log = Arc::new(Mutex::new(VecDeque::with_capacity(LOG_TAIL)));
        let (tx, rx) = mpsc::channel();
        let tail = log.clone();
        // Reads the log to its end, so that the child never blocks on a full pipe.
        std::thread::spawn(move || {
            let mut tx = Some(tx);
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(addr) = listening_addr(&line) {
                    if let Some(tx) = tx.take() {
                        let _ = tx.send(addr);
                    }
                }
                let mut tail = tail.lock().unwrap();
                if tail.len() == LOG_TAIL {
                    tail.pop_front();
                }
                tail.push_back(line);
            }
        });
        let mut server = ServerProcess {
            child,
            addr: "0.0.0.0:0".parse().unwrap(),
            log,
        };
        server.addr = rx
            .recv_timeout(HANG)
            .expect("the server logs `listening on http://ADDR`");
        server
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    fn assert_running(&mut self) {
        if let Some(status) = self.child.try_wait().expect("child status") {
            panic!("the server exited: {status}");
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            eprintln!("--- last lines of the server log ---");
            for line in self.log.lock().map(|l| l.clone()).unwrap_or_default() {
                eprintln!("{line}");
            }
        }
    }
}

/// The address of the startup line `listening on http://ADDR` (text or JSON log).
fn listening_addr(line: &str) -> Option<SocketAddr> {
    let rest = &line[line.find("listening on http://")? + "listening on http://".len()..];
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == ':'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

/// VmRSS of a process [KiB].
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc status");
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("a VmRSS line")
}

fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

/// Sends one case to one endpoint and checks the problem document.
async fn check(client: &Client, server: &ServerProcess, case: &Case, path: &str) {
    let name = &case.name;
    if case.status == 413 {
        // The server answers before the body is in and closes: read it off the wire.
        let (code, ctype) = raw_post(server.addr, path, &case.body).await;
        assert_eq!(code, 413, "{name} on {path}");
        assert_eq!(ctype, "application/problem+json", "{name} on {path}");
        return;
    }
    let mut req = client.post(server.url(path)).body(case.body.clone());
    if !case.content_type.is_empty() {
        req = req.header(CONTENT_TYPE, &case.content_type);
    }
    let r = req
        .send()
        .await
        .unwrap_or_else(|e| panic!("{name} on {path}: {e}"));
    assert_eq!(r.status().as_u16(), case.status, "{name} on {path}");
    let ctype = r
        .headers()
        .get(CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    assert_eq!(ctype, "application/problem+json", "{name} on {path}");
    let p: Value = r
        .json()
        .await
        .unwrap_or_else(|e| panic!("{name} on {path}: not a JSON document: {e}"));
    assert_eq!(
        p["status"].as_u64(),
        Some(case.status as u64),
        "{name}: {p}"
    );
    assert!(
        p["type"].is_string() && p["title"].is_string() && p["detail"].is_string(),
        "{name} on {path}: {p}"
    );
    if let Some(ptr) = &case.pointer {
        let errors = p["errors"].as_array().expect("errors");
        assert!(
            errors.iter().any(|e| e["pointer"]
                .as_str()
                .is_some_and(|s| hostile::pointer_matches(s, ptr))),
            "{name} on {path}: no error at {ptr}: {p}"
        );
    }
}

/// [`common::raw_post`], bounded in time.
async fn raw_post(addr: SocketAddr, path: &str, body: &[u8]) -> (u16, String) {
    tokio::time::timeout(HANG, common::raw_post(&addr.to_string(), path, body))
        .await
        .unwrap_or_else(|_| panic!("no answer to a large body on {path}"))
}

async fn healthz(client: &Client, server: &mut ServerProcess) {
    server.assert_running();
    let r = client
        .get(server.url("/healthz"))
        .send()
        .await
        .expect("/healthz answers");
    assert_eq!(r.status(), StatusCode::OK, "the server still answers");
}

/// One pass: every case against every endpoint; returns the number of requests.
async fn pass(client: &Client, server: &mut ServerProcess, cases: &[Case]) -> usize {
    let mut n = 0;
    for case in cases {
        for path in hostile::ENDPOINTS {
            if let Some(c) = hostile::adapt(case, path) {
                check(client, server, &c, path).await;
                n += 1;
            }
        }
    }
    healthz(client, server).await;
    n
}

/// A valid default run (the embedded machine) to its summary.
async fn default_run(client: &Client, server: &ServerProcess, body: &str) {
    let r = client
        .post(server.url("/v1/runs"))
        .header(CONTENT_TYPE, "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("a default run");
    assert_eq!(r.status(), StatusCode::OK, "the default run");
    let text = r.text().await.expect("the event stream");
    let last: Value = serde_json::from_str(text.lines().last().expect("events")).expect("NDJSON");
    assert_eq!(last["event"], "summary", "the default run completes");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_corpus_leaves_memory_at_its_baseline() {
    let started = Instant::now();
    let example = Command::new(BIN)
        .arg("example")
        .output()
        .expect("`excavator-dyn example` runs");
    assert!(example.status.success(), "`excavator-dyn example` succeeds");
    let example = String::from_utf8(example.stdout).expect("UTF-8 request");
    let cases = hostile::cases();

    let mut server = ServerProcess::start();
    let pid = server.pid();
    let client = Client::builder()
        .timeout(HANG)
        .build()
        .expect("an HTTP client");

    // Ready: the startup line is logged once the socket is bound.
    let deadline = Instant::now() + HANG;
    loop {
        server.assert_running();
        match client.get(server.url("/readyz")).send().await {
            Ok(r) if r.status() == StatusCode::OK => break,
            _ if Instant::now() < deadline => tokio::time::sleep(Duration::from_millis(50)).await,
            other => panic!("/readyz never answered 200: {other:?}"),
        }
    }

    // Warm-up: a few valid runs and one pass of the corpus, then the baseline.
    for _ in 0..3 {
        default_run(&client, &server, &example).await;
    }
    let warm = pass(&client, &mut server, &cases).await;
    default_run(&client, &server, &example).await;
    let baseline = rss_kib(pid);
    // Allocator noise of a healthy server: max(8 MiB, 10 % of the baseline).
    let slack = (8 * 1024).max(baseline / 10);
    eprintln!(
        "hostile_memory: {} cases on up to {} endpoints = {warm} requests a pass; \
         RSS after the warm-up (baseline) {baseline} KiB ({:.1} MiB), slack {slack} KiB",
        cases.len(),
        hostile::ENDPOINTS.len(),
        mib(baseline)
    );

    let mut samples = Vec::with_capacity(PASSES);
    let mut requests = 0;
    for i in 0..PASSES {
        requests += pass(&client, &mut server, &cases).await;
        let rss = rss_kib(pid);
        samples.push(rss);
        eprintln!(
            "hostile_memory: pass {:2}: RSS {rss} KiB ({:+} KiB)",
            i + 1,
            rss as i64 - baseline as i64
        );
    }
    // A valid run still goes through after all that.
    default_run(&client, &server, &example).await;
    healthz(&client, &mut server).await;
    let fin = rss_kib(pid);
    let peak = samples.iter().copied().max().unwrap_or(fin);
    eprintln!(
        "hostile_memory: {requests} hostile requests; RSS baseline {baseline} KiB, \
         peak {peak} KiB, final {fin} KiB ({:+} KiB, slack {slack} KiB); {:.1} s",
        fin as i64 - baseline as i64,
        started.elapsed().as_secs_f64()
    );

    assert!(
        fin <= baseline + slack,
        "RSS did not return to its baseline: {fin} KiB after, {baseline} KiB before \
         (slack {slack} KiB); per pass {samples:?}"
    );
    // No steady climb: over the second half of the passes RSS may not rise at every step
    // by more than half the slack altogether (the noise of a healthy server goes up and down).
    let tail = &samples[samples.len() / 2..];
    let climbing = tail.windows(2).all(|w| w[1] >= w[0]);
    let rise = tail[tail.len() - 1].saturating_sub(tail[0]);
    assert!(
        !(climbing && rise > slack / 2),
        "RSS climbs pass after pass: {tail:?} KiB (+{rise} KiB, limit {} KiB)",
        slack / 2
    );
}
