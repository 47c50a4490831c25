"""Identification: match measured blips to predicted catalog positions.

Pure geometry on points of any dimension (2-D focal-plane or pixel
coordinates; 3-D unit vectors for catalog cross-identification), vectorised with
:class:`scipy.spatial.cKDTree`.

Rule
----
For each blip, let ``d1`` and ``d2`` be the distances to the nearest and the
second-nearest prediction (of the same group/frame, if groups are given).

* ``d1 > radius``: status ``"none"`` (no candidate).
* ``d2 <= radius`` and ``d2 <= ratio * d1``: status ``"ambiguous"`` -- two
  candidates inside the radius and the nearer is not at least ``ratio`` times
  nearer than the runner-up. Default ``ratio = 2``. (Two coincident
  predictions, ``d1 = d2``, are always ambiguous.)
* otherwise ``"matched"`` to the nearest prediction.

With ``one_to_one=True`` (default) a prediction claimed by several blips goes
to the nearest claimant only if the next claimant is more than ``ratio`` times
farther; the other claimants (all of them otherwise) get status ``"conflict"``.
Blips excluded by ``skip`` (e.g. already identified) get status ``"skipped"``.
Unmatched blips keep ``index = -1``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import InputError
from .catalog import ARCSEC_PER_RAD, Catalog, EpochLike, julian_year
from .starlist import StarList

__all__ = [
    "MatchResult",
    "match_points",
    "identify_starlist",
    "CrossMatch",
    "cross_match",
    "DEFAULT_AMBIGUITY_RATIO",
    "STATUSES",
]

DEFAULT_AMBIGUITY_RATIO = 2.0
"""A match is accepted only if the runner-up inside the radius is more than this
many times farther than the nearest candidate."""

STATUSES = ("matched", "none", "ambiguous", "conflict", "skipped")


@dataclass(frozen=True, eq=False)
class MatchResult:
    """Outcome of :func:`match_points` (one entry per blip).

    Attributes
    ----------
    index : ndarray of int, shape (n_blips,)
        Matched prediction (row of ``predictions``), -1 when not matched.
    distance : ndarray, shape (n_blips,)
        Distance to the nearest prediction of the blip's group, whether or not it
        matched (input units; ``inf`` if the group has no prediction; NaN for
        skipped blips).
    second_distance : ndarray, shape (n_blips,)
        Distance to the second-nearest prediction (``inf`` if none).
    nearest : ndarray of int, shape (n_blips,)
        The nearest prediction, matched or not (-1 if none or skipped).
    status : ndarray of str, shape (n_blips,)
        One of ``STATUSES``.
    radius, ratio : float
        The match radius (input units) and ambiguity ratio used.
    """

    index: np.ndarray
    distance: np.ndarray
    second_distance: np.ndarray
    nearest: np.ndarray
    status: np.ndarray
    radius: float
    ratio: float

    @property
    def matched(self) -> np.ndarray:
        """Boolean mask of matched blips."""
        return self.status == "matched"

    def pairs(self) -> list[tuple[int, int, float]]:
        """``(blip, prediction, distance)`` for every match."""
        return [(int(i), int(self.index[i]), float(self.distance[i]))
                for i in np.flatnonzero(self.matched)]

    def counts(self) -> dict[str, int]:
        """Number of blips per status."""
        return {s: int(np.sum(self.status == s)) for s in STATUSES}

    def report(self, blip_labels: Sequence[str] | None = None,
               prediction_labels: Sequence[str] | None = None) -> str:
        """One line per blip: label, status, matched/nearest prediction and distances."""
        lines = []
        for i in range(len(self.status)):
            blip = blip_labels[i] if blip_labels is not None else f"blip {i}"
            j = int(self.index[i]) if self.index[i] >= 0 else int(self.nearest[i])
            if j >= 0:
                pred = prediction_labels[j] if prediction_labels is not None else f"#{j}"
            else:
                pred = "-"
            lines.append(f"{blip}: {self.status[i]} {pred} distance {self.distance[i]:.6g} "
                         f"(runner-up {self.second_distance[i]:.6g})")
        return "\n".join(lines)


def _check_radius_ratio(radius, ratio) -> tuple[float, float]:
    r = float(radius)
    if not np.isfinite(r) or r <= 0:
        raise InputError(f"radius must be finite and > 0, got {radius!r}")
    q = float(ratio)
    if not np.isfinite(q) or q < 1:
        raise InputError(f"ratio must be finite and >= 1, got {ratio!r}")
    return r, q


def _group_codes(blip_groups, prediction_groups, n_b: int, n_p: int):
    if blip_groups is None and prediction_groups is None:
        return np.zeros(n_b, dtype=np.intp), np.zeros(n_p, dtype=np.intp)
    if blip_groups is None or prediction_groups is None:
        raise InputError("give both blip_groups and prediction_groups, or neither")
    bg = list(np.asarray(blip_groups, dtype=object).tolist())
    pg = list(np.asarray(prediction_groups, dtype=object).tolist())
    if len(bg) != n_b or len(pg) != n_p:
        raise InputError(f"blip_groups needs {n_b} labels and prediction_groups {n_p}, got "
                         f"{len(bg)} and {len(pg)}")
    codes: dict[object, int] = {}
    b = np.array([codes.setdefault(g, len(codes)) for g in bg], dtype=np.intp)
    p = np.array([codes.setdefault(g, len(codes)) for g in pg], dtype=np.intp)
    return b, p


def _nearest_two(blips: np.ndarray, preds: np.ndarray, bcode: np.ndarray, pcode: np.ndarray,
                 active: np.ndarray):
    from scipy.spatial import cKDTree  # 0.3-0.6 s to import: only where stars are matched

    n = blips.shape[0]
    i1 = np.full(n, -1, dtype=np.intp)
    d1 = np.full(n, np.inf)
    d2 = np.full(n, np.inf)
    for g in np.unique(bcode[active]):
        rows = np.flatnonzero(active & (bcode == g))
        cols = np.flatnonzero(pcode == g)
        if cols.size == 0:
            continue
        tree = cKDTree(preds[cols])
        k = min(2, cols.size)
        dist, idx = tree.query(blips[rows], k=k)
        dist = np.asarray(dist).reshape(rows.size, k)
        idx = np.asarray(idx).reshape(rows.size, k)
        i1[rows] = cols[idx[:, 0]]
        d1[rows] = dist[:, 0]
        if k == 2:
            d2[rows] = dist[:, 1]
    return i1, d1, d2


def _classify(i1, d1, d2, active, radius, ratio, one_to_one):
    status = np.full(i1.shape, "none", dtype="<U9")
    status[~active] = "skipped"
    inside = active & (d1 <= radius)
    ambiguous = inside & (d2 <= radius) & (d2 <= ratio * d1)
    status[inside] = "matched"
    status[ambiguous] = "ambiguous"
    if one_to_one:
        claimed = np.flatnonzero(status == "matched")
        uniq, counts = np.unique(i1[claimed], return_counts=True)
        for j in uniq[counts > 1]:
            rivals = claimed[i1[claimed] == j]
            order = rivals[np.argsort(d1[rivals], kind="stable")]
            status[order[1:]] = "conflict"
            if not d1[order[1]] > ratio * d1[order[0]]:
                status[order[0]] = "conflict"
    index = np.where(status == "matched", i1, -1)
    return index, status


def match_points(
    blips: ArrayLike,
    predictions: ArrayLike,
    radius: float,
    *,
    ratio: float = DEFAULT_AMBIGUITY_RATIO,
    one_to_one: bool = True,
    skip: ArrayLike | None = None,
    blip_groups: Sequence | None = None,
    prediction_groups: Sequence | None = None,
) -> MatchResult:
    """Match blips to the nearest predicted position within ``radius``.

    Parameters
    ----------
    blips : array_like, shape (n, d)
        Measured positions (any units, e.g. pixels).
    predictions : array_like, shape (m, d)
        Predicted positions of catalog stars, same units.
    radius : float
        Maximum match distance (same units).
    ratio : float, optional
        Ambiguity ratio (>= 1; see the module docstring). Default 2.
    one_to_one : bool, optional
        Resolve predictions claimed by several blips (default True).
    skip : array_like of bool, shape (n,), optional
        Blips not to match (status ``"skipped"``), e.g. already identified ones.
    blip_groups, prediction_groups : sequence, optional
        Group (frame) labels; a blip is only matched to predictions of its own
        group.

    Returns
    -------
    MatchResult
    """
    r, q = _check_radius_ratio(radius, ratio)
    b = as_finite_array(blips, "blips")
    p = as_finite_array(predictions, "predictions")
    if b.ndim != 2 or p.ndim != 2 or b.shape[1] != p.shape[1]:
        raise InputError(f"blips (n, d) and predictions (m, d) must be 2-D with the same d, "
                         f"got shapes {b.shape} and {p.shape}")
    n = b.shape[0]
    active = np.ones(n, dtype=bool)
    if skip is not None:
        s = np.asarray(skip, dtype=bool)
        if s.shape != (n,):
            raise InputError(f"skip must have shape ({n},), got {s.shape}")
        active &= ~s
    bcode, pcode = _group_codes(blip_groups, prediction_groups, n, p.shape[0])
    i1, d1, d2 = _nearest_two(b, p, bcode, pcode, active)
    index, status = _classify(i1, d1, d2, active, r, q, one_to_one)
    d1 = np.where(active, d1, np.nan)
    d2 = np.where(active, d2, np.nan)
    i1 = np.where(active, i1, -1)
    return MatchResult(index=index, distance=d1, second_distance=d2, nearest=i1,
                       status=status, radius=r, ratio=q)


def identify_starlist(
    starlist: StarList,
    predicted_xy: ArrayLike,
    predicted_ids: Sequence[str],
    radius: float,
    *,
    ratio: float = DEFAULT_AMBIGUITY_RATIO,
    predicted_frames: Sequence | None = None,
    one_to_one: bool = True,
) -> tuple[StarList, MatchResult]:
    """Identify the unidentified blips of a star list from predicted positions.

    Parameters
    ----------
    starlist : StarList
        Blips; rows that already have a ``star`` are left alone (``"skipped"``).
    predicted_xy : array_like, shape (m, 2)
        Predicted positions of catalog stars in the star list's coordinates.
    predicted_ids : sequence of str, length m
        Their catalog identifiers.
    radius : float
        Match radius (star-list units, e.g. pixels).
    ratio : float, optional
        Ambiguity ratio (module docstring).
    predicted_frames : sequence, optional
        Frame label of each prediction; then blips match only predictions of
        their own ``frame``. Default: all predictions are candidates for all blips.
    one_to_one : bool, optional
        See :func:`match_points`.

    Returns
    -------
    StarList
        A copy with the matched blips' ``star`` filled in.
    MatchResult
        Per-blip outcome.
    """
    if not isinstance(starlist, StarList):
        raise InputError(f"identify_starlist needs a StarList, got {type(starlist).__name__}")
    ids = list(predicted_ids)
    pred = as_finite_array(predicted_xy, "predicted_xy", last_dim=2)
    if pred.ndim != 2 or len(ids) != pred.shape[0]:
        raise InputError(f"predicted_xy has {pred.shape[0] if pred.ndim == 2 else '?'} rows but "
                         f"predicted_ids has {len(ids)} entries")
    groups = {} if predicted_frames is None else {
        "blip_groups": starlist.frame, "prediction_groups": predicted_frames}
    result = match_points(starlist.xy, pred, radius, ratio=ratio, one_to_one=one_to_one,
                          skip=starlist.identified, **groups)
    star = starlist.star.astype(object)
    for i, j, _ in result.pairs():
        star[i] = ids[j]
    return starlist.with_stars(star), result


# --------------------------------------------------------------- catalog cross-match
@dataclass(frozen=True, eq=False)
class CrossMatch:
    """Outcome of :func:`cross_match` (one entry per source star).

    Attributes
    ----------
    source_index : ndarray of int, shape (n,)
        Rows of the source catalog that were matched.
    target_index : ndarray of int, shape (n,)
        Matched target rows (-1 when not matched).
    separation_rad : ndarray, shape (n,)
        Angular distance to the nearest target star (rad), matched or not.
    second_separation_rad : ndarray, shape (n,)
        Angular distance to the runner-up (rad).
    status : ndarray of str, shape (n,)
        As in :class:`MatchResult`.
    source_ids, target_ids : ndarray of str, shape (n,)
        Identifiers (``""`` for unmatched targets).
    epoch : float
        Epoch (Julian year) at which positions were compared.
    """

    source_index: np.ndarray
    target_index: np.ndarray
    separation_rad: np.ndarray
    second_separation_rad: np.ndarray
    status: np.ndarray
    source_ids: np.ndarray
    target_ids: np.ndarray
    epoch: float

    @property
    def matched(self) -> np.ndarray:
        return self.status == "matched"

    @property
    def separation_arcsec(self) -> np.ndarray:
        return self.separation_rad * ARCSEC_PER_RAD


def _chord_to_angle(chord: np.ndarray) -> np.ndarray:
    """Angle (rad) subtended by a chord between unit vectors; inf stays inf."""
    with np.errstate(invalid="ignore"):
        angle = 2.0 * np.arcsin(np.minimum(chord / 2.0, 1.0))
    return np.where(np.isinf(chord), np.inf, angle)


def cross_match(
    source: Catalog,
    target: Catalog,
    radius_rad: float,
    *,
    epoch: EpochLike = 2000.0,
    source_indices: ArrayLike | None = None,
    ratio: float = DEFAULT_AMBIGUITY_RATIO,
    one_to_one: bool = True,
) -> CrossMatch:
    """Cross-identify catalog stars by position at a common epoch.

    Both catalogs are propagated to ``epoch`` (:meth:`Catalog.unit_vectors`, no
    aberration) and each source star is matched to the nearest target star by the
    rule of the module docstring, with angular separations.

    Parameters
    ----------
    source, target : Catalog
        E.g. BSC5 (source) and Hipparcos (target).
    radius_rad : float
        Maximum separation (rad).
    epoch : float or str, optional
        Comparison epoch; default J2000.0.
    source_indices : array_like of int, optional
        Only these source rows (default all).
    ratio, one_to_one
        As in :func:`match_points`.

    Returns
    -------
    CrossMatch
    """
    r, q = _check_radius_ratio(radius_rad, ratio)
    if r > np.pi:
        raise InputError(f"radius_rad must be <= pi, got {radius_rad!r}")
    t_epoch = julian_year(epoch)
    src_idx = (np.arange(len(source)) if source_indices is None
               else np.asarray(source_indices, dtype=np.intp).ravel())
    us = source.unit_vectors(t_epoch, indices=src_idx)
    ut = target.unit_vectors(t_epoch)
    n = src_idx.size
    zeros = np.zeros(n, dtype=np.intp)
    active = np.ones(n, dtype=bool)
    i1, c1, c2 = _nearest_two(us, ut, zeros, np.zeros(len(target), dtype=np.intp), active)
    s1, s2 = _chord_to_angle(c1), _chord_to_angle(c2)
    index, status = _classify(i1, s1, s2, active, r, q, one_to_one)
    tids = np.where(index >= 0, target.ids[np.maximum(index, 0)], "")
    return CrossMatch(source_index=src_idx, target_index=index, separation_rad=s1,
                      second_separation_rad=s2, status=status,
                      source_ids=source.ids[src_idx], target_ids=tids, epoch=t_epoch)
