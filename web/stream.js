// POST a request and read the NDJSON answer line by line.

import { readLines } from "./lib.js";
import { problemOf } from "./problems.js";

/**
 * POST `body` to `path` and call `on.line(text, event)` for every line; `on.accepted()`
 * once the answer is 200. A refusal throws an Error carrying `problem`.
 */
export async function streamNdjson(path, body, signal, on) {
  const res = await fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "application/x-ndjson" },
    body: JSON.stringify(body),
    signal,
  });
  if (!res.ok) {
    const problem = await problemOf(res);
    throw Object.assign(new Error(problem.title ?? `HTTP ${res.status}`), { problem });
  }
  on.accepted?.();
  for await (const line of readLines(res.body)) {
    let ev;
    try {
      ev = JSON.parse(line);
    } catch {
      throw new Error(`the service sent a line that is not JSON: ${line.slice(0, 80)}`);
    }
    on.line(line, ev);
  }
}

/**
 * Stream a run in the Web Worker (worker.js): the worker fetches and parses, the page
 * gets `on.event(line, ev)` for each non-sample event, `on.samples(batch)` for
 * columns of samples and `on.bytes(bytes)` for the stream's bytes, in order. Cancel (the
 * signal) aborts the worker's fetch and rejects at once.
 */
export function streamRunInWorker(path, body, signal, on) {
  return new Promise((resolve, reject) => {
    const worker = new Worker("/assets/worker.js", { type: "module" });
    const done = (f) => {
      worker.terminate();
      signal.removeEventListener("abort", onAbort);
      f();
    };
    const onAbort = () => {
      worker.postMessage({ type: "cancel" });
      done(() => reject(new DOMException("The run was cancelled.", "AbortError")));
    };
    if (signal.aborted) return onAbort();
    signal.addEventListener("abort", onAbort);
    worker.onmessage = (e) => {
      const m = e.data;
      try {
        if (m.bytes) on.bytes?.(m.bytes);
        if (m.type === "accepted") on.accepted?.();
        else if (m.type === "event") on.event(m.line, m.event);
        else if (m.type === "samples") on.samples(m);
        else if (m.type === "end") done(resolve);
        else if (m.type === "problem")
          done(() => reject(Object.assign(new Error(m.problem.title ?? "refused"), { problem: m.problem })));
        else if (m.type === "error") done(() => reject(new Error(m.message)));
        else if (m.type === "cancelled") done(() => reject(new DOMException("The run was cancelled.", "AbortError")));
      } catch (err) {
        worker.postMessage({ type: "cancel" });
        done(() => reject(err));
      }
    };
    worker.onerror = (e) => done(() => reject(new Error(`the parsing worker failed: ${e.message}`)));
    worker.postMessage({ type: "start", path, body });
  });
}
