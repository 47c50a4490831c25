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


def test_unknown_target_is_named(capsys):
    assert main(["reproduce", "nobody-1999"]) == 2
    assert "unknown target 'nobody-1999'" in capsys.readouterr().err
