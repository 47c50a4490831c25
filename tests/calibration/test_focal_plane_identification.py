"""Focal-plane calibration: identification of unidentified blips (``match_radius``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane_report import format_report
from alignest.errors import InputError, InsufficientDataError
from alignest.geometry.focal_plane import unit_to_focal
from alignest.stars.starlist import StarList, read_starlist, write_starlist

from .test_focal_plane_calibration import EPOCH, _simulate, _z_scores

RADIUS = 0.005  # focal-plane units, 0.29 deg: the a priori predictions are good to ~1e-3


@pytest.fixture(scope="module")
def hip():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="module")
def sim(tmp_path_factory, hip):
    return _simulate(tmp_path_factory.mktemp("fp_ident"), hip)


def _blank(sl: StarList, fraction=0.2, seed=5, path=None):
    """``sl`` with the star of ``fraction`` of the rows removed; the blanked rows."""
    rows = np.sort(np.random.default_rng(seed).choice(len(sl), int(fraction * len(sl)),
                                                      replace=False))
    star = np.array(sl.star, dtype=object)
    star[rows] = ""
    out = sl.with_stars(star)
    if path is not None:
        out = read_starlist(write_starlist(path, out))
    return out, rows


def _add_rows(sl: StarList, xy, star):
    """``sl`` with extra rows in frame 0 (sigma of the first row)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = xy.shape[0]
    return StarList(x=np.concatenate([sl.x, xy[:, 0]]), y=np.concatenate([sl.y, xy[:, 1]]),
                    star=np.concatenate([np.array(sl.star, dtype=object), star]),
                    sigma=np.concatenate([sl.sigma, np.full(n, sl.sigma[0])]),
                    frame=np.concatenate([np.array(sl.frame, dtype=object),
                                          np.zeros(n, dtype=object)]))


@pytest.mark.parametrize("attitude,with_file", [("known", True), ("estimated", False),
                                                ("estimated", True)])
def test_matching_recovers_the_identifiers_and_the_truth(tmp_path, sim, hip, attitude,
                                                         with_file):
    truth, sl, att = sim
    blanked, rows = _blank(sl, path=tmp_path / "blank.csv")
    assert 0.18 < rows.size / len(sl) < 0.22
    kw = dict(order=3, attitude=attitude, attitude_file=att if with_file else None,
              catalog=hip, epoch=EPOCH)
    cal = calibrate_focal_plane(blanked, match_radius=RADIUS, **kw)
    ids = {m.row: m for m in cal.identifications}
    assert sorted(ids) == rows.tolist()  # one record per unidentified blip
    matched = [m for m in ids.values() if m.status == "matched"]
    assert all(m.star == sl.star[m.row] for m in matched)  # none wrong
    assert len(matched) >= 0.95 * rows.size
    assert all(m.distance < RADIUS and m.runner_up > 2 * m.distance for m in matched)
    assert all(m.line == blanked.line_numbers[m.row] for m in matched)
    # the matched rows are in the fit, under their catalog identifier
    res = {r.row: r for r in cal.residuals}
    assert all(m.row in res and res[m.row].star == m.star for m in matched)
    assert cal.n_used + cal.n_discarded == len(sl) - (rows.size - len(matched))
    z, zf = _z_scores(cal, truth)
    assert np.all(np.abs(z) < 4.0) and (zf.size == 0 or np.all(np.abs(zf) < 4.0))
    # the same data, the same fit: identical to the fully identified list when all match
    if len(matched) == rows.size:
        full = calibrate_focal_plane(sl, **kw)
        for n in cal.names:
            assert cal.values[n] == pytest.approx(full.values[n], rel=1e-9, abs=1e-15)
    # without matching (None or 0) the blanked rows are excluded as before
    for off in (None, 0.0):
        plain = calibrate_focal_plane(blanked, match_radius=off, **kw)
        assert plain.identifications == () and plain.match_radius is None
        assert plain.n_used + plain.n_discarded == len(sl) - rows.size
        assert sum("unidentified blip: not used" in e for e in plain.exclusions) == rows.size
        assert "identifications" not in plain.to_json()
        assert "Identification of unidentified blips" not in format_report(plain)


def _apriori(sl, hip, frame=0):
    """The a priori attitude identification uses for ``frame`` (which has identified
    stars): QUEST on them (it holds the alignment, which the attitude file lacks)."""
    from alignest.calibration.focal_plane import frame_quest
    from alignest.geometry.focal_plane import focal_to_unit

    rows = np.flatnonzero((np.asarray(sl.frame, dtype=int) == frame)
                          & np.array([bool(x) for x in sl.star]))
    v = hip.unit_vectors(EPOCH, indices=[hip.lookup(str(x)) for x in sl.star[rows]])
    w, _ = focal_to_unit(sl.xy[rows], jacobian=False)
    q, ok = frame_quest(v, w, np.zeros(rows.size, dtype=int), 1, np.ones(rows.size))
    assert ok[0]
    return q[0]


def _predictions(sl, att, hip, frame=0, mag=6.3):
    """Frame ``frame``'s catalog stars predicted with the a priori attitude, not in the list."""
    bright = np.flatnonzero(hip.mag <= mag)
    u = hip.unit_vectors(EPOCH, indices=bright) @ _apriori(sl, hip, frame).T
    xy, _, ok = unit_to_focal(u, on_invalid="mask", jacobian=False)
    listed = set(sl.star[np.asarray(sl.frame, dtype=int) == frame].tolist())
    keep = ok & np.all(np.abs(np.nan_to_num(xy, nan=9.0)) < 0.15, axis=1)
    keep &= np.array([str(i) not in listed for i in hip.ids[bright]])
    return bright[keep], xy[keep]


def test_ambiguous_conflicting_and_taken_blips_stay_unidentified(sim, hip):
    truth, sl, att = sim
    idx, xy = _predictions(sl, att, hip)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy)) * 9
    a, b = np.unravel_index(np.argmin(d), d.shape)
    s = float(d[a, b])
    pa, pb = xy[a], xy[b]
    first = int(np.flatnonzero(np.asarray(sl.frame, dtype=int) == 0)[0])
    extra = [pa + 0.5 * (pb - pa) + 1e-6,  # midway: two nearly equidistant stars
             pa + 0.4 * (pb - pa),  # d1 = 0.4 s, runner-up 0.6 s (ratio 1.5 < 2)
             sl.xy[first] + 2e-5]  # a second blip on an identified star
    test = _add_rows(sl, extra, ["", "", ""])
    n = len(sl)
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hip, epoch=EPOCH)
    radius = 0.55 * s  # the runner-up of the second blip (0.6 s) lies outside the radius
    cal = calibrate_focal_plane(test, match_radius=radius, **kw)
    st = {m.row: m for m in cal.identifications}
    assert st[n].status == "ambiguous" and {st[n].nearest} <= {str(hip.ids[idx[a]]),
                                                              str(hip.ids[idx[b]])}
    assert st[n + 1].status == "ambiguous" and st[n + 1].nearest == str(hip.ids[idx[a]])
    assert st[n + 1].runner_up > radius  # stricter than match_points' own rule
    assert st[n + 2].status == "taken" and st[n + 2].nearest == sl.star[first]
    assert not any(m.status == "matched" for m in cal.identifications)
    assert cal.n_used + cal.n_discarded == n  # none of them entered the fit
    left = [e for e in cal.exclusions if "unidentified blip" in e]
    assert len(left) == 3 and "ambiguous" in left[0] and "already identified" in left[2]
    text = format_report(cal)
    assert "Identification of unidentified blips:" in text
    assert "0 of 3 identified" in text and "2 ambiguous, 1 taken" in text
    assert f"{sl.star[first]} is already identified in the frame" in text
    # a lower ratio accepts the second blip (A is 1.5x nearer than B)
    cal = calibrate_focal_plane(test, match_radius=radius, match_ratio=1.2, **kw)
    st = {m.row: m for m in cal.identifications}
    assert st[n + 1].status == "matched" and st[n + 1].star == str(hip.ids[idx[a]])
    assert st[n].status == "ambiguous"  # 1 + 2e-5 < 1.2
    # two blips on one star: neither is taken
    both = _add_rows(sl, [pa + 1e-4, pa - 1.5e-4], ["", ""])
    cal = calibrate_focal_plane(both, match_radius=radius, **kw)
    assert [m.status for m in cal.identifications] == ["conflict", "conflict"]
    # a magnitude limit brighter than the star: no candidate
    cal = calibrate_focal_plane(test, match_radius=radius, match_ratio=1.2,
                                mag_limit=float(hip.mag[idx[a]]) - 0.01, **kw)
    assert {m.row: m for m in cal.identifications}[n + 1].status != "matched"
    assert cal.mag_limit_source == "given (--mag-limit)"


@pytest.mark.slow
def test_quest_frames_need_two_identified_stars(tmp_path, sim, hip):
    truth, sl, att = sim
    star = np.array(sl.star, dtype=object)
    fr3 = np.flatnonzero(np.asarray(sl.frame, dtype=int) == 3)
    star[fr3[1:]] = ""  # frame 3 keeps one identified star
    sparse = read_starlist(write_starlist(tmp_path / "sparse.csv", sl.with_stars(star)))
    kw = dict(order=3, catalog=hip, epoch=EPOCH, match_radius=RADIUS)
    with pytest.raises(InsufficientDataError, match=r"frame 3 .* has 1 identified star"):
        calibrate_focal_plane(sparse, attitude="estimated", **kw)
    cal = calibrate_focal_plane(sparse, attitude="estimated", drop_sparse_frames=True, **kw)
    assert {m.status for m in cal.identifications} == {"no-attitude"}
    assert len(cal.identifications) == fr3.size - 1
    note = [t for t in cal.notes if "frame 3" in t]
    assert len(note) == 1 and f"{fr3.size - 1} unidentified blip(s) not matched" in note[0]
    assert "needs at least 2; the frame has 1" in note[0] and str(tmp_path) in note[0]
    assert 3 not in [f.label for f in cal.frames]
    # with the attitude file as the a priori attitude the frame is matched and kept
    cal = calibrate_focal_plane(sparse, attitude="estimated", attitude_file=att, **kw)
    assert all(m.status == "matched" and m.star == sl.star[m.row]
               for m in cal.identifications)
    assert cal.frame(3).n_stars == fr3.size


def test_pixels_radius_report_and_json(tmp_path, sim, hip):
    truth, sl, att = sim
    blanked, rows = _blank(sl)
    f, c = 2500.0, (1000.5, 980.0)
    px = read_starlist(write_starlist(tmp_path / "px.csv", StarList(
        x=c[0] + f * blanked.x, y=c[1] + f * blanked.y, star=blanked.star,
        sigma=blanked.sigma * f, frame=blanked.frame)))
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hip, epoch=EPOCH)
    a = calibrate_focal_plane(blanked, match_radius=RADIUS, **kw)
    b = calibrate_focal_plane(px, pixels=PixelGeometry(f, c), match_radius=RADIUS * f, **kw)
    assert [m.star for m in a.identifications] == [m.star for m in b.identifications]
    for ma, mb in zip(a.identifications, b.identifications, strict=True):
        assert mb.distance == pytest.approx(ma.distance * f, rel=1e-6)
    obj = json.loads(json.dumps(b.to_json(), allow_nan=False))  # strict JSON
    ident = obj["identifications"]
    assert ident["match_radius"] == RADIUS * f and ident["units"] == "px"
    assert ident["ratio"] == 2.0 and ident["counts"]["matched"] == len(ident["blips"])
    assert {"row", "line", "frame", "x", "y", "status", "star", "nearest", "distance",
            "runner_up", "mag", "reason"} == set(ident["blips"][0])
    # the other keys are unchanged
    plain = calibrate_focal_plane(px, pixels=PixelGeometry(f, c), **kw).to_json()
    assert set(obj) - set(plain) == {"identifications"}
    text = format_report(b)
    m = b.identifications[0]
    assert f"match radius {RADIUS * f:g} px" in text
    assert f"{len(rows)} of {len(rows)} identified and used in the fit" in text
    table = [line.split() for line in text.splitlines()]
    for m in b.identifications:  # line, frame, catalog id, distance
        assert [str(m.line), str(m.frame), *m.star.split(), f"{m.distance:.4g}"] in [
            t[:3 + len(m.star.split())] for t in table], m


def test_bad_identification_options(sim, hip):
    truth, sl, att = sim
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hip, epoch=EPOCH)
    for bad, message in ((dict(match_radius=-1.0), r"--match-radius must be >= 0 in the star "
                                                   r"list's units \(focal-plane units"),
                         (dict(match_radius=float("nan")), "--match-radius must be >= 0"),
                         (dict(match_radius=20.0), "is in focal-plane units here"),
                         (dict(match_radius=RADIUS, match_ratio=0.5), "match ratio must be"),
                         (dict(match_radius=RADIUS, mag_limit=float("inf")), "--mag-limit")):
        with pytest.raises(InputError, match=message):
            calibrate_focal_plane(sl, **kw, **bad)
    with pytest.raises(InputError, match=r"\(px; 0: no identification\), got -3"):
        calibrate_focal_plane(sl, pixels=PixelGeometry(100.0, (0.0, 0.0)), match_radius=-3,
                              **kw)


@pytest.fixture(scope="module")
def misaligned(tmp_path_factory, hip, request):
    """The round-trip sensor with a 0.6-deg alignment error (inside the attitude-file
    tolerance of 1 deg): the attitude file alone predicts ~1e-2 off."""
    from . import test_focal_plane_calibration as base

    saved = base.SCENARIO
    base.SCENARIO = saved.replace("theta_deg = [0.03, -0.02, 0.06]",
                                  "theta_deg = [0.3, -0.2, 0.5]")
    try:
        return _simulate(tmp_path_factory.mktemp("fp_misaligned"), hip)
    finally:
        base.SCENARIO = saved


@pytest.mark.slow
def test_known_attitude_predictions_hold_the_alignment(misaligned, hip):
    """With known attitude the predictions come from each frame's QUEST (or the file's
    attitude turned by the mean file -> QUEST rotation), so a misaligned sensor still
    identifies its blips, none wrongly, and the fit recovers the alignment."""
    truth, sl, att = misaligned
    bl, rows = _blank(sl)
    cals = {}
    for mode in ("known", "estimated"):
        cal = calibrate_focal_plane(bl, attitude=mode, attitude_file=att, order=3,
                                    catalog=hip, epoch=EPOCH, match_radius=RADIUS, reject_k=None)
        got = {m.row: m for m in cal.identifications}
        matched = [r for r in rows.tolist() if got[r].status == "matched"]
        assert len(matched) >= 0.95 * rows.size, mode
        assert all(got[r].star == sl.star[r] for r in matched), mode
        cals[mode] = cal
    z, zf = _z_scores(cals["known"], truth)
    assert np.max(np.abs(z)) < 4.5           # the 0.6-deg alignment among them
    z, zf = _z_scores(cals["estimated"], truth)
    assert np.max(np.abs(np.concatenate([z, zf]))) < 4.5


def test_frames_with_one_listed_star_keep_the_file_attitude_turned_by_the_alignment(
        misaligned, hip):
    """A frame whose stars are all blank but one has no QUEST: its predictions use the
    file's attitude turned by the mean rotation of the other frames, which carries the
    alignment; its file entry is then not checked, and a note says so."""
    truth, sl, att = misaligned
    star = np.array(sl.star, dtype=object)
    fr2 = np.flatnonzero(np.asarray(sl.frame, dtype=int) == 2)
    star[fr2[1:]] = ""
    cal = calibrate_focal_plane(sl.with_stars(star), attitude="known", attitude_file=att,
                                order=3, catalog=hip, epoch=EPOCH, match_radius=RADIUS)
    got = {m.row: m for m in cal.identifications}
    assert all(got[r].status == "matched" and got[r].star == sl.star[r] for r in fr2[1:])
    assert any("not checked" in n and "(e.g. 2)" in n for n in cal.notes)
    assert cal.frame(2).check_deg is None


def test_catalog_without_magnitudes_still_matches(sim, hip):
    """A catalog with no magnitudes (a CSV catalog with an empty mag column) predicts
    every star instead of none."""
    import dataclasses

    truth, sl, att = sim
    bl, rows = _blank(sl)
    nomag = dataclasses.replace(hip, mag=np.full(len(hip.mag), np.nan))
    cal = calibrate_focal_plane(bl, attitude="known", attitude_file=att, order=3,
                                catalog=nomag, epoch=EPOCH, match_radius=RADIUS)
    got = {m.row: m for m in cal.identifications}
    matched = [r for r in rows.tolist() if got[r].status == "matched"]
    assert len(matched) >= 0.9 * rows.size
    assert all(got[r].star == sl.star[r] for r in matched)
    assert cal.mag_limit is None and "no magnitudes" in cal.mag_limit_source
    assert "catalog stars of any magnitude" in format_report(cal)
