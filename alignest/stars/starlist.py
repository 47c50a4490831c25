"""Star lists: measured star images (blips) with optional catalog identifiers.

One CSV schema serves every instrument model. A header line names the columns
(case-insensitive, any order); blank lines and lines starting with ``#`` are
skipped; one record per line.

=========  ========  ==========================================================
column     required  meaning
=========  ========  ==========================================================
``star``   yes       catalog identifier (``HR 4104``, ``HIP 46390``; normalised
                     on reading), empty when the blip is unidentified
``x``      yes       measured x (float; for JunoCam swath pixels, origin at
                     the lower left, x to the right)
``y``      yes       measured y (float; JunoCam: y up)
``sigma``  no        measurement standard deviation, same unit as x and y,
                     > 0; when the column is present every row needs one
``frame``  no        frame or swath label: an integer (``0``) or a string;
                     ``swath`` is accepted as an alias; default 0
``note``   no        free text (e.g. ``paper-discarded``)
=========  ========  ==========================================================

Any other column (e.g. ``hip``) is kept verbatim, as strings, in
:attr:`StarList.extra` and written back by :func:`write_starlist`.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ._csvio import csv_records, number, read_header
from .catalog import normalize_identifier

__all__ = ["StarList", "read_starlist", "write_starlist", "STARLIST_COLUMNS"]

STARLIST_COLUMNS = ("star", "x", "y", "sigma", "frame", "note")
"""The standard star-list columns, in the order they are written."""

_REQUIRED = ("star", "x", "y")
_ALIASES = {"swath": "frame"}


def _frame_label(text: str) -> int | str:
    try:
        return int(text)
    except ValueError:
        return text


def _ro(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class StarList:
    """An immutable list of measured blips (arrays are read-only).

    Attributes
    ----------
    x, y : ndarray, shape (n,)
        Measured positions (instrument units: pixels, focal-plane units...).
    star : ndarray of str, shape (n,)
        Canonical catalog identifiers; ``""`` for an unidentified blip.
    sigma : ndarray, shape (n,), or None
        Measurement standard deviations (same unit as x, y), or None when the
        list gives none.
    frame : ndarray of object, shape (n,)
        Frame/swath label of each blip (int or str); default 0.
    note : ndarray of str, shape (n,)
        Free text, ``""`` by default.
    extra : dict of str to ndarray of str
        Additional columns, verbatim (lower-case names).
    path : pathlib.Path or None
        File the list was read from.
    line_numbers : ndarray of int, shape (n,), or None
        1-based line of each row in ``path``, for error messages.
    """

    x: np.ndarray
    y: np.ndarray
    star: np.ndarray | None = None
    sigma: np.ndarray | None = None
    frame: np.ndarray | None = None
    note: np.ndarray | None = None
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = None
    line_numbers: np.ndarray | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        x = np.asarray(self.x, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape:
            raise InputError(f"star list x and y must be 1-D of equal length, got shapes "
                             f"{x.shape} and {y.shape}")
        n = x.shape[0]
        set_(self, "path", None if self.path is None else Path(self.path))
        lines = self.line_numbers
        if lines is not None:
            lines = np.asarray(lines, dtype=np.int64)
            if lines.shape != (n,):
                raise InputError(f"line_numbers must have shape ({n},), got {lines.shape}")
            set_(self, "line_numbers", _ro(lines))
        for name, arr in (("x", x), ("y", y)):
            bad = ~np.isfinite(arr)
            if np.any(bad):
                i = int(np.argmax(bad))
                raise InputError(f"{self.where(i)}: {name} must be finite, got {arr[i]}")
            set_(self, name, _ro(arr))
        if self.star is None:
            star = np.full(n, "", dtype=str)
        else:
            raw = np.asarray(self.star, dtype=object)
            if raw.shape != (n,):
                raise InputError(f"star must have shape ({n},), got {raw.shape}")
            out = []
            for i, s in enumerate(raw.tolist()):
                s = "" if s is None else str(s).strip()
                if s:
                    try:
                        s = normalize_identifier(s)
                    except InputError as exc:
                        raise InputError(f"{self.where(i)}: {exc}") from None
                out.append(s)
            star = np.array(out, dtype=str) if out else np.zeros(0, dtype="<U1")
        set_(self, "star", _ro(star))
        if self.sigma is not None:
            sigma = np.asarray(self.sigma, dtype=float)
            if sigma.shape != (n,):
                raise InputError(f"sigma must have shape ({n},), got {sigma.shape}")
            bad = ~np.isfinite(sigma) | (sigma <= 0)
            if np.any(bad):
                i = int(np.argmax(bad))
                raise InputError(f"{self.where(i)}: sigma must be finite and > 0, got {sigma[i]}")
            set_(self, "sigma", _ro(sigma))
        frame = (np.zeros(n, dtype=object) if self.frame is None
                 else np.asarray(self.frame, dtype=object))
        if frame.shape != (n,):
            raise InputError(f"frame must have shape ({n},), got {frame.shape}")
        labels = np.empty(n, dtype=object)
        for i, f in enumerate(frame.tolist()):
            if isinstance(f, np.integer):
                f = int(f)
            elif isinstance(f, np.str_):
                f = str(f)
            if isinstance(f, bool) or not isinstance(f, int | str):
                raise InputError(f"{self.where(i)}: frame must be an int or a str, got {f!r}")
            if isinstance(f, str) and not f.strip():
                raise InputError(f"{self.where(i)}: frame label is empty")
            labels[i] = f
        set_(self, "frame", _ro(labels))
        note = np.full(n, "", dtype=str) if self.note is None else np.asarray(self.note, dtype=str)
        if note.shape != (n,):
            raise InputError(f"note must have shape ({n},), got {note.shape}")
        set_(self, "note", _ro(note))
        extra = {}
        for key, values in dict(self.extra).items():
            name = str(key).strip().lower()
            if name in STARLIST_COLUMNS or name in _ALIASES:
                raise InputError(f"extra column {key!r} clashes with a standard column")
            arr = np.asarray(values, dtype=str)
            if arr.shape != (n,):
                raise InputError(f"extra column {key!r} must have shape ({n},), got {arr.shape}")
            extra[name] = _ro(arr)
        set_(self, "extra", extra)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def __repr__(self) -> str:
        return (f"StarList(n={len(self)}, identified={int(self.identified.sum())}, "
                f"path={str(self.path) if self.path else None!r})")

    @property
    def xy(self) -> np.ndarray:
        """Positions as an ``(n, 2)`` array."""
        return np.stack([self.x, self.y], axis=-1)

    @property
    def identified(self) -> np.ndarray:
        """Boolean mask of rows with a catalog identifier."""
        return self.star != ""

    def where(self, i: int) -> str:
        """Location of row ``i`` for messages: ``"path, line N"`` or ``"star list row i"``."""
        if self.line_numbers is not None and self.path is not None:
            return f"{self.path}, line {int(self.line_numbers[i])}"
        if self.line_numbers is not None:
            return f"star list line {int(self.line_numbers[i])}"
        return f"star list row {i}" + (f" of {self.path}" if self.path is not None else "")

    def subset(self, indices: ArrayLike) -> StarList:
        """A new star list with rows ``indices`` (int array or boolean mask)."""
        idx = np.asarray(indices)
        return StarList(
            x=self.x[idx], y=self.y[idx], star=self.star[idx],
            sigma=None if self.sigma is None else self.sigma[idx],
            frame=self.frame[idx], note=self.note[idx],
            extra={k: v[idx] for k, v in self.extra.items()}, path=self.path,
            line_numbers=None if self.line_numbers is None else self.line_numbers[idx],
        )

    def with_stars(self, star: ArrayLike) -> StarList:
        """A copy with the ``star`` column replaced (e.g. after identification)."""
        return StarList(x=self.x, y=self.y, star=star, sigma=self.sigma, frame=self.frame,
                        note=self.note, extra=self.extra, path=self.path,
                        line_numbers=self.line_numbers)


def read_starlist(path: str | os.PathLike) -> StarList:
    """Read a star-list CSV file (schema in the module docstring).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    StarList
        With ``path`` and the 1-based ``line_numbers`` of every row.

    Raises
    ------
    InputError
        Naming the file and line of: a missing required column, a row with the
        wrong number of fields, a non-numeric or non-finite x, y or sigma, a
        sigma <= 0, an empty sigma or frame, or a malformed identifier.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read star list {str(p)!r}: {exc}") from None
    records = csv_records(str(p), text)
    _, names, col = read_header(str(p), records, _REQUIRED, _ALIASES)
    extra_cols = {name: j for name, j in col.items() if name not in STARLIST_COLUMNS}
    star, xs, ys, sig, frames, notes, lines = [], [], [], [], [], [], []
    extras: dict[str, list[str]] = {name: [] for name in extra_cols}
    for lineno, fields in records:
        where = f"{p}, line {lineno}"
        if len(fields) != len(names):
            raise InputError(f"{where}: expected {len(names)} fields as in the header, "
                             f"got {len(fields)}")
        ident = fields[col["star"]]
        if ident:
            try:
                ident = normalize_identifier(ident)
            except InputError as exc:
                raise InputError(f"{where}: {exc}") from None
            where = f"{where} (star {ident})"
        star.append(ident)
        xs.append(number(fields[col["x"]], "x", where))
        ys.append(number(fields[col["y"]], "y", where))
        if "sigma" in col:
            s = number(fields[col["sigma"]], "sigma", where)
            if s <= 0:
                raise InputError(f"{where}: sigma must be > 0, got {fields[col['sigma']]!r}")
            sig.append(s)
        if "frame" in col:
            label = fields[col["frame"]]
            if not label:
                raise InputError(f"{where}: frame is empty (give an integer or a label, or "
                                 "drop the column for a single frame)")
            frames.append(_frame_label(label))
        else:
            frames.append(0)
        notes.append(fields[col["note"]] if "note" in col else "")
        for name, j in extra_cols.items():
            extras[name].append(fields[j])
        lines.append(lineno)
    frame_arr = np.empty(len(frames), dtype=object)
    frame_arr[:] = frames
    return StarList(
        x=np.asarray(xs, dtype=float), y=np.asarray(ys, dtype=float),
        star=np.asarray(star, dtype=object), sigma=np.asarray(sig) if "sigma" in col else None,
        frame=frame_arr, note=np.asarray(notes, dtype=object).astype(str),
        extra={k: np.asarray(v, dtype=object).astype(str) for k, v in extras.items()},
        path=p, line_numbers=np.asarray(lines, dtype=np.int64),
    )


def write_starlist(path: str | os.PathLike, starlist: StarList, *,
                   comments: list[str] | None = None) -> Path:
    """Write a star list as CSV (the schema of :func:`read_starlist`).

    Columns are written in the order ``star, <extra columns>, x, y, [sigma,] frame,
    note``; floats use the shortest repr that reads back exactly.

    Parameters
    ----------
    path : path-like
    starlist : StarList
    comments : list of str, optional
        Lines written first, each prefixed with ``# ``.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    if not isinstance(starlist, StarList):
        raise InputError(f"write_starlist needs a StarList, got {type(starlist).__name__}")
    p = Path(path)
    header = ["star", *starlist.extra, "x", "y"]
    if starlist.sigma is not None:
        header.append("sigma")
    header += ["frame", "note"]
    rows = []
    for i in range(len(starlist)):
        for k in ("note", *starlist.extra):
            value = starlist.note[i] if k == "note" else starlist.extra[k][i]
            if "\n" in value or "\r" in value:
                raise InputError(f"{starlist.where(i)}: {k} contains a line break, which "
                                 "the one-record-per-line star-list format cannot hold")
        row = [starlist.star[i], *(starlist.extra[k][i] for k in starlist.extra),
               repr(float(starlist.x[i])), repr(float(starlist.y[i]))]
        if starlist.sigma is not None:
            row.append(repr(float(starlist.sigma[i])))
        row += [str(starlist.frame[i]), starlist.note[i]]
        rows.append(row)
    with p.open("w", newline="", encoding="utf-8") as fh:
        for line in comments or []:
            for part in str(line).splitlines() or [""]:
                fh.write(f"# {part}".rstrip() + "\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
    return p
