//! Which keys of the request schema the strict check (`strict.rs`) reads. Shared by the
//! build script, which embeds `api/request.schema.json` with only those keys
//! (`build.rs`), and by the tests that hold the embedded copy to the committed one.

use serde_json::Value;

/// The keywords of a schema object that the check reads; the rest (descriptions, bounds,
/// formats, defaults: three quarters of the document) is dropped.
pub const CHECKED_KEYWORDS: [&str; 10] = [
    "$ref",
    "$defs",
    "properties",
    "additionalProperties",
    "items",
    "anyOf",
    "oneOf",
    "allOf",
    "type",
    "const",
];

/// What a JSON value is to the schema reader.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Role {
    /// A schema (an object of keywords, or a boolean).
    Schema,
    /// An object whose every value is a schema (`properties`, `$defs`).
    SchemaMap,
    /// An array of schemas (`anyOf`, `oneOf`, `allOf`).
    SchemaList,
    /// A value kept as it is (`type`, `const`, `required`).
    Data,
}

impl Role {
    /// The role of the value under `key` of an object in this role; None for a schema
    /// object's key that the check does not read.
    pub fn of_key(self, key: &str) -> Option<Role> {
        Some(match (self, key) {
            (Role::SchemaMap, _) => Role::Schema,
            (Role::Schema, "properties" | "$defs") => Role::SchemaMap,
            (Role::Schema, "anyOf" | "oneOf" | "allOf") => Role::SchemaList,
            (Role::Schema, "items" | "additionalProperties") => Role::Schema,
            (Role::Schema, k) if CHECKED_KEYWORDS.contains(&k) => Role::Data,
            (Role::Schema, _) => return None,
            _ => Role::Data,
        })
    }

    /// The role of an array's items in this role.
    pub fn of_item(self) -> Role {
        if self == Role::SchemaList {
            Role::Schema
        } else {
            Role::Data
        }
    }
}

/// `value`, read in `role`, with only the keys the check reads.
pub fn lean(value: &Value, role: Role) -> Value {
    match value {
        Value::Object(map) if role != Role::Data => Value::Object(
            map.iter()
                .filter_map(|(k, v)| role.of_key(k).map(|r| (k.clone(), lean(v, r))))
                .collect(),
        ),
        Value::Array(items) if role != Role::Data => {
            Value::Array(items.iter().map(|v| lean(v, role.of_item())).collect())
        }
        v => v.clone(),
    }
}
