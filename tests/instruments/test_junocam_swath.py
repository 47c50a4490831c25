"""JunoCamModel (the chain as a measurement model with per-row subframes) and seams."""

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.estimation.problem import MeasurementProblem
from alignest.instruments.junocam import (
    JunoCamConfig,
    JunoCamModel,
    junocam_chain,
    seam_neighbours,
    subframe_of,
)
from alignest.params import Layout

P = np.array([0.004, -0.003, 0.002, -0.0778356, 1492.5, 814.3, 487.66, -7.158e-08, 5.017e-14])
B1 = np.array([[0.2502945906, 0.8307565696, 0.4861408121],
               [-0.5739091323, -0.2862722959, 0.7709770718],
               [0.7797313163, -0.4773800316, 0.4114139833]])


def _rows(n=30, seed=1):
    rng = np.random.default_rng(seed)
    s = rng.integers(0, 40, n)
    cam = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.1, 0.1, n), -np.ones(n)])
    # camera(s) -> J2000: v = B1^-1 (B4 B3 B2)^T B5(s p4)^T cam, so the stars are in view
    from alignest.instruments.junocam import reference_rotation
    from alignest.transforms.elementary import elementary_matrix

    r0 = reference_rotation(P, B1)
    b5 = elementary_matrix("x", s * P[3])
    v = np.linalg.solve(r0, np.einsum("nji,nj->ni", b5, cam).T).T
    return v / np.linalg.norm(v, axis=1, keepdims=True), s


def test_model_equals_the_chain_and_select_rows_restricts_the_subframes():
    v, s = _rows()
    m = JunoCamModel(JunoCamConfig(), s, B1)
    ev = m.evaluate(v, P, second=True)
    ref = junocam_chain(JunoCamConfig(), s, B1).evaluate(v, P, second=True)
    for k in ("y", "dy_dx", "dy_dp", "d2y_dp2"):
        np.testing.assert_array_equal(getattr(ev, k), getattr(ref, k))
    assert m.param_names == ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")
    rows = np.array([3, 7, 11])
    sub = m.select_rows(rows)
    np.testing.assert_array_equal(sub.subframe, s[rows])
    np.testing.assert_allclose(sub(v[rows], P), ev.y[rows], rtol=0, atol=1e-9)
    assert not m.subframe.flags.writeable and not m.B1.flags.writeable


def test_measurement_problem_sub_rows_use_their_own_subframes():
    v, s = _rows()
    m = JunoCamModel(JunoCamConfig(), s, B1)
    lay = Layout.from_names(m.param_names, values=dict(zip(m.param_names, P, strict=True)))
    z = m(v, P) + 0.5
    prob = MeasurementProblem(m, lay, v, z)
    rows = np.array([0, 5, 9, 20])
    np.testing.assert_allclose(prob.residuals(rows=rows, whitened=False), 0.5, atol=1e-9)
    lin = prob.linearize(rows=rows)
    np.testing.assert_allclose(lin.jg, m.evaluate(v, P).dy_dp[rows], rtol=1e-12)


def test_the_caller_arrays_are_not_frozen():
    s = np.array([0, 1, 2])
    b1 = np.eye(3)
    JunoCamModel(JunoCamConfig(), s, b1)
    s[0] = 5
    b1[0, 0] = 2.0  # still writeable


def test_seam_neighbours():
    y = np.array([0.5, 127.0, 128.0, 130.5, 131.9, 132.0, 200.0, 255.5, 5119.0, 5118.0])
    alt = seam_neighbours(y, 128, 40, margin_px=4.0)
    # 0.5: below the first seam there is no subframe -1; 127 -> 1; 128 -> 0; 131.9 -> 0;
    # 132.0 is exactly 4 px above the seam (strictly less is needed) -> none
    assert alt.tolist() == [-1, 1, 0, 0, 0, -1, -1, 2, -1, -1]
    assert seam_neighbours(y, 128, 40, margin_px=0).tolist() == [-1] * len(y)
    np.testing.assert_array_equal(subframe_of(y, 128, 40)[alt >= 0] - alt[alt >= 0] != 0, True)
    with pytest.raises(InputError, match="margin_px"):
        seam_neighbours(y, 128, 40, margin_px=-1)
    with pytest.raises(InputError, match="below the swath"):
        seam_neighbours([-1.0], 128, 40)


@pytest.mark.parametrize("k2", [True, False])
@pytest.mark.parametrize("b1", [B1, np.eye(3)])
def test_closed_form_paths_equal_the_chain(k2, b1):
    """Values-only and parameter-Jacobian paths (closed form) against the general chain."""
    v, s = _rows(40, seed=3)
    if b1 is not B1:  # directions in view of an identity B1
        from alignest.instruments.junocam import swath_to_direction

        cfg = JunoCamConfig()
        xy = np.column_stack([np.linspace(20, 1620, 40), 128 * s + np.linspace(5, 120, 40)])
        v = swath_to_direction(xy, P, cfg, b1, subframe=s)
    cfg = JunoCamConfig(k2=k2)
    p = P if k2 else P[:8]
    m = JunoCamModel(cfg, s, b1)
    ref = m.chain.evaluate(v, p)  # general path (dy_dx too)
    fast = m.evaluate(v, p, input_jacobian=False)
    assert fast.dy_dx is None  # the closed form was used
    np.testing.assert_allclose(fast.y, ref.y, rtol=0, atol=1e-9)
    scale = np.max(np.abs(ref.dy_dp), axis=(0, 1))
    np.testing.assert_allclose(fast.dy_dp / scale, ref.dy_dp / scale, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m(v, p), ref.y, rtol=0, atol=1e-9)
    # per-row parameter vectors (all equal, as MeasurementProblem gives them)
    rows_p = np.broadcast_to(p, (len(v), len(p)))
    np.testing.assert_allclose(m.evaluate(v, rows_p, input_jacobian=False).dy_dp, fast.dy_dp,
                               rtol=0, atol=0)


def test_closed_form_derivatives_match_central_differences():
    from alignest.testing import numerical_jacobian

    v, s = _rows(12, seed=5)
    m = JunoCamModel(JunoCamConfig(), s, B1)
    scale = np.array([1e-3, 1e-3, 1e-3, 1e-4, 1.0, 1.0, 1.0, 1e-8, 1e-14])
    fast = m.evaluate(v, P, input_jacobian=False).dy_dp * scale
    num = numerical_jacobian(lambda q: m.evaluate(v, P + q * scale, jacobians=False).y,
                             np.zeros(9), step=np.full(9, 0.1))
    np.testing.assert_allclose(fast, num, rtol=0, atol=1e-6 * np.abs(fast).max())


def test_general_path_where_the_closed_form_does_not_apply():
    v, s = _rows(10, seed=7)
    m = JunoCamModel(JunoCamConfig(), s, B1)
    # different parameters per row: the chain
    p = np.tile(P, (10, 1))
    p[3, 4] += 1.0
    ev = m.evaluate(v, p, input_jacobian=False)
    assert ev.dy_dx is not None
    # a star behind the camera: the chain's error naming the point, or its mask
    from alignest.errors import BehindSensorError

    v2 = v.copy()
    v2[4] = -v2[4]
    with pytest.raises(BehindSensorError, match=r"point \(4,\)"):
        m.evaluate(v2, P, jacobians=False)
    masked = m.evaluate(v2, P, jacobians=False, on_invalid="mask")
    assert masked.valid.tolist() == [i != 4 for i in range(10)]
    # the Taylor form has no closed form
    mt = JunoCamModel(JunoCamConfig(distortion="taylor", taylor_powers=(1, 2)), s, B1)
    pt = np.r_[P[:7], 1e-6, -3e-8]
    assert mt.evaluate(v, pt, input_jacobian=False).dy_dx is not None


@pytest.mark.parametrize("cfg", [JunoCamConfig(), JunoCamConfig(k2=False),
                                 JunoCamConfig(distortion="taylor", taylor_powers=(1, 2, 3))])
def test_model_names_are_the_chains(cfg):
    """The model names its parameters without building the chain (built lazily)."""
    m = JunoCamModel(cfg, [0, 3, 7], B1)
    assert "chain" not in vars(m)
    assert m.param_names == m.chain.param_names == cfg.param_names
