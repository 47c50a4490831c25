"""The compiled kernels of the focal-plane engine against plain NumPy references."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.geometry.monomials import exponents
from alignest.geometry.rotations import rotation_matrix_derivatives
from alignest.simulation import _fp_kernels as k
from alignest.simulation.focal_plane import _ABC_SER


def _problem(order, p=7, n=13, seed=0):
    rng = np.random.default_rng(seed)
    xs, ys = rng.uniform(-0.2, 0.2, (2, p, n))
    zx, zy = xs + rng.normal(0, 0.01, (p, n)), ys + rng.normal(0, 0.01, (p, n))
    r, _ = rotation_matrix_derivatives(rng.normal(0.0, 0.05, (p, 3)))
    exps = list(exponents(order))
    coef = rng.normal(0.0, 0.05, (p, 2, len(exps)))
    ei = np.array([i for i, _ in exps], dtype=np.int64)
    ej = np.array([j for _, j in exps], dtype=np.int64)
    return xs, ys, zx, zy, np.ascontiguousarray(r), coef, ei, ej


def _reference(xs, ys, zx, zy, r, coef, ei, ej):
    """Eq 15, eq 10, eq 58 and eq 59 written out directly."""
    u = r[:, 2, 0, None] * xs + r[:, 2, 1, None] * ys + r[:, 2, 2, None]
    xm = (r[:, 0, 0, None] * xs + r[:, 0, 1, None] * ys + r[:, 0, 2, None]) / u
    ym = (r[:, 1, 0, None] * xs + r[:, 1, 1, None] * ys + r[:, 1, 2, None]) / u
    mono = np.stack([xm**i * ym**j for i, j in zip(ei, ej, strict=True)], axis=1)
    dmx = np.stack([i * xm ** max(i - 1, 0) * ym**j for i, j in zip(ei, ej, strict=True)], 1)
    dmy = np.stack([j * xm**i * ym ** max(j - 1, 0) for i, j in zip(ei, ej, strict=True)], 1)
    f1, f2 = (np.einsum("pk,pkn->pn", coef[:, c], mono) for c in (0, 1))
    fxx, fyx = (np.einsum("pk,pkn->pn", coef[:, c], dmx) for c in (0, 1))
    fxy, fyy = (np.einsum("pk,pkn->pn", coef[:, c], dmy) for c in (0, 1))
    dxm = np.stack([xm * ym, -1 - xm**2, ym], axis=1)  # eq 59 at the rotated point
    dym = np.stack([1 + ym**2, -xm * ym, -xm], axis=1)
    dzx = (1 + fxx)[:, None] * dxm + fxy[:, None] * dym  # eq 58
    dzy = fyx[:, None] * dxm + (1 + fyy)[:, None] * dym
    return mono, dzx, dzy, zx - xm - f1, zy - ym - f2


@pytest.mark.parametrize("order", [0, 1, 2, 3, 5])
def test_star_rows_stacked_layout_equals_the_formulas(order):
    xs, ys, zx, zy, r, coef, ei, ej = _problem(order)
    mono, dzx, dzy, rx, ry = _reference(xs, ys, zx, zy, r, coef, ei, ej)
    nt, n = len(ei), xs.shape[1]
    w = np.full((xs.shape[0], 6 + nt + 2, n), np.nan)
    k.star_rows(xs, ys, r, coef, ei, ej, w, rot=0, mono=6, res=6 + nt, zx=zx, zy=zy)
    np.testing.assert_allclose(w[:, 0:3], dzx, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(w[:, 3:6], dzy, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(w[:, 6:6 + nt], mono, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(w[:, 6 + nt], rx, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(w[:, 7 + nt], ry, rtol=1e-12, atol=1e-16)


def test_star_rows_writes_only_the_rows_asked_for_and_the_split_layout():
    xs, ys, zx, zy, r, coef, ei, ej = _problem(2)
    _, dzx, dzy, rx, ry = _reference(xs, ys, zx, zy, r, coef, ei, ej)
    n = xs.shape[1]
    w = np.full((xs.shape[0], 5, 2 * n), np.nan)
    k.star_rows(xs, ys, r, coef, ei, ej, w, rot=0, res=3, zx=zx, zy=zy, layout=k.SPLIT)
    np.testing.assert_allclose(w[:, 0:3, :n], dzx, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(w[:, 0:3, n:], dzy, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(w[:, 3, :n], rx, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(w[:, 3, n:], ry, rtol=1e-12, atol=1e-16)
    assert np.all(np.isnan(w[:, 4]))  # untouched


def test_the_rotation_block_is_the_gram_of_the_rotation_rows_in_theta():
    xs, ys, zx, zy, r, coef, ei, ej = _problem(3, p=5, n=40)
    th = np.random.default_rng(3).normal(0, 0.05, (5, 3))
    r, m = k.rotations(th, _ABC_SER)
    _, dzx, dzy, rx, ry = _reference(xs, ys, zx, zy, r, coef, ei, ej)
    sigma = 0.003
    d = np.concatenate([dzx, dzy], axis=-1)  # (P, 3, 2n) in delta
    res = np.concatenate([rx, ry], axis=-1)
    n_ref = np.swapaxes(m, -1, -2) @ (d @ np.swapaxes(d, -1, -2)) @ m / sigma**2
    b_ref = np.einsum("pin,pn,pij->pj", d, res, m) / sigma**2
    info, grad = k.normal_equations(xs, ys, r, m, coef, ei, ej, sigma, distortion=False,
                                    zx=zx, zy=zy)
    n_k, b_k = info[:, :3, :3], grad[:, :3]
    np.testing.assert_allclose(n_k, n_ref, rtol=1e-12)
    np.testing.assert_allclose(b_k, b_ref, rtol=1e-10, atol=1e-12 * np.abs(b_ref).max())


def test_a_star_behind_the_focal_plane_is_refused():
    xs, ys, zx, zy, r, coef, ei, ej = _problem(2, p=3)
    r[1] = np.diag([1.0, -1.0, -1.0])  # boresight turned away
    w = np.empty((3, 4, 2 * xs.shape[1]))
    with pytest.raises(InputError, match="behind the focal plane"):
        k.star_rows(xs, ys, r, coef, ei, ej, w, rot=0, res=3, zx=zx, zy=zy, layout=k.SPLIT)
    m = np.broadcast_to(np.eye(3), r.shape)
    with pytest.raises(InputError, match="behind the focal plane"):
        k.normal_equations(xs, ys, r, m, coef, ei, ej, 1.0, distortion=False, zx=zx, zy=zy)


@pytest.mark.parametrize("m", [4, 9, 12])
def test_spd_solve_and_inverse_against_lapack(m):
    rng = np.random.default_rng(m)
    j = rng.normal(size=(6, m, 3 * m))
    a = j @ np.swapaxes(j, -1, -2)
    b = rng.normal(size=(6, m, 2))
    np.testing.assert_allclose(k.spd_solve(a, b), np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(k.spd_inverse(a), np.linalg.inv(a), rtol=1e-9, atol=1e-12)
    assert np.array_equal(k.spd_inverse(a), np.swapaxes(k.spd_inverse(a), -1, -2))


def test_spd_kernels_mark_a_matrix_that_is_not_positive_definite_with_nan():
    rng = np.random.default_rng(1)
    j = rng.normal(size=(3, 5, 4))  # rank 4 < 5: singular
    a = j @ np.swapaxes(j, -1, -2)
    a[0] = np.eye(5)
    a[2] = -np.eye(5)
    x = k.spd_solve(a, np.ones((3, 5, 1)))
    inv = k.spd_inverse(a)
    assert np.allclose(x[0], 1.0) and np.allclose(inv[0], np.eye(5))
    assert np.all(np.isnan(x[2])) and np.all(np.isnan(inv[2]))
    assert not np.all(np.isfinite(inv[1])) or np.max(np.abs(inv[1])) > 1e10


@pytest.mark.parametrize("dense", [False, True])
def test_project_equals_the_matrix_products(dense):
    rng = np.random.default_rng(4)
    n = 15
    if dense:
        ta, tb = rng.normal(size=(n, 12)), rng.normal(size=(n, 6))
    else:  # fixed, free and tied parameters, as a constraint set's map
        ta = np.eye(n)[:, 3:]
        ta[5, 4] = 1.0  # a tie
        tb = np.eye(n)[:, [0, 2, 7]]
    x = rng.normal(size=(4, 2, n, n))
    x = x + np.swapaxes(x, -1, -2)
    np.testing.assert_allclose(k.project(x, ta, tb), np.swapaxes(ta, 0, 1) @ x @ tb,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(k.project(x, ta), ta.T @ x @ ta, rtol=1e-12, atol=1e-12)


def test_held_update_is_the_alternating_covariance_step():
    rng = np.random.default_rng(5)
    s, rest, upd = 7, np.array([0, 3, 4, 6]), np.array([1, 2, 5])
    c = rng.normal(size=(3, s, s))
    cov = c @ np.swapaxes(c, -1, -2)
    nu_inv = k.spd_inverse(cov[:, :3, :3] + np.eye(3))
    nur = rng.normal(size=(3, 3, 4))
    new = k.held_update(cov, nu_inv, nur, rest, upd)
    g = -nu_inv @ nur
    prr = cov[:, rest[:, None], rest]
    ref = np.zeros_like(cov)
    ref[:, rest[:, None], rest] = prr
    ref[:, upd[:, None], rest] = g @ prr
    ref[:, rest[:, None], upd] = np.swapaxes(g @ prr, -1, -2)
    ref[:, upd[:, None], upd] = g @ prr @ np.swapaxes(g, -1, -2) + nu_inv
    np.testing.assert_allclose(new, ref, rtol=1e-12, atol=1e-13)


def test_rotations_are_continuous_where_the_series_gives_way_to_the_trigonometry():
    u = np.array([0.3, -0.5, 0.81])
    u /= np.linalg.norm(u)
    th = np.outer([0.5 - 1e-12, 0.5 + 1e-12, 0.0, 1e-9], u)  # |theta| around 0.5 and tiny
    r, m = k.rotations(th, _ABC_SER)
    assert np.max(np.abs(r[0] - r[1])) < 1e-11 and np.max(np.abs(m[0] - m[1])) < 1e-11
    r_ref, _ = rotation_matrix_derivatives(th)
    np.testing.assert_allclose(r, r_ref, atol=1e-15)
    assert np.array_equal(r[2], np.eye(3)) and np.array_equal(m[2], np.eye(3))


@pytest.mark.parametrize("order", [1, 2, 4])
@pytest.mark.parametrize("blocks", [(True, True), (True, False), (False, True)])
def test_normal_equations_are_the_jacobian_products(order, blocks):
    theta, distortion = blocks
    xs, ys, zx, zy, _, coef, ei, ej = _problem(order, p=4, n=30, seed=order)
    r, m = k.rotations(np.random.default_rng(9).normal(0, 0.1, (4, 3)), _ABC_SER)
    mono, dzx, dzy, rx, ry = _reference(xs, ys, zx, zy, r, coef, ei, ej)
    nt, n = len(ei), xs.shape[1]
    # the whitening-free Jacobian J (P, 2n, 3 + 2 nt) in theta, rows x then y components
    jac = np.zeros((4, 2 * n, 3 + 2 * nt))
    jac[:, :n, :3] = np.swapaxes(dzx, 1, 2) @ m
    jac[:, n:, :3] = np.swapaxes(dzy, 1, 2) @ m
    jac[:, :n, 3:3 + nt] = np.swapaxes(mono, 1, 2)
    jac[:, n:, 3 + nt:] = np.swapaxes(mono, 1, 2)
    if not theta:
        jac[..., :3] = 0.0
    if not distortion:
        jac[..., 3:] = 0.0
    res = np.concatenate([rx, ry], axis=-1)
    sigma = 0.02
    info_ref = np.swapaxes(jac, 1, 2) @ jac / sigma**2
    grad_ref = np.einsum("pnc,pn->pc", jac, res) / sigma**2
    info, grad = k.normal_equations(xs, ys, r, m, coef, ei, ej, sigma, theta=theta,
                                    distortion=distortion, zx=zx, zy=zy)
    scale = np.abs(info_ref).max()
    np.testing.assert_allclose(info, info_ref, rtol=1e-11, atol=1e-13 * scale)
    np.testing.assert_allclose(grad, grad_ref, rtol=1e-9, atol=1e-12 * np.abs(grad_ref).max())
    info2, none = k.normal_equations(xs, ys, r, m, coef, ei, ej, sigma, theta=theta,
                                     distortion=distortion)
    assert none is None and np.array_equal(info2, info)


def test_kernels_refuse_inconsistent_shapes_and_name_non_finite_input():
    xs, ys, zx, zy, r, coef, ei, ej = _problem(2, p=3)
    m = np.broadcast_to(np.eye(3), r.shape)
    with pytest.raises(ValueError, match="inconsistent shapes"):
        k.normal_equations(xs, ys, r[:2], m, coef, ei, ej, 1.0)
    with pytest.raises(ValueError, match="inconsistent shapes"):
        k.normal_equations(xs, ys, r, m, coef, ei, ej, 1.0, zx=zx[:, :4], zy=zy)
    with pytest.raises(ValueError, match="does not hold rows"):
        k.star_rows(xs, ys, r, coef, ei, ej, np.empty((3, 8, xs.shape[1])), rot=0, mono=6)
    with pytest.raises(ValueError, match="residual without measurements"):
        k.star_rows(xs, ys, r, coef, ei, ej, np.empty((3, 2, xs.shape[1])), res=0)
    r = r.copy()
    r[2, 0, 0] = np.nan
    with pytest.raises(InputError, match="problem 2 .*non-finite"):
        k.normal_equations(xs, ys, r, m, coef, ei, ej, 1.0)


def test_read_only_and_integer_inputs():
    xs, ys, zx, zy, r, coef, ei, ej = _problem(2, p=3)
    m = np.broadcast_to(np.eye(3), r.shape)  # read-only view
    for a in (xs, ys, r, coef):
        a.setflags(write=False)
    info, _ = k.normal_equations(xs, ys, r, m, coef, ei, ej, 1.0)
    assert np.all(np.isfinite(info))
    cov = np.eye(3, dtype=int)[None]
    new = k.held_update(cov, np.full((1, 1, 1), 0.5), np.full((1, 1, 2), 1.0),
                        np.array([1, 2]), np.array([0]))
    assert new.dtype == float and new[0, 0, 1] == -0.5  # G = -0.5, P_ur = G P_rr
