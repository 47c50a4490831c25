"""Upper bounds on every size in JunoCam settings (issue 12 item 15): `subframes = 1e9`
is refused naming the file and key, never sized into a plot or an array."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from alignest.calibration.junocam_settings import load_settings
from alignest.cli import main
from alignest.errors import InputError

REPO = Path(__file__).resolve().parents[2]
STARLIST = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"
RED = REPO / "scenarios" / "junocam" / "swaths" / "red.toml"
KIND = REPO / "scenarios" / "junocam_single_vs_multi_swath.toml"


def _settings(tmp_path: Path, old: str, new: str) -> Path:
    text = STARLIST.with_suffix(".toml").read_text()
    assert old in text
    p = tmp_path / "s.toml"
    p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize("old,new,message", [
    ("subframes = 40 ", "subframes = 1000000000 ",
     "[camera] subframes must be <= 2000, got 1000000000"),
    ("subframes = 40 ", "subframes = 1e9 ",
     "[camera] subframes must be an integer, got 1000000000.0"),
    ("framelet_lines = 128 ", "framelet_lines = 100000 ",
     "[camera] framelet_lines must be <= 2048, got 100000"),
    ("tdi_steps = 80 ", "tdi_steps = 99999 ", "[camera] tdi_steps must be <= 2048, got 99999"),
    ("width_px = 1648", "width_px = 1000000", "[camera] width_px must be <= 8192, got 1000000"),
    ("readout_start_line = 306 ", "readout_start_line = 1e12 ",
     "[camera] readout_start_line must be within +- 100000, got 1000000000000.0"),
])
def test_settings_sizes_are_bounded(tmp_path, old, new, message):
    with pytest.raises(InputError) as info:
        load_settings(_settings(tmp_path, old, new))
    assert str(info.value) == f"{tmp_path / 's.toml'}: {message}"


def test_calibrate_with_a_billion_subframes_is_refused(tmp_path, capsys):
    """The issue's reproduction: it hung in the residual plot."""
    sl = tmp_path / "s.csv"
    shutil.copy(STARLIST, sl)
    _settings(tmp_path, "subframes = 40 ", "subframes = 1000000000 ")
    assert main(["calibrate", str(sl), "--model", "junocam", "--out",
                 str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"alignest: error: {tmp_path / 's.toml'}: [camera] subframes must be <= 2000, got "
        "1000000000")
    assert not (tmp_path / "out").exists()


def test_simulate_swath_configuration_sizes_are_bounded(tmp_path, capsys):
    text = RED.read_text()
    cfg = tmp_path / "c.toml"
    cfg.write_text(text.replace("[camera]", "[camera]\nsubframes = 1000000000", 1))
    assert main(["simulate-swath", str(cfg), "--out", str(tmp_path / "x.csv")]) == 2
    assert "[camera] subframes must be <= 2000, got 1000000000" in capsys.readouterr().err


def test_junocam_scenario_sizes_are_bounded(tmp_path, capsys):
    text = KIND.read_text().replace("subframes = 40", "subframes = 1000000000")
    p = tmp_path / "k.toml"
    p.write_text(text)
    assert main(["run", str(p), "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"alignest: error: {p}: [camera] subframes must be <= 2000, got 1000000000")
