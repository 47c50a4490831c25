"""Is a numba compile coming? Say so before it starts (issue 14, first-run feedback).

alignest's compiled kernels (``simulation/_fp_kernels.py`` and any other module
of the package that defines ``numba.njit(cache=True)`` functions) are cached on
disk; the first run on a machine, or after the kernels' source changed, compiles
them: about 8 s on a quiet 2-core machine, several times that on a loaded one,
with nothing else to see. :func:`announce_compiling` prints, on stderr, ::

    alignest: compiling kernels (first run on this machine, about 30 s)

before that happens. It never imports numba itself: it looks only at kernel
modules already imported (a kind imports its kernels when it is loaded), and a
kernel counts as cached when numba's index file for it has an entry for the
current source (numba's own test: the source file's time stamp and size).

A kernel module calls :func:`watch_compiles` when it is imported: a listener on
numba's ``numba:compile`` event (emitted on a real compile only, never on a
cache hit) then prints the same notice before the first compile in the process,
wherever it happens (``alignest calibrate`` as well as ``alignest run``).
"""

from __future__ import annotations

import math
import os
import sys

__all__ = ["uncached_kernels", "compile_seconds_estimate", "announce_compiling",
           "watch_compiles"]

_state = {"announced": False, "quiet": False, "listening": False}

#: seconds to compile one kernel on an idle core (measured: 10 kernels of
#: _fp_kernels in 34 s at a load of 8.7 on 2 cores, i.e. about 8 s idle)
SECONDS_PER_KERNEL = 0.8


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


def compile_seconds_estimate(n_kernels: int) -> float:
    """Expected seconds to compile ``n_kernels``, scaled by the machine's load (the
    1-minute load average per core, at least 1)."""
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except (OSError, AttributeError):
        load = 1.0
    return SECONDS_PER_KERNEL * n_kernels * max(1.0, load)


def _say(n_kernels: int, stream=None) -> None:
    _state["announced"] = True
    n = max(1, math.ceil(compile_seconds_estimate(max(n_kernels, 1))))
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
        _say(len(names), stream)
    return True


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
                _say(len(uncached_kernels()))

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Notice())
    _state["listening"] = True
