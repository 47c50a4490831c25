"""Outlier rejection around any estimator, and the robust-loss and data checks.

:func:`reject_outliers` implements the documented rule (after Eichstaedt 2016,
whose star lists discard the blips that do not fit, and whose RMS is
``sqrt(sum d_i^2 / n)`` over the kept stars, ``d_i`` the distance between
measured and predicted point)::

    while the largest residual norm |z_i - h_i| of the rows in use exceeds
    k * RMS, RMS = sqrt(sum_used |z - h|^2 / n_used) (measurement units),
    reject that single row and re-solve.

One row at a time, because one gross outlier inflates the RMS and the residuals
of its neighbours. Every rejection is reported as a
:class:`~alignest.estimation.result.Rejection` (row, label, error, threshold,
reason) in ``result.rejected``, in order. Rows are removed by building a
sub-problem over the kept rows (:func:`subproblem`); a model with per-row
configuration provides ``select_rows(rows)``.

**Cost: about one re-solve** (``strategy="downdate"``, the default). Re-solving
after every rejection costs one solve per rejected row (at 1500 frames of 35 stars,
seven rejections doubled the calibration time). Instead, from each solution the
rule is *predicted* on the linearised problem by downdating its normal equations
(:func:`~alignest.estimation.downdate.predict_rejections`: the leave-one-out update
of least squares, ``O(n_g^3)`` per removal plus the residuals it follows, no
nonlinear solve; for large lists with one sigma the solver's own normal equations
and only the rows near the threshold); the predicted rows are removed together and
the problem is re-solved once. The prediction is then verified against that
re-solve: ``eta``, the largest difference between predicted and re-solved residuals
of the rows the prediction followed, ``eta_rest`` that of the rows it did not follow,
and ``eta_rms`` that of the RMS bound how wrong it was, and a predicted decision
stands only if it clears them by ``SAFETY``: ``e - k RMS > SAFETY (eta + k eta_rms)``
(the row is over the threshold), and its lead over the runner-up exceeds
``SAFETY 2 eta`` among the followed rows and ``SAFETY (eta + eta_rest)`` over the
others (it is the worst). At the first decision that does not, the batch is cut
there and the problem re-solved at that point, where the rule decides on the
solution itself. The first rejection of every batch, and every "stop", are decided
on a nonlinear solution, exactly as before; a prediction also stops, leaving the
decision to a solve, where the real solve could refuse the removal (too few
measurements, a frame short of stars, a singular block).

The kept set is therefore the one-at-a-time rule's, except where a row's
residual is within about ``SAFETY`` times those errors of the threshold (they are of
the order of the solver's convergence tolerance) -- a case in which the one-at-a-time
result itself depends on where its warm-started solves stopped. The ``error``
and ``threshold`` of a row rejected inside a batch (not its first) are the
predicted values; they agree with a re-solve to within ``eta``. With a robust
loss in ``solver_kwargs`` (the fit is reweighted, not least squares) or
``strategy="one-at-a-time"`` every rejection is followed by its own solve, the
reference implementation of the rule.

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
from .downdate import PredictedRejection, predict_rejections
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
    labels = (tuple(map(labels.__getitem__, rows.tolist())) if labels is not None
              else tuple(map(str, rows.tolist())))
    return MeasurementProblem(
        problem._model_for(rows), problem.layout, problem.inputs[rows],
        problem.measurements[rows], frame=problem.frame[rows], n_frames=problem.n_frames,
        frame_prior_mean=problem.frame_prior_mean, frame_prior_cov=problem.frame_prior_cov,
        row_labels=labels, **kw)


def _label(problem: MeasurementProblem, i: int) -> str:
    return problem.row_labels[i] if problem.row_labels is not None else str(i)


def _first_unverified(steps: list, pred, solved: np.ndarray) -> int | None:
    """Index of the first predicted decision that the re-solve does not confirm beyond
    ``SAFETY`` times the prediction's measured errors (None: all confirmed).

    ``eta`` is the largest difference between predicted and re-solved residuals (row
    norms) of the rows the prediction followed, ``eta_rest`` that of the others (their
    value at the start against the re-solve's), ``eta_rms`` that of the RMS. A row's
    error is then uncertain by ``eta`` and the threshold ``k RMS`` by ``k eta_rms``; the
    runner-up by ``eta`` among the followed rows and ``eta_rest`` among the others."""
    if not len(solved):
        return None
    diff = np.linalg.norm(pred.residuals - solved, axis=1)
    eta = float(np.max(diff[pred.followed], initial=0.0))
    eta_rest = float(np.max(diff[~pred.followed], initial=0.0))
    rms = float(np.sqrt(np.sum(solved * solved) / len(solved)))
    eta_rms = abs(pred.rms - rms) if np.isfinite(pred.rms) else np.inf
    for t, st in enumerate(steps[1:], start=1):
        k = st.threshold / st.rms if st.rms > 0 else 0.0
        if not (st.above > SAFETY * (eta + k * eta_rms) and st.ahead > SAFETY * 2.0 * eta
                and st.ahead_rest > SAFETY * (eta + eta_rest)):
            return t
    return None


#: a predicted rejection is kept when its margin exceeds this many times the measured
#: prediction error (see the module docstring)
SAFETY = 10.0

STRATEGIES = ("downdate", "one-at-a-time")


def reject_outliers(
    solver: Callable[..., EstimationResult],
    problem: MeasurementProblem,
    k: float = 3.0,
    *,
    max_rejections: int | None = None,
    warm_start: bool = True,
    strategy: str = "downdate",
    **solver_kwargs,
) -> EstimationResult:
    """Solve, then reject the single worst row while it exceeds ``k`` x RMS, and re-solve.

    Parameters
    ----------
    solver : callable
        ``solver(problem, **solver_kwargs) -> EstimationResult``, e.g.
        :func:`~alignest.estimation.batch.solve_batch` or
        :func:`~alignest.estimation.schur.solve_schur`. With ``warm_start`` it is
        also given ``initial_global`` and ``initial_frame`` (the previous estimate,
        or the predicted one after a batch of rejections).
    problem : MeasurementProblem
    k : float
        Threshold factor on the RMS residual norm (dimensionless, > 0).
    max_rejections : int, optional
        Stop after this many rejections (default: no limit).
    warm_start : bool
        Start each re-solve from the previous estimate.
    strategy : {"downdate", "one-at-a-time"}
        ``"downdate"`` (default): rejections predicted by downdating the normal
        equations, verified by one re-solve per batch (module docstring);
        ``"one-at-a-time"``: one solve after every rejection.
    **solver_kwargs
        Passed to every solve.

    Returns
    -------
    EstimationResult
        For the whole ``problem``: ``used`` marks the kept rows, ``residuals``
        include the rejected rows (at the final estimate), ``rejected`` lists the
        :class:`~alignest.estimation.result.Rejection` records in order,
        ``iterations`` is the total over all solves, ``extra["rms"]`` the final
        RMS over the kept rows (measurement units), ``extra["rejection_solves"]``
        the number of solves after the first, ``extra["solves"]`` the number of
        solves in all, ``extra["last_message"]`` the last solve's own message and
        ``extra["rejection_summary"]`` the rejections in words (for
        :func:`~alignest.estimation.fit_quality.termination`). Rejection also stops,
        with the reason in the message, when removing the next row would leave too
        few measurements or an unobservable parameter.
    """
    if not (np.isfinite(k) and k > 0):
        raise InputError(f"k must be finite and > 0, got {k!r}")
    if max_rejections is not None and (isinstance(max_rejections, bool) or
                                       not isinstance(max_rejections, int | np.integer)
                                       or max_rejections < 0):
        raise InputError(f"max_rejections must be an integer >= 0, got {max_rejections!r}")
    if strategy not in STRATEGIES:
        raise InputError(f"strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    batched = strategy == "downdate" and solver_kwargs.get("loss", "linear") == "linear"
    n = problem.n_rows
    kept = np.arange(n)
    current = problem
    res = solver(problem, **solver_kwargs)
    total_iterations = res.iterations
    solves = 0
    rejections: list[Rejection] = []
    stop_note = ""
    nf = problem.layout.n_free_frame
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
        steps = [PredictedRejection(worst, float(err[worst]), thr, rms, len(err), np.inf,
                                    np.inf, np.inf)]
        states = [(res.x, res.frame_values)]
        pred = None
        allowance = n if max_rejections is None else max_rejections - len(rejections)
        if batched and allowance > 1:
            pred = predict_rejections(current, res.x, res.frame_values, worst, k, allowance,
                                      residuals=res.residuals,
                                      normal_equations=res.extra.get("normal_equations"))
            if len(pred.steps) > 1:
                steps = steps + pred.steps[1:]
                states = pred.states
            else:
                pred = None
        while True:  # the batch: cut at an unverified decision, at worst to one row
            trial = np.delete(kept, [st.index for st in steps])
            kw = dict(solver_kwargs)
            if warm_start:
                g0, f0 = states[len(steps) - 1] if len(steps) > 1 else (res.x, res.frame_values)
                kw.update(initial_global=g0, initial_frame=f0 if nf else res.frame_values)
            sub = subproblem(problem, trial)
            try:
                new = solver(sub, **kw)
            except (InsufficientDataError, UnobservableError) as exc:
                if len(steps) > 1:  # the batch is refused: decide its rows one by one
                    steps, pred = steps[:1], None
                    continue
                stop_note = (f"; stopped before rejecting row {_label(problem, int(kept[worst]))}"
                             f" (residual {err[worst]:.4g} > {thr:.4g}): without it {exc}")
                new = None
                break
            solves += 1
            total_iterations += new.iterations
            if pred is not None:  # verify the predicted decisions once, on the whole batch
                cut = _first_unverified(steps, pred, new.residuals)
                pred = None
                if cut is not None:
                    steps = steps[:cut]
                    continue
            break
        if new is None:
            break
        for st in steps:
            row = int(kept[st.index])
            rejections.append(Rejection(
                row=row, label=_label(problem, row), error=float(st.error),
                threshold=float(st.threshold),
                reason=(f"residual norm {st.error:.4g} > {k:g} x RMS = {st.threshold:.4g} "
                        f"(RMS {st.rms:.4g} over {st.n_rows} rows)")))
        kept, res, current = trial, new, sub
    used = np.zeros(n, dtype=bool)
    used[kept] = True
    lay = problem.layout
    n_prior = len(lay.priors()[0])
    extra = dict(res.extra)
    extra["rms"] = float(np.sqrt(np.sum(res.residuals**2) / max(len(res.residuals), 1)))
    extra["outlier_k"] = float(k)
    extra["rejection_solves"] = solves
    what = (f"{len(rejections)} row(s) rejected as outliers (|z - h| > {k:g} x RMS, one at "
            "a time)" if rejections else f"no row exceeds {k:g} x RMS") + stop_note
    msg = f"{res.message}; {what}"
    # for fit_quality.termination: the counts of all solves apart from the last one's
    extra.update(solves=1 + solves, last_message=res.message, rejection_summary=what)
    out = build_result(
        problem, method=res.method, g=res.x, cov_g=res.covariance,
        f=res.frame_values if lay.n_free_frame else None,
        cov_f=res.frame_covariance if lay.n_free_frame else None, used=used,
        iterations=total_iterations, converged=res.converged, status=res.status,
        message=msg, rejected=tuple(rejections), n_prior=n_prior, extra=extra)
    return out
