"""`alignest observability` command line."""

import json

import pytest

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
    assert "--fov-deg must be in (0, 180)" in capsys.readouterr().err
    assert main(["observability", "--order", "-1"]) == 2
    assert "--order must be >= 0, got -1" in capsys.readouterr().err
    assert main(["observability", "--noise-deg", "0"]) == 2
    assert "--noise-deg must be finite and > 0" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--fov-deg", "0"], "--fov-deg must be in (0, 180) degrees"),
    (["--fov-deg", "nan"], "--fov-deg must be in (0, 180) degrees"),
    (["--fov-deg", "inf"], "--fov-deg must be in (0, 180) degrees"),
    (["--noise-deg", "-1"], "--noise-deg must be finite and > 0 (degrees), got -1.0"),
    (["--noise-deg", "nan"], "--noise-deg must be finite and > 0 (degrees), got nan"),
    (["--noise-deg", "inf"], "--noise-deg must be finite and > 0 (degrees), got inf"),
    (["--order", "10"], "--order = 10 exceeds the maximum 9"),
    (["--stars", "0"], "--stars must be >= 1, got 0"),
])
def test_errors_name_the_flag_not_the_python_argument(capsys, argv, message):
    assert main(["observability", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alignest: error: ") and message in err, err
    assert "fov_deg" not in err and "noise_deg" not in err
    assert err.count("\n") == 1  # one line, no traceback


def test_the_library_function_names_its_python_argument():
    """Called from Python (not the CLI) the message names the keyword argument."""
    from alignest.errors import InputError
    from alignest.instruments.shuster_lopes import focal_plane_observability

    with pytest.raises(InputError, match=r"noise_deg must be finite and > 0, got nan"):
        focal_plane_observability(2, noise_deg=float("nan"))
