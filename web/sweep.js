// A sweep in the page: one field of the form's request over a range (POST /v1/sweeps),
// its indicators plotted against the field as the cases arrive (they finish in any
// order; each carries its index and value). Besides the form's fields, the payload's mass:
// a point mass in the bucket (docs/request.md, Payload), at the request's own payload
// point or, where the machine carries none, at the bucket's mass centre.

/* global uPlot */

import { FIELDS, OIL } from "./fields.js";
import { getAt, setAt, fmt, payloadPoint, payloadValues, payloadMass, spaced } from "./lib.js";
import { $, el, hook } from "./dom.js";
import { streamNdjson } from "./stream.js";

/** What can be swept: a form field (its pointer, unit and scale). */
export const SWEEPABLE = [
  ["oil-temperature", 60, 100, 9],
  ["ground-modulus", 100, 1000, 10],
  ["pose-theta3", 20, 50, 7],
  ["pose-theta4", -20, 20, 9],
  ["initial-theta3-rate", -0.5, -3, 6],
].map(([id, from, to, steps]) => ({ field: FIELDS.find((f) => f.id === id), from, to, steps }));

/**
 * The payload's mass, swept as the whole `/model/payload` (a point mass of `mass_kg` at
 * `at_m` in the bucket's frame from O5; none at 0 kg, since a point mass is positive).
 */
export const PAYLOAD = {
  field: { id: "payload-mass", label: "Payload mass", unit: "kg", pointer: "/model/payload", scale: 1 },
  from: 0,
  to: 1000,
  steps: 5,
};
SWEEPABLE.push(PAYLOAD);

/** Indicators a case gives: [key, label with unit, value from the case]. */
export const INDICATORS = [
  ["damping", "damping time θ3 [s]", (c) => c.summary.coordinates?.theta3?.damping_time_s],
  ["period", "period θ3 [s]", (c) => c.summary.coordinates?.theta3?.period_s],
  ["margin", "dynamic margin R_min / R_static [–]", (c) => c.summary.stability?.margin],
  ["far-min", "far-track minimum [kN]", (c) => (c.summary.stability ? c.summary.stability.far_track_min_n / 1000 : null)],
  ["far-static", "far-track reaction at rest [kN]", (c) => (c.summary.stability?.far_track_static_n != null ? c.summary.stability.far_track_static_n / 1000 : null)],
  [
    "critical-rate",
    "boom rate to lift-off, linear [rad/s]",
    (c, base) => {
      const s = c.summary.stability?.lift_off_scale;
      const rate = c.values["/initial/velocity/theta3"] ?? getAt(base, "/initial/velocity/theta3");
      return s == null || typeof rate !== "number" ? null : s * rate;
    },
  ],
];

export class Sweep {
  constructor({ request, current, busy }) {
    this.request = request; // the form's request, brought up to date from the editor
    this.current = current; // the request as last parsed (no side effect)
    this.xOf = () => 0;
    this.busy = busy;
    this.cases = [];
    this.chart = null;
    const what = $("sweep-field");
    what.replaceChildren(
      ...SWEEPABLE.map((s) => el("option", { value: s.field.id, text: `${s.field.label} [${s.field.unit}]` })),
    );
    what.addEventListener("change", () => this.defaults());
    $("sweep-indicator").replaceChildren(...INDICATORS.map(([k, label]) => el("option", { value: k, text: label })));
    $("sweep-indicator").addEventListener("change", () => this.plot());
    $("sweep-form").addEventListener("submit", (e) => {
      e.preventDefault();
      this.start();
    });
    $("sweep-cancel").addEventListener("click", () => this.abort?.abort());
    this.defaults();
    new ResizeObserver(() => this.chart?.setSize(this.size())).observe($("sweep-plot"));
  }

  spec() {
    return SWEEPABLE.find((s) => s.field.id === $("sweep-field").value);
  }

  defaults() {
    const s = this.spec();
    $("sweep-from").value = String(s.from);
    $("sweep-to").value = String(s.to);
    $("sweep-steps").value = String(s.steps);
    $("sweep-unit-from").textContent = `[${s.field.unit}]`;
    $("sweep-unit-to").textContent = `[${s.field.unit}]`;
    this.note();
  }

  /** Under the form: where a swept payload sits (the form's machine may change). */
  note() {
    const note = $("sweep-note");
    if (this.spec() !== PAYLOAD) {
      note.hidden = true;
      return;
    }
    const { at, from } = payloadPoint(this.current());
    note.textContent = `The payload is a point mass in the bucket at (x ${fmt(at[0], 3)} m, z ${fmt(at[1], 3)} m) in the bucket's frame from O5, ${from}; 0 kg is no payload.`;
    note.hidden = false;
  }

  size() {
    const width = Math.max(240, Math.floor($("sweep-plot").clientWidth));
    return { width, height: Math.round(Math.max(180, Math.min(280, width * 0.4))) };
  }

  async start() {
    const base = this.request();
    const status = $("sweep-status");
    if (!base || this.busy() || this.abort) return;
    const s = this.spec();
    const num = (id) => Number($(id).value.trim().replace(/\u2212/g, "-").replace(",", "."));
    const [from, to, steps] = [num("sweep-from"), num("sweep-to"), Math.round(num("sweep-steps"))];
    if (![from, to, steps].every(Number.isFinite) || steps < 2) {
      status.textContent = "Give a number for from and to, and at least 2 steps.";
      return;
    }
    const scale = s.field.scale ?? 1;
    const request = structuredClone(base);
    if (s.field.pointer === "/model/oil/temperature_c") {
      // Sweeping the temperature needs the oil given by temperature.
      const oil = getAt(request, OIL.pointer) ?? {};
      setAt(request, OIL.pointer, OIL.convert(oil, "temperature", { ...oil, temperature_c: from }));
    }
    let vary = { from: from / scale, to: to / scale, steps };
    if (s === PAYLOAD) {
      if (from < 0 || to < 0) {
        status.textContent = "A payload mass is 0 kg (none) or more.";
        return;
      }
      this.note();
      vary = payloadValues(spaced(from, to, steps), payloadPoint(request).at);
    }
    const body = { base: request, vary: { [s.field.pointer]: vary } };
    this.cases = [];
    this.base = request;
    this.pointer = s.field.pointer;
    this.scale = scale;
    this.xOf = s === PAYLOAD ? (c) => payloadMass(c.values[this.pointer]) : (c) => Number(c.values[this.pointer]) * scale;
    this.unit = s.field.unit;
    this.label = s.field.label;
    this.total = steps;
    this.abort = new AbortController();
    $("sweep-run").disabled = true;
    $("sweep-cancel").disabled = false;
    hook.sweep = { state: "running", cases: 0, total: steps };
    status.textContent = `0 / ${steps} cases`;
    this.plot();
    const t0 = performance.now();
    try {
      await streamNdjson("/v1/sweeps", body, this.abort.signal, {
        line: (line, ev) => {
          if (ev.event === "case") {
            this.cases.push(ev);
            status.textContent = `${this.cases.length} / ${steps} cases`;
            hook.sweep = { state: "running", cases: this.cases.length, total: steps };
            this.plot();
          } else if (ev.event === "error") {
            status.textContent = `Case ${ev.index + 1} failed: ${ev.detail}`;
          }
        },
      });
      hook.sweep = { state: "done", cases: this.cases.length, total: steps, seconds: (performance.now() - t0) / 1000 };
      status.textContent = `${this.cases.length} / ${steps} cases in ${fmt((performance.now() - t0) / 1000, 3)} s.`;
    } catch (err) {
      hook.sweep = { state: err.problem ? "refused" : "failed", cases: this.cases.length, total: steps };
      status.textContent = err.problem
        ? `Refused: ${err.problem.title ?? ""} — ${(err.problem.errors ?? []).map((e) => `${e.pointer}: ${e.detail}`).join("; ")}`
        : err.name === "AbortError"
          ? "Cancelled."
          : `Failed: ${err.message}`;
    } finally {
      this.abort = null;
      $("sweep-run").disabled = false;
      $("sweep-cancel").disabled = true;
    }
  }

  plot() {
    const [key, label, value] = INDICATORS.find(([k]) => k === $("sweep-indicator").value) ?? INDICATORS[0];
    const rows = this.cases
      .map((c) => [this.xOf(c), value(c, this.base)])
      .sort((a, b) => a[0] - b[0]);
    const data = [rows.map((r) => r[0]), rows.map((r) => (r[1] == null ? null : r[1]))];
    hook.sweepPoints = rows;
    const sig = `${key}|${this.pointer}`;
    if (!this.chart || this.sig !== sig) {
      this.chart?.destroy();
      this.sig = sig;
      this.chart = new uPlot(
        {
          ...this.size(),
          title: `${label} against ${this.label ?? "the field"}`,
          scales: { x: { time: false } },
          axes: [
            { label: `${this.label ?? ""} [${this.unit ?? ""}]`, grid: { stroke: "#e3e6ea" } },
            { label, grid: { stroke: "#e3e6ea" }, size: 64 },
          ],
          series: [
            { label: `${this.label ?? "value"} [${this.unit ?? ""}]` },
            { label, stroke: "#1f5fbf", width: 2, points: { show: true, size: 7, fill: "#1f5fbf" }, spanGaps: false },
          ],
        },
        data,
        $("sweep-plot"),
      );
    } else this.chart.setData(data);
    $("sweep-plot").dataset.points = String(rows.length);
    // The table of cases: value and every indicator.
    $("sweep-table").replaceChildren(
      el(
        "div",
        { class: "scroll", tabindex: "0", role: "region", "aria-label": "Sweep cases" },
        el(
          "table",
          {},
          el("caption", { text: `${rows.length} of ${this.total ?? 0} cases` }),
          el("thead", {}, el("tr", {}, el("th", { scope: "col", text: `${this.label ?? ""} [${this.unit ?? ""}]` }), ...INDICATORS.map(([, l]) => el("th", { scope: "col", text: l })))),
          el(
            "tbody",
            {},
            ...this.cases
              .slice()
              .sort((a, b) => this.xOf(a) - this.xOf(b))
              .map((c) =>
                el(
                  "tr",
                  {},
                  el("th", { scope: "row", text: fmt(this.xOf(c), 5) }),
                  ...INDICATORS.map(([, , v]) => el("td", { text: fmt(v(c, this.base), 4) })),
                ),
              ),
          ),
        ),
      ),
    );
  }
}
