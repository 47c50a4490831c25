r"""Calibrate an instrument model from a star list.

Fits the model's parameters to the measured blips of a star list (one schema for
every model: ``star, x, y[, sigma, frame, note]``, see docs/catalogs.md) and
writes ``DIR/calibration.json``, ``DIR/residuals.csv``, ``DIR/residuals.png``
(residual vectors over the swath) and ``DIR/report.txt``; without ``--out``,
``DIR`` is ``runs/STARLIST-NAME/``.

Examples (Eichstaedt 2016, Appendix A, with true catalogue positions; the
paper's run A.1 holds p7 at 600, its A.4 frees K2 as well; ``--replica-paper``
is the paper's own setup, its two defects included)::

    alignest calibrate scenarios/junocam/JNCE_2014038_00R117_V01.csv --model junocam
    alignest calibrate scenarios/junocam/JNCE_2014038_00R117_V01.csv --model junocam \
        --fix p7=600 --out runs/appendix-a1
    alignest calibrate scenarios/junocam/JNCE_2014038_00R117_V01.csv --model junocam \
        --free K2 --out runs/appendix-a4
    alignest calibrate scenarios/junocam/JNCE_2014038_00R117_V01.csv --model junocam \
        --replica-paper --fix p7=600 --out runs/appendix-a1-replica

JunoCam: p1-p7 and K1 are estimated; K2 is held at its start value unless
``--free K2``: the settings' ``[initial] K2``, 0 unless the settings give one
(the settings ``simulate-swath`` writes give the true K2). The settings are
``--config FILE.toml`` or the TOML file beside the star list, with the star
list's name (docs/junocam_calibration.md).

Several swaths at once (JunoCam: per-swath attitude and spin, shared
intrinsics; docs/junocam_calibration.md, "Several swaths"), here the three
simulated by the examples of ``alignest simulate-swath --help``::

    alignest calibrate runs/sim/red.csv runs/sim/green.csv runs/sim/blue.csv \
        --model junocam
    alignest calibrate runs/sim/red.csv runs/sim/green.csv runs/sim/blue.csv \
        --model junocam --kalman --out runs/sim/rgb-kalman
    alignest calibrate runs/sim/red.csv runs/sim/green.csv runs/sim/blue.csv \
        --model junocam --export spice,sip --out runs/sim/rgb-exports
    alignest calibrate runs/sim/red.csv runs/sim/green.csv --model junocam \
        --config runs/sim/red.toml --config runs/sim/green.toml --out runs/sim/rg

A framing sensor (star tracker) of the Shuster & Lopes kind, many frames in one
star list (docs/star_tracker_calibration.md): x, y in pixels with the focal
length and the boresight pixel given; the attitude of each frame known from a
file, or estimated from its stars::

    alignest simulate-starlist scenarios/star_tracker/example.toml \
        --out runs/example/st.csv --attitude-out runs/example/st_attitude.csv
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 --epoch 2025-01-01 \
        --attitude known --attitude-file runs/example/st_attitude.csv \
        --focal-px 5807.6 --centre 1023.5,1023.5 --out runs/st-known
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 --epoch 2025-01-01 \
        --attitude estimated --focal-px 5807.6 --centre 1023.5,1023.5 \
        --out runs/st-estimated
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 --epoch 2025-01-01 \
        --attitude estimated --kalman --focal-px 5807.6 --centre 1023.5,1023.5 \
        --out runs/st-kalman
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 --epoch 2025-01-01 \
        --attitude-file runs/example/st_attitude.csv --focal-px 5807.6 \
        --centre 1023.5,1023.5 --export sip --detector-size 2048,2048 --out runs/st-sip

A camera from its star images, in one run (docs/images.md): extract -> identify
(lost in space) -> calibrate -> re-identify through the fitted camera -> calibrate;
each stage's files are kept in DIR::

    alignest calibrate ../shared/data/esa_tetra3/*.tiff --model focal-plane --fov-deg 11.4 \
        --order 3 --epoch 2019-07-29 --out runs/esa-camera
    alignest calibrate ../shared/data/esa_tetra3/*.tiff --model focal-plane --fov-deg 11.4 \
        --distortion brown-conrady --fix k3=0 --epoch 2019-07-29 --export opencv \
        --out runs/esa-camera-cv

Exports (docs/exports.md): ``--export spice`` (junocam: DIR/junocam.ti; several
star lists: one file, one block per filter), ``--export sip`` (DIR/sip.hdr and
DIR/sip.txt, junocam and focal-plane; several star lists: DIR/sip_sK.hdr and
DIR/sip_sK.txt per swath K).

Outputs are written all or nothing (docs/reliability.md): every file goes to a
staging directory inside DIR and is renamed into place once all are written, so a
failed write (disk full, ``ulimit -f``) leaves DIR as it was. A DIR that holds
another calibration's outputs is refused before the fit unless ``--force``; no
output ever replaces an input (a star list, settings or attitude file in DIR).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..calibration import (
    MODELS,
    CalibrationRequest,
    add_model_arguments,
    model_module,
    model_options,
    parse_fix,
)
from ..calibration import exports as _exports
from ..calibration import image_pipeline_cli as _images
from ..errors import InputError

NAME = "calibrate"
HELP = "calibrate an instrument model (junocam, focal-plane) from a star list"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("starlist", metavar="STARLIST.csv|IMAGE", nargs="+",
                   help="star list (CSV); --model junocam takes several, one swath each, "
                        "calibrated jointly; or images (.fits .fit .fts .tif .tiff .png .jpg "
                        ".jpeg, any case) with --model focal-plane --fov-deg F: extracted, "
                        "identified and calibrated in one run (docs/images.md)")
    p.add_argument("--model", required=True, choices=sorted(MODELS),
                   help="instrument model")
    p.add_argument("--config", metavar="FILE.toml", type=Path, action="append",
                   help="model settings (default: the .toml file beside the star list); "
                        "with several star lists give it once per list, in order")
    p.add_argument("--catalog", default="hipparcos", metavar="SPEC",
                   help="hipparcos (default) | bsc5:PATH | csv:PATH")
    p.add_argument("--epoch", metavar="DATE", help="observation epoch (date or Julian year)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                   help="hold a parameter fixed (repeatable), e.g. --fix p7=600")
    p.add_argument("--free", action="append", default=[], metavar="NAME",
                   help="also estimate a parameter (repeatable or comma-separated), e.g. "
                        "--free K2 (junocam), --free ppx,ppy (focal-plane brown-conrady: the "
                        "principal point, held at --centre by default)")
    p.add_argument("--replica-paper", action="store_true",
                   help="reproduce the paper's own setup, its catalogue and B1 defects "
                        "included (needs [replica] in the settings)")
    p.add_argument("--reject-k", type=float, default=3.0, metavar="K",
                   help="reject the worst star while its error exceeds K x RMS (default 3)")
    p.add_argument("--no-reject", action="store_true", help="no outlier rejection")
    p.add_argument("--seam-margin", type=float, metavar="PX",
                   help="blips this close to a framelet seam also try the neighbouring "
                        "subframe (default from the settings, 4 px)")
    p.add_argument("--match-radius", type=float, metavar="R",
                   help="match radius for unidentified blips: junocam px (default from the "
                        "settings, 8 px); focal-plane in the star list's units, px with "
                        "--focal-px, else focal-plane units (default off: no identification)")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="output directory (default runs/STARLIST-NAME/)")
    p.add_argument("--force", action="store_true",
                   help="replace the outputs of an earlier calibration in DIR")
    p.add_argument("--json", action="store_true", help="print calibration.json to stdout")
    p.add_argument("--calibration", type=Path, metavar="FILE.json",
                   help="hold every global parameter at its value in an earlier "
                        "calibration.json (apply a calibration to new frames); --fix wins")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when the calibration has any warning (the outputs "
                        "are written all the same)")
    _exports.add_arguments(p.add_argument_group("exports"))
    add_model_arguments(p)
    _images.add_arguments(p.add_argument_group("images (with --model focal-plane)"))


def _free_names(args: argparse.Namespace) -> tuple[str, ...]:
    free: list[str] = []
    for name in args.free:
        free += [n.strip() for n in str(name).split(",") if n.strip()]
    return tuple(free)


def _inputs(args: argparse.Namespace, starlists: list, configs: list) -> list:
    """Every file the calibration reads, labelled: star lists, settings (given or the
    .toml beside a star list), the catalog file and every file-valued option (the
    attitude file...). No output may replace one of them."""
    items: list = [("star list", Path(s)) for s in starlists]
    items += [("--config", Path(c)) for c in configs]
    items += [("settings file", Path(s).with_suffix(".toml")) for s in starlists
              if Path(s).with_suffix(".toml").is_file()]
    from ..stars.readers import catalog_spec_path

    catalog = catalog_spec_path(args.catalog)
    if catalog is not None:
        items.append(("--catalog", catalog))
    for dest, value in sorted(vars(args).items()):
        if dest in ("out", "starlist", "config") or dest.startswith("_"):
            continue
        for v in value if isinstance(value, list | tuple) else [value]:
            if isinstance(v, str | Path) and v and len(str(v)) < 4096 and Path(v).is_file():
                items.append((f"--{dest.replace('_', '-')}", Path(v)))
    return items


def _output_directory(model, out: Path, args: argparse.Namespace, starlists: list,
                      configs: list):
    """The calibration's output directory, checked before the fit."""
    from ..files import OutputDirectory

    od = OutputDirectory(out, what="calibration", markers=getattr(model, "OUTPUT_FILES", ()),
                         inputs=_inputs(args, starlists, configs), force=args.force)
    od.check()
    return od


def _write(model, result, od, args: argparse.Namespace, kinds: list) -> list:
    """Every output of the calibration, all or nothing; the final paths."""
    with od as stage:
        staged = model.write_outputs(result, stage)
        staged += _exports.write_exports(args.model, result, stage, args, kinds)
    return [od.final(p) for p in staged]


#: exit status of ``--strict`` when a calibration has warnings
STRICT_EXIT = 3


def _finish(model, result, written: list, args: argparse.Namespace) -> int:
    warnings = list(model.warnings(result))
    for message in getattr(model, "notes", lambda r: [])(result):
        print(f"alignest: note: {message}", file=sys.stderr)
    for message in warnings:
        print(f"alignest: warning: {message}", file=sys.stderr)
    if args.json:
        from ..calibration.json_text import dumps_indented

        print(dumps_indented(result.to_json()))
    else:
        print(model.format_report(result))
        print()
        print("wrote " + ", ".join(str(p) for p in written))
    if warnings and args.strict:
        print(f"alignest: {len(warnings)} warning(s) and --strict: exit status {STRICT_EXIT}",
              file=sys.stderr)
        return STRICT_EXIT
    return 0


def run(args: argparse.Namespace) -> int:
    import numpy as np

    if not np.isfinite(args.reject_k) or args.reject_k <= 0:
        raise InputError(f"--reject-k must be a positive number, got {args.reject_k}")
    if _images.image_paths(args.starlist):
        return _images.run_images(args)
    _images.refuse_image_options(args)
    starlists, configs = list(args.starlist), list(args.config or [])
    if len(starlists) > 1 or len(configs) > 1:
        return _run_several(args, starlists, configs)
    args.starlist, args.config = starlists[0], (configs[0] if configs else None)
    request = CalibrationRequest(
        starlist=Path(args.starlist), config=args.config, catalog=args.catalog,
        epoch=args.epoch, fix=parse_fix(args.fix), free=_free_names(args),
        replica_paper=args.replica_paper, reject_k=None if args.no_reject else args.reject_k,
        seam_margin_px=args.seam_margin, match_radius_px=args.match_radius,
        options=model_options(args, args.model), calibration=args.calibration)
    kinds = _exports.check_exports(args.model, args, request.options)
    model = model_module(args.model)
    out = args.out if args.out is not None else Path("runs") / Path(args.starlist).stem
    od = _output_directory(model, out, args, starlists, configs)
    result = model.calibrate_request(request)
    return _finish(model, result, _write(model, result, od, args, kinds), args)


def _run_several(args: argparse.Namespace, starlists: list[str], configs: list[Path]) -> int:
    """Several star lists: one joint calibration (models with ``calibrate_requests``)."""
    model = model_module(args.model)
    if not hasattr(model, "calibrate_requests"):
        raise InputError(f"--model {args.model} calibrates one star list at a time, got "
                         f"{len(starlists)}")
    if configs and len(configs) != len(starlists):
        raise InputError(f"--config given {len(configs)} times for {len(starlists)} star "
                         "lists: give it once per star list (in order) or not at all (each "
                         "list's settings are then the .toml file beside it)")
    options = model_options(args, args.model)
    kinds = _exports.check_exports(args.model, args, options, starlists=starlists)
    fix = parse_fix(args.fix)
    requests = [CalibrationRequest(
        starlist=Path(sl), config=configs[k] if configs else None, catalog=args.catalog,
        epoch=args.epoch, fix=fix, free=_free_names(args), replica_paper=args.replica_paper,
        reject_k=None if args.no_reject else args.reject_k, seam_margin_px=args.seam_margin,
        match_radius_px=args.match_radius, options=options, calibration=args.calibration)
        for k, sl in enumerate(starlists)]
    if kinds and hasattr(model, "request_settings"):
        _exports.check_joint_exports(args.model, kinds, args, [
            (str(r.starlist), st.config)
            for r, st in zip(requests, model.request_settings(requests), strict=True)])
    out = args.out if args.out is not None else \
        Path("runs") / "+".join(Path(s).stem for s in starlists)
    od = _output_directory(model, out, args, starlists, configs)
    result = model.calibrate_requests(requests)
    return _finish(model, result, _write(model, result, od, args, kinds), args)
