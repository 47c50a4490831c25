"""The iteration shared by the batch estimators (private).

:func:`iterate` runs Gauss-Newton, Levenberg-Marquardt, Newton or quasi-Newton on a
*backend* that knows how to linearise the problem at a point and solve the
(damped) normal equations: the dense backend of :mod:`.batch` (all parameters in
one matrix) and the frame-eliminating backend of :mod:`.schur`. Keeping one loop
means the two solvers take the same steps, so they agree to rounding.

Notation (all whitened): ``r = L^-1 (z - h)``, ``J = L^-1 dh/dx`` for the stacked
free parameters ``x = (g, f_0, ..., f_{K-1})``. The cost is half the objective,

    c(x) = 1/2 [ sum_rows rho(r) + sum_priors ((x - mean)/sigma)^2 ]

(``rho(r) = |r|^2`` without a robust loss), ``b = J^T r`` (+ prior terms) is minus
its gradient, ``N = J^T J`` (+ prior information) the Gauss-Newton information
matrix and ``D = diag(N)`` the Marquardt scaling. Steps solve
``(M + mu D) delta = b`` with ``M = N`` (Gauss-Newton, Levenberg-Marquardt) or
``M = H = N - sum_o r_o d2h_o`` (Newton, Eichstaedt eqs 24, 39, 49; quasi-Newton with
``H`` from differences of the analytic gradient). The decrease the quadratic model
predicts for such a step is ``1/2 (delta.b + mu delta.D.delta)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError

METHODS = ("gauss-newton", "levenberg-marquardt", "newton", "quasi-newton")
LOSSES = ("linear", "huber", "cauchy")

#: Levenberg-Marquardt: initial damping (Marquardt-scaled) and its bounds
LM_INITIAL_DAMPING = 1e-3
MAX_DAMPING = 1e16
#: Newton: damping used when the Hessian is not positive definite
NEWTON_MIN_DAMPING = 1e-4
#: Gauss-Newton: step halvings tried when the full step increases the cost
MAX_HALVINGS = 30
#: relative cost decrease below which a predicted improvement is rounding noise
ROUNDING = 16 * np.finfo(float).eps


@dataclass
class State:
    """Everything the loop needs at one linearisation point.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Stacked free parameters.
    cost : float
        Half the objective (robust rows plus priors).
    b : ndarray, shape (n,)
        ``J^T W r`` plus prior terms (minus the gradient of ``cost``).
    diag : ndarray, shape (n,)
        Diagonal of the Gauss-Newton information matrix (with priors).
    data : object
        Backend-specific normal equations.
    """

    x: np.ndarray
    cost: float
    b: np.ndarray
    diag: np.ndarray
    data: Any = None
    hessian: Any = None


@dataclass
class Outcome:
    state: State
    iterations: int
    converged: bool
    status: str
    message: str
    evaluations: int
    cost_history: list = field(default_factory=list)
    final_step_sigma: float = float("nan")
    damping: float = 0.0


class NonFinite(Exception):
    """Raised by a backend when the model gives non-finite values at a point."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


def robust_rho(z: np.ndarray, loss: str) -> tuple[np.ndarray, np.ndarray]:
    """``(rho(z), rho'(z))`` for ``z = |r|^2 / s^2`` (scipy's loss conventions).

    ``linear``: ``rho = z``; ``huber``: ``z`` for ``z <= 1``, ``2 sqrt(z) - 1`` above;
    ``cauchy``: ``ln(1 + z)``. The iteratively reweighted least-squares weight of a
    row is ``rho'(z)``; both losses are concave in ``z``, so the weighted quadratic
    majorises the robust cost and IRLS steps decrease it.
    """
    if loss == "linear":
        return z, np.ones_like(z)
    if loss == "huber":
        big = z > 1.0
        sq = np.sqrt(np.where(big, z, 1.0))
        return np.where(big, 2.0 * sq - 1.0, z), np.where(big, 1.0 / sq, 1.0)
    if loss == "cauchy":
        return np.log1p(z), 1.0 / (1.0 + z)
    raise InputError(f"loss must be one of {LOSSES}, got {loss!r}")


def check_options(method: str, max_iterations, step_tolerance, cost_tolerance,
                  loss: str, loss_scale, allowed=METHODS) -> None:
    """Validate the common keyword arguments, naming the offending one."""
    if method not in allowed:
        raise InputError(f"method must be one of {list(allowed)}, got {method!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int | np.integer) \
            or max_iterations < 0:
        raise InputError(f"max_iterations must be an integer >= 0, got {max_iterations!r}")
    for name, v in (("step_tolerance", step_tolerance), ("cost_tolerance", cost_tolerance)):
        if not np.isfinite(v) or v < 0:
            raise InputError(f"{name} must be finite and >= 0, got {v!r}")
    if loss not in LOSSES:
        raise InputError(f"loss must be one of {list(LOSSES)}, got {loss!r}")
    if loss != "linear":
        if method in ("newton", "quasi-newton"):
            raise InputError(f"a robust loss ({loss!r}) is solved by iteratively reweighted "
                             "least squares: use method='gauss-newton' or "
                             "'levenberg-marquardt', not " + repr(method))
        if not (np.isfinite(loss_scale) and loss_scale > 0):
            raise InputError(f"loss_scale must be finite and > 0, got {loss_scale!r}")


def _sigma_step(delta: np.ndarray, diag: np.ndarray) -> float:
    """Largest step component in units of the conditional sigma ``1/sqrt(N_jj)``."""
    if not delta.size:
        return 0.0
    return float(np.max(np.abs(delta) * np.sqrt(diag)))


def iterate(backend, x0: np.ndarray, *, method: str, max_iterations: int,
            step_tolerance: float, cost_tolerance: float, state0: State | None = None
            ) -> Outcome:
    """Run the chosen method from ``x0``. See the module docstring.

    The backend provides ``evaluate(x, initial=False) -> State`` (raising
    :class:`NonFinite` at a point where the model is undefined),
    ``solve(state, mu, hessian) -> delta`` (raising ``numpy.linalg.LinAlgError`` when
    the matrix is not positive definite) and, for the Newton methods,
    ``hessian(state)`` that fills ``state.hessian``.

    Convergence (tested at every linearisation point, in this order):

    1. *step*: the undamped step (Gauss-Newton; Newton's where the Hessian is
       positive definite) moves no parameter by more than ``step_tolerance`` times
       its conditional 1-sigma ``1/sqrt(N_jj)``;
    2. *predicted decrease*: that step's predicted cost decrease
       ``1/2 delta.b`` is at most ``max(cost_tolerance, 16 eps) * cost`` (below
       ``16 eps`` a predicted improvement is rounding noise);
    3. *cost change*: the last accepted step changed the cost by at most
       ``cost_tolerance * cost``.

    In every case the current point (where the information matrix was formed) is
    the estimate. ``state0``, when given, is ``backend.evaluate(x0, initial=True)``
    already computed by the caller (e.g. for the observability check).
    """
    newton = method in ("newton", "quasi-newton")
    state = backend.evaluate(x0, initial=True) if state0 is None else state0
    if not np.size(x0):  # every parameter held (a calibration applied): nothing to solve
        return Outcome(state=state, iterations=0, converged=True, status="converged",
                       message="converged after 0 iteration(s): nothing to estimate, every "
                               "parameter is held at a given value",
                       evaluations=1, cost_history=[state.cost], final_step_sigma=0.0)
    if newton:
        backend.hessian(state)
    evaluations = 1
    history = [state.cost]
    mu = LM_INITIAL_DAMPING if method == "levenberg-marquardt" else 0.0
    nu = 2.0
    iterations = 0
    last_rel = float("nan")
    step_sigma = float("nan")
    status = message = None
    converged = False
    names = {"gauss-newton": "Gauss-Newton", "levenberg-marquardt": "Gauss-Newton",
             "newton": "Newton", "quasi-newton": "quasi-Newton"}
    while True:
        # -- undamped step and the step test ------------------------------------------
        step0, kind = None, names[method]
        if newton:
            try:
                step0 = backend.solve(state, 0.0, hessian=True)
            except np.linalg.LinAlgError:
                step0 = None  # Hessian not positive definite: test the GN step instead
        if step0 is None:
            step0, kind = backend.solve(state, 0.0, hessian=False), "Gauss-Newton"
        step_sigma = _sigma_step(step0, state.diag)
        if step_sigma <= step_tolerance:
            converged, status = True, "converged"
            message = (f"converged after {iterations} iteration(s): the {kind} step "
                       f"(largest component {step_sigma:.3g} sigma) is below "
                       f"step_tolerance = {step_tolerance:g}")
            break
        pred0 = 0.5 * float(step0 @ state.b)
        if pred0 <= max(cost_tolerance, ROUNDING) * state.cost:
            converged, status = True, "converged"
            message = (f"converged after {iterations} iteration(s): the {kind} step "
                       "predicts a relative cost decrease of "
                       f"{pred0 / max(state.cost, np.finfo(float).tiny):.3g} <= cost_tolerance "
                       f"= {cost_tolerance:g}")
            break
        if iterations >= max_iterations:
            status = "max-iterations"
            message = (f"stopped after max_iterations = {max_iterations} iteration(s) without "
                       f"meeting the convergence tests: the next step would move a parameter "
                       f"by {step_sigma:.3g} sigma (step_tolerance {step_tolerance:g}); last "
                       f"relative cost change {last_rel:.3g} (cost_tolerance "
                       f"{cost_tolerance:g})")
            break
        # -- propose and try a step ---------------------------------------------------
        if method == "gauss-newton":
            delta, used_mu = step0, 0.0
        elif method == "levenberg-marquardt":
            delta, used_mu = backend.solve(state, mu, hessian=False), mu
        else:
            delta, used_mu = None, mu
            for _ in range(60):
                try:
                    delta = backend.solve(state, used_mu, hessian=True)
                    break
                except np.linalg.LinAlgError:
                    used_mu = max(10.0 * used_mu, NEWTON_MIN_DAMPING)
            if delta is None:
                status = "stalled"
                message = (f"stalled after {iterations} iteration(s): the Hessian stays "
                           f"indefinite even with damping mu = {used_mu:.3g}")
                break
            mu = used_mu
        pred = 0.5 * (float(delta @ state.b) + used_mu * float(delta @ (state.diag * delta)))
        if not pred > 0.0:
            converged, status = True, "converged"
            message = (f"converged after {iterations} iteration(s): the quadratic model "
                       f"predicts no further decrease (predicted {pred:.3g})")
            break
        iterations += 1
        trial, why = _try(backend, state.x + delta)
        evaluations += 1
        if method == "gauss-newton":
            alpha = 1.0
            halvings = 0
            while (trial is None or trial.cost > state.cost) and halvings < MAX_HALVINGS:
                alpha *= 0.5
                halvings += 1
                trial, why = _try(backend, state.x + alpha * delta)
                evaluations += 1
            if trial is None or trial.cost > state.cost:
                status = "stalled"
                message = (f"stalled after {iterations} iteration(s): no decrease of the "
                           f"cost along the Gauss-Newton step after {MAX_HALVINGS} halvings"
                           + (f" ({why})" if why else ""))
                break
            accepted = True
        else:
            actual = -np.inf if trial is None else state.cost - trial.cost
            rho = actual / pred
            accepted = rho > 1e-4
            if method == "levenberg-marquardt":
                if accepted:
                    mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = 2.0
                else:
                    mu *= nu
                    nu *= 2.0
            else:
                if accepted:
                    mu = mu / 10.0 if mu > 1e-8 else 0.0
                else:
                    mu = max(10.0 * mu, NEWTON_MIN_DAMPING)
            if not accepted and mu > MAX_DAMPING:
                status = "stalled"
                message = (f"stalled after {iterations} iteration(s): no step decreases the "
                           f"cost even with damping mu = {mu:.3g}" + (f" ({why})" if why else ""))
                break
        if not accepted:
            continue
        if newton:
            backend.hessian(trial)
        last_rel = (state.cost - trial.cost) / max(state.cost, np.finfo(float).tiny)
        state = trial
        history.append(state.cost)
        if last_rel <= cost_tolerance:
            converged, status = True, "converged"
            message = (f"converged after {iterations} iteration(s): relative cost change "
                       f"{last_rel:.3g} <= cost_tolerance = {cost_tolerance:g}")
            break
    return Outcome(state=state, iterations=iterations, converged=converged, status=status,
                   message=message, evaluations=evaluations, cost_history=history,
                   final_step_sigma=step_sigma, damping=mu)


def _try(backend, x):
    """Evaluate a trial point; ``(None, reason)`` where the model is undefined there."""
    try:
        return backend.evaluate(x), ""
    except NonFinite as exc:
        return None, exc.message
