"""Is an estimate a solution, and does it fit? The judgement every calibration reports.

An :class:`~alignest.estimation.result.EstimationResult` carries how the estimator
stopped and the chi-square of its residuals; :func:`judge_fit` turns that into a
:class:`FitQuality` with the warnings a user must see:

* **not converged**: the estimator stopped (iteration limit, stall) before its
  convergence tests were met, so the estimate is not a least-squares solution;
* **chi-square outside its band**: with weights from stated noise (a star
  list's sigma column), a correct model leaves ``chi2 ~ chi2(dof)``, i.e. a
  reduced chi-square ``chi2 / dof`` inside the two-sided band

      [F^-1(p / 2; dof), F^-1(1 - p / 2; dof)] / dof,     p = 1e-3

  (``F`` the chi-square distribution function with ``dof`` degrees of freedom;
  :func:`chi2_band`). Above it the model misses something or the stated noise
  is too small (then every 1-sigma is too small by ``sqrt(chi2 / dof)``); below
  it the stated noise is too large or the rows are not independent.
* With weights from the scatter of the fit (no sigma column), or with a part of
  the noise (an error floor) estimated so that ``chi2 = dof``, ``chi2 / dof`` is 1
  by construction: the noise is **not checked**, which :attr:`FitQuality.notes`
  says (a remark, not a warning: nothing went wrong, but nothing was tested).

:func:`termination` words how the estimator stopped, with the iteration counts
of an outlier-rejection loop kept apart (all solves versus the last one).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .result import EstimationResult

__all__ = ["CHI2_BAND_PROBABILITY", "FitQuality", "chi2_band", "judge_fit", "termination"]

#: total probability outside the reduced chi-square band (two-sided, p / 2 each side)
CHI2_BAND_PROBABILITY = 1e-3

Noise = Literal["stated", "scatter", "fitted"]


def chi2_band(dof: int, probability: float = CHI2_BAND_PROBABILITY) -> tuple[float, float]:
    """Two-sided band of the reduced chi-square ``chi2 / dof`` of a correct model.

    Parameters
    ----------
    dof : int
        Degrees of freedom (> 0).
    probability : float
        Probability outside the band, half on each side (default 1e-3).

    Returns
    -------
    (low, high) : tuple of float
        ``F^-1(p / 2) / dof`` and ``F^-1(1 - p / 2) / dof`` of the chi-square
        distribution with ``dof`` degrees of freedom.
    """
    # scipy.special's inverse survival function of chi-square (scipy.stats, the same
    # numbers, costs seconds to import on a cold start)
    from scipy.special import chdtri

    if dof <= 0:
        raise ValueError(f"dof must be > 0, got {dof}")
    if not 0.0 < probability < 1.0:
        raise ValueError(f"probability must be in (0, 1), got {probability}")
    return (float(chdtri(dof, 1.0 - 0.5 * probability)) / dof,
            float(chdtri(dof, 0.5 * probability)) / dof)


def termination(result: EstimationResult) -> str:
    """How the estimator stopped, in words, iteration counts kept apart.

    A plain solve gives its own message (``"converged after 8 iteration(s): ..."``);
    a solve wrapped by the outlier rule
    (:func:`~alignest.estimation.robust.reject_outliers`) gives the number of solves
    and of iterations over all of them, then the last solve's message.
    """
    extra = result.extra or {}
    if not len(result.names) and not np.size(result.frame_values):
        return ("nothing to estimate: every parameter is held at a given value, the model "
                "is evaluated there")
    solves = int(extra.get("solves", 1))
    last = str(extra.get("last_message", result.message))
    if solves <= 1 or "last_message" not in extra:
        return result.message
    what = str(extra.get("rejection_summary", ""))
    return (f"{solves} solves, {result.iterations} iterations in all: {what}; the last "
            f"solve {last}")


@dataclass(frozen=True)
class FitQuality:
    """The judgement of one estimate (module docstring).

    Attributes
    ----------
    converged : bool
        The estimator's convergence tests were met.
    status : str
        The estimator's status (``"converged"``, ``"max-iterations"``, ``"stalled"``,
        ``"linear"``).
    termination : str
        How it stopped, in words (:func:`termination`).
    chi2 : float
        Sum of squared residuals in sigmas of the used rows (with weights from
        the scatter, in sigmas of that scatter: then ``chi2 = dof``).
    dof : int
        Degrees of freedom (scalar measurements used minus free parameters).
    reduced_chi2 : float
        ``chi2 / dof`` (NaN when ``dof <= 0``).
    noise : {"stated", "scatter", "fitted"}
        Where the weights came from: a stated sigma per row, the scatter of the
        fit, or stated noise plus a floor estimated so that ``chi2 = dof``.
    band : tuple of float or None
        The reduced chi-square band (:func:`chi2_band`); None when the noise is
        not checked (``noise == "scatter"`` or ``dof <= 0``).
    probability : float
        Probability outside the band.
    warnings : tuple of str
        What is wrong with the fit, one sentence each.
    notes : tuple of str
        Remarks that are not warnings (the noise was not checked).
    """

    converged: bool
    status: str
    termination: str
    chi2: float
    dof: int
    reduced_chi2: float
    noise: Noise
    band: tuple[float, float] | None
    probability: float = CHI2_BAND_PROBABILITY
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()

    @property
    def noise_checked(self) -> bool:
        """The chi-square was compared with its band."""
        return self.band is not None

    @property
    def chi2_in_band(self) -> bool | None:
        """Inside the band (None when the noise was not checked)."""
        if self.band is None:
            return None
        return bool(self.band[0] <= self.reduced_chi2 <= self.band[1])

    def summary(self) -> str:
        """One line: converged or not, chi2 / dof and the verdict."""
        head = "converged" if self.converged else f"NOT CONVERGED ({self.status})"
        r = (f"chi2 / dof = {self.chi2:.6g} / {self.dof} = {self.reduced_chi2:.4g}"
             if self.dof > 0 else f"chi2 = {self.chi2:.6g}, dof = {self.dof}")
        if self.band is None:
            verdict = {"scatter": "noise not checked (weights from the scatter of the fit)",
                       "fitted": "noise not checked (error floor fitted to chi2 = dof)"
                       }.get(self.noise, "noise not checked (no degrees of freedom)")
        else:
            lo, hi = self.band
            side = "inside" if self.chi2_in_band else "OUTSIDE"
            verdict = (f"{side} the {100 * (1 - self.probability):.4g} % band "
                       f"[{lo:.4g}, {hi:.4g}] of the stated noise")
        return f"fit: {head}; {r}, {verdict}"

    def to_json(self) -> dict:
        """``converged, termination, chi2, dof, reduced_chi2`` (the keys of issue 12) and
        ``chi2_band`` (``[low, high]`` or None), ``noise_checked``."""
        return {
            "converged": bool(self.converged),
            "termination": self.termination,
            "chi2": _finite(self.chi2),
            "dof": int(self.dof),
            "reduced_chi2": _finite(self.reduced_chi2),
            "chi2_band": None if self.band is None else [float(v) for v in self.band],
            "noise_checked": self.noise_checked,
        }


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def judge_fit(result: EstimationResult, *, noise: Noise, scale: float = 1.0,
              sigma_source: str = "the star list's sigma column",
              probability: float = CHI2_BAND_PROBABILITY) -> FitQuality:
    """Judge an estimate: converged, and its chi-square against the band of its dof.

    Parameters
    ----------
    result : EstimationResult
        The final estimate (``chi2`` and ``dof`` over its used rows).
    noise : {"stated", "scatter", "fitted"}
        ``"stated"``: the rows were weighted by stated sigmas, which the
        chi-square then tests. ``"scatter"``: by the scatter of the fit itself;
        ``"fitted"``: by stated noise plus a floor estimated so that chi2 = dof
        (neither tested).
    scale : float
        Factor by which the weights' sigmas were rescaled afterwards (the
        scatter over the sigma used in the fit); ``chi2`` is divided by
        ``scale**2``. 1 for stated noise.
    sigma_source : str
        The stated noise in words, for the messages.
    probability : float
        Probability outside the band (default 1e-3).

    Returns
    -------
    FitQuality
    """
    if noise not in ("stated", "scatter", "fitted"):
        raise ValueError(f"noise must be 'stated', 'scatter' or 'fitted', got {noise!r}")
    chi2 = float(result.chi2) / float(scale) ** 2
    dof = int(result.dof)
    red = chi2 / dof if dof > 0 else float("nan")
    text = termination(result)
    warnings: list[str] = []
    notes: list[str] = []
    if not result.converged:
        warnings.append(f"the fit did not converge ({result.status}): {text}; the estimates "
                        "are not a least-squares solution and their 1-sigmas mean nothing")
    band = None
    if noise == "scatter":
        notes.append("the noise was not checked: without stated noise (a sigma column) the "
                     "rows are weighted by the scatter of the fit, so chi2 / dof is 1 by "
                     "construction and a model error shows only in the residuals")
    elif noise == "fitted":
        notes.append("the noise was not checked: an error floor was estimated so that "
                     "chi2 = dof, so chi2 / dof is 1 by construction and a model error shows "
                     "only in the residuals and in the size of the floor")
    elif dof <= 0:
        warnings.append(f"the fit has {dof} degrees of freedom: nothing checks it (chi2 = "
                        f"{chi2:.4g}); add stars or free fewer parameters")
    else:
        band = chi2_band(dof, probability)
        lo, hi = band
        level = f"{100 * (1 - probability):.4g} %"
        if red > hi:
            warnings.append(
                f"chi2 / dof = {red:.4g} ({chi2:.6g} / {dof}) is above the {level} band "
                f"[{lo:.4g}, {hi:.4g}] of a correct model with the stated noise "
                f"({sigma_source}): the residuals are {np.sqrt(red):.3g} times that noise. "
                "The model misses something (a parameter held fixed, misidentified stars, "
                "attitude errors) or the noise is understated; either way every 1-sigma "
                "is too small")
        elif red < lo:
            warnings.append(
                f"chi2 / dof = {red:.4g} ({chi2:.6g} / {dof}) is below the {level} band "
                f"[{lo:.4g}, {hi:.4g}] of a correct model with the stated noise "
                f"({sigma_source}): the residuals are only {np.sqrt(red):.3g} times that "
                "noise. The noise is overstated (every 1-sigma is too large) or the rows "
                "are not independent (repeated measurements?)")
    return FitQuality(converged=bool(result.converged), status=str(result.status),
                      termination=text, chi2=chi2, dof=dof, reduced_chi2=red, noise=noise,
                      band=band, probability=probability, warnings=tuple(warnings),
                      notes=tuple(notes))
