"""Alternating ("team-by-team") estimation and its random walk (Shuster & Lopes 1994, eqs 61-65).

In normal operations (the paper's **Method 1**) the flight-operations team
estimates the attitude and alignment with the distortion held at the latest
values it received, and the instrument team estimates the distortion with the
alignment held at the latest values it received; each uses its own frames, and
the two communicate only the estimates. **Method 2** is the same with the
distortion constrained by eq 26 (``a00 = b00 = a01 - b10 = 0``); **Method 3**
estimates everything together (a batch solve, not this module).

:func:`estimate_alternating` runs any such scheme on a
:class:`~alignest.estimation.problem.MeasurementProblem`:

* **groups** of parameters, each a list of free parameter names or one of the
  words ``"theta"`` (``theta1, theta2, ...``) and ``"distortion"`` (the
  polynomial coefficients ``a_ij, b_ij`` and radial ``K1, K2, ...``);
* a **schedule**: which group each step updates, from which frames. The
  default is the paper's: step ``k = 1, 2, ...`` uses frame ``k`` (problem frame
  index ``k - 1``) and updates group ``(k - 1) mod n_groups``, so with
  ``("theta", "distortion")`` odd frames update theta (eq 62) and even frames
  the distortion (eq 63);
* the **constraint set** is the problem's :class:`~alignest.params.Layout`: the
  groups hold its free parameters; fixed and tied parameters stay so (a tied
  parameter follows the parameters it is tied to). Method 1 is the ``full``
  set, Method 2 ``shuster-lopes``.

Each step builds the sub-problem of its frames with a sub-layout in which every
free parameter outside the active group is **fixed at its latest estimate**, and
solves it with ``solver`` (default
:func:`alignest.estimation.batch.solve_batch`, imported when first needed; any
callable ``solver(problem, **solver_options) -> EstimationResult`` will do). A
team does not carry its own previous estimate forward as a prior: each step is
a fresh estimate from that step's frames, exactly as eqs 62-63.

The result records, after every step, the latest estimate of every parameter
and the covariance each team *reports* for its own parameters. When the groups
are redundant (Method 1) the estimates random-walk while the reported
covariance stays that of a single-frame estimate: the scheme is inconsistent by
design, since no team's covariance accounts for the error in the values it was
told to hold fixed. :func:`random_walk_covariance` is the paper's model of this
(eq 61: two fully redundant parameters), and :func:`simulate_random_walk` its
Monte Carlo.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import AlignestError, InputError
from ..geometry.monomials import parse_coefficient_name
from ..params import Layout
from .problem import MeasurementProblem
from .result import EstimationResult

__all__ = [
    "Step",
    "AlternatingResult",
    "estimate_alternating",
    "alternating_schedule",
    "resolve_group",
    "random_walk_covariance",
    "RandomWalkSimulation",
    "simulate_random_walk",
    "GROUP_WORDS",
]

Solver = Callable[..., EstimationResult]
GroupSpec = str | Sequence[str]

GROUP_WORDS = ("theta", "distortion")
_THETA = re.compile(r"theta\d+$")
_RADIAL = re.compile(r"K\d+$")


def _is_distortion(name: str) -> bool:
    return parse_coefficient_name(name) is not None or bool(_RADIAL.match(name))


@dataclass(frozen=True)
class Step:
    """One step of an alternating schedule.

    Attributes
    ----------
    group : int
        Index of the group updated at this step.
    frames : tuple of int
        Problem frame indices (0-based) whose rows the step uses.
    """

    group: int
    frames: tuple[int, ...]


#: a schedule item: a group (index or label) using the step's own frame,
#: ``(group, frames)``, or a Step
ScheduleItem = int | str | tuple | Step


def alternating_schedule(n_frames: int, n_groups: int = 2) -> tuple[Step, ...]:
    """The paper's schedule: step ``k`` (1-based) uses frame ``k`` and group ``(k-1) mod n_groups``.

    Parameters
    ----------
    n_frames : int
        Number of frames (= steps).
    n_groups : int
        Number of groups (2: theta at odd steps, distortion at even steps).

    Returns
    -------
    tuple of Step
        ``Step(group=(k - 1) % n_groups, frames=(k - 1,))`` for ``k = 1..n_frames``
        (frame indices are the problem's 0-based ones).
    """
    if n_frames < 1 or n_groups < 1:
        raise InputError(f"need n_frames >= 1 and n_groups >= 1, got {n_frames}, {n_groups}")
    return tuple(Step(k % n_groups, (k,)) for k in range(n_frames))


def resolve_group(spec: GroupSpec, layout: Layout) -> tuple[str, ...]:
    """Free parameter names of a group specification, in layout order.

    Parameters
    ----------
    spec : str or sequence of str
        ``"theta"``, ``"distortion"``, or parameter names.
    layout : Layout

    Returns
    -------
    tuple of str

    Raises
    ------
    InputError
        Unknown word or name, a fixed or tied name, or an empty group.
    """
    free = layout.free_global + layout.free_frame
    ordered = [n for n in layout.names if n in free]
    if isinstance(spec, str):
        if spec == "theta":
            names = [n for n in ordered if _THETA.match(n)]
        elif spec == "distortion":
            names = [n for n in ordered if _is_distortion(n)]
        else:
            raise InputError(f"unknown group word {spec!r}; use one of {GROUP_WORDS} or a list "
                             "of parameter names")
        if not names:
            raise InputError(f"group {spec!r} has no free parameters in the layout "
                             f"(free: {ordered})")
        return tuple(names)
    names = [str(n) for n in spec]
    if not names:
        raise InputError("a group must name at least one parameter")
    for n in names:
        p = layout.param(n)  # raises for an unknown name
        if p.fixed:
            raise InputError(f"group parameter {n!r} is fixed in the layout")
        if p.tie is not None:
            raise InputError(f"group parameter {n!r} is tied to {sorted(p.tie.terms)}; "
                             "put those in the group instead")
    if len(set(names)) != len(names):
        raise InputError(f"group {names} names a parameter twice")
    return tuple(n for n in ordered if n in set(names))


@dataclass(frozen=True)
class AlternatingResult:
    """History of an alternating estimation.

    Attributes
    ----------
    names : tuple of str
        Free global parameters of the problem's layout (columns of ``values``,
        ``sigma`` and ``covariance``), layout order.
    groups : tuple of tuple of str
        Free parameters of each group (global and frame).
    group_labels : tuple of str
        ``"theta"``, ``"distortion"`` or ``"group<i>"`` for name lists.
    steps : tuple of Step
        The schedule that was run.
    initial : ndarray, shape (n_names,)
        Values before the first step (the layout's initial values).
    values : ndarray, shape (n_steps, n_names)
        Latest estimate of every free global parameter after each step
        (parameter units).
    sigma : ndarray, shape (n_steps, n_names)
        Reported 1-sigma of each parameter after each step: from the step that
        last estimated it; before that its prior sigma, or NaN without a prior.
    covariance : ndarray, shape (n_steps, n_names, n_names)
        Reported covariance, block diagonal by group (the teams exchange no
        cross-covariance); NaN on the diagonal of never-estimated parameters
        without a prior.
    updated : ndarray of bool, shape (n_steps, n_names)
        Which parameters each step estimated.
    converged : ndarray of bool, shape (n_steps,)
        The solver's convergence flag of each step.
    results : tuple of EstimationResult
        The solver's result of each step's sub-problem.
    frame_names : tuple of str
        Free frame parameters (last axis of ``frame_values``).
    frame_values : ndarray, shape (n_frames, n_free_frame)
        Latest frame-parameter estimates (initial values for frames never
        estimated).
    frame_covariance : ndarray, shape (n_frames, n_free_frame, n_free_frame)
        Their reported covariance (NaN where never estimated).
    layout : Layout
        The problem's layout with the final estimates as values.
    """

    names: tuple[str, ...]
    groups: tuple[tuple[str, ...], ...]
    group_labels: tuple[str, ...]
    steps: tuple[Step, ...]
    initial: np.ndarray
    values: np.ndarray
    sigma: np.ndarray
    covariance: np.ndarray
    updated: np.ndarray
    converged: np.ndarray
    results: tuple[EstimationResult, ...]
    frame_names: tuple[str, ...]
    frame_values: np.ndarray
    frame_covariance: np.ndarray
    layout: Layout

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    def _col(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"{name!r} is not a free global parameter; "
                             f"known: {list(self.names)}") from None

    def history(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Estimate and reported 1-sigma of ``name`` after each step, shapes (n_steps,)."""
        i = self._col(name)
        return self.values[:, i].copy(), self.sigma[:, i].copy()

    def value(self, name: str) -> float:
        """Final estimate of a global parameter (free, tied or fixed)."""
        return self.global_values()[name]

    def global_values(self, step: int = -1) -> dict[str, float]:
        """Every global parameter by name (free, tied, fixed) after ``step`` (default last)."""
        lay = self.layout
        g = self.values[step]
        off = lay.offset if np.ndim(lay.offset) == 1 else lay.offset[0]
        full = lay.T_global @ g + off
        return {n: float(full[i]) for i, n in enumerate(lay.names)
                if lay.param(n).scope == "global"}


# -- building the sub-problems ------------------------------------------------------------
def _sub_layout(layout: Layout, active: set[str], latest_g: dict[str, float],
                latest_f: np.ndarray, frames: np.ndarray) -> Layout:
    """Layout of one step: free parameters outside ``active`` fixed at their latest values."""
    params = []
    ff = layout.free_frame
    for p in layout.params:
        if p.is_free:
            if p.scope == "global":
                val = latest_g[p.name]
            else:
                val = np.array(latest_f[frames, ff.index(p.name)], dtype=float)
            if p.name in active:
                params.append(replace(p, value=val))
            else:
                params.append(replace(p, value=val, fixed=True, prior=None))
        elif np.ndim(p.value) == 1:  # fixed frame parameter with per-frame values
            params.append(replace(p, value=np.asarray(p.value, dtype=float)[frames]))
        else:
            params.append(p)
    return Layout(tuple(params), n_frames=len(frames))


def _conditional_prior(mean, cov, keep, held, held_values):
    """Gaussian prior on ``keep`` given the ``held`` components fixed at ``held_values``."""
    m_k, m_h = mean[:, keep], mean[:, held]
    c_kk = cov[:, keep][:, :, keep]
    if not len(held):
        return m_k, c_kk
    c_kh = cov[:, keep][:, :, held]
    c_hh = cov[:, held][:, :, held]
    gain = np.linalg.solve(c_hh, np.swapaxes(c_kh, -1, -2))  # C_hh^-1 C_hk
    gain = np.swapaxes(gain, -1, -2)
    m = m_k + np.einsum("kij,kj->ki", gain, held_values - m_h)
    return m, c_kk - gain @ np.swapaxes(c_kh, -1, -2)


def _sub_problem(problem: MeasurementProblem, frames: np.ndarray, layout: Layout,
                 latest_f: np.ndarray) -> MeasurementProblem:
    """The rows of ``frames`` as a problem of their own, frames renumbered 0..len-1."""
    rows = np.concatenate([problem.frame_rows(int(k)) for k in frames])
    local = np.concatenate([np.full(len(problem.frame_rows(int(k))), i)
                            for i, k in enumerate(frames)]).astype(int)
    kw = {}
    sig = problem.sigma
    if problem.covariance is not None:
        kw["covariance"] = np.asarray(problem.covariance)[rows]
    elif sig is not None:
        kw["sigma"] = sig if np.ndim(sig) == 0 else np.asarray(sig)[rows]
    if problem.row_labels is not None:
        kw["row_labels"] = tuple(problem.row_labels[i] for i in rows)
    ff = problem.layout.free_frame
    if problem.frame_prior_cov is not None and layout.n_free_frame:
        keep = [ff.index(n) for n in layout.free_frame]
        held = [i for i in range(len(ff)) if i not in keep]
        mean, cov = _conditional_prior(problem.frame_prior_mean[frames],
                                       problem.frame_prior_cov[frames], keep, held,
                                       latest_f[frames][:, held])
        kw["frame_prior_mean"], kw["frame_prior_cov"] = mean, cov
    model = problem.model
    if len(rows) != problem.n_rows or not np.array_equal(rows, np.arange(problem.n_rows)):
        sel = getattr(model, "select_rows", None)
        if sel is not None:
            model = sel(rows)
    return MeasurementProblem(model, layout, problem.inputs[rows], problem.measurements[rows],
                              frame=local, n_frames=len(frames), **kw)


def _default_solver() -> Solver:
    try:
        from .batch import solve_batch
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("estimate_alternating: the default solver "
                          "alignest.estimation.batch.solve_batch is not available; pass "
                          "solver=<callable(problem) -> EstimationResult>") from exc
    return solve_batch


def _resolve_schedule(schedule, n_frames: int, labels: tuple[str, ...]) -> tuple[Step, ...]:
    n_groups = len(labels)
    if schedule is None:
        return alternating_schedule(n_frames, n_groups)

    def group_index(g) -> int:
        if isinstance(g, str):
            if g not in labels:
                raise InputError(f"schedule names group {g!r}; groups are {list(labels)}")
            return labels.index(g)
        if isinstance(g, bool) or not isinstance(g, int | np.integer) or not 0 <= g < n_groups:
            raise InputError(f"schedule group {g!r} is not a group index 0..{n_groups - 1} "
                             f"or label {list(labels)}")
        return int(g)

    steps = []
    for k, item in enumerate(schedule):
        if isinstance(item, Step):
            group, frames = item.group, item.frames
        elif isinstance(item, tuple) and len(item) == 2:
            group, frames = item
        else:
            group, frames = item, (k,)
        frames = (frames,) if isinstance(frames, int | np.integer) else tuple(frames)
        if not frames:
            raise InputError(f"schedule step {k + 1} uses no frames")
        bad = [f for f in frames if not 0 <= int(f) < n_frames]
        if bad:
            raise InputError(f"schedule step {k + 1} uses frame(s) {bad}; the problem has "
                             f"frames 0..{n_frames - 1}")
        steps.append(Step(group_index(group), tuple(int(f) for f in frames)))
    if not steps:
        raise InputError("the schedule has no steps")
    return tuple(steps)


def estimate_alternating(
    problem: MeasurementProblem,
    groups: Sequence[GroupSpec] | Mapping[str, GroupSpec] = GROUP_WORDS,
    schedule: Sequence[ScheduleItem] | None = None,
    *,
    solver: Solver | None = None,
    solver_options: Mapping | None = None,
) -> AlternatingResult:
    """Estimate groups of parameters in turn, each from its own frames (Methods 1 and 2).

    Parameters
    ----------
    problem : MeasurementProblem
        Frames, model and layout; the layout's constraint set decides Method 1
        (``full``) or Method 2 (``shuster-lopes``).
    groups : sequence or mapping
        Each group is ``"theta"``, ``"distortion"`` or a list of free parameter
        names; a mapping gives labels. Every free parameter must be in exactly one
        group.
    schedule : sequence, optional
        One item per step: a group (index or label), which then uses the frame
        with the step's index, or ``(group, frames)``, or a :class:`Step`.
        Default :func:`alternating_schedule`: step ``k`` (1-based) uses frame
        ``k`` and updates group ``(k - 1) mod n_groups`` (eqs 62-63).
    solver : callable, optional
        ``solver(sub_problem, **solver_options) -> EstimationResult``. Default
        :func:`alignest.estimation.batch.solve_batch`.
    solver_options : mapping, optional
        Keyword arguments for ``solver``.

    Returns
    -------
    AlternatingResult

    Raises
    ------
    InputError
        Overlapping groups, a free parameter in no group, a bad schedule, or a
        solver result whose parameters do not match the sub-problem.
    AlignestError
        Whatever the solver raises (with a note naming the step, group and frames).
    """
    lay = problem.layout
    if isinstance(groups, Mapping):
        labels = tuple(str(k) for k in groups)
        specs = tuple(groups.values())
    else:
        specs = tuple([groups] if isinstance(groups, str) else groups)
        labels = tuple(s if isinstance(s, str) else f"group{i}" for i, s in enumerate(specs))
    if not specs:
        raise InputError("estimate_alternating needs at least one group")
    members = tuple(resolve_group(s, lay) for s in specs)
    seen: dict[str, str] = {}
    for label, names in zip(labels, members, strict=True):
        for n in names:
            if n in seen:
                raise InputError(f"parameter {n!r} is in groups {seen[n]!r} and {label!r}")
            seen[n] = label
    orphans = [n for n in lay.free_global + lay.free_frame if n not in seen]
    if orphans:
        raise InputError(f"free parameter(s) {orphans} are in no group: add them to a group "
                         "or fix them in the layout")
    steps = _resolve_schedule(schedule, problem.n_frames, labels)
    solve = _default_solver() if solver is None else solver
    opts = dict(solver_options or {})

    names = lay.free_global
    ng, nf, k_frames = len(names), lay.n_free_frame, problem.n_frames
    latest_g = dict(zip(names, lay.initial_global(), strict=True))
    latest_f = np.array(lay.initial_frame(k_frames), dtype=float)
    cov = np.zeros((ng, ng))
    for i, n in enumerate(names):
        pr = lay.param(n).prior
        cov[i, i] = pr.sigma**2 if pr is not None else np.nan
    frame_cov = np.full((k_frames, nf, nf), np.nan)
    initial = np.array([latest_g[n] for n in names])
    hist_v, hist_c, hist_u, conv, results = [], [], [], [], []
    for s, step in enumerate(steps):
        active = set(members[step.group])
        frames = np.array(step.frames, dtype=int)
        sub_lay = _sub_layout(lay, active, latest_g, latest_f, frames)
        sub = _sub_problem(problem, frames, sub_lay, latest_f)
        try:
            res = solve(sub, **opts)
        except AlignestError as exc:
            exc.add_note(f"alternating step {s + 1}: group {labels[step.group]!r} "
                         f"({sorted(active)}), frames {list(step.frames)}")
            raise
        if tuple(res.names) != sub_lay.free_global or tuple(res.frame_names) != \
                sub_lay.free_frame:
            raise InputError(f"step {s + 1}: the solver returned parameters {list(res.names)} "
                             f"+ {list(res.frame_names)}, expected {list(sub_lay.free_global)} "
                             f"+ {list(sub_lay.free_frame)}")
        idx = [names.index(n) for n in sub_lay.free_global]
        for j, n in enumerate(sub_lay.free_global):
            latest_g[n] = float(res.x[j])
        if idx:
            cov = cov.copy()
            cov[idx, :] = 0.0
            cov[:, idx] = 0.0
            cov[np.ix_(idx, idx)] = np.asarray(res.covariance, dtype=float)
        if sub_lay.n_free_frame:
            cols = [lay.free_frame.index(n) for n in sub_lay.free_frame]
            fv = np.asarray(res.frame_values, dtype=float)
            fc = np.asarray(res.frame_covariance, dtype=float)
            for i, kf in enumerate(frames):
                latest_f[kf, cols] = fv[i]
                frame_cov[kf][np.ix_(cols, cols)] = fc[i]
        upd = np.zeros(ng, dtype=bool)
        upd[idx] = True
        hist_v.append([latest_g[n] for n in names])
        hist_c.append(cov)
        hist_u.append(upd)
        conv.append(bool(res.converged))
        results.append(res)
    covariance = np.array(hist_c).reshape(len(steps), ng, ng)
    sigma = np.sqrt(np.diagonal(covariance, axis1=-2, axis2=-1))
    final = dict(latest_g)
    final.update({n: latest_f[:, i].copy() for i, n in enumerate(lay.free_frame)})
    final_layout = Layout(tuple(replace(p, value=final[p.name]) if p.name in final else p
                                for p in lay.params), n_frames=lay.n_frames)
    return AlternatingResult(
        names=names,
        groups=members,
        group_labels=labels,
        steps=steps,
        initial=initial,
        values=np.array(hist_v, dtype=float).reshape(len(steps), ng),
        sigma=sigma,
        covariance=covariance,
        updated=np.array(hist_u).reshape(len(steps), ng),
        converged=np.array(conv),
        results=tuple(results),
        frame_names=lay.free_frame,
        frame_values=latest_f,
        frame_covariance=frame_cov,
        layout=final_layout,
    )


# -- the random-walk model of eqs 61-65 --------------------------------------------------------
def _covariance_matrix(r, name: str = "R") -> np.ndarray:
    r = as_finite_array(r, name)
    if r.ndim == 0:
        if r < 0:
            raise InputError(f"{name} must be >= 0, got {float(r)}")
        return r
    if r.ndim != 2 or r.shape[0] != r.shape[1]:
        raise InputError(f"{name} must be a scalar or a square matrix, got shape {r.shape}")
    if not np.allclose(r, r.T) or np.linalg.eigvalsh(r).min() < -1e-12 * abs(r).max():
        raise InputError(f"{name} must be symmetric positive semi-definite")
    return r


def random_walk_covariance(
    n_calibrations: ArrayLike,
    R: ArrayLike,
    *,
    initial_covariance: ArrayLike = 0.0,
) -> np.ndarray:
    """Covariance of the estimate made at calibration ``n`` for two fully redundant parameters.

    The model of eq 61, ``z_k = theta + a + v_k`` with ``v_k`` white, covariance
    ``R``, estimated alternately: ``theta*_{2k+1} = z_{2k+1} - a*_{2k}`` (eq 62)
    and ``a*_{2k+2} = z_{2k+2} - theta*_{2k+1}`` (eq 63). Then
    ``a*_{2k+2} = a*_{2k} + v_{2k+2} - v_{2k+1}`` (eq 64) and likewise for
    theta (eq 65): each estimate random-walks by ``2 R`` per two calibrations,
    and the estimate made at calibration ``n`` (theta for odd ``n``, ``a`` for
    even ``n``) is the alternating sum of ``v_1 .. v_n`` (plus the a priori error
    of ``a``):

        Cov = n R + P_0

    while each team reports ``R`` (its single-calibration covariance): the
    reported standard deviation is too small by ``sqrt(n R + P_0) / sqrt(R)``.
    The sum ``theta* + a*`` stays well determined (covariance ``R``; the paper's
    Fig. 5).

    Example (the paper's): daily calibrations for five years, ``n = 5 * 365 =
    1825``: ``Cov = 1825 R`` (the paper: "on the order of 1600 R"), a standard
    deviation ``sqrt(1825) = 42.7`` times the reported one ("a factor of 40"),
    and 5 arcsec per calibration become 3.6 arcmin ("3.5 arc minutes").

    Parameters
    ----------
    n_calibrations : int or array_like of int
        Number of calibrations so far (``n >= 0``; ``n = 0`` gives ``P_0``).
    R : float or array_like, shape (d, d)
        Single-calibration measurement covariance (parameter units squared).
    initial_covariance : float or array_like, shape (d, d)
        ``P_0``, covariance of the a priori error of ``a`` (the parameter held
        fixed at the first calibration); 0 in the paper.

    Returns
    -------
    ndarray, shape ``np.shape(n_calibrations) + np.shape(R)``
    """
    n = np.asarray(n_calibrations)
    if not np.issubdtype(n.dtype, np.integer) or np.any(n < 0):
        raise InputError(f"n_calibrations must be integers >= 0, got {n_calibrations!r}")
    r = _covariance_matrix(R)
    p0 = np.broadcast_to(_covariance_matrix(initial_covariance, "initial_covariance"), r.shape)
    return n.reshape(n.shape + (1,) * r.ndim) * r + p0


@dataclass(frozen=True)
class RandomWalkSimulation:
    """Monte Carlo of the alternating estimation of eq 61.

    Attributes
    ----------
    theta : ndarray, shape (n_trials, n_calibrations, d)
        Latest estimate of theta after each calibration (eq 62 at odd ones).
    a : ndarray, shape (n_trials, n_calibrations, d)
        Latest estimate of ``a`` after each calibration (eq 63 at even ones).
    updated_theta : ndarray of bool, shape (n_calibrations,)
        True where the calibration estimated theta (odd ``n``, 1-based).
    reported_covariance : ndarray, shape (d, d)
        ``R``, what each team reports for its estimate at every calibration.
    theta_true, a_true : ndarray, shape (d,)
    """

    theta: np.ndarray
    a: np.ndarray
    updated_theta: np.ndarray
    reported_covariance: np.ndarray
    theta_true: np.ndarray
    a_true: np.ndarray

    @property
    def latest(self) -> np.ndarray:
        """The estimate made at each calibration (theta or a), shape (n_trials, n, d)."""
        return np.where(self.updated_theta[None, :, None], self.theta, self.a)

    def sample_covariance(self) -> np.ndarray:
        """Sample covariance over trials of the error of the estimate made at each
        calibration, shape (n_calibrations, d, d) (compare :func:`random_walk_covariance`)."""
        truth = np.where(self.updated_theta[:, None], self.theta_true, self.a_true)
        err = self.latest - truth[None]
        err = err - err.mean(axis=0)
        return np.einsum("tni,tnj->nij", err, err) / (err.shape[0] - 1)


def simulate_random_walk(
    rng: np.random.Generator,
    n_calibrations: int,
    R: ArrayLike,
    n_trials: int = 1000,
    *,
    theta_true: ArrayLike = 0.0,
    a_true: ArrayLike = 0.0,
    a_apriori: ArrayLike | None = None,
) -> RandomWalkSimulation:
    """Monte Carlo of eqs 61-63: alternate estimation of two fully redundant parameters.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_calibrations : int
        Calibrations per trial (``>= 1``); calibration ``n`` (1-based) estimates
        theta for odd ``n`` (eq 62) and ``a`` for even ``n`` (eq 63).
    R : float or array_like, shape (d, d)
        Covariance of ``v_k`` (eq 61).
    n_trials : int
        Independent trials (>= 2).
    theta_true, a_true : float or array_like, shape (d,)
        True values (0 in the paper).
    a_apriori : float or array_like, shape (d,), optional
        The value of ``a`` held at the first calibration (default ``a_true``).

    Returns
    -------
    RandomWalkSimulation
    """
    if isinstance(n_calibrations, bool) or not isinstance(n_calibrations, int | np.integer) \
            or n_calibrations < 1:
        raise InputError(f"n_calibrations must be an integer >= 1, got {n_calibrations!r}")
    if isinstance(n_trials, bool) or not isinstance(n_trials, int | np.integer) or n_trials < 2:
        raise InputError(f"n_trials must be an integer >= 2, got {n_trials!r}")
    r = _covariance_matrix(R)
    r2 = np.atleast_2d(r)
    d = r2.shape[0]
    theta_t = np.broadcast_to(as_finite_array(theta_true, "theta_true"), (d,)).astype(float)
    a_t = np.broadcast_to(as_finite_array(a_true, "a_true"), (d,)).astype(float)
    a0 = a_t if a_apriori is None else np.broadcast_to(as_finite_array(a_apriori, "a_apriori"),
                                                       (d,)).astype(float)
    # v_k ~ N(0, R) via the symmetric square root (R may be singular)
    w, q = np.linalg.eigh(r2)
    root = q * np.sqrt(np.clip(w, 0.0, None))
    v = rng.standard_normal((n_trials, n_calibrations, d)) @ root.T
    z = theta_t + a_t + v  # eq 61
    theta = np.empty_like(z)
    a = np.empty_like(z)
    th_star = np.broadcast_to(theta_t, (n_trials, d)).copy()  # never used before being set
    a_star = np.broadcast_to(a0, (n_trials, d)).copy()
    odd = np.arange(1, n_calibrations + 1) % 2 == 1
    for k in range(n_calibrations):
        if odd[k]:
            th_star = z[:, k] - a_star  # eq 62
        else:
            a_star = z[:, k] - th_star  # eq 63
        theta[:, k] = th_star
        a[:, k] = a_star
    return RandomWalkSimulation(theta, a, odd, r2, theta_t, a_t)
