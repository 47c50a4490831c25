"""The single-swath JunoCam fit, compiled whole: the calibration's default solver.

:func:`solve_junocam` is :func:`alignest.estimation.batch.solve_batch` with
``method="levenberg-marquardt"`` for the problem a single-swath calibration
solves -- a :class:`~alignest.instruments.junocam_compiled.CompiledJunoCamModel`,
global parameters only (fixed or tied ones through the layout map ``full = T g +
c``), diagonal measurement noise, no priors, the linear loss -- with the whole
iteration in one compiled call
(:func:`~alignest.instruments._junocam_kernels.levenberg_marquardt`): every
linearisation is one pass over the rows that forms the normal equations ``N =
T^T J^T J T`` and ``b = T^T J^T r`` directly (eq 1's sum of squared pixel
errors; analytic Jacobian of T1-T9), and the steps, the damping and the
convergence tests are those of :func:`alignest.estimation._iterate.iterate`
(Marquardt scaling, Nielsen's rule, the step / predicted-decrease / cost-change
tests in that order, with the constants of
:func:`~alignest.estimation._iterate.lm_constants`). The data and observability
checks are solve_batch's, the covariance ``N^-1`` is
:func:`~alignest.estimation._iterate.information_inverse` (solve_batch's too), the
:class:`~alignest.estimation.result.EstimationResult` comes from its ``finish``
(``extra`` keys, residuals, ``raise_on_failure``) and the messages from the
iteration's ``message_*`` functions, so the two agree to rounding (tested on the
Appendix A list). The observability pre-check
(:func:`~alignest.estimation.checks.information_full_rank` of the start's
information matrix, then :func:`~alignest.estimation.checks.check_observability`
where it is not certain) is skipped where the kernel's own eigenvalue ratio of the
column-scaled matrix (Jacobi rotations) exceeds twice its threshold, where it
certainly passes.

Any other problem (frame parameters, priors, a full covariance, a robust loss,
another method or model) is passed to :func:`~alignest.estimation.batch.solve_batch`
unchanged, as is a start where the model is undefined (solve_batch names the
rows). With ``check=False`` a singular information matrix raises
:class:`~alignest.estimation._iterate.SingularInformationError` naming the
parameter, as solve_batch does.

Why: with the chain evaluated in NumPy a linearisation of the 76 Appendix A rows
cost about 0.2-0.8 ms and the Python of the solver loop as much again, for about
10^4 flops of arithmetic (issue 14); compiled, the loop (9 linearisations, the
steps and tests) takes about 0.1 ms back to back (0.2 ms timed alternating with
scipy) and the checks, covariance and result object in Python about as much again
(``benchmarks/bench_junocam.py``; docs/junocam_calibration.md, "Performance").
"""

from __future__ import annotations

import numpy as np

from ..estimation import _iterate as it
from ..estimation._common import linearize_checked, priors_of, start_values
from ..estimation._iterate import METHODS, NonFinite, Outcome, State, check_options
from ..estimation.batch import (
    DEFAULT_COST_TOLERANCE,
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_STEP_TOLERANCE,
    finish,
    solve_batch,
)
from ..estimation.checks import (
    FULL_RANK_MARGIN,
    check_data,
    check_observability,
    information_full_rank,
)
from ..estimation.observability import DEFAULT_TOLERANCE
from ..estimation.problem import MeasurementProblem
from ..estimation.result import EstimationResult
from ..instruments import _junocam_kernels as _k
from ..instruments.junocam_compiled import CompiledJunoCamModel

__all__ = ["solve_junocam", "compiled_fit_applies"]

_METHOD = "levenberg-marquardt"
#: the kernel's scaled eigenvalue ratio of the start's information matrix above which
#: :func:`~alignest.estimation.checks.information_full_rank` certainly passes too (twice
#: its threshold; the two eigen-solvers agree to a few eps): the check is then skipped
_SURE_FULL_RANK = 2.0 * FULL_RANK_MARGIN * DEFAULT_TOLERANCE


def compiled_fit_applies(problem: MeasurementProblem, method: str = _METHOD,
                         loss: str = "linear") -> bool:
    """Whether :func:`solve_junocam` can run ``problem`` compiled (else solve_batch runs
    it): the model, method, loss, noise and layout allow it. Priors in the layout, or a
    start where the model is undefined, still send it to solve_batch."""
    model = problem.model
    lay = problem.layout
    if method != _METHOD or loss != "linear" or type(model) is not CompiledJunoCamModel:
        return False
    n = problem.n_rows
    if model.subframe.ndim > 1 or (model.subframe.ndim == 1 and model.subframe.shape[0] != n):
        return False
    if n == 0 or lay.n_free_frame or np.ndim(lay.offset) != 1 or lay.n_free_global == 0:
        return False
    if problem.covariance is not None or problem.frame_prior_cov is not None:
        return False
    return problem._whiten_scalar is not None or np.ndim(problem._whiten) == 2


def _whitening(problem: MeasurementProblem) -> np.ndarray:
    """``1 / sigma`` of every row and axis, (n_rows, n_out)."""
    if problem._whiten_scalar is not None:
        return np.full((problem.n_rows, problem.model.n_out), problem._whiten_scalar)
    return np.ascontiguousarray(problem._whiten, dtype=float)


def _message(out: dict, max_iterations: int, step_tolerance: float,
             cost_tolerance: float, why: str) -> tuple[bool, str, str]:
    """``(converged, status, message)`` of the kernel's outcome, in the words of
    :func:`alignest.estimation._iterate.iterate` (its ``message_*`` functions)."""
    code, n = out["code"], out["iterations"]
    kind = it.STEP_NAMES[_METHOD]
    if code == _k.LM_STEP:
        return True, "converged", it.message_step(n, kind, out["step_sigma"], step_tolerance)
    if code == _k.LM_PREDICTED:
        return True, "converged", it.message_predicted(n, kind, out["pred0"], out["cost"],
                                                       cost_tolerance)
    if code == _k.LM_MAX_ITERATIONS:
        return False, "max-iterations", it.message_max_iterations(
            max_iterations, out["step_sigma"], step_tolerance, out["last_rel"], cost_tolerance)
    if code == _k.LM_NO_DECREASE:
        return True, "converged", it.message_no_decrease(n, out["pred"])
    if code == _k.LM_STALLED:
        return False, "stalled", it.message_stalled_damping(n, out["mu"], why)
    if code == _k.LM_COST:
        return True, "converged", it.message_cost(n, out["last_rel"], cost_tolerance)
    raise AssertionError(f"unexpected outcome code {code}")  # pragma: no cover


class _Solved:
    """What :func:`alignest.estimation.batch.finish` asks of a backend: the sizes and the
    covariance ``N^-1`` of the final information matrix
    (:func:`alignest.estimation._iterate.information_inverse`, as solve_batch's)."""

    nf = 0

    def __init__(self, n: int, k: int, names):
        self.ng = self.n = n
        self.k = k
        self.names = names

    def covariance(self, state: State):
        return it.information_inverse(state.data["N"], self.names), np.zeros((self.k, 0, 0))


def solve_junocam(
    problem: MeasurementProblem,
    *,
    method: str = _METHOD,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    cost_tolerance: float = DEFAULT_COST_TOLERANCE,
    initial_global=None,
    initial_frame=None,
    raise_on_failure: bool = False,
    loss: str = "linear",
    loss_scale: float = 1.0,
    check: bool = True,
) -> EstimationResult:
    """Levenberg-Marquardt estimate of a single-swath JunoCam problem, compiled.

    Same arguments, checks, result and errors as
    :func:`alignest.estimation.batch.solve_batch` (see the module docstring for
    the problems it runs compiled; the others go to solve_batch). ``max_iterations``
    is an integer >= 0 (``InputError`` naming it otherwise) and sizes no buffer.

    Returns
    -------
    EstimationResult
        ``method`` ``"levenberg-marquardt"``; ``extra`` holds ``cost``,
        ``cost_history``, ``evaluations``, ``final_step_sigma``, ``damping`` and
        ``loss``, as solve_batch's.
    """
    kwargs = dict(method=method, max_iterations=max_iterations, step_tolerance=step_tolerance,
                  cost_tolerance=cost_tolerance, initial_global=initial_global,
                  initial_frame=initial_frame, raise_on_failure=raise_on_failure, loss=loss,
                  loss_scale=loss_scale, check=check)
    check_options(method, max_iterations, step_tolerance, cost_tolerance, loss, loss_scale,
                  METHODS)
    if not compiled_fit_applies(problem, method, loss):
        return solve_batch(problem, **kwargs)
    priors = priors_of(problem)
    if priors.n_global or priors.has_frame:
        return solve_batch(problem, **kwargs)
    g0, f0 = start_values(problem, initial_global, initial_frame)
    check_data(problem, priors)
    lay = problem.layout
    s, off, b1, _, powers = problem.model.kernel_rows(problem.n_rows)
    wt = _whitening(problem)
    c = np.ascontiguousarray
    out = _k.levenberg_marquardt(c(problem.inputs, dtype=float), c(problem.measurements,
                                                                   dtype=float),
                                 wt, s, off, b1[0], powers, c(lay.T_global, dtype=float),
                                 c(lay.offset, dtype=float), c(g0, dtype=float),
                                 max_iterations=max_iterations, step_tolerance=step_tolerance,
                                 cost_tolerance=cost_tolerance, checked=True)
    if out["code"] == _k.LM_BAD_START:
        return solve_batch(problem, **kwargs)  # it names the rows where the model fails
    if check and not (out["scaled_ratio"] > _SURE_FULL_RANK
                      or information_full_rank(out["N0"])):
        check_observability(problem, g0, f0)  # the dense report decides and names
    if out["code"] == _k.LM_NOT_PD:  # the undamped step's Cholesky factorisation failed
        raise it.not_positive_definite(int(out["minor"]) - 1, lay.free_global)
    why = ""
    if out["code"] == _k.LM_STALLED and out["trial_bad"]:
        try:
            linearize_checked(problem, out["g_trial"], f0, None)
        except NonFinite as exc:
            why = exc.message
    converged, status, message = _message(out, max_iterations, step_tolerance,
                                          cost_tolerance, why)
    state = State(x=out["g"], cost=out["cost"], b=np.zeros(0), diag=np.zeros(0),
                  data={"N": out["N"], "r_white": out["r"], "weights": None})
    outcome = Outcome(state=state, iterations=out["iterations"], converged=converged,
                      status=status, message=message, evaluations=out["evaluations"],
                      cost_history=out["history"], final_step_sigma=out["step_sigma"],
                      damping=out["mu"])
    return finish(problem, _Solved(len(g0), problem.n_frames, lay.free_global), outcome,
                  method=method,
                  priors=priors, loss=loss, loss_scale=loss_scale,
                  raise_on_failure=raise_on_failure)
