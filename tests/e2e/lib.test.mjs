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
} from "../../web/lib.js";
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

test("CSV of samples has one header and one row per sample", () => {
  const csv = samplesCsv({
    coordinates: ["theta0", "theta1"],
    t: [0, 0.005],
    exact: [
      [0, 0],
      [1e-4, -2e-4],
    ],
    direct: [
      [0, 0],
      [1.1e-4, -2e-4],
    ],
    far: [4e4, 3.9e4],
  });
  assert.equal(
    csv,
    "t_s,theta0_exact,theta1_exact,theta0_direct,theta1_direct,far_track_n\n" +
      "0,0,0,0,0,40000\n0.005,0.0001,-0.0002,0.00011,-0.0002,39000\n",
  );
  const exactOnly = samplesCsv({ coordinates: ["q"], t: [0], exact: [[1]], direct: [], far: [null] });
  assert.equal(exactOnly, "t_s,q_exact\n0,1\n");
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
