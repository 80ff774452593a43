// The tables under the plots: stability and cross-check (one column per run shown, and a
// Δ column when two are), the complex modes, the indicators per coordinate; and the
// nonlinear model's verdict in words.

import { fmt, displayUnit } from "./lib.js";
import { $, el } from "./dom.js";
import { RUN_COLOURS } from "./plots.js";

const th = (text, attrs = {}) => el("th", { scope: "col", ...attrs, text });
const td = (text, attrs = {}) => el("td", { ...attrs, text });

/** A column header for a run, with the colour its exact lines have in the plots. */
function runHeader(run, k) {
  return el(
    "th",
    { scope: "col" },
    el("span", { class: "swatch", "aria-hidden": "true", "data-colour": String(k % RUN_COLOURS.length) }),
    run.label || "this run",
  );
}

/** A horizontally scrollable table region a keyboard can reach (and scroll). */
function region(label, ...tables) {
  return el("div", { class: "scroll", tabindex: "0", role: "region", "aria-label": label }, ...tables);
}

function table(caption, head, rows, attrs = {}) {
  return el(
    "table",
    attrs,
    el("caption", { text: caption }),
    el("thead", {}, el("tr", {}, ...head.map((h) => th(h)))),
    el("tbody", {}, ...rows.map((cells) => el("tr", {}, ...cells))),
  );
}

/** A real root of the state matrix (an overdamped pair's member): no frequency. */
export const isRealRoot = (m) => Math.abs(m.im) <= 1e-12 * Math.max(1, Math.abs(m.re));

const duration = (intervals, end) =>
  intervals.reduce((a, i) => a + ((i.end_s ?? end) - i.start_s), 0);

/**
 * The nonlinear model's findings in words: how far and how long the far track lifts,
 * whether the machine tips, and the critical boom rate when it is known.
 */
export function verdictWords(run) {
  const n = run.summary?.nonlinear;
  if (!n) return null;
  const end = n.integration_ended_s ?? run.tEnd;
  const parts = [];
  if (!n.lift_off) parts.push("the far track stays on the ground");
  else {
    const d = duration(n.lift_off_intervals ?? [], end);
    const open = (n.lift_off_intervals ?? []).some((i) => i.end_s == null);
    parts.push(
      `the far track lifts ${fmt(n.max_lift_m * 1000, 3)} mm ${open ? `from t = ${fmt(n.lift_off_intervals[0].start_s, 3)} s and does not come down again` : `for ${fmt(d, 3)} s in all`}${n.lift_off_intervals.length > 1 ? ` (${n.lift_off_intervals.length} times)` : ""}`,
    );
  }
  parts.push(n.tipped ? `the machine tips at t = ${fmt(n.tipping_time_s, 3)} s` : "the machine does not tip");
  const c = run.critical;
  const rate = (v) => `${fmt(v, 3)} rad/s`;
  if (c) {
    const coordinate = c.coordinate ?? "theta3";
    const what = coordinate === "theta3" ? "a boom rate" : `a rate of ${coordinate}`;
    if (c.tipping_rate != null) parts.push(`it would tip at ${what} of ${rate(c.tipping_rate)}`);
    else parts.push(`it would not tip up to ${fmt(c.max_scale)} × this disturbance`);
    if (c.lift_off_rate != null) parts.push(`its far track lifts from ${rate(c.lift_off_rate)}`);
  }
  const s = parts.join("; ");
  return s.charAt(0).toUpperCase() + s.slice(1) + ".";
}

export function drawTables(runs) {
  const kn = (n) => (n == null ? "—" : fmt(n / 1000, 4));
  // [label, text, class, number (for Δ)]
  const rowsSpec = [
    ["Far-track reaction at rest [kN]", (r) => kn(r.summary?.stability?.far_track_static_n ?? r.farStatic()), null, (r) => (r.summary?.stability?.far_track_static_n ?? r.farStatic()) / 1000],
    ["Far-track minimum [kN]", (r) => kn(r.summary?.stability?.far_track_min_n), null, (r) => r.summary?.stability?.far_track_min_n / 1000],
    ["… at time [s]", (r) => fmt(r.summary?.stability?.far_track_min_time_s), null, (r) => r.summary?.stability?.far_track_min_time_s],
    ["Dynamic margin R_min / R_static [–]", (r) => fmt(r.summary?.stability?.margin), null, (r) => r.summary?.stability?.margin],
    [
      "Track lift-off",
      (r) => {
        const s = r.summary?.stability;
        if (!s) return "—";
        return s.lift_off ? "YES — lift-off, tipping risk" : "no";
      },
      (r) => (r.summary?.stability?.lift_off ? "warn" : null),
    ],
    [
      "Disturbance scale to lift-off [–]",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("lift_off_scale" in s)) return "—";
        return s.lift_off_scale == null ? "never (far track does not unload)" : `× ${fmt(s.lift_off_scale, 3)}`;
      },
      (r) => (r.summary?.stability?.lift_off_scale != null && r.summary.stability.lift_off_scale < 1 ? "warn" : null),
      (r) => r.summary?.stability?.lift_off_scale,
    ],
    [
      "Static stability ratio [–]",
      (r) => {
        const s = r.summary?.stability;
        if (!s) return r.static?.reactions ? fmt(r.static.reactions.stability_ratio) : "—";
        return s.static_stability_ratio == null ? "∞ (no overturning)" : fmt(s.static_stability_ratio);
      },
      null,
      (r) => r.summary?.stability?.static_stability_ratio,
    ],
    [
      "Linear model valid until [s]",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("linear_valid_until_s" in s)) return "—";
        return s.linear_valid_until_s == null ? "whole run" : `${fmt(s.linear_valid_until_s)} (${s.linear_valid_reason})`;
      },
      (r) => (r.summary?.stability?.linear_valid_until_s != null ? "warn" : null),
    ],
    [
      "Statically unstable",
      (r) => {
        const s = r.summary?.stability;
        if (!s || !("statically_unstable" in s)) return "—";
        return s.statically_unstable ? "YES — cannot stand at rest" : "no";
      },
      (r) => (r.summary?.stability?.statically_unstable ? "warn" : null),
    ],
    ["Near-track maximum [kN]", (r) => kn(r.summary?.stability?.near_track_max_n), null, (r) => r.summary?.stability?.near_track_max_n / 1000],
    [
      "Cross-check: max |direct − exact| / max |exact|",
      (r) => (r.summary?.crosscheck ? `${fmt(r.summary.crosscheck.max_rel_diff, 3)} (${r.summary.crosscheck.method})` : r.summary ? "no direct method" : "—"),
    ],
    ["Classical modal (eq. 18) vs exact", (r) => fmt(r.summary?.classical_modal?.max_rel_diff, 3)],
    ["All modes damped (Re λ < 0)", (r) => (r.modes ? (r.modes.stable ? "yes" : "NO") : "—"), (r) => (r.modes && !r.modes.stable ? "warn" : null)],
    [
      "Oil E_u [GPa] / η [mPa·s]",
      (r) => (r.system?.oil ? `${fmt(r.system.oil.bulk_modulus_pa / 1e9, 3)} / ${fmt(r.system.oil.viscosity_pa_s * 1e3, 3)}` : "—"),
    ],
    ["Total mass [kg]", (r) => fmt(r.system?.total_mass_kg, 6)],
    ["Samples", (r) => `${r.t.length} / ${r.expected || "?"}`],
    ["Wall time [s]", (r) => fmt(r.summary?.wall_time_s, 3)],
  ];
  if (runs.some((r) => r.summary?.nonlinear)) {
    const nl = (r) => r.summary?.nonlinear;
    rowsSpec.push(
      ["Nonlinear: far track lifts", (r) => (nl(r) ? (nl(r).lift_off ? "YES" : "no") : "—"), (r) => (nl(r)?.lift_off ? "warn" : null)],
      ["Nonlinear: highest lift [mm]", (r) => (nl(r) ? fmt(nl(r).max_lift_m * 1000, 4) : "—"), null, (r) => nl(r) && nl(r).max_lift_m * 1000],
      [
        "Nonlinear: tipped",
        (r) => (nl(r) ? (nl(r).tipped ? `YES at ${fmt(nl(r).tipping_time_s, 3)} s` : "no") : "—"),
        (r) => (nl(r)?.tipped ? "warn" : null),
      ],
      [
        "Nonlinear: energy margin to tipping [kJ]",
        (r) => (nl(r) ? fmt(nl(r).energy_margin_to_tipping_j / 1000, 4) : "—"),
        (r) => (nl(r) && nl(r).energy_margin_to_tipping_j < 0 ? "warn" : null),
        (r) => nl(r) && nl(r).energy_margin_to_tipping_j / 1000,
      ],
      ["Nonlinear vs linear (max rel. diff.)", (r) => (nl(r) ? fmt(nl(r).vs_linear.max_rel_diff, 3) : "—")],
    );
  }
  if (runs.some((r) => r.critical)) {
    rowsSpec.push(
      ["Critical rate: far track lifts [rad/s]", (r) => fmt(r.critical?.lift_off_rate, 3), null, (r) => r.critical?.lift_off_rate],
      ["Critical rate: machine tips [rad/s]", (r) => (r.critical ? (r.critical.tipping_rate == null ? "not up to the maximum scale" : fmt(r.critical.tipping_rate, 3)) : "—"), null, (r) => r.critical?.tipping_rate],
    );
  }
  if (runs.some((r) => r.summary?.verdict)) {
    rowsSpec.push([
      "Acceptance criteria",
      (r) => {
        const v = r.summary?.verdict;
        if (!v) return "—";
        const failed = v.criteria.filter((c) => !c.passed).map((c) => c.name);
        return v.passed ? "passed" : `FAILED: ${failed.join(", ")}`;
      },
      (r) => (r.summary?.verdict && !r.summary.verdict.passed ? "warn" : null),
    ]);
  }
  const delta = runs.length === 2;
  const deltaCell = (num) => {
    if (!num) return td("");
    const [a, b] = runs.map((r) => num(r));
    if (typeof a !== "number" || typeof b !== "number" || !Number.isFinite(a) || !Number.isFinite(b)) return td("—");
    const d = b - a;
    const rel = a !== 0 ? ` (${d >= 0 ? "+" : "−"}${fmt(Math.abs((100 * d) / a), 3)} %)` : "";
    return td(`${d >= 0 ? "+" : "−"}${fmt(Math.abs(d), 4)}${rel}`, { class: "delta" });
  };
  const stability = $("stability");
  if (!runs.length) {
    stability.replaceChildren(el("p", { class: "hint", text: "Run to see the summary." }));
  } else {
    stability.replaceChildren(
      region(
        "Stability and cross-check table",
        el(
          "table",
          { id: "stability-table" },
          el("caption", { text: "Dynamic stability (docs/model.md §6, §10) and the direct cross-check" }),
          el(
            "thead",
            {},
            el("tr", {}, th("Quantity"), ...runs.map((r, k) => runHeader(r, k)), delta ? th(`Δ (${runs[1].label} − ${runs[0].label})`) : null),
          ),
          el(
            "tbody",
            {},
            ...rowsSpec.map(([name, value, cls, num]) =>
              el(
                "tr",
                {},
                el("th", { scope: "row", text: name }),
                ...runs.map((r) => td(value(r), { class: cls?.(r) ?? null })),
                delta ? deltaCell(num) : null,
              ),
            ),
          ),
        ),
      ),
    );
  }

  // The verdict in words (nonlinear model).
  const words = runs.map((r) => [r, verdictWords(r)]).filter(([, w]) => w);
  $("verdict").replaceChildren(
    ...words.map(([r, w]) => el("p", {}, runs.length > 1 ? el("strong", { text: `${r.label}: ` }) : null, w)),
  );
  $("verdict").hidden = words.length === 0;

  // Complex modes: one table per run, one row per mode; a real root has no frequency.
  const modes = $("modes");
  const withModes = runs.filter((r) => r.modes);
  if (!withModes.length) {
    modes.replaceChildren(el("p", { class: "hint", text: "Run to see the modes." }));
  } else {
    modes.replaceChildren(
      region(
        "Eigenvalue tables",
        ...withModes.map((r) =>
          table(
            `${r.label ? `${r.label}: ` : ""}${r.modes.complex.length} eigenvalues of the state matrix, ascending frequency (a real root is overdamped: no frequency)${r.modes.k_indefinite ? " — K is indefinite: the pose is statically unstable" : ""}`,
            ["#", "λ [1/s]", "f [Hz]", "ζ [–]", "Period [s]", "τ [s]", "Dominant", "Kind"],
            r.modes.complex.map((m, k) => {
              const real = isRealRoot(m);
              return [
                td(String(k + 1)),
                td(real ? `${fmt(m.re)} (real)` : `${fmt(m.re)} ${m.im < 0 ? "−" : "±"} ${fmt(Math.abs(m.im))}i`),
                td(real ? "—" : fmt(m.frequency_hz)),
                td(fmt(m.damping_ratio, 3)),
                td(real ? "—" : fmt(m.period_s)),
                td(fmt(m.time_constant_s)),
                td(m.dominant ?? String(m.dominant_coordinate ?? "")),
                td(real && m.kind !== "unstable" ? "overdamped (real root)" : (m.kind ?? ""), { class: m.kind === "unstable" ? "warn" : null }),
              ];
            }),
            { class: "modes-table", "data-run": String(r.id) },
          ),
        ),
      ),
    );
  }

  // Per coordinate: peak, RMS, period, damping time, cross-check.
  const coords = $("coordinates");
  const withSummary = runs.filter((r) => r.summary);
  if (!withSummary.length) {
    coords.replaceChildren(el("p", { class: "hint", text: "Run to see peaks and damping times." }));
  } else {
    coords.replaceChildren(
      region(
        "Indicators per coordinate",
        ...withSummary.map((r) =>
          table(
            `${r.label ? `${r.label}: ` : ""}indicators from the exact solution (damping time: last |q| above ${fmt((r.run?.damping_threshold ?? 0.05) * 100)} % of the peak)`,
            ["Coordinate", "Peak", "at [s]", "RMS", "Period [s]", "Damping time [s]", "Direct vs exact [–]"],
            r.coordinates
              .filter((c) => r.summary.coordinates[c])
              .map((c) => {
                const s = r.summary.coordinates[c];
                const { unit, scale } = displayUnit(r.units[r.coordinates.indexOf(c)]);
                return [
                  el("th", { scope: "row", text: c }),
                  td(`${fmt(s.peak * scale)} ${unit}`),
                  td(fmt(s.peak_time_s)),
                  td(`${fmt(s.rms * scale)} ${unit}`),
                  td(fmt(s.period_s)),
                  td(s.not_damped_within_run ? "not damped within the run" : fmt(s.damping_time_s, 3)),
                  td(fmt(s.crosscheck_rel_diff, 3)),
                ];
              }),
            { class: "coords-table", "data-run": String(r.id) },
          ),
        ),
      ),
    );
  }

  const notes = [...new Set(runs.flatMap((r) => [...(r.system?.notes ?? []), ...(r.summary?.nonlinear?.notes ?? [])]))];
  $("notes").replaceChildren(...notes.map((n) => el("li", { text: n })));
  $("notes").hidden = notes.length === 0;
}
