// The page: wires the modules together. A form and a JSON editor over one run request
// (form.js), a streamed run drawn as it arrives (plots.js, machine.js), the tables
// (tables.js), comparisons, history, sweeps (sweep.js) and exports (exports.js). Talks only
// to the public API: GET /v1/examples, GET /v1/examples/{name}, POST /v1/validate,
// POST /v1/runs, POST /v1/sweeps, POST /v1/critical.

import { FIELDS, OIL, PLOTTED, REACTIONS, COORDINATE_NAMES, DEFAULT_EXAMPLE, COMPARE_TEMPERATURES } from "./fields.js";
import { getAt, setAt, fmt, curlCommand, displayUnit } from "./lib.js";
import { $, el, hook, announce, showAlert } from "./dom.js";
import { state, shownRuns } from "./state.js";
import { Run, nextRunNumber } from "./run.js";
import { buildForm, fillForm, syncFromEditor, setRequest, remembered, forget } from "./form.js";
import { clearProblems, showProblem, problemOf, cancelValidate, whereErrorsAre } from "./problems.js";
import { TimePlot, RUN_COLOURS, LIFT_OFF_COLOUR, STATIC_COLOUR, MAX_POINTS, setZoom, plotSamples, retainRuns, workerStats } from "./plots.js";
import { drawTables } from "./tables.js";
import { MachineView } from "./machine.js";
import { History } from "./history.js";
import { Sweep } from "./sweep.js";
import { streamNdjson, streamRunInWorker } from "./stream.js";
import {
  onDownloadNdjson,
  onDownloadCsv,
  onDownloadRequest,
  onCopyCurl,
  onShare,
  requestFromLink,
  wireUpload,
  plotPng,
  plotSvg,
  download,
  csvText,
  ndjsonText,
} from "./exports.js";

const plots = {};
const choice = {}; // plot slot -> what it shows (a coordinate, or the reactions' choice)
let machine;
let runHistory;
let frame = 0;
let tablesDirty = false;

// ------------------------------------------------------------------ running

function setRunning(running) {
  $("run").disabled = running;
  $("compare").disabled = running;
  $("load-example").disabled = running;
  $("cancel").disabled = !running;
  $("critical").disabled = running || !state.request;
  $("keep-reference").disabled = running || !state.current?.summary;
  $("clear-reference").disabled = running || !state.reference;
  const any = shownRuns().some((r) => r.lines.length);
  $("download-ndjson").disabled = running || !any;
  $("download-csv").disabled = running || !any;
  document.body.classList.toggle("running", running);
}

function markStale(stale) {
  state.stale = stale;
  hook.stale = stale;
  $("results").classList.toggle("stale", stale);
  $("stale-note").hidden = !stale;
}

/** Stream one run; `onAccepted` is called once the service has accepted it (200). */
async function streamRun(run, signal, onAccepted) {
  hook.parser = "worker";
  await streamRunInWorker("/v1/runs", run.request, signal, {
    accepted: onAccepted,
    bytes(bytes) {
      run.lines.push(bytes);
    },
    event(line, ev) {
      run.handle(ev);
      if (ev.event === "system" && ev.oil) state.lastOil = { ...ev.oil };
      tablesDirty = true;
      schedule();
    },
    samples(batch) {
      const t0 = performance.now();
      run.samples(batch);
      plotSamples(run.id, batch); // the decimation worker's copy (the buffers move there)
      const ms = performance.now() - t0;
      hook.timings.batchMsMax = Math.max(hook.timings.batchMsMax ?? 0, ms);
      hook.timings.batches = (hook.timings.batches ?? 0) + 1;
      schedule();
    },
  });
  if (!run.summary && !run.error) throw new Error("the stream ended before the summary");
}

/**
 * Run requests one after the other (two cores are shared: no parallel runs). `show`
 * puts them on the page, once the first is accepted: a refused request leaves the
 * results shown before it, marked stale.
 */
let executions = 0;

async function execute(runs, show) {
  cancelValidate();
  showAlert("");
  const controller = new AbortController();
  state.abort = controller;
  const execution = ++executions;
  let outcome = "failed"; // hook.state once the page shows the end (below)
  hook.state = "running";
  setRunning(true);
  let active = null;
  let shown = false;
  try {
    for (const run of runs) {
      active = run;
      announce(`Run ${run.label} started.`);
      await streamRun(run, controller.signal, () => {
        if (shown) return;
        shown = true;
        clearProblems();
        markStale(false);
        show();
        tablesDirty = true;
        schedule();
        bringResultsIntoView();
      });
      if (run.error) {
        showAlert(`The run ${run.label} stopped at t = ${fmt(run.error.t)} s (${run.error.kind}): ${run.error.detail}`);
        break;
      }
    }
    const last = runs[runs.length - 1];
    outcome = last.state === "done" ? "done" : "failed";
    if (outcome === "done") for (const r of runs) runHistory.add(r);
    announce(
      outcome === "done"
        ? `Run finished: ${last.t.length} samples${last.summary?.wall_time_s != null ? ` in ${fmt(last.summary.wall_time_s, 2)} s` : ""}.`
        : "Run failed.",
    );
  } catch (err) {
    if (active) active.state = err.name === "AbortError" ? "cancelled" : "failed";
    if (err.name === "AbortError") {
      outcome = "cancelled";
      announce("Run cancelled.");
    } else if (err.problem) {
      outcome = "refused";
      if (!shown && shownRuns().length) markStale(true);
      const where = showProblem(err.problem, { focus: true });
      showAlert(
        `The request was refused: ${err.problem.title ?? ""}. ${whereErrorsAre(where)}${shownRuns().length && !shown ? " The results below are from the previous run." : ""}`,
        "refused",
      );
      announce("The request was refused.");
    } else {
      outcome = "failed";
      showAlert(`The run failed: ${err.message}`);
      announce("Run failed.");
    }
  } finally {
    state.abort = null;
    setRunning(false);
    tablesDirty = true;
    // A run that stopped says so at once; a finished one once the page shows its end
    // (unless another run started meanwhile).
    if (outcome !== "done") hook.state = outcome;
    await drawNow();
    if (execution === executions) hook.state = outcome;
  }
}

/**
 * Draw the end of a run (what the page says must match what it shows): at once, or
 * after a large run one plot (the machine, the tables) per frame, so that no frame does
 * the work of all of them. A hidden page gets no frames: a timer stands in.
 */
async function drawNow() {
  clearTimeout(pendingDraw);
  pendingDraw = 0;
  if (frame) cancelAnimationFrame(frame);
  frame = 0;
  if (!shownRuns().some(isLarge)) {
    draw();
    return;
  }
  for (const slot of SLOTS) {
    await new Promise((resolve) => {
      requestAnimationFrame(resolve);
      setTimeout(resolve, 100);
    });
    render([slot], true);
  }
  await Promise.all(Object.values(plots).map((p) => p.settled())); // the worker's last answers drawn
}

/** On a phone the results are below the form: bring them into view when a run starts. */
function bringResultsIntoView() {
  if (!matchMedia("(max-width: 760px)").matches) return;
  $("results").scrollIntoView({ block: "start" });
  $("results").focus({ preventScroll: true });
}

function runLabel(request) {
  const oil = getAt(request, OIL.pointer);
  if (oil && typeof oil.temperature_c === "number" && !("bulk_modulus_pa" in oil)) return `${fmt(oil.temperature_c)} °C`;
  if (oil && typeof oil.bulk_modulus_pa === "number") return `E_u ${fmt(oil.bulk_modulus_pa / 1e9, 3)} GPa`;
  return `run ${nextRunNumber()}`;
}

/** Run a request (the editor's, or one given), drawn over the kept reference. */
function runRequest(request, label) {
  const run = new Run(label ?? runLabel(request), structuredClone(request));
  if (state.reference && state.reference.label === run.label) run.label += ` #${run.id}`;
  return execute([run], () => {
    state.comparison = null;
    state.current = run;
  });
}

function onRun(e) {
  e.preventDefault();
  if (state.abort) return;
  if (!syncFromEditor()) {
    $("json-details").open = true;
    $("editor").focus();
    return;
  }
  runRequest(state.request);
}

/** The form's machine at the given oil temperature (the oil given by temperature). */
export function atTemperature(request, celsius) {
  const r = structuredClone(request);
  const oil = getAt(r, OIL.pointer) ?? {};
  const known = { ...state.lastOil, ...oil, temperature_c: celsius };
  const converted = OIL.convert(oil, "temperature", known);
  converted.temperature_c = celsius;
  setAt(r, OIL.pointer, converted);
  return r;
}

/** Compare runs (any requests, with labels) on the same axes. */
function compare(pairs) {
  const runs = pairs.map(([label, req]) => new Run(label, structuredClone(req)));
  return execute(runs, () => {
    state.comparison = runs;
    state.current = runs[runs.length - 1];
  });
}

function onCompare() {
  if (state.abort) return;
  if (!syncFromEditor()) return;
  compare(COMPARE_TEMPERATURES.map((c) => [`${c} °C`, atTemperature(state.request, c)]));
}

function onKeepReference() {
  if (!state.current?.summary) return;
  state.reference = state.current;
  state.reference.label = `reference ${state.reference.label}`;
  state.current = null;
  state.comparison = null;
  setRunning(false);
  tablesDirty = true;
  schedule();
  announce("Kept as reference: the next run is drawn over it.");
}

function onClearReference() {
  state.reference = null;
  setRunning(false);
  tablesDirty = true;
  schedule();
}

/** The critical boom rate of the current run's request (POST /v1/critical, nonlinear). */
async function onCritical() {
  if (state.abort || !syncFromEditor()) return;
  const run = state.current;
  const request = structuredClone(run?.request ?? state.request);
  const controller = new AbortController();
  state.abort = controller;
  setRunning(true);
  $("critical-status").textContent = "Bisecting the disturbance with the nonlinear model…";
  let probes = 0;
  try {
    let summary = null;
    let coordinate = null;
    await streamNdjson("/v1/critical", request, controller.signal, {
      line(line, ev) {
        if (ev.event === "critical") coordinate = ev.coordinate ?? null;
        if (ev.event === "probe") $("critical-status").textContent = `Probe ${++probes}…`;
        if (ev.event === "critical_summary") summary = ev;
      },
    });
    if (!summary) throw new Error("the study ended before its summary");
    summary.coordinate = coordinate ?? "theta3";
    if (run) run.critical = summary;
    hook.critical = summary;
    $("critical-status").textContent = `${summary.probes} probes in ${fmt(summary.wall_time_s, 3)} s.`;
  } catch (err) {
    if (err.problem) {
      const where = showProblem(err.problem);
      $("critical-status").textContent = `Refused: ${err.problem.title ?? ""}. ${whereErrorsAre(where)}`;
    } else $("critical-status").textContent = err.name === "AbortError" ? "Cancelled." : `Failed: ${err.message}`;
  } finally {
    state.abort = null;
    setRunning(false);
    tablesDirty = true;
    schedule();
  }
}

// ------------------------------------------------------------------ drawing

// A frame per batch while a run is small. While a large run (one the plots decimate)
// streams, a frame redraws one plot only, the next in turn, and frames come at most every
// LARGE_FRAME_MS: each of the five plots, the machine and the tables is redrawn every
// 7 × 40 ms, and no frame does the work of all of them.
const LARGE_FRAME_MS = 40;
let lastDraw = 0;
let pendingDraw = 0;
let turn = 0; // the plot a large run's next frame redraws

/** Whether the plots decimate a run. */
const isLarge = (r) => Math.max(r.expected, r.planned) > MAX_POINTS;

/** Whether runs are streaming and the plots decimate them (a frame then redraws one plot). */
function streamingLarge() {
  return Boolean(state.abort) && shownRuns().some(isLarge);
}

export function schedule() {
  if (frame || pendingDraw) return;
  const wait = streamingLarge() ? LARGE_FRAME_MS - (performance.now() - lastDraw) : 0;
  if (wait > 0) {
    pendingDraw = setTimeout(() => {
      pendingDraw = 0;
      schedule();
    }, wait);
    return;
  }
  frame = requestAnimationFrame(draw);
}

/** The coordinates the runs shown have (or the default six before any run). */
function knownCoordinates() {
  const runs = shownRuns();
  const c = runs.find((r) => r.coordinates.length)?.coordinates;
  return c ?? ["theta0", "theta1", "theta2", "theta3", "theta4", "theta5"];
}

function fillPlotChoices() {
  const coords = knownCoordinates();
  const key = coords.join(",");
  if (key === fillPlotChoices.key) return;
  fillPlotChoices.key = key;
  for (const slot of PLOTTED.keys()) {
    const select = $(`plot-${slot + 1}-what`);
    select.replaceChildren(
      ...coords.map((c) => {
        const { unit } = displayUnit(c === "theta0" || c === "x1" ? "m" : "rad");
        return el("option", { value: c, text: `${COORDINATE_NAMES[c] ?? c} [${unit}]` });
      }),
    );
    if (!coords.includes(choice[slot])) choice[slot] = coords[slot] ?? coords[0];
    select.value = choice[slot];
  }
}

/** A plotted line's samples: read on the main thread only if drawn as they are (small runs). */
const series = (run, key) => ({ values: () => run.series(key), column: run.column(key) });

/** Redraw one plot: `slot` a coordinate plot's index or "far" (the reactions). */
function drawPlot(slot, runs, xMax, colours) {
  if (slot === "far") {
    const which = choice.reactions ?? "far";
    const tracks = which === "both" ? ["far", "near"] : [which];
    plots.far.title = which === "both" ? "Track reactions" : `${which === "far" ? "Far" : "Near"}-track reaction`;
    plots.far.show(
      runs.map((r, k) => {
        const lines = [];
        for (const tr of tracks) {
          const dash = tr === "near" ? [10, 3, 2, 3] : undefined;
          lines.push({ name: `${tr} track linear`, ...series(r, `reaction:${tr}`), colour: colours[k].exact, dash });
          if (r.hasNonlinear) lines.push({ name: `${tr} track nonlinear`, ...series(r, `reaction:nl-${tr}`), colour: colours[k].nonlinear, width: 2, dash });
          const st = tr === "far" ? r.farStatic() : r.nearStatic();
          if (st !== null) lines.push({ name: `${tr} static`, constant: st / 1000, dash: [2, 3], width: 1.5, colour: STATIC_COLOUR });
        }
        if (k === 0) lines.push({ name: "lift-off (R = 0)", constant: 0, colour: LIFT_OFF_COLOUR, width: 1.5, shared: true });
        return { id: r.id, label: runs.length > 1 ? r.label : "", t: r.t, interval: r.interval, expected: r.expected, lines };
      }),
      xMax,
    );
    return;
  }
  const name = choice[slot];
  const { unit } = runs[0]?.unitOf(name) ?? displayUnit(name === "theta0" || name === "x1" ? "m" : "rad");
  const plot = plots[slot];
  plot.title = COORDINATE_NAMES[name] ?? name;
  plot.yLabel = `${name} [${unit}]`;
  const caption = `${COORDINATE_NAMES[name] ?? name} [${unit}]`;
  const cap = $(`cap-${slot + 1}`);
  if (cap.textContent !== caption) cap.textContent = caption;
  plot.show(
    runs.map((r, k) => ({
      id: r.id,
      label: runs.length > 1 ? r.label : "",
      t: r.t,
      interval: r.interval,
      expected: r.expected,
      lines: [
        { name: `${name} exact`, ...series(r, `exact:${name}`), colour: colours[k].exact },
        ...(r.hasDirect ? [{ name: `${name} direct`, ...series(r, `direct:${name}`), dash: [6, 4], colour: colours[k].direct }] : []),
        ...(r.hasNonlinear && name !== "theta2" ? [{ name: `${name} nonlinear`, ...series(r, `nonlinear:${name}`), colour: colours[k].nonlinear, width: 2 }] : []),
      ],
    })),
    xMax,
  );
}

// What a frame draws, one of these each while a large run streams: the plots, the
// drawing of the machine and the tables.
const SLOTS = [...PLOTTED.keys(), "far", "machine", "tables"];

function draw() {
  frame = 0;
  const large = streamingLarge();
  render(large ? [SLOTS[turn++ % SLOTS.length]] : SLOTS, large);
}

/** Redraw `slots` (all of them, or one while a large run streams) and what every frame shows. */
function render(slots, large = false) {
  const t0 = performance.now();
  lastDraw = t0;
  const runs = shownRuns();
  retainRuns(runs.map((r) => r.id));
  const xMax = Math.max(0, ...runs.map((r) => r.tEnd || r.t[r.t.length - 1] || 0)) || getAt(state.request ?? {}, "/sampling/t_end_s") || 10;
  const colours = runs.map((r, k) => RUN_COLOURS[k % RUN_COLOURS.length]);
  fillPlotChoices();
  const cur = state.current ?? runs[runs.length - 1];
  for (const slot of slots) {
    const ts = performance.now();
    if (slot === "machine") {
      machine.setRequest(cur?.request ?? state.request);
      machine.setRun(cur ?? null);
    } else if (slot === "tables") {
      if (tablesDirty) {
        tablesDirty = false;
        drawTables(runs);
      }
    } else drawPlot(slot, runs, xMax, colours);
    const slotMs = (hook.timings.slotMsMax ??= {}); // the longest redraw of each, for the benchmark
    slotMs[slot] = Math.max(slotMs[slot] ?? 0, performance.now() - ts);
  }
  if (large && plots[slots[0]]) {
    // What a frame of a large run costs, in work rather than time (for the test).
    const p = plots[slots[0]];
    const t = hook.timings;
    t.largeFrames = (t.largeFrames ?? 0) + 1;
    t.largePlotsPerFrameMax = Math.max(t.largePlotsPerFrameMax ?? 0, slots.filter((k) => plots[k]).length);
    t.largePointsPerFrameMax = Math.max(t.largePointsPerFrameMax ?? 0, p.drawn * Math.max(1, p.strokes.length));
    t.largeWidthMax = Math.max(t.largeWidthMax ?? 0, p.size().width);
  }
  hook.samplesExpected = cur?.expected ?? 0;
  hook.samplesReceived = cur?.t.length ?? 0;
  hook.samplesPlotted = plots[0].points;
  hook.runs = runs.map((r) => ({
    id: r.id,
    label: r.label,
    state: r.state,
    samples: r.t.length,
    expected: r.expected,
    complexModes: r.modes?.complex?.length ?? null,
    request: r.request,
    hasNonlinear: r.hasNonlinear,
  }));
  drawProgress(cur);
  const ms = performance.now() - t0;
  if (large) hook.timings.largeDrawMsMax = Math.max(hook.timings.largeDrawMsMax ?? 0, ms);
  hook.timings.drawMs = ms;
  hook.timings.drawMsMax = Math.max(hook.timings.drawMsMax ?? 0, ms);
  hook.timings.draws = (hook.timings.draws ?? 0) + 1;
}

function drawProgress(run) {
  const p = $("progress");
  const text = $("progress-text");
  if (!run) {
    p.max = 1;
    p.value = 0;
    text.textContent = "idle";
    return;
  }
  p.max = Math.max(1, run.expected);
  p.value = run.t.length;
  const what = run.state === "running" ? "" : ` — ${run.state}`;
  text.textContent = `${run.label}: ${run.t.length} / ${run.expected || "?"} samples${what}`;
}

// ------------------------------------------------------------------ start

async function fetchExample(name) {
  const res = await fetch(`/v1/examples/${encodeURIComponent(name)}`, { headers: { Accept: "application/json" } });
  if (!res.ok) throw new Error(`GET /v1/examples/${name}: HTTP ${res.status}`);
  return res.json();
}

async function loadExample(name) {
  try {
    setRequest(await fetchExample(name));
    clearProblems();
    showAlert("");
    schedule();
  } catch (err) {
    showAlert(`Cannot load the example ${name}: ${err.message}`);
  }
}

async function listExamples() {
  try {
    const res = await fetch("/v1/examples", { headers: { Accept: "application/json" } });
    if (!res.ok) return;
    const body = await res.json();
    const list = Array.isArray(body) ? body : (body.examples ?? []);
    const select = $("example");
    const names = list.map((e) => (typeof e === "string" ? { name: e } : e)).filter((e) => e.name);
    if (!names.length) return;
    select.replaceChildren(
      ...names.map((e) =>
        el("option", { value: e.name, text: e.title || e.description ? `${e.name} — ${e.title ?? e.description}` : e.name }),
      ),
    );
    select.value = DEFAULT_EXAMPLE;
  } catch {
    /* keep the built-in option */
  }
}

function plotExport(slot, kind) {
  const plot = plots[slot];
  const name = `excavator-plot-${slot === "far" ? "reactions" : choice[slot]}`;
  if (kind === "png") plotPng(plot, name);
  else download(`${name}.svg`, "image/svg+xml", plotSvg(plot));
}

async function start() {
  buildForm();
  PLOTTED.forEach((name, slot) => {
    choice[slot] = name;
    plots[slot] = new TimePlot($(`plot-${slot + 1}`), { title: COORDINATE_NAMES[name], yLabel: name });
    $(`plot-${slot + 1}-what`).addEventListener("change", (e) => {
      choice[slot] = e.target.value;
      schedule();
    });
  });
  plots.far = new TimePlot($("plot-far"), { title: "Far-track reaction", yLabel: "R [kN]" });
  const reactions = $("plot-far-what");
  reactions.replaceChildren(...REACTIONS.map(([value, text]) => el("option", { value, text })));
  reactions.addEventListener("change", () => {
    choice.reactions = reactions.value;
    schedule();
  });
  for (const b of document.querySelectorAll("button[data-export]")) {
    const slot = b.dataset.plot === "far" ? "far" : Number(b.dataset.plot) - 1;
    b.addEventListener("click", () => plotExport(slot, b.dataset.export));
  }
  machine = new MachineView();
  runHistory = new History({
    reopen: (entry) => {
      setRequest(structuredClone(entry.request));
      runRequest(entry.request, entry.label);
    },
    compare: (a, b) => compare([
      [a.label, a.request],
      [b.label === a.label ? `${b.label} (2)` : b.label, b.request],
    ]),
  });
  new Sweep({ request: () => (syncFromEditor() ? state.request : null), current: () => state.request, busy: () => Boolean(state.abort) });
  $("curl").textContent = curlCommand(location.origin);

  $("form").addEventListener("submit", onRun);
  $("cancel").addEventListener("click", () => state.abort?.abort());
  $("compare").addEventListener("click", onCompare);
  $("critical").addEventListener("click", onCritical);
  $("keep-reference").addEventListener("click", onKeepReference);
  $("clear-reference").addEventListener("click", onClearReference);
  $("load-example").addEventListener("click", () => loadExample($("example").value));
  $("reset-edits").addEventListener("click", () => {
    forget();
    runHistory.replaceUrl();
    loadExample($("example").value);
  });
  $("reset-zoom").addEventListener("click", () => setZoom(null));
  $("download-ndjson").addEventListener("click", onDownloadNdjson);
  $("download-csv").addEventListener("click", onDownloadCsv);
  $("download-request").addEventListener("click", onDownloadRequest);
  $("copy-curl").addEventListener("click", onCopyCurl);
  $("share").addEventListener("click", onShare);
  $("print").addEventListener("click", () => print());
  wireUpload(
    (request, name) => {
      setRequest(request);
      clearProblems();
      showAlert("");
      $("upload-status").textContent = `Loaded ${name}.`;
      hook.uploaded = name;
      schedule();
    },
    (why) => showAlert(`Cannot read the file: ${why}`),
  );
  // Read when asked: uPlot commits its scales after the frame that set them.
  Object.defineProperty(hook, "plots", {
    enumerable: true,
    get: () =>
      Object.fromEntries(
        Object.entries(plots).map(([k, p]) => [
          k === "far" ? "far" : `p${Number(k) + 1}`,
          {
            points: p.points,
            series: p.seriesCount,
            runs: p.runCount,
            strokes: p.strokes,
            drawn: p.drawn,
            width: p.size().width,
            decimated: p.decimated,
            answer: p.answer, // the worker's decimation drawn: {seq, buckets, x0, x1, samples, read}
            asked: p.seq,
            range: p.drawnRange(),
            title: p.title,
            xTicks: p.xTicks(),
            x: p.chart ? [p.chart.scales.x.min, p.chart.scales.x.max] : null,
          },
        ]),
      ),
  });
  hook.decimation = workerStats;
  hook.exports = { csv: () => csvText(shownRuns()), ndjson: () => ndjsonText(shownRuns()) };

  // A shared link wins over the edits kept from the last visit, which win over the example.
  const linked = requestFromLink();
  const kept = remembered();
  await listExamples();
  if (linked) {
    setRequest(linked);
    hook.loadedFrom = "link";
  } else if (kept) {
    setRequest(kept);
    hook.loadedFrom = "storage";
  } else {
    await loadExample(DEFAULT_EXAMPLE);
    hook.loadedFrom = "example";
  }
  fillForm();
  setRunning(false);
  schedule();
  hook.state = "idle";
  hook.ready = true;
}

start();
