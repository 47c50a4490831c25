"""Text report, residual table and residual-vector plot of a focal-plane calibration."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..stars.catalog import ARCSEC_PER_RAD
from .focal_plane import FocalPlaneCalibration
from .focal_plane.quality import ATTITUDE_CHECK_SIGMAS
from .reporting import (
    ResidualColumns,
    draw_residual_vectors,
    estimator_line,
    float_texts,
    observability_section,
    pyplot,
    quality_section,
    save_figure,
    write_csv_columns,
)
from .reporting import format_value as _fmt

__all__ = ["format_report", "format_parameters", "format_intrinsics", "format_frames",
           "format_identifications",
           "write_residuals_csv", "plot_residuals", "RESIDUAL_COLUMNS"]

RESIDUAL_COLUMNS = ("frame", "star", "line", "x", "y", "x_model", "y_model", "dx", "dy",
                    "error", "discarded", "reason")
"""Columns of ``residuals.csv`` (``dx, dy`` = measured - model, star-list units)."""


def format_parameters(cal: FocalPlaneCalibration) -> str:
    """Parameter table: name, value, 1-sigma, value / sigma, unit, status."""
    lines = [f"{'param':<7} {'value':>20} {'1-sigma':>11} {'|v|/sigma':>9} {'unit':<17} "
             "status"]
    for n in cal.names:
        v, s, st = cal.values[n], cal.sigma[n], cal.status[n]
        ratio = "-" if not s else f"{abs(v) / s:.1f}"
        if st == "tied":
            tie = cal.layout.param(n).tie
            st = "tied = " + " + ".join(f"{c:.6g}*{o}" for o, c in tie.terms.items())
        lines.append(f"{n:<7} {_fmt(v):>20} {_fmt(s, 4):>11} {ratio:>9} {cal.unit_of(n):<17} "
                     f"{st}")
    return "\n".join(lines)


def format_intrinsics(cal: FocalPlaneCalibration) -> list[str]:
    """The intrinsics in camera terms (lines; :mod:`.focal_plane.intrinsics`)."""
    it = cal.intrinsics
    if it.pixels is not None:
        pp, pps = it.principal_point, it.principal_point_sigma
        held = " (held by the constraint set)" if it.principal_point_fixed else ""
        lines = [f"intrinsics: focal length {it.focal_px:.6g} +- {it.focal_px_sigma:.3g} px; "
                 f"principal point ({pp[0]:.6g}, {pp[1]:.6g}) +- ({pps[0]:.3g}, {pps[1]:.3g}) "
                 f"px{held}"]
        if cal.distortion == "polynomial":
            fx = [it.pixels.focal_px * v for v in it.focal_scale_xy]
            lines.append(f"  f_x = F (1 + a10) = {fx[0]:.6g} px, f_y = F (1 + b01) = "
                         f"{fx[1]:.6g} px")
        return lines
    pp, pps = it.principal_point_fp, it.principal_point_fp_sigma
    return [f"intrinsics (no pixel geometry): focal length {it.focal_scale:.8g} +- "
            f"{it.focal_scale_sigma:.3g} x the star list's (x = X/f); principal point "
            f"({pp[0]:.4g}, {pp[1]:.4g}) +- ({pps[0]:.3g}, {pps[1]:.3g}) focal-plane units"]


def format_frames(cal: FocalPlaneCalibration, limit: int = 50) -> str:
    """One line per frame: stars used, calibrated quaternion, correction, sigma, RMS."""
    lines = [f"{'frame':<10} {'used':>9}  {'quaternion (q1, q2, q3, q4)':<46} "
             f"{'theta (arcsec)':<30} {'sigma (arcsec)':<24} rms ({cal.units})"]
    for fr in cal.frames[:limit]:
        q = ", ".join(f"{v:+.8f}" for v in fr.quaternion)
        th = ", ".join(f"{v * ARCSEC_PER_RAD:+.2f}" for v in fr.theta)
        sg = ", ".join(f"{v * ARCSEC_PER_RAD:.2f}" for v in fr.theta_sigma)
        lines.append(f"{str(fr.label):<10} {f'{fr.n_used}/{fr.n_stars}':>9}  ({q}) "
                     f"({th}) ({sg}) {_fmt(fr.rms, 4)}")
    if len(cal.frames) > limit:
        lines.append(f"... {len(cal.frames) - limit} more frame(s) in calibration.json")
    return "\n".join(lines)


def format_report(cal: FocalPlaneCalibration, title: str = "Focal-plane calibration",
                  warnings=None) -> str:
    """The full text report of a calibration; ``warnings`` (default the calibration's)
    are the run's when it has more (a calibration from images)."""
    out = [title, "=" * len(title)]
    out += quality_section(cal.quality, cal.warnings if warnings is None else warnings)
    sl = cal.starlist
    out.append(f"star list: {sl.path if sl.path is not None else '(in memory)'}  "
               f"({len(sl)} rows, {len(cal.frames)} frames in the fit)")
    out.append(f"catalog: {cal.catalog_name} at epoch {cal.epoch:.4f} (proper motion applied)")
    if cal.pixels is not None:
        out.append(f"units: px; x_fp = (x - {cal.pixels.centre[0]:g}) / {cal.pixels.focal_px:g}, "
                   f"y_fp = (y - {cal.pixels.centre[1]:g}) / {cal.pixels.focal_px:g}")
    else:
        out.append("units: focal-plane units (x = X / f, y = Y / f)")
    out.append(f"model: {cal.sensor.describe()}")
    if cal.attitude_mode == "known":
        src = cal.attitude_file.path if cal.attitude_file is not None else "-"
        out.append(f"attitude: known, from {src}; theta is the alignment correction, global "
                   "(A_sensor = R(theta) A_file)")
    else:
        src = (f"a priori from {cal.attitude_file.path}" if cal.attitude_file is not None
               else "a priori from QUEST on each frame's stars")
        out.append(f"attitude: estimated, frame-specific ({src}); distortion global")
    if cal.fov_deg is not None:
        out.append(f"field for the constraint set: {cal.fov_deg:g} deg square, "
                   f"{cal.distribution} stars")
    out.append(f"weights: {cal.sigma_source}")
    if cal.held:
        out.append(f"calibration: {cal.held}")
    est = cal.estimate
    out.append(estimator_line(est))
    out.append("")
    out.append(format_parameters(cal))
    if cal.intrinsics is not None:
        out += format_intrinsics(cal)
    out.append("")
    out.append(f"RMS error: {cal.rms:.6g} {cal.units} ({cal.rms_arcsec:.4g} arcsec) over "
               f"{cal.n_used} used rows; {cal.n_discarded} discarded; chi2 / dof = "
               f"{est.chi2 / cal.scale**2:.6g} / {est.dof}")
    disc = [r for r in cal.residuals if r.discarded]
    if disc:
        out.append(f"discarded ({len(disc)}):")
        out += [f"  {r.star} (line {r.line}, frame {r.frame!r}): error {r.error:.4g} "
                f"{cal.units}: {r.reason}" for r in disc]
    out.append("")
    out.append("Frames (calibrated attitude, inertial -> sensor; theta = correction of the a "
               "priori attitude):")
    out.append(format_frames(cal))
    checks = [f.check_deg for f in cal.frames if f.check_deg is not None]
    if checks:
        out.append(f"attitude file vs QUEST of each frame's stars: median {np.median(checks):.3g} "
                   f"deg, largest {max(checks):.3g} deg")
    own = [(f.disagreement_sigma, f.disagreement_deg) for f in cal.frames
           if f.disagreement_sigma is not None]
    if own:
        sig = np.array([o[0] for o in own])
        out.append(f"R(theta) A_file vs each frame's own attitude through the calibrated model: "
                   f"median {np.median(sig):.3g} sigma ({np.median([o[1] for o in own]):.3g} "
                   f"deg), largest {sig.max():.3g} sigma (a warning beyond "
                   f"{ATTITUDE_CHECK_SIGMAS:g} sigma)")
    if cal.match_radius is not None:
        out.append("")
        out += format_identifications(cal)
    out.append("")
    out += observability_section("Observability (global parameters at the solution, frames "
                                 "marginalised):", cal.observability_words, cal.observability)
    if cal.exclusions:
        out.append("")
        out.append("Rows and frames not used:")
        out += [f"  {e}" for e in cal.exclusions]
    if cal.notes:
        out.append("")
        out += [f"Note: {n}" for n in cal.notes]
    return "\n".join(out)


def format_identifications(cal: FocalPlaneCalibration, limit: int = 200) -> list[str]:
    """The report section "Identification of unidentified blips" (lines)."""
    ids = cal.identifications
    out = ["Identification of unidentified blips:"]
    if not ids:
        out.append("  (no unidentified blips)")
        return out
    matched = [m for m in ids if m.status == "matched"]
    left = [m for m in ids if m.status != "matched"]
    counts: dict[str, int] = {}
    for m in left:
        counts[m.status] = counts.get(m.status, 0) + 1
    how = ", ".join(f"{n} {s}" for s, n in counts.items())
    out.append(f"  match radius {cal.match_radius:g} {cal.units} around the a priori "
               f"prediction, ambiguity ratio {cal.match_ratio:g}, catalog stars "
               + (f"to mag {cal.mag_limit:.2f} ({cal.mag_limit_source})"
                  if cal.mag_limit is not None else f"of any magnitude ({cal.mag_limit_source})"))
    out.append(f"  {len(matched)} of {len(ids)} identified and used in the fit"
               + (f"; {len(left)} left unidentified ({how})" if left else ""))
    if matched:
        out.append(f"  {'line':>6} {'frame':<10} {'catalog id':<14} {'distance':>11} "
                   f"{'runner-up':>11} {'mag':>5}")
        for m in matched[:limit]:
            where = str(m.line) if m.line is not None else f"row {m.row}"
            out.append(f"  {where:>6} {str(m.frame):<10} {m.star:<14} {m.distance:>11.4g} "
                       f"{m.runner_up:>11.4g} {m.mag:>5.2f}")
        if len(matched) > limit:
            out.append(f"  ... {len(matched) - limit} more in calibration.json")
    if left:
        out.append("  left unidentified:")
        out += [f"    {m.describe(cal.units)}" for m in left[:limit]]
        if len(left) > limit:
            out.append(f"    ... {len(left) - limit} more in calibration.json")
    return out


def write_residuals_csv(cal: FocalPlaneCalibration, path: str | os.PathLike,
                        columns: ResidualColumns | None = None) -> Path:
    """Write ``residuals.csv`` (:data:`RESIDUAL_COLUMNS`), a column at a time
    (``columns``: the residual rows' columns when already gathered)."""
    c = columns if columns is not None else ResidualColumns(cal.residuals)
    x, y, d, _ = c.vectors()
    lines = c["line"]
    line_text = {v: "" if v is None else str(v) for v in set(lines)}  # int or None
    return write_csv_columns(path, RESIDUAL_COLUMNS, [
        list(map(str, c["frame"])), c["star"], list(map(line_text.__getitem__, lines)),
        c.texts("x"), c.texts("y"), c.texts("x_model"), c.texts("y_model"),
        float_texts(d[:, 0]), float_texts(d[:, 1]), c.texts("error"),
        list(map(_BIT.__getitem__, c["discarded"])), c["reason"]])


_BIT = {True: "1", False: "0"}


def plot_residuals(cal: FocalPlaneCalibration, path: str | os.PathLike,
                   scale: float | None = None, columns: ResidualColumns | None = None
                   ) -> Path:
    """Residual vectors (measured - model) of every frame over the focal plane, as a PNG.

    Parameters
    ----------
    cal : FocalPlaneCalibration
    path : path-like
    scale : float, optional
        Arrow magnification; default so that the RMS error draws as 4 % of the
        field's width.
    columns : ResidualColumns, optional
        The residual rows' columns when already gathered.
    """
    plt = pyplot()
    columns = columns if columns is not None else ResidualColumns(cal.residuals)
    x, y, _, _ = columns.vectors()
    width = max(float(np.ptp(x)) if x.size else 1.0, float(np.ptp(y)) if y.size else 1.0,
                1e-12)
    if scale is None:
        scale = 0.04 * width / max(cal.rms, 1e-300)
    fig, ax = plt.subplots(figsize=(7.0, 7.0))
    draw_residual_vectors(ax, cal.residuals, scale, width=0.002, columns=columns)
    if x.size:
        ref = 2.0 * cal.rms
        x0, y0 = float(np.min(x)), float(np.max(y)) + 0.03 * width
        ax.quiver([x0], [y0], [ref], [0.0], angles="xy", scale_units="xy", scale=1.0 / scale,
                  color="k", width=0.003, clip_on=False)
        ax.text(x0, y0 + 0.015 * width, f"{ref:.3g} {cal.units}", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x ({cal.units})")
    ax.set_ylabel(f"y ({cal.units})")
    ax.set_title(f"residuals (measured - model), {len(cal.frames)} frames, attitude "
                 f"{cal.attitude_mode}\nRMS {cal.rms:.3g} {cal.units} "
                 f"({cal.rms_arcsec:.3g} arcsec), {cal.n_used} used", fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
