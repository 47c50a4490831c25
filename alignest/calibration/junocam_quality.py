"""The fit quality of a JunoCam calibration, single or joint: judgement and warnings.

Both :func:`~alignest.calibration.junocam.calibrate_junocam` and
:func:`~alignest.calibration.junocam_multiswath.calibrate_junocam_swaths` judge their
final estimate the same way (:func:`~alignest.estimation.fit_quality.judge_fit`:
converged, chi-square against its 1e-3 band with stated noise) and add the
parameters that the swath(s) do not determine in practice
(:func:`~alignest.estimation.observability.determined_in_practice`, judged over
the blips of the fit: the 1-sigma error of the camera's prediction, with the full
covariance of the camera's intrinsic parameters :data:`INTRINSICS` and the
image's attitude marginalised, exceeds the per-axis noise), the rule of the
focal-plane calibration (docs/reliability.md). Intrinsics whose marginal 1-sigma
alone moves a blip by more than the noise while the prediction is good are
noted, not warned (:func:`undetermined_notes`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..estimation.fit_quality import FitQuality
from ..estimation.observability import (
    ObservabilityReport,
    PracticalDetermination,
    determined_in_practice,
    not_separately_determined,
)
from ..estimation.result import EstimationResult

__all__ = ["judge_junocam_fit", "undetermined_warnings", "undetermined_notes", "INTRINSICS"]

#: the parameters judged by :func:`undetermined_warnings`: the camera's own. The attitude
#: and spin ``p1 .. p4`` belong to one image (the frame parameters of a joint fit), like a
#: star tracker's frame attitudes, and are not judged.
INTRINSICS = ("p5", "p6", "p7", "K1", "K2")


def judge_junocam_fit(result: EstimationResult, *, stated: bool, scale: float) -> FitQuality:
    """The judgement of a JunoCam estimate.

    Parameters
    ----------
    result : EstimationResult
        The final fit (rows weighted by the sigma column, or by 1 px without one).
    stated : bool
        The star list(s) gave a sigma column.
    scale : float
        Without one, the scatter ``s`` (px) that rescales the covariance.
    """
    if stated:
        return result.quality("stated", sigma_source="the star list's sigma column")
    s = float(scale) if np.isfinite(scale) and scale > 0 else 1.0
    return result.quality("scatter", scale=s)


def _judged(report: ObservabilityReport, jacobian_px: np.ndarray, noise_px: float,
            base_name) -> PracticalDetermination | None:
    """:func:`determined_in_practice` of the intrinsics over the blips: the sub-block of the
    covariance (the attitude and spin marginalised, as in the reported sigmas)."""
    judged = [i for i, n in enumerate(report.names) if base_name(n) in INTRINSICS]
    if not judged:
        return None
    cov = np.asarray(report.covariance, dtype=float)[np.ix_(judged, judged)]
    return determined_in_practice([report.names[i] for i in judged], cov,
                                  np.asarray(jacobian_px)[..., judged], noise_px)


def undetermined_warnings(report: ObservabilityReport, jacobian_px: np.ndarray,
                          noise_px: float, descriptions: Mapping[str, str],
                          units: Mapping[str, str], where: str = "the swath",
                          base_name=lambda n: n) -> list[str]:
    """The warning when the camera is not determined in practice (module docstring).

    Parameters
    ----------
    report : ObservabilityReport
        Of the free parameters at the solution (its covariance and correlations).
    jacobian_px : ndarray, shape (n_used, 2, n_free)
        Unwhitened Jacobian of the used blips, px per parameter unit.
    noise_px : float
        Per-axis noise of the blips, px (stated median, or the fit's scatter).
    descriptions, units : mapping
        Plain words and units by parameter name (of ``base_name(name)``).
    where : str
        The blips' place in the message (``"the swath"``, ``"the swaths"``).
    base_name : callable
        Parameter name -> the key of ``descriptions`` (a joint fit's ``p3_s2`` ->
        ``p3``).

    Returns
    -------
    list of str
        One warning (or none): the parameters contributing most to the prediction
        error, the error per axis, and the correlation that explains it.
    """
    judged = _judged(report, jacobian_px, noise_px, base_name)
    if judged is None or judged.determined:
        return []
    lead = judged.leading()
    who = ", ".join(f"{n} ({descriptions[base_name(n)]})" for n, _ in lead)
    per_axis = ", ".join(f"{s:.3g} px in {'xy'[o]}" for o, (_, s, _) in
                         enumerate(judged.axes))
    shares = ", ".join(f"{n} {100 * f:.0f} %" for n, f in lead)
    first = lead[0][0]
    text = (f"{who} {'is' if len(lead) == 1 else 'are'} not determined in practice: the 1-sigma "
            f"error of the calibrated camera's prediction of a blip of {where} (the full "
            "covariance of the camera parameters, the image's attitude marginalised) reaches "
            f"{per_axis}, up to {judged.ratio:.3g} times the per-axis noise of the blips "
            f"({noise_px:.3g} px); knowing one parameter alone would remove this share of the "
            f"variance where it is largest: {shares}; {first}'s 1-sigma is "
            f"{report.sigma[first]:.3g} {units[base_name(first)]}")
    partner = _partner(first, report.largest_correlations(len(report.names) ** 2))
    if partner is not None:
        other, r = partner
        text += (f"; {first} is correlated with {other} at {r:+.4f}, so the data determine "
                 "mainly their combination")
        if {base_name(other), base_name(first)} == {"p3", "p7"}:
            text += (" (one readout strip cannot separate the optical centre from the "
                     "turn about the spin axis: calibrate swaths of other filters "
                     "jointly)")
    return [text]


def undetermined_notes(report: ObservabilityReport, jacobian_px: np.ndarray,
                       noise_px: float, where: str = "the swath",
                       base_name=lambda n: n) -> list[str]:
    """The note when the prediction is determined but single intrinsics are not
    separately (their marginal 1-sigma alone moves a blip by more than the noise)."""
    judged = _judged(report, jacobian_px, noise_px, base_name)
    if judged is None or not judged.determined or not judged.marginal:
        return []
    pairs = not_separately_determined(judged, report)
    if pairs:
        text = " and ".join(pairs[0][:2]) + f" are not separately determined (correlation " \
            f"{pairs[0][2]:+.4f})" + "".join(f", nor {a} and {b} ({r:+.4f})"
                                           for a, b, r in pairs[1:])
    else:
        text = ", ".join(n for n, _ in judged.marginal) + " are not separately determined"
    big = judged.marginal[0]
    return [text + f": the 1-sigma of {big[0]} alone moves a blip of {where} by {big[1]:.3g} "
            f"px, more than the per-axis noise ({noise_px:.3g} px), but the combination is "
            f"determined: the calibrated camera predicts every blip to {judged.worst_sigma:.3g} "
            f"px (1-sigma, full covariance), {judged.ratio:.2g} times the noise"]


def _partner(name: str, pairs: Sequence[tuple[str, str, float]]) -> tuple[str, float] | None:
    for a, b, r in pairs:
        if abs(r) < 0.9:
            return None
        if name in (a, b):
            return (b if a == name else a), r
    return None
