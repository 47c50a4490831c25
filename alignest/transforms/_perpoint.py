"""Per-point configuration shared by the JunoCam transforms (private module).

Some configuration is not one value for the whole chain but one value per
point: JunoCam's subframe index ``s`` (Eichstädt 2016, eq 72) says in which
framelet a star was recorded. Such a value is an integer array given to the
transform's constructor; at evaluation it **broadcasts against the leading
axes** of the input ``x`` (and of the parameters ``p``), exactly like another
leading axis of ``x``:

* ``x`` of shape ``(n_stars, 3)`` takes ``subframe`` of shape ``(n_stars,)``
  (or a scalar, one subframe for all);
* ``x`` of shape ``(n_experiments, n_stars, 3)`` takes ``subframe`` of shape
  ``(n_stars,)`` (the same stars in every experiment) or
  ``(n_experiments, n_stars)``.

A shape that does not broadcast raises :class:`~alignest.errors.InputError`
naming both shapes.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def as_subframe_index(subframe, name: str = "subframe", n_subframes: int | None = None
                      ) -> np.ndarray:
    """Check a per-point subframe index array: integers ``0 <= s (< n_subframes)``.

    Integer-valued floats are accepted (and converted); anything else raises.

    Returns
    -------
    ndarray of int64
    """
    try:
        arr = np.asarray(subframe)
    except (TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise InputError(f"{name} must be an integer array, got {subframe!r}") from exc
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer)
                                 or np.issubdtype(arr.dtype, np.floating)):
        raise InputError(f"{name} must be an integer array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.floating):
        if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr) | (arr != np.round(arr)))[0])
            raise InputError(f"{name} must hold integers; entry {bad} is {arr[bad]!r}")
        arr = arr.astype(np.int64)
    arr = arr.astype(np.int64, copy=False)
    if np.any(arr < 0):
        bad = tuple(int(i) for i in np.argwhere(arr < 0)[0])
        raise InputError(f"{name} must be >= 0 (subframes count from 0); entry {bad} is "
                         f"{int(arr[bad])}")
    if n_subframes is not None and np.any(arr >= n_subframes):
        bad = tuple(int(i) for i in np.argwhere(arr >= n_subframes)[0])
        raise InputError(f"{name} entry {bad} is {int(arr[bad])}, outside 0..{n_subframes - 1} "
                         f"({n_subframes} subframes)")
    return arr


def lead_shape(name: str, *shapes: tuple[int, ...]) -> tuple[int, ...]:
    """Broadcast leading shapes, raising :class:`InputError` that names ``name``."""
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError:
        raise InputError(
            f"{name}: leading shapes {list(shapes)} of input points, parameters and per-point "
            "configuration do not broadcast"
        ) from None
