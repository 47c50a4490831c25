r"""Run a Monte Carlo scenario: every method on the same simulated data, with predictions.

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
estimate and the limit; a long one says how long it will take.

The run prints the sample std against the prediction at the last frame, where
the figures are and a one-line verdict for each figure: for a paper's scenario
(``alignest reproduce``'s targets) whether the paper's statements about that
figure hold, and for every scenario how far the Monte Carlo is from the analytic
prediction.

Examples (the Shuster & Lopes 1994 figures: 2000 experiments, the scenario's
size, one worker per core; then the paper's own 10 experiments)::

    alignest run scenarios/shuster_lopes_1994.toml --workers auto
    alignest run scenarios/shuster_lopes_1994.toml --experiments 10 \
        --out runs/shuster-lopes-1994-paper-size
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .options import workers_type

NAME = "run"
HELP = "run a Monte Carlo scenario (TOML) and write summary.json, estimates.npz, figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario file (.toml)")
    p.add_argument("--experiments", type=int, default=None,
                   help="number of experiments (default: the scenario's)")
    p.add_argument("--seed", type=int, default=None, help="root seed (default: the scenario's)")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=workers_type, default=None, metavar="N|auto",
                    help="worker processes; auto: one per core (default: run in this "
                         "process)")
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
          + (f", {rate:.3g} experiments/s" if rate else "") + ")")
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
    for line in figure_verdicts(res.summary, scen, res.out):
        print(line)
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


def _sampling_error(n: int) -> float:
    """Relative standard error of a sample std from ``n`` Gaussian draws, 1/sqrt(2(n-1))."""
    return 1.0 / math.sqrt(2.0 * max(n - 1, 1))


def _prediction_deviation(summary: dict, methods, quantities) -> float:
    """Largest |Monte Carlo std / predicted std - 1| over the methods, quantities and
    frames given (where the prediction is non-zero)."""
    worst = 0.0
    for m in methods:
        res = summary["methods"][m]
        for q in quantities:
            for s, p in zip(res["std"][q], res["predicted_std"][q], strict=True):
                if p > 0:
                    worst = max(worst, abs(s / p - 1.0))
    return worst


def figure_verdicts(summary: dict, scenario, out) -> list[str]:
    """Where each figure is and a one-line verdict on it.

    For a scenario that is a paper's (its name is a target of ``alignest reproduce``,
    :data:`alignest.commands.reproduce.TARGETS`), the verdict counts the paper's
    statements about that figure that the run supports (the figure's title starts
    with the statement's figure, "Figure 1"); for every figure it gives the largest
    relative deviation of the Monte Carlo std from the analytic prediction, beside
    the sampling error of a std at the run's size, 1/sqrt(2(N-1)).

    Returns
    -------
    list of str
        A heading and one line per figure.
    """
    from ..plots import figure_specs
    from .reproduce import TARGETS

    n = int(summary["experiments"])
    err = _sampling_error(n)
    target = TARGETS.get(scenario.name)
    claims = []
    if target is not None:
        try:
            claims = target.claims(summary)
        except (KeyError, IndexError, ZeroDivisionError):  # a changed copy of the scenario
            claims = []
    lines = [f"figures in {out}/ (PNG and PDF), each with its verdict:"]
    for spec in figure_specs(scenario):
        methods = list(spec.methods) or list(summary["methods"])
        dev = _prediction_deviation(summary, methods, spec.quantities)
        pred = (f"Monte Carlo within {100 * dev:.1f} % of the prediction (sampling error "
                f"{100 * err:.1f} %)")
        if dev > 4 * err:
            pred = (f"Monte Carlo DIFFERS from the prediction by up to {100 * dev:.1f} % "
                    f"(sampling error {100 * err:.1f} %)")
        mine = [c for c in claims if spec.title.startswith(c.figure + ".")
                or spec.title == c.figure]
        verdict = pred
        if mine:
            ok = sum(c.agrees for c in mine)
            name = mine[0].figure
            if ok == len(mine):
                verdict = f"{name} as the paper says ({ok} of {len(mine)} statements); {pred}"
            else:
                bad = "; ".join(f"{c.quantity} = {c.measured:.3g}, criterion {c.test}"
                                for c in mine if not c.agrees)
                verdict = (f"{name} DIFFERS, {ok} of {len(mine)} statements supported "
                           f"({bad}); {pred}")
                why = sorted({c.explained for c in mine if not c.agrees and c.explained})
                if why:
                    verdict += "; why: " + "; ".join(why)
        lines.append(f"  {spec.file}.png: {verdict}")
    if target is not None:
        lines.append(f"the paper's statements one by one: alignest reproduce {target.name} "
                     f"--experiments {n} --out {out}")
    return lines
