"""The fast first-order paths give the same values and exact derivatives.

Checked against the independent second-derivative (einsum) code paths, per-row
evaluation, central differences, and plain matrix products.
"""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import BehindSensorError
from alignest.geometry.rotations import rotation_matrix, rotation_matrix_derivatives
from alignest.instruments.shuster_lopes import sensor_chain, sensor_layout
from alignest.params import Tie
from alignest.simulation.synthetic import focal_plane_problem
from alignest.testing import numerical_jacobian
from alignest.transforms.base import Chain
from alignest.transforms.distortion import PolynomialDistortion, monomials
from alignest.transforms.projection import FocalPlaneProjection
from alignest.transforms.rotation import FocalPlaneRotation, VectorRotation


def rel(a, b):
    a, b = np.broadcast_arrays(a, b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)) if b.size else 0.0


@pytest.mark.parametrize("order", [0, 1, 3, 4])
@pytest.mark.parametrize("ref", [None, rotation_matrix([0.2, -0.1, 0.3])])
def test_fused_sensor_chain_equals_stagewise(order, ref):
    chain = sensor_chain(order, reference=ref)
    assert chain._fused is not None
    rng = np.random.default_rng(order)
    x = rng.uniform(-0.2, 0.2, (6, 9, 2))
    p = rng.normal(0.0, 0.03, (6, 1, chain.n_params))
    fused = chain.evaluate(x, p)  # one parameter vector per block: fused path
    per_row = chain.evaluate(x, np.broadcast_to(p, (6, 9, chain.n_params)))  # general path
    second = chain.evaluate(x, p, second=True)  # einsum path (independent code)
    for k in ("y", "dy_dx", "dy_dp"):
        assert getattr(fused, k).shape == getattr(second, k).shape
        assert rel(getattr(fused, k), getattr(per_row, k)) < 1e-13, k
        assert rel(getattr(fused, k), getattr(second, k)) < 1e-13, k
    assert rel(chain.evaluate(x, p, jacobians=False).y, second.y) < 1e-14


def test_fused_derivatives_match_central_differences():
    chain = sensor_chain(3)
    rng = np.random.default_rng(1)
    x = rng.uniform(-0.2, 0.2, (3, 5, 2))
    p = rng.normal(0.0, 0.02, (3, 1, chain.n_params))
    ev = chain.evaluate(x, p)
    # numerical_jacobian moves one component of every block (row) at once; blocks
    # (rows) are independent, so that is each block's (row's) own derivative
    num_p = numerical_jacobian(lambda q: chain.evaluate(x, q, jacobians=False).y, p, step=1e-4)
    assert rel(ev.dy_dp, num_p) < 1e-8
    num_x = numerical_jacobian(lambda v: chain.evaluate(v, p, jacobians=False).y, x, step=1e-4)
    assert rel(ev.dy_dx, num_x) < 1e-8


def test_fused_path_behind_the_focal_plane_falls_back():
    chain = sensor_chain(2)
    x = np.array([[[0.1, 0.0], [3.0, 0.0], [-3.0, 0.0]]])
    p = np.zeros((1, 1, chain.n_params))
    p[..., 1] = 1.4  # theta2 = 80 deg: one of the far points goes behind the focal plane
    with pytest.raises(BehindSensorError):
        chain.evaluate(x, p)
    ev = chain.evaluate(x, p, on_invalid="mask")
    assert ev.valid[0, 0] and not ev.valid.all()
    bad = ~ev.valid[0]
    assert np.isnan(ev.y[0, bad]).all() and np.isnan(ev.dy_dp[0, bad, :, :3]).all()
    assert np.isfinite(ev.dy_dp[0, 0]).all()


def test_general_chain_first_order_equals_second_order_path():
    chain = Chain([VectorRotation(rotation_matrix([0.1, 0.2, -0.1])), FocalPlaneProjection(),
                   PolynomialDistortion(2), FocalPlaneRotation()])
    rng = np.random.default_rng(2)
    v = rng.normal(0.0, 0.1, (7, 3))
    v[:, 2] = 1.0
    p = rng.normal(0.0, 0.02, (7, chain.n_params))
    a, b = chain.evaluate(v, p), chain.evaluate(v, p, second=True)
    for k in ("y", "dy_dx", "dy_dp"):
        assert rel(getattr(a, k), getattr(b, k)) < 1e-13, k


def test_problem_linearize_frame_blocks_equal_row_by_row():
    sp = focal_plane_problem(np.random.default_rng(3), n_frames=4, stars_per_frame=6, order=3,
                             attitude="estimated")
    p = sp.problem
    g, f = sp.truth_global * 1.1, sp.truth_frame * 0.9
    blocks = p.linearize(g, f)  # frame-sorted rows: evaluated as (frames, stars)
    perm = np.random.default_rng(0).permutation(p.n_rows)
    rows = p.linearize(g, f, perm)  # not grouped: row by row
    inv = np.argsort(perm)
    for k in ("r", "jg", "jf"):
        assert rel(getattr(blocks, k), getattr(rows, k)[inv]) < 1e-13, k
    assert blocks.packed.shape == (p.n_rows, 2, 3 + 17 + 1)
    np.testing.assert_array_equal(blocks.packed[..., -1], blocks.r)
    np.testing.assert_allclose(p.predict(g, f), p.predict(g, f, perm)[inv], rtol=1e-14)


def test_split_jacobian_equals_matrix_product_with_ties():
    lay = sensor_layout(3, "shuster-lopes").tie("b21", Tie({"a12": 2.5, "a30": -0.5}, 0.1))
    lay = lay.with_scope("theta2", "frame")
    rng = np.random.default_rng(4)
    jac = rng.normal(size=(5, 2, lay.n_full))
    jg, jf = lay.split_jacobian(jac)
    assert rel(jg, jac @ lay.T_global) < 1e-15 and rel(jf, jac @ lay.T_frame) < 1e-15
    og = np.empty((5, 2, lay.n_free_global))
    of = np.empty((5, 2, lay.n_free_frame))
    lay.split_jacobian(jac, out=(og, of), scale=3.0)
    assert rel(og, 3.0 * (jac @ lay.T_global)) < 1e-15
    assert rel(of, 3.0 * (jac @ lay.T_frame)) < 1e-15


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-2, 0.3, 0.7, 2.5])
def test_rotation_derivatives_match_differences(scale):
    rng = np.random.default_rng(5)
    th = rng.normal(0.0, scale, (4, 3)) if scale else np.zeros((4, 3))
    r, dr, d2r = rotation_matrix_derivatives(th, second=True)
    np.testing.assert_allclose(r, rotation_matrix(th), atol=1e-15)
    num = numerical_jacobian(rotation_matrix, th, step=1e-5)  # (4, 3, 3, 3): [..., a, b, k]
    assert rel(np.moveaxis(dr, 1, -1), num) < 1e-9
    num2 = numerical_jacobian(lambda t: rotation_matrix_derivatives(t)[1], th, step=1e-5)
    assert rel(np.moveaxis(d2r, 2, -1), num2) < 1e-8  # [..., k, a, b, l]


def test_monomials_equal_direct_powers():
    xy = np.random.default_rng(6).uniform(-0.5, 0.5, (3, 4, 2))
    from alignest.geometry.monomials import exponents

    for order in range(0, 6):
        m, dm, d2m = monomials(xy, order, 2)
        ex = exponents(order)
        x, y = xy[..., 0:1], xy[..., 1:2]
        ii = np.array([i for i, _ in ex])
        jj = np.array([j for _, j in ex])
        np.testing.assert_allclose(m, x**ii * y**jj, rtol=1e-14)
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = np.where(ii > 0, ii * x ** np.maximum(ii - 1, 0) * y**jj, 0.0)
            dyy = np.where(jj > 1, jj * (jj - 1) * x**ii * y ** np.maximum(jj - 2, 0), 0.0)
        np.testing.assert_allclose(dm[..., 0, :], dx, rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(d2m[..., 1, 1, :], dyy, rtol=1e-14, atol=1e-300)


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_linearize_full_maps_to_linearize(attitude):
    sp = focal_plane_problem(np.random.default_rng(7), n_frames=3, stars_per_frame=5, order=2,
                             attitude=attitude)
    p = sp.problem
    g, f = sp.truth_global, sp.truth_frame
    full = p.linearize_full(g, f)
    lin = p.linearize(g, f)
    np.testing.assert_allclose(full.r, lin.r, rtol=1e-13)
    assert rel(full.jac @ p.layout.T_global, lin.jg) < 1e-13
    assert rel(full.jac @ p.layout.T_frame, lin.jf) < 1e-13
    scaled, s = p._linearize_full_scaled(g, f, np.arange(p.n_rows))
    assert s == pytest.approx(1e3)
    assert rel(scaled.jac * s, full.jac) < 1e-15


@pytest.mark.parametrize("chain", [
    sensor_chain(3), sensor_chain(2, "distort-then-misalign"),
    Chain([VectorRotation(), FocalPlaneProjection(), PolynomialDistortion(2)]),
    Chain([("d1", PolynomialDistortion(1)), ("d2", PolynomialDistortion(2))])])
def test_param_pattern_covers_every_nonzero(chain):
    rng = np.random.default_rng(8)
    x = rng.uniform(-0.2, 0.2, (20, chain.n_in))
    if chain.n_in == 3:
        x[:, 2] = 1.0
    jac = chain.evaluate(x, rng.normal(0.0, 0.05, chain.n_params)).dy_dp
    pattern = chain.param_pattern
    assert pattern.shape == (chain.n_out, chain.n_params)
    assert np.all(jac[:, ~pattern] == 0.0)  # declared zeros are exact zeros
    assert np.all(np.any(jac != 0.0, axis=0)[pattern])  # and the rest do occur


def test_parameter_jacobian_only_path():
    chain = sensor_chain(3)
    rng = np.random.default_rng(9)
    x = rng.uniform(-0.2, 0.2, (4, 7, 2))
    p = rng.normal(0.0, 0.02, (4, 1, chain.n_params))
    full = chain.evaluate(x, p)
    quick = chain.evaluate(x, p, input_jacobian=False)
    assert quick.dy_dx is None
    np.testing.assert_array_equal(quick.dy_dp, full.dy_dp)
    np.testing.assert_array_equal(quick.y, full.y)
    # a transform without such a path ignores the flag
    dist = PolynomialDistortion(2)
    assert dist.evaluate(x, None, input_jacobian=False).dy_dx is not None
