"""Two of the real ESA night-sky images (../shared/data/esa_tetra3; skipped without it):
extraction finds the stars a plate solver identifies, with centroids that fit a camera
better than tetra3rs's own (the scratch measurement is in docs/images.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from alignest.images import extract_images, extraction_starlist

REPO = Path(__file__).resolve().parents[2]
ESA = (REPO / ".." / "shared" / "data" / "esa_tetra3").resolve()
NAMES = ("2019-07-29T204726_Alt40_Azi-135_Try1.tiff", "2019-07-29T204726_Alt60_Azi135_Try1.tiff")


@pytest.fixture(scope="module")
def extractions():
    files = [ESA / n for n in NAMES]
    if not all(f.is_file() for f in files):
        pytest.skip(f"the ESA images are not present in {ESA} (../shared is not shipped "
                    "with the repository)")
    return extract_images(files)


@pytest.mark.slow
def test_esa_extraction(extractions):
    """Sizes, noise and PSF as the README of the data describes them (1024 x 768, 16-bit,
    undersampled stars), no warnings, and the faint limit of a 5-sigma threshold."""
    for ex in extractions:
        assert (ex.image.width, ex.image.height, ex.image.dtype) == (1024, 768, "uint16")
        assert ex.saturation == 65535.0 and not ex.warnings
        s = ex.summary()
        assert 0.5 < s["psf_sigma_px"] < 0.75
        assert 100 < s["noise"] < 200
        assert ex.snr.min() >= 5.0 and np.median(ex.sigma) < 0.2
    assert [len(e) for e in extractions][0] >= 60 and len(extractions[1]) >= 250


@pytest.mark.slow
def test_esa_stars_are_identified_with_a_pinhole_fit_below_tetra3rs(extractions, tmp_path,
                                                                     monkeypatch):
    """Lost-in-space identification of the extracted stars (alignest identify's Python
    API): both frames solved with at least 60 / 110 stars, and the pinhole (no distortion)
    RMS of the identified stars below tetra3rs's own figure on these images (0.25, 0.20
    px with its extractor, docs/images.md)."""
    pytest.importorskip("tetra3rs")
    from alignest.stars.lost_in_space import CACHE_ENV, identify_lost_in_space

    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    sl = extraction_starlist(extractions)
    res = identify_lost_in_space(sl, fov_deg=11.4, image_size=(1024, 768),
                                 epoch="2019-07-29", frames=[0, 1], notify=None)
    f0, f1 = res.frames
    assert f0.solved and f1.solved
    assert f0.matches >= 60 and f1.matches >= 110
    assert f0.rms_px < 0.24 and f1.rms_px < 0.19


@pytest.mark.slow
def test_esa_saturated_stars_sigmas_cover_their_held_out_residuals(lis_cache_dir):
    """The 8 ESA images through the one-command pipeline and the leave-one-image-out:
    the saturated stars' held-out residuals over ``sqrt(sigma^2 + floor^2)`` have
    ``chi^2/dof`` 7.2 with their formal sigmas (0.009-0.013 px against residuals of 0.07
    px per axis) and 0.6-0.7 with the wing term (docs/images.md, "Saturated stars")."""
    import functools

    from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
    from alignest.calibration.focal_plane.holdout import leave_one_frame_out
    from alignest.calibration.image_pipeline import calibrate_images
    from alignest.stars.lost_in_space import open_database

    pytest.importorskip("tetra3rs")
    paths = sorted(ESA.glob("*.tiff"))
    if len(paths) != 8:
        pytest.skip(f"the 8 ESA images are not present in {ESA}")
    db = open_database("hipparcos", min_fov_deg=9.3, max_fov_deg=13.8, epoch="2019-07-29",
                       cache_dir=lis_cache_dir, notify=None)
    run = calibrate_images(paths, fov_deg=11.4, epoch="2019-07-29", order=3, database=db,
                           cache_dir=lis_cache_dir)
    final = run.reidentified.starlist
    calibrate = functools.partial(
        calibrate_focal_plane, order=3, attitude="estimated",
        catalog=run.reidentified.calibration.catalog_name, epoch=run.epoch,
        pixels=PixelGeometry(run.focal_px, run.centre), detector_px=run.image_size,
        fov_deg=11.4)
    loo = leave_one_frame_out(final, calibrate)
    saturated = np.concatenate([e.saturated for e in run.extractions])[run.inside]
    z2, n_sat = [], 0
    for f in loo.frames:
        rows = f.rows[f.used]
        sat = saturated[rows]
        cov = final.covariance[rows][sat] + f.floor ** 2 * np.eye(2)
        r = f.residuals[f.used][sat]
        z2.append(np.einsum("ni,nij,nj->n", r, np.linalg.inv(cov), r))
        n_sat += int(sat.sum())
    z2 = np.concatenate(z2)
    assert n_sat >= 8
    chi2_dof = z2.sum() / (2 * n_sat)
    print(f"saturated stars held out: {n_sat}, chi2/dof {chi2_dof:.3f}")
    assert 0.5 < chi2_dof < 2.0
