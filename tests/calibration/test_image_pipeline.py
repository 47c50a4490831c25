"""The image pipeline (alignest.calibration.image_pipeline) on rendered star images with known
truth: Hipparcos stars through a Brown-Conrady lens with a known PSF, 16-bit monochrome and
an 8-bit colour JPEG with a Bayer mosaic; the camera recovered within 4 sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest

from alignest.calibration.image_pipeline import a_priori_camera, calibrate_images, images_epoch
from alignest.errors import InputError
from alignest.simulation.sky_images import SkyCamera, render_sky_image, write_sky_image
from alignest.simulation.star_tracker import pointing_attitude

EPOCH = 2019.57  # the ESA images' epoch: one pattern database for all image tests
FOV = 11.4
W, H = 800, 600
F0 = 0.5 * W / math.tan(math.radians(FOV) / 2)
# the true camera: focal length 0.8 % longer than --fov-deg says, barrel distortion of
# about 2 px at the corners, a small decentering
TRUE = SkyCamera(width=W, height=H, focal_px=F0 * 1.008,
                 distortion=(-0.3, 0.0, 0.0, 2e-4, -1e-4))
POINTINGS = ((285.0, 5.0, 30.0), (100.0, -20.0, -60.0))


@pytest.fixture(scope="module")
def hip():
    from alignest.stars.readers import read_hipparcos

    return read_hipparcos()


@pytest.fixture(scope="module")
def mono_images(hip, tmp_path_factory):
    d = tmp_path_factory.mktemp("mono")
    rng = np.random.default_rng(3)
    paths = []
    for k, (ra, dec, roll) in enumerate(POINTINGS):
        im = render_sky_image(hip, pointing_attitude(ra, dec, roll), TRUE, epoch=EPOCH,
                              mag_limit=9.5, zero_point_adu=4e7, psf_sigma=0.8,
                              background=500.0, read_noise=5.0, gain=1.0, n_extra=100,
                              rng=rng)
        paths.append(write_sky_image(d / f"sky{k}.png", im))
    return paths


def test_a_priori_camera_and_epoch():
    f, c = a_priori_camera(11.4, 1024, 768)
    assert f == pytest.approx(512 / math.tan(math.radians(5.7))) and c == (511.5, 383.5)
    assert images_epoch(["2020-01-01T00:00:00", None], None)[0] == pytest.approx(2020.0, abs=3e-3)
    assert "with one" in images_epoch(["2020-01-01", None], None)[1]
    assert images_epoch([None], "2019-07-29")[1] == "--epoch"
    with pytest.raises(InputError, match="give --epoch DATE"):
        images_epoch([None, None], None)


@pytest.mark.slow
def test_rendered_images_give_back_the_camera_within_4_sigma(mono_images, lis_cache_dir):
    """Brown-Conrady camera (principal point held at the image centre, the truth's): the
    focal length and k1, k2, k3, p1, p2 within 4 sigma of the lens that drew the images."""
    res = calibrate_images(mono_images, fov_deg=FOV, epoch=EPOCH, distortion="brown-conrady",
                           cache_dir=lis_cache_dir)
    cal = res.calibration
    assert len(res.identification.solved) == 2 and not res.warnings
    assert res.focal_px == pytest.approx(F0)
    it = cal.intrinsics
    assert abs(it.focal_px - TRUE.focal_px) < 4 * it.focal_px_sigma
    assert it.focal_px_sigma < 0.5
    for name, truth in zip(("k1", "k2", "k3", "p1", "p2"), TRUE.distortion, strict=True):
        assert abs(cal.values[name] - truth) < 4 * cal.sigma[name], name
    assert cal.sigma["k1"] < 0.05
    # the re-identification found the fainter stars, and settled
    reid = res.reidentified
    assert reid.converged
    assert cal.n_used > 1.3 * reid.first.n_used
    assert cal.rms < 0.1
    obj = res.to_json()
    assert obj["inputs"] == "images" and obj["n_frames"] == 2
    assert [im["identified"] for im in obj["images"]] == [True, True]
    assert obj["field"]["focal_px_apriori"] == pytest.approx(F0)
    assert obj["reidentification"]["converged"] is True


@pytest.mark.slow
def test_a_single_colour_jpeg_with_a_bayer_mosaic(hip, tmp_path, lis_cache_dir):
    """One 8-bit JPEG (colour stars, RGGB mosaic demosaicked, vignetting, gamma 2.2,
    quality 90) is a valid input: a one-frame order-3 fit whose predictions are within a
    tenth of a pixel of the true star positions."""
    rng = np.random.default_rng(8)
    ra, dec, roll = POINTINGS[0]
    im = render_sky_image(hip, pointing_attitude(ra, dec, roll), TRUE, epoch=EPOCH,
                          mag_limit=9.5, zero_point_adu=3e6, psf_sigma=1.0, background=300.0,
                          read_noise=3.0, gain=0.5, vignetting=0.3, colour=True, bayer=True,
                          white=30000.0, gamma=2.2, n_extra=150, rng=rng)
    path = write_sky_image(tmp_path / "colour.JPG", im, quality=90)
    res = calibrate_images([path], fov_deg=FOV, epoch=EPOCH, order=3, cache_dir=lis_cache_dir)
    cal = res.calibration
    assert res.extractions[0].image.colour and res.extractions[0].image.format == "jpeg"
    assert len(cal.frames) == 1 and cal.n_used > 60
    truth = {str(hip.ids[r]): (x, y) for r, x, y in zip(im.catalog_rows, im.x, im.y,
                                                       strict=True)}
    used = [r for r in cal.residuals if not r.discarded]
    err = np.array([[r.x_model - truth[r.catalog_id][0], r.y_model - truth[r.catalog_id][1]]
                    for r in used])
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.1


@pytest.mark.slow
def test_a_rough_fov_changes_no_result(lis_cache_dir):
    """Review 4, item 4: one ESA image at --fov-deg 10.4, 11.4 and 12.5 (the field is
    11.42 degrees). The fit was the same but rms_arcsec followed the a priori focal length
    (5.79 / 6.35 / 6.97 arcsec) and so did the detector edge of the "not determined in
    practice" rule. Now the calibration starts from the lost-in-space focal length and
    both come from the fitted one: the same rms_arcsec and the same warnings."""
    from pathlib import Path

    from alignest.stars.lost_in_space import open_database

    esa = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "esa_tetra3"
           / "2019-07-29T204726_Alt40_Azi-135_Try1.tiff").resolve()
    if not esa.is_file():
        pytest.skip(f"the ESA images are not present ({esa}; ../shared is not shipped)")
    db = open_database("hipparcos", min_fov_deg=9.3, max_fov_deg=13.8, epoch="2019-07-29",
                       cache_dir=lis_cache_dir, notify=None)
    runs = {fov: calibrate_images([esa], fov_deg=fov, epoch="2019-07-29", order=3,
                                  database=db, cache_dir=lis_cache_dir)
            for fov in (10.4, 11.4, 12.5)}
    cals = {fov: r.calibration for fov, r in runs.items()}
    ref = cals[11.4]
    f_fit = ref.intrinsics.focal_px
    assert f_fit == pytest.approx(5114, abs=10)
    # the angle of the RMS through the fitted focal length
    assert ref.rms_arcsec == pytest.approx(ref.rms / f_fit * 180 / math.pi * 3600, rel=1e-3)
    for fov, cal in cals.items():
        r = runs[fov]
        assert r.focal_px == pytest.approx(512 / math.tan(math.radians(fov / 2)))
        assert r.focal_px_start == pytest.approx(r.identification.focal_px())
        assert cal.pixels.focal_px == pytest.approx(r.focal_px_start)
        assert cal.rms_arcsec == pytest.approx(ref.rms_arcsec, rel=1e-6), fov
        assert cal.rms == pytest.approx(ref.rms, rel=1e-6)
        assert cal.intrinsics.focal_px == pytest.approx(f_fit, rel=1e-6)
        assert list(cal.warnings) == list(ref.warnings), fov
        assert r.to_json()["field"]["focal_px_start"] == pytest.approx(r.focal_px_start)


@pytest.mark.slow  # the pattern database of the session (1.7 s of CPU)
def test_too_few_stars_advice_is_what_a_calibrate_user_can_do(hip, tmp_path, lis_cache_dir):
    """Four stars (tetra3rs: too few): ``alignest identify``'s reason suggests its own
    ``--max-false-positive``; ``calibrate IMAGE...`` has no such option, so its message
    says how to get there (extract, identify with the option, calibrate the list)."""
    from alignest.calibration.image_pipeline import CALIBRATE_THRESHOLD_ADVICE
    from alignest.stars.lost_in_space import THRESHOLD_ADVICE

    im = render_sky_image(hip, pointing_attitude(285.0, 5.0, 30.0), TRUE, epoch=EPOCH,
                          mag_limit=5.5, zero_point_adu=4e7, psf_sigma=0.8, background=500.0,
                          read_noise=5.0, gain=1.0, n_extra=0, rng=np.random.default_rng(5))
    path = write_sky_image(tmp_path / "sparse.png", im)
    with pytest.raises(InputError) as info:
        calibrate_images([path], fov_deg=FOV, epoch=EPOCH, order=3, cache_dir=lis_cache_dir)
    text = str(info.value)
    assert text.startswith(f"none of the 1 image(s) was identified: {path}: too few blips (4) "
                           "for tetra3rs's pattern search")
    assert "more stars are needed" in text and CALIBRATE_THRESHOLD_ADVICE in text
    assert THRESHOLD_ADVICE not in text and "alignest identify STARS.csv" in text
    assert "--max-false-positive P" in text
