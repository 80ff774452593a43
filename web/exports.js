// What leaves the page: the NDJSON and CSV of every run shown, the request, the curl
// command, a link that reproduces the run, plots as PNG or SVG; and what comes in: a
// request file (picker or drag-and-drop).

import { samplesCsv, prettyJson, encodeRequest, decodeRequest } from "./lib.js";
import { $, el, hook } from "./dom.js";
import { state, shownRuns } from "./state.js";

export function download(name, type, data) {
  const url = URL.createObjectURL(data instanceof Blob ? data : new Blob([data], { type }));
  const a = el("a", { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

const fileLabel = (runs) =>
  runs
    .map((r) => r.label.replace(/[^A-Za-z0-9.-]+/g, "-").replace(/^-|-$/g, ""))
    .join("_vs_") || "run";

/** The runs an export holds: every run shown. */
const exported = () => shownRuns().filter((r) => r.lines.length);

/** The streams as received, one run after the other (a Blob of the bytes the worker passed on). */
export function ndjsonBlob(runs) {
  const parts = [];
  for (const r of runs) for (const l of r.lines) parts.push(typeof l === "string" ? `${l}\n` : l);
  return new Blob(parts, { type: "application/x-ndjson" });
}

export const ndjsonText = (runs) => ndjsonBlob(runs).text();

export function csvText(runs) {
  return samplesCsv(
    runs.map((r) => ({
      label: r.label,
      coordinates: r.coordinates,
      units: r.units,
      t: r.t,
      exact: r.exactRows.toArray(),
      direct: r.hasDirect ? r.directRows.toArray() : [],
      nonlinear: r.hasNonlinear ? r.nonlinearRows.toArray() : [],
      far: r.far,
      near: r.near,
      nlFar: r.hasNonlinear ? r.nlFar : [],
      nlNear: r.hasNonlinear ? r.nlNear : [],
      nlLift: r.hasNonlinear ? r.nlLift : [],
    })),
  );
}

export function onDownloadNdjson() {
  const runs = exported();
  if (runs.length) download(`excavator-run-${fileLabel(runs)}.ndjson`, "application/x-ndjson", ndjsonBlob(runs));
}

export function onDownloadCsv() {
  const runs = exported();
  if (runs.length) download(`excavator-run-${fileLabel(runs)}.csv`, "text/csv", csvText(runs));
}

export function onDownloadRequest() {
  const text = state.request ? prettyJson(state.request) + "\n" : $("editor").value;
  download("request.json", "application/json", text);
}

export async function onCopyCurl() {
  const cmd = $("curl").textContent;
  try {
    await navigator.clipboard.writeText(cmd);
    $("copy-status").textContent = "Copied to the clipboard.";
  } catch {
    const range = document.createRange();
    range.selectNodeContents($("curl"));
    const sel = window.getSelection();
    sel.removeAllRanges();
    sel.addRange(range);
    $("copy-status").textContent = "Selected: press Ctrl+C (⌘C) to copy.";
  }
}

// ------------------------------------------------------------------ sharing

/** A link to this page that loads the request (`#r=…`, base64url of the JSON). */
export function shareLink(request) {
  return `${location.origin}${location.pathname}#r=${encodeRequest(request)}`;
}

/** The request a link carries, or null. */
export function requestFromLink() {
  const m = /^#r=([A-Za-z0-9_-]+)$/.exec(location.hash);
  if (!m) return null;
  try {
    const v = decodeRequest(m[1]);
    return v && typeof v === "object" && !Array.isArray(v) ? v : null;
  } catch {
    return null;
  }
}

export async function onShare() {
  if (!state.request) return;
  const link = shareLink(state.request);
  history.replaceState(null, "", link);
  $("share-link").value = link;
  $("share-link").hidden = false;
  hook.shareLink = link;
  try {
    await navigator.clipboard.writeText(link);
    $("copy-status").textContent = "Link copied: it opens this page with this request.";
  } catch {
    $("share-link").select();
    $("copy-status").textContent = "Link selected: press Ctrl+C (⌘C) to copy.";
  }
}

// ------------------------------------------------------------------ upload

/** Read a request file; `accept(request)` gets it when it is a JSON object. */
export async function readRequestFile(file, accept, fail) {
  try {
    const v = JSON.parse(await file.text());
    if (v === null || typeof v !== "object" || Array.isArray(v)) throw new Error("the file must hold a JSON object");
    accept(v, file.name);
  } catch (err) {
    fail(`${file.name}: ${err.message}`);
  }
}

export function wireUpload(accept, fail) {
  const picker = $("upload");
  picker.addEventListener("change", () => {
    if (picker.files?.[0]) readRequestFile(picker.files[0], accept, fail);
    picker.value = "";
  });
  const zone = document.body;
  zone.addEventListener("dragover", (e) => {
    if (![...(e.dataTransfer?.types ?? [])].includes("Files")) return;
    e.preventDefault();
    document.body.classList.add("dropping");
  });
  zone.addEventListener("dragleave", (e) => {
    if (e.target === document.body || !document.body.contains(e.relatedTarget)) document.body.classList.remove("dropping");
  });
  zone.addEventListener("drop", (e) => {
    const file = e.dataTransfer?.files?.[0];
    document.body.classList.remove("dropping");
    if (!file) return;
    e.preventDefault();
    readRequestFile(file, accept, fail);
  });
}

// ------------------------------------------------------------------ plots as images

/** A plot as PNG: uPlot's canvas on white, with its title and legend text. */
export function plotPng(plot, name) {
  const u = plot.chart;
  if (!u) return;
  const src = u.ctx.canvas;
  const legend = [...u.root.querySelectorAll(".u-legend .u-series")]
    .filter((s) => !s.classList.contains("u-off"))
    .map((s) => s.querySelector(".u-label")?.textContent ?? "")
    .filter(Boolean);
  const pad = 28;
  const canvas = document.createElement("canvas");
  canvas.width = src.width;
  canvas.height = src.height + pad * 2;
  const ctx = canvas.getContext("2d");
  ctx.fillStyle = "#fff";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = "#1b1f24";
  ctx.font = `${Math.round(14 * devicePixelRatio)}px sans-serif`;
  ctx.fillText(plot.title, 8, pad * 0.7);
  ctx.drawImage(src, 0, pad);
  ctx.font = `${Math.round(11 * devicePixelRatio)}px sans-serif`;
  ctx.fillText(legend.slice(1).join("   "), 8, src.height + pad * 1.6);
  canvas.toBlob((blob) => download(`${name}.png`, "image/png", blob), "image/png");
}

/** A plot as SVG, drawn from its data (vector lines, axes with ticks, the legend). */
export function plotSvg(plot) {
  const u = plot.chart;
  if (!u) return "";
  const W = 720;
  const H = 360;
  const m = { l: 70, r: 16, t: 30, b: 70 };
  const [x0, x1] = [u.scales.x.min, u.scales.x.max];
  const ys = u.series.slice(1).map((s) => s.scale ?? "y");
  const [y0, y1] = [u.scales[ys[0] ?? "y"].min, u.scales[ys[0] ?? "y"].max];
  const X = (x) => m.l + ((x - x0) / (x1 - x0 || 1)) * (W - m.l - m.r);
  const Y = (y) => H - m.b - ((y - y0) / (y1 - y0 || 1)) * (H - m.t - m.b);
  const esc = (s) => String(s).replace(/&/g, "&amp;").replace(/</g, "&lt;");
  const parts = [
    `<svg xmlns="http://www.w3.org/2000/svg" width="${W}" height="${H}" viewBox="0 0 ${W} ${H}" font-family="sans-serif" font-size="11">`,
    `<rect width="${W}" height="${H}" fill="#fff"/>`,
    `<text x="${m.l}" y="18" font-size="14" font-weight="600">${esc(plot.title)}</text>`,
    `<rect x="${m.l}" y="${m.t}" width="${W - m.l - m.r}" height="${H - m.t - m.b}" fill="none" stroke="#8a96a3"/>`,
  ];
  const ticks = (a, b, n) => {
    const step = 10 ** Math.floor(Math.log10((b - a) / n || 1));
    const k = [1, 2, 5, 10].find((f) => (b - a) / (f * step) <= n) ?? 10;
    const s = k * step;
    const out = [];
    for (let v = Math.ceil(a / s) * s; v <= b + 1e-12 * s; v += s) out.push(Number(v.toPrecision(12)));
    return out;
  };
  for (const v of ticks(x0, x1, 8))
    parts.push(`<text x="${X(v)}" y="${H - m.b + 14}" text-anchor="middle">${v}</text>`);
  for (const v of ticks(y0, y1, 6))
    parts.push(`<text x="${m.l - 6}" y="${Y(v) + 4}" text-anchor="end">${v}</text>`);
  parts.push(`<text x="${(m.l + W - m.r) / 2}" y="${H - m.b + 30}" text-anchor="middle">t [s]</text>`);
  parts.push(`<text transform="translate(14 ${(m.t + H - m.b) / 2}) rotate(-90)" text-anchor="middle">${esc(plot.yLabel)}</text>`);
  const xs = u.data[0];
  let legendX = m.l;
  u.series.slice(1).forEach((s, k) => {
    if (s.show === false) return;
    const ysData = u.data[k + 1];
    let d = "";
    let pen = false;
    for (let i = 0; i < xs.length; i++) {
      const y = ysData[i];
      if (y == null || xs[i] < x0 || xs[i] > x1) {
        pen = pen && y != null;
        continue;
      }
      d += `${pen ? "L" : "M"}${X(xs[i]).toFixed(1)} ${Y(Math.min(Math.max(y, y0), y1)).toFixed(1)}`;
      pen = true;
    }
    const stroke = typeof s.stroke === "function" ? s.stroke(u, k + 1) : s.stroke;
    const dash = s.dash ? ` stroke-dasharray="${s.dash.join(" ")}"` : "";
    parts.push(`<path d="${d}" fill="none" stroke="${stroke}" stroke-width="${s.width ?? 1}"${dash}/>`);
    const ly = H - 18;
    parts.push(`<line x1="${legendX}" y1="${ly}" x2="${legendX + 18}" y2="${ly}" stroke="${stroke}" stroke-width="2"${dash}/>`);
    parts.push(`<text x="${legendX + 22}" y="${ly + 4}">${esc(s.label)}</text>`);
    legendX += 30 + 6.2 * String(s.label).length;
  });
  parts.push("</svg>");
  return parts.join("\n");
}
