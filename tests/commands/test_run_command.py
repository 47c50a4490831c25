"""'alignest run' and 'alignest reproduce' on the command line."""

import io
import json
import sys
from pathlib import Path

import pytest

from alignest.cli import main

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"

TINY = """
[scenario]
name = "tiny"
experiments = 12
seed = 2

[sensor]
fov_deg = 16.0
stars_per_frame = 15
noise_deg = 0.5
distortion_order = 1

[frames]
count = 4

[[method]]
name = "A"
estimator = "alternating"
constraints = "shuster-lopes"
schedule = [["theta"], ["distortion"]]

[[method]]
name = "K"
estimator = "kalman"
constraints = "orthogonal"

[output]
quantities = ["theta3", "a01-b10"]
"""


@pytest.fixture
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


@pytest.mark.slow
def test_run_writes_outputs_and_prints_a_summary(tiny, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(tiny), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "tiny: 12 experiments x 4 frames, 2 methods, seed 2 (serial" in text
    assert "A: theta3" in text and "K: theta3" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["experiments"] == 12 and list(summary["methods"]) == ["A", "K"]
    assert (out / "figure1_theta3.png").exists() and (out / "figure2_a01_b10.pdf").exists()


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal (tqdm writes to it like to one)."""

    def isatty(self):
        return True


def _has_bar(err: str) -> bool:
    return "exp/s" in err or "12/12" in err or "\r" in err


@pytest.mark.slow
@pytest.mark.parametrize("quiet", [False, True])
def test_no_progress_bar_when_stderr_is_not_a_terminal(tiny, tmp_path, capsys, quiet):
    """capsys' stderr is not a tty: no bar, with or without --quiet."""
    assert main(["run", str(tiny), "--out", str(tmp_path / "out")]
                + (["--quiet"] if quiet else [])) == 0
    captured = capsys.readouterr()
    assert not _has_bar(captured.err), captured.err
    assert "tiny: 12 experiments" in captured.out


@pytest.mark.slow
def test_progress_bar_on_a_terminal_unless_quiet(tiny, tmp_path, capsys, monkeypatch):
    tty = _Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["run", str(tiny), "--out", str(tmp_path / "a")]) == 0
    assert _has_bar(tty.getvalue()) and "12/12" in tty.getvalue()
    quiet = _Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    assert main(["run", str(tiny), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert not _has_bar(quiet.getvalue()), quiet.getvalue()


@pytest.mark.slow
def test_run_overrides_and_json(tiny, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(tiny), "--out", str(out), "--experiments", "6", "--seed", "4",
                 "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["experiments"], summary["seed"]) == (6, 4)
    # the directory is now taken
    assert main(["run", str(tiny), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alignest: error: ") and "--resume" in err and "--force" in err
    assert main(["run", str(tiny), "--out", str(out), "--experiments", "6", "--seed", "4",
                 "--quiet", "--resume"]) == 0
    assert "already complete" in capsys.readouterr().out


def test_run_reports_scenario_errors_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("fov_deg = 16.0", "fov_deg = 'abc'"))
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"alignest: error: {bad}: [sensor] fov_deg must be a number, got 'abc'"
    red = tmp_path / "red.toml"
    red.write_text(TINY.replace('estimator = "kalman"\nconstraints = "orthogonal"',
                                'estimator = "simultaneous"\nconstraints = "full"'))
    assert main(["run", str(red), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "one frame cannot determine its parameters: (theta3 - a01 + b10)" in err


def test_workers_and_scheduler_are_exclusive(tiny, capsys):
    with pytest.raises(SystemExit):
        main(["run", str(tiny), "--workers", "2", "--scheduler", "local"])


@pytest.mark.slow
def test_reproduce_prints_paper_beside_ours(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "shuster-lopes-1994", "--experiments", "40", "--out", str(out),
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["target"] == "shuster-lopes-1994" and rep["experiments"] == 40
    assert rep["total"] == len(rep["claims"]) == 8
    figs = {c["figure"] for c in rep["claims"]}
    assert figs == {"Figure 1", "Figure 2", "Figure 3", "Figure 4", "Figure 5"}
    for c in rep["claims"]:
        assert set(c) == {"figure", "paper", "quantity", "measured", "predicted", "agrees",
                          "test", "note", "explained"}
        assert c["predicted"] > 0
    fig4 = next(c for c in rep["claims"] if c["figure"] == "Figure 4")
    assert "sampling error about 15.8 % at 40 experiments" in fig4["note"]
    # a finished run is re-used, and the text form names the paper's statements
    assert main(["reproduce", "shuster-lopes-1994", "--experiments", "40", "--out", str(out)]) \
        == 0
    text = capsys.readouterr().out
    assert "paper: Methods 2 and 3 are barely distinguishable" in text
    assert "    note: the largest of 15 frames' ratios" in text
    assert "statements supported" in text
    assert "the exact model" in text
    assert "Monte Carlo std against the analytic prediction:" in text
    assert rep["model"] == "exact" and rep["prediction_check"]["comparisons"] > 600


@pytest.mark.slow
def test_reproduce_with_the_linearised_model(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "shuster-lopes-1994", "--experiments", "20", "--model",
                 "linearised", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["model"] == "linearised"
    assert rep["out"] == str(Path("runs") / "reproduce" / "shuster-lopes-1994-20-linearised")
    text = (tmp_path / rep["out"] / "scenario.toml").read_text()
    assert text.rstrip().endswith('[solver]\nmodel = "linearised"')


def test_with_model_replaces_an_existing_setting():
    from alignest.commands.reproduce import _with_model

    text = '[solver]\ntolerance = 1e-9\nmodel = "exact"\n\n[frames]\ncount = 2\n'
    assert _with_model(text, "linearised") == \
        '[solver]\nmodel = "linearised"\ntolerance = 1e-9\n\n[frames]\ncount = 2\n'


def test_reproduce_unknown_target(capsys):
    assert main(["reproduce", "nobody-2000"]) == 2
    assert "unknown target 'nobody-2000'" in capsys.readouterr().err
