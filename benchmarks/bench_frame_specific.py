"""Benchmark: global distortion plus one attitude per frame, Schur vs scipy vs dense.

Problem (``alignest.simulation.synthetic.focal_plane_problem``, seed 0): K frames of
50 stars in a 20 deg field, 1e-3 focal-plane noise, the attitude estimated (3
frame-specific angles per frame) and the order-3 ``shuster-lopes`` distortion as 17
global parameters, all started from zero. For K = 250, 1000, 4000 it times

* ``solve_schur`` (Gauss-Newton, frames eliminated; ``cost_tolerance=1e-10``);
* ``scipy.optimize.least_squares(method="trf", x_scale="jac",
  ftol=xtol=gtol=1e-10)`` with the same analytic Jacobian as a ``scipy.sparse``
  CSR matrix (so ``tr_solver="lsmr"``, scipy's default for sparse Jacobians) and the
  same residuals, both built by ``MeasurementProblem.linearize`` / ``predict`` in
  chunks of whole frames;
* ``solve_batch`` (dense Gauss-Newton over all ``17 + 3K`` parameters,
  ``cost_tolerance=1e-10``) where it fits (K <= 1000; ``--quick``: K <= 250),

checks that all reach the same chi-square to 1e-9 relative, and prints the times
(wall clock, best of several runs: Schur max(5, repeat), scipy ``--repeat`` and 2 at
K = 4000, dense once at K = 1000) and ratios. BLAS runs single-threaded for every
solver (``--blas-threads``; on a shared 2-core machine threaded OpenBLAS is much
slower). The peak memory is the maximum resident set size (``resource.getrusage``)
of a fresh subprocess that builds the K = 4000 problem and solves it with Schur; it
is started first, while this process is small, because Linux carries ``ru_maxrss``
across the fork and exec.

Usage::

    python benchmarks/bench_frame_specific.py [--quick] [--json] [--repeat N]
        [--blas-threads N]

With ``--json`` the last line printed is one JSON object with keys ``benchmark``,
``K``, ``schur_s``, ``scipy_s``, ``dense_s``, ``ratio_scipy_over_schur_K1000``,
``ratio_scipy_over_schur_K4000``, ``scaling_4000_over_1000`` and ``peak_mib_K4000``
(null where not run). Targets: scipy/Schur >= 12 at K = 1000 and >= 20 at K = 4000,
time(4000)/time(1000) <= 4.5, peak memory at K = 4000 below 500 MiB.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def _blas_threads(argv) -> str:
    """``--blas-threads`` must act before numpy loads OpenBLAS."""
    for i, a in enumerate(argv):
        if a == "--blas-threads" and i + 1 < len(argv):
            return argv[i + 1]
        if a.startswith("--blas-threads="):
            return a.split("=", 1)[1]
    return "1"


for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = _blas_threads(sys.argv[1:])

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from alignest.estimation.batch import solve_batch  # noqa: E402
from alignest.estimation.schur import _plan, solve_schur  # noqa: E402
from alignest.simulation.synthetic import focal_plane_problem  # noqa: E402

STARS = 50
ORDER = 3
TOL = 1e-10
AGREE = 1e-9


def make_problem(k: int):
    return focal_plane_problem(np.random.default_rng(0), n_frames=k, stars_per_frame=STARS,
                               order=ORDER, attitude="estimated").problem


def run_schur(problem):
    res = solve_schur(problem, cost_tolerance=TOL)
    if not res.converged:
        raise RuntimeError(f"Schur did not converge: {res.message}")
    return res.chi2, res


def run_dense(problem):
    res = solve_batch(problem, cost_tolerance=TOL)
    if not res.converged:
        raise RuntimeError(f"dense did not converge: {res.message}")
    return res.chi2, res


def run_scipy(problem):
    """scipy least_squares 'trf' on the same residuals and analytic sparse Jacobian."""
    import scipy.sparse
    from scipy.optimize import least_squares

    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    n, no = problem.n_rows, problem.model.n_out
    q = ng + nf
    # whole frames per chunk, as the Schur solver does (the problem's per-frame fast path);
    # the rows of this problem are frame-sorted, so each chunk is a slice of the matrix
    chunks = [c.rows for c in _plan(problem)]
    assert all(np.array_equal(c, np.arange(c[0], c[-1] + 1)) for c in chunks)
    cols = np.concatenate([np.broadcast_to(np.arange(ng), (n, ng)),
                           ng + problem.frame[:, None] * nf + np.arange(nf)], axis=1)
    indices = np.repeat(cols, no, axis=0).ravel().astype(np.int32)
    indptr = (np.arange(n * no + 1) * q).astype(np.int32)
    data = np.empty((n, no, q))  # d(residual)/dx = -J, row-major as the CSR expects

    def split(x):
        return x[:ng], x[ng:].reshape(k, nf)

    def fun(x):
        g, f = split(x)
        return problem.residuals(g, f).ravel()

    def jac(x):
        g, f = split(x)
        for rows in chunks:
            lin = problem.linearize(g, f, rows)
            s = slice(int(rows[0]), int(rows[-1]) + 1)
            np.negative(lin.jg, out=data[s, :, :ng])
            np.negative(lin.jf, out=data[s, :, ng:])
        mat = scipy.sparse.csr_matrix((data.reshape(-1), indices, indptr),
                                      shape=(n * no, ng + k * nf), copy=False)
        mat.has_canonical_format = True  # sorted, unique column indices by construction
        return mat

    x0 = np.concatenate([lay.initial_global(), lay.initial_frame(k).ravel()])
    sol = least_squares(fun, x0, jac=jac, method="trf", x_scale="jac", ftol=TOL, xtol=TOL,
                        gtol=TOL)
    if sol.status <= 0:
        raise RuntimeError(f"scipy failed: {sol.message}")
    g, f = split(sol.x)
    return problem.chi2(g, f), sol


def best_time(fn, problem, repeat: int):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(problem)
        best = min(best, time.perf_counter() - t)
    return best, out


def peak_memory_child(k: int) -> float:
    """Max RSS (MiB) of a fresh interpreter that builds the K-frame problem and runs Schur."""
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--child-memory", str(k)],
                         check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def child_memory(k: int) -> None:
    problem = make_problem(k)
    run_schur(problem)
    # ru_maxrss is in KiB on Linux
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="K = 250 and 1000 only, dense at 250")
    ap.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timing repeats of scipy and dense (best is kept; 2 for scipy at "
                         "K=4000); Schur is run max(5, repeat) times")
    ap.add_argument("--blas-threads", default="1",
                    help="OpenBLAS/OpenMP threads for every solver (default 1: on a shared "
                         "2-core machine threaded BLAS is slower)")
    ap.add_argument("--child-memory", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_memory is not None:
        child_memory(args.child_memory)
        return 0
    ks = [250, 1000] if args.quick else [250, 1000, 4000]
    # measured first, while this process is small: Linux keeps ru_maxrss across the
    # fork + exec that starts the child, so a large parent would inflate it
    peak = None if args.quick else peak_memory_child(4000)
    dense_max = 250 if args.quick else 1000
    schur_s, scipy_s, dense_s = [], [], []
    print(f"frame-specific benchmark: {STARS} stars/frame, order-{ORDER} shuster-lopes "
          f"distortion (17 global), 3 attitude angles per frame; best of {args.repeat}")
    print(f"scipy: least_squares(method='trf', x_scale='jac', ftol=xtol=gtol={TOL:g}, "
          f"sparse CSR Jacobian -> tr_solver='lsmr'); alignest: cost_tolerance={TOL:g}; "
          f"BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}")
    print(f"{'K':>6} {'params':>7} {'schur s':>9} {'scipy s':>9} {'dense s':>9} "
          f"{'scipy/schur':>12} {'dense/schur':>12} {'iters':>6}")
    ok = True
    for k in ks:
        problem = make_problem(k)
        # best of several runs: the machine may be shared (Schur is cheap to repeat)
        ts, (c_schur, r_schur) = best_time(run_schur, problem, max(5, args.repeat))
        tp, (c_scipy, sol) = best_time(run_scipy, problem,
                                       args.repeat if k < 4000 else max(1, min(args.repeat, 2)))
        td = c_dense = None
        if k <= dense_max:
            td, (c_dense, _) = best_time(run_dense, problem, 1 if k >= 1000 else args.repeat)
        costs = [c for c in (c_schur, c_scipy, c_dense) if c is not None]
        spread = (max(costs) - min(costs)) / min(costs)
        agree = spread <= AGREE
        ok &= agree
        schur_s.append(ts)
        scipy_s.append(tp)
        dense_s.append(td)
        print(f"{k:>6} {17 + 3 * k:>7} {ts:>9.3f} {tp:>9.3f} "
              f"{('-' if td is None else f'{td:.3f}'):>9} {tp / ts:>12.1f} "
              f"{('-' if td is None else f'{td / ts:.1f}'):>12} {r_schur.iterations:>6}"
              f"   chi2 spread {spread:.1e} ({'ok' if agree else 'MISMATCH'}); "
              f"scipy nfev {sol.nfev}, njev {sol.njev}")
    idx = {k: i for i, k in enumerate(ks)}
    r1000 = scipy_s[idx[1000]] / schur_s[idx[1000]] if 1000 in idx else None
    r4000 = scipy_s[idx[4000]] / schur_s[idx[4000]] if 4000 in idx else None
    scaling = schur_s[idx[4000]] / schur_s[idx[1000]] if 4000 in idx and 1000 in idx else None
    print(f"scipy/schur at K=1000: {r1000:.1f}x (target >= 12)" if r1000 else "")
    if r4000 is not None:
        print(f"scipy/schur at K=4000: {r4000:.1f}x (target >= 20)")
        print(f"schur time(4000)/time(1000): {scaling:.2f} (target <= 4.5)")
    if peak is not None:
        print(f"peak memory, fresh process, Schur at K=4000: {peak:.0f} MiB (target < 500)")
    if not ok:
        print("ERROR: the solvers did not reach the same cost")
    if args.json:
        print(json.dumps({
            "benchmark": "frame_specific", "K": ks, "schur_s": schur_s, "scipy_s": scipy_s,
            "dense_s": dense_s, "ratio_scipy_over_schur_K1000": r1000,
            "ratio_scipy_over_schur_K4000": r4000, "scaling_4000_over_1000": scaling,
            "peak_mib_K4000": peak}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
