"""Outlier rejection (the k x RMS rule), sub-problems and robust losses."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.estimation.batch import solve_batch
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.robust import reject_outliers, subproblem
from alignest.estimation.schur import solve_schur
from alignest.simulation.synthetic import focal_plane_problem

OUTLIERS = {7: (0.02, -0.01), 41: (-0.015, 0.03), 88: (0.05, 0.0)}  # focal-plane units


def planted(seed=1, attitude="known", labels=True, **kw):
    kw = dict(n_frames=4, stars_per_frame=30, order=2, attitude=attitude) | kw
    sp = focal_plane_problem(np.random.default_rng(seed), **kw)
    p = sp.problem
    z = p.measurements.copy()
    for row, d in OUTLIERS.items():
        z[row] += d
    lab = tuple(f"HR {1000 + i}" for i in range(p.n_rows)) if labels else None
    prob = MeasurementProblem(p.model, p.layout, p.inputs, z, frame=p.frame,
                              n_frames=p.n_frames, sigma=1e-3, row_labels=lab)
    return sp, prob


def test_planted_outliers_are_rejected_and_reported_in_order():
    sp, prob = planted()
    res = reject_outliers(solve_batch, prob, k=3.0)
    rows = [r.row for r in res.rejected]
    assert rows[:3] == [88, 41, 7]  # the largest first, one at a time
    assert set(OUTLIERS) <= set(rows)
    first = res.rejected[0]
    assert first.label == "HR 1088"
    assert first.error > first.threshold
    assert "3 x RMS" in first.reason
    # the first threshold is k x RMS of the fit with every row
    plain = solve_batch(prob)
    assert first.threshold == pytest.approx(3.0 * plain.rms(), rel=1e-9)
    assert first.error == pytest.approx(np.linalg.norm(plain.residuals[88]), rel=1e-9)
    # the result covers the whole problem: rejected rows flagged, their residuals kept
    assert res.used.sum() == prob.n_rows - len(rows)
    assert not res.used[rows].any()
    assert np.linalg.norm(res.residuals[88]) > 0.04
    assert res.dof == 2 * int(res.used.sum()) - prob.layout.n_free_global
    # the rule holds at the end, and the estimate is back at the truth
    err = np.linalg.norm(res.residuals[res.used], axis=1)
    assert err.max() <= 3.0 * res.rms()
    assert res.extra["rms"] == pytest.approx(res.rms())
    assert np.max(np.abs(res.x - sp.truth_global) / res.x_sigma) < 4.0
    assert "rejected as outliers" in res.message


def test_rejection_with_schur_and_estimated_attitude():
    sp, prob = planted(seed=2, attitude="estimated", labels=False)
    res = reject_outliers(solve_schur, prob, k=3.5)
    assert set(OUTLIERS) <= {r.row for r in res.rejected}
    assert res.rejected[0].label == "88"
    assert res.method.startswith("schur")
    assert np.max(np.abs(res.x - sp.truth_global) / res.x_sigma) < 4.0


def test_max_rejections_stops_and_says_so():
    _, prob = planted()
    res = reject_outliers(solve_batch, prob, k=3.0, max_rejections=1)
    assert [r.row for r in res.rejected] == [88]
    assert "max_rejections = 1" in res.message


def test_rejection_stops_before_a_frame_runs_out_of_data():
    sp = focal_plane_problem(np.random.default_rng(3), n_frames=3, stars_per_frame=12, order=1,
                             attitude="estimated")
    p = sp.problem
    # frame 2 keeps only 2 stars (4 measurements for 3 angles); one of them is an outlier
    rows = np.concatenate([np.flatnonzero(p.frame < 2), np.flatnonzero(p.frame == 2)[:2]])
    z = p.measurements[rows].copy()
    z[-1] += 0.05
    prob = MeasurementProblem(p.model, p.layout, p.inputs[rows], z, frame=p.frame[rows],
                              n_frames=3, sigma=1e-3)
    res = reject_outliers(solve_batch, prob, k=3.0)
    assert len(prob.inputs) - 1 not in [r.row for r in res.rejected]
    assert "stopped before rejecting row" in res.message
    assert "frame 2 has 2 scalar measurements" in res.message


def test_no_outliers_no_rejections():
    sp = focal_plane_problem(np.random.default_rng(4), n_frames=3, stars_per_frame=20, order=2)
    res = reject_outliers(solve_batch, sp.problem, k=6.0)
    assert res.rejected == ()
    assert res.used.all()
    direct = solve_batch(sp.problem)
    np.testing.assert_array_equal(res.x, direct.x)


def test_subproblem_keeps_per_row_noise_and_labels():
    sp = focal_plane_problem(np.random.default_rng(5), n_frames=2, stars_per_frame=10, order=1)
    p = sp.problem
    sig = np.linspace(1e-3, 2e-3, p.n_rows)
    prob = MeasurementProblem(p.model, p.layout, p.inputs, p.measurements, frame=p.frame,
                              sigma=sig)
    rows = np.array([1, 4, 15, 19])
    sub = subproblem(prob, rows)
    g = sp.truth_global
    np.testing.assert_allclose(sub.residuals(g), prob.residuals(g)[rows])
    assert sub.row_labels == ("1", "4", "15", "19")
    assert sub.n_frames == prob.n_frames
    with pytest.raises(InputError, match="rows"):
        subproblem(prob, [0, 99])


def test_bad_k_is_refused():
    _, prob = planted()
    with pytest.raises(InputError, match="k must be"):
        reject_outliers(solve_batch, prob, k=0.0)


# -- the downdating strategy: the one-at-a-time rule at the cost of about one solve --------
def _lm(problem, **kw):
    return solve_schur(problem, method="levenberg-marquardt", **kw)


def _same_rule(a, b, rel=1e-3):
    assert [r.row for r in a.rejected] == [r.row for r in b.rejected]
    for x, y in zip(a.rejected, b.rejected, strict=True):
        assert x.error == pytest.approx(y.error, rel=rel)
        assert x.threshold == pytest.approx(y.threshold, rel=rel)
    np.testing.assert_array_equal(a.used, b.used)


@pytest.mark.parametrize("attitude", ["estimated", "known"])
def test_downdate_gives_the_one_at_a_time_result_on_gaussian_star_lists(attitude):
    """Gaussian noise, a low threshold (several rejections per list): the same rows in
    the same order, with fewer solves."""
    solves = np.zeros(2, dtype=int)
    for seed in (1, 2, 4):
        sp = focal_plane_problem(np.random.default_rng(seed), n_frames=30,
                                 stars_per_frame=30, order=3, attitude=attitude)
        a = reject_outliers(_lm, sp.problem, k=2.5)
        b = reject_outliers(_lm, sp.problem, k=2.5, strategy="one-at-a-time")
        _same_rule(a, b)
        assert b.extra["rejection_solves"] == len(b.rejected)
        solves += [a.extra["rejection_solves"], b.extra["rejection_solves"]]
        assert np.max(np.abs(a.x - b.x) / b.x_sigma) < 1e-2  # the same rows: the same fit
    assert solves[0] < solves[1]


@pytest.mark.parametrize("noise", ["sigma", "covariance"])
def test_downdate_with_planted_outliers_per_row_noise_and_a_frame_prior(noise):
    """Per-axis sigma or correlated per-row covariance (the unwhitening of the prediction)
    and a frame prior (the frame blocks' prior information): still the one-at-a-time
    rows, one re-solve."""
    sp, prob = planted(seed=6, attitude="estimated", frame_prior_sigma=0.02)
    rng = np.random.default_rng(6)
    sig = rng.uniform(0.8e-3, 1.3e-3, (prob.n_rows, 2))
    if noise == "sigma":
        kw = dict(sigma=sig)
    else:
        rho = rng.uniform(-0.5, 0.5, prob.n_rows)
        cov = np.einsum("ni,nj->nij", sig, sig)
        cov[:, 0, 1] *= rho
        cov[:, 1, 0] *= rho
        kw = dict(covariance=cov)
    prob = MeasurementProblem(prob.model, prob.layout, prob.inputs, prob.measurements,
                              frame=prob.frame, n_frames=prob.n_frames,
                              frame_prior_mean=sp.problem.frame_prior_mean,
                              frame_prior_cov=sp.problem.frame_prior_cov, **kw)
    a = reject_outliers(_lm, prob, k=3.0)
    b = reject_outliers(_lm, prob, k=3.0, strategy="one-at-a-time")
    _same_rule(a, b)
    assert set(OUTLIERS) <= {r.row for r in a.rejected}
    assert a.extra["rejection_solves"] == 1 < b.extra["rejection_solves"]


def test_a_close_prediction_is_decided_on_a_solve():
    """A predicted rejection whose margin is below the measured prediction error (here
    0.07 % above the threshold) is not taken on trust: the batch is cut before it and
    the row is decided on a re-solve -- the one-at-a-time result, one more solve."""
    sp = focal_plane_problem(np.random.default_rng(1), n_frames=30, stars_per_frame=30,
                             order=3, attitude="estimated")
    a = reject_outliers(_lm, sp.problem, k=2.5)
    b = reject_outliers(_lm, sp.problem, k=2.5, strategy="one-at-a-time")
    _same_rule(a, b, rel=1e-6)  # every value from a solve
    second = b.rejected[1]
    assert second.error / second.threshold - 1 < 1e-3
    assert a.extra["rejection_solves"] == 3  # batch of two, cut, then the decision


def test_a_batch_stops_where_a_frame_would_run_short():
    """The prediction never removes a row a solve would refuse: the second outlier sits
    in a two-star frame, so the rule stops before it with the solver's reason."""
    sp = focal_plane_problem(np.random.default_rng(3), n_frames=3, stars_per_frame=12, order=1,
                             attitude="estimated")
    p = sp.problem
    rows = np.concatenate([np.flatnonzero(p.frame < 2), np.flatnonzero(p.frame == 2)[:2]])
    z = p.measurements[rows].copy()
    z[-1] += 0.05
    z[3] += 0.2
    prob = MeasurementProblem(p.model, p.layout, p.inputs[rows], z, frame=p.frame[rows],
                              n_frames=3, sigma=1e-3)
    a = reject_outliers(solve_batch, prob, k=3.0)
    b = reject_outliers(solve_batch, prob, k=3.0, strategy="one-at-a-time")
    assert [r.row for r in a.rejected] == [r.row for r in b.rejected] == [3]
    assert a.message.split("; ", 1)[1] == b.message.split("; ", 1)[1]
    assert "frame 2 has 2 scalar measurements" in a.message


def test_max_rejections_bounds_a_batch():
    _, prob = planted()
    a = reject_outliers(solve_batch, prob, k=3.0, max_rejections=2)
    b = reject_outliers(solve_batch, prob, k=3.0, max_rejections=2, strategy="one-at-a-time")
    assert [r.row for r in a.rejected] == [r.row for r in b.rejected] == [88, 41]
    assert a.message.split("; ", 1)[1] == b.message.split("; ", 1)[1]  # after the solver's
    assert "max_rejections = 2" in a.message


def test_robust_loss_and_bad_strategy():
    _, prob = planted()
    a = reject_outliers(solve_batch, prob, k=3.0, loss="huber", loss_scale=3.0)
    assert a.extra["rejection_solves"] == len(a.rejected)  # reweighted: one solve each
    with pytest.raises(InputError, match="strategy"):
        reject_outliers(solve_batch, prob, strategy="batch")


def test_tracked_prediction_equals_the_full_one(monkeypatch):
    """The tracked path (one sigma, no priors: only the rows near the threshold and the
    frames that lose a row followed, the RMS by the leave-one-out identity) predicts the
    same steps as following every row, with the solver's normal equations or its own."""
    from alignest.estimation import downdate
    from alignest.estimation._common import priors_of

    for attitude, seed in (("estimated", 2), ("known", 1)):
        sp = focal_plane_problem(np.random.default_rng(seed), n_frames=30,
                                 stars_per_frame=30, order=3, attitude=attitude)
        p = sp.problem
        res = _lm(p)
        err = np.linalg.norm(res.residuals, axis=1)
        w = int(np.argmax(err))
        pri = priors_of(p)
        full = downdate._full(p, pri, res.x, res.frame_values, w, 2.5, 10)
        assert len(full.steps) >= 3
        for ne in (res.extra["normal_equations"], None):
            tr = downdate._tracked(p, pri, res.x, res.frame_values, w, 2.5, 10,
                                   res.residuals, ne)
            assert [s.index for s in tr.steps] == [s.index for s in full.steps]
            for a, b in zip(tr.steps[1:], full.steps[1:], strict=True):
                assert a.error == pytest.approx(b.error, rel=1e-9)
                assert a.threshold == pytest.approx(b.threshold, rel=1e-9)
            assert tr.rms == pytest.approx(full.rms, rel=1e-9)
            np.testing.assert_allclose(tr.states[-1][0], full.states[-1][0], rtol=1e-9,
                                       atol=1e-15)
            assert 0 < tr.followed.sum() < len(tr.followed)  # most rows not followed
            np.testing.assert_allclose(tr.residuals[tr.followed],
                                       full.residuals[tr.followed], rtol=1e-9, atol=1e-15)
    # and through the rule: the one-at-a-time rows
    monkeypatch.setattr(downdate, "TRACKED_MIN_ROWS", 0)
    sp = focal_plane_problem(np.random.default_rng(2), n_frames=30, stars_per_frame=30,
                             order=3, attitude="estimated")
    _same_rule(reject_outliers(_lm, sp.problem, k=2.5),
               reject_outliers(_lm, sp.problem, k=2.5, strategy="one-at-a-time"))
