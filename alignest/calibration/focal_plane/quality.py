"""Step 9 of a focal-plane calibration: the fit's quality and the warnings.

* :func:`~alignest.estimation.fit_quality.judge_fit`: converged, and chi2 / dof
  against its 1e-3 band when the sigma column states the noise;
* :func:`~.principal_point.principal_point_check` (its own module): with
  Brown-Conrady and the principal point held at ``--centre``, do the residuals say
  it is elsewhere (a score test)? :func:`with_suspect` names it in the chi2 warning;
* :func:`undetermined_warnings`: free parameters whose 1-sigma moves a star at
  the edge of the field by more than the per-axis noise (issue 12, item 6).
  The field is the detector when its size is known, else the square field of
  ``fov_deg``, else the square about the boresight that reaches the farthest
  used row on either axis (a star list on one strip of the detector then
  still has a square field: the strip does not determine the coefficients
  that shape the rest of it).
"""

from __future__ import annotations

import numpy as np

from ...estimation.fit_quality import FitQuality
from ...estimation.observability import ObservabilityReport
from ...params import Layout
from .attitude_check import (  # noqa: F401  (step 9's other part, named here as before)
    ATTITUDE_CHECK_SIGMAS,
    AttitudeCheck,
    attitude_warning,
    check_known_attitudes,
)
from .records import PixelGeometry

__all__ = ["Field", "field_of", "undetermined_warnings", "judge", "with_suspect",
           "Determination", "ATTITUDE_CHECK_SIGMAS", "check_known_attitudes",
           "attitude_warning"]

#: points per side of the field edge where a parameter's effect is evaluated
EDGE_POINTS = 9


class Field:
    """The sensor's field in focal-plane units: ``[x0, x1] x [y0, y1]`` and its origin.

    Attributes
    ----------
    box : tuple of float
        ``(x0, x1, y0, y1)``, focal-plane units.
    description : str
        Where it came from, for the messages.
    """

    def __init__(self, box: tuple[float, float, float, float], description: str,
                 origin=(0.0, 0.0), scale=(1.0, 1.0)):
        self.box = tuple(float(v) for v in box)
        self.description = description
        #: the fitted camera's principal point and focal scale that turned the detector
        #: into directions (:func:`field_of`): a point's focal-plane position is
        #: ``origin + scale * point``
        self.origin = np.asarray(origin, dtype=float)
        self.scale = np.asarray(scale, dtype=float)

    def to_focal(self, points: np.ndarray) -> np.ndarray:
        """Points of the field (directions) in a priori focal-plane units."""
        return self.origin + self.scale * np.asarray(points, dtype=float)

    def edge(self, n: int = EDGE_POINTS) -> np.ndarray:
        """``4 (n - 1)`` points on the edge of the field, shape (m, 2)."""
        x0, x1, y0, y1 = self.box
        xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
        pts = [(x, y0) for x in xs] + [(x, y1) for x in xs]
        pts += [(x0, y) for y in ys[1:-1]] + [(x1, y) for y in ys[1:-1]]
        return np.array(pts, dtype=float)


def field_of(xy_used: np.ndarray, pixels: PixelGeometry | None, fov_deg: float | None,
             detector: tuple[float, float] | None = None, intrinsics=None) -> Field:
    """The field of the sensor (module docstring), as the model's input (the directions
    ``x_m = X/Z, Y/Z`` of calibrated sensor axes).

    The detector's edge is turned into directions through the *fitted* camera, to
    first order: ``x_m = (z - c) / s`` with ``z = (u - C) / F`` the a priori
    focal-plane point of a pixel ``u``, ``c`` the fitted principal point and ``s`` the
    fitted focal scale per axis (``intrinsics``; :mod:`.intrinsics`). The a priori
    focal length alone put the edge where a rough ``--fov-deg`` said it was: 10 % off
    in the focal length, 10 % off in the edge's radius, and the rule's verdict moved
    with it (review 4, item 4).

    Parameters
    ----------
    xy_used : ndarray, shape (n, 2)
        The used rows, focal-plane units.
    pixels : PixelGeometry or None
    fov_deg : float or None
        Full width of the square field, degrees.
    detector : (width, height) in px, optional
        The detector; pixel centres at 0 .. width - 1.
    intrinsics : Intrinsics, optional
        The fitted focal scale and principal point (without: the a priori camera).
    """
    if detector is not None and pixels is not None:
        w, h = detector
        lo = pixels.to_focal(np.array([-0.5, -0.5]))
        hi = pixels.to_focal(np.array([w - 0.5, h - 0.5]))
        if intrinsics is not None:
            c = np.asarray(intrinsics.principal_point_fp, dtype=float)
            s = np.asarray(intrinsics.focal_scale_xy, dtype=float)
            if np.all(np.isfinite(c)) and np.all(np.isfinite(s)) and np.all(s > 0):
                lo, hi = (lo - c) / s, (hi - c) / s
                return Field((lo[0], hi[0], lo[1], hi[1]), f"the {w:g} x {h:g} px detector",
                             origin=c, scale=s)
        return Field((lo[0], hi[0], lo[1], hi[1]), f"the {w:g} x {h:g} px detector")
    if fov_deg is not None:
        t = float(np.tan(np.radians(fov_deg) / 2))
        return Field((-t, t, -t, t), f"the {fov_deg:g}-degree square field")
    t = float(np.max(np.abs(xy_used))) if xy_used.size else 0.0
    return Field((-t, t, -t, t), "the square about the boresight reaching the farthest star")


class Determination:
    """:func:`undetermined_warnings`' findings: the warning, the notes, the judgement."""

    def __init__(self, warnings, notes, judgement, words):
        self.warnings = list(warnings)
        self.notes = list(notes)
        self.judgement = judgement
        #: the sentence for the observability words ("in the rank sense only"), or None
        self.words = words


#: a parameter suggested for ``--fix NAME=0`` must be consistent with zero to this many sigma
FIX_SUGGESTION_SIGMAS = 2.0


def undetermined_warnings(report: ObservabilityReport, layout: Layout, g: np.ndarray,
                          sensor, sigma: dict, field: Field, noise_fp: float,
                          unit_scale: float, units: str, *, covariance: np.ndarray,
                          pixels: PixelGeometry | None = None) -> Determination:
    """Is the calibrated model determined where the sensor is used (issue 12, item 6)?

    The rule (:func:`~alignest.estimation.observability.determined_in_practice`):
    warn when the 1-sigma error of the model's prediction, ``sqrt(J C J^T)`` with
    the full covariance ``C`` of the free globals (frames marginalised, as in the
    reported sigmas), exceeds the per-axis noise of the measurements at some point
    and axis of the field edge (with estimated attitude, less what a frame's own
    attitude takes: :func:`_without_attitude`); the warning names the parameters that contribute
    most (the fraction of that variance which knowing each would remove). Where the
    prediction is good but single parameters' marginal 1-sigma moves a point by
    more than the noise (strongly correlated terms: ``k2``, ``k3`` of one field), a
    note says they are not separately determined, their combination is, and
    suggests ``--fix NAME=0`` for a distortion term consistent with zero.

    Parameters
    ----------
    report : ObservabilityReport
        Of the free globals at the solution (for the correlations).
    layout : Layout
    g : ndarray
        Free global estimate.
    sensor : SensorModel
        The measurement model (its chain gives the derivatives at the field edge).
    sigma : dict
        1-sigma of every global parameter as reported (scaled), parameter units.
    field : Field
    noise_fp : float
        Per-axis noise of the measurements, focal-plane units.
    unit_scale : float
        Star-list units per focal-plane unit (the focal length in px, or 1).
    units : str
        The star list's units.
    covariance : ndarray, shape (n_free_global, n_free_global)
        Covariance of the free globals (scaled as the reported sigmas).
    pixels : PixelGeometry, optional
        To name the edge point in the star list's pixels.
    """
    from ...estimation.observability import determined_in_practice, not_separately_determined

    names = list(layout.free_global)
    empty = Determination([], [], None, None)
    if not names or not (np.isfinite(noise_fp) and noise_fp > 0):
        return empty
    full = g @ layout.T_global.T + (layout.offset if np.ndim(layout.offset) == 1
                                    else layout.offset[0])
    edge = field.edge()
    ev = sensor.chain().evaluate(edge, full, jacobians=True)
    jac = ev.dy_dp @ layout.T_global  # (m, 2, n_free_global)
    if layout.n_free_frame:
        jac = _without_attitude(jac, ev.dy_dp, layout)
    judged = determined_in_practice(names, covariance, jac, noise_fp)
    if judged is None:
        return empty
    noise_text = f"{noise_fp * unit_scale:.3g} {units}"
    err_text = f"{judged.worst_sigma * unit_scale:.3g} {units}"
    if not judged.determined:
        lead = judged.leading()
        where = []
        for o, (i, s_o, _) in enumerate(judged.axes):
            if s_o > judged.noise:
                pt = (pixels.to_pixels(field.to_focal(edge[i])) if pixels is not None
                      else edge[i])
                where.append(f"{s_o * unit_scale:.3g} {units} in {'xy'[o]} at ({pt[0]:.4g}, "
                             f"{pt[1]:.4g})")
        who = ", ".join(n for n, _ in lead)
        shares = ", ".join(f"{n} {100 * f:.0f} %" for n, f in lead)
        verb = "is" if len(lead) == 1 else "are"
        text = (f"{who} {verb} not determined in practice: the 1-sigma error of the calibrated "
                "model's prediction (the full covariance of the free parameters"
                + (", frames marginalised, less what a frame's own attitude takes"
                   if layout.n_free_frame else "") +
                f") at the edge of {field.description} reaches {' and '.join(where)}, up to "
                f"{judged.ratio:.3g} times the per-axis noise of the measurements "
                f"({noise_text}); knowing one parameter alone would remove this share of the "
                f"variance where it is largest: {shares}")
        top = [(a if b == lead[0][0] else b, r) for a, b, r in
               report.largest_correlations(len(report.names) ** 2) if lead[0][0] in (a, b)]
        if top and abs(top[0][1]) >= 0.9:
            text += (f"; {lead[0][0]} is correlated with {top[0][0]} at {top[0][1]:+.4f}, so "
                     "the stars determine mainly their combination")
        fix = _fix_suggestion([n for n, _ in lead], layout, g, sigma)
        text += ": spread the stars over the field, or fix " + ("it" if len(lead) == 1
                                                                  else "them") + " (--fix"
        text += (f"; {fix} is consistent with zero, "
                 f"{abs(_value(layout, g, fix)) / sigma[fix]:.2g} sigma: --fix {fix}=0)"
                 if fix is not None else ")")
        words = (f"Determined in the rank sense only: the 1-sigma error of the model's "
                 f"prediction at the edge of {field.description} reaches {err_text}, more than "
                 f"the noise of the measurements ({noise_text}; the warnings), so in practice "
                 "the stars do not determine the model there.")
        return Determination([text], [], judged, words)
    notes = []
    if judged.marginal:
        pairs = not_separately_determined(judged, report)
        if pairs:
            first, *rest = pairs
            text = (f"{first[0]} and {first[1]} are not separately determined (correlation "
                    f"{first[2]:+.4f})")
            if rest:
                text += ", nor " + ", ".join(f"{a} and {b} ({r:+.4f})" for a, b, r in rest)
        else:
            text = (", ".join(n for n, _ in judged.marginal) + " are not separately "
                    "determined")
        big = judged.marginal[0]
        text += (f": the 1-sigma of {big[0]} alone moves a star at the edge of "
                 f"{field.description} by {big[1] * unit_scale:.3g} {units}, more than the "
                 f"per-axis noise ({noise_text}), but the combination is determined: the "
                 f"calibrated model predicts every point there to {err_text} (1-sigma, full "
                 f"covariance), {judged.ratio:.2g} times the noise")
        fix = _fix_suggestion([n for n, _ in judged.marginal], layout, g, sigma)
        if fix is not None:
            z = abs(_value(layout, g, fix)) / sigma[fix]
            text += f"; consider --fix {fix}=0 (|{fix}| is {z:.2g} sigma)"
        notes.append(text)
    return Determination([], notes, judged, None)


def _without_attitude(jac: np.ndarray, dy_dp: np.ndarray, layout: Layout) -> np.ndarray:
    """The edge Jacobian of the globals with what a frame's own attitude takes removed.

    With estimated attitude every frame fits its own ``theta`` to its stars, so the
    part of a model error that an attitude change mimics -- a principal-point shift,
    eq 20's rotation-like terms -- never reaches a prediction: the globals'
    covariance (frames marginalised) is large along those directions while the
    frames' attitudes absorb them. The columns are projected onto the complement of
    the attitude's own derivatives over the edge points (least squares over all
    points and both axes: the attitude change that best mimics each column).
    """
    idx = [layout.index(n) for n in ("theta1", "theta2", "theta3")]
    rot = dy_dp[..., idx].reshape(-1, 3)  # (2 m, 3)
    flat = jac.reshape(-1, jac.shape[-1])
    coef, *_ = np.linalg.lstsq(rot, flat, rcond=None)
    return (flat - rot @ coef).reshape(jac.shape)


def _value(layout: Layout, g: np.ndarray, name: str) -> float:
    return float(g[list(layout.free_global).index(name)])


def _fix_suggestion(names, layout: Layout, g: np.ndarray, sigma: dict) -> str | None:
    """The distortion term of ``names`` most consistent with zero (within
    :data:`FIX_SUGGESTION_SIGMAS`), for ``--fix NAME=0``; not the attitude, focal length
    or principal point."""
    best, best_z = None, FIX_SUGGESTION_SIGMAS
    for n in names:
        if n.startswith("theta") or n in ("dfocal", "ppx", "ppy") or not sigma.get(n):
            continue
        z = abs(_value(layout, g, n)) / sigma[n]
        if z < best_z:
            best, best_z = n, z
    return best


def judge(result, noise, *, scale: float) -> FitQuality:
    """:func:`~alignest.estimation.fit_quality.judge_fit` of the final estimate.

    ``noise`` (:class:`~.noise.NoiseModel`) says how the rows were weighted: by the
    star list's sigma or covariance columns (with a given floor, if any: the noise is
    then checked), by the scatter of the fit, or with a floor estimated so that
    chi2 = dof (neither checked); ``scale`` is the factor of the 1-sigmas.

    An estimated floor at its lower bound 0 did not make chi2 = dof: the stated
    covariances alone already gave ``chi2 <= dof``, so the fit is judged as one with
    stated noise (the two-sided band; its lower side is then a real check: sigmas
    that are too large fall below it)."""
    if noise is None or noise.weights == "scatter":
        return result.quality("scatter", scale=scale)
    if noise.fitted and noise.floor > 0:
        return result.quality("fitted")
    source = {"sigma": "the star list's sigma column",
              "covariance": "the star list's sigma_x, sigma_y, rho_xy columns"}[noise.weights]
    if noise.source == "given":
        source += " plus the given error floor"
    elif noise.fitted:
        source += ", with the estimated error floor at its lower bound 0"
    return result.quality("stated", sigma_source=source)


def with_suspect(quality: FitQuality, sentence: str) -> FitQuality:
    """``quality`` with ``sentence`` added to its chi2-above-the-band warning (if any)."""
    import dataclasses

    if not quality.noise_checked or quality.chi2_in_band or \
            quality.reduced_chi2 < quality.band[1]:
        return quality
    out = [(w.rstrip(".") + f". {sentence}.") if w.startswith("chi2 / dof = ") and
           " is above " in w else w for w in quality.warnings]
    return dataclasses.replace(quality, warnings=tuple(out))
