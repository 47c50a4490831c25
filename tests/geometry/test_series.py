"""Distortion coefficients of a rotation: eq 17 (corrected), eq 19 and eq 20."""

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.geometry.collinearity import collinearity
from alignest.geometry.monomials import coefficient_names, exponents
from alignest.geometry.rotations import rotation_matrix, rotation_matrix_from_axis_angle
from alignest.geometry.series import (
    first_order_rotation_signatures,
    infinitesimal_rotation_coefficients,
    rotation_distortion_coefficients,
)
from alignest.testing import numerical_jacobian


def series_by_arithmetic(r, order):
    """Independent Taylor expansion of eq 15: numerator times the power series of 1/denominator.

    Returns coefficient arrays c1[i, j], c2[i, j] of x' and y' (not of F).
    """
    q = np.zeros((order + 1, order + 1))
    for d in range(order + 1):
        for j in range(d + 1):
            i = d - j
            if d == 0:
                q[0, 0] = 1.0 / r[2, 2]
                continue
            acc = 0.0
            if i > 0:
                acc += r[2, 0] * q[i - 1, j]
            if j > 0:
                acc += r[2, 1] * q[i, j - 1]
            q[i, j] = -acc / r[2, 2]
    out = []
    for row in (0, 1):
        num = np.zeros((2, 2))
        num[0, 0], num[1, 0], num[0, 1] = r[row, 2], r[row, 0], r[row, 1]
        c = np.zeros((order + 1, order + 1))
        for i in range(order + 1):
            for j in range(order + 1 - i):
                for a in range(2):
                    for b in range(2 - a):
                        if i - a >= 0 and j - b >= 0:
                            c[i, j] += num[a, b] * q[i - a, j - b]
        out.append(c)
    return out


def evaluate(coeffs, xy, order):
    x, y = xy[..., 0], xy[..., 1]
    f1 = sum(coeffs[f"a{i}{j}"] * x**i * y**j for i, j in exponents(order))
    f2 = sum(coeffs[f"b{i}{j}"] * x**i * y**j for i, j in exponents(order))
    return np.stack([x + f1, y + f2], axis=-1)


@pytest.mark.parametrize("seed", range(5))
def test_eq17_corrected_equals_independent_series_arithmetic(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    r = rotation_matrix_from_axis_angle(axis, rng.uniform(-0.3, 0.3))
    order = 7
    coeffs = rotation_distortion_coefficients(r, order)
    c1, c2 = series_by_arithmetic(r, order)
    for i, j in exponents(order):
        a_ref = c1[i, j] - (1.0 if (i, j) == (1, 0) else 0.0)
        b_ref = c2[i, j] - (1.0 if (i, j) == (0, 1) else 0.0)
        assert coeffs[f"a{i}{j}"] == pytest.approx(a_ref, abs=1e-14)
        assert coeffs[f"b{i}{j}"] == pytest.approx(b_ref, abs=1e-14)


def test_printed_eq17_constant_term_and_binomial_convention_are_wrong():
    """The corrections documented in docs/math.md are needed: a00 = R13/R33 and C(n, 0) = 1."""
    r = rotation_matrix([0.02, -0.03, 0.1])
    coeffs = rotation_distortion_coefficients(r, 2)
    assert coeffs["a00"] == pytest.approx(r[0, 2] / r[2, 2])
    assert coeffs["b00"] == pytest.approx(r[1, 2] / r[2, 2])
    # with eq 18 as printed (C(n, 0) = 0), a01 would vanish; it is the roll term
    assert coeffs["a01"] == pytest.approx(r[0, 1] / r[2, 2] - r[0, 2] * r[2, 1] / r[2, 2] ** 2)
    assert abs(coeffs["a01"]) > 0.05


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3],
                                  [0.3, 0.2, -1]])
def test_series_reproduces_eq15_geometrically_to_1e9_at_order_6(axis):
    half = np.tan(np.radians(10.0))
    g = np.linspace(-half, half, 41)
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    for angle in (np.radians(5.0), np.radians(-5.0), np.radians(2.0)):
        r = rotation_matrix_from_axis_angle(np.array(axis, float), angle)
        exact, _ = collinearity(r, xy)
        errs = []
        for n in range(1, 8):
            approx = evaluate(rotation_distortion_coefficients(r, n), xy, n)
            errs.append(np.abs(approx - exact).max())
        assert errs[5] < 1e-9, errs  # N = 6
        for e0, e1 in zip(errs[:-1], errs[1:], strict=True):
            if e0 > 1e-14:
                assert e1 < 0.3 * e0, errs  # geometric decay


def test_eq20_first_order_signatures():
    order = 3
    names = coefficient_names(order)
    sig = first_order_rotation_signatures(order)
    num = numerical_jacobian(
        lambda t: np.stack([rotation_distortion_coefficients(rotation_matrix(t), order)[n]
                            for n in names], axis=-1),
        np.zeros(3), step=1e-4)
    np.testing.assert_allclose(sig, num, atol=1e-8)
    expected = {"a00": (1, -1), "a01": (2, 1), "a20": (1, -1), "a11": (0, 1),
                "b00": (0, 1), "b10": (2, -1), "b11": (1, -1), "b02": (0, 1)}
    for k, n in enumerate(names):
        row = np.zeros(3)
        if n in expected:
            row[expected[n][0]] = expected[n][1]
        np.testing.assert_array_equal(sig[k], row)


def test_eq20_by_inserting_eq16_into_eq15_to_first_order():
    theta = np.array([2e-5, -1e-5, 3e-5])
    xy = np.array([[0.1, -0.12], [0.05, 0.17]])
    r = np.eye(3) + np.array([[0, theta[2], -theta[1]], [-theta[2], 0, theta[0]],
                              [theta[1], -theta[0], 0]])
    out, _ = collinearity(r, xy)
    x, y = xy[:, 0], xy[:, 1]
    t1, t2, t3 = theta
    eq20 = np.stack([x - t2 + t3 * y - t2 * x**2 + t1 * x * y,
                     y + t1 - t3 * x - t2 * x * y + t1 * y**2], axis=-1)
    np.testing.assert_allclose(out, eq20, atol=1e-8)  # O(theta^2)


def test_eq19_is_the_leading_order_of_eq17_with_eq16():
    """Eq 19 is eq 17 with R = I + [[theta]] (eq 16), leading power of the angles kept."""
    from alignest.geometry.rotations import infinitesimal_rotation

    rng = np.random.default_rng(7)
    theta = rng.normal(size=3) * 1e-3
    order = 4
    for scale in (1.0, 0.1):
        t = scale * theta
        approx = infinitesimal_rotation_coefficients(t, order)
        exact = rotation_distortion_coefficients(infinitesimal_rotation(t), order)
        for n in coefficient_names(order):
            lead, tn = abs(approx[n]), np.linalg.norm(t)
            if lead:  # relative error of the leading term is O(|theta|)
                assert abs(approx[n] - exact[n]) <= 10 * tn * lead, n
            else:  # a zero leading term (a10, b01): the exact value is second order
                assert abs(exact[n]) <= 10 * tn**2, n
    # and for i + j <= 2 it is eq 20: the first-order rotation signatures
    sig = first_order_rotation_signatures(2)
    t = np.array([1e-6, -2e-6, 3e-6])
    approx = infinitesimal_rotation_coefficients(t, 2)
    np.testing.assert_allclose([approx[n] for n in coefficient_names(2)], sig @ t, atol=1e-11)


def test_order_and_matrix_errors():
    with pytest.raises(InputError, match="order = 10 exceeds"):
        rotation_distortion_coefficients(np.eye(3), 10)
    with pytest.raises(InputError, match=">= 0"):
        rotation_distortion_coefficients(np.eye(3), -1)
    with pytest.raises(InputError, match="R33 = 0"):
        rotation_distortion_coefficients(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]), 2)
