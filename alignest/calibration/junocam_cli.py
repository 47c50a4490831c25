"""``alignest calibrate --model junocam``: request -> calibration -> output files.

One star list gives the single-swath calibration (:func:`calibrate_request`);
several (``alignest calibrate A.csv B.csv C.csv --model junocam``) the joint
multi-swath calibration (:func:`calibrate_requests`,
:mod:`alignest.calibration.junocam_multiswath`). :func:`write_outputs`,
:func:`format_report` and :func:`warnings` take either result.

``--kalman`` (an option of ``--model focal-plane`` that this model shares,
:data:`SHARED_OPTIONS`) selects the sequential Kalman estimator of the joint
calibration (``calibrate_junocam_swaths(..., estimator="kalman")``); with one
star list it is refused: over a single swath (one frame) the filter updates
with all rows at once, i.e. an iterated batch fit under a diffuse prior, which
the single-swath pipeline already does (with seam choices and identification),
and the single-swath outputs have no estimator to report.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from ..errors import InputError
from ..stars.starlist import read_starlist
from .json_text import dumps_indented
from .junocam import JunoCamCalibration, calibrate_junocam
from .junocam_multiswath import MultiSwathCalibration, calibrate_junocam_swaths
from .junocam_report import format_calibration, plot_residuals, write_residuals_csv
from .junocam_settings import load_settings, settings_beside
from .reporting import output_directory
from .request import CalibrationRequest

__all__ = ["calibrate_request", "calibrate_requests", "write_outputs", "format_report",
           "warnings", "notes", "OUTPUT_FILES", "SHARED_OPTIONS"]

SHARED_OPTIONS = ("kalman",)
"""Options of other models this model accepts too (``--kalman``: several star lists only)."""

#: the refusal of --kalman for one star list
KALMAN_ONE_LIST = ("--kalman with --model junocam selects the sequential (Kalman) estimator of "
                   "a joint calibration of several star lists, swath after swath; one star "
                   "list is calibrated by the batch fit: drop --kalman or give several star "
                   "lists")

OUTPUT_FILES = ("calibration.json", "residuals.csv", "residuals.png", "report.txt")
"""Files written into the output directory."""


def calibrate_request(request: CalibrationRequest) -> JunoCamCalibration:
    """Run the JunoCam calibration a :class:`CalibrationRequest` describes.

    The settings are ``request.config`` or, without it, the TOML file beside the
    star list (``X.csv`` -> ``X.toml``), else the built-in defaults.

    Raises
    ------
    InputError
        ``--kalman`` (``request.options["kalman"]``) with one star list, or bad
        settings and star-list rows (naming the file and line).
    """
    if request.options.get("kalman"):
        raise InputError(f"{request.starlist}: {KALMAN_ONE_LIST}")
    if request.config is not None and not Path(request.config).is_file():
        raise InputError(f"settings file {str(request.config)!r} does not exist")
    config = request.config if request.config is not None else settings_beside(request.starlist)
    starlist = read_starlist(request.starlist)
    _require_epoch(request, config)
    settings = load_settings(config)
    fix, held = held_intrinsics(request)
    cal = calibrate_junocam(
        starlist, settings, catalog=request.catalog, epoch=request.epoch, fix=fix,
        free=request.free, replica=request.replica_paper, reject_k=request.reject_k,
        seam_margin_px=request.seam_margin_px, match_radius_px=request.match_radius_px)
    return cal if not held else dataclasses.replace(cal, held=held)


def held_intrinsics(request: CalibrationRequest) -> tuple[dict, str]:
    """``--calibration FILE``: the ``--fix`` values with the camera's intrinsics ``p5 ..
    K2`` of an earlier JunoCam calibration (single or joint) added; the attitude and
    spin ``p1 .. p4`` belong to each image and stay free. ``--fix`` wins for a name it
    gives, ``--free NAME`` releases one. Returns the fixes and a sentence for the report.
    """
    if request.calibration is None:
        return dict(request.fix), ""
    from .earlier import read_calibration
    from .junocam_quality import INTRINSICS

    earlier = read_calibration(request.calibration)
    if earlier.family != "junocam":
        raise InputError(f"{earlier.describe()}: --model junocam needs the calibration.json "
                         "of a JunoCam calibration")
    missing = [n for n in INTRINSICS if n not in earlier.values]
    if missing:
        raise InputError(f"{earlier.path}: no {', '.join(missing)} in its parameters")
    loaded = {n: earlier.values[n] for n in INTRINSICS
              if n not in request.fix and n not in request.free}
    text = (f"held at the values of {earlier.path}: {', '.join(loaded) or 'none'}"
            + (f"; given by --fix: {', '.join(n for n in INTRINSICS if n in request.fix)}"
               if any(n in request.fix for n in INTRINSICS) else "")
            + (f"; freed by --free: {', '.join(n for n in INTRINSICS if n in request.free)}"
               if any(n in request.free for n in INTRINSICS) else ""))
    return {**loaded, **request.fix}, text


def _require_epoch(request: CalibrationRequest, config) -> None:
    """Without a settings file (no ``--config``, no ``X.toml`` beside ``X.csv``) the
    built-in defaults hold no epoch: say that no settings file was found, before the
    fit, unless ``--epoch`` (or ``--replica-paper``, which needs settings anyway) is
    given."""
    if config is None and request.epoch is None and not request.replica_paper:
        beside = Path(request.starlist).with_suffix(".toml")
        raise InputError(
            f"{request.starlist}: no settings file found (no {beside.name} beside it, no "
            "--config FILE.toml), and the built-in defaults (red filter) have no observation "
            f"epoch: give --epoch DATE, or the settings as --config FILE.toml or {beside.name} "
            "beside the star list")


def _settings_of(request: CalibrationRequest):
    if request.config is not None and not Path(request.config).is_file():
        raise InputError(f"settings file {str(request.config)!r} does not exist")
    config = request.config if request.config is not None else settings_beside(request.starlist)
    _require_epoch(request, config)
    return load_settings(config)


def request_settings(requests) -> list:
    """The settings of each request (its ``config``, the TOML file beside its star list,
    else the built-in defaults), as :func:`calibrate_requests` uses them."""
    return [_settings_of(r) for r in requests]


def calibrate_requests(requests) -> MultiSwathCalibration:
    """The joint calibration of several star lists, one request per star list.

    Each request's ``config`` (or the TOML file beside its star list, else the
    built-in defaults) gives that swath's settings; the other options (catalog,
    epoch, fix, free, outlier factor, seam margin, match radius, ``--kalman`` in
    ``options``) are those of the first request and apply to every swath.
    ``options["kalman"]`` selects ``estimator="kalman"`` (default ``"schur"``).
    """
    requests = list(requests)
    if not requests:
        raise InputError("no star list given")
    first = requests[0]
    if first.replica_paper:
        raise InputError("--replica-paper reproduces the paper's single swath: give one star "
                         "list")
    starlists = [read_starlist(r.starlist) for r in requests]
    settings = [_settings_of(r) for r in requests]
    fix, held = held_intrinsics(first)
    cal = calibrate_junocam_swaths(
        starlists, settings, catalog=first.catalog, epoch=first.epoch, fix=fix,
        free=first.free, reject_k=first.reject_k, seam_margin_px=first.seam_margin_px,
        match_radius_px=first.match_radius_px,
        estimator="kalman" if first.options.get("kalman") else "schur")
    return cal if not held else dataclasses.replace(cal, held=held)


def write_outputs(cal: JunoCamCalibration | MultiSwathCalibration,
                  out_dir: str | os.PathLike) -> list[Path]:
    """Write :data:`OUTPUT_FILES` into ``out_dir`` (created if needed)."""
    d = output_directory(out_dir)
    paths = [d / name for name in OUTPUT_FILES]
    if isinstance(cal, MultiSwathCalibration):
        from .junocam_multiswath_report import (
            plot_multiswath_residuals,
            write_multiswath_residuals_csv,
        )
        paths[0].write_text(dumps_indented(cal.to_json()) + "\n", encoding="utf-8")
        write_multiswath_residuals_csv(cal, paths[1])
        plot_multiswath_residuals(cal, paths[2])
        paths[3].write_text(format_report(cal) + "\n", encoding="utf-8")
        return paths
    paths[0].write_text(dumps_indented(cal.to_json()) + "\n", encoding="utf-8")
    write_residuals_csv(cal, paths[1])
    plot_residuals(cal, paths[2])
    paths[3].write_text(format_report(cal) + "\n", encoding="utf-8")
    return paths


def format_report(cal: JunoCamCalibration | MultiSwathCalibration) -> str:
    """The text report (:func:`~alignest.calibration.junocam_report.format_calibration`)."""
    if isinstance(cal, MultiSwathCalibration):
        from .junocam_multiswath_report import format_multiswath
        return format_multiswath(cal, title="JunoCam calibration, several swaths")
    return format_calibration(cal, title="JunoCam calibration")


def warnings(cal: JunoCamCalibration | MultiSwathCalibration) -> list[str]:
    """The warnings for stderr (``alignest: warning: ...``; ``--strict`` exits 3): the fit's
    quality, parameters not determined in practice, rows not used."""
    return list(cal.warnings)


def notes(cal: JunoCamCalibration | MultiSwathCalibration) -> list[str]:
    """Remarks for stderr that are not warnings (``alignest: note: ...``): seam moves,
    identifications, a noise that was not checked."""
    if isinstance(cal, MultiSwathCalibration):
        return list(cal.notes)
    out = list(cal.quality.notes if cal.quality is not None else ())
    out += [f"seam: {s.describe()}" for s in cal.seam_choices if s.chosen != s.floor_subframe]
    out += [f"identified: {m.describe()}" for m in cal.identifications if m.status == "matched"]
    return out
