//! Service hardening against the real release server process: declared sizes, lenient
//! JSON, request ids in logs, slow and idle connections, the connection cap, the drain,
//! and bounded memory for sweeps and validation (peak RSS within the deployment's
//! 384 MiB memory limit).
//!
//! `cargo test --release --test hardening -- --nocapture --test-threads 1` prints the
//! peak RSS of each memory reproduction.

use reqwest::header::CONTENT_TYPE;
use reqwest::{Client, StatusCode};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_excavator-dyn");

/// Guards against a hung server (a failure, not a timing assertion).
const HANG: Duration = Duration::from_secs(60);

/// The deployment's memory limit (deploy/k8s/deployment.yaml).
const MEMORY_LIMIT_MIB: f64 = 384.0;

/// `excavator-dyn serve` as a child process with its whole log kept, killed when dropped.
struct ServerProcess {
    child: Child,
    addr: SocketAddr,
    log: Arc<Mutex<Vec<String>>>,
}

impl ServerProcess {
    fn start(extra: &[&str]) -> ServerProcess {
        let mut cmd = Command::new(BIN);
        cmd.args(["serve", "--addr", "127.0.0.1:0"])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        for (key, _) in std::env::vars_os() {
            let k = key.to_string_lossy();
            if k.starts_with("EXCAVATOR_DYN_") || k == "RUST_LOG" {
                cmd.env_remove(&key);
            }
        }
        let mut child = cmd.spawn().expect("the server binary starts");
        let stderr = child.stderr.take().expect("piped stderr");
        let log = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = mpsc::channel();
        let keep = Arc::clone(&log);
        std::thread::spawn(move || {
            let mut tx = Some(tx);
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(i) = line.find("listening on http://") {
                    let rest = &line[i + "listening on http://".len()..];
                    let end = rest
                        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == ':'))
                        .unwrap_or(rest.len());
                    if let (Some(tx), Ok(addr)) = (tx.take(), rest[..end].parse()) {
                        let _ = tx.send(addr);
                    }
                }
                keep.lock().unwrap().push(line);
            }
        });
        let addr = rx.recv_timeout(HANG).expect("the server logs its address");
        ServerProcess { child, addr, log }
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }

    /// Peak resident memory of the process so far [MiB] (VmHWM).
    fn peak_rss_mib(&self) -> f64 {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id()))
            .expect("/proc status");
        let kib: f64 = status
            .lines()
            .find_map(|l| l.strip_prefix("VmHWM:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .expect("a VmHWM line");
        kib / 1024.0
    }

    fn terminate(&self) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(status.success());
    }

    fn assert_running(&mut self) {
        if let Some(status) = self.child.try_wait().expect("child status") {
            panic!("the server exited: {status}\n{}", self.log());
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let log = self.log();
            let tail: Vec<&str> = log.lines().rev().take(30).collect();
            eprintln!("--- last lines of the server log ---");
            for l in tail.into_iter().rev() {
                eprintln!("{l}");
            }
        }
    }
}

/// Send raw bytes, then read what comes back until the server closes or `wait` passes.
fn raw(addr: SocketAddr, bytes: &[u8], wait: Duration) -> String {
    let mut s = TcpStream::connect(addr).expect("connects");
    s.set_read_timeout(Some(wait)).unwrap();
    let _ = s.write_all(bytes);
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = s.read(&mut buf) {
        if n == 0 {
            break;
        }
        out.extend_from_slice(&buf[..n]);
        if out.windows(4).any(|w| w == b"\r\n\r\n") && !out.starts_with(b"HTTP/1.1 100") {
            break;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn status_of(response: &str) -> u16 {
    response
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

/// Whether the server has closed `s` (EOF or reset) within `wait`.
fn closed_by_server(s: &mut TcpStream, wait: Duration) -> bool {
    s.set_read_timeout(Some(wait)).unwrap();
    let mut buf = [0u8; 4096];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return true,
            Ok(_) => continue,
            Err(e) => {
                return !matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                )
            }
        }
    }
}

const SMALL: &str = r#"{"model":{"kind":"matrices","coordinates":["x1","x2"],
  "M":[[1,0],[0,2]],"F":[[0.4,-0.1],[-0.1,0.3]],"K":[[40,-10],[-10,20]]},
  "initial":{"displacement":{"x1":0.01}},"sampling":{"t_end_s":2,"interval_s":0.01}}"#;

fn post_json(addr: SocketAddr, path: &str, extra_headers: &str, body: &str) -> String {
    let head = format!(
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\n{extra_headers}Content-Length: {}\r\n\
         Connection: close\r\n\r\n",
        body.len()
    );
    let mut bytes = head.into_bytes();
    bytes.extend_from_slice(body.as_bytes());
    let mut s = TcpStream::connect(addr).expect("connects");
    s.set_read_timeout(Some(HANG)).unwrap();
    s.write_all(&bytes).unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

#[test]
fn declared_sizes_over_the_limit_get_413_at_once() {
    let server = ServerProcess::start(&[]);
    // Expect: 100-continue with a large declared body: 413, never `100 Continue`.
    let r = raw(
        server.addr,
        b"POST /v1/runs HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
          Expect: 100-continue\r\nContent-Length: 5000000\r\n\r\n",
        HANG,
    );
    assert_eq!(status_of(&r), 413, "{r}");
    // A declared body that never comes: 413 without waiting for it.
    let r = raw(
        server.addr,
        b"POST /v1/validate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
          Content-Length: 900000000\r\n\r\n",
        HANG,
    );
    assert_eq!(status_of(&r), 413, "{r}");
    assert!(r.contains("max_body_bytes") || r.contains("application/problem+json"));
}

#[test]
fn lenient_json_encodings_and_charsets_are_refused() {
    let server = ServerProcess::start(&[]);
    let json_ct = "Content-Type: application/json\r\n";
    let array = SMALL.replace(
        r#""sampling":{"t_end_s":2,"interval_s":0.01}"#,
        r#""sampling":[2.0,0.01]"#,
    );
    let r = post_json(server.addr, "/v1/validate", json_ct, &array);
    assert_eq!(status_of(&r), 422, "{r}");
    assert!(r.contains(r#""pointer":"/sampling""#), "{r}");
    let twice = SMALL.replace(
        r#""kind":"matrices","#,
        r#""kind":"matrices","kind":"matrices","#,
    );
    let r = post_json(server.addr, "/v1/validate", json_ct, &twice);
    assert_eq!(status_of(&r), 422, "{r}");
    assert!(r.contains(r#""pointer":"/model/kind""#), "{r}");
    assert!(r.contains("duplicate"), "{r}");
    let dup_map = SMALL.replace(
        r#"{"displacement":{"x1":0.01}}"#,
        r#"{"displacement":{"x1":0.01,"x1":0.02}}"#,
    );
    let r = post_json(server.addr, "/v1/validate", json_ct, &dup_map);
    assert_eq!(status_of(&r), 422, "{r}");
    assert!(r.contains(r#""pointer":"/initial/displacement/x1""#), "{r}");
    for enc in ["gzip", "br"] {
        let headers = format!("{json_ct}Content-Encoding: {enc}\r\n");
        let r = post_json(server.addr, "/v1/validate", &headers, SMALL);
        assert_eq!(status_of(&r), 415, "{enc}: {r}");
    }
    let r = post_json(
        server.addr,
        "/v1/validate",
        "Content-Type: application/json; charset=utf-16\r\n",
        SMALL,
    );
    assert_eq!(status_of(&r), 415, "{r}");
    let r = post_json(
        server.addr,
        "/v1/validate",
        "Content-Type: application/json; charset=utf-8\r\n",
        SMALL,
    );
    assert_eq!(status_of(&r), 204, "{r}");
}

#[test]
fn request_ids_cannot_inject_log_fields() {
    let server = ServerProcess::start(&["--log-format", "text"]);
    let evil = r#"abc" status=500 route=/admin injected="1"#;
    let r = raw(
        server.addr,
        format!(
            "GET /healthz HTTP/1.1\r\nHost: x\r\nx-request-id: {evil}\r\nConnection: close\r\n\r\n"
        )
        .as_bytes(),
        HANG,
    );
    assert_eq!(status_of(&r), 200, "{r}");
    let echoed = r
        .lines()
        .find_map(|l| l.strip_prefix("x-request-id: "))
        .expect("a request id is echoed");
    assert!(!echoed.contains('"') && !echoed.contains(' '), "{echoed}");
    let good = "trace-42:abc";
    let r = raw(
        server.addr,
        format!(
            "GET /healthz HTTP/1.1\r\nHost: x\r\nx-request-id: {good}\r\nConnection: close\r\n\r\n"
        )
        .as_bytes(),
        HANG,
    );
    assert!(r.contains(&format!("x-request-id: {good}")), "{r}");
    // A path with quotes and spaces is logged escaped, as one quoted value.
    let _ = raw(
        server.addr,
        b"GET /x%22%20status=500 HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n",
        HANG,
    );
    std::thread::sleep(Duration::from_millis(300));
    let log = server.log();
    assert!(!log.contains("injected=\"1"), "{log}");
    assert!(log.contains(good), "{log}");
    assert!(!log.contains("route=/admin"), "{log}");
}

#[test]
fn slow_and_idle_connections_are_closed_and_healthz_answers_under_the_attack() {
    let mut server = ServerProcess::start(&[
        "--max-connections",
        "64",
        "--header-read-timeout-s",
        "2",
        "--keep-alive-timeout-s",
        "1",
        "--body-read-timeout-s",
        "2",
        "--log-format",
        "json",
    ]);
    let addr = server.addr;
    // 200 idle sockets, 100 that trickle a header, 50 that trickle a body: far over the cap.
    let mut idle: Vec<TcpStream> = (0..200)
        .map(|_| TcpStream::connect(addr).unwrap())
        .collect();
    let mut slow_head: Vec<TcpStream> = (0..100)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            let _ = s.write_all(b"POST /v1/runs HTTP/1.1\r\nHost: x\r\n");
            s
        })
        .collect();
    let mut slow_body: Vec<TcpStream> = (0..50)
        .map(|_| {
            let mut s = TcpStream::connect(addr).unwrap();
            let _ = s.write_all(
                b"POST /v1/validate HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n\
                  Content-Length: 1000\r\n\r\n{",
            );
            s
        })
        .collect();
    // Under the attack, health checks on new connections are answered.
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _runtime = rt.enter();
    let client = Client::builder().timeout(HANG).build().unwrap();
    for _ in 0..5 {
        let r = rt
            .block_on(client.get(server.url("/healthz")).send())
            .expect("/healthz answers");
        assert_eq!(r.status(), StatusCode::OK);
        // Keep trickling, a byte each 0.5 s: the header and body deadlines still apply.
        for s in slow_head.iter_mut().chain(slow_body.iter_mut()) {
            let _ = s.write_all(b" ");
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    // Every attacking socket has been closed by the server (timeouts or eviction).
    let started = Instant::now();
    for s in idle
        .iter_mut()
        .chain(slow_head.iter_mut())
        .chain(slow_body.iter_mut())
    {
        let left = HANG.saturating_sub(started.elapsed());
        assert!(closed_by_server(s, left), "a socket was never closed");
    }
    // Which of the flood's sockets were evicted and which timed out depends on how fast the
    // server accepted them (a loaded machine can evict them all): idle sockets opened after
    // it, far under the cap, are closed by the keep-alive timeout alone.
    let mut late: Vec<TcpStream> = (0..3).map(|_| TcpStream::connect(addr).unwrap()).collect();
    for s in late.iter_mut() {
        let left = HANG.saturating_sub(started.elapsed());
        assert!(closed_by_server(s, left), "an idle socket was never closed");
    }
    server.assert_running();
    let metrics = rt
        .block_on(async {
            client
                .get(server.url("/metrics"))
                .send()
                .await?
                .text()
                .await
        })
        .unwrap();
    let closed = |reason: &str| -> f64 {
        metrics
            .lines()
            .find_map(|l| {
                l.strip_prefix(&format!(
                    "excavator_dyn_connections_closed_total{{reason=\"{reason}\"}} "
                ))
            })
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {reason} count in\n{metrics}"))
    };
    assert!(closed("evicted") >= 1.0, "{metrics}");
    assert!(
        closed("idle") + closed("header-timeout") >= 1.0,
        "{metrics}"
    );
    let limits: Value = rt
        .block_on(async {
            client
                .get(server.url("/v1/limits"))
                .send()
                .await?
                .json()
                .await
        })
        .unwrap();
    assert_eq!(limits["max_connections"], 64);
    assert_eq!(limits["header_read_timeout_s"], 2.0);
    assert_eq!(limits["keep_alive_timeout_s"], 1.0);
    assert_eq!(limits["body_read_timeout_s"], 2.0);
}

/// A 2-DOF run that takes long and streams 10⁶ samples.
fn long_run() -> String {
    SMALL
        .replace(
            r#""sampling":{"t_end_s":2,"interval_s":0.01}"#,
            r#""sampling":{"t_end_s":1000,"interval_s":0.001},"direct":{"method":"none"}"#,
        )
        .to_string()
}

#[test]
fn sigterm_fails_readiness_first_then_ends_slow_streams_with_shutdown() {
    let server = ServerProcess::start(&[
        "--drain-grace-s",
        "1.5",
        "--drain-timeout-s",
        "1",
        "--log-format",
        "json",
    ]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let client = Client::new();
    rt.block_on(async {
        let mut stream = client
            .post(server.url("/v1/runs"))
            .header(CONTENT_TYPE, "application/json")
            .body(long_run())
            .send()
            .await
            .unwrap();
        assert_eq!(stream.status(), StatusCode::OK);
        assert!(stream.chunk().await.unwrap().is_some());
        server.terminate();
        tokio::time::sleep(Duration::from_millis(300)).await;
        // The grace: readiness fails, and a new connection is still served.
        let ready = Client::new().get(server.url("/readyz")).send().await;
        assert_eq!(
            ready.expect("still accepting").status(),
            StatusCode::SERVICE_UNAVAILABLE
        );
        let health = Client::new().get(server.url("/healthz")).send().await;
        assert_eq!(health.expect("still accepting").status(), StatusCode::OK);
        // A slow reader: its stream ends with `shutdown` and a proper end of body.
        let mut tail = Vec::new();
        loop {
            match stream.chunk().await {
                Ok(Some(c)) => {
                    tail.extend_from_slice(&c);
                    if tail.len() > 1 << 16 {
                        tail.drain(..tail.len() - 4096);
                    }
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
                Ok(None) => break,
                Err(e) => panic!("the stream was cut: {e}"),
            }
        }
        let text = String::from_utf8_lossy(&tail);
        let last: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
        assert_eq!(last["event"], "error", "{last}");
        assert_eq!(last["kind"], "shutdown", "{last}");
    });
    // After the drain, the listener is closed.
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        TcpStream::connect(server.addr).is_err() || {
            let mut s = TcpStream::connect(server.addr).unwrap();
            closed_by_server(&mut s, Duration::from_secs(5))
        }
    );
}

// ------------------------------------------------------------ bounded memory

/// A chain of `n` masses, springs and dampers in triplet form (a compact body for a large
/// model).
fn chain(n: usize) -> Value {
    let (mut mr, mut mc, mut mv) = (vec![], vec![], vec![]);
    let (mut kr, mut kc, mut kv) = (vec![], vec![], vec![]);
    for i in 0..n {
        mr.push(i);
        mc.push(i);
        mv.push(1.0 + (i % 7) as f64 * 0.1);
        kr.push(i);
        kc.push(i);
        kv.push(2000.0);
        if i + 1 < n {
            kr.extend([i, i + 1]);
            kc.extend([i + 1, i]);
            kv.extend([-1000.0, -1000.0]);
        }
    }
    json!({
        "kind": "matrices",
        "coordinates": (0..n).map(|i| format!("q{i}")).collect::<Vec<_>>(),
        "M": {"rows": mr, "cols": mc, "values": mv},
        "F": {"rows": kr.clone(), "cols": kc.clone(),
              "values": kv.iter().map(|v| v * 1e-3).collect::<Vec<_>>()},
        "K": {"rows": kr, "cols": kc, "values": kv},
    })
}

/// A sweep of `cases` runs of an `n`-DOF chain; `short`: 0.5 s at 10 ms, else the default
/// sampling (10 s at 5 ms).
fn sweep_body(n: usize, cases: usize, short: bool) -> String {
    let sampling = if short {
        json!({"t_end_s": 0.5, "interval_s": 0.01})
    } else {
        json!({})
    };
    json!({
        "base": {
            "model": chain(n),
            "initial": {"displacement": {"q0": 0.01}},
            "sampling": sampling,
            "direct": {"method": "none"},
        },
        "vary": {"/damping_threshold": {"from": 0.01, "to": 0.5, "steps": cases}},
    })
    .to_string()
}

async fn post(client: &Client, url: String, body: String) -> (StatusCode, String) {
    let r = client
        .post(url)
        .header(CONTENT_TYPE, "application/json")
        .body(body)
        .send()
        .await
        .expect("an answer");
    let status = r.status();
    (status, r.text().await.unwrap_or_default())
}

#[test]
fn sweeps_and_validation_stay_within_the_memory_limit() {
    let mut server = ServerProcess::start(&["--max-concurrent-runs", "2", "--log-format", "json"]);
    let rt = tokio::runtime::Runtime::new().unwrap();
    let _runtime = rt.enter();
    let client = Client::builder().timeout(HANG * 3).build().unwrap();
    let report = |what: &str, server: &ServerProcess| {
        let peak = server.peak_rss_mib();
        println!("{what}: peak RSS {peak:.0} MiB");
        assert!(
            peak <= MEMORY_LIMIT_MIB,
            "{what}: peak RSS {peak:.0} MiB over {MEMORY_LIMIT_MIB} MiB"
        );
    };
    rt.block_on(async {
        // 1000 cases of a 500-DOF model: refused for its cost before anything is built.
        let body = sweep_body(500, 1000, false);
        let (status, text) = post(&client, server.url("/v1/sweeps"), body).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{text}");
        assert!(text.contains("max_sweep_cost"), "{text}");
        report("1000 × 500 DOF sweep", &server);
        // 2000 DOF, 40 cases: the same.
        let (status, text) = post(
            &client,
            server.url("/v1/sweeps"),
            sweep_body(2000, 40, false),
        )
        .await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{text}");
        assert!(text.contains("max_sweep_cost"), "{text}");
        report("40 × 2000 DOF sweep", &server);
        // Four sweeps of 500 DOF at once, two run slots: what is accepted completes.
        let sweeps: Vec<_> = (0..4)
            .map(|_| post(&client, server.url("/v1/sweeps"), sweep_body(500, 6, true)))
            .collect();
        let mut completed = 0;
        for (status, text) in futures_util::future::join_all(sweeps).await {
            match status {
                StatusCode::OK => {
                    let last: Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
                    assert_eq!(last["event"], "sweep_summary", "{last}");
                    assert_eq!(last["failed"], 0, "{last}");
                    completed += 1;
                }
                StatusCode::SERVICE_UNAVAILABLE => {}
                other => panic!("{other}: {text}"),
            }
        }
        assert!(completed >= 1);
        report("4 × 6 cases of 500 DOF, 2 slots", &server);
        // 24 validations of a 2000-DOF model at once: each one valid or refused for
        // capacity (503), within the memory budget.
        let body = json!({"model": chain(2000), "direct": {"method": "none"}}).to_string();
        let checks: Vec<_> = (0..24)
            .map(|_| post(&client, server.url("/v1/validate"), body.clone()))
            .collect();
        let mut valid = 0;
        for (status, text) in futures_util::future::join_all(checks).await {
            match status {
                StatusCode::NO_CONTENT => valid += 1,
                StatusCode::SERVICE_UNAVAILABLE => assert!(text.contains("capacity"), "{text}"),
                other => panic!("{other}: {text}"),
            }
        }
        assert!(valid >= 1);
        report("24 × 2000 DOF validations", &server);
    });
    server.assert_running();
    assert!(!server.log().contains("panicked"), "{}", server.log());
}
