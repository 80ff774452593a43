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
    if !static_crt || !Path::new(ORDER).exists() {
        return;
    }
    // rustc links x86_64-unknown-linux-gnu with its own lld from 1.90 on (Cargo.toml's
    // floor is older); a build that picks its own linker may not take lld's flags.
    let rustc = cfg("RUSTC");
    let version = std::process::Command::new(if rustc.is_empty() { "rustc" } else { &rustc })
        .arg("--version")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default();
    let minor = version
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.split('.').nth(1))
        .and_then(|m| m.parse::<u32>().ok())
        .unwrap_or(0);
    let flags = cfg("CARGO_ENCODED_RUSTFLAGS");
    let own_linker = flags.contains("linker") || flags.contains("fuse-ld");
    let lld_default = cfg("TARGET") == "x86_64-unknown-linux-gnu" && minor >= 90 && !own_linker;
    if !lld_default {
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
