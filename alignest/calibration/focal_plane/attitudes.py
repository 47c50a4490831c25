"""Step 3 of a focal-plane calibration: each frame's a priori attitude ``A*_k`` (the
attitude file's, checked against QUEST on the frame's own stars, or QUEST itself)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError, InsufficientDataError, UnobservableError
from ...geometry.focal_plane import focal_to_unit
from ...geometry.rotations import rotation_vector_from_matrix
from ...stars.attitude_file import AttitudeFile, matrix_to_quaternion, quaternion_to_matrix
from .records import MIN_STARS_ESTIMATED
from .where import frame_lines, line_of

__all__ = ["Apriori", "apriori_attitudes", "frame_quest", "angle_deg"]


@dataclass(frozen=True)
class Apriori:
    """The a priori attitudes of the frames (step 3).

    Attributes
    ----------
    attitude : ndarray, shape (n_frames, 3, 3)
        ``A*_k``, inertial -> a priori sensor axes (NaN for frames not in the fit).
    sources : list of str
        Where each came from (report text).
    check_deg : ndarray, shape (n_frames,)
        Angle between the attitude file's attitude and QUEST on the frame's own stars,
        degrees (NaN where not checked).
    """

    attitude: np.ndarray
    sources: list
    check_deg: np.ndarray


def apriori_attitudes(rows, v_all: np.ndarray, attitude_file: AttitudeFile | None,
                      tol: float, pixels=None) -> Apriori:
    """Step 3 (module docstring of :mod:`alignest.calibration.focal_plane`).

    Parameters
    ----------
    rows : Rows
        Step 2's rows; ``rows.sel`` are the rows in the fit, ``rows.notes`` gains the
        remarks.
    v_all : ndarray, shape (n, 3)
        Catalog directions of every star-list row (rows in ``rows.sel`` filled in).
    attitude_file : AttitudeFile or None
    tol : float
        Largest accepted angle between the file's attitude and QUEST, degrees.
    pixels : PixelGeometry, optional
        For the words of a mismatch that grows with the distance from the boresight.

    Raises
    ------
    InputError
        An attitude file whose attitude of a frame disagrees with the frame's stars.
    InsufficientDataError
        Without an attitude file, a frame whose stars are collinear.
    """
    sel, frame_all, k_all = rows.sel, rows.frame, rows.n_frames
    starlist, labels_all, src = rows.starlist, rows.labels, rows.source
    xy_all, sig_all = rows.xy, rows.sigma
    w_meas, _ = focal_to_unit(xy_all[sel], jacobian=False)
    weights = (np.ones(sel.size) if sig_all is None else sig_all[sel] ** -2.0)
    quest, quest_ok = frame_quest(v_all[sel], w_meas, frame_all[sel], k_all, weights)
    in_fit = np.zeros(k_all, dtype=bool)
    in_fit[frame_all[sel]] = True
    check = np.full(k_all, np.nan)
    sources = [""] * k_all
    if attitude_file is None:
        n_in = np.bincount(frame_all[sel], minlength=k_all)  # one pass, not one per frame
        for k in np.flatnonzero(in_fit):
            sources[k] = f"QUEST from the frame's {int(n_in[k])} stars"
        lost = np.flatnonzero(in_fit & ~quest_ok)
        if lost.size:
            k = int(lost[0])
            raise InsufficientDataError(
                f"{src}: frame {labels_all[k]!r} "
                f"({frame_lines(starlist, np.flatnonzero(frame_all == k))}): its stars are "
                "collinear, so they cannot fix the frame's attitude (give --attitude-file)")
        return Apriori(quest, sources, check)
    fit_labels = [labels_all[k] for k in np.flatnonzero(in_fit)]
    index = attitude_file.index()  # once: a dict per label made this quadratic in frames
    lacking = [lab for lab in fit_labels if lab not in index]
    where = src
    if lacking:
        first = int(np.flatnonzero(frame_all == rows.seen[lacking[0]])[0])
        where = f"{src}, line {line_of(starlist, first)}" if line_of(starlist, first) else src
    mats, entries = attitude_file.for_frames(fit_labels, starlist=where)
    apriori = np.full((k_all, 3, 3), np.nan)
    apriori[in_fit] = mats
    for k, e in zip(np.flatnonzero(in_fit), entries, strict=True):
        sources[k] = f"attitude file, line {attitude_file.lines[e]}"
    # the check uses the stars the star list identified: blips matched with the
    # file's attitude (--match-radius) agree with it by construction
    chk = sel[rows.given_ids[sel]]
    if chk.size == sel.size:
        q_chk, q_chk_ok = quest, quest_ok
    else:
        q_chk, q_chk_ok = frame_quest(
            v_all[chk], focal_to_unit(xy_all[chk], jacobian=False)[0], frame_all[chk],
            k_all, np.ones(chk.size) if sig_all is None else sig_all[chk] ** -2.0)
        unchecked = np.flatnonzero(in_fit & quest_ok & ~q_chk_ok)
        if unchecked.size:
            rows.notes.append(
                f"{src}: {unchecked.size} frame(s) (e.g. {labels_all[int(unchecked[0])]!r}) "
                f"have fewer than {MIN_STARS_ESTIMATED} stars identified in the star list "
                "itself: their attitude-file entries are not checked (their other stars were "
                "matched with that attitude)")
    both = in_fit & q_chk_ok
    if np.any(both):
        check[both] = angle_deg(apriori[both], q_chk[both])
        bad = np.flatnonzero(both & (check > tol))
        if bad.size:
            k = int(bad[np.argmax(check[bad])])
            e = attitude_file.index()[labels_all[k]]
            n_k = int(np.sum(frame_all[chk] == k))
            more = (f" ({bad.size - 1} other frame(s) exceed the tolerance too)"
                    if bad.size > 1 else "")
            raise InputError(
                f"{attitude_file.where(e)}: the attitude differs by {check[k]:.3g} deg from "
                f"the attitude of the frame's own {n_k} stars (QUEST, tolerance "
                f"{tol:g} deg){more}"
                + _attitude_hint(attitude_file, e, q_chk[k], tol,
                                 _mismatch_growth(rows, v_all, chk[frame_all[chk] == k],
                                                  apriori[k], pixels)
                                 or _common_rotation(apriori[both], q_chk[both], tol, pixels)))
    unused = [lab for lab in attitude_file.labels if lab not in rows.seen]
    if unused:
        rows.notes.append(f"{attitude_file.path}: {len(unused)} frame(s) without stars in the "
                          f"star list, not used (e.g. {unused[:3]})")
    return Apriori(apriori, sources, check)


def frame_quest(v: np.ndarray, w: np.ndarray, frame: np.ndarray, n_frames: int,
                weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """QUEST attitude of every frame with at least two rows (vectorised, padded).

    Parameters
    ----------
    v, w : ndarray, shape (n, 3)
        Catalog (inertial) and measured (sensor) unit vectors.
    frame : ndarray of int, shape (n,)
    n_frames : int
    weights : ndarray, shape (n,)
        ``sigma^-2`` (rad^-2).

    Returns
    -------
    attitude : ndarray, shape (n_frames, 3, 3)
        NaN for frames with fewer than two rows.
    ok : ndarray of bool, shape (n_frames,)
    """
    from ...estimation.attitude import solve_wahba

    counts = np.bincount(frame, minlength=n_frames)
    ok = counts >= 2
    out = np.full((n_frames, 3, 3), np.nan)
    if not np.any(ok):
        return out, ok
    keep = ok[frame]
    fr, vv, ww, aa = frame[keep], v[keep], w[keep], weights[keep]
    idx = np.flatnonzero(ok)
    pos_of = np.full(n_frames, -1)
    pos_of[idx] = np.arange(len(idx))
    f2 = pos_of[fr]
    order = np.argsort(f2, kind="stable")
    c = np.bincount(f2, minlength=len(idx))
    starts = np.concatenate([[0], np.cumsum(c)[:-1]])
    slot = np.arange(len(f2)) - starts[f2[order]]
    n_max = int(c.max())
    ref = np.zeros((len(idx), n_max, 3))
    ref[..., 2] = 1.0
    obs = ref.copy()
    wt = np.zeros((len(idx), n_max))
    ref[f2[order], slot] = vv[order]
    obs[f2[order], slot] = ww[order]
    wt[f2[order], slot] = aa[order]
    try:
        sol = solve_wahba(ref, obs, weights=wt, method="quest")
    except UnobservableError:
        ok2 = ok.copy()
        att = np.full((len(idx), 3, 3), np.nan)
        for j in range(len(idx)):
            try:
                att[j] = solve_wahba(ref[j], obs[j], weights=wt[j], method="quest").attitude
            except UnobservableError:
                ok2[idx[j]] = False
        out[idx] = att
        return out, ok2
    out[idx] = sol.attitude
    return out, ok


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of ``a b^T``, degrees (..., )."""
    return np.degrees(np.linalg.norm(rotation_vector_from_matrix(a @ np.swapaxes(b, -1, -2)),
                                     axis=-1))


def _mismatch_growth(rows, v_all: np.ndarray, mine: np.ndarray, attitude: np.ndarray,
                     pixels) -> str:
    """What the mismatch of a frame's stars with the file's attitude looks like.

    The measured points minus those the file's attitude predicts, ``d = x - focal(A v)``,
    are fitted by a common shift (an attitude error off the boresight), plus a roll
    about it (``J x``, an attitude error about the boresight), plus a scale
    (``a x``: the mismatch grows with the distance from the boresight -- the focal
    length or the star list's scale). Returns the words for a mismatch that the scale
    explains (RMS at least halved by it), else ``""``.
    """
    from ...geometry.focal_plane import unit_to_focal

    if mine.size < 4:
        return ""
    u = np.einsum("ij,rj->ri", attitude, v_all[mine])
    pred, _, ok = unit_to_focal(u, on_invalid="mask", jacobian=False)
    if not np.all(ok):
        return ""
    d = (rows.xy[mine] - pred).ravel()
    x, y = pred[:, 0], pred[:, 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    cols = {"shift": [np.column_stack([one, zero]).ravel(), np.column_stack([zero, one]).ravel()],
            "roll": [np.column_stack([-y, x]).ravel()],
            "scale": [np.column_stack([x, y]).ravel()]}

    def rms(names):
        a = np.column_stack([c for n in names for c in cols[n]])
        coef, *_ = np.linalg.lstsq(a, d, rcond=None)
        return float(np.sqrt(np.mean((d - a @ coef) ** 2))), coef

    r_attitude, _ = rms(["shift", "roll"])
    r_scale, coef = rms(["shift", "roll", "scale"])
    if not r_scale < 0.5 * r_attitude:
        return ""
    s = 1.0 + float(coef[-1])
    if pixels is not None:
        what = (f"the focal length (--focal-px {pixels.focal_px:g}; these stars suggest "
                f"about {pixels.focal_px * s:.6g} px) or the boresight pixel (--centre)")
    else:
        what = "the scale of the star list (x = X/f: the focal length it was made with)"
    return (f"; the mismatch grows with the distance from the boresight (the stars lie at "
            f"{s:.4g} times the distance from it that the file's attitude predicts): {what} "
            "is suspect, as are")


def _common_rotation(file: np.ndarray, quest: np.ndarray, tol: float, pixels) -> str:
    """Words for frames whose stars differ from the file by nearly one common rotation in
    sensor axes (a misalignment beyond the tolerance, or a wrong boresight pixel), else
    ``""``. ``file``, ``quest``: (n, 3, 3) of the frames that have both."""
    if len(file) < 3:
        return ""
    r = rotation_vector_from_matrix(quest @ np.swapaxes(file, -1, -2))  # sensor axes
    mean = np.mean(r, axis=0)
    spread = float(np.max(np.linalg.norm(r - mean, axis=1)))
    size = float(np.linalg.norm(mean))
    if not (np.degrees(size) > tol and spread < 0.2 * size):
        return ""
    text = (f"; the stars of all {len(file)} frames differ from the file by nearly one common "
            f"rotation in sensor axes ({np.degrees(size):.3g} deg, spread "
            f"{np.degrees(spread):.2g} deg): a misalignment of the sensor larger than the "
            "tolerance (--attitude-tolerance-deg)")
    if pixels is not None:
        from ...geometry.focal_plane import unit_to_focal
        from ...geometry.rotations import rotation_matrix

        shift = unit_to_focal(rotation_matrix(mean) @ np.array([0.0, 0.0, 1.0]),
                              jacobian=False)[0]
        cx, cy = np.asarray(pixels.centre) + pixels.focal_px * shift
        text += (f" or a wrong boresight pixel (--centre {pixels.centre[0]:g},"
                 f"{pixels.centre[1]:g}; the stars suggest about {cx:.1f},{cy:.1f})")
    return text + " is suspect, as are"


def _attitude_hint(att: AttitudeFile, entry: int, quest: np.ndarray, tol: float,
                   growth: str = "") -> str:
    """Which misreading of the file would fit the stars (transpose, scalar-first); what
    else is suspect (``growth``: the words of :func:`_mismatch_growth`)."""
    m = att.matrices[entry]
    alternatives = [("the transposed matrix (sensor -> inertial given instead of "
                     "inertial -> sensor)", m.T)]
    if att.form == "quaternion":
        q = matrix_to_quaternion(m)
        # the same four numbers read as scalar-first (q0, q1, q2, q3)
        alternatives.append(("a scalar-first quaternion (q0, q1, q2, q3)",
                             quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]]))))
        alternatives.append(("a scalar-first quaternion of the inverse rotation",
                             quaternion_to_matrix(np.array([q[1], q[2], q[3], q[0]])).T))
    for text, alt in alternatives:
        if float(angle_deg(alt, quest)) <= tol:
            return f"; the stars fit {text}"
    if growth:
        return (f"{growth} the file's attitude, a wrong frame label or wrong star "
                "identifications")
    return ("; the file's attitude, a wrong frame label or wrong star identifications "
            "are suspect")


