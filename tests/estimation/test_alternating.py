"""Alternating ("team") estimation and the random walk of Shuster & Lopes (1994), eqs 61-65."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from alignest.errors import InputError, UnobservableError
from alignest.estimation.alternating import (
    Step,
    alternating_schedule,
    estimate_alternating,
    random_walk_covariance,
    resolve_group,
    simulate_random_walk,
)
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.result import build_result
from alignest.params import Layout
from alignest.simulation.synthetic import focal_plane_problem
from alignest.transforms.base import Evaluation, Transform


# -- a small dense Gauss-Newton solver for the tests (the package's lives in batch.py) ------
def gauss_newton(problem: MeasurementProblem, max_iter: int = 20, tol: float = 1e-13):
    """Dense Gauss-Newton over the free global and all frames' free frame parameters."""
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    g = lay.initial_global()
    f = lay.initial_frame(k)
    p_idx, p_mean, p_sig = lay.priors()
    has_fp = nf and problem.frame_prior_cov is not None
    if has_fp:
        fp_root = np.linalg.inv(np.linalg.cholesky(problem.frame_prior_cov))  # L^-1
    converged, iterations = False, 0
    while iterations < max_iter:
        iterations += 1
        lin = problem.linearize(g, f)
        n, m = lin.r.shape
        jac = np.zeros((n, m, ng + k * nf))
        jac[..., :ng] = lin.jg
        fr = problem.frame[lin.rows]
        for j in range(nf):
            jac[np.arange(n), :, ng + fr * nf + j] = lin.jf[..., j]
        jac = jac.reshape(n * m, -1)
        r = lin.r.reshape(-1)
        if len(p_idx):
            jp = np.zeros((len(p_idx), jac.shape[1]))
            jp[np.arange(len(p_idx)), p_idx] = 1.0 / p_sig
            jac = np.vstack([jac, jp])
            r = np.concatenate([r, (p_mean - g[p_idx]) / p_sig])
        if has_fp:
            jf = np.zeros((k * nf, jac.shape[1]))
            rf = np.zeros(k * nf)
            for kk in range(k):
                sl = slice(kk * nf, (kk + 1) * nf)
                jf[sl, ng + kk * nf: ng + (kk + 1) * nf] = fp_root[kk]
                rf[sl] = fp_root[kk] @ (problem.frame_prior_mean[kk] - f[kk])
            jac = np.vstack([jac, jf])
            r = np.concatenate([r, rf])
        info = jac.T @ jac
        delta = np.linalg.solve(info, jac.T @ r)
        g = g + delta[:ng]
        f = f + delta[ng:].reshape(k, nf)
        if np.max(np.abs(delta), initial=0.0) < tol:
            converged = True
            break
    cov = np.linalg.inv(info)
    cov_f = np.stack([cov[ng + i * nf: ng + (i + 1) * nf, ng + i * nf: ng + (i + 1) * nf]
                      for i in range(k)]) if nf else None
    return build_result(problem, method="test-gauss-newton", g=g, cov_g=cov[:ng, :ng], f=f,
                        cov_f=cov_f, iterations=iterations, converged=converged,
                        status="converged" if converged else "max-iterations",
                        message="test solver", n_prior=len(p_idx))


# -- the linear redundant toy of eq 61 ----------------------------------------------------------
class RedundantSum(Transform):
    """``z = theta + a`` for ``d`` independent components (eq 61); the input is unused."""

    n_in = 1
    supports_second = False

    def __init__(self, d: int):
        self.d = d
        self.n_out = d
        self.param_names = tuple(f"t{i}" for i in range(d)) + tuple(f"u{i}" for i in range(d))

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        d = self.d
        lead = np.broadcast_shapes(x.shape[:-1], p.shape[:-1])
        y = np.broadcast_to(p[..., :d] + p[..., d:], lead + (d,))
        if not jacobians:
            return Evaluation(y=y)
        jac = np.broadcast_to(np.hstack([np.eye(d), np.eye(d)]), lead + (d, 2 * d))
        return Evaluation(y=y, dy_dx=np.zeros(lead + (d, 1)), dy_dp=jac)


def toy_problem(rng, n_calibrations: int, d: int, r: float):
    """One row per frame, z_k = theta + a + v_k with truth 0: ``d`` independent trials at once."""
    model = RedundantSum(d)
    lay = Layout.from_names(model.param_names)
    z = rng.normal(0.0, np.sqrt(r), (n_calibrations, d))
    prob = MeasurementProblem(model, lay, np.zeros((n_calibrations, 1)), z,
                              frame=np.arange(n_calibrations), sigma=np.sqrt(r))
    groups = ([f"t{i}" for i in range(d)], [f"u{i}" for i in range(d)])
    return prob, groups, z


@pytest.fixture
def rng():
    return np.random.default_rng(1994)


# -- the random-walk model ------------------------------------------------------------------------
def test_random_walk_covariance_grows_by_2R_per_two_steps():
    r = 2.5e-6
    n = np.arange(0, 11)
    cov = random_walk_covariance(n, r)
    np.testing.assert_allclose(cov, n * r)
    np.testing.assert_allclose(cov[2:] - cov[:-2], 2 * r)
    mat = np.array([[2.0, 0.3], [0.3, 1.0]])
    np.testing.assert_allclose(random_walk_covariance(7, mat, initial_covariance=0.5 * mat),
                               7.5 * mat)


def test_random_walk_covariance_reproduces_the_five_year_example():
    n = 5 * 365  # daily calibrations for five years
    r = 1.0
    cov = random_walk_covariance(n, r)
    assert 1600 <= cov <= 1900  # "on the order of 1600 R"
    ratio = np.sqrt(cov / r)
    assert 40 <= ratio <= 43  # "a factor of 40" too optimistic
    five_arcsec = np.radians(5.0 / 3600.0)
    walk_arcmin = np.degrees(np.sqrt(random_walk_covariance(n, five_arcsec**2))) * 60.0
    assert 3.4 <= walk_arcmin <= 3.6  # "on the order of 3.5 arc minutes"


def test_monte_carlo_of_eq61_agrees_with_the_model(rng):
    n_trials, n_cal, r = 4000, 60, 1.0
    sim = simulate_random_walk(rng, n_cal, r, n_trials)
    sample = sim.sample_covariance()[:, 0, 0]
    predicted = random_walk_covariance(np.arange(1, n_cal + 1), r)
    se = np.sqrt(2.0 / n_trials) * predicted  # standard error of a sample variance
    assert np.all(np.abs(sample - predicted) < 4.5 * se)
    # the sum theta* + a* stays determined to R (Fig. 5)
    total = sim.theta[:, -1, 0] + sim.a[:, -1, 0]
    assert abs(total.var() - r) < 4.5 * np.sqrt(2.0 / n_trials) * r
    # eqs 64-65: each estimate changes by v_{2k+2} - v_{2k+1} between its updates
    step_a = np.diff(sim.a[:, 1::2, 0], axis=1)
    assert abs(step_a.var() - 2 * r) < 4.5 * np.sqrt(2.0 / step_a.size) * 2 * r


def test_monte_carlo_vector_parameters_and_a_priori_error(rng):
    r = np.array([[1.0, 0.4], [0.4, 2.0]])
    sim = simulate_random_walk(rng, 9, r, 20000, a_apriori=[0.0, 0.0], a_true=[0.0, 0.0])
    np.testing.assert_allclose(sim.sample_covariance()[-1], 9 * r, rtol=0.06, atol=0.1)
    # an a priori error in a enters every later estimate once
    sim = simulate_random_walk(rng, 1, 1.0, 200, a_apriori=0.3)
    np.testing.assert_allclose(sim.theta[:, 0, 0].mean(), -0.3, atol=0.25)


# -- alternating estimation: the linear redundant toy --------------------------------------------
def test_alternating_toy_follows_eqs_62_and_63_exactly(rng):
    n, d, r = 12, 5, 1e-4
    prob, groups, z = toy_problem(rng, n, d, r)
    res = estimate_alternating(prob, groups, solver=gauss_newton)
    theta, a = np.zeros(d), np.zeros(d)
    for k in range(n):  # k = 0 is the paper's calibration 1 (odd: theta)
        if k % 2 == 0:
            theta = z[k] - a  # eq 62
        else:
            a = z[k] - theta  # eq 63
        np.testing.assert_allclose(res.values[k, :d], theta, atol=1e-12)
        np.testing.assert_allclose(res.values[k, d:], a, atol=1e-12)
    assert np.array_equal(res.updated[:, 0], np.arange(n) % 2 == 0)
    assert np.array_equal(res.updated[:, d], np.arange(n) % 2 == 1)
    assert res.converged.all()


@pytest.mark.slow
def test_alternating_toy_random_walks_with_the_predicted_variance(rng):
    """Components are independent trials: their spread after n steps is n R."""
    n, d, r = 40, 250, 1e-6
    prob, groups, _ = toy_problem(rng, n, d, r)
    res = estimate_alternating(prob, groups, solver=gauss_newton)
    for step in (1, 2, 11, 40):
        latest = res.values[step - 1, :d] if step % 2 else res.values[step - 1, d:]
        predicted = random_walk_covariance(step, r)
        assert abs(latest.var() - predicted) < 4.5 * np.sqrt(2.0 / d) * predicted
    # each team reports R every time: the reported sigma understates the spread sqrt(n)-fold
    _, sigma_t = res.history("t0")
    np.testing.assert_allclose(sigma_t, np.sqrt(r), rtol=1e-10)
    spread = res.values[-2, :d].std()  # theta after step 39
    assert spread / sigma_t[-1] > 0.8 * np.sqrt(39)


# -- alternating estimation on the focal-plane sensor ---------------------------------------------
N_TRIALS, N_FRAMES, NOISE = 24, 40, np.radians(0.01)
THETA = ("theta1", "theta2", "theta3")


def _focal_plane_problem(rng, constraints, n_frames):
    """The paper's set-up (truth zero, 50 stars, 20 deg field), attitude known."""
    return focal_plane_problem(rng, n_frames=n_frames, stars_per_frame=50, order=2,
                               constraints=constraints, noise=NOISE, theta_scale=0.0,
                               coefficient_scale=0.0).problem


def _focal_plane_runs(constraints: str, seed: int):
    """Errors and reported sigmas of theta1..3 after each step, over trials."""
    errors, sigmas = [], []
    for child in np.random.SeedSequence(seed).spawn(N_TRIALS):
        prob = _focal_plane_problem(np.random.default_rng(child), constraints, N_FRAMES)
        res = estimate_alternating(prob, ("theta", "distortion"), solver=gauss_newton)
        cols = [res.names.index(n) for n in THETA]
        errors.append(res.values[:, cols])  # truth is zero: estimates are errors
        sigmas.append(res.sigma[:, cols])
    return np.array(errors), np.array(sigmas)  # (n_trials, n_steps, 3)


@pytest.fixture(scope="module")
def focal_plane_methods():
    out = {m: _focal_plane_runs(c, seed)
           for m, c, seed in (("method1", "full", 11), ("method2", "shuster-lopes", 12))}
    # Method 3 on one frame: theta and the reduced distortion together (marginal sigma)
    joint = [gauss_newton(_focal_plane_problem(np.random.default_rng(s), "shuster-lopes", 1))
             for s in range(8)]
    out["joint_sigma"] = np.mean([r.x_sigma[:3] for r in joint], axis=0)
    return out


def _theta_step_spread(err, sig):
    """RMS error and mean reported sigma at the theta steps (odd calibrations)."""
    e, s = err[:, ::2], sig[:, ::2]
    return np.sqrt(np.mean(e * e, axis=0)), s.mean(axis=0)  # (n_theta_steps, 3)


@pytest.mark.slow
def test_non_redundant_set_does_not_random_walk(focal_plane_methods):
    """Method 2 (shuster-lopes): the theta error spread settles at the one-frame joint
    (Method 3) uncertainty and stays there."""
    spread, _ = _theta_step_spread(*focal_plane_methods["method2"])
    late, mid = spread[-6:].mean(axis=0), spread[5:11].mean(axis=0)
    assert np.all(late < 1.4 * mid)  # no growth between steps ~11-21 and ~29-39
    ratio = late / focal_plane_methods["joint_sigma"]
    assert np.all((0.6 < ratio) & (ratio < 1.5))


@pytest.mark.slow
def test_redundant_set_random_walks(focal_plane_methods):
    """Method 1 (full): theta1 and theta2 walk together with b00 and a00 (eq 21)."""
    spread1, _ = _theta_step_spread(*focal_plane_methods["method1"])
    spread2, _ = _theta_step_spread(*focal_plane_methods["method2"])
    assert np.all(spread1[-6:, :2].mean(axis=0) > 2.0 * spread1[:3, :2].mean(axis=0))
    assert np.all(spread1[-6:, :2].mean(axis=0) > 2.0 * spread2[-6:, :2].mean(axis=0))


@pytest.mark.slow
def test_reported_covariance_understates_the_spread_once_estimates_walk(focal_plane_methods):
    """Each team reports a one-frame covariance with the other team's values taken as
    exact: it does not grow while the actual error does (the paper's point)."""
    spread, reported = _theta_step_spread(*focal_plane_methods["method1"])
    assert np.all(spread[-6:, :2].mean(axis=0) / reported[-6:, :2].mean(axis=0) > 4.0)
    np.testing.assert_allclose(reported[-1], reported[0], rtol=0.25)
    # without the walk the understatement is bounded by the theta-distortion coupling
    spread2, reported2 = _theta_step_spread(*focal_plane_methods["method2"])
    assert np.all(spread2[-6:].mean(axis=0) / reported2[-6:].mean(axis=0) < 3.0)


# -- generic groups, schedules, frame parameters --------------------------------------------------
def test_default_schedule_is_odd_theta_even_distortion():
    steps = alternating_schedule(5)
    assert [s.group for s in steps] == [0, 1, 0, 1, 0]
    assert [s.frames for s in steps] == [(0,), (1,), (2,), (3,), (4,)]
    assert [s.group for s in alternating_schedule(5, 3)] == [0, 1, 2, 0, 1]


def test_group_words_follow_the_constraint_set(rng):
    full = focal_plane_problem(rng, n_frames=2, constraints="full").problem.layout
    sl = focal_plane_problem(rng, n_frames=2, constraints="shuster-lopes").problem.layout
    assert resolve_group("theta", sl) == ("theta1", "theta2", "theta3")
    assert "a00" in resolve_group("distortion", full)
    d = resolve_group("distortion", sl)
    assert "a00" not in d and "b00" not in d and "b10" not in d and "a01" in d
    with pytest.raises(InputError, match="tied"):
        resolve_group(["b10"], sl)
    with pytest.raises(InputError, match="fixed"):
        resolve_group(["a00"], sl)
    with pytest.raises(InputError, match="unknown group word"):
        resolve_group("alignment", sl)


def test_custom_schedule_with_labels_and_frame_sets(rng):
    syn = focal_plane_problem(rng, n_frames=6, order=2, constraints="shuster-lopes",
                              noise=1e-4)
    prob = syn.problem
    groups = {"ops": "theta", "instrument": "distortion"}
    schedule = [("instrument", (0, 1, 2)), Step(0, (3,)), "ops", ("ops", 5)]
    res = estimate_alternating(prob, groups, schedule, solver=gauss_newton)
    assert res.group_labels == ("ops", "instrument")
    assert [s.frames for s in res.steps] == [(0, 1, 2), (3,), (2,), (5,)]
    assert [s.group for s in res.steps] == [1, 0, 0, 0]
    # first step: theta held at its initial value (0), distortion estimated from 3 frames
    first = res.results[0]
    assert set(first.names) == set(resolve_group("distortion", prob.layout))
    assert first.residuals.shape == (150, 2)
    # theta never estimated before step 2: no reported sigma (no prior)
    th = res.names.index("theta1")
    assert np.isnan(res.sigma[0, th]) and np.isfinite(res.sigma[1, th])
    # the reported covariance is block diagonal by group
    dist = [res.names.index(n) for n in res.groups[1]]
    assert np.all(res.covariance[-1][np.ix_([th], dist)] == 0.0)
    # tied b10 follows a01 in the global values
    vals = res.global_values()
    assert vals["b10"] == vals["a01"] and vals["a00"] == 0.0


def test_one_group_over_all_frames_is_the_batch_estimate(rng):
    """Sub-problem construction (rows, sigma, frame parameters, frame priors) is faithful."""
    syn = focal_plane_problem(rng, n_frames=4, order=2, constraints="shuster-lopes",
                              attitude="estimated", frame_prior_sigma=1e-3, noise=1e-4)
    prob = syn.problem
    everything = list(prob.layout.free_global + prob.layout.free_frame)
    res = estimate_alternating(prob, [everything], [(0, range(4))], solver=gauss_newton)
    direct = gauss_newton(prob)
    np.testing.assert_allclose(res.values[-1], direct.x, atol=1e-12)
    np.testing.assert_allclose(res.covariance[-1], direct.covariance, rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(res.frame_values, direct.frame_values, atol=1e-12)
    np.testing.assert_allclose(res.frame_covariance, direct.frame_covariance, rtol=1e-9,
                               atol=1e-20)


def test_frame_parameters_in_a_group(rng):
    """Attitude estimated per frame: theta steps estimate their frame's attitude only."""
    syn = focal_plane_problem(rng, n_frames=4, order=2, constraints="shuster-lopes",
                              attitude="estimated", frame_prior_sigma=1e-3, noise=1e-4,
                              coefficient_scale=0.0)
    res = estimate_alternating(syn.problem, ("theta", "distortion"), solver=gauss_newton)
    assert res.frame_names == ("theta1", "theta2", "theta3")
    assert res.names == tuple(n for n in syn.problem.layout.free_global)
    # frames 0 and 2 updated theta; frames 1 and 3 kept the a priori attitude (zero correction)
    assert np.all(np.isfinite(res.frame_covariance[[0, 2]]))
    assert np.all(np.isnan(res.frame_covariance[[1, 3]]))
    np.testing.assert_array_equal(res.frame_values[[1, 3]], 0.0)
    # frame 0 is estimated with the (true, zero) a priori distortion; frame 2 with the
    # distortion of frame 1, which absorbed part of frame 1's unestimated attitude
    sigma0 = np.sqrt(np.diag(res.frame_covariance[0]))
    assert np.all(np.abs(res.frame_values[0] - syn.truth_frame[0]) < 4.0 * sigma0)
    assert res.layout.param("theta1").value.shape == (4,)


def test_bad_groups_and_schedules_are_rejected(rng):
    prob = focal_plane_problem(rng, n_frames=3, constraints="shuster-lopes").problem
    with pytest.raises(InputError, match="in no group"):
        estimate_alternating(prob, ["theta"], solver=gauss_newton)
    with pytest.raises(InputError, match="is in groups"):
        estimate_alternating(prob, ["theta", ["theta1", "a10"], "distortion"],
                             solver=gauss_newton)
    with pytest.raises(InputError, match=r"frame\(s\) \[7\]"):
        estimate_alternating(prob, schedule=[(0, 7)], solver=gauss_newton)
    with pytest.raises(InputError, match="names group 'ops'"):
        estimate_alternating(prob, schedule=["ops"], solver=gauss_newton)


def test_solver_errors_name_the_step(rng):
    prob = focal_plane_problem(rng, n_frames=2, constraints="shuster-lopes").problem

    def failing(problem):
        raise UnobservableError("singular")

    with pytest.raises(UnobservableError) as info:
        estimate_alternating(prob, solver=failing)
    assert any("alternating step 1: group 'theta'" in n for n in info.value.__notes__)


def test_default_solver_is_batch_when_available(rng):
    prob = focal_plane_problem(rng, n_frames=2, constraints="shuster-lopes", noise=1e-4).problem
    if importlib.util.find_spec("alignest.estimation.batch") is None:
        with pytest.raises(ImportError, match="pass solver="):
            estimate_alternating(prob)
    else:  # batch.py is merged: the default solver is solve_batch
        res = estimate_alternating(prob, solver_options={"step_tolerance": 1e-12,
                                                         "cost_tolerance": 1e-15})
        ref = estimate_alternating(prob, solver=gauss_newton)
        np.testing.assert_allclose(res.values, ref.values, atol=1e-9)
