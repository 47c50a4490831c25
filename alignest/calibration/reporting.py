"""Pieces shared by the calibration reports: number formatting, the estimator and
observability sections, the JunoCam sample rows and residual-vector drawing.

The three report modules (:mod:`.focal_plane_report`, :mod:`.junocam_report`,
:mod:`.junocam_multiswath_report`) lay out their own documents; what they print
alike is written once here so that the reports stay consistent.
"""

from __future__ import annotations

import csv
import io
import os
import re
from collections.abc import Iterable, Sequence
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..estimation.observability import ObservabilityReport
from ..estimation.result import EstimationResult

__all__ = ["format_value", "estimator_line", "quality_section", "observability_section",
           "junocam_residual_fields",
           "junocam_sample_header", "junocam_sample_line", "residual_vectors",
           "draw_residual_vectors", "write_csv", "pyplot", "save_figure", "output_directory",
           "column", "float_texts", "csv_texts", "write_csv_columns", "MAX_DRAWN_VECTORS",
           "ResidualColumns"]


def format_value(value: float | None, digits: int = 12) -> str:
    """``value`` to ``digits`` significant digits; ``-`` for None, ``0`` for zero."""
    if value is None:
        return "-"
    if value == 0.0:
        return "0"
    return f"{value:.{digits}g}"


def estimator_line(est: EstimationResult, name: str | None = None) -> str:
    """``estimator: METHOD: TERMINATION`` (how it stopped, iteration counts of an
    outlier-rejection loop apart: :func:`~alignest.estimation.fit_quality.termination`);
    ``name`` before the method."""
    what = est.method if name is None else f"{name} ({est.method})"
    return f"estimator: {what}: {est.termination or est.status}"


def quality_section(quality: Any, warnings: Sequence[str]) -> list[str]:
    """The first lines of a calibration report: the fit's judgement and every warning
    (the same sentences ``alignest calibrate`` prints as ``alignest: warning: ...``).

    Parameters
    ----------
    quality : FitQuality or None
    warnings : sequence of str
    """
    out = [] if quality is None else [quality.summary()]
    if quality is not None and quality.notes:
        out += [f"note: {n}" for n in quality.notes]
    if warnings:
        out.append(f"WARNINGS ({len(warnings)}; alignest calibrate --strict exits with "
                   "status 3):")
        out += [f"  ! {w}" for w in warnings]
    else:
        out.append("warnings: none")
    return out


def observability_section(heading: str, words: Sequence[str],
                          report: ObservabilityReport) -> list[str]:
    """The observability block: a heading, one bullet per sentence, the full report."""
    return [heading, *[f"  * {w}" for w in words], "", report.format()]


def junocam_residual_fields(r: Any) -> list:
    """The ``residuals.csv`` fields of one JunoCam row, from ``star`` to ``reason``
    (:data:`.junocam_report.RESIDUAL_COLUMNS`): measured as read, model to 1e-6 px."""
    return [r.star, "" if r.line is None else r.line, repr(r.x), repr(r.y),
            f"{r.x_model:.6f}", f"{r.y_model:.6f}", f"{r.x - r.x_model:.6f}",
            f"{r.y - r.y_model:.6f}", f"{r.error_px:.6f}", int(r.discarded), r.subframe,
            r.reason]


def junocam_sample_header(width: int) -> str:
    """Header of the Appendix A sample table (star column ``width`` wide)."""
    return (f"{'Star':<{width}}  {'Assigned Blip Pos':<22}  {'Simulated Blip Pos':<22}  "
            f"{'Error':>7}  {'s':>2}  Note")


def junocam_sample_line(r: Any, width: int) -> str:
    """One row of the Appendix A sample table: measured, predicted, error, subframe."""
    return (f"{r.star:<{width}}  {f'({r.x:.3f}, {r.y:.3f})':<22}  "
            f"{f'({r.x_model:.3f}, {r.y_model:.3f})':<22}  {r.error_px:7.3f}  "
            f"{r.subframe:>2}  {'discarded' if r.discarded else ''}")


#: at most this many used rows' residual vectors are drawn (evenly spaced in row order);
#: more arrows only overprint each other and cost seconds per 100,000
MAX_DRAWN_VECTORS = 5_000


def column(rows: Sequence[Any], name: str) -> list:
    """Attribute ``name`` of every row, as a list (one C-level pass)."""
    return list(map(attrgetter(name), rows))


def float_texts(values) -> list[str]:
    """``repr`` of every value as a Python float (the shortest text that reads back
    exactly), for a whole column at once."""
    if isinstance(values, list) and set(map(type, values)) <= {float}:
        return list(map(float.__repr__, values))  # the values themselves (no copies)
    return list(map(float.__repr__, np.asarray(values, dtype=float).tolist()))


class ResidualColumns:
    """The columns of residual rows (``x, y, x_model, y_model, error, discarded``, and
    any other attribute asked for), each gathered once, and their float texts made
    once, for the several outputs written from the same rows."""

    def __init__(self, rows: Sequence[Any]):
        self.rows = rows
        self._columns: dict[str, list] = {}
        self._texts: dict[str, list[str]] = {}
        self._vectors = None

    def __getitem__(self, name: str) -> list:
        if name not in self._columns:
            self._columns[name] = column(self.rows, name)
        return self._columns[name]

    def texts(self, name: str) -> list[str]:
        """``repr`` of column ``name`` (floats)."""
        if name not in self._texts:
            self._texts[name] = float_texts(self[name])
        return self._texts[name]

    def known(self) -> list[tuple[list, list[str]]]:
        """The (values, texts) pairs made so far, for
        :func:`~alignest.calibration.json_text.dumps_indented`."""
        return [(self._columns[k], t) for k, t in self._texts.items() if k in self._columns]

    def vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:func:`residual_vectors` of the rows."""
        if self._vectors is None:
            x = np.array(self["x"], dtype=float)
            y = np.array(self["y"], dtype=float)
            d = np.stack([x - np.array(self["x_model"], dtype=float),
                          y - np.array(self["y_model"], dtype=float)], axis=-1).reshape(-1, 2)
            self._vectors = x, y, d, np.array(self["discarded"], dtype=bool)
        return self._vectors


def residual_vectors(rows: Sequence[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """Measured ``x``, ``y``, residual vectors ``d`` (measured - model, shape (n, 2)) and
    the discarded mask of residual rows."""
    return ResidualColumns(rows).vectors()


def draw_residual_vectors(ax: Any, rows: Sequence[Any], scale: float, width: float,
                          labels: bool = True, columns: ResidualColumns | None = None
                          ) -> None:
    """Draw residual arrows on a matplotlib axis: used rows in blue at ``scale``,
    discarded rows in red at a tenth of it, every measured point as a dot.

    Above :data:`MAX_DRAWN_VECTORS` used rows, every ``k``-th used row is drawn (evenly
    spaced in row order, ``k`` the smallest step that keeps the count under the limit;
    the legend says how many) -- every discarded row always.

    Parameters
    ----------
    ax : matplotlib Axes
    rows : sequence of residual rows (``x, y, x_model, y_model, discarded``)
    scale : float
        Arrow magnification (data units of arrow per unit of residual).
    width : float
        Arrow shaft width, a fraction of the plot width (matplotlib ``quiver``).
    labels : bool
        Attach legend labels with the counts.
    columns : ResidualColumns, optional
        The rows' columns, when already gathered.
    """
    x, y, d, disc = (columns if columns is not None else ResidualColumns(rows)).vectors()
    used = np.flatnonzero(~disc)
    step = -(-used.size // MAX_DRAWN_VECTORS) if used.size else 1
    shown = used[::step]
    if used.size:
        what = f"used ({used.size})" if step == 1 else \
            f"used ({used.size}; {shown.size} drawn, 1 in {step})"
        ax.quiver(x[shown], y[shown], d[shown, 0], d[shown, 1], angles="xy",
                  scale_units="xy", scale=1.0 / scale, color="tab:blue", width=width,
                  label=what if labels else None)
    if np.any(disc):
        # discarded errors can be tens of times the RMS: a tenth of the scale
        ax.quiver(x[disc], y[disc], d[disc, 0], d[disc, 1], angles="xy", scale_units="xy",
                  scale=10.0 / scale, color="tab:red", width=width,
                  label=f"discarded ({int(disc.sum())}, arrows 1/10)" if labels else None)
    dots = np.sort(np.concatenate([shown, np.flatnonzero(disc)]))
    ax.plot(x[dots], y[dots], ".", color="k", ms=2)


def write_csv(path: str | os.PathLike, columns: Sequence[str], rows: Iterable[Sequence]) -> Path:
    """Write a CSV file (UTF-8, ``\\n`` line ends): the header ``columns``, then ``rows``."""
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(columns)
        w.writerows(rows)
    return p


_NEEDS_QUOTES = re.compile(r'[,"\r\n]')


def csv_texts(values: Iterable[str]) -> list[str]:
    """A text column as :func:`csv.writer` writes its fields (minimal quoting: a field
    with a comma, a quote or a line break is quoted, quotes doubled); each distinct
    value is quoted once."""
    values = list(values)
    if not _NEEDS_QUOTES.search("".join(values)):
        return values
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    quoted = {}
    for v in set(values):
        if v == "" or not _NEEDS_QUOTES.search(v):
            quoted[v] = v
            continue
        buf.seek(0)
        buf.truncate()
        writer.writerow([v, ""])  # two fields: a lone empty field would be written ""
        quoted[v] = buf.getvalue()[:-2]
    return list(map(quoted.__getitem__, values))


def write_csv_columns(path: str | os.PathLike, names: Sequence[str],
                      columns: Sequence[Iterable[str]]) -> Path:
    """Write a CSV file from text columns, the bytes :func:`write_csv` writes for the
    same rows (UTF-8, ``\n`` line ends), a column at a time: every column is quoted as
    :func:`csv_texts` says and the rows joined, with no per-field work in Python."""
    if len(names) == 1:  # csv writes a lone empty field as "": leave that to csv
        return write_csv(path, names, ([v] for v in columns[0]))
    cols = [csv_texts(c) for c in columns]
    head = ",".join(csv_texts(names))
    p = Path(path)
    with p.open("w", newline="", encoding="utf-8") as fh:
        fh.write(head + "\n")
        if cols and cols[0]:
            fh.write("\n".join(map(",".join, zip(*cols, strict=True))) + "\n")
    return p


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (files only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | os.PathLike, dpi: int) -> Path:
    """Save ``fig`` to ``path`` and close it."""
    p = Path(path)
    fig.savefig(p, dpi=dpi)
    pyplot().close(fig)
    return p


def output_directory(out_dir: str | os.PathLike) -> Path:
    """``out_dir``, created if needed; an error names it when it cannot be."""
    d = Path(out_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {str(d)!r}: {exc.strerror}") from None
    return d
