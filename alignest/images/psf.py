"""Star centroids by a least-squares fit of a pixel-integrated 2-D Gaussian.

The model of a star image in a small window (stamp) of pixels is

    m(j, i) = B + F · E(j; x0, sx) · E(i; y0, sy),

    E(j; x0, s) = Phi((j + 1/2 - x0) / s) - Phi((j - 1/2 - x0) / s),

the flux ``F`` of an axis-aligned Gaussian of standard deviations ``sx, sy``
centred at ``(x0, y0)``, **integrated over each pixel** (``Phi`` is the standard
normal distribution function; pixel ``(j, i)`` spans ``j ± 1/2``, ``i ± 1/2``),
plus a constant local background ``B``. Integrating rather than sampling the
Gaussian at pixel centres matters for the undersampled stars of star cameras
(``s`` below one pixel), where a sampled model pulls centroids towards pixel
centres.

The parameters are ``p = (x0, y0, F, B, ln sx, ln sy)`` (the logarithms keep
the widths positive). With ``a± = (j ± 1/2 - x0) / sx`` and ``phi`` the normal
density, the Jacobian is analytic:

    dE/dx0    = -(phi(a+) - phi(a-)) / sx,
    dE/d ln sx = -(a+ phi(a+) - a- phi(a-)),
    dm/dx0 = F E_y dE_x/dx0,  dm/dF = E_x E_y,  dm/dB = 1, ...

(:func:`gaussian_model` and the compiled
:func:`~alignest.images._psf_kernels.star_model`; the tests check both
against central differences).

All stars of an image are fitted in one call: stamps of shape ``(n_stars, h,
w)``, Levenberg-Marquardt on each (damping per star, a step kept only if it
lowers that star's chi-square, the 6 x 6 normal equations solved by
Cholesky), in a compiled loop (numba, :mod:`alignest.images._psf_kernels`);
:func:`gaussian_model` is the same model in NumPy, broadcast over stars, for
checks and for callers that want the model of many stars at once.

Weights are inverse variances per pixel (0 leaves a pixel out: saturated,
outside the image). The covariance of the fitted parameters is the inverse of
the normal matrix ``(J^T W J)^-1`` at the solution: the formal covariance,
right when the weights are the true inverse variances and the model is right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

__all__ = ["gaussian_model", "fit_gaussians", "GaussianFit", "N_PARAMS", "PARAM_NAMES"]

PARAM_NAMES = ("x0", "y0", "flux", "background", "ln_sx", "ln_sy")
"""Names of the model parameters, in order."""
N_PARAMS = len(PARAM_NAMES)

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


def _edges(centre: np.ndarray, ln_s: np.ndarray, n: int):
    """Pixel-integrated 1-D Gaussian ``E`` over pixels ``0..n-1`` and its derivatives.

    ``centre``, ``ln_s`` of shape (k,); returns ``E, dE/dcentre, dE/dln_s`` of shape (k, n).
    """
    s = np.exp(ln_s)[:, None]
    a = (np.arange(n + 1, dtype=float)[None, :] - 0.5 - centre[:, None]) / s  # pixel edges
    cdf = ndtr(a)
    pdf = _INV_SQRT_2PI * np.exp(-0.5 * a * a)
    e = cdf[:, 1:] - cdf[:, :-1]
    de_dc = -(pdf[:, 1:] - pdf[:, :-1]) / s
    apdf = a * pdf
    de_dls = -(apdf[:, 1:] - apdf[:, :-1])
    return e, de_dc, de_dls


def gaussian_model(p: np.ndarray, shape: tuple[int, int], *, jacobian: bool = True):
    """The pixel-integrated Gaussian of every star on its stamp, and its Jacobian.

    Parameters
    ----------
    p : ndarray, shape (n, 6)
        ``x0, y0`` (px, stamp coordinates: column, row of pixel centres),
        ``F`` (flux, ADU summed over all pixels), ``B`` (background, ADU per
        pixel), ``ln sx, ln sy`` (natural logarithms of the widths in px).
    shape : (h, w)
        Stamp shape.
    jacobian : bool
        Also return the Jacobian.

    Returns
    -------
    m : ndarray, shape (n, h, w)
    J : ndarray, shape (n, h, w, 6), only with ``jacobian``
        ``dm / dp``.
    """
    p = np.asarray(p, dtype=float)
    h, w = shape
    ex, dex, dsx = _edges(p[:, 0], p[:, 4], w)
    ey, dey, dsy = _edges(p[:, 1], p[:, 5], h)
    flux = p[:, 2][:, None, None]
    core = ey[:, :, None] * ex[:, None, :]
    m = p[:, 3][:, None, None] + flux * core
    if not jacobian:
        return m
    jac = np.empty(m.shape + (N_PARAMS,))
    jac[..., 0] = flux * (ey[:, :, None] * dex[:, None, :])
    jac[..., 1] = flux * (dey[:, :, None] * ex[:, None, :])
    jac[..., 2] = core
    jac[..., 3] = 1.0
    jac[..., 4] = flux * (ey[:, :, None] * dsx[:, None, :])
    jac[..., 5] = flux * (dsy[:, :, None] * ex[:, None, :])
    return m, jac


@dataclass(frozen=True, eq=False)
class GaussianFit:
    """Result of :func:`fit_gaussians` (one row per star).

    Attributes
    ----------
    params : ndarray, shape (n, 6)
        Fitted ``x0, y0, F, B, ln sx, ln sy`` (stamp coordinates).
    covariance : ndarray, shape (n, 6, 6)
        Formal covariance ``(J^T W J)^-1`` at the solution (NaN where the
        normal matrix is singular).
    chi2 : ndarray, shape (n,)
        Weighted sum of squared residuals (with the prior's two terms when
        there is one).
    dof : ndarray of int, shape (n,)
        Pixels with non-zero weight minus 6.
    converged : ndarray of bool, shape (n,)
        Whether a lightly damped step (``lambda <= 1``) moved the centre by
        less than ``tol`` px and the widths by less than ``tol`` relatively.
    iterations : ndarray of int, shape (n,)
    residuals : ndarray, shape (n, h, w)
        ``data - model`` at the solution.
    model : ndarray, shape (n, h, w)
        The fitted model.
    """

    params: np.ndarray
    covariance: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residuals: np.ndarray
    model: np.ndarray

    @property
    def sx(self) -> np.ndarray:
        """Fitted width in x (px)."""
        return np.exp(self.params[:, 4])

    @property
    def sy(self) -> np.ndarray:
        """Fitted width in y (px)."""
        return np.exp(self.params[:, 5])

    @property
    def position_covariance(self) -> np.ndarray:
        """``(n, 2, 2)`` covariance of ``(x0, y0)`` (px^2)."""
        return self.covariance[:, :2, :2]


def fit_gaussians(stamps: np.ndarray, weights: np.ndarray, p0: np.ndarray, *,
                  max_iterations: int = 40, tol: float = 1e-3,
                  max_step_px: float = 1.0, max_step_ln_s: float = 0.5,
                  width_bounds: tuple[float, float] = (0.15, np.inf),
                  width_prior: tuple[np.ndarray, float] | None = None) -> GaussianFit:
    """Fit :func:`gaussian_model` to every stamp by batched Levenberg-Marquardt.

    Parameters
    ----------
    stamps : ndarray, shape (n, h, w)
        Pixel values (ADU).
    weights : ndarray, shape (n, h, w)
        Inverse variance of each pixel (1/ADU^2); 0 leaves it out.
    p0 : ndarray, shape (n, 6)
        Starting parameters.
    max_iterations : int
        Largest number of iterations per star.
    tol : float
        Convergence: centre step below ``tol`` px and width steps below ``tol``
        (relative).
    max_step_px, max_step_ln_s : float
        Largest change of the centre (px) and of ``ln s`` in one step.
    width_bounds : (float, float)
        Smallest and largest widths ``sx, sy`` (px); steps are cut back to
        them (the upper bound defaults to half the stamp). A width that
        ends on a bound is for the caller to judge (a hot pixel, a blend).
    width_prior : (ndarray of shape (2,) or (n, 2), float), optional
        ``(ln_s0, tau)``: a Gaussian prior ``ln sx ~ N(ln_s0[0], tau^2)``,
        ``ln sy ~ N(ln_s0[1], tau^2)`` (the image's PSF width, known from its
        bright stars), added to the chi-square as two pseudo-residuals. It
        keeps the widths of faint stars, which the pixels hardly determine,
        from collapsing onto a pixel edge, and leaves bright stars their own.
        The covariance is then the posterior one.

    Returns
    -------
    GaussianFit
    """
    from . import _psf_kernels as kern

    stamps = kern.c_array(stamps)
    weights = kern.c_array(weights)
    if stamps.ndim != 3 or weights.shape != stamps.shape:
        raise ValueError(f"stamps and weights must have one shape (n, h, w), got "
                         f"{stamps.shape} and {weights.shape}")
    n, h, w = stamps.shape
    p = kern.c_array(np.array(p0, dtype=float, copy=True))
    if p.shape != (n, N_PARAMS):
        raise ValueError(f"p0 must have shape ({n}, {N_PARAMS}), got {p.shape}")
    lo = float(np.log(width_bounds[0]))
    hi = float(np.log(min(width_bounds[1], 0.5 * max(h, w))))
    if width_prior is not None:
        prior_mean = kern.c_array(np.broadcast_to(np.asarray(width_prior[0], dtype=float),
                                                  (n, 2)))
        prior_w = 1.0 / float(width_prior[1]) ** 2
    else:
        prior_mean, prior_w = np.zeros((n, 2)), 0.0
    cov = np.empty((n, N_PARAMS, N_PARAMS))
    chi2 = np.empty(n)
    converged = np.zeros(n, dtype=np.bool_)
    iterations = np.zeros(n, dtype=np.int64)
    model = np.empty((n, h, w))
    kern.fit_batch(stamps, weights, p, prior_mean, prior_w, lo, hi, int(max_iterations),
                   float(tol), float(max_step_px), float(max_step_ln_s), cov, chi2, converged,
                   iterations, model)
    dof = np.count_nonzero(weights > 0, axis=(1, 2)) - N_PARAMS
    return GaussianFit(params=p, covariance=cov, chi2=chi2, dof=dof, converged=converged,
                       iterations=iterations, residuals=stamps - model, model=model)
