"""`alignest reproduce eichstaedt-2016`: Appendix A, paper beside replica and corrected."""

import json

from alignest.cli import main


def test_json_has_every_run_with_paper_replica_and_corrected(capsys):
    assert main(["reproduce", "eichstaedt-2016", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(out["runs"]) == ["A.1", "A.2", "A.3", "A.4"]
    for run in out["runs"].values():
        assert set(run) == {"paper", "replica", "corrected"}
        assert run["paper"]["n_used"] == 68 and run["paper"]["n_discarded"] == 10
        pred = run["replica"]["prediction_residual_px"]
        assert pred["median"] <= 0.01 and pred["max"] <= 0.05
        assert abs(run["replica"]["fit"]["rms_px"] - run["paper"]["rms_px"]) <= 0.002
        assert run["corrected"]["rms_px"] < run["paper"]["rms_px"]
        # the printed "Rotation of frame 0" and our R0 against it (keys added, none renamed)
        assert len(run["paper"]["R0"]) == 3 and all(len(r) == 3 for r in run["paper"]["R0"])
        assert run["replica"]["fit"]["R0_paper_max_abs_diff"] < 2e-5
        assert run["replica"]["fit"]["R0_angle_to_paper_arcsec"] < 5.0
        assert run["corrected"]["R0_angle_to_paper_arcsec"] > 60.0


def test_text_report_shows_the_printed_rotation_of_frame_0(capsys):
    assert main(["reproduce", "eichstaedt-2016"]) == 0
    out = capsys.readouterr().out
    # A.1's printed matrix, first row, as the paper prints it
    assert "[  0.2502945906  0.8307565696  0.4861408121]" in out
    assert out.count("paper: Rotation of frame 0") == 8  # 4 runs x (replica, corrected)
    assert "paper p1 .. p3 print '-'" in out


def test_unknown_target_is_named(capsys):
    assert main(["reproduce", "nobody-1999"]) == 2
    assert "unknown target 'nobody-1999'" in capsys.readouterr().err
