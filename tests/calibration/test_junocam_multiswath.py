"""Multi-swath JunoCam calibration: Schur batch against the Kalman filter, p7 from
one red swath against red + green + blue, on synthetic swaths from the catalog."""

import numpy as np
import pytest

from alignest.calibration.junocam_multiswath import SwathData, multiswath_problem
from alignest.estimation.kalman import solve_kalman
from alignest.estimation.linearized import linearized_problem
from alignest.estimation.schur import solve_schur
from alignest.instruments.junocam import JunoCamConfig
from alignest.instruments.junocam_swaths import multiswath_layout
from alignest.simulation.junocam_sky import (
    NAIF_INTRINSICS,
    PAPER_SPIN,
    READOUT_START_LINES,
    paper_attitude,
    truth_vector,
    visible_blips,
)
from alignest.stars.readers import load_catalog

TRUTH = dict(NAIF_INTRINSICS, p4=PAPER_SPIN)
#: prior 1-sigma of every free parameter (the Kalman filter needs an initial covariance;
#: the Schur batch sees the same priors, so both solve the same problem)
PRIOR = {"p1": 1e-3, "p2": 1e-3, "p3": 3e-3, "p4": 1e-4, "p5": 5.0, "p6": 3.0, "p7": 20.0,
         "K1": 5e-9}


def swaths(filters, *, mag_limit=3.5, noise=0.5, seed=1):
    """Synthetic swaths of Hipparcos stars at Eichstädt's A.3 attitude, noisy blips."""
    cat = load_catalog("hipparcos")
    bright = np.flatnonzero(cat.mag <= mag_limit)
    v = cat.unit_vectors(2016.6, indices=bright)
    rng = np.random.default_rng(seed)
    out = []
    for f in filters:
        cfg = JunoCamConfig(readout_start_line=READOUT_START_LINES[f])
        b = visible_blips(v, cfg, paper_attitude(), truth_vector(cfg, TRUTH), margin_px=2.0)
        out.append(SwathData(cfg, paper_attitude(), v[b.star],
                             b.xy + rng.normal(scale=noise, size=b.xy.shape), b.subframe,
                             np.full(len(b), noise)))
    return out


def problem(data, *, priors=True, start_offset=True):
    start = dict(TRUTH)
    if start_offset:
        start.update(p5=TRUTH["p5"] + 2.0, p7=TRUTH["p7"] - 10.0, K1=TRUTH["K1"] * 1.05)
    lay = multiswath_layout(start, len(data), fixed={"K2": TRUTH["K2"]})
    kw = {}
    if priors:
        for n in lay.free_global:
            lay = lay.with_prior(n, start[n], PRIOR[n])
        kw = dict(frame_prior_mean=lay.initial_frame(len(data)),
                  frame_prior_cov=np.diag([PRIOR[n] ** 2 for n in lay.free_frame]))
    return multiswath_problem(data, lay, **kw)


@pytest.fixture(scope="module")
def three():
    return swaths(("red", "green", "blue"))


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _cov_rel(a, b):
    """Largest covariance difference relative to sqrt(b_ii b_jj)."""
    d = np.sqrt(np.einsum("...ii->...i", b))
    return float(np.max(np.abs(a - b) / (d[..., :, None] * d[..., None, :])))


def test_schur_and_kalman_agree_on_the_linearised_three_swath_problem(three):
    lin = linearized_problem(problem(three))  # tangent at the (offset) start
    s = solve_schur(lin, step_tolerance=1e-12, cost_tolerance=1e-15)
    k = solve_kalman(lin, iterated=False)  # one pass: exact for a linear model
    assert k.status == "linear" and s.converged
    assert _rel(k.x, s.x) < 1e-8
    assert _rel(k.frame_values, s.frame_values) < 1e-8
    assert _cov_rel(k.covariance, s.covariance) < 1e-8
    assert _cov_rel(k.frame_covariance, s.frame_covariance) < 1e-8
    # element by element too: every estimate to 1e-8 of its own magnitude or sigma
    sig = np.sqrt(np.diag(s.covariance))
    assert np.all(np.abs(k.x - s.x) <= 1e-8 * np.maximum(np.abs(s.x), sig))


def test_schur_and_iterated_kalman_agree_on_the_nonlinear_problem(three):
    prob = problem(three)
    s = solve_schur(prob, step_tolerance=1e-12, cost_tolerance=1e-15)
    one = solve_kalman(prob, max_passes=1)
    k = solve_kalman(prob, max_passes=30, pass_tol=1e-10)
    assert s.converged and k.converged, k.message
    sig = np.sqrt(np.diag(s.covariance))
    fsig = np.sqrt(np.einsum("kii->ki", s.frame_covariance))
    # one pass of the iterated filter is not the batch solution; iterated passes are
    assert np.max(np.abs(one.x - s.x) / sig) > 1e-6
    assert np.max(np.abs(k.x - s.x) / sig) < 1e-6
    assert np.max(np.abs(k.frame_values - s.frame_values) / fsig) < 1e-6
    assert _rel(k.x, s.x) < 1e-8
    assert _cov_rel(k.covariance, s.covariance) < 1e-8
    assert _cov_rel(k.frame_covariance, s.frame_covariance) < 1e-8


def test_other_readout_regions_shrink_the_p7_sigma_more_than_threefold():
    """Acceptance: red alone vs red + green + blue, no priors, truth = NAIF v03."""
    red = swaths(("red",), mag_limit=4.0)
    rgb = swaths(("red", "green", "blue"), mag_limit=4.0)
    fits = {}
    for label, data in (("red", red), ("rgb", rgb)):
        res = solve_schur(problem(data, priors=False, start_offset=False))
        assert res.converged, res.message
        fits[label] = res
    ratio = fits["red"].sigma["p7"] / fits["rgb"].sigma["p7"]
    print(f"p7 1-sigma: red swath alone {fits['red'].sigma['p7']:.3f} px, red + green + blue "
          f"{fits['rgb'].sigma['p7']:.3f} px: {ratio:.2f}x")
    assert ratio >= 3.0
    # and the red strip's degeneracy: p7 against the red swath's rotation about the spin axis
    lin = problem(red, priors=False).linearize()
    j = np.concatenate([lin.jg, lin.jf], axis=2).reshape(-1, 8)
    c = np.linalg.inv(j.T @ j)
    corr = c[2, 6] / np.sqrt(c[2, 2] * c[6, 6])  # p7 (global 2) and p3 (frame 2)
    assert corr < -0.999
