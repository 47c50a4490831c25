"""``alignest calibrate --model focal-plane``: options, request -> calibration -> output files."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..errors import InputError, UnobservableError
from .json_text import dumps_indented
from .request import CalibrationRequest

__all__ = ["add_arguments", "calibrate_request", "write_outputs", "format_report", "warnings",
           "notes", "OUTPUT_FILES"]

OUTPUT_FILES = ("calibration.json", "residuals.csv", "residuals.png", "report.txt")
"""Files written into the output directory."""


def _pair(text: str, flag: str) -> tuple[float, float]:
    parts = [s.strip() for s in str(text).split(",")]
    try:
        vals = tuple(float(s) for s in parts)
    except ValueError:
        raise InputError(f"{flag} {text!r}: expected two numbers X,Y") from None
    if len(vals) != 2:
        raise InputError(f"{flag} {text!r}: expected two numbers X,Y")
    return vals


def add_arguments(group) -> None:
    """The options of ``--model focal-plane`` (their defaults are absent unless given)."""
    s = argparse.SUPPRESS
    group.add_argument("--order", type=int, metavar="N", default=s,
                       help="polynomial distortion order, 1-9 (required with --model "
                            "focal-plane and the polynomial distortion)")
    group.add_argument("--distortion", choices=("polynomial", "brown-conrady"), default=s,
                       help="distortion model: polynomial (default; Shuster & Lopes, --order N) "
                            "or brown-conrady (OpenCV's k1, k2, k3, p1, p2 and the focal "
                            "length; principal point held at --centre unless --free ppx,ppy)")
    group.add_argument("--noise-floor", metavar="auto|PX", default=s,
                       help="error floor per axis added to each row's stated uncertainty, "
                            "sigma^2 = C + floor^2, in the star list's units; auto: estimated "
                            "so that chi2 = dof (default auto with the sigma_x, sigma_y, "
                            "rho_xy columns, none otherwise)")
    group.add_argument("--constraints", metavar="NAME", default=s,
                       help="constraint set: shuster-lopes (default, eq 26), orthogonal (needs "
                            "--fov-deg), full, alternative")
    group.add_argument("--attitude", choices=("known", "estimated"), default=s,
                       help="known: alignment and distortion global (needs --attitude-file); "
                            "estimated: each frame's attitude plus global distortion (default "
                            "known with --attitude-file, else estimated)")
    group.add_argument("--attitude-file", type=Path, metavar="FILE", default=s,
                       help="CSV frame, q1, q2, q3, q4 (unit quaternion, scalar last) or "
                            "frame, m11..m33: each frame's rotation inertial -> sensor")
    group.add_argument("--focal-px", type=float, metavar="F", default=s,
                       help="x, y are pixels: focal length in pixels (with --centre)")
    group.add_argument("--centre", metavar="CX,CY", default=s,
                       help="pixel of the a priori boresight (with --focal-px)")
    group.add_argument("--detector-size", "--detector-px", dest="detector_size", metavar="W,H",
                       default=s,
                       help="detector (image) size in px, pixel centres 0 .. W-1, 0 .. H-1, "
                            "with --focal-px: rows outside it are excluded before the fit, its "
                            "edge is where the fit is judged, and --export sip / opencv cover "
                            "it (--detector-px is an alias)")
    group.add_argument("--kalman", action="store_true", default=s,
                       help="estimate with the iterated Kalman filter instead of the batch "
                            "(Schur) solver; also --model junocam with several star lists "
                            "(the swaths filtered one after another)")
    group.add_argument("--fov-deg", type=float, metavar="DEG", default=s,
                       help="horizontal field of view across the image width, degrees: the "
                            "field of --constraints orthogonal, and with images the field of "
                            "the identification and the a priori focal length")
    group.add_argument("--star-distribution", choices=("uniform-angle", "uniform-focal-plane"),
                       default=s, help="star distribution assumed by --constraints orthogonal")
    group.add_argument("--drop-sparse-frames", action="store_true", default=s,
                       help="estimated attitude: drop frames with fewer than 2 stars (reported) "
                            "instead of refusing them")
    group.add_argument("--attitude-tolerance-deg", type=float, metavar="DEG", default=s,
                       help="largest accepted angle between an attitude-file attitude and the "
                            "frame's own stars (QUEST), degrees (default 1)")
    group.add_argument("--mag-limit", type=float, metavar="MAG", default=s,
                       help="with --match-radius: catalog stars to this magnitude are candidates "
                            "for the unidentified blips (default: the faintest identified star "
                            "+ 0.5)")


def calibrate_request(request: CalibrationRequest):
    """Run the focal-plane calibration a :class:`CalibrationRequest` describes."""
    from ..stars.attitude_file import read_attitude_file
    from ..stars.starlist import read_starlist
    from .focal_plane import PixelGeometry, calibrate_focal_plane
    from .focal_plane.models import sensor_model

    o = dict(request.options)
    earlier = _earlier(request, o)
    for flag, bad in (("--config", request.config is not None),
                      ("--replica-paper", request.replica_paper),
                      ("--seam-margin", request.seam_margin_px is not None)):
        if bad:
            raise InputError(f"{flag} is an option of --model junocam, not of --model "
                             "focal-plane")
    focal = o.get("focal_px")
    centre = o.get("centre")
    if (focal is None) != (centre is None):
        raise InputError("pixel coordinates need both --focal-px F and --centre CX,CY")
    pixels = None if focal is None else PixelGeometry(focal, _pair(centre, "--centre"))
    detector = o.get("detector_size")
    if detector is not None:
        from .exports import detector_size

        detector = detector_size(detector)
    att_path = o.get("attitude_file")
    attitudes = None
    if att_path is not None:
        attitudes = read_attitude_file(att_path)
    mode = o.get("attitude", "known" if attitudes is not None else "estimated")
    if "mag_limit" in o and not request.match_radius_px:
        raise InputError("--mag-limit applies only with --match-radius R (the identification "
                         "of unidentified blips)")
    # the model's options first, before any file is read
    # (--free: the principal point of --distortion brown-conrady, ppx and ppy)
    sensor_model(o.get("distortion", "polynomial"), o.get("order"), o.get("constraints"),
                 fov_deg=o.get("fov_deg"),
                 distribution=o.get("star_distribution", "uniform-angle"), free=request.free)
    starlist = read_starlist(request.starlist)
    try:
        return calibrate_focal_plane(
            starlist, order=o.get("order"), constraints=o.get("constraints"),
            distortion=o.get("distortion", "polynomial"), noise_floor=o.get("noise_floor"),
            calibration=earlier,
            attitude=mode, attitude_file=attitudes, catalog=request.catalog,
            epoch=request.epoch, pixels=pixels, fix=request.fix, reject_k=request.reject_k,
            fov_deg=o.get("fov_deg"),
            distribution=o.get("star_distribution", "uniform-angle"),
            kalman=bool(o.get("kalman", False)),
            drop_sparse_frames=bool(o.get("drop_sparse_frames", False)),
            attitude_tolerance_deg=o.get("attitude_tolerance_deg", 1.0),
            match_radius=request.match_radius_px, mag_limit=o.get("mag_limit"),
            detector_px=detector, free=request.free)
    except UnobservableError as exc:
        raise UnobservableError(in_flags(str(exc)), exc.combinations) from None


def _earlier(request: CalibrationRequest, o: dict):
    """``--calibration FILE``: the earlier calibration; its distortion model, order,
    constraint set and pixel geometry become the defaults of ``o`` (options given on the
    command line win)."""
    if request.calibration is None:
        return None
    from .earlier import read_calibration

    earlier = read_calibration(request.calibration)
    if earlier.family != "focal-plane":
        raise InputError(f"{earlier.describe()}: --model focal-plane needs the calibration.json "
                         "of a focal-plane calibration")
    d = earlier.data
    if "distortion" not in o and d.get("distortion") in ("polynomial", "brown-conrady"):
        o["distortion"] = d["distortion"]
    polynomial = o.get("distortion", "polynomial") == "polynomial"
    if polynomial and "order" not in o and isinstance(d.get("order"), int):
        o["order"] = d["order"]
    cs = d.get("constraints")
    if polynomial and "constraints" not in o and isinstance(cs, dict):
        o["constraints"] = {"name": cs.get("name", "user"),
                            "description": cs.get("description", ""),
                            "fixed": dict(cs.get("fixed", {})),
                            "ties": {k: {**dict(t.get("terms", {})),
                                         "offset": float(t.get("offset", 0.0))}
                                     for k, t in dict(cs.get("ties", {})).items()}}
    if ("focal_px" not in o and "centre" not in o and d.get("focal_px") is not None
            and d.get("centre") is not None):
        o["focal_px"] = float(d["focal_px"])
        o["centre"] = ",".join(repr(float(c)) for c in d["centre"])
    return earlier


#: the library's advice on an unobservable set (alignest.estimation.checks), in Python terms
_PYTHON_ADVICE = ("Fix or tie parameters (e.g. constraints='shuster-lopes' instead of 'full'), "
                  "add priors, or add data.")


def in_flags(message: str) -> str:
    """An unobservable-parameters message with its advice in command-line terms.

    The estimators advise ``constraints='shuster-lopes'`` (the Python argument); on
    the command line that is ``--constraints shuster-lopes`` (the default) and
    ``--fix NAME=VALUE``.
    """
    if _PYTHON_ADVICE not in message:
        return message
    return message.replace(
        _PYTHON_ADVICE, "Remove them with a constraint set (--constraints shuster-lopes, the "
                        "default, instead of --constraints full), hold parameters with --fix "
                        "NAME=VALUE, or add data.")


def write_outputs(cal, out_dir: str | os.PathLike) -> list[Path]:
    """Write :data:`OUTPUT_FILES` into ``out_dir`` (created if needed)."""
    from .focal_plane_report import plot_residuals, write_residuals_csv
    from .reporting import ResidualColumns, output_directory

    d = output_directory(out_dir)
    paths = [d / name for name in OUTPUT_FILES]
    columns = ResidualColumns(cal.residuals)  # gathered and formatted once for all three
    write_residuals_csv(cal, paths[1], columns)
    paths[0].write_text(dumps_indented(cal.to_json(), columns.known()) + "\n",
                        encoding="utf-8")
    plot_residuals(cal, paths[2], columns=columns)
    paths[3].write_text(format_report(cal) + "\n", encoding="utf-8")
    return paths


def format_report(cal) -> str:
    """The text report (:func:`~alignest.calibration.focal_plane_report.format_report`)."""
    from .focal_plane_report import format_report as _format

    return _format(cal)


def warnings(cal) -> list[str]:
    """The warnings for stderr (``alignest: warning: ...``; ``--strict`` exits 3): the fit's
    quality, parameters not determined in practice, rows and frames not used, remarks."""
    return list(cal.warnings)


def notes(cal) -> list[str]:
    """Remarks for stderr that are not warnings (``alignest: note: ...``): a noise that was
    not checked."""
    return list(cal.quality.notes) if cal.quality is not None else []
