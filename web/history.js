// The last runs, kept in localStorage (request, label, the headline numbers; never the
// samples): re-open one (run it again) or compare any two on the same axes.

import { fmt } from "./lib.js";
import { $, el, hook } from "./dom.js";

const KEY = "excavator-dyn.history";
const MAX = 12;

export class History {
  constructor({ reopen, compare }) {
    this.reopen = reopen;
    this.compare = compare;
    this.entries = this.load();
    $("history-compare").addEventListener("click", () => {
      const picked = this.picked();
      if (picked.length === 2) this.compare(picked[0], picked[1]);
    });
    $("history-clear").addEventListener("click", () => {
      this.entries = [];
      this.save();
      this.render();
    });
    this.render();
  }

  load() {
    try {
      const v = JSON.parse(localStorage.getItem(KEY) ?? "[]");
      return Array.isArray(v) ? v : [];
    } catch {
      return [];
    }
  }

  save() {
    try {
      localStorage.setItem(KEY, JSON.stringify(this.entries));
    } catch {
      // Full: keep the newer half.
      this.entries = this.entries.slice(0, Math.ceil(this.entries.length / 2));
      try {
        localStorage.setItem(KEY, JSON.stringify(this.entries));
      } catch {
        /* storage disabled */
      }
    }
  }

  /** Keep a finished run. */
  add(run) {
    if (!run.summary) return;
    const s = run.summary;
    this.entries.unshift({
      id: `${Date.now().toString(36)}-${run.id}`,
      at: new Date().toISOString(),
      label: run.label.replace(/^reference /, ""),
      request: run.request,
      hash: run.run?.request_hash ?? null,
      margin: s.stability?.margin ?? null,
      farMinN: s.stability?.far_track_min_n ?? null,
      dampingS: s.coordinates?.theta3?.damping_time_s ?? null,
      liftOff: s.nonlinear ? s.nonlinear.lift_off : (s.stability?.lift_off ?? null),
      tipped: s.nonlinear?.tipped ?? null,
    });
    this.entries = this.entries.slice(0, MAX);
    this.save();
    this.render();
  }

  picked() {
    return [...document.querySelectorAll('#history-list input[type="checkbox"]:checked')]
      .map((c) => this.entries.find((e) => e.id === c.value))
      .filter(Boolean);
  }

  replaceUrl() {
    history.replaceState(null, "", location.pathname);
  }

  render() {
    const list = $("history-list");
    hook.history = this.entries.map((e) => ({ id: e.id, label: e.label, hash: e.hash }));
    if (!this.entries.length) {
      list.replaceChildren(el("li", { class: "hint", text: "Finished runs are kept here (in this browser only)." }));
    } else {
      list.replaceChildren(
        ...this.entries.map((e, k) => {
          const id = `history-${k}`;
          const box = el("input", { type: "checkbox", id, value: e.id });
          box.addEventListener("change", () => this.updateButtons());
          const open = el("button", { type: "button", class: "small", text: "Re-open" });
          open.addEventListener("click", () => this.reopen(e));
          const time = new Date(e.at).toLocaleTimeString([], { hour: "2-digit", minute: "2-digit" });
          const facts = [
            e.margin != null ? `margin ${fmt(e.margin, 3)}` : null,
            e.dampingS != null ? `τ θ3 ${fmt(e.dampingS, 3)} s` : null,
            e.tipped ? "tips" : e.liftOff ? "lifts off" : null,
          ].filter(Boolean);
          return el(
            "li",
            { "data-id": e.id },
            el("span", { class: "check" }, box, el("label", { for: id, text: `${time} · ${e.label}` })),
            el("span", { class: "hint", text: facts.join(", ") }),
            open,
          );
        }),
      );
    }
    this.updateButtons();
  }

  updateButtons() {
    $("history-compare").disabled = this.picked().length !== 2;
    $("history-clear").disabled = !this.entries.length;
  }
}
