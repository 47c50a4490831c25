"""Option types shared by several sub-commands (standard library only: the parsers use
them)."""

from __future__ import annotations

import argparse
import os

__all__ = ["usable_cores", "workers_type"]


def usable_cores() -> int:
    """The number of CPU cores this process may run on (its affinity mask where the
    platform has one, else :func:`os.cpu_count`), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def workers_type(text: str) -> int:
    """``--workers N|auto``: a positive number of worker processes; ``auto`` is one per
    usable core (:func:`usable_cores`).

    Raises
    ------
    argparse.ArgumentTypeError
        Anything else (argparse reports it naming ``--workers``).
    """
    if str(text).strip().lower() == "auto":
        return usable_cores()
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a positive integer or 'auto', got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer or 'auto', got {text!r}")
    return n
