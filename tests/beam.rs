//! The flexible-beam example (bench/beam.py): a cantilever of Euler-Bernoulli elements,
//! 2000 DOF. Its lowest five normal modes lie within 0.5 % of the analytic values, and the
//! truncated modal solution on 50 modes agrees with the direct integration within 1e-3.

mod common;

use excavator_dyn::events::Event;
use excavator_dyn::pipeline::Outcome;
use serde_json::json;
use std::collections::BTreeMap;

// The section of bench/beam.py: a steel tube 38 × 2 mm, 6 m.
const LENGTH_M: f64 = 6.0;
const E_PA: f64 = 210e9;
const D_OUT_M: f64 = 0.038;
const D_IN_M: f64 = 0.034;

fn section() -> (f64, f64) {
    let pi = std::f64::consts::PI;
    let i = pi / 64.0 * (D_OUT_M.powi(4) - D_IN_M.powi(4));
    let rho_a = 7850.0 * pi / 4.0 * (D_OUT_M.powi(2) - D_IN_M.powi(2));
    (E_PA * i, rho_a)
}

/// ω_i of the uniform cantilever, cos βL cosh βL = −1.
fn analytic_hz(count: usize) -> Vec<f64> {
    let (ei, rho_a) = section();
    let c = (ei / (rho_a * LENGTH_M.powi(4))).sqrt();
    (1..=count)
        .map(|i| {
            let mut x = match i {
                1 => 1.875,
                2 => 4.694,
                _ => (2 * i - 1) as f64 * std::f64::consts::PI / 2.0,
            };
            for _ in 0..50 {
                let f = x.cos() * x.cosh() + 1.0;
                let df = -x.sin() * x.cosh() + x.cos() * x.sinh();
                x -= f / df;
            }
            x * x * c / (2.0 * std::f64::consts::PI)
        })
        .collect()
}

fn beam_request(elements: usize) -> String {
    let (ei, rho_a) = section();
    let h = LENGTH_M / elements as f64;
    let ke = [
        [12.0, 6.0 * h, -12.0, 6.0 * h],
        [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
        [-12.0, -6.0 * h, 12.0, -6.0 * h],
        [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
    ];
    let me = [
        [156.0, 22.0 * h, 54.0, -13.0 * h],
        [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
        [54.0, 13.0 * h, 156.0, -22.0 * h],
        [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
    ];
    let (kf, mf) = (ei / h.powi(3), rho_a * h / 420.0);
    let mut k = BTreeMap::new();
    let mut m = BTreeMap::new();
    for e in 0..elements as i64 {
        let dofs = [2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1];
        for a in 0..4 {
            for b in 0..4 {
                let (i, j) = (dofs[a], dofs[b]);
                if i < 0 || j < 0 {
                    continue;
                }
                *k.entry((i as usize, j as usize)).or_insert(0.0) += kf * ke[a][b];
                *m.entry((i as usize, j as usize)).or_insert(0.0) += mf * me[a][b];
            }
        }
    }
    let f5 = analytic_hz(5);
    let (w1, w5) = (
        2.0 * std::f64::consts::PI * f5[0],
        2.0 * std::f64::consts::PI * f5[4],
    );
    let b = 2.0 * 0.02 / (w1 + w5);
    let a = b * w1 * w5;
    let mut f = BTreeMap::new();
    for (key, v) in &m {
        *f.entry(*key).or_insert(0.0) += a * v;
    }
    for (key, v) in &k {
        *f.entry(*key).or_insert(0.0) += b * v;
    }
    let tip = 2 * elements - 2;
    *f.entry((tip, tip)).or_insert(0.0) += 2.0;
    let triplets = |d: &BTreeMap<(usize, usize), f64>| {
        json!({"rows": d.keys().map(|k| k.0).collect::<Vec<_>>(),
               "cols": d.keys().map(|k| k.1).collect::<Vec<_>>(),
               "values": d.values().copied().collect::<Vec<_>>()})
    };
    let mut names = Vec::new();
    let mut displacement = serde_json::Map::new();
    let p = 10.0;
    for node in 1..=elements {
        let x = LENGTH_M * node as f64 / elements as f64;
        names.push(format!("w{node}"));
        names.push(format!("r{node}"));
        displacement.insert(
            format!("w{node}"),
            json!(p * x * x * (3.0 * LENGTH_M - x) / (6.0 * ei)),
        );
        displacement.insert(
            format!("r{node}"),
            json!(p * x * (2.0 * LENGTH_M - x) / (2.0 * ei)),
        );
    }
    json!({
        "model": {"kind": "matrices", "coordinates": names,
                  "M": triplets(&m), "F": triplets(&f), "K": triplets(&k)},
        "initial": {"displacement": displacement},
        "sampling": {"t_end_s": 2.0, "interval_s": 0.01},
        "direct": {"method": "generalized-alpha", "step_s": 1e-4, "rho_inf": 1.0},
        "modes": {"count": 50}
    })
    .to_string()
}

#[test]
fn cantilever_frequencies_and_truncated_modal_solution() {
    let (events, outcome) = common::run_json(&beam_request(1000));
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    let modes = events
        .iter()
        .find_map(|e| match e {
            Event::Modes(m) => Some(m),
            _ => None,
        })
        .unwrap();
    for (i, (fa, m)) in analytic_hz(5).iter().zip(&modes.normal).enumerate() {
        let err = (m.mode.frequency_hz - fa) / fa;
        println!(
            "mode {}: {:.6} Hz, analytic {fa:.6} Hz ({err:.2e})",
            i + 1,
            m.mode.frequency_hz
        );
        assert!(err.abs() <= 5e-3, "mode {}: {err:e}", i + 1);
    }
    let s = common::summary(&events);
    let diff = s.crosscheck.as_ref().unwrap().max_rel_diff;
    println!("truncated modal (k = 50) vs generalized-α: {diff:.3e}");
    assert!(diff <= 1e-3, "{diff:e}");
}
