"""Shared Monte Carlo runs for the acceptance tests (computed once per session)."""

from pathlib import Path

import pytest

from alignest.simulation.montecarlo import run_scenario
from alignest.simulation.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"


def order3_text() -> str:
    """The paper's scenario at order 3, Methods 2 and 3 with 'orthogonal' and 'shuster-lopes'."""
    text = PAPER.read_text().replace("distortion_order = 2", "distortion_order = 3")
    text = text.replace('name = "shuster-lopes-1994"', 'name = "order3-orthogonal"')
    text = text[:text.index("# Method 1: ")]
    for est, label in (("alternating", "Method 2"), ("simultaneous", "Method 3")):
        for cons in ("orthogonal", "shuster-lopes"):
            text += (f'\n[[method]]\nname = "{label} {cons}"\nestimator = "{est}"\n'
                     f'constraints = "{cons}"\n')
    return text + '\n[output]\nquantities = ["theta3"]\n'


@pytest.fixture(scope="session")
def paper_2000(tmp_path_factory):
    """The paper scenario with 2000 experiments (two worker processes)."""
    sc = load_scenario(PAPER).with_overrides(experiments=2000)
    out = tmp_path_factory.mktemp("paper") / "run"
    return run_scenario(sc, out, workers=2, quiet=True)


@pytest.fixture(scope="session")
def paper_20000(tmp_path_factory):
    """The paper scenario with 20,000 experiments (two worker processes, about 12 s)."""
    sc = load_scenario(PAPER).with_overrides(experiments=20_000)
    out = tmp_path_factory.mktemp("paper20k") / "run"
    return run_scenario(sc, out, workers=2, quiet=True)


@pytest.fixture(scope="session")
def paper_2000_linearised(tmp_path_factory):
    """The paper scenario with the paper's linearised measurement model (eq 53)."""
    text = PAPER.read_text().replace("[frames]", '[solver]\nmodel = "linearised"\n\n[frames]')
    sc = parse_scenario(text, "linearised.toml").with_overrides(experiments=2000)
    out = tmp_path_factory.mktemp("paper_linearised") / "run"
    return run_scenario(sc, out, workers=2, quiet=True)


@pytest.fixture(scope="session")
def order3_2000(tmp_path_factory):
    sc = parse_scenario(order3_text(), "order3.toml").with_overrides(experiments=2000)
    out = tmp_path_factory.mktemp("order3") / "run"
    return run_scenario(sc, out, workers=2, quiet=True)
