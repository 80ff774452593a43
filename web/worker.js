// Off the main thread: POST a run request, read its NDJSON stream (batch.js: the samples
// straight into columns, every other event parsed as it comes) and hand the page the
// samples in batches of columns (typed arrays, transferred, not copied) and every other
// event. Every message carries the stream's bytes received since the one before, for the
// NDJSON download. The page stays responsive on a run of millions of samples, and Cancel
// aborts the fetch here at once.
//
// page -> worker: {type: "start", path, body} | {type: "cancel"}
// worker -> page: {type: "accepted"} | {type: "problem", problem} | {type: "event", line, event, bytes}
//   | {type: "samples", n, width, t, exact, direct, far, near, nl, bytes} | {type: "end", bytes}
//   | {type: "error", message} | {type: "cancelled"}

import { StreamReader } from "./batch.js";

let controller = null;
const BATCH_MS = 50;

function post(msg) {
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
    const stream = new StreamReader(post, BATCH_MS);
    const reader = res.body.getReader();
    try {
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        stream.push(value, performance.now());
      }
    } finally {
      reader.releaseLock();
    }
    post({ type: "end", bytes: stream.end() });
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
