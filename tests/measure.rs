//! Measured runs (paper §4.2, eq. 20): a synthetic measurement made from a simulated
//! response of the default machine — sensor noise and offsets added — is reconstructed, and
//! its period and damping time come back within 5 % of the simulation's.

mod common;

use common::*;
use excavator_dyn::assembly::kinematics::Chain;
use excavator_dyn::events::Event;
use excavator_dyn::examples::default_request;
use excavator_dyn::measure::{
    theta0_from_c1, theta1_from_c1, MeasureEvent, PreparedMeasurement, SensorGeometry, Series,
};
use excavator_dyn::model::{DirectMethod, Limits, Model};
use std::collections::BTreeMap;
use std::ops::ControlFlow;

/// A deterministic, roughly Gaussian noise source (sum of uniforms; fixed seed).
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> f64 {
        let mut s = 0.0;
        for _ in 0..4 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            s += (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        s
    }
}

struct Synthetic {
    series: Series,
    simulated: BTreeMap<String, excavator_dyn::events::CoordinateSummary>,
}

/// c1 = θ0 (a1 = 0: sensor above the centre) + 2 mm offset + noise, c3 = the boom cylinder
/// length at θ3 + noise; noise at 0.2 % of each signal's peak. (Not c4: the stick cylinder
/// sits at 1 % of its stroke at the pose and the simulated θ4 swing would bottom it out.)
fn synthetic() -> Synthetic {
    let mut req = default_request(80.0);
    req.direct.method = DirectMethod::None;
    let Model::Excavator(model) = &req.model else {
        unreachable!()
    };
    let chain = Chain::new(model);
    let (events, _) = run_request(req.clone());
    let s = summary(&events).coordinates.clone();
    let mut noise = Noise(20180404);
    let (mut t, mut c1, mut c3) = (vec![], vec![], vec![]);
    let peak_c3 = s["theta3"].peak * 0.54; // ≈ i_c3 · θ3 peak [m]
    for e in &events {
        if let Event::Sample(x) = e {
            t.push(x.t);
            c1.push(x.exact[0] + 0.002 + 0.002 * s["theta0"].peak * noise.next());
            let mut q = [0.0; 6];
            q[3] = x.exact[3];
            c3.push(chain.cylinder_length(0, &q).unwrap() + 0.002 * peak_c3 * noise.next());
        }
    }
    let channels = BTreeMap::from([("c1".into(), c1), ("c3".into(), c3)]);
    Synthetic {
        series: Series { t, channels },
        simulated: s,
    }
}

fn reconstruct(series: Series) -> Vec<MeasureEvent> {
    let m = PreparedMeasurement::new(
        series,
        None,
        None,
        SensorGeometry::default(),
        true,
        &Limits::default(),
    )
    .expect("valid measurement");
    let mut out = Vec::new();
    m.run(&mut |e| {
        out.push(e);
        ControlFlow::Continue(())
    });
    out
}

#[test]
fn synthetic_measurement_recovers_period_and_damping_time() {
    let syn = synthetic();
    let n = syn.series.t.len();
    let events = reconstruct(syn.series);
    assert_eq!(events.len(), n + 2, "header, one sample per row, summary");
    let MeasureEvent::Summary(sum) = events.last().unwrap() else {
        panic!("no summary")
    };
    for name in ["theta0", "theta3"] {
        let m = &sum.coordinates[name];
        let s = &syn.simulated[name];
        let (pm, ps) = (m.period_s.expect("oscillates"), s.period_s.unwrap());
        assert!((pm / ps - 1.0).abs() < 0.05, "{name}: period {pm} vs {ps}");
        let (dm, ds) = (m.damping_time_s, s.damping_time_s.expect("damped"));
        assert!(
            (dm / ds - 1.0).abs() < 0.05,
            "{name}: damping time {dm} vs {ds}"
        );
        let z = m.damping_ratio.expect("decays");
        assert!(z > 0.02 && z < 0.08, "{name}: ζ = {z}");
    }
    // The 2 mm sensor offset is found as the rest value and removed.
    assert!((sum.coordinates["theta0"].rest_value - 0.002).abs() < 1e-5);
    // The side-by-side simulation is the same machine: ratios near 1.
    let cmp = sum.comparison.as_ref().expect("simulate = true");
    let r = cmp.ratios["theta3"]["period_s"];
    assert!((r - 1.0).abs() < 0.05, "ratio {r}");
}

#[test]
fn bad_data_is_refused_with_row_and_column() {
    let syn = synthetic();
    let mut s = syn.series.clone();
    s.channels.get_mut("c3").unwrap()[7] = 5.0; // beyond the boom cylinder's 2.813 m stroke
    let err = PreparedMeasurement::new(
        s,
        None,
        None,
        SensorGeometry::default(),
        false,
        &Limits::default(),
    )
    .err()
    .expect("refused");
    let v = err.violations();
    assert_eq!(v[0].pointer, "/series/7/c3");
    assert!(v[0].detail.contains("outside the stroke"), "{v:?}");

    for (body, pointer, reason) in [
        (r#"{"series": {"c1": [0, 1]}}"#, "/series/t", "time column"),
        (
            r#"{"series": {"t": [0, 0.1, 0.1], "c1": [0, 1, 2]}}"#,
            "/series/2/t",
            "time must increase",
        ),
        (
            r#"{"series": {"t": [0, 0.1], "c9": [0, 1]}}"#,
            "/series/c9",
            "unknown channel",
        ),
        (
            r#"{"series": {"t": [0, 0.1], "c1": [0]}}"#,
            "/series/c1",
            "has 1 values",
        ),
        (
            r#"{"csv": "t,c1\n0,0\n0.1,abc\n"}"#,
            "/csv/1/c1",
            "row 1, column c1",
        ),
        (
            r#"{"csv": "t,c1\n0,0\n0.1,NaN\n"}"#,
            "/csv/1/c1",
            "not finite",
        ),
        (
            r#"{"machine": "crane", "csv": "t,c1\n0,0\n0.1,0\n"}"#,
            "/machine",
            "no embedded machine",
        ),
    ] {
        let err = PreparedMeasurement::parse(body.as_bytes(), &Limits::default())
            .err()
            .unwrap_or_else(|| panic!("{body} accepted"));
        let v = err.violations();
        assert!(
            v.iter()
                .any(|x| x.pointer == pointer && x.detail.contains(reason)),
            "{body}: expected {pointer} …{reason}…, got {v:?}"
        );
    }
}

#[test]
fn cli_measure_reads_csv_and_writes_the_contract() {
    let syn = synthetic();
    let mut csv = String::from("t,c1,c3\n");
    for i in 0..syn.series.t.len() {
        csv.push_str(&format!(
            "{},{},{}\n",
            syn.series.t[i], syn.series.channels["c1"][i], syn.series.channels["c3"][i]
        ));
    }
    let dir = std::env::temp_dir().join(format!("excavator-dyn-measure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.csv");
    std::fs::write(&path, csv).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_excavator-dyn"))
        .args([
            "measure",
            path.to_str().unwrap(),
            "--sensor-a1",
            "0",
            "--footprint-length",
            "3.16",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let sample = &lines[1];
    assert_eq!(sample["event"], "sample");
    for k in ["theta0", "theta1", "theta3"] {
        assert!(sample["theta"][k].is_number(), "{sample}");
    }
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "summary");
    for k in ["period_s", "damping_ratio", "damping_time_s", "peak"] {
        assert!(last["coordinates"]["theta3"].get(k).is_some(), "{last}");
    }
}

/// Eq. 20 against the rigid-body geometry it comes from (docs/model.md §8), not against its
/// own formula: the undercarriage, a rigid footprint of length L, tilts by α about the end
/// that stays on the ground — the end at −L/2 when the sensor's side rises (c1 ≥ 0), the end
/// at +L/2 when it sinks (c1 ≤ 0). The sensor at a1 reads the height of the tilted
/// footprint above its position, c1 = (a1 − x_pivot)·tan α; θ1 must come back as −α (the
/// paper's sign, the same on both branches), and θ0 as the height of the centre,
/// −x_pivot·tan α.
#[test]
fn eq20_inverts_the_tilt_of_a_rigid_footprint() {
    let footprint = 3.16;
    for a1 in [0.0, 0.5, -0.8] {
        for alpha in [1e-4, 2e-3, 0.02] {
            for (pivot, rises) in [(-footprint / 2.0, true), (footprint / 2.0, false)] {
                let height = |x: f64| (x - pivot) * f64::tan(alpha);
                let c1 = height(a1);
                assert_eq!(c1 > 0.0, rises, "a1 {a1}, α {alpha}");
                let theta1 = theta1_from_c1(c1, a1, footprint);
                assert!(
                    (theta1 + alpha).abs() <= 1e-12 * alpha,
                    "a1 {a1}, α {alpha}, pivot {pivot}: θ1 = {theta1}"
                );
                let theta0 = theta0_from_c1(c1, theta1, a1);
                let centre = height(0.0);
                assert!(
                    (theta0 - centre).abs() <= 1e-12 * centre.abs(),
                    "a1 {a1}, α {alpha}, pivot {pivot}: θ0 = {theta0}, centre at {centre}"
                );
            }
        }
    }
    // At rest both branches give 0.
    assert_eq!(theta1_from_c1(0.0, 0.5, footprint), 0.0);
}
