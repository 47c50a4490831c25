"""`alignest randomwalk`: eqs 61-65 and the paper's five-year example."""

import json

import numpy as np
import pytest

from alignest.cli import main
from alignest.commands.randomwalk import compute


def test_monte_carlo_agrees_with_the_predicted_growth():
    out = compute(256, 5.0, trials=4000, seed=1)
    pr, mc = out["predicted"], out["monte_carlo"]
    # sampling error of a std over 4000 trials is ~1.1 %
    np.testing.assert_allclose(mc["std_arcsec"], pr["std_arcsec"], rtol=0.05)
    np.testing.assert_allclose(pr["covariance_over_R"], pr["n"])  # Cov = n R
    np.testing.assert_allclose(mc["sum_std_arcsec"], 5.0, rtol=0.05)  # Fig. 5: sum stays put


def test_paper_five_year_example(capsys):
    assert main(["randomwalk", "--json", "--trials", "200"]) == 0
    out = json.loads(capsys.readouterr().out)
    ex = out["paper_example"]
    assert ex["calibrations"] == 1825
    assert ex["ours"]["covariance_over_R"] == pytest.approx(1825)
    assert ex["ours"]["optimism_factor"] == pytest.approx(42.72, abs=0.01)
    assert ex["ours"]["final_std_arcmin"] == pytest.approx(3.56, abs=0.01)
    # the paper's orders of magnitude
    assert ex["ours"]["optimism_factor"] == pytest.approx(ex["paper"]["optimism_factor"], rel=0.1)
    assert ex["ours"]["final_std_arcmin"] == pytest.approx(ex["paper"]["final_std_arcmin"],
                                                           rel=0.05)


def test_text_output_and_errors(capsys):
    assert main(["randomwalk", "--calibrations", "16", "--sigma-arcsec", "2", "--trials", "50"]) \
        == 0
    text = capsys.readouterr().out
    assert "too optimistic" in text and "paper" in text
    assert main(["randomwalk", "--sigma-arcsec", "-1"]) == 2
    assert "--sigma-arcsec must be > 0" in capsys.readouterr().err
