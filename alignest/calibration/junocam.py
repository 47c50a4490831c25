"""JunoCam geometric calibration from the star list of one swath (Eichstädt 2016).

:func:`calibrate_junocam` fits the camera model of
:mod:`alignest.instruments.junocam` (``p1 .. p7, K1, K2``) to the blips of a star
list, in one of two modes:

``corrected`` (default)
    True catalogue directions at the observation epoch (Hipparcos by default,
    with proper motion), a **proper rotation** for subframe 0 (three-star start,
    then ``p1, p2, p3`` estimated on top of it), subframes assigned from the
    measured swath y with the seam rule below, outlier rejection
    (default: reject the worst star while its error exceeds ``k`` times the
    RMS, ``k = 3``), and identification of unidentified blips.
``replica`` (``--replica-paper``)
    The paper's own setup, its two defects included and labelled: PAPER DEFECT
    (a), catalogue positions at epoch 2000.0 without proper motion and with
    negative declinations misparsed (:mod:`alignest.stars.defects`); PAPER
    DEFECT (b), the printed non-orthonormal "Rotation of frame 0" applied as the
    linear map ``B1`` (``[replica] B1`` of the settings). The discard set is the
    paper's (rows noted ``paper-discarded``), no automatic rejection, and
    subframes are ``floor(y / 128)`` as in the paper.

Pipeline (corrected mode)
-------------------------
1. **Rows.** Every identified row is looked up in the catalog by its ``star``
   identifier or, failing that, by an identifier in another column (the shipped
   star list gives BSC ``HR`` numbers in ``star`` and Hipparcos numbers in
   ``hip``). An identifier found nowhere is an error naming file, line and star.
   Blips outside the swath (``0 <= x < width``, ``0 <= y < subframes * 128``)
   are excluded and reported.
2. **Subframes.** ``s = floor(y / framelet_lines)``. A blip within
   ``seam_margin_px`` (4 px) of a framelet seam may have been carried across it
   by measurement noise: after each fit its error is evaluated with the
   neighbouring subframe too and the better one kept; every such choice is
   reported (:class:`SeamChoice`), and the fit is repeated until the assignment
   is stable.
3. **Start.** With the ``[initial]`` intrinsic parameters and ``B1 = I``, the
   blips are mapped back to directions in the camera frame of subframe 0
   (:func:`~alignest.instruments.junocam.invert_swath`). For a triplet of
   distinct stars, ``M = A B^-1`` (``A``: blip directions, ``B``: catalogue
   directions) is made orthonormal by the paper's construction (Introduction;
   :func:`alignest.estimation.attitude.three_star_attitude`); of the 20 triplets
   with the largest ``|det B|`` (from up to 40 stars spread over the swath) the
   one whose rotation predicts all rows best (median error) is kept, so one
   misidentified star cannot spoil the start. ``B1`` is that proper rotation;
   ``p1 .. p3`` start at 0.
4. **Fit.** Levenberg-Marquardt with analytic Jacobians
   (:func:`alignest.estimation.batch.solve_batch`'s, compiled whole with the model:
   :func:`alignest.calibration.junocam_fit.solve_junocam`), wrapped by the outlier rule
   (:func:`alignest.estimation.robust.reject_outliers`), minimising the sum of
   squared 2-D pixel errors (eq 1) over the used rows.
5. **Identification.** If the list has unidentified blips, every catalog star
   brighter than ``mag_limit`` is predicted in every subframe with the fitted
   parameters, and each unidentified blip is matched to the predictions of its
   own subframe (:func:`alignest.stars.identify.match_points`: within
   ``match_radius_px``, runner-up more than ``ratio`` times farther, one blip per
   star). Matches are reported with their distance and added; ambiguous blips
   stay unidentified. Then the fit is repeated.

Uncertainties
-------------
Without a ``sigma`` column the blips are weighted equally and the covariance
``(J^T J)^-1`` is scaled by ``s^2 = sum |r|^2 / (2 n_used - n_free)`` (the scatter
of the fit). With a ``sigma`` column the stated noise is used unscaled.

RMS
---
``sqrt(sum_i |r_i|^2 / n_used)`` over the used rows, ``r_i`` the 2-D pixel error
(as the paper computes it).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from ..errors import (
    BehindSensorError,
    ConvergenceError,
    InputError,
    InsufficientDataError,
)
from ..estimation.attitude import three_star_attitude
from ..estimation.fit_quality import FitQuality
from ..estimation.observability import ObservabilityReport, observability_report
from ..estimation.problem import MeasurementProblem
from ..estimation.result import EstimationResult
from ..geometry.rotations import nearest_rotation
from ..instruments.junocam import (
    invert_swath,
    reference_rotation,
    seam_neighbours,
)
from ..instruments.junocam_compiled import CompiledJunoCamModel
from ..params import Layout
from ..stars.catalog import Catalog, julian_year, normalize_identifier
from ..stars.defects import DEFECT_A, replica_unit_vectors
from ..stars.identify import match_points
from ..stars.readers import load_catalog
from ..stars.starlist import StarList
from .junocam_quality import judge_junocam_fit, undetermined_notes, undetermined_warnings
from .junocam_settings import JunoCamSettings
from .screening import duplicate_exclusions, duplicate_rows

__all__ = [
    "PARAM_NAMES",
    "DEFAULT_FREE",
    "PARAM_UNITS",
    "PARAM_DESCRIPTIONS",
    "ResidualRow",
    "SeamChoice",
    "Identification",
    "StartAttitude",
    "JunoCamCalibration",
    "calibrate_junocam",
    "three_star_start",
    "nearest_rotation",
    "build_layout",
    "resolve_identifiers",
    "explain_observability",
    "DEFECT_B",
]

Mode = Literal["corrected", "replica"]
#: ``solver(problem, **kwargs) -> EstimationResult``; the outlier rule passes
#: ``initial_global``/``initial_frame`` (warm start)
Solver = Callable[..., EstimationResult]

PARAM_NAMES = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")
DEFAULT_FREE = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1")
PARAM_UNITS = {"p1": "rad", "p2": "rad", "p3": "rad", "p4": "rad/subframe", "p5": "px",
               "p6": "px", "p7": "px", "K1": "px^-2", "K2": "px^-4"}
PARAM_DESCRIPTIONS = {
    "p1": "rotation about the camera z axis, the optical axis",
    "p2": "rotation about the camera y axis",
    "p3": "rotation about the camera x axis, the spin axis",
    "p4": "spin per subframe",
    "p5": "focal length (pinhole scale)",
    "p6": "optical centre x",
    "p7": "optical centre y",
    "K1": "radial distortion K1 (r^2 term)",
    "K2": "radial distortion K2 (r^4 term)",
}
DEFECT_B = ("PAPER DEFECT (b): the printed 'Rotation of frame 0' is not orthonormal (columns 2 "
            "and 3 meet at 90.76 deg) and is applied as the general linear map B1")

#: triplets of distinct stars tried for the start attitude
_START_TRIPLETS = 20
#: at most this many stars (spread over the swath) enter the triplet search
_START_POOL = 40
#: outer iterations of fit -> seam reassignment -> fit
_MAX_SEAM_PASSES = 5


# ----------------------------------------------------------------------------- records
@dataclass(frozen=True)
class ResidualRow:
    """One star-list row in the fit.

    Attributes
    ----------
    row : int
        Row index in the star list (0-based).
    line : int or None
        Line of the star-list file.
    star : str
        Identifier as in the star list (or as assigned by identification).
    catalog_id : str
        Identifier under which the catalog knows it.
    x, y : float
        Measured blip, swath px.
    x_model, y_model : float
        Predicted position, swath px.
    error_px : float
        ``|measured - predicted|``, px.
    discarded : bool
        Not used in the final fit.
    reason : str
        Why it was discarded ("" when used).
    subframe : int
        Subframe the row was assigned to.
    note : str
        The star list's note.
    """

    row: int
    line: int | None
    star: str
    catalog_id: str
    x: float
    y: float
    x_model: float
    y_model: float
    error_px: float
    discarded: bool
    reason: str
    subframe: int
    note: str


@dataclass(frozen=True)
class SeamChoice:
    """The subframe chosen for a blip near a framelet seam.

    Attributes
    ----------
    row, line, star
        As in :class:`ResidualRow`.
    y : float
        Measured swath y, px.
    floor_subframe : int
        ``floor(y / framelet_lines)``.
    alternative : int
        The neighbouring subframe across the nearer seam.
    error_floor_px, error_alternative_px : float
        Error of the final fit with each, px.
    chosen : int
        The subframe kept (the one with the smaller error).
    """

    row: int
    line: int | None
    star: str
    y: float
    floor_subframe: int
    alternative: int
    error_floor_px: float
    error_alternative_px: float
    chosen: int

    def describe(self) -> str:
        where = f"line {self.line}" if self.line is not None else f"row {self.row}"
        which = "kept" if self.chosen == self.floor_subframe else "moved to"
        return (f"{self.star} ({where}, y = {self.y:.3f}): subframe {self.floor_subframe} "
                f"(error {self.error_floor_px:.3f} px) vs {self.alternative} "
                f"(error {self.error_alternative_px:.3f} px): {which} {self.chosen}")


@dataclass(frozen=True)
class Identification:
    """Outcome of matching one unidentified blip against the catalog.

    Attributes
    ----------
    row, line : int, int or None
    x, y : float
        The blip, px.
    status : str
        ``"matched"``, ``"ambiguous"``, ``"conflict"`` or ``"none"``.
    star : str
        Matched catalog identifier (``""`` unless matched).
    nearest : str
        Nearest candidate star (matched or not; ``""`` if none).
    distance_px : float
        Distance to the nearest candidate, px.
    runner_up_px : float
        Distance to the second-nearest candidate star, px (``inf`` if none).
    subframe : int
    mag : float
        Catalog magnitude of the nearest candidate (NaN if none).
    """

    row: int
    line: int | None
    x: float
    y: float
    status: str
    star: str
    nearest: str
    distance_px: float
    runner_up_px: float
    subframe: int
    mag: float

    def describe(self) -> str:
        where = f"line {self.line}" if self.line is not None else f"row {self.row}"
        head = f"blip ({self.x:.3f}, {self.y:.3f}) at {where}"
        if self.status == "matched":
            return (f"{head}: identified as {self.star} (mag {self.mag:.2f}) at "
                    f"{self.distance_px:.3f} px, runner-up at {self.runner_up_px:.3f} px")
        if self.status == "none":
            extra = (f"; nearest {self.nearest} at {self.distance_px:.3f} px"
                     if self.nearest else "")
            return f"{head}: no catalog star within the match radius{extra}: stays unidentified"
        return (f"{head}: {self.status} (nearest {self.nearest} at {self.distance_px:.3f} px, "
                f"runner-up at {self.runner_up_px:.3f} px): stays unidentified")


@dataclass(frozen=True)
class StartAttitude:
    """How ``B1`` was obtained.

    Attributes
    ----------
    method : str
        ``"three-star"`` or ``"replica"``.
    stars : tuple of str
        The three stars of the start (empty for the replica).
    median_error_px : float
        Median prediction error of all rows with the start values, px.
    description : str
    """

    method: str
    stars: tuple[str, ...]
    median_error_px: float
    description: str


@dataclass(frozen=True)
class JunoCamCalibration:
    """Result of :func:`calibrate_junocam`.

    Attributes
    ----------
    mode : {"corrected", "replica"}
    names : tuple of str
        ``p1 .. p7, K1, K2``.
    values : dict of str to float
    sigma : dict of str to float or None
        1-sigma (None for fixed parameters).
    fixed : dict of str to bool
    free_names : tuple of str
    B1 : ndarray, shape (3, 3)
        The fixed initial map (a proper rotation in corrected mode).
    R0 : ndarray, shape (3, 3)
        Fitted J2000 -> camera(subframe 0) matrix ``B4 B3 B2 B1``.
    rms_px : float
        ``sqrt(sum |r|^2 / n_used)``, px.
    n_used, n_discarded : int
    residuals : tuple of ResidualRow
        Every row that entered the fit (used and discarded), star-list order.
    observability : ObservabilityReport
        At the solution, for the free parameters (blips weighted by the scatter).
    observability_words : tuple of str
        The findings in words (:func:`explain_observability`).
    seam_choices : tuple of SeamChoice
    identifications : tuple of Identification
    exclusions : tuple of str
        Rows left out before fitting, with the reason.
    start : StartAttitude
    catalog_name : str
    epoch : float or None
        Observation epoch (Julian year) in corrected mode.
    defects : tuple of str
        Labels of the paper defects applied (replica mode).
    sigma_source : str
        How the blips were weighted.
    estimate : EstimationResult
        The final estimator result.
    settings : JunoCamSettings
    starlist : StarList
    quality : FitQuality
        The judgement of the final fit (converged, chi-square against its band).
    warnings : tuple of str
        Everything the user must see (``alignest: warning: ...``): the fit's
        quality, parameters not determined in practice, and ``exclusions``.
    sigma_scale : float
        Factor applied to the 1-sigmas (the scatter ``s`` in px without a sigma
        column, else 1).
    held : str
        With ``alignest calibrate --calibration FILE``: the intrinsics held at its
        values (empty otherwise).
    """

    mode: Mode
    names: tuple[str, ...]
    values: dict
    sigma: dict
    fixed: dict
    free_names: tuple[str, ...]
    B1: np.ndarray
    R0: np.ndarray
    rms_px: float
    n_used: int
    n_discarded: int
    residuals: tuple[ResidualRow, ...]
    observability: ObservabilityReport
    observability_words: tuple[str, ...]
    seam_choices: tuple[SeamChoice, ...]
    identifications: tuple[Identification, ...]
    exclusions: tuple[str, ...]
    start: StartAttitude
    catalog_name: str
    epoch: float | None
    defects: tuple[str, ...]
    sigma_source: str
    estimate: EstimationResult
    settings: JunoCamSettings
    starlist: StarList = field(repr=False)
    quality: FitQuality | None = None
    warnings: tuple[str, ...] = ()
    held: str = ""
    sigma_scale: float = 1.0

    @property
    def condition_number(self) -> float | None:
        """Condition number of the column-scaled information matrix."""
        return self.observability.condition_number

    def parameters_json(self) -> dict:
        """``{NAME: {"value", "sigma", "fixed"}}``."""
        return parameters_json(self.names, self.values, self.sigma, self.fixed)

    def correlation_json(self) -> dict:
        """``{"names", "matrix"}``: the correlation of the free parameters at the solution."""
        return self.observability.correlation_json()

    def to_json(self) -> dict:
        """The ``calibration.json`` object: the keys of the issue, and ``starlist``
        (``{"path", "name", "sha256", "rows"}`` of the star list calibrated, as the
        focal-plane calibration records it; None for rows not read from a file)."""
        from .starlist_record import starlist_record

        return {"starlist": starlist_record(self.starlist), **calibration_json(self)}


# ------------------------------------------------------------------------------ helpers
def calibration_json(cal) -> dict:
    """The keys of ``calibration.json`` that a single-swath and a joint calibration share:
    ``parameters, R0, B1, rms_px, n_used, n_discarded, residuals, correlation,
    condition_number``, the fit quality ``converged, termination, chi2, dof,
    reduced_chi2, chi2_band, noise_checked, sigma_scale``, ``warnings`` and ``held``
    (docs/junocam_calibration.md)."""
    return {
        "parameters": cal.parameters_json(),
        "R0": cal.R0.tolist(),
        "B1": cal.B1.tolist(),
        "rms_px": float(cal.rms_px),
        "n_used": int(cal.n_used),
        "n_discarded": int(cal.n_discarded),
        "residuals": [
            {"star": r.star, "x": r.x, "y": r.y, "x_model": r.x_model, "y_model": r.y_model,
             "error_px": r.error_px, "discarded": r.discarded, "subframe": r.subframe}
            for r in cal.residuals
        ],
        "correlation": cal.correlation_json(),
        "condition_number": (None if cal.condition_number is None
                             else float(cal.condition_number)),
        **cal.quality.to_json(),
        "sigma_scale": float(cal.sigma_scale),
        "warnings": list(cal.warnings),
        "held": cal.held or None,
    }


def parameters_json(names: Iterable[str], values: Mapping[str, float],
                    sigma: Mapping[str, float | None], fixed: Mapping[str, bool]) -> dict:
    """``{NAME: {"value", "sigma", "fixed"}}`` for the ``parameters`` key of
    ``calibration.json`` (sigma ``None`` where a parameter is fixed or undetermined)."""
    return {n: {"value": float(values[n]), "sigma": sigma[n], "fixed": bool(fixed[n])}
            for n in names}


def build_layout(initial: Mapping[str, float], *, fix: Mapping[str, float] | None = None,
                 free: Iterable[str] = (), default_free: Iterable[str] = DEFAULT_FREE) -> Layout:
    """The parameter layout of a calibration.

    Parameters
    ----------
    initial : mapping
        Start values (missing p1, p2, p3 start at 0; others must be given).
    fix : mapping of str to float, optional
        Parameters held fixed at the given value (``--fix NAME=VALUE``).
    free : iterable of str
        Parameters to estimate besides ``default_free`` (``--free NAME``).
    default_free : iterable of str
        Default free set (``p1 .. p7, K1``); the rest (``K2``) is fixed at its
        start value.

    Raises
    ------
    InputError
        For an unknown name, a non-finite value, or a name both fixed and freed.
    """
    fix = dict(fix or {})
    free = list(free)
    values = {"p1": 0.0, "p2": 0.0, "p3": 0.0}
    values.update({k: float(v) for k, v in initial.items()})
    for name in list(fix) + free:
        if name not in PARAM_NAMES:
            raise InputError(f"unknown parameter {name!r}: the JunoCam model has "
                             f"{', '.join(PARAM_NAMES)}")
    both = sorted(set(fix) & set(free))
    if both:
        raise InputError(f"parameter(s) {', '.join(both)} given both to --fix and --free")
    for name, value in fix.items():
        if not np.isfinite(float(value)):
            raise InputError(f"--fix {name}={value}: the value must be finite")
    missing = [n for n in PARAM_NAMES if n not in values]
    if missing:
        raise InputError(f"no start value for {', '.join(missing)}")
    layout = Layout.from_names(PARAM_NAMES, values={n: values[n] for n in PARAM_NAMES})
    active = set(default_free) | set(free)
    for name in PARAM_NAMES:
        if name in fix:
            layout = layout.fix(name, float(fix[name]))
        elif name not in active:
            layout = layout.fix(name)
    return layout


def _default_solver() -> Solver:
    """Levenberg-Marquardt of :func:`~alignest.estimation.batch.solve_batch`, compiled whole
    for this problem (:func:`alignest.calibration.junocam_fit.solve_junocam`)."""
    from .junocam_fit import solve_junocam

    def solve(problem: MeasurementProblem, **kwargs) -> EstimationResult:
        return solve_junocam(problem, method="levenberg-marquardt", **kwargs)

    return solve


def _reject(solver: Solver, problem: MeasurementProblem, k: float | None,
            min_rows: int) -> EstimationResult:
    """Solve, with the outlier rule when ``k`` is given (never below ``min_rows`` rows)."""
    if k is None:
        return solver(problem)
    from ..estimation.robust import reject_outliers

    return reject_outliers(solver, problem, k=k,
                           max_rejections=max(problem.n_rows - min_rows, 0))


def starlist_source(starlist: StarList) -> str:
    """The star list in messages: its path, or ``"star list (in memory)"`` without one."""
    return str(starlist.path) if starlist.path is not None else "star list (in memory)"


def _row_where(starlist: StarList, i: int) -> str:
    star = starlist.star[i] or "unidentified blip"
    return f"{starlist.where(i)} ({star})"


def resolve_identifiers(starlist: StarList, catalog: Catalog) -> tuple[np.ndarray, list[str]]:
    """Catalog row of every identified star-list row (-1 for unidentified ones).

    A row's ``star`` identifier is tried first, then the identifiers in its other
    columns (e.g. ``hip``). Returns the rows and the identifier used for each.

    Raises
    ------
    InputError
        For an identified row that no column resolves, naming file, line and star.
    """
    n = len(starlist)
    index = np.full(n, -1, dtype=np.intp)
    used_id = [""] * n
    unknown = []
    for i in range(n):
        if not starlist.star[i]:
            continue
        candidates = [starlist.star[i]]
        for values in starlist.extra.values():
            text = str(values[i]).strip()
            if text:
                try:
                    candidates.append(normalize_identifier(text))
                except InputError:
                    pass
        for ident in candidates:
            if ident in catalog:
                index[i] = catalog.lookup(ident)
                used_id[i] = ident
                break
        else:
            unknown.append(i)
    if unknown:
        i = unknown[0]
        others = f" ({len(unknown) - 1} more row(s) like it)" if len(unknown) > 1 else ""
        raise InputError(
            f"{starlist.where(i)}: unknown star identifier {str(starlist.star[i])!r}: not in "
            f"catalog {catalog.name!r}, and no other column of the row names a star it has"
            f"{others}. "
            "Use the catalog the identifiers come from (e.g. --catalog bsc5:PATH for HR "
            "numbers) or add a column with identifiers of this catalog (e.g. hip)")
    return index, used_id


# -------------------------------------------------------------------------------- start
def three_star_start(xy: np.ndarray, subframe: np.ndarray, v: np.ndarray, star_key: np.ndarray,
                     labels: list[str], initial: Mapping[str, float], settings: JunoCamSettings,
                     ) -> tuple[np.ndarray, StartAttitude]:
    """Proper-rotation start for ``B1`` from three stars (step 3 of the module docstring).

    Parameters
    ----------
    xy : ndarray, shape (n, 2)
        Blips, swath px.
    subframe : ndarray of int, shape (n,)
    v : ndarray, shape (n, 3)
        Catalogue directions (J2000).
    star_key : ndarray, shape (n,)
        Identity of each row's star (rows of one star share it).
    labels : list of str
        Row labels for the report.
    initial : mapping
        Start values of p4 .. K2.
    settings : JunoCamSettings

    Returns
    -------
    B1 : ndarray, shape (3, 3)
        A proper rotation.
    StartAttitude
    """
    config = settings.config
    p = np.array([0.0, 0.0, 0.0] + [float(initial[k]) for k in PARAM_NAMES[3:]])
    inv = invert_swath(xy, p, config, np.eye(3), subframe=subframe, on_invalid="mask")
    ok = inv.converged.copy()
    _, first = np.unique(star_key, return_index=True)
    distinct = np.zeros(len(xy), dtype=bool)
    distinct[first] = True
    pool = np.flatnonzero(ok & distinct)
    if pool.size < 3:
        raise InsufficientDataError(
            f"the start attitude needs three distinct identified stars, got {pool.size}")
    if pool.size > _START_POOL:  # spread over the swath
        order = pool[np.argsort(xy[pool, 1], kind="stable")]
        pool = order[np.unique(np.linspace(0, order.size - 1, _START_POOL).round().astype(int))]
    trip = np.fromiter(itertools.chain.from_iterable(itertools.combinations(pool.tolist(), 3)),
                       dtype=np.intp).reshape(-1, 3)
    a_all = inv.directions
    det_b = np.linalg.det(v[trip])
    det_a = np.linalg.det(a_all[trip])
    # the construction needs independent directions of the same handedness in both frames
    ok = (np.abs(det_b) > 1e-6) & (np.abs(det_a) > 1e-6) & (np.sign(det_a) == np.sign(det_b))
    if not np.any(ok):
        raise InsufficientDataError("no three identified stars span the sky well enough for "
                                    "the start attitude")
    trip = trip[ok][np.argsort(-np.abs(det_b[ok]), kind="stable")[:_START_TRIPLETS]]
    rots = three_star_attitude(v[trip], a_all[trip])  # (n_triplets, 3, 3), the paper's method
    best = None
    for t, rot in zip(trip, rots, strict=True):
        pred = CompiledJunoCamModel(config, subframe, rot).evaluate(
            v, p, jacobians=False, on_invalid="mask").y
        err = np.linalg.norm(pred - xy, axis=1)
        med = float(np.nanmedian(err)) if np.any(np.isfinite(err)) else np.inf
        if best is None or med < best[0]:
            best = (med, rot, t)
    med, rot, t = best
    stars = tuple(labels[i] for i in t)
    desc = (f"three-star start from {', '.join(stars)}: A B^-1 made orthonormal (Eichstaedt's "
            f"construction) with the [initial] intrinsics; median error of all rows {med:.2f} px")
    return rot, StartAttitude("three-star", stars, med, desc)


# ----------------------------------------------------------------------------- the fit
@dataclass
class _Rows:
    """Working arrays of the rows that can enter the fit."""

    rows: np.ndarray            # star-list row indices
    v: np.ndarray               # (n, 3) directions
    xy: np.ndarray              # (n, 2)
    sigma: np.ndarray | None    # (n,)
    labels: list[str]
    catalog_ids: list[str]
    stars: list[str]
    prior_discard: np.ndarray   # bool (n,)
    prior_reason: list[str]
    subframe: np.ndarray        # (n,) current assignment
    floor: np.ndarray           # (n,) floor(y / L)
    alternative: np.ndarray     # (n,) seam neighbour or -1
    source: str = "star list (in memory)"  # the star list, for messages


def _problem(rows: _Rows, sel: np.ndarray, layout: Layout, config, B1) -> MeasurementProblem:
    model = CompiledJunoCamModel(config, rows.subframe[sel], B1)
    sigma = 1.0 if rows.sigma is None else rows.sigma[sel]
    return MeasurementProblem(model, layout, rows.v[sel], rows.xy[sel], sigma=sigma,
                              row_labels=tuple(rows.labels[i] for i in sel))


def _fit_once(rows: _Rows, layout: Layout, config, B1, solver: Solver, reject_k: float | None,
              n_free: int) -> tuple[EstimationResult, np.ndarray]:
    """Fit the rows not discarded a priori; return the result and the used mask (all rows)."""
    sel = np.flatnonzero(~rows.prior_discard)
    if sel.size < n_free:
        raise InsufficientDataError(
            f"{rows.source}: {sel.size} usable star(s) for {n_free} free parameters: at least "
            "as many stars as free parameters are needed (fix some with --fix NAME=VALUE)")
    problem = _problem(rows, sel, layout, config, B1)
    try:
        result = _reject(solver, problem, reject_k, n_free)
    except BehindSensorError as exc:
        raise ConvergenceError(
            "during the fit a star moved behind the camera (z >= 0): the start is too far "
            f"from the solution or a star is misidentified ({exc})") from None
    used = np.zeros(len(rows.rows), dtype=bool)
    used[sel[np.asarray(result.used, dtype=bool)]] = True
    return result, used


def _predict(rows: _Rows, values: Mapping[str, float], config, B1,
             subframe: np.ndarray | None = None) -> np.ndarray:
    p = np.array([values[n] for n in PARAM_NAMES])
    s = rows.subframe if subframe is None else subframe
    return CompiledJunoCamModel(config, s, B1).evaluate(rows.v, p, jacobians=False,
                                                        on_invalid="mask").y


def _seam_pass(rows: _Rows, values, config, B1) -> tuple[bool, list[SeamChoice], np.ndarray]:
    """Re-choose the subframe of near-seam rows; return (changed, choices, new assignment)."""
    near = np.flatnonzero(rows.alternative >= 0)
    if near.size == 0:
        return False, [], rows.subframe
    pred_floor = _predict(rows, values, config, B1, rows.floor)
    pred_alt = _predict(rows, values, config, B1, np.where(rows.alternative >= 0,
                                                          rows.alternative, rows.floor))
    e_floor = np.linalg.norm(pred_floor - rows.xy, axis=1)
    e_alt = np.linalg.norm(pred_alt - rows.xy, axis=1)
    new = rows.subframe.copy()
    choices = []
    for i in near:
        ef = e_floor[i] if np.isfinite(e_floor[i]) else np.inf
        ea = e_alt[i] if np.isfinite(e_alt[i]) else np.inf
        chosen = int(rows.alternative[i]) if ea < ef else int(rows.floor[i])
        new[i] = chosen
        choices.append((i, float(ef), float(ea), chosen))
    changed = bool(np.any(new != rows.subframe))
    return changed, choices, new


@dataclass(frozen=True)
class _FitState:
    result: EstimationResult
    used: np.ndarray
    seam: list
    passes: int


def _fit(rows: _Rows, layout: Layout, config, B1, solver: Solver, reject_k, n_free: int,
         seams: bool) -> _FitState:
    seam_info: list = []
    layout0 = layout
    for k in range(1, _MAX_SEAM_PASSES + 1):
        result, used = _fit_once(rows, layout, config, B1, solver, reject_k, n_free)
        if not seams:
            return _FitState(result, used, [], k)
        changed, seam_info, new = _seam_pass(rows, result.values, config, B1)
        if not changed:
            return _FitState(result, used, seam_info, k)
        rows.subframe = new
        layout = layout0.with_values({n: result.values[n] for n in layout0.free_global})
    raise ConvergenceError(
        f"the subframe assignment of blips near framelet seams did not settle in "
        f"{_MAX_SEAM_PASSES} fits; give a smaller seam margin ([assignment] seam_margin_px)")


# ------------------------------------------------------------------------- identification
def _identify(starlist: StarList, unidentified: np.ndarray, catalog: Catalog,
              directions: Callable[[Catalog, np.ndarray], np.ndarray], values, config, B1,
              settings: JunoCamSettings, taken: set[tuple[str, int]],
              radius: float) -> list[Identification]:
    """Match unidentified blips against catalog predictions (step 5 of the docstring)."""
    if unidentified.size == 0 or radius <= 0:
        return []
    with np.errstate(invalid="ignore"):
        bright = np.flatnonzero(np.isfinite(catalog.mag) & (catalog.mag <= settings.mag_limit))
    v = directions(catalog, bright)
    n_sub = config.subframes
    lines = config.framelet_lines
    p = np.array([values[n] for n in PARAM_NAMES])
    subs = np.arange(n_sub)
    model = CompiledJunoCamModel(config, subs[:, None], B1)
    ev = model.evaluate(v[None, :, :], p, jacobians=False, on_invalid="mask")
    y = ev.y  # (n_sub, m, 2)
    margin = max(settings.seam_margin_px, radius)
    with np.errstate(invalid="ignore"):
        inside = (np.isfinite(y[..., 0]) & (y[..., 0] >= -radius)
                  & (y[..., 0] < config.width_px + radius)
                  & (y[..., 1] >= subs[:, None] * lines - margin)
                  & (y[..., 1] < (subs[:, None] + 1) * lines + margin))
    ss, jj = np.nonzero(inside)
    ids = catalog.ids[bright][jj]
    keep = np.array([(str(i), int(s)) not in taken for i, s in zip(ids, ss, strict=True)],
                    dtype=bool)
    ss, jj, ids = ss[keep], jj[keep], ids[keep]
    pred = y[ss, jj]
    mags = catalog.mag[bright][jj]
    xy = starlist.xy[unidentified]
    floor = np.floor(xy[:, 1] / lines).astype(int)
    alt = seam_neighbours(xy[:, 1], lines, n_sub, settings.seam_margin_px)
    if pred.shape[0] == 0:
        return [Identification(int(r), _line(starlist, r), float(starlist.x[r]),
                               float(starlist.y[r]), "none", "", "", np.inf, np.inf,
                               int(f), np.nan) for r, f in zip(unidentified, floor, strict=True)]
    first = match_points(xy, pred, radius, ratio=settings.ratio, blip_groups=floor.tolist(),
                         prediction_groups=ss.tolist())
    second = match_points(xy, pred, radius, ratio=settings.ratio,
                          blip_groups=np.where(alt >= 0, alt, floor).tolist(),
                          prediction_groups=ss.tolist(), skip=alt < 0)
    out = []
    claimed: dict[tuple[str, int], int] = {}
    for k, r in enumerate(unidentified):
        use_second = (second.status[k] == "matched"
                      and (first.status[k] != "matched"
                           or second.distance[k] < first.distance[k]))
        res, grp = (second, int(alt[k])) if use_second else (first, int(floor[k]))
        j = int(res.index[k]) if res.index[k] >= 0 else int(res.nearest[k])
        status = str(res.status[k])
        star = str(ids[j]) if (status == "matched" and j >= 0) else ""
        if star:
            key = (star, grp)
            if key in claimed:  # the same star claimed via both seam groups
                status, star = "conflict", ""
                prev = claimed[key]
                out[prev] = replace(out[prev], status="conflict", star="")
            else:
                claimed[key] = len(out)
        out.append(Identification(
            row=int(r), line=_line(starlist, r), x=float(starlist.x[r]),
            y=float(starlist.y[r]), status=status, star=star,
            nearest=str(ids[j]) if j >= 0 else "",
            distance_px=float(res.distance[k]), runner_up_px=float(res.second_distance[k]),
            subframe=grp, mag=float(mags[j]) if j >= 0 else np.nan))
    return out


def _line(starlist: StarList, i) -> int | None:
    return None if starlist.line_numbers is None else int(starlist.line_numbers[int(i)])


# ----------------------------------------------------------------------- observability
def explain_observability(report: ObservabilityReport, jacobian_px: np.ndarray,
                          scatter_px: float, config=None) -> list[str]:
    """The observability findings of a JunoCam calibration in words.

    Parameters
    ----------
    report : ObservabilityReport
        For the free parameters at the solution.
    jacobian_px : ndarray, shape (n_rows, 2, n_free)
        Unwhitened Jacobian of the predicted blips (px per parameter unit).
    scatter_px : float
        Scatter of the blips about the fit (RMS of the 2-D error), px.
    config : JunoCamConfig, optional
        For the readout-region lines in the explanation.

    Returns
    -------
    list of str
    """
    names = list(report.names)
    out = []
    cond = report.condition_number
    if cond is None:
        out.append("The data cannot determine every free parameter: "
                   + "; ".join(report.messages))
        return out
    out.append(f"All {len(names)} free parameters are determined (condition number of the "
               f"column-scaled information matrix {cond:.3g}; 1 would mean independent "
               "parameters).")
    pairs = [(a, b, r) for a, b, r in report.largest_correlations(len(names) ** 2)
             if abs(r) >= 0.9]
    for a, b, r in pairs:
        text = (f"{a} ({PARAM_DESCRIPTIONS[a]}) and {b} ({PARAM_DESCRIPTIONS[b]}) are "
                f"correlated at {r:+.4f}: the swath determines mainly one combination of the "
                "two, and an error in one is largely compensated by the other.")
        if {a, b} == {"p3", "p7"}:
            lines = ("CCD lines 306-433" if config is None else
                     f"CCD lines {config.readout_start_line:g}-"
                     f"{config.readout_start_line + config.framelet_lines - 1:g}")
            text += (" Every blip of one filter's swath lies in the same narrow readout strip "
                     f"({lines}), so moving the optical centre up or down looks almost the "
                     "same as turning the camera about its spin axis; only the distortion, "
                     "which grows with the distance from the optical centre, tells them apart. "
                     "Swaths of other filters (other strips) would separate them.")
        out.append(text)
    weak = report.near_null_space[0] if report.near_null_space else None
    if weak is not None:
        comb = weak.combination
        d = np.array([comb.get(n, 0.0) for n in names])
        lead = max((n for n in names if n not in ("p1", "p2", "p3")),
                   key=lambda n: abs(comb.get(n, 0.0)) * (report.sigma[n] or 0.0), default=None)
        if lead is not None and comb.get(lead, 0.0) != 0.0 and report.sigma[lead]:
            step = d * (report.sigma[lead] / comb[lead])
            change = np.einsum("roj,j->ro", jacobian_px, step)
            rms = float(np.sqrt(np.sum(change**2) / len(change)))
            parts = ", ".join(f"{n} by {step[i]:+.3g} {PARAM_UNITS[n]}"
                              for i, n in enumerate(names) if step[i] != 0.0)
            out.append(
                f"Weakest direction (scaled singular-value ratio {weak.ratio:.2g}): moving "
                f"{parts} -- one sigma of {lead} along this direction -- changes the predicted "
                f"blips by only {rms:.3g} px RMS, while the blips scatter by {scatter_px:.3g} px "
                "about the fit.")
    return out


# ---------------------------------------------------------------------------- top level
def calibrate_junocam(
    starlist: StarList,
    settings: JunoCamSettings,
    *,
    catalog: str | Catalog = "hipparcos",
    epoch=None,
    fix: Mapping[str, float] | None = None,
    free: Iterable[str] = (),
    replica: bool = False,
    defects: Iterable[str] = (),
    reject_k: float | None = 3.0,
    seam_margin_px: float | None = None,
    match_radius_px: float | None = None,
    solver: Solver | None = None,
) -> JunoCamCalibration:
    """Calibrate JunoCam from one swath's star list (see the module docstring).

    Parameters
    ----------
    starlist : StarList
        Blips in swath px (origin lower left, y up); ``star`` identifiers, empty
        for unidentified blips.
    settings : JunoCamSettings
        Camera configuration, start values, epoch, seam margin, identification and
        replica settings (:func:`~alignest.calibration.junocam_settings.load_settings`).
    catalog : str or Catalog
        ``"hipparcos"`` (default), ``"bsc5:PATH"``, ``"csv:PATH"`` or a Catalog.
    epoch : float or str, optional
        Observation epoch (overrides ``settings.epoch``); needed in corrected mode.
    fix : mapping of str to float, optional
        Parameters held at the given values.
    free : iterable of str
        Parameters estimated besides the default ``p1 .. p7, K1``.
    replica : bool
        Reproduce the paper's setup (needs ``settings.replica``): both defects, the
        paper's discard set, no rejection, ``floor(y / 128)`` subframes.
    defects : iterable of {"a", "b"}
        For studies of the paper's defects in an otherwise corrected calibration
        (outlier rule, seam rule): ``"a"`` uses the paper's defective catalogue
        directions (:func:`~alignest.stars.defects.replica_unit_vectors`; ``epoch``
        is then not used), ``"b"`` the printed ``[replica] B1`` instead of the
        three-star start. ``replica=True`` implies both.
    reject_k : float or None
        Outlier rule factor ``k`` (default 3); None disables rejection. Ignored in
        replica mode (the paper's discard set is used).
    seam_margin_px, match_radius_px : float, optional
        Override the settings.
    solver : callable, optional
        ``solver(problem, **kwargs) -> EstimationResult`` (the outlier rule passes
        warm-start values as keywords); default Levenberg-Marquardt of
        :func:`alignest.estimation.batch.solve_batch`.

    Returns
    -------
    JunoCamCalibration

    Raises
    ------
    InputError
        Unknown identifiers or parameters, malformed values (naming file, line,
        star or parameter).
    InsufficientDataError
        Fewer usable stars than free parameters.
    """
    if not isinstance(starlist, StarList):
        raise InputError(f"calibrate_junocam needs a StarList, got {type(starlist).__name__}")
    config = settings.config
    cat = load_catalog(catalog)
    mode: Mode = "replica" if replica else "corrected"
    chosen = {"a", "b"} if replica else set(defects)
    unknown = chosen - {"a", "b"}
    if unknown:
        raise InputError(f"unknown defect(s) {sorted(unknown)}: the paper's are 'a' and 'b'")
    if ("b" in chosen or replica) and settings.replica is None:
        raise InputError(
            f"--replica-paper needs a [replica] section with the paper's B1 in the settings "
            f"({settings.describe()})")
    applied = tuple(label for key, label in (("a", DEFECT_A), ("b", DEFECT_B)) if key in chosen)
    if "a" in chosen:
        ep = None

        def directions(c: Catalog, idx):
            return replica_unit_vectors(c, idx)
    else:
        ep_raw = epoch if epoch is not None else settings.epoch
        if ep_raw is None:
            raise InputError(
                "no observation epoch: give --epoch DATE or [observation] epoch in the settings "
                f"({settings.describe()}); catalogue positions need it for proper motion")
        ep = julian_year(ep_raw)

        def directions(c: Catalog, idx):
            return c.unit_vectors(ep, settings.velocity_km_s, indices=idx)
    if replica:
        reject_k = None
        seam_margin = 0.0
    else:
        seam_margin = settings.seam_margin_px if seam_margin_px is None else float(seam_margin_px)
    if reject_k is not None and not (np.isfinite(reject_k) and reject_k > 0):
        raise InputError(f"the outlier factor k must be a positive number, got {reject_k!r}")
    radius = settings.match_radius_px if match_radius_px is None else float(match_radius_px)
    if not (np.isfinite(radius) and radius >= 0):
        raise InputError(f"the match radius must be >= 0 px, got {radius!r}")

    # -- rows -----------------------------------------------------------------------------
    cat_index, cat_id = resolve_identifiers(starlist, cat)
    exclusions: list[str] = []
    height = config.swath_height_px
    outside = ((starlist.x < 0) | (starlist.x >= config.width_px) | (starlist.y < 0)
               | (starlist.y >= height))
    for i in np.flatnonzero(outside):
        exclusions.append(f"{_row_where(starlist, int(i))}: blip ({starlist.x[i]:g}, "
                          f"{starlist.y[i]:g}) is outside the {config.width_px} x {height} px "
                          "swath: excluded")
    repeats = np.where(outside, -1, duplicate_rows(starlist))
    exclusions += duplicate_exclusions(starlist, repeats)
    outside = outside | (repeats >= 0)  # neither enters the fit
    layout = build_layout(settings.initial, fix=fix, free=free)
    n_free = layout.n_free_global
    source = starlist_source(starlist)

    def make_rows(select: np.ndarray, ids_override: dict[int, str] | None = None) -> _Rows:
        ids_override = ids_override or {}
        v = directions(cat, cat_index[select]) if select.size else np.zeros((0, 3))
        xy = starlist.xy[select]
        floor = np.floor(xy[:, 1] / config.framelet_lines).astype(np.int64)
        alt = seam_neighbours(xy[:, 1], config.framelet_lines, config.subframes, seam_margin)
        prior = np.zeros(select.size, dtype=bool)
        reason = [""] * select.size
        if replica:
            note = settings.replica.discard_note
            for k, i in enumerate(select):
                if starlist.note[i] == note:
                    prior[k] = True
                    reason[k] = f"paper's discard set (note {note!r})"
        stars = [ids_override.get(int(i), str(starlist.star[i])) for i in select]
        return _Rows(
            rows=select, v=v, xy=xy,
            sigma=None if starlist.sigma is None else starlist.sigma[select],
            labels=[f"{s} (line {_line(starlist, i)})" if _line(starlist, i) is not None
                    else f"{s} (row {i})" for s, i in zip(stars, select, strict=True)],
            catalog_ids=[ids_override.get(int(i), cat_id[i]) for i in select],
            stars=stars, prior_discard=prior, prior_reason=reason,
            subframe=floor.copy(), floor=floor, alternative=alt, source=source)

    identified = np.flatnonzero((cat_index >= 0) & ~outside)
    unidentified = np.flatnonzero((cat_index < 0) & ~outside)
    rows = make_rows(identified)
    if rows.rows.size < 3:
        raise InsufficientDataError(
            f"{source}: {rows.rows.size} identified star(s) inside the swath: at least 3 are "
            "needed to fix the attitude")

    # -- start attitude -------------------------------------------------------------------
    if "b" in chosen:
        B1 = np.array(settings.replica.B1, dtype=float)
        start = StartAttitude("replica", (), np.nan,
                              "B1 = the paper's printed rotation of frame 0 ([replica] B1), "
                              "not orthonormal: " + DEFECT_B)
    else:
        B1, start = three_star_start(rows.xy, rows.subframe, rows.v, cat_index[rows.rows],
                                     rows.labels, settings.initial, settings)
    p0 = np.array([layout.param(n).value for n in PARAM_NAMES], dtype=float)
    pred0 = CompiledJunoCamModel(config, rows.subframe, B1).evaluate(
        rows.v, p0, jacobians=False, on_invalid="mask")
    if start.method == "replica":
        err0 = np.linalg.norm(pred0.y - rows.xy, axis=1)
        start = StartAttitude(start.method, (), float(np.nanmedian(err0)), start.description)
    behind = np.flatnonzero(~pred0.valid) if pred0.valid is not None else np.zeros(0, int)
    if behind.size:
        for k in behind:
            exclusions.append(f"{_row_where(starlist, int(rows.rows[k]))}: the star is behind "
                              "the camera (z >= 0) with the start attitude: excluded (wrong "
                              "identification?)")
        keep = np.setdiff1d(np.arange(rows.rows.size), behind)
        rows = make_rows(rows.rows[keep])

    # -- fit, identify, refit ---------------------------------------------------------------
    solver = _default_solver() if solver is None else solver
    state = _fit(rows, layout, config, B1, solver, reject_k, n_free, seam_margin > 0)
    idents: list[Identification] = []
    if unidentified.size:
        taken = {(cid, int(s)) for cid, s in zip(rows.catalog_ids, rows.subframe, strict=True)}
        idents = _identify(starlist, unidentified, cat, directions, state.result.values, config,
                           B1, settings, taken, radius)
        matched = {m.row: m.star for m in idents if m.status == "matched"}
        if matched:
            for r, ident in matched.items():
                cat_index[r] = cat.lookup(ident)
            select = np.sort(np.concatenate([rows.rows, np.array(list(matched), dtype=np.intp)]))
            rows = make_rows(select, matched)
            layout = layout.with_values({n: state.result.values[n] for n in layout.free_global})
            state = _fit(rows, layout, config, B1, solver, reject_k, n_free, seam_margin > 0)

    # -- results ------------------------------------------------------------------------------
    result = state.result
    values = {n: float(result.values[n]) for n in PARAM_NAMES}
    pred = _predict(rows, values, config, B1)
    err = np.linalg.norm(pred - rows.xy, axis=1)
    used = state.used
    n_used = int(used.sum())
    rms = float(np.sqrt(np.sum(err[used] ** 2) / max(n_used, 1)))
    sel_used = np.flatnonzero(used)
    problem = _problem(rows, sel_used, layout, config, B1)
    g = np.array([values[n] for n in layout.free_global])
    lin = problem.linearize(g)
    dof = 2 * n_used - n_free
    if rows.sigma is None:
        scale = float(np.sqrt(np.sum(err[used] ** 2) / dof)) if dof > 0 else np.nan
        sigma_source = (f"blips weighted equally; covariance scaled by the scatter of the fit, "
                        f"s = {scale:.4g} px per axis (2 n_used - n_free = {dof})")
        jw = lin.jg / scale if np.isfinite(scale) and scale > 0 else lin.jg
    else:
        sigma_source = "the star list's sigma column (covariance not rescaled)"
        jw = lin.jg
    report = observability_report(jw, layout.free_global, rotation_names=("p1", "p2", "p3"))
    sigma = {n: (None if layout.param(n).fixed else report.sigma.get(n)) for n in PARAM_NAMES}
    rejected_reason = {}
    fitted = np.flatnonzero(~rows.prior_discard)  # rejection rows index these
    for rej in result.rejected:
        rejected_reason[int(fitted[rej.row])] = (
            f"rejected as an outlier: its error was {rej.error:.3f} px > {reject_k:g} x RMS = "
            f"{rej.threshold:.3f} px")
    residuals = []
    for k, i in enumerate(rows.rows):
        reason = rows.prior_reason[k] or rejected_reason.get(k, "")
        if not used[k] and not reason:
            reason = "not used"
        residuals.append(ResidualRow(
            row=int(i), line=_line(starlist, i), star=rows.stars[k],
            catalog_id=rows.catalog_ids[k], x=float(rows.xy[k, 0]), y=float(rows.xy[k, 1]),
            x_model=float(pred[k, 0]), y_model=float(pred[k, 1]), error_px=float(err[k]),
            discarded=not bool(used[k]), reason="" if used[k] else reason,
            subframe=int(rows.subframe[k]), note=str(starlist.note[i])))
    seam_choices = tuple(
        SeamChoice(row=int(rows.rows[k]), line=_line(starlist, rows.rows[k]),
                   star=rows.stars[k], y=float(rows.xy[k, 1]),
                   floor_subframe=int(rows.floor[k]), alternative=int(rows.alternative[k]),
                   error_floor_px=ef, error_alternative_px=ea, chosen=ch)
        for k, ef, ea, ch in state.seam)
    for m in idents:
        if m.status != "matched":
            exclusions.append(f"{_row_where(starlist, m.row)}: {m.describe()}")
    R0 = reference_rotation(np.array([values[n] for n in PARAM_NAMES]), B1)
    # the same linearisation, unwhitened (px per parameter unit)
    jac_px = lin.jg if rows.sigma is None else lin.jg * rows.sigma[sel_used][:, None, None]
    words = explain_observability(report, jac_px, rms, config)
    stated = rows.sigma is not None
    quality = judge_junocam_fit(result, stated=stated, scale=scale if not stated else 1.0)
    noise_px = float(np.median(rows.sigma[sel_used])) if stated else float(scale)
    # (sigmas of an unfinished fit mean nothing: the not-converged warning says so)
    weak = (undetermined_warnings(report, jac_px, noise_px, PARAM_DESCRIPTIONS, PARAM_UNITS)
            if quality.converged else [])
    if quality.converged:  # correlated intrinsics whose combination is determined: a note
        quality = replace(quality, notes=(*quality.notes, *undetermined_notes(
            report, jac_px, noise_px)))
    sigma_scale = 1.0 if stated or not (np.isfinite(scale) and scale > 0) else float(scale)
    return JunoCamCalibration(
        mode=mode, names=PARAM_NAMES, values=values, sigma=sigma,
        fixed={n: bool(layout.param(n).fixed) for n in PARAM_NAMES},
        free_names=tuple(layout.free_global), B1=B1, R0=R0, rms_px=rms, n_used=n_used,
        n_discarded=int(len(residuals) - n_used), residuals=tuple(residuals),
        observability=report, observability_words=tuple(words), seam_choices=seam_choices,
        identifications=tuple(idents), exclusions=tuple(exclusions), start=start,
        catalog_name=cat.name, epoch=ep, defects=applied, sigma_source=sigma_source,
        estimate=result, settings=settings, starlist=starlist, quality=quality,
        warnings=(*quality.warnings, *weak, *exclusions), sigma_scale=sigma_scale)
