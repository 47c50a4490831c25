"""`alignest calibrate ... --model junocam`: outputs."""

import json
from pathlib import Path

from alignest.cli import main

REPO = Path(__file__).resolve().parents[2]
STARLIST = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"
KEYS = {"parameters", "R0", "B1", "rms_px", "n_used", "n_discarded", "residuals",
        "correlation", "condition_number", "converged", "termination", "chi2", "dof",
        "reduced_chi2", "warnings", "chi2_band", "noise_checked", "sigma_scale", "held",
        "starlist"}


def test_writes_the_outputs_and_prints_json(capsys, tmp_path):
    out = tmp_path / "run"
    rc = main(["calibrate", str(STARLIST), "--model", "junocam", "--out", str(out), "--json"])
    assert rc == 0
    captured = capsys.readouterr()
    obj = json.loads(captured.out)
    assert set(obj) == KEYS and obj["n_used"] == 76
    assert obj["starlist"]["path"] == str(STARLIST) and obj["starlist"]["rows"] == 78
    assert json.loads((out / "calibration.json").read_text()) == obj
    lines = (out / "residuals.csv").read_text().splitlines()
    assert lines[0] == ("star,line,x,y,x_model,y_model,dx,dy,error_px,discarded,subframe,"
                        "reason")
    assert len(lines) == 79
    assert (out / "residuals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.txt").read_text()
    assert "Number of included samples: 76" in report and "spin axis" in report


def test_default_output_directory_and_text_report(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc = main(["calibrate", str(STARLIST), "--model", "junocam", "--fix", "p7=600",
               "--free", "K2"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "mode: corrected; catalog hipparcos" in text and "Samples:" in text
    obj = json.loads((tmp_path / "runs" / STARLIST.stem / "calibration.json").read_text())
    assert obj["parameters"]["p7"] == {"value": 600.0, "sigma": None, "fixed": True}
    assert obj["parameters"]["K2"]["fixed"] is False


def test_replica_paper_mode(capsys, tmp_path):
    rc = main(["calibrate", str(STARLIST), "--model", "junocam", "--replica-paper",
               "--fix", "p7=600", "--out", str(tmp_path), "--json"])
    assert rc == 0
    captured = capsys.readouterr()
    obj = json.loads(captured.out)
    assert (obj["n_used"], obj["n_discarded"]) == (68, 10)
    assert abs(obj["rms_px"] - 3.634230) < 0.002
    assert abs(obj["parameters"]["p4"]["value"] - (-0.077835572556)) < 1e-7
    report = (tmp_path / "report.txt").read_text()
    assert "REPLICA" in report and "PAPER DEFECT (a)" in report and "NOT orthonormal" in report
