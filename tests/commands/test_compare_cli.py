"""'alignest compare CALIBRATION.json TRUTH.json [--json]', and the compare command that
'simulate-starlist' and 'simulate-swath' print."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from alignest.cli import main

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scenarios" / "star_tracker" / "example.toml"


def _hint(text: str) -> list[list[str]]:
    """The commands of the 'calibrate it and compare with the truth: ...' line."""
    m = re.search(r"^calibrate it and compare with the truth: (.*)$", text, flags=re.M)
    assert m, text
    return [shlex.split(part)[1:] for part in m.group(1).split("&&")]


@pytest.mark.slow  # a simulation and a calibration
def test_simulate_starlist_prints_a_compare_command_that_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    small = tmp_path / "small.toml"
    small.write_text(EXAMPLE.read_text().replace("count = 30", "count = 8"))
    assert main(["simulate-starlist", str(small), "--out", "st.csv",
                 "--attitude-out", "att.csv"]) == 0
    calibrate, compare = _hint(capsys.readouterr().out)
    assert calibrate[:4] == ["calibrate", "st.csv", "--model", "focal-plane"]
    assert "--attitude-file" in calibrate and "--focal-px" in calibrate
    assert compare == ["compare", "runs/st/calibration.json", "st.truth.json"]
    assert main(calibrate) == 0
    capsys.readouterr()
    assert main(compare) == 0
    text = capsys.readouterr().out
    assert text.startswith("focal-plane calibration runs/st/calibration.json against the truth "
                           "st.truth.json")
    assert re.search(r"^theta1 .* rad$", text, flags=re.M)
    assert "frame attitudes (8 frames)" in text
    assert "the calibration is consistent with the truth within its sigmas" in text
    assert main(compare + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"parameters", "chi2", "dof", "p_value"} <= set(out)
    for entry in out["parameters"].values():
        assert {"value", "truth", "difference", "sigma", "z"} <= set(entry)
    free = [e for e in out["parameters"].values() if e["status"] == "free"]
    assert out["dof"] == len(free) > 10
    assert max(abs(e["z"]) for e in free) < 5.0  # the fit is unbiased within its sigmas
    assert out["p_value"] > 0.001


def test_a_brown_conrady_simulation_prints_its_own_calibrate_flags(tmp_path, monkeypatch,
                                                                    capsys):
    # was "--order None" for the Brown-Conrady camera (its terms are fixed)
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "scenarios" / "star_tracker" / "brown_conrady.toml").read_text()
    small = tmp_path / "bc.toml"
    small.write_text(text.replace("count = 30", "count = 2"))
    assert main(["simulate-starlist", str(small), "--out", "bc.csv"]) == 0
    calibrate, _ = _hint(capsys.readouterr().out)
    assert "--order" not in calibrate and "None" not in calibrate
    i = calibrate.index("--distortion")
    assert calibrate[i + 1] == "brown-conrady" and "--free" not in calibrate
    assert calibrate[calibrate.index("--detector-size") + 1] == "2048,2048"
    # a truth whose principal point is off --centre: the hint frees it
    small.write_text(text.replace("count = 30", "count = 2").replace(
        "dfocal = 1.0e-3", "dfocal = 1.0e-3\nppx = 0.0034"))
    assert main(["simulate-starlist", str(small), "--out", "bc2.csv"]) == 0
    calibrate, _ = _hint(capsys.readouterr().out)
    assert calibrate[calibrate.index("--free") + 1] == "ppx,ppy"


@pytest.mark.slow
def test_simulate_swath_prints_a_compare_command_that_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate-swath", str(ROOT / "scenarios/junocam/swaths/red.toml"),
                 "--out", "red.csv"]) == 0
    calibrate, compare = _hint(capsys.readouterr().out)
    assert calibrate == ["calibrate", "red.csv", "--model", "junocam"]
    assert main(calibrate) == 0
    capsys.readouterr()
    assert main(compare + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "junocam"
    p = out["parameters"]
    assert set(p) == {"p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2"}
    # the truth's p1-p3 are 0 on top of the true R0; on top of the calibration's B1 not
    assert max(abs(p[n]["truth"]) for n in ("p1", "p2", "p3")) > 1e-4
    assert all(abs(p[n]["z"]) < 5.0 for n in p if p[n]["z"] is not None)
    assert p["K2"]["status"] == "fixed" and p["K2"]["difference"] == 0.0
    assert out["consistent"] and out["dof"] == 8


def test_compare_errors_name_the_file(tmp_path, capsys):
    assert main(["compare", str(tmp_path / "none.json"), str(tmp_path / "t.json")]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"alignest: error: calibration file '{tmp_path / 'none.json'}' " \
                          "does not exist"
    cal = tmp_path / "c.json"
    cal.write_text('{"model": "focal-plane", "parameters": {"a10": {"value": 1, "sigma": 1}}}')
    bad = tmp_path / "t.json"
    bad.write_text('{"parameters": [1, 2]}')
    assert main(["compare", str(cal), str(bad)]) == 2
    assert "t.json: no 'parameters' object" in capsys.readouterr().err


@pytest.mark.slow  # two simulations and a calibration
def test_a_fit_with_another_focal_length_and_centre_is_consistent(tmp_path, monkeypatch,
                                                                  capsys):
    """A correct calibration run with --focal-px / --centre other than the simulation's
    compares like for like (it was 'DIFFERS', chi2 5e7); a truth of another simulation
    is warned about and differs, naming frames."""
    import hashlib

    monkeypatch.chdir(tmp_path)
    small = tmp_path / "small.toml"
    small.write_text(EXAMPLE.read_text().replace("count = 30", "count = 8"))
    assert main(["simulate-starlist", str(small), "--out", "st.csv",
                 "--attitude-out", "att.csv"]) == 0
    assert main(["simulate-starlist", str(small), "--out", "st_b.csv", "--seed", "7"]) == 0
    capsys.readouterr()
    assert main(["calibrate", "st.csv", "--model", "focal-plane", "--order", "3", "--epoch",
                 "2025-01-01", "--attitude-file", "att.csv", "--focal-px", "5790",
                 "--centre", "1030,1015", "--detector-size", "2048,2048", "--out", "fc"]) == 0
    cal = json.loads((tmp_path / "fc" / "calibration.json").read_text())
    digest = hashlib.sha256((tmp_path / "st.csv").read_bytes()).hexdigest()
    assert cal["starlist"] == {"path": "st.csv", "name": "st.csv", "sha256": digest,
                               "rows": cal["n_used"]}  # no row excluded here
    capsys.readouterr()
    assert main(["compare", "fc/calibration.json", "st.truth.json", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    free = [e for e in out["parameters"].values() if e["status"] == "free"]
    assert max(abs(e["z"]) for e in free) < 5.0 and out["consistent"], out
    assert out["camera"]["mapped"] and out["camera"]["mapping_residual_px"] < 0.01
    assert out["camera"]["max_px"] < 0.2 and out["warnings"] == []
    assert out["rotations"][0]["max_abs_z"] < 5.0
    # the truth of another simulation (same scenario, another seed)
    assert main(["compare", "fc/calibration.json", "st_b.truth.json"]) == 0
    captured = capsys.readouterr()
    assert ("alignest: warning: st_b.truth.json is the truth of st_b.csv, but only 0 % of "
            "the rows fc/calibration.json calibrated (st.csv) are rows of it") in captured.err
    assert "the calibration DIFFERS from the truth: 8 frame attitude(s) beyond 5 sigma" \
        in captured.out
