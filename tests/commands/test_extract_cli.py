"""alignest extract: images in, star list and frames table out; bad input is one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tifffile
from astropy.io import fits
from PIL import Image

from alignest.cli import main
from alignest.images.render import render_stars, star_field_positions
from alignest.stars.frames_table import read_frames_table
from alignest.stars.starlist import read_starlist

REPO = Path(__file__).resolve().parents[2]


def _render(seed, n=30, shape=(240, 320), **kw):
    rng = np.random.default_rng(seed)
    xy = star_field_positions(shape, n, rng=rng)
    args = dict(sigma=1.0, background=300.0, read_noise=6.0, gain=1.0)
    args.update(kw)
    return render_stars(shape, xy[:, 0], xy[:, 1], np.linspace(2e3, 4e4, len(xy)), rng=rng,
                        **args)


@pytest.fixture()
def images(tmp_path):
    a = _render(0, dtype="uint16")
    tifffile.imwrite(tmp_path / "a.tif", a.data, datetime="2020:01:02 03:04:05")
    b = _render(1, n=20)
    hdu = fits.PrimaryHDU(b.data.astype(np.float32))
    hdu.header["DATE-OBS"] = "2020-01-02T03:05:00"
    hdu.writeto(tmp_path / "b.fits")
    c = _render(2, n=25, background=20.0, read_noise=2.0, gain=4.0)
    Image.fromarray(np.clip(np.rint(c.data), 0, 255).astype(np.uint8)).save(tmp_path / "c.png")
    return [tmp_path / "a.tif", tmp_path / "b.fits", tmp_path / "c.png"], [a, b, c]


def _run(capsys, argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_extract_writes_starlist_and_frames(tmp_path, capsys, images):
    paths, truth = images
    out = tmp_path / "stars.csv"
    code, stdout, err = _run(capsys, ["extract", *paths, "--out", out])
    assert code == 0, err
    assert "frame 0: a.tif: 30 stars" in stdout and "wrote" in stdout
    sl = read_starlist(out)
    assert sl.sigma_x is not None and sl.extra["mag"].size == len(sl)
    for k, r in enumerate(truth):
        rows = sl.frame == k
        assert rows.sum() == len(r.x)
        assert set(sl.note[rows]) == {paths[k].name}
        xy = sl.xy[rows]
        d = np.min(np.hypot(xy[:, None, 0] - r.x[None], xy[:, None, 1] - r.y[None]), axis=1)
        assert d.max() < 0.2
    frames = read_frames_table(tmp_path / "stars.frames.csv")
    assert [f.time for f in frames.values()] == ["2020-01-02T03:04:05", "2020-01-02T03:05:00",
                                                 ""]
    assert {(f.width, f.height) for f in frames.values()} == {(320, 240)}


def test_per_image_line_counts_the_poor_fits(tmp_path, capsys):
    """The per-image line names the poor fits (unresolved pairs, sigmas inflated) when
    there are some, as n_poor_fit of --json does, and says nothing of them otherwise."""
    rng = np.random.default_rng(3)
    shape = (240, 320)
    xy = star_field_positions(shape, 12, min_separation=20.0, rng=rng)
    pairs = xy[:4] + np.array([2.0, 0.0])  # companions 2 px away: one candidate each
    allxy = np.vstack([xy, pairs])
    r = render_stars(shape, allxy[:, 0], allxy[:, 1], np.full(len(allxy), 2e4), sigma=0.8,
                     background=200.0, read_noise=5.0, gain=1.0, rng=rng)
    tifffile.imwrite(tmp_path / "pairs.tif", r.data.astype(np.float32))
    tifffile.imwrite(tmp_path / "single.tif", _render(4).data.astype(np.float32))
    code, stdout, err = _run(capsys, ["extract", tmp_path / "pairs.tif", tmp_path / "single.tif",
                                      "--out", tmp_path / "s.csv"])
    assert code == 0, err
    lines = [ln for ln in stdout.splitlines() if ln.startswith("frame ")]
    assert len(lines) == 2
    code, stdout, _ = _run(capsys, ["extract", tmp_path / "pairs.tif", tmp_path / "single.tif",
                                    "--out", tmp_path / "j.csv", "--json"])
    n_poor = [i["n_poor_fit"] for i in json.loads(stdout)["images"]]
    assert n_poor[0] >= 3 and n_poor[1] == 0
    word = "poor fits" if n_poor[0] > 1 else "poor fit"
    assert f", {n_poor[0]} {word} (sigmas inflated)" in lines[0]
    assert "poor fit" not in lines[1]


def test_json_goes_alone_to_stdout(tmp_path, capsys, images):
    paths, _ = images
    code, stdout, err = _run(capsys, ["extract", *paths, "--out", tmp_path / "s.csv",
                                      "--json", "--threshold-sigma", "6"])
    assert code == 0
    doc = json.loads(stdout)
    assert doc["n_images"] == 3 and doc["threshold_sigma"] == 6.0
    assert [i["frame"] for i in doc["images"]] == [0, 1, 2]
    assert doc["images"][0]["n_kept"] == 30 and "frame 0: a.tif" in err


def test_outputs_are_guarded(tmp_path, capsys, images):
    paths, _ = images
    out = tmp_path / "s.csv"
    assert _run(capsys, ["extract", *paths, "--out", out])[0] == 0
    code, _, err = _run(capsys, ["extract", *paths, "--out", out])
    assert code == 2 and f"--out {out}: exists; use --force" in err
    assert _run(capsys, ["extract", *paths, "--out", out, "--force"])[0] == 0
    code, _, err = _run(capsys, ["extract", *paths, "--out", paths[0], "--force"])
    assert code == 2 and "is the input image" in err
    assert paths[0].read_bytes()[:4] == b"II*\x00"  # untouched


def test_bad_images_are_named(tmp_path, capsys, images):
    paths, _ = images
    bad = tmp_path / "broken.tif"
    bad.write_bytes(paths[0].read_bytes()[:5000])
    code, _, err = _run(capsys, ["extract", bad, "--out", tmp_path / "x.csv"])
    assert code == 2 and err.startswith(f"alignest: error: {bad}: cannot read the TIFF image")
    assert "Traceback" not in err and not (tmp_path / "x.csv").exists()
    # among good images a bad one is left out with a warning naming it; the others'
    # stars are written under their own frame numbers (review 5, #6: one bad image lost
    # the finished ones)
    text = tmp_path / "notes.tif"
    text.write_text("not an image\n")
    code, out, err = _run(capsys, ["extract", paths[1], bad, paths[0], text, "--json",
                                   "--out", tmp_path / "part.csv"])
    assert code == 0, err
    assert f"alignest: warning: {bad}: cannot read the TIFF image" in err
    assert "left out: no frame 1 in the star list" in err and "no frame 3" in err
    obj = json.loads(out)
    assert [d["frame"] for d in obj["images_left_out"]] == [1, 3]
    assert "truncated" in obj["images_left_out"][0]["reason"]
    assert [im["frame"] for im in obj["images"]] == [0, 2]
    sl = read_starlist(tmp_path / "part.csv")
    assert sorted({int(f) for f in sl.frame}) == [0, 2]
    table = read_frames_table(tmp_path / "part.frames.csv")
    assert sorted(table) == [0, 2] and table[2].file.endswith("a.tif")
    code, _, err = _run(capsys, ["extract", paths[1], bad, "--strict", "--force",
                                 "--out", tmp_path / "part.csv"])
    assert code == 3 and "--strict: exit status 3" in err
    code, _, err = _run(capsys, ["extract", bad, text, "--out", tmp_path / "z.csv"])
    assert code == 2 and "alignest: error: no image could be extracted" in err
    assert str(bad) in err.splitlines()[-1] and not (tmp_path / "z.csv").exists()
    nan = tmp_path / "nan.fits"
    data = np.ones((50, 50), np.float32)
    data[3, 4] = np.nan
    fits.PrimaryHDU(data).writeto(nan)
    code, _, err = _run(capsys, ["extract", nan, "--out", tmp_path / "x.csv"])
    assert code == 2 and f"{nan}: 1 pixel(s) are NaN" in err
    code, _, err = _run(capsys, ["extract", tmp_path / "missing.png", "--out", tmp_path / "y.csv"])
    assert code == 2 and "missing.png: cannot read image" in err


def test_images_without_stars(tmp_path, capsys, images):
    paths, _ = images
    dark = tmp_path / "dark.tif"
    tifffile.imwrite(dark, _render(3, n=0, dtype="uint16").data)
    code, stdout, err = _run(capsys, ["extract", paths[0], dark, "--out", tmp_path / "s.csv"])
    assert code == 0
    assert f"alignest: warning: {dark}: no stars found" in err
    assert "try a lower --threshold-sigma (e.g. 4; fewer than 1 noise peak(s) expected" in err
    assert read_frames_table(tmp_path / "s.frames.csv")[1].file == str(dark)
    code, _, err = _run(capsys, ["extract", dark, "--out", tmp_path / "t.csv"])
    assert code == 2 and "no stars found in any of the 1 image(s)" in err
    assert not (tmp_path / "t.csv").exists()


def test_a_low_threshold_warns_of_noise_peaks(tmp_path, capsys, images):
    """At 2.5 sigma a 320 x 240 image has about 77 noise peaks expected to pass as stars:
    said, with what to do; at 4 (what the no-stars message suggests) nothing is said."""
    paths, _ = images
    code, _, err = _run(capsys, ["extract", paths[0], "--out", tmp_path / "s.csv",
                                 "--threshold-sigma", "2.5"])
    assert code == 0
    assert (f"alignest: warning: {paths[0]}: at 2.5 sigma about 77 noise peaks are expected "
            "to pass as stars (Gaussian noise, 76,800 px)") in err
    assert "raise --threshold-sigma (fewer than 1 at 4, almost none at 5)" in err
    code, _, err = _run(capsys, ["extract", paths[0], "--out", tmp_path / "t.csv",
                                 "--threshold-sigma", "4"])
    assert code == 0 and "warning" not in err


def test_bad_flags(capsys, tmp_path, images):
    paths, _ = images
    for flags, msg in ((["--threshold-sigma", "0"], "must be a positive number"),
                       (["--threshold-sigma", "1.5"], "must be at least 2, got '1.5': below "
                        "it noise peaks outnumber the stars"),
                       (["--window", "8"], "must be odd")):
        with pytest.raises(SystemExit) as exc:
            main(["extract", str(paths[0]), "--out", str(tmp_path / "z.csv"), *flags])
        assert exc.value.code == 2 and msg in capsys.readouterr().err


def test_parser_imports_nothing_heavy():
    code = ("import argparse, sys; from alignest.commands import extract; "
            "extract.add_arguments(argparse.ArgumentParser()); "
            "print(sorted(m for m in ('astropy', 'photutils', 'tifffile', 'PIL', 'numba', "
            "'scipy', 'matplotlib', 'tetra3rs', 'cv2', 'imagecodecs') if m in sys.modules))")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True).stdout.strip()
    assert got == "[]"
