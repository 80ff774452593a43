#!/usr/bin/env python3
"""A flexible member as a large sparse `matrices` request: a slender steel tube cantilever (6 m, 38 × 2 mm)
of Euler-Bernoulli beam elements (two DOFs per node, deflection w_i [m] and rotation r_i [rad]; clamped at the
root), with its analytic natural frequencies.

    python3 bench/beam.py --elements 1000 > /tmp/beam.json        # 2000 DOF
    excavator-dyn run /tmp/beam.json > /tmp/beam.ndjson
    python3 bench/beam.py --elements 1000 --check /tmp/beam.ndjson

Matrix entries must stay within the request's plausible range (|v| ≤ 1e12 in SI units): the
assembled stiffness 24 EI / h³ of this section reaches it at 1053 elements (2106 DOF).

Consistent mass and stiffness matrices (Przemieniecki), Rayleigh damping F = a M + b K with
2 % of critical at the first and fifth modes, and a dashpot at the tip (so the damping is not
proportional). The initial state is the static deflection under a tip load, released at
t = 0: the response lives in the lowest modes, which is what a truncated modal solution needs.

Analytic frequencies of a uniform cantilever: ω_i = (β_i L)² √(EI / (ρA L⁴)) with
cos βL cosh βL = −1 (βL = 1.87510, 4.69409, 7.85476, 10.99554, 14.13717, then → (2i−1)π/2).
`--check` compares the run's lowest five normal modes with them (the finite-element values
converge from above as h⁴) and prints the truncated-modal against direct difference.
"""
import argparse
import json
import math
import sys

# A steel tube, 38 mm outside diameter, 2 mm wall, 6 m long.
LENGTH_M = 6.0
E_PA = 210e9
D_OUT_M, D_IN_M = 0.038, 0.034
I_M4 = math.pi / 64 * (D_OUT_M ** 4 - D_IN_M ** 4)
RHO_A_KG_PER_M = 7850.0 * math.pi / 4 * (D_OUT_M ** 2 - D_IN_M ** 2)
TIP_LOAD_N = 10.0
TIP_DASHPOT_NS_PER_M = 2.0
ZETA = 0.02


def beta_l(i):
    """The i-th root (from 1) of cos x cosh x = -1, by Newton from (2i-1)π/2."""
    x = (2 * i - 1) * math.pi / 2 if i > 2 else [1.875, 4.694][i - 1]
    for _ in range(50):
        f = math.cos(x) * math.cosh(x) + 1.0
        df = -math.sin(x) * math.cosh(x) + math.cos(x) * math.sinh(x)
        x -= f / df
    return x


def analytic_hz(count):
    c = math.sqrt(E_PA * I_M4 / (RHO_A_KG_PER_M * LENGTH_M ** 4))
    return [beta_l(i) ** 2 * c / (2 * math.pi) for i in range(1, count + 1)]


def assemble(elements):
    """Triplets of M and K (free DOFs only: node 0 is clamped), and the DOF names."""
    h = LENGTH_M / elements
    ei, ra = E_PA * I_M4, RHO_A_KG_PER_M
    ke = [[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
          [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]
    me = [[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
          [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]
    kf, mf = ei / h ** 3, ra * h / 420.0
    k, m = {}, {}
    for e in range(elements):
        dofs = [2 * e - 2, 2 * e - 1, 2 * e, 2 * e + 1]  # global minus the clamped pair
        for a in range(4):
            for b in range(4):
                i, j = dofs[a], dofs[b]
                if i < 0 or j < 0:
                    continue
                k[(i, j)] = k.get((i, j), 0.0) + kf * ke[a][b]
                m[(i, j)] = m.get((i, j), 0.0) + mf * me[a][b]
    names = []
    for node in range(1, elements + 1):
        names += [f"w{node}", f"r{node}"]
    return names, m, k


def static_tip_deflection(elements):
    """Deflection and rotation of every node under a tip load P (closed form:
    w(x) = P x² (3L − x) / (6EI), w'(x) = P x (2L − x) / (2EI))."""
    ei, p, L = E_PA * I_M4, TIP_LOAD_N, LENGTH_M
    q = []
    for node in range(1, elements + 1):
        x = L * node / elements
        q += [p * x * x * (3 * L - x) / (6 * ei), p * x * (2 * L - x) / (2 * ei)]
    return q


def request(elements, modes, method, t_end, interval, step=1e-4):
    names, m, k = assemble(elements)
    w1, w5 = [2 * math.pi * f for f in (analytic_hz(5)[0], analytic_hz(5)[4])]
    # Rayleigh: ζ(ω) = a/(2ω) + bω/2 equal to ZETA at ω1 and ω5.
    b = 2 * ZETA / (w1 + w5)
    a = b * w1 * w5
    f = {}
    for key, v in m.items():
        f[key] = f.get(key, 0.0) + a * v
    for key, v in k.items():
        f[key] = f.get(key, 0.0) + b * v
    tip = len(names) - 2
    f[(tip, tip)] = f.get((tip, tip), 0.0) + TIP_DASHPOT_NS_PER_M

    def triplets(d):
        keys = sorted(d)
        return {"rows": [i for i, _ in keys], "cols": [j for _, j in keys],
                "values": [d[key] for key in keys]}

    q0 = static_tip_deflection(elements)
    req = {
        "model": {"kind": "matrices", "coordinates": names,
                  "M": triplets(m), "F": triplets(f), "K": triplets(k)},
        "initial": {"displacement": {n: v for n, v in zip(names, q0)}},
        "sampling": {"t_end_s": t_end, "interval_s": interval},
        "direct": {"method": method},
    }
    if method == "generalized-alpha":
        # Undamped trapezoidal rule at 0.1 ms: 170 steps per period of the fifth mode.
        req["direct"].update(step_s=step, rho_inf=1.0)
    if modes:
        req["modes"] = {"count": modes}
    return req


def check(path, elements):
    events = [json.loads(line) for line in open(path)]
    modes = next(e for e in events if e["event"] == "modes")
    summary = events[-1]
    ok = True
    print(f"{'mode':>4} {'analytic Hz':>12} {'computed Hz':>12} {'rel. error':>11}")
    for i, (fa, mode) in enumerate(zip(analytic_hz(5), modes["normal"][:5]), start=1):
        err = (mode["frequency_hz"] - fa) / fa
        ok &= abs(err) <= 5e-3
        print(f"{i:>4} {fa:12.6f} {mode['frequency_hz']:12.6f} {err:11.2e}")
    if summary.get("event") == "summary" and summary.get("crosscheck"):
        print(f"truncated modal vs direct: max_rel_diff {summary['crosscheck']['max_rel_diff']:.3e}"
              f" (k = {len(modes['normal'])}, wall {summary['wall_time_s']:.2f} s)")
    if "truncation" in modes:
        print(f"initial-state projection residual: {modes['truncation']['displacement_residual']:.2e}")
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elements", type=int, default=1000, help="beam elements (DOF = 2 × elements)")
    ap.add_argument("--modes", type=int, default=50, help="modes of the truncated solution (0: the default)")
    ap.add_argument("--method", default="generalized-alpha",
                    help="direct method of the cross-check (bdf is very slow on this stiff model)")
    ap.add_argument("--step", type=float, default=1e-4, help="generalized-alpha step [s]")
    ap.add_argument("--t-end", type=float, default=2.0)
    ap.add_argument("--interval", type=float, default=0.01)
    ap.add_argument("--check", metavar="NDJSON", help="check a run's output instead of writing a request")
    args = ap.parse_args()
    if args.check:
        sys.exit(0 if check(args.check, args.elements) else 1)
    json.dump(request(args.elements, args.modes, args.method, args.t_end, args.interval,
                      args.step), sys.stdout)


if __name__ == "__main__":
    main()
