// One run: its request, the raw NDJSON lines (for the download) and what they said,
// collected as they stream in. Plotted series are kept in display units per coordinate.

import { displayUnit } from "./lib.js";

let runCounter = 0;
const KILO = 1e-3; // N -> kN, the reactions as plotted

/**
 * Rows of a fixed width in one growing Float64Array (no object per sample): a run of
 * millions of samples is a few flat buffers. `row(k)` is a view (or null where the row is
 * absent), `get(k, i)` one value; `at(k)` is `row(k)`, so that a Rows reads like an array
 * of rows where one is needed (`rows[k]` is not: use `row`).
 */
export class Rows {
  constructor() {
    this.width = 0;
    this.length = 0;
    this.data = new Float64Array(0);
    this.present = new Uint8Array(0);
  }

  reserve(n) {
    if (n <= this.present.length) return;
    const cap = Math.max(n, 2 * this.present.length, 1024);
    const data = new Float64Array(cap * this.width);
    data.set(this.data.subarray(0, this.length * this.width));
    const present = new Uint8Array(cap);
    present.set(this.present.subarray(0, this.length));
    this.data = data;
    this.present = present;
  }

  /** Append one row (an array or typed array of the width), or null (absent). */
  push(row) {
    if (row && !this.width) this.width = row.length;
    this.reserve(this.length + 1);
    if (row) {
      this.data.set(row, this.length * this.width);
      this.present[this.length] = 1;
    }
    this.length++;
  }

  /** Append n rows of `width` values from `flat` (row k at k·stride); a row is absent where its first value is NaN. */
  pushFlat(flat, n, width, stride = width) {
    if (!this.width) this.width = width;
    this.reserve(this.length + n);
    const w = this.width;
    const data = this.data;
    const present = this.present;
    for (let k = 0; k < n; k++) {
      const from = k * stride;
      if (Number.isNaN(flat[from])) continue;
      const to = (this.length + k) * w;
      for (let j = 0; j < w; j++) data[to + j] = flat[from + j];
      present[this.length + k] = 1;
    }
    this.length += n;
  }

  /** Append n absent rows. */
  pushAbsent(n) {
    this.reserve(this.length + n);
    this.length += n;
  }

  has(k) {
    return this.present[k] === 1;
  }

  get(k, i) {
    return this.data[k * this.width + i];
  }

  row(k) {
    return this.present[k] === 1 ? this.data.subarray(k * this.width, (k + 1) * this.width) : null;
  }

  at(k) {
    return this.row(k);
  }

  /** Every row as an array of views (for an export). */
  toArray() {
    return Array.from({ length: this.length }, (_, k) => this.row(k));
  }
}

export const nextRunNumber = () => runCounter + 1;

export class Run {
  constructor(label, request) {
    this.id = ++runCounter;
    this.label = label;
    this.request = request;
    this.lines = []; // the stream as received: event lines (strings) and sample batches (UTF-8 bytes, newline-terminated)
    this.state = "running";
    this.coordinates = [];
    this.units = [];
    this.expected = 0;
    // The samples the request asks for, before the run event says how many come.
    const sampling = request?.sampling ?? {};
    this.planned = sampling.interval_s > 0 && sampling.t_end_s > 0 ? Math.floor(sampling.t_end_s / sampling.interval_s) + 1 : 0;
    this.interval = 0;
    this.tEnd = 0;
    this.t = [];
    this.exactRows = new Rows();
    this.directRows = new Rows();
    this.nonlinearRows = new Rows(); // q of the nonlinear model (absent after its integration ended)
    this.far = []; // far-track reaction [N], linear model
    this.near = [];
    this.nlFar = []; // nonlinear model's reactions [N] and far-track lift [m]
    this.nlNear = [];
    this.nlLift = [];
    this.nlX1 = [];
    this.hasDirect = false;
    this.hasNonlinear = false;
    this.critical = null; // the critical_summary of POST /v1/critical, when asked for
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
        this.hasNonlinear = ev.nonlinear != null;
        break;
      case "system":
        this.system = ev;
        this.units = ev.units ?? [];
        if (ev.coordinates) this.coordinates = ev.coordinates;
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
    this.t.push(ev.t);
    this.exactRows.push(ev.exact);
    this.directRows.push(ev.direct ?? null);
    this.far.push(ev.far_track_n ?? null);
    this.near.push(ev.near_track_n ?? null);
    const nl = ev.nonlinear;
    this.nonlinearRows.push(nl?.q ?? null);
    this.nlFar.push(nl ? nl.far_track_n : null);
    this.nlNear.push(nl ? nl.near_track_n : null);
    this.nlLift.push(nl ? nl.far_track_lift_m : null);
    this.nlX1.push(nl ? nl.x1_m : null);
  }

  /** A batch of samples as columns (worker.js): the same as `sample` for each row. */
  samples(b) {
    const w = b.width;
    const nw = w + 4;
    const n = b.n;
    const val = (x) => (Number.isNaN(x) ? null : x);
    for (let k = 0; k < n; k++) {
      this.t.push(b.t[k]);
      this.far.push(val(b.far[k]));
      this.near.push(val(b.near[k]));
    }
    this.exactRows.pushFlat(b.exact, n, w);
    if (b.direct) this.directRows.pushFlat(b.direct, n, w);
    else this.directRows.pushAbsent(n);
    if (b.nl) {
      this.nonlinearRows.pushFlat(b.nl, n, w, nw);
      for (let k = 0; k < n; k++) {
        const has = !Number.isNaN(b.nl[k * nw + w]);
        this.nlX1.push(has ? b.nl[k * nw + w] : null);
        this.nlNear.push(has ? b.nl[k * nw + w + 1] : null);
        this.nlFar.push(has ? b.nl[k * nw + w + 2] : null);
        this.nlLift.push(has ? b.nl[k * nw + w + 3] : null);
      }
    } else {
      // No nonlinear model: its per-sample arrays stay short (a missing entry reads as none).
      this.nonlinearRows.pushAbsent(n);
    }
    this.lines.push(b.bytes);
  }

  /** The unit of a coordinate and its display conversion (m -> mm, rad -> °). */
  unitOf(name) {
    const i = this.coordinates.indexOf(name);
    return displayUnit(this.units[i] ?? (name === "theta0" || name === "x1" ? "m" : "rad"));
  }

  /**
   * A series in display units: `coordinate` with `model` exact, direct or nonlinear;
   * or a reaction (`far`, `near`, `nl-far`, `nl-near`) in kN. Cached per length.
   */
  series(key) {
    this.cache ??= new Map();
    let values = this.cache.get(key);
    if (!values) this.cache.set(key, (values = []));
    if (values.length === this.t.length) return values;
    const [kind, name] = key.split(":");
    if (kind === "reaction") {
      const src = { far: this.far, near: this.near, "nl-far": this.nlFar, "nl-near": this.nlNear }[name] ?? [];
      for (let k = values.length; k < this.t.length; k++) values.push(src[k] == null ? null : src[k] * KILO);
    } else {
      const i = this.coordinates.indexOf(name);
      const { scale } = this.unitOf(name);
      const rows = kind === "exact" ? this.exactRows : kind === "direct" ? this.directRows : this.nonlinearRows;
      const end = Math.min(this.t.length, rows.length);
      for (let k = values.length; k < end; k++) values.push(i >= 0 && rows.has(k) ? rows.get(k, i) * scale : null);
    }
    return values;
  }

  /**
   * Where the decimation worker (decimation.js `Columns`) has the series `key`, scaled to
   * the same display units as `series(key)`; null for a coordinate the run does not have.
   */
  column(key) {
    const [kind, name] = key.split(":");
    if (kind === "reaction") return { column: { far: "far", near: "near", "nl-far": "nl-far", "nl-near": "nl-near" }[name] ?? "none", index: 0, scale: KILO };
    const index = this.coordinates.indexOf(name);
    if (index < 0) return null;
    return { column: kind === "nonlinear" ? "nonlinear" : kind, index, scale: this.unitOf(name).scale };
  }

  /** The far-track reaction at rest [N], from the static event or the summary. */
  farStatic() {
    return this.static?.reactions?.far_track_n ?? this.summary?.stability?.far_track_static_n ?? null;
  }

  nearStatic() {
    return this.static?.reactions?.near_track_n ?? null;
  }
}
