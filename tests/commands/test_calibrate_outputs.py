"""`alignest calibrate` outputs (issue 12 item 7): another calibration's directory is
refused before the fit unless --force, outputs are all or nothing, no input is
replaced."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from alignest.calibration import junocam_cli
from alignest.cli import main
from alignest.files import MANIFEST_NAME

REPO = Path(__file__).resolve().parents[2]
STARLIST = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"


def _snapshot(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def _calibrate(out, *extra):
    return main(["calibrate", str(STARLIST), "--model", "junocam", "--out", str(out),
                 "--json", *extra])


@pytest.mark.slow
def test_second_calibration_is_refused_before_the_fit_then_forced(tmp_path, capsys,
                                                                    monkeypatch):
    out = tmp_path / "cal"
    assert _calibrate(out, "--export", "sip") == 0
    first = _snapshot(out)
    assert {"calibration.json", "report.txt", "sip.hdr", MANIFEST_NAME} <= set(first)
    capsys.readouterr()

    def no_fit(request):  # the refusal comes before any fitting
        raise AssertionError("the fit ran")

    monkeypatch.setattr(junocam_cli, "calibrate_request", no_fit)
    assert _calibrate(out, "--fix", "p7=600") == 2
    err = capsys.readouterr().err
    assert err.startswith(f"alignest: error: {out}: holds the outputs of another calibration "
                          "(")
    assert "use --force to replace them" in err and "Traceback" not in err
    assert _snapshot(out) == first
    monkeypatch.undo()

    (out / "my-notes.txt").write_text("the user's own file")
    assert _calibrate(out, "--fix", "p7=600", "--force") == 0
    after = _snapshot(out)
    assert after["calibration.json"] != first["calibration.json"]
    # the old calibration's SIP export is gone with it; the user's file stays
    assert "sip.hdr" not in after and "sip.txt" not in after
    assert after["my-notes.txt"] == b"the user's own file"
    assert not [n for n in after if ".tmp-" in n]


@pytest.mark.slow
def test_a_directory_with_other_files_needs_no_force(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    assert _calibrate(tmp_path) == 0
    assert (tmp_path / "calibration.json").exists() and (tmp_path / "notes.txt").exists()


def test_output_never_replaces_an_input_star_list(tmp_path, capsys):
    """A star list named like an output (residuals.csv) in the output directory."""
    sl = tmp_path / "residuals.csv"
    shutil.copy(STARLIST, sl)
    shutil.copy(STARLIST.with_suffix(".toml"), tmp_path / "residuals.toml")
    before = sl.read_bytes()
    rc = main(["calibrate", str(sl), "--model", "junocam", "--out", str(tmp_path), "--force"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.strip() == (f"alignest: error: {sl}: is the input star list {sl}; an output "
                           "never overwrites an input, choose another output directory")
    assert sl.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["residuals.csv", "residuals.toml"]


@pytest.mark.slow
def test_failed_write_leaves_the_old_calibration_whole(tmp_path):
    """`ulimit -f` (a real file-size limit in a child process) while a forced calibration
    writes: the old outputs stay as they were, no temporary is left, one error line."""
    pytest.importorskip("resource")
    out = tmp_path / "cal"
    assert subprocess.run([sys.executable, "-m", "alignest", "calibrate", str(STARLIST),
                           "--model", "junocam", "--out", str(out)], capture_output=True,
                          timeout=300).returncode == 0
    first = _snapshot(out)
    limit = max(len(first["calibration.json"]), len(first["report.txt"])) + 1024
    assert len(first["residuals.png"]) > limit  # the plot cannot be written
    code = textwrap.dedent(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, resource.getrlimit(
            resource.RLIMIT_FSIZE)[1]))
        from alignest.cli import main
        sys.exit(main(["calibrate", {str(STARLIST)!r}, "--model", "junocam", "--out",
                       {str(out)!r}, "--fix", "p7=600", "--force"]))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("alignest: error: ")
    assert "File too large (the file-size limit, see ulimit -f)" in lines[0]
    assert _snapshot(out) == first
