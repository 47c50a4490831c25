"""Checks run before an estimate: enough data, and every parameter observable.

:func:`check_data` counts: fewer scalar measurements (plus prior
pseudo-measurements) than free parameters, overall or for one frame's own
parameters, raises :class:`~alignest.errors.InsufficientDataError` naming both
counts.

:func:`check_observability` looks for parameter combinations the data cannot
determine (Shuster & Lopes 1994, eq 20: with the ``full`` coefficient set
``theta1`` and ``b00 + a11 + b02`` move the measurements identically) and raises
:class:`~alignest.errors.UnobservableError` naming them.

Every test works on the normal (information) matrix ``J^T J`` of the whitened
Jacobian plus the prior pseudo-measurements, in the Schur blocks ``U_k``, ``W_k``,
``V`` of one linearisation (:mod:`alignest.estimation.schur`); the tall Jacobian
itself is never decomposed, so the cost is that of one linearisation plus
``O(K)`` small blocks (or one ``n x n`` eigen-analysis), linear in the number of
frames ``K``:

* small problems (at most ``dense_limit`` free parameters): the whole normal
  matrix, assembled from the blocks, is column-scaled (unit diagonal) and its
  eigenvalues -- the squared singular values of the column-scaled whitened
  Jacobian -- are tested against the report's relative tolerance; a failing
  matrix gets the :func:`~alignest.estimation.observability.observability_report`
  of its root ``R`` (``R^T R = J^T J``, from the scaled eigen-decomposition), which
  names the null directions in every parameter, frame parameters included;
* larger frame-specific problems: the frame blocks ``U_k = J_fk^T J_fk`` (+ prior)
  and the reduced matrix ``S = V - sum_k W_k U_k^-1 W_k^T`` of the Schur
  elimination are tested after column scaling (the same relative tolerance), and
  the report is then built for the offending part only (one frame's parameters, or
  the globals through ``S``), with each null direction's frame components
  ``-U_k^-1 W_k^T d_g`` added.

The eigenvalues of a scaled normal matrix carry an absolute error of a few ``n eps``
(about 1e-14 for ``n = 300``), two orders below the default tolerance of 1e-12 on
them (1e-6 on the singular values), so the rank found is the one the SVD of the
Jacobian gives except for a direction within that error of the threshold.

Frame parameters are named ``name[k]`` (``theta1[3]`` is frame 3's ``theta1``);
a component shared equally by every frame is written ``name[all frames]``.
"""

from __future__ import annotations

import numpy as np

from ..errors import InsufficientDataError, UnobservableError
from ._common import Priors, priors_of, start_values
from .observability import (
    DEFAULT_TOLERANCE,
    ROTATION_NAMES,
    ObservabilityReport,
    format_combination,
    observability_report,
)
from .problem import MeasurementProblem

__all__ = ["check_data", "check_observability", "check_blocks", "frame_parameter_names",
           "DENSE_LIMIT", "information_full_rank", "information_root", "normal_matrix"]

#: largest number of free parameters tested through the whole normal matrix
DENSE_LIMIT = 300


def frame_parameter_names(problem: MeasurementProblem) -> list[str]:
    """Names of the stacked frame parameters, ``name[k]`` frame by frame."""
    ff = problem.layout.free_frame
    return [f"{n}[{k}]" for k in range(problem.n_frames) for n in ff]


def check_data(problem: MeasurementProblem, priors: Priors | None = None) -> None:
    """Raise InsufficientDataError if there are fewer measurements than unknowns.

    Counts scalar measurements (``n_rows * n_out``) plus prior pseudo-measurements
    (one per global Param prior; ``n_free_frame`` per frame with a frame prior)
    against the free parameters, overall and, for frames without a prior, against
    each frame's own parameters.
    """
    priors = priors_of(problem) if priors is None else priors
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    n_meas = problem.n_measurements
    n_prior = priors.n_global + (k * nf if priors.has_frame else 0)
    n_free = ng + k * nf
    if n_meas + n_prior < n_free:
        raise InsufficientDataError(
            f"{n_meas} scalar measurements ({problem.n_rows} rows x {problem.model.n_out}) "
            f"plus {n_prior} prior pseudo-measurements for {n_free} free parameters "
            f"({ng} global + {k} frames x {nf}): at least {n_free - n_prior} measurements "
            "are needed")
    if nf and not priors.has_frame:
        per = problem.frame_counts() * problem.model.n_out
        short = np.flatnonzero(per < nf)
        if len(short):
            kk = int(short[0])
            raise InsufficientDataError(
                f"frame {kk} has {int(per[kk])} scalar measurements for its {nf} free frame "
                f"parameters {list(lay.free_frame)}" +
                (f" ({len(short)} frames are short: {short[:10].tolist()})"
                 if len(short) > 1 else "") +
                "; give more stars per frame or a frame prior (frame_prior_cov)")


def _collapse(comb: dict, problem: MeasurementProblem) -> dict:
    """Write frame components shared equally by all frames as ``name[all frames]``."""
    k = problem.n_frames
    if k < 2:
        return dict(comb)
    out: dict = {}
    groups: dict = {}
    for name, c in comb.items():
        if name.endswith("]") and "[" in name:
            base = name[:name.index("[")]
            groups.setdefault(base, []).append((name, c))
    done = set()
    for name, c in comb.items():
        base = name[:name.index("[")] if (name.endswith("]") and "[" in name) else None
        if base is None:
            out[name] = c
            continue
        if base in done:
            continue
        members = groups[base]
        vals = np.array([v for _, v in members])
        if len(members) == k and np.allclose(vals, vals[0], rtol=1e-6, atol=0):
            out[f"{base}[all frames]"] = float(vals[0])
            done.add(base)
        else:
            out[name] = c
    return out


def _rotation_first(comb: dict) -> dict:
    """Order a combination rotation parameters first, scaled so the first has coefficient 1
    (the form the dense report's pivoting gives)."""
    rot = [n for n in comb if n.split("[")[0] in ROTATION_NAMES]
    if not rot:
        return comb
    c0 = comb[rot[0]]
    order = rot + [n for n in comb if n not in rot]
    return {n: float(f"{comb[n] / c0:.10g}") for n in order}


def _raise_unobservable(report: ObservabilityReport, problem: MeasurementProblem,
                        part: str = "", extra_terms: list | None = None):
    combos = [dict(c) for c in report.null_space]
    if extra_terms:
        combos = [_rotation_first(dict(c, **e)) for c, e in zip(combos, extra_terms, strict=True)]
    shown = "; ".join(f"({format_combination(_collapse(c, problem))})" for c in combos)
    where = f" ({part})" if part else ""
    raise UnobservableError(
        f"the data cannot determine {len(combos)} combination(s) of the free "
        f"parameters{where}: rank {report.rank} of {report.n_parameters}. Moving the "
        f"parameters along these directions changes no measurement: {shown}. Fix or tie "
        "parameters (e.g. constraints='shuster-lopes' instead of 'full'), add priors, "
        "or add data.", combos)


def normal_matrix(blocks, ng: int, nf: int, n_frames: int) -> np.ndarray:
    """The whole normal matrix ``J^T J`` (+ priors) from its Schur blocks.

    Parameters
    ----------
    blocks
        ``U`` (K, nf, nf), ``WT`` (K, nf, ng) and ``V`` (ng, ng) of one linearisation
        (:mod:`alignest.estimation.schur`).
    ng, nf, n_frames : int

    Returns
    -------
    ndarray, shape (ng + K nf, ng + K nf)
        In the order of the free parameters: the globals, then frame by frame.
    """
    n = ng + n_frames * nf
    out = np.zeros((n, n))
    out[:ng, :ng] = blocks.V
    if nf and n_frames:
        wt = blocks.WT.reshape(n_frames * nf, ng)
        out[ng:, :ng] = wt
        out[:ng, ng:] = wt.T
        base = ng + np.arange(n_frames)[:, None, None] * nf
        rows = base + np.arange(nf)[None, :, None]
        cols = base + np.arange(nf)[None, None, :]
        out[rows, cols] = blocks.U
    return 0.5 * (out + out.T)


def information_root(information: np.ndarray) -> np.ndarray:
    """A square root ``R`` with ``R^T R = information`` from the column-scaled matrix.

    The information matrix is scaled to unit diagonal, ``D N D``, decomposed
    ``D N D = Q diag(lam) Q^T`` (negative rounding-level eigenvalues clipped to zero)
    and ``R = diag(sqrt(lam)) Q^T D^-1``; the column scaling keeps parameters of very
    different units from losing the small ones. The
    :func:`~alignest.estimation.observability.observability_report` of ``R`` is that of
    any Jacobian with this information matrix.
    """
    a = np.asarray(information, dtype=float)
    d = np.diagonal(a).copy()
    dead = ~(d > 0)
    s = 1.0 / np.sqrt(np.where(dead, 1.0, d))
    sc = a * s[:, None] * s[None, :]
    lam, vec = np.linalg.eigh(0.5 * (sc + sc.T))
    root = np.sqrt(np.clip(lam, 0.0, None))[:, None] * vec.T
    return root / s[None, :]


def _rotation_pivots(names: list[str]) -> tuple[str, ...]:
    return tuple(n for n in names if n.split("[")[0] in ROTATION_NAMES)


def check_observability(
    problem: MeasurementProblem,
    g=None,
    f=None,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    dense_limit: int = DENSE_LIMIT,
) -> None:
    """Raise if the data (plus priors) leave a combination of free parameters undetermined.

    Parameters
    ----------
    problem : MeasurementProblem
    g, f : array_like, optional
        Linearisation point: free globals (n_g,) and frame values (n_frames, n_f)
        (default the layout's initial values).
    tolerance : float
        Rank threshold on the eigenvalues of the column-scaled information matrix
        (the squared singular values of the column-scaled whitened Jacobian), relative
        to the largest (as in
        :func:`~alignest.estimation.observability.observability_report`).
    dense_limit : int
        Largest number of free parameters tested through the whole normal matrix;
        above it the frame blocks and the Schur-reduced matrix are tested.

    Raises
    ------
    InsufficientDataError
        Fewer scalar measurements (plus priors) than free parameters (see
        :func:`check_data`).
    UnobservableError
        With the null-space combinations in parameter names in the message and in
        ``combinations``.

    Notes
    -----
    One linearisation at ``(g, f)`` is summed into the Schur blocks; the tests are
    those of :func:`check_blocks` (see the module docstring). Cost: one linearisation
    plus ``O(K)`` small matrices, or one eigen-analysis of the ``n x n`` normal matrix
    for ``n <= dense_limit``.
    """
    from .schur import _accumulate, _plan

    priors = priors_of(problem)
    check_data(problem, priors)
    g0, f0 = start_values(problem, g, f)
    blocks = _accumulate(problem, g0, f0, _plan(problem), priors, "linear", 1.0, initial=True)
    check_blocks(problem, blocks, g0, f0, tolerance=tolerance, dense_limit=dense_limit)


#: :func:`information_full_rank` passes a matrix whose scaled eigenvalue ratio exceeds
#: the rank tolerance by this factor
FULL_RANK_MARGIN = 1e4


def information_full_rank(information: np.ndarray, *,
                          tolerance: float = DEFAULT_TOLERANCE) -> bool:
    """Whether an information matrix is certainly of full rank.

    ``information`` is ``J^T J`` of the whitened Jacobian with the prior
    pseudo-measurement rows. The eigenvalues of the column-scaled ``J^T J`` (the
    squared singular values of the column-scaled ``J``) are computed here with an
    absolute error of a few ``n eps`` (the scaled matrix has unit diagonal), so a
    smallest-to-largest ratio above ``FULL_RANK_MARGIN * tolerance`` is full rank
    beyond doubt. False means "not certain": the caller then runs
    :func:`check_observability`, which decides and names any null direction.
    """
    information = np.asarray(information, dtype=float)
    if not information.size:
        return False
    ratio, dead = _scaled_min_ratio(information)
    return bool(not dead.any() and np.isfinite(ratio) and ratio > FULL_RANK_MARGIN * tolerance)


def _scaled_min_ratio(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column-scaled eigen-analysis of symmetric PSD matrices (..., n, n).

    Returns (ratio of smallest to largest eigenvalue, dead-column mask).
    """
    d = np.diagonal(a, axis1=-2, axis2=-1)
    dead = d <= 0
    s = 1.0 / np.sqrt(np.where(dead, 1.0, d))
    sc = a * s[..., :, None] * s[..., None, :]
    lam = np.linalg.eigvalsh(sc)
    top = np.maximum(lam[..., -1], np.finfo(float).tiny)
    return lam[..., 0] / top, dead


def check_blocks(problem: MeasurementProblem, blocks, g, f, *,
                 tolerance: float = DEFAULT_TOLERANCE,
                 dense_limit: int = DENSE_LIMIT) -> None:
    """Rank test of the Schur blocks of one linearisation; raise UnobservableError.

    ``blocks`` holds ``U`` (K, nf, nf), ``WT`` (K, nf, ng) and ``V`` (ng, ng), priors
    included (see :mod:`alignest.estimation.schur`). With at most ``dense_limit``
    free parameters the whole normal matrix is tested and a failure names every
    parameter of the null directions; above it the frame blocks and then the
    Schur-reduced matrix (module docstring).
    """
    lay = problem.layout
    ng, nf = lay.n_free_global, lay.n_free_frame
    U, WT, V = blocks.U, blocks.WT, blocks.V
    if ng + problem.n_frames * nf <= dense_limit:
        _check_whole(problem, blocks, tolerance)
        return
    if nf:
        ratio, dead = _scaled_min_ratio(U)
        bad = np.flatnonzero((ratio <= tolerance) | dead.any(axis=-1))
        if len(bad):
            k = int(bad[0])
            sub = _frame_only_jacobian(problem, g, f, k)
            names = [f"{n}[{k}]" for n in lay.free_frame]
            rep = observability_report(sub, names, rotation_names=_rotation_pivots(names),
                                       tolerance=tolerance)
            if not rep.full_rank:
                _raise_unobservable(rep, problem, f"frame {k}'s own parameters; "
                                    f"{len(bad)} frame(s) affected")
            raise UnobservableError(
                f"the information matrix of frame {k}'s parameters {list(lay.free_frame)} "
                f"is singular to tolerance {tolerance:g} ({len(bad)} frame(s) affected)")
        if ng == 0:  # every global held (applying a calibration): the frames were all
            return
        from .schur import _cholesky_solve

        Y = _cholesky_solve(U, WT)  # U^-1 W^T, (K, nf, ng)
        S = V - WT.reshape(-1, ng).T @ Y.reshape(-1, ng)
    else:
        Y = None
        S = V
    if ng == 0:
        return
    S = 0.5 * (S + S.T)
    ratio, dead = _scaled_min_ratio(S)
    if ratio > tolerance and not dead.any():
        return
    lam, vec = np.linalg.eigh(S)
    root = np.sqrt(np.clip(lam, 0.0, None))[:, None] * vec.T  # root^T root = S
    rep = observability_report(root, lay.free_global,
                               rotation_names=_rotation_pivots(list(lay.free_global)),
                               tolerance=tolerance)
    if rep.full_rank:
        raise UnobservableError(
            f"the reduced information matrix of the global parameters is singular to "
            f"tolerance {tolerance:g} (scaled eigenvalue ratio {float(ratio):.3g})")
    extra = None
    if Y is not None:
        extra = []
        index = {n: i for i, n in enumerate(lay.free_global)}
        for comb in rep.null_space:
            dg = np.zeros(ng)
            for n, c in comb.items():
                dg[index[n]] = c
            df = -(Y @ dg)  # (K, nf)
            big = max(np.max(np.abs(dg)), np.max(np.abs(df)) if df.size else 0.0)
            terms = {}
            for kk in range(problem.n_frames):
                for j, n in enumerate(lay.free_frame):
                    if abs(df[kk, j]) > 1e-9 * big:
                        terms[f"{n}[{kk}]"] = float(f"{df[kk, j]:.10g}")
            extra.append(terms)
    _raise_unobservable(rep, problem, "global parameters, frame parameters eliminated",
                        extra)


def _check_whole(problem: MeasurementProblem, blocks, tolerance: float) -> None:
    """The test of the whole normal matrix (small problems): raise naming every
    parameter of the null directions."""
    lay = problem.layout
    ng, nf = lay.n_free_global, lay.n_free_frame
    info = normal_matrix(blocks, ng, nf, problem.n_frames)
    if not info.size:
        return
    ratio, dead = _scaled_min_ratio(info)
    if ratio > tolerance and not dead.any():
        return
    names = list(lay.free_global) + frame_parameter_names(problem)
    rep = observability_report(information_root(info), names,
                               rotation_names=_rotation_pivots(names), tolerance=tolerance)
    if not rep.full_rank:
        _raise_unobservable(rep, problem)
    raise UnobservableError(  # the two eigen-analyses disagree only at the threshold
        f"the information matrix of the {len(names)} free parameters is singular to "
        f"tolerance {tolerance:g} (scaled eigenvalue ratio {float(ratio):.3g})")


def _frame_only_jacobian(problem: MeasurementProblem, g, f, k: int) -> np.ndarray:
    from ._common import linearize_checked

    rows = problem.frame_rows(k)
    nf = problem.layout.n_free_frame
    if len(rows):
        lin = linearize_checked(problem, g, f, rows, initial=True)
        jac = lin.jf.reshape(-1, nf)
    else:
        jac = np.zeros((0, nf))
    priors = priors_of(problem)
    if priors.has_frame:
        jac = np.vstack([jac, np.linalg.cholesky(priors.f_info[k]).T])
    return jac
