"""Random star directions in a square field of view.

Two distributions (the ``[sensor] star_distribution`` of a scenario):

``uniform-angle`` (default)
    The two field angles ``alpha = atan(x)`` and ``beta = atan(y)`` are uniform in
    ``[-fov/2, fov/2]``: ``x = tan(alpha)``, ``y = tan(beta)``.
``uniform-focal-plane``
    ``x`` and ``y`` uniform in ``[-tan(fov/2), tan(fov/2)]``.

Both fill the same square of the focal plane; they differ in how densely they
populate its edges. Randomness comes only from the ``numpy.random.Generator``
passed in.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .._validation import check_fov_deg
from ..errors import InputError

__all__ = ["sample_focal_plane", "STAR_DISTRIBUTIONS", "field_half_width"]

STAR_DISTRIBUTIONS = ("uniform-angle", "uniform-focal-plane")
Distribution = Literal["uniform-angle", "uniform-focal-plane"]


def field_half_width(fov_deg: float) -> float:
    """Half-width of the square field in focal-plane units, ``tan(fov/2)``."""
    return float(np.tan(np.radians(check_fov_deg(fov_deg)) / 2.0))


def sample_focal_plane(
    rng: np.random.Generator,
    n_stars: int,
    fov_deg: float,
    distribution: Distribution = "uniform-angle",
    size: tuple[int, ...] = (),
) -> np.ndarray:
    """Focal-plane points of random stars.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_stars : int
        Stars per frame (>= 1).
    fov_deg : float
        Full width of the square field, degrees, in (0, 180).
    distribution : {"uniform-angle", "uniform-focal-plane"}
    size : tuple of int
        Leading shape (experiments, frames, ...).

    Returns
    -------
    ndarray, shape (*size, n_stars, 2)
        Specific focal-plane coordinates (dimensionless).
    """
    half = np.radians(check_fov_deg(fov_deg)) / 2.0
    if isinstance(n_stars, bool) or not isinstance(n_stars, int | np.integer) or n_stars < 1:
        raise InputError(f"n_stars must be a positive integer, got {n_stars!r}")
    shape = tuple(size) + (int(n_stars), 2)
    if distribution == "uniform-angle":
        return np.tan(rng.uniform(-half, half, size=shape))
    if distribution == "uniform-focal-plane":
        t = np.tan(half)
        return rng.uniform(-t, t, size=shape)
    raise InputError(f"star_distribution must be one of {STAR_DISTRIBUTIONS}, got {distribution!r}")
