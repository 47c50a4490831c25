"""Per-frame cost of the Kalman estimator against a full-state filterpy filter.

Problem: ``K`` frames of ``--stars`` stars, order-``--order`` distortion with the
Shuster & Lopes constraint set, the attitude of every frame estimated (three
frame parameters, a priori covariance of eq 41), globals with a diffuse initial
covariance.

* **ours**: ``solve_kalman(problem, iterated=False)``: the state is the globals
  plus *one* frame's attitude block (augmented, updated, marginalised), followed
  by the smoothing of the frame estimates and the result assembly.
* **full state** (baseline): a plain ``filterpy.kalman.KalmanFilter`` over all
  globals plus every frame's block for the whole run (``n_g + 3 K`` states),
  one ``update`` per frame with the same whitened residuals and Jacobians.

Both linearise frame ``k`` at the same point (the filter's prediction), so their
answers agree to rounding; the script checks it and exits with an error if they
do not. Times are wall-clock totals divided by ``K`` (best of ``--repeat``),
linearisation included in both, after one warm-up run. For stable figures pin
the BLAS threads (``OPENBLAS_NUM_THREADS=1``): the baseline's large matrix
products otherwise depend on how many cores are free.

    python benchmarks/bench_kalman.py            # K = 100, 200, 400
    python benchmarks/bench_kalman.py --quick    # K = 20, 40, 80 (seconds)
    python benchmarks/bench_kalman.py --json     # last line: one JSON object
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from alignest.estimation.kalman import solve_kalman
from alignest.simulation.synthetic import focal_plane_problem

DIFFUSE = 10.0  # 1-sigma of the initial covariance of the globals (no priors)


def make_problem(k: int, stars: int, order: int, seed: int):
    rng = np.random.default_rng(seed)
    return focal_plane_problem(rng, n_frames=k, stars_per_frame=stars, order=order,
                               attitude="estimated", frame_prior_sigma=1e-3).problem


def run_ours(problem):
    res = solve_kalman(problem, diffuse=DIFFUSE, iterated=False)
    return res.x, res.covariance, res.frame_values


def run_full_state(problem):
    """filterpy KalmanFilter over [g, f_0, ..., f_K-1], one update per frame."""
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    n = ng + k * nf
    m = problem.frame_counts().max() * problem.model.n_out
    kf = KalmanFilter(dim_x=n, dim_z=m)
    kf.x = np.concatenate([lay.initial_global(), problem.frame_prior_mean.ravel()])[:, None]
    p0 = np.zeros((n, n))
    p0[:ng, :ng] = DIFFUSE**2 * np.eye(ng)
    for i in range(k):
        sl = slice(ng + i * nf, ng + (i + 1) * nf)
        p0[sl, sl] = problem.frame_prior_cov[i]
    kf.P = p0
    for i in range(k):
        rows = problem.frame_rows(i)
        x = kf.x[:, 0]
        lin = problem.linearize(x[:ng], x[ng:].reshape(k, nf), rows)
        mi = lin.r.size
        h = np.zeros((mi, n))
        h[:, :ng] = lin.jg.reshape(mi, ng)
        h[:, ng + i * nf:ng + (i + 1) * nf] = lin.jf.reshape(mi, nf)
        z = (lin.r.reshape(-1) + h @ x)[:, None]
        kf.update(z, R=np.eye(mi), H=h)
    x, sig = kf.x[:, 0], np.sqrt(np.diag(kf.P))
    return x[:ng], kf.P[:ng, :ng], x[ng:].reshape(k, nf), sig[ng:].reshape(k, nf)


def timed(fun, problem, repeat: int):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fun(problem)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 200, 400],
                    help="numbers of frames K (default 100 200 400)")
    ap.add_argument("--stars", type=int, default=50, help="stars per frame (default 50)")
    ap.add_argument("--order", type=int, default=3, help="distortion order (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="timings per case, best kept")
    ap.add_argument("--quick", action="store_true", help="K = 20, 40, 80 (a few seconds)")
    ap.add_argument("--json", action="store_true", help="end with one JSON line")
    args = ap.parse_args(argv)
    frames = [20, 40, 80] if args.quick else args.frames

    print(f"bench_kalman: {args.stars} stars/frame, order {args.order} shuster-lopes, "
          f"attitude estimated; numpy {np.__version__}, {os.cpu_count()} CPUs "
          f"({platform.machine()}), OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    warm = make_problem(4, args.stars, args.order, args.seed)
    run_ours(warm)
    run_full_state(warm)
    out = {"benchmark": "kalman", "K": [], "ours_per_frame_s": [],
           "full_state_per_frame_s": [], "ratio": []}
    for k in frames:
        problem = make_problem(k, args.stars, args.order, args.seed)
        t_ours, (g1, p1, f1) = timed(run_ours, problem, args.repeat)
        t_full, (g2, p2, f2, sig_f) = timed(run_full_state, problem, args.repeat)
        sig_g = np.sqrt(np.diag(p2))
        dg = float(np.max(np.abs(g1 - g2) / sig_g))
        dp = float(np.max(np.abs(p1 - p2) / np.outer(sig_g, sig_g)))
        df = float(np.max(np.abs(f1 - f2) / sig_f))
        n_full = problem.layout.n_free_global + k * problem.layout.n_free_frame
        ours, full = t_ours / k, t_full / k
        print(f"K={k:4d}  state {problem.layout.n_free_global + problem.layout.n_free_frame}"
              f" vs {n_full}:  ours {ours * 1e3:8.3f} ms/frame   full state "
              f"{full * 1e3:8.3f} ms/frame   ratio (full/ours) {full / ours:7.1f}   "
              f"agreement: globals {dg:.1e} sigma, cov {dp:.1e}, frames {df:.1e} sigma")
        if max(dg, dp, df) > 1e-6:
            raise SystemExit(f"the two filters disagree at K={k}: globals {dg:.3g} sigma, "
                             f"cov {dp:.3g}, frames {df:.3g} sigma")
        out["K"].append(k)
        out["ours_per_frame_s"].append(ours)
        out["full_state_per_frame_s"].append(full)
        out["ratio"].append(full / ours)
    if args.json:
        print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
