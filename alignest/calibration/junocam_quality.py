"""The fit quality of a JunoCam calibration, single or joint: judgement and warnings.

Both :func:`~alignest.calibration.junocam.calibrate_junocam` and
:func:`~alignest.calibration.junocam_multiswath.calibrate_junocam_swaths` judge their
final estimate the same way (:func:`~alignest.estimation.fit_quality.judge_fit`:
converged, chi-square against its 1e-3 band with stated noise) and add the
parameters that the swath(s) do not determine in practice
(:func:`~alignest.estimation.observability.undetermined_in_practice`, judged over
the blips of the fit: their 1-sigma moves a blip by more than the per-axis noise;
the camera's intrinsic parameters :data:`INTRINSICS` only).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..estimation.fit_quality import FitQuality
from ..estimation.observability import ObservabilityReport, undetermined_in_practice
from ..estimation.result import EstimationResult

__all__ = ["judge_junocam_fit", "undetermined_warnings", "INTRINSICS"]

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


def undetermined_warnings(report: ObservabilityReport, jacobian_px: np.ndarray,
                          noise_px: float, descriptions: Mapping[str, str],
                          units: Mapping[str, str], where: str = "the swath",
                          base_name=lambda n: n) -> list[str]:
    """Warnings for the free parameters not determined in practice.

    Parameters
    ----------
    report : ObservabilityReport
        Of the free parameters at the solution (its ``sigma`` and correlations).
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
    """
    judged = [i for i, n in enumerate(report.names) if base_name(n) in INTRINSICS]
    weak = undetermined_in_practice([report.names[i] for i in judged], report.sigma,
                                    np.asarray(jacobian_px)[..., judged], noise_px)
    if not weak:
        return []
    pairs = report.largest_correlations(len(report.names) ** 2)
    out = []
    for name, effect in weak:
        b = base_name(name)
        text = (f"{name} ({descriptions[b]}) is not determined in practice: its 1-sigma, "
                f"{report.sigma[name]:.3g} {units[b]}, moves a blip of {where} by up to "
                f"{effect:.3g} px, {effect / noise_px:.3g} times the per-axis noise of the "
                f"blips ({noise_px:.3g} px)")
        partner = _partner(name, pairs)
        if partner is not None:
            other, r = partner
            text += (f"; it is correlated with {other} at {r:+.4f}, so the data determine "
                     "mainly their combination")
            if {base_name(other), b} == {"p3", "p7"}:
                text += (" (one readout strip cannot separate the optical centre from the "
                         "turn about the spin axis: calibrate swaths of other filters "
                         "jointly)")
        out.append(text)
    return out


def _partner(name: str, pairs: Sequence[tuple[str, str, float]]) -> tuple[str, float] | None:
    for a, b, r in pairs:
        if abs(r) < 0.9:
            return None
        if name in (a, b):
            return (b if a == name else a), r
    return None
