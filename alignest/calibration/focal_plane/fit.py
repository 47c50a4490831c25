"""Steps 4-6 of a focal-plane calibration: the a priori points, the measurement problem and
the fit (Schur batch or iterated Kalman filter, with the outlier rule), and the pieces
the results need (Schur-reduced information, ``--fix``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ...errors import InputError, InsufficientDataError, UnobservableError
from ...estimation.observability import ObservabilityReport, observability_report
from ...estimation.problem import MeasurementProblem
from ...estimation.result import EstimationResult
from ...geometry.focal_plane import unit_to_focal
from ...params import Layout
from .models import SensorModel
from .noise import (
    FLOOR_RTOL,
    MAX_FLOOR_ITERATIONS,
    NoiseModel,
    chi2_with_floor,
    floor_for_dof,
    with_floor,
)
from .rows import Rows, drop_sparse_frames
from .where import row_where

__all__ = ["FitRows", "Fit", "apriori_points", "fit", "reduced_information",
           "report_from_information", "apply_fix", "unwhitened", "apply_held",
           "check_earlier_pixels", "earlier_free_principal_point"]


@dataclass(frozen=True)
class FitRows:
    """The rows of the fit, frame by frame (step 4).

    Attributes
    ----------
    rows : ndarray of int, shape (n,)
        Star-list rows, grouped by frame (frames in star-list order).
    fidx : ndarray of int, shape (n,)
        Position of each row's frame in ``frames``.
    frames : ndarray of int
        The frames in the fit (indices into ``Rows.labels``).
    x0 : ndarray, shape (n, 2)
        A priori points ``focal(A*_k V)``, focal-plane units.
    """

    rows: np.ndarray
    fidx: np.ndarray
    frames: np.ndarray
    x0: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.frames.size)


@dataclass(frozen=True)
class Fit:
    """The estimate of step 6.

    Attributes
    ----------
    problem : MeasurementProblem
        The problem of the final fit (rows of ``FitRows.rows``, weights ``sigma``).
    result : EstimationResult
    sigma : float or ndarray or None
        The 1-sigma the rows were weighted with (focal-plane units): the sigma
        column, or the scatter of a first unit-weight fit; None when the rows were
        weighted by ``covariance``.
    estimator : str
        ``"schur"`` or ``"kalman"``.
    n_free : int
        Free parameters, every frame's counted.
    per_frame : bool
        Rows evaluated frame by frame (estimated attitude, or the Kalman filter).
    covariance : ndarray or None
        The rows' covariance ``C_i + floor^2 I`` (n, 2, 2) when the rows were weighted
        by it (covariance columns, or a floor), focal-plane units squared.
    noise : NoiseModel
        How the rows were weighted (and the floor).
    """

    problem: MeasurementProblem
    result: EstimationResult
    sigma: float | np.ndarray
    estimator: str
    n_free: int
    per_frame: bool
    covariance: np.ndarray | None = None
    noise: NoiseModel | None = None


def apriori_points(rows: Rows, apriori: np.ndarray, v_all: np.ndarray, *, estimated: bool,
                   drop_sparse: bool) -> FitRows:
    """Step 4: ``x = focal(A*_k V)``; stars behind the sensor excluded (reported), then the
    frames too sparse for an estimated attitude (step 5)."""
    sel, frame_all = rows.sel, rows.frame
    u0 = np.einsum("rij,rj->ri", apriori[frame_all[sel]], v_all[sel])
    x0, _, valid = unit_to_focal(u0, on_invalid="mask", jacobian=False)
    for k in np.flatnonzero(~valid):
        i = int(sel[k])
        rows.exclusions.append(f"{row_where(rows.starlist, i)}: the star is behind the sensor "
                               "(W3 <= 0) with the a priori attitude: excluded (wrong "
                               "identification?)")
    x0_all = np.full((len(rows.starlist), 2), np.nan)
    x0_all[sel] = x0
    sel = sel[valid]
    if estimated:
        sel = drop_sparse_frames(rows, sel, "usable", drop=drop_sparse)
    rows.sel = sel
    used_frames = np.unique(frame_all[sel])
    fmap = np.full(rows.n_frames, -1)
    fmap[used_frames] = np.arange(used_frames.size)
    order_rows = sel[np.argsort(fmap[frame_all[sel]], kind="stable")]
    return FitRows(rows=order_rows, fidx=fmap[frame_all[order_rows]], frames=used_frames,
                   x0=x0_all[order_rows])


def fit(rows: Rows, fr: FitRows, layout: Layout, sensor: SensorModel, *, estimated: bool,
        kalman: bool, reject_k: float | None, floor_mode: str = "none",
        floor_value: float = 0.0, floor_given_by: str = "") -> Fit:
    """Step 6: Levenberg-Marquardt (Schur) or the Kalman filter, with the outlier rule.

    Without a sigma column the rows are first fitted with unit weights and then
    weighted by that fit's scatter (the convergence tests are in sigmas). With the
    covariance columns every row is weighted by its own 2x2 covariance plus the
    error floor (:mod:`.noise`): a given floor, none, or (``floor_mode="auto"``) the
    floor estimated so that chi2 = dof, alternated with the fit.

    Parameters
    ----------
    floor_mode : {"none", "given", "auto"}
    floor_value : float
        The given floor, focal-plane units.
    floor_given_by : str
        Where a given floor came from (for the report).

    Raises
    ------
    InsufficientDataError
        Fewer measurements than free parameters.
    """
    starlist, idx = rows.starlist, fr.rows
    row_labels = tuple(f"{starlist.star[i]} ({starlist.where(int(i))}, frame "
                       f"{starlist.frame[i]!r})" for i in idx)
    per_frame = estimated or kalman
    # one frame of every row when every parameter is global: the chain's fused path
    model = sensor.framed(fr.fidx) if per_frame else sensor.chain()

    def make_problem(sigma=None, covariance=None):
        return MeasurementProblem(
            model, layout, fr.x0, rows.xy[idx],
            frame=fr.fidx if per_frame else np.zeros(idx.size, dtype=int),
            n_frames=fr.n_frames if per_frame else 1, sigma=sigma, covariance=covariance,
            row_labels=row_labels)

    n_free = layout.n_free_global + (fr.n_frames if per_frame else 1) * layout.n_free_frame
    if 2 * idx.size < n_free:
        raise InsufficientDataError(
            f"{starlist.path or 'the star list'}: {idx.size} usable star(s) give "
            f"{2 * idx.size} measurements for {n_free} free parameters: lower --order or "
            "add frames")
    weights = ("covariance" if rows.cov is not None else
               "sigma" if rows.sigma is not None else "scatter")
    base_cov = None
    if weights == "covariance":
        base_cov = rows.cov[idx]
    elif weights == "sigma" and floor_mode != "none":
        base_cov = (rows.sigma[idx] ** 2)[:, None, None] * np.eye(2)

    def make_solver(problem):
        if kalman:
            return "kalman", kalman_solver(diffuse_sigmas(problem))
        return "schur", schur_solver()

    def solve(solver, problem, warm):
        if reject_k is None:
            return solver(problem, **warm)
        from ...estimation.robust import reject_outliers

        min_rows = int(np.ceil(n_free / 2))
        return reject_outliers(solver, problem, k=reject_k,
                               max_rejections=max(idx.size - min_rows, 0), **warm)

    warm = {}
    covariance = None
    if weights == "scatter":
        # no stated noise: the convergence tests are in sigmas, so first find the scatter
        # (a plain fit with unit weights), then weight every row by it
        first = schur_solver()(make_problem(1.0))
        n_dof = 2 * idx.size - n_free
        s0 = float(np.sqrt(np.sum(first.residuals**2) / n_dof)) if n_dof > 0 else 0.0
        sigma = s0 if np.isfinite(s0) and s0 > 0 else 1.0
        warm = dict(initial_global=first.x, initial_frame=first.frame_values)
        problem = make_problem(sigma)
        estimator, solver = make_solver(problem)
        result = solve(solver, problem, warm)
        noise = NoiseModel("scatter")
    elif base_cov is None:
        # the sigma column alone, no floor: exactly as before the noise model existed
        sigma = rows.sigma[idx]
        problem = make_problem(sigma)
        estimator, solver = make_solver(problem)
        result = solve(solver, problem, warm)
        noise = NoiseModel("sigma")
    else:
        sigma = None
        floor = float(floor_value) if floor_mode == "given" else 0.0
        estimator = solver = None
        iterations, converged, pending = 0, True, None
        while True:
            covariance = with_floor(base_cov, floor)
            problem = make_problem(covariance=covariance)
            if solver is None:
                estimator, solver = make_solver(problem)
            result = solve(solver, problem, warm)
            iterations += 1
            if floor_mode != "auto":
                break
            used = np.asarray(result.used, dtype=bool)
            dof = 2 * int(used.sum()) - n_free
            res = np.asarray(result.residuals, dtype=float)
            new = floor_for_dof(res[used], base_cov[used], dof) if dof > 0 else floor
            if abs(new - floor) <= FLOOR_RTOL * max(new, floor):
                break
            if iterations >= MAX_FLOOR_ITERATIONS:
                converged, pending = False, new
                break
            floor = new
            warm = dict(initial_global=result.x, initial_frame=result.frame_values)
        used = np.asarray(result.used, dtype=bool)
        dof = 2 * int(used.sum()) - n_free
        res = np.asarray(result.residuals, dtype=float)
        stated = (chi2_with_floor(res[used], base_cov[used], 0.0) / dof if dof > 0 else None)
        source = "estimated" if floor_mode == "auto" else ("given" if floor > 0 else "none")
        noise = NoiseModel(weights, floor=floor, source=source, iterations=iterations,
                           converged=converged, reduced_chi2_stated=stated,
                           given_by=floor_given_by if source == "given" else "",
                           next_floor=pending)
    return Fit(problem=problem, result=result, sigma=sigma, estimator=estimator,
               n_free=n_free, per_frame=per_frame, covariance=covariance, noise=noise)


def unwhitened(problem: MeasurementProblem, j: np.ndarray) -> np.ndarray:
    """``L j`` for the whitened rows ``j`` (n, n_out, ...) of ``problem``: back in
    measurement units (``L L^T`` the measurement covariance)."""
    w = np.asarray(problem._whiten)
    if problem.covariance is not None:
        chol = np.linalg.cholesky(np.asarray(problem.covariance, dtype=float))
        return np.einsum("rij,rj...->ri...", chol, j)
    if problem._whiten_scalar is not None:
        return j / problem._whiten_scalar
    return j / w.reshape(w.shape + (1,) * (j.ndim - 2))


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


def report_from_information(S: np.ndarray, names: tuple[str, ...], n_measurements: int
                             ) -> ObservabilityReport:
    lam, vec = np.linalg.eigh(0.5 * (S + S.T))
    root = np.sqrt(np.clip(lam, 0.0, None))[:, None] * vec.T  # root^T root = S
    rep = observability_report(root, names)
    return dataclasses.replace(rep, n_measurements=int(n_measurements))


def apply_fix(layout: Layout, fix: Mapping[str, float] | None) -> Layout:
    for name, value in (fix or {}).items():
        if name not in layout.names:
            raise InputError(f"unknown parameter {name!r}: the focal-plane model here has "
                             f"{', '.join(layout.names)}")
        p = layout.param(name)
        if not p.is_free:
            how = "fixed" if p.fixed else "tied to " + ", ".join(p.tie.terms)
            raise InputError(f"--fix {name}: the constraint set already keeps {name} {how}")
        v = float(value)
        if not np.isfinite(v):
            raise InputError(f"--fix {name}={value}: the value must be finite")
        layout = layout.fix(name, v)
    return layout


def kalman_solver(diffuse: Mapping[str, float]):
    """A ``solver(problem, **warm_start)`` running the iterated Kalman filter to convergence.

    The filter needs an initial covariance: every free parameter gets the diffuse
    1-sigma of ``diffuse``, centred on its start. To remove the (small) pull of that
    prior, the filter is run a second time centred on its first result.
    """
    from ...estimation.kalman import solve_kalman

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


def schur_solver():
    """Levenberg-Marquardt, frames eliminated (Schur). The observability check runs on the
    first solve only: the outlier rule's warm-started re-solves drop one row each."""
    from ...estimation.schur import solve_schur

    def solve(problem: MeasurementProblem, **kwargs) -> EstimationResult:
        check = "initial_global" not in kwargs
        return solve_schur(problem, method="levenberg-marquardt", check=check, **kwargs)

    return solve


def diffuse_sigmas(problem: MeasurementProblem) -> dict[str, float]:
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


def apply_held(layout: Layout, earlier, fix: Mapping[str, float] | None, sensor: SensorModel
               ) -> tuple[Layout, str]:
    """Hold the global parameters of an earlier calibration (``--calibration FILE``).

    Every parameter of ``earlier`` that is free in ``layout`` is fixed at its value
    (a ``--fix`` of the same name wins); ``theta1..3`` of a known-attitude
    calibration are not globals of an estimated-attitude layout and are skipped;
    a parameter that the constraint set fixes or ties must come out at the file's
    value.

    Returns
    -------
    (Layout, str)
        The layout and a sentence for the report.

    Raises
    ------
    InputError
        Another distortion model, a coefficient beyond the order, or a fixed or tied value that the
        constraint set cannot reproduce (naming the file and the parameter).
    """
    from ...instruments.shuster_lopes import THETA_NAMES

    src = str(earlier.path)
    fix = dict(fix or {})
    theirs = str(earlier.data.get("distortion", "polynomial"))
    if theirs != sensor.distortion:
        raise InputError(f"{src}: a calibration with --distortion {theirs}, this one has "
                         f"--distortion {sensor.distortion}: give --distortion {theirs} (or "
                         "leave it out)")
    beyond = [n for n in earlier.values if n not in layout.names]
    if beyond:
        listed = f"{', '.join(beyond[:6])}{' ...' if len(beyond) > 6 else ''}"
        if not sensor.is_polynomial:
            raise InputError(f"{src}: a Brown-Conrady calibration with {listed}, which the "
                             f"Brown-Conrady camera ({', '.join(layout.names)}) does not "
                             "have: is it the calibration.json of an alignest Brown-Conrady "
                             "calibration?")
        theirs_order = earlier.data.get("order")
        if not isinstance(theirs_order, int):
            raise InputError(f"{src}: a calibration with {listed}, which the polynomial of "
                             f"order {sensor.order} does not have (the file gives no "
                             "polynomial order): is it the calibration.json of an alignest "
                             "polynomial calibration?")
        raise InputError(f"{src}: a calibration of order {theirs_order} with {listed}, which "
                         f"the model of order {sensor.order} does not have: give --order "
                         f"{theirs_order} (or leave --order out)")
    held, skipped = [], []
    for name, value in earlier.values.items():
        p = layout.param(name)
        if p.scope != "global":
            skipped.append(name)
        elif name not in fix and p.is_free:
            layout = layout.fix(name, value)
            held.append(name)
    full = layout.full(layout.initial_global())
    for name, value in earlier.values.items():
        p = layout.param(name)
        if p.scope != "global" or p.is_free or name in fix or name in held:
            continue
        got = float(np.ravel(full)[layout.index(name)])
        if not np.isclose(got, value, rtol=1e-9, atol=1e-15):
            how = "fixes" if p.fixed else "ties"
            raise InputError(f"{src}: {name} = {value!r} in the calibration, but the constraint "
                             f"set {how} it at {got!r} here: give the constraint set the "
                             "calibration was made with (--constraints, or leave it out)")
    free_left = [n for n in layout.free_global if n not in fix]
    text = f"held at the values of {src}: {len(held)} parameter(s)"
    if skipped:
        text += (f"; {', '.join(skipped)} not held (frame parameters here: "
                 + ("each frame's attitude is estimated)" if set(skipped) <= set(THETA_NAMES)
                    else "estimated per frame)"))
    if free_left:
        text += f"; still free: {', '.join(free_left)}"
    return layout, text


def check_earlier_pixels(earlier, pixels) -> None:
    """``--calibration FILE`` with another ``--focal-px`` or ``--centre`` is refused.

    The file's coefficients are in its focal-plane units ``x_fp = (u - C) / F``
    (its ``focal_px`` and ``centre``): held, they describe the camera only in
    those units, and other values would silently give a different camera (a
    ``dfocal`` relative to another focal length, a distortion about another
    centre). Pixel geometry on one side only is refused for the same reason.

    Raises
    ------
    InputError
        Naming the file's values and the given ones.
    """
    src = str(earlier.path)
    d = earlier.data
    f_file, c_file = d.get("focal_px"), d.get("centre")
    theirs = None
    if f_file is not None and c_file is not None:
        try:
            theirs = (float(f_file), (float(c_file[0]), float(c_file[1])))
        except (TypeError, ValueError, IndexError):
            raise InputError(f"{src}: focal_px and centre must be numbers (a focal length "
                             f"and two pixel coordinates), got {f_file!r}, {c_file!r}") from None
    if theirs is None and pixels is None:
        return
    if theirs is None:
        raise InputError(f"{src}: a calibration in focal-plane units (made without --focal-px "
                         f"and --centre), but these rows are pixels (--focal-px "
                         f"{pixels.focal_px:g} --centre {pixels.centre[0]:g},"
                         f"{pixels.centre[1]:g}): the held coefficients are in the file's "
                         "units; give the star list in the same units as the calibration's")
    f0, (cx0, cy0) = theirs
    if pixels is None:
        raise InputError(f"{src}: a calibration in pixels (--focal-px {f0!r} --centre "
                         f"{cx0!r},{cy0!r}), but these rows are in focal-plane units: give "
                         f"--focal-px {f0!r} --centre {cx0!r},{cy0!r} (or leave them out on "
                         "the command line: they default to the file's)")
    same = (np.isclose(pixels.focal_px, f0, rtol=1e-12, atol=0.0)
            and np.allclose(pixels.centre, (cx0, cy0), rtol=1e-12, atol=1e-9))
    if not same:
        raise InputError(
            f"{src}: made with --focal-px {f0!r} --centre {cx0!r},{cy0!r}; given --focal-px "
            f"{pixels.focal_px!r} --centre {pixels.centre[0]!r},{pixels.centre[1]!r}. The held "
            "coefficients are relative to the file's focal length and centre (x_fp = (u - C) "
            "/ F), so other values would give another camera: leave --focal-px and --centre "
            "out (they default to the file's) or give the file's values")


def earlier_free_principal_point(earlier, distortion: str) -> tuple[str, ...]:
    """The principal-point parameters a Brown-Conrady ``calibration.json`` estimated
    (``--free ppx,ppy``): freed here too, so that :func:`apply_held` holds them at the
    file's values (a held set would otherwise fix them at 0)."""
    d = earlier.data
    theirs = str(d.get("distortion", "polynomial"))
    if theirs != "brown-conrady" or distortion != "brown-conrady":
        return ()
    params = d.get("parameters", {})
    out = []
    for n in ("ppx", "ppy"):
        entry = params.get(n)
        if isinstance(entry, dict) and entry.get("fixed") is False:
            out.append(n)
    return tuple(out)
