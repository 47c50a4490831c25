"""Polynomial distortion, eq 10, and the measurement model, eqs 47-60."""

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.geometry.monomials import coefficient_names, exponents, parse_coefficient_name
from alignest.instruments.shuster_lopes import measurement_model, sensor_chain, sensor_layout
from alignest.transforms.distortion import PolynomialDistortion


def test_coefficient_names_and_order():
    assert coefficient_names(2) == ("a00", "a10", "a01", "a20", "a11", "a02",
                                    "b00", "b10", "b01", "b20", "b11", "b02")
    assert exponents(3)[6:] == ((3, 0), (2, 1), (1, 2), (0, 3))
    assert len(coefficient_names(6)) == 2 * 28  # "28 terms in each component"
    assert parse_coefficient_name("a21") == ("a", 2, 1)
    assert parse_coefficient_name("theta1") is None


def test_eq10_evaluates_the_polynomial():
    tr = PolynomialDistortion(2)
    p = dict(zip(coefficient_names(2), np.arange(1, 13) * 1e-3, strict=True))
    x, y = 0.1, -0.2
    out = tr([[x, y]], np.array(list(p.values())))[0]
    f1 = sum(p[f"a{i}{j}"] * x**i * y**j for i, j in exponents(2))
    f2 = sum(p[f"b{i}{j}"] * x**i * y**j for i, j in exponents(2))
    np.testing.assert_allclose(out, [x + f1, y + f2], rtol=1e-15)


def test_eq58_with_the_missing_factor_i():
    """eq 58a as printed lacks the factor i; the derivative needs it."""
    tr = PolynomialDistortion(3)
    names = coefficient_names(3)
    p = np.zeros(len(names))
    p[names.index("a30")] = 0.5  # F1 = 0.5 x^3
    ev = tr.evaluate([[0.2, 0.1]], p)
    assert ev.dy_dx[0, 0, 0] == pytest.approx(1 + 3 * 0.5 * 0.2**2)  # 1 + i a_ij x^(i-1)
    assert ev.dy_dx[0, 0, 0] != pytest.approx(1 + 0.5 * 0.2**2)  # as printed


def test_measurement_model_at_the_a_priori_point_is_eqs_58_to_60():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.17, 0.17, (8, 2))
    lay = sensor_layout(2, "shuster-lopes")
    z, h, names = measurement_model(xy, np.zeros(3), {}, order=2, layout=lay)
    np.testing.assert_allclose(z, xy)  # eq 54: z^o = x
    x, y = xy[:, 0], xy[:, 1]
    col = {n: h[:, :, k] for k, n in enumerate(names)}
    # eq 59: H_theta = dz/dx_m dx_m/dtheta with dz/dx_m = I at Lambda = 0
    np.testing.assert_allclose(col["theta1"], np.c_[x * y, 1 + y**2], atol=1e-15)
    np.testing.assert_allclose(col["theta2"], np.c_[-1 - x**2, -x * y], atol=1e-15)
    np.testing.assert_allclose(col["theta3"], np.c_[y, -x], atol=1e-15)
    # eq 60a/b and 60c (the tie b10 = a01)
    np.testing.assert_allclose(col["a20"], np.c_[x**2, 0 * x])
    np.testing.assert_allclose(col["b11"], np.c_[0 * x, x * y])
    np.testing.assert_allclose(col["a01"], np.c_[y, x])
    assert "a00" not in names and "b00" not in names and "b10" not in names


def test_measurement_model_at_nonzero_parameters_uses_eq58():
    """Away from the a priori point, H_theta = (dz/dx_m) (dx_m/dtheta) (eq 56)."""
    xy = np.array([[0.1, -0.05]])
    theta = np.array([0.01, -0.02, 0.015])
    lam = {"a10": 0.01, "a20": -0.02, "b11": 0.03, "b01": -0.01}
    z, h, names = measurement_model(xy, theta, lam, order=2)
    chain = sensor_chain(2)
    rot = chain.stage("rotation").transform.evaluate(xy, theta)
    lam_vec = np.array([lam.get(n, 0.0) for n in coefficient_names(2)])
    dist = chain.stage("distortion").transform.evaluate(rot.y, lam_vec)
    np.testing.assert_allclose(h[..., :3], dist.dy_dx @ rot.dy_dp, rtol=1e-14)
    np.testing.assert_allclose(h[..., 3:], dist.dy_dp, rtol=1e-14)
    np.testing.assert_allclose(z, dist.y)


def test_eq29_and_eq30_differ_at_second_order():
    xy = np.array([[0.15, 0.1]])
    theta = np.array([0.02, 0.0, 0.03])
    lam = np.zeros(12)
    lam[coefficient_names(2).index("a20")] = 0.05
    p = np.concatenate([theta, lam])
    a = sensor_chain(2, "misalign-then-distort")(xy, p)
    b = sensor_chain(2, "distort-then-misalign")(xy, p)
    assert 1e-6 < np.abs(a - b).max() < 1e-2
    with pytest.raises(InputError, match="composition"):
        sensor_chain(2, "sideways")
