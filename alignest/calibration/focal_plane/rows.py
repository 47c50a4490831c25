"""Steps 1-2 of a focal-plane calibration: the star list's rows in the fit's units, their
catalog stars, the identification of unidentified blips and the frames too sparse for
an estimated attitude."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import InputError, InsufficientDataError
from ...geometry.focal_plane import focal_to_unit
from ...geometry.rotations import nearest_rotation
from ...stars.attitude_file import AttitudeFile
from ...stars.catalog import Catalog
from ...stars.starlist import StarList
from ..focal_plane_identify import (
    DEFAULT_MAG_LIMIT,
    MAG_LIMIT_MARGIN,
    FocalPlaneIdentification,
    identify_blips,
)
from ..screening import duplicate_exclusions, duplicate_rows
from .attitudes import frame_quest
from .records import MAX_FOCAL_PLANE, MIN_STARS_ESTIMATED, PixelGeometry
from .screening import position_exclusions
from .where import frame_lines as _frame_lines
from .where import row_where as _row_where

__all__ = ["Rows", "select_rows", "drop_sparse_frames", "check_match_options",
           "unidentified_summary", "BLIP_EXAMPLES"]

#: unidentified blips named in the one-line summary (the rest: calibration.json, report)
BLIP_EXAMPLES = 3


@dataclass
class Rows:
    """The star list's rows as the later steps use them.

    Attributes
    ----------
    starlist : StarList
        The star list, with the ``star`` of blips identified by matching filled in.
    source : str
        The star list in messages (its path, or ``"the star list"``).
    cat_index : ndarray of int, shape (n,)
        Catalog row of every star-list row (-1: unidentified).
    cat_id : list of str
        The identifier under which the catalog knows it.
    given_ids : ndarray of bool, shape (n,)
        Identified in the star list itself (before matching).
    frame : ndarray of int, shape (n,)
        Frame index of every row (into ``labels``).
    labels : list
        Frame labels in star-list order; ``seen`` maps a label to its index.
    xy, sigma : ndarray
        Points (n, 2) and 1-sigma (n,) in focal-plane units (``sigma`` None without
        a sigma column; with only the covariance columns, the per-axis RMS
        ``sqrt(trace(C) / 2)``, for the QUEST weights).
    cov : ndarray or None
        The covariance columns' 2x2 matrices (n, 2, 2), focal-plane units squared
        (None without them).
    sel : ndarray of int
        Rows that go on to the next step.
    exclusions, notes : list of str
        Rows and frames left out, with the reason; other remarks.
    unidentified, unidentified_lines : list of int, list of str
        The unidentified blips left out (star-list rows) and their lines in
        ``exclusions``: the warnings name them in one line instead
        (:func:`unidentified_summary`).
    identifications : list of FocalPlaneIdentification
    mag_used : float or None
    mag_source : str
    """

    starlist: StarList
    source: str
    cat_index: np.ndarray
    cat_id: list
    given_ids: np.ndarray
    frame: np.ndarray
    labels: list
    seen: dict
    xy: np.ndarray
    sigma: np.ndarray | None
    sel: np.ndarray
    cov: np.ndarray | None = None
    exclusions: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    identifications: list = field(default_factory=list)
    unidentified: list = field(default_factory=list)
    unidentified_lines: list = field(default_factory=list)
    mag_used: float | None = None
    mag_source: str = ""

    @property
    def n_frames(self) -> int:
        return len(self.labels)


def select_rows(starlist: StarList, cat: Catalog, ep: float, *, pixels: PixelGeometry | None,
                attitude_file: AttitudeFile | None, radius: float | None, match_ratio: float,
                mag_limit: float | None, detector: tuple[float, float] | None = None,
                fov_deg: float | None = None) -> Rows:
    """Steps 1, 1b, 2 and 2b: units, repeats and rows outside the detector or far outside
    the field (:func:`~.screening.position_exclusions`), catalog stars, identification,
    unidentified blips.

    Raises
    ------
    InputError
        Unknown identifiers; focal-plane coordinates that look like pixels.
    InsufficientDataError
        No identified star.
    """
    cat_index, cat_id = _resolve(starlist, cat)
    labels_all: list = []
    seen: dict = {}
    for lab in starlist.frame.tolist():
        if lab not in seen:
            seen[lab] = len(labels_all)
            labels_all.append(lab)
    frame_all = np.array([seen[lab] for lab in starlist.frame.tolist()], dtype=np.intp)
    xy_all = starlist.xy if pixels is None else pixels.to_focal(starlist.xy)
    sig_all = None
    if starlist.sigma is not None:
        sig_all = starlist.sigma if pixels is None else starlist.sigma / pixels.focal_px
    cov_all = starlist.covariance
    if cov_all is not None:
        if pixels is not None:
            cov_all = cov_all / pixels.focal_px**2
        if sig_all is None:
            sig_all = np.sqrt(0.5 * (cov_all[:, 0, 0] + cov_all[:, 1, 1]))
    if pixels is None and len(starlist):
        # most rows beyond the limit: pixels given as focal-plane units (a few: wild rows,
        # excluded below)
        size = np.max(np.abs(xy_all), axis=1)
        if float(np.median(size)) > MAX_FOCAL_PLANE:
            i = int(np.argmax(size))
            big = float(size[i])
            raise InputError(
                f"{starlist.where(i)}: x, y reach {big:g}, {np.degrees(np.arctan(big)):.1f} deg "
                "from the boresight in focal-plane units (x = X/f), and most rows lie beyond "
                f"{MAX_FOCAL_PLANE:g}: are they pixels? Give --focal-px F and --centre CX,CY")
    src = str(starlist.path) if starlist.path is not None else "the star list"
    rows = Rows(starlist=starlist, source=src, cat_index=cat_index, cat_id=cat_id,
                given_ids=cat_index >= 0, frame=frame_all, labels=labels_all, seen=seen,
                xy=xy_all, sigma=sig_all, sel=np.zeros(0, dtype=np.intp), cov=cov_all)
    # exact repeats (frame, star, x, y) are not more measurements: out before anything else
    repeats = duplicate_rows(starlist)
    rows.exclusions += duplicate_exclusions(starlist, repeats)
    repeated = repeats >= 0
    cat_index[repeated] = -2  # neither identified nor a blip to identify
    outside, messages = position_exclusions(starlist, xy_all, pixels, detector, fov_deg)
    rows.exclusions += [m for i, m in zip(np.flatnonzero(outside), messages, strict=True)
                        if not repeated[i]]
    cat_index[outside] = -2
    if radius is not None:
        unit_scale = pixels.focal_px if pixels is not None else 1.0
        rows.identifications, rows.mag_used, rows.mag_source = _identify_step(
            starlist, cat, ep, cat_index, frame_all, labels_all, xy_all, sig_all,
            attitude_file, radius / unit_scale, unit_scale, match_ratio, mag_limit, rows.notes)
        matched = [m for m in rows.identifications if m.status == "matched"]
        if matched:
            star = np.array(starlist.star, dtype=object)
            for m in matched:
                star[m.row] = m.star
                cat_index[m.row] = cat.lookup(m.star)
                cat_id[m.row] = m.star
            rows.starlist = starlist = starlist.with_stars(star)
    why_left = {m.row: m for m in rows.identifications}
    for i in np.flatnonzero(cat_index == -1):
        m = why_left.get(int(i))
        extra = "" if m is None else f"; identification: {_short(m, pixels)}"
        line = (f"{_row_where(starlist, int(i))}: unidentified blip: not used (give its "
                f"catalog identifier in the star column{extra})")
        rows.exclusions.append(line)
        rows.unidentified.append(int(i))
        rows.unidentified_lines.append(line)
    rows.sel = np.flatnonzero(cat_index >= 0)
    if rows.sel.size == 0:
        raise InsufficientDataError(f"{starlist.path or 'the star list'}: no identified star")
    return rows


def unidentified_summary(rows: Rows, matching: bool) -> tuple[str | None, bool]:
    """The unidentified blips left out, in one line (not one line per blip: 740 on the ESA
    images), and whether it is a warning or a note.

    Decision: in a star list from ``alignest extract`` (it has the extraction's
    ``sigma_x, sigma_y, rho_xy`` columns; then ``identify``, or the image pipeline)
    detections that match no catalog star are expected -- faint stars below the
    catalog's limit, noise, hot pixels -- so they are a **note**; in any other star
    list (made by hand or by another tool) an empty star column is a row the user
    meant to identify and did not, so they are a **warning** (``--strict`` exits 3).
    Each blip keeps its own line in the report's "Rows and frames not used" and in
    calibration.json's ``exclusions``.

    Parameters
    ----------
    rows : Rows
    matching : bool
        The blips went through ``--match-radius`` identification.

    Returns
    -------
    (str or None, bool)
        The line (None without unidentified blips) and True for a note.
    """
    blips = rows.unidentified
    if not blips:
        return None, False
    sl = rows.starlist
    extracted = sl.covariance is not None
    shown = "; ".join(sl.where(i) + f" (frame {sl.frame[i]!r})" for i in blips[:BLIP_EXAMPLES])
    more = f"; and {len(blips) - BLIP_EXAMPLES} more" if len(blips) > BLIP_EXAMPLES else ""
    text = (f"{rows.source}: {len(blips)} unidentified blip(s) (empty star column) not used: "
            f"{shown}{more} (each with its reason in report.txt and calibration.json's "
            "\"exclusions\")")
    if matching:
        counts: dict[str, int] = {}
        left = set(blips)
        for m in rows.identifications:
            if m.row in left:
                counts[m.status] = counts.get(m.status, 0) + 1
        text += "; --match-radius left them: " + ", ".join(
            f"{n} {s}" for s, n in sorted(counts.items(), key=lambda t: -t[1]))
    if extracted:
        text += ("; expected in an extracted star list (detections that match no catalog "
                 "star: fainter stars, noise, hot pixels)")
        if not matching:
            text += "; --match-radius R identifies them against the catalog"
    else:
        text += ("; give their catalog identifiers in the star column"
                 + ("" if matching else ", or --match-radius R to identify them"))
    return text, extracted


def drop_sparse_frames(rows: Rows, sel: np.ndarray, why: str, *, drop: bool) -> np.ndarray:
    """Steps 5: with an estimated attitude, drop (``drop``) or refuse frames with fewer than
    :data:`MIN_STARS_ESTIMATED` of the rows ``sel``; returns the rows kept.

    Raises
    ------
    InsufficientDataError
        A sparse frame without ``drop``, naming the file, the frame and its lines.
    """
    frame_all, k_all, starlist = rows.frame, rows.n_frames, rows.starlist
    counts = np.bincount(frame_all[sel], minlength=k_all)
    present = np.zeros(k_all, dtype=bool)
    present[frame_all] = True
    bad = np.flatnonzero(present & (counts < MIN_STARS_ESTIMATED))
    if not bad.size:
        return sel
    if not drop:
        k = int(bad[0])
        mine = sel[frame_all[sel] == k]  # the rows that count
        if not mine.size:
            mine = np.flatnonzero(frame_all == k)
        more = f"; {bad.size - 1} more frame(s) like it" if bad.size > 1 else ""
        raise InsufficientDataError(
            f"{rows.source}: frame {rows.labels[k]!r} ({_frame_lines(starlist, mine)}) has "
            f"{int(counts[k])} {why} star(s): with --attitude estimated a frame needs at "
            f"least {MIN_STARS_ESTIMATED} for its three attitude angles{more}. Identify more "
            "stars, remove the frame, or give --drop-sparse-frames")
    for k in bad:
        mine = sel[frame_all[sel] == k]
        if not mine.size:
            mine = np.flatnonzero(frame_all == k)
        rows.exclusions.append(f"{rows.source}: frame {rows.labels[int(k)]!r} "
                               f"({_frame_lines(starlist, mine)}): only {int(counts[k])} {why} "
                               f"star(s), fewer than {MIN_STARS_ESTIMATED}: frame dropped")
    return sel[~np.isin(frame_all[sel], bad)]


def check_match_options(radius, ratio, mag_limit, pixels: PixelGeometry | None
                         ) -> float | None:
    """The match radius in star-list units (None: no identification), options checked."""
    unit = "px" if pixels is not None else "focal-plane units"
    if radius is None:
        r = None
    else:
        try:
            r = float(radius)
        except (TypeError, ValueError):
            raise InputError(f"--match-radius must be a number ({unit}), got {radius!r}") \
                from None
        if not (np.isfinite(r) and r >= 0):
            raise InputError(f"--match-radius must be >= 0 in the star list's units ({unit}; "
                             f"0: no identification), got {radius!r}")
        if pixels is None and r >= 1.0:
            raise InputError(f"--match-radius {radius!r} is in focal-plane units here (x = X/f, "
                             "1 = 45 deg off axis): for pixels give --focal-px F and --centre "
                             "CX,CY")
        r = r if r > 0 else None
    q = float(ratio)
    if not (np.isfinite(q) and q >= 1):
        raise InputError(f"the match ratio must be a number >= 1, got {ratio!r}")
    if mag_limit is not None and not np.isfinite(float(mag_limit)):
        raise InputError(f"--mag-limit must be a finite magnitude, got {mag_limit!r}")
    return r


def _short(m: FocalPlaneIdentification, pixels: PixelGeometry | None) -> str:
    """The reason a blip stayed unidentified, for the exclusion line."""
    unit = "px" if pixels is not None else "focal-plane units"
    if m.status == "no-attitude":
        return m.reason
    if m.status == "none":
        return "no catalog star within the match radius"
    what = {"ambiguous": "ambiguous", "conflict": "another blip claims the same star",
            "taken": f"{m.nearest} is already identified in the frame"}.get(m.status, m.status)
    return (f"{what}, nearest {m.nearest} at {m.distance:.4g} {unit}, runner-up at "
            f"{m.runner_up:.4g} {unit}")


def _identify_step(starlist: StarList, cat: Catalog, ep: float, cat_index: np.ndarray,
                   frame_all: np.ndarray, labels_all: list, xy_all: np.ndarray,
                   sig_all: np.ndarray | None, attitude_file: AttitudeFile | None,
                   radius_fp: float, unit_scale: float, ratio: float,
                   mag_limit: float | None, notes: list[str]
                   ) -> tuple[list[FocalPlaneIdentification], float, str]:
    """Step 2b: a priori attitudes of the frames with unidentified blips, then matching.

    The a priori attitude of a frame is QUEST on its identified stars (at least
    :data:`MIN_STARS_ESTIMATED`, not collinear), which holds the sensor's alignment;
    else, with an attitude file, the file's attitude turned by the mean rotation
    from the file to QUEST over the frames that have both; frames without either
    are noted. Returns the records, the magnitude limit used (None: the catalog has
    no magnitudes) and how it was chosen.
    """
    unid = np.flatnonzero(cat_index == -1)
    ident = np.flatnonzero(cat_index >= 0)
    if not np.any(np.isfinite(cat.mag)):
        mag, how = None, "the catalog has no magnitudes: every star is a candidate"
    elif mag_limit is not None:
        mag, how = float(mag_limit), "given (--mag-limit)"
    else:
        mags = cat.mag[cat_index[ident]] if ident.size else np.zeros(0)
        mags = mags[np.isfinite(mags)]
        if mags.size:
            mag = float(mags.max()) + MAG_LIMIT_MARGIN
            how = (f"the faintest identified star ({mags.max():.2f}) + {MAG_LIMIT_MARGIN:g} "
                   "mag")
        else:
            mag, how = DEFAULT_MAG_LIMIT, "default (no identified star has a magnitude)"
    if unid.size == 0:
        return [], mag, how
    k_all = len(labels_all)
    need = np.unique(frame_all[unid])
    apriori = np.full((k_all, 3, 3), np.nan)
    why: dict[int, str] = {}
    src = str(starlist.path) if starlist.path is not None else "the star list"
    # QUEST on each frame's identified stars: the best prediction where it exists (it
    # holds the attitude and the alignment, and the mean distortion of the frame)
    quest = np.full((k_all, 3, 3), np.nan)
    ok = np.zeros(k_all, dtype=bool)
    if ident.size:
        v = cat.unit_vectors(ep, indices=cat_index[ident])
        w, _ = focal_to_unit(xy_all[ident], jacobian=False)
        weights = np.ones(ident.size) if sig_all is None else sig_all[ident] ** -2.0
        quest, ok = frame_quest(v, w, frame_all[ident], k_all, weights)
    if attitude_file is not None:
        # frames without a QUEST attitude: the file's, turned by the mean rotation from the
        # file to QUEST over the frames that have both (the sensor's alignment, which the
        # file does not hold)
        index = attitude_file.index()
        entry = {k: index.get(labels_all[k]) for k in range(k_all)}
        both = [k for k in range(k_all) if ok[k] and entry[k] is not None]
        turn = np.eye(3)
        if both:
            turn = nearest_rotation(sum(quest[k] @ attitude_file.matrices[entry[k]].T
                                        for k in both))
        for k in need.tolist():
            if ok[k]:
                apriori[k] = quest[k]
            elif entry[k] is None:
                why[k] = f"frame {labels_all[k]!r} is not in the attitude file"
            else:
                apriori[k] = turn @ attitude_file.matrices[entry[k]]
    else:
        counts = np.bincount(frame_all[ident], minlength=k_all)
        for k in need.tolist():
            if ok[k]:
                apriori[k] = quest[k]
            elif counts[k] < MIN_STARS_ESTIMATED:
                why[k] = (f"the a priori attitude comes from QUEST on the frame's identified "
                          f"stars, which needs at least {MIN_STARS_ESTIMATED}; the frame has "
                          f"{int(counts[k])}")
            else:
                why[k] = "the frame's identified stars are collinear (no QUEST attitude)"
    for k, text in why.items():
        mine = unid[frame_all[unid] == k]
        notes.append(f"{src}: frame {labels_all[k]!r} ({_frame_lines(starlist, mine)}): "
                     f"{mine.size} unidentified blip(s) not matched: {text}")
    taken = {(int(frame_all[i]), int(cat_index[i])) for i in ident.tolist()}
    out = identify_blips(starlist, unid, frame_all, xy_all, apriori, cat, ep,
                         radius_fp=radius_fp, mag_limit=mag, taken=taken,
                         unit_scale=unit_scale, ratio=ratio, no_attitude=why)
    return out, mag, how




def _resolve(starlist: StarList, cat: Catalog) -> tuple[np.ndarray, list[str]]:
    """Catalog row of every row (-1 unidentified) and the identifier used.

    Each distinct ``star`` identifier is looked up once; rows it does not resolve go to
    :func:`~alignest.calibration.junocam.resolve_identifiers` (other columns, and the
    error naming file, line and star).
    """
    uniq, inv = np.unique(np.asarray(starlist.star, dtype=str), return_inverse=True)
    found = np.array([cat.lookup(u) if (u and u in cat) else -1 for u in uniq.tolist()],
                     dtype=np.intp)
    index = found[inv]
    ids = [str(u) for u in uniq.tolist()]
    used_id = [ids[j] if index[i] >= 0 else "" for i, j in enumerate(inv.tolist())]
    rest = np.flatnonzero((index < 0) & (np.asarray(starlist.star, dtype=str) != ""))
    if rest.size:
        from ..junocam import resolve_identifiers

        idx2, id2 = resolve_identifiers(starlist.subset(rest), cat)
        index[rest] = idx2
        for k, i in enumerate(rest.tolist()):
            used_id[i] = id2[k]
    return index, used_id


