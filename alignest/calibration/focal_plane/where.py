"""Star-list rows and frames in messages: file, line, frame and star."""

from __future__ import annotations

import numpy as np

from ...stars.starlist import StarList

__all__ = ["line_of", "row_where", "frame_lines"]


def line_of(starlist: StarList, i) -> int | None:
    return None if starlist.line_numbers is None else int(starlist.line_numbers[int(i)])


def row_where(starlist: StarList, i: int) -> str:
    star = starlist.star[i] or "unidentified blip"
    return f"{starlist.where(i)} (frame {starlist.frame[i]!r}, {star})"


def frame_lines(starlist: StarList, rows: np.ndarray, limit: int = 6) -> str:
    lines = [line_of(starlist, r) for r in rows]
    if any(v is None for v in lines):
        shown = ", ".join(str(int(r)) for r in rows[:limit])
        return f"rows {shown}" + (" ..." if len(rows) > limit else "")
    shown = ", ".join(str(v) for v in lines[:limit])
    return ("line " if len(lines) == 1 else "lines ") + shown + (" ..." if len(lines) > limit
                                                                 else "")
