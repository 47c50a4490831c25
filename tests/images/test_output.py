"""Extractions as a star list (covariance columns, frames, notes) and the frames table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from alignest.images.extraction import extract_stars
from alignest.images.output import (
    extraction_starlist,
    extraction_summary,
    frames_path,
    write_extraction,
)
from alignest.images.reading import StarImage
from alignest.images.render import render_stars, star_field_positions
from alignest.stars.frames_table import read_frames_table
from alignest.stars.starlist import read_starlist


def _extraction(seed, name, n=25, time=None):
    rng = np.random.default_rng(seed)
    xy = star_field_positions((200, 300), n, rng=rng)
    r = render_stars((200, 300), xy[:, 0], xy[:, 1], np.linspace(3e3, 3e4, len(xy)),
                     sigma=1.0, background=100.0, read_noise=5.0, gain=1.0, rng=rng)
    im = StarImage(data=r.data, path=Path("imgs") / name, format="tiff", dtype="float64",
                   time=time)
    return extract_stars(im, gain=1.0)


def test_starlist_round_trip_with_covariance(tmp_path):
    exs = [_extraction(0, "a.tif", time="2019-07-29T20:47:26"), _extraction(1, "b.tif", 15)]
    sl = extraction_starlist(exs)
    assert len(sl) == len(exs[0]) + len(exs[1])
    assert sl.frame.tolist() == [0] * len(exs[0]) + [1] * len(exs[1])
    assert set(sl.note) == {"a.tif", "b.tif"} and not sl.identified.any()
    cov = sl.covariance
    np.testing.assert_allclose(cov[:len(exs[0])], exs[0].covariance, rtol=1e-12)
    np.testing.assert_allclose(sl.sigma[:len(exs[0])], exs[0].sigma)
    out = tmp_path / "stars.csv"
    star_path, frames = write_extraction(out, exs, comments=["test"])
    assert frames == tmp_path / "stars.frames.csv" == frames_path(out)
    back = read_starlist(star_path)
    for name in ("x", "y", "sigma", "sigma_x", "sigma_y", "rho_xy"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sl, name), err_msg=name)
    assert back.extra["mag"][0] == f"{exs[0].mag[0]:.4f}"
    assert set(back.extra["flag"]) == {""}
    table = read_frames_table(frames)
    assert list(table) == [0, 1]
    assert table[0].file == str(Path("imgs") / "a.tif") and table[0].time == "2019-07-29T20:47:26"
    assert (table[1].width, table[1].height, table[1].time) == (300, 200, "")
    assert not list(tmp_path.glob(".*tmp*"))  # no temporaries left


def test_summary_keys():
    exs = [_extraction(2, "c.png")]
    s = extraction_summary(exs, out="s.csv", frames="s.frames.csv", seconds=0.5)
    assert s["n_images"] == 1 and s["n_stars"] == len(exs[0])
    img = s["images"][0]
    for key in ("frame", "file", "width", "height", "time", "background", "noise",
                "threshold_sigma", "threshold_sigma_applied", "saturation", "gain",
                "gain_estimated", "n_detected",
                "n_kept", "n_flagged", "n_rejected", "rejected", "psf_sigma_px",
                "median_sigma_px", "seconds", "warnings"):
        assert key in img, key
    assert img["n_kept"] + img["n_rejected"] == img["n_detected"]
    assert img["psf_sigma_px"] == pytest.approx(1.0, rel=0.05)
