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

__all__ = ["sample_focal_plane", "STAR_DISTRIBUTIONS", "field_half_width",
           "population_expectation"]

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
    ndarray, shape ``(*size, n_stars, 2)``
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


def population_expectation(fun, fov_deg: float, distribution: Distribution = "uniform-angle",
                           nodes: int = 48) -> np.ndarray:
    """Expectation of ``fun(xy)`` over a star distribution, by Gauss-Legendre quadrature.

    The two field axes are independent and identically distributed for both
    distributions, so a tensor-product rule is used: in the field angle
    ``alpha = atan(x)`` for ``uniform-angle`` and in ``x`` for
    ``uniform-focal-plane``, ``nodes`` points per axis. This is the
    *population* expectation (not any frame's sample); it is exact for
    polynomials of degree ``< 2 nodes`` in ``uniform-focal-plane`` and converges
    geometrically for the smooth ``tan`` map of ``uniform-angle``.

    Parameters
    ----------
    fun : callable
        ``fun(xy)`` with ``xy`` of shape ``(m, 2)`` returns an array of shape
        ``(m, ...)``.
    fov_deg : float
        Full width of the square field, degrees.
    distribution : {"uniform-angle", "uniform-focal-plane"}
    nodes : int
        Quadrature points per axis.

    Returns
    -------
    ndarray, shape (...)
    """
    half = np.radians(check_fov_deg(fov_deg)) / 2.0
    u, w = np.polynomial.legendre.leggauss(int(nodes))
    if distribution == "uniform-angle":
        x = np.tan(half * u)
    elif distribution == "uniform-focal-plane":
        x = np.tan(half) * u
    else:
        raise InputError(f"star_distribution must be one of {STAR_DISTRIBUTIONS}, "
                         f"got {distribution!r}")
    w = w / 2.0  # weights of the uniform density on [-1, 1]
    xx, yy = np.meshgrid(x, x, indexing="ij")
    ww = np.outer(w, w).ravel()
    vals = np.asarray(fun(np.stack([xx.ravel(), yy.ravel()], axis=-1)))
    return np.tensordot(ww, vals, axes=(0, 0))
