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
