"""The ``focal-plane`` scenario kind: the Shuster & Lopes (1994) sensor and its methods engine.

Simulation
----------
Each experiment draws, from its own random stream, ``stars_per_frame`` a priori
focal-plane points per frame (:func:`~alignest.geometry.star_field.
sample_focal_plane`) and measures them through the exact nonlinear model
(eq 29: collinearity rotation, eq 15, then the polynomial distortion, eq 10;
:func:`~alignest.instruments.shuster_lopes.sensor_chain`) at the truth, with
isotropic Gaussian noise of ``sigma = radians(noise_deg)`` per focal-plane axis
(eq 51). Every method of the scenario sees the same data in an experiment.

Methods engine
--------------
All experiments of a chunk are solved together, vectorised along a leading axis
(loops run over frames and Gauss-Newton iterations only; the random draws take
one call per experiment on its own stream). Each update is a Gauss-Newton
least-squares fit of the exact model with its analytic Jacobian, on the free
parameters of the method's :class:`~alignest.params.Layout` (constraint set as
fixed and tied parameters, ``full = T @ free + c``). For speed the model and the
normal equations ``J^T J``, ``J^T r`` are written out here
(:meth:`FocalPlaneEngine.forward`, :meth:`FocalPlaneEngine.normal_equations`)
rather than going through the generic :class:`~alignest.transforms.base.Chain`;
the tests check them against the chain's output and Jacobians to rounding. An
experiment stops iterating as soon as it has converged to the solver tolerance
(1e-10 rad by default; see :meth:`FocalPlaneEngine._solve`); the others go on.
The harness runs it with one BLAS thread (its matrices are small).

Where the work goes (the compiled kernels are in
:mod:`alignest.simulation._fp_kernels`): an update of the rotation alone
(distortion held) makes only the rotation rows and the residual and sums them
into the 3x3 normal equations as it goes; an update of the distortion alone
(rotation held) is linear, one pass for the monomials' Gram matrix and their
products with the residual and one solve, with no verification iteration; a ``simultaneous``
method with known attitude has independent frames, so all its experiment-frame
pairs are solved as one problem (in cache-sized blocks), every frame from the a
priori point, where the normal equations are evaluated once for all methods
(and are the truth's when the a priori point is the truth). The prediction at
the estimates re-uses each update's own rotations (at its last linearisation
point), and the two propagations run stacked. The estimators:

``alternating``
    frame ``k`` updates the schedule's group ``(k - 1) mod len`` from frame ``k``
    alone, holding the other parameters at their latest estimates (eqs 62-63).
``simultaneous``
    every free parameter from frame ``k`` alone (Method 3); with known attitude
    every frame starts from the a priori point (the result does not depend on
    the start, to the tolerance).
``batch``
    every free parameter from frames ``1..k`` jointly (re-solved each frame).
``kalman``
    the sequential form of ``batch``: an iterated information filter, the prior
    being the previous estimate and its information matrix (no process noise),
    updated with frame ``k`` (Gauss-Newton on prior + frame, which is the
    iterated extended Kalman measurement update). filterpy's filters are not
    vectorised over experiments, so this information-form update is written
    here, batched over experiments.

With ``attitude = "estimated"`` the three angles are frame-specific (an
attitude correction per frame, eq 46) and always estimated from their own
frame: they are eliminated per frame in closed form (Schur complement) and the
schedule's groups govern the global (distortion) parameters.

Prediction
----------
For every method the engine propagates the covariance linearly through the
updates (:meth:`FocalPlaneEngine.propagate`) with each experiment's own star
geometry: ``s_k = A_k s_{k-1} + B_k v_k`` (``A_k``, ``B_k`` from the Gauss-Newton
normal equations of the update), ``P_k = A_k P_{k-1} A_k^T + B_k B_k^T`` (whitened
noise), twice: linearised at the truth (:meth:`FocalPlaneEngine.predict`) and at
each experiment's current estimates (every update's result, where the estimator
linearises, as an extended Kalman filter does; for an iterated update its last
linearisation point, within the solver tolerance of the result). The reported
prediction is the mean of the two: for an error ``s = g e + e^T H e / 2`` passed on from a walked
error ``e ~ N(0, P)``, ``Var s = g P g^T + tr(HPHP) / 2``, which the truth's
linearisation misses and the estimates' counts twice (``E[A(e) P A(e)^T]`` with
``A(e) = g + e^T H``). The harness averages over experiments (``predicted_std``,
``predicted_std_at_truth``, ``predicted_std_at_estimates``).

With ``[solver] model = "linearised"`` the estimators fit the paper's linear
model (eq 53, :meth:`FocalPlaneEngine.linearised_model`): every update is one
linear least-squares step and both linearisations are its constant Jacobian.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ConvergenceError, InputError, UnobservableError
from ..geometry.monomials import MAX_ORDER, coefficient_names, exponents
from ..geometry.star_field import STAR_DISTRIBUTIONS, sample_focal_plane
from ..instruments.shuster_lopes import THETA_NAMES, sensor_chain, sensor_layout
from ..params import Layout
from . import _fp_kernels as _k
from .kinds import ChunkEstimates, ScenarioKind, register_kind
from .progress import report

__all__ = ["FocalPlaneSensor", "FocalPlaneTruth", "FocalPlaneKind", "FocalPlaneEngine",
           "MethodPlan"]


@dataclass(frozen=True)
class FocalPlaneSensor:
    """The ``[sensor]`` table of a focal-plane scenario.

    Attributes
    ----------
    fov_deg : float
        Full width of the square field, degrees.
    stars_per_frame : int
    noise_deg : float
        1-sigma measurement noise per focal-plane axis, degrees (applied as
        ``radians(noise_deg)`` focal-plane units).
    distortion_order : int
        Polynomial order (0-9).
    star_distribution : {"uniform-angle", "uniform-focal-plane"}
    """

    fov_deg: float
    stars_per_frame: int
    noise_deg: float
    distortion_order: int
    star_distribution: str = "uniform-angle"

    @property
    def sigma(self) -> float:
        """Noise per axis in focal-plane units."""
        return math.radians(self.noise_deg)


@dataclass(frozen=True)
class FocalPlaneTruth:
    """The ``[truth]`` table: true rotation (degrees) and distortion coefficients.

    Attributes
    ----------
    theta_deg : tuple of 3 float
        True alignment (attitude "known") or attitude correction of every frame
        (attitude "estimated"), degrees.
    distortion : tuple of (name, value)
        Non-zero true coefficients, focal-plane units.
    """

    theta_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    distortion: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class MethodPlan:
    """A method resolved against the model: layout and update groups.

    Attributes
    ----------
    name, estimator : str
    layout : Layout
    groups : tuple of ndarray of int
        Indices into the free global vector updated on each step of the
        schedule (alternating only).
    group_names : tuple of tuple of str
    constraints : str
        Constraint-set label (for messages).
    """

    name: str
    estimator: str
    layout: Layout
    groups: tuple[np.ndarray, ...]
    group_names: tuple[tuple[str, ...], ...]
    constraints: str = ""

    @property
    def tg(self) -> np.ndarray:
        return self.layout.T_global

    @property
    def tf(self) -> np.ndarray:
        return self.layout.T_frame

    @property
    def offset(self) -> np.ndarray:
        return np.asarray(self.layout.offset, dtype=float)

    def split(self, frame_index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(updated globals, held globals, updated state indices) on a frame."""
        key = frame_index % len(self.groups) if self.estimator == "alternating" else 0
        cache = self.__dict__.setdefault("_split_cache", {})
        if key not in cache:
            ng, nf = self.layout.n_free_global, self.layout.n_free_frame
            sel = self.group(frame_index)
            rest = np.setdiff1d(np.arange(ng), sel)
            cache[key] = (sel, rest, np.concatenate([sel, ng + np.arange(nf)]).astype(int))
        return cache[key]

    def group(self, frame_index: int) -> np.ndarray:
        """Free global indices updated on 0-based frame ``frame_index``."""
        if self.estimator == "alternating":
            return self.groups[frame_index % len(self.groups)]
        return np.arange(self.layout.n_free_global)


def _resolve_group(words: Sequence[str], layout: Layout, order: int, source: str,
                   method: str) -> tuple[np.ndarray, tuple[str, ...]]:
    coeffs = coefficient_names(order)
    names: list[str] = []
    for w in words:
        if w == "theta":
            names += list(THETA_NAMES)
        elif w == "distortion":
            names += list(coeffs)
        elif w in layout.names:
            p = layout.param(w)
            if not p.is_free:
                how = "fixed" if p.fixed else "tied"
                raise InputError(f"{source}: [[method]] {method!r} schedule names {w!r}, which "
                                 f"the method's constraint set keeps {how}; name the free "
                                 "parameters (or the group words 'theta', 'distortion')")
            names.append(w)
        else:
            raise InputError(f"{source}: [[method]] {method!r} schedule: unknown parameter or "
                             f"group {w!r}; parameters: {list(layout.names)}, groups: "
                             "'theta', 'distortion'")
    keep = [n for n in dict.fromkeys(names) if n in layout.free_global]
    frame_only = [n for n in dict.fromkeys(names) if n in layout.free_frame]
    if not keep and not frame_only:
        raise InputError(f"{source}: [[method]] {method!r} schedule group {list(words)} has no "
                         "free parameter under the method's constraint set")
    return np.array([layout.free_global.index(n) for n in keep], dtype=int), tuple(keep)


# Taylor coefficients in s = |theta|^2 of A = sin(t)/t, B = (1 - cos t)/t^2 and
# C = (t - sin t)/t^3; 10 terms reach rounding for s < 0.25
_NSER = 10
_A_SER = np.array([(-1.0) ** k / math.factorial(2 * k + 1) for k in range(_NSER)])
_B_SER = np.array([(-1.0) ** k / math.factorial(2 * k + 2) for k in range(_NSER)])
_C_SER = np.array([(-1.0) ** k / math.factorial(2 * k + 3) for k in range(_NSER)])


_ABC_SER = np.stack([_A_SER, _B_SER, _C_SER], axis=-1)  # (n_terms, 3)


def _rotation_and_left_jacobian(theta: np.ndarray):
    """``R(theta)`` and ``M(theta)`` with ``dR/dtheta_k = [[M e_k]] R`` (eq 12 convention).

    With ``K = [[theta]]`` (eq 12), ``t = |theta|``:
    ``R = exp(K) = I + A K + B K^2`` (eq 11) and ``M = I + B K + C K^2`` with
    ``A = sin t / t``, ``B = (1 - cos t) / t^2``, ``C = (t - sin t) / t^3`` (the
    left Jacobian of the rotation group, written for Shuster's ``[[.]]``, the
    negative of the usual cross-product matrix). A change ``d theta`` of the
    rotation vector is the further small rotation ``delta = M d theta`` applied
    after ``R``, so the per-star derivative of the collinearity map is eq 59 at
    the rotated point, times ``M``. ``A``, ``B``, ``C`` come from their Taylor
    series in ``s = t^2`` (as many terms as rounding needs) below ``t = 0.5``
    (compiled: :func:`._fp_kernels.rotations`). Tested against
    :func:`~alignest.geometry.rotations.rotation_matrix_derivatives`.

    Returns
    -------
    r, m : ndarray, shape (..., 3, 3)
    """
    return _k.rotations(theta, _ABC_SER)


def _project(x: np.ndarray, ta: np.ndarray, tb: np.ndarray | None = None) -> np.ndarray:
    """``ta^T x tb`` for a stack ``x`` (..., n, n) (:func:`._fp_kernels.project`)."""
    return _k.project(x, ta, tb)


def _solve(n: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``n^-1 b`` for stacks of small symmetric positive definite systems (normal
    matrices) ``n`` (..., m, m), ``b`` (..., m, k): division for 1x1, Cholesky otherwise
    (:func:`._fp_kernels.spd_solve`; NaN where ``n`` is not positive definite, which
    the callers report)."""
    if n.shape[-1] == 1:
        return b / n
    return _k.spd_solve(n, b)


def _spd_inverse(n: np.ndarray, where: str = "") -> np.ndarray:
    """Inverses of a stack of symmetric positive definite matrices (Cholesky,
    :func:`._fp_kernels.spd_inverse`); ``where`` (e.g. method and frame) leads the
    error message.

    Raises
    ------
    ConvergenceError
        A matrix is not positive definite (an information matrix has lost rank).
    """
    out = _k.spd_inverse(n)
    if not np.all(np.isfinite(out)):
        bad = int(np.argmax(~np.all(np.isfinite(out.reshape(len(out), -1)), axis=1)))
        raise ConvergenceError(f"{where}an information matrix of the covariance propagation "
                               f"(row {bad} of the stack) is not positive definite: the "
                               "parameters lost observability")
    return out


class FocalPlaneKind(ScenarioKind):
    """Scenario kind ``focal-plane``: reads ``[sensor]`` and ``[truth]``."""

    name = "focal-plane"
    sections = ("sensor", "truth")

    def parse(self, tables, source):
        st = tables["sensor"]
        from .._validation import check_fov_deg

        fov = st.number("fov_deg", positive=True, below=180.0)
        check_fov_deg(fov)
        sensor = FocalPlaneSensor(
            fov_deg=fov,
            stars_per_frame=st.integer("stars_per_frame", minimum=1, maximum=1_000_000),
            noise_deg=st.number("noise_deg", positive=True),
            distortion_order=st.integer("distortion_order", minimum=0, maximum=MAX_ORDER),
            star_distribution=st.string("star_distribution", "uniform-angle",
                                        choices=STAR_DISTRIBUTIONS),
        )
        tt = tables["truth"]
        theta = tt.numbers("theta_deg", 3, default=(0.0, 0.0, 0.0))
        dist = tt.table("distortion", "[truth.distortion]")
        names = coefficient_names(sensor.distortion_order)
        coeffs = []
        for k in list(dist.data):
            if k not in names:
                raise InputError(f"{source}: [truth.distortion] unknown key {k!r}: not a "
                                 f"coefficient of order {sensor.distortion_order} "
                                 f"(coefficients: {list(names)})")
            coeffs.append((k, dist.number(k)))
        dist.finish()
        return sensor, FocalPlaneTruth(theta, tuple(sorted(coeffs)))

    def parameter_names(self, scenario) -> tuple[str, ...]:
        return THETA_NAMES + coefficient_names(scenario.sensor.distortion_order)

    def memory_per_experiment(self, scenario) -> float:
        """Upper estimate of the engine's working memory per experiment of a chunk,
        bytes: per frame, 80 bytes per star (data, rows), 16 (n_full + 3) more per
        star with a ``batch`` method (all frames' rows at once), and the frames'
        normal equations (8 n_full^2, shared and per method). Measured peaks
        (tracemalloc) are 0.3 to 1 times it."""
        n_full = len(self.parameter_names(scenario))
        per_star = 80.0 + (16.0 * (n_full + 3) if any(m.estimator == "batch"
                                                     for m in scenario.methods) else 0.0)
        n_m = len(scenario.methods)
        return float(scenario.frames) * (per_star * scenario.sensor.stars_per_frame
                                         + 8.0 * n_full**2 * (1 + n_m) + 16.0 * n_full * n_m)

    def parameter_units(self, scenario) -> dict[str, str]:
        return {n: ("rad" if n in THETA_NAMES else "focal-plane units")
                for n in self.parameter_names(scenario)}

    def plans(self, scenario) -> tuple[MethodPlan, ...]:
        """Resolve every method of ``scenario`` (layouts, schedule groups)."""
        s = scenario.sensor
        out = []
        for m in scenario.methods:
            try:
                lay = sensor_layout(s.distortion_order, m.constraints,
                                    attitude=scenario.attitude, fov_deg=s.fov_deg,
                                    distribution=s.star_distribution)
            except InputError as exc:
                raise InputError(f"{scenario.source}: [[method]] {m.name!r} constraints: "
                                 f"{exc}") from None
            groups, gnames = [], []
            if m.estimator == "alternating":
                for words in m.schedule:
                    idx, nm = _resolve_group(words, lay, s.distortion_order, scenario.source,
                                             m.name)
                    groups.append(idx)
                    gnames.append(nm)
            out.append(MethodPlan(m.name, m.estimator, lay, tuple(groups), tuple(gnames),
                                  m.constraints_label))
        return tuple(out)

    def check(self, scenario) -> None:
        self.plans(scenario)
        self.check_output(scenario)
        if scenario.attitude == "estimated" and scenario.frames < 1:
            raise InputError(f"{scenario.source}: [frames] count must be >= 1")

    def engine(self, scenario) -> FocalPlaneEngine:
        return FocalPlaneEngine(scenario, self.plans(scenario))


class FocalPlaneEngine:
    """Vectorised simulation, estimation and prediction for a focal-plane scenario.

    Parameters
    ----------
    scenario : Scenario
    plans : tuple of MethodPlan
    """

    def __init__(self, scenario, plans: Sequence[MethodPlan]):
        s = scenario.sensor
        self.scenario = scenario
        self.plans = tuple(plans)
        self.order = s.distortion_order
        self.n_frames = scenario.frames
        self.n_stars = s.stars_per_frame
        self.sigma = s.sigma
        self.fov_deg = s.fov_deg
        self.distribution = s.star_distribution
        self.tolerance = scenario.solver.tolerance
        self.max_iterations = scenario.solver.max_iterations
        self.model = scenario.solver.model
        self.chain = sensor_chain(self.order)
        self.names = self.chain.param_names
        self._n_terms = (len(self.names) - 3) // 2
        self._exps = tuple(exponents(self.order))
        self._ei = np.array([i for i, _ in self._exps], dtype=np.int64)
        self._ej = np.array([j for _, j in self._exps], dtype=np.int64)
        truth = dict(scenario.truth.distortion)
        self.truth_full = np.array(
            [math.radians(v) for v in scenario.truth.theta_deg]
            + [truth.get(n, 0.0) for n in coefficient_names(self.order)])
        self._check_observable()
        _k.warm_up()  # before any process pool forks (workers inherit the compiled kernels)

    # -- model -----------------------------------------------------------------------
    def normal_equations(self, xy: np.ndarray, z: np.ndarray | None, p: np.ndarray,
                         blocks: str = "all"):
        """Whitened normal equations of each frame, summed over its stars.

        The exact model and its analytic Jacobian, written out for speed: the
        collinearity rotation (eq 15, ``x_m``, with ``dx_m/dtheta`` from the exact
        derivatives of ``R(theta)``; eq 59 at ``theta = 0``) followed by the
        polynomial distortion (eq 10; ``dz/dx_m`` is eq 58 with its factors i, j,
        and ``dz/da_ij = (x_m^i y_m^j, 0)``, eq 60). It equals ``J^T J`` and
        ``J^T r`` of :func:`~alignest.instruments.shuster_lopes.sensor_chain`'s
        Jacobian (tested), without forming the per-star Jacobian blocks.

        Parameters
        ----------
        xy : ndarray, shape (A, F, n, 2)
            A priori focal-plane points.
        z : ndarray, shape (A, F, n, 2) or None
            Measurements (``None``: information only).
        p : ndarray, shape (A, F, n_full)
            Full parameter vector of each frame.
        blocks : {"all", "theta", "distortion"}
            Compute every block, or only the rotation (distortion) rows and
            columns; the others are returned as zeros.

        Returns
        -------
        info : ndarray, shape (A, F, n_full, n_full)
            ``sum_stars J^T J / sigma^2``.
        grad : ndarray, shape (A, F, n_full) or None
            ``sum_stars J^T (z - h) / sigma^2``.
        """
        lead, n = p.shape[:-1], xy.shape[-2]
        xyf = np.broadcast_to(xy, lead + xy.shape[-2:]).reshape((-1, n, 2))
        zf = None if z is None else np.broadcast_to(z, lead + z.shape[-2:]).reshape((-1, n, 2))
        info, grad = self._equations(
            np.ascontiguousarray(xyf[..., 0]), np.ascontiguousarray(xyf[..., 1]),
            None if zf is None else zf[..., 0], None if zf is None else zf[..., 1],
            p.reshape((-1, p.shape[-1])), blocks)
        info = info.reshape(lead + info.shape[-2:])
        return info, (None if grad is None else grad.reshape(lead + grad.shape[-1:]))

    def _equations(self, xs, ys, zx, zy, p, blocks="all"):
        """:meth:`normal_equations` on a flat stack: points ``xs``, ``ys`` (P, n),
        measurements ``zx``, ``zy`` (P, n) or ``None``, parameters ``p`` (P, n_full)."""
        r_mat, m_left = _rotation_and_left_jacobian(p[:, :3])  # (P, 3, 3) each
        nt, npt = self._n_terms, p.shape[0]
        return _k.normal_equations(xs, ys, r_mat, m_left, p[:, 3:].reshape((npt, 2, nt)),
                                   self._ei, self._ej, self.sigma,
                                   theta=blocks in ("all", "theta"),
                                   distortion=blocks in ("all", "distortion"), zx=zx, zy=zy)

    def forward(self, xy: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The model ``z = D(R(x; theta); Lambda)`` (eqs 15, 10, 29) for points (A, F, n, 2)
        and parameters (A, F, n_full): same as the chain's output (tested). Computed
        as minus the residual of zero measurements (:func:`._fp_kernels.star_rows`),
        which is ``x_m + F`` exactly."""
        lead, n, nt = p.shape[:-1], xy.shape[-2], self._n_terms
        pf = np.broadcast_to(p, lead + p.shape[-1:]).reshape((-1, p.shape[-1]))
        xyf = np.broadcast_to(xy, lead + xy.shape[-2:]).reshape((-1, n, 2))
        r_mat, _ = _rotation_and_left_jacobian(pf[:, :3])
        zero = np.zeros((len(pf), n))
        w = np.empty((len(pf), 2, n))
        _k.star_rows(xyf[..., 0], xyf[..., 1], r_mat, pf[:, 3:].reshape((-1, 2, nt)), self._ei,
                     self._ej, w, res=0, zx=zero, zy=zero)
        return -np.swapaxes(w, -1, -2).reshape(lead + (n, 2))

    def simulate(self, streams: Sequence[np.random.SeedSequence]):
        """Star points and measurements of each experiment, from its own stream.

        Returns
        -------
        xy, z : ndarray, shape (n_experiments, n_frames, n_stars, 2)
        """
        shape = (self.n_frames, self.n_stars, 2)
        xy = np.empty((len(streams),) + shape)
        noise = np.empty_like(xy)
        for i, ss in enumerate(streams):  # one draw call per experiment and per kind of draw
            rng = np.random.default_rng(ss)
            xy[i] = sample_focal_plane(rng, self.n_stars, self.fov_deg, self.distribution,
                                       size=(self.n_frames,))
            noise[i] = rng.normal(0.0, self.sigma, shape)
        truth = np.broadcast_to(self.truth_full, xy.shape[:2] + self.truth_full.shape)
        z = self.forward(xy, truth) + noise
        return xy, z

    # -- estimation ------------------------------------------------------------------
    def _solve(self, plan: MethodPlan, g, f, sel, frames, xy, z, prior=None, label="",
               lin0=None, first=None, full_info=None, rows_per_experiment=0):
        """Gauss-Newton on the free globals ``sel`` (and the frame parameters of
        ``frames``), each experiment until its largest step is below tolerance.

        ``g`` (E, n_g) and ``f`` (E, K, n_f) are updated in place. An experiment
        has converged when its largest step ``|d_k|`` is below the tolerance, or
        when the a posteriori bound on its remaining error, ``|d_k| rho / (1 - rho)``
        with the observed contraction ``rho = |d_k| / |d_(k-1)| < 0.5`` (Gauss-Newton
        converges linearly near a non-zero-residual solution), is below it. A
        group of distortion coefficients alone (theta held, no frame parameter)
        enters the model linearly, so its one Gauss-Newton step is the exact
        least-squares solution and the experiment is converged after it.

        Returns
        -------
        iterations : int
            Experiment-iterations performed.
        not_converged : int
            Experiments that reached the iteration limit.
        info : ndarray, shape (E, |sel|, |sel|)
            Information on ``sel`` from these frames (frame parameters
            eliminated), at the last linearisation point.

        ``first`` = ``(info, grad)`` (E, F, n_full[, n_full]): the normal equations
        at the starting point, used for the first iteration instead of evaluating
        them. ``full_info`` (E, n_full, n_full), general path only: filled with the
        full-space information of the frames at each experiment's last
        linearisation point. ``rows_per_experiment``: the rows are experiment-frame
        pairs, that many per experiment (for messages).
        """
        n_exp = g.shape[0]
        tg, tf, c = plan.tg, plan.tf, plan.offset
        tgs = tg[:, sel]
        ns, nf = len(sel), tf.shape[1]
        fr = np.asarray(frames, dtype=int)
        has_theta = bool(np.any(tgs[:3])) or nf > 0
        has_dist = bool(np.any(tgs[3:]))
        blocks = "all" if (has_theta and has_dist) else ("theta" if has_theta else "distortion")
        # the linearised model (eq 53) is linear in every parameter
        linear = lin0 is not None or (nf == 0 and prior is None and not has_theta)
        # fast paths for one frame of known attitude: the rotation alone (distortion
        # held) or the distortion alone (rotation held); otherwise the general one
        fast = None
        if lin0 is None and nf == 0 and prior is None and len(fr) == 1:
            if not has_dist and np.array_equal(tgs[:3], np.eye(3)):
                fast = "theta"
            elif not has_theta:
                fast = "distortion"
        if fast is not None:
            pts = self._frame_arrays(xy, z, int(fr[0]))
            p_all = g @ tg.T + c  # the held parameters do not change during the update
        shared = None
        if fast == "theta":
            # the same rotation update from the same point and data (e.g. frame 1 of
            # two alternating methods, both from the a priori point) is solved once
            shared = (int(fr[0]), id(xy), id(z), p_all.tobytes())
            cache = self.__dict__.setdefault("_theta_cache", {})
            if shared in cache and (full_info is None or cache[shared][4] is not None):
                th_c, it_c, nc_c, info_c, full_c = cache[shared]
                g[:, sel] = th_c
                if full_info is not None:
                    full_info[...] = full_c
                return it_c, nc_c, info_c.copy()
            geo_buf = (np.empty((n_exp, 3, 3)), np.empty((n_exp, 3, 3)))  # R, M
        info = np.zeros((n_exp, ns, ns))
        active = np.arange(n_exp)
        last = np.full(n_exp, np.inf)  # previous step of each experiment
        iterations = 0
        for it_no in range(self.max_iterations):
            iterations += len(active)
            if fast == "theta":
                th = (g[active] @ tg[:3].T + c[:3])
                ngg, bg, geo = self._theta_equations(pts, active, th, p_all[active, 3:])
            elif fast == "distortion":
                ngg, bg, geo = self._distortion_equations(pts, active, p_all[active], tgs)
            else:
                p = (g[active] @ tg.T + c)[:, None, :]
                if nf:
                    p = p + f[active[:, None], fr[None, :]] @ tf.T
                else:
                    p = np.broadcast_to(p, (len(active), len(fr), p.shape[-1]))
                ix = (active[:, None], fr[None, :])
                if first is not None and iterations == len(active) == n_exp:
                    nfull, gfull = first
                elif lin0 is None:
                    nfull, gfull = self.normal_equations(xy[ix], z[ix], p, blocks)
                else:
                    n0, b0, p0 = lin0
                    nfull = n0[ix]
                    gfull = b0[ix] - (nfull @ (p - p0)[..., None])[..., 0]
                if len(fr) == 1:
                    ngg = _project(nfull[:, 0], tgs)
                    bg = gfull[:, 0] @ tgs
                else:
                    ngg = _project(nfull.sum(axis=1), tgs)
                    bg = gfull.sum(axis=1) @ tgs
            if nf:
                nff = _project(nfull, tf)  # (A, F, nf, nf)
                nfg = _project(nfull, tf, tgs)  # (A, F, nf, ns)
                bf = gfull @ tf  # (A, F, nf)
                w = _solve(nff, np.concatenate([nfg, bf[..., None]], axis=-1))
                ngg = ngg - np.sum(np.swapaxes(nfg, -1, -2) @ w[..., :ns], axis=1)
                bg = bg - np.sum(np.swapaxes(nfg, -1, -2) @ w[..., ns:], axis=1)[..., 0]
            if not ns:
                dg = np.zeros((len(active), 0))
            elif prior is not None:
                lam, g0 = prior
                lam_a = lam[active]
                rhs = bg + (lam_a @ (g0[active] - g[active])[:, sel, None])[..., 0]
                dg = _solve(ngg + lam_a, rhs[..., None])[..., 0]
            else:
                dg = _solve(ngg, bg[..., None])[..., 0]
            step = np.max(np.abs(dg), axis=-1, initial=0.0)
            if nf:
                df = w[..., ns] - (w[..., :ns] @ dg[:, None, :, None])[..., 0]
                step = np.maximum(step, np.max(np.abs(df), axis=(-1, -2)))
                f[active[:, None], fr[None, :]] += df
            if not np.all(np.isfinite(step)):
                bad = int(active[np.argmax(~np.isfinite(step))])
                if rows_per_experiment:
                    label = f" frame {bad % rows_per_experiment + 1}"
                    bad //= rows_per_experiment
                raise ConvergenceError(f"method {plan.name!r}{label}: the update of experiment "
                                       f"{bad} of the chunk is not finite (singular normal "
                                       "equations)")
            g[active[:, None], sel[None, :]] += dg
            if linear:
                done = np.ones(len(active), dtype=bool)
            else:
                prev = last[active]
                rho = np.where(np.isfinite(prev), step / np.where(prev > 0, prev, 1.0), 1.0)
                rho = np.minimum(rho, 0.5)
                bound = np.where(rho < 0.5, step * rho / (1.0 - rho), np.inf)
                done = (step < self.tolerance) | (bound < self.tolerance)
                last[active] = step
            info[active[done]] = ngg[done]
            if full_info is not None:
                keep = done if it_no < self.max_iterations - 1 else np.ones_like(done)
                if fast == "theta":  # at the last linearisation point (coefficients held)
                    for buf, a in zip(geo_buf, geo[2:], strict=True):
                        buf[active[keep]] = a[keep]
                elif fast == "distortion":  # at the result (rotation held)
                    full_info[active[keep]] = self._information_from_geometry(
                        *(a[keep] for a in geo), (g[active[keep]] @ tg.T + c)[:, 3:])
                else:
                    full_info[active[keep]] = nfull[keep].sum(axis=1) if len(fr) > 1 \
                        else nfull[keep, 0]
            active = active[~done]
            if not len(active):
                break
        else:
            info[active] = ngg[~done]
        if shared is not None:
            if full_info is not None:
                full_info[...] = self._information_from_geometry(pts[0], pts[1], *geo_buf,
                                                                 p_all[:, 3:])
            if len(self._theta_cache) > 4:
                self._theta_cache.clear()
            self._theta_cache[shared] = (g[:, sel].copy(), iterations, len(active), info.copy(),
                                         None if full_info is None else full_info.copy())
        return iterations, len(active), info

    def _information_from_geometry(self, xs, ys, r_mat, m_left, coef):
        """Whitened full-space information of one frame from its a priori points
        ``xs``, ``ys`` (P, n), rotations and left Jacobians (P, 3, 3) and coefficients
        (P, 2 nt): :meth:`_equations` without the measurements."""
        return _k.normal_equations(xs, ys, r_mat, m_left, coef.reshape((len(xs), 2, self._n_terms)),
                                   self._ei, self._ej, self.sigma)[0]

    def _frame_arrays(self, xy, z, k):
        """Contiguous ``(x, y, z_x, z_y)`` of frame ``k``, each (E, n) (cached per array)."""
        key = (id(xy), id(z), k)
        cache = self.__dict__.setdefault("_frame_cache", {})
        if key not in cache:
            if len(cache) > 64:
                cache.clear()
            cache[key] = tuple(np.ascontiguousarray(a[:, k, :, i]) for a in (xy, z)
                               for i in (0, 1))
        return cache[key]

    def _theta_equations(self, pts, active, th, coef):
        """Normal equations of the rotation alone (distortion held), in theta.

        The rotation block of :func:`._fp_kernels.normal_equations` (rotation rows
        and residual only, summed over the stars as they are made). The last item
        is the geometry ``(xs, ys, R, M)`` for :meth:`_information_from_geometry`."""
        xs, ys, zx, zy = (a[active] for a in pts)
        nt, npt = self._n_terms, len(active)
        r_mat, m_left = _rotation_and_left_jacobian(th)
        info, grad = _k.normal_equations(xs, ys, r_mat, m_left, coef.reshape((npt, 2, nt)),
                                         self._ei, self._ej, self.sigma, distortion=False,
                                         zx=zx, zy=zy)
        ngg, bg = info[:, :3, :3], grad[:, :3]
        return ngg, bg, (xs, ys, r_mat, m_left)

    def _distortion_equations(self, pts, active, p, tgs):
        """Normal equations of distortion coefficients alone (rotation held) on the
        free parameters ``tgs``: ``N = T_a^T G T_a + T_b^T G T_b`` with ``G`` the Gram
        matrix of the monomials (the a- and b-blocks share it). The last item is the
        geometry ``(xs, ys, R, M)``."""
        xs, ys, zx, zy = (a[active] for a in pts)
        nt, npt = self._n_terms, len(active)
        r_mat, m_left = _rotation_and_left_jacobian(p[:, :3])
        info, grad = _k.normal_equations(xs, ys, r_mat, m_left, p[:, 3:].reshape((npt, 2, nt)),
                                         self._ei, self._ej, self.sigma, theta=False, zx=zx,
                                         zy=zy)
        ta, tb = tgs[3:3 + nt], tgs[3 + nt:]
        gmm = info[:, 3:3 + nt, 3:3 + nt]  # the monomials' Gram matrix (a and b blocks alike)
        ngg = ta.T @ gmm @ ta + tb.T @ gmm @ tb
        bg = grad[:, 3:3 + nt] @ ta + grad[:, 3 + nt:] @ tb
        return ngg, bg, (xs, ys, r_mat, m_left)

    def linearised_model(self, xy: np.ndarray, z: np.ndarray, p0: np.ndarray):
        """The paper's linearised model (eq 53) of every frame, about the a priori ``p0``.

        ``z = h(p0) + H (p - p0) + v`` with ``H`` the exact model's Jacobian at
        ``p0`` (eqs 58-60; ``h(p0) = z0 = x`` for the paper's zero a priori, eq 54).
        Its normal equations at any ``p`` are ``N0`` and ``b0 - N0 (p - p0)``.

        Returns
        -------
        n0 : ndarray, shape (E, K, n_full, n_full)
        b0 : ndarray, shape (E, K, n_full)
        """
        p = np.broadcast_to(p0, xy.shape[:2] + p0.shape)
        return self.normal_equations(xy, z, p)

    def run(self, streams: Sequence[np.random.SeedSequence], *,
            predictions: bool = True) -> ChunkEstimates:
        """Simulate the experiments, run every method, and propagate the covariances.

        The prediction is propagated twice, linearised at the truth and at each
        experiment's current estimates (every update's result, where the
        estimator itself linearises, as an extended Kalman filter does); the
        reported one is their mean (see the module notes). A ``simultaneous``
        method with known attitude (frames independent: each frame alone) is
        solved for all frames at once, every frame from the a priori point.

        ``predictions=False`` computes the estimates alone (the same estimates,
        bit for bit; the covariance sums are then zero): the work of a plain
        estimation loop, which ``benchmarks/bench_montecarlo.py`` compares with
        the naive scipy loop on equal terms. The harness always predicts.
        """
        xy, z = self.simulate(streams)
        self._theta_cache = {}  # shared rotation updates of this chunk's data
        n_exp, n_k = len(streams), self.n_frames
        n_full = len(self.names)
        n_m = len(self.plans)
        est = np.empty((n_m, n_exp, n_k, n_full))
        iters = np.zeros(n_m, dtype=np.int64)
        nconv = np.zeros(n_m, dtype=np.int64)
        cov_est = np.zeros((n_m, n_k, n_full, n_full))
        cov_truth = np.zeros_like(cov_est)
        exact = self.model == "exact"
        at_point: dict = {}  # a priori point -> normal equations of every frame there

        def equations_at(p0):
            key = (p0 + 0.0).tobytes()  # (-0.0 and 0.0 alike)
            if key not in at_point:  # frame by frame (arrays of one frame stay in cache)
                nk, gk = np.empty((n_exp, n_k, n_full, n_full)), np.empty((n_exp, n_k, n_full))
                for k in range(n_k):
                    nk[:, k:k + 1], gk[:, k:k + 1] = self.normal_equations(
                        xy[:, k:k + 1], z[:, k:k + 1], np.broadcast_to(p0, (n_exp, 1, n_full)))
                at_point[key] = (nk, gk)
            return at_point[key]

        truth_info = equations_at(self.truth_full)[0] if exact and predictions else None
        for m, plan in enumerate(self.plans):
            lay = plan.layout
            g0 = lay.initial_global()
            p0 = g0 @ plan.tg.T + plan.offset
            lin0 = None if exact else equations_at(p0) + (p0,)
            nk_truth = truth_info if exact else lin0[0]
            if (plan.estimator == "simultaneous" and lay.n_free_frame == 0):
                est[m], iters[m], nconv[m], nk_est = self._simultaneous_all_frames(
                    plan, xy, z, equations_at(p0) if exact else None, lin0,
                    information=predictions, share=(m / n_m, (m + 1) / n_m))
                if not predictions:
                    report((m + 1) / n_m)
                    continue
                cov_truth[m] = self._simultaneous_covariance(plan, nk_truth)
                cov_est[m] = (cov_truth[m] if nk_est is nk_truth
                              else self._simultaneous_covariance(plan, nk_est))
                report((m + 1) / n_m)
                continue
            g = np.tile(g0, (n_exp, 1))
            f = np.zeros((n_exp, n_k, lay.n_free_frame))
            lam = np.zeros((n_exp, lay.n_free_global, lay.n_free_global))
            t_all = np.concatenate([plan.tg, plan.tf], axis=1)
            n_rep = 2 if exact else 1  # the truth's and the estimates' propagations, stacked
            pcov = np.zeros((n_rep * n_exp, t_all.shape[1], t_all.shape[1]))
            pinfo = np.zeros((n_rep * n_exp, lay.n_free_global, lay.n_free_global))
            for k in range(n_k):
                label = f" frame {k + 1}"
                sel = plan.group(k)
                fi = None
                if plan.estimator in ("alternating", "simultaneous"):
                    fi = np.empty((n_exp, n_full, n_full)) if exact and predictions \
                        and not lay.n_free_frame else None
                    it, nc, _ = self._solve(plan, g, f, sel, [k], xy, z, label=label,
                                            lin0=lin0, full_info=fi)
                elif plan.estimator == "batch":
                    it, nc, _ = self._solve(plan, g, f, sel, list(range(k + 1)), xy, z,
                                            label=label, lin0=lin0)
                elif plan.estimator == "kalman":
                    it, nc, inf = self._solve(plan, g, f, sel, [k], xy, z,
                                              prior=(lam, g.copy()), label=label, lin0=lin0)
                    lam = lam + inf
                else:  # pragma: no cover - validated by the scenario
                    raise InputError(f"unknown estimator {plan.estimator!r}")
                iters[m] += it
                nconv[m] += nc
                est[m, :, k] = g @ plan.tg.T + f[:, k] @ plan.tf.T + plan.offset
                report((m * n_k + k + 1) / (n_m * n_k))  # progress within the chunk
                if not predictions:
                    continue
                if exact:  # the estimates' linearisation: this update's result
                    if fi is None:
                        fi = self.normal_equations(xy[:, k:k + 1], None,
                                                   est[m, :, k:k + 1])[0][:, 0]
                    nk = np.concatenate([nk_truth[:, k], fi])
                else:  # the linearised model's Jacobian is the same everywhere
                    nk = nk_truth[:, k]
                pcov, pinfo = self.propagate(plan, k, nk, pcov, pinfo)
                cov_truth[m, k] = t_all @ pcov[:n_exp].sum(axis=0) @ t_all.T
                cov_est[m, k] = (t_all @ pcov[n_exp:].sum(axis=0) @ t_all.T if exact
                                 else cov_truth[m, k])
        return ChunkEstimates(est, 0.5 * (cov_truth + cov_est), iters, nconv,
                              {"at_truth": cov_truth, "at_estimates": cov_est})

    #: experiment-frame pairs solved together by :meth:`_simultaneous_all_frames`
    FRAME_BLOCK = 500

    def _simultaneous_all_frames(self, plan, xy, z, at_p0, lin0, information=True,
                                 share=(0.0, 1.0)):
        """Every frame of a ``simultaneous`` method at once (each from frame k alone).

        The experiment-frame pairs are the rows of one problem, in blocks of
        :attr:`FRAME_BLOCK`; every row starts from the a priori point, whose normal
        equations ``at_p0`` (E, K, ...) give the first iteration.

        ``share = (lo, hi)``: the part of the chunk's work this is, for the progress
        reports (:func:`.progress.report`) after every block.

        Returns
        -------
        est : (E, K, n_full); iterations, not_converged : int
        info : (E, K, n_full, n_full) information at each row's last linearisation
            point (the estimates' linearisation; ``lin0``'s for the linearised model)
        """
        lay = plan.layout
        n_exp, n_k = xy.shape[:2]
        rows = n_exp * n_k
        xyf = xy.reshape((rows, 1) + xy.shape[2:])
        zf = z.reshape((rows, 1) + z.shape[2:])
        g = np.tile(lay.initial_global(), (rows, 1))
        f = np.zeros((rows, 1, 0))
        sel = plan.group(0)
        n_full = len(self.names)
        info = np.empty((rows, n_full, n_full)) if lin0 is None and information else None
        it = nc = 0
        for a in range(0, rows, self.FRAME_BLOCK):
            b = min(a + self.FRAME_BLOCK, rows)
            blk = slice(a, b)
            gb, fb = g[blk], f[blk]
            first = None
            if at_p0 is not None:
                first = (at_p0[0].reshape((rows, 1, n_full, n_full))[blk],
                         at_p0[1].reshape((rows, 1, n_full))[blk])
            lin = None
            if lin0 is not None:
                lin = (lin0[0].reshape((rows, 1, n_full, n_full))[blk],
                       lin0[1].reshape((rows, 1, n_full))[blk], lin0[2])
            i1, n1, _ = self._solve(plan, gb, fb, sel, [0], xyf[blk], zf[blk], lin0=lin,
                                    first=first, rows_per_experiment=n_k,
                                    full_info=None if info is None else info[blk])
            g[blk] = gb
            it, nc = it + i1, nc + n1
            report(share[0] + (share[1] - share[0]) * b / rows)
        est = (g @ plan.tg.T + plan.offset).reshape((n_exp, n_k, n_full))
        if info is None:
            return est, it, nc, None if lin0 is None else lin0[0]
        return est, it, nc, info.reshape((n_exp, n_k, n_full, n_full))

    def _simultaneous_covariance(self, plan, nk):
        """Sum over experiments of ``T N^-1 T^T`` for every frame: (K, n_full, n_full)."""
        tg = plan.tg
        out = np.zeros((nk.shape[1],) + (tg.shape[0],) * 2)
        for k in range(nk.shape[1]):  # frame by frame (arrays of one frame stay in cache)
            inv = _spd_inverse(_project(nk[:, k], tg), f"method {plan.name!r} frame {k + 1}: ")
            out[k] = tg @ inv.sum(axis=0) @ tg.T
        return out

    # -- prediction ------------------------------------------------------------------
    def truth_information(self, xy: np.ndarray) -> np.ndarray:
        """Whitened information ``J^T J`` of every frame at the truth: (E, K, n_full, n_full)."""
        p = np.broadcast_to(self.truth_full, xy.shape[:2] + (len(self.names),))
        return self.normal_equations(xy, None, p)[0]

    def predict(self, xy: np.ndarray) -> np.ndarray:
        """Linear covariance propagation through every method's updates.

        For each experiment's geometry, at the truth, ``s_k = A_k s_{k-1} + B_k v_k``
        (state ``s = [g, f_k]``: free global and current frame parameters,
        whitened noise ``v_k``), so ``P_k = A_k P_{k-1} A_k^T + B_k B_k^T``:

        * an update of the unknowns ``u`` (a schedule group and the frame
          parameters) holding the rest ``r``: ``B_k B_k^T = N_uu^-1`` on ``u`` and
          ``A_k`` maps ``r`` to ``u`` by ``G = -N_uu^-1 N_ur``, so
          ``P_rr`` is kept, ``P_ur = G P_rr`` and ``P_uu = G P_rr G^T + N_uu^-1``
          (``simultaneous``: ``r`` empty; eqs 62-65 for ``alternating``);
        * ``batch`` / ``kalman``: with ``I_k = I_(k-1) + N_red`` (frame parameters
          eliminated), ``A_k = I_k^-1 I_(k-1)`` and ``B_k B_k^T = I_k^-1 N_red I_k^-1``
          on the globals, and the frame parameters estimated given them.

        Returns
        -------
        ndarray, shape (n_methods, n_frames, n_full, n_full)
            Sum over the experiments of the covariance of the full estimate.
        """
        info_all = self.truth_information(xy)
        n_exp, n_k = xy.shape[:2]
        out = np.zeros((len(self.plans), n_k, len(self.names), len(self.names)))
        for m, plan in enumerate(self.plans):
            ng, nf = plan.layout.n_free_global, plan.layout.n_free_frame
            t_all = np.concatenate([plan.tg, plan.tf], axis=1)  # (n_full, ns)
            cov = np.zeros((n_exp, ng + nf, ng + nf))
            info = np.zeros((n_exp, ng, ng))
            for k in range(n_k):
                cov, info = self.propagate(plan, k, info_all[:, k], cov, info)
                out[m, k] = t_all @ cov.sum(axis=0) @ t_all.T
        return out

    def propagate(self, plan: MethodPlan, k: int, nk: np.ndarray, cov: np.ndarray,
                  info: np.ndarray):
        """One step of :meth:`predict` on 0-based frame ``k``.

        Parameters
        ----------
        plan : MethodPlan
        k : int
        nk : ndarray, shape (E, n_full, n_full)
            Frame information ``J^T J`` (whitened) at the linearisation point (the
            truth, or the experiment's estimate after this update).
        cov : ndarray, shape (E, n_s, n_s)
            Covariance of the state ``[g, f]`` before the frame.
        info : ndarray, shape (E, n_g, n_g)
            Accumulated information (``batch``/``kalman``).

        Returns
        -------
        cov, info : the same after the frame
        """
        tg, tf = plan.tg, plan.tf
        ng, nf = tg.shape[1], tf.shape[1]
        if plan.estimator in ("alternating", "simultaneous"):
            sel, rest, upd = plan.split(k)
            tu = np.concatenate([tg[:, sel], tf], axis=1)
            nu_inv = _spd_inverse(_project(nk, tu), f"method {plan.name!r} frame {k + 1}: ")
            new = _k.held_update(cov, nu_inv, _project(nk, tu, tg[:, rest]), rest, upd)
            return new, info
        # batch / kalman: information recursion, frame parameters eliminated
        ngg = _project(nk, tg)
        if nf:
            nff = _project(nk, tf)
            nfg = _project(nk, tf, tg)
            kfg = _solve(nff, nfg)
            if not np.all(np.isfinite(kfg)):
                raise ConvergenceError(f"method {plan.name!r} frame {k + 1}: the frame "
                                       "attitude's information matrix is not positive "
                                       "definite in the covariance propagation")
            ngg = ngg - np.swapaxes(nfg, -1, -2) @ kfg
        new_info = info + ngg
        ag = np.linalg.solve(new_info, info)  # A_k on the globals
        inv = np.linalg.inv(new_info)
        pgg = ag @ cov[:, :ng, :ng] @ np.swapaxes(ag, -1, -2) + inv @ ngg @ inv
        new = np.zeros_like(cov)
        new[:, :ng, :ng] = pgg
        if nf:
            # f = N_ff^-1 (J_f^T v - N_fg e_g): uncorrelated with the globals' new noise
            # part except through e_g
            nff_inv = np.linalg.inv(nff)
            # cov(e_g, J_f^T v) = I_k^-1 (J_r^T J_f) = 0, since J_r is orthogonal to J_f
            pfg = -kfg @ pgg
            new[:, ng:, :ng] = pfg
            new[:, :ng, ng:] = np.swapaxes(pfg, -1, -2)
            new[:, ng:, ng:] = nff_inv + kfg @ pgg @ np.swapaxes(kfg, -1, -2)
        return new, new_info

    # -- checks ----------------------------------------------------------------------
    @cached_property
    def _sample_geometry(self) -> np.ndarray:
        rng = np.random.default_rng(0)
        return sample_focal_plane(rng, self.n_stars, self.fov_deg, self.distribution,
                                  size=(1, 1))

    def _check_observable(self) -> None:
        """Refuse methods whose updates the data cannot determine (e.g. ``full`` jointly)."""
        from ..estimation.observability import observability_report

        xy = self._sample_geometry[0, 0]
        jac = self.chain.evaluate(xy, self.truth_full).dy_dp / self.sigma  # (n, 2, n_full)
        for plan in self.plans:
            steps = range(len(plan.groups)) if plan.estimator == "alternating" else [0]
            for k in steps:
                sel = plan.group(k)
                ju = np.concatenate([jac @ plan.tg[:, sel], jac @ plan.tf], axis=-1)
                names = tuple(plan.layout.free_global[i] for i in sel) + plan.layout.free_frame
                rep = observability_report(ju, names)
                if not rep.full_rank:
                    from ..estimation.observability import format_combination

                    alt = plan.estimator == "alternating"
                    what = ("group " + str(list(names))) if alt else "its parameters"
                    hint = ("Use a non-redundant constraint set ('shuster-lopes', "
                            "'orthogonal')")
                    if plan.layout.n_free_frame:
                        hint += ("; with attitude 'estimated' every frame also estimates its "
                                 "own attitude, so a redundant set cannot be used")
                    elif not alt:
                        hint += " or the 'alternating' estimator"
                    raise UnobservableError(
                        f"{self.scenario.source}: [[method]] {plan.name!r} "
                        f"({plan.estimator}, constraints {plan.constraints!r}): one frame "
                        f"cannot determine {what}: "
                        + "; ".join(f"({format_combination(c)})" for c in rep.null_space)
                        + f" changes no measurement. {hint}.", rep.null_space)


register_kind(FocalPlaneKind())
