"""``alignest calibrate``: warnings on stderr as ``alignest: warning: ...``, the report's
first lines say the same, exit 0, and ``--strict`` turns any warning into exit 3
(issue 12, "What to build")."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from alignest.cli import main
from alignest.commands.calibrate import STRICT_EXIT

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"

SCENARIO = """
[scenario]
name = "strict"
seed = 8
[sensor]
fov_deg = 20.0
mag_limit = 5.5
noise_deg = 0.001
distortion_order = 2
max_stars_per_frame = 25
min_stars_per_frame = 10
focal_px = 5807.6
centre_px = [1023.5, 1023.5]
detector_px = [2048, 2048]
[truth]
theta_deg = [0.03, -0.02, 0.06]
constraints = "shuster-lopes"
[truth.distortion]
a10 = 2.0e-4
b01 = 1.5e-4
[frames]
count = 8
[observation]
epoch = "2026-03-01"
"""


@pytest.fixture(scope="module")
def star_tracker(tmp_path_factory):
    d = tmp_path_factory.mktemp("strict")
    (d / "s.toml").write_text(SCENARIO, encoding="utf-8")
    assert main(["simulate-starlist", str(d / "s.toml"), "--out", str(d / "s.csv"),
                 "--attitude-out", str(d / "att.csv")]) == 0
    return d


def _fp_args(d: Path, out: str) -> list[str]:
    return ["calibrate", str(d / "s.csv"), "--model", "focal-plane", "--order", "2",
            "--epoch", "2026-03-01", "--attitude-file", str(d / "att.csv"), "--focal-px",
            "5807.6", "--centre", "1023.5,1023.5", "--out", str(d / out)]


def test_warnings_go_to_stderr_with_the_prefix_and_exit_0(capsys, tmp_path):
    out = tmp_path / "run"
    assert main(["calibrate", str(EXAMPLE), "--model", "junocam", "--out", str(out)]) == 0
    err = capsys.readouterr().err.splitlines()
    warnings = [e for e in err if e.startswith("alignest: warning: ")]
    notes = [e for e in err if e.startswith("alignest: note: ")]
    assert warnings and len(warnings) + len(notes) == len(err)
    assert any(w.startswith("alignest: warning: p7 (optical centre y)") and
               "not determined in practice" in w for w in warnings)
    assert "the noise was not checked" in notes[0]
    cal = json.loads((out / "calibration.json").read_text(encoding="utf-8"))
    assert [f"alignest: warning: {w}" for w in cal["warnings"]] == warnings
    # the report's first lines say the same
    report = (out / "report.txt").read_text(encoding="utf-8").splitlines()
    assert report[2].startswith("fit: converged; chi2 / dof = ")
    assert "noise not checked (weights from the scatter of the fit)" in report[2]
    head = report.index(f"WARNINGS ({len(warnings)}; alignest calibrate --strict exits with "
                        "status 3):")
    assert head <= 4
    assert [r[4:] for r in report[head + 1:head + 1 + len(warnings)]] == cal["warnings"]


def test_strict_exits_3_and_still_writes_the_outputs(capsys, tmp_path):
    out = tmp_path / "run"
    rc = main(["calibrate", str(EXAMPLE), "--model", "junocam", "--out", str(out), "--strict"])
    assert rc == STRICT_EXIT == 3
    err = capsys.readouterr().err
    n = err.count("alignest: warning: ")
    assert err.rstrip().endswith(f"alignest: {n} warning(s) and --strict: exit status 3")
    assert (out / "calibration.json").is_file() and (out / "report.txt").is_file()


def test_strict_without_warnings_exits_0(capsys, star_tracker):
    rc = main(_fp_args(star_tracker, "clean") + ["--strict"])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "alignest: warning:" not in err
    report = (star_tracker / "clean" / "report.txt").read_text(encoding="utf-8").splitlines()
    assert report[2].startswith("fit: converged; chi2 / dof = ")
    assert "inside the 99.9 % band" in report[2] and report[3] == "warnings: none"
    cal = json.loads((star_tracker / "clean" / "calibration.json").read_text(encoding="utf-8"))
    assert cal["warnings"] == [] and cal["converged"] is True


def test_strict_with_a_focal_plane_warning_exits_3(capsys, star_tracker):
    # an unidentified blip left out is a warning (an exclusion of today's code)
    lines = (star_tracker / "s.csv").read_text(encoding="utf-8").splitlines()
    head = next(i for i, t in enumerate(lines) if not t.startswith("#"))
    lines[head + 1] = "," + lines[head + 1].split(",", 1)[1]  # drop its identifier
    (star_tracker / "s2.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    args = _fp_args(star_tracker, "blip")
    args[1] = str(star_tracker / "s2.csv")
    assert main(args) == 0
    assert "alignest: warning: " in capsys.readouterr().err
    args[-1] = str(star_tracker / "blip2")
    assert main(args + ["--strict"]) == 3
    err = capsys.readouterr().err
    assert f"{star_tracker / 's2.csv'}, line {head + 2}" in err
    assert "1 unidentified blip(s) (empty star column) not used" in err


def test_calibration_option_applies_an_earlier_calibration(capsys, star_tracker):
    # issue 12, item 16: --calibration FILE.json holds every global parameter; --order,
    # --constraints, --focal-px and --centre default to the file's
    assert main(_fp_args(star_tracker, "first")) == 0
    first = json.loads((star_tracker / "first" / "calibration.json").read_text(
        encoding="utf-8"))
    rc = main(["calibrate", str(star_tracker / "s.csv"), "--model", "focal-plane", "--epoch",
               "2026-03-01", "--attitude", "estimated", "--calibration",
               str(star_tracker / "first" / "calibration.json"), "--out",
               str(star_tracker / "applied"), "--strict"])
    assert rc == 0, capsys.readouterr().err
    cal = json.loads((star_tracker / "applied" / "calibration.json").read_text(
        encoding="utf-8"))
    assert cal["order"] == 2 and cal["focal_px"] == 5807.6
    assert cal["constraints"]["name"] == first["constraints"]["name"]
    for name, p in cal["parameters"].items():
        assert p["fixed"] or p["tied"], name
        assert p["value"] == pytest.approx(first["parameters"][name]["value"], abs=1e-15)
    assert "theta1, theta2, theta3 not held" in cal["held"]
    report = (star_tracker / "applied" / "report.txt").read_text(encoding="utf-8")
    assert "No global parameter is free" in report
    # an input, never an output; a missing file is one line
    assert main(_fp_args(star_tracker, "x") + ["--calibration", str(star_tracker / "no.json")]) \
        == 2
    assert "no such file" in capsys.readouterr().err
    # another --focal-px than the file's: one line naming both, no output (was RMS 1.04 px
    # instead of 0.07, "warnings: none", exit 0)
    capsys.readouterr()
    args = _fp_args(star_tracker, "refocused")
    args[args.index("--focal-px") + 1] = "5800"
    assert main(args + ["--calibration", str(star_tracker / "first" / "calibration.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alignest: error: ") and err.count("\n") == 1
    assert "made with --focal-px 5807.6 --centre 1023.5,1023.5; given --focal-px 5800.0" in err
    assert not (star_tracker / "refocused").exists()
