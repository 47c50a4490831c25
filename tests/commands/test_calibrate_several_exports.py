"""Exports are refused, by name, for a joint calibration of several star lists."""

from alignest.cli import main


def test_export_with_several_star_lists_is_refused(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for f in (a, b):
        f.write_text("star,x,y\nHR 4104,556.46,205.279\n")
    rc = main(["calibrate", str(a), str(b), "--model", "junocam", "--export", "spice"])
    assert rc == 2
    assert "--export is not available for a joint calibration" in capsys.readouterr().err
