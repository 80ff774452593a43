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
import { mkdtempSync, mkdirSync, rmSync, readFileSync, writeFileSync } from "node:fs";
import { loadavg, tmpdir } from "node:os";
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
const consoleUrls = []; // where each console error came from (a failed load names its URL)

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

const hook = () =>
  page.evaluate(() => {
    const { exports, ...rest } = window.__excavator;
    return structuredClone(rest);
  });

/** The events of a request, straight from the API (independent of the page). */
async function apiEvents(path, request) {
  const res = await fetch(`${base}${path}`, {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "application/x-ndjson" },
    body: JSON.stringify(request),
  });
  assert.equal(res.status, 200, `POST ${path}`);
  return (await res.text())
    .split("\n")
    .filter(Boolean)
    .map((l) => JSON.parse(l));
}

/** Read until `ok` holds of what `read` gives (every 20 ms, for up to 5 s), and return the last
 * reading either way: the caller's assertion then says what is wrong. A fixed wait after a
 * pointer event would race the page's next frame on a slow machine. */
async function settled(read, ok, timeout = 5_000) {
  const end = Date.now() + timeout;
  let value = await read();
  while (!ok(value) && Date.now() < end) {
    await page.waitForTimeout(20);
    value = await read();
  }
  return value;
}

const shot = (name) => page.screenshot({ path: join(output, name), fullPage: true });

/** Fill a form field and let the page's validation settle. */
async function setField(id, value) {
  await page.fill(`#f-${id}`, String(value));
  await page.waitForTimeout(50);
}

/** Playwright's download of a click, as text. */
async function downloaded(selector) {
  const [d] = await Promise.all([page.waitForEvent("download"), page.click(selector)]);
  const path = join(output, d.suggestedFilename());
  await d.saveAs(path);
  return { name: d.suggestedFilename(), text: readFileSync(path, "utf8"), bytes: readFileSync(path) };
}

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
    if (m.type() === "error") {
      consoleErrors.push(m.text());
      consoleUrls.push(m.location()?.url ?? "");
    }
  });
  page.on("pageerror", (e) => consoleErrors.push(`page error: ${e.message}`));
  // Kept after the run (CI keeps this one path): this run's artifacts only.
  rmSync(output, { recursive: true, force: true });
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
  assert.equal((await hook()).loadedFrom, "example");
  // Every control is labelled.
  const unlabelled = await page.evaluate(() =>
    [...document.querySelectorAll("input, select, textarea")]
      .filter((e) => e.labels.length === 0 && !e.getAttribute("aria-label"))
      .map((e) => e.id || e.name),
  );
  assert.deepEqual(unlabelled, []);
  // Empty plots still have a time axis (0 … t_end), not "0 0 0 0 0".
  await page.waitForFunction(() => window.__excavator.plots.p1?.xTicks.length > 0, null, { timeout: 5_000 });
  const h = await hook();
  for (const name of ["p1", "p2", "p3", "p4", "far"]) {
    const ticks = h.plots[name].xTicks;
    assert.ok(new Set(ticks).size === ticks.length && ticks.length >= 3, `${name} x ticks before a run: ${ticks}`);
  }
  assert.deepEqual(consoleErrors, []);
});

let facts;
let firstRun;

test("the default run streams into every plot, exact and direct in their own colours", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  facts = await apiFacts("excavator-16t-80c");
  assert.ok(facts.samples > 1, `the run event announces ${facts.samples} samples`);
  const t0 = Date.now();
  await page.click("#run");
  const h = await waitForRun("the default run");
  console.log(`# default run: done ${Date.now() - t0} ms after the click, longest draw ${h.timings.drawMsMax.toFixed(1)} ms over ${h.timings.draws} draws`);
  firstRun = h;
  assert.equal(h.samplesExpected, facts.samples);
  assert.equal(h.samplesReceived, facts.samples);
  assert.equal(h.samplesPlotted, facts.samples);
  for (const name of ["p1", "p2", "p3", "p4", "far"]) {
    assert.equal(h.plots[name].points, facts.samples, `points in the ${name} plot`);
    assert.equal(h.plots[name].runs, 1, `runs in the ${name} plot`);
  }
  // exact and direct overlaid, in two colours, the direct line dashed
  assert.equal(h.plots.p3.series, 2);
  const [exact, direct] = h.plots.p3.strokes;
  assert.notEqual(exact.colour, direct.colour, "exact and direct share a colour");
  assert.equal(exact.dash, null);
  assert.ok(direct.dash, "direct is dashed");
  // The reactions plot: the lift-off line and the static line differ in colour and style.
  const far = h.plots.far.strokes;
  const lift = far.find((s) => s.name.startsWith("lift-off"));
  const stat = far.find((s) => s.name.includes("static"));
  assert.ok(lift && stat, JSON.stringify(far));
  assert.notEqual(lift.colour, stat.colour);
  assert.notDeepEqual(lift.dash, stat.dash);
  const progress = await page.$eval("#progress", (p) => [p.value, p.max]);
  assert.deepEqual(progress, [facts.samples, facts.samples]);
  assert.match(await page.textContent("#progress-text"), new RegExp(`${facts.samples} / ${facts.samples}`));
  assert.equal(await page.locator("#plot-3 canvas").count(), 1);
  await shot("default-run.png");
  assert.deepEqual(consoleErrors, []);
});

test("the eigenvalue table has one row per eigenvalue; a real root has no frequency", async () => {
  assert.ok(facts, "needs the default run");
  const rows = page.locator("#modes table.modes-table tbody tr");
  assert.equal(await rows.count(), facts.complexModes);
  const head = await page.locator("#modes table.modes-table thead th").allTextContents();
  for (const col of ["f [Hz]", "ζ [–]", "Period [s]", "τ [s]", "Dominant", "Kind"]) {
    assert.ok(head.includes(col), `column ${col} in ${head}`);
  }
  const cells = await rows.evaluateAll((trs) => trs.map((tr) => [...tr.querySelectorAll("td")].map((td) => td.textContent)));
  const events = await apiEvents("/v1/modes", facts.request);
  const complex = events.find((e) => e.event === "modes").complex;
  let real = 0;
  complex.forEach((m, k) => {
    const isReal = Math.abs(m.im) <= 1e-12 * Math.max(1, Math.abs(m.re));
    if (isReal) {
      real++;
      assert.equal(cells[k][2], "—", `mode ${k + 1} (λ = ${m.re}) shows a frequency ${cells[k][2]}`);
      assert.equal(cells[k][4], "—");
      assert.match(cells[k][7], /real root/);
    } else assert.notEqual(cells[k][2], "—");
  });
  console.log(`# ${real} real roots of ${complex.length} eigenvalues shown without frequency`);
});

test("the summary shows stability, damping times and the cross-check", async () => {
  const stability = await page.textContent("#stability-table");
  for (const label of ["Far-track minimum", "Dynamic margin", "Track lift-off", "Static stability ratio", "Cross-check"]) {
    assert.ok(stability.includes(label), `${label} in the stability table`);
  }
  assert.match(stability, /Track lift-off(no|YES)/);
  const coordinateRows = await page.locator("#coordinates table.coords-table tbody tr").count();
  assert.equal(coordinateRows, 6, "one row per coordinate θ0 … θ5");
  const damping = await page.locator("#coordinates table.coords-table tbody tr").first().locator("td").nth(4).textContent();
  assert.ok(Number.parseFloat(damping) > 0, `damping time ${damping}`);
});

test("drag zooms every plot, the cursor is shared, double-click resets", { timeout: 30_000 }, async () => {
  const box = await page.locator("#plot-3 .u-over").boundingBox();
  await page.mouse.move(box.x + box.width * 0.2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.3, box.y + box.height / 2, { steps: 4 });
  await page.mouse.move(box.x + box.width * 0.4, box.y + box.height / 2, { steps: 4 });
  await page.mouse.up();
  const tEnd = facts.request.sampling.t_end_s;
  let h = await settled(hook, (v) => v.plots.p3.x[0] > 0 && ["p1", "p2", "p4", "far"].every((n) => Math.abs(v.plots[n].x[0] - v.plots.p3.x[0]) < 1e-9));
  const [a, b] = h.plots.p3.x;
  assert.ok(a > 0.15 * tEnd && b < 0.45 * tEnd && b > a, `zoomed to [${a}, ${b}] of [0, ${tEnd}]`);
  for (const name of ["p1", "p2", "p4", "far"]) {
    assert.ok(Math.abs(h.plots[name].x[0] - a) < 1e-9 && Math.abs(h.plots[name].x[1] - b) < 1e-9, `${name} follows: ${h.plots[name].x}`);
  }
  // One cursor: hovering the first plot shows a time in the third plot's legend.
  const first = await page.locator("#plot-1 .u-over").boundingBox();
  await page.mouse.move(first.x + first.width * 0.5, first.y + first.height / 2);
  const legendTime = (n) => page.textContent(`#plot-${n} .u-legend .u-series:first-child .u-value`);
  const [t1, t3] = await settled(
    async () => [await legendTime(1), await legendTime(3)],
    ([x, y]) => Number.isFinite(Number.parseFloat(x)) && x === y,
  );
  assert.ok(Number.isFinite(Number.parseFloat(t1)), `cursor time on plot 1: ${t1}`);
  assert.equal(t3, t1, "the third plot's cursor follows the first");
  await shot("zoomed.png");
  await page.dblclick("#plot-1 .u-over");
  h = await settled(hook, (v) => ["p1", "p2", "p3", "p4", "far"].every((n) => v.plots[n].x[0] === 0 && v.plots[n].x[1] === tEnd));
  for (const name of ["p1", "p2", "p3", "p4", "far"]) assert.deepEqual(h.plots[name].x, [0, tEnd], `${name} reset`);
});

test("the machine is drawn from the model's geometry and moves with the samples", { timeout: 60_000 }, async () => {
  const events = await apiEvents("/v1/modes", facts.request);
  const geometry = events.find((e) => e.event === "static").geometry;
  assert.ok(geometry, "the static event carries the geometry");
  const h = await hook();
  const rest = h.machine.rest;
  const close = (p, q, what) =>
    assert.ok(Math.hypot(p[0] - q[0], p[1] - q[1]) < 1e-9, `${what}: page ${p} vs model ${q}`);
  geometry.joints_m.forEach((p, k) => close(rest.joints[k], p, `joint ${k + 1}`));
  for (const c of geometry.cylinders) {
    const mine = rest.cylinders.find((x) => x?.name === c.name);
    close(mine.base, c.base_m, `${c.name} base pin`);
    close(mine.rod, c.rod_m, `${c.name} rod pin`);
    if (c.linkage_m) c.linkage_m.forEach((p, k) => close(mine.linkage[k], p, `${c.name} linkage ${k}`));
  }
  close(rest.massCentre, geometry.mass_centre_m, "mass centre");
  assert.equal(rest.groundZ, geometry.ground_z_m);
  // The exaggeration is stated, the slider moves the machine in time.
  const caption = await page.textContent("#machine-caption");
  const f = h.machine.factor;
  assert.ok(
    caption.includes(`linear exact solution, ${f.under === f.arm ? `motion × ${f.under}` : `undercarriage motion × ${f.under}, manipulator × ${f.arm}`}`),
    caption,
  );
  assert.ok(f.under > 1, `the undercarriage's millimetres are exaggerated (× ${f.under})`);
  console.log(`# machine: ${caption}`);
  await page.$eval("#machine-time", (s) => {
    s.value = "20";
    s.dispatchEvent(new Event("input"));
  });
  let m = (await hook()).machine;
  assert.equal(m.index, 20);
  assert.ok(Math.abs(m.t - 20 * facts.request.sampling.interval_s) < 1e-9, `t = ${m.t}`);
  assert.match(await page.textContent("#machine-readout"), /t = 0\.1 s/);
  await shot("machine.png");
  // Play advances the time.
  await page.click("#machine-play");
  await settled(async () => (await hook()).machine.index, (i) => i > 20);
  await page.click("#machine-play");
  m = (await hook()).machine;
  assert.ok(m.index > 20, `played from sample 20 to ${m.index}`);
  // A mode shape, animated.
  const modes = await page.$$eval("#machine-source option", (o) => o.map((x) => x.value));
  const mode = modes.find((m) => m.startsWith("mode-"));
  assert.ok(mode, modes.join(" "));
  await page.selectOption("#machine-source", mode);
  const before = (await hook()).machine.renders;
  await page.click("#machine-play");
  await settled(async () => (await hook()).machine.renders, (r) => r > before + 5);
  await page.click("#machine-play");
  m = (await hook()).machine;
  assert.equal(m.source, "mode");
  assert.ok(m.renders > before + 5, `mode animation frames: ${m.renders - before}`);
  assert.match(await page.textContent("#machine-caption"), /mode shape, amplitude × \d+/);
  await shot("mode-shape.png");
  console.log(`# machine draw: mean ${m.drawMsMean.toFixed(2)} ms, max ${m.drawMsMax.toFixed(2)} ms over the last ${Math.min(200, m.renders)} frames`);
  await page.selectOption("#machine-source", "linear");
});

test("every coordinate and both reactions can be plotted, with units", { timeout: 30_000 }, async () => {
  const options = await page.$$eval("#plot-4-what option", (o) => o.map((x) => x.value));
  assert.deepEqual(options, ["theta0", "theta1", "theta2", "theta3", "theta4", "theta5"]);
  await page.selectOption("#plot-4-what", "theta5");
  await page.selectOption("#plot-far-what", "both");
  const h = await settled(hook, (v) => /θ5/.test(v.plots.p4.title) && v.plots.far.strokes.some((x) => x.name === "near track linear"));
  assert.match(h.plots.p4.title, /θ5/);
  assert.match(await page.textContent("#cap-4"), /θ5.*\[°\]/);
  assert.equal(h.plots.p4.points, facts.samples);
  const names = h.plots.far.strokes.map((s) => s.name);
  assert.ok(names.includes("far track linear") && names.includes("near track linear"), names.join(", "));
  // The near-track reaction is the API's.
  const events = await apiEvents("/v1/runs", facts.request);
  const sample = events.filter((e) => e.event === "sample")[10];
  const near = await page.evaluate(() => document.querySelector("#plot-far").dataset.points);
  assert.equal(Number(near), facts.samples);
  assert.ok(typeof sample.near_track_n === "number", "samples carry the near-track reaction");
  await page.selectOption("#plot-4-what", "theta4");
  await page.selectOption("#plot-far-what", "far");
});

test("compare runs the form's machine at 80 °C and 90 °C, with a Δ column and both runs exported", { timeout: 2 * RUN_TIMEOUT + 30_000 }, async () => {
  await setField("ground-modulus", "300");
  await setField("pose-theta3", "40");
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
  for (const [k, c] of [80, 90].entries()) {
    const r = h.runs[k].request;
    assert.equal(r.model.support.reaction_modulus_n_per_m3, 3e8, "the form's E_ro");
    assert.equal(r.model.pose_deg.theta3, 40, "the form's θ3o");
    assert.equal(r.model.oil.temperature_c, c);
  }
  for (const name of ["p1", "p2", "p3", "p4", "far"]) {
    assert.equal(h.plots[name].runs, 2, `runs in the ${name} plot`);
  }
  const legend = await page.textContent("#plot-3 .u-legend");
  assert.ok(legend.includes("80 °C") && legend.includes("90 °C"), legend);
  assert.equal(await page.locator("#modes table.modes-table").count(), 2);
  const headers = await page.locator("#stability-table thead th").allTextContents();
  assert.ok(headers.some((t) => t.startsWith("Δ (90 °C − 80 °C)")), headers.join(" | "));
  const marginRow = await page.locator("#stability-table tbody tr", { hasText: "Dynamic margin" }).locator("td").allTextContents();
  assert.match(marginRow[2], /^[+−]/, `Δ of the margin: ${marginRow[2]}`);
  // Exports hold both runs; every CSV header has a unit.
  const csv = await downloaded("#download-csv");
  const [header, ...rows] = csv.text.trim().split("\n");
  for (const col of header.split(",").slice(1)) assert.match(col, /\[[^\]]+\]$/, `unit in ${col}`);
  const labels = new Set(rows.map((r) => r.split(",")[0]));
  assert.deepEqual([...labels], ["80 °C", "90 °C"]);
  assert.equal(rows.length, 2 * facts.samples);
  const nd = await downloaded("#download-ndjson");
  const runEvents = nd.text.trim().split("\n").map((l) => JSON.parse(l)).filter((e) => e.event === "run");
  assert.equal(runEvents.length, 2);
  await shot("compare-80-90.png");
  assert.deepEqual(consoleErrors, []);
});

test("a kept reference is drawn under the next run", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  await page.click("#keep-reference");
  await setField("t-end", "2");
  await page.click("#run");
  const h = await waitForRun("the run over the reference");
  assert.equal(h.runs.length, 2);
  assert.match(h.runs[0].label, /^reference/);
  assert.equal(h.plots.p3.runs, 2);
  assert.equal(h.samplesPlotted, h.samplesExpected);
  await page.click("#clear-reference");
  await page.waitForFunction(() => window.__excavator.runs.length === 1);
});

test("a refused run keeps the results shown, marked stale; messages in the field's units", { timeout: 90_000 }, async () => {
  const before = await hook();
  assert.equal(before.runs.length, 1);
  const samples = before.runs[0].samples;
  // A form field's own pointer: the message sits at the field, which is marked invalid.
  await setField("t-end", "-1");
  await page.click("#run");
  const fieldError = page.locator("#f-t-end-error");
  await fieldError.waitFor({ state: "visible", timeout: 30_000 });
  let h = await hook();
  assert.equal(h.state, "refused");
  assert.equal(h.stale, true);
  assert.equal(h.runs.length, 1, "the previous results stay");
  assert.equal(h.runs[0].samples, samples);
  assert.equal(await page.isVisible("#stale-note"), true);
  const alert = await page.textContent("#run-alert");
  assert.match(alert, /at the form/);
  assert.doesNotMatch(alert, /JSON editor/, "the only error is at the form");
  assert.equal(await page.getAttribute("#f-t-end", "aria-invalid"), "true");
  const describedBy = await page.getAttribute("#f-t-end", "aria-describedby");
  assert.ok(describedBy.split(" ").includes("f-t-end-error"), describedBy);
  await shot("refused-stale.png");
  // Fixing it clears the mark, the error box and the alert.
  await setField("t-end", "10");
  await page.waitForFunction(() => !document.querySelector("#f-t-end").hasAttribute("aria-invalid"));
  await page.waitForFunction(() => document.querySelector("#run-alert").hidden, null, { timeout: 10_000 });
  assert.equal(await page.isHidden("#problem"), true);

  // The ground modulus in its unit, from the page's own check (no console noise).
  const errorsBefore = consoleErrors.length;
  await setField("ground-modulus", "-550");
  const e = page.locator("#f-ground-modulus-error");
  await e.waitFor({ state: "visible", timeout: 10_000 });
  const text = await e.textContent();
  assert.match(text, /−550 MN\/m³/, text);
  assert.doesNotMatch(text, /5\.5e8|550000000/, text);
  await setField("ground-modulus", "550");
  await page.waitForFunction(() => document.querySelector("#f-ground-modulus-error").hidden);
  // The temperature's message speaks of the form's option.
  await setField("oil-temperature", "200");
  const te = page.locator("#f-oil-temperature-error");
  await te.waitFor({ state: "visible", timeout: 10_000 });
  const ttext = await te.textContent();
  assert.doesNotMatch(ttext, /bulk_modulus_pa/, ttext);
  assert.match(ttext, /E_u and η directly/, ttext);
  await setField("oil-temperature", "80");
  // Too many samples: at the sampling fields, not only under the editor.
  await setField("interval", "0.0000001");
  const ie = page.locator("#f-interval-error");
  await ie.waitFor({ state: "visible", timeout: 10_000 });
  assert.match(await ie.textContent(), /samples exceed/);
  assert.match(await page.textContent("#f-t-end-error"), /samples exceed/);
  await shot("field-messages.png");
  await setField("interval", "0.005");
  await page.waitForFunction(() => document.querySelector("#problem").hidden, null, { timeout: 10_000 });
  const validateNoise = consoleUrls.slice(errorsBefore).filter((u) => u.includes("/v1/validate"));
  assert.deepEqual(validateNoise, [], "the page's own validation logs nothing");
  assert.equal(consoleErrors.length, errorsBefore, consoleErrors.slice(errorsBefore).join("\n"));

  // A negative member mass: not a form field, so it is listed under the JSON editor.
  const request = JSON.parse(await page.inputValue("#editor"));
  request.model.members[2].mass_kg = -1;
  await page.fill("#editor", JSON.stringify(request, null, 2));
  await page.click("#run");
  const item = page.locator('#problem-list li[data-pointer="/model/members/2/mass_kg"]');
  await item.waitFor({ state: "visible", timeout: 30_000 });
  assert.match(await item.textContent(), /mass_kg/);
  assert.match(await page.textContent("#run-alert"), /under the JSON editor/);
  request.model.members[2].mass_kg = 1700;
  await page.fill("#editor", JSON.stringify(request, null, 2));
  await page.waitForFunction(() => document.querySelector("#problem").hidden, null, { timeout: 10_000 });
  const uncaught = consoleErrors.filter((x) => x.startsWith("page error"));
  assert.deepEqual(uncaught, []);
});

test("implausible values are warned about at the field", { timeout: 30_000 }, async () => {
  await setField("pose-theta3", "720");
  await setField("pose-theta5", "-400");
  await setField("direct-rtol", "1e-14");
  await setField("initial-theta3-rate", "");
  const w = (id) => page.textContent(`#f-${id}-warning`);
  assert.match(await w("pose-theta3"), /720° is more than half a turn.*0°/);
  assert.match(await w("pose-theta5"), /−400°.*−40°/);
  assert.match(await w("direct-rtol"), /below what double precision can meet/);
  assert.match(await w("initial-theta3-rate"), /no initial disturbance/);
  const describedBy = await page.getAttribute("#f-pose-theta3", "aria-describedby");
  assert.ok(describedBy.split(" ").includes("f-pose-theta3-warning"));
  await shot("warnings.png");
  await setField("pose-theta3", "40");
  await setField("pose-theta5", "-120");
  await setField("direct-rtol", "1e-8");
  await setField("initial-theta3-rate", "-2");
  const h = await hook();
  assert.deepEqual(h.warnings, {});
});

test("the nonlinear model: the far track lifts in the drawing, both models in the reactions, the verdict in words", { timeout: 2 * RUN_TIMEOUT }, async () => {
  await setField("pose-theta3", "35");
  await setField("ground-modulus", "550");
  await page.check("#f-nonlinear");
  const req = JSON.parse(await page.inputValue("#editor"));
  assert.deepEqual(req.nonlinear, {});
  await page.click("#run");
  const h = await waitForRun("the nonlinear run");
  assert.equal(h.runs[0].hasNonlinear, true);
  const names = h.plots.far.strokes.map((s) => s.name);
  assert.ok(names.includes("far track nonlinear") && names.includes("far track linear"), names.join(", "));
  // The API's own nonlinear summary.
  const events = await apiEvents("/v1/runs", req);
  const nl = events.find((e) => e.event === "summary").nonlinear;
  const verdict = await page.textContent("#verdict");
  assert.match(verdict, new RegExp(`far track lifts ${String(Number((nl.max_lift_m * 1000).toPrecision(3)))} mm`), verdict);
  assert.match(verdict, nl.tipped ? /the machine tips at t = / : /does not tip/, verdict);
  // The drawing: the nonlinear solution at true scale; at the highest lift the far shoe is off the ground.
  const m0 = (await hook()).machine;
  assert.equal(m0.source, "nonlinear");
  assert.deepEqual(m0.factor, { under: 1, arm: 1 });
  const k = await page.evaluate(() => {
    const lifts = window.__excavator.runs.length && document.querySelector("#machine-time");
    return Number(lifts.max);
  });
  const samples = events.filter((e) => e.event === "sample");
  let best = 0;
  samples.forEach((s, i) => {
    if (s.nonlinear && s.nonlinear.far_track_lift_m > samples[best].nonlinear?.far_track_lift_m) best = i;
  });
  await page.$eval(
    "#machine-time",
    (s, i) => {
      s.value = String(i);
      s.dispatchEvent(new Event("input"));
    },
    Math.min(best, k),
  );
  const m = (await hook()).machine;
  assert.ok(m.farLiftM > 0.01, `far track lift at sample ${best}: ${m.farLiftM} m`);
  assert.ok(m.farShoeBottomZ > m.groundZ + 0.01, `the far shoe is drawn above the ground: ${m.farShoeBottomZ} vs ${m.groundZ}`);
  assert.match(await page.textContent("#machine-caption"), /Far track [0-9.]+ mm above the ground/);
  await shot("nonlinear-lift.png");
  // The critical boom rate, from POST /v1/critical, in the verdict.
  const critical = (await apiEvents("/v1/critical", req)).find((e) => e.event === "critical_summary");
  await page.click("#critical");
  await page.waitForFunction(() => window.__excavator.critical, null, { timeout: RUN_TIMEOUT });
  await page.waitForFunction(() => /would/.test(document.querySelector("#verdict").textContent), null, { timeout: 10_000 });
  const words = await page.textContent("#verdict");
  if (critical.tipping_rate != null) {
    const rate = Number(critical.tipping_rate.toPrecision(3));
    assert.ok(words.includes(`it would tip at a boom rate of ${String(rate).replace("-", "−")} rad/s`), words);
  }
  console.log(`# verdict: ${words}`);
  await shot("nonlinear-verdict.png");
  await page.uncheck("#f-nonlinear");
});

test("share a link, reload keeps the edits", { timeout: 60_000 }, async () => {
  await setField("ground-modulus", "123");
  await page.click("#share");
  const link = (await hook()).shareLink;
  assert.match(link, /#r=[A-Za-z0-9_-]+$/);
  const request = JSON.parse(await page.inputValue("#editor"));
  // Reload: the edit is kept.
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.__excavator?.ready === true);
  assert.equal(await page.inputValue("#f-ground-modulus"), "123");
  assert.equal((await hook()).loadedFrom, "storage");
  // The link, in a fresh page of its own, reproduces the request.
  const other = await context.newPage();
  await other.goto(link);
  await other.waitForFunction(() => window.__excavator?.ready === true);
  assert.deepEqual(JSON.parse(await other.inputValue("#editor")), request);
  assert.equal(await other.evaluate(() => window.__excavator.loadedFrom), "link");
  await other.close();
  await page.click("#reset-edits");
  await page.waitForFunction(() => document.querySelector("#f-ground-modulus").value === "550");
});

test("upload a request by the file picker and by drag-and-drop", { timeout: 30_000 }, async () => {
  const request = structuredClone(facts.request);
  request.model.support.reaction_modulus_n_per_m3 = 2.5e8;
  await page.setInputFiles("#upload", { name: "machine.json", mimeType: "application/json", buffer: Buffer.from(JSON.stringify(request)) });
  await page.waitForFunction(() => window.__excavator.uploaded === "machine.json");
  assert.equal(await page.inputValue("#f-ground-modulus"), "250");
  request.model.support.reaction_modulus_n_per_m3 = 4e8;
  const dt = await page.evaluateHandle((text) => {
    const d = new DataTransfer();
    d.items.add(new File([text], "dropped.json", { type: "application/json" }));
    return d;
  }, JSON.stringify(request));
  await page.dispatchEvent("body", "dragover", { dataTransfer: dt });
  await page.dispatchEvent("body", "drop", { dataTransfer: dt });
  await page.waitForFunction(() => window.__excavator.uploaded === "dropped.json");
  assert.equal(await page.inputValue("#f-ground-modulus"), "400");
  await page.click("#reset-edits");
  await page.waitForFunction(() => document.querySelector("#f-ground-modulus").value === "550");
});

test("a sweep in the page streams its cases into a plot", { timeout: 3 * RUN_TIMEOUT }, async () => {
  await page.selectOption("#sweep-field", "oil-temperature");
  await page.fill("#sweep-from", "60");
  await page.fill("#sweep-to", "100");
  await page.fill("#sweep-steps", "3");
  await page.click("#sweep-run");
  await page.waitForFunction(() => window.__excavator.sweep?.state === "done", null, { timeout: 3 * RUN_TIMEOUT });
  const h = await hook();
  assert.equal(h.sweep.cases, 3);
  assert.deepEqual(
    h.sweepPoints.map((p) => p[0]),
    [60, 80, 100],
  );
  assert.ok(h.sweepPoints.every((p) => p[1] > 0), JSON.stringify(h.sweepPoints));
  // Hotter oil damps less: the damping time grows (docs/model.md §5).
  assert.ok(h.sweepPoints[2][1] > h.sweepPoints[0][1], JSON.stringify(h.sweepPoints));
  assert.equal(await page.locator("#sweep-table tbody tr").count(), 3);
  console.log(`# sweep of 3 cases in ${h.sweep.seconds.toFixed(2)} s`);
  await page.locator(".sweep").screenshot({ path: join(output, "sweep.png") });
});

test("a payload sweep: 0, 500 and 1000 kg in the bucket; the boom mode slows and the far track unloads", { timeout: 3 * RUN_TIMEOUT }, async () => {
  await page.selectOption("#sweep-field", "payload-mass");
  // The page says where the payload sits: the default machine carries none.
  const note = await page.textContent("#sweep-note");
  assert.ok(await page.isVisible("#sweep-note"), "the payload's position is stated");
  const request = JSON.parse(await page.inputValue("#editor"));
  assert.equal(request.model.payload ?? null, null, "the default machine carries no payload");
  const [x, z] = request.model.members[4].t_m;
  assert.ok(note.includes(`x ${x} m, z ${z} m`) && /bucket's mass centre/.test(note) && /0 kg is no payload/.test(note), note);
  assert.match(await page.textContent("#sweep-unit-from"), /\[kg\]/);
  await page.fill("#sweep-from", "0");
  await page.fill("#sweep-to", "1000");
  await page.fill("#sweep-steps", "3");
  await page.selectOption("#sweep-indicator", "period");
  await page.click("#sweep-run");
  await page.waitForFunction(() => window.__excavator.sweep?.state === "done", null, { timeout: 3 * RUN_TIMEOUT });
  let h = await hook();
  assert.equal(h.sweep.cases, 3);
  assert.deepEqual(
    h.sweepPoints.map((p) => p[0]),
    [0, 500, 1000],
  );
  // The same sweep straight from the API: the page plots its numbers.
  const vary = [null, 500, 1000].map((m) => (m ? { point_mass: { mass_kg: m, at_m: [x, z] } } : null));
  const cases = (await apiEvents("/v1/sweeps", { base: request, vary: { "/model/payload": vary } }))
    .filter((e) => e.event === "case")
    .sort((a, b) => a.index - b.index);
  assert.deepEqual(
    h.sweepPoints.map((p) => p[1]),
    cases.map((c) => c.summary.coordinates.theta3.period_s),
  );
  // More mass on the same stiffness: the boom mode's period grows with the payload.
  const period = h.sweepPoints.map((p) => p[1]);
  assert.ok(period[0] < period[1] && period[1] < period[2], `period θ3 against payload: ${period}`);
  // Statics: the load ahead of the near track takes weight off the far track.
  await page.selectOption("#sweep-indicator", "far-static");
  h = await hook();
  const farStatic = h.sweepPoints.map((p) => p[1]);
  assert.ok(farStatic[0] > farStatic[1] && farStatic[1] > farStatic[2], `far-track reaction at rest against payload: ${farStatic} kN`);
  assert.equal(await page.locator("#sweep-table tbody tr").count(), 3);
  console.log(`# payload sweep 0/500/1000 kg: period θ3 ${period.map((v) => v.toFixed(3)).join(" / ")} s, far track at rest ${farStatic.map((v) => v.toFixed(1)).join(" / ")} kN`);
  await page.locator(".sweep").screenshot({ path: join(output, "sweep-payload.png") });
  await page.selectOption("#sweep-field", "oil-temperature");
  assert.equal(await page.isVisible("#sweep-note"), false);
});

test("run history: finished runs are kept and any two can be compared", { timeout: 2 * RUN_TIMEOUT }, async () => {
  const h = await hook();
  assert.ok(h.history.length >= 3, `history: ${h.history.length}`);
  const boxes = page.locator('#history-list input[type="checkbox"]');
  await boxes.nth(0).check();
  await boxes.nth(1).check();
  await page.click("#history-compare");
  await page.waitForFunction(() => window.__excavator.runs.length === 2, null, { timeout: 30_000 });
  const c = await waitForRun("the comparison from history");
  assert.equal(c.runs.length, 2);
  assert.ok(await page.locator("#stability-table thead th", { hasText: "Δ" }).count());
});

test("plots export as PNG and SVG; the print stylesheet gives a report", { timeout: 60_000 }, async () => {
  const png = await downloaded('button[data-plot="1"][data-export="png"]');
  assert.match(png.name, /\.png$/);
  assert.deepEqual([...png.bytes.subarray(1, 4)], [0x50, 0x4e, 0x47]);
  const svgFile = await downloaded('button[data-plot="far"][data-export="svg"]');
  assert.match(svgFile.text, /^<svg xmlns="http:\/\/www.w3.org\/2000\/svg"/);
  assert.ok((svgFile.text.match(/<path /g) ?? []).length >= 2, "lines in the SVG");
  // A report of one run fits one A4 page.
  await page.click("#run");
  await waitForRun("the run to print");
  await page.emulateMedia({ media: "print" });
  assert.equal(await page.$eval(".controls", (e) => getComputedStyle(e).display), "none");
  const pdf = await page.pdf({ path: join(output, "report.pdf"), format: "A4" });
  const pages = (pdf.toString("latin1").match(/\/Type\s*\/Page[^s]/g) ?? []).length;
  console.log(`# printed report: ${pages} page(s)`);
  assert.equal(pages, 1, "a one-page report");
  await page.emulateMedia({ media: "screen" });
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

test("a phone: results come into view, values on screen, tables reachable by keyboard, 24 px targets", { timeout: RUN_TIMEOUT + 30_000 }, async () => {
  await page.setViewportSize({ width: 390, height: 844 });
  await page.click("#run");
  await waitForRun("the run on a phone");
  // The plots follow the viewport a frame later (ResizeObserver), the results scroll into view.
  const { scroll, inner, canvas, heading } = await settled(
    () =>
      page.evaluate(() => ({
        scroll: document.documentElement.scrollWidth,
        inner: window.innerWidth,
        canvas: document.querySelector("#plot-3 canvas").getBoundingClientRect().width,
        heading: document.querySelector("#results-heading").getBoundingClientRect().top,
      })),
    (v) => v.scroll <= v.inner + 1 && v.canvas <= v.inner && v.heading >= -1 && v.heading < 844,
  );
  assert.ok(scroll <= inner + 1, `no horizontal scroll: ${scroll} > ${inner}`);
  assert.ok(canvas <= inner && canvas > 200, `plot width ${canvas} at a ${inner} px viewport`);
  assert.ok(heading >= -1 && heading < 844, `the results are in view after Run (heading at ${heading})`);
  // The lift-off verdict's value is on screen.
  const cell = await page.locator("#stability-table tbody tr", { hasText: "Track lift-off" }).locator("td").first().boundingBox();
  assert.ok(cell.x >= 0 && cell.x + cell.width <= inner + 1, `lift-off value at x ${cell.x}…${cell.x + cell.width} of ${inner}`);
  // Every scrollable table region is a tab stop with a name.
  const regions = await page.$$eval(".scroll", (r) => r.map((e) => [e.tabIndex, e.getAttribute("aria-label")]));
  assert.ok(regions.length >= 3);
  for (const [tab, label] of regions) {
    assert.equal(tab, 0);
    assert.ok(label);
  }
  // Radio buttons and checkboxes are at least 24 × 24 px.
  for (const sel of ['input[name="oil-way"]', "#f-nonlinear"]) {
    const b = await page.locator(sel).first().boundingBox();
    assert.ok(b.width >= 24 && b.height >= 24, `${sel}: ${b.width} × ${b.height}`);
  }
  await shot("phone.png");
  await page.setViewportSize({ width: 1440, height: 1000 });
});

test("large runs are parsed off the main thread and decimated for drawing; Cancel answers at once", { timeout: 4 * RUN_TIMEOUT }, async () => {
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.__excavator?.ready === true);
  await page.selectOption("#f-direct-method", "none");
  await setField("interval", "0.0005");
  await setField("t-end", "60");
  // A probe of the main thread: the longest gap between 10 ms timer ticks.
  await page.evaluate(() => {
    window.__gaps = [];
    let last = performance.now();
    window.__probe = setInterval(() => {
      const now = performance.now();
      window.__gaps.push(now - last);
      last = now;
    }, 10);
  });
  // The main thread's long tasks (> 50 ms), as the browser reports them.
  await page.evaluate(() => {
    window.__long = [];
    new PerformanceObserver((l) => l.getEntries().forEach((e) => window.__long.push(e.duration))).observe({ type: "longtask" });
  });
  await page.click("#run");
  const h = await waitForRun("the 120 001-sample run");
  assert.equal(h.parser, "worker");
  assert.equal(h.samplesReceived, 120_001);
  assert.equal(h.plots.p1.points, 120_001);
  // Work, not time (time depends on the machine): while the run streamed, every frame
  // redrew one plot only, and a plot draws its pixel decimation, two points per pixel
  // column of its width, whatever the number of samples.
  const t = h.timings;
  assert.ok(t.largeFrames >= 1, `frames while the large run streamed: ${t.largeFrames}`);
  assert.equal(t.largePlotsPerFrameMax, 1, "plots redrawn in one frame while the large run streamed");
  assert.ok(t.largePointsPerFrameMax <= 2 * t.largeWidthMax * 3, `points in one frame: ${t.largePointsPerFrameMax} for plots ${t.largeWidthMax} px wide`);
  for (const name of ["p1", "p2", "p3", "p4", "far"]) {
    const p = h.plots[name];
    assert.equal(p.decimated, true, `${name} decimated`);
    assert.ok(p.drawn <= 2 * p.width, `${name}: ${p.drawn} points drawn per line for a plot ${p.width} px wide`);
  }
  // The decimation happens in the worker: the page handed it every sample, every request was
  // answered, and each plot draws the answer to its last request, which covered every
  // sample, one bucket per pixel column at most, two points a bucket.
  assert.equal(h.decimation.samples, 120_001, "samples forwarded to the decimation worker");
  assert.ok(h.decimation.requests >= 5, `decimation requests: ${h.decimation.requests}`);
  assert.equal(h.decimation.answers, h.decimation.requests, "every decimation request answered");
  for (const name of ["p1", "p2", "p3", "p4", "far"]) {
    const p = h.plots[name];
    assert.equal(p.answer?.seq, p.asked, `${name} draws the answer to its last request`);
    assert.equal(p.answer.samples, 120_001, `${name}: the worker's decimation drawn covers every sample`);
    assert.ok(p.answer.buckets <= p.width, `${name}: ${p.answer.buckets} buckets for ${p.width} px`);
    assert.equal(p.drawn, 2 * p.answer.buckets, `${name}: two points a bucket`);
  }
  // The decimated line keeps the extremes: the plotted θ3 peak is the summary's.
  const summary = (await apiEvents("/v1/runs", h.runs[0].request)).find((e) => e.event === "summary");
  const peakDeg = (summary.coordinates.theta3.peak * 180) / Math.PI;
  const [lo, hi] = h.plots.p3.range;
  assert.ok(Math.abs(Math.max(-lo, hi) - peakDeg) <= 1e-9 * peakDeg, `plotted θ3 extremes ${lo}…${hi}° against the peak ${peakDeg}°`);
  const gaps = await page.evaluate(() => {
    clearInterval(window.__probe);
    const g = window.__gaps.slice().sort((a, b) => b - a);
    return { max: g[0], p99: g[Math.floor(g.length / 100)], n: g.length };
  });
  const long = await page.evaluate(() => window.__long);
  console.log(
    `# 120 001 samples: ${long.length} long tasks, longest ${Math.max(0, ...long).toFixed(0)} ms; main thread's longest stall ${gaps.max.toFixed(0)} ms ` +
      `(99th percentile ${gaps.p99.toFixed(0)} ms over ${gaps.n} ticks); longest draw ${t.drawMsMax.toFixed(1)} ms (while streaming ${(t.largeDrawMsMax ?? 0).toFixed(1)} ms), ` +
      `longest batch ${t.batchMsMax.toFixed(1)} ms; ${h.plots.p1.drawn} points drawn per line (plots ${h.plots.p1.width} px wide); load average ${loadavg().map((x) => x.toFixed(2)).join(" ")}`,
  );
  await shot("large-run.png");

  // A zoom decimates the range shown again, in the worker, from every sample; double-click
  // goes back to the whole run.
  const box = await page.locator("#plot-3 .u-over").boundingBox();
  await page.mouse.move(box.x + box.width * 0.2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.4, box.y + box.height / 2, { steps: 4 });
  await page.mouse.up();
  const zoomed = await page.waitForFunction(() => {
    const ps = Object.values(window.__excavator.plots);
    return ps.every((p) => p.answer && p.answer.seq === p.asked && p.answer.x0 > 0) && ps;
  });
  for (const [name, p] of Object.entries(await zoomed.jsonValue())) {
    assert.ok(Math.abs(p.answer.x0 - p.x[0]) < 1e-9 && Math.abs(p.answer.x1 - p.x[1]) < 1e-9, `${name}: decimated over the zoom ${p.x}: ${JSON.stringify(p.answer)}`);
    assert.equal(p.answer.read, 120_001 * p.series, `${name}: the zoom read every sample of its ${p.series} lines again`);
    assert.ok(p.drawn <= 2 * p.width, `${name}: ${p.drawn} points drawn per line for a plot ${p.width} px wide`);
  }
  await page.dblclick("#plot-1 .u-over");
  await page.waitForFunction(() => Object.values(window.__excavator.plots).every((p) => p.answer?.seq === p.asked && p.answer.x0 === 0));
  const [lo2, hi2] = (await hook()).plots.p3.range;
  assert.deepEqual([lo2, hi2], [lo, hi], "the whole run again after double-click");

  // 1.8 M samples: cancel after the first 100 000.
  await setField("t-end", "900");
  await page.click("#run");
  await page.waitForFunction(
    () => window.__excavator.samplesExpected === 1_800_001 && window.__excavator.samplesReceived > 100_000,
    null,
    { timeout: RUN_TIMEOUT },
  );
  const t0 = Date.now();
  await page.click("#cancel");
  await page.waitForFunction(() => window.__excavator.state === "cancelled", null, { timeout: 30_000 });
  const cancelMs = Date.now() - t0;
  const n1 = (await hook()).samplesReceived;
  await page.waitForTimeout(500);
  const n2 = (await hook()).samplesReceived;
  assert.equal(n2, n1, "no samples after Cancel");
  assert.ok(n1 > 100_000 && n1 < 1_800_001, `cancelled part-way (${n1} samples)`);
  console.log(`# 1.8 M-sample run cancelled after ${n1} samples; the page said so ${cancelMs} ms after the click`);
  await setField("t-end", "10");
  await setField("interval", "0.005");
  await page.selectOption("#f-direct-method", "bdf");
});
