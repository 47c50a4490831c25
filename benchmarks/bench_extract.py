"""Benchmark: star extraction from the eight ESA images, alignest vs tetra3rs.

On the eight ESA star-camera TIFFs (``../shared/data/esa_tetra3``, 1024 x 768
px, 16-bit; ``--images DIR`` for another folder), each side reads every file
and extracts its stars:

* **baseline, tetra3rs**: ``tifffile.imread`` + ``tetra3rs.extract_centroids``
  (``sigma_threshold=5``, its defaults otherwise: 64-px local background,
  matched filter, moment centroids with sub-pixel peak refinement), one thread;
* **alignest**: :func:`alignest.images.extract_images` (read, photutils
  background, detection, batched pixel-integrated Gaussian fits with
  covariance; threshold 5 sigma), one thread like the baseline (``--threads
  N``: N images at once, as the one-command pipeline does by default).

Both are timed after one warm-up pass (imports, the compiled kernels), wall
clock and process CPU time, best of ``--repeat`` (default 3). Prints per-image
times, the ratio alignest / tetra3rs and the stars found. With ``--json`` the
last line is one JSON object with keys ``benchmark``, ``n_images``,
``alignest_stars``, ``tetra3rs_stars``, ``alignest_s``, ``tetra3rs_s``,
``alignest_cpu_s``, ``tetra3rs_cpu_s``, ``ratio``, ``alignest_ms_per_image``,
``threads``. Target (issue 11): alignest's extraction at most 0.1 s per 1024 x 768
image, so that the whole image-to-camera pipeline stays within 10x tetra3rs's.

The accuracy of the centroids is not measured here: docs/images.md gives the
leave-one-image-out camera RMS of both extractors on these images.

Usage::

    python benchmarks/bench_extract.py [--images DIR] [--repeat N] [--threads N] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _best(fn, repeat: int):
    wall, cpu, out = math.inf, math.inf, None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall = min(wall, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    return wall, cpu, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=Path, default=REPO / ".." / "shared" / "data" /
                    "esa_tetra3")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1,
                    help="images alignest extracts at once (default 1, like the baseline)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import tetra3rs
    import tifffile

    from alignest.images import extract_images

    files = sorted(p for p in Path(args.images).glob("*") if p.suffix.lower() in
                   (".tif", ".tiff"))
    if not files:
        print(f"bench_extract: no TIFF images in {args.images}", file=sys.stderr)
        return 2

    def ours():
        return extract_images(files, threshold_sigma=5.0, threads=args.threads)

    def theirs():
        return [tetra3rs.extract_centroids(tifffile.imread(f), sigma_threshold=5.0, threads=1)
                for f in files]

    ours(), theirs()  # warm-up: imports, compiled kernels, file cache
    a_wall, a_cpu, a = _best(ours, args.repeat)
    t_wall, t_cpu, t = _best(theirs, args.repeat)
    n = len(files)
    a_stars = sum(len(e) for e in a)
    t_stars = sum(len(r.centroids) for r in t)
    print(f"{n} images from {args.images}")
    print(f"tetra3rs (baseline): {t_wall / n * 1e3:7.1f} ms/image wall, "
          f"{t_cpu / n * 1e3:7.1f} ms cpu, {t_stars} centroids")
    print(f"alignest ({args.threads} thread{'s' if args.threads > 1 else ''}): "
          f"{a_wall / n * 1e3:7.1f} ms/image wall, "
          f"{a_cpu / n * 1e3:7.1f} ms cpu, {a_stars} stars with covariance")
    print(f"ratio alignest / tetra3rs: {a_wall / t_wall:.1f} (wall), {a_cpu / t_cpu:.1f} (cpu); "
          f"target: alignest <= 100 ms per image: "
          f"{'met' if a_wall / n <= 0.1 else 'NOT met'} ({a_wall / n * 1e3:.0f} ms)")
    if args.json:
        print(json.dumps({"benchmark": "extract", "n_images": n, "alignest_stars": a_stars,
                          "tetra3rs_stars": t_stars, "alignest_s": a_wall, "tetra3rs_s": t_wall,
                          "alignest_cpu_s": a_cpu, "tetra3rs_cpu_s": t_cpu,
                          "ratio": a_wall / t_wall,
                          "alignest_ms_per_image": a_wall / n * 1e3,
                          "threads": args.threads}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
