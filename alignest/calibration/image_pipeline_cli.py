"""The command line of a calibration from images: images in, a calibrated camera out.

``alignest calibrate IMAGE... --model focal-plane`` runs
:func:`alignest.calibration.image_pipeline.calibrate_images`
(docs/images.md, "In one command"). Positional arguments
ending in ``.fits .fit .fts .tif .tiff .png .jpg .jpeg`` (any case) are images; then
every positional argument must be one and the model must be ``focal-plane``.

Output directory (``--out DIR``, default ``runs/NAME``: the first image's name
without its suffix for one image, else the name of the first image's folder),
written all or nothing, refused when it holds another run's outputs unless
``--force``:

=========================  ======================================================
``stars.csv``              every extracted star (stage 1, ``alignest extract``'s
                           star list), with ``stars.frames.csv`` (frame, file,
                           time, width, height)
``identified.csv``         the same with ``star`` from the lost-in-space solve
                           (stage 2, ``alignest identify``'s output), and
                           ``attitudes.csv`` (each identified image's attitude)
``first/``                 the first calibration: ``calibration.json``,
                           ``residuals.csv``, ``report.txt``
``reidentified.csv``       every star with ``star`` from the last match through
                           the fitted model (stage 4)
``calibration.json``       the final calibration (the focal-plane keys plus
                           ``inputs``, ``images``, ``field``, ``identification``,
                           ``reidentification``, ``stages_seconds``)
``residuals.csv``,         as for a star list
``residuals.png``,
``report.txt``
=========================  ======================================================

plus the exports asked for (``--export opencv`` with ``--distortion
brown-conrady``, ``--export sip``), whose image size is the images'.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError

__all__ = ["add_arguments", "image_paths", "refuse_image_options", "run_images",
           "OUTPUT_FILES", "STAGE_FILES"]

#: the final calibration's files (as for a star list)
OUTPUT_FILES = ("calibration.json", "residuals.csv", "residuals.png", "report.txt")
#: the stage files
STAGE_FILES = ("stars.csv", "stars.frames.csv", "identified.csv", "attitudes.csv",
               "first/calibration.json", "first/residuals.csv", "first/report.txt",
               "reidentified.csv")

#: options of ``alignest calibrate`` that only images take (argparse destinations)
IMAGE_OPTIONS = {"fov_max_error_deg": "--fov-max-error-deg",
                 "threshold_sigma": "--threshold-sigma"}

#: focal-plane options that images do not take, and why
_REFUSED = {
    "attitude": "the attitude of every image is estimated from its stars",
    "attitude_file": "the attitude of every image is estimated from its stars",
    "focal_px": "the a priori focal length comes from --fov-deg and the image width",
    "centre": "the a priori centre is the image centre",
    "detector_size": "the detector is the image",
    "mag_limit": "the stars are identified by the lost-in-space solve and re-identified "
                 "with the fitted camera",
    "drop_sparse_frames": "images that cannot be identified are left out (reported)",
}


def add_arguments(group) -> None:
    """The options of ``alignest calibrate`` for images (absent unless given)."""
    s = argparse.SUPPRESS
    group.add_argument("--fov-max-error-deg", type=float, metavar="E", default=s,
                       help="images: the identification searches fields within --fov-deg +- E "
                            "degrees (default 0.1 x --fov-deg)")
    group.add_argument("--threshold-sigma", type=float, metavar="S", default=s,
                       help="images: star detection threshold in sigma of the matched-filtered "
                            "noise (default 5)")


def image_paths(paths) -> bool:
    """True when the positional arguments are images, False when they are star lists.

    Raises
    ------
    InputError
        Images and star lists mixed.
    """
    from ..images.reading import IMAGE_SUFFIXES, is_image_path

    kinds = [is_image_path(p) for p in paths]
    if not any(kinds):
        return False
    if not all(kinds):
        img = next(p for p, k in zip(paths, kinds, strict=True) if k)
        other = next(p for p, k in zip(paths, kinds, strict=True) if not k)
        raise InputError(
            f"{other} is not an image ({', '.join(IMAGE_SUFFIXES)}, any case) while {img} is: "
            "give either images (calibrated from the pixels up) or star lists, not both")
    return True


def refuse_image_options(args: argparse.Namespace) -> None:
    """Star lists: the image options are refused, naming them."""
    for dest, flag in IMAGE_OPTIONS.items():
        if dest in vars(args):
            raise InputError(f"{flag} applies only to images (alignest calibrate IMAGE... "
                             "--model focal-plane --fov-deg F ...), not to star lists")


def _default_out(paths: list[Path]) -> Path:
    if len(paths) == 1:
        return Path("runs") / paths[0].stem
    parent = paths[0].resolve().parent.name or paths[0].stem
    return Path("runs") / parent


def _progress_bar(n: int):
    """A tqdm bar over the images on a terminal (stderr), else None."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    tqdm.monitor_interval = 0
    return tqdm(total=n, unit="image", desc="extracting", file=sys.stderr, dynamic_ncols=True,
                leave=False)


def _check(args: argparse.Namespace, options: dict) -> None:
    if args.model != "focal-plane":
        raise InputError(f"images are calibrated with --model focal-plane (a framing camera), "
                         f"not --model {args.model}")
    for flag, bad in (("--config", bool(args.config)), ("--replica-paper", args.replica_paper),
                      ("--seam-margin", args.seam_margin is not None),
                      ("--match-radius", args.match_radius is not None),
                      ("--calibration", args.calibration is not None)):
        if bad:
            why = ("the stars are identified by the lost-in-space solve and re-identified "
                   "with the fitted camera" if flag == "--match-radius" else
                   "an earlier calibration is applied to star lists (its pixel geometry); "
                   "extract and identify the images, then calibrate the star list with it"
                   if flag == "--calibration" else "it is an option of --model junocam")
            raise InputError(f"{flag} does not apply to images: {why}")
    for dest, why in _REFUSED.items():
        if dest in options:
            flag = "--" + dest.replace("_", "-")
            raise InputError(f"{flag} does not apply to images: {why}")
    if options.get("fov_deg") is None:
        raise InputError("calibrating images needs --fov-deg F: the horizontal field of view "
                         "across the image width, in degrees (a rough value: the search covers "
                         "F +- --fov-max-error-deg, 10 % by default)")


def _stage_outputs(result, stage: Path, args, kinds: list[str]) -> tuple[list[Path], dict]:
    """Write every file of the run into ``stage`` (the staging directory); the files and
    the calibration.json object."""
    from ..images.output import write_extraction
    from ..stars.attitude_file import write_attitude_file
    from ..stars.starlist import write_starlist
    from . import exports as _exports
    from .focal_plane_report import plot_residuals, write_residuals_csv
    from .image_report import format_image_report, format_stage_report
    from .json_text import dumps_indented

    written = []
    ident, reid = result.identification, result.reidentified
    w, h = result.image_size
    head = (f"stars extracted by alignest calibrate from {len(result.paths)} image(s), "
            f"threshold {result.extractions[0].threshold:g} sigma; x, y in px (0-based pixel "
            "centres, x right, y down); frames in stars.frames.csv")
    written += list(write_extraction(stage / "stars.csv", result.extractions,
                                     comments=[head]))
    written.append(write_starlist(stage / "identified.csv", result.full_starlist("identified"),
                                  comments=[
        f"stars of stars.csv identified by the lost-in-space solve (tetra3rs): "
        f"{len(ident.solved)} of {len(ident.frames)} images, "
        f"{int(ident.starlist.identified.sum())} stars; field {result.fov_deg:g} +- "
        f"{result.fov_max_error_deg:g} deg, false-positive probability <= "
        f"{ident.max_false_positive:g}"]))
    labels, mats = ident.attitudes()
    written.append(write_attitude_file(stage / "attitudes.csv", labels, mats, comments=[
        "attitudes (inertial -> sensor: x right, y down, z boresight) of the identified "
        "images from the lost-in-space solve, refined on their stars (pinhole camera)"]))
    first = stage / "first"
    first.mkdir()
    (first / "calibration.json").write_text(
        dumps_indented(_with_digest(reid.first.to_json(), stage / "identified.csv")) + "\n",
        encoding="utf-8")
    written.append(first / "calibration.json")
    written.append(write_residuals_csv(reid.first, first / "residuals.csv"))
    (first / "report.txt").write_text(format_stage_report(reid.first) + "\n", encoding="utf-8")
    written.append(first / "report.txt")
    rounds = reid.rounds
    written.append(write_starlist(stage / "reidentified.csv",
                                  result.full_starlist("reidentified"), comments=[
        f"stars of stars.csv identified through the fitted camera ({len(rounds)} round(s), "
        f"{'settled' if reid.converged else 'not settled'}): "
        f"{int(reid.starlist.identified.sum())} stars"]))
    cal = result.calibration
    js = _with_digest(result.to_json(), stage / "reidentified.csv")
    (stage / "calibration.json").write_text(dumps_indented(js) + "\n", encoding="utf-8")
    written.append(stage / "calibration.json")
    written.append(write_residuals_csv(cal, stage / "residuals.csv"))
    written.append(plot_residuals(cal, stage / "residuals.png"))
    (stage / "report.txt").write_text(format_image_report(result) + "\n", encoding="utf-8")
    written.append(stage / "report.txt")
    args.detector_size = f"{w},{h}"
    written += _exports.write_exports("focal-plane", cal, stage, args, kinds)
    return written, js


def _with_digest(js: dict, staged) -> dict:
    """``js`` with its ``starlist`` SHA-256 taken from the staged file (the star list's
    final path does not hold it yet, or holds an earlier run's with ``--force``)."""
    import hashlib

    if js.get("starlist"):
        js["starlist"] = {**js["starlist"],
                          "sha256": hashlib.sha256(Path(staged).read_bytes()).hexdigest()}
    return js


def run_images(args: argparse.Namespace) -> int:
    """``alignest calibrate IMAGE... --model focal-plane``; the exit status.

    0, also when some images were not identified (each is a warning on stderr);
    3 with ``--strict`` and any warning; errors (exit 2) name the image and what
    to try.
    """
    from ..files import OutputDirectory
    from . import exports as _exports
    from . import model_options
    from .request import parse_fix

    options = model_options(args, "focal-plane") if args.model == "focal-plane" else {}
    _check(args, options)
    paths = [Path(p) for p in args.starlist]
    # the exports' options before any work (the image size is the images')
    saved = getattr(args, "detector_size", None)
    if saved is not None:
        raise InputError("--detector-size does not apply to images: the exports cover the "
                         "images' own size")
    if {"sip", "opencv"} & set(_exports._kinds(args)):
        args.detector_size = "1,1"  # stands for the images' size, known once they are read
    kinds = _exports.check_exports("focal-plane", args, {**options, "focal_px": 1.0})
    args.detector_size = None
    if args.reject_k is not None and not args.reject_k > 0:
        raise InputError(f"--reject-k must be a positive number, got {args.reject_k}")
    threshold = getattr(args, "threshold_sigma", 5.0)
    if not (threshold > 0 and threshold < float("inf")):
        raise InputError(f"--threshold-sigma must be a positive number, got {threshold!r}")
    out = Path(args.out) if args.out is not None else _default_out(paths)
    markers = OUTPUT_FILES + STAGE_FILES
    spec = str(args.catalog or "")
    inputs = [("image", p) for p in paths]
    if ":" in spec and Path(spec.split(":", 1)[1]).is_file():
        inputs.append(("--catalog", Path(spec.split(":", 1)[1])))
    od = OutputDirectory(out, what="calibration", markers=markers, inputs=inputs,
                         force=args.force)
    od.check()

    from ..images.extraction import ExtractionSettings
    from .image_pipeline import calibrate_images

    bar = _progress_bar(len(paths))
    info = sys.stderr if args.json else sys.stdout

    def progress(k, ex):
        if bar is not None:
            bar.update(1)

    def notify(message):
        if bar is not None:
            bar.clear()
        print(message, file=sys.stderr)

    calibrate_options = {
        k: v for k, v in {
            "constraints": options.get("constraints"),
            "noise_floor": options.get("noise_floor"),
            "kalman": bool(options.get("kalman", False)),
            "distribution": options.get("star_distribution", "uniform-angle"),
            "attitude_tolerance_deg": options.get("attitude_tolerance_deg", 1.0),
            "fix": parse_fix(args.fix),
            # --free ppx,ppy: the principal point of --distortion brown-conrady
            "free": tuple(n.strip() for item in args.free for n in str(item).split(",")
                          if n.strip()) or None,
            "reject_k": None if args.no_reject else args.reject_k,
        }.items() if v is not None or k == "reject_k"}
    try:
        result = calibrate_images(
            paths, fov_deg=options["fov_deg"],
            fov_max_error_deg=getattr(args, "fov_max_error_deg", None), epoch=args.epoch,
            catalog=args.catalog, order=options.get("order"),
            distortion=options.get("distortion", "polynomial"),
            calibrate_options=calibrate_options,
            settings=ExtractionSettings(threshold_sigma=float(threshold)), progress=progress,
            notify=notify, stage_files={"identified": out / "identified.csv",
                                        "reidentified": out / "reidentified.csv"})
    finally:
        if bar is not None:
            bar.close()
    with od as stage:
        staged, js = _stage_outputs(result, stage, args, kinds)
    written = [od.final(p) for p in staged]
    from .focal_plane_cli import notes as _notes

    cal = result.calibration
    warnings = result.all_warnings  # the images', then the calibration's (as the report)
    for message in list(result.notes) + list(_notes(cal)):
        print(f"alignest: note: {message}", file=sys.stderr)
    for message in warnings:
        print(f"alignest: warning: {message}", file=sys.stderr)
    if args.json:
        from .json_text import dumps_indented

        print(dumps_indented(js))  # the object written to calibration.json
    else:
        from .image_report import format_image_report

        print(format_image_report(result), file=info)
        print(file=info)
        print(f"wrote {out}/: " + ", ".join(str(Path(p).relative_to(out)) for p in written
                                            if Path(p).parent == out)
              + ", first/", file=info)
    if warnings and args.strict:
        from ..commands.calibrate import STRICT_EXIT

        print(f"alignest: {len(warnings)} warning(s) and --strict: exit status {STRICT_EXIT}",
              file=sys.stderr)
        return STRICT_EXIT
    return 0
