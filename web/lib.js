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
 * CSV of collected samples, SI units as streamed: t_s, then each coordinate's exact
 * value, then its direct value (when present), then the far-track reaction [N].
 */
export function samplesCsv({ coordinates, t, exact, direct, far }) {
  const hasDirect = direct.length > 0 && direct.some((d) => d !== null);
  const hasFar = far.some((f) => f !== null && f !== undefined);
  const head = ["t_s", ...coordinates.map((c) => `${c}_exact`)];
  if (hasDirect) head.push(...coordinates.map((c) => `${c}_direct`));
  if (hasFar) head.push("far_track_n");
  const rows = [head.join(",")];
  for (let k = 0; k < t.length; k++) {
    const row = [t[k], ...exact[k]];
    if (hasDirect) row.push(...(direct[k] ?? coordinates.map(() => "")));
    if (hasFar) row.push(far[k] ?? "");
    rows.push(row.join(","));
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
