//! The run request: the model plus initial conditions, sampling, the direct method, the
//! damping-time threshold and optional acceptance criteria.

use super::{bounds, Model};
use crate::error::{pointer_token, Checker, InputError, Violation};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One run: what to analyse and how.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RunRequest {
    /// Contract version the client expects; the current one (`1.0`) when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(extend("enum" = [crate::SCHEMA_VERSION, null]))]
    pub schema_version: Option<String>,
    /// The system.
    pub model: Model,
    /// Initial deviations from static equilibrium, by coordinate name. When omitted: the
    /// paper's disturbance for an excavator (theta3 rate -2 rad/s), rest for matrices.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<InitialConditions>,
    /// Span and output times.
    #[serde(default)]
    pub sampling: Sampling,
    /// The direct implicit method used as the cross-check on the exact modal solution.
    #[serde(default)]
    pub direct: DirectSettings,
    /// Damping time: the last time |q| exceeds this fraction of its peak (default 0.05).
    #[serde(default = "default_threshold")]
    #[schemars(extend("exclusiveMinimum" = 0, "exclusiveMaximum" = 1))]
    pub damping_threshold: f64,
    /// Acceptance criteria for CI jobs: the summary carries a verdict for each one given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub criteria: Option<Criteria>,
    /// Which undamped modes to compute: `"all"` (every mode, dense; up to 2000 DOF) or
    /// `{"count": k}` (the lowest k by shift-invert Lanczos on the sparse matrices; the
    /// exact solution is then the truncated modal solution on them, docs/model.md §7).
    /// Default: all modes up to 200 DOF, the lowest 50 above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub modes: Option<ModesSelection>,
    /// Integrate the nonlinear excavator model too (unilateral ground contact, rocking and
    /// tipping, chamber pressures with relief and cavitation; docs/model.md §10): `{}` for the
    /// defaults. Excavator models only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nonlinear: Option<super::NonlinearSettings>,
}

/// Which normal modes a run computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum ModesSelection {
    /// `"all"`: every mode (the dense eigen-decomposition).
    All(AllModes),
    /// The lowest `count` modes.
    Lowest(ModeCount),
}

/// The keyword `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum AllModes {
    All,
}

/// The lowest `count` modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModeCount {
    /// How many of the lowest modes, at least 1 and at most the number of coordinates.
    #[schemars(range(min = 1))]
    pub count: usize,
}

/// By the JSON type: a string is the keyword, an object the count (an untagged derive
/// would say only "did not match any variant", losing the pointer).
impl<'de> Deserialize<'de> for ModesSelection {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::value::{MapAccessDeserializer, StrDeserializer};
        use serde::de::{MapAccess, Visitor};
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ModesSelection;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"all\" or an object {\"count\": k}")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ModesSelection, E> {
                AllModes::deserialize(StrDeserializer::<E>::new(v)).map(ModesSelection::All)
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<ModesSelection, A::Error> {
                ModeCount::deserialize(MapAccessDeserializer::new(map)).map(ModesSelection::Lowest)
            }
        }
        d.deserialize_any(V)
    }
}

fn default_threshold() -> f64 {
    0.05
}

/// Initial conditions by coordinate name; coordinates not named start at zero.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct InitialConditions {
    /// q(0): metres or radians, by coordinate name.
    #[serde(default)]
    #[schemars(transform = bounds::finite)]
    pub displacement: BTreeMap<String, f64>,
    /// q̇(0): m/s or rad/s, by coordinate name.
    #[serde(default)]
    #[schemars(transform = bounds::finite)]
    pub velocity: BTreeMap<String, f64>,
}

/// Output grid: samples at t = 0, Δt, 2Δt, …, t_end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Sampling {
    /// End of the simulated span [s] (default 10).
    #[serde(default = "default_t_end")]
    #[schemars(transform = bounds::positive)]
    pub t_end_s: f64,
    /// Interval between output samples [s] (default 0.005: 2001 samples over 10 s).
    #[serde(default = "default_dt")]
    #[schemars(transform = bounds::positive)]
    pub interval_s: f64,
}

fn default_t_end() -> f64 {
    10.0
}
fn default_dt() -> f64 {
    0.005
}

impl Default for Sampling {
    fn default() -> Self {
        Sampling {
            t_end_s: default_t_end(),
            interval_s: default_dt(),
        }
    }
}

impl Sampling {
    /// Number of samples including t = 0 and t_end (t_end is rounded to the grid).
    pub fn count(&self) -> usize {
        let steps = (self.t_end_s / self.interval_s * (1.0 + 1e-12)).floor();
        steps as usize + 1
    }

    /// Time of sample k.
    pub fn time(&self, k: usize) -> f64 {
        k as f64 * self.interval_s
    }
}

/// Direct implicit methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DirectMethod {
    /// diffsol's variable-order BDF (NDF).
    #[default]
    Bdf,
    /// diffsol's TR-BDF2 (an SDIRK tableau).
    TrBdf2,
    /// diffsol's ESDIRK34.
    Esdirk34,
    /// Generalized-α (Chung-Hulbert) on the second-order form, fixed step, with ρ∞.
    GeneralizedAlpha,
    /// No direct integration: the exact modal solution only.
    None,
}

impl DirectMethod {
    pub fn name(&self) -> &'static str {
        match self {
            DirectMethod::Bdf => "bdf",
            DirectMethod::TrBdf2 => "tr-bdf2",
            DirectMethod::Esdirk34 => "esdirk34",
            DirectMethod::GeneralizedAlpha => "generalized-alpha",
            DirectMethod::None => "none",
        }
    }
}

/// How the direct cross-check integrates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DirectSettings {
    /// The method (default `bdf`).
    #[serde(default)]
    pub method: DirectMethod,
    /// Relative tolerance of the adaptive methods (default 1e-8). Local, per step.
    #[serde(default = "default_rtol")]
    #[schemars(transform = bounds::positive, range(max = 0.1))]
    pub rtol: f64,
    /// Absolute tolerance of the adaptive methods (default 1e-10).
    #[serde(default = "default_atol")]
    #[schemars(transform = bounds::positive)]
    pub atol: f64,
    /// Generalized-α spectral radius at infinite frequency, in [0, 1] (default 0.9).
    #[serde(default = "default_rho")]
    #[schemars(range(min = 0, max = 1))]
    pub rho_inf: f64,
    /// Generalized-α fixed step [s]; the sample interval divided by 10 when omitted. The
    /// sample interval must be a whole multiple of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = bounds::positive)]
    pub step_s: Option<f64>,
}

fn default_rtol() -> f64 {
    1e-8
}
fn default_atol() -> f64 {
    1e-10
}
fn default_rho() -> f64 {
    0.9
}

impl Default for DirectSettings {
    fn default() -> Self {
        DirectSettings {
            method: DirectMethod::default(),
            rtol: default_rtol(),
            atol: default_atol(),
            rho_inf: default_rho(),
            step_s: None,
        }
    }
}

/// Acceptance criteria; each one given is checked and reported in `summary.verdict`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(transform = bounds::finite)]
pub struct Criteria {
    /// Minimum dynamic stability margin R_far,min / R_far,static (excavator only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_stability_margin: Option<f64>,
    /// Minimum static stability ratio (excavator only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_static_stability_ratio: Option<f64>,
    /// Maximum damping time over all coordinates [s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_damping_time_s: Option<f64>,
    /// Maximum overall relative difference direct vs exact.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_crosscheck_rel_diff: Option<f64>,
    /// Minimum damping ratio over all complex modes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_damping_ratio: Option<f64>,
    /// Require no track lift-off (excavator only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_lift_off: Option<bool>,
    /// Require every eigenvalue to have Re λ < 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub require_stable: Option<bool>,
    /// Require that the nonlinear model does not tip (needs `nonlinear`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_tipping: Option<bool>,
    /// Highest allowed lift of the far track in the nonlinear model [m] (needs `nonlinear`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_lift_m: Option<f64>,
}

/// Enforced limits, published by `GET /v1/limits` and in the OpenAPI document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Limits {
    /// Largest request body [bytes].
    pub max_body_bytes: usize,
    /// Most output samples per run.
    pub max_samples: usize,
    /// Most degrees of freedom of a model.
    pub max_dofs: usize,
    /// Longest simulated span [s].
    pub max_t_end_s: f64,
    /// Smallest sample interval [s].
    pub min_interval_s: f64,
    /// Most integration steps of the direct method per run.
    pub max_steps: usize,
    /// Longest wall-clock time per run [s]; a run over it ends with an `error` event.
    pub max_wall_time_s: f64,
    /// Most cases in a sweep.
    pub max_sweep_cases: usize,
    /// Largest total cost of a sweep: Σ over its cases of n³ + samples·n² (n the case's
    /// degrees of freedom: the work of its eigensolution and of its sampling).
    pub max_sweep_cost: f64,
    /// Largest estimated peak memory of one run [bytes]: a run estimated above it is
    /// refused before any work (422, problem type `cost`, with the estimate).
    pub max_run_memory_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_body_bytes: 1 << 20,
            max_samples: 2_000_000,
            max_dofs: 20_000,
            max_t_end_s: 3_600.0,
            min_interval_s: 1e-6,
            max_steps: 1_000_000,
            max_wall_time_s: 120.0,
            max_sweep_cases: 1_000,
            max_sweep_cost: 5e10,
            max_run_memory_bytes: 2 << 30,
        }
    }
}

/// Turn a serde error into an input error: syntax errors keep line and column (400),
/// shape errors name the JSON pointer of the field (422).
fn shape_error(err: serde_path_to_error::Error<serde_json::Error>) -> InputError {
    let inner = err.inner();
    use serde_json::error::Category;
    let out_of_range = inner.to_string().starts_with("number out of range");
    match inner.classify() {
        // Grammatical JSON whose number does not fit an f64: a value error at its field.
        Category::Syntax if out_of_range => InputError::Schema(vec![Violation::new(
            path_to_pointer(err.path()),
            format!(
                "number out of range (beyond ±1.8e308) at line {}, column {}",
                inner.line(),
                human_column(inner.column())
            ),
        )]),
        Category::Syntax | Category::Eof | Category::Io => InputError::Malformed {
            line: inner.line(),
            column: human_column(inner.column()),
            message: strip_position(&inner.to_string()),
        },
        Category::Data => {
            let mut pointer = path_to_pointer(err.path());
            let detail = strip_position(&inner.to_string());
            // serde names a missing field at its parent: point at the field itself.
            if let Some(field) = missing_field(&detail) {
                pointer = format!("{pointer}/{}", pointer_token(field));
            }
            InputError::Schema(vec![Violation::new(pointer, detail)])
        }
    }
}

/// Columns count from 1. serde_json reports 0 for a position just after a line break (an
/// error at the very start of a line, or the end of input after a newline): column 1 of
/// that line, to a person.
fn human_column(column: usize) -> usize {
    column.max(1)
}

fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(i) => msg[..i].to_string(),
        None => msg.to_string(),
    }
}

/// The field a serde "missing field `x`" message names.
fn missing_field(detail: &str) -> Option<&str> {
    detail
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split_once('`'))
        .map(|(field, _)| field)
}

/// serde_path_to_error's path (`model.members[2].mass_kg`) as an RFC 6901 pointer.
pub fn path_to_pointer(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("/{index}")),
            Segment::Map { key } => out.push_str(&format!("/{}", pointer_token(key))),
            Segment::Enum { variant } => out.push_str(&format!("/{}", pointer_token(variant))),
            Segment::Unknown => {}
        }
    }
    out
}

/// Parse a value of any request type from bytes, with pointers on shape errors.
/// What serde lets through and the schema does not (duplicate keys, an array for an
/// object) is refused too, see [`super::strict`].
pub fn parse_json<T: serde::de::DeserializeOwned + JsonSchema + 'static>(
    bytes: &[u8],
) -> Result<T, InputError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let shape = shape_error(e);
        // A shape error can surface before the parser reaches a syntax error further on
        // (a truncated body whose first complete value is merely incomplete): a document
        // that is not JSON at all is reported as such (400), whatever its shape.
        match (
            &shape,
            serde_json::from_slice::<serde::de::IgnoredAny>(bytes),
        ) {
            (InputError::Schema(_), Err(syntax)) if !syntax.is_data() => InputError::Malformed {
                line: syntax.line(),
                column: human_column(syntax.column()),
                message: strip_position(&syntax.to_string()),
            },
            // serde's "duplicate field" names the object at best: name the key.
            (InputError::Schema(_), _) => {
                let duplicates = super::strict::duplicates(bytes);
                if duplicates.is_empty() {
                    shape
                } else {
                    InputError::Schema(duplicates)
                }
            }
            _ => shape,
        }
    })?;
    de.end().map_err(|e| InputError::Malformed {
        line: e.line(),
        column: human_column(e.column()),
        message: strip_position(&e.to_string()),
    })?;
    let strict = super::strict::violations::<T>(bytes);
    if !strict.is_empty() {
        return Err(InputError::Schema(strict));
    }
    Ok(value)
}

/// serde buffers an internally tagged enum (`Model`, tagged by `kind`) before it
/// deserializes the variant, so a shape error inside the model loses its path and points at
/// `/model`. Deserialize the variant again on its own to recover the full pointer.
pub(crate) fn refine_model_error(bytes: &[u8], err: InputError) -> InputError {
    let InputError::Schema(v) = &err else {
        return err;
    };
    // "/model", or "/model/<field>" for a field missing from the buffered model.
    let at = match missing_field(&v[0].detail) {
        Some(f) => v[0].pointer.strip_suffix(&format!("/{}", pointer_token(f))),
        None => Some(v[0].pointer.as_str()),
    };
    if v.len() != 1 || at != Some("/model") {
        return err;
    }
    let Ok(serde_json::Value::Object(mut doc)) = serde_json::from_slice(bytes) else {
        return err;
    };
    let Some(serde_json::Value::Object(mut model)) = doc.remove("model") else {
        return err;
    };
    let kind = model.remove("kind");
    let inner = serde_json::Value::Object(model);
    let path = match kind.as_ref().and_then(|k| k.as_str()) {
        Some("excavator") => serde_path_to_error::deserialize::<_, super::ExcavatorModel>(inner)
            .err()
            .map(|e| (path_to_pointer(e.path()), e.into_inner().to_string())),
        Some("matrices") => serde_path_to_error::deserialize::<_, super::MatricesModel>(inner)
            .err()
            .map(|e| (path_to_pointer(e.path()), e.into_inner().to_string())),
        _ => None,
    };
    match path {
        Some((pointer, detail)) if !pointer.is_empty() => {
            let field = missing_field(&detail)
                .map(|f| format!("/{}", pointer_token(f)))
                .unwrap_or_default();
            InputError::Schema(vec![Violation::new(
                format!("/model{pointer}{field}"),
                detail,
            )])
        }
        _ => err,
    }
}

impl RunRequest {
    /// Parse a request body.
    pub fn parse(bytes: &[u8]) -> Result<RunRequest, InputError> {
        parse_json(bytes).map_err(|e| refine_model_error(bytes, e))
    }

    /// Rules on the run settings (not the model): times, tolerances, limits.
    pub fn check_settings(&self, limits: &Limits) -> Result<(), InputError> {
        let mut c = Checker::default();
        if let Some(v) = &self.schema_version {
            if v != crate::SCHEMA_VERSION {
                c.push(
                    "/schema_version",
                    format!(
                        "unsupported schema version {v:?}; this service speaks {:?}",
                        crate::SCHEMA_VERSION
                    ),
                );
            }
        }
        let s = &self.sampling;
        let t_ok = c.positive("/sampling/t_end_s", s.t_end_s);
        let dt_ok = c.positive("/sampling/interval_s", s.interval_s);
        c.positive("/direct/rtol", self.direct.rtol);
        c.positive("/direct/atol", self.direct.atol);
        if !(0.0..=1.0).contains(&self.direct.rho_inf) {
            c.push(
                "/direct/rho_inf",
                format!("must lie in [0, 1], got {}", self.direct.rho_inf),
            );
        }
        if self.direct.rtol.is_finite() && self.direct.rtol > 0.1 {
            c.push(
                "/direct/rtol",
                format!("must be at most 0.1, got {}", self.direct.rtol),
            );
        }
        if !(self.damping_threshold > 0.0 && self.damping_threshold < 1.0) {
            c.push(
                "/damping_threshold",
                format!(
                    "must lie strictly between 0 and 1, got {}",
                    self.damping_threshold
                ),
            );
        }
        let mut limit = Checker::default();
        if t_ok && s.t_end_s > limits.max_t_end_s {
            limit.push(
                "/sampling/t_end_s",
                format!(
                    "{} s exceeds the limit max_t_end_s = {} s",
                    s.t_end_s, limits.max_t_end_s
                ),
            );
        }
        if dt_ok && s.interval_s < limits.min_interval_s {
            limit.push(
                "/sampling/interval_s",
                format!(
                    "{} s is below the limit min_interval_s = {} s",
                    s.interval_s, limits.min_interval_s
                ),
            );
        }
        if t_ok && dt_ok {
            if s.interval_s > s.t_end_s {
                c.push(
                    "/sampling/interval_s",
                    format!(
                        "must not exceed t_end_s = {} s, got {} s",
                        s.t_end_s, s.interval_s
                    ),
                );
            }
            let samples = s.t_end_s / s.interval_s + 1.0;
            if samples > limits.max_samples as f64 {
                limit.push(
                    "/sampling",
                    format!(
                        "{samples:.0} samples exceed the limit max_samples = {}",
                        limits.max_samples
                    ),
                );
            }
        }
        if let Some(h) = self.direct.step_s {
            if c.positive("/direct/step_s", h) && dt_ok {
                let ratio = s.interval_s / h;
                if (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0) || ratio.round() < 1.0 {
                    c.push(
                        "/direct/step_s",
                        format!(
                            "the sample interval {} s must be a whole multiple of step_s = {h} s",
                            s.interval_s
                        ),
                    );
                } else if t_ok && s.t_end_s / h > limits.max_steps as f64 {
                    limit.push(
                        "/direct/step_s",
                        format!(
                            "{:.0} steps exceed the limit max_steps = {}",
                            s.t_end_s / h,
                            limits.max_steps
                        ),
                    );
                }
            }
        }
        if let Some(cr) = &self.criteria {
            for (p, v) in [
                ("/criteria/min_stability_margin", cr.min_stability_margin),
                (
                    "/criteria/min_static_stability_ratio",
                    cr.min_static_stability_ratio,
                ),
                ("/criteria/max_damping_time_s", cr.max_damping_time_s),
                (
                    "/criteria/max_crosscheck_rel_diff",
                    cr.max_crosscheck_rel_diff,
                ),
                ("/criteria/min_damping_ratio", cr.min_damping_ratio),
                ("/criteria/max_lift_m", cr.max_lift_m),
            ] {
                if let Some(v) = v {
                    c.finite(p, v);
                }
            }
            if self.nonlinear.is_none() {
                for (p, given) in [
                    ("/criteria/no_tipping", cr.no_tipping.is_some()),
                    ("/criteria/max_lift_m", cr.max_lift_m.is_some()),
                ] {
                    if given {
                        c.push(
                            p,
                            "is a criterion on the nonlinear model: add \"nonlinear\": {} to the request",
                        );
                    }
                }
            }
        }
        if let Some(nl) = &self.nonlinear {
            if matches!(self.model, Model::Matrices(_)) {
                c.push(
                    "/nonlinear",
                    "the nonlinear model needs an excavator model (kind \"excavator\"): a matrices model is linear by definition",
                );
            }
            nl.check("/nonlinear", &mut c);
        }
        if !c.is_empty() {
            return Err(InputError::Invalid(c.violations));
        }
        if !limit.is_empty() {
            return Err(InputError::Limit(limit.violations));
        }
        Ok(())
    }

    /// Initial state y0 = [q(0), q̇(0)] in coordinate order; unknown names are violations.
    pub fn initial_state(&self, coordinates: &[String]) -> Result<Vec<f64>, Vec<Violation>> {
        let n = coordinates.len();
        let mut y0 = vec![0.0; 2 * n];
        let default_excavator;
        let ic = match (&self.initial, &self.model) {
            (Some(ic), _) => ic,
            (None, Model::Excavator(_)) => {
                default_excavator = InitialConditions {
                    displacement: BTreeMap::new(),
                    velocity: BTreeMap::from([("theta3".to_string(), -2.0)]),
                };
                &default_excavator
            }
            (None, Model::Matrices(_)) => return Ok(y0),
        };
        let mut c = Checker::default();
        for (part, map, offset) in [
            ("displacement", &ic.displacement, 0usize),
            ("velocity", &ic.velocity, n),
        ] {
            for (name, v) in map {
                let p = format!("/initial/{part}/{}", pointer_token(name));
                match coordinates.iter().position(|c| c == name) {
                    Some(i) => {
                        if c.finite(&p, *v) {
                            y0[offset + i] = *v;
                        }
                    }
                    None => c.push(
                        p,
                        format!(
                            "unknown coordinate {name:?}; the model's coordinates are {}",
                            coordinates.join(", ")
                        ),
                    ),
                }
            }
        }
        c.into_result().map(|_| y0)
    }
}
