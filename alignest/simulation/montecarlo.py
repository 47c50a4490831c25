"""The Monte Carlo harness: seeding, execution, checkpoints, streamed statistics and outputs.

Model-agnostic: a scenario's kind (:mod:`alignest.simulation.kinds`) supplies the
methods engine; everything here is shared.

Reproducibility
---------------
Experiment ``i`` draws its data from ``numpy.random.SeedSequence(seed).spawn(N)[i]``
(built directly as ``SeedSequence(seed, spawn_key=(i,))``, which is the same
stream), so an experiment's data do not depend on how the run is split. The
experiments are cut into fixed canonical chunks of :data:`CHUNK_SIZE`; each chunk
is one task, whatever executes it (this process, a multiprocessing pool, or
``dask.distributed``). The per-chunk statistics (count, mean and sum of squared
deviations of every method, quantity and frame, and the sum of the predicted
variances) are merged *in chunk order* (Chan et al.'s pairwise update), so the
results are bit-identical for serial, multi-process and distributed execution,
whatever the number of workers or the order in which chunks finish.

Checkpoints
-----------
Each finished chunk is written to ``DIR/chunks/chunk_NNNNNN.npz`` through a
temporary file and an atomic :func:`os.replace`, so a chunk file is either
complete or absent. ``DIR/manifest.json`` records what the run is (the scenario
text, experiments, seed, chunk size). ``--resume`` after a kill (even SIGKILL)
recomputes only the missing chunks and gives the same final results: no
experiment is lost or counted twice. Memory stays bounded: statistics are
streamed chunk by chunk and ``estimates.npz`` is written array by array from
per-array temporary files, never holding all experiments in memory.

Checks (docs/reliability.md, "Sizes and signals")
-------------------------------------------------
Before anything is allocated, the memory a chunk needs (the kind's estimate, or a
two-experiment probe measured with :mod:`tracemalloc`) times the processes that
run chunks at once, and the disk the outputs need at their peak (the chunks, the
per-array temporaries and ``estimates.npz``: about three times the estimates),
are compared with what the machine has; a run that cannot fit is refused with
both figures. Time is never a reason to refuse: a run longer than a minute says
how long it will take once its first chunk is done. ``DIR/.alignest.lock``
(:class:`alignest.files.DirectoryLock`) keeps a second process out of a run
directory. On ``--resume`` every checkpoint is checked (zip CRCs, keys, shapes,
experiment range) and a bad one is recomputed, with a warning. Pool workers die
with the main process (``PR_SET_PDEATHSIG`` on Linux, and a thread watching the
parent PID everywhere), ignore Ctrl-C (the main process stops them), and are
terminated when the run is interrupted.

Outputs in DIR
--------------
``summary.json`` (see :func:`run_scenario`), ``estimates.npz`` (one array per
method and quantity, key ``"METHOD_NAME:QUANTITY"``, shape (experiments,
frames)), the figures (PNG and PDF), ``scenario.toml`` (the scenario text) and
``run.json`` (execution details: executor, timing, iterations, convergence).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import sys
import threading
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import AlignestError, InputError, OutputError
from ..files import (
    LOCK_NAME,
    DirectoryLock,
    atomic_open,
    atomic_write_bytes,
    describe_os_error,
    remove_stale_temporaries,
)
from .kinds import get_kind
from .progress import reporting_to
from .scenario import Scenario, parse_quantity

__all__ = [
    "CHUNK_SIZE",
    "Quantities",
    "reported_quantities",
    "chunk_bounds",
    "run_chunk",
    "run_scenario",
    "RunOutcome",
    "size_estimate",
    "chunk_problem",
    "default_output_dir",
]

#: canonical number of experiments per chunk (fixed: the statistics' merge order)
CHUNK_SIZE = 500
MANIFEST = "manifest.json"
CHUNK_DIR = "chunks"
FORMAT_VERSION = 2
_OTHER = "var_sum_"  # chunk keys of a kind's further predictions (predicted_std_NAME)
_OPEN_FILES = 200  # estimates.npz arrays written per pass over the chunks
_CONNECT_TIMEOUT = 30  # seconds to reach a dask scheduler given by address


# --------------------------------------------------------------------------------------
# quantities
@dataclass(frozen=True)
class Quantities:
    """What is reported for every method.

    Attributes
    ----------
    names : tuple of str
        Every parameter of the kind's full vector, then the ``[output]`` (and
        figure) combinations that are not plain parameter names.
    matrix : ndarray, shape (n_quantities, n_full)
        Linear map from the full parameter vector to the quantities.
    units : dict of str to str
    """

    names: tuple[str, ...]
    matrix: np.ndarray
    units: dict


def reported_quantities(scenario: Scenario) -> Quantities:
    """The quantities of ``scenario`` (parameters by name, then its sums)."""
    kind = get_kind(scenario.kind)
    params = kind.parameter_names(scenario)
    punits = kind.parameter_units(scenario)
    names = list(params)
    extra = list(scenario.output.quantities) + [q for f in scenario.output.figures
                                                for q in f.quantities]
    for q in extra:
        if q not in names:
            names.append(q)
    mat = np.zeros((len(names), len(params)))
    units = {}
    for i, q in enumerate(names):
        terms = parse_quantity(q)
        for n, c in terms.items():
            if n not in params:
                raise InputError(f"{scenario.source}: [output] quantity {q!r}: unknown "
                                 f"parameter {n!r}")
            mat[i, params.index(n)] += c
        us = sorted({punits[n] for n in terms})
        units[q] = us[0] if len(us) == 1 else " = ".join(us)
    mat.setflags(write=False)
    return Quantities(tuple(names), mat, units)


# --------------------------------------------------------------------------------------
# chunks
def chunk_bounds(experiments: int, chunk_size: int = CHUNK_SIZE) -> list[tuple[int, int]]:
    """Canonical ``(start, stop)`` experiment ranges."""
    return [(a, min(a + chunk_size, experiments)) for a in range(0, experiments, chunk_size)]


_ENGINES: dict = {}
_BLAS: list | None = None


def _blas_controls() -> list:
    """(get, set) pairs of the OpenBLAS libraries loaded in this process (Linux), found
    by their exported ``*openblas_{get,set}_num_threads*`` symbols; empty elsewhere."""
    global _BLAS
    if _BLAS is not None:
        return _BLAS
    _BLAS = []
    try:
        import ctypes

        paths = set()
        with open("/proc/self/maps") as fh:
            for line in fh:
                part = line.split()
                if len(part) >= 6 and "openblas" in part[-1].lower() and ".so" in part[-1]:
                    paths.add(part[-1])
        for path in sorted(paths):
            lib = ctypes.CDLL(path)
            for suffix in ("64_", "_64_", "", "_"):
                for prefix in ("scipy_openblas", "openblas"):
                    get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                    set_ = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                    if get is not None and set_ is not None:
                        get.restype = ctypes.c_int
                        set_.argtypes = [ctypes.c_int]
                        _BLAS.append((get, set_))
                        break
                else:
                    continue
                break
    except OSError:
        pass
    return _BLAS


class _single_threaded_blas:
    """Run the vectorised engine with one BLAS thread, then restore the setting.

    Its matrices are small and many: extra BLAS threads only spin (doubling the
    CPU time measured on 2 cores) and oversubscribe the cores used by workers.
    """

    def __enter__(self):
        self.saved = [(get(), set_) for get, set_ in _blas_controls()]
        for _, set_ in self.saved:
            set_(1)
        return self

    def __exit__(self, *exc):
        for n, set_ in self.saved:
            set_(n)
        return False


def _engine(scenario: Scenario):
    key = hashlib.sha256((scenario.kind + "\0" + scenario.text).encode()).hexdigest() \
        if scenario.text else id(scenario)
    eng = _ENGINES.get(key)
    if eng is None:
        if len(_ENGINES) > 8:
            _ENGINES.clear()
        eng = _ENGINES[key] = get_kind(scenario.kind).engine(scenario)
    return eng


def run_chunk(scenario: Scenario, start: int, stop: int) -> dict:
    """Simulate and estimate experiments ``start .. stop - 1`` (one task).

    Returns
    -------
    dict of ndarray
        ``q`` (n_methods, n, n_frames, n_quantities): the quantities of every
        experiment; ``mean``, ``m2`` (n_methods, n_frames, n_quantities): their
        mean and sum of squared deviations over the chunk; ``var_sum``: the
        sum of the predicted variances; ``n``, ``iterations``, ``not_converged``.
    """
    eng = _engine(scenario)
    streams = [np.random.SeedSequence(scenario.seed, spawn_key=(i,))
               for i in range(start, stop)]
    with _single_threaded_blas():
        res = eng.run(streams)
    qm = reported_quantities(scenario).matrix
    q = res.estimates @ qm.T  # (n_m, n, K, nQ)
    mean = q.mean(axis=1)
    m2 = np.sum((q - mean[:, None]) ** 2, axis=1)
    var_sum = np.einsum("qi,mkij,qj->mkq", qm, res.covariance_sum, qm)
    out = {"start": np.int64(start), "stop": np.int64(stop), "n": np.int64(stop - start),
           "q": q, "mean": mean, "m2": m2, "var_sum": var_sum,
           "iterations": np.asarray(res.iterations, dtype=np.int64),
           "not_converged": np.asarray(res.not_converged, dtype=np.int64)}
    for name, cov in sorted(res.other_covariance_sums.items()):
        out[_OTHER + name] = np.einsum("qi,mkij,qj->mkq", qm, cov, qm)
    return out


def _chunk_path(out: Path, index: int) -> Path:
    return out / CHUNK_DIR / f"chunk_{index:06d}.npz"


def _write_json(path: Path, obj: dict) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def _write_chunk(out: Path, index: int, result: dict) -> None:
    with atomic_open(_chunk_path(out, index), "wb") as fh:
        np.savez(fh, **result)


def _read_chunk(out: Path, index: int) -> dict:
    path = _chunk_path(out, index)
    try:
        with np.load(path) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise AlignestError(f"{path}: unreadable checkpoint ({exc}); run again with --resume "
                            "to recompute it") from None


_CHUNK_KEYS = ("start", "stop", "n", "q", "mean", "m2", "var_sum", "iterations",
               "not_converged")


def _npy_shape(zf: zipfile.ZipFile, key: str) -> tuple:
    with zf.open(key + ".npy") as fh:
        version = np.lib.format.read_magic(fh)
        read = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                else np.lib.format.read_array_header_2_0)
        shape, _, _ = read(fh)
    return tuple(shape)


def chunk_problem(path: Path, bounds: tuple[int, int], shape: tuple[int, int, int]) -> str | None:
    """Why the checkpoint ``path`` of experiments ``bounds`` cannot be used, or None.

    Checked: the zip structure and every member's CRC, the keys, the experiment
    range, and the shapes for ``shape = (n_methods, n_frames, n_quantities)``.
    """
    n_m, n_k, n_q = shape
    a, b = bounds
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                return f"member {bad} fails its CRC check"
            keys = {n[:-4] for n in zf.namelist() if n.endswith(".npy")}
            missing = [k for k in _CHUNK_KEYS if k not in keys]
            if missing:
                return f"keys {missing} missing"
            want = {"q": (n_m, b - a, n_k, n_q), "mean": (n_m, n_k, n_q), "m2": (n_m, n_k, n_q),
                    "var_sum": (n_m, n_k, n_q), "iterations": (n_m,),
                    "not_converged": (n_m,)}
            for k in sorted(keys):
                if k.startswith(_OTHER):
                    want[k] = (n_m, n_k, n_q)
            for k, shp in want.items():
                got = _npy_shape(zf, k)
                if got != shp:
                    return f"{k} has shape {got}, expected {shp}"
        with np.load(path) as data:
            got = (int(data["start"]), int(data["stop"]), int(data["n"]))
        if got != (a, b, b - a):
            return f"holds experiments {got[0]} .. {got[1] - 1}, expected {a} .. {b - 1}"
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        return f"unreadable ({type(exc).__name__}: {exc})"
    return None


def _check_chunks(out: Path, bounds, shape, quiet: bool) -> list[int]:
    """Indices of the checkpoints in ``out`` that are bad: removed, with a warning each."""
    bad = []
    for i, bd in enumerate(bounds):
        path = _chunk_path(out, i)
        if not path.exists():
            continue
        why = chunk_problem(path, bd, shape)
        if why is not None:
            bad.append(i)
            path.unlink(missing_ok=True)
            print(f"alignest: warning: {path}: corrupt checkpoint ({why}); recomputing "
                  f"experiments {bd[0]} .. {bd[1] - 1}", file=sys.stderr)
    return bad


# --------------------------------------------------------------------------------------
# executors
class _Progress:
    """The progress bar (stderr, a terminal only): finished chunks plus the parts of
    running chunks their engines report (:mod:`.progress`), shown whenever they
    advance by 0.5 % of the run and at least once a second; and, once, the
    expected duration of a run longer than a minute."""

    STEP = 0.005  # of the run: redraw threshold
    REFRESH_S = 1.0

    def __init__(self, total: int, done: int, quiet: bool, desc: str):
        self.total, self.done, self.partial = total, done, 0.0
        self.start_done = done
        self.shown = float(done)
        self.quiet = quiet
        self.t0 = self.last = time.monotonic()
        self.estimate_said = False
        self.bar = self._make_bar(total, done, desc) if not quiet else None

    @staticmethod
    def _make_bar(total: int, done: int, desc: str):
        if not sys.stderr.isatty():
            return None
        from tqdm import tqdm

        tqdm.monitor_interval = 0  # no monitor thread (worker processes are forked)
        return tqdm(total=total, initial=done, unit="exp", desc=desc, file=sys.stderr,
                    dynamic_ncols=True, smoothing=0.1, mininterval=0.2)

    def _show(self, force: bool = False) -> None:
        value = min(float(self.total), max(self.shown, self.done + self.partial))
        now = time.monotonic()
        if value - self.shown >= self.STEP * self.total or now - self.last >= self.REFRESH_S \
                or (force and value > self.shown):
            if self.bar is not None:
                self.bar.n = int(value)
                self.bar.refresh()
            self.shown, self.last = value, now
            self._say_estimate(now)

    def _say_estimate(self, now: float) -> None:
        work = self.shown - self.start_done
        if self.estimate_said or self.quiet or work < min(self.total - self.start_done,
                                                          0.02 * self.total, 500):
            return
        remaining = (now - self.t0) / work * (self.total - self.shown)
        self.estimate_said = True
        if remaining > 60:
            from ..resources import format_seconds

            msg = (f"alignest: {self.total - self.start_done} experiments to run: about "
                   f"{format_seconds(remaining)} more at the rate so far")
            if self.bar is not None:
                self.bar.write(msg, file=sys.stderr)
            else:
                print(msg, file=sys.stderr)

    def chunk_done(self, n: int) -> None:
        self.done += n
        self._show(force=True)

    def running(self, experiments: float) -> None:
        """Experiments' worth of work done in the chunks now running."""
        self.partial = experiments
        self._show()

    def tick(self) -> None:
        self._show()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _execute_serial(scenario, todo, bounds, on_done, progress: _Progress):
    for i in todo:
        a, b = bounds[i]
        with reporting_to(lambda f, n=b - a: progress.running(f * n)):
            result = run_chunk(scenario, a, b)
        progress.running(0.0)
        on_done(i, result)


# -- pool workers: they die with the main process, ignore Ctrl-C, report progress
_WORKER_SLOTS = None  # shared array: experiments done in each worker's running chunk
_WORKER_INDEX = -1


def _die_with_parent(parent: int) -> None:
    """End this worker when process ``parent`` ends: the kernel's parent-death signal
    (Linux), and a thread that polls the parent PID (everywhere)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # died before the signal was armed
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="alignest-parent-watch", daemon=True).start()


def _worker_init(parent: int, slots, counter) -> None:
    global _WORKER_SLOTS, _WORKER_INDEX
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the main process stops the pool
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the main process's handler
    _die_with_parent(parent)
    with counter.get_lock():
        _WORKER_INDEX = counter.value % len(slots)
        counter.value += 1
    _WORKER_SLOTS = slots


def _worker_chunk(scenario, start: int, stop: int) -> dict:
    slots, k = _WORKER_SLOTS, _WORKER_INDEX

    def sink(fraction: float) -> None:
        slots[k] = fraction * (stop - start)

    try:
        with reporting_to(sink if slots is not None else None):
            return run_chunk(scenario, start, stop)
    finally:
        if slots is not None:
            slots[k] = 0.0


def _stop_pool(pool) -> None:
    """Cancel what has not started and end the workers now (an interruption)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + 5.0
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()


def _execute_processes(scenario, todo, bounds, on_done, workers: int, progress: _Progress):
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # fork where the platform has it: workers start fast and do not re-import the
    # caller's __main__ (a script without a main guard would fail under spawn)
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    slots = ctx.Array("d", workers, lock=False)
    counter = ctx.Value("i", 0)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(), slots, counter))
    queue = iter(todo)
    pending: dict = {}

    def fill() -> None:  # a bounded window of submitted chunks
        while len(pending) < 2 * workers:
            i = next(queue, None)
            if i is None:
                return
            pending[pool.submit(_worker_chunk, scenario, *bounds[i])] = i

    try:
        fill()
        while pending:
            done, _ = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                try:
                    result = fut.result()
                except BrokenProcessPool:
                    raise AlignestError(
                        f"a worker process ended abruptly (killed, or out of memory) while "
                        f"computing experiments {bounds[i][0]} .. {bounds[i][1] - 1}; the "
                        "finished chunks are kept: run again with --resume") from None
                on_done(i, result)
            fill()
            progress.running(float(sum(slots)))
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _execute_dask(scenario, todo, bounds, on_done, scheduler: str):
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install \"alignest[dask]\"") \
            from None
    cluster = None
    try:
        if scheduler == "local":
            cluster = LocalCluster(n_workers=min(os.cpu_count() or 1, 4), threads_per_worker=1,
                                   processes=True, dashboard_address=None)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=_CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--scheduler {scheduler}: cannot connect to a dask scheduler "
                                 f"there: {exc}") from None
        try:
            futs = [client.submit(run_chunk, scenario, *bounds[i], pure=False,
                                  key=f"alignest-chunk-{i}-{os.getpid()}-{time.time_ns()}")
                    for i in todo]
            index = {f.key: i for f, i in zip(futs, todo, strict=True)}
            for fut in as_completed(futs):
                on_done(index[fut.key], fut.result())
                fut.release()
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------------------
# sizes
#: other prediction arrays a chunk may hold (focal-plane: at_truth, at_estimates)
_OTHER_GUESS = 2
#: bytes of bookkeeping per chunk in the main process (bounds, lists, futures)
_PER_CHUNK_BOOKKEEPING = 400


def _probe_memory_per_experiment(scenario: Scenario) -> float:
    """Peak bytes per experiment of the engine on two experiments (tracemalloc),
    doubled for safety: for kinds without an estimate of their own."""
    import tracemalloc

    eng = _engine(scenario)
    streams = [np.random.SeedSequence(scenario.seed, spawn_key=(i,)) for i in range(2)]
    was = tracemalloc.is_tracing()
    if not was:
        tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        with _single_threaded_blas():
            eng.run(streams)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        if not was:
            tracemalloc.stop()
    return 2.0 * max(peak, 0) / len(streams)


def size_estimate(scenario: Scenario, quantities: Quantities, chunk_size: int = CHUNK_SIZE,
                  concurrency: int = 1, per_experiment: float | None = None) -> dict:
    """Memory and disk a run needs (bytes), before anything is allocated.

    Parameters
    ----------
    per_experiment : float, optional
        The engine's working memory per experiment of a chunk (the kind's
        ``memory_per_experiment``, or a probe); None: not counted.

    Returns
    -------
    dict
        ``memory`` (the processes running chunks at once, ``concurrency``, each with
        its chunk's working set and results, plus the main process's bookkeeping
        and the results in flight), ``disk`` (the peak while ``estimates.npz`` is
        written: the checkpoints, the per-array temporaries and the archive),
        ``estimates`` (the size of ``estimates.npz``).
    """
    n_exp = int(scenario.experiments)
    n_m, n_k, n_q = len(scenario.methods), int(scenario.frames), len(quantities.names)
    n_chunks = -(-n_exp // chunk_size)
    in_chunk = min(chunk_size, n_exp)
    q_bytes = 8.0 * n_m * n_k * n_q  # one experiment's estimates
    per_file = 8.0 * n_m * n_k * n_q * (3 + _OTHER_GUESS) + 4096.0
    memory = (concurrency * in_chunk * ((per_experiment or 0.0) + 2 * q_bytes)
              + 2 * concurrency * in_chunk * q_bytes + n_chunks * _PER_CHUNK_BOOKKEEPING)
    return {"memory": memory, "disk": 3 * q_bytes * n_exp + n_chunks * per_file,
            "estimates": q_bytes * n_exp}


def check_size(scenario: Scenario, quantities: Quantities, out: Path, chunk_size: int,
               concurrency: int, *, probe: bool = False) -> None:
    """Refuse a run whose memory or disk estimate exceeds what the machine has.

    Called twice: before the engine is built (disk, and memory from the kind's own
    ``memory_per_experiment``), and after (``probe``: memory measured on two
    experiments, for kinds without an estimate).
    """
    from ..resources import check_disk, check_memory, format_bytes

    # no more processes run chunks at once than there are chunks (--workers auto on a
    # small run)
    concurrency = max(1, min(int(concurrency), -(-int(scenario.experiments) // chunk_size)))
    kind = get_kind(scenario.kind)
    estimate = getattr(kind, "memory_per_experiment", None)
    per = estimate(scenario) if estimate is not None else None
    if probe:
        if per is not None:
            return
        per = _probe_memory_per_experiment(scenario)
    n = scenario.experiments
    what = f"{scenario.source}: {n} experiments"
    size = size_estimate(scenario, quantities, chunk_size, concurrency, per)
    if not probe:
        have = sum(p.stat().st_size for p in (out / CHUNK_DIR).glob("chunk_*.npz")) \
            if (out / CHUNK_DIR).is_dir() else 0
        check_disk(size["disk"] - have, out, what + f" (estimates.npz alone "
                   f"{format_bytes(size['estimates'])})",
                   "use fewer --experiments or another --out")
    check_memory(size["memory"], what + (f" ({concurrency} processes at once, chunks of "
                                         f"{min(chunk_size, n)} experiments)"
                                         if concurrency > 1 else ""),
                 "use fewer --experiments" + (", fewer --workers" if concurrency > 1 else "")
                 + " or a smaller scenario (stars per frame, frames)")


# --------------------------------------------------------------------------------------
# output directory, manifest
def default_output_dir(scenario: Scenario) -> Path:
    """``runs/NAME`` under the current directory."""
    return Path("runs") / scenario.name


def _manifest(scenario: Scenario, quantities: Quantities, chunk_size: int) -> dict:
    return {
        "format": FORMAT_VERSION,
        "scenario": scenario.name,
        "kind": scenario.kind,
        "source": scenario.source,
        "scenario_sha256": hashlib.sha256(scenario.text.encode()).hexdigest(),
        "experiments": scenario.experiments,
        "seed": scenario.seed,
        "frames": scenario.frames,
        "chunk_size": chunk_size,
        "methods": [m.name for m in scenario.methods],
        "quantities": list(quantities.names),
        "complete": False,
    }


_OUR_FILES = ("summary.json", "estimates.npz", "run.json", "scenario.toml", MANIFEST)


def _figure_files(scenario: Scenario) -> list[str]:
    from ..plots import figure_specs

    return [f"{f.file}.{ext}" for f in figure_specs(scenario) for ext in ("png", "pdf")]


def _prepare_dir(out: Path, scenario: Scenario, manifest: dict, *, resume: bool,
                 force: bool) -> dict | None:
    """Create/check the output directory. Returns the existing manifest on resume."""
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    existing = None
    if out.is_dir() and any(p.name != LOCK_NAME for p in out.iterdir()):
        mpath = out / MANIFEST
        if resume and mpath.exists():
            try:
                existing = json.loads(mpath.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise InputError(f"{mpath}: unreadable checkpoint manifest ({exc}); use "
                                 "--force to start again") from None
            keys = ("format", "scenario_sha256", "experiments", "seed", "chunk_size", "kind")
            diff = [k for k in keys if existing.get(k) != manifest.get(k)]
            if diff:
                raise InputError(
                    f"{out}: cannot --resume: the run there differs in {diff} "
                    f"(there: {[existing.get(k) for k in diff]}, now: "
                    f"{[manifest.get(k) for k in diff]}); use another --out or --force")
        elif resume:
            raise InputError(f"{out}: no {MANIFEST} there, nothing to resume; use --force to "
                             "overwrite it or another --out")
        elif force:
            shutil.rmtree(out / CHUNK_DIR, ignore_errors=True)
            for name in list(_OUR_FILES) + _figure_files(scenario):
                (out / name).unlink(missing_ok=True)
        else:
            raise InputError(f"{out}: output directory exists and is not empty; use --resume "
                             "to continue the run there, --force to overwrite it, or --out")
    try:
        (out / CHUNK_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out / CHUNK_DIR}: cannot create the checkpoint directory: "
                          f"{describe_os_error(exc)}") from None
    # left by a killed run (the lock says no other process is writing here)
    for tmp in list((out / CHUNK_DIR).glob("*.tmp*")) + list((out / CHUNK_DIR).glob(".*.tmp*")):
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
    remove_stale_temporaries(out)
    if existing is None:
        _write_json(out / MANIFEST, manifest)
        atomic_write_bytes(out / "scenario.toml", scenario.text.encode())
    return existing


# --------------------------------------------------------------------------------------
# finalisation: streamed statistics and outputs
class _Stats:
    """Count, mean and M2 merged chunk by chunk in a fixed order (Chan et al. 1979)."""

    def __init__(self, shape):
        self.n = 0
        self.mean = np.zeros(shape)
        self.m2 = np.zeros(shape)
        self.var_sum = np.zeros(shape)
        self.other: dict[str, np.ndarray] = {}  # further predictions' variance sums

    def add(self, n: int, mean: np.ndarray, m2: np.ndarray, var_sum: np.ndarray,
            other: dict | None = None) -> None:
        for name, v in (other or {}).items():
            self.other[name] = self.other[name] + v if name in self.other else v.copy()
        if self.n == 0:
            self.n, self.mean, self.m2 = n, mean.copy(), m2.copy()
        else:
            tot = self.n + n
            delta = mean - self.mean
            self.mean = self.mean + delta * (n / tot)
            self.m2 = self.m2 + m2 + delta * delta * (self.n * n / tot)
            self.n = tot
        self.var_sum = self.var_sum + var_sum


def _write_npz_streamed(path: Path, arrays: Sequence[tuple[str, Path]]) -> None:
    """``estimates.npz`` from .npy files, each copied into the zip in blocks."""
    with atomic_open(path, "wb") as fh, \
            zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, src in arrays:
            with open(src, "rb") as fin, zf.open(key + ".npy", "w", force_zip64=True) as fout:
                shutil.copyfileobj(fin, fout, 1 << 20)


def _finalize(out: Path, scenario: Scenario, quantities: Quantities, bounds, info: dict) -> dict:
    """Merge the chunks in order and write the outputs; a write error names its file."""
    tmpdir = out / CHUNK_DIR / "estimates.tmp"
    shutil.rmtree(tmpdir, ignore_errors=True)
    try:
        tmpdir.mkdir()
        return _merge(out, scenario, quantities, bounds, info, tmpdir)
    except OSError as exc:
        raise OutputError(f"{getattr(exc, 'filename', None) or out}: cannot write: "
                          f"{describe_os_error(exc)}") from None
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _merge(out: Path, scenario: Scenario, quantities: Quantities, bounds, info: dict,
           tmpdir: Path) -> dict:
    n_m, n_q, n_k = len(scenario.methods), len(quantities.names), scenario.frames
    stats = _Stats((n_m, n_k, n_q))
    iters = np.zeros(n_m, dtype=np.int64)
    nconv = np.zeros(n_m, dtype=np.int64)
    n_exp = scenario.experiments
    keys = [(m, j) for m in range(n_m) for j in range(n_q)]
    files = [(f"{scenario.methods[m].name}:{quantities.names[j]}", tmpdir / f"{m:03d}_{j:04d}.npy")
             for m, j in keys]
    header = {"descr": np.lib.format.dtype_to_descr(np.dtype(np.float64)),
              "fortran_order": False, "shape": (n_exp, n_k)}
    # one pass over the chunks per group of arrays (bounded number of open files)
    group = _OPEN_FILES
    for g0 in range(0, len(keys), group):
        handles = []
        try:
            for _, path in files[g0:g0 + group]:
                fh = open(path, "wb")
                np.lib.format.write_array_header_1_0(fh, header)
                handles.append(fh)
            for i, _ in enumerate(bounds):
                ch = _read_chunk(out, i)
                if g0 == 0:  # statistics merged once, in chunk order
                    stats.add(int(ch["n"]), ch["mean"], ch["m2"], ch["var_sum"],
                              {k[len(_OTHER):]: v for k, v in ch.items()
                               if k.startswith(_OTHER)})
                    iters += ch["iterations"]
                    nconv += ch["not_converged"]
                q = ch["q"]  # (n_m, n, K, nQ)
                for fh, (m, j) in zip(handles, keys[g0:g0 + group], strict=True):
                    fh.write(np.ascontiguousarray(q[m, :, :, j]).tobytes())
        finally:
            for fh in handles:
                fh.close()
    if stats.n != n_exp:
        raise AlignestError(f"{out}: merged {stats.n} experiments, expected {n_exp}")
    std = np.sqrt(stats.m2 / (n_exp - 1))  # sample std about the mean, ddof = 1
    # (a combination that a constraint set makes identically zero, such as a01 - b10,
    # can sum to a rounding-sized negative variance: it is zero)
    pred = np.sqrt(np.maximum(stats.var_sum, 0.0) / n_exp)
    others = {name: np.sqrt(np.maximum(v, 0.0) / n_exp) for name, v in sorted(stats.other.items())}
    summary = {
        "scenario": scenario.name,
        "experiments": n_exp,
        "seed": scenario.seed,
        "frames": n_k,
        "methods": {
            meth.name: {
                "std": {q: std[m, :, j].tolist() for j, q in enumerate(quantities.names)},
                "mean": {q: stats.mean[m, :, j].tolist()
                         for j, q in enumerate(quantities.names)},
                "predicted_std": {q: pred[m, :, j].tolist()
                                  for j, q in enumerate(quantities.names)},
                **{f"predicted_std_{name}": {q: p[m, :, j].tolist()
                                             for j, q in enumerate(quantities.names)}
                   for name, p in others.items()},
                # updates (experiment x frame) that hit the iteration limit (issue 12)
                "not_converged": int(nconv[m]),
            } for m, meth in enumerate(scenario.methods)
        },
        "units": dict(quantities.units),
    }
    truth = get_kind(scenario.kind).truth_values(scenario)
    if truth is not None:  # kinds that know their truth: bias = mean - truth
        tv = np.array([truth[n] for n in get_kind(scenario.kind).parameter_names(scenario)])
        summary["truth"] = {q: float(quantities.matrix[j] @ tv)
                            for j, q in enumerate(quantities.names)}
    _write_npz_streamed(out / "estimates.npz", files)
    shutil.rmtree(tmpdir, ignore_errors=True)
    _write_json(out / "summary.json", summary)
    from ..plots import write_figures

    figures = write_figures(summary, scenario, out)
    info.update({
        "iterations_per_update": {
            meth.name: float(iters[m]) / (n_exp * n_k) for m, meth in enumerate(scenario.methods)},
        "not_converged": {meth.name: int(nconv[m]) for m, meth in enumerate(scenario.methods)},
        "figures": figures,
    })
    return summary


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_scenario` did.

    Attributes
    ----------
    out : Path
        Output directory.
    summary : dict
        The contents of ``summary.json``.
    computed_chunks : int
        Chunks computed by this call (the others came from checkpoints).
    info : dict
        The contents of ``run.json``.
    """

    out: Path
    summary: dict
    computed_chunks: int
    info: dict


def run_scenario(
    scenario: Scenario,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    force: bool = False,
    quiet: bool = False,
    chunk_size: int = CHUNK_SIZE,
) -> RunOutcome:
    """Run a scenario's Monte Carlo, with checkpoints, and write its outputs.

    Parameters
    ----------
    scenario : Scenario
        With the experiments and seed to use (see :meth:`Scenario.with_overrides`).
    out : str or Path, optional
        Output directory (default ``runs/NAME``). An existing non-empty one is
        refused unless ``resume`` or ``force``.
    workers : int, optional
        Worker processes (multiprocessing); ``None`` or 1: this process.
    scheduler : str, optional
        ``"local"`` (a dask LocalCluster) or the address of a dask scheduler.
    resume : bool
        Continue a run in ``out`` (after an interruption): only missing chunks
        are computed; the results are the same as an uninterrupted run.
    force : bool
        Overwrite the outputs of an earlier run in ``out``.
    quiet : bool
        No progress bar (it is also off when stderr is not a terminal).
    chunk_size : int
        Experiments per chunk. The default is canonical: results are
        bit-identical only between runs with the same chunk size.

    Returns
    -------
    RunOutcome

    Notes
    -----
    ``summary.json`` is ``{"scenario": NAME, "experiments": N, "seed": S,
    "frames": K, "methods": {METHOD_NAME: {"std": {Q: [K floats]}, "mean": {Q:
    [K floats]}, "predicted_std": {Q: [K floats]}, ...}}, "units": {Q: unit}}``;
    index 0 is frame 1, ``std`` is the sample standard deviation about the mean
    (ddof = 1), ``predicted_std`` the analytic one (linear propagation averaged
    over the experiments' geometries), values in the parameters' own units. A
    kind's further predictions are added as ``predicted_std_NAME`` (focal-plane:
    ``predicted_std_at_truth``, ``predicted_std_at_estimates``, the two
    linearisations whose mean ``predicted_std`` is).
    """
    if workers is not None and scheduler is not None:
        raise InputError("give --workers or --scheduler, not both")
    if workers is not None and (isinstance(workers, bool) or int(workers) != workers
                                or workers < 1):
        raise InputError(f"--workers must be a positive integer, got {workers!r}")
    if isinstance(chunk_size, bool) or int(chunk_size) != chunk_size or chunk_size < 1:
        raise InputError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    if scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise InputError("--scheduler needs dask.distributed: pip install "
                             "\"alignest[dask]\"") from None
    t0 = time.perf_counter()
    quantities = reported_quantities(scenario)
    out = Path(out) if out is not None else default_output_dir(scenario)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a directory")
    concurrency = (int(workers) if workers else 1) if scheduler is None else (
        min(os.cpu_count() or 1, 4) if scheduler == "local" else 1)
    check_size(scenario, quantities, out, chunk_size, concurrency)  # before allocating
    from ..jit_cache import announce_compiling

    announce_compiling(quiet=quiet)
    _engine(scenario)  # validate (observability) before touching the directory
    check_size(scenario, quantities, out, chunk_size, concurrency, probe=True)
    manifest = _manifest(scenario, quantities, chunk_size)
    lock = DirectoryLock(out, what="run directory")
    created = not out.exists()
    lock.acquire()
    try:
        return _run_locked(scenario, quantities, out, manifest, t0, workers=workers,
                           scheduler=scheduler, resume=resume, force=force, quiet=quiet,
                           chunk_size=chunk_size)
    finally:
        lock.release()
        if created:
            try:
                out.rmdir()  # only when empty: a run refused before writing anything
            except OSError:
                pass


def _run_locked(scenario: Scenario, quantities: Quantities, out: Path, manifest: dict,
                t0: float, *, workers, scheduler, resume: bool, force: bool, quiet: bool,
                chunk_size: int) -> RunOutcome:
    existing = _prepare_dir(out, scenario, manifest, resume=resume, force=force)
    if existing is not None and existing.get("complete") and (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
        info = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
        shutil.rmtree(out / CHUNK_DIR, ignore_errors=True)  # made empty by _prepare_dir
        return RunOutcome(out, summary, 0, info)
    bounds = chunk_bounds(scenario.experiments, chunk_size)
    shape = (len(scenario.methods), scenario.frames, len(quantities.names))
    recomputed = _check_chunks(out, bounds, shape, quiet) if existing is not None else []
    todo = [i for i in range(len(bounds)) if not _chunk_path(out, i).exists()]
    done_exp = scenario.experiments - sum(bounds[i][1] - bounds[i][0] for i in todo)
    progress = _Progress(scenario.experiments, done_exp, quiet, scenario.name)

    def on_done(i: int, result: dict) -> None:
        _write_chunk(out, i, result)
        progress.chunk_done(int(result["n"]))

    try:
        if todo:
            if scheduler is not None:
                _execute_dask(scenario, todo, bounds, on_done, scheduler)
            elif workers is not None and workers > 1:
                _execute_processes(scenario, todo, bounds, on_done,
                                   min(int(workers), len(todo)), progress)  # <= chunks
            else:
                _execute_serial(scenario, todo, bounds, on_done, progress)
    finally:
        progress.close()
    t1 = time.perf_counter()
    info = {
        "scenario": scenario.name,
        "source": scenario.source,
        "executor": ("dask " + scheduler) if scheduler else (
            f"processes x{workers}" if workers and workers > 1 else "serial"),
        "model": scenario.solver.model,
        "chunks": len(bounds),
        "chunk_size": chunk_size,
        "computed_chunks": len(todo),
        "resumed": existing is not None,
        "recomputed_checkpoints": len(recomputed),
        "compute_seconds": t1 - t0,
    }
    summary = _finalize(out, scenario, quantities, bounds, info)
    info["total_seconds"] = time.perf_counter() - t0
    info["experiments_per_second"] = (
        sum(bounds[i][1] - bounds[i][0] for i in todo) / (t1 - t0) if todo and t1 > t0
        else None)
    _write_json(out / "run.json", info)
    _write_json(out / MANIFEST, dict(existing or manifest, complete=True))
    shutil.rmtree(out / CHUNK_DIR, ignore_errors=True)
    return RunOutcome(out, summary, len(todo), info)
