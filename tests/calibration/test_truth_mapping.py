"""A star tracker's truth in the terms of a calibration with another F or centre
(alignest.calibration.truth_mapping), and ``alignest compare`` with it."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.calibration.truth_comparison import compare_with_truth
from alignest.calibration.truth_mapping import map_truth, needs_mapping
from alignest.geometry.monomials import coefficient_names

SHUSTER_LOPES = {"name": "shuster-lopes", "fixed": {"a00": 0.0, "b00": 0.0},
                 "ties": {"b10": {"terms": {"a01": 1.0}, "offset": 0.0}}}

TRUE = {"theta1": 3.5e-4, "theta2": -2.6e-4, "theta3": 8.7e-4, "a10": 2e-4, "a01": -5e-5,
        "b10": -5e-5, "b01": 1.5e-4, "a20": 3e-5, "b02": -2e-5, "a30": -0.066, "a12": -0.066,
        "b21": -0.066, "b03": -0.066}


def _truth(focal=5807.6, centre=(1023.5, 1023.5)) -> dict:
    names = ("theta1", "theta2", "theta3") + coefficient_names(3)
    return {"order": 3, "distortion_model": "polynomial", "units": "px", "sigma": 0.05,
            "focal_px": focal, "centre_px": list(centre), "detector_px": [2048, 2048],
            "parameters": {n: TRUE.get(n, 0.0) for n in names}, "starlist": "st.csv"}


def _calibration(values: dict, focal: float, centre, sigma: float = 1e-6,
                 attitude: str = "known") -> dict:
    params = {}
    for n, v in values.items():
        if n.startswith("theta") and attitude == "estimated":
            continue
        fixed = n in SHUSTER_LOPES["fixed"]
        tied = n in SHUSTER_LOPES["ties"]
        params[n] = {"value": v, "sigma": None if fixed else sigma, "fixed": fixed,
                     "tied": tied, "unit": "rad" if n.startswith("theta") else ""}
    return {"model": "focal-plane", "distortion": "polynomial", "order": 3,
            "constraints": SHUSTER_LOPES, "attitude": attitude, "units": "px",
            "focal_px": focal, "centre": list(centre), "parameters": params}


def test_another_focal_length_is_the_scale_terms_exactly():
    """``F_c (x + D_c(x)) = F_t (x + D_t(x))``: ``a_ij' = s a_ij`` with ``s = F_t / F_c``,
    but ``a10' = s (1 + a10) - 1`` and ``b01' = s (1 + b01) - 1``; theta unchanged."""
    truth = _truth()
    s = 5807.6 / 5790.0
    expect = {n: s * v for n, v in truth["parameters"].items()}
    expect.update({n: truth["parameters"][n] for n in ("theta1", "theta2", "theta3")})
    expect["a10"] = s * (1 + TRUE["a10"]) - 1
    expect["b01"] = s * (1 + TRUE["b01"]) - 1
    cal = _calibration(expect, 5790.0, (1023.5, 1023.5))
    assert needs_mapping(cal, truth)
    m = map_truth(cal, truth)
    assert m.residual_px < 1e-9
    for n, v in expect.items():
        assert m.values[n] == pytest.approx(v, abs=1e-13), n
    assert np.allclose(m.rotation, np.eye(3), atol=1e-13)
    assert m.camera_max_px < 1e-9  # this calibration is the true camera
    # compare: consistent (before the mapping a10, b01 were 3e-3 off, z ~ 3000)
    res = compare_with_truth(cal, [("t", truth)])
    assert res.consistent and max(abs(p.z) for p in res.parameters if p.z is not None) < 1e-3
    assert res.camera["mapped"] and res.camera["truth_focal_px"] == 5807.6
    assert any("--focal-px 5790" in n for n in res.notes)
    assert [p.note for p in res.parameters if p.name == "a10"] == [
        "truth mapped to the calibration's F, C"]


def test_another_centre_is_a_rotation_and_a_recentred_polynomial():
    """A centre ``dC`` px off is, to first order, ``theta2 -= dCx / F``, ``theta1 += dCy /
    F`` (eq 59), and the polynomial of the same order reproduces the camera to far below
    the noise."""
    truth = _truth()
    centre = (1030.0, 1015.0)
    cal = _calibration(truth["parameters"], 5807.6, centre)
    m = map_truth(cal, truth)
    assert m.residual_px < 0.01  # px, over the 2048-px detector (noise 0.05 px)
    d = (np.array([1023.5, 1023.5]) - np.array(centre)) / 5807.6
    assert m.values["theta2"] - TRUE["theta2"] == pytest.approx(-d[0], rel=0.02)
    assert m.values["theta1"] - TRUE["theta1"] == pytest.approx(d[1], rel=0.02)
    assert m.values["a00"] == 0.0 and m.values["b10"] == m.values["a01"]  # its constraints
    # a calibration equal to the mapped truth is consistent; the truth's own numbers are not
    good = _calibration(m.values, 5807.6, centre, sigma=1e-5)
    assert compare_with_truth(good, [("t", truth)]).consistent
    same_numbers = _calibration(truth["parameters"], 5807.6, centre, sigma=1e-5)
    res = compare_with_truth(same_numbers, [("t", truth)])
    assert not res.consistent and res.camera["max_px"] > 1.0


def test_estimated_attitude_frames_are_compared_through_the_common_rotation():
    from alignest.geometry.rotations import rotation_matrix

    truth = _truth()
    rng = np.random.default_rng(1)
    true_frames = [rotation_matrix(rng.normal(size=3)) for _ in range(3)]
    truth["frames"] = [{"frame": k, "matrix": (rotation_matrix(
        np.array([TRUE[n] for n in ("theta1", "theta2", "theta3")])) @ a).tolist()}
        for k, a in enumerate(true_frames)]
    centre = (1030.0, 1015.0)
    m = map_truth(_calibration(truth["parameters"], 5807.6, centre), truth)
    cal = _calibration(m.values, 5807.6, centre, sigma=1e-5, attitude="estimated")
    cal["frames"] = [{"frame": k, "theta_sigma": [1e-6] * 3, "matrix": (rotation_matrix(
        np.array([m.values[n] for n in ("theta1", "theta2", "theta3")])) @ a).tolist()}
        for k, a in enumerate(true_frames)]
    res = compare_with_truth(cal, [("t", truth)])
    (frames,) = res.rotations
    assert frames["max_arcsec"] < 1e-6 and res.consistent
    # unmapped, every frame is 1.3 mrad (270 arcsec, 1300 sigma) off
    cal["centre"] = [1023.5, 1023.5]
    res = compare_with_truth(cal, [("t", truth)])
    assert res.rotations[0]["max_arcsec"] > 200 and not res.consistent


def test_a_model_that_cannot_be_the_true_camera_differs():
    """Order 1 with the true cubic distortion of several px: no F, C makes it the true
    camera; the mapping says by how much and the comparison differs."""
    truth = _truth()
    cal = _calibration({n: 0.0 for n in ("theta1", "theta2", "theta3")
                        + coefficient_names(1)}, 5790.0, (1023.5, 1023.5))
    cal["order"] = 1
    res = compare_with_truth(cal, [("t", truth)])
    assert res.camera["mapping_residual_px"] > 1.0
    assert not res.consistent
    assert "cannot be the true camera" in res.discrepancies[0]


def _bc(values: dict, focal: float, centre, held=("ppx", "ppy")) -> tuple[dict, dict]:
    names = ("theta1", "theta2", "theta3", "k1", "k2", "k3", "p1", "p2", "dfocal", "ppx", "ppy")
    truth = {"distortion_model": "brown-conrady", "units": "px", "sigma": 0.05,
             "focal_px": 5807.6, "centre_px": [1023.5, 1023.5], "detector_px": [2048, 2048],
             "parameters": {n: values.get(n, 0.0) for n in names}}
    params = {n: {"value": values.get(n, 0.0), "sigma": None if n in held else 1e-6,
                  "fixed": n in held, "tied": False, "unit": ""} for n in names}
    cal = {"model": "focal-plane", "distortion": "brown-conrady", "order": None,
           "constraints": {"fixed": {n: 0.0 for n in held}, "ties": {}}, "attitude": "known",
           "units": "px", "focal_px": focal, "centre": list(centre), "parameters": params}
    return truth, cal


def test_brown_conrady_focal_length_is_dfocal_and_a_held_principal_point_is_not_a_shift():
    values = {"theta1": 1e-4, "k1": -0.5, "k2": 0.2, "p1": 1e-4, "dfocal": 1e-3}
    truth, cal = _bc(values, 5790.0, (1023.5, 1023.5))
    m = map_truth(cal, truth)
    # f' (1 + dfocal') = f (1 + dfocal): the same camera, exactly
    assert m.values["dfocal"] == pytest.approx(5807.6 / 5790.0 * 1.001 - 1, abs=1e-12)
    assert m.values["k1"] == pytest.approx(-0.5, abs=1e-10) and m.residual_px < 1e-8
    # another centre with the principal point held there: the model can be the lens (the
    # mapping frees the held ppx, ppy), but not with them held -- both are named
    truth, cal = _bc(values, 5807.6, (1030.0, 1015.0))
    res = compare_with_truth(cal, [("t", truth)])
    assert res.camera["mapping_residual_px"] < 1e-6 and not res.consistent
    assert [d.split()[0] for d in res.discrepancies] == ["ppx", "ppy"]
    assert all("cannot be the true camera" in d for d in res.discrepancies)
    shown = {p.name: p for p in res.parameters}
    assert shown["ppx"].truth == pytest.approx((1023.5 - 1030.0) / 5807.6, rel=1e-3)
    assert shown["ppx"].status == "fixed" and shown["ppx"].difference != 0.0
    # held at the true principal point in the calibration's terms: consistent
    for n in cal["parameters"]:
        cal["parameters"][n]["value"] = shown[n].truth
    res = compare_with_truth(cal, [("t", truth)])
    assert res.consistent and not res.discrepancies
    # freed (--free ppx,ppy), the principal point takes the shift
    truth, cal = _bc(values, 5807.6, (1030.0, 1015.0), held=())
    m = map_truth(cal, truth)
    assert m.residual_px < 1e-6
    assert m.values["ppx"] == pytest.approx((1023.5 - 1030.0) / 5807.6, rel=1e-3)


def test_the_same_geometry_compares_without_a_camera_line_when_the_field_is_unknown():
    """Nothing to map, and nowhere to compare the cameras: the parameters are compared
    as before (no error)."""
    cal = {"model": "focal-plane", "attitude": "known", "units": "px", "focal_px": 100.0,
           "centre": [1.0, 1.0], "order": 1,
           "parameters": {"theta1": {"value": 0.0, "sigma": 1.0}}}
    truth = {"parameters": {"theta1": 0.5}, "focal_px": 100.0, "centre_px": [1.0, 1.0],
             "order": 1}
    res = compare_with_truth(cal, [("t", truth)])
    assert res.camera is None and res.consistent and res.parameters[0].z == -0.5


@pytest.mark.slow  # a simulation and three calibrations of 12 frames
def test_a_wrong_held_parameter_differs_whatever_the_focal_length(tmp_path, monkeypatch,
                                                                   capsys):
    """Review-5 finding 1: ``--fix a30`` held 0.003 off the true a30 differs with the
    simulation's F and with F = 5900 px alike, naming a30. The mapping used to hold a30 at
    the calibration's value, so the free coefficients that absorbed it matched a mapped
    "truth" that had absorbed it too (chi2 18 for 19, consistent); held at the true a30 in
    F = 5900 terms (``s a30``, ``s = F_t / F_c``) it is consistent."""
    import json
    from pathlib import Path

    from alignest.cli import main

    example = Path(__file__).resolve().parents[2] / "scenarios" / "star_tracker" / "example.toml"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "st.toml").write_text(example.read_text().replace("count = 30", "count = 12"))
    assert main(["simulate-starlist", "st.toml", "--out", "st.csv", "--attitude-out",
                 "att.csv"]) == 0
    true_a30 = json.loads((tmp_path / "st.truth.json").read_text())["parameters"]["a30"]
    common = ["calibrate", "st.csv", "--model", "focal-plane", "--order", "3", "--epoch",
              "2025.000684", "--attitude", "known", "--attitude-file", "att.csv",
              "--detector-size", "2048,2048", "--centre", "1023.5,1023.5"]
    s = 5807.6 / 5900.0
    runs = {"same": ("5807.6", true_a30 + 0.003), "other": ("5900", s * true_a30 + 0.003),
            "right": ("5900", s * true_a30)}
    verdicts = {}
    for name, (focal, a30) in runs.items():
        assert main(common + ["--focal-px", focal, "--fix", f"a30={a30!r}", "--out",
                              name]) == 0
        capsys.readouterr()
        assert main(["compare", f"{name}/calibration.json", "st.truth.json", "--json"]) == 0
        verdicts[name] = json.loads(capsys.readouterr().out)
    for name in ("same", "other"):
        out = verdicts[name]
        assert not out["consistent"], name
        assert [d.split()[0] for d in out["discrepancies"]] == ["a30"], out["discrepancies"]
        row = out["parameters"]["a30"]
        assert row["status"] == "fixed" and row["difference"] == pytest.approx(0.003, rel=1e-6)
        (held,) = out["camera"]["held"]
        assert held["miss_px"] > out["camera"]["precision_px"]
    assert verdicts["other"]["parameters"]["a30"]["truth"] == pytest.approx(s * true_a30)
    right = verdicts["right"]
    assert right["consistent"] and right["discrepancies"] == []
    assert right["camera"]["held"][0]["miss_px"] < 1e-6
