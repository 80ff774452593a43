//! Measured runs (paper §4.2, Table 2, eq. 20; docs/model.md §8): the sensor channels of an
//! instrumented machine turned back into generalized coordinates, with the same
//! indicators as a simulation so the two can be laid side by side.
//!
//! Channels: `c1` vertical displacement at the sensor [m], `c2` platform angle [rad],
//! `c3`…`c5` cylinder lengths [m], `p21`…`p52` chamber pressures [MPa]. θ1 by eq. 20 (both
//! branches), θ0 = c1 + a1·tan θ1, θ2 = c2, θ3…θ5 by inverting the cylinder length
//! functions of the machine's geometry; cylinder forces from the chamber pressures.

use crate::assembly::kinematics::Chain;
use crate::error::{pointer_token, InputError, Violation};
use crate::model::{ExcavatorModel, Model, RunRequest};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::ops::ControlFlow;

/// Every channel of Table 2 this service understands, in its order.
pub const CHANNELS: [&str; 13] = [
    "c1", "c2", "c3", "c4", "c5", "p21", "p22", "p31", "p32", "p41", "p42", "p51", "p52",
];

/// A measured run to reconstruct: exactly one of `series` and `csv`, and at most one of
/// `model` and `machine`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(extend(
    "oneOf" = [
        {"required": ["series"], "properties": {"series": {"type": "object"}, "csv": {"type": "null"}}},
        {"required": ["csv"], "properties": {"csv": {"type": "string"}, "series": {"type": "null"}}}
    ],
    "not" = {"required": ["model", "machine"], "properties": {"model": {"type": "object"}, "machine": {"type": "string"}}}
))]
pub struct MeasurementRequest {
    /// The machine: a run request's excavator model (kind `excavator`); the embedded default
    /// when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = crate::model::excavator_only)]
    pub model: Option<Model>,
    /// Name of an embedded machine instead of `model`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = machine_names)]
    pub machine: Option<String>,
    /// Sensor geometry of eq. 20.
    #[serde(default)]
    pub sensor: SensorGeometry,
    /// The series: `{"t": [...], "c1": [...], ...}`, or give `csv`. `t` [s] is required (at
    /// least two samples, increasing); every channel has as many values as `t`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = series_schema)]
    pub series: Option<BTreeMap<String, Vec<f64>>>,
    /// CSV text: a header row of channel names, time [s] in the first column; lines starting
    /// with `#` are comments. Units: `c1` m, `c2` rad, `c3`…`c5` m, `p21`…`p52` MPa.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub csv: Option<String>,
    /// Also simulate the same machine and pose (paper's disturbance) and give the ratios.
    #[serde(default)]
    pub simulate: bool,
}

/// Eq. 20's geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorGeometry {
    /// a1: sensor position from the undercarriage centre along the footprint [m]
    /// (default 0: above the centre; 2·a1 must differ from L).
    #[serde(default)]
    #[schemars(range(min = -MAX_SENSOR_OFFSET_M, max = MAX_SENSOR_OFFSET_M))]
    pub a1_m: f64,
    /// L: track footprint length [m]; the machine's bearing length when omitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(transform = crate::model::bounds::positive)]
    pub footprint_length_m: Option<f64>,
}

impl Default for SensorGeometry {
    fn default() -> Self {
        SensorGeometry {
            a1_m: 0.0,
            footprint_length_m: None,
        }
    }
}

/// The schema of `machine`: the embedded machines' names (or null).
fn machine_names(schema: &mut schemars::Schema) {
    let mut names: Vec<serde_json::Value> = crate::examples::names()
        .into_iter()
        .map(Into::into)
        .collect();
    names.push(serde_json::Value::Null);
    schema.insert("enum".into(), names.into());
}

/// The schema of `series`: the channels by name, `t` required with at least two times of
/// plausible magnitude.
fn series_schema(schema: &mut schemars::Schema) {
    let mut t =
        schemars::json_schema!({"type": "array", "items": {"type": "number"}, "minItems": 2});
    crate::model::bounds::finite(&mut t);
    let names: Vec<&str> = std::iter::once("t").chain(CHANNELS).collect();
    schema.insert("required".into(), serde_json::json!(["t"]));
    schema.insert("propertyNames".into(), serde_json::json!({ "enum": names }));
    schema.insert("properties".into(), serde_json::json!({ "t": t }));
}

/// The time series as columns, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub t: Vec<f64>,
    pub channels: BTreeMap<String, Vec<f64>>,
}

/// θ1 by eq. 20: −arctan(2c1/(L + 2a1)) for c1 ≥ 0, −arctan(2c1/(2a1 − L)) for c1 ≤ 0.
pub fn theta1_from_c1(c1: f64, a1: f64, footprint: f64) -> f64 {
    if c1 >= 0.0 {
        -(2.0 * c1 / (footprint + 2.0 * a1)).atan()
    } else {
        -(2.0 * c1 / (2.0 * a1 - footprint)).atan()
    }
}

/// θ0 = c1 + a1·tan θ1 (rigid-body geometry of the undercarriage, docs/model.md §8).
pub fn theta0_from_c1(c1: f64, theta1: f64, a1: f64) -> f64 {
    c1 + a1 * theta1.tan()
}

/// One reconstructed sample.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MeasuredSample {
    pub t: f64,
    /// The coordinates that could be reconstructed, by name.
    pub theta: BTreeMap<String, f64>,
    /// Cylinder forces [N] (boom, stick, bucket: n·(p_head·A1 − p_rod·A2)) and slew torque
    /// [N·m] (d21·(p21 − p22)), where both pressures of an actuator are measured.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub forces: BTreeMap<String, f64>,
}

/// Indicators of one reconstructed coordinate.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MeasuredCoordinate {
    /// max |θ − θ_rest| [m or rad], θ_rest the mean of the last fifth of the record.
    pub peak: f64,
    pub peak_time_s: f64,
    pub period_s: Option<f64>,
    /// From the logarithmic decrement of successive peaks of the same sign.
    pub damping_ratio: Option<f64>,
    pub damping_time_s: f64,
    /// The equilibrium removed before the indicators [m or rad].
    pub rest_value: f64,
}

/// Measured over simulated, per indicator.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Comparison {
    pub simulated: BTreeMap<String, crate::events::CoordinateSummary>,
    /// measured / simulated for period_s, damping_time_s and peak.
    pub ratios: BTreeMap<String, BTreeMap<String, f64>>,
}

/// The events of a measured run.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum MeasureEvent {
    /// What was understood: channels, coordinates, geometry.
    Measurement(MeasurementHeader),
    Sample(MeasuredSample),
    Summary(Box<MeasureSummary>),
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MeasurementHeader {
    pub channels: Vec<String>,
    pub coordinates: Vec<String>,
    pub samples: usize,
    pub a1_m: f64,
    pub footprint_length_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct MeasureSummary {
    pub coordinates: BTreeMap<String, MeasuredCoordinate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comparison: Option<Comparison>,
}

fn violation(pointer: String, detail: impl Into<String>) -> InputError {
    InputError::Invalid(vec![Violation::new(pointer, detail)])
}

/// Parse CSV text: header of names, time first, numbers (the pointer of a bad cell is
/// `/csv/<data row, 0-based>/<column name>`). Lines starting with `#` are comments (a
/// record's provenance, units), and blank lines are skipped; neither counts as a row.
pub fn parse_csv(text: &str) -> Result<Series, InputError> {
    let mut lines = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| violation("/csv".into(), "is empty: a header row is needed"))?
        .split(',')
        .map(|s| s.trim().trim_matches('"').to_string())
        .collect();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
    for (row, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            return Err(violation(
                format!("/csv/{row}"),
                format!(
                    "row {row} has {} cells, the header has {}",
                    cells.len(),
                    header.len()
                ),
            ));
        }
        for (j, cell) in cells.iter().enumerate() {
            let v: f64 = cell.trim().parse().map_err(|_| {
                violation(
                    format!("/csv/{row}/{}", pointer_token(&header[j])),
                    format!("row {row}, column {}: {cell:?} is not a number", header[j]),
                )
            })?;
            cols[j].push(v);
        }
    }
    let mut it = header.into_iter().zip(cols);
    let (_, t) = it
        .next()
        .ok_or_else(|| violation("/csv".into(), "needs a time column first"))?;
    let channels = it.collect();
    check_series(Series { t, channels }, "/csv")
}

pub fn check_series(s: Series, at: &str) -> Result<Series, InputError> {
    let mut bad = Vec::new();
    if s.t.len() < 2 {
        bad.push(Violation::new(
            format!("{at}/t"),
            "needs at least two samples",
        ));
    }
    for (i, w) in s.t.windows(2).enumerate() {
        if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
            bad.push(Violation::new(
                format!("{at}/{}/t", i + 1),
                format!(
                    "row {}, column t: time must increase, got {} after {}",
                    i + 1,
                    w[1],
                    w[0]
                ),
            ));
            break;
        }
    }
    if let Some(i) = s.t.iter().position(|v| !v.is_finite()) {
        bad.push(Violation::new(
            format!("{at}/{i}/t"),
            format!("row {i}, column t: not finite"),
        ));
    }
    for (name, col) in &s.channels {
        let p = pointer_token(name);
        if !CHANNELS.contains(&name.as_str()) {
            bad.push(Violation::new(
                format!("{at}/{p}"),
                format!(
                    "unknown channel {name:?}; known: t, {}",
                    CHANNELS.join(", ")
                ),
            ));
            continue;
        }
        if col.len() != s.t.len() {
            bad.push(Violation::new(
                format!("{at}/{p}"),
                format!("has {} values, t has {}", col.len(), s.t.len()),
            ));
        }
        if let Some(i) = col.iter().position(|v| !v.is_finite()) {
            bad.push(Violation::new(
                format!("{at}/{i}/{p}"),
                format!("row {i}, column {name}: not finite"),
            ));
        }
    }
    if bad.is_empty() {
        Ok(s)
    } else {
        Err(InputError::Invalid(bad))
    }
}

/// Largest sensor offset a1 from the machine's reference point [m].
const MAX_SENSOR_OFFSET_M: f64 = 100.0;

use crate::error::MAX_MAGNITUDE;

/// A validated measured run, ready to stream.
pub struct PreparedMeasurement {
    pub series: Series,
    pub model: ExcavatorModel,
    pub request: RunRequest,
    pub a1: f64,
    pub footprint: f64,
    pub simulate: bool,
    chain: Chain,
    /// Per cylinder (θ index 3..5): (θ range, stroke) for the inversion.
    ranges: [Option<(f64, f64)>; 3],
}

impl PreparedMeasurement {
    /// Parse and validate a measurement request (JSON body).
    pub fn parse(bytes: &[u8], limits: &crate::model::Limits) -> Result<Self, InputError> {
        // Like a run request's, a shape error inside `model` is traced to its field.
        let req: MeasurementRequest = crate::model::request::parse_json(bytes)
            .map_err(|e| crate::model::request::refine_model_error(bytes, e))?;
        let series = match (&req.series, &req.csv) {
            (Some(map), None) => {
                let mut channels = map.clone();
                let t = channels.remove("t").ok_or_else(|| {
                    violation("/series/t".into(), "a time column `t` [s] is required")
                })?;
                check_series(Series { t, channels }, "/series")?
            }
            (None, Some(text)) => parse_csv(text)?,
            _ => {
                return Err(violation(
                    "".into(),
                    "give exactly one of `series` and `csv`",
                ))
            }
        };
        Self::new(
            series,
            req.model,
            req.machine,
            req.sensor,
            req.simulate,
            limits,
        )
    }

    /// Validate the data against the machine.
    pub fn new(
        series: Series,
        model: Option<Model>,
        machine: Option<String>,
        sensor: SensorGeometry,
        simulate: bool,
        limits: &crate::model::Limits,
    ) -> Result<Self, InputError> {
        if series.t.len() > limits.max_samples {
            return Err(InputError::Limit(vec![Violation::new(
                "/series/t",
                format!(
                    "{} samples exceed the limit max_samples = {}",
                    series.t.len(),
                    limits.max_samples
                ),
            )]));
        }
        let request = match (model, machine) {
            (Some(m), None) => RunRequest {
                model: m,
                ..crate::examples::default_request(80.0)
            },
            (None, Some(name)) => crate::examples::by_name(&name).ok_or_else(|| {
                violation(
                    "/machine".into(),
                    format!(
                        "no embedded machine {name:?}; known: {}",
                        crate::examples::names().join(", ")
                    ),
                )
            })?,
            (None, None) => crate::examples::default_request(80.0),
            (Some(_), Some(_)) => {
                return Err(violation(
                    "/machine".into(),
                    "give `model` or `machine`, not both",
                ))
            }
        };
        let model = match &request.model {
            Model::Excavator(x) => (**x).clone(),
            Model::Matrices(_) => {
                return Err(violation(
                    "/model/kind".into(),
                    "a measured run needs an excavator model (its geometry inverts the cylinder lengths)",
                ))
            }
        };
        model.validate("/model").map_err(InputError::Invalid)?;
        crate::assembly::kinematics::check_pose(&model, "/model").map_err(InputError::Invalid)?;
        let footprint = match sensor.footprint_length_m {
            Some(l) => l,
            None => model.support.bearing_length_m.ok_or_else(|| {
                violation(
                    "/sensor/footprint_length_m".into(),
                    "the machine gives no bearing length: give the footprint length L",
                )
            })?,
        };
        let mut bad = crate::error::Checker::default();
        if bad.finite("/sensor/a1_m", sensor.a1_m) && sensor.a1_m.abs() > MAX_SENSOR_OFFSET_M {
            bad.push(
                "/sensor/a1_m",
                format!(
                    "must lie within ±{MAX_SENSOR_OFFSET_M} m (the sensor is on the machine), \
                     got {}",
                    sensor.a1_m
                ),
            );
        }
        if let (Some(first), Some(last)) = (series.t.first(), series.t.last()) {
            let span = last - first;
            if span > limits.max_t_end_s {
                bad.push(
                    "/series/t",
                    format!(
                        "the series spans {span} s, more than the limit max_t_end_s = {} s",
                        limits.max_t_end_s
                    ),
                );
            }
            if let Some(i) = series.t.iter().position(|t| t.abs() > MAX_MAGNITUDE) {
                bad.push(
                    format!("/series/t/{i}"),
                    format!("row {i}, column t: beyond ±{MAX_MAGNITUDE:e} s"),
                );
            }
        }
        if bad.positive("/sensor/footprint_length_m", footprint)
            && (2.0 * sensor.a1_m - footprint).abs() < 1e-9
        {
            bad.push("/sensor/a1_m", "2·a1 = L makes eq. 20 singular for c1 < 0");
        }
        bad.into_result().map_err(InputError::Invalid)?;
        let chain = Chain::new(&model);
        let mut ranges = [None; 3];
        let mut errs = Vec::new();
        for (k, name) in ["c3", "c4", "c5"].iter().enumerate() {
            let Some(col) = series.channels.get(*name) else {
                continue;
            };
            let (lo, hi) = chain.strokes[k];
            for (row, c) in col.iter().enumerate() {
                if *c < lo - 1e-9 || *c > hi + 1e-9 {
                    errs.push(Violation::new(
                        format!("/series/{row}/{name}"),
                        format!(
                            "row {row}, column {name}: {c} m is outside the stroke [{lo}, {hi}] m"
                        ),
                    ));
                    break;
                }
            }
            ranges[k] = chain.joint_range(k);
            if ranges[k].is_none() {
                errs.push(Violation::new(
                    format!("/series/{name}"),
                    "the machine's pose is outside this cylinder's stroke",
                ));
            }
        }
        if !errs.is_empty() {
            return Err(InputError::Invalid(errs));
        }
        Ok(PreparedMeasurement {
            series,
            model,
            request,
            a1: sensor.a1_m,
            footprint,
            simulate,
            chain,
            ranges,
        })
    }

    /// θ_{k+3} from a cylinder length by bisection over the joint range (the length is
    /// monotone in its joint angle over the stroke).
    fn invert(&self, k: usize, c: f64) -> Option<f64> {
        let (mut a, mut b) = self.ranges[k]?;
        let len = |th: f64| {
            let mut q = [0.0; 6];
            q[k + 3] = th;
            self.chain.cylinder_length(k, &q)
        };
        let (fa, fb) = (len(a)? - c, len(b)? - c);
        if fa * fb > 0.0 {
            return None;
        }
        let increasing = fb > fa;
        for _ in 0..80 {
            let m = 0.5 * (a + b);
            let fm = len(m)? - c;
            if (fm > 0.0) == increasing {
                b = m;
            } else {
                a = m;
            }
        }
        Some(0.5 * (a + b))
    }

    /// The coordinates reconstructed from the channels present.
    pub fn coordinates(&self) -> Vec<String> {
        let has = |c: &str| self.series.channels.contains_key(c);
        let mut out = Vec::new();
        if has("c1") {
            out.push("theta0".to_string());
            out.push("theta1".to_string());
        }
        if has("c2") {
            out.push("theta2".to_string());
        }
        for (k, c) in ["c3", "c4", "c5"].iter().enumerate() {
            if has(c) {
                out.push(format!("theta{}", k + 3));
            }
        }
        out
    }

    fn sample(&self, row: usize) -> MeasuredSample {
        let ch = &self.series.channels;
        let get = |name: &str| ch.get(name).map(|c| c[row]);
        let mut theta = BTreeMap::new();
        if let Some(c1) = get("c1") {
            let th1 = theta1_from_c1(c1, self.a1, self.footprint);
            theta.insert("theta0".into(), theta0_from_c1(c1, th1, self.a1));
            theta.insert("theta1".into(), th1);
        }
        if let Some(c2) = get("c2") {
            theta.insert("theta2".into(), c2);
        }
        for (k, c) in ["c3", "c4", "c5"].iter().enumerate() {
            if let Some(v) = get(c).and_then(|len| self.invert(k, len)) {
                theta.insert(format!("theta{}", k + 3), v);
            }
        }
        let mut forces = BTreeMap::new();
        for (name, (head, rod), cyl) in [
            ("boom_n", ("p31", "p32"), &self.model.cylinders.boom),
            ("stick_n", ("p41", "p42"), &self.model.cylinders.stick),
            ("bucket_n", ("p51", "p52"), &self.model.cylinders.bucket),
        ] {
            if let (Some(ph), Some(pr)) = (get(head), get(rod)) {
                let f = cyl.count as f64 * 1e6 * (ph * cyl.head_area_m2() - pr * cyl.rod_area_m2());
                forces.insert(name.to_string(), f);
            }
        }
        if let (Some(p1), Some(p2), Some(d)) = (
            get("p21"),
            get("p22"),
            self.model.slew.displacement_m3_per_rad,
        ) {
            forces.insert("slew_nm".to_string(), d * 1e6 * (p1 - p2));
        }
        MeasuredSample {
            t: self.series.t[row],
            theta,
            forces,
        }
    }

    /// Stream the reconstruction: header, one sample per row, summary.
    pub fn run(
        &self,
        sink: &mut dyn FnMut(MeasureEvent) -> ControlFlow<()>,
    ) -> crate::pipeline::Outcome {
        use crate::pipeline::Outcome;
        let names = self.coordinates();
        let header = MeasurementHeader {
            channels: self.series.channels.keys().cloned().collect(),
            coordinates: names.clone(),
            samples: self.series.t.len(),
            a1_m: self.a1,
            footprint_length_m: self.footprint,
        };
        if sink(MeasureEvent::Measurement(header)).is_break() {
            return Outcome::Cancelled;
        }
        let mut columns: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for row in 0..self.series.t.len() {
            let s = self.sample(row);
            for (k, v) in &s.theta {
                columns.entry(k.clone()).or_default().push(*v);
            }
            if sink(MeasureEvent::Sample(s)).is_break() {
                return Outcome::Cancelled;
            }
        }
        let coordinates: BTreeMap<String, MeasuredCoordinate> = columns
            .iter()
            .map(|(k, v)| {
                (
                    k.clone(),
                    indicators(&self.series.t, v, self.request.damping_threshold),
                )
            })
            .collect();
        let comparison = if self.simulate {
            match self.simulate_summary() {
                Ok(sim) => Some(compare(&coordinates, sim)),
                Err(e) => {
                    tracing::warn!("simulation for the comparison failed: {e}");
                    None
                }
            }
        } else {
            None
        };
        let summary = MeasureSummary {
            coordinates,
            comparison,
        };
        if sink(MeasureEvent::Summary(Box::new(summary))).is_break() {
            return Outcome::Cancelled;
        }
        Outcome::Completed { verdict: None }
    }

    fn simulate_summary(
        &self,
    ) -> Result<BTreeMap<String, crate::events::CoordinateSummary>, String> {
        let mut req = self.request.clone();
        req.direct.method = crate::model::DirectMethod::None;
        let prepared = crate::pipeline::prepare(req, &crate::model::Limits::default())
            .map_err(|e| e.to_string())?;
        let (events, _) =
            crate::pipeline::collect(&prepared, &crate::pipeline::Control::unlimited());
        match events.last() {
            Some(crate::events::Event::Summary(s)) => Ok(s.coordinates.clone()),
            _ => Err("the simulation did not complete".into()),
        }
    }
}

fn compare(
    measured: &BTreeMap<String, MeasuredCoordinate>,
    simulated: BTreeMap<String, crate::events::CoordinateSummary>,
) -> Comparison {
    let mut ratios = BTreeMap::new();
    for (name, m) in measured {
        let Some(s) = simulated.get(name) else {
            continue;
        };
        let mut r = BTreeMap::new();
        if let (Some(a), Some(b)) = (m.period_s, s.period_s) {
            r.insert("period_s".to_string(), a / b);
        }
        if let Some(sd) = s.damping_time_s.filter(|d| *d > 0.0) {
            r.insert("damping_time_s".to_string(), m.damping_time_s / sd);
        }
        if s.peak > 0.0 {
            r.insert("peak".to_string(), m.peak / s.peak);
        }
        ratios.insert(name.clone(), r);
    }
    Comparison { simulated, ratios }
}

/// Indicators of a measured coordinate: remove the rest value (mean of the last fifth),
/// then peak, zero-crossing period, damping time (the same definitions as a simulation's),
/// and the damping ratio from the logarithmic decrement of successive same-sign peaks.
pub fn indicators(t: &[f64], q: &[f64], threshold: f64) -> MeasuredCoordinate {
    let n = q.len();
    let tail = &q[n - (n / 5).max(1)..];
    let rest = tail.iter().sum::<f64>() / tail.len() as f64;
    let x: Vec<f64> = q.iter().map(|v| v - rest).collect();
    // Noise estimate: the spread of the record's last fifth about its mean (the motion has
    // died out there); crossings need to clear three of those.
    let noise = (tail.iter().map(|v| (v - rest).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    let acc = crate::report::signal_indicators(t, &x, threshold, 3.0 * noise);
    // Local maxima of x above the noise (10 % of the peak), up to the damping time.
    let floor = 0.1 * acc.peak;
    let mut peaks = Vec::new();
    for i in 1..n.saturating_sub(1) {
        if t[i] > acc.damping_time_s {
            break;
        }
        if x[i] > floor && x[i] >= x[i - 1] && x[i] > x[i + 1] {
            // Keep one per half-cycle: the largest between zero crossings.
            if let Some(&(j, last)) = peaks.last() {
                let between = &x[j..i];
                if between.iter().all(|v: &f64| *v > 0.0) {
                    if x[i] > last {
                        peaks.pop();
                    } else {
                        continue;
                    }
                }
            }
            peaks.push((i, x[i]));
        }
    }
    let damping_ratio = if peaks.len() >= 2 {
        let cycles = (peaks.len() - 1) as f64;
        let delta = (peaks[0].1 / peaks[peaks.len() - 1].1).ln() / cycles;
        (delta > 0.0).then(|| delta / (4.0 * std::f64::consts::PI.powi(2) + delta * delta).sqrt())
    } else {
        None
    };
    MeasuredCoordinate {
        peak: acc.peak,
        peak_time_s: acc.peak_time_s,
        period_s: acc.period_s,
        damping_ratio,
        damping_time_s: acc.damping_time_s,
        rest_value: rest,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_errors_name_row_and_column() {
        let e = parse_csv("t,c3\n0,2.6\n0.01,x\n").unwrap_err();
        let v = e.violations();
        assert_eq!(v[0].pointer, "/csv/1/c3");
        assert!(v[0].detail.contains("row 1, column c3"));
        let e = parse_csv("t,c9\n0,1\n0.01,1\n").unwrap_err();
        assert_eq!(e.violations()[0].pointer, "/csv/c9");
        let e = parse_csv("t,c1\n0,1\n0,1\n").unwrap_err();
        assert!(e.violations()[0].detail.contains("time must increase"));
        // Comment lines are neither the header nor a row: the bad cell is still row 1.
        let e = parse_csv("# synthetic\nt,c3\n# units: s, m\n0,2.6\n0.01,x\n").unwrap_err();
        assert_eq!(e.violations()[0].pointer, "/csv/1/c3");
    }

    #[test]
    fn log_decrement_recovers_the_damping_ratio() {
        let (zeta, wn) = (0.05f64, 2.0 * std::f64::consts::PI * 2.0);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let t: Vec<f64> = (0..5000).map(|k| k as f64 * 1e-3).collect();
        let q: Vec<f64> = t
            .iter()
            .map(|&t| (-zeta * wn * t).exp() * (wd * t).cos())
            .collect();
        let m = indicators(&t, &q, 0.05);
        let z = m.damping_ratio.unwrap();
        assert!((z - zeta).abs() / zeta < 0.03, "ζ = {z}");
        assert!((m.period_s.unwrap() - 2.0 * std::f64::consts::PI / wd).abs() < 2e-3);
    }
}
