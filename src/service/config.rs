//! Service configuration: clap flags with `EXCAVATOR_DYN_*` environment variables, turned
//! into a checked [`Config`] (the value the server runs with, also built directly by tests).

use crate::model::Limits;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Log output of `serve`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// One JSON object per line (for log shippers).
    Json,
    /// Human-readable lines.
    Text,
}

/// `excavator-dyn serve` options (flags and environment variables).
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (`127.0.0.1:0` picks a free port; the log says which).
    #[arg(long, env = "EXCAVATOR_DYN_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
    /// Largest request body [bytes]; larger bodies get 413.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_BODY_BYTES", default_value_t = Limits::default().max_body_bytes)]
    pub max_body_bytes: usize,
    /// Most output samples per run.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_SAMPLES", default_value_t = Limits::default().max_samples)]
    pub max_samples: usize,
    /// Most degrees of freedom of a model.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_DOFS", default_value_t = Limits::default().max_dofs)]
    pub max_dofs: usize,
    /// Most integration steps of the direct method per run.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_STEPS", default_value_t = Limits::default().max_steps)]
    pub max_steps: usize,
    /// Longest wall-clock time per run [s].
    #[arg(long, env = "EXCAVATOR_DYN_MAX_WALL_TIME_S", default_value_t = Limits::default().max_wall_time_s)]
    pub max_wall_time_s: f64,
    /// Longest simulated span [s].
    #[arg(long, env = "EXCAVATOR_DYN_MAX_T_END_S", default_value_t = Limits::default().max_t_end_s)]
    pub max_t_end_s: f64,
    /// Runs computed at once; a request beyond that gets 503 with Retry-After (default: the
    /// number of CPUs).
    #[arg(long, env = "EXCAVATOR_DYN_MAX_CONCURRENT_RUNS")]
    pub max_concurrent_runs: Option<usize>,
    /// Requests that may wait for a run permit when every one is taken (in arrival order);
    /// beyond, 503 at once. 0: no queue, a request finds a permit or gets 503.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_QUEUED_RUNS", default_value_t = 0)]
    pub max_queued_runs: usize,
    /// Longest wait of a queued request for a run permit [s]; then 503.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_QUEUE_WAIT_S", default_value_t = 10.0)]
    pub max_queue_wait_s: f64,
    /// Memory the bodies of queued requests may hold at once [bytes]; a request whose body
    /// does not fit gets 503 at once.
    #[arg(long, env = "EXCAVATOR_DYN_QUEUE_BUDGET_BYTES", default_value_t = DEFAULT_QUEUE_BUDGET)]
    pub queue_budget_bytes: usize,
    /// Log format.
    #[arg(long, env = "EXCAVATOR_DYN_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Origins allowed by CORS (repeatable, or comma-separated in the environment); none by
    /// default, `*` for any.
    #[arg(
        long = "cors-origin",
        env = "EXCAVATOR_DYN_CORS_ORIGINS",
        value_delimiter = ','
    )]
    pub cors_origins: Vec<String>,
    /// API keys (repeatable, or comma-separated in the environment). When any is set, /v1/*
    /// requires `Authorization: Bearer <key>`.
    #[arg(
        long = "api-key",
        env = "EXCAVATOR_DYN_API_KEYS",
        value_delimiter = ',',
        hide_env_values = true
    )]
    pub api_keys: Vec<String>,
    /// On SIGTERM/SIGINT, how long runs in flight may go on before their streams end with
    /// an `error` event of kind `shutdown` [s].
    #[arg(long, env = "EXCAVATOR_DYN_DRAIN_TIMEOUT_S", default_value_t = 10.0)]
    pub drain_timeout_s: f64,
    /// On SIGTERM/SIGINT, how long `/readyz` reports 503 while everything else is still
    /// served and new connections accepted (so that a load balancer stops sending), before
    /// the drain begins [s].
    #[arg(long, env = "EXCAVATOR_DYN_DRAIN_GRACE_S", default_value_t = 5.0)]
    pub drain_grace_s: f64,
    /// Connections open at once; beyond, the longest-idle connection (no request in
    /// flight) is closed to make room, or, when every one is busy, the new one gets 503.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_CONNECTIONS", default_value_t = 1024)]
    pub max_connections: usize,
    /// From when a connection is ready for a request (new, or kept alive after a response)
    /// to the end of its headers [s].
    #[arg(
        long,
        env = "EXCAVATOR_DYN_HEADER_READ_TIMEOUT_S",
        default_value_t = 10.0
    )]
    pub header_read_timeout_s: f64,
    /// Longest time to receive a whole request body [s]; slower gets 408.
    #[arg(
        long,
        env = "EXCAVATOR_DYN_BODY_READ_TIMEOUT_S",
        default_value_t = 15.0
    )]
    pub body_read_timeout_s: f64,
    /// A connection with no request in flight that receives nothing for this long is
    /// closed [s].
    #[arg(
        long,
        env = "EXCAVATOR_DYN_KEEP_ALIVE_TIMEOUT_S",
        default_value_t = 5.0
    )]
    pub keep_alive_timeout_s: f64,
    /// A client that takes nothing of its response for this long is cut off, and its run
    /// stopped (its permit freed) [s].
    #[arg(long, env = "EXCAVATOR_DYN_STALL_TIMEOUT_S", default_value_t = 5.0)]
    pub stall_timeout_s: f64,
    /// Memory that request preparation (parsing, validation, assembly) may hold at once,
    /// over all requests [bytes]; a request whose estimate does not fit now gets 503, one
    /// that could never fit 422.
    #[arg(long, env = "EXCAVATOR_DYN_PREPARATION_BUDGET_BYTES", default_value_t = DEFAULT_PREPARATION_BUDGET)]
    pub preparation_budget_bytes: usize,
    /// Largest total cost of a sweep: Σ over its cases of n³ + samples·n², n the DOFs.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_SWEEP_COST", default_value_t = Limits::default().max_sweep_cost)]
    pub max_sweep_cost: f64,
    /// Largest estimated peak memory of one run [bytes]; a run estimated above it (or
    /// above max_wall_time_s) gets 422 with the estimate before any work.
    #[arg(long, env = "EXCAVATOR_DYN_MAX_RUN_MEMORY_BYTES", default_value_t = Limits::default().max_run_memory_bytes)]
    pub max_run_memory_bytes: u64,
}

/// Default of `preparation_budget_bytes`: 192 MiB, half the deployment's memory limit.
pub const DEFAULT_PREPARATION_BUDGET: usize = 192 << 20;

/// Default of `queue_budget_bytes`: 32 MiB of waiting request bodies.
pub const DEFAULT_QUEUE_BUDGET: usize = 32 << 20;

/// The limits of the transport, published with the run limits at `/v1/limits` and in the
/// OpenAPI document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ServiceLimits {
    /// Computations at once (runs, modes, sweep cases, measurements); beyond, a run or
    /// modes request waits in the queue (`max_queued_runs`), anything else gets 503.
    pub max_concurrent_runs: usize,
    /// Run and modes requests that may wait for a permit, in arrival order; beyond: 503.
    pub max_queued_runs: usize,
    /// Longest wait in that queue [s]; then 503.
    pub max_queue_wait_s: f64,
    /// Memory the bodies of queued requests may hold at once [bytes]; beyond: 503.
    pub queue_budget_bytes: usize,
    /// Connections open at once; beyond, the longest-idle one is closed, or 503 when
    /// every one has a request in flight.
    pub max_connections: usize,
    /// From when a connection is ready for a request to the end of its headers [s].
    pub header_read_timeout_s: f64,
    /// Longest time to receive a request body [s] (408).
    pub body_read_timeout_s: f64,
    /// A connection with no request in flight is closed after this long without data [s].
    pub keep_alive_timeout_s: f64,
    /// A response the client takes nothing of for this long is cut off and its run
    /// stopped [s].
    pub stall_timeout_s: f64,
    /// Memory request preparation may hold at once [bytes] (503 when busy, 422 when a
    /// request could never fit).
    pub preparation_budget_bytes: usize,
    /// After SIGTERM: `/readyz` fails, everything else is still served, for this long [s].
    pub drain_grace_s: f64,
    /// Then: runs in flight may go on this long before their streams end with `shutdown` [s].
    pub drain_timeout_s: f64,
}

/// What `GET /v1/limits` returns: the run limits and the transport's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PublishedLimits {
    #[serde(flatten)]
    pub run: Limits,
    #[serde(flatten)]
    pub service: ServiceLimits,
}

/// What the server runs with.
#[derive(Debug, Clone)]
pub struct Config {
    pub addr: String,
    /// Published at `/v1/limits` and in the OpenAPI document; `max_body_bytes` is enforced
    /// by the router, the rest by the pipeline.
    pub limits: Limits,
    pub max_concurrent_runs: usize,
    /// The wait queue for a run permit: places, longest wait, bytes of waiting bodies.
    pub max_queued_runs: usize,
    pub max_queue_wait: Duration,
    pub queue_budget_bytes: usize,
    pub api_keys: Vec<String>,
    pub cors_origins: Vec<String>,
    pub drain_timeout: Duration,
    /// Events buffered between a computation and its response body.
    pub channel_capacity: usize,
    pub drain_grace: Duration,
    pub max_connections: usize,
    pub header_read_timeout: Duration,
    pub body_read_timeout: Duration,
    pub keep_alive_timeout: Duration,
    pub stall_timeout: Duration,
    pub preparation_budget_bytes: usize,
}

impl Config {
    /// The limits as published.
    pub fn published(&self) -> PublishedLimits {
        PublishedLimits {
            run: self.limits.clone(),
            service: ServiceLimits {
                max_concurrent_runs: self.max_concurrent_runs,
                max_queued_runs: self.max_queued_runs,
                max_queue_wait_s: self.max_queue_wait.as_secs_f64(),
                queue_budget_bytes: self.queue_budget_bytes,
                max_connections: self.max_connections,
                header_read_timeout_s: self.header_read_timeout.as_secs_f64(),
                body_read_timeout_s: self.body_read_timeout.as_secs_f64(),
                keep_alive_timeout_s: self.keep_alive_timeout.as_secs_f64(),
                stall_timeout_s: self.stall_timeout.as_secs_f64(),
                preparation_budget_bytes: self.preparation_budget_bytes,
                drain_grace_s: self.drain_grace.as_secs_f64(),
                drain_timeout_s: self.drain_timeout.as_secs_f64(),
            },
        }
    }
}

/// The default concurrency: one run per CPU.
pub fn default_concurrency() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

impl Default for Config {
    fn default() -> Self {
        Config {
            addr: "127.0.0.1:8080".into(),
            limits: Limits::default(),
            max_concurrent_runs: default_concurrency(),
            max_queued_runs: 0,
            max_queue_wait: Duration::from_secs(10),
            queue_budget_bytes: DEFAULT_QUEUE_BUDGET,
            api_keys: Vec::new(),
            cors_origins: Vec::new(),
            drain_timeout: Duration::from_secs(10),
            channel_capacity: 64,
            drain_grace: Duration::from_secs(5),
            max_connections: 1024,
            header_read_timeout: Duration::from_secs(10),
            body_read_timeout: Duration::from_secs(15),
            keep_alive_timeout: Duration::from_secs(5),
            stall_timeout: Duration::from_secs(5),
            preparation_budget_bytes: DEFAULT_PREPARATION_BUDGET,
        }
    }
}

/// Upper bound of time settings [s]: keeps `Duration` arithmetic far from overflow.
const MAX_SECONDS: f64 = 1e9;

fn seconds(name: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v > 0.0 && v <= MAX_SECONDS {
        Ok(v)
    } else {
        Err(format!(
            "--{name} must lie in (0, {MAX_SECONDS}] s, got {v}"
        ))
    }
}

impl TryFrom<ServeArgs> for Config {
    type Error = String;

    fn try_from(a: ServeArgs) -> Result<Config, String> {
        let max_concurrent_runs = a.max_concurrent_runs.unwrap_or_else(default_concurrency);
        if max_concurrent_runs == 0 {
            return Err("--max-concurrent-runs must be at least 1".into());
        }
        for (name, v) in [
            ("drain-timeout-s", a.drain_timeout_s),
            ("drain-grace-s", a.drain_grace_s),
        ] {
            if !(v.is_finite() && (0.0..=MAX_SECONDS).contains(&v)) {
                return Err(format!(
                    "--{name} must lie in [0, {MAX_SECONDS}] s, got {v}"
                ));
            }
        }
        if a.max_connections == 0 {
            return Err("--max-connections must be at least 1".into());
        }
        if a.preparation_budget_bytes < 1 << 20 {
            return Err("--preparation-budget-bytes must be at least 1 MiB".into());
        }
        if a.max_run_memory_bytes < 1 << 20 {
            return Err("--max-run-memory-bytes must be at least 1 MiB".into());
        }
        if !(a.max_sweep_cost.is_finite() && a.max_sweep_cost > 0.0) {
            return Err(format!(
                "--max-sweep-cost must be a positive number, got {}",
                a.max_sweep_cost
            ));
        }
        let limits = Limits {
            max_body_bytes: a.max_body_bytes,
            max_samples: a.max_samples,
            max_dofs: a.max_dofs,
            max_steps: a.max_steps,
            max_wall_time_s: seconds("max-wall-time-s", a.max_wall_time_s)?,
            max_t_end_s: seconds("max-t-end-s", a.max_t_end_s)?,
            max_sweep_cost: a.max_sweep_cost,
            max_run_memory_bytes: a.max_run_memory_bytes,
            ..Limits::default()
        };
        let keep = |v: Vec<String>| -> Vec<String> {
            v.into_iter()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .collect()
        };
        Ok(Config {
            addr: a.addr,
            limits,
            max_concurrent_runs,
            max_queued_runs: a.max_queued_runs,
            max_queue_wait: Duration::from_secs_f64(seconds(
                "max-queue-wait-s",
                a.max_queue_wait_s,
            )?),
            queue_budget_bytes: a.queue_budget_bytes,
            api_keys: keep(a.api_keys),
            cors_origins: keep(a.cors_origins),
            drain_timeout: Duration::from_secs_f64(a.drain_timeout_s),
            drain_grace: Duration::from_secs_f64(a.drain_grace_s),
            max_connections: a.max_connections,
            header_read_timeout: Duration::from_secs_f64(seconds(
                "header-read-timeout-s",
                a.header_read_timeout_s,
            )?),
            body_read_timeout: Duration::from_secs_f64(seconds(
                "body-read-timeout-s",
                a.body_read_timeout_s,
            )?),
            keep_alive_timeout: Duration::from_secs_f64(seconds(
                "keep-alive-timeout-s",
                a.keep_alive_timeout_s,
            )?),
            stall_timeout: Duration::from_secs_f64(seconds("stall-timeout-s", a.stall_timeout_s)?),
            preparation_budget_bytes: a.preparation_budget_bytes,
            ..Config::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        serve: ServeArgs,
    }

    fn config(args: &[&str]) -> Result<Config, String> {
        let cli = Cli::try_parse_from(std::iter::once("serve").chain(args.iter().copied()))
            .map_err(|e| e.to_string())?;
        Config::try_from(cli.serve)
    }

    #[test]
    fn flags_become_a_checked_config() {
        let c = config(&[
            "--api-key",
            "a, b",
            "--api-key",
            "c",
            "--max-samples",
            "10",
            "--max-concurrent-runs",
            "3",
            "--drain-timeout-s",
            "0.5",
            "--stall-timeout-s",
            "2",
            "--max-connections",
            "7",
            "--max-queued-runs",
            "64",
            "--max-queue-wait-s",
            "2.5",
        ])
        .unwrap();
        assert_eq!(c.max_queued_runs, 64);
        assert_eq!(c.published().service.max_queue_wait_s, 2.5);
        assert_eq!(
            config(&[]).unwrap().max_queued_runs,
            0,
            "no queue unless asked for"
        );
        assert!(config(&["--max-queue-wait-s", "0"]).is_err());
        assert_eq!(c.api_keys, ["a", "b", "c"]);
        assert_eq!(c.limits.max_samples, 10);
        assert_eq!(c.max_concurrent_runs, 3);
        assert_eq!(c.drain_timeout, Duration::from_millis(500));
        assert_eq!(c.stall_timeout, Duration::from_secs(2));
        assert_eq!(c.published().service.max_connections, 7);
        assert!(config(&["--max-connections", "0"]).is_err());
        assert!(config(&["--header-read-timeout-s", "0"]).is_err());
        assert!(config(&["--max-concurrent-runs", "0"]).is_err());
        assert!(config(&["--max-wall-time-s", "-1"]).is_err());
        assert!(config(&["--drain-timeout-s", "NaN"]).is_err());
    }
}
