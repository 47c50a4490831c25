"""Steps 1b and 2c of a focal-plane calibration: rows that must not enter the fit, found
and reported before it (issue 12, item 3).

One wild row is enough to wreck a least-squares fit that starts from it: a blip at
``x = 1e9`` px is 90 degrees off the boresight, pulls the frame's QUEST attitude by
degrees, and the distortion polynomial, evaluated so far out, bends to meet it
(a10 = -2.24 for a truth of 2e-4, RMS 30 px, and the outlier rule then rejects good
rows). So, before anything is fitted:

**1b. Position** (:func:`position_exclusions`). A row outside the detector, when
its size is known (``detector_px``, pixel centres ``0 .. W - 1``, edges at -0.5 and
``W - 0.5``), is excluded. Without it, a row farther from the boresight than
:data:`FAR_FACTOR` times the half-diagonal of the field (``fov_deg``) -- or, with
no field given, beyond :data:`~.records.MAX_FOCAL_PLANE` focal-plane units (72
degrees off axis) -- is *far outside the field* and excluded.

**2c. Angles** (:func:`inconsistent_rows`). The angle between two stars of one
frame does not depend on the attitude: measured (from ``x, y``) and catalogued it
must agree, up to the noise and the distortion. For every frame of three or more
rows the disagreement ``d_ij = |angle(w_i, w_j) - angle(v_i, v_j)|`` of every pair
is compared with ``T = K * median`` (the median over every pair of the star list,
``K =`` :data:`INCONSISTENT_FACTOR`; at least ``K`` times the median stated
sigma). The row that disagrees beyond ``T`` with more than half of the frame's
other rows is excluded, and the test repeated, so a few wild rows among good ones
go and good ones stay. If more than half of a frame would go, nothing is excluded
and the frame is noted instead; so is a frame whose stars are more than
:data:`SPAN_FACTOR` times farther apart in the catalog than as measured (several
exposures under one label, or a wrong scale), which is then not tested.
The QUEST attitudes of step 3 -- the start of the fit and the check of
an attitude file -- are then computed without the wild rows: the start is robust
to them. Frames of two rows cannot say which of the two is wild; the fit's
outlier rule deals with those.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from ...geometry.focal_plane import focal_to_unit
from ...stars.starlist import StarList
from .records import MAX_FOCAL_PLANE, PixelGeometry
from .where import frame_lines, row_where

__all__ = ["position_exclusions", "inconsistent_rows", "check_detector", "FAR_FACTOR",
           "INCONSISTENT_FACTOR"]

#: a row farther from the boresight than this many half-diagonals of the field is far
#: outside it
FAR_FACTOR = 2.0
#: a pair of stars disagrees when its angle differs from the catalog's by more than this
#: many times the median disagreement of all pairs: gross errors only (a row 50 sigma off
#: is left to the fit's outlier rule; one 300 px off on a 5800 px focal length is not)
INCONSISTENT_FACTOR = 100.0
#: a frame whose stars are this many times farther apart in the catalog than as measured
#: holds several exposures (or a wrong scale)
SPAN_FACTOR = 1.5
#: at most this many reference rows per frame in the pair test (cost n x 400)
_MAX_REFERENCES = 400
#: frames of the pair test are padded into batches of at most this many pairs
_BATCH_PAIRS = 1_000_000


def check_detector(detector, pixels: PixelGeometry | None) -> tuple[float, float] | None:
    """``--detector-size W,H`` (alias ``--detector-px``) checked: two positive finite numbers, and
    pixels given."""
    if detector is None:
        return None
    try:
        w, h = (float(v) for v in detector)
    except (TypeError, ValueError):
        raise InputError(f"--detector-size must be two numbers W,H (px), got {detector!r}") \
            from None
    if not (np.isfinite(w) and np.isfinite(h) and w > 0 and h > 0):
        raise InputError(f"--detector-size must be two positive numbers W,H (px), got "
                         f"{detector!r}")
    if pixels is None:
        raise InputError("--detector-size W,H needs pixel coordinates: give --focal-px F and "
                         "--centre CX,CY")
    return w, h


def position_exclusions(starlist: StarList, xy_fp: np.ndarray, pixels: PixelGeometry | None,
                        detector: tuple[float, float] | None, fov_deg: float | None
                        ) -> tuple[np.ndarray, list[str]]:
    """Step 1b: rows outside the detector or far outside the field.

    Returns
    -------
    out : ndarray of bool, shape (n,)
        The rows to exclude.
    messages : list of str
        One per excluded row.
    """
    n = len(starlist)
    out = np.zeros(n, dtype=bool)
    msgs: list[str] = []
    if not n:
        return out, msgs
    units = "px" if pixels is not None else "focal-plane units"
    if detector is not None:
        w, h = detector
        x, y = np.asarray(starlist.x, dtype=float), np.asarray(starlist.y, dtype=float)
        out = (x < -0.5) | (x > w - 0.5) | (y < -0.5) | (y > h - 0.5)
        for i in np.flatnonzero(out):
            msgs.append(f"{row_where(starlist, int(i))}: ({x[i]:g}, {y[i]:g}) px is outside the "
                        f"{w:g} x {h:g} px detector (--detector-size): excluded before the fit")
        return out, msgs
    r = np.hypot(xy_fp[:, 0], xy_fp[:, 1])
    if fov_deg is not None:
        limit = FAR_FACTOR * np.sqrt(2.0) * np.tan(np.radians(fov_deg) / 2)
        field = (f"far outside the {fov_deg:g}-degree field (beyond {FAR_FACTOR:g} x its "
                 "half-diagonal)")
    else:
        limit = MAX_FOCAL_PLANE
        field = (f"far outside any field (beyond {MAX_FOCAL_PLANE:g} focal-plane units, "
                 f"{np.degrees(np.arctan(MAX_FOCAL_PLANE)):.0f} deg; --fov-deg or "
                 "--detector-size sets a tighter limit)")
    out = ~(r <= limit)
    for i in np.flatnonzero(out):
        msgs.append(f"{row_where(starlist, int(i))}: ({starlist.x[i]:g}, {starlist.y[i]:g}) "
                    f"{units} is {np.degrees(np.arctan(r[i])):.4g} deg from the boresight, "
                    f"{field}: excluded before the fit (a wild measurement?)")
    return out, msgs


def _chord_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between the unit vectors ``a`` (..., n, 3) and ``b`` (..., m, 3), rad,
    (..., n, m): ``2 asin(c / 2)`` of the chord ``c = sqrt(2 - 2 a.b)`` (one matrix
    product; for pairs closer than 1e-4 rad the angle is good to about 1e-12 rad)."""
    dot = a @ np.swapaxes(b, -1, -2)
    half = 0.5 * np.sqrt(np.maximum(2.0 - 2.0 * dot, 0.0))
    return 2.0 * np.arcsin(np.minimum(half, 1.0))


def _references(n: int) -> np.ndarray:
    if n <= _MAX_REFERENCES:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, _MAX_REFERENCES).round().astype(np.intp))


def _disagreements(groups: list[np.ndarray], w_all: np.ndarray, v_all: np.ndarray):
    """Batches of frames: ``(gs, ref, d, measured_max, catalog_max)`` with ``gs`` the
    frames' rows (all of one size ``n``), ``d`` (b, n, r) the pairs'
    ``|angle_measured - angle_catalog|`` (NaN for a row with itself), ``ref`` (r,) the
    reference rows (all, or :data:`_MAX_REFERENCES` of a big frame, alone in its batch)
    and the largest measured and catalog angle of each frame (b,). A batch holds at
    most ``_BATCH_PAIRS`` pairs."""
    out = []
    by_size: dict[int, list[np.ndarray]] = {}
    for g in groups:
        by_size.setdefault(int(g.size), []).append(g)
    for n, gs in sorted(by_size.items()):
        ref = _references(n)
        b = max(1, _BATCH_PAIRS // (n * ref.size))
        self_pair = np.arange(n)[:, None] == ref[None, :]
        for i in range(0, len(gs), b):
            batch = gs[i:i + b]
            idx = np.stack(batch)  # (b, n)
            meas = _chord_angles(w_all[idx], w_all[idx[:, ref]])
            cat = _chord_angles(v_all[idx], v_all[idx[:, ref]])
            d = np.abs(meas - cat)
            d[:, self_pair] = np.nan
            out.append((batch, ref, d, meas.max(axis=(1, 2)), cat.max(axis=(1, 2))))
    return out


def _wild(bad: np.ndarray, ref: np.ndarray) -> list[int]:
    """The rows (indices into the frame) removed one at a time while one disagrees beyond
    the threshold with more than half of the frame's other (reference) rows left."""
    n = bad.shape[0]
    alive = np.ones(n, dtype=bool)
    ref_alive = np.ones(ref.size, dtype=bool)
    gone: list[int] = []
    while True:
        others = np.sum(ref_alive) - np.isin(np.arange(n), ref[ref_alive])
        c = np.where(alive, np.sum(bad[:, ref_alive], axis=1), -1)
        i = int(np.argmax(c))
        if not (alive[i] and c[i] > 0.5 * others[i]):
            return gone
        gone.append(i)
        alive[i] = False
        ref_alive &= ref != i
        if np.sum(alive) < 2:
            return gone


def inconsistent_rows(rows, v_all: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Step 2c (module docstring): the rows of ``sel`` kept; the excluded ones reported in
    ``rows.exclusions``, frames of mostly disagreeing pairs in ``rows.notes``.

    Parameters
    ----------
    rows : Rows
    v_all : ndarray, shape (n, 3)
        Catalog directions (rows of ``sel`` filled in).
    sel : ndarray of int
        Rows to test.
    """
    frame = rows.frame[sel]
    counts = np.bincount(frame, minlength=rows.n_frames)
    w_all = np.full((len(rows.starlist), 3), np.nan)
    w_all[sel] = focal_to_unit(rows.xy[sel], jacobian=False)[0]
    order = sel[np.argsort(frame, kind="stable")]
    starts = np.concatenate([[0], np.cumsum(counts)])
    groups = [order[starts[k]:starts[k + 1]] for k in np.flatnonzero(counts >= 2)]
    if not groups:
        return sel
    batches, pooled = [], []
    for gs, ref, d, mmax, cmax in _disagreements(groups, w_all, v_all):
        spanned = cmax > SPAN_FACTOR * mmax + 1e-3
        for j in np.flatnonzero(spanned):
            # stars far apart in the sky, close on the detector: not one exposure
            g = gs[j]
            k = int(rows.frame[g[0]])
            rows.notes.append(
                f"{rows.source}: frame {rows.labels[k]!r} ({frame_lines(rows.starlist, g)}): "
                f"its {g.size} stars are up to {np.degrees(cmax[j]):.3g} deg apart in "
                f"the catalog but at most {np.degrees(mmax[j]):.3g} deg apart as "
                "measured: several exposures under one frame label, wrong identifications, "
                "or a wrong --focal-px?")
        batches.append((gs, ref, d, spanned))
        rest = d[~spanned]
        pooled.append(rest[np.isfinite(rest)])
    pooled = np.concatenate(pooled)
    if not pooled.size:
        return sel
    med = float(np.median(pooled))
    floor = 0.0
    if rows.sigma is not None:
        floor = INCONSISTENT_FACTOR * float(np.median(rows.sigma[sel]))
    thr = max(INCONSISTENT_FACTOR * med, floor, 1e-9)
    drop: list[int] = []
    for gs, ref, d, spanned in batches:
        if d.shape[1] < 3:
            continue
        bad = d > thr  # NaN (a row with itself) compares False
        # only frames where a row disagrees with most of the others are looked at
        candidates = np.any(np.sum(bad, axis=2) > 0.5 * (ref.size - 1), axis=1) & ~spanned
        for j in np.flatnonzero(candidates):
            g = gs[j]
            gone = _wild(bad[j], ref)
            if not gone:
                continue
            if 2 * len(gone) > g.size:  # most of the frame: not a few wild rows
                k = int(rows.frame[g[0]])
                rows.notes.append(
                    f"{rows.source}: frame {rows.labels[k]!r} "
                    f"({frame_lines(rows.starlist, g)}): the angles between its {g.size} "
                    "stars disagree with the catalog's for most pairs (median "
                    f"{np.degrees(np.nanmedian(d[j])):.3g} deg, beyond "
                    f"{np.degrees(thr):.3g} deg): several exposures under one frame label, "
                    "wrong identifications, or a wrong --focal-px?")
                continue
            for i in gone:
                row = int(g[i])
                di = d[j, i][ref != i]
                n_bad = int(np.sum(di > thr))
                rows.exclusions.append(
                    f"{row_where(rows.starlist, row)}: its angles to the frame's other stars "
                    f"disagree with the catalog's by a median "
                    f"{np.degrees(np.nanmedian(di)):.3g} deg, beyond {np.degrees(thr):.3g} deg "
                    f"({INCONSISTENT_FACTOR:g} x the median of all pairs) for {n_bad} of "
                    f"{di.size}: excluded before the fit (a wild measurement or a wrong "
                    "identification)")
                drop.append(row)
    if not drop:
        return sel
    return sel[~np.isin(sel, drop)]
