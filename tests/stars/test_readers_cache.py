"""The parsed-catalog cache on disk (alignest.stars.readers, "Cache on disk").

Every test points ``ALIGNEST_CACHE_DIR`` at its own folder and goes around the
in-process ``lru_cache`` (``__wrapped__``), so that what it counts is the disk cache;
work is counted (calls of the parser), not timed.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from alignest.stars import readers
from alignest.stars.catalog import Catalog
from alignest.stars.lost_in_space import CACHE_ENV

#: as in tests/stars/conftest.py
BSC5_PATH = Path(__file__).resolve().parents[2] / ".." / "shared" / "catalogs" / "bsc5.dat"
FIELDS = ("ids", "ra", "dec", "mag", "pm_ra_cosdec", "pm_dec", "epoch", "name")
#: records of the synthetic hip2.dat (1.1 MB: above CACHE_MIN_BYTES)
HIP_RECORDS = 4000


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, str(folder))
    return folder / readers.CACHE_FOLDER


@pytest.fixture
def parses(monkeypatch):
    """The paths the three parsers were called with, in order."""
    calls: list[str] = []
    for name in ("_parse_hipparcos", "_parse_bsc5", "_parse_csv_catalog"):
        original = getattr(readers, name)

        def counted(path, _original=original):
            calls.append(path)
            return _original(path)

        monkeypatch.setattr(readers, name, counted)
    return calls


@pytest.fixture(scope="module")
def hip_lines() -> list[bytes]:
    with open(readers.hipparcos_path(), "rb") as fh:
        return [fh.readline() for _ in range(HIP_RECORDS)]


@pytest.fixture
def hip_file(tmp_path, hip_lines) -> Path:
    path = tmp_path / "hip2.dat"
    path.write_bytes(b"".join(hip_lines))
    assert path.stat().st_size >= readers.CACHE_MIN_BYTES
    return path


def read_hip(path) -> Catalog:
    """read_hipparcos without the in-process cache."""
    return readers._read_hipparcos_cached.__wrapped__(*readers._file_key(path))


def assert_same_catalog(a: Catalog, b: Catalog) -> None:
    """Every field equal bit for bit, same dtypes, arrays read-only as Catalog makes them."""
    for field in FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        if isinstance(y, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, field
            assert x.tobytes() == y.tobytes(), field  # NaN magnitudes included
            assert not x.flags.writeable, field
        else:
            assert type(x) is type(y) and x == y, field


def entry_of(cache_dir: Path) -> Path:
    (entry,) = cache_dir.glob("*.npz")
    return entry


# ------------------------------------------------------------------------------ hits
def test_bundled_hipparcos_hit_equals_fresh_parse(cache_dir, parses):
    bundled = readers.hipparcos_path()
    first = read_hip(bundled)
    assert len(parses) == 1
    entry = entry_of(cache_dir)
    assert entry.name.startswith("hipparcos-")
    second = read_hip(bundled)
    assert len(parses) == 1, "a cache hit must not parse hip2.dat"
    assert len(second) == 117955
    assert_same_catalog(second, first)  # first: the parser's own catalog (a miss)
    # the cached catalog works as a parsed one: its identifier index and lookups
    assert second.lookup("HIP 87937") == first.lookup("HIP 87937")
    assert "HIP 1" in second and second.subset([0, 1]).ids.tolist() == ["HIP 1", "HIP 2"]
    # a cache file of plain arrays: it loads without pickle
    with np.load(entry, allow_pickle=False) as npz:
        assert npz["ids"].dtype.kind == "U" and npz["ra"].dtype == np.float64


def test_cache_stores_every_catalog_field():
    """The cache file holds a Catalog's fields one by one: a new field must be cached too."""
    assert (tuple(f.name for f in dataclasses.fields(Catalog)) == FIELDS
            == readers._CACHE_ARRAYS + ("epoch", "name"))
    assert readers._CACHE_MEMBERS == set(FIELDS) | {"meta"}


@pytest.mark.slow  # two interpreters importing alignest.stars: 1.5-2 s of CPU
def test_second_process_does_not_parse(tmp_path, hip_file):
    """Two fresh interpreters: the first parses and writes the cache, the second only
    loads it (the parser is wrapped to report whether it ran)."""
    code = (
        "import sys\n"
        "from alignest.stars import readers\n"
        "ran = []\n"
        "parse = readers._parse_hipparcos\n"
        "readers._parse_hipparcos = lambda p: ran.append(p) or parse(p)\n"
        "cat = readers.read_hipparcos(sys.argv[1])\n"
        "print(len(ran), len(cat), cat.ids[-1])\n"
    )
    env = dict(os.environ, **{CACHE_ENV: str(tmp_path / "cache")})
    repo = Path(readers.__file__).resolve().parents[2]
    outs = [subprocess.run([sys.executable, "-c", code, str(hip_file)], env=env, cwd=repo,
                           capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]
    last = readers._parse_hipparcos(str(hip_file.resolve())).ids[-1]
    assert outs == [["1", str(HIP_RECORDS), *last.split()], ["0", str(HIP_RECORDS), *last.split()]]


# --------------------------------------------------------------------- invalidation
def test_changed_source_is_not_served_from_the_old_cache(cache_dir, parses, hip_file,
                                                         hip_lines):
    first = read_hip(hip_file)
    entry = entry_of(cache_dir)
    # same size, other contents: Hp of the first star 9.2... -> 1.0000
    line = hip_lines[0]
    changed = line[:129] + b" 1.0000" + line[136:]
    assert len(changed) == len(line) and changed != line
    hip_file.write_bytes(b"".join([changed, *hip_lines[1:]]))
    st = hip_file.stat()
    os.utime(hip_file, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a later mtime
    second = read_hip(hip_file)
    assert len(parses) == 2 and second.mag[0] == 1.0 and first.mag[0] != 1.0
    assert_same_catalog(read_hip(hip_file), second)  # the new contents cached
    assert len(parses) == 2 and entry_of(cache_dir) == entry  # replaced, not added
    # another size
    hip_file.write_bytes(b"".join(hip_lines[:-1]))
    assert len(read_hip(hip_file)) == HIP_RECORDS - 1 and len(parses) == 3


def test_edited_source_with_its_old_mtime_is_not_served(cache_dir, parses, hip_file,
                                                       hip_lines):
    """Review 5, #3: same size, and the modification time put back (``touch -r``, ``cp
    -p``, ``rsync -a``, ``tar x``): the status-change time still tells the edit."""
    first = read_hip(hip_file)
    st = hip_file.stat()
    line = hip_lines[0]
    changed = line[:129] + b" 1.0000" + line[136:]
    hip_file.write_bytes(b"".join([changed, *hip_lines[1:]]))
    os.utime(hip_file, ns=(st.st_atime_ns, st.st_mtime_ns))  # the old mtime again
    assert (hip_file.stat().st_mtime_ns, hip_file.stat().st_size) == (st.st_mtime_ns,
                                                                      st.st_size)
    second = read_hip(hip_file)
    assert len(parses) == 2 and second.mag[0] == 1.0 and first.mag[0] != 1.0


def test_changed_parser_is_not_served_from_the_old_cache(cache_dir, parses, hip_file,
                                                         monkeypatch):
    read_hip(hip_file)
    monkeypatch.setattr(readers, "_reader_digest", lambda: "another parser")
    read_hip(hip_file)
    assert len(parses) == 2


def _truncate(entry: Path) -> None:
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])


def _flip_a_byte_of_ra(entry: Path) -> None:
    """One bit in the middle of the ra array's data flipped: the file is still a
    readable zip of well-formed arrays, only its CRC-32 tells."""
    with zipfile.ZipFile(entry) as z:
        info = z.getinfo("ra.npy")
    data = bytearray(entry.read_bytes())
    h = info.header_offset  # local file header: 30 bytes, the name, the extra field
    start = h + 30 + int.from_bytes(data[h + 26:h + 28], "little") + int.from_bytes(
        data[h + 28:h + 30], "little")
    data[start + info.compress_size // 2] ^= 0x01
    entry.write_bytes(bytes(data))


def _garbage(entry: Path) -> None:
    entry.write_bytes(b"not a zip file at all\n" * 100)


def _empty(entry: Path) -> None:
    entry.write_bytes(b"")


def _rewrite(entry: Path, **replace) -> None:
    with np.load(entry, allow_pickle=False) as npz:
        members = {k: npz[k] for k in npz.files}
    members.update(replace)
    with open(entry, "wb") as fh:
        np.savez(fh, **members)


def _ra_float32(entry: Path) -> None:
    with np.load(entry) as npz:
        ra = npz["ra"]
    _rewrite(entry, ra=ra.astype(np.float32))


def _short_dec(entry: Path) -> None:
    with np.load(entry) as npz:
        dec = npz["dec"]
    _rewrite(entry, dec=dec[:-1])


def _nan_ra(entry: Path) -> None:
    with np.load(entry) as npz:
        ra = npz["ra"]
    ra[3] = np.nan
    _rewrite(entry, ra=ra)


def _duplicate_id(entry: Path) -> None:
    """Well-formed arrays whose identifiers are not unique (the Catalog refuses them)."""
    with np.load(entry) as npz:
        ids = npz["ids"]
    ids[1] = ids[0]
    _rewrite(entry, ids=ids)


def _infinite_mag(entry: Path) -> None:
    with np.load(entry) as npz:
        mag = npz["mag"]
    mag[5] = np.inf
    _rewrite(entry, mag=mag)


def _dec_beyond_the_pole(entry: Path) -> None:
    with np.load(entry) as npz:
        dec = npz["dec"]
    dec[7] = 2.0
    _rewrite(entry, dec=dec)


def _nan_epoch(entry: Path) -> None:
    _rewrite(entry, epoch=np.float64(np.nan))


def _other_format(entry: Path) -> None:
    import json

    with np.load(entry) as npz:
        meta = json.loads(str(npz["meta"]))
    meta["format"] = readers.CACHE_FORMAT + 1
    _rewrite(entry, meta=np.array(json.dumps(meta)))


def _missing_member(entry: Path) -> None:
    with np.load(entry) as npz:
        members = {k: npz[k] for k in npz.files if k != "pm_dec"}
    with open(entry, "wb") as fh:
        np.savez(fh, **members)


def _pickled_ids(entry: Path) -> None:
    with np.load(entry) as npz:
        ids = npz["ids"]
    _rewrite(entry, ids=ids.astype(object))


@pytest.mark.parametrize("damage", [_truncate, _flip_a_byte_of_ra, _garbage, _empty,
                                    _ra_float32, _short_dec, _nan_ra, _duplicate_id,
                                    _infinite_mag, _dec_beyond_the_pole, _nan_epoch,
                                    _other_format, _missing_member, _pickled_ids])
def test_damaged_cache_file_is_ignored_and_rebuilt(cache_dir, parses, hip_file, damage,
                                                   caplog):
    fresh = read_hip(hip_file)
    entry = entry_of(cache_dir)
    damage(entry)
    with caplog.at_level(logging.DEBUG, logger=readers.__name__):
        again = read_hip(hip_file)
    assert len(parses) == 2, "a damaged cache file must not be served"
    assert_same_catalog(again, fresh)
    assert all(r.levelno == logging.DEBUG for r in caplog.records)
    # rebuilt: the next read is a hit again
    assert_same_catalog(read_hip(hip_file), fresh)
    assert len(parses) == 2


# ----------------------------------------------------------------- where it can't go
def test_unwritable_cache_directory_still_reads(tmp_path, monkeypatch, parses, hip_file,
                                                caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(CACHE_ENV, str(blocker / "cache"))
    with caplog.at_level(logging.DEBUG, logger=readers.__name__):
        a = read_hip(hip_file)
        b = read_hip(hip_file)
    assert len(a) == HIP_RECORDS and len(parses) == 2
    assert_same_catalog(b, a)
    assert caplog.records and all(r.levelno == logging.DEBUG for r in caplog.records)
    assert blocker.read_text() == "not a folder"


def test_cache_folder_is_the_lost_in_space_cache_directory(cache_dir):
    from alignest.stars.lost_in_space import cache_directory

    assert readers.catalog_cache_directory() == cache_directory() / "catalogs" == cache_dir


def test_small_files_are_not_cached(cache_dir, parses, tmp_path, hip_lines):
    path = tmp_path / "small.dat"
    path.write_bytes(b"".join(hip_lines[:10]))
    read_hip(path)
    read_hip(path)
    assert len(parses) == 2 and not cache_dir.exists()


def test_a_bad_file_is_reported_and_not_cached(cache_dir, hip_file, hip_lines):
    from alignest.errors import InputError

    hip_file.write_bytes(b"".join([*hip_lines[:-1], b"x" * 276 + b"\n"]))
    for _ in range(2):
        with pytest.raises(InputError, match=f"line {HIP_RECORDS}: byte 7 should be a blank"):
            read_hip(hip_file)
    assert not list(cache_dir.glob("*.npz"))


def test_cache_keeps_the_most_recently_used(cache_dir, parses, tmp_path, hip_lines,
                                            monkeypatch):
    monkeypatch.setattr(readers, "CACHE_MAX_ENTRIES", 2)
    paths = []
    for k in range(3):
        p = tmp_path / f"hip{k}.dat"
        p.write_bytes(b"".join(hip_lines[k:]))
        paths.append(p)
    read_hip(paths[0])
    read_hip(paths[1])
    read_hip(paths[0])  # a hit: paths[0] is now the more recently used
    os.utime(entry_for(cache_dir, paths[1]), ns=(1, 1))  # (mtime resolution)
    read_hip(paths[2])
    assert len(parses) == 3
    names = sorted(p.name for p in cache_dir.iterdir())
    assert names == sorted(entry_for(cache_dir, p).name for p in (paths[0], paths[2]))
    read_hip(paths[0])
    assert len(parses) == 3


def entry_for(cache_dir: Path, source: Path) -> Path:
    import hashlib

    key = hashlib.sha256(str(source.resolve()).encode()).hexdigest()[:16]
    return cache_dir / f"hipparcos-{key}.npz"


# -------------------------------------------------------------------------- BSC5, CSV
def test_csv_catalog_through_the_cache(cache_dir, parses, tmp_path):
    rows = 25000
    i = np.arange(rows)
    lines = [f"S {k},{(k * 0.015) % 360:.6f},{(k % 1790) / 10 - 89.4:.4f},"
             f"{'' if k % 7 == 0 else f'{5 + (k % 50) / 10:.2f}'},{k % 13 - 6},{k % 5},J2010.0"
             for k in i]
    path = tmp_path / "big.csv"
    path.write_text("id,ra_deg,dec_deg,mag,pm_ra_mas_yr,pm_dec_mas_yr,epoch\n"
                    + "\n".join(lines) + "\n")
    assert path.stat().st_size >= readers.CACHE_MIN_BYTES
    key = readers._file_key(path)
    fresh = readers._read_csv_cached.__wrapped__(*key)
    hit = readers._read_csv_cached.__wrapped__(*key)
    assert len(parses) == 1 and entry_of(cache_dir).name.startswith("csv-")
    assert_same_catalog(hit, fresh)
    assert hit.name == "big" and hit.epoch == 2010.0 and np.isnan(hit.mag[0])


def test_bsc5_through_the_cache(cache_dir, parses):
    if not BSC5_PATH.is_file():
        pytest.skip(f"reference catalog {BSC5_PATH} not present (it is not shipped in the repo)")
    key = readers._file_key(BSC5_PATH)
    fresh = readers._read_bsc5_cached.__wrapped__(*key)
    hit = readers._read_bsc5_cached.__wrapped__(*key)
    assert len(parses) == 1 and entry_of(cache_dir).name.startswith("bsc5-")
    assert_same_catalog(hit, fresh)
