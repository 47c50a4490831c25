r"""Simulate the star list of a framing sensor (star tracker) from known parameters.

Reads a scenario file (schema in docs/star_tracker_calibration.md): the sensor
(field, magnitude limit, noise, distortion order, optional pixel scale), the
truth (alignment correction and distortion coefficients) and the frames (given
or random pointings). Every catalog star brighter than the magnitude limit that
falls in the field is measured through the exact Shuster & Lopes model, with
Gaussian noise. Writes the star list (``frame, star, mag, x, y, sigma``), the
truth beside it (``STARLIST.truth.json``) and, with ``--attitude-out``, each
frame's a priori attitude (inertial -> sensor) in the attitude-file format of
``alignest calibrate --attitude-file``.

The files are written all or nothing; none may be the scenario (or the catalog
file) or another of the outputs, and an existing one is replaced only with
``--force``. A missing directory of an output is created, as ``alignest calibrate
--out`` creates its directory (the example writes under ``runs/example/``, not into
the working directory). A write error (permission, disk full) is one line naming
the file.

Example (the worked example of docs/star_tracker_calibration.md: a 2048 x 2048 px
detector, focal length 5807.6 px, boresight at pixel 1023.5, 1023.5)::

    alignest simulate-starlist scenarios/star_tracker/example.toml \
        --out runs/example/st.csv --attitude-out runs/example/st_attitude.csv
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 --epoch 2025-01-01 \
        --attitude known --attitude-file runs/example/st_attitude.csv \
        --focal-px 5807.6 --centre 1023.5,1023.5 --out runs/st-known
    alignest compare runs/st-known/calibration.json runs/example/st.truth.json

It prints the ``alignest compare`` command that puts a calibration of the star list
beside the truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .simulate_swath import compare_hint

NAME = "simulate-starlist"
HELP = "simulate a framing sensor's star list (and its attitude file) from a scenario"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO.toml", help="star-list scenario file")
    p.add_argument("--out", required=True, type=Path, metavar="STARLIST.csv",
                   help="star list to write (a missing directory is created)")
    p.add_argument("--attitude-out", type=Path, metavar="FILE",
                   help="also write each frame's a priori attitude (inertial -> sensor)")
    p.add_argument("--attitude-format", choices=("quaternion", "matrix"), default="quaternion",
                   help="attitude file columns: frame, q1..q4 (scalar last; default) or "
                        "frame, m11..m33")
    p.add_argument("--truth-out", type=Path, metavar="FILE",
                   help="truth file (default: STARLIST.truth.json beside --out)")
    p.add_argument("--force", action="store_true",
                   help="replace existing output files (never the scenario)")
    p.add_argument("--seed", type=int, metavar="S", help="override [scenario] seed")
    p.add_argument("--catalog", metavar="SPEC",
                   help="override [observation] catalog (hipparcos | bsc5:PATH | csv:PATH)")
    p.add_argument("--unidentified", action="store_true",
                   help="leave the star column empty: blips as a star extractor writes them "
                        "(input for alignest identify); the truth file keeps each row's star "
                        "as 'stars'")
    p.add_argument("--json", action="store_true", help="print the truth to stdout")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..errors import InputError
    from ..files import check_outputs, staged_paths
    from ..simulation.star_tracker import load_starlist_scenario, simulate_starlist
    from ..stars.attitude_file import write_attitude_file
    from ..stars.readers import catalog_spec_path
    from ..stars.starlist import write_starlist

    scen = load_starlist_scenario(args.scenario)
    if args.seed is not None:
        if args.seed < 0:
            raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
        scen = replace(scen, seed=int(args.seed))
    out = Path(args.out)
    truth_path = Path(args.truth_out) if args.truth_out is not None else out.with_suffix(
        ".truth.json")
    outputs = [("--out", out), ("--attitude-out", args.attitude_out),
               ("--truth-out" if args.truth_out is not None else "truth file (beside --out)",
                truth_path)]
    inputs = [("scenario", Path(args.scenario))]
    inputs.append(("catalog", catalog_spec_path(
        args.catalog if args.catalog is not None else scen.catalog)))
    check_outputs(outputs, inputs, force=args.force, create_parents=True)
    sim = simulate_starlist(scen, catalog=args.catalog)
    head = (f"simulated by alignest simulate-starlist from {scen.source} (scenario "
            f"{scen.name!r}, seed {scen.seed}); catalog {sim.catalog_name} at epoch "
            f"{sim.epoch:.4f}; units {sim.units}; truth in {truth_path.name}")
    truth = sim.truth_json()
    truth["starlist"] = str(out)
    starlist = sim.starlist
    if args.unidentified:  # the identities stay in the truth, row by row
        truth["stars"] = [str(s) for s in starlist.star]
        starlist = starlist.with_stars([""] * len(starlist))
        head += "; star column left empty (--unidentified)"
    written = [out] + ([Path(args.attitude_out)] if args.attitude_out is not None else []) \
        + [truth_path]
    if args.attitude_out is not None:
        truth["attitude_file"] = str(args.attitude_out)
    with staged_paths(written) as temps:
        write_starlist(temps[0], starlist, comments=[head])
        if args.attitude_out is not None:
            write_attitude_file(
                temps[1], sim.labels, sim.apriori, form=args.attitude_format,
                comments=[f"a priori attitudes (inertial -> sensor) of {out.name}, "
                          f"simulated by alignest simulate-starlist; "
                          + ("frame, q1, q2, q3, q4 (unit quaternion, scalar last)"
                             if args.attitude_format == "quaternion" else
                             "frame, m11 .. m33 (rotation matrix, row by row)")])
        temps[-1].write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(truth, indent=2))
    else:
        n = len(sim.starlist)
        print(f"{scen.name}: {len(sim.labels)} frames, {n} stars ({n / len(sim.labels):.1f} per "
              f"frame), noise {sim.sigma:.4g} {sim.units} per axis"
              + (f", {sim.redraws} pointing(s) redrawn" if sim.redraws else ""))
        print("wrote " + ", ".join(str(p) for p in written))
        if args.unidentified:
            size = (f" --image-size {scen.detector_px[0]},{scen.detector_px[1]}"
                    if scen.detector_px is not None else "")
            print(f"identify its stars: alignest identify {out} --fov-deg {scen.fov_deg:g}"
                  f"{size} --epoch {float(sim.epoch):.6f} --out "
                  f"{out.with_name(out.stem + '_identified.csv')}")
        else:
            print(compare_hint(out, Path(truth_path), _calibrate_flags(scen, sim, args)))
    return 0


def _calibrate_flags(scen, sim, args: argparse.Namespace) -> str:
    """The ``alignest calibrate`` flags of the simulated sensor: model, order, epoch
    (Julian year), attitude, pixel geometry."""
    if scen.distortion_model == "brown-conrady":  # its terms are fixed: no --order
        model = "--distortion brown-conrady"
        if any(float(scen.distortion.get(n, 0.0)) != 0.0 for n in ("ppx", "ppy")):
            model += " --free ppx,ppy"  # the truth's principal point is off --centre
    else:
        model = f"--order {scen.order}"
    flags = f"--model focal-plane {model} --epoch {float(sim.epoch):.6f}"
    if args.attitude_out is not None:
        flags += f" --attitude known --attitude-file {args.attitude_out}"
    else:
        flags += " --attitude estimated"
    if scen.focal_px is not None and scen.centre_px is not None:
        flags += (f" --focal-px {scen.focal_px:g} --centre {scen.centre_px[0]:g},"
                  f"{scen.centre_px[1]:g}")
        if scen.detector_px is not None:
            flags += f" --detector-size {scen.detector_px[0]},{scen.detector_px[1]}"
    return flags
