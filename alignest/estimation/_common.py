"""Pieces shared by the batch, Schur and check code (private).

Priors as pseudo-measurements, the robust-loss row weights, the stacked parameter
vector and the start values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import as_finite_array
from ..errors import BehindSensorError, InputError
from ._iterate import NonFinite, robust_rho
from .problem import Linearization, MeasurementProblem


@dataclass(frozen=True)
class Priors:
    """Gaussian priors of a problem in information form.

    Global: the Layout's Param priors on free global parameters,
    ``(g[idx] - mean) / sigma ~ N(0, 1)``. Frame: ``f_k ~ N(frame_prior_mean[k],
    frame_prior_cov[k])`` for every frame (eq 41), held as the information
    matrices ``P_k^-1``.
    """

    g_idx: np.ndarray
    g_mean: np.ndarray
    g_sigma: np.ndarray
    f_mean: np.ndarray | None
    f_info: np.ndarray | None  # (K, nf, nf)

    @property
    def n_global(self) -> int:
        """Global prior pseudo-measurements (passed to build_result as n_prior)."""
        return len(self.g_idx)

    @property
    def has_frame(self) -> bool:
        return self.f_info is not None

    def g_info_diag(self, ng: int) -> np.ndarray:
        d = np.zeros(ng)
        np.add.at(d, self.g_idx, 1.0 / self.g_sigma**2)
        return d

    def g_b(self, g: np.ndarray) -> np.ndarray:
        """Prior part of ``b`` for the globals, ``(mean - g) / sigma^2`` at ``idx``."""
        out = np.zeros(len(g))
        np.add.at(out, self.g_idx, (self.g_mean - g[self.g_idx]) / self.g_sigma**2)
        return out

    def f_b(self, f: np.ndarray) -> np.ndarray:
        """Prior part of ``b`` for the frames, ``P_k^-1 (mean_k - f_k)``, (K, nf)."""
        return np.einsum("kij,kj->ki", self.f_info, self.f_mean - f)

    def chi2(self, g: np.ndarray, f: np.ndarray | None) -> float:
        out = float(np.sum(((g[self.g_idx] - self.g_mean) / self.g_sigma) ** 2))
        if self.f_info is not None and f is not None:
            d = f - self.f_mean
            out += float(np.einsum("ki,kij,kj->", d, self.f_info, d))
        return out


def priors_of(problem: MeasurementProblem) -> Priors:
    """The :class:`Priors` of ``problem``.

    Raises
    ------
    InputError
        If a frame parameter carries a Layout ``Prior`` (frame priors are given to
        the problem as ``frame_prior_mean`` / ``frame_prior_cov``), or a frame prior
        covariance is not positive definite.
    """
    lay = problem.layout
    fidx, _, _ = lay.frame_priors()
    if len(fidx):
        names = [lay.free_frame[i] for i in fidx]
        raise InputError(
            f"Param prior(s) on frame parameter(s) {names}: the estimators take frame "
            "priors from the problem (MeasurementProblem(frame_prior_mean=..., "
            "frame_prior_cov=...)), so that they are stated per frame")
    idx, mean, sig = lay.priors()
    f_mean = f_info = None
    if problem.frame_prior_cov is not None and lay.n_free_frame:
        cov = np.asarray(problem.frame_prior_cov, dtype=float)
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            bad = [k for k in range(len(cov)) if np.any(np.linalg.eigvalsh(cov[k]) <= 0)]
            raise InputError(f"frame_prior_cov of frame(s) {bad[:5]} is not positive "
                             "definite") from None
        f_info = np.linalg.inv(cov)
        f_info = 0.5 * (f_info + np.swapaxes(f_info, -1, -2))
        f_mean = np.asarray(problem.frame_prior_mean, dtype=float)
    return Priors(idx, np.asarray(mean, dtype=float), np.asarray(sig, dtype=float),
                  f_mean, f_info)


def start_values(problem: MeasurementProblem, initial_global, initial_frame):
    """Validated start ``(g0, f0)``: the given values or the layout's initial values."""
    lay = problem.layout
    ng, nf, k = lay.n_free_global, lay.n_free_frame, problem.n_frames
    if initial_global is None:
        g0 = lay.initial_global()
    else:
        g0 = as_finite_array(initial_global, "initial_global")
        if g0.shape != (ng,):
            raise InputError(f"initial_global must have shape ({ng},) "
                             f"(free globals {list(lay.free_global)}), got {g0.shape}")
    if initial_frame is None:
        f0 = lay.initial_frame(k) if nf else np.zeros((k, 0))
    else:
        f0 = as_finite_array(initial_frame, "initial_frame")
        if f0.shape != (k, nf):
            raise InputError(f"initial_frame must have shape ({k}, {nf}) "
                             f"(free frame parameters {list(lay.free_frame)}), got {f0.shape}")
    return np.array(g0, dtype=float), np.array(f0, dtype=float)


def stack(g: np.ndarray, f: np.ndarray) -> np.ndarray:
    return np.concatenate([g, f.ravel()])


def unstack(x: np.ndarray, ng: int, k: int, nf: int):
    return x[:ng], x[ng:].reshape(k, nf)


def row_weights(r: np.ndarray, loss: str, scale: float):
    """Per-row robust cost ``s^2 rho(|r|^2 / s^2)`` and IRLS weight ``rho'``.

    ``r`` (n, n_out) whitened; a row (one star's point) is one unit of the loss.
    """
    rr = np.einsum("no,no->n", r, r)
    if loss == "linear":
        return rr, None
    z = rr / scale**2
    rho, w = robust_rho(z, loss)
    return scale**2 * rho, w


def linearize_checked(problem: MeasurementProblem, g, f, rows, *, second: bool = False,
                      initial: bool = False, check: bool = True) -> Linearization:
    """``problem.linearize`` that reports non-finite values.

    At the initial point a non-finite prediction or derivative raises
    :class:`~alignest.errors.InputError` naming the rows; at a trial point it
    raises :class:`NonFinite` (the step is then rejected or shortened). With
    ``check=False`` only a model error is handled; the caller then checks the
    values itself (e.g. through sums that any non-finite value would poison) and
    calls :func:`report_nonfinite`.
    """
    try:
        lin = problem.linearize(g, f, rows, second=second)
    except BehindSensorError as exc:
        if initial:
            raise BehindSensorError(f"at the initial estimate: {exc}") from exc
        raise NonFinite(f"model undefined at the trial point: {exc}") from None
    if not check:
        return lin
    report_nonfinite(problem, lin, second=second, initial=initial)
    return lin


def report_nonfinite(problem: MeasurementProblem, lin: Linearization, *,
                     second: bool = False, initial: bool = False) -> None:
    """Raise (InputError at the start, NonFinite at a trial) if ``lin`` has non-finite values."""
    arrays = ([lin.packed] if lin.packed is not None else [lin.r, lin.jg, lin.jf]) + (
        [lin.sgg, lin.sgf, lin.sff] if second else [])
    # one reduction per array; only when a sum is not finite look for the rows
    if all(a is None or not a.size or np.isfinite(np.sum(a)) for a in arrays):
        return
    bad = np.zeros(len(lin.rows), dtype=bool)
    for a in arrays:
        if a is not None and a.size:
            bad |= ~np.isfinite(a.reshape(len(a), -1)).all(axis=1)
    if bad.any():
        which = [problem._label(int(i)) for i in lin.rows[bad][:5]]
        msg = (f"non-finite model prediction or derivative for {int(bad.sum())} row(s), "
               f"first: {', '.join(which)}")
        if initial:
            raise InputError(msg + " at the initial estimate")
        raise NonFinite(msg)
