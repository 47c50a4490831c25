"""Identify the stars of a star list without a priori attitudes (lost in space).

Each frame's blips (pixel centroids: 0-based pixel centres, x right, y down; the
star list of ``alignest extract``) are matched to catalog stars by the tetra3rs
plate solver, with a pattern database built from alignest's own catalog (cached;
built once, seconds to tens of seconds). Writes the star list with ``star``
filled (``HIP n``) and, with ``--attitude-out``, each solved frame's attitude
(inertial -> sensor: x right, y down, z boresight) in the format of ``alignest
calibrate --attitude-file`` (a priori attitudes for ``--attitude estimated``),
to be used with ``--focal-px F --centre CX,CY`` as printed. docs/images.md,
"Lost-in-space identification".

The field of view ``--fov-deg`` is the horizontal field across the image width
W, in degrees; the search covers ``--fov-deg +- --fov-max-error-deg`` (default
10 % of it). The image size comes from ``STARLIST.frames.csv`` beside the star
list (written by ``alignest extract``; or ``--frames FILE``), else from
``--image-size W,H``. The epoch defaults to the mean frame time of that table,
else J2000.0. The printed ``next:`` command is the calibration of the result, with
the pinhole focal length and centre of each image size (``alignest calibrate``
fits one camera per star list).

A frame is identified only when tetra3rs's false-positive probability is at most
``--max-false-positive`` (default 1e-9). A frame not identified is a warning
(``alignest: warning: frame 3 not identified: REASON`` on stderr; its blips stay
unidentified, the outputs hold the other frames), and so are the notes of the
identification (identifiers replaced, a cache folder that cannot be written).
Exit status: 0 (also with warnings); 3 with ``--strict`` when there is any warning
(the outputs are written all the same); 2 an error, or no frame identified
(nothing written).

Example (the blips of a simulated star tracker, without their identifications;
those of real images come from ``alignest extract``, see its help)::

    alignest simulate-starlist scenarios/star_tracker/example.toml \\
        --out runs/example/blips.csv --unidentified
    alignest identify runs/example/blips.csv --fov-deg 20 --mag-limit 7 \\
        --image-size 2048,2048 --epoch 2025-01-01 --out runs/example/blips_ids.csv \\
        --attitude-out runs/example/blips_attitude.csv
    alignest calibrate runs/example/blips_ids.csv --model focal-plane --order 3 \\
        --epoch 2025-01-01 --attitude estimated \\
        --attitude-file runs/example/blips_attitude.csv \\
        --focal-px 5807.6 --centre 1023.5,1023.5 --out runs/blips
    alignest compare runs/blips/calibration.json runs/example/blips.truth.json

(The solved attitudes absorb part of the distortion -- here the focal length
comes out 0.2 % short -- so they serve as a priori attitudes, ``--attitude
estimated``, with which the fit reaches the noise.)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "identify"
HELP = "identify the stars of a star list without a priori attitudes (lost in space, tetra3rs)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("starlist", metavar="STARLIST.csv", type=Path,
                   help="star list of blips in pixels (x right, y down, 0-based pixel centres)")
    p.add_argument("--fov-deg", type=float, required=True, metavar="F",
                   help="horizontal field of view across the image width, degrees")
    p.add_argument("--fov-max-error-deg", type=float, metavar="E",
                   help="largest error of --fov-deg searched, degrees (default 0.1 F)")
    p.add_argument("--catalog", default="hipparcos", metavar="SPEC",
                   help="hipparcos (default) | bsc5:PATH | csv:PATH")
    p.add_argument("--epoch", metavar="DATE",
                   help="observation epoch (date or Julian year; default the frame times of "
                        "the frames table, else J2000.0, with a warning)")
    p.add_argument("--out", type=Path, required=True, metavar="IDENTIFIED.csv",
                   help="star list to write, with the star column filled")
    p.add_argument("--attitude-out", type=Path, metavar="ATTITUDE.csv",
                   help="also write each identified frame's attitude (inertial -> sensor)")
    p.add_argument("--attitude-format", choices=("quaternion", "matrix"), default="quaternion",
                   help="attitude file columns: frame, q1..q4 (scalar last; default) or "
                        "frame, m11..m33")
    p.add_argument("--frames", type=Path, metavar="FILE",
                   help="frames table (frame, file, time, width, height); default "
                        "STARLIST.frames.csv beside the star list")
    p.add_argument("--image-size", metavar="W,H",
                   help="image width and height in pixels, when there is no frames table")
    p.add_argument("--max-false-positive", type=float, default=None, metavar="P",
                   help="largest accepted false-positive probability of a frame's solve "
                        "(default 1e-9)")
    p.add_argument("--mag-limit", type=float, metavar="MAG",
                   help="faintest catalog star in the pattern database (default: tetra3rs's "
                        "choice for the field)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when there is any warning, e.g. a frame not "
                        "identified (the outputs are written all the same)")
    p.add_argument("--json", action="store_true",
                   help="print the per-frame results as JSON to stdout (messages to stderr)")


def _image_size(text: str) -> tuple[int, int]:
    from ..errors import InputError

    parts = [s.strip() for s in str(text).replace("x", ",").split(",")]
    try:
        w, h = (int(s) for s in parts)
    except ValueError:
        raise InputError(f"--image-size {text!r}: expected two whole numbers W,H "
                         "(pixels)") from None
    if w <= 0 or h <= 0:
        raise InputError(f"--image-size {text!r}: width and height must be > 0")
    return w, h


def _not_a_file(path: Path) -> str | None:
    """Why ``path`` is not a file to read ("no such file", "is a directory", "is a
    character device"...), None when it is one."""
    import stat

    if path.is_file():
        return None
    try:
        mode = path.stat().st_mode
    except OSError:
        return "no such file"
    if stat.S_ISDIR(mode):
        return "is a directory"
    kinds = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"))
    return "is " + next((k for test, k in kinds if test(mode)), "not a regular file")


def _frames_and_sizes(args, starlist_path: Path):
    """(frame labels or None, sizes (W,H) or {frame: (W,H)}, source text, table path, times)."""
    from ..errors import InputError
    from ..stars.frames_table import frames_table_path, read_frames_table

    table_path = args.frames
    if table_path is None:
        beside = frames_table_path(starlist_path)
        table_path = beside if beside.is_file() else None
    elif (why := _not_a_file(Path(table_path))) is not None:
        raise InputError(f"--frames {table_path}: {why}, not a frames table (a CSV file with "
                         "columns frame, width, height; written by alignest extract)")
    given = _image_size(args.image_size) if args.image_size is not None else None
    if table_path is None:
        if given is None:
            raise InputError(
                f"the image size of {starlist_path} is unknown: there is no frames table "
                f"{frames_table_path(starlist_path).name} beside it; give --image-size W,H "
                "(pixels) or --frames FILE")
        return None, given, f"--image-size {given[0]},{given[1]}", None, []
    table = read_frames_table(table_path)
    sizes = {lab: (info.width, info.height) for lab, info in table.items()}
    if given is not None:
        bad = [info for info in table.values() if (info.width, info.height) != given]
        if bad:
            raise InputError(
                f"--image-size {given[0]},{given[1]} disagrees with {table_path}, line "
                f"{bad[0].line} (frame {bad[0].frame!r}: {bad[0].width} x {bad[0].height} px); "
                "drop --image-size or correct the table")
    return (list(table), sizes, f"frames table {table_path}", Path(table_path),
            [(info.time, f"{table_path}, line {info.line}") for info in table.values()])


def _epoch(args, times) -> tuple[float, str]:
    from ..errors import InputError
    from ..stars.catalog import julian_year
    from ..stars.lost_in_space import DEFAULT_EPOCH

    if args.epoch is not None:
        return julian_year(args.epoch), "--epoch"
    years = []
    for text, where in times:
        if text.strip():
            try:
                years.append(julian_year(text))
            except InputError as exc:
                raise InputError(f"{where}: time: {exc}") from None
    if years:
        return float(sum(years) / len(years)), "the mean frame time of the frames table"
    return DEFAULT_EPOCH, "J2000.0 (no --epoch and no frame times)"


def _table(result) -> list[str]:
    head = (f"{'frame':>6} {'blips':>6} {'matches':>7} {'rej':>4} {'RA deg':>9} {'Dec deg':>9} "
            f"{'roll deg':>9} {'FOV deg':>8} {'focal px':>9} {'P(false)':>9} {'rms px':>6}")
    lines = [head]
    for f in result.frames:
        if f.solved:
            lines.append(f"{str(f.frame):>6} {f.n_blips:>6} {f.matches:>7} {f.rejected:>4} "
                         f"{f.ra_deg:>9.4f} {f.dec_deg:>9.4f} {f.roll_deg:>9.3f} "
                         f"{f.fov_deg:>8.4f} {f.focal_px:>9.1f} {f.probability:>9.2g} "
                         f"{f.rms_px:>6.3f}")
        else:
            lines.append(f"{str(f.frame):>6} {f.n_blips:>6} not identified: {f.reason}")
    return lines


def _frame_list(labels: list, shown: int = 6) -> str:
    text = ", ".join(str(v) for v in labels[:shown])
    return text + (f", ... ({len(labels)} frames)" if len(labels) > shown else "")


#: the ``--epoch`` of the next: command when the epoch is not known: a placeholder
EPOCH_PLACEHOLDER = "DATE"


def _next_commands(args, epoch: float, cameras: list[dict], *,
                   epoch_known: bool = True) -> list[str]:
    """The ``next:`` lines: the calibration of the identified star list, with the pinhole
    camera of each image size and the attitudes as a priori ones (``--attitude
    estimated``: they come from a pinhole model without distortion, which they have
    partly absorbed, so calibrate's check refuses them as known attitudes).

    Without a known epoch (no ``--epoch``, no frame times: ``epoch_known`` False) the
    command says ``--epoch DATE``, a placeholder for the observation date that the user
    must fill in (a last line says so), not the J2000.0 the identification fell back
    on."""
    from shlex import quote

    if args.epoch is not None:
        ep = quote(args.epoch)
    else:
        ep = f"{epoch:.4f}" if epoch_known else EPOCH_PLACEHOLDER
    words = ["alignest", "calibrate", quote(str(args.out)), "--model", "focal-plane",
             "--order", "3", "--epoch", ep]
    if str(args.catalog).strip().lower() != "hipparcos":
        words += ["--catalog", quote(str(args.catalog))]
    words += ["--attitude", "estimated"]
    if args.attitude_out:
        words += ["--attitude-file", quote(str(args.attitude_out))]

    def camera(c):
        return (f"--focal-px {c['focal_px']:.6g} --centre {c['centre_px'][0]:g},"
                f"{c['centre_px'][1]:g}")

    fill = ([] if ep != EPOCH_PLACEHOLDER else [
        f"next: {EPOCH_PLACEHOLDER} is a placeholder: put the observation date (or Julian "
        "year) there; the star list and its frames carry no time"])
    if len(cameras) == 1:
        return ["next: " + " ".join(words) + " " + camera(cameras[0])] + fill
    words[2] = "STARLIST.csv"
    return fill + ([f"next: the identified frames have {len(cameras)} image sizes; alignest "
             "calibrate fits one camera (one --focal-px and --centre) to a star list, so "
             f"calibrate the frames of each size from a star list of their own (the rows of "
             f"{args.out} with those frames):"]
            + [f"next:   {c['image_size'][0]} x {c['image_size'][1]} px (frames "
               f"{_frame_list(c['frames'])}): {camera(c)}" for c in cameras]
            + ["next: each with: " + " ".join(words) + " --focal-px F --centre CX,CY"]
            + fill)


def _camera_comments(cameras: list[dict]) -> list[str]:
    law = "(x = cx + f W1/W3, y = cy + f W2/W3)"
    if len(cameras) == 1:
        c = cameras[0]
        return [f"pinhole camera: --focal-px {c['focal_px']:.6g} --centre "
                f"{c['centre_px'][0]:g},{c['centre_px'][1]:g} {law}"]
    return [f"pinhole camera of the {c['image_size'][0]} x {c['image_size'][1]} px frames "
            f"{_frame_list(c['frames'])}: --focal-px {c['focal_px']:.6g} --centre "
            f"{c['centre_px'][0]:g},{c['centre_px'][1]:g} {law}" for c in cameras]


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..files import check_outputs, staged_paths
    from ..stars.attitude_file import write_attitude_file
    from ..stars.lost_in_space import (
        DEFAULT_MAX_FALSE_POSITIVE,
        _check_mag_limit,
        _check_max_false_positive,
        identify_lost_in_space,
    )
    from ..stars.readers import catalog_spec_path
    from ..stars.starlist import read_starlist, write_starlist
    from .calibrate import STRICT_EXIT

    pmax = (DEFAULT_MAX_FALSE_POSITIVE if args.max_false_positive is None
            else _check_max_false_positive(args.max_false_positive, "--max-false-positive"))
    mag_limit = _check_mag_limit(args.mag_limit, "--mag-limit")
    if args.fov_max_error_deg is not None and args.fov_max_error_deg < 0:
        raise InputError(f"--fov-max-error-deg must be >= 0, got {args.fov_max_error_deg:g}")
    starlist_path = Path(args.starlist)
    frames, sizes, size_source, table_path, times = _frames_and_sizes(args, starlist_path)
    outputs = [("--out", args.out), ("--attitude-out", args.attitude_out)]
    inputs = [("star list", starlist_path), ("frames table", table_path),
              ("--catalog", catalog_spec_path(args.catalog))]
    check_outputs(outputs, inputs=inputs, force=args.force)
    epoch, epoch_source = _epoch(args, times)
    epoch_known = not epoch_source.startswith("J2000.0")
    starlist = read_starlist(starlist_path)
    warnings: list[str] = []
    # the catalog's J2000.0 positions, no proper motion to the date of the images: a star
    # moving 1 arcsec/yr is 20 arcsec off two decades later (said after the solve)
    epoch_warning = [] if epoch_known else [
        "no --epoch and no frame times: the catalog's J2000.0 positions are used, without "
        "proper motion to the date of the observations (a star moving 1 arcsec/yr is off by "
        "20 arcsec after 20 years, and the fit's RMS and error floor grow with it); give "
        "--epoch DATE, the observation date"]
    prefix = "alignest: warning: "

    def notify(message: str) -> None:
        # the database build notice, or the warning that the cache cannot be written
        print(message, file=sys.stderr, flush=True)
        if message.startswith(prefix):
            warnings.append(message[len(prefix):])

    result = identify_lost_in_space(
        starlist, fov_deg=args.fov_deg, fov_max_error_deg=args.fov_max_error_deg,
        image_size=sizes, catalog=args.catalog, epoch=epoch, max_false_positive=pmax,
        mag_limit=mag_limit, frames=frames, image_size_source=size_source, notify=notify)
    solved = result.solved
    if not solved:
        counts: dict[str, int] = {}
        for f in result.frames:
            counts[f.status] = counts.get(f.status, 0) + 1
        summary = ", ".join(f"{n} {s}" for s, n in counts.items())
        first = result.frames[0] if result.frames else None
        raise InputError(
            f"no frame of {starlist_path} was identified ({len(result.frames)} frame(s): "
            f"{summary})" + (f"; frame {first.frame!r}: {first.reason}" if first else ""))
    later = epoch_warning + list(result.notes) + [f"frame {f.frame!r} not identified: {f.reason}"
                                  for f in result.unsolved]
    for message in later:
        print(prefix + message, file=sys.stderr)
    warnings += later
    cameras = result.cameras()
    tag = (f"field {result.fov_deg:g} +- {result.fov_max_error_deg:g} deg, catalog "
           f"{result.database.catalog_name} at epoch {result.epoch:g} ({epoch_source}), "
           f"false-positive probability <= {result.max_false_positive:g}")
    n_id = int(result.starlist.identified.sum())
    head = (f"identified by alignest identify (lost in space, tetra3rs) from "
            f"{starlist_path.name}: {len(solved)} of {len(result.frames)} frames, {n_id} of "
            f"{len(result.starlist)} blips; {tag}")
    labels, mats = result.attitudes()
    written = [Path(args.out)] + ([Path(args.attitude_out)] if args.attitude_out else [])
    with staged_paths(written) as staged:
        write_starlist(staged[0], result.starlist, comments=[head])
        if args.attitude_out:
            write_attitude_file(
                staged[1], labels, mats, form=args.attitude_format, comments=[
                    f"attitudes (inertial -> sensor: x right, y down, z boresight) of the "
                    f"{len(labels)} frames of {Path(args.out).name} identified by alignest "
                    f"identify; {tag}", *_camera_comments(cameras),
                    "a pinhole camera without distortion: a priori attitudes for alignest "
                    "calibrate --attitude estimated"])
    strict = bool(warnings) and args.strict
    if args.json:
        obj = result.to_json()
        obj.update({"starlist": str(starlist_path), "out": str(args.out),
                    "attitude_out": None if args.attitude_out is None else str(
                        args.attitude_out), "epoch_source": epoch_source,
                    "centre_px": cameras[0]["centre_px"] if len(cameras) == 1 else None,
                    "warnings": warnings})
        print(json.dumps(obj, indent=2))
    else:
        print(f"identified {len(solved)} of {len(result.frames)} frames, {n_id} of "
              f"{len(result.starlist)} blips; {tag}")
        if warnings:
            print(f"warnings: {len(warnings)} (on stderr; alignest identify --strict exits "
                  f"with status {STRICT_EXIT})")
        print("\n".join(_table(result)))
        db = result.database
        print(f"database: {db.info()['num_stars']} stars, {db.info()['num_patterns']} "
              f"patterns, {'built' if db.built else 'loaded'} in {db.seconds:.2f} s"
              + (f" ({db.path})" if db.path is not None else " (not cached)"))
        print("\n".join(_next_commands(args, epoch, cameras, epoch_known=epoch_known)))
        print("wrote " + ", ".join(str(p) for p in written))
    if strict:
        print(f"alignest: {len(warnings)} warning(s) and --strict: exit status {STRICT_EXIT}",
              file=sys.stderr)
        return STRICT_EXIT
    return 0
