//! `POST /v1/sweeps` and `POST /v1/measurements`: the same streaming discipline as a run
//! (validated before the response starts, computed on the blocking pool under run permits,
//! a bounded channel to the body, cancelled when the client goes away), for the two
//! study kinds whose events are not a run's. NDJSON, or one JSON document.

use super::error::ApiError;
use super::handlers::JsonBody;
use super::media::{self, Format};
use super::streaming::{blocking, streaming_response, take_permit, Budget, CancelOnDrop};
use super::AppState;
use crate::measure::PreparedMeasurement;
use crate::pipeline::{Control, Outcome};
use crate::sweep;
use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderMap};
use axum::response::Response;
use bytes::Bytes;
use serde::Serialize;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use tokio::sync::mpsc::error::SendTimeoutError;
use tokio::sync::{mpsc, OwnedSemaphorePermit};

const STUDY_FORMATS: &[Format] = &[Format::Ndjson, Format::Json];

/// Take one run permit (503 when none is free) and as many more as are free right now, up
/// to `wanted`: a sweep runs its cases in parallel within the service's concurrency limit.
fn permits(state: &Arc<AppState>, wanted: usize) -> Result<Vec<OwnedSemaphorePermit>, ApiError> {
    let first = take_permit(state)?;
    let mut held = vec![first];
    while held.len() < wanted.max(1) {
        match Arc::clone(&state.permits).try_acquire_owned() {
            Ok(p) => held.push(p),
            Err(_) => break,
        }
    }
    Ok(held)
}

/// Stream what `job` emits as NDJSON lines, or gather it into `{"events":[…]}`.
fn respond<E, F>(
    state: &Arc<AppState>,
    held: Vec<OwnedSemaphorePermit>,
    format: Format,
    job: F,
) -> Response
where
    E: Serialize,
    F: FnOnce(usize, &Control, &mut dyn FnMut(E) -> ControlFlow<()>) -> Outcome + Send + 'static,
{
    let control = Control::new(state.config.limits.max_wall_time_s);
    let cancel = CancelOnDrop(Arc::clone(&control.cancel));
    let (tx, rx) = mpsc::channel::<Bytes>(state.config.channel_capacity.max(1));
    let metrics = Arc::clone(&state.metrics);
    let span = tracing::Span::current();
    let stall = state.config.stall_timeout;
    let runtime = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let workers = held.len();
        let _held = held;
        let guard = metrics.run_started();
        let mut first = true;
        let mut stalled = false;
        let mut sink = |ev: E| {
            let mut line = Vec::with_capacity(256);
            if format == Format::Json {
                line.extend_from_slice(if first { b"{\"events\":[" } else { b"," });
            }
            first = false;
            if serde_json::to_writer(&mut line, &ev).is_err() {
                return ControlFlow::Break(());
            }
            if format == Format::Ndjson {
                line.push(b'\n');
            }
            // A reader that takes nothing for the stall timeout has stalled: stop.
            match runtime.block_on(tx.send_timeout(Bytes::from(line), stall)) {
                Ok(()) => ControlFlow::Continue(()),
                Err(SendTimeoutError::Timeout(_)) => {
                    stalled = true;
                    ControlFlow::Break(())
                }
                Err(SendTimeoutError::Closed(_)) => ControlFlow::Break(()),
            }
        };
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            job(workers, &control, &mut sink)
        }));
        if stalled {
            tracing::warn!(
                stall_timeout_s = stall.as_secs_f64(),
                "study stopped: the client stopped reading its stream"
            );
            metrics.run_stalled();
        } else if format == Format::Json {
            let close: &[u8] = if first { b"{\"events\":[]}" } else { b"]}" };
            let _ = runtime.block_on(tx.send_timeout(Bytes::from_static(close), stall));
        }
        guard.finish(match outcome {
            Ok(Outcome::Completed { .. }) => super::metrics::RunEnd::Completed,
            Ok(Outcome::Failed(_)) => super::metrics::RunEnd::Failed,
            Ok(Outcome::Cancelled) => super::metrics::RunEnd::Cancelled,
            Err(_) => super::metrics::RunEnd::Panicked,
        });
    });
    // The body holds the cancel guard: dropping it (client gone) stops the computation.
    let body = futures_util::stream::unfold((rx, cancel), |(mut rx, cancel)| async move {
        rx.recv()
            .await
            .map(|b| (Ok::<_, std::io::Error>(b), (rx, cancel)))
    });
    streaming_response(Body::from_stream(body), format)
}

/// `POST /v1/sweeps`: one `case` event per case as each finishes, then `sweep_summary`.
pub async fn sweeps(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let format = media::negotiate(headers.get(header::ACCEPT), STUDY_FORMATS)?;
    let limits = state.config.limits.clone();
    let budget = Budget::new(&state);
    // Set when this handler is dropped (the client went away): validation stops.
    let cancel = Arc::new(AtomicBool::new(false));
    let _stop = CancelOnDrop(Arc::clone(&cancel));
    let prepared = blocking(move || {
        let _parsing = budget.reserve(crate::budget::parse_bytes(body.len()))?;
        // Validation assembles (and drops) the small cases one at a time.
        let _assembly = budget.reserve(crate::budget::assembly_bytes(140))?;
        sweep::prepare_cancellable(&body, &limits, None, &cancel).map_err(ApiError::from)
    })
    .await??;
    let held = permits(&state, prepared.header.cases)?;
    Ok(respond(
        &state,
        held,
        format,
        move |workers, control, sink| prepared.run(workers, control, sink),
    ))
}

/// `POST /v1/critical`: the critical disturbance, one `probe` event per nonlinear run as it
/// finishes, then `critical_summary`. The probes run one after another on one run permit.
pub async fn critical(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let format = media::negotiate(headers.get(header::ACCEPT), STUDY_FORMATS)?;
    let limits = state.config.limits.clone();
    let budget = Budget::new(&state);
    let prepared = blocking(move || {
        let _parsing = budget.reserve(crate::budget::parse_bytes(body.len()))?;
        // An excavator: a 6- or 7-DOF assembly and the nonlinear model beside it.
        let _assembly = budget.reserve(crate::budget::assembly_bytes(7))?;
        crate::critical::prepare(&body, &limits).map_err(ApiError::from)
    })
    .await??;
    let held = permits(&state, 1)?;
    Ok(respond(&state, held, format, move |_, control, sink| {
        prepared.run(control, sink)
    }))
}

/// `POST /v1/measurements`: the reconstructed coordinates of a measured run.
pub async fn measurements(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let format = media::negotiate(headers.get(header::ACCEPT), STUDY_FORMATS)?;
    let limits = state.config.limits.clone();
    let budget = Budget::new(&state);
    let prepared = blocking(move || {
        let _parsing = budget.reserve(crate::budget::parse_bytes(body.len()))?;
        PreparedMeasurement::parse(&body, &limits).map_err(ApiError::from)
    })
    .await??;
    let held = permits(&state, 1)?;
    Ok(respond(&state, held, format, move |_, _, sink| {
        prepared.run(sink)
    }))
}
