//! Stage 5: indicators, accumulated sample by sample so that a run of any length streams
//! in constant memory (docs/model.md §6-7): peak, RMS, dominant period, damping time, the
//! cross-check, the far-track reaction and stability margin, chamber pressures, the instant
//! the linear solution leaves its range, and the acceptance verdict.

mod criteria;
pub mod nonlinear;

pub use criteria::verdict;

use crate::assembly::{Chamber, GroundSprings, StaticReactions};
use crate::events::{
    ClassicalSummary, CoordinateSummary, Crosscheck, PressureSummary, StabilitySummary,
};
use std::collections::BTreeMap;

/// Smallest scale of a relative difference, as a fraction of the largest coordinate's
/// max |q_exact| (see [`Indicators::finish`]).
pub const RELATIVE_FLOOR: f64 = 1e-8;

/// Most zero crossings remembered per coordinate for the period estimate.
const MAX_CROSSINGS: usize = 4096;

/// Per-coordinate running state.
#[derive(Debug, Clone)]
struct CoordinateAcc {
    peak: f64,
    peak_time: f64,
    sum_sq: f64,
    /// Last time |q| exceeded threshold × (peak so far). Exact at the end: every exceedance
    /// before the final peak time is superseded by the peak time itself.
    damping_time: f64,
    last: Option<(f64, f64)>,
    /// Hysteresis for the crossings: a crossing counts once q has gone past ±band (0 for
    /// simulated, noise-free signals; a few noise deviations for measured ones).
    band: f64,
    side: i8,
    pending: Option<f64>,
    crossings: Vec<f64>,
    max_exact: f64,
    max_direct_diff: f64,
    max_classical_diff: f64,
}

impl CoordinateAcc {
    fn new() -> Self {
        CoordinateAcc {
            peak: 0.0,
            peak_time: 0.0,
            sum_sq: 0.0,
            damping_time: 0.0,
            last: None,
            band: 0.0,
            side: 0,
            pending: None,
            crossings: Vec::new(),
            max_exact: 0.0,
            max_direct_diff: 0.0,
            max_classical_diff: 0.0,
        }
    }

    /// The last sample still exceeds the threshold: the damping time is beyond the run.
    fn still_above(&self) -> bool {
        self.peak > 0.0 && self.last.is_some_and(|(t, _)| t == self.damping_time)
    }

    fn push(&mut self, t: f64, q: f64, threshold: f64) {
        let a = q.abs();
        if a > self.peak {
            self.peak = a;
            self.peak_time = t;
        }
        if a > threshold * self.peak && a > 0.0 {
            self.damping_time = t;
        }
        self.sum_sq += q * q;
        if let Some((t0, q0)) = self.last {
            if (q0 < 0.0 && q >= 0.0) || (q0 > 0.0 && q <= 0.0) {
                self.pending = Some(if q != q0 {
                    t0 + (t - t0) * q0 / (q0 - q)
                } else {
                    t
                });
            }
        }
        let side = if q > self.band {
            1
        } else if q < -self.band {
            -1
        } else {
            self.side
        };
        if side != self.side {
            if self.side != 0 && self.crossings.len() < MAX_CROSSINGS {
                if let Some(tc) = self.pending.take() {
                    self.crossings.push(tc);
                }
            }
            self.side = side;
        }
        if q != 0.0 {
            self.last = Some((t, q));
        }
    }

    /// Mean spacing of the zero crossings up to the damping time, doubled.
    fn period(&self) -> Option<f64> {
        let used: Vec<f64> = self
            .crossings
            .iter()
            .copied()
            .filter(|&tc| tc <= self.damping_time)
            .collect();
        if used.len() < 3 {
            return None;
        }
        let span = used[used.len() - 1] - used[0];
        Some(2.0 * span / (used.len() - 1) as f64)
    }
}

/// Peak, RMS, period and damping time of one recorded signal (deviation from rest): the
/// same definitions as a simulated coordinate's, for measured runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalIndicators {
    pub peak: f64,
    pub peak_time_s: f64,
    pub rms: f64,
    pub period_s: Option<f64>,
    pub damping_time_s: f64,
}

/// `band`: crossings of zero count only once the signal has gone past ±band (hysteresis
/// against noise; 0 for a clean signal).
pub fn signal_indicators(t: &[f64], q: &[f64], threshold: f64, band: f64) -> SignalIndicators {
    let mut acc = CoordinateAcc::new();
    acc.band = band;
    for (&t, &q) in t.iter().zip(q) {
        acc.push(t, q, threshold);
    }
    SignalIndicators {
        peak: acc.peak,
        peak_time_s: acc.peak_time,
        rms: (acc.sum_sq / q.len().max(1) as f64).sqrt(),
        period_s: acc.period(),
        damping_time_s: acc.damping_time,
    }
}

/// What the excavator adds to the indicators.
#[derive(Debug, Clone)]
pub struct MachineIndicators {
    pub statics: StaticReactions,
    pub ground: GroundSprings,
    pub chambers: Vec<Chamber>,
    /// Pressure of a chamber that holds no load at rest [Pa] (the nonlinear model's base
    /// pressure), for the range check of the linear solution.
    pub base_pressure_pa: f64,
}

/// The chamber pressures the nonlinear model starts from (docs/model.md §10): of each
/// cylinder's two chambers the unloaded one sits at the base pressure p_b and the loaded one
/// carries the static force on top of what p_b pushes back (p_static + p_b A_other / A), so
/// that the force is unchanged. A cylinder holding no force counts as pushing.
pub fn rest_pressures(chambers: &[Chamber], base_pressure_pa: f64) -> Vec<f64> {
    let pb = base_pressure_pa;
    let mut out: Vec<f64> = chambers.iter().map(|c| c.static_pressure_pa).collect();
    for (j, pair) in chambers.chunks(2).enumerate() {
        let [head, rod] = pair else { continue };
        if head.coordinate != rod.coordinate {
            continue;
        }
        let force = head.static_pressure_pa * head.area_m2 - rod.static_pressure_pa * rod.area_m2;
        let (p_head, p_rod) = if force >= 0.0 {
            ((force + pb * rod.area_m2) / head.area_m2, pb)
        } else {
            (pb, (-force + pb * head.area_m2) / rod.area_m2)
        };
        out[2 * j] = p_head;
        out[2 * j + 1] = p_rod;
    }
    out
}

#[derive(Debug, Clone)]
struct StabilityAcc {
    far_min: f64,
    far_min_time: f64,
    near_max: f64,
    pressure_min: Vec<f64>,
    pressure_max: Vec<f64>,
    /// Rest pressure minus static pressure per chamber (the base pressure's share).
    rest_offset: Vec<f64>,
    /// First sample outside the linear range and what was outside there.
    invalid_from: Option<(f64, Vec<String>)>,
}

/// Accumulates every indicator over the samples of one run.
#[derive(Debug, Clone)]
pub struct Indicators {
    names: Vec<String>,
    threshold: f64,
    coords: Vec<CoordinateAcc>,
    samples: usize,
    has_direct: bool,
    machine: Option<(MachineIndicators, StabilityAcc)>,
}

/// What the indicators conclude (parts of the `summary` event).
#[derive(Debug, Clone)]
pub struct IndicatorSummary {
    pub coordinates: BTreeMap<String, CoordinateSummary>,
    /// Worst direct-vs-exact relative difference, when a direct method ran.
    pub crosscheck_max_rel_diff: Option<f64>,
    pub classical: ClassicalSummary,
    pub stability: Option<StabilitySummary>,
    pub pressures: Vec<PressureSummary>,
}

impl Indicators {
    pub fn new(
        names: Vec<String>,
        threshold: f64,
        has_direct: bool,
        machine: Option<MachineIndicators>,
    ) -> Self {
        let n = names.len();
        let machine = machine.map(|m| {
            let np = m.chambers.len();
            let rest_offset = rest_pressures(&m.chambers, m.base_pressure_pa)
                .iter()
                .zip(&m.chambers)
                .map(|(p, c)| p - c.static_pressure_pa)
                .collect();
            (
                m,
                StabilityAcc {
                    far_min: f64::INFINITY,
                    far_min_time: 0.0,
                    near_max: f64::NEG_INFINITY,
                    pressure_min: vec![f64::INFINITY; np],
                    pressure_max: vec![f64::NEG_INFINITY; np],
                    rest_offset,
                    invalid_from: None,
                },
            )
        });
        Indicators {
            names,
            threshold,
            coords: vec![CoordinateAcc::new(); n],
            samples: 0,
            has_direct,
            machine,
        }
    }

    /// Track reactions (near, far) at a state [q, q̇] (docs/model.md §6):
    /// R±(t) = R±,static − k_o (θ0 ± a θ1) − b_o (θ̇0 ± a θ̇1).
    fn reactions(m: &MachineIndicators, state: &[f64]) -> (f64, f64) {
        let n = state.len() / 2;
        let (q0, q1, v0, v1) = (state[0], state[1], state[n], state[n + 1]);
        let g = &m.ground;
        let a = g.half_gauge_m;
        let near =
            m.statics.near_track_n - g.k_o_n_per_m * (q0 + a * q1) - g.b_o_ns_per_m * (v0 + a * v1);
        let far =
            m.statics.far_track_n - g.k_o_n_per_m * (q0 - a * q1) - g.b_o_ns_per_m * (v0 - a * v1);
        (near, far)
    }

    /// Add one sample. `exact` is the state [q, q̇]; returns the track reactions (near,
    /// far) for an excavator.
    pub fn push(
        &mut self,
        t: f64,
        exact: &[f64],
        direct: Option<&[f64]>,
        classical: &[f64],
    ) -> Option<(f64, f64)> {
        self.samples += 1;
        for (i, acc) in self.coords.iter_mut().enumerate() {
            let q = exact[i];
            acc.push(t, q, self.threshold);
            acc.max_exact = acc.max_exact.max(q.abs());
            if let Some(d) = direct {
                acc.max_direct_diff = acc.max_direct_diff.max((d[i] - q).abs());
            }
            acc.max_classical_diff = acc.max_classical_diff.max((classical[i] - q).abs());
        }
        let (m, s) = self.machine.as_mut()?;
        let (near, far) = Self::reactions(m, exact);
        if far < s.far_min {
            s.far_min = far;
            s.far_min_time = t;
        }
        s.near_max = s.near_max.max(near);
        let mut outside = Vec::new();
        if s.invalid_from.is_none() && far <= 0.0 {
            outside.push("lift_off: far track".to_string());
        }
        for (j, ch) in m.chambers.iter().enumerate() {
            let p = ch.static_pressure_pa + ch.dp_per_rad * exact[ch.coordinate];
            s.pressure_min[j] = s.pressure_min[j].min(p);
            s.pressure_max[j] = s.pressure_max[j].max(p);
            if s.invalid_from.is_none() {
                let from_rest = p + s.rest_offset[j];
                if from_rest <= 0.0 {
                    outside.push(format!("cavitation: {}", ch.name));
                } else if from_rest >= ch.relief_pa {
                    outside.push(format!("relief: {}", ch.name));
                }
            }
        }
        if !outside.is_empty() {
            s.invalid_from = Some((t, outside));
        }
        Some((near, far))
    }

    fn relative(diff: f64, scale: f64) -> f64 {
        if scale > 0.0 {
            diff / scale
        } else {
            diff
        }
    }

    /// Relative differences are taken per coordinate against max |q_exact|, but never
    /// against less than [`RELATIVE_FLOOR`] of the largest coordinate's: a coordinate the
    /// motion has barely reached (the far end of a long chain early on) would otherwise turn
    /// round-off into a 100 % "difference".
    pub fn finish(&self) -> IndicatorSummary {
        let floor = RELATIVE_FLOOR * self.coords.iter().map(|c| c.max_exact).fold(0.0, f64::max);
        let mut coordinates = BTreeMap::new();
        let mut worst_direct: f64 = 0.0;
        let mut worst_classical: f64 = 0.0;
        let count = self.samples.max(1) as f64;
        for (name, acc) in self.names.iter().zip(&self.coords) {
            let direct = self
                .has_direct
                .then(|| Self::relative(acc.max_direct_diff, acc.max_exact.max(floor)));
            let classical = Self::relative(acc.max_classical_diff, acc.max_exact.max(floor));
            worst_direct = worst_direct.max(direct.unwrap_or(0.0));
            worst_classical = worst_classical.max(classical);
            coordinates.insert(
                name.clone(),
                CoordinateSummary {
                    peak: acc.peak,
                    peak_time_s: acc.peak_time,
                    rms: (acc.sum_sq / count).sqrt(),
                    period_s: acc.period(),
                    damping_time_s: (!acc.still_above()).then_some(acc.damping_time),
                    not_damped_within_run: acc.still_above(),
                    crosscheck_rel_diff: direct,
                    classical_rel_diff: classical,
                },
            );
        }
        let (stability, pressures) = match &self.machine {
            None => (None, Vec::new()),
            Some((m, s)) => {
                let far_static = m.statics.far_track_n;
                let unstable = m.statics.statically_unstable();
                let (valid_until, reason) = match &s.invalid_from {
                    Some((t, what)) => (Some(*t), Some(what.join("; "))),
                    None => (None, None),
                };
                let pb = m.base_pressure_pa / 1e6;
                let valid_note = match valid_until {
                    Some(t) => format!(
                        "past {t} s ({}) the linear model leaves its range; run with \"nonlinear\": {{}} for unilateral contact, cavitation and relief (checked at the samples: far-track reaction ≤ 0, a chamber's pressure from the nonlinear model's rest state, unloaded chambers at {pb} MPa, ≤ 0 or ≥ its relief setting)",
                        reason.as_deref().unwrap_or_default()
                    ),
                    None => format!(
                        "the linear solution stays in its range at every sample: the far track stays down and every chamber's pressure (from the nonlinear model's rest state, unloaded chambers at {pb} MPa) stays above 0 and below its relief setting"
                    ),
                };
                let stability = StabilitySummary {
                    far_track_static_n: far_static,
                    far_track_min_n: s.far_min,
                    far_track_min_time_s: s.far_min_time,
                    near_track_max_n: s.near_max,
                    margin: s.far_min / far_static,
                    lift_off: s.far_min <= 0.0,
                    lift_off_scale: (s.far_min < far_static && far_static > 0.0)
                        .then(|| far_static / (far_static - s.far_min)),
                    static_stability_ratio: m.statics.stability_ratio,
                    statically_unstable: unstable,
                    linear_valid_until_s: valid_until,
                    linear_valid_reason: reason,
                    linear_valid_note: valid_note,
                };
                let pressures = m
                    .chambers
                    .iter()
                    .enumerate()
                    .map(|(j, ch)| PressureSummary {
                        name: ch.name.clone(),
                        static_pa: ch.static_pressure_pa,
                        min_pa: s.pressure_min[j],
                        max_pa: s.pressure_max[j],
                        max_abs_change_pa: (s.pressure_max[j] - ch.static_pressure_pa)
                            .abs()
                            .max((s.pressure_min[j] - ch.static_pressure_pa).abs()),
                    })
                    .collect();
                (Some(stability), pressures)
            }
        };
        IndicatorSummary {
            coordinates,
            crosscheck_max_rel_diff: self.has_direct.then_some(worst_direct),
            classical: ClassicalSummary {
                max_rel_diff: worst_classical,
            },
            stability,
            pressures,
        }
    }
}

/// What the cross-check promises, stated in the terms the tolerances mean.
pub fn crosscheck(method: &str, rtol: f64, atol: f64, max_rel_diff: f64) -> Crosscheck {
    Crosscheck {
        method: method.to_string(),
        max_rel_diff,
        note: format!(
            "rtol = {rtol:e}, atol = {atol:e} bound the local error per step; the global \
             difference from the exact solution accumulates over the run (typically \
             10²-10³ × rtol for lightly damped modes)"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damping_time_and_period_of_a_decaying_cosine() {
        // q = e^{-t} cos(2π t): peak 1 at t = 0, |q| < 0.05 for good once e^{-t} < 0.05
        // near t = ln 20 ≈ 3.0 (the last crest above 0.05 is the one just before).
        let mut acc = CoordinateAcc::new();
        let dt = 1e-3;
        for k in 0..=10_000 {
            let t = k as f64 * dt;
            acc.push(t, (-t).exp() * (2.0 * std::f64::consts::PI * t).cos(), 0.05);
        }
        assert!((acc.peak - 1.0).abs() < 1e-12);
        assert!(
            acc.damping_time > 2.4 && acc.damping_time <= 20f64.ln(),
            "{}",
            acc.damping_time
        );
        let p = acc.period().expect("oscillates");
        assert!((p - 1.0).abs() < 1e-3, "period {p}");
        assert!(!acc.still_above(), "decayed within the run");
    }

    #[test]
    fn a_signal_still_above_the_threshold_at_the_end_is_not_damped() {
        // e^{-t/10} sin(2π t + 0.5) over 5 s: the last sample is still at ~50 % of the peak.
        let mut acc = CoordinateAcc::new();
        for k in 0..=500 {
            let t = k as f64 * 0.01;
            let q = (-t / 10.0).exp() * (2.0 * std::f64::consts::PI * t + 0.5).sin();
            acc.push(t, q, 0.05);
        }
        assert!(acc.still_above(), "damping time {}", acc.damping_time);
        // A coordinate that never moves is not "still oscillating".
        let mut zero = CoordinateAcc::new();
        for k in 0..=10 {
            zero.push(k as f64, 0.0, 0.05);
        }
        assert!(!zero.still_above());
    }

    #[test]
    fn over_damped_signal_has_no_period() {
        let mut acc = CoordinateAcc::new();
        for k in 0..=1000 {
            let t = k as f64 * 0.01;
            acc.push(t, (-t).exp(), 0.05);
        }
        assert_eq!(acc.period(), None);
        assert!(
            (acc.damping_time - 2.99).abs() < 0.011,
            "{}",
            acc.damping_time
        );
    }
}
