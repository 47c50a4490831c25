"""Detection: matched-filter threshold, connected components and the cuts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from alignest.images.detection import detect_stars, expected_noise_peaks, filter_noise_factor
from alignest.images.render import render_stars


def test_filter_noise_factor_is_the_noise_of_filtered_white_noise():
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(600, 600))
    for s in (0.7, 1.0, 2.0):
        measured = gaussian_filter(noise, s, mode="nearest", truncate=3.0)[20:-20, 20:-20].std()
        assert filter_noise_factor(s) == pytest.approx(measured, rel=0.02)
    assert filter_noise_factor(0) == 1.0


def test_threshold_is_in_sigma_of_the_filtered_noise():
    """Pure noise: at 3 sigma many components, at 5 sigma (nearly) none."""
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 10.0, (400, 400))
    sigma = np.full(noise.shape, 10.0)
    assert detect_stars(noise, sigma, threshold_sigma=3.0).n_components > 50
    assert detect_stars(noise, sigma, threshold_sigma=5.0).n_components <= 1


def test_cuts_and_saturation_flag():
    rng = np.random.default_rng(2)
    xs, ys = [50.0, 150.0, 250.0], [60.0, 60.0, 60.0]
    r = render_stars((200, 320), xs, ys, [3000.0, 3000.0, 4e5], sigma=1.0, background=0.0,
                     read_noise=5.0, gain=None, saturation=2000.0, rng=rng)
    data = r.data.copy()
    data[150, 40] = 800.0  # hot pixel
    data[150, 100:140] += 150.0  # streak
    data[120:190, 200:300] += 60.0  # a 7000-pixel glow
    noise = np.full(data.shape, 5.0)
    det = detect_stars(data, noise, saturated_mask=data >= 2000.0, max_pixels=2000)
    assert sorted(det.col.tolist()) == [50, 150, 250]
    assert det.saturated.tolist() == [c == 250 for c in det.col]
    assert det.rejected["hot_pixel"] == 1
    assert det.rejected["elongated"] == 1
    assert det.rejected["too_large"] == 1
    assert det.labels[150, 40] > 0 and det.n_components == 6
    assert np.all(det.snr > 5)


@pytest.mark.parametrize("filter_sigma, thresholds", [(1.0, (2.0, 3.0, 3.5)),
                                                     (1.5, (2.0, 3.0))])
def test_expected_noise_peaks_match_pure_noise(filter_sigma, thresholds):
    """The noise peaks that pass the size cut, counted on 2.4 Mpx of pure Gaussian noise,
    are what :func:`expected_noise_peaks` says, within 20 % (measured: 13-15 % high with the
    default 1-px filter, 6 % low to 8 % high with 1.5 px)."""
    rng = np.random.default_rng(3)
    counts = dict.fromkeys(thresholds, 0)
    n_pixels = 0
    for _ in range(3):
        noise = rng.normal(0.0, 10.0, (768, 1024))
        sigma = np.full(noise.shape, 10.0)
        n_pixels += noise.size
        for u in counts:
            det = detect_stars(noise, sigma, threshold_sigma=u, filter_sigma=filter_sigma)
            counts[u] += det.n_components - det.rejected["too_small"] - det.rejected["too_large"]
    for u, n in counts.items():
        assert n == pytest.approx(expected_noise_peaks(n_pixels, u, filter_sigma=filter_sigma),
                                  rel=0.2), u
    assert expected_noise_peaks(1e6, 5.0) < 0.01  # the default threshold: none


@pytest.mark.parametrize("lam", [0.05, 0.15, 0.5])
def test_few_counts_threshold_keeps_a_poisson_sky_below_it(lam):
    """A Poisson sky of a fraction of a count per pixel, matched-filtered: at 5 Gaussian
    sigma 70 (0.5 ADU) to 1198 (0.05 ADU) of its pixels per Mpx pass (two or three counts
    together), at the few-counts threshold about as few as Gaussian noise gives at 5
    sigma (2.9e-7 per pixel)."""
    import cv2

    from alignest.images.detection import _kernel, few_counts_threshold

    rng = np.random.default_rng(21)
    sky = rng.poisson(lam, (1000, 1000)).astype(np.float32)
    k1 = _kernel(1.0).astype(np.float32)
    filtered = cv2.sepFilter2D(sky - np.float32(lam), cv2.CV_32F, k1, k1,
                               borderType=cv2.BORDER_REPLICATE)
    sigma_f = np.sqrt(lam) * filter_noise_factor(1.0)
    u = few_counts_threshold(5.0, np.sqrt(lam))
    assert u > 6.0
    assert np.count_nonzero(filtered > 5.0 * sigma_f) > 30
    assert np.count_nonzero(filtered > u * sigma_f) <= 5


def test_few_counts_threshold_tends_to_the_gaussian_one():
    from alignest.images.detection import few_counts_threshold

    values = [few_counts_threshold(5.0, s) for s in (0.23, 0.4, 0.7, 2.0, 10.0)]
    assert all(a > b for a, b in zip(values[:-1], values[1:], strict=True))
    assert 5.0 <= values[-1] < 5.2
    assert few_counts_threshold(5.0, 0.0) == 5.0
