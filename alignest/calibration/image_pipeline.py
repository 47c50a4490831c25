"""From star images to a calibrated camera in one call (issue 11 item 6).

:func:`calibrate_images` runs the stages of ``alignest calibrate IMAGE... --model
focal-plane``, each one a public piece of alignest:

1. **extract** (:func:`alignest.images.extract_images`, in threads): every image's stars, with
   the formal 2x2 covariance of each centroid; frame ``k`` is the ``k``-th image.
2. **identify** (:func:`alignest.stars.lost_in_space.identify_lost_in_space`): each
   image solved on its own by tetra3rs with a database of alignest's catalog; a
   solve is accepted only below the false-positive probability threshold (1e-9 by
   default) and after the match check against the catalog.
3. **calibrate**: the focal-plane model (:func:`~alignest.calibration.focal_plane.
   calibrate_focal_plane`, estimated attitude: each image's attitude and the
   global distortion) on the identified stars, in pixels, with the lost-in-space
   focal length (the median of the solved images') and the image centre (below).
4. **re-identify** with the fitted model, and **calibrate** again, until the
   matched set settles (:mod:`~alignest.calibration.focal_plane.reidentify`).

The camera's a priori geometry comes from ``fov_deg`` alone: ``fov_deg`` is the
horizontal field across the image width ``W`` (degrees), so the a priori focal
length is ``f = (W / 2) / tan(fov_deg / 2)`` (px) and the centre the image centre
``((W - 1) / 2, (H - 1) / 2)`` (0-based pixel centres, x right, y down). That focal
length only serves the identification's field range: the calibration's pixel
geometry takes the lost-in-space focal length (``field.focal_px_start``), and its
angles (``rms_arcsec``) and the field edge of the "not determined in practice" rule
come from the fitted focal length, so that a rough ``fov_deg`` changes none of the
results. The fit corrects both (``intrinsics`` of calibration.json). The same
``fov_deg`` is the field of ``--constraints orthogonal``.

Images of one run are of one camera: they must have one size. An image that cannot
be read or extracted (truncated, more than half of it saturated, no noise at all),
one without stars, or one that cannot be identified, is reported (a warning naming
the file and why) and left out; the others are calibrated. When no image can be
extracted, or none is identified, the run fails with each image's reason and what to
try. The extraction's own warnings of each image (noise peaks, a constant area, wide
stars...) are warnings of the run (``--strict``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["ImageCalibration", "calibrate_images", "a_priori_camera", "images_epoch",
           "check_image_files", "header_size", "STAGE_FILE_FIRST_LINE"]

#: line of the first star in a stage star list (one comment line, the header)
STAGE_FILE_FIRST_LINE = 3
#: solver statuses whose reason says what to try; the field-of-view advice is not added
OWN_ADVICE = frozenset({"mirrored", "too_few", "too_few_for_threshold", "improbable",
                        "fov_out_of_range"})
#: a PSF wider than this (sigma, px) is said to look defocused when an image is not
#: identified (in focus, star cameras' PSFs are 0.5-1.5 px)
WIDE_PSF_PX = 2.0


def a_priori_camera(fov_deg: float, width: int, height: int) -> tuple[float, tuple[float, float]]:
    """The a priori focal length (px) and centre (px) of a ``width`` x ``height`` image
    whose horizontal field is ``fov_deg``: ``f = (W/2) / tan(F/2)``, centre
    ``((W-1)/2, (H-1)/2)``."""
    f = 0.5 * float(width) / math.tan(math.radians(float(fov_deg)) / 2.0)
    return f, ((width - 1) / 2.0, (height - 1) / 2.0)


def check_image_files(paths: Sequence) -> list[Path]:
    """Refuse, before any work, an image path that is missing, a directory, empty or no
    image (by its first bytes); the message names the file and what to do."""
    from ..images.reading import image_format

    out = []
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise InputError(f"{path}: no such file")
        if path.is_dir():
            raise InputError(f"{path}: is a directory, not an image")
        try:
            with open(path, "rb") as fh:
                head = fh.read(16)
        except OSError as exc:
            raise InputError(f"{path}: cannot read it ({exc.strerror or exc})") from None
        if not head:
            raise InputError(f"{path}: the file is empty (an image was expected); remove it "
                             "from the command line")
        if image_format(head) is None:
            raise InputError(f"{path}: not an image (FITS, TIFF, PNG or JPEG expected, by its "
                             "first bytes); remove it from the command line, or give star lists "
                             "only")
        out.append(path)
    return out


def header_size(path) -> tuple[int, int] | None:
    """``(W, H)`` of an image from its header alone (no pixels decoded), or None when the
    header does not tell it plainly (then the size is known once the image is read).

    TIFF: the first page's ``ImageWidth``, ``ImageLength``; PNG, JPEG: Pillow's lazy
    ``size``; FITS: ``NAXIS1``, ``NAXIS2`` of the first image HDU with data, for a 2-D
    image or a cube of 1, 3 or 4 planes (as :func:`~alignest.images.reading.read_image`
    takes them).
    """
    from ..images.reading import image_format

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            kind = image_format(fh.read(16))
        if kind == "tiff":
            import tifffile

            with tifffile.TiffFile(path) as tf:
                page = tf.pages[0]
                return int(page.imagewidth), int(page.imagelength)
        if kind in ("png", "jpeg"):
            from PIL import Image

            with Image.open(path) as im:
                return int(im.size[0]), int(im.size[1])
        if kind == "fits":
            from astropy.io import fits

            with fits.open(path, memmap=False) as hdul:
                for hdu in hdul:
                    hd = hdu.header
                    n = int(hd.get("NAXIS", 0))
                    if not hdu.is_image or n < 2 or not hd.get("NAXIS1") or not hd.get(
                            "NAXIS2"):
                        continue
                    if n == 2 or (n == 3 and int(hd.get("NAXIS3", 0)) in (1, 3, 4)):
                        return int(hd["NAXIS1"]), int(hd["NAXIS2"])
                    return None
    except Exception:  # the reading proper names a damaged file
        return None
    return None


def images_epoch(times: Sequence[str | None], epoch=None) -> tuple[float, str]:
    """The observation epoch (Julian year) and where it came from.

    ``epoch`` when given; else the mean of the images' times (FITS ``DATE-OBS``, EXIF
    ``DateTimeOriginal``...) when at least one image has a time; else an error asking
    for ``--epoch``.
    """
    from ..stars.catalog import julian_year

    if epoch is not None:
        return julian_year(epoch), "--epoch"
    years = [julian_year(t) for t in times if t]
    if not years:
        raise InputError("no observation epoch: the images carry no time (FITS DATE-OBS, EXIF "
                         "DateTimeOriginal); give --epoch DATE (the catalog's proper motions "
                         "need it)")
    n = len(years)
    return float(np.mean(years)), (f"the mean time of the {n} image(s) with one"
                                   if n < len(times) else "the mean time of the images")


@dataclass(frozen=True, eq=False)
class ImageCalibration:
    """The result of :func:`calibrate_images`.

    Attributes
    ----------
    paths : tuple of Path
        The images; frame ``k`` is ``paths[k]``.
    extractions : tuple of Extraction
        One per image (:class:`alignest.images.Extraction`).
    starlist : StarList
        Every extracted star (frame = image index), ``star`` empty.
    inside : ndarray of int
        Its rows on the images (the others, centred beyond an edge, are left out); the
        star lists of ``identification`` and ``reidentified`` hold these rows.
    identification : LostInSpaceIdentification
        The lost-in-space solve of each image.
    reidentified : ReidentifiedCalibration
        The first calibration, the rounds of re-identification and the last
        calibration.
    fov_deg, fov_max_error_deg : float
    image_size : (int, int)
        ``(W, H)`` of every image.
    focal_px, centre : float, (float, float)
        The a priori camera of ``fov_deg`` (:func:`a_priori_camera`).
    focal_px_start : float
        The focal length of the calibration's pixel geometry (its focal-plane units,
        ``x_fp = (x - centre) / focal_px_start``): the lost-in-space focal length (the
        median of the solved images'), so that the fit's start and its figures do not
        depend on a rough ``fov_deg``; ``focal_px`` when no solve gave one.
    epoch : float
    epoch_source : str
    seconds : dict of str to float
        Wall time of each stage: ``database`` (opening the cached pattern database, or
        building it), ``extract`` (reading included), ``identify``, ``calibrate`` (the
        first calibration), ``reidentify`` (the rounds and their calibrations),
        ``total`` (everything, the checks of the inputs included).
    warnings : tuple of str
        Images left out (their extraction failed: named, with why), the extraction's
        warnings of each image, images not identified, a re-identification that did not
        settle; :attr:`all_warnings` adds the final calibration's.
    left_out : tuple of (Path, str)
        The images whose reading or extraction failed (file, message): not in
        :attr:`paths`.
    notes : tuple of str
        Remarks that are not warnings (stars centred beyond the image's edge left out).
    """

    paths: tuple
    extractions: tuple
    starlist: object
    inside: np.ndarray
    identification: object
    reidentified: object
    fov_deg: float
    fov_max_error_deg: float
    image_size: tuple
    focal_px: float
    centre: tuple
    epoch: float
    epoch_source: str
    seconds: Mapping = field(default_factory=dict)
    warnings: tuple = ()
    notes: tuple = ()
    left_out: tuple = ()
    focal_px_start: float | None = None

    @property
    def all_warnings(self) -> list[str]:
        """Every warning of the run, in the order printed (``alignest: warning: ...``),
        counted by ``--strict`` and in the report: the images' (:attr:`warnings`), then
        the final calibration's."""
        return list(self.warnings) + list(self.calibration.warnings)

    def full_starlist(self, stage: str):
        """Every extracted star with ``star`` from a stage: ``"identified"`` (the
        lost-in-space solve) or ``"reidentified"`` (the last match); the rows of
        :attr:`starlist`, in its order (what the stage files hold)."""
        part = {"identified": self.identification.starlist,
                "reidentified": self.reidentified.starlist}[stage]
        star = np.full(len(self.starlist), "", dtype=object)
        star[self.inside] = np.asarray(part.star, dtype=object)
        return self.starlist.with_stars(star)

    @property
    def calibration(self):
        """The final :class:`~alignest.calibration.focal_plane.FocalPlaneCalibration`."""
        return self.reidentified.calibration

    def images_json(self) -> list[dict]:
        """One object per image: file, size, time, stars extracted, identification."""
        used = {f.label: f for f in self.calibration.frames}
        first = {f.label: f for f in self.reidentified.first.frames}
        out = []
        for k, (path, ex, sol) in enumerate(zip(self.paths, self.extractions,
                                                self.identification.frames, strict=True)):
            f = used.get(k)
            out.append({
                "frame": k, "file": str(path), "width": ex.image.width,
                "height": ex.image.height, "time": ex.image.time,
                "colour": bool(ex.image.colour), "format": ex.image.format,
                "n_stars": len(ex), "identified": bool(sol.solved),
                "lost_in_space": sol.to_json(),
                "n_used_first": None if k not in first else int(first[k].n_used),
                "n_used": None if f is None else int(f.n_used),
                "rms": None if f is None or not np.isfinite(f.rms) else float(f.rms),
                "warnings": list(ex.warnings)})
        return out

    def to_json(self) -> dict:
        """calibration.json: the focal-plane calibration's keys plus ``inputs``,
        ``images``, ``field``, ``identification``, ``reidentification``,
        ``stages_seconds``, ``notes`` (docs/images.md); ``warnings`` also holds the
        images' (not identified, re-identification not settled)."""
        out = dict(self.calibration.to_json())
        ident = self.identification
        n_id = sum(1 for f in ident.frames if f.solved)
        out.update({
            "inputs": "images",
            "images": self.images_json(),
            "field": {"fov_deg": float(self.fov_deg),
                      "fov_max_error_deg": float(self.fov_max_error_deg),
                      "image_size": list(self.image_size),
                      "focal_px_apriori": float(self.focal_px),
                      "focal_px_start": float(self.focal_px_start if self.focal_px_start
                                              is not None else self.focal_px),
                      "centre_apriori": list(self.centre),
                      "focal_px_lost_in_space": ident.focal_px(),
                      "epoch_source": self.epoch_source},
            "identification": {
                "n_images": len(self.paths), "n_identified": n_id,
                "n_stars": len(self.starlist),
                "n_identified_stars": int(ident.starlist.identified.sum()),
                "max_false_positive": float(ident.max_false_positive),
                "database": ident.database.info(), "notes": list(ident.notes)},
            "reidentification": self.reidentified.to_json(),
            "stages_seconds": {k: float(v) for k, v in self.seconds.items()},
        })
        out["images_left_out"] = [{"file": str(p), "reason": _without_name(m, p)}
                                  for p, m in self.left_out]
        out["warnings"] = self.all_warnings
        out["notes"] = list(self.notes) + list(out.get("notes") or [])
        return out


def _size(extractions, paths) -> tuple[int, int]:
    sizes = {}
    for p, ex in zip(paths, extractions, strict=True):
        sizes.setdefault((ex.image.width, ex.image.height), p)
    _one_size(sizes)
    return next(iter(sizes))


def _one_size(sizes: dict) -> None:
    """Refuse images of more than one size (``{(W, H): first path}``), naming two."""
    if len(sizes) > 1:
        (s0, p0), (s1, p1) = list(sizes.items())[:2]
        raise InputError(f"the images are not of one size ({p0}: {s0[0]} x {s0[1]} px, {p1}: "
                         f"{s1[0]} x {s1[1]} px): one calibration is of one camera; calibrate "
                         "each camera's images separately")


def _without_name(message: str, path) -> str:
    """``message`` without its leading ``"PATH: "``."""
    head = f"{path}: "
    return message[len(head):] if message.startswith(head) else message


def _image_remark(ex) -> str:
    """What the extraction says about an image, for the reason it was not identified."""
    parts = []
    if len(ex):
        psf = ex.summary().get("psf_sigma_px")
        if psf is not None and np.isfinite(psf):
            parts.append(f"{len(ex)} stars, PSF sigma {psf:.2g} px"
                         + ("; wide stars: defocused?" if psf > WIDE_PSF_PX else ""))
    parts += list(ex.warnings[:1])
    return f" ({'; '.join(parts)})" if parts else ""


def _lower_threshold_advice(threshold: float) -> str:
    """``try a lower --threshold-sigma ...``, as ``alignest extract`` advises it: the
    threshold it suggests (4) when above it, else the floor (2)."""
    from ..images.detection import MIN_THRESHOLD_SIGMA
    from ..images.extraction import LOWER_THRESHOLD_ADVICE

    if threshold > LOWER_THRESHOLD_ADVICE:
        return f"try a lower --threshold-sigma (e.g. {LOWER_THRESHOLD_ADVICE:g}), or "
    if threshold > MIN_THRESHOLD_SIGMA:
        return (f"try a lower --threshold-sigma (at least {MIN_THRESHOLD_SIGMA:g}; more noise "
                "peaks pass), or ")
    return ""


#: what ``alignest calibrate IMAGE...`` (no ``--max-false-positive``) advises instead of
#: :data:`alignest.stars.lost_in_space.THRESHOLD_ADVICE`
CALIBRATE_THRESHOLD_ADVICE = (
    "a larger false-positive threshold, at a higher risk of a wrong identification "
    "(alignest calibrate IMAGE... has no option for it: extract the stars with alignest "
    "extract IMAGE... --out STARS.csv, identify them with alignest identify STARS.csv "
    "--fov-deg F --max-false-positive P, and calibrate the identified star list)")


def in_calibrate_terms(ident):
    """``ident`` (a ``LostInSpaceIdentification``) with the reasons of its unsolved frames
    saying what the user of ``alignest calibrate IMAGE...`` can do: the false-positive
    advice names ``alignest identify``, whose option it is
    (:data:`CALIBRATE_THRESHOLD_ADVICE`)."""
    from ..stars.lost_in_space import THRESHOLD_ADVICE

    frames = tuple(
        dataclasses.replace(f, reason=f.reason.replace(THRESHOLD_ADVICE,
                                                       CALIBRATE_THRESHOLD_ADVICE))
        if not f.solved and f.reason and THRESHOLD_ADVICE in f.reason else f
        for f in ident.frames)
    return dataclasses.replace(ident, frames=frames)


def _no_image_identified(paths, extractions, ident, fov, err) -> InputError:
    lines = [f"{path}: {sol.reason}{_image_remark(ex)}"
             for path, ex, sol in zip(paths, extractions, ident.frames, strict=True)]
    statuses = {f.status for f in ident.frames}
    if statuses <= {"no_blips", "too_few_blips"}:
        threshold = min((ex.threshold for ex in extractions), default=5.0)
        hint = (" Too few stars were found: " + _lower_threshold_advice(threshold)
                + "check the images (exposure, focus, lens cap)")
    elif (any("--fov-max-error-deg" in line for line in lines)
          or statuses <= OWN_ADVICE | {"no_blips", "too_few_blips"}):
        # the solver's reasons already say what to try (a mirrored image: flip it; too few
        # stars for the threshold: more stars), and the field advice would contradict them
        hint = ""
    else:
        hint = (f" Check --fov-deg {fov:g} (the horizontal field across the image width, "
                f"degrees) or widen the search with --fov-max-error-deg (now {err:g}; the "
                "solver looks for fields within --fov-deg +- --fov-max-error-deg)")
    return InputError(f"none of the {len(paths)} image(s) was identified: "
                      + "; ".join(lines) + ("." if not hint else ";") + hint)


def calibrate_images(
    paths: Sequence,
    *,
    fov_deg: float,
    fov_max_error_deg: float | None = None,
    epoch=None,
    catalog="hipparcos",
    order: int | None = None,
    distortion: str = "polynomial",
    calibrate_options: Mapping | None = None,
    settings=None,
    max_false_positive: float | None = None,
    max_rounds: int | None = None,
    database=None,
    cache_dir=None,
    progress: Callable[[int, object], None] | None = None,
    notify: Callable[[str], None] | None = None,
    stage_files: Mapping[str, object] | None = None,
) -> ImageCalibration:
    """Extract, identify, calibrate, re-identify and calibrate star images (module docstring).

    Parameters
    ----------
    paths : sequence of path-like
        FITS, TIFF, PNG or JPEG images of one camera (one size); frame ``k`` is
        ``paths[k]``.
    fov_deg : float
        Horizontal field across the image width, degrees.
    fov_max_error_deg : float, optional
        The identification searches ``fov_deg -+ fov_max_error_deg``; default
        ``0.1 fov_deg``.
    epoch : float or str, optional
        Observation epoch; default the mean of the images' times (an error when
        they have none).
    catalog : str or Catalog
        Default Hipparcos.
    order : int, optional
        Polynomial order (required for ``distortion="polynomial"``).
    distortion : {"polynomial", "brown-conrady"}
    calibrate_options : mapping, optional
        More keyword arguments of :func:`calibrate_focal_plane` (``constraints``,
        ``noise_floor``, ``fix``, ``reject_k``, ``kalman``, ``calibration``,
        ``distribution``...).
    settings : ExtractionSettings, optional
    max_false_positive : float, optional
        Identification threshold (default 1e-9).
    max_rounds : int, optional
        Re-identification rounds at most (default 5).
    database : StarDatabase, optional
        An open tetra3rs database covering the field range (reused).
    cache_dir : path-like, optional
        The database cache (default the user cache directory).
    progress : callable, optional
        ``progress(k, extraction)`` after each image (``extraction`` None for an image
        left out).
    notify : callable, optional
        Receives the one message that a database is being built.
    stage_files : mapping, optional
        ``{"identified": PATH, "reidentified": PATH}``: where the caller will write
        the identified and the re-identified star lists (every extracted star, one
        comment line and the header first); the calibrations' messages then name
        those files and lines.

    Returns
    -------
    ImageCalibration

    Raises
    ------
    InputError
        Bad options, an unreadable image (named), images of different sizes, no
        stars in any image, no image identified (each image's reason and what to
        try).
    """
    from ..images.extraction import ExtractionSettings, extract_images
    from ..images.output import extraction_starlist
    from ..stars.lost_in_space import (
        DEFAULT_FOV_TOLERANCE,
        DEFAULT_MAX_FALSE_POSITIVE,
        check_field_range,
        identify_lost_in_space,
        open_database,
    )
    from ..stars.readers import load_catalog
    from .focal_plane import PixelGeometry, calibrate_focal_plane
    from .focal_plane.models import sensor_model
    from .focal_plane.reidentify import DEFAULT_MAX_ROUNDS, calibrate_reidentified

    t_start = time.perf_counter()
    opts = dict(calibrate_options or {})
    for key in ("attitude", "attitude_file", "pixels", "match_radius", "detector_px"):
        if opts.get(key) is not None:
            raise InputError(f"calibrate_images sets {key!r} itself (estimated attitude, "
                             "pixels from the field of view and the image size)")
    fov = float(fov_deg)
    if not (np.isfinite(fov) and 0 < fov < 180):
        raise InputError(f"--fov-deg must be a number of degrees in (0, 180), got {fov_deg!r}")
    err = DEFAULT_FOV_TOLERANCE * fov if fov_max_error_deg is None else float(
        fov_max_error_deg)
    if not (np.isfinite(err) and 0 <= err < fov):
        raise InputError(f"--fov-max-error-deg must be >= 0 and below --fov-deg {fov:g}, got "
                         f"{fov_max_error_deg!r}")
    # the model's options before any image is read
    sensor_model(distortion, order, opts.get("constraints"), fov_deg=fov,
                 distribution=opts.get("distribution", "uniform-angle"),
                 free=opts.get("free", ()))
    paths = check_image_files(paths)
    if not paths:
        raise InputError("no images given")
    # images of several sizes refused before any is extracted, from their headers
    header_sizes: dict = {}
    for p in paths:
        size = header_size(p)
        if size is not None:
            header_sizes.setdefault(size, p)
    _one_size(header_sizes)
    settings = settings or ExtractionSettings()

    # a field range the catalog cannot serve (too wide, too narrow), before the images
    check_field_range(catalog, fov - err, fov + err)

    # -- 1. extract ------------------------------------------------------------------------
    t0 = time.perf_counter()
    failed: list[tuple[Path, str]] = []

    def left_out(k, path, exc):  # an image that cannot be extracted: the others go on
        failed.append((path, str(exc)))
        if progress is not None:
            progress(k, None)

    extractions = extract_images(paths, settings, progress=progress,  # threads over images
                                 on_error=left_out)
    if failed:
        if not extractions:
            if len(failed) == 1:
                raise InputError(failed[0][1])
            raise InputError(f"none of the {len(paths)} images could be extracted: "
                             + "; ".join(m for _, m in failed))
        gone = {p for p, _ in failed}
        paths = [p for p in paths if p not in gone]
    w, h = _size(extractions, paths)
    if not any(len(ex) for ex in extractions):
        other = next((w for ex in extractions for w in ex.warnings if "no stars found" not in w),
                     None)
        raise InputError(f"no stars found in any of the {len(paths)} image(s) (threshold "
                         f"{settings.threshold_sigma:g} sigma"
                         + (f"; {other}" if other else "") + "); "
                         + _lower_threshold_advice(settings.threshold_sigma)
                         + "check the images (exposure, focus, lens cap)")
    starlist = extraction_starlist(extractions)
    notes = []
    # the images left out, then what the extraction says of each image (counted: --strict)
    warnings = [f"{path}: left out of the calibration: {_without_name(msg, path)}"
                for path, msg in failed]
    warnings += [w_ for ex in extractions for w_ in ex.warnings]
    # a centroid fitted beyond the image's edge (a star cut by the edge) is not a position
    # on the image: the extraction leaves it out (its cut outside_image), said per image
    for k, ex in enumerate(extractions):
        n_out = int(ex.rejected.get("outside_image", 0))
        if n_out:
            notes.append(f"{paths[k]}: {n_out} star(s) centred outside the image (a star cut "
                         "by the edge): left out")
    x, y = starlist.x, starlist.y
    outside = (x < -0.5) | (x > w - 0.5) | (y < -0.5) | (y > h - 0.5)
    # the stars on the images, with their lines in a stage file of every star
    inside = np.flatnonzero(~outside)
    files = dict(stage_files or {})
    blips = dataclasses.replace(
        starlist.subset(inside), path=None if files.get("identified") is None else
        Path(files["identified"]), line_numbers=inside + STAGE_FILE_FIRST_LINE)
    ep, epoch_source = images_epoch([ex.image.time for ex in extractions], epoch)
    t1 = time.perf_counter()
    if database is None:
        database = open_database(catalog, min_fov_deg=fov - err, max_fov_deg=fov + err,
                                 epoch=ep, cache_dir=cache_dir, notify=notify)
    t_db = time.perf_counter() - t1

    # -- 2. identify (the database is keyed by the catalog as given: a spec string keys it
    # by file, as alignest identify does) ------------------------------------------------
    cat = load_catalog(catalog)
    pmax = DEFAULT_MAX_FALSE_POSITIVE if max_false_positive is None else max_false_positive
    ident = identify_lost_in_space(
        blips, fov_deg=fov, fov_max_error_deg=err, image_size=(w, h), catalog=catalog,
        epoch=ep, database=database, max_false_positive=pmax, frames=list(range(len(paths))),
        cache_dir=cache_dir, notify=notify, image_size_source="the images")
    ident = in_calibrate_terms(ident)
    if not ident.solved:
        raise _no_image_identified(paths, extractions, ident, fov, err)
    for path, ex, sol in zip(paths, extractions, ident.frames, strict=True):
        if not sol.solved:
            warnings.append(f"{path}: not identified, left out of the calibration: "
                            f"{sol.reason}{_image_remark(ex)}")
    t2 = time.perf_counter()

    # -- 3, 4. calibrate, re-identify, calibrate ---------------------------------------------
    # the pixel geometry of the calibration: the lost-in-space focal length (the solves'
    # median, refined on their stars), not the rough one of --fov-deg, so that nothing
    # reported depends on how rough --fov-deg was; the centre the image centre
    focal_fov, centre = a_priori_camera(fov, w, h)
    lis = ident.focal_px()
    focal = float(lis) if lis is not None and np.isfinite(lis) and lis > 0 else focal_fov
    calibrate = functools.partial(
        calibrate_focal_plane, order=order, distortion=distortion, attitude="estimated",
        catalog=cat, epoch=ep, pixels=PixelGeometry(focal, centre), detector_px=(w, h),
        fov_deg=fov, **opts)
    identified = ident.starlist
    # the first calibration only predicts the stars for the re-identification: unless a
    # floor is given it is weighted by the stated covariances alone (one fit instead of
    # the fit / floor alternation); the final calibration estimates the floor
    first_opts = {} if opts.get("noise_floor") is not None else {"noise_floor": 0.0}
    first = calibrate(identified.subset(np.flatnonzero(identified.identified)), **first_opts)
    t3 = time.perf_counter()
    rounds = DEFAULT_MAX_ROUNDS if max_rounds is None else int(max_rounds)
    reid = calibrate_reidentified(identified, calibrate, cat, image_size=(w, h),
                                  max_rounds=rounds, first=first,
                                  path=files.get("reidentified"))
    t4 = time.perf_counter()
    warnings += list(reid.notes)
    seconds = {"database": t_db, "extract": t1 - t0, "identify": t2 - t1 - t_db,
               "calibrate": t3 - t2, "reidentify": t4 - t3, "total": t4 - t_start}
    return ImageCalibration(
        paths=tuple(paths), extractions=tuple(extractions), starlist=starlist, inside=inside,
        identification=ident, reidentified=reid, fov_deg=fov, fov_max_error_deg=err,
        image_size=(w, h), focal_px=focal_fov, centre=centre, focal_px_start=focal, epoch=ep,
        epoch_source=epoch_source,
        seconds=seconds, warnings=tuple(warnings), notes=tuple(notes),
        left_out=tuple(failed))
