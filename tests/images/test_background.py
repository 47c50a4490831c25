"""Background and noise (photutils Background2D on a lattice, bilinear between boxes)."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.images.background import estimate_background
from alignest.images.render import render_stars, star_field_positions


def test_flat_background_and_noise_despite_stars():
    rng = np.random.default_rng(0)
    xy = star_field_positions((512, 640), 150, rng=rng)
    r = render_stars((512, 640), xy[:, 0], xy[:, 1], 2e4, sigma=1.0, background=1000.0,
                     read_noise=8.0, gain=None, rng=rng)
    b = estimate_background(r.data)
    assert b.box_size == 64 and b.level.shape == (512, 640) and b.level.dtype == np.float32
    assert b.median_level == pytest.approx(1000.0, abs=0.5)
    # 3-sigma clipping trims the Gaussian's tails: the std is ~1.5 % low
    assert b.median_noise == pytest.approx(8.0, rel=0.04)
    assert np.abs(b.level - 1000.0).max() < 2.0


def test_gradient_is_followed():
    """Vignetting-like sky (the ESA images: 1700 ADU across 1024 px, noise 150): about
    one noise sigma per box."""
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:400, 0:600]
    sky = 500.0 + 0.3 * xx - 0.2 * yy + 4e-4 * (xx - 300.0) ** 2
    data = sky + rng.normal(0.0, 20.0, sky.shape)
    b = estimate_background(data)
    inner = (slice(32, -32), slice(32, -32))  # constant beyond the outer box centres
    err = np.abs(b.level[inner] - sky[inner])
    assert np.median(err) < 0.1 * 20.0 and err.max() < 0.4 * 20.0  # corners included
    assert np.median(b.noise) == pytest.approx(20.0, rel=0.05)


def test_small_image_and_mask():
    rng = np.random.default_rng(2)
    data = rng.normal(50.0, 2.0, (60, 90))
    data[10:20, 10:20] = 1e5  # a masked blob (saturated) does not count
    mask = data > 1e4
    b = estimate_background(data, mask=mask)
    assert b.box_size == 15  # a quarter of the smaller side
    assert b.median_level == pytest.approx(50.0, abs=0.3)
    assert np.abs(b.level - 50.0).max() < 1.0


@pytest.mark.parametrize("shape, boxes", [((768, 1024), (12, 16)), ((100, 70), (1, 3)),
                                          ((50, 90), (4, 1)), ((33, 47), (1, 1))])
def test_upsample_is_bilinear_between_box_centres(shape, boxes):
    """The band-by-band interpolation equals a bilinear interpolation between the box
    centres (constant beyond the outermost ones), computed independently."""
    from scipy.interpolate import RegularGridInterpolator

    from alignest.images.background import _interpolation, _upsample

    h, w = shape
    ny, nx = boxes
    rng = np.random.default_rng(3)
    mesh = rng.normal(100.0, 10.0, boxes)
    by, bx, step = -(-h // (2 * ny)), -(-w // (2 * nx)), 2
    got = _upsample(mesh, _interpolation(h, ny, by, step), _interpolation(w, nx, bx, step))
    assert got.shape == shape and got.dtype == np.float32
    cy = np.minimum(((np.arange(ny) + 0.5) * by - 0.5) * step, h - 1.0)
    cx = np.minimum(((np.arange(nx) + 0.5) * bx - 0.5) * step, w - 1.0)
    yy = np.clip(np.arange(h, dtype=float), cy[0], cy[-1])
    xx = np.clip(np.arange(w, dtype=float), cx[0], cx[-1])
    if ny == 1 or nx == 1:  # interpolation along the other axis alone
        line = np.interp(xx, cx, mesh[0]) if ny == 1 else np.interp(yy, cy, mesh[:, 0])
        want = np.broadcast_to(line[None, :] if ny == 1 else line[:, None], shape)
    else:
        grid = RegularGridInterpolator((cy, cx), mesh)
        want = grid(np.stack(np.meshgrid(yy, xx, indexing="ij"), axis=-1))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-3)


@pytest.mark.parametrize("lam", [0.05, 0.15, 0.5])
def test_a_sky_of_few_counts_has_the_mean_and_std_of_its_counts(lam):
    """An 8-bit Poisson sky of a fraction of an ADU (review 5, #2): the median is 0 and
    clipping about it trims the sky's own tail (0 and 0.47 ADU for 0.5 ADU); the
    clipped mean and std are the sky's (0.5 and 0.707 ADU)."""
    from alignest.images.background import few_counts_step

    rng = np.random.default_rng(11)
    data = rng.poisson(lam, (480, 640)).astype(float)
    assert few_counts_step(data) == 1.0
    b = estimate_background(data)
    assert b.few_counts_step == 1.0
    assert b.median_level == pytest.approx(lam, rel=0.1)
    assert b.median_noise == pytest.approx(np.sqrt(lam), rel=0.06)
    assert np.all(b.noise_boxes > 0)


def test_a_noisy_sky_keeps_the_sextractor_estimator():
    """Integer data whose noise spans many values (16-bit, 12-bit samples x 16 as on the
    ESA images) are not a sky of few counts."""
    from alignest.images.background import few_counts_step

    rng = np.random.default_rng(12)
    data = 16.0 * np.round(rng.normal(100.0, 8.0, (256, 256)))
    assert few_counts_step(data) is None
    assert estimate_background(data).few_counts_step is None
    # one value on a few pixels more than others is not a few-counts sky either
    assert few_counts_step(np.round(rng.normal(3.0, 1.0, (256, 256)))) is None
