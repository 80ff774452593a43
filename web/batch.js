// The samples of a run's NDJSON stream as columns (typed arrays), read without building an
// object per sample. Pure (no DOM, no Worker): worker.js fills a SampleBatch as lines
// arrive, the node tests (tests/e2e/lib.test.mjs) drive one directly.
//
// A sample line as the service writes it (the `SampleEvent` of api/openapi.json) is read by
// `scanSample`, a reader of exactly that shape: its keys in any order, numbers, null for a
// reaction, arrays of numbers, the nested `nonlinear` object. Each number is converted by
// `Number` on its own text, which rounds as JSON.parse does. A line of any other shape (a
// key it does not know, a string, a malformed number) is not guessed at: the caller parses
// it with JSON.parse and hands the object to `pushEvent`, so the columns are the same
// either way, only slower. In headless Chromium on a 2-core machine the parsing worker of
// a 120 001-sample run took 0.59 s of CPU with it, 1.2 s with JSON.parse per line and the
// lines kept as text (tests/e2e/bench-large-run.mjs).

/** The most samples a batch holds: the page's work per message stays bounded. */
export const BATCH_MAX = 4096;

export const SAMPLE_PREFIX = '{"event":"sample",';

/**
 * Column storage for up to BATCH_MAX samples of one width (the coordinates): t, exact
 * (row-major), direct (NaN where absent, null if no sample has it), far, near (NaN where
 * absent) and nl (per row: q, then x1, near, far, lift; NaN where absent, null if no
 * sample has the nonlinear model). `width` is 0 until the first sample.
 */
export class SampleBatch {
  constructor(width = 0) {
    this.width = width;
    this.n = 0;
    this.t = new Float64Array(BATCH_MAX);
    this.far = new Float64Array(BATCH_MAX).fill(NaN);
    this.near = new Float64Array(BATCH_MAX).fill(NaN);
    this.exact = width ? new Float64Array(BATCH_MAX * width) : null;
    this.direct = null;
    this.nl = null;
  }

  get full() {
    return this.n >= BATCH_MAX;
  }

  setWidth(w) {
    this.width = w;
    this.exact = new Float64Array(BATCH_MAX * w);
  }

  directColumn() {
    return (this.direct ??= new Float64Array(BATCH_MAX * this.width).fill(NaN));
  }

  nlColumn() {
    return (this.nl ??= new Float64Array(BATCH_MAX * (this.width + 4)).fill(NaN));
  }

  /** Append a sample event as JSON.parse gives it (the reader's fallback, and the tests' reference). */
  pushEvent(ev) {
    if (!this.width) this.setWidth(ev.exact.length);
    const w = this.width;
    const k = this.n;
    this.t[k] = ev.t;
    this.exact.set(ev.exact, k * w);
    if (ev.direct) this.directColumn().set(ev.direct, k * w);
    this.far[k] = ev.far_track_n ?? NaN;
    this.near[k] = ev.near_track_n ?? NaN;
    const x = ev.nonlinear;
    const nw = w + 4;
    if (x) {
      const nl = this.nlColumn();
      nl.set(x.q, k * nw);
      nl[k * nw + w] = x.x1_m;
      nl[k * nw + w + 1] = x.near_track_n;
      nl[k * nw + w + 2] = x.far_track_n;
      nl[k * nw + w + 3] = x.far_track_lift_m;
    }
    this.n++;
  }

  /**
   * Append the sample line `text[start, end)` (from its `{`) if it has the shape of one;
   * false, with nothing appended, otherwise (then parse it and call `pushEvent`).
   */
  pushLine(text, start, end) {
    if (!text.startsWith(SAMPLE_PREFIX, start)) return false; // (and before the first sample, width 0 reads no exact)
    // What a scan writes before it gives up is overwritten by the fallback's pushEvent of
    // the same line.
    const ok = scanSample(text, start + SAMPLE_PREFIX.length, end, this, this.n);
    if (ok) this.n++;
    return ok;
  }

  /**
   * The batch's samples as a message (trimmed copies: their buffers can be transferred),
   * and the batch emptied for the next ones.
   */
  take() {
    const n = this.n;
    const w = this.width;
    const cut = (a, per) => (a ? a.slice(0, n * per) : null);
    const msg = { n, width: w, t: cut(this.t, 1), exact: cut(this.exact, w), direct: cut(this.direct, w), far: cut(this.far, 1), near: cut(this.near, 1), nl: cut(this.nl, w + 4) };
    this.clear();
    return msg;
  }

  /** Empty the batch: every optional value absent (NaN) again, the storage kept. */
  clear() {
    this.far.fill(NaN, 0, this.n);
    this.near.fill(NaN, 0, this.n);
    this.direct = null; // a batch has the column only if one of its samples has it
    this.nl = null;
    this.n = 0;
  }
}

// ------------------------------------------------------------------ the reader

let at = 0; // the scan's position in the text (one scan runs at a time: workers are single-threaded)

const QUOTE = 34;
const COLON = 58;
const COMMA = 44;
const CLOSE_OBJECT = 125;
const OPEN_ARRAY = 91;
const CLOSE_ARRAY = 93;
const OPEN_OBJECT = 123;

/** A JSON number (or null, as NaN) at `at`; undefined when there is none. */
function number(s) {
  const from = at;
  let i = from;
  let c = s.charCodeAt(i);
  if (c === 110 /* n */) {
    if (!s.startsWith("null", i)) return undefined;
    at = i + 4;
    return NaN;
  }
  // JSON numbers: digits, sign, point, exponent; the text is checked by Number below.
  while ((c >= 48 && c <= 57) || c === 45 || c === 46 || c === 101 || c === 69 || c === 43) c = s.charCodeAt(++i);
  if (i === from) return undefined;
  at = i;
  const v = Number(s.slice(from, i));
  return v === v ? v : undefined; // a malformed number: not this reader's to guess
}

/** `[` exactly `width` numbers `]` at `at` into dst[offset…]; false otherwise (null not allowed). */
function numbers(s, width, dst, offset) {
  if (s.charCodeAt(at) !== OPEN_ARRAY) return false;
  at++;
  for (let j = 0; j < width; j++) {
    if (j && s.charCodeAt(at++) !== COMMA) return false;
    const v = number(s);
    if (v === undefined || v !== v) return false;
    if (dst) dst[offset + j] = v;
  }
  return s.charCodeAt(at++) === CLOSE_ARRAY;
}

/** An array of numbers of any length at `at`, skipped (not needed in the columns). */
function skipNumbers(s) {
  if (s.charCodeAt(at) !== OPEN_ARRAY) return false;
  at++;
  if (s.charCodeAt(at) === CLOSE_ARRAY) return ++at > 0;
  for (;;) {
    if (number(s) === undefined) return false;
    const c = s.charCodeAt(at++);
    if (c === CLOSE_ARRAY) return true;
    if (c !== COMMA) return false;
  }
}

/** `"key":` at `at` (any key): the key's start, with `at` after the colon; -1 otherwise. */
function key(s) {
  if (s.charCodeAt(at) !== QUOTE) return -1;
  const from = at + 1;
  const close = s.indexOf('"', from);
  if (close < 0 || s.charCodeAt(close + 1) !== COLON) return -1;
  at = close + 2;
  return from;
}

/** Whether the key starting at `from` (its closing quote at at − 2) is `name`. */
const is = (s, from, name) => at - 2 - from === name.length && s.startsWith(name, from);

/** The members of a sample after its `"event":"sample",`, up to its closing `}` at end − 1. */
function scanSample(s, start, end, b, k) {
  const w = b.width;
  at = start;
  let seen = 0; // t 1, exact 2
  for (;;) {
    const from = key(s);
    if (from < 0) return false;
    if (is(s, from, "t")) {
      const v = number(s);
      if (v === undefined || v !== v) return false;
      b.t[k] = v;
      seen |= 1;
    } else if (is(s, from, "exact")) {
      if (!numbers(s, w, b.exact, k * w)) return false;
      seen |= 2;
    } else if (is(s, from, "direct")) {
      if (!numbers(s, w, b.directColumn(), k * w)) return false;
    } else if (is(s, from, "far_track_n")) {
      const v = number(s);
      if (v === undefined) return false;
      b.far[k] = v;
    } else if (is(s, from, "near_track_n")) {
      const v = number(s);
      if (v === undefined) return false;
      b.near[k] = v;
    } else if (is(s, from, "nonlinear")) {
      if (!scanNonlinear(s, b, k)) return false;
    } else return false;
    const c = s.charCodeAt(at++);
    if (c === COMMA) continue;
    if (c !== CLOSE_OBJECT) return false;
    break;
  }
  // Rows of the optional columns the line does not have stay NaN (see `clear`).
  return at === end && seen === 3;
}

/** The nested nonlinear object at `at` into the row's nl columns (a value it lacks stays NaN, as in pushEvent). */
function scanNonlinear(s, b, k) {
  if (s.charCodeAt(at++) !== OPEN_OBJECT) return false;
  const w = b.width;
  const nl = b.nlColumn();
  const row = k * (w + 4);
  for (;;) {
    const from = key(s);
    if (from < 0) return false;
    if (is(s, from, "q")) {
      if (!numbers(s, w, nl, row)) return false;
    } else if (is(s, from, "chamber_pressures_pa")) {
      if (!skipNumbers(s)) return false;
    } else {
      const slot = is(s, from, "x1_m") ? 0 : is(s, from, "near_track_n") ? 1 : is(s, from, "far_track_n") ? 2 : is(s, from, "far_track_lift_m") ? 3 : -1;
      if (slot < 0) return false;
      const v = number(s);
      if (v === undefined || v !== v) return false;
      nl[row + w + slot] = v;
    }
    const c = s.charCodeAt(at++);
    if (c === COMMA) continue;
    return c === CLOSE_OBJECT;
  }
}

// ------------------------------------------------------------------ the stream

/**
 * An NDJSON stream read chunk by chunk (Uint8Array, split anywhere, even inside a
 * character) into messages for `emit`, in the stream's order:
 *   {type: "samples", n, width, t, exact, direct, far, near, nl, bytes}   (a SampleBatch's take)
 *   {type: "event", line, event, bytes}                                    (every other line)
 * A batch is emitted when it is full, when `batchMs` have passed since the last one (the
 * `now` given to `push`), and before every other event. `bytes` are the stream's bytes as
 * received since the previous message (null if none): concatenated in order, the messages'
 * bytes, then those `end` returns, are the stream exactly, for the NDJSON download, without
 * decoding or encoding.
 * A line that is not JSON throws.
 */
export class StreamReader {
  constructor(emit, batchMs = 50) {
    this.emit = emit;
    this.batchMs = batchMs;
    this.batch = new SampleBatch();
    this.decoder = new TextDecoder();
    this.rest = "";
    this.raw = [];
    this.last = -Infinity;
    this.now = 0; // the time given to the last push
    this.scanned = 0; // sample lines read by the reader
    this.parsed = 0; // lines parsed by JSON.parse (events, and samples of another shape)
  }

  push(chunk, now = 0) {
    this.raw.push(chunk);
    if (this.last === -Infinity) this.last = now;
    this.now = now;
    this.lines(this.rest + this.decoder.decode(chunk, { stream: true }));
  }

  /** The end of the stream: its last line and batch emitted; the bytes no message carried (or null). */
  end() {
    const tail = this.rest + this.decoder.decode();
    this.rest = "";
    if (tail) this.line(tail, 0, tail.length);
    this.flush();
    return this.bytes();
  }

  lines(text) {
    let pos = 0;
    for (let nl = text.indexOf("\n"); nl >= 0; nl = text.indexOf("\n", pos)) {
      this.line(text, pos, nl);
      pos = nl + 1;
    }
    this.rest = pos ? text.slice(pos) : text;
  }

  line(text, from, to) {
    if (to > from && text.charCodeAt(to - 1) === 13) to--; // \r\n
    const b = this.batch;
    if (b.pushLine(text, from, to)) this.scanned++;
    else {
      const line = text.slice(from, to);
      if (line.trim() === "") return;
      this.parsed++;
      let ev;
      try {
        ev = JSON.parse(line);
      } catch {
        throw new Error(`the service sent a line that is not JSON: ${line.slice(0, 80)}`);
      }
      if (ev?.event !== "sample") {
        this.flush();
        this.emit({ type: "event", line, event: ev, bytes: this.bytes() });
        return;
      }
      b.pushEvent(ev);
    }
    if (b.full || this.now - this.last >= this.batchMs) this.flush();
  }

  flush() {
    this.last = this.now;
    if (!this.batch.n) return;
    this.emit({ type: "samples", ...this.batch.take(), bytes: this.bytes() });
  }

  /** The bytes received since the last message, as one array (null if none). */
  bytes() {
    const parts = this.raw;
    if (!parts.length) return null;
    this.raw = [];
    if (parts.length === 1) {
      const p = parts[0];
      return p.byteOffset === 0 && p.byteLength === p.buffer.byteLength ? p : p.slice(); // its own buffer: transferable
    }
    const out = new Uint8Array(parts.reduce((n, p) => n + p.length, 0));
    let at = 0;
    for (const p of parts) {
      out.set(p, at);
      at += p.length;
    }
    return out;
  }
}
