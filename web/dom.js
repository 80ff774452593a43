// DOM helpers shared by the page's modules, and the hook a test (or a curious engineer
// in the console) reads: window.__excavator.

export const $ = (id) => document.getElementById(id);

/** An element with attributes (`class`, `text`, or any attribute) and children. */
export const el = (tag, attrs = {}, ...children) => {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
};

const SVG_NS = "http://www.w3.org/2000/svg";

/** An SVG element with attributes. */
export const svg = (tag, attrs = {}, ...children) => {
  const e = document.createElementNS(SVG_NS, tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "text") e.textContent = v;
    else e.setAttribute(k, String(v));
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
};

export const hook = {
  ready: false,
  state: "loading",
  stale: false,
  samplesExpected: 0,
  samplesReceived: 0,
  samplesPlotted: 0,
  runs: [],
  problem: null,
  warnings: {},
  timings: {},
};
window.__excavator = hook;

export function announce(text) {
  $("status").textContent = text;
}

/** The alert over the results; `kind` (e.g. "refused") says what may clear it. */
export function showAlert(text, kind = "") {
  $("run-alert").textContent = text;
  $("run-alert").hidden = !text;
  $("run-alert").dataset.kind = text ? kind : "";
}
