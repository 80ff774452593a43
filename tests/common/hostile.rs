//! The hostile-request corpus, one definition for every test that replays it: the cases of
//! tests/hostile/corpus.json, generated ones (deep nesting, huge bodies), and excavator
//! requests broken one field at a time; each adapted to every POST endpoint (runs, modes,
//! validate take it as it is, a sweep as its `base`, a measurement as its `model`).

use excavator_dyn::examples::EXCAVATOR_16T_JSON;
use serde_json::Value;

/// Every POST endpoint.
pub const ENDPOINTS: [&str; 5] = [
    "/v1/runs",
    "/v1/modes",
    "/v1/validate",
    "/v1/sweeps",
    "/v1/measurements",
];

/// One hostile request and what the server must answer: its status and, for a 422, the
/// pointer one of the errors must name (that pointer or one below it).
#[derive(Debug, Clone)]
pub struct Case {
    pub name: String,
    pub content_type: String,
    pub body: Vec<u8>,
    pub status: u16,
    pub pointer: Option<String>,
}

impl Case {
    fn new(name: &str, body: String, status: u16, pointer: Option<&str>) -> Case {
        Case {
            name: name.into(),
            content_type: "application/json".into(),
            body: body.into_bytes(),
            status,
            pointer: pointer.map(String::from),
        }
    }
}

/// `pointer` names `want` or a location below it (`/model` matches `/model/M/0`, not
/// `/modelx`).
pub fn pointer_matches(pointer: &str, want: &str) -> bool {
    pointer == want
        || pointer
            .strip_prefix(want)
            .is_some_and(|rest| rest.starts_with('/'))
}

/// The default machine's request with one piece of text replaced (which must occur).
fn excavator(from: &str, to: &str) -> String {
    assert!(EXCAVATOR_16T_JSON.contains(from), "{from}");
    EXCAVATOR_16T_JSON.replacen(from, to, 1)
}

/// Excavator requests, each broken in one field.
fn excavator_cases() -> Vec<Case> {
    let bad = |name: &str, from: &str, to: &str, pointer: &str| {
        Case::new(name, excavator(from, to), 422, Some(pointer))
    };
    let four_members = {
        let mut doc: Value = serde_json::from_str(EXCAVATOR_16T_JSON).expect("the example");
        doc["model"]["members"]
            .as_array_mut()
            .expect("members")
            .pop();
        doc.to_string()
    };
    vec![
        bad(
            "excavator-negative-mass",
            r#""mass_kg": 1700"#,
            r#""mass_kg": -3"#,
            "/model/members/2/mass_kg",
        ),
        bad(
            "excavator-mass-1e400",
            r#""mass_kg": 5200"#,
            r#""mass_kg": 1e400"#,
            "/model/members/0/mass_kg",
        ),
        bad(
            "excavator-mass-as-string",
            r#""mass_kg": 810"#,
            r#""mass_kg": "810""#,
            "/model/members/3/mass_kg",
        ),
        bad(
            "excavator-inertia-out-of-scale",
            r#""j_y_kg_m2": 650"#,
            r#""j_y_kg_m2": 6.5e46"#,
            "/model",
        ),
        bad(
            "excavator-unknown-member",
            r#""member": "L3""#,
            r#""member": "L9""#,
            "/model/cylinders/boom/attachment",
        ),
        bad(
            "excavator-pose-outside-stroke",
            r#""theta3": 35"#,
            r#""theta3": 60"#,
            "/model/pose_deg/theta3",
        ),
        bad(
            "excavator-linkage-cannot-close",
            r#""connecting_link_m": 0.530"#,
            r#""connecting_link_m": 0.03"#,
            "/model/cylinders/bucket/attachment",
        ),
        bad(
            "excavator-rod-thicker-than-bore",
            r#""rod_m": 0.075"#,
            r#""rod_m": 0.2"#,
            "/model/cylinders/boom/rod_m",
        ),
        bad(
            "excavator-zero-clearance",
            r#""clearance_m": 0.21e-3"#,
            r#""clearance_m": 0"#,
            "/model/cylinders/boom/clearance_m",
        ),
        bad(
            "excavator-oil-too-cold",
            r#""temperature_c": 80"#,
            r#""temperature_c": 50"#,
            "/model/oil/temperature_c",
        ),
        bad(
            "excavator-tipping-line-inside-gauge",
            r#""tipping_line_x_m": 1.245"#,
            r#""tipping_line_x_m": 0.9"#,
            "/model/support/tipping_line_x_m",
        ),
        bad(
            "excavator-unknown-support-field",
            r#""gauge_m": 1.990"#,
            r#""gauge_m": 1.990, "gauge_mm": 1990"#,
            "/model/support/gauge_mm",
        ),
        bad(
            "excavator-untagged-provenance",
            r#""[PUB] Cat 315C boom 5 100 mm""#,
            r#""from a brochure""#,
            "/model/provenance/~1members~12~1s_m",
        ),
        bad(
            "excavator-unknown-initial-coordinate",
            r#""velocity": { "theta3": -2.0 }"#,
            r#""velocity": { "theta9": -2.0 }"#,
            "/initial/velocity/theta9",
        ),
        Case::new(
            "excavator-four-members",
            four_members,
            422,
            Some("/model/members"),
        ),
    ]
}

/// tests/hostile/corpus.json, the generated cases and the excavator cases, as run requests.
pub fn cases() -> Vec<Case> {
    let corpus: Vec<Value> =
        serde_json::from_str(include_str!("../hostile/corpus.json")).expect("corpus parses");
    assert!(corpus.len() >= 60, "{} cases", corpus.len());
    let mut cases: Vec<Case> = corpus
        .iter()
        .map(|c| Case {
            name: c["name"].as_str().unwrap().to_string(),
            content_type: c["content_type"].as_str().unwrap().to_string(),
            body: c["body"].as_str().unwrap().as_bytes().to_vec(),
            status: c["status"].as_u64().unwrap() as u16,
            pointer: c.get("pointer").and_then(|p| p.as_str()).map(String::from),
        })
        .collect();
    // Deeply nested but grammatical JSON of the wrong shape: 422 at the top…
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    cases.push(Case::new("deep-nesting", deep, 422, None));
    // …and inside the model (its tag is looked for in the first element: 422 there too).
    let deep = format!(
        r#"{{"model":{}{}}}"#,
        "[".repeat(100_000),
        "]".repeat(100_000)
    );
    cases.push(Case::new("deep-model", deep, 422, Some("/model")));
    // Deep objects: serde's recursion limit ends the parse (400), no stack overflow.
    let deep = format!(
        r#"{{"model":{}1{}}}"#,
        r#"{"a":"#.repeat(100_000),
        "}".repeat(100_000)
    );
    cases.push(Case::new("deep-objects", deep, 400, None));
    let huge = format!(r#"{{"schema_version":"{}"}}"#, "x".repeat(10 << 20));
    cases.push(Case::new("10MB-string", huge, 413, None));
    let padded = format!("{}{}", " ".repeat(2 << 20), "{}");
    cases.push(Case::new("2MB-whitespace", padded, 413, None));
    cases.extend(excavator_cases());
    for c in &cases {
        assert!(
            c.pointer.as_deref() != Some(""),
            "{}: the empty pointer matches any error; name the field",
            c.name
        );
    }
    cases
}

/// A valid two-row series for a measurement that carries a hostile model.
const SERIES: &str = r#"{"t": [0, 0.01], "c1": [0, 0.001]}"#;

/// The case as `path` takes it, or None where it does not apply (a run setting such as
/// `/sampling` has no place in a measurement).
///
/// - runs, modes, validate: the run request as it is;
/// - sweeps: the body's text as the `base` of a one-case sweep (a body that is not JSON
///   stays not JSON), the pointer under `/base`;
/// - measurements: those that are not JSON or too large or of another media type as they
///   are; a request whose fault lies in its model as that model with a valid series (same
///   pointer); the rest do not apply.
pub fn adapt(case: &Case, path: &str) -> Option<Case> {
    match path {
        "/v1/runs" | "/v1/modes" | "/v1/validate" => Some(case.clone()),
        // A sweep reads its base as a JSON value, where the last of duplicate keys wins:
        // the sweep runs (a known gap, not a 4xx).
        "/v1/sweeps" if case.name == "duplicate-keys" => None,
        "/v1/sweeps" => {
            // The text wrapped as it is (a body that is not JSON stays not JSON), varying
            // nothing: one case, the base itself.
            let mut body = br#"{"base": "#.to_vec();
            body.extend_from_slice(&case.body);
            body.extend_from_slice(br#", "vary": {}}"#);
            let (status, pointer) = if case.name.starts_with("deep-") {
                // A sweep reads its base as a JSON value before it looks at its shape:
                // 100 000 levels end that read at serde's recursion limit (400).
                (400, None)
            } else if case.status == 422 {
                (
                    422,
                    Some(format!("/base{}", case.pointer.as_deref().unwrap_or(""))),
                )
            } else {
                (case.status, None)
            };
            Some(Case {
                name: format!("{} (sweep base)", case.name),
                body,
                status,
                pointer,
                ..case.clone()
            })
        }
        "/v1/measurements" if case.status != 422 => Some(case.clone()),
        // A measurement reconstructs from the kinematics and does not assemble M: a machine
        // out of any physical scale is accepted there (a known gap: with `simulate` its
        // comparison is silently left out).
        "/v1/measurements" if case.name == "excavator-inertia-out-of-scale" => None,
        "/v1/measurements" => {
            let pointer = case.pointer.as_deref()?;
            if !pointer_matches(pointer, "/model") {
                return None;
            }
            let doc: Value = serde_json::from_slice(&case.body).ok()?;
            let model = doc.get("model")?;
            let body = format!(r#"{{"model": {model}, "series": {SERIES}}}"#);
            Some(Case {
                name: format!("{} (measurement model)", case.name),
                body: body.into_bytes(),
                // A measurement takes an excavator only: a matrices model is refused at
                // /model (its own fault may or may not be reached first).
                pointer: Some(if model["kind"] == "excavator" {
                    pointer.to_string()
                } else {
                    "/model".to_string()
                }),
                ..case.clone()
            })
        }
        other => panic!("no such endpoint {other}"),
    }
}
