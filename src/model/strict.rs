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
use serde_json::{Number, Value};
use std::any::TypeId;
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::sync::{Mutex, OnceLock};

/// Violations reported before the check stops.
const MAX_REPORTED: usize = 100;

/// Schema nesting followed before giving up on a branch (the schema of a type is finite,
/// but recursive types would make a reference chain endless).
const MAX_SCHEMA_DEPTH: usize = 64;

/// Keys of an object compared one by one for a duplicate up to this many; a larger object
/// keeps an index of them.
const LINEAR_DUPLICATE_SCAN: usize = 16;

/// Violations of `bytes` as a `T`: duplicate keys and arrays in place of objects. `bytes`
/// is already known to be JSON of `T`'s shape (serde accepted it).
pub fn violations<T: JsonSchema + 'static>(bytes: &[u8]) -> Vec<Violation> {
    let mut out = Vec::new();
    let Ok(value) = read(bytes, &mut out) else {
        return out;
    };
    if !out.is_empty() {
        return out;
    }
    let schema = schema_of::<T>();
    let defs = schema.get("$defs").and_then(Json::as_object).unwrap_or(&[]);
    check(&value, schema, defs, Path::Root, &mut out);
    out
}

/// Duplicate keys of a JSON document, with their pointers (empty for a document that is
/// not JSON).
pub fn duplicates(bytes: &[u8]) -> Vec<Violation> {
    let mut out = Vec::new();
    let _ = read(bytes, &mut out);
    out
}

/// `bytes` as a [`Json`] tree, every duplicate key recorded in `out` with its pointer.
fn read<'de>(bytes: &'de [u8], out: &mut Vec<Violation>) -> Result<Json<'de>, serde_json::Error> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    Reader {
        path: Path::Root,
        out,
    }
    .deserialize(&mut de)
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

/// The draft 2020-12 schema of `T`, read once per type and kept for the process: the
/// embedded copy for a run request (its keys and strings borrowed from the binary),
/// generated from the type otherwise.
fn schema_of<T: JsonSchema + 'static>() -> &'static Json<'static> {
    static CACHE: OnceLock<Mutex<HashMap<TypeId, &'static Json<'static>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    let mut map = cache.lock().unwrap_or_else(|p| p.into_inner());
    map.entry(TypeId::of::<T>()).or_insert_with(|| {
        let tree = |text: &'static str| read(text.as_bytes(), &mut Vec::new()).ok();
        let schema = (TypeId::of::<T>() == TypeId::of::<super::RunRequest>())
            .then(|| tree(REQUEST_SCHEMA_LEAN))
            .flatten()
            .or_else(|| {
                // Once per type for the life of the process, as the cache itself.
                tree(Box::leak(generated::<T>().to_string().into_boxed_str()))
            })
            .unwrap_or(Json::Bool(true));
        Box::leak(Box::new(schema))
    })
}

/// The draft 2020-12 schema of `T`, from the type.
fn generated<T: JsonSchema>() -> Value {
    SchemaSettings::draft2020_12()
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value()
}

/// A JSON value as the check reads it: an object's entries sorted by key (the order
/// serde_json's map iterates in), strings borrowed from the document where they have no
/// escapes. Much less to build than a [`Value`], whose every object is a B-tree of owned
/// keys (the embedded schema's took ~150 kB of heap).
#[derive(Debug, Clone, PartialEq)]
enum Json<'a> {
    Null,
    Bool(bool),
    Number(Number),
    String(Cow<'a, str>),
    Array(Vec<Json<'a>>),
    Object(Vec<(Cow<'a, str>, Json<'a>)>),
}

impl<'a> Json<'a> {
    fn as_object(&self) -> Option<&[(Cow<'a, str>, Json<'a>)]> {
        match self {
            Json::Object(entries) => Some(entries),
            _ => None,
        }
    }

    fn as_array(&self) -> Option<&[Json<'a>]> {
        match self {
            Json::Array(items) => Some(items),
            _ => None,
        }
    }

    fn as_str(&self) -> Option<&str> {
        match self {
            Json::String(s) => Some(s),
            _ => None,
        }
    }

    /// The value under `key` of an object.
    fn get(&self, key: &str) -> Option<&Json<'a>> {
        get(self.as_object()?, key)
    }

    /// The same value as a [`Value`].
    #[cfg(test)]
    fn to_value(&self) -> Value {
        match self {
            Json::Null => Value::Null,
            Json::Bool(b) => Value::Bool(*b),
            Json::Number(n) => Value::Number(n.clone()),
            Json::String(s) => Value::String(s.to_string()),
            Json::Array(items) => Value::Array(items.iter().map(Json::to_value).collect()),
            Json::Object(entries) => Value::Object(
                entries
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.to_value()))
                    .collect(),
            ),
        }
    }
}

/// The value under `key` among an object's sorted entries.
fn get<'e, 'a>(entries: &'e [(Cow<'a, str>, Json<'a>)], key: &str) -> Option<&'e Json<'a>> {
    entries
        .binary_search_by(|(k, _)| k.as_ref().cmp(key))
        .ok()
        .map(|i| &entries[i].1)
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

/// Builds a [`Json`] tree, recording every duplicate key with its pointer.
struct Reader<'a> {
    path: Path<'a>,
    out: &'a mut Vec<Violation>,
}

impl<'de> DeserializeSeed<'de> for Reader<'_> {
    type Value = Json<'de>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Json<'de>, D::Error> {
        d.deserialize_any(self)
    }
}

/// An object key, borrowed from the document where it has no escapes.
struct Key;

impl<'de> DeserializeSeed<'de> for Key {
    type Value = Cow<'de, str>;
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_str(self)
    }
}

impl<'de> Visitor<'de> for Key {
    type Value = Cow<'de, str>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an object key")
    }
    fn visit_borrowed_str<E>(self, v: &'de str) -> Result<Self::Value, E> {
        Ok(Cow::Borrowed(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Self::Value, E> {
        Ok(Cow::Owned(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Self::Value, E> {
        Ok(Cow::Owned(v))
    }
}

impl<'de> Visitor<'de> for Reader<'_> {
    type Value = Json<'de>;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Self::Value, E> {
        Ok(Json::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Self::Value, E> {
        Ok(Json::Number(v.into()))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Self::Value, E> {
        Ok(Json::Number(v.into()))
    }
    fn visit_f64<E>(self, v: f64) -> Result<Self::Value, E> {
        Ok(Number::from_f64(v).map_or(Json::Null, Json::Number))
    }
    fn visit_borrowed_str<E>(self, v: &'de str) -> Result<Self::Value, E> {
        Ok(Json::String(Cow::Borrowed(v)))
    }
    fn visit_str<E>(self, v: &str) -> Result<Self::Value, E> {
        Ok(Json::String(Cow::Owned(v.to_string())))
    }
    fn visit_string<E>(self, v: String) -> Result<Self::Value, E> {
        Ok(Json::String(Cow::Owned(v)))
    }
    fn visit_unit<E>(self) -> Result<Self::Value, E> {
        Ok(Json::Null)
    }
    fn visit_none<E>(self) -> Result<Self::Value, E> {
        Ok(Json::Null)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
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
        Ok(Json::Array(items))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut access: A) -> Result<Self::Value, A::Error> {
        let mut entries: Vec<(Cow<'de, str>, Json<'de>)> = Vec::new();
        // Where each key so far sits in `entries`, once there are too many to scan.
        let mut index: Option<BTreeMap<Cow<'de, str>, usize>> = None;
        while let Some(key) = access.next_key_seed(Key)? {
            let path = Path::Key(&self.path, &key);
            let value = access.next_value_seed(Reader {
                path,
                out: &mut *self.out,
            })?;
            let earlier = match &index {
                Some(map) => map.get(&key).copied(),
                None => entries.iter().position(|(k, _)| *k == key),
            };
            if let Some(i) = earlier {
                if self.out.len() < MAX_REPORTED {
                    self.out.push(Violation::new(
                        path.to_string(),
                        format!("duplicate key {key:?}: each key may appear once in an object"),
                    ));
                }
                // As serde_json's map: the last value stands.
                entries[i].1 = value;
                continue;
            }
            match &mut index {
                Some(map) => {
                    map.insert(key.clone(), entries.len());
                }
                None if entries.len() >= LINEAR_DUPLICATE_SCAN => {
                    let mut map: BTreeMap<_, _> = (entries.iter().enumerate())
                        .map(|(i, (k, _))| (k.clone(), i))
                        .collect();
                    map.insert(key.clone(), entries.len());
                    index = Some(map);
                }
                None => {}
            }
            entries.push((key, value));
        }
        // A stable sort: already sorted (a schema written by serde_json) costs one pass.
        entries.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(Json::Object(entries))
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Array,
    Object,
}

type Defs<'s> = [(Cow<'s, str>, Json<'s>)];

fn resolve<'s>(s: &'s Json<'s>, defs: &'s Defs<'s>) -> Option<&'s Json<'s>> {
    let r = s.get("$ref")?.as_str()?;
    get(defs, r.strip_prefix("#/$defs/")?)
}

/// Whether schema `s` admits a value of `kind` (true when it does not say).
fn admits(s: &Json, defs: &Defs, kind: Kind, depth: usize) -> bool {
    let Some(m) = s.as_object() else {
        return match s {
            Json::Bool(b) => *b,
            _ => true,
        };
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
        if let Some(branches) = get(m, key).and_then(Json::as_array) {
            if !branches.iter().any(|b| admits(b, defs, kind, depth + 1)) {
                return false;
            }
        }
    }
    if let Some(branches) = get(m, "allOf").and_then(Json::as_array) {
        if !branches.iter().all(|b| admits(b, defs, kind, depth + 1)) {
            return false;
        }
    }
    let name = match kind {
        Kind::Array => "array",
        Kind::Object => "object",
    };
    match get(m, "type") {
        Some(Json::String(t)) => t == name,
        Some(Json::Array(ts)) => ts.iter().any(|t| t.as_str() == Some(name)),
        _ => true,
    }
}

/// Whether an object branch's `const` properties agree with `obj` (how a tagged variant is
/// told from the others).
fn consts_match(branch: &Json, obj: &[(Cow<str>, Json)]) -> bool {
    let Some(props) = branch.get("properties").and_then(Json::as_object) else {
        return true;
    };
    props.iter().all(|(k, p)| match p.get("const") {
        Some(c) => get(obj, k) == Some(c),
        None => true,
    })
}

/// The one schema that describes `v` under `s`, through references and the one matching
/// branch of a union; None when that is ambiguous (then nothing below is checked).
fn narrow<'s>(
    mut s: &'s Json<'s>,
    v: &Json,
    defs: &'s Defs<'s>,
    kind: Kind,
) -> Option<&'s Json<'s>> {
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
            .any(|k| get(m, k).is_some())
        {
            return Some(s);
        }
        let branches = get(m, "anyOf")
            .or_else(|| get(m, "oneOf"))
            .and_then(Json::as_array)?;
        let mut fit: Vec<&Json> = branches
            .iter()
            .filter(|b| admits(b, defs, kind, depth))
            .collect();
        if fit.len() > 1 {
            if let Json::Object(obj) = v {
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

fn check<'s>(v: &Json, s: &'s Json<'s>, defs: &'s Defs<'s>, at: Path, out: &mut Vec<Violation>) {
    if out.len() >= MAX_REPORTED {
        return;
    }
    match v {
        Json::Array(items) => {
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
        Json::Object(map) => {
            let Some(n) = narrow(s, v, defs, Kind::Object) else {
                return;
            };
            let props = n.get("properties").and_then(Json::as_object);
            let extra = n
                .get("additionalProperties")
                .filter(|a| a.as_object().is_some());
            for (k, x) in map {
                if let Some(p) = props.and_then(|p| get(p, k)).or(extra) {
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
            schema_of::<RunRequest>().to_value(),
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
        let (full_text, slim_text) = (full.to_string(), slim.to_string());
        fn tree(text: &str) -> Json<'_> {
            read(text.as_bytes(), &mut Vec::new()).expect("JSON")
        }
        fn defs<'s>(s: &'s Json<'s>) -> &'s Defs<'s> {
            s.get("$defs").and_then(Json::as_object).unwrap()
        }
        let (full, slim) = (&tree(&full_text), &tree(&slim_text));
        for body in [
            format!(r#"{{"model":{MODEL},"sampling":[1.0,0.5],"direct":[]}}"#),
            format!(r#"{{"model":{MODEL},"initial":{{"velocity":[1]}}}}"#),
            format!(r#"{{"model":{MODEL},"modes":[50]}}"#),
            // Inside the variant that the `kind` tag's `const` picks.
            r#"{"model":{"kind":"excavator","oil":[80.0]}}"#.to_string(),
        ] {
            let v = read(body.as_bytes(), &mut Vec::new()).expect("JSON");
            let (mut a, mut b) = (Vec::new(), Vec::new());
            check(&v, full, defs(full), Path::Root, &mut a);
            check(&v, slim, defs(slim), Path::Root, &mut b);
            assert!(!a.is_empty(), "{body}");
            assert_eq!(a, b, "{body}");
        }
    }

    /// Past the keys compared one by one, the set of keys finds the same duplicates, in
    /// document order, the last value standing.
    #[test]
    fn duplicates_in_a_large_object_are_named_in_document_order() {
        let mut keys: Vec<String> = (0..40).map(|i| format!(r#""k{i}":{i}"#)).collect();
        keys.insert(5, r#""k3":"early""#.into());
        keys.push(r#""k20":{"a":1,"a":2}"#.into());
        keys.push(r#""k7":"late""#.into());
        let body = format!("{{{}}}", keys.join(","));
        let found: Vec<String> = duplicates(body.as_bytes())
            .into_iter()
            .map(|v| v.pointer)
            .collect();
        assert_eq!(found, ["/k3", "/k20/a", "/k20", "/k7"]);
        let tree = read(body.as_bytes(), &mut Vec::new()).expect("JSON");
        assert_eq!(tree.get("k7"), Some(&Json::String("late".into())));
        assert_eq!(tree.get("k3"), Some(&Json::String("early".into())));
        assert_eq!(tree.get("k0"), Some(&Json::Number(0.into())));
        assert_eq!(tree.as_object().map(<[_]>::len), Some(40));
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
