//! Parameter sweeps (the paper's oil-temperature study, and every study like it): a base
//! run request, a set of RFC 6901 pointers into it with the values each takes, the
//! Cartesian product of those as cases, each run through the same pipeline. A shard
//! `I/N` evaluates every N-th case from I, so the shards' outputs concatenate to the whole.

use crate::analysis::ComplexMode;
use crate::error::{pointer_token, InputError, Violation};
use crate::events::{Event, SummaryEvent};
use crate::model::{Limits, RunRequest};
use crate::pipeline::{self, Control, Outcome, Prepared};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

/// A sweep request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepRequest {
    /// The run request every case starts from.
    #[schemars(with = "RunRequest")]
    pub base: Value,
    /// For each JSON pointer into `base` (`/model/oil/temperature_c`), the values it takes.
    #[schemars(extend("propertyNames" = {"pattern": "^/"}))]
    pub vary: BTreeMap<String, Values>,
    /// Evaluate only the cases k with k mod count = index.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
}

/// The values one pointer takes: a list, or `steps` evenly spaced numbers from `from` to `to`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Values {
    /// The values, at least one.
    #[schemars(extend("minItems" = 1))]
    List(Vec<Value>),
    Range(Range),
}

/// Evenly spaced numbers, both ends included.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Range {
    pub from: f64,
    pub to: f64,
    /// Number of values (≥ 2), or 1 for `from` alone.
    #[serde(deserialize_with = "crate::model::bounds::whole")]
    #[schemars(range(min = 1, max = u64::MAX))]
    pub steps: usize,
}

/// Shard `index` of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// This shard, from 0; less than `count`.
    #[serde(deserialize_with = "crate::model::bounds::whole")]
    #[schemars(range(max = u64::MAX))]
    pub index: usize,
    /// Number of shards.
    #[serde(deserialize_with = "crate::model::bounds::whole")]
    #[schemars(range(min = 1, max = u64::MAX))]
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `I/N`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("a shard is I/N, got {s:?}"))?;
        let index = i
            .trim()
            .parse()
            .map_err(|_| format!("bad shard index {i:?}"))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| format!("bad shard count {n:?}"))?;
        if count == 0 || index >= count {
            return Err(format!("a shard I/N needs 0 ≤ I < N, got {s}"));
        }
        Ok(Shard { index, count })
    }
}

/// One line of a sweep's stream.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum SweepEvent {
    /// What will be evaluated.
    Sweep(SweepHeader),
    /// One finished case.
    Case(Box<CaseEvent>),
    /// The ranges over the cases of this shard.
    SweepSummary(SweepSummary),
    /// A case failed part-way.
    Error(CaseError),
    /// How far the sweep has come (`stage` `cases`, `fraction` of the cases done), at most
    /// every 0.5 s and only while no case has finished for that long.
    Progress(crate::events::ProgressEvent),
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SweepHeader {
    /// Cases in the whole sweep.
    pub total_cases: usize,
    /// Cases in this shard.
    pub cases: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub pointers: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CaseEvent {
    /// Index in the whole sweep (row-major over `vary`, first pointer slowest).
    pub index: usize,
    /// The value used for each pointer.
    pub values: BTreeMap<String, Value>,
    /// Complex modes of the case.
    pub modes: Vec<ComplexMode>,
    /// The run's summary.
    pub summary: SummaryEvent,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct CaseError {
    pub index: usize,
    pub detail: String,
}

/// Smallest and largest value of one indicator over the cases.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct MinMax {
    pub min: f64,
    pub max: f64,
}

impl MinMax {
    fn add(slot: &mut Option<MinMax>, v: f64) {
        if !v.is_finite() {
            return;
        }
        *slot = Some(match *slot {
            None => MinMax { min: v, max: v },
            Some(m) => MinMax {
                min: m.min.min(v),
                max: m.max.max(v),
            },
        });
    }
}

/// Ranges of the headline indicators over the evaluated cases.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema, Default)]
pub struct SweepSummary {
    pub cases: usize,
    pub failed: usize,
    /// Per coordinate: peak, period, damping time ranges.
    pub coordinates: BTreeMap<String, CoordinateRanges>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stability_margin: Option<MinMax>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crosscheck_max_rel_diff: Option<MinMax>,
    /// Cases whose criteria verdict failed.
    pub verdict_failed: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema, Default)]
pub struct CoordinateRanges {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak: Option<MinMax>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub period_s: Option<MinMax>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping_time_s: Option<MinMax>,
}

/// A validated sweep. Every case of the shard has been checked as a run request (schema,
/// settings, limits) and their total cost bounded, one at a time, before anything is
/// assembled; small cases were also assembled and dropped, so that their physics is refused
/// up front too. Cases are prepared again, lazily, as [`PreparedSweep::run`] reaches them:
/// at most one per worker exists at a time.
pub struct PreparedSweep {
    pub header: SweepHeader,
    base: Value,
    lists: Vec<Vec<Value>>,
    /// The indices of this shard's cases, in order.
    indices: Vec<usize>,
    limits: Limits,
    /// Σ over the cases of [`crate::budget::run_cost`].
    pub cost: f64,
}

/// Cases assembled during validation when their assembly is at most this many bytes
/// (about 140 DOFs): cheap to build and drop, and their physics refused with a 422.
const VALIDATE_ASSEMBLY_BYTES: usize = 1 << 20;

fn expand(v: &Values) -> Vec<Value> {
    match v {
        Values::List(l) => l.clone(),
        Values::Range(r) => (0..r.steps)
            .map(|i| {
                let x = if r.steps == 1 {
                    r.from
                } else {
                    r.from + (r.to - r.from) * i as f64 / (r.steps - 1) as f64
                };
                serde_json::json!(x)
            })
            .collect(),
    }
}

/// Set `value` at `pointer` in `doc`; the parent must exist (a missing last key is added).
fn set_pointer(doc: &mut Value, pointer: &str, value: Value) -> Result<(), String> {
    if pointer.is_empty() || !pointer.starts_with('/') {
        return Err("must be a JSON pointer starting with /".into());
    }
    let (parent, last) = pointer.rsplit_once('/').unwrap_or(("", pointer));
    let key = last.replace("~1", "/").replace("~0", "~");
    let target = doc
        .pointer_mut(parent)
        .ok_or_else(|| format!("{parent:?} does not exist in the base request"))?;
    match target {
        Value::Object(map) => {
            map.insert(key, value);
            Ok(())
        }
        Value::Array(items) => {
            let i: usize = key
                .parse()
                .map_err(|_| format!("{key:?} is not an array index"))?;
            let slot = items
                .get_mut(i)
                .ok_or_else(|| format!("index {i} is past the end of {parent:?}"))?;
            *slot = value;
            Ok(())
        }
        _ => Err(format!("{parent:?} is neither an object nor an array")),
    }
}

/// Parse and validate a sweep; `shard` from the command line overrides the request's.
pub fn prepare(
    bytes: &[u8],
    limits: &Limits,
    shard: Option<Shard>,
) -> Result<PreparedSweep, InputError> {
    prepare_cancellable(bytes, limits, shard, &AtomicBool::new(false))
}

/// [`prepare`], stopping between cases once `cancel` is set (the client went away).
pub fn prepare_cancellable(
    bytes: &[u8],
    limits: &Limits,
    shard: Option<Shard>,
    cancel: &AtomicBool,
) -> Result<PreparedSweep, InputError> {
    let req: SweepRequest = crate::model::request::parse_json(bytes)?;
    let shard = shard.or(req.shard);
    let mut bad = Vec::new();
    if let Some(s) = shard {
        if s.count == 0 || s.index >= s.count {
            bad.push(Violation::new(
                "/shard",
                format!("needs 0 ≤ index < count, got {}/{}", s.index, s.count),
            ));
        }
    }
    // Fill the base's defaults first so that every defaulted field has a pointer.
    let base_bytes = serde_json::to_vec(&req.base).unwrap_or_default();
    // RunRequest::parse, not parse_json: it recovers the pointer inside the model.
    let base: RunRequest = RunRequest::parse(&base_bytes).map_err(|e| {
        InputError::Schema(
            e.violations()
                .into_iter()
                .map(|v| Violation::new(format!("/base{}", v.pointer), v.detail))
                .collect(),
        )
    })?;
    let base = serde_json::to_value(&base).unwrap_or(req.base);
    let pointers: Vec<String> = req.vary.keys().cloned().collect();
    // Count before expanding anything: a range's `steps` comes from the client.
    let total = req
        .vary
        .values()
        .map(|v| match v {
            Values::List(l) => l.len().max(1),
            Values::Range(r) => r.steps.max(1),
        })
        .try_fold(1usize, |acc, k| acc.checked_mul(k))
        .unwrap_or(usize::MAX);
    if total > limits.max_sweep_cases {
        return Err(InputError::Limit(vec![Violation::new(
            "/vary",
            format!(
                "{} cases exceed the limit max_sweep_cases = {}",
                if total == usize::MAX {
                    "more than 2^64".to_string()
                } else {
                    total.to_string()
                },
                limits.max_sweep_cases
            ),
        )]));
    }
    let lists: Vec<Vec<Value>> = req.vary.values().map(expand).collect();
    for (ptr, list) in pointers.iter().zip(&lists) {
        let at = format!("/vary/{}", pointer_token(ptr));
        if list.is_empty() {
            bad.push(Violation::new(&at, "needs at least one value"));
        }
        if let Values::Range(r) = &req.vary[ptr] {
            if !(r.from.is_finite() && r.to.is_finite()) || r.steps == 0 {
                bad.push(Violation::new(&at, "from/to must be finite and steps ≥ 1"));
            }
        }
    }
    if !bad.is_empty() {
        return Err(InputError::Invalid(bad));
    }
    let indices: Vec<usize> = (0..total)
        .filter(|index| shard.is_none_or(|s| index % s.count == s.index))
        .collect();
    let mut sweep = PreparedSweep {
        header: SweepHeader {
            total_cases: total,
            cases: indices.len(),
            shard,
            pointers,
        },
        base,
        lists,
        indices: Vec::new(),
        limits: limits.clone(),
        cost: 0.0,
    };
    let mut cost = 0.0;
    for &index in &indices {
        if cancel.load(Ordering::Relaxed) {
            return Err(InputError::Invalid(vec![Violation::new(
                "",
                "the client went away during validation",
            )]));
        }
        let (_, request) = sweep.case(index)?;
        request
            .check_settings(limits)
            .map_err(|e| sweep.describe(index, e))?;
        let n = crate::budget::dofs(&request);
        if n > limits.max_dofs {
            return Err(sweep.describe(
                index,
                InputError::Limit(vec![Violation::new(
                    "/model",
                    format!("{n} DOFs exceed the limit max_dofs = {}", limits.max_dofs),
                )]),
            ));
        }
        cost += crate::budget::run_cost(n, request.sampling.count());
        if cost > limits.max_sweep_cost {
            return Err(InputError::Limit(vec![Violation::new(
                "/vary",
                format!(
                    "the cases up to case {index} already cost {cost:.3e} (Σ n³ + samples·n² \
                     over the cases, n the DOFs), more than the limit max_sweep_cost = {:e}",
                    limits.max_sweep_cost
                ),
            )]));
        }
        if crate::budget::assembly_bytes(n) <= VALIDATE_ASSEMBLY_BYTES {
            pipeline::prepare(request, limits).map_err(|e| sweep.describe(index, e))?;
        }
    }
    sweep.indices = indices;
    sweep.cost = cost;
    Ok(sweep)
}

impl PreparedSweep {
    /// The indices of the cases of this shard, in order.
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// The values of case `index` and its run request.
    fn case(&self, index: usize) -> Result<(BTreeMap<String, Value>, RunRequest), InputError> {
        // Row-major: the last pointer varies fastest.
        let mut rest = index;
        let mut choice = vec![0; self.lists.len()];
        for (j, l) in self.lists.iter().enumerate().rev() {
            choice[j] = rest % l.len();
            rest /= l.len();
        }
        let mut doc = self.base.clone();
        let mut values = BTreeMap::new();
        for (j, ptr) in self.header.pointers.iter().enumerate() {
            let v = self.lists[j][choice[j]].clone();
            if let Err(e) = set_pointer(&mut doc, ptr, v.clone()) {
                return Err(InputError::Invalid(vec![Violation::new(
                    format!("/vary/{}", pointer_token(ptr)),
                    e,
                )]));
            }
            values.insert(ptr.clone(), v);
        }
        // The quick way; the slow one (from bytes, with pointers) only to explain a refusal.
        let request = match serde_json::from_value::<RunRequest>(doc.clone()) {
            Ok(r) => r,
            Err(_) => {
                let bytes = serde_json::to_vec(&doc).unwrap_or_default();
                let err = match RunRequest::parse(&bytes) {
                    Ok(r) => return Ok((values, r)),
                    Err(e) => e,
                };
                return Err(describe(index, &values, err));
            }
        };
        Ok((values, request))
    }

    fn describe(&self, index: usize, err: InputError) -> InputError {
        let values = self.case_values(index);
        describe(index, &values, err)
    }

    fn case_values(&self, index: usize) -> BTreeMap<String, Value> {
        let mut rest = index;
        let mut values = BTreeMap::new();
        for (j, l) in self.lists.iter().enumerate().rev() {
            values.insert(self.header.pointers[j].clone(), l[rest % l.len()].clone());
            rest /= l.len();
        }
        values
    }

    /// Case `index` validated and assembled, with the value of each pointer.
    pub fn prepare_case(
        &self,
        index: usize,
    ) -> Result<(BTreeMap<String, Value>, Prepared), InputError> {
        let (values, request) = self.case(index)?;
        let prepared =
            pipeline::prepare(request, &self.limits).map_err(|e| describe(index, &values, e))?;
        Ok((values, prepared))
    }
}

/// A refusal of one case, its pointers under `/base`, its detail naming the case.
fn describe(index: usize, values: &BTreeMap<String, Value>, err: InputError) -> InputError {
    InputError::Invalid(
        err.violations()
            .into_iter()
            .map(|v| {
                Violation::new(
                    format!("/base{}", v.pointer),
                    format!("case {index} ({}): {}", show(values), v.detail),
                )
            })
            .collect(),
    )
}

fn show(values: &BTreeMap<String, Value>) -> String {
    values
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Run one case to its modes and summary (samples are consumed, not kept).
fn run_case(
    index: usize,
    values: &BTreeMap<String, Value>,
    prepared: &Prepared,
    control: &Control,
) -> SweepEvent {
    let mut modes = Vec::new();
    let mut summary = None;
    let outcome = prepared.run(control, &mut |ev| {
        match ev {
            Event::Modes(m) => modes = m.complex.into_iter().map(|c| c.mode).collect(),
            Event::Summary(s) => summary = Some(*s),
            _ => {}
        }
        ControlFlow::Continue(())
    });
    match (outcome, summary) {
        (Outcome::Completed { .. }, Some(summary)) => SweepEvent::Case(Box::new(CaseEvent {
            index,
            values: values.clone(),
            modes,
            summary,
        })),
        (Outcome::Failed(e), _) => SweepEvent::Error(CaseError {
            index,
            detail: e.detail,
        }),
        _ => SweepEvent::Error(CaseError {
            index,
            detail: "cancelled".into(),
        }),
    }
}

impl PreparedSweep {
    /// Run the cases on `workers` threads, emitting each case as it finishes, then the
    /// summary. A `Break` from the sink cancels the remaining cases.
    /// The number of cases this sweep (or shard) runs.
    pub fn case_count(&self) -> usize {
        self.indices.len()
    }

    /// Run every case on `workers` threads. `case` events are passed on as the cases finish,
    /// so their order depends on the cases' run times (each carries its `index`); see
    /// [`PreparedSweep::run_ordered`] for index order.
    pub fn run(
        &self,
        workers: usize,
        control: &Control,
        sink: &mut dyn FnMut(SweepEvent) -> ControlFlow<()>,
    ) -> Outcome {
        self.run_with(workers, false, control, sink)
    }

    /// As [`PreparedSweep::run`], with the `case` events in index order: a case that finishes
    /// early waits for the ones before it (at most the cases in flight are held back, a few
    /// summaries per worker).
    pub fn run_ordered(
        &self,
        workers: usize,
        control: &Control,
        sink: &mut dyn FnMut(SweepEvent) -> ControlFlow<()>,
    ) -> Outcome {
        self.run_with(workers, true, control, sink)
    }

    fn run_with(
        &self,
        workers: usize,
        ordered: bool,
        control: &Control,
        sink: &mut dyn FnMut(SweepEvent) -> ControlFlow<()>,
    ) -> Outcome {
        if sink(SweepEvent::Sweep(self.header.clone())).is_break() {
            return Outcome::Cancelled;
        }
        let next = AtomicUsize::new(0);
        let (tx, rx) = mpsc::sync_channel::<(usize, SweepEvent)>(workers.max(1) * 2);
        let mut acc = SweepSummary::default();
        let mut cancelled = false;
        std::thread::scope(|scope| {
            for _ in 0..workers.max(1).min(self.indices.len().max(1)) {
                let tx = tx.clone();
                let next = &next;
                scope.spawn(move || loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&index) = self.indices.get(i) else {
                        break;
                    };
                    if control.cancel.load(Ordering::Relaxed) {
                        break;
                    }
                    // Prepared here, dropped when the case is done: one case per worker.
                    let event = match self.prepare_case(index) {
                        Ok((values, prepared)) => run_case(index, &values, &prepared, control),
                        Err(e) => SweepEvent::Error(CaseError {
                            index,
                            detail: e
                                .violations()
                                .into_iter()
                                .map(|v| format!("{}: {}", v.pointer, v.detail))
                                .collect::<Vec<_>>()
                                .join("; "),
                        }),
                    };
                    if tx.send((i, event)).is_err() {
                        break;
                    }
                });
            }
            drop(tx);
            // Positions in `self.indices` that arrived before their turn (ordered only).
            let mut waiting = BTreeMap::new();
            let mut turn = 0;
            let (started, mut done) = (std::time::Instant::now(), 0usize);
            let interval = std::time::Duration::from_secs_f64(crate::events::PROGRESS_INTERVAL_S);
            loop {
                let (i, ev) = match rx.recv_timeout(interval) {
                    Ok(v) => v,
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        // Nothing finished for a while: say how far, and learn whether
                        // the client is still there.
                        let ev = SweepEvent::Progress(crate::events::ProgressEvent {
                            stage: "cases".into(),
                            fraction: done as f64 / self.indices.len().max(1) as f64,
                            elapsed_s: started.elapsed().as_secs_f64(),
                        });
                        if !cancelled && sink(ev).is_break() {
                            cancelled = true;
                            control.cancel.store(true, Ordering::Relaxed);
                        }
                        continue;
                    }
                };
                done += 1;
                accumulate(&mut acc, &ev);
                let ready = if ordered {
                    waiting.insert(i, ev);
                    let mut ready = Vec::new();
                    while let Some(ev) = waiting.remove(&turn) {
                        ready.push(ev);
                        turn += 1;
                    }
                    ready
                } else {
                    vec![ev]
                };
                for ev in ready {
                    if !cancelled && sink(ev).is_break() {
                        cancelled = true;
                        control.cancel.store(true, Ordering::Relaxed);
                    }
                }
            }
        });
        if cancelled {
            return Outcome::Cancelled;
        }
        if sink(SweepEvent::SweepSummary(acc)).is_break() {
            return Outcome::Cancelled;
        }
        Outcome::Completed { verdict: None }
    }
}

fn accumulate(acc: &mut SweepSummary, ev: &SweepEvent) {
    match ev {
        SweepEvent::Case(c) => {
            acc.cases += 1;
            let s = &c.summary;
            for (name, cs) in &s.coordinates {
                let r = acc.coordinates.entry(name.clone()).or_default();
                MinMax::add(&mut r.peak, cs.peak);
                if let Some(p) = cs.period_s {
                    MinMax::add(&mut r.period_s, p);
                }
                if let Some(d) = cs.damping_time_s {
                    MinMax::add(&mut r.damping_time_s, d);
                }
            }
            if let Some(st) = &s.stability {
                MinMax::add(&mut acc.stability_margin, st.margin);
            }
            if let Some(cc) = &s.crosscheck {
                MinMax::add(&mut acc.crosscheck_max_rel_diff, cc.max_rel_diff);
            }
            if s.verdict.as_ref().is_some_and(|v| !v.passed) {
                acc.verdict_failed += 1;
            }
        }
        SweepEvent::Error(_) => {
            acc.cases += 1;
            acc.failed += 1;
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parses_and_rejects_out_of_range() {
        assert_eq!("1/4".parse::<Shard>(), Ok(Shard { index: 1, count: 4 }));
        assert!("4/4".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
    }

    #[test]
    fn set_pointer_adds_a_missing_key_and_replaces_array_items() {
        let mut doc = serde_json::json!({"a": {"b": [1, 2]}});
        set_pointer(&mut doc, "/a/c", serde_json::json!(3)).unwrap();
        set_pointer(&mut doc, "/a/b/1", serde_json::json!(5)).unwrap();
        assert_eq!(doc, serde_json::json!({"a": {"b": [1, 5], "c": 3}}));
        assert!(set_pointer(&mut doc, "/x/y", serde_json::json!(0)).is_err());
        assert!(set_pointer(&mut doc, "/a/b/9", serde_json::json!(0)).is_err());
    }

    #[test]
    fn range_includes_both_ends() {
        let v = expand(&Values::Range(Range {
            from: 60.0,
            to: 100.0,
            steps: 5,
        }));
        assert_eq!(
            v,
            [60.0, 70.0, 80.0, 90.0, 100.0].map(|x| serde_json::json!(x))
        );
    }
}
