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
prediction, returned with its *gaps* (measurement units): ``above = e - k RMS`` (is
the row over the threshold?), ``ahead`` (how far it leads the runner-up among the
followed rows) and ``ahead_rest`` (how far it leads the largest residual of the rows
not followed). The caller re-solves once on the predicted set, measures how wrong
the prediction was -- ``eta`` on the followed rows, ``eta_rest`` on the others, and
the error of the predicted RMS -- and keeps the decisions whose gaps exceed those
errors with a safety factor (:func:`~alignest.estimation.robust.reject_outliers`).

Two ways to follow the residuals, the same algebra:

* *tracked* (one sigma for every row and axis, no priors, at least
  ``TRACKED_MIN_ROWS`` rows -- the large star lists): only the rows that can matter
  are followed: every row within ``TRACK_FRACTION`` of the threshold, and, whole, every
  frame that loses a row (a removal moves the other rows of its frame).
  The sum of squares of all rows follows exactly from the leave-one-out identity
  ``SS' = SS - |r_i|^2 - delta^T b'`` (``b' = -J_i^T r_i``, the gradient without the
  row), and the normal equations come from the solver (``extra["normal_equations"]``
  of :func:`~alignest.estimation.schur.solve_schur`) or one accumulation: no
  linearisation of the other rows at all. The largest residual of an untracked row
  (its value at the solution) stands for the runner-up among them.
* *full* (smaller problems, per-row or correlated noise, priors): every row is
  linearised once and every residual updated at each removal (``O(rows)``).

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

__all__ = ["PredictedRejection", "Prediction", "predict_rejections", "TRACK_FRACTION",
           "TRACKED_MIN_ROWS"]

#: rows whose residual at the solution is at least this fraction of the threshold are
#: followed step by step (tracked path); the others cannot reach the threshold within
#: a batch unless their frame loses a row (then the whole frame is followed)
TRACK_FRACTION = 0.7

#: the frames of rows at least this fraction of the threshold are followed whole from
#: the start (their rows are the likely removals), others from their first removal on
LIKELY_FRACTION = 0.95

#: the tracked path serves problems of at least this many rows (below it following
#: every row costs little, and the rows not followed would drift, relative to the
#: threshold, enough to cut batches short)
TRACKED_MIN_ROWS = 20_000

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
    above : float
        ``error - threshold`` (``inf`` for the first, decided, step).
    ahead : float
        ``error`` minus the runner-up's among the followed rows (``inf``: decided).
    ahead_rest : float
        ``error`` minus the largest residual of the rows not followed (``inf`` when
        every row is followed, or decided).
    """

    index: int
    error: float
    threshold: float
    rms: float
    n_rows: int
    above: float
    ahead: float
    ahead_rest: float


@dataclass(frozen=True)
class Prediction:
    """The predicted sequence and the state after each step.

    Attributes
    ----------
    steps : list of PredictedRejection
    states : list of (g, f)
        Predicted free globals and frame values after each step.
    residuals : ndarray, shape (n_rows - len(steps), n_out)
        Predicted residuals (measurement units) of the rows left, in order (the rows
        not followed at their value at the solution).
    followed : ndarray of bool, shape (n_rows - len(steps),)
        Which of them were followed step by step.
    rms : float
        The predicted RMS after the last step (measurement units).
    """

    steps: list
    states: list
    residuals: np.ndarray
    followed: np.ndarray
    rms: float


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


class _Arrow:
    """The normal equations in Schur form (module :mod:`~alignest.estimation.schur`),
    downdated one row at a time: ``U`` (K, nf, nf), ``WT`` (K, nf, ng), ``Y = U^-1 W^T``,
    ``S = V - sum_k W_k Y_k``."""

    def __init__(self, U, WT, V):
        self.ng, self.nf = V.shape[0], U.shape[-1]
        self.U, self.WT = np.array(U, dtype=float), np.array(WT, dtype=float)
        if self.nf:
            from .schur import _cholesky_solve  # batched SPD solves (3x3: cofactors)

            self._solve = _cholesky_solve
            self.Y = _cholesky_solve(self.U, self.WT)  # LinAlgError: not positive definite
            S = V - np.einsum("kfi,kfj->ij", self.WT, self.Y)
        else:
            self.Y = np.zeros(self.WT.shape)
            S = np.array(V, dtype=float)
        self.S = 0.5 * (S + S.T)

    def solve_s(self, s: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        if not self.ng:
            return np.zeros(0)
        c = np.linalg.cholesky(s)
        return np.linalg.solve(c.T, np.linalg.solve(c, rhs))

    def step(self, bg: np.ndarray, bf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``delta = N^-1 b`` for a gradient ``b = (bg, bf)``: ``(dg, df)`` (K, nf)."""
        if not self.nf:
            return self.solve_s(self.S, bg), np.zeros((len(self.U), 0))
        z = self._solve(self.U, np.asarray(bf, dtype=float)[..., None])[..., 0]
        dg = self.solve_s(self.S, bg - np.einsum("kfi,kf->i", self.WT, z))
        return dg, z - self.Y @ dg

    def remove(self, ag: np.ndarray, af: np.ndarray, ri: np.ndarray, kf: int):
        """Downdate by one row of frame ``kf`` (whitened ``J_g``, ``J_f``, residual) and
        take its leave-one-out step. Returns ``(dg, zf, y_old)`` -- the change of the
        globals, frame ``kf``'s own change beyond ``-Y_k dg`` and that frame's ``Y``
        before the removal -- or None (a block would not be clearly positive definite).
        Every frame's change is then ``-Y_j dg`` (new ``Y``), plus ``zf`` for ``kf``."""
        cg = -(ag.T @ ri)
        if self.nf:
            u2 = self.U[kf] - af.T @ af
            if not _scaled_ok(u2):
                return None
            wt2 = self.WT[kf] - af.T @ ag
            y2 = np.linalg.solve(u2, wt2)
            s2 = self.S - ag.T @ ag + self.WT[kf].T @ self.Y[kf] - wt2.T @ y2
        else:
            s2 = self.S - ag.T @ ag
        s2 = 0.5 * (s2 + s2.T)
        if self.ng and not _scaled_ok(s2):
            return None
        if self.nf:
            zf = np.linalg.solve(u2, -(af.T @ ri))
            dg = self.solve_s(s2, cg - wt2.T @ zf)
            y_old = self.Y[kf].copy()
            self.U[kf], self.WT[kf], self.Y[kf] = u2, wt2, y2
        else:
            zf, y_old = np.zeros(0), None
            dg = self.solve_s(s2, cg)
        self.S = s2
        return dg, zf, y_old


def predict_rejections(problem: MeasurementProblem, g: np.ndarray, f: np.ndarray,
                       first: int, k: float, limit: int, *,
                       residuals: np.ndarray | None = None,
                       normal_equations: dict | None = None) -> Prediction:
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
    residuals : ndarray, shape (n_rows, n_out), optional
        ``z - h`` at the solution (measurement units); needed for the tracked path.
    normal_equations : dict, optional
        ``U, WT, V, bg, bf`` at the solution (whitened, priors included), as
        :func:`~alignest.estimation.schur.solve_schur` leaves them in ``extra``.

    Returns
    -------
    Prediction
        Starting with ``first``; it has only that step when even the first removal
        could be refused by a solve (too few measurements, a singular block).
    """
    priors = priors_of(problem)
    g = np.array(g, dtype=float)
    f = np.array(f, dtype=float).reshape(problem.n_frames, problem.layout.n_free_frame)
    try:
        if (residuals is not None and problem._whiten_scalar is not None
                and not priors.n_global and not priors.has_frame
                and problem.n_rows >= TRACKED_MIN_ROWS):
            return _tracked(problem, priors, g, f, first, k, limit,
                            np.asarray(residuals, dtype=float), normal_equations)
        return _full(problem, priors, g, f, first, k, limit)
    except np.linalg.LinAlgError:  # a block not positive definite: no prediction
        return _nothing(first, problem.n_rows, g, f, problem.model.n_out)


class _Rule:
    """The bookkeeping shared by both paths: counts, the refusals, the steps."""

    def __init__(self, problem, priors, first: int, limit: int):
        lay = problem.layout
        self.no, self.nf = problem.model.n_out, lay.n_free_frame
        self.used = problem.n_rows
        self.counts = problem.frame_counts().copy()
        self.n_prior = priors.n_global + (problem.n_frames * self.nf if priors.has_frame
                                          else 0)
        self.n_free = lay.n_free_global + problem.n_frames * self.nf
        self.frame_prior = priors.has_frame
        self.limit = limit
        self.steps: list = []
        self.states: list = []
        self.step = _first_step(first, problem.n_rows)
        self.rms = float("nan")

    def refused(self, kf: int) -> bool:
        """Whether a solve would refuse the next removal (too few measurements)."""
        return ((self.used - 1) * self.no + self.n_prior < self.n_free
                or (self.nf and not self.frame_prior
                    and (self.counts[kf] - 1) * self.no < self.nf))

    def done(self, kf: int, g, f) -> bool:
        """Record the removal; whether the limit is reached."""
        self.used -= 1
        self.counts[kf] -= 1
        self.steps.append(self.step)
        self.states.append((g.copy(), f.copy()))
        return len(self.steps) >= self.limit

    def next(self, worst: int, e: float, runner: float, rest: float, rms: float,
             k: float) -> bool:
        """The rule on the predicted residuals; whether it rejects ``worst`` (``runner``:
        the runner-up among the followed rows, ``rest`` the largest of the others)."""
        self.rms = rms
        thr = k * rms
        if not e > thr:
            return False
        self.step = PredictedRejection(worst, e, thr, rms, self.used, e - thr, e - runner,
                                       e - rest)
        return True

    def result(self, left: np.ndarray, followed: np.ndarray, g, f, first: int,
               n: int) -> Prediction:
        if not self.steps:
            return _nothing(first, n, g, f, self.no)
        return Prediction(self.steps, self.states, left, followed, self.rms)


def _full(problem, priors, g, f, first, k, limit) -> Prediction:
    """Every row linearised once and every residual updated at each removal."""
    from .schur import _plan

    lay = problem.layout
    ng, nf, kk = lay.n_free_global, lay.n_free_frame, problem.n_frames
    no, n = problem.model.n_out, problem.n_rows
    frame = problem.frame
    unwhiten = _Unwhiten(problem)
    # per row: the whitened frame Jacobian J_f, the residual r and the *reduced* global
    # Jacobian Jr = J_g - J_f Y_k (Y_k = U_k^-1 W_k^T of the row's frame), with which a
    # change dg of the globals and dz of frame k's own part moves every residual by
    # -(Jr dg) - [row in frame k] J_f dz: one matrix-vector product per removal. Stored
    # component-major (output, column, row), rows contiguous.
    jr = np.empty((no, ng, n))
    jf = np.empty((no, nf, n))
    r = np.empty((no, n))
    V = np.zeros((ng, ng))
    bg = np.zeros(ng)
    U = np.zeros((kk, nf, nf))
    WT = np.zeros((kk, nf, ng))
    bf = np.zeros((kk, nf))
    Y = np.zeros((kk, nf, ng))
    order, starts = problem._frame_order, problem._frame_starts
    fb = priors.f_b(f) if nf and priors.has_frame else None
    for ch in _plan(problem):  # whole frames, a few thousand rows at a time (cache)
        lin = problem.linearize(g, f if nf else None, ch.rows)
        cm = np.ascontiguousarray(np.moveaxis(lin.packed, 0, -1))  # (no, q, m): [jf|jg|r]
        at = ch.span if ch.span is not None else ch.rows
        jr[:, :, at], r[:, at] = cm[:, nf:nf + ng], cm[:, -1]
        for o in range(no):
            a = cm[o]
            V += a[nf:nf + ng] @ a[nf:nf + ng].T
            bg += a[nf:nf + ng] @ a[-1]
        if not nf:
            continue
        jf[:, :, at] = cm[:, :nf]
        cut = ch.starts // no  # first row of each frame in the chunk
        sums = 0.0
        for o in range(no):  # per frame: J_f^T [J_f | J_g | r]
            a = cm[o]
            sums = sums + np.add.reduceat(a[:nf, None, :] * a[None, :, :], cut, axis=2)
        sums = np.moveaxis(sums, -1, 0)  # (frames, nf, q)
        fr = ch.frames
        U[fr], WT[fr], bf[fr] = sums[..., :nf], sums[..., nf:nf + ng], sums[..., -1]
        if priors.has_frame:
            U[fr] += priors.f_info[fr]
            bf[fr] += fb[fr]
        Y[fr] = np.linalg.solve(U[fr], WT[fr])  # complete: chunks hold whole frames
        size = np.diff(np.append(cut, len(ch.rows)))
        yr = np.repeat(Y[fr], size, axis=0)  # (m, nf, ng): each row's frame's Y
        jr[:, :, at] -= np.einsum("ojm,mji->oim", cm[:, :nf], yr)
    if priors.n_global:
        V[priors.g_idx, priors.g_idx] += 1.0 / priors.g_sigma**2
        bg += priors.g_b(g)
    arrow = _Arrow(U, WT, V)
    # make the linear model exact at its own optimum (the solver stops within tolerance)
    dg, df = arrow.step(bg, bf)
    r -= np.einsum("i,oin->on", dg, jr)
    if nf:
        r -= np.einsum("ojn,nj->on", jf, (df + Y @ dg)[frame])  # the frames' own parts
    g, f = g + dg, f + df

    rule = _Rule(problem, priors, first, limit)
    active = np.ones(n, dtype=bool)
    removed: list[int] = []
    i = int(first)
    while True:
        kf = int(frame[i])
        if rule.refused(kf):
            break
        af, ri = jf[:, :, i], r[:, i].copy()
        ag = jr[:, :, i] + af @ arrow.Y[kf] if nf else jr[:, :, i].copy()  # J_g of the row
        out = arrow.remove(ag, af, ri, kf)
        if out is None:
            break
        dg, zf, y_old = out
        if nf:
            rows_k = order[starts[kf]:starts[kf + 1]]  # frame k: the new Y_k in its Jr
            jfk = jf[:, :, rows_k]
            jr[:, :, rows_k] += np.einsum("ojm,ji->oim", jfk, y_old - arrow.Y[kf])
            f = f - arrow.Y @ dg
            f[kf] += zf
            r[:, rows_k] -= np.einsum("ojm,j->om", jfk, zf)
        for o in range(no):
            r[o] -= dg @ jr[o]
        g = g + dg
        active[i] = False
        removed.append(i)
        if rule.done(kf, g, f):
            break
        ew = unwhiten(r.T)
        e2 = np.einsum("no,no->n", ew, ew)
        e2[removed] = -1.0
        rms = float(np.sqrt(np.sum(e2[active]) / rule.used))
        top2 = np.argpartition(e2, -2)[-2:] if rule.used >= 2 else np.array([i, i])
        worst = int(top2[np.argmax(e2[top2])])
        runner = float(np.sqrt(max(float(np.min(e2[top2])), 0.0))) if rule.used >= 2 \
            else -np.inf
        if not rule.next(worst, float(np.sqrt(e2[worst])), runner, -np.inf, rms, k):
            break
        i = worst
    left = unwhiten(r.T[active], active)
    rule.rms = float(np.sqrt(np.sum(left * left) / max(rule.used, 1)))  # after the last step
    return rule.result(left, np.ones(rule.used, dtype=bool), g, f, first, n)


def _tracked(problem, priors, g, f, first, k, limit, e0, normal_equations) -> Prediction:
    """One sigma for all rows, no priors: only the rows that can matter are followed;
    the sum of squares by the leave-one-out identity (module docstring)."""
    from .schur import _accumulate, _plan

    lay = problem.layout
    ng, nf = lay.n_free_global, lay.n_free_frame
    no, n = problem.model.n_out, problem.n_rows
    ws = problem._whiten_scalar  # r = ws * e
    frame = problem.frame
    order, starts = problem._frame_order, problem._frame_starts
    ne = normal_equations
    if ne is None:
        bl = _accumulate(problem, g, f, _plan(problem), priors, "linear", 1.0)
        ne = {"U": bl.U, "WT": bl.WT, "V": bl.V, "bg": bl.bg, "bf": bl.bf}
    arrow = _Arrow(ne["U"], ne["WT"], ne["V"])
    err0 = np.linalg.norm(e0, axis=1)
    ss = float(np.sum(e0 * e0)) * ws * ws  # whitened sum of squares of the rows
    # polish: the linear model's optimum (its gradient is zero from here on)
    dg, df = arrow.step(np.asarray(ne["bg"], dtype=float), np.asarray(ne["bf"], dtype=float))
    ss -= float(dg @ ne["bg"] + np.sum(df * ne["bf"]))
    g_tot, f_tot = dg.copy(), df.copy()  # the change since the solution (g, f)
    g, f = g + dg, f + df
    thr0 = k * float(np.sqrt(np.sum(e0 * e0) / n))
    candidates = np.union1d(np.flatnonzero(err0 >= TRACK_FRACTION * thr0), [first])
    whole = np.zeros(problem.n_frames, dtype=bool)  # frames followed completely
    tracked = candidates
    if nf:  # a removal moves its frame's other rows: the frames of the rows likely to go
        likely = np.union1d(np.flatnonzero(err0 > LIKELY_FRACTION * thr0), [first])
        whole[frame[likely]] = True  # (others are followed when they lose a row)
        tracked = np.union1d(candidates, np.flatnonzero(whole[frame]))
    rest = np.ones(n, dtype=bool)
    rest[tracked] = False
    untracked_max = float(np.max(err0[rest])) if rest.any() else -np.inf
    # the followed rows: J_g, J_f at the solution and the residual now (whitened)
    rows = np.empty(0, dtype=np.intp)
    jg = np.empty((0, no, ng))
    jf = np.empty((0, no, nf))
    r = np.empty((0, no))
    pos: dict[int, int] = {}

    def follow(new_rows: np.ndarray):
        nonlocal rows, jg, jf, r
        new_rows = np.setdiff1d(new_rows, rows)
        if not new_rows.size:
            return
        lin = problem.linearize(g - g_tot, (f - f_tot) if nf else None, new_rows)
        fr = frame[new_rows]
        rn = lin.r - np.einsum("noi,i->no", lin.jg, g_tot)
        if nf:
            rn -= np.einsum("noj,nj->no", lin.jf, f_tot[fr])
        for j, row in enumerate(new_rows.tolist(), start=len(rows)):
            pos[row] = j
        rows = np.concatenate([rows, new_rows])
        jg = np.concatenate([jg, lin.jg])
        jf = np.concatenate([jf, lin.jf])
        r = np.concatenate([r, rn])

    follow(tracked)
    rule = _Rule(problem, priors, first, limit)
    removed = set()
    i = int(first)
    while True:
        kf = int(frame[i])
        if rule.refused(kf):
            break
        if nf and not whole[kf]:  # the frame loses a row: follow all of it
            follow(order[starts[kf]:starts[kf + 1]])
            whole[kf] = True
        j = pos[i]
        ag, af, ri = jg[j], jf[j], r[j].copy()
        out = arrow.remove(ag, af, ri, kf)
        if out is None:
            break
        dg, zf, _ = out
        if nf:
            dfs = -(arrow.Y @ dg)
            dfs[kf] += zf
            ss -= float(ri @ ri) + float(-(ag.T @ ri) @ dg + -(af.T @ ri) @ dfs[kf])
        else:
            dfs = np.zeros((len(f), 0))
            ss -= float(ri @ ri) + float(-(ag.T @ ri) @ dg)
        r -= np.einsum("noi,i->no", jg, dg)
        if nf:
            r -= np.einsum("noj,nj->no", jf, dfs[frame[rows]])
        g, f = g + dg, f + dfs
        g_tot, f_tot = g_tot + dg, f_tot + dfs
        removed.add(i)
        if rule.done(kf, g, f):
            break
        e = np.linalg.norm(r, axis=1) / ws
        if removed:
            e[[pos[q] for q in removed]] = -1.0
        rms = float(np.sqrt(max(ss, 0.0) / rule.used)) / ws
        top2 = np.argpartition(e, -2)[-2:] if len(e) >= 2 else np.array([0, 0])
        wj = int(top2[np.argmax(e[top2])])
        runner = float(np.min(e[top2])) if len(e) >= 2 else -np.inf
        if not rule.next(int(rows[wj]), float(e[wj]), runner, untracked_max, rms, k):
            break
        i = int(rows[wj])
    rule.rms = float(np.sqrt(max(ss, 0.0) / max(rule.used, 1))) / ws  # after the last step
    left = np.array(e0)  # untracked rows: their residual at the solution
    left[rows] = r / ws
    followed = np.zeros(n, dtype=bool)
    followed[rows] = True
    keep = np.ones(n, dtype=bool)
    keep[list(removed)] = False
    return rule.result(left[keep], followed[keep], g, f, first, n)


def _first_step(first: int, n: int) -> PredictedRejection:
    nan, inf = float("nan"), float("inf")
    return PredictedRejection(int(first), nan, nan, nan, n, inf, inf, inf)


def _nothing(first: int, n: int, g, f, no: int) -> Prediction:
    """Only the decided first step (no prediction)."""
    return Prediction([_first_step(first, n)], [(g, f)], np.empty((0, no)),
                      np.zeros(0, dtype=bool), float("nan"))
