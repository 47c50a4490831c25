"""Finding star candidates: matched filter, threshold, connected components, cuts.

1. The background is subtracted and the result smoothed with a Gaussian of
   ``filter_sigma`` px (default 1; the kernel reaches 3 sigma, edges
   replicated; OpenCV's ``sepFilter2D``): the matched filter of a star image
   about that wide, which raises a faint star's signal-to-noise ratio about
   two-fold before thresholding.
2. A pixel is *above threshold* when the filtered value exceeds
   ``threshold_sigma`` times the noise of the filtered image there (the
   background noise times ``sqrt(sum k^2)`` of the filter kernel ``k``, the
   noise of filtered independent pixels): ``threshold_sigma`` is the
   detection signal-to-noise ratio in the filtered image.
3. Above-threshold pixels are grouped into connected components (8-connected,
   OpenCV's ``connectedComponents``); each is one candidate, at its filtered
   maximum. The per-component sums (pixel counts, moments, saturated pixels)
   run over the above-threshold pixels alone.

   Speed: OpenCV's filter and labelling take 1-2 ms for a 1024 x 768 image,
   ``scipy.ndimage``'s ``gaussian_filter`` and ``label`` 13 and 7 ms (the same
   results: the same kernel and boundary, the same components).
4. Cuts, each counted under its name in :attr:`Detections.rejected`:

   ``too_small``
       fewer than ``min_pixels`` pixels (default 3);
   ``too_large``
       more than ``max_pixels`` (default 2000: a trail, a planet's glare, the
       Moon);
   ``elongated``
       the ratio of the axes of the component's second moments (weighted by
       the filtered values) exceeds ``max_elongation`` (default 3: trails,
       streaks);
   ``hot_pixel``
       the peak pixel stands alone: sharpness ``(peak - mean of its 8
       neighbours) / peak`` (background subtracted, unfiltered) above
       ``max_sharpness`` (default 0.9; a star image of 0.5 px standard
       deviation scores about 0.75, one of 1 px about 0.45).

   Components with a pixel at or above the image's saturation level are kept
   and marked :attr:`Detections.saturated`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._workspace import scratch

__all__ = ["Detections", "detect_stars", "filter_noise_factor", "expected_noise_peaks",
           "few_counts_threshold", "MIN_THRESHOLD_SIGMA"]

MIN_THRESHOLD_SIGMA = 2.0
"""The lowest detection threshold accepted (sigma): below it thousands of noise peaks
per megapixel pass the size cut (:func:`expected_noise_peaks`: 3,900 at 2 sigma, 180 at
3, 2 at 4)."""


@dataclass(frozen=True, eq=False)
class Detections:
    """Star candidates of one image (the ones that passed the cuts).

    Attributes
    ----------
    labels : ndarray of int32, shape (height, width)
        Component label of every above-threshold pixel (0: background); the
        candidates' components and the rejected ones.
    label : ndarray of int, shape (n,)
        Label of each candidate's component.
    row, col : ndarray of int, shape (n,)
        Pixel of each candidate's filtered maximum.
    npix : ndarray of int, shape (n,)
        Pixels in the component.
    snr : ndarray, shape (n,)
        Filtered peak over the filtered noise.
    saturated : ndarray of bool, shape (n,)
        Whether the component has a pixel at or above the saturation level.
    n_saturated : ndarray of int, shape (n,)
        Its pixels at or above the saturation level.
    n_components : int
        Connected components found above threshold (before the cuts).
    rejected : dict of str to int
        Components removed by each cut.
    """

    labels: np.ndarray
    label: np.ndarray
    row: np.ndarray
    col: np.ndarray
    npix: np.ndarray
    snr: np.ndarray
    saturated: np.ndarray
    n_saturated: np.ndarray
    n_components: int
    rejected: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.label.shape[0])


_TRUNCATE = 3.0  # the filter kernel reaches 3 sigma


def _kernel(filter_sigma: float) -> np.ndarray:
    """The normalised 1-D Gaussian of ``filter_sigma`` px, to 3 sigma (scipy's
    ``gaussian_filter`` kernel with ``truncate=3``)."""
    radius = int(_TRUNCATE * filter_sigma + 0.5)
    x = np.arange(-radius, radius + 1, dtype=float)
    k1 = np.exp(-0.5 * (x / filter_sigma) ** 2)
    return k1 / k1.sum()


def filter_noise_factor(filter_sigma: float) -> float:
    """``sqrt(sum k^2)`` of the normalised Gaussian kernel ``k`` of ``filter_sigma`` px
    (scipy's ``gaussian_filter`` with ``truncate=3``): the noise of independent pixels
    after filtering, per unit noise before. The kernel is separable, ``k = k1 k1^T``,
    so ``sum k^2 = (sum k1^2)^2``."""
    if filter_sigma <= 0:
        return 1.0
    k1 = _kernel(filter_sigma)
    return float(np.sum(k1 * k1))


def expected_noise_peaks(n_pixels: float, threshold_sigma: float, *, filter_sigma: float = 1.0,
                         min_pixels: int = 3) -> float:
    """Expected number of candidates that Gaussian noise alone gives: connected
    components of at least ``min_pixels`` pixels above ``threshold_sigma`` of the
    matched-filtered noise, in an image of ``n_pixels``.

    The filtered noise is a smooth Gaussian random field of unit variance whose
    correlation is a Gaussian of variance ``2 s^2`` (``s = filter_sigma``), so its
    second spectral moment is ``lambda = 1 / (2 s^2)`` per px^2. Above a level
    ``u`` its excursion sets number (the Euler characteristic density; Adler 1981,
    *The Geometry of Random Fields*, thm 6.3.1; Worsley 1996)

        rho(u) = lambda (2 pi)^(-3/2) u exp(-u^2 / 2)   per px^2,

    and their areas are close to exponential with mean ``2 pi / (lambda u^2)``
    (Adler 1981, sec 6.9), so a fraction ``exp(-(m - 1/2) lambda u^2 / (2 pi))``
    covers ``m`` pixels or more (``m - 1/2``: a component of ``m`` pixels covers a
    little less than ``m`` px^2). Measured on 3 Mpx of Gaussian noise (tests/images/
    test_detection.py) for thresholds 1.5-3.5: 14-22 % high with the default 1-px
    filter, 20-41 % high with 0.7 px, 10 % high to 7 % low with 1.5 px at 1.5-3
    sigma; the area law is an asymptotic one and at 3.5-4 sigma with filters of 1.5-2
    px the count is up to 2.4 times the formula's (tens per megapixel). Real
    images whose noise has wider tails than a Gaussian (hot pixels, cosmic rays)
    have more.

    Parameters
    ----------
    n_pixels : float
        Pixels of the image.
    threshold_sigma : float
        Detection threshold ``u`` (sigma of the filtered noise).
    filter_sigma : float
        Matched-filter width (px); an unfiltered image is taken as 0.5 px (the
        correlation a pixel grid still has).
    min_pixels : int
        Smallest component kept.

    Returns
    -------
    float
    """
    u = float(threshold_sigma)
    s = max(float(filter_sigma), 0.5)
    lam = 1.0 / (2.0 * s * s)
    density = lam * (2.0 * np.pi) ** -1.5 * u * np.exp(-0.5 * u * u)
    big = np.exp(-(max(int(min_pixels), 1) - 0.5) * lam * u * u / (2.0 * np.pi))
    return float(n_pixels) * density * float(big)


def few_counts_threshold(threshold_sigma: float, noise_steps: float, *,
                         filter_sigma: float = 1.0) -> float:
    """The threshold (sigma of the filtered noise) at which a sky of few counts gives
    noise peaks as rarely as Gaussian noise does at ``threshold_sigma``.

    A sky whose pixels are a fraction of a count (an 8-bit image of a dark sky) is
    far from Gaussian after the matched filter: the filter sums the counts of about
    ``n = 1 / sum k^2`` pixels (12.6 for the 1-px filter), and two or three counts
    together, a chance of percents per footprint, reach 5 sigma (26 false detections
    for 60 stars on a Poisson sky of 0.05 ADU). The counts in the footprint are taken
    as Poisson of mean ``mu = n (noise / q)^2`` (the variance of the sky in counts of
    the quantisation step ``q``, a Poisson sky's mean); the threshold is the count
    ``c`` that ``mu`` exceeds with the one-sided Gaussian probability of
    ``threshold_sigma``, in sigma: ``(c + 1/2 - mu) / sqrt(mu)`` (``c`` the
    smallest count with ``P(C > c)`` at most that probability, 1/2 for the step
    between counts), never below ``threshold_sigma``. For 5 sigma: 9.9 sigma on a
    Poisson sky of 0.05 ADU per pixel (``mu`` 0.63), 7.7 for 0.15, 6.5 for 0.5; on
    1 Mpx of such skies 1198, 292 and 70 filtered pixels pass 5 sigma, 0, 1 and 1
    this threshold (tests/images/test_detection.py).

    Parameters
    ----------
    threshold_sigma : float
        The Gaussian threshold asked for.
    noise_steps : float
        The sky noise in quantisation steps (``noise / q``).
    filter_sigma : float
        Matched-filter width (px).

    Returns
    -------
    float
    """
    from scipy.stats import norm, poisson

    factor = filter_noise_factor(filter_sigma)
    mu = float(noise_steps) ** 2 / (factor * factor)
    if not mu > 0:
        return float(threshold_sigma)
    c = float(poisson.isf(norm.sf(threshold_sigma), mu))
    return max(float(threshold_sigma), (c + 0.5 - mu) / np.sqrt(mu))


def detect_stars(residual: np.ndarray, noise: np.ndarray, *, threshold_sigma: float = 5.0,
                 saturated_mask: np.ndarray | None = None, filter_sigma: float = 1.0,
                 min_pixels: int = 3, max_pixels: int = 2000, max_elongation: float = 3.0,
                 max_sharpness: float = 0.9, workspace=None) -> Detections:
    """Star candidates in a background-subtracted image (see the module docstring).

    Parameters
    ----------
    residual : ndarray, shape (height, width)
        Image minus background (ADU).
    noise : ndarray, shape (height, width)
        Background noise (ADU).
    threshold_sigma : float
        Detection threshold, in sigma of the filtered noise.
    saturated_mask : ndarray of bool, optional
        Pixels at or above the saturation level.
    filter_sigma, min_pixels, max_pixels, max_elongation, max_sharpness
        See the module docstring.
    workspace : alignest.images._workspace.Workspace, optional
        Scratch memory for the full-size filtered image, mask and labels; the
        returned ``labels`` are then that memory, valid until its next use.

    Returns
    -------
    Detections
    """
    import cv2  # the filter and the labelling; opencv's are 10 times faster than scipy's

    residual = np.ascontiguousarray(residual, dtype=np.float32)
    noise = np.asarray(noise, dtype=np.float32)
    factor = filter_noise_factor(filter_sigma)
    # the filtered image in units of the threshold's noise scale, ``filtered / (threshold
    # x factor)``, so that a pixel is above threshold where it exceeds ``noise``: the
    # scale in the kernel, no full-size temporary beyond the filtered image
    scale = 1.0 / (float(threshold_sigma) * factor)
    if filter_sigma > 0:
        k1 = (_kernel(filter_sigma) * np.sqrt(scale)).astype(np.float32)
        scaled = cv2.sepFilter2D(residual, cv2.CV_32F, k1, k1,
                                 dst=scratch(workspace, "detection.filtered", residual.shape,
                                             np.float32),
                                 borderType=cv2.BORDER_REPLICATE)
    else:
        scaled = residual * np.float32(scale)
    above = np.greater(scaled, noise, out=scratch(workspace, "detection.above", residual.shape,
                                                   np.bool_))
    n_labels, labels = cv2.connectedComponents(
        above.view(np.uint8), scratch(workspace, "detection.labels", residual.shape, np.int32),
        connectivity=8, ltype=cv2.CV_32S)
    n = int(n_labels) - 1
    rejected = {"too_small": 0, "too_large": 0, "elongated": 0, "hot_pixel": 0}
    empty = np.zeros(0, dtype=np.int64)
    if n == 0:
        return Detections(labels=labels, label=empty, row=empty, col=empty, npix=empty,
                          snr=np.zeros(0), saturated=np.zeros(0, dtype=bool),
                          n_saturated=empty, n_components=0, rejected=rejected)
    # every per-component sum below runs over the above-threshold pixels alone
    where_on = np.flatnonzero(above)
    lab_on = labels.ravel()[where_on]
    npix = np.bincount(lab_on, minlength=n + 1)[1:]
    # peak of the filtered image in each component: the first pixel of each label
    # once the component pixels are sorted by label, then by decreasing value
    index = np.arange(1, n + 1)
    h, w = residual.shape
    filtered_on = scaled.ravel()[where_on].astype(float) / scale  # the filtered values
    values_on = filtered_on / (noise.ravel()[where_on] * factor)  # their S/N
    by_label = np.lexsort((-values_on, lab_on))
    first = np.concatenate([[0], np.cumsum(npix)[:-1]])
    pr, pc = np.divmod(where_on[by_label[first]], w)
    snr = values_on[by_label[first]].astype(float)
    # second moments weighted by the filtered signal
    rows, cols = np.divmod(where_on, w)
    wt = np.maximum(filtered_on, 0.0)
    sw = np.bincount(lab_on, wt, minlength=n + 1)[1:]
    sw = np.where(sw > 0, sw, 1.0)
    mr = np.bincount(lab_on, wt * rows, minlength=n + 1)[1:] / sw
    mc = np.bincount(lab_on, wt * cols, minlength=n + 1)[1:] / sw
    dr, dc = rows - mr[lab_on - 1], cols - mc[lab_on - 1]
    crr = np.bincount(lab_on, wt * dr * dr, minlength=n + 1)[1:] / sw
    ccc = np.bincount(lab_on, wt * dc * dc, minlength=n + 1)[1:] / sw
    crc = np.bincount(lab_on, wt * dr * dc, minlength=n + 1)[1:] / sw
    tr, det = crr + ccc, crr * ccc - crc * crc
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    l1, l2 = tr / 2 + disc, np.maximum(tr / 2 - disc, 1e-12)
    elongation = np.sqrt(l1 / l2)
    # sharpness of the unfiltered peak pixel (the brightest unfiltered pixel near the peak)
    nb = np.stack([residual[np.clip(pr + di, 0, h - 1), np.clip(pc + dj, 0, w - 1)]
                   for di in (-1, 0, 1) for dj in (-1, 0, 1)]).astype(float)
    centre = nb[4]
    neighbours = (nb.sum(axis=0) - centre) / 8.0
    sharp = np.where(centre > 0, (centre - neighbours) / np.where(centre > 0, centre, 1.0), 0.0)
    if saturated_mask is not None:
        n_sat = np.bincount(lab_on, np.asarray(saturated_mask).ravel()[where_on],
                            minlength=n + 1)[1:].astype(np.int64)
    else:
        n_sat = np.zeros(n, dtype=np.int64)
    sat = n_sat > 0
    keep = np.ones(n, dtype=bool)
    cuts = (
        ("too_small", npix < min_pixels),
        ("too_large", npix > max_pixels),
        ("elongated", (elongation > max_elongation) & ~sat),
        ("hot_pixel", (sharp > max_sharpness) & ~sat),
    )
    for name, bad in cuts:
        bad = bad & keep
        rejected[name] = int(bad.sum())
        keep &= ~bad
    k = np.flatnonzero(keep)
    return Detections(labels=labels, label=index[k], row=pr[k], col=pc[k], npix=npix[k],
                      snr=snr[k], saturated=sat[k], n_saturated=n_sat[k], n_components=int(n),
                      rejected=rejected)
