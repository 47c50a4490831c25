"""Dense batch estimator: recovery, the four methods, priors, convergence reporting, checks."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import (
    BehindSensorError,
    ConvergenceError,
    InputError,
    InsufficientDataError,
    UnobservableError,
)
from alignest.estimation._common import priors_of
from alignest.estimation.batch import _DenseBackend, solve_batch
from alignest.estimation.problem import MeasurementProblem
from alignest.simulation.synthetic import focal_plane_problem
from alignest.testing import numerical_jacobian

METHODS = ("gauss-newton", "levenberg-marquardt", "newton", "quasi-newton")
#: converge on the step only, far below the statistical precision
TIGHT = dict(step_tolerance=1e-7, cost_tolerance=0.0)


def known(seed=0, **kw):
    kw = dict(n_frames=4, stars_per_frame=30, order=2, attitude="known") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw)


def estimated(seed=0, **kw):
    kw = dict(n_frames=5, stars_per_frame=20, order=2, attitude="estimated") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw)


def stacked(res):
    return np.concatenate([res.x, res.frame_values.ravel()])


def dense_information(problem, g, f):
    """J^T J from an explicitly assembled dense whitened Jacobian (independent code)."""
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    lin = problem.linearize(g, f)
    jac = np.zeros((problem.n_rows, problem.model.n_out, ng + k * nf))
    jac[:, :, :ng] = lin.jg
    for i in range(problem.n_rows):
        kk = problem.frame[i]
        jac[i, :, ng + kk * nf: ng + (kk + 1) * nf] = lin.jf[i]
    jac = jac.reshape(-1, ng + k * nf)
    return jac.T @ jac


@pytest.mark.parametrize("make", [known, estimated])
def test_recovers_truth_within_a_few_sigma(make):
    sp = make()
    res = solve_batch(sp.problem)
    assert res.converged and res.status == "converged"
    z = (res.x - sp.truth_global) / res.x_sigma
    assert np.max(np.abs(z)) < 4.5
    if sp.problem.layout.n_free_frame:
        zf = (res.frame_values - sp.truth_frame) / np.sqrt(
            np.diagonal(res.frame_covariance, axis1=1, axis2=2))
        assert np.max(np.abs(zf)) < 4.5
    # chi-square consistent with its dof (the stated noise is the simulated noise)
    assert abs(res.chi2 - res.dof) < 5 * np.sqrt(2 * res.dof)
    assert res.dof == sp.problem.n_measurements - sp.problem.n_free


@pytest.mark.parametrize("make", [known, estimated])
def test_four_methods_reach_the_same_solution(make):
    sp = make(1)
    results = {m: solve_batch(sp.problem, method=m, **TIGHT) for m in METHODS}
    ref = results["gauss-newton"]
    sig = np.concatenate([ref.x_sigma, np.sqrt(np.diagonal(ref.frame_covariance, axis1=1,
                                                                  axis2=2)).ravel()])
    for m, r in results.items():
        assert r.converged, (m, r.message)
        assert r.method == m
        # the same point to 1e-5 sigma (the rounding floor of a cost ~ 1e2 is ~1e-6 sigma)
        assert np.max(np.abs(stacked(r) - stacked(ref)) / sig) < 1e-5
        assert r.chi2 == pytest.approx(ref.chi2, rel=1e-12)
        scale = np.outer(ref.x_sigma, ref.x_sigma)
        assert np.max(np.abs(r.covariance - ref.covariance) / scale) < 1e-6


def test_covariance_is_inverse_of_final_information():
    sp = estimated(2)
    res = solve_batch(sp.problem)
    info = dense_information(sp.problem, res.x, res.frame_values)
    cov = np.linalg.inv(info)
    ng, nf = sp.problem.layout.n_free_global, sp.problem.layout.n_free_frame
    np.testing.assert_allclose(res.covariance, cov[:ng, :ng], rtol=1e-8)
    for k in range(sp.problem.n_frames):
        blk = cov[ng + k * nf: ng + (k + 1) * nf, ng + k * nf: ng + (k + 1) * nf]
        np.testing.assert_allclose(res.frame_covariance[k], blk, rtol=1e-8)


def _cost(problem, x):
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    g, f = x[:ng], x[ng:].reshape(k, nf)
    return 0.5 * problem.chi2(g, f if nf else None)


def test_gradient_of_objective_vanishes_at_estimate_with_priors():
    sp = estimated(3, frame_prior_sigma=2e-3)
    prob = sp.problem
    lay = prob.layout.with_prior("a10", 5e-3, 1e-4).with_prior("b11", -2e-3, 5e-4)
    prob = MeasurementProblem(prob.model, lay, prob.inputs, prob.measurements, frame=prob.frame,
                              n_frames=prob.n_frames, sigma=1e-3,
                              frame_prior_mean=prob.frame_prior_mean,
                              frame_prior_cov=prob.frame_prior_cov)
    res = solve_batch(prob, step_tolerance=1e-10, cost_tolerance=0.0)
    assert res.converged
    x = stacked(res)
    sig = np.concatenate([res.x_sigma, np.sqrt(np.diagonal(res.frame_covariance, axis1=1,
                                                                  axis2=2)).ravel()])
    # the objective is problem.chi2 (its own prior code), differentiated numerically
    grad = numerical_jacobian(lambda v: _cost(prob, v), x, step=1e-3 * sig)
    # a unit (1 sigma) move changes the cost by ~1/2: the gradient is ~0 in sigma units
    assert np.max(np.abs(grad * sig)) < 1e-5
    # priors are pseudo-measurements in the dof: 2 global + 5 frames x 3
    assert res.dof == prob.n_measurements + 2 + 15 - prob.n_free
    # the tight prior on a10 dominates its estimate and sigma
    assert res.value("a10") == pytest.approx(5e-3, abs=3e-4)
    assert res.sigma["a10"] < 1e-4


def test_newton_hessian_sign_matches_numerical_hessian():
    sp = estimated(4)
    prob = sp.problem
    be = _DenseBackend(prob, priors_of(prob), "newton", "linear", 1.0)
    rng = np.random.default_rng(0)
    x = np.concatenate([sp.truth_global, sp.truth_frame.ravel()]) + rng.normal(
        0, 1e-4, prob.n_free)
    st = be.evaluate(x)
    be.hessian(st)
    # Hessian of 1/2 chi2 = J^T J - sum r d2h (Eichstaedt eq 39 with r = z - h)
    num = numerical_jacobian(lambda v: -be._gradient_b(v), x, step=1e-6)
    scale = np.abs(num).max()
    assert np.max(np.abs(st.hessian - num)) < 1e-6 * scale
    # the second-order term matters here (a large-residual point): -S differs from 0
    assert np.max(np.abs(st.hessian - st.data["N"])) > 1e-8 * scale
    qn = _DenseBackend(prob, priors_of(prob), "quasi-newton", "linear", 1.0)
    st2 = qn.evaluate(x)
    qn.hessian(st2)
    assert np.max(np.abs(st2.hessian - st.hessian)) < 1e-6 * scale
    np.testing.assert_array_equal(st2.hessian, st2.hessian.T)


def test_levenberg_marquardt_from_a_poor_start():
    sp = known(5, theta_scale=0.05)
    prob = sp.problem
    bad = np.zeros(prob.layout.n_free_global)
    bad[:3] = [0.3, -0.25, 0.4]  # rad: far from the truth (~0.05)
    good = solve_batch(prob, **TIGHT)
    lm = solve_batch(prob, method="levenberg-marquardt", initial_global=bad, **TIGHT)
    assert lm.converged, lm.message
    assert np.max(np.abs(lm.x - good.x) / good.x_sigma) < 1e-5
    assert lm.iterations > good.iterations


def test_max_iterations_is_reported_not_hidden():
    sp = estimated(6)
    res = solve_batch(sp.problem, max_iterations=1)
    assert not res.converged
    assert res.status == "max-iterations"
    assert "max_iterations = 1" in res.message
    assert res.iterations == 1
    with pytest.raises(ConvergenceError, match="max_iterations = 1") as info:
        solve_batch(sp.problem, max_iterations=1, raise_on_failure=True)
    assert info.value.result.status == "max-iterations"


def test_zero_tolerances_terminate_honestly():
    sp = known(7)
    res = solve_batch(sp.problem, step_tolerance=0.0, cost_tolerance=0.0, max_iterations=40)
    # at the rounding floor the quadratic model predicts no decrease, or no step helps
    assert res.status in ("converged", "stalled"), res.message
    assert res.iterations < 40
    ref = solve_batch(sp.problem, **TIGHT)
    assert np.max(np.abs(res.x - ref.x) / ref.x_sigma) < 1e-5


def test_unobservable_full_constraint_set_names_the_combination():
    sp = known(8, constraints="full")
    with pytest.raises(UnobservableError) as info:
        solve_batch(sp.problem)
    msg = str(info.value)
    assert "theta1 - a11 - b00 - b02" in msg
    assert "3 combination(s)" in msg
    assert len(info.value.combinations) == 3
    first = info.value.combinations[0]
    assert first["theta1"] == pytest.approx(1.0) and first["b00"] == pytest.approx(-1.0)


def test_unobservable_with_estimated_attitude_names_every_frame():
    sp = estimated(9, constraints="full", n_frames=3)
    with pytest.raises(UnobservableError, match=r"theta1\[all frames\] - a11 - b00 - b02"):
        solve_batch(sp.problem)


def test_insufficient_data_names_both_counts():
    sp = known(10, n_frames=1, stars_per_frame=4, order=3)  # 8 measurements, 17 unknowns
    with pytest.raises(InsufficientDataError, match=r"^8 scalar measurements.* 20 free param"):
        solve_batch(sp.problem)


def test_insufficient_data_in_one_frame():
    sp = estimated(11, n_frames=3, stars_per_frame=10)
    prob = sp.problem
    keep = np.flatnonzero((prob.frame != 1) | (np.arange(prob.n_rows) == 10))  # 1 star in frame 1
    sub = MeasurementProblem(prob.model, prob.layout, prob.inputs[keep], prob.measurements[keep],
                             frame=prob.frame[keep], n_frames=3, sigma=1e-3)
    with pytest.raises(InsufficientDataError, match="frame 1 has 2 scalar measurements for its 3"):
        solve_batch(sub)


def test_bad_arguments_are_named():
    sp = known(12)
    with pytest.raises(InputError, match="method"):
        solve_batch(sp.problem, method="simplex")
    with pytest.raises(InputError, match="initial_global"):
        solve_batch(sp.problem, initial_global=np.zeros(3))
    with pytest.raises(InputError, match="initial_global"):
        solve_batch(sp.problem, initial_global=np.full(sp.problem.layout.n_free_global, np.nan))
    with pytest.raises(InputError, match="step_tolerance"):
        solve_batch(sp.problem, step_tolerance=-1.0)
    with pytest.raises(InputError, match="robust loss"):
        solve_batch(sp.problem, method="newton", loss="huber")
    est = estimated(12)
    lay = est.problem.layout.with_prior("theta1", 0.0, 1e-3)
    p2 = MeasurementProblem(est.problem.model, lay, est.problem.inputs, est.problem.measurements,
                            frame=est.problem.frame, sigma=1e-3)
    with pytest.raises(InputError, match="frame_prior_cov"):
        solve_batch(p2)


def test_point_behind_the_focal_plane_at_start_raises():
    sp = known(13)
    g0 = np.zeros(sp.problem.layout.n_free_global)
    g0[1] = 1.7  # theta2 ~ 97 deg: every star behind the focal plane
    with pytest.raises(BehindSensorError, match="initial estimate"):
        solve_batch(sp.problem, initial_global=g0)


def test_robust_loss_downweights_outliers():
    sp = known(14)
    prob = sp.problem
    z = prob.measurements.copy()
    z[[3, 50]] += 0.03  # 30 sigma
    bad = MeasurementProblem(prob.model, prob.layout, prob.inputs, z, frame=prob.frame,
                             n_frames=prob.n_frames, sigma=1e-3)
    plain = solve_batch(bad)
    for loss in ("huber", "cauchy"):
        rob = solve_batch(bad, loss=loss, loss_scale=3.0)
        assert rob.converged, rob.message
        w = rob.extra["weights"]
        assert w[3] < 0.2 and w[50] < 0.2
        if loss == "huber":
            assert np.median(w) == 1.0  # inliers keep full weight
        assert np.max(np.abs(rob.x - sp.truth_global) / rob.x_sigma) < 5
    assert np.max(np.abs(plain.x - sp.truth_global) / plain.x_sigma) > 5
