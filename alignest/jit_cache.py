"""Is a numba compile coming? Say so before it starts (issue 14, first-run feedback).

alignest's compiled kernels (``simulation/_fp_kernels.py``,
``instruments/_junocam_kernels.py``, ``images/_psf_kernels.py`` and any other
module of the package that defines ``numba.njit(cache=True)`` functions) are cached
on disk; the first run on a machine, or after the kernels' source changed, compiles
them, with nothing else to see. :func:`announce_compiling` prints, on stderr, ::

    alignest: compiling kernels (first run on this machine, about 30 s)

before that happens. It never imports numba itself: it looks only at kernel
modules already imported (a kind imports its kernels when it is loaded), and a
kernel counts as cached when numba's index file for it has an entry for the
current source (numba's own test: the source file's time stamp and size).

A kernel module calls :func:`watch_compiles` when it is imported: a listener on
numba's ``numba:compile`` event (emitted on a real compile only, never on a
cache hit) then prints the same notice before the first compile in the process,
wherever it happens (``alignest calibrate`` as well as ``alignest run``).

The estimate ``N`` is measured, not guessed: :data:`COMPILE_CPU_SECONDS` holds the
CPU seconds of the cold compile of every entry kernel (the kernel a wrapper calls,
with the kernels it calls), measured by ``benchmarks/bench_compile.py`` (each kernel
set in a fresh interpreter with ``NUMBA_CACHE_DIR`` an empty folder) on the
project's shared development machine (2 cores, AMD EPYC, numba 0.61). A compile
announced by the listener is estimated from the kernels compiled with the one that
starts (:data:`COMPILE_GROUPS`, the groups the wrappers' ``warm_up`` loads); the
notice of :func:`announce_compiling` sums every uncached entry kernel imported. The
CPU seconds are scaled by the load: on ``C`` cores with a 1-minute load average
``L`` above ``C`` a process gets about ``C / L`` of a core, so the wall time is the
CPU time times ``max(1, L / C)``. A faster machine compiles faster: the figure is
then an upper bound.
"""

from __future__ import annotations

import math
import os
import sys

__all__ = ["uncached_kernels", "compile_seconds_estimate", "announce_compiling",
           "watch_compiles", "COMPILE_CPU_SECONDS", "COMPILE_GROUPS"]

_state = {"announced": False, "quiet": False, "listening": False}

#: CPU seconds of the cold compile of each entry kernel with the kernels it calls, on
#: the 2-core AMD EPYC development machine (``benchmarks/bench_compile.py``, run 2 of
#: 2026-12-20 at a load of 1.7-2.1 per core; the same compiles took 1.0-1.6x as long
#: in run 1 at 2.2-2.8, and the fit 11.1 s after the model in one process)
COMPILE_CPU_SECONDS: dict[str, float] = {
    # the focal-plane Monte Carlo engine (simulation/_fp_kernels.py, warm_up)
    "alignest.simulation._fp_kernels._rotations": 0.6,
    "alignest.simulation._fp_kernels._star_rows": 1.8,
    "alignest.simulation._fp_kernels._spd_solve": 0.7,
    "alignest.simulation._fp_kernels._spd_inverse": 0.9,
    "alignest.simulation._fp_kernels._project_sparse": 0.2,
    "alignest.simulation._fp_kernels._held_update": 0.5,
    "alignest.simulation._fp_kernels._normal": 2.4,
    # JunoCam (instruments/_junocam_kernels.py): the model's values and Jacobians, its
    # second derivatives, the compiled fit, the Monte Carlo update
    "alignest.instruments._junocam_kernels._first": 4.9,
    "alignest.instruments._junocam_kernels._second": 5.7,
    "alignest.instruments._junocam_kernels._lm": 10.1,
    "alignest.instruments._junocam_kernels._stack": 4.3,
    "alignest.instruments._junocam_kernels._gn": 5.6,
    # star extraction (images/_psf_kernels.py)
    "alignest.images._psf_kernels.fit_batch": 4.2,
}

#: entry kernels one command compiles together (measured with numba's compile events):
#: the first compile of one of them announces the seconds of every uncached one of its
#: group. ``alignest calibrate --model junocam``: the model, then the fit; ``alignest
#: run`` of a JunoCam scenario: the stack, then the update; of a focal-plane one: its
#: engine's warm_up
COMPILE_GROUPS: tuple[tuple[str, ...], ...] = (
    tuple(k for k in COMPILE_CPU_SECONDS if k.startswith("alignest.simulation._fp_kernels.")),
    ("alignest.instruments._junocam_kernels._first", "alignest.instruments._junocam_kernels._lm"),
    ("alignest.instruments._junocam_kernels._stack", "alignest.instruments._junocam_kernels._gn"),
)

#: CPU seconds for a kernel that is in neither table (about the median measured entry)
SECONDS_PER_KERNEL = 2.0


def _dispatchers():
    numba = sys.modules.get("numba")
    if numba is None:
        return
    try:
        kind = numba.core.registry.CPUDispatcher
    except AttributeError:  # pragma: no cover - another numba layout
        return
    for name, mod in list(sys.modules.items()):
        if mod is None or not (name == "alignest" or name.startswith("alignest.")):
            continue
        for value in list(vars(mod).values()):
            if isinstance(value, kind):
                yield f"{name}.{value.__name__}", value


def _cached(disp) -> bool:
    if disp.targetoptions.get("inline") == "always":  # compiled into its callers
        return True
    if disp.overloads:  # compiled in this process already
        return True
    cache = getattr(disp, "_cache", None)
    if cache is None or type(cache).__name__ == "NullCache":
        return False
    try:
        return bool(cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals: unknown means "will compile"
        return False


def uncached_kernels() -> list[str]:
    """Qualified names of the imported alignest kernels that will compile when first
    called (not in numba's disk cache, not compiled in this process)."""
    return sorted(name for name, disp in _dispatchers() if not _cached(disp))


def _load_factor() -> float:
    try:
        return max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))
    except (OSError, AttributeError):
        return 1.0


def compile_seconds_estimate(kernels, load: float | None = None) -> float:
    """Expected wall seconds to compile ``kernels`` (qualified names, or a count of
    kernels not in :data:`COMPILE_CPU_SECONDS`): their measured CPU seconds (entry
    kernels; :data:`SECONDS_PER_KERNEL` for a name not measured, nothing for a kernel
    compiled with an entry) times the load factor ``max(1, L / C)`` (``load``: that
    factor given, else the 1-minute load average ``L`` on ``C`` cores)."""
    if isinstance(kernels, int):
        cpu = SECONDS_PER_KERNEL * kernels
    else:
        cpu = sum(COMPILE_CPU_SECONDS.get(name, 0.0 if _callee(name) else SECONDS_PER_KERNEL)
                  for name in kernels)
    return cpu * (_load_factor() if load is None else max(1.0, load))


def _callee(name: str) -> bool:
    """A kernel of a measured module that is not an entry: compiled with an entry."""
    module = name.rsplit(".", 1)[0]
    return any(k.rsplit(".", 1)[0] == module for k in COMPILE_CPU_SECONDS)


def _group(name: str) -> tuple[str, ...]:
    for group in COMPILE_GROUPS:
        if name in group:
            return group
    return (name,)


def _say(kernels, stream=None) -> None:
    _state["announced"] = True
    n = max(1, math.ceil(compile_seconds_estimate(kernels)))
    print(f"alignest: compiling kernels (first run on this machine, about {n} s)",
          file=stream if stream is not None else sys.stderr, flush=True)


def announce_compiling(quiet: bool = False, stream=None) -> bool:
    """Print ``alignest: compiling kernels (first run on this machine, about N s)`` on
    ``stream`` (stderr) when an imported kernel will compile; return whether one
    will. ``quiet`` suppresses the message (here and in :func:`watch_compiles`'
    listener, for the rest of the process)."""
    _state["quiet"] = _state["quiet"] or quiet
    names = uncached_kernels()
    if not names:
        return False
    if not (_state["quiet"] or _state["announced"]):
        _say(names, stream)
    return True


def _starting(ev) -> list[str]:
    """The uncached kernels compiled with the one whose compile event ``ev`` starts:
    its group's (:data:`COMPILE_GROUPS`), or every uncached kernel of its module."""
    disp = (getattr(ev, "data", None) or {}).get("dispatcher")
    uncached = uncached_kernels()
    name = _qualified(disp) if disp is not None else None
    if name is None:
        return uncached
    group = _group(name)
    if len(group) > 1 or name in COMPILE_CPU_SECONDS:
        return sorted(set(group) & (set(uncached) | {name}))
    module = name.rsplit(".", 1)[0]
    return [k for k in uncached if k.rsplit(".", 1)[0] == module] or [name]


def _qualified(disp) -> str | None:
    fn = getattr(disp, "py_func", None)
    if fn is None:
        return None
    return f"{fn.__module__}.{fn.__name__}"


def watch_compiles() -> None:
    """Say the notice before the first real numba compile in this process (call it
    from a kernel module, after importing numba; idempotent)."""
    if _state["listening"]:
        return
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba without the event API
        return

    class _Notice(event.Listener):
        def on_start(self, ev):
            if not (_state["announced"] or _state["quiet"]):
                _say(_starting(ev))

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Notice())
    _state["listening"] = True
