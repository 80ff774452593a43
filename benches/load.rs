//! Load against the release server process on loopback: the default machine's run request
//! from 2, 32 and 256 connections (closed loop, keep-alive), two run slots and a wait
//! queue of 256 places (`LOAD_QUEUE`; 0: no queue, every request beyond the two slots gets
//! 503 at once). Per level:
//! accepted runs per second, p50/p99 of the accepted runs (request sent to the last byte
//! of the stream), p99 of the 503 refusals. wrk cannot split latency by status; this can.
//!
//!   cargo bench --bench load                      # 15 s per level
//!   LOAD_SECONDS=30 LOAD_LEVELS=2,32,256,1024 cargo bench --bench load
//!   LOAD_QUEUE=0 cargo bench --bench load          # no queue: 503 at once

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_excavator-dyn");

#[derive(Default)]
struct Tally {
    ok: Vec<f64>,
    refused: Vec<f64>,
    other: usize,
    errors: usize,
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

async fn level(url: &str, body: &str, connections: usize, seconds: f64) -> Tally {
    let tally = Arc::new(Mutex::new(Tally::default()));
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let mut tasks = Vec::new();
    for _ in 0..connections {
        // One client per connection: one keep-alive connection each, as wrk has.
        let client = reqwest::Client::builder()
            .pool_max_idle_per_host(1)
            .build()
            .unwrap();
        let (url, body, tally) = (url.to_string(), body.to_string(), Arc::clone(&tally));
        tasks.push(tokio::spawn(async move {
            let mut local = Tally::default();
            while Instant::now() < until {
                let started = Instant::now();
                let sent = client
                    .post(&url)
                    .header("content-type", "application/json")
                    .body(body.clone())
                    .send()
                    .await;
                let Ok(response) = sent else {
                    local.errors += 1;
                    continue;
                };
                let status = response.status().as_u16();
                if response.bytes().await.is_err() {
                    local.errors += 1;
                    continue;
                }
                let ms = started.elapsed().as_secs_f64() * 1e3;
                match status {
                    200 => local.ok.push(ms),
                    503 => local.refused.push(ms),
                    _ => local.other += 1,
                }
            }
            let mut t = tally.lock().unwrap();
            t.ok.extend(local.ok);
            t.refused.extend(local.refused);
            t.other += local.other;
            t.errors += local.errors;
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    Arc::try_unwrap(tally)
        .ok()
        .map(|m| m.into_inner().unwrap())
        .unwrap_or_default()
}

fn main() {
    // `cargo bench` passes --bench; nothing else to parse.
    let seconds: f64 = std::env::var("LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15.0);
    let levels: Vec<usize> = std::env::var("LOAD_LEVELS")
        .unwrap_or_else(|_| "2,32,256".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let queue = std::env::var("LOAD_QUEUE").unwrap_or_else(|_| "256".into());
    let body = String::from_utf8(
        Command::new(BIN)
            .arg("example")
            .output()
            .expect("the binary prints its example")
            .stdout,
    )
    .unwrap();
    let mut child = Command::new(BIN)
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--max-concurrent-runs",
            "2",
            "--max-queued-runs",
            &queue,
            "--log-format",
            "json",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the server starts");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let addr = loop {
        let line = lines.next().expect("a startup line").unwrap();
        if let Some(i) = line.find("listening on http://") {
            let rest = &line[i + "listening on http://".len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == ':'))
                .unwrap_or(rest.len());
            break rest[..end].to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let url = format!("http://{addr}/v1/runs");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(level(&url, &body, 2, 3.0)); // warm-up
    println!("two run slots, {queue} places in the wait queue");
    println!(
        "| connections | accepted runs/s | accepted p50 / p99 [ms] | 503/s | 503 p50 / p99 [ms] | other, errors |"
    );
    println!("|---|---|---|---|---|---|");
    for &c in &levels {
        let mut t = rt.block_on(level(&url, &body, c, seconds));
        let runs = t.ok.len() as f64 / seconds;
        let refused = t.refused.len() as f64 / seconds;
        let (p50, p99) = (percentile(&mut t.ok, 0.5), percentile(&mut t.ok, 0.99));
        let (r50, r99) = (
            percentile(&mut t.refused, 0.5),
            percentile(&mut t.refused, 0.99),
        );
        println!(
            "| {c} | {runs:.0} | {p50:.2} / {p99:.2} | {refused:.0} | {r50:.3} / {r99:.3} | {}, {} |",
            t.other, t.errors
        );
    }
    let _ = child.kill();
    let _ = child.wait();
}
