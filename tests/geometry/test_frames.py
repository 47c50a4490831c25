"""Frames of reference (Shuster & Lopes 1994, eqs 31-46): one test per identity.

Exact identities are checked to rounding at finite angles; first-order ones by
the scaling of their error with the square of the angle.
"""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.geometry import frames as fr
from alignest.geometry.focal_plane import unit_to_focal
from alignest.geometry.rotations import rotation_matrix, shuster_skew
from alignest.transforms.rotation import FocalPlaneRotation

LEAD = (4, 5)  # leading axes: every function broadcasts


def _rotations(rng, shape=LEAD, scale=1.5):
    return rotation_matrix(rng.normal(0.0, scale, shape + (3,)))


def _units(rng, shape=LEAD):
    v = rng.normal(size=shape + (3,))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture
def rng():
    return np.random.default_rng(20260311)


def _second_order_ratio(err_fun, rng, eps=(1e-2, 1e-3)):
    """Error at two scales of the small angle; returns err(eps0)/err(eps1) and err/eps^2."""
    dirs = rng.normal(size=LEAD + (3,))
    errs = np.array([np.abs(err_fun(e * dirs)).max() for e in eps])
    return errs[0] / errs[1], errs / np.square(eps)


# -- eqs 31, 32, 34 -------------------------------------------------------------------------
def test_eq31_body_vector_is_passive_attitude(rng):
    a, v = _rotations(rng), _units(rng)
    np.testing.assert_allclose(fr.body_vector(a, v), np.einsum("...ij,...j->...i", a, v),
                               atol=1e-15)
    # passive: body axes rotated by +phi about z see the inertial x axis at -phi
    phi = 0.3
    w = fr.body_vector(rotation_matrix([0.0, 0.0, phi]), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(w, [np.cos(phi), -np.sin(phi), 0.0], atol=1e-15)


def test_eq32_eq34a_sensor_and_body_vectors_are_inverse(rng):
    s, u = _rotations(rng), _units(rng)
    w = fr.body_vector_from_sensor(s, u)  # eq 32
    np.testing.assert_allclose(w, np.einsum("...ij,...j->...i", s, u), atol=1e-15)
    np.testing.assert_allclose(fr.sensor_vector(s, w), u, atol=1e-14)  # eq 34a


def test_eq34b_sensor_vector_of_inertial_direction(rng):
    s, a, v = _rotations(rng), _rotations(rng), _units(rng)
    u = fr.sensor_vector(s, fr.body_vector(a, v))
    expected = np.einsum("...ji,...jk,...k->...i", s, a, v)  # S^T A V
    np.testing.assert_allclose(u, expected, atol=1e-14)


def test_eq34c_through_body_misalignment(rng):
    mb, so, a, v = _rotations(rng, scale=0.05), _rotations(rng), _rotations(rng), _units(rng)
    s = fr.alignment_from_body_misalignment(mb, so)
    expected = np.einsum("...ji,...kj,...kl,...l->...i", so, mb, a, v)  # S^oT M^BT A V
    np.testing.assert_allclose(fr.sensor_vector(s, fr.body_vector(a, v)), expected, atol=1e-14)


# -- eqs 33, 35, 36, 37, 38 -----------------------------------------------------------------
def test_eq33_body_referenced_misalignment(rng):
    mb, so = _rotations(rng, scale=0.05), _rotations(rng)
    s = fr.alignment_from_body_misalignment(mb, so)
    np.testing.assert_allclose(s, mb @ so, atol=1e-15)
    np.testing.assert_allclose(fr.body_misalignment(s, so), mb, atol=1e-14)


def test_eq35_instrument_referenced_misalignment(rng):
    mi, so = _rotations(rng, scale=0.05), _rotations(rng)
    s = fr.alignment_from_instrument_misalignment(mi, so)
    np.testing.assert_allclose(s, so @ mi, atol=1e-15)
    np.testing.assert_allclose(fr.instrument_misalignment(s, so), mi, atol=1e-14)


def test_eq36_body_from_instrument_misalignment(rng):
    mi, so = _rotations(rng, scale=0.05), _rotations(rng)
    mb = fr.body_from_instrument_misalignment(mi, so)
    # both definitions give the same alignment matrix S
    np.testing.assert_allclose(fr.alignment_from_body_misalignment(mb, so),
                               fr.alignment_from_instrument_misalignment(mi, so), atol=1e-14)
    np.testing.assert_allclose(fr.instrument_from_body_misalignment(mb, so), mi, atol=1e-14)


def test_eq37_misalignment_to_first_order(rng):
    def err(theta):
        return rotation_matrix(theta) - (np.eye(3) + shuster_skew(theta))

    ratio, scaled = _second_order_ratio(err, rng)
    assert 90.0 < ratio < 110.0
    assert scaled.max() < 10.0


def test_eq38_theta_body_is_exact_at_finite_angles(rng):
    theta_i, so = rng.normal(0.0, 0.5, LEAD + (3,)), _rotations(rng)
    theta_b = fr.body_from_instrument_theta(theta_i, so)
    np.testing.assert_allclose(rotation_matrix(theta_b),
                               fr.body_from_instrument_misalignment(rotation_matrix(theta_i), so),
                               atol=1e-14)
    np.testing.assert_allclose(fr.instrument_from_body_theta(theta_b, so), theta_i, atol=1e-14)


# -- eqs 39, 40 -----------------------------------------------------------------------------
def test_eq40_apriori_measurement(rng):
    a, so, v = _rotations(rng), _rotations(rng), _units(rng)
    u0 = fr.apriori_measurement(a, so, v)
    np.testing.assert_allclose(u0, fr.sensor_vector(so, fr.body_vector(a, v)), atol=1e-14)


def test_eq39ab_measurement_equals_true_sensor_vector(rng):
    mi, so, a, v = _rotations(rng, scale=0.05), _rotations(rng), _rotations(rng), _units(rng)
    s = fr.alignment_from_instrument_misalignment(mi, so)
    u = fr.measurement(mi, fr.apriori_measurement(a, so, v))  # eq 39b with eq 40 = eq 39a
    np.testing.assert_allclose(u, fr.sensor_vector(s, fr.body_vector(a, v)), atol=1e-14)


def test_eq39d_first_order_measurement(rng):
    u0 = _units(rng)

    def err(theta):
        return fr.measurement(rotation_matrix(theta), u0) - fr.measurement_first_order(u0, theta)

    ratio, scaled = _second_order_ratio(err, rng)
    assert 90.0 < ratio < 110.0
    assert scaled.max() < 10.0
    # eq 39c: -[[theta]] U^o equals [[U^o]] theta (eq 39d)
    theta = rng.normal(size=LEAD + (3,))
    np.testing.assert_allclose(-np.einsum("...ij,...j->...i", shuster_skew(theta), u0),
                               np.einsum("...ij,...j->...i", shuster_skew(u0), theta),
                               atol=1e-14)


# -- eqs 41-44 ------------------------------------------------------------------------------
def test_eq41_estimated_attitude(rng):
    xi, a = rng.normal(0.0, 0.3, LEAD + (3,)), _rotations(rng)
    a_star = fr.estimated_attitude(xi, a)
    np.testing.assert_allclose(a_star, rotation_matrix(xi) @ a, atol=1e-15)
    np.testing.assert_allclose(fr.attitude_from_estimate(xi, a_star), a, atol=1e-14)


def test_eq42_measurement_with_attitude_error_is_exact(rng):
    mi, so, a, v = _rotations(rng, scale=0.05), _rotations(rng), _rotations(rng), _units(rng)
    xi = rng.normal(0.0, 0.05, LEAD + (3,))
    a_star = fr.estimated_attitude(xi, a)
    u = fr.measurement_with_attitude_error(mi, so, xi, a_star, v)
    s = fr.alignment_from_instrument_misalignment(mi, so)
    np.testing.assert_allclose(u, fr.sensor_vector(s, fr.body_vector(a, v)), atol=1e-14)


def test_eq43_eq44_first_order_with_attitude_error(rng):
    so, a_star, v = _rotations(rng), _rotations(rng), _units(rng)
    u0 = fr.apriori_measurement(a_star, so, v)  # eq 44
    xi_dir = rng.normal(size=LEAD + (3,))

    def err(theta):
        xi = np.linalg.norm(theta, axis=-1, keepdims=True) * xi_dir
        exact = fr.measurement_with_attitude_error(rotation_matrix(theta), so, xi, a_star, v)
        return exact - fr.measurement_first_order(u0, theta, xi, so)

    ratio, scaled = _second_order_ratio(err, rng)
    assert 90.0 < ratio < 110.0
    assert scaled.max() < 50.0


# -- eqs 45, 46 -----------------------------------------------------------------------------
def test_eq45_instrument_attitude(rng):
    s, a, v = _rotations(rng), _rotations(rng), _units(rng)
    ai = fr.instrument_attitude(s, a)
    np.testing.assert_allclose(ai, np.swapaxes(s, -1, -2) @ a, atol=1e-15)
    np.testing.assert_allclose(fr.body_vector(ai, v), fr.sensor_vector(s, fr.body_vector(a, v)),
                               atol=1e-14)


def test_eq46_attitude_correction_is_transpose_of_instrument_misalignment(rng):
    mi, so, a = _rotations(rng, scale=0.05), _rotations(rng), _rotations(rng)
    s = fr.alignment_from_instrument_misalignment(mi, so)
    ai, ai0 = fr.instrument_attitude(s, a), fr.instrument_attitude(so, a)
    da = fr.instrument_attitude_correction(ai, ai0)
    np.testing.assert_allclose(fr.corrected_instrument_attitude(da, ai0), ai, atol=1e-14)
    np.testing.assert_allclose(da, np.swapaxes(mi, -1, -2), atol=1e-14)  # dA = M^IT = dC


def test_correction_theta_matches_the_focal_plane_rotation(rng):
    """dC = M^IT is the sensor chain's rotation with theta = -theta^I (eqs 39b, 47)."""
    theta_i = rng.normal(0.0, 0.02, 3)
    xy0 = rng.uniform(-0.15, 0.15, (50, 2))
    u0 = np.concatenate([xy0, np.ones((50, 1))], axis=-1)
    u0 /= np.linalg.norm(u0, axis=-1, keepdims=True)
    u = fr.measurement(rotation_matrix(theta_i), u0)
    xy_exact = unit_to_focal(u, jacobian=False)[0]
    xy_chain = FocalPlaneRotation()(xy0, fr.correction_theta(theta_i))
    np.testing.assert_allclose(xy_chain, xy_exact, atol=1e-15)
    # eq 47b's first-order form holds for the chain's theta, not theta^I
    t = fr.correction_theta(theta_i)
    x, y = xy0[:, 0], xy0[:, 1]
    first = np.stack([x - t[1] + t[2] * y - t[1] * x**2 + t[0] * x * y,
                      y + t[0] - t[2] * x - t[1] * x * y + t[0] * y**2], axis=-1)
    assert np.abs(xy_exact - first).max() < 20 * np.abs(theta_i).max() ** 2


# -- validation -----------------------------------------------------------------------------
def test_non_rotation_matrix_is_rejected_naming_argument_and_index(rng):
    a = _rotations(rng)
    a[2, 3] *= 1.01
    with pytest.raises(InputError, match=r"attitude .*matrix \(2, 3\)"):
        fr.body_vector(a, _units(rng))
    with pytest.raises(InputError, match="alignment_apriori"):
        fr.apriori_measurement(np.eye(3), -np.eye(3), [0.0, 0.0, 1.0])  # det -1


def test_shapes_are_checked():
    with pytest.raises(InputError, match="shape"):
        fr.body_vector(np.eye(2), [1.0, 0.0])
    with pytest.raises(InputError, match="v must have last axis"):
        fr.body_vector(np.eye(3), [1.0, 0.0])
    with pytest.raises(InputError, match="xi needs alignment_apriori"):
        fr.measurement_first_order([0.0, 0.0, 1.0], np.zeros(3), xi=np.zeros(3))
