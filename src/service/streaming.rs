//! From a prepared run to a streaming response body.
//!
//! The computation runs on tokio's blocking pool while it holds a run permit; it hands
//! each event to a bounded channel, so a slow client slows the computation instead of
//! growing memory. The response body drains the channel, encodes, and ends when the
//! computation does, when the client goes away (the receiver drops: the sink returns
//! `Break` and `Control::cancel` is set), or when the drain timeout of a shutdown passes
//! (an `error` event of kind `shutdown`).

use super::encoding::{Encoder, Unrepresentable};
use super::error::ApiError;
use super::media::Format;
use super::metrics::{Metrics, RunEnd};
use super::AppState;
use crate::error::{InputError, Violation};
use crate::events::{ErrorEvent, Event};
use crate::model::DirectMethod;
use crate::pipeline::{Control, Outcome, Prepared, Sink};
use axum::body::Body;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use bytes::Bytes;
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc::error::SendTimeoutError;
use tokio::sync::{mpsc, oneshot, watch, OwnedSemaphorePermit, Semaphore};

/// Bytes gathered into one body chunk when events are already waiting (events that are
/// not yet computed are never waited for: each chunk goes out as soon as it exists).
const CHUNK_BYTES: usize = 32 * 1024;

/// Samples handed to the response body at once, unless [`BATCH_AGE`] passes first: the
/// first bytes still go out as soon as they exist, and a slow run still streams.
const BATCH_EVENTS: usize = 64;
const BATCH_AGE: Duration = Duration::from_millis(20);

/// What to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Job {
    /// The whole run: header events, samples, summary.
    Run,
    /// `run`, `system`, `modes`, `static` only.
    Modes,
}

/// Run `f` on the blocking pool; a panic becomes [`ApiError::Internal`] (logged).
pub async fn blocking<T, F>(f: F) -> Result<T, ApiError>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    let span = tracing::Span::current();
    let joined = tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        catch_unwind(AssertUnwindSafe(f)).map_err(|p| panic_message(p.as_ref()))
    })
    .await;
    match joined {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(msg)) => {
            tracing::error!(panic = ?msg, "computation panicked before the response");
            Err(ApiError::Internal(msg))
        }
        Err(e) => Err(ApiError::Internal(e.to_string())),
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "panic".to_string())
}

/// A share of the preparation memory budget, taken now or never (a refusal is 503 when
/// the bytes are merely busy, 422 when they could never fit).
pub struct Budget {
    semaphore: Arc<Semaphore>,
    metrics: Arc<Metrics>,
    total_bytes: usize,
}

impl Budget {
    pub fn new(state: &AppState) -> Budget {
        Budget {
            semaphore: Arc::clone(&state.preparation),
            metrics: Arc::clone(&state.metrics),
            total_bytes: state.config.preparation_budget_bytes,
        }
    }

    pub fn reserve(&self, bytes: usize) -> Result<OwnedSemaphorePermit, ApiError> {
        if bytes > self.total_bytes {
            return Err(ApiError::Input(InputError::Limit(vec![Violation::new(
                "/model",
                format!(
                    "preparing this request needs about {} MiB, more than the limit \
                     preparation_budget_bytes = {} bytes",
                    bytes >> 20,
                    self.total_bytes
                ),
            )])));
        }
        let units = bytes.div_ceil(super::BUDGET_UNIT).max(1);
        let units = u32::try_from(units).unwrap_or(u32::MAX);
        Arc::clone(&self.semaphore)
            .try_acquire_many_owned(units)
            .map_err(|_| {
                self.metrics.rejected_for_capacity();
                ApiError::PreparationBusy
            })
    }
}

/// Why a request may not run now: draining, or the cores still held by abandoned dense
/// analyses (while there are `max_concurrent_runs` of them, no run starts either, so that
/// leaving runs and starting new ones cannot pile up work).
fn refused_now(state: &AppState) -> Option<ApiError> {
    if state.shutdown.is_draining() {
        return Some(ApiError::ShuttingDown);
    }
    if crate::pipeline::abandoned_analyses() >= state.config.max_concurrent_runs {
        return Some(at_capacity(state));
    }
    None
}

fn at_capacity(state: &AppState) -> ApiError {
    state.metrics.rejected_for_capacity();
    ApiError::AtCapacity {
        max_concurrent_runs: state.config.max_concurrent_runs,
        max_queued_runs: state.config.max_queued_runs,
    }
}

/// A run permit, now or never: 503 (counted) when none is free, or while draining (sweeps
/// and measurements, which take several permits or hold one long).
pub fn take_permit(state: &AppState) -> Result<OwnedSemaphorePermit, ApiError> {
    if let Some(e) = refused_now(state) {
        return Err(e);
    }
    Arc::clone(&state.permits)
        .try_acquire_owned()
        .map_err(|_| at_capacity(state))
}

/// A run permit for a run or modes request with a body of `body_bytes`: at once when one
/// is free; else a place in the wait queue, if one of `max_queued_runs` is free and the
/// body fits in `queue_budget_bytes`, for at most `max_queue_wait_s` (permits go to the
/// waiting requests in arrival order: tokio's semaphore is fair); else 503 at once. A
/// closed-loop client that is refused sends again at once, so under overload a queue
/// keeps the cores on runs instead of on refusals. A shutdown's drain ends the wait.
pub async fn wait_for_permit(
    state: &AppState,
    body_bytes: usize,
) -> Result<OwnedSemaphorePermit, ApiError> {
    if let Some(e) = refused_now(state) {
        return Err(e);
    }
    if let Ok(permit) = Arc::clone(&state.permits).try_acquire_owned() {
        return Ok(permit);
    }
    let Some(_place) = state.queue.enter(body_bytes, &state.metrics) else {
        return Err(at_capacity(state));
    };
    tokio::select! {
        permit = Arc::clone(&state.permits).acquire_owned() => match (permit, refused_now(state)) {
            (Ok(permit), None) => Ok(permit),
            (_, Some(e)) => Err(e),
            (Err(_), None) => Err(at_capacity(state)),
        },
        () = tokio::time::sleep(state.config.max_queue_wait) => {
            state.metrics.queue_timed_out();
            Err(at_capacity(state))
        }
        () = state.shutdown.wait_draining() => Err(ApiError::ShuttingDown),
    }
}

/// The requests waiting for a run permit: how many, and the bytes of their bodies.
#[derive(Debug)]
pub struct Queue {
    max_places: usize,
    max_bytes: usize,
    taken: std::sync::Mutex<(usize, usize)>,
}

impl Queue {
    pub fn new(max_places: usize, max_bytes: usize) -> Queue {
        Queue {
            max_places,
            max_bytes,
            taken: std::sync::Mutex::new((0, 0)),
        }
    }

    /// Whether every place is taken (a request finding no permit gets 503 at once).
    pub fn is_full(&self) -> bool {
        self.lock().0 >= self.max_places
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, (usize, usize)> {
        self.taken
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A place for a request with a body of `bytes`, if one is free and the body fits.
    fn enter<'a>(&'a self, bytes: usize, metrics: &'a Metrics) -> Option<QueuePlace<'a>> {
        let mut taken = self.lock();
        if taken.0 >= self.max_places || taken.1.saturating_add(bytes) > self.max_bytes {
            return None;
        }
        taken.0 += 1;
        taken.1 += bytes;
        metrics.queued(1);
        Some(QueuePlace {
            queue: self,
            bytes,
            metrics,
        })
    }
}

/// A place in the [`Queue`], given back on drop (permit, timeout, drain, or the request's
/// future dropped).
struct QueuePlace<'a> {
    queue: &'a Queue,
    bytes: usize,
    metrics: &'a Metrics,
}

impl Drop for QueuePlace<'_> {
    fn drop(&mut self) {
        let mut taken = self.queue.lock();
        taken.0 -= 1;
        taken.1 -= self.bytes;
        self.metrics.queued(-1);
    }
}

/// With a run permit (taken before preparation: at capacity, 503 at once), start the
/// computation and return the streaming response.
pub fn respond(
    state: &Arc<AppState>,
    permit: OwnedSemaphorePermit,
    prepared: Prepared,
    job: Job,
    format: Format,
) -> Result<Response, ApiError> {
    let control = Control::new(prepared.limits.max_wall_time_s);
    let encoder = Encoder::new(
        format,
        prepared.coordinates().to_vec(),
        prepared.request.direct.method != DirectMethod::None,
    );
    let cancel = CancelOnDrop(Arc::clone(&control.cancel));
    let events = spawn_computation(
        Arc::clone(&state.metrics),
        permit,
        state.config.channel_capacity,
        state.config.stall_timeout,
        control,
        move |control, sink| match job {
            Job::Run => prepared.run(control, sink),
            Job::Modes => prepared.modes(control, sink),
        },
    );
    let body = body_stream(events, encoder, cancel, state.shutdown.abort_signal());
    Ok(streaming_response(Body::from_stream(body), format))
}

/// A streamed body with its media type, not to be cached or buffered on the way.
pub(super) fn streaming_response(body: Body, format: Format) -> Response {
    let mut response = body.into_response();
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(format.media_type()),
    );
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    // Reverse proxies (nginx) must pass chunks on as they come.
    headers.insert("x-accel-buffering", HeaderValue::from_static("no"));
    response
}

/// The two channels from a computation to its response body.
pub struct Events {
    /// The events in order; bounded, so a slow reader slows the computation.
    /// Events come in batches (see [`BATCH_EVENTS`]): one channel hand-over per batch
    /// instead of per event keeps the hand-over off the profile.
    pub stream: mpsc::Receiver<Vec<Event>>,
    /// An `error` event that ends the stream when the computation could not send it
    /// through the full channel (the reader stalled past the wall-time limit, or a panic):
    /// it never waits for the reader, so the permit is never held by a stalled client.
    pub last: oneshot::Receiver<Event>,
}

/// Start `job` on the blocking pool with its sink feeding a bounded channel. The permit
/// and the in-flight count are held until the job returns; a reader that stalls past the
/// run's deadline ends it (`wall-time`), so that it cannot hold the permit forever.
pub fn spawn_computation<F>(
    metrics: Arc<Metrics>,
    permit: OwnedSemaphorePermit,
    capacity: usize,
    stall_timeout: Duration,
    control: Control,
    job: F,
) -> Events
where
    F: FnOnce(&Control, &mut Sink<'_>) -> Outcome + Send + 'static,
{
    let (tx, stream) = mpsc::channel::<Vec<Event>>(capacity.max(1));
    let (last_tx, last) = oneshot::channel::<Event>();
    let span = tracing::Span::current();
    let runtime = tokio::runtime::Handle::current();
    tokio::task::spawn_blocking(move || {
        let _entered = span.enter();
        let _permit = permit;
        let guard = metrics.run_started();
        let mut stalled = false;
        let metrics = &metrics;
        let mut batch: Vec<Event> = Vec::with_capacity(BATCH_EVENTS);
        let mut last_send = std::time::Instant::now();
        let send = |batch: Vec<Event>, stalled: &mut bool| -> bool {
            let samples = batch
                .iter()
                .filter(|e| matches!(e, Event::Sample(_)))
                .count();
            // The reader takes nothing for the stall timeout: it has stalled.
            let sent = match runtime.block_on(tx.send_timeout(batch, stall_timeout)) {
                Ok(()) => true,
                Err(SendTimeoutError::Timeout(_)) => {
                    *stalled = true;
                    false
                }
                Err(SendTimeoutError::Closed(_)) => false,
            };
            if sent {
                metrics.samples_streamed(samples);
            }
            sent
        };
        let mut sink = |ev: Event| {
            // Samples are batched; any other event (headers, summary, error) goes out at
            // once with what is before it, and so does a batch that is full or old.
            let urgent = !matches!(ev, Event::Sample(_));
            batch.push(ev);
            if urgent || batch.len() >= BATCH_EVENTS || last_send.elapsed() >= BATCH_AGE {
                last_send = std::time::Instant::now();
                let full = std::mem::replace(&mut batch, Vec::with_capacity(BATCH_EVENTS));
                if !send(full, &mut stalled) {
                    return ControlFlow::Break(());
                }
            }
            ControlFlow::Continue(())
        };
        let result = catch_unwind(AssertUnwindSafe(|| job(&control, &mut sink)));
        if !batch.is_empty() {
            send(std::mem::take(&mut batch), &mut stalled);
        }
        let end = match result {
            Ok(Outcome::Completed { .. }) => RunEnd::Completed,
            Ok(Outcome::Failed(e)) => {
                tracing::warn!(kind = ?e.kind, detail = ?e.detail, "run failed");
                if stalled {
                    let _ = last_tx.send(Event::Error(e));
                }
                RunEnd::Failed
            }
            Ok(Outcome::Cancelled) if stalled => {
                tracing::warn!(
                    stall_timeout_s = stall_timeout.as_secs_f64(),
                    "run stopped: the client stopped reading its stream"
                );
                metrics.run_stalled();
                let _ = last_tx.send(Event::Error(ErrorEvent {
                    kind: "stalled".into(),
                    detail: format!(
                        "the client read nothing of the stream for the limit \
                         stall_timeout_s = {} s; the run was stopped",
                        stall_timeout.as_secs_f64()
                    ),
                    t: None,
                }));
                RunEnd::Failed
            }
            Ok(Outcome::Cancelled) => {
                tracing::info!("run cancelled: the client went away or the server is stopping");
                RunEnd::Cancelled
            }
            Err(p) => {
                let msg = panic_message(p.as_ref());
                tracing::error!(panic = ?msg, "computation panicked mid-stream");
                let _ = last_tx.send(Event::Error(ErrorEvent {
                    kind: "internal".into(),
                    detail: format!("an internal error stopped the computation: {msg}"),
                    t: None,
                }));
                RunEnd::Panicked
            }
        };
        guard.finish(end);
    });
    Events { stream, last }
}

/// Sets the computation's cancel flag when the response body is dropped, whether it
/// finished or the client went away mid-stream.
pub struct CancelOnDrop(pub Arc<AtomicBool>);

impl Drop for CancelOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

struct BodyState {
    events: Events,
    encoder: Encoder,
    cancel: CancelOnDrop,
    abort: watch::Receiver<bool>,
    started: bool,
    done: bool,
    /// An error to end the body with after the bytes before it went out.
    pending_error: Option<std::io::Error>,
}

// A transient value on the stack, one per chunk: boxing the event would cost more.
#[allow(clippy::large_enum_variant)]
enum Next {
    Event(Option<Vec<Event>>),
    Shutdown,
}

/// Resolves when the server's drain timeout has passed (or the server is gone).
async fn aborted(abort: &mut watch::Receiver<bool>) {
    let _ = abort.wait_for(|v| *v).await;
}

fn shutdown_event() -> Event {
    Event::Error(ErrorEvent {
        kind: "shutdown".into(),
        detail: "the server is shutting down and the drain timeout has passed".into(),
        t: None,
    })
}

/// The encoded event stream as body chunks.
pub fn body_stream(
    events: Events,
    encoder: Encoder,
    cancel: CancelOnDrop,
    abort: watch::Receiver<bool>,
) -> impl futures_util::Stream<Item = Result<Bytes, std::io::Error>> + Send {
    let state = BodyState {
        events,
        encoder,
        cancel,
        abort,
        started: false,
        done: false,
        pending_error: None,
    };
    futures_util::stream::unfold(state, |mut st| async move {
        if let Some(e) = st.pending_error.take() {
            st.done = true;
            return Some((Err(e), st));
        }
        if st.done {
            return None;
        }
        let mut out = Vec::new();
        if !st.started {
            st.started = true;
            st.encoder.start(&mut out);
        }
        let next = tokio::select! {
            biased;
            () = aborted(&mut st.abort) => Next::Shutdown,
            ev = st.events.stream.recv() => Next::Event(ev),
        };
        let written = match next {
            Next::Shutdown => {
                st.cancel.0.store(true, Ordering::Relaxed);
                st.done = true;
                let r = st.encoder.event(&shutdown_event(), &mut out);
                st.encoder.finish(&mut out);
                r
            }
            Next::Event(None) => {
                st.done = true;
                // The computation has returned: its last word, if any, is already there.
                let r = match st.events.last.try_recv() {
                    Ok(ev) => st.encoder.event(&ev, &mut out),
                    Err(_) => Ok(()),
                };
                st.encoder.finish(&mut out);
                r
            }
            Next::Event(Some(batch)) => {
                let mut r = Ok(());
                let mut next = Some(batch);
                while let Some(batch) = next.take() {
                    for ev in &batch {
                        r = st.encoder.event(ev, &mut out);
                        if r.is_err() {
                            break;
                        }
                    }
                    if r.is_err() || out.len() >= CHUNK_BYTES {
                        break;
                    }
                    next = st.events.stream.try_recv().ok();
                }
                r
            }
        };
        if let Err(Unrepresentable(e)) = written {
            st.pending_error = Some(std::io::Error::other(format!(
                "the run ended with an error ({}): {}",
                e.kind, e.detail
            )));
        }
        Some((Ok(Bytes::from(out)), st))
    })
}

#[cfg(test)]
mod tests {
    //! The transport on its own: a synthetic job stands in for the numerics.
    use super::*;
    use crate::events::SampleEvent;
    use futures_util::StreamExt;
    use std::time::{Duration, Instant};
    use tokio::sync::Semaphore;

    fn sample(t: f64) -> Event {
        Event::Sample(SampleEvent {
            t,
            nonlinear: None,
            exact: vec![t],
            direct: None,
            far_track_n: None,
            near_track_n: None,
        })
    }

    fn start(metrics: &Arc<Metrics>, control: Control, samples: usize) -> Events {
        let permit = Arc::new(Semaphore::new(1)).try_acquire_owned().unwrap();
        let stall = Duration::from_secs(60);
        spawn_computation(
            Arc::clone(metrics),
            permit,
            4,
            stall,
            control,
            move |c, sink| {
                for k in 0..samples {
                    if c.cancel.load(Ordering::Relaxed) || sink(sample(k as f64)).is_break() {
                        return Outcome::Cancelled;
                    }
                }
                Outcome::Completed { verdict: None }
            },
        )
    }

    /// Samples of the synthetic job that a test expects to be stopped early. Finite, so that
    /// a broken cancellation makes the job run to its end in about a second and the test
    /// fail on the outcome, rather than hang while the runtime waits for an endless job.
    /// Not reachable otherwise: the job blocks on the full channel (4 batches of 64) until
    /// the body is read or dropped.
    const ENDLESS: usize = 2_000_000;

    async fn wait_idle(metrics: &Metrics) -> bool {
        let until = Instant::now() + Duration::from_secs(5);
        while metrics.runs_in_flight() != 0 && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        metrics.runs_in_flight() == 0
    }

    #[tokio::test]
    async fn a_dropped_body_stops_the_computation() {
        let metrics = Arc::new(Metrics::default());
        let control = Control::unlimited();
        let (_tx, abort) = watch::channel(false);
        let events = start(&metrics, control.clone(), ENDLESS);
        let encoder = Encoder::new(Format::Ndjson, vec!["x".into()], false);
        let mut body = Box::pin(body_stream(
            events,
            encoder,
            CancelOnDrop(Arc::clone(&control.cancel)),
            abort,
        ));
        assert!(body.next().await.is_some());
        drop(body);
        assert!(wait_idle(&metrics).await, "the computation kept running");
        let text = metrics.render();
        assert!(text.contains("outcome=\"cancelled\"} 1"), "{text}");
        // Stopped where the reader left: the first chunk, the full channel (4 batches of
        // 64) and what the encoder and the body had in flight when it was dropped — a few
        // batches more under load (10 measured) — but nowhere near the job's ENDLESS
        // samples, which a broken cancellation would stream.
        let streamed: f64 = text
            .lines()
            .find_map(|l| l.strip_prefix("excavator_dyn_samples_streamed_total "))
            .and_then(|v| v.parse().ok())
            .expect("the samples counter");
        assert!(streamed <= 32.0 * 64.0, "{streamed} samples streamed");
    }

    #[tokio::test]
    async fn shutdown_ends_the_stream_with_an_error_event() {
        let metrics = Arc::new(Metrics::default());
        let control = Control::unlimited();
        let (tx, abort) = watch::channel(false);
        let events = start(&metrics, control.clone(), ENDLESS);
        let encoder = Encoder::new(Format::Ndjson, vec!["x".into()], false);
        let body = body_stream(
            events,
            encoder,
            CancelOnDrop(Arc::clone(&control.cancel)),
            abort,
        );
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_millis(50)).await;
            tx.send_replace(true);
        });
        let chunks: Vec<Bytes> = body.map(|c| c.unwrap()).collect().await;
        let text = String::from_utf8(chunks.concat()).unwrap();
        let last = text.lines().last().unwrap();
        assert!(last.contains("\"kind\":\"shutdown\""), "{last}");
        assert!(wait_idle(&metrics).await);
    }

    #[tokio::test]
    async fn a_completed_job_ends_the_stream_and_counts_samples() {
        let metrics = Arc::new(Metrics::default());
        let control = Control::unlimited();
        let (_tx, abort) = watch::channel(false);
        let events = start(&metrics, control.clone(), 1000);
        let encoder = Encoder::new(Format::Json, vec!["x".into()], false);
        let body = body_stream(
            events,
            encoder,
            CancelOnDrop(Arc::clone(&control.cancel)),
            abort,
        );
        let chunks: Vec<Bytes> = body.map(|c| c.unwrap()).collect().await;
        let doc: serde_json::Value = serde_json::from_slice(&chunks.concat()).unwrap();
        assert_eq!(doc["events"].as_array().map(Vec::len), Some(1000));
        assert!(wait_idle(&metrics).await);
        assert!(metrics
            .render()
            .contains("excavator_dyn_samples_streamed_total 1000"));
    }
}
