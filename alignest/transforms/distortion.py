"""Polynomial focal-plane distortion (Shuster & Lopes 1994, eqs 8-10, 48-49, 58, 60).

    x' = x + F1(x, y),   F1 = sum_{i+j<=N} a_ij x^i y^j            (eq 10a)
    y' = y + F2(x, y),   F2 = sum_{i+j<=N} b_ij x^i y^j            (eq 10b)

Parameters, in order: ``a00, a10, a01, a20, a11, a02, ...`` then ``b00, b10, ...``
(focal-plane units). Orders above 9 raise, since the names would be ambiguous.

The input Jacobian is eq 58 with the factors ``i`` and ``j`` that the printed
eq 58a lacks: ``dx'/dx = 1 + sum i a_ij x^(i-1) y^j``, ``dy'/dx = sum i b_ij
x^(i-1) y^j``, ``dx'/dy = sum j a_ij x^i y^(j-1)``, ``dy'/dy = 1 + sum j b_ij x^i
y^(j-1)``. The parameter Jacobian is eq 60: ``dx'/da_ij = x^i y^j``.
"""

from __future__ import annotations

import numpy as np

from .._validation import check_order
from ..geometry.monomials import MAX_ORDER, coefficient_names, exponents
from .base import Evaluation, Transform

__all__ = ["PolynomialDistortion", "monomials"]


def monomials(xy: np.ndarray, order: int, derivatives: int = 0):
    """Monomials ``x^i y^j`` (name order) and their derivatives.

    Returns
    -------
    m : ndarray, shape (..., n)
    dm : ndarray, shape (..., 2, n), if ``derivatives >= 1`` (d/dx, d/dy)
    d2m : ndarray, shape (..., 2, 2, n), if ``derivatives >= 2``
    """
    ex = np.array(exponents(order), dtype=int).reshape(-1, 2)
    ii, jj = ex[:, 0], ex[:, 1]
    x, y = xy[..., 0], xy[..., 1]
    xp = np.ones(x.shape + (order + 2,))
    yp = np.ones(y.shape + (order + 2,))
    for d in range(1, order + 1):
        xp[..., d] = xp[..., d - 1] * x
        yp[..., d] = yp[..., d - 1] * y
    m = xp[..., ii] * yp[..., jj]
    if derivatives == 0:
        return (m,)
    im1, jm1 = np.maximum(ii - 1, 0), np.maximum(jj - 1, 0)
    dmx = ii * xp[..., im1] * yp[..., jj]
    dmy = jj * xp[..., ii] * yp[..., jm1]
    dm = np.stack([dmx, dmy], axis=-2)
    if derivatives == 1:
        return m, dm
    im2, jm2 = np.maximum(ii - 2, 0), np.maximum(jj - 2, 0)
    dxx = ii * (ii - 1) * xp[..., im2] * yp[..., jj]
    dxy = ii * jj * xp[..., im1] * yp[..., jm1]
    dyy = jj * (jj - 1) * xp[..., ii] * yp[..., jm2]
    d2m = np.stack([np.stack([dxx, dxy], axis=-2), np.stack([dxy, dyy], axis=-2)], axis=-3)
    return m, dm, d2m


class PolynomialDistortion(Transform):
    """Polynomial distortion of total order ``order`` (eq 10), ``x' = x + F(x)``.

    Parameters
    ----------
    order : int
        Highest total degree, 0 to 9.
    """

    n_in = 2
    n_out = 2
    supports_second = True
    default_name = "distortion"

    def __init__(self, order: int):
        self.order = check_order(order, maximum=MAX_ORDER)
        self.param_names = coefficient_names(self.order)
        self.n_terms = len(self.param_names) // 2

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        n = self.n_terms
        a, b = p[..., :n], p[..., n:]
        nd = 2 if second else (1 if jacobians else 0)
        res = monomials(x, self.order, nd)
        m = res[0]
        y = x + np.stack([np.sum(a * m, axis=-1), np.sum(b * m, axis=-1)], axis=-1)
        if not jacobians:
            return Evaluation(y=y)
        dm = res[1]  # (..., 2, n)
        lead = y.shape[:-1]
        dy_dx = np.empty(lead + (2, 2))
        dy_dx[..., 0, :] = np.sum(a[..., None, :] * dm, axis=-1)
        dy_dx[..., 1, :] = np.sum(b[..., None, :] * dm, axis=-1)
        dy_dx[..., 0, 0] += 1.0
        dy_dx[..., 1, 1] += 1.0
        dy_dp = np.zeros(lead + (2, 2 * n))
        dy_dp[..., 0, :n] = m
        dy_dp[..., 1, n:] = m
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        d2m = res[2]  # (..., 2, 2, n)
        d2y_dx2 = np.stack(
            [np.sum(a[..., None, None, :] * d2m, axis=-1),
             np.sum(b[..., None, None, :] * d2m, axis=-1)], axis=-3)
        d2y_dxdp = np.zeros(lead + (2, 2, 2 * n))
        d2y_dxdp[..., 0, :, :n] = dm
        d2y_dxdp[..., 1, :, n:] = dm
        d2y_dp2 = np.zeros(lead + (2, 2 * n, 2 * n))
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=d2y_dx2,
                          d2y_dxdp=d2y_dxdp, d2y_dp2=d2y_dp2)
