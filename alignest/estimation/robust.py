"""Outlier rejection around any estimator, and the robust-loss and data checks.

:func:`reject_outliers` implements the documented rule (after Eichstaedt 2016,
whose star lists discard the blips that do not fit, and whose RMS is
``sqrt(sum d_i^2 / n)`` over the kept stars, ``d_i`` the distance between
measured and predicted point):

    while the largest residual norm |z_i - h_i| of the rows in use exceeds
    k * RMS, RMS = sqrt(sum_used |z - h|^2 / n_used) (measurement units),
    reject that single row and re-solve.

One row at a time, because one gross outlier inflates the RMS and the residuals
of its neighbours; the estimate is re-solved (warm-started) after each
rejection. Every rejection is reported as a
:class:`~alignest.estimation.result.Rejection` (row, label, error, threshold,
reason) in ``result.rejected``, in order. Rows are removed by building a
sub-problem over the kept rows (:func:`subproblem`); a model with per-row
configuration provides ``select_rows(rows)``.

Robust losses (``loss="huber"`` or ``"cauchy"`` with ``loss_scale``) are an
option of :func:`~alignest.estimation.batch.solve_batch` and
:func:`~alignest.estimation.schur.solve_schur` (iteratively reweighted least
squares); :func:`~alignest.estimation.checks.check_observability` and
:func:`~alignest.estimation.checks.check_data` are re-exported here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import InputError, InsufficientDataError, UnobservableError
from .checks import check_data, check_observability
from .problem import MeasurementProblem
from .result import EstimationResult, Rejection, build_result

__all__ = ["reject_outliers", "subproblem", "check_observability", "check_data"]


def subproblem(problem: MeasurementProblem, rows) -> MeasurementProblem:
    """The problem restricted to ``rows`` (same layout, frames and frame priors).

    Parameters
    ----------
    problem : MeasurementProblem
    rows : array_like of int
        Rows to keep (indices into ``problem``), kept in the given order.

    Notes
    -----
    Row labels carry over; a problem without labels gets its original row indices
    as labels, so that messages from the sub-problem name the original rows.
    """
    rows = np.asarray(rows)
    if rows.ndim != 1 or (rows.size and not np.issubdtype(rows.dtype, np.integer)):
        raise InputError(f"rows must be a 1-D integer array, got {rows!r}")
    if rows.size and (rows.min() < 0 or rows.max() >= problem.n_rows):
        raise InputError(f"rows must be in 0 .. {problem.n_rows - 1}")
    kw = {}
    if problem.covariance is not None:
        kw["covariance"] = np.asarray(problem.covariance)[rows]
    elif problem.sigma is not None:
        sig = np.asarray(problem.sigma, dtype=float)
        kw["sigma"] = sig if sig.ndim == 0 else sig[rows]
    labels = problem.row_labels
    labels = (tuple(labels[i] for i in rows) if labels is not None
              else tuple(str(int(i)) for i in rows))
    return MeasurementProblem(
        problem._model_for(rows), problem.layout, problem.inputs[rows],
        problem.measurements[rows], frame=problem.frame[rows], n_frames=problem.n_frames,
        frame_prior_mean=problem.frame_prior_mean, frame_prior_cov=problem.frame_prior_cov,
        row_labels=labels, **kw)


def _label(problem: MeasurementProblem, i: int) -> str:
    return problem.row_labels[i] if problem.row_labels is not None else str(i)


def reject_outliers(
    solver: Callable[..., EstimationResult],
    problem: MeasurementProblem,
    k: float = 3.0,
    *,
    max_rejections: int | None = None,
    warm_start: bool = True,
    **solver_kwargs,
) -> EstimationResult:
    """Solve, then reject the single worst row while it exceeds ``k`` x RMS, and re-solve.

    Parameters
    ----------
    solver : callable
        ``solver(problem, **solver_kwargs) -> EstimationResult``, e.g.
        :func:`~alignest.estimation.batch.solve_batch` or
        :func:`~alignest.estimation.schur.solve_schur`. With ``warm_start`` it is
        also given ``initial_global`` and ``initial_frame`` (the previous estimate).
    problem : MeasurementProblem
    k : float
        Threshold factor on the RMS residual norm (dimensionless, > 0).
    max_rejections : int, optional
        Stop after this many rejections (default: no limit).
    warm_start : bool
        Start each re-solve from the previous estimate.
    **solver_kwargs
        Passed to every solve.

    Returns
    -------
    EstimationResult
        For the whole ``problem``: ``used`` marks the kept rows, ``residuals``
        include the rejected rows (at the final estimate), ``rejected`` lists the
        :class:`~alignest.estimation.result.Rejection` records in order,
        ``iterations`` is the total over all solves, and ``extra["rms"]`` the final
        RMS over the kept rows (measurement units). Rejection also stops, with
        the reason in the message, when removing the next row would leave too few
        measurements or an unobservable parameter.
    """
    if not (np.isfinite(k) and k > 0):
        raise InputError(f"k must be finite and > 0, got {k!r}")
    if max_rejections is not None and (isinstance(max_rejections, bool) or
                                       not isinstance(max_rejections, int | np.integer)
                                       or max_rejections < 0):
        raise InputError(f"max_rejections must be an integer >= 0, got {max_rejections!r}")
    n = problem.n_rows
    kept = np.arange(n)
    res = solver(problem, **solver_kwargs)
    total_iterations = res.iterations
    rejections: list[Rejection] = []
    stop_note = ""
    while True:
        err = np.linalg.norm(res.residuals, axis=1)  # sub-problem rows, measurement units
        rms = float(np.sqrt(np.sum(err**2) / len(err)))
        worst = int(np.argmax(err))
        thr = k * rms
        if not err[worst] > thr:
            break
        if max_rejections is not None and len(rejections) >= max_rejections:
            stop_note = (f"; stopped at max_rejections = {max_rejections} with row "
                         f"{_label(problem, int(kept[worst]))} still above {k:g} x RMS")
            break
        row = int(kept[worst])
        trial = np.delete(kept, worst)
        kw = dict(solver_kwargs)
        if warm_start:
            kw.update(initial_global=res.x, initial_frame=res.frame_values)
        try:
            new = solver(subproblem(problem, trial), **kw)
        except (InsufficientDataError, UnobservableError) as exc:
            stop_note = (f"; stopped before rejecting row {_label(problem, row)} (residual "
                         f"{err[worst]:.4g} > {thr:.4g}): without it {exc}")
            break
        rejections.append(Rejection(
            row=row, label=_label(problem, row), error=float(err[worst]), threshold=thr,
            reason=(f"residual norm {err[worst]:.4g} > {k:g} x RMS = {thr:.4g} "
                    f"(RMS {rms:.4g} over {len(err)} rows)")))
        kept, res = trial, new
        total_iterations += new.iterations
    used = np.zeros(n, dtype=bool)
    used[kept] = True
    lay = problem.layout
    n_prior = len(lay.priors()[0])
    extra = dict(res.extra)
    extra["rms"] = float(np.sqrt(np.sum(res.residuals**2) / max(len(res.residuals), 1)))
    extra["outlier_k"] = float(k)
    msg = res.message + (f"; {len(rejections)} row(s) rejected as outliers "
                         f"(|z - h| > {k:g} x RMS, one at a time)" if rejections else
                         f"; no row exceeds {k:g} x RMS") + stop_note
    out = build_result(
        problem, method=res.method, g=res.x, cov_g=res.covariance,
        f=res.frame_values if lay.n_free_frame else None,
        cov_f=res.frame_covariance if lay.n_free_frame else None, used=used,
        iterations=total_iterations, converged=res.converged, status=res.status,
        message=msg, rejected=tuple(rejections), n_prior=n_prior, extra=extra)
    return out
