//! Service configuration: clap flags with `EXCAVATOR_DYN_*` environment variables, turned
//! into a checked [`Config`] (the value the server runs with, also built directly by tests).

use crate::model::Limits;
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
}

/// What the server runs with.
#[derive(Debug, Clone)]
pub struct Config {
    pub addr: String,
    /// Published at `/v1/limits` and in the OpenAPI document; `max_body_bytes` is enforced
    /// by the router, the rest by the pipeline.
    pub limits: Limits,
    pub max_concurrent_runs: usize,
    pub api_keys: Vec<String>,
    pub cors_origins: Vec<String>,
    pub drain_timeout: Duration,
    /// Events buffered between a computation and its response body.
    pub channel_capacity: usize,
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
            api_keys: Vec::new(),
            cors_origins: Vec::new(),
            drain_timeout: Duration::from_secs(10),
            channel_capacity: 64,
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
        if !(a.drain_timeout_s.is_finite() && (0.0..=MAX_SECONDS).contains(&a.drain_timeout_s)) {
            return Err(format!(
                "--drain-timeout-s must lie in [0, {MAX_SECONDS}] s, got {}",
                a.drain_timeout_s
            ));
        }
        let limits = Limits {
            max_body_bytes: a.max_body_bytes,
            max_samples: a.max_samples,
            max_dofs: a.max_dofs,
            max_steps: a.max_steps,
            max_wall_time_s: seconds("max-wall-time-s", a.max_wall_time_s)?,
            max_t_end_s: seconds("max-t-end-s", a.max_t_end_s)?,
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
            api_keys: keep(a.api_keys),
            cors_origins: keep(a.cors_origins),
            drain_timeout: Duration::from_secs_f64(a.drain_timeout_s),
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
        ])
        .unwrap();
        assert_eq!(c.api_keys, ["a", "b", "c"]);
        assert_eq!(c.limits.max_samples, 10);
        assert_eq!(c.max_concurrent_runs, 3);
        assert_eq!(c.drain_timeout, Duration::from_millis(500));
        assert!(config(&["--max-concurrent-runs", "0"]).is_err());
        assert!(config(&["--max-wall-time-s", "-1"]).is_err());
        assert!(config(&["--drain-timeout-s", "NaN"]).is_err());
    }
}
