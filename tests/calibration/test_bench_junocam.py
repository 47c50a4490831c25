"""benchmarks/bench_junocam.py runs and ends with its JSON line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_junocam.py"


def test_benchmark_json_line():
    out = subprocess.run([sys.executable, str(BENCH), "--quick", "--json"], capture_output=True,
                         text=True, check=True, timeout=600).stdout
    obj = json.loads(out.strip().splitlines()[-1])
    assert set(obj) == {"benchmark", "ours_s", "scipy_s", "ratio", "model_ratio", "model_s",
                        "chain_s", "mc_ratio", "mc_rate", "mc_baseline_rate"}
    assert obj["benchmark"] == "junocam"
    assert obj["ours_s"] > 0 and obj["scipy_s"] > 0
    assert abs(obj["ratio"] - obj["scipy_s"] / obj["ours_s"]) < 1e-12
    assert obj["model_s"] > 0 and obj["chain_s"] > 0
    assert abs(obj["model_ratio"] - obj["chain_s"] / obj["model_s"]) < 1e-12
    assert obj["mc_rate"] > 0 and obj["mc_baseline_rate"] > 0
    assert abs(obj["mc_ratio"] - obj["mc_rate"] / obj["mc_baseline_rate"]) < 1e-12
    assert "same minimum" in out and "estimates differ by at most" in out
