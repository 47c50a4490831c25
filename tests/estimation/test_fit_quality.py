"""Fit quality (issue 12): the chi-square band, the judgement of an estimate, the wording
of how an estimator stopped."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from alignest.estimation.batch import solve_batch
from alignest.estimation.fit_quality import CHI2_BAND_PROBABILITY, chi2_band, judge_fit
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.robust import reject_outliers
from alignest.simulation.synthetic import focal_plane_problem

NOISE = 1e-3


def _problem(seed=3, sigma=NOISE, outliers=(), **kw):
    """A focal-plane problem with noise ``NOISE`` stated as ``sigma``."""
    kw = dict(n_frames=4, stars_per_frame=30, order=2, noise=NOISE) | kw
    sp = focal_plane_problem(np.random.default_rng(seed), **kw)
    p = sp.problem
    z = p.measurements.copy()
    for row, d in outliers:
        z[row] += d
    return MeasurementProblem(p.model, p.layout, p.inputs, z, frame=p.frame,
                              n_frames=p.n_frames, sigma=sigma)


@pytest.mark.parametrize("dof", [1, 7, 144, 2094])
def test_band_is_the_two_sided_chi2_quantiles(dof):
    lo, hi = chi2_band(dof)
    assert lo * dof == pytest.approx(chi2_dist.ppf(5e-4, dof), rel=1e-12)
    assert hi * dof == pytest.approx(chi2_dist.ppf(1 - 5e-4, dof), rel=1e-9)
    assert lo < 1 < hi


def test_band_holds_its_probability_by_monte_carlo():
    # 2e6 chi2(50) draws: 1e-3 of them outside the band, 2000 +- 45 (1 sigma)
    dof = 50
    rng = np.random.default_rng(0)
    x = rng.chisquare(dof, size=2_000_000) / dof
    lo, hi = chi2_band(dof)
    outside = int(np.sum((x < lo) | (x > hi)))
    assert abs(outside - 2000) < 5 * 45
    assert abs(int(np.sum(x < lo)) - int(np.sum(x > hi))) < 5 * 32  # half on each side
    assert CHI2_BAND_PROBABILITY == 1e-3


def test_stated_noise_right_passes_and_wrong_warns_both_ways():
    good = judge_fit(solve_batch(_problem()), noise="stated")
    assert good.converged and good.warnings == () and good.chi2_in_band
    lo, hi = good.band
    assert lo < good.reduced_chi2 < hi
    # the noise 10x the stated sigma: chi2 / dof ~ 100
    under = judge_fit(solve_batch(_problem(sigma=NOISE / 10)), noise="stated")
    assert under.chi2_in_band is False and under.reduced_chi2 == pytest.approx(100, rel=0.3)
    assert len(under.warnings) == 1 and "above the 99.9 % band" in under.warnings[0]
    times = float(re.search(r"the residuals are ([0-9.]+) times that noise",
                            under.warnings[0]).group(1))
    assert times == pytest.approx(np.sqrt(under.reduced_chi2), rel=1e-2)
    over = judge_fit(solve_batch(_problem(sigma=NOISE * 10)), noise="stated")
    assert over.chi2_in_band is False and "below the 99.9 % band" in over.warnings[0]
    js = under.to_json()
    assert set(js) >= {"converged", "termination", "chi2", "dof", "reduced_chi2"}
    assert js["chi2_band"] == [pytest.approx(lo), pytest.approx(hi)]


def test_scatter_weights_say_the_noise_was_not_checked():
    q = judge_fit(solve_batch(_problem(sigma=NOISE / 10)), noise="scatter", scale=10.0)
    assert q.warnings == () and q.band is None and not q.noise_checked
    assert q.reduced_chi2 == pytest.approx(1.0, rel=0.3)  # the scatter is the noise
    assert "noise was not checked" in q.notes[0]
    assert "noise not checked" in q.summary()


def test_unfinished_fit_warns_and_says_how_it_stopped():
    res = solve_batch(_problem(order=3), method="gauss-newton", max_iterations=1)
    assert not res.converged and res.status == "max-iterations"
    q = judge_fit(res, noise="stated")
    assert not q.converged
    assert q.warnings[0].startswith("the fit did not converge (max-iterations): stopped after "
                                    "max_iterations = 1 iteration(s)")
    assert "NOT CONVERGED" in q.summary()


def test_termination_keeps_the_counts_of_all_solves_and_the_last_apart():
    prob = _problem(outliers=[(5, (0.03, 0.0)), (50, (0.0, -0.02))])
    calls = []

    def solver(problem, **kw):
        r = solve_batch(problem, method="levenberg-marquardt", **kw)
        calls.append(r.iterations)
        return r

    res = reject_outliers(solver, prob, k=3.0)
    assert len(res.rejected) >= 2 and len(calls) == res.extra["solves"] >= 2
    text = res.termination
    assert text.startswith(f"{len(calls)} solves, {sum(calls)} iterations in all: "
                           f"{len(res.rejected)} row(s) rejected as outliers")
    assert f"the last solve converged after {calls[-1]} iteration(s): " in text
    # a plain solve: its own message, the count once
    plain = solve_batch(_problem(), method="levenberg-marquardt")
    assert plain.termination == plain.message
    assert plain.message.startswith(f"converged after {plain.iterations} iteration(s): ")


def test_quality_method_of_the_result_is_judge_fit():
    res = solve_batch(_problem())
    assert res.quality("stated") == judge_fit(res, noise="stated")
    bad = dataclasses.replace(res, dof=0, reduced_chi2=float("nan"))
    q = bad.quality("stated")
    assert q.band is None and "0 degrees of freedom" in q.warnings[0]


def test_every_global_fixed_above_the_dense_check_limit():
    # issue 12, item 16: every global parameter held, more frame parameters than the dense
    # observability check takes (its Schur-reduced test had no globals to reduce to:
    # "cannot reshape array of size 0")
    from alignest.estimation.checks import DENSE_LIMIT
    from alignest.estimation.schur import solve_schur

    sp = focal_plane_problem(np.random.default_rng(5), n_frames=DENSE_LIMIT // 3 + 20,
                             stars_per_frame=8, order=2, attitude="estimated", noise=NOISE)
    lay = sp.problem.layout
    for i, name in enumerate(lay.free_global):
        lay = lay.fix(name, float(sp.truth_global[i]))
    prob = dataclasses.replace(sp.problem, layout=lay, sigma=NOISE)
    assert lay.n_free_global == 0 and prob.n_frames * lay.n_free_frame > DENSE_LIMIT
    res = solve_schur(prob, method="levenberg-marquardt")
    assert res.converged and res.frame_values.shape == (prob.n_frames, lay.n_free_frame)
    q = res.quality("stated")
    assert q.chi2_in_band and q.warnings == ()
