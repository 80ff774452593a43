// The form's fields and the JSON pointer each one edits in the run request: the one
// place that knows the request's field names. Everything else finds fields through it.
//
// scale: display value = JSON value × scale (e.g. Pa -> GPa is 1e-9).
// oil:   the field belongs to one way of giving the oil (see OIL below); hidden otherwise.

export const FIELDS = [
  {
    id: "oil-temperature",
    group: "oil",
    oil: "temperature",
    label: "Oil temperature",
    unit: "°C",
    pointer: "/model/oil/temperature_c",
    scale: 1,
    step: "1",
    hint: "E_u and η follow from the oil grade (valid 60–100 °C)",
  },
  {
    id: "oil-bulk-modulus",
    group: "oil",
    oil: "given",
    label: "Bulk modulus E_u",
    unit: "GPa",
    pointer: "/model/oil/bulk_modulus_pa",
    scale: 1e-9,
    step: "0.01",
  },
  {
    id: "oil-viscosity",
    group: "oil",
    oil: "given",
    label: "Dynamic viscosity η",
    unit: "mPa·s",
    pointer: "/model/oil/viscosity_pa_s",
    scale: 1e3,
    step: "0.1",
  },
  {
    id: "ground-modulus",
    group: "machine",
    label: "Ground modulus E_ro",
    unit: "MN/m³",
    pointer: "/model/support/reaction_modulus_n_per_m3",
    scale: 1e-6,
    step: "any",
    hint: "paper: 550 (compacted gravel); dense sand 64–128",
  },
  {
    id: "pose-theta3",
    group: "machine",
    label: "Boom angle θ3o",
    unit: "°",
    pointer: "/model/pose_deg/theta3",
    scale: 1,
    step: "any",
  },
  {
    id: "pose-theta4",
    group: "machine",
    label: "Stick angle θ4o",
    unit: "°",
    pointer: "/model/pose_deg/theta4",
    scale: 1,
    step: "any",
  },
  {
    id: "pose-theta5",
    group: "machine",
    label: "Bucket angle θ5o",
    unit: "°",
    pointer: "/model/pose_deg/theta5",
    scale: 1,
    step: "any",
  },
  {
    id: "initial-theta3-rate",
    group: "run",
    label: "Initial boom rate θ̇3",
    unit: "rad/s",
    pointer: "/initial/velocity/theta3",
    scale: 1,
    step: "any",
    hint: "paper: −2 rad/s (a sudden stop of the boom)",
  },
  {
    id: "t-end",
    group: "run",
    label: "Span t_end",
    unit: "s",
    pointer: "/sampling/t_end_s",
    scale: 1,
    step: "any",
  },
  {
    id: "interval",
    group: "run",
    label: "Sample interval Δt",
    unit: "s",
    pointer: "/sampling/interval_s",
    scale: 1,
    step: "any",
  },
  {
    id: "direct-method",
    group: "run",
    label: "Direct method",
    unit: "",
    pointer: "/direct/method",
    options: [
      ["bdf", "BDF (variable order)"],
      ["tr-bdf2", "TR-BDF2"],
      ["esdirk34", "ESDIRK34"],
      ["generalized-alpha", "Generalized-α"],
      ["none", "none (exact only)"],
    ],
  },
  {
    id: "nonlinear",
    group: "run",
    label: "Nonlinear model",
    unit: "",
    pointer: "/nonlinear",
    toggle: {},
    hint: "lift-off, rocking and tipping (docs/model.md §10); a few seconds more",
  },
  {
    id: "direct-rtol",
    group: "run",
    label: "Relative tolerance rtol",
    unit: "–",
    pointer: "/direct/rtol",
    scale: 1,
    step: "any",
  },
];

// How the oil can be given (src/model/oil.rs): a temperature with a grade, from which
// E_u and η are derived, or E_u and η directly (directly given numbers win, so a request
// with both is shown as "given"). `convert` builds the oil object for the other way from
// what is known: the E_u and η the last run reported, or the grade it had.
export const OIL = {
  pointer: "/model/oil",
  ways: [
    { value: "temperature", label: "temperature and grade" },
    { value: "given", label: "E_u and η directly" },
  ],
  detect(oil) {
    if (!oil || typeof oil !== "object") return "temperature";
    return "bulk_modulus_pa" in oil || "viscosity_pa_s" in oil ? "given" : "temperature";
  },
  convert(oil, way, known) {
    const rest = { ...oil };
    for (const k of ["grade", "nu40_cst", "nu100_cst", "temperature_c", "bulk_modulus_pa", "viscosity_pa_s"]) {
      delete rest[k];
    }
    if (way === "temperature") {
      const derived = known.nu40_cst !== undefined && known.nu100_cst !== undefined;
      return {
        ...rest,
        ...(derived ? { nu40_cst: known.nu40_cst, nu100_cst: known.nu100_cst } : { grade: known.grade ?? "VG46" }),
        temperature_c: known.temperature_c ?? 80,
      };
    }
    return {
      ...rest,
      bulk_modulus_pa: known.bulk_modulus_pa ?? 1.4e9,
      viscosity_pa_s: known.viscosity_pa_s ?? 0.0093,
    };
  },
};

// What the coordinates are, for plot choices and captions (docs/model.md §1).
export const COORDINATE_NAMES = {
  theta0: "θ0: vertical displacement of the undercarriage",
  theta1: "θ1: rotation of the undercarriage",
  theta2: "θ2: slew of the platform",
  theta3: "θ3: boom angle",
  theta4: "θ4: stick angle",
  theta5: "θ5: bucket angle",
  x1: "x1: horizontal displacement of the undercarriage",
};

// The coordinate plots and what each shows first (any coordinate can be chosen).
export const PLOTTED = ["theta0", "theta1", "theta3", "theta4"];

// The reactions plot: which track(s).
export const REACTIONS = [
  ["far", "far track"],
  ["near", "near track"],
  ["both", "both tracks"],
];

// The comparison of the form's machine at two oil temperatures (paper Table 1).
export const DEFAULT_EXAMPLE = "excavator-16t-80c";
export const COMPARE_TEMPERATURES = [80, 90];
