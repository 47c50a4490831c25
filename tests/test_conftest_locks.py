"""conftest.py's locks under ``pytest -n 2``: a ``pool(whole_test=False)`` test runs
beside the other worker's tests except inside ``exclusive_cores()`` (issue 13 review:
the help examples held the cores alone for all of their ~40 commands)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

POOL_TEST = '''
import json, os, time
import pytest

@pytest.mark.pool(whole_test=False)
def test_steps(exclusive_cores):
    log = os.environ["LOCK_LOG"]
    time.sleep(1.0)  # let the other worker start its test
    t0 = time.time(); time.sleep(1.5); t1 = time.time()
    with exclusive_cores():
        t2 = time.time(); time.sleep(1.5); t3 = time.time()
    with open(log, "a") as fh:
        fh.write(json.dumps({"serial": [t0, t1], "exclusive": [t2, t3]}) + "\\n")
'''

OTHER_TEST = '''
import json, os, time

def test_other():
    log = os.environ["LOCK_LOG"]
    for _ in range(12):
        t0 = time.time(); time.sleep(0.3); t1 = time.time()
        with open(log, "a") as fh:
            fh.write(json.dumps({"other": [t0, t1]}) + "\\n")
'''


@pytest.mark.slow  # a pytest -n 2 run (two interpreters)
def test_a_partial_pool_test_is_alone_only_inside_exclusive_cores(tmp_path):
    pytest.importorskip("xdist")
    shutil.copy(ROOT / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text("[pytest]\nmarkers =\n    pool: own workers\n"
                                         "    slow: slow\n")
    (tmp_path / "test_a.py").write_text(POOL_TEST)
    (tmp_path / "test_b.py").write_text(OTHER_TEST)
    log = tmp_path / "log.jsonl"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2", "-p", "xdist",
                           "test_a.py", "test_b.py"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300, env={**os.environ, "LOCK_LOG": str(log)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    records = [json.loads(ln) for ln in log.read_text().splitlines()]
    (pool,) = [r for r in records if "serial" in r]
    others = [r["other"] for r in records if "other" in r]

    def overlaps(a, b):
        return a[0] < b[1] and b[0] < a[1]

    assert any(overlaps(o, pool["serial"]) for o in others)  # ran beside the serial step
    assert not any(overlaps(o, pool["exclusive"]) for o in others)  # not beside this one
