// The pixel decimation of the time plots, and the worker's side of its protocol. Pure (no
// DOM, no Worker): decimation-worker.js runs a Decimator off the main thread, the node
// tests (tests/e2e/lib.test.mjs) drive one directly.
//
// The page forwards every batch of samples it gets from worker.js (the same columns,
// transferred again once the page has copied them into its Run) and, for a plot that
// draws a large run, asks for the plot's decimation; the worker keeps every run's columns
// and one Decimation per plot, brought up to date from the samples added since the plot's
// last request only, and answers with the buckets to draw. Messages are handled in order,
// so an answer covers exactly the samples the page had forwarded when it asked.
//
// page -> worker:
//   {type: "samples", run, n, width, t, exact, direct, far, near, nl}   (worker.js's batch)
//   {type: "retain", runs: [id, ...]}          forget every other run
//   {type: "decimate", plot, seq, buckets, x0, x1, lines: [{run, column, index, scale}]}
// worker -> page:
//   {type: "decimated", plot, seq, buckets, x0, x1, x, columns: [Float64Array], samples, read}
//   x: 2 × buckets times; columns: one per line asked for, 2 × buckets values, NaN where
//   the line has no sample in a bucket; samples: per line, the samples its run had;
//   read: the samples this answer read (those added since the last one, or all of them
//   after a zoom or a resize).

/**
 * Pixel decimation of lines over [x0, x1] in `buckets` buckets of equal time. Bucket b is
 * drawn at two times, b + ¼ and b + ¾ of a bucket, every line taking its bucket's extremes
 * there (in the order they came; NaN where it has no sample in the bucket), so no peak is
 * lost and a line is 2 × buckets points however long the run. Brought up to date
 * incrementally: a line reads only the samples added since its last call, and writes only
 * the buckets they fall in. Runs on other time grids fall in the same buckets, so they
 * share the x column.
 */
export class Decimation {
  constructor(buckets, x0, x1) {
    this.buckets = Math.max(1, Math.floor(buckets));
    this.x0 = x0;
    this.x1 = x1;
    const w = (x1 - x0) / this.buckets;
    this.x = new Float64Array(2 * this.buckets);
    for (let b = 0; b < this.buckets; b++) {
      this.x[2 * b] = x0 + (b + 0.25) * w;
      this.x[2 * b + 1] = x0 + (b + 0.75) * w;
    }
    this.lines = new Map();
    this.used = new Set();
    this.read = 0; // samples read since `begin` (all lines)
  }

  /** Whether this decimation is the one for `buckets` over [x0, x1]. */
  fits(buckets, x0, x1) {
    return this.buckets === Math.max(1, Math.floor(buckets)) && this.x0 === x0 && this.x1 === x1;
  }

  /**
   * The drawn column of one line, `key` naming it between calls: its first `n` samples,
   * sample k at time t[k] with the value values[offset + k·stride] × scale (absent where
   * null or NaN). A line only grows: a later call reads from where the last one stopped.
   */
  column(key, t, values, { offset = 0, stride = 1, scale = 1, n = Math.min(t.length, Math.floor((values.length - offset + stride - 1) / stride)) } = {}) {
    this.used.add(key);
    const B = this.buckets;
    let s = this.lines.get(key);
    if (!s || s.done > n) {
      s = {
        done: 0,
        lo: new Float64Array(B).fill(Infinity),
        hi: new Float64Array(B).fill(-Infinity),
        loAt: new Float64Array(B),
        hiAt: new Float64Array(B),
        out: new Float64Array(2 * B).fill(NaN),
      };
      this.lines.set(key, s);
    }
    const { lo, hi, loAt, hiAt, out } = s;
    const x0 = this.x0;
    const x1 = this.x1;
    const per = B / (x1 - x0);
    let first = B;
    let last = -1;
    for (let k = s.done; k < n; k++) {
      const v = values[offset + k * stride];
      if (v === null || v === undefined || v !== v) continue;
      const tk = t[k];
      if (tk < x0 || tk > x1) continue;
      const y = v * scale;
      let b = Math.floor((tk - x0) * per);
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
    this.read += Math.max(0, n - s.done);
    s.done = n;
    for (let b = first; b <= last; b++) {
      if (lo[b] > hi[b]) continue; // no sample in this bucket
      const lowFirst = loAt[b] <= hiAt[b];
      out[2 * b] = lowFirst ? lo[b] : hi[b];
      out[2 * b + 1] = lowFirst ? hi[b] : lo[b];
    }
    return out;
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

/** A growing Float64Array of rows of `width` values (NaN where absent). */
class Column {
  constructor(width) {
    this.width = width;
    this.data = new Float64Array(0);
  }
  /** Make room for `n` rows, keeping the first `len`. */
  reserve(n, len) {
    if (n * this.width <= this.data.length) return;
    const data = new Float64Array(Math.max(n, 2 * (this.data.length / this.width || 0), 1024) * this.width).fill(NaN);
    data.set(this.data.subarray(0, len * this.width));
    this.data = data;
  }
}

/**
 * The samples of one run as worker.js batches them, in columns: t, exact and direct (rows
 * of the coordinates' width), the linear model's far and near reactions, the nonlinear
 * model's rows (q, then x1, near, far, lift). A row a batch does not have stays NaN.
 */
export class Columns {
  constructor() {
    this.n = 0;
    this.width = 0;
    this.cols = null;
  }

  append(b) {
    const n = b.n;
    if (!this.cols) {
      this.width = b.width;
      const w = b.width;
      this.cols = { t: new Column(1), exact: new Column(w), direct: new Column(w), far: new Column(1), near: new Column(1), nl: new Column(w + 4) };
    }
    for (const [name, col] of Object.entries(this.cols)) {
      col.reserve(this.n + n, this.n);
      const src = b[name];
      if (src) col.data.set(src.subarray(0, n * col.width), this.n * col.width);
    }
    this.n += n;
  }

  get t() {
    return this.cols?.t.data ?? new Float64Array(0);
  }

  /**
   * Where a line's values are: `column` one of exact, direct, nonlinear (with `index` a
   * coordinate), far, near, nl-x1, nl-near, nl-far, nl-lift. Null for an unknown one.
   */
  source(column, index = 0) {
    if (!this.cols) return null;
    const w = this.width;
    const nl = { nonlinear: index, "nl-x1": w, "nl-near": w + 1, "nl-far": w + 2, "nl-lift": w + 3 }[column];
    if (nl !== undefined) return index >= 0 && (column !== "nonlinear" || index < w) ? { col: this.cols.nl, offset: nl } : null;
    const col = { exact: this.cols.exact, direct: this.cols.direct, far: this.cols.far, near: this.cols.near }[column];
    if (!col || index < 0 || index >= col.width) return null;
    return { col, offset: index };
  }
}

/** The worker's state: every run's columns and every plot's decimation; `handle` a message. */
export class Decimator {
  constructor() {
    this.runs = new Map();
    this.plots = new Map();
  }

  /** Handle one message of the page; the answer to post, or null. */
  handle(m) {
    if (m.type === "samples") {
      let c = this.runs.get(m.run);
      if (!c) this.runs.set(m.run, (c = new Columns()));
      c.append(m);
      return null;
    }
    if (m.type === "retain") {
      const keep = new Set(m.runs);
      for (const id of this.runs.keys()) if (!keep.has(id)) this.runs.delete(id);
      return null;
    }
    if (m.type !== "decimate") return null;
    let dec = this.plots.get(m.plot);
    if (!dec?.fits(m.buckets, m.x0, m.x1)) this.plots.set(m.plot, (dec = new Decimation(m.buckets, m.x0, m.x1)));
    dec.begin();
    const samples = [];
    const columns = m.lines.map((l) => {
      const run = this.runs.get(l.run);
      const src = run?.source(l.column, l.index ?? 0);
      samples.push(run?.n ?? 0);
      if (!src) return new Float64Array(dec.x.length).fill(NaN);
      const key = `${l.run}:${l.column}:${l.index ?? 0}:${l.scale ?? 1}`;
      const out = dec.column(key, run.t, src.col.data, { offset: src.offset, stride: src.col.width, scale: l.scale ?? 1, n: run.n });
      return out.slice();
    });
    dec.end();
    return { type: "decimated", plot: m.plot, seq: m.seq, buckets: dec.buckets, x0: dec.x0, x1: dec.x1, x: dec.x.slice(), columns, samples, read: dec.read };
  }
}

/** The buffers of a message to transfer rather than copy (a batch of samples, an answer). */
export function transferables(m) {
  const arrays = m.type === "decimated" ? [m.x, ...m.columns] : ["t", "exact", "direct", "far", "near", "nl"].map((k) => m[k]);
  return arrays.filter((a) => a?.buffer).map((a) => a.buffer);
}

/** A decimated column as uPlot draws it: an array, null where NaN (no sample). */
export function drawable(column) {
  const out = new Array(column.length);
  for (let i = 0; i < column.length; i++) out[i] = column[i] === column[i] ? column[i] : null;
  return out;
}
