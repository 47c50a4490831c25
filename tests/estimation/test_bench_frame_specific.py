"""benchmarks/bench_frame_specific.py runs (``--quick``) and ends with its JSON line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_frame_specific.py"
KEYS = {"benchmark", "K", "schur_s", "scipy_s", "dense_s", "ratio_scipy_over_schur_K1000",
        "ratio_scipy_over_schur_K4000", "scaling_4000_over_1000", "peak_mib_K4000"}


def test_benchmark_json_line():
    proc = subprocess.run([sys.executable, str(BENCH), "--quick", "--json", "--repeat", "1"],
                          capture_output=True, text=True, timeout=300)
    # exit status 1 means the three solvers did not reach the same chi-square
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    obj = json.loads(out.strip().splitlines()[-1])
    assert set(obj) == KEYS
    assert obj["benchmark"] == "frame_specific"
    assert obj["K"] == [250, 1000]  # --quick
    assert len(obj["schur_s"]) == len(obj["scipy_s"]) == len(obj["dense_s"]) == 2
    assert all(t > 0 for t in obj["schur_s"] + obj["scipy_s"])
    # the dense solver runs at K = 250 only with --quick
    assert obj["dense_s"][0] > 0 and obj["dense_s"][1] is None
    r = obj["ratio_scipy_over_schur_K1000"]
    assert abs(r - obj["scipy_s"][1] / obj["schur_s"][1]) <= 1e-12 * r
    # nothing at K = 4000 with --quick
    assert obj["ratio_scipy_over_schur_K4000"] is None
    assert obj["scaling_4000_over_1000"] is None and obj["peak_mib_K4000"] is None
    assert out.count("(ok)") == 2 and "MISMATCH" not in out
