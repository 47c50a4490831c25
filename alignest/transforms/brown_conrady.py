"""Brown-Conrady lens distortion in OpenCV's form, on normalized (focal-plane) coordinates.

With ``x = X/Z``, ``y = Y/Z`` the normalized coordinates of a direction in camera
axes (the specific focal-plane coordinates of Shuster & Lopes 1994, eq 5) and
``r^2 = x^2 + y^2``, the distorted point is (Brown 1966, Conrady 1919; exactly the
formulas of OpenCV's ``projectPoints`` with five coefficients)::

    L  = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x' = x L + 2 p1 x y + p2 (r^2 + 2 x^2)
    y' = y L + p1 (r^2 + 2 y^2) + 2 p2 x y

``k1, k2, k3`` are the radial and ``p1, p2`` the tangential (decentering)
coefficients, all dimensionless (the coordinates are tangents of angles). The
pixel is ``u = f x' + cx``, ``v = f y' + cy`` -- the focal length and the
principal point are the next stage
(:class:`~alignest.transforms.focal_length.FocalLengthCorrection`). In
Eichstädt's (2016, section 3.8) notation the radial part is U7 with even powers,
there in pixels about the optical centre; here in normalized coordinates, as in
OpenCV, so the coefficients are OpenCV's.

Derivatives
-----------
With ``u = (x, y)``, ``L' = dL/d(r^2) = k1 + 2 k2 r^2 + 3 k3 r^4`` and
``L'' = 2 k2 + 6 k3 r^2``, and the tangential parts
``T_x = 2 p1 x y + p2 (3 x^2 + y^2)``, ``T_y = p1 (x^2 + 3 y^2) + 2 p2 x y``:

* ``dx'_o/du_a = delta_oa L + 2 u_o u_a L' + dT_o/du_a`` with
  ``dT_x/du = (2 p1 y + 6 p2 x, 2 p1 x + 2 p2 y)``,
  ``dT_y/du = (2 p1 x + 2 p2 y, 6 p1 y + 2 p2 x)``;
* ``dx'_o/dk_i = u_o r^(2i)``; ``dx'/dp1 = (2 x y, r^2 + 2 y^2)``,
  ``dx'/dp2 = (r^2 + 2 x^2, 2 x y)``;
* ``d2x'_o/du_a du_b = 2 L' (delta_oa u_b + delta_ob u_a + delta_ab u_o)
  + 4 L'' u_o u_a u_b + d2T_o/du_a du_b`` with the constant Hessians
  ``d2T_x = [[6 p2, 2 p1], [2 p1, 2 p2]]``, ``d2T_y = [[2 p1, 2 p2], [2 p2, 6 p1]]``;
* ``d2x'_o/du_a dk_i = delta_oa r^(2i) + 2 i u_o u_a r^(2i - 2)``;
  ``d2x'/du dp1 = ((2 y, 2 x), (2 x, 6 y))``, ``d2x'/du dp2 = ((6 x, 2 y), (2 y, 2 x))``
  (rows: output x', y'; columns: d/dx, d/dy);
* ``d2x'/dp dp = 0`` (linear in the coefficients).

Every one is checked against finite differences in
``tests/transforms/test_brown_conrady.py``.

The model is a polynomial of total degree 7 in ``(x, y)``:
:func:`brown_conrady_polynomial` gives its coefficients in the Shuster & Lopes
names ``a_ij``, ``b_ij`` (eq 10), so that a Brown-Conrady camera can be written
where the polynomial model is expected (the SIP export).
"""

from __future__ import annotations

import numpy as np

from .base import Evaluation, Transform

__all__ = ["BrownConradyDistortion", "BROWN_CONRADY_NAMES", "brown_conrady_polynomial"]

#: the coefficients, in parameter order (OpenCV's vector is k1, k2, p1, p2, k3)
BROWN_CONRADY_NAMES = ("k1", "k2", "k3", "p1", "p2")


class BrownConradyDistortion(Transform):
    """OpenCV's Brown-Conrady distortion ``(x, y) -> (x', y')`` (module docstring).

    Parameters (in order): ``k1, k2, k3`` (radial), ``p1, p2`` (tangential),
    dimensionless. Input and output: normalized coordinates ``X/Z, Y/Z``. All zero
    is the identity. First and second derivatives are exact.
    """

    n_in = 2
    n_out = 2
    param_names = BROWN_CONRADY_NAMES
    supports_second = True
    rows_reshapable = True
    default_name = "brown_conrady"

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = np.broadcast_shapes(x.shape[:-1], p.shape[:-1])
        u, v = x[..., 0], x[..., 1]
        k1, k2, k3, p1, p2 = (p[..., i] for i in range(5))
        r2 = u * u + v * v
        r4 = r2 * r2
        r6 = r4 * r2
        radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r6
        uv = u * v
        y = np.empty(lead + (2,))
        y[..., 0] = u * radial + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u)
        y[..., 1] = v * radial + p1 * (r2 + 2.0 * v * v) + 2.0 * p2 * uv
        if not jacobians:
            return Evaluation(y=y)
        lp = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4  # dL/d(r^2)
        dy_dx = np.empty(lead + (2, 2))
        dy_dx[..., 0, 0] = radial + 2.0 * u * u * lp + 2.0 * p1 * v + 6.0 * p2 * u
        dy_dx[..., 0, 1] = 2.0 * uv * lp + 2.0 * p1 * u + 2.0 * p2 * v
        dy_dx[..., 1, 0] = 2.0 * uv * lp + 2.0 * p1 * u + 2.0 * p2 * v
        dy_dx[..., 1, 1] = radial + 2.0 * v * v * lp + 6.0 * p1 * v + 2.0 * p2 * u
        dy_dp = np.empty(lead + (2, 5))
        for i, ri in enumerate((r2, r4, r6)):
            dy_dp[..., 0, i] = u * ri
            dy_dp[..., 1, i] = v * ri
        dy_dp[..., 0, 3] = 2.0 * uv
        dy_dp[..., 1, 3] = r2 + 2.0 * v * v
        dy_dp[..., 0, 4] = r2 + 2.0 * u * u
        dy_dp[..., 1, 4] = 2.0 * uv
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        lpp = 2.0 * k2 + 6.0 * k3 * r2  # d2L/d(r^2)^2
        pt = np.stack([u, v], axis=-1)
        pt = np.broadcast_to(pt, lead + (2,))
        eye = np.eye(2)
        # 2 L' (d_oa u_b + d_ob u_a + d_ab u_o) + 4 L'' u_o u_a u_b
        t = eye[:, :, None] * pt[..., None, None, :]  # [o, a, b] = d_oa u_b
        sym = t + np.swapaxes(t, -1, -2) + np.moveaxis(t, -1, -3)
        ppp = pt[..., :, None, None] * pt[..., None, :, None] * pt[..., None, None, :]
        hxx = 2.0 * lp[..., None, None, None] * sym + 4.0 * lpp[..., None, None, None] * ppp
        p1b = np.broadcast_to(p1, lead)
        p2b = np.broadcast_to(p2, lead)
        hxx[..., 0, 0, 0] += 6.0 * p2b
        hxx[..., 0, 0, 1] += 2.0 * p1b
        hxx[..., 0, 1, 0] += 2.0 * p1b
        hxx[..., 0, 1, 1] += 2.0 * p2b
        hxx[..., 1, 0, 0] += 2.0 * p1b
        hxx[..., 1, 0, 1] += 2.0 * p2b
        hxx[..., 1, 1, 0] += 2.0 * p2b
        hxx[..., 1, 1, 1] += 6.0 * p1b
        hxp = np.zeros(lead + (2, 2, 5))
        one = np.ones_like(r2)
        for i, (ri, rlow) in enumerate(((r2, one), (r4, r2), (r6, r4))):
            n = i + 1  # d2(u_o r^(2n))/du_a = d_oa r^(2n) + 2 n u_o u_a r^(2n - 2)
            outer = 2.0 * n * pt[..., :, None] * pt[..., None, :] * rlow[..., None, None]
            hxp[..., :, :, i] = eye * ri[..., None, None] + outer
        uu = np.broadcast_to(u, lead)
        vv = np.broadcast_to(v, lead)
        hxp[..., 0, 0, 3], hxp[..., 0, 1, 3] = 2.0 * vv, 2.0 * uu
        hxp[..., 1, 0, 3], hxp[..., 1, 1, 3] = 2.0 * uu, 6.0 * vv
        hxp[..., 0, 0, 4], hxp[..., 0, 1, 4] = 6.0 * uu, 2.0 * vv
        hxp[..., 1, 0, 4], hxp[..., 1, 1, 4] = 2.0 * vv, 2.0 * uu
        hpp = np.zeros(lead + (2, 5, 5))
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=hxx, d2y_dxdp=hxp,
                          d2y_dp2=hpp)

    def __repr__(self) -> str:
        return "BrownConradyDistortion(k1, k2, k3, p1, p2)"


def brown_conrady_polynomial(k1: float, k2: float, k3: float, p1: float, p2: float,
                             scale: float = 1.0, offset=(0.0, 0.0)) -> dict[str, float]:
    """The polynomial ``z = scale * BC(x) + offset`` in Shuster & Lopes's names (eq 10).

    ``z_x = x + sum a_ij x^i y^j``, ``z_y = y + sum b_ij x^i y^j``, total degree 7.

    Parameters
    ----------
    k1, k2, k3, p1, p2 : float
        The Brown-Conrady coefficients.
    scale : float
        Factor after the distortion (the focal length in units of the a priori one,
        ``1 + dfocal``).
    offset : (float, float)
        Added after the scale (the principal-point offset, focal-plane units).

    Returns
    -------
    dict of str to float
        Every coefficient ``a_ij``, ``b_ij`` with ``i + j <= 7`` (zeros included).
    """
    from ..geometry.monomials import coefficient_names

    a: dict[tuple[int, int], float] = {}
    b: dict[tuple[int, int], float] = {}

    def add(store, i, j, c):
        store[(i, j)] = store.get((i, j), 0.0) + c

    s = float(scale)
    # x L = x (1 + k1 (x^2 + y^2) + k2 (x^2 + y^2)^2 + k3 (x^2 + y^2)^3)
    for n, k in ((0, 1.0), (1, k1), (2, k2), (3, k3)):
        # (x^2 + y^2)^n = sum_m C(n, m) x^(2m) y^(2(n-m))
        for m in range(n + 1):
            c = float(k) * _binomial(n, m) * s
            add(a, 2 * m + 1, 2 * (n - m), c)
            add(b, 2 * m, 2 * (n - m) + 1, c)
    # tangential: x: 2 p1 x y + 3 p2 x^2 + p2 y^2; y: p1 x^2 + 3 p1 y^2 + 2 p2 x y
    add(a, 1, 1, 2.0 * p1 * s)
    add(a, 2, 0, 3.0 * p2 * s)
    add(a, 0, 2, p2 * s)
    add(b, 2, 0, p1 * s)
    add(b, 0, 2, 3.0 * p1 * s)
    add(b, 1, 1, 2.0 * p2 * s)
    # the identity is not a coefficient: z = x + F(x)
    a[(1, 0)] -= 1.0
    b[(0, 1)] -= 1.0
    add(a, 0, 0, float(offset[0]))
    add(b, 0, 0, float(offset[1]))
    out = {}
    for name in coefficient_names(7):
        i, j = int(name[1]), int(name[2])
        out[name] = float((a if name[0] == "a" else b).get((i, j), 0.0))
    return out


def _binomial(n: int, m: int) -> int:
    from math import comb

    return comb(n, m)
