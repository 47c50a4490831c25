"""Shared fixtures of the reproduction tests (everything from the repository; the
``../shared`` cross-checks skip with a reason when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = (REPO / ".." / "shared").resolve()
SCENARIO = REPO / "scenarios" / "junocam"


@pytest.fixture(scope="session")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="session")
def starlist():
    from alignest.stars.starlist import read_starlist

    return read_starlist(SCENARIO / "JNCE_2014038_00R117_V01.csv")


@pytest.fixture(scope="session")
def settings():
    from alignest.calibration.junocam_settings import load_settings

    return load_settings(SCENARIO / "JNCE_2014038_00R117_V01.toml")


@pytest.fixture(scope="session")
def printed():
    from alignest.reproductions.eichstaedt_2016 import load_printed

    return load_printed(SCENARIO)
