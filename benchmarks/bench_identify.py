"""Benchmark: lost-in-space identification of the eight ESA images, alignest vs tetra3rs.

The centroids are tetra3rs's ``extract_centroids`` (sigma 5) of the eight ESA
star-camera TIFFs (``../shared/data/esa_tetra3``, 1024 x 768 px, 11.4 degrees;
``--images DIR`` for another folder), turned into one alignest star list. Both
sides use the same tetra3rs database (fields 10.26-12.54 degrees, alignest's
Hipparcos catalog at 2019.6, built once into a temporary cache before timing):

* **baseline, tetra3rs**: ``SolverDatabase.load_from_file`` + one
  ``solve_from_centroids`` per image (the same arguments alignest passes);
* **alignest**: :func:`alignest.stars.lost_in_space.open_database` (a cache hit:
  tetra3rs's file and the star table) + :func:`identify_lost_in_space` on the star
  list (solve, match check against the catalog, identifiers, attitudes).

Times are wall clock, best of ``--repeat`` (default 5). Prints per-side times,
the ratio alignest / tetra3rs, frames solved and stars identified. With
``--json`` the last line is one JSON object with keys ``benchmark``,
``n_images``, ``solved``, ``identified``, ``alignest_s``, ``tetra3rs_s``,
``ratio``, ``database_load_s``. Target: alignest under 0.5 s for the eight
images (the issue-11 pipeline is allowed 10x tetra3rs's own extract + solve +
calibrate).

Usage::

    python benchmarks/bench_identify.py [--images DIR] [--repeat N] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def _best(fn, repeat: int):
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--images", type=Path, default=REPO / ".." / "shared" / "data" /
                    "esa_tetra3")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import numpy as np
    import tetra3rs
    from PIL import Image

    from alignest.stars import StarList
    from alignest.stars import lost_in_space as lis

    files = sorted(Path(args.images).glob("*.tif*"))
    if not files:
        print(f"no TIFF images in {args.images}", file=sys.stderr)
        return 2
    xs, ys, fr, mags, sizes, cents = [], [], [], [], {}, []
    for k, f in enumerate(files):
        img = np.array(Image.open(f))
        h, w = img.shape
        sizes[k] = (w, h)
        cs = tetra3rs.extract_centroids(img, sigma_threshold=5.0).centroids
        for c in cs:
            xs.append(c.x + (w - 1) / 2)
            ys.append(c.y + (h - 1) / 2)
            fr.append(k)
            mags.append(f"{-2.5 * math.log10(max(c.brightness, 1e-9)):.4f}")
        cents.append(np.array([[c.x, c.y, c.brightness] for c in cs]))
    starlist = StarList(x=xs, y=ys, frame=np.array(fr, dtype=object),
                        extra={"mag": np.array(mags)})
    fov, err, epoch = 11.4, 1.14, "2019-07-29"
    with tempfile.TemporaryDirectory() as cache:
        kw = dict(min_fov_deg=fov - err, max_fov_deg=fov + err, epoch=epoch, cache_dir=cache,
                  notify=None)
        built = lis.open_database("hipparcos", **kw)
        print(f"database built in {built.seconds:.2f} s ({len(built)} stars, "
              f"{built.solver.num_patterns} patterns)")

        def tetra():
            db = tetra3rs.SolverDatabase.load_from_file(str(built.path))
            return [db.solve_from_centroids(
                c, fov_estimate_deg=fov, image_width=sizes[k][0], image_height=sizes[k][1],
                fov_max_error_deg=err, match_radius=lis.MATCH_RADIUS_FRACTION,
                match_threshold=lis.DEFAULT_MAX_FALSE_POSITIVE) for k, c in enumerate(cents)]

        def ours():
            db = lis.open_database("hipparcos", **kw)
            assert not db.built
            return db, lis.identify_lost_in_space(starlist, fov_deg=fov, fov_max_error_deg=err,
                                                  image_size=sizes, epoch=epoch, database=db)

        t_base, base = _best(tetra, args.repeat)
        t_ours, (db, res) = _best(ours, args.repeat)
    n_base = sum(bool(r) for r in base)
    out = {"benchmark": "identify", "n_images": len(files), "solved": len(res.solved),
           "tetra3rs_solved": n_base, "identified": int(res.starlist.identified.sum()),
           "tetra3rs_matches": int(sum(r.num_matches for r in base if r)),
           "alignest_s": t_ours, "tetra3rs_s": t_base, "ratio": t_ours / t_base,
           "database_load_s": db.seconds}
    print(f"{len(files)} images: alignest solved {out['solved']}, identified "
          f"{out['identified']} stars; tetra3rs solved {n_base}, matched "
          f"{out['tetra3rs_matches']}")
    print(f"tetra3rs (load + {len(files)} solves): {t_base * 1e3:8.1f} ms")
    print(f"alignest (open cached database + identify): {t_ours * 1e3:8.1f} ms "
          f"(database {db.seconds * 1e3:.1f} ms)")
    print(f"ratio alignest / tetra3rs: {out['ratio']:.2f}")
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
