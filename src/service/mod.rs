//! Stage 6b: the HTTP transport (axum).
//!
//! Code map:
//! - [`config`]: flags, environment, the checked [`Config`];
//! - `routes`: every route and layer, top to bottom;
//! - `handlers`: thin handlers (negotiate, extract, call the pipeline);
//! - `streaming`: the computation on the blocking pool, the bounded channel, the body;
//! - `encoding`: NDJSON, SSE, JSON and CSV encoders;
//! - `media`: `Accept` and `Content-Type`;
//! - [`error`]: the one error type, as `application/problem+json`;
//! - `metrics`, `auth`: Prometheus counters, API keys;
//! - [`openapi`]: the OpenAPI 3.1 document generated from the Rust types;
//! - [`reference`]: `docs/request.md`, the request reference generated from the same schema.
//!
//! Invariants: validation ends before a response starts (bad input gets a status code,
//! never a half stream); a computation holds a permit for its whole life and there are
//! never more than `max_concurrent_runs` (a run or modes request beyond waits in a bounded
//! queue, `max_queued_runs`, for at most `max_queue_wait_s`; anything else gets 503 at
//! once); a client
//! that goes away stops its computation; no request produces a 500 or a panic.

mod auth;
pub mod config;
mod encoding;
pub mod error;
mod handlers;
mod media;
mod metrics;
pub mod openapi;
pub mod reference;
mod routes;
mod server;
mod streaming;
mod studies;

pub use config::{Config, LogFormat, PublishedLimits, ServeArgs, ServiceLimits};
pub use handlers::{ExampleLink, Health};

use bytes::Bytes;
use metrics::Metrics;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{watch, Semaphore};

/// After the drain timeout, how long open connections get to take their final events,
/// beyond the stall timeout (a client that takes nothing for that long is cut off anyway).
const ABORT_GRACE: Duration = Duration::from_secs(2);

/// Units of the preparation budget semaphore [bytes].
const BUDGET_UNIT: usize = 1 << 10;

/// What every handler shares.
pub struct AppState {
    pub config: Config,
    permits: Arc<Semaphore>,
    /// Run and modes requests waiting for a permit.
    queue: streaming::Queue,
    /// The preparation memory budget, in [`BUDGET_UNIT`]s.
    preparation: Arc<Semaphore>,
    metrics: Arc<Metrics>,
    shutdown: Shutdown,
    connections: server::Connections,
    /// The OpenAPI document with the configured limits, rendered once.
    openapi: Bytes,
}

impl AppState {
    fn new(config: Config) -> AppState {
        let openapi = serde_json::to_vec_pretty(&openapi::document(&config.published()))
            .unwrap_or_default()
            .into();
        AppState {
            permits: Arc::new(Semaphore::new(config.max_concurrent_runs)),
            queue: streaming::Queue::new(config.max_queued_runs, config.queue_budget_bytes),
            preparation: Arc::new(Semaphore::new(
                (config.preparation_budget_bytes / BUDGET_UNIT).clamp(1, Semaphore::MAX_PERMITS),
            )),
            metrics: Arc::new(Metrics::default()),
            shutdown: Shutdown::default(),
            connections: server::Connections::default(),
            openapi,
            config,
        }
    }
}

/// The phases of a graceful shutdown: unready (`/readyz` 503, everything else served, new
/// connections accepted, for the drain grace), draining (no new connections, no new runs,
/// runs in flight go on) and, after the drain timeout, aborted (open streams end with
/// `shutdown`).
struct Shutdown {
    unready: watch::Sender<bool>,
    draining: watch::Sender<bool>,
    aborted: watch::Sender<bool>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Shutdown {
            unready: watch::Sender::new(false),
            draining: watch::Sender::new(false),
            aborted: watch::Sender::new(false),
        }
    }
}

impl Shutdown {
    fn begin(&self) {
        self.unready.send_replace(true);
    }

    fn is_unready(&self) -> bool {
        *self.unready.borrow()
    }

    async fn wait_unready(&self) {
        let _ = self.unready.subscribe().wait_for(|v| *v).await;
    }

    fn drain(&self) {
        self.draining.send_replace(true);
    }

    fn is_draining(&self) -> bool {
        *self.draining.borrow()
    }

    async fn wait_draining(&self) {
        let _ = self.draining.subscribe().wait_for(|v| *v).await;
    }

    fn abort(&self) {
        self.aborted.send_replace(true);
    }

    fn abort_signal(&self) -> watch::Receiver<bool> {
        self.aborted.subscribe()
    }
}

/// A server started by [`spawn`].
pub struct ServerHandle {
    state: Arc<AppState>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
}

impl ServerHandle {
    /// Begin a graceful shutdown (what SIGTERM does).
    /// The `draining` line is logged here, before anything can finish: with no connection
    /// open the server ends at once, and a line logged by the drain deadline would be lost.
    pub fn shutdown(&self) {
        tracing::info!(
            runs_in_flight = self.state.metrics.runs_in_flight(),
            drain_grace_s = self.state.config.drain_grace.as_secs_f64(),
            drain_timeout_s = self.state.config.drain_timeout.as_secs_f64(),
            "stopping: readyz fails now, the drain begins after the grace"
        );
        self.state.shutdown.begin();
    }

    /// Computations running now.
    pub fn runs_in_flight(&self) -> i64 {
        self.state.metrics.runs_in_flight()
    }

    /// Wait until the server has stopped.
    pub async fn wait(self) -> std::io::Result<()> {
        self.task.await.map_err(std::io::Error::other)?
    }
}

/// Bind `config.addr` (port 0 picks a free one) and serve on the current tokio runtime
/// until [`ServerHandle::shutdown`]. Returns the address actually bound.
pub async fn spawn(config: Config) -> std::io::Result<(SocketAddr, ServerHandle)> {
    let listener = tokio::net::TcpListener::bind(&config.addr).await?;
    let addr = listener.local_addr()?;
    let state = Arc::new(AppState::new(config));
    let app = routes::router(Arc::clone(&state));
    let st = Arc::clone(&state);
    let task = tokio::spawn(async move {
        let stop = {
            let st = Arc::clone(&st);
            async move { st.shutdown.wait_draining().await }
        };
        let accept = server::accept_loop(listener, app, Arc::clone(&st), stop);
        let phases = async {
            st.shutdown.wait_unready().await;
            tokio::time::sleep(st.config.drain_grace).await;
            tracing::info!(
                runs_in_flight = st.metrics.runs_in_flight(),
                connections = st.connections.len(),
                drain_timeout_s = st.config.drain_timeout.as_secs_f64(),
                "draining: no new connections, runs in flight go on"
            );
            st.shutdown.drain();
            server::wait_closed(&st, st.config.drain_timeout).await;
            if st.connections.len() > 0 {
                tracing::warn!(
                    runs_in_flight = st.metrics.runs_in_flight(),
                    connections = st.connections.len(),
                    "drain timeout passed: ending open streams"
                );
                st.shutdown.abort();
                server::wait_closed(&st, st.config.stall_timeout + ABORT_GRACE).await;
            }
        };
        tokio::join!(accept, phases);
        Ok(())
    });
    Ok((addr, ServerHandle { state, task }))
}

fn init_tracing(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,diffsol=warn"));
    // Colour only for a person at a terminal: a log file or a collector gets plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let _ = match format {
        LogFormat::Json => builder
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
        LogFormat::Text => builder.try_init(),
    };
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown_signal() {
    let interrupt = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = interrupt => {},
        () = terminate => {},
    }
}

/// Serve until SIGTERM/SIGINT. Blocks the calling thread.
pub fn serve(args: ServeArgs) -> Result<(), String> {
    let log_format = args.log_format;
    let config = Config::try_from(args)?;
    init_tracing(log_format);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    let result = runtime.block_on(async {
        let (addr, handle) = spawn(config.clone())
            .await
            .map_err(|e| format!("cannot listen on {}: {e}", config.addr))?;
        tracing::info!(
            %addr,
            max_concurrent_runs = config.max_concurrent_runs,
            api_keys = config.api_keys.len(),
            "listening on http://{addr}"
        );
        shutdown_signal().await;
        tracing::info!("shutdown requested");
        handle.shutdown();
        handle.wait().await.map_err(|e| e.to_string())?;
        tracing::info!("stopped");
        Ok(())
    });
    // Computations still blocked on a closed stream end when their channel closes.
    runtime.shutdown_timeout(Duration::from_secs(1));
    result
}
