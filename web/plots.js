// Time plots on uPlot (vendored, loaded as the global `uPlot` by index.html).
//
// A plot shows one or more runs; each run contributes lines (exact, direct, nonlinear, …)
// in the run's colours. The chart is rebuilt only when the set of lines changes; new
// samples go through setData, which the page calls at most once per animation frame (and
// while a large run streams, for one plot per frame in turn). Beyond MAX_POINTS samples a
// plot draws its pixel decimation (two points per pixel column), kept up to date with the
// new samples only.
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

/**
 * Beyond this many samples a plot draws a decimated copy: one bucket per pixel column of
 * the plot, each bucket drawn as two points, its lowest and highest value of every line
 * (in the order they came), so no peak is lost and a plot draws at most 2 × its width in
 * points however long the run.
 */
export const MAX_POINTS = 6000;

/**
 * Pixel decimation of lines over [x0, x1] in `buckets` buckets of equal time. Bucket b is
 * drawn at two times, b + ¼ and b + ¾ of a bucket, every line taking its bucket's extremes
 * there (null where it has no sample in the bucket). Brought up to date incrementally: a
 * column reads only the samples added since its last call, and writes only the buckets
 * they fall in; the arrays handed out are the same arrays each time (no allocation per
 * redraw). Runs on other time grids fall in the same buckets, so they share the x column.
 */
export class Decimation {
  constructor(buckets, x0, x1) {
    this.buckets = Math.max(1, Math.floor(buckets));
    this.x0 = x0;
    this.x1 = x1;
    const w = (x1 - x0) / this.buckets;
    this.x = new Array(2 * this.buckets);
    for (let b = 0; b < this.buckets; b++) {
      this.x[2 * b] = x0 + (b + 0.25) * w;
      this.x[2 * b + 1] = x0 + (b + 0.75) * w;
    }
    this.lines = new Map();
    this.used = new Set();
    this.read = 0; // samples read by the last update (all columns)
  }

  /** Whether this decimation is the one for `buckets` over [x0, x1]. */
  fits(buckets, x0, x1) {
    return this.buckets === Math.max(1, Math.floor(buckets)) && this.x0 === x0 && this.x1 === x1;
  }

  /**
   * The drawn column of one line: `t` its times, `values` its values (null or NaN where
   * none), both growing; `key` names the line between calls.
   */
  column(key, t, values) {
    this.used.add(key);
    const B = this.buckets;
    let s = this.lines.get(key);
    const n = Math.min(t.length, values.length);
    if (!s || s.t !== t || s.values !== values || s.done > n) {
      s = {
        t,
        values,
        done: 0,
        lo: new Float64Array(B).fill(Infinity),
        hi: new Float64Array(B).fill(-Infinity),
        loAt: new Float64Array(B),
        hiAt: new Float64Array(B),
        out: new Array(2 * B).fill(null),
      };
      this.lines.set(key, s);
    }
    const { lo, hi, loAt, hiAt, out } = s;
    const x0 = this.x0;
    const x1 = this.x1;
    const scale = B / (x1 - x0);
    let first = B;
    let last = -1;
    for (let k = s.done; k < n; k++) {
      const y = values[k];
      if (y === null || y === undefined || y !== y) continue;
      const tk = t[k];
      if (tk < x0 || tk > x1) continue;
      let b = Math.floor((tk - x0) * scale);
      if (b >= B) b = B - 1;
      if (y < lo[b]) {
        lo[b] = y;
        loAt[b] = k;
      }
      if (y > hi[b]) {
        hi[b] = y;
        hiAt[b] = k;
      }
      if (b < first) first = b;
      if (b > last) last = b;
    }
    this.read += n - s.done;
    s.done = n;
    for (let b = first; b <= last; b++) {
      if (lo[b] > hi[b]) continue; // no sample in this bucket
      const lowFirst = loAt[b] <= hiAt[b];
      out[2 * b] = lowFirst ? lo[b] : hi[b];
      out[2 * b + 1] = lowFirst ? hi[b] : lo[b];
    }
    return out;
  }

  /** A horizontal line at `value`, as a column. */
  constant(key, value) {
    this.used.add(key);
    let s = this.lines.get(key);
    if (!s || s.value !== value) {
      s = { value, out: new Array(2 * this.buckets).fill(value) };
      this.lines.set(key, s);
    }
    return s.out;
  }

  /** Start an update: the lines not asked for until `end` are dropped then. */
  begin() {
    this.used.clear();
    this.read = 0;
  }

  end() {
    for (const key of this.lines.keys()) if (!this.used.has(key)) this.lines.delete(key);
  }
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
    this.drawn = 0; // points handed to uPlot per line at the last redraw
    this.read = 0; // samples read to make them
    this.decimated = null; // the Decimation while the runs shown are large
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
      this.redecimate();
    }
  }

  /** The x range shown: the zoom, or [0, the end of the longest run]. */
  xRange() {
    return group.zoom ?? [0, Math.max(this.xMax, 1e-9)];
  }

  applyZoom() {
    if (!this.chart) return;
    if (this.redecimate()) return; // the decimation follows the range shown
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
    const data = this.data(runs, lines);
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
    this.el.dataset.drawn = String(this.drawn);
    this.el.dataset.series = String(this.seriesCount);
    this.el.dataset.runs = String(this.runCount);
  }

  /** The columns to draw: every sample up to MAX_POINTS, the pixel decimation beyond. */
  data(runs, lines) {
    this.runs = runs;
    this.lines = lines;
    const total = Math.max(0, ...runs.map((r) => Math.max(r.t.length, r.expected ?? 0)));
    if (total <= MAX_POINTS) {
      this.decimated = null;
      const d = this.fullData(runs, lines);
      const n = d[0].length;
      this.drawn = n;
      this.read = n * Math.max(1, lines.length);
      // Constant lines (static value, lift-off) are filled at the length drawn.
      return d.map((c) => (c && c.constant !== undefined ? new Array(n).fill(c.constant) : c));
    }
    const [x0, x1] = this.xRange();
    const buckets = this.size().width;
    if (!this.decimated?.fits(buckets, x0, x1)) this.decimated = new Decimation(buckets, x0, x1);
    const dec = this.decimated;
    dec.begin();
    const data = [
      dec.x,
      ...lines.map(({ run, line }, j) =>
        line.constant !== undefined
          ? dec.constant(`${run.id}:${j}:${line.name}`, line.constant)
          : dec.column(`${run.id}:${j}:${line.name}`, run.t, line.values),
      ),
    ];
    dec.end();
    this.drawn = dec.x.length;
    this.read = dec.read;
    return data;
  }

  /** Draw the runs last shown again (a zoom or a new width changes a decimation). */
  redecimate() {
    if (!this.chart || !this.decimated || !this.runs) return false;
    this.chart.setData(this.data(this.runs, this.lines), true);
    return true;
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
