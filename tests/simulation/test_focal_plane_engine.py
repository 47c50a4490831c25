"""The vectorised focal-plane methods engine: model, solvers, seeding, prediction."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from alignest.errors import UnobservableError
from alignest.geometry.rotations import rotation_matrix_derivatives
from alignest.simulation.focal_plane import _rotation_and_left_jacobian
from alignest.simulation.kinds import get_kind
from alignest.simulation.scenario import parse_scenario

BASE = """
[scenario]
name = "engine"
experiments = 8
seed = 11

[sensor]
fov_deg = 20.0
stars_per_frame = 40
noise_deg = {noise}
distortion_order = {order}

[truth]
theta_deg = [0.4, -0.3, 0.8]

[truth.distortion]
a10 = 0.002
b01 = -0.003

[frames]
count = {frames}
attitude = "{attitude}"
"""

METHODS = {
    "alt": '[[method]]\nname = "alt"\nestimator = "alternating"\nconstraints = "{c}"\n',
    "sim": '[[method]]\nname = "sim"\nestimator = "simultaneous"\nconstraints = "{c}"\n',
    "batch": '[[method]]\nname = "batch"\nestimator = "batch"\nconstraints = "{c}"\n',
    "kalman": '[[method]]\nname = "kalman"\nestimator = "kalman"\nconstraints = "{c}"\n',
}


def scenario(methods=("alt", "sim"), constraints="shuster-lopes", *, order=2, frames=4,
             attitude="known", noise=0.5):
    text = BASE.format(order=order, frames=frames, attitude=attitude, noise=noise)
    for m in methods:
        text += "\n" + METHODS[m].format(c=constraints)
    return parse_scenario(text, "engine.toml")


def engine(sc):
    return get_kind(sc.kind).engine(sc)


def streams(n, seed=11, start=0):
    return [np.random.SeedSequence(seed, spawn_key=(i,)) for i in range(start, start + n)]


def test_experiment_streams_are_the_spawned_children():
    """Experiment i uses SeedSequence(seed).spawn(N)[i] (built by its spawn key)."""
    eng = engine(scenario(("sim",)))
    children = np.random.SeedSequence(11).spawn(6)
    xy_a, z_a = eng.simulate(children[2:5])
    xy_b, z_b = eng.simulate(streams(3, start=2))
    assert np.array_equal(xy_a, xy_b) and np.array_equal(z_a, z_b)


def test_rotation_and_left_jacobian_match_the_library():
    for scale in (1e-3, 0.2, 1.5):
        th = np.random.default_rng(0).normal(0.0, scale, (20, 3))
        r, m = _rotation_and_left_jacobian(th)
        r2, dr = rotation_matrix_derivatives(th)
        assert np.allclose(r, r2, atol=1e-15)
        # dR/dtheta_k = [[M e_k]] R
        from alignest.geometry.rotations import shuster_skew

        for k in range(3):
            assert np.allclose(shuster_skew(m[..., :, k]) @ r, dr[:, k], atol=1e-14)


@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("blocks", ["all", "theta", "distortion"])
def test_normal_equations_equal_the_chain_jacobian(order, blocks):
    eng = engine(scenario(order=order))
    rng = np.random.default_rng(order)
    nf = len(eng.names)
    xy = rng.uniform(-0.17, 0.17, (3, 2, 25, 2))
    p = rng.normal(0.0, 0.05, (3, 2, nf))
    p[..., :3] = rng.normal(0.0, 0.3, (3, 2, 3))  # finite rotations
    z = xy + rng.normal(0.0, 0.02, xy.shape)
    info, grad = eng.normal_equations(xy, z, p, blocks)
    ev = eng.chain.evaluate(xy, p[:, :, None, :])
    jac = ev.dy_dp.reshape(3, 2, 50, nf) / eng.sigma
    res = ((z - ev.y) / eng.sigma).reshape(3, 2, 50)
    info_ref = np.swapaxes(jac, -1, -2) @ jac
    grad_ref = np.einsum("afmk,afm->afk", jac, res)
    keep = np.zeros(nf, dtype=bool)
    keep[:3] = blocks in ("all", "theta")
    keep[3:] = blocks in ("all", "distortion")
    mask = keep[:, None] & keep[None, :]
    scale = np.abs(info_ref).max()
    assert np.abs((info - info_ref)[..., mask]).max() < 1e-12 * scale
    assert np.all(info[..., ~mask] == 0.0)
    assert np.abs((grad - grad_ref)[..., keep]).max() < 1e-12 * np.abs(grad_ref).max()


def test_chunking_does_not_change_an_experiment():
    eng = engine(scenario(("alt", "sim", "kalman")))
    whole = eng.run(streams(6))
    a, b = eng.run(streams(2)), eng.run(streams(4, start=2))
    both = np.concatenate([a.estimates, b.estimates], axis=1)
    assert np.allclose(whole.estimates, both, rtol=0, atol=1e-15)
    assert np.allclose(whole.covariance_sum, a.covariance_sum + b.covariance_sum, rtol=1e-12)


def test_simultaneous_is_the_exact_least_squares_solution():
    sc = scenario(("sim",), frames=2)
    eng = engine(sc)
    ss = streams(3)
    res = eng.run(ss)
    xy, z = eng.simulate(ss)
    lay = eng.plans[0].layout
    for e in range(3):
        for k in range(2):
            def fun(g, e=e, k=k):
                full = lay.full(g)
                return ((z[e, k] - eng.chain(xy[e, k], full)) / eng.sigma).ravel()

            def jac(g, e=e, k=k):
                j = eng.chain.evaluate(xy[e, k], lay.full(g)).dy_dp / eng.sigma
                return -j.reshape(-1, j.shape[-1]) @ lay.T_global

            ref = least_squares(fun, np.zeros(lay.n_free_global), jac=jac, xtol=1e-15,
                                ftol=1e-15, gtol=1e-15, method="lm")
            ours = lay.free_from_full(res.estimates[0, e, k])[0]
            assert np.sum(fun(ours) ** 2) <= np.sum(ref.fun ** 2) * (1 + 1e-13)
            assert np.allclose(res.estimates[0, e, k], lay.full(ref.x), rtol=0, atol=1e-7)
            # converged to the tolerance: a further Gauss-Newton step (with the chain's
            # Jacobian) is below 1e-10 rad / focal-plane units
            step = np.linalg.lstsq(jac(ours), -fun(ours), rcond=None)[0]
            assert np.max(np.abs(step)) < 1e-10


def test_alternating_updates_hold_the_other_group():
    eng = engine(scenario(("alt",), "full", frames=4))
    res = eng.run(streams(3))
    est = res.estimates[0]
    # frame 1 (theta) leaves the distortion at the a priori zero; frame 2 (distortion)
    # leaves theta at its frame-1 value; frame 3 updates theta again
    assert np.all(est[:, 0, 3:] == 0.0)
    assert np.all(est[:, 1, :3] == est[:, 0, :3])
    assert np.all(est[:, 2, 3:] == est[:, 1, 3:])
    assert np.all(est[:, 2, :3] != est[:, 1, :3])


def test_estimated_attitude_single_frame_equals_known():
    """From one frame, a frame-specific theta (Schur path) and a global theta agree."""
    known = engine(scenario(("sim",), attitude="known", frames=3)).run(streams(4))
    est = engine(scenario(("sim",), attitude="estimated", frames=3)).run(streams(4))
    assert np.allclose(known.estimates, est.estimates, rtol=0, atol=1e-9)  # the tolerance
    assert np.allclose(known.covariance_sum, est.covariance_sum, rtol=1e-9)


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_kalman_is_the_sequential_form_of_batch(attitude):
    eng = engine(scenario(("batch", "kalman"), frames=5, attitude=attitude, noise=0.005))
    res = eng.run(streams(5))
    at_truth = res.other_covariance_sums["at_truth"]
    assert np.allclose(at_truth[0], at_truth[1], rtol=1e-9, atol=0)
    # the estimates differ only by the filter's linearisation of past frames at their
    # earlier estimates, a second-order effect: a fraction of the standard deviation
    # proportional to the noise (2.6e-3 at 0.005 deg, 2.6e-2 at 0.05 deg)
    std = np.sqrt(at_truth[0].diagonal(axis1=-2, axis2=-1) / 5)  # (K, n_full)
    diff = np.abs(res.estimates[0] - res.estimates[1])
    free = std > 0
    assert np.all(diff[:, free] < 0.01 * std[free])
    assert np.all(diff[:, 0] < 1e-12)  # frame 1: the same single-frame problem


def test_prediction_of_a_single_frame_is_the_inverse_information():
    eng = engine(scenario(("sim",), frames=2))
    ss = streams(5)
    xy, _ = eng.simulate(ss)
    pred = eng.predict(xy)[0]  # (K, n_full, n_full), summed over experiments
    lay = eng.plans[0].layout
    for k in range(2):
        tot = 0.0
        for e in range(5):
            j = eng.chain.evaluate(xy[e, k], eng.truth_full).dy_dp / eng.sigma
            j = j.reshape(-1, j.shape[-1]) @ lay.T_global
            tot = tot + lay.T_global @ np.linalg.inv(j.T @ j) @ lay.T_global.T
        assert np.allclose(pred[k], tot, rtol=1e-9, atol=1e-12 * np.abs(tot).max())


def test_prediction_at_the_estimates_of_a_single_frame():
    """Simultaneous: the at-estimates prediction is the inverse information at each
    update's estimate (its last linearisation point, within the solver tolerance);
    the reported one is the mean of it and the truth's."""
    eng = engine(scenario(("sim",), frames=2))
    ss = streams(4)
    res = eng.run(ss)
    xy, _ = eng.simulate(ss)
    lay = eng.plans[0].layout
    for k in range(2):
        tot = 0.0
        for e in range(4):
            j = eng.chain.evaluate(xy[e, k], res.estimates[0, e, k]).dy_dp / eng.sigma
            j = j.reshape(-1, j.shape[-1]) @ lay.T_global
            tot = tot + lay.T_global @ np.linalg.inv(j.T @ j) @ lay.T_global.T
        got = res.other_covariance_sums["at_estimates"][0, k]
        assert np.allclose(got, tot, rtol=1e-6, atol=1e-7 * np.abs(tot).max())
    both = res.other_covariance_sums
    assert np.array_equal(res.covariance_sum, 0.5 * (both["at_truth"] + both["at_estimates"]))
    ref = eng.predict(xy)
    assert np.allclose(both["at_truth"], ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def linearised(sc):
    from dataclasses import replace

    return replace(sc, solver=replace(sc.solver, model="linearised"))


def test_linearised_model_is_eq53_solved_in_one_step():
    """[solver] model = "linearised": z = z0 + H lambda with H at the a priori point
    (eq 53); every update is that linear least squares, in one step."""
    sc = linearised(scenario(("alt", "sim"), frames=3))
    eng = engine(sc)
    ss = streams(3)
    res = eng.run(ss)
    assert np.all(res.iterations == 3 * 3)  # one per experiment and frame
    xy, z = eng.simulate(ss)
    p0 = np.zeros(len(eng.names))  # the a priori point (a priori zero)
    for m, plan in enumerate(eng.plans):
        lay = plan.layout
        for e in range(3):
            g = lay.initial_global()
            for k in range(3):
                h0 = eng.chain(xy[e, k], p0)  # z0 = x (eq 54)
                jac = eng.chain.evaluate(xy[e, k], p0).dy_dp.reshape(-1, len(p0))
                sel = plan.group(k)
                rhs = (z[e, k] - h0).ravel() - jac @ (lay.full(g) - p0)
                a = jac @ plan.tg[:, sel]
                g = g.copy()
                g[sel] += np.linalg.lstsq(a, rhs, rcond=None)[0]
                assert np.allclose(res.estimates[m, e, k], lay.full(g), rtol=0, atol=1e-12)
    # the linearised model's Jacobian is the same everywhere: both linearisations agree
    both = res.other_covariance_sums
    assert np.array_equal(both["at_truth"], both["at_estimates"])


def test_redundant_joint_estimation_is_refused():
    with pytest.raises(UnobservableError, match=r"'sim' \(simultaneous, constraints 'full'\)"):
        engine(scenario(("sim",), "full"))


def test_estimated_attitude_refuses_a_redundant_set_even_alternating():
    with pytest.raises(UnobservableError, match="every frame also estimates its own attitude"):
        engine(scenario(("alt",), "full", attitude="estimated"))


def test_fixed_parameters_report_their_values_and_tied_ones_follow():
    eng = engine(scenario(("sim",)))
    est = eng.run(streams(3)).estimates[0]
    names = eng.names
    assert np.all(est[..., names.index("a00")] == 0.0)
    assert np.all(est[..., names.index("b00")] == 0.0)
    assert np.array_equal(est[..., names.index("b10")], est[..., names.index("a01")])


@pytest.mark.parametrize("attitude, model", [("known", "exact"), ("estimated", "exact"),
                                             ("known", "linearised")])
def test_estimates_without_predictions_are_the_same_bit_for_bit(attitude, model):
    """run(predictions=False) (the benchmark's equal-work measurement) skips the
    covariance propagations only: every estimate and iteration count is identical."""
    sc = scenario(("alt", "sim", "batch", "kalman"), attitude=attitude)
    if model == "linearised":
        sc = parse_scenario(BASE.format(order=2, frames=4, attitude=attitude, noise=0.5)
                            + "\n[solver]\nmodel = \"linearised\"\n"
                            + "".join("\n" + METHODS[m].format(c="shuster-lopes")
                                      for m in ("alt", "sim", "batch", "kalman")),
                            "engine.toml")
    eng = get_kind(sc.kind).engine(sc)
    streams = [np.random.SeedSequence(sc.seed, spawn_key=(i,)) for i in range(6)]
    full = eng.run(streams)
    bare = eng.run(streams, predictions=False)
    np.testing.assert_array_equal(bare.estimates, full.estimates)
    np.testing.assert_array_equal(bare.iterations, full.iterations)
    assert np.all(full.covariance_sum[:, :, 0, 0] > 0)    # the harness's run predicts
    assert not np.any(bare.covariance_sum)


def test_an_empty_chunk_gives_empty_estimates():
    eng = engine(scenario(("alt",)))
    out = eng.run([])
    assert out.estimates.shape == (1, 0, eng.n_frames, len(eng.names))


def test_a_frame_attitude_block_that_is_not_positive_definite_is_refused_in_the_prediction():
    from alignest.errors import ConvergenceError

    eng = engine(scenario(("batch",), attitude="estimated", frames=3))
    plan = eng.plans[0]
    xy, _ = eng.simulate(streams(2))
    nk = eng.truth_information(xy)[:, 0].copy()
    rows = np.flatnonzero(plan.tf.any(axis=1))
    w, v = np.linalg.eigh(nk[1][np.ix_(rows, rows)])
    w[0] = -1e-12 * w[-1]  # experiment 1's attitude block numerically indefinite
    nk[1][np.ix_(rows, rows)] = (v * w) @ v.T
    ng, nf = plan.layout.n_free_global, plan.layout.n_free_frame
    with pytest.raises(ConvergenceError, match="not positive definite"):
        eng.propagate(plan, 0, nk, np.zeros((2, ng + nf, ng + nf)),
                      1e6 * np.tile(np.eye(ng), (2, 1, 1)))


def test_an_information_matrix_without_rank_is_refused_in_the_alternating_prediction():
    from alignest.errors import ConvergenceError

    eng = engine(scenario(("alt",)))
    plan = eng.plans[0]
    xy, _ = eng.simulate(streams(3))
    nk = eng.truth_information(xy)[:, 0].copy()
    nk[2] = 0.0  # experiment 2: no information
    ns = plan.layout.n_free_global
    with pytest.raises(ConvergenceError, match=r"method 'alt' frame 1: .*row 2 .*not positive"):
        eng.propagate(plan, 0, nk, np.zeros((3, ns, ns)), np.zeros((3, ns, ns)))
