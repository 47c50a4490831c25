"""Reproduce a paper's numerical results and print them beside what the paper states.

Targets:

``shuster-lopes-1994``
    Runs the paper's Monte Carlo scenario, ``scenarios/shuster_lopes_1994.toml``
    (2000 experiments; the paper's own 10 with ``--experiments 10``), and prints,
    statement by statement, what the paper says, what we measured (Monte Carlo
    sample std, ddof = 1) and the analytic prediction (linear covariance
    propagation). A finished run is re-used: the one in ``--out``, or the one the
    main job (``alignest run scenarios/shuster_lopes_1994.toml``) left in
    ``runs/shuster-lopes-1994`` when it ran the same scenario at the same size::

        alignest reproduce shuster-lopes-1994 --workers auto
        alignest reproduce shuster-lopes-1994 --experiments 10 --json

``eichstaedt-2016``
    Appendix A of Eichstädt (2016), runs A.1-A.4: the printed results, our
    replica of the paper's setup (its two defects modelled) and the corrected
    calibration, paper beside ours::

        alignest reproduce eichstaedt-2016
        alignest reproduce eichstaedt-2016 --json

Adding a target is one line in :data:`TARGETS` (Monte Carlo targets) or
:data:`DIRECT_TARGETS` (targets with their own runner).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .options import workers_type

NAME = "reproduce"
HELP = "reproduce a paper's numerical results (e.g. shuster-lopes-1994) beside its statements"

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"


#: where Figure 4's miss with the exact model is explained (docs/reproductions)
FIGURE4_EXPLAINED = ("docs/reproductions/shuster_lopes_1994.md, section \"Paper versus ours "
                     "(2000 experiments)\", the Figure 4 item, and section \"Figure 4 under "
                     "the paper's linearised model\"")


@dataclass(frozen=True)
class Claim:
    """One statement of the paper and our figures for it.

    Attributes
    ----------
    figure : str
        Where the paper says it (``"Figure 1"``).
    paper : str
        The paper's statement.
    quantity : str
        What we measure, in words.
    measured, predicted : float
        Our Monte Carlo value and the analytic prediction.
    agrees : bool
        Whether the measurement supports the statement (criterion in ``test``).
    test : str
        The criterion.
    note : str
        What to bear in mind when reading the figures (printed under them; ``""``:
        nothing).
    explained : str
        Where a measurement that misses the criterion is explained (a documentation
        page and section; ``""``: nowhere). ``alignest reproduce`` and the figure
        verdicts of ``alignest run`` print it beside a DIFFERS.
    """

    figure: str
    paper: str
    quantity: str
    measured: float
    predicted: float
    agrees: bool
    test: str
    note: str = ""
    explained: str = ""


@dataclass(frozen=True)
class Target:
    """A reproducible paper result: a scenario file and the claims to check."""

    name: str
    scenario: str  # file name in scenarios/
    reference: str
    claims: Callable[[dict], list[Claim]]


def _shuster_lopes_claims(summary: dict) -> list[Claim]:
    m = summary["methods"]
    k = summary["frames"] - 1

    def s(meth, q, i, key="std"):
        return m[meth][key][q][i]

    def both(fun):
        return fun("std"), fun("predicted_std")

    out = []
    r, p = both(lambda key: s("Method 2", "theta1", k, key) / s("Method 3", "theta1", k, key))
    out.append(Claim("Figure 1", "Methods 2 and 3 are barely distinguishable",
                     f"theta1 std, Method 2 / Method 3, frame {k + 1}", r, p,
                     1.0 <= r <= 1.10, "ratio in [1.00, 1.10]"))
    r, p = both(lambda key: s("Method 1", "theta1", k, key) / s("Method 1", "theta1", 0, key))
    out.append(Claim("Figure 1", "Method 1 shows a large random walk",
                     f"theta1 std, Method 1, frame {k + 1} / frame 1", r, p, r >= 3.5,
                     ">= 3.5"))
    for q, fig in (("theta1", "Figure 1"), ("theta2", "Figure 2"), ("theta3", "Figure 3")):
        r, p = both(lambda key, q=q: s("Method 1", q, k, key) / s("Method 3", q, k, key))
        out.append(Claim(fig, "the same phenomenon is apparent in theta2 and theta3"
                         if q != "theta1" else "Method 1 random-walks away from Method 3",
                         f"{q} std, Method 1 / Method 3, frame {k + 1}", r, p, r >= 1.9,
                         ">= 1.9"))

    def spread(key):
        vals = [[s(meth, "a10", i, key) for meth in ("Method 1", "Method 2", "Method 3")]
                for i in range(1, k + 1)]
        return max(max(v) / min(v) for v in vals)

    r, p = both(spread)
    n_exp = summary["experiments"]
    out.append(Claim("Figure 4", "a10 shows the same behaviour for all three methods",
                     f"a10 std, largest max/min over the methods, frames 2-{k + 1}", r, p,
                     r <= 1.05, "<= 1.05",
                     f"the largest of {k} frames' ratios; on odd frames Method 1 reports its "
                     "previous frame's estimate, so a ratio compares stds from independent "
                     f"data (sampling error about {100 / n_exp ** 0.5:.1f} % at {n_exp} "
                     "experiments); the prediction is the expected spread",
                     FIGURE4_EXPLAINED))
    r, p = both(lambda key: s("Method 1", "b00", k, key) / s("Method 1", "b00", 1, key))
    out.append(Claim("Figure 5", "obvious random walk in b00 (Method 1)",
                     f"b00 std, Method 1, frame {k + 1} / frame 2", r, p, r >= 1.9, ">= 1.9"))
    r, p = both(lambda key: s("Method 1", "b00+theta1", k, key)
                / s("Method 1", "b00+theta1", 1, key))
    out.append(Claim("Figure 5", "more or less constant behaviour of the sum b00 + theta1",
                     f"(b00+theta1) std, Method 1, frame {k + 1} / frame 2", r, p,
                     abs(r - 1.0) <= 0.10, "within 10 % of 1"))
    return out


#: reproducible targets: adding one is one line here (and its claims function)
TARGETS: dict[str, Target] = {
    "shuster-lopes-1994": Target("shuster-lopes-1994", "shuster_lopes_1994.toml",
                                 "Shuster & Lopes (1994), Numerical examples, Figures 1-5",
                                 _shuster_lopes_claims),
}


def _eichstaedt_2016(args: argparse.Namespace) -> int:
    from ..reproductions.eichstaedt_2016 import format_report
    from ..reproductions.eichstaedt_2016 import reproduce as run_appendix_a

    result = run_appendix_a(study=not args.json)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_report(result))
    return 0


#: targets with their own runner (not a Monte Carlo scenario): name -> run(args)
DIRECT_TARGETS: dict[str, Callable[[argparse.Namespace], int]] = {
    "eichstaedt-2016": _eichstaedt_2016,
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", help=f"what to reproduce: {', '.join([*TARGETS, *DIRECT_TARGETS])}")
    p.add_argument("--experiments", type=int, default=None,
                   help="number of experiments (default: the scenario's; shuster-lopes-1994: "
                        "2000, the paper used 10)")
    p.add_argument("--workers", type=workers_type, default=None, metavar="N|auto",
                   help="worker processes; auto: one per core (default: run in this process)")
    p.add_argument("--scenario", default=None,
                   help="scenario file (default: the target's file in scenarios/)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default: the finished run of 'alignest run' in "
                        "runs/NAME if it ran the same scenario and size, else "
                        "runs/reproduce/TARGET-N); a finished run there is re-used")
    p.add_argument("--model", choices=("exact", "linearised"), default=None,
                   help="the estimators' measurement model ([solver] model; default: the "
                        "scenario's, exact): 'linearised' is the paper's eq 53")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _with_model(text: str, model: str) -> str:
    """The scenario text with ``[solver] model`` set (so that the run, its checkpoints
    and ``--resume`` see the change)."""
    lines = text.splitlines()
    if "[solver]" in (ln.strip() for ln in lines):
        i = [ln.strip() for ln in lines].index("[solver]")
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith("["):
            j += 1
        body = [ln for ln in lines[i + 1:j] if ln.split("=")[0].strip() != "model"]
        lines[i + 1:j] = [f'model = "{model}"'] + body
        return "\n".join(lines) + "\n"
    return text.rstrip("\n") + f'\n\n[solver]\nmodel = "{model}"\n'


def prediction_check(summary: dict) -> dict:
    """Every Monte Carlo std against the analytic prediction (where it is non-zero):
    the number of comparisons and the largest relative deviation, with where it is."""
    worst, n = (0.0, "", "", 0), 0
    for meth, res in summary["methods"].items():
        for q, s in res["std"].items():
            for k, (sk, pk) in enumerate(zip(s, res["predicted_std"][q], strict=True)):
                if pk > 0:
                    n += 1
                    d = abs(sk / pk - 1.0)
                    if d > worst[0]:
                        worst = (d, meth, q, k + 1)
    return {"comparisons": n, "largest_deviation": worst[0], "method": worst[1],
            "quantity": worst[2], "frame": worst[3], "criterion": "<= 0.06",
            "agrees": worst[0] <= 0.06}


def finished_run(scen) -> Path | None:
    """The directory of a finished ``alignest run`` of exactly this scenario (text, size
    and seed) in its default place, ``runs/NAME``, or None.

    Re-using it gives the numbers a new run would (the runs are deterministic).
    """
    import hashlib

    from ..simulation.montecarlo import CHUNK_SIZE, FORMAT_VERSION, MANIFEST, default_output_dir

    d = default_output_dir(scen)
    try:
        manifest = json.loads((d / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    same = {"format": FORMAT_VERSION, "kind": scen.kind, "experiments": scen.experiments,
            "seed": scen.seed, "chunk_size": CHUNK_SIZE, "complete": True,
            "scenario_sha256": hashlib.sha256(scen.text.encode()).hexdigest()}
    if any(manifest.get(k) != v for k, v in same.items()):
        return None
    return d if (d / "summary.json").is_file() else None


def reproduce(target: str, *, experiments: int | None = None, workers: int | None = None,
              scenario: str | None = None, out: str | None = None, quiet: bool = False,
              model: str | None = None):
    """Run a target and evaluate its claims.

    Returns
    -------
    (Target, RunOutcome, list of Claim)
    """
    from ..simulation.montecarlo import MANIFEST, run_scenario
    from ..simulation.scenario import load_scenario, parse_scenario

    if target not in TARGETS:
        raise InputError(f"unknown target {target!r}; known: {[*TARGETS, *DIRECT_TARGETS]}")
    tgt = TARGETS[target]
    path = Path(scenario) if scenario else SCENARIO_DIR / tgt.scenario
    scen = load_scenario(path)
    if model is not None and model != scen.solver.model:
        scen = parse_scenario(_with_model(scen.text, model), scen.source)
    scen = scen.with_overrides(experiments=experiments)
    tag = "" if scen.solver.model == "exact" else f"-{scen.solver.model}"
    outdir = Path(out) if out else (finished_run(scen) or Path("runs") / "reproduce"
                                    / f"{target}-{scen.experiments}{tag}")
    res = run_scenario(scen, outdir, workers=workers, quiet=quiet,
                       resume=(outdir / MANIFEST).exists())
    return tgt, res, tgt.claims(res.summary)


def run(args: argparse.Namespace) -> int:
    if args.target in DIRECT_TARGETS:
        return DIRECT_TARGETS[args.target](args)
    tgt, res, claims = reproduce(args.target, experiments=args.experiments,
                                 workers=args.workers, scenario=args.scenario, out=args.out,
                                 quiet=args.quiet or args.json, model=args.model)
    n = res.summary["experiments"]
    check = prediction_check(res.summary)
    model = res.info.get("model", args.model or "exact")
    if args.json:
        print(json.dumps({
            "target": tgt.name, "reference": tgt.reference, "experiments": n,
            "seed": res.summary["seed"], "model": model, "out": str(res.out),
            "claims": [c.__dict__ for c in claims],
            "agree": sum(c.agrees for c in claims), "total": len(claims),
            "prediction_check": check,
        }, indent=2))
        return 0
    print(f"{tgt.reference}: {n} experiments (the paper used 10), seed "
          f"{res.summary['seed']}, the {model} model; results in {res.out}")
    for c in claims:
        mark = "agrees" if c.agrees else "DIFFERS"
        print(f"\n[{c.figure}] paper: {c.paper}")
        print(f"    ours: {c.quantity} = {c.measured:.3f} (predicted {c.predicted:.3f}); "
              f"criterion {c.test}: {mark}")
        if c.note:
            print(f"    note: {c.note}")
        if c.explained and not c.agrees:
            print(f"    why it differs: {c.explained}")
    print(f"\n{sum(c.agrees for c in claims)} of {len(claims)} statements supported.")
    mark = "agrees" if check["agrees"] else "DIFFERS"
    print(f"Monte Carlo std against the analytic prediction: {check['comparisons']} "
          f"comparisons, largest deviation {100 * check['largest_deviation']:.1f} % "
          f"({check['method']}, {check['quantity']}, frame {check['frame']}); criterion "
          f"{check['criterion']}: {mark}")
    return 0
