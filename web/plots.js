// Time plots on uPlot (vendored, loaded as the global `uPlot` by index.html).
//
// A plot shows one or more runs; each run contributes lines (exact, direct, …) in the
// run's colour. The chart is rebuilt only when the set of lines changes; new samples go
// through setData, which the page calls at most once per animation frame.

/* global uPlot */

const SAME_GRID_TOL = 1e-9;

/** Colour of the n-th run shown. */
export const RUN_COLOURS = ["#1f5fbf", "#c0392b", "#2e7d32", "#7b3fa0"];

function heightFor(width) {
  return Math.round(Math.max(190, Math.min(320, width * 0.48)));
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
    this.observer = new ResizeObserver(() => this.resize());
    this.observer.observe(el);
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

  /**
   * Draw runs. `runs`: [{id, label, colour, t: number[], interval, lines: [{name, values,
   * dash, width, constant}]}]; a line with `constant` is a horizontal line (values unused).
   * `xMax`: the end of the x axis (the longest run's t_end), so plots fill left to right.
   */
  show(runs, xMax) {
    const lines = [];
    for (const run of runs) {
      for (const line of run.lines) lines.push({ run, line });
    }
    const signature = JSON.stringify([
      xMax,
      lines.map(({ run, line }) => [run.id, run.label, run.colour, line.name, line.dash ?? null]),
    ]);
    const data = this.data(runs, lines);
    if (signature !== this.signature || !this.chart) {
      this.signature = signature;
      this.build(lines, data, xMax);
    } else {
      this.chart.setData(data, true);
    }
    this.points = runs.length ? runs[runs.length - 1].t.length : 0;
    this.seriesCount = lines.filter(({ line }) => line.constant === undefined).length;
    this.runCount = runs.length;
    this.el.dataset.points = String(this.points);
    this.el.dataset.series = String(this.seriesCount);
    this.el.dataset.runs = String(this.runCount);
  }

  data(runs, lines) {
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
      return [x, ...lines.map(({ line }) => (line.constant !== undefined ? x.map(() => line.constant) : pad(line.values)))];
    }
    // Different grids (a reference run with another interval): align on the union of times.
    const tables = runs.map((r) => [r.t, ...r.lines.map((l) => (l.constant !== undefined ? r.t.map(() => l.constant) : l.values))]);
    return uPlot.join(tables);
  }

  build(lines, data, xMax) {
    if (this.chart) this.chart.destroy();
    const { width, height } = this.size();
    const series = [
      { label: "t [s]", value: (u, v) => (v == null ? "—" : v.toFixed(3)) },
      ...lines.map(({ run, line }) => ({
        label: line.name + (run.label && !line.shared ? ` · ${run.label}` : ""),
        stroke: line.colour ?? run.colour,
        width: line.width ?? (line.dash ? 1.5 : 2),
        dash: line.dash,
        spanGaps: true,
        points: { show: false },
        value: (u, v) => (v == null ? "—" : Number(v.toPrecision(4)).toString()),
      })),
    ];
    this.chart = new uPlot(
      {
        width,
        height,
        title: this.title,
        scales: {
          x: { time: false, range: (u, min, max) => [0, Math.max(xMax || 0, max || 0, 1e-9)] },
        },
        axes: [
          { label: "t [s]", grid: { stroke: "#e3e6ea" } },
          { label: this.yLabel, grid: { stroke: "#e3e6ea" }, size: 64 },
        ],
        legend: { live: true },
        cursor: { drag: { x: true, y: false } },
        series,
      },
      data,
      this.el,
    );
  }
}
