//! The web page in a real browser: runs the end-to-end tests in `tests/e2e/` (node's test
//! runner driving the system's headless Chromium through playwright-core) against the
//! binary cargo just built.
//!
//! Needs `/usr/bin/chromium` and `tests/e2e/node_modules` (`bash ci/install-test-tools.sh`
//! installs both). Without them the test prints why and passes, unless
//! `EXCAVATOR_DYN_REQUIRE_TOOLS=1` (CI), where a missing tool fails it.

use std::path::Path;
use std::process::Command;

const CHROMIUM: &str = "/usr/bin/chromium";

fn tools_required() -> bool {
    std::env::var("EXCAVATOR_DYN_REQUIRE_TOOLS").is_ok_and(|v| v == "1")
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
    match Command::new("node").arg("--version").output() {
        Ok(out) if out.status.success() => None,
        _ => Some("node not found on PATH (apt-get install -y nodejs npm)".into()),
    }
}

#[test]
fn web_page_in_headless_chromium() {
    let e2e = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/e2e");
    if let Some(why) = missing_tool(&e2e) {
        assert!(
            !tools_required(),
            "EXCAVATOR_DYN_REQUIRE_TOOLS=1 but {why}; run `bash ci/install-test-tools.sh`"
        );
        println!("skipped: {why}; run `bash ci/install-test-tools.sh` to enable this test");
        return;
    }
    // `node --test` with no file finds tests/e2e/*.test.mjs (node_modules excluded).
    let status = Command::new("node")
        .arg("--test")
        .current_dir(&e2e)
        .env("EXCAVATOR_DYN_BIN", env!("CARGO_BIN_EXE_excavator-dyn"))
        .env_remove("EXCAVATOR_DYN_URL")
        .status()
        .expect("start node");
    assert!(
        status.success(),
        "the browser tests failed ({status}); screenshots are in {}",
        e2e.join("output").display()
    );
}
