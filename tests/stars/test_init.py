"""The package's public names, resolved on first use (alignest/stars/__init__.py)."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import alignest.stars as stars

ROOT = Path(__file__).resolve().parents[2]


def test_every_public_name_is_the_submodules_object():
    assert sorted(stars.__all__) == sorted(stars._API)
    for name, module in stars._API.items():
        assert getattr(stars, name) is getattr(
            importlib.import_module(module, "alignest.stars"), name), name
    assert set(stars.__all__) <= set(dir(stars))


def test_unknown_name_is_an_attribute_error():
    try:
        stars.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("an unknown name must raise AttributeError")


def _modules_after(code: str) -> list[str]:
    script = code + "\nimport json, sys\nprint('@@' + json.dumps(sorted(sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("@@")]
    return json.loads(line[2:])


def test_reading_a_catalog_imports_no_matching_or_scipy():
    """``import alignest.stars`` imports no submodule; the catalog readers and the star
    list need neither identify nor SciPy (issue 14)."""
    bare = _modules_after("import alignest.stars")
    assert [m for m in bare if m.startswith("alignest.stars.")] == []
    assert "numpy" not in bare
    used = _modules_after("from alignest.stars import load_catalog, read_starlist, Catalog")
    assert "alignest.stars.readers" in used and "alignest.stars.starlist" in used
    assert [m for m in used if m == "scipy" or m.startswith("scipy.")] == []
    assert "alignest.stars.identify" not in used
    # the matching module itself loads scipy.spatial only when it matches
    assert "scipy.spatial" not in _modules_after("import alignest.stars.identify")
