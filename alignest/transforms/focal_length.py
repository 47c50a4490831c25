"""Focal length and principal point of a camera, in a priori focal-plane units.

A star list in pixels is turned into focal-plane units with the a priori focal
length ``F`` and centre ``(CX, CY)`` (``--focal-px``, ``--centre``):
``x_fp = (u - CX) / F``. A camera with focal length ``f`` and principal point
``(cx, cy)`` maps the distorted normalized point ``x'`` to ``u = cx + f x'``, that
is, in those units,

    z = (1 + dfocal) x' + (ppx, ppy),   dfocal = f / F - 1,   (ppx, ppy) = (c - C) / F

(square pixels: one focal length for both axes). All zero is the identity.

Derivatives: ``dz/dx' = (1 + dfocal) I``, ``dz/ddfocal = x'``, ``dz/dpp = I``;
``d2z_o/dx'_a ddfocal = delta_oa``, every other second derivative zero.

For stars at infinity the principal point cannot be told from the attitude to
first order (a shift ``F (ppx, ppy)`` is a rotation by ``(-ppx, ppy)`` about the
sensor's y and x axes, eq 20's ``a00``, ``b00`` signature): the calibration holds
``ppx = ppy = 0`` by default. The distortion before this transform is centred on
``x' = 0``, i.e. on the principal point, so unlike a polynomial's centre a
principal point off the a priori one is not absorbed by the attitude:
``--free ppx,ppy`` estimates it (near-redundant with the attitude, but determined;
docs/star_tracker_calibration.md, "Brown-Conrady").
"""

from __future__ import annotations

import numpy as np

from .base import Evaluation, Transform

__all__ = ["FocalLengthCorrection", "FOCAL_NAMES"]

#: parameter names, in order
FOCAL_NAMES = ("dfocal", "ppx", "ppy")


class FocalLengthCorrection(Transform):
    """``z = (1 + dfocal) x + (ppx, ppy)`` on focal-plane points (module docstring).

    Parameters (in order): ``dfocal`` (relative focal-length correction, ``f / F - 1``,
    dimensionless), ``ppx``, ``ppy`` (principal point minus the a priori centre, in a
    priori focal-plane units, i.e. px / F).
    """

    n_in = 2
    n_out = 2
    param_names = FOCAL_NAMES
    supports_second = True
    rows_reshapable = True
    default_name = "camera"

    @property
    def param_pattern(self) -> np.ndarray:
        """``z_x`` does not depend on ``ppy``, nor ``z_y`` on ``ppx``."""
        return np.array([[True, True, False], [True, False, True]])

    @property
    def input_pattern(self) -> np.ndarray:
        return np.eye(2, dtype=bool)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = np.broadcast_shapes(x.shape[:-1], p.shape[:-1])
        s = 1.0 + p[..., 0]
        y = np.empty(lead + (2,))
        y[..., 0] = s * x[..., 0] + p[..., 1]
        y[..., 1] = s * x[..., 1] + p[..., 2]
        if not jacobians:
            return Evaluation(y=y)
        sb = np.broadcast_to(s, lead)
        dy_dx = np.zeros(lead + (2, 2))
        dy_dx[..., 0, 0] = sb
        dy_dx[..., 1, 1] = sb
        dy_dp = np.zeros(lead + (2, 3))
        dy_dp[..., 0, 0] = np.broadcast_to(x[..., 0], lead)
        dy_dp[..., 1, 0] = np.broadcast_to(x[..., 1], lead)
        dy_dp[..., 0, 1] = 1.0
        dy_dp[..., 1, 2] = 1.0
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        hxp = np.zeros(lead + (2, 2, 3))
        hxp[..., 0, 0, 0] = 1.0
        hxp[..., 1, 1, 0] = 1.0
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=np.zeros(lead + (2, 2, 2)),
                          d2y_dxdp=hxp, d2y_dp2=np.zeros(lead + (2, 3, 3)))

    def __repr__(self) -> str:
        return "FocalLengthCorrection(dfocal, ppx, ppy)"
