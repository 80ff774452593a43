// Pure helpers of the page: JSON pointers, the NDJSON line reader, number formatting,
// CSV and curl text, and locating a pointer in JSON text. No DOM here, so node's test
// runner can import this file directly (tests/e2e/lib.test.mjs).

// ---------------------------------------------------------------- JSON pointers (RFC 6901)

/** The reference tokens of a pointer: "/a/b~1c" -> ["a", "b/c"]; "" -> []. */
export function pointerTokens(pointer) {
  if (pointer === "") return [];
  if (!pointer.startsWith("/")) throw new Error(`not a JSON pointer: ${pointer}`);
  return pointer
    .slice(1)
    .split("/")
    .map((t) => t.replace(/~1/g, "/").replace(/~0/g, "~"));
}

/** A pointer from tokens (the inverse of pointerTokens). */
export function pointerFrom(tokens) {
  return tokens.map((t) => "/" + String(t).replace(/~/g, "~0").replace(/\//g, "~1")).join("");
}

/** The value at a pointer, or undefined where any step is missing. */
export function getAt(doc, pointer) {
  let v = doc;
  for (const t of pointerTokens(pointer)) {
    if (v === null || typeof v !== "object") return undefined;
    if (Array.isArray(v)) {
      if (!/^(0|[1-9][0-9]*)$/.test(t)) return undefined;
      v = v[Number(t)];
    } else {
      if (!Object.prototype.hasOwnProperty.call(v, t)) return undefined;
      v = v[t];
    }
  }
  return v;
}

/** Set the value at a pointer, creating missing objects on the way. Returns doc. */
export function setAt(doc, pointer, value) {
  const tokens = pointerTokens(pointer);
  if (tokens.length === 0) throw new Error("cannot replace the whole document");
  let v = doc;
  for (const t of tokens.slice(0, -1)) {
    const key = Array.isArray(v) ? Number(t) : t;
    if (v[key] === null || typeof v[key] !== "object") v[key] = {};
    v = v[key];
  }
  const last = tokens[tokens.length - 1];
  v[Array.isArray(v) ? Number(last) : last] = value;
  return doc;
}

/** Remove the member at a pointer (no-op when absent). Returns doc. */
export function deleteAt(doc, pointer) {
  const tokens = pointerTokens(pointer);
  const parent = getAt(doc, pointerFrom(tokens.slice(0, -1)));
  const last = tokens[tokens.length - 1];
  if (parent && typeof parent === "object" && !Array.isArray(parent)) delete parent[last];
  return doc;
}

// ---------------------------------------------------------------- NDJSON

/**
 * Split a stream of text chunks into lines. `push` returns the complete lines seen so
 * far; `end` returns the last line when the stream did not end with a newline.
 */
export class LineSplitter {
  constructor() {
    this.rest = "";
  }
  push(chunk) {
    const text = this.rest + chunk;
    const lines = text.split("\n");
    this.rest = lines.pop();
    return lines.map((l) => l.replace(/\r$/, "")).filter((l) => l.trim() !== "");
  }
  end() {
    const last = this.rest.replace(/\r$/, "");
    this.rest = "";
    return last.trim() === "" ? [] : [last];
  }
}

/** The lines of a fetch body (a ReadableStream of bytes), as they arrive. */
export async function* readLines(body) {
  const reader = body.getReader();
  const decoder = new TextDecoder();
  const splitter = new LineSplitter();
  try {
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      yield* splitter.push(decoder.decode(value, { stream: true }));
    }
    yield* splitter.push(decoder.decode());
    yield* splitter.end();
  } finally {
    reader.releaseLock();
  }
}

// ---------------------------------------------------------------- numbers

/** A number for a table: `digits` significant digits, exponent form outside 1e-3..1e6. */
export function fmt(x, digits = 4) {
  if (x === null || x === undefined) return "—";
  if (typeof x !== "number") return String(x);
  if (!Number.isFinite(x)) return x > 0 ? "∞" : x < 0 ? "−∞" : "NaN";
  if (x === 0) return "0";
  const a = Math.abs(x);
  const s = a >= 1e-3 && a < 1e6 ? String(Number(x.toPrecision(digits))) : x.toExponential(digits - 1);
  return s.replace("-", "−");
}

/** A number for an input field: up to 12 significant digits, no float noise. */
export function inputValue(x) {
  if (typeof x !== "number" || !Number.isFinite(x)) return "";
  return String(Number(x.toPrecision(12)));
}

/** Display conversion of a coordinate's SI unit: m -> mm, rad -> °. */
export function displayUnit(unit) {
  if (unit === "m") return { unit: "mm", scale: 1000 };
  if (unit === "rad") return { unit: "°", scale: 180 / Math.PI };
  return { unit: unit || "–", scale: 1 };
}

// ---------------------------------------------------------------- downloads

/**
 * CSV of the samples of every run shown, SI units as streamed, a unit in every header:
 * `run`, `t [s]`, each coordinate's exact value, its direct value (when any run has one),
 * its nonlinear value (when any run has one), the track reactions [N] and the far track's
 * lift [m]. Runs follow each other (long format), so runs on different time grids mix.
 * `runs`: [{label, coordinates, units, t, exact, direct, nonlinear, far, near, nlFar,
 * nlNear, nlLift}] (per-sample arrays or Float64Arrays; missing arrays, nulls or NaN leave
 * cells empty).
 */
export function samplesCsv(runs) {
  const list = Array.isArray(runs) ? runs : [runs];
  const coordinates = [];
  const unit = {};
  for (const r of list)
    (r.coordinates ?? []).forEach((c, i) => {
      if (!coordinates.includes(c)) coordinates.push(c);
      unit[c] ??= r.units?.[i] ?? (c === "theta0" || c === "x1" ? "m" : "rad");
    });
  const has = (v) => v !== null && v !== undefined && !Number.isNaN(v);
  const any = (key) => list.some((r) => (r[key] ?? []).some(has));
  const models = ["exact", ...["direct", "nonlinear"].filter(any)];
  const extras = [
    ["far", "far_track [N]"],
    ["near", "near_track [N]"],
    ["nlFar", "far_track nonlinear [N]"],
    ["nlNear", "near_track nonlinear [N]"],
    ["nlLift", "far_track_lift nonlinear [m]"],
  ].filter(([key]) => any(key));
  const quote = (v) => (/[",\n]/.test(v) ? `"${v.replace(/"/g, '""')}"` : v);
  const head = ["run", "t [s]"];
  for (const m of models) head.push(...coordinates.map((c) => `${c} ${m} [${unit[c]}]`));
  head.push(...extras.map(([, h]) => h));
  const rows = [head.map(quote).join(",")];
  for (const r of list) {
    const label = quote(String(r.label ?? ""));
    const at = r.coordinates ?? [];
    for (let k = 0; k < r.t.length; k++) {
      const row = [label, r.t[k]];
      for (const m of models) {
        const q = r[m]?.[k];
        for (const c of coordinates) {
          const i = at.indexOf(c);
          row.push(q && i >= 0 ? q[i] : "");
        }
      }
      for (const [key] of extras) {
        const v = r[key]?.[k];
        row.push(has(v) ? v : "");
      }
      rows.push(row.join(","));
    }
  }
  return rows.join("\n") + "\n";
}

/** The curl command that runs the same request against this service. */
export function curlCommand(origin, accept = "application/x-ndjson") {
  return (
    `curl -sS -X POST ${origin}/v1/runs -H 'Content-Type: application/json'` +
    ` -H 'Accept: ${accept}' -d @request.json`
  );
}

// ---------------------------------------------------------------- problems

/**
 * Split a problem document's errors into those that name a known pointer and the rest.
 * `known` is a Set of pointers (the form's fields).
 */
export function partitionErrors(problem, known) {
  const atField = new Map();
  const elsewhere = [];
  for (const e of problem?.errors ?? []) {
    const p = e.pointer ?? "";
    if (known.has(p)) {
      if (!atField.has(p)) atField.set(p, []);
      atField.get(p).push(e.detail);
    } else {
      elsewhere.push(e);
    }
  }
  return { atField, elsewhere };
}

// ---------------------------------------------------------------- JSON text positions

/**
 * Where the value a pointer names sits in JSON text: {start, end} character offsets, or
 * null when the text does not parse or has no such value. Lets the page select the
 * member a problem's error names in the editor, whatever the text's formatting.
 */
export function locatePointer(text, pointer) {
  let want;
  try {
    want = pointerTokens(pointer);
  } catch {
    return null;
  }
  let i = 0;
  const ws = () => {
    while (i < text.length && " \t\n\r".includes(text[i])) i++;
  };
  const fail = () => {
    throw new SyntaxError("bad json");
  };
  const str = () => {
    const s = i;
    if (text[i] !== '"') fail();
    i++;
    while (i < text.length && text[i] !== '"') i += text[i] === "\\" ? 2 : 1;
    if (i >= text.length) fail();
    i++;
    return JSON.parse(text.slice(s, i));
  };
  // Scan one value; `path` is the tokens so far. Returns the location when found.
  const value = (path) => {
    ws();
    const start = i;
    const here = path.length === want.length && path.every((t, k) => t === want[k]);
    const onPath = path.length < want.length && path.every((t, k) => t === want[k]);
    let found = null;
    const c = text[i];
    if (c === "{") {
      i++;
      ws();
      if (text[i] === "}") i++;
      else
        for (;;) {
          ws();
          const key = str();
          ws();
          if (text[i++] !== ":") fail();
          const r = value(onPath ? [...path, key] : [...path, "\u0000"]);
          found ??= r;
          ws();
          if (text[i] === ",") i++;
          else if (text[i] === "}") {
            i++;
            break;
          } else fail();
        }
    } else if (c === "[") {
      i++;
      ws();
      if (text[i] === "]") i++;
      else
        for (let n = 0; ; n++) {
          const r = value(onPath ? [...path, String(n)] : [...path, "\u0000"]);
          found ??= r;
          ws();
          if (text[i] === ",") i++;
          else if (text[i] === "]") {
            i++;
            break;
          } else fail();
        }
    } else if (c === '"') {
      str();
    } else {
      const m = /^(-?\d+(\.\d+)?([eE][+-]?\d+)?|true|false|null)/.exec(text.slice(i, i + 64));
      if (!m) fail();
      i += m[0].length;
    }
    return here ? { start, end: i } : found;
  };
  try {
    return value([]);
  } catch {
    return null;
  }
}

/** Line and column (1-based) of a character offset. */
export function lineColumn(text, offset) {
  const before = text.slice(0, offset);
  const line = before.split("\n").length;
  return { line, column: offset - before.lastIndexOf("\n") };
}

/** A JSON.parse failure as {message, offset}, the offset where V8 names one. */
export function parseError(text, err) {
  const m = /position (\d+)/.exec(err.message);
  const offset = m ? Number(m[1]) : null;
  let message = err.message.replace(/^JSON\.parse: /, "");
  if (offset !== null) {
    const { line, column } = lineColumn(text, offset);
    message = `line ${line}, column ${column}: ${message.replace(/\s*\(line \d+ column \d+\)/, "")}`;
  }
  return { message, offset };
}

// ---------------------------------------------------------------- JSON text

/**
 * JSON.stringify(value, null, 2), except that an array of numbers, strings, booleans or
 * nulls stays on one line when it fits in `width` characters: `"s_m": [5.1, 0]`, not four
 * lines. Same data, so JSON.parse(prettyJson(v)) deep-equals v.
 */
export function prettyJson(value, width = 72) {
  const walk = (v, indent) => {
    if (v === null || typeof v !== "object") return JSON.stringify(v) ?? "null";
    const inner = indent + "  ";
    if (Array.isArray(v)) {
      if (v.length === 0) return "[]";
      if (v.every((x) => x === null || typeof x !== "object")) {
        const flat = `[${v.map((x) => JSON.stringify(x) ?? "null").join(", ")}]`;
        if (flat.length + indent.length <= width) return flat;
      }
      return `[\n${v.map((x) => inner + walk(x, inner)).join(",\n")}\n${indent}]`;
    }
    const keys = Object.keys(v).filter((k) => v[k] !== undefined);
    if (keys.length === 0) return "{}";
    return `{\n${keys.map((k) => `${inner}${JSON.stringify(k)}: ${walk(v[k], inner)}`).join(",\n")}\n${indent}}`;
  };
  return walk(value, "");
}

// ---------------------------------------------------------------- messages at a field

const NUMBER = /[-−]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?/g;

/** The API's own field names a message may use, and what the form calls them. */
export const API_NAMES = [
  [/give bulk_modulus_pa(?: and viscosity_pa_s)? directly/g, "choose Oil given by “E_u and η directly”"],
  [/\bbulk_modulus_pa\b/g, "E_u"],
  [/\bviscosity_pa_s\b/g, "η"],
  [/\btemperature_c\b/g, "oil temperature"],
  [/\breaction_modulus_n_per_m3\b/g, "E_ro"],
  [/\bt_end_s\b/g, "t_end"],
  [/\binterval_s\b/g, "Δt"],
];

/**
 * A problem's detail as the form shows it at a field: every number equal to the field's
 * SI value (the one the request holds) in the field's unit (-5.5e8 at a field in MN/m³
 * reads −550 MN/m³), and the API's member names replaced by the form's.
 * `field`: {unit, scale}; `si`: the value at the field's pointer (or undefined).
 */
export function fieldMessage(detail, field, si) {
  let text = String(detail ?? "");
  const scale = field?.scale ?? 1;
  if (typeof si === "number" && Number.isFinite(si) && scale !== 1) {
    text = text.replace(NUMBER, (tok) => {
      const v = Number(tok.replace("−", "-"));
      const close = Math.abs(v - si) <= 1e-9 * Math.max(Math.abs(si), 1e-300);
      return close ? `${fmt(v * scale, 6)} ${field.unit}`.trim() : tok;
    });
  }
  for (const [re, name] of API_NAMES) text = text.replace(re, name);
  return text;
}

// ---------------------------------------------------------------- plausibility

/**
 * Values the service accepts but an engineer most likely did not mean, as
 * {pointer: warning}; shown at the field, never a refusal.
 */
export function plausibility(request) {
  const out = {};
  const num = (p) => {
    const v = getAt(request, p);
    return typeof v === "number" && Number.isFinite(v) ? v : undefined;
  };
  for (const [name, what] of [
    ["theta3", "boom"],
    ["theta4", "stick"],
    ["theta5", "bucket"],
  ]) {
    const p = `/model/pose_deg/${name}`;
    const v = num(p);
    if (v !== undefined && Math.abs(v) > 180) {
      const same = ((((v + 180) % 360) + 360) % 360) - 180;
      out[p] = `${fmt(v)}° is more than half a turn: the ${what} would stand as at ${fmt(same)}°; is that what you meant?`;
    }
  }
  const rtol = num("/direct/rtol");
  if (rtol !== undefined && rtol > 0 && rtol < 1e-12)
    out["/direct/rtol"] = `rtol ${fmt(rtol, 2)} is below what double precision can meet (about 1e-12): the integrator takes tiny steps or gives up`;
  else if (rtol !== undefined && rtol > 1e-2)
    out["/direct/rtol"] = `rtol ${fmt(rtol, 2)} is loose: the cross-check says little above 1e-2`;
  const velocity = getAt(request, "/initial/velocity") ?? {};
  const displacement = getAt(request, "/initial/displacement") ?? {};
  const moving = [velocity, displacement].some(
    (o) => o && typeof o === "object" && Object.values(o).some((v) => typeof v === "number" && v !== 0),
  );
  if (!moving)
    out["/initial/velocity/theta3"] =
      "no initial disturbance: with every initial rate and displacement zero the machine stays at rest (paper: −2 rad/s)";
  const tEnd = num("/sampling/t_end_s");
  const dt = num("/sampling/interval_s");
  if (tEnd > 0 && dt > 0 && tEnd / dt > 200_000)
    out["/sampling/interval_s"] = `${fmt(Math.floor(tEnd / dt) + 1, 3)} samples: a large run (tens of MB to stream and draw)`;
  const eRo = num("/model/support/reaction_modulus_n_per_m3");
  if (eRo !== undefined && eRo > 0 && (eRo < 1e6 || eRo > 5e9))
    out["/model/support/reaction_modulus_n_per_m3"] = `${fmt(eRo / 1e6)} MN/m³ is outside the soils tabulated (about 1–5000 MN/m³)`;
  return out;
}

// ---------------------------------------------------------------- sharing

/** The request as a URL fragment (`#r=` base64url of the UTF-8 JSON), and back. */
export function encodeRequest(request) {
  const bytes = new TextEncoder().encode(JSON.stringify(request));
  let bin = "";
  for (const b of bytes) bin += String.fromCharCode(b);
  return btoa(bin).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

export function decodeRequest(text) {
  const b64 = text.replace(/-/g, "+").replace(/_/g, "/");
  const bin = atob(b64 + "=".repeat((4 - (b64.length % 4)) % 4));
  const bytes = Uint8Array.from(bin, (c) => c.charCodeAt(0));
  return JSON.parse(new TextDecoder().decode(bytes));
}

// ---------------------------------------------------------------- sweeps

/**
 * Where a swept payload sits, and what the page says about it: the request's own point
 * mass keeps its point; otherwise the bucket's mass centre (members/4 t_m).
 */
export function payloadPoint(request) {
  const model = request?.model ?? {};
  const own = model.payload?.point_mass;
  if (own && Array.isArray(own.at_m)) return { at: own.at_m.slice(), from: "the request's payload point" };
  const t = model.members?.[4]?.t_m;
  const at = Array.isArray(t) ? t.slice() : [0, 0];
  const replaced = model.payload?.loaded_bucket ? "; the request's loaded bucket is replaced by the empty bucket" : "";
  return { at, from: `the bucket's mass centre${replaced}` };
}

/** The `/model/payload` of each case: null at 0 kg, else a point mass at `at`. */
export function payloadValues(masses, at) {
  return masses.map((m) => (m > 0 ? { point_mass: { mass_kg: m, at_m: at.slice() } } : null));
}

/** The payload mass of a case's `/model/payload` value [kg]. */
export const payloadMass = (v) => (v && v.point_mass ? Number(v.point_mass.mass_kg) : 0);

/** `steps` evenly spaced values from `from` to `to`, both included (as the service spaces them). */
export function spaced(from, to, steps) {
  return Array.from({ length: steps }, (_, i) => (steps === 1 ? from : from + ((to - from) * i) / (steps - 1)));
}
