"""Pinhole U6 (Eichstädt eqs 78-86)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import BehindSensorError, InputError
from alignest.testing import assert_jacobian, check_jacobian
from alignest.transforms.pinhole import Pinhole

P_REALISTIC = [1492.5, 814.3, 487.7]


def camera_vectors(rng, n):
    """Directions in JunoCam's field of view (camera looks along -z)."""
    v = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.45, 0.45, n),
                         -np.ones(n)])
    return v * rng.uniform(0.5, 2.0, (n, 1))  # any length


def test_values_eq78():
    x = np.array([[0.2, -0.1, -1.0], [0.0, 0.0, -3.0], [-0.5, 0.4, -0.5]])
    p5, p6, p7 = P_REALISTIC
    y = Pinhole()(x, P_REALISTIC)
    expected = np.column_stack([-p5 / x[:, 2] * x[:, 0] + p6, -p5 / x[:, 2] * x[:, 1] + p7])
    np.testing.assert_allclose(y, expected, rtol=1e-15)
    assert Pinhole.param_names == ("p5", "p6", "p7")


def test_first_derivatives_eqs80_85():
    x, y, z = 0.2, -0.1, -0.8
    p5 = P_REALISTIC[0]
    ev = Pinhole().evaluate([x, y, z], P_REALISTIC)
    np.testing.assert_allclose(ev.dy_dp, [[-x / z, 1, 0], [-y / z, 0, 1]], rtol=1e-15)
    np.testing.assert_allclose(
        ev.dy_dx, [[-p5 / z, 0, p5 * x / z**2], [0, -p5 / z, p5 * y / z**2]], rtol=1e-15
    )


class _PrintedEq86(Pinhole):
    """U6 whose p5 column is eq 86 as printed: (x/z, y/z)."""

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        ev = super()._evaluate(x, p, jacobians, second, on_invalid)
        if not jacobians:
            return ev
        dp = ev.dy_dp.copy()
        dp[..., :, 0] = x[..., :2] / x[..., 2:3]
        return replace(ev, dy_dp=dp)


def test_printed_eq86_p5_column_is_wrong():
    x = camera_vectors(np.random.default_rng(1), 6)
    good = check_jacobian(Pinhole(), x, P_REALISTIC)
    bad = check_jacobian(_PrintedEq86(), x, P_REALISTIC)
    assert good.errors["dy_dp"] <= 1e-9
    assert bad.errors["dy_dp"] > 0.1
    ev = Pinhole().evaluate(x, P_REALISTIC)
    np.testing.assert_allclose(ev.dy_dp[..., 0], -x[:, :2] / x[:, 2:3], rtol=1e-15)  # eq 80


@settings(max_examples=40, deadline=None)
@given(p5=st.floats(1480.0, 1500.0), p6=st.floats(800.0, 830.0), p7=st.floats(470.0, 610.0),
       seed=st.integers(0, 2**32 - 1))
def test_jacobians_realistic(p5, p6, p7, seed):
    x = camera_vectors(np.random.default_rng(seed), 8)
    assert_jacobian(Pinhole(), x, [p5, p6, p7], second=True, rtol=1e-6)


def test_jacobians_deterministic_with_broadcast_parameters():
    rng = np.random.default_rng(7)
    x = camera_vectors(rng, 5)
    p = np.array([[1480.0, 810.0, 480.0], [1500.0, 820.0, 600.0]])[:, None, :]
    res = assert_jacobian(Pinhole(), x, p, second=True, rtol=1e-6)
    assert res.worst < 1e-8
    assert Pinhole().evaluate(x, p, second=True).d2y_dx2.shape == (2, 5, 2, 3, 3)


@pytest.mark.parametrize("z", [0.0, 1e-12, 0.5])
def test_z_not_negative_raises_naming_the_point(z):
    x = np.array([[0.1, 0.1, -1.0], [0.2, 0.3, z], [0.0, 0.0, -1.0]])
    with pytest.raises(BehindSensorError, match=r"point \(1,\)"):
        Pinhole().evaluate(x, P_REALISTIC)
    assert issubclass(BehindSensorError, InputError)


def test_mask_mode_gives_nan_rows_and_valid_flags():
    x = np.array([[0.1, 0.1, -1.0], [0.2, 0.3, 0.0], [0.0, 0.0, 2.0]])
    ev = Pinhole().evaluate(x, P_REALISTIC, second=True, on_invalid="mask")
    np.testing.assert_array_equal(ev.valid, [True, False, False])
    assert np.all(np.isfinite(ev.y[0])) and np.all(np.isnan(ev.y[1:]))
    assert np.all(np.isfinite(ev.dy_dp[0])) and np.all(np.isnan(ev.dy_dx[1:]))
    np.testing.assert_allclose(ev.y[0], Pinhole()(x[:1], P_REALISTIC)[0])
