"""The frozen result object every estimator returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .problem import MeasurementProblem

__all__ = ["EstimationResult", "Rejection", "build_result"]


@dataclass(frozen=True)
class Rejection:
    """One measurement row removed by outlier rejection.

    Attributes
    ----------
    row : int
        Row index in the problem given to the estimator.
    label : str
        Row label (star identifier) or the row index as text.
    error : float
        Its residual norm when rejected (measurement units, unwhitened).
    threshold : float
        The rejection threshold at that moment (``k * RMS``).
    reason : str
        The rule, in words.
    """

    row: int
    label: str
    error: float
    threshold: float
    reason: str


@dataclass(frozen=True)
class EstimationResult:
    """Result of a batch, Schur or Kalman estimate (like scipy's ``OptimizeResult``).

    Attributes
    ----------
    method : str
        Estimator and variant (``"gauss-newton"``, ``"levenberg-marquardt"``,
        ``"newton"``, ``"quasi-newton"``, ``"schur"``, ``"kalman"``...).
    names : tuple of str
        Free global parameter names, the order of ``x`` and ``covariance``.
    x : ndarray, shape (n_g,)
        Free global estimate.
    covariance : ndarray, shape (n_g, n_g)
        Marginal covariance of ``x`` (frame parameters marginalised). Not scaled
        by the reduced chi-square: it is the covariance implied by the stated
        measurement noise.
    values : dict of str to float
        Every global parameter by name (free, tied and fixed), full model order.
    sigma : dict of str to float or None
        1-sigma of every global parameter: free and tied ones from
        ``covariance`` (propagated through the tie), ``None`` for fixed ones.
    frame_names : tuple of str
        Free frame-parameter names (order of the last axis of ``frame_values``).
    frame_values : ndarray, shape (n_frames, n_f)
        Frame-specific estimates (empty when there are none).
    frame_covariance : ndarray, shape (n_frames, n_f, n_f)
        Per-frame marginal covariances.
    residuals : ndarray, shape (n_rows, n_out)
        ``z - h`` at the estimate, measurement units (rejected rows included,
        see ``used``).
    normalized_residuals : ndarray, shape (n_rows, n_out)
        Whitened residuals ``L^-1 (z - h)``.
    used : ndarray of bool, shape (n_rows,)
        Rows used in the final estimate (False for rejected outliers).
    chi2 : float
        Sum of squared whitened residuals of the used rows plus prior terms.
    dof : int
        Degrees of freedom ``n - k``: scalar measurements used (plus prior
        pseudo-measurements) minus free parameters.
    reduced_chi2 : float
        ``chi2 / dof`` (NaN when ``dof <= 0``).
    iterations : int
        Iterations (or filter passes) performed.
    converged : bool
        Whether the convergence test was met.
    status : str
        ``"converged"``, ``"max-iterations"``, ``"stalled"``, or ``"linear"`` (a
        single exact solve).
    message : str
        Human-readable description of how it ended.
    rejected : tuple of Rejection
        Rows removed as outliers, in rejection order.
    extra : dict
        Estimator-specific diagnostics.
    """

    method: str
    names: tuple[str, ...]
    x: np.ndarray
    covariance: np.ndarray
    values: dict
    sigma: dict
    frame_names: tuple[str, ...]
    frame_values: np.ndarray
    frame_covariance: np.ndarray
    residuals: np.ndarray
    normalized_residuals: np.ndarray
    used: np.ndarray
    chi2: float
    dof: int
    reduced_chi2: float
    iterations: int
    converged: bool
    status: str
    message: str
    rejected: tuple[Rejection, ...] = ()
    extra: dict = field(default_factory=dict)

    @property
    def correlation(self) -> np.ndarray:
        """Correlation matrix of ``x``, shape (n_g, n_g)."""
        d = np.sqrt(np.diag(self.covariance))
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.covariance / np.outer(d, d)

    @property
    def x_sigma(self) -> np.ndarray:
        """1-sigma of ``x``."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def termination(self) -> str:
        """How the estimator stopped, in words
        (:func:`~alignest.estimation.fit_quality.termination`)."""
        from .fit_quality import termination

        return termination(self)

    def quality(self, noise: str = "stated", scale: float = 1.0, **kwargs):
        """The judgement of this estimate: converged, chi-square against its band
        (:func:`~alignest.estimation.fit_quality.judge_fit`; ``noise`` is
        ``"stated"`` or ``"scatter"``)."""
        from .fit_quality import judge_fit

        return judge_fit(self, noise=noise, scale=scale, **kwargs)

    def value(self, name: str) -> float:
        """Value of global parameter ``name``."""
        return self.values[name]

    def rms(self, rows=None) -> float:
        """RMS of the 2-D residual norm over the used rows: ``sqrt(sum |z - h|^2 / n_used)``."""
        used = self.used if rows is None else rows
        res = self.residuals[used]
        return float(np.sqrt(np.sum(res * res) / max(len(res), 1)))


def build_result(
    problem: MeasurementProblem,
    *,
    method: str,
    g: np.ndarray,
    cov_g: np.ndarray,
    f: np.ndarray | None = None,
    cov_f: np.ndarray | None = None,
    used: np.ndarray | None = None,
    iterations: int,
    converged: bool,
    status: str,
    message: str,
    rejected: tuple[Rejection, ...] = (),
    n_prior: int = 0,
    extra: dict | None = None,
    residuals: np.ndarray | None = None,
) -> EstimationResult:
    """Assemble an :class:`EstimationResult` from an estimate and its covariance.

    Parameters
    ----------
    problem : MeasurementProblem
    g, cov_g : free global estimate and its marginal covariance
    f, cov_f : free frame estimates (n_frames, n_f) and covariances (n_frames, n_f, n_f)
    used : bool mask of rows used (default all)
    n_prior : int
        Number of prior pseudo-measurements counted in ``dof``.
    residuals : ndarray, shape (n_rows, n_out), optional
        ``z - h`` at ``(g, f)`` when the estimator has them already (measurement
        units); computed from the problem otherwise.
    """
    lay = problem.layout
    g = np.asarray(g, dtype=float)
    cov_g = np.asarray(cov_g, dtype=float)
    k, nf = problem.n_frames, lay.n_free_frame
    if f is None:
        f = lay.initial_frame(k) if nf else np.zeros((k, 0))
    if cov_f is None:
        cov_f = np.zeros((k, nf, nf))
    used = np.ones(problem.n_rows, dtype=bool) if used is None else np.asarray(used, dtype=bool)
    if residuals is None:
        res = problem.residuals(g, f, whitened=False)
    else:
        res = np.asarray(residuals, dtype=float)
        if res.shape != (problem.n_rows, problem.model.n_out):
            raise ValueError(f"residuals must have shape {(problem.n_rows, problem.model.n_out)}")
    nres = problem._apply_whiten(res, np.arange(problem.n_rows))  # one model evaluation
    chi2 = float(np.sum(nres[used] ** 2)) + problem.prior_chi2(g, f if nf else None)
    n_free = lay.n_free_global + (k * nf)
    n_frame_prior = (k * nf) if (nf and problem.frame_prior_cov is not None) else 0
    dof = int(used.sum() * problem.model.n_out + n_prior + n_frame_prior - n_free)
    # global values: full vector from g (frame parameters excluded)
    glob_full = g @ lay.T_global.T + (lay.offset if np.ndim(lay.offset) == 1 else lay.offset[0])
    values, sigma = {}, {}
    for i, name in enumerate(lay.names):
        p = lay.param(name)
        if p.scope != "global":
            continue
        values[name] = float(glob_full[i])
        if p.fixed:
            sigma[name] = None
        else:
            t = lay.T_global[i]
            sigma[name] = float(np.sqrt(max(t @ cov_g @ t, 0.0)))
    return EstimationResult(
        method=method,
        names=lay.free_global,
        x=g,
        covariance=cov_g,
        values=values,
        sigma=sigma,
        frame_names=lay.free_frame,
        frame_values=np.asarray(f, dtype=float),
        frame_covariance=np.asarray(cov_f, dtype=float),
        residuals=res,
        normalized_residuals=nres,
        used=used,
        chi2=chi2,
        dof=dof,
        reduced_chi2=chi2 / dof if dof > 0 else float("nan"),
        iterations=int(iterations),
        converged=bool(converged),
        status=status,
        message=message,
        rejected=tuple(rejected),
        extra=dict(extra or {}),
    )
