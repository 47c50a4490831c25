"""Sequential (Kalman-filter) estimation of global and frame-specific parameters.

The filter wraps :mod:`filterpy.kalman`: every measurement update is filterpy's
``update`` (gain ``K = P H^T (H P H^T + R)^-1`` and the Joseph-form covariance
``P = (I - K H) P (I - K H)^T + K R K^T``), every time update is filterpy's
``predict`` and the backward pass over the global track (with process noise) is
filterpy's ``rts_smoother``. This module only decides *what* is filtered.

State and measurements
----------------------
The persistent state is the vector ``g`` of free **global** parameters
(alignment and distortion, Shuster & Lopes "The measurement model"), constant
from frame to frame unless a random-walk process noise is given. Frames are
processed in the problem's frame order ``k = 0, 1, ...``. For frame ``k`` the
measurements are the whitened rows of the frame, linearised as in eq 53,

    L^-1 z_k = L^-1 h(g, f_k) + v,    v ~ N(0, I),
    H_k = L^-1 [dh/dg  dh/df_k]                                  (eqs 55-60)

so filterpy sees ``R = I`` and the pseudo-measurement ``z = r + H x_lin`` (``r``
the whitened residual at the linearisation point ``x_lin``). A frame with more
scalar measurements ``m`` than states ``n`` is first compressed by a thin QR
factorisation ``H = Q H'``: filterpy updates with ``H'`` (n x n), ``Q^T z`` and
``R = I_n``, which carry the same information ``H^T H`` and ``H^T z`` (so the
same posterior) at the cost ``O(m n^2)`` instead of the ``O(m^3)`` inverse of the
m x m innovation covariance.

Frame-specific parameters (augment, update, marginalise)
--------------------------------------------------------
With frame parameters ``f_k`` (the attitude correction of frame ``k``), the state
is augmented for that frame only: ``[g; f_k]`` with covariance
``blockdiag(P_g, P_xi,k)``, ``P_xi,k`` the a priori attitude covariance of eq 41
(``problem.frame_prior_cov``) centred on ``problem.frame_prior_mean``. After the
frame's update the ``f_k`` block is marginalised out (the global mean and
covariance are the leading blocks) and its filtered posterior is kept. The cost
per frame therefore does not grow with the number of frames. Because later frames
inform ``f_k`` only through ``g``, the frame estimates conditioned on *all* frames
follow from the final global posterior by a Rauch-Tung-Striebel step,

    f_k = f_k|k + C_k (g_k|K - g_k|k),     C_k = P_fg,k|k P_gg,k|k^-1,
    P_ff,k = P_ff,k|k + C_k (P_gg,k|K - P_gg,k|k) C_k^T,

which is what a batch or Schur solution returns. The filtered values are kept
in ``result.extra``.

Priors
------
The filter needs a proper initial covariance. Free global parameters take their
:class:`~alignest.params.Prior`; frame parameters take the eq-41 prior of the
problem (or, without one, their ``Param`` priors). A parameter with no prior gets
the **diffuse** 1-sigma ``diffuse`` (parameter units) centred on its initial
value, or the estimator raises :class:`~alignest.errors.InputError` naming it.
With the same priors and a linear model the filter reproduces the batch (and
Schur) least-squares solution. A diffuse prior only approximates a batch solution
without a prior: the estimate is pulled towards the initial value by about
``(posterior sigma / diffuse)^2`` of its distance, in sigmas. It must not be too
large either: the covariance-form update works with ``S = H P H^T + I``, whose
condition number grows as ``diffuse^2``, and loses accuracy when ``diffuse`` is
many orders of magnitude wider than the best-determined posterior sigma. For the
order-3 sensor of the tests (posterior sigmas from 1.5e-4 rad for theta to 0.09
for the cubic coefficients) ``diffuse = 10`` is about 1e-4 sigma from the
unconstrained batch solution, ``diffuse = 100`` 0.2 sigma. When the parameters'
scales differ widely, give ``diffuse`` per parameter (``{name: 1-sigma}``).

Nonlinear model
---------------
With ``iterated=True`` each frame update is the iterated extended Kalman update
(a Gauss-Newton iteration on the frame's posterior): relinearise the frame's rows
about the current iterate ``x_i``, update from the same prediction
``(x^-, P^-)`` with the pseudo-measurement ``r(x_i) + H(x_i) x_i``, until the
step ``max |x_i+1 - x_i| / sigma`` is below ``update_tol``. With
``max_passes > 1`` the whole filter is re-run, every frame linearised about the
previous pass's smoothed estimates (globals and that frame's parameters) and
started again from the priors: each such pass is exactly one Gauss-Newton step of
the batch problem, so the passes converge to the nonlinear batch solution.

Process noise
-------------
A random walk on the globals (thermal flexure of the alignment) adds
``Q`` between consecutive frames (``process_noise``, parameter units^2 per
frame) or ``Q_rate (t_k - t_k-1)`` (``process_noise_rate`` with
``frame_times``, parameter units^2 per unit time). The reported global estimate
and covariance are then those at the last frame; the smoothed global track is in
``result.extra``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import filterpy.kalman as fk
import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import InputError
from .checks import DENSE_LIMIT, check_observability
from .problem import MeasurementProblem
from .result import EstimationResult, build_result

__all__ = ["KalmanGlobalEstimator", "solve_kalman"]

#: A process-noise specification: variance for every global parameter, per-parameter
#: variances (array of shape (n_g,) or mapping name -> variance) or a full matrix.
ProcessNoise = float | ArrayLike | Mapping[str, float]


# -- priors and process noise ---------------------------------------------------------------
@dataclass(frozen=True)
class _Priors:
    g_mean: np.ndarray  # (n_g,)
    g_cov: np.ndarray  # (n_g, n_g)
    f_mean: np.ndarray  # (K, n_f)
    f_cov: np.ndarray  # (K, n_f, n_f)
    n_prior: int  # prior pseudo-measurements counted in dof by build_result


def _check_positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {value!r}") from exc
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _diffuse_variances(diffuse, names: tuple[str, ...], have_prior: np.ndarray,
                       suffix: str = "") -> tuple[np.ndarray, list[str]]:
    """Diffuse variances for the parameters ``names`` without a prior, and those left over."""
    var = np.full(len(names), np.nan)
    for i, name in enumerate(names):
        if have_prior[i]:
            continue
        if isinstance(diffuse, Mapping):
            if name in diffuse:
                var[i] = diffuse[name] ** 2
        elif diffuse is not None:
            var[i] = diffuse**2
    missing = [n + suffix for n, v, h in zip(names, var, have_prior, strict=True)
               if not h and np.isnan(v)]
    return var, missing


def _priors(problem: MeasurementProblem, diffuse) -> _Priors:
    lay = problem.layout
    k, nf = problem.n_frames, lay.n_free_frame
    if isinstance(diffuse, Mapping):
        unknown = sorted(set(diffuse) - set(lay.free_global) - set(lay.free_frame))
        if unknown:
            raise InputError(f"diffuse: unknown free parameter(s) {unknown}; free parameters "
                             f"are {list(lay.free_global + lay.free_frame)}")
    g_mean = lay.initial_global()
    g_var = np.full(lay.n_free_global, np.nan)
    idx, mean, sig = lay.priors()
    g_mean[idx], g_var[idx] = mean, sig**2
    n_prior = len(idx)
    d_var, missing = _diffuse_variances(diffuse, lay.free_global, ~np.isnan(g_var))
    g_var = np.where(np.isnan(g_var), d_var, g_var)
    if problem.frame_prior_cov is not None:
        f_mean = np.array(problem.frame_prior_mean, dtype=float)
        f_cov = np.array(problem.frame_prior_cov, dtype=float)
    else:
        f_mean = lay.initial_frame(k).copy()
        f_var = np.full(nf, np.nan)
        fidx, fmean, fsig = lay.frame_priors()
        f_mean[:, fidx], f_var[fidx] = fmean, fsig**2
        n_prior += k * len(fidx)
        d_var, f_missing = _diffuse_variances(diffuse, lay.free_frame, ~np.isnan(f_var),
                                              " (frame)")
        missing += f_missing
        f_cov = np.broadcast_to(np.diag(np.where(np.isnan(f_var), d_var, f_var)),
                                (k, nf, nf)).copy()
    if missing:
        raise InputError(
            f"the Kalman filter needs an initial covariance for every free parameter; "
            f"{missing} have no prior. Give them priors (Layout.with_prior, or "
            f"frame_prior_cov of the problem, eq 41) or pass diffuse=<1-sigma> "
            f"(a number or {{name: 1-sigma}})"
        )
    if nf:
        try:
            np.linalg.cholesky(f_cov)
        except np.linalg.LinAlgError:
            bad = [i for i in range(k) if np.any(np.linalg.eigvalsh(f_cov[i]) <= 0)]
            raise InputError(
                f"frame prior covariance (eq 41) of frame(s) {bad[:10]} is not positive "
                "definite"
            ) from None
    return _Priors(g_mean, np.diag(g_var), f_mean, f_cov, n_prior)


def _noise_matrix(spec: ProcessNoise, names: tuple[str, ...], label: str) -> np.ndarray:
    """Process-noise matrix (n_g, n_g) from a scalar, diagonal, mapping or matrix."""
    n = len(names)
    if isinstance(spec, Mapping):
        unknown = sorted(set(spec) - set(names))
        if unknown:
            raise InputError(f"{label}: unknown global parameter(s) {unknown}; free global "
                             f"parameters are {list(names)}")
        diag = np.zeros(n)
        for name, v in spec.items():
            diag[names.index(name)] = as_finite_array(v, f"{label}[{name!r}]")
        q = np.diag(diag)
    else:
        a = as_finite_array(spec, label)
        if a.ndim == 0:
            q = float(a) * np.eye(n)
        elif a.shape == (n,):
            q = np.diag(a)
        elif a.shape == (n, n):
            if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
                raise InputError(f"{label} must be symmetric")
            q = a.copy()
        else:
            raise InputError(f"{label} must be a scalar, shape ({n},) or ({n}, {n}) for the "
                             f"free globals {list(names)}, got shape {a.shape}")
    if n and np.min(np.linalg.eigvalsh(q)) < -1e-12 * max(np.max(np.abs(q)), 1e-300):
        raise InputError(f"{label} must be positive semi-definite (variances >= 0)")
    return q


def _process_noise(problem: MeasurementProblem, process_noise, process_noise_rate,
                   frame_times) -> np.ndarray | None:
    """Noise added before each frame, shape (K, n_g, n_g) (entry 0 is zero), or None."""
    names, k = problem.layout.free_global, problem.n_frames
    if process_noise is not None and process_noise_rate is not None:
        raise InputError("give process_noise (per frame) or process_noise_rate (per unit time), "
                         "not both")
    if frame_times is not None and process_noise_rate is None:
        raise InputError("frame_times is only used with process_noise_rate")
    if process_noise is None and process_noise_rate is None:
        return None
    if not names:
        raise InputError("process noise needs free global parameters; the problem has none")
    qs = np.zeros((k, len(names), len(names)))
    if process_noise is not None:
        qs[1:] = _noise_matrix(process_noise, names, "process_noise")
        return qs
    if frame_times is None:
        raise InputError("process_noise_rate needs frame_times (one time per frame)")
    t = as_finite_array(frame_times, "frame_times")
    if t.shape != (k,):
        raise InputError(f"frame_times must have shape ({k},), got {t.shape}")
    dt = np.diff(t)
    if np.any(dt < 0):
        i = int(np.argmax(dt < 0)) + 1
        raise InputError(f"frame_times must be non-decreasing in frame order; frame {i} at "
                         f"{t[i]!r} precedes frame {i - 1} at {t[i - 1]!r}")
    qs[1:] = dt[:, None, None] * _noise_matrix(process_noise_rate, names, "process_noise_rate")
    return qs


# -- one pass of the filter -------------------------------------------------------------------
@dataclass(frozen=True)
class _Pass:
    g: np.ndarray  # (K, n_g) filtered globals after frame k
    pg: np.ndarray  # (K, n_g, n_g)
    f: np.ndarray  # (K, n_f) filtered frame estimates
    pff: np.ndarray  # (K, n_f, n_f)
    pfg: np.ndarray  # (K, n_f, n_g)
    update_iterations: np.ndarray  # (K,)
    update_converged: np.ndarray  # (K,) bool
    g_smooth: np.ndarray  # (K, n_g) globals at frame k given all frames
    pg_smooth: np.ndarray
    f_smooth: np.ndarray  # (K, n_f) frame estimates given all frames
    pff_smooth: np.ndarray


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def _run_pass(problem: MeasurementProblem, pri: _Priors, qs: np.ndarray | None, *,
              f_start: np.ndarray, lin_g: np.ndarray | None, lin_f: np.ndarray | None,
              iterated: bool, max_update_iterations: int, update_tol: float) -> _Pass:
    """Filter every frame once, then smooth.

    ``lin_g`` / ``lin_f`` (per frame) fix the linearisation point (multi-pass);
    without them frame ``k`` is linearised about the prediction ``[g_k|k-1; f_start_k]``
    and, if ``iterated``, relinearised about each iterate.
    """
    lay = problem.layout
    k_frames, ng, nf = problem.n_frames, lay.n_free_global, lay.n_free_frame
    n = ng + nf
    g_out, pg_out = np.zeros((k_frames, ng)), np.zeros((k_frames, ng, ng))
    f_out, pff_out = np.zeros((k_frames, nf)), np.zeros((k_frames, nf, nf))
    pfg_out = np.zeros((k_frames, nf, ng))
    its = np.zeros(k_frames, dtype=int)
    conv = np.ones(k_frames, dtype=bool)
    f_work = np.array(f_start, dtype=float)  # per-frame linearisation values of f
    x_g, p_g = pri.g_mean.copy(), pri.g_cov.copy()
    fixed = lin_g is not None
    for k in range(k_frames):
        if qs is not None and k > 0:
            x_g, p_g = fk.predict(x_g, p_g, F=np.eye(ng), Q=qs[k])
        x0 = np.concatenate([x_g, pri.f_mean[k]])
        p0 = np.zeros((n, n))
        p0[:ng, :ng] = p_g
        p0[ng:, ng:] = pri.f_cov[k]
        rows = problem.frame_rows(k)
        x, p = x0, p0
        if len(rows):
            x_lin = np.concatenate([lin_g[k], lin_f[k]]) if fixed else \
                np.concatenate([x_g, f_work[k]])
            eye_m = np.eye(min(len(rows) * problem.model.n_out, n))
            for it in range(1, max_update_iterations + 1):
                f_work[k] = x_lin[ng:]
                lin = problem.linearize(x_lin[:ng], f_work, rows)
                h = np.concatenate([lin.jg, lin.jf], axis=2).reshape(-1, n)
                z = lin.r.reshape(-1) + h @ x_lin
                if len(z) > n:  # exact compression to n rows: same H^T H and H^T z
                    q, h = np.linalg.qr(h)
                    z = q.T @ z
                x, p = fk.update(x0, p0, z, eye_m, h)  # filterpy, Joseph form
                its[k] = it
                if fixed or not iterated:
                    break
                step = np.max(np.abs(x - x_lin) / np.sqrt(np.diag(p)))
                x_lin = x
                if step < update_tol:
                    break
            else:
                conv[k] = False
        p = _sym(p)
        x_g, p_g = x[:ng], p[:ng, :ng]
        g_out[k], pg_out[k] = x_g, p_g
        f_out[k], pff_out[k], pfg_out[k] = x[ng:], p[ng:, ng:], p[ng:, :ng]
        f_work[k] = x[ng:]
    # globals at every frame given all frames: constant state -> the final posterior;
    # random walk -> filterpy's Rauch-Tung-Striebel smoother over the global track
    if qs is None or k_frames == 1:
        g_s = np.broadcast_to(g_out[-1], g_out.shape).copy()
        pg_s = np.broadcast_to(pg_out[-1], pg_out.shape).copy()
    else:
        fs = np.broadcast_to(np.eye(ng), (k_frames, ng, ng))
        q_next = np.concatenate([qs[1:], np.zeros((1, ng, ng))])
        g_s, pg_s, _, _ = fk.rts_smoother(g_out, pg_out, fs, q_next)
        pg_s = _sym(pg_s)
    if nf and ng:
        c = np.swapaxes(np.linalg.solve(pg_out, np.swapaxes(pfg_out, 1, 2)), 1, 2)
        f_s = f_out + np.einsum("kfg,kg->kf", c, g_s - g_out)
        pff_s = _sym(pff_out + c @ (pg_s - pg_out) @ np.swapaxes(c, 1, 2))
    else:
        f_s, pff_s = f_out.copy(), pff_out.copy()
    return _Pass(g_out, pg_out, f_out, pff_out, pfg_out, its, conv, g_s, pg_s, f_s, pff_s)


def _pass_step(a: _Pass, b: _Pass) -> float:
    """Largest change between two passes' smoothed estimates, in posterior sigmas of ``b``."""
    steps = [0.0]
    if a.g_smooth.size:
        sg = np.sqrt(np.diagonal(b.pg_smooth, axis1=1, axis2=2))
        steps.append(float(np.max(np.abs(b.g_smooth - a.g_smooth) / sg)))
    if a.f_smooth.size:
        sf = np.sqrt(np.diagonal(b.pff_smooth, axis1=1, axis2=2))
        steps.append(float(np.max(np.abs(b.f_smooth - a.f_smooth) / sf)))
    return max(steps)


#: above this many Jacobian entries (rows x outputs x free parameters) the check of
#: :func:`_check_determinable` uses the Schur blocks instead of the dense Jacobian
_DENSE_CHECK_ENTRIES = 2_000_000


def _check_determinable(problem: MeasurementProblem, pri: _Priors) -> None:
    """The batch estimators' data and observability checks, at the filter's start.

    ``Param`` priors on every free frame parameter (which the filter accepts in
    place of an eq-41 frame prior) are handed to the check as that frame prior.
    """
    lay = problem.layout
    k = problem.n_frames
    fidx, _, _ = lay.frame_priors()
    if len(fidx) and problem.frame_prior_cov is None:
        if len(fidx) < lay.n_free_frame:
            return  # a partial frame prior cannot be counted: documented, skipped
        stripped = lay
        for n in lay.free_frame:
            stripped = stripped._replace(n, prior=None)
        problem = dataclasses.replace(problem, layout=stripped,
                                      frame_prior_mean=pri.f_mean, frame_prior_cov=pri.f_cov)
        lay = stripped
    entries = problem.n_measurements * (lay.n_free_global + k * lay.n_free_frame)
    check_observability(problem, pri.g_mean, lay.initial_frame(k),
                        dense_limit=DENSE_LIMIT if entries <= _DENSE_CHECK_ENTRIES else 0)


# -- public API --------------------------------------------------------------------------------
@dataclass(frozen=True)
class KalmanGlobalEstimator:
    """Kalman filter over the global parameters, frame blocks augmented then marginalised.

    Parameters
    ----------
    diffuse : float or mapping of str to float, optional
        1-sigma (parameter units: rad, focal-plane units) of the initial
        covariance of every free parameter that has no prior, or
        ``{name: 1-sigma}`` for some of them. Without it every free global
        parameter needs a :class:`~alignest.params.Prior` and every frame
        parameter the problem's eq-41 prior (or a ``Param`` prior). See the module
        notes for how large it may be.
    process_noise : float, array_like or mapping, optional
        Random-walk variance of the globals added between consecutive frames
        (parameter units^2 per frame): a scalar for every global, shape
        ``(n_g,)`` per global, ``(n_g, n_g)`` a full matrix, or
        ``{name: variance}`` (others zero).
    process_noise_rate : float, array_like or mapping, optional
        The same per unit time (parameter units^2 per time unit); needs
        ``frame_times`` in :meth:`solve`. Exclusive with ``process_noise``.
    iterated : bool
        Iterated extended Kalman update (relinearise each frame about the iterate
        until the step is below ``update_tol``). Otherwise each frame is
        linearised once, about the filter's prediction.
    max_update_iterations : int
        Iterations allowed per frame update.
    update_tol : float
        Convergence of the iterated update: largest step in posterior sigmas.
    max_passes : int
        Filter passes. Passes after the first linearise every frame about the
        previous pass's smoothed estimates (one batch Gauss-Newton step each).
    pass_tol : float
        Convergence of the passes: largest change of any global or frame estimate
        between passes, in posterior sigmas. The passes also stop (status
        ``"stalled"``) when the change no longer decreases, which happens at the
        rounding floor of the covariance-form update (about 1e-9 sigma).
    check : bool
        Before filtering, check (as the batch and Schur estimators do) that the
        measurements plus the informative priors (``Param`` priors, the eq-41
        frame prior, or ``Param`` priors on *every* frame parameter; ``diffuse`` is
        an initialisation, not information) are enough for the free parameters and
        determine every combination of them, linearised where the filter starts:
        raise :class:`~alignest.errors.InsufficientDataError` or
        :class:`~alignest.errors.UnobservableError` naming the null-space
        combination, instead of returning the prior where the data say nothing.
        Frames without a prior then need as many scalar measurements as they have
        parameters. With ``Param`` priors on only some frame parameters the check
        is skipped (it cannot count a partial frame prior).
    """

    diffuse: float | Mapping[str, float] | None = None
    process_noise: ProcessNoise | None = None
    process_noise_rate: ProcessNoise | None = None
    iterated: bool = True
    max_update_iterations: int = 20
    update_tol: float = 1e-6
    max_passes: int = 1
    pass_tol: float = 1e-6
    check: bool = True

    def __post_init__(self):
        if isinstance(self.diffuse, Mapping):
            object.__setattr__(self, "diffuse", {
                str(n): _check_positive(v, f"diffuse[{n!r}]") for n, v in self.diffuse.items()})
        elif self.diffuse is not None:
            object.__setattr__(self, "diffuse", _check_positive(self.diffuse, "diffuse"))
        for name in ("max_update_iterations", "max_passes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        _check_positive(self.update_tol, "update_tol")
        _check_positive(self.pass_tol, "pass_tol")

    def solve(self, problem: MeasurementProblem, *,
              frame_times: ArrayLike | None = None) -> EstimationResult:
        """Filter the problem's frames in order and return the estimate.

        Parameters
        ----------
        problem : MeasurementProblem
            Linearisation starts at the layout's initial values (frame
            parameters) and at the prior means (globals).
        frame_times : array_like, shape (n_frames,), optional
            Time of each frame (any unit, non-decreasing in frame order), for
            ``process_noise_rate``.

        Returns
        -------
        EstimationResult
            ``method="kalman"``. ``x``, ``covariance``: the global estimate and
            covariance after the last frame. ``frame_values``,
            ``frame_covariance``: each frame's estimate given all frames
            (smoothed). ``iterations``: filter passes. ``extra`` holds
            ``"filtered_frame_values"``, ``"filtered_frame_covariance"`` (given
            frames ``0..k``), ``"global_track"``, ``"global_track_covariance"``
            (globals at each frame given all frames), ``"filtered_global_track"``,
            ``"update_iterations"`` (per frame, last pass), ``"pass_steps"`` and
            ``"variant"``.
        """
        if not isinstance(problem, MeasurementProblem):
            raise InputError(f"problem must be a MeasurementProblem, got {type(problem).__name__}")
        lay = problem.layout
        if lay.n_free_global + lay.n_free_frame == 0:
            raise InputError("the problem has no free parameters to estimate")
        pri = _priors(problem, self.diffuse)
        if self.check:
            _check_determinable(problem, pri)
        qs = _process_noise(problem, self.process_noise, self.process_noise_rate, frame_times)
        kw = dict(iterated=self.iterated, max_update_iterations=self.max_update_iterations,
                  update_tol=self.update_tol)
        f_start = lay.initial_frame(problem.n_frames)
        cur = _run_pass(problem, pri, qs, f_start=f_start, lin_g=None, lin_f=None, **kw)
        first_converged = bool(np.all(cur.update_converged))
        steps: list[float] = []
        passes = 1
        while passes < self.max_passes:
            nxt = _run_pass(problem, pri, qs, f_start=f_start, lin_g=cur.g_smooth,
                            lin_f=cur.f_smooth, **kw)
            steps.append(_pass_step(cur, nxt))
            cur, passes = nxt, passes + 1
            if steps[-1] < self.pass_tol or (len(steps) > 1 and steps[-1] >= steps[-2]):
                break
        variant = "iterated-ekf" if self.iterated else "ekf"
        if self.max_passes > 1:
            converged = steps[-1] < self.pass_tol
            stalled = not converged and passes < self.max_passes
            status = "converged" if converged else ("stalled" if stalled else "max-iterations")
            change = f"the last pass changed the estimate by {steps[-1]:.3g} sigma"
            message = (
                f"converged after {passes} filter passes: {change} < pass_tol = "
                f"{self.pass_tol:g}" if converged else
                f"stalled after {passes} filter passes: {change}, no less than the pass "
                f"before (rounding level?), and >= pass_tol = {self.pass_tol:g}" if stalled
                else f"stopped after max_passes = {self.max_passes} filter passes without "
                f"converging: {change} >= pass_tol = {self.pass_tol:g}")
        elif self.iterated:
            converged = first_converged
            status = "converged" if converged else "max-iterations"
            n_bad = int(np.sum(~cur.update_converged))
            message = ("converged in one iterated-EKF pass: every frame update converged"
                       if converged else
                       f"stopped after one iterated-EKF pass: {n_bad} frame update(s) reached "
                       f"max_update_iterations = {self.max_update_iterations} without "
                       "converging")
        else:
            converged, status = True, "linear"
            message = ("one EKF pass, each frame linearised once at the prediction "
                       "(exact for a linear model)")
        extra = {
            "variant": variant,
            "passes": passes,
            "pass_steps": steps,
            "update_iterations": cur.update_iterations,
            "filtered_frame_values": cur.f,
            "filtered_frame_covariance": cur.pff,
            "filtered_global_track": cur.g,
            "global_track": cur.g_smooth,
            "global_track_covariance": cur.pg_smooth,
            "process_noise": qs is not None,
        }
        return build_result(
            problem, method="kalman", g=cur.g[-1], cov_g=cur.pg[-1],
            f=cur.f_smooth if lay.n_free_frame else None,
            cov_f=cur.pff_smooth if lay.n_free_frame else None,
            iterations=passes, converged=converged, status=status, message=message,
            n_prior=pri.n_prior, extra=extra,
        )


def solve_kalman(problem: MeasurementProblem, *, frame_times: ArrayLike | None = None,
                 **options) -> EstimationResult:
    """Kalman-filter estimate of ``problem`` (functional form of :class:`KalmanGlobalEstimator`).

    Parameters
    ----------
    problem : MeasurementProblem
    frame_times : array_like, shape (n_frames,), optional
        Frame times, for ``process_noise_rate``.
    **options
        :class:`KalmanGlobalEstimator` parameters (``diffuse``, ``process_noise``,
        ``process_noise_rate``, ``iterated``, ``max_update_iterations``,
        ``update_tol``, ``max_passes``, ``pass_tol``, ``check``).

    Returns
    -------
    EstimationResult
        See :meth:`KalmanGlobalEstimator.solve`.

    Examples
    --------
    >>> import numpy as np
    >>> from alignest.simulation.synthetic import focal_plane_problem
    >>> s = focal_plane_problem(np.random.default_rng(1), n_frames=5, order=2,
    ...                         attitude="estimated", frame_prior_sigma=1e-3)
    >>> res = solve_kalman(s.problem, diffuse=1.0, max_passes=3)
    >>> res.method, res.frame_values.shape
    ('kalman', (5, 3))
    """
    return KalmanGlobalEstimator(**options).solve(problem, frame_times=frame_times)
