"""Scenario names and TOML-key messages (issue 12 items 9 and 17): a name is a plain
file-name component; a misspelt required key is reported as missing and as unknown,
with a "did you mean"; a byte-order mark is accepted."""

from __future__ import annotations

from pathlib import Path

import pytest

from alignest.calibration.junocam_settings import load_settings
from alignest.cli import main
from alignest.errors import InputError
from alignest.simulation.scenario import is_plain_name, load_scenario, parse_scenario
from alignest.simulation.star_tracker import parse_starlist_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"
TRACKER = ROOT / "scenarios" / "star_tracker" / "example.toml"
SETTINGS = ROOT / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.toml"


def _paper(old: str, new: str) -> str:
    text = PAPER.read_text()
    assert old in text
    return text.replace(old, new, 1)


@pytest.mark.parametrize("name", ["..", ".", ".hidden", "a/b", "a" * 101, ""])
def test_scenario_name_must_be_a_plain_file_name(name):
    with pytest.raises(InputError, match=r"x\.toml: \[scenario\] name must be a plain file "
                                         r"name .*it names the output directory runs/NAME"):
        parse_scenario(_paper('name = "shuster-lopes-1994"', f"name = {name!r}"), "x.toml")


def test_dotdot_name_does_not_write_into_the_working_directory(tmp_path, monkeypatch, capsys):
    """The issue's reproduction: `name = ".."` made runs/.. the output directory."""
    p = tmp_path / "s.toml"
    p.write_text(_paper('name = "shuster-lopes-1994"', 'name = ".."'))
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(p), "--experiments", "2"]) == 2
    assert "[scenario] name must be a plain file name" in capsys.readouterr().err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["s.toml"]


def test_plain_names():
    assert all(is_plain_name(n) for n in ("shuster-lopes-1994", "a.b+c_d", "x", "-x"))
    assert not any(is_plain_name(n) for n in ("..", ".x", "a b", "a\\b", "é/x"))


def test_misspelt_required_key_is_missing_and_unknown_with_did_you_mean():
    """The issue's reproduction: `experimnts` was reported as the missing key only."""
    with pytest.raises(InputError) as info:
        parse_scenario(_paper("experiments = 2000", "experimnts = 2000"), "x.toml")
    assert str(info.value) == ("x.toml: [scenario] experiments is required; [scenario] has "
                               "an unknown key 'experimnts' (did you mean 'experiments'?)")


def test_misspelt_optional_key_is_unknown_with_did_you_mean():
    with pytest.raises(InputError) as info:
        parse_scenario(_paper('kind = "focal-plane"', 'kinds = "focal-plane"'), "x.toml")
    msg = str(info.value)
    assert msg.startswith("x.toml: [scenario] unknown key 'kinds' (did you mean 'kind'?); "
                          "known keys: ")
    assert "'description'" in msg and "'seed'" in msg  # optional keys are known too


def test_misspelt_table_is_named():
    with pytest.raises(InputError) as info:
        parse_scenario(_paper("[sensor]", "[sensr]"), "x.toml")
    assert str(info.value) == ("x.toml: [sensor] fov_deg is required; the file has no "
                               "[sensor] table but has [sensr] (did you mean [sensor]?)")


def test_misspelt_key_in_star_list_scenario():
    text = TRACKER.read_text().replace("noise_deg = ", "noise_dg = ")
    with pytest.raises(InputError, match=r"\[sensor\] noise_deg is required; \[sensor\] has "
                                         r"an unknown key 'noise_dg' \(did you mean "
                                         r"'noise_deg'\?\)"):
        parse_starlist_scenario(text, "st.toml")


def test_misspelt_key_in_junocam_settings(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SETTINGS.read_text().replace("tdi_steps = 80", "tdi_step = 80"))
    with pytest.raises(InputError, match=r"s\.toml: unknown key 'tdi_step' in \[camera\] "
                                         r"\(did you mean 'tdi_steps'\?\)"):
        load_settings(p)
    p.write_text(SETTINGS.read_text().replace("[assignment]", "[assignmnt]"))
    with pytest.raises(InputError, match=r"unknown section \[assignmnt\] \(did you mean "
                                         r"\[assignment\]\?\)"):
        load_settings(p)


def test_byte_order_mark_is_accepted_everywhere(tmp_path):
    scen = tmp_path / "bom.toml"
    scen.write_bytes(b"\xef\xbb\xbf" + PAPER.read_bytes())
    assert load_scenario(scen).name == "shuster-lopes-1994"
    assert parse_scenario("\ufeff" + PAPER.read_text(), "x.toml").experiments == 2000
    st = tmp_path / "s.toml"
    st.write_bytes(b"\xef\xbb\xbf" + SETTINGS.read_bytes())
    assert load_settings(st).config.subframes == 40
    tr = tmp_path / "t.toml"
    tr.write_bytes(b"\xef\xbb\xbf" + TRACKER.read_bytes())
    from alignest.simulation.star_tracker import load_starlist_scenario

    assert load_starlist_scenario(tr).name == "star-tracker-example"
