"""Star extraction: from an image to centroids with their covariance.

:func:`extract_stars` runs, on one :class:`~alignest.images.reading.StarImage`:

1. background and noise (:mod:`alignest.images.background`, photutils);
2. candidates (:mod:`alignest.images.detection`: matched filter, threshold,
   connected components, size / elongation / hot-pixel cuts; saturated
   components marked);
3. a window of ``window x window`` pixels (default 9) about each candidate's
   peak, background subtracted, and a batched least-squares fit of a
   pixel-integrated 2-D Gaussian to all of them (:mod:`alignest.images.psf`).
   Pixels left out of a star's fit (weight 0): those outside the image,
   those at or above the saturation level (a saturated star is centred by
   its unsaturated wings: its window is widened by the radius of its
   saturated core, up to 51 px), and those of *other* candidates'
   components (a neighbour does not pull the fit);
4. the noise model of the fit and the covariance (below);
5. cuts on the fit, each counted under its name: ``fit_failed`` (no
   convergence, flux <= 0, singular normal matrix), ``off_centre`` (the
   fitted centre more than 2 px from the candidate's peak: a blend or a
   fit that ran off), ``outside_image`` (the fitted centre beyond the image's
   edge, outside ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``: a star cut by the edge,
   whose centre is not a position on the image), ``hot_pixel`` (a width below
   0.3 px), ``too_wide``
   (a width above a quarter of the window: enlarge ``window``),
   ``elongated`` (width ratio above ``max_elongation``), ``duplicate``
   (within 1.5 px of a brighter star: one star found twice).
6. a warning when the stars kept are wide: the median PSF width of the
   unsaturated ones (``sqrt(sx sy)``) above :data:`DEFOCUS_PSF_SIGMA_PX`
   (2 px) says the image looks defocused, or trailed when the median axis
   ratio is above :data:`TRAIL_AXIS_RATIO` (1.5).

Noise model and covariance
    The variance of pixel ``i`` is ``v_i = n_i^2 + s_i / g``, with ``n_i``
    the background noise there and ``s_i >= 0`` the fitted star signal
    (``model - B``): background noise plus the star's own photon noise, ``g``
    being the gain in electrons per ADU. The fit runs twice. The first,
    weighted by the background noise alone, gives the image's PSF width (the
    median fitted widths of the unsaturated stars with S/N >= 20) and, when
    ``gain`` is not given, an estimate of ``1/g`` (:func:`_gain_terms`,
    :func:`_inverse_gain`): from the unsaturated stars that pass the fit cuts
    and have no other above-threshold component in their window, each star's
    squared residuals against their expected variance under that fit (what the
    fit absorbs counted exactly), combined by a 3-sigma clipped weighted mean
    started at the median, so that a blend or a neighbour does not set the
    noise model of the whole image. The
    second fit, from the first's solution, is weighted by ``1 / v_i`` and
    holds each width to the PSF width with a prior of 0.25 in ``ln s`` (which
    only faint stars feel). Each star's 2 x 2 covariance of ``(x, y)`` is the
    position block of the inverse normal matrix of that fit.

    On rendered images (Gaussian PSF) these covariances are right: the mean of
    ``chi^2 / 2`` of the true errors is 1.00 +- 0.03 with the gain given and
    1.05 with it estimated (the estimated gain within 7 % of the truth on
    average), also with blended pairs of bright stars in the image
    (tests/images/test_extraction.py). They are
    the *formal* covariances: on real images the scatter about a camera model
    is larger (the PSF is not exactly Gaussian, the atmosphere moves stars),
    an error floor for calibration to estimate, not for the extractor to
    guess (docs/images.md gives the figures of the ESA images).

Poor fits (unresolved blends)
    Two stars closer than about 3 px (at a PSF sigma of 0.8 px) are one candidate,
    fitted as one Gaussian: its centre is their light's centroid, 0.1-1.5 px from
    either star, with a formal sigma of 0.01 px. Such a fit is poor: its chi-square
    ``chi2`` (over the window's pixels with the noise model above, plus the width
    prior's two terms; ``dof`` = pixels - 6 + 2) is above ``chi2_p``, the point of
    the chi-square distribution with ``dof`` degrees of freedom that chance exceeds
    with probability ``p`` (:attr:`ExtractionSettings.poor_fit_probability`, default
    1e-3; 0.04-0.13 % of single rendered stars). A poor fit's star is kept (the brightest
    stars of real images are poor fits of a Gaussian, and lost-in-space
    identification needs them: rejecting them left 4 of the 8 ESA images
    unidentified) and marked :attr:`Extraction.poor_fit`, its covariance inflated
    (:func:`_inflated_covariance`) to

        C' = C chi2/dof + diag(sx^2 - px^2, sy^2 - py^2),

    the reduced chi-square scaling of the formal covariance, plus the excess of the
    fitted variances over ``px, py``, the width of single stars of its flux, which
    bounds a blend's centroid offset from its brighter star. A real PSF is not a
    Gaussian: the brightest stars of the ESA images are poor fits without being
    blends, their fitted widths scattered about their image's by 4-17 % (the
    spread of ``ln s``) and 0-18 % wider at the bright end. So ``px, py`` is a
    robust line of ``ln s`` against ``ln flux`` over the image's bright unsaturated
    single stars (:func:`_reference_widths`), and the excess is counted only for a
    star more than 2 spreads above it on either axis (then on both axes). On
    rendered pairs 1.5-3 px apart (flux ratios 1-10) the median of the true errors'
    ``chi^2`` is then 0.1-1.8 (2 expected) instead of 50-19,000; on the ESA images 8
    of the 36 poor fits keep a width term, the sigmas of the 31 held out in the
    leave-one-out are 0.019-0.54 px (median 0.031) instead of 0.019-0.55 (median
    0.26), and their held-out residuals over ``sqrt(sigma^2 + floor^2)`` have
    ``chi^2/dof`` 1.00 instead of 0.49 (per star, median 1.07 instead of 0.04;
    docs/images.md). Saturated stars are not tested.

Saturated stars
    A saturated star is fitted to its wings, its core's pixels left out, and its
    formal covariance is right only if the Gaussian is right out there: on the ESA
    images the 9 saturated stars (1-4 saturated pixels each) have formal sigmas of
    0.009-0.013 px and held-out residuals of 0.07 px per axis (``chi^2/dof`` 7.2;
    scaling by the fit's reduced chi-square reaches only 6.0). The pixels touching
    the core, where the star is brightest, fix most of the centre and are where a
    PSF unlike the model is furthest from it. So each saturated star is fitted again
    without them, and how far its centre moves beyond what noise moves it adds an
    isotropic term to its covariance (:func:`_wing_variance`):

        ``C' = C + I max(|d|^2 - tr(C_2 - C_1), 0) / 2``,

    ``d`` the move, ``C_1 = C`` and ``C_2`` the two fits' position covariances (for a
    right model ``d`` has covariance ``C_2 - C_1``: the Hausman difference of nested
    estimators). On the ESA images their sigmas become 0.035-0.112 px (median 0.081)
    and their held-out ``chi^2/dof`` 0.63; on rendered saturated stars of a PSF with
    a halo the median ``chi^2`` of the true errors is 1.5 instead of 12 (1.39
    expected), of a Gaussian PSF 0.3-0.8 instead of 1.3-1.4 (docs/images.md).

Pixel convention (:mod:`alignest.images.reading`): pixel ``(x, y) = (column,
row)`` has its centre at integer coordinates, 0-based, x to the right, y down.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ._workspace import Workspace, scratch
from .background import estimate_background
from .constant_area import CONSTANT_WARNING_FRACTION, constant_area, without_quantised_sky
from .detection import (
    MIN_THRESHOLD_SIGMA,
    detect_stars,
    expected_noise_peaks,
    few_counts_threshold,
)
from .psf import fit_gaussians
from .reading import StarImage

__all__ = ["ExtractionSettings", "Extraction", "extract_stars", "extract_images", "FIT_CUTS",
           "default_threads"]

FIT_CUTS = ("fit_failed", "off_centre", "outside_image", "hot_pixel", "too_wide", "elongated",
            "duplicate")
"""Names of the cuts applied after the fit, in order."""

DEFOCUS_PSF_SIGMA_PX = 2.0
"""A warning that the image looks defocused (or trailed) when the median fitted PSF
width ``sqrt(sx sy)`` of the unsaturated stars kept is above this (px). In focus, star
cameras' PSFs are 0.5-1.5 px (defocused on purpose a little, so that a star covers a few
pixels: 0.6 px on the ESA images). Wider, a star's centroid error at a given flux grows
as the square of the width (background-limited: the noise of ``~4 pi s^2`` pixels over a
peak that falls as ``1/s^2``), twice the width is four times the error, and the 9-px
default window holds less of the star (95 % at 2 px). The same 2 px as the pipeline's
``WIDE_PSF_PX``, which names a wide PSF among the reasons an image is not identified."""

TRAIL_AXIS_RATIO = 1.5
"""The wide-star warning says "trailed" rather than "defocused" when the median ratio of
the larger to the smaller fitted width is above this (a defocused star is round; the
elongation cut removes stars above 3)."""

_MIN_WIDTH_PX = 0.3
_MAX_OFFSET_PX = 2.0
_DUPLICATE_PX = 1.5
_BRIGHT_SNR = 20.0   # stars whose widths the image's PSF width is taken from
_WIDTH_PRIOR = 0.25  # standard deviation of the prior on ln(width)
_MAX_HALF_WINDOW = 25  # largest half-width of a saturated star's window (px)
_REFERENCE_STARS = 300  # at most the brightest stars of the reference-width line
_WIDTH_SPREAD_ALLOWANCE = 2.0  # a poor fit is wider than single stars 2 spreads above them
_REFIT_ITERATIONS = 200  # a saturated star's refit without its core's ring (slow: the far
# wings leave the widths and the flux loosely tied; 40 iterations converged 60 % of them)


POOR_FIT_PROBABILITY = 1e-3
"""The default of :attr:`ExtractionSettings.poor_fit_probability`: a star's fit is poor
when its chi-square is above the 99.9 % point of the chi-square distribution with its
degrees of freedom (of single rendered stars 0.04-0.13 % are: 1 of 2400 in the test
fields of tests/images/test_extraction.py, 8 of 6048 brighter ones; docs/images.md)."""


NOISE_WARNING_FRACTION = 0.1
"""A warning when the noise peaks expected at the threshold
(:func:`~alignest.images.detection.expected_noise_peaks`) are at least this fraction of
the stars kept (and at least one)."""


def _threshold_message(threshold: float) -> str:
    per_mp = expected_noise_peaks(1e6, MIN_THRESHOLD_SIGMA)
    return (f"threshold_sigma (--threshold-sigma) must be at least {MIN_THRESHOLD_SIGMA:g}, "
            f"got {threshold:g}: below it noise peaks outnumber the stars of any image "
            f"(about {per_mp:,.0f} per megapixel at {MIN_THRESHOLD_SIGMA:g} sigma); the "
            "default is 5, 4 finds fainter stars with a few noise peaks")


@dataclass(frozen=True)
class ExtractionSettings:
    """Settings of :func:`extract_stars` (all have defaults).

    Attributes
    ----------
    threshold_sigma : float
        Detection threshold in sigma of the filtered noise (default 5; at least
        :data:`~alignest.images.detection.MIN_THRESHOLD_SIGMA`, 2).
    window : int
        Side of the fitting window, odd (px; default 9).
    box_size : int or None
        Background box (px); None: 64, or a quarter of the smaller side.
    filter_sigma : float
        Matched-filter width for detection (px; default 1).
    min_pixels, max_pixels : int
        Size cuts of the connected components (default 3, 2000).
    max_elongation : float
        Largest axis ratio, of the components and of the fitted widths (3).
    max_sharpness : float
        Hot-pixel cut on the peak's sharpness (0.9).
    gain : float or None
        Electrons per ADU for the photon noise of the stars; None: estimated
        from the image.
    saturation : float or None
        Saturation level (ADU); None: the image's (from its sample type or
        FITS ``SATURATE``).
    max_stars : int or None
        Keep only the brightest (by fitted flux); None: all.
    poor_fit_probability : float or None
        A star whose fit's chi-square exceeds the point of the chi-square
        distribution with its degrees of freedom that chance passes with this
        probability (default :data:`POOR_FIT_PROBABILITY`, 1e-3) is a poor fit: kept,
        marked :attr:`Extraction.poor_fit`, its covariance inflated (module
        docstring); None: no star is.
    """

    threshold_sigma: float = 5.0
    window: int = 9
    box_size: int | None = None
    filter_sigma: float = 1.0
    min_pixels: int = 3
    max_pixels: int = 2000
    max_elongation: float = 3.0
    max_sharpness: float = 0.9
    gain: float | None = None
    saturation: float | None = None
    max_stars: int | None = None
    poor_fit_probability: float | None = POOR_FIT_PROBABILITY

    def __post_init__(self):
        def positive(name, value, integer=False):
            ok = isinstance(value, int | float) and not isinstance(value, bool) and \
                np.isfinite(value) and value > 0
            if integer:
                ok = ok and float(value).is_integer()
            if not ok:
                kind = "a positive integer" if integer else "a positive number"
                raise InputError(f"{name} must be {kind}, got {value!r}")

        positive("threshold_sigma", self.threshold_sigma)
        if self.threshold_sigma < MIN_THRESHOLD_SIGMA:
            raise InputError(_threshold_message(self.threshold_sigma))
        positive("window", self.window, integer=True)
        if int(self.window) % 2 == 0 or self.window < 5:
            raise InputError(f"window must be odd and at least 5, got {self.window}")
        if self.box_size is not None:
            positive("box_size", self.box_size, integer=True)
        if self.filter_sigma != 0:
            positive("filter_sigma", self.filter_sigma)
        positive("min_pixels", self.min_pixels, integer=True)
        positive("max_pixels", self.max_pixels, integer=True)
        positive("max_elongation", self.max_elongation)
        positive("max_sharpness", self.max_sharpness)
        if self.gain is not None:
            positive("gain", self.gain)
        if self.saturation is not None:
            positive("saturation", self.saturation)
        if self.max_stars is not None:
            positive("max_stars", self.max_stars, integer=True)
        if self.poor_fit_probability is not None:
            positive("poor_fit_probability", self.poor_fit_probability)
            if not self.poor_fit_probability < 1:
                raise InputError("poor_fit_probability must be below 1 (or None: no "
                                 f"poor-fit test), got {self.poor_fit_probability!r}")


@dataclass(frozen=True, eq=False)
class Extraction:
    """The stars extracted from one image, brightest first.

    Attributes
    ----------
    image : StarImage
        The image (file, size, time...).
    x, y : ndarray, shape (n,)
        Centroids (px; 0-based pixel centres, x right, y down).
    covariance : ndarray, shape (n, 2, 2)
        Covariance of ``(x, y)`` (px^2): the formal one, inflated for poor fits and
        with a wing term for saturated stars (module docstring).
    flux : ndarray, shape (n,)
        Fitted flux above background (ADU).
    width_x, width_y : ndarray, shape (n,)
        Fitted Gaussian standard deviations (px).
    snr : ndarray, shape (n,)
        Detection signal-to-noise ratio (filtered peak over filtered noise).
    saturated : ndarray of bool, shape (n,)
        The star had pixels at or above the saturation level (left out of
        its fit).
    chi2_dof : ndarray, shape (n,)
        Chi-square of each star's fit per degree of freedom.
    poor_fit : ndarray of bool, shape (n,)
        The fit is poor (``chi2`` above the ``1 - poor_fit_probability`` point of its
        chi-square distribution: an unresolved blend, a neighbour's light, a PSF
        unlike a Gaussian) and ``covariance`` is inflated accordingly (module
        docstring). Never set for saturated stars.
    background, noise : float
        Median background level and noise over the image (ADU).
    threshold : float
        Detection threshold (``threshold_sigma``).
    gain : float
        Electrons per ADU used for the stars' photon noise (given or
        estimated; ``inf`` when no photon noise was found).
    gain_estimated : bool
        Whether ``gain`` was estimated from the image.
    n_detected : int
        Connected components above threshold.
    rejected : dict of str to int
        Candidates removed by each cut (detection and fit).
    saturation : float or None
        Saturation level used (ADU), or None.
    seconds : float
        Time taken (s), reading and the first import of the libraries excluded.
    warnings : tuple of str
        Problems found (no stars, defocused, saturated...), as sentences that
        name the file.
    saturation_source : str or None
        Where ``saturation`` came from: ``"--saturation"`` (given), or the
        image's :attr:`~alignest.images.reading.StarImage.saturation_source`
        (``"SATURATE"``, ``"bit depth"``, ``"pile-up"``).
    expected_noise : float
        Candidates that Gaussian noise alone is expected to give at this
        threshold in an image of this size
        (:func:`~alignest.images.detection.expected_noise_peaks`); a warning
        when it is a tenth of the stars or more.
    threshold_applied : float or None
        The threshold the detection used (sigma of the matched-filtered noise), when
        it is not ``threshold``: raised on a sky of a fraction of a sample step per
        pixel, whose Poisson tail Gaussian sigmas understate
        (:func:`~alignest.images.detection.few_counts_threshold`); None otherwise.
    """

    image: StarImage
    x: np.ndarray
    y: np.ndarray
    covariance: np.ndarray
    flux: np.ndarray
    width_x: np.ndarray
    width_y: np.ndarray
    snr: np.ndarray
    saturated: np.ndarray
    chi2_dof: np.ndarray
    background: float
    noise: float
    threshold: float
    gain: float
    gain_estimated: bool
    n_detected: int
    rejected: dict = field(default_factory=dict)
    saturation: float | None = None
    seconds: float = 0.0
    warnings: tuple = ()
    saturation_source: str | None = None
    expected_noise: float = 0.0
    poor_fit: np.ndarray | None = None
    threshold_applied: float | None = None

    def __post_init__(self):
        if self.poor_fit is None:
            object.__setattr__(self, "poor_fit", np.zeros(self.x.shape, dtype=bool))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def sigma_x(self) -> np.ndarray:
        """Standard deviation of x (px)."""
        return np.sqrt(self.covariance[:, 0, 0])

    @property
    def sigma_y(self) -> np.ndarray:
        """Standard deviation of y (px)."""
        return np.sqrt(self.covariance[:, 1, 1])

    @property
    def rho_xy(self) -> np.ndarray:
        """Correlation coefficient of x and y."""
        return self.covariance[:, 0, 1] / (self.sigma_x * self.sigma_y)

    @property
    def sigma(self) -> np.ndarray:
        """Per-axis RMS standard deviation ``sqrt((sigma_x^2 + sigma_y^2) / 2)`` (px)."""
        return np.sqrt(0.5 * (self.covariance[:, 0, 0] + self.covariance[:, 1, 1]))

    @property
    def mag(self) -> np.ndarray:
        """Instrumental magnitude ``-2.5 log10(flux / ADU)``."""
        return -2.5 * np.log10(self.flux)

    @property
    def n_rejected(self) -> int:
        """Candidates removed by all cuts."""
        return int(sum(self.rejected.values()))

    def summary(self) -> dict:
        """A JSON-ready summary (the keys are documented in docs/images.md)."""
        def num(v):
            v = float(v)
            return v if np.isfinite(v) else None

        return {
            "file": str(self.image.path),
            "width": self.image.width,
            "height": self.image.height,
            "time": self.image.time,
            "background": num(self.background),
            "noise": num(self.noise),
            "threshold_sigma": num(self.threshold),
            "threshold_sigma_applied": num(self.threshold if self.threshold_applied is None
                                           else self.threshold_applied),
            "saturation": None if self.saturation is None else num(self.saturation),
            "saturation_source": self.saturation_source,
            "gain": num(self.gain),
            "gain_estimated": bool(self.gain_estimated),
            "n_detected": int(self.n_detected),
            "n_kept": len(self),
            "n_flagged": int(np.count_nonzero(self.saturated)),
            "n_poor_fit": int(np.count_nonzero(self.poor_fit)),
            "n_rejected": self.n_rejected,
            "rejected": {k: int(v) for k, v in self.rejected.items()},
            "psf_sigma_px": num(np.median(np.sqrt(self.width_x * self.width_y)))
            if len(self) else None,
            "median_sigma_px": num(np.median(self.sigma)) if len(self) else None,
            "expected_noise_peaks": round(float(self.expected_noise), 3),
            "seconds": round(float(self.seconds), 4),
            "warnings": list(self.warnings),
        }


def _stamps(residual: np.ndarray, labels: np.ndarray, rows: np.ndarray, cols: np.ndarray,
            own: np.ndarray, half: int, bad: np.ndarray | None):
    """Windows about ``(rows, cols)``: values, usable-pixel mask, their origins, and
    whether each window holds no pixel of another above-threshold component
    (``isolated``)."""
    h, w = residual.shape
    offs = np.arange(-half, half + 1)
    rr = rows[:, None] + offs[None, :]
    cc = cols[:, None] + offs[None, :]
    inside = ((rr >= 0) & (rr < h))[:, :, None] & ((cc >= 0) & (cc < w))[:, None, :]
    rci = np.clip(rr, 0, h - 1)[:, :, None]
    cci = np.clip(cc, 0, w - 1)[:, None, :]
    values = residual[rci, cci].astype(float)
    lab = labels[rci, cci]
    alone = (lab == 0) | (lab == own[:, None, None])
    usable = inside & alone
    isolated = np.all(alone | ~inside, axis=(1, 2))
    if bad is not None:
        usable &= ~bad[rci, cci]
    values = np.where(usable, values, 0.0)
    return values, usable, rows - half, cols - half, isolated


def _initial(values: np.ndarray, usable: np.ndarray, half: int) -> np.ndarray:
    """Starting parameters: 3 x 3 centre of mass about the peak, flux from the window."""
    n = values.shape[0]
    core = values[:, half - 1:half + 2, half - 1:half + 2] * usable[:, half - 1:half + 2,
                                                                    half - 1:half + 2]
    wpos = np.maximum(core, 0.0)
    tot = wpos.sum(axis=(1, 2))
    tot = np.where(tot > 0, tot, 1.0)
    d = np.array([-1.0, 0.0, 1.0])
    dx = np.clip((wpos.sum(axis=1) * d).sum(axis=1) / tot, -0.5, 0.5)
    dy = np.clip((wpos.sum(axis=2) * d).sum(axis=1) / tot, -0.5, 0.5)
    flux = np.maximum((values * usable).sum(axis=(1, 2)), tot)
    p0 = np.empty((n, 6))
    p0[:, 0] = half + dx
    p0[:, 1] = half + dy
    p0[:, 2] = np.maximum(flux, 1e-6)
    p0[:, 3] = 0.0
    p0[:, 4:] = 0.0  # ln(1 px)
    return p0


_LOADED = []


def _load_libraries() -> None:
    """Import what extraction uses (photutils and astropy take a second or more) and
    load the compiled fit (from numba's cache) once per process, so that
    :attr:`Extraction.seconds` times the extraction alone."""
    if _LOADED:
        return
    import photutils.background  # noqa: F401
    import scipy.ndimage  # noqa: F401
    import scipy.special  # noqa: F401

    fit_gaussians(np.zeros((1, 5, 5)), np.ones((1, 5, 5)), np.array([[2.0, 2.0, 1.0, 0, 0, 0]]),
                  max_iterations=1)
    _LOADED.append(True)


def _psf_width(fit, snr: np.ndarray, saturated: np.ndarray) -> np.ndarray:
    """``(ln sx, ln sy)`` of the image's PSF: the median over the bright, unsaturated,
    converged stars of a first fit (all converged stars if there are fewer than 3
    bright ones; 1 px if none converged)."""
    par = fit.params
    good = fit.converged & np.all(np.isfinite(par), axis=1) & ~saturated
    bright = good & (snr >= _BRIGHT_SNR)
    use = bright if bright.sum() >= 3 else good
    if not np.any(use):
        return np.zeros(2)
    return np.median(par[use, 4:], axis=0)


def _fit_cuts(par: np.ndarray, pos_cov: np.ndarray, converged: np.ndarray, centre: np.ndarray,
              window: int, max_elongation: float) -> tuple:
    """The cuts on a fit (:data:`FIT_CUTS` but ``duplicate``): ``(name, rejected mask)``
    pairs, in the order they are applied."""
    sx, sy = np.exp(par[:, 4]), np.exp(par[:, 5])
    finite = np.all(np.isfinite(par), axis=1) & np.all(np.isfinite(pos_cov), axis=(1, 2))
    det_cov = pos_cov[:, 0, 0] * pos_cov[:, 1, 1] - pos_cov[:, 0, 1] ** 2
    ok_cov = finite & (pos_cov[:, 0, 0] > 0) & (pos_cov[:, 1, 1] > 0) & (det_cov > 0)
    with np.errstate(invalid="ignore"):
        ratio = np.maximum(sx, sy) / np.minimum(sx, sy)
        return (
            ("fit_failed", ~converged | ~ok_cov | ~(par[:, 2] > 0)),
            ("off_centre", ~((np.abs(par[:, 0] - centre) <= _MAX_OFFSET_PX)
                             & (np.abs(par[:, 1] - centre) <= _MAX_OFFSET_PX))),
            ("hot_pixel", ~(np.minimum(sx, sy) >= _MIN_WIDTH_PX)),
            ("too_wide", ~(np.maximum(sx, sy) <= window / 4.0)),
            ("elongated", ~(ratio <= max_elongation)),
        )


def _poor_fit(chi2: np.ndarray, dof: np.ndarray, saturated: np.ndarray,
              probability: float | None) -> np.ndarray:
    """The stars whose fit is poor: an unsaturated star whose ``chi2`` is above the
    point of the chi-square distribution with ``dof`` degrees of freedom that chance
    exceeds with ``probability`` (None: no star). Saturated stars are left out (their
    fit is to the wings alone, which a Gaussian fits worst)."""
    if probability is None:
        return np.zeros(chi2.shape, dtype=bool)
    from scipy.special import chdtri  # the inverse survival function; scipy.stats is slow

    limit = chdtri(np.maximum(dof, 1.0), float(probability))
    return ~(chi2 <= limit) & ~saturated


def _robust_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(a, b)`` of the line ``y = a + b x``: ``b`` the median of the slopes between
    every two points (the Theil-Sen estimator, which stands up to some 29 % of the points
    off the line), ``a`` the median of ``y - b x``."""
    i, j = np.triu_indices(x.size, 1)
    dx = x[j] - x[i]
    ok = dx != 0
    b = float(np.median((y[j] - y[i])[ok] / dx[ok])) if np.any(ok) else 0.0
    return float(np.median(y - b * x)), b


def _reference_widths(ln_widths: np.ndarray, flux: np.ndarray, use: np.ndarray,
                      ln_psf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fitted widths of single stars of each star's flux, and their spread.

    A real PSF is not a Gaussian, and the Gaussian fitted to it changes with the
    star's flux (on the ESA images the brightest unsaturated stars are poor fits whose
    widths are those of the other stars of their image, within their spread). Per
    axis, a robust line (:func:`_robust_line`) of ``ln s`` against ``ln flux`` over the
    ``use`` stars (at most the 300 brightest), and the robust spread of ``ln s`` about
    it (1.4826 times the median absolute deviation); then both again without the stars
    more than 2 spreads above the line on either axis (the blends, which are brighter
    for being two stars and would tilt the line up at the bright end). The line is
    evaluated at each star's flux clipped to the range of the ``use`` stars (no
    extrapolation). With fewer than 5 ``use`` stars: ``ln_psf`` for every star and a
    spread of 0.

    Parameters
    ----------
    ln_widths : ndarray, shape (n, 2)
        ``(ln sx, ln sy)`` of the fits (px).
    flux : ndarray, shape (n,)
        Fitted fluxes (ADU).
    use : ndarray of bool, shape (n,)
        The stars the line is fitted to (unsaturated, converged, bright, past the cuts).
    ln_psf : ndarray, shape (2,)
        The image's PSF width (:func:`_psf_width`).

    Returns
    -------
    ln_ref : ndarray, shape (n, 2)
        ``(ln px, ln py)`` of each star's reference width.
    spread : ndarray, shape (2,)
        Spread of ``ln s`` of the ``use`` stars about the line, per axis.
    """
    n = ln_widths.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ln_flux = np.log(np.where(flux > 0, flux, np.nan))
    use = use & np.isfinite(ln_flux) & np.all(np.isfinite(ln_widths), axis=1)
    if use.sum() < 5:
        return np.broadcast_to(np.asarray(ln_psf, dtype=float), (n, 2)).copy(), np.zeros(2)
    stars = np.flatnonzero(use)[np.argsort(-flux[use])[:_REFERENCE_STARS]]
    lf = ln_flux[stars]
    lw = ln_widths[stars]

    def line(keep):
        coef = np.array([_robust_line(lf[keep], lw[keep, axis]) for axis in range(2)])
        d = lw - (coef[:, 0] + coef[:, 1] * lf[:, None])
        spread = 1.4826 * np.median(np.abs(d[keep] - np.median(d[keep], axis=0)), axis=0)
        return coef, d, spread

    coef, d, spread = line(np.ones(lf.size, dtype=bool))
    # again without the stars wider than single stars (blends: they are brighter, being
    # two, and would tilt the line up at the bright end)
    narrow = ~np.any(d > _WIDTH_SPREAD_ALLOWANCE * spread, axis=1)
    if narrow.sum() >= 5:
        coef, d, spread = line(narrow)
    at = np.clip(np.where(np.isfinite(ln_flux), ln_flux, np.median(lf)), lf.min(), lf.max())
    return coef[:, 0] + coef[:, 1] * at[:, None], spread


def _inflated_covariance(pos_cov: np.ndarray, poor: np.ndarray, chi2_dof: np.ndarray,
                         ln_widths: np.ndarray, ln_ref: np.ndarray,
                         allowance: np.ndarray) -> np.ndarray:
    """Position covariances with the poor fits' inflated (the ``poor_fit`` stars).

    For a star whose fit is poor (:func:`_poor_fit`), ``C' = C chi2/dof + diag(sx^2 -
    px^2, sy^2 - py^2)`` (negative terms as 0): the formal covariance ``C`` scaled by
    the reduced chi-square (the misfit taken as noise), plus the excess of the fitted
    Gaussian's variance over the reference width ``(px, py)`` of single stars of its
    flux (:func:`_reference_widths`). The second term bounds the error of an unresolved
    blend: two stars of fluxes ``1 - f`` and ``f <= 1/2`` a distance ``d`` apart have
    their light's centroid ``f d`` from the brighter and a second moment along their
    line ``f (1 - f) d^2`` above the PSF's, so the squared offset is ``f / (1 - f)``
    times the excess, at most the excess (equal when ``f = 1/2``). The term is counted
    only for a star wider than single stars are: ``ln sx - ln px`` or ``ln sy - ln py``
    above ``allowance`` (per axis, ln units), and then on both axes (a blend along x
    widens x alone, and its small y excess still bounds its y offset). Other stars'
    covariances are returned as they are.

    Parameters
    ----------
    pos_cov : ndarray, shape (n, 2, 2)
        Formal position covariances (px^2).
    poor : ndarray of bool, shape (n,)
    chi2_dof : ndarray, shape (n,)
        ``chi2 / dof`` of each fit.
    ln_widths, ln_ref : ndarray, shape (n, 2)
        Fitted and reference ``ln`` widths (px).
    allowance : array_like, shape (2,)
        How far (ln units) above ``ln_ref`` a single star's width may be.
    """
    if not np.any(poor):
        return pos_cov
    excess = np.exp(2.0 * ln_widths) - np.exp(2.0 * ln_ref)
    wider = np.any(ln_widths - ln_ref > np.asarray(allowance, dtype=float)[None, :], axis=1)
    excess = np.where(np.isfinite(excess) & wider[:, None], np.maximum(excess, 0.0), 0.0)
    scale = np.where(np.isfinite(chi2_dof), chi2_dof, 1.0)
    out = pos_cov.copy()
    out[poor] *= scale[poor, None, None]
    out[poor, 0, 0] += excess[poor, 0]
    out[poor, 1, 1] += excess[poor, 1]
    return out


def _core_ring(sat_mask: np.ndarray, rows: np.ndarray, cols: np.ndarray,
               half: int) -> np.ndarray:
    """The ring of pixels about each saturated star's core: on the ``(2 half + 1)^2``
    windows about ``(rows, cols)`` (as :func:`_stamps`), the unsaturated pixels that
    touch a saturated one, sideways or diagonally (the 3 x 3 dilation of the saturated
    pixels, less them). Shape ``(n, 2 half + 1, 2 half + 1)``, bool."""
    from scipy.ndimage import binary_dilation

    h, w = sat_mask.shape
    offs = np.arange(-half, half + 1)
    rci = np.clip(rows[:, None] + offs[None, :], 0, h - 1)[:, :, None]
    cci = np.clip(cols[:, None] + offs[None, :], 0, w - 1)[:, None, :]
    core = sat_mask[rci, cci]
    return binary_dilation(core, structure=np.ones((1, 3, 3), dtype=bool)) & ~core


def _wing_variance(fit, values: np.ndarray, weights: np.ndarray, ring: np.ndarray,
                   ln_psf: np.ndarray) -> np.ndarray:
    """The variance per axis (px^2) that a saturated star's centroid has beyond its
    formal covariance, from how far it moves when the ring of pixels about its
    saturated core is left out.

    A saturated star is centred by its wings, and most of what fixes its centre are the
    pixels next to the core, where the star is brightest and a PSF unlike the model
    (a halo, a shape the Gaussian does not follow, a pixel's response near saturation)
    is furthest from it. The star is fitted again without that ring (``ring``, from
    :func:`_core_ring`; same weights and width prior otherwise, started from the first
    solution). With a right model the two centres are nested estimators of one
    position, the second using fewer pixels, and their difference ``d`` has the
    covariance ``C_2 - C_1`` (the Hausman difference of an efficient and a consistent
    estimator); whatever the model's misfit moves beyond that is the misfit's pull on
    the centroid. One difference gives its size, not its direction, so the term is
    isotropic:

        ``t = max(|d|^2 - tr(C_2 - C_1), 0) / 2``,

    added to both axes' variances (``max`` keeps it from lowering the formal covariance).
    Measured on rendered saturated stars of known truth (docs/images.md; 3e3-1e6 ADU
    at a 4095 ADU saturation): of a PSF with a halo (15 % of the light at 2 px about a
    0.8 px core) the formal covariance leaves the errors uncovered (median ``chi^2`` of
    the true errors 12, 2 degrees of freedom: 1.39 expected) and with the term they are
    covered (1.5); of a Gaussian PSF, where the formal covariance is right (1.3-1.4), the
    term errs on the large side (0.3-0.8: the clipped difference is noisy where the ring
    holds most of the information). On the ESA images it takes the 9 saturated stars'
    held-out ``chi^2/dof`` from 7.2 to 0.63. A refit that does not converge (or gives a
    non-finite covariance) measures nothing: that star's term is 0.

    Parameters
    ----------
    fit : GaussianFit
        The saturated stars' fit.
    values, weights : ndarray, shape (n, h, w)
        Its stamps and weights.
    ring : ndarray of bool, shape (n, h, w)
    ln_psf : ndarray, shape (2,)
        The width prior's centre (:func:`_psf_width`).

    Returns
    -------
    ndarray, shape (n,)
    """
    refit = fit_gaussians(values, np.where(ring, 0.0, weights), fit.params,
                          width_prior=(ln_psf, _WIDTH_PRIOR), max_iterations=_REFIT_ITERATIONS)
    d = refit.params[:, :2] - fit.params[:, :2]
    expected = np.trace(refit.covariance[:, :2, :2] - fit.covariance[:, :2, :2],
                        axis1=1, axis2=2)
    term = 0.5 * np.maximum(np.sum(d * d, axis=1) - expected, 0.0)
    ok = refit.converged & np.isfinite(term)
    return np.where(ok, term, 0.0)


def _passes_cuts(fit, centre: float, window: int, max_elongation: float) -> np.ndarray:
    """Stars of a fit that pass every cut of :func:`_fit_cuts`."""
    keep = np.ones(fit.params.shape[0], dtype=bool)
    for _, bad in _fit_cuts(fit.params, fit.covariance[:, :2, :2], fit.converged,
                            np.full(keep.shape, float(centre)), window, max_elongation):
        keep &= ~bad
    return keep


def _wide_psf_warning(name: str, width_x: np.ndarray, width_y: np.ndarray,
                      saturated: np.ndarray) -> str | None:
    """The warning of a defocused or trailed image (:data:`DEFOCUS_PSF_SIGMA_PX`), from
    the fitted widths of the stars kept (the unsaturated ones, if there are 3), or None."""
    use = ~saturated if np.count_nonzero(~saturated) >= 3 else np.ones(width_x.shape, bool)
    if np.count_nonzero(use) < 3:
        return None
    wx, wy = width_x[use], width_y[use]
    psf = float(np.median(np.sqrt(wx * wy)))
    if not psf > DEFOCUS_PSF_SIGMA_PX:
        return None
    ratio = float(np.median(np.maximum(wx, wy) / np.minimum(wx, wy)))
    trailed = ratio > TRAIL_AXIS_RATIO
    what = (f"trailed (the stars are drawn out, median axis ratio {ratio:.2g}: the camera "
            "moved during the exposure); a shorter exposure or steadier pointing"
            if trailed else "defocused; refocus")
    return (f"{name}: the star images are wide (median PSF sigma {psf:.2g} px over "
            f"{int(use.sum())} stars; x {np.median(wx):.2g}, y {np.median(wy):.2g} px; in "
            f"focus a star camera's is 0.5-1.5 px, above {DEFOCUS_PSF_SIGMA_PX:g} px the "
            f"centroids lose precision as the square of the width): the image looks {what} "
            "gives better centroids")


def _gain_terms(fit, usable: np.ndarray, noise2: np.ndarray, select: np.ndarray) -> np.ndarray:
    """Per-star sums for :func:`_inverse_gain` from the first fit: rows ``(S, Q, sum n^4,
    sum n^2 s, sum s^2)`` over each star's pixels with ``s > n``, for the stars
    ``select`` (bool, one per star) that have at least 2 such pixels.

    The first fit is weighted by ``w_j = 1 / n_j^2``; the pixels' variances are
    ``v_j = n_j^2 + a s_j`` (``a = 1/g``). Its residuals are, to first order,
    ``r = (I - H) e`` with the hat matrix ``H_ij = J_i C J_j^T w_j`` (``J_i`` the
    Jacobian row of pixel ``i``, ``C = (J^T W J)^-1`` the fit's covariance) and
    ``e`` the pixel noise, so

        E[r_i^2] = v_i (1 - 2 h_i) + sum_j H_ij^2 v_j,   h_i = H_ii,

    and, since ``sum_j H_ij^2 x_j = J_i C M_x C J_i^T`` with ``M_x = sum_j w_j^2 x_j
    J_j^T J_j`` (6 x 6), and ``M_x = C^-1`` for ``x = n^2``:

        E[r_i^2] = n_i^2 (1 - h_i) + a (s_i (1 - 2 h_i) + J_i C M_s C J_i^T).

    ``Q = sum (r_i^2 - n_i^2 (1 - h_i))`` and ``S = sum (s_i (1 - 2 h_i) + J_i C M_s
    C J_i^T)`` over the star's pixels then have ``E[Q] = a S`` exactly (for the
    linearised fit): the fit absorbs part of the noise of the pixels that determine
    it, the bright core's more than the wings', and ``r_i^2 / (1 - h_i)`` (right
    only for variances proportional to the weights) understated the photon noise
    by 10-30 % on rendered images.
    """
    from .psf import gaussian_model

    par = fit.params
    good = select & np.all(np.isfinite(par), axis=1) & \
        np.all(np.isfinite(fit.covariance), axis=(1, 2))
    if not np.any(good):
        return np.zeros((0, 5))
    _, jac = gaussian_model(par[good], fit.model.shape[1:])
    k = int(good.sum())
    jac = jac.reshape(k, -1, jac.shape[-1])
    cov = fit.covariance[good]
    use = usable[good].reshape(k, -1)
    n2 = noise2[good].reshape(k, -1)
    w = np.where(use, 1.0 / n2, 0.0)
    signal = np.maximum(fit.model[good] - par[good, 3][:, None, None], 0.0).reshape(k, -1)
    resid2 = (fit.residuals[good] ** 2).reshape(k, -1)
    jc = jac @ cov  # rows J_i C (a three-operand einsum is several times slower)
    lev = w * np.einsum("nmp,nmp->nm", jc, jac)
    m_s = np.swapaxes(jac, 1, 2) @ ((w * w * signal)[..., None] * jac)
    spread = np.einsum("nmp,nmp->nm", jc @ m_s, jc)  # J_i C M_s C J_i^T
    star = use & (signal > np.sqrt(n2))
    s_eff = np.where(star, signal * (1.0 - 2.0 * lev) + spread, 0.0)
    q = np.where(star, resid2 - n2 * (1.0 - lev), 0.0)
    s_ = np.where(star, signal, 0.0)
    n2s = np.where(star, n2, 0.0)
    terms = np.column_stack([s_eff.sum(axis=1), q.sum(axis=1), (n2s * n2s).sum(axis=1),
                             (n2s * s_).sum(axis=1), (s_ * s_).sum(axis=1)])
    return terms[star.sum(axis=1) >= 2]


_GAIN_CLIP = 3.0     # stars further than this from the fit (in their own sigma) are left out
_GAIN_MIN_STARS = 3  # fewer: no photon noise estimated


def _inverse_gain(terms: np.ndarray) -> float:
    """Robust estimate of ``1/g`` (ADU per electron) from the per-star sums of
    :func:`_gain_terms` of an image's isolated stars that passed the fit cuts.

    Each star gives ``a_k = Q_k / S_k`` (``a = 1/g``: photon noise makes
    ``E[Q_k] = a S_k``), of variance ``var a_k = 2 sum v_i^2 / S_k^2`` with
    ``v_i = n_i^2 + a s_i``. The estimate starts at the median of the ``a_k``
    and is then the weighted mean (weights ``1 / var a_k``, the least-squares fit
    of ``Q_k = a S_k``) of the stars within ``3 sqrt(var a_k)`` of it, until the
    stars kept stop changing (at most 10 rounds); clipped at 0. So one star
    whose residuals are not photon noise -- a blend, a neighbour's light below
    the detection threshold, a cosmic ray -- is left out instead of setting the
    noise model of the whole image (it did: a least-squares fit over all stars
    took the gain of a rendered image with one close pair from 1 to 0.06
    e-/ADU). A PSF unlike the model adds a misfit that grows as ``S^2``; the
    clipping leaves out the brightest stars where that misfit dominates, so the
    estimate is the photon noise of the stars that the model fits (on a
    rendered PSF elongated 1.5 : 1 and turned by 0.5 rad the reported sigmas
    then err on the large side, by less than before). A model ``a S + c S^2``
    separates the two on rendered images but is not stable on real ones.
    Saturated stars take no part (their misfit in the wings is the largest).
    """
    if terms.shape[0] < _GAIN_MIN_STARS:
        return 0.0
    big_s, big_q, a0, a1, a2 = terms.T
    ok = big_s > 0
    if ok.sum() < _GAIN_MIN_STARS:
        return 0.0
    big_s, big_q, a0, a1, a2 = big_s[ok], big_q[ok], a0[ok], a1[ok], a2[ok]
    ratio = big_q / big_s
    a = max(float(np.median(ratio)), 0.0)
    kept = None
    for _ in range(10):
        var = 2.0 * (a0 + 2.0 * a * a1 + a * a * a2) / (big_s * big_s)
        keep = np.abs(ratio - a) <= _GAIN_CLIP * np.sqrt(var)
        if keep.sum() < _GAIN_MIN_STARS:
            break
        if kept is not None and np.array_equal(keep, kept):
            break
        kept = keep
        wt = 1.0 / var[keep]
        a = max(float(np.sum(wt * ratio[keep]) / np.sum(wt)), 0.0)
    return a


def extract_stars(image: StarImage, settings: ExtractionSettings | None = None, *,
                  workspace: Workspace | None = None, **overrides) -> Extraction:
    """Extract the stars of one image (see the module docstring).

    Parameters
    ----------
    image : StarImage
        From :func:`~alignest.images.reading.read_image`.
    settings : ExtractionSettings, optional
    workspace : Workspace, optional
        Scratch memory for the full-size intermediate arrays, reused from one
        image to the next of a thread (:mod:`alignest.images._workspace`; what is
        returned never refers to it); :func:`extract_images` gives one to each
        thread.
    **overrides
        Fields of :class:`ExtractionSettings` (``threshold_sigma=4``...).

    Returns
    -------
    Extraction
        Stars brightest first. An image without stars gives an empty
        extraction with a warning, not an error.

    Raises
    ------
    InputError
        Naming the file: an image with no usable background (almost all
        pixels saturated or constant).
    """
    from dataclasses import replace

    _load_libraries()
    t0 = _time.perf_counter()
    settings = settings or ExtractionSettings()
    if overrides:
        settings = replace(settings, **overrides)
    data = image.data
    name = str(image.path)
    if settings.saturation is not None:
        saturation, saturation_source = float(settings.saturation), "--saturation"
        sat_mask = image.saturation_mask(saturation)
    else:
        saturation = image.saturation
        saturation_source = getattr(image, "saturation_source", None)
        sat_mask = image.saturation_mask()
    sat_fraction = float(sat_mask.mean()) if sat_mask is not None else 0.0
    if sat_fraction > 0.5:
        raise InputError(f"{name}: {100 * sat_fraction:.0f} % of the pixels are saturated "
                         f"(at or above {saturation:g}); take a shorter exposure")
    warnings: list[str] = []
    # a constant area (a blanked margin, black corners): no noise, left out of the
    # background, the detection and the star windows (:mod:`.constant_area`)
    constant = without_quantised_sky(data, constant_area(data, sat_mask), sat_mask)
    const_fraction = 0.0 if constant is None else float(constant.mean())
    bad_mask = sat_mask if constant is None else (
        constant if sat_mask is None else sat_mask | constant)
    constant_text = f"{100 * const_fraction:.3g} % of the pixels are a constant area"
    try:
        bkg = estimate_background(data, box_size=settings.box_size, mask=bad_mask,
                                  workspace=workspace)
    except ValueError as exc:
        if const_fraction:  # too little of the image outside the constant area
            raise InputError(f"{name}: the background has no noise ({constant_text}: equal "
                             "pixels; a constant or noiseless synthetic image, or a sky below "
                             "the sample depth, whose counts a longer exposure or a higher "
                             "gain would show?); cannot set a detection threshold") from None
        raise InputError(f"{name}: cannot estimate the background ({exc})") from None
    if not np.all(bkg.noise_boxes > 0):
        raise InputError(f"{name}: the background has no noise (a constant or noiseless "
                         "synthetic image?); cannot set a detection threshold")
    if const_fraction > CONSTANT_WARNING_FRACTION:
        warnings.append(f"{name}: {constant_text} (equal pixels, no noise: a blanked "
                        "margin, a mask, or a sky too faint for the sample depth?), left out "
                        "of the background and the detection")
    noise = bkg.noise
    residual = np.subtract(data, bkg.level, dtype=np.float32,
                           out=scratch(workspace, "residual", data.shape, np.float32))
    if constant is not None:
        residual[constant] = 0.0
    threshold = settings.threshold_sigma
    if bkg.few_counts_step is not None:  # a sky of few counts: its Poisson tail
        threshold = few_counts_threshold(threshold, bkg.median_noise / bkg.few_counts_step,
                                         filter_sigma=settings.filter_sigma)
    det = detect_stars(residual, noise, threshold_sigma=threshold,
                       saturated_mask=sat_mask, filter_sigma=settings.filter_sigma,
                       min_pixels=settings.min_pixels, max_pixels=settings.max_pixels,
                       max_elongation=settings.max_elongation,
                       max_sharpness=settings.max_sharpness, workspace=workspace)
    rejected = dict(det.rejected)
    for cut in FIT_CUTS:
        rejected.setdefault(cut, 0)
    half = settings.window // 2
    n = len(det)
    gain, gain_estimated = (float(settings.gain) if settings.gain else np.inf,
                            settings.gain is None)
    if n:
        # saturated stars in wider windows: their saturated core (radius r from its
        # pixel count) left out, the usual window's worth of wings around it
        groups = [(np.flatnonzero(~det.saturated), half)]
        if det.saturated.any():
            r_core = np.sqrt(det.n_saturated.max() / np.pi)
            groups.append((np.flatnonzero(det.saturated),
                           int(min(half + np.ceil(r_core), _MAX_HALF_WINDOW))))
        stages = []
        for sel, hw in groups:
            if sel.size == 0:
                continue
            values, usable, row0, col0, isolated = _stamps(
                residual, det.labels, det.row[sel], det.col[sel], det.label[sel], hw, bad_mask)
            n2 = noise[det.row[sel], det.col[sel]].astype(float) ** 2
            noise2 = np.broadcast_to(n2[:, None, None], values.shape)
            p0 = _initial(values, usable, hw)
            # first fit weighted by the background noise alone
            first = fit_gaussians(values, np.where(usable, 1.0 / noise2, 0.0), p0,
                                  max_iterations=12, tol=1e-2)
            stages.append((sel, hw, values, usable, row0, col0, noise2, p0, first, isolated))
        # from the first fit: the image's PSF width (median of the bright unsaturated
        # stars) and, unless the gain is given, the photon noise (robustly, from the
        # unsaturated stars that pass the fit cuts alone in their windows)
        sel0, hw0, _, usable0, _, _, noise20, _, first0, isolated0 = stages[0]
        if settings.gain is None:
            passes = _passes_cuts(first0, hw0, settings.window, settings.max_elongation)
            select = passes & isolated0 & ~det.saturated[sel0]
            if select.sum() < _GAIN_MIN_STARS:  # a crowded field: every star that passes
                select = passes & ~det.saturated[sel0]
            inv_gain = _inverse_gain(_gain_terms(first0, usable0, noise20, select))
            gain = 1.0 / inv_gain if inv_gain > 0 else np.inf
        else:
            inv_gain = 1.0 / float(settings.gain)
        ln_psf = _psf_width(first0, det.snr[sel0], det.saturated[sel0])
        # the fit continued with the full weights and the PSF width as a prior
        par = np.empty((n, 6))
        cov = np.empty((n, 6, 6))
        converged = np.zeros(n, dtype=bool)
        chi2_dof = np.empty(n)
        chi2 = np.empty(n)
        dof = np.empty(n)
        centre = np.empty(n)
        x = np.empty(n)
        y = np.empty(n)
        wing_term = np.zeros(n)  # the saturated stars' added variance per axis (px^2)
        for sel, hw, values, usable, row0, col0, noise2, p0, first, _ in stages:
            p1 = np.where(np.isfinite(first.params), first.params, p0)
            faint = det.snr[sel] < _BRIGHT_SNR
            p1[faint, 4:] = ln_psf
            signal = np.maximum(first.model - first.params[:, 3][:, None, None], 0.0)
            weights = np.where(usable, 1.0 / (noise2 + inv_gain * signal), 0.0)
            fit = fit_gaussians(values, weights, p1, width_prior=(ln_psf, _WIDTH_PRIOR))
            par[sel], cov[sel], converged[sel] = fit.params, fit.covariance, fit.converged
            if det.saturated[sel[0]]:  # the saturated stars' group (centred by their wings)
                ring = _core_ring(sat_mask, det.row[sel], det.col[sel], hw)
                wing_term[sel] = _wing_variance(fit, values, weights, ring, ln_psf)
            chi2_dof[sel] = fit.chi2 / np.maximum(fit.dof, 1)
            chi2[sel] = fit.chi2
            dof[sel] = fit.dof + 2  # the width prior's two pseudo-residuals count too
            centre[sel] = hw
            x[sel] = col0 + fit.params[:, 0]
            y[sel] = row0 + fit.params[:, 1]
        sx, sy = np.exp(par[:, 4]), np.exp(par[:, 5])
        pos_cov = cov[:, :2, :2] + wing_term[:, None, None] * np.eye(2)
        cuts = list(_fit_cuts(par, pos_cov, converged, centre, settings.window,
                              settings.max_elongation))
        h_img, w_img = data.shape[:2]
        with np.errstate(invalid="ignore"):
            on_image = (x >= -0.5) & (x <= w_img - 0.5) & (y >= -0.5) & (y <= h_img - 0.5)
        cuts.insert(2, ("outside_image", ~on_image))
        poor = _poor_fit(chi2, dof, det.saturated, settings.poor_fit_probability)
        if poor.any():
            single = ~det.saturated & (det.snr >= _BRIGHT_SNR)
            for _, bad in cuts:
                single &= ~bad
            ln_ref, spread = _reference_widths(par[:, 4:6], par[:, 2], single, ln_psf)
            pos_cov = _inflated_covariance(pos_cov, poor, chi2 / np.maximum(dof, 1.0),
                                           par[:, 4:6], ln_ref, _WIDTH_SPREAD_ALLOWANCE * spread)
        keep = np.ones(n, dtype=bool)
        for cut, bad in cuts:
            bad = bad & keep
            rejected[cut] += int(bad.sum())
            keep &= ~bad
        order = np.argsort(-np.where(keep, par[:, 2], -np.inf), kind="stable")
        order = order[keep[order]]
        order = _drop_duplicates(order, x, y, rejected)
        if settings.max_stars is not None:
            order = order[:int(settings.max_stars)]
        result = dict(
            x=x[order], y=y[order], covariance=pos_cov[order], flux=par[order, 2],
            width_x=sx[order], width_y=sy[order], snr=det.snr[order],
            saturated=det.saturated[order], chi2_dof=chi2_dof[order], poor_fit=poor[order])
        too_wide = rejected["too_wide"]
        if too_wide and too_wide >= max(3, len(order)):
            warnings.append(f"{name}: {too_wide} star image(s) are wider than the fitting "
                            f"window of {settings.window} px allows (defocused?); refocus, "
                            "or give a larger window")
        else:
            wide = _wide_psf_warning(name, result["width_x"], result["width_y"],
                                     result["saturated"])
            if wide:
                warnings.append(wide)
    else:
        empty = np.zeros(0)
        result = dict(x=empty, y=empty, covariance=np.zeros((0, 2, 2)), flux=empty,
                      width_x=empty, width_y=empty, snr=empty,
                      saturated=np.zeros(0, dtype=bool), chi2_dof=empty,
                      poor_fit=np.zeros(0, dtype=bool))
    kept = len(result["x"])
    n_pixels = int(data.size)
    expected_noise = expected_noise_peaks(n_pixels, settings.threshold_sigma,
                                          filter_sigma=settings.filter_sigma,
                                          min_pixels=settings.min_pixels)
    if kept == 0:
        why = (f"{det.n_components} candidate(s) above threshold, all rejected "
               f"({_reasons(rejected)})" if det.n_components else "nothing above threshold")
        lower = LOWER_THRESHOLD_ADVICE if settings.threshold_sigma > LOWER_THRESHOLD_ADVICE \
            else None
        warnings.append(f"{name}: no stars found ({why}; threshold {settings.threshold_sigma:g} "
                        f"sigma, background {bkg.median_level:.6g}, noise "
                        f"{bkg.median_noise:.4g}); "
                        + (f"try a lower --threshold-sigma (e.g. {lower:g}; "
                           f"{_noise_text(n_pixels, lower, settings)}), or " if lower else "")
                        + "check that the image shows stars (exposure, lens cap, focus)")
    elif expected_noise >= max(1.0, NOISE_WARNING_FRACTION * kept):
        share = ("as many as the" if expected_noise >= kept else
                 f"{100 * expected_noise / kept:.0f} % of the")
        at_lower = _noise_count(n_pixels, LOWER_THRESHOLD_ADVICE, settings)
        warnings.append(f"{name}: at {settings.threshold_sigma:g} sigma about "
                        f"{expected_noise:.0f} noise peaks are expected to pass as stars "
                        f"(Gaussian noise, {n_pixels:,} px), {share} {kept} stars found; raise "
                        f"--threshold-sigma ({at_lower} at {LOWER_THRESHOLD_ADVICE:g}, "
                        f"{_noise_count(n_pixels, 5.0, settings)} at 5)")
    elif kept and np.mean(result["saturated"]) > 0.5 and kept >= 4:
        warnings.append(f"{name}: {int(np.sum(result['saturated']))} of {kept} stars are "
                        "saturated (centred from their wings only); a shorter exposure gives "
                        "better centroids")
    out = Extraction(image=image, background=bkg.median_level, noise=bkg.median_noise,
                     threshold=float(settings.threshold_sigma), gain=float(gain),
                     threshold_applied=(None if threshold == settings.threshold_sigma
                                        else float(threshold)),
                     gain_estimated=bool(gain_estimated), n_detected=det.n_components,
                     rejected=rejected, saturation=saturation,
                     saturation_source=saturation_source, expected_noise=expected_noise,
                     seconds=_time.perf_counter() - t0, warnings=tuple(warnings), **result)
    return out


def default_threads() -> int:
    """Threads :func:`extract_images` uses by default: the cores this process may run
    on, at most :data:`MAX_THREADS`."""
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, cores))


MAX_THREADS = 4
"""The most threads :func:`extract_images` starts by default (one image each)."""


def extract_images(paths, settings: ExtractionSettings | None = None, *,
                   progress=None, threads: int | None = None, on_error=None,
                   **overrides) -> list[Extraction]:
    """Read and extract several images, in order (frame ``k`` is ``paths[k]``).

    The images are read and extracted by ``threads`` threads, one image each (the
    filter, the labelling, the statistics and the compiled fits release the GIL;
    photutils's background, which changes the process's warning filters while it
    runs, one thread at a time), each thread with its own scratch memory for the
    full-size arrays (:mod:`._workspace`). The results are those of one thread, in the
    order of ``paths``. Memory: each thread holds 21 bytes per pixel of scratch (four
    float32 maps, int32 labels, a mask: 17 MB for a 1024 x 768 image, 420 MB for a
    20 MP one) besides the images themselves, which the results keep.

    Parameters
    ----------
    paths : iterable of path-like
    settings : ExtractionSettings, optional
    progress : callable, optional
        Called as ``progress(k, extraction)`` after each image, in order (a
        progress bar, messages).
    threads : int, optional
        Images extracted at once; default :func:`default_threads` (the cores
        available, at most 4); 1: one after the other in this thread.
    on_error : callable, optional
        ``on_error(k, path, error)``: an image that cannot be read or extracted
        (:class:`~alignest.errors.InputError`) is reported to it and left out of the
        result, and the others go on (without it, the first such image is raised).
    **overrides
        Fields of :class:`ExtractionSettings`.

    Returns
    -------
    list of Extraction

    Raises
    ------
    InputError
        The first image (in the order of ``paths``) that cannot be read or has no
        usable background, naming the file. An image without stars is not an
        error (its extraction is empty and carries a warning).
    """
    import threading
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    from dataclasses import replace

    from .reading import read_image

    settings = settings or ExtractionSettings()
    if overrides:
        settings = replace(settings, **overrides)
    paths = list(paths)
    n_threads = default_threads() if threads is None else int(threads)
    if n_threads < 1:
        raise InputError(f"threads must be at least 1, got {threads!r}")
    n_threads = min(n_threads, len(paths))

    local = threading.local()  # one workspace per thread, for this call only

    def one(path):
        workspace = getattr(local, "workspace", None)
        if workspace is None:
            workspace = local.workspace = Workspace()
        if on_error is None:
            return extract_stars(read_image(path), settings, workspace=workspace)
        try:
            return extract_stars(read_image(path), settings, workspace=workspace)
        except InputError as exc:
            return exc

    out: list[Extraction] = []
    done = [0]

    def take(ex):
        k = done[0]
        done[0] += 1
        if isinstance(ex, InputError):
            on_error(k, paths[k], ex)
            return
        out.append(ex)
        if progress is not None:
            progress(len(out) - 1, ex)

    if n_threads <= 1:
        for path in paths:
            take(one(path))
        return out
    _load_libraries()  # imports and the compiled fit's load, once, before the threads
    pool = ThreadPoolExecutor(max_workers=n_threads, thread_name_prefix="alignest-extract")
    try:
        pending: deque = deque()
        queue = iter(paths)
        end = object()

        def submit_next():
            path = next(queue, end)
            if path is not end:
                pending.append(pool.submit(one, path))

        for _ in range(2 * n_threads):  # a bounded window of images in flight
            submit_next()
        while pending:
            take(pending.popleft().result())
            submit_next()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return out


LOWER_THRESHOLD_ADVICE = 4.0
"""The threshold the messages suggest to find fainter stars (sigma)."""


def _noise_count(n_pixels: int, threshold: float, settings: ExtractionSettings) -> str:
    """The noise peaks expected at ``threshold`` in words."""
    n = expected_noise_peaks(n_pixels, threshold, filter_sigma=settings.filter_sigma,
                             min_pixels=settings.min_pixels)
    if n >= 1:
        return f"about {n:.0f}"
    return "fewer than 1" if n >= 0.01 else "almost none"


def _noise_text(n_pixels: int, threshold: float, settings: ExtractionSettings) -> str:
    return (f"{_noise_count(n_pixels, threshold, settings)} noise peak(s) expected to pass it "
            "in this image")


def _reasons(rejected: dict) -> str:
    parts = [f"{k.replace('_', ' ')} {v}" for k, v in rejected.items() if v]
    return ", ".join(parts) if parts else "none"


def _drop_duplicates(order: np.ndarray, x: np.ndarray, y: np.ndarray,
                     rejected: dict) -> np.ndarray:
    """Keep, of stars closer than 1.5 px to each other, the brightest (first in ``order``)."""
    if order.size < 2:
        return order
    from scipy.spatial import cKDTree

    pts = np.column_stack([x[order], y[order]])
    pairs = cKDTree(pts).query_pairs(_DUPLICATE_PX, output_type="ndarray")
    if pairs.size == 0:
        return order
    drop = np.zeros(order.size, dtype=bool)
    for i, j in sorted(map(tuple, np.sort(pairs, axis=1))):
        if not drop[i]:
            drop[j] = True
    rejected["duplicate"] += int(drop.sum())
    return order[~drop]

