"""PAPER DEFECT (a) of Eichstaedt (2016): the declination parser, modelled on purpose."""

import numpy as np
import pytest

from alignest.stars.catalog import radec_to_unit
from alignest.stars.defects import (
    REPLICA_EPOCH,
    defective_declination,
    replica_unit_vectors,
)


def deg(x):
    return np.degrees(defective_declination(np.radians(x)))


def test_alphard_moves_from_minus_8_66_to_minus_7_34():
    # HR 3748 = HIP 46390, BSC5 "-08 39 31": -8.6586 deg read as -8 + 39/60 + 31/3600
    true = -(8 + 39 / 60 + 31 / 3600)
    assert deg(true) == pytest.approx(-8 + 39 / 60 + 31 / 3600, abs=1e-12)
    assert deg(true) == pytest.approx(-7.3414, abs=1e-4)


def test_only_negative_declinations_change_and_by_twice_the_fraction():
    d = np.array([-89.99, -31.068, -1.143, -0.5, 0.0, 0.5, 12.34, 89.9])
    out = deg(d)
    frac = np.abs(d) - np.floor(np.abs(d))
    np.testing.assert_allclose(out, np.where(d < 0, d + 2 * frac, d), atol=1e-12)
    assert deg(np.array([-0.5]))[0] == pytest.approx(0.5)  # "-00 30 00": degrees read as 0
    assert np.all(out[d >= 0] == d[d >= 0])


def test_replica_unit_vectors_use_epoch_2000_and_the_defect(hipparcos):
    idx = hipparcos.lookup(["HIP 46390", "HIP 32349"])  # Alphard (south), Sirius (south)
    u = replica_unit_vectors(hipparcos, idx)
    ra, dec = hipparcos.radec(REPLICA_EPOCH, indices=idx)
    np.testing.assert_allclose(u, radec_to_unit(ra, defective_declination(dec)), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-15)
    assert np.degrees(np.arcsin(u[0, 2])) == pytest.approx(-7.3414, abs=2e-4)


def test_bsc5_cross_check_of_the_defect(bsc5, hipparcos):
    """BSC5 (the paper's catalogue) with the defect agrees with Hipparcos at 2000.0 + defect."""
    from alignest.stars.starlist import read_starlist

    from .conftest import REPO

    sl = read_starlist(REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv")
    ub = replica_unit_vectors(bsc5, bsc5.lookup(sl.star))
    uh = replica_unit_vectors(hipparcos, hipparcos.lookup(sl.extra["hip"]))
    sep = np.degrees(np.arccos(np.clip(np.sum(ub * uh, axis=1), -1, 1))) * 3600
    assert sep.max() < 2.0  # arcsec (BSC5 rounding + catalogue differences)
