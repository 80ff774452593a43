#!/usr/bin/env python3
"""excavator-dyn against SciPy on the same problems, side by side in one run.

For each problem (the default 16 t machine, and generated non-proportionally damped
chains) both tools get the same matrices, initial state, span, output times and
tolerances. Timed: excavator-dyn's whole `run` (exact modal + the direct method, one
process, output discarded) against SciPy's `solve_ivp` Radau and BDF with the exact
Jacobian, and `expm` propagation for the exact solution. Errors: max |q - q_ref| /
max |q_ref| over every output, q_ref the expm propagation.

    python3 bench/compare_scipy.py                    # default machine, 60 and 600 DOF
    python3 bench/compare_scipy.py --sizes 60,600,2000 --repeat 3
    OPENBLAS_NUM_THREADS=1 python3 bench/compare_scipy.py --sizes "" --repeat 20   # the goals

For the default machine it also prints the two goals of the whole process, measured in
this one run: at least 100 x faster than SciPy Radau, and at most 2 x NumPy's expm
propagation of the same system (the load average is printed with them: on a shared
machine every figure is noisy).

Fixed seed (2018): the chains are the same on every run.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy
import scipy.sparse
from scipy.integrate import solve_ivp
from scipy.linalg import expm, cho_factor, cho_solve

# Above this many DOF SciPy integrates with a sparse Jacobian (M⁻¹K, M⁻¹F of a chain are
# banded, so its state matrix is sparse).
SPARSE_ABOVE = 100

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def default_machine(binary):
    req = json.loads(subprocess.check_output([binary, "example"]))
    out = subprocess.run([binary, "modes", "-"], input=json.dumps(req).encode(),
                         capture_output=True, check=True).stdout.decode().splitlines()
    events = [json.loads(l) for l in out]
    system = next(e for e in events if e["event"] == "system")
    run = next(e for e in events if e["event"] == "run")
    names = system["coordinates"]
    n = len(names)
    y0 = np.zeros(2 * n)
    for k, v in run["initial"]["displacement"].items():
        y0[names.index(k)] = v
    for k, v in run["initial"]["velocity"].items():
        y0[n + names.index(k)] = v
    return dict(name="default machine (6 DOF)", request=req, names=names,
                M=np.array(system["M"]), F=np.array(system["F"]), K=np.array(system["K"]),
                y0=y0, t_end=req.get("sampling", {}).get("t_end_s", 10.0),
                dt=req.get("sampling", {}).get("interval_s", 0.005))


def chain(n, rng):
    """A fixed-free chain of n masses; dampers on every third link and a few grounded
    dashpots, so the damping is far from proportional."""
    m = 50.0 * (1 + 0.5 * rng.random(n))
    k = 2e5 * (1 + 0.5 * rng.random(n))
    c = np.where(np.arange(n) % 3 == 0, 400.0 * (1 + rng.random(n)), 0.0)
    M = np.diag(m)
    K = np.zeros((n, n))
    F = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k[i]
        F[i, i] += c[i]
        if i + 1 < n:
            K[i, i] += k[i + 1]
            K[i + 1, i + 1] += 0.0
            K[i, i + 1] = K[i + 1, i] = -k[i + 1]
            F[i, i] += c[i + 1]
            F[i + 1, i + 1] += c[i + 1]
            F[i, i + 1] = F[i + 1, i] = -c[i + 1]
    for j in rng.choice(n, size=max(1, n // 20), replace=False):
        F[j, j] += 200.0
    names = [f"x{i}" for i in range(n)]
    y0 = np.zeros(2 * n)
    y0[n + n // 2] = 1.0  # a unit velocity kick at the middle mass
    t_end = 2.0 if n <= 100 else 0.5
    return dict(name=f"chain ({n} DOF)", names=names, M=M, F=F, K=K, y0=y0,
                t_end=t_end, dt=0.005, request=None)


def triplets(a):
    """The non-zeros of a dense array in the model's sparse (triplet) form."""
    rows, cols = np.nonzero(a)
    return {"rows": rows.tolist(), "cols": cols.tolist(), "values": a[rows, cols].tolist()}


def request_for(p, rtol, atol, method):
    n = len(p["names"])
    if p["request"] is not None:
        req = json.loads(json.dumps(p["request"]))
    else:
        req = {"model": {"kind": "matrices", "coordinates": p["names"],
                         "M": triplets(p["M"]), "F": triplets(p["F"]), "K": triplets(p["K"])},
               "initial": {"velocity": {p["names"][n + i - n]: v
                                        for i, v in enumerate(p["y0"][n:]) if v != 0.0}}}
    req["sampling"] = {"t_end_s": p["t_end"], "interval_s": p["dt"]}
    req["direct"] = {"method": method, "rtol": rtol, "atol": atol}
    return req


def run_ours(binary, p, rtol, atol, method, repeat):
    req = request_for(p, rtol, atol, method)
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(req, f)
        path = f.name
    best, lines = None, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = subprocess.run([binary, "run", path], capture_output=True, check=True).stdout
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
        lines = out
    os.unlink(path)
    events = [json.loads(l) for l in lines.decode().splitlines()]
    samples = [e for e in events if e["event"] == "sample"]
    exact = np.array([s["exact"] for s in samples])
    direct = np.array([s["direct"] for s in samples]) if "direct" in samples[0] else None
    summary = events[-1]
    return best, exact, direct, summary


def state_matrix(p):
    n = len(p["names"])
    c = cho_factor(p["M"])
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -cho_solve(c, p["K"])
    A[n:, n:] = -cho_solve(c, p["F"])
    return A


def run_expm(p, times, repeat):
    A = state_matrix(p)
    best, Y = None, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        phi = expm(A * p["dt"])
        y = p["y0"].copy()
        out = np.empty((len(times), len(y)))
        for k in range(len(times)):
            out[k] = y
            y = phi @ y
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
        Y = out
    return best, Y


def run_ivp(p, times, method, rtol, atol, repeat):
    A = state_matrix(p)
    if len(p["names"]) > SPARSE_ABOVE:
        # SciPy's own sparse path (splu in the Newton solves), its best at large n.
        A = scipy.sparse.csc_matrix(np.where(np.abs(A) > 0.0, A, 0.0))
    best, Y = None, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solve_ivp(lambda t, y: A @ y, (0.0, times[-1]), p["y0"], method=method,
                        t_eval=times, rtol=rtol, atol=atol, jac=A)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
        Y = sol.y.T
    return best, Y


def run_eig(p, repeat):
    """NumPy's (LAPACK) eigenvalues and eigenvectors of the same state matrix: the work of
    excavator-dyn's complex-modes stage, timed on its own."""
    A = state_matrix(p)
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        np.linalg.eig(A)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
    return best


STAGES = ["assembly_s", "normal_modes_s", "complex_modes_s", "exact_setup_s",
          "exact_sampling_s", "classical_s", "direct_s", "indicators_s", "output_s"]


def rel_err(q, ref):
    """Per coordinate max |q - ref| / max |ref|, the scale floored at 1e-8 of the largest
    coordinate's (as excavator-dyn's cross-check does: a coordinate the motion has barely
    reached would otherwise turn round-off into a 100 % error)."""
    peak = np.abs(ref).max(axis=0)
    scale = np.maximum(peak, 1e-8 * peak.max())
    return float((np.abs(q - ref).max(axis=0) / scale).max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/excavator-dyn"))
    ap.add_argument("--sizes", default="60,600,2000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--atol", type=float, default=1e-10)
    ap.add_argument("--skip-radau-above", type=int, default=2000,
                    help="skip SciPy Radau above this many DOF")
    ap.add_argument("--skip-eig-above", type=int, default=2000,
                    help="skip NumPy's eig of the state matrix above this many DOF")
    args = ap.parse_args()
    rng = np.random.default_rng(2018)
    problems = [default_machine(args.bin)]
    problems += [chain(int(s), rng) for s in args.sizes.split(",") if s]
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"SciPy {scipy.__version__}, NumPy {np.__version__}; rtol {args.rtol:g}, "
          f"atol {args.atol:g}; best of {args.repeat}; errors vs expm propagation; "
          f"load average {load} on {os.cpu_count()} CPUs\n")
    print(f"{'problem':<24} {'method':<22} {'time [ms]':>11} {'ratio':>9} {'max rel err':>12}")
    for p in problems:
        n = len(p["names"])
        times = np.arange(0, round(p["t_end"] / p["dt"]) + 1) * p["dt"]
        t_ours, exact, direct, summary = run_ours(args.bin, p, args.rtol, args.atol, "bdf",
                                                  args.repeat)
        t_expm, ref = run_expm(p, times, args.repeat)
        rows = [("excavator-dyn exact+bdf", t_ours, rel_err(direct, ref[:, :n]))]
        rows.append(("  its exact solution", None, rel_err(exact, ref[:, :n])))
        rows.append(("scipy expm", t_expm, 0.0))
        t_bdf, y_bdf = run_ivp(p, times, "BDF", args.rtol, args.atol, args.repeat)
        rows.append(("scipy solve_ivp BDF", t_bdf, rel_err(y_bdf[:, :n], ref[:, :n])))
        t_rad = None
        if n <= args.skip_radau_above:
            t_rad, y_rad = run_ivp(p, times, "Radau", args.rtol, args.atol,
                                   min(args.repeat, 3) if n <= SPARSE_ABOVE else 1)
            rows.append(("scipy solve_ivp Radau", t_rad, rel_err(y_rad[:, :n], ref[:, :n])))
        for name, t, err in rows:
            ts = f"{t * 1e3:11.2f}" if t is not None else " " * 11
            ratio = f"{t / t_ours:8.1f}x" if t is not None and name.startswith("scipy") else " " * 9
            print(f"{p['name']:<24} {name:<22} {ts} {ratio} {err:12.2e}")
        timings = summary["timings"]
        print(f"{'':<24} excavator-dyn in process: {summary['wall_time_s'] * 1e3:.2f} ms; by stage [ms]: "
              + ", ".join(f"{k[:-2]} {timings[k] * 1e3:.1f}" for k in STAGES))
        if n <= args.skip_eig_above:
            t_eig = run_eig(p, min(args.repeat, 2 if n < 1000 else 1))
            print(f"{'':<24} numpy eig of the {2 * n}-state matrix (our complex_modes stage): "
                  f"{t_eig * 1e3:.1f} ms against our {timings['complex_modes_s'] * 1e3:.1f} ms")
        print(f"{'':<24} ratio = SciPy time / excavator-dyn process time")
        if p["request"] is not None and t_rad is not None:
            radau = t_rad / t_ours
            vs_expm = t_ours / t_expm
            load = " ".join(f"{v:.2f}" for v in os.getloadavg())
            if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
                print(f"{'':<24} (BLAS threads not pinned: OpenBLAS's spinning threads can "
                      f"inflate expm several-fold on a loaded machine; for the goals run with "
                      f"OPENBLAS_NUM_THREADS=1, as excavator-dyn is single-threaded here)")
            print(f"{'':<24} goals, whole process: {radau:.0f}x SciPy Radau (goal >= 100x: "
                  f"{'met' if radau >= 100 else 'NOT met'}), {vs_expm:.2f}x NumPy expm "
                  f"propagation (goal <= 2x: {'met' if vs_expm <= 2 else 'NOT met'}); "
                  f"load average {load}")
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
