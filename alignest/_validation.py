"""Small input checks shared by the public functions (private module)."""

from __future__ import annotations

import numpy as np

from .errors import InputError


def as_finite_array(value, name: str, *, last_dim: int | None = None, dtype=float) -> np.ndarray:
    """Return ``value`` as a float array, raising :class:`InputError` if it is non-finite.

    Parameters
    ----------
    value : array_like
        The argument to check.
    name : str
        Argument name used in the error message.
    last_dim : int, optional
        Required size of the last axis.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be numeric, got {value!r}") from exc
    if last_dim is not None and (arr.ndim == 0 or arr.shape[-1] != last_dim):
        raise InputError(
            f"{name} must have last axis of length {last_dim}, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))
        first = tuple(int(i) for i in bad[0]) if bad.size else ()
        raise InputError(
            f"{name} contains {len(bad)} non-finite value(s); first at index {first}: "
            f"{arr[first] if first else arr!r}"
        )
    return arr


def check_order(order, name: str = "order", maximum: int = 9) -> int:
    """Check a polynomial order: an integer in [0, maximum]."""
    if isinstance(order, bool) or not isinstance(order, int | np.integer):
        raise InputError(f"{name} must be an integer, got {order!r}")
    order = int(order)
    if order < 0:
        raise InputError(f"{name} must be >= 0, got {order}")
    if order > maximum:
        raise InputError(
            f"{name} = {order} exceeds the maximum {maximum}: coefficient names a_ij with "
            "two-digit indices would be ambiguous"
        )
    return order


def check_fov_deg(fov_deg, name: str = "fov_deg") -> float:
    """Check a full field-of-view width in degrees: finite, in (0, 180)."""
    try:
        fov = float(fov_deg)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {fov_deg!r}") from exc
    if not np.isfinite(fov) or fov <= 0.0 or fov >= 180.0:
        raise InputError(
            f"{name} must be in (0, 180) degrees (a focal plane sees less than a "
            f"hemisphere), got {fov_deg!r}"
        )
    return fov
