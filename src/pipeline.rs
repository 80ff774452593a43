//! The run, stage by stage, as one ordered event stream. Transport calls [`prepare`]
//! (validation and assembly: cheap, so a bad request is refused before any stream starts),
//! then [`Prepared::run`] or [`Prepared::modes`] with a sink that writes each event out.

use crate::analysis::{self, ComplexModes, ModeKind, NormalModes};
use crate::assembly::nonlinear::{NonlinearModel, NQ, PLANAR};
use crate::assembly::{self, Assembled};
use crate::error::InputError;
use crate::events::*;
use crate::model::matrices::Matrix;
use crate::model::{DirectMethod, InitialConditions, Limits, Model, ModesSelection, RunRequest};
use crate::report::nonlinear::{NonlinearIndicators, NonlinearSetup};
use crate::report::{self, Indicators, MachineIndicators};
use crate::solutions::classical::ClassicalModal;
use crate::solutions::exact::ExactSolution;
use crate::solutions::nonlinear::{self as nl_solver, Advance, Tolerances};
use crate::solutions::{direct, SolveError};
use sha2::{Digest, Sha256};
use std::cell::{Cell, RefCell};
use std::ops::ControlFlow;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU8, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

mod direct_feed;
mod placement;
pub use direct_feed::in_flight_bytes as direct_feed_bytes;
pub use placement::spread_direct_thread;

/// Eigenvector condition number above which the exact solution uses the matrix exponential.
pub const MAX_EIGENVECTOR_CONDITION: f64 = 1e5;

/// The analysis behind the header events: normal modes, complex modes, the exact solution.
type Analysis = (NormalModes, ComplexModes, ExactSolution);

/// A validated, assembled run, ready to stream.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub request: RunRequest,
    pub assembled: Assembled,
    /// y0 = [q(0), q̇(0)].
    pub y0: Vec<f64>,
    pub limits: Limits,
    /// Wall-clock seconds spent validating and assembling.
    pub assembly_s: f64,
    /// The nonlinear model, when the request asked for it (docs/model.md §10).
    pub nonlinear: Option<NonlinearModel>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The summary was emitted; `verdict` is Some(passed) when criteria were given.
    Completed { verdict: Option<bool> },
    /// An `error` event was emitted.
    Failed(ErrorEvent),
    /// The sink or the control asked to stop; nothing more was emitted.
    Cancelled,
}

/// Cancellation (the client went away, the server is shutting down) and the wall-time
/// limit, checked between samples and inside every long stage.
#[derive(Debug, Clone)]
pub struct Control {
    pub cancel: Arc<AtomicBool>,
    pub deadline: Option<Instant>,
}

impl Control {
    pub fn new(max_wall_time_s: f64) -> Self {
        Control {
            cancel: Arc::new(AtomicBool::new(false)),
            deadline: Instant::now().checked_add(Duration::from_secs_f64(max_wall_time_s)),
        }
    }

    pub fn unlimited() -> Self {
        Control {
            cancel: Arc::new(AtomicBool::new(false)),
            deadline: None,
        }
    }

    /// Whether the run is to stop now, and why.
    fn halt(&self) -> Option<Halt> {
        self.halt_at(Instant::now())
    }

    /// [`Control::halt`] with the time already read.
    fn halt_at(&self, now: Instant) -> Option<Halt> {
        if self.cancel.load(Ordering::Relaxed) {
            Some(Halt::Cancelled)
        } else if self.deadline.is_some_and(|d| now > d) {
            Some(Halt::WallTime)
        } else {
            None
        }
    }
}

/// Why a run stopped before its end, other than by a failure of the numerics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Halt {
    /// The client went away or the server is shutting down: nothing more is written.
    Cancelled,
    /// The wall-time limit passed: the stream ends with an `error` event.
    WallTime,
}

/// How a stage ended early.
enum Ended {
    Failed(ErrorEvent),
    Halted(Halt),
}

/// One stage's `progress` events (at most every [`PROGRESS_INTERVAL_S`], none in its first
/// interval) and control checks: [`Stage::tick`] is what a long loop calls between
/// iterations.
struct Stage<'s, 'a> {
    control: &'s Control,
    sink: RefCell<&'s mut Sink<'a>>,
    name: &'static str,
    started: Instant,
    last: Cell<Instant>,
    halted: Cell<Option<Halt>>,
}

impl<'s, 'a> Stage<'s, 'a> {
    fn new(name: &'static str, control: &'s Control, sink: &'s mut Sink<'a>) -> Self {
        let now = Instant::now();
        Stage {
            control,
            sink: RefCell::new(sink),
            name,
            started: now,
            last: Cell::new(now),
            halted: Cell::new(None),
        }
    }

    /// With the part of the stage done: `true` to go on, `false` once the run is to stop
    /// (and from then on), the reason in [`Stage::halted`].
    fn tick(&self, fraction: f64) -> bool {
        if self.halted.get().is_some() {
            return false;
        }
        if let Some(h) = self.control.halt() {
            self.halted.set(Some(h));
            return false;
        }
        let now = Instant::now();
        if (now - self.last.get()).as_secs_f64() >= PROGRESS_INTERVAL_S {
            self.last.set(now);
            let ev = Event::Progress(ProgressEvent {
                stage: self.name.to_string(),
                fraction: if fraction.is_finite() {
                    fraction.clamp(0.0, 1.0)
                } else {
                    0.0
                },
                elapsed_s: (now - self.started).as_secs_f64(),
            });
            let sent = (self.sink.borrow_mut())(ev);
            if sent.is_break() {
                self.halted.set(Some(Halt::Cancelled));
                return false;
            }
        }
        true
    }

    fn halted(&self) -> Halt {
        self.halted.get().unwrap_or(Halt::Cancelled)
    }
}

/// Systems of more DOFs than this are analysed on a thread of their own, which the run
/// abandons when its control says stop: faer's dense eigen-decompositions cannot be
/// interrupted, so the run does not wait for one it no longer needs (its run permit is
/// freed at once; the thread finishes, bounded by the admitted cost, and its result is
/// dropped). Smaller systems take milliseconds and are analysed in line.
pub const DETACHED_ANALYSIS_ABOVE_DOFS: usize = 64;

/// How often a run waiting for its detached analysis checks its control.
const ANALYSIS_POLL: Duration = Duration::from_millis(50);

/// Detached analyses still computing for runs that have ended.
static ABANDONED: AtomicI64 = AtomicI64::new(0);

/// Dense analyses still computing whose run has ended (client gone, wall time, shutdown):
/// each holds a core until it finishes. The service counts them against its concurrency.
pub fn abandoned_analyses() -> usize {
    usize::try_from(ABANDONED.load(Ordering::Acquire)).unwrap_or(0)
}

const JOB_RUNNING: u8 = 0;
const JOB_DONE: u8 = 1;
const JOB_ABANDONED: u8 = 2;

/// The analysis and the seconds of its three parts.
type Analysed = (Analysis, [f64; 3]);

/// Normal modes, complex modes and the exact solution's set-up, timed.
fn analysis_job(sys: &crate::system::LinearSystem, y0: &[f64]) -> Result<Analysed, ErrorEvent> {
    let analysis_error = |e: String| ErrorEvent {
        kind: "analysis".into(),
        detail: e,
        t: None,
    };
    let clock = Instant::now();
    let normal = analysis::normal_modes(sys).map_err(|e| analysis_error(e.to_string()))?;
    let normal_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let complex = analysis::complex_modes(sys).map_err(|e| analysis_error(e.to_string()))?;
    let complex_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let exact = ExactSolution::new(sys, &complex, y0, MAX_EIGENVECTOR_CONDITION)
        .map_err(|e| solve_error_event(&e))?;
    let exact_s = clock.elapsed().as_secs_f64();
    Ok(((normal, complex, exact), [normal_s, complex_s, exact_s]))
}

/// The `error` event of a run stopped by its wall-time limit.
fn wall_time_event(limit_s: f64, t: Option<f64>) -> ErrorEvent {
    ErrorEvent {
        kind: "wall-time".into(),
        detail: format!("the run exceeded the limit max_wall_time_s = {limit_s} s"),
        t,
    }
}

/// Parse, validate and assemble. Every refusal is an [`InputError`] with pointers.
pub fn prepare_bytes(bytes: &[u8], limits: &Limits) -> Result<Prepared, InputError> {
    prepare(RunRequest::parse(bytes)?, limits)
}

/// Validate and assemble a parsed request.
pub fn prepare(request: RunRequest, limits: &Limits) -> Result<Prepared, InputError> {
    let started = Instant::now();
    request.check_settings(limits)?;
    // Refused by its estimated memory and time before anything of its size is built.
    crate::budget::admit(&request, limits)?;
    let dense_max = analysis::dense_copy_max_dofs(request.modes, crate::budget::dofs(&request));
    let assembled = assembly::assemble_dense_up_to(&request.model, limits, dense_max)
        .map_err(InputError::Invalid)?;
    let n = assembled.system.dofs();
    if n > limits.max_dofs {
        return Err(InputError::Limit(vec![crate::error::Violation::new(
            "/model",
            format!("{n} DOFs exceed the limit max_dofs = {}", limits.max_dofs),
        )]));
    }
    check_modes(request.modes, n)?;
    let y0 = request
        .initial_state(&assembled.system.coordinates)
        .map_err(InputError::Invalid)?;
    let nonlinear = match (&request.nonlinear, &request.model, &assembled.excavator) {
        (Some(settings), Model::Excavator(model), Some(x)) => {
            Some(NonlinearModel::new(model, x, settings, "/model").map_err(InputError::Invalid)?)
        }
        _ => None,
    };
    Ok(Prepared {
        request,
        assembled,
        y0,
        limits: limits.clone(),
        assembly_s: started.elapsed().as_secs_f64(),
        nonlinear,
    })
}

/// `modes` against the system's size: a count within 1 … n, `"all"` only up to
/// [`analysis::ALL_MODES_MAX_DOFS`].
fn check_modes(selection: Option<ModesSelection>, n: usize) -> Result<(), InputError> {
    let refuse = |pointer: &str, reason: String| {
        Err(InputError::Invalid(vec![crate::error::Violation::new(
            pointer, reason,
        )]))
    };
    match selection {
        Some(ModesSelection::Lowest(c)) if c.count == 0 || c.count > n => refuse(
            "/modes/count",
            format!(
                "must lie in 1 … {n} (the number of coordinates), got {}",
                c.count
            ),
        ),
        Some(ModesSelection::All(_)) if n > analysis::ALL_MODES_MAX_DOFS => refuse(
            "/modes",
            format!(
                "\"all\" modes are computed densely, up to {} DOFs; this system has {n}: \
                 ask for {{\"count\": k}}",
                analysis::ALL_MODES_MAX_DOFS
            ),
        ),
        _ => Ok(()),
    }
}

/// Dense rows for a small system, non-zeros beyond: M, F, K.
fn matrix_views(sys: &crate::system::LinearSystem) -> [Matrix; 3] {
    if sys.dofs() <= DENSE_MATRICES_MAX_DOFS && sys.has_dense() {
        [
            Matrix::dense(&sys.m),
            Matrix::dense(&sys.f),
            Matrix::dense(&sys.k),
        ]
    } else {
        let s = sys.to_sparse();
        [
            Matrix::from_sparse(&s.m),
            Matrix::from_sparse(&s.f),
            Matrix::from_sparse(&s.k),
        ]
    }
}

/// Stream errors of the numerics as `error` events.
fn solve_error_event(e: &SolveError) -> ErrorEvent {
    let (kind, t) = match e {
        SolveError::Integrator { t, .. } => ("integrator", Some(*t)),
        SolveError::StepLimit { t, .. } => ("step-limit", Some(*t)),
        SolveError::NonFinite { t } => ("non-finite", Some(*t)),
        SolveError::Stopped => ("stopped", None),
        SolveError::Setup(_) => ("setup", None),
    };
    ErrorEvent {
        kind: kind.to_string(),
        detail: e.to_string(),
        t,
    }
}

/// A sink receives each event in order; `Break` means the consumer has gone away.
pub type Sink<'a> = dyn FnMut(Event) -> ControlFlow<()> + 'a;

/// Receives a run's samples a batch at a time, in order, in place of their `sample` events
/// ([`Prepared::run_batched`]); `Break` means the consumer has gone away.
pub type SampleSink<'a> = dyn FnMut(&SampleBatch) -> ControlFlow<()> + 'a;

/// Where a run's samples go.
enum SampleOutput<'s, 'a> {
    /// As `sample` events, into the event sink.
    Events,
    /// As batches, into their own sink.
    Batches(&'s mut SampleSink<'a>),
}

/// Samples are computed stage by stage a batch at a time (each stage's clock is read once a
/// batch, not once a sample): at most this many,
const SAMPLE_BATCH: usize = 64;

/// within about this many bytes of buffers (32 n per sample: 1 at 20 000 DOF),
const SAMPLE_BATCH_BYTES: usize = 1 << 20;

/// and handed on at the latest this long after the first of them arrived, so that a slow
/// direct integration still streams its samples as they come.
const SAMPLE_BATCH_MAX_WAIT_S: f64 = 0.01;

/// Consecutive samples of a run, computed stage by stage before they are handed on: what
/// their `sample` events carry, in columns. [`SampleBatch::sample`] views one of them.
pub struct SampleBatch {
    n: usize,
    capacity: usize,
    t: Vec<f64>,
    /// The exact state [q, q̇], 2n per sample (`capacity` samples' room).
    state: Vec<f64>,
    /// The classical solution's q, n per sample (`capacity` samples' room).
    classical: Vec<f64>,
    /// The direct solution's q, n per sample (empty without a direct method).
    direct: Vec<f64>,
    has_direct: bool,
    /// Track reactions (near, far) of the exact solution.
    tracks: Vec<Option<(f64, f64)>>,
    /// The nonlinear model's samples (empty when the run has none).
    nonlinear: Vec<Option<NonlinearSample>>,
}

impl SampleBatch {
    /// Samples a batch of `n` DOFs holds at most.
    fn capacity_for(n: usize) -> usize {
        (SAMPLE_BATCH_BYTES / (32 * n.max(1))).clamp(1, SAMPLE_BATCH)
    }

    fn new(n: usize, has_direct: bool) -> Self {
        let capacity = Self::capacity_for(n);
        SampleBatch {
            n,
            capacity,
            t: Vec::with_capacity(capacity),
            state: vec![0.0; 2 * n * capacity],
            classical: vec![0.0; n * capacity],
            direct: Vec::with_capacity(if has_direct { n * capacity } else { 0 }),
            has_direct,
            tracks: Vec::with_capacity(capacity),
            nonlinear: Vec::new(),
        }
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Sample `i` of the batch, as its `sample` event has it.
    ///
    /// # Panics
    /// When `i` is not below [`SampleBatch::len`].
    pub fn sample(&self, i: usize) -> SampleView<'_> {
        let n = self.n;
        let tracks = self.tracks.get(i).copied().flatten();
        SampleView {
            t: self.t[i],
            exact: &self.state[2 * n * i..2 * n * i + n],
            direct: self.has_direct.then(|| &self.direct[n * i..n * (i + 1)]),
            far_track_n: tracks.map(|(_, far)| far),
            near_track_n: tracks.map(|(near, _)| near),
            nonlinear: self.nonlinear.get(i).and_then(Option::as_ref),
        }
    }

    fn push(&mut self, t: f64, direct: Option<&[f64]>) {
        self.t.push(t);
        if let (true, Some(q)) = (self.has_direct, direct) {
            self.direct.extend_from_slice(q);
        }
    }

    /// Keep the first `len` samples.
    fn truncate(&mut self, len: usize) {
        self.t.truncate(len);
        self.direct.truncate(self.n * len);
        self.tracks.truncate(len);
        self.nonlinear.truncate(len);
    }
}

impl Prepared {
    pub fn coordinates(&self) -> &[String] {
        &self.assembled.system.coordinates
    }

    /// Number of samples the run will emit.
    pub fn samples(&self) -> usize {
        self.request.sampling.count()
    }

    fn initial_used(&self) -> InitialConditions {
        let n = self.coordinates().len();
        let mut ic = InitialConditions::default();
        for (i, name) in self.coordinates().iter().enumerate() {
            if self.y0[i] != 0.0 {
                ic.displacement.insert(name.clone(), self.y0[i]);
            }
            if self.y0[n + i] != 0.0 {
                ic.velocity.insert(name.clone(), self.y0[n + i]);
            }
        }
        ic
    }

    /// `sha256:` of the request as parsed and re-serialized (defaults included). Computed
    /// when the `run` event is written, beside the direct integration, not before it starts.
    pub fn request_hash(&self) -> String {
        let canonical = serde_json::to_vec(&self.request).unwrap_or_default();
        format!("sha256:{:x}", Sha256::digest(&canonical))
    }

    fn run_event(&self) -> RunEvent {
        let r = &self.request;
        RunEvent {
            version: env!("CARGO_PKG_VERSION").to_string(),
            schema_version: r
                .schema_version
                .clone()
                .unwrap_or_else(|| crate::SCHEMA_VERSION.to_string()),
            request_hash: self.request_hash(),
            model_kind: match r.model {
                Model::Excavator(_) => "excavator",
                Model::Matrices(_) => "matrices",
            }
            .to_string(),
            coordinates: self.coordinates().to_vec(),
            sampling: r.sampling.clone(),
            samples: self.samples(),
            direct: r.direct.clone(),
            max_steps: self.limits.max_steps,
            damping_threshold: r.damping_threshold,
            initial: self.initial_used(),
            nonlinear: r.nonlinear.clone(),
        }
    }

    fn system_event(&self) -> SystemEvent {
        let sys = &self.assembled.system;
        let x = self.assembled.excavator.as_ref();
        let units = sys
            .coordinates
            .iter()
            .map(|c| match (x.is_some(), c.as_str()) {
                (true, "theta0" | "x1") => "m",
                (true, _) => "rad",
                (false, _) => "-",
            })
            .map(String::from)
            .collect();
        let [m, f, k] = matrix_views(sys);
        SystemEvent {
            coordinates: sys.coordinates.clone(),
            units,
            m,
            f,
            k,
            blocks: sys
                .blocks()
                .into_iter()
                .map(|b| b.into_iter().map(|i| sys.coordinates[i].clone()).collect())
                .collect(),
            total_mass_kg: x.map(|x| x.total_mass_kg),
            derived: x.map(|x| x.derived.clone()).unwrap_or_default(),
            oil: x.map(|x| x.oil.clone()),
            notes: x.map(|x| x.notes.clone()).unwrap_or_default(),
        }
    }

    fn modes_event(
        &self,
        normal: &NormalModes,
        complex: &ComplexModes,
        exact: &ExactSolution,
    ) -> ModesEvent {
        let names = self.coordinates();
        ModesEvent {
            normal: normal
                .modes
                .iter()
                .enumerate()
                .map(|(j, m)| {
                    let mut mode = m.clone();
                    if j >= MODE_SHAPES_REPORTED {
                        mode.shape = Vec::new();
                    }
                    NormalModeView {
                        shape_by_coordinate: if names.len() <= SHAPES_BY_NAME_MAX_DOFS {
                            names
                                .iter()
                                .cloned()
                                .zip(mode.shape.iter().copied())
                                .collect()
                        } else {
                            std::collections::BTreeMap::new()
                        },
                        dominant: names[m.dominant_coordinate].clone(),
                        mode,
                    }
                })
                .collect(),
            nonproportionality: normal.nonproportionality,
            k_indefinite: normal.k_indefinite,
            complex: complex
                .modes
                .iter()
                .map(|m| ComplexModeView {
                    dominant: names[m.dominant_coordinate].clone(),
                    mode: m.clone(),
                })
                .collect(),
            condition_number: complex.condition_number,
            exact_method: exact.method(),
            stable: is_stable(complex),
            partial: normal.partial.clone(),
            truncation: exact.truncation().cloned(),
        }
    }

    fn static_event(&self) -> StaticEvent {
        match &self.assembled.excavator {
            Some(x) => StaticEvent {
                reactions: Some(x.statics.clone()),
                ground: Some(x.ground.clone()),
                chambers: x.chambers.clone(),
                geometry: Some(x.geometry.clone()),
            },
            None => StaticEvent {
                reactions: None,
                ground: None,
                chambers: Vec::new(),
                geometry: None,
            },
        }
    }

    /// The analysis stages shared by `run` and `modes`, timed into `timings`; on a thread
    /// of its own above [`DETACHED_ANALYSIS_ABOVE_DOFS`], abandoned when the run is to stop.
    fn analyse(&self, timings: &mut Timings, stage: &Stage<'_, '_>) -> Result<Analysis, Ended> {
        let sys = &self.assembled.system;
        let n = sys.dofs();
        if let analysis::ModesPlan::Lowest(count) = analysis::modes_plan(self.request.modes, n) {
            return self.analyse_partial(count, timings, stage);
        }
        let (analysis, [normal_s, complex_s, exact_s]) = if n <= DETACHED_ANALYSIS_ABOVE_DOFS {
            analysis_job(sys, &self.y0).map_err(Ended::Failed)?
        } else {
            self.analyse_detached(stage)?
        };
        timings.normal_modes_s = normal_s;
        timings.complex_modes_s = complex_s;
        timings.exact_setup_s = exact_s;
        if !stage.tick(1.0) {
            return Err(Ended::Halted(stage.halted()));
        }
        Ok(analysis)
    }

    /// The partial path: the lowest `count` modes by Lanczos (the control checked and
    /// progress reported inside its loop), the complex modes of the system projected onto
    /// them, the truncated modal solution. O(nnz + k n) memory.
    fn analyse_partial(
        &self,
        count: usize,
        timings: &mut Timings,
        stage: &Stage<'_, '_>,
    ) -> Result<Analysis, Ended> {
        let sys = &self.assembled.system;
        let failed = |e: analysis::AnalysisError| match e {
            analysis::AnalysisError::Stopped => Ended::Halted(stage.halted()),
            e => Ended::Failed(ErrorEvent {
                kind: "analysis".into(),
                detail: e.to_string(),
                t: None,
            }),
        };
        let sparse = sys.to_sparse();
        let clock = Instant::now();
        let mut normal = analysis::lowest_normal_modes(&sparse, count, &|f| stage.tick(0.9 * f))
            .map_err(failed)?;
        timings.normal_modes_s = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let reduced = analysis::projected_system(&normal);
        let complex =
            analysis::projected_complex_modes(&sparse, &mut normal, &reduced).map_err(failed)?;
        timings.complex_modes_s = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let exact = ExactSolution::truncated(
            &sparse,
            &normal,
            &reduced,
            &complex,
            &self.y0,
            MAX_EIGENVECTOR_CONDITION,
        )
        .map_err(|e| Ended::Failed(solve_error_event(&e)))?;
        timings.exact_setup_s = clock.elapsed().as_secs_f64();
        if !stage.tick(1.0) {
            return Err(Ended::Halted(stage.halted()));
        }
        Ok((normal, complex, exact))
    }

    /// [`analysis_job`] on its own thread, the control checked every [`ANALYSIS_POLL`];
    /// `progress` carries the elapsed time over the estimate (the decomposition cannot
    /// report its own).
    fn analyse_detached(&self, stage: &Stage<'_, '_>) -> Result<Analysed, Ended> {
        let sys = self.assembled.system.clone();
        let y0 = self.y0.clone();
        let expected_s = crate::budget::dense_analysis_seconds(sys.dofs()).max(0.1);
        let (tx, rx) = mpsc::sync_channel(1);
        let state = Arc::new(AtomicU8::new(JOB_RUNNING));
        let job_state = Arc::clone(&state);
        let spawned = std::thread::Builder::new()
            .name("analysis".into())
            .spawn(move || {
                let result = catch_unwind(AssertUnwindSafe(|| analysis_job(&sys, &y0)));
                drop(sys);
                // Sent, or dropped here when the run has gone.
                let _ = tx.send(result);
                if job_state.swap(JOB_DONE, Ordering::AcqRel) == JOB_ABANDONED {
                    ABANDONED.fetch_sub(1, Ordering::AcqRel);
                }
            });
        if spawned.is_err() {
            // No thread to be had: in line, not abandonable.
            return analysis_job(&self.assembled.system, &self.y0).map_err(Ended::Failed);
        }
        loop {
            match rx.recv_timeout(ANALYSIS_POLL) {
                Ok(Ok(result)) => return result.map_err(Ended::Failed),
                Ok(Err(panic)) => resume_unwind(panic),
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    let x = stage.started.elapsed().as_secs_f64() / expected_s;
                    // Linear in the elapsed time up to 0.9 of the estimate, then towards 1
                    // without reaching it (a loaded machine takes longer than estimated).
                    let fraction = if x < 0.9 {
                        x
                    } else {
                        1.0 - 0.1 * (-(x - 0.9) / 0.1).exp()
                    };
                    if !stage.tick(fraction.min(0.999)) {
                        ABANDONED.fetch_add(1, Ordering::AcqRel);
                        if state.swap(JOB_ABANDONED, Ordering::AcqRel) != JOB_RUNNING {
                            ABANDONED.fetch_sub(1, Ordering::AcqRel);
                        }
                        return Err(Ended::Halted(stage.halted()));
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(Ended::Failed(ErrorEvent {
                        kind: "analysis".into(),
                        detail: "the analysis ended without a result".into(),
                        t: None,
                    }))
                }
            }
        }
    }

    /// The header events `run`, `system`, `modes`, `static`, and the analysis behind them;
    /// `Err` carries the outcome when the stream ended there.
    fn header(
        &self,
        control: &Control,
        sink: &mut Sink<'_>,
        timings: &mut Timings,
    ) -> Result<Analysis, Outcome> {
        // Building and writing out a header event counts as output (at 2000 DOF the
        // `modes` event alone is a few megabytes of JSON).
        fn send(
            sink: &mut Sink<'_>,
            timings: &mut Timings,
            build: impl FnOnce() -> Event,
        ) -> Result<(), Outcome> {
            let clock = Instant::now();
            let sent = sink(build());
            timings.output_s += clock.elapsed().as_secs_f64();
            if sent.is_break() {
                Err(Outcome::Cancelled)
            } else {
                Ok(())
            }
        }
        send(sink, timings, || Event::Run(self.run_event()))?;
        send(sink, timings, || Event::System(self.system_event()))?;
        let analysed = {
            let stage = Stage::new("modes", control, sink);
            self.analyse(timings, &stage)
        };
        let (normal, complex, exact) = match analysed {
            Ok(a) => a,
            Err(Ended::Failed(e)) => return Err(fail(sink, e)),
            Err(Ended::Halted(Halt::Cancelled)) => return Err(Outcome::Cancelled),
            Err(Ended::Halted(Halt::WallTime)) => {
                return Err(fail(
                    sink,
                    wall_time_event(self.limits.max_wall_time_s, None),
                ))
            }
        };
        send(sink, timings, || {
            Event::Modes(self.modes_event(&normal, &complex, &exact))
        })?;
        send(sink, timings, || Event::Static(self.static_event()))?;
        Ok((normal, complex, exact))
    }

    /// `run`, `system`, `modes`, `static`: no time integration.
    pub fn modes(&self, control: &Control, sink: &mut Sink<'_>) -> Outcome {
        match self.header(control, sink, &mut Timings::default()) {
            Ok(_) => Outcome::Completed { verdict: None },
            Err(outcome) => outcome,
        }
    }

    /// The whole run: the header events, every sample as soon as it exists, the summary.
    pub fn run(&self, control: &Control, sink: &mut Sink<'_>) -> Outcome {
        self.run_to(control, sink, SampleOutput::Events)
    }

    /// The same run, its samples handed to `samples` a batch at a time instead of as
    /// `sample` events (for a consumer that keeps them as arrays: no event object per
    /// sample). Every other event goes to `sink`, in the same place relative to the samples.
    pub fn run_batched(
        &self,
        control: &Control,
        sink: &mut Sink<'_>,
        samples: &mut SampleSink<'_>,
    ) -> Outcome {
        self.run_to(control, sink, SampleOutput::Batches(samples))
    }

    fn run_to(&self, control: &Control, sink: &mut Sink<'_>, out: SampleOutput<'_, '_>) -> Outcome {
        let started = Instant::now();
        let mut timings = Timings {
            assembly_s: self.assembly_s,
            ..Timings::default()
        };
        let req = &self.request;
        std::thread::scope(|scope| {
            // The direct integration needs only the system and y0: it runs on a thread of its
            // own (`direct_feed`), beside the analysis, except after the dense analysis that
            // runs detached (above 64 DOF, every mode): a run stopped during that one is
            // released at once (`analyse_detached`), and is not to wait for the integration's
            // step in progress, a dense factorization of seconds at 2000 DOF.
            let start_direct = || {
                if req.direct.method == DirectMethod::None {
                    return Direct::None;
                }
                direct_feed::start(
                    scope,
                    &self.assembled.system,
                    &self.y0,
                    &req.direct,
                    &req.sampling,
                    self.limits.max_steps,
                )
                .map_or(Direct::Inline, Direct::Feed)
            };
            let n = self.assembled.system.dofs();
            let early = n <= DETACHED_ANALYSIS_ABOVE_DOFS
                || matches!(
                    analysis::modes_plan(req.modes, n),
                    analysis::ModesPlan::Lowest(_)
                );
            let early_direct = early.then(start_direct);
            let analysis = match self.header(control, sink, &mut timings) {
                Ok(v) => v,
                Err(outcome) => return outcome,
            };
            let direct = early_direct.unwrap_or_else(start_direct);
            self.run_nonlinear_beside(control, sink, out, started, timings, analysis, direct)
        })
    }

    /// The sample loop, with the nonlinear model's two integrations when the request has
    /// one.
    #[allow(clippy::too_many_arguments)]
    fn run_nonlinear_beside(
        &self,
        control: &Control,
        sink: &mut Sink<'_>,
        out: SampleOutput<'_, '_>,
        started: Instant,
        timings: Timings,
        analysis: Analysis,
        direct: Direct<'_>,
    ) -> Outcome {
        let (Some(model), Some(settings)) = (&self.nonlinear, &self.request.nonlinear) else {
            return self.stream(control, sink, out, started, timings, analysis, direct, None);
        };
        // The nonlinear model runs twice, at the request's tolerances and 100 × tighter (its
        // cross-check), in step with the linear solutions.
        let y0 = self.nonlinear_initial_state(model);
        let tol = Tolerances {
            rtol: settings.rtol,
            atol: settings.atol,
        };
        let t_end = self.request.sampling.time(self.samples() - 1);
        let max_steps = self.limits.max_steps;
        let setup = NonlinearSetup {
            coordinates: self.coordinates().to_vec(),
            chambers: model
                .chambers
                .iter()
                .map(|c| (c.name.clone(), c.rest_pressure_pa, c.relief_pa))
                .collect(),
            cylinders: model.cylinders.iter().map(|c| c.name.clone()).collect(),
            weight_n: model.weight_n(),
            far_stiffness_n_per_m: model.shoes[1].stiffness_n_per_m(),
            rest_is_equilibrium: model.rest_is_equilibrium,
        };
        let result = nl_solver::with_stepper(model, &y0, tol, t_end, max_steps, |main| {
            nl_solver::with_stepper(model, &y0, tol.tighter(), t_end, max_steps, |tight| {
                let run = NonlinearRun {
                    model,
                    rtol: tol.rtol,
                    main,
                    tight,
                    acc: NonlinearIndicators::new(setup),
                    elapsed_s: 0.0,
                };
                self.stream(
                    control,
                    sink,
                    out,
                    started,
                    timings,
                    analysis,
                    direct,
                    Some(run),
                )
            })
        });
        match result {
            Ok(Ok(outcome)) => outcome,
            Ok(Err(e)) | Err(e) => fail(sink, solve_error_event(&e)),
        }
    }

    /// y0 of the nonlinear model from the request's initial conditions (by coordinate
    /// name; θ2 stays with the linear slew block).
    pub fn nonlinear_initial_state(&self, model: &NonlinearModel) -> Vec<f64> {
        let n = self.coordinates().len();
        let (mut q0, mut v0) = ([0.0; NQ], [0.0; NQ]);
        for (k, name) in PLANAR.iter().enumerate() {
            if let Some(i) = self.coordinates().iter().position(|c| c == name) {
                q0[k] = self.y0[i];
                v0[k] = self.y0[n + i];
            }
        }
        model.initial_state(&q0, &v0)
    }

    /// The sample loop and the summary, with the nonlinear model beside the linear one when
    /// `nonlinear` is given.
    #[allow(clippy::too_many_arguments)]
    fn stream(
        &self,
        control: &Control,
        sink: &mut Sink<'_>,
        mut out: SampleOutput<'_, '_>,
        started: Instant,
        mut timings: Timings,
        (normal, complex, mut exact): Analysis,
        direct: Direct<'_>,
        mut nonlinear: Option<NonlinearRun<'_>>,
    ) -> Outcome {
        let sys = &self.assembled.system;
        let n = sys.dofs();
        let req = &self.request;
        let mut classical = ClassicalModal::new(sys, &normal, &self.y0);
        let machine = self
            .assembled
            .excavator
            .as_ref()
            .map(|x| MachineIndicators {
                statics: x.statics.clone(),
                ground: x.ground.clone(),
                chambers: x.chambers.clone(),
                base_pressure_pa: req.nonlinear.clone().unwrap_or_default().base_pressure_pa,
            });
        let method = req.direct.method;
        let has_direct = method != DirectMethod::None;
        let mut indicators = Indicators::new(
            sys.coordinates.clone(),
            req.damping_threshold,
            has_direct,
            machine,
        );
        let mut batch = SampleBatch::new(n, has_direct);
        let mut stop: Option<ErrorEvent> = None;
        let mut cancelled = false;
        let mut sample_timings = Timings::default();
        let loop_clock = Instant::now();
        let mut last_progress = loop_clock;
        let mut batch_started = loop_clock;
        let samples = self.samples();
        let mut done = 0usize;

        // A sample arrives (`Some`: its index, time and direct state) or the samples end
        // (`None`). Arrivals are buffered; a due batch goes through the stages one after the
        // other (exact, classical, indicators, nonlinear, output), each timed once. `Break`
        // once the run is to stop.
        let mut on_sample = |arrival: Option<(usize, f64, Option<&[f64]>)>| -> ControlFlow<()> {
            if cancelled || stop.is_some() {
                return ControlFlow::Break(());
            }
            let mut wall_time_at = None;
            if let Some((k, t, direct_y)) = arrival {
                let now = Instant::now();
                match control.halt_at(now) {
                    None => {
                        if batch.is_empty() {
                            batch_started = now;
                        }
                        batch.push(t, direct_y.map(|y| &y[..n]));
                        let due = batch.len() >= batch.capacity
                            || k + 1 >= samples
                            || (now - batch_started).as_secs_f64() >= SAMPLE_BATCH_MAX_WAIT_S;
                        if !due {
                            return ControlFlow::Continue(());
                        }
                    }
                    Some(Halt::Cancelled) => {
                        cancelled = true;
                        return ControlFlow::Break(());
                    }
                    // The samples before t are still written, then the error.
                    Some(Halt::WallTime) => wall_time_at = Some(t),
                }
            }
            if !batch.is_empty() {
                let clock = Instant::now();
                if (clock - last_progress).as_secs_f64() >= PROGRESS_INTERVAL_S {
                    last_progress = clock;
                    let ev = Event::Progress(ProgressEvent {
                        stage: "solution".into(),
                        fraction: done as f64 / samples as f64,
                        elapsed_s: (clock - loop_clock).as_secs_f64(),
                    });
                    if sink(ev).is_break() {
                        cancelled = true;
                        return ControlFlow::Break(());
                    }
                }
                let nn = 2 * n;
                for i in 0..batch.len() {
                    let t = batch.t[i];
                    let state = &mut batch.state[nn * i..nn * (i + 1)];
                    exact.state_at(t, state);
                    if state.iter().any(|v| !v.is_finite()) {
                        stop = Some(solve_error_event(&SolveError::NonFinite { t }));
                        batch.truncate(i);
                        break;
                    }
                }
                let after_exact = Instant::now();
                sample_timings.exact_sampling_s += (after_exact - clock).as_secs_f64();
                for (i, &t) in batch.t.iter().enumerate() {
                    classical.displacement_on_grid(t, &mut batch.classical[n * i..n * (i + 1)]);
                }
                let after_classical = Instant::now();
                sample_timings.classical_s += (after_classical - after_exact).as_secs_f64();
                batch.tracks.clear();
                for (i, &t) in batch.t.iter().enumerate() {
                    let direct_q = has_direct.then(|| &batch.direct[n * i..n * (i + 1)]);
                    batch.tracks.push(indicators.push(
                        t,
                        &batch.state[nn * i..nn * (i + 1)],
                        direct_q,
                        &batch.classical[n * i..n * (i + 1)],
                    ));
                }
                let after_indicators = Instant::now();
                sample_timings.indicators_s += (after_indicators - after_classical).as_secs_f64();
                batch.nonlinear.clear();
                if let Some(run) = nonlinear.as_mut() {
                    for i in 0..batch.len() {
                        let t = batch.t[i];
                        match run.sample(t, &batch.state[nn * i..nn * i + n], &sys.coordinates) {
                            Ok(s) => batch.nonlinear.push(s),
                            Err(e) => {
                                stop = Some(solve_error_event(&e));
                                batch.truncate(i);
                                break;
                            }
                        }
                    }
                }
                let after_nonlinear = Instant::now();
                sample_timings.nonlinear_s += (after_nonlinear - after_indicators).as_secs_f64();
                let sent = match &mut out {
                    SampleOutput::Events => (0..batch.len())
                        .try_for_each(|i| sink(Event::Sample(batch.sample(i).to_event()))),
                    SampleOutput::Batches(to) => {
                        if batch.is_empty() {
                            ControlFlow::Continue(())
                        } else {
                            to(&batch)
                        }
                    }
                };
                sample_timings.output_s += after_nonlinear.elapsed().as_secs_f64();
                done += batch.len();
                batch.truncate(0);
                if sent.is_break() {
                    cancelled = true;
                    return ControlFlow::Break(());
                }
            }
            if let Some(t) = wall_time_at {
                stop = Some(wall_time_event(self.limits.max_wall_time_s, Some(t)));
            }
            if stop.is_some() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        };

        // The direct samples drive the loop (from the integration's own thread, or in line
        // when it has none); without a direct method, the sample grid does.
        let mut direct_busy_s = None;
        let direct_result = match direct {
            Direct::Feed(feed) => {
                // `drain` hands over what is buffered after every chunk, the last included.
                let (result, busy_s, waited_s) = feed.drain(&mut on_sample);
                direct_busy_s = Some(busy_s);
                timings.direct_waited_s = waited_s;
                Some(result)
            }
            Direct::Inline => {
                let result = direct::integrate(
                    sys,
                    &self.y0,
                    &req.direct,
                    &req.sampling,
                    self.limits.max_steps,
                    &mut |k, t, y| on_sample(Some((k, t, Some(y)))),
                );
                // What an integration that ended early left buffered comes before its error.
                let _ = on_sample(None);
                Some(result)
            }
            Direct::None => {
                for k in 0..samples {
                    if on_sample(Some((k, req.sampling.time(k), None))).is_break() {
                        break;
                    }
                }
                let _ = on_sample(None);
                None
            }
        };
        let solver = match direct_result {
            Some(Ok(stats)) => Some(stats),
            None | Some(Err(SolveError::Stopped)) => None,
            Some(Err(e)) => {
                if stop.is_none() && !cancelled {
                    stop = Some(solve_error_event(&e));
                }
                None
            }
        };
        let loop_s = loop_clock.elapsed().as_secs_f64();
        if cancelled {
            return Outcome::Cancelled;
        }
        if let Some(e) = stop {
            return fail(sink, e);
        }
        let inside = sample_timings.exact_sampling_s
            + sample_timings.classical_s
            + sample_timings.indicators_s
            + sample_timings.output_s
            + sample_timings.nonlinear_s;
        timings.exact_sampling_s = sample_timings.exact_sampling_s;
        timings.classical_s = sample_timings.classical_s;
        timings.indicators_s = sample_timings.indicators_s;
        timings.output_s += sample_timings.output_s;
        timings.nonlinear_s = sample_timings.nonlinear_s;
        // On its own thread the integration times itself; in line, it is what the loop
        // spent beside the other stages.
        timings.direct_s = match direct_busy_s {
            Some(s) => s,
            None if has_direct => (loop_s - inside).max(0.0),
            None => 0.0,
        };

        let ind = indicators.finish();
        let stable = is_stable(&complex);
        let min_damping = complex
            .modes
            .iter()
            .map(|m| m.damping_ratio)
            .fold(f64::INFINITY, f64::min);
        let nonlinear = nonlinear.map(|run| run.finish());
        let verdict = req
            .criteria
            .as_ref()
            .map(|c| report::verdict(c, &ind, min_damping, stable, nonlinear.as_ref()));
        let passed = verdict.as_ref().map(|v| v.passed);
        let summary = SummaryEvent {
            samples: self.samples(),
            crosscheck: ind
                .crosscheck_max_rel_diff
                .map(|d| report::crosscheck(method.name(), req.direct.rtol, req.direct.atol, d)),
            coordinates: ind.coordinates,
            classical_modal: ind.classical,
            stability: ind.stability,
            pressures: ind.pressures,
            solver,
            wall_time_s: started.elapsed().as_secs_f64(),
            timings,
            verdict,
            nonlinear,
        };
        if sink(Event::Summary(Box::new(summary))).is_break() {
            return Outcome::Cancelled;
        }
        Outcome::Completed { verdict: passed }
    }
}

/// Where a run's direct samples come from.
enum Direct<'s> {
    /// The run has no direct method.
    None,
    /// Integrated on the run's own thread, sample by sample (no thread was to be had).
    Inline,
    /// Integrated on a thread of its own.
    Feed(direct_feed::Feed<'s>),
}

/// The nonlinear model's two integrations and its indicators, during one run.
struct NonlinearRun<'r> {
    model: &'r NonlinearModel,
    rtol: f64,
    main: &'r mut dyn Advance,
    tight: &'r mut dyn Advance,
    acc: NonlinearIndicators,
    elapsed_s: f64,
}

/// The nonlinear q in the order of the linear coordinates: θ2 from the linear block.
fn nonlinear_q(y: &[f64], linear_q: &[f64], coordinates: &[String]) -> Vec<f64> {
    coordinates
        .iter()
        .enumerate()
        .map(|(i, name)| match PLANAR.iter().position(|p| p == name) {
            Some(k) => y[k],
            None => linear_q[i],
        })
        .collect()
}

impl NonlinearRun<'_> {
    /// Advance both integrations to t; the sample there (None once the machine lies over).
    fn sample(
        &mut self,
        t: f64,
        linear_q: &[f64],
        coordinates: &[String],
    ) -> Result<Option<NonlinearSample>, SolveError> {
        let clock = Instant::now();
        let NonlinearRun {
            model,
            main,
            tight,
            acc,
            ..
        } = self;
        let y = main.advance_to(t, &mut |ts, ys| {
            if let Some(o) = model.observe(ys) {
                acc.on_step(ts, &o);
            }
        })?;
        let y_tight = tight.advance_to(t, &mut |_, _| {})?;
        let out = match y {
            None => None,
            Some(y) => {
                let o = model.observe(&y).ok_or_else(|| SolveError::Integrator {
                    t,
                    message: "the nonlinear state left the model (a linkage cannot close)".into(),
                })?;
                let q = nonlinear_q(&y, linear_q, coordinates);
                let tq = y_tight.map(|yt| nonlinear_q(&yt, linear_q, coordinates));
                acc.on_sample(&q, linear_q, tq.as_deref());
                Some(NonlinearSample {
                    q,
                    x1_m: o.q[0],
                    near_track_n: o.near_track_n,
                    far_track_n: o.far_track_n,
                    far_track_lift_m: o.far_lift_m(),
                    chamber_pressures_pa: o.pressures_pa.to_vec(),
                })
            }
        };
        self.elapsed_s += clock.elapsed().as_secs_f64();
        Ok(out)
    }

    fn finish(self) -> NonlinearSummary {
        let ended = self.main.ended_at();
        self.acc
            .finish(ended, self.rtol, self.main.stats(), self.tight.stats())
    }
}

fn is_stable(complex: &ComplexModes) -> bool {
    complex
        .modes
        .iter()
        .all(|m| m.kind == ModeKind::Underdamped || m.kind == ModeKind::Overdamped)
}

fn fail(sink: &mut Sink<'_>, e: ErrorEvent) -> Outcome {
    let _ = sink(Event::Error(e.clone()));
    Outcome::Failed(e)
}

/// Collect every event of a run but its `progress` events, which tell nothing once the
/// run is over (tests, studies built on runs).
pub fn collect(prepared: &Prepared, control: &Control) -> (Vec<Event>, Outcome) {
    let mut events = Vec::new();
    let outcome = prepared.run(control, &mut |e| {
        if !matches!(e, Event::Progress(_)) {
            events.push(e);
        }
        ControlFlow::Continue(())
    });
    (events, outcome)
}
