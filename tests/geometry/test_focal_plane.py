"""Specific focal-plane coordinates, eqs 1-7."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import BehindSensorError, InputError
from alignest.geometry.focal_plane import focal_to_unit, unit_to_focal
from alignest.testing import numerical_jacobian


def test_eq6_and_eq7_are_inverse():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.5, 0.5, (20, 2))
    w, _ = focal_to_unit(xy)
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, rtol=1e-15)
    assert np.all(w[:, 2] > 0)
    back, _, valid = unit_to_focal(w)
    assert valid.all()
    np.testing.assert_allclose(back, xy, rtol=0, atol=1e-15)


def test_eq6_is_scale_free_and_matches_pinhole_eq3():
    f = 0.05  # focal length, metres
    w = np.array([0.1, -0.2, 0.97])
    xy, _, _ = unit_to_focal(3.7 * w)
    X, Y = f * w[0] / w[2], f * w[1] / w[2]  # eq 3
    np.testing.assert_allclose(xy, [X / f, Y / f])  # eq 5


@settings(max_examples=50, deadline=None)
@given(st.floats(-2, 2), st.floats(-2, 2))
def test_jacobians_match_central_differences(x, y):
    xy = np.array([x, y])
    w, jw = focal_to_unit(xy)
    num = numerical_jacobian(lambda v: focal_to_unit(v, jacobian=False)[0], xy)
    np.testing.assert_allclose(jw, num, atol=1e-9)
    _, jx, _ = unit_to_focal(w)
    num2 = numerical_jacobian(lambda v: unit_to_focal(v, jacobian=False)[0], w, step=1e-5)
    np.testing.assert_allclose(jx, num2, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("w3", [0.0, -0.3])
def test_directions_behind_the_focal_plane_raise(w3):
    w = np.array([[0.0, 0.1, 0.99], [0.2, 0.1, w3]])
    with pytest.raises(BehindSensorError, match=r"w\[1\].*W3 <= 0"):
        unit_to_focal(w)


def test_directions_behind_the_focal_plane_are_masked_not_wrong():
    w = np.array([[0.0, 0.1, 0.99], [0.2, 0.1, -0.5]])
    xy, jac, valid = unit_to_focal(w, on_invalid="mask")
    assert valid.tolist() == [True, False]
    assert np.all(np.isfinite(xy[0])) and np.all(np.isnan(xy[1]))
    assert np.all(np.isnan(jac[1]))


def test_non_finite_input_raises_naming_the_argument():
    with pytest.raises(InputError, match="w contains 1 non-finite"):
        unit_to_focal([0.1, np.nan, 1.0])
    with pytest.raises(InputError, match="xy"):
        focal_to_unit([np.inf, 0.0])
