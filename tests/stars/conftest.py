"""Fixtures for the star-catalog tests.

Reference files live outside the repository in ``<repo>/../shared``; tests that
need them skip with a reason when they are absent (e.g. a fresh clone).
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = (REPO / ".." / "shared").resolve()
BSC5_PATH = SHARED / "catalogs" / "bsc5.dat"


@pytest.fixture(scope="session")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="session")
def bsc5():
    if not BSC5_PATH.is_file():
        pytest.skip(f"reference catalog {BSC5_PATH} not present (it is not shipped in the repo)")
    from alignest.stars.readers import read_bsc5

    return read_bsc5(BSC5_PATH)
