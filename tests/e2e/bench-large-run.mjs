// Benchmark (not a test): how responsive the page stays on a large run. Starts the binary,
// runs 120 001 samples (t_end 60 s at 0.5 ms, no direct method) in headless Chromium,
// RUNS times (default 3), and reports per run the main thread's long tasks
// (PerformanceObserver "longtask", > 50 ms), the longest gap between the ticks of a 10 ms
// timer (what a user's click would wait), the longest draw and sample batch the page
// measured itself and the points drawn; then best and median over the runs, with the load
// average. Then it starts 1.8 M samples and reports how long Cancel takes to stop the run.
// Numbers only, no pass/fail.
//
//   node tests/e2e/bench-large-run.mjs      (EXCAVATOR_DYN_BIN, CHROMIUM as for the test;
//                                            RUNS=5; PROFILE=1 prints the main thread's
//                                            hottest functions over the first run;
//                                            TRACE=1 traces every run and reports the
//                                            main thread's tasks by their CPU time too,
//                                            which a loaded machine does not stretch as
//                                            it stretches wall time (tracing adds a little),
//                                            and TRACE_DIR=dir keeps each run's trace there
//                                            (trace-N.json, for chrome://tracing);
//                                            WEB_DIR=web serves the page's files from that
//                                            directory instead of the binary's, to measure
//                                            an edit without a rebuild)

import { spawn } from "node:child_process";
import { loadavg } from "node:os";
import { readFileSync, writeFileSync } from "node:fs";
import { dirname, extname, join, resolve } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const root = resolve(dirname(fileURLToPath(import.meta.url)), "../..");
const BIN = process.env.EXCAVATOR_DYN_BIN || join(root, "target/release/excavator-dyn");
const RUNS = Math.max(1, Number(process.env.RUNS || 3));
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
const load = () => loadavg().map((x) => x.toFixed(2)).join(" ");
const median = (v) => {
  const s = v.slice().sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};

/** The renderer main thread's tasks in a trace: CPU (thread) time and wall time [ms]. */
function mainTasks(trace) {
  const { traceEvents } = JSON.parse(trace.toString("utf8"));
  const main = new Set(traceEvents.filter((e) => e.name === "thread_name" && e.args.name === "CrRendererMain").map((e) => `${e.pid}:${e.tid}`));
  const tasks = traceEvents.filter(
    (e) => main.has(`${e.pid}:${e.tid}`) && e.ph === "X" && e.dur && (e.name === "ThreadControllerImpl::RunTask" || e.name === "RunTask"),
  );
  const stats = (v) => ({ max: Math.max(0, ...v), over50: v.filter((x) => x > 50).length, total: v.reduce((a, b) => a + b, 0) });
  return { n: tasks.length, cpu: stats(tasks.map((e) => (e.tdur ?? 0) / 1000)), wall: stats(tasks.map((e) => e.dur / 1000)) };
}

/** The hottest functions (self time) of a CPU profile. */
function hottest(profile, top = 15) {
  const self = new Map();
  const byId = new Map(profile.nodes.map((n) => [n.id, n]));
  profile.samples.forEach((id, i) => {
    const n = byId.get(id);
    const f = n.callFrame;
    const key = `${f.functionName || "(anonymous)"} ${f.url.split("/").pop()}:${f.lineNumber + 1}`;
    self.set(key, (self.get(key) ?? 0) + (profile.timeDeltas[i] ?? 0) / 1000);
  });
  return [...self.entries()].sort((a, b) => b[1] - a[1]).slice(0, top);
}

try {
  const page = await browser.newPage({ viewport: { width: 1440, height: 1000 } });
  if (process.env.WEB_DIR) {
    const dir = resolve(process.env.WEB_DIR);
    const types = { ".js": "text/javascript", ".css": "text/css", ".html": "text/html", ".svg": "image/svg+xml" };
    await page.route(
      (url) => url.pathname === "/" || url.pathname.startsWith("/assets/"),
      (route) => {
        const path = new URL(route.request().url()).pathname;
        const file = path === "/" ? "index.html" : path.slice("/assets/".length);
        route.fulfill({ body: readFileSync(join(dir, file)), contentType: types[extname(file)] ?? "application/octet-stream" });
      },
    );
  }
  await page.goto(`${base}/`);
  await page.waitForFunction(() => window.__excavator?.ready === true);
  await page.selectOption("#f-direct-method", "none");
  await page.fill("#f-interval", "0.0005");
  await page.fill("#f-t-end", "60");
  await page.waitForTimeout(300);
  const results = [];
  for (let run = 0; run < RUNS; run++) {
    const before = load();
    await page.evaluate(() => {
      window.__long = [];
      window.__obs?.disconnect();
      window.__obs = new PerformanceObserver((l) => l.getEntries().forEach((e) => window.__long.push(e.duration)));
      window.__obs.observe({ type: "longtask" });
      window.__gaps = [];
      let last = performance.now();
      clearInterval(window.__probe);
      window.__probe = setInterval(() => {
        const now = performance.now();
        window.__gaps.push(now - last);
        last = now;
      }, 10);
      window.__excavator.timings = {};
      window.__excavator.decimation && (window.__excavator.decimation.drawMsMax = 0);
      window.__t0 = performance.now();
    });
    let cdp = null;
    if (process.env.PROFILE && run === 0) {
      cdp = await page.context().newCDPSession(page);
      await cdp.send("Profiler.enable");
      await cdp.send("Profiler.setSamplingInterval", { interval: 200 });
      await cdp.send("Profiler.start");
    }
    if (process.env.TRACE) await browser.startTracing(page, { categories: ["devtools.timeline", "disabled-by-default-devtools.timeline"] });
    await page.click("#run");
    await page.waitForFunction(() => window.__excavator.state === "done", null, { timeout: 300_000 });
    await page.waitForTimeout(200); // the long tasks of the last frames are reported after them
    const trace = process.env.TRACE ? await browser.stopTracing() : null;
    if (trace && process.env.TRACE_DIR) writeFileSync(join(process.env.TRACE_DIR, `trace-${run}.json`), trace);
    const traced = trace ? mainTasks(trace) : null;
    const r = await page.evaluate(() => {
      clearInterval(window.__probe);
      return {
        ms: performance.now() - window.__t0,
        long: window.__long,
        gap: Math.max(0, ...window.__gaps),
        t: window.__excavator.timings,
        answerMs: window.__excavator.decimation?.drawMsMax,
        drawn: window.__excavator.plots.p1.drawn,
        width: window.__excavator.plots.p1.width,
        n: window.__excavator.samplesReceived,
      };
    });
    if (cdp) {
      const { profile } = await cdp.send("Profiler.stop");
      console.log("hottest functions (self ms):");
      for (const [k, ms] of hottest(profile)) console.log(`  ${ms.toFixed(1).padStart(8)}  ${k}`);
      await cdp.detach();
    }
    const max = Math.max(0, ...r.long);
    const sum = r.long.reduce((a, b) => a + b, 0);
    results.push({ count: r.long.length, max, gap: r.gap, cpuMax: traced?.cpu.max, cpuOver: traced?.cpu.over50 });
    if (traced)
      console.log(
        `  traced: ${traced.n} main-thread tasks; by CPU time the longest ${traced.cpu.max.toFixed(1)} ms, ${traced.cpu.over50} over 50 ms, ` +
          `${traced.cpu.total.toFixed(0)} ms in all; by wall time the longest ${traced.wall.max.toFixed(1)} ms, ${traced.wall.over50} over 50 ms`,
      );
    console.log(
      `run ${run + 1}: ${r.n} samples in ${(r.ms / 1000).toFixed(2)} s: ${r.long.length} long tasks, longest ${max.toFixed(0)} ms, ` +
        `${sum.toFixed(0)} ms in all; timer probe's longest gap ${r.gap.toFixed(0)} ms; longest draw ${(r.t.drawMsMax ?? 0).toFixed(1)} ms ` +
        `over ${r.t.draws ?? 0} draws (longest while streaming ${(r.t.largeDrawMsMax ?? 0).toFixed(1)} ms, the last ${(r.t.drawMs ?? 0).toFixed(1)} ms), longest batch ${(r.t.batchMsMax ?? 0).toFixed(1)} ms; ` +
        (r.answerMs != null ? `longest draw of a decimation worker's answer ${r.answerMs.toFixed(1)} ms; ` : "") +
        `${r.drawn} points drawn per line slot ` +
        `(plot ${r.width ?? "?"} px); longest redraw of each [ms] ${JSON.stringify(r.t.slotMsMax ?? {}, (k, v) => (typeof v === "number" ? Number(v.toFixed(1)) : v))}; load average before ${before}, after ${load()}`,
    );
  }
  const pick = (k) => results.map((r) => r[k]);
  console.log(
    `over ${RUNS} runs: long tasks best ${Math.min(...pick("count"))}, median ${median(pick("count"))}; ` +
      `longest long task best ${Math.min(...pick("max")).toFixed(0)} ms, median ${median(pick("max")).toFixed(0)} ms; ` +
      `timer gap best ${Math.min(...pick("gap")).toFixed(0)} ms, median ${median(pick("gap")).toFixed(0)} ms; load average ${load()}`,
  );
  if (process.env.TRACE)
    console.log(
      `over ${RUNS} runs by CPU time: longest task best ${Math.min(...pick("cpuMax")).toFixed(1)} ms, median ${median(pick("cpuMax")).toFixed(1)} ms; ` +
        `tasks over 50 ms best ${Math.min(...pick("cpuOver"))}, median ${median(pick("cpuOver"))}`,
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
