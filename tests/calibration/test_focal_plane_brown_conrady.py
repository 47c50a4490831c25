"""Focal-plane calibration with the Brown-Conrady camera, and the intrinsics of both models."""

from __future__ import annotations

import re

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane.models import sensor_model
from alignest.errors import InputError
from alignest.estimation.observability import observability_report
from alignest.geometry.focal_plane import unit_to_focal
from alignest.geometry.rotations import rotation_vector_from_matrix
from alignest.instruments.brown_conrady import (
    PRINCIPAL_POINT_FREE,
    PRINCIPAL_POINT_HELD,
    camera_chain,
    camera_layout,
)
from alignest.simulation.star_tracker import parse_starlist_scenario, simulate_starlist
from alignest.stars.attitude_file import read_attitude_file, write_attitude_file
from alignest.stars.starlist import read_starlist, write_starlist

F, C = 3000.0, (1023.5, 1023.5)
EPOCH = "2026-03-01"
SCENARIO = """
[scenario]
name = "bc-round-trip"
seed = {seed}
[sensor]
fov_deg = 24.0
mag_limit = 5.8
noise_deg = 0.002
distortion_model = "brown-conrady"
max_stars_per_frame = 30
min_stars_per_frame = 10
focal_px = 3000.0
centre_px = [1023.5, 1023.5]
[truth]
theta_deg = [0.03, -0.02, 0.06]
[truth.distortion]
k1 = -0.08
k2 = 0.05
k3 = -0.1
p1 = 3.0e-4
p2 = -2.0e-4
dfocal = 1.5e-3
[frames]
count = 16
[observation]
epoch = "2026-03-01"
"""


@pytest.fixture(scope="module")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="module")
def simulated(tmp_path_factory, hipparcos):
    d = tmp_path_factory.mktemp("bc")
    s = parse_starlist_scenario(SCENARIO.format(seed=5), "bc.toml")
    sim = simulate_starlist(s, catalog=hipparcos)
    sl = read_starlist(write_starlist(d / "bc.csv", sim.starlist))
    att = read_attitude_file(write_attitude_file(d / "bc_att.csv", sim.labels, sim.apriori))
    return sim, sl, att


def _z(cal, sim):
    z = {n: (cal.values[n] - sim.parameters[n]) / cal.sigma[n] for n in cal.names
         if cal.sigma[n]}
    zf = []
    if cal.attitude_mode == "estimated":
        for fr in cal.frames:
            xi = rotation_vector_from_matrix(fr.attitude @ sim.attitude[fr.label].T)
            zf.append(xi / fr.theta_sigma)
    return z, np.array(zf).ravel()


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_recovers_a_known_brown_conrady_camera(simulated, hipparcos, attitude):
    sim, sl, att = simulated
    cal = calibrate_focal_plane(sl, distortion="brown-conrady", attitude=attitude,
                                attitude_file=att, catalog=hipparcos, epoch=EPOCH,
                                pixels=PixelGeometry(F, C))
    z, zf = _z(cal, sim)
    print(attitude, {k: round(v, 2) for k, v in z.items()})
    assert set(z) >= {"k1", "k2", "k3", "p1", "p2", "dfocal"}
    assert all(abs(v) < 4.0 for v in z.values()), z
    # the strong terms are determined, not merely consistent with the truth
    for n, at_least in (("k1", 10), ("dfocal", 10), ("p1", 3), ("p2", 3)):
        assert abs(cal.values[n]) / cal.sigma[n] > at_least, n
    if attitude == "estimated":
        assert len(zf) == 48 and np.all(np.abs(zf) < 4.0)
    assert cal.status["ppx"] == cal.status["ppy"] == "fixed"
    assert cal.observability.full_rank
    # chi2 / dof near 1 with the simulated sigma column: the model is the truth's
    assert 0.85 < cal.estimate.chi2 / cal.estimate.dof < 1.15
    # intrinsics in camera terms: f = F (1 + dfocal), principal point held at --centre
    it = cal.intrinsics
    assert it.focal_px == pytest.approx(F * (1 + cal.values["dfocal"]), rel=1e-15)
    assert it.focal_px_sigma == pytest.approx(F * cal.sigma["dfocal"], rel=1e-9)
    assert abs(it.focal_px - F * (1 + sim.parameters["dfocal"])) < 4 * it.focal_px_sigma
    assert it.principal_point == C and it.principal_point_sigma == (0.0, 0.0)
    js = cal.to_json()
    assert js["distortion"] == "brown-conrady" and js["order"] is None
    assert js["intrinsics"]["focal_px"] == it.focal_px
    assert js["intrinsics"]["principal_point_fixed"] is True
    assert js["parameters"]["k1"]["unit"] == "1"


def test_polynomial_intrinsics(simulated, hipparcos):
    """S&L polynomial: f = F (1 + (a10 + b01) / 2), principal point = --centre (a00 = b00 = 0
    fixed); the mean focal length of the cubic fit agrees with Brown-Conrady's."""
    _, sl, att = simulated
    kw = dict(attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    poly = calibrate_focal_plane(sl, order=5, **kw)
    it = poly.intrinsics
    a10, b01 = poly.values["a10"], poly.values["b01"]
    assert it.focal_px == pytest.approx(F * (1 + 0.5 * (a10 + b01)), rel=1e-15)
    assert it.focal_scale_xy == (1 + a10, 1 + b01)
    # sigma through the covariance of (a10, b01), correlation included
    names = list(poly.estimate.names)
    i, j = names.index("a10"), names.index("b01")
    cov = poly.estimate.covariance
    s = 0.5 * F * np.sqrt(cov[i, i] + cov[j, j] + 2 * cov[i, j])
    assert it.focal_px_sigma == pytest.approx(s, rel=1e-9)
    assert it.principal_point == C and it.principal_point_fixed
    bc = calibrate_focal_plane(sl, distortion="brown-conrady", **kw)
    assert abs(it.focal_px - bc.intrinsics.focal_px) < 4 * np.hypot(it.focal_px_sigma,
                                                                     bc.intrinsics.focal_px_sigma)
    # without pixel geometry: the same in units of the star list's focal length
    fp = calibrate_focal_plane(
        sl.__class__(x=(sl.x - C[0]) / F, y=(sl.y - C[1]) / F, star=sl.star, sigma=sl.sigma / F,
                     frame=sl.frame),
        order=5, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH)
    js = fp.to_json()["intrinsics"]
    assert js["focal_px"] is None and js["principal_point"] is None
    assert js["focal_scale"] == pytest.approx(it.focal_scale, rel=1e-9)
    assert "no pixel geometry" in js["derivation"]


def _camera_report(sim, hipparcos, constraints):
    """Observability of the camera chain at the truth, attitude known (theta global), one
    row per simulated star: the information of every global parameter."""
    rows = []
    cat = hipparcos
    ep = sim.epoch
    for k, lab in enumerate(sim.labels):
        mine = np.flatnonzero(np.asarray(sim.starlist.frame, dtype=int) == lab)
        v = cat.unit_vectors(ep, indices=np.array([cat.lookup(s) for s in
                                                   sim.starlist.star[mine]]))
        x0, _, ok = unit_to_focal(v @ sim.apriori[k].T, on_invalid="mask", jacobian=False)
        rows.append(x0[ok])
    x0 = np.concatenate(rows)
    layout = camera_layout(constraints, attitude="known")
    p = np.array([sim.parameters[n] for n in layout.names])
    jac = camera_chain().evaluate(x0, p).dy_dp @ layout.T_global
    return observability_report(jac, layout.free_global, sigma=np.radians(0.002))


def test_principal_point_held_is_full_rank_and_freeing_it_is_near_redundant(simulated,
                                                                           hipparcos):
    sim, _, _ = simulated
    held = _camera_report(sim, hipparcos, PRINCIPAL_POINT_HELD)
    free = _camera_report(sim, hipparcos, PRINCIPAL_POINT_FREE)
    print("condition numbers: held", held.condition_number, "free", free.condition_number)
    # held: every parameter determined, the attitude as well as without distortion (the
    # condition number is the radial series' own: r^2, r^4, r^6 over one field, k2 ~ k3)
    assert held.full_rank and held.condition_number is not None
    assert max(held.variance_inflation[n] for n in ("theta1", "theta2", "theta3")) < 3
    weak_held = held.near_null_space[0].combination
    assert max(abs(weak_held.get(n, 0.0)) for n in ("theta1", "theta2")) < 0.01, weak_held
    # free: still (barely) full rank -- the overlap with theta is first-order only -- but
    # near-redundant: the weakest direction is the principal point against the attitude
    # (eq 20: ppx ~ -theta2, ppy ~ theta1), the two are 0.9999 correlated and their sigmas
    # inflate a hundred-fold
    assert free.condition_number > 5 * held.condition_number
    weak = free.near_null_space[0].combination
    lead = sorted(weak, key=lambda n: -abs(weak[n]))[:4]
    assert {"ppx", "ppy", "theta1", "theta2"} == set(lead), weak
    for n in ("ppx", "ppy", "theta1", "theta2"):
        assert free.variance_inflation[n] > 100, n
    names = list(free.names)

    def rho(a, b):
        return free.correlation[names.index(a), names.index(b)]

    print("rho(ppx, theta2)", rho("ppx", "theta2"), "rho(ppy, theta1)", rho("ppy", "theta1"))
    assert rho("ppx", "theta2") > 0.999 and rho("ppy", "theta1") < -0.999


def test_option_conflicts_are_clean_errors(simulated, hipparcos):
    _, sl, att = simulated
    kw = dict(attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    with pytest.raises(InputError, match="drop --order"):
        calibrate_focal_plane(sl, order=3, distortion="brown-conrady", **kw)
    with pytest.raises(InputError, match="drop --constraints"):
        calibrate_focal_plane(sl, distortion="brown-conrady", constraints="orthogonal", **kw)
    with pytest.raises(InputError, match="--distortion must be one of"):
        calibrate_focal_plane(sl, distortion="fisheye", **kw)
    with pytest.raises(InputError, match="needs --order N"):
        calibrate_focal_plane(sl, **kw)
    with pytest.raises(InputError, match="unknown parameter 'a30'"):
        calibrate_focal_plane(sl, distortion="brown-conrady", fix={"a30": 0.0}, **kw)
    with pytest.raises(InputError, match="already keeps ppx fixed"):
        calibrate_focal_plane(sl, distortion="brown-conrady", fix={"ppx": 0.0}, **kw)
    assert sensor_model("brown-conrady").constraints is PRINCIPAL_POINT_HELD


def test_fix_k3_drops_the_term(simulated, hipparcos):
    _, sl, att = simulated
    cal = calibrate_focal_plane(sl, distortion="brown-conrady", fix={"k3": 0.0},
                                attitude="known", attitude_file=att, catalog=hipparcos,
                                epoch=EPOCH, pixels=PixelGeometry(F, C))
    assert cal.status["k3"] == "fixed" and cal.values["k3"] == 0.0 and cal.sigma["k3"] is None


# ------------------------------------------------------------ the principal point off --centre
@pytest.fixture(scope="module")
def offset(tmp_path_factory, hipparcos):
    """The round-trip camera with its principal point 15 px right and 9 px up of --centre."""
    d = tmp_path_factory.mktemp("bc-offset")
    text = SCENARIO.format(seed=7).replace("dfocal = 1.5e-3", "dfocal = 1.5e-3\nppx = 0.005\n"
                                                              "ppy = -0.003")
    sim = simulate_starlist(parse_starlist_scenario(text, "bc_off.toml"), catalog=hipparcos)
    sl = read_starlist(write_starlist(d / "bc_off.csv", sim.starlist))
    att = read_attitude_file(write_attitude_file(d / "bc_off_att.csv", sim.labels, sim.apriori))
    return sim, sl, att, d


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_a_principal_point_off_centre_warns_when_held_and_is_recovered_when_freed(
        offset, hipparcos, attitude):
    # the review: truth 19.7, -9.9 px off --centre, held: chi2/dof 2.81, p1 70 sigma and
    # p2 140 sigma off the truth, written to OpenCV as such, with no word about --centre
    sim, sl, att, _ = offset
    kw = dict(distortion="brown-conrady", attitude=attitude, attitude_file=att,
              catalog=hipparcos, epoch=EPOCH, pixels=PixelGeometry(F, C))
    held = calibrate_focal_plane(sl, **kw)
    z_held, _ = _z(held, sim)
    assert max(abs(z_held["p1"]), abs(z_held["p2"])) > 10  # the held camera is wrong
    w = [t for t in held.warnings if t.startswith("the residuals say the principal point")]
    assert len(w) == 1 and "--free ppx,ppy" in w[0] and "--centre 1023.5,1023.5" in w[0]
    # the one-step estimate in the warning is near the truth (15, -9 px)
    dx, dy = (float(v) for v in re.search(r"at \(x ([-+0-9.]+), y ([-+0-9.]+)\) px", w[0])
              .groups())
    assert abs(dx - 15.0) < 2.0 and abs(dy + 9.0) < 2.0
    chi = [t for t in held.warnings if t.startswith("chi2 / dof = ")]
    assert len(chi) == 1 and "principal point held at --centre" in chi[0]  # among suspects
    free = calibrate_focal_plane(sl, **kw, free=("ppx", "ppy"))
    z, zf = _z(free, sim)
    print(attitude, {k: round(v, 2) for k, v in z.items()})
    assert {"ppx", "ppy"} <= set(z) and all(abs(v) < 4.0 for v in z.values()), z
    if attitude == "estimated":
        assert np.all(np.abs(zf) < 4.0)
    assert free.quality.chi2_in_band
    assert not any("principal point" in t for t in free.warnings)
    # freed, the point is near-redundant with the attitude (known: theta's, estimated:
    # every frame's), not undetermined: the prediction is good, no warning
    assert not any("not determined in practice" in t for t in free.warnings), free.warnings
    assert free.status["ppx"] == free.status["ppy"] == "free"
    assert free.constraints.name == "principal-point-free"
    it = free.intrinsics
    assert not it.principal_point_fixed and min(it.principal_point_sigma) > 0
    for k, truth in enumerate((C[0] + F * 0.005, C[1] - F * 0.003)):
        assert abs(it.principal_point[k] - truth) < 4 * it.principal_point_sigma[k]
    js = free.to_json()
    assert js["parameters"]["ppx"]["fixed"] is False
    assert js["intrinsics"]["principal_point_fixed"] is False


def test_a_principal_point_at_centre_held_does_not_warn(simulated, hipparcos):
    _, sl, att = simulated
    cal = calibrate_focal_plane(sl, distortion="brown-conrady", attitude="known",
                                attitude_file=att, catalog=hipparcos, epoch=EPOCH,
                                pixels=PixelGeometry(F, C))
    assert not any("principal point" in t for t in cal.warnings)


def test_free_principal_point_options(offset, hipparcos, tmp_path, capsys):
    import json

    from alignest.cli import main

    sim, sl, att, d = offset
    kw = dict(attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    with pytest.raises(InputError, match=r"--free ppx: with the polynomial distortion"):
        calibrate_focal_plane(sl, order=3, free=("ppx",), **kw)
    with pytest.raises(InputError, match=r"--free k1: k1 is estimated already"):
        calibrate_focal_plane(sl, distortion="brown-conrady", free=("k1",), **kw)
    one = calibrate_focal_plane(sl, distortion="brown-conrady", free=("ppx",), **kw)
    assert one.status["ppx"] == "free" and one.status["ppy"] == "fixed"
    assert one.constraints.name == "ppx-free"
    # the command line: --free ppx,ppy, and --calibration FILE holds the freed point
    out = tmp_path / "free"
    base = ["calibrate", str(d / "bc_off.csv"), "--model", "focal-plane", "--distortion",
            "brown-conrady", "--epoch", EPOCH, "--attitude-file", str(d / "bc_off_att.csv"),
            "--focal-px", str(F), "--centre", f"{C[0]},{C[1]}"]
    assert main(base + ["--free", "ppx,ppy", "--out", str(out)]) == 0
    first = json.loads((out / "calibration.json").read_text())
    assert first["parameters"]["ppx"]["fixed"] is False
    capsys.readouterr()
    again = calibrate_focal_plane(sl, distortion="brown-conrady", attitude="estimated",
                                  attitude_file=att, catalog=hipparcos, epoch=EPOCH,
                                  pixels=PixelGeometry(F, C),
                                  calibration=out / "calibration.json")
    assert again.values["ppx"] == first["parameters"]["ppx"]["value"]
    assert again.status["ppx"] == "fixed" and again.layout.n_free_global == 0
    assert again.quality.chi2_in_band
    assert main(["calibrate", str(d / "bc_off.csv"), "--model", "focal-plane", "--order", "3",
                 "--epoch",
                 EPOCH, "--free", "ppx", "--focal-px", str(F), "--centre", f"{C[0]},{C[1]}",
                 "--out", str(tmp_path / "poly")]) == 2
    assert "--free ppx: with the polynomial distortion" in capsys.readouterr().err


def test_a_brown_conrady_file_with_an_unknown_parameter_is_named(simulated, hipparcos,
                                                                  tmp_path):
    # was "a calibration of order None with zz ... give --order None"
    import json

    _, sl, att = simulated
    kw = dict(distortion="brown-conrady", attitude="estimated", attitude_file=att,
              catalog=hipparcos, epoch=EPOCH, pixels=PixelGeometry(F, C))
    first = calibrate_focal_plane(sl, **kw).to_json()
    first["parameters"]["zz"] = {"value": 1.0, "fixed": False}
    path = tmp_path / "c.json"
    path.write_text(json.dumps(first))
    with pytest.raises(InputError) as err:
        calibrate_focal_plane(sl, calibration=path, **kw)
    text = str(err.value)
    assert "a Brown-Conrady calibration with zz, which the Brown-Conrady camera" in text
    assert "None" not in text and "--order" not in text
