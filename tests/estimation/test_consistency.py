"""One suite over every batch, Schur and Kalman estimator (issue 3, item 7).

* Every estimator reaches the same solution (estimates and covariances) on the
  same problem, global-only and with frame-specific attitude.
* Over 500 synthetic trials with known truth, the normalised estimation error
  squared (NEES) of each estimator is chi-square consistent: its mean lies within
  3 standard errors of the number of parameters.
* Alternating estimation is inconsistent by design: its reported covariance
  understates the actual error once the estimates walk.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from alignest.estimation.alternating import estimate_alternating
from alignest.estimation.batch import solve_batch
from alignest.estimation.kalman import solve_kalman
from alignest.estimation.schur import solve_schur
from alignest.simulation.synthetic import focal_plane_problem

TIGHT = {"step_tolerance": 1e-10, "cost_tolerance": 1e-14}
PRIOR_SIGMA = 0.1  # wide Gaussian priors on the globals (posterior sigma ~1e-4)

ESTIMATORS = {
    "gauss-newton": lambda p: solve_batch(p, method="gauss-newton", **TIGHT),
    "levenberg-marquardt": lambda p: solve_batch(p, method="levenberg-marquardt", **TIGHT),
    "newton": lambda p: solve_batch(p, method="newton", **TIGHT),
    "quasi-newton": lambda p: solve_batch(p, method="quasi-newton", **TIGHT),
    "schur-gauss-newton": lambda p: solve_schur(p, method="gauss-newton", **TIGHT),
    "schur-levenberg-marquardt": lambda p: solve_schur(p, method="levenberg-marquardt",
                                                       **TIGHT),
    "kalman": lambda p: solve_kalman(p, max_passes=6, pass_tol=1e-9),
}


def make_problem(rng, attitude: str, *, n_frames=3, stars=20, noise=1e-3):
    """Synthetic problem with priors on every free global, truth drawn from the priors'
    support scale and frame priors (eq 41) when the attitude is estimated."""
    sp = focal_plane_problem(rng, n_frames=n_frames, stars_per_frame=stars, order=2,
                             constraints="shuster-lopes", attitude=attitude, noise=noise,
                             frame_prior_sigma=1e-2 if attitude == "estimated" else None)
    lay = sp.problem.layout
    for name in lay.free_global:
        lay = lay.with_prior(name, 0.0, PRIOR_SIGMA)
    return dataclasses.replace(sp.problem, layout=lay), sp


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_every_estimator_reaches_the_same_solution(attitude):
    prob, _ = make_problem(np.random.default_rng(11), attitude)
    ref = ESTIMATORS["gauss-newton"](prob)
    sig = np.sqrt(np.diag(ref.covariance))
    for name, solve in ESTIMATORS.items():
        res = solve(prob)
        assert res.converged or res.status == "stalled", (name, res.message)
        assert res.names == ref.names
        # estimates agree to 1e-6 sigma, covariances to 1e-6 relative
        np.testing.assert_allclose((res.x - ref.x) / sig, 0.0, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(res.covariance, ref.covariance, rtol=1e-6,
                                   atol=1e-6 * np.max(np.abs(ref.covariance)), err_msg=name)
        if attitude == "estimated":
            fsig = np.sqrt(np.einsum("kii->ki", ref.frame_covariance))
            np.testing.assert_allclose((res.frame_values - ref.frame_values) / fsig, 0.0,
                                       atol=1e-6, err_msg=name)
            np.testing.assert_allclose(res.frame_covariance, ref.frame_covariance, rtol=1e-6,
                                       atol=1e-6 * np.max(np.abs(ref.frame_covariance)),
                                       err_msg=name)
        assert res.chi2 == pytest.approx(ref.chi2, rel=1e-8), name


def _nees(res, truth_g, truth_f):
    d = res.x - truth_g
    g = float(d @ np.linalg.solve(res.covariance, d))
    f = None
    if res.frame_values.size:
        df = res.frame_values - truth_f
        f = np.einsum("ki,ki->k", df, np.linalg.solve(res.frame_covariance, df[..., None])[..., 0])
    return g, f


# NEES runs every estimator at its default tolerances on the same 500 problems
NEES_ESTIMATORS = {
    "gauss-newton": lambda p: solve_batch(p, method="gauss-newton"),
    "levenberg-marquardt": lambda p: solve_batch(p, method="levenberg-marquardt"),
    "newton": lambda p: solve_batch(p, method="newton"),
    "quasi-newton": lambda p: solve_batch(p, method="quasi-newton"),
    "schur-gauss-newton": lambda p: solve_schur(p, method="gauss-newton"),
    "schur-levenberg-marquardt": lambda p: solve_schur(p, method="levenberg-marquardt"),
    "kalman": lambda p: solve_kalman(p, max_passes=4),
}


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_nees_is_chi_square_consistent_over_500_trials(attitude):
    rng = np.random.default_rng(2026 + (attitude == "estimated"))
    trials = 500
    nees_g = {n: [] for n in NEES_ESTIMATORS}
    nees_f = {n: [] for n in NEES_ESTIMATORS}
    dof = {}
    for _ in range(trials):
        prob, sp = make_problem(rng, attitude, n_frames=2, stars=15)
        for name, solve in NEES_ESTIMATORS.items():
            res = solve(prob)
            g, f = _nees(res, sp.truth_global, sp.truth_frame)
            nees_g[name].append(g)
            dof[name] = (len(res.x), res.frame_values.shape[1])
            if f is not None:
                nees_f[name].extend(f)
    for name in NEES_ESTIMATORS:
        for values, k in ((nees_g[name], dof[name][0]), (nees_f[name], dof[name][1])):
            if not len(values):
                continue
            values = np.asarray(values)
            mean, se = values.mean(), values.std(ddof=1) / np.sqrt(len(values))
            assert abs(mean - k) < 3 * se, (name, attitude, mean, k, se)


def test_alternating_reported_covariance_understates_the_walk():
    """Method 1 (redundant 'full' set, alternating): the spread of the estimates grows
    while each team reports its single-frame covariance."""
    rng = np.random.default_rng(5)
    n_frames, trials = 12, 60
    errors, reported = [], []
    for _ in range(trials):
        sp = focal_plane_problem(rng, n_frames=n_frames, stars_per_frame=30, order=2,
                                 constraints="full", noise=1e-2, theta_scale=0.0,
                                 coefficient_scale=0.0)
        res = estimate_alternating(sp.problem)
        theta1, sigma1 = res.history("theta1")
        errors.append(theta1[-2])  # the last theta update (odd frame 11; truth zero)
        reported.append(sigma1[-2])
    actual = np.std(errors, ddof=1)
    assert actual > 1.8 * np.median(reported)
