"""solve_junocam (the compiled Levenberg-Marquardt fit) against solve_batch."""

import re
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam import build_layout, calibrate_junocam
from alignest.calibration.junocam_fit import compiled_fit_applies, solve_junocam
from alignest.calibration.junocam_settings import load_settings
from alignest.errors import BehindSensorError, ConvergenceError, InsufficientDataError
from alignest.estimation.batch import solve_batch
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.robust import reject_outliers
from alignest.instruments.junocam import JunoCamModel
from alignest.instruments.junocam_compiled import CompiledJunoCamModel
from alignest.stars.readers import read_hipparcos
from alignest.stars.starlist import read_starlist

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "junocam" / \
    "JNCE_2014038_00R117_V01"
LM = "levenberg-marquardt"


@pytest.fixture(scope="module")
def rows():
    """The 76 rows the corrected calibration keeps, as in benchmarks/bench_junocam.py."""
    starlist = read_starlist(SCENARIO.with_suffix(".csv"))
    settings = load_settings(SCENARIO.with_suffix(".toml"))
    cat = read_hipparcos()
    cal = calibrate_junocam(starlist, settings, catalog=cat)
    used = [r for r in cal.residuals if not r.discarded]
    v = cat.unit_vectors(cal.epoch, indices=cat.lookup([r.catalog_id for r in used]))
    xy = starlist.xy[np.array([r.row for r in used])]
    return dict(settings=settings, v=v, xy=xy, s=np.array([r.subframe for r in used]),
                B1=cal.B1, starlist=starlist, cat=cat)


def problems(rows, layout=None, **kw):
    """The same problem with the NumPy model (solve_batch's) and the compiled one."""
    cfg = rows["settings"].config
    layout = build_layout(rows["settings"].initial) if layout is None else layout
    out = []
    for model in (JunoCamModel(cfg, rows["s"], rows["B1"]),
                  CompiledJunoCamModel(cfg, rows["s"], rows["B1"])):
        out.append(MeasurementProblem(model, layout, rows["v"], rows["xy"], **kw))
    return out


def assert_same_result(got, ref, x_sigma=1e-9):
    assert got.method == ref.method == LM
    assert got.names == ref.names
    assert (got.status, got.converged, got.iterations) == (ref.status, ref.converged,
                                                           ref.iterations)
    number = re.compile(r"[-+]?\d+(\.\d*)?(e[-+]?\d+)?")
    assert number.sub("#", got.message) == number.sub("#", ref.message)  # words the same
    assert set(got.extra) == set(ref.extra)
    assert got.extra["evaluations"] == ref.extra["evaluations"]
    assert got.extra["loss"] == ref.extra["loss"] == "linear"
    np.testing.assert_allclose(got.extra["cost_history"], ref.extra["cost_history"],
                               rtol=1e-11)
    np.testing.assert_allclose(got.extra["damping"], ref.extra["damping"], rtol=1e-6)
    np.testing.assert_array_less(np.abs(got.x - ref.x) / ref.x_sigma, x_sigma)
    rel = np.abs(got.covariance - ref.covariance) / np.outer(ref.x_sigma, ref.x_sigma)
    assert rel.max() < 1e-9
    np.testing.assert_allclose(got.residuals, ref.residuals, rtol=0, atol=1e-9)
    assert got.chi2 == pytest.approx(ref.chi2, rel=1e-11) and got.dof == ref.dof
    for n in ref.values:
        assert got.values[n] == pytest.approx(ref.values[n], rel=1e-12, abs=1e-15)


def test_appendix_a_fit_equals_solve_batch(rows):
    numpy_problem, compiled = problems(rows)
    assert compiled_fit_applies(compiled) and not compiled_fit_applies(numpy_problem)
    ref = solve_batch(numpy_problem, method=LM)
    got = solve_junocam(compiled)
    assert_same_result(got, ref)
    assert got.converged and got.iterations == 8
    # the general estimator with the compiled model gives the same too
    assert_same_result(solve_batch(compiled, method=LM), ref)


def test_fixed_tied_free_k2_per_row_sigma_and_warm_start(rows):
    lay = build_layout(rows["settings"].initial, fix={"p7": 600.0}, free=["K2"])
    sigma = np.linspace(0.5, 1.5, len(rows["v"]))
    numpy_problem, compiled = problems(rows, lay, sigma=sigma)
    assert_same_result(solve_junocam(compiled), solve_batch(numpy_problem, method=LM))
    # a tie p6 = p7 + 200 through the layout map
    tied = build_layout(rows["settings"].initial).tie("p6", {"p7": 1.0}, 200.0)
    numpy_problem, compiled = problems(rows, tied, sigma=(0.7, 1.1) * np.ones((76, 2)))
    assert compiled_fit_applies(compiled)
    assert_same_result(solve_junocam(compiled), solve_batch(numpy_problem, method=LM))
    g0 = solve_batch(numpy_problem, method=LM).x * (1 + 1e-4)
    assert_same_result(solve_junocam(compiled, initial_global=g0),
                       solve_batch(numpy_problem, method=LM, initial_global=g0))


def test_iteration_limit_and_raise_on_failure_like_solve_batch(rows):
    numpy_problem, compiled = problems(rows)
    ref = solve_batch(numpy_problem, method=LM, max_iterations=2)
    got = solve_junocam(compiled, max_iterations=2)
    assert got.status == ref.status == "max-iterations" and not got.converged
    assert got.message.split(" by ")[0] == ref.message.split(" by ")[0]
    np.testing.assert_allclose(got.x, ref.x, rtol=1e-10)
    with pytest.raises(ConvergenceError, match="levenberg-marquardt: stopped after") as exc:
        solve_junocam(compiled, max_iterations=2, raise_on_failure=True)
    assert exc.value.result.status == "max-iterations"
    for tol in ({"step_tolerance": 1e-2}, {"cost_tolerance": 1e-3}):
        assert_same_result(solve_junocam(compiled, **tol), solve_batch(numpy_problem,
                                                                       method=LM, **tol))


def test_outlier_rule_with_the_compiled_fit(rows):
    xy = rows["xy"].copy()
    xy[[10, 40]] += [[8.0, -6.0], [-5.0, 3.0]]  # two gross outliers
    numpy_problem, compiled = problems({**rows, "xy": xy})
    ref = reject_outliers(lambda p, **kw: solve_batch(p, method=LM, **kw), numpy_problem, k=3.0)
    got = reject_outliers(solve_junocam, compiled, k=3.0)
    assert [r.row for r in got.rejected] == [r.row for r in ref.rejected]
    assert {10, 40} <= {r.row for r in got.rejected}
    np.testing.assert_array_less(np.abs(got.x - ref.x) / ref.x_sigma, 1e-9)
    assert got.iterations == ref.iterations


def test_other_problems_go_to_solve_batch(rows):
    numpy_problem, compiled = problems(rows)
    # another model, another method, a robust loss, a prior: solve_batch itself
    for p, kw in ((numpy_problem, {}), (compiled, {"method": "gauss-newton"}),
                  (compiled, {"loss": "huber", "loss_scale": 2.0})):
        ref = solve_batch(p, **{"method": LM, **kw})
        got = solve_junocam(p, **kw)
        assert got.message == ref.message and np.array_equal(got.x, ref.x)
    lay = build_layout(rows["settings"].initial).with_prior("p5", 1480.0, 5.0)
    numpy_problem, compiled = problems(rows, lay)
    assert np.array_equal(solve_junocam(compiled).x, solve_batch(compiled, method=LM).x)


def test_errors_are_solve_batchs(rows):
    numpy_problem, compiled = problems(rows)
    few = MeasurementProblem(compiled.model.select_rows([0, 1, 2]), compiled.layout,
                             rows["v"][:3], rows["xy"][:3])
    with pytest.raises(InsufficientDataError) as got:
        solve_junocam(few)
    with pytest.raises(InsufficientDataError) as ref:
        solve_batch(few, method=LM)
    assert str(got.value) == str(ref.value)
    # a start where a star is behind the camera: solve_batch's message, naming the row
    v = rows["v"].copy()
    v[5] *= -1.0
    for p in problems({**rows, "v": v}):
        with pytest.raises(BehindSensorError, match="at the initial estimate"):
            solve_junocam(p)


def test_calibration_uses_the_compiled_fit(rows):
    from alignest.calibration import junocam as cal_mod

    st = rows["settings"]
    got = calibrate_junocam(rows["starlist"], st, catalog=rows["cat"])
    ref = calibrate_junocam(rows["starlist"], st, catalog=rows["cat"],
                            solver=lambda p, **kw: solve_batch(p, method=LM, **kw))
    assert [r.discarded for r in got.residuals] == [r.discarded for r in ref.residuals]
    for n in ref.values:
        assert got.values[n] == pytest.approx(ref.values[n], rel=1e-11, abs=1e-15)
    assert got.rms_px == pytest.approx(ref.rms_px, rel=1e-11)
    assert type(got.estimate.extra) is dict and got.estimate.method == LM
    seen = []
    default = cal_mod._default_solver()

    def spy(problem, **kw):
        seen.append(compiled_fit_applies(problem))
        return default(problem, **kw)

    calibrate_junocam(rows["starlist"], st, catalog=rows["cat"], solver=spy)
    assert seen and all(seen)


def test_observability_check_as_solve_batch(rows):
    """A weakly determined problem (5 stars of one region): the compiled pre-check defers
    to solve_batch's checks, which decide and word the outcome."""
    from alignest.errors import UnobservableError
    from alignest.instruments import _junocam_kernels as kernels

    order = np.argsort(rows["xy"][:, 1])[:5]
    sub = {**rows, "v": rows["v"][order], "xy": rows["xy"][order], "s": rows["s"][order]}
    numpy_problem, compiled = problems(sub)
    try:
        ref = solve_batch(numpy_problem, method=LM)
    except UnobservableError as exc:
        with pytest.raises(UnobservableError) as got:
            solve_junocam(compiled)
        assert str(got.value) == str(exc)
    else:  # determined, weakly: the same outcome (rounding decides the damping's digits)
        got = solve_junocam(compiled)
        assert (got.status, got.iterations) == (ref.status, ref.iterations)
        np.testing.assert_array_less(np.abs(got.x - ref.x) / ref.x_sigma, 1e-6)
    # the kernel's eigenvalue ratio equals numpy's (the pre-check's premise)
    rng = np.random.default_rng(4)
    for n in (1, 3, 8, 12):
        a = rng.normal(size=(3 * n, n)) * 10.0 ** rng.uniform(-6, 6, n)
        if n > 1:
            a[:, -1] = a[:, 0] + 1e-6 * a[:, -1]  # nearly dependent columns
        info = a.T @ a
        d = np.sqrt(np.diag(info))
        lam = np.linalg.eigvalsh(info / np.outer(d, d))
        got = kernels._scaled_min_ratio(info, np.empty((n, n)))
        assert abs(got - lam[0] / lam[-1]) < 1e-14
    assert kernels._scaled_min_ratio(np.diag([1.0, 0.0]), np.empty((2, 2))) == -1.0
