"""Scenario kinds: what a Monte Carlo simulates, behind one small interface.

The harness (:mod:`alignest.simulation.montecarlo`) is model-agnostic: seeding,
execution, checkpoints, statistics, prediction bookkeeping and figures are shared,
and a *kind* supplies the rest:

* the tables it reads from the scenario file (``[sensor]``, ``[truth]``) and their
  validation (:meth:`ScenarioKind.parse`, :meth:`ScenarioKind.check`);
* the names and units of the full parameter vector it reports;
* a methods engine (:meth:`ScenarioKind.engine`) that, given the experiments'
  random streams, simulates their data, runs every method of the scenario on it
  and returns the full parameter estimates after every frame together with the
  analytic (linearly propagated) covariance of every method.

The built-in kinds are ``"focal-plane"`` (the Shuster & Lopes sensor,
:mod:`alignest.simulation.focal_plane`) and ``"junocam"`` (single- and
multi-swath JunoCam calibration, :mod:`alignest.simulation.junocam`); others
register with
:func:`register_kind`. A kind must be importable in worker processes (it is
re-created there from the scenario).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..errors import InputError
from .scenario import parse_quantity

__all__ = ["ChunkEstimates", "Engine", "ScenarioKind", "register_kind", "get_kind",
           "kind_names"]


@dataclass(frozen=True)
class ChunkEstimates:
    """What a methods engine returns for a chunk of experiments.

    Attributes
    ----------
    estimates : ndarray, shape (n_methods, n_experiments, n_frames, n_full)
        Full parameter vector (kind's ``parameter_names`` order, parameters' own
        units) of every method after every frame; a group not updated on a frame
        holds its latest estimate, a fixed parameter its fixed value.
    covariance_sum : ndarray, shape (n_methods, n_frames, n_full, n_full)
        Sum over the chunk's experiments of the analytic covariance of the full
        estimate given each experiment's geometry (linear propagation
        ``s_k = A_k s_{k-1} + B_k v_k``); the harness divides by the number of
        experiments.
    iterations : ndarray of int, shape (n_methods,)
        Gauss-Newton iterations summed over experiments and frames.
    not_converged : ndarray of int, shape (n_methods,)
        Frame updates that hit the iteration limit.
    other_covariance_sums : dict of str to ndarray
        Further predictions, the same shape as ``covariance_sum`` (for instance
        the linearisations it combines); ``NAME`` is reported in ``summary.json``
        as ``predicted_std_NAME``.
    """

    estimates: np.ndarray
    covariance_sum: np.ndarray
    iterations: np.ndarray
    not_converged: np.ndarray
    other_covariance_sums: dict = field(default_factory=dict)


class Engine(Protocol):
    """A kind's methods engine for one scenario."""

    def run(self, streams: Sequence[np.random.SeedSequence]) -> ChunkEstimates:
        """Simulate and estimate the experiments whose streams are given (in order)."""


class ScenarioKind:
    """Base class of scenario kinds. Subclasses set ``name`` and ``sections``."""

    name: str = ""
    #: top-level TOML tables this kind reads
    sections: tuple[str, ...] = ("sensor", "truth")
    #: ``[[method]] constraints`` when a method gives none
    default_constraints: str = "shuster-lopes"

    def parse(self, tables: Mapping[str, Any], source: str) -> tuple[Any, Any]:
        """Read the kind's tables (``alignest.simulation.scenario.Table`` objects).

        Returns
        -------
        (sensor, truth) : frozen dataclasses
        """
        raise NotImplementedError

    def check(self, scenario) -> None:
        """Cross-check the whole scenario (methods, schedules, quantities)."""

    def check_output(self, scenario) -> None:
        """Check that every ``[output]`` quantity and figure names known parameters and
        methods; an :class:`~alignest.errors.InputError` names the file and entry."""
        names = set(self.parameter_names(scenario))
        for q in scenario.output.quantities + tuple(
                q for f in scenario.output.figures for q in f.quantities):
            bad = [n for n in parse_quantity(q) if n not in names]
            if bad:
                raise InputError(f"{scenario.source}: [output] quantity {q!r}: unknown "
                                 f"parameter {bad[0]!r} (parameters: {sorted(names)})")
        methods = {m.name for m in scenario.methods}
        for i, f in enumerate(scenario.output.figures, 1):
            bad = [m for m in f.methods if m not in methods]
            if bad:
                raise InputError(f"{scenario.source}: [[output.figure]] #{i} methods: no "
                                 f"method {bad[0]!r} (methods: {sorted(methods)})")

    def parameter_names(self, scenario) -> tuple[str, ...]:
        """Names of the full parameter vector reported by the engine."""
        raise NotImplementedError

    def parameter_units(self, scenario) -> dict[str, str]:
        """Unit of every full parameter."""
        raise NotImplementedError

    def engine(self, scenario) -> Engine:
        """The methods engine (built once per process and scenario)."""
        raise NotImplementedError

    def memory_per_experiment(self, scenario) -> float | None:
        """Upper estimate of the engine's working memory per experiment of a chunk
        (bytes), from the scenario's sizes alone, so that a run too large for the
        machine is refused before anything is allocated; None: the harness
        measures two experiments instead."""
        return None

    def truth_values(self, scenario) -> dict[str, float] | None:
        """True value of every full parameter, if the kind knows it (``summary.json``
        then has ``"truth"``, and figures can show the bias); None otherwise."""
        return None


_REGISTRY: dict[str, ScenarioKind] = {}
_BUILTIN = {"focal-plane": "alignest.simulation.focal_plane",
            "junocam": "alignest.simulation.junocam"}


def register_kind(kind: ScenarioKind) -> None:
    """Register a scenario kind under ``kind.name``."""
    if not kind.name:
        raise InputError("a scenario kind needs a name")
    _REGISTRY[kind.name] = kind


def get_kind(name: str) -> ScenarioKind:
    """The kind called ``name`` (built-in kinds are imported on first use)."""
    if name not in _REGISTRY and name in _BUILTIN:
        importlib.import_module(_BUILTIN[name])
    if name not in _REGISTRY:
        raise InputError(f"unknown scenario kind {name!r}; known kinds: {kind_names()}")
    return _REGISTRY[name]


def kind_names() -> list[str]:
    """Registered and built-in kind names."""
    return sorted(set(_REGISTRY) | set(_BUILTIN))
