//! The run event stream end to end: order, fields clients rely on, validation of the
//! matrices model and the run settings, criteria and the CLI's exit codes.

mod common;

use common::*;
use excavator_dyn::events::Event;
use excavator_dyn::pipeline::Outcome;
use std::io::Write;
use std::process::{Command, Stdio};

#[test]
fn events_come_in_the_documented_order() {
    let (events, outcome) = run_json(TWO_DOF);
    assert_eq!(outcome, Outcome::Completed { verdict: None });
    let names: Vec<&str> = events.iter().map(|e| e.name()).collect();
    assert_eq!(&names[..4], ["run", "system", "modes", "static"]);
    assert_eq!(names.last(), Some(&"summary"));
    let samples = names.iter().filter(|n| **n == "sample").count();
    // 5 s at 0.01 s: 501 samples, t = 0 and t = 5 included.
    assert_eq!(samples, 501);
    assert!(names[4..names.len() - 1].iter().all(|n| *n == "sample"));
}

#[test]
fn fields_clients_rely_on_are_present() {
    let (events, _) = run_json(TWO_DOF);
    let json: Vec<serde_json::Value> = events
        .iter()
        .map(|e| serde_json::to_value(e).expect("serializes"))
        .collect();
    let run = &json[0];
    assert_eq!(run["event"], "run");
    assert_eq!(run["schema_version"], excavator_dyn::SCHEMA_VERSION);
    assert!(run["request_hash"].as_str().unwrap().starts_with("sha256:"));
    let modes = &json[2];
    let c0 = &modes["complex"][0];
    for key in [
        "re",
        "im",
        "frequency_hz",
        "damping_ratio",
        "dominant_coordinate",
    ] {
        assert!(
            c0.get(key).is_some(),
            "modes.complex[0].{key} missing: {c0}"
        );
    }
    let s = &json[4];
    assert_eq!(s["event"], "sample");
    assert_eq!(s["t"], 0.0);
    assert_eq!(s["exact"].as_array().unwrap().len(), 2);
    assert_eq!(s["direct"].as_array().unwrap().len(), 2);
    let sum = json.last().unwrap();
    assert!(sum["crosscheck"]["max_rel_diff"].as_f64().unwrap() < 1e-4);
    for key in ["peak", "peak_time_s", "rms", "period_s", "damping_time_s"] {
        assert!(
            sum["coordinates"]["x1"].get(key).is_some(),
            "summary.coordinates.x1.{key} missing"
        );
    }
}

#[test]
fn first_sample_is_the_initial_state_and_peak_is_consistent() {
    let (events, _) = run_json(TWO_DOF);
    let first = events
        .iter()
        .find_map(|e| match e {
            Event::Sample(s) => Some(s),
            _ => None,
        })
        .unwrap();
    assert!((first.exact[0] - 0.01).abs() < 1e-12, "{:?}", first.exact);
    assert!(first.exact[1].abs() < 1e-12);
    let s = summary(&events);
    // Released from rest at 0.01, the peak of x1 is its initial value (the system only loses energy).
    assert!((s.coordinates["x1"].peak - 0.01).abs() < 1e-9);
    assert_eq!(s.coordinates["x1"].peak_time_s, 0.0);
}

#[test]
fn matrices_validation_names_pointer_and_reason() {
    let cases: &[(&str, &str, &str)] = &[
        (
            r#"{"model":{"kind":"matrices","coordinates":["a","b"],"M":[[1,0],[0,1]],"F":[[0,0],[0,0]],"K":[[1,0]]}}"#,
            "/model/K",
            "must have 2 rows",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a","b"],"M":[[1,0],[0,1]],"F":[[0,0],[0]],"K":[[1,0],[0,1]]}}"#,
            "/model/F/1",
            "must have 2 entries",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a","b"],"M":[[1,0],[0,-1]],"F":[[0,0],[0,0]],"K":[[1,0],[0,1]]}}"#,
            "/model/M",
            "positive definite",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a","b"],"M":[[1,0.5],[0,1]],"F":[[0,0],[0,0]],"K":[[1,0],[0,1]]}}"#,
            "/model/M/0/1",
            "symmetric",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]},"initial":{"velocity":{"b":1}}}"#,
            "/initial/velocity/b",
            "unknown coordinate",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]},"sampling":{"t_end_s":0}}"#,
            "/sampling/t_end_s",
            "must be positive",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]},"sampling":{"t_end_s":-1}}"#,
            "/sampling/t_end_s",
            "must be positive",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]},"sampling":{"t_end_s":3000,"interval_s":0.00001}}"#,
            "/sampling",
            "max_samples",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a","a"],"M":[[1,0],[0,1]],"F":[[0,0],[0,0]],"K":[[1,0],[0,1]]}}"#,
            "/model/coordinates/1",
            "duplicate",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]],"extra":1}}"#,
            "/model/extra",
            "unknown field `extra`",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[["x"]]}}"#,
            "/model/K/0/0",
            "invalid type",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1e400]]}}"#,
            "/model/K/0/0",
            "number out of range",
        ),
        (
            r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[0]],"K":[[1]]},"direct":{"method":"rk4"}}"#,
            "/direct/method",
            "unknown variant",
        ),
    ];
    for (json, pointer, reason) in cases {
        let v = violations(json);
        assert!(
            v.iter().any(|(p, d)| p == pointer && d.contains(reason)),
            "expected {pointer}: …{reason}… for {json}, got {v:?}"
        );
    }
}

#[test]
fn nan_spelled_as_a_string_is_a_type_error() {
    let v = violations(
        r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[["NaN"]],"F":[[0]],"K":[[1]]}}"#,
    );
    assert_eq!(v[0].0, "/model/M/0/0");
}

#[test]
fn unstable_system_is_reported_not_hidden() {
    // Negative damping: Re λ > 0; the run completes and says so.
    let json = r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[1]],"F":[[-0.2]],"K":[[4]]},
                   "initial":{"displacement":{"a":1}},"sampling":{"t_end_s":2,"interval_s":0.01},
                   "criteria":{"require_stable":true}}"#;
    let (events, outcome) = run_json(json);
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(false)
        }
    );
    let modes = events
        .iter()
        .find_map(|e| match e {
            Event::Modes(m) => Some(m),
            _ => None,
        })
        .unwrap();
    assert!(!modes.stable);
    assert!(modes.complex[0].mode.re > 0.0);
}

#[test]
fn criteria_verdict_lists_each_criterion() {
    let mut req: serde_json::Value = serde_json::from_str(TWO_DOF).unwrap();
    req["criteria"] =
        serde_json::json!({"max_crosscheck_rel_diff": 1e-3, "max_damping_time_s": 0.5});
    let (events, outcome) = run_json(&req.to_string());
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(false)
        }
    );
    let v = summary(&events).verdict.as_ref().unwrap();
    assert_eq!(v.criteria.len(), 2);
    let by = |n: &str| v.criteria.iter().find(|c| c.name == n).unwrap();
    assert!(by("max_crosscheck_rel_diff").passed);
    // ζ ≈ 0.03 at ~1 Hz decays over several seconds: 0.5 s cannot pass. Within this 5 s
    // run it is not damped at all, so there is no damping time to report (null).
    assert!(!by("max_damping_time_s").passed);
    assert_eq!(by("max_damping_time_s").value, None);
}

fn cli(args: &[&str], stdin: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_excavator-dyn"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("binary runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn cli_run_streams_ndjson_and_exits_zero() {
    let (code, out, _) = cli(&["run", "-"], TWO_DOF);
    assert_eq!(code, 0);
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).expect("each line is JSON"))
        .collect();
    assert_eq!(lines[0]["event"], "run");
    assert_eq!(lines.last().unwrap()["event"], "summary");
    // `progress` lines come only from a stage that runs 0.5 s (a loaded machine).
    let events = lines.iter().filter(|l| l["event"] != "progress").count();
    assert_eq!(events, 4 + 501 + 1);
}

#[test]
fn cli_invalid_input_exits_two_with_problem_on_stderr() {
    let (code, out, err) = cli(&["run", "-"], r#"{"model":{"kind":"matrices"}"#);
    assert_eq!(code, 2);
    assert!(out.is_empty(), "nothing on stdout: {out}");
    let p: serde_json::Value = serde_json::from_str(&err).expect("problem JSON");
    assert_eq!(p["status"], 400);
    assert!(p["line"].as_u64().is_some());

    let (code, out, err) = cli(
        &["run", "-"],
        r#"{"model":{"kind":"matrices","coordinates":["a"],"M":[[0]],"F":[[0]],"K":[[1]]}}"#,
    );
    assert_eq!(code, 2);
    assert!(out.is_empty());
    let p: serde_json::Value = serde_json::from_str(&err).expect("problem JSON");
    assert_eq!(p["status"], 422);
    assert_eq!(p["errors"][0]["pointer"], "/model/M");
}

#[test]
fn cli_failed_criterion_exits_three() {
    let mut req: serde_json::Value = serde_json::from_str(TWO_DOF).unwrap();
    req["criteria"] = serde_json::json!({"max_damping_time_s": 0.1});
    let (code, out, _) = cli(&["run", "-"], &req.to_string());
    assert_eq!(code, 3);
    let last: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(last["verdict"]["passed"], false);
}

#[test]
fn cli_validate_and_modes() {
    let (code, _, _) = cli(&["validate", "-"], TWO_DOF);
    assert_eq!(code, 0);
    let (code, out, _) = cli(&["modes", "-"], TWO_DOF);
    assert_eq!(code, 0);
    let names: Vec<String> = out
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["event"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect();
    assert_eq!(names, ["run", "system", "modes", "static"]);
}

/// A stiff system (a 16 kHz mode beside a 0.16 Hz one): BDF at rtol 1e-8 must resolve the
/// fast oscillation and reaches the step limit (1 000 000) about 0.49 s into the run. The
/// stream carries every sample up to there, then the `error` event; the CLI exits 1.
#[test]
fn cli_run_that_fails_mid_stream_exits_one() {
    let stiff = r#"{"model": {"kind": "matrices", "coordinates": ["slow", "fast"],
        "M": [[1, 0], [0, 1]], "F": [[0.01, 0], [0, 0]], "K": [[1, -0.5], [-0.5, 1e10]]},
      "initial": {"displacement": {"slow": 0.01, "fast": 0.001}},
      "sampling": {"t_end_s": 10, "interval_s": 0.01}}"#;
    let (code, out, _) = cli(&["run", "-"], stiff);
    assert_eq!(code, 1);
    // The long sample loop also carries `progress` lines: the events are the rest.
    let lines: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).expect("each line is JSON"))
        .filter(|l| l["event"] != "progress")
        .collect();
    let names: Vec<&str> = lines.iter().map(|l| l["event"].as_str().unwrap()).collect();
    assert_eq!(&names[..4], ["run", "system", "modes", "static"]);
    let last = lines.last().unwrap();
    assert_eq!(last["event"], "error", "{last}");
    assert_eq!(last["kind"], "step-limit", "{last}");
    let t_fail = last["t"].as_f64().unwrap();
    assert!(
        last["detail"].as_str().unwrap().contains("1000000 steps"),
        "{last}"
    );
    // Every sample before the failure, none after, no summary.
    let times: Vec<f64> = lines[4..lines.len() - 1]
        .iter()
        .map(|l| {
            assert_eq!(l["event"], "sample");
            l["t"].as_f64().unwrap()
        })
        .collect();
    assert!(t_fail > 0.1 && t_fail < 10.0, "{t_fail}");
    assert_eq!(
        times.len(),
        (t_fail / 0.01).floor() as usize + 1,
        "{t_fail}"
    );
    assert!(times.iter().all(|&t| t <= t_fail));
}

/// A run too short for the oscillation to decay: no damping time, flagged, and a
/// `max_damping_time_s` criterion fails whatever its limit (the time is not known).
#[test]
fn a_coordinate_still_oscillating_at_the_end_is_not_damped_within_the_run() {
    // ζ ≈ 0.03: after 5 s x1 still swings at about half its peak.
    let short = TWO_DOF.replace(
        r#""sampling""#,
        r#""criteria": {"max_damping_time_s": 1000}, "sampling""#,
    );
    let (events, outcome) = run_json(&short);
    let s = summary(&events);
    let x1 = &s.coordinates["x1"];
    assert!(x1.not_damped_within_run, "{x1:?}");
    assert_eq!(x1.damping_time_s, None);
    assert_eq!(
        outcome,
        Outcome::Completed {
            verdict: Some(false)
        }
    );
    let v = s.verdict.as_ref().expect("criteria given");
    assert_eq!(v.criteria[0].name, "max_damping_time_s");
    assert_eq!(v.criteria[0].value, None);
    assert!(!v.criteria[0].passed);
    // Over 60 s the same system decays below 5 % of its peak: a time, no flag.
    let long = TWO_DOF.replace(r#""t_end_s": 5"#, r#""t_end_s": 60"#);
    let (events, _) = run_json(&long);
    let x1 = &summary(&events).coordinates["x1"];
    assert!(!x1.not_damped_within_run);
    assert!(
        x1.damping_time_s.is_some_and(|t| t > 5.0 && t < 60.0),
        "{x1:?}"
    );
}

/// The first sample is the initial state itself: exactly zero where it is zero.
#[test]
fn the_first_exact_sample_is_the_initial_state() {
    let (events, _) = run_json(TWO_DOF);
    let Some(Event::Sample(first)) = events.get(4) else {
        panic!("no first sample")
    };
    assert_eq!(first.t, 0.0);
    // q = (0.01, 0), q̇ = 0: x2 exactly 0, not round-off of the modal sum.
    assert_eq!(first.exact, vec![0.01, 0.0]);
}

/// The `static` event's geometry is the model's own chain at rest, and the samples' two
/// track reactions balance the weight: R_near + R_far = W − k_o·2θ0 − b_o·2θ̇0 (the rest
/// state: W exactly), and their difference gives the mass centre's X back
/// (R_near − R_far = W x_c / a at rest, docs/model.md §6.1).
#[test]
fn static_geometry_and_track_reactions_agree_with_the_statics() {
    let mut request: serde_json::Value =
        serde_json::from_str(excavator_dyn::examples::EXCAVATOR_16T_JSON).unwrap();
    request["sampling"] = serde_json::json!({ "t_end_s": 0.2, "interval_s": 0.01 });
    let (events, _) = run_json(&request.to_string());
    let json: Vec<serde_json::Value> = events
        .iter()
        .map(|e| serde_json::to_value(e).unwrap())
        .collect();
    let st = json.iter().find(|e| e["event"] == "static").unwrap();
    let g = &st["geometry"];
    let r = &st["reactions"];
    let w = r["weight_n"].as_f64().unwrap();
    let a = g["half_gauge_m"].as_f64().unwrap();
    let (near, far) = (
        r["near_track_n"].as_f64().unwrap(),
        r["far_track_n"].as_f64().unwrap(),
    );
    let xc = g["mass_centre_m"][0].as_f64().unwrap();
    assert!((near - far - w * xc / a).abs() <= 1e-9 * w, "{g}");
    let joints = g["joints_m"].as_array().unwrap();
    assert_eq!(joints.len(), 6, "O1 … O5 and the tip");
    assert_eq!(joints[0], serde_json::json!([0.0, 0.0]), "O1 is the origin");
    let members = request["model"]["members"].as_array().unwrap();
    for (i, pair) in joints.windows(2).enumerate() {
        let (p, q) = (&pair[0], &pair[1]);
        let len = ((q[0].as_f64().unwrap() - p[0].as_f64().unwrap()).powi(2)
            + (q[1].as_f64().unwrap() - p[1].as_f64().unwrap()).powi(2))
        .sqrt();
        let s = &members[i]["s_m"];
        let want = s[0].as_f64().unwrap().hypot(s[1].as_f64().unwrap());
        assert!(
            (len - want).abs() < 1e-12,
            "member {} length {len} vs {want}",
            i + 1
        );
    }
    assert_eq!(g["cylinders"].as_array().unwrap().len(), 3);
    assert!(
        g["cylinders"][2]["linkage_m"].is_array(),
        "the bucket four-bar"
    );
    let first = json.iter().find(|e| e["event"] == "sample").unwrap();
    let sum = first["near_track_n"].as_f64().unwrap() + first["far_track_n"].as_f64().unwrap();
    assert!(
        (sum - w).abs() <= 1e-9 * w,
        "at rest the reactions carry the weight: {sum} vs {w}"
    );
    assert!((first["near_track_n"].as_f64().unwrap() - near).abs() <= 1e-9 * w);
}

/// The direct integration runs on a thread of its own and hands its samples over in
/// chunks: the run's `direct` samples and statistics are the integrator's own, bit for bit,
/// every one in its place. On the default machine (integrated beside its analysis) and on a
/// 300-DOF chain on the partial path (integrated after it), 2001 and 501 samples in chunks
/// of at most 64.
#[test]
fn direct_samples_cross_over_from_their_thread_unchanged() {
    use excavator_dyn::pipeline;
    use excavator_dyn::solutions::direct;
    use std::ops::ControlFlow;
    let chain = {
        let n = 300;
        let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let (mut rows, mut cols, mut kv) = (vec![], vec![], vec![]);
        for i in 0..n {
            rows.push(i);
            cols.push(i);
            kv.push(2e5);
            if i + 1 < n {
                rows.extend([i, i + 1]);
                cols.extend([i + 1, i]);
                kv.extend([-1e5, -1e5]);
            }
        }
        let diag: Vec<usize> = (0..n).collect();
        serde_json::json!({
            "model": {"kind": "matrices", "coordinates": names,
                "M": {"rows": diag, "cols": diag, "values": vec![50.0; n]},
                "F": {"rows": diag, "cols": diag, "values": vec![20.0; n]},
                "K": {"rows": rows, "cols": cols, "values": kv}},
            "initial": {"velocity": {"x150": 1.0}},
            "modes": {"count": 10},
            "sampling": {"t_end_s": 0.5, "interval_s": 0.001}
        })
        .to_string()
    };
    let default_machine = String::from_utf8(
        Command::new(env!("CARGO_BIN_EXE_excavator-dyn"))
            .arg("example")
            .output()
            .expect("runs")
            .stdout,
    )
    .expect("utf-8");
    for request in [default_machine, chain] {
        let req = excavator_dyn::model::RunRequest::parse(request.as_bytes()).expect("parses");
        let prepared = pipeline::prepare(req, &Default::default()).expect("valid");
        let (events, outcome) = pipeline::collect(&prepared, &pipeline::Control::unlimited());
        assert_eq!(outcome, Outcome::Completed { verdict: None });
        let n = prepared.coordinates().len();
        let mut expected = Vec::new();
        let stats = direct::integrate(
            &prepared.assembled.system,
            &prepared.y0,
            &prepared.request.direct,
            &prepared.request.sampling,
            prepared.limits.max_steps,
            &mut |k, t, y| {
                assert_eq!(k, expected.len());
                expected.push((t, y[..n].to_vec()));
                ControlFlow::Continue(())
            },
        )
        .expect("integrates");
        let got: Vec<(f64, Vec<f64>)> = events
            .iter()
            .filter_map(|e| match e {
                Event::Sample(s) => Some((s.t, s.direct.clone().expect("direct"))),
                _ => None,
            })
            .collect();
        assert_eq!(got.len(), prepared.request.sampling.count());
        assert_eq!(got, expected, "{n} DOF");
        assert_eq!(summary(&events).solver.as_ref(), Some(&stats), "{n} DOF");
        // Its computing time, timed on its own thread, is within the run's.
        let s = summary(&events);
        assert!(
            s.timings.direct_s > 0.0 && s.timings.direct_s <= s.wall_time_s,
            "{n} DOF: direct {} s of {} s",
            s.timings.direct_s,
            s.wall_time_s
        );
    }
}
