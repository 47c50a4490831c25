"""Synthetic star images with known truth, for tests and benchmarks.

:func:`render_stars` draws stars of a known point-spread function at known
positions on a known background, adds photon and read noise, and optionally
saturates, quantises and spoils pixels. What it returns is the image and the
truth, so that a test can check that extraction recovers the positions within
their reported uncertainties.

The expected signal of pixel ``(j, i)`` (column, row; pixel centres at integer
coordinates, 0-based, x right, y down, as everywhere in
:mod:`alignest.images`) is

    e(j, i) = b(j, i) + sum_k F_k P_k(j, i),

``b`` the background (ADU), ``F_k`` the flux of star ``k`` (ADU summed over all
pixels) and ``P_k`` its PSF integrated over the pixel: an elliptical Gaussian
of standard deviations ``sigma_x, sigma_y`` along axes turned by ``theta``
(rad, from +x towards +y). With ``theta = 0`` the integral is exact (a product
of two error-function differences); otherwise the density is averaged over
``oversample x oversample`` points in each pixel. Each star is drawn in a box
reaching ``6 sigma`` beyond its centre.

Noise: with ``gain`` (electrons per ADU) the signal in electrons is drawn from
a Poisson distribution (photon noise of sky and stars), then Gaussian read
noise of ``read_noise`` ADU is added. Then, in order: pixels above
``saturation`` are set to it, ``hot_pixels`` are set to their values, and with
an integer ``dtype`` the values are rounded and clipped to its range.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError

__all__ = ["RenderedImage", "render_stars", "star_field_positions"]


@dataclass(frozen=True, eq=False)
class RenderedImage:
    """A synthetic image and its truth.

    Attributes
    ----------
    data : ndarray, shape (height, width)
        The image (``dtype`` as requested, float64 by default).
    expected : ndarray, shape (height, width)
        The noiseless expected signal ``e`` (ADU).
    x, y, flux : ndarray, shape (n,)
        True centres (px) and fluxes (ADU).
    sigma_x, sigma_y, theta : float
        PSF widths (px) and orientation (rad).
    background : ndarray, shape (height, width)
        The background ``b`` (ADU).
    read_noise : float
        Read noise (ADU).
    gain : float or None
        Electrons per ADU (None: no photon noise).
    saturation : float or None
    hot_pixels : ndarray of int, shape (m, 2)
        ``(x, y)`` of the spoilt pixels.
    """

    data: np.ndarray
    expected: np.ndarray
    x: np.ndarray
    y: np.ndarray
    flux: np.ndarray
    sigma_x: float
    sigma_y: float
    theta: float
    background: np.ndarray
    read_noise: float
    gain: float | None
    saturation: float | None
    hot_pixels: np.ndarray


def _integrated_1d(edges_lo: np.ndarray, centre: float, sigma: float) -> np.ndarray:
    from scipy.special import ndtr

    return ndtr((edges_lo + 1.0 - centre) / sigma) - ndtr((edges_lo - centre) / sigma)


def _psf_box(cx: float, cy: float, sx: float, sy: float, theta: float, oversample: int,
             shape: tuple[int, int]):
    """The PSF of one star in its box: ``(rows slice, cols slice, values)``."""
    h, w = shape
    reach = 6.0 * max(sx, sy)
    c0, c1 = max(0, int(np.floor(cx - reach))), min(w, int(np.ceil(cx + reach)) + 1)
    r0, r1 = max(0, int(np.floor(cy - reach))), min(h, int(np.ceil(cy + reach)) + 1)
    if c0 >= c1 or r0 >= r1:
        return None
    cols = np.arange(c0, c1, dtype=float)
    rows = np.arange(r0, r1, dtype=float)
    if theta == 0.0:
        ex = _integrated_1d(cols - 0.5, cx, sx)
        ey = _integrated_1d(rows - 0.5, cy, sy)
        return slice(r0, r1), slice(c0, c1), ey[:, None] * ex[None, :]
    sub = (np.arange(oversample) + 0.5) / oversample - 0.5
    xs = (cols[:, None] + sub[None, :]).ravel()
    ys = (rows[:, None] + sub[None, :]).ravel()
    dx = xs[None, :] - cx
    dy = ys[:, None] - cy
    c, s = np.cos(theta), np.sin(theta)
    u = c * dx + s * dy
    v = -s * dx + c * dy
    dens = np.exp(-0.5 * ((u / sx) ** 2 + (v / sy) ** 2)) / (2 * np.pi * sx * sy)
    dens = dens.reshape(rows.size, oversample, cols.size, oversample).mean(axis=(1, 3))
    return slice(r0, r1), slice(c0, c1), dens


def render_stars(shape: tuple[int, int], x: ArrayLike, y: ArrayLike, flux: ArrayLike, *,
                 sigma: float | tuple[float, float] = 1.0, theta: float = 0.0,
                 background: float | ArrayLike = 100.0, read_noise: float = 5.0,
                 gain: float | None = 1.0, saturation: float | None = None,
                 hot_pixels: ArrayLike | None = None, hot_value: float | None = None,
                 dtype: str | np.dtype | None = None, oversample: int = 8,
                 rng: np.random.Generator | None = None) -> RenderedImage:
    """Render a star image with known truth (see the module docstring).

    Parameters
    ----------
    shape : (height, width)
    x, y : array_like, shape (n,)
        Star centres (px).
    flux : array_like, shape (n,)
        Star fluxes (ADU over all pixels).
    sigma : float or (float, float)
        PSF standard deviation, or ``(sigma_x, sigma_y)`` along its axes (px).
    theta : float
        PSF orientation (rad).
    background : float or array_like of shape ``shape``
        Background (ADU).
    read_noise : float
        Gaussian read noise (ADU), >= 0.
    gain : float or None
        Electrons per ADU for photon noise; None: no photon noise.
    saturation : float, optional
        Largest value a pixel can hold (ADU).
    hot_pixels : array_like of int, shape (m, 2), optional
        ``(x, y)`` of pixels set to ``hot_value``.
    hot_value : float, optional
        Default: ``saturation``, else 10 times the brightest expected pixel.
    dtype : str or dtype, optional
        Output type; integer types are rounded and clipped to their range.
    oversample : int
        Samples per pixel side for a turned PSF.
    rng : numpy.random.Generator, optional
        Source of the noise (default ``numpy.random.default_rng()``).

    Returns
    -------
    RenderedImage
    """
    h, w = (int(shape[0]), int(shape[1]))
    x = np.atleast_1d(np.asarray(x, dtype=float))
    y = np.atleast_1d(np.asarray(y, dtype=float))
    flux = np.broadcast_to(np.asarray(flux, dtype=float), x.shape).copy()
    if y.shape != x.shape:
        raise InputError(f"x and y must have one shape, got {x.shape} and {y.shape}")
    sx, sy = (float(sigma), float(sigma)) if np.ndim(sigma) == 0 else map(float, sigma)
    if not (sx > 0 and sy > 0):
        raise InputError(f"sigma must be > 0, got {sigma!r}")
    if read_noise < 0 or (gain is not None and not gain > 0):
        raise InputError("read_noise must be >= 0 and gain > 0 (or None)")
    rng = np.random.default_rng() if rng is None else rng
    bkg = np.broadcast_to(np.asarray(background, dtype=float), (h, w)).copy()
    expected = bkg.copy()
    for cx, cy, f in zip(x, y, flux, strict=True):
        box = _psf_box(cx, cy, sx, sy, float(theta), int(oversample), (h, w))
        if box is not None:
            rs, cs, vals = box
            expected[rs, cs] += f * vals
    if gain is not None:
        data = rng.poisson(np.maximum(expected, 0.0) * gain).astype(float) / gain
    else:
        data = expected.copy()
    if read_noise > 0:
        data += rng.normal(0.0, read_noise, size=data.shape)
    if saturation is not None:
        np.minimum(data, saturation, out=data)
    hot = np.zeros((0, 2), dtype=np.int64) if hot_pixels is None else \
        np.asarray(hot_pixels, dtype=np.int64).reshape(-1, 2)
    if hot.size:
        value = hot_value if hot_value is not None else (
            saturation if saturation is not None else 10.0 * float(expected.max()))
        data[hot[:, 1], hot[:, 0]] = value
    if dtype is not None:
        dt = np.dtype(dtype)
        if np.issubdtype(dt, np.integer):
            info = np.iinfo(dt)
            data = np.clip(np.rint(data), info.min, info.max).astype(dt)
        else:
            data = data.astype(dt)
    return RenderedImage(data=data, expected=expected, x=x, y=y, flux=flux, sigma_x=sx,
                         sigma_y=sy, theta=float(theta), background=bkg,
                         read_noise=float(read_noise), gain=gain, saturation=saturation,
                         hot_pixels=hot)


def star_field_positions(shape: tuple[int, int], n: int, *, margin: float = 8.0,
                         min_separation: float = 12.0,
                         rng: np.random.Generator | None = None) -> np.ndarray:
    """``(n, 2)`` random star centres ``(x, y)`` (px), at least ``margin`` from the
    edges and ``min_separation`` apart (fewer than ``n`` if the image is too small)."""
    rng = np.random.default_rng() if rng is None else rng
    h, w = shape
    out: list[tuple[float, float]] = []
    for _ in range(50 * n):
        if len(out) == n:
            break
        p = (rng.uniform(margin, w - 1 - margin), rng.uniform(margin, h - 1 - margin))
        if all((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 >= min_separation ** 2 for q in out):
            out.append(p)
    return np.array(out, dtype=float).reshape(-1, 2)
