"""Re-identification through the fitted camera (issue 11 item 4): a simulated star camera
with a strong barrel distortion, the bright stars identified (as a lost-in-space solve
would), the faint ones -- many near the corners, where the distortion moves them by
several pixels -- found by predicting through the first calibration's fitted model."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane.reidentify import (
    calibrate_reidentified,
    predict_catalog_stars,
    reidentify,
)
from alignest.simulation.sky_images import SkyCamera, project_catalog
from alignest.simulation.star_tracker import pointing_attitude
from alignest.stars.starlist import StarList

EPOCH = 2020.0
K1 = -0.5  # barrel: about 5 px at the corners of a 1024 x 768 image at f = 5100 px
CAMERA = SkyCamera(width=1024, height=768, focal_px=5100.0, distortion=(K1, 0, 0, 0, 0))
POINTINGS = ((83.0, -5.0, 10.0), (280.0, 35.0, -40.0), (150.0, 60.0, 100.0))
SIGMA = 0.08  # px per axis
GIVEN_MAG = 7.0  # the "lost-in-space" identifications: stars to this magnitude
FAINT_MAG = 9.5


@pytest.fixture(scope="module")
def hip():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="module")
def sky(hip):
    """Blips of three frames: catalog stars to FAINT_MAG (true identity kept aside), only
    those to GIVEN_MAG identified, plus 40 fake blips per frame (stars in no catalog)."""
    rng = np.random.default_rng(5)
    xs, ys, frames, truth, given, mags = [], [], [], [], [], []
    for k, (ra, dec, roll) in enumerate(POINTINGS):
        att = pointing_attitude(ra, dec, roll)
        rows, xy, mag = project_catalog(hip, att, CAMERA, epoch=EPOCH, mag_limit=FAINT_MAG)
        xy = xy + rng.normal(0.0, SIGMA, xy.shape)
        fake = np.column_stack([rng.uniform(0, 1023, 40), rng.uniform(0, 767, 40)])
        n = rows.size
        xs += list(xy[:, 0]) + list(fake[:, 0])
        ys += list(xy[:, 1]) + list(fake[:, 1])
        frames += [k] * (n + 40)
        ids = [str(hip.ids[r]) for r in rows]
        truth += ids + [""] * 40
        given += [i if m <= GIVEN_MAG else "" for i, m in zip(ids, mag, strict=True)] + [""] * 40
        mags += list(mag - 16.0 + rng.normal(0, 0.1, n)) + list(rng.uniform(-7.5, -6, 40))
    n = len(xs)
    sl = StarList(x=xs, y=ys, star=given, frame=np.array(frames, dtype=object),
                  sigma=np.full(n, SIGMA), sigma_x=np.full(n, SIGMA), sigma_y=np.full(n, SIGMA),
                  rho_xy=np.zeros(n), extra={"mag": np.array([f"{m:.3f}" for m in mags])})
    return sl, np.array(truth, dtype=object)


def _calibrate(hip):
    return functools.partial(calibrate_focal_plane, order=3, attitude="estimated", catalog=hip,
                             epoch=EPOCH, pixels=PixelGeometry(CAMERA.focal_px, (511.5, 383.5)))


def _corner(sl: StarList) -> np.ndarray:
    r = np.hypot(sl.x - 511.5, sl.y - 383.5) / np.hypot(511.5, 383.5)
    return r > 0.75


@pytest.fixture(scope="module")
def result(sky, hip):
    sl, _ = sky
    return calibrate_reidentified(sl, _calibrate(hip), hip, image_size=(1024, 768))


def test_reidentification_finds_the_faint_corner_stars_and_no_wrong_one(sky, result):
    sl, truth = sky
    final = result.reidentified if hasattr(result, "reidentified") else result
    got = np.asarray(final.starlist.star, dtype=object)
    catalog_blip = truth != ""
    assert result.converged and 1 < len(result.rounds) <= 3
    # not one blip named wrongly; fakes stay unnamed
    named = got != ""
    assert np.all(got[named & catalog_blip] == truth[named & catalog_blip])
    assert np.sum(named & ~catalog_blip) <= 1  # a chance coincidence at most
    # nearly every catalog star found, the corners included
    assert np.mean(named[catalog_blip]) > 0.97
    corner = _corner(sl) & catalog_blip
    assert corner.sum() > 30 and np.mean(named[corner]) > 0.95
    # the first calibration had only the bright stars
    assert result.first.n_used < 0.6 * result.calibration.n_used


def test_pinhole_matching_misses_the_corners_the_fitted_model_finds(sky, hip, result):
    """The identification with the a priori (pinhole) prediction, calibrate's --match-radius,
    leaves the distorted corners unmatched at the same 1 px radius."""
    sl, truth = sky
    pin = _calibrate(hip)(sl, match_radius=1.0, mag_limit=FAINT_MAG)
    pin_named = np.zeros(len(sl), dtype=bool)
    for m in pin.identifications:
        if m.status == "matched":
            pin_named[m.row] = True
    pin_named |= sl.identified
    corner = _corner(sl) & (truth != "")
    reid_named = np.asarray(result.starlist.star, dtype=object) != ""
    assert np.mean(pin_named[corner]) < 0.7 * np.mean(reid_named[corner])


def test_prediction_goes_through_the_fitted_distortion(sky, hip, result):
    """The predicted catalog stars are where the true camera puts them (the true, noiseless
    positions: rendered through the Brown-Conrady lens), to a small fraction of the noise."""
    cal = result.calibration
    preds = predict_catalog_stars(cal, hip, image_size=(1024, 768), mag_limit=FAINT_MAG)
    errs = []
    for p, (ra, dec, roll) in zip(preds, POINTINGS, strict=True):
        att = pointing_attitude(ra, dec, roll)
        rows, xy, _ = project_catalog(hip, att, CAMERA, epoch=EPOCH, mag_limit=FAINT_MAG)
        where = {int(r): i for i, r in enumerate(rows)}
        common = [i for i, r in enumerate(p.catalog_rows) if int(r) in where]
        assert len(common) > 0.95 * rows.size
        errs.append(p.xy[common] - xy[[where[int(p.catalog_rows[i])] for i in common]])
    e = np.concatenate(errs)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.25 * SIGMA


def test_the_recovered_distortion_is_the_lens_within_4_sigma(result):
    """x' = x (1 + k1 r^2) is the order-3 polynomial a30 = a12 = b21 = b03 = k1 (the a priori
    focal length is the true one, the principal point the centre): recovered within 4
    sigma, every other coefficient within 4 sigma of 0."""
    cal = result.calibration
    for name in cal.names:
        if cal.status[name] != "free":
            continue
        truth = K1 if name in ("a30", "a12", "b21", "b03") else 0.0
        assert abs(cal.values[name] - truth) < 4 * cal.sigma[name], name


def test_a_blip_of_the_wrong_brightness_is_refused(sky, hip, result):
    sl, truth = sky
    mags = np.array(sl.extra["mag"], dtype=float)
    # the faintest identified catalog star of frame 0 made 6 magnitudes brighter
    rows = np.flatnonzero((np.asarray(sl.frame) == 0) & (truth != "") & ~sl.identified)
    i = int(rows[np.argmax(mags[rows])])
    mags[i] -= 6.0
    bad = StarList(x=sl.x, y=sl.y, star=sl.star, frame=sl.frame, sigma=sl.sigma,
                   sigma_x=sl.sigma_x, sigma_y=sl.sigma_y, rho_xy=sl.rho_xy,
                   extra={"mag": np.array([f"{m:.3f}" for m in mags])})
    out, rec = reidentify(result.calibration, bad, hip, image_size=(1024, 768))
    assert out.star[i] == "" and rec.statuses.get("brightness", 0) >= 1
    assert rec.mag_slope == pytest.approx(1.0, abs=0.05)
    good, _ = reidentify(result.calibration, sl, hip, image_size=(1024, 768))
    assert good.star[i] == truth[i]


def test_a_capped_iteration_says_so(sky, hip):
    sl, _ = sky
    res = calibrate_reidentified(sl, _calibrate(hip), hip, image_size=(1024, 768),
                                 max_rounds=1)
    assert not res.converged and len(res.rounds) == 1
    assert res.notes and "did not settle in 1 rounds" in res.notes[0]
    assert res.to_json()["converged"] is False
