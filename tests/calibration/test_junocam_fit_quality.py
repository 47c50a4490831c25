"""JunoCam calibrations say when a fit is wrong (issue 12, items 1, 2, 5, 6): the
reproductions of the issue, single swath and joint."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam import calibrate_junocam
from alignest.calibration.junocam_settings import load_settings
from alignest.calibration.junocam_simulate import parse_swath_config, write_simulated_swath
from alignest.stars.starlist import read_starlist

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"
RED = (ROOT / "scenarios" / "junocam" / "swaths" / "red.toml").read_text(encoding="utf-8")


def _swath(tmp_path: Path, name: str, text: str, sigma_column: float | None = None) -> Path:
    """Simulate a swath from ``text``; optionally overwrite its sigma column."""
    csv, _, _ = write_simulated_swath(parse_swath_config(text, f"{name}.toml"),
                                      tmp_path / f"{name}.csv")
    if sigma_column is not None:
        lines = csv.read_text(encoding="utf-8").splitlines()
        head = next(i for i, t in enumerate(lines) if not t.startswith("#"))
        col = lines[head].split(",").index("sigma")
        for i in range(head + 1, len(lines)):
            parts = lines[i].split(",")
            parts[col] = repr(sigma_column)
            lines[i] = ",".join(parts)
        csv.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return csv


def _calibrate(csv: Path, **kw):
    return calibrate_junocam(read_starlist(csv), load_settings(csv.with_suffix(".toml")), **kw)


def test_noise_100x_the_sigma_column_is_a_warning(tmp_path):
    # the reproduction: noise 50 px, sigma column 0.5 px -> p7 = 333 +- 4.4 px
    # (truth 625), exit 0 and no word. Now chi2 / dof ~ 1e4 is outside its band.
    csv = _swath(tmp_path, "red50", RED.replace("sigma_px = 0.5", "sigma_px = 50.0"), 0.5)
    cal = _calibrate(csv)
    q = cal.quality
    assert q.converged and q.noise_checked and not q.chi2_in_band
    assert q.reduced_chi2 > 3000
    assert abs(cal.values["p7"] - 625.02) > 10 * cal.sigma["p7"]  # wrong, as the issue says
    chi = [w for w in cal.warnings if w.startswith("chi2 / dof")]
    assert len(chi) == 1 and "above the 99.9 % band" in chi[0]
    js = cal.to_json()
    assert js["converged"] is True and js["dof"] == q.dof and js["noise_checked"] is True
    assert js["reduced_chi2"] == pytest.approx(js["chi2"] / js["dof"])
    assert chi[0] in js["warnings"]
    lo, hi = js["chi2_band"]
    assert lo < 1 < hi and js["reduced_chi2"] > hi


def test_a_term_held_at_zero_that_the_data_need_is_a_warning(tmp_path):
    # truth K2 = 3e-13, calibrated with K2 fixed at 0 (the default): RMS ~2.3 px against
    # sigma 0.5; freeing K2 fits
    text = RED.replace("K2 = 2.7381910042256151e-14", "K2 = 3e-13")
    csv = _swath(tmp_path, "k2", text)
    held = _calibrate(csv, fix={"K2": 0.0})  # the settings beside it hold K2 at the truth
    assert held.rms_px > 1.5
    assert held.quality.chi2_in_band is False
    assert any(w.startswith("chi2 / dof") and "a parameter held fixed" in w
               for w in held.warnings)
    freed = _calibrate(csv, free=["K2"])  # starts at the settings' value
    assert freed.quality.chi2_in_band is True
    assert not any(w.startswith("chi2 / dof") for w in freed.warnings)


def test_right_noise_is_inside_the_band_and_scatter_weights_are_not_checked(tmp_path):
    good = _calibrate(_swath(tmp_path, "red", RED))
    assert good.quality.chi2_in_band and not any(w.startswith("chi2") for w in good.warnings)
    assert good.sigma_scale == 1.0
    example = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")))
    q = example.quality
    assert q.band is None and q.reduced_chi2 == pytest.approx(1.0)
    assert "noise was not checked" in q.notes[0]
    assert example.sigma_scale == pytest.approx(0.6509, rel=1e-3)
    assert example.to_json()["noise_checked"] is False


def test_a_start_that_cannot_converge_is_a_warning(tmp_path):
    # the reproduction: settings with p5 = -1443.2 end at max-iterations
    d = tmp_path / "neg"
    d.mkdir()
    (d / "s.csv").write_bytes(EXAMPLE.read_bytes())
    text = EXAMPLE.with_suffix(".toml").read_text(encoding="utf-8")
    (d / "s.toml").write_text(text.replace("p5 = 1443.2 ", "p5 = -1443.2"), encoding="utf-8")
    cal = _calibrate(d / "s.csv")
    assert not cal.quality.converged and cal.quality.status == "max-iterations"
    assert cal.warnings[0].startswith("the fit did not converge (max-iterations)")
    assert cal.to_json()["converged"] is False
    # an unfinished fit's sigmas mean nothing: no "not determined" words about them
    assert not any("not determined in practice" in w for w in cal.warnings)


def test_every_row_twice_is_reported_and_changes_nothing(tmp_path):
    cal = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")))
    lines = EXAMPLE.read_text(encoding="utf-8").splitlines()
    head = next(i for i, t in enumerate(lines) if not t.startswith("#"))
    doubled = lines[:head + 1] + [t for t in lines[head + 1:] for _ in (0, 1)]
    d = tmp_path / "twice.csv"
    d.write_text("\n".join(doubled) + "\n", encoding="utf-8")
    (tmp_path / "twice.toml").write_bytes(EXAMPLE.with_suffix(".toml").read_bytes())
    twice = _calibrate(d)
    for n in cal.free_names:  # the sigmas do not shrink by 1/sqrt(2)
        assert twice.sigma[n] == pytest.approx(cal.sigma[n], rel=1e-9), n
        assert twice.values[n] == pytest.approx(cal.values[n], rel=1e-9, abs=1e-12), n
    reps = [w for w in twice.warnings if "repeats line" in w]
    assert len(reps) == 10  # one per repeat up to ten, then a count
    first = head + 2  # the first data line (1-based) and its copy below it
    assert re.match(rf".*twice\.csv, line {first + 1} \(frame 0, HR \d+\) repeats line "
                    rf"{first} exactly \(same frame, star, x and y\): excluded", reps[0])
    assert any("68 more exact repeats of earlier rows excluded (78 in all)" in w
               for w in twice.warnings)


def test_framelet_overlap_blips_are_not_duplicates(tmp_path):
    # one star at two positions in overlapping framelets is legitimate
    csv = _swath(tmp_path, "red", RED)
    sl = read_starlist(csv)
    stars = [s for s in sl.star if s]
    assert len(set(stars)) < len(stars)  # the simulation has such pairs
    cal = _calibrate(csv)
    assert not any("repeats" in w for w in cal.warnings)


def test_single_swath_p7_is_not_determined_in_practice_and_says_why():
    # the rule of the full covariance (docs/reliability.md): the camera's prediction of a
    # blip, the image's attitude marginalised, is uncertain by p7's sigma in y -- one
    # readout strip does not tell the optical centre from the turn about the spin axis
    cal = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")))
    weak = [w for w in cal.warnings if "not determined in practice" in w]
    assert len(weak) == 1 and weak[0].startswith("p7 (optical centre y)")
    m = re.search(r"reaches ([0-9.]+) px in x, ([0-9.]+) px in y, up to ([0-9.]+) times the "
                  r"per-axis noise of the blips \(([0-9.]+) px\)", weak[0])
    ex, ey, ratio, noise = (float(v) for v in m.groups())
    assert ey == pytest.approx(cal.sigma["p7"], rel=0.1)  # p7 moves a blip 1:1 in y
    assert ex < noise < ey and ratio == pytest.approx(ey / noise, rel=1e-2)
    assert noise == pytest.approx(cal.sigma_scale, rel=1e-2) and ratio > 10
    assert re.search(r"share of the variance where it is largest: p7 100 %", weak[0])
    assert "correlated with p3" in weak[0] and "other filters" in weak[0]
    # the attitude p1 .. p4 is the image's, like a frame's: not judged
    assert not re.search(r"\bp[1-4] \(", weak[0].split(" are not determined")[0])
    # K1 is determined well below the noise: not among the parameters named
    assert "K1 (" not in weak[0].split(" not determined")[0]


def test_joint_fit_reports_its_quality(tmp_path):
    from alignest.calibration.junocam_multiswath import calibrate_junocam_swaths

    paths = [_swath(tmp_path, c, (ROOT / "scenarios" / "junocam" / "swaths" / f"{c}.toml")
                    .read_text(encoding="utf-8")) for c in ("red", "green")]
    cal = calibrate_junocam_swaths([read_starlist(p) for p in paths],
                                   [load_settings(p.with_suffix(".toml")) for p in paths])
    q = cal.quality
    assert q.converged and q.noise_checked and q.chi2_in_band
    js = json.loads(json.dumps(cal.to_json()))
    assert js["dof"] == q.dof == cal.estimate.dof
    assert js["warnings"] == list(cal.warnings)
    # the joint p7 is better than either swath's alone, and the words say it in the warnings
    # only when its 1-sigma still moves a blip by more than the noise
    alone = min(s.alone.sigma["p7"] for s in cal.swaths)
    assert cal.sigma["p7"] < alone
    p7 = [w for w in cal.warnings if w.startswith("p7 ")]
    assert bool(p7) == (cal.sigma["p7"] > 0.5)
    assert np.all([not w.startswith("p3_s") for w in cal.warnings])


def test_calibration_file_holds_the_intrinsics_and_frees_the_attitude(tmp_path):
    # --calibration FILE.json: the camera's p5 .. K2 of an earlier calibration held, the
    # new swath's attitude and spin p1 .. p4 estimated
    from alignest.calibration.junocam_cli import calibrate_request, calibrate_requests
    from alignest.calibration.request import CalibrationRequest

    first = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")))
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(first.to_json()), encoding="utf-8")
    red = _swath(tmp_path, "red", RED)
    cal = calibrate_request(CalibrationRequest(starlist=red, calibration=path))
    for n in ("p5", "p6", "p7", "K1", "K2"):
        assert cal.fixed[n] and cal.values[n] == first.values[n] and cal.sigma[n] is None
    assert all(not cal.fixed[n] for n in ("p1", "p2", "p3", "p4"))
    assert cal.held == f"held at the values of {path}: p5, p6, p7, K1, K2"
    assert cal.to_json()["held"] == cal.held
    # the real camera's values do not fit the simulated camera (p7 625 vs 597): said
    assert not cal.quality.chi2_in_band
    # --fix wins, --free releases
    cal2 = calibrate_request(CalibrationRequest(starlist=red, calibration=path,
                                                fix={"p7": 625.02}, free=("K1",)))
    assert cal2.values["p7"] == 625.02 and not cal2.fixed["K1"] and cal2.fixed["p5"]
    assert "given by --fix: p7" in cal2.held and "freed by --free: K1" in cal2.held
    # several swaths: every shared intrinsic held, no global parameter left free
    green = _swath(tmp_path, "green", (ROOT / "scenarios" / "junocam" / "swaths" /
                                       "green.toml").read_text(encoding="utf-8"))
    joint = calibrate_requests([CalibrationRequest(starlist=p, calibration=path)
                                for p in (red, green)])
    assert joint.layout.n_free_global == 0 and joint.quality.converged
    assert joint.held.startswith("held at the values of")


def test_calibration_file_of_the_other_model_is_refused(tmp_path):
    from alignest.calibration.junocam_cli import calibrate_request
    from alignest.calibration.request import CalibrationRequest
    from alignest.errors import InputError

    path = tmp_path / "fp.json"
    path.write_text(json.dumps({"model": "focal-plane", "parameters": {"a10": {"value": 0}}}),
                    encoding="utf-8")
    with pytest.raises(InputError, match="--model junocam needs the calibration.json of a "
                                         "JunoCam calibration"):
        calibrate_request(CalibrationRequest(starlist=EXAMPLE, calibration=path))
    with pytest.raises(InputError, match="no such file"):
        calibrate_request(CalibrationRequest(starlist=EXAMPLE, calibration=tmp_path / "x"))


def test_every_parameter_fixed_evaluates_the_calibration():
    # issue 12, item 16 for JunoCam: every parameter held (was: a LAPACK shape error)
    first = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")))
    held = calibrate_junocam(read_starlist(EXAMPLE), load_settings(EXAMPLE.with_suffix(
        ".toml")), fix=dict(first.values))
    assert held.free_names == () and all(held.fixed.values())
    assert held.quality.converged and held.rms_px == pytest.approx(first.rms_px, rel=1e-9)
    assert held.quality.termination.startswith("nothing to estimate")
    assert held.n_discarded == first.n_discarded
