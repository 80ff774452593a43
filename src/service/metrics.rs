//! Prometheus metrics, hand-rolled with atomics (the set is small and fixed): requests by
//! route and status, runs in flight and by outcome, run durations, samples streamed, runs
//! refused for capacity.

use super::AppState;
use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Upper bounds of the run-duration histogram buckets [s].
const DURATION_BUCKETS_S: [f64; 12] = [
    0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 60.0,
];

/// How a computation ended, as a label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum RunEnd {
    Completed,
    Failed,
    Cancelled,
    Panicked,
}

impl RunEnd {
    fn label(self) -> &'static str {
        match self {
            RunEnd::Completed => "completed",
            RunEnd::Failed => "failed",
            RunEnd::Cancelled => "cancelled",
            RunEnd::Panicked => "panicked",
        }
    }
}

#[derive(Debug, Default)]
pub struct Metrics {
    requests: Mutex<BTreeMap<(String, u16), u64>>,
    runs_in_flight: AtomicI64,
    runs_ended: Mutex<BTreeMap<RunEnd, u64>>,
    runs_rejected_capacity: AtomicU64,
    runs_queued: AtomicI64,
    queue_timeouts: AtomicU64,
    runs_stalled: AtomicU64,
    connections_closed: Mutex<BTreeMap<&'static str, u64>>,
    samples_streamed: AtomicU64,
    duration_buckets: [AtomicU64; DURATION_BUCKETS_S.len()],
    duration_count: AtomicU64,
    /// Sum of durations in microseconds (an integer so that it can be atomic).
    duration_sum_us: AtomicU64,
}

fn bump<K: Ord>(map: &Mutex<BTreeMap<K, u64>>, key: K) {
    *lock(map).entry(key).or_insert(0) += 1;
}

impl Metrics {
    pub fn request(&self, route: &str, status: u16) {
        bump(&self.requests, (route.to_string(), status));
    }

    pub fn rejected_for_capacity(&self) {
        self.runs_rejected_capacity.fetch_add(1, Ordering::Relaxed);
    }

    /// A request took a place in the wait queue (+1) or left it (-1).
    pub fn queued(&self, delta: i64) {
        self.runs_queued.fetch_add(delta, Ordering::Relaxed);
    }

    /// A queued request waited `max_queue_wait_s` without a permit (and got 503).
    pub fn queue_timed_out(&self) {
        self.queue_timeouts.fetch_add(1, Ordering::Relaxed);
    }

    /// A run stopped because its client read nothing for the stall timeout.
    pub fn run_stalled(&self) {
        self.runs_stalled.fetch_add(1, Ordering::Relaxed);
    }

    /// A connection closed by the server, by reason (`header-timeout`, `idle`,
    /// `write-stall`, `evicted`, `refused`).
    pub fn connection_closed(&self, reason: &'static str) {
        bump(&self.connections_closed, reason);
    }

    pub fn samples_streamed(&self, count: usize) {
        self.samples_streamed
            .fetch_add(count as u64, Ordering::Relaxed);
    }

    pub fn runs_in_flight(&self) -> i64 {
        self.runs_in_flight.load(Ordering::Relaxed)
    }

    /// Count a computation in flight until the guard is finished or dropped.
    pub fn run_started(self: &Arc<Self>) -> RunGuard {
        self.runs_in_flight.fetch_add(1, Ordering::Relaxed);
        RunGuard {
            metrics: Arc::clone(self),
            started: Instant::now(),
            end: RunEnd::Panicked,
        }
    }

    fn run_ended(&self, end: RunEnd, started: Instant) {
        let secs = started.elapsed().as_secs_f64();
        for (bound, count) in DURATION_BUCKETS_S.iter().zip(&self.duration_buckets) {
            if secs <= *bound {
                count.fetch_add(1, Ordering::Relaxed);
            }
        }
        self.duration_count.fetch_add(1, Ordering::Relaxed);
        self.duration_sum_us
            .fetch_add((secs * 1e6) as u64, Ordering::Relaxed);
        bump(&self.runs_ended, end);
        self.runs_in_flight.fetch_sub(1, Ordering::Relaxed);
    }

    /// The Prometheus text exposition format (version 0.0.4).
    pub fn render(&self) -> String {
        let mut out = String::new();
        let n = family(
            &mut out,
            "excavator_dyn_http_requests_total",
            "counter",
            "HTTP requests by matched route and status.",
        );
        for ((route, status), v) in lock(&self.requests).iter() {
            let _ = writeln!(out, "{n}{{route=\"{route}\",status=\"{status}\"}} {v}");
        }
        let n = family(
            &mut out,
            "excavator_dyn_runs_in_flight",
            "gauge",
            "Computations running now.",
        );
        let _ = writeln!(out, "{n} {}", self.runs_in_flight());
        let n = family(
            &mut out,
            "excavator_dyn_abandoned_analyses",
            "gauge",
            "Dense eigen-analyses still computing for runs that have ended (they cannot be \
             interrupted; while there are max_concurrent_runs of them, runs get 503).",
        );
        let _ = writeln!(out, "{n} {}", crate::pipeline::abandoned_analyses());
        let n = family(
            &mut out,
            "excavator_dyn_runs_total",
            "counter",
            "Computations by how they ended (cancelled: the client went away).",
        );
        let ended = lock(&self.runs_ended).clone();
        for end in [
            RunEnd::Completed,
            RunEnd::Failed,
            RunEnd::Cancelled,
            RunEnd::Panicked,
        ] {
            let v = ended.get(&end).copied().unwrap_or(0);
            let _ = writeln!(out, "{n}{{outcome=\"{}\"}} {v}", end.label());
        }
        let n = family(
            &mut out,
            "excavator_dyn_runs_rejected_capacity_total",
            "counter",
            "Runs refused with 503 because every permit was taken (and the wait queue was full, or the wait ran out).",
        );
        let rejected = self.runs_rejected_capacity.load(Ordering::Relaxed);
        let _ = writeln!(out, "{n} {rejected}");
        let n = family(
            &mut out,
            "excavator_dyn_runs_queued",
            "gauge",
            "Requests waiting for a run permit now (at most max_queued_runs).",
        );
        let _ = writeln!(out, "{n} {}", self.runs_queued.load(Ordering::Relaxed));
        let n = family(
            &mut out,
            "excavator_dyn_runs_queue_timeouts_total",
            "counter",
            "Queued requests refused with 503 after waiting max_queue_wait_s for a permit.",
        );
        let _ = writeln!(out, "{n} {}", self.queue_timeouts.load(Ordering::Relaxed));
        let n = family(
            &mut out,
            "excavator_dyn_runs_stalled_total",
            "counter",
            "Runs stopped because the client read nothing of its stream for stall_timeout_s.",
        );
        let _ = writeln!(out, "{n} {}", self.runs_stalled.load(Ordering::Relaxed));
        let n = family(
            &mut out,
            "excavator_dyn_connections_closed_total",
            "counter",
            "Connections the server closed or refused, by reason.",
        );
        let closed = lock(&self.connections_closed).clone();
        for reason in [
            "header-timeout",
            "idle",
            "write-stall",
            "evicted",
            "refused",
        ] {
            let v = closed.get(reason).copied().unwrap_or(0);
            let _ = writeln!(out, "{n}{{reason=\"{reason}\"}} {v}");
        }
        let n = family(
            &mut out,
            "excavator_dyn_samples_streamed_total",
            "counter",
            "Sample events handed to response streams.",
        );
        let _ = writeln!(out, "{n} {}", self.samples_streamed.load(Ordering::Relaxed));
        let n = family(
            &mut out,
            "excavator_dyn_run_duration_seconds",
            "histogram",
            "Wall-clock time of computations.",
        );
        for (bound, count) in DURATION_BUCKETS_S.iter().zip(&self.duration_buckets) {
            let c = count.load(Ordering::Relaxed);
            let _ = writeln!(out, "{n}_bucket{{le=\"{bound}\"}} {c}");
        }
        let count = self.duration_count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{n}_bucket{{le=\"+Inf\"}} {count}");
        let sum_s = self.duration_sum_us.load(Ordering::Relaxed) as f64 / 1e6;
        let _ = writeln!(out, "{n}_sum {sum_s}");
        let _ = writeln!(out, "{n}_count {count}");
        out
    }
}

/// A poisoned lock still holds valid counters.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Write a metric family's HELP and TYPE lines; returns the name for its samples.
fn family<'a>(out: &mut String, name: &'a str, kind: &str, help: &str) -> &'a str {
    let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
    name
}

/// A computation in flight; records its outcome and duration when dropped (a panic that
/// escapes before [`RunGuard::finish`] is counted as `panicked`).
pub struct RunGuard {
    metrics: Arc<Metrics>,
    started: Instant,
    end: RunEnd,
}

impl RunGuard {
    pub fn finish(mut self, end: RunEnd) {
        self.end = end;
    }
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        self.metrics.run_ended(self.end, self.started);
    }
}

/// Middleware: count every response by matched route (`unmatched` for the fallback) and
/// status.
pub async fn record(State(state): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let response = next.run(req).await;
    state.metrics.request(&route, response.status().as_u16());
    response
}
