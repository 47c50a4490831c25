"""Projection of directions onto the focal plane (Shuster & Lopes 1994, eq 6)."""

from __future__ import annotations

import numpy as np

from ..errors import BehindSensorError
from ..geometry.collinearity import projection_derivatives
from .base import Evaluation, Transform

__all__ = ["FocalPlaneProjection"]


class FocalPlaneProjection(Transform):
    """``(W1, W2, W3) -> (W1/W3, W2/W3)``, defined for ``W3 > 0`` (eq 6). No parameters.

    A direction with ``W3 <= 0`` raises :class:`BehindSensorError` naming its index,
    or with ``on_invalid="mask"`` becomes NaN with ``valid`` False.
    """

    n_in = 3
    n_out = 2
    param_names = ()
    supports_second = True
    rows_reshapable = True
    default_name = "projection"

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        valid = x[..., 2] > 0.0
        mask = None
        if not np.all(valid):
            if on_invalid == "raise":
                idx = tuple(int(i) for i in np.argwhere(~valid)[0])
                raise BehindSensorError(
                    f"direction {idx} = {x[idx].tolist()} has W3 <= 0: not in front of "
                    "the focal plane (Shuster & Lopes eq 6)"
                )
            x = np.where(valid[..., None], x, np.nan)
            mask = valid
        if second:
            y, d, d2 = projection_derivatives(x, second=True)
        else:
            y, d = projection_derivatives(x)
        if not jacobians:
            return Evaluation(y=y, valid=mask)
        lead = y.shape[:-1]
        dp = np.zeros(lead + (2, 0))
        if not second:
            return Evaluation(y=y, dy_dx=d, dy_dp=dp, valid=mask)
        return Evaluation(y=y, dy_dx=d, dy_dp=dp, d2y_dx2=d2,
                          d2y_dxdp=np.zeros(lead + (2, 3, 0)),
                          d2y_dp2=np.zeros(lead + (2, 0, 0)), valid=mask)
