#!/usr/bin/env python3
"""Writes api/examples/measured-run-synthetic.csv (for `excavator-dyn measure`) and
measurement-request-synthetic.json (a `POST /v1/measurements` body with the same series): a SYNTHETIC
measured run (not a measurement) in the format of `excavator-dyn measure` and
`POST /v1/measurements`, for trying the reconstruction without an instrumented machine.

The signals are the linear model's own response of the default machine at 80 °C
(`excavator-dyn example`) to a boom rate theta3'(0) = -0.01 rad/s (small enough for the far
track to stay down), turned into the sensor channels of the paper's Table 2:

  c1       theta0 - a1 tan(theta1), the sensor's vertical displacement, a1 = 0.5 m [m]
  c2       theta2                                              [rad]
  c3..c5   c_i at the pose + i_ci * theta_i (first order)       [m]
  p31..p52 static chamber pressure + dp/dtheta * theta_i, plus 2 MPa return-line back
           pressure in the chambers that hold no load at rest  [MPa]

with deterministic Gaussian noise (0.2 um on c1, 2 um on c3..c5, 0.01 MPa on pressures).

    python3 api/examples/make-synthetic-measured-run.py [path/to/excavator-dyn]
"""
import json, math, os, random, subprocess, sys

here = os.path.dirname(os.path.abspath(__file__))
root = os.path.dirname(os.path.dirname(here))
target = os.environ.get("CARGO_TARGET_DIR", os.path.join(root, "target"))
exe = sys.argv[1] if len(sys.argv) > 1 else os.path.join(target, "release", "excavator-dyn")
A1, L, BACK_PA = 0.5, 3.16, 2e6

req = json.loads(subprocess.check_output([exe, "example"]))
req["initial"] = {"velocity": {"theta3": -0.01}}
req["sampling"] = {"t_end_s": 6.0, "interval_s": 0.02}
req["direct"]["method"] = "none"
out = subprocess.run([exe, "run", "-"], input=json.dumps(req).encode(), capture_output=True, check=True)
events = [json.loads(l) for l in out.stdout.splitlines()]
system = next(e for e in events if e["event"] == "system")
static = next(e for e in events if e["event"] == "static")
derived = {d["name"]: d["value"] for d in system["derived"]}
samples = [e for e in events if e["event"] == "sample"]

rng = random.Random(15)
header = ["t", "c1", "c2", "c3", "c4", "c5", "p31", "p32", "p41", "p42", "p51", "p52"]
rows = []
for s in samples:
    th = s["exact"]
    c1 = th[0] - A1 * math.tan(th[1])
    row = [s["t"], c1 + rng.gauss(0, 2e-7), th[2]]
    for j in (3, 4, 5):
        row.append(derived[f"c{j}"] + derived[f"i_c{j}"] * th[j] + rng.gauss(0, 2e-6))
    for ch in static["chambers"]:
        p = ch["static_pressure_pa"] + ch["dp_per_rad"] * th[ch["coordinate"]]
        if ch["static_pressure_pa"] == 0.0:
            p += BACK_PA
        row.append(p / 1e6 + rng.gauss(0, 0.01))
    rows.append(row)

comment = [
    "# SYNTHETIC measured run: generated, not measured (api/examples/make-synthetic-measured-run.py).",
    "# The default machine at 80 C (excavator-dyn example), linear model, theta3'(0) = -0.01 rad/s,",
    "# with noise. Sensor geometry for eq. 20: a1 = 0.5 m, footprint length L = 3.16 m.",
    "# Format: lines starting with # are comments; then a header row of channel names, time first;",
    "# one row per sample, comma-separated numbers.",
    "# Units: t s; c1 m (vertical displacement at the sensor); c2 rad (slew angle);",
    "# c3 c4 c5 m (boom, stick, bucket cylinder length, pin to pin);",
    "# p31..p52 MPa (chamber pressures: pi1 head side, pi2 rod side; i = 3 boom, 4 stick, 5 bucket).",
]
fmt = ["{:.2f}", "{:.4e}", "{:.1f}", "{:.6f}", "{:.6f}", "{:.6f}"] + ["{:.3f}"] * 6
with open(os.path.join(here, "measured-run-synthetic.csv"), "w") as f:
    f.write("\n".join(comment) + "\n" + ",".join(header) + "\n")
    for r in rows:
        f.write(",".join(x.format(v) for x, v in zip(fmt, r)) + "\n")

with open(os.path.join(here, "measured-run-synthetic.csv")) as f:
    csv_text = f.read()
series = {h: [float(x.format(r[i])) for r in rows] for i, (h, x) in enumerate(zip(header, fmt))}
doc = {
    "machine": "excavator-16t-80c",
    "sensor": {"a1_m": A1, "footprint_length_m": L},
    "series": series,
    "simulate": True,
}
with open(os.path.join(here, "measurement-request-synthetic.json"), "w") as f:
    json.dump(doc, f, separators=(",", ":"))
    f.write("\n")
print(f"wrote {len(rows)} samples")
