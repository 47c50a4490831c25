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
    # both sides timed alike: the headline loads both catalogs / databases from disk
    # (alignest's in-process caches emptied first), the "loaded" variant neither
    assert obj["tetra3rs_loaded_stages_s"]["database"] < 1e-3 < obj["tetra3rs_stages_s"]["database"]
    assert "alignest.stars.readers._read_hipparcos_cached" in obj["alignest_caches_cleared"]
    assert obj["alignest_catalog_read_s"] > 0
    for key in ("alignest_loaded_s", "tetra3rs_loaded_s", "loaded_ratio", "loaded_cpu_ratio"):
        assert obj[key] > 0, key
    assert obj["loaded_ratio"] == pytest.approx(obj["alignest_loaded_s"]
                                                / obj["tetra3rs_loaded_s"])
    assert obj["timed_tetra3rs_setting"] == "default"
    # tetra3rs at its best over the sweep, its default beside; the common-star headline
    sweep = {e["setting"]: e for e in obj["tetra3rs_sweep"]}
    assert list(sweep) == ["default", "sigma_threshold=8", "matched_filter_sigma=None"]
    assert obj["tetra3rs_loo_rms_px"] == min(e["loo_rms_px"] for e in sweep.values())
    assert obj["tetra3rs_loo_rms_px"] == sweep[obj["tetra3rs_loo_setting"]]["loo_rms_px"]
    assert obj["tetra3rs_loo_rms_px_default"] == sweep["default"]["loo_rms_px"]
    assert obj["tetra3rs_loo_n_default"] == sweep["default"]["loo_n"]
    assert obj["common_stars"] == sweep[obj["tetra3rs_loo_setting"]]["common_stars"] > 50
    assert obj["alignest_common_rms_px"] < obj["tetra3rs_common_rms_px"]
    assert obj["alignest_common_rms_px_default"] == obj["alignest_loo_rms_common_px"]
    assert obj["common_stars_default"] == obj["common_n"]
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


def test_best_setting_is_the_lowest_loo_among_those_identifying_most_images():
    bench = _module("bench_images")
    sweep = [{"setting": "default", "identified_images": 8, "loo_rms_px": 0.19},
             {"setting": "a", "identified_images": 7, "loo_rms_px": 0.10},
             {"setting": "b", "identified_images": 8, "loo_rms_px": 0.15},
             {"setting": "c", "identified_images": 8, "loo_rms_px": float("nan")}]
    assert bench.best_setting(sweep)["setting"] == "b"
    none = [{"setting": "default", "identified_images": 0, "loo_rms_px": None}]
    assert bench.best_setting(none)["setting"] == "default"


def test_clearing_alignest_caches_empties_lru_caches_and_cache_dicts(monkeypatch):
    import functools
    import types

    import alignest.calibration.focal_plane.reidentify as reid
    import alignest.stars.readers  # noqa: F401 (its catalog parses are lru_caches)

    bench = _module("bench_images")
    fake = types.ModuleType("alignest._bench_cache_probe")
    calls = []

    @functools.lru_cache(maxsize=4)
    def parse(x):
        calls.append(x)
        return x

    parse.__module__ = fake.__name__
    fake.parse, fake._SOME_CACHE, fake.PUBLIC = parse, {"k": 1}, {"k": 1}
    fake._CACHE_FORMAT = {"version": 1}  # a setting about a cache, not a cache
    monkeypatch.setitem(sys.modules, fake.__name__, fake)
    parse(1)
    monkeypatch.setitem(reid._TREE_CACHE, ("probe", 0.0), None)
    cleared = bench.clear_alignest_caches()
    assert parse.cache_info().currsize == 0 and fake._SOME_CACHE == {}
    assert fake.PUBLIC == {"k": 1} and fake._CACHE_FORMAT == {"version": 1}  # left alone
    assert not reid._TREE_CACHE
    assert {"alignest._bench_cache_probe.parse", "alignest._bench_cache_probe._SOME_CACHE",
            "alignest.stars.readers._read_hipparcos_cached",
            "alignest.calibration.focal_plane.reidentify._TREE_CACHE"} <= set(cleared)
    parse(1)
    assert calls == [1, 1]  # computed again after the clear


def test_common_stars_pair_held_out_rows_within_a_pixel():
    import types

    bench = _module("bench_images")
    xy = np.array([[10.0, 10.0], [50.0, 50.0], [90.0, 5.0], [10.2, 10.1]])
    frame = types.SimpleNamespace(label=0, rows=np.array([0, 1, 2]),
                                  used=np.array([True, True, True]),
                                  residuals=np.array([[0.1, 0.0], [0.0, 0.2], [0.3, 0.0]]))
    skipped = types.SimpleNamespace(label=1, rows=np.array([3]), used=np.array([True]),
                                    residuals=np.array([[1.0, 1.0]]))
    loo = types.SimpleNamespace(frames=[frame, skipped])
    t3 = {0: (np.array([[0.5, 0.0], [0.0, 0.6]]), np.array([[50.4, 50.4], [10.5, 9.5]]))}
    ours, theirs = bench.common_stars(loo, xy, t3)
    assert ours == pytest.approx([0.01, 0.04]) and theirs == pytest.approx([0.36, 0.25])
    assert bench.common_stars(None, xy, t3) == ([], [])
