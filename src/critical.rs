//! The critical disturbance (docs/model.md §10): how hard may the machine be disturbed
//! before its far track lifts, and before it tips? A study over nonlinear runs: the initial
//! condition of a run request is scaled, and the scale is bisected to 1 % for each answer.
//!
//! The request is a run request with two optional fields more: `coordinate` (whose initial
//! rate the answers are quoted in; default the one coordinate with a nonzero initial rate)
//! and `max_scale` (the largest scale tried, default [`DEFAULT_MAX_SCALE`]). The nonlinear
//! settings are the request's `nonlinear` object, or the defaults.
//!
//! Events: `critical` (the settings), `probe` × N (each nonlinear run: scale, rate, lifted,
//! tipped), `critical_summary` (the linear closed form `lift_off_scale_linear`, the
//! bisected `lift_off_scale` and `tipping_scale`, and the initial rates they mean).

use crate::assembly::nonlinear::NonlinearModel;
use crate::error::{InputError, Violation};
use crate::model::{Limits, Model, NonlinearSettings, RunRequest};
use crate::pipeline::{self, Control, Outcome, Prepared};
use crate::solutions::nonlinear::{integrate_until, Tolerances};
use crate::solutions::SolveError;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::ops::ControlFlow;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// Largest scale of the initial condition tried by default.
pub const DEFAULT_MAX_SCALE: f64 = 10.0;
/// Largest `max_scale` accepted: beyond it the disturbance leaves any physical range (the
/// paper's boom rate of 2 rad/s times 100).
pub const MAX_MAX_SCALE: f64 = 100.0;
/// Relative width of the final bisection bracket.
pub const PRECISION: f64 = 0.01;

/// The fields a critical study adds to a run request.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CriticalOptions {
    /// The coordinate whose initial rate the answers are quoted in (default: the one with a
    /// nonzero initial rate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coordinate: Option<String>,
    /// Largest scale of the initial condition tried (default 10, at most 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("exclusiveMinimum" = 0), range(max = MAX_MAX_SCALE))]
    pub max_scale: Option<f64>,
}

/// A critical-study request as documented: a run request of an excavator plus
/// [`CriticalOptions`].
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[schemars(extend("additionalProperties" = false), transform = model_is_excavator)]
pub struct CriticalRequest {
    #[serde(flatten)]
    pub run: RunRequest,
    #[serde(flatten)]
    pub options: CriticalOptions,
}

fn model_is_excavator(schema: &mut schemars::Schema) {
    if let Some(model) = schema
        .get_mut("properties")
        .and_then(|p| p.get_mut("model"))
        .and_then(|m| <&mut schemars::Schema>::try_from(m).ok())
    {
        crate::model::excavator_only(model);
    }
}

/// The first event: what is being bisected.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CriticalEvent {
    pub request_hash: String,
    /// The coordinate whose rate is quoted.
    pub coordinate: String,
    /// Its initial rate at scale 1 (rad/s or m/s).
    pub base_rate: f64,
    pub max_scale: f64,
    /// Relative width to which each scale is bisected.
    pub precision: f64,
    /// Simulated span of each probe [s].
    pub t_end_s: f64,
    pub nonlinear: NonlinearSettings,
}

/// One nonlinear run of the study.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ProbeEvent {
    /// `lift_off` or `tipping`: which answer the probe brackets.
    pub search: String,
    pub scale: f64,
    /// The coordinate's initial rate at this scale.
    pub rate: f64,
    pub lifted: bool,
    pub tipped: bool,
}

/// The answers.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CriticalSummary {
    /// The linear model's closed form: R_far,static / (R_far,static − R_far,min) of the
    /// linear solution (exact: the linear response scales with the disturbance); null when
    /// the far track never unloads.
    pub lift_off_scale_linear: Option<f64>,
    /// Smallest scale at which the nonlinear far track lifts (null: not up to max_scale).
    pub lift_off_scale: Option<f64>,
    /// Smallest scale at which the nonlinear machine tips (null: not up to max_scale).
    pub tipping_scale: Option<f64>,
    pub lift_off_rate_linear: Option<f64>,
    pub lift_off_rate: Option<f64>,
    pub tipping_rate: Option<f64>,
    pub max_scale: f64,
    pub probes: usize,
    pub wall_time_s: f64,
}

/// The events of a critical study.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum CriticalStreamEvent {
    Critical(Box<CriticalEvent>),
    Probe(ProbeEvent),
    CriticalSummary(CriticalSummary),
    Error(crate::events::ErrorEvent),
}

/// A validated study.
#[derive(Debug, Clone)]
pub struct PreparedCritical {
    pub prepared: Prepared,
    pub coordinate: String,
    /// Index of the coordinate among the linear coordinates.
    pub index: usize,
    pub max_scale: f64,
    pub settings: NonlinearSettings,
}

/// Parse and validate a critical-study request.
pub fn prepare(bytes: &[u8], limits: &Limits) -> Result<PreparedCritical, InputError> {
    let mut doc: serde_json::Value = crate::model::request::parse_json(bytes)?;
    let Some(obj) = doc.as_object_mut() else {
        return Err(InputError::Schema(vec![Violation::new(
            "",
            "a critical study is a JSON object: a run request with `coordinate` and `max_scale`",
        )]));
    };
    let mut opts = serde_json::Map::new();
    for key in ["coordinate", "max_scale"] {
        if let Some(v) = obj.remove(key) {
            opts.insert(key.to_string(), v);
        }
    }
    let options: CriticalOptions = serde_json::from_value(serde_json::Value::Object(opts))
        .map_err(|e| {
            InputError::Schema(vec![Violation::new(
                if e.to_string().contains("max_scale") {
                    "/max_scale"
                } else {
                    "/coordinate"
                },
                e.to_string(),
            )])
        })?;
    let rest = serde_json::to_vec(&doc).unwrap_or_default();
    let mut request = RunRequest::parse(&rest)?;
    if !matches!(request.model, Model::Excavator(_)) {
        return Err(InputError::Invalid(vec![Violation::new(
            "/model",
            "the critical disturbance needs an excavator model (kind \"excavator\")",
        )]));
    }
    let settings = request.nonlinear.clone().unwrap_or_default();
    request.nonlinear = Some(settings.clone());
    let max_scale = options.max_scale.unwrap_or(DEFAULT_MAX_SCALE);
    if !(max_scale.is_finite() && max_scale > 0.0 && max_scale <= MAX_MAX_SCALE) {
        return Err(InputError::Invalid(vec![Violation::new(
            "/max_scale",
            format!("must lie in (0, {MAX_MAX_SCALE}], got {max_scale}"),
        )]));
    }
    let prepared = pipeline::prepare(request, limits)?;
    let names = prepared.coordinates();
    let n = names.len();
    let (coordinate, index) = match &options.coordinate {
        Some(c) => match names.iter().position(|x| x == c) {
            Some(i) => (c.clone(), i),
            None => {
                return Err(InputError::Invalid(vec![Violation::new(
                    "/coordinate",
                    format!(
                        "unknown coordinate {c:?}; the model's coordinates are {}",
                        names.join(", ")
                    ),
                )]))
            }
        },
        None => {
            let moving: Vec<usize> = (0..n).filter(|&i| prepared.y0[n + i] != 0.0).collect();
            match moving.as_slice() {
                [i] => (names[*i].clone(), *i),
                [] => {
                    return Err(InputError::Invalid(vec![Violation::new(
                        "/initial/velocity",
                        "the critical study scales the initial condition: give a nonzero initial rate",
                    )]))
                }
                _ => {
                    return Err(InputError::Invalid(vec![Violation::new(
                        "/coordinate",
                        "several coordinates have an initial rate: name the one to quote the answers in",
                    )]))
                }
            }
        }
    };
    if prepared.y0.iter().all(|v| *v == 0.0) {
        return Err(InputError::Invalid(vec![Violation::new(
            "/initial",
            "the critical study scales the initial condition: it must not be all zero",
        )]));
    }
    Ok(PreparedCritical {
        prepared,
        coordinate,
        index,
        max_scale,
        settings,
    })
}

/// What a probe found.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Found {
    lifted: bool,
    tipped: bool,
}

impl PreparedCritical {
    fn model(&self) -> &NonlinearModel {
        self.prepared
            .nonlinear
            .as_ref()
            .expect("prepare built the nonlinear model")
    }

    /// One nonlinear run at `scale`, stopped as soon as `want` is answered.
    fn probe(
        &self,
        scale: f64,
        want_tipping: bool,
        control: &Control,
    ) -> Result<Found, SolveError> {
        let model = self.model();
        let mut y0 = self.prepared.nonlinear_initial_state(model);
        let planar = crate::assembly::nonlinear::NQ;
        for v in y0.iter_mut().take(2 * planar) {
            *v *= scale;
        }
        let mut found = Found {
            lifted: false,
            tipped: false,
        };
        let mut stopped = false;
        let tol = Tolerances {
            rtol: self.settings.rtol,
            atol: self.settings.atol,
        };
        let t_end = self
            .prepared
            .request
            .sampling
            .time(self.prepared.samples() - 1);
        integrate_until(
            model,
            &y0,
            tol,
            t_end,
            self.prepared.limits.max_steps,
            &mut |_t, y| {
                if control.cancel.load(Ordering::Relaxed)
                    || control.deadline.is_some_and(|d| Instant::now() > d)
                {
                    stopped = true;
                    return true;
                }
                if let Some(o) = model.observe(y) {
                    found.lifted |= o.far_lifted();
                    found.tipped |= o.tipped();
                }
                if want_tipping {
                    found.tipped
                } else {
                    found.lifted
                }
            },
        )?;
        if stopped {
            return Err(SolveError::Stopped);
        }
        Ok(found)
    }

    /// Run the study, streaming its events.
    pub fn run(
        &self,
        control: &Control,
        sink: &mut dyn FnMut(CriticalStreamEvent) -> ControlFlow<()>,
    ) -> Outcome {
        let started = Instant::now();
        let n = self.prepared.coordinates().len();
        let base_rate = self.prepared.y0[n + self.index];
        let header = CriticalEvent {
            request_hash: self.prepared.request_hash(),
            coordinate: self.coordinate.clone(),
            base_rate,
            max_scale: self.max_scale,
            precision: PRECISION,
            t_end_s: self
                .prepared
                .request
                .sampling
                .time(self.prepared.samples() - 1),
            nonlinear: self.settings.clone(),
        };
        if sink(CriticalStreamEvent::Critical(Box::new(header))).is_break() {
            return Outcome::Cancelled;
        }
        // The linear closed form, from one linear run of the same request.
        let mut linear = self.prepared.clone();
        linear.nonlinear = None;
        linear.request.nonlinear = None;
        linear.request.criteria = None;
        linear.request.direct.method = crate::model::DirectMethod::None;
        let (events, outcome) = pipeline::collect(&linear, control);
        let lift_off_scale_linear = match outcome {
            Outcome::Completed { .. } => events.iter().find_map(|e| match e {
                crate::events::Event::Summary(s) => {
                    s.stability.as_ref().and_then(|s| s.lift_off_scale)
                }
                _ => None,
            }),
            Outcome::Cancelled => return Outcome::Cancelled,
            Outcome::Failed(e) => return self.fail(sink, e),
        };
        let mut probes = 0usize;
        let mut search =
            |what: &str, want_tipping: bool, from: f64| -> Result<Option<f64>, Outcome> {
                // Grow the bracket from `from` by doubling, then bisect to PRECISION.
                let mut lo = 0.0;
                let mut hi = from.min(self.max_scale);
                loop {
                    let f = self
                        .probe(hi, want_tipping, control)
                        .map_err(|e| self.solve_outcome(sink, e, control))?;
                    probes += 1;
                    let ev = ProbeEvent {
                        search: what.into(),
                        scale: hi,
                        rate: hi * base_rate,
                        lifted: f.lifted,
                        tipped: f.tipped,
                    };
                    if sink(CriticalStreamEvent::Probe(ev)).is_break() {
                        return Err(Outcome::Cancelled);
                    }
                    let yes = if want_tipping { f.tipped } else { f.lifted };
                    if yes {
                        break;
                    }
                    if hi >= self.max_scale {
                        return Ok(None);
                    }
                    lo = hi;
                    hi = (2.0 * hi).min(self.max_scale);
                }
                while hi - lo > PRECISION * hi {
                    let mid = 0.5 * (lo + hi);
                    let f = self
                        .probe(mid, want_tipping, control)
                        .map_err(|e| self.solve_outcome(sink, e, control))?;
                    probes += 1;
                    let ev = ProbeEvent {
                        search: what.into(),
                        scale: mid,
                        rate: mid * base_rate,
                        lifted: f.lifted,
                        tipped: f.tipped,
                    };
                    if sink(CriticalStreamEvent::Probe(ev)).is_break() {
                        return Err(Outcome::Cancelled);
                    }
                    if (want_tipping && f.tipped) || (!want_tipping && f.lifted) {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                Ok(Some(hi))
            };
        let start = lift_off_scale_linear
            .unwrap_or(1.0)
            .clamp(1e-3, self.max_scale);
        let lift = match search("lift_off", false, start) {
            Ok(v) => v,
            Err(o) => return o,
        };
        let tip = match lift {
            None => None,
            Some(l) => match search("tipping", true, 2.0 * l) {
                Ok(v) => v,
                Err(o) => return o,
            },
        };
        let summary = CriticalSummary {
            lift_off_scale_linear,
            lift_off_scale: lift,
            tipping_scale: tip,
            lift_off_rate_linear: lift_off_scale_linear.map(|s| s * base_rate),
            lift_off_rate: lift.map(|s| s * base_rate),
            tipping_rate: tip.map(|s| s * base_rate),
            max_scale: self.max_scale,
            probes,
            wall_time_s: started.elapsed().as_secs_f64(),
        };
        if sink(CriticalStreamEvent::CriticalSummary(summary)).is_break() {
            return Outcome::Cancelled;
        }
        Outcome::Completed { verdict: None }
    }

    fn fail(
        &self,
        sink: &mut dyn FnMut(CriticalStreamEvent) -> ControlFlow<()>,
        e: crate::events::ErrorEvent,
    ) -> Outcome {
        let _ = sink(CriticalStreamEvent::Error(e.clone()));
        Outcome::Failed(e)
    }

    fn solve_outcome(
        &self,
        sink: &mut dyn FnMut(CriticalStreamEvent) -> ControlFlow<()>,
        e: SolveError,
        control: &Control,
    ) -> Outcome {
        match e {
            SolveError::Stopped if control.deadline.is_none_or(|d| Instant::now() <= d) => {
                Outcome::Cancelled
            }
            SolveError::Stopped => self.fail(
                sink,
                crate::events::ErrorEvent {
                    kind: "wall-time".into(),
                    detail: format!(
                        "the study exceeded the limit max_wall_time_s = {} s",
                        self.prepared.limits.max_wall_time_s
                    ),
                    t: None,
                },
            ),
            other => self.fail(
                sink,
                crate::events::ErrorEvent {
                    kind: "integrator".into(),
                    detail: other.to_string(),
                    t: None,
                },
            ),
        }
    }
}
