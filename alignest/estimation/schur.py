"""Global plus frame-specific parameters by Schur elimination of the frame blocks.

With the attitude estimated from the same data (Shuster & Lopes 1994, "The
measurement model": a mixture of global and frame-specific parameters), the
Gauss-Newton information matrix is an arrow: the globals ``g`` couple to every
frame, but frame ``k``'s parameters ``f_k`` only to its own rows. Per iteration
:func:`solve_schur` accumulates, for every frame,

    U_k = sum J_fk^T J_fk + P_k^-1     (frame prior, eq 41)
    W_k = sum J_g^T J_fk
    b_fk = sum J_fk^T r + P_k^-1 (m_k - f_k)

and ``V = sum J_g^T J_g`` (+ global prior information), ``b_g = sum J_g^T r`` (+ prior);
eliminates the frames, ``S = V - sum_k W_k U_k^-1 W_k^T``,
``c = b_g - sum_k W_k U_k^-1 b_fk``; solves ``S delta_g = c`` for the globals; and
back-substitutes ``delta_fk = U_k^-1 (b_fk - W_k^T delta_g)``. The covariance
follows from the same blocks: ``cov(g) = S^-1`` and
``cov(f_k) = U_k^-1 + U_k^-1 W_k^T S^-1 W_k U_k^-1``.

Cost and memory are linear in the number of frames. Rows are linearised and
accumulated a chunk of whole frames at a time (about ``chunk_rows`` rows, so the
per-star arrays stay in the CPU cache); within a chunk every operation is
vectorised over its frames (per-frame sums by one batched matrix product when the
frames have equal star counts, by ``np.add.reduceat`` otherwise), and the
eliminations are batched solves on ``(K, n_f, n_f)`` stacks: there is no Python
loop over frames.

The iteration (Gauss-Newton with step halving, or Levenberg-Marquardt damping
``U_k + mu diag(U_k)``, ``V + mu diag(V)``), the convergence tests, priors and robust
losses are those of :func:`~alignest.estimation.batch.solve_batch`, which solves the
same equations densely; the two agree to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import UnobservableError
from ._common import (
    Priors,
    linearize_checked,
    priors_of,
    report_nonfinite,
    row_weights,
    stack,
    start_values,
)
from ._iterate import State, check_options, iterate
from .batch import (
    DEFAULT_COST_TOLERANCE,
    DEFAULT_MAX_ITERATIONS,
    DEFAULT_STEP_TOLERANCE,
    finish,
)
from .checks import DENSE_LIMIT, check_blocks, check_data, check_observability
from .problem import MeasurementProblem
from .result import EstimationResult

__all__ = ["solve_schur", "DEFAULT_CHUNK_ROWS"]

#: rows linearised and accumulated per chunk (tuned on a 2-core Xeon, 2.5 MiB L2)
DEFAULT_CHUNK_ROWS = 4096


@dataclass
class _Chunk:
    rows: np.ndarray  # row indices, frame-sorted
    frames: np.ndarray  # frames with rows in this chunk
    starts: np.ndarray  # first scalar row of each of those frames within the chunk
    size: int | None  # rows per frame when all equal


def _plan(problem: MeasurementProblem, chunk_rows: int = DEFAULT_CHUNK_ROWS) -> list[_Chunk]:
    """Split the frame-sorted rows into chunks of whole frames (about chunk_rows rows)."""
    order, starts = problem._frame_order, problem._frame_starts
    k = problem.n_frames
    counts = np.diff(starts)
    first = starts[:-1] // max(int(chunk_rows), 1)
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(first)) + 1, [k]])
    no = problem.model.n_out
    plan = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        frames = np.arange(a, b)[counts[a:b] > 0]
        if not len(frames):
            continue
        c = counts[frames]
        size = int(c[0]) if np.all(c == c[0]) else None
        plan.append(_Chunk(rows=order[starts[a]:starts[b]], frames=frames,
                           starts=(starts[frames] - starts[a]) * no, size=size))
    return plan


@dataclass
class _Blocks:
    """Normal-equation blocks of one linearisation (priors included)."""

    U: np.ndarray  # (K, nf, nf)
    WT: np.ndarray  # (K, nf, ng): W_k^T
    bf: np.ndarray  # (K, nf)
    V: np.ndarray  # (ng, ng)
    bg: np.ndarray  # (ng,)
    cost: float
    weights: np.ndarray | None


def _accumulate(problem: MeasurementProblem, g, f, plan, priors: Priors, loss: str,
                scale: float, *, initial: bool = False) -> _Blocks:
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    no = problem.model.n_out
    q = nf + ng + 1
    U = np.zeros((k, nf, nf))
    WT = np.zeros((k, nf, ng))
    bf = np.zeros((k, nf))
    G = np.zeros((ng + 1, ng + 1))
    rowcost = 0.0
    weights = np.ones(problem.n_rows) if loss != "linear" else None
    for ch in plan:
        lin = linearize_checked(problem, g, f, ch.rows, initial=initial, check=False)
        rc, w = row_weights(lin.r, loss, scale)
        rc_sum = float(np.sum(rc))
        if not np.isfinite(rc_sum):  # a non-finite residual: name the rows
            report_nonfinite(problem, lin, initial=initial)
        rowcost += rc_sum
        n = len(ch.rows)
        a = lin.packed
        if a is None or a.shape != (n, no, q):
            a = np.concatenate([lin.jf, lin.jg, lin.r[:, :, None]], axis=2)
        if w is not None:
            weights[ch.rows] = w
            a = a * np.sqrt(w)[:, None, None]
        at = np.moveaxis(a, 0, -1)  # (no, q, n)
        if at.flags.c_contiguous:
            # component-major: every product reads contiguous rows. Columns that are
            # zero for a whole output (e.g. the b_ij for x', the a_ij for y') add
            # nothing and are left out of that output's products (exactly).
            blk = np.zeros((len(ch.frames), nf, q)) if nf else None
            for o in range(no):
                ag = at[o, nf:]
                nz = np.flatnonzero(np.any(ag, axis=1))
                if len(nz) == ng + 1:
                    G += ag @ ag.T  # [V b_g; b_g^T r^T r]
                    cols = None
                else:
                    sub = ag[nz]
                    G[nz[:, None], nz] += sub @ sub.T
                    cols = np.concatenate([np.arange(nf), nf + nz])
                if not nf:
                    continue
                ao = at[o] if cols is None else at[o][cols]
                if ch.size is not None:
                    kc = len(ch.frames)
                    a3 = ao.reshape(len(ao), kc, ch.size)
                    part = np.swapaxes(a3[:nf], 0, 1) @ np.moveaxis(a3, 0, -1)
                else:
                    outer = ao[:nf, None, :] * ao[None, :, :]
                    part = np.moveaxis(np.add.reduceat(outer, ch.starts // no, axis=2), -1, 0)
                if cols is None:
                    blk += part
                else:
                    blk[:, :, cols] += part
            if not nf:
                continue
        else:
            a2 = np.ascontiguousarray(a).reshape(n * no, q)
            ag = a2[:, nf:]
            G += ag.T @ ag  # [V b_g; b_g^T r^T r]
            if not nf:
                continue
            if ch.size is not None:
                a3 = a2.reshape(len(ch.frames), ch.size * no, q)
                blk = np.swapaxes(a3[:, :, :nf], 1, 2) @ a3  # (frames, nf, q)
            else:
                outer = a2[:, :nf, None] * a2[:, None, :]  # (n*no, nf, q)
                blk = np.add.reduceat(outer, ch.starts, axis=0)
        if not np.isfinite(blk.sum()):  # any non-finite derivative poisons these sums
            report_nonfinite(problem, lin, initial=initial)
        U[ch.frames] = blk[:, :, :nf]
        WT[ch.frames] = blk[:, :, nf:nf + ng]
        bf[ch.frames] = blk[:, :, -1]
    if not np.all(np.isfinite(G)):
        for ch in plan:  # find the rows (rare: only when something is wrong)
            report_nonfinite(problem, linearize_checked(problem, g, f, ch.rows, initial=initial,
                                                        check=False), initial=initial)
    V = G[:ng, :ng].copy()
    bg = G[:ng, ng].copy()
    if priors.n_global:
        V[priors.g_idx, priors.g_idx] += 1.0 / priors.g_sigma**2
        bg += priors.g_b(g)
    if priors.has_frame and nf:
        U += priors.f_info
        bf += priors.f_b(f)
    cost = 0.5 * (rowcost + priors.chi2(g, f if nf else None))
    return _Blocks(U, WT, bf, V, bg, cost, weights)


def _damped(m: np.ndarray, mu: float) -> np.ndarray:
    if not mu:
        return m
    out = m.copy()
    d = np.diagonal(out, axis1=-2, axis2=-1)
    idx = np.arange(m.shape[-1])
    out[..., idx, idx] = d * (1.0 + mu)
    return out


def _cholesky_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for stacks of symmetric positive definite ``a`` (K, m, m).

    ``b`` is (K, m, r). Raises ``numpy.linalg.LinAlgError`` unless every block is
    positive definite. Small blocks (m <= 6) use a Cholesky factorisation written
    out over the stack (a few vectorised operations per element of the factor);
    larger ones ``np.linalg.cholesky`` and ``np.linalg.solve``.
    """
    k, m, _ = a.shape
    if m > 6:
        np.linalg.cholesky(a)
        return np.linalg.solve(a, b)
    ell = np.zeros_like(a)
    for j in range(m):
        d = a[:, j, j] - np.einsum("ki,ki->k", ell[:, j, :j], ell[:, j, :j])
        if not np.all(d > 0.0):
            raise np.linalg.LinAlgError("a frame block is not positive definite")
        ell[:, j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            ell[:, i, j] = (a[:, i, j] - np.einsum("ki,ki->k", ell[:, i, :j], ell[:, j, :j])
                            ) / ell[:, j, j]
    y = np.empty_like(b)
    for i in range(m):  # forward: L y = b
        acc = b[:, i].copy()
        for j in range(i):
            acc -= ell[:, i, j, None] * y[:, j]
        y[:, i] = acc / ell[:, i, i, None]
    x = np.empty_like(b)
    for i in range(m - 1, -1, -1):  # back: L^T x = y
        acc = y[:, i].copy()
        for j in range(i + 1, m):
            acc -= ell[:, j, i, None] * x[:, j]
        x[:, i] = acc / ell[:, i, i, None]
    return x


def _eliminate(bl: _Blocks, mu: float):
    """Schur complement of the (damped) frame blocks.

    Returns ``(Y, z, S, c)``: ``Y = U^-1 W^T`` (K, nf, ng), ``z = U^-1 b_f``,
    ``S = V - sum W U^-1 W^T`` and ``c = b_g - sum W U^-1 b_f``.
    """
    k, nf, ng = bl.WT.shape
    ud = _damped(bl.U, mu)
    vd = _damped(bl.V, mu)
    if nf == 0:
        return np.zeros((k, 0, ng)), np.zeros((k, 0)), vd, bl.bg
    x = _cholesky_solve(ud, np.concatenate([bl.WT, bl.bf[:, :, None]], axis=2))
    Y, z = x[:, :, :ng], x[:, :, ng]
    wf = bl.WT.reshape(k * nf, ng)
    S = vd - wf.T @ Y.reshape(k * nf, ng)
    S = 0.5 * (S + S.T)
    c = bl.bg - wf.T @ z.ravel()
    return Y, z, S, c


class _SchurBackend:
    def __init__(self, problem: MeasurementProblem, priors: Priors, loss: str,
                 loss_scale: float, chunk_rows: int, check: bool):
        self.p, self.priors = problem, priors
        self.loss, self.scale = loss, loss_scale
        lay = problem.layout
        self.ng, self.nf, self.k = lay.n_free_global, lay.n_free_frame, problem.n_frames
        self.plan = _plan(problem, chunk_rows)
        self.check = check

    def evaluate(self, x, initial: bool = False) -> State:
        ng, nf, k = self.ng, self.nf, self.k
        g, f = x[:ng], x[ng:].reshape(k, nf)
        bl = _accumulate(self.p, g, f, self.plan, self.priors, self.loss, self.scale,
                         initial=initial)
        if initial and self.check:
            check_blocks(self.p, bl, g, f)
        diag = np.concatenate([np.diag(bl.V), np.diagonal(bl.U, axis1=1, axis2=2).ravel()])
        b = np.concatenate([bl.bg, bl.bf.ravel()])
        return State(x=np.array(x, dtype=float), cost=bl.cost, b=b, diag=diag,
                     data={"blocks": bl, "weights": bl.weights})

    def solve(self, state: State, mu: float, hessian: bool) -> np.ndarray:
        bl = state.data["blocks"]
        Y, z, S, c = _eliminate(bl, mu)
        if self.ng:
            dg = scipy.linalg.cho_solve(scipy.linalg.cho_factor(S, lower=True,
                                                                check_finite=False),
                                        c, check_finite=False)
        else:
            dg = np.zeros(0)
        df = z - Y @ dg
        return np.concatenate([dg, df.ravel()])

    def covariance(self, state: State):
        bl = state.data["blocks"]
        ng, nf, k = self.ng, self.nf, self.k
        try:
            Y, _, S, _ = _eliminate(bl, 0.0)
            s_inv = scipy.linalg.cho_solve(
                scipy.linalg.cho_factor(S, lower=True, check_finite=False), np.eye(ng),
                check_finite=False) if ng else np.zeros((0, 0))
        except np.linalg.LinAlgError:
            check_blocks(self.p, bl, *self._split(state.x))
            raise UnobservableError("the final information matrix is not positive definite "
                                    "(rank test inconclusive)") from None
        s_inv = 0.5 * (s_inv + s_inv.T)
        if not nf:
            return s_inv, np.zeros((k, 0, 0))
        u_inv = _cholesky_solve(bl.U, np.broadcast_to(np.eye(nf), bl.U.shape).copy())
        cov_f = u_inv + (Y @ s_inv) @ np.swapaxes(Y, 1, 2)
        cov_f = 0.5 * (cov_f + np.swapaxes(cov_f, 1, 2))
        return s_inv, cov_f

    def _split(self, x):
        return x[:self.ng], x[self.ng:].reshape(self.k, self.nf)


def solve_schur(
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
    chunk_rows: int = DEFAULT_CHUNK_ROWS,
) -> EstimationResult:
    """Estimate global and frame-specific parameters with the frames eliminated.

    Parameters
    ----------
    problem : MeasurementProblem
    method : {"gauss-newton", "levenberg-marquardt"}
        Gauss-Newton (with step halving) or Levenberg-Marquardt damping of the
        blocks, as in :func:`~alignest.estimation.batch.solve_batch`.
    max_iterations, step_tolerance, cost_tolerance, initial_global, initial_frame,
    raise_on_failure, loss, loss_scale, check
        As for :func:`~alignest.estimation.batch.solve_batch`. With ``check=True``
        small problems get the dense observability check; larger ones have the frame
        blocks and the reduced matrix rank-tested at the first linearisation.
    chunk_rows : int
        Rows linearised and accumulated at a time (whole frames; memory and cache
        only, the result does not depend on it).

    Returns
    -------
    EstimationResult
        ``covariance`` is ``S^-1`` (frames marginalised) and ``frame_covariance[k]``
        is ``U_k^-1 + U_k^-1 W_k^T S^-1 W_k U_k^-1``; ``method`` is ``"schur"`` plus the
        variant (``"schur-gauss-newton"``, ``"schur-levenberg-marquardt"``).
    """
    check_options(method, max_iterations, step_tolerance, cost_tolerance, loss, loss_scale,
                  ("gauss-newton", "levenberg-marquardt"))
    if isinstance(chunk_rows, bool) or not isinstance(chunk_rows, int | np.integer) \
            or chunk_rows < 1:
        from ..errors import InputError
        raise InputError(f"chunk_rows must be a positive integer, got {chunk_rows!r}")
    priors = priors_of(problem)
    g0, f0 = start_values(problem, initial_global, initial_frame)
    check_data(problem, priors)
    lay = problem.layout
    n_free = lay.n_free_global + problem.n_frames * lay.n_free_frame
    dense_check = check and n_free <= DENSE_LIMIT
    if dense_check:
        check_observability(problem, g0, f0)
    backend = _SchurBackend(problem, priors, loss, loss_scale, int(chunk_rows),
                            check and not dense_check)
    outcome = iterate(backend, stack(g0, f0), method=method, max_iterations=max_iterations,
                      step_tolerance=step_tolerance, cost_tolerance=cost_tolerance)
    return finish(problem, backend, outcome, method=f"schur-{method}", priors=priors,
                  loss=loss, loss_scale=loss_scale, raise_on_failure=raise_on_failure,
                  extra={"chunks": len(backend.plan)})
