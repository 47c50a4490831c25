"""`alignest calibrate A.csv B.csv C.csv --model junocam` with --kalman and --export
spice|sip, on star lists written by simulate-swath (red, green, blue readout regions)."""

import argparse
import json

import numpy as np
import pytest
from astropy.io import fits
from astropy.wcs import WCS

from alignest.calibration.exports import write_exports
from alignest.calibration.junocam_multiswath import calibrate_junocam_swaths
from alignest.calibration.junocam_settings import load_settings
from alignest.calibration.junocam_simulate import parse_swath_config, write_simulated_swath
from alignest.cli import main
from alignest.errors import InputError
from alignest.export.spice import NAIF_IDS, junocam_params_from_ik, read_ik_keywords
from alignest.stars.readers import load_catalog
from alignest.stars.starlist import read_starlist

INTRINSICS = ("p5", "p6", "p7", "K1", "K2")


def _config(filt, seed):
    return (f'[camera]\nfilter = "{filt}"\n[observation]\nepoch = "2014-02-07"\n'
            f'[noise]\nsigma_px = 0.5\nseed = {seed}\n')


@pytest.fixture(scope="module")
def lists(tmp_path_factory):
    """Star list, settings and truth of a red, a green, a blue and a second red swath."""
    d = tmp_path_factory.mktemp("swaths")
    out = {}
    for name, filt, seed in (("red", "red", 11), ("green", "green", 12), ("blue", "blue", 13),
                             ("red2", "red", 14)):
        out[name] = write_simulated_swath(parse_swath_config(_config(filt, seed), filt),
                                          d / f"{name}.csv")
    return out


def _run(capsys, args):
    rc = main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture(scope="module")
def rgb_runs(lists, tmp_path_factory):
    """The joint red + green + blue calibration through the CLI: Schur (with both exports)
    and Kalman; {estimator: (calibration.json, output directory)}."""
    d = tmp_path_factory.mktemp("runs")
    paths = [str(lists[n][0]) for n in ("red", "green", "blue")]
    out = {}
    for est, extra in (("schur", ["--export", "spice,sip", "--sip-frame", "5"]),
                       ("kalman", ["--kalman"])):
        o = d / est
        assert main(["calibrate", *paths, "--model", "junocam", "--out", str(o), *extra]) == 0
        out[est] = (json.loads((o / "calibration.json").read_text()), o)
    return out


# ------------------------------------------------------------------------------ --kalman
@pytest.mark.slow
def test_kalman_joint_calibration_gives_the_schur_intrinsics(rgb_runs):
    schur, kalman = rgb_runs["schur"][0], rgb_runs["kalman"][0]
    assert schur["estimator"] == "schur" and kalman["estimator"] == "kalman"
    for n in ("p5", "p6", "p7", "K1"):  # the library tests' tolerance
        s = schur["parameters"][n]
        assert abs(kalman["parameters"][n]["value"] - s["value"]) < 1e-2 * s["sigma"], n
    # and the per-swath spins
    for a, b in zip(schur["swaths"], kalman["swaths"], strict=True):
        p4 = a["parameters"]["p4"]
        assert abs(b["parameters"]["p4"]["value"] - p4["value"]) < 1e-2 * p4["sigma"]
    report = (rgb_runs["kalman"][1] / "report.txt").read_text()
    assert "estimator: kalman" in report
    assert "estimator: schur" in (rgb_runs["schur"][1] / "report.txt").read_text()


def test_kalman_with_one_junocam_star_list_is_refused(lists, tmp_path, capsys):
    red = str(lists["red"][0])
    rc, _, err = _run(capsys, ["calibrate", red, "--model", "junocam", "--kalman",
                               "--out", str(tmp_path / "one")])
    assert rc == 2
    assert f"{red}: --kalman with --model junocam selects the sequential" in err
    assert "give several star lists" in err
    assert not (tmp_path / "one").exists()  # refused before any output


# ------------------------------------------------------------------------ --export spice
@pytest.mark.slow
def test_spice_export_round_trips_the_joint_intrinsics_for_every_swath(lists, rgb_runs):
    js, out = rgb_runs["schur"]
    text = (out / "junocam.ti").read_text()
    kw = read_ik_keywords(text, source="junocam.ti")
    ids = sorted({int(k.split("_")[0][3:]) for k in kw})
    assert ids == [-61503, -61502, -61501, -61500]
    joint = {n: js["parameters"][n]["value"] for n in INTRINSICS}
    assert js["parameters"]["K2"]["fixed"] and joint["K2"] != 0.0  # held at its [initial]
    for name, filt, sw in zip(("red", "green", "blue"), ("RED", "GREEN", "BLUE"),
                              js["swaths"], strict=True):
        config = load_settings(lists[name][1]).config
        assert sw["readout_start_line"] == config.readout_start_line
        back = junocam_params_from_ik(kw, filter=filt, config=config)
        for n in INTRINSICS:
            assert back[n] == pytest.approx(joint[n], rel=1e-13, abs=1e-25), (name, n)
    # one p7 for all: the filters' DISTORTION_Y differ by their readout offsets only
    dy = {f: kw[f"INS{NAIF_IDS[f]}_DISTORTION_Y"] for f in ("RED", "GREEN", "BLUE")}
    assert dy["GREEN"] - dy["RED"] == pytest.approx(155.0, abs=1e-9)
    assert dy["BLUE"] - dy["GREEN"] == pytest.approx(155.0, abs=1e-9)
    assert "INS-61500_DISTORTION_Y" not in kw
    for k, name in enumerate(("red", "green", "blue"), 1):
        assert f"{k}. {lists[name][0]}" in text
    assert "estimator schur" in text and "(held fixed)" in text


def test_single_list_spice_export_writes_the_fixed_k2_the_fit_used(lists, tmp_path):
    """One star list: a K2 held at a nonzero value ([initial] of simulate-swath) is
    exported as that value (the kernel is the fitted model), marked held fixed."""
    red = lists["red"][0]
    out = tmp_path / "one"
    assert main(["calibrate", str(red), "--model", "junocam", "--out", str(out),
                 "--export", "spice"]) == 0
    js = json.loads((out / "calibration.json").read_text())
    k2 = js["parameters"]["K2"]
    assert k2["fixed"] and k2["value"] != 0.0
    text = (out / "junocam.ti").read_text()
    back = junocam_params_from_ik(read_ik_keywords(text, source="junocam.ti"), filter="RED",
                                  config=load_settings(lists["red"][1]).config)
    for n in INTRINSICS:
        assert back[n] == pytest.approx(js["parameters"][n]["value"], rel=1e-13, abs=1e-25), n
    assert "(held fixed)" in text and "not estimated" not in text


@pytest.mark.slow
def test_swaths_of_one_filter_share_its_block(lists, tmp_path, capsys):
    out = tmp_path / "rr"
    reds = [str(lists["red"][0]), str(lists["red2"][0])]
    rc, _, err = _run(capsys, ["calibrate", *reds, str(lists["green"][0]), "--model",
                               "junocam", "--out", str(out), "--export", "spice", "--json"])
    assert rc == 0, err
    text = (out / "junocam.ti").read_text()
    kw = read_ik_keywords(text)
    assert text.count("INS-61503_DISTORTION_Y") == 1
    assert sorted({int(k.split("_")[0][3:]) for k in kw}) == [-61503, -61502, -61500]
    assert "RED (INS-61503) is written once for the 2 swaths of that filter" in text
    assert reds[0] in text and reds[1] in text
    js = json.loads((out / "calibration.json").read_text())
    back = junocam_params_from_ik(kw, filter="RED",
                                  config=load_settings(lists["red2"][1]).config)
    assert back["p7"] == pytest.approx(js["parameters"]["p7"]["value"], rel=1e-13)


def test_one_filter_with_two_readout_regions_is_refused_naming_both(lists, tmp_path, capsys):
    red, green = str(lists["red"][0]), str(lists["green"][0])
    rc, _, err = _run(capsys, ["calibrate", red, green, "--model", "junocam", "--out",
                               str(tmp_path / "x"), "--export", "spice", "--ik-filter",
                               "RED,RED"])
    assert rc == 2
    assert f"{red} and {green} are both filter RED but their readout regions differ" in err
    assert "L = 306, H = 128, w = 80 against L = 461" in err
    assert not (tmp_path / "x").exists()  # decided from the settings, before the fit


def test_joint_export_problems_the_settings_decide_are_refused_before_the_fit(
        lists, tmp_path, capsys):
    """A readout region that is no filter's (without --ik-filter) and a --sip-frame
    outside a swath: refused before the fit, nothing written."""
    red = str(lists["red"][0])
    odd = tmp_path / "odd.csv"
    odd.write_text(lists["green"][0].read_text())
    (tmp_path / "odd.toml").write_text(lists["green"][1].read_text().replace(
        "readout_start_line = 461.0", "readout_start_line = 470.0"))
    rc, _, err = _run(capsys, ["calibrate", red, str(odd), "--model", "junocam", "--out",
                               str(tmp_path / "y"), "--export", "spice"])
    assert rc == 2
    assert f"{odd} (swath 2 of 2): readout start line 470 is none of the filters'" in err
    assert not (tmp_path / "y").exists()
    rc, _, err = _run(capsys, ["calibrate", red, str(lists["green"][0]), "--model", "junocam",
                               "--out", str(tmp_path / "z"), "--export", "sip",
                               "--sip-frame", "40"])
    assert rc == 2 and f"--sip-frame 40: {red} (swath 1 of 2) has subframes 0 .. 39" in err
    assert not (tmp_path / "z").exists()


def test_ik_filter_of_a_joint_calibration_is_checked_before_the_fit(tmp_path, capsys):
    # star lists without an epoch: the fit would fail; the option is refused first
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for f in (a, b):
        f.write_text("star,x,y\nHR 4104,556.46,205.279\n")
    base = ["calibrate", str(a), str(b), "--model", "junocam", "--export", "spice"]
    rc, _, err = _run(capsys, [*base, "--ik-filter", "RED"])
    assert rc == 2 and "with 2 star lists give one filter per star list" in err
    rc, _, err = _run(capsys, [*base, "--ik-filter", "RED,ORANGE"])
    assert rc == 2 and f"unknown JunoCam filter 'ORANGE' for {b}" in err
    rc, _, err = _run(capsys, ["calibrate", str(a), str(b), "--model", "junocam",
                               "--ik-filter", "RED,RED"])
    assert rc == 2 and "--ik-filter applies only with --export spice" in err


# -------------------------------------------------------------------------- --export sip
def _wcs(path):
    return WCS(fits.Header.fromstring(path.read_text(), sep="\n"))


@pytest.mark.slow
def test_sip_export_one_header_per_swath_reproduces_the_joint_fit(lists, rgb_runs):
    js, out = rgb_runs["schur"]
    epoch = load_settings(lists["red"][1]).epoch
    cat = load_catalog("hipparcos")
    s = 5
    for k, sw in enumerate(js["swaths"], 1):
        hdr, txt = out / f"sip_s{k}.hdr", out / f"sip_s{k}.txt"
        notes = txt.read_text()
        assert f"swath {k} of 3, {sw['starlist']}" in notes and f"subframe {s} of 40" in notes
        assert "the joint fit's, shared by every swath" in notes
        a, b = sw["residual_range"]
        rows = [r for r in js["residuals"][a:b] if r["subframe"] == s]
        assert rows, f"swath {k} has no star in subframe {s}"
        # each star's direction through the swath's header -> the joint model's pixel
        d = cat.unit_vectors(epoch, indices=[cat.lookup(r["star"]) for r in rows])
        ra = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0
        dec = np.degrees(np.arcsin(d[:, 2]))
        px, py = _wcs(hdr).all_world2pix(ra, dec, 1, tolerance=1e-10, maxiter=50)
        got = np.stack([px - 0.5, py - 0.5 + 128 * s], -1)
        want = np.array([[r["x_model"], r["y_model"]] for r in rows])
        assert np.max(np.linalg.norm(got - want, axis=1)) < 0.01, k
    # the swaths' headers differ (own attitude and readout region)
    h1, h2 = (_wcs(out / f"sip_s{k}.hdr") for k in (1, 2))
    assert abs(h1.wcs.crpix[1] - h2.wcs.crpix[1]) == pytest.approx(155.0, abs=1e-6)


def test_sip_frame_outside_a_swath_is_refused_naming_it(lists, tmp_path):
    sls = [read_starlist(lists[n][0]) for n in ("red", "green")]
    sts = [load_settings(lists[n][1]) for n in ("red", "green")]
    cal = calibrate_junocam_swaths(sls, sts)
    args = argparse.Namespace(sip_frame="40", sip_order=None, ik_filter=None)
    with pytest.raises(InputError, match=rf"--sip-frame 40: {lists['red'][0]} \(swath 1 of 2\) "
                                         r"has subframes 0 \.\. 39"):
        write_exports("junocam", cal, tmp_path, args, ["sip"])
    assert not list(tmp_path.glob("sip_s*"))  # nothing half-written
