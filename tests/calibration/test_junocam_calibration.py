"""The corrected JunoCam calibration of the Appendix A star list, and its bad-input paths."""

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam import (
    PARAM_NAMES,
    build_layout,
    calibrate_junocam,
    nearest_rotation,
)
from alignest.calibration.junocam_settings import load_settings
from alignest.errors import InputError, InsufficientDataError
from alignest.stars.starlist import StarList, read_starlist

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "junocam"
JSON_KEYS = {"parameters", "R0", "B1", "rms_px", "n_used", "n_discarded", "residuals",
             "correlation", "condition_number",
             # issue 12: the fit quality
             "converged", "termination", "chi2", "dof", "reduced_chi2", "warnings",
             "chi2_band", "noise_checked", "sigma_scale", "held",
             # the star list calibrated, as focal-plane calibrations record it
             "starlist"}
RESIDUAL_KEYS = {"star", "x", "y", "x_model", "y_model", "error_px", "discarded", "subframe"}


@pytest.fixture(scope="module")
def starlist():
    return read_starlist(SCENARIO / "JNCE_2014038_00R117_V01.csv")


@pytest.fixture(scope="module")
def settings():
    return load_settings(SCENARIO / "JNCE_2014038_00R117_V01.toml")


@pytest.fixture(scope="module")
def a3(starlist, settings):
    return calibrate_junocam(starlist, settings)


def _cat(a, *items):
    """``a`` with ``items`` appended (object arrays: strings and numbers alike)."""
    return np.concatenate([np.asarray(a, dtype=object), np.array(items, dtype=object)])


def _subset(sl: StarList, rows, **changes) -> StarList:
    kw = dict(x=sl.x[rows], y=sl.y[rows], star=sl.star[rows], frame=sl.frame[rows],
              note=sl.note[rows], extra={k: v[rows] for k, v in sl.extra.items()},
              path=sl.path, line_numbers=sl.line_numbers[rows])
    kw.update(changes)
    return StarList(**kw)


def test_corrected_default_configuration(a3):
    assert a3.mode == "corrected" and a3.catalog_name == "hipparcos"
    assert a3.free_names == ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1")
    assert a3.fixed["K2"] and a3.values["K2"] == 0.0 and a3.sigma["K2"] is None
    # true positions fit 4x better than the paper's 3.5 px, and keep all but two rows
    assert a3.rms_px < 1.0
    assert (a3.n_used, a3.n_discarded) == (76, 2)
    disc = [(r.star, r.line) for r in a3.residuals if r.discarded]
    assert disc == [("HR 4846", 54), ("HR 6220", 76)]  # the duplicate assignment, and HR 6220
    assert all(r.reason.startswith("rejected as an outlier: its error was")
               for r in a3.residuals if r.discarded)
    # the optical centre y is consistent with the nominal 600 (the paper found 480)
    assert abs(a3.values["p7"] - 600.0) < 3 * a3.sigma["p7"]
    assert a3.values["p4"] == pytest.approx(-0.077814, abs=2e-5)
    r0 = a3.R0
    np.testing.assert_allclose(r0 @ r0.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r0) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(nearest_rotation(a3.B1), a3.B1, atol=1e-12)
    err = np.array([r.error_px for r in a3.residuals if not r.discarded])
    assert a3.rms_px == pytest.approx(np.sqrt(np.sum(err**2) / a3.n_used), rel=1e-12)


def test_json_has_exactly_the_issue_keys(a3):
    obj = a3.to_json()
    assert set(obj) == JSON_KEYS
    path = SCENARIO / "JNCE_2014038_00R117_V01.csv"
    assert obj["starlist"] == {"path": str(path), "name": path.name, "rows": 78,
                               "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    assert set(obj["parameters"]) == set(PARAM_NAMES)
    for name, p in obj["parameters"].items():
        assert set(p) == {"value", "sigma", "fixed"}
        assert (p["sigma"] is None) == p["fixed"], name
    assert len(obj["residuals"]) == 78 and set(obj["residuals"][0]) == RESIDUAL_KEYS
    assert obj["correlation"]["names"] == list(a3.free_names)
    c = np.array(obj["correlation"]["matrix"], dtype=float)
    np.testing.assert_allclose(np.diag(c), 1.0, atol=1e-12)
    assert obj["condition_number"] > 1.0
    assert np.array(obj["R0"]).shape == (3, 3) and np.array(obj["B1"]).shape == (3, 3)


def test_observability_names_p7_against_the_spin_axis_rotation(a3):
    rep = a3.observability
    i, j = rep.names.index("p3"), rep.names.index("p7")
    assert abs(rep.correlation[i, j]) > 0.99
    text = " ".join(a3.observability_words)
    assert "p3 (rotation about the camera x axis, the spin axis) and p7" in text
    assert "narrow readout strip" in text and "Weakest direction" in text
    weakest = rep.near_null_space[0].combination
    assert set(list(weakest)[:2]) == {"p3", "p7"}


def test_fixing_p7_removes_the_degeneracy(starlist, settings):
    a1 = calibrate_junocam(starlist, settings, fix={"p7": 600.0})
    assert a1.fixed["p7"] and a1.sigma["p7"] is None and a1.values["p7"] == 600.0
    assert a1.condition_number < 1e3 < calibrate_junocam(starlist, settings).condition_number
    a2 = calibrate_junocam(starlist, settings, fix={"p7": 600.0}, free=["K2"])
    assert not a2.fixed["K2"] and a2.sigma["K2"] > 0 and a2.rms_px < a1.rms_px


def test_seam_choices_are_reported_and_a_blip_carried_across_is_moved_back(starlist, settings,
                                                                            a3):
    assert [(s.star, s.floor_subframe, s.chosen) for s in a3.seam_choices] == [
        ("HR 4905", 21, 21), ("HR 7796", 37, 37)]
    # HR 7796 at y = 4738.401 (2.4 px above the seam at 4736): push it 3 px down
    y = starlist.y.copy()
    [k] = np.flatnonzero((starlist.star == "HR 7796") & (np.abs(starlist.y - 4738.401) < 1e-6))
    y[k] -= 3.0
    moved = calibrate_junocam(_subset(starlist, np.arange(len(starlist)), y=y), settings)
    ch = [s for s in moved.seam_choices if s.row == k]
    assert len(ch) == 1 and ch[0].floor_subframe == 36 and ch[0].chosen == 37
    assert ch[0].error_alternative_px < 4.0 < ch[0].error_floor_px
    assert moved.residuals[k].subframe == 37 and not moved.residuals[k].discarded
    assert "moved to 37" in ch[0].describe()


def test_unidentified_blips_are_identified_against_the_catalog(starlist, settings):
    rows = np.arange(len(starlist))
    blank = np.array([0, 11, 30, 47, 70])  # HR 4104, HR 3950, HR 4920, HR 4295, HR 6418
    star = starlist.star.astype(object)
    star[blank] = ""
    hip = starlist.extra["hip"].copy()
    hip[blank] = ""
    # and one blip where no star is
    x = np.r_[starlist.x, 300.0]
    y = np.r_[starlist.y, 3100.0]
    sl = StarList(x=x, y=y, star=_cat(star, ""), extra={"hip": _cat(hip, "")},
                  note=_cat(starlist.note, ""), path=starlist.path,
                  line_numbers=np.r_[starlist.line_numbers, 999])
    cal = calibrate_junocam(sl, settings)
    got = {m.row: m for m in cal.identifications}
    assert set(got) == set(blank.tolist()) | {len(rows)}
    for r in blank:
        assert got[r].status == "matched", got[r].describe()
        assert got[r].star == starlist.extra["hip"][r]
        assert got[r].distance_px < 3.0 and got[r].runner_up_px > 2 * got[r].distance_px
    assert got[len(rows)].status == "none"
    assert any("line 999" in e and "stays unidentified" in e for e in cal.exclusions)
    assert cal.n_used == 76
    assert [r.star for r in cal.residuals][0] == starlist.extra["hip"][0]


def test_ambiguous_blips_stay_unidentified(starlist, settings, a3):
    """A blip midway between two predicted stars of one subframe is not assigned."""
    from alignest.instruments.junocam import JunoCamModel
    from alignest.stars.readers import read_hipparcos

    hip = read_hipparcos()
    bright = np.flatnonzero(hip.mag <= settings.mag_limit)
    v = hip.unit_vectors(a3.epoch, indices=bright)
    p = np.array([a3.values[n] for n in PARAM_NAMES])
    s = 20
    y = JunoCamModel(settings.config, s, a3.B1).evaluate(v, p, jacobians=False,
                                                         on_invalid="mask").y
    ok = (np.isfinite(y[:, 0]) & (y[:, 0] > 50) & (y[:, 0] < 1600)
          & (y[:, 1] > 128 * s + 20) & (y[:, 1] < 128 * s + 108))
    pts = y[ok]
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 1e9
    i, j = np.unravel_index(np.argmin(d), d.shape)
    mid = (pts[i] + pts[j]) / 2
    sl = StarList(x=np.r_[starlist.x, mid[0]], y=np.r_[starlist.y, mid[1]],
                  star=_cat(starlist.star, ""), extra={"hip": _cat(starlist.extra["hip"], "")},
                  note=_cat(starlist.note, ""))
    cal = calibrate_junocam(sl, settings, match_radius_px=float(d[i, j]))
    (m,) = cal.identifications
    assert m.status == "ambiguous" and m.star == ""
    assert m.runner_up_px <= 2 * m.distance_px
    assert cal.n_used == 76


def test_blips_outside_the_swath_and_stars_behind_the_camera_are_excluded(starlist, settings):
    n = len(starlist)
    x = np.r_[starlist.x, 2000.0, 800.0]
    y = np.r_[starlist.y, 1000.0, 900.0]
    # HIP 1067 (gamma Peg) is nearly opposite HR 4662, the star at y = 908 (subframe 7)
    sl = StarList(x=x, y=y, star=_cat(starlist.star, "HR 4104", "HIP 1067"),
                  extra={"hip": _cat(starlist.extra["hip"], "HIP 51172", "")},
                  note=_cat(starlist.note, "", ""), path=starlist.path,
                  line_numbers=np.r_[starlist.line_numbers, 901, 902])
    cal = calibrate_junocam(sl, settings)
    text = "\n".join(cal.exclusions)
    assert "line 901 (HR 4104): blip (2000, 1000) is outside the 1648 x 5120 px swath" in text
    assert "line 902 (HIP 1067): the star is behind the camera" in text
    assert len(cal.residuals) == n and cal.n_used == 76


def test_fewer_stars_than_free_parameters(starlist, settings):
    few = _subset(starlist, np.arange(6))
    where = re.escape(str(starlist.path))
    with pytest.raises(InsufficientDataError,
                       match=rf"^{where}: 6 usable star\(s\) for 8 free parameters"):
        calibrate_junocam(few, settings)
    with pytest.raises(InsufficientDataError, match=rf"^{where}: 2 identified star\(s\) inside "
                                                    "the swath: at least 3 are needed"):
        calibrate_junocam(_subset(starlist, np.arange(2)), settings)
    # a list built in memory says so
    with pytest.raises(InsufficientDataError, match=r"^star list \(in memory\): 6 usable"):
        calibrate_junocam(_subset(starlist, np.arange(6), path=None, line_numbers=None),
                          settings)


def test_build_layout():
    lay = build_layout({"p4": -0.0778, "p5": 1480, "p6": 814, "p7": 600, "K1": 0, "K2": 0})
    assert lay.free_global == ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1")
    lay = build_layout({"p4": -0.0778, "p5": 1480, "p6": 814, "p7": 600, "K1": 0, "K2": 0},
                       fix={"p7": 480.0, "p1": 0.001}, free=["K2"])
    assert lay.free_global == ("p2", "p3", "p4", "p5", "p6", "K1", "K2")
    assert lay.param("p7").value == 480.0 and lay.param("p1").value == 0.001
    with pytest.raises(InputError, match="no start value for p5"):
        build_layout({"p4": -0.0778, "p6": 814, "p7": 600, "K1": 0, "K2": 0})


def test_a_sigma_column_weights_the_blips_and_is_not_rescaled(starlist, settings, a3):
    sig = np.where(starlist.y > 2560, 2.0, 0.5)
    sl = _subset(starlist, np.arange(len(starlist)), sigma=sig)
    cal = calibrate_junocam(sl, settings)
    assert "sigma column" in cal.sigma_source and "scaled" in a3.sigma_source
    assert cal.values["p4"] != a3.values["p4"]  # weighted differently
    # with sigma = the scatter the unscaled covariance reproduces the scaled one
    s = np.sqrt(sum(r.error_px**2 for r in a3.residuals if not r.discarded)
                / (2 * a3.n_used - len(a3.free_names)))
    same = calibrate_junocam(_subset(starlist, np.arange(len(starlist)),
                                     sigma=np.full(len(starlist), s)), settings)
    for n in a3.free_names:
        assert same.sigma[n] == pytest.approx(a3.sigma[n], rel=1e-6)
