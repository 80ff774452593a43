// One run: its request, the raw NDJSON lines (for the download) and what they said,
// collected as they stream in. Plotted series are kept in display units per coordinate.

import { displayUnit } from "./lib.js";

let runCounter = 0;
const KILO = 1e-3; // N -> kN, the reactions as plotted
// The most samples storage is sized for before they come (beyond, it doubles as it fills).
const MAX_EXPECTED = 1 << 22;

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
    this.expected = 0; // rows to make room for at once (`expect`)
  }

  /** The rows the run will have: the first append makes room for them all (no regrowth). */
  expect(n) {
    this.expected = Math.min(n, MAX_EXPECTED);
  }

  reserve(n) {
    if (n <= this.present.length) return;
    const cap = Math.max(n, 2 * this.present.length, 1024, this.expected);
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

  /**
   * Append n rows of `width` values from `flat` (row k at k·stride); a row is absent where
   * its first value is NaN. Packed rows (stride = width) are copied by one `set`.
   */
  pushFlat(flat, n, width, stride = width) {
    if (!this.width) this.width = width;
    this.reserve(this.length + n);
    const w = this.width;
    const data = this.data;
    const present = this.present;
    const at = this.length;
    if (stride === w) data.set(flat.subarray(0, n * w), at * w);
    for (let k = 0; k < n; k++) {
      const from = k * stride;
      const to = (at + k) * w;
      if (Number.isNaN(flat[from])) {
        if (stride === w) data.fill(0, to, to + w); // as an absent row reads otherwise
        continue;
      }
      if (stride !== w) for (let j = 0; j < w; j++) data[to + j] = flat[from + j];
      present[at + k] = 1;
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

/**
 * One value per sample in one growing Float64Array (capacity doubling), NaN where a
 * sample has none: a batch is appended by one `set` (or a strided copy), never by a push
 * per sample; room for the run's announced samples is made once (`expect`), else the
 * capacity doubles. `view()` is the values so far, a Float64Array view kept until the next
 * append, so that `run.t[k]`, `run.t.length` read as an array's.
 */
export class Column {
  constructor() {
    this.length = 0;
    this.data = new Float64Array(0);
    this.cached = null;
    this.expected = 0;
  }

  /** The values the run will have: the first append makes room for them all (no regrowth). */
  expect(n) {
    this.expected = Math.min(n, MAX_EXPECTED);
  }

  reserve(n) {
    if (n <= this.data.length) return;
    const data = new Float64Array(Math.max(n, 2 * this.data.length, 1024, this.expected));
    data.set(this.data.subarray(0, this.length));
    this.data = data;
  }

  /** Append n values: `src[offset + k·stride]` for k < n (one `set` when stride is 1). */
  append(src, n, stride = 1, offset = 0) {
    this.reserve(this.length + n);
    if (stride === 1) this.data.set(src.subarray(offset, offset + n), this.length);
    else for (let k = 0, to = this.length; k < n; k++) this.data[to + k] = src[offset + k * stride];
    this.length += n;
    this.cached = null;
  }

  /** Append n absent values (NaN). */
  appendAbsent(n) {
    this.reserve(this.length + n);
    this.data.fill(NaN, this.length, this.length + n);
    this.length += n;
    this.cached = null;
  }

  view() {
    return (this.cached ??= this.data.subarray(0, this.length));
  }
}

/** A stored value as shown: null where a sample has none (NaN, or past a column's end). */
export const valueAt = (column, k) => {
  const v = column[k];
  return v === undefined || Number.isNaN(v) ? null : v;
};

export const nextRunNumber = () => runCounter + 1;

export class Run {
  constructor(label, request) {
    this.id = ++runCounter;
    this.label = label;
    this.request = request;
    this.lines = []; // the stream as received: its bytes, in the pieces the worker passed them on (exports.js joins them)
    this.state = "running";
    this.coordinates = [];
    this.units = [];
    this.expected = 0;
    // The samples the request asks for, before the run event says how many come.
    const sampling = request?.sampling ?? {};
    this.planned = sampling.interval_s > 0 && sampling.t_end_s > 0 ? Math.floor(sampling.t_end_s / sampling.interval_s) + 1 : 0;
    this.interval = 0;
    this.tEnd = 0;
    // Per-sample values, columns of Float64Array (NaN: none); read through `t`, `far`, …
    this.cols = { t: new Column(), far: new Column(), near: new Column(), nlFar: new Column(), nlNear: new Column(), nlLift: new Column(), nlX1: new Column() };
    this.exactRows = new Rows();
    this.directRows = new Rows();
    this.nonlinearRows = new Rows(); // q of the nonlinear model (absent after its integration ended)
    this.hasDirect = false;
    this.hasNonlinear = false;
    this.critical = null; // the critical_summary of POST /v1/critical, when asked for
    this.run = this.system = this.modes = this.static = this.summary = this.error = null;
  }

  /** The sample times [s] (a Float64Array view, as every column below). */
  get t() {
    return this.cols.t.view();
  }
  /** Far- and near-track reactions [N] of the linear model, NaN where a sample has none. */
  get far() {
    return this.cols.far.view();
  }
  get near() {
    return this.cols.near.view();
  }
  /** The nonlinear model's reactions [N], far-track lift [m] and x1 [m]: empty without that model, NaN after its integration ended. */
  get nlFar() {
    return this.cols.nlFar.view();
  }
  get nlNear() {
    return this.cols.nlNear.view();
  }
  get nlLift() {
    return this.cols.nlLift.view();
  }
  get nlX1() {
    return this.cols.nlX1.view();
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
        // Room for every sample announced, made as each store is first written (a store
        // never written, as the nonlinear one without that model, takes none).
        for (const store of [...Object.values(this.cols), this.exactRows, this.directRows, this.nonlinearRows]) store.expect(this.expected);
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
    const one = (v) => Float64Array.of(v ?? NaN);
    const c = this.cols;
    c.t.append(one(ev.t), 1);
    this.exactRows.push(ev.exact);
    this.directRows.push(ev.direct ?? null);
    c.far.append(one(ev.far_track_n), 1);
    c.near.append(one(ev.near_track_n), 1);
    const nl = ev.nonlinear;
    this.nonlinearRows.push(nl?.q ?? null);
    if (!this.hasNonlinear && !nl) return; // no nonlinear model: its columns stay empty
    c.nlFar.append(one(nl?.far_track_n), 1);
    c.nlNear.append(one(nl?.near_track_n), 1);
    c.nlLift.append(one(nl?.far_track_lift_m), 1);
    c.nlX1.append(one(nl?.x1_m), 1);
  }

  /**
   * A batch of samples as columns (worker.js): the same as `sample` for each row, by
   * copies of whole columns (`set`), the nonlinear extras by strided copies.
   */
  samples(b) {
    const w = b.width;
    const nw = w + 4;
    const n = b.n;
    const c = this.cols;
    c.t.append(b.t, n);
    c.far.append(b.far, n);
    c.near.append(b.near, n);
    this.exactRows.pushFlat(b.exact, n, w);
    if (b.direct) this.directRows.pushFlat(b.direct, n, w);
    else this.directRows.pushAbsent(n);
    if (b.nl) {
      this.nonlinearRows.pushFlat(b.nl, n, w, nw);
      c.nlX1.append(b.nl, n, nw, w);
      c.nlNear.append(b.nl, n, nw, w + 1);
      c.nlFar.append(b.nl, n, nw, w + 2);
      c.nlLift.append(b.nl, n, nw, w + 3);
    } else {
      // No nonlinear model: its columns stay empty (a missing entry reads as none).
      this.nonlinearRows.pushAbsent(n);
    }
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
      for (let k = values.length; k < this.t.length; k++) {
        const v = valueAt(src, k);
        values.push(v === null ? null : v * KILO);
      }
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
