"""Building the command line's parsers imports nothing heavy (issue 14, item 4).

Each check runs in a fresh interpreter (``sys.modules`` of this test process holds
whatever other tests imported) and lists the modules present after the command.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: modules no parser may import (issue 14): plotting, compiled kernels, the JunoCam
#: model, spatial trees, and the optional image/astronomy libraries
FORBIDDEN = ("matplotlib", "numba", "scipy.spatial", "alignest.calibration.junocam",
             "alignest.instruments.junocam", "astropy", "photutils", "tetra3rs", "PIL",
             "tifffile", "cv2")


def _modules_after(code: str) -> list[str]:
    """sys.modules after running ``code`` in a fresh interpreter started in the repo."""
    script = (code + "\nimport json, sys\nprint('@@' + json.dumps(sorted(sys.modules)))")
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("@@")]
    assert line, proc.stdout + proc.stderr
    return json.loads(line[-1][2:])


def _help(argv: list[str]) -> str:
    return ("import contextlib, io\nfrom alignest.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            f"        main({argv!r})\n"
            "    except SystemExit:\n"
            "        pass\n")


def _forbidden(modules: list[str]) -> list[str]:
    return [m for m in modules
            if any(m == f or m.startswith(f + ".") or (f.endswith("junocam")
                                                       and m.startswith(f))
                   for f in FORBIDDEN)]


def _commands() -> list[str]:
    from alignest.commands import COMMANDS

    return list(COMMANDS)


@pytest.mark.parametrize("argv", [["--help"], ["calibrate", "--help"]],
                         ids=["alignest --help", "alignest calibrate --help"])
def test_help_imports_nothing_heavy(argv):
    modules = _modules_after(_help(argv))
    assert "alignest.commands.calibrate" in modules  # the parsers were built
    assert _forbidden(modules) == []


def test_top_level_help_imports_no_numpy():
    """``alignest --help`` builds every parser without NumPy (the export options of
    ``alignest/calibration/exports.py`` import it only where an export is written)."""
    modules = _modules_after(_help(["--help"]))
    assert "alignest.calibration.exports" in modules  # the module was imported
    assert [m for m in modules if m == "numpy" or m.startswith("numpy.")] == []


@pytest.mark.slow  # one interpreter per command
def test_every_subcommand_help_imports_nothing_heavy():
    bad = {}
    for name in _commands():
        found = _forbidden(_modules_after(_help([name, "--help"])))
        if found:
            bad[name] = found
    assert bad == {}


def test_import_cli_loads_no_numpy():
    """``import alignest.cli`` (what the ``alignest`` script does first) loads neither
    NumPy nor any command: the curated API of ``alignest/__init__.py`` is lazy."""
    modules = _modules_after("import alignest.cli")
    assert "numpy" not in modules
    assert not [m for m in modules if m.startswith("alignest.commands.")]


def test_the_forbidden_check_sees_a_heavy_import():
    """The check is not vacuous: a command that does import the JunoCam model is seen."""
    modules = _modules_after("import alignest.calibration.junocam")
    assert "alignest.calibration.junocam" in _forbidden(modules)
    # (alignest.stars.identify imports scipy.spatial only where it matches stars)
    assert "scipy.spatial" in _forbidden(_modules_after("import scipy.spatial"))


def test_curated_api_resolves_lazily():
    import alignest

    for name in alignest.__all__:
        assert getattr(alignest, name) is not None, name
    from alignest import Chain, Layout, run_scenario  # noqa: F401

    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        alignest.not_a_name  # noqa: B018
    assert set(alignest.__all__) - {"__version__"} <= set(dir(alignest))
