// The form and the JSON editor over one run request (the editor's text is the source of
// truth; the form edits it by JSON pointer, fields.js says which), the warnings at fields
// whose values the service accepts but an engineer most likely did not mean, and keeping
// the edits across a reload (localStorage).

import { FIELDS, OIL } from "./fields.js";
import { getAt, setAt, deleteAt, inputValue, locatePointer, parseError, prettyJson, plausibility } from "./lib.js";
import { $, el, hook } from "./dom.js";
import { state } from "./state.js";
import { scheduleValidate, setFieldError } from "./problems.js";

export const inputs = new Map(); // pointer -> {field, input, error, warning, wrap}

const STORE_KEY = "excavator-dyn.request";

export function buildForm() {
  for (const f of FIELDS) {
    const id = `f-${f.id}`;
    const errorId = `${id}-error`;
    const warningId = `${id}-warning`;
    const hintId = f.hint ? `${id}-hint` : null;
    const label = el(
      "label",
      { for: id },
      f.label,
      f.unit ? el("span", { class: "unit", text: ` [${f.unit}]` }) : null,
    );
    let input;
    if (f.options) {
      input = el("select", { id, name: f.id });
      for (const [value, text] of f.options) input.append(el("option", { value, text }));
    } else if (f.toggle) {
      input = el("input", { id, name: f.id, type: "checkbox" });
    } else {
      input = el("input", {
        id,
        name: f.id,
        type: "text",
        inputmode: "decimal",
        autocomplete: "off",
        spellcheck: "false",
      });
    }
    input.dataset.pointer = f.pointer;
    input.setAttribute("aria-describedby", [hintId, warningId, errorId].filter(Boolean).join(" "));
    const error = el("p", { id: errorId, class: "field-error", hidden: true });
    const warning = el("p", { id: warningId, class: "field-warning", hidden: true });
    const wrap = el(
      "div",
      { class: `field${f.toggle ? " toggle" : ""}`, "data-pointer": f.pointer },
      f.toggle ? el("span", { class: "check" }, input, label) : label,
      f.toggle ? null : input,
      hintId ? el("p", { id: hintId, class: "hint", text: f.hint }) : null,
      warning,
      error,
    );
    document.querySelector(`.fields[data-group="${f.group}"]`).append(wrap);
    inputs.set(f.pointer, { field: f, input, error, warning, wrap });
    input.addEventListener(f.options || f.toggle ? "change" : "input", () => onFieldInput(f.pointer));
  }
  const way = $("oil-way");
  way.setAttribute("role", "radiogroup");
  way.setAttribute("aria-labelledby", "oil-way-label");
  for (const w of OIL.ways) {
    const id = `oil-way-${w.value}`;
    const radio = el("input", { type: "radio", name: "oil-way", id, value: w.value });
    radio.addEventListener("change", () => onOilWay(w.value));
    way.append(el("span", { class: "radio" }, radio, el("label", { for: id, text: w.label })));
  }
  $("editor").addEventListener("input", onEditorInput);
}

export function oilWay(request) {
  return OIL.detect(getAt(request, OIL.pointer));
}

/** The pointers of the fields shown now (the other way of giving oil is hidden). */
export function visiblePointers() {
  return new Set([...inputs.entries()].filter(([, v]) => !v.wrap.hidden).map(([pointer]) => pointer));
}

/** Show the request's values in the form. */
export function fillForm() {
  const req = state.request;
  if (!req) return;
  const way = oilWay(req);
  for (const r of document.querySelectorAll('input[name="oil-way"]')) r.checked = r.value === way;
  for (const { field, input, wrap } of inputs.values()) {
    wrap.hidden = field.oil !== undefined && field.oil !== way;
    if (field.toggle) {
      input.checked = getAt(req, field.pointer) !== undefined;
      continue;
    }
    if (document.activeElement === input) continue; // do not fight the typist
    const v = getAt(req, field.pointer);
    if (field.options) {
      if (typeof v === "string") input.value = v;
    } else {
      input.value = typeof v === "number" ? inputValue(v * (field.scale ?? 1)) : "";
    }
  }
  showWarnings();
}

/** Warnings at the fields (lib.js plausibility): never a refusal, only a remark. */
export function showWarnings() {
  const warnings = state.request ? plausibility(state.request) : {};
  hook.warnings = warnings;
  for (const [pointer, { warning, input }] of inputs) {
    const text = warnings[pointer];
    warning.textContent = text ? text : "";
    warning.hidden = !text;
    input.classList.toggle("warned", Boolean(text));
  }
}

/** The editor's text follows the request; the edit is kept for the next visit. */
export function writeEditor() {
  $("editor").value = prettyJson(state.request);
  setEditorStatus("");
  remember();
}

export function remember() {
  try {
    localStorage.setItem(STORE_KEY, $("editor").value);
  } catch {
    /* storage full or disabled: the edit is only lost on reload */
  }
}

/** The request kept from the last visit, or null. */
export function remembered() {
  try {
    const text = localStorage.getItem(STORE_KEY);
    if (!text) return null;
    const v = JSON.parse(text);
    return v && typeof v === "object" && !Array.isArray(v) ? v : null;
  } catch {
    return null;
  }
}

export function forget() {
  try {
    localStorage.removeItem(STORE_KEY);
  } catch {
    /* nothing kept */
  }
}

function parseNumber(text) {
  const t = text.trim().replace(/\u2212/g, "-").replace(/,/g, ".");
  if (t === "") return { empty: true };
  const v = Number(t);
  return Number.isFinite(v) ? { value: v } : { error: "enter a number, e.g. 80 or 1e-8" };
}

function onFieldInput(pointer) {
  const { field, input } = inputs.get(pointer);
  if (!state.request) {
    setFieldError(pointer, "fix the JSON below first: the form edits it");
    return;
  }
  if (field.options) {
    setAt(state.request, pointer, input.value);
  } else if (field.toggle) {
    if (input.checked) setAt(state.request, pointer, structuredClone(field.toggle));
    else deleteAt(state.request, pointer);
  } else {
    const n = parseNumber(input.value);
    if (n.error) {
      setFieldError(pointer, n.error);
      return;
    }
    if (n.empty) deleteAt(state.request, pointer);
    else setAt(state.request, pointer, Number((n.value / (field.scale ?? 1)).toPrecision(12)));
  }
  setFieldError(pointer, null);
  writeEditor();
  showWarnings();
  scheduleValidate();
}

function onOilWay(way) {
  if (!state.request) return;
  const oil = getAt(state.request, OIL.pointer) ?? {};
  const known = { ...state.lastOil, ...state.oilMemory, ...oil };
  state.oilMemory = { ...state.oilMemory, ...oil };
  setAt(state.request, OIL.pointer, OIL.convert(oil, way, known));
  writeEditor();
  fillForm();
  scheduleValidate();
}

// ------------------------------------------------------------------ the JSON editor

export let editorTimer = 0;

export function setEditorStatus(text, invalid = false) {
  $("editor-status").textContent = text;
  $("editor-status").classList.toggle("bad", invalid);
  $("editor").setAttribute("aria-invalid", invalid ? "true" : "false");
}

/** Parse the editor; true when it holds a JSON object (state.request updated). */
export function syncFromEditor() {
  clearTimeout(editorTimer);
  const text = $("editor").value;
  try {
    const v = JSON.parse(text);
    if (v === null || typeof v !== "object" || Array.isArray(v)) {
      setEditorStatus("The request must be a JSON object.", true);
      state.request = null;
      return false;
    }
    state.request = v;
    setEditorStatus("");
    fillForm();
    return true;
  } catch (err) {
    state.request = null;
    setEditorStatus(`Not valid JSON — ${parseError(text, err).message}`, true);
    return false;
  }
}

function onEditorInput() {
  clearTimeout(editorTimer);
  remember();
  editorTimer = setTimeout(() => {
    if (syncFromEditor()) scheduleValidate();
  }, 250);
}

/** Put a whole request into the editor and the form (an upload, a shared link, an example). */
export function setRequest(request) {
  state.request = request;
  writeEditor();
  fillForm();
}

/** Select the text of the value a pointer names, and bring it into view. */
export function revealInEditor(pointer) {
  const editor = $("editor");
  const loc = locatePointer(editor.value, pointer);
  $("json-details").open = true;
  editor.focus();
  if (!loc) return;
  editor.setSelectionRange(loc.start, loc.end);
  const line = editor.value.slice(0, loc.start).split("\n").length;
  const lineHeight = parseFloat(getComputedStyle(editor).lineHeight) || 18;
  editor.scrollTop = Math.max(0, (line - 4) * lineHeight);
}
