"""Catalog model: epochs, identifiers, proper motion, aberration, lookup, cone."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.stars import catalog as catalog_module
from alignest.stars.catalog import (
    ARCSEC_PER_RAD,
    MAS_PER_RAD,
    SPEED_OF_LIGHT_KM_S,
    Catalog,
    aberrate,
    angular_separation,
    julian_year,
    normalize_identifier,
    propagate_unit_vectors,
    radec_to_unit,
    unit_to_radec,
)

ARCSEC = 1.0 / ARCSEC_PER_RAD


def small_catalog(**kw) -> Catalog:
    args = dict(
        ids=["S 1", "S 2", "S 3"],
        ra=np.radians([0.0, 90.0, 180.0]),
        dec=np.radians([0.0, 60.0, -30.0]),
        mag=[1.0, 2.0, np.nan],
        pm_ra_cosdec=[0.0, 0.0, 0.0],
        pm_dec=[ARCSEC, 0.0, 0.0],
        epoch=2000.0,
        name="small",
    )
    args.update(kw)
    return Catalog(**args)


# ------------------------------------------------------------------------- epochs
@pytest.mark.parametrize(
    "value, expected",
    [
        (2000.0, 2000.0),
        ("J2000.0", 2000.0),
        ("J1991.25", 1991.25),
        ("1991.25", 1991.25),
        ("2000-01-01T12:00:00", 2000.0),
        ("2000-01-01T12:00:00Z", 2000.0),
        ("2000-01-01T13:00:00+01:00", 2000.0),
        (dt.datetime(2000, 1, 1, 12), 2000.0),
        ("2000-12-31T18:00:00", 2001.0),  # J2000 + 365.25 d (2000 is a leap year)
        ("2014-02-07", 2000.0 + (2456695.5 - 2451545.0) / 365.25),  # JD of 2014-02-07 0h
        (dt.date(2014, 2, 7), 2000.0 + (2456695.5 - 2451545.0) / 365.25),
    ],
)
def test_julian_year(value, expected):
    assert julian_year(value) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("bad", ["yesterday", "2014-13-01", float("nan"), None, True, [2000]])
def test_julian_year_rejects(bad):
    with pytest.raises(InputError):
        julian_year(bad)


# -------------------------------------------------------------------- identifiers
@pytest.mark.parametrize(
    "text, expected",
    [
        ("HIP46390", "HIP 46390"),
        ("hip 46390", "HIP 46390"),
        ("  Hip   046390 ", "HIP 46390"),
        ("HIP_46390", "HIP 46390"),
        ("HR 3748", "HR 3748"),
        ("hr3748", "HR 3748"),
        ("TYC 0012-00345-1", "TYC 12-345-1"),
    ],
)
def test_normalize_identifier(text, expected):
    assert normalize_identifier(text) == expected


@pytest.mark.parametrize("bad", ["46390", "", "HIP", "HIP 46390 A", "H1P 4", "HIP -3", "HIP 4.5"])
def test_normalize_identifier_rejects(bad):
    with pytest.raises(InputError, match="malformed star identifier"):
        normalize_identifier(bad)


# ------------------------------------------- identifiers: the vectorised fast path
def per_id(ids) -> np.ndarray:
    """The per-identifier path the fast one must equal."""
    canon = [normalize_identifier(str(s)) for s in np.asarray(ids).tolist()]
    return np.array(canon, dtype=str) if canon else np.zeros(0, dtype="<U1")


def outcome(fn, ids):
    """(dtype, values) of ``fn(ids)``, or the error message it raised."""
    try:
        out = fn(np.asarray(ids))
    except InputError as exc:
        return str(exc)
    return out.dtype, out.tolist()


def test_bundled_hipparcos_takes_the_fast_path_with_the_same_identifiers(hipparcos,
                                                                         monkeypatch):
    ids = hipparcos.ids
    assert catalog_module._canonical_identifiers(ids).all()
    expected = per_id(ids)
    calls = []
    original = catalog_module.normalize_identifier
    monkeypatch.setattr(catalog_module, "normalize_identifier",
                        lambda s: calls.append(s) or original(s))
    rebuilt = Catalog(ids, hipparcos.ra, hipparcos.dec, hipparcos.mag,
                      hipparcos.pm_ra_cosdec, hipparcos.pm_dec, hipparcos.epoch)
    assert calls == [], "canonical identifiers must not be normalised one by one"
    assert rebuilt.ids.dtype == expected.dtype == np.dtype("<U10")
    assert rebuilt.ids.tolist() == expected.tolist()
    # padded wider ("<U20") and with one odd identifier: same result, the odd one by itself
    wide = ids.astype("<U20")
    odd = "hip0" + str(ids[17])[4:]  # 'hip018'
    wide[17] = odd
    out = catalog_module._normalize_identifiers(wide)
    assert out.dtype == np.dtype("<U10") and out.tolist() == expected.tolist()
    assert calls == [odd]


ODD_IDS = [
    "HIP 0", "HIP 00", "HIP 01", "HIP 10", "HIP 100", "HIP 0-0", "TYC 1-2-3", "TYC 0012-00345-1",
    "TYC 1-05", "TYC 1-0", "TYC 1--2", "TYC -1", "TYC 1-", "HIP  1", "HIP1", " HIP 1", "HIP 1 ",
    "hip 1", "Hip 1", "HIP\t1", "HIP_1", "HIP\n1", "HIP 1\n", "A 1", "ABCDEFGHIJKLMNOP 1",
    "ABCDEFGHIJKLMNOPQ 1", "HIP 1A", "HIP", "HIP ", "1", "", "H1P 4", "HIP 4.5", "HIP -3",
    "HIP \u0663", "\u00c9T 1", "HIP 1\x00", "HIP\x00 1", "HIP 1\x00 2", "HIP 12345678901234567890",
    "HR 3748", "S 12", "X 9-99-999",
]


@pytest.mark.parametrize("text", ODD_IDS)
def test_fast_path_equals_per_id_path_on_odd_identifiers(text):
    # alone, and among canonical ones (the fast path must not mark it wrongly)
    for ids in ([text], ["HIP 1", text, "HIP 3"], [text, "HR 5"]):
        assert outcome(catalog_module._normalize_identifiers, ids) == outcome(per_id, ids)
    stored = np.array(["HIP 1", text])  # (numpy drops trailing NULs)
    if catalog_module._canonical_identifiers(stored)[1]:
        assert normalize_identifier(str(stored[1])) == str(stored[1])


def test_fast_path_mask_on_known_identifiers():
    ids = np.array(["HIP 1", "HIP 01", "TYC 12-345-1", "TYC 12-0345-1", "HR 0", "hr 1",
                    "HIP 1-", "ABCDEFGHIJKLMNOPQ 1"])
    assert catalog_module._canonical_identifiers(ids).tolist() == [
        True, False, True, False, True, False, False, False]
    # rows beyond one block of the fast path: the blocks are joined in order
    many = np.array([f"HIP {k}" for k in range(catalog_module._FAST_ID_ROWS + 5)])
    many[-2] = "HIP 007"
    mask = catalog_module._canonical_identifiers(many)
    assert mask.shape == many.shape and np.flatnonzero(~mask).tolist() == [len(many) - 2]


def test_fast_path_errors_name_the_first_malformed_identifier():
    ids = ["HIP 1", "HIP 2", "bad one", "HIP 3", "46390"]
    with pytest.raises(InputError, match="malformed star identifier 'bad one'"):
        Catalog(ids, *np.zeros((5, 5)), epoch=2000.0)
    with pytest.raises(InputError, match="identifier 'HIP 2' appears 2 times"):
        Catalog(["HIP 1", "HIP 2", "hip 02"], *np.zeros((5, 3)), epoch=2000.0)
    # several repeated: the first in sorted order is named, with its count
    with pytest.raises(InputError, match="identifier 'S 2' appears 3 times"):
        Catalog(["S 3", "S 2", "S 3", "S 20", "S 2", "S 2"], *np.zeros((5, 6)), epoch=2000.0)


_ID_CHARS = st.sampled_from(list("HIPRTYCa h_-0123456789\t\x00\u0663\u00c9"))
_CANONICAL = st.builds(
    lambda p, groups: f"{p} " + "-".join(groups),
    st.text(alphabet="ABCHIPRSTXYZ", min_size=1, max_size=17),
    st.lists(st.integers(0, 10**12).map(str), min_size=1, max_size=3))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.text(_ID_CHARS, max_size=12), _CANONICAL), min_size=1,
                max_size=6))
def test_fast_path_equals_per_id_path_on_random_identifiers(ids):
    assert outcome(catalog_module._normalize_identifiers, ids) == outcome(per_id, ids)


# ----------------------------------------------------------------- proper motion
def test_propagation_pm_dec_hand_calculation():
    # star at (0, 0) moving north at 1 arcsec/yr: after 100 yr p = (1, 0, 100") / norm
    u = propagate_unit_vectors(0.0, 0.0, 0.0, ARCSEC, 100.0)
    theta = 100.0 * ARCSEC
    expected = np.array([1.0, 0.0, theta]) / np.sqrt(1.0 + theta**2)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-15)
    _, dec = unit_to_radec(u)
    assert dec == pytest.approx(np.arctan(theta), abs=1e-15)
    # renormalisation gives atan(100"), i.e. 100" - (100")^3/3 = 100" - 7.8e-6"
    assert dec * ARCSEC_PER_RAD == pytest.approx(100.0 - 7.8e-6, abs=1e-7)


def test_propagation_pm_ra_hand_calculation():
    # at dec 60 deg, mu_a* = 0.5 arcsec/yr eastwards for 200 yr: displacement 100" along e_alpha
    mu = 0.5 * ARCSEC
    u = propagate_unit_vectors(0.0, np.radians(60.0), mu, 0.0, 200.0)
    s = 200.0 * mu
    ra, dec = unit_to_radec(u)
    assert ra == pytest.approx(np.arctan2(s, 0.5), abs=1e-15)
    assert dec == pytest.approx(np.arctan2(np.sqrt(3) / 2, np.hypot(0.5, s)), abs=1e-15)
    # to first order the RA offset times cos(dec) is the tangential displacement
    assert ra * 0.5 * ARCSEC_PER_RAD == pytest.approx(100.0, rel=1e-6)


def test_unit_vectors_epoch_and_dates():
    cat = small_catalog()
    u0 = cat.unit_vectors()
    np.testing.assert_allclose(u0, radec_to_unit(cat.ra, cat.dec), atol=0)
    u = cat.unit_vectors("2100-01-01T12:00:00")  # 36525 days = 100 Julian years
    sep = angular_separation(u, u0) * ARCSEC_PER_RAD
    np.testing.assert_allclose(sep, [100.0, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(cat.unit_vectors(2100.0), u, atol=1e-15)


def test_propagation_matches_erfa_pmsafe_with_zero_radial_velocity(hipparcos):
    erfa = pytest.importorskip("erfa")
    # Barnard's star: the largest proper motion in the sky (~10.4 arcsec/yr)
    i = hipparcos.lookup("HIP 87937")
    ra, dec = hipparcos.ra[i], hipparcos.dec[i]
    pma, pmd = hipparcos.pm_ra_cosdec[i], hipparcos.pm_dec[i]
    assert np.hypot(pma, pmd) * ARCSEC_PER_RAD > 10.0
    jd1 = 2451545.0 + (1991.25 - 2000.0) * 365.25
    jd2 = 2451545.0 + (2014.1 - 2000.0) * 365.25
    ra2, dec2, *_ = erfa.pmsafe(ra, dec, pma / np.cos(dec), pmd, 0.5490, 0.0, jd1, 0.0, jd2, 0.0)
    ours = hipparcos.unit_vectors(2014.1, indices=[i])[0]
    sep = angular_separation(ours, radec_to_unit(ra2, dec2)) * MAS_PER_RAD
    assert sep < 0.1  # mas, after 22.85 yr and ~240 arcsec of motion


# -------------------------------------------------------------------- aberration
def test_aberration_perpendicular_velocity_is_arcsin_beta():
    u = np.array([1.0, 0.0, 0.0])
    v = np.array([0.0, 30.0, 0.0])
    ua = aberrate(u, v)
    beta = 30.0 / SPEED_OF_LIGHT_KM_S
    shift = angular_separation(u, ua) * ARCSEC_PER_RAD
    assert shift == pytest.approx(np.arcsin(beta) * ARCSEC_PER_RAD, abs=1e-9)
    assert 20.4 < shift < 20.7  # ~v/c: 20.64 arcsec for 30 km/s
    assert ua[1] > 0 and ua[2] == 0  # displaced towards the velocity
    assert np.linalg.norm(ua) == pytest.approx(1.0, abs=1e-15)


def test_aberration_along_velocity_and_zero_velocity():
    u = radec_to_unit([0.3, 2.0], [0.1, -1.0])
    np.testing.assert_allclose(aberrate(u, [0.0, 0.0, 0.0]), u, atol=1e-16)
    v = 40.0 * u[0]
    assert angular_separation(aberrate(u[0], v), u[0]) < 1e-15


def test_aberration_general_angle_first_order():
    # classical first order: shift = beta * sin(angle between star and apex)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.array([12.0, -25.0, 7.0])
    beta = np.linalg.norm(v) / SPEED_OF_LIGHT_KM_S
    sin_angle = np.linalg.norm(np.cross(u, v / np.linalg.norm(v)), axis=1)
    shift = angular_separation(u, aberrate(u, v))
    np.testing.assert_allclose(shift, beta * sin_angle, atol=beta**2)


def test_aberration_matches_erfa_ab():
    erfa = pytest.importorskip("erfa")
    rng = np.random.default_rng(7)
    u = rng.normal(size=(50, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.array([-21.0, 18.5, 9.0])  # km/s
    b = v / SPEED_OF_LIGHT_KM_S
    ref = erfa.ab(u, b, 1e12, np.sqrt(1.0 - b @ b))  # far from the Sun: no deflection term
    np.testing.assert_allclose(angular_separation(aberrate(u, v), ref), 0.0, atol=1e-13)


def test_aberration_in_unit_vectors_and_faster_than_light():
    cat = small_catalog()
    v = [0.0, 0.0, 30.0]
    ua = cat.unit_vectors(velocity_km_s=v)
    np.testing.assert_allclose(ua, aberrate(cat.unit_vectors(), v), atol=0)
    with pytest.raises(InputError, match="slower than light"):
        cat.unit_vectors(velocity_km_s=[3e5, 0, 0])
    with pytest.raises(InputError, match="velocity_km_s"):
        cat.unit_vectors(velocity_km_s=[np.nan, 0, 0])


# --------------------------------------------------------------- catalog object
def test_catalog_is_read_only_and_normalises_ids():
    cat = small_catalog(ids=["s1", "S 02", "s_3"])
    assert cat.ids.tolist() == ["S 1", "S 2", "S 3"]
    assert len(cat) == 3
    with pytest.raises(ValueError):
        cat.ra[0] = 1.0
    with pytest.raises(AttributeError):
        cat.epoch = 1990.0


def test_lookup():
    cat = small_catalog()
    assert cat.lookup("s2") == 1
    np.testing.assert_array_equal(cat.lookup(["S 3", "S1"]), [2, 0])
    assert "s 3" in cat and "S 4" not in cat and "4" not in cat
    with pytest.raises(InputError, match=r"unknown star identifier 'S 4' \(item 1\).*'small'"):
        cat.lookup(["S 1", "S 4"])
    with pytest.raises(InputError, match="malformed star identifier '12'"):
        cat.lookup("12")


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(ids=["S 1", "S 1", "S 3"]), "'S 1' appears 2 times"),
        (dict(ra=[0.0, np.nan, 1.0]), "non-finite"),
        (dict(dec=[0.0, 2.0, 0.0]), "'S 2' has declination"),
        (dict(mag=[1.0, np.inf, 2.0]), "infinite"),
        (dict(pm_dec=[0.0, 0.0]), "shape"),
        (dict(ids=["S 1", "x", "S 3"]), "malformed"),
    ],
)
def test_catalog_validation(change, message):
    with pytest.raises(InputError, match=message):
        small_catalog(**change)


def test_cone_and_subset():
    cat = small_catalog()
    idx, sep = cat.cone([1.0, 0.0, 0.0], np.radians(1.0))
    assert idx.tolist() == [0] and sep[0] == pytest.approx(0.0)
    idx, sep = cat.cone(radec_to_unit(np.pi / 2, np.radians(50.0)), np.radians(90.0))
    assert idx.tolist() == [1, 0]  # nearest first
    np.testing.assert_allclose(sep[0], np.radians(10.0), atol=1e-12)
    # the epoch matters: S 1 moves 1 arcsec/yr north
    idx, _ = cat.cone(radec_to_unit(0.0, 100 * ARCSEC), 2 * ARCSEC, epoch=2100.0)
    assert idx.tolist() == [0]
    idx, _ = cat.cone(radec_to_unit(0.0, 100 * ARCSEC), 2 * ARCSEC)
    assert idx.tolist() == []
    # magnitude limit drops fainter stars and those without magnitude
    idx, _ = cat.cone([1.0, 0.0, 0.0], np.pi, mag_limit=1.5)
    assert idx.tolist() == [0]
    sub = cat.subset([2, 0])
    assert sub.ids.tolist() == ["S 3", "S 1"] and sub.epoch == 2000.0
    with pytest.raises(InputError):
        cat.cone([0.0, 0.0, 0.0], 0.1)
    with pytest.raises(InputError):
        cat.cone([1.0, 0.0, 0.0], -0.1)


def test_radec_round_trip():
    ra = np.array([0.0, 1.0, 3.0, 6.2])
    dec = np.array([0.0, -1.2, 0.5, 1.5])
    r2, d2 = unit_to_radec(radec_to_unit(ra, dec))
    np.testing.assert_allclose(r2, ra, atol=1e-15)
    np.testing.assert_allclose(d2, dec, atol=1e-15)
