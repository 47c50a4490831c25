"""Star lists: measured star images (blips) with optional catalog identifiers.

One CSV schema serves every instrument model. A header line names the columns
(case-insensitive, any order); blank lines and lines starting with ``#`` are
skipped; one record per line.

===========  ========  ========================================================
column       required  meaning
===========  ========  ========================================================
``star``     yes       catalog identifier (``HR 4104``, ``HIP 46390``;
                       normalised on reading), empty when the blip is
                       unidentified
``x``        yes       measured x (float; for JunoCam swath pixels, origin at
                       the lower left, x to the right)
``y``        yes       measured y (float; JunoCam: y up)
``sigma``    no        measurement standard deviation, same unit as x and y,
                       > 0; when the column is present every row needs one
``sigma_x``  no        standard deviation of x (> 0), with ``sigma_y`` and
                       ``rho_xy`` the full 2x2 covariance of (x, y)
``sigma_y``  no        standard deviation of y (> 0)
``rho_xy``   no        correlation coefficient of x and y, ``|rho_xy| < 1``;
                       the three covariance columns come together (all or
                       none) and every row needs all three
``frame``    no        frame or swath label: an integer (``0``) or a string;
                       ``swath`` is accepted as an alias; default 0
``note``     no        free text (e.g. ``paper-discarded``)
===========  ========  ========================================================

Any other column (e.g. ``hip``, or ``mag``: a catalog or instrumental magnitude)
is kept verbatim, as strings, in :attr:`StarList.extra` and written back by
:func:`write_starlist`.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ._csvio import csv_records, csv_table, number, read_header
from ._csvio import frame_label as _frame_label
from .catalog import normalize_identifier

__all__ = ["StarList", "read_starlist", "write_starlist", "STARLIST_COLUMNS",
           "COVARIANCE_COLUMNS"]

STARLIST_COLUMNS = ("star", "x", "y", "sigma", "sigma_x", "sigma_y", "rho_xy", "frame", "note")
"""The standard star-list columns, in the order they are written."""

_REQUIRED = ("star", "x", "y")
COVARIANCE_COLUMNS = ("sigma_x", "sigma_y", "rho_xy")
"""The optional full-covariance columns; present all together or not at all."""
_ALIASES = {"swath": "frame"}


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
    sigma_x, sigma_y, rho_xy : ndarray, shape (n,), or None
        The full covariance of each blip's (x, y): standard deviations of x and
        y (same unit, > 0) and their correlation coefficient (``|rho_xy| < 1``); all
        three or none. :attr:`covariance` assembles the 2x2 matrices.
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
    sigma_x: np.ndarray | None = None
    sigma_y: np.ndarray | None = None
    rho_xy: np.ndarray | None = None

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
            out = self._identifiers(raw.tolist())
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
        given = [name for name in COVARIANCE_COLUMNS if getattr(self, name) is not None]
        if given and len(given) != len(COVARIANCE_COLUMNS):
            missing = [name for name in COVARIANCE_COLUMNS if name not in given]
            raise InputError(f"{', '.join(COVARIANCE_COLUMNS)} come together: "
                             f"{', '.join(given)} given without {', '.join(missing)}")
        for name in given:
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (n,):
                raise InputError(f"{name} must have shape ({n},), got {arr.shape}")
            bad = ~np.isfinite(arr) | ((np.abs(arr) >= 1) if name == "rho_xy" else (arr <= 0))
            if np.any(bad):
                i = int(np.argmax(bad))
                rule = "|rho_xy| < 1" if name == "rho_xy" else f"{name} > 0"
                raise InputError(f"{self.where(i)}: {name} must be finite with {rule}, "
                                 f"got {arr[i]}")
            set_(self, name, _ro(arr))
        frame = (np.zeros(n, dtype=object) if self.frame is None
                 else np.asarray(self.frame, dtype=object))
        if frame.shape != (n,):
            raise InputError(f"frame must have shape ({n},), got {frame.shape}")
        set_(self, "frame", _ro(self._frame_labels(frame.tolist())))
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

    def _identifiers(self, values: list) -> list[str]:
        """Canonical identifiers, each distinct value normalised once; an error names
        the first row whose identifier is malformed."""
        distinct = set(values) if set(map(type, values)) <= {str, type(None)} else None
        if distinct is not None:
            canon, bad = {}, set()
            for v in distinct:
                t = "" if v is None else str(v).strip()
                try:
                    canon[v] = normalize_identifier(t) if t else ""
                except InputError:
                    bad.add(v)
            if not bad:
                return list(map(canon.__getitem__, values))
        out = []
        for i, v in enumerate(values):  # the reference loop (and the first bad row)
            t = "" if v is None else str(v).strip()
            if t:
                try:
                    t = normalize_identifier(t)
                except InputError as exc:
                    raise InputError(f"{self.where(i)}: {exc}") from None
            out.append(t)
        return out

    def _frame_labels(self, values: list) -> np.ndarray:
        """Frame labels as Python ints and strs (object array); an error names the
        first row with a label that is neither, or an empty one."""
        labels = np.empty(len(values), dtype=object)
        types = set(map(type, values))
        if types <= {int, str} and not any(not t.strip() for t in
                                           {v for v in set(values) if type(v) is str}):
            labels[:] = values
            return labels
        for i, f in enumerate(values):  # the reference loop (and the first bad row)
            if isinstance(f, np.integer):
                f = int(f)
            elif isinstance(f, np.str_):
                f = str(f)
            if isinstance(f, bool) or not isinstance(f, int | str):
                raise InputError(f"{self.where(i)}: frame must be an int or a str, got {f!r}")
            if isinstance(f, str) and not f.strip():
                raise InputError(f"{self.where(i)}: frame label is empty")
            labels[i] = f
        return labels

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
    def covariance(self) -> np.ndarray | None:
        """The ``(n, 2, 2)`` covariance of each blip's (x, y), from ``sigma_x``,
        ``sigma_y`` and ``rho_xy``; None when the list has no covariance columns."""
        if self.sigma_x is None:
            return None
        sxy = self.rho_xy * self.sigma_x * self.sigma_y
        return np.stack([np.stack([self.sigma_x**2, sxy], axis=-1),
                         np.stack([sxy, self.sigma_y**2], axis=-1)], axis=-2)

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
            **{name: None if getattr(self, name) is None else getattr(self, name)[idx]
               for name in COVARIANCE_COLUMNS},
        )

    def with_stars(self, star: ArrayLike) -> StarList:
        """A copy with the ``star`` column replaced (e.g. after identification)."""
        return StarList(x=self.x, y=self.y, star=star, sigma=self.sigma, frame=self.frame,
                        note=self.note, extra=self.extra, path=self.path,
                        line_numbers=self.line_numbers, sigma_x=self.sigma_x,
                        sigma_y=self.sigma_y, rho_xy=self.rho_xy)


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
        sigma <= 0, an empty sigma or frame, or a malformed identifier; for the
        covariance columns: only some of ``sigma_x, sigma_y, rho_xy`` in the
        header, an empty or non-numeric value, a standard deviation <= 0 or
        ``|rho_xy| >= 1``.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read star list {str(p)!r}: {exc}") from None
    fast = _read_columns(p, text)
    return fast if fast is not None else _read_rows(p, text)


class _RowByRow(Exception):
    """Something in the file needs the row-by-row reader (which names it)."""


def _floats(texts: list[str]) -> np.ndarray:
    """A column of finite numbers (``float()`` of every text, as the row reader does)."""
    try:
        out = np.array(list(map(float, texts)), dtype=float)
    except ValueError:
        raise _RowByRow from None
    if not np.all(np.isfinite(out)):
        raise _RowByRow
    return out


def _read_columns(p: Path, text: str) -> StarList | None:
    """The star list read a column at a time; None when a line needs :func:`_read_rows`.

    The lines are split into fields by one ``csv.reader`` pass and every column is
    converted by one ``map`` (numbers with ``float``, identifiers and frame labels once
    per distinct value). Any irregularity -- a CSV syntax error, a record over two
    lines, a wrong field count, a bad number, identifier or label -- hands the file
    to the row-by-row reader, so that the error names the first offending line
    exactly as before. Header errors are raised here (they are the same either way).
    """
    table = csv_table(text)
    if table is None or len(table[0]) < 2:
        return None
    numbers, records = table
    header = [f.strip() for f in records[0]]
    _, names, col = read_header(str(p), iter([(numbers[0], header)]), _REQUIRED, _ALIASES)
    cov_given = [name for name in COVARIANCE_COLUMNS if name in col]
    if cov_given and len(cov_given) != len(COVARIANCE_COLUMNS):
        return None  # the row reader's header message
    data = records[1:]
    if set(map(len, data)) != {len(names)}:
        return None
    field_of = {name: list(map(str.strip, map(itemgetter(j), data))) for name, j in col.items()}
    try:
        stars = field_of["star"]
        ids = {}
        for s in set(stars):
            ids[s] = normalize_identifier(s) if s else ""
        x, y = _floats(field_of["x"]), _floats(field_of["y"])
        sigma = _floats(field_of["sigma"]) if "sigma" in col else None
        if sigma is not None and not np.all(sigma > 0):
            raise _RowByRow
        cov = {name: _floats(field_of[name]) for name in cov_given}
        if cov and not (np.all(cov["sigma_x"] > 0) and np.all(cov["sigma_y"] > 0)
                        and np.all(np.abs(cov["rho_xy"]) < 1)):
            raise _RowByRow
        if "frame" in col:
            labels = {t: _frame_label(t) for t in set(field_of["frame"])}
            if "" in labels:
                raise _RowByRow
            frame = list(map(labels.__getitem__, field_of["frame"]))
        else:
            frame = [0] * len(data)
    except (InputError, _RowByRow):
        return None
    frame_arr = np.empty(len(frame), dtype=object)
    frame_arr[:] = frame
    extra_cols = [name for name in col if name not in STARLIST_COLUMNS]
    return StarList(
        x=x, y=y, star=np.array(list(map(ids.__getitem__, stars)), dtype=object), sigma=sigma,
        frame=frame_arr,
        note=np.array(field_of["note"], dtype=str) if "note" in col else None,
        extra={name: np.array(field_of[name], dtype=str) for name in extra_cols},
        path=p, line_numbers=np.asarray(numbers[1:], dtype=np.int64), **cov)


def _read_rows(p: Path, text: str) -> StarList:
    """The star list read row by row (the reference reader; names any bad line)."""
    records = csv_records(str(p), text)
    header_line, names, col = read_header(str(p), records, _REQUIRED, _ALIASES)
    cov_given = [name for name in COVARIANCE_COLUMNS if name in col]
    if cov_given and len(cov_given) != len(COVARIANCE_COLUMNS):
        missing = [name for name in COVARIANCE_COLUMNS if name not in col]
        raise InputError(f"{p}, line {header_line}: the covariance columns "
                         f"{', '.join(COVARIANCE_COLUMNS)} come together; the header has "
                         f"{', '.join(cov_given)} but not {', '.join(missing)}")
    extra_cols = {name: j for name, j in col.items() if name not in STARLIST_COLUMNS}
    star, xs, ys, sig, frames, notes, lines = [], [], [], [], [], [], []
    cov: dict[str, list[float]] = {name: [] for name in cov_given}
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
        for name in cov_given:
            v = number(fields[col[name]], name, where)
            if name == "rho_xy" and not abs(v) < 1:
                raise InputError(f"{where}: rho_xy must satisfy |rho_xy| < 1, got "
                                 f"{fields[col[name]]!r}")
            if name != "rho_xy" and v <= 0:
                raise InputError(f"{where}: {name} must be > 0, got {fields[col[name]]!r}")
            cov[name].append(v)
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
        **{name: np.asarray(values, dtype=float) for name, values in cov.items()},
    )


def write_starlist(path: str | os.PathLike, starlist: StarList, *,
                   comments: list[str] | None = None) -> Path:
    """Write a star list as CSV (the schema of :func:`read_starlist`).

    Columns are written in the order ``star, <extra columns>, x, y, [sigma,]
    [sigma_x, sigma_y, rho_xy,] frame, note``; floats use the shortest repr that
    reads back exactly.

    Parameters
    ----------
    path : path-like
    starlist : StarList
    comments : list of str, optional
        Lines written first, each prefixed with ``"# "``.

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
    has_cov = starlist.sigma_x is not None
    if has_cov:
        header += list(COVARIANCE_COLUMNS)
    header += ["frame", "note"]
    texts = {"note": starlist.note.tolist(), **{k: v.tolist() for k, v in starlist.extra.items()}}
    broken = {k: {v for v in set(col) if "\n" in v or "\r" in v} for k, col in texts.items()}
    if any(broken.values()):  # name the first row with one, and its first such column
        i = next(j for j in range(len(starlist))
                 if any(texts[k][j] in broken[k] for k in texts))
        k = next(k for k in texts if texts[k][i] in broken[k])
        raise InputError(f"{starlist.where(i)}: {k} contains a line break, which "
                         "the one-record-per-line star-list format cannot hold")

    def floats(a: np.ndarray) -> list[str]:  # the shortest text that reads back exactly
        return list(map(float.__repr__, np.asarray(a, dtype=float).tolist()))

    columns = [starlist.star.tolist(), *(texts[k] for k in starlist.extra),
               floats(starlist.x), floats(starlist.y)]
    if starlist.sigma is not None:
        columns.append(floats(starlist.sigma))
    if has_cov:
        columns += [floats(getattr(starlist, name)) for name in COVARIANCE_COLUMNS]
    columns += [list(map(str, starlist.frame.tolist())), texts["note"]]
    rows = zip(*columns, strict=True)
    with p.open("w", newline="", encoding="utf-8") as fh:
        for line in comments or []:
            for part in str(line).splitlines() or [""]:
                fh.write(f"# {part}".rstrip() + "\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
    return p
