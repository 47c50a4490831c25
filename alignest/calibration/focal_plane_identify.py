"""Identification of the unidentified blips of a focal-plane star list (``--match-radius``).

Step 2b of :func:`~alignest.calibration.focal_plane.calibrate_focal_plane`: for each
frame with unidentified blips and an a priori attitude ``A*_k`` (QUEST on the
frame's identified stars where it has two, else the attitude file's turned by the
mean file -> QUEST rotation of the other frames), every catalog star brighter
than ``mag_limit`` is predicted at ``x = focal(A*_k V)`` (eqs 6, 40; no
distortion, no alignment correction) if it is in front of the sensor
(``W3 > 0``) and inside the field (the bounding box of all the star list's
points, widened by the radius). The blips of the frame are matched to the
frame's predictions by :func:`alignest.stars.identify.match_points` (one blip
per star), with one rule stricter than ``match_points``'s own: a match whose
runner-up is within ``ratio`` times the nearest distance is ambiguous even when
the runner-up lies outside the radius. A blip matched to a catalog star that is
already identified in its frame is left unidentified (status ``"taken"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.focal_plane import unit_to_focal
from ..stars.catalog import Catalog
from ..stars.identify import DEFAULT_AMBIGUITY_RATIO, match_points
from ..stars.starlist import StarList

__all__ = ["FocalPlaneIdentification", "identify_blips", "IDENTIFICATION_STATUSES",
           "DEFAULT_MAG_LIMIT", "MAG_LIMIT_MARGIN", "DEFAULT_AMBIGUITY_RATIO"]

IDENTIFICATION_STATUSES = ("matched", "none", "ambiguous", "conflict", "taken", "no-attitude")
"""``matched``; ``none``: no candidate within the radius; ``ambiguous``: runner-up within
``ratio`` x the nearest distance; ``conflict``: another blip claims the same star;
``taken``: the star is already identified in the frame; ``no-attitude``: the frame has
no a priori attitude to predict with."""

DEFAULT_MAG_LIMIT = 6.5
"""Magnitude limit when no identified star has a catalog magnitude."""
MAG_LIMIT_MARGIN = 0.5
"""Default magnitude limit: the faintest identified star plus this (mag)."""

@dataclass(frozen=True)
class FocalPlaneIdentification:
    """Outcome of matching one unidentified blip (the analogue of JunoCam's
    :class:`~alignest.calibration.junocam.Identification`, per frame).

    Attributes
    ----------
    row, line : int, int or None
        Row of the star list and line of its file.
    frame : int or str
    x, y : float
        The blip, star-list units.
    status : str
        One of :data:`IDENTIFICATION_STATUSES`.
    star : str
        Matched catalog identifier (``""`` unless matched).
    nearest : str
        Nearest predicted catalog star (matched or not; ``""`` if none).
    distance : float
        Distance to the nearest prediction, star-list units (``inf`` if none).
    runner_up : float
        Distance to the second-nearest prediction, star-list units (``inf`` if none).
    mag : float
        Catalog magnitude of the nearest prediction (NaN if none).
    reason : str
        Why the frame could not be matched (``no-attitude``), else ``""``.
    """

    row: int
    line: int | None
    frame: int | str
    x: float
    y: float
    status: str
    star: str
    nearest: str
    distance: float
    runner_up: float
    mag: float
    reason: str = ""

    def describe(self, units: str = "") -> str:
        """One line for the report (``units``: the star list's unit)."""
        u = f" {units}" if units else ""
        where = f"line {self.line}" if self.line is not None else f"row {self.row}"
        head = f"blip ({self.x:.6g}, {self.y:.6g}) at {where}, frame {self.frame!r}"
        near = (f"nearest {self.nearest} (mag {self.mag:.2f}) at {self.distance:.4g}{u}, "
                f"runner-up at {self.runner_up:.4g}{u}")
        if self.status == "matched":
            return f"{head}: identified as {self.star}: {near}"
        if self.status == "no-attitude":
            return f"{head}: not matched: {self.reason}"
        if self.status == "none":
            extra = f" ({near})" if self.nearest else ""
            return f"{head}: no catalog star within the match radius{extra}: stays unidentified"
        why = {"ambiguous": "ambiguous", "conflict": "another blip claims the same star",
               "taken": f"{self.nearest} is already identified in the frame"}[self.status]
        return f"{head}: {why} ({near}): stays unidentified"

    def to_json(self) -> dict:
        def num(v):
            return float(v) if np.isfinite(v) else None

        return {"row": int(self.row), "line": self.line, "frame": self.frame,
                "x": float(self.x), "y": float(self.y), "status": self.status,
                "star": self.star, "nearest": self.nearest, "distance": num(self.distance),
                "runner_up": num(self.runner_up), "mag": num(self.mag), "reason": self.reason}


def _line(starlist: StarList, i) -> int | None:
    return None if starlist.line_numbers is None else int(starlist.line_numbers[int(i)])


def identify_blips(
    starlist: StarList,
    rows: np.ndarray,
    frame_code: np.ndarray,
    xy_fp: np.ndarray,
    apriori: np.ndarray,
    catalog: Catalog,
    epoch: float,
    *,
    radius_fp: float,
    mag_limit: float,
    taken: set[tuple[int, int]],
    unit_scale: float = 1.0,
    ratio: float = DEFAULT_AMBIGUITY_RATIO,
    no_attitude: dict[int, str] | None = None,
) -> list[FocalPlaneIdentification]:
    """Match the unidentified blips ``rows`` to predicted catalog stars, frame by frame.

    Parameters
    ----------
    starlist : StarList
        The star list (lines, x and y for the records).
    rows : ndarray of int
        The unidentified rows to match.
    frame_code : ndarray of int, shape (len(starlist),)
        Frame index of every row (into ``apriori``).
    xy_fp : ndarray, shape (len(starlist), 2)
        Every row's point in focal-plane units (the field is their bounding box).
    apriori : ndarray, shape (n_frames, 3, 3)
        A priori attitude (inertial -> sensor) of every frame; NaN where unknown.
    catalog : Catalog
    epoch : float
        Julian year (proper motion).
    radius_fp : float
        Match radius, focal-plane units (> 0).
    mag_limit : float or None
        Catalog stars with ``mag <= mag_limit`` are predicted; None, or a catalog
        without any magnitude, predicts every star. Candidates come from a cone
        about each frame's boresight that holds the field's bounding box (a
        k-d tree on the catalog directions), so the cost grows with the stars in
        the field, not with the catalog.
    taken : set of (int, int)
        ``(frame code, catalog row)`` of the stars already identified in a frame.
    unit_scale : float
        Star-list units per focal-plane unit (``F`` for pixels, else 1), for the
        distances of the records.
    ratio : float
        Ambiguity ratio (>= 1).
    no_attitude : dict of int to str, optional
        Why a frame has no a priori attitude (for its records).

    Returns
    -------
    list of FocalPlaneIdentification
        One per row of ``rows``, in that order.
    """
    rows = np.asarray(rows, dtype=np.intp)
    no_attitude = no_attitude or {}
    if rows.size == 0:
        return []
    fr = frame_code[rows]
    has_att = np.all(np.isfinite(apriori.reshape(len(apriori), -1)), axis=1)
    active = has_att[fr]
    mags = np.asarray(catalog.mag, dtype=float)
    if mag_limit is None or not np.any(np.isfinite(mags)):
        bright = np.arange(len(mags))  # no magnitude information: every star a candidate
    else:
        with np.errstate(invalid="ignore"):
            bright = np.flatnonzero(np.isfinite(mags) & (mags <= mag_limit))
    lo = np.min(xy_fp, axis=0) - radius_fp
    hi = np.max(xy_fp, axis=0) + radius_fp
    n = rows.size
    status = np.where(active, "none", "no-attitude").astype("<U11")
    cat_row = np.full(n, -1, dtype=np.intp)   # catalog row of the nearest prediction
    d1 = np.full(n, np.inf)
    d2 = np.full(n, np.inf)
    frames = np.unique(fr[active])
    if bright.size and frames.size:
        v = catalog.unit_vectors(epoch, indices=bright)  # (m, 3)
        # a star inside the field's bounding box is within this angle of the boresight:
        # a cone around each frame's boresight (third row of A*_k) preselects them
        corners = np.array([[lo[0], lo[1]], [lo[0], hi[1]], [hi[0], lo[1]], [hi[0], hi[1]]])
        tan_max = float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
        cos_min = 1.0 / np.sqrt(1.0 + tan_max**2)
        chord = np.sqrt(max(0.0, 2.0 - 2.0 * cos_min)) * (1.0 + 1e-9) + 1e-12
        tree = cKDTree(v)
        cones = tree.query_ball_point(apriori[frames, 2, :], r=chord)
        for k, cand in zip(frames.tolist(), cones, strict=True):
            t = np.flatnonzero(active & (fr == k))
            cand = np.asarray(cand, dtype=np.intp)
            if not cand.size:
                continue
            u = v[cand] @ apriori[k].T  # A*_k v, (c, 3)
            front = u[:, 2] > 0.0
            xy, _, ok = unit_to_focal(u[front], on_invalid="mask", jacobian=False)
            with np.errstate(invalid="ignore"):
                inside = ok & np.all((xy >= lo) & (xy <= hi), axis=1)
            if not np.any(inside):
                continue
            rows_cat = bright[cand[front][inside]]
            res = match_points(xy_fp[rows[t]], xy[inside], radius_fp, ratio=ratio)
            status[t] = res.status
            has = res.nearest >= 0
            cat_row[t[has]] = rows_cat[res.nearest[has]]
            d1[t] = np.where(has, res.distance, np.inf)
            d2[t] = np.where(np.isfinite(res.second_distance), res.second_distance, np.inf)
        # stricter than match_points: a runner-up beyond the radius but within ratio x d1
        # still makes the match ambiguous
        status[(status == "matched") & (d2 <= ratio * d1)] = "ambiguous"
        for t in np.flatnonzero(status == "matched"):
            if (int(fr[t]), int(cat_row[t])) in taken:
                status[t] = "taken"
    out = []
    for t, r in enumerate(rows.tolist()):
        j = int(cat_row[t])
        cid = str(catalog.ids[j]) if j >= 0 else ""
        out.append(FocalPlaneIdentification(
            row=int(r), line=_line(starlist, r), frame=starlist.frame[r],
            x=float(starlist.x[r]), y=float(starlist.y[r]), status=str(status[t]),
            star=cid if status[t] == "matched" else "", nearest=cid,
            distance=float(d1[t]) * unit_scale, runner_up=float(d2[t]) * unit_scale,
            mag=float(catalog.mag[j]) if j >= 0 else float("nan"),
            reason=no_attitude.get(int(fr[t]), "no a priori attitude")
            if status[t] == "no-attitude" else ""))
    return out
