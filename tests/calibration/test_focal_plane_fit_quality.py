"""Focal-plane calibrations say when a fit is wrong (issue 12): the reproductions of the
issue as tests. Items 1 (chi-square), 2 (not converged), 5 (duplicate rows)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.simulation.star_tracker import parse_starlist_scenario, simulate_starlist
from alignest.stars.attitude_file import AttitudeFile
from alignest.stars.starlist import StarList

SCENARIO = """
[scenario]
name = "quality"
seed = 5
[sensor]
fov_deg = 20.0
mag_limit = 5.8
noise_deg = 0.001
distortion_order = 3
max_stars_per_frame = 30
min_stars_per_frame = 10
focal_px = 5807.6
centre_px = [1023.5, 1023.5]
detector_px = [2048, 2048]
[truth]
theta_deg = [0.03, -0.02, 0.06]
constraints = "shuster-lopes"
[truth.distortion]
a10 = 2.0e-4
a01 = -5.0e-5
b01 = 1.5e-4
a30 = -2.0e-3
a12 = -2.0e-3
b21 = -2.0e-3
b03 = -2.0e-3
[frames]
count = 12
[observation]
epoch = "2026-03-01"
"""
EPOCH = "2026-03-01"
ROOT = Path(__file__).resolve().parents[2]
PIXELS = PixelGeometry(5807.6, (1023.5, 1023.5))


@pytest.fixture(scope="module")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="module")
def sim(hipparcos):
    return simulate_starlist(parse_starlist_scenario(SCENARIO, "q.toml"), catalog=hipparcos)


def _attitudes(sim, matrices=None) -> AttitudeFile:
    m = np.asarray(sim.apriori if matrices is None else matrices, dtype=float)
    return AttitudeFile(path=None, labels=tuple(sim.labels), matrices=m,
                        lines=tuple(range(2, len(m) + 2)), form="matrix",
                        defect=np.zeros(len(m)))


def _calibrate(sl, sim, hipparcos, **kw):
    kw = dict(order=3, attitude="known", attitude_file=_attitudes(sim), catalog=hipparcos,
              epoch=EPOCH, pixels=PIXELS) | kw
    return calibrate_focal_plane(sl, **kw)


def _with(sl: StarList, **columns) -> StarList:
    """The star list with some columns replaced."""
    kw = dict(star=sl.star, x=sl.x, y=sl.y, sigma=sl.sigma, frame=sl.frame, note=sl.note,
              extra=sl.extra, path=sl.path, line_numbers=sl.line_numbers)
    kw.update(columns)
    return StarList(**kw)


def test_stated_noise_right_is_inside_the_band(sim, hipparcos):
    cal = _calibrate(sim.starlist, sim, hipparcos)
    q = cal.quality
    assert q.converged and q.noise_checked and q.chi2_in_band
    assert cal.warnings == ()
    js = cal.to_json()
    for key in ("converged", "termination", "chi2", "dof", "reduced_chi2", "warnings"):
        assert key in js
    # chi2, dof and sigma_scale keep their meaning
    assert js["chi2"] == pytest.approx(cal.estimate.chi2) and js["sigma_scale"] == 1.0
    assert js["reduced_chi2"] == pytest.approx(js["chi2"] / js["dof"])


def test_noise_100x_the_sigma_column_is_a_warning(sim, hipparcos):
    # the issue: focal-plane prints chi2/dof = 1e4 without a warning
    sl = _with(sim.starlist, sigma=sim.starlist.sigma / 100)
    cal = _calibrate(sl, sim, hipparcos)
    q = cal.quality
    assert q.reduced_chi2 == pytest.approx(1e4, rel=0.3) and not q.chi2_in_band
    assert cal.warnings[0].startswith(f"chi2 / dof = {q.reduced_chi2:.4g}")
    assert "above the 99.9 % band" in cal.warnings[0]
    assert cal.to_json()["warnings"][0] == cal.warnings[0]


def test_scatter_weights_are_not_checked(sim, hipparcos):
    cal = _calibrate(_with(sim.starlist, sigma=None), sim, hipparcos)
    assert cal.quality.band is None and cal.to_json()["noise_checked"] is False
    assert not any(w.startswith("chi2") for w in cal.warnings)
    assert "noise was not checked" in cal.quality.notes[0]


def test_every_row_under_one_frame_label_does_not_converge_and_says_so(sim, hipparcos):
    # the issue: rows of many exposures under one label end at max-iterations, RMS 789 px,
    # chi2/dof 1.2e8, exit 0 and no word
    sl = _with(sim.starlist, frame=np.zeros(len(sim.starlist), dtype=int))
    cal = _calibrate(sl, sim, hipparcos, attitude="estimated", attitude_file=None)
    assert not cal.quality.converged
    assert cal.warnings[0].startswith("the fit did not converge (max-iterations)")
    assert cal.to_json()["converged"] is False
    assert "NOT CONVERGED" in cal.quality.summary()


def test_every_row_twice_is_reported_and_changes_nothing(sim, hipparcos):
    sl = sim.starlist
    order = np.repeat(np.arange(len(sl)), 2)
    twice = _with(sl, star=sl.star[order], x=sl.x[order], y=sl.y[order],
                  sigma=sl.sigma[order], frame=sl.frame[order], note=sl.note[order],
                  extra={k: np.asarray(v)[order] for k, v in sl.extra.items()},
                  line_numbers=None)
    one = _calibrate(sl, sim, hipparcos)
    two = _calibrate(twice, sim, hipparcos)
    for n in one.names:  # sigmas do not shrink by 1/sqrt(2)
        if one.sigma[n] is not None:
            assert two.sigma[n] == pytest.approx(one.sigma[n], rel=1e-9), n
            assert two.values[n] == pytest.approx(one.values[n], rel=1e-9, abs=1e-15), n
    assert two.n_used == one.n_used and two.quality.dof == one.quality.dof
    reps = [w for w in two.warnings if "repeats row" in w]
    assert len(reps) == 10
    assert reps[0] == (f"{sl.where(0).replace('row 0', 'row 1')} (frame {sl.frame[0]!r}, "
                       f"{sl.star[0]}) repeats row 0 exactly (same frame, star, x and y): "
                       "excluded, a repeated row is not another measurement")
    assert any(f"{len(sl) - 10} more exact repeats of earlier rows excluded ({len(sl)} in all)"
               in w for w in two.warnings)


# --------------------------------------------------------------------------- item 3
def _moved(sl: StarList, row: int, dx: float = 0.0, x: float | None = None) -> StarList:
    xs = np.array(sl.x, dtype=float)
    xs[row] = xs[row] + dx if x is None else x
    return _with(sl, x=xs)


def _close_to_truth(cal, sim, limit=4.0):
    z = [(cal.values[n] - sim.parameters[n]) / cal.sigma[n] for n in cal.names
         if cal.sigma[n] and n in sim.parameters]
    assert len(z) > 10 and np.max(np.abs(z)) < limit, np.max(np.abs(z))


def test_one_row_at_1e9_is_excluded_before_the_fit(sim, hipparcos):
    # the issue: one row at x = 1e9 with estimated attitude gave RMS 30 px, a10 = -2.24
    # (truth 2e-4) and 58 good rows rejected as outliers
    clean = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated")
    cal = _calibrate(_moved(sim.starlist, 5, x=1e9), sim, hipparcos, attitude="estimated")
    assert cal.n_discarded == clean.n_discarded and cal.n_used == clean.n_used - 1
    assert cal.rms == pytest.approx(clean.rms, rel=0.05)
    _close_to_truth(cal, sim)
    assert cal.values["a10"] == pytest.approx(clean.values["a10"], abs=clean.sigma["a10"])
    ex = [w for w in cal.warnings if "far outside any field" in w]
    assert len(ex) == 1 and ex[0].startswith(f"{sim.starlist.where(5)} (frame "
                                             f"{sim.starlist.frame[5]!r}")
    assert "excluded before the fit" in ex[0] and "(1e+09, " in ex[0]
    assert cal.quality.chi2_in_band


def test_wild_rows_inside_the_field_are_excluded_by_their_angles(sim, hipparcos):
    # two rows 300 px off in one frame, one in another: the start (QUEST on each frame's
    # stars) is not pulled by them and the fit is clean
    sl = _moved(_moved(_moved(sim.starlist, 2, dx=300.0), 7, dx=-250.0), 60, dx=400.0)
    assert sl.frame[2] == sl.frame[7] != sl.frame[60]
    cal = _calibrate(sl, sim, hipparcos, attitude="estimated")
    ex = [w for w in cal.warnings if "its angles to the frame's other stars disagree" in w]
    assert len(ex) == 3
    for row in (2, 7, 60):
        assert any(w.startswith(sl.where(row) + " ") for w in ex), row
    assert all("excluded before the fit" in w for w in ex)
    assert cal.n_discarded == 0 and cal.quality.chi2_in_band
    _close_to_truth(cal, sim)


def test_rows_outside_the_detector_are_excluded(sim, hipparcos):
    sl = _moved(sim.starlist, 3, x=2100.0)  # the detector is 2048 px wide
    cal = _calibrate(sl, sim, hipparcos, attitude="estimated", detector_px=(2048, 2048))
    ex = [w for w in cal.warnings if "outside the 2048 x 2048 px detector" in w]
    assert len(ex) == 1 and ex[0].startswith(sl.where(3))
    assert cal.quality.chi2_in_band
    from alignest.errors import InputError

    with pytest.raises(InputError, match="--detector-size W,H needs pixel coordinates"):
        _calibrate(sim.starlist, sim, hipparcos, pixels=None, detector_px=(2048, 2048))


def test_a_frame_of_many_exposures_is_noted_not_emptied(sim, hipparcos):
    sl = _with(sim.starlist, frame=np.zeros(len(sim.starlist), dtype=int))
    cal = _calibrate(sl, sim, hipparcos, attitude="estimated", attitude_file=None)
    note = [w for w in cal.warnings if "apart in the catalog but at most" in w]
    assert len(note) == 1 and "several exposures under one frame label" in note[0]
    assert not any("its angles to the frame's other stars" in w for w in cal.warnings)


# --------------------------------------------------------------------------- item 4
def _scenario(**changes) -> str:
    text = SCENARIO
    for old, new in changes.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def test_known_attitudes_with_frame_errors_warn(hipparcos):
    # the issue: 0.5 deg random per frame (under the 1-degree tolerance) gave RMS 42 px,
    # chi2/dof 3.5e5 and a30 = -0.346 +- 0.0003 (truth -0.002), exit 0
    text = _scenario(**{"[frames]\ncount = 12": "[frames]\ncount = 12\nattitude_noise_deg = 0.29"})
    sim = simulate_starlist(parse_starlist_scenario(text, "a.toml"), catalog=hipparcos)
    cal = _calibrate(sim.starlist, sim, hipparcos)
    assert cal.rms > 10 and not cal.quality.chi2_in_band
    assert abs(cal.values["a30"] - sim.parameters["a30"]) > 100 * cal.sigma["a30"]
    w = [t for t in cal.warnings if "the known attitudes disagree with the stars" in t]
    assert len(w) == 1
    sig = np.array([f.disagreement_sigma for f in cal.frames])
    deg = np.array([f.disagreement_deg for f in cal.frames])
    n_bad = int(np.sum(sig > 5))
    assert n_bad >= 10 and f"in {n_bad} of {len(cal.frames)} frames" in w[0]
    assert 0.2 < np.median(deg) < 0.8  # the attitude file's errors, per frame
    assert "use --attitude estimated" in w[0]
    js = cal.to_json()["frames"][0]
    assert js["attitude_disagreement_sigma"] == pytest.approx(sig[0])
    assert js["attitude_disagreement_deg"] == pytest.approx(deg[0])
    # the estimated attitude, with the same file as a priori attitudes, fits
    est = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated")
    assert est.quality.chi2_in_band and not any("known attitudes" in t for t in est.warnings)


@pytest.mark.parametrize("stars", [4, 3])
def test_known_attitude_errors_without_a_sigma_column_warn_in_every_frame(hipparcos, stars):
    # the review's table: issue 12 item 4's attitude errors (0.29 deg per axis, ~0.5 deg
    # per frame), 40 frames, the sigma column removed. The check's noise came from the
    # known-attitude fit's scatter, itself inflated by the attitude errors under test, so
    # each frame's distance was ~sqrt(n_stars) whatever the error: 4 stars/frame RMS 41.5
    # px, distances median/max 2.3/5.5, "in 1 of 40 frames"; 3 stars/frame no warning.
    text = _scenario(**{"[frames]\ncount = 12": "[frames]\ncount = 40\nattitude_noise_deg = 0.29",
                        "max_stars_per_frame = 30": f"max_stars_per_frame = {stars}",
                        "min_stars_per_frame = 10": f"min_stars_per_frame = {stars}"})
    sim = simulate_starlist(parse_starlist_scenario(text, "a.toml"), catalog=hipparcos)
    cal = _calibrate(_with(sim.starlist, sigma=None), sim, hipparcos)
    assert cal.rms > 10  # px: the attitude errors, absorbed as far as they go
    sig = np.array([f.disagreement_sigma for f in cal.frames], dtype=float)
    assert sig.size == 40 and np.all(sig > 5) and np.median(sig) > 50
    w = [t for t in cal.warnings if "the known attitudes disagree with the stars" in t]
    assert len(w) == 1 and "in 40 of 40 frames" in w[0]


def test_good_known_attitudes_without_a_sigma_column_do_not_warn(hipparcos):
    # the noise from the frames' own attitudes does not make right attitudes wrong
    text = _scenario(**{"[frames]\ncount = 12": "[frames]\ncount = 40",
                        "max_stars_per_frame = 30": "max_stars_per_frame = 4",
                        "min_stars_per_frame = 10": "min_stars_per_frame = 4"})
    sim = simulate_starlist(parse_starlist_scenario(text, "g.toml"), catalog=hipparcos)
    cal = _calibrate(_with(sim.starlist, sigma=None), sim, hipparcos)
    sig = np.array([f.disagreement_sigma for f in cal.frames], dtype=float)
    assert not any("known attitudes" in t for t in cal.warnings)
    assert np.all(sig < 5) and 0.8 < np.median(sig) < 2.5  # chi, 3 dof: median 1.54


def test_good_known_attitudes_with_a_large_common_alignment_do_not_warn(hipparcos):
    text = _scenario(**{"theta_deg = [0.03, -0.02, 0.06]": "theta_deg = [0.4, -0.3, 0.5]"})
    sim = simulate_starlist(parse_starlist_scenario(text, "b.toml"), catalog=hipparcos)
    cal = _calibrate(sim.starlist, sim, hipparcos)
    assert np.degrees(np.linalg.norm([cal.values[n] for n in ("theta1", "theta2", "theta3")])) \
        > 0.6
    assert cal.warnings == ()
    sig = np.array([f.disagreement_sigma for f in cal.frames])
    assert np.all(sig < 5) and np.median(sig) < 3  # chi with 3 dof: median 1.5


# --------------------------------------------------------------------------- item 17
def test_a_wild_row_does_not_blame_the_attitude_file(sim, hipparcos):
    # the issue: known attitude, one wild row, and the error blamed the attitude file
    # (QUEST of the frame pulled 12.8 deg by the row)
    cal = _calibrate(_moved(sim.starlist, 5, x=1e9), sim, hipparcos)
    assert cal.quality.chi2_in_band
    assert any("far outside any field" in w for w in cal.warnings)
    cal = _calibrate(_moved(sim.starlist, 5, dx=3000.0), sim, hipparcos)
    assert any(w.startswith(sim.starlist.where(5)) and "its angles" in w for w in cal.warnings)
    assert cal.quality.chi2_in_band


def test_a_wrong_focal_length_is_named_when_the_mismatch_grows_outwards(sim, hipparcos):
    from alignest.errors import InputError

    with pytest.raises(InputError) as err:
        _calibrate(sim.starlist, sim, hipparcos, pixels=PixelGeometry(4000.0, (1023.5, 1023.5)))
    text = str(err.value)
    assert "the attitude differs by" in text
    assert "the mismatch grows with the distance from the boresight" in text
    f = float(text.split("these stars suggest about ")[1].split(" px")[0])
    assert f == pytest.approx(5807.6, rel=2e-3)
    assert "(--focal-px 4000" in text and "(--centre)" in text
    assert "the file's attitude, a wrong frame label or wrong star identifications" in text


def test_a_wrong_centre_is_named_when_every_frame_is_off_alike(sim, hipparcos):
    from alignest.errors import InputError

    with pytest.raises(InputError) as err:
        _calibrate(sim.starlist, sim, hipparcos, pixels=PixelGeometry(5807.6, (1200.0, 1023.5)))
    text = str(err.value)
    assert "nearly one common rotation in sensor axes" in text
    cx, cy = (float(v) for v in text.split("the stars suggest about ")[1].split(")")[0]
              .split(","))
    assert cx == pytest.approx(1023.5, abs=10) and cy == pytest.approx(1023.5, abs=10)


# --------------------------------------------------------------------------- item 16
def test_every_global_fixed_estimates_the_attitudes_only(sim, hipparcos, tmp_path):
    first = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated")
    free = [n for n in first.names if first.status[n] == "free"]
    held = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated",
                      fix={n: first.values[n] for n in free})
    assert held.layout.n_free_global == 0 and held.observability.n_parameters == 0
    assert held.quality.converged and held.quality.chi2_in_band
    assert held.observability_words[0].startswith("No global parameter is free")
    for a, b in zip(held.frames, first.frames, strict=True):  # the same attitudes
        np.testing.assert_allclose(a.theta, b.theta, atol=5 * b.theta_sigma.max())
        assert np.all(a.theta_sigma <= b.theta_sigma * (1 + 1e-9))
    # the same through --calibration FILE.json: every global parameter held
    path = tmp_path / "calibration.json"
    import json

    path.write_text(json.dumps(first.to_json()), encoding="utf-8")
    again = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated", calibration=path)
    assert again.layout.n_free_global == 0
    assert {n: again.values[n] for n in first.names} == pytest.approx(first.values)
    assert again.held.startswith(f"held at the values of {path}: {len(free)} parameter(s)")
    assert again.to_json()["held"] == again.held
    # a known-attitude calibration applied with estimated attitude: theta is not held
    known = _calibrate(sim.starlist, sim, hipparcos)
    path.write_text(json.dumps(known.to_json()), encoding="utf-8")
    est = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated", calibration=path)
    assert "theta1, theta2, theta3 not held" in est.held and est.layout.n_free_global == 0
    # and with the known attitudes nothing is estimated: the calibration is evaluated
    both = _calibrate(sim.starlist, sim, hipparcos, calibration=path)
    assert both.layout.n_free_global == 0 and both.quality.termination.startswith(
        "nothing to estimate")
    assert both.rms == pytest.approx(known.rms, rel=1e-6)


def test_calibration_files_that_do_not_fit_are_refused(sim, hipparcos, tmp_path):
    import json

    from alignest.errors import InputError

    first = _calibrate(sim.starlist, sim, hipparcos)
    path = tmp_path / "c.json"
    path.write_text(json.dumps(first.to_json()), encoding="utf-8")
    with pytest.raises(InputError, match=r"a calibration of order 3 with a30.*give --order 3"):
        _calibrate(sim.starlist, sim, hipparcos, order=2, calibration=path)
    with pytest.raises(InputError, match=r"b10 = .* the constraint set ties it at"):
        bad = first.to_json()
        bad["parameters"]["b10"]["value"] += 1e-3
        path.write_text(json.dumps(bad), encoding="utf-8")
        _calibrate(sim.starlist, sim, hipparcos, calibration=path)
    path.write_text("{\"parameters\": ", encoding="utf-8")
    with pytest.raises(InputError, match=r"c\.json, line 1, column \d+: not JSON"):
        _calibrate(sim.starlist, sim, hipparcos, calibration=path)
    # another --focal-px or --centre: the held a_ij are relative to the file's F and C, so
    # the review's reproduction (RMS 1.04 px instead of 0.07, "warnings: none", exit 0) is
    # refused naming both; the file's own values (or none, on the command line) are fine
    path.write_text(json.dumps(first.to_json()), encoding="utf-8")
    for other in (PixelGeometry(5800.0, PIXELS.centre), PixelGeometry(5807.6, (1030.0, 1023.5))):
        with pytest.raises(InputError, match=r"made with --focal-px 5807.6 --centre "
                                             r"1023.5,1023.5; given --focal-px "):
            _calibrate(sim.starlist, sim, hipparcos, calibration=path, pixels=other)
    with pytest.raises(InputError, match="a calibration in pixels .* these rows are in "
                                         "focal-plane units"):
        _calibrate(sim.starlist, sim, hipparcos, calibration=path, pixels=None)
    same = _calibrate(sim.starlist, sim, hipparcos, calibration=path)
    assert same.rms == pytest.approx(first.rms, rel=1e-6)
    junocam = {"parameters": {"p5": {"value": 1480.0}}, "R0": [], "B1": []}
    path.write_text(json.dumps(junocam), encoding="utf-8")
    with pytest.raises(InputError, match="needs the calibration.json of a focal-plane"):
        _calibrate(sim.starlist, sim, hipparcos, calibration=path)


# --------------------------------------------------------------------------- item 6
def test_a_strip_of_stars_does_not_determine_the_field_in_practice(hipparcos):
    # the issue: every star within +-10 px of one detector row; the words said "all 17
    # parameters determined (condition number 43.9)" while b03 = 937 +- 894
    text = _scenario(**{"count = 12": "count = 300", "mag_limit = 5.8": "mag_limit = 7.0",
                        "max_stars_per_frame = 30": "max_stars_per_frame = 400",
                        "min_stars_per_frame = 10": "min_stars_per_frame = 2"})
    sim = simulate_starlist(parse_starlist_scenario(text, "strip.toml"), catalog=hipparcos)
    sl = sim.starlist
    keep = np.abs(np.asarray(sl.y) - 1023.5) < 10
    frames, counts = np.unique(np.asarray(sl.frame)[keep].astype(int), return_counts=True)
    keep &= np.isin(np.asarray(sl.frame).astype(int), frames[counts >= 2])
    strip = sl.subset(np.flatnonzero(keep))
    assert len(strip) > 60
    cal = _calibrate(strip, sim, hipparcos, attitude="estimated", attitude_file=None)
    assert cal.observability.full_rank  # determined in the rank sense
    weak = [w for w in cal.warnings if "not determined in practice" in w]
    assert len(weak) == 1  # one warning: the prediction, with the parameters behind it
    named = weak[0].split(" are not determined in practice")[0].split(", ")
    assert "b03" in named and "a03" in named
    assert cal.sigma["b03"] > 100  # the 937 +- 894
    # the rule: the 1-sigma error of the prediction (full covariance) at the field edge,
    # here 8e4 px against 0.1 px of noise
    err = [float(v) for v in re.findall(r"([0-9.e+]+) px in [xy] at", weak[0])]
    assert len(err) == 2 and max(err) > 1e4
    assert "times the per-axis noise of the measurements" in weak[0]
    assert any(t.startswith("Determined in the rank sense only") for t in
               cal.observability_words)
    # coefficients of x alone are determined along the strip
    assert "a30" not in named and "a10" not in named


def test_a_well_spread_field_has_no_undetermined_parameter(sim, hipparcos):
    cal = _calibrate(sim.starlist, sim, hipparcos, attitude="estimated")
    assert not any("not determined in practice" in w for w in cal.warnings)
    # a coefficient merely consistent with zero is not a warning
    assert any(abs(cal.values[n]) < cal.sigma[n] for n in cal.names
               if cal.status[n] == "free")


def test_a_well_spread_brown_conrady_camera_notes_its_correlated_radial_terms(hipparcos):
    # the shipped example (scenarios/star_tracker/brown_conrady.toml): k1 = -0.0500 +-
    # 0.0017 is determined at 30 sigma, but k1, k2, k3 are 0.98-0.99 correlated over one
    # 20-degree field, so each marginal sigma alone moves an edge star by 2-5 x the noise;
    # the prediction with the full covariance is good to 0.4 x the noise. The old rule
    # (marginal sigmas) warned and --strict exited 3 on this good fit; now it is a note.
    from alignest.stars.attitude_file import AttitudeFile

    text = (ROOT / "scenarios" / "star_tracker" / "brown_conrady.toml").read_text("utf-8")
    bc = simulate_starlist(parse_starlist_scenario(text, "bc.toml"), catalog=hipparcos)
    att = AttitudeFile(path=None, labels=tuple(bc.labels), matrices=np.asarray(bc.apriori),
                       lines=tuple(range(2, len(bc.labels) + 2)), form="matrix",
                       defect=np.zeros(len(bc.labels)))
    cal = calibrate_focal_plane(bc.starlist, distortion="brown-conrady", attitude="known",
                                attitude_file=att, catalog=hipparcos, epoch="2025-01-01",
                                pixels=PIXELS, detector_px=(2048, 2048))
    assert cal.quality.chi2_in_band and cal.warnings == ()  # --strict exits 0
    assert cal.values["k1"] / cal.sigma["k1"] < -20
    notes = [n for n in cal.quality.notes if "not separately determined" in n]
    assert len(notes) == 1 and notes[0].startswith("k2 and k3 are not separately determined")
    rho = float(re.search(r"correlation ([-+0-9.]+)", notes[0]).group(1))
    assert rho < -0.95
    pred = float(re.search(r"predicts every point there to ([0-9.]+) px", notes[0]).group(1))
    assert pred < 0.6 * 0.0507  # the example's noise, 0.05 px per axis
    assert "consider --fix k" in notes[0]
    # the same rule by hand: the marginal effect of k2 exceeds the noise, the prediction not
    from alignest.estimation.observability import determined_in_practice

    names = list(cal.layout.free_global)
    edge = _detector_edge(cal.intrinsics)  # the detector through the fitted camera
    full = cal.layout.full(np.array([cal.values[n] for n in names]))
    jac = cal.sensor.chain().evaluate(edge, full, jacobians=True).dy_dp @ cal.layout.T_global
    noise = float(np.median(bc.starlist.sigma)) / PIXELS.focal_px
    judged = determined_in_practice(names, cal.estimate.covariance, jac, noise)
    assert judged.determined and "k2" in dict(judged.marginal)
    assert judged.worst_sigma * PIXELS.focal_px == pytest.approx(pred, rel=0.01)


def _detector_edge(intrinsics=None):
    from alignest.calibration.focal_plane.quality import field_of

    return field_of(np.zeros((0, 2)), PIXELS, None, (2048, 2048), intrinsics).edge()


def test_a_row_at_1e200_is_named(sim, hipparcos):
    # the issue: "observed[0, 0] has norm 0" (no file, no row) from QUEST
    sl = _moved(sim.starlist, 0, x=1e200)
    for mode in ("known", "estimated"):
        cal = _calibrate(sl, sim, hipparcos, attitude=mode)
        w = [t for t in cal.warnings if t.startswith(sl.where(0))]
        assert len(w) == 1 and "far outside any field" in w[0] and "(1e+200, " in w[0]
        assert cal.quality.chi2_in_band
    # without pixels: one such row is excluded too (most rows beyond 3 units: pixels)
    fp = PIXELS.to_focal(np.column_stack([sim.starlist.x, sim.starlist.y]))
    fp[0, 0] = 1e200
    cal = _calibrate(_with(sim.starlist, x=fp[:, 0], y=fp[:, 1],
                           sigma=sim.starlist.sigma / PIXELS.focal_px), sim, hipparcos,
                     pixels=None)
    assert any(t.startswith(sl.where(0)) and "far outside" in t for t in cal.warnings)
