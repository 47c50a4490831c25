"""CSV helpers shared by the CSV readers of alignest.stars (private module): catalogs,
star lists, attitude files and frames tables.

Records are one per physical line (no quoted newlines), so every record keeps
its 1-based line number for error messages. Blank lines and lines whose first
non-blank character is ``#`` are skipped.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from ..errors import InputError


def frame_label(text: str) -> int | str:
    """A frame label as written in a CSV field: an int when the text is one
    (``int(text)``), else the text (star lists, attitude files and frames tables
    alike, so their labels compare equal)."""
    try:
        return int(text)
    except ValueError:
        return text


def csv_records(path: str, text: str) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line_number, stripped_fields)`` for each data or header line."""
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        try:
            fields = next(csv.reader([line], skipinitialspace=True, strict=True))
        except csv.Error as exc:
            raise InputError(f"{path}, line {lineno}: CSV syntax error: {exc}") from None
        yield lineno, [f.strip() for f in fields]


def csv_table(text: str) -> tuple[list[int], list[list[str]]] | None:
    """``(line_numbers, fields)`` of every data or header line, by one ``csv.reader``
    pass (fields not stripped); None when the file needs :func:`csv_records` (a CSV
    syntax error, or a quoted field running over the end of its line)."""
    lines = text.splitlines()
    numbers = [i for i, line in enumerate(lines, start=1)
               if (s := line.strip()) and not s.startswith("#")]
    kept = [lines[i - 1] for i in numbers]
    reader = csv.reader(kept, skipinitialspace=True, strict=True)
    try:
        records = list(reader)
    except csv.Error:
        return None
    if len(records) != len(kept) or reader.line_num != len(kept):
        return None
    return numbers, records


def read_header(
    path: str,
    records: Iterator[tuple[int, list[str]]],
    required: Sequence[str],
    aliases: Mapping[str, str] | None = None,
) -> tuple[int, list[str], dict[str, int]]:
    """Read the header line: ``(line_number, names as written, {canonical name: column})``.

    Names are matched case-insensitively; ``aliases`` maps alternative names to
    canonical ones. Raises :class:`InputError` (file, line) for an empty file, an
    unnamed or repeated column, or missing required columns.
    """
    try:
        lineno, names = next(records)
    except StopIteration:
        raise InputError(f"{path}: empty file, expected a header line") from None
    columns: dict[str, int] = {}
    for j, raw in enumerate(names):
        name = raw.lower()
        name = (aliases or {}).get(name, name)
        if not name:
            raise InputError(f"{path}, line {lineno}: header column {j + 1} has no name")
        if name in columns:
            raise InputError(
                f"{path}, line {lineno}: header column {raw!r} is repeated (or given under "
                "two aliases)"
            )
        columns[name] = j
    missing = [c for c in required if c not in columns]
    if missing:
        raise InputError(
            f"{path}, line {lineno}: missing required column(s) {', '.join(missing)}; the "
            f"header has {', '.join(names)}"
        )
    return lineno, names, columns


def number(text: str, what: str, where: str, *, blank: float | None = None) -> float:
    """Parse a finite float; ``blank`` is returned for an empty field if given."""
    if not text:
        if blank is not None:
            return blank
        raise InputError(f"{where}: {what} is empty")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: {what} is not a number: {text!r}") from None
    if not np.isfinite(value):
        raise InputError(f"{where}: {what} must be finite, got {text!r}")
    return value
