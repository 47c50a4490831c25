"""Which alignment and distortion combinations one frame of stars can determine.

Builds the Shuster & Lopes focal-plane sensor (rotation theta plus polynomial
distortion of the given order, misalign-then-distort, eq 29), draws the stars of
one frame uniformly in angle over a square field, linearises at the truth
(identity attitude, zero distortion) and reports rank, scaled condition number,
per-parameter sigma and variance inflation, correlations and the null-space
combinations in parameter names.

Example (the paper's geometry)::

    alignest observability --order 2 --constraints full --fov-deg 20 --stars 50 \\
        --noise-deg 1 --seed 0

``--constraints`` takes one name or a comma-separated list (each set is reported
in turn; with ``--json`` and several sets the output is ``{"sets": {NAME: ...}}``).
"""

from __future__ import annotations

import argparse
import json
import math

from ..errors import InputError

NAME = "observability"
HELP = "observability report (rank, null space, sigmas) of a focal-plane sensor"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--order", type=int, default=2, help="polynomial distortion order (0-9)")
    p.add_argument("--constraints", default="full",
                   help="constraint set(s): full, shuster-lopes, alternative, ... "
                        "(comma-separated for several)")
    p.add_argument("--fov-deg", type=float, default=20.0,
                   help="full width of the square field, degrees")
    p.add_argument("--stars", type=int, default=50, help="stars in the frame")
    p.add_argument("--noise-deg", type=float, default=1.0,
                   help="1-sigma measurement noise per axis, degrees")
    p.add_argument("--seed", type=int, default=0, help="random seed of the star positions")
    p.add_argument("--distribution", default="uniform-angle",
                   choices=["uniform-angle", "uniform-focal-plane"],
                   help="star distribution in the field")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def check_arguments(args: argparse.Namespace) -> None:
    """Check the numeric flags, naming the flag in the error (not the Python argument).

    Raises
    ------
    InputError
        ``--order`` not in 0-9, ``--fov-deg`` not finite in (0, 180) degrees,
        ``--noise-deg`` not finite and > 0 (degrees), ``--stars`` below 1.
    """
    from .._validation import check_fov_deg, check_order
    from ..geometry.monomials import MAX_ORDER

    check_order(args.order, "--order", maximum=MAX_ORDER)
    check_fov_deg(args.fov_deg, "--fov-deg")
    if not math.isfinite(args.noise_deg) or args.noise_deg <= 0:
        raise InputError(f"--noise-deg must be finite and > 0 (degrees), got {args.noise_deg!r}")
    if args.stars < 1:
        raise InputError(f"--stars must be >= 1, got {args.stars}")


def run(args: argparse.Namespace) -> int:
    from ..instruments.shuster_lopes import focal_plane_observability

    sets = [s.strip() for s in str(args.constraints).split(",") if s.strip()]
    if not sets:
        raise InputError("--constraints needs at least one constraint-set name")
    check_arguments(args)
    reports = {}
    for name in sets:
        reports[name] = focal_plane_observability(
            args.order, name, fov_deg=args.fov_deg, stars=args.stars,
            noise_deg=args.noise_deg, seed=args.seed, distribution=args.distribution)
    if args.json:
        if len(reports) == 1:
            print(json.dumps(next(iter(reports.values())).to_json(), indent=2))
        else:
            print(json.dumps({"sets": {k: r.to_json() for k, r in reports.items()}}, indent=2))
        return 0
    head = (f"order {args.order}, {args.fov_deg:g}-degree field, {args.stars} stars "
            f"({args.distribution}), noise {args.noise_deg:g} deg/axis, seed {args.seed}")
    for name, rep in reports.items():
        print(rep.format(title=f"== constraint set '{name}': {head}"))
        print()
    return 0
