#!/usr/bin/env python3
"""excavator-dyn against SciPy on the same problems, side by side in one run.

For each problem (the default 16 t machine, and generated non-proportionally damped
chains) both tools get the same matrices, initial state, span, output times and
tolerances. Timed: excavator-dyn's whole `run` (exact modal + the direct method, one
process, output discarded) against SciPy's `solve_ivp` Radau and BDF with the exact
Jacobian, and `expm` propagation for the exact solution. Errors: max |q - q_ref| /
max |q_ref| over every output, q_ref the expm propagation.

    python3 bench/compare_scipy.py                    # default machine, 60, 600 and 2000 DOF
    python3 bench/compare_scipy.py --sizes 60,600,2000 --repeat 3
    OPENBLAS_NUM_THREADS=1 python3 bench/compare_scipy.py --sizes 600,2000,20000 --repeat 2
    OPENBLAS_NUM_THREADS=1 python3 bench/compare_scipy.py --sizes "" --repeat 20   # the goals

For the default machine it also prints the two goals of the whole process, measured in
this one run: at least 100 x faster than SciPy Radau, and at most 2 x NumPy's expm
propagation of the same system, the two propagations timed in alternation, one of each in
turn, so that both meet the same machine (the load average is printed with them: on a
shared machine every figure is noisy).

Fixed seed (2018) and the chain's size: a chain of n DOF is the same on every run, whatever
other sizes the run has.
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
from scipy.integrate import BDF, Radau, solve_ivp
from scipy.linalg import expm, cho_factor, cho_solve
from scipy.sparse.linalg import expm_multiply

# Above this many DOF SciPy integrates with a sparse Jacobian (M⁻¹K, M⁻¹F of a chain are
# banded, so its state matrix is sparse).
SPARSE_ABOVE = 100
# Above this many DOF no n x n array is formed at all: the exact reference is SciPy's sparse
# expm_multiply, and NumPy's eig, SciPy's Radau and the dense expm are skipped.
DENSE_MAX = 3000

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


def chain(n):
    """A fixed-free chain of n masses; dampers on every third link and a few grounded
    dashpots, so the damping is far from proportional. Built by its non-zeros (the same
    draws and sums as a dense build, no n x n array): M, F, K as scipy.sparse CSR. Its
    draws come from its own generator, seeded by (2018, n)."""
    rng = np.random.default_rng([2018, n])
    m = 50.0 * (1 + 0.5 * rng.random(n))
    k = 2e5 * (1 + 0.5 * rng.random(n))
    c = np.where(np.arange(n) % 3 == 0, 400.0 * (1 + rng.random(n)), 0.0)
    kd = np.zeros(n)
    fd = np.zeros(n)
    for i in range(n):
        kd[i] += k[i]
        fd[i] += c[i]
        if i + 1 < n:
            kd[i] += k[i + 1]
            fd[i] += c[i + 1]
            fd[i + 1] += c[i + 1]
    for j in rng.choice(n, size=max(1, n // 20), replace=False):
        fd[j] += 200.0
    off = np.arange(n - 1)

    def tridiagonal(diag, sub):
        rows = np.concatenate([np.arange(n), off, off + 1])
        cols = np.concatenate([np.arange(n), off + 1, off])
        vals = np.concatenate([diag, sub, sub])
        a = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
        a.eliminate_zeros()
        a.sort_indices()
        return a

    M = scipy.sparse.diags(m).tocsr()
    K = tridiagonal(kd, -k[1:])
    F = tridiagonal(fd, -c[1:])
    names = [f"x{i}" for i in range(n)]
    y0 = np.zeros(2 * n)
    y0[n + n // 2] = 1.0  # a unit velocity kick at the middle mass
    t_end = 2.0 if n <= 100 else 0.5
    return dict(name=f"chain ({n} DOF)", names=names, M=M, F=F, K=K, y0=y0,
                t_end=t_end, dt=0.005, request=None)


def triplets(a):
    """The non-zeros of a matrix (dense array or scipy.sparse) in the model's sparse
    (triplet) form, row by row."""
    if scipy.sparse.issparse(a):
        a = a.tocoo()
        return {"rows": a.row.tolist(), "cols": a.col.tolist(), "values": a.data.tolist()}
    rows, cols = np.nonzero(a)
    return {"rows": rows.tolist(), "cols": cols.tolist(), "values": a[rows, cols].tolist()}


def dense(a):
    """A dense copy, refused above DENSE_MAX DOF (n x n arrays of 20 000 DOF are 3.2 GB)."""
    if not scipy.sparse.issparse(a):
        return a
    if a.shape[0] > DENSE_MAX:
        raise ValueError(f"no dense copy above {DENSE_MAX} DOF")
    return a.toarray()


def request_for(p, rtol, atol, method):
    n = len(p["names"])
    if p["request"] is not None:
        req = json.loads(json.dumps(p["request"]))
    else:
        req = {"model": {"kind": "matrices", "coordinates": p["names"],
                         "M": triplets(p["M"]), "F": triplets(p["F"]), "K": triplets(p["K"])},
               "initial": {"velocity": {p["names"][n + i - n]: v
                                        for i, v in enumerate(p["y0"][n:]) if v != 0.0}}}
        if n > 200:
            req["modes"] = {"count": 50}
    req["sampling"] = {"t_end_s": p["t_end"], "interval_s": p["dt"]}
    req["direct"] = {"method": method, "rtol": rtol, "atol": atol}
    return req


def run_ours(binary, p, rtol, atol, method, repeat, beside=None):
    """The whole `excavator-dyn run` process: best wall time over `repeat` runs, its peak
    RSS, and the last run's events. The timed runs are the binary alone, spawned from here;
    the peak RSS comes from one more, untimed, run under GNU time (its %M: the rusage of a
    child forked from Python itself would count Python's own pages, inherited before the
    exec), whose own fork and exec would otherwise be timed as ours. `beside`, when given,
    is called after each timed run (the goals' reference, timed in alternation with ours,
    so that both meet the same machine)."""
    req = request_for(p, rtol, atol, method)
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(req, f)
        path = f.name
    best, rss, lines = None, None, None
    for _ in range(repeat):
        dt, proc = timed_spawn([binary, "run", path])
        best = dt if best is None else min(best, dt)
        lines = proc.stdout
        if beside is not None:
            beside()
    if os.path.exists("/usr/bin/time"):
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", binary, "run", path],
                              capture_output=True, check=True)
        rss = int(proc.stderr.decode().strip().splitlines()[-1]) * 1024
    os.unlink(path)
    events = [json.loads(l) for l in lines.decode().splitlines()]
    samples = [e for e in events if e["event"] == "sample"]
    exact = np.array([s["exact"] for s in samples])
    direct = np.array([s["direct"] for s in samples]) if "direct" in samples[0] else None
    summary = events[-1]
    return best, rss, exact, direct, summary


def timed_spawn(argv):
    """Spawn `argv` with its output piped and read to the end: the wall time, and the
    completed process. Our runs and the same binary doing nothing are both timed here."""
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, check=True)
    return time.perf_counter() - t0, proc


def state_matrix(p):
    """A = [[0, I], [-M^-1 K, -M^-1 F]]: dense up to SPARSE_ABOVE DOF, scipy.sparse CSC
    above (built from the non-zeros; M must then be diagonal, as the chains' is, so that
    M^-1 K and M^-1 F keep their patterns)."""
    n = len(p["names"])
    if n <= SPARSE_ABOVE:
        M, F, K = dense(p["M"]), dense(p["F"]), dense(p["K"])
        c = cho_factor(M)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -cho_solve(c, K)
        A[n:, n:] = -cho_solve(c, F)
        return A
    M = scipy.sparse.csr_matrix(p["M"])
    d = M.diagonal()
    if (M - scipy.sparse.diags(d)).count_nonzero() != 0:
        raise ValueError("the sparse state matrix needs a diagonal M")
    minv = scipy.sparse.diags(1.0 / d)
    K = scipy.sparse.csr_matrix(p["K"])
    F = scipy.sparse.csr_matrix(p["F"])
    A = scipy.sparse.bmat([[None, scipy.sparse.identity(n)], [-(minv @ K), -(minv @ F)]])
    A = scipy.sparse.csc_matrix(A)
    A.eliminate_zeros()
    return A


def run_expm(p, times, repeat):
    """The exact solution: dense expm(A dt) then one product per sample up to DENSE_MAX
    DOF; above, SciPy's sparse expm_multiply on the output grid (no n x n array). Best
    time of `repeat` and the propagation."""
    A = state_matrix(p)
    best, Y = None, None
    for _ in range(repeat):
        dt, Y = expm_once(A, p, times)
        best = dt if best is None else min(best, dt)
    return best, Y


def expm_once(A, p, times):
    t0 = time.perf_counter()
    if scipy.sparse.issparse(A) and len(p["names"]) > DENSE_MAX:
        out = expm_multiply(A, p["y0"], start=0.0, stop=times[-1], num=len(times),
                            endpoint=True)
    else:
        phi = expm(A.toarray() * p["dt"]) if scipy.sparse.issparse(A) else expm(A * p["dt"])
        y = p["y0"].copy()
        out = np.empty((len(times), len(y)))
        for k in range(len(times)):
            out[k] = y
            y = phi @ y
    return time.perf_counter() - t0, out


def run_ivp(p, times, method, rtol, atol, repeat):
    A = state_matrix(p)  # sparse above SPARSE_ABOVE: SciPy's splu in the Newton solves
    best, Y, sol = None, None, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solve_ivp(lambda t, y: A @ y, (0.0, times[-1]), p["y0"], method=method,
                        t_eval=times, rtol=rtol, atol=atol, jac=A)
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
        Y = sol.y.T
    return best, Y, sol


def count_steps(p, times, method, rtol, atol):
    """Accepted steps of SciPy's method on the same problem (solve_ivp does not report
    them): its solver class stepped to the end, untimed."""
    A = state_matrix(p)
    cls = {"BDF": BDF, "Radau": Radau}[method]
    solver = cls(lambda t, y: A @ y, 0.0, p["y0"], times[-1], rtol=rtol, atol=atol, jac=A)
    steps = 0
    while solver.status == "running":
        solver.step()
        steps += 1
    return steps


def run_eig(p, repeat):
    """NumPy's (LAPACK) eigenvalues and eigenvectors of the same state matrix: the work of
    excavator-dyn's complex-modes stage, timed on its own."""
    A = state_matrix(p)
    if scipy.sparse.issparse(A):
        A = A.toarray()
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


def mib(rss):
    return "n/a" if rss is None else f"{rss / 2**20:.0f} MiB"


def direct_stats(summary):
    """excavator-dyn's direct-method statistics from the run's summary."""
    d = summary.get("solver") or {}
    keys = ["steps", "rejected_steps", "newton_iterations", "newton_failures",
            "factorizations", "rhs_evaluations"]
    return ", ".join(f"{k} {d[k]}" for k in keys if k in d)


def default_binary():
    """The shipped build when there is one (what the container image holds: the `dist`
    profile, statically linked, built by `ci/build-dist.sh` into target/<host>/dist), else
    a `dist` build without `--target`, else the release build."""
    try:
        host = subprocess.run(["rustc", "-vV"], capture_output=True, text=True).stdout
    except FileNotFoundError:
        host = ""
    host = next((l.split(": ", 1)[1] for l in host.splitlines() if l.startswith("host: ")), "")
    candidates = [os.path.join(ROOT, "target", host, "dist", "excavator-dyn")] if host else []
    candidates += [os.path.join(ROOT, "target", p, "excavator-dyn") for p in ("dist", "release")]
    return next((p for p in candidates if os.path.exists(p)), candidates[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bin", default=default_binary(),
                    help="the binary to time (default: the shipped build, target/<host>/dist, if built, else target/dist, else target/release)")
    ap.add_argument("--sizes", default="60,600,2000",
                    help="chain sizes in DOF, comma-separated (e.g. 600,2000,20000)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rtol", type=float, default=1e-8)
    ap.add_argument("--atol", type=float, default=1e-10)
    ap.add_argument("--skip-radau-above", type=int, default=2000,
                    help="skip SciPy Radau above this many DOF")
    ap.add_argument("--skip-eig-above", type=int, default=2000,
                    help="skip NumPy's eig of the state matrix above this many DOF")
    ap.add_argument("--no-machine", action="store_true",
                    help="the chains only, without the default machine")
    ap.add_argument("--steps", action="store_true",
                    help="also count SciPy BDF's accepted steps (one more, untimed, run)")
    args = ap.parse_args()
    problems = [] if args.no_machine else [default_machine(args.bin)]
    problems += [chain(int(s)) for s in args.sizes.split(",") if s]
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"SciPy {scipy.__version__}, NumPy {np.__version__}; rtol {args.rtol:g}, "
          f"atol {args.atol:g}; best of {args.repeat}; errors vs the exact propagation "
          f"(expm, sparse expm_multiply above {DENSE_MAX} DOF); "
          f"load average {load} on {os.cpu_count()} CPUs; timing {os.path.relpath(args.bin, ROOT)}\n")
    print(f"{'problem':<24} {'method':<22} {'time [ms]':>11} {'ratio':>9} {'max rel err':>12}")
    table = []
    for p in problems:
        n = len(p["names"])
        times = np.arange(0, round(p["t_end"] / p["dt"]) + 1) * p["dt"]
        big = n > DENSE_MAX
        goals = p["request"] is not None
        # For the goals, NumPy's expm propagation is timed in alternation with our runs.
        # So is the same binary doing nothing (`--version`): the spawn, start-up and exit that
        # every whole-process figure includes, which the in-process expm never pays.
        A, expm_runs, idle_runs = (state_matrix(p), [], []) if goals else (None, None, None)

        def beside():
            expm_runs.append(expm_once(A, p, times))
            idle_runs.append(timed_spawn([args.bin, "--version"])[0])
        t_ours, rss, exact, direct, summary = run_ours(args.bin, p, args.rtol, args.atol,
                                                       "bdf", args.repeat,
                                                       beside if goals else None)
        if goals:
            t_expm, ref = min(t for t, _ in expm_runs), expm_runs[-1][1]
        else:
            t_expm, ref = run_expm(p, times, 1 if big else args.repeat)
        rows = [("excavator-dyn exact+bdf", t_ours, rel_err(direct, ref[:, :n]))]
        rows.append(("  its exact solution", None, rel_err(exact, ref[:, :n])))
        rows.append(("scipy expm_multiply" if big else "scipy expm", t_expm, 0.0))
        t_bdf, y_bdf, sol_bdf = run_ivp(p, times, "BDF", args.rtol, args.atol, args.repeat)
        rows.append(("scipy solve_ivp BDF", t_bdf, rel_err(y_bdf[:, :n], ref[:, :n])))
        t_rad = None
        if n <= args.skip_radau_above:
            t_rad, y_rad, _ = run_ivp(p, times, "Radau", args.rtol, args.atol,
                                      min(args.repeat, 3) if n <= SPARSE_ABOVE else 1)
            rows.append(("scipy solve_ivp Radau", t_rad, rel_err(y_rad[:, :n], ref[:, :n])))
        for name, t, err in rows:
            ts = f"{t * 1e3:11.2f}" if t is not None else " " * 11
            ratio = f"{t / t_ours:8.1f}x" if t is not None and name.startswith("scipy") else " " * 9
            print(f"{p['name']:<24} {name:<22} {ts} {ratio} {err:12.2e}")
        timings = summary["timings"]
        print(f"{'':<24} excavator-dyn in process: {summary['wall_time_s'] * 1e3:.2f} ms; by stage [ms]: "
              + ", ".join(f"{k[:-2]} {timings[k] * 1e3:.1f}" for k in STAGES if k in timings))
        print(f"{'':<24} excavator-dyn peak RSS {mib(rss)}; BDF: {direct_stats(summary)}")
        scipy_steps = (f"steps {count_steps(p, times, 'BDF', args.rtol, args.atol)}, "
                       if args.steps else "")
        print(f"{'':<24} SciPy BDF: {scipy_steps}nfev {sol_bdf.nfev}, njev {sol_bdf.njev}, "
              f"nlu {sol_bdf.nlu}")
        if n <= min(args.skip_eig_above, DENSE_MAX):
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
            print(f"{'':<24} of our {t_ours * 1e3:.2f} ms, the process alone (the same binary's "
                  f"`--version`, spawned the same way, best of {len(idle_runs)}): "
                  f"{min(idle_runs) * 1e3:.2f} ms")
            print(f"{'':<24} goals, whole process: {radau:.0f}x SciPy Radau (goal >= 100x: "
                  f"{'met' if radau >= 100 else 'NOT met'}), {vs_expm:.2f}x NumPy expm "
                  f"propagation (goal <= 2x: {'met' if vs_expm <= 2 else 'NOT met'}); "
                  f"load average {load}")
        else:
            table.append((n, t_ours, rss, t_bdf))
        print()
    if table:
        load = " ".join(f"{v:.2f}" for v in os.getloadavg())
        print(f"Chains, whole excavator-dyn run against SciPy solve_ivp BDF (sparse Jacobian), "
              f"best of {args.repeat}; load average {load}")
        print(f"{'DOF':>7} {'ours [s]':>9} {'peak RSS':>9} {'SciPy BDF [s]':>14} "
              f"{'ratio (goal >= 3x)':>19}")
        for n, t, rss, t_bdf in table:
            print(f"{n:>7} {t:9.2f} {mib(rss):>9} {t_bdf:14.2f} {t_bdf / t:18.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
