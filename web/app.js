// The page: a form and a JSON editor over one run request, a streamed run drawn as it
// arrives, the modes and the summary, comparisons and exports. Talks only to the public
// API: GET /v1/examples, GET /v1/examples/{name}, POST /v1/validate, POST /v1/runs.

import { FIELDS, OIL, PLOTTED, DEFAULT_EXAMPLE, COMPARE_EXAMPLES } from "./fields.js";
import {
  getAt,
  setAt,
  deleteAt,
  readLines,
  fmt,
  inputValue,
  displayUnit,
  samplesCsv,
  curlCommand,
  partitionErrors,
  locatePointer,
  parseError,
  prettyJson,
} from "./lib.js";
import { TimePlot, RUN_COLOURS } from "./plots.js";

const $ = (id) => document.getElementById(id);
const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
};

// What a test (or a curious engineer in the console) can read about the page.
const hook = {
  ready: false,
  state: "loading",
  samplesExpected: 0,
  samplesReceived: 0,
  samplesPlotted: 0,
  plots: {},
  runs: [],
  problem: null,
};
window.__excavator = hook;

// ------------------------------------------------------------------ runs

let runCounter = 0;

/** One run: the request, the raw lines (for the NDJSON download) and what they said. */
class Run {
  constructor(label, request) {
    this.id = ++runCounter;
    this.label = label;
    this.request = request;
    this.lines = [];
    this.state = "running";
    this.coordinates = [];
    this.units = [];
    this.expected = 0;
    this.interval = 0;
    this.tEnd = 0;
    this.t = [];
    this.exactRows = [];
    this.directRows = [];
    this.far = [];
    this.plotted = {}; // coordinate name -> {exact: [], direct: []} in display units
    this.farKn = [];
    this.hasDirect = false;
    this.run = this.system = this.modes = this.static = this.summary = this.error = null;
  }

  handle(ev) {
    switch (ev.event) {
      case "run":
        this.run = ev;
        this.coordinates = ev.coordinates ?? [];
        this.expected = ev.samples ?? 0;
        this.interval = ev.sampling?.interval_s ?? 0;
        this.tEnd = ev.sampling?.t_end_s ?? 0;
        this.hasDirect = (ev.direct?.method ?? "none") !== "none";
        break;
      case "system":
        this.system = ev;
        this.units = ev.units ?? [];
        if (ev.coordinates) this.coordinates = ev.coordinates;
        this.index = null;
        break;
      case "modes":
        this.modes = ev;
        break;
      case "static":
        this.static = ev;
        break;
      case "sample":
        this.sample(ev);
        break;
      case "summary":
        this.summary = ev;
        this.state = "done";
        break;
      case "error":
        this.error = ev;
        this.state = "failed";
        break;
      default:
        break; // events added later are kept in `lines` and otherwise ignored
    }
  }

  sample(ev) {
    if (!this.index) {
      this.index = PLOTTED.map((name) => {
        const i = this.coordinates.indexOf(name);
        const { scale } = displayUnit(this.units[i] ?? (name === "theta0" ? "m" : "rad"));
        this.plotted[name] = { exact: [], direct: [] };
        return { name, i, scale };
      });
    }
    this.t.push(ev.t);
    this.exactRows.push(ev.exact);
    this.directRows.push(ev.direct ?? null);
    this.far.push(ev.far_track_n ?? null);
    this.farKn.push(ev.far_track_n == null ? null : ev.far_track_n / 1000);
    for (const { name, i, scale } of this.index) {
      const p = this.plotted[name];
      p.exact.push(i >= 0 ? ev.exact[i] * scale : null);
      p.direct.push(i >= 0 && ev.direct ? ev.direct[i] * scale : null);
    }
  }

  /** The far-track reaction at rest [N], from the static event or the summary. */
  farStatic() {
    return this.static?.reactions?.far_track_n ?? this.summary?.stability?.far_track_static_n ?? null;
  }
}

const state = {
  request: null, // the request the editor holds (parsed), or null while it does not parse
  current: null,
  reference: null,
  comparison: null, // [Run, Run] while a comparison is shown
  abort: null,
  lastOil: {}, // E_u, η, T the last run reported: to prefill the other way of giving oil
  oilMemory: {}, // what the oil object held before a switch (its grade, say), to restore
};

function shownRuns() {
  if (state.comparison) return state.comparison;
  return [state.reference, state.current].filter(Boolean);
}

// ------------------------------------------------------------------ the form

const inputs = new Map(); // pointer -> {field, input, error, wrap}

function buildForm() {
  for (const f of FIELDS) {
    const id = `f-${f.id}`;
    const errorId = `${id}-error`;
    const hintId = f.hint ? `${id}-hint` : null;
    const label = el(
      "label",
      { for: id },
      f.label,
      f.unit ? el("span", { class: "unit", text: ` [${f.unit}]` }) : null,
    );
    let input;
    if (f.options) {
      input = el("select", { id, name: f.id });
      for (const [value, text] of f.options) input.append(el("option", { value, text }));
    } else {
      input = el("input", {
        id,
        name: f.id,
        type: "text",
        inputmode: "decimal",
        autocomplete: "off",
        spellcheck: "false",
      });
    }
    input.dataset.pointer = f.pointer;
    input.setAttribute("aria-describedby", [hintId, errorId].filter(Boolean).join(" "));
    const error = el("p", { id: errorId, class: "field-error", hidden: true });
    const wrap = el(
      "div",
      { class: "field", "data-pointer": f.pointer },
      label,
      input,
      hintId ? el("p", { id: hintId, class: "hint", text: f.hint }) : null,
      error,
    );
    document.querySelector(`.fields[data-group="${f.group}"]`).append(wrap);
    inputs.set(f.pointer, { field: f, input, error, wrap });
    input.addEventListener(f.options ? "change" : "input", () => onFieldInput(f.pointer));
  }
  const way = $("oil-way");
  way.setAttribute("role", "radiogroup");
  way.setAttribute("aria-labelledby", "oil-way-label");
  for (const w of OIL.ways) {
    const id = `oil-way-${w.value}`;
    const radio = el("input", { type: "radio", name: "oil-way", id, value: w.value });
    radio.addEventListener("change", () => onOilWay(w.value));
    way.append(el("span", { class: "radio" }, radio, el("label", { for: id, text: w.label })));
  }
}

function oilWay(request) {
  return OIL.detect(getAt(request, OIL.pointer));
}

/** Show the request's values in the form (the editor is the source of truth). */
function fillForm() {
  const req = state.request;
  if (!req) return;
  const way = oilWay(req);
  for (const r of document.querySelectorAll('input[name="oil-way"]')) r.checked = r.value === way;
  for (const { field, input, wrap } of inputs.values()) {
    wrap.hidden = field.oil !== undefined && field.oil !== way;
    if (document.activeElement === input) continue; // do not fight the typist
    const v = getAt(req, field.pointer);
    if (field.options) {
      if (typeof v === "string") input.value = v;
    } else {
      input.value = typeof v === "number" ? inputValue(v * (field.scale ?? 1)) : "";
    }
  }
}

function writeEditor() {
  $("editor").value = prettyJson(state.request);
  setEditorStatus("");
}

function parseNumber(text) {
  const t = text.trim().replace(/\u2212/g, "-").replace(/,/g, ".");
  if (t === "") return { empty: true };
  const v = Number(t);
  return Number.isFinite(v) ? { value: v } : { error: "enter a number, e.g. 80 or 1e-8" };
}

function onFieldInput(pointer) {
  const { field, input } = inputs.get(pointer);
  if (!state.request) {
    setFieldError(pointer, "fix the JSON below first: the form edits it");
    return;
  }
  if (field.options) {
    setAt(state.request, pointer, input.value);
  } else {
    const n = parseNumber(input.value);
    if (n.error) {
      setFieldError(pointer, n.error);
      return;
    }
    if (n.empty) deleteAt(state.request, pointer);
    else setAt(state.request, pointer, Number((n.value / (field.scale ?? 1)).toPrecision(12)));
  }
  setFieldError(pointer, null);
  writeEditor();
  scheduleValidate();
}

function onOilWay(way) {
  if (!state.request) return;
  const oil = getAt(state.request, OIL.pointer) ?? {};
  const known = { ...state.lastOil, ...state.oilMemory, ...oil };
  state.oilMemory = { ...state.oilMemory, ...oil };
  setAt(state.request, OIL.pointer, OIL.convert(oil, way, known));
  writeEditor();
  fillForm();
  scheduleValidate();
}

// ------------------------------------------------------------------ the JSON editor

let editorTimer = 0;

function setEditorStatus(text, invalid = false) {
  $("editor-status").textContent = text;
  $("editor-status").classList.toggle("bad", invalid);
  $("editor").setAttribute("aria-invalid", invalid ? "true" : "false");
}

/** Parse the editor; true when it holds a JSON object (state.request updated). */
function syncFromEditor() {
  const text = $("editor").value;
  try {
    const v = JSON.parse(text);
    if (v === null || typeof v !== "object" || Array.isArray(v)) {
      setEditorStatus("The request must be a JSON object.", true);
      state.request = null;
      return false;
    }
    state.request = v;
    setEditorStatus("");
    fillForm();
    return true;
  } catch (err) {
    state.request = null;
    setEditorStatus(`Not valid JSON — ${parseError(text, err).message}`, true);
    return false;
  }
}

function onEditorInput() {
  clearTimeout(editorTimer);
  editorTimer = setTimeout(() => {
    if (syncFromEditor()) scheduleValidate();
  }, 250);
}

/** Select the text of the value a pointer names, and bring it into view. */
function revealInEditor(pointer) {
  const editor = $("editor");
  const loc = locatePointer(editor.value, pointer);
  $("json-details").open = true;
  editor.focus();
  if (!loc) return;
  editor.setSelectionRange(loc.start, loc.end);
  const line = editor.value.slice(0, loc.start).split("\n").length;
  const lineHeight = parseFloat(getComputedStyle(editor).lineHeight) || 18;
  editor.scrollTop = Math.max(0, (line - 4) * lineHeight);
}

// ------------------------------------------------------------------ problems

function setFieldError(pointer, message) {
  const { input, error } = inputs.get(pointer);
  if (message) {
    input.setAttribute("aria-invalid", "true");
    error.textContent = message;
    error.hidden = false;
  } else {
    input.removeAttribute("aria-invalid");
    error.textContent = "";
    error.hidden = true;
  }
}

function clearProblems() {
  for (const pointer of inputs.keys()) setFieldError(pointer, null);
  $("problem").hidden = true;
  $("problem-list").replaceChildren();
  hook.problem = null;
}

/** Put each error next to the field it names; the rest in a list under the editor. */
function showProblem(problem, { focus = false } = {}) {
  clearProblems();
  hook.problem = problem;
  const visible = new Set(
    [...inputs.entries()].filter(([, v]) => !v.wrap.hidden).map(([pointer]) => pointer),
  );
  const { atField, elsewhere } = partitionErrors(problem, visible);
  for (const [pointer, details] of atField) setFieldError(pointer, details.join("; "));
  const list = $("problem-list");
  for (const e of elsewhere) {
    const pointer = e.pointer ?? "";
    const item = el(
      "li",
      { "data-pointer": pointer },
      pointer ? el("code", { text: pointer }) : null,
      pointer ? ": " : "",
      e.detail ?? "",
    );
    if (pointer) {
      const b = el("button", { type: "button", class: "link", text: "show in JSON" });
      b.addEventListener("click", () => revealInEditor(pointer));
      item.append(" ", b);
    }
    list.append(item);
  }
  if (atField.size > 0) {
    list.append(
      el("li", {
        class: "hint",
        text: `${atField.size === 1 ? "One error is" : `${atField.size} errors are`} shown at ${atField.size === 1 ? "its field" : "their fields"} in the form above.`,
      }),
    );
  }
  $("problem-title").textContent = `${problem.title ?? "Request refused"}${problem.status ? ` (${problem.status})` : ""}`;
  $("problem-detail").textContent =
    problem.errors?.length || !problem.detail ? "" : problem.detail;
  $("problem").hidden = false;
  if (elsewhere.length || problem.line) $("json-details").open = true;
  if (problem.line && problem.column) {
    const text = $("editor").value;
    const lines = text.split("\n");
    const offset = lines.slice(0, problem.line - 1).reduce((a, l) => a + l.length + 1, 0) + problem.column - 1;
    $("editor").setSelectionRange(offset, offset);
  }
  if (focus) {
    const first = [...atField.keys()][0];
    if (first) inputs.get(first).input.focus();
    else if (elsewhere.length) list.querySelector("button")?.focus();
  }
}

async function problemOf(res) {
  const type = res.headers.get("content-type") ?? "";
  const text = await res.text();
  if (type.includes("json")) {
    try {
      return JSON.parse(text);
    } catch {
      /* fall through */
    }
  }
  return { title: `HTTP ${res.status}`, status: res.status, detail: text.slice(0, 500), errors: [] };
}

// Live validation: after an edit settles, ask /v1/validate (204 or a problem).
let validateTimer = 0;
let validateSeq = 0;

function scheduleValidate() {
  clearTimeout(validateTimer);
  validateTimer = setTimeout(validate, 600);
}

async function validate() {
  if (!state.request || state.abort) return;
  const seq = ++validateSeq;
  try {
    const res = await fetch("/v1/validate", {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/problem+json" },
      body: JSON.stringify(state.request),
    });
    if (seq !== validateSeq) return;
    if (res.status === 204 || res.ok) clearProblems();
    else if (res.status === 400 || res.status === 422) showProblem(await problemOf(res));
  } catch {
    /* the service is unreachable: the run will say so */
  }
}

// ------------------------------------------------------------------ running

function setRunning(running) {
  $("run").disabled = running;
  $("compare").disabled = running;
  $("load-example").disabled = running;
  $("cancel").disabled = !running;
  $("keep-reference").disabled = running || !state.current?.summary;
  $("clear-reference").disabled = running || !state.reference;
  $("download-ndjson").disabled = running || !state.current?.lines.length;
  $("download-csv").disabled = running || !state.current?.t.length;
  document.body.classList.toggle("running", running);
}

function announce(text) {
  $("status").textContent = text;
}

function showAlert(text) {
  $("run-alert").textContent = text;
  $("run-alert").hidden = !text;
}

async function streamRun(run, signal) {
  const res = await fetch("/v1/runs", {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "application/x-ndjson" },
    body: JSON.stringify(run.request),
    signal,
  });
  if (!res.ok) {
    const problem = await problemOf(res);
    throw Object.assign(new Error(problem.title ?? `HTTP ${res.status}`), { problem });
  }
  for await (const line of readLines(res.body)) {
    run.lines.push(line);
    let ev;
    try {
      ev = JSON.parse(line);
    } catch {
      throw new Error(`the service sent a line that is not JSON: ${line.slice(0, 80)}`);
    }
    run.handle(ev);
    if (ev.event === "system" && ev.oil) state.lastOil = { ...ev.oil };
    if (ev.event !== "sample") tablesDirty = true;
    schedule();
  }
  if (!run.summary && !run.error) throw new Error("the stream ended before the summary");
}

/** Run one or more requests one after the other (two cores are shared: no parallel runs). */
async function execute(runs) {
  clearTimeout(validateTimer);
  validateSeq++;
  clearProblems();
  showAlert("");
  const controller = new AbortController();
  state.abort = controller;
  hook.state = "running";
  setRunning(true);
  tablesDirty = true;
  schedule();
  let active = null;
  try {
    for (const run of runs) {
      active = run;
      announce(`Run ${run.label} started.`);
      await streamRun(run, controller.signal);
      if (run.error) {
        showAlert(`The run ${run.label} stopped at t = ${fmt(run.error.t)} s (${run.error.kind}): ${run.error.detail}`);
        break;
      }
    }
    const last = runs[runs.length - 1];
    hook.state = last.state === "done" ? "done" : "failed";
    announce(
      hook.state === "done"
        ? `Run finished: ${last.t.length} samples${last.summary?.wall_time_s != null ? ` in ${fmt(last.summary.wall_time_s, 2)} s` : ""}.`
        : "Run failed.",
    );
  } catch (err) {
    if (active) active.state = err.name === "AbortError" ? "cancelled" : "failed";
    if (err.name === "AbortError") {
      hook.state = "cancelled";
      announce("Run cancelled.");
    } else if (err.problem) {
      hook.state = "refused";
      // The refused run draws nothing: drop it from what is shown.
      if (state.current === active) state.current = null;
      if (state.comparison?.includes(active)) state.comparison = null;
      showAlert(`The request was refused: ${err.problem.title ?? ""}. See the errors at the form and under the JSON editor.`);
      showProblem(err.problem, { focus: true });
      announce("The request was refused.");
    } else {
      hook.state = "failed";
      showAlert(`The run failed: ${err.message}`);
      announce("Run failed.");
    }
  } finally {
    state.abort = null;
    setRunning(false);
    tablesDirty = true;
    schedule();
  }
}

function runLabel(request) {
  const oil = getAt(request, OIL.pointer);
  if (oil && typeof oil.temperature_c === "number") return `${fmt(oil.temperature_c)} °C`;
  if (oil && typeof oil.bulk_modulus_pa === "number")
    return `E_u ${fmt(oil.bulk_modulus_pa / 1e9, 3)} GPa`;
  return `run ${runCounter + 1}`;
}

function onRun(e) {
  e.preventDefault();
  if (state.abort) return;
  clearTimeout(editorTimer);
  if (!syncFromEditor()) {
    $("json-details").open = true;
    $("editor").focus();
    return;
  }
  const run = new Run(runLabel(state.request), structuredClone(state.request));
  if (state.reference && state.reference.label === run.label) run.label += ` #${run.id}`;
  state.comparison = null;
  state.current = run;
  execute([run]);
}

async function onCompare() {
  if (state.abort) return;
  try {
    const requests = await Promise.all(COMPARE_EXAMPLES.map(([name]) => fetchExample(name)));
    const runs = requests.map((req, k) => new Run(COMPARE_EXAMPLES[k][1], req));
    state.comparison = runs;
    state.current = runs[runs.length - 1];
    await execute(runs);
  } catch (err) {
    showAlert(`Cannot load the examples to compare: ${err.message}`);
  }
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

// ------------------------------------------------------------------ drawing

const plots = {};
let frame = 0;
let tablesDirty = false;

function schedule() {
  if (!frame) frame = requestAnimationFrame(draw);
}

function draw() {
  frame = 0;
  const runs = shownRuns();
  const xMax = Math.max(0, ...runs.map((r) => r.tEnd || r.t[r.t.length - 1] || 0));
  const coloured = runs.map((r, k) => ({ r, colour: RUN_COLOURS[k % RUN_COLOURS.length] }));
  for (const name of PLOTTED) {
    plots[name].show(
      coloured.map(({ r, colour }) => ({
        id: r.id,
        label: runs.length > 1 ? r.label : "",
        colour,
        t: r.t,
        interval: r.interval,
        lines: [
          { name: "exact", values: r.plotted[name]?.exact ?? [] },
          ...(r.hasDirect ? [{ name: "direct", values: r.plotted[name]?.direct ?? [], dash: [6, 4] }] : []),
        ],
      })),
      xMax,
    );
  }
  plots.far.show(
    coloured.map(({ r, colour }, k) => {
      const lines = [{ name: "far track", values: r.farKn }];
      const st = r.farStatic();
      if (st !== null) lines.push({ name: "static", constant: st / 1000, dash: [2, 4], width: 1 });
      if (k === 0) lines.push({ name: "lift-off (0)", constant: 0, colour: "#222", width: 1, dash: [8, 3], shared: true });
      return { id: r.id, label: runs.length > 1 ? r.label : "", colour, t: r.t, interval: r.interval, lines };
    }),
    xMax,
  );
  const cur = state.current ?? runs[runs.length - 1];
  hook.samplesExpected = cur?.expected ?? 0;
  hook.samplesReceived = cur?.t.length ?? 0;
  hook.samplesPlotted = plots.theta0.points;
  hook.plots = Object.fromEntries(
    Object.entries(plots).map(([k, p]) => [k, { points: p.points, series: p.seriesCount, runs: p.runCount }]),
  );
  hook.runs = runs.map((r) => ({
    id: r.id,
    label: r.label,
    state: r.state,
    samples: r.t.length,
    expected: r.expected,
    complexModes: r.modes?.complex?.length ?? null,
  }));
  drawProgress(cur);
  if (tablesDirty) {
    tablesDirty = false;
    drawTables(runs);
  }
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

const th = (text, attrs = {}) => el("th", { scope: "col", ...attrs, text });

/** A column header for a run, with the colour its lines have in the plots. */
function runHeader(run, k) {
  return el(
    "th",
    { scope: "col" },
    el("span", { class: "swatch", "aria-hidden": "true", style: null, "data-colour": String(k % RUN_COLOURS.length) }),
    run.label || "this run",
  );
}
const td = (text, attrs = {}) => el("td", { ...attrs, text });

function table(caption, head, rows, attrs = {}) {
  return el(
    "table",
    attrs,
    el("caption", { text: caption }),
    el("thead", {}, el("tr", {}, ...head.map((h) => th(h)))),
    el("tbody", {}, ...rows.map((cells) => el("tr", {}, ...cells))),
  );
}

function drawTables(runs) {
  // Stability and cross-check: one column per run shown.
  const kn = (n) => (n == null ? "—" : fmt(n / 1000, 4));
  const rowsSpec = [
    ["Far-track reaction at rest [kN]", (r) => kn(r.summary?.stability?.far_track_static_n ?? r.farStatic())],
    ["Far-track minimum [kN]", (r) => kn(r.summary?.stability?.far_track_min_n)],
    ["… at time [s]", (r) => fmt(r.summary?.stability?.far_track_min_time_s)],
    ["Dynamic margin R_min / R_static [–]", (r) => fmt(r.summary?.stability?.margin)],
    [
      "Track lift-off",
      (r) => {
        const s = r.summary?.stability;
        if (!s) return "—";
        return s.lift_off ? "YES — lift-off, tipping risk" : "no";
      },
      (r) => (r.summary?.stability?.lift_off ? "warn" : null),
    ],
    [
      "Disturbance scale to lift-off [–]",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("lift_off_scale" in s)) return "—";
        return s.lift_off_scale == null ? "never (far track does not unload)" : `× ${fmt(s.lift_off_scale, 3)}`;
      },
      (r) => (r.summary?.stability?.lift_off_scale != null && r.summary.stability.lift_off_scale < 1 ? "warn" : null),
    ],
    [
      "Static stability ratio [–]",
      (r) => {
        const s = r.summary?.stability;
        if (!s) return r.static?.reactions ? fmt(r.static.reactions.stability_ratio) : "—";
        return s.static_stability_ratio == null ? "∞ (no overturning)" : fmt(s.static_stability_ratio);
      },
    ],
    [
      "Linear model valid until [s]",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("linear_valid_until_s" in s)) return "—";
        return s.linear_valid_until_s == null ? "whole run" : `${fmt(s.linear_valid_until_s)} (${s.linear_valid_reason})`;
      },
      (r) => (r.summary?.stability?.linear_valid_until_s != null ? "warn" : null),
    ],
    [
      "Statically unstable",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("statically_unstable" in s)) return "—";
        return s.statically_unstable ? "YES — cannot stand at rest" : "no";
      },
      (r) => (r.summary?.stability?.statically_unstable ? "warn" : null),
    ],
    ["Near-track maximum [kN]", (r) => kn(r.summary?.stability?.near_track_max_n)],
    [
      "Cross-check: max |direct − exact| / max |exact|",
      (r) => (r.summary?.crosscheck ? `${fmt(r.summary.crosscheck.max_rel_diff, 3)} (${r.summary.crosscheck.method})` : r.summary ? "no direct method" : "—"),
    ],
    ["Classical modal (eq. 18) vs exact", (r) => fmt(r.summary?.classical_modal?.max_rel_diff, 3)],
    ["All modes damped (Re λ < 0)", (r) => (r.modes ? (r.modes.stable ? "yes" : "NO") : "—"), (r) => (r.modes && !r.modes.stable ? "warn" : null)],
    [
      "Oil E_u [GPa] / η [mPa·s]",
      (r) => (r.system?.oil ? `${fmt(r.system.oil.bulk_modulus_pa / 1e9, 3)} / ${fmt(r.system.oil.viscosity_pa_s * 1e3, 3)}` : "—"),
    ],
    ["Total mass [kg]", (r) => fmt(r.system?.total_mass_kg, 6)],
    ["Samples", (r) => `${r.t.length} / ${r.expected || "?"}`],
    ["Wall time [s]", (r) => fmt(r.summary?.wall_time_s, 3)],
  ];
  if (runs.some((r) => r.summary?.verdict)) {
    rowsSpec.push([
      "Acceptance criteria",
      (r) => {
        const v = r.summary?.verdict;
        if (!v) return "—";
        const failed = v.criteria.filter((c) => !c.passed).map((c) => c.name);
        return v.passed ? "passed" : `FAILED: ${failed.join(", ")}`;
      },
      (r) => (r.summary?.verdict && !r.summary.verdict.passed ? "warn" : null),
    ]);
  }
  const stability = $("stability");
  if (!runs.length) {
    stability.replaceChildren(el("p", { class: "hint", text: "Run to see the summary." }));
  } else {
    stability.replaceChildren(
      el(
        "table",
        { id: "stability-table" },
        el("caption", { text: "Dynamic stability (docs/model.md §6) and the direct cross-check" }),
        el("thead", {}, el("tr", {}, th("Quantity"), ...runs.map((r, k) => runHeader(r, k)))),
        el(
          "tbody",
          {},
          ...rowsSpec.map(([name, value, cls]) =>
            el("tr", {}, el("th", { scope: "row", text: name }), ...runs.map((r) => td(value(r), { class: cls?.(r) ?? null }))),
          ),
        ),
      ),
    );
  }

  // Complex modes: one table per run, one row per mode.
  const modes = $("modes");
  const withModes = runs.filter((r) => r.modes);
  if (!withModes.length) {
    modes.replaceChildren(el("p", { class: "hint", text: "Run to see the modes." }));
  } else {
    modes.replaceChildren(
      ...withModes.map((r) =>
        table(
          `${r.label ? `${r.label}: ` : ""}${r.modes.complex.length} complex modes, ascending frequency${r.modes.k_indefinite ? " — K is indefinite: the pose is statically unstable" : ""}`,
          ["#", "λ [1/s]", "f [Hz]", "ζ [–]", "Period [s]", "τ [s]", "Dominant", "Kind"],
          r.modes.complex.map((m, k) => [
            td(String(k + 1)),
            td(`${fmt(m.re)} ${m.im < 0 ? "−" : "±"} ${fmt(Math.abs(m.im))}i`),
            td(fmt(m.frequency_hz)),
            td(fmt(m.damping_ratio, 3)),
            td(fmt(m.period_s)),
            td(fmt(m.time_constant_s)),
            td(m.dominant ?? String(m.dominant_coordinate ?? "")),
            td(m.kind ?? "", { class: m.kind === "unstable" ? "warn" : null }),
          ]),
          { class: "modes-table", "data-run": String(r.id) },
        ),
      ),
    );
  }

  // Per coordinate: peak, RMS, period, damping time, cross-check.
  const coords = $("coordinates");
  const withSummary = runs.filter((r) => r.summary);
  if (!withSummary.length) {
    coords.replaceChildren(el("p", { class: "hint", text: "Run to see peaks and damping times." }));
  } else {
    coords.replaceChildren(
      ...withSummary.map((r) =>
        table(
          `${r.label ? `${r.label}: ` : ""}indicators from the exact solution (damping time: last |q| above ${fmt((r.run?.damping_threshold ?? 0.05) * 100)} % of the peak)`,
          ["Coordinate", "Peak", "at [s]", "RMS", "Period [s]", "Damping time [s]", "Direct vs exact [–]"],
          r.coordinates
            .filter((c) => r.summary.coordinates[c])
            .map((c) => {
              const s = r.summary.coordinates[c];
              const { unit, scale } = displayUnit(r.units[r.coordinates.indexOf(c)]);
              return [
                el("th", { scope: "row", text: c }),
                td(`${fmt(s.peak * scale)} ${unit}`),
                td(fmt(s.peak_time_s)),
                td(`${fmt(s.rms * scale)} ${unit}`),
                td(fmt(s.period_s)),
                td(s.not_damped_within_run ? "not damped within the run" : fmt(s.damping_time_s, 3)),
                td(fmt(s.crosscheck_rel_diff, 3)),
              ];
            }),
          { class: "coords-table", "data-run": String(r.id) },
        ),
      ),
    );
  }

  const notes = [...new Set(runs.flatMap((r) => r.system?.notes ?? []))];
  $("notes").replaceChildren(...notes.map((n) => el("li", { text: n })));
  $("notes").hidden = notes.length === 0;
}

// ------------------------------------------------------------------ exports

function download(name, type, text) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = el("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

const fileLabel = (run) => run.label.replace(/[^A-Za-z0-9.-]+/g, "-").replace(/^-|-$/g, "");

function onDownloadNdjson() {
  const r = state.current;
  if (r) download(`excavator-run-${fileLabel(r)}.ndjson`, "application/x-ndjson", r.lines.join("\n") + "\n");
}

function onDownloadCsv() {
  const r = state.current;
  if (!r) return;
  const csv = samplesCsv({ coordinates: r.coordinates, t: r.t, exact: r.exactRows, direct: r.hasDirect ? r.directRows : [], far: r.far });
  download(`excavator-run-${fileLabel(r)}.csv`, "text/csv", csv);
}

function onDownloadRequest() {
  const text = state.request ? prettyJson(state.request) + "\n" : $("editor").value;
  download("request.json", "application/json", text);
}

async function onCopyCurl() {
  const cmd = $("curl").textContent;
  try {
    await navigator.clipboard.writeText(cmd);
    $("copy-status").textContent = "Copied to the clipboard.";
  } catch {
    const range = document.createRange();
    range.selectNodeContents($("curl"));
    const sel = window.getSelection();
    sel.removeAllRanges();
    sel.addRange(range);
    $("copy-status").textContent = "Selected: press Ctrl+C (⌘C) to copy.";
  }
}

// ------------------------------------------------------------------ start

async function fetchExample(name) {
  const res = await fetch(`/v1/examples/${encodeURIComponent(name)}`, { headers: { Accept: "application/json" } });
  if (!res.ok) throw new Error(`GET /v1/examples/${name}: HTTP ${res.status}`);
  return res.json();
}

async function loadExample(name) {
  try {
    state.request = await fetchExample(name);
    writeEditor();
    fillForm();
    clearProblems();
    showAlert("");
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

async function start() {
  buildForm();
  plots.theta0 = new TimePlot($("plot-theta0"), { title: "θ0 — undercarriage, vertical", yLabel: "θ0 [mm]" });
  plots.theta1 = new TimePlot($("plot-theta1"), { title: "θ1 — undercarriage, rotation", yLabel: "θ1 [°]" });
  plots.theta3 = new TimePlot($("plot-theta3"), { title: "θ3 — boom", yLabel: "θ3 [°]" });
  plots.theta4 = new TimePlot($("plot-theta4"), { title: "θ4 — stick", yLabel: "θ4 [°]" });
  plots.far = new TimePlot($("plot-far"), { title: "Far-track reaction", yLabel: "R_far [kN]" });
  $("curl").textContent = curlCommand(location.origin);

  $("form").addEventListener("submit", onRun);
  $("cancel").addEventListener("click", () => state.abort?.abort());
  $("compare").addEventListener("click", onCompare);
  $("keep-reference").addEventListener("click", onKeepReference);
  $("clear-reference").addEventListener("click", onClearReference);
  $("load-example").addEventListener("click", () => loadExample($("example").value));
  $("editor").addEventListener("input", onEditorInput);
  $("download-ndjson").addEventListener("click", onDownloadNdjson);
  $("download-csv").addEventListener("click", onDownloadCsv);
  $("download-request").addEventListener("click", onDownloadRequest);
  $("copy-curl").addEventListener("click", onCopyCurl);

  await Promise.all([listExamples(), loadExample(DEFAULT_EXAMPLE)]);
  setRunning(false);
  schedule();
  hook.state = "idle";
  hook.ready = true;
}

start();
