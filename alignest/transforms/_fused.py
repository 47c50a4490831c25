"""Fused first-order evaluation of the focal-plane sensor chain (private).

``Chain([FocalPlaneRotation, PolynomialDistortion])`` is the Shuster & Lopes
measurement model (eqs 47-49, 56-60). Evaluated stage by stage it costs a few
hundred small array operations per call, most of them on arrays whose last axis
has length 2 or 3 (slow in NumPy). When one parameter vector serves a whole block
of rows (one frame of stars: ``p`` of shape ``(blocks, 1, n_p)``) the same values
and first derivatives follow from a few dozen operations on contiguous per-row
arrays (component-major layout, ``(components, frames, stars)``):

* ``u = R R_ref (x, y, 1)`` and ``du/dtheta_k = dR_k R_ref (x, y, 1)`` (eq 15), the
  per-frame matrices repeated to the rows once;
* ``x_m = u_1 / u_3``, ``y_m = u_2 / u_3`` and their theta derivatives (eqs 56, 59);
* the monomials of ``(x_m, y_m)``, then ``F = sum a_ij x_m^i y_m^j`` and ``dF/dx_m``
  (eqs 48, 49, 58) as one product per frame of the coefficient rows (with the
  derivative's coefficients ``i a_ij`` moved to the monomial ``x^(i-1) y^j``);
* the chain rule ``dz/dtheta = (I + dF/dx_m) dx_m/dtheta`` and
  ``dz/da_ij = (x_m^i y_m^j, 0)``, ``dz/db_ij = (0, x_m^i y_m^j)`` (eq 60).

The Jacobians are returned as views of component-major buffers (valid NumPy
arrays of the documented shapes, not C-contiguous).

:func:`evaluate_rotation_distortion` returns ``None`` whenever it does not apply
(other parameter shapes, points behind the focal plane), and the chain then takes
its general path; the two agree to rounding (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from ..geometry.monomials import exponents
from ..geometry.rotations import (
    _SHUSTER_GENERATORS,
    _rodrigues_functions,
    _skew,
    rotation_matrix,
)
from .base import Evaluation

__all__ = ["evaluate_rotation_distortion"]


def evaluate_rotation_distortion(rot, dist, x: np.ndarray, p: np.ndarray,
                                 jacobians: bool = True,
                                 input_jacobian: bool = True) -> Evaluation | None:
    """Value and first derivatives of ``Chain([rot, dist])`` for per-block parameters.

    Parameters
    ----------
    rot : FocalPlaneRotation
    dist : PolynomialDistortion
    x : ndarray, shape (*blocks, rows, 2)
    p : ndarray, shape (*blocks, 1, 3 + 2 n_terms)
        Chain parameters (theta, then a_ij, then b_ij), one vector per block.
    jacobians : bool
        Also compute ``dy_dx`` and ``dy_dp``.
    input_jacobian : bool
        With False ``dy_dx`` is not computed (returned as None).

    Returns
    -------
    Evaluation or None
        ``y`` (*blocks, rows, 2), ``dy_dx`` (*blocks, rows, 2, 2) and ``dy_dp``
        (*blocks, rows, 2, n_p); None when the fused path does not apply.
    """
    if not (p.ndim == x.ndim and p.ndim >= 2 and p.shape[-2] == 1
            and p.shape[:-2] == x.shape[:-2]):
        return None
    blocks = x.shape[:-2]
    k = math.prod(blocks)
    c = x.shape[-2]
    n = dist.n_terms
    n_p = 3 + 2 * n
    pb = p.reshape(k, n_p)
    xs = x.reshape(k, c, 2)
    xh = np.empty((k, 3, c))  # homogeneous (x, y, 1) per frame, component-major
    xh[:, 0] = xs[..., 0]
    xh[:, 1] = xs[..., 1]
    xh[:, 2] = 1.0
    # rotation stage: u and du/dtheta_j (block b = R, dR_1, dR_2, dR_3), one product per
    # frame: (12, 3) @ (3, c)
    ref = rot.reference
    if jacobians:
        blk = _rotation_blocks(pb[:, :3])  # (k, 4, 3, 3): R, dR_1, dR_2, dR_3
        if not rot._identity:
            blk = blk @ ref
        r = blk[:, 0]
        mats = blk.reshape(k, 12, 3)
    else:
        r = rotation_matrix(pb[:, :3])
        mats = r @ ref
    uu = np.swapaxes(mats @ xh, 0, 1)  # (12, k, c): component 3 b + i
    u2 = uu[2]
    if not np.all(u2 > 0.0):
        return None  # behind the focal plane: the general path raises or masks
    inv = 1.0 / u2
    xm = uu[0] * inv
    ym = uu[1] * inv
    if not jacobians:
        return _value_only(dist, pb, xm, ym, blocks + (c,))
    du2 = uu[5::3]
    gx = np.multiply(xm, du2)  # d x_m / d theta_j = (du_1 - x_m du_3) / u_3, (3, k, c)
    np.subtract(uu[3::3], gx, out=gx)
    gx *= inv
    gy = np.multiply(ym, du2)
    np.subtract(uu[4::3], gy, out=gy)
    gy *= inv
    # distortion stage at (x_m, y_m): monomials (n, k, c), written straight into dz/da,
    # then F and dF/dx_m from the per-frame coefficient rows
    # [a, b, da/dx, da/dy, db/dx, db/dy] (6, n) in one product
    jp = np.empty((2, n_p, k, c))
    mono = _monomials(dist.order, xm, ym, n, out=jp[0, 3:3 + n])
    plan = _distortion_plan(dist.order)
    # rows [a, b, da/dx, db/dx, da/dy, db/dy] (6, n) of every frame from one product
    coef = (pb[:, 3:].reshape(k, 2, n) @ plan.maps).reshape(k, 2, 3, n)
    coef = np.swapaxes(coef, 1, 2).reshape(k, 6, n)
    z = np.swapaxes(coef @ np.swapaxes(mono, 0, 1), 0, 1)  # (6, k, c)
    g00 = 1.0 + z[2]
    g10 = z[3]
    g01 = z[4]
    g11 = 1.0 + z[5]
    # outputs, component-major, returned as (..., rows, ...) views
    yb = np.empty((2, k, c))
    np.add(xm, z[0], out=yb[0])
    np.add(ym, z[1], out=yb[1])
    jp[0, 3 + n:] = 0.0
    jp[1, 3:3 + n] = 0.0
    jp[1, 3 + n:] = mono
    tmp = np.multiply(g01, gy)  # dz/dtheta = (I + dF/dx_m) d x_m/dtheta
    np.multiply(g00, gx, out=jp[0, :3])
    jp[0, :3] += tmp
    np.multiply(g11, gy, out=tmp)
    np.multiply(g10, gx, out=jp[1, :3])
    jp[1, :3] += tmp
    lead = blocks + (c,)
    dy_dp = jp.transpose(2, 3, 0, 1).reshape(lead + (2, n_p))
    y = yb.transpose(1, 2, 0).reshape(lead + (2,))
    if not input_jacobian:
        return Evaluation(y=y, dy_dp=dy_dp)
    m2 = np.moveaxis(r[..., :2, None], 0, -2)  # (3, 2, k, 1): du/d(x, y) = (R R_ref)[:, :2]
    rx0 = (m2[0] - xm * m2[2]) * inv  # d x_m / d(x, y), (2, k, c)
    rx1 = (m2[1] - ym * m2[2]) * inv
    jx = np.empty((2, 2, k, c))
    np.multiply(g00, rx0, out=jx[0])
    jx[0] += g01 * rx1
    np.multiply(g10, rx0, out=jx[1])
    jx[1] += g11 * rx1
    return Evaluation(y=y, dy_dx=jx.transpose(2, 3, 0, 1).reshape(lead + (2, 2)),
                      dy_dp=dy_dp)


_E3 = np.eye(3)


def _rotation_blocks(theta: np.ndarray) -> np.ndarray:
    """``[R, dR/dtheta_1, dR/dtheta_2, dR/dtheta_3]`` for each rotation vector, (k, 4, 3, 3).

    The formulas of :func:`~alignest.geometry.rotations.rotation_matrix_derivatives`
    (Rodrigues, ``R = I + A K + B K^2``, ``K = [[theta]]``), written into one buffer
    for many frames at once with ``K^2 = theta theta^T - |theta|^2 I`` and
    ``K_i K + K K_i = e_i theta^T + theta e_i^T - 2 theta_i I``.
    """
    k = len(theta)
    s = np.einsum("ki,ki->k", theta, theta)
    fa, fb, fa1, fb1 = _rodrigues_functions(s, 1)
    kmat = _skew(theta)
    k2 = theta[:, :, None] * theta[:, None, :]
    k2 -= s[:, None, None] * _E3
    out = np.empty((k, 4, 3, 3))
    r = out[:, 0]
    np.multiply(fa[:, None, None], kmat, out=r)
    r += fb[:, None, None] * k2
    r += _E3
    common = (2.0 * fa1)[:, None, None] * kmat
    common += (2.0 * fb1)[:, None, None] * k2
    dr = out[:, 1:]
    np.multiply(theta[:, :, None, None], common[:, None], out=dr)
    dr += fa[:, None, None, None] * _SHUSTER_GENERATORS
    anti = _E3[:, :, None] * theta[:, None, None, :]
    anti += theta[:, None, :, None] * _E3[:, None, :]
    anti -= 2.0 * theta[:, :, None, None] * _E3
    anti *= fb[:, None, None, None]
    dr += anti
    return out


def _value_only(dist, pb, xm, ym, lead):
    """``y = x_m + F(x_m)`` without derivatives."""
    n = dist.n_terms
    k, c = xm.shape
    mono = _monomials(dist.order, xm, ym, n)
    ab = pb[:, 3:].reshape(k, 2, n)
    z = ab @ np.swapaxes(mono, 0, 1)  # (k, 2, c)
    y = np.empty(lead + (2,))
    yf = y.reshape(k, c, 2)
    np.add(xm, z[:, 0], out=yf[..., 0])
    np.add(ym, z[:, 1], out=yf[..., 1])
    return Evaluation(y=y)


def _monomials(order: int, xm: np.ndarray, ym: np.ndarray, n: int,
               out: np.ndarray | None = None) -> np.ndarray:
    """``x_m^i y_m^j`` in name order, shape (n, *xm.shape) (into ``out`` if given)."""
    xp, yp = [None, xm], [None, ym]
    for _ in range(2, order + 1):
        xp.append(xp[-1] * xm)
        yp.append(yp[-1] * ym)
    mono = np.empty((n,) + xm.shape) if out is None else out
    for t, (i, j) in enumerate(_distortion_plan(order).exponents):
        if i == 0 and j == 0:
            mono[t] = 1.0
        elif j == 0:
            mono[t] = xp[i]
        elif i == 0:
            mono[t] = yp[j]
        else:
            np.multiply(xp[i], yp[j], out=mono[t])
    return mono


@dataclass(frozen=True)
class _Plan:
    exponents: tuple
    dx: np.ndarray  # (n, n): coefficients of dF/dx in the monomial basis, c @ dx
    dy: np.ndarray
    maps: np.ndarray  # (n, 3 n): [I | dx | dy]


@cache
def _distortion_plan(order: int) -> _Plan:
    """``d(x^i y^j)/dx = i x^(i-1) y^j`` as a linear map on coefficient vectors."""
    ex = exponents(order)
    pos = {e: t for t, e in enumerate(ex)}
    n = len(ex)
    dx, dy = np.zeros((n, n)), np.zeros((n, n))
    for t, (i, j) in enumerate(ex):
        if i > 0:
            dx[t, pos[i - 1, j]] = i
        if j > 0:
            dy[t, pos[i, j - 1]] = j
    return _Plan(ex, dx, dy, np.concatenate([np.eye(n), dx, dy], axis=1))
