"""Attitude per frame: Wahba problem (SVD, q-method, QUEST) and the three-star construction."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError, InsufficientDataError, UnobservableError
from alignest.estimation.attitude import (
    WAHBA_METHODS,
    attitude_covariance,
    attitude_error,
    attitude_from_quaternion,
    quaternion_from_attitude,
    solve_wahba,
    three_star_attitude,
)
from alignest.geometry.rotations import rotation_matrix


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def _units(rng, shape):
    v = rng.normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


HALF_WIDTH = np.radians(10.0)


def _field(rng, shape, half_width_rad=HALF_WIDTH):
    """Unit vectors in a square field around +z (a 20 deg sensor)."""
    xy = np.tan(rng.uniform(-half_width_rad, half_width_rad, shape + (2,)))
    v = np.concatenate([xy, np.ones(shape + (1,))], axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _observe(rng, a, v, sigma=0.0):
    """W = A V perturbed perpendicular to A V by sigma (rad) per axis (QUEST model)."""
    w = np.einsum("...ij,...nj->...ni", a, v)
    if np.any(sigma):
        n = rng.normal(size=w.shape)
        n -= np.sum(n * w, axis=-1, keepdims=True) * w
        w = w + np.asarray(sigma)[..., None] * n
        w /= np.linalg.norm(w, axis=-1, keepdims=True)
    return w


# -- quaternions ----------------------------------------------------------------------------
def test_quaternion_convention_matches_rotation_matrix(rng):
    theta = rng.normal(0.0, 1.5, (50, 3))
    t = np.linalg.norm(theta, axis=-1, keepdims=True)
    q = np.concatenate([np.sin(t / 2) * theta / t, np.cos(t / 2)], axis=-1)
    a = rotation_matrix(theta)
    np.testing.assert_allclose(attitude_from_quaternion(q), a, atol=1e-14)
    q_back = quaternion_from_attitude(a)
    np.testing.assert_allclose(q_back, np.where(q[:, 3:] < 0, -q, q), atol=1e-13)


def test_quaternion_round_trip_near_180_degrees():
    for axis in np.eye(3):
        a = rotation_matrix(np.pi * axis)
        np.testing.assert_allclose(attitude_from_quaternion(quaternion_from_attitude(a)), a,
                                   atol=1e-14)


# -- exact recovery -------------------------------------------------------------------------
@pytest.mark.parametrize("method", WAHBA_METHODS)
@pytest.mark.parametrize("n", [2, 10])
def test_exact_recovery_without_noise(rng, method, n):
    a = rotation_matrix(rng.normal(0.0, 2.0, (5, 7, 3)))
    v = _units(rng, (5, 7, n))
    sol = solve_wahba(v, _observe(rng, a, v), method=method)
    assert sol.attitude.shape == (5, 7, 3, 3)
    assert sol.covariance.shape == (5, 7, 3, 3)
    np.testing.assert_allclose(sol.attitude, a, atol=1e-12)
    assert np.all(sol.loss < 1e-20)
    assert sol.method == method and sol.n_vectors == n


@pytest.mark.parametrize("method", WAHBA_METHODS)
def test_exact_recovery_at_180_degrees(method):
    v = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]])
    for axis in (np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], np.array([1.0, 1.0, 1.0]) / 3**0.5):
        a = rotation_matrix(np.pi * axis)
        sol = solve_wahba(v, v @ a.T, method=method)
        np.testing.assert_allclose(sol.attitude, a, atol=1e-12)


# -- q-method and QUEST equal SVD -----------------------------------------------------------
@pytest.mark.parametrize("method", ["q-method", "quest"])
def test_q_method_and_quest_equal_svd_with_noise(rng, method):
    a = rotation_matrix(rng.normal(0.0, 2.0, (400, 3)))
    a[:3] = rotation_matrix(np.pi * np.eye(3))  # QUEST's singular case
    v = _field(rng, (400, 12))
    sigma = rng.uniform(1e-4, 1e-3, (400, 12))
    w = _observe(rng, a, v, sigma)
    svd = solve_wahba(v, w, sigma=sigma)
    other = solve_wahba(v, w, sigma=sigma, method=method)
    np.testing.assert_allclose(other.attitude, svd.attitude, atol=1e-10)
    np.testing.assert_allclose(other.loss, svd.loss, rtol=1e-6)


def test_svd_attains_the_minimum_loss(rng):
    a = rotation_matrix(rng.normal(0.0, 2.0, 3))
    v = _units(rng, (6,))
    w = _observe(rng, a, v, 1e-2)
    sol = solve_wahba(v, w)
    for delta in rng.normal(0.0, 1e-3, (20, 3)):
        other = rotation_matrix(delta) @ sol.attitude
        assert 0.5 * np.sum((w - v @ other.T) ** 2) > sol.loss


# -- covariance -----------------------------------------------------------------------------
def test_covariance_consistency_nees(rng):
    """NEES mean of the attitude error is 3 within 3 standard errors (sqrt(6 / N))."""
    n_trials = 4000
    a = rotation_matrix(rng.normal(0.0, 2.0, (n_trials, 3)))
    v = _field(rng, (n_trials, 8))  # narrow field: the roll error is much larger
    sigma = rng.uniform(5e-5, 2e-4, (n_trials, 8))
    w = _observe(rng, a, v, sigma)
    sol = solve_wahba(v, w, sigma=sigma)
    xi = attitude_error(sol.attitude, a)
    nees = np.einsum("ki,kij,kj->k", xi, np.linalg.inv(sol.covariance), xi)
    assert abs(nees.mean() - 3.0) < 3.0 * np.sqrt(6.0 / n_trials)
    # in a narrow field the roll about the boresight (inertial +z, body A e_z) dominates P
    boresight = a[..., :, 2]
    roll_var = np.einsum("ki,kij,kj->k", boresight, sol.covariance, boresight)
    assert np.all(roll_var > 0.9 * np.trace(sol.covariance, axis1=-2, axis2=-1))
    # half chi-square of the residuals: 2 loss ~ chi2 with 2n - 3 dof
    assert abs(2 * sol.loss.mean() - 13.0) < 3.0 * np.sqrt(2 * 13.0 / n_trials)


def test_sample_covariance_matches_predicted_for_fixed_geometry(rng):
    n_trials = 3000
    a = rotation_matrix([0.3, -1.2, 2.0])
    v = _field(rng, (6,))
    sigma = np.array([1e-4, 2e-4, 1e-4, 3e-4, 1e-4, 1.5e-4])
    w = _observe(rng, np.broadcast_to(a, (n_trials, 3, 3)), np.broadcast_to(v, (n_trials, 6, 3)),
                 np.broadcast_to(sigma, (n_trials, 6)))
    sol = solve_wahba(v, w, sigma=sigma, method="quest")
    xi = attitude_error(sol.attitude, a)
    sample = np.cov(xi.T)
    predicted = sol.covariance.mean(axis=0)
    assert np.allclose(np.diag(sample), np.diag(predicted), rtol=0.1)
    np.testing.assert_allclose(attitude_covariance(w, sigma=sigma), sol.covariance)


# -- three stars ----------------------------------------------------------------------------
def test_three_star_equals_truth_without_noise(rng):
    a = rotation_matrix(rng.normal(0.0, 2.0, (20, 3)))
    v = _field(rng, (20, 3))  # three stars in a 20 deg field
    m = three_star_attitude(v, _observe(rng, a, v))
    np.testing.assert_allclose(m, a, atol=1e-11)
    # A_E B_E^-1 maps J2000 (reference) vectors to camera (observed) vectors: W = M V
    np.testing.assert_allclose(np.einsum("kij,knj->kni", m, v), _observe(rng, a, v), atol=1e-11)


def test_three_star_with_noise_is_a_rotation_close_to_truth(rng):
    a = rotation_matrix(rng.normal(0.0, 2.0, (200, 3)))
    v = _field(rng, (200, 3))
    w = _observe(rng, a, v, 1e-5)
    m = three_star_attitude(v, w)
    np.testing.assert_allclose(np.swapaxes(m, -1, -2) @ m, np.broadcast_to(np.eye(3), m.shape),
                               atol=1e-14)
    assert np.all(np.linalg.det(m) > 0)
    err = np.linalg.norm(attitude_error(m, a), axis=-1)
    assert np.median(err) < 1e-3  # a starting value; Wahba then refines it
    wahba = np.linalg.norm(attitude_error(solve_wahba(v, w).attitude, a), axis=-1)
    assert np.median(wahba) <= np.median(err)


# -- degenerate inputs ----------------------------------------------------------------------
def test_too_few_vectors_name_the_count():
    with pytest.raises(InsufficientDataError, match="got 1"):
        solve_wahba([[0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0]])
    v = np.eye(3)
    with pytest.raises(InsufficientDataError, match="got 1 of 3"):
        solve_wahba(v, v, weights=[1.0, 0.0, 0.0])


def test_collinear_vectors_raise_naming_frame_count_and_axis(rng):
    v = _units(rng, (4, 5))
    v[2] = np.array([0.0, 0.6, 0.8]) * np.array([1, -1, 1, 1, -1])[:, None]  # (anti)parallel
    with pytest.raises(UnobservableError, match=r"frame \(2,\): the 5 vector pairs are collinear") \
            as info:
        solve_wahba(v, v)
    axis = info.value.combinations[0]
    assert abs(abs(axis["xi2"]) - 0.6) < 1e-9 and abs(abs(axis["xi3"]) - 0.8) < 1e-9


def test_three_star_degenerate_inputs(rng):
    v = _field(rng, (3,))
    with pytest.raises(InsufficientDataError, match="exactly 3 stars, got 2"):
        three_star_attitude(v[:2], v[:2])
    with pytest.raises(InputError, match="got 4"):
        three_star_attitude(_field(rng, (4,)), _field(rng, (4,)))
    circle = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.6, 0.8, 0.0]])  # one great circle
    with pytest.raises(UnobservableError, match="linearly dependent"):
        three_star_attitude(circle, circle)
    mirrored = v * np.array([1.0, 1.0, -1.0])
    with pytest.raises(InputError, match="opposite handedness"):
        three_star_attitude(v, mirrored)


def test_bad_inputs_are_rejected():
    with pytest.raises(InputError, match="unit vectors"):
        solve_wahba([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0]], np.eye(3)[:2])
    with pytest.raises(InputError, match="method"):
        solve_wahba(np.eye(3), np.eye(3), method="foam")
    with pytest.raises(InputError, match="either weights or sigma"):
        solve_wahba(np.eye(3), np.eye(3), weights=1.0, sigma=1.0)
