//! `docs/request.md`: the run request's reference, generated from its JSON Schema (the
//! same one as `api/request.schema.json`), with the embedded default machine as the
//! example of every field it sets. Nothing here is written by hand beside the types: a
//! field's text is its doc comment, its range the schema's constraints, its default the
//! serde default. A test keeps the committed file current.

use serde_json::{Map, Value};
use std::collections::BTreeMap;
use std::fmt::Write;

/// Units by field-name suffix, longest first: the project names every field with its unit.
const UNITS: [(&str, &str); 22] = [
    ("_nms_per_rad", "N·m·s/rad"),
    ("_m3_per_rad", "m³/rad"),
    ("_ns_per_m", "N·s/m"),
    ("_n_per_m3", "N/m³"),
    ("_n_per_m", "N/m"),
    ("_kg_m2", "kg·m²"),
    ("_pa_s", "Pa·s"),
    ("_cst", "cSt"),
    ("_deg", "deg"),
    ("_m2", "m²"),
    ("_m3", "m³"),
    ("_kg", "kg"),
    ("_pa", "Pa"),
    ("_hz", "Hz"),
    ("_s", "s"),
    ("_m", "m"),
    ("_c", "°C"),
    ("_n", "N"),
    ("rtol", "1 (relative)"),
    ("atol", "as the coordinates (m, rad)"),
    ("damping_threshold", "1 (fraction of the peak)"),
    ("rho_inf", "1"),
];

/// Requests shown at the end of the reference: (what, JSON, whether the JSON is a fragment
/// to add to the default machine's request). The test that keeps the file current also
/// checks that each one is (or makes) a valid request.
pub const EXAMPLES: [(&str, &str, bool); 2] = [
    (
        "Any linear system as matrices, with acceptance criteria (exit code 3 from `run` when one fails)",
        r#"{
  "model": {"kind": "matrices", "coordinates": ["x1", "x2"],
            "M": [[1, 0], [0, 2]], "F": [[0.4, -0.1], [-0.1, 0.3]], "K": [[40, -10], [-10, 20]]},
  "initial": {"displacement": {"x1": 0.01}},
  "sampling": {"t_end_s": 30, "interval_s": 0.01},
  "criteria": {"require_stable": true, "max_damping_time_s": 25, "min_damping_ratio": 0.01,
               "max_crosscheck_rel_diff": 1e-5}
}"#,
        false,
    ),
    (
        "Stability criteria, added to the default machine's request (`excavator-dyn example`); with the paper's disturbance `no_lift_off` and `min_stability_margin` fail (docs/model.md §9.7)",
        r#"{
  "criteria": {"min_stability_margin": 0.2, "no_lift_off": true, "min_static_stability_ratio": 1.33}
}"#,
        true,
    ),
];

/// What validation checks beyond the schema: rules that tie one field to another or to the
/// machine's geometry, which JSON Schema cannot state. (The ranges of single fields are in
/// the tables, from the schema; the limits of the service at `GET /v1/limits`.) Each entry:
/// (where, rule). A refusal names the field's JSON pointer either way.
pub const CROSS_FIELD_RULES: [(&str, &str); 21] = [
    ("`sampling`", "`interval_s` ≤ `t_end_s`; `t_end_s` ≤ `max_t_end_s`, `interval_s` ≥ `min_interval_s` and `t_end_s / interval_s + 1` ≤ `max_samples` (the limits in force, `GET /v1/limits`)"),
    ("`direct.step_s`", "`sampling.interval_s` is a whole multiple of it; `t_end_s / step_s` ≤ `max_steps`"),
    ("`schema_version`", "`\"1.0\"` (the contract this service speaks) when given"),
    ("`initial`", "every key is one of the model's coordinates (`theta0` … `theta5`, `x1` under the `winkler` ground law; a matrices model's `coordinates`)"),
    ("`nonlinear`, `criteria.no_tipping`, `criteria.max_lift_m`", "`nonlinear` needs an excavator model; the two criteria need `nonlinear`"),
    ("`model` (matrices)", "`M`, `F` and `K` are n × n with n the number of `coordinates` (dense: n rows of n; triplets: `rows`, `cols` and `values` of one length, indices below n); M symmetric positive definite, its Cholesky pivots ≥ 1e-12 and its condition number ≤ 1e12; n ≤ `max_dofs`"),
    ("`cylinders.*`", "`rod_m` < `bore_m`; `c_min_m` < `c_max_m`; `clearance_m` < `bore_m`"),
    ("`cylinders.*.attachment`", "pins on the two members of the cylinder's joint (boom: L2, L3; stick: L3, L4; bucket: L4, L5), not both on one; `four_bar` for the bucket only, its base and guide pivot on L4 and its bucket pin on L5"),
    ("`pose_deg`", "at the pose every cylinder's pin-to-pin length lies within [`c_min_m`, `c_max_m`], a four-bar linkage closes (|GK| between the difference and the sum of its links), and each chamber holds oil (a dead volume where the piston is at a stroke end)"),
    ("`slew`", "either `displacement_m3_per_rad`, or `motor_displacement_m3_per_rad` with `gear_ratio`; exactly one of `damping_nms_per_rad` and `damping_ratio`"),
    ("`support`", "exactly one of `k_o_n_per_m`, `reaction_modulus_n_per_m3` and `soil` (the latter two need `bearing_length_m`: k_o = E_ro·A1); exactly one of `b_o_ns_per_m` and `damping_modulus_s`"),
    ("`support.tipping_line_x_m`", "at least half the gauge (not inside the near track's centreline)"),
    ("`payload.loaded_bucket.mass_kg`", "at least the empty bucket's `members/4/mass_kg`"),
    ("`oil`", "a `grade`, or both `nu40_cst` and `nu100_cst` with `nu100_cst` < `nu40_cst`, not both; `viscosity_pa_s`, or a `temperature_c` with a grade or custom viscosities; `bulk_modulus_pa`, or a `temperature_c` from 60 to 100 °C (the validity range of the bulk-modulus law)"),
    ("the assembled machine", "M, F and K finite, M's condition number ≤ 1e12 (a mass, inertia or mass-centre offset out of any physical scale is refused)"),
    ("`nonlinear` with `relief`", "each cylinder's `relief_pa` (default 34.3 MPa) above its chambers' static pressures at the pose, base pressure included"),
    ("sweeps: `vary`, `shard`", "each pointer names a field of `base`, every case is a valid run request; the number of cases ≤ `max_sweep_cases` and their cost ≤ `max_sweep_cost`; `shard.index` < `shard.count`"),
    ("measurements: `series`, `csv`", "`t` increases; every channel has as many values as `t`; the span ≤ `max_t_end_s`, the samples ≤ `max_samples`; `c3` … `c5` within their cylinder's stroke"),
    ("measurements: `sensor`", "2·`a1_m` ≠ the footprint length L; L is given when the machine has no `bearing_length_m`"),
    ("critical studies: `coordinate`", "one of the model's coordinates; without it, exactly one coordinate has a non-zero initial rate"),
    ("every request", "no duplicate keys, no array in place of an object, no unknown field; the body ≤ `max_body_bytes`"),
];

/// The reference as Markdown, from the request schema and an example request.
pub fn request_reference() -> String {
    let schema = super::openapi::request_schema();
    let example = serde_json::to_value(crate::examples::default_request(80.0))
        .expect("the embedded request serializes");
    render(&schema, &example)
}

struct Doc<'a> {
    defs: &'a Map<String, Value>,
    /// Example values by (type name, field), from the first place the type is met.
    examples: BTreeMap<(String, String), Value>,
    /// Type names in the order they are first met, root first.
    order: Vec<String>,
}

fn render(schema: &Value, example: &Value) -> String {
    let empty = Map::new();
    let defs = schema
        .get("$defs")
        .and_then(Value::as_object)
        .unwrap_or(&empty);
    let mut doc = Doc {
        defs,
        examples: BTreeMap::new(),
        order: Vec::new(),
    };
    let root = "RunRequest".to_string();
    doc.visit(&root, schema, Some(example));
    // Types the example never reaches (the other variants, payloads, criteria …).
    doc.visit_unreached(schema);

    let mut out = String::new();
    out.push_str(
        "# The run request\n\n\
         <!-- Generated from the Rust types by `src/service/reference.rs`; do not edit. \
         Regenerate with\n     UPDATE_API=1 cargo test --release --test service \
         committed_api_documents_are_current -->\n\n\
         What `POST /v1/runs`, `/v1/modes`, `/v1/validate` and `excavator-dyn run FILE` \
         take: one JSON object. Every field below is listed with its type, unit, default, \
         the range the service enforces, and, where the embedded default machine \
         (`excavator-dyn example`, `api/examples/excavator-16t.json`) sets it, that value \
         as the example. Units are SI, angles in the request in degrees; a field's name \
         ends in its unit. Unknown fields are refused. The physics behind each field is in \
         [`model.md`](model.md); the limits of the service (samples, DOFs, span, wall \
         time) are at `GET /v1/limits`. The machine-readable form is \
         `api/request.schema.json` (JSON Schema 2020-12), the same as in \
         `api/openapi.json`.\n\n",
    );
    out.push_str("Types: ");
    let links: Vec<String> = doc
        .order
        .iter()
        .map(|t| format!("[{t}](#{})", anchor(t)))
        .collect();
    out.push_str(&links.join(" · "));
    out.push_str("\n\n");
    for name in doc.order.clone() {
        let node = if name == "RunRequest" {
            schema
        } else {
            &doc.defs[&name]
        };
        doc.section(&mut out, &name, node);
    }
    out.push_str(
        "## Rules beyond the schema\n\n\
         The tables state every single field's range as the schema does \
         (`api/request.schema.json`), so a client can check those before sending. Validation \
         also checks what ties fields together or to the machine's geometry, which JSON \
         Schema cannot say; a request that breaks one gets 422 naming the field:\n\n",
    );
    for (at, rule) in CROSS_FIELD_RULES {
        let _ = writeln!(out, "- {at}: {rule}.");
    }
    out.push('\n');
    out.push_str("## Examples\n\n");
    for (what, json, _) in EXAMPLES {
        let _ = writeln!(out, "{what}:\n\n```json\n{json}\n```\n");
    }
    out
}

fn anchor(name: &str) -> String {
    name.to_lowercase()
}

fn ref_name(node: &Value) -> Option<String> {
    node.get("$ref")
        .and_then(Value::as_str)
        .and_then(|r| r.rsplit('/').next())
        .map(str::to_string)
}

impl Doc<'_> {
    /// Walk `node` (of type `name`), recording the example's values and the types met.
    fn visit(&mut self, name: &str, node: &Value, example: Option<&Value>) {
        let first = !self.order.iter().any(|n| n == name);
        if first {
            self.order.push(name.to_string());
        }
        let has_examples = self.examples.keys().any(|(t, _)| t == name);
        if let Some(props) = node.get("properties").and_then(Value::as_object) {
            for (field, sub) in props {
                let ex = example.and_then(|e| e.get(field));
                if let (Some(ex), false) = (ex, has_examples) {
                    self.examples
                        .insert((name.to_string(), field.clone()), ex.clone());
                }
                self.visit_field(sub, ex);
            }
        }
        for key in ["oneOf", "anyOf"] {
            let variants = node
                .get(key)
                .and_then(Value::as_array)
                .into_iter()
                .flatten();
            for (v, variant) in variants.enumerate() {
                if let Some(r) = ref_name(variant) {
                    self.visit_ref(&r, example);
                    continue;
                }
                // An inline variant: its fields are listed under the type, per variant.
                if let Some(props) = variant.get("properties").and_then(Value::as_object) {
                    let matches = example
                        .and_then(Value::as_object)
                        .is_some_and(|e| variant_matches(variant, e));
                    let owner = variant_owner(name, v);
                    for (field, sub) in props {
                        let ex = if matches {
                            example.and_then(|e| e.get(field))
                        } else {
                            None
                        };
                        if let Some(ex) = ex {
                            self.examples
                                .entry((owner.clone(), field.clone()))
                                .or_insert_with(|| ex.clone());
                            // `{"pins": {...}}`: the inner object's fields too.
                            if let Some(inner) = sub.get("properties").and_then(Value::as_object) {
                                for f in inner.keys() {
                                    if let Some(e) = ex.get(f) {
                                        self.examples
                                            .entry((format!("{name}/{field}"), f.clone()))
                                            .or_insert_with(|| e.clone());
                                    }
                                }
                            }
                        }
                        self.visit_field(sub, ex);
                    }
                }
            }
        }
    }

    fn visit_field(&mut self, sub: &Value, ex: Option<&Value>) {
        if let Some(r) = ref_name(sub) {
            return self.visit_ref(&r, ex);
        }
        for key in ["anyOf", "oneOf", "allOf"] {
            for v in sub.get(key).and_then(Value::as_array).into_iter().flatten() {
                self.visit_field(v, ex);
            }
        }
        if let Some(items) = sub.get("items") {
            let first = ex.and_then(Value::as_array).and_then(|a| a.first());
            self.visit_field(items, first);
        }
        if let Some(add) = sub.get("additionalProperties").filter(|a| a.is_object()) {
            let first = ex
                .and_then(Value::as_object)
                .and_then(|o| o.values().next());
            self.visit_field(add, first);
        }
        if sub.get("properties").is_some() {
            // An inline object: walk it for the types it refers to.
            if let Some(props) = sub.get("properties").and_then(Value::as_object) {
                for (f, s) in props {
                    self.visit_field(s, ex.and_then(|e| e.get(f)));
                }
            }
        }
    }

    fn visit_ref(&mut self, name: &str, ex: Option<&Value>) {
        if let Some(def) = self.defs.get(name).cloned() {
            let seen = self.order.iter().any(|n| n == name);
            if !seen || (ex.is_some() && !self.examples.keys().any(|(t, _)| t == name)) {
                self.visit(name, &def, ex);
            }
        }
    }

    fn visit_unreached(&mut self, schema: &Value) {
        loop {
            let before = self.order.len();
            let mut refs = Vec::new();
            collect_refs(schema, &mut refs);
            for d in self.defs.values() {
                collect_refs(d, &mut refs);
            }
            for r in refs {
                if !self.order.contains(&r) {
                    self.visit_ref(&r, None);
                }
            }
            if self.order.len() == before {
                break;
            }
        }
    }

    fn section(&self, out: &mut String, name: &str, node: &Value) {
        let _ = writeln!(out, "## {name}\n");
        if let Some(d) = node.get("description").and_then(Value::as_str) {
            let _ = writeln!(out, "{}\n", one_paragraph(d));
        }
        if let Some(values) = node.get("enum").and_then(Value::as_array) {
            let _ = writeln!(out, "One of: {}.\n", literal_list(values));
        }
        let variants: Vec<&Value> = ["oneOf", "anyOf"]
            .iter()
            .flat_map(|k| node.get(*k).and_then(Value::as_array).into_iter().flatten())
            .collect();
        let props = node.get("properties").and_then(Value::as_object);
        if let Some(props) = props {
            self.table(out, name, props, node.get("required"));
        }
        if !variants.is_empty() {
            let _ = writeln!(out, "One of these forms:\n");
            for v in &variants {
                let desc = v
                    .get("description")
                    .and_then(Value::as_str)
                    .map(one_paragraph)
                    .unwrap_or_default();
                let form = if let Some(c) = v.get("const") {
                    format!("`{c}`")
                } else if let Some(e) = v.get("enum").and_then(Value::as_array) {
                    literal_list(e)
                } else if let Some(r) = ref_name(v) {
                    format!("[{r}](#{})", anchor(&r))
                } else if let Some(kind) = v.pointer("/properties/kind/const") {
                    format!("`\"kind\": {kind}`")
                } else if let Some(p) = v.get("properties").and_then(Value::as_object) {
                    let keys: Vec<String> = p.keys().map(|k| format!("`{k}`")).collect();
                    format!("an object with {}", keys.join(", "))
                } else {
                    type_of(v)
                };
                let _ = writeln!(
                    out,
                    "- {form}{}",
                    if desc.is_empty() {
                        String::new()
                    } else {
                        format!(": {desc}")
                    }
                );
            }
            out.push('\n');
            for (i, v) in variants.into_iter().enumerate() {
                if let Some(p) = v.get("properties").and_then(Value::as_object) {
                    if p.len() == 1 && p.values().all(|s| s.get("properties").is_some()) {
                        // `{"pins": {...}}`: the inner object's fields.
                        let (k, inner) = p.iter().next().expect("one property");
                        let _ = writeln!(out, "Fields of `{k}`:\n");
                        if let Some(ip) = inner.get("properties").and_then(Value::as_object) {
                            self.table(out, &format!("{name}/{k}"), ip, inner.get("required"));
                        }
                    } else if p.len() > 1 || p.values().any(|s| s.get("$ref").is_none()) {
                        let title = v
                            .pointer("/properties/kind/const")
                            .map(|k| format!("`\"kind\": {k}`"))
                            .unwrap_or_else(|| "this form".into());
                        let _ = writeln!(out, "Fields of {title}:\n");
                        self.table(out, &variant_owner(name, i), p, v.get("required"));
                    }
                }
            }
        }
    }

    fn table(
        &self,
        out: &mut String,
        owner: &str,
        props: &Map<String, Value>,
        required: Option<&Value>,
    ) {
        let required: Vec<&str> = required
            .and_then(Value::as_array)
            .map(|r| r.iter().filter_map(Value::as_str).collect())
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "| field | type | unit | default | range | example | what |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|");
        for (field, sub) in props {
            let req = if required.contains(&field.as_str()) {
                " **required**"
            } else {
                ""
            };
            let default = sub
                .get("default")
                .map(|d| format!("`{}`", compact(d)))
                .unwrap_or_else(|| {
                    if req.is_empty() {
                        "—".into()
                    } else {
                        String::new()
                    }
                });
            let example = self
                .examples
                .get(&(owner.to_string(), field.clone()))
                .map(|e| format!("`{}`", compact(e)))
                .unwrap_or_else(|| "—".into());
            let desc = sub
                .get("description")
                .and_then(Value::as_str)
                .map(one_paragraph)
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "| `{field}`{req} | {} | {} | {} | {} | {} | {} |",
                type_of(sub),
                if owner == "Pose" {
                    // `pose_deg`: the object's name carries the unit of its three angles.
                    "deg".to_string()
                } else {
                    unit_of(field, sub)
                },
                default,
                range_of(sub),
                example,
                cell(&desc)
            );
        }
        out.push('\n');
    }
}

/// The key under which an inline variant's examples are kept.
fn variant_owner(name: &str, variant: usize) -> String {
    format!("{name}#{variant}")
}

fn variant_matches(variant: &Value, example: &Map<String, Value>) -> bool {
    let required = variant.get("required").and_then(Value::as_array);
    let consts_ok = variant
        .get("properties")
        .and_then(Value::as_object)
        .map(|p| {
            p.iter().all(|(k, s)| match s.get("const") {
                Some(c) => example.get(k) == Some(c),
                None => true,
            })
        })
        .unwrap_or(true);
    consts_ok
        && required
            .map(|r| {
                r.iter()
                    .filter_map(Value::as_str)
                    .all(|k| example.contains_key(k))
            })
            .unwrap_or(true)
}

fn collect_refs(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::Object(m) => {
            if let Some(r) = ref_name(node) {
                if !out.contains(&r) {
                    out.push(r);
                }
            }
            for v in m.values() {
                collect_refs(v, out);
            }
        }
        Value::Array(a) => a.iter().for_each(|v| collect_refs(v, out)),
        _ => {}
    }
}

fn one_paragraph(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}

fn compact(v: &Value) -> String {
    let s = serde_json::to_string(v).unwrap_or_default();
    let s = if s.chars().count() > 60 {
        let cut: String = s.chars().take(57).collect();
        format!("{cut}…")
    } else {
        s
    };
    s.replace('|', "\\|")
}

fn literal_list(values: &[Value]) -> String {
    values
        .iter()
        .map(|v| format!("`{v}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn type_of(s: &Value) -> String {
    if let Some(r) = ref_name(s) {
        return format!("[{r}](#{})", anchor(&r));
    }
    if let Some(c) = s.get("const") {
        return format!("`{c}`");
    }
    if let Some(e) = s.get("enum").and_then(Value::as_array) {
        return literal_list(e);
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(vs) = s.get(key).and_then(Value::as_array) {
            let parts: Vec<String> = vs
                .iter()
                .filter(|v| v.get("type") != Some(&Value::from("null")))
                .map(type_of)
                .collect();
            let nullable = vs
                .iter()
                .any(|v| v.get("type") == Some(&Value::from("null")));
            return parts.join(" or ") + if nullable { " or null" } else { "" };
        }
    }
    let types: Vec<String> = match s.get("type") {
        Some(Value::String(t)) => vec![t.clone()],
        Some(Value::Array(a)) => a
            .iter()
            .filter_map(|t| t.as_str().map(String::from))
            .collect(),
        _ => vec![],
    };
    let base: Vec<String> = types
        .iter()
        .filter(|t| *t != "null")
        .map(|t| match t.as_str() {
            "array" => {
                let item = s.get("items").map(type_of).unwrap_or_else(|| "any".into());
                format!("array of {item}")
            }
            "object" => match s.get("additionalProperties") {
                Some(a) if a.is_object() => format!("map of {}", type_of(a)),
                _ => "object".into(),
            },
            other => other.to_string(),
        })
        .collect();
    let mut t = if base.is_empty() {
        "any".to_string()
    } else {
        base.join(" or ")
    };
    if types.iter().any(|t| t == "null") {
        t.push_str(" or null");
    }
    t
}

fn unit_of(field: &str, s: &Value) -> String {
    if matches!(s.get("type"), Some(Value::String(t)) if t == "boolean" || t == "string")
        || s.get("$ref").is_some()
        || s.get("enum").is_some()
    {
        return "—".into();
    }
    UNITS
        .iter()
        .find(|(suffix, _)| field.ends_with(suffix))
        .map(|(_, u)| u.to_string())
        .unwrap_or_else(|| "—".into())
}

fn range_of(s: &Value) -> String {
    let mut parts = Vec::new();
    // 1e12 and 1e-15, not 1000000000000.0 and 1e-15.
    let num = |k: &str| {
        s.get(k).map(|v| match v.as_f64() {
            Some(x) if v.is_f64() => crate::error::human(x),
            _ => v.to_string(),
        })
    };
    match (num("minimum"), num("exclusiveMinimum")) {
        (Some(m), _) => parts.push(format!("≥ {m}")),
        (_, Some(m)) => parts.push(format!("> {m}")),
        _ => {}
    }
    match (num("maximum"), num("exclusiveMaximum")) {
        (Some(m), _) => parts.push(format!("≤ {m}")),
        (_, Some(m)) => parts.push(format!("< {m}")),
        _ => {}
    }
    match (num("minItems"), num("maxItems")) {
        (Some(a), Some(b)) if a == b => parts.push(format!("{a} items")),
        (a, b) => {
            if let Some(a) = a {
                parts.push(format!("≥ {a} items"));
            }
            if let Some(b) = b {
                parts.push(format!("≤ {b} items"));
            }
        }
    }
    if let Some(m) = num("minLength") {
        parts.push(format!("length ≥ {m}"));
    }
    if let Some(m) = num("maxLength") {
        parts.push(format!("length ≤ {m}"));
    }
    if let Some(m) = num("maxProperties") {
        parts.push(format!("≤ {m} entries"));
    }
    // A nullable number: the constraints sit on the non-null branch.
    for key in ["anyOf", "oneOf"] {
        for v in s.get(key).and_then(Value::as_array).into_iter().flatten() {
            if v.get("type") != Some(&Value::from("null")) && v.get("$ref").is_none() {
                let r = range_of(v);
                if r != "—" {
                    parts.push(r);
                }
            }
        }
    }
    if let Some(items) = s.get("items") {
        let r = range_of(items);
        if r != "—" {
            parts.push(format!("each {r}"));
        }
    }
    if parts.is_empty() {
        "—".into()
    } else {
        parts.join(", ")
    }
}
