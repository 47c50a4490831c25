"""Single-swath JunoCam calibration: the compiled fit against scipy with a numeric Jacobian.

Problem: the Appendix A star list of Eichstaedt (2016) (image
JNCE_2014038_00R117_V01) with true catalogue positions (Hipparcos at
2014-02-07), the default configuration (free ``p1 .. p7, K1``), the 76 rows the
corrected calibration keeps, ``B1`` from its three-star start, and every
parameter starting from the settings' ``[initial]`` values (``p1 .. p3 = 0``).
Setting the problem up (catalog, start attitude, which rows) is not timed.

The headline (``ratio``) times **the solve** of that problem, each side
delivering an estimate and its covariance:

* **ours**: the calibration's solver (``calibrate_junocam``'s default,
  :func:`alignest.calibration.junocam_fit.solve_junocam`) on the problem with the
  compiled model (``CompiledJunoCamModel``): solve_batch's Levenberg-Marquardt
  (defaults ``step_tolerance=1e-6`` sigma, ``cost_tolerance=1e-10``) compiled
  whole with the analytic Jacobian of T1-T9, its data and observability checks,
  the covariance and the result object.
* **scipy** (baseline, as before issue 14): ``scipy.optimize.least_squares``
  (``method="trf"``) on the transform-chain residuals a user without the compiled
  model would write (``problem.residuals`` with ``JunoCamModel``, evaluated without
  derivatives) from the same start, with a forward-difference Jacobian
  (``jac="2-point"``, ``n_free`` extra evaluations per Jacobian), ``x_scale="jac"``
  (without it the numeric Jacobian of parameters as different as ``p5`` ~ 1e3 px
  and ``K1`` ~ 1e-8 px^-2 does not reach the minimum) and scipy's default
  tolerances ``ftol = xtol = gtol = 1e-8``, then the covariance
  ``(J^T J)^-1`` from the Jacobian it returns.

Fairness: both must reach the reference minimum cost ``c* = 1/2 sum r^2`` (a
Gauss-Newton solve at ``step_tolerance=1e-10``, not timed) to a relative
``1e-9``; the script exits with an error otherwise. Each side runs at its library
defaults, which meet that; tighter scipy tolerances only cost it iterations
(shown by the tolerance table, which also gives its cost error). Both are timed
the same way: one warm-up each, then ``--repeat`` runs alternating between the two
(so both see the same machine load), the **median** reported. The clock is the
process CPU time (``time.process_time``; BLAS pinned to one thread by
``--blas-threads``, default 1): on a quiet machine it equals the wall time, on a
shared one it leaves out the time spent waiting for a core, which makes the wall
times of these millisecond runs noisy (their medians are printed too). Also
printed: ``solve_batch`` (the general estimator) with the NumPy model (ours before
issue 14) and with the compiled model.

``model_ratio``: one evaluation of the transform chain (``junocam_chain``, the
reference) with its derivatives (values, ``dy_dx``, ``dy_dp``) on the 76 rows,
over the same evaluation of ``CompiledJunoCamModel`` (through the same public
``evaluate``, argument checks included); the second-derivative and values-only
evaluations and the NumPy closed form of ``JunoCamModel`` are printed beside it.

``mc_ratio``: the experiment rate of the JunoCam Monte Carlo kind on the shipped
scenario ``scenarios/junocam_single_vs_multi_swath.toml`` (3 swaths of ~105
blips, 4 methods, predictions included; ``JunoCamEngine.run`` on the same
experiments, ``--mc-experiments`` of them) with the compiled update over the same
engine with ``compiled=False`` (the NumPy closed form ``swath_pixels`` and
products of the stacked Jacobians: the engine as it was before issue 14);
alternating, median of ``--mc-repeat`` runs.

Second comparison, printed but not in the JSON line: **the full calibration**
(``calibrate_junocam``: catalogue directions, three-star start, fit with the
3 x RMS outlier rule -- here three solves, two rejections --, seam check,
observability report), once with the default solver and once with
``solver=`` scipy as above (its result built with ``build_result``), timed the
same way; both must keep and discard the same stars and reach the same RMS.

The script also prints where the time goes: one analytic linearisation of the
problem (``problem.linearize``, NumPy and compiled model) against one residual
evaluation, scipy's Jacobian of ``n_free`` evaluations, the time scipy spends
inside the residual function and in its own linear algebra, and the share of our
solve spent in the compiled loop.

    python benchmarks/bench_junocam.py            # ratio = scipy_s / ours_s
    python benchmarks/bench_junocam.py --json     # last line: one JSON object
    python benchmarks/bench_junocam.py --quick    # one timed run each (smoke test)

Measured (2-core development machine shared with up to 7 other jobs, process
CPU time, medians of the alternating repeats; three runs each):

* before issue 14 (solve_batch with the NumPy model as "ours"): ratio 2.03-2.12x;
  one residual evaluation 53-83 us, one linearisation 122-226 us; the Monte Carlo
  about 51 experiments/s wall (issue 14), 110-190/s CPU;
* compiled, load average 6-9: ratio 14.1x, 16.2x, 16.8x (our solve 0.40-0.71
  ms, scipy 5.6-11.6 ms); model_ratio 28.3x, 37.9x, 34.5x (chain 0.70-1.35
  ms, compiled 25-39 us); mc_ratio 8.28x, 8.95x, 6.89x (610-1084 against
  78-131 experiments/s). The tables are in docs/junocam_calibration.md and
  docs/scenarios.md ("Performance").
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path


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

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # use the alignest of this checkout, installed or not
    sys.path.insert(0, str(REPO))

from scipy.optimize import least_squares  # noqa: E402

from alignest.calibration.junocam import build_layout, calibrate_junocam  # noqa: E402
from alignest.calibration.junocam_fit import solve_junocam  # noqa: E402
from alignest.calibration.junocam_settings import load_settings  # noqa: E402
from alignest.estimation.batch import solve_batch  # noqa: E402
from alignest.estimation.problem import MeasurementProblem  # noqa: E402
from alignest.estimation.result import build_result  # noqa: E402
from alignest.instruments.junocam import JunoCamModel, junocam_chain  # noqa: E402
from alignest.instruments.junocam_compiled import CompiledJunoCamModel  # noqa: E402
from alignest.simulation.junocam import JunoCamEngine, JunoCamKind  # noqa: E402
from alignest.simulation.scenario import load_scenario  # noqa: E402
from alignest.stars.readers import read_hipparcos  # noqa: E402
from alignest.stars.starlist import read_starlist  # noqa: E402

SCENARIO = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01"
MC_SCENARIO = REPO / "scenarios" / "junocam_single_vs_multi_swath.toml"
COST_RTOL = 1e-9
#: scipy's own defaults; they reach the reference cost to ~1e-13 here
SCIPY_TOL = 1e-8
SCIPY_KW = dict(method="trf", jac="2-point", x_scale="jac")


def make_problem(compiled: bool = False):
    """The benchmark problem (module docstring) and what the calibration needs; not timed.
    ``compiled``: with ``CompiledJunoCamModel`` instead of ``JunoCamModel``."""
    starlist = read_starlist(SCENARIO.with_suffix(".csv"))
    settings = load_settings(SCENARIO.with_suffix(".toml"))
    cat = read_hipparcos()
    cal = calibrate_junocam(starlist, settings, catalog=cat)
    used = [r for r in cal.residuals if not r.discarded]
    rows = np.array([r.row for r in used])
    v = cat.unit_vectors(cal.epoch, indices=cat.lookup([r.catalog_id for r in used]))
    cls = CompiledJunoCamModel if compiled else JunoCamModel
    model = cls(settings.config, [r.subframe for r in used], cal.B1)
    layout = build_layout(settings.initial)
    return MeasurementProblem(model, layout, v, starlist.xy[rows]), (starlist, settings, cat)


def compiled_twin(problem: MeasurementProblem) -> MeasurementProblem:
    """The same problem with the compiled model."""
    m = problem.model
    return MeasurementProblem(CompiledJunoCamModel(m.config, m.subframe, m.B1), problem.layout,
                              problem.inputs, problem.measurements)


def run_ours(problem: MeasurementProblem):
    """The calibration's solver (``calibrate_junocam``'s default) on the compiled problem."""
    return solve_junocam(problem, method="levenberg-marquardt")


def scipy_fit(problem: MeasurementProblem, g0, tol: float = SCIPY_TOL, fun=None):
    """least_squares on ``problem.residuals`` and the covariance from its Jacobian."""
    if fun is None:
        def fun(g):
            return problem.residuals(g).ravel()

    res = least_squares(fun, g0, xtol=tol, ftol=tol, gtol=tol, **SCIPY_KW)
    cov = np.linalg.inv(res.jac.T @ res.jac)
    return res, cov


def run_scipy(problem: MeasurementProblem):
    return scipy_fit(problem, problem.layout.initial_global())


def scipy_solver(problem: MeasurementProblem, *, initial_global=None, initial_frame=None,
                 **_):
    """scipy as the calibration's solver: ``solver(problem, **kwargs) -> EstimationResult``."""
    g0 = problem.layout.initial_global() if initial_global is None else initial_global
    res, cov = scipy_fit(problem, np.asarray(g0, dtype=float))
    residuals = None  # z - h at the estimate, from scipy's last residual vector
    sig = problem.sigma
    if sig is None or np.ndim(sig) == 0:
        residuals = res.fun.reshape(problem.n_rows, -1) * (1.0 if sig is None else float(sig))
    return build_result(problem, method="scipy-trf-2-point", g=res.x, cov_g=cov,
                        iterations=int(res.njev), converged=res.status > 0,
                        status="converged" if res.status > 0 else "stalled",
                        message=res.message, extra={"cost": float(res.cost)},
                        residuals=residuals)


def compare(fa, fb, repeat: int):
    """Alternate ``fa`` and ``fb`` ``repeat`` times after one warm-up each.

    Returns the (cpu, wall) times of each, lists of seconds, and the last outputs.
    """
    out_a, out_b = fa(), fb()
    times = {"a": ([], []), "b": ([], [])}
    for _ in range(repeat):
        for key, fn in (("a", fa), ("b", fb)):
            w0, c0 = time.perf_counter(), time.process_time()
            out = fn()
            c1, w1 = time.process_time(), time.perf_counter()
            times[key][0].append(c1 - c0)
            times[key][1].append(w1 - w0)
            if key == "a":
                out_a = out
            else:
                out_b = out
    return times["a"], times["b"], out_a, out_b


def per_call(fn, number: int) -> float:
    """Median CPU time of one call over 5 batches of ``number`` calls."""
    out = []
    for _ in range(5):
        c0 = time.process_time()
        for _ in range(number):
            fn()
        out.append((time.process_time() - c0) / number)
    return statistics.median(out)


def med(v) -> float:
    return float(statistics.median(v))


def time_model(rows: MeasurementProblem, number: int) -> dict:
    """CPU time of one evaluation of the chain, the NumPy model and the compiled model
    on the problem's rows (values; values and both Jacobians; second derivatives)."""
    m = rows.model
    v, p = rows.inputs, np.array(rows.full_params()[0])
    chain = junocam_chain(m.config, m.subframe, m.B1)
    numpy_model = JunoCamModel(m.config, m.subframe, m.B1)
    fast = CompiledJunoCamModel(m.config, m.subframe, m.B1)
    out = {}
    for key, kw, n in (("values", {"jacobians": False}, number),
                       ("first", {}, number), ("second", {"second": True}, max(number // 10, 2))):
        for name, model in (("chain", chain), ("numpy", numpy_model), ("compiled", fast)):
            if name == "numpy" and key != "values":
                kw = {**kw, "input_jacobian": False} if key == "first" else kw
            model.evaluate(v, p, **kw)
            out[name, key] = per_call(lambda model=model, kw=kw: model.evaluate(v, p, **kw),
                                      n if name != "chain" else max(n // 5, 2))
    return out


def time_monte_carlo(experiments: int, repeat: int):
    """Experiments per CPU second of the junocam kind on the shipped scenario, compiled and
    with the NumPy update (alternating, medians), and the two engines' largest
    difference in sigma units."""
    sc = load_scenario(MC_SCENARIO)
    kind = JunoCamKind()
    fast = JunoCamEngine(sc, kind.plans(sc))
    ref = JunoCamEngine(sc, kind.plans(sc), compiled=False)
    streams = [np.random.SeedSequence(sc.seed, spawn_key=(i,)) for i in range(experiments)]
    (cpu_f, wall_f), (cpu_r, wall_r), out_f, out_r = compare(
        lambda: fast.run(streams), lambda: ref.run(streams), repeat)
    sd = np.sqrt(np.einsum("mkii->mki", out_r.covariance_sum) / experiments)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = np.where(sd > 0, np.abs(out_f.estimates - out_r.estimates) / sd, 0.0)
    return (experiments / med(cpu_f), experiments / med(cpu_r), experiments / med(wall_f),
            experiments / med(wall_r), float(np.max(diff)))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=21,
                    help="timed runs per side, alternating (median kept)")
    ap.add_argument("--mc-experiments", type=int, default=200,
                    help="Monte Carlo experiments per timed run (default 200)")
    ap.add_argument("--mc-repeat", type=int, default=3,
                    help="timed Monte Carlo runs per engine, alternating (median kept)")
    ap.add_argument("--quick", action="store_true", help="one timed run each (a smoke test)")
    ap.add_argument("--json", action="store_true", help="end with one JSON line")
    ap.add_argument("--blas-threads", default="1", help="BLAS threads (default 1)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat = 1
        args.mc_experiments = min(args.mc_experiments, 10)
        args.mc_repeat = 1
    problem, (starlist, settings, cat) = make_problem()
    fast = compiled_twin(problem)
    names = problem.layout.free_global
    n = len(names)
    g0 = problem.layout.initial_global()

    # reference minimum (not timed)
    ref = solve_batch(problem, method="gauss-newton", step_tolerance=1e-10, cost_tolerance=0.0)
    c_ref = ref.extra["cost"]

    # -- the solve -------------------------------------------------------------------------
    (cpu_o, wall_o), (cpu_s, wall_s), res_o, (res_s, cov_s) = compare(
        lambda: run_ours(fast), lambda: run_scipy(problem), args.repeat)
    cost_o, cost_s = res_o.extra["cost"], float(res_s.cost)
    for who, c in (("ours", cost_o), ("scipy", cost_s)):
        if abs(c - c_ref) > COST_RTOL * c_ref:
            raise SystemExit(f"{who} did not reach the reference cost: {c!r} vs {c_ref!r} "
                             f"(relative {abs(c - c_ref) / c_ref:.2e} > {COST_RTOL:g})")
    t_o, t_s = med(cpu_o), med(cpu_s)
    ratio = t_s / t_o
    # the general estimator, NumPy model (ours before issue 14) and compiled model
    reps = max(3, args.repeat // 3) if not args.quick else 1
    (cpu_b, _), (cpu_bf, _), res_b, _ = compare(
        lambda: solve_batch(problem, method="levenberg-marquardt"),
        lambda: solve_batch(fast, method="levenberg-marquardt"), reps)
    if abs(res_b.extra["cost"] - cost_o) > COST_RTOL * c_ref:
        raise SystemExit("solve_batch and the compiled fit reach different minima")

    # -- where the time goes (not part of the timed runs) ------------------------------------
    number = 20 if args.quick else 300
    x = res_o.x
    t_lin = per_call(lambda: problem.linearize(x), number)
    t_lin_fast = per_call(lambda: fast.linearize(x), number)
    t_res = per_call(lambda: problem.residuals(x), number)
    calls = [0, 0.0]

    def counted(g):
        c0 = time.process_time()
        r = problem.residuals(g).ravel()
        calls[0] += 1
        calls[1] += time.process_time() - c0
        return r

    c0 = time.process_time()
    scipy_fit(problem, g0, fun=counted)
    t_counted = time.process_time() - c0
    n_calls, in_fun = calls
    share = in_fun / t_counted  # of scipy's time, inside the residual function
    it_o, ev_o = res_o.iterations, res_o.extra["evaluations"]
    njev = int(res_s.njev)
    from alignest.calibration.junocam_fit import _k, _whitening

    s_, off_, b1_, _, pw_ = fast.model.kernel_rows(fast.n_rows)
    lay = fast.layout
    args_ = (fast.inputs, fast.measurements, _whitening(fast), s_, off_, b1_[0], pw_,
             np.ascontiguousarray(lay.T_global), np.ascontiguousarray(lay.offset),
             np.ascontiguousarray(g0))

    def loop():
        return _k.levenberg_marquardt(*args_, max_iterations=50, step_tolerance=1e-6,
                                      cost_tolerance=1e-10, checked=True)

    # the compiled loop alone, timed as our solve is (alternating with scipy's solve, so
    # with the same cold caches) and back to back (warm)
    (cpu_l, _), _, _, _ = compare(loop, lambda: run_scipy(problem), args.repeat)
    t_loop, t_loop_warm = med(cpu_l), per_call(loop, number)

    scatter = np.sqrt(2.0 * cost_o / (2 * problem.n_rows - n))  # px per axis
    dx = np.max(np.abs(res_o.x - res_s.x) / (res_o.x_sigma * scatter))
    dcov = np.max(np.abs(cov_s - res_o.covariance) / np.outer(res_o.x_sigma, res_o.x_sigma))
    print(f"JunoCam single-swath calibration: {problem.n_rows} stars, free {', '.join(names)} "
          f"(python {platform.python_version()}, numpy {np.__version__}, BLAS threads "
          f"{os.environ['OPENBLAS_NUM_THREADS']}, load average "
          f"{os.getloadavg()[0]:.1f})")
    print(f"  times: process CPU, median of {args.repeat} alternating run(s) after a warm-up")
    print(f"  ours  (the calibration's solver: solve_batch's LM compiled with the model): "
          f"{t_o * 1e3:8.3f} ms (wall {med(wall_o) * 1e3:.3f} ms), {it_o} iterations, {ev_o} "
          f"linearisations, cost {cost_o:.12g}")
    print(f"  scipy (least_squares trf, 2-point, x_scale='jac', tol {SCIPY_TOL:g}, chain "
          f"residuals): {t_s * 1e3:8.3f} ms (wall {med(wall_s) * 1e3:.3f} ms), {njev} Jacobians, "
          f"{n_calls} residual evaluations, cost {cost_s:.12g}")
    print(f"  same minimum: reference cost {c_ref:.12g}; relative error ours "
          f"{abs(cost_o - c_ref) / c_ref:.1e}, scipy {abs(cost_s - c_ref) / c_ref:.1e}; "
          f"max |x_ours - x_scipy| = {dx:.2e} sigma; covariances differ by {dcov:.1e} "
          "(in sigma_i sigma_j)")
    print(f"  solve_batch LM (the general estimator, median of {reps}): NumPy model "
          f"{med(cpu_b) * 1e3:.3f} ms ({t_s / med(cpu_b):.2f}x scipy: ours before issue 14), "
          f"compiled model {med(cpu_bf) * 1e3:.3f} ms ({t_s / med(cpu_bf):.2f}x)")
    print(f"  one residual evaluation (NumPy model) {t_res * 1e6:.0f} us; one analytic "
          f"linearisation {t_lin * 1e6:.0f} us (NumPy model), {t_lin_fast * 1e6:.0f} us "
          f"(compiled model, problem.linearize); a forward-difference Jacobian {n} "
          f"evaluations = {n * t_res * 1e6:.0f} us")
    print(f"  our solve: the compiled loop ({ev_o} linearisations, steps, tests) "
          f"{t_loop * 1e6:.0f} us ({t_loop / t_o:.0%}; {t_loop_warm * 1e6:.0f} us back to back), "
          f"the rest {(t_o - t_loop) * 1e6:.0f} us (the checks, the covariance and the result "
          f"object in Python); scipy {t_s / max(njev, 1) * 1e6:.0f} us per Jacobian, "
          f"{share:.0%} of it in {n_calls / njev:.0f} residual evaluations, the rest in "
          "least_squares itself")
    print(f"  ratio scipy / ours: {ratio:.2f}x (target >= 10x)")

    if not args.quick:
        print("  scipy tolerances (ftol = xtol = gtol), one run each:")
        for tol in (1e-8, 1e-10, 1e-12):
            c0 = time.process_time()
            r, _ = scipy_fit(problem, g0, tol)
            dt = time.process_time() - c0
            print(f"    {tol:g}: {int(r.njev)} Jacobians, {int(r.nfev)} trial evaluations, "
                  f"cost error {abs(r.cost - c_ref) / c_ref:.1e}, {dt * 1e3:.2f} ms")

    # -- the model alone ------------------------------------------------------------------------
    tm = time_model(problem, 20 if args.quick else 500)
    model_ratio = tm["chain", "first"] / tm["compiled", "first"]
    print(f"  the model on the {problem.n_rows} rows (one evaluate, CPU): values + dy_dx + dy_dp: "
          f"chain {tm['chain', 'first'] * 1e6:.0f} us, compiled "
          f"{tm['compiled', 'first'] * 1e6:.1f} us: model_ratio {model_ratio:.1f}x (target "
          f">= 20x); second derivatives: chain {tm['chain', 'second'] * 1e6:.0f} us, compiled "
          f"{tm['compiled', 'second'] * 1e6:.1f} us ({tm['chain', 'second'] / tm['compiled', 'second']:.0f}x); "  # noqa: E501
          f"values: chain {tm['chain', 'values'] * 1e6:.0f} us, compiled "
          f"{tm['compiled', 'values'] * 1e6:.1f} us; the NumPy closed form of JunoCamModel: "
          f"values {tm['numpy', 'values'] * 1e6:.0f} us, values + dy_dp "
          f"{tm['numpy', 'first'] * 1e6:.0f} us")

    # -- the Monte Carlo kind -------------------------------------------------------------------
    rate_f, rate_r, wrate_f, wrate_r, mc_diff = time_monte_carlo(args.mc_experiments,
                                                                 args.mc_repeat)
    mc_ratio = rate_f / rate_r
    print(f"  Monte Carlo ({MC_SCENARIO.name}, {args.mc_experiments} experiments, median of "
          f"{args.mc_repeat}): compiled {rate_f:.0f} experiments/s (wall {wrate_f:.0f}), NumPy "
          f"update {rate_r:.0f}/s (wall {wrate_r:.0f}): mc_ratio {mc_ratio:.2f}x (target >= 5x); "
          f"estimates differ by at most {mc_diff:.1e} predicted sigma")

    # -- the full calibration ----------------------------------------------------------------
    reps = 1 if args.quick else max(5, args.repeat // 3)
    (cpu_co, wall_co), (cpu_cs, wall_cs), cal_o, cal_s = compare(
        lambda: calibrate_junocam(starlist, settings, catalog=cat),
        lambda: calibrate_junocam(starlist, settings, catalog=cat, solver=scipy_solver), reps)
    kept_o = [r.row for r in cal_o.residuals if not r.discarded]
    kept_s = [r.row for r in cal_s.residuals if not r.discarded]
    if kept_o != kept_s or abs(cal_o.rms_px - cal_s.rms_px) > COST_RTOL * cal_o.rms_px:
        raise SystemExit(f"the two calibrations differ: {len(kept_o)} vs {len(kept_s)} stars "
                         f"kept, RMS {cal_o.rms_px!r} vs {cal_s.rms_px!r} px")
    t_co, t_cs = med(cpu_co), med(cpu_cs)
    print(f"  full calibration (start, {len(cal_o.estimate.rejected) + 1} solves with "
          f"{len(cal_o.estimate.rejected)} rejections, seam check, observability; median of "
          f"{reps}): ours {t_co * 1e3:.2f} ms (wall {med(wall_co) * 1e3:.2f}), scipy as the "
          f"solver {t_cs * 1e3:.2f} ms (wall {med(wall_cs) * 1e3:.2f}): {t_cs / t_co:.2f}x; "
          f"same {len(kept_o)} stars kept, RMS {cal_o.rms_px:.6f} px")

    out = {"benchmark": "junocam", "ours_s": t_o, "scipy_s": t_s, "ratio": ratio,
           "model_ratio": model_ratio, "model_s": tm["compiled", "first"],
           "chain_s": tm["chain", "first"], "mc_ratio": mc_ratio, "mc_rate": rate_f,
           "mc_baseline_rate": rate_r}
    if args.json:
        print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
