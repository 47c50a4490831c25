"""Calibration of a framing sensor of the Shuster & Lopes kind from a star list of many frames.

:func:`calibrate_focal_plane` fits the sensor of
:mod:`alignest.instruments.shuster_lopes` -- a rotation correction ``theta`` and a
polynomial distortion of order ``N`` with a named constraint set (eq 26
``shuster-lopes``, ``orthogonal``, ...) -- to the measured points of a star list
(``frame, star, x, y[, sigma, note]``; one frame per exposure):

``known`` attitude (``--attitude known``)
    An attitude file gives each frame's rotation ``A_k`` from inertial to
    sensor axes. ``theta`` is the alignment correction (global: one for all
    frames) and the distortion is global: every parameter is global (Shuster &
    Lopes, "The measurement model"). All rows then share one parameter vector
    and are evaluated as one block (the chain's fused path).
``estimated`` attitude (``--attitude estimated``)
    ``theta_k`` is frame ``k``'s attitude correction (eq 46), frame-specific; the
    distortion is global. Rows are evaluated frame by frame
    (:class:`~alignest.calibration.focal_plane_model.FramedSensorModel`).

Both are solved by the Schur batch (:func:`~alignest.estimation.schur.solve_schur`,
Levenberg-Marquardt: frames eliminated in closed form, cost linear in the number
of frames; with every parameter global it is the plain batch solution) or, with
``kalman=True``, by the iterated Kalman filter
(:func:`~alignest.estimation.kalman.solve_kalman`, frames in star-list order,
passes until converged).

Pipeline
--------
1. **Units.** ``x, y`` are specific focal-plane coordinates (``X/f``, eq 5) or,
   with a :class:`PixelGeometry`, pixels: ``x_fp = (x - cx) / F``,
   ``y_fp = (y - cy) / F`` (sigma divided by ``F``), pixel axes along the sensor
   x and y axes.
2. **Rows.** Each identified row is looked up in the catalog (its ``star``, or
   an identifier in another column); an unknown identifier is an error naming
   file, line and star. Catalog directions are propagated to the observation
   epoch. Unidentified blips are excluded and reported -- unless a match radius
   is given (2b).
2b. **Identification** (``match_radius``,
   :mod:`~alignest.calibration.focal_plane_identify`). Each frame's a priori
   attitude is the attitude file's, or QUEST on the frame's identified stars (at
   least two; a frame with fewer is noted and its blips stay unidentified). The
   catalog stars brighter than ``mag_limit`` are predicted at ``focal(A*_k V)``
   (no distortion) in front of the sensor and inside the field, and the frame's
   blips are matched to them within the radius; ambiguous matches (runner-up
   within ``match_ratio`` x the nearest distance) and matches to a star already
   identified in the frame stay unidentified. Matched rows then enter the fit
   like identified ones.
3. **Attitudes.** With an attitude file every frame of the star list must be in
   it (an error names the file and the missing frame). Every frame with two or
   more stars also gets a QUEST attitude from its own stars
   (:func:`~alignest.estimation.attitude.solve_wahba`, directions of the measured
   points, distortion neglected); the file's attitude of a frame must agree with
   it to ``attitude_tolerance_deg`` (default 1 degree), else an error names
   file, line, frame and angle, and says whether the transpose or a scalar-first
   quaternion would fit. Without a file (estimated attitude only) the QUEST
   attitudes are the a priori attitudes ``A*_k`` (eq 41).
4. **A priori points.** ``x = focal(A_k V)`` (eqs 6, 40, 44); a star behind the
   sensor with the a priori attitude is excluded and reported.
5. **Frames.** With estimated attitude a frame needs at least two stars (its
   three angles); a sparser frame is an error naming the file, the frame and
   its lines, or is dropped and reported with ``drop_sparse_frames``.
6. **Fit.** Levenberg-Marquardt with analytic Jacobians from ``theta = 0`` and
   zero distortion, wrapped by the outlier rule of
   :func:`~alignest.estimation.robust.reject_outliers` (reject the worst row
   while its error exceeds ``k`` times the RMS, ``k = 3``).
7. **Uncertainties.** With a ``sigma`` column the stated noise is used
   unscaled; without one the rows are weighted equally (by the scatter of a first
   fit, so that the convergence tests in sigmas mean what they say) and the
   covariance is scaled by ``s^2 = sum |r|^2 / (2 n_used - n_free)``, ``n_free``
   counting every frame's angles.
8. **Observability.** The report of
   :func:`~alignest.estimation.observability.observability_report` on the global
   parameters at the solution, frames marginalised (the Schur-reduced
   information ``S = V - sum_k W_k U_k^-1 W_k^T`` with estimated attitude), with
   the findings in words (:func:`explain_observability`).

RMS is ``sqrt(sum_i |r_i|^2 / n_used)`` in the star list's units (and in arcsec).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .._validation import check_order
from ..constraints import ConstraintSet, constraint_set
from ..errors import InputError, InsufficientDataError, UnobservableError
from ..estimation.observability import ObservabilityReport, observability_report
from ..estimation.problem import MeasurementProblem
from ..estimation.result import EstimationResult
from ..geometry.focal_plane import focal_to_unit, unit_to_focal
from ..geometry.monomials import coefficient_names, parse_coefficient_name
from ..geometry.rotations import nearest_rotation, rotation_matrix, rotation_vector_from_matrix
from ..geometry.star_field import STAR_DISTRIBUTIONS
from ..instruments.shuster_lopes import THETA_NAMES, sensor_chain, sensor_layout
from ..params import Layout
from ..stars.attitude_file import AttitudeFile, matrix_to_quaternion, quaternion_to_matrix
from ..stars.catalog import ARCSEC_PER_RAD, Catalog, julian_year
from ..stars.identify import DEFAULT_AMBIGUITY_RATIO
from ..stars.readers import load_catalog
from ..stars.starlist import StarList
from .focal_plane_identify import (
    DEFAULT_MAG_LIMIT,
    MAG_LIMIT_MARGIN,
    FocalPlaneIdentification,
    identify_blips,
)

__all__ = [
    "PixelGeometry",
    "FocalPlaneResidual",
    "FrameAttitude",
    "FocalPlaneCalibration",
    "calibrate_focal_plane",
    "explain_observability",
    "reduced_information",
    "THETA_DESCRIPTIONS",
]

AttitudeMode = Literal["known", "estimated"]

THETA_DESCRIPTIONS = {
    "theta1": "rotation about the sensor x axis",
    "theta2": "rotation about the sensor y axis",
    "theta3": "rotation about the boresight (roll)",
}
#: the first-order rotation signature of eq 20: coefficient -> (theta, sign)
_EQ20 = {"b00": ("theta1", 1), "a11": ("theta1", 1), "b02": ("theta1", 1),
         "a00": ("theta2", -1), "a20": ("theta2", -1), "b11": ("theta2", -1),
         "a01": ("theta3", 1), "b10": ("theta3", -1)}
#: a frame's three angles need this many stars
MIN_STARS_ESTIMATED = 2
#: focal-plane coordinates beyond this (72 deg off axis) are taken for pixels given without
#: --focal-px
MAX_FOCAL_PLANE = 3.0


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True)
class PixelGeometry:
    """Pixel coordinates of the star list: ``x_fp = (x - cx) / F``, ``y_fp = (y - cy) / F``.

    Attributes
    ----------
    focal_px : float
        Focal length in pixels ``F`` (px per focal-plane unit).
    centre : (float, float)
        Pixel ``(cx, cy)`` where the a priori boresight (sensor +z) meets the
        detector, in the star list's pixel coordinates.
    """

    focal_px: float
    centre: tuple[float, float]

    def __post_init__(self):
        f = float(self.focal_px)
        if not (np.isfinite(f) and f > 0):
            raise InputError(f"--focal-px must be a positive number of pixels, got "
                             f"{self.focal_px!r}")
        try:
            cx, cy = (float(v) for v in self.centre)
        except (TypeError, ValueError):
            raise InputError(f"--centre must be two numbers CX,CY, got {self.centre!r}") \
                from None
        if not (np.isfinite(cx) and np.isfinite(cy)):
            raise InputError(f"--centre must be finite, got {self.centre!r}")
        object.__setattr__(self, "focal_px", f)
        object.__setattr__(self, "centre", (cx, cy))

    def to_focal(self, xy: np.ndarray) -> np.ndarray:
        return (np.asarray(xy, dtype=float) - np.array(self.centre)) / self.focal_px

    def to_pixels(self, xy: np.ndarray) -> np.ndarray:
        return np.array(self.centre) + self.focal_px * np.asarray(xy, dtype=float)


@dataclass(frozen=True)
class FocalPlaneResidual:
    """One star-list row in the fit (values in the star list's units).

    Attributes
    ----------
    row : int
        Row index in the star list.
    line : int or None
        Line of the star-list file.
    frame : int or str
        Frame label.
    star, catalog_id : str
        Identifier as in the list, and under which the catalog knows it.
    x, y : float
        Measured point.
    x_model, y_model : float
        Predicted point.
    error : float
        ``|measured - predicted|``.
    discarded : bool
    reason : str
        Why it was discarded (``""`` when used).
    note : str
    """

    row: int
    line: int | None
    frame: int | str
    star: str
    catalog_id: str
    x: float
    y: float
    x_model: float
    y_model: float
    error: float
    discarded: bool
    reason: str
    note: str


@dataclass(frozen=True)
class FrameAttitude:
    """The a priori and the calibrated attitude of one frame.

    Attributes
    ----------
    label : int or str
    n_stars : int
        Rows of the frame in the fit (used and discarded).
    n_used : int
    apriori : ndarray, shape (3, 3)
        ``A*_k`` (inertial -> a priori sensor axes): the attitude file's, or QUEST's.
    apriori_source : str
    theta : ndarray, shape (3,)
        Correction ``theta`` with ``A_k = R(theta) A*_k`` (rad): the frame's own
        (estimated attitude) or the global alignment correction (known attitude).
    theta_sigma : ndarray, shape (3,)
        Its 1-sigma (rad).
    attitude : ndarray, shape (3, 3)
        Calibrated attitude ``R(theta) A*_k``, inertial -> sensor.
    quaternion : ndarray, shape (4,)
        The same, ``(q1, q2, q3, q4)`` scalar last, ``q4 >= 0``.
    rms : float
        RMS error of the frame's used rows (star-list units; NaN if none).
    check_deg : float or None
        Angle between the attitude file's attitude and the frame's own QUEST
        attitude, degrees (None without a file or with fewer than two stars).
    """

    label: int | str
    n_stars: int
    n_used: int
    apriori: np.ndarray
    apriori_source: str
    theta: np.ndarray
    theta_sigma: np.ndarray
    attitude: np.ndarray
    quaternion: np.ndarray
    rms: float
    check_deg: float | None

    def to_json(self) -> dict:
        return {
            "frame": self.label, "n_stars": int(self.n_stars), "n_used": int(self.n_used),
            "apriori_source": self.apriori_source,
            "theta": [float(v) for v in self.theta],
            "theta_sigma": [float(v) for v in self.theta_sigma],
            "quaternion": [float(v) for v in self.quaternion],
            "matrix": np.asarray(self.attitude, dtype=float).tolist(),
            "rms": None if not np.isfinite(self.rms) else float(self.rms),
            "attitude_check_deg": None if self.check_deg is None else float(self.check_deg),
        }


@dataclass(frozen=True)
class FocalPlaneCalibration:
    """Result of :func:`calibrate_focal_plane`.

    Attributes
    ----------
    order : int
    constraints : ConstraintSet
    attitude_mode : {"known", "estimated"}
    estimator : str
        ``"schur"`` or ``"kalman"`` (``estimate.method`` has the variant).
    names : tuple of str
        Global parameters (theta1..3 with known attitude, then every ``a_ij``,
        ``b_ij``), model order.
    values : dict of str to float
    sigma : dict of str to float or None
        1-sigma (None for fixed parameters).
    status : dict of str to str
        ``"free"``, ``"fixed"`` or ``"tied"``.
    units : str
        ``"focal-plane units"`` or ``"px"`` (x, y, residuals, RMS).
    pixels : PixelGeometry or None
    frames : tuple of FrameAttitude
        Frames in the fit, star-list order.
    rms : float
        ``sqrt(sum |r|^2 / n_used)`` in ``units``.
    rms_arcsec : float
        The same in arcsec (1 focal-plane unit = 1 rad at the centre).
    n_used, n_discarded : int
    residuals : tuple of FocalPlaneResidual
    observability : ObservabilityReport
        Global parameters at the solution, frames marginalised.
    observability_words : tuple of str
    exclusions : tuple of str
        Rows and frames left out before the fit, with the reason.
    notes : tuple of str
        Other remarks (attitude-file frames without stars...).
    sigma_source : str
    scale : float
        Factor applied to the estimator's 1-sigmas (1 with a sigma column).
    catalog_name : str
    epoch : float
    fov_deg : float or None
    distribution : str
    estimate : EstimationResult
    layout : Layout
    starlist : StarList
        The star list, with the ``star`` of blips identified by matching filled in.
    attitude_file : AttitudeFile or None
    identifications : tuple of FocalPlaneIdentification
        One per unidentified blip when ``match_radius`` was given (else empty).
    match_radius : float or None
        Match radius, star-list units (None: no identification).
    match_ratio : float
    mag_limit : float or None
        Magnitude limit of the candidates (None without identification).
    mag_limit_source : str
        How it was chosen.
    """

    order: int
    constraints: ConstraintSet
    attitude_mode: AttitudeMode
    estimator: str
    names: tuple[str, ...]
    values: dict
    sigma: dict
    status: dict
    units: str
    pixels: PixelGeometry | None
    frames: tuple[FrameAttitude, ...]
    rms: float
    rms_arcsec: float
    n_used: int
    n_discarded: int
    residuals: tuple[FocalPlaneResidual, ...]
    observability: ObservabilityReport
    observability_words: tuple[str, ...]
    exclusions: tuple[str, ...]
    notes: tuple[str, ...]
    sigma_source: str
    scale: float
    catalog_name: str
    epoch: float
    fov_deg: float | None
    distribution: str
    estimate: EstimationResult = field(repr=False)
    layout: Layout = field(repr=False)
    starlist: StarList = field(repr=False)
    attitude_file: AttitudeFile | None = field(default=None, repr=False)
    identifications: tuple[FocalPlaneIdentification, ...] = ()
    match_radius: float | None = None
    match_ratio: float = DEFAULT_AMBIGUITY_RATIO
    mag_limit: float | None = None
    mag_limit_source: str = ""

    @property
    def condition_number(self) -> float | None:
        return self.observability.condition_number

    def frame(self, label) -> FrameAttitude:
        for f in self.frames:
            if f.label == label:
                return f
        raise InputError(f"no frame {label!r} in the calibration (frames: "
                         f"{[f.label for f in self.frames[:5]]}...)")

    def unit_of(self, name: str) -> str:
        return "rad" if name in THETA_NAMES else "focal-plane units"

    def parameters_json(self) -> dict:
        """``{NAME: {"value", "sigma", "fixed", "tied", "unit"}}``."""
        return {n: {"value": float(self.values[n]), "sigma": self.sigma[n],
                    "fixed": self.status[n] == "fixed", "tied": self.status[n] == "tied",
                    "unit": self.unit_of(n)} for n in self.names}

    def constraints_json(self) -> dict:
        cs = self.constraints
        return {"name": cs.name, "description": cs.description,
                "fixed": {k: float(v) for k, v in cs.fixed.items()},
                "ties": {k: {"terms": dict(t.terms), "offset": float(t.offset)}
                         for k, t in cs.ties.items()}}

    def correlation_json(self) -> dict:
        """``{"names", "matrix"}``: the correlation of the free parameters at the solution."""
        return self.observability.correlation_json()

    def to_json(self) -> dict:
        """The ``calibration.json`` object (keys in docs/star_tracker_calibration.md)."""
        est = self.estimate
        return {
            "model": "focal-plane",
            "order": int(self.order),
            "constraints": self.constraints_json(),
            "attitude": self.attitude_mode,
            "estimator": est.method,
            "units": self.units,
            "focal_px": None if self.pixels is None else self.pixels.focal_px,
            "centre": None if self.pixels is None else list(self.pixels.centre),
            "catalog": self.catalog_name,
            "epoch": float(self.epoch),
            "parameters": self.parameters_json(),
            "frames": [f.to_json() for f in self.frames],
            "rms": float(self.rms),
            "rms_arcsec": float(self.rms_arcsec),
            "n_used": int(self.n_used),
            "n_discarded": int(self.n_discarded),
            "n_frames": len(self.frames),
            "chi2": float(est.chi2) / self.scale**2,
            "dof": int(est.dof),
            "sigma_scale": float(self.scale),
            "residuals": [
                {"frame": r.frame, "star": r.star, "x": r.x, "y": r.y, "x_model": r.x_model,
                 "y_model": r.y_model, "error": r.error, "discarded": r.discarded}
                for r in self.residuals],
            "correlation": self.correlation_json(),
            "condition_number": (None if self.condition_number is None
                                 else float(self.condition_number)),
            "observability": self.observability.to_json(),
            **({} if self.match_radius is None else
               {"identifications": self.identifications_json()}),
        }

    def identifications_json(self) -> dict:
        """``{"match_radius", "units", "ratio", "mag_limit", "mag_limit_source", "counts",
        "blips"}`` (the ``identifications`` key, present only with a match radius)."""
        counts: dict[str, int] = {}
        for m in self.identifications:
            counts[m.status] = counts.get(m.status, 0) + 1
        return {"match_radius": self.match_radius, "units": self.units,
                "ratio": float(self.match_ratio),
                "mag_limit": None if self.mag_limit is None else float(self.mag_limit),
                "mag_limit_source": self.mag_limit_source, "counts": counts,
                "blips": [m.to_json() for m in self.identifications]}


# ------------------------------------------------------------------------------ helpers
def _line(starlist: StarList, i) -> int | None:
    return None if starlist.line_numbers is None else int(starlist.line_numbers[int(i)])


def _row_where(starlist: StarList, i: int) -> str:
    star = starlist.star[i] or "unidentified blip"
    return f"{starlist.where(i)} (frame {starlist.frame[i]!r}, {star})"


def _frame_lines(starlist: StarList, rows: np.ndarray, limit: int = 6) -> str:
    lines = [_line(starlist, r) for r in rows]
    if any(v is None for v in lines):
        shown = ", ".join(str(int(r)) for r in rows[:limit])
        return f"rows {shown}" + (" ..." if len(rows) > limit else "")
    shown = ", ".join(str(v) for v in lines[:limit])
    return ("line " if len(lines) == 1 else "lines ") + shown + (" ..." if len(lines) > limit
                                                                 else "")


def _check_match_options(radius, ratio, mag_limit, pixels: PixelGeometry | None
                         ) -> float | None:
    """The match radius in star-list units (None: no identification), options checked."""
    unit = "px" if pixels is not None else "focal-plane units"
    if radius is None:
        r = None
    else:
        try:
            r = float(radius)
        except (TypeError, ValueError):
            raise InputError(f"--match-radius must be a number ({unit}), got {radius!r}") \
                from None
        if not (np.isfinite(r) and r >= 0):
            raise InputError(f"--match-radius must be >= 0 in the star list's units ({unit}; "
                             f"0: no identification), got {radius!r}")
        if pixels is None and r >= 1.0:
            raise InputError(f"--match-radius {radius!r} is in focal-plane units here (x = X/f, "
                             "1 = 45 deg off axis): for pixels give --focal-px F and --centre "
                             "CX,CY")
        r = r if r > 0 else None
    q = float(ratio)
    if not (np.isfinite(q) and q >= 1):
        raise InputError(f"the match ratio must be a number >= 1, got {ratio!r}")
    if mag_limit is not None and not np.isfinite(float(mag_limit)):
        raise InputError(f"--mag-limit must be a finite magnitude, got {mag_limit!r}")
    return r


def _short(m: FocalPlaneIdentification, pixels: PixelGeometry | None) -> str:
    """The reason a blip stayed unidentified, for the exclusion line."""
    unit = "px" if pixels is not None else "focal-plane units"
    if m.status == "no-attitude":
        return m.reason
    if m.status == "none":
        return "no catalog star within the match radius"
    what = {"ambiguous": "ambiguous", "conflict": "another blip claims the same star",
            "taken": f"{m.nearest} is already identified in the frame"}.get(m.status, m.status)
    return (f"{what}, nearest {m.nearest} at {m.distance:.4g} {unit}, runner-up at "
            f"{m.runner_up:.4g} {unit}")


def _identify_step(starlist: StarList, cat: Catalog, ep: float, cat_index: np.ndarray,
                   frame_all: np.ndarray, labels_all: list, xy_all: np.ndarray,
                   sig_all: np.ndarray | None, attitude_file: AttitudeFile | None,
                   radius_fp: float, unit_scale: float, ratio: float,
                   mag_limit: float | None, notes: list[str]
                   ) -> tuple[list[FocalPlaneIdentification], float, str]:
    """Step 2b: a priori attitudes of the frames with unidentified blips, then matching.

    The a priori attitude of a frame is QUEST on its identified stars (at least
    :data:`MIN_STARS_ESTIMATED`, not collinear), which holds the sensor's alignment;
    else, with an attitude file, the file's attitude turned by the mean rotation
    from the file to QUEST over the frames that have both; frames without either
    are noted. Returns the records, the magnitude limit used (None: the catalog has
    no magnitudes) and how it was chosen.
    """
    unid = np.flatnonzero(cat_index < 0)
    ident = np.flatnonzero(cat_index >= 0)
    if not np.any(np.isfinite(cat.mag)):
        mag, how = None, "the catalog has no magnitudes: every star is a candidate"
    elif mag_limit is not None:
        mag, how = float(mag_limit), "given (--mag-limit)"
    else:
        mags = cat.mag[cat_index[ident]] if ident.size else np.zeros(0)
        mags = mags[np.isfinite(mags)]
        if mags.size:
            mag = float(mags.max()) + MAG_LIMIT_MARGIN
            how = (f"the faintest identified star ({mags.max():.2f}) + {MAG_LIMIT_MARGIN:g} "
                   "mag")
        else:
            mag, how = DEFAULT_MAG_LIMIT, "default (no identified star has a magnitude)"
    if unid.size == 0:
        return [], mag, how
    k_all = len(labels_all)
    need = np.unique(frame_all[unid])
    apriori = np.full((k_all, 3, 3), np.nan)
    why: dict[int, str] = {}
    src = str(starlist.path) if starlist.path is not None else "the star list"
    # QUEST on each frame's identified stars: the best prediction where it exists (it
    # holds the attitude and the alignment, and the mean distortion of the frame)
    quest = np.full((k_all, 3, 3), np.nan)
    ok = np.zeros(k_all, dtype=bool)
    if ident.size:
        v = cat.unit_vectors(ep, indices=cat_index[ident])
        w, _ = focal_to_unit(xy_all[ident], jacobian=False)
        weights = np.ones(ident.size) if sig_all is None else sig_all[ident] ** -2.0
        quest, ok = frame_quest(v, w, frame_all[ident], k_all, weights)
    if attitude_file is not None:
        # frames without a QUEST attitude: the file's, turned by the mean rotation from the
        # file to QUEST over the frames that have both (the sensor's alignment, which the
        # file does not hold)
        index = attitude_file.index()
        entry = {k: index.get(labels_all[k]) for k in range(k_all)}
        both = [k for k in range(k_all) if ok[k] and entry[k] is not None]
        turn = np.eye(3)
        if both:
            turn = nearest_rotation(sum(quest[k] @ attitude_file.matrices[entry[k]].T
                                        for k in both))
        for k in need.tolist():
            if ok[k]:
                apriori[k] = quest[k]
            elif entry[k] is None:
                why[k] = f"frame {labels_all[k]!r} is not in the attitude file"
            else:
                apriori[k] = turn @ attitude_file.matrices[entry[k]]
    else:
        counts = np.bincount(frame_all[ident], minlength=k_all)
        for k in need.tolist():
            if ok[k]:
                apriori[k] = quest[k]
            elif counts[k] < MIN_STARS_ESTIMATED:
                why[k] = (f"the a priori attitude comes from QUEST on the frame's identified "
                          f"stars, which needs at least {MIN_STARS_ESTIMATED}; the frame has "
                          f"{int(counts[k])}")
            else:
                why[k] = "the frame's identified stars are collinear (no QUEST attitude)"
    for k, text in why.items():
        mine = unid[frame_all[unid] == k]
        notes.append(f"{src}: frame {labels_all[k]!r} ({_frame_lines(starlist, mine)}): "
                     f"{mine.size} unidentified blip(s) not matched: {text}")
    taken = {(int(frame_all[i]), int(cat_index[i])) for i in ident.tolist()}
    out = identify_blips(starlist, unid, frame_all, xy_all, apriori, cat, ep,
                         radius_fp=radius_fp, mag_limit=mag, taken=taken,
                         unit_scale=unit_scale, ratio=ratio, no_attitude=why)
    return out, mag, how


def frame_quest(v: np.ndarray, w: np.ndarray, frame: np.ndarray, n_frames: int,
                weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """QUEST attitude of every frame with at least two rows (vectorised, padded).

    Parameters
    ----------
    v, w : ndarray, shape (n, 3)
        Catalog (inertial) and measured (sensor) unit vectors.
    frame : ndarray of int, shape (n,)
    n_frames : int
    weights : ndarray, shape (n,)
        ``sigma^-2`` (rad^-2).

    Returns
    -------
    attitude : ndarray, shape (n_frames, 3, 3)
        NaN for frames with fewer than two rows.
    ok : ndarray of bool, shape (n_frames,)
    """
    from ..estimation.attitude import solve_wahba

    counts = np.bincount(frame, minlength=n_frames)
    ok = counts >= 2
    out = np.full((n_frames, 3, 3), np.nan)
    if not np.any(ok):
        return out, ok
    keep = ok[frame]
    fr, vv, ww, aa = frame[keep], v[keep], w[keep], weights[keep]
    idx = np.flatnonzero(ok)
    pos_of = np.full(n_frames, -1)
    pos_of[idx] = np.arange(len(idx))
    f2 = pos_of[fr]
    order = np.argsort(f2, kind="stable")
    c = np.bincount(f2, minlength=len(idx))
    starts = np.concatenate([[0], np.cumsum(c)[:-1]])
    slot = np.arange(len(f2)) - starts[f2[order]]
    n_max = int(c.max())
    ref = np.zeros((len(idx), n_max, 3))
    ref[..., 2] = 1.0
    obs = ref.copy()
    wt = np.zeros((len(idx), n_max))
    ref[f2[order], slot] = vv[order]
    obs[f2[order], slot] = ww[order]
    wt[f2[order], slot] = aa[order]
    try:
        sol = solve_wahba(ref, obs, weights=wt, method="quest")
    except UnobservableError:
        ok2 = ok.copy()
        att = np.full((len(idx), 3, 3), np.nan)
        for j in range(len(idx)):
            try:
                att[j] = solve_wahba(ref[j], obs[j], weights=wt[j], method="quest").attitude
            except UnobservableError:
                ok2[idx[j]] = False
        out[idx] = att
        return out, ok2
    out[idx] = sol.attitude
    return out, ok


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of ``a b^T``, degrees (..., )."""
    return np.degrees(np.linalg.norm(rotation_vector_from_matrix(a @ np.swapaxes(b, -1, -2)),
                                     axis=-1))


def _attitude_hint(att: AttitudeFile, entry: int, quest: np.ndarray, tol: float) -> str:
    """Which misreading of the file would fit the stars (transpose, scalar-first)."""
    m = att.matrices[entry]
    alternatives = [("the transposed matrix (sensor -> inertial given instead of "
                     "inertial -> sensor)", m.T)]
    if att.form == "quaternion":
        q = matrix_to_quaternion(m)
        # the same four numbers read as scalar-first (q0, q1, q2, q3)
        alternatives.append(("a scalar-first quaternion (q0, q1, q2, q3)",
                             quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]]))))
        alternatives.append(("a scalar-first quaternion of the inverse rotation",
                             quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]])).T))
    for text, alt in alternatives:
        if float(_angle_deg(alt, quest)) <= tol:
            return f"; the stars fit {text}"
    return ("; the file's attitude, a wrong frame label or wrong star identifications "
            "are suspect")


def reduced_information(jg: np.ndarray, jf: np.ndarray, frame: np.ndarray, n_frames: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Schur-reduced information of the globals, frames eliminated.

    Parameters
    ----------
    jg : ndarray, shape (n, n_out, n_g)
        Whitened Jacobian of the rows with respect to the free globals.
    jf : ndarray, shape (n, n_out, n_f)
        With respect to each row's own frame parameters.
    frame : ndarray of int, shape (n,)
    n_frames : int

    Returns
    -------
    S : ndarray, shape (n_g, n_g)
        ``V - sum_k W_k U_k^-1 W_k^T``.
    U : ndarray, shape (n_frames, n_f, n_f)
        ``sum J_fk^T J_fk`` per frame.
    WT : ndarray, shape (n_frames, n_f, n_g)
        ``sum J_fk^T J_g`` per frame.
    """
    ng, nf = jg.shape[-1], jf.shape[-1]
    V = np.einsum("roi,roj->ij", jg, jg)
    if nf == 0:
        return V, np.zeros((n_frames, 0, 0)), np.zeros((n_frames, 0, ng))
    uu = np.einsum("roi,roj->rij", jf, jf).reshape(len(jf), nf * nf)
    wt = np.einsum("roi,roj->rij", jf, jg).reshape(len(jf), nf * ng)
    U = np.zeros((n_frames, nf * nf))
    WT = np.zeros((n_frames, nf * ng))
    np.add.at(U, frame, uu)
    np.add.at(WT, frame, wt)
    U = U.reshape(n_frames, nf, nf)
    WT = WT.reshape(n_frames, nf, ng)
    Y = np.linalg.solve(U, WT)  # U^-1 W^T
    S = V - np.einsum("kfi,kfj->ij", WT, Y)
    return 0.5 * (S + S.T), U, WT


def _report_from_information(S: np.ndarray, names: tuple[str, ...], n_measurements: int
                             ) -> ObservabilityReport:
    lam, vec = np.linalg.eigh(0.5 * (S + S.T))
    root = np.sqrt(np.clip(lam, 0.0, None))[:, None] * vec.T  # root^T root = S
    rep = observability_report(root, names)
    return dataclasses.replace(rep, n_measurements=int(n_measurements))


def _apply_fix(layout: Layout, fix: Mapping[str, float] | None) -> Layout:
    for name, value in (fix or {}).items():
        if name not in layout.names:
            raise InputError(f"unknown parameter {name!r}: the focal-plane model of this order "
                             f"has {', '.join(layout.names)}")
        p = layout.param(name)
        if not p.is_free:
            how = "fixed" if p.fixed else "tied to " + ", ".join(p.tie.terms)
            raise InputError(f"--fix {name}: the constraint set already keeps {name} {how}")
        v = float(value)
        if not np.isfinite(v):
            raise InputError(f"--fix {name}={value}: the value must be finite")
        layout = layout.fix(name, v)
    return layout


def _kalman_solver(diffuse: Mapping[str, float]):
    """A ``solver(problem, **warm_start)`` running the iterated Kalman filter to convergence.

    The filter needs an initial covariance: every free parameter gets the diffuse
    1-sigma of ``diffuse``, centred on its start. To remove the (small) pull of that
    prior, the filter is run a second time centred on its first result.
    """
    from ..estimation.kalman import solve_kalman

    def with_start(problem: MeasurementProblem, g, f) -> MeasurementProblem:
        lay = problem.layout
        vals = {}
        if g is not None:
            vals.update({n: float(v) for n, v in zip(lay.free_global, g, strict=True)})
        if f is not None and lay.n_free_frame:
            f = np.asarray(f, dtype=float)
            vals.update({n: f[:, i].copy() for i, n in enumerate(lay.free_frame)})
        if not vals:
            return problem
        return dataclasses.replace(problem, layout=lay.with_values(vals))

    def solve(problem: MeasurementProblem, initial_global=None, initial_frame=None, **_):
        problem = with_start(problem, initial_global, initial_frame)
        kw = dict(diffuse=dict(diffuse), max_passes=40, pass_tol=1e-7)
        first = solve_kalman(problem, **kw)
        second = with_start(problem, first.x,
                            first.frame_values if problem.layout.n_free_frame else None)
        return solve_kalman(second, **kw, check=False)  # checked by the first run

    return solve


def _schur_solver():
    """Levenberg-Marquardt, frames eliminated (Schur). The observability check runs on the
    first solve only: the outlier rule's warm-started re-solves drop one row each."""
    from ..estimation.schur import solve_schur

    def solve(problem: MeasurementProblem, **kwargs) -> EstimationResult:
        check = "initial_global" not in kwargs
        return solve_schur(problem, method="levenberg-marquardt", check=check, **kwargs)

    return solve


# ------------------------------------------------------------------------ observability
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


# ---------------------------------------------------------------------------- top level
def calibrate_focal_plane(
    starlist: StarList,
    *,
    order: int,
    constraints: str | Mapping | ConstraintSet = "shuster-lopes",
    attitude: AttitudeMode = "known",
    attitude_file: AttitudeFile | None = None,
    catalog: str | Catalog = "hipparcos",
    epoch=None,
    pixels: PixelGeometry | None = None,
    fix: Mapping[str, float] | None = None,
    reject_k: float | None = 3.0,
    fov_deg: float | None = None,
    distribution: str = "uniform-angle",
    kalman: bool = False,
    drop_sparse_frames: bool = False,
    attitude_tolerance_deg: float = 1.0,
    match_radius: float | None = None,
    match_ratio: float = DEFAULT_AMBIGUITY_RATIO,
    mag_limit: float | None = None,
) -> FocalPlaneCalibration:
    """Calibrate a framing sensor from a star list of many frames (module docstring).

    Parameters
    ----------
    starlist : StarList
        ``frame, star, x, y[, sigma]`` rows; x, y in focal-plane units or (with
        ``pixels``) px.
    order : int
        Distortion order, 1-9.
    constraints : str, mapping or ConstraintSet
        ``"shuster-lopes"`` (eq 26), ``"orthogonal"`` (needs ``fov_deg``), ...
    attitude : {"known", "estimated"}
        ``known`` needs ``attitude_file``; ``estimated`` uses it, if given, as the
        a priori attitudes, else QUEST.
    attitude_file : AttitudeFile, optional
    catalog : str or Catalog
        ``"hipparcos"`` (default), ``"bsc5:PATH"``, ``"csv:PATH"``.
    epoch : float or str
        Observation epoch (proper motion). Required.
    pixels : PixelGeometry, optional
    fix : mapping of str to float, optional
        Free parameters held at a value.
    reject_k : float or None
        Outlier factor (None: no rejection).
    fov_deg : float, optional
        Full width of the square field (degrees) for field-dependent constraint
        sets (``orthogonal``).
    distribution : str
        Star distribution assumed by those sets.
    kalman : bool
        Estimate with the iterated Kalman filter instead of the Schur batch.
    drop_sparse_frames : bool
        With estimated attitude, drop (and report) frames with fewer than two
        stars instead of refusing them.
    attitude_tolerance_deg : float
        Largest accepted angle between an attitude-file attitude and the QUEST
        attitude of the frame's own stars (degrees; ``inf`` disables the check).
    match_radius : float or None
        Identify the unidentified blips (step 2b of the module docstring) within
        this radius, in the star list's units (px with ``pixels``, else focal-plane
        units). None or 0: no identification, the blips are excluded.
    match_ratio : float
        Ambiguity ratio (>= 1): a match is kept only if the runner-up is more than
        this many times farther than the nearest prediction. Default 2.
    mag_limit : float or None
        Catalog stars with ``mag <= mag_limit`` are candidates (catalog
        magnitudes, Hipparcos Hp). Default: the faintest identified star plus
        0.5 mag (6.5 if no identified star has a magnitude).

    Returns
    -------
    FocalPlaneCalibration

    Raises
    ------
    InputError
        Unknown identifiers, inconsistent attitude files, bad options (naming
        file, line, frame, star or option).
    InsufficientDataError
        Too few stars for the free parameters, or a frame without enough stars.
    """
    if not isinstance(starlist, StarList):
        raise InputError(f"calibrate_focal_plane needs a StarList, got {type(starlist).__name__}")
    order = check_order(order, "--order")
    if order < 1:
        raise InputError("--order must be at least 1 for the focal-plane model")
    if attitude not in ("known", "estimated"):
        raise InputError(f"--attitude must be 'known' or 'estimated', got {attitude!r}")
    if attitude == "known" and attitude_file is None:
        raise InputError("--attitude known needs --attitude-file FILE (each frame's rotation "
                         "from inertial to sensor axes); without one use --attitude estimated")
    if epoch is None:
        raise InputError("no observation epoch: give --epoch DATE (catalogue positions need it "
                         "for proper motion)")
    ep = julian_year(epoch)
    if distribution not in STAR_DISTRIBUTIONS:
        raise InputError(f"--star-distribution must be one of {list(STAR_DISTRIBUTIONS)}, got "
                         f"{distribution!r}")
    if fov_deg is not None:
        fov_deg = float(fov_deg)
        if not (np.isfinite(fov_deg) and 0 < fov_deg < 180):
            raise InputError(f"--fov-deg must be in (0, 180) degrees, got {fov_deg!r}")
    if constraints == "orthogonal" and fov_deg is None:
        raise InputError("constraint set 'orthogonal' depends on the field of view and the star "
                         "distribution: give --fov-deg (and --star-distribution)")
    if reject_k is not None and not (np.isfinite(reject_k) and reject_k > 0):
        raise InputError(f"the outlier factor k must be a positive number, got {reject_k!r}")
    tol = float(attitude_tolerance_deg)
    if not tol > 0:
        raise InputError(f"the attitude tolerance must be > 0 degrees, got {tol!r}")
    radius = _check_match_options(match_radius, match_ratio, mag_limit, pixels)
    cat = load_catalog(catalog)
    cs = constraint_set(constraints, order, fov_deg=fov_deg, distribution=distribution)
    layout = sensor_layout(order, cs, attitude=attitude)
    layout = _apply_fix(layout, fix)

    # -- rows ----------------------------------------------------------------------------
    cat_index, cat_id = _resolve(starlist, cat)
    exclusions: list[str] = []
    notes: list[str] = []
    labels_all: list = []
    seen: dict = {}
    for lab in starlist.frame.tolist():
        if lab not in seen:
            seen[lab] = len(labels_all)
            labels_all.append(lab)
    frame_all = np.array([seen[lab] for lab in starlist.frame.tolist()], dtype=np.intp)
    xy_all = starlist.xy if pixels is None else pixels.to_focal(starlist.xy)
    sig_all = None
    if starlist.sigma is not None:
        sig_all = starlist.sigma if pixels is None else starlist.sigma / pixels.focal_px
    if pixels is None and len(starlist):
        big = float(np.max(np.abs(xy_all)))
        if big > MAX_FOCAL_PLANE:
            i = int(np.argmax(np.max(np.abs(xy_all), axis=1)))
            raise InputError(
                f"{starlist.where(i)}: x, y reach {big:g}, {np.degrees(np.arctan(big)):.1f} deg "
                "from the boresight in focal-plane units (x = X/f): are they pixels? Give "
                "--focal-px F and --centre CX,CY")
    identifications: list[FocalPlaneIdentification] = []
    mag_used, mag_source = None, ""
    given_ids = cat_index >= 0  # identified in the star list itself (before matching)
    if radius is not None:
        unit_scale = pixels.focal_px if pixels is not None else 1.0
        identifications, mag_used, mag_source = _identify_step(
            starlist, cat, ep, cat_index, frame_all, labels_all, xy_all, sig_all,
            attitude_file, radius / unit_scale, unit_scale, match_ratio, mag_limit, notes)
        matched = [m for m in identifications if m.status == "matched"]
        if matched:
            star = np.array(starlist.star, dtype=object)
            for m in matched:
                star[m.row] = m.star
                cat_index[m.row] = cat.lookup(m.star)
                cat_id[m.row] = m.star
            starlist = starlist.with_stars(star)
    why_left = {m.row: m for m in identifications}
    for i in np.flatnonzero(cat_index < 0):
        m = why_left.get(int(i))
        extra = "" if m is None else f"; identification: {_short(m, pixels)}"
        exclusions.append(f"{_row_where(starlist, int(i))}: unidentified blip: not used "
                          f"(give its catalog identifier in the star column{extra})")
    sel = np.flatnonzero(cat_index >= 0)
    if sel.size == 0:
        raise InsufficientDataError(f"{starlist.path or 'the star list'}: no identified star")
    src = str(starlist.path) if starlist.path is not None else "the star list"
    k_all = len(labels_all)

    def sparse(rows: np.ndarray, why: str) -> np.ndarray:
        """Drop or refuse frames with fewer than two rows (estimated attitude)."""
        if attitude != "estimated":
            return rows
        counts = np.bincount(frame_all[rows], minlength=k_all)
        present = np.zeros(k_all, dtype=bool)
        present[frame_all] = True
        bad = np.flatnonzero(present & (counts < MIN_STARS_ESTIMATED))
        if not bad.size:
            return rows
        if not drop_sparse_frames:
            k = int(bad[0])
            mine = rows[frame_all[rows] == k]  # the rows that count
            if not mine.size:
                mine = np.flatnonzero(frame_all == k)
            more = f"; {bad.size - 1} more frame(s) like it" if bad.size > 1 else ""
            raise InsufficientDataError(
                f"{src}: frame {labels_all[k]!r} ({_frame_lines(starlist, mine)}) has "
                f"{int(counts[k])} {why} star(s): with --attitude estimated a frame needs at "
                f"least {MIN_STARS_ESTIMATED} for its three attitude angles{more}. Identify more "
                "stars, remove the frame, or give --drop-sparse-frames")
        for k in bad:
            mine = rows[frame_all[rows] == k]
            if not mine.size:
                mine = np.flatnonzero(frame_all == k)
            exclusions.append(f"{src}: frame {labels_all[int(k)]!r} "
                              f"({_frame_lines(starlist, mine)}): only {int(counts[k])} {why} "
                              f"star(s), fewer than {MIN_STARS_ESTIMATED}: frame dropped")
        return rows[~np.isin(frame_all[rows], bad)]

    sel = sparse(sel, "identified")
    v_all = np.full((len(starlist), 3), np.nan)
    v_all[sel] = cat.unit_vectors(ep, indices=cat_index[sel])

    # -- attitudes ---------------------------------------------------------------------------
    w_meas, _ = focal_to_unit(xy_all[sel], jacobian=False)
    weights = (np.ones(sel.size) if sig_all is None else sig_all[sel] ** -2.0)
    quest, quest_ok = frame_quest(v_all[sel], w_meas, frame_all[sel], k_all, weights)
    in_fit = np.zeros(k_all, dtype=bool)
    in_fit[frame_all[sel]] = True
    check = np.full(k_all, np.nan)
    sources = [""] * k_all
    if attitude_file is not None:
        fit_labels = [labels_all[k] for k in np.flatnonzero(in_fit)]
        lacking = [lab for lab in fit_labels if lab not in attitude_file.index()]
        if lacking:
            first = int(np.flatnonzero(frame_all == seen[lacking[0]])[0])
            src = f"{src}, line {_line(starlist, first)}" if _line(starlist, first) else src
        mats, entries = attitude_file.for_frames(fit_labels, starlist=src)
        apriori = np.full((k_all, 3, 3), np.nan)
        apriori[in_fit] = mats
        for k, e in zip(np.flatnonzero(in_fit), entries, strict=True):
            sources[k] = f"attitude file, line {attitude_file.lines[e]}"
        # the check uses the stars the star list identified: blips matched with the
        # file's attitude (--match-radius) agree with it by construction
        chk = sel[given_ids[sel]]
        if chk.size == sel.size:
            q_chk, q_chk_ok = quest, quest_ok
        else:
            q_chk, q_chk_ok = frame_quest(
                v_all[chk], focal_to_unit(xy_all[chk], jacobian=False)[0], frame_all[chk],
                k_all, np.ones(chk.size) if sig_all is None else sig_all[chk] ** -2.0)
            unchecked = np.flatnonzero(in_fit & quest_ok & ~q_chk_ok)
            if unchecked.size:
                notes.append(f"{src}: {unchecked.size} frame(s) (e.g. "
                             f"{labels_all[int(unchecked[0])]!r}) have fewer than "
                             f"{MIN_STARS_ESTIMATED} stars identified in the star list itself: "
                             "their attitude-file entries are not checked (their other stars "
                             "were matched with that attitude)")
        both = in_fit & q_chk_ok
        if np.any(both):
            check[both] = _angle_deg(apriori[both], q_chk[both])
            bad = np.flatnonzero(both & (check > tol))
            if bad.size:
                k = int(bad[np.argmax(check[bad])])
                e = attitude_file.index()[labels_all[k]]
                n_k = int(np.sum(frame_all[chk] == k))
                more = (f" ({bad.size - 1} other frame(s) exceed the tolerance too)"
                        if bad.size > 1 else "")
                raise InputError(
                    f"{attitude_file.where(e)}: the attitude differs by {check[k]:.3g} deg from "
                    f"the attitude of the frame's own {n_k} stars (QUEST, tolerance "
                    f"{tol:g} deg){more}"
                    + _attitude_hint(attitude_file, e, q_chk[k], tol))
        unused = [lab for lab in attitude_file.labels if lab not in seen]
        if unused:
            notes.append(f"{attitude_file.path}: {len(unused)} frame(s) without stars in the "
                         f"star list, not used (e.g. {unused[:3]})")
    else:
        apriori = quest
        for k in np.flatnonzero(in_fit):
            n_k = int(np.sum(frame_all[sel] == k))
            sources[k] = f"QUEST from the frame's {n_k} stars"
        lost = np.flatnonzero(in_fit & ~quest_ok)
        if lost.size:
            k = int(lost[0])
            raise InsufficientDataError(
                f"{src}: frame {labels_all[k]!r} "
                f"({_frame_lines(starlist, np.flatnonzero(frame_all == k))}): its stars are "
                "collinear, so they cannot fix the frame's attitude (give --attitude-file)")

    # -- a priori points ---------------------------------------------------------------------
    u0 = np.einsum("rij,rj->ri", apriori[frame_all[sel]], v_all[sel])
    x0, _, valid = unit_to_focal(u0, on_invalid="mask", jacobian=False)
    for k in np.flatnonzero(~valid):
        i = int(sel[k])
        exclusions.append(f"{_row_where(starlist, i)}: the star is behind the sensor (W3 <= 0) "
                          "with the a priori attitude: excluded (wrong identification?)")
    x0_all = np.full((len(starlist), 2), np.nan)
    x0_all[sel] = x0
    sel = sparse(sel[valid], "usable")
    used_frames = np.unique(frame_all[sel])
    fmap = np.full(k_all, -1)
    fmap[used_frames] = np.arange(used_frames.size)
    order_rows = sel[np.argsort(fmap[frame_all[sel]], kind="stable")]
    rows = order_rows
    n_frames = used_frames.size
    fidx = fmap[frame_all[rows]]

    # -- problem and fit -----------------------------------------------------------------------
    from .focal_plane_model import FramedSensorModel

    row_labels = tuple(f"{starlist.star[i]} ({starlist.where(int(i))}, frame "
                       f"{starlist.frame[i]!r})" for i in rows)
    per_frame = attitude == "estimated" or kalman
    # one frame of every row when every parameter is global: the chain's fused path
    model = FramedSensorModel(order, fidx) if per_frame else sensor_chain(order)

    def make_problem(sigma):
        return MeasurementProblem(
            model, layout, x0_all[rows], xy_all[rows],
            frame=fidx if per_frame else np.zeros(rows.size, dtype=int),
            n_frames=n_frames if per_frame else 1, sigma=sigma, row_labels=row_labels)

    n_free = layout.n_free_global + (n_frames if per_frame else 1) * layout.n_free_frame
    if 2 * rows.size < n_free:
        raise InsufficientDataError(
            f"{starlist.path or 'the star list'}: {rows.size} usable star(s) give "
            f"{2 * rows.size} measurements for {n_free} free parameters: lower --order or "
            "add frames")
    warm = {}
    if sig_all is None:
        # no stated noise: the convergence tests are in sigmas, so first find the scatter
        # (a plain fit with unit weights), then weight every row by it
        first = _schur_solver()(make_problem(1.0))
        n_dof = 2 * rows.size - n_free
        s0 = float(np.sqrt(np.sum(first.residuals**2) / n_dof)) if n_dof > 0 else 0.0
        sigma = s0 if np.isfinite(s0) and s0 > 0 else 1.0
        warm = dict(initial_global=first.x, initial_frame=first.frame_values)
    else:
        sigma = sig_all[rows]
    problem = make_problem(sigma)
    if kalman:
        estimator = "kalman"
        diffuse = _diffuse(problem)
        solver = _kalman_solver(diffuse)
    else:
        estimator, solver = "schur", _schur_solver()
    if reject_k is None:
        result = solver(problem, **warm)
    else:
        from ..estimation.robust import reject_outliers

        min_rows = int(np.ceil(n_free / 2))
        result = reject_outliers(solver, problem, k=reject_k,
                                 max_rejections=max(rows.size - min_rows, 0), **warm)

    # -- results -------------------------------------------------------------------------------
    used = np.asarray(result.used, dtype=bool)
    n_used = int(used.sum())
    g = np.asarray(result.x, dtype=float)
    f = np.asarray(result.frame_values, dtype=float)
    res_fp = np.asarray(result.residuals, dtype=float)
    pred_fp = xy_all[rows] - res_fp
    dof = 2 * n_used - n_free
    if sig_all is None:
        s_fit = float(np.sqrt(np.sum(res_fp[used] ** 2) / dof)) if dof > 0 else float("nan")
        sigma_source = (f"rows weighted equally; covariance scaled by the scatter of the fit, "
                        f"s = {s_fit * (pixels.focal_px if pixels else 1.0):.4g} "
                        f"{'px' if pixels else 'focal-plane units'} per axis "
                        f"(2 n_used - n_free = {dof})")
        scale = s_fit / float(sigma)  # the rows were weighted by sigma = the first scatter
        if not (np.isfinite(scale) and scale > 0):
            scale = 1.0
    else:
        scale = 1.0
        sigma_source = "the star list's sigma column (covariance not rescaled)"
    sub = np.flatnonzero(used)
    lin_problem = dataclasses.replace(
        problem, inputs=problem.inputs[sub], measurements=problem.measurements[sub],
        frame=problem.frame[sub],
        sigma=sigma if np.ndim(sigma) == 0 else np.asarray(sigma)[sub],
        row_labels=tuple(problem.row_labels[i] for i in sub))
    lin = lin_problem.linearize(g, f if layout.n_free_frame else None)
    jg = lin.jg / scale
    jf = lin.jf / scale
    S, U, WT = reduced_information(jg, jf, lin_problem.frame, lin_problem.n_frames)
    report = _report_from_information(S, layout.free_global, 2 * n_used)
    # unwhitened, in the star list's units, for the words
    unit_scale = pixels.focal_px if pixels is not None else 1.0
    sig_rows = (np.full(sub.size, float(sigma)) if np.ndim(sigma) == 0
                else np.asarray(sigma)[sub])
    jac_units = lin.jg * (sig_rows * unit_scale)[:, None, None]
    errors_u = np.linalg.norm(res_fp, axis=1) * unit_scale
    rms = float(np.sqrt(np.sum(errors_u[used] ** 2) / max(n_used, 1)))
    rms_fp = float(np.sqrt(np.sum(np.sum(res_fp[used] ** 2, axis=1)) / max(n_used, 1)))
    units = "px" if pixels is not None else "focal-plane units"

    values, sig_out, status = {}, {}, {}
    names = tuple(n for n in layout.names if layout.param(n).scope == "global")
    for n in names:
        p = layout.param(n)
        values[n] = float(result.values[n])
        status[n] = "fixed" if p.fixed else ("tied" if p.tie is not None else "free")
        s = result.sigma[n]
        sig_out[n] = None if s is None else float(s) * scale

    # per-frame attitudes
    theta_idx = [layout.index(n) for n in THETA_NAMES]
    frames_out = []
    full_g = g @ layout.T_global.T + (layout.offset if np.ndim(layout.offset) == 1
                                      else layout.offset[0])
    cov_theta_g = None
    if attitude == "known":
        tg = layout.T_global[theta_idx]
        cov_theta_g = tg @ result.covariance @ tg.T * scale**2
    err_rows = np.linalg.norm(res_fp, axis=1) * unit_scale
    kk = n_frames
    if attitude == "estimated":
        full_f = full_g + f @ layout.T_frame.T  # (K, n_full)
        th_all = full_f[:, theta_idx]
        tf = layout.T_frame[theta_idx]
        cov_all = np.einsum("ai,kij,bj->kab", tf, result.frame_covariance, tf) * scale**2
    else:
        th_all = np.broadcast_to(full_g[theta_idx], (kk, 3))
        cov_all = np.broadcast_to(cov_theta_g, (kk, 3, 3))
    att_all = rotation_matrix(th_all) @ apriori[used_frames]
    q_all = matrix_to_quaternion(att_all)
    sig_all_f = np.sqrt(np.clip(np.diagonal(cov_all, axis1=1, axis2=2), 0.0, None))
    n_rows_f = np.bincount(fidx, minlength=kk)
    n_used_f = np.bincount(fidx, weights=used.astype(float), minlength=kk).astype(int)
    ss_f = np.bincount(fidx, weights=np.where(used, err_rows**2, 0.0), minlength=kk)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms_f = np.sqrt(ss_f / n_used_f)
    for j, k in enumerate(used_frames):
        frames_out.append(FrameAttitude(
            label=labels_all[k], n_stars=int(n_rows_f[j]), n_used=int(n_used_f[j]),
            apriori=apriori[k], apriori_source=sources[k], theta=np.array(th_all[j]),
            theta_sigma=sig_all_f[j], attitude=att_all[j], quaternion=q_all[j],
            rms=float(rms_f[j]) if n_used_f[j] else float("nan"),
            check_deg=None if not np.isfinite(check[k]) else float(check[k])))

    words = explain_observability(report, jac_units, rms, units, attitude_mode=attitude,
                                  constraints=cs.name,
                                  frame_sigma=sig_all_f if attitude == "estimated"
                                  else sig_all_f[:1])
    rejected_reason = {}
    for rej in result.rejected:
        rejected_reason[int(rej.row)] = (
            f"rejected as an outlier: its error was {rej.error * unit_scale:.4g} {units} > "
            f"{reject_k:g} x RMS = {rej.threshold * unit_scale:.4g} {units}")
    to_units = (lambda a: a) if pixels is None else pixels.to_pixels
    pred_u = to_units(pred_fp)
    residuals = []
    for r, i in enumerate(rows):
        reason = "" if used[r] else rejected_reason.get(r, "not used")
        residuals.append(FocalPlaneResidual(
            row=int(i), line=_line(starlist, i), frame=labels_all[frame_all[i]],
            star=str(starlist.star[i]), catalog_id=cat_id[i], x=float(starlist.x[i]),
            y=float(starlist.y[i]), x_model=float(pred_u[r, 0]), y_model=float(pred_u[r, 1]),
            error=float(err_rows[r]), discarded=not bool(used[r]), reason=reason,
            note=str(starlist.note[i])))
    order_back = np.argsort([r.row for r in residuals], kind="stable")
    residuals = [residuals[i] for i in order_back]
    return FocalPlaneCalibration(
        order=order, constraints=cs, attitude_mode=attitude, estimator=estimator,
        names=names, values=values, sigma=sig_out, status=status, units=units, pixels=pixels,
        frames=tuple(frames_out), rms=rms, rms_arcsec=rms_fp * ARCSEC_PER_RAD, n_used=n_used,
        n_discarded=int(rows.size - n_used), residuals=tuple(residuals), observability=report,
        observability_words=tuple(words), exclusions=tuple(exclusions), notes=tuple(notes),
        sigma_source=sigma_source, scale=scale, catalog_name=cat.name, epoch=ep,
        fov_deg=fov_deg, distribution=distribution, estimate=result, layout=layout,
        starlist=starlist, attitude_file=attitude_file,
        identifications=tuple(identifications), match_radius=radius,
        match_ratio=float(match_ratio), mag_limit=mag_used, mag_limit_source=mag_source)


def _resolve(starlist: StarList, cat: Catalog) -> tuple[np.ndarray, list[str]]:
    """Catalog row of every row (-1 unidentified) and the identifier used.

    Each distinct ``star`` identifier is looked up once; rows it does not resolve go to
    :func:`~alignest.calibration.junocam.resolve_identifiers` (other columns, and the
    error naming file, line and star).
    """
    uniq, inv = np.unique(np.asarray(starlist.star, dtype=str), return_inverse=True)
    found = np.array([cat.lookup(u) if (u and u in cat) else -1 for u in uniq.tolist()],
                     dtype=np.intp)
    index = found[inv]
    ids = [str(u) for u in uniq.tolist()]
    used_id = [ids[j] if index[i] >= 0 else "" for i, j in enumerate(inv.tolist())]
    rest = np.flatnonzero((index < 0) & (np.asarray(starlist.star, dtype=str) != ""))
    if rest.size:
        from .junocam import resolve_identifiers

        idx2, id2 = resolve_identifiers(starlist.subset(rest), cat)
        index[rest] = idx2
        for k, i in enumerate(rest.tolist()):
            used_id[i] = id2[k]
    return index, used_id


def _diffuse(problem: MeasurementProblem) -> dict[str, float]:
    """Diffuse 1-sigmas for the Kalman filter: 1e3 x each parameter's sigma at the start."""
    lay = problem.layout
    lin = problem.linearize()
    S, U, _ = reduced_information(lin.jg, lin.jf, problem.frame, problem.n_frames)
    out = {}
    try:
        cov = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        raise UnobservableError("the information matrix of the global parameters is singular "
                                "at the start") from None
    for i, n in enumerate(lay.free_global):
        out[n] = 1e3 * float(np.sqrt(max(cov[i, i], 1e-300)))
    if lay.n_free_frame:
        ucov = np.linalg.inv(U)
        sig = np.sqrt(np.clip(np.diagonal(ucov, axis1=1, axis2=2), 1e-300, None))
        for i, n in enumerate(lay.free_frame):
            out[n] = 1e3 * float(np.median(sig[:, i]))
    return out


def coefficient_values(cal: FocalPlaneCalibration) -> dict[str, float]:
    """Every distortion coefficient ``a_ij``, ``b_ij`` of a calibration, by name."""
    return {n: cal.values[n] for n in coefficient_names(cal.order)}
