"""Dense batch least squares over all free parameters (the reference estimator).

:func:`solve_batch` minimises the whitened sum of squares of a
:class:`~alignest.estimation.problem.MeasurementProblem` (Shuster & Lopes 1994,
eqs 51-55: ``z = h(x; lambda) + v``) plus Gaussian prior terms, over the stacked
free parameters ``x = (g, f_0, ..., f_{K-1})``: the globals followed by every
frame's block. The information matrix is one dense ``n x n`` matrix, assembled
from the sparse whitened Jacobian (``N = J^T J``) and factorised whole, so this is
the reference that :func:`~alignest.estimation.schur.solve_schur` must reproduce;
its cost grows like ``n^3`` (use it up to a few thousand parameters). Small problems
(:data:`SMALL_PARAMETERS`) skip the sparse assembly: one dense ``[J | r]`` per
iteration gives the same ``N`` and ``J^T r`` bit for bit (:class:`_SmallDenseBackend`).

Methods (``r = L^-1 (z - h)``, cost ``c = 1/2 |r|^2`` plus priors, ``b = J^T r``):

``gauss-newton``
    ``N delta = b``; if the full step increases the cost it is halved (up to 30
    times).
``levenberg-marquardt``
    ``(N + mu diag(N)) delta = b`` (Marquardt's scaling); a step is accepted when the
    gain ratio ``(c - c_new) / predicted`` exceeds 1e-4, and ``mu`` is updated with
    Nielsen's rule (decreased by ``max(1/3, 1 - (2 rho - 1)^3)`` on success, doubled
    growth on failure).
``newton``
    The full Hessian of the cost (Eichstaedt 2016, eqs 24, 39, 49):
    ``H = J^T J - sum_o r_o d2h_o`` (the sign: with ``r = z - h`` the second term of
    eq 39, ``(T - C)^T d2T``, is ``-r^T d2h``), from the model's exact second
    derivatives. Where ``H`` is not positive definite the step is damped,
    ``(H + mu diag(N)) delta = b``, with ``mu`` raised until the factorisation
    succeeds and the step decreases the cost.
``quasi-newton``
    Like ``newton`` but ``H`` is the central-difference Jacobian of the analytic
    gradient ``-b`` (Eichstaedt, end of section 2.2: "double partial derivatives
    ... implemented as quotients of differences"), symmetrised. Differences use
    ``h_j = eps^(1/3) max(|x_j|, sigma_j)`` and the structure of the problem
    (frames do not interact), so a Hessian costs ``2 (n_g + n_f)`` gradients
    whatever the number of frames.

Priors are pseudo-measurements: each Layout ``Param`` prior on a free global adds
``((g_i - mean) / sigma)^2`` and the problem's frame priors add
``(f_k - m_k)^T P_k^-1 (f_k - m_k)`` (eq 41). The covariance is the inverse of the
final Gauss-Newton information matrix ``J^T J`` plus prior information (the
``J^T W J`` of the last reweighting with a robust loss); the result holds its
global block and the per-frame diagonal blocks.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse

from ..errors import ConvergenceError, InputError
from ._common import (
    Priors,
    linearize_checked,
    priors_of,
    row_weights,
    stack,
    start_values,
    unstack,
)
from ._iterate import (
    METHODS,
    State,
    check_options,
    information_inverse,
    iterate,
    not_positive_definite,
    parameter_namer,
)
from .checks import check_data, check_observability, information_full_rank
from .problem import MeasurementProblem
from .result import EstimationResult, build_result

__all__ = ["solve_batch", "DEFAULT_STEP_TOLERANCE", "DEFAULT_COST_TOLERANCE",
           "DEFAULT_MAX_ITERATIONS"]

#: convergence defaults shared by solve_batch and solve_schur
DEFAULT_MAX_ITERATIONS = 50
DEFAULT_STEP_TOLERANCE = 1e-6
DEFAULT_COST_TOLERANCE = 1e-10
#: rows linearised at once by the dense solver
_ROW_CHUNK = 8192
#: problems with at most this many free parameters (and at most ``_ROW_CHUNK`` rows)
#: take the small dense path (:class:`_SmallDenseBackend`)
SMALL_PARAMETERS = 64
#: ... and whose ``n_measurements * (n_free + 1)^2`` products fit in this many values
SMALL_GRAM_VALUES = 1 << 21

_potrf, _potrs = scipy.linalg.lapack.dpotrf, scipy.linalg.lapack.dpotrs


class _DenseBackend:
    """Normal equations of all free parameters in one dense matrix."""

    def __init__(self, problem: MeasurementProblem, priors: Priors, method: str,
                 loss: str, loss_scale: float):
        self.p, self.priors, self.method = problem, priors, method
        self.loss, self.scale = loss, loss_scale
        lay = problem.layout
        self.ng, self.nf, self.k = lay.n_free_global, lay.n_free_frame, problem.n_frames
        self.n = self.ng + self.k * self.nf
        self.q = self.ng + self.nf
        no = problem.model.n_out
        # column indices of every row's non-zeros: all globals, then its frame's block
        self.cols = np.concatenate(
            [np.broadcast_to(np.arange(self.ng), (problem.n_rows, self.ng)),
             self.ng + problem.frame[:, None] * self.nf + np.arange(self.nf)], axis=1)
        order = problem._frame_order
        self.chunks = [order[i:i + _ROW_CHUNK] for i in range(0, problem.n_rows, _ROW_CHUNK)]
        self.no = no

    # -- evaluation ------------------------------------------------------------------
    def _split(self, x):
        return unstack(x, self.ng, self.k, self.nf)

    def _normal(self, x, initial: bool, second: bool):
        """N, b, cost (and the second-order term S with ``second``) at ``x``."""
        g, f = self._split(x)
        n, q, no = self.n, self.q, self.no
        N = np.zeros((n, n))
        b = np.zeros(n)
        S = np.zeros((n, n)) if second else None
        rowcost = 0.0
        weights = np.ones(self.p.n_rows) if self.loss != "linear" else None
        for rows in self.chunks:
            lin = linearize_checked(self.p, g, f, rows, second=second, initial=initial)
            rc, w = row_weights(lin.r, self.loss, self.scale)
            rowcost += float(np.sum(rc))
            jac = np.concatenate([lin.jg, lin.jf], axis=2)  # (R, no, q)
            r = lin.r
            if w is not None:
                weights[rows] = w
                sw = np.sqrt(w)
                jac = jac * sw[:, None, None]
                r = r * sw[:, None]
            m = len(rows) * no
            indices = np.repeat(self.cols[rows], no, axis=0).ravel()
            jsp = scipy.sparse.csr_matrix((jac.ravel(), indices, np.arange(m + 1) * q),
                                          shape=(m, n))
            N += (jsp.T @ jsp).toarray()
            b += jsp.T @ r.ravel()
            if second:
                blk = np.empty((len(rows), q, q))
                blk[:, :self.ng, :self.ng] = lin.sgg
                blk[:, :self.ng, self.ng:] = lin.sgf
                blk[:, self.ng:, :self.ng] = np.swapaxes(lin.sgf, 1, 2)
                blk[:, self.ng:, self.ng:] = lin.sff
                c = self.cols[rows]
                ii = np.broadcast_to(c[:, :, None], blk.shape).ravel()
                jj = np.broadcast_to(c[:, None, :], blk.shape).ravel()
                S += scipy.sparse.coo_matrix((blk.ravel(), (ii, jj)), shape=(n, n)).toarray()
        cost = self._add_priors(N, b, g, f, rowcost)
        return N, b, cost, S, weights

    def _add_priors(self, N, b, g, f, rowcost: float) -> float:
        """Add the prior information to ``N`` and ``b`` in place; return the cost."""
        pr = self.priors
        if not pr.n_global and not (pr.has_frame and self.nf):
            return 0.5 * rowcost  # no prior: what the general expression gives, bit for bit
        if pr.n_global:
            gi = pr.g_idx
            N[gi, gi] += 1.0 / pr.g_sigma**2
            b[:self.ng] += pr.g_b(g)
        if pr.has_frame and self.nf:
            idx = self.ng + np.arange(self.k)[:, None] * self.nf + np.arange(self.nf)
            N[idx[:, :, None], idx[:, None, :]] += pr.f_info
            b[self.ng:] += pr.f_b(f).ravel()
        return 0.5 * (rowcost + pr.chi2(g, f if self.nf else None))

    def evaluate(self, x, initial: bool = False) -> State:
        second = self.method == "newton"
        N, b, cost, S, w = self._normal(x, initial, second)
        return State(x=np.array(x, dtype=float), cost=cost, b=b, diag=np.diag(N).copy(),
                     data={"N": N, "S": S, "weights": w})

    def _gradient_b(self, x) -> np.ndarray:
        """``b(x) = J^T r`` plus prior terms (minus the analytic gradient of the cost)."""
        g, f = self._split(x)
        b = np.zeros(self.n)
        for rows in self.chunks:
            lin = linearize_checked(self.p, g, f, rows)
            jr = np.einsum("noq,no->nq", np.concatenate([lin.jg, lin.jf], axis=2), lin.r)
            b[:self.ng] += jr[:, :self.ng].sum(axis=0)
            if self.nf:
                np.add.at(b, self.cols[rows][:, self.ng:], jr[:, self.ng:])
        pr = self.priors
        if pr.n_global:
            b[:self.ng] += pr.g_b(g)
        if pr.has_frame and self.nf:
            b[self.ng:] += pr.f_b(f).ravel()
        return b

    def hessian(self, state: State) -> None:
        """Fill ``state.hessian`` (Newton: exact; quasi-Newton: differences of gradients)."""
        N = state.data["N"]
        if self.method == "newton":
            state.hessian = N - state.data["S"]
            return
        x = state.x
        ng, nf, k, n = self.ng, self.nf, self.k, self.n
        sig = 1.0 / np.sqrt(np.where(state.diag > 0, state.diag, 1.0))
        h = np.cbrt(np.finfo(float).eps) * np.maximum(np.abs(x), sig)
        H = np.zeros((n, n))
        for j in range(ng):  # one column per global
            e = np.zeros(n)
            e[j] = h[j]
            H[:, j] = -(self._gradient_b(x + e) - self._gradient_b(x - e)) / (2.0 * h[j])
        fidx = ng + np.arange(k)[:, None] * nf + np.arange(nf)  # (K, nf)
        for j in range(nf):  # one colour per frame parameter: all frames at once
            e = np.zeros(n)
            e[fidx[:, j]] = h[fidx[:, j]]
            d = -(self._gradient_b(x + e) - self._gradient_b(x - e))  # (n,)
            H[fidx, fidx[:, j:j + 1]] = d[fidx] / (2.0 * h[fidx[:, j:j + 1]])
        if nf and ng:
            H[:ng, ng:] = H[ng:, :ng].T  # symmetric: from the global columns
        H[:ng, :ng] = 0.5 * (H[:ng, :ng] + H[:ng, :ng].T)
        if nf:
            blk = H[fidx[:, :, None], fidx[:, None, :]]
            H[fidx[:, :, None], fidx[:, None, :]] = 0.5 * (blk + np.swapaxes(blk, 1, 2))
        state.hessian = H

    # -- linear algebra --------------------------------------------------------------
    def solve(self, state: State, mu: float, hessian: bool) -> np.ndarray:
        # the LAPACK calls of scipy.linalg.cho_factor / cho_solve, without their checks
        m = state.hessian if hessian else state.data["N"]
        a = m + np.diag(mu * state.diag) if mu else m
        c, info = _potrf(a, lower=1, clean=0)
        if info > 0:  # a LinAlgError too (the Newton methods then damp)
            raise not_positive_definite(int(info) - 1, parameter_namer(self.p.layout, self.k),
                                        "the Hessian" if hessian else "the information matrix")
        x, info = _potrs(c, state.b, lower=1)
        return x

    def covariance(self, state: State):
        if not self.n:  # every parameter held
            return np.zeros((0, 0)), np.zeros((self.k, 0, 0))
        cov = information_inverse(state.data["N"], parameter_namer(self.p.layout, self.k))
        ng, nf, k = self.ng, self.nf, self.k
        idx = ng + np.arange(k)[:, None] * nf + np.arange(nf)
        cov_f = cov[idx[:, :, None], idx[:, None, :]] if nf else np.zeros((k, 0, 0))
        return cov[:ng, :ng], cov_f


def _sequential_gram(P: np.ndarray) -> np.ndarray:
    """``P^T P`` summed over the rows in order, as the sparse product of
    :class:`_DenseBackend` sums them (so the two backends agree bit for bit).

    numpy's ``einsum`` accumulates ``P_ki P_kj`` row after row into the output
    (tested against an explicit loop); BLAS would block the sum differently.
    """
    return np.einsum("ki,kj->ij", P, P)


class _SmallDenseBackend(_DenseBackend):
    """The dense normal equations of a small problem, from one dense Jacobian.

    For at most :data:`SMALL_PARAMETERS` free parameters and ``_ROW_CHUNK`` rows the
    sparse assembly of :class:`_DenseBackend` costs more than the model: here every
    row is linearised in one call, the whitened Jacobian and residuals are laid out
    as one dense matrix ``P = [J | r]`` (no copy without frame parameters) and one
    product ``P^T P`` gives ``N = J^T J``, ``b = J^T r`` together. The cost comes
    from the same linearisation (a trial point that is accepted is not evaluated
    again), and the whitened residuals are kept for the result. Same equations as
    the parent, summed in another order: the two agree to rounding (tested).
    The Newton method's second-order term and the quasi-Newton gradients use the
    parent's code.
    """

    def __init__(self, problem: MeasurementProblem, priors: Priors, method: str,
                 loss: str, loss_scale: float):
        super().__init__(problem, priors, method, loss, loss_scale)
        no, ng, nf = self.no, self.ng, self.nf
        self.m = problem.n_rows * no
        # rows in the parent's order (grouped by frame), so that the sums agree exactly
        order = problem._frame_order
        self.order = None if np.array_equal(order, np.arange(problem.n_rows)) else order
        if nf:  # where each row's frame block goes in the dense [J | r]
            self.f_rows = np.repeat(np.arange(self.m), nf)
            self.f_cols = (ng + np.repeat(problem.frame[order], no)[:, None] * nf
                           + np.arange(nf)).ravel()

    @staticmethod
    def applies(problem: MeasurementProblem) -> bool:
        """Whether ``problem`` is small enough for this backend."""
        n, m = problem.n_free, problem.n_measurements
        return n <= SMALL_PARAMETERS and problem.n_rows <= _ROW_CHUNK and \
            m * (n + 1) ** 2 <= SMALL_GRAM_VALUES

    def _dense(self, lin) -> np.ndarray:
        """``[J | r]`` of all rows, shape (n_rows * n_out, n + 1) (whitened)."""
        m, n, ng, nf = self.m, self.n, self.ng, self.nf
        packed = lin.packed
        if not nf and packed is not None and packed.flags.c_contiguous:
            return packed.reshape(m, n + 1)  # [jg | r] already: a view
        P = np.zeros((m, n + 1))
        P[:, :ng] = lin.jg.reshape(m, ng)
        if nf:
            P[self.f_rows, self.f_cols] = lin.jf.reshape(m * nf)
        P[:, n] = lin.r.reshape(m)
        return P

    def evaluate(self, x, initial: bool = False) -> State:
        if self.method == "newton":  # the second-order term: the parent's assembly
            return super().evaluate(x, initial)
        g, f = self._split(x)
        n, order = self.n, self.order
        lin = linearize_checked(self.p, g, f, order, initial=initial)
        rc, w = row_weights(lin.r, self.loss, self.scale)
        P = self._dense(lin)
        unweighted = None
        if w is not None:
            if initial:  # the check tests the unweighted information, as the parent's
                unweighted = _sequential_gram(P[:, :n])
                self._add_priors(unweighted, np.zeros(n), g, f, 0.0)
            P = P * np.repeat(np.sqrt(w), self.no)[:, None]
        G = _sequential_gram(P)
        N = np.array(G[:n, :n])
        b = np.array(G[:n, n])
        cost = self._add_priors(N, b, g, f, float(np.sum(rc)))
        r_white = lin.r
        if order is not None:  # back to the problem's row order
            r_white = np.empty_like(lin.r)
            r_white[order] = lin.r
            if w is not None:
                w_lin, w = w, np.empty_like(w)
                w[order] = w_lin
        data = {"N": N, "S": None, "weights": w, "r_white": r_white}
        if initial:
            data["N_check"] = N if unweighted is None else unweighted
        return State(x=np.array(x, dtype=float), cost=cost, b=b, diag=np.diag(N).copy(),
                     data=data)

    def covariance(self, state: State):
        if not self.n:  # every parameter held
            return np.zeros((0, 0)), np.zeros((self.k, 0, 0))
        cov = information_inverse(state.data["N"], parameter_namer(self.p.layout, self.k))
        ng, nf, k = self.ng, self.nf, self.k
        if not nf:
            return cov[:ng, :ng], np.zeros((k, 0, 0))
        idx = ng + np.arange(k)[:, None] * nf + np.arange(nf)
        return cov[:ng, :ng], cov[idx[:, :, None], idx[:, None, :]]


def finish(problem: MeasurementProblem, backend, outcome, *, method: str, priors: Priors,
           loss: str, loss_scale: float, raise_on_failure: bool,
           extra: dict | None = None) -> EstimationResult:
    """Covariance, result object and the optional ConvergenceError (shared with schur)."""
    state = outcome.state
    cov_g, cov_f = backend.covariance(state)
    g, f = unstack(state.x, backend.ng, backend.k, backend.nf)
    info = {
        "cost": state.cost,
        "cost_history": list(outcome.cost_history),
        "evaluations": outcome.evaluations,
        "final_step_sigma": outcome.final_step_sigma,
        "damping": outcome.damping,
        "loss": loss,
    }
    if loss != "linear":
        info["loss_scale"] = loss_scale
        info["weights"] = state.data["weights"]
    info.update(extra or {})
    residuals = None
    rw = state.data.get("r_white")
    if rw is not None:  # z - h at the estimate, already computed
        if problem._whiten_scalar is not None:
            residuals = rw / problem._whiten_scalar
        elif problem._whiten.ndim == 2:  # diagonal
            residuals = rw / problem._whiten
    res = build_result(problem, method=method, g=g, cov_g=cov_g,
                       f=f if backend.nf else None, cov_f=cov_f if backend.nf else None,
                       iterations=outcome.iterations, converged=outcome.converged,
                       status=outcome.status, message=outcome.message,
                       n_prior=priors.n_global, extra=info, residuals=residuals)
    if raise_on_failure and not outcome.converged:
        err = ConvergenceError(f"{method}: {outcome.message}")
        err.result = res
        raise err
    return res


def solve_batch(
    problem: MeasurementProblem,
    *,
    method: str = "gauss-newton",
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
    """Weighted least-squares estimate of all free parameters, dense normal equations.

    Parameters
    ----------
    problem : MeasurementProblem
    method : {"gauss-newton", "levenberg-marquardt", "newton", "quasi-newton"}
        See the module docstring.
    max_iterations : int
        Largest number of steps tried (a rejected Levenberg-Marquardt or Newton step
        counts as one).
    step_tolerance : float
        Converged when the undamped step (Gauss-Newton; Newton's for the Newton
        methods where the Hessian is positive definite) moves no parameter by more
        than ``step_tolerance`` times its conditional 1-sigma ``1/sqrt(N_jj)``
        (dimensionless, sigma units).
    cost_tolerance : float
        Converged when an accepted step changes the cost by at most
        ``cost_tolerance * cost`` (relative).
    initial_global : array_like, shape (n_free_global,), optional
        Start values of the free globals (default: the layout's values).
    initial_frame : array_like, shape (n_frames, n_free_frame), optional
        Start values of the frame parameters (default: the layout's values).
    raise_on_failure : bool
        Raise :class:`~alignest.errors.ConvergenceError` (with the result as its
        ``result`` attribute) instead of returning an unconverged result.
    loss : {"linear", "huber", "cauchy"}
        Robust loss on each row's whitened residual norm, solved by iteratively
        reweighted least squares (Gauss-Newton and Levenberg-Marquardt only).
    loss_scale : float
        Soft threshold ``s`` of the loss, in whitened units (sigma): rows with
        ``|r| <= s`` are not down-weighted by ``huber``.
    check : bool
        Check the data count and the observability first (see
        :func:`~alignest.estimation.checks.check_observability`).

    Returns
    -------
    EstimationResult
        ``status`` is ``"converged"``, ``"max-iterations"`` or ``"stalled"``; ``extra``
        holds ``cost`` (half the objective), ``cost_history``, ``evaluations``
        (linearisations), ``final_step_sigma`` (largest component of the last
        undamped step, sigma units), ``damping`` and ``loss`` (and ``weights``, the
        final IRLS weight of each row, with a robust loss).

    Raises
    ------
    InsufficientDataError, UnobservableError
        From the checks (``check=True``).
    InputError
        Bad arguments, or a non-finite prediction at the start.
    ConvergenceError
        With ``raise_on_failure=True`` when the tests were not met.
    """
    check_options(method, max_iterations, step_tolerance, cost_tolerance, loss, loss_scale,
                  METHODS)
    if method == "newton" and not problem.model.supports_second:
        raise InputError(f"method='newton' needs second derivatives, which "
                         f"{problem.model!r} does not provide; use 'quasi-newton'")
    priors = priors_of(problem)
    g0, f0 = start_values(problem, initial_global, initial_frame)
    check_data(problem, priors)
    x0 = stack(g0, f0)
    small = _SmallDenseBackend.applies(problem)
    backend = (_SmallDenseBackend if small else _DenseBackend)(problem, priors, method, loss,
                                                               loss_scale)
    state0 = None
    if small and method != "newton":
        # the first linearisation serves the observability check and the iteration (at
        # an undefined start it raises what the check's own linearisation would)
        state0 = backend.evaluate(x0, initial=True)
        if check and not information_full_rank(state0.data["N_check"]):
            check_observability(problem, g0, f0)  # the dense report decides and names
    elif check:
        check_observability(problem, g0, f0)
    outcome = iterate(backend, x0, method=method, max_iterations=max_iterations,
                      step_tolerance=step_tolerance, cost_tolerance=cost_tolerance,
                      state0=state0)
    return finish(problem, backend, outcome, method=method, priors=priors, loss=loss,
                  loss_scale=loss_scale, raise_on_failure=raise_on_failure)
