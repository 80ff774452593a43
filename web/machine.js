// The machine drawn from the model's own geometry (kinematics.js, the chain of
// src/assembly/kinematics.rs) and moved by a run's samples: the linear exact solution
// with a stated exaggeration factor, the nonlinear solution as it is (the far track
// lifting, the machine tipping), or an undamped mode shape. A time slider and Play.

import { chainOf, drawing, peaks } from "./kinematics.js";
import { fmt } from "./lib.js";
import { $, el, svg, hook } from "./dom.js";
import { valueAt } from "./run.js";

const FACTORS = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000];
const rot = (phi, [x, z]) => [x * Math.cos(phi) - z * Math.sin(phi), x * Math.sin(phi) + z * Math.cos(phi)];
const add = (a, b) => [a[0] + b[0], a[1] + b[1]];
/** Text set only when it changes (no DOM mutation, no relayout, for the same words). */
const setText = (e, text) => {
  if (e.textContent !== text) e.textContent = text;
};

/** The largest factor from FACTORS that keeps a motion of `reach` metres under `target`. */
export function niceFactor(reach, target = 0.35) {
  if (!(reach > 0)) return 1;
  const want = target / reach;
  let best = 1;
  for (const f of FACTORS) if (f <= want) best = f;
  return best;
}

export class MachineView {
  constructor() {
    this.svg = $("machine-svg");
    this.slider = $("machine-time");
    this.source = $("machine-source");
    this.factorSelect = $("machine-factor");
    this.play = $("machine-play");
    this.readout = $("machine-readout");
    this.caption = $("machine-caption");
    this.run = null;
    this.request = null;
    this.chain = null;
    this.rest = null;
    this.index = 0;
    this.playing = false;
    this.followLive = true;
    this.modePhase = 0;
    this.lastTick = 0;
    this.drawTimes = [];
    this.slider.addEventListener("input", () => {
      this.followLive = Number(this.slider.value) >= Number(this.slider.max);
      this.index = Number(this.slider.value);
      this.render();
    });
    this.source.addEventListener("change", () => {
      this.modePhase = 0;
      this.render();
    });
    this.factorSelect.addEventListener("change", () => this.render());
    this.play.addEventListener("click", () => this.toggle());
  }

  /** A new request to draw (its machine at rest). */
  setRequest(request) {
    const model = request?.model;
    if (model === this.request) return;
    this.request = model;
    this.chain = chainOf(model);
    this.rest = this.chain ? drawing(this.chain, [0, 0, 0, 0, 0, 0]) : null;
    this.view = null;
    if (!this.run) this.render();
  }

  /** The run to animate (or null). */
  setRun(run) {
    if (run !== this.run) {
      this.run = run;
      this.index = 0;
      this.followLive = true;
      if (run?.request) this.setRequest(run.request);
    }
    this.update();
  }

  /** New samples or events: the slider grows; the view follows the last sample while live. */
  update() {
    const run = this.run;
    const n = run?.t.length ?? 0;
    this.slider.max = String(Math.max(0, n - 1));
    this.slider.disabled = n === 0;
    if (this.followLive && !this.playing) this.index = Math.max(0, n - 1);
    this.slider.value = String(this.index);
    this.fillSources();
    this.render();
  }

  fillSources() {
    const run = this.run;
    const want = [["linear", "linear exact solution"]];
    if (run?.hasNonlinear) want.push(["nonlinear", "nonlinear solution (true scale)"]);
    for (const [k, m] of (run?.modes?.normal ?? []).entries()) {
      // The slew (θ2) moves nothing in this plane: its modes are not drawn.
      if (!m.shape?.length || !(m.frequency_hz > 0) || m.dominant === "theta2") continue;
      want.push([`mode-${k}`, `mode ${k + 1}: ${fmt(m.frequency_hz, 3)} Hz, ${m.dominant}`]);
    }
    const key = want.map((w) => w[0]).join(",");
    if (key === this.sourcesKey) return;
    this.sourcesKey = key;
    const prev = this.source.value;
    this.source.replaceChildren(...want.map(([value, text]) => el("option", { value, text })));
    // A new run starts on its best view (the nonlinear solution when it has one).
    const fresh = this.sourcesRun !== run?.id || this.sourcesNonlinear !== Boolean(run?.hasNonlinear);
    this.sourcesRun = run?.id;
    this.sourcesNonlinear = Boolean(run?.hasNonlinear);
    const keep = !fresh && want.some((w) => w[0] === prev) ? prev : run?.hasNonlinear ? "nonlinear" : "linear";
    this.source.value = keep;
  }

  toggle() {
    this.playing = !this.playing;
    this.play.textContent = this.playing ? "Pause" : "Play";
    this.play.setAttribute("aria-pressed", this.playing ? "true" : "false");
    if (this.playing) {
      if (this.index >= Number(this.slider.max)) this.index = 0;
      this.lastTick = performance.now();
      requestAnimationFrame((t) => this.tick(t));
    }
  }

  tick(now) {
    if (!this.playing) return;
    const dt = Math.min(0.1, (now - this.lastTick) / 1000);
    this.lastTick = now;
    const src = this.source.value;
    if (src.startsWith("mode-")) this.modePhase += dt * 2 * Math.PI * 0.8; // 0.8 Hz on screen
    else if (this.run?.t.length) {
      // A quarter of real time: the oscillations are a few hertz.
      const t = (this.run.t[this.index] ?? 0) + dt * 0.25;
      let k = this.index;
      while (k + 1 < this.run.t.length && this.run.t[k + 1] <= t) k++;
      if (k === this.index && k + 1 >= this.run.t.length) {
        this.toggle();
        return;
      }
      this.index = k === this.index ? k + 1 : k;
      this.slider.value = String(this.index);
    }
    this.render();
    requestAnimationFrame((t) => this.tick(t));
  }

  /** q (6 values, SI deviations) and x1 at the current sample for the chosen source, unscaled. */
  state() {
    const run = this.run;
    const src = this.source.value || "linear";
    const q = [0, 0, 0, 0, 0, 0];
    let x1 = 0;
    const names = ["theta0", "theta1", "theta2", "theta3", "theta4", "theta5"];
    if (src.startsWith("mode-")) {
      const m = run?.modes?.normal?.[Number(src.slice(5))];
      const shape = m?.shape_by_coordinate ?? {};
      const s = Math.sin(this.modePhase);
      names.forEach((c, i) => (q[i] = (shape[c] ?? 0) * s));
      x1 = (shape.x1 ?? 0) * s;
      return { q, x1, kind: "mode", shape };
    }
    if (!run || !run.t.length) return { q, x1, kind: src };
    const k = Math.min(this.index, run.t.length - 1);
    // After the nonlinear integration ended (the machine lies over), its last state stays.
    let j = k;
    if (src === "nonlinear") while (j > 0 && !run.nonlinearRows.has(j)) j--;
    const row = src === "nonlinear" ? run.nonlinearRows.row(j) : run.exactRows.row(k);
    if (row) names.forEach((c, i) => (q[i] = row[run.coordinates.indexOf(c)] ?? 0));
    x1 = src === "nonlinear" ? (valueAt(run.nlX1, j) ?? 0) : run.coordinates.includes("x1") ? (row?.[run.coordinates.indexOf("x1")] ?? 0) : 0;
    return { q, x1, kind: src, t: run.t[k], k, j };
  }

  /** How far the tooth tip moves for a q (first order), to choose the exaggeration. */
  reach(q, x1 = 0, what = "all") {
    if (!this.chain) return 0;
    const d = drawing(this.chain, q, x1);
    const far = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
    const tracks = Math.max(far(d.far[0], this.rest.far[0]), far(d.near[1], this.rest.near[1]));
    return what === "tracks" ? tracks : Math.max(far(d.joints[5], this.rest.joints[5]), tracks);
  }

  /**
   * The exaggeration: {under, arm}, the undercarriage's (θ0, θ1, x1: the track motion,
   * millimetres) and the manipulator's (θ3 … θ5). "auto" makes each visible without
   * distorting the other; a number chosen applies to both.
   */
  factor(st) {
    const chosen = this.factorSelect.value;
    if (chosen !== "auto") return { under: Number(chosen), arm: Number(chosen) };
    if (st.kind === "nonlinear") return { under: 1, arm: 1 };
    if (st.kind === "mode") {
      const f = niceFactor(this.reach(st.q, st.x1), 0.5);
      return { under: f, arm: f };
    }
    const run = this.run;
    if (!run?.t.length) return { under: 1, arm: 1 };
    // The largest excursions of the run so far, kept up to date as samples arrive.
    if (this.autoRun !== run.id) {
      this.autoRun = run.id;
      this.autoDone = 0;
      this.autoPeak = { under: 0, arm: 0 };
    }
    if (this.autoDone < run.t.length) {
      // First-order bounds, constant time per sample: the tracks move by |θ0| + r|θ1| + |x1|
      // (r: the shoes' farthest edge from O1), the tooth tip by Σ |θi| |tip − Oi|.
      const at = (c) => run.coordinates.indexOf(c);
      const [i0, i1, i3, i4, i5, ix] = ["theta0", "theta1", "theta3", "theta4", "theta5", "x1"].map(at);
      const r = Math.hypot(this.chain.halfGauge + this.chain.shoeWidth / 2, this.chain.centreHeight);
      const j = this.rest.joints;
      const arm = (k) => Math.hypot(j[5][0] - j[k][0], j[5][1] - j[k][1]);
      const [l3, l4, l5] = [arm(2), arm(3), arm(4)];
      const rows = run.exactRows;
      const peak = peaks(this.autoPeak, rows.data, rows.width, this.autoDone, rows.length, [i0, i1, ix, i3, i4, i5], [1, r, 1, l3, l4, l5]);
      this.autoDone = rows.length;
      this.auto = { under: niceFactor(peak.under, 0.08), arm: niceFactor(peak.arm, 0.35) };
    }
    return this.auto;
  }

  describe(f) {
    return f.under === f.arm ? `motion × ${f.under}` : `undercarriage motion × ${f.under}, manipulator × ${f.arm}`;
  }

  render() {
    const t0 = performance.now();
    const chain = this.chain;
    if (!chain) {
      this.svg.replaceChildren(svg("text", { x: 10, y: 20, text: "Not an excavator model: nothing to draw." }));
      this.drawnSpecs = null;
      this.caption.textContent = "";
      return;
    }
    const st = this.state();
    const factor = this.factor(st);
    const q = st.q.map((v, i) => v * (i < 2 ? factor.under : factor.arm));
    const d = drawing(chain, q, st.x1 * factor.under);
    this.draw(d, st, factor);
    const ms = performance.now() - t0;
    this.drawTimes.push(ms);
    if (this.drawTimes.length > 200) this.drawTimes.shift();
    const lift = st.kind === "nonlinear" && st.j !== undefined ? (valueAt(this.run.nlLift, st.j) ?? 0) : null;
    const scale = this.describe(factor);
    const what =
      st.kind === "mode"
        ? `mode shape, amplitude × ${factor.arm} (mass-normalized)`
        : st.kind === "nonlinear"
          ? `nonlinear solution, ${scale}${factor.under === 1 && factor.arm === 1 ? " (true scale)" : ""}`
          : `linear exact solution, ${scale}`;
    const time = st.t !== undefined ? `t = ${fmt(st.t, 4)} s` : "at rest";
    setText(this.readout, st.kind === "mode" ? what : `${time}: ${what}`);
    setText(
      this.caption,
      `Side view across the tracks (X to the manipulator, Z up), drawn from the model's geometry; ${what}.` +
        (lift !== null ? ` Far track ${lift > 0 ? `${fmt(lift * 1000, 3)} mm above the ground` : "on the ground"}.` : ""),
    );
    hook.machine = {
      factor,
      source: st.kind,
      index: st.k ?? 0,
      t: st.t ?? null,
      farLiftM: lift,
      farShoeBottomZ: Math.min(d.far[0][1], d.far[1][1]),
      groundZ: d.groundZ,
      rest: this.rest,
      drawMsLast: ms,
      drawMsMax: Math.max(...this.drawTimes),
      drawMsMean: this.drawTimes.reduce((a, b) => a + b, 0) / this.drawTimes.length,
      renders: (hook.machine?.renders ?? 0) + 1,
    };
  }

  /** Fit the view box to the machine at rest (once per machine), metres, Z up. */
  viewBox() {
    if (this.view) return this.view;
    const r = this.rest;
    const pts = [...r.joints, ...r.near, ...r.far, ...r.cylinders.filter(Boolean).flatMap((c) => [c.base, c.rod])];
    const xs = pts.map((p) => p[0]);
    const zs = pts.map((p) => p[1]);
    const x0 = Math.min(...xs) - 1.2;
    const x1 = Math.max(...xs) + 1.2;
    const z0 = r.groundZ - 0.6;
    const z1 = Math.max(...zs) + 1.4;
    this.view = { x0, x1, z0, z1 };
    return this.view;
  }

  draw(d, st, factor) {
    const { x0, x1, z0, z1 } = this.viewBox();
    const P = (p) => `${p[0].toFixed(4)},${(-p[1]).toFixed(4)}`;
    // Element specs, put in the SVG by patch (the same elements each frame).
    const svg = (tag, attrs) => ({ tag, attrs });
    const line = (a, b, cls, extra = {}) => svg("line", { x1: a[0], y1: -a[1], x2: b[0], y2: -b[1], class: cls, ...extra });
    const poly = (pts, cls) => svg("polygon", { points: pts.map(P).join(" "), class: cls });
    const pin = (p, cls = "pin") => svg("circle", { cx: p[0], cy: -p[1], r: 0.07, class: cls });
    const chain = this.chain;
    const [o1, o2, o3, o4, o5, tip] = d.joints;
    const phi = d.angles;
    const g = [];
    // Ground and the tipping line.
    g.push(svg("rect", { x: x0, y: -d.groundZ, width: x1 - x0, height: 0.6, class: "ground" }));
    g.push(line([x0, d.groundZ], [x1, d.groundZ], "ground-line"));
    const edge = d.near[1];
    g.push(line([edge[0], d.groundZ - 0.5], [edge[0], z1 - 0.6], "tipping-line"));
    g.push(svg("text", { x: edge[0] + 0.08, y: -(d.groundZ - 0.35), class: "label", text: "tipping line" }));
    // Undercarriage (L1) between the shoes, and the shoes.
    const body = [
      [-chain.halfGauge, -chain.centreHeight + 0.45 * chain.centreHeight],
      [chain.halfGauge, -chain.centreHeight + 0.45 * chain.centreHeight],
      [chain.halfGauge * 0.8, chain.centreHeight * 0.6],
      [-chain.halfGauge * 0.8, chain.centreHeight * 0.6],
    ].map((p) => add(o1, rot(phi[0], p)));
    g.push(poly(body, "undercarriage"));
    g.push(poly(d.far, "shoe far"));
    g.push(poly(d.near, "shoe near"));
    g.push(svg("text", { x: d.far[0][0], y: -(d.far[3][1] + 0.12), class: "label", text: "far track" }));
    g.push(svg("text", { x: d.near[0][0], y: -(d.near[3][1] + 0.12), class: "label", text: "near track" }));
    // Platform (L2): from behind its mass centre (the counterweight) to the boom foot.
    const tl = chain.t[1];
    const s1 = chain.s[1];
    const house = [
      [Math.min(tl[0] - 0.6, -0.8), 0],
      [s1[0] + 0.35, 0],
      [s1[0] + 0.35, s1[1] + 0.45],
      [Math.min(tl[0] - 0.6, -0.8), Math.max(tl[1] + 0.5, s1[1] + 0.45)],
    ].map((p) => add(o2, rot(phi[1], p)));
    g.push(poly(house, "platform"));
    // Cylinders under the members they drive.
    for (const c of d.cylinders) {
      if (!c) continue;
      const mid = [c.base[0] + 0.55 * (c.rod[0] - c.base[0]), c.base[1] + 0.55 * (c.rod[1] - c.base[1])];
      g.push(line(c.base, mid, "cylinder-barrel"));
      g.push(line(mid, c.rod, "cylinder-rod"));
      if (c.linkage) {
        const [G, J, K] = c.linkage;
        g.push(line(G, J, "link"));
        g.push(line(J, K, "link"));
        g.push(pin(G), pin(K));
      }
      g.push(pin(c.base), pin(c.rod));
    }
    // Boom, stick, bucket.
    g.push(line(o3, o4, "member boom"));
    g.push(line(o4, o5, "member stick"));
    const bucketPin = d.cylinders[2]?.linkage?.[2];
    g.push(poly(bucketPin ? [o5, bucketPin, tip] : [o5, tip, add(o5, rot(phi[4], [0.3, 0.4]))], "bucket"));
    for (const p of [o2, o3, o4, o5]) g.push(pin(p));
    // The machine's mass centre.
    const mc = d.massCentre;
    g.push(svg("circle", { cx: mc[0], cy: -mc[1], r: 0.12, class: "mass-centre" }));
    g.push(line([mc[0], mc[1] - 0.18], [mc[0], mc[1] + 0.18], "mass-cross"));
    g.push(line([mc[0] - 0.18, mc[1]], [mc[0] + 0.18, mc[1]], "mass-cross"));
    if (st.kind !== "mode") {
      g.push(
        svg("text", {
          x: x0 + 0.15,
          y: -(z1 - 0.35),
          class: "label big",
          text: `${factor.under === factor.arm ? `× ${factor.under}` : `tracks × ${factor.under}, arm × ${factor.arm}`}${st.t !== undefined ? `   t = ${fmt(st.t, 4)} s` : ""}`,
        }),
      );
    }
    const box = `${x0} ${-z1} ${x1 - x0} ${z1 - z0}`;
    if (this.svg.getAttribute("viewBox") !== box) this.svg.setAttribute("viewBox", box);
    this.patch(g);
  }

  /**
   * Put the drawing's elements ([{tag, attrs}]) in the SVG. While they are the same
   * elements as last time (a run streaming, Play), only the attributes that changed are
   * set: no element is made or dropped per frame.
   */
  patch(specs) {
    const kids = this.svg.children;
    const same = this.drawnSpecs && kids.length === specs.length && specs.every((s, i) => kids[i].tagName === s.tag);
    if (!same) {
      this.svg.replaceChildren(...specs.map((s) => svg(s.tag, s.attrs)));
      this.drawnSpecs = specs.map((s) => s.attrs);
      return;
    }
    specs.forEach(({ attrs }, i) => {
      const e = kids[i];
      const prev = this.drawnSpecs[i];
      for (const [k, v] of Object.entries(attrs)) {
        if (prev[k] === v) continue;
        if (v === undefined || v === null || v === false) e.removeAttribute(k);
        else if (k === "text") e.textContent = v;
        else e.setAttribute(k, String(v));
      }
      for (const k of Object.keys(prev)) if (!(k in attrs)) e.removeAttribute(k);
      this.drawnSpecs[i] = attrs;
    });
  }
}
