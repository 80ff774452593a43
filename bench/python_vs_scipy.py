#!/usr/bin/env python3
"""excavator_dyn.run from Python against SciPy on the default machine, in one script.

Both get the same M, F, K (from excavator_dyn's own `system` event), initial state, span,
2001 output times and tolerances (rtol 1e-8, atol 1e-10):

- the default run (exact modal solution + BDF cross-check) through `excavator_dyn.run`,
  until its NumPy arrays `t`, `exact`, `direct` and its summary are in hand, against
  SciPy's `solve_ivp(method="Radau")` with the exact Jacobian;
- the same run with `direct.method = "none"` (exact solution only) against the exact
  solution in NumPy: `scipy.linalg.expm(A·Δt)` once, then y ← Φ·y for every output.

Times are the best of `--repeat` (the runs are short: the minimum is the least disturbed
by other work on the machine); the median is printed beside it. Errors are
max |q − q_ref| / max |q_ref| against the expm propagation.

    pip install ./python scipy && python3 bench/python_vs_scipy.py
"""
import argparse
import os
import statistics
import time

# 12 × 12 matrices: BLAS threads only spin between the products (and take a core from
# whatever runs next); one thread for NumPy's and SciPy's linear algebra.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import cho_factor, cho_solve, expm

import excavator_dyn as ed


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times), out


def rel_err(q, ref):
    peak = np.abs(ref).max(axis=0)
    scale = np.maximum(peak, 1e-8 * peak.max())
    return float((np.abs(q - ref).max(axis=0) / scale).max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=200, help="repetitions of the fast runs")
    ap.add_argument("--radau-repeat", type=int, default=5)
    ap.add_argument("--temperature-c", type=float, default=80.0)
    args = ap.parse_args()

    req = ed.example(args.temperature_c)
    req["sampling"] = {"t_end_s": 10.0, "interval_s": 0.005}
    req["direct"] = {"method": "bdf", "rtol": 1e-8, "atol": 1e-10}
    none = dict(req, direct={"method": "none"})

    header = ed.modes(req)
    names = header.coordinates
    n = len(names)
    M, F, K = (np.array(header.system[k]) for k in ("M", "F", "K"))
    y0 = np.zeros(2 * n)
    for k, v in header.run_event["initial"]["displacement"].items():
        y0[names.index(k)] = v
    for k, v in header.run_event["initial"]["velocity"].items():
        y0[n + names.index(k)] = v
    c = cho_factor(M)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -cho_solve(c, K)
    A[n:, n:] = -cho_solve(c, F)
    dt = 0.005
    times = np.arange(2001) * dt

    def ours(request):
        def go():
            r = ed.run(request)
            return r.t, r.exact, r.direct, r.summary
        return go

    def radau():
        sol = solve_ivp(lambda t, y: A @ y, (0.0, times[-1]), y0, method="Radau",
                        t_eval=times, rtol=1e-8, atol=1e-10, jac=A)
        return sol.y.T

    def expm_propagation():
        phi = expm(A * dt)
        y = y0.copy()
        out = np.empty((len(times), 2 * n))
        for k in range(len(times)):
            out[k] = y
            y = phi @ y
        return out

    ours(req)()  # warm-up (first use of the module's code paths)
    b_ours, m_ours, (t, exact, direct, summary) = timed(ours(req), args.repeat)
    b_none, m_none, (_, exact_none, _, summary_none) = timed(ours(none), args.repeat)
    b_expm, m_expm, ref = timed(expm_propagation, args.repeat)
    b_radau, m_radau, y_radau = timed(radau, args.radau_repeat)
    ref_q = ref[:, :n]

    import scipy
    print(f"excavator_dyn {ed.__version__}, NumPy {np.__version__}, SciPy {scipy.__version__}; "
          f"default machine at {args.temperature_c:g} °C, 10 s, 2001 samples, rtol 1e-8, atol 1e-10")
    print(f"best of {args.repeat} (Radau: {args.radau_repeat}); median in brackets; "
          "errors against the expm propagation\n")
    rows = [
        ("excavator_dyn.run (exact + bdf)", b_ours, m_ours, f"{rel_err(exact, ref_q):.1e} / {rel_err(direct, ref_q):.1e}"),
        ("scipy solve_ivp Radau", b_radau, m_radau, f"{rel_err(y_radau[:, :n], ref_q):.1e}"),
        ("excavator_dyn.run (method none)", b_none, m_none, f"{rel_err(exact_none, ref_q):.1e}"),
        ("scipy expm + numpy propagation", b_expm, m_expm, "0 (reference)"),
    ]
    print(f"{'what':<34} {'best [ms]':>10} {'median [ms]':>12}   max rel err")
    for name, best, med, err in rows:
        print(f"{name:<34} {best * 1e3:10.2f} {med * 1e3:12.2f}   {err}")
    print()
    print(f"Radau / excavator_dyn.run:           {b_radau / b_ours:7.1f}x  (goal >= 100x)")
    print(f"expm propagation / run(method none): {b_expm / b_none:7.2f}x  (goal > 1x)")
    print(f"in-process wall_time_s of the last runs: {summary['wall_time_s'] * 1e3:.2f} ms (bdf), "
          f"{summary_none['wall_time_s'] * 1e3:.2f} ms (none)")


if __name__ == "__main__":
    main()
