"""The observability findings of a focal-plane calibration in words (step 8)."""

from __future__ import annotations

import numpy as np

from ...estimation.observability import ObservabilityReport
from ...geometry.monomials import parse_coefficient_name
from ...instruments.shuster_lopes import THETA_NAMES
from ...stars.catalog import ARCSEC_PER_RAD
from .records import AttitudeMode

__all__ = ["explain_observability", "THETA_DESCRIPTIONS"]

THETA_DESCRIPTIONS = {
    "theta1": "rotation about the sensor x axis",
    "theta2": "rotation about the sensor y axis",
    "theta3": "rotation about the boresight (roll)",
}
#: the first-order rotation signature of eq 20: coefficient -> (theta, sign)
_EQ20 = {"b00": ("theta1", 1), "a11": ("theta1", 1), "b02": ("theta1", 1),
         "a00": ("theta2", -1), "a20": ("theta2", -1), "b11": ("theta2", -1),
         "a01": ("theta3", 1), "b10": ("theta3", -1)}


def explain_observability(report: ObservabilityReport, jacobian: np.ndarray, scatter: float,
                          units: str, *, attitude_mode: AttitudeMode = "known",
                          constraints: str = "", frame_sigma: np.ndarray | None = None
                          ) -> list[str]:
    """The observability findings of a focal-plane calibration in words.

    Parameters
    ----------
    report : ObservabilityReport
        Global parameters at the solution (frames marginalised).
    jacobian : ndarray, shape (n_rows, 2, n_free)
        Unwhitened Jacobian of the predicted points with respect to the free
        globals, in ``units`` per parameter unit (frame parameters held).
    scatter : float
        RMS error of the fit, ``units``.
    units : str
    attitude_mode : {"known", "estimated"}
    constraints : str
        Name of the constraint set (for the advice).
    frame_sigma : ndarray, shape (n_frames, 3), optional
        1-sigma of every frame's attitude angles (rad), for the attitude line.
    """
    names = list(report.names)
    out = []
    cond = report.condition_number
    if report.n_parameters == 0:  # every global held: applying a calibration
        if attitude_mode == "estimated" and frame_sigma is not None and len(frame_sigma):
            med = np.median(frame_sigma, axis=0) * ARCSEC_PER_RAD
            return [f"No global parameter is free (every one held at a given value): the "
                    f"stars determine only each frame's attitude, through the given "
                    f"calibration: median 1-sigma {med[0]:.3g}, {med[1]:.3g} arcsec about the "
                    f"sensor x and y axes and {med[2]:.3g} arcsec in roll over "
                    f"{len(frame_sigma)} frames."]
        return ["No parameter is free (every one held at a given value, the attitudes "
                "known): nothing is estimated; the calibration is evaluated on these stars "
                "(residuals and chi-square)."]
    if cond is None:
        out.append("The data cannot determine every free parameter: " + "; ".join(
            report.messages))
        return out
    what = ("alignment and distortion" if attitude_mode == "known" else
            "distortion, with every frame's attitude estimated and eliminated")
    out.append(f"All {len(names)} free global parameters ({what}) are determined (condition "
               f"number of the column-scaled information matrix {cond:.3g}; 1 would mean "
               "independent parameters).")
    if frame_sigma is not None and len(frame_sigma):
        med = np.median(frame_sigma, axis=0) * ARCSEC_PER_RAD
        if attitude_mode == "estimated":
            out.append(f"Every frame's attitude is estimated from its own stars and the common "
                       f"distortion: median 1-sigma {med[0]:.3g}, {med[1]:.3g} arcsec about the "
                       f"sensor x and y axes and {med[2]:.3g} arcsec in roll about the boresight "
                       f"over {len(frame_sigma)} frames.")
        else:
            out.append(f"The alignment correction theta is determined to {med[0]:.3g}, "
                       f"{med[1]:.3g} arcsec about the sensor x and y axes and {med[2]:.3g} "
                       "arcsec in roll" + (" (the roll is weaker: it moves a star only in "
                                           "proportion to its distance from the boresight)."
                                           if med[2] > max(med[0], med[1]) else "."))
    top = report.largest_correlations(len(names) ** 2)
    if top and abs(top[0][2]) < 0.9:
        a, b, r = top[0]
        out.append(f"No two free parameters are correlated beyond +-0.9 (largest: {a} ~ {b}, "
                   f"{r:+.3f}).")
    for a, b, r in top:
        if abs(r) < 0.9:
            continue
        text = f"{a} and {b} are correlated at {r:+.4f}: the data determine mainly one " \
               "combination of the two."
        pair = {a, b}
        th = [n for n in pair if n in THETA_NAMES]
        co = [n for n in pair if n not in THETA_NAMES]
        if len(th) == 1 and len(co) == 1 and co[0] in _EQ20 and _EQ20[co[0]][0] == th[0]:
            text += (f" To first order a {THETA_DESCRIPTIONS[th[0]]} moves the stars like "
                     f"the distortion term {co[0]} (Shuster & Lopes eq 20); "
                     + ("the shuster-lopes set removes that overlap only at the field centre "
                        "(eq 26), so over the field part of it remains; the 'orthogonal' set "
                        "removes it in the mean over the field."
                        if constraints == "shuster-lopes" else
                        "the constraint set does not remove that overlap over this field."))
        elif len(co) == 2 and all(parse_coefficient_name(n) for n in co):
            text += " Both shape the distortion over the same part of the field."
        out.append(text)
    weak = report.near_null_space[0] if report.near_null_space else None
    if weak is not None and len(names):
        comb = weak.combination
        d = np.array([comb.get(n, 0.0) for n in names])
        lead = max(names, key=lambda n: abs(comb.get(n, 0.0)) * (report.sigma[n] or 0.0))
        if comb.get(lead, 0.0) != 0.0 and report.sigma[lead]:
            step = d * (report.sigma[lead] / comb[lead])
            change = np.einsum("roj,j->ro", jacobian, step)
            rms = float(np.sqrt(np.sum(change**2) / max(len(change), 1)))
            parts = ", ".join(f"{n} by {step[i]:+.3g}" for i, n in enumerate(names)
                              if step[i] != 0.0)
            out.append(
                f"Weakest direction (scaled singular-value ratio {weak.ratio:.2g}): moving "
                f"{parts} -- one sigma of {lead} along this direction -- changes the "
                f"predicted points by only {rms:.3g} {units} RMS, while the points scatter by "
                f"{scatter:.3g} {units} about the fit.")
    return out


