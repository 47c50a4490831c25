"""Text report, residual table and residual plot of a multi-swath JunoCam calibration."""

from __future__ import annotations

import os
from pathlib import Path

from ..instruments.junocam_swaths import FRAME_PARAMS, GLOBAL_PARAMS
from .junocam import PARAM_UNITS
from .junocam_multiswath import MultiSwathCalibration
from .junocam_report import RESIDUAL_COLUMNS
from .reporting import (
    draw_residual_vectors,
    estimator_line,
    junocam_residual_fields,
    junocam_sample_header,
    junocam_sample_line,
    observability_section,
    pyplot,
    quality_section,
    save_figure,
    write_csv,
)
from .reporting import format_value as _fmt

__all__ = ["format_multiswath", "write_multiswath_residuals_csv", "plot_multiswath_residuals",
           "MULTISWATH_RESIDUAL_COLUMNS"]

MULTISWATH_RESIDUAL_COLUMNS = ("swath", "starlist") + RESIDUAL_COLUMNS
"""Columns of the multi-swath ``residuals.csv``: the swath (1-based) and its star list,
then the single-swath columns."""


def _parameter_table(cal: MultiSwathCalibration) -> list[str]:
    n = len(cal.swaths)
    head = (f"{'param':<6} {'value':>22} {'1-sigma':>12} {'unit':<13} {'status':<6}"
            + "".join(f" {f'sigma s{k + 1} alone':>15}" for k in range(n)))
    lines = [head]
    for nm in GLOBAL_PARAMS:
        row = (f"{nm:<6} {_fmt(cal.values[nm]):>22} {_fmt(cal.sigma[nm], 4):>12} "
               f"{PARAM_UNITS[nm]:<13} {'fixed' if cal.fixed[nm] else 'free':<6}")
        row += "".join(f" {_fmt(s.alone.sigma.get(nm), 4):>15}" for s in cal.swaths)
        lines.append(row)
    return lines


def _swath_table(cal: MultiSwathCalibration) -> list[str]:
    lines = []
    for s in cal.swaths:
        c = s.config
        lines.append(f"swath {s.index + 1}: {s.label} (settings {s.settings.describe()}); "
                     f"readout start line {c.readout_start_line:g}, {c.subframes} subframes, "
                     f"{c.tdi_steps} TDI steps; {s.n_used} used, {s.n_discarded} discarded, "
                     f"RMS {s.rms_px:.4f} px (alone: {s.alone.rms_px:.4f} px over "
                     f"{s.alone.n_used})")
        ep = s.alone.epoch
        if ep is not None:
            v = s.settings.velocity_km_s
            lines.append(f"  catalog at epoch {ep:.4f} (proper motion applied)" + (
                f"; stellar aberration for v = ({v[0]:g}, {v[1]:g}, {v[2]:g}) km/s (ICRS, "
                "barycentric)" if v is not None else ""))
        if s.alone_note:
            lines.append(f"  note: {s.alone_note}")
        for nm in FRAME_PARAMS:
            lines.append(f"  {nm:<4} {_fmt(s.values[nm]):>22} {_fmt(s.sigma[nm], 4):>12} "
                         f"{PARAM_UNITS[nm]:<13} {'fixed' if s.fixed[nm] else 'free'}")
        lines.append("  R0 = B4 B3 B2 B1:")
        lines += ["    [" + "  ".join(f"{v:+.10f}" for v in row) + "]" for row in s.R0]
    return lines


def format_multiswath(cal: MultiSwathCalibration, title: str | None = None) -> str:
    """The full text report of a multi-swath calibration."""
    out = []
    if title:
        out += [title, "=" * len(title)]
    out += quality_section(cal.quality, cal.warnings)
    out.append(f"{len(cal.swaths)} swaths calibrated jointly: per swath the attitude p1, p2, "
               "p3 (on top of its own B1) and the spin p4; shared intrinsics p5, p6, p7, K1, K2")
    est = cal.estimate
    out.append(estimator_line(est, cal.estimator))
    out.append(f"weights: {cal.sigma_source}")
    if cal.held:
        out.append(f"calibration: {cal.held}")
    out.append("")
    out.append("Intrinsics (joint; the sigma of each swath calibrated alone beside):")
    out += _parameter_table(cal)
    out.append("")
    out.append(f"RMS error: {cal.rms_px:.6f} px over {cal.n_used} used rows of all swaths; "
               f"{cal.n_discarded} discarded")
    out.append("")
    out.append("Swaths:")
    out += _swath_table(cal)
    disc = [(k, r) for k, r in zip(cal.residual_swath, cal.residuals, strict=True)
            if r.discarded]
    if disc:
        out.append("")
        out.append(f"discarded ({len(disc)}):")
        out += [f"  swath {k + 1}: {r.star} (line {r.line}): error {r.error_px:.3f} px: "
                f"{r.reason}" for k, r in disc]
    out.append("")
    out += observability_section("Observability (joint free parameters, at the solution):",
                                 cal.observability_words, cal.observability)
    if cal.exclusions:
        out.append("")
        out.append("Rows not used, seam moves and identifications (each swath's own fit):")
        out += [f"  {e}" for e in cal.exclusions]
    out.append("")
    out.append("Samples:")
    w = max([len(r.star) for r in cal.residuals] + [8])
    out.append(f"{'sw':>2}  {junocam_sample_header(w)}")
    out += [f"{k + 1:>2}  {junocam_sample_line(r, w)}"
            for k, r in zip(cal.residual_swath, cal.residuals, strict=True)]
    return "\n".join(out)


def write_multiswath_residuals_csv(cal: MultiSwathCalibration, path: str | os.PathLike) -> Path:
    """Write ``residuals.csv`` (:data:`MULTISWATH_RESIDUAL_COLUMNS`)."""
    return write_csv(path, MULTISWATH_RESIDUAL_COLUMNS, (
        [int(k) + 1, cal.swaths[k].label, *junocam_residual_fields(r)]
        for k, r in zip(cal.residual_swath, cal.residuals, strict=True)))


def plot_multiswath_residuals(cal: MultiSwathCalibration, path: str | os.PathLike,
                              scale: float | None = None) -> Path:
    """Residual vectors (measured - model) of every swath, one panel each, as a PNG.

    The arrows share one magnification (default: the joint RMS draws as 60 px);
    discarded rows in red at a tenth of it.
    """
    plt = pyplot()
    n = len(cal.swaths)
    if scale is None:
        scale = 60.0 / max(cal.rms_px, 1e-6)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 0.6, 10.0), squeeze=False)
    for s, ax in zip(cal.swaths, axes[0], strict=True):
        c = s.config
        a, b = s.residual_range
        for k in range(1, c.subframes):
            ax.axhline(k * c.framelet_lines, color="0.9", lw=0.5, zorder=0)
        draw_residual_vectors(ax, cal.residuals[a:b], scale, width=0.006, labels=False)
        ax.set_xlim(0, c.width_px)
        ax.set_ylim(0, c.swath_height_px)
        ax.set_aspect("equal")
        ax.set_xlabel("swath x (px)")
        ax.set_title(f"swath {s.index + 1}: {Path(s.label).name}\nreadout line "
                     f"{c.readout_start_line:g}, RMS {s.rms_px:.3f} px", fontsize=8)
    axes[0][0].set_ylabel("swath y (px)")
    fig.suptitle(f"residuals (measured - model), joint fit of {n} swaths; RMS "
                 f"{cal.rms_px:.3f} px; arrows x{scale:.3g} (discarded x{scale / 10:.3g})",
                 fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=100)
