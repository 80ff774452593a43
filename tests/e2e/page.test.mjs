// End-to-end test of the web page at GET /: the release binary serves it, a real headless
// Chromium (the system's /usr/bin/chromium, driven by playwright-core) uses it as an
// engineer would, and the test checks what the page shows against what the API says.
//
//   EXCAVATOR_DYN_BIN  the binary to start (default: target/release/excavator-dyn)
//   EXCAVATOR_DYN_URL  test a service that is already running instead (e.g. http://127.0.0.1:8080)
//   CHROMIUM           the browser (default: /usr/bin/chromium)
//
// Run: npm ci --prefix tests/e2e && node --test tests/e2e/   (or cargo test --test browser)

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { mkdtempSync, mkdirSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, "../..");
const output = join(here, "output");
const BIN = process.env.EXCAVATOR_DYN_BIN || join(root, "target/release/excavator-dyn");
const CHROMIUM = process.env.CHROMIUM || "/usr/bin/chromium";
const RUN_TIMEOUT = 120_000;

let server = null;
let serverLog = "";
let base = process.env.EXCAVATOR_DYN_URL || "";
let context;
let page;
let userDataDir;
const consoleErrors = [];

/** Start the binary on port 0 and read the address it bound from its log. */
function startServer() {
  return new Promise((resolveAddr, reject) => {
    server = spawn(BIN, ["serve", "--addr", "127.0.0.1:0"], {
      stdio: ["ignore", "pipe", "pipe"],
      env: { ...process.env, RUST_LOG: process.env.RUST_LOG || "info", NO_COLOR: "1" },
    });
    const timer = setTimeout(() => reject(new Error(`no address logged in 30 s:\n${serverLog}`)), 30_000);
    const onData = (chunk) => {
      serverLog += chunk.toString();
      const m = /listening on (http:\/\/[0-9.]+:[0-9]+)/.exec(serverLog);
      if (m) {
        clearTimeout(timer);
        resolveAddr(m[1]);
      }
    };
    server.stdout.on("data", onData);
    server.stderr.on("data", onData);
    server.on("error", (e) => reject(new Error(`cannot start ${BIN}: ${e.message}`)));
    server.on("exit", (code) => {
      clearTimeout(timer);
      reject(new Error(`${BIN} exited with ${code} before listening:\n${serverLog}`));
    });
  });
}

/** What the API itself says about the default run: the `run` and `modes` events. */
async function apiFacts(name) {
  const request = await (await fetch(`${base}/v1/examples/${name}`)).json();
  const controller = new AbortController();
  const res = await fetch(`${base}/v1/runs`, {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "application/x-ndjson" },
    body: JSON.stringify(request),
    signal: controller.signal,
  });
  assert.equal(res.status, 200, "POST /v1/runs with the example");
  const facts = { request };
  const decoder = new TextDecoder();
  let rest = "";
  try {
    for await (const chunk of res.body) {
      rest += decoder.decode(chunk, { stream: true });
      const lines = rest.split("\n");
      rest = lines.pop();
      for (const line of lines.filter(Boolean)) {
        const ev = JSON.parse(line);
        if (ev.event === "run") facts.samples = ev.samples;
        if (ev.event === "modes") facts.complexModes = ev.complex.length;
      }
      if (facts.samples !== undefined && facts.complexModes !== undefined) break;
    }
  } finally {
    controller.abort(); // the rest of the stream is not needed
  }
  return facts;
}

const hook = () => page.evaluate(() => structuredClone(window.__excavator));

async function waitForRun(what = "the run") {
  await page.waitForFunction(
    () => ["done", "failed", "refused", "cancelled"].includes(window.__excavator.state),
    null,
    { timeout: RUN_TIMEOUT },
  );
  const h = await hook();
  assert.equal(h.state, "done", `${what} ended as ${h.state}: ${await page.textContent("#run-alert")}`);
  return h;
}

before(async () => {
  if (!base) base = await startServer();
  userDataDir = mkdtempSync(join(tmpdir(), "excavator-dyn-chromium-"));
  context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    args: [
      "--headless",
      "--no-sandbox",
      "--disable-gpu",
      "--disable-quic",
      "--no-first-run",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
    ],
    viewport: { width: 1440, height: 1000 },
  });
  page = context.pages()[0] ?? (await context.newPage());
  page.on("console", (m) => {
    if (m.type() === "error") consoleErrors.push(m.text());
  });
  page.on("pageerror", (e) => consoleErrors.push(`page error: ${e.message}`));
  mkdirSync(output, { recursive: true });
});

after(async () => {
  await context?.close();
  if (userDataDir) rmSync(userDataDir, { recursive: true, force: true });
  if (server && server.exitCode === null) {
    server.removeAllListeners("exit");
    server.kill("SIGTERM");
  }
});

test("the page loads from the binary with no console error", { timeout: 60_000 }, async () => {
  const res = await page.goto(`${base}/`);
  assert.equal(res.status(), 200);
  assert.match(res.headers()["content-type"], /^text\/html/);
  await page.waitForFunction(() => window.__excavator?.ready === true, null, { timeout: 30_000 });
  // The form shows the default machine's values, read from the example by pointer.
  const example = await (await fetch(`${base}/v1/examples/excavator-16t-80c`)).json();
  assert.equal(await page.inputValue("#f-t-end"), String(example.sampling.t_end_s));
  assert.equal(await page.inputValue("#f-direct-method"), example.direct.method);
  assert.equal(await page.inputValue("#f-oil-temperature"), String(example.model.oil.temperature_c));
  assert.deepEqual(JSON.parse(await page.inputValue("#editor")), example);
  // Every control is labelled.
  const unlabelled = await page.evaluate(() =>
    [...document.querySelectorAll("input, select, textarea")]
      .filter((e) => e.labels.length === 0 && !e.getAttribute("aria-label"))
      .map((e) => e.id || e.name),
  );
  assert.deepEqual(unlabelled, []);
  assert.deepEqual(consoleErrors, []);
});

let facts;

test("the default run streams into every plot", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  facts = await apiFacts("excavator-16t-80c");
  assert.ok(facts.samples > 1, `the run event announces ${facts.samples} samples`);
  await page.click("#run");
  const h = await waitForRun("the default run");
  assert.equal(h.samplesExpected, facts.samples);
  assert.equal(h.samplesReceived, facts.samples);
  assert.equal(h.samplesPlotted, facts.samples);
  for (const name of ["theta0", "theta1", "theta3", "theta4", "far"]) {
    assert.equal(h.plots[name].points, facts.samples, `points in the ${name} plot`);
    assert.equal(h.plots[name].runs, 1, `runs in the ${name} plot`);
  }
  // exact and direct overlaid
  assert.equal(h.plots.theta3.series, 2);
  const progress = await page.$eval("#progress", (p) => [p.value, p.max]);
  assert.deepEqual(progress, [facts.samples, facts.samples]);
  assert.match(await page.textContent("#progress-text"), new RegExp(`${facts.samples} / ${facts.samples}`));
  assert.equal(await page.locator("#plot-theta3 canvas").count(), 1);
  await page.screenshot({ path: join(output, "default-run.png"), fullPage: true });
  assert.deepEqual(consoleErrors, []);
});

test("the eigenvalue table has one row per complex mode", async () => {
  assert.ok(facts, "needs the default run");
  const rows = await page.locator("#modes table.modes-table tbody tr").count();
  assert.equal(rows, facts.complexModes);
  const head = await page.locator("#modes table.modes-table thead th").allTextContents();
  for (const col of ["f [Hz]", "ζ [–]", "Period [s]", "τ [s]", "Dominant", "Kind"]) {
    assert.ok(head.includes(col), `column ${col} in ${head}`);
  }
});

test("the summary shows stability, damping times and the cross-check", async () => {
  const stability = await page.textContent("#stability-table");
  for (const label of ["Far-track minimum", "Dynamic margin", "Track lift-off", "Static stability ratio", "Cross-check"]) {
    assert.ok(stability.includes(label), `${label} in the stability table`);
  }
  // Whether the machine lifts off is the numerics' finding (tests/paper.rs), not the page's:
  // here only that the flag is shown.
  assert.match(stability, /Track lift-off(no|YES)/);
  const coordinateRows = await page.locator("#coordinates table.coords-table tbody tr").count();
  assert.equal(coordinateRows, 6, "one row per coordinate θ0 … θ5");
  const damping = await page.locator("#coordinates table.coords-table tbody tr").first().locator("td").nth(4).textContent();
  assert.ok(Number.parseFloat(damping) > 0, `damping time ${damping}`);
});

test("compare 80 °C vs 90 °C draws two runs on the same axes", { timeout: 2 * RUN_TIMEOUT + 30_000 }, async () => {
  await page.click("#compare");
  await page.waitForFunction(() => window.__excavator.runs.length === 2, null, { timeout: 30_000 });
  const h = await waitForRun("the comparison");
  assert.deepEqual(
    h.runs.map((r) => [r.label, r.state]),
    [
      ["80 °C", "done"],
      ["90 °C", "done"],
    ],
  );
  for (const name of ["theta0", "theta1", "theta3", "theta4", "far"]) {
    assert.equal(h.plots[name].runs, 2, `runs in the ${name} plot`);
    assert.ok(h.plots[name].series >= 2, `series in the ${name} plot: ${h.plots[name].series}`);
  }
  const legend = await page.textContent("#plot-theta3 .u-legend");
  assert.ok(legend.includes("80 °C") && legend.includes("90 °C"), legend);
  assert.equal(await page.locator("#modes table.modes-table").count(), 2);
  await page.screenshot({ path: join(output, "compare-80-90.png"), fullPage: true });
  assert.deepEqual(consoleErrors, []);
});

test("a kept reference is drawn under the next run", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  await page.click("#keep-reference");
  await page.fill("#f-t-end", "2");
  await page.click("#run");
  const h = await waitForRun("the run over the reference");
  assert.equal(h.runs.length, 2);
  assert.match(h.runs[0].label, /^reference/);
  assert.equal(h.plots.theta3.runs, 2);
  assert.equal(h.samplesPlotted, h.samplesExpected);
  await page.click("#clear-reference");
  await page.waitForFunction(() => window.__excavator.runs.length === 1);
});

test("a rejected request shows each error next to what it names", { timeout: 60_000 }, async () => {
  // A negative member mass: not a form field, so it is listed under the JSON editor.
  const request = structuredClone(facts.request);
  request.model.members[2].mass_kg = -1;
  await page.fill("#editor", JSON.stringify(request, null, 2));
  await page.click("#run");
  const item = page.locator('#problem-list li[data-pointer="/model/members/2/mass_kg"]');
  await item.waitFor({ state: "visible", timeout: 30_000 });
  assert.match(await item.textContent(), /mass_kg/);
  assert.equal((await hook()).state, "refused");
  assert.equal(await page.isVisible("#run-alert"), true);

  // A form field's own pointer: the message sits at the field, which is marked invalid.
  request.model.members[2].mass_kg = 1700;
  request.sampling.t_end_s = -1;
  await page.fill("#editor", JSON.stringify(request, null, 2));
  await page.click("#run");
  const fieldError = page.locator("#f-t-end-error");
  await fieldError.waitFor({ state: "visible", timeout: 30_000 });
  assert.equal(await page.getAttribute("#f-t-end", "aria-invalid"), "true");
  const describedBy = await page.getAttribute("#f-t-end", "aria-describedby");
  assert.ok(describedBy.split(" ").includes("f-t-end-error"), describedBy);
  assert.ok((await fieldError.textContent()).length > 0);

  // Fixing it in the form clears the mark.
  await page.fill("#f-t-end", "10");
  await page.waitForFunction(() => !document.querySelector("#f-t-end").hasAttribute("aria-invalid"));
  const uncaught = consoleErrors.filter((e) => e.startsWith("page error"));
  assert.deepEqual(uncaught, []);
});

test("keyboard only: tab order reaches the form and Run, focus is visible", async () => {
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.__excavator?.ready === true);
  const order = [];
  for (let i = 0; i < 40; i++) {
    await page.keyboard.press("Tab");
    order.push(await page.evaluate(() => document.activeElement.id || document.activeElement.tagName));
  }
  const at = (id) => order.indexOf(id);
  assert.ok(at("example") >= 0 && at("f-oil-temperature") > at("example"), order.join(" "));
  assert.ok(at("run") > at("f-direct-rtol"), order.join(" "));
  await page.focus("#run");
  const outline = await page.$eval("#run", (b) => getComputedStyle(b).outlineStyle);
  assert.notEqual(outline, "none");
  assert.equal(await page.evaluate(() => document.activeElement.tagName), "BUTTON");
});

test("the page fits a phone's width and the plots follow it", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  await page.setViewportSize({ width: 390, height: 844 });
  await page.click("#run");
  await waitForRun("the run on a phone");
  await page.waitForTimeout(300); // ResizeObserver → the next frame
  const { scroll, inner, canvas } = await page.evaluate(() => ({
    scroll: document.documentElement.scrollWidth,
    inner: window.innerWidth,
    canvas: document.querySelector("#plot-theta3 canvas").getBoundingClientRect().width,
  }));
  assert.ok(scroll <= inner + 1, `no horizontal scroll: ${scroll} > ${inner}`);
  assert.ok(canvas <= inner && canvas > 200, `plot width ${canvas} at a ${inner} px viewport`);
  await page.screenshot({ path: join(output, "phone.png"), fullPage: true });
  await page.setViewportSize({ width: 1440, height: 1000 });
});
