"""Single-swath JunoCam calibration: analytic Jacobians against scipy with a numeric one.

Problem: the Appendix A star list of Eichstaedt (2016) (image
JNCE_2014038_00R117_V01) with true catalogue positions (Hipparcos at
2014-02-07), the default configuration (free ``p1 .. p7, K1``), the 76 rows the
corrected calibration keeps, ``B1`` from its three-star start, and every
parameter starting from the settings' ``[initial]`` values (``p1 .. p3 = 0``).
Setting the problem up (catalog, start attitude, which rows) is not timed.

* **ours**: ``solve_batch(problem, method="levenberg-marquardt")`` -- the
  model's analytic Jacobian (``JunoCamModel``, the chain rule over the transforms).
* **scipy** (baseline): ``scipy.optimize.least_squares`` on the same residual
  function (``problem.residuals``, the same model evaluated without
  derivatives) from the same start, with a forward-difference Jacobian
  (``jac="2-point"``) and ``x_scale="jac"`` (without it the numeric Jacobian of
  parameters as different as ``p5`` ~ 1e3 px and ``K1`` ~ 1e-8 px^-2 does not
  reach the minimum), tolerances ``1e-12``.

Both must reach the same cost (``0.5 sum r^2``) to a relative ``1e-9``; the
script exits with an error otherwise. Times are the best of ``--repeat`` runs
after one warm-up. Pin the BLAS threads for stable figures
(``OPENBLAS_NUM_THREADS=1``).

The script also prints where the time goes: one analytic Jacobian
(``problem.linearize``) against one forward-difference Jacobian of the same
residuals (``n_free + 1`` evaluations). For a problem this small (76 stars, 8
parameters) the numeric Jacobian costs only 9 cheap evaluations, so the whole
solve can gain at most about that factor over scipy, less the solvers' own
per-iteration overheads.

    python benchmarks/bench_junocam.py            # ratio = scipy_s / ours_s
    python benchmarks/bench_junocam.py --json     # last line: one JSON object
    python benchmarks/bench_junocam.py --quick    # one timed run each
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # use the alignest of this checkout, installed or not
    sys.path.insert(0, str(REPO))

from scipy.optimize import least_squares  # noqa: E402

from alignest.calibration.junocam import build_layout, calibrate_junocam  # noqa: E402
from alignest.calibration.junocam_settings import load_settings  # noqa: E402
from alignest.estimation.batch import solve_batch  # noqa: E402
from alignest.estimation.problem import MeasurementProblem  # noqa: E402
from alignest.instruments.junocam import JunoCamModel  # noqa: E402
from alignest.stars.readers import read_hipparcos  # noqa: E402
from alignest.stars.starlist import read_starlist  # noqa: E402

SCENARIO = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01"
COST_RTOL = 1e-9


def make_problem() -> MeasurementProblem:
    """The benchmark problem (module docstring); not timed."""
    starlist = read_starlist(SCENARIO.with_suffix(".csv"))
    settings = load_settings(SCENARIO.with_suffix(".toml"))
    cat = read_hipparcos()
    cal = calibrate_junocam(starlist, settings, catalog=cat)
    used = [r for r in cal.residuals if not r.discarded]
    rows = np.array([r.row for r in used])
    v = cat.unit_vectors(cal.epoch, indices=cat.lookup([r.catalog_id for r in used]))
    model = JunoCamModel(settings.config, [r.subframe for r in used], cal.B1)
    layout = build_layout(settings.initial)
    return MeasurementProblem(model, layout, v, starlist.xy[rows])


def run_ours(problem: MeasurementProblem):
    res = solve_batch(problem, method="levenberg-marquardt")
    r = problem.residuals(res.x)
    return res, 0.5 * float(np.sum(r * r)), res.iterations


def run_scipy(problem: MeasurementProblem):
    g0 = problem.layout.initial_global()

    def fun(g):
        return problem.residuals(g).ravel()

    res = least_squares(fun, g0, jac="2-point", x_scale="jac", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12)
    return res.x, float(res.cost), int(res.nfev)


def _best(fn, number: int) -> float:
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def best_time(fn, problem, repeat: int):
    fn(problem)  # warm-up
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(problem)
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per method (best kept)")
    ap.add_argument("--quick", action="store_true", help="one timed run each (a smoke test)")
    ap.add_argument("--json", action="store_true", help="end with one JSON line")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat = 1
    problem = make_problem()
    t_ours, (res_ours, cost_ours, it_ours) = best_time(run_ours, problem, args.repeat)
    x_ours = res_ours.x
    t_sp, (x_sp, cost_sp, nfev) = best_time(run_scipy, problem, args.repeat)
    if abs(cost_sp - cost_ours) > COST_RTOL * cost_ours:
        raise SystemExit(f"the two solutions differ: cost {cost_ours!r} (ours) vs {cost_sp!r} "
                         "(scipy)")
    names = problem.layout.free_global
    ratio = t_sp / t_ours
    g = x_ours
    number = 10 if args.quick else 200
    t_lin = _best(lambda: problem.linearize(g), number)
    t_res = _best(lambda: problem.residuals(g), number)
    n = len(names)
    print(f"JunoCam single-swath calibration: {problem.n_rows} stars, free "
          f"{', '.join(names)} (python {platform.python_version()}, numpy {np.__version__})")
    print(f"  ours  (solve_batch LM, analytic Jacobian): {t_ours * 1e3:8.2f} ms, "
          f"{it_ours} iterations, cost {cost_ours:.12g}")
    print(f"  scipy (least_squares, 2-point Jacobian):   {t_sp * 1e3:8.2f} ms, "
          f"{nfev} residual evaluations, cost {cost_sp:.12g}")
    scatter = np.sqrt(2.0 * cost_ours / (2 * problem.n_rows - len(x_ours)))  # px per axis
    print(f"  same minimum: max |x_ours - x_scipy| = "
          f"{np.max(np.abs(x_ours - x_sp) / (res_ours.x_sigma * scatter)):.2e} sigma")
    print(f"  one Jacobian: analytic {t_lin * 1e6:.0f} us; forward differences "
          f"{(n + 1) * t_res * 1e6:.0f} us ({n + 1} residual evaluations of {t_res * 1e6:.0f} us): "
          f"{(n + 1) * t_res / t_lin:.1f}x")
    print(f"  per iteration: ours {t_ours / max(it_ours, 1) * 1e6:.0f} us "
          f"(of which the Jacobian {t_lin * 1e6:.0f} us), scipy "
          f"{t_sp / max(nfev, 1) * 1e6:.0f} us")
    print(f"  ratio scipy / ours: {ratio:.1f}x (target >= 10x)")
    out = {"benchmark": "junocam", "ours_s": t_ours, "scipy_s": t_sp, "ratio": ratio}
    if args.json:
        print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
