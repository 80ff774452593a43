// Unit tests of the page's pure helpers (web/lib.js), in node: no browser, no server.

import { test } from "node:test";
import assert from "node:assert/strict";
import {
  pointerTokens,
  pointerFrom,
  getAt,
  setAt,
  deleteAt,
  LineSplitter,
  readLines,
  fmt,
  inputValue,
  displayUnit,
  samplesCsv,
  curlCommand,
  partitionErrors,
  locatePointer,
  lineColumn,
  parseError,
  prettyJson,
  fieldMessage,
  plausibility,
  encodeRequest,
  decodeRequest,
  payloadPoint,
  payloadValues,
  payloadMass,
  spaced,
} from "../../web/lib.js";
import { Decimation, Columns, Decimator, transferables, drawable } from "../../web/decimation.js";
import { chainOf, drawing, peaks } from "../../web/kinematics.js";
import { Column, Rows, Run, valueAt } from "../../web/run.js";
import { BATCH_MAX, SampleBatch, StreamReader } from "../../web/batch.js";
import { FIELDS, OIL } from "../../web/fields.js";

test("JSON pointers follow RFC 6901 escaping", () => {
  assert.deepEqual(pointerTokens(""), []);
  assert.deepEqual(pointerTokens("/a~1b/c~0d/0"), ["a/b", "c~d", "0"]);
  assert.equal(pointerFrom(["a/b", "c~d", 0]), "/a~1b/c~0d/0");
  assert.throws(() => pointerTokens("a/b"));
});

test("getAt, setAt and deleteAt read and edit a request by pointer", () => {
  const doc = { model: { members: [{ mass_kg: 5200 }, { mass_kg: 7750 }] }, sampling: {} };
  assert.equal(getAt(doc, "/model/members/1/mass_kg"), 7750);
  assert.equal(getAt(doc, "/model/members/7/mass_kg"), undefined);
  assert.equal(getAt(doc, "/model/members/x"), undefined);
  assert.equal(getAt(doc, "/sampling/t_end_s"), undefined);
  setAt(doc, "/model/members/0/mass_kg", -1);
  assert.equal(doc.model.members[0].mass_kg, -1);
  setAt(doc, "/initial/velocity/theta3", -2); // creates the missing objects
  assert.deepEqual(doc.initial, { velocity: { theta3: -2 } });
  deleteAt(doc, "/initial/velocity/theta3");
  assert.deepEqual(doc.initial, { velocity: {} });
  deleteAt(doc, "/nothing/here"); // no-op
});

test("the line splitter reassembles NDJSON lines across chunk boundaries", () => {
  const s = new LineSplitter();
  assert.deepEqual(s.push('{"a":1}\n{"b"'), ['{"a":1}']);
  assert.deepEqual(s.push(":2}\r\n\n"), ['{"b":2}']);
  assert.deepEqual(s.push('{"c":3}'), []);
  assert.deepEqual(s.end(), ['{"c":3}']);
  assert.deepEqual(s.end(), []);
});

test("readLines decodes a byte stream, with multi-byte characters split between chunks", async () => {
  const bytes = new TextEncoder().encode('{"t":"θ0"}\n{"t":"°C"}\n');
  const chunks = [bytes.slice(0, 8), bytes.slice(8, 15), bytes.slice(15)];
  const body = new ReadableStream({
    start(c) {
      for (const ch of chunks) c.enqueue(ch);
      c.close();
    },
  });
  const lines = [];
  for await (const line of readLines(body)) lines.push(JSON.parse(line).t);
  assert.deepEqual(lines, ["θ0", "°C"]);
});

test("numbers are formatted for tables and inputs", () => {
  assert.equal(fmt(null), "—");
  assert.equal(fmt(0), "0");
  assert.equal(fmt(1.23456), "1.235");
  assert.equal(fmt(-0.5), "−0.5");
  assert.equal(fmt(2.5e-7, 3), "2.50e−7");
  assert.equal(fmt(Infinity), "∞");
  assert.equal(inputValue(1.4e9 * 1e-9), "1.4");
  assert.equal(inputValue(0.1 + 0.2), "0.3");
  assert.equal(inputValue(undefined), "");
  assert.deepEqual(displayUnit("m"), { unit: "mm", scale: 1000 });
  assert.equal(displayUnit("rad").unit, "°");
});

test("CSV of every run shown: a unit in every header, one row per sample and run", () => {
  const run = (label, k) => ({
    label,
    coordinates: ["theta0", "theta1"],
    units: ["m", "rad"],
    t: [0, 0.005],
    exact: [
      [0, 0],
      [1e-4 * k, -2e-4],
    ],
    direct: [
      [0, 0],
      [1.1e-4, -2e-4],
    ],
    far: [4e4, 3.9e4],
  });
  const csv = samplesCsv([run("80 °C", 1), run("90, hot", 2)]);
  assert.equal(
    csv,
    "run,t [s],theta0 exact [m],theta1 exact [rad],theta0 direct [m],theta1 direct [rad],far_track [N]\n" +
      "80 °C,0,0,0,0,0,40000\n80 °C,0.005,0.0001,-0.0002,0.00011,-0.0002,39000\n" +
      '"90, hot",0,0,0,0,0,40000\n"90, hot",0.005,0.0002,-0.0002,0.00011,-0.0002,39000\n',
  );
  const exactOnly = samplesCsv({ label: "", coordinates: ["q"], units: ["-"], t: [0], exact: [[1]], direct: [], far: [null] });
  assert.equal(exactOnly, "run,t [s],q exact [-]\n,0,1\n");
  const nonlinear = samplesCsv({ label: "a", coordinates: ["theta0"], units: ["m"], t: [0], exact: [[1]], nonlinear: [[2]], nlLift: [0.5] });
  assert.equal(nonlinear, "run,t [s],theta0 exact [m],theta0 nonlinear [m],far_track_lift nonlinear [m]\na,0,1,2,0.5\n");
});

test("a message at a field reads in the field's unit and the form's words", () => {
  const eRo = FIELDS.find((f) => f.id === "ground-modulus");
  assert.equal(fieldMessage("must be positive, got -5.5e8", eRo, -5.5e8), "must be positive, got −550 MN/m³");
  assert.equal(fieldMessage("must be positive, got -550000000", eRo, -5.5e8), "must be positive, got −550 MN/m³");
  // Other numbers (limits) are left alone.
  assert.equal(fieldMessage("at most 1e12", eRo, 5), "at most 1e12");
  const temp = FIELDS.find((f) => f.id === "oil-temperature");
  assert.equal(
    fieldMessage("200 °C lies outside 60-100 °C, the validity range of the bulk-modulus law; give bulk_modulus_pa directly", temp, 200),
    "200 °C lies outside 60-100 °C, the validity range of the bulk-modulus law; choose Oil given by “E_u and η directly”",
  );
});

test("implausible values are found, plausible ones are not", () => {
  const ok = {
    model: { pose_deg: { theta3: 35, theta4: 0, theta5: -120 }, support: { reaction_modulus_n_per_m3: 5.5e8 } },
    initial: { velocity: { theta3: -2 } },
    sampling: { t_end_s: 10, interval_s: 0.005 },
    direct: { rtol: 1e-8 },
  };
  assert.deepEqual(plausibility(ok), {});
  const bad = structuredClone(ok);
  bad.model.pose_deg.theta3 = 720;
  bad.model.pose_deg.theta5 = -400;
  bad.direct.rtol = 1e-30;
  bad.initial.velocity = {};
  const w = plausibility(bad);
  assert.deepEqual(Object.keys(w).sort(), ["/direct/rtol", "/initial/velocity/theta3", "/model/pose_deg/theta3", "/model/pose_deg/theta5"]);
  assert.match(w["/model/pose_deg/theta3"], /as at 0°/);
  assert.match(w["/model/pose_deg/theta5"], /as at −40°/);
});

test("a request survives the trip through a link", () => {
  const r = { model: { kind: "excavator", note: "θ3o = 35° — ü" }, sampling: { t_end_s: 10 } };
  const text = encodeRequest(r);
  assert.match(text, /^[A-Za-z0-9_-]+$/);
  assert.deepEqual(decodeRequest(text), r);
});

test("the page's kinematics: rigid members, the chain of eq. 4, the four-bar closes", async () => {
  const { readFileSync } = await import("node:fs");
  const request = JSON.parse(readFileSync(new URL("../../api/examples/excavator-16t.json", import.meta.url)));
  const chain = chainOf(request.model);
  const rest = drawing(chain, [0, 0, 0, 0, 0, 0]);
  const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
  // O1 at the origin, O2 s1 above it, the boom as long as s3.
  assert.deepEqual(rest.joints[0], [0, 0]);
  assert.ok(Math.abs(dist(rest.joints[2], rest.joints[3]) - Math.hypot(...request.model.members[2].s_m)) < 1e-12);
  // θ3 turns everything beyond O3 about O3, lengths kept; θ0 lifts everything.
  const moved = drawing(chain, [0.01, 0, 0, 0.1, 0, 0]);
  for (const k of [3, 4, 5]) {
    const r0 = dist(rest.joints[k], rest.joints[2]);
    const r1 = dist(moved.joints[k], moved.joints[2]);
    assert.ok(Math.abs(r0 - r1) < 1e-12, `joint ${k + 1} keeps its distance to O3`);
  }
  assert.ok(Math.abs(moved.joints[1][1] - rest.joints[1][1] - 0.01) < 1e-12);
  // The bucket linkage: |GJ| and |JK| are the links' lengths.
  const fb = request.model.cylinders.bucket.attachment.four_bar;
  const [G, J, K] = rest.cylinders[2].linkage;
  assert.ok(Math.abs(dist(G, J) - fb.guide_link_m) < 1e-12);
  assert.ok(Math.abs(dist(J, K) - fb.connecting_link_m) < 1e-12);
  // The mass centre lies between the tracks at rest (the machine stands).
  assert.ok(Math.abs(rest.massCentre[0]) < chain.halfGauge);
  assert.equal(chainOf({ kind: "matrices" }), null);
});

test("the curl command posts request.json to this origin", () => {
  assert.equal(
    curlCommand("http://127.0.0.1:8080"),
    "curl -sS -X POST http://127.0.0.1:8080/v1/runs -H 'Content-Type: application/json'" +
      " -H 'Accept: application/x-ndjson' -d @request.json",
  );
});

test("problem errors split into form fields and the rest", () => {
  const problem = {
    errors: [
      { pointer: "/sampling/t_end_s", detail: "must be positive" },
      { pointer: "/sampling/t_end_s", detail: "too long" },
      { pointer: "/model/members/2/mass_kg", detail: "must be positive, got -1" },
      { pointer: "", detail: "whole request" },
    ],
  };
  const { atField, elsewhere } = partitionErrors(problem, new Set(FIELDS.map((f) => f.pointer)));
  assert.deepEqual([...atField], [["/sampling/t_end_s", ["must be positive", "too long"]]]);
  assert.deepEqual(
    elsewhere.map((e) => e.pointer),
    ["/model/members/2/mass_kg", ""],
  );
  assert.deepEqual(partitionErrors(undefined, new Set()).elsewhere, []);
});

test("a pointer is located in JSON text of any formatting", () => {
  const text = '{ "model": {"members": [ {"mass_kg": 5200}, {"mass_kg" :\n -1 } ] }, "a/b": "x" }';
  const at = (p) => {
    const loc = locatePointer(text, p);
    return loc && text.slice(loc.start, loc.end);
  };
  assert.equal(at("/model/members/1/mass_kg"), "-1");
  assert.equal(at("/model/members/0"), '{"mass_kg": 5200}');
  assert.equal(at("/a~1b"), '"x"');
  assert.equal(at(""), text.trim());
  assert.equal(at("/model/members/5"), null);
  assert.equal(locatePointer("{ not json", "/a"), null);
  assert.deepEqual(lineColumn("ab\ncd", 4), { line: 2, column: 2 });
});

test("a JSON syntax error is reported with its line and column", () => {
  const text = '{\n  "a": 1,\n  "b": }';
  let err;
  try {
    JSON.parse(text);
  } catch (e) {
    err = e;
  }
  const { message, offset } = parseError(text, err);
  if (offset !== null) assert.match(message, /^line 3, column \d+/);
  assert.ok(message.length > 0);
});

test("prettyJson keeps short arrays on one line and round-trips", () => {
  const v = { s_m: [5.1, 0], members: [{ a: 1 }], empty: [], o: {}, long: Array(40).fill(1.25) };
  const text = prettyJson(v);
  assert.match(text, /"s_m": \[5\.1, 0\]/);
  assert.match(text, /"empty": \[\]/);
  assert.ok(text.split("\n").length > 40, "a long array is broken up");
  assert.deepEqual(JSON.parse(text), v);
});

test("every form field has a unique id and pointer; oil ways convert both ways", () => {
  const ids = FIELDS.map((f) => f.id);
  const pointers = FIELDS.map((f) => f.pointer);
  assert.equal(new Set(ids).size, ids.length);
  assert.equal(new Set(pointers).size, pointers.length);
  for (const p of pointers) assert.ok(p.startsWith("/"), p);
  const graded = { grade: "VG46", temperature_c: 80 };
  assert.equal(OIL.detect(graded), "temperature");
  const given = OIL.convert(graded, "given", { bulk_modulus_pa: 1.2e9, viscosity_pa_s: 0.0071 });
  assert.deepEqual(given, { bulk_modulus_pa: 1.2e9, viscosity_pa_s: 0.0071 });
  assert.equal(OIL.detect(given), "given");
  assert.deepEqual(OIL.convert(given, "temperature", { grade: "VG68", temperature_c: 85 }), {
    grade: "VG68",
    temperature_c: 85,
  });
});

test("pixel decimation keeps every bucket's extremes in time order, incrementally", () => {
  // 10 000 samples of a decaying oscillation over [0, 10] s, into 100 buckets.
  const n = 10_000;
  const t = Array.from({ length: n }, (_, k) => k * 1e-3);
  const y = t.map((s) => Math.exp(-0.2 * s) * Math.sin(2 * Math.PI * 3 * s));
  const whole = new Decimation(100, 0, 10);
  const col = whole.column("a", t, y);
  assert.equal(whole.x.length, 200);
  assert.equal(col.length, 200);
  assert.ok(whole.x.every((x, i) => i === 0 || x > whole.x[i - 1]), "x increases");
  for (let b = 0; b < 100; b++) {
    const inBucket = y.filter((_, k) => Math.min(99, Math.floor(t[k] * 10)) === b);
    const lo = Math.min(...inBucket);
    const hi = Math.max(...inBucket);
    assert.deepEqual([Math.min(col[2 * b], col[2 * b + 1]), Math.max(col[2 * b], col[2 * b + 1])], [lo, hi], `bucket ${b}`);
    const kLo = y.indexOf(lo);
    const kHi = y.indexOf(hi);
    assert.equal(col[2 * b], kLo <= kHi ? lo : hi, `bucket ${b} in time order`);
  }
  assert.equal(Math.max(...col), Math.max(...y), "the peak is kept");
  assert.equal(Math.min(...col), Math.min(...y));
  // The same samples arriving in batches give the same column, reading each sample once.
  const grow = new Decimation(100, 0, 10);
  const tt = [];
  const yy = [];
  let read = 0;
  let out;
  for (let s = 0; s < n; s += 1234) {
    for (let k = s; k < Math.min(n, s + 1234); k++) {
      tt.push(t[k]);
      yy.push(y[k]);
    }
    grow.begin();
    out = grow.column("a", tt, yy);
    grow.end();
    read += grow.read;
  }
  assert.deepEqual(out, col);
  assert.equal(read, n, "each sample read once");
  // Buckets not reached yet, and absent values, draw nothing (NaN).
  const part = new Decimation(100, 0, 20).column("a", t.slice(0, 500), y.slice(0, 500).map((v, k) => (k % 2 ? null : v)));
  assert.ok(part.slice(6).every((v) => Number.isNaN(v)), "nothing past the samples received");
  assert.ok(part.slice(0, 6).every((v) => Number.isFinite(v)));
  // Outside the range shown (a zoom), samples are left out.
  const zoomed = new Decimation(10, 2, 3).column("a", t, y);
  const inside = y.filter((_, k) => t[k] >= 2 && t[k] <= 3);
  assert.equal(Math.max(...zoomed), Math.max(...inside));
  // Rows of a flat buffer (offset, stride) in display units (scale), absent rows NaN.
  const flat = new Float64Array(3 * n).fill(NaN);
  for (let k = 0; k < n; k += 2) flat[3 * k + 1] = y[k];
  const strided = new Decimation(100, 0, 10).column("b", t, flat, { offset: 1, stride: 3, scale: 2 });
  const even = new Decimation(100, 0, 10).column("c", t, y.map((v, k) => (k % 2 ? null : 2 * v)));
  assert.deepEqual(strided, even);
  // Lines not asked for between begin and end are dropped.
  const d = new Decimation(4, 0, 1);
  d.begin();
  d.column("a", t, y);
  d.column("b", t, y);
  d.end();
  d.begin();
  d.column("b", t, y);
  d.end();
  assert.deepEqual([...d.lines.keys()], ["b"]);
});

/** A batch of samples as worker.js posts it: rows k0 … k0+n-1 of a run with `width` coordinates. */
function batchOf(k0, n, width, { direct = false, nonlinearUntil = -1 } = {}) {
  const nw = width + 4;
  const b = { type: "samples", n, width, t: new Float64Array(n), exact: new Float64Array(n * width), direct: direct ? new Float64Array(n * width) : null, far: new Float64Array(n), near: new Float64Array(n), nl: nonlinearUntil >= 0 ? new Float64Array(n * nw).fill(NaN) : null };
  for (let j = 0; j < n; j++) {
    const k = k0 + j;
    b.t[j] = k * 1e-3;
    for (let i = 0; i < width; i++) {
      b.exact[j * width + i] = Math.sin(0.01 * k + i) * (i + 1);
      if (direct) b.direct[j * width + i] = Math.cos(0.01 * k + i);
    }
    b.far[j] = 50_000 + 1000 * Math.sin(0.02 * k);
    b.near[j] = 40_000 - k;
    if (k < nonlinearUntil) {
      for (let i = 0; i < width; i++) b.nl[j * nw + i] = -k - i;
      b.nl[j * nw + width] = k; // x1
      b.nl[j * nw + width + 1] = 2 * k; // near
      b.nl[j * nw + width + 2] = 3 * k; // far
      b.nl[j * nw + width + 3] = 4 * k; // lift
    }
  }
  return b;
}

test("the decimation worker's protocol: batches kept per run, each plot's buckets brought up to date from the new samples only", () => {
  const w = 3;
  const dec = new Decimator();
  // Run 7: 5000 samples in batches of 1000, direct rows, the nonlinear model until sample 2500.
  for (let k0 = 0; k0 < 3000; k0 += 1000) assert.equal(dec.handle({ ...batchOf(k0, 1000, w, { direct: true, nonlinearUntil: 2500 }), run: 7 }), null);
  const lines = [
    { run: 7, column: "exact", index: 2, scale: 10 },
    { run: 7, column: "nonlinear", index: 1, scale: 1 },
    { run: 7, column: "nl-far", index: 0, scale: 1e-3 },
    { run: 7, column: "far", index: 0, scale: 1e-3 },
    { run: 7, column: "exact", index: w, scale: 1 }, // no such coordinate
    { run: 9, column: "exact", index: 0, scale: 1 }, // no such run
  ];
  const ask = (seq, x0 = 0, x1 = 5) => dec.handle({ type: "decimate", plot: 1, seq, buckets: 50, x0, x1, lines });
  const a = ask(1);
  assert.equal(a.type, "decimated");
  assert.equal(a.plot, 1);
  assert.equal(a.seq, 1);
  assert.equal(a.x.length, 100);
  assert.equal(a.columns.length, lines.length);
  assert.deepEqual(a.samples, [3000, 3000, 3000, 3000, 3000, 0], "each line's run had the samples forwarded before the request");
  assert.equal(a.read, 4 * 3000, "every sample of the four lines that exist read once");
  // The buckets are those of the run's samples as plain arrays (the page's series), in display units.
  const all = [0, 1000, 2000].map((k0) => batchOf(k0, 1000, w, { direct: true, nonlinearUntil: 2500 }));
  const t = all.flatMap((b) => [...b.t]);
  const exact2 = all.flatMap((b) => Array.from({ length: b.n }, (_, j) => b.exact[j * w + 2] * 10));
  const nlFar = all.flatMap((b) => Array.from({ length: b.n }, (_, j) => (Number.isNaN(b.nl[j * (w + 4) + w + 2]) ? null : b.nl[j * (w + 4) + w + 2] * 1e-3)));
  assert.deepEqual(a.columns[0], new Decimation(50, 0, 5).column("e", t, exact2));
  assert.deepEqual(a.columns[2], new Decimation(50, 0, 5).column("f", t, nlFar));
  assert.equal(Math.max(...a.columns[2].filter((v) => !Number.isNaN(v))), 3 * 2499 * 1e-3, "the nonlinear far-track reaction, until the model ended");
  assert.ok(Number.isNaN(a.columns[1][2 * 26]), "no nonlinear sample past t = 2.5 s");
  assert.equal(a.columns[1][0], -1, "q[1] of the nonlinear rows, falling: the bucket's highest (its first sample) first");
  assert.ok(a.columns[4].every(Number.isNaN) && a.columns[5].every(Number.isNaN), "an unknown coordinate or run draws nothing");
  // More samples: the next answer reads those only, and equals a decimation from scratch.
  dec.handle({ ...batchOf(3000, 2000, w, { direct: true, nonlinearUntil: 2500 }), run: 7 });
  const b = ask(2);
  assert.equal(b.read, 4 * 2000, "only the samples added since the last request");
  assert.deepEqual(b.samples.slice(0, 4), [5000, 5000, 5000, 5000]);
  const fresh = new Decimator();
  for (let k0 = 0; k0 < 5000; k0 += 2500) fresh.handle({ ...batchOf(k0, 2500, w, { direct: true, nonlinearUntil: 2500 }), run: 7 });
  const c = fresh.handle({ type: "decimate", plot: 3, seq: 1, buckets: 50, x0: 0, x1: 5, lines });
  assert.deepEqual(b.columns, c.columns, "batches of any size give the same buckets");
  // A zoom (another range) decimates again from every sample.
  const z = ask(3, 1, 2);
  assert.equal(z.read, 4 * 5000);
  assert.equal(z.x0, 1);
  assert.ok(z.x[0] > 1 && z.x[z.x.length - 1] < 2);
  // The answer's buffers are transferred; drawable gives uPlot's nulls.
  assert.deepEqual(transferables(z), [z.x.buffer, ...z.columns.map((col) => col.buffer)]);
  assert.deepEqual(drawable(new Float64Array([1, NaN, -2])), [1, null, -2]);
  assert.equal(transferables(batchOf(0, 10, w)).length, 4, "a batch: t, exact, far, near (no direct, no nonlinear rows)");
  // Runs no longer shown are forgotten.
  dec.handle({ type: "retain", runs: [9] });
  const gone = ask(4);
  assert.deepEqual(gone.samples, [0, 0, 0, 0, 0, 0]);
  assert.ok(gone.columns.every((col) => col.every(Number.isNaN)));
});

test("runs compared share the buckets: each line is decimated from its own run's samples and times", () => {
  const dec = new Decimator();
  dec.handle({ ...batchOf(0, 4000, 2), run: 1 }); // 1 ms apart
  const other = batchOf(0, 1000, 2); // 4 ms apart, to the same t_end
  other.t = other.t.map((t) => 4 * t);
  dec.handle({ ...other, run: 2 });
  const a = dec.handle({ type: "decimate", plot: 5, seq: 1, buckets: 40, x0: 0, x1: 4, lines: [{ run: 1, column: "exact", index: 1, scale: 1 }, { run: 2, column: "exact", index: 1, scale: 1 }] });
  assert.deepEqual(a.samples, [4000, 1000]);
  const b1 = batchOf(0, 4000, 2);
  const b2 = batchOf(0, 1000, 2);
  const values = (b) => Array.from({ length: b.n }, (_, j) => b.exact[2 * j + 1]);
  assert.deepEqual(a.columns[0], new Decimation(40, 0, 4).column("1", [...b1.t], values(b1)));
  assert.deepEqual(a.columns[1], new Decimation(40, 0, 4).column("2", [...other.t], values(b2)));
  assert.notDeepEqual(a.columns[0], a.columns[1]);
});

test("a run's columns grow across batches; a batch without direct or nonlinear rows leaves them NaN", () => {
  const c = new Columns();
  c.append(batchOf(0, 700, 2, { direct: true, nonlinearUntil: 100 }));
  c.append(batchOf(700, 900, 2)); // past its end the service sends no direct and no nonlinear rows
  assert.equal(c.n, 1600);
  assert.equal(c.t[1599], 1599e-3);
  const d = c.source("direct", 1);
  assert.equal(d.col.data[699 * 2 + 1], Math.cos(6.99 + 1));
  assert.ok(Number.isNaN(d.col.data[700 * 2 + 1]));
  const lift = c.source("nl-lift");
  assert.equal(lift.col.data[99 * 6 + lift.offset], 4 * 99);
  assert.ok(Number.isNaN(lift.col.data[100 * 6 + lift.offset]));
  assert.equal(c.source("exact", 2), null);
  assert.equal(c.source("nonlinear", 2), null);
  assert.equal(c.source("bogus"), null);
  assert.equal(new Columns().source("exact", 0), null);
});

test("a payload sweep: a point mass at the request's point or the bucket's mass centre; none at 0 kg", () => {
  const bucket = { s_m: [1.34, 0], t_m: [0.6, 0.25], mass_kg: 540, j_y_kg_m2: 150, j_z_kg_m2: 150 };
  const members = [{}, {}, {}, {}, bucket];
  assert.deepEqual(payloadPoint({ model: { members } }).at, [0.6, 0.25]);
  assert.match(payloadPoint({ model: { members } }).from, /bucket's mass centre$/);
  const own = { model: { members, payload: { point_mass: { mass_kg: 800, at_m: [0.9, 0.1] } } } };
  assert.deepEqual(payloadPoint(own).at, [0.9, 0.1]);
  const loaded = { model: { members, payload: { loaded_bucket: { mass_kg: 1540, t_m: [0.62, 0.12], j_y_kg_m2: 450, j_z_kg_m2: 450 } } } };
  assert.deepEqual(payloadPoint(loaded).at, [0.6, 0.25]);
  assert.match(payloadPoint(loaded).from, /loaded bucket is replaced/);
  const masses = spaced(0, 1000, 3);
  assert.deepEqual(masses, [0, 500, 1000]);
  const values = payloadValues(masses, [0.6, 0.25]);
  assert.deepEqual(values, [null, { point_mass: { mass_kg: 500, at_m: [0.6, 0.25] } }, { point_mass: { mass_kg: 1000, at_m: [0.6, 0.25] } }]);
  assert.notEqual(values[1].point_mass.at_m, values[2].point_mass.at_m, "each case its own array");
  assert.deepEqual(values.map(payloadMass), [0, 500, 1000]);
  assert.deepEqual(spaced(5, 5, 1), [5]);
});

test("a column grows by whole batches past its capacity; strided copies and absent values read back in order", () => {
  const c = new Column();
  assert.equal(c.view().length, 0);
  const src = Float64Array.from({ length: 1000 }, (_, k) => k);
  c.append(src, 1000);
  const v = c.view();
  assert.equal(c.view(), v, "the view is kept until the next append");
  c.append(src.subarray(0, 600), 600); // 1600: past the first capacity (1024)
  assert.notEqual(c.view(), v);
  const strided = Float64Array.from({ length: 3 * 500 }, (_, k) => -k);
  c.append(strided, 500, 3, 2); // every third value from the third: -2, -5, …
  c.appendAbsent(10);
  c.append(src, 5, 1, 7); // 7 … 11
  const all = c.view();
  assert.equal(all.length, 1000 + 600 + 500 + 10 + 5);
  assert.equal(all[999], 999);
  assert.equal(all[1000], 0);
  assert.equal(all[1599], 599);
  assert.equal(all[1600], -2);
  assert.equal(all[2099], -(3 * 499 + 2));
  assert.ok(Number.isNaN(all[2100]) && Number.isNaN(all[2109]));
  assert.deepEqual([...all.subarray(2110)], [7, 8, 9, 10, 11]);
  assert.ok(c.data.length >= all.length && c.data.length < 2 * 4096, "capacity doubles, not one buffer per batch");
  assert.equal(valueAt(all, 2100), null);
  assert.equal(valueAt(all, all.length), null, "past the end reads as none");
  assert.equal(valueAt(all, 1600), -2);
  // Rows: packed rows copied whole, a NaN first value an absent row (reading 0, as before).
  const r = new Rows();
  r.pushFlat(Float64Array.of(1, 2, NaN, NaN, 5, 6), 3, 2);
  r.pushFlat(Float64Array.of(7, 8, 0, 0, NaN, 9, 9, 9), 2, 2, 4);
  assert.equal(r.length, 5);
  assert.deepEqual(r.toArray().map((x) => (x ? [...x] : null)), [[1, 2], null, [5, 6], [7, 8], null]);
  assert.equal(r.get(1, 0), 0);
});

/** The NDJSON sample event of row j of a batchOf (nulls where the batch has NaN). */
function sampleEvent(b, j) {
  const w = b.width;
  const nw = w + 4;
  const row = (a, from, n) => (a && !Number.isNaN(a[from]) ? [...a.subarray(from, from + n)] : undefined);
  const q = row(b.nl, j * nw, w);
  return {
    event: "sample",
    t: b.t[j],
    exact: row(b.exact, j * w, w),
    direct: row(b.direct, j * w, w),
    far_track_n: b.far[j],
    near_track_n: b.near[j],
    nonlinear: q && { q, x1_m: b.nl[j * nw + w], near_track_n: b.nl[j * nw + w + 1], far_track_n: b.nl[j * nw + w + 2], far_track_lift_m: b.nl[j * nw + w + 3] },
  };
}

test("a run's samples: batches appended as columns read as the samples one by one, after the batches' buffers moved on", () => {
  const w = 3;
  const head = { event: "run", coordinates: ["theta0", "theta1", "theta3"], samples: 5000, sampling: { interval_s: 1e-3, t_end_s: 4.999 }, direct: { method: "newmark" }, nonlinear: {} };
  const batched = new Run("b", {});
  const single = new Run("s", {});
  batched.handle(head);
  single.handle(head);
  for (const [k0, n] of [[0, 4096], [4096, 904]]) {
    const b = batchOf(k0, n, w, { direct: true, nonlinearUntil: 2500 });
    for (let j = 0; j < n; j++) single.handle(sampleEvent(b, j));
    batched.samples(b);
    // The page transfers the batch to the decimation worker next: its buffers are detached.
    structuredClone(b, { transfer: ["t", "exact", "direct", "far", "near", "nl"].map((k) => b[k].buffer) });
    assert.equal(b.t.length, 0, "the batch's buffers moved");
  }
  for (const r of [batched, single]) {
    assert.equal(r.t.length, 5000);
    assert.equal(r.far.length, 5000);
    assert.equal(r.nlLift.length, 5000);
    assert.equal(r.exactRows.length, 5000);
    assert.equal(r.t[4999], 4999e-3);
    assert.equal(r.near[4097], 40_000 - 4097);
    assert.equal(r.exactRows.get(4500, 2), Math.sin(45 + 2) * 3);
    assert.equal(r.directRows.get(10, 1), Math.cos(0.1 + 1));
    assert.deepEqual([...r.nonlinearRows.row(2499)], [-2499, -2500, -2501]);
    assert.equal(r.nonlinearRows.row(2500), null, "the nonlinear model ended at sample 2500");
    assert.equal(valueAt(r.nlX1, 2499), 2499);
    assert.equal(valueAt(r.nlLift, 2499), 4 * 2499);
    assert.equal(valueAt(r.nlFar, 2500), null);
  }
  for (const c of ["t", "far", "near", "nlFar", "nlNear", "nlLift", "nlX1"]) assert.deepEqual(batched[c], single[c], c);
  assert.deepEqual(batched.series("reaction:nl-far"), single.series("reaction:nl-far"));
  assert.equal(batched.series("reaction:nl-far")[2499], 3 * 2499 * 1e-3);
  assert.equal(batched.series("reaction:nl-far")[2500], null);
  assert.deepEqual(batched.series("exact:theta3"), single.series("exact:theta3"));
  // The CSV export of the run (as exports.js gives it): values in order, empty cells where none.
  const csv = (r) =>
    samplesCsv({ label: r.label, coordinates: r.coordinates, units: r.units, t: r.t, exact: r.exactRows.toArray(), direct: r.directRows.toArray(), nonlinear: r.nonlinearRows.toArray(), far: r.far, near: r.near, nlFar: r.nlFar, nlNear: r.nlNear, nlLift: r.nlLift });
  const rows = csv(batched).split("\n");
  assert.equal(rows.length, 1 + 5000 + 1);
  assert.equal(rows[0].split(",").length, 2 + 3 * w + 5);
  assert.deepEqual(rows[2500].split(",").slice(-3), [String(3 * 2499), String(2 * 2499), String(4 * 2499)]);
  assert.deepEqual(rows[2501].split(",").slice(-5), [String(50_000 + 1000 * Math.sin(0.02 * 2500)), String(40_000 - 2500), "", "", ""]);
  assert.deepEqual(csv(batched).split("\n").slice(1).map((l) => l.slice(1)), csv(single).split("\n").slice(1).map((l) => l.slice(1)));
  // Without a nonlinear model its columns stay empty.
  const linear = new Run("l", {});
  linear.handle({ ...head, nonlinear: undefined });
  linear.samples(batchOf(0, 100, w));
  assert.equal(linear.t.length, 100);
  assert.equal(linear.nlX1.length, 0);
  assert.equal(linear.nonlinearRows.row(5), null);
  assert.equal(linear.directRows.row(5), null);
});

test("the machine's exaggeration peaks: every row read once, in any number of calls, a missing coordinate counting 0", () => {
  const width = 4;
  const n = 3000;
  const data = Float64Array.from({ length: n * width }, (_, m) => Math.sin(0.37 * m) * (1 + (m % 7)));
  const at = [0, 1, -1, 2, 3, -1]; // θ0, θ1, no x1; θ3, θ4, no θ5
  const c = [1, 2.5, 1, 4, 3, 2];
  let under = 0;
  let arm = 0;
  for (let k = 0; k < n; k++) {
    const q = (i) => Math.abs(data[k * width + i]);
    under = Math.max(under, q(0) + 2.5 * q(1));
    arm = Math.max(arm, 4 * q(2) + 3 * q(3));
  }
  const once = peaks({ under: 0, arm: 0 }, data, width, 0, n, at, c);
  assert.deepEqual(once, { under, arm });
  const inParts = { under: 0, arm: 0 };
  for (const [from, to] of [[0, 1], [1, 1000], [1000, 1000], [1000, n]]) peaks(inParts, data, width, from, to, at, c);
  assert.deepEqual(inParts, once);
  const head = peaks({ under: 0, arm: 0 }, data, width, 0, 10, at, c);
  assert.ok(head.under < once.under || head.arm < once.arm, "the first rows only: smaller peaks");
  assert.deepEqual(peaks({ under: 7, arm: 0 }, data, width, 5, 5, at, c), { under: 7, arm: 0 }, "no rows: the peaks kept");
});

/** A deterministic generator in [0, 1) (tests must not depend on Math.random's draws). */
function lcg(seed) {
  let x = seed >>> 0;
  return () => ((x = (Math.imul(x, 1664525) + 1013904223) >>> 0) / 2 ** 32);
}

/** NDJSON as the service writes it: events, then samples of every shape the reader meets. */
function ndjsonOf(n, w, random) {
  const edge = [0, -0, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 1e-300, 123456789012345680000, 0.1, -1.0368328802287241e-6];
  const value = () => (random() < 0.1 ? edge[Math.floor(random() * edge.length)] : (random() - 0.5) * 10 ** Math.floor(random() * 40 - 20));
  const vec = (m) => Array.from({ length: m }, value);
  const lines = [
    JSON.stringify({ event: "run", coordinates: Array.from({ length: w }, (_, i) => `θ${i}`), samples: n }),
    JSON.stringify({ event: "system", units: ["m", "rad"], oil: { temperature_c: 80, note: "°C, ‰, 油" } }),
  ];
  for (let k = 0; k < n; k++) {
    const ev = { event: "sample", t: k * 5e-4, exact: vec(w) };
    if (random() < 0.7) ev.direct = vec(w);
    const r = random();
    if (r < 0.6) ev.far_track_n = value();
    else if (r < 0.7) ev.far_track_n = null;
    if (random() < 0.8) ev.near_track_n = value();
    if (random() < 0.5) ev.nonlinear = { q: vec(w), x1_m: value(), near_track_n: value(), far_track_n: value(), far_track_lift_m: value(), chamber_pressures_pa: vec(Math.floor(random() * 7)) };
    let line = JSON.stringify(ev);
    const odd = random();
    if (odd < 0.01) line = line.replace('"exact"', '"extra":1,"exact"'); // a key the reader does not know
    else if (odd < 0.02) line = JSON.stringify({ exact: ev.exact, event: "sample", t: ev.t }); // another order
    else if (odd < 0.03) line = line.replace("{", "{ "); // whitespace
    lines.push(line);
    if (k === Math.floor(n / 2)) lines.push(JSON.stringify({ event: "progress", stage: "solution", fraction: 0.5 }), "");
  }
  lines.push(JSON.stringify({ event: "summary", samples: n }));
  return lines.map((l, i) => (i % 5 === 3 ? `${l}\r\n` : `${l}\n`)).join("");
}

test("the stream reader's columns are JSON.parse's, in any chunking, and its bytes are the stream's", () => {
  const w = 6;
  const n = 2 * BATCH_MAX + 777;
  const random = lcg(2018);
  const text = ndjsonOf(n, w, random);
  const bytes = new TextEncoder().encode(text);
  // The reference: every sample line parsed by JSON.parse into one batch's columns.
  const lines = text.split("\n").map((l) => l.replace(/\r$/, "")).filter((l) => l.trim() !== "");
  const events = lines.map((l) => JSON.parse(l));
  const samples = events.filter((e) => e.event === "sample");
  for (const chunkSize of [5, 97, 4096, 65536, bytes.length]) {
    const got = [];
    const reader = new StreamReader((m) => got.push(m), 50);
    let now = 0;
    for (let at = 0; at < bytes.length; at += chunkSize) reader.push(bytes.slice(at, at + chunkSize), (now += 0.01));
    const rest = reader.end();
    // Bytes: every message's, then the rest, in order, are the stream exactly.
    const all = [...got.map((m) => m.bytes).filter(Boolean), ...(rest ? [rest] : [])];
    assert.deepEqual(Buffer.concat(all), Buffer.from(bytes), `bytes, chunks of ${chunkSize}`);
    // Events in order, with their lines; samples before an event came before it.
    const kinds = got.map((m) => (m.type === "event" ? m.event.event : "samples"));
    assert.deepEqual(kinds.filter((k) => k !== "samples"), ["run", "system", "progress", "summary"]);
    const before = (name) => got.slice(0, kinds.indexOf(name)).reduce((s, m) => s + (m.type === "samples" ? m.n : 0), 0);
    assert.equal(before("progress"), Math.floor(n / 2) + 1);
    assert.equal(before("summary"), n);
    assert.equal(got.find((m) => m.type === "event" && m.event.event === "system").line, lines[1], "an event's line as sent (non-ASCII included)");
    // Columns: value for value (Object.is: −0 and NaN count) as JSON.parse gives them.
    const batches = got.filter((m) => m.type === "samples");
    assert.ok(batches.every((m) => m.n <= BATCH_MAX && m.n > 0));
    let k = 0;
    for (const m of batches) {
      const ref = new SampleBatch();
      for (let j = 0; j < m.n; j++) ref.pushEvent(samples[k + j]);
      const want = ref.take();
      for (const c of ["t", "exact", "direct", "far", "near", "nl"]) {
        const a = m[c] ?? new Float64Array(want[c]?.length ?? 0).fill(NaN);
        const b = want[c] ?? new Float64Array(a.length).fill(NaN);
        assert.equal(a.length, b.length, `${c} of the batch at ${k}, chunks of ${chunkSize}`);
        for (let i = 0; i < a.length; i++) if (!Object.is(a[i], b[i])) assert.fail(`${c}[${i}] of the batch at sample ${k}: ${a[i]} ≠ ${b[i]} (chunks of ${chunkSize})`);
      }
      k += m.n;
    }
    assert.equal(k, n);
    // The reader read the samples itself, JSON.parse only the events and the odd lines.
    assert.equal(reader.scanned + reader.parsed, lines.length);
    assert.ok(reader.parsed < 0.05 * lines.length && reader.parsed > 4, `parsed ${reader.parsed} of ${lines.length}`);
  }
});

test("the stream reader batches by time and size, and refuses a line that is not JSON", () => {
  const line = (k) => `${JSON.stringify({ event: "sample", t: k, exact: [k, 2 * k] })}\n`;
  const got = [];
  const reader = new StreamReader((m) => got.push(m), 50);
  const enc = new TextEncoder();
  reader.push(enc.encode(line(0) + line(1)), 0);
  reader.push(enc.encode(line(2)), 10);
  assert.equal(got.length, 0, "within 50 ms: nothing yet");
  reader.push(enc.encode(line(3)), 60);
  assert.deepEqual(got.map((m) => m.n), [4], "50 ms after the last: the batch so far");
  assert.deepEqual([...got[0].exact], [0, 0, 1, 2, 2, 4, 3, 6]);
  assert.equal(got[0].direct, null, "no sample with a direct solution: no column");
  reader.push(enc.encode(Array.from({ length: BATCH_MAX + 3 }, (_, k) => line(k)).join("")), 61);
  assert.deepEqual(got.map((m) => m.n), [4, BATCH_MAX], "a full batch goes at once");
  assert.equal(reader.end(), null, "every byte went with a message");
  assert.deepEqual(got.map((m) => m.n), [4, BATCH_MAX, 3]);
  const bad = new StreamReader(() => {});
  assert.throws(() => bad.push(enc.encode('{"event":"sample","t":1,"exact":[1]}\n{"event":\n'), 0), /not JSON: \{"event":/);
  const malformed = new StreamReader(() => {});
  assert.throws(() => malformed.push(enc.encode(`${line(0)}{"event":"sample","t":1.2.3,"exact":[1,2]}\n`), 0), /not JSON/);
  const trailing = new StreamReader(() => {});
  assert.throws(() => trailing.push(enc.encode(`${line(0)}{"event":"sample","t":1,"exact":[1,2]}x\n`), 0), /not JSON/);
});
