"""Sky background and noise of a star image, with photutils ``Background2D``.

The image is divided into boxes of ``box_size`` pixels (default 64); in each,
photutils computes the sigma-clipped background (the SExtractor estimator,
``2.5 median - 1.5 mean`` of the pixels left after 3-sigma clipping, which is
robust to the stars in the box) and its noise (the standard deviation of the
same pixels; the clipping trims a Gaussian's tails, so it is about 1.5 % low).
Pixels at or above the saturation level are masked. Boxes with more than half
of their pixels masked (the mask, clipped pixels, padding at the edges) are
left out and filled by photutils from their neighbours. The box values are
interpolated bilinearly between box centres (constant beyond the outermost
centres) to every pixel. They are not median-filtered across boxes: on a
vignetted sky that filter pulls the edge and corner boxes towards the middle
(by a noise sigma at the corners of a sky that changes by one sigma per box),
and the corners are where a camera's distortion shows; sigma clipping already
keeps stars out of the box statistics.

A sky of few counts (an 8-bit image of a dark sky, a Poisson sky of a fraction of an
ADU per pixel: more than half of the pixels at one value, the data integer multiples
of a quantisation step ``q``): the median of such data is one of its few values (0
for a Poisson sky of mean 0.5 ADU, whose pixels are 0 (61 %), 1 (30 %), 2...) and
3-sigma clipping about it trims the sky's own tail (the values 2 and up: a noise
of 0.47 instead of 0.71 ADU), so that the SExtractor level and its noise are both
wrong and the threshold is set in the noise (3173 detections for 60 stars). There
the level is the mean and the noise the standard deviation of the clipped pixels
(photutils ``MeanBackground``, ``StdBackgroundRMS``), clipped about their mean at 3
times their standard deviation but never nearer than ``3 q`` (:func:`_floored_std`):
the sky's values ``0 .. 3 q`` above the mean are kept, a star's brighter pixels
clipped (the mean of a Poisson sky of 0.5 ADU 0.4986 and its noise 0.70 ADU).

Speed: the statistics are taken on a lattice of every ``step``-th pixel of
every ``step``-th row, ``step = box_size // 32`` (2 for the default boxes of
64 px: 1024 pixels per box, which give the background to 0.06 and the noise to
2 % of the noise, against 0.125 and 5 % with ``step`` 4): the background and
the noise of independent pixels are the same on that lattice, and the
estimate is ``step^2`` times faster (21 ms instead of 69 ms for a 1024 x 768
image). Only the lattice is converted to float64 (photutils takes its
nan-ignoring statistics from bottleneck, a dependency for this, when the data
are float64: the box medians and standard deviations 2-4 times faster than
NumPy's). The full-resolution maps are float32 and interpolated band by band
(:func:`_upsample`; photutils's own spline zoom to full resolution costs
several times more than everything else here).
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np

from ._locks import WARNING_FILTERS
from ._workspace import Workspace, scratch
from .constant_area import fill_noiseless_boxes

__all__ = ["Background", "estimate_background", "few_counts_step", "DEFAULT_BOX_SIZE"]

DEFAULT_BOX_SIZE = 64
"""Background box size (px)."""

LATTICE_DIVISOR = 32
"""The statistics lattice step is the box size over this (2 px for 64-px boxes)."""

_MIN_BOX = 8


@dataclass(frozen=True, eq=False)
class Background:
    """Background and noise of an image.

    Attributes
    ----------
    level : ndarray of float32, shape (height, width)
        Background at every pixel (the image's units, ADU).
    noise : ndarray of float32, shape (height, width)
        Standard deviation of the background pixels (ADU).
    level_boxes, noise_boxes : ndarray, shape (ny, nx)
        The box values.
    box_size : int
        Box size used (px).
    few_counts_step : float or None
        The quantisation step ``q`` (ADU) of a sky of few counts, whose level and
        noise are the clipped mean and standard deviation (module docstring);
        None for other images.
    """

    level: np.ndarray
    noise: np.ndarray
    level_boxes: np.ndarray
    noise_boxes: np.ndarray
    box_size: int
    few_counts_step: float | None = None

    @property
    def median_level(self) -> float:
        """Median background of the boxes (ADU)."""
        return float(np.median(self.level_boxes))

    @property
    def median_noise(self) -> float:
        """Median noise of the boxes (ADU)."""
        return float(np.median(self.noise_boxes))


def quantisation_step(values: np.ndarray) -> float | None:
    """The step ``q`` of which all ``values`` (finite) are integer multiples above their
    minimum (the greatest common divisor of the differences of the distinct values; 1
    for an 8-bit image, 16 for 12-bit samples scaled to 16 bits), or None when they
    are not integers or take a single value."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0 or not np.all(v == np.round(v)):
        return None
    u = np.unique(v)
    if u.size < 2:
        return None
    return float(np.gcd.reduce((u[1:] - u[0]).astype(np.int64)))


_FEW_COUNTS_SAMPLE = 20000


def few_counts_step(values: np.ndarray, mask: np.ndarray | None = None) -> float | None:
    """The quantisation step ``q`` of ``values`` if they are a sky of few counts (module
    docstring: more than half of the unmasked values equal their median, the values
    integer multiples of ``q``), else None."""
    v = np.asarray(values).ravel()
    stride = max(1, v.size // _FEW_COUNTS_SAMPLE)  # the test on a sample: 0.7 ms per ESA image
    v = v[::stride]
    if mask is not None:
        v = v[~np.asarray(mask, dtype=bool).ravel()[::stride]]
    v = v[np.isfinite(v)]
    if v.size == 0 or np.count_nonzero(v == np.median(v)) <= 0.5 * v.size:
        return None
    return quantisation_step(v)


def _floored_std(data, axis=None, *, floor: float = 1.0):
    """The standard deviation of ``data`` ignoring nan (along ``axis``), at least
    ``floor``: the clipping scale of a sky of few counts (module docstring)."""
    return np.maximum(np.nanstd(data, axis=axis), floor)


def _box_size(shape: tuple[int, int], box_size: int | None) -> int:
    """The requested box size, or the default reduced to a quarter of the smaller side."""
    if box_size is not None:
        return int(box_size)
    return int(max(_MIN_BOX, min(DEFAULT_BOX_SIZE, min(shape) // 4)))


def _interpolation(n: int, n_boxes: int, box: int, step: int):
    """Bilinear interpolation from box centres to the ``n`` full-resolution pixels,
    for boxes of ``box`` pixels of a lattice of every ``step``-th pixel: for each
    pixel the lower box ``k`` (int, shape (n,)) and the weight ``t`` of box ``k + 1``
    (float32, shape (n,); constant beyond the outermost centres)."""
    if n_boxes == 1:
        return np.zeros(n, dtype=np.intp), np.zeros(n, dtype=np.float32)
    centres = np.minimum(((np.arange(n_boxes) + 0.5) * box - 0.5) * step, n - 1.0)
    pos = np.clip(np.arange(n, dtype=float), centres[0], centres[-1])
    k = np.clip(np.searchsorted(centres, pos, side="right") - 1, 0, n_boxes - 2)
    t = (pos - centres[k]) / (centres[k + 1] - centres[k])
    return k.astype(np.intp), t.astype(np.float32)


def _upsample(mesh: np.ndarray, rows, cols, out: np.ndarray | None = None) -> np.ndarray:
    """The ``(ny, nx)`` box values at every pixel (float32): along the columns first,
    on the few box rows, then along the rows, one band of rows between two box
    centres at a time, written straight into the output (``a + t (b - a)``, an outer
    product per band). Every full-size temporary array costs a page fault per 4 kB
    page when it is first written (5 ms for a 1024 x 768 float32 map on the shared
    machine, against 0.3 ms to write memory already mapped): a gather along the
    last axis and the temporaries of ``a (1 - t) + b t`` took 8 ms per map, this
    about 1 ms."""
    kr, tr = rows
    kc, tc = cols
    m = mesh.astype(np.float32)
    if m.shape[1] == 1:
        across = np.repeat(m, kc.size, axis=1)
    else:
        across = m[:, kc] + tc * (m[:, kc + 1] - m[:, kc])  # (ny, width)
    if out is None:
        out = np.empty((kr.size, kc.size), dtype=np.float32)
    if m.shape[0] == 1:
        out[:] = across[0]
        return out
    step = np.diff(across, axis=0)
    bounds = np.flatnonzero(np.diff(kr)) + 1
    for lo, hi in zip(np.concatenate([[0], bounds]), np.concatenate([bounds, [kr.size]]),
                      strict=True):
        k = kr[lo]
        band = out[lo:hi]
        np.multiply.outer(tr[lo:hi], step[k], out=band)
        band += across[k]
    return out


def estimate_background(data: np.ndarray, *, box_size: int | None = None,
                        mask: np.ndarray | None = None,
                        lattice_step: int | None = None,
                        workspace: Workspace | None = None) -> Background:
    """Background and noise of ``data`` (see the module docstring).

    Parameters
    ----------
    data : ndarray, shape (height, width)
        The image (ADU).
    box_size : int, optional
        Box side (px); default 64, or a quarter of the smaller image side if
        that is less (at least 8).
    mask : ndarray of bool, shape (height, width), optional
        Pixels to leave out (saturated...).
    lattice_step : int, optional
        Statistics from every ``lattice_step``-th pixel and row (default
        ``box_size // LATTICE_DIVISOR``, at least 1).
    workspace : Workspace, optional
        Scratch memory for the two full-size maps (:mod:`._workspace`); the
        returned maps are then that memory, valid until the workspace's next use.

    Returns
    -------
    Background
    """
    from astropy.stats import SigmaClip
    from photutils.background import (
        Background2D,
        MeanBackground,
        SExtractorBackground,
        StdBackgroundRMS,
    )

    data = np.asarray(data)
    h, w = data.shape
    box = _box_size(data.shape, box_size)
    box = max(1, min(box, h, w))
    step = max(1, int(lattice_step) if lattice_step else box // LATTICE_DIVISOR)
    # only the lattice as float64 (photutils's statistics use bottleneck on float64)
    sub = np.asarray(data[::step, ::step], dtype=float)
    sub_mask = None if mask is None else np.asarray(mask, dtype=bool)[::step, ::step]
    step_q = few_counts_step(sub, sub_mask)
    if step_q is None:
        clip, estimator = SigmaClip(sigma=3.0, maxiters=10), SExtractorBackground()
    else:  # a sky of few counts: mean and standard deviation (module docstring)
        clip = SigmaClip(sigma=3.0, maxiters=10, cenfunc="mean",
                         stdfunc=functools.partial(_floored_std, floor=step_q))
        estimator = MeanBackground()
    sub_box = max(1, box // step)
    # boxes that tile the lattice with little padding (photutils pads the top and right)
    hs, ws = sub.shape
    ny, nx = max(1, round(hs / sub_box)), max(1, round(ws / sub_box))
    by, bx = -(-hs // ny), -(-ws // nx)
    # photutils (and this) change the process's warning filters while it runs
    # (catch_warnings): one thread at a time (:mod:`._locks`)
    with WARNING_FILTERS, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # photutils warns about boxes it had to drop
        bkg = Background2D(sub, (by, bx), mask=sub_mask, filter_size=1, exclude_percentile=50.0,
                           sigma_clip=clip, bkg_estimator=estimator,
                           bkg_rms_estimator=StdBackgroundRMS())
        level_mesh = np.asarray(bkg.background_mesh, dtype=float)
        noise_mesh = np.asarray(bkg.background_rms_mesh, dtype=float)
    # a box without noise (a constant area that is under half of it) takes its nearest
    # noisy box's noise (:mod:`.constant_area`)
    noise_mesh = fill_noiseless_boxes(noise_mesh)
    rows = _interpolation(h, level_mesh.shape[0], by, step)
    cols = _interpolation(w, level_mesh.shape[1], bx, step)
    level = _upsample(level_mesh, rows, cols,
                      out=scratch(workspace, "background.level", (h, w), np.float32))
    noise = _upsample(noise_mesh, rows, cols,
                      out=scratch(workspace, "background.noise", (h, w), np.float32))
    return Background(level=level, noise=noise, level_boxes=level_mesh,
                      noise_boxes=noise_mesh, box_size=box, few_counts_step=step_q)
