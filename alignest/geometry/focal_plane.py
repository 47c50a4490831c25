"""Specific focal-plane coordinates (Shuster & Lopes 1994, eqs 1-7).

A direction ``W = (W1, W2, W3)`` in sensor axes meets the focal plane of a
pin-hole camera at the *specific* (focal-length-free) coordinates

    x = W1 / W3,   y = W2 / W3                                   (eq 6)

and the inverse map is

    W = (x, y, 1) / sqrt(x^2 + y^2 + 1)                           (eq 7).

Only directions in front of the focal plane (``W3 > 0``) have a focal-plane
point. A direction with ``W3 <= 0`` raises :class:`~alignest.errors.BehindSensorError`
or, with ``on_invalid="mask"``, yields NaN and ``valid = False`` for that row:
never a finite wrong point.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .._validation import as_finite_array
from ..errors import BehindSensorError, InputError

__all__ = ["unit_to_focal", "focal_to_unit"]


def unit_to_focal(
    w,
    *,
    on_invalid: Literal["raise", "mask"] = "raise",
    jacobian: bool = True,
    name: str = "w",
):
    """Focal-plane coordinates of directions (eq 6) and the Jacobian d(x, y)/dW.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Directions in sensor axes (need not be unit vectors; eq 6 is scale-free).
    on_invalid : {"raise", "mask"}
        What to do with a direction with ``W3 <= 0``: raise
        :class:`BehindSensorError` naming the first such row, or return NaN for it
        and report it in ``valid``.
    jacobian : bool
        Whether to compute the Jacobian.
    name : str
        Argument name used in error messages.

    Returns
    -------
    xy : ndarray, shape (..., 2)
        Specific focal-plane coordinates (dimensionless, focal-plane units).
    dxy_dw : ndarray, shape (..., 2, 3) or None
        ``[[1/W3, 0, -W1/W3^2], [0, 1/W3, -W2/W3^2]]``.
    valid : ndarray of bool, shape (...)
        ``W3 > 0``.
    """
    w = as_finite_array(w, name, last_dim=3)
    w3 = w[..., 2]
    valid = w3 > 0.0
    if not np.all(valid):
        if on_invalid == "raise":
            idx = tuple(int(i) for i in np.argwhere(~valid)[0])
            raise BehindSensorError(
                f"{name}[{', '.join(map(str, idx))}] = {w[idx].tolist()} has W3 <= 0: "
                "the direction is not in front of the focal plane (Shuster & Lopes eq 6)"
            )
        if on_invalid != "mask":
            raise InputError(f"on_invalid must be 'raise' or 'mask', got {on_invalid!r}")
        w3 = np.where(valid, w3, np.nan)
    inv = 1.0 / w3
    xy = w[..., :2] * inv[..., None]
    if not jacobian:
        return xy, None, valid
    jac = np.zeros(w.shape[:-1] + (2, 3))
    jac[..., 0, 0] = inv
    jac[..., 1, 1] = inv
    jac[..., 0, 2] = -xy[..., 0] * inv
    jac[..., 1, 2] = -xy[..., 1] * inv
    if not np.all(valid):
        jac[~valid] = np.nan
    return xy, jac, valid


def focal_to_unit(xy, *, jacobian: bool = True, name: str = "xy"):
    """Unit vectors of focal-plane points (eq 7) and the Jacobian dW/d(x, y).

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        Specific focal-plane coordinates.
    jacobian : bool
        Whether to compute the Jacobian.
    name : str
        Argument name used in error messages.

    Returns
    -------
    w : ndarray, shape (..., 3)
        ``(x, y, 1) / sqrt(x^2 + y^2 + 1)``; always ``W3 > 0``.
    dw_dxy : ndarray, shape (..., 3, 2) or None
        ``dW/dx = (e_x - W W1) / n``, ``dW/dy = (e_y - W W2) / n`` with
        ``n = sqrt(x^2 + y^2 + 1)``.
    """
    xy = as_finite_array(xy, name, last_dim=2)
    n = np.sqrt(1.0 + np.sum(xy * xy, axis=-1))
    v = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    w = v / n[..., None]
    if not jacobian:
        return w, None
    jac = -w[..., :, None] * w[..., None, :2]
    jac[..., 0, 0] += 1.0
    jac[..., 1, 1] += 1.0
    jac /= n[..., None, None]
    return w, jac
