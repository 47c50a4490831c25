"""The text report of a calibration from images (``report.txt``, and stdout)."""

from __future__ import annotations

import numpy as np

from .focal_plane_report import format_report

__all__ = ["format_image_report", "format_stage_report", "format_images_section"]


def format_stage_report(cal) -> str:
    """The report of the first calibration (``first/report.txt``)."""
    return format_report(cal, title="First calibration (the lost-in-space identifications)")


def _round_text(r) -> str:
    if r.added == r.dropped == r.changed == 0:
        return f"round {r.round}: {r.n_matched} matched, no change"
    return (f"round {r.round}: {r.n_matched} matched ({r.added} added, {r.dropped} dropped, "
            f"{r.changed} changed)")


def format_images_section(result) -> list[str]:
    """The lines about the images, the identification and the re-identification."""
    ident, reid = result.identification, result.reidentified
    w, h = result.image_size
    n_sol = len(ident.solved)
    used = {f.label: f for f in result.calibration.frames}
    lis_focal = ident.focal_px()
    out = [
        f"images: {len(result.paths)} ({w} x {h} px), {n_sol} identified; stars extracted "
        f"{len(result.starlist)}, identified by the lost-in-space solve "
        f"{int(ident.starlist.identified.sum())}, after re-identification "
        f"{int(reid.starlist.identified.sum())} ({len(reid.rounds)} round(s), "
        + ("settled)" if reid.converged else "NOT settled)"),
        f"field: --fov-deg {result.fov_deg:g} +- {result.fov_max_error_deg:g} deg (horizontal, "
        f"across the image width); a priori focal length {result.focal_px:.2f} px "
        f"(f = (W/2) / tan(F/2)), centre ({result.centre[0]:g}, {result.centre[1]:g})"
        + (f"; lost-in-space focal length {lis_focal:.2f} px (the calibration's pixel "
           "geometry)" if lis_focal else ""),
        f"epoch: {result.epoch:.4f} ({result.epoch_source})",
        "",
        f"{'frame':>5} {'stars':>6} {'matched':>7} {'P(false)':>9} {'used':>6} {'rms px':>7}  file",
    ]
    for k, (path, ex, sol) in enumerate(zip(result.paths, result.extractions, ident.frames,
                                            strict=True)):
        f = used.get(k)
        p = "-" if sol.probability is None else f"{sol.probability:.2g}"
        rms = "-" if f is None or not np.isfinite(f.rms) else f"{f.rms:.4f}"
        if sol.solved:
            out.append(f"{k:>5} {len(ex):>6} {sol.matches:>7} {p:>9} "
                       f"{'-' if f is None else f.n_used:>6} {rms:>7}  {path.name}")
        else:
            out.append(f"{k:>5} {len(ex):>6} {'-':>7} {'-':>9} {'-':>6} {'-':>7}  {path.name}: "
                       f"not identified: {sol.reason}")
    for path, why in result.left_out:
        reason = why[len(f"{path}: "):] if why.startswith(f"{path}: ") else why
        out.append(f"{'-':>5} {'-':>6} {'-':>7} {'-':>9} {'-':>6} {'-':>7}  {path.name}: not "
                   f"extracted, left out: {reason}")
    out.append("")
    out.append("re-identification through the fitted camera: "
               + "; ".join(_round_text(r) for r in reid.rounds)
               + (f" (match radius {reid.rounds[0].radius:g} px)" if reid.rounds else ""))
    first = reid.first
    out.append(f"first calibration: RMS {first.rms:.4f} px over {first.n_used} stars; final: "
               f"RMS {result.calibration.rms:.4f} px over {result.calibration.n_used} stars")
    s = result.seconds
    out.append("stages: " + ", ".join(f"{k} {s[k]:.2f} s" for k in
                                      ("database", "extract", "identify", "calibrate", "reidentify",
                                       "total")
                                      if k in s))
    for n_ in result.notes:
        out.append(f"note: {n_}")
    return out


def format_image_report(result) -> str:
    """The whole report: the images section, then the final calibration's report, whose
    WARNINGS are every warning of the run (the images' and the calibration's: those
    printed on stderr and counted by ``--strict``)."""
    n = len(result.paths)
    title = f"Camera calibration from {n} image{'s' if n != 1 else ''}"
    head = [title, "=" * len(title), *format_images_section(result), ""]
    return "\n".join(head) + "\n" + format_report(result.calibration,
                                                   title="Final calibration",
                                                   warnings=result.all_warnings)
