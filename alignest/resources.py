"""What the machine has: memory and disk space, and refusing a job that cannot fit.

A size that cannot fit (``--experiments 100000000000``, ``stars_per_frame =
1000000000``, ``randomwalk --calibrations 1000000000000``) is refused *before*
anything is allocated, with the estimate and the limit in the message, instead of
a MemoryError after minutes. Time is never a reason to refuse: a long run is
told how long it will take (docs/reliability.md, "Sizes and signals").
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .errors import InputError

__all__ = ["available_memory", "free_disk", "format_bytes", "format_seconds",
           "check_memory", "check_disk"]


def available_memory() -> int | None:
    """Bytes of memory a new allocation can use: ``MemAvailable`` of /proc/meminfo
    (Linux), else the physical memory; lowered by an address-space limit
    (``ulimit -v``). None when unknown."""
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY and soft > 0:
            avail = soft if avail is None else min(avail, soft)
    except (ImportError, OSError, ValueError):
        pass
    return avail


def free_disk(path: str | os.PathLike) -> int | None:
    """Free bytes on the file system that holds ``path`` (or its nearest existing
    ancestor); None when unknown."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return shutil.disk_usage(p).free
    except OSError:
        return None


def format_bytes(n: float) -> str:
    """``1.5 GB``, ``320 MB``, ``4.8e+03 TB`` (powers of 1000)."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            v = n / size
            return f"{v:.3g} {unit}" if v < 1e4 else f"{v:.2g} {unit}"
    return f"{int(n)} bytes"


def format_seconds(s: float) -> str:
    """``45 s``, ``12 min``, ``3.5 h``, ``2.1 days``, ``3e+04 years``."""
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    if s < 48 * 3600:
        return f"{s / 3600:.1f} h"
    if s < 730 * 86400:
        return f"{s / 86400:.1f} days"
    return f"{s / (365.25 * 86400):.2g} years"


def check_memory(estimate: float, what: str, advice: str) -> None:
    """Refuse ``what`` when its memory ``estimate`` (bytes) exceeds what is available.

    Raises
    ------
    InputError
        ``WHAT needs about 96 GB of memory; this machine has 21 GB available:
        ADVICE``.
    """
    limit = available_memory()
    if limit is not None and estimate > limit:
        raise InputError(f"{what} needs about {format_bytes(estimate)} of memory; this machine "
                         f"has {format_bytes(limit)} available: {advice}")


def check_disk(estimate: float, where: str | os.PathLike, what: str, advice: str) -> None:
    """Refuse ``what`` when its disk ``estimate`` (bytes) exceeds the free space at
    ``where``.

    Raises
    ------
    InputError
        ``WHAT needs about 4.8 TB of disk in runs/x; 78 GB are free there: ADVICE``.
    """
    free = free_disk(where)
    if free is not None and estimate > free:
        raise InputError(f"{what} needs about {format_bytes(estimate)} of disk in {where}; "
                         f"{format_bytes(free)} are free there: {advice}")
