r"""Compare a calibration with the truth of the simulated star list it was fitted to.

Prints every parameter the calibration (``calibration.json`` of ``alignest
calibrate``) and the truth (``STARLIST.truth.json`` of ``alignest
simulate-starlist`` or ``simulate-swath``) both have: value, truth, difference,
1-sigma and z = difference / sigma; then chi2 of the estimated parameters' z
(with the fit's correlations), its degrees of freedom and p-value, and whether
the calibration is consistent with the truth (p >= 0.01).

JunoCam's p1, p2, p3 are relative to the calibration's own three-star start B1;
the truth's are mapped to that B1 before they are compared, and the angle
between the calibrated and the true R0 is printed too. A joint calibration of
several swaths takes one truth file per swath (matched by star list).
Focal-plane sensors: each frame's calibrated attitude is compared with the true
one as well (a frame beyond 5 sigma about a sensor axis makes the calibration
differ, naming the frame), and the calibrated camera with the true one in pixels
over the detector. A calibration run with another --focal-px or --centre than the
simulation is compared with the truth written in its own terms (the parameters of
its model that reproduce the true camera). A truth file of another star list than
the one calibrated (by its rows when the truth's star list is found beside it,
else by file name) is warned about. ``--json`` prints ``{"parameters": {NAME:
{"value", "truth", "difference", "sigma", "z", ...}}, "chi2", "dof", "p_value",
...}`` (docs/star_tracker_calibration.md, "Comparing with the truth").

Examples (after the examples of ``alignest simulate-starlist --help`` and
``alignest simulate-swath --help``)::

    alignest compare runs/st-known/calibration.json runs/example/st.truth.json
    alignest compare runs/sim/red-fit/calibration.json runs/sim/red.truth.json --json
    alignest compare runs/sim/rgb-kalman/calibration.json runs/sim/red.truth.json \
        runs/sim/green.truth.json runs/sim/blue.truth.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "compare"
HELP = "compare a calibration (calibration.json) with the truth of its simulated star list"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("calibration", metavar="CALIBRATION.json", type=Path,
                   help="calibration.json written by alignest calibrate")
    p.add_argument("truth", metavar="TRUTH.json", type=Path, nargs="+",
                   help="truth file written by alignest simulate-starlist or simulate-swath "
                        "(a joint JunoCam calibration: one per swath)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from ..calibration.truth_comparison import compare_files

    result = compare_files(args.calibration, args.truth)
    for warning in result.warnings:
        print(f"alignest: warning: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        print(result.format(str(args.calibration), ", ".join(str(t) for t in args.truth)))
    return 0
