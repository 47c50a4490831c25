"""Extract the stars of images: centroids with their covariance, as a star list.

Reads FITS, TIFF, PNG and JPEG images (8/16-bit, float; colour turned into
luminance), estimates each image's background and noise, detects stars above
``--threshold-sigma`` and fits every star with a pixel-integrated 2-D Gaussian
(docs/images.md). Writes one star list of all images (docs/catalogs.md): one
frame per image, the frame being the image's 0-based index in the order given,
``star`` empty, ``x, y`` in pixels (0-based pixel centres: the centre of the
top-left pixel is (0, 0); x right, y down), ``sigma`` (px), the full covariance
``sigma_x, sigma_y, rho_xy``, the instrumental magnitude ``mag``, ``flag``
(``saturated``) and ``note`` = the image's file name; and beside it
``STARLIST.frames.csv`` (frame, file, time, width, height). An image that cannot
be read or extracted (not an image, truncated, mostly saturated) is a warning
naming it: it is left out (its frame number is absent) and the other images'
stars are written; when no image can be extracted it is an error.

Example::

    alignest extract ../shared/data/esa_tetra3/*.tiff --out stars.csv
    alignest identify stars.csv --fov-deg 11.4 --out ids.csv --attitude-out att.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "extract"
HELP = "extract star centroids (with covariance) from images into a star list"


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def _threshold(text: str) -> float:
    from ..images.detection import MIN_THRESHOLD_SIGMA, expected_noise_peaks

    value = _positive_float(text)
    if value < MIN_THRESHOLD_SIGMA:
        per_mp = expected_noise_peaks(1e6, MIN_THRESHOLD_SIGMA)
        raise argparse.ArgumentTypeError(
            f"must be at least {MIN_THRESHOLD_SIGMA:g}, got {text!r}: below it noise peaks "
            f"outnumber the stars (about {per_mp:,.0f} per megapixel at "
            f"{MIN_THRESHOLD_SIGMA:g} sigma; the default is 5, 4 finds fainter stars)")
    return value


def _window(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 5 or value % 2 == 0 or value > 51:
        raise argparse.ArgumentTypeError(f"must be odd, 5 to 51 px, got {value}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("images", nargs="+", metavar="IMAGE",
                   help="image files (FITS, TIFF, PNG, JPEG); frame k is the k-th (0-based)")
    p.add_argument("--out", required=True, type=Path, metavar="STARLIST.csv",
                   help="star list to write (STARLIST.frames.csv is written beside it)")
    p.add_argument("--threshold-sigma", type=_threshold, default=5.0, metavar="S",
                   help="detection threshold in sigma of the matched-filtered noise "
                        "(default 5; at least 2, and a warning when noise peaks are expected "
                        "to make a tenth of the stars)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON summary on stdout (every other message on stderr)")
    p.add_argument("--force", action="store_true",
                   help="replace existing output files (never an input)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when there was any warning (an image left "
                        "out, noise peaks, a defocused image...); the files are written")
    p.add_argument("--window", type=_window, default=9, metavar="PX",
                   help="side of the fitting window, odd (default 9 px; larger for "
                        "defocused or wide star images)")
    p.add_argument("--gain", type=_positive_float, metavar="E_PER_ADU",
                   help="electrons per ADU, for the stars' photon noise (default: "
                        "estimated from each image)")
    p.add_argument("--saturation", type=_positive_float, metavar="ADU",
                   help="saturation level of the stored samples, each colour channel "
                        "(default: FITS SATURATE, else the bit depth's largest value or the "
                        "pile-up at the top of the histogram below it)")


def run(args: argparse.Namespace) -> int:
    import json
    import time

    from ..errors import InputError
    from ..files import check_outputs
    from ..images.extraction import LOWER_THRESHOLD_ADVICE, ExtractionSettings, extract_images
    from ..images.output import extraction_summary, frames_path, write_extraction

    out = Path(args.out)
    images = [Path(f) for f in args.images]
    settings = ExtractionSettings(threshold_sigma=args.threshold_sigma, window=args.window,
                                  gain=args.gain, saturation=args.saturation)
    check_outputs([("--out", out), ("frames table", frames_path(out))],
                  inputs=[("image", p) for p in images], force=args.force)
    info = sys.stderr if args.json else sys.stdout
    t0 = time.perf_counter()

    warned: list[str] = []
    left_out: list[dict] = []

    def leave_out(k, path, error):
        message = (f"{error}; left out: no frame {k} in the star list "
                   "(the other images go on)")
        warned.append(message)
        left_out.append({"frame": k, "file": str(path), "reason": str(error)})
        print(f"alignest: warning: {message}", file=sys.stderr, flush=True)

    def report(j, ex):
        # j counts the images extracted; the ones left out so far all came before it
        k = j + len(left_out)
        warned.extend(ex.warnings)
        for w in ex.warnings:
            print(f"alignest: warning: {w}", file=sys.stderr)
        rej = ", ".join(f"{n.replace('_', ' ')} {v}" for n, v in ex.rejected.items() if v)
        print(f"frame {k}: {images[k].name}: {len(ex)} stars of {ex.n_detected} detected"
              + (f" (rejected: {rej})" if rej else "")
              + (f", {int(ex.saturated.sum())} saturated" if ex.saturated.any() else "")
              + (f", {n_poor} poor fit{'s' if n_poor != 1 else ''} (sigmas inflated)"
                 if (n_poor := int(ex.poor_fit.sum())) else "")
              + f"; background {ex.background:.6g}, noise {ex.noise:.4g} ADU"
              + (f", PSF sigma {ex.summary()['psf_sigma_px']:.3f} px" if len(ex) else ""),
              file=info, flush=True)

    # one image: its error is the command's; several: one that fails is left out
    extractions = extract_images(images, settings, progress=report,
                                 on_error=leave_out if len(images) > 1 else None)
    gone = {d["frame"] for d in left_out}
    numbers = [k for k in range(len(images)) if k not in gone]
    if not extractions:
        raise InputError("no image could be extracted: " + "; ".join(
            d["reason"] for d in sorted(left_out, key=lambda d: d["frame"])))
    total = sum(len(e) for e in extractions)
    if total == 0:
        lower = (f" (e.g. {LOWER_THRESHOLD_ADVICE:g})"
                 if args.threshold_sigma > LOWER_THRESHOLD_ADVICE else "")
        advice = (f"try a lower --threshold-sigma{lower}, or check the images (exposure, "
                  "focus, lens cap)" if lower else
                  "check the images (exposure, focus, lens cap)")
        raise InputError(f"no stars found in any of the {len(images)} image(s) (threshold "
                         f"{args.threshold_sigma:g} sigma); {advice}")
    seconds = time.perf_counter() - t0
    head = (f"stars extracted by alignest extract from {len(images)} image(s), threshold "
            f"{args.threshold_sigma:g} sigma, window {args.window} px; x, y in px (0-based "
            "pixel centres, x right, y down); frames in "
            f"{frames_path(out).name}")
    if left_out:
        head += "; left out (not extracted): " + ", ".join(
            f"frame {d['frame']} {Path(d['file']).name}"
            for d in sorted(left_out, key=lambda d: d["frame"]))
    star_path, frames = write_extraction(out, extractions, comments=[head], frames=numbers)
    if args.json:
        print(json.dumps(extraction_summary(
            extractions, out=star_path, frames=frames, seconds=seconds,
            frame_numbers=numbers, left_out=sorted(left_out, key=lambda d: d["frame"])),
            indent=1))
    else:
        print(f"{total} stars in {len(extractions)} image(s) in {seconds:.2f} s; wrote "
              f"{star_path}, {frames}"
              + (f" ({len(left_out)} image(s) left out)" if left_out else ""))
    if args.strict and warned:
        print(f"alignest: {len(warned)} warning(s) and --strict: exit status 3",
              file=sys.stderr)
        return 3
    return 0
