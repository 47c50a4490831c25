"""Fixtures shared across test packages."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def lis_cache_dir(tmp_path_factory):
    """One tetra3rs pattern-database cache for the session (a build takes seconds to tens of
    seconds): the image-pipeline tests use one field range and epoch, so they build one
    database. Under pytest-xdist the folder is shared by the workers of the session (the
    cache is written all or nothing)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if base.name.startswith("popen-gw") else base
    path = root / "alignest-cache"
    path.mkdir(exist_ok=True)
    return path
