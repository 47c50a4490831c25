"""Cold compile of alignest's numba kernel sets, against the first-run notice's estimate.

Each kernel set is compiled in a fresh interpreter whose numba cache
(``NUMBA_CACHE_DIR``) is an empty temporary folder, so nothing is loaded from disk:

* ``focal-plane``: ``alignest.simulation._fp_kernels.warm_up()`` (the focal-plane
  Monte Carlo engine's kernels);
* ``junocam-model``, ``junocam-fit``, ``junocam-monte-carlo``:
  ``alignest.instruments._junocam_kernels.warm_up(GROUP)`` (the compiled JunoCam
  model, its Levenberg-Marquardt fit, the JunoCam Monte Carlo update);
* ``psf``: ``alignest.images.psf.fit_gaussians`` on one stamp (star extraction).

For each set it prints the process CPU time of the compile (``time.process_time``
in the child, after numba itself is imported; this is what the set costs, whatever
else runs on the machine) and of each entry kernel in it (a compile started from
Python, with the kernels it calls: numba's ``numba:compile`` events), the wall
time, the 1-minute load average per core before the run, and the estimate
:func:`alignest.jit_cache.compile_seconds_estimate` gives for that set's kernels at
load 1 (``estimate_s``) with the ratio
``estimate / measured CPU`` (the baseline: the measurement of the same run). The
estimate's table (:data:`alignest.jit_cache.COMPILE_CPU_SECONDS`) was set from
this script's output (see docs/junocam_model.md, "First run").

Usage::

    python benchmarks/bench_compile.py [--sets junocam-fit psf ...] [--json]

``--json`` prints one JSON line: ``benchmark`` ("compile"), ``cpu_s`` (all sets) and
``sets``, each with ``set``, ``module``, ``cpu_s``, ``wall_s``, ``load_per_core``,
``kernels`` (compiled), ``entries`` (entry kernel -> CPU s), ``estimate_s`` and
``ratio``.

A run compiles every set from scratch: about a minute of CPU in all.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

SETS = {
    "focal-plane": ("alignest.simulation._fp_kernels",
                    "from alignest.simulation import _fp_kernels as k; k.warm_up()"),
    "junocam-model": ("alignest.instruments._junocam_kernels",
                      "from alignest.instruments import _junocam_kernels as k; "
                      "k.warm_up('model')"),
    "junocam-fit": ("alignest.instruments._junocam_kernels",
                    "from alignest.instruments import _junocam_kernels as k; k.warm_up('fit')"),
    "junocam-monte-carlo": ("alignest.instruments._junocam_kernels",
                            "from alignest.instruments import _junocam_kernels as k; "
                            "k.warm_up('monte-carlo')"),
    "psf": ("alignest.images._psf_kernels",
            "import numpy as np; from alignest.images.psf import fit_gaussians; "
            "fit_gaussians(np.ones((1, 5, 5)), np.ones((1, 5, 5)), "
            "np.array([[2.0, 2.0, 0.0, 0.0, 5.0, 1.0]]))"),
}

_CHILD = r"""
import json, os, sys, time
import numba  # noqa: F401 - numba's own import is not the kernels' compile
import numpy  # noqa: F401
from numba.core import event
load = os.getloadavg()[0] / (os.cpu_count() or 1)
entries, stack = {{}}, []

class Timer(event.Listener):
    def on_start(self, ev):
        fn = ev.data["dispatcher"].py_func
        stack.append((f"{{fn.__module__}}.{{fn.__name__}}", time.process_time()))

    def on_end(self, ev):
        name, t0 = stack.pop()
        if not stack:  # a compile called from Python: an entry, with its callees
            entries[name] = entries.get(name, 0.0) + time.process_time() - t0

event.register("numba:compile", Timer())
c0, w0 = time.process_time(), time.perf_counter()
{code}
c1, w1 = time.process_time(), time.perf_counter()
from alignest import jit_cache
names = [n for n, d in jit_cache._dispatchers() if n.startswith({module!r} + ".")
         and d.overloads and d.targetoptions.get("inline") != "always"]
print(json.dumps({{"cpu_s": c1 - c0, "wall_s": w1 - w0, "load_per_core": load,
                  "kernels": sorted(names), "entries": entries}}))
"""


def measure(name: str) -> dict:
    module, code = SETS[name]
    with tempfile.TemporaryDirectory(prefix="alignest-numba-cold-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", _CHILD.format(code=code, module=module)],
                             env=env, capture_output=True, text=True, check=True)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["set"] = name
    row["module"] = module
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", nargs="+", choices=list(SETS), default=list(SETS))
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    from alignest import jit_cache

    rows = []
    for name in args.sets:
        row = measure(name)
        row["estimate_s"] = jit_cache.compile_seconds_estimate(row["kernels"], load=1.0)
        row["ratio"] = row["estimate_s"] / row["cpu_s"]
        rows.append(row)
        if not args.json:
            print(f"{name:20s} {len(row['kernels']):2d} kernels  cpu {row['cpu_s']:6.1f} s  "
                  f"wall {row['wall_s']:6.1f} s  load/core {row['load_per_core']:4.2f}  "
                  f"estimate {row['estimate_s']:5.1f} s  estimate/cpu {row['ratio']:4.2f}",
                  flush=True)
            for entry, sec in sorted(row["entries"].items()):
                print(f"    {entry:55s} {sec:6.2f} s cpu", flush=True)
    total = sum(r["cpu_s"] for r in rows)
    if args.json:
        print(json.dumps({"benchmark": "compile", "sets": rows, "cpu_s": total}))
    else:
        print(f"{'all':20s} cpu {total:6.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
