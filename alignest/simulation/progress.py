"""Progress from inside a chunk of experiments.

The Monte Carlo harness runs the experiments in fixed chunks of 500 (the merge
order, bit-identity and ``--resume`` depend on them), and one chunk can take many
seconds. A methods engine calls :func:`report` as it goes (after every frame of
every method, say) with the fraction of its chunk done; the harness routes it to
the progress bar: directly when the chunk runs in this process, through a shared
array when it runs in a pool worker. Without a harness listening, :func:`report`
does nothing and costs one global lookup.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["report", "reporting_to"]

_sink: Callable[[float], None] | None = None


def report(fraction: float) -> None:
    """The engine has done ``fraction`` (0 .. 1) of the current chunk's work."""
    if _sink is not None:
        _sink(min(max(float(fraction), 0.0), 1.0))


@contextlib.contextmanager
def reporting_to(sink: Callable[[float], None] | None) -> Iterator[None]:
    """Send :func:`report` calls to ``sink`` inside the block."""
    global _sink
    saved = _sink
    _sink = sink
    try:
        yield
    finally:
        _sink = saved
