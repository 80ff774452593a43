// Time plots on uPlot (vendored, loaded as the global `uPlot` by index.html).
//
// A plot shows one or more runs; each run contributes lines (exact, direct, nonlinear, …)
// in the run's colours. The chart is rebuilt only when the set of lines changes; new
// samples go through setData, which the page calls at most once per animation frame.
//
// Every plot of the page shares one time axis: drag across any plot to zoom all of them,
// double-click (or "Reset zoom") to see the whole run again; the cursor is shared too.

/* global uPlot */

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

/** Beyond this many samples a plot draws a decimated copy (every bucket's extremes). */
export const MAX_POINTS = 6000;

/**
 * The samples a decimated plot keeps: per bucket of consecutive samples its first, and
 * the lowest and highest of every line (so no peak is lost), in time order.
 */
/** Samples per bucket so that `total` samples of `lines` lines draw about MAX_POINTS. */
export function bucketSize(total, lines) {
  return Math.max(1, Math.ceil(total / Math.max(1, Math.floor(MAX_POINTS / (1 + 2 * Math.max(1, lines))))));
}

/** The samples a bucket [s, e) keeps: its ends and every line's lowest and highest. */
export function bucketKeep(cols, s, e) {
  const bucket = new Set([s, e - 1]);
  for (const v of cols) {
    let lo = -1;
    let hi = -1;
    for (let i = s; i < e; i++) {
      const y = v[i];
      if (y == null) continue;
      if (lo < 0 || y < v[lo]) lo = i;
      if (hi < 0 || y > v[hi]) hi = i;
    }
    if (lo >= 0) bucket.add(lo).add(hi);
  }
  return [...bucket].sort((a, b) => a - b);
}

/** Every bucket's kept samples, in time order (the whole series at once). */
export function decimation(data) {
  const n = data[0].length;
  const cols = data.slice(1).filter((c) => c.constant === undefined);
  const per = bucketSize(n, cols.length);
  const keep = [];
  for (let s = 0; s < n; s += per) keep.push(...bucketKeep(cols, s, Math.min(n, s + per)));
  return keep;
}

function heightFor(width) {
  return Math.round(Math.max(190, Math.min(320, width * 0.48)));
}

/** The zoom every plot follows: null (the whole run) or [t0, t1]. */
const group = { zoom: null, plots: new Set(), listeners: new Set() };

export function setZoom(range) {
  group.zoom = range && range[1] > range[0] ? [range[0], range[1]] : null;
  for (const p of group.plots) p.applyZoom();
  for (const f of group.listeners) f(group.zoom);
}

export const zoom = () => group.zoom;
export const onZoom = (f) => group.listeners.add(f);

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
    this.drawn = 0;
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(el);
    group.plots.add(this);
  }

  size() {
    const width = Math.max(240, Math.floor(this.el.clientWidth));
    return { width, height: heightFor(width) };
  }

  resize() {
    if (!this.chart) return;
    const s = this.size();
    if (s.width !== this.chart.width || s.height !== this.chart.height) this.chart.setSize(s);
  }

  /** The x range shown: the zoom, or [0, the end of the longest run]. */
  xRange() {
    return group.zoom ?? [0, Math.max(this.xMax, 1e-9)];
  }

  applyZoom() {
    if (!this.chart) return;
    const [min, max] = this.xRange();
    this.chart.setScale("x", { min, max });
  }

  /**
   * Draw runs. `runs`: [{id, label, colour, t: number[], interval, lines: [{name, values,
   * dash, width, colour, constant}]}]; a line with `constant` is a horizontal line (values
   * unused). `xMax`: the end of the x axis (the longest run's t_end), so plots fill left
   * to right, and an empty plot still has a time axis.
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
    const data = this.data(runs, lines, signature);
    if (signature !== this.signature || !this.chart) {
      this.signature = signature;
      this.build(lines, data);
    } else {
      this.chart.setData(data, true);
    }
    this.points = runs.length ? runs[runs.length - 1].t.length : 0;
    this.seriesCount = lines.filter(({ line }) => line.constant === undefined).length;
    this.runCount = runs.length;
    this.strokes = lines.map(({ line }) => ({ name: line.name, colour: line.colour, dash: line.dash ?? null }));
    this.el.dataset.points = String(this.points);
    this.el.dataset.series = String(this.seriesCount);
    this.el.dataset.runs = String(this.runCount);
  }

  data(runs, lines, signature) {
    const d = this.fullData(runs, lines);
    const n = d[0].length;
    this.drawn = n;
    // Constant lines (static value, lift-off) are filled at the length drawn.
    const fill = (cols, len) => cols.map((c) => (c && c.constant !== undefined ? new Array(len).fill(c.constant) : c));
    const total = Math.max(n, ...runs.map((r) => r.expected ?? 0));
    if (total <= MAX_POINTS) return fill(d, n);
    // Decimated, bucket by bucket as samples arrive: a bucket's extremes never change
    // once it is complete, so each frame reads only the new samples.
    const cols = d.slice(1).filter((c) => c.constant === undefined);
    const per = bucketSize(total, cols.length);
    const appending = d[0] === this.dec?.x && this.dec.sig === signature && this.dec.per === per && this.dec.done <= n;
    if (!appending) this.dec = { x: d[0], sig: signature, per, done: 0, keep: [] };
    const dec = this.dec;
    while (dec.done + per <= n) {
      for (const i of bucketKeep(cols, dec.done, dec.done + per)) dec.keep.push(i);
      dec.done += per;
    }
    const idx = dec.done < n ? dec.keep.concat(bucketKeep(cols, dec.done, n)) : dec.keep;
    this.drawn = idx.length;
    return fill(
      d.map((col) => {
        if (col.constant !== undefined) return col;
        const out = new Array(idx.length);
        for (let k = 0; k < idx.length; k++) out[k] = col[idx[k]];
        return out;
      }),
      idx.length,
    );
  }

  /** [x, ...one column per line]; a constant line is {constant} until `data` fills it. */
  fullData(runs, lines) {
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
      return [x, ...lines.map(({ line }) => (line.constant !== undefined ? { constant: line.constant } : pad(line.values)))];
    }
    // Different grids (a reference run with another interval): align on the union of times.
    const tables = runs.map((r) => [r.t, ...r.lines.map((l) => (l.constant !== undefined ? r.t.map(() => l.constant) : l.values))]);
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

  /** The x-axis tick labels as drawn (uPlot keeps them per axis). */
  xTicks() {
    return (this.chart?.axes?.[0]?._values ?? []).map(String);
  }
}
