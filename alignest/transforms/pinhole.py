"""JunoCam pinhole projection U6 (Eichstädt 2016, eqs 78-86).

    U6(x, y, z) = -(p5 / z) (x, y) + (p6, p7),     defined for z < 0      (eq 78)

with the scale factor ``p5`` (focal length in pixels) and the optical centre
``(p6, p7)`` in pixels. The camera looks along ``-z``.

First derivatives (eqs 80-85)::

    dU6/dp5 = -(x, y) / z          dU6/dp6 = (1, 0)       dU6/dp7 = (0, 1)
    dU6/dx  = -(p5 / z) (1, 0)     dU6/dy  = -(p5 / z) (0, 1)
    dU6/dz  = (p5 / z^2) (x, y)

The p5 column of the printed total derivative eq 86 reads ``x/z, y/z``; the
correct entries are ``-x/z, -y/z`` as in eq 80 (tested).

Second derivatives (not in the paper), for the first output ``u = -p5 x / z``
(the second output is the same with ``y`` for ``x``)::

    d2u/dx dz = p5 / z^2           d2u/dz2 = -2 p5 x / z^3
    d2u/dx dp5 = -1 / z            d2u/dz dp5 = x / z^2

all others zero (U6 is linear in p5, p6, p7).
"""

from __future__ import annotations

import numpy as np

from ..errors import BehindSensorError
from ._perpoint import lead_shape
from .base import Evaluation, Transform

__all__ = ["Pinhole"]


def _nan_rows(ev: Evaluation, valid: np.ndarray) -> Evaluation:
    """``ev`` with every block NaN in the rows where ``valid`` is False."""
    out = {}
    for name in ("y", "dy_dx", "dy_dp", "d2y_dx2", "d2y_dxdp", "d2y_dp2"):
        a = getattr(ev, name)
        if a is not None:
            a = a.copy()
            a[~valid] = np.nan
        out[name] = a
    return Evaluation(**out, valid=valid)


class Pinhole(Transform):
    """Pinhole projection U6 (eqs 78-86): ``(x, y, z) -> -(p5/z) (x, y) + (p6, p7)``.

    Parameters (in order): ``p5`` (scale, px per unit tangent), ``p6``, ``p7``
    (optical centre, px). Input: camera-frame direction (any length, ``z < 0``).
    Output: CCD pixel position before distortion.

    Raises
    ------
    BehindSensorError
        For a point with ``z >= 0`` (behind the camera or at infinity in the
        image plane), naming its index and coordinates; with ``on_invalid="mask"``
        such rows are NaN and ``valid`` is False.
    """

    n_in = 3
    n_out = 2
    param_names = ("p5", "p6", "p7")
    supports_second = True
    default_name = "pinhole"

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape("Pinhole", x.shape[:-1], p.shape[:-1])
        x = np.broadcast_to(x, lead + (3,))
        p = np.broadcast_to(p, lead + (3,))
        z = x[..., 2]
        valid = z < 0.0
        if np.all(valid):
            return self._regular(x, p, lead, jacobians, second)
        if on_invalid == "raise":
            idx = tuple(int(i) for i in np.argwhere(~valid)[0])
            n_bad = int(np.count_nonzero(~valid))
            raise BehindSensorError(
                f"pinhole U6 (Eichstädt eq 78) is defined only for z < 0: point {idx} = "
                f"{x[idx].tolist()} has z = {float(z[idx]):.6g} >= 0 ({n_bad} such point(s))"
            )
        # mask: evaluate on a harmless stand-in, then make every block NaN in those rows
        safe = np.where(valid[..., None], x, np.array([0.0, 0.0, -1.0]))
        return _nan_rows(self._regular(safe, p, lead, jacobians, second), valid)

    def _regular(self, x, p, lead, jacobians, second):
        z = x[..., 2]
        p5 = p[..., 0]
        xy = x[..., :2]
        q = -1.0 / z  # > 0
        y = (p5 * q)[..., None] * xy + p[..., 1:3]
        if not jacobians:
            return Evaluation(y=y)
        dy_dx = np.zeros(lead + (2, 3))
        dy_dx[..., 0, 0] = p5 * q
        dy_dx[..., 1, 1] = p5 * q
        dy_dx[..., :, 2] = (p5 * q * q)[..., None] * xy
        dy_dp = np.zeros(lead + (2, 3))
        dy_dp[..., :, 0] = q[..., None] * xy  # -(x, y)/z, eq 80
        dy_dp[..., 0, 1] = 1.0
        dy_dp[..., 1, 2] = 1.0
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        d2y_dx2 = np.zeros(lead + (2, 3, 3))
        d2y_dxdp = np.zeros(lead + (2, 3, 3))
        for o in (0, 1):
            d2y_dx2[..., o, o, 2] = p5 * q * q
            d2y_dx2[..., o, 2, o] = p5 * q * q
            d2y_dx2[..., o, 2, 2] = 2.0 * p5 * q * q * q * xy[..., o]  # -2 p5 x / z^3
            d2y_dxdp[..., o, o, 0] = q
            d2y_dxdp[..., o, 2, 0] = q * q * xy[..., o]
        d2y_dp2 = np.zeros(lead + (2, 3, 3))
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=d2y_dx2, d2y_dxdp=d2y_dxdp,
                          d2y_dp2=d2y_dp2)
