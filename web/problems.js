// Problems (RFC 9457) the service answers with: each error at the field it names, in the
// field's units and words; the rest listed under the JSON editor. Live validation as the
// user edits asks `POST /v1/validate?report=body`, which answers 200 with the problem in
// the body, so that the browser's console does not log every refusal as a failed load.

import { getAt, partitionErrors, fieldMessage } from "./lib.js";
import { $, el, hook, showAlert } from "./dom.js";
import { state } from "./state.js";
import { inputs, visiblePointers, revealInEditor } from "./form.js";

export function setFieldError(pointer, message) {
  const { input, error } = inputs.get(pointer);
  if (message) {
    input.setAttribute("aria-invalid", "true");
    error.textContent = message;
    error.hidden = false;
  } else {
    input.removeAttribute("aria-invalid");
    error.textContent = "";
    error.hidden = true;
  }
}

export function clearProblems() {
  for (const pointer of inputs.keys()) setFieldError(pointer, null);
  $("problem").hidden = true;
  $("problem-list").replaceChildren();
  hook.problem = null;
  if ($("run-alert").dataset.kind === "refused") showAlert("");
}

/**
 * Where a problem's errors go: `atField` (pointer -> messages in the form's units) and
 * `elsewhere`. An error on a member that holds form fields (`/sampling`: too many samples)
 * is shown at each of those fields as well as listed.
 */
export function placeErrors(problem) {
  const visible = visiblePointers();
  const { atField, elsewhere } = partitionErrors(problem, visible);
  const shown = new Map();
  for (const [pointer, details] of atField) {
    const { field } = inputs.get(pointer);
    shown.set(
      pointer,
      details.map((d) => fieldMessage(d, field, getAt(state.request ?? {}, pointer))),
    );
  }
  for (const e of elsewhere) {
    const p = e.pointer ?? "";
    if (!p) continue;
    const under = [...visible].filter((v) => v.startsWith(`${p}/`));
    if (!under.length || under.length > 3) continue;
    for (const v of under) {
      const { field } = inputs.get(v);
      if (!shown.has(v)) shown.set(v, []);
      shown.get(v).push(fieldMessage(e.detail, field, undefined));
    }
  }
  return { atField: shown, elsewhere };
}

/** Put each error next to the field it names; the rest in a list under the editor. */
export function showProblem(problem, { focus = false } = {}) {
  for (const pointer of inputs.keys()) setFieldError(pointer, null);
  $("problem-list").replaceChildren();
  hook.problem = problem;
  const { atField, elsewhere } = placeErrors(problem);
  for (const [pointer, details] of atField) setFieldError(pointer, details.join("; "));
  const list = $("problem-list");
  for (const e of elsewhere) {
    const pointer = e.pointer ?? "";
    const item = el(
      "li",
      { "data-pointer": pointer },
      pointer ? el("code", { text: pointer }) : null,
      pointer ? ": " : "",
      e.detail ?? "",
    );
    if (pointer) {
      const b = el("button", { type: "button", class: "link", text: "show in JSON" });
      b.addEventListener("click", () => revealInEditor(pointer));
      item.append(" ", b);
    }
    list.append(item);
  }
  if (atField.size > 0) {
    list.append(
      el("li", {
        class: "hint",
        text: `${atField.size === 1 ? "One error is" : `${atField.size} errors are`} shown at ${atField.size === 1 ? "its field" : "their fields"} in the form above.`,
      }),
    );
  }
  $("problem-title").textContent = `${problem.title ?? "Request refused"}${problem.status ? ` (${problem.status})` : ""}`;
  $("problem-detail").textContent = problem.errors?.length || !problem.detail ? "" : problem.detail;
  $("problem").hidden = false;
  if (elsewhere.length || problem.line) $("json-details").open = true;
  if (problem.line && problem.column) {
    const text = $("editor").value;
    const lines = text.split("\n");
    const offset = lines.slice(0, problem.line - 1).reduce((a, l) => a + l.length + 1, 0) + problem.column - 1;
    $("editor").setSelectionRange(offset, offset);
  }
  if (focus) {
    const first = [...atField.keys()][0];
    if (first) inputs.get(first).input.focus();
    else if (elsewhere.length) list.querySelector("button")?.focus();
  }
  return { atField: atField.size, elsewhere: elsewhere.length };
}

/** Where the alert should send the reader for a problem's errors. */
export function whereErrorsAre({ atField, elsewhere }) {
  if (atField && elsewhere) return "See the errors at the form and under the JSON editor.";
  if (atField) return `See the ${atField === 1 ? "error" : "errors"} at the form.`;
  if (elsewhere) return `See the ${elsewhere === 1 ? "error" : "errors"} under the JSON editor.`;
  return "";
}

export async function problemOf(res) {
  const type = res.headers.get("content-type") ?? "";
  const text = await res.text();
  if (type.includes("json")) {
    try {
      return JSON.parse(text);
    } catch {
      /* fall through */
    }
  }
  return { title: `HTTP ${res.status}`, status: res.status, detail: text.slice(0, 500), errors: [] };
}

// Live validation: after an edit settles.
let validateTimer = 0;
let validateSeq = 0;

export function scheduleValidate() {
  clearTimeout(validateTimer);
  validateTimer = setTimeout(validate, 600);
}

export function cancelValidate() {
  clearTimeout(validateTimer);
  validateSeq++;
}

async function validate() {
  if (!state.request || state.abort) return;
  const seq = ++validateSeq;
  try {
    const res = await fetch("/v1/validate?report=body", {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/json" },
      body: JSON.stringify(state.request),
    });
    if (seq !== validateSeq) return;
    if (res.status === 200) {
      const report = await res.json();
      if (seq !== validateSeq) return;
      if (report.valid) clearProblems();
      else showProblem(report.problem);
    } else if (res.status === 204) clearProblems();
  } catch {
    /* the service is unreachable: the run will say so */
  }
}
