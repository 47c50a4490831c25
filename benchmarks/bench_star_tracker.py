"""Benchmark: focal-plane (star tracker) calibration of many frames of real-catalog stars.

For K frames (default 10, 30, 90, 95, 150, 500, 1500, 5000; ``--quick``: 30, 100) of
the example star tracker (``scenarios/star_tracker/example.toml``: 20 deg field,
Hipparcos stars to Hp 6, at most 40 per frame, order-3 distortion, 1.8 arcsec noise,
random pointings) it simulates the star list and times ``calibrate_focal_plane`` (the
whole pipeline after reading: identifiers, QUEST, attitude check, the Schur
Levenberg-Marquardt fit with outlier rejection, the observability report, the
per-frame results) with the attitude known (attitude file) and estimated (QUEST
start), the latter also without the outlier rule, best of ``--repeat`` runs (default
3; the three run in turn, so that the shared machine's changing load affects them
alike), one BLAS thread. At the largest K it also times the user's pipeline -- reading the
star list from its CSV file, the fit (estimated attitude, rejection on) and writing
the calibration's four outputs (``calibration.json``, ``residuals.csv``,
``residuals.png``, ``report.txt``), the three in turn -- the import of ``alignest.cli``
in a fresh interpreter (with the machine's load beside it: the CPU is shared), and one
parameter-Jacobian evaluation of all rows with
:class:`~alignest.calibration.focal_plane_model.FramedSensorModel` (rotation per
frame) against the plain chain with per-row parameters (rotation per star).

Targets (issue 14): ``seconds`` non-decreasing in K within 10 %; ``exponent`` (the
least-squares slope of log seconds on log K over 150 <= K <= 5000) <= 1.05;
``rejection_ratio_1500`` (estimated with / without the outlier rule at 1500 frames)
<= 1.3; ``read_s`` and ``write_s`` each <= ``fit_s`` at 5000 frames (ratios printed
against baselines measured in the same run).

Measured on the shared 2-core development machine (load 4-9 from other work; the
same command varies 0.7x-1.5x from run to run), the code before issue 14 -> after
(seven sweeps of the final code, 2026-12-19; docs/star_tracker_calibration.md has
the tables):

======================================  =====================  =====================
figure                                  before                 after (range)
======================================  =====================  =====================
estimated, 90 / 95 frames               0.75 / 0.18 s          0.12-0.74 / 0.16-0.79
estimated, 1500 / 5000 frames           5.2 / 26-30 s          2.0-4.3 / 4.4-17 s
exponent, 150-5000 frames               1.30-1.41 (to 1500)    0.78-1.13
rejection on/off, 1500 frames           1.9                    0.98-1.58
read / write at 5000 frames (fit)       12.9 s / > fit         0.15-0.59 / 0.43-1.06
import alignest.cli                     1.4-1.6 s              0.33-0.82 s
======================================  =====================  =====================

Before, the 90-frame list (290 free parameters, under the dense-check limit of 300)
spent 0.5 s in the SVD of its 6316 x 290 Jacobian; rejection cost one re-solve per
rejected row; reading 176,401 rows took 13 s and writing the outputs more than the
fit. After, the checks use the normal matrix, rejection one prediction and one
re-solve (profiled at 1500 frames: 0.04 s + 0.16 s of a 2 s calibration), the
reader and writers a column at a time.

Usage::

    python benchmarks/bench_star_tracker.py [--quick] [--json] [--repeat N] [--frames K ...]

With ``--json`` the last line is one JSON object: ``benchmark``, ``frames``, ``rows``,
``known_s``, ``estimated_s``, ``estimated_no_reject_s``, ``seconds`` (= ``estimated_s``),
``rejected`` (lists, one per K), ``non_decreasing`` (every ``seconds`` at least 0.9 x
the one before), ``exponent`` (None with fewer than two K in 150..5000),
``rejection_ratio_1500`` (None without K = 1500), ``io_frames`` (the K of the next
three), ``read_s``, ``write_s``, ``fit_s`` (the star list read from its file),
``import_s``, ``load`` (1-minute load
average before the import timing), ``jacobian_framed_s``, ``jacobian_rowwise_s``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane  # noqa: E402
from alignest.calibration.focal_plane_cli import write_outputs  # noqa: E402
from alignest.calibration.focal_plane_model import FramedSensorModel  # noqa: E402
from alignest.instruments.shuster_lopes import sensor_chain  # noqa: E402
from alignest.simulation.star_tracker import (  # noqa: E402
    load_starlist_scenario,
    simulate_starlist,
)
from alignest.stars.attitude_file import AttitudeFile  # noqa: E402
from alignest.stars.readers import read_hipparcos  # noqa: E402
from alignest.stars.starlist import read_starlist, write_starlist  # noqa: E402

EXAMPLE = ROOT / "scenarios" / "star_tracker" / "example.toml"
FRAMES = [10, 30, 90, 95, 150, 500, 1500, 5000]
EXPONENT_RANGE = (150, 5000)


def _best(fun, repeat: int) -> tuple[float, object]:
    """Best time of ``repeat`` calls, each after a garbage collection with the previous
    result released (a calibration of 5000 frames holds 176,401 row records, which the
    collector would otherwise traverse during the next run)."""
    best, out = np.inf, None
    for _ in range(repeat):
        out = None
        gc.collect()
        t = time.perf_counter()
        out = fun()
        best = min(best, time.perf_counter() - t)
    return best, out


def _best_interleaved(funs, repeat: int) -> list[tuple[float, object]]:
    """:func:`_best` of several calls, run in turn (``a b c a b c ...``), so that a change
    of the shared machine's load affects them alike."""
    best = [np.inf] * len(funs)
    outs: list = [None] * len(funs)
    for _ in range(repeat):
        for j, fun in enumerate(funs):
            outs[j] = None
            gc.collect()
            t = time.perf_counter()
            outs[j] = fun()
            best[j] = min(best[j], time.perf_counter() - t)
    return list(zip(best, outs, strict=True))


def exponent(frames, seconds, lo: int = EXPONENT_RANGE[0], hi: int = EXPONENT_RANGE[1]):
    """Least-squares slope of log(seconds) on log(frames) over ``lo <= frames <= hi``
    (None with fewer than two such points)."""
    pts = [(k, s) for k, s in zip(frames, seconds, strict=True) if lo <= k <= hi]
    if len(pts) < 2:
        return None
    x = np.log([k for k, _ in pts])
    y = np.log([s for _, s in pts])
    return float(np.polyfit(x, y, 1)[0])


def non_decreasing(seconds, slack: float = 0.10) -> bool:
    """Every time at least ``1 - slack`` times the one before (frames ascending)."""
    return all(b >= (1.0 - slack) * a for a, b in zip(seconds, seconds[1:], strict=False))


def import_seconds(repeat: int) -> float:
    """Best time to import ``alignest.cli`` in a fresh interpreter."""
    code = ("import time; t = time.perf_counter(); import alignest.cli; "
            "print(time.perf_counter() - t)")
    best = np.inf
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, cwd=ROOT)
        best = min(best, float(out.stdout.strip().splitlines()[-1]))
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--frames", type=int, nargs="+")
    args = p.parse_args(argv)
    ks = sorted(args.frames or ([30, 100] if args.quick else FRAMES))
    cat = read_hipparcos()
    base = load_starlist_scenario(EXAMPLE)
    pix = PixelGeometry(base.focal_px, base.centre_px)
    out = {"benchmark": "star_tracker", "frames": ks, "rows": [], "known_s": [],
           "estimated_s": [], "estimated_no_reject_s": [], "rejected": []}
    print(f"{'frames':>7} {'rows':>8} {'known s':>9} {'estimated s':>12} {'no-reject s':>12} "
          f"{'ratio':>6} {'rejected':>9}")
    sim = None
    for k in ks:
        sim = simulate_starlist(replace(base, count=k), catalog=cat)
        att = AttitudeFile(None, sim.labels, sim.apriori, tuple(range(1, k + 1)), "matrix",
                           np.zeros(k))
        run = partial(calibrate_focal_plane, sim.starlist, order=3, catalog=cat,
                      epoch="2025-01-01", pixels=pix)
        (tk, ck), (te, ce), (tn, _) = _best_interleaved(
            [partial(run, attitude="known", attitude_file=att),
             partial(run, attitude="estimated"),
             partial(run, attitude="estimated", reject_k=None)], args.repeat)
        n = len(sim.starlist)
        out["rows"].append(n)
        out["known_s"].append(round(tk, 4))
        out["estimated_s"].append(round(te, 4))
        out["estimated_no_reject_s"].append(round(tn, 4))
        out["rejected"].append(len(ce.estimate.rejected))
        print(f"{k:>7} {n:>8} {tk:>9.3f} {te:>12.3f} {tn:>12.3f} {te / tn:>6.2f} "
              f"{len(ck.estimate.rejected):>4}/{len(ce.estimate.rejected):<4}", flush=True)
    sec = out["estimated_s"]
    out["seconds"] = list(sec)
    out["non_decreasing"] = non_decreasing(sec)
    out["exponent"] = exponent(ks, sec)
    out["rejection_ratio_1500"] = (round(sec[ks.index(1500)]
                                         / out["estimated_no_reject_s"][ks.index(1500)], 3)
                                   if 1500 in ks else None)
    expo = "-" if out["exponent"] is None else f"{out['exponent']:.3f}"
    print(f"time non-decreasing in frames (10 % slack): {out['non_decreasing']}; exponent "
          f"over {EXPONENT_RANGE[0]}-{EXPONENT_RANGE[1]} frames: {expo}; rejection on/off at "
          f"1500 frames: {out['rejection_ratio_1500']}")

    # the user's pipeline at the largest K: read the file, fit, write the outputs, the
    # three in turn (only the calibration being written alive, as in `alignest calibrate`)
    ck = ce = None
    with tempfile.TemporaryDirectory(prefix="bench-star-tracker-") as tmp:
        d = Path(tmp)
        path = write_starlist(d / "stars.csv", sim.starlist)
        listed = read_starlist(path)
        assert len(listed) == len(sim.starlist)
        fit = partial(calibrate_focal_plane, listed, order=3, catalog=cat, epoch="2025-01-01",
                      pixels=pix, attitude="estimated")
        cal = fit()
        runs = iter(range(args.repeat))
        (tr, _), (tf, _), (tw, _) = _best_interleaved(
            [lambda: read_starlist(path), fit,
             lambda: write_outputs(cal, d / f"out{next(runs)}")], args.repeat)
        cal = listed = None
    out["io_frames"] = ks[-1]
    out["read_s"] = round(tr, 4)
    out["write_s"] = round(tw, 4)
    out["fit_s"] = round(tf, 4)
    print(f"{ks[-1]} frames ({out['rows'][-1]} rows), read, fit and write in turn: read "
          f"{tr:.3f} s, fit {tf:.3f} s, write {tw:.3f} s (read/fit {tr / tf:.2f}, write/fit "
          f"{tw / tf:.2f})")
    load = os.getloadavg()[0]
    ti = import_seconds(args.repeat)
    out["import_s"] = round(ti, 4)
    out["load"] = round(load, 2)
    print(f"import alignest.cli: {ti:.3f} s (fresh interpreter, best of {args.repeat}; "
          f"1-minute load {load:.2f} on {os.cpu_count()} CPUs)")

    frame = np.asarray(sim.starlist.frame, dtype=int)
    rng = np.random.default_rng(0)
    x = rng.uniform(-0.17, 0.17, (len(frame), 2))
    pk = rng.normal(0.0, 1e-4, (ks[-1], 23))[frame]
    framed, chain = FramedSensorModel(3, frame), sensor_chain(3)
    tf, _ = _best(lambda: framed.evaluate(x, pk, input_jacobian=False), 3)
    tr2, _ = _best(lambda: chain.evaluate(x, pk, input_jacobian=False), 3)
    out["jacobian_framed_s"] = round(tf, 5)
    out["jacobian_rowwise_s"] = round(tr2, 5)
    print(f"one parameter Jacobian of {len(frame)} rows: rotation per frame {tf * 1e3:.1f} ms, "
          f"per star {tr2 * 1e3:.1f} ms ({tr2 / tf:.1f}x)")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
