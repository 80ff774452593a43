// Benchmark (not a test): how responsive the page stays on a large run. Starts the binary,
// runs 120 001 samples (t_end 60 s at 0.5 ms, no direct method) in headless Chromium and
// reports the main thread's long tasks (PerformanceObserver "longtask", > 50 ms), the
// longest draw and sample batch the page measured itself; then starts 1.8 M samples and
// reports how long Cancel takes to stop the run. Numbers only, no pass/fail.
//
//   node tests/e2e/bench-large-run.mjs      (EXCAVATOR_DYN_BIN, CHROMIUM as for the test)

import { spawn } from "node:child_process";
import { dirname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const root = resolve(dirname(fileURLToPath(import.meta.url)), "../..");
const BIN = process.env.EXCAVATOR_DYN_BIN || join(root, "target/release/excavator-dyn");
const server = spawn(BIN, ["serve", "--addr", "127.0.0.1:0"], { stdio: ["ignore", "pipe", "pipe"] });
const base = await new Promise((ok) => {
  let log = "";
  const on = (c) => {
    log += c;
    const m = /listening on (http:\/\/[0-9.]+:[0-9]+)/.exec(log);
    if (m) ok(m[1]);
  };
  server.stdout.on("data", on);
  server.stderr.on("data", on);
});
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1440, height: 1000 } });
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.__excavator?.ready === true);
  await page.selectOption("#f-direct-method", "none");
  await page.fill("#f-interval", "0.0005");
  await page.fill("#f-t-end", "60");
  await page.evaluate(() => {
    window.__long = [];
    new PerformanceObserver((l) => l.getEntries().forEach((e) => window.__long.push(e.duration))).observe({ type: "longtask" });
    window.__t0 = performance.now();
  });
  await page.click("#run");
  await page.waitForFunction(() => window.__excavator.state === "done", null, { timeout: 300_000 });
  const r = await page.evaluate(() => ({
    ms: performance.now() - window.__t0,
    long: window.__long,
    t: window.__excavator.timings,
    drawn: window.__excavator.plots.p1.drawn,
    n: window.__excavator.samplesReceived,
  }));
  const max = Math.max(0, ...r.long);
  const sum = r.long.reduce((a, b) => a + b, 0);
  console.log(
    `${r.n} samples in ${(r.ms / 1000).toFixed(2)} s: ${r.long.length} long tasks, longest ${max.toFixed(0)} ms, ` +
      `${sum.toFixed(0)} ms in all; longest draw ${r.t.drawMsMax.toFixed(0)} ms, longest batch ${r.t.batchMsMax.toFixed(0)} ms; ` +
      `${r.drawn} points drawn per plot`,
  );
  await page.fill("#f-t-end", "900");
  await page.click("#run");
  await page.waitForFunction(
    () => window.__excavator.samplesExpected === 1_800_001 && window.__excavator.samplesReceived > 100_000,
    null,
    { timeout: 300_000 },
  );
  const t0 = Date.now();
  await page.click("#cancel");
  await page.waitForFunction(() => window.__excavator.state === "cancelled");
  console.log(`1.8 M samples: cancelled after ${await page.evaluate(() => window.__excavator.samplesReceived)} samples, ${Date.now() - t0} ms from the click`);
} finally {
  await browser.close();
  server.kill("SIGTERM");
}
