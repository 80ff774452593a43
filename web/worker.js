// Off the main thread: POST a run request, read its NDJSON stream, parse every line, and
// hand the page the samples in batches of columns (typed arrays, transferred, not copied)
// and every other event as it comes. The page stays responsive on a run of millions of
// samples, and Cancel aborts the fetch here at once.
//
// page -> worker: {type: "start", path, body} | {type: "cancel"}
// worker -> page: {type: "accepted"} | {type: "problem", problem} | {type: "event", line, event}
//   | {type: "samples", n, t, exact, direct, far, near, nl, bytes} | {type: "end"}
//   | {type: "error", message} | {type: "cancelled"}

import { readLines } from "./lib.js";

let controller = null;
const encoder = new TextEncoder();
const BATCH_MS = 50;
// At most this many samples a batch: the page's work per message stays bounded however
// fast the service sends.
const BATCH_MAX = 4096;

/** Column storage for a batch of samples. */
class Batch {
  constructor() {
    this.rows = [];
    this.text = [];
  }
  push(ev, line) {
    this.rows.push(ev);
    this.text.push(line);
  }
  flush() {
    const n = this.rows.length;
    if (!n) return null;
    const rows = this.rows;
    const width = rows[0].exact.length;
    const t = new Float64Array(n);
    const exact = new Float64Array(n * width);
    const hasDirect = rows.some((r) => r.direct);
    const direct = hasDirect ? new Float64Array(n * width).fill(NaN) : null;
    const far = new Float64Array(n).fill(NaN);
    const near = new Float64Array(n).fill(NaN);
    const hasNl = rows.some((r) => r.nonlinear);
    // nonlinear: q (width), then x1, near, far, lift; NaN where absent
    const nlWidth = width + 4;
    const nl = hasNl ? new Float64Array(n * nlWidth).fill(NaN) : null;
    for (let k = 0; k < n; k++) {
      const r = rows[k];
      t[k] = r.t;
      exact.set(r.exact, k * width);
      if (direct && r.direct) direct.set(r.direct, k * width);
      if (r.far_track_n != null) far[k] = r.far_track_n;
      if (r.near_track_n != null) near[k] = r.near_track_n;
      const x = r.nonlinear;
      if (nl && x) {
        nl.set(x.q, k * nlWidth);
        nl[k * nlWidth + width] = x.x1_m;
        nl[k * nlWidth + width + 1] = x.near_track_n;
        nl[k * nlWidth + width + 2] = x.far_track_n;
        nl[k * nlWidth + width + 3] = x.far_track_lift_m;
      }
    }
    // The lines as received, as UTF-8 bytes (transferred: the page never decodes them,
    // the NDJSON download is a Blob of these).
    const bytes = encoder.encode(this.text.join("\n") + "\n");
    const msg = { type: "samples", n, width, t, exact, direct, far, near, nl, bytes };
    this.rows = [];
    this.text = [];
    return msg;
  }
}

function post(msg) {
  if (!msg) return;
  const transfer = ["t", "exact", "direct", "far", "near", "nl", "bytes"].map((k) => msg[k]?.buffer).filter(Boolean);
  self.postMessage(msg, transfer);
}

async function run(path, body) {
  controller = new AbortController();
  try {
    const res = await fetch(path, {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/x-ndjson" },
      body: JSON.stringify(body),
      signal: controller.signal,
    });
    if (!res.ok) {
      const text = await res.text();
      let problem;
      try {
        problem = JSON.parse(text);
      } catch {
        problem = { title: `HTTP ${res.status}`, status: res.status, detail: text.slice(0, 500), errors: [] };
      }
      self.postMessage({ type: "problem", problem });
      return;
    }
    self.postMessage({ type: "accepted" });
    const batch = new Batch();
    let last = performance.now();
    for await (const line of readLines(res.body)) {
      let ev;
      try {
        ev = JSON.parse(line);
      } catch {
        throw new Error(`the service sent a line that is not JSON: ${line.slice(0, 80)}`);
      }
      if (ev.event === "sample") {
        batch.push(ev, line);
        const now = performance.now();
        if (now - last >= BATCH_MS || batch.rows.length >= BATCH_MAX) {
          post(batch.flush());
          last = now;
        }
      } else {
        post(batch.flush());
        self.postMessage({ type: "event", line, event: ev });
      }
    }
    post(batch.flush());
    self.postMessage({ type: "end" });
  } catch (err) {
    if (err.name === "AbortError") self.postMessage({ type: "cancelled" });
    else self.postMessage({ type: "error", message: err.message });
  } finally {
    controller = null;
  }
}

self.onmessage = (e) => {
  const m = e.data;
  if (m.type === "start") run(m.path, m.body);
  else if (m.type === "cancel") controller?.abort();
};
