"""The ``junocam`` scenario kind: Monte Carlo of single- and multi-swath JunoCam calibration.

Frames are swaths
-----------------
An experiment simulates ``[frames] count`` swaths (table ``[swaths]``: one
readout region each, e.g. red, then green, then blue, from a configurable
attitude and spin) from the star catalog (``[stars]``: magnitude limit, epoch,
blip noise) and the true camera (``[truth]``, default NAIF v03's red-filter
intrinsics). "Frame ``k``" of the shared harness is "after swath ``k``": the
reported estimates after frame 1 use the first swath only (one red swath), after
frame 3 the first three. The reported parameter vector is the intrinsics
``p5, p6, p7, K1, K2`` followed by every swath's ``p1_sK, p2_sK, p3_sK, p4_sK``
(its attitude correction on top of its true ``R0``, truth 0, and its spin); a
swath not yet used reports its start value (the truth), a fixed parameter its
fixed value.

Estimators (every update a Gauss-Newton fit of the exact model T1-T9 with
analytic Jacobians, each experiment iterating until its largest step is below
``[solver] tolerance`` times the parameter's sigma; the update of a chunk of
experiments is one compiled call,
:func:`~alignest.instruments._junocam_kernels.gauss_newton_fit`, which forms each
swath's normal equations in one pass over its rows; ``JunoCamEngine(...,
compiled=False)`` runs the same steps in NumPy with the closed form
:func:`~alignest.instruments.junocam_swaths.swath_pixels`, the reference the tests
and ``benchmarks/bench_junocam.py`` compare with):

``batch``
    the joint multi-swath calibration of swaths ``1..k`` (per-swath attitude and
    spin, shared intrinsics), re-solved after each swath. These are the normal
    equations :func:`~alignest.estimation.schur.solve_schur` solves with the
    frames eliminated; here they are solved densely, batched over experiments
    (at most ``5 + 4 K`` unknowns), and the tests check one experiment against
    ``solve_schur``.
``kalman``
    the sequential form: an iterated information filter over the intrinsics,
    swath ``k``'s attitude and spin augmented for its update and then
    marginalised (the algorithm of :mod:`alignest.estimation.kalman`, written in
    information form and batched over experiments, since filterpy is not
    vectorised). Earlier swaths report their filtered attitude.
``simultaneous``
    swath ``k`` calibrated by itself (all its parameters from its own blips).

``alternating`` has no meaning here and is refused.

Parameter sets
--------------
``[[method]] constraints`` names a set: ``"default"`` (``p1 .. p7, K1`` free,
``K2`` fixed at its true value, Eichstädt's run A.3), ``"with-K2"`` (all free,
run A.4), or a table ``{fixed = {p7 = 600.0, K2 = 0.0}}``: those parameters
held at the given values (a per-swath parameter for every swath), all others
free. ``[frames] attitude = "known"`` holds ``p1, p2, p3`` of every swath at the
truth.

Prediction
----------
At the truth, with each experiment's geometry, the linear covariance of every
reported estimate: ``N_k^-1`` for the joint fit of swaths ``1..k`` (``N_k`` its
whitened information matrix); for ``kalman``, whose swath-``j`` attitude is the
joint estimate after swath ``j``, the covariances between estimates after
different swaths are blocks of the later inverse (``cov(x_j, x_k) =
(N_k^-1)[x_j rows]`` for ``j <= k``: the later estimate's sensitivity to the
earlier swaths' noise is the earlier fit's); for ``simultaneous`` the swaths are
independent. The harness averages them over experiments (``predicted_std``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import BehindSensorError, InputError, InsufficientDataError, UnobservableError
from ..instruments.junocam import READOUT_LINE_LIMIT, SIZE_LIMITS, JunoCamConfig
from ..instruments.junocam_swaths import (
    FRAME_PARAMS,
    GLOBAL_PARAMS,
    qualified_name,
    swath_offset,
    swath_pixels,
)
from ..stars.catalog import julian_year
from .junocam_sky import (
    NAIF_INTRINSICS,
    PAPER_SPIN,
    READOUT_START_LINES,
    attitude_from_spin_axis,
    nearest_rotation,
    paper_attitude,
    random_attitude,
    visible_blips,
)
from .kinds import ChunkEstimates, ScenarioKind, register_kind
from .progress import report

__all__ = ["JunoCamSensor", "JunoCamTruth", "JunoCamPlan", "JunoCamKind", "JunoCamEngine",
           "PARAMETER_SETS", "ATTITUDES", "MIN_BLIPS"]

#: chain order of the full single-swath parameter vector
_NAMES = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")
#: powers of r of K1, K2 (Brown-Conrady, eq 87), for the kernels
_POWERS = np.array([2, 4], dtype=np.int64)
_GIDX = np.array([_NAMES.index(n) for n in GLOBAL_PARAMS])
#: named parameter sets: parameters held fixed (value None: at the truth)
PARAMETER_SETS: dict[str, dict[str, float | None]] = {"default": {"K2": None}, "with-K2": {}}
ATTITUDES = ("paper", "random", "random-per-swath")
#: a swath with fewer blips than this in an experiment is an error
MIN_BLIPS = 10
_UNITS = {"p1": "rad", "p2": "rad", "p3": "rad", "p4": "rad/subframe", "p5": "px", "p6": "px",
          "p7": "px", "K1": "px^-2", "K2": "px^-4"}


@dataclass(frozen=True)
class JunoCamSensor:
    """``[camera]``, ``[swaths]`` and ``[stars]`` of a junocam scenario.

    Attributes
    ----------
    configs : tuple of JunoCamConfig
        One per swath (frame), differing in the readout region.
    spins : tuple of float
        True ``p4`` of every swath, rad per subframe.
    attitude : {"paper", "random", "random-per-swath", "given"}
        ``paper``: every swath at Eichstädt's A.3 rotation of frame 0 (nearest
        rotation); ``random``: one uniformly random ``R0`` per experiment shared by
        its swaths (the filters of one image); ``random-per-swath``: one per swath
        and experiment; ``given``: ``R0s``.
    R0s : tuple of ndarray or None
        Fixed true J2000 -> camera(subframe 0) rotation of every swath.
    catalog : str
    epoch : float
        Julian year.
    mag_limit : float
    noise_px : float
        1-sigma blip noise per axis, px.
    duplicates : bool
        Stars in the ~12-line framelet overlaps recorded twice.
    edge_margin_px : float
        Blips kept only this far inside the framelet edges and swath sides, px.
    """

    configs: tuple[JunoCamConfig, ...]
    spins: tuple[float, ...]
    attitude: str
    R0s: tuple[np.ndarray, ...] | None
    catalog: str
    epoch: float
    mag_limit: float
    noise_px: float
    duplicates: bool = True
    edge_margin_px: float = 0.0

    @property
    def n_swaths(self) -> int:
        return len(self.configs)


@dataclass(frozen=True)
class JunoCamTruth:
    """``[truth]``: the true intrinsics ``p5, p6, p7, K1, K2``."""

    intrinsics: tuple[tuple[str, float], ...]

    def value(self, name: str) -> float:
        return dict(self.intrinsics)[name]


@dataclass(frozen=True)
class JunoCamPlan:
    """A method resolved against the model.

    Attributes
    ----------
    name, estimator : str
    fixed : dict of str to float
        Parameters held fixed (single-swath names) and their values.
    free_g : ndarray of int
        Free intrinsics (indices into ``p1 .. K2``).
    free_f : ndarray of int
        Free per-swath parameters (indices into ``p1 .. p4``).
    """

    name: str
    estimator: str
    fixed: dict
    free_g: np.ndarray
    free_f: np.ndarray

    @property
    def ng(self) -> int:
        return len(self.free_g)

    @property
    def fixed_items(self) -> list[tuple[int, float]]:
        """``(index into p1 .. K2, value)`` of the fixed parameters."""
        return [(_NAMES.index(name), float(value)) for name, value in self.fixed.items()]

    @property
    def nf(self) -> int:
        return len(self.free_f)


def _per_swath(t, key: str, n: int, default):
    """A number or a list of ``n`` numbers."""
    if not t.has(key):
        return (float(default),) * n
    raw = t.raw(key)
    if isinstance(raw, list):
        if len(raw) != n or not all(isinstance(x, int | float) and not isinstance(x, bool)
                                    and math.isfinite(x) for x in raw):
            raise t.error(key, f"must be a number or a list of {n} finite numbers (one per "
                          f"swath), got {raw!r}")
        return tuple(float(x) for x in raw)
    return (t.number(key),) * n


def _rotation(t, key: str, value) -> np.ndarray:
    try:
        m = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise t.error(key, f"must hold 3x3 arrays of numbers, got {value!r}") from None
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise t.error(key, f"must hold finite 3x3 matrices, got shape {m.shape}")
    s = np.linalg.svd(m, compute_uv=False)
    if np.linalg.det(m) <= 0 or not np.allclose(s, 1.0, atol=1e-3):
        raise t.error(key, "must hold rotations (orthonormal to 1e-3, det +1)")
    return nearest_rotation(m)


class JunoCamKind(ScenarioKind):
    """Scenario kind ``junocam`` (module docstring)."""

    name = "junocam"
    sections = ("camera", "truth", "swaths", "stars")
    default_constraints = "default"

    # -- tables -------------------------------------------------------------------------
    def parse(self, tables, source):
        cam = tables["camera"]
        d = JunoCamConfig()
        base = {k: cam.integer(k, getattr(d, k), minimum=1, maximum=SIZE_LIMITS[k])
                for k in ("framelet_lines", "subframes", "tdi_steps", "width_px")}
        sw = tables["swaths"]
        if sw.has("filters") == sw.has("readout_start_line"):
            raise sw.error("filters", "or readout_start_line (one of them, one entry per "
                           "swath) is required")
        if sw.has("filters"):
            names = sw.strings("filters")
            bad = [f for f in names if f not in READOUT_START_LINES]
            if bad:
                raise sw.error("filters", f"entry {bad[0]!r} is not a filter "
                               f"({list(READOUT_START_LINES)})")
            lines = tuple(READOUT_START_LINES[f] for f in names)
        else:
            raw = sw.raw("readout_start_line")
            if not isinstance(raw, list) or not raw or not all(
                    isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                    for x in raw):
                raise sw.error("readout_start_line", f"must be a non-empty list of numbers "
                               f"(one per swath), got {raw!r}")
            lines = tuple(float(x) for x in raw)
        if not lines:
            raise sw.error("filters", "must name at least one swath")
        n = len(lines)
        if any(abs(L) > READOUT_LINE_LIMIT for L in lines):
            raise sw.error("readout_start_line", f"entries must be within "
                           f"+-{READOUT_LINE_LIMIT:g} px, got {list(lines)!r}")
        configs = tuple(JunoCamConfig(readout_start_line=L, **base) for L in lines)
        spins = _per_swath(sw, "spin", n, PAPER_SPIN)
        given = [k for k in ("R0", "spin_axis_radec_deg") if sw.has(k)]
        if len(given) > 1:
            raise sw.error("R0", "and spin_axis_radec_deg are alternatives: give one")
        attitude = sw.string("attitude", "given" if given else "paper",
                             choices=ATTITUDES + (("given",) if given else ()))
        if given and attitude != "given":
            raise sw.error("attitude", f"must be omitted (or 'given') with {given[0]}")
        R0s = None
        if sw.has("R0"):
            raw = sw.raw("R0")
            mats = raw if (isinstance(raw, list) and raw and isinstance(raw[0], list)
                           and raw[0] and isinstance(raw[0][0], list)) else [raw] * n
            if len(mats) != n:
                raise sw.error("R0", f"must be one 3x3 matrix or a list of {n} (one per swath)")
            R0s = tuple(_rotation(sw, "R0", m) for m in mats)
        elif sw.has("spin_axis_radec_deg"):
            raw = sw.raw("spin_axis_radec_deg")
            pairs = raw if (isinstance(raw, list) and raw and isinstance(raw[0], list)) \
                else [raw] * n
            if len(pairs) != n or not all(
                    isinstance(p, list) and len(p) == 2 and all(
                        isinstance(x, int | float) and not isinstance(x, bool)
                        and math.isfinite(x) for x in p) for p in pairs):
                raise sw.error("spin_axis_radec_deg", f"must be [RA, Dec] or a list of {n} "
                               f"such pairs (deg), got {raw!r}")
            phases = _per_swath(sw, "phase_deg", n, 0.0)
            for _, dec in pairs:
                if abs(dec) > 90:
                    raise sw.error("spin_axis_radec_deg", f"declination {dec} outside [-90, 90]")
            R0s = tuple(attitude_from_spin_axis(ra, dec, ph)
                        for (ra, dec), ph in zip(pairs, phases, strict=True))
        elif sw.has("phase_deg"):
            raise sw.error("phase_deg", "needs spin_axis_radec_deg")
        elif attitude == "paper":
            R0s = (paper_attitude(),) * n
        st = tables["stars"]
        if not st.has("epoch"):
            raise st.error("epoch", "is required (date or Julian year of the swaths)")
        raw_epoch = st.raw("epoch")
        try:
            epoch = julian_year(raw_epoch)
        except InputError as exc:
            raise st.error("epoch", f"is not a date or Julian year: {exc}") from None
        margin = st.number("edge_margin_px", 0.0, minimum=0.0)
        if margin >= base["framelet_lines"] / 2:
            raise st.error("edge_margin_px", "must be below half a framelet")
        dup = st.raw("duplicates", True)
        if not isinstance(dup, bool):
            raise st.error("duplicates", f"must be true or false, got {dup!r}")
        sensor = JunoCamSensor(
            configs=configs, spins=spins, attitude=attitude, R0s=R0s,
            catalog=st.string("catalog", "hipparcos"), epoch=epoch,
            mag_limit=st.number("mag_limit", 4.0, maximum=15.0),
            noise_px=st.number("noise_px", 0.5, positive=True), duplicates=dup,
            edge_margin_px=margin)
        tt = tables["truth"]
        intr = tuple((k, tt.number(k, NAIF_INTRINSICS[k])) for k in GLOBAL_PARAMS)
        if dict(intr)["p5"] <= 0:
            raise tt.error("p5", "must be > 0 (the focal length, px)")
        return sensor, JunoCamTruth(intr)

    # -- names ----------------------------------------------------------------------------
    def parameter_names(self, scenario) -> tuple[str, ...]:
        n = scenario.sensor.n_swaths
        return GLOBAL_PARAMS + tuple(qualified_name(p, k) for k in range(n)
                                     for p in FRAME_PARAMS)

    def parameter_units(self, scenario) -> dict[str, str]:
        return {n: _UNITS[n.split("_s")[0]] for n in self.parameter_names(scenario)}

    def truth_values(self, scenario) -> dict[str, float]:
        """True value of every reported parameter (for the bias, mean - truth)."""
        out = {n: scenario.truth.value(n) for n in GLOBAL_PARAMS}
        for k, spin in enumerate(scenario.sensor.spins):
            out.update({qualified_name("p1", k): 0.0, qualified_name("p2", k): 0.0,
                        qualified_name("p3", k): 0.0, qualified_name("p4", k): spin})
        return out

    # -- methods ----------------------------------------------------------------------------
    def plans(self, scenario) -> tuple[JunoCamPlan, ...]:
        truth = dict(scenario.truth.intrinsics)
        out = []
        for m in scenario.methods:
            where = f"{scenario.source}: [[method]] {m.name!r}"
            if m.estimator == "alternating":
                raise InputError(f"{where}: estimator 'alternating' has no meaning for the "
                                 "junocam kind; use 'batch' (joint swaths), 'kalman' "
                                 "(sequential) or 'simultaneous' (each swath alone)")
            cons = m.constraints
            if isinstance(cons, str):
                if cons not in PARAMETER_SETS:
                    raise InputError(f"{where} constraints: unknown parameter set {cons!r} for "
                                     f"the junocam kind; known: {list(PARAMETER_SETS)} or a "
                                     "table {fixed = {NAME = VALUE, ...}}")
                fixed = {k: (truth[k] if v is None else v) for k, v in
                         PARAMETER_SETS[cons].items()}
            else:
                unknown = set(cons) - {"fixed", "name", "description"}
                if unknown or cons.get("ties"):
                    raise InputError(f"{where} constraints: the junocam kind takes "
                                     "{fixed = {NAME = VALUE, ...}} (no ties)")
                fixed = {}
                for k, v in dict(cons.get("fixed", {})).items():
                    if k not in _NAMES:
                        raise InputError(f"{where} constraints: unknown parameter {k!r} "
                                         f"(parameters: {list(_NAMES)})")
                    if isinstance(v, bool) or not isinstance(v, int | float) \
                            or not math.isfinite(v):
                        raise InputError(f"{where} constraints: fixed {k} must be a finite "
                                         f"number, got {v!r}")
                    fixed[k] = float(v)
            if scenario.attitude == "known":
                for k in ("p1", "p2", "p3"):
                    fixed.setdefault(k, 0.0)
            free_g = np.array([i for i in _GIDX if _NAMES[i] not in fixed], dtype=int)
            free_f = np.array([i for i in range(4) if _NAMES[i] not in fixed], dtype=int)
            if not len(free_g) and not len(free_f):
                raise InputError(f"{where}: every parameter is fixed")
            out.append(JunoCamPlan(m.name, m.estimator, fixed, free_g, free_f))
        return tuple(out)

    def check(self, scenario) -> None:
        n = scenario.sensor.n_swaths
        if scenario.frames != n:
            raise InputError(f"{scenario.source}: [frames] count = {scenario.frames} but "
                             f"[swaths] describes {n} swath(s): a frame is a swath")
        self.plans(scenario)
        self.check_output(scenario)

    def engine(self, scenario) -> JunoCamEngine:
        return JunoCamEngine(scenario, self.plans(scenario))


# ------------------------------------------------------------------------------- engine
@dataclass
class _Swath:
    """One swath's rows for a chunk: shared geometry (leading axis 1) or per experiment
    (leading axis E), padded with zero weights."""

    v: np.ndarray  # (E|1, n, 3)
    s: np.ndarray  # (E|1, n)
    off: np.ndarray  # (E|1, n)
    B1: np.ndarray  # (E|1, 1, 3, 3)
    w: np.ndarray  # (E|1, n) 1/sigma, 0 for padding
    z: np.ndarray  # (E, n, 2) measured


@dataclass
class _Packed:
    """Every swath's rows of a chunk concatenated (swath ``k``: rows ``starts[k] ..
    starts[k + 1]``), for the compiled update."""

    v: np.ndarray  # (E|1, n_rows, 3)
    s: np.ndarray  # (E|1, n_rows) float
    off: np.ndarray  # (E|1, n_rows)
    b1: np.ndarray  # (E|1, K, 3, 3)
    w: np.ndarray  # (E|1, n_rows)
    z: np.ndarray  # (E, n_rows, 2)
    starts: np.ndarray  # (K + 1,)


class JunoCamEngine:
    """Vectorised simulation, estimation and prediction for a junocam scenario.

    Parameters
    ----------
    scenario : Scenario
    plans : tuple of JunoCamPlan
    compiled : bool
        Form every swath's normal equations with the compiled kernels
        (:func:`~alignest.instruments._junocam_kernels.normal_stack`: one pass over
        each experiment's rows, only ``J^T J`` and ``J^T r`` kept; default), or with
        the NumPy closed form :func:`~alignest.instruments.junocam_swaths.swath_pixels`
        and products of the stacked Jacobians (the reference the benchmark and the
        tests compare with; the same results to rounding).
    """

    def __init__(self, scenario, plans: Sequence[JunoCamPlan], *, compiled: bool = True):
        from ..stars.readers import load_catalog

        self.compiled = bool(compiled)
        if self.compiled:
            from ..instruments import _junocam_kernels

            # before any process pool forks (workers inherit the compiled kernels)
            _junocam_kernels.warm_up("monte-carlo")
            self._kernels = _junocam_kernels
        self.scenario = scenario
        self.plans = tuple(plans)
        s = scenario.sensor
        self.sensor = s
        self.K = s.n_swaths
        self.names = JunoCamKind().parameter_names(scenario)
        cat = load_catalog(s.catalog)
        with np.errstate(invalid="ignore"):
            bright = np.flatnonzero(np.isfinite(cat.mag) & (cat.mag <= s.mag_limit))
        if not bright.size:
            raise InputError(f"{scenario.source}: [stars] mag_limit = {s.mag_limit:g}: no "
                             f"star of catalog {cat.name!r} is that bright")
        self.v = cat.unit_vectors(s.epoch, indices=bright)
        truth = dict(scenario.truth.intrinsics)
        self.truth = np.array([[0.0, 0.0, 0.0, spin] + [truth[n] for n in GLOBAL_PARAMS]
                               for spin in s.spins])  # (K, 9)
        self.tol = scenario.solver.tolerance
        self.max_iter = scenario.solver.max_iterations
        self._fixed = None
        if s.R0s is not None:
            self._fixed = [self._blips(k, s.R0s[k], "") for k in range(self.K)]
            self._check_observable()

    # -- simulation -------------------------------------------------------------------------
    def _blips(self, k: int, R0: np.ndarray, where: str):
        s = self.sensor
        b = visible_blips(self.v, s.configs[k], R0, self.truth[k], duplicates=s.duplicates,
                          margin_px=s.edge_margin_px)
        if len(b) < MIN_BLIPS:
            raise InsufficientDataError(
                f"{self.scenario.source}: swath {k + 1} (readout line "
                f"{s.configs[k].readout_start_line:g}){where} records {len(b)} blip(s) of "
                f"stars brighter than {s.mag_limit:g} mag; at least {MIN_BLIPS} are needed "
                "(raise [stars] mag_limit or change the attitude)")
        return b, R0

    def simulate(self, streams: Sequence[np.random.SeedSequence]) -> list[_Swath]:
        """Geometry and noisy blips of every swath of the experiments (one stream each)."""
        s = self.sensor
        E, K = len(streams), self.K
        rngs = [np.random.default_rng(st) for st in streams]
        if self._fixed is not None:
            geo = [self._fixed] * E
        else:
            geo = []
            for e, rng in enumerate(rngs):
                if s.attitude == "random":
                    r = random_attitude(rng)
                    R0s = [r] * K
                else:
                    R0s = [random_attitude(rng) for _ in range(K)]
                geo.append([self._blips(k, R0s[k], f" in experiment {e}") for k in range(K)])
        noise = [[rng.normal(size=(len(geo[e][k][0]), 2)) * s.noise_px for k in range(K)]
                 for e, rng in enumerate(rngs)]
        out = []
        for k in range(K):
            cfg = s.configs[k]
            if self._fixed is not None:
                b, R0 = self._fixed[k]
                n = len(b)
                out.append(_Swath(
                    v=self.v[b.star][None], s=b.subframe[None],
                    off=swath_offset(cfg, b.subframe)[None], B1=R0[None, None],
                    w=np.full((1, n), 1.0 / s.noise_px),
                    z=b.xy[None] + np.stack([noise[e][k] for e in range(E)])))
                continue
            n = max(len(geo[e][k][0]) for e in range(E))
            v = np.empty((E, n, 3))
            sf = np.zeros((E, n), dtype=np.int64)
            w = np.zeros((E, n))
            z = np.zeros((E, n, 2))
            B1 = np.empty((E, 1, 3, 3))
            for e in range(E):
                b, R0 = geo[e][k]
                m = len(b)
                v[e, :m] = self.v[b.star]
                v[e, m:] = self.v[b.star[0]]  # padding: a valid row with zero weight
                sf[e, :m], sf[e, m:] = b.subframe, b.subframe[0]
                w[e, :m] = 1.0 / s.noise_px
                z[e, :m] = b.xy + noise[e][k]
                z[e, m:] = b.xy[0]
                B1[e, 0] = R0
            out.append(_Swath(v=v, s=sf, off=swath_offset(cfg, sf), B1=B1, w=w, z=z))
        return out

    # -- model --------------------------------------------------------------------------------
    @staticmethod
    def _linearize(sw: _Swath, p: np.ndarray, z: bool = True):
        """Whitened residuals (E, 2n) and Jacobian (E, 2n, 9) of a swath at params (E, 9)."""
        y, jac, cz = swath_pixels(sw.v, p[:, None, :], sw.s, sw.off, sw.B1, jacobian=True)
        if not np.all(cz < 0.0):
            raise InputError("a star moved behind the camera during the fit")
        w = sw.w[..., None]
        jw = jac * w[..., None]
        E = p.shape[0]
        r = ((sw.z - y) * w).reshape(E, -1) if z else None
        return r, np.broadcast_to(jw, (E,) + jw.shape[1:]).reshape(E, -1, jw.shape[-1])

    def _normal(self, sw: _Swath, p: np.ndarray, z: bool = True):
        """Whitened ``J^T J`` (E|1, 9, 9) and ``J^T r`` (E, 9) of a swath at params
        (E|1, 9), in the full parameters (compiled: :meth:`_linearize`'s products
        without the rows)."""
        try:
            return self._kernels.normal_stack(sw.v, sw.s, sw.off, sw.B1[:, 0], sw.w, p,
                                              _POWERS, z=sw.z if z else None)
        except BehindSensorError:
            raise InputError("a star moved behind the camera during the fit") from None

    def _params(self, plan: JunoCamPlan, g: np.ndarray, f: np.ndarray, k: int) -> np.ndarray:
        """Full 9-vectors of swath ``k`` for the experiments (E, 9)."""
        E = g.shape[0]
        p = np.broadcast_to(self.truth[k], (E, 9)).copy()
        for name, value in plan.fixed.items():
            p[:, _NAMES.index(name)] = value
        p[:, plan.free_g] = g
        p[:, plan.free_f] = f[:, k]
        return p

    # -- one update ---------------------------------------------------------------------------
    def _pack(self, data: list[_Swath]) -> _Packed:
        """The swaths' rows concatenated for the compiled update."""
        starts = np.cumsum([0] + [sw.v.shape[1] for sw in data])
        return _Packed(v=np.concatenate([sw.v for sw in data], axis=1),
                       s=np.concatenate([sw.s for sw in data], axis=1).astype(float),
                       off=np.concatenate([sw.off for sw in data], axis=1),
                       b1=np.concatenate([sw.B1 for sw in data], axis=1),
                       w=np.concatenate([sw.w for sw in data], axis=1),
                       z=np.concatenate([sw.z for sw in data], axis=1), starts=starts)

    def _solve_compiled(self, plan: JunoCamPlan, g, f, swaths, packed: _Packed, prior, label):
        """:meth:`_solve` in one compiled call
        (:func:`~alignest.instruments._junocam_kernels.gauss_newton_fit`)."""
        k = self._kernels
        its, not_conv, N, code = k.gauss_newton_fit(
            packed.v, packed.s, packed.off, packed.b1, packed.w, packed.z, packed.starts,
            np.asarray(swaths), self.truth, list(plan.fixed_items), plan.free_g, plan.free_f,
            _POWERS, g, f, prior=prior, max_iterations=self.max_iter, tolerance=self.tol)
        if code == k.GN_BEHIND:
            raise InputError("a star moved behind the camera during the fit")
        if code == k.GN_NO_INFORMATION:
            raise UnobservableError(f"method {plan.name!r}{label}: a free parameter has no "
                                    "information")
        if code == k.GN_SINGULAR:
            raise UnobservableError(f"method {plan.name!r}{label}: singular normal equations")
        return its, not_conv, self._eliminated(plan, N, prior)

    @staticmethod
    def _eliminated(plan: JunoCamPlan, N, prior):
        """Information of ``g`` with the update's frames eliminated (prior included), or
        None without a prior."""
        ng, nf = plan.ng, plan.nf
        if prior is None or not ng:
            return None
        a, c = N[:, :ng, :ng], N[:, :ng, ng:]
        dd = N[:, ng:, ng:]
        return a - c @ np.linalg.solve(dd, np.swapaxes(c, 1, 2)) if nf else a

    def _solve(self, plan: JunoCamPlan, g, f, swaths, data, prior=None, label="", packed=None):
        """Gauss-Newton on the intrinsics ``g`` (E, ng) and the frames ``f[:, swaths]``,
        in place; ``prior = (Lambda, g0)`` adds ``(g - g0)^T Lambda (g - g0)``.

        Returns (iterations summed over experiments, not converged, information of the
        intrinsics with the frames eliminated at the solution (E, ng, ng)). With
        ``packed`` (:meth:`_pack`) the compiled update runs instead (the same steps).
        """
        if packed is not None:
            return self._solve_compiled(plan, g, f, swaths, packed, prior, label)
        E, ng, nf = g.shape[0], plan.ng, plan.nf
        n = ng + nf * len(swaths)
        active = np.ones(E, dtype=bool)
        prev = np.full(E, np.inf)
        its = 0
        N = None
        for it in range(1, self.max_iter + 2):
            N = np.zeros((E, n, n))
            b = np.zeros((E, n))
            for j, k in enumerate(swaths):
                r, J = self._linearize(data[k], self._params(plan, g, f, k))
                cols = np.concatenate([plan.free_g, plan.free_f])
                Jk = J[..., cols]
                idx = np.concatenate([np.arange(ng), ng + j * nf + np.arange(nf)])
                N[:, idx[:, None], idx[None, :]] += np.einsum("eri,erj->eij", Jk, Jk)
                b[:, idx] += np.einsum("eri,er->ei", Jk, r)
            if prior is not None and ng:
                lam, g0 = prior
                N[:, :ng, :ng] += lam
                b[:, :ng] += np.einsum("eij,ej->ei", lam, g0 - g)
            if it > self.max_iter:
                break
            d = np.sqrt(np.einsum("eii->ei", N))
            if not np.all(d > 0):
                raise UnobservableError(f"method {plan.name!r}{label}: a free parameter has no "
                                        "information")
            ns = N / (d[:, :, None] * d[:, None, :])
            try:
                inv = np.linalg.inv(ns)
            except np.linalg.LinAlgError:
                raise UnobservableError(f"method {plan.name!r}{label}: singular normal "
                                        "equations") from None
            step = np.einsum("eij,ej->ei", inv, b / d) / d
            sig = np.sqrt(np.abs(np.einsum("eii->ei", inv))) / d
            size = np.max(np.abs(step) / sig, axis=1)
            step[~active] = 0.0
            g += step[:, :ng]
            for j, k in enumerate(swaths):
                f[:, k] += step[:, ng + j * nf:ng + (j + 1) * nf]
            its += int(active.sum())
            # converged below the tolerance, or at the rounding floor (no more decrease)
            done = (size < self.tol) | ((size < 1e-6) & (size > 0.5 * prev))
            prev = np.where(active, size, prev)
            active &= ~done
            if not np.any(active):
                break
        not_conv = int(active.sum())
        # information of g with this update's frames eliminated, at the solution
        # (the prior included: the filter's posterior information)
        return its, not_conv, self._eliminated(plan, N, prior)

    def run(self, streams: Sequence[np.random.SeedSequence]) -> ChunkEstimates:
        """Simulate the experiments, run every method and propagate the covariances."""
        data = self.simulate(streams)
        packed = self._pack(data) if self.compiled else None
        E, K = len(streams), self.K
        n_full = len(self.names)
        est = np.empty((len(self.plans), E, K, n_full))
        iters = np.zeros(len(self.plans), dtype=np.int64)
        nconv = np.zeros(len(self.plans), dtype=np.int64)
        for m, plan in enumerate(self.plans):
            g = np.broadcast_to(self.truth[0, plan.free_g], (E, plan.ng)).copy()
            g0 = g.copy()
            f = np.broadcast_to(self.truth[:, plan.free_f], (E, K, plan.nf)).copy()
            lam = np.zeros((E, plan.ng, plan.ng))
            for k in range(K):
                label = f" after swath {k + 1}"
                if plan.estimator == "batch":
                    it, nc, _ = self._solve(plan, g, f, list(range(k + 1)), data, label=label,
                                            packed=packed)
                elif plan.estimator == "simultaneous":
                    g[:] = g0
                    it, nc, _ = self._solve(plan, g, f, [k], data, label=label, packed=packed)
                elif plan.estimator == "kalman":
                    it, nc, info = self._solve(plan, g, f, [k], data, prior=(lam, g.copy()),
                                               label=label, packed=packed)
                    if info is not None:
                        lam = info
                else:  # pragma: no cover - refused by plans()
                    raise InputError(f"unknown estimator {plan.estimator!r}")
                iters[m] += it
                nconv[m] += nc
                est[m, :, k] = self._report(plan, g, f)
                report((m * K + k + 1) / (len(self.plans) * K))  # progress within the chunk
        return ChunkEstimates(est, self.predict(data, E), iters, nconv)

    def _report(self, plan: JunoCamPlan, g, f) -> np.ndarray:
        """The reported full vector (E, n_full) from the current estimates."""
        E = g.shape[0]
        out = np.empty((E, len(self.names)))
        base = self._params(plan, g, f, 0)
        out[:, :5] = base[:, _GIDX]
        for k in range(self.K):
            p = self._params(plan, g, f, k)
            out[:, 5 + 4 * k:9 + 4 * k] = p[:, :4]
        return out

    # -- prediction -----------------------------------------------------------------------------
    def _truth_jacobians(self, data: list[_Swath], E: int) -> list[np.ndarray]:
        """Per swath at the truth: the whitened Jacobian (E|1, 2n, 9), or compiled its
        ``J^T J`` (E|1, 9, 9)."""
        out = []
        for k, sw in enumerate(data):
            p = np.ascontiguousarray(np.broadcast_to(self.truth[k], (sw.v.shape[0], 9)))
            if self.compiled:
                out.append(self._normal(sw, p, z=False)[0])
                continue
            _, J = self._linearize(sw, p, z=False)
            out.append(J)  # (E|1, 2n, 9)
        return out

    def _information(self, plan: JunoCamPlan, J: list[np.ndarray], swaths) -> np.ndarray:
        ng, nf = plan.ng, plan.nf
        n = ng + nf * len(swaths)
        lead = max(J[k].shape[0] for k in swaths)
        N = np.zeros((lead, n, n))
        cols = np.concatenate([plan.free_g, plan.free_f])
        for j, k in enumerate(swaths):
            idx = np.concatenate([np.arange(ng), ng + j * nf + np.arange(nf)])
            if self.compiled:
                N[:, idx[:, None], idx[None, :]] += J[k][:, cols[:, None], cols[None, :]]
                continue
            Jk = J[k][..., cols]
            N[:, idx[:, None], idx[None, :]] += np.einsum("eri,erj->eij", Jk, Jk)
        return N

    def _full_index(self, plan: JunoCamPlan, swaths) -> np.ndarray:
        """Positions in the reported vector of the unknowns of a fit of ``swaths``."""
        gpos = [GLOBAL_PARAMS.index(_NAMES[i]) for i in plan.free_g]
        fpos = [5 + 4 * k + i for k in swaths for i in plan.free_f]
        return np.array(gpos + fpos, dtype=int)

    def predict(self, data: list[_Swath], E: int) -> np.ndarray:
        """Sum over experiments of the linear covariance of every reported estimate:
        (n_methods, K, n_full, n_full) (module docstring)."""
        J = self._truth_jacobians(data, E)
        K, n_full = self.K, len(self.names)
        out = np.zeros((len(self.plans), K, n_full, n_full))
        for m, plan in enumerate(self.plans):
            ng, nf = plan.ng, plan.nf
            if plan.estimator == "simultaneous":
                inv = [np.linalg.inv(self._information(plan, J, [k])) for k in range(K)]
            else:
                inv = [np.linalg.inv(self._information(plan, J, list(range(k + 1))))
                       for k in range(K)]
            lead = max(x.shape[0] for x in inv)
            for k in range(K):
                c = np.zeros((lead, n_full, n_full))
                if plan.estimator == "batch":
                    idx = self._full_index(plan, range(k + 1))
                    c[:, idx[:, None], idx[None, :]] = inv[k]
                elif plan.estimator == "simultaneous":
                    idx = self._full_index(plan, [k])
                    c[:, idx[:, None], idx[None, :]] = inv[k]
                    for j in range(k):
                        fj = self._full_index(plan, [j])[ng:]
                        c[:, fj[:, None], fj[None, :]] = inv[j][:, ng:, ng:]
                else:  # kalman: swath j's frame from the fit after j, g from the fit after k
                    gi = self._full_index(plan, [])
                    c[:, gi[:, None], gi[None, :]] = inv[k][:, :ng, :ng]
                    for j in range(k + 1):
                        fj = self._full_index(plan, [j])[ng:]
                        sj = slice(ng + j * nf, ng + (j + 1) * nf)
                        cg = inv[k][:, sj, :ng]
                        c[:, fj[:, None], gi[None, :]] = cg
                        c[:, gi[:, None], fj[None, :]] = np.swapaxes(cg, 1, 2)
                        for i in range(j + 1):
                            fi = self._full_index(plan, [i])[ng:]
                            si = slice(ng + i * nf, ng + (i + 1) * nf)
                            cij = inv[j][:, si, sj]
                            c[:, fi[:, None], fj[None, :]] = cij
                            c[:, fj[:, None], fi[None, :]] = np.swapaxes(cij, 1, 2)
                out[m, k] = c.sum(axis=0) * (E / lead)
        return out

    def _check_observable(self) -> None:
        """Every method's fits are determined with the fixed geometry (before the run)."""
        data = []
        for k in range(self.K):
            b, R0 = self._fixed[k]
            cfg = self.sensor.configs[k]
            data.append(_Swath(v=self.v[b.star][None], s=b.subframe[None],
                               off=swath_offset(cfg, b.subframe)[None], B1=R0[None, None],
                               w=np.full((1, len(b)), 1.0 / self.sensor.noise_px),
                               z=b.xy[None]))
        J = self._truth_jacobians(data, 1)
        for plan in self.plans:
            fits = [list(range(k + 1)) for k in range(self.K)]
            if plan.estimator == "simultaneous":
                fits = [[k] for k in range(self.K)]
            for sw in fits:
                N = self._information(plan, J, sw)[0]
                d = np.sqrt(np.diag(N))
                cond = np.linalg.cond(N / np.outer(d, d)) if np.all(d > 0) else np.inf
                if not np.isfinite(cond) or cond > 1e14:
                    raise UnobservableError(
                        f"{self.scenario.source}: [[method]] {plan.name!r}: the fit of swath(s) "
                        f"{[k + 1 for k in sw]} cannot determine its free parameters "
                        f"(condition number {cond:.3g} of the scaled information matrix)")


register_kind(JunoCamKind())

