"""Collinearity equations, eqs 13-15."""

import numpy as np
import pytest

from alignest.errors import BehindSensorError
from alignest.geometry.collinearity import collinearity
from alignest.geometry.focal_plane import focal_to_unit, unit_to_focal
from alignest.geometry.rotations import rotation_matrix
from alignest.testing import numerical_jacobian


def test_eq15_equals_rotating_the_unit_vector_and_reprojecting():
    rng = np.random.default_rng(3)
    r = rotation_matrix([0.05, -0.02, 0.3])
    xy = rng.uniform(-0.2, 0.2, (10, 2))
    out, valid = collinearity(r, xy)
    w, _ = focal_to_unit(xy)
    ref, _, _ = unit_to_focal(w @ r.T)
    np.testing.assert_allclose(out, ref, atol=1e-15)
    assert valid.all()


def test_eq15_holds_for_any_linear_map_and_jacobian():
    m = np.array([[1.1, 0.1, 0.02], [-0.05, 0.9, 0.01], [0.03, -0.02, 1.05]])
    xy = np.array([[0.1, -0.15], [0.0, 0.0]])
    out, jac, _ = collinearity(m, xy, jacobian=True)
    x, y = xy[0]
    d = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    assert out[0, 0] == pytest.approx((m[0, 0] * x + m[0, 1] * y + m[0, 2]) / d)
    assert out[0, 1] == pytest.approx((m[1, 0] * x + m[1, 1] * y + m[1, 2]) / d)
    num = numerical_jacobian(lambda v: collinearity(m, v)[0], xy)
    np.testing.assert_allclose(jac, num, atol=1e-10)


def test_point_mapped_behind_focal_plane():
    r = rotation_matrix([0.0, np.pi / 2 + 0.3, 0.0])
    with pytest.raises(BehindSensorError, match="maps behind the focal plane"):
        collinearity(r, [[0.0, 0.0]])
    out, valid = collinearity(r, [[0.0, 0.0]], on_invalid="mask")
    assert not valid[0] and np.all(np.isnan(out))
