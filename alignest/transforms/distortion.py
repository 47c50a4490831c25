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

    Each monomial is one vectorised product of a power of ``x`` and a power of
    ``y``; a derivative is a constant times a lower monomial
    (``d(x^i y^j)/dx = i x^(i-1) y^j``). The terms are computed as separate
    contiguous arrays and stacked once.

    Returns
    -------
    m : ndarray, shape (..., n)
    dm : ndarray, shape (..., 2, n), if ``derivatives >= 1`` (d/dx, d/dy)
    d2m : ndarray, shape (..., 2, 2, n), if ``derivatives >= 2``
    """
    ex = exponents(order)
    x = np.array(xy[..., 0])
    y = np.array(xy[..., 1])
    one = np.ones_like(x)
    zero = np.zeros_like(x)
    xp, yp = [one, x], [one, y]
    for _ in range(2, order + 1):
        xp.append(xp[-1] * x)
        yp.append(yp[-1] * y)
    terms = {}
    for i, j in ex:
        terms[i, j] = xp[i] if j == 0 else (yp[j] if i == 0 else xp[i] * yp[j])

    def lower(i, j, di, dj, factor):
        if i < di or j < dj:
            return zero
        base = terms[i - di, j - dj]
        return base if factor == 1 else factor * base

    m = np.stack([terms[e] for e in ex], axis=-1)
    if derivatives == 0:
        return (m,)
    dm = np.stack([np.stack([lower(i, j, 1, 0, i) for i, j in ex], axis=-1),
                   np.stack([lower(i, j, 0, 1, j) for i, j in ex], axis=-1)], axis=-2)
    if derivatives == 1:
        return m, dm
    dxx = np.stack([lower(i, j, 2, 0, i * (i - 1)) for i, j in ex], axis=-1)
    dxy = np.stack([lower(i, j, 1, 1, i * j) for i, j in ex], axis=-1)
    dyy = np.stack([lower(i, j, 0, 2, j * (j - 1)) for i, j in ex], axis=-1)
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
    rows_reshapable = True
    default_name = "distortion"

    def __init__(self, order: int):
        self.order = check_order(order, maximum=MAX_ORDER)
        self.param_names = coefficient_names(self.order)
        self.n_terms = len(self.param_names) // 2

    @property
    def param_pattern(self) -> np.ndarray:
        """``x'`` depends on the a_ij only, ``y'`` on the b_ij only (eq 60)."""
        n = self.n_terms
        pat = np.zeros((2, 2 * n), dtype=bool)
        pat[0, :n] = True
        pat[1, n:] = True
        return pat

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        n = self.n_terms
        a, b = p[..., :n], p[..., n:]
        nd = 2 if second else (1 if jacobians else 0)
        res = monomials(x, self.order, nd)
        m = res[0]
        lead = np.broadcast_shapes(x.shape[:-1], p.shape[:-1])
        per_block = p.ndim == x.ndim and p.ndim >= 2 and p.shape[-2] == 1
        if per_block:
            # one coefficient vector per block of rows (e.g. per frame of stars):
            # F = m @ [a b] and dF/dx = dm @ [a b] are matrix products per block
            ab = np.swapaxes(p[..., 0, :].reshape(p.shape[:-2] + (2, n)), -1, -2)
            y = x + m @ ab
        else:
            y = np.empty(lead + (2,))
            y[..., 0] = x[..., 0] + np.sum(m * a, axis=-1)
            y[..., 1] = x[..., 1] + np.sum(m * b, axis=-1)
        if not jacobians:
            return Evaluation(y=y)
        dm = res[1]  # (..., 2, n)
        if per_block:
            rows = dm.shape[-3]
            d = dm.reshape(dm.shape[:-3] + (2 * rows, n)) @ ab
            d = d.reshape(d.shape[:-2] + (rows, 2, 2))  # [..., c (d/dx_c), o (F_o)]
            dy_dx = np.swapaxes(d, -1, -2).copy()
        else:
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

