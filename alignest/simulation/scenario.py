"""Monte Carlo scenario files: TOML read with :mod:`tomllib`, validated into frozen dataclasses.

A scenario says what to simulate (its *kind*: the sensor model, the truth), how
many experiments of how many frames, and which calibration *methods* to compare
on the same data. The schema is documented in ``docs/scenarios.md``; the
Shuster & Lopes (1994) example is ``scenarios/shuster_lopes_1994.toml``.

Every problem is an :class:`~alignest.errors.InputError` whose message names the
file, the table and the key::

    scenarios/x.toml: [sensor] fov_deg must be a number, got 'abc'

Shared tables (read here): ``[scenario]``, ``[frames]``, ``[[method]]``,
``[output]`` and ``[solver]``. The kind named by ``[scenario] kind`` (default
``"focal-plane"``) reads its own tables (``[sensor]`` and ``[truth]`` for the
focal-plane kind), see :mod:`alignest.simulation.kinds`.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = [
    "ESTIMATORS",
    "MethodSpec",
    "FigureSpec",
    "OutputSpec",
    "SolverSpec",
    "Scenario",
    "Table",
    "load_scenario",
    "parse_scenario",
    "parse_quantity",
    "read_text_file",
    "is_plain_name",
]

#: the estimators every kind's methods engine provides
ESTIMATORS = ("alternating", "simultaneous", "batch", "kalman")
#: what a figure shows: the standard deviation, or the bias (mean - truth)
FIGURE_VIEWS = ("std", "bias")
DEFAULT_SCHEDULE = (("theta",), ("distortion",))
#: upper bound of ``[frames] count`` (the experiments have none: the memory and disk
#: estimates of :func:`alignest.simulation.montecarlo.check_size` decide)
MAX_FRAMES = 100_000


class Table:
    """Typed access to one TOML table, with errors naming the file, table and key.

    Parameters
    ----------
    data : mapping
        The table's contents.
    source : str
        File name used in messages.
    label : str
        Table label used in messages, e.g. ``"[sensor]"`` or ``"[[method]] #2"``.

    Call :meth:`finish` after reading every key: a key that was not read is
    unknown and raises, with the closest known key (``did you mean``). A
    required key that is missing is reported together with a key of the table
    that looks like a misspelling of it (``experimnts`` for ``experiments``), and a
    table that is missing together with a table of the file that looks like it.
    """

    def __init__(self, data: Any, source: str, label: str):
        if not isinstance(data, Mapping):
            raise InputError(f"{source}: {label} must be a table, got {data!r}")
        self.data = dict(data)
        self.source = source
        self.label = label
        self._read: set[str] = set()
        self._asked: set[str] = set()  # every key asked for, present or not
        self._absent: str = ""  # why this table is empty: a missing [name] of the file

    @classmethod
    def from_toml(cls, text: str, source: str) -> Table:
        """The top-level table of a TOML document; a syntax error names ``source``.
        A UTF-8 byte-order mark at the start is accepted (editors on Windows add
        one)."""
        try:
            raw = tomllib.loads(text.removeprefix("\ufeff"))
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{source}: invalid TOML: {exc}") from None
        return cls(raw, source, "(top level)")

    def _misspelt(self, key: str) -> str | None:
        """A key of this table, not asked for, that looks like ``key`` misspelt."""
        candidates = [k for k in self.data if k not in self._asked and k != key]
        close = difflib.get_close_matches(key, candidates, n=1, cutoff=0.75)
        return close[0] if close else None

    def error(self, key: str, message: str) -> InputError:
        """An :class:`InputError` about ``key``; for a missing key (``"is required"``),
        with the misspelling of it the table holds, or the misspelt table."""
        text = f"{self.source}: {self.label} {key} {message}"
        if key not in self.data and message.startswith("is required"):
            typo = self._misspelt(key)
            if typo is not None:
                text += f"; {self.label} has an unknown key {typo!r} (did you mean {key!r}?)"
            elif self._absent:
                text += f"; {self._absent}"
        return InputError(text)

    def has(self, key: str) -> bool:
        self._asked.add(key)
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        self._asked.add(key)
        self._read.add(key)
        return self.data.get(key, default)

    def string(self, key: str, default: str | None = None, *, choices=None) -> str:
        self._asked.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required")
            return default
        v = self.raw(key)
        if not isinstance(v, str):
            raise self.error(key, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.error(key, f"must be one of {list(choices)}, got {v!r}")
        return v

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               minimum: float | None = None, below: float | None = None,
               maximum: float | None = None) -> float:
        self._asked.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required")
            return float(default)
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(key, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.error(key, f"must be > 0, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v!r}")
        if below is not None and v >= below:
            raise self.error(key, f"must be < {below}, got {v!r}")
        if maximum is not None and v > maximum:
            raise self.error(key, f"must be <= {maximum:g}, got {v!r}")
        return v

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None,
                maximum: int | None = None) -> int:
        self._asked.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required")
            return int(default)
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(key, f"must be an integer, got {v!r}")
        if minimum is not None and v < minimum:
            raise self.error(key, f"must be >= {minimum}, got {v!r}")
        if maximum is not None and v > maximum:
            raise self.error(key, f"must be <= {maximum}, got {v!r}")
        return int(v)

    def numbers(self, key: str, length: int, default=None) -> tuple[float, ...]:
        self._asked.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required")
            return tuple(float(x) for x in default)
        v = self.raw(key)
        ok = isinstance(v, list) and len(v) == length and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in v)
        if not ok:
            raise self.error(key, f"must be a list of {length} finite numbers, got {v!r}")
        return tuple(float(x) for x in v)

    def strings(self, key: str, default=None) -> tuple[str, ...]:
        self._asked.add(key)
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required")
            return tuple(default)
        v = self.raw(key)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.error(key, f"must be a list of strings, got {v!r}")
        return tuple(v)

    def table(self, key: str, label: str | None = None) -> Table:
        present = key in self.data
        v = self.raw(key, {})
        child = Table(v, self.source, label or f"[{key}]")
        if not present:
            typo = self._misspelt(key)
            child._absent = (f"the file has no {child.label} table" + (
                f" but has [{typo}] (did you mean [{key}]?)" if typo is not None else ""))
        return child

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self._read)
        if unknown:
            known = sorted(self._asked | self._read)
            close = difflib.get_close_matches(unknown[0], known, n=1, cutoff=0.6)
            raise InputError(f"{self.source}: {self.label} unknown key {unknown[0]!r}"
                             + (f" (did you mean {close[0]!r}?)" if close else "")
                             + (f" (and {unknown[1:]})" if len(unknown) > 1 else "")
                             + f"; known keys: {known or 'none'}")


@dataclass(frozen=True)
class MethodSpec:
    """One ``[[method]]`` table: a calibration method compared in the scenario.

    Attributes
    ----------
    name : str
        Reported verbatim (``summary.json`` keys, legends).
    estimator : {"alternating", "simultaneous", "batch", "kalman"}
        ``alternating``: the schedule's groups in turn, each from the current
        frame alone, holding the others at their latest estimates;
        ``simultaneous``: all parameters jointly from the current frame alone;
        ``batch``: all parameters jointly from all frames so far; ``kalman``: the
        sequential (information-filter) form of ``batch``.
    constraints : str or mapping
        A registered constraint-set name (``full``, ``shuster-lopes``,
        ``alternative``, ``orthogonal``, ...) or a user set
        ``{fixed = {...}, ties = {...}}``.
    schedule : tuple of tuple of str
        Groups of parameter names or the group words ``"theta"`` and
        ``"distortion"``; frame ``k`` (1-based) updates group ``(k - 1) mod len``.
        Only used by ``alternating``.
    """

    name: str
    estimator: str
    constraints: str | Mapping[str, Any]
    schedule: tuple[tuple[str, ...], ...] = DEFAULT_SCHEDULE

    @property
    def constraints_label(self) -> str:
        return self.constraints if isinstance(self.constraints, str) else "user"


@dataclass(frozen=True)
class FigureSpec:
    """One ``[[output.figure]]``: a plot of sample std against frame.

    Attributes
    ----------
    file : str
        Base file name (``.png`` and ``.pdf`` are written).
    quantities : tuple of str
    methods : tuple of str
        Method names (empty: every method).
    title : str
    view : {"std", "bias"}
        ``std``: sample and predicted standard deviation against frame;
        ``bias``: mean minus truth against frame (kinds that know their truth).
    """

    file: str
    quantities: tuple[str, ...]
    methods: tuple[str, ...] = ()
    title: str = ""
    view: str = "std"


@dataclass(frozen=True)
class OutputSpec:
    """The ``[output]`` table.

    Attributes
    ----------
    quantities : tuple of str
        Quantities to report and plot: parameter names and linear combinations
        such as ``"b00+theta1"``. Every estimated parameter is reported anyway.
    figures : tuple of FigureSpec
        Explicit figures; without any, one figure per quantity (all methods).
    """

    quantities: tuple[str, ...] = ()
    figures: tuple[FigureSpec, ...] = ()


#: the estimators' measurement models (``[solver] model``)
SOLVER_MODELS = ("exact", "linearised")


@dataclass(frozen=True)
class SolverSpec:
    """The ``[solver]`` table: Gauss-Newton stopping rule for each experiment.

    Attributes
    ----------
    tolerance : float
        An experiment stops iterating once the largest step of its parameters
        is below this (parameter units: rad or focal-plane units); 1e-10.
    max_iterations : int
        Iteration limit per frame update (30).
    model : {"exact", "linearised"}
        The estimators' measurement model: the exact nonlinear one (default), or
        the paper's linearised one (eq 53, ``z = z0 + H lambda`` with ``H`` at the
        a priori point, eqs 58-60), with which every update is a linear least
        squares solved in one step. The data are always simulated with the exact
        model.
    """

    tolerance: float = 1e-10
    max_iterations: int = 30
    model: str = "exact"


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    name, description : str
    kind : str
        Registered scenario kind (``"focal-plane"``).
    experiments : int
    seed : int
        Root of ``numpy.random.SeedSequence(seed).spawn(experiments)``.
    frames : int
    attitude : {"known", "estimated"}
        ``known``: the rotation is the alignment, one for all frames;
        ``estimated``: a frame-specific attitude correction.
    sensor, truth : kind-specific frozen dataclasses
    methods : tuple of MethodSpec
    output : OutputSpec
    solver : SolverSpec
    source : str
        The file it was read from (``"<string>"`` otherwise).
    text : str
        The file's text (recorded with a run, and used to check ``--resume``).
    """

    name: str
    description: str
    kind: str
    experiments: int
    seed: int
    frames: int
    attitude: str
    sensor: Any
    truth: Any
    methods: tuple[MethodSpec, ...]
    output: OutputSpec = field(default_factory=OutputSpec)
    solver: SolverSpec = field(default_factory=SolverSpec)
    source: str = "<string>"
    text: str = ""

    def with_overrides(self, *, experiments: int | None = None,
                       seed: int | None = None) -> Scenario:
        """A copy with another number of experiments or seed (command-line overrides)."""
        from dataclasses import replace

        out = self
        if experiments is not None:
            if isinstance(experiments, bool) or int(experiments) != experiments or experiments < 2:
                raise InputError(f"--experiments must be an integer >= 2, got {experiments!r}")
            out = replace(out, experiments=int(experiments))
        if seed is not None:
            if isinstance(seed, bool) or int(seed) != seed or seed < 0:
                raise InputError(f"--seed must be a non-negative integer, got {seed!r}")
            out = replace(out, seed=int(seed))
        return out

    def method(self, name: str) -> MethodSpec:
        for m in self.methods:
            if m.name == name:
                return m
        raise InputError(f"no method {name!r} in scenario {self.name!r} "
                         f"(methods: {[m.name for m in self.methods]})")


_TERM = re.compile(r"\s*([+-]?)\s*(?:(\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)\s*\*)?\s*([A-Za-z_]\w*)\s*")


#: longest scenario name (it names a directory)
MAX_NAME = 100
_PLAIN = re.compile(r"[\w+-][\w.+-]*")


def is_plain_name(text: str) -> bool:
    """Whether ``text`` is one plain file-name component: letters, digits, ``_ . + -``,
    not starting with ``.`` (so never ``.``, ``..`` or a hidden name), at most
    :data:`MAX_NAME` characters. A scenario name becomes ``runs/NAME``."""
    return isinstance(text, str) and len(text) <= MAX_NAME and bool(_PLAIN.fullmatch(text))


def parse_quantity(text: str) -> dict[str, float]:
    """``"b00+theta1"`` -> ``{"b00": 1.0, "theta1": 1.0}``; ``"a01-b10"``, ``"2*a20"`` too.

    Raises
    ------
    InputError
        When ``text`` is not a sum of (optionally scaled) names.
    """
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"quantity must be a non-empty string, got {text!r}")
    pos, out = 0, {}
    first = True
    while pos < len(text):
        m = _TERM.match(text, pos)
        if not m or m.end() == pos or (not first and not m.group(1)):
            raise InputError(f"cannot read quantity {text!r}: expected names joined by + or -, "
                             f"such as 'b00+theta1'")
        sign = -1.0 if m.group(1) == "-" else 1.0
        coef = float(m.group(2)) if m.group(2) else 1.0
        out[m.group(3)] = out.get(m.group(3), 0.0) + sign * coef
        pos = m.end()
        first = False
    return out


def _method(t: Table, default_constraints: str = "shuster-lopes") -> MethodSpec:
    name = t.string("name")
    if not name.strip():
        raise t.error("name", "must not be empty")
    est = t.string("estimator", choices=ESTIMATORS)
    cons = t.raw("constraints", default_constraints)
    if isinstance(cons, Mapping):
        from ..constraints import ConstraintSet

        try:
            ConstraintSet.from_mapping(cons, name=f"{name} constraints")
        except (InputError, TypeError, ValueError) as exc:
            raise t.error("constraints", f"is not a valid constraint set: {exc}") from None
        cons = dict(cons)
    elif not isinstance(cons, str):
        raise t.error("constraints", f"must be a set name or a table, got {cons!r}")
    schedule = DEFAULT_SCHEDULE
    if t.has("schedule"):
        raw = t.raw("schedule")
        ok = (isinstance(raw, list) and raw and all(
            isinstance(g, list) and g and all(isinstance(n, str) for n in g) for g in raw))
        if not ok:
            raise t.error("schedule", "must be a non-empty list of non-empty lists of "
                          f"parameter names or group words, got {raw!r}")
        if est != "alternating":
            raise t.error("schedule", f"applies only to estimator 'alternating', not {est!r}")
        schedule = tuple(tuple(g) for g in raw)
    t.finish()
    return MethodSpec(name, est, cons, schedule)


def _output(t: Table) -> OutputSpec:
    quantities = t.strings("quantities", default=())
    for q in quantities:
        try:
            parse_quantity(q)
        except InputError as exc:
            raise t.error("quantities", f"entry {q!r}: {exc}") from None
    figs = []
    raw = t.raw("figure", [])
    if not isinstance(raw, list):
        raise t.error("figure", "must be an array of tables [[output.figure]]")
    for i, item in enumerate(raw, 1):
        ft = Table(item, t.source, f"[[output.figure]] #{i}")
        fq = ft.strings("quantities")
        if not fq:
            raise ft.error("quantities", "must not be empty")
        for q in fq:
            try:
                parse_quantity(q)
            except InputError as exc:
                raise ft.error("quantities", f"entry {q!r}: {exc}") from None
        file = ft.string("file", f"figure{i}")
        if not is_plain_name(file) or "+" in file:
            raise ft.error("file", f"must be a plain file name (letters, digits, _ . -, not "
                           f"starting with '.'), got {file!r}")
        figs.append(FigureSpec(file, fq, ft.strings("methods", default=()),
                               ft.string("title", ""),
                               ft.string("view", "std", choices=FIGURE_VIEWS)))
        ft.finish()
    t.finish()
    return OutputSpec(quantities, tuple(figs))


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Validate the TOML text of a scenario.

    Parameters
    ----------
    text : str
        TOML document.
    source : str
        File name used in error messages.

    Raises
    ------
    InputError
        Naming the file, the table and the key of the first problem.
    """
    from .kinds import get_kind

    top = Table.from_toml(text, source)
    sc = top.table("scenario")
    name = sc.string("name")
    if not is_plain_name(name):
        raise sc.error("name", "must be a plain file name (letters, digits, _ . + -, not "
                       f"starting with '.', at most {MAX_NAME} characters): it names the "
                       f"output directory runs/NAME, got {name!r}")
    description = sc.string("description", "")
    kind_name = sc.string("kind", "focal-plane")
    experiments = sc.integer("experiments", minimum=2)
    seed = sc.integer("seed", 0, minimum=0)
    sc.finish()
    try:
        kind = get_kind(kind_name)
    except InputError as exc:
        raise sc.error("kind", str(exc)) from None

    fr = top.table("frames")
    frames = fr.integer("count", minimum=1, maximum=MAX_FRAMES)
    attitude = fr.string("attitude", "known", choices=("known", "estimated"))
    fr.finish()

    raw_methods = top.raw("method", None)
    if not isinstance(raw_methods, list) or not raw_methods:
        raise InputError(f"{source}: at least one [[method]] table is required")
    methods = tuple(_method(Table(m, source, f"[[method]] #{i}"), kind.default_constraints)
                    for i, m in enumerate(raw_methods, 1))
    names = [m.name for m in methods]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{source}: [[method]] name {dup[0]!r} is used twice")

    output = _output(top.table("output")) if top.has("output") else OutputSpec()
    if top.has("solver"):
        st = top.table("solver")
        solver = SolverSpec(st.number("tolerance", 1e-10, positive=True),
                            st.integer("max_iterations", 30, minimum=1, maximum=1000),
                            st.string("model", "exact", choices=SOLVER_MODELS))
        st.finish()
    else:
        solver = SolverSpec()

    kind_tables = {k: top.table(k) for k in kind.sections}
    sensor, truth = kind.parse(kind_tables, source)
    for t in kind_tables.values():
        t.finish()
    top.finish()
    scen = Scenario(name=name, description=description, kind=kind_name,
                    experiments=experiments, seed=seed, frames=frames, attitude=attitude,
                    sensor=sensor, truth=truth, methods=methods, output=output,
                    solver=solver, source=source, text=text)
    kind.check(scen)
    if any(f.view == "bias" for f in output.figures) and kind.truth_values(scen) is None:
        i = next(i for i, f in enumerate(output.figures, 1) if f.view == "bias")
        raise InputError(f"{source}: [[output.figure]] #{i} view 'bias' needs the truth, which "
                         f"the {kind_name!r} kind does not report")
    return scen


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A ``.toml`` file.
    """
    return parse_scenario(read_text_file(path, "scenario file"), str(path))


def read_text_file(path: str | os.PathLike, what: str) -> str:
    """The UTF-8 text of a configuration file (a byte-order mark at its start is
    dropped); a missing or unreadable file raises an
    :class:`~alignest.errors.InputError` naming the path and ``what`` it should be."""
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: {what} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read {what}: {exc}") from None
