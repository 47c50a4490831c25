"""Kalman estimators against least-squares references written here with plain numpy.

The reference "batch" solutions stack the whitened Jacobians of every frame in one
dense system, add the prior information and solve the normal equations (the Schur
elimination of the frame blocks gives the same solution as this dense solve).
"""

from __future__ import annotations

import dataclasses
import json
import re
import runpy
from pathlib import Path

import filterpy.kalman
import numpy as np
import pytest

from alignest.errors import InputError, InsufficientDataError, UnobservableError
from alignest.estimation.batch import solve_batch
from alignest.estimation.kalman import KalmanGlobalEstimator, solve_kalman
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.schur import solve_schur
from alignest.params import Layout
from alignest.simulation.synthetic import focal_plane_problem
from alignest.transforms.base import Evaluation, Transform

NOISE = 1e-3
RTOL = 1e-9


# -- helpers -----------------------------------------------------------------------------------
class LinearModel(Transform):
    """Exactly linear model ``h = h0 + J (p - p0)`` (``h0, J, p0`` packed in each input row)."""

    def __init__(self, n_out: int, param_names):
        self.n_out = n_out
        self.param_names = tuple(param_names)
        self.n_in = n_out + n_out * self.n_params + self.n_params

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        m, n = self.n_out, self.n_params
        h0 = x[..., :m]
        jac = x[..., m:m + m * n].reshape(x.shape[:-1] + (m, n))
        p0 = x[..., m + m * n:]
        y = h0 + np.einsum("...ij,...j->...i", jac, p - p0)
        return Evaluation(y, None, jac if jacobians else None)


def linearised(problem: MeasurementProblem, g0, f0) -> MeasurementProblem:
    """The same problem with its model replaced by its linearisation at (g0, f0)."""
    full = problem.full_params(g0, f0)
    ev = problem.model.evaluate(problem.inputs, full)
    inputs = np.concatenate([ev.y, ev.dy_dp.reshape(problem.n_rows, -1), full], axis=1)
    model = LinearModel(problem.model.n_out, problem.model.param_names)
    return dataclasses.replace(problem, model=model, inputs=inputs)


def with_global_priors(problem: MeasurementProblem, sigma: float, seed: int = 7):
    """Gaussian priors N(mean, sigma^2) on every free global parameter (random means)."""
    lay = problem.layout
    means = np.random.default_rng(seed).normal(0.0, sigma, lay.n_free_global)
    for name, mu in zip(lay.free_global, means, strict=True):
        lay = lay.with_prior(name, mu, sigma)
    return dataclasses.replace(problem, layout=lay)


def synthetic(seed: int, *, attitude: str, n_frames: int = 5, order: int = 3, stars: int = 30,
              prior_sigma: float = 1e-2, frame_prior_sigma: float | None = 1e-3,
              theta_scale: float = 1e-2):
    s = focal_plane_problem(np.random.default_rng(seed), n_frames=n_frames,
                            stars_per_frame=stars, order=order, attitude=attitude,
                            noise=NOISE, frame_prior_sigma=frame_prior_sigma,
                            theta_scale=theta_scale)
    return s, with_global_priors(s.problem, prior_sigma)


def frame_column_map(problem):
    lay = problem.layout
    return lay.n_free_global, lay.n_free_frame, problem.n_frames


def dense_step(problem: MeasurementProblem, g, f, *, use_priors: bool = True):
    """One dense Gauss-Newton step at (g, f): returns new (g, f) and the full covariance.

    Unknowns ``[g, f_0, ..., f_K-1]``; normal equations with the global ``Param``
    priors and the problem's frame priors (eq 41) as information.
    """
    ng, nf, k = frame_column_map(problem)
    lin = problem.linearize(g, f)
    n = ng + k * nf
    m = problem.model.n_out
    jac = np.zeros((problem.n_rows * m, n))
    jac[:, :ng] = lin.jg.reshape(-1, ng)
    for i in range(problem.n_rows):
        c = ng + problem.frame[i] * nf
        jac[m * i:m * (i + 1), c:c + nf] = lin.jf[i]
    a = jac.T @ jac
    b = jac.T @ lin.r.reshape(-1)
    if use_priors:
        idx, mean, sig = problem.layout.priors()
        a[idx, idx] += 1.0 / sig**2
        b[idx] += (mean - g[idx]) / sig**2
        if nf and problem.frame_prior_cov is not None:
            for kk in range(k):
                sl = slice(ng + kk * nf, ng + (kk + 1) * nf)
                info = np.linalg.inv(problem.frame_prior_cov[kk])
                a[sl, sl] += info
                b[sl] += info @ (problem.frame_prior_mean[kk] - f[kk])
    d = np.linalg.solve(a, b)
    cov = np.linalg.inv(a)
    return g + d[:ng], f + d[ng:].reshape(k, nf), cov


def dense_gauss_newton(problem, g, f, iterations: int = 30):
    for _ in range(iterations):
        g_new, f_new, cov = dense_step(problem, g, f)
        done = np.max(np.abs(np.concatenate([g_new - g, (f_new - f).ravel()]))) < 1e-15
        g, f = g_new, f_new
        if done:
            break
    return g, f, dense_step(problem, g, f)[2]


def split_cov(problem, cov):
    ng, nf, k = frame_column_map(problem)
    fc = np.array([cov[ng + i * nf:ng + (i + 1) * nf, ng + i * nf:ng + (i + 1) * nf]
                   for i in range(k)])
    return cov[:ng, :ng], fc


def assert_cov_close(a, b, rtol=RTOL):
    """Covariances equal to ``rtol``: diagonals relatively, all entries relative to
    ``sqrt(b_ii b_jj)`` (the scale of the entry)."""
    a, b = np.asarray(a), np.asarray(b)
    d = np.sqrt(np.diagonal(b, axis1=-2, axis2=-1))
    np.testing.assert_allclose(np.diagonal(a, axis1=-2, axis2=-1),
                               np.diagonal(b, axis1=-2, axis2=-1), rtol=rtol, atol=0)
    scaled = np.abs(a - b) / (d[..., :, None] * d[..., None, :])
    assert np.max(scaled) <= rtol, f"max scaled covariance difference {np.max(scaled):.3g}"


def assert_estimate_close(a, b, rtol=RTOL):
    np.testing.assert_allclose(a, b, rtol=rtol, atol=0)


# -- (a) global parameters only ------------------------------------------------------------------
@pytest.fixture(scope="module")
def global_linear():
    s, prob = synthetic(11, attitude="known", n_frames=6)
    rng = np.random.default_rng(3)
    g0 = s.truth_global + rng.normal(0.0, 1e-3, s.truth_global.shape)
    return linearised(prob, g0, None)


@pytest.mark.parametrize("iterated", [False, True])
def test_global_filter_equals_batch_on_linear_problem(global_linear, iterated):
    prob = global_linear
    g0 = prob.layout.initial_global()
    g_ref, _, cov_ref = dense_step(prob, g0, np.zeros((prob.n_frames, 0)))
    res = solve_kalman(prob, iterated=iterated)
    assert res.method == "kalman"
    assert res.names == prob.layout.free_global
    assert_estimate_close(res.x, g_ref)
    assert_cov_close(res.covariance, cov_ref)
    assert res.status == ("converged" if iterated else "linear") and res.converged
    # chi2 and dof of the result match the batch objective at the same point
    assert res.chi2 == pytest.approx(prob.chi2(g_ref), rel=1e-9)
    ng = prob.layout.n_free_global
    assert res.dof == prob.n_measurements + ng - ng  # measurements + priors - unknowns


def test_global_filter_is_sequential_not_one_shot(global_linear):
    """After the first frame only, the filter equals the batch solution of frame 0 alone."""
    prob = global_linear
    rows = prob.frame_rows(0)
    first = dataclasses.replace(prob, inputs=prob.inputs[rows],
                                measurements=prob.measurements[rows],
                                frame=np.zeros(len(rows), dtype=int), n_frames=1)
    g_ref, _, cov_ref = dense_step(first, first.layout.initial_global(), np.zeros((1, 0)))
    res = solve_kalman(prob, iterated=False)
    assert_estimate_close(res.extra["filtered_global_track"][0], g_ref)
    # and the full run is more precise than frame 0 alone (theta: more than twice)
    assert np.all(np.diag(res.covariance) < np.diag(cov_ref))
    assert np.all(np.diag(res.covariance)[:3] < 0.5 * np.diag(cov_ref)[:3])


# -- (b) frame-specific parameters: augment, update, marginalise ---------------------------------
@pytest.fixture(scope="module")
def frame_linear():
    s, prob = synthetic(12, attitude="estimated", n_frames=5)
    rng = np.random.default_rng(4)
    g0 = s.truth_global + rng.normal(0.0, 1e-3, s.truth_global.shape)
    f0 = s.truth_frame + rng.normal(0.0, 1e-3, s.truth_frame.shape)
    return linearised(prob, g0, f0)


@pytest.mark.parametrize("iterated", [False, True])
def test_frame_filter_equals_dense_solution_on_linear_problem(frame_linear, iterated):
    prob = frame_linear
    ng, nf, k = frame_column_map(prob)
    assert nf == 3 and ng > 0
    g_ref, f_ref, cov = dense_step(prob, prob.layout.initial_global(),
                                   prob.layout.initial_frame(k))
    cov_g, cov_f = split_cov(prob, cov)
    res = solve_kalman(prob, iterated=iterated)
    assert res.frame_names == prob.layout.free_frame
    assert_estimate_close(res.x, g_ref)
    assert_cov_close(res.covariance, cov_g)
    assert_estimate_close(res.frame_values, f_ref)
    assert_cov_close(res.frame_covariance, cov_f)
    assert res.chi2 == pytest.approx(prob.chi2(g_ref, f_ref), rel=1e-9)
    # dof: scalar measurements + frame priors + global priors - unknowns
    assert res.dof == prob.n_measurements + k * nf + ng - (ng + k * nf)


def test_filtered_frame_estimates_differ_from_smoothed(frame_linear):
    """The frame estimates given all frames are not the filtered ones (except the last)."""
    prob = frame_linear
    res = solve_kalman(prob, iterated=False)
    filt, filt_cov = res.extra["filtered_frame_values"], res.extra["filtered_frame_covariance"]
    sig = np.sqrt(np.diagonal(res.frame_covariance, axis1=1, axis2=2))
    assert np.max(np.abs(filt[0] - res.frame_values[0]) / sig[0]) > 1e-3
    assert np.all(np.diagonal(filt_cov[0]) > np.diagonal(res.frame_covariance[0]))
    assert_estimate_close(filt[-1], res.frame_values[-1], rtol=1e-12)


def test_state_dimension_stays_small(frame_linear, monkeypatch):
    """Each filterpy update sees [globals; one frame block], never all frames' blocks."""
    prob = frame_linear
    ng, nf, k = frame_column_map(prob)
    shapes = []
    real = filterpy.kalman.update

    def spy(x, P, z, R, H=None, return_all=False):
        shapes.append((x.shape, P.shape, H.shape, R.shape))
        return real(x, P, z, R, H, return_all)

    monkeypatch.setattr(filterpy.kalman, "update", spy)
    solve_kalman(prob, iterated=False)
    counts = prob.frame_counts()
    assert len(shapes) == k
    n = ng + nf
    for (xs, ps, hs, rs), c in zip(shapes, counts, strict=True):
        assert xs == (n,) and ps == (n, n)
        # 2 c scalar measurements compressed to n equivalent rows (QR)
        assert 2 * c > n and hs == (n, n) and rs == (n, n)


def test_empty_frame_keeps_its_prior(frame_linear):
    prob = frame_linear
    rows = np.flatnonzero(prob.frame != 2)
    holed = dataclasses.replace(prob, inputs=prob.inputs[rows],
                                measurements=prob.measurements[rows], frame=prob.frame[rows])
    g_ref, f_ref, cov = dense_step(holed, holed.layout.initial_global(),
                                   holed.layout.initial_frame(holed.n_frames))
    res = solve_kalman(holed, iterated=False)
    assert_estimate_close(res.frame_values[2], holed.frame_prior_mean[2], rtol=1e-12)
    np.testing.assert_allclose(res.frame_covariance[2], holed.frame_prior_cov[2], rtol=1e-12)
    assert_estimate_close(res.x, g_ref)
    assert_cov_close(res.frame_covariance, split_cov(holed, cov)[1])


# -- the library's own batch estimators, not only the dense reference ---------------------------
LINEAR_TIGHT = dict(step_tolerance=1e-14, cost_tolerance=1e-16)


def test_global_filter_equals_solve_batch(global_linear):
    """(a) equals the library's dense Gauss-Newton batch to 1e-9, estimate and covariance."""
    ref = solve_batch(global_linear, **LINEAR_TIGHT)
    res = solve_kalman(global_linear, iterated=False)
    assert ref.converged and ref.names == res.names
    assert_estimate_close(res.x, ref.x)
    assert_cov_close(res.covariance, ref.covariance)


def test_frame_filter_equals_solve_schur(frame_linear):
    """(b) equals the Schur-complement batch to 1e-9: globals, their marginal
    covariance, every frame's smoothed estimate and covariance."""
    ref = solve_schur(frame_linear, **LINEAR_TIGHT)
    res = solve_kalman(frame_linear, iterated=False)
    assert ref.converged and ref.names == res.names
    assert_estimate_close(res.x, ref.x)
    assert_cov_close(res.covariance, ref.covariance)
    assert_estimate_close(res.frame_values, ref.frame_values)
    assert_cov_close(res.frame_covariance, ref.frame_covariance)


# -- filterpy is really used ------------------------------------------------------------------
def test_updates_go_through_filterpy(frame_linear, monkeypatch):
    prob = frame_linear
    calls = []
    real = filterpy.kalman.update

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(filterpy.kalman, "update", spy)
    res = solve_kalman(prob, iterated=False)
    assert len(calls) == prob.n_frames
    # a linear model: the iterated update needs exactly one extra iteration per frame
    calls.clear()
    res_it = solve_kalman(prob, iterated=True)
    assert len(calls) == 2 * prob.n_frames
    assert list(res_it.extra["update_iterations"]) == [2] * prob.n_frames
    assert_estimate_close(res_it.x, res.x, rtol=1e-12)


def test_result_comes_from_filterpy_update(frame_linear, monkeypatch):
    """Sabotaging filterpy's update changes the answer: nothing bypasses it."""
    prob = frame_linear
    good = solve_kalman(prob, iterated=False)
    real = filterpy.kalman.update

    def inflated(x, P, z, R, H=None, return_all=False):
        x, P = real(x, P, z, R, H, return_all)
        return x, 4.0 * P

    monkeypatch.setattr(filterpy.kalman, "update", inflated)
    bad = solve_kalman(prob, iterated=False)
    assert not np.allclose(bad.covariance, good.covariance, rtol=0.1)


def test_process_noise_goes_through_filterpy_predict_and_smoother(frame_linear, monkeypatch):
    prob = frame_linear
    seen = {"predict": 0, "rts_smoother": 0}
    for name in seen:
        real = getattr(filterpy.kalman, name)

        def spy(*args, _real=real, _name=name, **kwargs):
            seen[_name] += 1
            return _real(*args, **kwargs)

        monkeypatch.setattr(filterpy.kalman, name, spy)
    solve_kalman(prob, iterated=False, process_noise=1e-10)
    assert seen == {"predict": prob.n_frames - 1, "rts_smoother": 1}


# -- (c) iterated update and passes on the nonlinear problem -----------------------------------
@pytest.fixture(scope="module")
def nonlinear():
    # large attitude errors (0.05 rad) so that linearisation errors are far above the noise
    s, prob = synthetic(21, attitude="estimated", n_frames=5, order=3,
                        frame_prior_sigma=5e-2, theta_scale=5e-2)
    return prob


def test_passes_converge_to_nonlinear_batch(nonlinear):
    prob = nonlinear
    ng, nf, k = frame_column_map(prob)
    g_ref, f_ref, cov = dense_gauss_newton(prob, prob.layout.initial_global(),
                                           prob.layout.initial_frame(k))
    cov_g, cov_f = split_cov(prob, cov)
    sig_g, sig_f = np.sqrt(np.diag(cov_g)), np.sqrt(np.diagonal(cov_f, axis1=1, axis2=2))

    one = solve_kalman(prob, iterated=True)
    assert one.converged and one.iterations == 1
    assert np.all(one.extra["update_iterations"] > 2)  # really relinearised
    err_one = np.max(np.abs(one.x - g_ref) / sig_g)

    ekf = solve_kalman(prob, iterated=False)
    err_ekf = np.max(np.abs(ekf.x - g_ref) / sig_g)
    assert err_ekf > 1.0  # the plain EKF is off by more than a sigma here
    assert err_one < err_ekf

    res = solve_kalman(prob, iterated=True, max_passes=20, pass_tol=1e-8)
    assert res.converged and res.status == "converged" and 1 < res.iterations < 20
    assert np.max(np.abs(res.x - g_ref) / sig_g) < 1e-8
    assert np.max(np.abs(res.frame_values - f_ref) / sig_f) < 1e-8
    assert_cov_close(res.covariance, cov_g, rtol=1e-7)
    assert_cov_close(res.frame_covariance, cov_f, rtol=1e-7)
    assert res.chi2 == pytest.approx(prob.chi2(g_ref, f_ref), rel=1e-10)
    steps = res.extra["pass_steps"]
    assert steps[-1] < 1e-8 and steps[0] > 1e3 * steps[-1]


def test_pass_limit_reports_max_iterations_or_stall(nonlinear):
    res = solve_kalman(nonlinear, iterated=False, max_passes=2, pass_tol=1e-14)
    assert not res.converged and res.status == "max-iterations" and res.iterations == 2
    # below the rounding floor the change stops decreasing: stalled, before max_passes
    res = solve_kalman(nonlinear, iterated=True, max_passes=30, pass_tol=1e-14)
    assert not res.converged and res.status == "stalled" and res.iterations < 30
    steps = res.extra["pass_steps"]
    assert steps[-1] >= steps[-2] and steps[-1] < 1e-7
    res = solve_kalman(nonlinear, iterated=True, max_update_iterations=1)
    assert not res.converged and res.status == "max-iterations"


# -- process noise ---------------------------------------------------------------------------
def direct_problem(n_frames: int, per_frame: int, sigma: float, prior_sigma: float,
                   frame=None, n=None):
    """One global ``g`` measured directly (axis 0) by ``per_frame`` rows of each frame."""
    lay = Layout.from_names(["g"]).with_prior("g", 0.0, prior_sigma)
    model = LinearModel(2, ("g",))
    rows = n_frames * per_frame if n is None else n
    jac = np.tile([1.0, 0.0], (rows, 1))
    inputs = np.concatenate([np.zeros((rows, 2)), jac, np.zeros((rows, 1))], axis=1)
    z = np.random.default_rng(0).normal(0.3, sigma, (rows, 2))
    z[:, 1] = 0.0
    frame = np.repeat(np.arange(n_frames), per_frame) if frame is None else frame
    return MeasurementProblem(model, lay, inputs, z, frame=frame, n_frames=n_frames, sigma=sigma)


def test_random_walk_reaches_the_analytic_steady_state():
    """Random walk q, measurement variance R per frame: P = (-q + sqrt(q^2 + 4 q R)) / 2."""
    sigma, m, q = 0.1, 4, 1e-4
    prob = direct_problem(300, m, sigma, prior_sigma=1.0)
    r = sigma**2 / m
    p_inf = (-q + np.sqrt(q * q + 4 * q * r)) / 2
    res = solve_kalman(prob, process_noise=q)
    assert res.covariance[0, 0] == pytest.approx(p_inf, rel=1e-9)
    # without process noise the covariance keeps shrinking as 1 / (1/P0 + K m / sigma^2)
    still = solve_kalman(prob)
    assert still.covariance[0, 0] == pytest.approx(1.0 / (1.0 + 300 * m / sigma**2), rel=1e-9)
    assert res.covariance[0, 0] > 10 * still.covariance[0, 0]


def test_random_walk_without_data_grows_linearly_in_time():
    # measurements in frame 0 only; frames 1..9 are empty
    sigma, m = 0.1, 4
    prob = direct_problem(10, m, sigma, prior_sigma=1.0, frame=np.zeros(m, dtype=int), n=m)
    p0 = 1.0 / (1.0 + m / sigma**2)
    res = solve_kalman(prob, process_noise={"g": 1e-3})
    assert res.covariance[0, 0] == pytest.approx(p0 + 9 * 1e-3, rel=1e-12)
    times = np.array([0.0, 1, 2, 4, 4, 5, 7, 8, 9, 12.5])
    res = solve_kalman(prob, process_noise_rate=2e-4, frame_times=times)
    assert res.covariance[0, 0] == pytest.approx(p0 + 12.5 * 2e-4, rel=1e-12)
    # the smoothed track: the estimate stays at frame 0's, its variance grows with time
    track_var = res.extra["global_track_covariance"][:, 0, 0]
    np.testing.assert_allclose(track_var, p0 + 2e-4 * times, rtol=1e-12)


def test_random_walk_equals_dense_random_walk_batch(frame_linear):
    """With process noise, final globals, the global track and the frame estimates equal
    the dense solution with one copy of the globals per frame and the random-walk
    increments g_k - g_k-1 ~ N(0, Q) as pseudo-measurements."""
    prob = frame_linear
    ng, nf, k = frame_column_map(prob)
    qdiag = np.random.default_rng(5).uniform(0.5, 2.0, ng) * 1e-8
    g0, f0 = prob.layout.initial_global(), prob.layout.initial_frame(k)
    lin = prob.linearize(g0, f0)
    n = k * ng + k * nf
    jac = np.zeros((prob.n_rows * 2, n))
    for i in range(prob.n_rows):
        fr = prob.frame[i]
        jac[2 * i:2 * i + 2, fr * ng:(fr + 1) * ng] = lin.jg[i]
        c = k * ng + fr * nf
        jac[2 * i:2 * i + 2, c:c + nf] = lin.jf[i]
    a, b = jac.T @ jac, jac.T @ lin.r.reshape(-1)
    idx, mean, sig = prob.layout.priors()
    a[idx, idx] += 1.0 / sig**2
    b[idx] += (mean - g0[idx]) / sig**2
    for kk in range(1, k):  # random-walk increments (all copies linearised at g0)
        d = np.zeros((ng, n))
        d[:, kk * ng:(kk + 1) * ng] = np.eye(ng)
        d[:, (kk - 1) * ng:kk * ng] = -np.eye(ng)
        a += d.T @ np.diag(1.0 / qdiag) @ d
    for kk in range(k):
        sl = slice(k * ng + kk * nf, k * ng + (kk + 1) * nf)
        info = np.linalg.inv(prob.frame_prior_cov[kk])
        a[sl, sl] += info
        b[sl] += info @ (prob.frame_prior_mean[kk] - f0[kk])
    delta = np.linalg.solve(a, b)
    cov = np.linalg.inv(a)
    g_track = g0 + delta[:k * ng].reshape(k, ng)
    f_ref = f0 + delta[k * ng:].reshape(k, nf)
    res = solve_kalman(prob, iterated=False, process_noise=qdiag)
    last = slice((k - 1) * ng, k * ng)
    assert_estimate_close(res.x, g_track[-1], rtol=1e-8)
    assert_cov_close(res.covariance, cov[last, last], rtol=1e-8)
    assert_estimate_close(res.extra["global_track"], g_track, rtol=1e-8)
    assert_estimate_close(res.frame_values, f_ref, rtol=1e-8)
    fc = np.array([cov[k * ng + i * nf:k * ng + (i + 1) * nf, k * ng + i * nf:k * ng + (i + 1) * nf]
                   for i in range(k)])
    assert_cov_close(res.frame_covariance, fc, rtol=1e-8)
    # and the random walk inflates the final covariance over the constant-state one
    const = solve_kalman(prob, iterated=False)
    assert np.all(np.diag(res.covariance) > np.diag(const.covariance))


# -- priors and input checks ------------------------------------------------------------------
def test_missing_prior_needs_diffuse():
    s = focal_plane_problem(np.random.default_rng(1), n_frames=2, order=1)
    with pytest.raises(InputError, match=r"a10.*diffuse"):
        solve_kalman(s.problem)
    s = focal_plane_problem(np.random.default_rng(1), n_frames=2, order=1, attitude="estimated")
    with pytest.raises(InputError, match=r"theta1 \(frame\)"):
        solve_kalman(with_global_priors(s.problem, 1e-2))


def test_unobservable_set_raises_naming_the_combination():
    """A diffuse start is not information: with the redundant ``full`` set the filter
    refuses, as the batch does, instead of returning the prior along the null space."""
    s = focal_plane_problem(np.random.default_rng(21), n_frames=4, stars_per_frame=30,
                            order=2, constraints="full", noise=NOISE)
    with pytest.raises(UnobservableError, match=r"theta1 - a11 - b00 - b02") as info:
        solve_kalman(s.problem, diffuse=0.01)
    assert len(info.value.combinations) == 3
    # informative priors on the globals make the same set determinable
    prob = with_global_priors(s.problem, 1e-2)
    res = solve_kalman(prob)
    assert res.converged
    # and check=False filters regardless (the caller takes the responsibility)
    assert solve_kalman(s.problem, diffuse=0.01, check=False).x.shape == (15,)


def test_check_uses_the_schur_blocks_on_large_problems(monkeypatch):
    """Above the dense-size threshold the check runs on the Schur blocks (no dense
    Jacobian) and still names the null-space combination."""
    import alignest.estimation.kalman as kalman_module

    calls = []
    real = kalman_module.check_observability

    def spy(*args, **kw):
        calls.append(kw.get("dense_limit"))
        return real(*args, **kw)

    monkeypatch.setattr(kalman_module, "check_observability", spy)
    monkeypatch.setattr(kalman_module, "_DENSE_CHECK_ENTRIES", 0)
    s = focal_plane_problem(np.random.default_rng(21), n_frames=4, stars_per_frame=30,
                            order=2, constraints="full", noise=NOISE)
    with pytest.raises(UnobservableError, match=r"theta1 - a11 - b00 - b02"):
        solve_kalman(s.problem, diffuse=0.01)
    assert calls == [0]


def test_param_priors_on_every_frame_parameter_count_as_the_frame_prior():
    """The filter accepts Param priors on the frame parameters instead of an eq-41
    frame prior; the check counts them (frames with too few stars for their three
    angles are then fine), and the result is that of check=False."""
    s = focal_plane_problem(np.random.default_rng(23), n_frames=4, stars_per_frame=20,
                            order=2, attitude="estimated", noise=NOISE)
    lay = s.problem.layout
    for n in lay.free_frame:
        lay = lay.with_prior(n, 0.0, 1e-2)
    prob = dataclasses.replace(s.problem, layout=lay)
    keep = np.flatnonzero((prob.frame != 2) | (np.arange(prob.n_rows) % 20 == 0))
    short = dataclasses.replace(prob, inputs=prob.inputs[keep],
                                measurements=prob.measurements[keep], frame=prob.frame[keep])
    assert np.sum(short.frame == 2) == 1                 # 2 scalar measurements, 3 angles
    res = solve_kalman(short, diffuse=0.01)
    ref = solve_kalman(short, diffuse=0.01, check=False)
    np.testing.assert_array_equal(res.x, ref.x)
    # without the priors the same frame is short of data
    bare = dataclasses.replace(short, layout=s.problem.layout)
    with pytest.raises(InsufficientDataError, match=r"frame 2 has 2 scalar measurements"):
        solve_kalman(bare, diffuse=0.01)


def test_too_few_measurements_raise_naming_both_counts():
    s = focal_plane_problem(np.random.default_rng(22), n_frames=1, stars_per_frame=4,
                            order=3, noise=NOISE)   # 8 scalar measurements, 20 free
    with pytest.raises(InsufficientDataError, match=r"^8 scalar measurements.* 20 free param"):
        solve_kalman(s.problem, diffuse=0.01)


def test_diffuse_prior_approaches_the_unconstrained_batch(global_linear):
    """Without priors, a diffuse initial covariance approximates the unconstrained batch
    solution (bias ~ (sigma / diffuse)^2), until the covariance form loses accuracy."""
    prob = global_linear
    lay = prob.layout
    bare = dataclasses.replace(prob, layout=Layout(tuple(dataclasses.replace(p, prior=None)
                                                         for p in lay.params)))
    g0 = bare.layout.initial_global()
    g_ref, _, cov_ref = dense_step(bare, g0, np.zeros((bare.n_frames, 0)), use_priors=False)
    sig = np.sqrt(np.diag(cov_ref))

    def error(diffuse):
        res = solve_kalman(bare, diffuse=diffuse, iterated=False)
        assert res.dof == bare.n_measurements - lay.n_free_global  # diffuse priors not counted
        return np.max(np.abs(res.x - g_ref) / sig)

    e1, e10 = error(1.0), error(10.0)
    assert e10 < 1e-3 and e10 < e1 / 30
    # per-parameter diffuse sigmas: wider on the poorly determined coefficients
    per_name = {n: (1.0 if n.startswith("theta") else 30.0) for n in lay.free_global}
    assert error(per_name) < e10 / 3


@pytest.mark.parametrize("kwargs, match", [
    (dict(process_noise=1e-9, process_noise_rate=1e-9), "not both"),
    (dict(process_noise_rate=1e-9), "needs frame_times"),
    (dict(process_noise=np.ones(2)), "shape"),
    (dict(process_noise={"nope": 1.0}), "unknown global"),
    (dict(process_noise=-1.0), "semi-definite"),
    (dict(diffuse=0.0), "diffuse"),
    (dict(max_passes=0), "max_passes"),
])
def test_bad_options_raise(frame_linear, kwargs, match):
    with pytest.raises(InputError, match=match):
        solve_kalman(frame_linear, **kwargs)


def test_bad_frame_times_raise(frame_linear):
    k = frame_linear.n_frames
    with pytest.raises(InputError, match="non-decreasing"):
        solve_kalman(frame_linear, process_noise_rate=1e-9, frame_times=np.arange(k)[::-1])
    with pytest.raises(InputError, match="shape"):
        solve_kalman(frame_linear, process_noise_rate=1e-9, frame_times=np.arange(k + 1))
    with pytest.raises(InputError, match="only used with"):
        solve_kalman(frame_linear, frame_times=np.arange(k))


def test_estimator_object_equals_function(frame_linear):
    est = KalmanGlobalEstimator(iterated=False)
    a, b = est.solve(frame_linear), solve_kalman(frame_linear, iterated=False)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.frame_covariance, b.frame_covariance)


@pytest.mark.slow
def test_docs_example_runs():
    doc = Path(__file__).resolve().parents[2] / "docs" / "estimators-kalman.md"
    blocks = re.findall(r"```python\n(.*?)```", doc.read_text(), flags=re.S)
    assert blocks, "docs/estimators-kalman.md has no python example"
    for code in blocks:
        exec(compile(code, str(doc), "exec"), {})


def test_benchmark_runs_and_ends_with_json(capsys):
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_kalman.py"
    bench = runpy.run_path(str(path), run_name="bench_kalman")
    out = bench["main"](["--frames", "3", "6", "--stars", "15", "--order", "2", "--json"])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == out
    assert set(last) == {"benchmark", "K", "ours_per_frame_s", "full_state_per_frame_s", "ratio"}
    assert last["benchmark"] == "kalman" and last["K"] == [3, 6]
    assert all(t > 0 for t in last["ours_per_frame_s"] + last["full_state_per_frame_s"])
