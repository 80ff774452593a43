//! The accept loop and the connections: hyper's HTTP/1 server with the service's
//! timeouts, a cap on open connections, and the phases of a graceful stop.
//!
//! - Header read: hyper's `header_read_timeout`, from when a connection is ready for a
//!   request (new, or kept alive) to the end of its headers.
//! - Keep-alive idle: [`Watched`] closes a connection with no request in flight that
//!   receives nothing for `keep_alive_timeout`.
//! - Write stall: [`Watched`] ends a connection whose writes make no progress for
//!   `stall_timeout` (its response body is dropped, which stops its computation).
//! - Body read: the `JsonBody` extractor (408).
//! - Connection cap: beyond `max_connections`, the oldest connection with no request in
//!   flight is closed to make room; when every one is busy, the newcomer gets a canned 503
//!   and is closed at once, without a task or a parser.

use super::metrics::Metrics;
use super::AppState;
use axum::body::Body;
use axum::Router;
use hyper::body::Incoming;
use hyper_util::rt::{TokioIo, TokioTimer};
use std::collections::BTreeMap;
use std::convert::Infallible;
use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;
use tokio::time::Sleep;
use tower::ServiceExt;

/// One open connection, as the accept loop and its own task see it.
#[derive(Default)]
pub struct Conn {
    /// Requests whose response has not been fully written.
    busy: AtomicUsize,
    /// Told to close (to make room under the cap).
    evict: Notify,
}

/// The open connections, by order of arrival.
#[derive(Default)]
pub struct Connections {
    open: Mutex<BTreeMap<u64, Arc<Conn>>>,
    next: AtomicU64,
    /// Notified each time a connection closes.
    closed: Notify,
}

impl Connections {
    fn lock(&self) -> std::sync::MutexGuard<'_, BTreeMap<u64, Arc<Conn>>> {
        self.open.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// Admit a new connection under the cap: Some(id, conn), making room by evicting the
    /// oldest idle connection when full; None when every open connection is busy.
    fn admit(&self, max: usize, metrics: &Metrics) -> Option<(u64, Arc<Conn>)> {
        let mut open = self.lock();
        if open.len() >= max {
            let victim = open
                .iter()
                .find(|(_, c)| c.busy.load(Ordering::Acquire) == 0)
                .map(|(id, c)| (*id, Arc::clone(c)));
            let (id, c) = victim?;
            open.remove(&id);
            c.evict.notify_one();
            metrics.connection_closed("evicted");
        }
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        let conn = Arc::new(Conn::default());
        open.insert(id, Arc::clone(&conn));
        Some((id, conn))
    }

    fn remove(&self, id: u64) {
        self.lock().remove(&id);
        self.closed.notify_waiters();
    }

    /// Wait until no connection is open, or `limit` passes.
    async fn wait_empty(&self, limit: Duration) {
        let until = tokio::time::Instant::now() + limit;
        loop {
            let notified = self.closed.notified();
            if self.len() == 0 {
                return;
            }
            if tokio::time::timeout_at(until, notified).await.is_err() {
                return;
            }
        }
    }
}

/// What a refused connection gets: written without waiting, then the socket is closed.
fn refused() -> &'static [u8] {
    static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    BYTES.get_or_init(|| {
        let problem = crate::problem::Problem::new(
            503,
            "capacity",
            "Too many connections",
            "every connection slot has a request in flight (max_connections); retry later",
        );
        let body = serde_json::to_string(&problem).unwrap_or_default();
        format!(
            "HTTP/1.1 503 Service Unavailable\r\ncontent-type: application/problem+json\r\n\
             retry-after: 1\r\nconnection: close\r\ncontent-length: {}\r\n\r\n{body}",
            body.len()
        )
        .into_bytes()
    })
}

/// Accept until `stop` resolves; each connection served on its own task.
pub async fn accept_loop(
    listener: TcpListener,
    app: Router,
    state: Arc<AppState>,
    stop: impl Future<Output = ()>,
) {
    tokio::pin!(stop);
    loop {
        let accepted = tokio::select! {
            biased;
            () = &mut stop => break,
            a = listener.accept() => a,
        };
        let tcp = match accepted {
            Ok((tcp, _peer)) => tcp,
            Err(e) => {
                // Out of file descriptors, or a connection reset before it was taken:
                // wait a moment rather than spin.
                tracing::debug!("accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(5)).await;
                continue;
            }
        };
        let Some((id, conn)) = state
            .connections
            .admit(state.config.max_connections, &state.metrics)
        else {
            state.metrics.connection_closed("refused");
            let _ = tcp.try_write(refused());
            continue;
        };
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("TCP_NODELAY not set: {e}");
        }
        let app = app.clone();
        let state = Arc::clone(&state);
        tokio::spawn(async move {
            serve_connection(tcp, app, &state, &conn).await;
            state.connections.remove(id);
        });
    }
}

async fn serve_connection(tcp: TcpStream, app: Router, state: &Arc<AppState>, conn: &Arc<Conn>) {
    let cfg = &state.config;
    let io = Watched {
        io: tcp,
        conn: Arc::clone(conn),
        metrics: Arc::clone(&state.metrics),
        idle: cfg.keep_alive_timeout,
        stall: cfg.stall_timeout,
        idle_sleep: None,
        write_sleep: None,
    };
    let service = {
        let conn = Arc::clone(conn);
        let state = Arc::clone(state);
        hyper::service::service_fn(move |req: hyper::Request<Incoming>| {
            let guard = BusyGuard::new(&conn);
            let app = app.clone();
            let shed = shed(&state, &req);
            async move {
                if let Some(response) = shed {
                    return Ok(response.map(|b| {
                        Body::new(Guarded {
                            inner: b,
                            _guard: guard,
                        })
                    }));
                }
                let response = app.oneshot(req.map(Body::new)).await?;
                Ok::<_, Infallible>(response.map(|b| {
                    Body::new(Guarded {
                        inner: b,
                        _guard: guard,
                    })
                }))
            }
        })
    };
    let mut builder = hyper::server::conn::http1::Builder::new();
    builder
        .timer(TokioTimer::new())
        .header_read_timeout(cfg.header_read_timeout)
        .keep_alive(true);
    let connection = builder.serve_connection(TokioIo::new(io), service);
    tokio::pin!(connection);
    let draining = state.shutdown.wait_draining();
    let result = tokio::select! {
        r = connection.as_mut() => r,
        () = conn.evict.notified() => return,
        () = draining => {
            // Finish the request in flight (its stream ends by the drain timeout), then close.
            connection.as_mut().graceful_shutdown();
            connection.await
        }
    };
    if let Err(e) = result {
        if e.is_timeout() {
            state.metrics.connection_closed("header-timeout");
        } else {
            tracing::debug!("connection ended: {e}");
        }
    }
}

/// The routes that take a run permit.
const PERMIT_ROUTES: [&str; 4] = ["/v1/runs", "/v1/modes", "/v1/sweeps", "/v1/measurements"];

/// Of those, the ones that may wait in the queue for it.
const QUEUED_ROUTES: [&str; 2] = ["/v1/runs", "/v1/modes"];

/// Under overload, most requests are refused: the refusal must cost next to nothing, or
/// answering them takes the CPU from the runs. When no run permit is free (and, for runs
/// and modes, no place in the wait queue), a POST to a route that needs one gets its 503
/// here, before the router and its layers (request id,
/// trace, CORS, body, parsing): counted in /metrics, logged at debug only. Not when API
/// keys or CORS origins are configured (the refusal must then carry what those layers
/// add), nor while draining (that 503 says `shutdown`).
fn shed(state: &AppState, req: &hyper::Request<Incoming>) -> Option<axum::response::Response> {
    let path = req.uri().path();
    if req.method() != hyper::Method::POST
        || state.permits.available_permits() > 0
        || !PERMIT_ROUTES.contains(&path)
        || (QUEUED_ROUTES.contains(&path) && !state.queue.is_full())
        || !state.config.api_keys.is_empty()
        || !state.config.cors_origins.is_empty()
        || state.shutdown.is_draining()
    {
        return None;
    }
    state.metrics.rejected_for_capacity();
    state.metrics.request(req.uri().path(), 503);
    tracing::debug!(path = %req.uri().path(), "shed: every run permit is taken");
    let mut response =
        axum::response::IntoResponse::into_response(super::error::ApiError::AtCapacity {
            max_concurrent_runs: state.config.max_concurrent_runs,
            max_queued_runs: state.config.max_queued_runs,
        });
    let id = req
        .headers()
        .get(super::routes::REQUEST_ID)
        .filter(|v| super::routes::is_safe_request_id(v.as_bytes()))
        .cloned()
        .unwrap_or_else(|| {
            static NEXT: AtomicU64 = AtomicU64::new(0);
            let n = NEXT.fetch_add(1, Ordering::Relaxed);
            hyper::header::HeaderValue::from_str(&format!("shed-{n:016x}"))
                .unwrap_or(hyper::header::HeaderValue::from_static("shed"))
        });
    response.headers_mut().insert(super::routes::REQUEST_ID, id);
    Some(response)
}

/// Counts a request in flight on its connection until its response body is dropped.
struct BusyGuard(Arc<Conn>);

impl BusyGuard {
    fn new(conn: &Arc<Conn>) -> BusyGuard {
        conn.busy.fetch_add(1, Ordering::AcqRel);
        BusyGuard(Arc::clone(conn))
    }
}

impl Drop for BusyGuard {
    fn drop(&mut self) {
        self.0.busy.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A response body that keeps its connection counted busy while it exists.
struct Guarded {
    inner: Body,
    _guard: BusyGuard,
}

impl http_body::Body for Guarded {
    type Data = bytes::Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        Pin::new(&mut self.inner).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

/// The socket of one connection, with the keep-alive idle and write-stall timeouts.
struct Watched {
    io: TcpStream,
    conn: Arc<Conn>,
    metrics: Arc<Metrics>,
    idle: Duration,
    stall: Duration,
    idle_sleep: Option<Pin<Box<Sleep>>>,
    write_sleep: Option<Pin<Box<Sleep>>>,
}

fn timed_out(what: &str) -> io::Error {
    io::Error::new(io::ErrorKind::TimedOut, what.to_string())
}

/// Arm `slot` for `after` from now if it is not armed; true once it has fired.
fn expired(slot: &mut Option<Pin<Box<Sleep>>>, after: Duration, cx: &mut Context<'_>) -> bool {
    let sleep = slot.get_or_insert_with(|| Box::pin(tokio::time::sleep(after)));
    sleep.as_mut().poll(cx).is_ready()
}

impl AsyncRead for Watched {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = &mut *self;
        match Pin::new(&mut this.io).poll_read(cx, buf) {
            Poll::Ready(r) => {
                this.idle_sleep = None;
                Poll::Ready(r)
            }
            Poll::Pending => {
                if this.conn.busy.load(Ordering::Acquire) > 0 {
                    this.idle_sleep = None;
                } else if expired(&mut this.idle_sleep, this.idle, cx) {
                    this.metrics.connection_closed("idle");
                    return Poll::Ready(Err(timed_out("keep-alive idle timeout")));
                }
                Poll::Pending
            }
        }
    }
}

impl Watched {
    fn watch_write<T>(
        &mut self,
        cx: &mut Context<'_>,
        polled: Poll<io::Result<T>>,
    ) -> Poll<io::Result<T>> {
        match polled {
            Poll::Ready(r) => {
                self.write_sleep = None;
                Poll::Ready(r)
            }
            Poll::Pending => {
                if expired(&mut self.write_sleep, self.stall, cx) {
                    self.metrics.connection_closed("write-stall");
                    tracing::warn!(
                        stall_timeout_s = self.stall.as_secs_f64(),
                        "client stopped reading its response: connection closed"
                    );
                    return Poll::Ready(Err(timed_out("the client stopped reading")));
                }
                Poll::Pending
            }
        }
    }
}

impl AsyncWrite for Watched {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        data: &[u8],
    ) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.io).poll_write(cx, data);
        self.watch_write(cx, polled)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let polled = Pin::new(&mut self.io).poll_write_vectored(cx, bufs);
        self.watch_write(cx, polled)
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let polled = Pin::new(&mut self.io).poll_flush(cx);
        self.watch_write(cx, polled)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let polled = Pin::new(&mut self.io).poll_shutdown(cx);
        self.watch_write(cx, polled)
    }
}

/// Wait for the open connections to close, up to `limit` (after the drain).
pub async fn wait_closed(state: &AppState, limit: Duration) {
    state.connections.wait_empty(limit).await;
}
