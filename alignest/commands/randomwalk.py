"""The random walk of alternating calibration (Shuster & Lopes 1994, eqs 61-65).

Two fully redundant parameters -- a misalignment theta and the distortion
coefficient a that acts like it -- are measured together, ``z_k = theta + a + v_k``
(eq 61), and estimated alternately by two teams, each holding the other's latest
estimate (eqs 62, 63). Each estimate then random-walks (eqs 64, 65): after ``n``
calibrations its covariance is ``n R``, while each team reports ``R``.

The command prints the predicted covariance growth beside a Monte Carlo of eq 61
and the paper's five-year example (daily calibrations, 5 arcsec per
calibration)::

    alignest randomwalk --calibrations 1825 --sigma-arcsec 5

The Monte Carlo holds every trial's every calibration (8 x 8 bytes per calibration and
trial): a count whose memory exceeds what the machine has is refused before it
starts, naming the estimate and the limit.
"""

from __future__ import annotations

import argparse
import json

from ..errors import InputError
from ..resources import check_memory

NAME = "randomwalk"
HELP = "covariance growth of alternating estimation of two redundant parameters (eqs 61-65)"

PAPER = {
    "calibrations": 5 * 365,
    "sigma_arcsec": 5.0,
    "covariance_over_R": 1600.0,  # "on the order of 1600 R"
    "optimism_factor": 40.0,  # "a factor of 40"
    "final_std_arcmin": 3.5,  # "on the order of 3.5 arc minutes"
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibrations", type=int, default=PAPER["calibrations"],
                   help="number of calibrations (default: daily for five years, 1825)")
    p.add_argument("--sigma-arcsec", type=float, default=PAPER["sigma_arcsec"],
                   help="single-calibration standard deviation, arcsec (default 5)")
    p.add_argument("--trials", type=int, default=2000, help="Monte Carlo trials of eq 61")
    p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _checkpoints(n: int) -> list[int]:
    pts = {1, 2, n}
    k = 4
    while k < n:
        pts.add(k)
        k *= 4
    return sorted(pts)


#: float64 arrays of (trials, calibrations) alive at once: the noise draw and its product,
#: z, theta, a and latest (eqs 61-63), the errors and the sums
_ARRAYS = 8


def _memory_estimate(calibrations: int, trials: int) -> float:
    """Bytes the Monte Carlo of eqs 61-63 holds at its peak."""
    return 8.0 * _ARRAYS * float(calibrations) * float(trials)


def compute(calibrations: int, sigma_arcsec: float, trials: int = 2000, seed: int = 0) -> dict:
    """Prediction, Monte Carlo and the paper's example, as the JSON object printed."""
    import numpy as np

    from ..estimation.alternating import random_walk_covariance, simulate_random_walk

    if calibrations < 1:
        raise InputError(f"--calibrations must be >= 1, got {calibrations}")
    if not np.isfinite(sigma_arcsec) or sigma_arcsec <= 0:
        raise InputError(f"--sigma-arcsec must be > 0, got {sigma_arcsec}")
    if trials < 2:
        raise InputError(f"--trials must be >= 2, got {trials}")
    check_memory(_memory_estimate(calibrations, trials),
                 f"--calibrations {calibrations} with --trials {trials}",
                 "use fewer --calibrations or --trials (the memory is their product)")
    r = sigma_arcsec**2
    ns = _checkpoints(calibrations)
    cov = random_walk_covariance(np.array(ns), r)
    sim = simulate_random_walk(np.random.default_rng(seed), calibrations, r, trials)
    err = sim.latest[:, :, 0]  # truth is zero: estimates are errors
    mc_std = np.std(err, axis=0, ddof=1)
    idx = np.array(ns) - 1
    # the sum theta + a stays determined (Fig. 5)
    total = (sim.theta + sim.a)[:, :, 0]
    sum_std = np.std(total, axis=0, ddof=1)
    paper_n = PAPER["calibrations"]
    paper_cov = float(random_walk_covariance(paper_n, 1.0))
    return {
        "calibrations": calibrations,
        "sigma_arcsec": sigma_arcsec,
        "reported_std_arcsec": sigma_arcsec,
        "predicted": {
            "n": ns,
            "covariance_over_R": [float(c / r) for c in cov],
            "std_arcsec": [float(np.sqrt(c)) for c in cov],
            "optimism_factor": [float(np.sqrt(c / r)) for c in cov],
        },
        "monte_carlo": {
            "trials": trials,
            "seed": seed,
            "std_arcsec": [float(mc_std[i]) for i in idx],
            "ratio_to_predicted": [float(mc_std[i] / np.sqrt(c)) for i, c in zip(idx, cov,
                                                                               strict=True)],
            "sum_std_arcsec": [float(sum_std[i]) for i in idx],
        },
        "paper_example": {
            "calibrations": paper_n,
            "sigma_arcsec": PAPER["sigma_arcsec"],
            "paper": {k: PAPER[k] for k in ("covariance_over_R", "optimism_factor",
                                            "final_std_arcmin")},
            "ours": {
                "covariance_over_R": paper_cov,
                "optimism_factor": float(np.sqrt(paper_cov)),
                "final_std_arcmin": float(np.sqrt(paper_cov) * PAPER["sigma_arcsec"] / 60.0),
            },
        },
    }


def run(args: argparse.Namespace) -> int:
    out = compute(args.calibrations, args.sigma_arcsec, args.trials, args.seed)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    s = out["sigma_arcsec"]
    print(f"Alternating estimation of two fully redundant parameters (eq 61), "
          f"{s:g} arcsec per calibration; each team reports {s:g} arcsec.")
    print(f"{'calibration':>11} {'Cov/R':>9} {'predicted std':>14} {'Monte Carlo':>12} "
          f"{'too optimistic':>15} {'std(theta+a)':>13}")
    pr, mc = out["predicted"], out["monte_carlo"]
    for i, n in enumerate(pr["n"]):
        print(f"{n:>11d} {pr['covariance_over_R'][i]:>9.1f} {pr['std_arcsec'][i]:>11.2f} as "
              f"{mc['std_arcsec'][i]:>9.2f} as {pr['optimism_factor'][i]:>13.1f}x "
              f"{mc['sum_std_arcsec'][i]:>10.2f} as")
    print(f"(Monte Carlo of eqs 61-63: {mc['trials']} trials, seed {mc['seed']})")
    ex = out["paper_example"]
    print(f"\nThe paper's example: daily calibrations for five years ({ex['calibrations']}), "
          f"{ex['sigma_arcsec']:g} arcsec each:")
    print(f"{'':>24} {'paper':>10} {'ours':>10}")
    rows = [("covariance / R", "covariance_over_R", "{:.0f}"),
            ("std too optimistic by", "optimism_factor", "{:.1f}x"),
            ("final std (arcmin)", "final_std_arcmin", "{:.2f}")]
    for label, key, fmt in rows:
        print(f"{label:>24} {fmt.format(ex['paper'][key]):>10} {fmt.format(ex['ours'][key]):>10}")
    print("The paper's figures are orders of magnitude ('on the order of 1600 R', 40 = "
          "sqrt(1600)); the exact count of 1825 calibrations gives the values on the right.")
    return 0
