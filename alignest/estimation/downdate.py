"""The one-at-a-time outlier rule predicted on the linearised problem, by downdating.

:func:`~alignest.estimation.robust.reject_outliers` removes the worst row while its
residual norm exceeds ``k x RMS`` and re-solves after every removal. Near a converged
estimate the re-solve after removing one row ``i`` is, to first order, one
Gauss-Newton step of the normal equations without that row: with ``N`` the
information matrix of the rows in use (whitened Jacobian ``J``, prior information
included) and the gradient ``J^T r`` zero at the estimate,

    delta = -(N - J_i^T J_i)^-1 J_i^T r_i,     r_j <- r_j - J_j delta  (every row j)

(the leave-one-out update of least squares). With frame parameters ``N`` is the
arrow matrix of :mod:`alignest.estimation.schur` and the downdate touches one frame
block: ``U_k -= J_fi^T J_fi``, ``W_k^T -= J_fi^T J_gi``, ``V -= J_gi^T J_gi``; the
reduced matrix ``S = V - sum_k W_k U_k^-1 W_k^T`` changes by that frame's term and
the row's own, so a removal costs ``O(n_g^3)`` for the globals plus one pass over
the residuals (``O(rows)``) -- no linearisation and no solve of the nonlinear
problem.

:func:`predict_rejections` runs the rule this way from a solution: the first
removal is the one the caller decided on the solution itself; every later one is a
prediction, returned with its *margin*, the distance (measurement units) by which
the prediction could be wrong before the decision changes: ``(e - k RMS) / (1 + k)``
(a residual error ``eta`` moves ``e`` by at most ``eta`` and ``RMS`` by at most
``eta``) and half the gap to the runner-up (which row is the worst). The caller
re-solves once on the predicted set, measures the actual prediction error and keeps
the decisions whose margin exceeds it with a safety factor.

A prediction stops early (the caller then decides the next row on a re-solve)
where the real solve could refuse: a removal that would leave fewer measurements
than free parameters, leave a frame fewer measurements than its parameters (no
frame prior), or make a frame block or the reduced matrix not clearly positive
definite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._common import priors_of
from .problem import MeasurementProblem

__all__ = ["PredictedRejection", "Prediction", "predict_rejections"]

#: a frame block or reduced matrix whose column-scaled eigenvalue ratio falls below
#: this stops a prediction (the real solve decides there)
CONDITION_FLOOR = 1e-8


@dataclass(frozen=True)
class PredictedRejection:
    """One step of the predicted rule.

    Attributes
    ----------
    index : int
        Row index in the problem the prediction started from.
    error, threshold, rms : float
        The row's residual norm, ``k x RMS`` and RMS before it was removed
        (measurement units); predictions except for the first step.
    n_rows : int
        Rows in use before the removal.
    margin : float
        How wrong the predicted residuals may be (measurement units) before this
        decision could change (``inf`` for the first, decided, step).
    """

    index: int
    error: float
    threshold: float
    rms: float
    n_rows: int
    margin: float


@dataclass(frozen=True)
class Prediction:
    """The predicted sequence and the state after each step.

    Attributes
    ----------
    steps : list of PredictedRejection
    states : list of (g, f)
        Predicted free globals and frame values after each step.
    residuals : ndarray, shape (n_rows - len(steps), n_out)
        Predicted residuals (measurement units) of the rows left, in order.
    """

    steps: list
    states: list
    residuals: np.ndarray


def _scaled_ok(a: np.ndarray) -> bool:
    """Whether the symmetric matrix is clearly positive definite after column scaling."""
    if not a.size:
        return True
    d = np.diagonal(a)
    if not np.all(d > 0):
        return False
    s = 1.0 / np.sqrt(d)
    lam = np.linalg.eigvalsh(a * s[:, None] * s[None, :])
    return bool(lam[0] > CONDITION_FLOOR * lam[-1])


class _Unwhiten:
    """``L`` of the problem's whitening (``e = L r``) applied to whitened rows."""

    def __init__(self, problem: MeasurementProblem):
        self.scalar = None if problem._whiten_scalar is None else 1.0 / problem._whiten_scalar
        w = problem._whiten
        self.diag = 1.0 / w if self.scalar is None and w.ndim == 2 else None
        self.full = np.linalg.inv(w) if self.scalar is None and w.ndim == 3 else None

    def __call__(self, r: np.ndarray, rows=slice(None)) -> np.ndarray:
        """``L r`` for whitened rows ``r`` (those of ``rows`` of the problem)."""
        if self.scalar is not None:
            return r * self.scalar
        if self.diag is not None:
            return r * self.diag[rows]
        return np.einsum("nij,nj->ni", self.full[rows], r)


def predict_rejections(problem: MeasurementProblem, g: np.ndarray, f: np.ndarray,
                       first: int, k: float, limit: int) -> Prediction:
    """Predict the rule's removals from the solution ``(g, f)`` of ``problem``.

    Parameters
    ----------
    problem : MeasurementProblem
        The rows in use (a least-squares problem, no robust loss).
    g, f : ndarray
        Its solution: free globals (n_g,) and frame values (n_frames, n_f).
    first : int
        The row the rule removes at this solution (decided by the caller).
    k : float
        Threshold factor.
    limit : int
        At most this many removals, ``first`` included (>= 1).

    Returns
    -------
    Prediction
        Starting with ``first``; it has only that step when even the first removal
        could be refused by a solve (too few measurements, a singular block).
    """
    from .schur import _plan

    lay = problem.layout
    ng, nf, kk = lay.n_free_global, lay.n_free_frame, problem.n_frames
    no = problem.model.n_out
    priors = priors_of(problem)
    g = np.array(g, dtype=float)
    f = np.array(f, dtype=float).reshape(kk, nf)
    frame = problem.frame
    unwhiten = _Unwhiten(problem)
    n = problem.n_rows
    jg = np.empty((n, no, ng))  # whitened Jacobians and residuals of every row
    jf = np.empty((n, no, nf))
    r = np.empty((n, no))
    V = np.zeros((ng, ng))
    bg = np.zeros(ng)
    U = np.zeros((kk, nf, nf))
    WT = np.zeros((kk, nf, ng))
    bf = np.zeros((kk, nf))
    for ch in _plan(problem):  # whole frames, a few thousand rows at a time (cache)
        lin = problem.linearize(g, f if nf else None, ch.rows)
        jg[ch.rows], jf[ch.rows], r[ch.rows] = lin.jg, lin.jf, lin.r
        m = len(ch.rows)
        packed = np.empty((m, no, nf + ng + 1))  # [jf | jg | r]
        packed[..., :nf], packed[..., nf:nf + ng], packed[..., -1] = lin.jf, lin.jg, lin.r
        gram = packed.reshape(m * no, -1).T @ packed.reshape(m * no, -1)
        V += gram[nf:nf + ng, nf:nf + ng]
        bg += gram[nf:nf + ng, -1]
        if nf:
            prod = packed[:, 0, :nf, None] * packed[:, 0, None, :]  # per row J_f^T [J | r]
            for o in range(1, no):
                prod += packed[:, o, :nf, None] * packed[:, o, None, :]
            sums = np.add.reduceat(prod, ch.starts // no, axis=0)  # per frame of the chunk
            U[ch.frames] = sums[..., :nf]
            WT[ch.frames] = sums[..., nf:nf + ng]
            bf[ch.frames] = sums[..., -1]
    # normal-equation blocks and gradient at the solution, priors included
    if priors.n_global:
        V[priors.g_idx, priors.g_idx] += 1.0 / priors.g_sigma**2
        bg += priors.g_b(g)
    if nf:
        if priors.has_frame:
            U = U + priors.f_info
            bf = bf + priors.f_b(f)
        try:
            Y = np.linalg.solve(U, WT)  # U^-1 W^T, (K, nf, ng)
            z = np.linalg.solve(U, bf[..., None])[..., 0]
        except np.linalg.LinAlgError:
            return Prediction([_first_step(first, n)], [(g, f)], np.empty((0, no)))
        S = V - np.einsum("kfi,kfj->ij", WT, Y)
    else:
        Y = None
        z = np.zeros((kk, 0))
        S = V.copy()
    S = 0.5 * (S + S.T)

    def solve_s(m, rhs):
        if not ng:
            return np.zeros(0)
        c = np.linalg.cholesky(m)
        return np.linalg.solve(c.T, np.linalg.solve(c, rhs))

    def apply(dg, df):
        delta = jg.reshape(n * no, ng) @ dg if ng else np.zeros(n * no)
        delta = delta.reshape(n, no)
        if nf:
            delta += np.einsum("noj,nj->no", jf, df[frame])
        r[...] -= delta

    # make the linear model exact at its own optimum (the solver stops within tolerance)
    try:
        dg = solve_s(S, bg - np.einsum("kfi,kf->i", WT, z) if nf else bg)
    except np.linalg.LinAlgError:
        return Prediction([_first_step(first, n)], [(g, f)], np.empty((0, no)))
    df = z - Y @ dg if nf else np.zeros((kk, 0))
    apply(dg, df)
    g, f = g + dg, f + df

    active = np.ones(n, dtype=bool)
    counts = problem.frame_counts().copy()
    n_prior = priors.n_global + (kk * nf if priors.has_frame else 0)
    n_free = ng + kk * nf
    steps, states = [], []
    i = int(first)
    step = _first_step(first, n)
    while True:
        # -- refuse what a solve would refuse --------------------------------------------
        kf = int(frame[i])
        if (int(active.sum()) - 1) * no + n_prior < n_free:
            break
        if nf and not priors.has_frame and (counts[kf] - 1) * no < nf:
            break
        ag, af, ri = jg[i], jf[i], r[i]
        if nf:
            u2 = U[kf] - af.T @ af
            if not _scaled_ok(u2):
                break
            wt2 = WT[kf] - af.T @ ag
            y2 = np.linalg.solve(u2, wt2)
            s2 = S - ag.T @ ag + WT[kf].T @ Y[kf] - wt2.T @ y2
        else:
            s2 = S - ag.T @ ag
        s2 = 0.5 * (s2 + s2.T)
        if ng and not _scaled_ok(s2):
            break
        # -- the leave-one-out step -------------------------------------------------------
        cg = -(ag.T @ ri)
        if nf:
            zf = np.linalg.solve(u2, -(af.T @ ri))
            dg = solve_s(s2, cg - wt2.T @ zf)
            U[kf], WT[kf], Y[kf] = u2, wt2, y2
            df = -(Y @ dg) if ng else np.zeros((kk, nf))
            df[kf] += zf
        else:
            dg = solve_s(s2, cg)
            df = np.zeros((kk, 0))
        S = s2
        V = V - ag.T @ ag
        apply(dg, df)
        g, f = g + dg, f + df
        active[i] = False
        counts[kf] -= 1
        steps.append(step)
        states.append((g.copy(), f.copy()))
        if len(steps) >= limit:
            break
        # -- the rule on the predicted residuals ------------------------------------------
        err = np.linalg.norm(unwhiten(r), axis=1)
        err_act = np.where(active, err, -np.inf)
        used = int(active.sum())
        rms = float(np.sqrt(np.sum(err[active] ** 2) / used))
        top2 = np.argpartition(err_act, -2)[-2:] if used >= 2 else np.array([i, i])
        worst = int(top2[np.argmax(err_act[top2])])
        runner = float(np.min(err_act[top2])) if used >= 2 else -np.inf
        thr = k * rms
        e = float(err[worst])
        if not e > thr:
            break
        margin = min((e - thr) / (1.0 + k), 0.5 * (e - runner))
        step = PredictedRejection(worst, e, thr, rms, used, margin)
        i = worst
    left = unwhiten(r[active], active)
    return Prediction(steps if steps else [_first_step(first, n)],
                      states if states else [(g, f)], left if steps else np.empty((0, no)))


def _first_step(first: int, n: int) -> PredictedRejection:
    return PredictedRejection(int(first), float("nan"), float("nan"), float("nan"), n,
                              float("inf"))
