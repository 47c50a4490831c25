"""The noise model sigma^2 = C + floor^2 I of a focal-plane calibration: the covariance
columns, the floor estimated so that chi2 = dof, a given floor, and the sigma-only path."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane.noise import (
    chi2_with_floor,
    floor_for_dof,
    parse_noise_floor,
)
from alignest.errors import InputError
from alignest.simulation.star_tracker import parse_starlist_scenario, simulate_starlist
from alignest.stars.attitude_file import read_attitude_file, write_attitude_file
from alignest.stars.starlist import StarList, read_starlist, write_starlist

F, C = 3000.0, (1023.5, 1023.5)
EPOCH = "2026-03-01"
FLOOR = 0.08  # px per axis, the truth
SCENARIO = """
[scenario]
name = "floor"
seed = 21
[sensor]
fov_deg = 20.0
mag_limit = 6.0
noise_deg = 1e-9
distortion_order = 3
max_stars_per_frame = 40
min_stars_per_frame = 10
focal_px = 3000.0
centre_px = [1023.5, 1023.5]
[truth]
theta_deg = [0.03, -0.02, 0.06]
[truth.distortion]
a10 = 3.0e-4
b01 = 2.0e-4
a30 = -3.0e-3
a12 = -3.0e-3
b21 = -3.0e-3
b03 = -3.0e-3
[frames]
count = 30
[observation]
epoch = "2026-03-01"
"""


@pytest.fixture(scope="module")
def hipparcos():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


def _covariances(rng, n):
    """Formal PSF-fit-like covariances: 0.03-0.12 px per axis, correlated up to 0.6."""
    sx = rng.uniform(0.03, 0.12, n)
    sy = rng.uniform(0.03, 0.12, n)
    rho = rng.uniform(-0.6, 0.6, n)
    cov = np.empty((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = sx**2, sy**2
    cov[:, 0, 1] = cov[:, 1, 0] = rho * sx * sy
    return sx, sy, rho, cov


@pytest.fixture(scope="module")
def floored(tmp_path_factory, hipparcos):
    """A star list whose true noise is C_i + FLOOR^2 I, its columns stating only C_i."""
    d = tmp_path_factory.mktemp("floor")
    sim = simulate_starlist(parse_starlist_scenario(SCENARIO, "floor.toml"), catalog=hipparcos)
    sl0 = sim.starlist
    rng = np.random.default_rng(7)
    n = len(sl0)
    sx, sy, rho, cov = _covariances(rng, n)
    true = cov + FLOOR**2 * np.eye(2)
    noise = np.einsum("rij,rj->ri", np.linalg.cholesky(true), rng.normal(size=(n, 2)))
    sl = StarList(x=sl0.x + noise[:, 0], y=sl0.y + noise[:, 1], star=sl0.star,
                  frame=sl0.frame, sigma_x=sx, sigma_y=sy, rho_xy=rho)
    path = write_starlist(d / "floor.csv", sl)
    att = read_attitude_file(write_attitude_file(d / "floor_att.csv", sim.labels,
                                                 sim.apriori))
    return sim, read_starlist(path), att, true


def test_floor_for_dof_root_and_edge_cases():
    rng = np.random.default_rng(0)
    n = 4000
    _, _, _, cov = _covariances(rng, n)
    true = cov + 0.05**2 * np.eye(2)
    r = np.einsum("rij,rj->ri", np.linalg.cholesky(true), rng.normal(size=(n, 2)))
    f = floor_for_dof(r, cov, 2 * n)
    assert chi2_with_floor(r, cov, f) == pytest.approx(2 * n, rel=1e-9)
    # delta method: sigma(f^2) = sqrt(2 dof) / sum tr(Sigma^-1)
    s_t = np.sqrt(4 * n) / np.sum(np.trace(np.linalg.inv(true), axis1=1, axis2=2))
    assert abs(f**2 - 0.05**2) < 4 * s_t
    # the stated covariances already explain the scatter: floor 0
    small = np.einsum("rij,rj->ri", np.linalg.cholesky(cov), rng.normal(size=(n, 2))) * 0.9
    assert floor_for_dof(small, cov, 2 * n) == 0.0
    assert floor_for_dof(np.zeros((3, 2)), cov[:3], 2) == 0.0
    with pytest.raises(InputError, match="degrees of freedom"):
        floor_for_dof(r, cov, 0)
    # chi2 decreases with the floor
    vals = [chi2_with_floor(r, cov, t) for t in (0.0, 0.01, 0.05, 0.2)]
    assert all(a > b for a, b in zip(vals, vals[1:], strict=False))


def test_floor_is_estimated_by_default_with_covariance_columns(floored, hipparcos):
    sim, sl, att, true = floored
    assert sl.covariance is not None
    cal = calibrate_focal_plane(sl, order=3, attitude="estimated", catalog=hipparcos,
                                epoch=EPOCH, pixels=PixelGeometry(F, C))
    noise = cal.noise
    assert noise.weights == "covariance" and noise.source == "estimated" and noise.converged
    assert 1 < noise.iterations < 10
    floor_px = noise.floor * F
    # its sigma by the delta method on the used rows' true covariances (px^2)
    used = np.array([not r.discarded for r in cal.residuals])
    dof = cal.estimate.dof
    s_t = np.sqrt(2 * dof) / np.sum(np.trace(np.linalg.inv(true[used]), axis1=1, axis2=2))
    s_f = s_t / (2 * FLOOR)
    print(f"floor {floor_px:.5f} px, truth {FLOOR}, sigma {s_f:.5f}; "
          f"stated chi2/dof {noise.reduced_chi2_stated:.3f}")
    assert abs(floor_px - FLOOR) < 4 * s_f
    assert s_f < 0.1 * FLOOR  # a real measurement of the floor, not noise
    # chi2 = dof by construction, and the stated covariances alone under-predict
    assert cal.estimate.chi2 / cal.estimate.dof == pytest.approx(1.0, abs=2e-3)
    assert noise.reduced_chi2_stated > 1.5
    # the estimates are honest with the floor: within 4 sigma of the truth
    for n in cal.names:
        if cal.sigma[n]:
            assert abs(cal.values[n] - sim.parameters[n]) < 4 * cal.sigma[n], n
    js = cal.to_json()
    assert js["noise_floor_px"] == pytest.approx(floor_px) and js["noise_floor"] == js[
        "noise_floor_px"]
    assert js["noise_floor_source"] == "estimated"
    assert js["noise_model"]["weights"] == "covariance"
    assert "estimated so that chi2 = dof" in cal.sigma_source


def test_given_floor_and_no_floor(floored, hipparcos):
    _, sl, att, _ = floored
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    given = calibrate_focal_plane(sl, noise_floor=FLOOR, **kw)
    assert given.noise.source == "given" and given.noise.floor * F == pytest.approx(FLOOR)
    assert given.noise.iterations == 1
    # with the true floor given the chi-square checks it: near 1, not exactly 1
    red = given.estimate.chi2 / given.estimate.dof
    assert 0.9 < red < 1.1 and red != pytest.approx(1.0, abs=1e-6)
    none = calibrate_focal_plane(sl, noise_floor=0.0, **kw)
    assert none.noise.source == "none" and none.noise.weights == "covariance"
    assert none.estimate.chi2 / none.estimate.dof > 1.5  # the stated covariances alone
    auto = calibrate_focal_plane(sl, noise_floor="auto", **kw)
    assert auto.noise.source == "estimated"
    # a larger floor widens the sigmas
    assert given.sigma["a30"] > none.sigma["a30"]


def test_sigma_only_lists_behave_as_before(tmp_path, floored, hipparcos):
    """A list with only the sigma column: no floor unless asked; with one, sigma^2 + f^2."""
    _, sl, att, _ = floored
    plain = StarList(x=sl.x, y=sl.y, star=sl.star, frame=sl.frame,
                     sigma=np.sqrt(0.5 * (sl.sigma_x**2 + sl.sigma_y**2)))
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    base = calibrate_focal_plane(plain, **kw)
    assert base.noise.weights == "sigma" and base.noise.source == "none"
    assert base.sigma_source == "the star list's sigma column (covariance not rescaled)"
    # weighted by the sigma column alone, unscaled: chi2 = sum |r|^2 / sigma^2
    assert base.scale == 1.0 and base.estimate.method == "schur-levenberg-marquardt"
    used = np.array([not r.discarded for r in base.residuals])
    r = np.array([[q.x - q.x_model, q.y - q.y_model] for q in base.residuals])
    assert base.estimate.chi2 == pytest.approx(
        float(np.sum(r[used] ** 2 / plain.sigma[used, None] ** 2)), rel=1e-9)
    assert "noise_floor" in base.to_json() and base.to_json()["noise_floor_source"] == "none"
    given = calibrate_focal_plane(plain, noise_floor=0.05, **kw)
    assert given.noise.source == "given"
    s2 = plain.sigma**2 + 0.05**2
    used = np.array([not r.discarded for r in given.residuals])
    r = np.array([[q.x - q.x_model, q.y - q.y_model] for q in given.residuals])
    assert given.estimate.chi2 == pytest.approx(float(np.sum(r[used] ** 2 / s2[used, None])),
                                                rel=1e-9)
    auto = calibrate_focal_plane(plain, noise_floor="auto", **kw)
    assert auto.noise.source == "estimated" and auto.noise.floor > 0


def test_bad_floor_options(floored, hipparcos):
    _, sl, att, _ = floored
    kw = dict(order=3, attitude="known", attitude_file=att, catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    for bad in ("-1", "nan", "lots", -0.1):
        with pytest.raises(InputError, match="--noise-floor must be 'auto' or a number"):
            calibrate_focal_plane(sl, noise_floor=bad, **kw)
    bare = StarList(x=sl.x, y=sl.y, star=sl.star, frame=sl.frame)
    with pytest.raises(InputError, match="needs stated uncertainties"):
        calibrate_focal_plane(bare, noise_floor="auto", **kw)
    assert parse_noise_floor(None, pixels=True, weights="sigma") == ("none", 0.0)
    assert parse_noise_floor(None, pixels=True, weights="covariance") == ("auto", 0.0)
    assert parse_noise_floor("0.2", pixels=True, weights="sigma") == ("given", 0.2)


@pytest.mark.slow
def test_command_line_floor(floored, tmp_path, capsys):
    import json

    from alignest.cli import main

    _, sl, att, _ = floored
    base = ["calibrate", str(sl.path), "--model", "focal-plane", "--order", "3", "--epoch",
            EPOCH, "--focal-px", str(F), "--centre", f"{C[0]},{C[1]}"]
    assert main(base + ["--out", str(tmp_path / "auto")]) == 0
    text = capsys.readouterr().out
    assert "error floor of" in text and "estimated so that chi2 = dof" in text
    obj = json.loads((tmp_path / "auto" / "calibration.json").read_text())
    assert obj["noise_floor_source"] == "estimated"
    assert abs(obj["noise_floor_px"] - FLOOR) < 0.01
    assert main(base + ["--out", str(tmp_path / "given"), "--noise-floor", "0.05",
                        "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["noise_floor_source"] == "given" and obj["noise_floor_px"] == 0.05
    assert obj["noise_model"]["given_by"] == "--noise-floor"


def test_calibration_file_carries_the_floor(floored, hipparcos, tmp_path):
    """Applying a calibration to held-out frames weights them with its floor (not a new
    estimate), so their chi2 checks the calibration's noise model."""
    import json

    _, sl, _, _ = floored
    frames = np.asarray(sl.frame, dtype=int)
    train, test = sl.subset(np.flatnonzero(frames >= 5)), sl.subset(np.flatnonzero(frames < 5))
    kw = dict(order=3, attitude="estimated", catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    cal = calibrate_focal_plane(train, **kw)
    assert cal.noise.source == "estimated"
    path = tmp_path / "calibration.json"
    path.write_text(json.dumps(cal.to_json()))
    held = calibrate_focal_plane(test, calibration=path, **kw)
    assert held.layout.n_free_global == 0 and held.order == 3
    assert held.noise.source == "given" and held.noise.floor == pytest.approx(cal.noise.floor)
    assert str(path) in held.noise.given_by and str(path) in held.sigma_source
    # the held-out chi2 is a check now, and the floor was right: near 1, not exactly 1
    red = held.estimate.chi2 / held.estimate.dof
    print(f"held-out chi2/dof {red:.3f} with the calibration's floor "
          f"{cal.noise.floor * F:.4f} px")
    assert 0.85 < red < 1.15 and held.quality.noise == "stated"
    # an explicit --noise-floor wins
    again = calibrate_focal_plane(test, calibration=path, noise_floor="auto", **kw)
    assert again.noise.source == "estimated"
    # a list without stated noise cannot take the floor: said in a note
    bare = StarList(x=test.x, y=test.y, star=test.star, frame=test.frame)
    plain = calibrate_focal_plane(bare, calibration=path, **kw)
    assert plain.noise.weights == "scatter"
    assert any("error floor is not applied" in n for n in plain.notes)
    # another --focal-px / --centre than the file's is refused: the held coefficients are
    # relative to the file's (the review: RMS 1.04 px instead of 0.07, "warnings: none")
    other = PixelGeometry(2 * F, (10.0, 20.0))
    with pytest.raises(InputError, match=r"made with --focal-px 3000.0 --centre 1023.5,1023.5; "
                                         r"given --focal-px 6000.0 --centre 10.0,20.0"):
        calibrate_focal_plane(test, calibration=path, **{**kw, "pixels": other})


def test_unidentified_blips_of_an_extracted_list_are_one_note(floored, hipparcos):
    # an extracted list (the sigma_x, sigma_y, rho_xy columns of alignest extract) always
    # has detections that match no catalog star: one note with the count, not one warning
    # per blip (740 lines on the ESA images); each blip keeps its line in the exclusions
    _, sl, _, _ = floored
    star = np.array(sl.star, dtype=object)
    blank = np.arange(0, len(sl), 37)
    star[blank] = ""
    cal = calibrate_focal_plane(sl.with_stars(star), order=3, attitude="estimated",
                                catalog=hipparcos, epoch=EPOCH, pixels=PixelGeometry(F, C))
    assert not any("unidentified blip" in w for w in cal.warnings)
    notes = [n for n in cal.quality.notes if "unidentified blip" in n]
    assert len(notes) == 1
    assert f"{blank.size} unidentified blip(s) (empty star column) not used" in notes[0]
    assert "expected in an extracted star list" in notes[0]
    assert f"and {blank.size - 3} more" in notes[0]
    js = cal.to_json()
    assert sum("unidentified blip: not used" in e for e in js["exclusions"]) == blank.size
    assert notes[0] in js["notes"]


def test_a_floor_iteration_at_its_limit_is_a_warning(floored, hipparcos, monkeypatch):
    # was only "NOT converged" inside the weights line of the report
    import alignest.calibration.focal_plane.fit as fit

    _, sl, _, _ = floored
    monkeypatch.setattr(fit, "MAX_FLOOR_ITERATIONS", 2)
    cal = calibrate_focal_plane(sl, order=3, attitude="estimated", catalog=hipparcos,
                                epoch=EPOCH, pixels=PixelGeometry(F, C))
    assert cal.noise.iterations == 2 and not cal.noise.converged
    w = [t for t in cal.warnings if t.startswith("the error floor did not converge")]
    assert len(w) == 1 and "after 2 fit/floor iterations" in w[0] and "--noise-floor" in w[0]
    assert "the last iteration asked for" in w[0]
    assert cal.to_json()["noise_model"]["converged"] is False


def test_floor_estimated_at_zero_is_judged_as_stated_noise(floored, hipparcos):
    """Review 4 item 1: sigmas five times too large with ``--noise-floor auto``. The floor
    is then at its lower bound 0, chi2 < dof is not "1 by construction", and the lower
    side of the band catches the overstated noise (as --noise-floor 0 does)."""
    _, sl, _, _ = floored
    big = StarList(x=sl.x, y=sl.y, star=sl.star, frame=sl.frame, sigma_x=5 * sl.sigma_x,
                   sigma_y=5 * sl.sigma_y, rho_xy=sl.rho_xy)
    kw = dict(order=3, attitude="estimated", catalog=hipparcos, epoch=EPOCH,
              pixels=PixelGeometry(F, C))
    auto = calibrate_focal_plane(big, **kw)
    assert auto.noise.source == "estimated" and auto.noise.floor == 0.0
    q = auto.quality
    assert q.noise == "stated" and q.noise_checked and q.band is not None
    assert q.reduced_chi2 < q.band[0] < 1.0 < q.band[1]
    assert not any("by construction" in n for n in q.notes)
    assert any("is below the" in w and "lower bound 0" in w for w in auto.warnings)
    js = auto.to_json()
    assert js["noise_checked"] is True and js["chi2_band"] == [pytest.approx(v)
                                                                for v in q.band]
    assert "OUTSIDE" in q.summary()
    # the same verdict as with the floor held at 0
    none = calibrate_focal_plane(big, noise_floor=0.0, **kw)
    assert none.quality.reduced_chi2 == pytest.approx(q.reduced_chi2, rel=1e-9)
    assert none.quality.band == pytest.approx(q.band)
    # a floor estimated above 0 still makes chi2 = dof: not checked, said so
    fitted = calibrate_focal_plane(sl, **kw)
    assert fitted.noise.floor > 0 and fitted.quality.noise == "fitted"
    assert not fitted.quality.noise_checked
    assert any("by construction" in n for n in fitted.quality.notes)
