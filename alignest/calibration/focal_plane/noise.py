"""The noise model of a focal-plane calibration: stated covariances plus an error floor.

Each row's measurement covariance is

    Sigma_i = C_i + floor^2 I

with ``C_i`` the star list's own: the full 2x2 matrix of the ``sigma_x, sigma_y,
rho_xy`` columns when present, else ``sigma_i^2 I`` from the ``sigma`` column. The
floor stands for what the stated (formal) uncertainties leave out -- for centroids
from a PSF fit: the PSF model error, pixel response, seeing -- which, on real
images, makes the formal Gaussian-fit sigmas under-predict the scatter (issue 11:
about five-fold in chi^2 on the ESA images).

**Estimate** (``--noise-floor auto``). The floor is chosen so that the fit's
chi-square equals its degrees of freedom,

    chi2(floor) = sum_i r_i^T (C_i + floor^2 I)^-1 r_i = 2 n_used - n_free,

with ``r_i`` the residuals of the fit made with that floor: a method-of-moments
estimator (for a linear model with Gaussian noise ``E[chi2] = dof`` at the true
covariance; this is the moment condition behind the usual "scale the sigmas by
sqrt(chi2/dof)", applied to the floor instead of a common factor). ``chi2`` is
strictly decreasing in ``floor^2``, so for fixed residuals the root is unique; it
is found by Brent's method (:func:`floor_for_dof`, each ``C_i`` diagonalised once).
The fit and the root are alternated -- fit with the floor, new floor from its
residuals, refit -- until the floor changes by less than :data:`FLOOR_RTOL`
(relative); the outlier rule runs inside every fit. When the stated covariances
alone already give ``chi2 <= dof`` the floor is 0 (said so).

With a floor estimated this way ``chi2 / dof = 1`` by construction: the chi-square
is then not a check of the noise (the fit-quality words say so), only the floor is
the finding. A floor given with ``--noise-floor PX`` (or carried by
``--calibration FILE.json``, :func:`earlier_floor`: applying a calibration to new
frames applies its noise model too) is not fitted, and the chi-square checks it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError

__all__ = ["NoiseModel", "FLOOR_RTOL", "MAX_FLOOR_ITERATIONS", "floor_for_dof",
           "chi2_with_floor", "parse_noise_floor", "with_floor", "earlier_floor"]

#: the floor iteration stops when the floor changes by less than this (relative)
FLOOR_RTOL = 1e-4
#: at most this many fit / floor alternations
MAX_FLOOR_ITERATIONS = 30


@dataclass(frozen=True)
class NoiseModel:
    """How the rows were weighted.

    Attributes
    ----------
    weights : {"covariance", "sigma", "scatter"}
        The star list's covariance columns, its sigma column, or (neither) equal
        weights scaled by the scatter of the fit.
    floor : float
        The error floor per axis, focal-plane units (0: none).
    source : {"none", "given", "estimated"}
        No floor; given (``--noise-floor PX`` or an earlier calibration); estimated
        so that chi2 = dof.
    iterations : int
        Fit / floor alternations (estimated floor; else 0 or 1).
    converged : bool
        The floor iteration met :data:`FLOOR_RTOL` (True when not iterated).
    reduced_chi2_stated : float or None
        chi2 / dof of the final solution with the stated covariances alone (floor 0),
        for the report: how far the stated noise under-predicts the scatter.
    given_by : str
        Where a given floor came from (``"--noise-floor"``, a calibration file).
    next_floor : float or None
        Not converged: the floor the last iteration asked for (focal-plane units).
    """

    weights: str
    floor: float = 0.0
    source: str = "none"
    iterations: int = 0
    converged: bool = True
    reduced_chi2_stated: float | None = None
    given_by: str = ""
    next_floor: float | None = None

    def warning(self, unit_scale: float, units: str) -> str | None:
        """The warning of a floor iteration that stopped at :data:`MAX_FLOOR_ITERATIONS`
        before the floor settled (None otherwise)."""
        if self.converged or not self.fitted:
            return None
        f = self.floor * unit_scale
        nxt = "" if self.next_floor is None else (
            f" (the last iteration asked for {self.next_floor * unit_scale:.4g} {units})")
        return (f"the error floor did not converge: after {self.iterations} fit/floor "
                f"iterations it still changed by more than {FLOOR_RTOL:g} (relative){nxt}; the "
                f"fit, its chi2 and its sigmas are those of the last floor, {f:.4g} {units} per "
                "axis, which is not the floor that makes chi2 = dof: set it with --noise-floor "
                "PX (or check the rows: a floor that keeps moving means the residuals change "
                "with it, e.g. rows rejected and restored as outliers)")

    @property
    def fitted(self) -> bool:
        """The floor was estimated from the data (chi2 = dof by construction)."""
        return self.source == "estimated"

    def describe(self, unit_scale: float, units: str) -> str:
        """One line for the report (``unit_scale``: star-list units per focal-plane unit)."""
        base = {"covariance": "each row's covariance from the star list's sigma_x, sigma_y, "
                              "rho_xy columns",
                "sigma": "each row's sigma column",
                "scatter": "rows weighted equally"}[self.weights]
        f = self.floor * unit_scale
        if self.source == "none":
            return base
        if self.source == "given":
            by = f", {self.given_by}" if self.given_by else ""
            return (f"{base}, plus an error floor of {f:.4g} {units} per axis (given{by}): "
                    "sigma^2 = C + floor^2")
        stated = ("" if self.reduced_chi2_stated is None else
                  f"; chi2/dof with the stated covariances alone: {self.reduced_chi2_stated:.4g}")
        if self.floor == 0.0:
            return (f"{base}; error floor estimated: 0 (the stated covariances already give "
                    f"chi2 <= dof{stated})")
        state = (f"{self.iterations} fit/floor iterations" if self.converged else
                 f"NOT converged after {self.iterations} fit/floor iterations")
        return (f"{base}, plus an error floor of {f:.4g} {units} per axis estimated so that "
                f"chi2 = dof ({state}{stated}): sigma^2 = C + floor^2")

    def to_json(self, unit_scale: float, pixels: bool) -> dict:
        f = float(self.floor * unit_scale)
        return {
            "noise_floor": f,
            "noise_floor_px": f if pixels else None,
            "noise_floor_source": self.source,
            "noise_model": {
                "weights": self.weights, "floor": f, "source": self.source,
                "given_by": self.given_by or None, "iterations": int(self.iterations),
                "converged": bool(self.converged),
                "reduced_chi2_stated": (None if self.reduced_chi2_stated is None
                                        else float(self.reduced_chi2_stated)),
                "formula": "sigma_i^2 = C_i + floor^2 I",
            },
        }


def parse_noise_floor(value, *, pixels: bool, weights: str) -> tuple[str, float]:
    """The ``noise_floor`` option as ``(mode, value)``: mode ``"none"``, ``"auto"`` or
    ``"given"``, value in the star list's units.

    Default (None): ``auto`` for a star list with covariance columns, ``none``
    otherwise (lists with only ``sigma`` behave as before).

    Raises
    ------
    InputError
        Not ``auto`` and not a number >= 0; a floor for a list without sigma or
        covariance columns (its weights come from the scatter).
    """
    unit = "px" if pixels else "focal-plane units"
    if value is None:
        return ("auto", 0.0) if weights == "covariance" else ("none", 0.0)
    if isinstance(value, str) and value.strip().lower() == "auto":
        mode, v = "auto", 0.0
    else:
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InputError(f"--noise-floor must be 'auto' or a number >= 0 ({unit} per "
                             f"axis), got {value!r}") from None
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"--noise-floor must be 'auto' or a number >= 0 ({unit} per "
                             f"axis), got {value!r}")
        mode = "given" if v > 0 else "none"
    if weights == "scatter":
        raise InputError("--noise-floor needs stated uncertainties: the star list has no sigma "
                         "column and no sigma_x, sigma_y, rho_xy columns, so its rows are "
                         "weighted by the scatter of the fit (there is no floor to add)")
    return mode, v


def earlier_floor(earlier, pixels) -> float | None:
    """The error floor of an earlier calibration (``--calibration FILE``) in this star
    list's units (px with ``pixels``, else focal-plane units); None when the file has none
    (a calibration made before the noise model).

    The file's ``noise_floor`` is in its own ``units``; it is converted through
    focal-plane units (its ``focal_px``), so a star list in other pixels gets the same
    angular floor.

    Raises
    ------
    InputError
        A floor that is not a number >= 0, or in px without the file's ``focal_px``.
    """
    d = earlier.data
    if "noise_floor" not in d or d["noise_floor"] is None:
        return None
    v = d["noise_floor"]
    if isinstance(v, bool) or not isinstance(v, int | float) or not (np.isfinite(v) and v >= 0):
        raise InputError(f"{earlier.path}: noise_floor must be a number >= 0, got {v!r}")
    if d.get("units") == "px":
        f = d.get("focal_px")
        if isinstance(f, bool) or not isinstance(f, int | float) or not f > 0:
            raise InputError(f"{earlier.path}: noise_floor is in px but focal_px is {f!r}")
        v = float(v) / float(f)
    return float(v) * (pixels.focal_px if pixels is not None else 1.0)


def with_floor(cov: np.ndarray, floor: float) -> np.ndarray:
    """``C_i + floor^2 I`` for every row, (n, 2, 2)."""
    out = np.array(cov, dtype=float, copy=True)
    out[:, 0, 0] += floor * floor
    out[:, 1, 1] += floor * floor
    return out


def _rotated(residuals: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of each C_i and the residuals' squared components along them."""
    lam, vec = np.linalg.eigh(cov)
    comp = np.einsum("rij,ri->rj", vec, residuals)
    return np.clip(lam, 0.0, None), comp * comp


def chi2_with_floor(residuals: np.ndarray, cov: np.ndarray, floor: float) -> float:
    """``sum_i r_i^T (C_i + floor^2 I)^-1 r_i``."""
    lam, q = _rotated(residuals, cov)
    return float(np.sum(q / (lam + floor * floor)))


def floor_for_dof(residuals: np.ndarray, cov: np.ndarray, dof: int) -> float:
    """The floor ``f >= 0`` with ``chi2_with_floor(residuals, cov, f) = dof``.

    Parameters
    ----------
    residuals : ndarray, shape (n, 2)
        Measured minus predicted (the same units as ``cov``'s square root).
    cov : ndarray, shape (n, 2, 2)
        Stated covariance of each row.
    dof : int
        Degrees of freedom (``2 n - n_free``), > 0.

    Returns
    -------
    float
        0 when ``chi2(0) <= dof`` (the stated covariances explain the scatter).

    Notes
    -----
    ``chi2(t) = sum_ij q_ij / (lambda_ij + t)`` with ``t = floor^2`` is strictly
    decreasing; ``chi2(t) <= sum q / t``, so the root lies in
    ``[0, sum q / dof]``, bracketed for Brent's method.
    """
    from scipy.optimize import brentq

    if dof <= 0:
        raise InputError(f"the noise floor needs degrees of freedom > 0, got {dof}")
    lam, q = _rotated(np.asarray(residuals, dtype=float), np.asarray(cov, dtype=float))
    total = float(np.sum(q))
    if total == 0.0:
        return 0.0
    if not np.all(lam > 0):
        raise InputError("a stated measurement covariance is singular")
    if float(np.sum(q / lam)) <= dof:
        return 0.0
    hi = total / dof

    def excess(t):
        return float(np.sum(q / (lam + t))) - dof

    t = brentq(excess, 0.0, hi, xtol=1e-15 * hi, rtol=1e-13, maxiter=200)
    return float(np.sqrt(t))
