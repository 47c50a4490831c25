"""The small dense path of solve_batch gives the general path's results to rounding.

``solve_batch`` solves problems of at most ``SMALL_PARAMETERS`` free parameters with
one dense Jacobian per iteration (``_SmallDenseBackend``); with the limit at 0 every
problem takes the general sparse assembly (``_DenseBackend``). Both must take the
same steps and end at the same estimates and covariances to 1e-12.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import alignest.estimation.batch as batch
from alignest.calibration.junocam import calibrate_junocam
from alignest.calibration.junocam_settings import load_settings
from alignest.errors import UnobservableError
from alignest.estimation._common import priors_of
from alignest.estimation.batch import (
    _DenseBackend,
    _sequential_gram,
    _SmallDenseBackend,
    solve_batch,
)
from alignest.estimation.problem import MeasurementProblem
from alignest.simulation.synthetic import focal_plane_problem
from alignest.stars.starlist import read_starlist

RTOL = 1e-12


def general(monkeypatch, problem, **kw):
    with monkeypatch.context() as m:
        m.setattr(batch, "SMALL_PARAMETERS", 0)
        assert not _SmallDenseBackend.applies(problem)
        return solve_batch(problem, **kw)


def assert_same(fast, slow):
    assert fast.iterations == slow.iterations
    assert fast.status == slow.status and fast.converged == slow.converged
    assert fast.extra["evaluations"] == slow.extra["evaluations"]
    assert fast.extra["cost_history"] == slow.extra["cost_history"]
    sig = np.sqrt(np.diag(slow.covariance))
    np.testing.assert_allclose(fast.x, slow.x, rtol=RTOL, atol=RTOL * sig.max())
    np.testing.assert_allclose(fast.covariance, slow.covariance, rtol=RTOL,
                               atol=RTOL * np.abs(slow.covariance).max())
    if slow.frame_values.size:
        np.testing.assert_allclose(fast.frame_values, slow.frame_values, rtol=RTOL,
                                   atol=RTOL * np.abs(slow.frame_values).max())
        np.testing.assert_allclose(fast.frame_covariance, slow.frame_covariance, rtol=RTOL,
                                   atol=RTOL * np.abs(slow.frame_covariance).max())
    np.testing.assert_allclose(fast.residuals, slow.residuals, rtol=RTOL,
                               atol=RTOL * np.abs(slow.residuals).max())
    assert fast.chi2 == pytest.approx(slow.chi2, rel=RTOL)
    assert fast.extra["cost"] == pytest.approx(slow.extra["cost"], rel=RTOL)
    assert fast.dof == slow.dof
    for name, s in slow.sigma.items():
        assert (fast.sigma[name] is None) == (s is None)
        if s is not None:
            assert fast.sigma[name] == pytest.approx(s, rel=RTOL)


def known(seed, **kw):
    kw = dict(n_frames=4, stars_per_frame=30, order=2, attitude="known") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw).problem


def estimated(seed, **kw):
    kw = dict(n_frames=4, stars_per_frame=20, order=2, attitude="estimated") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw).problem


def with_priors(seed):
    p = estimated(seed, frame_prior_sigma=2e-3)
    lay = p.layout.with_prior("a10", 5e-3, 1e-4).with_prior("b11", -2e-3, 5e-4)
    return MeasurementProblem(p.model, lay, p.inputs, p.measurements, frame=p.frame,
                              n_frames=p.n_frames, sigma=1e-3,
                              frame_prior_mean=p.frame_prior_mean,
                              frame_prior_cov=p.frame_prior_cov)


def per_axis_noise(seed):
    p = known(seed)
    rng = np.random.default_rng(seed + 100)
    sig = rng.uniform(0.5e-3, 2e-3, size=(p.n_rows, 2))
    return MeasurementProblem(p.model, p.layout, p.inputs, p.measurements, frame=p.frame,
                              n_frames=p.n_frames, sigma=sig)


def full_covariance(seed):
    p = known(seed)
    c = np.array([[1.0, 0.3], [0.3, 2.0]]) * 1e-6
    return MeasurementProblem(p.model, p.layout, p.inputs, p.measurements, frame=p.frame,
                              n_frames=p.n_frames, covariance=np.broadcast_to(c, (p.n_rows, 2, 2)))


def unsorted_frames(seed):
    p = estimated(seed)
    perm = np.random.default_rng(seed).permutation(p.n_rows)
    return MeasurementProblem(p.model, p.layout, p.inputs[perm], p.measurements[perm],
                              frame=p.frame[perm], n_frames=p.n_frames, sigma=1e-3)


PROBLEMS = {
    "known": lambda: known(1),
    "estimated": lambda: estimated(2),
    "priors": lambda: with_priors(3),
    "per-axis sigma": lambda: per_axis_noise(4),
    "full covariance": lambda: full_covariance(5),
    "order 3": lambda: known(6, order=3),
    "unsorted frames": lambda: unsorted_frames(10),
}


@pytest.mark.parametrize("name", list(PROBLEMS))
@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt", "quasi-newton",
                                    "newton"])
def test_small_path_equals_general_path(monkeypatch, name, method):
    problem = PROBLEMS[name]()
    assert _SmallDenseBackend.applies(problem)
    fast = solve_batch(problem, method=method)
    slow = general(monkeypatch, problem, method=method)
    assert fast.converged, fast.message
    assert_same(fast, slow)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
def test_small_path_equals_general_path_robust(monkeypatch, loss, method):
    p = known(7)
    z = p.measurements.copy()
    z[[3, 50]] += 0.03
    bad = MeasurementProblem(p.model, p.layout, p.inputs, z, frame=p.frame,
                             n_frames=p.n_frames, sigma=1e-3)
    fast = solve_batch(bad, method=method, loss=loss, loss_scale=3.0)
    slow = general(monkeypatch, bad, method=method, loss=loss, loss_scale=3.0)
    assert_same(fast, slow)
    np.testing.assert_allclose(fast.extra["weights"], slow.extra["weights"], rtol=RTOL)


def test_small_path_equals_general_path_from_a_poor_start(monkeypatch):
    p = known(8, theta_scale=0.05)
    bad = np.zeros(p.layout.n_free_global)
    bad[:3] = [0.3, -0.25, 0.4]
    kw = dict(method="levenberg-marquardt", initial_global=bad, step_tolerance=1e-7,
              cost_tolerance=0.0)
    assert_same(solve_batch(p, **kw), general(monkeypatch, p, **kw))


def test_small_path_raises_the_same_unobservable_error(monkeypatch):
    p = known(9, constraints="full")
    with pytest.raises(UnobservableError) as fast:
        solve_batch(p)
    with pytest.raises(UnobservableError) as slow:
        general(monkeypatch, p)
    assert str(fast.value) == str(slow.value)
    assert fast.value.combinations == slow.value.combinations


def test_junocam_calibration(monkeypatch):
    """The whole corrected calibration (rejection, seam passes) both ways."""
    scen = Path(__file__).resolve().parents[2] / "scenarios" / "junocam" / \
        "JNCE_2014038_00R117_V01"
    starlist = read_starlist(scen.with_suffix(".csv"))
    settings = load_settings(scen.with_suffix(".toml"))
    fast = calibrate_junocam(starlist, settings)
    with monkeypatch.context() as m:
        m.setattr(batch, "SMALL_PARAMETERS", 0)
        slow = calibrate_junocam(starlist, settings)
    assert fast.n_used == slow.n_used and fast.n_discarded == slow.n_discarded
    for n in fast.names:
        assert fast.values[n] == pytest.approx(slow.values[n], rel=RTOL, abs=1e-300)
        if slow.sigma[n] is not None:
            assert fast.sigma[n] == pytest.approx(slow.sigma[n], rel=1e-10)
    np.testing.assert_allclose(fast.estimate.covariance, slow.estimate.covariance, rtol=RTOL,
                               atol=RTOL * np.abs(slow.estimate.covariance).max())
    assert fast.rms_px == pytest.approx(slow.rms_px, rel=RTOL)


@pytest.mark.parametrize("m, q", [(2, 2), (7, 3), (152, 9), (240, 16), (1000, 33), (500, 65)])
def test_gram_sums_rows_in_order(m, q):
    rng = np.random.default_rng(m + q)
    P = rng.normal(size=(m, q)) * np.exp(4 * rng.normal(size=q))
    ref = np.zeros((q, q))
    for k in range(m):  # the order of the sparse product: row after row
        ref += np.outer(P[k], P[k])
    np.testing.assert_array_equal(_sequential_gram(P), ref)


@pytest.mark.parametrize("name", list(PROBLEMS))
@pytest.mark.parametrize("loss", ["linear", "huber"])
def test_normal_equations_bit_identical(name, loss):
    problem = PROBLEMS[name]()
    pr = priors_of(problem)
    lay = problem.layout
    x = np.concatenate([lay.initial_global(), lay.initial_frame(problem.n_frames).ravel()
                        if lay.n_free_frame else []])
    x = x + 1e-4 * np.random.default_rng(0).normal(size=x.size)
    a = _DenseBackend(problem, pr, "gauss-newton", loss, 3.0).evaluate(x)
    b = _SmallDenseBackend(problem, pr, "gauss-newton", loss, 3.0).evaluate(x)
    np.testing.assert_array_equal(b.data["N"], a.data["N"])
    np.testing.assert_array_equal(b.b, a.b)
    assert b.cost == a.cost
    if loss != "linear":
        np.testing.assert_array_equal(b.data["weights"], a.data["weights"])


def test_full_rank_test_is_never_certain_of_an_empty_matrix():
    from alignest.estimation.checks import information_full_rank

    assert not information_full_rank(np.zeros((0, 0)))
    assert not information_full_rank(np.diag([1.0, 0.0]))
    assert not information_full_rank(np.array([[1.0, 1.0], [1.0, 1.0]]))
    assert information_full_rank(np.diag([1.0, 1e-6]))
