"""`alignest calibrate`: bad input gives one clear error line (exit 2), before any fit."""

from pathlib import Path

import pytest

from alignest.cli import main

REPO = Path(__file__).resolve().parents[2]
STARLIST = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("alignest: error: ") and err.count("\n") == 1, err
    return err


def test_fix_and_free_errors(capsys, tmp_path):
    base = ["calibrate", str(STARLIST), "--model", "junocam", "--out", str(tmp_path)]
    assert "expected NAME=VALUE" in _err(capsys, base + ["--fix", "p7"])
    assert "'abc' is not a number" in _err(capsys, base + ["--fix", "p7=abc"])
    assert "must be finite" in _err(capsys, base + ["--fix", "p7=nan"])
    assert "unknown parameter 'p9'" in _err(capsys, base + ["--fix", "p9=1"])
    assert "unknown parameter 'K3'" in _err(capsys, base + ["--free", "K3"])
    assert "both to --fix and --free" in _err(capsys, base + ["--fix", "K2=0", "--free", "K2"])
    assert "--fix p7 is given twice" in _err(capsys, base + ["--fix", "p7=1", "--fix", "p7=2"])
    assert "--reject-k must be a positive" in _err(capsys, base + ["--reject-k", "0"])


def test_file_errors(capsys, tmp_path):
    out = ["--out", str(tmp_path / "o")]
    assert "cannot read star list" in _err(
        capsys, ["calibrate", str(tmp_path / "none.csv"), "--model", "junocam"] + out)
    bad = tmp_path / "bad.csv"
    bad.write_text("star,x,y\nHR 4104,556.46\n")
    assert f"{bad}, line 2: expected 3 fields" in _err(
        capsys, ["calibrate", str(bad), "--model", "junocam"] + out)
    bad.write_text("star,x,y\nHR 4104,556.46,inf\n")
    assert f"{bad}, line 2 (star HR 4104): y must be finite" in _err(
        capsys, ["calibrate", str(bad), "--model", "junocam"] + out)
    assert "does not exist" in _err(capsys, ["calibrate", str(STARLIST), "--model", "junocam",
                                             "--config", str(tmp_path / "x.toml")] + out)


def test_unknown_identifier_names_file_line_and_star(capsys, tmp_path):
    sl = tmp_path / "s.csv"
    sl.write_text("star,x,y\nHR 4104,556.46,205.279\nHR 99999,600,300\n")
    err = _err(capsys, ["calibrate", str(sl), "--model", "junocam", "--epoch", "2014-02-07",
                        "--out", str(tmp_path / "o")])
    assert f"{sl}, line 2: unknown star identifier 'HR 4104'" in err
    assert "(1 more row(s) like it)" in err and "--catalog bsc5:PATH" in err


def test_missing_epoch_and_missing_replica_settings(capsys, tmp_path):
    sl = tmp_path / "s.csv"
    sl.write_text(STARLIST.read_text())
    out = ["--out", str(tmp_path / "o")]
    err = _err(capsys, ["calibrate", str(sl), "--model", "junocam"] + out)
    assert "no observation epoch: give --epoch DATE" in err
    assert f"{sl}: no settings file found (no s.toml beside it, no --config FILE.toml)" in err
    (tmp_path / "s.toml").write_text("[camera]\nreadout_start_line = 306\n")  # no epoch
    err = _err(capsys, ["calibrate", str(sl), "--model", "junocam"] + out)
    assert "no settings file" not in err and f"no observation epoch: give --epoch DATE or " \
        f"[observation] epoch in the settings ({tmp_path / 's.toml'})" in err
    (tmp_path / "s.toml").unlink()
    err = _err(capsys, ["calibrate", str(sl), "--model", "junocam", "--replica-paper"] + out)
    assert "--replica-paper needs a [replica] section" in err


def test_unknown_model_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(STARLIST), "--model", "nope"])
    assert exc.value.code == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err
