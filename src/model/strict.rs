//! Strict reading of a request body, on top of serde: what serde's derive lets through
//! is refused here with its JSON pointer.
//!
//! - A duplicate key in any object (serde keeps one silently in maps and in the buffered,
//!   internally tagged `model`).
//! - An array where the schema has an object (a derived struct also accepts its fields as
//!   a sequence: `"sampling": [1.0, 0.5]`).
//!
//! The schema is the one the API document publishes (generated from the Rust types), so the
//! rule follows the types as they change.

use crate::error::Violation;
use schemars::generate::SchemaSettings;
use schemars::JsonSchema;
use serde::de::{DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};
use std::any::TypeId;
use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex, OnceLock};

/// Violations reported before the check stops.
const MAX_REPORTED: usize = 100;

/// Schema nesting followed before giving up on a branch (the schema of a type is finite,
/// but recursive types would make a reference chain endless).
const MAX_SCHEMA_DEPTH: usize = 64;

/// Violations of `bytes` as a `T`: duplicate keys and arrays in place of objects. `bytes`
/// is already known to be JSON of `T`'s shape (serde accepted it).
pub fn violations<T: JsonSchema + 'static>(bytes: &[u8]) -> Vec<Violation> {
    let mut out = Vec::new();
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let Ok(value) = (Reader {
        path: Path::Root,
        out: &mut out,
    })
    .deserialize(&mut de) else {
        return out;
    };
    if !out.is_empty() {
        return out;
    }
    let schema = schema_of::<T>();
    let empty = Map::new();
    let defs = schema
        .get("$defs")
        .and_then(Value::as_object)
        .unwrap_or(&empty);
    check(&value, &schema, defs, Path::Root, &mut out);
    out
}

/// Duplicate keys of a JSON document, with their pointers (empty for a document that is
/// not JSON).
pub fn duplicates(bytes: &[u8]) -> Vec<Violation> {
    let mut out = Vec::new();
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let _ = (Reader {
        path: Path::Root,
        out: &mut out,
    })
    .deserialize(&mut de);
    out
}

/// The committed `api/request.schema.json`: the draft 2020-12 schema of a run request,
/// generated from these same types (`embedded_request_schema_is_the_generated_one` holds
/// it to them).
#[cfg(test)]
const REQUEST_SCHEMA: &str = include_str!("../../api/request.schema.json");

/// [`REQUEST_SCHEMA`] with only the keys the check reads ([`super::schema_roles`]), as the
/// build script writes it. A command-line run is a process of its own: generating the
/// schema took about 1 ms of the default run's 8, reading the committed copy a tenth of
/// that, and reading this one a quarter of that again.
const REQUEST_SCHEMA_LEAN: &str = include_str!(concat!(env!("OUT_DIR"), "/request.lean.json"));

/// The draft 2020-12 schema of `T`, once per type: the embedded copy for a run request,
/// generated from the type otherwise.
fn schema_of<T: JsonSchema + 'static>() -> Arc<Value> {
    static CACHE: OnceLock<Mutex<HashMap<TypeId, Arc<Value>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut map = cache.lock().unwrap_or_else(|p| p.into_inner());
    Arc::clone(map.entry(TypeId::of::<T>()).or_insert_with(|| {
        let embedded = (TypeId::of::<T>() == TypeId::of::<super::RunRequest>())
            .then(|| serde_json::from_str(REQUEST_SCHEMA_LEAN).ok())
            .flatten();
        Arc::new(embedded.unwrap_or_else(generated::<T>))
    }))
}

/// The draft 2020-12 schema of `T`, from the type.
fn generated<T: JsonSchema>() -> Value {
    SchemaSettings::draft2020_12()
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value()
}

/// A JSON pointer, formatted only when a violation is reported (not for each of the 10⁵
/// numbers of a large matrix).
#[derive(Clone, Copy)]
enum Path<'a> {
    Root,
    Key(&'a Path<'a>, &'a str),
    Index(&'a Path<'a>, usize),
}

impl fmt::Display for Path<'_> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Path::Root => Ok(()),
            Path::Key(parent, key) => {
                write!(f, "{parent}/{}", crate::error::pointer_token(key))
            }
            Path::Index(parent, i) => write!(f, "{parent}/{i}"),
        }
    }
}

/// Builds a [`Value`] like serde_json does, recording every duplicate key with its pointer.
struct Reader<'a> {
    path: Path<'a>,
    out: &'a mut Vec<Violation>,
}

impl<'de> DeserializeSeed<'de> for Reader<'_> {
    type Value = Value;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Reader<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        loop {
            let seed = Reader {
                path: Path::Index(&self.path, items.len()),
                out: &mut *self.out,
            };
            match seq.next_element_seed(seed)? {
                Some(v) => items.push(v),
                None => break,
            }
        }
        Ok(Value::Array(items))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut access: A) -> Result<Value, A::Error> {
        let mut map = Map::new();
        while let Some(key) = access.next_key::<String>()? {
            let path = Path::Key(&self.path, &key);
            let value = access.next_value_seed(Reader {
                path,
                out: &mut *self.out,
            })?;
            if map.contains_key(&key) && self.out.len() < MAX_REPORTED {
                self.out.push(Violation::new(
                    path.to_string(),
                    format!("duplicate key {key:?}: each key may appear once in an object"),
                ));
            }
            map.insert(key, value);
        }
        Ok(Value::Object(map))
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Array,
    Object,
}

fn resolve<'s>(s: &'s Value, defs: &'s Map<String, Value>) -> Option<&'s Value> {
    let r = s.get("$ref")?.as_str()?;
    defs.get(r.strip_prefix("#/$defs/")?)
}

/// Whether schema `s` admits a value of `kind` (true when it does not say).
fn admits(s: &Value, defs: &Map<String, Value>, kind: Kind, depth: usize) -> bool {
    let Some(m) = s.as_object() else {
        return s.as_bool().unwrap_or(true);
    };
    if depth > MAX_SCHEMA_DEPTH {
        return true;
    }
    if let Some(target) = resolve(s, defs) {
        if !admits(target, defs, kind, depth + 1) {
            return false;
        }
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(branches) = m.get(key).and_then(Value::as_array) {
            if !branches.iter().any(|b| admits(b, defs, kind, depth + 1)) {
                return false;
            }
        }
    }
    if let Some(branches) = m.get("allOf").and_then(Value::as_array) {
        if !branches.iter().all(|b| admits(b, defs, kind, depth + 1)) {
            return false;
        }
    }
    let name = match kind {
        Kind::Array => "array",
        Kind::Object => "object",
    };
    match m.get("type") {
        Some(Value::String(t)) => t == name,
        Some(Value::Array(ts)) => ts.iter().any(|t| t == name),
        _ => true,
    }
}

/// Whether an object branch's `const` properties agree with `obj` (how a tagged variant is
/// told from the others).
fn consts_match(branch: &Value, obj: &Map<String, Value>) -> bool {
    let Some(props) = branch.get("properties").and_then(Value::as_object) else {
        return true;
    };
    props.iter().all(|(k, p)| match p.get("const") {
        Some(c) => obj.get(k) == Some(c),
        None => true,
    })
}

/// The one schema that describes `v` under `s`, through references and the one matching
/// branch of a union; None when that is ambiguous (then nothing below is checked).
fn narrow<'s>(
    mut s: &'s Value,
    v: &Value,
    defs: &'s Map<String, Value>,
    kind: Kind,
) -> Option<&'s Value> {
    for depth in 0..MAX_SCHEMA_DEPTH {
        let m = s.as_object()?;
        // A reference first: properties beside it only narrow it (`kind` pinned to one
        // variant), the reference's target describes the value.
        if let Some(target) = resolve(s, defs) {
            s = target;
            continue;
        }
        if ["properties", "items", "additionalProperties"]
            .iter()
            .any(|k| m.contains_key(*k))
        {
            return Some(s);
        }
        let branches = m
            .get("anyOf")
            .or_else(|| m.get("oneOf"))
            .and_then(Value::as_array)?;
        let mut fit: Vec<&Value> = branches
            .iter()
            .filter(|b| admits(b, defs, kind, depth))
            .collect();
        if fit.len() > 1 {
            if let Value::Object(obj) = v {
                fit.retain(|b| {
                    let b = resolve(b, defs).unwrap_or(b);
                    consts_match(b, obj)
                });
            }
        }
        if fit.len() != 1 {
            return None;
        }
        s = fit[0];
    }
    None
}

fn check(v: &Value, s: &Value, defs: &Map<String, Value>, at: Path, out: &mut Vec<Violation>) {
    if out.len() >= MAX_REPORTED {
        return;
    }
    match v {
        Value::Array(items) => {
            if !admits(s, defs, Kind::Array, 0) {
                if admits(s, defs, Kind::Object, 0) {
                    out.push(Violation::new(
                        at.to_string(),
                        "must be an object (with named fields), got an array",
                    ));
                }
                return;
            }
            let Some(item) = narrow(s, v, defs, Kind::Array).and_then(|n| n.get("items")) else {
                return;
            };
            for (i, x) in items.iter().enumerate() {
                check(x, item, defs, Path::Index(&at, i), out);
            }
        }
        Value::Object(map) => {
            let Some(n) = narrow(s, v, defs, Kind::Object) else {
                return;
            };
            let props = n.get("properties").and_then(Value::as_object);
            let extra = n.get("additionalProperties").filter(|a| a.is_object());
            for (k, x) in map {
                if let Some(p) = props.and_then(|p| p.get(k)).or(extra) {
                    check(x, p, defs, Path::Key(&at, k), out);
                }
            }
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::schema_roles::{self, Role};
    use crate::model::RunRequest;

    fn lean(json: &str) -> Option<Value> {
        Some(schema_roles::lean(
            &serde_json::from_str(json).ok()?,
            Role::Schema,
        ))
    }

    fn pointers(json: &str) -> Vec<String> {
        violations::<RunRequest>(json.as_bytes())
            .into_iter()
            .map(|v| v.pointer)
            .collect()
    }

    const MODEL: &str = r#"{"kind":"matrices","coordinates":["x"],"M":[[1]],"F":[[0]],"K":[[1]]}"#;

    /// The embedded copy the check reads is the schema the types generate (regenerate
    /// `api/` with `UPDATE_API=1 cargo test --release --test service
    /// committed_api_documents_are_current` when this fails).
    #[test]
    fn embedded_request_schema_is_the_generated_one() {
        let embedded: Value = serde_json::from_str(REQUEST_SCHEMA).expect("the copy is JSON");
        assert_eq!(embedded, generated::<RunRequest>());
        assert_eq!(
            *schema_of::<RunRequest>(),
            lean(REQUEST_SCHEMA).expect("lean")
        );
    }

    /// The lean schema keeps every keyword the check reads, wherever it is, and drops the
    /// rest of a schema object's keys only: property names that look like keywords stay.
    #[test]
    fn the_lean_schema_keeps_what_the_check_reads() {
        fn walk(full: &Value, lean: &Value, role: Role, at: &str) {
            match (full, lean) {
                (Value::Object(f), Value::Object(l)) => {
                    for (k, v) in f {
                        match role.of_key(k) {
                            Some(r) => {
                                let lv = l.get(k).unwrap_or_else(|| panic!("{at}/{k} dropped"));
                                walk(v, lv, r, &format!("{at}/{k}"));
                            }
                            None => assert!(!l.contains_key(k), "{at}/{k} kept"),
                        }
                    }
                }
                (Value::Array(f), Value::Array(l)) => {
                    assert_eq!(f.len(), l.len(), "{at}");
                    for (i, (a, b)) in f.iter().zip(l).enumerate() {
                        walk(a, b, role.of_item(), &format!("{at}/{i}"));
                    }
                }
                (a, b) => assert_eq!(a, b, "{at}"),
            }
        }
        let full: Value = serde_json::from_str(REQUEST_SCHEMA).expect("the copy is JSON");
        let slim = lean(REQUEST_SCHEMA).expect("lean");
        walk(&full, &slim, Role::Schema, "");
        // Much smaller, and a property named like a dropped keyword survives.
        assert!(slim.to_string().len() * 2 < full.to_string().len());
        let with_description =
            lean(r#"{"properties":{"description":{"type":"string","description":"x"}}}"#)
                .expect("lean");
        assert_eq!(
            with_description,
            serde_json::json!({"properties":{"description":{"type":"string"}}})
        );
        // The check finds the same on either.
        let defs = |s: &Value| s["$defs"].as_object().cloned().unwrap_or_default();
        for body in [
            format!(r#"{{"model":{MODEL},"sampling":[1.0,0.5],"direct":[]}}"#),
            format!(r#"{{"model":{MODEL},"initial":{{"velocity":[1]}}}}"#),
            format!(r#"{{"model":{MODEL},"modes":[50]}}"#),
            // Inside the variant that the `kind` tag's `const` picks.
            r#"{"model":{"kind":"excavator","oil":[80.0]}}"#.to_string(),
        ] {
            let v: Value = serde_json::from_str(&body).expect("JSON");
            let (mut a, mut b) = (Vec::new(), Vec::new());
            check(&v, &full, &defs(&full), Path::Root, &mut a);
            check(&v, &slim, &defs(&slim), Path::Root, &mut b);
            assert!(!a.is_empty(), "{body}");
            assert_eq!(a, b, "{body}");
        }
    }

    #[test]
    fn arrays_in_place_of_objects_and_duplicate_keys_are_named() {
        assert!(pointers(&format!(r#"{{"model":{MODEL}}}"#)).is_empty());
        assert_eq!(
            pointers(&format!(r#"{{"model":{MODEL},"sampling":[1.0,0.5]}}"#)),
            ["/sampling"]
        );
        assert_eq!(
            pointers(&format!(
                r#"{{"model":{MODEL},"initial":{{"velocity":{{"x":1,"x":2}}}}}}"#
            )),
            ["/initial/velocity/x"]
        );
        let twice = MODEL.replace(r#""kind":"matrices","#, r#""kind":"matrices","kind":"x","#);
        assert_eq!(
            pointers(&format!(r#"{{"model":{twice}}}"#)),
            ["/model/kind"]
        );
        // Dense matrices are arrays, triplets objects: both fine.
        let sparse = MODEL.replace(
            r#""K":[[1]]"#,
            r#""K":{"rows":[0],"cols":[0],"values":[1]}"#,
        );
        assert!(pointers(&format!(r#"{{"model":{sparse}}}"#)).is_empty());
    }
}
