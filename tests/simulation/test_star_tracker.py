"""simulate-starlist scenarios: schema, pointings, the simulated stars and their truth."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from alignest.errors import InputError, InsufficientDataError
from alignest.instruments.shuster_lopes import THETA_NAMES, sensor_chain
from alignest.simulation.star_tracker import (
    load_starlist_scenario,
    parse_starlist_scenario,
    pointing_attitude,
    random_attitudes,
    simulate_starlist,
)
from alignest.stars.catalog import radec_to_unit

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "scenarios" / "star_tracker" / "example.toml"

@pytest.fixture(scope="module")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


BASE = """
[scenario]
name = "t"
seed = 5
[sensor]
fov_deg = 16.0
mag_limit = 5.5
noise_deg = 0.001
distortion_order = 2
{sensor}
[truth]
theta_deg = [0.01, 0.02, -0.03]
{truth}
[truth.distortion]
a10 = 1e-4
b02 = 2e-4
{distortion}
[frames]
{frames}
[observation]
epoch = "2030-06-01"
"""


def _text(sensor="", truth="", distortion="", frames="count = 4"):
    return BASE.format(sensor=sensor, truth=truth, distortion=distortion, frames=frames)


def test_example_scenario_parses():
    s = load_starlist_scenario(EXAMPLE)
    assert s.order == 3 and s.focal_px == pytest.approx(5807.6) and s.count == 30
    assert s.detector_px == (2048, 2048) and s.centre_px == (1023.5, 1023.5)
    p = s.truth_parameters()
    assert p["b10"] == p["a01"] and p["a00"] == 0.0 and p["b00"] == 0.0


@pytest.mark.parametrize("kw, message", [
    (dict(sensor="colour = 1"), r"\[sensor\] unknown key 'colour'"),
    (dict(distortion="a30 = 1.0"), r"\[truth.distortion\] a30 is not a coefficient of order 2"),
    (dict(distortion="b10 = 1.0"), r"b10 is tied by the constraint set 'shuster-lopes'"),
    (dict(distortion="a00 = 1.0"), r"a00 = 1.0, but the constraint set 'shuster-lopes' fixes"),
    (dict(truth='constraints = "nope"'), "unknown constraint set 'nope'"),
    (dict(frames="pointings_deg = [[0, 0, 0]]\ncount = 2"), r"\[frames\] count is 2 but "
                                                            "pointings_deg has 1"),
    (dict(frames="pointings_deg = [[0, 95, 0]]"), "declination 95"),
    (dict(frames="pointings_deg = [[0, 0]]"), r"\[ra, dec, roll\] triples"),
    (dict(frames=""), r"\[frames\] count is required"),
    (dict(sensor="centre_px = [1, 2]"), r"\[sensor\] centre_px needs focal_px"),
    (dict(sensor="focal_px = 100.0"), r"centre_px is required with focal_px"),
    (dict(sensor="max_stars_per_frame = 2"), r"must be >= min_stars_per_frame"),
])
def test_schema_errors_name_file_table_and_key(kw, message):
    with pytest.raises(InputError, match=message) as err:
        parse_starlist_scenario(_text(**kw), "x.toml")
    assert str(err.value).startswith("x.toml")


def test_orthogonal_truth_is_completed_by_the_ties():
    s = parse_starlist_scenario(_text(truth='constraints = "orthogonal"'), "x.toml")
    p = s.truth_parameters()
    from alignest.constraints import constraint_set

    cs = constraint_set("orthogonal", 2, fov_deg=16.0)
    for name, tie in cs.ties.items():
        assert p[name] == pytest.approx(sum(c * p[o] for o, c in tie.terms.items()), abs=1e-18)
    assert p["b00"] != 0.0  # b00 = -(... a11 + ... b02): the quadratic terms move it


def test_pointing_attitude_axes_and_roll():
    a = pointing_attitude(30.0, 40.0, 0.0)
    assert np.allclose(a[2], radec_to_unit(math.radians(30), math.radians(40)))
    assert np.allclose(a @ a.T, np.eye(3), atol=1e-15) and np.linalg.det(a) > 0
    east = np.array([-math.sin(math.radians(30)), math.cos(math.radians(30)), 0.0])
    assert np.allclose(a[0], east)  # roll 0: x east, y north
    assert a[1][2] > 0
    r = pointing_attitude(30.0, 40.0, 90.0)
    assert np.allclose(r[0], a[1]) and np.allclose(r[2], a[2])  # x turned from east to north
    q = random_attitudes(np.random.default_rng(1), 500)
    assert np.allclose(q @ np.swapaxes(q, 1, 2), np.eye(3), atol=1e-12)
    assert abs(np.mean(q[:, 2, 2])) < 0.1  # boresights spread over the sphere


def test_simulated_points_follow_the_model_with_the_stated_noise(hipparcos):
    s = parse_starlist_scenario(_text(frames="count = 12", sensor="max_stars_per_frame = 25"),
                                "x.toml")
    sim = simulate_starlist(s, catalog=hipparcos)
    again = simulate_starlist(s, catalog=hipparcos)
    assert np.array_equal(sim.starlist.xy, again.starlist.xy)  # seeded
    sl = sim.starlist
    frame = np.asarray(sl.frame, dtype=int)
    counts = np.bincount(frame, minlength=12)
    assert counts.min() >= s.min_stars and counts.max() <= 25
    idx = hipparcos.lookup(sl.star.tolist())
    assert np.all(hipparcos.mag[idx] <= 5.5)
    v = hipparcos.unit_vectors(s.epoch, indices=idx)
    # the truth's attitude projects every star to its measured point, up to the noise
    p = sim.parameters
    chain = sensor_chain(2)
    full = np.array([p[n] for n in chain.param_names])
    lam = full.copy()
    lam[:3] = 0.0  # the rotation is in the true attitude R(theta) A*
    w = np.einsum("rij,rj->ri", sim.attitude[frame], v)
    z = chain(w[:, :2] / w[:, 2:], lam)
    r = (sl.xy - z) / math.radians(s.noise_deg)
    assert abs(np.std(r) - 1.0) < 0.1 and abs(np.mean(r)) < 0.1
    half = math.tan(math.radians(8.0))
    assert np.all(np.abs(z) <= half)
    rot = sim.attitude @ np.swapaxes(sim.apriori, 1, 2)  # R(theta): the same for every frame
    from alignest.geometry.rotations import rotation_matrix

    assert np.allclose(rot, rotation_matrix([p[n] for n in THETA_NAMES]), atol=1e-14)
    t = sim.truth_json()
    assert t["parameters"] == p and len(t["frames"]) == 12 and t["n_rows"] == len(sl)
    assert sum(f["n_stars"] for f in t["frames"]) == len(sl)


def test_pixel_mode_and_given_pointings(hipparcos):
    s = parse_starlist_scenario(_text(
        sensor="focal_px = 1000.0\ndetector_px = [400, 300]",
        frames="pointings_deg = [[84, -1, 10], [280, 38, 0]]\nattitude_noise_deg = 0.01"),
        "x.toml")
    assert s.centre_px == (199.5, 149.5)
    sim = simulate_starlist(s, catalog=hipparcos)
    xy = sim.starlist.xy
    assert np.all((xy[:, 0] >= -0.1) & (xy[:, 0] < 400.1) & (xy[:, 1] >= -0.1)
                  & (xy[:, 1] < 300.1))
    assert sim.sigma == pytest.approx(1000.0 * math.radians(0.001))
    assert np.allclose(sim.starlist.sigma, sim.sigma)
    assert np.allclose(sim.apriori[1], pointing_attitude(280, 38, 0))
    off = np.degrees(np.arccos(np.clip(np.sum(sim.apriori[:, 2] * sim.attitude[:, 2], 1), -1,
                                       1)))
    assert np.all(off > 0) and np.all(off < 0.2)  # attitude noise plus the alignment
    bad = parse_starlist_scenario(_text(sensor="min_stars_per_frame = 400",
                                        frames="pointings_deg = [[84, -1, 10]]"), "x.toml")
    with pytest.raises(InsufficientDataError, match=r"pointings_deg entry 1 .* sees \d+ star"):
        simulate_starlist(bad, catalog=hipparcos)


BROWN_CONRADY = ROOT / "scenarios" / "star_tracker" / "brown_conrady.toml"


def test_brown_conrady_scenario_simulates_the_camera_chain(hipparcos):
    from alignest.instruments.brown_conrady import CAMERA_NAMES, camera_chain

    s = load_starlist_scenario(BROWN_CONRADY)
    assert s.distortion_model == "brown-conrady" and s.order is None
    p = s.truth_parameters()
    assert tuple(p) == CAMERA_NAMES and p["k1"] == -0.05 and p["ppx"] == 0.0
    assert p["theta3"] == pytest.approx(math.radians(0.05))
    text = BROWN_CONRADY.read_text().replace("count = 30", "count = 3").replace(
        "noise_deg = 0.0005", "noise_deg = 1e-9")
    sim = simulate_starlist(parse_starlist_scenario(text, "bc.toml"), catalog=hipparcos)
    assert sim.truth_json()["distortion_model"] == "brown-conrady"
    # the simulated points are the camera chain's, not the polynomial's
    sl = sim.starlist
    k = 0
    rows = np.flatnonzero(np.asarray(sl.frame, dtype=int) == k)
    v = hipparcos.unit_vectors(sim.epoch, indices=np.array([hipparcos.lookup(x)
                                                            for x in sl.star[rows]]))
    w = v @ sim.apriori[k].T
    x0 = w[:, :2] / w[:, 2:]
    z = camera_chain()(x0, np.array([p[n] for n in CAMERA_NAMES]))
    pix = np.array(s.centre_px) + s.focal_px * z
    assert np.max(np.abs(pix - sl.xy[rows])) < 1e-5


@pytest.mark.parametrize("edit, message", [
    (("distortion_model = \"brown-conrady\"", "distortion_model = \"brown-conrady\"\n"
      "distortion_order = 3"), r"\[sensor\] distortion_order does not apply"),
    (("k1 = -0.05\n", "k1 = -0.05\na30 = 1.0\n"), "a30 is not a Brown-Conrady camera parameter"),
    (("theta_deg", "constraints = \"shuster-lopes\"\ntheta_deg"),
     r"\[truth\] constraints applies to the polynomial distortion only"),
    (("distortion_model = \"brown-conrady\"", "distortion_model = \"fisheye\""),
     "distortion_model"),
])
def test_brown_conrady_scenario_errors(edit, message):
    text = BROWN_CONRADY.read_text().replace(*edit)
    with pytest.raises(InputError, match=message) as err:
        parse_starlist_scenario(text, "bc.toml")
    assert str(err.value).startswith("bc.toml")
