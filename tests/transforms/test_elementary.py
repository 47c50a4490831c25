"""ElementaryRotation (B2, B3, B4; Eichstädt eqs 53-71) and SubframeRotation (B5, eqs 72-77)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.testing import assert_jacobian, check_jacobian
from alignest.transforms.elementary import (
    ElementaryRotation,
    SubframeRotation,
    elementary_matrix,
)

ANGLES = st.floats(-np.pi, np.pi, allow_nan=False)


def printed(axis, a):
    """The matrices exactly as printed: B2 (eq 53), B3 (eq 60), B4 (eq 66)."""
    c, s = np.cos(a), np.sin(a)
    return {
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
        "y": np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]),
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
    }[axis]


def printed_first(axis, a):
    """eqs 55, 62, 68."""
    c, s = np.cos(a), np.sin(a)
    return {
        "z": np.array([[-s, -c, 0], [c, -s, 0], [0, 0, 0]]),
        "y": np.array([[-s, 0, -c], [0, 0, 0], [c, 0, -s]]),
        "x": np.array([[0, 0, 0], [0, -s, -c], [0, c, -s]]),
    }[axis]


def printed_second(axis, a):
    """eqs 59, 65, 71."""
    c, s = np.cos(a), np.sin(a)
    return {
        "z": np.array([[-c, s, 0], [-s, -c, 0], [0, 0, 0]]),
        "y": np.array([[-c, 0, s], [0, 0, 0], [-s, 0, -c]]),
        "x": np.array([[0, 0, 0], [0, -c, s], [0, -s, -c]]),
    }[axis]


def printed_eq77(s, p4):
    """The second derivative of B5 as printed in eq 77 (wrong)."""
    c, sn = np.cos(s * p4), np.sin(s * p4)
    return np.array([[0, 0, 0], [0, -sn - s * c, -c + s * sn], [0, c - s * sn, -sn - s * c]])


@pytest.mark.parametrize("axis", ["z", "y", "x"])
@pytest.mark.parametrize("a", [0.0, 0.3, -1.2, 2.9])
def test_matrices_and_derivatives_are_the_printed_layouts(axis, a):
    np.testing.assert_allclose(elementary_matrix(axis, a), printed(axis, a), atol=1e-15)
    np.testing.assert_allclose(elementary_matrix(axis, a, 1), printed_first(axis, a), atol=1e-15)
    np.testing.assert_allclose(elementary_matrix(axis, a, 2), printed_second(axis, a),
                               atol=1e-15)
    b = elementary_matrix(axis, a)
    np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(b) == pytest.approx(1.0)


def test_b3_is_the_transpose_of_the_usual_active_y_rotation():
    a = 0.4
    c, s = np.cos(a), np.sin(a)
    usual_active_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_allclose(elementary_matrix("y", a), usual_active_y.T, atol=1e-15)
    np.testing.assert_allclose(elementary_matrix("y", a), printed("y", -a).T, atol=1e-15)
    # B2 and B4 are the usual active rotations: z -> rotates x towards y
    np.testing.assert_allclose(elementary_matrix("z", np.pi / 2) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)
    np.testing.assert_allclose(elementary_matrix("x", np.pi / 2) @ [0, 1, 0], [0, 0, 1],
                               atol=1e-15)
    # ... while B3 rotates z towards x by -a: B3(pi/2) z = -x
    np.testing.assert_allclose(elementary_matrix("y", np.pi / 2) @ [0, 0, 1], [-1, 0, 0],
                               atol=1e-15)


@pytest.mark.parametrize("axis,name", [("z", "p1"), ("y", "p2"), ("x", "p3")])
def test_transform_values_and_names(axis, name):
    t = ElementaryRotation(axis, name)
    assert t.param_names == (name,)
    x = np.array([[0.1, -0.7, 0.5], [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(t(x, [0.7]), x @ printed(axis, 0.7).T, atol=1e-15)


@pytest.mark.parametrize("axis", ["z", "y", "x"])
@settings(max_examples=30, deadline=None)
@given(a=ANGLES, seed=st.integers(0, 2**32 - 1))
def test_elementary_jacobians(axis, a, seed):
    x = np.random.default_rng(seed).normal(size=(5, 3))
    assert_jacobian(ElementaryRotation(axis, "p"), x, [a], second=True, step_p=1e-4)


def test_elementary_rejects_bad_axis_and_name():
    with pytest.raises(InputError):
        ElementaryRotation("w", "p1")
    with pytest.raises(InputError):
        ElementaryRotation("x", "")


# --- B5 -----------------------------------------------------------------------------------
def test_subframe_rotation_is_b4_of_s_p4_per_point():
    s = np.array([0, 1, 7, 39])
    x = np.array([[0.0, 0.0, -1.0]] * 4)
    p4 = -0.0778
    y = SubframeRotation(s)(x, [p4])
    expected = np.stack([printed("x", si * p4) @ xi for si, xi in zip(s, x, strict=True)])
    np.testing.assert_allclose(y, expected, atol=1e-15)
    assert SubframeRotation(s).param_names == ("p4",)


def test_subframe_first_derivative_is_eq74():
    s, p4 = 12, -0.0778
    x = np.array([0.3, -0.2, -0.9])
    ev = SubframeRotation(s).evaluate(x, [p4])
    c, sn = np.cos(s * p4), np.sin(s * p4)
    eq74 = np.array([[0, 0, 0], [0, -s * sn, -s * c], [0, s * c, -s * sn]])
    np.testing.assert_allclose(ev.dy_dp[..., 0], eq74 @ x, atol=1e-14)


def test_subframe_second_derivative_corrects_eq77():
    s, p4 = 12, -0.0778
    x = np.array([0.3, -0.2, -0.9])
    ev = SubframeRotation(s).evaluate(x, [p4], second=True)
    c, sn = np.cos(s * p4), np.sin(s * p4)
    corrected = s**2 * np.array([[0, 0, 0], [0, -c, sn], [0, -sn, -c]])
    np.testing.assert_allclose(ev.d2y_dp2[..., 0, 0], corrected @ x, atol=1e-12)
    assert not np.allclose(corrected, printed_eq77(s, p4))


class _PrintedEq77(SubframeRotation):
    """B5 with the second derivative of eq 77 as printed, to show it is wrong."""

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        ev = super()._evaluate(x, p, jacobians, second, on_invalid)
        if not second:
            return ev
        assert self.subframe.ndim == 0 and p.shape == (1,)  # scalar use only
        d2 = printed_eq77(float(self.subframe), float(p[0]))
        return replace(ev, d2y_dp2=np.einsum("ij,...j->...i", d2, x)[..., None, None])


@pytest.mark.parametrize("s", [1, 5, 39])
def test_printed_eq77_fails_finite_differences_and_correction_passes(s):
    x = np.array([[0.3, -0.2, -0.9], [0.1, 0.5, -0.8]])
    p = [-0.077835]
    good = check_jacobian(SubframeRotation(s), x, p, second=True)
    bad = check_jacobian(_PrintedEq77(s), x, p, second=True)
    assert good.errors["d2y_dp2"] <= 1e-6
    assert bad.errors["d2y_dp2"] > 1e-2
    # everything else is identical
    for k in ("dy_dx", "dy_dp", "d2y_dx2", "d2y_dxdp"):
        assert bad.errors[k] <= 1e-6


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(p4=st.floats(-0.1, 0.1), seed=st.integers(0, 2**32 - 1))
def test_subframe_jacobians_realistic(p4, seed):
    rng = np.random.default_rng(seed)
    s = rng.integers(0, 40, size=8)
    x = rng.normal(size=(8, 3))
    assert_jacobian(SubframeRotation(s, n_subframes=40), x, [p4], second=True, step_p=1e-5)


def test_subframe_broadcasting_matches_a_loop():
    rng = np.random.default_rng(3)
    s = rng.integers(0, 40, size=5)
    x = rng.normal(size=(4, 5, 3))  # 4 experiments, 5 stars
    p = rng.uniform(-0.1, 0.1, size=(4, 1, 1))  # one p4 per experiment
    ev = SubframeRotation(s).evaluate(x, p, second=True)
    assert ev.y.shape == (4, 5, 3) and ev.d2y_dp2.shape == (4, 5, 3, 1, 1)
    for e in range(4):
        for k in range(5):
            one = SubframeRotation(int(s[k])).evaluate(x[e, k], p[e, 0], second=True)
            np.testing.assert_allclose(ev.y[e, k], one.y, atol=1e-15)
            np.testing.assert_allclose(ev.d2y_dp2[e, k], one.d2y_dp2, atol=1e-12)


def test_subframe_shape_mismatch_and_bad_indices():
    with pytest.raises(InputError, match="broadcast"):
        SubframeRotation(np.arange(4))(np.zeros((3, 3)), [0.1])
    for bad in ([-1], [0.5], np.array([True])):
        with pytest.raises(InputError):
            SubframeRotation(bad)
    with pytest.raises(InputError, match="outside"):
        SubframeRotation([40], n_subframes=40)
    np.testing.assert_array_equal(SubframeRotation([3.0]).subframe, [3])  # integral floats ok
