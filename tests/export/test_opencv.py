"""``--export opencv``: the YAML cv2.FileStorage reads, checked with cv2.projectPoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from alignest.cli import main
from alignest.errors import InputError
from alignest.export.opencv import OpenCVCamera, opencv_yaml, rotation_vector_opencv
from alignest.geometry.rotations import rotation_matrix

cv2 = pytest.importorskip("cv2")

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "star_tracker" / "brown_conrady.toml"
PIX = ["--focal-px", "5807.6", "--centre", "1023.5,1023.5"]


def _read(path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.isOpened()
    return fs


def test_yaml_reads_back_exactly(tmp_path):
    rng = np.random.default_rng(1)
    cam = OpenCVCamera(
        focal_px=5813.391234567891, principal_point=(1023.5, 1022.1234567890123),
        distortion=(-0.0501234567, 0.02, 1.234e-5, -2.5e-7, 0.1), image_size=(2048, 1536),
        focal_px_sigma=0.0712, principal_point_sigma=(0.0, 0.0),
        distortion_sigma=(1e-3, 2e-2, 3e-6, 4e-6, 0.5), rms_px=0.0718,
        rotation_vectors=rng.normal(size=(3, 3)), frame_labels=("0", "a \"b\"", "7"))
    path = tmp_path / "cam.yaml"
    path.write_text(opencv_yaml(cam, ["a comment", ""]))
    fs = _read(path)
    np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), cam.camera_matrix)
    np.testing.assert_array_equal(fs.getNode("distortion_coefficients").mat(),
                                  np.array([cam.distortion]))
    assert int(fs.getNode("image_width").real()) == 2048
    assert int(fs.getNode("image_height").real()) == 1536
    assert fs.getNode("focal_length_sigma_px").real() == 0.0712
    np.testing.assert_array_equal(fs.getNode("frame_rotation_vectors").mat(),
                                  cam.rotation_vectors)
    labels = fs.getNode("frame_labels")
    assert [labels.at(i).string() for i in range(labels.size())] == list(cam.frame_labels)
    assert fs.getNode("avg_reprojection_error").real() == 0.0718


def test_rotation_vector_is_cv2_rodrigues():
    rng = np.random.default_rng(2)
    for th in rng.normal(0, 1.0, (20, 3)):
        m = rotation_matrix(th)
        np.testing.assert_allclose(rotation_vector_opencv(m), cv2.Rodrigues(m)[0].ravel(),
                                   atol=1e-12)


def test_bad_camera_refused():
    with pytest.raises(InputError, match="focal length > 0"):
        OpenCVCamera(-1.0, (0, 0), (0,) * 5, (10, 10))
    with pytest.raises(InputError, match="image size"):
        OpenCVCamera(100.0, (0, 0), (0,) * 5, (0, 10))
    with pytest.raises(InputError, match="5 x 5"):
        OpenCVCamera(100.0, (0, 0), (0,) * 5, (10, 10), distortion_covariance=np.eye(4))


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    d = tmp_path_factory.mktemp("bc_cli")
    sl, att = d / "bc.csv", d / "bc_att.csv"
    assert main(["simulate-starlist", str(SCENARIO), "--out", str(sl), "--attitude-out",
                 str(att)]) == 0
    return d, sl, att


@pytest.mark.parametrize("attitude", ["known", "estimated"])
def test_projectpoints_reproduces_alignest_predictions(simulated, capsys, attitude):
    """cv2.projectPoints with the exported K and dist and each frame's rvec, tvec 0, gives
    alignest's own predicted points to 1e-6 px."""
    from alignest.stars.readers import read_hipparcos

    d, sl, att = simulated
    out = d / f"cal_{attitude}"
    argv = ["calibrate", str(sl), "--model", "focal-plane", "--distortion", "brown-conrady",
            "--epoch", "2025-01-01", "--attitude", attitude, "--out", str(out), "--export",
            "opencv", "--detector-size", "2048,2048", *PIX, "--json"]
    if attitude == "known":
        argv += ["--attitude-file", str(att)]
    assert main(argv) == 0
    cal = json.loads(capsys.readouterr().out)
    truth = json.loads((d / "bc.truth.json").read_text())
    assert truth["distortion_model"] == "brown-conrady"
    for name, p in cal["parameters"].items():
        if p["sigma"]:
            assert abs(p["value"] - truth["parameters"][name]) < 4 * p["sigma"], name
    fs = _read(out / "opencv_camera.yaml")
    k = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat().ravel()
    rvecs = fs.getNode("frame_rotation_vectors").mat()
    assert (int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())) == (
        2048, 2048)
    it = cal["intrinsics"]
    assert k[0, 0] == k[1, 1] == it["focal_px"] and [k[0, 2], k[1, 2]] == it["principal_point"]
    p = cal["parameters"]
    assert list(dist) == [p[n]["value"] for n in ("k1", "k2", "p1", "p2", "k3")]
    # the coefficients' covariance: its diagonal the sigmas, k2 ~ k3 strongly correlated
    cov = fs.getNode("distortion_coefficients_covariance").mat()
    sig = fs.getNode("distortion_coefficients_sigma").mat().ravel()
    assert cov.shape == (5, 5)
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), sig, rtol=1e-9)
    np.testing.assert_allclose(sig, [p[n]["sigma"] for n in ("k1", "k2", "p1", "p2", "k3")],
                               rtol=1e-9)
    names = cal["correlation"]["names"]
    rho = cal["correlation"]["matrix"][names.index("k2")][names.index("k3")]
    assert cov[1, 4] / (sig[1] * sig[4]) == pytest.approx(rho, rel=1e-6) and rho < -0.9
    cat = read_hipparcos()
    worst, n = 0.0, 0
    for j, fr in enumerate(cal["frames"]):
        rows = [r for r in cal["residuals"] if r["frame"] == fr["frame"]]
        v = cat.unit_vectors(cal["epoch"], indices=np.array([cat.lookup(r["star"])
                                                             for r in rows]))
        img, _ = cv2.projectPoints(v, rvecs[j], np.zeros(3), k, dist)
        ours = np.array([[r["x_model"], r["y_model"]] for r in rows])
        worst = max(worst, float(np.max(np.abs(img[:, 0, :] - ours))))
        n += len(rows)
        # the same from calibration.json's own attitude matrix
        img2, _ = cv2.projectPoints(v, cv2.Rodrigues(np.array(fr["matrix"]))[0], np.zeros(3),
                                    k, dist)
        worst = max(worst, float(np.max(np.abs(img2[:, 0, :] - ours))))
    print(f"{attitude}: {n} stars, max |cv2.projectPoints - alignest| = {worst:.3g} px")
    assert n == cal["n_used"] + cal["n_discarded"] and n > 500
    assert worst < 1e-6


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("alignest: error: ") and err.count("\n") == 1, err
    return err


def test_export_opencv_bad_input(simulated, capsys, tmp_path):
    d, sl, att = simulated
    base = ["calibrate", str(sl), "--model", "focal-plane", "--epoch", "2025-01-01", "--out",
            str(tmp_path / "o")]
    bc = base + ["--distortion", "brown-conrady"]
    err = _err(capsys, base + ["--order", "3", "--export", "opencv", *PIX,
                               "--detector-size", "2048,2048"])
    assert "--export opencv needs --distortion brown-conrady" in err
    assert "needs pixel coordinates" in _err(capsys, bc + ["--export", "opencv"])
    assert "no frames table" in _err(capsys, bc + ["--export", "opencv", *PIX])
    assert "drop --order" in _err(capsys, bc + ["--order", "3", *PIX])
    assert "drop --constraints" in _err(capsys, bc + ["--constraints", "orthogonal", *PIX])
    assert "needs --order N" in _err(capsys, base + [*PIX])
    assert "--noise-floor must be 'auto' or a number" in _err(
        capsys, bc + [*PIX, "--noise-floor", "-2"])
    assert "--detector-size '10.5,10': expected two integers W,H" in _err(
        capsys, bc + [*PIX, "--detector-size", "10.5,10"])
    jc = ["calibrate", str(REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"),
          "--model", "junocam", "--out", str(tmp_path / "j"), "--export", "opencv"]
    assert "only --model focal-plane --distortion brown-conrady" in _err(capsys, jc)
    assert "--distortion is an option of --model focal-plane" in _err(
        capsys, jc[:-2] + ["--distortion", "brown-conrady"])
    assert not (tmp_path / "o").exists()


def test_export_opencv_image_size_from_frames_table(simulated, capsys, tmp_path):
    d, sl, att = simulated
    # the frames table of an extracted star list gives the image size
    labels = sorted({int(line.split(",")[-2]) for line in sl.read_text().splitlines()[2:]})
    local = tmp_path / "bc.csv"
    local.write_text(sl.read_text())
    table = tmp_path / "bc.frames.csv"
    table.write_text("frame,file,time,width,height\n"
                     + "".join(f"{k},img{k}.png,,2048,2048\n" for k in labels))
    out = tmp_path / "o"
    assert main(["calibrate", str(local), "--model", "focal-plane", "--distortion",
                 "brown-conrady", "--epoch", "2025-01-01", "--out", str(out), "--export",
                 "opencv", *PIX]) == 0
    capsys.readouterr()
    assert int(_read(out / "opencv_camera.yaml").getNode("image_width").real()) == 2048
    table.write_text("frame,file,time,width,height\n"
                     + "".join(f"{k},img{k}.png,,{2048 if k else 1024},2048\n"
                               for k in labels))
    assert "2 image sizes" in _err(capsys, ["calibrate", str(local), "--model", "focal-plane",
                                            "--distortion", "brown-conrady", "--epoch",
                                            "2025-01-01", "--out", str(tmp_path / "o2"),
                                            "--export", "opencv", *PIX])
