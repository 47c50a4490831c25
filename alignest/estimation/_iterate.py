"""The iteration shared by the batch estimators (private).

Also the one definition of what the compiled JunoCam fit
(:mod:`alignest.calibration.junocam_fit`) shares with it: the Levenberg-Marquardt
constants (:func:`lm_constants`), the termination words (``message_*``) and the
covariance of an information matrix with its singular / ill-conditioned error
(:func:`information_inverse`, :class:`SingularInformationError`).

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
import scipy.linalg

from ..errors import InputError, UnobservableError

METHODS = ("gauss-newton", "levenberg-marquardt", "newton", "quasi-newton")
LOSSES = ("linear", "huber", "cauchy")
#: what the messages call each method's undamped step
STEP_NAMES = {"gauss-newton": "Gauss-Newton", "levenberg-marquardt": "Gauss-Newton",
              "newton": "Newton", "quasi-newton": "quasi-Newton"}

# The Levenberg-Marquardt constants, here only: the compiled loop of
# alignest.instruments._junocam_kernels receives them as arguments (lm_constants()).
#: Levenberg-Marquardt: initial damping (Marquardt-scaled) and its bound (stalled above)
LM_INITIAL_DAMPING = 1e-3
MAX_DAMPING = 1e16
#: a step is accepted when the actual cost decrease exceeds this fraction of the
#: predicted one (the gain ratio rho; also for the Newton methods)
LM_GAIN_THRESHOLD = 1e-4
#: Nielsen's damping rule: after an accepted step ``mu *= max(LM_SHRINK_LIMIT,
#: 1 - (2 rho - 1)^3)`` and ``nu = LM_GROWTH_START``; after a rejected one ``mu *= nu``,
#: ``nu *= LM_GROWTH_FACTOR``
LM_SHRINK_LIMIT = 1.0 / 3.0
LM_GROWTH_START = 2.0
LM_GROWTH_FACTOR = 2.0
#: Newton: damping used when the Hessian is not positive definite
NEWTON_MIN_DAMPING = 1e-4
#: Gauss-Newton: step halvings tried when the full step increases the cost
MAX_HALVINGS = 30
#: relative cost decrease below which a predicted improvement is rounding noise
ROUNDING = 16 * np.finfo(float).eps
#: a free parameter whose information conditional on the parameters before it is below
#: this fraction of its own (``L_jj^2 / N_jj`` of the Cholesky factor ``L`` of ``N``)
#: is lost to rounding: the covariance would have no correct digit for it
ILL_CONDITIONED = 1e3 * np.finfo(float).eps
_TINY = np.finfo(float).tiny
_potrf, _potrs = scipy.linalg.lapack.dpotrf, scipy.linalg.lapack.dpotrs
_IDENTITY: dict[int, np.ndarray] = {}


class SingularInformationError(UnobservableError, np.linalg.LinAlgError):
    """The information matrix is not positive definite, or is so to rounding only.

    An :class:`~alignest.errors.UnobservableError` (a clean one-line message naming
    the parameter) that is also a ``numpy.linalg.LinAlgError`` (what the Cholesky
    factorisation raised before). ``index`` is the 0-based free parameter where the
    factorisation broke down (or lost every digit)."""

    def __init__(self, message: str, index: int):
        super().__init__(message)
        self.index = index


def lm_constants() -> tuple[float, ...]:
    """The Levenberg-Marquardt constants, in the order the compiled loop
    (:func:`alignest.instruments._junocam_kernels.levenberg_marquardt`) reads them:
    ``LM_INITIAL_DAMPING, MAX_DAMPING, LM_GAIN_THRESHOLD, LM_SHRINK_LIMIT,
    LM_GROWTH_START, LM_GROWTH_FACTOR, ROUNDING``."""
    return (LM_INITIAL_DAMPING, MAX_DAMPING, LM_GAIN_THRESHOLD, LM_SHRINK_LIMIT,
            LM_GROWTH_START, LM_GROWTH_FACTOR, ROUNDING)


def _identity(n: int) -> np.ndarray:
    if n not in _IDENTITY:
        eye = np.eye(n)
        eye.setflags(write=False)
        _IDENTITY[n] = eye
    return _IDENTITY[n]


def information_inverse(information: np.ndarray, names=None, *,
                        what: str = "the final information matrix") -> np.ndarray:
    """The covariance ``N^-1`` of an information matrix ``N``, symmetrised.

    LAPACK's Cholesky factorisation ``N = L L^T`` (``dpotrf``) and solve (``dpotrs``)
    without scipy's argument checks, the symmetrised result (Shuster & Lopes 1994,
    the covariance as the inverse of the Fisher information; the one helper of the
    batch backends and the compiled JunoCam fit).

    Parameters
    ----------
    information : ndarray, shape (n, n)
        Symmetric information matrix (whitened ``J^T J`` plus priors).
    names : sequence of str, optional
        Names of the n parameters, for the error message (default ``x[j]``).
    what : str
        What the matrix is, for the error message.

    Raises
    ------
    SingularInformationError
        ``N`` is not positive definite (the factorisation's pivot ``j`` is not
        positive), or a parameter's conditional information ``L_jj^2`` is below
        :data:`ILL_CONDITIONED` of its own ``N_jj`` (rounding has taken every digit
        of its variance). The message names the parameter.
    """
    n = information.shape[0]
    if not n:  # every parameter held
        return np.zeros((0, 0))
    chol, info = _potrf(information, lower=1, clean=0)
    if info > 0:
        raise not_positive_definite(int(info) - 1, names, what)
    d = np.diagonal(information)
    ratio = np.diagonal(chol) ** 2 / np.maximum(d, _TINY)
    j = int(np.argmin(ratio))
    if not ratio[j] >= ILL_CONDITIONED:
        raise SingularInformationError(
            f"{what} is singular to working precision: free parameter {_name(names, j)} "
            f"keeps {ratio[j]:.2g} of its information given the parameters before it "
            f"(below {ILL_CONDITIONED:.2g}; fix it or a parameter it is confused with)", j)
    cov, _ = _potrs(chol, _identity(n), lower=1)
    return 0.5 * (cov + cov.T)


def not_positive_definite(j: int, names=None, what: str = "the information matrix"
                          ) -> SingularInformationError:
    """The error for a Cholesky factorisation that broke down at the 0-based pivot
    ``j`` (``names``: as :func:`information_inverse`'s)."""
    return SingularInformationError(
        f"{what} is not positive definite (leading minor {j + 1}): free parameter "
        f"{_name(names, j)} is not determined by the data given the parameters before it "
        "(fix it, or add measurements that constrain it)", j)


def parameter_namer(layout, n_frames: int):
    """``j -> name`` of the stacked free parameters ``x = (g, f_0, ..., f_{K-1})`` (for
    error messages; nothing is built unless an error names one)."""
    ng, frame = len(layout.free_global), tuple(layout.free_frame)

    def name(j: int) -> str:
        if j < ng:
            return layout.free_global[j]
        k, a = divmod(j - ng, max(len(frame), 1))
        return f"{frame[a]} of frame {k}" if frame and k < n_frames else f"x[{j}]"

    return name


def _name(names, j: int) -> str:
    if callable(names):
        return repr(names(j))
    return repr(names[j]) if names is not None and j < len(names) else f"x[{j}]"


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


# -- termination wording (the one definition: iterate and the compiled JunoCam fit) --------
def message_step(iterations: int, kind: str, step_sigma: float, step_tolerance: float) -> str:
    """Converged: the undamped step is below ``step_tolerance`` sigma."""
    return (f"converged after {iterations} iteration(s): the {kind} step (largest component "
            f"{step_sigma:.3g} sigma) is below step_tolerance = {step_tolerance:g}")


def message_predicted(iterations: int, kind: str, pred0: float, cost: float,
                      cost_tolerance: float) -> str:
    """Converged: the undamped step predicts a relative decrease below the tolerance."""
    return (f"converged after {iterations} iteration(s): the {kind} step predicts a relative "
            f"cost decrease of {pred0 / max(cost, _TINY):.3g} <= cost_tolerance = "
            f"{cost_tolerance:g}")


def message_max_iterations(max_iterations: int, step_sigma: float, step_tolerance: float,
                           last_rel: float, cost_tolerance: float) -> str:
    """Not converged: the iteration limit was reached."""
    return (f"stopped after max_iterations = {max_iterations} iteration(s) without meeting "
            f"the convergence tests: the next step would move a parameter by "
            f"{step_sigma:.3g} sigma (step_tolerance {step_tolerance:g}); last relative cost "
            f"change {last_rel:.3g} (cost_tolerance {cost_tolerance:g})")


def message_no_decrease(iterations: int, pred: float) -> str:
    """Converged: the damped step's quadratic model predicts no decrease."""
    return (f"converged after {iterations} iteration(s): the quadratic model predicts no "
            f"further decrease (predicted {pred:.3g})")


def message_stalled_damping(iterations: int, mu: float, why: str = "") -> str:
    """Not converged: the damping grew past :data:`MAX_DAMPING` without a decrease
    (``why``: where the model was undefined at the last trial point, if it was)."""
    return (f"stalled after {iterations} iteration(s): no step decreases the cost even with "
            f"damping mu = {mu:.3g}" + (f" ({why})" if why else ""))


def message_cost(iterations: int, last_rel: float, cost_tolerance: float) -> str:
    """Converged: the last accepted step changed the cost by at most the tolerance."""
    return (f"converged after {iterations} iteration(s): relative cost change "
            f"{last_rel:.3g} <= cost_tolerance = {cost_tolerance:g}")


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
    nu = LM_GROWTH_START
    iterations = 0
    last_rel = float("nan")
    step_sigma = float("nan")
    status = message = None
    converged = False
    while True:
        # -- undamped step and the step test ------------------------------------------
        step0, kind = None, STEP_NAMES[method]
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
            message = message_step(iterations, kind, step_sigma, step_tolerance)
            break
        pred0 = 0.5 * float(step0 @ state.b)
        if pred0 <= max(cost_tolerance, ROUNDING) * state.cost:
            converged, status = True, "converged"
            message = message_predicted(iterations, kind, pred0, state.cost, cost_tolerance)
            break
        if iterations >= max_iterations:
            status = "max-iterations"
            message = message_max_iterations(max_iterations, step_sigma, step_tolerance,
                                             last_rel, cost_tolerance)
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
            message = message_no_decrease(iterations, pred)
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
            accepted = rho > LM_GAIN_THRESHOLD
            if method == "levenberg-marquardt":
                if accepted:
                    mu *= max(LM_SHRINK_LIMIT, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = LM_GROWTH_START
                else:
                    mu *= nu
                    nu *= LM_GROWTH_FACTOR
            else:
                if accepted:
                    mu = mu / 10.0 if mu > 1e-8 else 0.0
                else:
                    mu = max(10.0 * mu, NEWTON_MIN_DAMPING)
            if not accepted and mu > MAX_DAMPING:
                status = "stalled"
                message = message_stalled_damping(iterations, mu, why)
                break
        if not accepted:
            continue
        if newton:
            backend.hessian(trial)
        last_rel = (state.cost - trial.cost) / max(state.cost, _TINY)
        state = trial
        history.append(state.cost)
        if last_rel <= cost_tolerance:
            converged, status = True, "converged"
            message = message_cost(iterations, last_rel, cost_tolerance)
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
