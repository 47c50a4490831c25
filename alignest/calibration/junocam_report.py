"""Text report, residual table and residual-vector plot of a JunoCam calibration."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .junocam import PARAM_UNITS, JunoCamCalibration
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

__all__ = ["format_parameters", "format_samples", "format_calibration", "write_residuals_csv",
           "plot_residuals", "RESIDUAL_COLUMNS"]

RESIDUAL_COLUMNS = ("star", "line", "x", "y", "x_model", "y_model", "dx", "dy", "error_px",
                    "discarded", "subframe", "reason")
"""Columns of ``residuals.csv`` (``dx, dy`` = measured - model, px)."""


def format_parameters(cal: JunoCamCalibration,
                      paper: Mapping[str, float] | None = None) -> str:
    """Parameter table: name, value, 1-sigma, unit, status (and the paper's value).

    Parameters
    ----------
    cal : JunoCamCalibration
    paper : mapping of str to float, optional
        Printed values to show beside ours (missing names print ``-``).
    """
    head = f"{'param':<6} {'value':>22} {'1-sigma':>12} {'unit':<13} {'status':<6}"
    if paper is not None:
        head += f" {'paper':>22} {'ours - paper':>14}"
    lines = [head]
    for n in cal.names:
        v = cal.values[n]
        s = cal.sigma[n]
        line = (f"{n:<6} {_fmt(v):>22} {_fmt(s, 4):>12} {PARAM_UNITS[n]:<13} "
                f"{'fixed' if cal.fixed[n] else 'free':<6}")
        if paper is not None:
            pv = paper.get(n)
            diff = "-" if pv is None else _fmt(v - pv, 4)
            line += f" {_fmt(pv):>22} {diff:>14}"
        lines.append(line)
    return "\n".join(lines)


def format_samples(cal: JunoCamCalibration) -> str:
    """The per-star residual table in the layout of the paper's Appendix A."""
    w = max([len(r.star) for r in cal.residuals] + [8])
    lines = [junocam_sample_header(w)]
    lines += [junocam_sample_line(r, w) for r in cal.residuals]
    lines.append(f"Number of included samples: {cal.n_used}")
    lines.append(f"Number of discarded samples: {cal.n_discarded}")
    lines.append(f"RMS error: {cal.rms_px:.6f}")
    return "\n".join(lines)


def format_calibration(cal: JunoCamCalibration, paper: Mapping[str, float] | None = None,
                       title: str | None = None) -> str:
    """The full text report of a calibration."""
    st = cal.settings
    out = []
    if title:
        out += [title, "=" * len(title)]
    out += quality_section(cal.quality, cal.warnings)
    src = cal.starlist.path if cal.starlist.path is not None else "(in memory)"
    out.append(f"star list: {src}  ({len(cal.starlist)} rows)")
    out.append(f"settings: {st.describe()}")
    c = st.config
    out.append(f"camera: readout start line {c.readout_start_line:g}, {c.framelet_lines}-line "
               f"framelets, {c.subframes} subframes, {c.tdi_steps} TDI steps "
               f"(shift {(1 - c.tdi_steps) / 2:g} lines), {c.width_px} px wide")
    if cal.mode == "replica":
        out.append("mode: REPLICA of the paper's setup, defects included:")
        out += [f"  * {d}" for d in cal.defects]
        out.append(f"catalog: {cal.catalog_name} at epoch 2000.0, no proper motion")
    else:
        where = ("epoch 2000.0 with PAPER DEFECT (a)" if cal.epoch is None
                 else f"epoch {cal.epoch:.4f} (proper motion applied)")
        v = st.velocity_km_s
        if v is not None and cal.epoch is not None:
            where += (f"; stellar aberration for v = ({v[0]:g}, {v[1]:g}, {v[2]:g}) km/s "
                      "(ICRS, barycentric)")
        out.append(f"mode: corrected; catalog {cal.catalog_name} at {where}")
        if cal.defects:
            out.append("  defects deliberately applied (a study of the paper's setup):")
            out += [f"  * {d}" for d in cal.defects]
    out.append(f"start: {cal.start.description}")
    out.append(f"weights: {cal.sigma_source}")
    if cal.held:
        out.append(f"calibration: {cal.held}")
    est = cal.estimate
    out.append(estimator_line(est))
    out.append("")
    out.append(format_parameters(cal, paper))
    out.append("")
    out.append(f"RMS error: {cal.rms_px:.6f} px over {cal.n_used} used stars; "
               f"{cal.n_discarded} discarded")
    kept = sorted({r.star for r in cal.residuals if not r.discarded})
    out.append(f"kept ({cal.n_used} rows, {len(kept)} stars): " + ", ".join(kept))
    disc = [r for r in cal.residuals if r.discarded]
    if disc:
        out.append(f"discarded ({len(disc)}):")
        out += [f"  {r.star} (line {r.line}): error {r.error_px:.3f} px: {r.reason}"
                for r in disc]
    out.append("")
    out.append("R0 = B4 B3 B2 B1 (J2000 -> camera frame of subframe 0):")
    out += ["  [" + "  ".join(f"{v:+.10f}" for v in row) + "]" for row in cal.R0]
    u, s, vt = np.linalg.svd(cal.R0)
    out.append(f"  singular values {s[0]:.8f} {s[1]:.8f} {s[2]:.8f} "
               f"({'orthonormal' if np.allclose(s, 1, atol=1e-9) else 'NOT orthonormal'})")
    out.append("")
    out += observability_section("Observability (free parameters, at the solution):",
                                 cal.observability_words, cal.observability)
    if cal.seam_choices:
        out.append("")
        out.append(f"Blips near a framelet seam (within {st.seam_margin_px:g} px; each tried "
                   "in both subframes, the better kept):")
        out += [f"  {s.describe()}" for s in cal.seam_choices]
    if cal.identifications:
        out.append("")
        out.append("Identification of unidentified blips:")
        out += [f"  {m.describe()}" for m in cal.identifications]
    if cal.exclusions:
        out.append("")
        out.append("Rows not used:")
        out += [f"  {e}" for e in cal.exclusions]
    out.append("")
    out.append("Samples:")
    out.append(format_samples(cal))
    return "\n".join(out)


def write_residuals_csv(cal: JunoCamCalibration, path: str | os.PathLike) -> Path:
    """Write ``residuals.csv`` (:data:`RESIDUAL_COLUMNS`)."""
    return write_csv(path, RESIDUAL_COLUMNS, map(junocam_residual_fields, cal.residuals))


def plot_residuals(cal: JunoCamCalibration, path: str | os.PathLike,
                   scale: float | None = None) -> Path:
    """Residual vectors (measured - model) over the swath, as a PNG.

    Parameters
    ----------
    cal : JunoCamCalibration
    path : path-like
    scale : float, optional
        Arrow magnification; default so that the RMS error draws as 60 px.
    """
    plt = pyplot()
    c = cal.settings.config
    if scale is None:
        scale = 60.0 / max(cal.rms_px, 1e-6)
    fig, ax = plt.subplots(figsize=(5.0, 11.0))
    for s in range(1, c.subframes):
        ax.axhline(s * c.framelet_lines, color="0.9", lw=0.5, zorder=0)
    draw_residual_vectors(ax, cal.residuals, scale, width=0.004)
    ref = 2.0 * cal.rms_px
    ax.quiver([c.width_px * 0.05], [c.swath_height_px * 1.01], [ref], [0.0], angles="xy",
              scale_units="xy", scale=1.0 / scale, color="k", width=0.004, clip_on=False)
    ax.text(c.width_px * 0.05, c.swath_height_px * 1.025, f"{ref:.2f} px", fontsize=8)
    ax.set_xlim(0, c.width_px)
    ax.set_ylim(0, c.swath_height_px * 1.05)
    ax.set_aspect("equal")
    ax.set_xlabel("swath x (px)")
    ax.set_ylabel("swath y (px)")
    mode = "replica of the paper" if cal.mode == "replica" else "corrected"
    ax.set_title(f"residuals (measured - model), {mode}\nRMS {cal.rms_px:.3f} px, "
                 f"{cal.n_used} used", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
