//! Embeds the request schema that the strict check reads (`src/model/strict.rs`):
//! `api/request.schema.json` with only the keys the check uses (a quarter of it), so that a
//! command-line run, a process of its own, does not read the rest before its integration
//! starts.

#[path = "src/model/schema_roles.rs"]
mod schema_roles;

use std::path::Path;

fn main() {
    const SCHEMA: &str = "api/request.schema.json";
    println!("cargo:rerun-if-changed={SCHEMA}");
    println!("cargo:rerun-if-changed=src/model/schema_roles.rs");
    let text = std::fs::read_to_string(SCHEMA).expect("api/request.schema.json is readable");
    let full: serde_json::Value = serde_json::from_str(&text).expect("the request schema is JSON");
    let lean = schema_roles::lean(&full, schema_roles::Role::Schema);
    let out = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    std::fs::write(Path::new(&out).join("request.lean.json"), lean.to_string())
        .expect("the lean schema is written");
}
