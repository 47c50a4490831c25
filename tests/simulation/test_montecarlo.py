"""The harness: bit-identical results however executed, checkpoints, --resume, outputs."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.simulation.montecarlo import (
    CHUNK_SIZE,
    chunk_bounds,
    reported_quantities,
    run_scenario,
)
from alignest.simulation.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"

SMALL = """
[scenario]
name = "small"
experiments = 40
seed = 5

[sensor]
fov_deg = 20.0
stars_per_frame = 20
noise_deg = 1.0
distortion_order = 2

[frames]
count = 3

[[method]]
name = "alt full"
estimator = "alternating"
constraints = "full"

[[method]]
name = "sim"
estimator = "simultaneous"
constraints = "shuster-lopes"

[output]
quantities = ["b00+theta1", "a01-b10"]
"""


def small(experiments=40):
    return parse_scenario(SMALL, "small.toml").with_overrides(experiments=experiments)


def test_quantities_every_parameter_then_the_sums():
    q = reported_quantities(small())
    assert q.names[:3] == ("theta1", "theta2", "theta3")
    assert q.names[3:15] == ("a00", "a10", "a01", "a20", "a11", "a02",
                             "b00", "b10", "b01", "b20", "b11", "b02")
    assert q.names[15:] == ("b00+theta1", "a01-b10")
    assert q.units["theta1"] == "rad" and q.units["a10"] == "focal-plane units"
    assert q.units["b00+theta1"] == "focal-plane units = rad"
    row = q.matrix[q.names.index("a01-b10")]
    assert row[q.names.index("a01")] == 1.0 and row[q.names.index("b10")] == -1.0


def test_chunk_bounds_are_canonical():
    assert chunk_bounds(1200) == [(0, CHUNK_SIZE), (CHUNK_SIZE, 2 * CHUNK_SIZE), (1000, 1200)]
    assert CHUNK_SIZE == 500
    assert chunk_bounds(10, 4) == [(0, 4), (4, 8), (8, 10)]


@pytest.mark.slow
def test_outputs(tmp_path):
    res = run_scenario(small(), tmp_path / "r", quiet=True, chunk_size=16)
    out = res.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary == res.summary
    assert set(summary) == {"scenario", "experiments", "seed", "frames", "methods", "units"}
    assert (summary["scenario"], summary["experiments"], summary["seed"], summary["frames"]) \
        == ("small", 40, 5, 3)
    assert list(summary["methods"]) == ["alt full", "sim"]
    for res_m in summary["methods"].values():
        assert set(res_m) == {"std", "mean", "predicted_std", "predicted_std_at_truth",
                              "predicted_std_at_estimates", "not_converged"}
        for q, p in res_m["predicted_std"].items():  # the mean of the two linearisations
            t = np.asarray(res_m["predicted_std_at_truth"][q])
            e = np.asarray(res_m["predicted_std_at_estimates"][q])
            assert np.allclose(p, np.sqrt((t**2 + e**2) / 2), rtol=1e-12, atol=0)
        assert all(len(v) == 3 for v in res_m["std"].values())
    sim = summary["methods"]["sim"]
    assert sim["std"]["a00"] == [0.0] * 3 and sim["predicted_std"]["b00"] == [0.0] * 3
    assert sim["std"]["b10"] == sim["std"]["a01"]  # tied: b10 = a01
    with np.load(out / "estimates.npz") as est:
        assert "sim:b00+theta1" in est.files and "alt full:theta1" in est.files
        x = est["alt full:b00+theta1"]
        assert x.shape == (40, 3)
        assert np.allclose(x.std(axis=0, ddof=1),
                           summary["methods"]["alt full"]["std"]["b00+theta1"], rtol=1e-12)
        assert np.allclose(x.mean(axis=0),
                           summary["methods"]["alt full"]["mean"]["b00+theta1"], rtol=1e-10)
    for f in ("figure1_b00_theta1.png", "figure1_b00_theta1.pdf", "figure2_a01_b10.png",
              "run.json", "scenario.toml"):
        assert (out / f).exists(), f
    assert not (out / "chunks").exists()
    assert json.loads((out / "manifest.json").read_text())["complete"] is True


@pytest.mark.slow
def test_existing_directory_refused_unless_resume_or_force(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="exists and is not empty; use --resume"):
        run_scenario(small(), out, quiet=True)
    with pytest.raises(InputError, match="nothing to resume"):
        run_scenario(small(), out, quiet=True, resume=True)
    first = run_scenario(small(), out, quiet=True, force=True)
    assert (out / "notes.txt").read_text() == "mine"  # --force removes only our files
    again = run_scenario(small(), out, quiet=True, resume=True)  # complete: nothing to do
    assert again.computed_chunks == 0 and again.summary == first.summary
    with pytest.raises(InputError, match=r"cannot --resume: the run there differs in \['seed'\]"):
        run_scenario(small().with_overrides(seed=9), out, quiet=True, resume=True)


@pytest.mark.slow
def test_default_output_dir_is_runs_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = run_scenario(small(experiments=4), quiet=True)
    assert res.out == Path("runs") / "small" and (tmp_path / "runs/small/summary.json").exists()


@pytest.mark.slow
def test_statistics_do_not_depend_on_the_order_chunks_finish(tmp_path):
    """Chunks finishing out of order (as with workers) give the same bytes."""
    import alignest.simulation.montecarlo as mc

    ref = run_scenario(small(), tmp_path / "a", quiet=True, chunk_size=8)
    orig = mc._execute_serial

    def backwards(scenario, todo, bounds, on_done, *rest):
        orig(scenario, list(reversed(todo)), bounds, on_done, *rest)

    mc._execute_serial = backwards
    try:
        rev = run_scenario(small(), tmp_path / "b", quiet=True, chunk_size=8)
    finally:
        mc._execute_serial = orig
    assert (ref.out / "summary.json").read_bytes() == (rev.out / "summary.json").read_bytes()
    assert (ref.out / "estimates.npz").read_bytes() == (rev.out / "estimates.npz").read_bytes()


@pytest.mark.slow
def test_estimates_written_in_several_passes_are_the_same(tmp_path, monkeypatch):
    import alignest.simulation.montecarlo as mc

    ref = run_scenario(small(), tmp_path / "a", quiet=True, chunk_size=16)
    monkeypatch.setattr(mc, "_OPEN_FILES", 7)
    few = run_scenario(small(), tmp_path / "b", quiet=True, chunk_size=16)
    assert (ref.out / "estimates.npz").read_bytes() == (few.out / "estimates.npz").read_bytes()
    assert ref.summary == few.summary


@pytest.mark.slow
def test_resume_cleans_up_after_a_killed_finalisation(tmp_path):
    out = tmp_path / "r"
    ref = run_scenario(small(), tmp_path / "ref", quiet=True, chunk_size=16)
    import alignest.simulation.montecarlo as mc

    orig = mc._finalize

    def crash(*args, **kwargs):
        (out / "chunks" / "estimates.tmp").mkdir(exist_ok=True)
        (out / "chunks" / "chunk_000000.npz.tmp123").write_bytes(b"partial")
        raise KeyboardInterrupt

    mc._finalize = crash
    try:
        with pytest.raises(KeyboardInterrupt):
            run_scenario(small(), out, quiet=True, chunk_size=16)
    finally:
        mc._finalize = orig
    again = run_scenario(small(), out, quiet=True, chunk_size=16, resume=True)
    assert again.computed_chunks == 0
    assert (out / "summary.json").read_bytes() == (ref.out / "summary.json").read_bytes()


@pytest.mark.pool
@pytest.mark.slow
def test_identical_serial_workers_and_dask(tmp_path, paper_2000):
    """summary.json is bit-identical for serial, --workers 2 and --scheduler local."""
    pytest.importorskip("distributed")
    sc = load_scenario(PAPER).with_overrides(experiments=2000)
    serial = run_scenario(sc, tmp_path / "serial", quiet=True)
    dask = run_scenario(sc, tmp_path / "dask", scheduler="local", quiet=True)
    ref = (paper_2000.out / "summary.json").read_bytes()  # --workers 2
    assert (serial.out / "summary.json").read_bytes() == ref
    assert (dask.out / "summary.json").read_bytes() == ref
    assert paper_2000.info["executor"] == "processes x2"
    assert dask.info["executor"] == "dask local"


@pytest.mark.pool
@pytest.mark.slow
def test_scheduler_address_connects_to_an_existing_cluster(tmp_path):
    distributed = pytest.importorskip("distributed")
    ref = run_scenario(small(), tmp_path / "serial", quiet=True, chunk_size=16)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = run_scenario(small(), tmp_path / "addr", scheduler=cluster.scheduler_address,
                           quiet=True, chunk_size=16)
    assert (res.out / "summary.json").read_bytes() == (ref.out / "summary.json").read_bytes()
    assert res.info["executor"].startswith("dask tcp://")


@pytest.mark.slow
def test_scheduler_address_unreachable(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import alignest.simulation.montecarlo as mc

    monkeypatch.setattr(mc, "_CONNECT_TIMEOUT", 2)
    with pytest.raises(InputError, match="cannot connect to a dask scheduler"):
        run_scenario(small(), tmp_path / "x", scheduler="tcp://127.0.0.1:9", quiet=True)


@pytest.mark.pool
@pytest.mark.slow
def test_sigkill_then_resume_gives_the_same_summary(tmp_path, paper_2000):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "alignest", "run", str(PAPER), "--experiments", "2000",
         "--out", str(out), "--quiet"], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    chunks = out / "chunks"
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if chunks.is_dir() and len(list(chunks.glob("chunk_*.npz"))) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done_before = len(list(chunks.glob("chunk_*.npz")))
    assert 2 <= done_before < 2000 // CHUNK_SIZE
    assert not (out / "summary.json").exists()
    resumed = run_scenario(load_scenario(PAPER).with_overrides(experiments=2000), out,
                           quiet=True, resume=True, workers=2)
    assert resumed.computed_chunks == 2000 // CHUNK_SIZE - done_before
    assert (out / "summary.json").read_bytes() == (paper_2000.out / "summary.json").read_bytes()
