//! The one ordered event stream of a run, the same for the CLI, HTTP and tests:
//! `run`, `system`, `modes`, `static`, `sample` × N, `summary` (or `error` where a run
//! fails part-way), with `progress` events between them while a stage runs longer than
//! [`PROGRESS_INTERVAL_S`]. Each event is one JSON object with an `event` tag.

use crate::analysis::{ComplexMode, NormalMode, PartialModesInfo};
use crate::assembly::{
    Chamber, Derived, GroundSprings, OilProperties, PoseGeometry, StaticReactions,
};
use crate::model::matrices::Matrix;
use crate::model::{DirectSettings, InitialConditions, Sampling};
use crate::solutions::direct::DirectStats;
use crate::solutions::exact::{ExactMethod, Truncation};
use schemars::JsonSchema;
use serde::Serialize;
use std::collections::BTreeMap;

/// One line of the stream.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    Run(RunEvent),
    System(SystemEvent),
    Modes(ModesEvent),
    Static(StaticEvent),
    Sample(SampleEvent),
    Summary(Box<SummaryEvent>),
    Error(ErrorEvent),
    Progress(ProgressEvent),
}

impl Event {
    /// The event's tag, as it appears in the `event` field.
    pub fn name(&self) -> &'static str {
        match self {
            Event::Run(_) => "run",
            Event::System(_) => "system",
            Event::Modes(_) => "modes",
            Event::Static(_) => "static",
            Event::Sample(_) => "sample",
            Event::Summary(_) => "summary",
            Event::Error(_) => "error",
            Event::Progress(_) => "progress",
        }
    }
}

/// What is being run, with every setting resolved (defaults filled in).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct RunEvent {
    /// excavator-dyn version.
    pub version: String,
    /// Contract version (the request's, or the current one).
    pub schema_version: String,
    /// `sha256:` of the request as parsed and re-serialized (defaults included).
    pub request_hash: String,
    /// `excavator` or `matrices`.
    pub model_kind: String,
    pub coordinates: Vec<String>,
    pub sampling: Sampling,
    /// Number of `sample` events that will follow.
    pub samples: usize,
    pub direct: DirectSettings,
    /// Step limit of the direct method.
    pub max_steps: usize,
    pub damping_threshold: f64,
    /// The initial conditions actually used.
    pub initial: InitialConditions,
    /// The nonlinear model's settings, defaults filled in, when it runs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nonlinear: Option<crate::model::NonlinearSettings>,
}

/// The assembled system.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SystemEvent {
    pub coordinates: Vec<String>,
    /// Unit of each coordinate (`m` or `rad` for an excavator; `-` when unknown).
    pub units: Vec<String>,
    /// M, F and K: dense rows up to [`DENSE_MATRICES_MAX_DOFS`] coordinates, their
    /// non-zeros as triplets beyond (a 2000-DOF system would be 12 million numbers).
    #[serde(rename = "M")]
    pub m: Matrix,
    #[serde(rename = "F")]
    pub f: Matrix,
    #[serde(rename = "K")]
    pub k: Matrix,
    /// Groups of mutually coupled coordinates (block structure of M, F, K).
    pub blocks: Vec<Vec<String>>,
    /// Total mass [kg] (excavator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub total_mass_kg: Option<f64>,
    /// Derived quantities with units and sources (excavator).
    pub derived: Vec<Derived>,
    /// Oil properties used (excavator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oil: Option<OilProperties>,
    /// Remarks (e.g. statically unstable pose).
    pub notes: Vec<String>,
}

/// Systems up to this many coordinates get their matrices as dense rows in the `system` event.
pub const DENSE_MATRICES_MAX_DOFS: usize = 100;

/// The `modes` event carries the shapes of this many of the lowest normal modes; above, `shape`
/// and `shape_by_coordinate` are empty.
pub const MODE_SHAPES_REPORTED: usize = 50;

/// Systems up to this many coordinates get each reported shape also by coordinate name
/// (`shape_by_coordinate`); above, only as `shape`, in the coordinate order of the `run`
/// event (at 20 000 DOF the names would double the `modes` event, 56 MB for 50 shapes).
pub const SHAPES_BY_NAME_MAX_DOFS: usize = DENSE_MATRICES_MAX_DOFS;

/// A normal mode with its coordinate names. `shape` and `shape_by_coordinate` are given for
/// the [`MODE_SHAPES_REPORTED`] lowest modes and empty for higher ones;
/// `shape_by_coordinate` only up to [`SHAPES_BY_NAME_MAX_DOFS`] coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NormalModeView {
    #[serde(flatten)]
    pub mode: NormalMode,
    /// Shape by coordinate name (systems of up to 100 coordinates; empty above, where
    /// `shape` is in the coordinate order of the `run` event).
    pub shape_by_coordinate: BTreeMap<String, f64>,
    /// Name of the dominant coordinate.
    pub dominant: String,
}

/// A complex mode with its dominant coordinate's name.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ComplexModeView {
    #[serde(flatten)]
    pub mode: ComplexMode,
    /// Name of the dominant coordinate.
    pub dominant: String,
}

/// Modes of the system.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ModesEvent {
    /// Undamped normal modes, ascending frequency.
    pub normal: Vec<NormalModeView>,
    /// How far F is from proportional damping (0 = proportional).
    pub nonproportionality: f64,
    /// K has a negative direction: the pose is statically unstable.
    pub k_indefinite: bool,
    /// Complex modes of the state matrix: one per conjugate pair or real eigenvalue.
    pub complex: Vec<ComplexModeView>,
    /// Condition number of the complex eigenvector matrix.
    pub condition_number: f64,
    /// How the exact solution is evaluated.
    pub exact_method: ExactMethod,
    /// Every eigenvalue has Re λ < 0 (of the computed modes, on the partial path).
    pub stable: bool,
    /// The partial path (the lowest modes of a large system): how they were found and
    /// their largest residuals. Absent when every mode was computed densely.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub partial: Option<PartialModesInfo>,
    /// What the truncated modal solution leaves out of the initial state (partial path).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncation: Option<Truncation>,
}

/// Static equilibrium quantities (excavator); empty for a matrices model.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct StaticEvent {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reactions: Option<StaticReactions>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground: Option<GroundSprings>,
    pub chambers: Vec<Chamber>,
    /// The machine at rest in the X-Z plane, from the model's own kinematics (excavator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub geometry: Option<PoseGeometry>,
}

/// One output time.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SampleEvent {
    /// Time [s].
    pub t: f64,
    /// Exact modal solution q(t), coordinate order.
    pub exact: Vec<f64>,
    /// Direct implicit solution q(t), coordinate order (absent when the method is `none`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub direct: Option<Vec<f64>>,
    /// Far-track reaction [N] from the exact solution (excavator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub far_track_n: Option<f64>,
    /// Near-track reaction [N] from the exact solution (excavator).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub near_track_n: Option<f64>,
    /// The nonlinear model at this time, when the request asked for it (absent after its
    /// integration ended early: see `summary.nonlinear.integration_ended_s`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nonlinear: Option<NonlinearSample>,
}

/// A `sample` event's content where it was computed or kept (a run's sample batches, a
/// consumer's columns), borrowed; [`SampleView::to_event`] makes the event of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleView<'a> {
    pub t: f64,
    pub exact: &'a [f64],
    pub direct: Option<&'a [f64]>,
    pub far_track_n: Option<f64>,
    pub near_track_n: Option<f64>,
    pub nonlinear: Option<&'a NonlinearSample>,
}

impl SampleView<'_> {
    /// Append the `sample` event's JSON (no newline) to `out`: the bytes serde_json writes
    /// for `Event::Sample(self.to_event())`, field by field. Nearly every line of a run is a
    /// sample; through serde's derived serializer, with its per-token writes and the tag's
    /// map, formatting them was most of the run's own thread (docs/performance.md).
    pub fn write_json(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(br#"{"event":"sample","t":"#);
        write_f64(out, self.t);
        out.extend_from_slice(br#","exact":"#);
        write_f64s(out, self.exact);
        if let Some(direct) = self.direct {
            out.extend_from_slice(br#","direct":"#);
            write_f64s(out, direct);
        }
        if let Some(v) = self.far_track_n {
            out.extend_from_slice(br#","far_track_n":"#);
            write_f64(out, v);
        }
        if let Some(v) = self.near_track_n {
            out.extend_from_slice(br#","near_track_n":"#);
            write_f64(out, v);
        }
        if let Some(nonlinear) = self.nonlinear {
            out.extend_from_slice(br#","nonlinear":"#);
            // Plain data: serialization into memory cannot fail.
            let _ = serde_json::to_writer(&mut *out, nonlinear);
        }
        out.push(b'}');
    }

    pub fn to_event(&self) -> SampleEvent {
        SampleEvent {
            t: self.t,
            exact: self.exact.to_vec(),
            direct: self.direct.map(<[f64]>::to_vec),
            far_track_n: self.far_track_n,
            near_track_n: self.near_track_n,
            nonlinear: self.nonlinear.cloned(),
        }
    }
}

impl SampleEvent {
    /// The event borrowed as a view.
    pub fn view(&self) -> SampleView<'_> {
        SampleView {
            t: self.t,
            exact: &self.exact,
            direct: self.direct.as_deref(),
            far_track_n: self.far_track_n,
            near_track_n: self.near_track_n,
            nonlinear: self.nonlinear.as_ref(),
        }
    }
}

impl Event {
    /// Append the event's JSON (no newline) to `out`: what serde_json writes for it, a
    /// `sample` by [`SampleView::write_json`].
    pub fn write_json(&self, out: &mut Vec<u8>) {
        match self {
            Event::Sample(s) => s.view().write_json(out),
            // Plain data: serialization into memory cannot fail.
            _ => {
                let _ = serde_json::to_writer(&mut *out, self);
            }
        }
    }
}

/// A number as serde_json writes it: the shortest representation that round-trips, and
/// `null` for NaN and the infinities.
pub fn write_f64(out: &mut Vec<u8>, v: f64) {
    use serde_json::ser::Formatter;
    if v.is_finite() {
        let _ = serde_json::ser::CompactFormatter.write_f64(out, v);
    } else {
        out.extend_from_slice(b"null");
    }
}

fn write_f64s(out: &mut Vec<u8>, values: &[f64]) {
    out.push(b'[');
    for (i, &v) in values.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        write_f64(out, v);
    }
    out.push(b']');
}

/// The nonlinear model at one output time (docs/model.md §10).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NonlinearSample {
    /// q in the coordinate order of `exact`, deviations from rest, same units (θ2 is the
    /// linear slew block's: slew is not part of the nonlinear model).
    pub q: Vec<f64>,
    /// Horizontal displacement of the L1 mass centre [m].
    pub x1_m: f64,
    /// Vertical reaction of the near track [N] (≥ 0).
    pub near_track_n: f64,
    /// Vertical reaction of the far track [N] (≥ 0: soil does not pull).
    pub far_track_n: f64,
    /// Height of the far shoe's lowest point above the ground [m] (0 in contact).
    pub far_track_lift_m: f64,
    /// Chamber pressures [Pa, gauge], in the order of `static.chambers`.
    pub chamber_pressures_pa: Vec<f64>,
}

/// One interval with the far track off the ground.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LiftOffInterval {
    /// When the far track's reaction reached zero [s].
    pub start_s: f64,
    /// When it touched down again [s]; null while still in the air at the end.
    pub end_s: Option<f64>,
    /// Highest lift of its lowest point in the interval [m].
    pub max_lift_m: f64,
}

/// One chamber of the nonlinear model over the run.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NonlinearChamberSummary {
    pub name: String,
    /// Pressure at rest (base pressure included) [Pa].
    pub static_pa: f64,
    /// Relief setting [Pa]; null with relief switched off.
    pub relief_pa: Option<f64>,
    pub min_pa: f64,
    pub max_pa: f64,
    /// Time spent on the cavitation floor [s].
    pub cavitation_s: f64,
    /// Oil discharged through the relief valve [m³].
    pub relief_volume_m3: f64,
}

/// One cylinder's end stops over the run.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct EndStopSummary {
    pub name: String,
    /// Time in contact with either end stop [s].
    pub contact_s: f64,
    /// Largest stop force, all cylinders of the group [N].
    pub max_force_n: f64,
}

/// The nonlinear solution against the linear one, or against itself at tighter tolerance.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NonlinearDifference {
    /// Worst over the coordinates of max |a − b| / max |b| (b the reference).
    pub max_rel_diff: f64,
    /// The same per coordinate.
    pub coordinates: BTreeMap<String, f64>,
    pub note: String,
}

/// What the nonlinear model says of the run (docs/model.md §10).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct NonlinearSummary {
    /// The far track's reaction reached zero.
    pub lift_off: bool,
    /// Intervals with the far track off the ground (at most 1000 listed).
    pub lift_off_intervals: Vec<LiftOffInterval>,
    /// Highest lift of the far track [m].
    pub max_lift_m: f64,
    /// Largest |θ1| [rad].
    pub max_tilt_rad: f64,
    /// The combined mass centre passed the tipping line with the far track in the air.
    pub tipped: bool,
    /// When it did [s]; null if it did not.
    pub tipping_time_s: Option<f64>,
    /// Minimum over the run of W (R − z) − T: the energy still missing to tip [J]
    /// (negative: the machine had enough to tip).
    pub energy_margin_to_tipping_j: f64,
    pub far_track_min_n: f64,
    pub near_track_max_n: f64,
    pub chambers: Vec<NonlinearChamberSummary>,
    pub end_stops: Vec<EndStopSummary>,
    /// The nonlinear solution against the linear exact one.
    pub vs_linear: NonlinearDifference,
    /// The nonlinear solution against the same integration at 100 × tighter tolerances.
    pub crosscheck: NonlinearDifference,
    /// The rest state is a static equilibrium (false: the far track carries nothing at rest,
    /// the machine starts level on its near track).
    pub rest_is_equilibrium: bool,
    /// The integration stopped here, the machine lying over (null: it ran to the end).
    pub integration_ended_s: Option<f64>,
    pub solver: crate::solutions::nonlinear::NonlinearSolverStats,
    pub crosscheck_solver: crate::solutions::nonlinear::NonlinearSolverStats,
    pub notes: Vec<String>,
}

/// Indicators of one coordinate, from the exact solution.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CoordinateSummary {
    /// max |q| over the run.
    pub peak: f64,
    /// When the peak occurs [s].
    pub peak_time_s: f64,
    /// Root mean square of q over the samples.
    pub rms: f64,
    /// Dominant period from zero crossings before the damping time [s]; null when q does
    /// not oscillate.
    pub period_s: Option<f64>,
    /// Last time |q| exceeds the threshold fraction of its peak [s] (docs/model.md §7.5);
    /// null when q still exceeds it at the end of the run (`not_damped_within_run`): the
    /// damping time is then longer than the run, and unknown.
    pub damping_time_s: Option<f64>,
    /// q still exceeds the threshold fraction of its peak at the last sample: not damped
    /// within the run (a longer `t_end_s` tells how long it takes).
    pub not_damped_within_run: bool,
    /// Max |direct − exact| / max |exact| (null without a direct method).
    pub crosscheck_rel_diff: Option<f64>,
    /// Max |classical modal − exact| / max |exact|.
    pub classical_rel_diff: f64,
}

/// Direct vs exact.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Crosscheck {
    pub method: String,
    /// Worst relative difference over all coordinates.
    pub max_rel_diff: f64,
    /// What the tolerance promises: rtol/atol are local per step.
    pub note: String,
}

/// The paper's classical modal superposition (eq. 18) against the exact solution.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ClassicalSummary {
    pub max_rel_diff: f64,
}

/// Dynamic stability (excavator, docs/model.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct StabilitySummary {
    pub far_track_static_n: f64,
    pub far_track_min_n: f64,
    pub far_track_min_time_s: f64,
    pub near_track_max_n: f64,
    /// R_far,min / R_far,static: 1 untouched, 0 lift-off, < 0 outside the linear range.
    pub margin: f64,
    pub lift_off: bool,
    /// The response is linear in the initial state: scaling the disturbance by this factor
    /// brings the far-track minimum exactly to zero (R_static / (R_static − R_min); null
    /// when the far track never unloads). Below 1: the run's disturbance lifts the track.
    pub lift_off_scale: Option<f64>,
    pub static_stability_ratio: f64,
    /// The machine cannot stand at rest on unilateral ground (static stability ratio below
    /// 1, or a negative far-track reaction at rest): the linear results describe small
    /// motion about a state that is not an equilibrium and are to be read as such.
    pub statically_unstable: bool,
    /// The first sample time at which the linear (exact) solution leaves the range of its
    /// model: the far track's reaction ≤ 0 (lift-off), or a chamber's pressure, counted from
    /// the nonlinear model's rest state (unloaded chambers at the base pressure), ≤ 0
    /// (cavitation) or ≥ its relief setting (relief) [s]; null when none does.
    pub linear_valid_until_s: Option<f64>,
    /// What left the range there, e.g. `lift_off: far track`, `cavitation: boom rod`,
    /// `relief: boom head` (several joined by `; `); null when nothing did.
    pub linear_valid_reason: Option<String>,
    /// What the range check means and where to go past it (the `nonlinear` option).
    pub linear_valid_note: String,
}

/// Dynamic pressure in one chamber.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct PressureSummary {
    pub name: String,
    pub static_pa: f64,
    pub min_pa: f64,
    pub max_pa: f64,
    /// Largest |Δp| over the run [Pa].
    pub max_abs_change_pa: f64,
}

/// One acceptance criterion's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CriterionResult {
    pub name: String,
    /// The measured value (null where it does not exist, e.g. a ratio without overturning).
    pub value: Option<f64>,
    pub limit: f64,
    pub passed: bool,
}

/// Acceptance verdict.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Verdict {
    pub passed: bool,
    pub criteria: Vec<CriterionResult>,
}

/// The end of a run.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SummaryEvent {
    pub samples: usize,
    pub coordinates: BTreeMap<String, CoordinateSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crosscheck: Option<Crosscheck>,
    pub classical_modal: ClassicalSummary,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stability: Option<StabilitySummary>,
    pub pressures: Vec<PressureSummary>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solver: Option<DirectStats>,
    /// Wall-clock time of the run [s].
    pub wall_time_s: f64,
    /// Where that time went, stage by stage.
    pub timings: Timings,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verdict: Option<Verdict>,
    /// The nonlinear model's results, when the request asked for them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nonlinear: Option<NonlinearSummary>,
}

/// Wall-clock seconds per stage of one run (the profile of a request at the stage level).
/// The direct integration runs on a thread of its own, beside the analysis and the sample
/// loop: `direct_s` is its computing time (its waits for the loop not counted), so the
/// stages can add up to more than `wall_time_s`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, JsonSchema)]
pub struct Timings {
    /// Validation and assembly of M, F, K (before the stream starts).
    pub assembly_s: f64,
    /// Undamped normal modes (Cholesky reduction, symmetric eigen-decomposition, ΦᵀFΦ).
    pub normal_modes_s: f64,
    /// Complex modes of the state matrix, with the condition number of their basis.
    pub complex_modes_s: f64,
    /// Setting up the exact solution (modal coordinates V⁻¹y0, or the state matrix).
    pub exact_setup_s: f64,
    /// Evaluating the exact solution at every sample.
    pub exact_sampling_s: f64,
    /// The classical modal superposition (eq. 18) at every sample.
    pub classical_s: f64,
    /// The direct implicit integration (on its own thread, overlapping the others).
    pub direct_s: f64,
    /// Seconds the direct integration, on its own thread, stood still because the sample
    /// loop had not yet taken the samples it had sent (its channel full: a client reading
    /// slowly, or a stage of the run's own thread taking longer than the integration).
    pub direct_waited_s: f64,
    /// Indicators (peaks, RMS, periods, reactions) at every sample.
    pub indicators_s: f64,
    /// Handing events to the transport: building, serializing and writing them out.
    pub output_s: f64,
    /// The nonlinear model's two integrations and its indicators (0 without it).
    pub nonlinear_s: f64,
}

/// Progress events come at most this often [s], and only from a stage that has run this
/// long: a run that takes less has none.
pub const PROGRESS_INTERVAL_S: f64 = 0.5;

/// How far a long stage has come (at most every [`PROGRESS_INTERVAL_S`]); it tells nothing
/// about the results, and a client may ignore it. Streams only: an `application/json`
/// document and a `text/csv` table leave it out.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ProgressEvent {
    /// `modes` (the eigen-analysis and the exact solution's set-up) or `solution` (the
    /// sample loop: exact, direct and nonlinear solutions, indicators, output).
    pub stage: String,
    /// Part of the stage done, in [0, 1]: samples written of all (`solution`), iterations
    /// of an iterative eigen-solver, or, where the work cannot report its own progress (a
    /// dense eigen-decomposition), the elapsed time over the stage's estimate, held below 1.
    pub fraction: f64,
    /// Seconds since the stage began.
    pub elapsed_s: f64,
}

/// A failure after the stream started (the request itself was valid).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ErrorEvent {
    /// A stable identifier: `integrator`, `step-limit`, `non-finite`, `wall-time`,
    /// `analysis`, `shutdown`.
    pub kind: String,
    pub detail: String,
    /// Simulated time reached [s], where known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>(),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(-0.0),
            Just(5e-324),
            Just(1e21),
            Just(1e-7),
            (-1e3..1e3f64),
        ]
    }

    fn nonlinear() -> impl Strategy<Value = NonlinearSample> {
        (vec(number(), 0..4), number(), vec(number(), 0..3)).prop_map(|(q, x, p)| NonlinearSample {
            q,
            x1_m: x,
            near_track_n: x * 2.0,
            far_track_n: -x,
            far_track_lift_m: 0.0,
            chamber_pressures_pa: p,
        })
    }

    fn vec(
        s: impl Strategy<Value = f64>,
        len: std::ops::Range<usize>,
    ) -> impl Strategy<Value = Vec<f64>> {
        proptest::collection::vec(s, len)
    }

    proptest! {
        #[test]
        fn a_sample_is_written_as_serde_writes_it(
            t in number(),
            exact in vec(number(), 0..8),
            direct in proptest::option::of(vec(number(), 0..8)),
            far in proptest::option::of(number()),
            near in proptest::option::of(number()),
            nonlinear in proptest::option::of(nonlinear()),
        ) {
            let ev = Event::Sample(SampleEvent { t, exact, direct, far_track_n: far, near_track_n: near, nonlinear });
            let mut fast = Vec::new();
            ev.write_json(&mut fast);
            prop_assert_eq!(String::from_utf8(fast).unwrap(), serde_json::to_string(&ev).unwrap());
        }
    }

    #[test]
    fn other_events_are_written_by_serde() {
        let ev = Event::Progress(ProgressEvent {
            stage: "direct".into(),
            fraction: 0.5,
            elapsed_s: 1.0,
        });
        let mut out = Vec::new();
        ev.write_json(&mut out);
        assert_eq!(out, serde_json::to_vec(&ev).unwrap());
    }
}
