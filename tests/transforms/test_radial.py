"""RadialDistortion U7 (Eichstädt eqs 87-97, section 3.8)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.testing import assert_jacobian, check_jacobian
from alignest.transforms.base import Evaluation, Transform
from alignest.transforms.radial import RadialDistortion


class Rescaled(Transform):
    """``t`` with parameters ``p = scale * q``, so that every column of dy/dq is O(1).

    check_jacobian measures each block against its largest entry; K2's column
    (~r^5 ~ 1e15 px per unit) would otherwise hide errors in the other columns.
    """

    def __init__(self, t, scale):
        self.t = t
        self.scale = np.asarray(scale, dtype=float)
        self.n_in, self.n_out = t.n_in, t.n_out
        self.param_names = t.param_names
        self.supports_second = t.supports_second

    def _evaluate(self, x, q, jacobians, second, on_invalid):
        sc = self.scale
        ev = self.t._evaluate(x, q * sc, jacobians, second, on_invalid)
        if not jacobians:
            return ev
        return Evaluation(
            y=ev.y, dy_dx=ev.dy_dx, dy_dp=ev.dy_dp * sc,
            d2y_dx2=ev.d2y_dx2,
            d2y_dxdp=None if ev.d2y_dxdp is None else ev.d2y_dxdp * sc,
            d2y_dp2=None if ev.d2y_dp2 is None else ev.d2y_dp2 * sc[:, None] * sc,
            valid=ev.valid)


def ccd_points(rng, n):
    """Positions on JunoCam's CCD, px (full width, red region before TDI and beyond)."""
    return rng.uniform([0.0, 250.0], [1648.0, 700.0], size=(n, 2))


def explicit_u7(xy, c, coeffs, powers):
    """eq 87 written out."""
    d = xy - c
    r = np.hypot(d[:, 0], d[:, 1])
    f = 1.0 + sum(k * r**i for k, i in zip(coeffs, powers, strict=True))
    return d * f[:, None] + c


def test_names_brown_and_taylor():
    assert RadialDistortion.brown().param_names == ("p6", "p7", "K1", "K2")
    assert RadialDistortion.brown(k2=False).param_names == ("p6", "p7", "K1")
    assert RadialDistortion((2, 4, 6)).param_names == ("p6", "p7", "K1", "K2", "K3")
    assert RadialDistortion.taylor((1, 2, 3)).param_names == ("p6", "p7", "p8_1", "p8_2",
                                                              "p8_3")


@pytest.mark.parametrize("powers,form", [((1, 2), "brown"), ((0, 2), "taylor"),
                                          ((4, 2), "taylor"), ((2, 2), "brown"),
                                          ((2.0,), "brown"), ((2,), "other")])
def test_rejects_bad_powers(powers, form):
    with pytest.raises(InputError):
        RadialDistortion(powers, form=form)


@pytest.mark.parametrize("powers,coeffs", [((2, 4), (-7.16e-8, 5.0e-14)),
                                           ((1, 2, 3), (1e-5, -4e-8, 2e-11))])
def test_values_eq87(powers, coeffs):
    rng = np.random.default_rng(0)
    xy = ccd_points(rng, 10)
    c = np.array([814.3, 487.7])
    t = RadialDistortion(powers, form="brown" if powers == (2, 4) else "taylor")
    y = t(xy, np.r_[c, coeffs])
    np.testing.assert_allclose(y, explicit_u7(xy, c, coeffs, powers), rtol=1e-14)


def test_first_derivatives_match_printed_eqs_90_to_94_and_96_97():
    powers, k = np.array([1.0, 2.0, 3.0, 4.0]), np.array([1e-5, -4e-8, 2e-11, 4e-14])
    x, y, p6, p7 = 1200.0, 330.0, 814.0, 480.0
    ev = RadialDistortion.taylor((1, 2, 3, 4)).evaluate([x, y], np.r_[p6, p7, k], second=True)
    dx, dy = x - p6, y - p7
    r = np.hypot(dx, dy)
    ssum = 1.0 + np.sum(k * r**powers)
    dsum = np.sum(powers * k * r ** (powers - 2))
    np.testing.assert_allclose(ev.dy_dp[:, 0], [-ssum - dx**2 * dsum + 1, -dx * dy * dsum])  # 91
    np.testing.assert_allclose(ev.dy_dp[:, 1], [-dx * dy * dsum, -ssum - dy**2 * dsum + 1])  # 92
    np.testing.assert_allclose(ev.dy_dx[:, 0], [ssum + dx**2 * dsum, dx * dy * dsum])  # 93
    np.testing.assert_allclose(ev.dy_dx[:, 1], [dx * dy * dsum, ssum + dy**2 * dsum])  # 94
    np.testing.assert_allclose(ev.dy_dp[:, 2:], np.outer([dx, dy], r**powers))  # 90
    i = powers
    eq96 = np.array([-r**i - dx**2 * i * r ** (i - 2), -dx * dy * i * r ** (i - 2)])
    eq97 = np.array([-dx * dy * i * r ** (i - 2), -r**i - dy**2 * i * r ** (i - 2)])
    np.testing.assert_allclose(ev.d2y_dp2[:, 2:, 0], eq96)
    np.testing.assert_allclose(ev.d2y_dp2[:, 2:, 1], eq97)
    np.testing.assert_allclose(ev.d2y_dp2[:, 0, 2:], eq96)


BROWN_STEPS = [0.05, 0.05, 1e-10, 1e-16]


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(p6=st.floats(800.0, 830.0), p7=st.floats(470.0, 610.0),
       k1=st.floats(-7.5e-8, -2.5e-8), k2=st.floats(0.0, 6e-14),
       seed=st.integers(0, 2**32 - 1))
def test_brown_jacobians_realistic(p6, p7, k1, k2, seed):
    xy = ccd_points(np.random.default_rng(seed), 8)
    p = [p6, p7, k1, k2]
    t = RadialDistortion.brown()
    assert_jacobian(t, xy, p, second=True, step_p=BROWN_STEPS, rtol=1e-6)
    scale = np.array([1.0, 1.0, 1e-8, 1e-14])
    assert_jacobian(Rescaled(t, scale), xy, p / scale, second=True, rtol=1e-6,
                    step_p=np.array(BROWN_STEPS) / scale)


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(c=st.tuples(st.floats(800.0, 830.0), st.floats(470.0, 610.0)),
       k=st.tuples(st.floats(-1e-5, 1e-5), st.floats(-7e-8, -2e-8), st.floats(-3e-11, 3e-11),
                   st.floats(0.0, 6e-14), st.floats(-1e-17, 1e-17)),
       seed=st.integers(0, 2**32 - 1))
def test_taylor_jacobians_realistic(c, k, seed):
    xy = ccd_points(np.random.default_rng(seed), 8)
    t = RadialDistortion.taylor((1, 2, 3, 4, 5))
    scale = np.array([1.0, 1.0, 1e-5, 1e-8, 1e-11, 1e-14, 1e-17])
    q = np.r_[c, k] / scale
    assert_jacobian(Rescaled(t, scale), xy, q, second=True, rtol=1e-6,
                    step_p=[0.05, 0.05, 1e-2, 1e-2, 1e-2, 1e-2, 1e-2])
    assert_jacobian(t, xy, np.r_[c, k], second=True, rtol=1e-6, step_p=scale * 1e-2)


def test_brown_at_optical_centre_is_smooth_and_nan_free():
    t = RadialDistortion.brown()
    p = np.array([814.3, 487.7, -7.16e-8, 5.0e-14])
    xy = np.array([[814.3, 487.7], [814.3 + 1e-9, 487.7], [814.3, 487.7 - 1.0]])
    ev = t.evaluate(xy, p, second=True)
    for block in (ev.y, ev.dy_dx, ev.dy_dp, ev.d2y_dx2, ev.d2y_dxdp, ev.d2y_dp2):
        assert np.all(np.isfinite(block))
    np.testing.assert_array_equal(ev.y[0], p[:2])
    np.testing.assert_array_equal(ev.dy_dx[0], np.eye(2))
    np.testing.assert_array_equal(ev.dy_dp[0], np.zeros((2, 4)))
    # U7 is a polynomial for even powers: all derivatives exact at r = 0
    np.testing.assert_array_equal(ev.d2y_dx2[0], np.zeros((2, 2, 2)))
    # dy_dp is exactly zero there, so the error is measured against a 1 px/unit floor
    assert_jacobian(t, xy[:1], p, second=True, step_x=1e-2, step_p=[1e-2, 1e-2, 1e-10, 1e-16],
                    floor=1.0)


def test_taylor_odd_terms_at_optical_centre_follow_the_paper():
    """i = 1: the derivatives of d*r are set to zero at r = 0 (section 3.7.2)."""
    t = RadialDistortion.taylor((1, 2, 3))
    k = np.array([3e-5, -4e-8, 2e-11])
    p = np.r_[814.0, 480.0, k]
    ev = t.evaluate([814.0, 480.0], p, second=True)
    for block in (ev.y, ev.dy_dx, ev.dy_dp, ev.d2y_dx2, ev.d2y_dxdp, ev.d2y_dp2):
        assert np.all(np.isfinite(block))
    np.testing.assert_array_equal(ev.dy_dx, np.eye(2))  # f(0) = 1, the d r term contributes 0
    np.testing.assert_array_equal(ev.dy_dp, np.zeros((2, 5)))
    # the i = 1 second derivatives do not exist at r = 0 and are set to zero; i = 2, 3 give 0
    # there too except the constant 2 k2 (d_ab d_c + ...) part, which vanishes since d = 0.
    np.testing.assert_array_equal(ev.d2y_dx2, np.zeros((2, 2, 2)))
    # first derivatives are the exact limits: finite differences with a small step agree
    # (a central difference of d*r over +-h is k1 h / 3, i.e. ~1e-9 here)
    res = check_jacobian(t, [[814.0, 480.0]], p, step_x=1e-4, step_p=1e-4, floor=1.0)
    assert res.errors["dy_dx"] <= 1e-6 and res.errors["dy_dp"] <= 1e-6
    # and the d r term's value is continuous: tiny r gives the centre
    near = t([[814.0 + 1e-12, 480.0]], p)
    np.testing.assert_allclose(near, [[814.0 + 1e-12, 480.0]], rtol=0, atol=1e-15)


def test_broadcasting_over_experiments():
    rng = np.random.default_rng(5)
    xy = ccd_points(rng, 6)
    p = np.column_stack([rng.uniform(800, 830, 3), rng.uniform(470, 610, 3),
                         rng.uniform(-7e-8, -3e-8, 3), rng.uniform(0, 5e-14, 3)])[:, None, :]
    ev = RadialDistortion.brown().evaluate(xy, p, second=True)
    assert ev.y.shape == (3, 6, 2) and ev.d2y_dp2.shape == (3, 6, 2, 4, 4)
    for e in range(3):
        np.testing.assert_allclose(ev.y[e], RadialDistortion.brown()(xy, p[e, 0]), rtol=1e-15)
