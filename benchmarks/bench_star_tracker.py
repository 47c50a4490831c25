"""Benchmark: focal-plane (star tracker) calibration of many frames of real-catalog stars.

For K frames (default 100, 500, 2000; ``--quick``: 30, 100) of the example star
tracker (``scenarios/star_tracker/example.toml``: 20 deg field, Hipparcos stars to
Hp 6, at most 40 per frame, order-3 distortion, 1.8 arcsec noise, random pointings)
it simulates the star list and times ``calibrate_focal_plane`` (the whole pipeline
after reading: identifiers, QUEST, attitude check, the Schur Levenberg-Marquardt
fit with outlier rejection, the observability report, the per-frame results) with
the attitude known (attitude file) and estimated (QUEST start; also without the
outlier rule, whose one-row-at-a-time re-solves dominate at large K), best of
``--repeat`` runs, one BLAS thread. It also times one parameter-Jacobian evaluation
of all rows with :class:`~alignest.calibration.focal_plane_model.FramedSensorModel`
(rotation per frame) against the plain chain with per-row parameters (rotation per
star), the path a star list of unequal frames would take otherwise.

Usage::

    python benchmarks/bench_star_tracker.py [--quick] [--json] [--repeat N] [--frames K ...]

With ``--json`` the last line is one JSON object: ``benchmark``, ``frames``, ``rows``,
``known_s``, ``estimated_s``, ``estimated_no_reject_s`` (lists, one per K; the last with
``--no-reject``), ``jacobian_framed_s``,
``jacobian_rowwise_s`` (at the largest K).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane  # noqa: E402
from alignest.calibration.focal_plane_model import FramedSensorModel  # noqa: E402
from alignest.instruments.shuster_lopes import sensor_chain  # noqa: E402
from alignest.simulation.star_tracker import (  # noqa: E402
    load_starlist_scenario,
    simulate_starlist,
)
from alignest.stars.attitude_file import AttitudeFile  # noqa: E402
from alignest.stars.readers import read_hipparcos  # noqa: E402

EXAMPLE = ROOT / "scenarios" / "star_tracker" / "example.toml"


def _best(fun, repeat: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fun()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--frames", type=int, nargs="+")
    args = p.parse_args(argv)
    ks = args.frames or ([30, 100] if args.quick else [100, 500, 2000])
    cat = read_hipparcos()
    base = load_starlist_scenario(EXAMPLE)
    pix = PixelGeometry(base.focal_px, base.centre_px)
    out = {"benchmark": "star_tracker", "frames": ks, "rows": [], "known_s": [],
           "estimated_s": [], "estimated_no_reject_s": []}
    print(f"{'frames':>7} {'rows':>8} {'known s':>9} {'estimated s':>12} {'no-reject s':>12} "
          f"{'rejected':>9}")
    sim = None
    for k in ks:
        sim = simulate_starlist(replace(base, count=k), catalog=cat)
        att = AttitudeFile(None, sim.labels, sim.apriori, tuple(range(1, k + 1)), "matrix",
                           np.zeros(k))
        run = partial(calibrate_focal_plane, sim.starlist, order=3, catalog=cat,
                      epoch="2025-01-01", pixels=pix)
        tk, ck = _best(partial(run, attitude="known", attitude_file=att), args.repeat)
        te, ce = _best(partial(run, attitude="estimated"), args.repeat)
        tn, _ = _best(partial(run, attitude="estimated", reject_k=None), args.repeat)
        n = len(sim.starlist)
        out["rows"].append(n)
        out["known_s"].append(round(tk, 4))
        out["estimated_s"].append(round(te, 4))
        out["estimated_no_reject_s"].append(round(tn, 4))
        print(f"{k:>7} {n:>8} {tk:>9.3f} {te:>12.3f} {tn:>12.3f} "
              f"{len(ck.estimate.rejected):>4}/{len(ce.estimate.rejected):<4}")
    frame = np.asarray(sim.starlist.frame, dtype=int)
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.17, 0.17, (len(frame), 2))
    pk = rng.normal(0.0, 1e-4, (ks[-1], 23))[frame]
    framed, chain = FramedSensorModel(3, frame), sensor_chain(3)
    tf, _ = _best(lambda: framed.evaluate(x, pk, input_jacobian=False), 3)
    tr, _ = _best(lambda: chain.evaluate(x, pk, input_jacobian=False), 3)
    out["jacobian_framed_s"] = round(tf, 5)
    out["jacobian_rowwise_s"] = round(tr, 5)
    print(f"one parameter Jacobian of {len(frame)} rows: rotation per frame {tf * 1e3:.1f} ms, "
          f"per star {tr * 1e3:.1f} ms ({tr / tf:.1f}x)")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
