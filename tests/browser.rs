//! The web page: its pure helpers (`tests/e2e/lib.test.mjs`, node only, no browser) and the
//! page itself in a real browser (`tests/e2e/page.test.mjs`: node's test runner driving the
//! system's headless Chromium through playwright-core) against the binary cargo just built.
//!
//! The helpers' tests always run and fail without node. The browser test needs
//! `/usr/bin/chromium` and `tests/e2e/node_modules` (`bash ci/install-test-tools.sh`
//! installs both); without them it says why on stderr and passes on a developer's machine, but
//! fails wherever `CI` is set (as every CI service sets it) or `EXCAVATOR_DYN_REQUIRE_TOOLS=1`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

const CHROMIUM: &str = "/usr/bin/chromium";

fn e2e() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e")
}

/// Whether a missing tool fails the test: in CI (`CI` set to anything but "" / "0" /
/// "false") or when asked for explicitly.
fn tools_required() -> bool {
    let set = |name: &str| {
        std::env::var(name).is_ok_and(|v| {
            let v = v.trim().to_ascii_lowercase();
            !(v.is_empty() || v == "0" || v == "false")
        })
    };
    set("CI") || set("EXCAVATOR_DYN_REQUIRE_TOOLS")
}

fn node_version() -> Option<String> {
    let out = Command::new("node").arg("--version").output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Why the browser test cannot run here, if it cannot.
fn missing_tool(e2e: &Path) -> Option<String> {
    if !Path::new(CHROMIUM).exists() {
        return Some(format!(
            "{CHROMIUM} not found (apt-get install -y chromium)"
        ));
    }
    if !e2e.join("node_modules/playwright-core").is_dir() {
        return Some(format!(
            "{} missing (npm ci --prefix tests/e2e)",
            e2e.join("node_modules").display()
        ));
    }
    match node_version() {
        Some(_) => None,
        None => Some("node not found on PATH (apt-get install -y nodejs npm)".into()),
    }
}

/// `node --test <file>` in tests/e2e; panics with `what` on a failure.
fn node_test(file: &str, what: &str) {
    let status = Command::new("node")
        .args(["--test", file])
        .current_dir(e2e())
        .env("EXCAVATOR_DYN_BIN", env!("CARGO_BIN_EXE_excavator-dyn"))
        .env_remove("EXCAVATOR_DYN_URL")
        .status()
        .expect("start node");
    assert!(status.success(), "{what} failed ({status})");
}

#[test]
fn page_helpers_in_node() {
    assert!(
        node_version().is_some(),
        "node not found on PATH: the page's helper tests need it (apt-get install -y nodejs)"
    );
    node_test(
        "lib.test.mjs",
        "the page's helper tests (tests/e2e/lib.test.mjs)",
    );
}

#[test]
fn web_page_in_headless_chromium() {
    let e2e = e2e();
    if let Some(why) = missing_tool(&e2e) {
        assert!(
            !tools_required(),
            "CI (or EXCAVATOR_DYN_REQUIRE_TOOLS) is set but {why}; run `bash ci/install-test-tools.sh`"
        );
        // Loudly: io::stderr() is not captured by the test harness (only the print macros
        // are), so a skip shows on the terminal instead of reading as a silent `ok`.
        let _ = writeln!(
            std::io::stderr(),
            "\nSKIPPED web_page_in_headless_chromium: {why}; run `bash ci/install-test-tools.sh` to enable it\n"
        );
        return;
    }
    node_test(
        "page.test.mjs",
        &format!(
            "the browser tests (screenshots are in {})",
            e2e.join("output").display()
        ),
    );
}
