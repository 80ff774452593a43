// Time plots on uPlot (vendored, loaded as the global `uPlot` by index.html).
//
// A plot shows one or more runs; each run contributes lines (exact, direct, nonlinear, …)
// in the run's colours. The chart is rebuilt only when the set of lines changes; new
// samples go through setData, which the page calls at most once per animation frame (and
// while a large run streams, for one plot per frame in turn). Beyond MAX_POINTS samples a
// plot draws its pixel decimation (two points per pixel column), which a worker computes
// (decimation-worker.js) and keeps up to date with the new samples only: the main thread
// draws the buckets it answers with and never reads the samples of a large run.
//
// Every plot of the page shares one time axis: drag across any plot to zoom all of them,
// double-click (or "Reset zoom") to see the whole run again; the cursor is shared too.

/* global uPlot */

import { transferables, drawable } from "./decimation.js";

const SAME_GRID_TOL = 1e-9;
const SYNC_KEY = "excavator-dyn-time";

/**
 * Colours of the n-th run shown: one per model, so that exact, direct and nonlinear lines
 * never share a colour (and the table swatches in style.css use `exact`).
 */
export const RUN_COLOURS = [
  { exact: "#1f5fbf", direct: "#e8710a", nonlinear: "#7b3fa0" },
  { exact: "#c0392b", direct: "#2a9d8f", nonlinear: "#8c564b" },
  { exact: "#2e7d32", direct: "#d62c8a", nonlinear: "#5f6b00" },
  { exact: "#4b4b4b", direct: "#9467bd", nonlinear: "#17becf" },
];
export const LIFT_OFF_COLOUR = "#000000";
export const STATIC_COLOUR = "#6b7885";

/**
 * Beyond this many samples a plot draws a decimated copy: one bucket per pixel column of
 * the plot, each bucket drawn as two points, its lowest and highest value of every line
 * (in the order they came), so no peak is lost and a plot draws at most 2 × its width in
 * points however long the run.
 */
export const MAX_POINTS = 6000;

function heightFor(width) {
  return Math.round(Math.max(190, Math.min(320, width * 0.48)));
}

/** The zoom every plot follows: null (the whole run) or [t0, t1]. */
const group = { zoom: null, plots: new Set(), listeners: new Set() };

export function setZoom(range) {
  const zoom = range && range[1] > range[0] ? [range[0], range[1]] : null;
  // A drag ends in every plot of the shared cursor, each asking for the same zoom: once is enough.
  if (String(zoom) === String(group.zoom)) return;
  group.zoom = zoom;
  for (const p of group.plots) p.applyZoom();
  for (const f of group.listeners) f(group.zoom);
}

export const zoom = () => group.zoom;
export const onZoom = (f) => group.listeners.add(f);

// ------------------------------------------------------------------ the decimation worker

// One worker for the page (decimation-worker.js, protocol in decimation.js), started with
// the first batch of samples: it keeps a copy of every run shown and decimates for every
// plot. A plot has at most one request in flight; what changes meanwhile is asked for
// once the answer is in.
let worker = null;
const byId = new Map(); // plot id -> TimePlot
/** What went to and came from the worker (for the page's hook). */
export const workerStats = { samples: 0, requests: 0, answers: 0, drawMsMax: 0, retained: [] };

function decimator() {
  if (worker) return worker;
  worker = new Worker("/assets/decimation-worker.js", { type: "module" });
  worker.onmessage = (e) => {
    workerStats.answers++;
    byId.get(e.data.plot)?.receive(e.data);
  };
  worker.onerror = (e) => {
    console.error(`the decimation worker failed: ${e.message}`);
    for (const p of byId.values()) p.receive(null);
  };
  return worker;
}

/**
 * Hand the worker a batch of a run's samples (worker.js's columns), once the page has
 * copied them into its Run: the buffers are transferred, not copied again.
 */
export function plotSamples(runId, batch) {
  const m = { type: "samples", run: runId, n: batch.n, width: batch.width, t: batch.t, exact: batch.exact, direct: batch.direct, far: batch.far, near: batch.near, nl: batch.nl };
  decimator().postMessage(m, transferables(m));
  workerStats.samples += batch.n;
}

/** The runs shown: the worker forgets the others. */
export function retainRuns(ids) {
  if (!worker || ids.join() === workerStats.retained.join()) return;
  workerStats.retained = ids.slice();
  worker.postMessage({ type: "retain", runs: ids });
}

export class TimePlot {
  /**
   * @param {HTMLElement} el   where the chart goes (its width is followed)
   * @param {object} o         {title, yLabel}
   */
  constructor(el, { title, yLabel }) {
    this.el = el;
    this.title = title;
    this.yLabel = yLabel;
    this.chart = null;
    this.signature = "";
    this.points = 0;
    this.seriesCount = 0;
    this.runCount = 0;
    this.xMax = 1;
    this.strokes = [];
    this.drawn = 0; // points handed to uPlot per line at the last redraw
    this.decimated = false; // whether the runs shown are large (the worker decimates them)
    this.id = byId.size + 1;
    byId.set(this.id, this);
    // The worker's decimation: the request in flight (its seq), whether another is due,
    // and what the last answer drawn covered.
    this.asked = 0;
    this.askedFor = null; // {signature, epoch} of the request in flight
    this.due = false;
    this.seq = 0;
    this.epoch = 0; // bumped when the runs shown stop being decimated: older answers are dropped
    this.answer = null; // {seq, buckets, x0, x1, samples, read} of the answer drawn
    this.waiters = [];
    this.runs = null;
    this.lines = null;
    this.width = 0; // the element's width as the ResizeObserver last saw it (no layout read per frame)
    this.observer = new ResizeObserver((entries) => {
      this.width = Math.floor(entries[entries.length - 1].contentRect.width);
      this.resize();
    });
    this.observer.observe(el);
    group.plots.add(this);
  }

  size() {
    const width = Math.max(240, this.width || Math.floor(this.el.clientWidth));
    return { width, height: heightFor(width) };
  }

  resize() {
    if (!this.chart) return;
    const s = this.size();
    if (s.width !== this.chart.width || s.height !== this.chart.height) {
      this.chart.setSize(s);
      if (this.decimated) this.ask(); // one bucket per pixel column of the new width
    }
  }

  /** The x range shown: the zoom, or [0, the end of the longest run]. */
  xRange() {
    return group.zoom ?? [0, Math.max(this.xMax, 1e-9)];
  }

  applyZoom() {
    if (!this.chart) return;
    const [min, max] = this.xRange();
    this.chart.setScale("x", { min, max });
    if (this.decimated) this.ask(); // the decimation follows the range shown
  }

  /**
   * Draw runs. `runs`: [{id, label, colour, t: number[], interval, expected, lines: [{name,
   * values, column, dash, width, colour, constant}]}]: `values()` gives a line's samples
   * (drawn as they are up to MAX_POINTS), `column` where the decimation worker has them
   * (Run.column); a line with `constant` is a horizontal line. `xMax`: the end of the x
   * axis (the longest run's t_end), so plots fill left to right, and an empty plot still
   * has a time axis.
   */
  show(runs, xMax) {
    this.xMax = xMax > 0 ? xMax : 1;
    const lines = [];
    for (const run of runs) {
      for (const line of run.lines) lines.push({ run, line });
    }
    const signature = JSON.stringify([
      this.xMax,
      lines.map(({ run, line }) => [run.id, run.label, line.colour, line.name, line.dash ?? null]),
    ]);
    this.runs = runs;
    this.lines = lines;
    const total = Math.max(0, ...runs.map((r) => Math.max(r.t.length, r.expected ?? 0)));
    const rebuild = signature !== this.signature || !this.chart;
    this.signature = signature;
    if (total <= MAX_POINTS) {
      if (this.decimated) this.epoch++;
      this.decimated = false;
      this.answer = null;
      const data = this.fullData(runs, lines);
      if (rebuild) this.build(lines, data);
      else this.chart.setData(data, true);
    } else {
      // Large: the worker decimates, the answer is drawn when it comes (receive).
      this.decimated = true;
      if (rebuild) {
        this.answer = null;
        this.build(lines, this.placeholder(lines)); // which asks (applyZoom)
      } else this.ask();
    }
    this.points = runs.length ? runs[runs.length - 1].t.length : 0;
    this.seriesCount = lines.filter(({ line }) => line.constant === undefined).length;
    this.runCount = runs.length;
    this.strokes = lines.map(({ line }) => ({ name: line.name, colour: line.colour, dash: line.dash ?? null }));
    this.el.dataset.points = String(this.points);
    this.el.dataset.drawn = String(this.drawn);
    this.el.dataset.series = String(this.seriesCount);
    this.el.dataset.runs = String(this.runCount);
  }

  /** Every sample, constant lines filled at the length drawn. */
  fullData(runs, lines) {
    const d = this.joined(runs, lines);
    const n = d[0].length;
    this.drawn = n;
    return d.map((c) => (c && c.constant !== undefined ? new Array(n).fill(c.constant) : c));
  }

  /** The chart's columns before the worker's first answer: the buckets' times, no values. */
  placeholder(lines) {
    const buckets = Math.max(1, Math.floor(this.size().width));
    const [x0, x1] = this.xRange();
    const x = Array.from({ length: 2 * buckets }, (_, i) => x0 + ((Math.floor(i / 2) + (i % 2 ? 0.75 : 0.25)) * (x1 - x0)) / buckets);
    this.drawn = 0;
    return [x, ...lines.map(({ line }) => new Array(x.length).fill(line.constant ?? null))];
  }

  /** Ask the worker for the decimation of what is shown now (or once the answer in flight is in). */
  ask() {
    if (this.asked) {
      this.due = true;
      return;
    }
    this.due = false;
    const [x0, x1] = this.xRange();
    const lines = [];
    this.lines.forEach(({ run, line }) => {
      if (line.constant === undefined) lines.push({ run: run.id, ...(line.column ?? { column: "none" }) });
    });
    this.asked = ++this.seq;
    this.askedFor = { signature: this.signature, epoch: this.epoch };
    workerStats.requests++;
    decimator().postMessage({ type: "decimate", plot: this.id, seq: this.seq, buckets: this.size().width, x0, x1, lines });
  }

  /** The worker's answer (null: the worker failed): draw it if it is still what is shown. */
  receive(m) {
    const asked = this.askedFor;
    this.asked = 0;
    if (m && this.chart && this.decimated && asked.epoch === this.epoch && asked.signature === this.signature) {
      const x = drawable(m.x);
      let j = 0;
      const data = [x, ...this.lines.map(({ line }) => (line.constant !== undefined ? new Array(x.length).fill(line.constant) : drawable(m.columns[j++])))];
      const t0 = performance.now();
      this.chart.setData(data, true);
      // uPlot draws in a microtask: this one runs after it (for the benchmark).
      queueMicrotask(() => (workerStats.drawMsMax = Math.max(workerStats.drawMsMax, performance.now() - t0)));
      this.drawn = x.length;
      this.el.dataset.drawn = String(this.drawn);
      this.answer = { seq: m.seq, buckets: m.buckets, x0: m.x0, x1: m.x1, samples: Math.max(0, ...m.samples), read: m.read };
    }
    if (m && this.due) return this.ask();
    this.due = false;
    for (const f of this.waiters.splice(0)) f();
  }

  /** Resolves once the plot draws what it was last asked to (the worker has answered). */
  settled() {
    return this.asked ? new Promise((resolve) => this.waiters.push(resolve)) : Promise.resolve();
  }

  /** [x, ...one column per line]; a constant line is {constant} until `fullData` fills it. */
  joined(runs, lines) {
    if (!runs.length) return [[0, this.xMax]]; // an empty plot still has its time axis
    const sameGrid =
      runs.length <= 1 ||
      runs.every(
        (r) =>
          Math.abs(r.interval - runs[0].interval) <= SAME_GRID_TOL * runs[0].interval &&
          Math.abs((r.t[0] ?? 0) - (runs[0].t[0] ?? 0)) <= SAME_GRID_TOL,
      );
    if (sameGrid) {
      const x = runs.reduce((a, r) => (r.t.length > a.length ? r.t : a), []);
      const pad = (v) => (v.length >= x.length ? v : v.concat(new Array(x.length - v.length).fill(null)));
      return [x, ...lines.map(({ line }) => (line.constant !== undefined ? { constant: line.constant } : pad(line.values())))];
    }
    // Different grids (a reference run with another interval): align on the union of times.
    const tables = runs.map((r) => [r.t, ...r.lines.map((l) => (l.constant !== undefined ? r.t.map(() => l.constant) : l.values()))]);
    return uPlot.join(tables);
  }

  build(lines, data) {
    if (this.chart) this.chart.destroy();
    const { width, height } = this.size();
    const series = [
      { label: "t [s]", value: (u, v) => (v == null ? "—" : v.toFixed(3)) },
      ...lines.map(({ run, line }) => ({
        label: line.name + (run.label && !line.shared ? ` · ${run.label}` : ""),
        stroke: line.colour,
        width: line.width ?? (line.dash ? 1.5 : 2.5),
        dash: line.dash,
        spanGaps: true,
        points: { show: false },
        value: (u, v) => (v == null ? "—" : Number(v.toPrecision(4)).toString()),
      })),
    ];
    const plot = this;
    this.chart = new uPlot(
      {
        width,
        height,
        title: this.title,
        scales: {
          x: { time: false, range: () => plot.xRange() },
        },
        axes: [
          { label: "t [s]", grid: { stroke: "#e3e6ea" } },
          { label: this.yLabel, grid: { stroke: "#e3e6ea" }, size: 64 },
        ],
        legend: { live: true },
        cursor: { drag: { x: true, y: false, setScale: false }, sync: { key: SYNC_KEY, setSeries: false } },
        hooks: {
          setSelect: [
            (u) => {
              const { left, width: w } = u.select;
              if (w > 2) setZoom([u.posToVal(left, "x"), u.posToVal(left + w, "x")]);
              u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
            },
          ],
          setScale: [
            (u, key) => {
              if (key !== "x") return;
              plot.el.dataset.xmin = String(u.scales.x.min);
              plot.el.dataset.xmax = String(u.scales.x.max);
            },
          ],
        },
        series,
      },
      data,
      this.el,
    );
    this.chart.over.addEventListener("dblclick", () => setZoom(null));
    this.applyZoom();
  }

  /** [lowest, highest] value drawn over the lines with samples (not the constant ones). */
  drawnRange() {
    const d = this.chart?.data;
    if (!d || !this.lines) return null;
    let lo = Infinity;
    let hi = -Infinity;
    this.lines.forEach(({ line }, j) => {
      if (line.constant !== undefined) return;
      for (const v of d[j + 1] ?? []) {
        if (v === null || v === undefined || v !== v) continue;
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    });
    return lo <= hi ? [lo, hi] : null;
  }

  /** The x-axis tick labels as drawn (uPlot keeps them per axis). */
  xTicks() {
    return (this.chart?.axes?.[0]?._values ?? []).map(String);
  }
}
