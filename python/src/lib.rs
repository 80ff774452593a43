//! `excavator_dyn._native`: the crate's pipeline in a Python process.
//!
//! Nothing is computed here: each entry point prepares a request exactly as the CLI does
//! (`pipeline::prepare_bytes`, `sweep::prepare`, `measure::PreparedMeasurement::parse`,
//! `critical::prepare`, with the default limits) and runs it on a thread of its own with a
//! sink that appends each event to a log. Python reads the log while it grows (the events
//! stream as they are computed), and at the end takes the samples as columns of f64 bytes
//! (NumPy reads them without a copy) instead of one Python object per sample. A run hands
//! its samples over in batches (`Prepared::run_batched`), which the log keeps as those
//! columns directly; a sample's event is made of its row only when Python asks for it.
//!
//! The computation never holds the GIL; a Python thread that waits for it releases the
//! GIL too, and checks for signals every [`POLL`]: Ctrl-C sets the run's cancel flag (the
//! same `Control` the service sets when its client goes away), which the pipeline checks
//! between samples. A stream that Python drops cancels its run as well.

use excavator_dyn::critical::{self, CriticalStreamEvent};
use excavator_dyn::error::InputError;
use excavator_dyn::events::{Event, NonlinearSample, SampleView};
use excavator_dyn::measure::{MeasureEvent, PreparedMeasurement};
use excavator_dyn::model::Limits;
use excavator_dyn::pipeline::{self, Control, Outcome, SampleBatch};
use excavator_dyn::problem::Problem;
use excavator_dyn::sweep::{self, SweepEvent};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How often a waiting Python thread checks for signals (Ctrl-C).
const POLL: Duration = Duration::from_millis(20);

/// One event of any of the streams. A run's sample is its row in the log's [`Columns`];
/// the other events are boxed, so that a long run's log costs what its samples do.
enum Item {
    /// Row of the run's sample in [`Columns`].
    Sample(usize),
    Run(Box<Event>),
    Sweep(Box<SweepEvent>),
    Measure(Box<MeasureEvent>),
    Critical(Box<CriticalStreamEvent>),
}

/// A run's samples as they arrive, in columns: what their `sample` events carry.
#[derive(Default)]
struct Columns {
    /// Coordinates per row.
    n: usize,
    t: Vec<f64>,
    /// q of the exact solution, n per row.
    exact: Vec<f64>,
    /// q of the direct solution, n per row, once a sample has one.
    direct: Option<Vec<f64>>,
    /// Track reactions (near, far).
    tracks: Vec<(Option<f64>, Option<f64>)>,
    /// The nonlinear model's samples, up to the last row that has one.
    nonlinear: Vec<Option<NonlinearSample>>,
}

impl Columns {
    fn reserve(&mut self, rows: usize, n: usize) {
        self.t.reserve(rows);
        self.exact.reserve(rows * n);
        self.tracks.reserve(rows);
    }

    /// Append one sample; its row.
    fn push(&mut self, s: &SampleView<'_>) -> usize {
        let row = self.t.len();
        self.n = s.exact.len();
        self.t.push(s.t);
        self.exact.extend_from_slice(s.exact);
        if let Some(d) = s.direct {
            self.direct
                .get_or_insert_with(|| Vec::with_capacity(self.exact.capacity()))
                .extend_from_slice(d);
        }
        self.tracks.push((s.near_track_n, s.far_track_n));
        if let Some(x) = s.nonlinear {
            self.nonlinear.resize(row, None);
            self.nonlinear.push(Some(x.clone()));
        } else if !self.nonlinear.is_empty() {
            self.nonlinear.push(None);
        }
        row
    }

    /// Row `i` as its sample event has it.
    fn view(&self, i: usize) -> SampleView<'_> {
        let n = self.n;
        let (near, far) = self.tracks[i];
        SampleView {
            t: self.t[i],
            exact: &self.exact[n * i..n * (i + 1)],
            direct: self.direct.as_ref().map(|d| &d[n * i..n * (i + 1)]),
            far_track_n: far,
            near_track_n: near,
            nonlinear: self.nonlinear.get(i).and_then(Option::as_ref),
        }
    }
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
            Item::Measure(e) => match &**e {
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

    /// The event as the CLI writes it (one NDJSON line, without the newline); a sample's
    /// row is in `columns`.
    fn to_json(&self, columns: &Columns) -> String {
        let text = match self {
            Item::Sample(row) => {
                let mut line = Vec::new();
                columns.view(*row).write_json(&mut line);
                // JSON is UTF-8.
                return String::from_utf8_lossy(&line).into_owned();
            }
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
    /// The run's samples the `Item::Sample`s point into.
    columns: Columns,
    end: Option<End>,
    /// The fewest items a waiting reader needs beyond (usize::MAX: none waits for an
    /// item): a push wakes readers only then, not on every sample.
    wanted: usize,
}

impl Default for Log {
    fn default() -> Self {
        Log {
            items: Vec::new(),
            columns: Columns::default(),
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
        self.pushed(log);
    }

    /// A run's samples: into the columns, an item each, under one lock.
    fn push_samples<'v>(&self, samples: impl IntoIterator<Item = SampleView<'v>>) {
        let mut log = self.lock();
        let Log { items, columns, .. } = &mut *log;
        for s in samples {
            items.push(Item::Sample(columns.push(&s)));
        }
        self.pushed(log);
    }

    /// Wake the readers that wait for what has just been pushed.
    fn pushed(&self, log: MutexGuard<'_, Log>) {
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

/// What a computation writes its events to: the shared log, until it is cancelled.
struct Logger {
    shared: Arc<Shared>,
    cancel: Arc<AtomicBool>,
}

impl Logger {
    fn item(&self, item: Item) -> ControlFlow<()> {
        if self.cancel.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        self.shared.push(item);
        ControlFlow::Continue(())
    }

    fn samples<'v>(&self, samples: impl IntoIterator<Item = SampleView<'v>>) -> ControlFlow<()> {
        if self.cancel.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        self.shared.push_samples(samples);
        ControlFlow::Continue(())
    }

    fn batch(&self, batch: &SampleBatch) -> ControlFlow<()> {
        self.samples((0..batch.len()).map(|i| batch.sample(i)))
    }
}

/// A prepared computation, ready to run on its own thread.
type Job = Box<dyn FnOnce(&Control, &Logger) -> Outcome + Send>;

/// A job, its control, how many events it will log and how many coordinates a sample has
/// (room reserved at once, so that the log does not move while it grows).
type Started = (Job, Control, usize, usize);

fn spawn((job, control, events, dofs): Started) -> PyResult<Stream> {
    let shared = Arc::new(Shared::default());
    {
        let mut log = shared.lock();
        log.items.reserve(events);
        if dofs > 0 {
            log.columns.reserve(events, dofs);
        }
    }
    let cancel = Arc::clone(&control.cancel);
    let logger = Logger {
        shared: Arc::clone(&shared),
        cancel: Arc::clone(&control.cancel),
    };
    std::thread::Builder::new()
        .name("excavator-dyn".into())
        .spawn(move || {
            let log = &logger.shared;
            let end = match catch_unwind(AssertUnwindSafe(|| job(&control, &logger))) {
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

/// A run's event to the stream, but its `progress` events: results carry none. (Samples
/// come as batches; a `sample` event is logged the same way, as its row.)
fn forward_run(log: &Logger, e: Event) -> ControlFlow<()> {
    match e {
        Event::Progress(_) => ControlFlow::Continue(()),
        Event::Sample(s) => log.samples([SampleView {
            t: s.t,
            exact: &s.exact,
            direct: s.direct.as_deref(),
            far_track_n: s.far_track_n,
            near_track_n: s.near_track_n,
            nonlinear: s.nonlinear.as_ref(),
        }]),
        e => log.item(Item::Run(Box::new(e))),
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
            let dofs = p.coordinates().len();
            let job: Job = match kind {
                "run" => Box::new(move |c, log| {
                    p.run_batched(c, &mut |e| forward_run(log, e), &mut |b| log.batch(b))
                }),
                "modes" => Box::new(move |c, log| p.modes(c, &mut |e| forward_run(log, e))),
                _ => return None,
            };
            Some((job, control, events, dofs))
        }),
        "sweep" => sweep::prepare(body, &limits, None).map(|s| {
            let events = s.case_count() + 2;
            let job: Job = Box::new(move |c, log| {
                s.run(workers, c, &mut |e| match e {
                    // Progress is for streams a person watches; results carry none.
                    SweepEvent::Progress(_) => ControlFlow::Continue(()),
                    e => log.item(Item::Sweep(Box::new(e))),
                })
            });
            Some((job, Control::unlimited(), events, 0))
        }),
        "measure" => PreparedMeasurement::parse(body, &limits).map(|m| {
            let events = m.series.t.len() + 2;
            let job: Job =
                Box::new(move |_, log| m.run(&mut |e| log.item(Item::Measure(Box::new(e)))));
            Some((job, Control::unlimited(), events, 0))
        }),
        "critical" => critical::prepare(body, &limits).map(|s| {
            let job: Job =
                Box::new(move |c, log| s.run(c, &mut |e| log.item(Item::Critical(Box::new(e)))));
            Some((job, Control::unlimited(), 32, 0))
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
    let mut out = Vec::with_capacity(8 * values.len());
    for v in values {
        out.extend_from_slice(&v.to_ne_bytes());
    }
    out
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
        Ok(log.items.get(index).map(|i| i.to_json(&log.columns)))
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
            .map(|i| i.to_json(&log.columns))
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
            let run = &log.columns;
            let mut t = run.t.clone();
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
                    Item::Measure(e) => match e.as_ref() {
                        MeasureEvent::Measurement(h) => names = h.coordinates.clone(),
                        MeasureEvent::Sample(s) => {
                            t.push(s.t);
                            theta.extend(
                                names
                                    .iter()
                                    .map(|c| s.theta.get(c).copied().unwrap_or(f64::NAN)),
                            );
                        }
                        MeasureEvent::Summary(_) => {}
                    },
                    _ => {}
                }
            }
            let rows = run.t.len();
            let nonlinear = has_nonlinear.then(|| {
                let mut nl = Vec::with_capacity(rows * run.n);
                for i in 0..rows {
                    match run.nonlinear.get(i).and_then(Option::as_ref) {
                        Some(x) => nl.extend_from_slice(&x.q),
                        None => nl.extend(std::iter::repeat_n(f64::NAN, run.n)),
                    }
                }
                nl
            });
            // Present once a sample has a far-track reaction; NaN in rows without one.
            let far = run.tracks.iter().any(|(_, f)| f.is_some()).then(|| {
                run.tracks
                    .iter()
                    .map(|(_, f)| f.unwrap_or(f64::NAN))
                    .collect::<Vec<f64>>()
            });
            [
                ("t", Some(bytes_of(&t))),
                ("exact", Some(bytes_of(&run.exact))),
                ("direct", run.direct.as_deref().map(bytes_of)),
                ("nonlinear", nonlinear.as_deref().map(bytes_of)),
                ("far_track_n", far.as_deref().map(bytes_of)),
                ("theta", Some(bytes_of(&theta))),
            ]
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
