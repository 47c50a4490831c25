"""Brown-Conrady distortion (OpenCV's five coefficients) and the focal-length stage."""

import numpy as np
import pytest

from alignest.testing import assert_jacobian, check_jacobian
from alignest.transforms.base import Chain
from alignest.transforms.brown_conrady import (
    BROWN_CONRADY_NAMES,
    BrownConradyDistortion,
    brown_conrady_polynomial,
)
from alignest.transforms.distortion import PolynomialDistortion
from alignest.transforms.focal_length import FocalLengthCorrection
from alignest.transforms.rotation import FocalPlaneRotation

#: a strong lens over a 30-degree field (several px at the corners of a 5000-px camera)
COEFFS = np.array([-0.21, 0.35, -1.4, 3e-3, -2e-3])


def points(rng, n, half=0.27):
    return rng.uniform(-half, half, size=(n, 2))


def opencv_formula(xy, k):
    """The formula as OpenCV documents it, written out independently."""
    k1, k2, k3, p1, p2 = k
    x, y = xy[:, 0], xy[:, 1]
    r2 = x**2 + y**2
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    return np.stack([x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x**2),
                     y * rad + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y], axis=1)


def test_names_and_identity():
    t = BrownConradyDistortion()
    assert t.param_names == BROWN_CONRADY_NAMES == ("k1", "k2", "k3", "p1", "p2")
    xy = points(np.random.default_rng(1), 7)
    np.testing.assert_array_equal(t(xy), xy)
    np.testing.assert_array_equal(FocalLengthCorrection()(xy), xy)


def test_values_are_opencv_formula():
    xy = points(np.random.default_rng(2), 50)
    np.testing.assert_allclose(BrownConradyDistortion()(xy, COEFFS), opencv_formula(xy, COEFFS),
                               rtol=1e-15, atol=1e-16)


def test_values_match_cv2_projectpoints():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(3)
    xy = points(rng, 40)
    obj = np.concatenate([xy, np.ones((40, 1))], axis=1)
    f, cx, cy = 4000.0, 512.25, 383.75
    k = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    k1, k2, k3, p1, p2 = COEFFS
    dist = np.array([k1, k2, p1, p2, k3])
    img, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, dist)
    ours = np.array([cx, cy]) + f * BrownConradyDistortion()(xy, COEFFS)
    np.testing.assert_allclose(img[:, 0, :], ours, atol=1e-8)


@pytest.mark.parametrize("half", [0.05, 0.3])
def test_jacobians_first_and_second(half):
    rng = np.random.default_rng(4)
    xy = points(rng, 30, half)
    for p in (COEFFS, np.zeros(5), rng.normal(0, 0.3, 5)):
        res = check_jacobian(BrownConradyDistortion(), xy, p, second=True)
        assert res.ok, res
    # per-row parameters broadcast too
    pp = rng.normal(0, 0.2, (30, 5))
    assert_jacobian(BrownConradyDistortion(), xy, pp, second=True)


def test_jacobian_at_the_centre():
    """r = 0: every derivative is a polynomial, exact there too."""
    xy = np.array([[0.0, 0.0], [1e-3, 0.0], [0.0, -2e-3]])
    assert_jacobian(BrownConradyDistortion(), xy, COEFFS, second=True)
    ev = BrownConradyDistortion().evaluate(xy[:1], COEFFS, second=True)
    np.testing.assert_array_equal(ev.dy_dx[0], np.eye(2))
    np.testing.assert_array_equal(ev.dy_dp[0], np.zeros((2, 5)))


def test_focal_length_jacobians():
    rng = np.random.default_rng(5)
    xy = points(rng, 20)
    for p in (np.zeros(3), np.array([0.01, -2e-3, 5e-4])):
        assert_jacobian(FocalLengthCorrection(), xy, p, second=True)
    y = FocalLengthCorrection()(xy, np.array([0.01, -2e-3, 5e-4]))
    np.testing.assert_allclose(y, 1.01 * xy + np.array([-2e-3, 5e-4]), rtol=1e-15)


def test_camera_chain_jacobians_and_patterns():
    """Rotation -> Brown-Conrady -> focal length, the calibration's chain."""
    chain = Chain([FocalPlaneRotation(), BrownConradyDistortion(), FocalLengthCorrection()])
    rng = np.random.default_rng(6)
    xy = points(rng, 25, 0.2)
    p = np.r_[1e-3, -2e-3, 4e-3, COEFFS, 2e-3, 1e-4, -3e-4]
    res = check_jacobian(chain, xy, p, second=True)
    assert res.ok, res
    ev = chain.evaluate(xy, p)
    assert not np.any(ev.dy_dp[..., ~chain.param_pattern])
    # per-frame blocks (the calibration's evaluation) give the same values
    xb = xy.reshape(5, 5, 2)
    pb = np.broadcast_to(p, (5, 1, p.size))
    eb = chain.evaluate(xb, pb)
    np.testing.assert_allclose(eb.y.reshape(25, 2), ev.y, rtol=1e-14)
    np.testing.assert_allclose(eb.dy_dp.reshape(25, 2, -1), ev.dy_dp, rtol=1e-12, atol=1e-15)


def test_polynomial_form_is_exact():
    """brown_conrady_polynomial(...) through PolynomialDistortion(7) is the same map."""
    rng = np.random.default_rng(7)
    xy = points(rng, 60, 0.3)
    scale, offset = 1.0123, (2e-4, -1e-4)
    coef = brown_conrady_polynomial(*COEFFS, scale=scale, offset=offset)
    poly = PolynomialDistortion(7)
    p = np.array([coef[n] for n in poly.param_names])
    want = scale * BrownConradyDistortion()(xy, COEFFS) + np.array(offset)
    np.testing.assert_allclose(poly(xy, p), want, rtol=1e-13, atol=1e-15)
    # degree 7 exactly: a coefficient of degree 7 is k3's, one of degree 8 does not exist
    assert coef["a70"] == pytest.approx(scale * COEFFS[2])
    assert coef["a10"] == pytest.approx(scale - 1.0)
    assert coef["a00"] == offset[0] and coef["b00"] == offset[1]
