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
    np.testing.assert_array_equal(sub(v[rows], P), ev.y[rows])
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
