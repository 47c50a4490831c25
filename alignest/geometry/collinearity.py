"""Focal-plane representation of a linear map: the collinearity equations (eq 15).

For a 3x3 matrix ``R`` (a rotation, or any linear map) acting on the direction
``(x, y, 1)`` of a focal-plane point (Shuster & Lopes 1994, eqs 13-15):

    x' = (R11 x + R12 y + R13) / (R31 x + R32 y + R33)           (eq 15a)
    y' = (R21 x + R22 y + R23) / (R31 x + R32 y + R33)           (eq 15b)

A point whose image direction is not in front of the focal plane
(``R31 x + R32 y + R33 <= 0``) has no image point: it raises
:class:`~alignest.errors.BehindSensorError` (or is masked with NaN).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .._validation import as_finite_array
from ..errors import BehindSensorError, InputError

__all__ = ["collinearity", "projection_derivatives"]


def projection_derivatives(u, *, second: bool = False):
    """First (and second) derivatives of ``(u1/u3, u2/u3)`` with respect to ``u``.

    Parameters
    ----------
    u : ndarray, shape (..., 3)
        Vectors with ``u3 != 0``.

    Returns
    -------
    xy : ndarray, shape (..., 2)
    d : ndarray, shape (..., 2, 3)
    d2 : ndarray, shape (..., 2, 3, 3), only if ``second``
    """
    inv = 1.0 / u[..., 2]
    xy = u[..., :2] * inv[..., None]
    d = np.zeros(u.shape[:-1] + (2, 3))
    d[..., 0, 0] = inv
    d[..., 1, 1] = inv
    d[..., 0, 2] = -xy[..., 0] * inv
    d[..., 1, 2] = -xy[..., 1] * inv
    if not second:
        return xy, d
    inv2 = inv * inv
    d2 = np.zeros(u.shape[:-1] + (2, 3, 3))
    for k in range(2):
        d2[..., k, k, 2] = -inv2
        d2[..., k, 2, k] = -inv2
        d2[..., k, 2, 2] = 2.0 * xy[..., k] * inv2
    return xy, d, d2


def collinearity(
    r,
    xy,
    *,
    on_invalid: Literal["raise", "mask"] = "raise",
    jacobian: bool = False,
):
    """Image of focal-plane points under a 3x3 linear map (eq 15).

    Parameters
    ----------
    r : array_like, shape (..., 3, 3)
        The map (normally a rotation matrix).
    xy : array_like, shape (..., 2)
        Specific focal-plane coordinates; broadcast against ``r``'s leading axes.
    on_invalid : {"raise", "mask"}
        Points mapped behind the focal plane raise or become NaN.
    jacobian : bool
        Also return ``d(x', y')/d(x, y)``, shape (..., 2, 2).

    Returns
    -------
    xy_out : ndarray, shape (..., 2)
    jac : ndarray, shape (..., 2, 2), only if ``jacobian``
    valid : ndarray of bool, shape (...)
    """
    r = as_finite_array(r, "r")
    if r.shape[-2:] != (3, 3):
        raise InputError(f"r must have shape (..., 3, 3), got {r.shape}")
    xy = as_finite_array(xy, "xy", last_dim=2)
    v = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    u = np.einsum("...ij,...j->...i", r, v)
    valid = u[..., 2] > 0.0
    if not np.all(valid):
        if on_invalid == "raise":
            idx = tuple(int(i) for i in np.argwhere(~valid)[0])
            raise BehindSensorError(
                f"point xy[{', '.join(map(str, idx))}] maps behind the focal plane "
                f"(R31 x + R32 y + R33 = {u[idx][2]:.6g} <= 0, eq 15)"
            )
        if on_invalid != "mask":
            raise InputError(f"on_invalid must be 'raise' or 'mask', got {on_invalid!r}")
        u = np.where(valid[..., None], u, np.nan)
    out, d = projection_derivatives(u)
    if not jacobian:
        return out, valid
    rr = np.broadcast_to(r, u.shape[:-1] + (3, 3))
    return out, d @ rr[..., :, :2], valid
