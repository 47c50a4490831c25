"""`alignest calibrate IMAGE... --model focal-plane`: images to a calibrated camera in one
command (issue 11 item 6), on two of the real ESA images (skipped without ../shared) and
on rendered images; the bad inputs of the issue, each a one-line error or a warning."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from alignest.cli import main
from alignest.stars.lost_in_space import CACHE_ENV

REPO = Path(__file__).resolve().parents[2]
ESA = (REPO / ".." / "shared" / "data" / "esa_tetra3").resolve()
NAMES = ("2019-07-29T204726_Alt40_Azi-135_Try1.tiff", "2019-07-29T204726_Alt60_Azi135_Try1.tiff")
BASE = ["--model", "focal-plane", "--fov-deg", "11.4", "--epoch", "2019-07-29"]


@pytest.fixture(scope="module", autouse=True)
def cache(lis_cache_dir):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(CACHE_ENV, str(lis_cache_dir))
        yield lis_cache_dir


@pytest.fixture(scope="module")
def esa():
    files = [ESA / n for n in NAMES]
    if not all(f.is_file() for f in files):
        pytest.skip(f"the ESA images are not present in {ESA} (../shared is not shipped with "
                    "the repository)")
    return files


def _run(capsys, argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _error(capsys, argv) -> str:
    rc, out, err = _run(capsys, argv)
    err = "".join(line for line in err.splitlines(keepends=True)
                  if not line.startswith("alignest: building the tetra3rs"))
    assert rc == 2, err
    assert err.startswith("alignest: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and out == ""
    return err


@pytest.fixture(scope="module")
def esa_run(esa, tmp_path_factory):
    """Two ESA images, order 3, --json: the whole pipeline once for several tests."""
    out = tmp_path_factory.mktemp("esa") / "run"
    import io
    from contextlib import redirect_stderr, redirect_stdout

    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        rc = main(["calibrate", *map(str, esa), *BASE, "--order", "3", "--out", str(out),
                   "--json"])
    return rc, so.getvalue(), se.getvalue(), out


@pytest.mark.slow
def test_two_esa_images_calibrate_in_one_command(esa_run):
    rc, stdout, stderr, out = esa_run
    assert rc == 0, stderr
    obj = json.loads(stdout)  # stdout holds only the JSON object
    assert obj["model"] == "focal-plane" and obj["inputs"] == "images"
    assert obj["n_frames"] == 2 and obj["units"] == "px"
    assert [im["identified"] for im in obj["images"]] == [True, True]
    assert obj["images"][0]["file"].endswith(NAMES[0])
    # the re-identification adds the fainter stars and settles; the residuals stay small
    reid = obj["reidentification"]
    assert reid["converged"] and reid["rounds"][0]["added"] > 30
    assert obj["n_used"] > reid["first"]["n_used"] + 30
    assert 0.08 < obj["rms"] < 0.2
    assert obj["field"]["focal_px_apriori"] == pytest.approx(512 / np.tan(np.radians(5.7)))
    assert obj["intrinsics"]["focal_px"] == pytest.approx(5114, abs=5)
    assert obj["noise_floor_source"] == "estimated"
    for stage in ("database", "extract", "identify", "calibrate", "reidentify", "total"):
        assert obj["stages_seconds"][stage] >= 0
    # every stage's files are kept
    for name in ("stars.csv", "stars.frames.csv", "identified.csv", "attitudes.csv",
                 "first/calibration.json", "first/residuals.csv", "first/report.txt",
                 "reidentified.csv", "calibration.json", "residuals.csv", "residuals.png",
                 "report.txt"):
        assert (out / name).is_file(), name
    assert json.loads((out / "calibration.json").read_text()) == obj
    report = (out / "report.txt").read_text()
    assert report.startswith("Camera calibration from 2 images")
    assert "re-identification through the fitted camera" in report
    from alignest.stars import read_starlist

    stars, ids, reids = (read_starlist(out / n) for n in
                         ("stars.csv", "identified.csv", "reidentified.csv"))
    assert len(stars) == len(ids) == len(reids)
    assert reids.identified.sum() > ids.identified.sum() > 0 and not stars.identified.any()


@pytest.mark.slow
def test_a_second_run_into_the_directory_is_refused(esa_run, esa, capsys):
    out = esa_run[3]
    err = _error(capsys, ["calibrate", *esa, *BASE, "--order", "3", "--out", out])
    assert "holds the outputs of another calibration" in err and "--force" in err


@pytest.mark.slow
def test_opencv_and_sip_exports_from_images(esa, tmp_path, capsys):
    cv2 = pytest.importorskip("cv2")
    out = tmp_path / "bc"
    rc, stdout, err = _run(capsys, ["calibrate", esa[0], *BASE, "--distortion",
                                    "brown-conrady", "--export", "opencv", "--export", "sip",
                                    "--out", out])
    assert rc == 0, err
    assert "Camera calibration from 1 image" in stdout
    fs = cv2.FileStorage(str(out / "opencv_camera.yaml"), cv2.FILE_STORAGE_READ)
    k = fs.getNode("camera_matrix").mat()
    assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) \
        == (1024, 768)
    assert k[0, 0] == pytest.approx(5114, abs=10) and k[0, 2] == pytest.approx(511.5)
    hdr = (out / "sip.hdr").read_text()
    assert "RA---TAN-SIP" in hdr and "A_ORDER" in hdr
    assert "detector 1024 x 768 px" in (out / "sip.txt").read_text()


def test_the_polynomial_refuses_the_opencv_export_before_any_work(esa, tmp_path, capsys):
    err = _error(capsys, ["calibrate", esa[0], *BASE, "--order", "3", "--export", "opencv",
                          "--out", tmp_path / "x"])
    assert "--distortion brown-conrady" in err and not (tmp_path / "x").exists()


def _noise_tiff(path: Path, shape=(768, 1024), seed=0) -> Path:
    import tifffile

    rng = np.random.default_rng(seed)
    tifffile.imwrite(path, rng.normal(3000, 100, shape).astype(np.uint16))
    return path


@pytest.mark.slow
def test_an_unidentified_image_among_identified_ones(esa, tmp_path, capsys):
    """A frame that cannot be solved (here: sky without stars) is reported by name and left
    out; the others are calibrated."""
    blank = _noise_tiff(tmp_path / "blank.tif")
    out = tmp_path / "run"
    rc, stdout, err = _run(capsys, ["calibrate", esa[0], blank, *BASE, "--order", "3",
                                    "--out", out, "--json"])
    assert rc == 0, err
    obj = json.loads(stdout)
    assert [im["identified"] for im in obj["images"]] == [True, False]
    assert obj["n_frames"] == 1 and obj["frames"][0]["frame"] == 0
    assert f"alignest: warning: {blank}: not identified, left out of the calibration" in err
    assert "no stars found" in err  # the extraction's own warning, naming the file
    assert any(str(blank) in w for w in obj["warnings"])
    rc2, _, err2 = _run(capsys, ["calibrate", esa[0], blank, *BASE, "--order", "3", "--out",
                                 tmp_path / "strict", "--strict"])
    assert rc2 == 3 and "--strict" in err2


@pytest.mark.slow
def test_bad_images_are_left_out_and_every_warning_is_counted(esa, tmp_path, capsys):
    """Review 4, items 2, 3, 11: an image with a blanked margin (100 columns of 0) is
    calibrated, the constant area masked and said; a saturated one is left out with a
    warning naming it while the others go on (was: either aborted the run). Every
    warning -- the extraction's included -- is in calibration.json's ``warnings``, on
    stderr, in the report's WARNINGS with the same count, and makes --strict exit 3."""
    import tifffile

    img = tifffile.imread(esa[1])
    half = tmp_path / "half.tiff"
    cut = img.copy()
    cut[:, :100] = 0
    tifffile.imwrite(half, cut)
    sat = tmp_path / "saturated.tiff"
    tifffile.imwrite(sat, np.clip(img.astype(float) * 40, 0, 65535).astype(np.uint16))
    out = tmp_path / "run"
    rc, stdout, err = _run(capsys, ["calibrate", esa[0], half, sat, *BASE, "--order", "3",
                                    "--out", out, "--json", "--strict"])
    assert rc == 3, err
    obj = json.loads(stdout)
    assert [Path(im["file"]).name for im in obj["images"]] == [esa[0].name, "half.tiff"]
    assert all(im["identified"] for im in obj["images"]) and obj["n_frames"] == 2
    assert obj["images"][1]["n_stars"] > 100
    assert obj["images_left_out"] == [{"file": str(sat), "reason": obj["images_left_out"][0][
        "reason"]}] and "saturated" in obj["images_left_out"][0]["reason"]
    warnings = obj["warnings"]
    assert warnings[0].startswith(f"{sat}: left out of the calibration: ")
    assert "shorter exposure" in warnings[0]
    assert any(w.startswith(f"{half}: ") and "constant area" in w for w in warnings)
    printed = [line[len("alignest: warning: "):] for line in err.splitlines()
               if line.startswith("alignest: warning: ")]
    assert printed == warnings
    assert f"alignest: {len(warnings)} warning(s) and --strict: exit status 3" in err
    report = (out / "report.txt").read_text().splitlines()
    head = report.index(f"WARNINGS ({len(warnings)}; alignest calibrate --strict exits with "
                        "status 3):")
    assert [r[4:] for r in report[head + 1:head + 1 + len(warnings)]] == warnings
    assert any("saturated.tiff: not extracted, left out: " in r for r in report)
    # every image bad: an error naming each
    sat2 = tmp_path / "saturated2.tiff"
    shutil.copy(sat, sat2)
    err = _error(capsys, ["calibrate", sat, sat2, *BASE, "--order", "3", "--out",
                          tmp_path / "all"])
    assert "none of the 2 images could be extracted" in err
    assert str(sat) in err and str(sat2) in err and "saturated" in err


@pytest.mark.slow
def test_a_mirrored_image_is_told_to_flip_without_the_field_advice(esa, tmp_path, capsys):
    """Review 4, item 9: the mirrored reason ("flip the image") was followed by "Check
    --fov-deg ... or widen --fov-max-error-deg", which contradicts it."""
    import tifffile

    flip = tmp_path / "flip.tiff"
    tifffile.imwrite(flip, tifffile.imread(esa[0])[:, ::-1])
    err = _error(capsys, ["calibrate", flip, *BASE, "--order", "3", "--out", tmp_path / "m"])
    assert "the image is mirrored" in err and "flip the image left-right" in err
    assert "--fov-deg" not in err and "--fov-max-error-deg" not in err


def test_no_stars_in_any_image(tmp_path, capsys):
    err = _error(capsys, ["calibrate", _noise_tiff(tmp_path / "a.tif"),
                          _noise_tiff(tmp_path / "b.tif", seed=1), *BASE, "--order", "3",
                          "--out", tmp_path / "o"])
    assert "no stars found in any of the 2 image(s)" in err and "--threshold-sigma" in err
    # the threshold extract suggests (4; 2 is the floor), not one below what it advises
    assert "try a lower --threshold-sigma (e.g. 4), or check the images" in err
    from alignest.calibration.image_pipeline import _lower_threshold_advice

    assert "(at least 2; more noise peaks pass)" in _lower_threshold_advice(3.0)
    assert _lower_threshold_advice(2.0) == ""  # the floor: nothing lower to suggest


def test_a_field_the_database_cannot_serve(esa, tmp_path, capsys):
    wide = _error(capsys, ["calibrate", esa[0], "--model", "focal-plane", "--fov-deg", "120",
                           "--order", "3", "--epoch", "2019-07-29", "--out", tmp_path / "w"])
    assert "too wide" in wide and "--fov-deg" in wide
    narrow = _error(capsys, ["calibrate", esa[0], "--model", "focal-plane", "--fov-deg", "3",
                             "--order", "3", "--epoch", "2019-07-29", "--out", tmp_path / "n"])
    assert "too narrow" in narrow and "--catalog" in narrow


@pytest.mark.slow
def test_a_field_of_view_off_by_more_than_the_tolerance(esa, tmp_path, capsys):
    """The ESA field is 11.42 degrees: --fov-deg 13.5 searches 12.15-14.85 and finds
    nothing; the message names each image and suggests --fov-max-error-deg."""
    err = _error(capsys, ["calibrate", esa[0], "--model", "focal-plane", "--fov-deg", "13.5",
                          "--order", "3", "--epoch", "2019-07-29", "--out", tmp_path / "f"])
    assert "none of the 1 image(s) was identified" in err and NAMES[0] in err
    assert "--fov-max-error-deg" in err and "--fov-deg 13.5" in err


def test_a_saturated_image(esa, tmp_path, capsys):
    import tifffile

    img = tifffile.imread(esa[0]).astype(float)
    sat = tmp_path / "saturated.tiff"
    tifffile.imwrite(sat, np.clip(img * 40, 0, 65535).astype(np.uint16))
    err = _error(capsys, ["calibrate", sat, *BASE, "--order", "3", "--out", tmp_path / "s"])
    assert str(sat) in err and "saturated" in err and "shorter exposure" in err


@pytest.mark.slow  # 1.5-2 s of CPU each (a full pipeline run on a rendered image)
@pytest.mark.parametrize("psf", [2.5, 4.0])
def test_a_defocused_image(psf, tmp_path, capsys):
    """Rendered stars of 2.5 px (a few left, not identified) or 4 px (none left): the error
    names the file and says defocused."""
    from alignest.simulation.sky_images import (
        camera_for_field,
        render_sky_image,
        write_sky_image,
    )
    from alignest.simulation.star_tracker import pointing_attitude
    from alignest.stars.readers import read_hipparcos

    im = render_sky_image(read_hipparcos(), pointing_attitude(285, 5, 30),
                          camera_for_field(800, 600, 11.4), epoch=2019.57, mag_limit=9.5,
                          zero_point_adu=4e7, psf_sigma=psf, background=500.0, read_noise=5.0,
                          gain=1.0, rng=np.random.default_rng(1))
    path = write_sky_image(tmp_path / "defocused.png", im)
    err = _error(capsys, ["calibrate", path, *BASE, "--order", "3", "--out", tmp_path / "d"])
    assert str(path) in err and "defocused" in err


def test_corrupt_and_wrong_files_are_named(esa, tmp_path, capsys):
    cut = tmp_path / "cut.tiff"
    cut.write_bytes(esa[0].read_bytes()[:200_000])
    err = _error(capsys, ["calibrate", cut, *BASE, "--order", "3", "--out", tmp_path / "c"])
    assert str(cut) in err and ("truncated" in err or "corrupt" in err)
    text = tmp_path / "notes.png"
    text.write_text("not an image\n")
    err = _error(capsys, ["calibrate", esa[0], text, *BASE, "--order", "3", "--out",
                          tmp_path / "t"])
    assert str(text) in err and "not an image" in err
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    assert "empty" in _error(capsys, ["calibrate", empty, *BASE, "--order", "3"])
    missing = tmp_path / "missing.fits"
    assert "no such file" in _error(capsys, ["calibrate", missing, *BASE, "--order", "3"])


def test_images_of_two_sizes_are_refused(esa, tmp_path, capsys, monkeypatch):
    """From the headers, before any image is extracted (review 4, item 10)."""
    from alignest.images import extraction

    def no_extraction(*args, **kwargs):
        raise AssertionError("an image was extracted before the sizes were checked")

    monkeypatch.setattr(extraction, "extract_images", no_extraction)
    small = _noise_tiff(tmp_path / "small.tif", shape=(480, 640))
    err = _error(capsys, ["calibrate", esa[0], small, *BASE, "--order", "3", "--out",
                          tmp_path / "z"])
    assert "not of one size" in err and "640 x 480" in err


def test_image_sizes_from_their_headers(tmp_path):
    import tifffile
    from astropy.io import fits
    from PIL import Image

    from alignest.calibration.image_pipeline import header_size

    tifffile.imwrite(tmp_path / "a.tif", np.zeros((30, 40), np.uint16))
    tifffile.imwrite(tmp_path / "c.tif", np.zeros((30, 40, 3), np.uint8), photometric="rgb")
    Image.fromarray(np.zeros((31, 41), np.uint8)).save(tmp_path / "b.png")
    Image.fromarray(np.zeros((32, 42, 3), np.uint8)).save(tmp_path / "b.jpg")
    fits.PrimaryHDU(np.zeros((33, 43), np.float32)).writeto(tmp_path / "a.fits")
    fits.PrimaryHDU(np.zeros((3, 34, 44), np.float32)).writeto(tmp_path / "rgb.fits")
    assert header_size(tmp_path / "a.tif") == (40, 30)
    assert header_size(tmp_path / "c.tif") == (40, 30)
    assert header_size(tmp_path / "b.png") == (41, 31)
    assert header_size(tmp_path / "b.jpg") == (42, 32)
    assert header_size(tmp_path / "a.fits") == (43, 33)
    assert header_size(tmp_path / "rgb.fits") == (44, 34)
    (tmp_path / "bad.tif").write_bytes(b"II*\x00" + b"\x00" * 20)
    assert header_size(tmp_path / "bad.tif") is None  # the reading names it


def test_options_that_do_not_fit_images(tmp_path, capsys):
    img = tmp_path / "a.TIF"  # any case
    csv = tmp_path / "stars.csv"
    for argv, words in (
            ([img, csv, *BASE, "--order", "3"], "not both"),
            ([csv, img, *BASE, "--order", "3"], "not both"),
            ([img, "--model", "junocam"], "--model focal-plane"),
            ([img, "--model", "focal-plane", "--order", "3", "--epoch", "2020"], "--fov-deg F"),
            ([img, *BASE, "--order", "3", "--attitude-file", csv], "--attitude-file"),
            ([img, *BASE, "--order", "3", "--focal-px", "5000", "--centre", "1,1"],
             "--focal-px"),
            ([img, *BASE, "--order", "3", "--match-radius", "1"], "--match-radius"),
            ([img, *BASE, "--order", "3", "--detector-size", "10,10"], "--detector-size"),
            ([img, *BASE], "--order N"),
            ([csv, "--model", "focal-plane", "--order", "3", "--fov-max-error-deg", "1"],
             "applies only to images"),
            ([csv, "--model", "focal-plane", "--order", "3", "--threshold-sigma", "3"],
             "applies only to images"),
    ):
        err = _error(capsys, ["calibrate", *argv])
        assert words in err, (argv, err)


def test_without_epoch_the_images_must_carry_a_time(esa, tmp_path, capsys):
    img = tmp_path / "x.tiff"
    shutil.copy(esa[0], img)
    err = _error(capsys, ["calibrate", img, "--model", "focal-plane", "--fov-deg", "11.4",
                          "--order", "3", "--out", tmp_path / "e"])
    assert "give --epoch DATE" in err


def test_progress_bar_only_on_a_terminal(monkeypatch):
    from alignest.calibration import image_pipeline_cli as cli

    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert cli._progress_bar(3) is None
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = cli._progress_bar(3)
    assert bar is not None and bar.total == 3
    bar.close()


def test_the_parser_and_the_image_test_import_nothing_heavy():
    """calibrate's parser with its image options, and telling images from star lists
    (issue 14)."""
    code = ("import sys; from alignest.cli import build_parser; build_parser(); "
            "from alignest.calibration import image_pipeline_cli as c; "
            "c.image_paths(['a.tif', 'b.TIFF']); "
            "print(sorted(m for m in ('astropy', 'photutils', 'tifffile', 'PIL', 'numba', "
            "'scipy.spatial', 'matplotlib', 'tetra3rs', 'cv2', 'alignest.calibration.junocam') "
            "if m in sys.modules))")
    got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=REPO, check=True).stdout.strip()
    assert got == "[]"
