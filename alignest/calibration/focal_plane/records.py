"""The records of a focal-plane calibration: pixel geometry, residual rows, frames, result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ...constraints import ConstraintSet
from ...errors import InputError
from ...estimation.fit_quality import FitQuality
from ...estimation.observability import ObservabilityReport
from ...estimation.result import EstimationResult
from ...params import Layout
from ...stars.attitude_file import AttitudeFile
from ...stars.identify import DEFAULT_AMBIGUITY_RATIO
from ...stars.starlist import StarList
from ..focal_plane_identify import FocalPlaneIdentification
from .intrinsics import Intrinsics
from .models import SensorModel
from .noise import NoiseModel

__all__ = ["AttitudeMode", "PixelGeometry", "FocalPlaneResidual", "FrameAttitude",
           "FocalPlaneCalibration", "coefficient_values", "MIN_STARS_ESTIMATED",
           "MAX_FOCAL_PLANE"]

AttitudeMode = Literal["known", "estimated"]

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
    disagreement_deg, disagreement_sigma : float or None
        Known attitude only: the angle between ``R(theta) A_file`` and the
        frame's own attitude fitted through the calibrated model, degrees, and
        its Mahalanobis distance in the frame's own 1-sigmas (None otherwise).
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
    disagreement_deg: float | None = None
    disagreement_sigma: float | None = None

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
            "attitude_disagreement_deg": self.disagreement_deg,
            "attitude_disagreement_sigma": self.disagreement_sigma,
        }


@dataclass(frozen=True)
class FocalPlaneCalibration:
    """Result of :func:`calibrate_focal_plane`.

    Attributes
    ----------
    order : int or None
        Polynomial order (None for Brown-Conrady).
    distortion : {"polynomial", "brown-conrady"}
    intrinsics : Intrinsics
        Focal length and principal point derived from the fit.
    noise : NoiseModel
        How the rows were weighted, and the error floor.
    constraints : ConstraintSet
    attitude_mode : {"known", "estimated"}
    estimator : str
        ``"schur"`` or ``"kalman"`` (``estimate.method`` has the variant).
    names : tuple of str
        Global parameters (theta1..3 with known attitude, then every ``a_ij``,
        ``b_ij``, or ``k1, k2, k3, p1, p2, dfocal, ppx, ppy``), model order.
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
        The same in arcsec: the focal-plane RMS over the fitted focal scale
        (``intrinsics.focal_scale``; 1 focal-plane unit of the fitted camera = 1 rad
        at the centre), independent of the a priori focal length.
    n_used, n_discarded : int
    residuals : tuple of FocalPlaneResidual
    observability : ObservabilityReport
        Global parameters at the solution, frames marginalised.
    observability_words : tuple of str
    exclusions : tuple of str
        Rows and frames left out before the fit, with the reason, one per row
        (calibration.json ``exclusions``).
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
    quality : FitQuality or None
        The judgement of the final fit (converged, chi-square against its band);
        :func:`calibrate_focal_plane` always sets it (None only for a record built by
        hand: its JSON then has no fit-quality keys).
    warnings : tuple of str
        Everything the user must see (``alignest: warning: ...``): the fit's
        quality, parameters not determined in practice, ``exclusions`` (the
        unidentified blips in one line, or as a note in an extracted list) and
        ``notes``. Remarks that are not warnings are ``quality.notes``
        (``alignest: note: ...``; calibration.json ``notes``).
    held : str
        With ``--calibration FILE``: which parameters were held at its values
        (empty otherwise).
    """

    order: int | None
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
    distortion: str = "polynomial"
    intrinsics: Intrinsics | None = None
    noise: NoiseModel | None = None

    quality: FitQuality | None = None
    warnings: tuple[str, ...] = ()
    held: str = ""

    @property
    def sensor(self) -> SensorModel:
        """The measurement model (distortion, order, constraint set)."""
        return SensorModel(self.distortion, self.order, self.constraints)

    @property
    def _unit_scale(self) -> float:
        return 1.0 if self.pixels is None else self.pixels.focal_px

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
        return self.sensor.unit_of(name)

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

    def starlist_json(self) -> dict | None:
        """``{"path", "name", "sha256", "rows"}`` of the star list calibrated
        (:func:`alignest.calibration.starlist_record.starlist_record`; None when the rows
        were not read from a file). ``alignest compare`` checks a truth file against it."""
        from ..starlist_record import starlist_record

        return starlist_record(self.starlist)

    def to_json(self) -> dict:
        """The ``calibration.json`` object (keys in docs/star_tracker_calibration.md)."""
        est = self.estimate
        return {
            "model": "focal-plane",
            "starlist": self.starlist_json(),
            "distortion": self.distortion,
            "order": None if self.order is None else int(self.order),
            "constraints": self.constraints_json(),
            "attitude": self.attitude_mode,
            "estimator": est.method,
            "units": self.units,
            "focal_px": None if self.pixels is None else self.pixels.focal_px,
            "centre": None if self.pixels is None else list(self.pixels.centre),
            "catalog": self.catalog_name,
            "epoch": float(self.epoch),
            "parameters": self.parameters_json(),
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_json(),
            "frames": [f.to_json() for f in self.frames],
            "rms": float(self.rms),
            "rms_arcsec": float(self.rms_arcsec),
            "n_used": int(self.n_used),
            "n_discarded": int(self.n_discarded),
            "n_frames": len(self.frames),
            **({} if self.quality is None else self.quality.to_json()),
            "sigma_scale": float(self.scale),
            **({} if self.noise is None else self.noise.to_json(self._unit_scale,
                                                                 self.pixels is not None)),
            "warnings": list(self.warnings),
            "notes": [] if self.quality is None else list(self.quality.notes),
            "exclusions": list(self.exclusions),
            "held": self.held or None,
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


def coefficient_values(cal: FocalPlaneCalibration) -> dict[str, float]:
    """Every distortion coefficient ``a_ij``, ``b_ij`` of a calibration, by name.

    For Brown-Conrady: the exact polynomial of degree 7 of the camera model
    (:meth:`~.models.SensorModel.polynomial_coefficients`)."""
    return cal.sensor.polynomial_coefficients(cal.values)
