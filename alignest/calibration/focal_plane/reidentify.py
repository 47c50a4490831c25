"""Re-identification with the fitted camera (issue 11 item 4).

A first calibration is made from the stars a lost-in-space solve identified: the
stars of its pattern database, the brighter ones, which leave the corners of the
field thin. With that calibration every catalog star is predicted through the
*fitted* model -- each frame's calibrated attitude and the fitted distortion, the
measurement model of Shuster & Lopes 1994, eqs 6, 29 and 46 (or the Brown-Conrady
camera) -- and every blip of the frame is matched again to the predictions
(:func:`alignest.stars.identify.match_points`); then the camera is fitted again
on the new matches. This is repeated until the matched set (the pairs of star-list
row and catalog star) stops changing, at most ``max_rounds`` times; when the cap is
reached the result says so (``converged`` False, and a note in words).

Prediction
    For the frame ``k`` of the calibration with a priori attitude ``A*_k`` and
    parameters ``p_k`` (its own attitude correction ``theta_k`` and the global
    distortion), a catalog direction ``V`` (propagated to the epoch) is predicted
    at ``h(focal(A*_k V); p_k)``, ``h`` the calibrated sensor chain, and turned
    into pixels with the calibration's focal length and centre. Candidates are
    the catalog stars within a cone about the calibrated boresight that holds the
    image's corners (a k-d tree on the catalog's directions, built once per
    catalog and epoch); a prediction counts when it falls on the image (or, for a
    frame of unknown size, inside the bounding box of the star list's blips),
    widened by the match radius.
Matching
    Each blip is matched to the nearest prediction of its frame within the
    radius, one blip per star (``match_points``), with the rule of
    :mod:`~alignest.calibration.focal_plane_identify`: a match whose runner-up is
    within ``ratio`` times the nearest distance is ambiguous even when the
    runner-up lies beyond the radius. The default radius is ``max(1 px, 5 x the
    calibration's RMS)``: at the ESA images' 0.13 px RMS (and 0.15-0.3 px for
    the faintest stars) a star is matched out to about 5 of its sigmas, while a
    chance coincidence with one of the ~300 Hipparcos stars of a 1024 x 768
    frame has a probability of about 1e-3 per blip.
Brightness
    A match must also agree in brightness. The catalog magnitudes of the matched
    stars are regressed on the blips' instrumental magnitudes (``mag`` column;
    a straight line, fitted with 3-sigma clipping, so that a JPEG's gamma is
    absorbed in the slope); a match further than ``max(1 mag, 5 x the robust
    scatter)`` from the line is refused as ``brightness``. Without a ``mag``
    column, or with fewer than 10 matches, there is no brightness check.

The first calibration's matches are re-examined like any other: a blip
identified by the lost-in-space solve that no longer matches (a blend the fitted
model resolves, a mis-centred blip) is dropped.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputError
from ...geometry.focal_plane import unit_to_focal
from ...stars.catalog import Catalog
from ...stars.identify import DEFAULT_AMBIGUITY_RATIO, match_points
from ...stars.starlist import StarList
from .records import FocalPlaneCalibration

__all__ = ["PredictedStars", "Reidentification", "ReidentifiedCalibration",
           "predict_catalog_stars", "reidentify", "calibrate_reidentified",
           "DEFAULT_MAX_ROUNDS", "MIN_RADIUS_PX", "RADIUS_RMS_FACTOR"]

#: re-identification rounds at most (each: match, then fit)
DEFAULT_MAX_ROUNDS = 5
#: the default match radius is max(MIN_RADIUS_PX, RADIUS_RMS_FACTOR x RMS)
MIN_RADIUS_PX = 1.0
RADIUS_RMS_FACTOR = 5.0
#: the brightness check: at least this many matches, tolerance max(MAG_TOLERANCE,
#: MAG_SIGMAS x robust scatter)
MIN_MAG_MATCHES = 10
MAG_TOLERANCE = 1.0
MAG_SIGMAS = 5.0

_TREE_CACHE: dict = {}


@dataclass(frozen=True)
class PredictedStars:
    """The catalog stars predicted on one frame through the calibrated model.

    Attributes
    ----------
    label : int or str
        The frame.
    catalog_rows : ndarray of int, shape (m,)
    xy : ndarray, shape (m, 2)
        Predicted points, the calibration's units (px with pixels).
    """

    label: object
    catalog_rows: np.ndarray
    xy: np.ndarray


@dataclass(frozen=True)
class Reidentification:
    """One round of matching with the fitted model.

    Attributes
    ----------
    round : int
        1 for the match after the first calibration.
    n_matched : int
        Blips matched to a catalog star.
    added, dropped, changed : int
        Matches not in the previous set (new blips), previous matches lost, and
        blips whose star changed.
    statuses : dict of str to int
        Blips by outcome: ``matched``, ``none`` (no prediction within the
        radius), ``ambiguous``, ``conflict`` (another blip is nearer the star),
        ``brightness`` (refused by the brightness check), ``no-frame`` (the frame
        is not in the calibration).
    radius : float
        Match radius (the calibration's units).
    n_predicted : int
        Catalog stars predicted on the frames.
    mag_slope, mag_offset, mag_scatter : float or None
        The brightness relation ``catalog mag = offset + slope x instrumental mag``
        and its robust scatter (mag); None without the check.
    """

    round: int
    n_matched: int
    added: int
    dropped: int
    changed: int
    statuses: dict
    radius: float
    n_predicted: int
    mag_slope: float | None = None
    mag_offset: float | None = None
    mag_scatter: float | None = None

    def to_json(self) -> dict:
        return {k: (float(v) if isinstance(v, float | np.floating) else v)
                for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class ReidentifiedCalibration:
    """The result of :func:`calibrate_reidentified`.

    Attributes
    ----------
    calibration : FocalPlaneCalibration
        The last calibration (on the last matched set).
    first : FocalPlaneCalibration
        The calibration on the star list as given.
    starlist : StarList
        The star list of the last calibration (``star`` from the last match).
    rounds : tuple of Reidentification
    converged : bool
        The last round's matched set equals the one before (False: stopped at
        ``max_rounds``).
    max_rounds : int
    """

    calibration: FocalPlaneCalibration
    first: FocalPlaneCalibration
    starlist: StarList
    rounds: tuple
    converged: bool
    max_rounds: int

    @property
    def notes(self) -> tuple[str, ...]:
        """What to say about the iteration (empty when it converged)."""
        if self.converged:
            return ()
        last = self.rounds[-1]
        return (f"re-identification did not settle in {self.max_rounds} rounds: the last "
                f"round still changed {last.added + last.dropped + last.changed} match(es) "
                f"({last.added} added, {last.dropped} dropped, {last.changed} changed); the "
                "calibration is the one on the last matched set (stars near the match radius "
                "come and go: check the residuals of the faint stars)",)

    def to_json(self) -> dict:
        first = self.first
        return {"converged": bool(self.converged), "max_rounds": int(self.max_rounds),
                "n_rounds": len(self.rounds),
                "first": {"rms": float(first.rms), "n_used": int(first.n_used),
                          "n_discarded": int(first.n_discarded)},
                "rounds": [r.to_json() for r in self.rounds], "notes": list(self.notes)}


def _tree(catalog: Catalog, epoch: float):
    """The catalog's unit vectors at ``epoch`` and a k-d tree on them (cached)."""
    key = (id(catalog), float(epoch))
    hit = _TREE_CACHE.get(key)
    if hit is not None and hit[0] is catalog:
        return hit[1], hit[2]
    from scipy.spatial import cKDTree

    unit = catalog.unit_vectors(epoch)
    tree = cKDTree(unit)
    _TREE_CACHE.clear()  # one catalog at a time: the trees are large
    _TREE_CACHE[key] = (catalog, unit, tree)
    return unit, tree


def _frame_parameters(cal: FocalPlaneCalibration) -> np.ndarray:
    """Full parameter vector of every frame of the calibration, (n_frames, n_full)."""
    est, layout = cal.estimate, cal.layout
    g = np.asarray(est.x, dtype=float)
    if layout.n_free_frame:
        full = layout.full(g, np.asarray(est.frame_values, dtype=float))
    else:
        full = layout.full(g)
    full = np.asarray(full, dtype=float)
    if full.ndim == 1:
        full = np.broadcast_to(full, (len(cal.frames), full.size))
    return full


def _field_box(cal: FocalPlaneCalibration, size, fallback: np.ndarray, margin: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """The frame's area in the calibration's units: ``(lo, hi)`` corners."""
    if size is None:
        lo, hi = fallback
    else:
        w, h = size
        lo, hi = np.array([-0.5, -0.5]), np.array([w - 0.5, h - 0.5])
    return lo - margin, hi + margin


def predict_catalog_stars(cal: FocalPlaneCalibration, catalog: Catalog, *,
                          image_size: tuple[int, int] | Mapping | None = None,
                          mag_limit: float | None = None, margin: float = 0.0,
                          bounds: tuple[np.ndarray, np.ndarray] | None = None,
                          ) -> list[PredictedStars]:
    """Every catalog star on each frame of ``cal``, predicted through the fitted model.

    Parameters
    ----------
    cal : FocalPlaneCalibration
    catalog : Catalog
        The catalog the calibration used (its rows are returned).
    image_size : (W, H) or mapping of frame label to (W, H), optional
        Image sizes in pixels (calibrations in pixels only); without one, the
        ``bounds`` are the field.
    mag_limit : float, optional
        Only stars with ``mag <= mag_limit`` (default every star).
    margin : float
        Widen the field by this much (the calibration's units).
    bounds : (lo, hi), optional
        Field corners (the calibration's units) for frames of unknown size;
        default the bounding box of the calibration's measured points.

    Returns
    -------
    list of PredictedStars
        One per frame of ``cal.frames``, in that order.
    """
    pixels = cal.pixels
    if image_size is not None and pixels is None:
        raise InputError("image sizes need a calibration in pixels (--focal-px, --centre)")
    if bounds is None:
        pts = np.array([[r.x, r.y] for r in cal.residuals]) if cal.residuals else \
            np.zeros((1, 2))
        bounds = (pts.min(axis=0), pts.max(axis=0))
    params = _frame_parameters(cal)
    chain = cal.sensor.chain()
    unit, tree = _tree(catalog, cal.epoch)
    mags = np.asarray(catalog.mag, dtype=float)
    out = []
    for j, fa in enumerate(cal.frames):
        size = image_size.get(fa.label) if isinstance(image_size, Mapping) else image_size
        lo, hi = _field_box(cal, size, bounds, margin)
        corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
        fp = pixels.to_focal(corners) if pixels is not None else corners
        # the distortion moves points by a few per cent at most: a cone 10 % wider holds
        # every star that can land on the frame
        tan_max = 1.1 * float(np.max(np.hypot(fp[:, 0], fp[:, 1]))) + 1e-9
        chord = np.sqrt(2.0 - 2.0 / np.sqrt(1.0 + tan_max**2))
        boresight = np.asarray(fa.attitude, dtype=float)[2]
        cand = np.asarray(tree.query_ball_point(boresight, r=chord), dtype=np.intp)
        if mag_limit is not None and cand.size:
            with np.errstate(invalid="ignore"):
                cand = cand[mags[cand] <= float(mag_limit)]
        if not cand.size:
            out.append(PredictedStars(fa.label, np.zeros(0, np.intp), np.zeros((0, 2))))
            continue
        u = unit[cand] @ np.asarray(fa.apriori, dtype=float).T
        x0, _, front = unit_to_focal(u, on_invalid="mask", jacobian=False)
        cand, x0 = cand[front], x0[front]
        ev = chain.evaluate(x0, params[j], jacobians=False, on_invalid="mask")
        xy = ev.y
        ok = np.all(np.isfinite(xy), axis=1)
        if pixels is not None:
            xy = pixels.to_pixels(xy)
        with np.errstate(invalid="ignore"):
            ok &= np.all((xy >= lo) & (xy <= hi), axis=1)
        out.append(PredictedStars(fa.label, cand[ok], xy[ok]))
    return out


def _robust_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float] | None:
    """``y = a + b x`` fitted with 3-sigma clipping: ``(a, b, robust scatter)``."""
    keep = np.isfinite(x) & np.isfinite(y)
    if keep.sum() < MIN_MAG_MATCHES:
        return None
    a, b = float(np.median(y[keep] - x[keep])), 1.0
    scatter = np.inf
    for _ in range(10):
        if keep.sum() < MIN_MAG_MATCHES:
            return None
        if np.ptp(x[keep]) > 0:
            b, a = (float(v) for v in np.polyfit(x[keep], y[keep], 1))
        r = y - (a + b * x)
        scatter = 1.4826 * float(np.median(np.abs(r[keep] - np.median(r[keep]))))
        new = np.isfinite(r) & (np.abs(r) <= max(3.0 * scatter, 0.05))
        if np.array_equal(new, keep):
            break
        keep = new
    return a, b, scatter


def _instrumental_mags(starlist: StarList) -> np.ndarray | None:
    col = starlist.extra.get("mag") if starlist.extra else None
    if col is None:
        return None
    try:
        return np.array([float(v) if str(v).strip() else np.nan for v in col.tolist()])
    except ValueError:
        return None


def reidentify(cal: FocalPlaneCalibration, starlist: StarList, catalog: Catalog, *,
               image_size: tuple[int, int] | Mapping | None = None,
               radius: float | None = None, ratio: float = DEFAULT_AMBIGUITY_RATIO,
               mag_limit: float | None = None, previous: np.ndarray | None = None,
               round_number: int = 1) -> tuple[StarList, Reidentification]:
    """Match every blip of ``starlist`` to the catalog stars predicted by ``cal``.

    Parameters
    ----------
    cal : FocalPlaneCalibration
        A calibration of (a subset of) the star list's frames, in its units.
    starlist : StarList
        The blips (all of them: identified or not); ``star`` is replaced.
    catalog : Catalog
        The calibration's catalog.
    image_size : (W, H) or mapping of frame label to (W, H), optional
    radius : float, optional
        Match radius (the calibration's units); default ``max(1 px, 5 x cal.rms)``
        (in focal-plane units: ``5 x cal.rms``).
    ratio : float
        Ambiguity ratio (>= 1).
    mag_limit : float, optional
        Faintest catalog star predicted (default every star).
    previous : ndarray of str, optional
        The identifiers before this round (default the star list's), for the
        counts of the record.
    round_number : int

    Returns
    -------
    (StarList, Reidentification)
        The star list with ``star`` set for every matched blip (empty otherwise)
        and the record of the round.
    """
    if radius is None:
        floor = MIN_RADIUS_PX if cal.pixels is not None else 0.0
        radius = max(floor, RADIUS_RMS_FACTOR * float(cal.rms))
    radius = float(radius)
    if not (np.isfinite(radius) and radius > 0):
        raise InputError(f"the re-identification radius must be > 0, got {radius!r}")
    before = np.asarray(starlist.star if previous is None else previous, dtype=object)
    preds = predict_catalog_stars(cal, catalog, image_size=image_size, mag_limit=mag_limit,
                                  margin=radius)
    by_label = {p.label: p for p in preds}
    n = len(starlist)
    status = np.full(n, "no-frame", dtype="<U10")
    cat_row = np.full(n, -1, dtype=np.intp)
    frames = np.asarray(starlist.frame, dtype=object)
    xy = starlist.xy
    for label, p in by_label.items():
        rows = np.flatnonzero(frames == label)
        if not rows.size:
            continue
        if not p.catalog_rows.size:
            status[rows] = "none"
            continue
        res = match_points(xy[rows], p.xy, radius, ratio=ratio)
        st = np.asarray(res.status).astype("<U10")
        d1 = np.asarray(res.distance, dtype=float)
        d2 = np.asarray(res.second_distance, dtype=float)
        # stricter than match_points: a runner-up beyond the radius but within ratio x d1
        st[(st == "matched") & np.isfinite(d2) & (d2 <= ratio * d1)] = "ambiguous"
        status[rows] = st
        m = st == "matched"
        cat_row[rows[m]] = p.catalog_rows[res.index[m]]
    line = None
    inst = _instrumental_mags(starlist)
    if inst is not None:
        m = np.flatnonzero(status == "matched")
        cmag = np.asarray(catalog.mag, dtype=float)[cat_row[m]]
        line = _robust_line(inst[m], cmag)
        if line is not None:
            a, b, s = line
            tol = max(MAG_TOLERANCE, MAG_SIGMAS * s)
            off = np.abs(cmag - (a + b * inst[m]))
            bad = m[np.isfinite(off) & (off > tol)]
            status[bad] = "brightness"
            cat_row[bad] = -1
    matched = status == "matched"
    star = np.full(n, "", dtype=object)
    star[matched] = np.asarray(catalog.ids)[cat_row[matched]]
    had = np.array([bool(str(s)) for s in before])
    added = int(np.sum(matched & ~had))
    dropped = int(np.sum(~matched & had))
    changed = int(np.sum(matched & had & (star != before)))
    uniq, counts = np.unique(status, return_counts=True)
    rec = Reidentification(
        round=int(round_number), n_matched=int(matched.sum()), added=added, dropped=dropped,
        changed=changed, statuses={str(u): int(c) for u, c in zip(uniq, counts, strict=True)},
        radius=radius, n_predicted=int(sum(p.catalog_rows.size for p in preds)),
        mag_offset=None if line is None else line[0],
        mag_slope=None if line is None else line[1],
        mag_scatter=None if line is None else line[2])
    return starlist.with_stars(star), rec


def calibrate_reidentified(starlist: StarList, calibrate: Callable[[StarList],
                           FocalPlaneCalibration], catalog: Catalog, *,
                           image_size: tuple[int, int] | Mapping | None = None,
                           radius: float | None = None,
                           ratio: float = DEFAULT_AMBIGUITY_RATIO,
                           mag_limit: float | None = None,
                           max_rounds: int = DEFAULT_MAX_ROUNDS,
                           first: FocalPlaneCalibration | None = None,
                           on_round: Callable[[Reidentification], None] | None = None,
                           path=None) -> ReidentifiedCalibration:
    """Calibrate, re-identify with the fitted model, calibrate again, until the matches settle.

    Parameters
    ----------
    starlist : StarList
        Every blip; those with a ``star`` are the first calibration's.
    calibrate : callable
        ``calibrate(starlist) -> FocalPlaneCalibration`` (the options of the
        calibration bound, e.g. ``functools.partial(calibrate_focal_plane, ...)``);
        it is given the identified rows only.
    catalog : Catalog
        The catalog ``calibrate`` uses.
    image_size, radius, ratio, mag_limit
        As in :func:`reidentify`.
    max_rounds : int
        Rounds at most (>= 1).
    first : FocalPlaneCalibration, optional
        The first calibration, when already made (on the identified rows of
        ``starlist``).
    on_round : callable, optional
        Called with each round's record (progress messages).
    path : path-like, optional
        The file the re-identified star list will be written to (named in the
        messages of the later calibrations; its rows keep their line numbers).

    Returns
    -------
    ReidentifiedCalibration
    """
    if int(max_rounds) < 1:
        raise InputError(f"max_rounds must be >= 1, got {max_rounds!r}")

    def fit(sl: StarList) -> FocalPlaneCalibration:
        return calibrate(sl.subset(np.flatnonzero(sl.identified)))

    cal0 = fit(starlist) if first is None else first
    cal, current = cal0, starlist
    rounds = []
    converged = False
    for k in range(1, int(max_rounds) + 1):
        new, rec = reidentify(cal, current, catalog, image_size=image_size, radius=radius,
                              ratio=ratio, mag_limit=mag_limit, round_number=k)
        rounds.append(rec)
        if on_round is not None:
            on_round(rec)
        if rec.added == 0 and rec.dropped == 0 and rec.changed == 0:
            converged = True
            break
        current = new if path is None else dataclasses.replace(new, path=Path(path))
        cal = fit(current)
    return ReidentifiedCalibration(calibration=cal, first=cal0, starlist=current,
                                   rounds=tuple(rounds), converged=converged,
                                   max_rounds=int(max_rounds))
