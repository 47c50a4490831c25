"""Every transform and chain against central differences (check_jacobian), at random values."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from alignest.errors import BehindSensorError, InputError
from alignest.geometry.monomials import coefficient_names
from alignest.instruments.shuster_lopes import sensor_chain
from alignest.testing import assert_jacobian, check_jacobian
from alignest.transforms.base import Chain, Evaluation, Transform
from alignest.transforms.distortion import PolynomialDistortion
from alignest.transforms.projection import FocalPlaneProjection
from alignest.transforms.rotation import FocalPlaneRotation, VectorRotation

RTOL = 1e-6
points = arrays(np.float64, (4, 2), elements=st.floats(-0.3, 0.3))
angles = arrays(np.float64, (3,), elements=st.floats(-0.5, 0.5))


def coeffs(order, scale=0.05):
    n = len(coefficient_names(order))
    return arrays(np.float64, (n,), elements=st.floats(-scale, scale))


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(points, angles)
def test_focal_plane_rotation(xy, theta):
    assert_jacobian(FocalPlaneRotation(), xy, theta, second=True, rtol=RTOL)


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(points, angles, angles)
def test_focal_plane_rotation_about_reference(xy, theta, ref):
    from alignest.geometry.rotations import rotation_matrix

    tr = FocalPlaneRotation(rotation_matrix(0.3 * ref))
    assert_jacobian(tr, xy, theta, second=True, rtol=RTOL)


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (4, 3), elements=st.floats(-1, 1)), angles)
def test_vector_rotation(v, theta):
    assert_jacobian(VectorRotation(), v, theta, second=True, rtol=RTOL)


@settings(max_examples=25, deadline=None)
@given(arrays(np.float64, (4, 3), elements=st.floats(-1, 1)))
def test_projection(v):
    v = v.copy()
    v[:, 2] = np.abs(v[:, 2]) + 0.5
    assert_jacobian(FocalPlaneProjection(), v, second=True, rtol=RTOL)


@pytest.mark.parametrize("order", [0, 1, 2, 3, 5, pytest.param(9, marks=pytest.mark.slow)])
def test_polynomial_distortion_every_order(order):
    rng = np.random.default_rng(order)
    xy = rng.uniform(-0.3, 0.3, (6, 2))
    p = rng.normal(0, 0.05, len(coefficient_names(order)))
    assert_jacobian(PolynomialDistortion(order), xy, p, second=True, rtol=RTOL)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(st.integers(0, 9), arrays(np.float64, (5, 2), elements=st.floats(-0.3, 0.3)),
       st.integers(0, 2**32 - 1))
def test_polynomial_distortion_column_by_column(order, xy, seed):
    """Every coefficient's column against central differences on its own scale: the
    high-order monomials (0.3^9 ~ 2e-5) are small beside the block's largest entry, so
    a block-relative check alone would pass a wrong one."""
    from alignest.testing import numerical_jacobian

    tr = PolynomialDistortion(order)
    p = np.random.default_rng(seed).normal(0, 0.05, tr.n_params)
    ev = tr.evaluate(xy, p)
    num_dp = numerical_jacobian(lambda pp: tr.evaluate(xy, pp, jacobians=False).y,
                                np.broadcast_to(p, (len(xy), tr.n_params)).copy(),
                                step=1.0)   # y is linear in p: a unit step differences exactly
    num_dx = numerical_jacobian(lambda xx: tr.evaluate(xx, p, jacobians=False).y, xy)
    for name, ana, num in (("dy_dp", ev.dy_dp, num_dp), ("dy_dx", ev.dy_dx, num_dx)):
        # per column; below 1e-9 the check is absolute (1e-15, above the ~1e-17
        # rounding of differences of outputs of size ~0.1)
        scale = np.maximum(np.max(np.abs(num), axis=(0, 1)), 1e-9)
        err = np.max(np.abs(ana - num) / scale, axis=(0, 1))
        assert np.all(err <= RTOL), (name, order, err.max())
    # the parameter columns are the monomials x^i y^j of eq 10 (one per output)
    m = np.stack([xy[:, 0]**i * xy[:, 1]**j
                  for i, j in ((int(n[1]), int(n[2])) for n in coefficient_names(order)
                               if n[0] == "a")], -1)
    k = len(m[0])
    np.testing.assert_allclose(ev.dy_dp[:, 0, :k], m, rtol=1e-12, atol=0)
    np.testing.assert_allclose(ev.dy_dp[:, 1, k:], m, rtol=1e-12, atol=0)


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(points, angles, coeffs(3))
def test_both_compositions_eq29_eq30(xy, theta, lam):
    p = np.concatenate([theta, lam])
    for comp in ("misalign-then-distort", "distort-then-misalign"):
        assert_jacobian(sensor_chain(3, comp), xy, p, second=True, rtol=RTOL)


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(arrays(np.float64, (3, 3), elements=st.floats(-0.2, 0.2)), angles, coeffs(2), angles)
def test_long_chain_with_per_row_parameters(v, theta, lam, theta2):
    v = v.copy()
    v[:, 2] = 1.0
    chain = Chain([VectorRotation(), FocalPlaneProjection(), PolynomialDistortion(2),
                   FocalPlaneRotation()],
                  rename={"rotation2": {"theta1": "t1", "theta2": "t2", "theta3": "t3"}})
    p = np.concatenate([theta, lam, theta2])
    rows = p + np.arange(3)[:, None] * 1e-3  # a different parameter vector per row
    assert_jacobian(chain, v, rows, second=True, rtol=RTOL)


def test_shared_parameters_sum_their_derivatives():
    chain = Chain([FocalPlaneRotation(), FocalPlaneRotation()])
    assert chain.param_names == ("theta1", "theta2", "theta3")
    assert chain.qualified_names[:1] == ("rotation.theta1",)
    assert chain.qualified_names[3:4] == ("rotation2.theta1",)
    xy = np.array([[0.1, -0.2]])
    theta = np.array([0.01, 0.02, -0.03])
    ev = chain.evaluate(xy, theta, second=True)
    # two equal rotations about the same axis compose to one of twice the angle
    np.testing.assert_allclose(ev.y, FocalPlaneRotation()(xy, 2 * theta), atol=1e-12)
    assert_jacobian(chain, xy, theta, second=True)
    assert chain.public_name("rotation2.theta3") == "theta3"


def test_param_order_permutes_columns():
    a = Chain([PolynomialDistortion(1), FocalPlaneRotation()])
    b = Chain([PolynomialDistortion(1), FocalPlaneRotation()],
              param_order=("theta1", "theta2", "theta3") + coefficient_names(1))
    xy = np.array([[0.1, 0.2]])
    pa = np.arange(9) * 0.01
    pb = np.concatenate([pa[6:], pa[:6]])
    ea, eb = a.evaluate(xy, pa), b.evaluate(xy, pb)
    np.testing.assert_allclose(ea.y, eb.y)
    np.testing.assert_allclose(eb.dy_dp[..., :3], ea.dy_dp[..., 6:])
    with pytest.raises(InputError, match="permutation"):
        Chain([PolynomialDistortion(1)], param_order=("a00",))


def test_chain_errors():
    with pytest.raises(InputError, match="outputs 2 values but stage"):
        Chain([FocalPlaneRotation(), VectorRotation()])
    with pytest.raises(InputError, match="duplicate stage name"):
        Chain([("s", FocalPlaneRotation()), ("s", FocalPlaneRotation())])
    with pytest.raises(InputError, match="unknown parameter"):
        Chain([("s", FocalPlaneRotation())], rename={"s": {"theta9": "x"}})
    with pytest.raises(InputError, match="at least one stage"):
        Chain([])


def test_behind_sensor_inside_a_chain_raises_or_masks():
    chain = Chain([VectorRotation(), FocalPlaneProjection()])
    v = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    with pytest.raises(BehindSensorError, match=r"direction \(1,\)"):
        chain.evaluate(v, np.zeros(3))
    ev = chain.evaluate(v, np.zeros(3), on_invalid="mask")
    assert ev.valid.tolist() == [True, False]
    assert np.all(np.isfinite(ev.y[0])) and np.all(np.isnan(ev.y[1]))


def test_non_finite_inputs_and_parameters_raise():
    tr = PolynomialDistortion(2)
    with pytest.raises(InputError, match="x contains"):
        tr.evaluate([[np.nan, 0.0]], np.zeros(12))
    with pytest.raises(InputError, match="p contains"):
        tr.evaluate([[0.0, 0.0]], np.full(12, np.inf))
    with pytest.raises(InputError, match="last axis of length 12"):
        tr.evaluate([[0.0, 0.0]], np.zeros(5))


def test_order_above_9_and_negative_raise():
    with pytest.raises(InputError, match="exceeds the maximum 9"):
        PolynomialDistortion(10)
    with pytest.raises(InputError, match=">= 0, got -1"):
        PolynomialDistortion(-1)


def test_check_jacobian_detects_a_wrong_jacobian():
    class Wrong(Transform):
        n_in, n_out, param_names = 2, 2, ("k",)

        def _evaluate(self, x, p, jacobians, second, on_invalid):
            y = x * (1 + p[..., :1])
            dx = np.broadcast_to(np.eye(2) * (1 + p[..., :1, None]), y.shape + (2,))
            dp = (1.01 * x)[..., None]  # 1 % wrong
            return Evaluation(y, dx, dp)

    res = check_jacobian(Wrong(), np.array([[0.3, 0.4]]), np.array([0.1]))
    assert res.errors["dy_dx"] < 1e-9
    assert res.errors["dy_dp"] == pytest.approx(0.01, rel=1e-3)
    with pytest.raises(AssertionError, match="dy_dp"):
        assert_jacobian(Wrong(), np.array([[0.3, 0.4]]), np.array([0.1]))
