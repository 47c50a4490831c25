"""`alignest simulate-starlist` and `alignest calibrate --model focal-plane`, with exports."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from alignest.cli import main

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "scenarios" / "star_tracker" / "example.toml"
JUNOCAM = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"
PIX = ["--focal-px", "5807.6", "--centre", "1023.5,1023.5"]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("st")
    sl, att = d / "st.csv", d / "st_att.csv"
    assert main(["simulate-starlist", str(EXAMPLE), "--out", str(sl), "--attitude-out",
                 str(att)]) == 0
    return d, sl, att


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("alignest: error: ") and err.count("\n") == 1, err
    return err


def test_simulate_writes_list_attitudes_and_truth(simulated, capsys):
    d, sl, att = simulated
    lines = sl.read_text().splitlines()
    assert lines[0].startswith("# simulated by alignest simulate-starlist")
    assert lines[1] == "star,mag,x,y,sigma,frame,note"
    assert att.read_text().splitlines()[1] == "frame,q1,q2,q3,q4"
    truth = json.loads((d / "st.truth.json").read_text())
    assert truth["units"] == "px" and truth["focal_px"] == 5807.6 and len(truth["frames"]) == 30
    assert truth["n_rows"] == len(lines) - 2 and truth["parameters"]["b10"] == truth[
        "parameters"]["a01"]
    assert truth["sigma"] == pytest.approx(5807.6 * math.radians(0.0005))
    out = d / "m.csv"
    assert main(["simulate-starlist", str(EXAMPLE), "--out", str(out), "--attitude-out",
                 str(d / "m_att.csv"), "--attitude-format", "matrix", "--seed", "3",
                 "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["seed"] == 3 and (d / "m_att.csv").read_text().splitlines()[1].startswith(
        "frame,m11,m12,m13")
    # a missing directory of --out is created (as calibrate --out creates its own)
    assert main(["simulate-starlist", str(EXAMPLE), "--out", str(d / "no" / "x.csv")]) == 0
    assert sorted(p.name for p in (d / "no").iterdir()) == ["x.csv", "x.truth.json"]
    capsys.readouterr()
    bad = d / "bad.toml"
    bad.write_text(EXAMPLE.read_text().replace("mag_limit = 6.0", "mag_limit = 6.0\ncolour = 1"))
    assert "[sensor] unknown key 'colour'" in _err(
        capsys, ["simulate-starlist", str(bad), "--out", str(d / "y.csv")])


@pytest.mark.slow
@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_calibrate_round_trip_and_sip_export(simulated, capsys, attitude):
    d, sl, att = simulated
    out = d / f"cal_{attitude}"
    argv = ["calibrate", str(sl), "--model", "focal-plane", "--order", "3", "--epoch",
            "2025-01-01", "--attitude", attitude, "--out", str(out), "--export", "sip",
            "--detector-size", "2048,2048", "--sip-frame", "4", *PIX]
    if attitude == "known":
        argv += ["--attitude-file", str(att)]
    assert main(argv + ["--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert json.loads((out / "calibration.json").read_text()) == obj
    assert obj["model"] == "focal-plane" and obj["attitude"] == attitude and obj["units"] == "px"
    truth = json.loads((d / "st.truth.json").read_text())
    for name, p in obj["parameters"].items():
        if p["sigma"]:
            assert abs(p["value"] - truth["parameters"][name]) < 4 * p["sigma"], name
    assert obj["n_used"] + obj["n_discarded"] == truth["n_rows"]
    lines = (out / "residuals.csv").read_text().splitlines()
    assert lines[0] == "frame,star,line,x,y,x_model,y_model,dx,dy,error,discarded,reason"
    assert len(lines) == truth["n_rows"] + 1
    assert (out / "residuals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Observability" in (out / "report.txt").read_text()
    notes = (out / "sip.txt").read_text()
    assert "frame 4" in notes and "theta3: absorbed" in notes and "pixel -> world" in notes
    # the header maps a measured star to its catalog direction (astropy, FITS = ours + 1)
    from astropy.io import fits
    from astropy.wcs import WCS

    from alignest.stars.readers import read_hipparcos
    from alignest.stars.starlist import read_starlist

    w = WCS(fits.Header.fromstring((out / "sip.hdr").read_text(), sep="\n"))
    s = read_starlist(sl)
    rows = np.flatnonzero(np.asarray(s.frame, dtype=int) == 4)
    ra, dec = w.all_pix2world(s.x[rows], s.y[rows], 0)
    cat = read_hipparcos()
    v = cat.unit_vectors("2025-01-01", indices=cat.lookup(s.star[rows].tolist()))
    u = np.stack([np.cos(np.radians(dec)) * np.cos(np.radians(ra)),
                  np.cos(np.radians(dec)) * np.sin(np.radians(ra)), np.sin(np.radians(dec))], 1)
    sep = np.degrees(np.arccos(np.clip(np.sum(u * v, 1), -1, 1))) * 3600
    assert np.sqrt(np.mean(sep**2)) < 2.5 * math.sqrt(2) * 1.8  # the noise, 1.8 arcsec per axis


@pytest.mark.slow
def test_kalman_option_and_pixels_without_sigma(simulated, capsys):
    d, sl, att = simulated
    out = d / "kal"
    assert main(["calibrate", str(sl), "--model", "focal-plane", "--order", "2", "--epoch",
                 "2025-01-01", "--kalman", "--no-reject", "--out", str(out), *PIX]) == 0
    text = capsys.readouterr().out
    assert "estimator: kalman" in text and "attitude: estimated" in text
    assert "a priori from QUEST" in text


@pytest.mark.slow
def test_focal_plane_bad_input(simulated, capsys, tmp_path):
    d, sl, att = simulated
    base = ["calibrate", str(sl), "--model", "focal-plane", "--epoch", "2025-01-01", "--out",
            str(tmp_path / "o")]
    o3 = base + ["--order", "3"]
    assert "needs --order N" in _err(capsys, base)
    assert "--attitude known needs --attitude-file" in _err(capsys, o3 + ["--attitude", "known"])
    assert "both --focal-px F and --centre" in _err(capsys, o3 + ["--focal-px", "100"])
    assert "--centre 'a,b': expected two numbers" in _err(
        capsys, o3 + ["--focal-px", "100", "--centre", "a,b"])
    assert "give --fov-deg" in _err(capsys, o3 + ["--constraints", "orthogonal"])
    assert "unknown constraint set 'nope'" in _err(capsys, o3 + ["--constraints", "nope"])
    assert "--replica-paper is an option of --model junocam" in _err(
        capsys, o3 + ["--replica-paper"])
    # --free frees the principal point of brown-conrady only (the polynomial absorbs a wrong
    # --centre; its coefficients are free unless the constraint set or --fix holds them)
    assert "--free a30: with the polynomial distortion every coefficient up to --order is " \
        "estimated" in _err(capsys, o3 + ["--free", "a30"])
    assert "no SPICE export" in _err(capsys, o3 + ["--export", "spice"])
    assert "--export sip needs pixel coordinates" in _err(capsys, o3 + ["--export", "sip"])
    assert "needs --detector-size" in _err(capsys, o3 + ["--export", "sip", *PIX])
    assert "--sip-frame applies only with --export sip" in _err(capsys, o3 + ["--sip-frame",
                                                                              "1"])
    assert "unknown export" in _err(capsys, o3 + ["--export", "fits"])
    assert "--sip-frame '999': no such frame" in _err(
        capsys, o3 + ["--export", "sip", "--detector-size", "2048,2048", "--sip-frame", "999",
                      *PIX])
    missing = tmp_path / "att.csv"
    missing.write_text("\n".join(att.read_text().splitlines()[:-1]) + "\n")
    err = _err(capsys, o3 + ["--attitude-file", str(missing), *PIX])
    assert f"{missing}: no attitude for frame 29 ({sl}, line" in err
    nonunit = tmp_path / "nu.csv"
    lines = att.read_text().splitlines()
    lines[3] = "1,0.5,0.5,0.5,0.6"
    nonunit.write_text("\n".join(lines) + "\n")
    assert f"{nonunit}, line 4 (frame 1): the quaternion" in _err(
        capsys, o3 + ["--attitude-file", str(nonunit), *PIX])
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,star,x,y\n0,HIP 32349,1,2\n0,HIP 1,x,3\n")
    assert f"{bad}, line 3 (star HIP 1): x is not a number" in _err(
        capsys, ["calibrate", str(bad), "--model", "focal-plane", "--order", "1", "--epoch",
                 "2025"])
    bad.write_text("frame,star,x,y\n0,HIP 32349,0.01,0.02\n0,HIP 9999999,0.02,0.01\n")
    assert f"{bad}, line 3: unknown star identifier 'HIP 9999999'" in _err(
        capsys, ["calibrate", str(bad), "--model", "focal-plane", "--order", "1", "--epoch",
                 "2025"])
    assert "--order is an option of --model focal-plane, not of --model junocam" in _err(
        capsys, ["calibrate", str(JUNOCAM), "--model", "junocam", "--order", "3"])
    for flag in ("--detector-size", "--detector-px"):  # one option, two spellings
        assert "--detector-size is an option of --model focal-plane, not of --model junocam" \
            in _err(capsys, ["calibrate", str(JUNOCAM), "--model", "junocam", flag, "1,1"])


def test_one_detector_size_for_screening_and_exports(simulated, capsys, tmp_path):
    # was two options on one command, --detector-px (screening, field) and --detector-size
    # (SIP and OpenCV), neither implying the other; now one, --detector-px its alias
    from alignest.stars.starlist import read_starlist

    d, sl, att = simulated
    s = read_starlist(sl)
    outside = int(np.sum(np.asarray(s.x) > 1899.5))
    assert outside > 0
    for flag in ("--detector-px", "--detector-size"):
        out = tmp_path / flag.strip("-")
        assert main(["calibrate", str(sl), "--model", "focal-plane", "--order", "2", "--epoch",
                     "2025-01-01", "--attitude-file", str(att), *PIX, flag, "1900,2048",
                     "--export", "sip", "--sip-order", "2", "--out", str(out),
                     "--json"]) == 0
        obj = json.loads(capsys.readouterr().out)
        left = [e for e in obj["exclusions"] if "outside the 1900 x 2048 px detector" in e]
        assert len(left) == outside  # the screening
        hdr = (out / "sip.hdr").read_text()
        assert "NAXIS1  =                 1900" in hdr and "NAXIS2  =                 2048" in hdr
        assert "the 1900 x 2048 px detector" in (out / "report.txt").read_text()


@pytest.mark.slow
def test_junocam_exports(tmp_path, capsys):
    from alignest.export.spice import junocam_params_from_ik, read_ik_keywords

    out = tmp_path / "j"
    assert main(["calibrate", str(JUNOCAM), "--model", "junocam", "--out", str(out),
                 "--export", "spice", "--export", "sip", "--sip-frame", "3", "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    kw = read_ik_keywords((out / "junocam.ti").read_text(), source="junocam.ti")
    back = junocam_params_from_ik(kw, filter="RED")
    for n in ("p5", "p6", "p7", "K1"):
        assert back[n] == pytest.approx(obj["parameters"][n]["value"], rel=1e-12)
    assert "INS-61503_DISTORTION_Y" in kw
    notes = (out / "sip.txt").read_text()
    assert "subframe 3 of 40" in notes and "subframes: not representable" in notes
    assert (out / "sip.hdr").read_text().rstrip().endswith("END")
    assert "--ik-filter applies only" in _err(
        capsys, ["calibrate", str(JUNOCAM), "--model", "junocam", "--ik-filter", "RED"])


@pytest.mark.slow
def test_match_radius_identifies_blips(simulated, capsys, tmp_path):
    """--match-radius for --model focal-plane: px with --focal-px; default off."""
    from alignest.stars.starlist import read_starlist, write_starlist

    d, sl, att = simulated
    s = read_starlist(sl)
    rows = np.sort(np.random.default_rng(2).choice(len(s), len(s) // 5, replace=False))
    star = np.array(s.star, dtype=object)
    star[rows] = ""
    blank = write_starlist(tmp_path / "blank.csv", s.with_stars(star))
    base = ["calibrate", str(blank), "--model", "focal-plane", "--order", "3", "--epoch",
            "2025-01-01", "--attitude-file", str(att), *PIX]
    out = tmp_path / "m"
    assert main(base + ["--match-radius", "15", "--out", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    obj = json.loads(cap.out)
    ident = obj["identifications"]
    assert ident["match_radius"] == 15.0 and ident["units"] == "px"
    assert len(ident["blips"]) == rows.size
    matched = [b for b in ident["blips"] if b["status"] == "matched"]
    assert len(matched) >= 0.95 * rows.size
    assert all(b["star"] == s.star[b["row"]] for b in matched)  # none wrong
    truth = json.loads((d / "st.truth.json").read_text())
    for name, p in obj["parameters"].items():
        if p["sigma"]:
            assert abs(p["value"] - truth["parameters"][name]) < 4 * p["sigma"], name
    assert obj["n_used"] + obj["n_discarded"] == truth["n_rows"] - (rows.size - len(matched))
    report = (out / "report.txt").read_text()
    assert "Identification of unidentified blips:" in report and "match radius 15 px" in report
    b = matched[0]
    assert any(line.split()[:4] == [str(b["line"]), str(b["frame"]), *b["star"].split()]
               for line in report.splitlines())
    # default: no identification, the blips are excluded as before
    assert main(base + ["--out", str(tmp_path / "off"), "--json"]) == 0
    cap = capsys.readouterr()
    off = json.loads(cap.out)
    assert "identifications" not in off
    assert off["n_used"] + off["n_discarded"] == truth["n_rows"] - rows.size
    # one line for all the blips (not one per blip: 740 on the ESA images), the per-row
    # detail in calibration.json's exclusions (and the report)
    assert cap.err.count("unidentified blip") == 1
    assert f"alignest: warning: {blank}: {rows.size} unidentified blip(s) (empty star " \
        "column) not used: " in cap.err and f"and {rows.size - 3} more" in cap.err
    assert sum("unidentified blip: not used" in e for e in off["exclusions"]) == rows.size
    assert sum("unidentified blip" in w for w in off["warnings"]) == 1
    report = (tmp_path / "off" / "report.txt").read_text()
    assert report.count("unidentified blip: not used") == rows.size
    # a magnitude limit brighter than most stars leaves them without a candidate
    assert main(base + ["--match-radius", "15", "--mag-limit", "3", "--out",
                        str(tmp_path / "m3"), "--json"]) == 0
    few = json.loads(capsys.readouterr().out)["identifications"]
    assert few["mag_limit"] == 3.0 and few["counts"].get("none", 0) > rows.size // 2
    assert "--match-radius must be >= 0 in the star list's units (px" in _err(
        capsys, base + ["--match-radius", "-2"])
    assert "--mag-limit applies only with --match-radius" in _err(capsys, base + [
        "--mag-limit", "5"])
    assert "--mag-limit is an option of --model focal-plane" in _err(
        capsys, ["calibrate", str(JUNOCAM), "--model", "junocam", "--mag-limit", "5"])


def test_unobservable_constraint_set_is_answered_in_flags(simulated, capsys, tmp_path):
    """``--constraints full`` leaves the rotation-distortion combinations free: the advice
    names the flags (``--constraints shuster-lopes``, ``--fix``), not the Python argument."""
    d, sl, att = simulated
    err = _err(capsys, ["calibrate", str(sl), "--model", "focal-plane", "--order", "2",
                        "--epoch", "2025-01-01", "--attitude-file", str(att), "--constraints",
                        "full", "--out", str(tmp_path / "o"), *PIX])
    assert "the data cannot determine 3 combination(s)" in err
    assert "(theta3 - a01 + b10)" in err
    assert "--constraints shuster-lopes, the default, instead of --constraints full" in err
    assert "--fix NAME=VALUE" in err
    assert "constraints='" not in err and "add priors" not in err


def test_sip_export_of_the_example_chooses_its_order_and_warns(simulated, capsys, tmp_path):
    """The example's 5.9 px of cubic distortion need A_ORDER 5 for 0.01 px: that is the
    default; the distortion's own order 3 is refused with a warning, not silently."""
    import re

    from astropy.io import fits
    from astropy.wcs import WCS

    d, sl, att = simulated
    base = ["calibrate", str(sl), "--model", "focal-plane", "--order", "3", "--epoch",
            "2025-01-01", "--attitude-file", str(att), "--export", "sip", "--detector-size",
            "2048,2048", *PIX]

    def fit_max(out):
        found = re.findall(r"^fit_max_px: (\S+)$", (out / "sip.txt").read_text(), flags=re.M)
        assert len(found) == 1
        return float(found[0])

    out = tmp_path / "auto"
    assert main(base + ["--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: --export sip" not in err
    head = fits.Header.fromstring((out / "sip.hdr").read_text(), sep="\n")
    assert head["A_ORDER"] == 5 and (head["NAXIS1"], head["NAXIS2"]) == (2048, 2048)
    assert WCS(head).calc_footprint() is not None
    assert fit_max(out) <= 0.01
    assert "orders: A_ORDER = B_ORDER = 5, the lowest order from 3" in (out / "sip.txt"
                                                                          ).read_text()
    out3 = tmp_path / "order3"
    assert main(base + ["--out", str(out3), "--sip-order", "3"]) == 0
    err = capsys.readouterr().err
    assert "alignest: warning: --export sip (sip.hdr): the SIP header's pixel -> world (A/B) " \
           "error reaches" in err and "raise the order (--sip-order, at most 9)" in err
    assert fit_max(out3) > 0.01
    assert "warning: the SIP header's pixel -> world" in (out3 / "sip.txt").read_text()
