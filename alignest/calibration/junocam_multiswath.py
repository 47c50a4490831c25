"""JunoCam calibration from several swaths at once (Eichstädt 2016, section 4.2.1).

One red-filter swath cannot separate the optical centre ``p7`` from the rotation
about the spin axis (4.1.6); "adding swaths of other filters would reduce the
bias" (4.2.1, item 1). :func:`calibrate_junocam_swaths` fits the star lists of
several swaths -- other images, or other filters' readout regions -- as the
frames of one :class:`~alignest.estimation.problem.MeasurementProblem`:

* per swath (frame parameters): the attitude ``p1, p2, p3``, a rotation
  correction on top of that swath's own start ``B1``, and the spin ``p4``;
* shared (global parameters): the intrinsics ``p5, p6, p7, K1`` (and ``K2``).

The model is :class:`~alignest.instruments.junocam_swaths.MultiSwathModel`
(per-row swath, subframe, readout region and ``B1``; ``select_rows`` for
sub-problems), solved by the Schur batch
(:func:`~alignest.estimation.schur.solve_schur`, frames eliminated in closed
form) or sequentially, swath after swath, by the Kalman filter
(:func:`~alignest.estimation.kalman.solve_kalman`).

Pipeline
--------
1. **Each swath alone.** Every star list is calibrated by itself with its own
   settings (:func:`~alignest.calibration.junocam.calibrate_junocam`: rows,
   identifiers, outside-the-swath exclusions, three-star start, fit with outlier
   rejection, framelet-seam choices, identification of unidentified blips). A
   swath with too few stars for all of its own parameters is fitted with the
   intrinsics held at their start values (attitude and spin only, at least 4
   usable rows); with fewer than 3 identified stars (no start attitude) the
   calibration stops with an error naming the star list and swath.
2. **Joint start.** Swath ``k`` keeps its rows (every row that entered its own
   fit, outliers included: the joint fit decides again), the subframes chosen
   there, and ``B1_k = R0_k``, its own fitted rotation (proper), so ``p1 .. p3``
   start at 0; ``p4`` starts at its own fit. The intrinsics start from the first
   swath's own fit.
3. **Joint fit.** Levenberg-Marquardt with the Schur elimination (or the Kalman
   filter), wrapped by the outlier rule over all rows (reject the worst row
   while its error exceeds ``k`` times the RMS of all used rows).
4. **Uncertainties** as for one swath: without a ``sigma`` column the covariance
   is scaled by the fit's scatter ``s^2 = sum |r|^2 / (2 n_used - n_free)``
   (``n_free`` counts every swath's frame parameters); with one, unscaled.

Every swath's own fit stays in the result (``swaths[k].alone``): the report
prints each intrinsic parameter's sigma from each swath alone beside the joint
one.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import AlignestError, InputError, InsufficientDataError
from ..estimation.fit_quality import FitQuality
from ..estimation.observability import ObservabilityReport, observability_report
from ..estimation.problem import MeasurementProblem
from ..estimation.result import EstimationResult
from ..instruments.junocam import JunoCamConfig, reference_rotation
from ..instruments.junocam_swaths import (
    FRAME_PARAMS,
    GLOBAL_PARAMS,
    MultiSwathModel,
    multiswath_layout,
    qualified_name,
)
from ..params import Layout
from ..stars.readers import load_catalog
from ..stars.starlist import StarList
from .junocam import (
    PARAM_DESCRIPTIONS,
    PARAM_NAMES,
    PARAM_UNITS,
    JunoCamCalibration,
    ResidualRow,
    build_layout,
    calibrate_junocam,
    calibration_json,
    parameters_json,
    starlist_source,
)
from .junocam_quality import judge_junocam_fit, undetermined_notes, undetermined_warnings
from .junocam_settings import JunoCamSettings

__all__ = ["SwathData", "multiswath_problem", "SwathResult", "MultiSwathCalibration",
           "calibrate_junocam_swaths", "ESTIMATORS", "KALMAN_DIFFUSE"]

#: joint estimators of :func:`calibrate_junocam_swaths`
ESTIMATORS = ("schur", "kalman")

#: 1-sigma of the diffuse initial covariance of the Kalman estimator (parameter
#: units; hundreds to thousands of times the sigmas of a swath: they pull the
#: estimate by about (sigma / diffuse)^2 of its distance, negligible)
KALMAN_DIFFUSE: dict[str, float] = {"p1": 0.1, "p2": 0.1, "p3": 0.1, "p4": 1e-2, "p5": 100.0,
                                    "p6": 200.0, "p7": 200.0, "K1": 1e-6, "K2": 1e-12}


# ------------------------------------------------------------------------------ problem
@dataclass(frozen=True)
class SwathData:
    """The rows of one swath, ready for a multi-swath problem.

    Attributes
    ----------
    config : JunoCamConfig
        Readout region and swath geometry.
    B1 : ndarray, shape (3, 3)
        Initial map J2000 -> camera(subframe 0) of this swath.
    v : ndarray, shape (n, 3)
        Catalog directions (J2000 unit vectors).
    xy : ndarray, shape (n, 2)
        Measured blips, swath px.
    subframe : ndarray of int, shape (n,)
    sigma : ndarray, shape (n,), or None
        1-sigma per row, px (None: 1 px, to be rescaled by the scatter).
    labels : tuple of str
        Row labels for messages (``"HIP 1234 (B.csv, line 7)"``).
    """

    config: JunoCamConfig
    B1: np.ndarray
    v: np.ndarray
    xy: np.ndarray
    subframe: np.ndarray
    sigma: np.ndarray | None = None
    labels: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(len(self.v))


def multiswath_problem(swaths: Sequence[SwathData], layout: Layout, *,
                       frame_prior_mean=None, frame_prior_cov=None) -> MeasurementProblem:
    """One measurement problem over several swaths: frame ``k`` = swath ``k``.

    Parameters
    ----------
    swaths : sequence of SwathData
        Rows in order: swath 0's, then swath 1's, ...
    layout : Layout
        Usually :func:`~alignest.instruments.junocam_swaths.multiswath_layout`
        (``p1 .. p4`` frame, the intrinsics global).
    frame_prior_mean, frame_prior_cov : array_like, optional
        Priors on the frame parameters (eq 41), as for
        :class:`~alignest.estimation.problem.MeasurementProblem`.

    Returns
    -------
    MeasurementProblem
        Model :class:`~alignest.instruments.junocam_swaths.MultiSwathModel`.
    """
    if not swaths:
        raise InputError("a multi-swath problem needs at least one swath")
    with_sigma = [s.sigma is not None for s in swaths]
    if any(with_sigma) and not all(with_sigma):
        raise InputError("either every swath gives a sigma per row or none does")
    swath = np.concatenate([np.full(len(s), k, dtype=np.int64) for k, s in enumerate(swaths)])
    model = MultiSwathModel([s.config for s in swaths], swath,
                            np.concatenate([np.asarray(s.subframe, dtype=np.int64)
                                            for s in swaths]),
                            np.stack([np.asarray(s.B1, dtype=float) for s in swaths]))
    labels = []
    for k, s in enumerate(swaths):
        labels += list(s.labels) if s.labels else [f"swath {k + 1} row {i}" for i in range(len(s))]
    sigma = np.concatenate([s.sigma for s in swaths]) if all(with_sigma) else None
    return MeasurementProblem(
        model, layout, np.concatenate([s.v for s in swaths]),
        np.concatenate([s.xy for s in swaths]), frame=swath, n_frames=len(swaths),
        sigma=sigma, frame_prior_mean=frame_prior_mean, frame_prior_cov=frame_prior_cov,
        row_labels=tuple(labels))


# ------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class SwathResult:
    """One swath of a multi-swath calibration.

    Attributes
    ----------
    index : int
        0-based swath number (the frame).
    label : str
        The star list (file name).
    settings : JunoCamSettings
    values, sigma, fixed : dict
        ``p1 .. p4`` of this swath in the joint fit (sigma None when fixed).
    B1 : ndarray, shape (3, 3)
        Its start rotation (its own fit's ``R0``).
    R0 : ndarray, shape (3, 3)
        Joint-fit J2000 -> camera(subframe 0), ``B4 B3 B2 B1``.
    rms_px : float
        RMS error of its used rows in the joint fit.
    n_used, n_discarded : int
    residual_range : tuple of int
        ``[start, stop)`` of its rows in :attr:`MultiSwathCalibration.residuals`.
    alone : JunoCamCalibration
        The swath calibrated by itself (step 1).
    alone_note : str
        How it was calibrated alone (empty, or why the intrinsics were held).
    """

    index: int
    label: str
    settings: JunoCamSettings
    values: dict
    sigma: dict
    fixed: dict
    B1: np.ndarray
    R0: np.ndarray
    rms_px: float
    n_used: int
    n_discarded: int
    residual_range: tuple[int, int]
    alone: JunoCamCalibration = field(repr=False)
    alone_note: str = ""

    @property
    def config(self) -> JunoCamConfig:
        return self.settings.config

    def parameters_json(self) -> dict:
        return parameters_json(FRAME_PARAMS, self.values, self.sigma, self.fixed)

    def to_json(self) -> dict:
        return {
            "starlist": self.label,
            "settings": self.settings.describe(),
            "readout_start_line": float(self.config.readout_start_line),
            "parameters": self.parameters_json(),
            "R0": self.R0.tolist(),
            "B1": self.B1.tolist(),
            "rms_px": float(self.rms_px),
            "n_used": int(self.n_used),
            "n_discarded": int(self.n_discarded),
            "residual_range": [int(self.residual_range[0]), int(self.residual_range[1])],
            "alone": {"parameters": self.alone.parameters_json(),
                      "rms_px": float(self.alone.rms_px), "n_used": int(self.alone.n_used),
                      "note": self.alone_note},
        }


@dataclass(frozen=True)
class MultiSwathCalibration:
    """Result of :func:`calibrate_junocam_swaths`.

    Attributes
    ----------
    names : tuple of str
        ``p1 .. p7, K1, K2``.
    values, sigma, fixed : dict
        The joint intrinsics ``p5 .. K2`` and, for ``p1 .. p4``, the first swath's
        values (every swath's are in :attr:`swaths`).
    free_names : tuple of str
        Free parameters of the joint fit: the free intrinsics, then every swath's
        free frame parameters qualified by swath (``p3_s2``).
    swaths : tuple of SwathResult
    R0, B1 : ndarray, shape (3, 3)
        The first swath's.
    rms_px : float
        ``sqrt(sum |r|^2 / n_used)`` over the used rows of every swath, px.
    n_used, n_discarded : int
    residuals : tuple of ResidualRow
        Every row of every swath (swath 1's first, each in star-list order).
    residual_swath : ndarray of int
        The swath (0-based) of every residual row.
    observability : ObservabilityReport
        Of the joint free parameters at the solution.
    observability_words : tuple of str
    exclusions : tuple of str
        Rows left out before the fits, seam moves and identifications, by swath.
    sigma_source : str
    estimator : str
        ``"schur"`` or ``"kalman"``.
    estimate : EstimationResult
    layout : Layout
    quality : FitQuality
        The judgement of the joint fit.
    warnings : tuple of str
        The joint fit's quality, parameters not determined in practice, and every
        swath's rows left out before the fits.
    notes : tuple of str
        Remarks that are not warnings: seam moves, identifications, swaths
        calibrated alone with the intrinsics held.
    sigma_scale : float
        Factor applied to the 1-sigmas (the scatter in px without sigma columns).
    """

    names: tuple[str, ...]
    values: dict
    sigma: dict
    fixed: dict
    free_names: tuple[str, ...]
    swaths: tuple[SwathResult, ...]
    R0: np.ndarray
    B1: np.ndarray
    rms_px: float
    n_used: int
    n_discarded: int
    residuals: tuple[ResidualRow, ...]
    residual_swath: np.ndarray
    observability: ObservabilityReport
    observability_words: tuple[str, ...]
    exclusions: tuple[str, ...]
    sigma_source: str
    estimator: str
    estimate: EstimationResult = field(repr=False)
    layout: Layout = field(repr=False)
    quality: FitQuality | None = None
    warnings: tuple[str, ...] = ()
    held: str = ""
    notes: tuple[str, ...] = ()
    sigma_scale: float = 1.0

    @property
    def condition_number(self) -> float | None:
        return self.observability.condition_number

    def parameters_json(self) -> dict:
        return parameters_json(self.names, self.values, self.sigma, self.fixed)

    def correlation_json(self) -> dict:
        """``{"names", "matrix"}``: the correlation of the free parameters at the solution."""
        return self.observability.correlation_json()

    def to_json(self) -> dict:
        """``calibration.json``: the single-swath keys (docs/junocam_calibration.md),
        with ``"starlist"`` the list of every swath's star-list record (``{"path",
        "name", "sha256", "rows"}``, in swath order), plus ``"swaths"`` (one entry per
        swath) and ``"estimator"``."""
        from .starlist_record import starlist_record

        return {"starlist": [starlist_record(s.alone.starlist) for s in self.swaths],
                **calibration_json(self), "swaths": [s.to_json() for s in self.swaths],
                "estimator": self.estimator}


# --------------------------------------------------------------------------- pipeline
def _where(starlist: StarList, k: int, n: int) -> str:
    name = str(starlist.path) if starlist.path is not None else f"star list {k + 1}"
    return f"{name} (swath {k + 1} of {n})"


def _reraise(exc: AlignestError, where: str):
    """The same error with the swath named in front."""
    try:
        new = type(exc)(f"{where}: {exc}")
    except TypeError:  # pragma: no cover - every alignest error takes a message
        raise exc from None
    raise new from None


def _alone(starlist, settings, cat, k, n, *, epoch, fix, free, reject_k, seam_margin_px,
           match_radius_px) -> tuple[JunoCamCalibration, str]:
    """Step 1: the swath by itself (intrinsics held at the start values if too few stars)."""
    where = _where(starlist, k, n)
    kw = dict(catalog=cat, epoch=epoch, reject_k=reject_k, seam_margin_px=seam_margin_px,
              match_radius_px=match_radius_px)
    own = f"{starlist_source(starlist)}: "  # the swath's own messages name its star list

    def unprefixed(exc) -> str:
        text = str(exc)
        return text[len(own):] if text.startswith(own) else text

    try:
        return calibrate_junocam(starlist, settings, fix=fix, free=free, **kw), ""
    except InsufficientDataError as exc:
        first = unprefixed(exc)
    except AlignestError as exc:
        _reraise(exc, where)
    held = {name: float(fix[name]) if name in fix else float(settings.initial[name])
            for name in GLOBAL_PARAMS}
    held.update({name: float(v) for name, v in fix.items()})
    try:
        cal = calibrate_junocam(starlist, settings, fix=held,
                                free=[m for m in free if m not in held], **kw)
    except InsufficientDataError as exc:
        raise InsufficientDataError(
            f"{where}: too few stars: {unprefixed(exc)}. Each swath needs at least 3 "
            "identified stars (its start attitude) and at least 4 usable rows (its p1, p2, "
            "p3, p4)") from None
    except AlignestError as exc:
        _reraise(exc, where)
    note = (f"too few stars for all of its own parameters ({first}); calibrated alone with "
            "the intrinsics held at their start values (attitude and spin only)")
    return cal, note


def _swath_data(cal: JunoCamCalibration, cat, k: int) -> SwathData:
    """Step 2: the rows of a swath's own fit, its subframes and B1 = its fitted R0."""
    sl = cal.starlist
    rows = np.array([r.row for r in cal.residuals], dtype=np.intp)
    idx = np.array([cat.lookup(r.catalog_id) for r in cal.residuals], dtype=np.intp)
    # the directions of the swath's own fit: its epoch and, in a corrected run, its
    # aberration
    vel = cal.settings.velocity_km_s if cal.epoch is not None else None
    v = cat.unit_vectors(cal.epoch, vel, indices=idx) if len(idx) else np.zeros((0, 3))
    xy = np.array([[r.x, r.y] for r in cal.residuals], dtype=float).reshape(-1, 2)
    sub = np.array([r.subframe for r in cal.residuals], dtype=np.int64)
    name = sl.path.name if sl.path is not None else f"swath {k + 1}"
    labels = tuple(f"{r.star} ({name}, line {r.line})" if r.line is not None
                   else f"{r.star} ({name}, row {r.row})" for r in cal.residuals)
    return SwathData(config=cal.settings.config, B1=np.array(cal.R0, dtype=float), v=v, xy=xy,
                     subframe=sub, sigma=None if sl.sigma is None else sl.sigma[rows],
                     labels=labels)


def _joint_solver(estimator: str):
    if estimator == "schur":
        from ..estimation.schur import solve_schur

        def solve(problem, **kwargs):
            return solve_schur(problem, method="levenberg-marquardt", **kwargs)
        return solve
    from ..estimation.kalman import solve_kalman

    def solve_k(problem, **kwargs):  # warm starts ignored: the priors stay where they are
        lay = problem.layout
        diffuse = {n: KALMAN_DIFFUSE[n] for n in lay.free_global + lay.free_frame}
        return solve_kalman(problem, diffuse=diffuse, max_passes=20, pass_tol=1e-8)
    return solve_k


def calibrate_junocam_swaths(
    starlists: Sequence[StarList],
    settings: Sequence[JunoCamSettings],
    *,
    catalog="hipparcos",
    epoch=None,
    fix: Mapping[str, float] | None = None,
    free: Iterable[str] = (),
    reject_k: float | None = 3.0,
    seam_margin_px: float | None = None,
    match_radius_px: float | None = None,
    estimator: str = "schur",
) -> MultiSwathCalibration:
    """Calibrate JunoCam from several swaths jointly (see the module docstring).

    Parameters
    ----------
    starlists : sequence of StarList
        One per swath (a list must hold one swath: one ``frame`` label).
    settings : sequence of JunoCamSettings
        One per star list (readout region, start values, epoch, ...).
    catalog : str or Catalog
    epoch : float or str, optional
        Overrides every swath's ``[observation] epoch``.
    fix : mapping of str to float, optional
        Held fixed in every swath (``p1 .. p4``: the same value for every swath).
    free : iterable of str
        Estimated besides the default ``p1 .. p7, K1``.
    reject_k : float or None
        Outlier factor ``k`` (None: no rejection).
    seam_margin_px, match_radius_px : float, optional
        Override every swath's settings.
    estimator : {"schur", "kalman"}
        Joint solver: the Schur batch (Levenberg-Marquardt) or the Kalman filter
        (iterated, multi-pass, diffuse priors :data:`KALMAN_DIFFUSE`).

    Returns
    -------
    MultiSwathCalibration

    Raises
    ------
    InputError
        Bad arguments, or an error of a swath's own calibration (unknown
        identifier, malformed row...), naming the star list, swath, line and star.
    InsufficientDataError
        A swath with too few stars (naming it), or too few rows in all.
    """
    starlists, settings = list(starlists), list(settings)
    n = len(starlists)
    if n < 1 or len(settings) != n:
        raise InputError(f"calibrate_junocam_swaths needs one settings object per star list, "
                         f"got {n} star lists and {len(settings)} settings")
    if estimator not in ESTIMATORS:
        raise InputError(f"estimator must be one of {list(ESTIMATORS)}, got {estimator!r}")
    fix = dict(fix or {})
    free = list(free)
    for k, (sl, st) in enumerate(zip(starlists, settings, strict=True)):
        if not isinstance(sl, StarList) or not isinstance(st, JunoCamSettings):
            raise InputError(f"swath {k + 1}: needs a StarList and JunoCamSettings")
        frames = sorted({str(f) for f in sl.frame.tolist()})
        if len(frames) > 1:
            raise InputError(f"{_where(sl, k, n)}: one swath per star list, but it has frames "
                             f"{frames}; split it into one file per swath")
    with_sigma = [sl.sigma is not None for sl in starlists]
    if any(with_sigma) and not all(with_sigma):
        missing = [str(sl.path or f"star list {k + 1}") for k, sl in enumerate(starlists)
                   if sl.sigma is None]
        raise InputError(f"either every star list has a sigma column or none: {missing} "
                         "have none")
    cat = load_catalog(catalog)
    base = build_layout(settings[0].initial, fix=fix, free=free)  # validates the names

    # 1. each swath alone
    alone, notes = [], []
    for k, (sl, st) in enumerate(zip(starlists, settings, strict=True)):
        cal, note = _alone(sl, st, cat, k, n, epoch=epoch, fix=fix, free=free,
                           reject_k=reject_k, seam_margin_px=seam_margin_px,
                           match_radius_px=match_radius_px)
        alone.append(cal)
        notes.append(note)
    names = settings[0].config.param_names
    for k, cal in enumerate(alone[1:], 1):
        if cal.settings.config.param_names != names:  # pragma: no cover - one model here
            raise InputError(f"{_where(starlists[k], k, n)}: another distortion form")

    # 2. joint start
    data = [_swath_data(cal, cat, k) for k, cal in enumerate(alone)]
    first = alone[0]
    fixed = {nm: float(base.param(nm).value) for nm in PARAM_NAMES if base.param(nm).fixed}
    start = {nm: float(first.values[nm]) for nm in GLOBAL_PARAMS}
    start.update({nm: v for nm, v in fixed.items() if nm in GLOBAL_PARAMS})
    p4 = np.array([cal.values["p4"] for cal in alone])
    start["p4"] = float(p4[0])
    layout = multiswath_layout(start, n, frame_values=None if "p4" in fixed else {"p4": p4},
                               fixed=fixed, names=PARAM_NAMES)
    problem = multiswath_problem(data, layout)
    n_free = layout.n_free_global + n * layout.n_free_frame
    if problem.n_rows * 2 < n_free:
        lists = ", ".join(str(sl.path) if sl.path is not None else f"swath {k + 1} (in memory)"
                          for k, sl in enumerate(starlists))
        raise InsufficientDataError(f"{lists}: {problem.n_rows} rows in all for {n_free} free "
                                    "parameters of the joint fit")

    # 3. joint fit
    solver = _joint_solver(estimator)
    if reject_k is None:
        result = solver(problem)
    else:
        from ..estimation.robust import reject_outliers
        result = reject_outliers(solver, problem, k=reject_k,
                                 max_rejections=max(problem.n_rows - n_free, 0),
                                 warm_start=estimator == "schur")
    return _finish(alone, notes, data, problem, layout, result, estimator, reject_k)


def _finish(alone, notes, data, problem, layout, result, estimator, reject_k
            ) -> MultiSwathCalibration:
    n = len(alone)
    used = np.asarray(result.used, dtype=bool)
    g = np.asarray(result.x, dtype=float)
    f = np.asarray(result.frame_values, dtype=float)
    full = problem.full_params(g, f if layout.n_free_frame else None)
    pred = problem.model.evaluate(problem.inputs, full, jacobians=False).y
    err = np.linalg.norm(problem.measurements - pred, axis=1)
    n_used = int(used.sum())
    rms = float(np.sqrt(np.sum(err[used] ** 2) / max(n_used, 1)))
    n_free = layout.n_free_global + n * layout.n_free_frame
    dof = 2 * n_used - n_free
    if problem.sigma is None:
        scale = float(np.sqrt(np.sum(err[used] ** 2) / dof)) if dof > 0 else np.nan
        sigma_source = (f"blips weighted equally; covariance scaled by the scatter of the fit, "
                        f"s = {scale:.4g} px per axis (2 n_used - n_free = {dof})")
    else:
        scale = 1.0
        sigma_source = "the star lists' sigma column (covariance not rescaled)"
    # global values and sigmas
    values = {nm: float(result.values[nm]) for nm in GLOBAL_PARAMS if nm in result.values}
    sig_g = {nm: (None if s is None else float(s) * scale) for nm, s in result.sigma.items()}
    fnames = layout.free_frame
    swaths = []
    frame_sig = np.sqrt(np.einsum("kii->ki", result.frame_covariance)) * scale \
        if len(fnames) else np.zeros((n, 0))
    starts = np.concatenate([[0], np.cumsum([len(d) for d in data])])
    residuals, rswath = [], []
    rejected = {int(r.row): r for r in result.rejected}
    full_frames = np.broadcast_to(layout.full(g, f if layout.n_free_frame else None),
                                  (n, layout.n_full))
    for k in range(n):
        fv = {nm: float(full_frames[k, i]) for i, nm in enumerate(layout.names)
              if nm in FRAME_PARAMS}
        fsig = {nm: (float(frame_sig[k, fnames.index(nm)]) if nm in fnames else None)
                for nm in FRAME_PARAMS}
        ffix = {nm: nm not in fnames for nm in FRAME_PARAMS}
        p = np.array([fv["p1"], fv["p2"], fv["p3"]])
        R0 = reference_rotation(p, data[k].B1)
        sel = slice(int(starts[k]), int(starts[k + 1]))
        uk = used[sel]
        ek = err[sel]
        rms_k = float(np.sqrt(np.sum(ek[uk] ** 2) / max(int(uk.sum()), 1)))
        cal = alone[k]
        for j, r in enumerate(cal.residuals):
            i = int(starts[k]) + j
            reason = ""
            if not used[i]:
                rej = rejected.get(i)
                reason = (f"rejected as an outlier in the joint fit: its error was "
                          f"{rej.error:.3f} px > {reject_k:g} x RMS = {rej.threshold:.3f} px"
                          if rej is not None else "not used")
            residuals.append(ResidualRow(
                row=r.row, line=r.line, star=r.star, catalog_id=r.catalog_id, x=r.x, y=r.y,
                x_model=float(pred[i, 0]), y_model=float(pred[i, 1]), error_px=float(err[i]),
                discarded=not bool(used[i]), reason=reason, subframe=r.subframe, note=r.note))
            rswath.append(k)
        swaths.append(SwathResult(
            index=k, label=str(cal.starlist.path) if cal.starlist.path is not None
            else f"star list {k + 1}", settings=cal.settings, values=fv, sigma=fsig,
            fixed=ffix, B1=data[k].B1, R0=R0, rms_px=rms_k, n_used=int(uk.sum()),
            n_discarded=int((~uk).sum()), residual_range=(int(starts[k]), int(starts[k + 1])),
            alone=cal, alone_note=notes[k]))
    s0 = swaths[0]
    all_values = dict(values)
    all_values.update(s0.values)
    all_sigma = {nm: sig_g.get(nm) for nm in GLOBAL_PARAMS}
    all_sigma.update(s0.sigma)
    all_fixed = {nm: bool(layout.param(nm).fixed) for nm in PARAM_NAMES}
    # observability of the joint free parameters (whitened by the scatter)
    used_rows = np.flatnonzero(used)
    lin = problem.linearize(g, f if layout.n_free_frame else None, used_rows)
    ng, nf = layout.n_free_global, layout.n_free_frame
    jac = np.zeros((len(used_rows), 2, ng + n * nf))
    jac[:, :, :ng] = lin.jg
    fr = problem.frame[used_rows]
    for k in range(n):
        m = fr == k
        jac[m, :, ng + k * nf:ng + (k + 1) * nf] = lin.jf[m]
    qnames = tuple(layout.free_global) + tuple(qualified_name(nm, k) for k in range(n)
                                               for nm in fnames)
    jw = jac / scale if np.isfinite(scale) and scale > 0 else jac
    report = observability_report(jw, qnames, rotation_names=tuple(
        qualified_name(nm, k) for k in range(n) for nm in ("p1", "p2", "p3") if nm in fnames))
    words = _explain(report, swaths, all_sigma, layout)
    exclusions, left_out, remarks = [], [], []
    for k, cal in enumerate(alone):
        tag = f"swath {k + 1} ({swaths[k].label})"
        left_out += [f"{tag}: {e}" for e in cal.exclusions]
        remarks += [f"{tag}: seam: {s.describe()}" for s in cal.seam_choices
                    if s.chosen != s.floor_subframe]
        remarks += [f"{tag}: identified: {m.describe()}" for m in cal.identifications
                    if m.status == "matched"]
        if notes[k]:
            remarks.append(f"{tag}: {notes[k]}")
    for k in range(n):  # the report's list, swath by swath as before
        tag = f"swath {k + 1} ({swaths[k].label}): "
        exclusions += [e for e in left_out + remarks if e.startswith(tag)]
    stated = problem.sigma is not None
    quality = judge_junocam_fit(result, stated=stated, scale=scale)
    noise_px = (float(np.median(np.asarray(problem.sigma, dtype=float)[used_rows])) if stated
                else float(scale))
    jac_px = jac if not stated else jac * np.asarray(problem.sigma, dtype=float)[
        used_rows][:, None, None]
    weak = undetermined_warnings(report, jac_px, noise_px, PARAM_DESCRIPTIONS, PARAM_UNITS,
                                 where="the swaths", base_name=lambda nm: nm.split("_s")[0]
                                 ) if quality.converged else []
    if quality.converged:  # correlated intrinsics whose combination is determined: a note
        quality = replace(quality, notes=(*quality.notes, *undetermined_notes(
            report, jac_px, noise_px, where="the swaths",
            base_name=lambda nm: nm.split("_s")[0])))
    return MultiSwathCalibration(
        names=PARAM_NAMES, values=all_values, sigma=all_sigma, fixed=all_fixed,
        free_names=qnames, swaths=tuple(swaths), R0=s0.R0, B1=s0.B1, rms_px=rms,
        n_used=n_used, n_discarded=int(len(residuals) - n_used), residuals=tuple(residuals),
        residual_swath=np.asarray(rswath, dtype=np.int64), observability=report,
        observability_words=tuple(words), exclusions=tuple(exclusions),
        sigma_source=sigma_source, estimator=estimator, estimate=result, layout=layout,
        quality=quality, warnings=(*quality.warnings, *weak, *left_out),
        notes=(*quality.notes, *remarks),
        sigma_scale=1.0 if stated or not (np.isfinite(scale) and scale > 0) else float(scale))


def _explain(report: ObservabilityReport, swaths, sigma, layout) -> list[str]:
    """The joint findings in words: conditioning, strong correlations, joint vs alone."""
    out = []
    cond = report.condition_number
    if cond is None:
        return ["The swaths together cannot determine every free parameter: "
                + "; ".join(report.messages)]
    out.append(f"All {len(report.names)} free parameters of the {len(swaths)} swaths are "
               f"determined (condition number of the column-scaled information matrix "
               f"{cond:.3g}).")
    for a, b, r in report.largest_correlations(len(report.names) ** 2):
        if abs(r) < 0.9:
            continue
        da = PARAM_DESCRIPTIONS[a.split("_s")[0]]
        db = PARAM_DESCRIPTIONS[b.split("_s")[0]]
        out.append(f"{a} ({da}) and {b} ({db}) are correlated at {r:+.4f}.")
    lines = ", ".join(f"{s.config.readout_start_line:g}-"
                      f"{s.config.readout_start_line + s.config.framelet_lines - 1:g}"
                      for s in swaths)
    for nm in GLOBAL_PARAMS:
        if layout.param(nm).fixed or sigma.get(nm) is None:
            continue
        alone = [s.alone.sigma.get(nm) for s in swaths]
        parts = ", ".join(f"swath {k + 1} alone {a:.3g}" if a is not None
                          else f"swath {k + 1} alone (held)" for k, a in enumerate(alone))
        text = f"{nm} ({PARAM_DESCRIPTIONS[nm]}): 1-sigma {sigma[nm]:.3g} {PARAM_UNITS[nm]} " \
               f"jointly; {parts}."
        finite = [a for a in alone if a is not None]
        if nm == "p7" and finite and len({s.config.readout_start_line for s in swaths}) > 1:
            first = alone[0] if alone[0] is not None else min(finite)
            text += (f" Swath 1 alone gives {first / sigma[nm]:.2g} times the joint sigma (the "
                     f"best single swath {min(finite) / sigma[nm]:.2g} times): one readout "
                     "strip sees the optical centre only from its own CCD lines, where moving "
                     "it up or down looks almost like turning the camera about the spin axis; "
                     f"strips at other CCD lines ({lines}) see it from elsewhere, and the "
                     "shared focal length and distortion must fit all of them at once.")
        out.append(text)
    return out
