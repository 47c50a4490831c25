"""`alignest observability` command line."""

import json

from alignest.cli import main


def test_json_output_for_the_paper_geometry(capsys):
    rc = main(["observability", "--order", "2", "--constraints", "full", "--fov-deg", "20",
               "--stars", "50", "--noise-deg", "1", "--seed", "0", "--json"])
    assert rc == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["rank"] == 12 and obj["n_parameters"] == 15
    pivots = [next(iter(c["combination"])) for c in obj["null_space"]]
    assert pivots == ["theta1", "theta2", "theta3"]


def test_text_output_lists_each_set(capsys):
    rc = main(["observability", "--constraints", "full,shuster-lopes,alternative"])
    out = capsys.readouterr().out
    assert rc == 0
    for name in ("'full'", "'shuster-lopes'", "'alternative'"):
        assert f"constraint set {name}" in out
    assert "theta3 - a01 + b10" in out
    assert "largest correlations" in out and "condition number" in out


def test_bad_arguments_give_one_clear_error(capsys):
    assert main(["observability", "--constraints", "bogus"]) == 2
    assert "unknown constraint set 'bogus'" in capsys.readouterr().err
    assert main(["observability", "--fov-deg", "180"]) == 2
    assert "fov_deg must be in (0, 180)" in capsys.readouterr().err
    assert main(["observability", "--order", "-1"]) == 2
    assert "order must be >= 0, got -1" in capsys.readouterr().err
    assert main(["observability", "--noise-deg", "0"]) == 2
    assert "noise_deg" in capsys.readouterr().err
