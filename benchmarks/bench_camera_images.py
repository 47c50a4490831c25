"""Benchmark: one-image calibrations of other cameras, alignest vs tetra3rs (synthetic images).

There are no real images of other cameras in ``../shared``, so this renders them:
:mod:`alignest.simulation.sky_images` draws the Hipparcos stars (to mag 10, and
300 fainter stars in no catalog) through a camera with a real lens distortion
(Brown-Conrady), vignetting, per-star colours, an RGGB Bayer mosaic demosaicked
bilinearly, an sRGB-like tone curve into 8 bits and JPEG compression (quality
90). Three cameras, 0.3-1.9 MP, 12-20 degree fields (``CAMERAS``), each at
``--pointings`` random pointings (seeded). On every image, one image at a time:

* **alignest**: ``alignest calibrate IMAGE.jpg --model focal-plane --order 3`` (the
  pipeline :func:`~alignest.calibration.image_pipeline.calibrate_images`);
* **tetra3rs**: the image read as 8-bit luminance, ``extract_centroids`` (sigma
  5), ``solve_from_centroids`` with its Gaia database for the field +- 10 %, and
  ``calibrate_camera`` on that one solve (polynomial, order 3). Where its default
  1.5-px matched filter finds no pattern on an image (it does on some of these
  JPEGs), it gets a second try with a 1-px filter (``matched_filter_sigma`` in the
  JSON).

Reported per image and pooled: the fit RMS of each -- over all of its stars, and
over **the stars both fits used** (measured positions within 1 px: alignest's fit
reaches much fainter stars, whose centroids scatter more, so its RMS over all of
its stars is not comparable with tetra3rs's over its bright ones) -- and, since the
truth is known, the **truth error**: the RMS distance between each fit's predicted
position of a star and its true position (alignest: the calibrated model's
prediction of every used star; tetra3rs: ``world_to_pixel`` of its matched stars
from a solve with its calibrated camera, each matched to the nearest true position
within 1 px). The truth error is the figure of merit of a calibration; the fit RMS
also holds the centroid noise. The issue-11 target (alignest's one-image RMS no
worse than tetra3rs's) is judged on the common stars.

With ``--json`` the last line is one JSON object: ``benchmark``, ``cameras`` (per
camera and pointing: stars, RMS and truth error of both, and on the common stars),
``alignest_rms_px``, ``tetra3rs_rms_px``, ``alignest_truth_px``,
``tetra3rs_truth_px`` (pooled over the common stars of all images),
``alignest_rms_all_px``, ``alignest_truth_all_px`` (every star of alignest's
fits), ``tetra3rs_unsolved`` (images it did not solve), ``no_worse``
(alignest's common-star RMS <= tetra3rs's on every image tetra3rs solved).

Usage::

    python benchmarks/bench_camera_images.py [--pointings N] [--seed S] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

#: (name, width, height, horizontal field deg, Brown-Conrady k1, k2, k3, p1, p2, PSF sigma px)
CAMERAS = (
    ("VGA 0.3 MP, 15 deg", 640, 480, 15.0, (-0.10, 0.02, 0.0, 0.0004, -0.0002), 0.8),
    ("1.2 MP, 12 deg", 1280, 960, 12.0, (-0.08, 0.05, 0.0, 0.0005, -0.0003), 1.0),
    ("1.9 MP, 20 deg", 1600, 1200, 20.0, (-0.15, 0.06, 0.0, -0.0003, 0.0004), 1.1),
)
EPOCH = 2024.2


def _rms(e2) -> float:
    import numpy as np

    e2 = np.asarray(e2, dtype=float)
    return float(np.sqrt(np.mean(e2))) if e2.size else float("nan")


def _pointing(rng, catalog, camera):
    """A random pointing away from the galactic plane's crowding extremes, with >= 30
    catalog stars to mag 8 on the image."""
    from alignest.simulation.sky_images import project_catalog
    from alignest.simulation.star_tracker import pointing_attitude

    for _ in range(200):
        ra, dec = rng.uniform(0, 360), math.degrees(math.asin(rng.uniform(-1, 1)))
        att = pointing_attitude(ra, dec, rng.uniform(-180, 180))
        rows, _, _ = project_catalog(catalog, att, camera, epoch=EPOCH, mag_limit=8.0)
        if rows.size >= 30:
            return att
    raise RuntimeError("no pointing with enough stars")


def _alignest(path, fov, cache, truth_xy):
    import numpy as np

    from alignest.calibration.image_pipeline import calibrate_images

    res = calibrate_images([path], fov_deg=fov, epoch=EPOCH, order=3, cache_dir=cache)
    cal = res.calibration
    rows = [r for r in cal.residuals if not r.discarded]
    xy = np.array([[r.x, r.y] for r in rows])
    model = np.array([[r.x_model, r.y_model] for r in rows])
    true = np.array([truth_xy[r.catalog_id] for r in rows])
    return {"rms": float(cal.rms), "n": int(cal.n_used),
            "truth": _rms(np.sum((model - true) ** 2, axis=1)),
            "_xy": xy, "_res": xy - model, "_truth": model - true}


def _tetra3rs(path, fov, db, truth):
    import numpy as np
    import tetra3rs
    from bench_images import _read_plain, _tetra3rs_residuals
    from scipy.spatial import cKDTree

    img = _read_plain(Path(path))
    h, w = img.shape
    # its defaults first; where they find no pattern (its 1.5-px matched filter on these
    # JPEGs), a second chance with a 1-px filter
    for filt in (1.5, 1.0):
        cents = tetra3rs.extract_centroids(img, sigma_threshold=5.0,
                                           matched_filter_sigma=filt).centroids
        sol = db.solve_from_centroids(cents, fov_estimate_deg=fov, image_width=w,
                                      image_height=h, fov_max_error_deg=0.1 * fov)
        if sol:
            break
    if not sol:
        return {"rms": None, "n": 0, "truth": None, "status": sol.status}
    cal = db.calibrate_camera(sol, cents, image_width=w, image_height=h, model="polynomial",
                              order=3)
    sol2 = db.solve_from_centroids(cents, camera_model=cal.camera_model,
                                   fov_max_error_deg=0.1 * fov)
    res, xy = _tetra3rs_residuals(db, sol2, cents)
    xy = xy + [(w - 1) / 2.0, (h - 1) / 2.0]
    model = xy - res
    d, j = cKDTree(truth).query(model, distance_upper_bound=1.0)
    ok = np.isfinite(d)
    err = np.full(model.shape, np.nan)
    err[ok] = model[ok] - truth[j[ok]]
    return {"rms": float(cal.rmse_after_px), "n": int(cal.n_inliers),
            "truth": _rms(d[ok] ** 2), "truth_n": int(ok.sum()), "matched_filter_sigma": filt,
            "_xy": xy, "_res": res, "_truth": err}


def _common(a, t) -> dict:
    """The stars both fits used (measured positions within 1 px): each side's fit RMS and
    truth error on them."""
    import numpy as np
    from scipy.spatial import cKDTree

    if t["rms"] is None or not len(t["_xy"]):
        return {"n": 0}
    d, j = cKDTree(t["_xy"]).query(a["_xy"], distance_upper_bound=1.0)
    ok = np.isfinite(d)
    tt = t["_truth"][j[ok]]
    fine = np.all(np.isfinite(tt), axis=1)
    return {"n": int(ok.sum()),
            "alignest_rms": _rms(np.sum(a["_res"][ok] ** 2, axis=1)),
            "tetra3rs_rms": _rms(np.sum(t["_res"][j[ok]] ** 2, axis=1)),
            "alignest_truth": _rms(np.sum(a["_truth"][ok][fine] ** 2, axis=1)),
            "tetra3rs_truth": _rms(np.sum(tt[fine] ** 2, axis=1))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pointings", type=int, default=2)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--cache", type=Path, default=None)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import numpy as np
    from bench_images import tetra3rs_database

    from alignest.simulation.sky_images import SkyCamera, render_sky_image, write_sky_image
    from alignest.stars import lost_in_space as lis
    from alignest.stars.readers import load_catalog

    info = sys.stderr if args.json else sys.stdout
    cache = Path(args.cache) if args.cache is not None else lis.cache_directory()
    catalog = load_catalog("hipparcos")
    rng = np.random.default_rng(args.seed)
    out_cams, no_worse, unsolved = [], True, 0
    pooled = {k: [] for k in ("a_rms", "t_rms", "a_truth", "t_truth", "a_all", "a_truth_all")}

    def pool(key):
        vals = pooled[key]
        n = sum(m for _, m in vals)
        return math.sqrt(sum(v * v * m for v, m in vals) / n) if n else None

    with tempfile.TemporaryDirectory() as tmp:
        for name, w, h, fov, dist, psf in CAMERAS:
            f = 0.5 * w / math.tan(math.radians(fov) / 2.0)
            cam = SkyCamera(width=w, height=h, focal_px=f, distortion=dist)
            db, _, _ = tetra3rs_database(fov, 0.1 * fov, cache)
            runs = []
            for k in range(args.pointings):
                att = _pointing(rng, catalog, cam)
                im = render_sky_image(catalog, att, cam, epoch=EPOCH, mag_limit=10.0,
                                      zero_point_adu=3e6, psf_sigma=psf, background=300.0,
                                      read_noise=3.0, gain=0.5, vignetting=0.3, colour=True,
                                      bayer=True, white=30000.0, gamma=2.2, n_extra=300,
                                      rng=rng)
                path = Path(tmp) / f"cam{w}_{k}.jpg"
                write_sky_image(path, im, quality=90)
                truth_xy = {str(catalog.ids[r]): (x, y)
                            for r, x, y in zip(im.catalog_rows, im.x, im.y, strict=True)}
                a = _alignest(path, fov, cache, truth_xy)
                t = _tetra3rs(path, fov, db, np.column_stack([im.x, im.y]))
                c = _common(a, t)
                for side in (a, t):
                    for key in [k for k in side if k.startswith("_")]:
                        side.pop(key)
                runs.append({"pointing": k, "alignest": a, "tetra3rs": t, "common": c})
                if c["n"]:
                    pooled["a_rms"].append((c["alignest_rms"], c["n"]))
                    pooled["t_rms"].append((c["tetra3rs_rms"], c["n"]))
                    pooled["a_truth"].append((c["alignest_truth"], c["n"]))
                    pooled["t_truth"].append((c["tetra3rs_truth"], c["n"]))
                    no_worse &= c["alignest_rms"] <= c["tetra3rs_rms"]
                pooled["a_all"].append((a["rms"], a["n"]))
                pooled["a_truth_all"].append((a["truth"], a["n"]))
                if t["rms"] is None:
                    unsolved += 1
                print(f"{name}, pointing {k}: alignest RMS {a['rms']:.4f} px ({a['n']} stars, "
                      f"truth error {a['truth']:.4f} px); tetra3rs "
                      + (f"RMS {t['rms']:.4f} px ({t['n']} stars, truth error "
                         f"{t['truth']:.4f} px); the {c['n']} stars of both: alignest RMS "
                         f"{c['alignest_rms']:.4f}, truth {c['alignest_truth']:.4f}; tetra3rs "
                         f"RMS {c['tetra3rs_rms']:.4f}, truth {c['tetra3rs_truth']:.4f} px"
                         if t["rms"] is not None else f"not solved ({t['status']})"),
                      file=info, flush=True)
            out_cams.append({"camera": name, "width": w, "height": h, "fov_deg": fov,
                             "distortion": list(dist), "psf_sigma_px": psf, "runs": runs})
    out = {"benchmark": "camera_images", "cameras": out_cams, "epoch": EPOCH,
           "alignest_rms_px": pool("a_rms"), "tetra3rs_rms_px": pool("t_rms"),
           "alignest_truth_px": pool("a_truth"), "tetra3rs_truth_px": pool("t_truth"),
           "alignest_rms_all_px": pool("a_all"), "alignest_truth_all_px": pool("a_truth_all"),
           "tetra3rs_unsolved": unsolved, "no_worse": bool(no_worse)}

    def f(v):
        return "-" if v is None else f"{v:.4f}"

    print(f"pooled over the stars both fits used: RMS alignest {f(out['alignest_rms_px'])}, "
          f"tetra3rs {f(out['tetra3rs_rms_px'])} px; truth error alignest "
          f"{f(out['alignest_truth_px'])}, tetra3rs {f(out['tetra3rs_truth_px'])} px. Every "
          f"star of alignest's fits: RMS {f(out['alignest_rms_all_px'])}, truth error "
          f"{f(out['alignest_truth_all_px'])} px. tetra3rs unsolved: {unsolved} image(s). "
          f"alignest's RMS no worse on every image tetra3rs solved: {out['no_worse']}",
          file=info)
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sys.exit(main())
