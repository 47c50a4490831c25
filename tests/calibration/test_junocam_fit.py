"""solve_junocam (the compiled Levenberg-Marquardt fit) against solve_batch."""

import re
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam import build_layout, calibrate_junocam
from alignest.calibration.junocam_fit import compiled_fit_applies, solve_junocam
from alignest.calibration.junocam_settings import load_settings
from alignest.errors import (
    BehindSensorError,
    ConvergenceError,
    InsufficientDataError,
    UnobservableError,
)
from alignest.estimation._iterate import SingularInformationError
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


def synthetic(rows, subframes, sigma=None):
    """12 stars spread across the field of subframe 0's camera, seen in ``subframes``,
    their pixels the model's at the Appendix A estimate (noise free): the same problem
    with the NumPy and the compiled model."""
    cfg, B1 = rows["settings"].config, rows["B1"]
    rng = np.random.default_rng(1)
    c = np.column_stack([rng.uniform(-0.15, 0.15, 12), rng.uniform(-0.02, 0.02, 12),
                         -np.ones(12)])
    v = (c / np.linalg.norm(c, axis=1)[:, None]) @ B1  # B1^T c: in front of the camera
    lay = build_layout(rows["settings"].initial)
    x = solve_junocam(problems(rows)[1]).x
    s = np.asarray(subframes)
    xy = CompiledJunoCamModel(cfg, s, B1).evaluate(v, lay.full(x)).y
    return [MeasurementProblem(m, lay, v, xy, sigma=sigma)
            for m in (JunoCamModel(cfg, s, B1), CompiledJunoCamModel(cfg, s, B1))], x


def spy_on_check(monkeypatch):
    from alignest.calibration import junocam_fit

    calls = []
    real = junocam_fit.check_observability

    def spy(*a, **kw):
        calls.append(1)
        return real(*a, **kw)

    monkeypatch.setattr(junocam_fit, "check_observability", spy)
    return calls


def test_observability_check_as_solve_batch(rows, monkeypatch):
    """The compiled pre-check skips the dense check only where it certainly passes:
    a well-determined problem runs without it, a weakly determined one is checked
    (and fitted as solve_batch fits it), an undetermined one is refused with
    solve_batch's message and null direction."""
    from alignest.instruments import _junocam_kernels as kernels

    calls = spy_on_check(monkeypatch)
    solve_junocam(problems(rows)[1])  # the Appendix A rows: certainly full rank
    assert calls == []
    # p4 (the subframe rotation, eq 72) seen only through three rows of subframe 2 whose
    # sigma is 1e5 px: the other rows (subframe 1) confuse it with p1 .. p3
    s = np.ones(12, dtype=int)
    s[:3] = 2
    for sig, determined in ((1e5, True), (1e7, False)):
        sigma = np.ones((12, 2))
        sigma[:3] = sig
        (numpy_problem, compiled), _ = synthetic(rows, s, sigma)
        for p in (numpy_problem, compiled):
            calls.clear()
            if determined:
                ref = solve_batch(p, method=LM)
                got = solve_junocam(p)
                assert (got.status, got.iterations) == (ref.status, ref.iterations)
                assert got.converged
                np.testing.assert_array_less(np.abs(got.x - ref.x) / ref.x_sigma, 1e-6)
            else:
                with pytest.raises(UnobservableError) as ref:
                    solve_batch(p, method=LM)
                with pytest.raises(UnobservableError) as got:
                    solve_junocam(p)
                assert str(got.value) == str(ref.value)
                assert got.value.combinations == ref.value.combinations
                assert "p4" in got.value.combinations[0]
            assert calls == ([1] if p is compiled else [])  # the NumPy model: solve_batch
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


def test_every_outcome_of_the_compiled_loop(rows, monkeypatch):
    """Each way the compiled loop ends: the status, the words (iterate's), and
    raise_on_failure for those that did not converge."""
    from alignest.instruments import _junocam_kernels as kernels

    numpy_problem, compiled = problems(rows)
    ends = {  # options -> (status, the words the message starts with)
        (("step_tolerance", 1e-2),): ("converged", "the Gauss-Newton step (largest component"),
        (): ("converged", "the Gauss-Newton step predicts a relative cost decrease"),
        (("cost_tolerance", 1e-3),): ("converged", "relative cost change"),
        (("max_iterations", 2),): ("max-iterations", "stopped after max_iterations = 2"),
    }
    for opts, (status, words) in ends.items():
        got = solve_junocam(compiled, **dict(opts))
        ref = solve_batch(numpy_problem, method=LM, **dict(opts))
        assert got.status == ref.status == status and words in got.message
        assert got.converged == (status == "converged")
    # diverged: noise-free pixels and no tolerance: at the rounding floor no step
    # decreases the cost and the damping grows past its bound
    (numpy_problem, compiled), x = synthetic(rows, np.arange(12) % 5 + 1)
    for p, solve in ((compiled, solve_junocam),
                     (numpy_problem, lambda p, **kw: solve_batch(p, method=LM, **kw))):
        got = solve(p, step_tolerance=0.0, cost_tolerance=0.0, max_iterations=500)
        assert got.status == "stalled" and not got.converged
        assert re.fullmatch(r"stalled after \d+ iteration\(s\): no step decreases the cost "
                            r"even with damping mu = \S+", got.message)
        assert float(got.message.split("= ")[-1]) > 1e16
        np.testing.assert_allclose(got.x, x, rtol=1e-9)
        with pytest.raises(ConvergenceError, match="levenberg-marquardt: stalled after"):
            solve(p, step_tolerance=0.0, cost_tolerance=0.0, max_iterations=500,
                  raise_on_failure=True)
    # singular: every row in subframe 0, where p4 (eq 72) changes nothing: the Cholesky
    # factorisation breaks down at p4, in the kernel as in LAPACK
    (numpy_problem, compiled), x = synthetic(rows, np.zeros(12, dtype=int))
    lay = compiled.layout
    out = kernels.levenberg_marquardt(
        compiled.inputs, compiled.measurements, np.ones((12, 2)),
        *compiled.model.kernel_rows(12)[:3], compiled.model.kernel_rows(12)[4],
        lay.T_global, lay.offset, x, max_iterations=5, step_tolerance=1e-6,
        cost_tolerance=1e-10)
    assert out["code"] == kernels.LM_NOT_PD and out["minor"] == 4
    msgs = set()
    for p, solve in ((compiled, solve_junocam),
                     (compiled, lambda p, **kw: solve_batch(p, method=LM, **kw))):
        with pytest.raises(SingularInformationError) as err:
            solve(p, check=False)
        assert isinstance(err.value, UnobservableError) and err.value.index == 3
        msgs.add(str(err.value))
    from alignest.estimation import batch  # solve_batch's other dense backend: the same

    monkeypatch.setattr(batch, "SMALL_PARAMETERS", 0)
    with pytest.raises(SingularInformationError) as err:
        solve_batch(compiled, method=LM, check=False)
    msgs.add(str(err.value))
    assert msgs == {"the information matrix is not positive definite (leading minor 4): "
                    "free parameter 'p4' is not determined by the data given the "
                    "parameters before it (fix it, or add measurements that constrain it)"}
    with pytest.raises(UnobservableError, match=r"\(p4\)"):  # checked: the null direction
        solve_junocam(compiled)


def test_iteration_limit_sizes_nothing(rows, monkeypatch):
    """A huge max_iterations allocates nothing by it (the history grows with the
    accepted steps); a limit that is not an integer >= 0 is refused by name."""
    from alignest.errors import InputError
    from alignest.instruments import _junocam_kernels as kernels

    numpy_problem, compiled = problems(rows)
    ref = solve_junocam(compiled)
    for big in (10**12, 2**63 - 1, 10**30):  # an empty history of 10^12 costs is 8 TB
        got = solve_junocam(compiled, max_iterations=big)
        assert got.extra["cost_history"] == ref.extra["cost_history"]
        assert got.iterations == ref.iterations == 8
    for bad in (-1, 2.5, True, "50", None):
        with pytest.raises(InputError, match="max_iterations must be an integer >= 0"):
            solve_junocam(compiled, max_iterations=bad)
        with pytest.raises(ValueError, match="max_iterations must be an integer >= 0"):
            kernels._iteration_limit(bad)
    assert kernels._iteration_limit(10**30) == 2**62
    # a history that starts with one entry grows on every accepted step: same costs
    monkeypatch.setattr(kernels, "_HISTORY_START", 1)
    tiny = solve_junocam(compiled, max_iterations=10**12)
    assert tiny.extra["cost_history"] == ref.extra["cost_history"]
    assert len(ref.extra["cost_history"]) == 9


def test_one_set_of_levenberg_marquardt_constants(rows, monkeypatch):
    """The compiled loop takes its constants from alignest.estimation._iterate (one
    definition): changing them there changes both solvers alike."""
    from alignest.estimation import _iterate

    numpy_problem, compiled = problems(rows)
    default = solve_junocam(compiled)
    monkeypatch.setattr(_iterate, "LM_INITIAL_DAMPING", 30.0)
    monkeypatch.setattr(_iterate, "LM_SHRINK_LIMIT", 0.9)
    got, ref = solve_junocam(compiled), solve_batch(numpy_problem, method=LM)
    assert_same_result(got, ref)
    assert got.iterations > default.iterations + 3
    assert got.extra["damping"] != pytest.approx(default.extra["damping"])
