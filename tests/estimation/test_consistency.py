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
NEES_TRIALS = 500
NEES_REFERENCE = "gauss-newton"  # the cheapest: run on every trial
PAIRED_STEP = 50  # the others run on the first 50, 100, ... trials
SE_INFLATION = 1.01  # largest standard error allowed, relative to all 500 trials'


def _paired_mean(ref: np.ndarray, diff: np.ndarray) -> tuple[float, float, float]:
    """Mean NEES of an estimator from the reference's NEES on every sample (``ref``)
    and the estimator-minus-reference differences on the first ``len(diff)``
    (two-phase sampling with the reference as control variate).

    Returns the mean, its standard error, and the standard error the estimator's own
    NEES on every sample would give (the fixed design), both estimated.
    """
    n_all, n = len(ref), len(diff)
    var_ref = np.var(ref, ddof=1)
    var_d = np.var(diff, ddof=1)
    cov = np.cov(ref[:n], diff, ddof=1)[0, 1]
    se = np.sqrt(var_ref / n_all + var_d / n + 2.0 * cov / n_all)
    se_fixed = np.sqrt(max(var_ref + var_d + 2.0 * cov, 0.0) / n_all)
    return float(ref.mean() + diff.mean()), float(se), float(se_fixed)


@pytest.mark.slow
@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_nees_is_chi_square_consistent_over_500_trials(attitude):
    """Every estimator's mean NEES is within 3 standard errors of the number of
    parameters (global, and per frame with estimated attitude), over 500 trials.

    Design. The reference (Gauss-Newton, the cheapest) runs on all 500 problems; each
    other estimator runs on the first 50 and its mean NEES is estimated as the
    reference's mean over the 500 plus the mean of its per-trial difference from the
    reference over the 50 (two-phase sampling, the reference as control variate; the
    covariance of the two means is included). Both estimators converge to the same
    minimum, so the difference has a standard deviation of ~1e-4 against ~4 for the
    NEES itself: the standard error is that of 500 trials of the estimator itself to
    about 1e-9. The test enforces it: the standard error may exceed the fixed
    design's (the estimator on all 500) by at most 1 %, else the estimator runs on 50
    more trials, up to all 500 (where the two designs are the same).

    Power kept. The check is the one the 500-trial fixed design made, |mean - k| < 3
    se: the same false-alarm rate (0.27 % per check, normal approximation), and
    against any shift of an estimator's mean NEES (a covariance too large or too
    small by some factor, a bias) the power of 500 trials with a standard error at
    most 1 % larger -- at the shift the fixed design detects 90 % of the time, at
    least 89 %. What the 50 paired trials see less often than 500 would: a failure
    of one estimator confined to a small fraction of the problems (on 1 in 20 of
    them, 50 trials include one with probability 92 %); the reference's NEES still
    covers all 500, and test_every_estimator_reaches_the_same_solution compares the
    estimators directly. Cost: 500 reference fits and 6 x 50 others instead of
    7 x 500 (the quasi-Newton estimator alone took most of the old 354 s).
    """
    rng = np.random.default_rng(2026 + (attitude == "estimated"))
    problems = [make_problem(rng, attitude, n_frames=2, stars=15) for _ in range(NEES_TRIALS)]

    def nees(name, trials):
        g, f, dof = [], [], None
        for prob, sp in (problems[i] for i in trials):
            res = NEES_ESTIMATORS[name](prob)
            gi, fi = _nees(res, sp.truth_global, sp.truth_frame)
            g.append(gi)
            f.append(np.zeros(0) if fi is None else fi)
            dof = (len(res.x), res.frame_values.shape[1])
        return np.asarray(g), np.concatenate(f), dof

    ref_g, ref_f, dof = nees(NEES_REFERENCE, range(NEES_TRIALS))
    stats = [(ref_g, dof[0])] + ([(ref_f, dof[1])] if ref_f.size else [])
    for values, k in stats:  # the reference itself: the fixed design
        se = values.std(ddof=1) / np.sqrt(len(values))
        assert abs(values.mean() - k) < 3 * se, (NEES_REFERENCE, attitude, values.mean(), k, se)
    per_trial_f = len(ref_f) // NEES_TRIALS
    for name in NEES_ESTIMATORS:
        if name == NEES_REFERENCE:
            continue
        g, f = np.zeros(0), np.zeros(0)
        while True:
            n = len(g)
            gi, fi, dof_i = nees(name, range(n, min(n + PAIRED_STEP, NEES_TRIALS)))
            assert dof_i == dof, (name, dof_i, dof)
            g, f = np.concatenate([g, gi]), np.concatenate([f, fi])
            results = [_paired_mean(ref_g, g - ref_g[:len(g)])]
            if ref_f.size:
                results.append(_paired_mean(ref_f, f - ref_f[:len(f)]))
            if len(g) == NEES_TRIALS or all(se <= SE_INFLATION * se_fixed
                                            for _, se, se_fixed in results):
                break
        assert len(f) == per_trial_f * len(g)
        for (mean, se, se_fixed), k in zip(results, (dof[0], dof[1]), strict=False):
            assert abs(mean - k) < 3 * se, (name, attitude, len(g), mean, k, se, se_fixed)


@pytest.mark.slow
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
