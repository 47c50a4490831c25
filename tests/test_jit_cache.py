"""The first-run notice's estimate: measured seconds per entry kernel, scaled by load."""

import importlib
import io
import types

import pytest

from alignest import jit_cache

MODULES = ("alignest.simulation._fp_kernels", "alignest.instruments._junocam_kernels",
           "alignest.images._psf_kernels")
FIRST = "alignest.instruments._junocam_kernels._first"
LM = "alignest.instruments._junocam_kernels._lm"


@pytest.fixture(scope="module")
def dispatchers():
    for m in MODULES:
        importlib.import_module(m)
    return dict(jit_cache._dispatchers())


def test_the_tables_name_existing_entry_kernels(dispatchers):
    """Every measured kernel exists (a renamed kernel would silently cost the default),
    every kernel of a group is measured, and every kernel compiled on its own (not
    inlined) of the three modules is measured or compiled with a measured entry."""
    assert set(jit_cache.COMPILE_CPU_SECONDS) <= set(dispatchers)
    for group in jit_cache.COMPILE_GROUPS:
        assert len(group) > 1 and set(group) <= set(jit_cache.COMPILE_CPU_SECONDS)
    assert all(s > 0 for s in jit_cache.COMPILE_CPU_SECONDS.values())
    for name in dispatchers:
        if name.startswith(MODULES):
            assert name in jit_cache.COMPILE_CPU_SECONDS or jit_cache._callee(name)


def test_estimate_sums_the_measured_seconds_and_scales_by_load(monkeypatch):
    sec = jit_cache.COMPILE_CPU_SECONDS
    callee = "alignest.instruments._junocam_kernels._elementary"
    other = "alignest.somewhere_else._kernel"
    assert jit_cache.compile_seconds_estimate([FIRST, LM, callee], load=1.0) == \
        pytest.approx(sec[FIRST] + sec[LM])
    assert jit_cache.compile_seconds_estimate([other], load=1.0) == \
        jit_cache.SECONDS_PER_KERNEL
    assert jit_cache.compile_seconds_estimate(3, load=1.0) == \
        pytest.approx(3 * jit_cache.SECONDS_PER_KERNEL)
    assert jit_cache.compile_seconds_estimate([LM], load=2.5) == pytest.approx(2.5 * sec[LM])
    assert jit_cache.compile_seconds_estimate([LM], load=0.3) == pytest.approx(sec[LM])
    # the load factor: the 1-minute load average per core, at least 1
    monkeypatch.setattr(jit_cache.os, "getloadavg", lambda: (6.0, 0.0, 0.0))
    monkeypatch.setattr(jit_cache.os, "cpu_count", lambda: 2)
    assert jit_cache.compile_seconds_estimate([LM]) == pytest.approx(3.0 * sec[LM])
    buf = io.StringIO()
    monkeypatch.setattr(jit_cache, "_state", dict(jit_cache._state))
    jit_cache._say([FIRST, LM], buf)
    n = -(-(3.0 * (sec[FIRST] + sec[LM])) // 1)
    assert buf.getvalue() == ("alignest: compiling kernels (first run on this machine, "
                              f"about {int(n)} s)\n")


def test_a_compile_announces_its_group(dispatchers, monkeypatch):
    """The JunoCam calibration compiles the model's kernel, then the fit's: the notice
    at the first counts both, or the model's alone when the fit is cached."""
    ev = types.SimpleNamespace(data={"dispatcher": dispatchers[FIRST]})
    monkeypatch.setattr(jit_cache, "uncached_kernels", lambda: [FIRST, LM])
    assert jit_cache._starting(ev) == [FIRST, LM]
    monkeypatch.setattr(jit_cache, "uncached_kernels", lambda: [FIRST])
    assert jit_cache._starting(ev) == [FIRST]
    # a kernel outside the groups: its module's uncached kernels
    second = "alignest.instruments._junocam_kernels._second"
    ev = types.SimpleNamespace(data={"dispatcher": dispatchers[second]})
    monkeypatch.setattr(jit_cache, "uncached_kernels", lambda: [FIRST, second])
    assert jit_cache._starting(ev) == [second]
    # no dispatcher in the event: every uncached kernel
    assert jit_cache._starting(types.SimpleNamespace(data={})) == [FIRST, second]
