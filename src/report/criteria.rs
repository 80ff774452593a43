//! The acceptance verdict for CI jobs: each criterion given, its value, pass or fail.

use crate::events::{CriterionResult, NonlinearSummary, Verdict};
use crate::model::Criteria;

use super::IndicatorSummary;

/// Evaluate the criteria of a request against a run's indicators and mode damping.
/// `min_mode_damping` is the smallest damping ratio over the complex modes; `stable` is
/// true when every Re λ < 0; `nonlinear` the nonlinear model's summary when it ran.
pub fn verdict(
    criteria: &Criteria,
    ind: &IndicatorSummary,
    min_mode_damping: f64,
    stable: bool,
    nonlinear: Option<&NonlinearSummary>,
) -> Verdict {
    let mut out = Vec::new();
    let mut check = |name: &str, value: Option<f64>, limit: f64, at_least: bool| {
        let passed = match value {
            Some(v) if at_least => v >= limit,
            Some(v) => v <= limit,
            None => false,
        };
        out.push(CriterionResult {
            name: name.to_string(),
            value,
            limit,
            passed,
        });
    };
    let stab = ind.stability.as_ref();
    if let Some(l) = criteria.min_stability_margin {
        check("min_stability_margin", stab.map(|s| s.margin), l, true);
    }
    if let Some(l) = criteria.min_static_stability_ratio {
        // An infinite ratio (nothing overturns) passes any minimum.
        check(
            "min_static_stability_ratio",
            stab.map(|s| s.static_stability_ratio.min(f64::MAX)),
            l,
            true,
        );
    }
    if let Some(l) = criteria.max_damping_time_s {
        // A coordinate not damped within the run has no damping time: the criterion cannot
        // be shown to hold, so it fails (value null), whatever the limit.
        let worst = ind
            .coordinates
            .values()
            .try_fold(0.0, |w: f64, c| c.damping_time_s.map(|d| w.max(d)));
        check("max_damping_time_s", worst, l, false);
    }
    if let Some(l) = criteria.max_crosscheck_rel_diff {
        check(
            "max_crosscheck_rel_diff",
            ind.crosscheck_max_rel_diff,
            l,
            false,
        );
    }
    if let Some(l) = criteria.min_damping_ratio {
        check("min_damping_ratio", Some(min_mode_damping), l, true);
    }
    if criteria.no_lift_off == Some(true) {
        let lifted = stab.map(|s| if s.lift_off { 1.0 } else { 0.0 });
        check("no_lift_off", lifted, 0.0, false);
    }
    if criteria.require_stable == Some(true) {
        check(
            "require_stable",
            Some(if stable { 0.0 } else { 1.0 }),
            0.0,
            false,
        );
    }
    if criteria.no_tipping == Some(true) {
        let tipped = nonlinear.map(|n| if n.tipped { 1.0 } else { 0.0 });
        check("no_tipping", tipped, 0.0, false);
    }
    if let Some(l) = criteria.max_lift_m {
        check("max_lift_m", nonlinear.map(|n| n.max_lift_m), l, false);
    }
    Verdict {
        passed: out.iter().all(|c| c.passed),
        criteria: out,
    }
}
