"""MultiSwathModel: closed form against each swath's general chain, per-row configuration."""

import numpy as np
import pytest

from alignest.errors import BehindSensorError, InputError
from alignest.instruments.junocam import JunoCamConfig, JunoCamModel
from alignest.instruments.junocam_swaths import (
    MultiSwathModel,
    fold_radius2,
    multiswath_layout,
    swath_offset,
    swath_pixels,
)
from alignest.transforms.elementary import elementary_matrix

CONFIGS = [JunoCamConfig(readout_start_line=L) for L in (306, 461, 616)]
TRUTH = np.array([1e-3, -2e-3, 3e-3, -0.0778356, 1480.59, 814.21, 625.02, -5.96e-8, 2.74e-14])


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rows(rng, n=45):
    """Rows of three swaths with per-row parameters, every star in front of the camera."""
    sw = rng.integers(0, 3, n)
    sf = rng.integers(0, 40, n)
    B1 = np.stack([_rotation(rng) for _ in range(3)])
    p = np.tile(TRUTH, (n, 1))
    p[:, :4] += rng.normal(scale=[1e-3, 1e-3, 1e-3, 1e-4], size=(n, 4))
    p[:, 4:7] += rng.normal(scale=2.0, size=(n, 3))
    c = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.4, 0.4, n), -np.ones(n)])
    v = np.empty((n, 3))
    for i in range(n):
        r0 = (elementary_matrix("x", p[i, 2]) @ elementary_matrix("y", p[i, 1])
              @ elementary_matrix("z", p[i, 0]) @ B1[sw[i]])
        v[i] = np.linalg.solve(elementary_matrix("x", sf[i] * p[i, 3]) @ r0, c[i])
    return sw, sf, B1, p, v / np.linalg.norm(v, axis=1)[:, None]


def test_closed_form_equals_each_swaths_chain():
    rng = np.random.default_rng(3)
    sw, sf, B1, p, v = _rows(rng)
    model = MultiSwathModel(CONFIGS, sw, sf, B1)
    fast = model.evaluate(v, p, input_jacobian=False)
    assert fast.dy_dx is None  # the closed form
    for k in range(3):
        rows = np.flatnonzero(sw == k)
        ref = JunoCamModel(CONFIGS[k], sf[rows], B1[k]).chain.evaluate(v[rows], p[rows])
        np.testing.assert_allclose(fast.y[rows], ref.y, rtol=0, atol=1e-9)
        scale = np.max(np.abs(ref.dy_dp), axis=(0, 1))
        np.testing.assert_allclose(fast.dy_dp[rows] / scale, ref.dy_dp / scale, rtol=0,
                                   atol=1e-12)
    values = model.evaluate(v, p, jacobians=False)
    np.testing.assert_allclose(values.y, fast.y, rtol=0, atol=1e-12)
    full = model.evaluate(v, p)  # with dy_dx: the general path, scattered back
    np.testing.assert_allclose(full.y, fast.y, rtol=0, atol=1e-9)
    assert full.dy_dx.shape == (len(v), 2, 3)


def test_parameter_jacobian_against_central_differences():
    rng = np.random.default_rng(5)
    sw, sf, B1, p, v = _rows(rng, n=12)
    off = np.array([swath_offset(CONFIGS[k], s) for k, s in zip(sw, sf, strict=True)])
    _, jac, _ = swath_pixels(v, p, sf, off, B1[sw])
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-7, 1e-3, 1e-3, 1e-3, 1e-12, 1e-18])
    for j, h in enumerate(steps):
        dp = np.zeros(9)
        dp[j] = h
        yp, _, _ = swath_pixels(v, p + dp, sf, off, B1[sw], jacobian=False)
        ym, _, _ = swath_pixels(v, p - dp, sf, off, B1[sw], jacobian=False)
        num = (yp - ym) / (2 * h)
        np.testing.assert_allclose(jac[..., j], num, rtol=1e-5,
                                   atol=1e-6 * np.max(np.abs(num)))


def test_select_rows_and_shared_parameters():
    rng = np.random.default_rng(7)
    sw, sf, B1, p, v = _rows(rng)
    model = MultiSwathModel(CONFIGS, sw, sf, B1)
    rows = np.array([4, 0, 17, 33])
    sub = model.select_rows(rows)
    np.testing.assert_allclose(sub.evaluate(v[rows], p[rows], jacobians=False).y,
                               model.evaluate(v, p, jacobians=False).y[rows])
    one = model.evaluate(v, TRUTH, jacobians=False).y  # one vector for every row
    np.testing.assert_allclose(one, model.evaluate(v, np.tile(TRUTH, (len(v), 1)),
                                                   jacobians=False).y)


def test_bad_configuration_and_rows():
    rng = np.random.default_rng(9)
    sw, sf, B1, p, v = _rows(rng)
    with pytest.raises(InputError, match="swath 2: parameters"):
        MultiSwathModel([CONFIGS[0], JunoCamConfig(k2=False), CONFIGS[2]], sw, sf, B1)
    with pytest.raises(InputError, match="B1 must have shape"):
        MultiSwathModel(CONFIGS, sw, sf, B1[:2])
    with pytest.raises(InputError, match="subframe of swath"):
        MultiSwathModel(CONFIGS, sw, np.where(sw == 1, 40, sf), B1)
    model = MultiSwathModel(CONFIGS, sw, sf, B1)
    with pytest.raises(InputError, match="per-row configuration"):
        model.evaluate(v[:3], TRUTH)
    behind = v.copy()
    i = int(np.flatnonzero(sw == 1)[0])
    behind[i] = -behind[i]
    with pytest.raises(BehindSensorError, match="swath 2"):
        model.evaluate(behind, p)
    masked = model.evaluate(behind, p, on_invalid="mask")
    assert not masked.valid[i] and masked.valid.sum() == len(v) - 1


def test_layout_and_fold_radius():
    lay = multiswath_layout({"p4": -0.0778, "p5": 1480.0, "p6": 814.0, "p7": 625.0,
                             "K1": -6e-8, "K2": 0.0}, 3,
                            frame_values={"p4": [-0.0778, -0.0779, -0.0777]}, fixed={"K2": 0.0})
    assert lay.free_frame == ("p1", "p2", "p3", "p4")
    assert lay.free_global == ("p5", "p6", "p7", "K1")
    np.testing.assert_allclose(lay.initial_frame(3)[:, 3], [-0.0778, -0.0779, -0.0777])
    with pytest.raises(InputError, match="not a per-swath"):
        multiswath_layout({"p4": 0, "p5": 1, "p6": 0, "p7": 0, "K1": 0, "K2": 0}, 2,
                          frame_values={"p5": [1, 2]})
    # K1 < 0 alone: r f(r) has its maximum at r^2 = -1 / (3 K1); NAIF's K2 removes the fold
    assert fold_radius2(-6e-8) == pytest.approx(1 / 18e-8)
    assert fold_radius2(-5.96e-8, 2.74e-14) == np.inf
    assert fold_radius2(1e-8) == np.inf
