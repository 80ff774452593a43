//! Embeds the request schema that the strict check reads (`src/model/strict.rs`):
//! `api/request.schema.json` with only the keys the check uses (a quarter of it), so that a
//! command-line run, a process of its own, does not read the rest before its integration
//! starts.
//!
//! And, for the statically linked build (`ci/build-dist.sh`, the container image's), asks
//! the linker to put the functions a command-line run executes together at the start of the
//! code (`src/text-order.txt`, written by `ci/text-order.sh`): fewer pages mapped, faulted
//! in and unmapped per process. Only where the linker is lld (Rust's default on
//! x86_64-unknown-linux-gnu); elsewhere the build is as before.

#[path = "src/model/schema_roles.rs"]
mod schema_roles;

use std::path::Path;

fn main() {
    const SCHEMA: &str = "api/request.schema.json";
    println!("cargo:rerun-if-changed={SCHEMA}");
    println!("cargo:rerun-if-changed=src/model/schema_roles.rs");
    order_text();
    let text = std::fs::read_to_string(SCHEMA).expect("api/request.schema.json is readable");
    let full: serde_json::Value = serde_json::from_str(&text).expect("the request schema is JSON");
    let lean = schema_roles::lean(&full, schema_roles::Role::Schema);
    let out = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    std::fs::write(Path::new(&out).join("request.lean.json"), lean.to_string())
        .expect("the lean schema is written");
}

/// The symbol ordering for the statically linked x86_64 Linux build.
fn order_text() {
    const ORDER: &str = "src/text-order.txt";
    println!("cargo:rerun-if-changed={ORDER}");
    let cfg = |key: &str| std::env::var(key).unwrap_or_default();
    let static_crt = cfg("CARGO_CFG_TARGET_FEATURE")
        .split(',')
        .any(|f| f == "crt-static");
    let lld_default = cfg("TARGET") == "x86_64-unknown-linux-gnu";
    if !(static_crt && lld_default && Path::new(ORDER).exists()) {
        return;
    }
    let dir = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let order = Path::new(&dir).join(ORDER);
    println!(
        "cargo:rustc-link-arg-bins=-Wl,--symbol-ordering-file={}",
        order.display()
    );
    // Names of another build that this one does not have are skipped, silently.
    println!("cargo:rustc-link-arg-bins=-Wl,--no-warn-symbol-ordering");
}
