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
//! - [`openapi`]: the OpenAPI 3.1 document generated from the Rust types.
//!
//! Invariants: validation ends before a response starts (bad input gets a status code,
//! never a half stream); a computation holds a permit for its whole life and there are
//! never more than `max_concurrent_runs` (a request beyond gets 503 at once); a client
//! that goes away stops its computation; no request produces a 500 or a panic.

mod auth;
pub mod config;
mod encoding;
pub mod error;
mod handlers;
mod media;
mod metrics;
pub mod openapi;
mod routes;
mod streaming;
mod studies;

pub use config::{Config, LogFormat, ServeArgs};
pub use handlers::{ExampleLink, Health};

use bytes::Bytes;
use metrics::Metrics;
use std::future::IntoFuture;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{watch, Semaphore};

/// After the drain timeout, how long open connections get to take their final events.
const ABORT_GRACE: Duration = Duration::from_secs(2);

/// What every handler shares.
pub struct AppState {
    pub config: Config,
    permits: Arc<Semaphore>,
    metrics: Arc<Metrics>,
    shutdown: Shutdown,
    /// The OpenAPI document with the configured limits, rendered once.
    openapi: Bytes,
}

impl AppState {
    fn new(config: Config) -> AppState {
        let openapi = serde_json::to_vec_pretty(&openapi::document(&config.limits))
            .unwrap_or_default()
            .into();
        AppState {
            permits: Arc::new(Semaphore::new(config.max_concurrent_runs)),
            metrics: Arc::new(Metrics::default()),
            shutdown: Shutdown::default(),
            openapi,
            config,
        }
    }
}

/// The two phases of a graceful shutdown: draining (readyz 503, no new connections, runs
/// go on) and, after the drain timeout, aborted (open streams end with `shutdown`).
struct Shutdown {
    draining: watch::Sender<bool>,
    aborted: watch::Sender<bool>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Shutdown {
            draining: watch::Sender::new(false),
            aborted: watch::Sender::new(false),
        }
    }
}

impl Shutdown {
    fn begin(&self) {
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
            drain_timeout_s = self.state.config.drain_timeout.as_secs_f64(),
            "draining: no new connections, runs in flight go on"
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
        let signal = {
            let st = Arc::clone(&st);
            async move { st.shutdown.wait_draining().await }
        };
        // Small event lines must not wait for the peer's delayed ACK (Nagle): no delay.
        let listener = axum::serve::ListenerExt::tap_io(listener, |tcp| {
            if let Err(e) = tcp.set_nodelay(true) {
                tracing::debug!("TCP_NODELAY not set: {e}");
            }
        });
        let server = axum::serve(listener, app)
            .with_graceful_shutdown(signal)
            .into_future();
        let deadline = async {
            st.shutdown.wait_draining().await;
            tokio::time::sleep(st.config.drain_timeout).await;
            tracing::warn!(
                runs_in_flight = st.metrics.runs_in_flight(),
                "drain timeout passed: ending open streams"
            );
            st.shutdown.abort();
            tokio::time::sleep(ABORT_GRACE).await;
        };
        tokio::select! {
            served = server => served,
            () = deadline => Ok(()),
        }
    });
    Ok((addr, ServerHandle { state, task }))
}

fn init_tracing(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,diffsol=warn"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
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
