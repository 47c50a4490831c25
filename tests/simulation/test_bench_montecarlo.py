"""benchmarks/bench_montecarlo.py runs (``--quick``) and ends with its JSON line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.pool]

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_montecarlo.py"
KEYS = {"benchmark", "naive_exp_per_s", "vectorised_exp_per_s", "ratio", "workers2_exp_per_s",
        "peak_mib_100k", "naive_max_abs_diff", "load_average", "vectorised_exp_per_cpu_s",
        "estimates_only_exp_per_s", "ratio_estimates_only", "workers2_estimates_only_exp_per_s"}


def test_benchmark_json_line():
    out = subprocess.run([sys.executable, str(BENCH), "--quick", "--json"], capture_output=True,
                         text=True, check=True, timeout=300).stdout
    obj = json.loads(out.strip().splitlines()[-1])
    assert set(obj) == KEYS
    assert obj["benchmark"] == "montecarlo"
    for k in ("naive_exp_per_s", "vectorised_exp_per_s", "workers2_exp_per_s",
              "vectorised_exp_per_cpu_s", "estimates_only_exp_per_s",
              "workers2_estimates_only_exp_per_s"):
        assert obj[k] > 0, k
    assert abs(obj["ratio"] - obj["vectorised_exp_per_s"] / obj["naive_exp_per_s"]) \
        <= 1e-12 * obj["ratio"]
    assert abs(obj["ratio_estimates_only"]
               - obj["estimates_only_exp_per_s"] / obj["naive_exp_per_s"]) \
        <= 1e-12 * obj["ratio_estimates_only"]
    # --quick skips the 100,000-experiment memory run
    assert obj["peak_mib_100k"] is None
    # the naive scipy loop and the vectorised engine converge to the same estimates
    assert obj["naive_max_abs_diff"] < 1e-6
    assert "largest difference naive - vectorised estimate" in out
