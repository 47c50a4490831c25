"""benchmarks/bench_star_tracker.py runs and ends with its JSON line; its figures of merit."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_star_tracker.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_star_tracker", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_benchmark_smoke():
    out = subprocess.run([sys.executable, str(BENCH), "--frames", "20", "--repeat", "1",
                          "--json"], capture_output=True, text=True, check=True, timeout=300)
    obj = json.loads(out.stdout.strip().splitlines()[-1])
    assert obj["benchmark"] == "star_tracker" and obj["frames"] == [20]
    assert obj["rows"][0] > 100 and obj["known_s"][0] > 0 and obj["estimated_s"][0] > 0
    assert obj["seconds"] == obj["estimated_s"] and obj["estimated_no_reject_s"][0] > 0
    assert obj["exponent"] is None and obj["rejection_ratio_1500"] is None
    assert obj["non_decreasing"] is True and obj["io_frames"] == 20
    assert obj["read_s"] > 0 and obj["write_s"] > 0 and obj["fit_s"] > 0
    assert obj["import_s"] > 0 and obj["load"] >= 0
    assert obj["jacobian_framed_s"] > 0


def test_exponent_and_monotonicity(bench):
    k = [10, 150, 500, 1500, 5000]
    lin = [9.0, 1.5, 5.0, 15.0, 50.0]  # linear from 150 on; 10 frames outside the range
    assert bench.exponent(k, lin) == pytest.approx(1.0, abs=1e-12)
    quad = [1.0] + [(x / 150.0) ** 2 for x in k[1:]]
    assert bench.exponent(k, quad) == pytest.approx(2.0, abs=1e-12)
    assert bench.exponent([10, 150], [1.0, 2.0]) is None
    assert bench.non_decreasing([1.0, 0.95, 2.0])  # within 10 %
    assert not bench.non_decreasing([0.75, 0.18, 0.24])  # the 90 -> 95 frame cliff
    assert np.isfinite(bench.import_seconds(1))
