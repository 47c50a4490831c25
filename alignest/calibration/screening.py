"""Rows of a star list that must not enter a fit as they are, found before it.

:func:`duplicate_rows` finds exact repeats: the same frame, star, x and y as an
earlier row. A repeated row is not a second measurement; fitted twice it counts
as independent data and shrinks every 1-sigma by ``1/sqrt(2)`` without a word
(issue 12, item 5). The repeats are excluded (the first copy is kept) and
reported. One star at two *different* positions -- JunoCam's blips of a star
in two overlapping framelets -- is not a repeat.
"""

from __future__ import annotations

import numpy as np

from ..stars.starlist import StarList

__all__ = ["duplicate_rows", "duplicate_exclusions"]


def duplicate_rows(starlist: StarList) -> np.ndarray:
    """For every row, the earlier row it repeats exactly (-1 if none).

    Two rows are the same when ``frame``, ``star``, ``x`` and ``y`` are equal (x and y
    compared as the floats read, exactly; -0.0 equals 0.0).

    Returns
    -------
    ndarray of int, shape (n,)
        Index of the first row with the same values, or -1 for a first occurrence.
    """
    n = len(starlist)
    out = np.full(n, -1, dtype=np.intp)
    if n < 2:
        return out
    # one integer key per column (labels and identifiers by their distinct values, x and y
    # by their bits), then the first row of every distinct key
    _, frame = np.unique(np.asarray([str(f) for f in starlist.frame.tolist()]),
                         return_inverse=True)
    _, star = np.unique(np.asarray(starlist.star, dtype=str), return_inverse=True)
    keys = np.column_stack([frame.ravel(), star.ravel(),
                            (np.asarray(starlist.x, dtype=float) + 0.0).view(np.int64),
                            (np.asarray(starlist.y, dtype=float) + 0.0).view(np.int64)])
    order = np.lexsort(keys.T[::-1])  # stable: equal keys stay in row order
    ks = keys[order]
    start = np.concatenate([[True], np.any(ks[1:] != ks[:-1], axis=1)])
    owner = np.empty(n, dtype=np.intp)
    owner[order] = order[np.flatnonzero(start)[np.cumsum(start) - 1]]
    rep = owner != np.arange(n)
    out[rep] = owner[rep]
    return out


def duplicate_exclusions(starlist: StarList, repeats: np.ndarray, limit: int = 10
                         ) -> list[str]:
    """The exclusion messages of the repeated rows (``repeats`` from
    :func:`duplicate_rows`): one per repeat up to ``limit``, then a count."""
    dup = np.flatnonzero(repeats >= 0)
    out = []
    for i in dup[:limit].tolist():
        j = int(repeats[i])
        star = starlist.star[i] or "unidentified blip"
        out.append(f"{starlist.where(i)} (frame {starlist.frame[i]!r}, {star}) repeats "
                   f"{_short_where(starlist, j)} exactly (same frame, star, x and y): "
                   "excluded, a repeated row is not another measurement")
    if dup.size > limit:
        out.append(f"{_source(starlist)}: {dup.size - limit} more exact repeats of earlier "
                   f"rows excluded ({dup.size} in all)")
    return out


def _source(starlist: StarList) -> str:
    return str(starlist.path) if starlist.path is not None else "the star list"


def _short_where(starlist: StarList, j: int) -> str:
    if starlist.line_numbers is not None:
        return f"line {int(starlist.line_numbers[j])}"
    return f"row {j}"
