"""Lost-in-space identification through tetra3rs (alignest.stars.lost_in_space).

The databases are built once per test session in a temporary cache directory
(``ALIGNEST_CACHE_DIR``), with magnitude limits that keep each build to a few
seconds. Star lists with known truth come from ``alignest simulate-starlist``
(scenarios/star_tracker/example.toml); the real images are the eight ESA
star-camera TIFFs of ../shared/data/esa_tetra3 (skipped where absent), their
centroids from ``alignest extract`` (run once per session).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from alignest.cli import main
from alignest.errors import AlignestError, InputError
from alignest.stars import Catalog, StarList, read_starlist
from alignest.stars import lost_in_space as lis

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "scenarios" / "star_tracker" / "example.toml"
ESA = (REPO / ".." / "shared" / "data" / "esa_tetra3").resolve()
ESA_FOV = 11.4
ESA_EPOCH = "2019-07-29"
SIM_EPOCH = "2025-01-01"
#: magnitude limits of the test databases (enough stars per field, cheap builds)
SIM_MAG = 7.0
ESA_MAG = 8.0


@pytest.fixture(scope="module", autouse=True)
def cache(tmp_path_factory):
    """One cache directory for the whole session (both lost-in-space test modules)."""
    path = tmp_path_factory.getbasetemp() / "alignest-cache"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(lis.CACHE_ENV, str(path))
        yield path


def small_distortion_example(d: Path) -> Path:
    """The example star tracker with its cubic distortion cut from 5.9 px to 0.18 px at
    the corners: tetra3rs solves a pinhole camera, and the example's barrel distortion
    would shrink its field (focal length 0.2 % short); these tests check identification
    and conventions, not distortion."""
    p = d / "example_small_distortion.toml"
    p.write_text(EXAMPLE.read_text().replace("= -6.6e-2", "= -2.0e-3"))
    return p


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """The example star tracker: star list (truth), attitudes and truth file."""
    d = tmp_path_factory.mktemp("lis-sim")
    sl, att = d / "st.csv", d / "st_att.csv"
    assert main(["simulate-starlist", str(small_distortion_example(d)), "--out", str(sl),
                 "--attitude-out", str(att)]) == 0
    truth = json.loads((d / "st.truth.json").read_text())
    return read_starlist(sl), truth, d


@pytest.fixture(scope="module")
def sim_db(cache):
    return lis.open_database("hipparcos", min_fov_deg=18.0, max_fov_deg=22.0,
                             epoch=SIM_EPOCH, mag_limit=SIM_MAG, notify=None)


def blank(starlist: StarList) -> StarList:
    return starlist.with_stars([""] * len(starlist))


def _angle_arcsec(a, b) -> float:
    from alignest.geometry.rotations import rotation_vector_from_matrix

    v = rotation_vector_from_matrix(np.asarray(a) @ np.asarray(b).T)
    return math.degrees(float(np.linalg.norm(v))) * 3600.0


# ----------------------------------------------------------------------- conventions
def test_tetra3rs_centroid_origin_is_the_image_centre_of_pixel_centres():
    """A star rendered at 0-based pixel centre (x, y) comes back at (x-(W-1)/2, y-(H-1)/2):
    the offset this module subtracts."""
    tetra3rs = pytest.importorskip("tetra3rs")
    w, h = 64, 48
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    img = 100.0 + np.random.default_rng(1).normal(0.0, 1.0, (h, w))
    stars = [(20.0, 10.0), (40.3, 30.7)]
    for x0, y0 in stars:
        img += 2000.0 * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * 1.2 ** 2))
    got = tetra3rs.extract_centroids(img.astype(np.float32), local_bg_block_size=None)
    found = sorted((c.x + (w - 1) / 2, c.y + (h - 1) / 2) for c in got.centroids)
    assert len(found) == 2
    for (x, y), (x0, y0) in zip(found, sorted(stars), strict=True):
        assert abs(x - x0) < 0.02 and abs(y - y0) < 0.02


def test_pointing_angles_of_a_known_attitude():
    # boresight RA 0, Dec 0; image down (+y) towards the South pole, so North is up and,
    # for a sky seen from inside the sphere, East to the left: x = y cross z points West
    z = np.array([1.0, 0.0, 0.0])
    y = np.array([0.0, 0.0, -1.0])
    att = np.array([np.cross(y, z), y, z])
    assert np.linalg.det(att) == pytest.approx(1.0)
    ra, dec, roll = lis.pointing_angles(att)
    assert (ra, dec) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert abs(roll) == pytest.approx(180.0)
    # +y towards East: position angle 90 degrees
    y = np.array([0.0, 1.0, 0.0])
    ra, dec, roll = lis.pointing_angles(np.array([np.cross(y, z), y, z]))
    assert roll == pytest.approx(90.0)


def test_sim_attitude_focal_centre_and_angles_match_truth_and_tetra3rs(sim, sim_db):
    """The attitude is the true one (inertial -> x right, y down, z boresight), not its
    transpose and not the a priori one; ra/dec/roll agree with tetra3rs's own."""
    starlist, truth, _ = sim
    res = lis.identify_lost_in_space(blank(starlist), fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    assert len(res.solved) == 30
    focal_true, centre_true = truth["focal_px"], tuple(truth["centre_px"])
    for f, t in zip(res.frames, truth["frames"], strict=True):
        assert f.frame == t["frame"] and f.centre == centre_true
        assert _angle_arcsec(f.attitude, t["matrix"]) < 10.0  # measured 1-3 arcsec
        # the a priori attitude differs by the true alignment correction (~200 arcsec)
        assert _angle_arcsec(f.attitude, t["apriori_matrix"]) > 150.0
        assert f.focal_px == pytest.approx(focal_true, rel=5e-4)
        assert f.fov_deg == pytest.approx(2 * math.degrees(math.atan(1024 / f.focal_px)))
        assert f.rms_px < 0.5
    # tetra3rs's own ra/dec/roll of one frame
    rows = np.flatnonzero(starlist.frame == 0)
    mag = starlist.extra["mag"][rows].astype(float)
    cents = np.column_stack([starlist.x[rows] - 1023.5, starlist.y[rows] - 1023.5,
                             10 ** (-0.4 * mag)])
    raw = sim_db.solver.solve_from_centroids(cents, fov_estimate_deg=20.0, image_width=2048,
                                             image_height=2048, fov_max_error_deg=2.0)
    mine = lis.pointing_angles(raw.rotation_matrix_icrs_to_camera)
    # tetra3rs rounds somewhere: its dec_deg differs from its own matrix by ~4 mas
    assert mine == pytest.approx((raw.ra_deg, raw.dec_deg, raw.roll_deg), abs=1e-5)
    # alignest refines tetra3rs's attitude on the identified stars (arcseconds)
    f0 = res.frames[0]
    assert _angle_arcsec(f0.attitude, raw.rotation_matrix_icrs_to_camera) < 10.0
    assert (f0.ra_deg, f0.dec_deg, f0.roll_deg) == pytest.approx(mine, abs=3e-3)


def test_every_sim_identification_is_right(sim, sim_db):
    starlist, _, _ = sim
    res = lis.identify_lost_in_space(blank(starlist), fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    got = res.starlist
    ok = got.identified
    assert ok.sum() >= 0.9 * len(got)
    assert np.array_equal(got.star[ok], starlist.star[ok])
    assert sum(f.matches for f in res.frames) == ok.sum()
    # identifiers are HIP numbers; x, y, sigma, frame and the extra columns are kept
    assert all(s.startswith("HIP ") for s in got.star[ok])
    assert np.array_equal(got.x, starlist.x) and np.array_equal(got.sigma, starlist.sigma)
    assert np.array_equal(got.extra["mag"], starlist.extra["mag"])
    obj = res.to_json()
    assert [set(f) >= {"frame", "solved", "matches", "ra_deg", "dec_deg", "roll_deg",
                       "fov_deg", "probability", "reason"} for f in obj["frames"]] == [True] * 30
    assert all(f["probability"] <= lis.DEFAULT_MAX_FALSE_POSITIVE for f in obj["frames"])
    json.dumps(obj)


def test_identification_without_magnitudes_takes_list_order(sim, sim_db):
    starlist, _, _ = sim
    plain = StarList(x=starlist.x, y=starlist.y, frame=starlist.frame)
    res = lis.identify_lost_in_space(plain, fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    ok = res.starlist.identified
    assert len(res.solved) == 30
    assert np.array_equal(res.starlist.star[ok], starlist.star[ok])


# --------------------------------------------------------------------- never wrong
def test_sparse_frame_needs_the_probability_threshold(sim, sim_db):
    """Five stars: tetra3rs's best match has a false-positive probability of about 3e-6,
    above the default 1e-9, so the frame is refused; a looser threshold accepts it, and
    then the identification is right."""
    starlist, _, _ = sim
    rows = np.flatnonzero(starlist.frame == 0)
    five = rows[np.argsort(starlist.extra["mag"][rows].astype(float))[:5]]
    sub = blank(starlist.subset(five))
    res = lis.identify_lost_in_space(sub, fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    (f,) = res.frames
    assert not f.solved and f.reason and not res.starlist.identified.any()
    # the reason is the threshold, not the field (review 4, item 9: it said "no pattern
    # matches: check --fov-deg ... or widen --fov-max-error-deg")
    assert f.status == "too_few_for_threshold" and 1e-9 < f.probability < 1e-3
    assert f.reason.startswith("too few blips for the false-positive threshold: the best "
                               "match tetra3rs finds without it has 5 of the 5 blips")
    assert "at least 6 matched stars are needed" in f.reason
    assert "--fov-deg" not in f.reason and "--fov-max-error-deg" not in f.reason
    # four blips: tetra3rs's own "too few", said without the field advice either
    four = lis.identify_lost_in_space(blank(starlist.subset(five[:4])), fov_deg=20.0,
                                      image_size=(2048, 2048), epoch=SIM_EPOCH,
                                      database=sim_db)
    (f4,) = four.frames
    assert f4.status == "too_few" and f4.reason.startswith("too few blips (4)")
    assert "more stars are needed" in f4.reason and "--fov-deg" not in f4.reason
    loose = lis.identify_lost_in_space(sub, fov_deg=20.0, image_size=(2048, 2048),
                                       epoch=SIM_EPOCH, database=sim_db,
                                       max_false_positive=1e-3)
    (g,) = loose.frames
    assert g.solved and 1e-9 < g.probability <= 1e-3
    ok = loose.starlist.identified
    assert ok.sum() == 5 and np.array_equal(loose.starlist.star, starlist.star[five])


def test_random_blips_are_never_identified(sim_db):
    rng = np.random.default_rng(11)
    n, frames = 40, 12
    x = rng.uniform(0, 2047, n * frames)
    y = rng.uniform(0, 2047, n * frames)
    fr = np.repeat(np.arange(frames), n).astype(object)
    res = lis.identify_lost_in_space(StarList(x=x, y=y, frame=fr), fov_deg=20.0,
                                     image_size=(2048, 2048), epoch=SIM_EPOCH,
                                     database=sim_db)
    assert not res.solved and not res.starlist.identified.any()
    assert all("--fov-max-error-deg" in f.reason for f in res.frames
               if f.status == "no_match")


def test_mirrored_frame_is_refused_with_advice(sim, sim_db):
    starlist, _, _ = sim
    rows = np.flatnonzero(starlist.frame == 1)
    sub = starlist.subset(rows)
    mirrored = StarList(x=2047.0 - sub.x, y=sub.y, frame=sub.frame, extra=sub.extra)
    res = lis.identify_lost_in_space(mirrored, fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    (f,) = res.frames
    assert not f.solved and f.status == "mirrored" and "flip the image" in f.reason
    assert not res.starlist.identified.any()


def test_unsolvable_empty_and_sparse_frames_leave_the_others_solved(sim, sim_db):
    starlist, _, _ = sim
    rows = np.flatnonzero(np.isin(starlist.frame.astype(int), [0, 1]))
    sub = starlist.subset(rows)
    rng = np.random.default_rng(3)
    x = np.concatenate([sub.x, rng.uniform(0, 2047, 30), [10.0, 20.0, 30.0]])
    y = np.concatenate([sub.y, rng.uniform(0, 2047, 30), [10.0, 40.0, 90.0]])
    fr = np.concatenate([sub.frame, np.full(30, "noise", dtype=object),
                         np.full(3, "three", dtype=object)])
    mags = np.concatenate([sub.extra["mag"], np.full(33, "5.0")])
    res = lis.identify_lost_in_space(
        StarList(x=x, y=y, frame=fr, extra={"mag": mags}), fov_deg=20.0,
        image_size=(2048, 2048), epoch=SIM_EPOCH, database=sim_db,
        frames=[0, 1, "noise", "three", "empty"])
    status = {f.frame: f for f in res.frames}
    assert status[0].solved and status[1].solved
    assert not status["noise"].solved and status["noise"].status == "no_match"
    assert status["three"].status == "too_few_blips" and "at least 4" in status["three"].reason
    assert status["empty"].status == "no_blips" and status["empty"].n_blips == 0
    ok = res.starlist.identified
    assert not ok[len(sub):].any()
    assert np.array_equal(res.starlist.star[: len(sub)][ok[: len(sub)]],
                          sub.star[ok[: len(sub)]])
    labels, mats = res.attitudes()
    assert labels == [0, 1] and mats.shape == (2, 3, 3)


def test_match_check_refuses_wrong_and_displaced_pairs(sim, sim_db):
    """The check behind tetra3rs's matches: a pair with the identifiers of two blips
    swapped, and a blip displaced by 5 px (inside tetra3rs's 20 px radius) are refused;
    the others are kept."""
    from alignest.stars.identify import DEFAULT_AMBIGUITY_RATIO, match_points

    starlist, _, _ = sim
    rows = np.flatnonzero(starlist.frame == 0)
    sub = blank(starlist.subset(rows))
    res = lis.identify_lost_in_space(sub, fov_deg=20.0, image_size=(2048, 2048),
                                     epoch=SIM_EPOCH, database=sim_db)
    (f,) = res.frames
    blips = np.flatnonzero(res.starlist.identified)
    db_rows = sim_db.rows([int(s.split()[1]) for s in res.starlist.star[blips]])
    db_rows[[0, 1]] = db_rows[[1, 0]]
    xy = sub.xy.copy()
    xy[blips[5], 0] += 5.0
    keep, rms = lis._check_matches(sim_db, xy, f.attitude, f.focal_px, np.array(f.centre),
                                   blips, db_rows, 20.0, DEFAULT_AMBIGUITY_RATIO, match_points)
    assert not keep[0] and not keep[1] and not keep[5]
    assert keep[2:5].all() and keep[6:].all()
    assert rms == pytest.approx(f.rms_px, rel=0.2)


# ------------------------------------------------------------------------ bad input
def test_field_too_wide_or_too_narrow_for_the_catalog(sim):
    starlist, _, _ = sim
    with pytest.raises(InputError, match="too wide"):
        lis.identify_lost_in_space(starlist, fov_deg=100.0, image_size=(2048, 2048),
                                   notify=None)
    with pytest.raises(InputError, match=r"too narrow for catalog 'hipparcos'.*--catalog"):
        lis.identify_lost_in_space(starlist, fov_deg=2.0, image_size=(2048, 2048),
                                   notify=None)
    with pytest.raises(InputError, match="too narrow.*magnitude 5"):
        lis.open_database("hipparcos", min_fov_deg=18, max_fov_deg=22, epoch=2025,
                          mag_limit=5.0, notify=None)
    with pytest.raises(InputError, match="fov-max-error-deg"):
        lis.identify_lost_in_space(starlist, fov_deg=10.0, fov_max_error_deg=10.0,
                                   image_size=(2048, 2048), notify=None)


def test_field_outside_a_given_database_is_refused(sim, sim_db):
    starlist, _, _ = sim
    with pytest.raises(InputError, match="outside the database's 18-22 deg"):
        lis.identify_lost_in_space(starlist, fov_deg=21.0, image_size=(2048, 2048),
                                   database=sim_db)


def test_blip_outside_the_image_names_the_line(sim, sim_db):
    starlist, _, _ = sim
    with pytest.raises(InputError, match=r"st\.csv, line \d+.*outside the 1024 x 1024 px"):
        lis.identify_lost_in_space(starlist, fov_deg=20.0, image_size=(1024, 1024),
                                   database=sim_db)


def test_image_size_per_frame_must_cover_every_frame(sim, sim_db):
    starlist, _, _ = sim
    with pytest.raises(InputError, match="no image size for frame 1"):
        lis.identify_lost_in_space(starlist, fov_deg=20.0, image_size={0: (2048, 2048)},
                                   database=sim_db)
    with pytest.raises(InputError, match="image size of frame 0"):
        lis.identify_lost_in_space(starlist, fov_deg=20.0, image_size=(2048.5, 2048),
                                   database=sim_db)


# ------------------------------------------------------------------------ database
def test_database_positions_are_alignests_at_the_epoch(sim_db, hipparcos):
    """Groombridge 1830 (HIP 57939, 7 arcsec/yr): the database has it where alignest's
    proper motion puts it at the epoch, not at the Hipparcos epoch."""
    star = sim_db.solver.get_star_by_id(57939)
    assert star is not None
    u = np.array([math.cos(math.radians(star.dec_deg)) * math.cos(math.radians(star.ra_deg)),
                  math.cos(math.radians(star.dec_deg)) * math.sin(math.radians(star.ra_deg)),
                  math.sin(math.radians(star.dec_deg))])
    row = hipparcos.lookup("HIP 57939")
    at_epoch = hipparcos.unit_vectors(2025.0, indices=[row])[0]
    at_catalog = hipparcos.unit_vectors(None, indices=[row])[0]
    sep = lambda a, b: math.degrees(math.acos(min(1.0, float(a @ b)))) * 3600  # noqa: E731
    assert sep(u, at_epoch) < 0.5
    assert sep(u, at_catalog) > 200.0
    # the star table beside it holds the same identity
    k = int(sim_db.rows([57939])[0])
    assert sim_db.ids[k] == "HIP 57939" and sep(sim_db.unit[k], at_epoch) < 1e-6
    assert sim_db.epoch == 2025.0 and sim_db.mag.max() <= SIM_MAG


def test_cache_is_reused_and_keyed(cache, tmp_path):
    messages = []
    kw = dict(min_fov_deg=40.0, max_fov_deg=44.0, mag_limit=5.0, notify=messages.append)
    first = lis.open_database("hipparcos", epoch=2020.0, **kw)
    assert first.built and first.path is not None and first.path.parent == cache / "tetra3rs"
    assert len(messages) == 1 and "building the tetra3rs star-pattern database" in messages[0]
    again = lis.open_database("hipparcos", epoch=2020.04, **kw)  # same 0.1-yr epoch step
    assert not again.built and again.path == first.path and len(messages) == 1
    assert np.array_equal(again.source_id, first.source_id)
    assert again.solver.num_patterns == first.solver.num_patterns
    other = lis.open_database("hipparcos", epoch=2020.2, **kw)
    assert other.built and other.path != first.path and len(messages) == 2
    # a damaged cache entry is rebuilt, not trusted
    first.path.write_bytes(b"not a database")
    fixed = lis.open_database("hipparcos", epoch=2020.0, **kw)
    assert fixed.built and len(messages) == 3
    assert not list((cache / "tetra3rs").glob(".*tmp*"))
    # an explicit cache_dir
    lis.open_database("hipparcos", epoch=2020.0, cache_dir=tmp_path, **kw)
    assert len(list((tmp_path / "tetra3rs").glob("*.db"))) == 1


def test_cache_directory_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(lis.CACHE_ENV, str(tmp_path / "a"))
    assert lis.cache_directory() == tmp_path / "a"
    monkeypatch.delenv(lis.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert lis.cache_directory() == tmp_path / "x" / "alignest"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "h"))
    assert lis.cache_directory() == tmp_path / "h" / ".cache" / "alignest"


def test_catalog_object_without_hip_numbers(cache):
    """A catalog of other identifiers gets row numbers as source_id and its own names back."""
    rng = np.random.default_rng(5)
    n = 6000
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    cat = Catalog(ids=[f"S {i}-{i % 7}" for i in range(n)], ra=np.arctan2(v[:, 1], v[:, 0]),
                  dec=np.arcsin(v[:, 2]), mag=rng.uniform(1, 6, n), pm_ra_cosdec=np.zeros(n),
                  pm_dec=np.zeros(n), epoch=2000.0, name="synthetic")
    db = lis.open_database(cat, min_fov_deg=40, max_fov_deg=44, epoch=2000, notify=None)
    assert db.catalog_name == "synthetic" and set(db.source_id) <= set(range(1, n + 1))
    k = db.rows([db.source_id[10]])[0]
    assert db.ids[k] == f"S {db.source_id[10] - 1}-{(db.source_id[10] - 1) % 7}"
    with pytest.raises(AlignestError, match="lacks"):
        db.rows([n + 100])


# ------------------------------------------------------------------- real images
def esa_starlist(tmp_path_factory) -> tuple[Path, list[Path]]:
    """``alignest extract`` of the eight ESA images, once per session (shared with
    tests/commands/test_identify_cli.py): the star list path and the image files."""
    files = sorted(ESA.glob("*.tiff"))
    if len(files) != 8:
        pytest.skip(f"the ESA images are not present in {ESA} (../shared is not shipped "
                    "with the repository)")
    out = tmp_path_factory.getbasetemp() / "esa-extract" / "stars.csv"
    if not out.is_file():
        out.parent.mkdir(exist_ok=True)
        assert main(["extract", *map(str, files), "--out", str(out)]) == 0
    return out, files


@pytest.fixture(scope="module")
def esa(cache, tmp_path_factory):
    from alignest.stars.frames_table import frames_table_path, read_frames_table

    path, files = esa_starlist(tmp_path_factory)
    table = read_frames_table(frames_table_path(path))
    sizes = {lab: (info.width, info.height) for lab, info in table.items()}
    db = lis.open_database("hipparcos", min_fov_deg=ESA_FOV * 0.9, max_fov_deg=ESA_FOV * 1.1,
                           epoch=ESA_EPOCH, mag_limit=ESA_MAG, notify=None)
    return read_starlist(path), sizes, files, db


def test_all_eight_esa_images_are_identified(esa):
    starlist, sizes, _, db = esa
    res = lis.identify_lost_in_space(starlist, fov_deg=ESA_FOV, image_size=sizes,
                                     epoch=ESA_EPOCH, database=db)
    assert len(res.solved) == 8, [f.reason for f in res.unsolved]
    for f in res.frames:
        assert f.matches >= 40 and f.probability < 1e-100
        assert 11.38 < f.fov_deg < 11.46
        assert f.rms_px < 0.25  # pinhole, no distortion (measured 0.14-0.19 px)
        assert f.centre == (511.5, 383.5) and f.rejected <= 3
    # one star per blip and one blip per star in each frame
    for lab in range(8):
        got = res.starlist.star[(res.starlist.frame == lab) & res.starlist.identified]
        assert len(set(got)) == len(got)
    # the identified stars, projected through each attitude, land on their blips
    from alignest.stars import load_catalog

    cat = load_catalog("hipparcos")
    for f in res.frames:
        m = (res.starlist.frame == f.frame) & res.starlist.identified
        u = cat.unit_vectors(ESA_EPOCH, indices=cat.lookup(res.starlist.star[m]))
        w = u @ f.attitude.T
        px = np.column_stack([f.centre[0] + f.focal_px * w[:, 0] / w[:, 2],
                              f.centre[1] + f.focal_px * w[:, 1] / w[:, 2]])
        d = np.linalg.norm(px - res.starlist.xy[m], axis=1)
        # (the database epoch is the 0.1-yr step nearest the given one)
        assert d.max() < 1.5 and np.sqrt(np.mean(d ** 2)) == pytest.approx(f.rms_px, rel=1e-3)


def test_unwritable_cache_is_a_warning(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    messages = []
    db = lis.open_database("hipparcos", min_fov_deg=40.0, max_fov_deg=44.0, mag_limit=5.0,
                           epoch=2020.0, cache_dir=blocker, notify=messages.append)
    assert db.built and db.path is None and db.solver.num_stars == len(db)
    assert len(messages) == 2 and messages[1].startswith("alignest: warning: cannot cache")
    assert lis.CACHE_ENV in messages[1]


def test_refine_pinhole_recovers_attitude_and_focal_length():
    """Noise-free pinhole projection of 30 stars; a start 0.5 degree and 2 % off."""
    from alignest.geometry.rotations import rotation_matrix

    rng = np.random.default_rng(2)
    att = rotation_matrix(np.array([0.3, -1.2, 2.0]))
    focal, centre = 5000.0, np.array([511.5, 383.5])
    w = np.column_stack([rng.uniform(-0.1, 0.1, (30, 2)), np.ones(30)])
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    unit = w @ att  # V = A^T W
    xy = centre + focal * w[:, :2] / w[:, 2:3]
    start = rotation_matrix(np.radians([0.3, -0.2, 0.3])) @ att
    got, f, rms = lis.refine_pinhole(unit, xy, centre, start, focal * 1.02)
    assert f == pytest.approx(focal, rel=1e-9) and rms < 1e-6
    assert _angle_arcsec(got, att) < 1e-4


def test_cache_keyed_by_content_reuses_a_covering_range_and_is_trimmed(tmp_path,
                                                                       monkeypatch):
    """Review 4, item 8: the bundled Hipparcos was keyed by its installed path and mtime
    (every venv built an identical database), the field range had to match exactly
    (StarDatabase.covers never used) and nothing was ever deleted (306 MB in a day)."""
    import shutil

    from alignest.stars import readers

    messages = []
    kw = dict(mag_limit=5.0, epoch=2021.0, cache_dir=tmp_path, notify=messages.append)
    wide = lis.open_database("hipparcos", min_fov_deg=40.0, max_fov_deg=46.0, **kw)
    assert wide.built and len(messages) == 1
    # another installation of the same package (another venv): another path and mtime,
    # the same contents -- the same database, not built again
    copy = tmp_path / "venv2" / "hip2.dat"
    copy.parent.mkdir()
    shutil.copy(readers.hipparcos_path(), copy)
    monkeypatch.setattr(readers, "hipparcos_path", lambda: copy)
    again = lis.open_database("hipparcos", min_fov_deg=40.0, max_fov_deg=46.0, **kw)
    assert not again.built and again.path == wide.path and len(messages) == 1
    # a range inside a cached one (and not much narrower): that database, its own range
    inside = lis.open_database("hipparcos", min_fov_deg=41.0, max_fov_deg=45.5, **kw)
    assert not inside.built and inside.path == wide.path and len(messages) == 1
    assert (inside.min_fov_deg, inside.max_fov_deg) == (40.0, 46.0)
    assert inside.covers(41.0, 45.5)
    # much narrower than the cached range: a database of its own
    narrow = lis.open_database("hipparcos", min_fov_deg=42.0, max_fov_deg=43.0, **kw)
    assert narrow.built and narrow.path != wide.path and len(messages) == 2
    # a catalog file by its contents: a copy elsewhere shares the database
    csv = tmp_path / "bright.csv"
    cat = readers.read_hipparcos()
    keep = np.flatnonzero(cat.mag < 5.0)
    csv.write_text("id,ra_deg,dec_deg,mag\n" + "".join(
        f"{cat.ids[i]},{float(np.degrees(cat.ra[i]))!r},{float(np.degrees(cat.dec[i]))!r},"
        f"{float(cat.mag[i])!r}\n"
        for i in keep))
    a = lis.open_database(f"csv:{csv}", min_fov_deg=40.0, max_fov_deg=46.0, **kw)
    other = tmp_path / "elsewhere" / "bright.csv"
    other.parent.mkdir()
    shutil.copy(csv, other)
    b = lis.open_database(f"csv:{other}", min_fov_deg=40.0, max_fov_deg=46.0, **kw)
    assert a.built and not b.built and b.path == a.path
    # the least recently used entries go first beyond the size limit; the new one stays
    folder = tmp_path / "tetra3rs"
    sizes = {k: sum(f.stat().st_size for f in fs) for k, fs in lis._entries(folder).items()}
    assert len(sizes) == 3
    # every entry last used a minute ago (the builds above fall within one tick of a
    # coarse file clock: equal times would leave the order to chance), then one used now
    import os
    import time

    past = time.time() - 60.0
    for meta in folder.glob("*.json"):
        os.utime(meta, (past, past))
    lis.open_database("hipparcos", min_fov_deg=40.0, max_fov_deg=46.0, **kw)  # used now
    newest = narrow.path.name[:-3]
    lis._evict(folder, keep=newest, max_bytes=sizes[newest] + sizes[wide.path.name[:-3]])
    left = set(lis._entries(folder))
    assert left == {newest, wide.path.name[:-3]}  # the csv one, least recently used, went
    assert not list(folder.glob(a.path.name[:-3] + "*"))
