"""Constant areas (a blanked margin, black corners) are masked, not refused (review 4,
item 2): the stars elsewhere are found as in the whole image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from alignest.errors import InputError
from alignest.images.constant_area import constant_area, fill_noiseless_boxes
from alignest.images.extraction import extract_stars
from alignest.images.reading import StarImage
from alignest.images.render import render_stars, star_field_positions

SHAPE = (384, 512)


def _image(data, name="synthetic.tif"):
    return StarImage(data=np.asarray(data, dtype=float), path=Path(name), format="tiff",
                     dtype="uint16", saturation=None)


def _field(seed, n=120):
    rng = np.random.default_rng(seed)
    xy = star_field_positions(SHAPE, n, rng=rng)
    f = np.exp(rng.uniform(np.log(2000.0), np.log(3e4), len(xy)))
    return render_stars(SHAPE, xy[:, 0], xy[:, 1], f, rng=rng, sigma=0.8, background=200.0,
                        read_noise=5.0, gain=1.0)


def test_constant_area_is_the_windows_of_equal_pixels():
    rng = np.random.default_rng(3)
    data = 100 + rng.normal(0, 5, SHAPE)
    assert constant_area(data) is None  # noise: no 5 x 5 window of equal pixels
    data[:, :60] = 0.0
    data[200:210, 300:320] = 4000.0  # a flat patch, saturated: not constant
    sat = data >= 4000.0
    area = constant_area(data, sat)
    assert area[:, :60].all() and not area[:, 60:].any()
    # 3 x 3 of equal values inside noise is not an area
    data[100:103, 400:403] = 7.0
    assert not constant_area(data, sat)[100:103, 400:403].any()


def test_fill_noiseless_boxes_takes_the_nearest_noisy_box():
    boxes = np.array([[0.0, 0.0, 2.0], [0.0, 3.0, 2.0]])
    out = fill_noiseless_boxes(boxes)
    assert out[1, 0] == 3.0 and out[0, 1] in (2.0, 3.0) and np.all(out > 0)
    assert np.array_equal(out[boxes > 0], boxes[boxes > 0])
    zero = np.zeros((2, 2))
    assert np.array_equal(fill_noiseless_boxes(zero), zero)


@pytest.mark.parametrize("level", [0.0, 200.0])
def test_a_blanked_margin_is_masked_and_said(level):
    """The first 100 columns set to 0 (or to the sky level, without noise): a warning
    naming the file, no star in the margin, the stars elsewhere as in the whole image
    (was: "the background has no noise in places", an error)."""
    r = _field(5)
    whole = extract_stars(_image(r.data))
    cut = r.data.copy()
    cut[:, :100] = level
    ex = extract_stars(_image(cut, name="half.tif"))
    (w,) = ex.warnings
    assert w.startswith("half.tif: ") and "constant area" in w
    assert "left out of the background and the detection" in w
    assert ex.x.min() > 99  # a star cut by the margin may be centred at its edge
    # the stars away from the margin: the same, within a small fraction of their sigma
    far = whole.x > 100 + 8
    d, i = cKDTree(np.column_stack([ex.x, ex.y])).query(
        np.column_stack([whole.x[far], whole.y[far]]))
    assert np.mean(d < 0.5) > 0.97
    ok = d < 0.5
    sig = np.sqrt(whole.covariance[far][ok][:, 0, 0])
    assert np.median(np.abs(ex.x[i[ok]] - whole.x[far][ok]) / sig) < 0.1
    assert ex.noise == pytest.approx(whole.noise, rel=0.05)


def test_a_wholly_constant_image_is_still_an_error():
    with pytest.raises(InputError, match=r"flat\.tif: the background has no noise \(100 % "
                                         r"of the pixels are a constant area"):
        extract_stars(_image(np.full(SHAPE, 7.0), name="flat.tif"))


def test_the_screen_never_hides_a_constant_area(monkeypatch):
    """The cheap screen (a run of 5 equal pixels starting a 3 x 5 block of them) gives
    the full test's answer: on quantised noise whose rows repeat by chance (the ESA
    images' 12-bit samples scaled by 16), with blocks of equal pixels planted inside,
    at the edges (cut by them: 3 rows of a window on the image) and too small to be
    an area."""
    import alignest.images.constant_area as ca

    rng = np.random.default_rng(11)
    base = 16.0 * np.round(rng.normal(200.0, 2.0, (120, 160)))  # equal neighbours often
    blocks = [None, (slice(50, 55), slice(70, 75)), (slice(0, 3), slice(20, 40)),
              (slice(117, 120), slice(90, 96)), (slice(40, 44), slice(0, 3)),
              (slice(60, 64), slice(100, 104)), (slice(10, 13), slice(140, 145))]
    n_area = 0
    for block in blocks:
        data = base.copy()
        if block is not None:
            data[block] = 4096.0
        full = monkeypatch.context()
        with full as m:
            m.setattr(ca, "_may_hold_constant_window", lambda d, size: True)
            want = ca.constant_area(data)
        got = ca.constant_area(data)
        assert (got is None) == (want is None or not want.any())
        if got is not None:
            assert np.array_equal(got, want)
            n_area += 1
    assert n_area >= 3  # the 5 x 5, and the 3-row blocks cut by the top and bottom edges
    assert ca._may_hold_constant_window(base, 5) is False


def test_a_quantised_dark_sky_is_not_a_constant_area():
    """An 8-bit Poisson sky of 0.05 ADU (review 5, #2): 95 % zeros, 80 % of the pixels in
    5 x 5 windows of zeros, yet sky; a blank margin of zeros on it stays a constant area
    beyond 10 px of the sky's counts."""
    from alignest.images.constant_area import QUANTISED_SKY_REACH, without_quantised_sky

    rng = np.random.default_rng(31)
    data = rng.poisson(0.05, SHAPE).astype(float)
    area = constant_area(data)
    assert area.mean() > 0.6
    assert without_quantised_sky(data, area) is None
    data[:, :100] = 0.0  # a blanked margin
    blank = without_quantised_sky(data, constant_area(data))
    reach = int(QUANTISED_SKY_REACH)
    assert blank[:, : 100 - reach - 1].all()
    assert not blank[:, 100 + 1:].any()
    # a blanked margin next to a sky of many counts stays masked whole
    bright = np.round(rng.normal(40.0, 3.0, SHAPE))
    bright[:, :100] = 0.0
    area = constant_area(bright)
    assert np.array_equal(without_quantised_sky(bright, area), area)
