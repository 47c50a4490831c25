"""benchmarks/bench_images.py (images to a camera, alignest vs tetra3rs) runs in its quick mode
on two ESA images and ends with its JSON line; bench_camera_images.py's pieces."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "benchmarks" / "bench_images.py"
ESA = (REPO / ".." / "shared" / "data" / "esa_tetra3").resolve()


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return mod


@pytest.mark.slow
def test_quick_run_ends_with_the_promised_json(lis_cache_dir):
    if not ESA.is_dir():
        pytest.skip(f"the ESA images are not present in {ESA} (../shared is not shipped)")
    out = subprocess.run([sys.executable, str(BENCH), "--quick", "--json", "--cache",
                          str(lis_cache_dir)], capture_output=True, text=True, check=True,
                         timeout=900)
    obj = json.loads(out.stdout.strip().splitlines()[-1])
    assert obj["benchmark"] == "images" and obj["n_images"] == 2 and obj["repeat"] == 1
    for key in ("alignest_loo_rms_px", "tetra3rs_loo_rms_px", "alignest_s", "tetra3rs_s"):
        assert obj[key] > 0, key
    assert obj["alignest_identified_images"] == obj["tetra3rs_identified_images"] == 2
    assert obj["alignest_identified_stars"] > obj["alignest_identified_stars_lost_in_space"]
    # the same stars, each pipeline's own centroids and camera: alignest's are better
    assert obj["common_n"] > 100
    assert obj["alignest_loo_rms_common_px"] < obj["tetra3rs_loo_rms_common_px"]
    # one training image of 60-90 stars leaves the order-3 model loose: above 1, finite
    assert 0.8 < obj["alignest_loo_chi2_dof"] < 10.0
    assert set(obj["alignest_stages_s"]) == {"database", "extract", "identify", "calibrate",
                                            "reidentify"}
    assert obj["ratio"] == pytest.approx(obj["alignest_s"] / obj["tetra3rs_s"])
    assert set(obj["targets"]) == {"all_identified", "loo_rms_le_0.15",
                                   "loo_chi2_dof_in_0.8_1.25", "time_ratio_le_10"}


def test_the_baseline_reads_images_as_luminance(tmp_path):
    bench = _module("bench_images")
    from PIL import Image

    rgb = np.zeros((4, 5, 3), dtype=np.uint8)
    rgb[..., 1] = 100
    Image.fromarray(rgb).save(tmp_path / "c.png")
    got = bench._read_plain(tmp_path / "c.png")
    assert got.shape == (4, 5) and np.allclose(got, 0.7152 * 100, atol=1)
    import tifffile

    tifffile.imwrite(tmp_path / "m.tiff", np.full((3, 4), 7, dtype=np.uint16))
    assert bench._read_plain(tmp_path / "m.tiff").dtype == np.uint16


def test_common_stars_pair_both_fits_within_a_pixel():
    cams = _module("bench_camera_images")
    a = {"_xy": np.array([[10.0, 10.0], [50.0, 50.0], [90.0, 5.0]]),
         "_res": np.array([[0.1, 0.0], [0.0, 0.2], [3.0, 3.0]]),
         "_truth": np.array([[0.01, 0.0], [0.0, 0.02], [1.0, 1.0]])}
    t = {"rms": 0.2, "_xy": np.array([[10.3, 9.9], [200.0, 200.0], [50.1, 50.2]]),
         "_res": np.array([[0.3, 0.0], [9.0, 9.0], [0.0, 0.4]]),
         "_truth": np.array([[0.1, 0.0], [5.0, 5.0], [0.0, 0.2]])}
    c = cams._common(a, t)
    assert c["n"] == 2
    assert c["alignest_rms"] == pytest.approx(np.sqrt((0.01 + 0.04) / 2))
    assert c["tetra3rs_rms"] == pytest.approx(np.sqrt((0.09 + 0.16) / 2))
    assert c["tetra3rs_truth"] == pytest.approx(np.sqrt((0.01 + 0.04) / 2))
    assert cams._common(a, {"rms": None})["n"] == 0
