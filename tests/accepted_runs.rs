//! What validation accepts runs to its summary: finite but absurd numbers are refused up
//! front (with their pointer) instead of ending a 200 stream with an `error` event, and a
//! property test draws systems over the whole accepted range of magnitudes and asserts
//! accepted ⇒ summary, never an `error` event.

use excavator_dyn::events::Event;
use excavator_dyn::measure::PreparedMeasurement;
use excavator_dyn::model::Limits;
use excavator_dyn::pipeline::{self, Control, Outcome};
use proptest::prelude::*;
use serde_json::{json, Value};

fn matrices(m: Value, f: Value, k: Value, initial: Value) -> Value {
    json!({
        "model": {"kind": "matrices", "coordinates": ["x1", "x2"], "M": m, "F": f, "K": k},
        "initial": initial,
        "sampling": {"t_end_s": 1.0, "interval_s": 0.01},
    })
}

fn refused_at(doc: &Value) -> Vec<String> {
    match pipeline::prepare_bytes(doc.to_string().as_bytes(), &Limits::default()) {
        Ok(_) => panic!("accepted {doc}"),
        Err(e) => e.violations().into_iter().map(|v| v.pointer).collect(),
    }
}

fn eye() -> Value {
    json!([[1, 0], [0, 1]])
}

#[test]
fn finite_but_absurd_inputs_are_refused_with_their_pointer() {
    let rest = json!({});
    let ic = json!({"velocity": {"x1": 1e150}});
    let k = json!([[40, -10], [-10, 20]]);
    let f = json!([[0.4, 0], [0, 0.3]]);
    assert_eq!(
        refused_at(&matrices(eye(), f.clone(), k.clone(), ic)),
        ["/initial/velocity/x1"]
    );
    assert_eq!(
        refused_at(&matrices(
            eye(),
            f.clone(),
            json!([[1e300, 0], [0, 1]]),
            rest.clone()
        )),
        ["/model/K/0/0"]
    );
    assert_eq!(
        refused_at(&matrices(
            json!([[1, 1], [1, 1.000000000000001]]),
            f.clone(),
            k.clone(),
            rest.clone()
        )),
        ["/model/M"]
    );
    assert_eq!(
        refused_at(&matrices(
            json!([[5e-324, 0], [0, 5e-324]]),
            f.clone(),
            k.clone(),
            rest.clone()
        )),
        ["/model/M"]
    );
    // The excavator: a bucket of 5e-324 kg.
    let mut x: Value = serde_json::to_value(
        excavator_dyn::examples::by_name("excavator-16t-80c").expect("example"),
    )
    .unwrap();
    x["model"]["members"][4]["mass_kg"] = json!(5e-324);
    assert_eq!(refused_at(&x), ["/model/members/4/mass_kg"]);
}

fn measurement(extra: Value, csv: &str) -> Result<(), Vec<String>> {
    let mut doc = json!({ "csv": csv });
    if let (Value::Object(d), Value::Object(e)) = (&mut doc, extra) {
        d.extend(e);
    }
    PreparedMeasurement::parse(doc.to_string().as_bytes(), &Limits::default())
        .map(|_| ())
        .map_err(|e| e.violations().into_iter().map(|v| v.pointer).collect())
}

#[test]
fn absurd_measurements_are_refused() {
    let mut csv = String::from("t,c1,c3\n");
    for k in 0..50 {
        let t = k as f64 * 0.01;
        csv.push_str(&format!("{t},{},{}\n", 1e-4 * t.cos(), 2.654));
    }
    assert!(measurement(json!({}), &csv).is_ok());
    let err = measurement(json!({"sensor": {"a1_m": 1e308}}), &csv).unwrap_err();
    assert_eq!(err, ["/sensor/a1_m"]);
    let spaced = "t,c1,c3\n0,0,2.654\n1e308,0,2.654\n";
    let err = measurement(json!({}), spaced).unwrap_err();
    assert!(err.iter().any(|p| p.starts_with("/series/t")), "{err:?}");
}

/// A 2-DOF system drawn over the accepted magnitudes: a scale s of the whole machine
/// (10⁻³ … 10⁹, so entries reach the bounds), natural frequencies 10⁻¹ … 10³ rad/s, any
/// damping, initial conditions up to ±10, with the exact solution only or a direct method
/// beside it. (BDF once failed at its first step here for a heavy machine, m = 100 kg
/// against K = 4e6 N/m: diffsol started from f(y0) as if it were ẏ; the start now uses
/// M⁻¹ f(y0), see `tests/solutions.rs`.)
fn system() -> impl Strategy<Value = Value> {
    (
        prop_oneof![Just("none"), Just("bdf"), Just("tr-bdf2")],
        0.0f64..1.0,
        (0.5f64..2.0, 0.5f64..2.0),
        (-0.9f64..0.9, -0.9f64..0.9),
        (0.0f64..1.0, 0.0f64..1.0),
        (0.0f64..1.5, -0.5f64..0.5),
        (-6.0f64..1.0, -6.0f64..1.0, any::<bool>()),
    )
        .prop_map(
            |(method, u, (m1, m2), (cm, ck), (u1, u2), (zeta, cf), (q, v, neg))| {
                let (scale, (w_lo, w_hi)) = (-3.0 + 12.0 * u, (-1.0, 3.0));
                let s = 10f64.powf(scale);
                let (m1, m2) = (m1 * s, m2 * s);
                let mc = cm * (m1 * m2).sqrt() * 0.5;
                let (w1, w2) = (w_lo + (w_hi - w_lo) * u1, w_lo + (w_hi - w_lo) * u2);
                let k1 = m1 * 10f64.powf(w1).powi(2);
                let k2 = m2 * 10f64.powf(w2).powi(2);
                let kc = ck * (k1 * k2).sqrt() * 0.5;
                let f1 = 2.0 * zeta * (k1 * m1).sqrt();
                let f2 = 2.0 * zeta * (k2 * m2).sqrt();
                let fc = cf * (f1 * f2).sqrt() * 0.5;
                let sign = if neg { -1.0 } else { 1.0 };
                json!({
                    "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
                              "M": [[m1, mc], [mc, m2]],
                              "F": [[f1, fc], [fc, f2]],
                              "K": [[k1, kc], [kc, k2]]},
                    "initial": {"displacement": {"x1": sign * 10f64.powf(q)},
                                "velocity": {"x2": 10f64.powf(v)}},
                    "sampling": {"t_end_s": 1.0, "interval_s": 0.01},
                    "direct": {"method": method},
                })
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    #[test]
    fn accepted_requests_run_to_their_summary(doc in system()) {
        let bytes = doc.to_string();
        if let Ok(prepared) = pipeline::prepare_bytes(bytes.as_bytes(), &Limits::default()) {
            let (events, outcome) = pipeline::collect(&prepared, &Control::unlimited());
            let error = events.iter().find_map(|e| match e {
                Event::Error(e) => Some(format!("{}: {}", e.kind, e.detail)),
                _ => None,
            });
            prop_assert!(error.is_none(), "{:?} for {}", error, bytes);
            prop_assert!(matches!(outcome, Outcome::Completed { .. }), "{:?}", outcome);
            prop_assert!(matches!(events.last(), Some(Event::Summary(_))));
        }
    }
}
