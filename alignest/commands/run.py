"""Run a Monte Carlo scenario: every method on the same simulated data, with predictions.

Reads a scenario file (TOML, schema in ``docs/scenarios.md``), simulates its
experiments from per-experiment random streams, runs every ``[[method]]`` on
them, propagates each method's covariance analytically, and writes to DIR
(default ``runs/NAME``):

* ``summary.json``: sample std (ddof = 1), mean and predicted std of every
  parameter and ``[output]`` quantity, per method and frame;
* ``estimates.npz``: every experiment's estimate, key ``"METHOD:QUANTITY"``,
  shape (experiments, frames);
* the figures (PNG and PDF), ``run.json`` (execution details) and
  ``scenario.toml`` (the scenario as run).

Results are bit-identical whether run serially, with ``--workers N`` or on
dask (``--scheduler local`` or a scheduler address; needs
``pip install "alignest[dask]"``), and a run interrupted (even killed) is
completed with ``--resume``. Ctrl-C and SIGTERM stop the run keeping every finished
chunk; the worker processes end with the main process, however it ends. A run too
large for the machine's memory or disk is refused before it starts, naming the
estimate and the limit; a long one says how long it will take. Example (the Shuster
& Lopes 1994 figures)::

    alignest run scenarios/shuster_lopes_1994.toml --experiments 2000 --workers 2
"""

from __future__ import annotations

import argparse
import json
import sys

NAME = "run"
HELP = "run a Monte Carlo scenario (TOML) and write summary.json, estimates.npz, figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario file (.toml)")
    p.add_argument("--experiments", type=int, default=None,
                   help="number of experiments (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, help="root seed (default: the scenario's)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None,
                    help="worker processes (default: run in this process)")
    ex.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="'local' (start a dask LocalCluster) or a dask scheduler address")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default: runs/NAME)")
    p.add_argument("--resume", action="store_true",
                   help="complete an interrupted run in DIR (same results as uninterrupted)")
    p.add_argument("--force", action="store_true",
                   help="overwrite the outputs of an earlier run in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when the run has any warning (updates that hit "
                        "the iteration limit); the outputs are written all the same")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..simulation.montecarlo import MANIFEST, default_output_dir, run_scenario
    from ..simulation.scenario import load_scenario

    scen = load_scenario(args.scenario).with_overrides(experiments=args.experiments,
                                                       seed=args.seed)
    try:
        res = run_scenario(scen, args.out, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, force=args.force, quiet=args.quiet)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the finished chunks are on disk
        out = args.out if args.out is not None else default_output_dir(scen)
        if (Path(out) / MANIFEST).exists():
            print(f"alignest: the finished chunks are kept in {out}; the same command with "
                  "--resume completes the run", file=sys.stderr)
        raise
    if args.json:
        print(json.dumps(res.summary, indent=2))
        return _warn(res.summary, args)
    info = res.info
    if res.computed_chunks == 0 and args.resume:
        print(f"{res.out}: run already complete ({scen.experiments} experiments)")
        return _warn(res.summary, args)
    rate = info.get("experiments_per_second")
    print(f"{scen.name}: {scen.experiments} experiments x {scen.frames} frames, "
          f"{len(scen.methods)} methods, seed {scen.seed} ({info.get('executor')}"
          + (f", {rate:.0f} experiments/s" if rate else "") + ")")
    last = scen.frames - 1
    names = [q for q in scen.output.quantities] or list(
        next(iter(res.summary["methods"].values()))["std"])[:3]
    units = res.summary["units"]
    print(f"sample std at frame {scen.frames}, Monte Carlo (predicted):")
    for m, r in res.summary["methods"].items():
        cells = [f"{q} {r['std'][q][last]:.4g} ({r['predicted_std'][q][last]:.4g})"
                 for q in names]
        print(f"  {m}: " + ", ".join(cells))
    print("  units: " + "; ".join(f"{q} {units[q]}" for q in names))
    print(f"wrote {res.out}/summary.json, estimates.npz and "
          f"{len(info.get('figures', [])) // 2} figures (PNG and PDF)")
    return _warn(res.summary, args)


def run_warnings(summary: dict) -> list[str]:
    """The warnings of a run: per method, the updates (experiment x frame) that hit the
    iteration limit (``summary.json``: ``methods.METHOD.not_converged``)."""
    total = int(summary.get("experiments", 0)) * int(summary.get("frames", 0))
    out = []
    for name, r in summary.get("methods", {}).items():
        n = int(r.get("not_converged", 0))
        if n:
            out.append(f"method {name!r}: {n} of {total} updates (experiment x frame) hit the "
                       "iteration limit without converging; their estimates are in the "
                       "statistics (summary.json: not_converged)")
    return out


def _warn(summary: dict, args: argparse.Namespace) -> int:
    """Print the warnings (``alignest: warning: ...``); the exit status (3 with --strict)."""
    warnings = run_warnings(summary)
    for w in warnings:
        print(f"alignest: warning: {w}", file=sys.stderr)
    if warnings and getattr(args, "strict", False):
        print(f"alignest: {len(warnings)} warning(s) and --strict: exit status 3",
              file=sys.stderr)
        return 3
    return 0
