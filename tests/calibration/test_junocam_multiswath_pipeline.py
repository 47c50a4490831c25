"""calibrate_junocam_swaths and `alignest calibrate A.csv B.csv C.csv --model junocam`
on star lists written by simulate-swath: truth recovered, outputs, bad input."""

import hashlib
import json

import numpy as np
import pytest

from alignest.calibration.junocam import calibrate_junocam
from alignest.calibration.junocam_multiswath import calibrate_junocam_swaths
from alignest.calibration.junocam_settings import load_settings
from alignest.calibration.junocam_simulate import parse_swath_config, write_simulated_swath
from alignest.cli import main
from alignest.errors import InputError, InsufficientDataError
from alignest.stars.starlist import StarList, read_starlist, write_starlist

SINGLE_KEYS = {"parameters", "R0", "B1", "rms_px", "n_used", "n_discarded", "residuals",
               "correlation", "condition_number", "converged", "termination", "chi2", "dof",
               "reduced_chi2", "warnings", "chi2_band", "noise_checked", "sigma_scale", "held"}


def _config(filt, seed, extra=""):
    return (f'[camera]\nfilter = "{filt}"\n[observation]\nepoch = "2014-02-07"\n'
            f'[noise]\nsigma_px = 0.5\nseed = {seed}\n{extra}')


@pytest.fixture(scope="module")
def lists(tmp_path_factory):
    d = tmp_path_factory.mktemp("swaths")
    out = {}
    for filt, seed in (("red", 11), ("green", 12), ("blue", 13)):
        paths = write_simulated_swath(parse_swath_config(_config(filt, seed), filt),
                                      d / f"{filt}.csv")
        out[filt] = paths
    return out


def _load(lists, names):
    return ([read_starlist(lists[n][0]) for n in names],
            [load_settings(lists[n][1]) for n in names])


@pytest.fixture(scope="module")
def joint(lists):
    sls, sts = _load(lists, ("red", "green", "blue"))
    return calibrate_junocam_swaths(sls, sts)


def test_joint_calibration_recovers_the_truth_within_4_sigma(lists, joint):
    truth = json.loads(lists["red"][2].read_text())
    for n in ("p5", "p6", "p7", "K1"):
        assert abs(joint.values[n] - truth["parameters"][n]) < 4 * joint.sigma[n], n
    for s in joint.swaths:
        assert abs(s.values["p4"] - truth["parameters"]["p4"]) < 4 * s.sigma["p4"]
        # the fitted attitude of subframe 0 against the true R0 (p3 carries ~1e-3 rad)
        d = s.R0 @ np.array(truth["R0"]).T
        angle = np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))
        assert angle < 4 * np.hypot(s.sigma["p3"], s.sigma["p1"])
    assert joint.n_discarded == 0 and joint.estimate.converged
    # p7 from the red swath alone vs jointly
    red = joint.swaths[0].alone
    assert red.sigma["p7"] / joint.sigma["p7"] > 3.0
    words = " ".join(joint.observability_words)
    assert "p7 (optical centre y): 1-sigma" in words and "swath 1 alone" in words


def test_json_keeps_the_single_swath_keys_and_adds_swaths(joint):
    js = joint.to_json()
    assert SINGLE_KEYS <= set(js) and set(js) - SINGLE_KEYS == {"swaths", "estimator",
                                                                "starlist"}
    # the single-swath starlist record, one per swath (in swath order)
    assert [r["name"] for r in js["starlist"]] == ["red.csv", "green.csv", "blue.csv"]
    for rec, s, sw in zip(js["starlist"], joint.swaths, js["swaths"], strict=True):
        path = s.alone.starlist.path
        assert rec == {"path": str(path), "name": path.name, "rows": len(s.alone.starlist),
                       "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
        assert rec["path"] == sw["starlist"]
    assert set(js["parameters"]) == {"p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2"}
    assert set(js["residuals"][0]) == {"star", "x", "y", "x_model", "y_model", "error_px",
                                       "discarded", "subframe"}
    assert len(js["swaths"]) == 3
    assert [s["readout_start_line"] for s in js["swaths"]] == [306.0, 461.0, 616.0]
    a, b = js["swaths"][1]["residual_range"]
    assert b - a == js["swaths"][1]["n_used"] + js["swaths"][1]["n_discarded"]
    assert js["swaths"][0]["alone"]["parameters"]["p7"]["sigma"] > \
        3 * js["parameters"]["p7"]["sigma"]
    assert any(n.endswith("_s3") for n in js["correlation"]["names"])
    json.dumps(js)


def test_kalman_estimator_agrees_with_schur(lists, joint):
    sls, sts = _load(lists, ("red", "green", "blue"))
    k = calibrate_junocam_swaths(sls, sts, estimator="kalman")
    for n in ("p5", "p6", "p7", "K1"):
        assert abs(k.values[n] - joint.values[n]) < 1e-2 * joint.sigma[n], n


def test_single_list_through_the_multi_path_matches_calibrate_junocam(lists):
    sls, sts = _load(lists, ("red",))
    one = calibrate_junocam_swaths(sls, sts)
    ref = calibrate_junocam(sls[0], sts[0])
    for n in ("p4", "p5", "p6", "p7", "K1"):
        assert one.values[n] == pytest.approx(ref.values[n], rel=1e-7, abs=1e-12)
        assert one.sigma[n] == pytest.approx(ref.sigma[n], rel=1e-4)


@pytest.mark.slow
def test_cli_several_star_lists(lists, tmp_path, capsys):
    out = tmp_path / "joint"
    args = ["calibrate", *(str(lists[n][0]) for n in ("red", "green", "blue")),
            "--model", "junocam", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "JunoCam calibration, several swaths" in text and "sigma s1 alone" in text
    js = json.loads((out / "calibration.json").read_text())
    assert len(js["swaths"]) == 3
    header = (out / "residuals.csv").read_text().splitlines()[0]
    assert header.startswith("swath,starlist,star,line,x,y")
    assert (out / "residuals.png").stat().st_size > 1000
    assert "Swaths:" in (out / "report.txt").read_text()
    # --config once per star list
    cfgs = [str(lists[n][1]) for n in ("red", "green")]
    assert main(["calibrate", str(lists["red"][0]), str(lists["green"][0]), "--model",
                 "junocam", "--out", str(tmp_path / "two"), "--json", "--config", cfgs[0],
                 "--config", cfgs[1]]) == 0
    assert len(json.loads(capsys.readouterr().out)["swaths"]) == 2


def test_cli_errors(lists, tmp_path, capsys):
    red, green = str(lists["red"][0]), str(lists["green"][0])
    assert main(["calibrate", red, green, "--model", "junocam", "--config",
                 str(lists["red"][1]), "--out", str(tmp_path / "x")]) == 2
    assert "--config given 1 times for 2 star lists" in capsys.readouterr().err
    assert main(["calibrate", red, green, "--model", "junocam", "--replica-paper",
                 "--out", str(tmp_path / "y")]) == 2
    assert "give one star list" in capsys.readouterr().err
    # a malformed row in the second list: its file and line
    lines = lists["green"][0].read_text().splitlines()
    k = next(i for i, t in enumerate(lines) if t and not t.startswith("#")) + 3
    fields = lines[k].split(",")
    fields[2] = "abc"  # the x column (star, mag, x, y, ...)
    lines[k] = ",".join(fields)
    bad = tmp_path / "green_bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["calibrate", red, str(bad), "--model", "junocam", "--config",
                 str(lists["red"][1]), "--config", str(lists["green"][1]),
                 "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert f"green_bad.csv, line {k + 1}" in err and "x" in err and "alignest: error:" in err


def _rewrite(src, dst, keep=None, star=None, frame=None, sigma=True):
    sl = read_starlist(src)
    idx = np.arange(len(sl)) if keep is None else np.asarray(keep)
    sub = sl.subset(idx)
    stars = sub.star.astype(object)
    if star is not None:
        stars[star[0]] = star[1]
    new = StarList(x=sub.x, y=sub.y, star=stars, sigma=sub.sigma if sigma else None,
                   frame=sub.frame if frame is None else frame, note=sub.note, extra=sub.extra)
    write_starlist(dst, new)
    dst.with_suffix(".toml").write_text(src.with_suffix(".toml").read_text())
    return dst


def test_bad_input_names_file_line_and_swath(lists, tmp_path):
    red, sts_red = read_starlist(lists["red"][0]), load_settings(lists["red"][1])
    # an unknown identifier in the second list: file and line named
    bad = _rewrite(lists["green"][0], tmp_path / "green_bad.csv", star=(4, "HIP 99999999"))
    with pytest.raises(InputError, match=r"green_bad\.csv \(swath 2 of 2\).*line 6.*"
                                         r"HIP 99999999"):
        calibrate_junocam_swaths([red, read_starlist(bad)],
                                 [sts_red, load_settings(bad.with_suffix(".toml"))])
    # a swath with two stars: too few for a start attitude
    few = _rewrite(lists["blue"][0], tmp_path / "blue_few.csv", keep=[0, 1])
    with pytest.raises(InsufficientDataError, match=r"blue_few\.csv \(swath 2 of 2\): too few "
                                                    r"stars.*at least 3 identified") as info:
        calibrate_junocam_swaths([red, read_starlist(few)],
                                 [sts_red, load_settings(few.with_suffix(".toml"))])
    assert str(info.value).count("blue_few.csv") == 1  # the swath's own prefix not repeated
    # six stars: too few for 8 parameters alone, enough for its attitude and spin
    six = _rewrite(lists["blue"][0], tmp_path / "blue_six.csv", keep=np.arange(0, 60, 10))
    cal = calibrate_junocam_swaths([red, read_starlist(six)],
                                   [sts_red, load_settings(six.with_suffix(".toml"))])
    assert "intrinsics held at their start values" in cal.swaths[1].alone_note
    assert cal.swaths[1].alone.fixed["p7"] and not cal.fixed["p7"]
    # two frames in one list
    two = _rewrite(lists["blue"][0], tmp_path / "blue_two.csv",
                   frame=np.array([0, 1] * 55, dtype=object)[:len(read_starlist(
                       lists["blue"][0]))])
    with pytest.raises(InputError, match=r"blue_two\.csv \(swath 2 of 2\): one swath per star "
                                         r"list"):
        calibrate_junocam_swaths([red, read_starlist(two)],
                                 [sts_red, load_settings(two.with_suffix(".toml"))])
    # a sigma column in one list only
    nosig = _rewrite(lists["blue"][0], tmp_path / "blue_nosig.csv", sigma=False)
    with pytest.raises(InputError, match="every star list has a sigma column or none"):
        calibrate_junocam_swaths([red, read_starlist(nosig)],
                                 [sts_red, load_settings(nosig.with_suffix(".toml"))])
    with pytest.raises(InputError, match="one settings object per star list"):
        calibrate_junocam_swaths([red], [])
