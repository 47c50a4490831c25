"""benchmarks/bench_compile.py compiles a kernel set cold and ends with its JSON line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_compile.py"


def test_benchmark_json_line():
    out = subprocess.run([sys.executable, str(BENCH), "--sets", "psf", "--json"],
                         capture_output=True, text=True, check=True, timeout=600).stdout
    obj = json.loads(out.strip().splitlines()[-1])
    assert obj["benchmark"] == "compile" and len(obj["sets"]) == 1
    row = obj["sets"][0]
    assert row["set"] == "psf" and row["module"] == "alignest.images._psf_kernels"
    # a cold cache: the entry kernel was compiled here, and took time to
    assert list(row["entries"]) == ["alignest.images._psf_kernels.fit_batch"]
    assert 0 < row["entries"]["alignest.images._psf_kernels.fit_batch"] <= row["cpu_s"]
    assert "alignest.images._psf_kernels.fit_batch" in row["kernels"]
    assert abs(row["ratio"] - row["estimate_s"] / row["cpu_s"]) < 1e-12
    assert obj["cpu_s"] == row["cpu_s"]
