"""Simulate a JunoCam star list from known parameters and the star catalog.

Reads a configuration (TOML; every key in docs/simulate_swath.md): camera and
readout region, true parameters, attitude of subframe 0, epoch, magnitude limit,
blip noise, seed, duplicate blips in framelet overlaps. Writes

* STARLIST.csv         the star list (star, mag, x, y, sigma, frame, note)
* STARLIST.toml        its settings, found by `alignest calibrate STARLIST.csv`
* STARLIST.truth.json  the truth: parameters, R0, blips without noise

The three are written all or nothing. None may be the configuration itself
(``simulate-swath red.toml --out red.csv`` would write its settings over
``red.toml``: refused), and an existing one is replaced only with ``--force``. A
missing directory of ``--out`` is created, as ``alignest calibrate --out`` creates
its directory (the examples write under ``runs/sim/``).
It also prints the ``alignest compare`` command that puts a calibration of the
star list beside that truth.

Example (three filters of one image, the calibration of one, compared with its
truth, then the joint calibration of the three)::

    alignest simulate-swath scenarios/junocam/swaths/red.toml --out runs/sim/red.csv
    alignest simulate-swath scenarios/junocam/swaths/green.toml --out runs/sim/green.csv
    alignest simulate-swath scenarios/junocam/swaths/blue.toml --out runs/sim/blue.csv
    alignest calibrate runs/sim/red.csv --model junocam --out runs/sim/red-fit
    alignest compare runs/sim/red-fit/calibration.json runs/sim/red.truth.json
    alignest calibrate runs/sim/red.csv runs/sim/green.csv runs/sim/blue.csv --model junocam
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "simulate-swath"
HELP = "simulate a JunoCam star list (and its settings and truth) from a configuration"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG.toml", help="simulation configuration (TOML)")
    p.add_argument("--out", required=True, type=Path, metavar="STARLIST.csv",
                   help="star list to write; STARLIST.toml and STARLIST.truth.json beside it "
                        "(a missing directory is created)")
    p.add_argument("--force", action="store_true",
                   help="replace existing output files (never the configuration)")
    p.add_argument("--seed", type=int, default=None,
                   help="noise seed (default: the configuration's [noise] seed)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from ..calibration.junocam_simulate import load_swath_config, write_simulated_swath
    from ..errors import InputError

    sim = load_swath_config(args.config)
    if args.seed is not None:
        if args.seed < 0:
            raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
        sim = replace(sim, seed=int(args.seed))
    csv_path, toml_path, truth_path = write_simulated_swath(sim, args.out, force=args.force)
    import json

    truth = json.loads(truth_path.read_text())
    print(f"{csv_path}: {truth['n_blips']} blips of {truth['n_stars']} stars "
          f"(readout start line {sim.config.readout_start_line:g}, noise "
          f"{sim.noise_px:g} px, seed {sim.seed})")
    print(f"wrote {csv_path}, {toml_path}, {truth_path}")
    print(compare_hint(csv_path, truth_path, "--model junocam"))
    return 0


def compare_hint(starlist: Path, truth: Path, flags: str) -> str:
    """The commands that calibrate a simulated star list and compare the result with its
    truth (``alignest calibrate`` writes to ``runs/STARLIST-NAME/`` by default)."""
    out = Path("runs") / Path(starlist).stem
    return (f"calibrate it and compare with the truth: alignest calibrate {starlist} {flags} "
            f"&& alignest compare {out / 'calibration.json'} {truth}")
