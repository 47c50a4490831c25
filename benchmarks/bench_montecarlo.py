"""Benchmark: the vectorised Monte Carlo against a naive per-frame least-squares loop.

The paper scenario (``scenarios/shuster_lopes_1994.toml``: exact nonlinear model,
order 2, Methods 1-3, 16 frames, 50 stars, converged to 1e-10 rad) is run

* naively: a Python loop over experiments, methods and frames, each update
  solved by ``scipy.optimize.least_squares`` (default ``trf`` method and numeric
  ``2-point`` Jacobian, ``xtol=1e-10``, ``ftol=gtol=1e-15``) on the same data,
  with the same chain model (``alignest.instruments.shuster_lopes.sensor_chain``);
* vectorised, in this process (``alignest.simulation.montecarlo.run_chunk`` on
  the canonical chunks);
* vectorised with two worker processes (``run_scenario(workers=2)``, pool start-up
  included);
* and, for equal work with the naive loop (which estimates and predicts
  nothing), the same engine on the same chunks computing the estimates alone
  (``FocalPlaneEngine.run(streams, predictions=False)``: the same estimates bit
  for bit, without the two analytic covariance propagations the harness adds to
  every run), in this process and with two worker processes;
* and, in a fresh subprocess, 100,000 experiments with two workers, reporting
  the peak resident memory (``resource.getrusage`` max RSS) of the main process
  plus twice that of the largest worker (an upper bound of the simultaneous
  total).

Usage::

    python benchmarks/bench_montecarlo.py [--json] [--quick]

``--quick`` uses fewer experiments and skips the 100,000-experiment run
(``peak_mib_100k`` is then null). With ``--json`` the last line is one JSON
object with keys ``benchmark`` (``"montecarlo"``), ``naive_exp_per_s``,
``vectorised_exp_per_s``, ``ratio`` (vectorised / naive), ``workers2_exp_per_s``,
``peak_mib_100k`` (MiB), ``naive_max_abs_diff`` (largest difference of the naive
and vectorised estimates, rad and distortion units), ``load_average``,
``vectorised_exp_per_cpu_s``, and for the estimates alone
``estimates_only_exp_per_s``, ``ratio_estimates_only`` (estimates alone / naive)
and ``workers2_estimates_only_exp_per_s``. Targets (issue 4): ratio >= 300, >= 2000
experiments/s with 2 workers on a 2-core machine, peak memory <= 1 GiB for
100,000 experiments.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alignest.simulation.kinds import get_kind  # noqa: E402
from alignest.simulation.montecarlo import (  # noqa: E402
    _single_threaded_blas,
    chunk_bounds,
    run_chunk,
    run_scenario,
)
from alignest.simulation.scenario import load_scenario  # noqa: E402

PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"


def naive(scenario, n_exp: int):
    """Per-experiment, per-method, per-frame scipy least_squares. Returns (s, estimates)."""
    from scipy.optimize import least_squares

    eng = get_kind(scenario.kind).engine(scenario)
    streams = [np.random.SeedSequence(scenario.seed, spawn_key=(i,)) for i in range(n_exp)]
    xy, z = eng.simulate(streams)
    chain, sigma = eng.chain, eng.sigma
    out = np.empty((len(eng.plans), n_exp, scenario.frames, len(eng.names)))
    t0 = time.perf_counter()
    for m, plan in enumerate(eng.plans):
        lay = plan.layout
        for e in range(n_exp):
            g = lay.initial_global()
            for k in range(scenario.frames):
                sel = plan.group(k)

                def resid(x, g=g, sel=sel, e=e, k=k, lay=lay):
                    gg = g.copy()
                    gg[sel] = x
                    return ((z[e, k] - chain(xy[e, k], lay.full(gg))) / sigma).ravel()

                sol = least_squares(resid, g[sel], xtol=1e-10, ftol=1e-15, gtol=1e-15)
                g = g.copy()
                g[sel] = sol.x
                out[m, e, k] = lay.full(g)
    return time.perf_counter() - t0, out


def vectorised(scenario):
    """Wall and CPU (this process) seconds, and the chunks' results."""
    t0, c0 = time.perf_counter(), time.process_time()
    parts = [run_chunk(scenario, a, b) for a, b in chunk_bounds(scenario.experiments)]
    return time.perf_counter() - t0, time.process_time() - c0, parts


def _estimates_only_chunk(job) -> int:
    """One canonical chunk, estimates alone (a worker task); returns its size."""
    scenario, a, b = job
    key = (scenario.name, scenario.seed)  # one engine per process (the pool's workers too)
    if key not in _ENGINES:
        _ENGINES[key] = get_kind(scenario.kind).engine(scenario)
    eng = _ENGINES[key]
    streams = [np.random.SeedSequence(scenario.seed, spawn_key=(i,)) for i in range(a, b)]
    with _single_threaded_blas():
        eng.run(streams, predictions=False)
    return b - a


_ENGINES: dict = {}


def estimates_only(scenario, workers: int = 0) -> tuple[float, float]:
    """Wall and CPU (this process) seconds of the estimates alone, over the canonical
    chunks; with ``workers`` a process pool (start-up included)."""
    jobs = [(scenario, a, b) for a, b in chunk_bounds(scenario.experiments)]
    t0, c0 = time.perf_counter(), time.process_time()
    if workers:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            done = sum(pool.map(_estimates_only_chunk, jobs))
    else:
        done = sum(map(_estimates_only_chunk, jobs))
    if done != scenario.experiments:
        raise RuntimeError(f"{done} experiments estimated of {scenario.experiments}")
    return time.perf_counter() - t0, time.process_time() - c0


MEMORY_CHILD = r"""
import json, resource, sys, tempfile
sys.path.insert(0, sys.argv[1])
from alignest.simulation.montecarlo import run_scenario
from alignest.simulation.scenario import load_scenario
sc = load_scenario(sys.argv[2]).with_overrides(experiments=int(sys.argv[3]))
with tempfile.TemporaryDirectory() as d:
    res = run_scenario(sc, d + "/run", workers=2, quiet=True)
self_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
child_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(json.dumps({"self_mib": self_kib / 1024, "worker_mib": child_kib / 1024,
                  "seconds": res.info["total_seconds"],
                  "exp_per_s": res.info["experiments_per_second"]}))
"""


def memory_100k(n: int = 100_000) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-c", MEMORY_CHILD, str(ROOT), str(PAPER), str(n)],
                          capture_output=True, text=True, env=env, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true", help="last line: one JSON object")
    ap.add_argument("--quick", action="store_true",
                    help="fewer experiments; skip the 100,000-experiment memory run")
    args = ap.parse_args(argv)
    base = load_scenario(PAPER)
    n_naive = 4 if args.quick else 12
    n_vec = 1000 if args.quick else 4000
    n_w2 = 4000 if args.quick else 20000

    t_naive, est_naive = naive(base.with_overrides(experiments=n_naive), n_naive)
    naive_rate = n_naive / t_naive
    print(f"naive scipy least_squares loop: {n_naive} experiments in {t_naive:.2f} s "
          f"= {naive_rate:.2f} experiments/s")

    sc = base.with_overrides(experiments=n_vec)
    run_chunk(base.with_overrides(experiments=n_naive), 0, n_naive)  # warm-up / build engine
    t_vec, cpu_vec, parts = vectorised(sc)
    vec_rate = n_vec / t_vec
    print(f"vectorised, this process: {n_vec} experiments in {t_vec:.2f} s "
          f"= {vec_rate:.0f} experiments/s ({n_vec / cpu_vec:.0f} per CPU second of this "
          "process: the rate on an unshared core)")
    eng = get_kind(sc.kind).engine(sc)
    streams = [np.random.SeedSequence(sc.seed, spawn_key=(i,)) for i in range(n_naive)]
    est_vec = eng.run(streams).estimates
    diff = float(np.max(np.abs(est_vec - est_naive)))
    print(f"largest difference naive - vectorised estimate: {diff:.2e} "
          "(both converged; same data)")
    ratio = vec_rate / naive_rate
    print(f"ratio: {ratio:.0f}x (target >= 300x)")

    with tempfile.TemporaryDirectory() as d:
        res = run_scenario(base.with_overrides(experiments=n_w2), Path(d) / "run", workers=2,
                           quiet=True)
    w2_rate = res.info["experiments_per_second"]
    print(f"vectorised, 2 worker processes: {n_w2} experiments = {w2_rate:.0f} experiments/s "
          "(target >= 2000)")

    if not np.array_equal(eng.run(streams, predictions=False).estimates, est_vec):
        raise RuntimeError("the estimates without predictions differ from the harness's")
    _ENGINES[(sc.name, sc.seed)] = eng  # warmed up, as the harness's engine above
    t_eo, cpu_eo = estimates_only(sc)
    eo_rate = n_vec / t_eo
    ratio_eo = eo_rate / naive_rate
    t_eo2, _ = estimates_only(base.with_overrides(experiments=n_w2), workers=2)
    eo2_rate = n_w2 / t_eo2
    print(f"the same work as the naive loop (estimates alone, no predictions; the same "
          f"estimates bit for bit): {eo_rate:.0f} experiments/s in this process "
          f"({n_vec / cpu_eo:.0f} per CPU second), ratio {ratio_eo:.0f}x; "
          f"2 worker processes {eo2_rate:.0f} experiments/s")

    peak = None
    if not args.quick:
        mem = memory_100k()
        peak = mem["self_mib"] + 2 * mem["worker_mib"]
        print(f"100,000 experiments, 2 workers: {mem['seconds']:.0f} s, main process "
              f"{mem['self_mib']:.0f} MiB + 2 x worker {mem['worker_mib']:.0f} MiB = "
              f"{peak:.0f} MiB peak (target <= 1024)")
    load = os.getloadavg()[0]
    print(f"(load average at the end: {load:.2f} on {os.cpu_count()} cores)")
    result = {"benchmark": "montecarlo", "naive_exp_per_s": naive_rate,
              "vectorised_exp_per_s": vec_rate, "ratio": ratio, "workers2_exp_per_s": w2_rate,
              "peak_mib_100k": peak, "naive_max_abs_diff": diff, "load_average": load,
              "vectorised_exp_per_cpu_s": n_vec / cpu_vec,
              "estimates_only_exp_per_s": eo_rate, "ratio_estimates_only": ratio_eo,
              "workers2_estimates_only_exp_per_s": eo2_rate}
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
