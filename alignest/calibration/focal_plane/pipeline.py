"""The pipeline of :func:`calibrate_focal_plane` (steps in the package docstring)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from ...constraints import ConstraintSet
from ...errors import InputError
from ...geometry.rotations import rotation_matrix
from ...geometry.star_field import STAR_DISTRIBUTIONS
from ...instruments.shuster_lopes import THETA_NAMES
from ...stars.attitude_file import AttitudeFile, matrix_to_quaternion
from ...stars.catalog import ARCSEC_PER_RAD, Catalog, julian_year
from ...stars.identify import DEFAULT_AMBIGUITY_RATIO
from ...stars.readers import load_catalog
from ...stars.starlist import StarList
from .attitude_check import attitude_warning, check_known_attitudes
from .attitudes import apriori_attitudes
from .fit import (
    apply_fix,
    apply_held,
    apriori_points,
    check_earlier_pixels,
    earlier_free_principal_point,
    fit,
    reduced_information,
    report_from_information,
    unwhitened,
)
from .intrinsics import derive_intrinsics
from .models import Distortion, sensor_model
from .noise import earlier_floor, parse_noise_floor
from .principal_point import principal_point_check, principal_point_words
from .quality import (
    field_of,
    judge,
    undetermined_warnings,
    with_suspect,
)
from .records import (
    AttitudeMode,
    FocalPlaneCalibration,
    FocalPlaneResidual,
    FrameAttitude,
    PixelGeometry,
)
from .rows import check_match_options, select_rows, unidentified_summary
from .rows import drop_sparse_frames as _drop_sparse
from .screening import check_detector, inconsistent_rows
from .where import line_of
from .words import explain_observability

__all__ = ["calibrate_focal_plane"]


def calibrate_focal_plane(
    starlist: StarList,
    *,
    order: int | None = None,
    constraints: str | Mapping | ConstraintSet | None = None,
    distortion: Distortion = "polynomial",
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
    noise_floor: float | str | None = None,
    noise_floor_given_by: str = "--noise-floor",
    detector_px: tuple[float, float] | None = None,
    calibration=None,
    free=(),
) -> FocalPlaneCalibration:
    """Calibrate a framing sensor from a star list of many frames (module docstring).

    Parameters
    ----------
    starlist : StarList
        ``frame, star, x, y[, sigma]`` rows; x, y in focal-plane units or (with
        ``pixels``) px.
    order : int or None
        Polynomial distortion order, 1-9 (required for ``distortion="polynomial"``,
        refused for ``"brown-conrady"``).
    constraints : str, mapping, ConstraintSet or None
        The polynomial's set: ``"shuster-lopes"`` (eq 26, the default), ``"orthogonal"``
        (needs ``fov_deg``), ...; refused for ``"brown-conrady"`` (its principal point
        is held at the a priori centre).
    distortion : {"polynomial", "brown-conrady"}
        The S&L polynomial (default) or OpenCV's Brown-Conrady camera
        (:mod:`.models`).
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
    noise_floor : float, "auto" or None
        Error floor per axis in the star list's units (px with ``pixels``) added to
        each row's stated covariance, ``sigma^2 = C + floor^2 I`` (:mod:`.noise`);
        ``"auto"`` estimates it so that chi2 = dof. Default: ``"auto"`` for a star list
        with the ``sigma_x, sigma_y, rho_xy`` columns, none otherwise.
    noise_floor_given_by : str
        Where a given floor came from (report text).
    detector_px : (float, float), optional
        Detector width and height, px (needs ``pixels``; pixel centres ``0 .. W - 1``):
        rows outside it are excluded before the fit, and the field whose edge
        judges the parameters is the detector.
    calibration : path or EarlierCalibration, optional
        An earlier focal-plane ``calibration.json`` (``--calibration``): every
        global parameter it has is held at its value (``fix`` wins for a name it
        gives), so that only what belongs to these frames is estimated (with
        estimated attitude: each frame's attitude). Its error floor comes with it
        (``noise_floor`` None): the rows are weighted by ``C + floor^2`` with the
        calibration's floor, not a new estimate, so that the chi-square of new frames
        checks the calibration's noise model. Its ``--focal-px`` and ``--centre``
        come with it too: the held coefficients are relative to them, so ``pixels``
        that differ from the file's are refused (naming both).
    free : iterable of str
        Brown-Conrady: principal-point parameters to estimate (``"ppx"``, ``"ppy"``;
        ``--free ppx,ppy``); by default the principal point is held at the a priori
        centre. Refused for the polynomial. With ``calibration`` of a Brown-Conrady
        camera whose principal point was free, it is held at the file's value.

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
    if reject_k is not None and not (np.isfinite(reject_k) and reject_k > 0):
        raise InputError(f"the outlier factor k must be a positive number, got {reject_k!r}")
    tol = float(attitude_tolerance_deg)
    if not tol > 0:
        raise InputError(f"the attitude tolerance must be > 0 degrees, got {tol!r}")
    radius = check_match_options(match_radius, match_ratio, mag_limit, pixels)
    detector = check_detector(detector_px, pixels)
    earlier = None
    if calibration is not None:
        from ..earlier import EarlierCalibration, read_calibration

        earlier = (calibration if isinstance(calibration, EarlierCalibration)
                   else read_calibration(calibration))
        if earlier.family != "focal-plane":
            raise InputError(f"{earlier.describe()}: --model focal-plane needs the "
                             "calibration.json of a focal-plane calibration")
        check_earlier_pixels(earlier, pixels)
        free = tuple(free or ()) + earlier_free_principal_point(earlier, distortion)
    sensor = sensor_model(distortion, order, constraints, fov_deg=fov_deg,
                          distribution=distribution, free=free)
    cs, order = sensor.constraints, sensor.order
    weights = ("covariance" if starlist.covariance is not None else
               "sigma" if starlist.sigma is not None else "scatter")
    floor_note = ""
    if earlier is not None and noise_floor is None:
        # the calibration's noise model travels with it: its floor, not a new estimate
        carried = earlier_floor(earlier, pixels)
        if carried is not None and weights != "scatter":
            noise_floor, noise_floor_given_by = carried, f"the floor of {earlier.path}"
        elif carried:
            floor_note = (f"{earlier.path}: its error floor is not applied: the star list has "
                          "no sigma or covariance columns (rows weighted by the scatter)")
    floor_mode, floor_units = parse_noise_floor(noise_floor, pixels=pixels is not None,
                                                weights=weights)
    cat = load_catalog(catalog)
    layout = sensor.layout(attitude)
    held_text = ""
    if earlier is not None:
        layout, held_text = apply_held(layout, earlier, fix, sensor)
    layout = apply_fix(layout, fix)

    # -- steps 1-2: rows ------------------------------------------------------------------
    rows = select_rows(starlist, cat, ep, pixels=pixels, attitude_file=attitude_file,
                       radius=radius, match_ratio=match_ratio, mag_limit=mag_limit,
                       detector=detector, fov_deg=fov_deg)
    starlist = rows.starlist
    if floor_note:
        rows.notes.append(floor_note)
    estimated = attitude == "estimated"
    if estimated:
        rows.sel = _drop_sparse(rows, rows.sel, "identified", drop=drop_sparse_frames)
    v_all = np.full((len(starlist), 3), np.nan)
    v_all[rows.sel] = cat.unit_vectors(ep, indices=rows.cat_index[rows.sel])
    # -- step 2c: rows whose angles to the frame's other stars are wild ------------------
    rows.sel = inconsistent_rows(rows, v_all, rows.sel)  # leaves >= 2 stars in a frame

    # -- step 3: a priori attitudes -----------------------------------------------------------
    apr = apriori_attitudes(rows, v_all, attitude_file, tol, pixels)

    # -- steps 4-6: a priori points, fit ---------------------------------------------------------
    fr = apriori_points(rows, apr.attitude, v_all, estimated=estimated,
                        drop_sparse=drop_sparse_frames)
    solved = fit(rows, fr, layout, sensor, estimated=estimated, kalman=kalman,
                 reject_k=reject_k, floor_mode=floor_mode,
                 floor_value=floor_units / (pixels.focal_px if pixels is not None else 1.0),
                 floor_given_by=noise_floor_given_by)
    return _calibration(rows, fr, apr, solved, layout, sensor=sensor, cs=cs,
                        attitude=attitude,
                        attitude_file=attitude_file, pixels=pixels, reject_k=reject_k,
                        cat=cat, ep=ep, fov_deg=fov_deg, distribution=distribution,
                        radius=radius, match_ratio=match_ratio, detector=detector, v_all=v_all,
                        held_text=held_text)


def _calibration(rows, fr, apr, solved, layout, *, sensor, cs, attitude, attitude_file, pixels,
                 reject_k, cat, ep, fov_deg, distribution, radius, match_ratio, detector,
                 v_all, held_text="") -> FocalPlaneCalibration:
    """Steps 7-9: uncertainties, observability, the per-frame and per-row records, the fit's
    quality and the warnings."""
    starlist, xy_all, sig_all = rows.starlist, rows.xy, rows.sigma
    labels_all = rows.labels
    result, problem, sigma = solved.result, solved.problem, solved.sigma
    estimator, n_free = solved.estimator, solved.n_free
    rows_idx, used_frames = fr.rows, fr.frames
    used = np.asarray(result.used, dtype=bool)
    n_used = int(used.sum())
    g = np.asarray(result.x, dtype=float)
    f = np.asarray(result.frame_values, dtype=float)
    res_fp = np.asarray(result.residuals, dtype=float)
    pred_fp = xy_all[rows_idx] - res_fp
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
    elif solved.noise.weights == "sigma" and solved.noise.source == "none":
        scale = 1.0
        sigma_source = "the star list's sigma column (covariance not rescaled)"
    else:
        scale = 1.0
        sigma_source = (solved.noise.describe(pixels.focal_px if pixels else 1.0,
                                              "px" if pixels else "focal-plane units")
                        + " (covariance not rescaled)")
    sub = np.flatnonzero(used)
    from ...estimation.robust import subproblem

    lin_problem = subproblem(problem, sub)
    lin = lin_problem.linearize(g, f if layout.n_free_frame else None)
    jg = lin.jg / scale
    jf = lin.jf / scale
    S, U, WT = reduced_information(jg, jf, lin_problem.frame, lin_problem.n_frames)
    report = report_from_information(S, layout.free_global, 2 * n_used)
    # unwhitened, in the star list's units, for the words
    unit_scale = pixels.focal_px if pixels is not None else 1.0
    jac_units = unwhitened(lin_problem, lin.jg) * unit_scale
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

    err_rows = np.linalg.norm(res_fp, axis=1) * unit_scale
    frames_out, sig_all_f, own = _frame_records(
        rows, fr, apr, solved, layout, sensor=sensor, cs=cs, attitude=attitude, v_all=v_all,
        values=values, names=names, scale=scale, err_rows=err_rows)

    words = explain_observability(report, jac_units, rms, units, attitude_mode=attitude,
                                  constraints=cs.name,
                                  frame_sigma=sig_all_f if attitude == "estimated"
                                  else sig_all_f[:1])
    residuals = _residual_records(rows, fr, result, pred_fp, err_rows, pixels=pixels,
                                  reject_k=reject_k, unit_scale=unit_scale, units=units)
    intrinsics = derive_intrinsics(sensor, layout, values, result.covariance * scale**2,
                                   pixels)

    # -- step 9: fit quality and warnings --------------------------------------------------
    quality = judge(result, solved.noise, scale=scale)
    # Brown-Conrady with the principal point held: do the residuals say it is elsewhere?
    pp_check = (principal_point_check(lin_problem, np.asarray(lin.r), np.asarray(lin.jg),
                                      np.asarray(lin.jf), sensor.principal_point_held,
                                      stated=solved.noise.weights != "scatter")
                if quality.converged else None)
    pp_warning, pp_suspect = principal_point_words(pp_check, pixels)
    if pp_suspect is not None:
        quality = with_suspect(quality, pp_suspect)
    if solved.covariance is not None:  # per axis: the RMS of the two stated variances
        axis = np.sqrt(0.5 * (solved.covariance[:, 0, 0] + solved.covariance[:, 1, 1]))
    else:
        axis = np.broadcast_to(np.asarray(sigma, dtype=float), (rows_idx.size,))
    noise_fp = float(np.median(axis[sub])) * scale
    field = field_of(xy_all[rows_idx][used], pixels, fov_deg, detector, intrinsics)
    practical = (undetermined_warnings(report, layout, g, sensor, sig_out, field, noise_fp,
                                       unit_scale, units,
                                       covariance=result.covariance * scale**2, pixels=pixels)
                 if quality.converged else None)
    weak = [] if practical is None else practical.warnings
    if practical is not None and practical.words:  # the rank words say "determined"
        words.append(practical.words)
    if practical is not None and practical.notes:
        quality = dataclasses.replace(quality, notes=(*quality.notes, *practical.notes))
    disagree = ([] if own is None else
                attitude_warning(own, [labels_all[k] for k in used_frames],
                                 str(attitude_file.path) if attitude_file is not None and
                                 attitude_file.path is not None else "the attitude file"))
    # the unidentified blips in one line (each keeps its own in exclusions): a note in an
    # extracted list, where they are expected, a warning in any other
    blips, blips_note = unidentified_summary(rows, radius is not None)
    blip_lines = set(rows.unidentified_lines)
    if blips is not None and blips_note:
        quality = dataclasses.replace(quality, notes=(*quality.notes, blips))
    floor_warning = None if solved.noise is None else solved.noise.warning(unit_scale, units)
    warnings = (*quality.warnings, *([floor_warning] if floor_warning else []),
                *([pp_warning] if pp_warning else []), *disagree, *weak,
                *(e for e in rows.exclusions if e not in blip_lines),
                *([blips] if blips is not None and not blips_note else []), *rows.notes)
    return FocalPlaneCalibration(
        order=sensor.order, distortion=sensor.distortion, intrinsics=intrinsics,
        noise=solved.noise, constraints=cs, attitude_mode=attitude, estimator=estimator,
        names=names, values=values, sigma=sig_out, status=status, units=units, pixels=pixels,
        frames=tuple(frames_out), rms=rms, rms_arcsec=_rms_arcsec(rms_fp, intrinsics),
        n_used=n_used, n_discarded=int(rows_idx.size - n_used), residuals=tuple(residuals),
        observability=report, observability_words=tuple(words),
        exclusions=tuple(rows.exclusions), notes=tuple(rows.notes),
        sigma_source=sigma_source, scale=scale, catalog_name=cat.name, epoch=ep,
        fov_deg=fov_deg, distribution=distribution, estimate=result, layout=layout,
        starlist=starlist, attitude_file=attitude_file,
        identifications=tuple(rows.identifications), match_radius=radius,
        match_ratio=float(match_ratio), mag_limit=rows.mag_used, mag_limit_source=rows.mag_source,
        quality=quality, warnings=warnings, held=held_text)


def _rms_arcsec(rms_fp: float, intrinsics) -> float:
    """The RMS as an angle (arcsec): the focal-plane RMS over the *fitted* focal scale
    (``f / F``, :mod:`.intrinsics`), so that it is an angle whatever the a priori focal
    length ``F`` (a rough ``--fov-deg`` of an image run: 10 % off in ``F`` was 10 % off
    in the arcseconds; review 4, item 4)."""
    s = float(intrinsics.focal_scale) if intrinsics is not None else 1.0
    if not (np.isfinite(s) and s > 0):
        s = 1.0
    return rms_fp / s * ARCSEC_PER_RAD


def _frame_records(rows, fr, apr, solved, layout, *, sensor, cs, attitude, v_all, values,
                   names, scale, err_rows):
    """Step 7's per-frame records: each frame's calibrated attitude, its sigma and RMS, and
    with known attitude step 9a's check of the attitude file (:mod:`.attitude_check`).

    Returns
    -------
    (list of FrameAttitude, ndarray (K, 3) of the attitude sigmas, AttitudeCheck or None)
    """
    xy_all, sig_all, labels_all = rows.xy, rows.sigma, rows.labels
    apriori, sources, check = apr.attitude, apr.sources, apr.check_deg
    result, sigma = solved.result, solved.sigma
    rows_idx, fidx, used_frames, n_frames = fr.rows, fr.fidx, fr.frames, fr.n_frames
    used = np.asarray(result.used, dtype=bool)
    g = np.asarray(result.x, dtype=float)
    f = np.asarray(result.frame_values, dtype=float)
    theta_idx = [layout.index(n) for n in THETA_NAMES]
    frames_out = []
    full_g = g @ layout.T_global.T + (layout.offset if np.ndim(layout.offset) == 1
                                      else layout.offset[0])
    cov_theta_g = None
    if attitude == "known":
        tg = layout.T_global[theta_idx]
        cov_theta_g = tg @ result.covariance @ tg.T * scale**2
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
    # step 9a: the known attitudes against the stars (each frame's own attitude, fitted
    # through the calibrated model)
    own = None
    if attitude == "known" and result.converged:
        u_rows = rows_idx[used]
        own = check_known_attitudes(
            sensor, values, full_g[theta_idx], apriori[used_frames], v_all[u_rows],
            xy_all[u_rows], fidx[used], kk, scale=scale,
            sigma=None if sigma is None else np.broadcast_to(np.asarray(
                sigma, dtype=float), (rows_idx.size,))[used],
            covariance=None if solved.covariance is None else solved.covariance[used],
            noise_from_scatter=sig_all is None,
            held=[n for n in names if layout.param(n).fixed and n not in cs.fixed])
    for j, k in enumerate(used_frames):
        frames_out.append(FrameAttitude(
            label=labels_all[k], n_stars=int(n_rows_f[j]), n_used=int(n_used_f[j]),
            apriori=apriori[k], apriori_source=sources[k], theta=np.array(th_all[j]),
            theta_sigma=sig_all_f[j], attitude=att_all[j], quaternion=q_all[j],
            rms=float(rms_f[j]) if n_used_f[j] else float("nan"),
            check_deg=None if not np.isfinite(check[k]) else float(check[k]),
            disagreement_deg=None if own is None or not np.isfinite(own.distance[j])
            else float(own.angle_deg[j]),
            disagreement_sigma=None if own is None or not np.isfinite(own.distance[j])
            else float(own.distance[j])))
    return frames_out, sig_all_f, own


def _residual_records(rows, fr, result, pred_fp, err_rows, *, pixels, reject_k, unit_scale,
                      units) -> list[FocalPlaneResidual]:
    """The per-row records of the fit, in star-list order, with the reason a row was not
    used."""
    starlist, labels_all, frame_all, cat_id = rows.starlist, rows.labels, rows.frame, rows.cat_id
    rows_idx = fr.rows
    used = np.asarray(result.used, dtype=bool)
    rejected_reason = {}
    for rej in result.rejected:
        rejected_reason[int(rej.row)] = (
            f"rejected as an outlier: its error was {rej.error * unit_scale:.4g} {units} > "
            f"{reject_k:g} x RMS = {rej.threshold * unit_scale:.4g} {units}")
    to_units = (lambda a: a) if pixels is None else pixels.to_pixels
    pred_u = to_units(pred_fp)
    residuals = []
    for r, i in enumerate(rows_idx):
        reason = "" if used[r] else rejected_reason.get(r, "not used")
        residuals.append(FocalPlaneResidual(
            row=int(i), line=line_of(starlist, i), frame=labels_all[frame_all[i]],
            star=str(starlist.star[i]), catalog_id=cat_id[i], x=float(starlist.x[i]),
            y=float(starlist.y[i]), x_model=float(pred_u[r, 0]), y_model=float(pred_u[r, 1]),
            error=float(err_rows[r]), discarded=not bool(used[r]), reason=reason,
            note=str(starlist.note[i])))
    order_back = np.argsort([r.row for r in residuals], kind="stable")
    residuals = [residuals[i] for i in order_back]
    return residuals
