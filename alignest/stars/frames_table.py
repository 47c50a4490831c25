"""The frames table beside a star list made from images: ``STARLIST.frames.csv``.

``alignest extract IMAGE... --out STARLIST.csv`` writes, beside the star list,
one row per image (docs/images.md)::

    frame,file,time,width,height
    0,2019-07-29T204726_Alt40_Azi-135_Try1.tiff,,1024,768

============  ========  =========================================================
column        required  meaning
============  ========  =========================================================
``frame``     yes       the star list's frame label (an integer, else a string)
``file``      no        the image file
``time``      no        the frame time (ISO 8601 or a Julian year; empty = unknown)
``width``     yes       image width W in pixels (x runs over 0 .. W-1)
``height``    yes       image height H in pixels (y runs over 0 .. H-1)
============  ========  =========================================================

Header names are case-insensitive, ``#`` starts a comment line, other columns
are ignored. Every error names the file and the line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ._csvio import csv_records, frame_label, read_header

__all__ = ["FrameInfo", "frames_table_path", "read_frames_table"]


@dataclass(frozen=True)
class FrameInfo:
    """One row of a frames table.

    Attributes
    ----------
    frame : int or str
        Frame label, as in the star list.
    file : str
        Image file ("" when not given).
    time : str
        Frame time as written ("" when unknown); see
        :func:`alignest.stars.catalog.julian_year`.
    width, height : int
        Image size in pixels.
    line : int
        1-based line in the table.
    """

    frame: int | str
    file: str
    time: str
    width: int
    height: int
    line: int


def frames_table_path(starlist_path: str | os.PathLike) -> Path:
    """``STARLIST.frames.csv`` beside ``STARLIST.csv`` (the star list's suffix replaced)."""
    p = Path(starlist_path)
    return p.with_name(p.stem + ".frames.csv")


def _size(text: str, what: str, where: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"{where}: {what} must be a whole number of pixels, got "
                         f"{text!r}") from None
    if value <= 0:
        raise InputError(f"{where}: {what} must be > 0 pixels, got {value}")
    return value


def read_frames_table(path: str | os.PathLike) -> dict[int | str, FrameInfo]:
    """Read a frames table.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    dict
        ``{frame label: FrameInfo}`` in file order.

    Raises
    ------
    InputError
        Naming the file and line of a missing column, a row with the wrong number
        of fields, an empty or repeated frame, or a width or height that is not a
        positive whole number; a table without rows.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read frames table {str(p)!r}: {exc}") from None
    records = csv_records(str(p), text)
    _, names, col = read_header(str(p), records, ("frame", "width", "height"))
    out: dict[int | str, FrameInfo] = {}
    for lineno, fields in records:
        where = f"{p}, line {lineno}"
        if len(fields) != len(names):
            raise InputError(f"{where}: expected {len(names)} fields as in the header, "
                             f"got {len(fields)}")
        raw = fields[col["frame"]]
        if not raw:
            raise InputError(f"{where}: frame is empty")
        label = frame_label(raw)
        if label in out:
            raise InputError(f"{where}: frame {label!r} is given twice (first on line "
                             f"{out[label].line})")
        out[label] = FrameInfo(
            frame=label, file=fields[col["file"]] if "file" in col else "",
            time=fields[col["time"]] if "time" in col else "",
            width=_size(fields[col["width"]], "width", where),
            height=_size(fields[col["height"]], "height", where), line=lineno)
    if not out:
        raise InputError(f"{p}: the frames table has a header but no frames")
    return out
