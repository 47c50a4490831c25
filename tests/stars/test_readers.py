"""Catalog readers: Hipparcos hip2.dat, BSC5 fixed width, CSV; load_catalog specs."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.stars import readers
from alignest.stars.catalog import ARCSEC_PER_RAD, MAS_PER_RAD, Catalog, angular_separation
from alignest.stars.identify import cross_match
from alignest.stars.readers import (
    _file_key,
    catalog_spec_path,
    hipparcos_path,
    load_catalog,
    read_bsc5,
    read_csv_catalog,
    read_hipparcos,
    split_catalog_spec,
)

ARCSEC = 1.0 / ARCSEC_PER_RAD


def loc(path: Path, line: int) -> str:
    """Regex matching the 'file, line N' part of an error message."""
    return re.escape(f"{path}, line {line}")


# ------------------------------------------------------------------------ Hipparcos
def test_hipparcos_shape_epoch_and_units(hipparcos):
    assert len(hipparcos) == 117955
    assert hipparcos.epoch == 1991.25
    assert hipparcos.name == "hipparcos"
    assert hipparcos.ids[0] == "HIP 1" and hipparcos.ids[-1] == "HIP 120404"
    assert np.all((hipparcos.ra >= 0) & (hipparcos.ra < 2 * np.pi))
    assert np.all(np.abs(hipparcos.dec) <= np.pi / 2)
    # Hp magnitudes span about -1.1 (Sirius) to ~14.5
    assert -1.2 < np.nanmin(hipparcos.mag) < -1.0 and 13 < np.nanmax(hipparcos.mag) < 15
    # proper motions in rad/yr: Barnard's star ~10.4 arcsec/yr is the largest
    total = np.hypot(hipparcos.pm_ra_cosdec, hipparcos.pm_dec) * ARCSEC_PER_RAD
    assert hipparcos.ids[np.argmax(total)] == "HIP 87937"
    assert 10.2 < total.max() < 10.5


def _python_work(fn, *args, lines_in: str):
    """``fn(*args)``, the number of Python function calls it made, and the number of
    lines it ran in the source file ``lines_in``."""
    calls = lines = 0

    def local(frame, event, arg):
        nonlocal lines
        if event == "line":
            lines += 1
        return local

    def on_call(frame, event, arg):
        nonlocal calls
        calls += 1
        return local if frame.f_code.co_filename == lines_in else None

    before = sys.gettrace()
    sys.settrace(on_call)
    try:
        result = fn(*args)
    finally:
        sys.settrace(before)
    return result, calls, lines


def test_hipparcos_reads_fast_uncached():
    """The parser (without the disk cache, test_readers_cache.py) reads hip2.dat with
    whole-array operations: it runs no Python per record, and the whole read (the
    Catalog's identifier normalisation included) a few Python calls per record. Work
    counted, not timed (timings flake under load)."""
    path, _, _ = _file_key(hipparcos_path())
    cat, calls, lines = _python_work(readers._parse_hipparcos, path,
                                     lines_in=readers.__file__)
    assert len(cat) == 117955
    assert lines < 1000, f"the reader ran {lines} lines of readers.py for 117955 records"
    assert calls < 10 * len(cat), f"{calls / len(cat):.1f} Python calls per record"
    assert read_hipparcos() is read_hipparcos()  # cached in-process


def test_hipparcos_against_bsc5_bright_stars(hipparcos, bsc5):
    """Independent check of both readers and of propagation 1991.25 -> 2000.0."""
    bright = np.flatnonzero(bsc5.mag <= 3.5)
    match = cross_match(bsc5, hipparcos, 10 * ARCSEC, epoch=2000.0, source_indices=bright)
    sep = match.separation_arcsec[match.matched]
    # a few close doubles listed as two HR stars but one HIP entry stay unmatched
    assert match.matched.mean() > 0.97
    assert np.median(sep) < 0.6
    assert np.percentile(sep, 95) < 1.5
    # BSC magnitudes (V) and Hipparcos Hp agree roughly for matched bright stars
    m = match.matched
    dm = bsc5.mag[match.source_index[m]] - hipparcos.mag[match.target_index[m]]
    assert np.median(np.abs(dm)) < 0.15


def test_propagation_on_real_stars(hipparcos, bsc5):
    # Arcturus moves 2.3 arcsec/yr: 19.5 arcsec between 1991.25 and 2000.0
    u_bsc = bsc5.unit_vectors(indices=[bsc5.lookup("HR 5340")])[0]
    i = hipparcos.lookup("HIP 69673")
    at_1991 = angular_separation(u_bsc, hipparcos.unit_vectors(indices=[i])[0]) * ARCSEC_PER_RAD
    at_2000 = angular_separation(u_bsc, hipparcos.unit_vectors(2000.0, indices=[i])[0])
    assert at_1991 > 15.0
    assert at_2000 * ARCSEC_PER_RAD < 1.0


def test_bsc5_alphard_negative_declination(bsc5):
    i = bsc5.lookup("HR 3748")  # Alphard, -08 39 31 in bytes 84-90
    assert np.degrees(bsc5.dec[i]) == pytest.approx(-(8 + 39 / 60 + 31 / 3600), abs=1e-9)
    assert np.degrees(bsc5.dec[i]) == pytest.approx(-8.6587, abs=1e-4)  # not -7.34
    assert np.degrees(bsc5.ra[i]) == pytest.approx(15 * (9 + 27 / 60 + 35.2 / 3600), abs=1e-9)
    # HR 2: sign '-' with 00 degrees (-00 30 11)
    assert np.degrees(bsc5.dec[bsc5.lookup("HR 2")]) == pytest.approx(-(30 / 60 + 11 / 3600))


def test_bsc5_pm_ra_includes_cos_dec(hipparcos, bsc5):
    """BSC5 pmRA is mu_alpha*cos(dec), like Hipparcos pmRA: compare at high declination."""
    polar = np.flatnonzero(np.abs(bsc5.dec) > np.radians(70))
    match = cross_match(bsc5, hipparcos, 5 * ARCSEC, source_indices=polar)
    m = match.matched
    src, tgt = match.source_index[m], match.target_index[m]
    fast = np.abs(hipparcos.pm_ra_cosdec[tgt]) * MAS_PER_RAD > 50
    b = bsc5.pm_ra_cosdec[src][fast] * MAS_PER_RAD
    h = hipparcos.pm_ra_cosdec[tgt][fast] * MAS_PER_RAD
    cosd = np.cos(bsc5.dec[src][fast])
    assert fast.sum() > 50
    assert np.median(np.abs(b - h)) < 10.0  # mas/yr
    assert np.median(np.abs(b - h / cosd)) > 100.0  # the other convention is far off


def bsc_line(hr: int, ra: str = "092735.2", dec: str = "-083931", vmag: str = " 1.98",
             pm: str = "-0.014+0.033") -> str:
    """A synthetic BSC5 record: fields at their 1-based byte positions."""
    line = [" "] * 197
    def put(first: int, text: str):
        line[first - 1:first - 1 + len(text)] = list(text)
    put(1, f"{hr:4d}")
    put(5, "Test Star ")
    put(76, ra)
    put(84, dec)
    put(103, vmag)
    put(149, pm)
    return "".join(line).rstrip()


def test_bsc5_synthetic_file(tmp_path):
    path = tmp_path / "mini_bsc5.dat"
    rows = [
        bsc_line(1, "000001.1", "+444022", " 6.70", "-0.012-0.018"),
        bsc_line(92, " " * 8, " " * 7, "     ", " " * 12),  # no position: skipped
        bsc_line(3748),
        bsc_line(5, "010203.0", "-000015", "     ", "            "),  # blank V and pm
    ]
    path.write_text("\n".join(rows) + "\n")
    cat = read_bsc5(path)
    assert cat.ids.tolist() == ["HR 1", "HR 3748", "HR 5"]
    assert cat.epoch == 2000.0 and cat.name == "bsc5"
    np.testing.assert_allclose(np.degrees(cat.dec), [44 + 40 / 60 + 22 / 3600,
                                                     -(8 + 39 / 60 + 31 / 3600), -15 / 3600])
    assert np.isnan(cat.mag[2]) and cat.pm_ra_cosdec[2] == 0 and cat.pm_dec[2] == 0
    np.testing.assert_allclose(cat.pm_dec[:2] / ARCSEC, [-0.018, 0.033])


@pytest.mark.parametrize(
    "bad, message",
    [
        (bsc_line(7, ra="09x735.2"), r"RA minutes \(bytes 78-79\)"),
        (bsc_line(7, dec="*083931"), r"declination sign \(byte 84\)"),
        (bsc_line(7, dec="-0839x1"), r"Dec arcseconds \(bytes 89-90\)"),
        (bsc_line(7, dec="-086131"), "declination '-086131' out of range"),
        (bsc_line(7, ra="250000.0"), "right ascension"),
        (bsc_line(7, vmag=" 1.9x"), r"V magnitude \(bytes 103-107\)"),
        (bsc_line(7, pm="-0.0x4+0.033"), r"pmRA \(bytes 149-154\)"),
        ("  x7" + bsc_line(7)[4:], r"HR number \(bytes 1-4\)"),
        (bsc_line(3748), "HR 3748 already given on line 1"),
    ],
)
def test_bsc5_errors_name_file_and_line(tmp_path, bad, message):
    path = tmp_path / "bad_bsc5.dat"
    path.write_text(bsc_line(3748) + "\n" + bsc_line(1) + "\n" + bad + "\n")
    with pytest.raises(InputError, match=loc(path, 3) + ".*" + message):
        read_bsc5(path)


def test_hipparcos_errors_name_file_and_line(tmp_path):
    lines = hipparcos_path().read_text().splitlines()[:3]
    good = tmp_path / "hip_good.dat"
    good.write_text("\n".join(lines) + "\n")
    cat = read_hipparcos(good)
    assert cat.ids.tolist() == ["HIP 1", "HIP 2", "HIP 3"]
    assert cat.ra[0] == 0.0000159148 and cat.dec[1] == -0.3403189126
    assert cat.pm_dec[1] * MAS_PER_RAD == pytest.approx(-1.31, abs=1e-12)
    assert cat.pm_ra_cosdec[1] * MAS_PER_RAD == pytest.approx(182.88, abs=1e-12)
    assert cat.mag.tolist() == [9.2043, 9.4017, 6.6081]

    short = tmp_path / "hip_short.dat"
    short.write_text("\n".join([lines[0], lines[1][:200], lines[2]]) + "\n")
    with pytest.raises(InputError, match=loc(short, 2) + ".*276 characters, got 200"):
        read_hipparcos(short)

    bad = tmp_path / "hip_bad.dat"
    broken = lines[2][:31] + "x" + lines[2][32:]  # inside DErad (bytes 30-42)
    bad.write_text("\n".join([lines[0], lines[1], broken]) + "\n")
    with pytest.raises(InputError, match=loc(bad, 3) + ".*DErad"):
        read_hipparcos(bad)

    shifted = tmp_path / "hip_shifted.dat"
    moved = lines[1][1:] + " "  # one column to the left: separator at byte 15 no longer blank
    shifted.write_text("\n".join([lines[0], moved, lines[2]]) + "\n")
    with pytest.raises(InputError, match=loc(shifted, 2) + ".*blank separator"):
        read_hipparcos(shifted)


# ------------------------------------------------------------------------------ CSV
def test_csv_catalog(tmp_path):
    path = tmp_path / "mycat.csv"
    path.write_text(
        "# my stars\n"
        "ID, RA_deg, dec_deg, mag, pm_ra_mas_yr, pm_dec_mas_yr, epoch, comment\n"
        "S 1, 10.0, -20.5, 3.1, 100, -50, J2015.5, first\n"
        "\n"
        "s2, 350.0, 89.0, , , , 2015.5, no magnitude\n"
    )
    cat = read_csv_catalog(path)
    assert cat.ids.tolist() == ["S 1", "S 2"] and cat.name == "mycat" and cat.epoch == 2015.5
    np.testing.assert_allclose(np.degrees(cat.ra), [10.0, 350.0])
    np.testing.assert_allclose(np.degrees(cat.dec), [-20.5, 89.0])
    assert cat.mag[0] == 3.1 and np.isnan(cat.mag[1])
    np.testing.assert_allclose(cat.pm_ra_cosdec * MAS_PER_RAD, [100.0, 0.0])
    np.testing.assert_allclose(cat.pm_dec * MAS_PER_RAD, [-50.0, 0.0])
    assert load_catalog(f"csv:{path}") is cat

    minimal = tmp_path / "minimal.csv"
    minimal.write_text("id,ra_deg,dec_deg,mag\nHIP 7,1,2,3\n")
    cat = read_csv_catalog(minimal)
    assert cat.epoch == 2000.0 and cat.pm_dec[0] == 0.0


@pytest.mark.parametrize(
    "body, line, message",
    [
        ("id,ra_deg,mag\nS 1,1,2\n", 1, "missing required column.*dec_deg"),
        ("id,ra_deg,dec_deg,mag\nS 1,1,2,3\nS 2,x,2,3\n", 3, "ra_deg is not a number: 'x'"),
        ("id,ra_deg,dec_deg,mag\nS 1,1,nan,3\n", 2, "dec_deg must be finite"),
        ("id,ra_deg,dec_deg,mag\nS 1,1,95,3\n", 2, r"dec_deg must be in \[-90, 90\]"),
        ("id,ra_deg,dec_deg,mag\nS 1,360,5,3\n", 2, r"ra_deg must be in \[0, 360\)"),
        ("id,ra_deg,dec_deg,mag\n#\n1234,1,2,3\n", 3, "malformed star identifier '1234'"),
        ("id,ra_deg,dec_deg,mag\nS 1,1,2,3\ns1,1,2,3\n", 3, "'S 1' already given on line 2"),
        ("id,ra_deg,dec_deg,mag\nS 1,1,2\n", 2, "expected 4 fields"),
        ("id,ra_deg,dec_deg,mag,epoch\nS 1,1,2,3,2000\nS 2,1,2,3,2001\n", 3, "one epoch"),
        ("id,ra_deg,dec_deg,mag,pm_dec_mas_yr\nS 1,1,2,3,fast\n", 2, "pm_dec_mas_yr"),
        ("id,ID,ra_deg,dec_deg,mag\n", 1, "repeated"),
    ],
)
def test_csv_catalog_errors(tmp_path, body, line, message):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(InputError, match=loc(path, line) + ".*" + message):
        read_csv_catalog(path)


def test_csv_catalog_reread_after_change(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("id,ra_deg,dec_deg,mag\nS 1,1,2,3\n")
    assert len(read_csv_catalog(path)) == 1
    path.write_text("id,ra_deg,dec_deg,mag\nS 1,1,2,3\nS 2,4,5,6\n")
    assert len(read_csv_catalog(path)) == 2


# ---------------------------------------------------------------------- load_catalog
def test_load_catalog_specs(tmp_path, hipparcos):
    assert load_catalog() is hipparcos
    assert load_catalog(" HIPPARCOS ") is hipparcos
    assert load_catalog(hipparcos) is hipparcos
    path = tmp_path / "one.dat"
    path.write_text(bsc_line(3748) + "\n")
    assert load_catalog(f"bsc5:{path}").ids.tolist() == ["HR 3748"]
    with pytest.raises(InputError, match="unknown catalog spec 'tycho'"):
        load_catalog("tycho")
    with pytest.raises(InputError, match="needs a path"):
        load_catalog("bsc5")
    with pytest.raises(InputError, match="cannot read catalog file .*missing.csv"):
        load_catalog(f"csv:{tmp_path / 'missing.csv'}")
    assert isinstance(load_catalog(f"hipparcos:{hipparcos_path()}"), Catalog)


def test_catalog_spec_path(tmp_path, hipparcos):
    """The one parser of a spec's path: the commands' inputs and load_catalog agree."""
    assert split_catalog_spec(" CSV : a b.csv ") == ("csv", "a b.csv")
    assert split_catalog_spec("hipparcos") == ("hipparcos", "")
    assert catalog_spec_path(" csv: a b.csv ") == Path("a b.csv")
    assert catalog_spec_path("BSC5:x:y.dat") == Path("x:y.dat")
    assert catalog_spec_path(f"hipparcos:{hipparcos_path()}") == hipparcos_path()
    for none in ("hipparcos", " hipparcos: ", "csv:", "bsc5", "tycho:t.dat", "", None,
                 hipparcos):
        assert catalog_spec_path(none) is None, none
    # a path with a colon and blanks reaches the reader as the helper gives it
    path = tmp_path / "a: b.dat"
    path.write_text(bsc_line(3748) + "\n")
    assert catalog_spec_path(f"bsc5: {path} ") == path
    assert load_catalog(f"bsc5: {path} ").ids.tolist() == ["HR 3748"]
