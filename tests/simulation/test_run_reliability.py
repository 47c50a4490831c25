"""`alignest run` under faults (issue 12 items 10-14; issue 14 item 5): write errors,
corrupt checkpoints, two processes, sizes, killed and terminated main processes,
progress from within a chunk, the first-compile notice."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

import alignest.simulation.montecarlo as mc
from alignest.cli import main
from alignest.errors import InputError, OutputError
from alignest.files import DirectoryLock
from alignest.simulation.montecarlo import reported_quantities, run_scenario, size_estimate
from alignest.simulation.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))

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
name = "alt"
estimator = "alternating"
constraints = "shuster-lopes"

[[method]]
name = "sim"
estimator = "simultaneous"
constraints = "shuster-lopes"
"""


def small(experiments=40, text=SMALL):
    return parse_scenario(text, "small.toml").with_overrides(experiments=experiments)


def _temporaries(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if "tmp" in p.name)


def _interrupted_run(out: Path, chunks: int, chunk_size: int, monkeypatch) -> None:
    """A run stopped (Ctrl-C) after ``chunks`` chunks."""
    orig = mc._execute_serial

    def some(scenario, todo, bounds, on_done, progress):
        orig(scenario, todo[:chunks], bounds, on_done, progress)
        raise KeyboardInterrupt

    monkeypatch.setattr(mc, "_execute_serial", some)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(small(), out, quiet=True, chunk_size=chunk_size)
    monkeypatch.setattr(mc, "_execute_serial", orig)


# ------------------------------------------------------------------ item 11
def test_corrupt_and_truncated_checkpoints_are_recomputed_on_resume(tmp_path, capsys,
                                                                   monkeypatch):
    ref = run_scenario(small(), tmp_path / "ref", quiet=True, chunk_size=8)
    out = tmp_path / "r"
    _interrupted_run(out, 4, 8, monkeypatch)
    chunks = sorted((out / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 4
    data = chunks[1].read_bytes()
    chunks[1].write_bytes(data[: len(data) // 2])  # truncated
    data = bytearray(chunks[2].read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside an array: a CRC error
    chunks[2].write_bytes(bytes(data))
    capsys.readouterr()
    again = run_scenario(small(), out, quiet=True, chunk_size=8, resume=True)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2
    assert err[0].startswith(f"alignest: warning: {chunks[1]}: corrupt checkpoint (")
    assert err[0].endswith("recomputing experiments 8 .. 15")
    assert err[1].startswith(f"alignest: warning: {chunks[2]}: corrupt checkpoint (member ")
    assert "fails its CRC check" in err[1] and err[1].endswith("experiments 16 .. 23")
    assert again.computed_chunks == 5 - 4 + 2 and again.info["recomputed_checkpoints"] == 2
    assert (out / "summary.json").read_bytes() == (ref.out / "summary.json").read_bytes()
    assert (out / "estimates.npz").read_bytes() == (ref.out / "estimates.npz").read_bytes()


def test_checkpoint_of_another_range_is_recomputed(tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    _interrupted_run(out, 2, 8, monkeypatch)
    c = out / "chunks"
    (c / "chunk_000001.npz").write_bytes((c / "chunk_000000.npz").read_bytes())
    assert mc.chunk_problem(c / "chunk_000001.npz", (8, 16), (2, 3, 15)) == \
        "holds experiments 0 .. 7, expected 8 .. 15"
    run_scenario(small(), out, quiet=True, chunk_size=8, resume=True)
    assert "holds experiments 0 .. 7, expected 8 .. 15" in capsys.readouterr().err


# ------------------------------------------------------------------ item 12
def test_second_process_in_a_run_directory_is_refused_naming_the_pid(tmp_path, capsys):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "alignest", "run", str(PAPER), "--experiments", "20000",
         "--out", str(out), "--quiet"], env=ENV, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None and not (
                out / "manifest.json").exists():
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        for extra in (["--resume"], ["--force"]):
            assert main(["run", str(PAPER), "--experiments", "20000", "--out", str(out),
                         "--quiet", *extra]) == 2
            err = capsys.readouterr().err.strip()
            assert err == (f"alignest: error: {out}: in use by another alignest process (PID "
                           f"{proc.pid}, lock file {out / '.alignest.lock'}); wait for it to "
                           "finish or use another output directory")
        assert proc.poll() is None  # the first run was not disturbed
    finally:
        proc.kill()
        proc.wait()


def test_lock_is_released_after_a_run_and_ignored_as_content(tmp_path):
    out = tmp_path / "r"
    run_scenario(small(), out, quiet=True, chunk_size=16)
    assert not (out / ".alignest.lock").exists()
    with DirectoryLock(out):
        with pytest.raises(OutputError, match="in use by another alignest process"):
            run_scenario(small(), out, quiet=True, chunk_size=16, force=True)
    fresh = tmp_path / "fresh"
    (fresh).mkdir()
    (fresh / ".alignest.lock").write_text("12345\n")  # left by a killed process
    run_scenario(small(), fresh, quiet=True, chunk_size=16)  # not "not empty"


# ------------------------------------------------------------------ item 10
def test_disk_full_while_writing_a_checkpoint(tmp_path, capsys, monkeypatch):
    real = os.replace

    def full(src, dst):
        if "chunk_000001" in str(dst):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", full)
    out = tmp_path / "r"
    assert main(["run", str(_small_file(tmp_path, 1200)), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"alignest: error: {out / 'chunks' / 'chunk_000001.npz'}: cannot write: "
                   "No space left on device (the disk is full)")
    assert _temporaries(out) == []
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_000000.npz"]


def _small_file(tmp_path: Path, experiments: int = 40) -> Path:
    p = tmp_path / "small.toml"
    p.write_text(SMALL.replace("experiments = 40", f"experiments = {experiments}"))
    return p


@pytest.mark.slow
def test_file_size_limit_in_run_is_one_line_without_temporaries(tmp_path):
    """A real `ulimit -f` (in a child process) below the size of estimates.npz."""
    pytest.importorskip("resource")
    scen = _small_file(tmp_path, 600)
    out = tmp_path / "r"
    code = textwrap.dedent(f"""
        import resource, sys
        resource.setrlimit(resource.RLIMIT_FSIZE, (150000, resource.getrlimit(
            resource.RLIMIT_FSIZE)[1]))
        from alignest.cli import main
        sys.exit(main(["run", {str(scen)!r}, "--out", {str(out)!r}, "--quiet"]))
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=600, env=ENV)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("alignest: error: ")
    assert lines[0].endswith("cannot write: File too large (the file-size limit, see "
                             "ulimit -f)")
    assert str(out) in lines[0]
    assert _temporaries(out) == []


# ------------------------------------------------------------------ item 13
def test_huge_experiment_count_is_refused_before_allocating(tmp_path, capsys):
    t0 = time.perf_counter()
    assert main(["run", str(PAPER), "--experiments", "100000000000", "--out",
                 str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"alignest: error: {PAPER}: 100000000000 experiments (estimates.npz "
                          "alone ")
    assert " of disk in " in err and " are free there: use fewer --experiments" in err
    assert time.perf_counter() - t0 < 60  # refused, not computed
    assert not (tmp_path / "x").exists()


def test_huge_star_count_is_refused_by_its_memory_estimate(tmp_path, capsys):
    text = PAPER.read_text().replace("stars_per_frame = 50", "stars_per_frame = 900000")
    path = tmp_path / "big.toml"
    path.write_text(text)
    assert main(["run", str(path), "--experiments", "500", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"alignest: error: {path}: 500 experiments needs about ")
    assert " GB of memory; this machine has " in err and " available: " in err
    assert not (tmp_path / "x").exists()


def test_a_million_experiments_are_not_refused_and_say_how_long(tmp_path, capsys,
                                                                 monkeypatch):
    sc = load_scenario(PAPER).with_overrides(experiments=1_000_000)
    q = reported_quantities(sc)
    size = size_estimate(sc, q, concurrency=2, per_experiment=mc.get_kind(
        sc.kind).memory_per_experiment(sc))
    assert size["estimates"] == 8 * 3 * 16 * len(q.names) * 1_000_000
    assert size["memory"] < 4e9  # a few chunks' worth, whatever the experiments
    orig = mc._execute_serial

    def first_chunk(scenario, todo, bounds, on_done, progress):
        orig(scenario, todo[:1], bounds, on_done, progress)
        raise KeyboardInterrupt

    monkeypatch.setattr(mc, "_execute_serial", first_chunk)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(sc, tmp_path / "m")  # checks passed, the run started
    err = capsys.readouterr().err
    assert "alignest: 1000000 experiments to run: about " in err and " more at the rate" in err


def test_randomwalk_calibrations_refused_by_memory(capsys):
    assert main(["randomwalk", "--calibrations", "1000000000000"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("alignest: error: --calibrations 1000000000000 with --trials 2000 "
                          "needs about ")
    assert " of memory; this machine has " in err


def test_bad_sizes_in_scenarios_have_bounds():
    with pytest.raises(InputError, match=r"\[sensor\] stars_per_frame must be <= 1000000"):
        small(text=SMALL.replace("stars_per_frame = 20", "stars_per_frame = 1000000000"))
    with pytest.raises(InputError, match=r"\[frames\] count must be <= 100000"):
        small(text=SMALL.replace("count = 3", "count = 1000000000"))
    with pytest.raises(InputError, match=r"\[solver\] max_iterations must be <= 1000"):
        small(text=SMALL + "\n[solver]\nmax_iterations = 1000000000\n")


# ------------------------------------------------------------------ item 14
def _children(pid: int) -> set[int]:
    out = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _start_two_worker_run(out: Path) -> tuple[subprocess.Popen, set[int]]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "alignest", "run", str(PAPER), "--experiments", "40000",
         "--workers", "2", "--out", str(out), "--quiet"], env=ENV,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 300
    workers: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None:
        workers = _children(proc.pid)
        if len(workers) >= 2 and (out / "manifest.json").exists():
            break
        time.sleep(0.1)
    assert proc.poll() is None and len(workers) >= 2, proc.stderr.read().decode()
    return proc, workers


@pytest.mark.slow
@pytest.mark.pool
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_no_worker_outlives_the_main_process_by_10_s(tmp_path, sig):
    out = tmp_path / "run"
    proc, workers = _start_two_worker_run(out)
    try:
        os.kill(proc.pid, sig)
        proc.wait(60)
        t_dead = time.monotonic()
        while time.monotonic() - t_dead < 10 and any(_alive(w) for w in workers):
            time.sleep(0.05)
        alive = [w for w in workers if _alive(w)]
        assert not alive, f"workers {alive} outlived the main process by 10 s"
    finally:
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
    if sig == signal.SIGTERM:  # like Ctrl-C: a clean stop, the finished chunks kept
        assert proc.returncode == 128 + signal.SIGTERM
        err = proc.stderr.read().decode().strip().splitlines()
        assert err[-1] == "alignest: terminated (SIGTERM)", err
        assert err[-2].startswith(f"alignest: the finished chunks are kept in {out}")
        assert _temporaries(out) == []
        assert not (out / ".alignest.lock").exists()
    else:
        assert proc.returncode == -signal.SIGKILL


# ------------------------------------------------------------------ issue 14 item 5
class _RecordingBar:
    def __init__(self):
        self.n, self.seen = 0, []

    def refresh(self):
        self.seen.append((time.monotonic(), self.n))

    def write(self, msg, file=None):
        pass

    def close(self):
        pass


@pytest.mark.slow
def test_progress_advances_within_a_chunk(tmp_path, monkeypatch):
    """One 500-experiment chunk: the bar moves by at most 2 % of the work between two
    updates, or within a second."""
    bar = _RecordingBar()
    monkeypatch.setattr(mc._Progress, "_make_bar", staticmethod(lambda *a: bar))
    sc = load_scenario(PAPER).with_overrides(experiments=500)
    t0 = time.monotonic()
    run_scenario(sc, tmp_path / "p")
    seen = [(t0, 0)] + bar.seen
    assert seen[-1][1] == 500
    inside = [n for _, n in seen if 0 < n < 500]
    assert len(inside) >= 20  # progress from within the chunk
    for (ta, na), (tb, nb) in zip(seen, seen[1:], strict=False):
        assert nb >= na
        assert nb - na <= 0.02 * 500 or tb - ta <= 1.0, (ta - t0, na, tb - t0, nb)


@pytest.mark.slow
@pytest.mark.pool
def test_progress_from_workers(tmp_path, monkeypatch):
    bar = _RecordingBar()
    monkeypatch.setattr(mc._Progress, "_make_bar", staticmethod(lambda *a: bar))
    sc = load_scenario(PAPER).with_overrides(experiments=1000)
    run_scenario(sc, tmp_path / "p", workers=2)
    values = [n for _, n in bar.seen]
    assert values[-1] == 1000 and values == sorted(values)
    assert any(0 < n < 500 for n in values)  # before any chunk finished


@pytest.mark.slow
def test_compile_notice_before_the_first_compile(tmp_path):
    """A fresh numba cache: the notice comes first; with the cache filled, none."""
    env = dict(ENV, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    scen = _small_file(tmp_path, 4)
    cmd = [sys.executable, "-m", "alignest", "run", str(scen), "--out"]
    first = subprocess.run(cmd + [str(tmp_path / "a")], env=env, capture_output=True,
                           text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    lines = first.stderr.splitlines()
    assert lines and lines[0].startswith("alignest: compiling kernels (first run on this "
                                         "machine, about ")
    assert lines[0].endswith(" s)")
    second = subprocess.run(cmd + [str(tmp_path / "b")], env=env, capture_output=True,
                            text=True, timeout=600)
    assert second.returncode == 0 and "compiling kernels" not in second.stderr


def test_summary_json_keys_unchanged(tmp_path):
    res = run_scenario(small(), tmp_path / "r", quiet=True)
    assert set(json.loads((tmp_path / "r" / "run.json").read_text())) >= {
        "executor", "chunks", "computed_chunks", "resumed", "recomputed_checkpoints"}
    assert res.summary["experiments"] == 40


@pytest.mark.slow
def test_compile_notice_from_the_listener_wherever_the_compile_happens(tmp_path):
    """Any first compile in a process (not only the run's warm-up) is announced, once."""
    env = dict(ENV, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    code = ("import numpy as np\n"
            "from alignest.simulation import _fp_kernels as k\n"
            "k.spd_inverse(np.eye(3)[None]); k.spd_solve(np.eye(3)[None], np.ones((1, 3, 1)))\n"
            "print('done')\n")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0 and res.stdout.strip() == "done", res.stderr
    notices = [ln for ln in res.stderr.splitlines() if "compiling kernels" in ln]
    assert len(notices) == 1
    assert notices[0].startswith("alignest: compiling kernels (first run on this machine, "
                                 "about ")


def test_memory_check_counts_no_more_workers_than_chunks(monkeypatch, tmp_path):
    """``--workers auto`` on a 64-core machine and a one-chunk run: one process runs it,
    so the memory check must not count 64 (it refused runs that fit)."""
    import alignest.resources as resources

    sc = load_scenario(PAPER).with_overrides(experiments=mc.CHUNK_SIZE)  # one chunk
    q = reported_quantities(sc)
    per = mc.get_kind(sc.kind).memory_per_experiment(sc)
    one = size_estimate(sc, q, mc.CHUNK_SIZE, 1, per)["memory"]
    assert size_estimate(sc, q, mc.CHUNK_SIZE, 64, per)["memory"] > 2 * one
    monkeypatch.setattr(resources, "available_memory", lambda: int(1.5 * one))
    mc.check_size(sc, q, tmp_path / "x", mc.CHUNK_SIZE, 64)  # fits: no error
    two = sc.with_overrides(experiments=2 * mc.CHUNK_SIZE)  # two chunks: two processes
    with pytest.raises(InputError, match="2 processes at once"):
        mc.check_size(two, q, tmp_path / "x", mc.CHUNK_SIZE, 64)
