//! `excavator_dyn._native`: the crate's pipeline in a Python process.
//!
//! Nothing is computed here: each entry point prepares a request exactly as the CLI does
//! (`pipeline::prepare_bytes`, `sweep::prepare`, `measure::PreparedMeasurement::parse`,
//! `critical::prepare`, with the default limits) and runs it on a thread of its own with a
//! sink that appends each event to a log. Python reads the log while it grows (the events
//! stream as they are computed), and at the end takes the samples as columns of f64 bytes
//! (NumPy reads them without a copy) instead of one Python object per sample.
//!
//! The computation never holds the GIL; a Python thread that waits for it releases the
//! GIL too, and checks for signals every [`POLL`]: Ctrl-C sets the run's cancel flag (the
//! same `Control` the service sets when its client goes away), which the pipeline checks
//! between samples. A stream that Python drops cancels its run as well.

use excavator_dyn::critical::{self, CriticalStreamEvent};
use excavator_dyn::error::InputError;
use excavator_dyn::events::{Event, SampleEvent};
use excavator_dyn::measure::{MeasureEvent, PreparedMeasurement};
use excavator_dyn::model::Limits;
use excavator_dyn::pipeline::{self, Control, Outcome};
use excavator_dyn::problem::Problem;
use excavator_dyn::sweep::{self, SweepEvent};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use serde::Serialize;
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How often a waiting Python thread checks for signals (Ctrl-C).
const POLL: Duration = Duration::from_millis(20);

/// One event of any of the streams. Samples are stored as they come; the few large
/// events (headers, summaries: up to a few hundred bytes inline) are boxed, so that a
/// long run's log costs what its samples do.
enum Item {
    Sample(SampleEvent),
    Run(Box<Event>),
    Sweep(Box<SweepEvent>),
    Measure(MeasureEvent),
    Critical(Box<CriticalStreamEvent>),
}

impl Item {
    fn of_run(e: Event) -> Item {
        match e {
            Event::Sample(s) => Item::Sample(s),
            other => Item::Run(Box::new(other)),
        }
    }
}

/// A run's sample as `Event::Sample` writes it (`"event": "sample"` first).
#[derive(Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
enum SampleLine<'a> {
    Sample(&'a SampleEvent),
}

impl Item {
    fn name(&self) -> &'static str {
        match self {
            Item::Sample(_) => "sample",
            Item::Run(e) => e.name(),
            Item::Sweep(e) => match &**e {
                SweepEvent::Sweep(_) => "sweep",
                SweepEvent::Case(_) => "case",
                SweepEvent::SweepSummary(_) => "sweep_summary",
                SweepEvent::Error(_) => "error",
                SweepEvent::Progress(_) => "progress",
            },
            Item::Measure(e) => match e {
                MeasureEvent::Measurement(_) => "measurement",
                MeasureEvent::Sample(_) => "sample",
                MeasureEvent::Summary(_) => "summary",
            },
            Item::Critical(e) => match &**e {
                CriticalStreamEvent::Critical(_) => "critical",
                CriticalStreamEvent::Probe(_) => "probe",
                CriticalStreamEvent::CriticalSummary(_) => "critical_summary",
                CriticalStreamEvent::Error(_) => "error",
            },
        }
    }

    /// The event as the CLI writes it (one NDJSON line, without the newline).
    fn to_json(&self) -> String {
        let text = match self {
            Item::Sample(e) => serde_json::to_string(&SampleLine::Sample(e)),
            Item::Run(e) => serde_json::to_string(e),
            Item::Sweep(e) => serde_json::to_string(e),
            Item::Measure(e) => serde_json::to_string(e),
            Item::Critical(e) => serde_json::to_string(e),
        };
        text.unwrap_or_else(|e| {
            format!(
                r#"{{"event":"error","kind":"encoding","detail":{:?}}}"#,
                e.to_string()
            )
        })
    }
}

/// How a computation ended.
#[derive(Clone)]
struct End {
    /// `completed`, `failed` or `cancelled`.
    status: &'static str,
    /// Whether the criteria passed, when the request gave any.
    verdict: Option<bool>,
    /// What failed.
    detail: Option<String>,
}

struct Log {
    items: Vec<Item>,
    end: Option<End>,
    /// The fewest items a waiting reader needs beyond (usize::MAX: none waits for an
    /// item): a push wakes readers only then, not on every sample.
    wanted: usize,
}

impl Default for Log {
    fn default() -> Self {
        Log {
            items: Vec::new(),
            end: None,
            wanted: usize::MAX,
        }
    }
}

/// The log shared by the computing thread and Python.
#[derive(Default)]
struct Shared {
    log: Mutex<Log>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Log> {
        // A panic while the lock is held cannot leave the log half-written (a push is
        // the only mutation), so a poisoned lock is still a consistent log.
        self.log.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn push(&self, item: Item) {
        let mut log = self.lock();
        log.items.push(item);
        let wake = log.items.len() > log.wanted;
        drop(log);
        if wake {
            self.changed.notify_all();
        }
    }

    fn finish(&self, end: End) {
        self.lock().end = Some(end);
        self.changed.notify_all();
    }
}

fn end_of(outcome: Outcome) -> End {
    match outcome {
        Outcome::Completed { verdict } => End {
            status: "completed",
            verdict,
            detail: None,
        },
        Outcome::Failed(e) => End {
            status: "failed",
            verdict: None,
            detail: Some(e.detail),
        },
        Outcome::Cancelled => End {
            status: "cancelled",
            verdict: None,
            detail: None,
        },
    }
}

/// A computation in progress or finished: its event log, its end, its cancel flag.
#[pyclass(frozen, module = "excavator_dyn._native")]
struct Stream {
    shared: Arc<Shared>,
    cancel: Arc<AtomicBool>,
}

impl Drop for Stream {
    /// Nobody can read the events any more: stop computing them.
    fn drop(&mut self) {
        self.cancel.store(true, Ordering::Relaxed);
    }
}

/// A prepared computation, ready to run on its own thread.
type Job = Box<dyn FnOnce(&Control, &mut dyn FnMut(Item) -> ControlFlow<()>) -> Outcome + Send>;

/// A job, its control, and how many events it will log (room reserved at once, so that
/// the log does not move while it grows).
type Started = (Job, Control, usize);

fn spawn((job, control, events): Started) -> PyResult<Stream> {
    let shared = Arc::new(Shared::default());
    shared.lock().items.reserve(events);
    let cancel = Arc::clone(&control.cancel);
    let log = Arc::clone(&shared);
    std::thread::Builder::new()
        .name("excavator-dyn".into())
        .spawn(move || {
            let flag = Arc::clone(&control.cancel);
            let mut sink = |item: Item| {
                if flag.load(Ordering::Relaxed) {
                    return ControlFlow::Break(());
                }
                log.push(item);
                ControlFlow::Continue(())
            };
            let end = match catch_unwind(AssertUnwindSafe(|| job(&control, &mut sink))) {
                Ok(outcome) => end_of(outcome),
                Err(p) => End {
                    status: "failed",
                    verdict: None,
                    detail: Some(format!(
                        "internal error: {}",
                        p.downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| p.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "panic".into())
                    )),
                },
            };
            log.finish(end);
        })
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    Ok(Stream { shared, cancel })
}

fn problem_json(e: &InputError) -> String {
    serde_json::to_string(&Problem::from(e)).unwrap_or_else(|_| "{}".into())
}

/// A run's event to the stream, but its `progress` events: results carry none.
fn forward_run(sink: &mut dyn FnMut(Item) -> ControlFlow<()>, e: Event) -> ControlFlow<()> {
    match e {
        Event::Progress(_) => ControlFlow::Continue(()),
        e => sink(Item::of_run(e)),
    }
}

/// Prepare `body` as a request of `kind` and start it, exactly as the CLI does.
fn prepare(kind: &str, body: &[u8], workers: usize) -> Result<Option<Started>, String> {
    let limits = Limits::default();
    let unknown = || format!("unknown kind {kind:?}");
    let result: Result<Option<Started>, InputError> = match kind {
        "run" | "modes" | "validate" => pipeline::prepare_bytes(body, &limits).map(|p| {
            let control = Control::new(p.limits.max_wall_time_s);
            let events = p.samples() + 8;
            let job: Job = match kind {
                "run" => Box::new(move |c, sink| p.run(c, &mut |e| forward_run(sink, e))),
                "modes" => Box::new(move |c, sink| p.modes(c, &mut |e| forward_run(sink, e))),
                _ => return None,
            };
            Some((job, control, events))
        }),
        "sweep" => sweep::prepare(body, &limits, None).map(|s| {
            let events = s.case_count() + 2;
            let job: Job = Box::new(move |c, sink| {
                s.run(workers, c, &mut |e| match e {
                    // Progress is for streams a person watches; results carry none.
                    SweepEvent::Progress(_) => ControlFlow::Continue(()),
                    e => sink(Item::Sweep(Box::new(e))),
                })
            });
            Some((job, Control::unlimited(), events))
        }),
        "measure" => PreparedMeasurement::parse(body, &limits).map(|m| {
            let events = m.series.t.len() + 2;
            let job: Job = Box::new(move |_, sink| m.run(&mut |e| sink(Item::Measure(e))));
            Some((job, Control::unlimited(), events))
        }),
        "critical" => critical::prepare(body, &limits).map(|s| {
            let job: Job =
                Box::new(move |c, sink| s.run(c, &mut |e| sink(Item::Critical(Box::new(e)))));
            Some((job, Control::unlimited(), 32))
        }),
        _ => return Err(unknown()),
    };
    result.map_err(|e| problem_json(&e))
}

/// Prepare and start a computation. Returns `(stream, None)`, `(None, None)` for a valid
/// `validate`, or `(None, problem_json)` when the request is refused.
#[pyfunction]
#[pyo3(signature = (kind, body, workers=None))]
fn start(
    py: Python<'_>,
    kind: &str,
    body: Vec<u8>,
    workers: Option<usize>,
) -> PyResult<(Option<Stream>, Option<String>)> {
    let kind = kind.to_string();
    let workers = workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let prepared = py.detach(move || prepare(&kind, &body, workers));
    match prepared {
        Err(problem) if problem.starts_with("unknown kind") => {
            Err(pyo3::exceptions::PyValueError::new_err(problem))
        }
        Err(problem) => Ok((None, Some(problem))),
        Ok(None) => Ok((None, None)),
        Ok(Some(started)) => Ok((Some(spawn(started)?), None)),
    }
}

impl Stream {
    /// Wait (GIL released, signals checked every [`POLL`]) until `ready` holds of the log
    /// or `timeout_s` passes. Ctrl-C cancels the computation and raises KeyboardInterrupt.
    fn wait_until(
        &self,
        py: Python<'_>,
        timeout_s: Option<f64>,
        item: Option<usize>,
    ) -> PyResult<bool> {
        let ready = |log: &Log| log.end.is_some() || item.is_some_and(|i| log.items.len() > i);
        let deadline = timeout_s.map(|s| Instant::now() + Duration::from_secs_f64(s.max(0.0)));
        loop {
            let shared = &self.shared;
            let done = py.detach(|| {
                let mut log = shared.lock();
                let slice_end = Instant::now() + POLL;
                let until = deadline.map_or(slice_end, |d| d.min(slice_end));
                while !ready(&log) {
                    let now = Instant::now();
                    if now >= until {
                        return false;
                    }
                    if let Some(i) = item {
                        log.wanted = log.wanted.min(i);
                    }
                    log = shared
                        .changed
                        .wait_timeout(log, until - now)
                        .map(|(g, _)| g)
                        .unwrap_or_else(|p| p.into_inner().0);
                    // Whoever still waits for an item says so again before waiting.
                    log.wanted = usize::MAX;
                }
                true
            });
            if done {
                return Ok(true);
            }
            if let Err(e) = py.check_signals() {
                self.cancel.store(true, Ordering::Relaxed);
                return Err(e);
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(false);
            }
        }
    }
}

fn bytes_of(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_ne_bytes()).collect()
}

#[pymethods]
impl Stream {
    /// Event `index` as a JSON line, waiting for it to be computed; None once the stream
    /// has ended before it.
    #[pyo3(signature = (index, timeout_s=None))]
    fn get(
        &self,
        py: Python<'_>,
        index: usize,
        timeout_s: Option<f64>,
    ) -> PyResult<Option<String>> {
        self.wait_until(py, timeout_s, Some(index))?;
        let log = self.shared.lock();
        Ok(log.items.get(index).map(Item::to_json))
    }

    /// Wait for the end (None: until it comes). True once the computation has ended.
    #[pyo3(signature = (timeout_s=None))]
    fn wait(&self, py: Python<'_>, timeout_s: Option<f64>) -> PyResult<bool> {
        self.wait_until(py, timeout_s, None)
    }

    /// Ask the computation to stop (it stops at its next sample or probe).
    fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// `(status, verdict, detail)` once ended, else None.
    fn status(&self) -> Option<(&'static str, Option<bool>, Option<String>)> {
        let log = self.shared.lock();
        log.end
            .as_ref()
            .map(|e| (e.status, e.verdict, e.detail.clone()))
    }

    /// Events logged so far.
    fn __len__(&self) -> usize {
        self.shared.lock().items.len()
    }

    /// The JSON lines of every logged event named `name`, in order (for the few header and
    /// summary events; the samples come as columns).
    fn find(&self, name: &str) -> Vec<String> {
        let log = self.shared.lock();
        log.items
            .iter()
            .filter(|i| i.name() == name)
            .map(Item::to_json)
            .collect()
    }

    /// The samples logged so far as columns of native-endian f64 bytes: `t` (N), and for a
    /// run `exact`, `direct`, `nonlinear` (N × n, row-major; NaN where the nonlinear model
    /// has no sample), `far_track_n` (N); for a measurement `theta` (N × coordinates of its
    /// header). Absent solutions are None.
    fn columns<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let shared = &self.shared;
        let cols = py.detach(|| {
            let log = shared.lock();
            let mut t = Vec::new();
            let mut exact = Vec::new();
            let mut direct: Option<Vec<f64>> = None;
            let mut nonlinear: Option<Vec<f64>> = None;
            let mut far: Option<Vec<f64>> = None;
            let mut theta = Vec::new();
            let mut names: Vec<String> = Vec::new();
            let mut has_nonlinear = false;
            for item in &log.items {
                match item {
                    Item::Run(e) => {
                        if let Event::Run(r) = e.as_ref() {
                            has_nonlinear = r.nonlinear.is_some();
                        }
                    }
                    Item::Sample(s) => {
                        let row = t.len();
                        t.push(s.t);
                        let n = s.exact.len();
                        exact.extend_from_slice(&s.exact);
                        if let Some(d) = &s.direct {
                            direct.get_or_insert_with(Vec::new).extend_from_slice(d);
                        }
                        if has_nonlinear {
                            let nl = nonlinear.get_or_insert_with(Vec::new);
                            match &s.nonlinear {
                                Some(x) => nl.extend_from_slice(&x.q),
                                None => nl.extend(std::iter::repeat_n(f64::NAN, n)),
                            }
                        }
                        match (s.far_track_n, far.as_mut()) {
                            (Some(f), _) => far.get_or_insert_with(|| vec![f64::NAN; row]).push(f),
                            (None, Some(col)) => col.push(f64::NAN),
                            (None, None) => {}
                        }
                    }
                    Item::Measure(MeasureEvent::Measurement(h)) => names = h.coordinates.clone(),
                    Item::Measure(MeasureEvent::Sample(s)) => {
                        t.push(s.t);
                        theta.extend(
                            names
                                .iter()
                                .map(|c| s.theta.get(c).copied().unwrap_or(f64::NAN)),
                        );
                    }
                    _ => {}
                }
            }
            [
                ("t", Some(t)),
                ("exact", Some(exact)),
                ("direct", direct),
                ("nonlinear", nonlinear),
                ("far_track_n", far),
                ("theta", Some(theta)),
            ]
            .map(|(k, v)| (k, v.map(|v| bytes_of(&v))))
        });
        let out = PyDict::new(py);
        for (k, v) in cols {
            match v {
                Some(b) => out.set_item(k, PyBytes::new(py, &b))?,
                None => out.set_item(k, py.None())?,
            }
        }
        Ok(out)
    }
}

/// The embedded 16 t machine's run request at `temperature_c` (JSON).
#[pyfunction]
#[pyo3(signature = (temperature_c=80.0))]
fn example(temperature_c: f64) -> PyResult<String> {
    if !temperature_c.is_finite() {
        return Err(pyo3::exceptions::PyValueError::new_err(
            "temperature_c must be a finite number [°C]",
        ));
    }
    let request = excavator_dyn::examples::default_request(temperature_c);
    serde_json::to_string(&request)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))
}

/// An embedded example by name (JSON), None when there is none.
#[pyfunction]
fn example_named(name: &str) -> Option<String> {
    excavator_dyn::examples::by_name(name).and_then(|r| serde_json::to_string(&r).ok())
}

/// The names of the embedded examples.
#[pyfunction]
fn example_names() -> Vec<&'static str> {
    excavator_dyn::examples::names()
}

/// The limits in force in process (the CLI's defaults), JSON.
#[pyfunction]
fn limits() -> String {
    serde_json::to_string(&Limits::default()).unwrap_or_else(|_| "{}".into())
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Stream>()?;
    m.add_function(wrap_pyfunction!(start, m)?)?;
    m.add_function(wrap_pyfunction!(example, m)?)?;
    m.add_function(wrap_pyfunction!(example_named, m)?)?;
    m.add_function(wrap_pyfunction!(example_names, m)?)?;
    m.add_function(wrap_pyfunction!(limits, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SCHEMA_VERSION", excavator_dyn::SCHEMA_VERSION)?;
    Ok(())
}
