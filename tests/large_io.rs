//! Large runs against the real release server process: `progress` events during the dense
//! eigen stage, a client that leaves during it frees its run permit without waiting for
//! the decomposition, and a run whose estimated cost exceeds the limits is refused before
//! any work (422 with the estimate).
//!
//! `cargo test --release --test large_io -- --nocapture` prints what each test measured.

use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_excavator-dyn");

/// Guards against a hung server (a failure, not a timing assertion).
const HANG: Duration = Duration::from_secs(60);

/// `excavator-dyn serve` as a child process, killed when dropped.
struct ServerProcess {
    child: Child,
    addr: SocketAddr,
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
        let (tx, rx) = mpsc::channel();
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
            }
        });
        let addr = rx.recv_timeout(HANG).expect("the server logs its address");
        ServerProcess { child, addr }
    }

    /// One value of the Prometheus text at `/metrics`.
    fn metric(&self, name: &str) -> f64 {
        let text = get(self.addr, "/metrics");
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{name} ")))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("no {name} in\n{text}"))
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn request(addr: SocketAddr, method: &str, path: &str, body: &str) -> TcpStream {
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\n\
         Content-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let mut s = TcpStream::connect(addr).expect("connects");
    s.set_read_timeout(Some(HANG)).unwrap();
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body.as_bytes()).unwrap();
    s
}

fn get(addr: SocketAddr, path: &str) -> String {
    let mut s = request(addr, "GET", path, "");
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

fn post(addr: SocketAddr, path: &str, body: &str) -> (u16, String) {
    let mut s = request(addr, "POST", path, body);
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}

/// A fixed-free chain of `n` masses as triplets, damping proportional to stiffness.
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

fn run_body(n: usize, sampling: Value) -> String {
    json!({
        "model": chain(n),
        "initial": {"displacement": {"q0": 0.01}},
        "sampling": sampling,
        "direct": {"method": "none"},
    })
    .to_string()
}

/// Read the stream until `want` appears in it; everything read so far.
fn read_until(s: &mut TcpStream, want: &str) -> String {
    let mut out = Vec::new();
    let mut buf = [0u8; 16 << 10];
    let until = Instant::now() + HANG;
    while Instant::now() < until {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(k) => out.extend_from_slice(&buf[..k]),
        }
        if String::from_utf8_lossy(&out).contains(want) {
            break;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[test]
fn progress_comes_during_the_eigen_stage_and_a_client_that_leaves_frees_its_permit() {
    // Two permits: the abandoned decomposition counts against them until it finishes.
    let server = ServerProcess::start(&["--max-concurrent-runs", "2"]);
    // 900 DOF: the dense decomposition of the 1800-state matrix takes seconds. Where the
    // request has a `modes` choice (large systems otherwise get their lowest modes by an
    // iterative solver, which checks its control itself), every mode is asked for: dense.
    let openapi: Value = serde_json::from_str(
        get(server.addr, "/openapi.json")
            .split_once("\r\n\r\n")
            .map_or("", |(_, b)| b),
    )
    .expect("the OpenAPI document");
    let mut body: Value =
        serde_json::from_str(&run_body(900, json!({"t_end_s": 0.1, "interval_s": 0.01}))).unwrap();
    if !openapi["components"]["schemas"]["RunRequest"]["properties"]["modes"].is_null() {
        body["modes"] = json!("all");
    }
    let mut s = request(server.addr, "POST", "/v1/runs", &body.to_string());
    let seen = read_until(&mut s, "\"event\":\"progress\"");
    assert!(seen.contains("HTTP/1.1 200"), "{seen}");
    let line = seen
        .lines()
        .find(|l| l.contains("\"event\":\"progress\""))
        .expect("a progress event during the modes stage");
    let progress: Value = serde_json::from_str(line.trim()).expect("one JSON event per line");
    assert_eq!(progress["stage"], "modes", "{progress}");
    assert!(
        !seen.contains("\"event\":\"modes\""),
        "the modes stage had ended"
    );
    let fraction = progress["fraction"].as_f64().unwrap();
    assert!((0.0..1.0).contains(&fraction), "{progress}");
    assert!(progress["elapsed_s"].as_f64().unwrap() >= 0.5, "{progress}");
    assert_eq!(server.metric("excavator_dyn_runs_in_flight"), 1.0);

    // The client goes away in the middle of the decomposition.
    drop(s);
    let left = Instant::now();
    while server.metric("excavator_dyn_runs_in_flight") != 0.0 && left.elapsed() < HANG {
        std::thread::sleep(Duration::from_millis(20));
    }
    let freed_s = left.elapsed().as_secs_f64();
    // Freed without waiting for the decomposition, which is still computing.
    let abandoned = server.metric("excavator_dyn_abandoned_analyses");
    eprintln!("permit freed {freed_s:.3} s after the client left; abandoned analyses {abandoned}");
    assert_eq!(server.metric("excavator_dyn_runs_in_flight"), 0.0);
    assert!(freed_s < 1.0, "the permit was freed only after {freed_s} s");
    assert_eq!(abandoned, 1.0, "the decomposition had already finished");
    // A new run gets the permit (the abandoned one counts, but there are two).
    let (status, body) = post(
        server.addr,
        "/v1/runs",
        &run_body(3, json!({"t_end_s": 0.1, "interval_s": 0.01})),
    );
    assert_eq!(status, 200, "{body}");
    assert!(body.contains("\"event\":\"summary\""), "{body}");
}

#[test]
fn a_run_over_its_cost_limits_is_refused_before_any_work() {
    // 20 MiB and 1 s per run: a 150-DOF dense analysis (~26 MB estimated) does not fit.
    let server = ServerProcess::start(&[
        "--max-run-memory-bytes",
        "20971520",
        "--max-wall-time-s",
        "1",
    ]);
    let limits: Value = serde_json::from_str(
        get(server.addr, "/v1/limits")
            .split_once("\r\n\r\n")
            .map_or("", |(_, b)| b),
    )
    .expect("the limits as JSON");
    assert_eq!(limits["max_run_memory_bytes"], 20_971_520, "{limits}");

    let (status, body) = post(
        server.addr,
        "/v1/runs",
        &run_body(150, json!({"t_end_s": 0.1, "interval_s": 0.01})),
    );
    assert_eq!(status, 422, "{body}");
    let p: Value = serde_json::from_str(&body).expect("problem+json");
    assert!(p["type"].as_str().unwrap().ends_with("/cost"), "{p}");
    assert_eq!(p["errors"][0]["pointer"], "/model", "{p}");
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("max_run_memory_bytes"),
        "{p}"
    );
    let estimate = &p["estimate"];
    assert_eq!(estimate["dofs"], 150, "{p}");
    assert_eq!(estimate["max_run_memory_bytes"], 20_971_520, "{p}");
    assert!(
        estimate["memory_bytes"].as_f64().unwrap() > 20_971_520.0,
        "{p}"
    );

    // 100 DOF and 10⁵ samples: within memory, but seconds past the wall-time limit.
    let (status, body) = post(
        server.addr,
        "/v1/runs",
        &run_body(100, json!({"t_end_s": 1000.0, "interval_s": 0.01})),
    );
    assert_eq!(status, 422, "{body}");
    let p: Value = serde_json::from_str(&body).expect("problem+json");
    assert_eq!(p["errors"][0]["pointer"], "/sampling", "{p}");
    assert!(
        p["detail"].as_str().unwrap().contains("max_wall_time_s"),
        "{p}"
    );
    assert_eq!(p["errors"].as_array().map(Vec::len), Some(1), "{p}");
    assert!(p["estimate"]["seconds"].as_f64().unwrap() > 1.0, "{p}");

    // Refused before any work: no computation was started.
    let text = get(server.addr, "/metrics");
    assert!(
        !text.contains("excavator_dyn_runs_total{outcome=\"completed\"} 1"),
        "{text}"
    );
    assert_eq!(server.metric("excavator_dyn_runs_in_flight"), 0.0);
    // And a run that fits still runs.
    let (status, body) = post(
        server.addr,
        "/v1/runs",
        &run_body(20, json!({"t_end_s": 0.1, "interval_s": 0.01})),
    );
    assert_eq!(status, 200, "{body}");
}
