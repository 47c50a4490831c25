"""Repository-root conftest: makes pytest import ``alignest`` from this checkout
(pytest puts the directory of a root conftest.py on ``sys.path``), whatever
editable install the environment has.

On several cores (``pytest -n auto``, pytest-xdist) the tests are distributed with
``--dist loadgroup`` (set here, by :func:`pytest_cmdline_main`, whenever ``-n``
starts workers and no ``--dist`` was given; not in pyproject.toml's ``addopts``,
where ``pytest -p no:xdist`` would refuse the option): every test module is one
xdist group, so a module's fixtures are
computed once, by the one worker that runs the module; and the tests that start
their own worker processes, marked ``pool``, form one group of their own (their
shared session fixtures, the 2000-experiment runs, are computed once) and run
alone: every test holds a shared lock while it runs (setup, call and teardown), a
``pool`` test an exclusive one, so while a ``pool`` test's own workers run no other
test does and the cores are not oversubscribed. A turnstile lock in front keeps a
waiting ``pool`` test from being starved by the other worker's stream of short
tests. Outside xdist nothing is locked.

A ``pool`` test that starts worker processes in only some of its steps is marked
``pool(whole_test=False)``: it stays in the ``pool`` group (it shares their
fixtures) but holds the shared lock like any other test, and takes the exclusive
one only around those steps, with the session fixture :func:`exclusive_cores`
(``with exclusive_cores(): ...``), so that the other worker's tests run beside
its serial steps.

With the environment variable ``ALIGNEST_HYPOTHESIS_PROFILE=ci`` (``.ci/run`` sets it)
the property tests run hypothesis's ``ci`` profile (:func:`_hypothesis_profiles`):
the same examples every run, no deadline, no "too slow" health check, so that
CI cannot fail on an unlucky draw or a busy machine; elsewhere each run draws
new examples.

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


def _hypothesis_profiles() -> None:
    """Register the ``ci`` profile and load the one ``ALIGNEST_HYPOTHESIS_PROFILE`` names."""
    try:
        from hypothesis import HealthCheck, settings
    except ImportError:  # the test extra is not installed: no property tests run
        return
    settings.register_profile("ci", derandomize=True, deadline=None, database=None,
                              suppress_health_check=[HealthCheck.too_slow])
    name = os.environ.get("ALIGNEST_HYPOTHESIS_PROFILE")
    if name:
        settings.load_profile(name)


_hypothesis_profiles()


@pytest.hookimpl(hookwrapper=True)
def pytest_cmdline_main(config):
    """``-n N`` or ``-n auto`` without a ``--dist``: ``--dist loadgroup``.

    A hook wrapper, so that it runs before pytest-xdist's own ``pytest_cmdline_main``
    (which turns ``-n`` with the default ``--dist no`` into ``--dist load``, and
    ``-n 0`` back into ``no``). Without pytest-xdist (``-p no:xdist``) there is no
    ``numprocesses`` option and nothing changes; in a worker it is None.
    """
    if getattr(config.option, "numprocesses", None) and config.option.dist == "no":
        config.option.dist = "loadgroup"
    yield


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Tell each xdist worker the controller's ``--dist``: a worker parses the command
    line again, so it does not see the ``loadgroup`` set by :func:`pytest_cmdline_main`,
    and without it the worker would not put the groups in the test ids."""
    node.workerinput["alignest_dist"] = node.config.option.dist


def pytest_configure(config):
    workerinput = getattr(config, "workerinput", None)
    if workerinput is not None and workerinput.get("alignest_dist") == "loadgroup":
        config.option.loadgroup = True  # what pytest-xdist sets in a worker of --dist loadgroup
    # the marker is pytest-xdist's; registered here too so that a run without it
    # (``-p no:xdist``) does not warn about an unknown mark
    config.addinivalue_line("markers", "xdist_group(name): the tests of one name run on one "
                            "xdist worker (set by conftest.py)")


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
        yield None
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield fd
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


#: the lock the running test holds in this process: {"directory", "exclusive"}
_held: dict = {}


def _whole_test_exclusive(item) -> bool:
    mark = item.get_closest_marker("pool")
    return mark is not None and bool(mark.kwargs.get("whole_test", True))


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
    try:
        if _whole_test_exclusive(item):
            with _flock(turnstile, True), _flock(shared, True):
                _held.update(directory=directory, exclusive=True)
                yield
        else:
            with _flock(turnstile, True):
                pass  # wait here while a pool test waits for, or holds, the exclusive lock
            with _flock(shared, False) as fd:
                _held.update(directory=directory, exclusive=False, fd=fd)
                yield
    finally:
        _held.clear()


@contextmanager
def _exclusive_cores():
    """Hold the exclusive lock for a step that starts worker processes, within a test
    that holds the shared one (``pool(whole_test=False)``); nothing outside xdist or
    when the exclusive lock is held already."""
    fd = _held.get("fd")
    if not _held or _held.get("exclusive") or fd is None:
        yield
        return
    import fcntl

    directory = _held["directory"]
    fcntl.flock(fd, fcntl.LOCK_UN)  # flock does not upgrade: give the shared lock up first
    try:
        with _flock(directory / "turnstile", True), _flock(directory / "tests", True):
            _held["exclusive"] = True
            yield
    finally:
        _held["exclusive"] = False
        with _flock(directory / "turnstile", True):
            pass
        fcntl.flock(fd, fcntl.LOCK_SH)


@pytest.fixture(scope="session")
def exclusive_cores():
    """``with exclusive_cores(): ...``: the steps of a ``pool(whole_test=False)`` test
    that start worker processes run alone (conftest.py's docstring)."""
    return _exclusive_cores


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
