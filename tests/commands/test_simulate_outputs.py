"""simulate-swath / simulate-starlist outputs (issue 12 items 7, 8, 10): never an input,
never two outputs on one path, an existing file only with --force, write errors as one
line naming the path with no temporaries left."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from alignest.cli import main

REPO = Path(__file__).resolve().parents[2]
RED = REPO / "scenarios" / "junocam" / "swaths" / "red.toml"
TRACKER = REPO / "scenarios" / "star_tracker" / "example.toml"


def _names(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir())


def test_simulate_swath_never_writes_its_settings_over_its_configuration(tmp_path, capsys):
    """`simulate-swath red.toml --out red.csv` would write red.toml beside red.csv."""
    cfg = tmp_path / "red.toml"
    shutil.copy(RED, cfg)
    before = cfg.read_bytes()
    for extra in ([], ["--force"]):
        assert main(["simulate-swath", str(cfg), "--out", str(tmp_path / "red.csv"),
                     *extra]) == 2
        err = capsys.readouterr().err
        assert err.strip() == (f"alignest: error: settings file (beside --out) {cfg}: is the "
                               f"input configuration {cfg}; an output never overwrites an "
                               "input, choose another path")
    assert cfg.read_bytes() == before
    assert _names(tmp_path) == ["red.toml"]


def test_simulate_swath_existing_outputs_need_force(tmp_path, capsys):
    out = tmp_path / "sim" / "red.csv"  # the directory is created
    assert main(["simulate-swath", str(RED), "--out", str(out)]) == 0
    assert _names(out.parent) == ["red.csv", "red.toml", "red.truth.json"]
    first = out.read_bytes()
    capsys.readouterr()
    assert main(["simulate-swath", str(RED), "--out", str(out), "--seed", "7"]) == 2
    assert capsys.readouterr().err.strip() == (f"alignest: error: --out {out}: exists; use "
                                               "--force to overwrite it")
    assert out.read_bytes() == first
    assert main(["simulate-swath", str(RED), "--out", str(out), "--seed", "7",
                 "--force"]) == 0
    assert out.read_bytes() != first
    assert _names(out.parent) == ["red.csv", "red.toml", "red.truth.json"]


def test_simulate_starlist_two_outputs_on_one_path(tmp_path, capsys):
    a = tmp_path / "a.csv"
    assert main(["simulate-starlist", str(TRACKER), "--out", str(a), "--attitude-out",
                 str(a)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"alignest: error: --attitude-out {a}: same file as --out {a}; give each output its "
        "own path")
    assert _names(tmp_path) == []


def test_simulate_starlist_never_overwrites_its_scenario(tmp_path, capsys):
    scen = tmp_path / "st.toml"
    shutil.copy(TRACKER, scen)
    assert main(["simulate-starlist", str(scen), "--out", str(tmp_path / "st.csv"),
                 "--truth-out", str(scen), "--force"]) == 2
    assert "--truth-out" in capsys.readouterr().err
    assert scen.read_bytes() == TRACKER.read_bytes()


def test_simulate_starlist_never_overwrites_its_catalog(tmp_path, capsys):
    """The catalog of --catalog csv:PATH (spaces around the path too) is an input."""
    cat = tmp_path / "cat.csv"
    cat.write_text("id,ra,dec,mag\n")
    assert main(["simulate-starlist", str(TRACKER), "--catalog", f"csv: {cat} ", "--out",
                 str(cat), "--force"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"alignest: error: --out {cat}: is the input catalog {cat}; an output never "
        "overwrites an input, choose another path")
    assert cat.read_text() == "id,ra,dec,mag\n"


def test_simulate_starlist_disk_full_is_one_line_without_temporaries(tmp_path, capsys,
                                                                      monkeypatch):
    from alignest.stars import attitude_file

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(attitude_file, "write_attitude_file", full)
    out, att = tmp_path / "st.csv", tmp_path / "att.csv"
    out.write_text("old star list\n")
    assert main(["simulate-starlist", str(TRACKER), "--out", str(out), "--attitude-out",
                 str(att), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (f"alignest: error: cannot write {out}, {att}, "
                           f"{tmp_path / 'st.truth.json'}: No space left on device (the "
                           "disk is full)")
    assert out.read_text() == "old star list\n"
    assert _names(tmp_path) == ["st.csv"]  # no partial outputs, no temporaries


@pytest.mark.slow
def test_simulate_starlist_file_size_limit(tmp_path):
    """A real `ulimit -f` below the star list's size, in a child process."""
    pytest.importorskip("resource")
    out = tmp_path / "st.csv"
    code = textwrap.dedent(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, resource.getrlimit(
            resource.RLIMIT_FSIZE)[1]))
        from alignest.cli import main
        sys.exit(main(["simulate-starlist", {str(TRACKER)!r}, "--out", {str(out)!r}]))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"alignest: error: cannot write {out}, {tmp_path / 'st.truth.json'}: File too large "
        "(the file-size limit, see ulimit -f)"]
    assert _names(tmp_path) == []


def test_simulate_starlist_creates_the_missing_directories_of_its_outputs(tmp_path, capsys):
    """As ``calibrate --out`` (and ``simulate-swath --out``) do: the help's example writes
    ``runs/example/st.csv`` in a directory without ``runs/``."""
    small = tmp_path / "small.toml"
    small.write_text(TRACKER.read_text().replace("count = 30", "count = 2"))
    out, att = tmp_path / "runs" / "example" / "st.csv", tmp_path / "att" / "st_att.csv"
    assert main(["simulate-starlist", str(small), "--out", str(out), "--attitude-out",
                 str(att)]) == 0
    assert _names(out.parent) == ["st.csv", "st.truth.json"]
    assert _names(att.parent) == ["st_att.csv"]
    capsys.readouterr()
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["simulate-starlist", str(small), "--out", str(blocker / "st.csv")]) == 2
    assert capsys.readouterr().err.strip() == (
        f"alignest: error: --out {blocker / 'st.csv'}: {blocker} is not a directory")
