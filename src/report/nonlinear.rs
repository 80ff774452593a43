//! Indicators of the nonlinear model (docs/model.md §10), accumulated step by step in
//! constant memory: lift-off intervals, tilt, tipping, the energy margin to tipping, the
//! reactions, chamber pressures with their cavitation time and relief volume, end-stop
//! contact, and the comparisons with the linear solution and with the tighter integration.
//!
//! Events (lift-off, touch-down, tipping, a valve cracking) are resolved at the resolution
//! of the integrator's accepted steps, not of the output samples: every accepted step is
//! observed, and a crossing is placed by linear interpolation between the two steps around
//! it.

use super::RELATIVE_FLOOR;
use crate::assembly::nonlinear::{Observation, NCH};
use crate::events::{
    EndStopSummary, LiftOffInterval, NonlinearChamberSummary, NonlinearDifference, NonlinearSummary,
};
use crate::solutions::nonlinear::NonlinearSolverStats;
use std::collections::BTreeMap;

/// Most lift-off intervals listed (the count beyond is in the notes).
pub const MAX_INTERVALS: usize = 1000;

/// Fixed data the accumulator needs.
#[derive(Debug, Clone)]
pub struct NonlinearSetup {
    /// Linear coordinate names, in the order of `exact` (the nonlinear q is reported in it).
    pub coordinates: Vec<String>,
    /// (name, static pressure, relief setting) per chamber.
    pub chambers: Vec<(String, f64, Option<f64>)>,
    pub cylinders: Vec<String>,
    pub weight_n: f64,
    /// Ground stiffness under the far track [N/m]: turns its reaction into the equivalent
    /// penetration, so that the contact function is in metres on both sides of lift-off.
    pub far_stiffness_n_per_m: f64,
    pub rest_is_equilibrium: bool,
}

/// Running max |a − b| and max |b| per coordinate.
#[derive(Debug, Clone)]
struct Difference {
    diff: Vec<f64>,
    scale: Vec<f64>,
}

impl Difference {
    fn new(n: usize) -> Self {
        Difference {
            diff: vec![0.0; n],
            scale: vec![0.0; n],
        }
    }

    fn push(&mut self, a: &[f64], b: &[f64]) {
        for i in 0..self.diff.len() {
            self.diff[i] = self.diff[i].max((a[i] - b[i]).abs());
            self.scale[i] = self.scale[i].max(b[i].abs());
        }
    }

    /// Relative per coordinate, against max |b| but never below [`RELATIVE_FLOOR`] of the
    /// largest coordinate's (as the linear cross-check); `skip` leaves a coordinate out.
    fn finish(&self, names: &[String], skip: &[&str], note: String) -> NonlinearDifference {
        let largest = self.scale.iter().copied().fold(0.0, f64::max);
        let floor = RELATIVE_FLOOR * largest;
        let mut coordinates = BTreeMap::new();
        let mut worst: f64 = 0.0;
        for (i, name) in names.iter().enumerate() {
            if skip.contains(&name.as_str()) {
                continue;
            }
            let scale = self.scale[i].max(floor);
            let rel = if scale > 0.0 {
                self.diff[i] / scale
            } else {
                self.diff[i]
            };
            worst = worst.max(rel);
            coordinates.insert(name.clone(), rel);
        }
        NonlinearDifference {
            max_rel_diff: worst,
            coordinates,
            note,
        }
    }
}

/// The accumulator.
#[derive(Debug, Clone)]
pub struct NonlinearIndicators {
    setup: NonlinearSetup,
    last: Option<(f64, Observation)>,
    intervals: Vec<LiftOffInterval>,
    intervals_total: usize,
    open: Option<LiftOffInterval>,
    max_lift: f64,
    max_tilt: f64,
    tipping_time: Option<f64>,
    margin_min: f64,
    far_min: f64,
    near_max: f64,
    p_min: [f64; NCH],
    p_max: [f64; NCH],
    cavitation_s: [f64; NCH],
    relief_m3: [f64; NCH],
    stop_s: [f64; 3],
    stop_max: [f64; 3],
    vs_linear: Difference,
    crosscheck: Difference,
}

impl NonlinearIndicators {
    pub fn new(setup: NonlinearSetup) -> Self {
        let n = setup.coordinates.len();
        NonlinearIndicators {
            setup,
            last: None,
            intervals: Vec::new(),
            intervals_total: 0,
            open: None,
            max_lift: 0.0,
            max_tilt: 0.0,
            tipping_time: None,
            margin_min: f64::INFINITY,
            far_min: f64::INFINITY,
            near_max: f64::NEG_INFINITY,
            p_min: [f64::INFINITY; NCH],
            p_max: [f64::NEG_INFINITY; NCH],
            cavitation_s: [0.0; NCH],
            relief_m3: [0.0; NCH],
            stop_s: [0.0; 3],
            stop_max: [0.0; 3],
            vs_linear: Difference::new(n),
            crosscheck: Difference::new(n),
        }
    }

    /// A signed contact function of the far track [m]: its reaction per unit stiffness while
    /// it carries load, minus its clearance once lifted (a zero crossing is lift-off).
    fn contact_sign(&self, o: &Observation) -> f64 {
        if o.far_track_n > 0.0 {
            o.far_track_n / self.setup.far_stiffness_n_per_m
        } else {
            -o.far_lift_m()
        }
    }

    /// One accepted integrator step.
    pub fn on_step(&mut self, t: f64, o: &Observation) {
        if let Some((t0, prev)) = self.last.take() {
            let dt = t - t0;
            // Crossing time of a signed function between the two steps.
            let cross = |a: f64, b: f64| {
                if a != b {
                    t0 + dt * (a / (a - b)).clamp(0.0, 1.0)
                } else {
                    t
                }
            };
            let (a, b) = (self.contact_sign(&prev), self.contact_sign(o));
            if prev.far_track_n > 0.0 && o.far_lifted() {
                self.open = Some(LiftOffInterval {
                    start_s: cross(a, b),
                    end_s: None,
                    max_lift_m: 0.0,
                });
            } else if prev.far_lifted() && o.far_track_n > 0.0 {
                if let Some(mut iv) = self.open.take() {
                    iv.end_s = Some(cross(a, b));
                    self.close(iv);
                }
            }
            for j in 0..NCH {
                let both = prev.cavitating[j] as u8 + o.cavitating[j] as u8;
                self.cavitation_s[j] += 0.5 * dt * both as f64;
                self.relief_m3[j] +=
                    0.5 * dt * (prev.relief_flows_m3_s[j] + o.relief_flows_m3_s[j]);
            }
            for i in 0..3 {
                let both = (prev.stop_forces_n[i] > 0.0) as u8 + (o.stop_forces_n[i] > 0.0) as u8;
                self.stop_s[i] += 0.5 * dt * both as f64;
            }
        } else if o.far_lifted() {
            // Lifted from the start (a machine whose far track carries nothing at rest).
            self.open = Some(LiftOffInterval {
                start_s: t,
                end_s: None,
                max_lift_m: 0.0,
            });
        }
        let lift = o.far_lift_m();
        if let Some(iv) = self.open.as_mut() {
            iv.max_lift_m = iv.max_lift_m.max(lift);
        }
        self.max_lift = self.max_lift.max(lift);
        self.max_tilt = self.max_tilt.max(o.q[2].abs());
        if self.tipping_time.is_none() && o.tipped() {
            self.tipping_time = Some(t);
        }
        self.margin_min = self
            .margin_min
            .min(o.energy_margin_to_tipping_j(self.setup.weight_n));
        self.far_min = self.far_min.min(o.far_track_n);
        self.near_max = self.near_max.max(o.near_track_n);
        for j in 0..NCH {
            self.p_min[j] = self.p_min[j].min(o.pressures_pa[j]);
            self.p_max[j] = self.p_max[j].max(o.pressures_pa[j]);
        }
        for i in 0..3 {
            self.stop_max[i] = self.stop_max[i].max(o.stop_forces_n[i]);
        }
        self.last = Some((t, o.clone()));
    }

    fn close(&mut self, iv: LiftOffInterval) {
        self.intervals_total += 1;
        if self.intervals.len() < MAX_INTERVALS {
            self.intervals.push(iv);
        }
    }

    /// One output sample: the nonlinear q (in `exact`'s order), the linear exact q, and the
    /// tighter integration's q when it is still running.
    pub fn on_sample(&mut self, q: &[f64], linear: &[f64], tight: Option<&[f64]>) {
        self.vs_linear.push(q, linear);
        if let Some(tight) = tight {
            self.crosscheck.push(q, tight);
        }
    }

    pub fn finish(
        mut self,
        ended_at: Option<f64>,
        rtol: f64,
        solver: NonlinearSolverStats,
        crosscheck_solver: NonlinearSolverStats,
    ) -> NonlinearSummary {
        if let Some(iv) = self.open.take() {
            self.close(iv);
        }
        let mut notes = vec![
            "slew (theta2) is not part of the nonlinear model: large slew is a three-dimensional problem; its values are the linear block's, which is decoupled".to_string(),
        ];
        if !self.setup.rest_is_equilibrium {
            notes.push("the far track carries nothing at rest: the rest state is no equilibrium, the machine starts level on its near track".into());
        }
        if self.intervals_total > self.intervals.len() {
            notes.push(format!(
                "{} lift-off intervals, the first {MAX_INTERVALS} listed",
                self.intervals_total
            ));
        }
        if let Some(t) = ended_at {
            notes.push(format!(
                "the machine lies over at t = {t:.3} s: the integration stops there (the fall itself is not modelled)"
            ));
        }
        let chambers = self
            .setup
            .chambers
            .iter()
            .enumerate()
            .map(|(j, (name, p0, relief))| NonlinearChamberSummary {
                name: name.clone(),
                static_pa: *p0,
                relief_pa: *relief,
                min_pa: self.p_min[j],
                max_pa: self.p_max[j],
                cavitation_s: self.cavitation_s[j],
                relief_volume_m3: self.relief_m3[j],
            })
            .collect();
        let end_stops = self
            .setup
            .cylinders
            .iter()
            .enumerate()
            .map(|(i, name)| EndStopSummary {
                name: name.clone(),
                contact_s: self.stop_s[i],
                max_force_n: self.stop_max[i],
            })
            .collect();
        let names = &self.setup.coordinates;
        NonlinearSummary {
            lift_off: self.far_min <= 0.0,
            lift_off_intervals: self.intervals,
            max_lift_m: self.max_lift,
            max_tilt_rad: self.max_tilt,
            tipped: self.tipping_time.is_some(),
            tipping_time_s: self.tipping_time,
            energy_margin_to_tipping_j: self.margin_min,
            far_track_min_n: self.far_min,
            near_track_max_n: self.near_max,
            chambers,
            end_stops,
            vs_linear: self.vs_linear.finish(
                names,
                &["theta2"],
                "nonlinear against the linear exact solution, per coordinate relative to the linear peak (theta2 is the same linear block in both)".into(),
            ),
            crosscheck: self.crosscheck.finish(
                names,
                &["theta2"],
                format!(
                    "BDF at rtol = {rtol:e} against the same at rtol = {:e}, atol likewise 100 × tighter, over the samples both reached",
                    rtol / 100.0
                ),
            ),
            rest_is_equilibrium: self.setup.rest_is_equilibrium,
            integration_ended_s: ended_at,
            solver,
            crosscheck_solver,
            notes,
        }
    }
}
