"""Array kernels of the focal-plane methods engine (:mod:`alignest.simulation.focal_plane`).

NumPy only, vectorised over a leading stack of problems (experiments, or
experiment-frame pairs) with the stars last. Written for speed: few passes over
the per-star arrays, results written into preallocated rows, and the Gram
products (the sums over stars) done by one batched matrix product per call.
They equal the normal equations of the chain model
(:func:`~alignest.instruments.shuster_lopes.sensor_chain`) to rounding (tested
through :meth:`FocalPlaneEngine.normal_equations`).

Rotation rows are in the coordinates ``delta`` of a small extra rotation applied
after ``R(theta)``; ``d theta = M^-1 delta`` with the left Jacobian ``M`` (see
``_rotation_and_left_jacobian`` in the engine).
"""

from __future__ import annotations

import numpy as np


def collinearity(xs: np.ndarray, ys: np.ndarray, r: np.ndarray):
    """``(x_m, y_m)`` of eq 15: points ``xs``, ``ys`` (P, n), rotations ``r`` (P, 3, 3)."""
    rr = r[..., None]  # (P, 3, 3, 1): broadcast over the stars
    u2 = rr[:, 2, 0] * xs
    u2 += rr[:, 2, 1] * ys
    u2 += rr[:, 2, 2]
    if not np.all(u2 > 0.0):
        from ..errors import InputError

        raise InputError("a star maps behind the focal plane (R31 x + R32 y + R33 <= 0, "
                         "eq 15): the rotation estimate has diverged")
    inv = np.divide(1.0, u2, out=u2)
    xm = rr[:, 0, 0] * xs
    xm += rr[:, 0, 1] * ys
    xm += rr[:, 0, 2]
    xm *= inv
    ym = rr[:, 1, 0] * xs
    ym += rr[:, 1, 1] * ys
    ym += rr[:, 1, 2]
    ym *= inv
    return xm, ym


def monomials(xm: np.ndarray, ym: np.ndarray, exps, out: np.ndarray | None = None):
    """Monomials ``x^i y^j`` in coefficient-name order: (P, n_terms, n)."""
    order = max((i + j for i, j in exps), default=0)
    if out is None:
        out = np.empty(xm.shape[:-1] + (len(exps), xm.shape[-1]))
    xp, yp = [None, xm], [None, ym]
    for _ in range(2, order + 1):
        xp.append(xp[-1] * xm)
        yp.append(yp[-1] * ym)
    for k, (i, j) in enumerate(exps):
        if i and j:
            np.multiply(xp[i], yp[j], out=out[..., k, :])
        elif i:
            out[..., k, :] = xp[i]
        elif j:
            out[..., k, :] = yp[j]
        else:
            out[..., k, :] = 1.0
    return out


def rotation_rows(xm, ym, fd, out_x, out_y, first=2):
    """Whitening-free rotation rows of the Jacobian, written into ``out_x``, ``out_y``.

    ``out_x[..., k, :] = dz_x/d delta_k`` and ``out_y[..., k, :] = dz_y/d delta_k``:
    eq 59 at the rotated point, ``dx_m/d delta = (x_m y_m, -1 - x_m^2, y_m)``,
    ``dy_m/d delta = (1 + y_m^2, -x_m y_m, -x_m)``, times ``dz/dx_m`` (eq 58) from the
    distortion's derivative rows ``fd[..., first:first + 4, :] = (dF1/dx, dF2/dx, dF1/dy,
    dF2/dy)``. ``fd`` may be ``None`` (no distortion: ``dz/dx_m = I``).
    """
    xy_m = xm * ym
    ex1 = xm * xm
    ex1 += 1.0
    np.negative(ex1, out=ex1)  # -1 - x_m^2
    ey0 = ym * ym
    ey0 += 1.0  # 1 + y_m^2
    ex = (xy_m, ex1, ym)
    if fd is None:
        out_x[..., 0, :] = xy_m
        out_x[..., 1, :] = ex1
        out_x[..., 2, :] = ym
        out_y[..., 0, :] = ey0
        np.negative(xy_m, out=out_y[..., 1, :])
        np.negative(xm, out=out_y[..., 2, :])
        return
    fxx, fyx, fxy, fyy = (fd[..., first + i, :] for i in range(4))
    # ey = (ey0, -xy_m, -xm): the minus signs are folded into subtractions
    for k in range(3):
        ox, oy = out_x[..., k, :], out_y[..., k, :]
        np.multiply(fxx, ex[k], out=ox)
        ox += ex[k]
        np.multiply(fyx, ex[k], out=oy)
        if k == 0:
            ox += fxy * ey0
            tmp = fyy * ey0
            tmp += ey0
            oy += tmp
        else:
            ey = xy_m if k == 1 else xm  # ey_k = -ey
            ox -= fxy * ey
            tmp = fyy * ey
            tmp += ey
            oy -= tmp


def gram(w: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``w w^T`` over the last axis for a stack ``w`` (P, rows, n)."""
    return np.matmul(w, np.swapaxes(w, -1, -2), out=out)


def solve3(n: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``n^-1 b`` for stacks of 3x3 systems (cofactors), ``b`` (P, 3) or (P, 3, m)."""
    a00, a01, a02 = n[..., 0, 0], n[..., 0, 1], n[..., 0, 2]
    a10, a11, a12 = n[..., 1, 0], n[..., 1, 1], n[..., 1, 2]
    a20, a21, a22 = n[..., 2, 0], n[..., 2, 1], n[..., 2, 2]
    c00, c01, c02 = a11 * a22 - a12 * a21, a02 * a21 - a01 * a22, a01 * a12 - a02 * a11
    c10, c11, c12 = a12 * a20 - a10 * a22, a00 * a22 - a02 * a20, a02 * a10 - a00 * a12
    c20, c21, c22 = a10 * a21 - a11 * a20, a01 * a20 - a00 * a21, a00 * a11 - a01 * a10
    det = a00 * c00 + a01 * c10 + a02 * c20
    inv = np.stack([c00, c01, c02, c10, c11, c12, c20, c21, c22], -1)
    inv /= det[..., None]
    inv = inv.reshape(n.shape)
    if b.ndim == n.ndim - 1:
        return (inv @ b[..., None])[..., 0]
    return inv @ b
