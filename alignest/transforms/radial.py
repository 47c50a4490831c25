"""Radial distortion U7 about the optical centre (Eichstädt 2016, eqs 87-97, section 3.8).

With the offset from the optical centre ``d = (x - p6, y - p7)`` and ``r = |d|``
(eq 88),

    U7(x, y) = d f(r) + (p6, p7),     f(r) = 1 + sum_i k_i r^i            (eq 87)

where ``p8,0 = 1`` is fixed (not a parameter) and the ``k_i = p8,i`` are the
coefficients of the chosen powers ``i >= 1``. Two forms:

* **Taylor** (section 3.7): any powers ``i >= 1``; parameters named ``p8_i``.
* **Brown-Conrady** (section 3.8): even powers only; ``p8,2`` is named ``K1``
  (px^-2), ``p8,4`` ``K2`` (px^-4), ``p8,6`` ``K3``...

The optical centre parameters have the **same public names** ``p6``, ``p7`` as in
:class:`~alignest.transforms.pinhole.Pinhole`, so a
:class:`~alignest.transforms.base.Chain` holding both shares them.

Derivatives
-----------
With ``g(r) = f'(r) / r = sum i k_i r^(i-2)`` and
``h(r) = g'(r) / r = sum i (i-2) k_i r^(i-4)``:

* ``dU_a/dx_b = delta_ab f + d_a d_b g`` (eqs 93-94);
* ``dU/dp6, dU/dp7 = I - dU/dx`` (eqs 91-92);
* ``dU_a/dk_i = d_a r^i`` (eq 90);
* ``d2U_a/dx_b dx_c = g (delta_ab d_c + delta_ac d_b + delta_bc d_a) + h d_a d_b d_c``;
* the centre enters only through ``d``, so ``d2U/dx dc = -d2U/dx2`` and
  ``d2U/dc2 = +d2U/dx2`` (``c = (p6, p7)``);
* ``d2U_a/dx_b dk_i = delta_ab r^i + d_a d_b i r^(i-2)`` and
  ``d2U_a/dc_b dk_i = -(delta_ab r^i + d_a d_b i r^(i-2))`` (eqs 96-97);
* ``d2U/dk dk = 0`` (U7 is linear in the coefficients).

At ``r = 0`` (the point on the optical centre) every term with a negative power of
``r`` is set to zero. For ``i >= 2`` this is the exact limit (each such term is
multiplied by enough components of ``d``). For ``i = 1`` it is the paper's rule
(section 3.7.2): the first derivatives of ``d r`` are zero at ``r = 0`` (the
exact value), and its second derivatives, which do not exist there, are set to
zero. For even powers (Brown-Conrady) U7 is a polynomial and every derivative is
exact at ``r = 0``; no NaN appears anywhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from ..errors import InputError
from ._perpoint import lead_shape
from .base import Evaluation, Transform

__all__ = ["RadialDistortion"]

Form = Literal["taylor", "brown"]


def _powers_of(r: np.ndarray, exps: np.ndarray) -> np.ndarray:
    """``r[..., None] ** exps`` with 0 where ``r == 0`` and the exponent is negative."""
    zero = r == 0.0
    rs = np.where(zero, 1.0, r)[..., None]
    out = rs ** exps
    out = np.where(zero[..., None], np.where(exps == 0, 1.0, 0.0), out)
    return out


class RadialDistortion(Transform):
    """Radial distortion U7 about the optical centre (eqs 87-97).

    Parameters
    ----------
    powers : sequence of int
        The powers ``i >= 1`` of ``r`` with a free coefficient, strictly increasing.
        Default ``(2, 4)``.
    form : {"brown", "taylor"}
        ``"brown"``: even powers only, coefficients named ``K1`` (i = 2), ``K2``
        (i = 4), ...; ``"taylor"``: any powers, named ``p8_1``, ``p8_2``, ...

    Notes
    -----
    Parameters, in order: ``p6``, ``p7`` (optical centre, px), then one coefficient
    per power (units px^-i). Input and output: CCD pixel positions (px).
    """

    n_in = 2
    n_out = 2
    supports_second = True
    default_name = "radial"

    def __init__(self, powers: Sequence[int] = (2, 4), form: Form = "brown"):
        if form not in ("brown", "taylor"):
            raise InputError(f"form must be 'brown' or 'taylor', got {form!r}")
        pw = tuple(powers)
        for i in pw:
            if isinstance(i, bool) or not isinstance(i, int | np.integer) or i < 1:
                raise InputError(
                    f"powers must be integers >= 1 (p8,0 = 1 is fixed), got {list(pw)}"
                )
        pw = tuple(int(i) for i in pw)
        if any(b <= a for a, b in zip(pw[:-1], pw[1:], strict=False)):
            raise InputError(f"powers must be strictly increasing, got {list(pw)}")
        if form == "brown":
            odd = [i for i in pw if i % 2]
            if odd:
                raise InputError(
                    f"the Brown-Conrady form (Eichstädt section 3.8) allows even powers only; "
                    f"got odd power(s) {odd}"
                )
            names = tuple(f"K{i // 2}" for i in pw)
        else:
            names = tuple(f"p8_{i}" for i in pw)
        self.form = form
        self.powers = pw
        self._exps = np.array(pw, dtype=float)
        self.coefficient_names = names
        self.param_names = ("p6", "p7") + names

    @classmethod
    def brown(cls, k2: bool = True) -> RadialDistortion:
        """Brown-Conrady with ``K1`` (r^2) and, if ``k2``, ``K2`` (r^4) (section 3.8)."""
        return cls((2, 4) if k2 else (2,), form="brown")

    @classmethod
    def taylor(cls, powers: Sequence[int]) -> RadialDistortion:
        """General Taylor series with coefficients ``p8_i`` for the given powers (eq 87)."""
        return cls(powers, form="taylor")

    # ---------------------------------------------------------------------------------
    def radial_factor(self, r, coefficients) -> tuple[np.ndarray, np.ndarray]:
        """``f(r) = 1 + sum k_i r^i`` and ``f'(r)``, for the inverse map.

        Parameters
        ----------
        r : ndarray, shape (...)
            Undistorted radius (px).
        coefficients : ndarray, shape (..., n_coefficients)
        """
        r = np.asarray(r, dtype=float)
        k = np.asarray(coefficients, dtype=float)
        e = self._exps
        f = 1.0 + np.sum(k * _powers_of(r, e), axis=-1)
        fp = np.sum(k * e * _powers_of(r, e - 1.0), axis=-1)
        return f, fp

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape(repr(self), x.shape[:-1], p.shape[:-1])
        x = np.broadcast_to(x, lead + (2,))
        p = np.broadcast_to(p, lead + (self.n_params,))
        c = p[..., :2]
        k = p[..., 2:]
        e = self._exps
        d = x - c
        r = np.sqrt(np.sum(d * d, axis=-1))
        ri = _powers_of(r, e)  # r^i, (..., n_k)
        f = 1.0 + np.sum(k * ri, axis=-1)
        y = d * f[..., None] + c
        if not jacobians:
            return Evaluation(y=y)
        nk = len(e)
        eye = np.eye(2)
        ri2 = _powers_of(r, e - 2.0)  # r^(i-2)
        g = np.sum(k * e * ri2, axis=-1)
        dd = d[..., :, None] * d[..., None, :]  # d_a d_b
        jd = eye * f[..., None, None] + dd * g[..., None, None]  # dU/dx
        dy_dp = np.empty(lead + (2, 2 + nk))
        dy_dp[..., :, :2] = eye - jd
        dy_dp[..., :, 2:] = d[..., :, None] * ri[..., None, :]
        if not second:
            return Evaluation(y=y, dy_dx=jd, dy_dp=dy_dp)
        h = np.sum(k * e * (e - 2.0) * _powers_of(r, e - 4.0), axis=-1)
        # H[a, b, c] = g (d_ab d_c + d_ac d_b + d_bc d_a) + h d_a d_b d_c
        t = eye[:, :, None] * d[..., None, None, :]
        hxx = (g[..., None, None, None] * (t + np.swapaxes(t, -1, -2)
                                           + np.moveaxis(t, -1, -3))
               + h[..., None, None, None] * dd[..., :, :, None] * d[..., None, None, :])
        # d2U_a / dx_b dk_i = delta_ab r^i + d_a d_b i r^(i-2)
        xk = (eye[:, :, None] * ri[..., None, None, :]
              + dd[..., :, :, None] * (e * ri2)[..., None, None, :])
        d2y_dxdp = np.empty(lead + (2, 2, 2 + nk))
        d2y_dxdp[..., :2] = -hxx
        d2y_dxdp[..., 2:] = xk
        d2y_dp2 = np.zeros(lead + (2, 2 + nk, 2 + nk))
        d2y_dp2[..., :2, :2] = hxx
        d2y_dp2[..., :2, 2:] = -xk
        d2y_dp2[..., 2:, :2] = -np.swapaxes(xk, -1, -2)
        return Evaluation(y=y, dy_dx=jd, dy_dp=dy_dp, d2y_dx2=hxx, d2y_dxdp=d2y_dxdp,
                          d2y_dp2=d2y_dp2)

    def __repr__(self) -> str:
        return f"RadialDistortion(form={self.form!r}, powers={list(self.powers)})"
