"""A calibration beside its truth (alignest.calibration.truth_comparison)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from scipy.stats import chi2 as chi2_dist

from alignest.calibration.truth_comparison import (
    _b234,
    angles_for_rotation,
    compare_files,
    compare_with_truth,
)
from alignest.errors import InputError
from alignest.stars.attitude_file import quaternion_to_matrix
from alignest.transforms.elementary import elementary_matrix


def _rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return quaternion_to_matrix(q / np.linalg.norm(q))


def _focal_plane(values: dict, sigmas: dict, correlation=None, **extra) -> dict:
    params = {n: {"value": v, "sigma": sigmas.get(n), "fixed": sigmas.get(n) is None,
                  "tied": False, "unit": "rad"} for n, v in values.items()}
    cal = {"model": "focal-plane", "attitude": "known", "parameters": params}
    if correlation is not None:
        cal["correlation"] = correlation
    cal.update(extra)
    return cal


def test_every_common_parameter_with_value_truth_difference_sigma_z():
    cal = _focal_plane({"theta1": 1.0e-3, "a10": 2.0e-4, "a00": 0.0, "a99": 5.0},
                       {"theta1": 1.0e-4, "a10": 5.0e-5})
    truth = {"parameters": {"theta1": 0.8e-3, "a10": 3.0e-4, "a00": 0.0, "b11": 1.0}}
    res = compare_with_truth(cal, [("t.json", truth)])
    out = res.to_json()
    assert list(out["parameters"]) == ["theta1", "a10", "a00"]  # in both files only
    t1 = out["parameters"]["theta1"]
    assert {"value", "truth", "difference", "sigma", "z"} <= set(t1)
    assert t1["difference"] == pytest.approx(0.2e-3)
    assert t1["z"] == pytest.approx(2.0)
    assert out["parameters"]["a10"]["z"] == pytest.approx(-2.0)
    assert out["parameters"]["a00"]["sigma"] is None and out["parameters"]["a00"]["z"] is None
    # no correlation matrix: chi2 is the sum of z^2 of the estimated parameters
    assert (out["chi2"], out["dof"]) == (pytest.approx(8.0), 2)
    assert out["p_value"] == pytest.approx(chi2_dist.sf(8.0, 2)) == pytest.approx(np.exp(-4.0))
    assert out["correlated"] is False and out["consistent"] is True  # p = 0.018 >= 0.01
    cal["parameters"]["theta1"]["value"] = 1.2e-3  # z = 4: chi2 = 20, p = 4.5e-5
    assert compare_with_truth(cal, [("t.json", truth)]).consistent is False
    assert {"parameters", "chi2", "dof", "p_value"} <= set(out)


def test_chi2_uses_the_fits_correlations():
    corr = {"names": ["a10", "theta1"], "matrix": [[1.0, 0.9], [0.9, 1.0]]}
    cal = _focal_plane({"theta1": 1.0, "a10": 1.0}, {"theta1": 1.0, "a10": 1.0}, corr)
    res = compare_with_truth(cal, [("t", {"parameters": {"theta1": 0.0, "a10": 0.0}})])
    # z = (1, 1); z^T C^-1 z = 2 / (1 + 0.9)
    assert res.correlated and res.chi2 == pytest.approx(2.0 / 1.9)
    cal["parameters"]["a10"]["value"] = -1.0  # anti-correlated errors are unlikely
    res = compare_with_truth(cal, [("t", {"parameters": {"theta1": 0.0, "a10": 0.0}})])
    assert res.chi2 == pytest.approx(2.0 / 0.1)


def test_tied_parameters_are_shown_but_not_counted():
    cal = _focal_plane({"a01": 1.0, "b10": 1.0}, {"a01": 1.0, "b10": 1.0})
    cal["parameters"]["b10"]["tied"] = True
    res = compare_with_truth(cal, [("t", {"parameters": {"a01": 0.0, "b10": 0.0}})])
    assert res.dof == 1 and res.chi2 == pytest.approx(1.0)
    assert [p.status for p in res.parameters] == ["free", "tied"]


def test_frame_attitudes_are_compared():
    rng = np.random.default_rng(3)
    a = _rotation(rng)
    small = elementary_matrix("x", 1e-5)  # 2.06 arcsec about the sensor x axis
    cal = _focal_plane({"theta1": 0.0}, {"theta1": 1.0},
                       frames=[{"frame": 7, "matrix": (small @ a).tolist(),
                                "theta_sigma": [1e-5, 1e-5, 1e-4]}])
    truth = {"parameters": {"theta1": 0.0}, "frames": [{"frame": 7, "matrix": a.tolist()}]}
    res = compare_with_truth(cal, [("t", truth)])
    (frames,) = res.rotations
    assert frames["frames"] == 1 and frames["max_frame"] == 7
    assert frames["max_arcsec"] == pytest.approx(np.degrees(1e-5) * 3600, rel=1e-6)
    assert frames["max_abs_z"] == pytest.approx(1.0, rel=1e-6)
    assert frames["frames_beyond"] == [] and res.consistent


def test_a_frame_attitude_beyond_five_sigma_differs_naming_the_frame():
    """A wrong truth file (another simulation of the same scenario) has the same
    parameters; its frame attitudes tell it apart."""
    rng = np.random.default_rng(4)
    a, b = _rotation(rng), _rotation(rng)
    sig = [1e-5, 1e-5, 1e-4]
    frames = [{"frame": 1, "matrix": (elementary_matrix("y", 2e-5) @ a).tolist(),
               "theta_sigma": sig},                                   # 2 sigma: fine
              {"frame": "f2", "matrix": (elementary_matrix("x", 6e-5) @ b).tolist(),
               "theta_sigma": sig}]                                   # 6 sigma
    cal = _focal_plane({"theta1": 0.0}, {"theta1": 1.0}, frames=frames)
    truth = {"parameters": {"theta1": 0.0},
             "frames": [{"frame": 1, "matrix": a.tolist()}, {"frame": "f2", "matrix": b.tolist()}]}
    res = compare_with_truth(cal, [("t", truth)])
    assert res.p_value > 0.5  # the parameters agree
    assert not res.consistent
    (frames_summary,) = res.rotations
    assert frames_summary["max_z_frame"] == "f2"
    assert [f["frame"] for f in frames_summary["frames_beyond"]] == ["f2"]
    assert res.discrepancies == ("1 frame attitude(s) beyond 5 sigma of the truth about a "
                                 "sensor axis: frame f2 (6.0 sigma)",)
    text = res.format()
    assert "the calibration DIFFERS from the truth: 1 frame attitude(s) beyond 5 sigma" in text
    assert "(the parameters alone are consistent)" in text
    assert res.to_json()["consistent"] is False


def _starlist_cal(tmp_path, content: bytes = b"frame,star,x,y\n0,HIP 1,1.5,2.25\n") -> dict:
    import hashlib

    (tmp_path / "st.csv").write_bytes(content)
    return _focal_plane({"theta1": 0.0}, {"theta1": 1.0}, starlist={
        "path": "st.csv", "name": "st.csv", "sha256": hashlib.sha256(content).hexdigest(),
        "rows": 1}, residuals=[{"frame": 0, "star": "HIP 1", "x": 1.5, "y": 2.25}])


def test_a_truth_of_another_star_list_is_warned_about(tmp_path):
    cal = _starlist_cal(tmp_path)
    truth = {"parameters": {"theta1": 0.0}, "starlist": "st.csv"}
    tname = str(tmp_path / "st.truth.json")
    assert compare_with_truth(cal, [(tname, truth)], "c.json").warnings == ()  # its own
    # another star list, not at hand: the names differ
    other = {"parameters": {"theta1": 0.0}, "starlist": "runs/st_b.csv"}
    (w,) = compare_with_truth(cal, [("st_b.truth.json", other)], "c.json").warnings
    assert w == ("st_b.truth.json is the truth of the star list 'runs/st_b.csv', c.json a "
                 "calibration of 'st.csv' (the truth's star list is not at hand to compare "
                 "their rows): is it the right truth file?")
    # the same file name beside the truth, other rows (a re-simulated st.csv)
    sub = tmp_path / "again"
    sub.mkdir()
    (sub / "st.csv").write_bytes(b"frame,star,x,y\n0,HIP 1,1.5,3\n")
    (w,) = compare_with_truth(cal, [(str(sub / "st.truth.json"), truth)], "c.json").warnings
    assert w == (f"{sub / 'st.truth.json'} is the truth of {sub / 'st.csv'}, but only 0 % of "
                 "the rows c.json calibrated (st.csv) are rows of it: is it the right truth "
                 "file?")
    # an identified copy of the truth's list of blips (alignest identify): its rows are
    # the blips' rows, under another name and with other bytes: no warning
    (sub / "blips.csv").write_bytes(b"# simulated\nstar,x,y,frame\n,1.5,2.25,0\n,7,8,0\n")
    blips = {"parameters": {"theta1": 0.0}, "starlist": "blips.csv"}
    assert compare_with_truth(cal, [(str(sub / "blips.truth.json"), blips)]).warnings == ()
    # an older calibration.json without the key: nothing to check
    del cal["starlist"]
    assert compare_with_truth(cal, [("st_b.truth.json", other)]).warnings == ()


def test_compare_prints_the_warning_on_stderr(tmp_path, capsys):
    from alignest.cli import main

    cal = _starlist_cal(tmp_path)
    (tmp_path / "c.json").write_text(json.dumps(cal))
    (tmp_path / "t.json").write_text(json.dumps({"parameters": {"theta1": 0.5},
                                                 "starlist": "other.csv"}))
    assert main(["compare", str(tmp_path / "c.json"), str(tmp_path / "t.json")]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith(f"alignest: warning: {tmp_path / 't.json'} is the truth of "
                                   "the star list 'other.csv'")
    assert "\nwarning: " in captured.out  # and in the printed comparison


def test_angles_for_rotation_inverts_b4_b3_b2():
    q = np.array([0.3, -0.2, 0.1])
    got = angles_for_rotation(_b234(q), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(got, q, atol=1e-12)
    with pytest.raises(InputError, match="cannot be written as B4 B3 B2"):
        angles_for_rotation(2.0 * np.eye(3), [0.0, 0.0, 0.0])


def _junocam(b1, p, sigma=1e-4) -> dict:
    names = ["p1", "p2", "p3", "p4", "p5"]
    vals = list(p) + [-0.0778, 1480.0]
    return {"parameters": {n: {"value": v, "sigma": sigma, "fixed": False}
                           for n, v in zip(names, vals, strict=True)},
            "B1": b1.tolist(), "R0": (_b234(np.asarray(p)) @ b1).tolist()}


def test_junocam_p1_p3_are_compared_in_the_calibrations_frame():
    """The same R0 from another start B1: the truth's p1-p3 (on top of the true R0)
    mapped to the calibration's B1 equal the calibration's, whatever B1 is."""
    rng = np.random.default_rng(1)
    r0_true = _rotation(rng)
    b1 = _b234(np.array([0.02, -0.01, 0.03])).T @ r0_true  # a start 2 degrees off
    p_cal = angles_for_rotation(r0_true @ b1.T, [0.0, 0.0, 0.0])
    cal = _junocam(b1, p_cal)
    truth = {"parameters": {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": -0.0778, "p5": 1480.0},
             "R0": r0_true.tolist()}
    res = compare_with_truth(cal, [("t", truth)])
    got = {p.name: p for p in res.parameters}
    for n in ("p1", "p2", "p3"):
        assert got[n].truth == pytest.approx(got[n].value, abs=1e-12)
        assert got[n].note == "truth mapped to the calibration's B1"
    assert abs(got["p1"].value) > 0.005  # not trivially zero
    assert res.rotations[0]["angle_arcsec"] == pytest.approx(0.0, abs=1e-6)
    # a calibration 1e-4 rad off about the optical axis (p1) shows it, and only there
    cal = _junocam(b1, p_cal + np.array([1e-4, 0.0, 0.0]))
    res = compare_with_truth(cal, [("t", truth)])
    z = {p.name: p.z for p in res.parameters}
    assert z["p1"] == pytest.approx(1.0, rel=1e-6)
    assert abs(z["p2"]) < 1e-6 and abs(z["p3"]) < 1e-6
    assert res.rotations[0]["angle_arcsec"] == pytest.approx(np.degrees(1e-4) * 3600, rel=1e-6)


def test_joint_junocam_calibration_matches_swaths_by_star_list():
    rng = np.random.default_rng(2)
    r0 = [_rotation(rng), _rotation(rng)]
    swaths = []
    for k in range(2):
        b1 = _b234(np.array([0.01, 0.0, -0.01])).T @ r0[k]
        p = angles_for_rotation(r0[k] @ b1.T, [0.0, 0.0, 0.0])
        sw = _junocam(b1, p)
        sw["parameters"] = {n: v for n, v in sw["parameters"].items() if n != "p5"}
        sw["starlist"] = f"runs/s{k}.csv"
        swaths.append(sw)
    cal = {"parameters": {**swaths[0]["parameters"],
                          "p5": {"value": 1481.0, "sigma": 0.5, "fixed": False}},
           "B1": swaths[0]["B1"], "R0": swaths[0]["R0"], "swaths": swaths}
    truths = [(f"t{k}", {"parameters": {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": -0.0778,
                                        "p5": 1480.0}, "R0": r0[k].tolist(),
                         "starlist": f"runs/s{k}.csv"}) for k in (1, 0)]
    res = compare_with_truth(cal, truths)
    names = [p.name for p in res.parameters]
    assert names == ["p1_s2", "p2_s2", "p3_s2", "p4_s2", "p1_s1", "p2_s1", "p3_s1", "p4_s1",
                     "p5"]
    got = {p.name: p for p in res.parameters}
    assert got["p5"].z == pytest.approx(2.0)
    assert got["p2_s2"].difference == pytest.approx(0.0, abs=1e-12)
    assert res.model == "junocam, 2 swaths"
    truths[1][1]["parameters"]["p5"] = 1470.0
    with pytest.raises(InputError, match="disagree on the shared p5"):
        compare_with_truth(cal, truths)
    truths[0][1]["starlist"] = "elsewhere.csv"
    with pytest.raises(InputError, match="t1: its star list 'elsewhere.csv' is not one of"):
        compare_with_truth(cal, truths)


def test_mismatched_and_malformed_files(tmp_path):
    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps(_focal_plane({"theta1": 1.0}, {"theta1": 1.0})))
    truth = tmp_path / "t.json"
    truth.write_text('{"parameters": {"theta1": 0.5}}')
    assert compare_files(cal, [truth]).parameters[0].z == pytest.approx(0.5)
    with pytest.raises(InputError, match="truth file '.*nope.json' does not exist"):
        compare_files(cal, [tmp_path / "nope.json"])
    bad = tmp_path / "bad.json"
    bad.write_text('{\n"parameters": {\n"theta1": ,\n}}')
    with pytest.raises(InputError, match=r"bad.json, line 3: not valid JSON"):
        compare_files(cal, [bad])
    other = tmp_path / "other.json"
    other.write_text('{"parameters": {"p5": 1480.0}, "R0": [[1,0,0],[0,1,0],[0,0,1]]}')
    with pytest.raises(InputError, match="is the truth of a JunoCam swath"):
        compare_files(cal, [other])
    disjoint = tmp_path / "disjoint.json"
    disjoint.write_text('{"parameters": {"b99": 1.0}}')
    with pytest.raises(InputError, match="have no parameter in common"):
        compare_files(cal, [disjoint])
    empty = tmp_path / "empty.json"
    empty.write_text("{}")
    with pytest.raises(InputError, match="empty.json: no 'parameters' object"):
        compare_files(cal, [empty])
    with pytest.raises(InputError, match="not a calibration.json of alignest calibrate"):
        compare_files(truth, [truth])


def test_the_p_value_does_not_import_scipy_stats(tmp_path):
    """``alignest compare`` takes its p-value from ``scipy.special.chdtrc``: importing
    ``scipy.stats`` (half a second) for one survival function is not needed."""
    import subprocess
    import sys

    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps(_focal_plane({"theta1": 1.0, "a10": 0.0},
                                           {"theta1": 1.0, "a10": 1.0})))
    truth = tmp_path / "t.json"
    truth.write_text('{"parameters": {"theta1": 0.5, "a10": 3.0}}')
    code = ("import sys\nfrom alignest.calibration.truth_comparison import compare_files\n"
            f"res = compare_files({str(cal)!r}, [{str(truth)!r}])\n"
            "print(repr(res.p_value), 'scipy.stats' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    assert float(out[0]) == pytest.approx(chi2_dist.sf(0.25 + 9.0, 2))
    assert out[1] == "False"


def _junocam_with_starlist(tmp_path, name: str, rows: list[tuple[float, float]]):
    """A star-list file of ``rows`` and the single-swath calibration of it (its
    ``starlist`` record and residuals at those positions)."""
    path = tmp_path / name
    path.write_text("star,x,y\n" + "".join(f"HIP {k},{x},{y}\n" for k, (x, y) in
                                          enumerate(rows)))
    rng = np.random.default_rng(3)
    r0 = _rotation(rng)
    cal = _junocam(r0, np.zeros(3))
    cal["starlist"] = {"path": str(path), "name": name, "rows": len(rows),
                       "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    cal["residuals"] = [{"star": f"HIP {k}", "x": x, "y": y} for k, (x, y) in enumerate(rows)]
    truth = {"parameters": {"p1": 0.0, "p2": 0.0, "p3": 0.0, "p4": -0.0778, "p5": 1480.0},
             "R0": r0.tolist(), "starlist": str(path)}
    return cal, truth


def test_a_junocam_truth_of_another_star_list_is_warned_about(tmp_path):
    """As for focal-plane calibrations: calibration.json's ``starlist`` record against
    the truth's star list (bytes, else rows, else file names)."""
    cal, truth = _junocam_with_starlist(tmp_path, "red.csv", [(10.5, 20.0), (30.0, 40.25)])
    tname = str(tmp_path / "red.truth.json")
    assert compare_with_truth(cal, [(tname, truth)], "c.json").warnings == ()
    other = tmp_path / "again"
    other.mkdir()
    (other / "red.csv").write_text("star,x,y\nHIP 0,11,20\nHIP 1,30,41\n")  # re-simulated
    (w,) = compare_with_truth(cal, [(str(other / "red.truth.json"), dict(
        truth, starlist="red.csv"))], "c.json").warnings
    assert w == (f"{other / 'red.truth.json'} is the truth of {other / 'red.csv'}, but only "
                 f"0 % of the rows c.json calibrated ({tmp_path / 'red.csv'}) are rows of it: "
                 "is it the right truth file?")
    (w,) = compare_with_truth(cal, [("g.truth.json", dict(truth, starlist="green.csv"))],
                              "c.json").warnings
    assert "is the truth of the star list 'green.csv', c.json a calibration of" in w


def test_joint_junocam_truths_are_checked_against_their_swaths_star_lists(tmp_path):
    """A joint calibration's ``starlist`` is the list of its swaths' records; each truth is
    checked against its swath's record and rows (``residual_range``), and a truth whose
    star list is found beside it is matched to the swath of the same bytes even when
    the paths differ."""
    parts = [_junocam_with_starlist(tmp_path, f"s{k}.csv", [(1.0 + k, 2.0), (3.0, 4.0 + k)])
             for k in (0, 1)]
    swaths = []
    for k, (c, _) in enumerate(parts):
        sw = {key: c[key] for key in ("parameters", "B1", "R0")}
        sw["parameters"] = {n: v for n, v in sw["parameters"].items() if n != "p5"}
        sw["starlist"] = f"elsewhere/s{k}.csv"  # the path calibrate was given
        sw["residual_range"] = [2 * k, 2 * k + 2]
        swaths.append(sw)
    cal = {"parameters": {**swaths[0]["parameters"],
                          "p5": {"value": 1480.0, "sigma": 0.5, "fixed": False}},
           "B1": swaths[0]["B1"], "R0": swaths[0]["R0"], "swaths": swaths,
           "starlist": [c["starlist"] for c, _ in parts],
           "residuals": parts[0][0]["residuals"] + parts[1][0]["residuals"]}
    truths = [(str(tmp_path / f"s{k}.truth.json"), dict(t, starlist=f"s{k}.csv"))
              for k, (_, t) in enumerate(parts)][::-1]
    res = compare_with_truth(cal, truths, "c.json")
    assert [p.name for p in res.parameters][:4] == ["p1_s2", "p2_s2", "p3_s2", "p4_s2"]
    assert res.warnings == ()
    # swath 2's star list re-simulated beside its truth (other rows): its truth is of
    # another list, which the comparison says (swath 1's is still right)
    sub = tmp_path / "again"
    sub.mkdir()
    (sub / "s1.csv").write_text("star,x,y\nHIP 0,9,9\nHIP 1,8,8\n")
    swaths[1]["readout_start_line"] = 3.0
    wrong = (str(sub / "s1.truth.json"), dict(parts[1][1], starlist="s1.csv",
                                              camera={"readout_start_line": 3.0}))
    (w,) = compare_with_truth(cal, [truths[1], wrong], "c.json").warnings
    assert w == (f"{sub / 's1.truth.json'} is the truth of {sub / 's1.csv'}, but only 0 % of "
                 f"the rows c.json calibrated ({tmp_path / 's1.csv'}) are rows of it: is it "
                 "the right truth file?")
    # a calibration.json of an earlier version (no starlist key): nothing to check
    del cal["starlist"]
    assert compare_with_truth(cal, [truths[1], wrong], "c.json").warnings == ()
