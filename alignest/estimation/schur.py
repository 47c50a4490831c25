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
``cov(f_k) = U_k^-1 + U_k^-1 W_k^T S^-1 W_k U_k^-1``, with ``S^-1`` from
:func:`~alignest.estimation._iterate.information_inverse` as in the other backends: a
frame block or ``S`` that is not positive definite, or has lost every digit to
rounding, is a :class:`~alignest.estimation._iterate.SingularInformationError` naming
the free parameter (``'theta2 of frame 2'``, ``'b20'``).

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

from ..errors import BehindSensorError
from ._common import (
    Priors,
    linearize_checked,
    priors_of,
    report_nonfinite,
    row_weights,
    stack,
    start_values,
)
from ._iterate import (
    NonFinite,
    SingularInformationError,
    State,
    check_options,
    information_inverse,
    iterate,
    parameter_namer,
)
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
DEFAULT_CHUNK_ROWS = 8192


@dataclass
class _Chunk:
    rows: np.ndarray  # row indices, frame-sorted
    frames: np.ndarray  # frames with rows in this chunk
    starts: np.ndarray  # first scalar row of each of those frames within the chunk
    size: int | None  # rows per frame when all equal
    span: slice | None = None  # the rows as a slice, when consecutive


#: what the covariance's error messages call the matrix they invert
_FINAL_INFORMATION = "the final information matrix (frame parameters eliminated first)"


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
        rows = order[starts[a]:starts[b]]
        span = (slice(int(rows[0]), int(rows[-1]) + 1)
                if rows[-1] - rows[0] == len(rows) - 1 and np.all(np.diff(rows) == 1) else None)
        plan.append(_Chunk(rows=rows, frames=frames, starts=(starts[frames] - starts[a]) * no,
                           size=size, span=span))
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
    r: np.ndarray | None = None  # whitened residuals of every row


def _frame_columns(lay):
    """The full-parameter columns of the free frame parameters as a slice, when
    ``T_frame`` is a plain selection of consecutive parameters (else None)."""
    rows, coef, unit, extras, runs = lay._plan_frame
    if unit and not extras and len(runs) == 1 and runs[0][0] == 0:
        return slice(runs[0][1], runs[0][1] + runs[0][2])
    return None


def _pattern_runs(pattern: np.ndarray) -> list[list[slice]]:
    """For each output, the runs of consecutive structurally non-zero columns."""
    out = []
    for row in np.asarray(pattern, dtype=bool):
        cols = np.flatnonzero(row)
        runs, start = [], None
        for a, b in zip(cols, list(cols[1:]) + [None], strict=True):
            start = a if start is None else start
            if b is None or b != a + 1:
                runs.append(slice(int(start), int(a) + 1))
                start = None
        out.append(runs)
    return out


def _linearize_chunk(problem, g, f, rows, initial: bool):
    """``(lin, s)`` of ``problem._linearize_full_scaled`` (whitened but for a common factor
    ``s``), with model errors turned into NonFinite at trial points."""
    try:
        return problem._linearize_full_scaled(g, f, rows)
    except BehindSensorError as exc:
        if initial:
            raise BehindSensorError(f"at the initial estimate: {exc}") from exc
        raise NonFinite(f"model undefined at the trial point: {exc}") from None


def _accumulate(problem: MeasurementProblem, g, f, plan, priors: Priors, loss: str,
                scale: float, *, initial: bool = False) -> _Blocks:
    """Normal-equation blocks at ``(g, f)``, summed chunk by chunk.

    The sums are formed in the full parameter space of the model (``J_full``, the
    whitened Jacobian before the layout map) and mapped once at the end:
    ``V = T_g^T (sum J_full^T J_full) T_g``, ``b_g = T_g^T sum J_full^T r``,
    ``W_k^T = (sum_k J_fk^T J_full) T_g`` and ``U_k = (sum_k J_fk^T J_full) T_f``, with
    ``J_fk = J_full T_f`` the frame columns. This is exact (the map is linear) and
    saves mapping every row.
    """
    lay = problem.layout
    nf, k = lay.n_free_frame, problem.n_frames
    no, nq = problem.model.n_out, lay.n_full
    fsel = _frame_columns(lay)
    pattern = np.asarray(problem.model.param_pattern, dtype=bool)
    if problem._whiten.ndim == 3:  # a full covariance mixes the outputs when whitening
        pattern = np.broadcast_to(pattern.any(axis=0), pattern.shape)
    runs = _pattern_runs(pattern)  # per whitened output: structurally non-zero columns
    gjj = np.zeros((nq, nq))  # sum J^T J (full)
    gjr = np.zeros(nq)  # sum J^T r (full)
    bjf = np.zeros((k, nf, nq))  # per frame sum J_f^T J (full)
    bfr = np.zeros((k, nf))  # per frame sum J_f^T r
    rowcost = 0.0
    weights = np.ones(problem.n_rows) if loss != "linear" else None
    r_all = np.empty((problem.n_rows, no))  # whitened residuals, kept for the result
    s2 = 1.0
    for ch in plan:
        lf, s = _linearize_chunk(problem, g, f, ch.rows, initial)
        s2 = s * s  # whitening factor left out of the rows, applied to the sums below
        r, jac = lf.r, lf.jac
        rw = r * s if s != 1.0 else r  # whitened residuals
        if ch.span is not None:
            r_all[ch.span] = rw
        else:
            r_all[ch.rows] = rw
        if loss == "linear":
            rf = rw.reshape(-1)
            rc_sum, w = float(rf @ rf), None
        else:
            rc, w = row_weights(rw, loss, scale)
            rc_sum = float(np.sum(rc))
        if not np.isfinite(rc_sum):  # a non-finite residual: name the rows
            report_nonfinite(problem, linearize_checked(problem, g, f, ch.rows, check=False),
                             initial=initial)
        rowcost += rc_sum
        if w is not None:
            weights[ch.rows] = w
            sw = np.sqrt(w)
            r = r * sw[:, None]
            jac = jac * sw[:, None, None]
        jf = jac[..., fsel] if fsel is not None else jac @ lay.T_frame  # (n, no, nf)
        kc = len(ch.frames)
        at = np.moveaxis(jac, 0, -1)  # (no, nq, n)
        if not at.flags.c_contiguous:  # row-major model Jacobian: make it component-major
            at = np.ascontiguousarray(at)
        jft = np.moveaxis(jf, 0, -1)  # (no, nf, n)
        bj = np.zeros((kc, nf, nq))
        br = np.zeros((kc, nf))
        for o in range(no):
            ro, fo = r[:, o], jft[o]
            blocks = [(sl, at[o, sl]) for sl in runs[o]]  # the output's non-zero columns
            for i, (si, ji) in enumerate(blocks):
                gjj[si, si] += ji @ ji.T
                for sj, jj in blocks[i + 1:]:
                    c = ji @ jj.T
                    gjj[si, sj] += c
                    gjj[sj, si] += c.T
                gjr[si] += ji @ ro
            if not nf:
                continue
            if ch.size is not None:  # equal frames: one small product per frame
                f3 = np.swapaxes(fo.reshape(nf, kc, ch.size), 0, 1)  # (kc, nf, c)
                for si, ji in blocks:
                    bj[:, :, si] += f3 @ np.moveaxis(ji.reshape(-1, kc, ch.size), 0, -1)
                br += (f3 @ ro.reshape(kc, ch.size, 1))[:, :, 0]
            else:
                starts = ch.starts // no
                for si, ji in blocks:
                    bj[:, :, si] += np.moveaxis(np.add.reduceat(
                        fo[:, None, :] * ji[None, :, :], starts, axis=2), -1, 0)
                br += np.add.reduceat(fo * ro, starts, axis=1).T
        if nf and not np.isfinite(bj.sum() + br.sum()):  # non-finite values poison sums
            report_nonfinite(problem, linearize_checked(problem, g, f, ch.rows, check=False),
                             initial=initial)
        fr = ch.frames
        if fr[-1] - fr[0] == len(fr) - 1:  # consecutive frames: slice assignment
            bjf[fr[0]:fr[-1] + 1] = bj
            bfr[fr[0]:fr[-1] + 1] = br
        else:
            bjf[fr] = bj
            bfr[fr] = br
    if not (np.all(np.isfinite(gjj)) and np.all(np.isfinite(gjr))):
        for ch in plan:  # find the rows (rare: only when something is wrong)
            report_nonfinite(problem, linearize_checked(problem, g, f, ch.rows, check=False),
                             initial=initial)
    if s2 != 1.0:
        gjj *= s2
        gjr *= s2
        bjf *= s2
        bfr *= s2
    tg, tf = lay.T_global, lay.T_frame
    V = tg.T @ gjj @ tg
    V = 0.5 * (V + V.T)
    bg = tg.T @ gjr
    U = bjf @ tf
    U = 0.5 * (U + np.swapaxes(U, 1, 2))
    WT = bjf @ tg
    bf = bfr
    if priors.n_global:
        V[priors.g_idx, priors.g_idx] += 1.0 / priors.g_sigma**2
        bg += priors.g_b(g)
    if priors.has_frame and nf:
        U += priors.f_info
        bf = bf + priors.f_b(f)
    cost = 0.5 * (rowcost + priors.chi2(g, f if nf else None))
    return _Blocks(U, WT, bf, V, bg, cost, weights, r_all)


def _damped(m: np.ndarray, mu: float) -> np.ndarray:
    if not mu:
        return m
    out = m.copy()
    d = np.diagonal(out, axis1=-2, axis2=-1)
    idx = np.arange(m.shape[-1])
    out[..., idx, idx] = d * (1.0 + mu)
    return out


def _inverse3(a: np.ndarray) -> np.ndarray:
    """Inverses of symmetric 3x3 blocks (K, 3, 3) by cofactors (adjugate / determinant).

    Raises ``numpy.linalg.LinAlgError`` unless every block is positive definite
    (Sylvester: all leading principal minors positive).
    """
    a00, a01, a02 = a[:, 0, 0], a[:, 0, 1], a[:, 0, 2]
    a11, a12, a22 = a[:, 1, 1], a[:, 1, 2], a[:, 2, 2]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not (np.all(a00 > 0.0) and np.all(a00 * a11 - a01 * a01 > 0.0) and np.all(det > 0.0)):
        raise np.linalg.LinAlgError("a frame block is not positive definite")
    inv = np.empty_like(a)
    inv[:, 0, 0] = c00
    inv[:, 0, 1] = inv[:, 1, 0] = c01
    inv[:, 0, 2] = inv[:, 2, 0] = c02
    inv[:, 1, 1] = a00 * a22 - a02 * a02
    inv[:, 1, 2] = inv[:, 2, 1] = a01 * a02 - a00 * a12
    inv[:, 2, 2] = a00 * a11 - a01 * a01
    inv /= det[:, None, None]
    return inv


def _cholesky_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for stacks of symmetric positive definite ``a`` (K, m, m).

    ``b`` is (K, m, r). Raises ``numpy.linalg.LinAlgError`` unless every block is
    positive definite. 3x3 blocks (an attitude) use the cofactor inverse; other
    small blocks (m <= 6) a Cholesky factorisation written out over the stack (a
    few vectorised operations per element of the factor); larger ones
    ``np.linalg.cholesky`` and ``np.linalg.solve``.
    """
    k, m, _ = a.shape
    if m == 3:
        return _inverse3(a) @ b
    if m > 6:
        np.linalg.cholesky(a)
        return np.linalg.solve(a, b)
    ell = [[None] * m for _ in range(m)]  # lower factor, entries (K,) arrays
    for j in range(m):
        d = a[:, j, j].copy()
        for t in range(j):
            d -= ell[j][t] * ell[j][t]
        if not np.all(d > 0.0):
            raise np.linalg.LinAlgError("a frame block is not positive definite")
        ell[j][j] = np.sqrt(d)
        inv = 1.0 / ell[j][j]
        for i in range(j + 1, m):
            e = a[:, i, j].copy()
            for t in range(j):
                e -= ell[i][t] * ell[j][t]
            ell[i][j] = e * inv
    y = [None] * m
    for i in range(m):  # forward: L y = b
        acc = b[:, i].copy()
        for j in range(i):
            acc -= ell[i][j][:, None] * y[j]
        y[i] = acc / ell[i][i][:, None]
    x = np.empty_like(b)
    for i in range(m - 1, -1, -1):  # back: L^T x = y
        acc = y[i]
        for j in range(i + 1, m):
            acc -= ell[j][i][:, None] * x[:, j]
        x[:, i] = acc / ell[i][i][:, None]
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
                     data={"blocks": bl, "weights": bl.weights, "r_white": bl.r})

    def solve(self, state: State, mu: float, hessian: bool) -> np.ndarray:
        bl = state.data["blocks"]
        Y, z, S, c = _eliminate(bl, mu)
        if self.ng:
            fac = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
            dg = scipy.linalg.cho_solve(fac, c, check_finite=False)
        else:
            fac, dg = None, np.zeros(0)
        if not mu:
            state.data["elimination"] = (Y, S)  # reused by covariance()
        df = z - Y @ dg
        return np.concatenate([dg, df.ravel()])

    def covariance(self, state: State):
        """``(S^-1, cov_f)`` at ``state`` (module docstring), by
        :func:`~alignest.estimation._iterate.information_inverse` as the other backends.

        Raises
        ------
        SingularInformationError
            Naming the free parameter (``'a of frame 3'`` or a global's name) where a
            frame block ``U_k``, or then the reduced matrix ``S``, is not positive
            definite or has lost every digit to rounding. The frame parameters are
            eliminated first, so "the parameters before it" of a global are all the
            frames' and the globals before it; ``index`` is the parameter's position in
            the stacked ``x = (g, f_0, ..., f_{K-1})``.
        """
        bl = state.data["blocks"]
        nf, k = self.nf, self.k
        names = parameter_namer(self.p.layout, k)
        if "elimination" in state.data:
            Y, S = state.data["elimination"]
        else:
            try:
                Y, _, S, _ = _eliminate(bl, 0.0)
            except np.linalg.LinAlgError:
                raise self._frame_block_error(bl.U, names) from None
        s_inv = information_inverse(S, names, what=_FINAL_INFORMATION)
        if not nf:
            return s_inv, np.zeros((k, 0, 0))
        try:
            u_inv = _inverse3(bl.U) if nf == 3 else _cholesky_solve(
                bl.U, np.broadcast_to(np.eye(nf), bl.U.shape).copy())
        except np.linalg.LinAlgError:  # pragma: no cover - the elimination inverted them
            raise self._frame_block_error(bl.U, names) from None
        cov_f = u_inv + (Y @ s_inv) @ np.swapaxes(Y, 1, 2)
        cov_f = 0.5 * (cov_f + np.swapaxes(cov_f, 1, 2))
        return s_inv, cov_f

    def _frame_block_error(self, U: np.ndarray, names) -> SingularInformationError:
        """The error naming the first frame parameter whose block ``U_k`` (frames in
        order) is not positive definite (a Python loop over the frames: error path only)."""
        ng, nf = self.ng, self.nf
        for kk in range(U.shape[0]):
            offset = ng + kk * nf
            try:
                information_inverse(U[kk], lambda a, o=offset: names(o + a),
                                    what=_FINAL_INFORMATION)
            except SingularInformationError as exc:
                exc.index += offset
                return exc
        # the stacked solve refused a block that LAPACK factorises (rounding at the edge)
        return SingularInformationError(
            f"{_FINAL_INFORMATION} is not positive definite: a frame block is singular to "
            "working precision", ng)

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
        the blocks of the first linearisation are rank-tested
        (:func:`~alignest.estimation.checks.check_blocks`: the whole normal matrix of
        a small problem, else the frame blocks and the reduced matrix).
    chunk_rows : int
        Rows linearised and accumulated at a time (whole frames; memory and cache
        only, the result does not depend on it).

    Returns
    -------
    EstimationResult
        ``covariance`` is ``S^-1`` (frames marginalised) and ``frame_covariance[k]``
        is ``U_k^-1 + U_k^-1 W_k^T S^-1 W_k U_k^-1``; ``method`` is ``"schur"`` plus the
        variant (``"schur-gauss-newton"``, ``"schur-levenberg-marquardt"``). Without a
        robust loss ``extra["normal_equations"]`` holds the blocks at the estimate,
        ``{"U", "WT", "V", "bg", "bf"}`` (whitened, priors included; ``bg``, ``bf`` the
        gradient ``J^T r``), which :func:`~alignest.estimation.robust.reject_outliers`
        reuses.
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
    # the observability check tests the blocks of the first linearisation (shared with
    # the iteration); with a robust loss those are weighted, so small problems, whose
    # check names every parameter, are checked on the unweighted rows first
    separate = check and loss != "linear" and problem.n_free <= DENSE_LIMIT
    if separate:
        check_observability(problem, g0, f0)
    backend = _SchurBackend(problem, priors, loss, loss_scale, int(chunk_rows),
                            check and not separate)
    outcome = iterate(backend, stack(g0, f0), method=method, max_iterations=max_iterations,
                      step_tolerance=step_tolerance, cost_tolerance=cost_tolerance)
    extra = {"chunks": len(backend.plan)}
    if loss == "linear":  # the blocks at the estimate (reused by outlier rejection)
        bl = outcome.state.data["blocks"]
        extra["normal_equations"] = {"U": bl.U, "WT": bl.WT, "V": bl.V, "bg": bl.bg,
                                     "bf": bl.bf}
    return finish(problem, backend, outcome, method=f"schur-{method}", priors=priors,
                  loss=loss, loss_scale=loss_scale, raise_on_failure=raise_on_failure,
                  extra=extra)
