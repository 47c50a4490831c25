"""Rotations in Shuster's convention, eqs 11, 12 and 16."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.geometry.rotations import (
    cross_matrix,
    infinitesimal_rotation,
    is_rotation_matrix,
    rotation_matrix,
    rotation_matrix_derivatives,
    rotation_matrix_from_axis_angle,
    rotation_vector_from_matrix,
    shuster_skew,
)
from alignest.testing import numerical_jacobian

vectors = st.lists(st.floats(-3, 3), min_size=3, max_size=3).map(np.array)


def test_shuster_skew_is_eq12_and_the_negative_of_the_cross_matrix():
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(
        shuster_skew(v), [[0, 3, -2], [-3, 0, 1], [2, -1, 0]])
    w = np.array([-0.4, 0.7, 0.2])
    np.testing.assert_allclose(shuster_skew(v) @ w, np.cross(w, v))
    np.testing.assert_allclose(cross_matrix(v) @ w, np.cross(v, w))
    np.testing.assert_array_equal(cross_matrix(v), -shuster_skew(v))


@settings(max_examples=40, deadline=None)
@given(vectors)
def test_eq11_axis_angle_equals_rotation_vector_form(theta):
    angle = np.linalg.norm(theta)
    r = rotation_matrix(theta)
    assert is_rotation_matrix(r)
    if angle > 1e-6:
        r2 = rotation_matrix_from_axis_angle(theta / angle, angle)
        np.testing.assert_allclose(r, r2, atol=1e-13)


def test_rotation_matrix_is_passive_about_its_axis():
    # a rotation of the frame by +90 deg about z: the old x-axis has components (0, -1, 0)
    r = rotation_matrix([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(r @ [1.0, 0, 0], [0, -1, 0], atol=1e-15)
    # eq 11 directly
    n = np.array([0.0, 0.0, 1.0])
    t = np.pi / 2
    eq11 = np.cos(t) * np.eye(3) + (1 - np.cos(t)) * np.outer(n, n) + np.sin(t) * shuster_skew(n)
    np.testing.assert_allclose(r, eq11, atol=1e-15)


def test_eq16_is_the_first_order_form():
    theta = np.array([1e-4, -2e-4, 3e-4])
    err = np.abs(rotation_matrix(theta) - infinitesimal_rotation(theta)).max()
    assert err < np.linalg.norm(theta) ** 2  # second order
    big = 10 * theta
    err_big = np.abs(rotation_matrix(big) - infinitesimal_rotation(big)).max()
    assert err_big / err == pytest.approx(100, rel=0.05)


@settings(max_examples=60, deadline=None)
@given(vectors)
def test_exact_first_and_second_derivatives(theta):
    r, dr, d2r = rotation_matrix_derivatives(theta, second=True)
    np.testing.assert_allclose(r, rotation_matrix(theta), atol=1e-15)
    num = np.moveaxis(numerical_jacobian(rotation_matrix, theta), -1, 0)
    np.testing.assert_allclose(dr, num, atol=1e-8)
    num2 = np.moveaxis(
        numerical_jacobian(lambda t: rotation_matrix_derivatives(t)[1], theta), -1, 1)
    np.testing.assert_allclose(d2r, num2, atol=1e-8)


def test_derivatives_at_zero_are_the_generators_and_series_branch_is_continuous():
    _, dr = rotation_matrix_derivatives(np.zeros(3))
    for i in range(3):
        np.testing.assert_array_equal(dr[i], shuster_skew(np.eye(3)[i]))
    # across the series / closed-form switch (|theta| = 0.5 rad)
    a = rotation_matrix_derivatives(np.array([0.0, 0.0, 0.5 - 1e-9]), second=True)
    b = rotation_matrix_derivatives(np.array([0.0, 0.0, 0.5 + 1e-9]), second=True)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(vectors)
def test_rotation_vector_round_trip(theta):
    r = rotation_matrix(theta)
    back = rotation_vector_from_matrix(r)
    np.testing.assert_allclose(rotation_matrix(back), r, atol=1e-10)
    assert np.linalg.norm(back) <= np.pi + 1e-12


def test_bad_inputs():
    with pytest.raises(InputError, match="theta"):
        rotation_matrix([np.nan, 0, 0])
    with pytest.raises(InputError, match="last axis of length 3"):
        rotation_matrix([0.1, 0.2])
    with pytest.raises(InputError, match="axis must be non-zero"):
        rotation_matrix_from_axis_angle([0, 0, 0], 1.0)
