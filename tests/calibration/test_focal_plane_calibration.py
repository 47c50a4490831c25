"""Focal-plane (star tracker) calibration: synthetic round trips, estimators, bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane_model import FramedSensorModel
from alignest.errors import InputError, InsufficientDataError
from alignest.geometry.rotations import rotation_vector_from_matrix
from alignest.instruments.shuster_lopes import sensor_chain
from alignest.simulation.star_tracker import parse_starlist_scenario, simulate_starlist
from alignest.stars.attitude_file import read_attitude_file, write_attitude_file
from alignest.stars.starlist import StarList, read_starlist, write_starlist

SCENARIO = """
[scenario]
name = "round-trip"
seed = {seed}
[sensor]
fov_deg = 20.0
mag_limit = 5.8
noise_deg = 0.001
distortion_order = 3
max_stars_per_frame = 30
min_stars_per_frame = 10
{sensor}
[truth]
theta_deg = [0.03, -0.02, 0.06]
constraints = "{constraints}"
[truth.distortion]
a10 = 3.0e-4
a01 = -8.0e-5
b01 = 2.0e-4
a20 = 5.0e-5
b11 = -4.0e-5
a30 = -3.0e-3
a12 = -3.0e-3
b21 = -3.0e-3
b03 = -3.0e-3
[frames]
count = 16
[observation]
epoch = "2026-03-01"
"""
EPOCH = "2026-03-01"


@pytest.fixture(scope="module")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


def _simulate(tmp_path, hipparcos, constraints="shuster-lopes", seed=11, sensor="",
              form="quaternion"):
    s = parse_starlist_scenario(SCENARIO.format(seed=seed, constraints=constraints,
                                                sensor=sensor), "rt.toml")
    sim = simulate_starlist(s, catalog=hipparcos)
    sl_path = write_starlist(tmp_path / f"{constraints}.csv", sim.starlist)
    att_path = write_attitude_file(tmp_path / f"{constraints}_att.csv", sim.labels,
                                   sim.apriori, form=form)
    return sim, read_starlist(sl_path), read_attitude_file(att_path)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory, hipparcos):
    d = tmp_path_factory.mktemp("focal_plane")
    return {c: _simulate(d, hipparcos, c) for c in ("shuster-lopes", "orthogonal")}


def _z_scores(cal, sim):
    """Estimate minus truth in sigmas: every free or tied global, every frame's attitude."""
    z = [(cal.values[n] - sim.parameters[n]) / cal.sigma[n] for n in cal.names
         if cal.sigma[n]]
    zf = []
    if cal.attitude_mode == "estimated":
        for fr in cal.frames:
            xi = rotation_vector_from_matrix(fr.attitude @ sim.attitude[fr.label].T)
            zf.append(xi / fr.theta_sigma)
    return np.array(z), np.array(zf).ravel()


@pytest.mark.parametrize("constraints", ["shuster-lopes", "orthogonal"])
@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_round_trip_recovers_the_truth_within_4_sigma(simulated, hipparcos, attitude,
                                                      constraints):
    sim, sl, att = simulated[constraints]
    cal = calibrate_focal_plane(
        sl, order=3, constraints=constraints, attitude=attitude, attitude_file=att,
        catalog=hipparcos, epoch=EPOCH, fov_deg=20.0 if constraints == "orthogonal" else None)
    z, zf = _z_scores(cal, sim)
    print(f"{attitude} {constraints}: globals max |z| {np.abs(z).max():.2f}, rms "
          f"{np.sqrt(np.mean(z**2)):.2f}" + (f"; frames max |z| {np.abs(zf).max():.2f}, rms "
                                             f"{np.sqrt(np.mean(zf**2)):.2f}" if zf.size else ""))
    assert np.all(np.abs(z) < 4.0), dict(zip([n for n in cal.names if cal.sigma[n]],
                                              z.round(2), strict=True))
    assert 0.5 < np.sqrt(np.mean(z**2)) < 1.6  # the sigmas are honest, not just loose
    if attitude == "estimated":
        assert len(zf) == 3 * 16 and np.all(np.abs(zf) < 4.0)
        assert 0.6 < np.sqrt(np.mean(zf**2)) < 1.4
        assert "theta1" not in cal.names
    else:
        assert set(("theta1", "theta2", "theta3")) <= set(cal.names)
    assert cal.n_used + cal.n_discarded == len(sl)
    assert cal.observability.full_rank and cal.condition_number is not None
    # the tied / fixed coefficients follow the constraint set
    if constraints == "shuster-lopes":
        assert cal.values["b10"] == cal.values["a01"] and cal.status["a00"] == "fixed"
    else:
        assert {cal.status[n] for n in ("a00", "b00", "b10")} == {"tied"}


def test_kalman_agrees_with_schur(simulated, hipparcos):
    sim, sl, _ = simulated["shuster-lopes"]
    kw = dict(order=3, attitude="estimated", catalog=hipparcos, epoch=EPOCH, reject_k=None)
    schur = calibrate_focal_plane(sl, **kw)
    kal = calibrate_focal_plane(sl, kalman=True, **kw)
    assert schur.estimate.method.startswith("schur") and kal.estimate.method == "kalman"
    for n in schur.names:
        if schur.sigma[n]:
            assert abs(kal.values[n] - schur.values[n]) < 1e-4 * schur.sigma[n], n
            assert kal.sigma[n] == pytest.approx(schur.sigma[n], rel=1e-4)
    for a, b in zip(schur.frames, kal.frames, strict=True):
        assert np.all(np.abs(a.theta - b.theta) < 1e-4 * a.theta_sigma)


def test_pixels_give_the_same_calibration(tmp_path, simulated, hipparcos):
    sim, sl, att = simulated["shuster-lopes"]
    f, c = 2500.0, (1000.5, 980.0)
    px = StarList(x=c[0] + f * sl.x, y=c[1] + f * sl.y, star=sl.star, sigma=sl.sigma * f,
                  frame=sl.frame)
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH)
    a = calibrate_focal_plane(sl, **kw)
    b = calibrate_focal_plane(px, pixels=PixelGeometry(f, c), **kw)
    assert b.units == "px" and a.units == "focal-plane units"
    for n in a.names:
        assert b.values[n] == pytest.approx(a.values[n], rel=1e-6, abs=1e-12)
    assert b.rms == pytest.approx(f * a.rms, rel=1e-6)
    assert b.rms_arcsec == pytest.approx(a.rms_arcsec, rel=1e-6)
    r = b.residuals[0]
    assert r.x == px.x[0] and abs(r.x - r.x_model) < 5 * f * 1.75e-5


def test_without_sigma_column_the_covariance_is_scaled_by_the_scatter(simulated, hipparcos):
    sim, sl, att = simulated["shuster-lopes"]
    bare = StarList(x=sl.x, y=sl.y, star=sl.star, frame=sl.frame, path=sl.path,
                    line_numbers=sl.line_numbers)
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH)
    a = calibrate_focal_plane(sl, **kw)
    b = calibrate_focal_plane(bare, **kw)
    assert "scaled by the scatter" in b.sigma_source and a.scale == 1.0
    for n in a.names:
        if a.sigma[n]:
            assert abs(b.values[n] - a.values[n]) < 1e-4 * a.sigma[n]
            assert b.sigma[n] == pytest.approx(a.sigma[n], rel=0.1)  # s close to the true noise
    assert b.scale == pytest.approx(1.0, abs=1e-6)  # weighted by the scatter of a first fit


def test_framed_model_equals_the_chain():
    rng = np.random.default_rng(4)
    frame = np.repeat(np.arange(9), rng.integers(1, 12, 9))
    rng.shuffle(frame)
    x = rng.uniform(-0.2, 0.2, (len(frame), 2))
    p = rng.normal(0.0, 1e-3, (9, 23))[frame]
    m, c = FramedSensorModel(3, frame), sensor_chain(3)
    ref = c.evaluate(x, p)
    for kw in ({}, {"input_jacobian": False}):
        ev = m.evaluate(x, p, **kw)
        assert np.allclose(ev.y, ref.y, rtol=0, atol=1e-15)
        assert np.allclose(ev.dy_dp, ref.dy_dp, rtol=0, atol=1e-14)
    assert np.allclose(m.evaluate(x, p).dy_dx, ref.dy_dx, atol=1e-14)
    sub = m.select_rows(np.arange(5, 20))
    assert np.allclose(sub.evaluate(x[5:20], p[5:20]).y, ref.y[5:20], atol=1e-15)
    p2 = p.copy()
    p2[0, 0] += 1e-3  # rows of a frame with different parameters: row by row
    assert np.allclose(m.evaluate(x, p2).y, c.evaluate(x, p2).y, atol=1e-15)


def test_outlier_is_rejected_and_reported(simulated, hipparcos):
    sim, sl, att = simulated["shuster-lopes"]
    x = np.array(sl.x)
    x[7] += 50 * 1.75e-5  # 50 sigma
    bad = StarList(x=x, y=sl.y, star=sl.star, sigma=sl.sigma, frame=sl.frame, path=sl.path,
                   line_numbers=sl.line_numbers)
    cal = calibrate_focal_plane(bad, order=3, attitude="known", attitude_file=att,
                                catalog=hipparcos, epoch=EPOCH)
    row = next(r for r in cal.residuals if r.row == 7)
    assert row.discarded and "rejected as an outlier" in row.reason
    assert cal.n_discarded >= 1


def test_attitude_file_checks(tmp_path, simulated, hipparcos):
    sim, sl, att = simulated["shuster-lopes"]
    kw = dict(order=3, attitude="known", catalog=hipparcos, epoch=EPOCH)
    tr = read_attitude_file(write_attitude_file(tmp_path / "t.csv", att.labels,
                                                np.swapaxes(att.matrices, 1, 2), form="matrix"))
    with pytest.raises(InputError, match=r"t.csv, line \d+ \(frame \d+\): the attitude differs "
                                         r"by .* deg .*the stars fit the transposed matrix"):
        calibrate_focal_plane(sl, attitude_file=tr, **kw)
    q = np.array([np.roll(r, 1) for r in
                  __import__("alignest.stars.attitude_file", fromlist=["x"]).matrix_to_quaternion(
                      att.matrices)])
    p = tmp_path / "sf.csv"
    p.write_text("frame,q1,q2,q3,q4\n" + "".join(
        f"{lab},{','.join(repr(float(v)) for v in row)}\n"
        for lab, row in zip(att.labels, q, strict=True)))
    with pytest.raises(InputError, match="scalar-first quaternion"):
        calibrate_focal_plane(sl, attitude_file=read_attitude_file(p), **kw)
    few = read_attitude_file(write_attitude_file(tmp_path / "few.csv", att.labels[:-1],
                                                 att.matrices[:-1]))
    with pytest.raises(InputError, match=r"few.csv: no attitude for frame 15 \(.*, line \d+\)"):
        calibrate_focal_plane(sl, attitude_file=few, **kw)
    extra = read_attitude_file(write_attitude_file(
        tmp_path / "extra.csv", list(att.labels) + [99], np.concatenate([att.matrices,
                                                                         att.matrices[:1]])))
    cal = calibrate_focal_plane(sl, attitude_file=extra, **kw)
    assert any("1 frame(s) without stars" in n for n in cal.notes)
    assert all(f.check_deg is not None and f.check_deg < 0.1 for f in cal.frames)
    with pytest.raises(InputError, match="--attitude known needs --attitude-file"):
        calibrate_focal_plane(sl, **kw)


def test_sparse_frames_unidentified_blips_and_options(tmp_path, simulated, hipparcos):
    sim, sl, att = simulated["shuster-lopes"]
    star = np.array(sl.star, dtype=object)
    fr3 = np.flatnonzero(np.asarray(sl.frame, dtype=int) == 3)
    star[fr3[1:]] = ""  # frame 3 keeps one identified star
    p = write_starlist(tmp_path / "sparse.csv", StarList(x=sl.x, y=sl.y, star=star,
                                                         sigma=sl.sigma, frame=sl.frame))
    sparse = read_starlist(p)
    kw = dict(order=3, catalog=hipparcos, epoch=EPOCH)
    with pytest.raises(InsufficientDataError,
                       match=rf"{p}: frame 3 \(line {fr3[0] + 2}\) has 1 identified star"):
        calibrate_focal_plane(sparse, attitude="estimated", **kw)
    cal = calibrate_focal_plane(sparse, attitude="estimated", drop_sparse_frames=True, **kw)
    assert 3 not in [f.label for f in cal.frames] and len(cal.frames) == 15
    assert any("frame 3" in e and "frame dropped" in e for e in cal.exclusions)
    assert sum("unidentified blip" in e for e in cal.exclusions) == fr3.size - 1
    cal = calibrate_focal_plane(sparse, attitude="known", attitude_file=att, **kw)
    assert 3 in [f.label for f in cal.frames]  # one star is data with a known attitude
    cal = calibrate_focal_plane(sl, attitude="known", attitude_file=att, fix={"a30": 0.0}, **kw)
    assert cal.status["a30"] == "fixed" and cal.sigma["a30"] is None
    for bad, message in ((dict(fix={"b10": 0.0}), "already keeps b10 tied"),
                         (dict(fix={"a40": 0.0}), "unknown parameter 'a40'"),
                         (dict(constraints="orthogonal"), "give --fov-deg"),
                         (dict(epoch=None), "no observation epoch"),
                         (dict(order=0), "--order must be at least 1")):
        with pytest.raises(InputError, match=message):
            calibrate_focal_plane(sl, **{**kw, "attitude": "known", "attitude_file": att,
                                         **bad})


def test_report_and_json(simulated, hipparcos):
    from alignest.calibration.focal_plane_report import format_report

    sim, sl, att = simulated["shuster-lopes"]
    cal = calibrate_focal_plane(sl, order=3, attitude="known", attitude_file=att,
                                catalog=hipparcos, epoch=EPOCH)
    obj = cal.to_json()
    assert {"parameters", "frames", "rms", "rms_arcsec", "n_used", "n_discarded", "residuals",
            "correlation", "condition_number", "observability", "constraints", "attitude",
            "units", "epoch"} <= set(obj)
    assert obj["parameters"]["b10"]["tied"] and obj["parameters"]["a00"]["fixed"]
    assert len(obj["frames"]) == 16 and len(obj["frames"][0]["quaternion"]) == 4
    text = format_report(cal)
    assert "Observability" in text and "condition number" in text and "theta1" in text
    assert cal.observability_words[0].startswith("All 20 free global parameters")


def test_too_few_stars_for_the_free_parameters_names_the_star_list(tmp_path, simulated,
                                                                   hipparcos):
    _, sl, att = simulated["shuster-lopes"]
    rows = np.flatnonzero(np.asarray(sl.frame, dtype=int) == 0)[:4]
    p = write_starlist(tmp_path / "four.csv", sl.subset(rows))
    kw = dict(order=3, catalog=hipparcos, epoch=EPOCH, attitude="known", attitude_file=att)
    with pytest.raises(InsufficientDataError, match=rf"^{re.escape(str(p))}: 4 usable star\(s\) "
                                                    r"give 8 measurements for \d+ free"):
        calibrate_focal_plane(read_starlist(p), **kw)
    with pytest.raises(InsufficientDataError, match=r"^the star list: 4 usable star\(s\)"):
        calibrate_focal_plane(StarList(x=sl.x[rows], y=sl.y[rows], star=sl.star[rows],
                                       frame=sl.frame[rows]), **kw)
