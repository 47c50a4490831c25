"""The synthetic star-image renderer: its truth is what it draws."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.images.render import render_stars, star_field_positions


def _moments(img, x0, y0, half=12):
    r0, c0 = int(round(y0)), int(round(x0))
    sub = img[r0 - half:r0 + half + 1, c0 - half:c0 + half + 1]
    yy, xx = np.mgrid[r0 - half:r0 + half + 1, c0 - half:c0 + half + 1]
    tot = sub.sum()
    mx, my = (sub * xx).sum() / tot, (sub * yy).sum() / tot
    cxx = (sub * (xx - mx) ** 2).sum() / tot
    cyy = (sub * (yy - my) ** 2).sum() / tot
    cxy = (sub * (xx - mx) * (yy - my)).sum() / tot
    return tot, mx, my, np.array([[cxx, cxy], [cxy, cyy]])


@pytest.mark.parametrize("theta, oversample", [(0.0, 8), (0.6, 16)])
def test_expected_image_has_the_true_flux_centre_and_shape(theta, oversample):
    """Noiseless: the star's flux, its centroid and its second moments are the truth
    (pixel integration adds 1/12 px^2 to each axis's variance)."""
    r = render_stars((60, 70), [33.3], [27.8], [5000.0], sigma=(1.6, 0.9), theta=theta,
                     background=10.0, read_noise=0.0, gain=None, oversample=oversample)
    star = r.expected - r.background
    tot, mx, my, cov = _moments(star, 33.3, 27.8)
    assert tot == pytest.approx(5000.0, rel=2e-4)
    assert mx == pytest.approx(33.3, abs=2e-3) and my == pytest.approx(27.8, abs=2e-3)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    truth = rot @ np.diag([1.6 ** 2, 0.9 ** 2]) @ rot.T + np.eye(2) / 12.0
    np.testing.assert_allclose(cov, truth, atol=5e-3 if theta else 1e-3)
    assert np.array_equal(r.data, r.expected)


def test_noise_has_the_stated_variance():
    rng = np.random.default_rng(0)
    r = render_stars((200, 200), [], [], [], background=400.0, read_noise=6.0, gain=2.0,
                     rng=rng)
    # photon noise of 400 ADU * 2 e/ADU = 800 e -> 400/2 ADU^2 = 200; read noise 36
    assert r.data.var() == pytest.approx(200.0 + 36.0, rel=0.03)
    assert r.data.mean() == pytest.approx(400.0, abs=0.2)


def test_saturation_hot_pixels_and_integer_type():
    r = render_stars((40, 40), [20.0], [20.0], [1e6], sigma=1.0, background=50.0,
                     read_noise=1.0, gain=None, saturation=4095.0, hot_pixels=[[5, 7]],
                     dtype="uint16", rng=np.random.default_rng(1))
    assert r.data.dtype == np.uint16
    assert r.data.max() == 4095 and r.data[20, 20] == 4095
    assert r.data[7, 5] == 4095 and r.hot_pixels.tolist() == [[5, 7]]
    assert np.array_equal(r.data, np.rint(r.data))


def test_bad_arguments():
    with pytest.raises(InputError, match="sigma must be > 0"):
        render_stars((10, 10), [5.0], [5.0], [1.0], sigma=0.0)
    with pytest.raises(InputError, match="one shape"):
        render_stars((10, 10), [5.0, 6.0], [5.0], [1.0])


def test_star_field_positions_respect_margin_and_separation():
    xy = star_field_positions((300, 400), 60, margin=10.0, min_separation=15.0,
                              rng=np.random.default_rng(2))
    assert xy.shape == (60, 2)
    assert xy[:, 0].min() >= 10 and xy[:, 0].max() <= 389
    assert xy[:, 1].min() >= 10 and xy[:, 1].max() <= 289
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(60) * 1e9
    assert d.min() >= 15.0
