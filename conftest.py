"""Repository-root conftest: makes pytest import ``alignest`` from this checkout
(pytest puts the directory of a root conftest.py on ``sys.path``), whatever
editable install the environment has.

On several cores (``pytest -n auto``, pytest-xdist, with ``--dist loadgroup`` from
pyproject.toml) every test module is one xdist group, so a module's fixtures are
computed once, by the one worker that runs the module; and the tests that start
their own worker processes, marked ``pool``, form one group of their own (their
shared session fixtures, the 2000-experiment runs, are computed once) and run
alone: every test holds a shared lock while it runs (setup, call and teardown), a
``pool`` test an exclusive one, so while a ``pool`` test's own workers run no other
test does and the cores are not oversubscribed. A turnstile lock in front keeps a
waiting ``pool`` test from being starved by the other worker's stream of short
tests. Outside xdist nothing is locked.

A serial run (the fast subset, ``pytest -m "not slow"``) ends with the tests that
are not marked ``slow`` but used more than :data:`SLOW_CPU_S` of CPU (this process
and its children), so that the fast subset stays fast as tests are added.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import pytest

POOL_GROUP = "pool"
SLOW_CPU_S = 1.5  # CPU seconds above which a test belongs to the slow ones

_unmarked_slow: list[tuple[str, float]] = []


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    for item in items:
        pool = item.get_closest_marker("pool") is not None
        group = POOL_GROUP if pool else item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))


def _lock_directory(config) -> Path | None:
    """A directory every xdist worker of this run shares (None outside xdist)."""
    if "PYTEST_XDIST_WORKER" not in os.environ:
        return None
    uid = os.environ.get("PYTEST_XDIST_TESTRUNUID", "run")
    # the workers' base temporary directories are siblings: their parent is the run's
    return config._tmp_path_factory.getbasetemp().parent / f"locks-{uid}"


@contextmanager
def _flock(path: Path, exclusive: bool):
    try:
        import fcntl
    except ImportError:  # not POSIX: no locking (the pool tests may then overlap)
        yield
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    directory = _lock_directory(item.config)
    if directory is None:
        before = _cpu_seconds()
        yield
        used = _cpu_seconds() - before
        if used > SLOW_CPU_S and item.get_closest_marker("slow") is None:
            _unmarked_slow.append((item.nodeid, used))
        return
    directory.mkdir(exist_ok=True)
    turnstile, shared = directory / "turnstile", directory / "tests"
    if item.get_closest_marker("pool") is not None:
        with _flock(turnstile, True), _flock(shared, True):
            yield
    else:
        with _flock(turnstile, True):
            pass  # wait here while a pool test waits for, or holds, the exclusive lock
        with _flock(shared, False):
            yield


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children, seconds."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def pytest_terminal_summary(terminalreporter):
    if _unmarked_slow:
        terminalreporter.section("tests not marked slow that used more than "
                                 f"{SLOW_CPU_S:g} s of CPU")
        for nodeid, used in sorted(_unmarked_slow, key=lambda t: -t[1]):
            terminalreporter.write_line(f"{used:6.2f} s  {nodeid}")
