"""benchmarks/bench_star_tracker.py runs and ends with its JSON line."""

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_star_tracker.py"


def test_benchmark_smoke():
    out = subprocess.run([sys.executable, str(BENCH), "--frames", "20", "--repeat", "1",
                          "--json"], capture_output=True, text=True, check=True, timeout=120)
    obj = json.loads(out.stdout.strip().splitlines()[-1])
    assert obj["benchmark"] == "star_tracker" and obj["frames"] == [20]
    assert obj["rows"][0] > 100 and obj["known_s"][0] > 0 and obj["estimated_s"][0] > 0
    assert obj["jacobian_framed_s"] > 0
