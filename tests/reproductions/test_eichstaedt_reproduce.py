"""Eichstaedt (2016) Appendix A: refit in replica mode, the corrected runs, the JSON object.

Acceptance (issue 5, item 5): refitting in replica mode with the paper's discard set
reproduces each run's printed p4 within 1e-7 rad, p5, p6, p7 within 0.05 px, K1 and K2
within 0.5 %, and the RMS within 0.002 px.
"""

import json

import numpy as np
import pytest

from alignest.geometry.rotations import rotation_matrix_from_axis_angle
from alignest.reproductions.eichstaedt_2016 import (
    RUNS,
    compare_rotation,
    format_report,
    load_printed,
    reproduce,
)

TOL = {"p4": 1e-7, "p5": 0.05, "p6": 0.05, "p7": 0.05}
PARAMS = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")


@pytest.fixture(scope="module")
def result():
    return reproduce()


@pytest.mark.parametrize("run", RUNS)
def test_replica_refit_reproduces_the_printed_parameters(result, run):
    entry = result["runs"][run]
    paper, fit = entry["paper"], entry["replica"]["fit"]
    for name, tol in TOL.items():
        assert abs(fit["parameters"][name]["value"] - paper["parameters"][name]) <= tol, name
    for name in ("K1", "K2"):
        ours, theirs = fit["parameters"][name]["value"], paper["parameters"][name]
        if theirs == 0.0:
            assert ours == 0.0 and fit["parameters"][name]["fixed"]
        else:
            assert abs(ours / theirs - 1.0) <= 0.005, name
    assert abs(fit["rms_px"] - paper["rms_px"]) <= 0.002
    assert (fit["n_used"], fit["n_discarded"]) == (paper["n_used"], paper["n_discarded"]) \
        == (68, 10)
    pred = entry["replica"]["prediction_residual_px"]
    assert pred["median"] <= 0.01 and pred["max"] <= 0.05
    # the refitted frame-0 matrix is the printed one (B1 = A.1's, rotated by p1..p3)
    cal = result.details[run].replica
    np.testing.assert_allclose(cal.R0, np.array(result.details[run].printed["R"]), atol=2e-5)


def test_run_configurations_fix_and_free_what_the_paper_did(result):
    for run in RUNS:
        for label, fit in (("replica", result["runs"][run]["replica"]["fit"]),
                           ("corrected", result["runs"][run]["corrected"])):
            fixed = {n for n, p in fit["parameters"].items() if p["fixed"]}
            expect = {"A.1": {"p7", "K2"}, "A.2": {"p7"}, "A.3": {"K2"}, "A.4": set()}[run]
            assert fixed == expect, (run, label)


def test_corrected_runs(result):
    for run in RUNS:
        cor, paper = result["runs"][run]["corrected"], result["runs"][run]["paper"]
        assert cor["rms_px"] < 0.95 < 3.4 < paper["rms_px"]
        assert (cor["n_used"], cor["n_discarded"]) == (76, 2)
        p = cor["parameters"]
        # the optical centre x and the focal length agree with the NAIF kernel's within px
        assert abs(p["p6"]["value"] - 814.21) < 3.0
        assert abs(p["p5"]["value"] - 10.95637 / 0.0074) < 6.0
        if not p["p7"]["fixed"]:
            assert abs(p["p7"]["value"] - 600.0) < 3 * p["p7"]["sigma"]
    k2 = result["runs"]["A.2"]["corrected"]["parameters"]
    assert k2["K1"]["value"] == pytest.approx(-5.96e-8, rel=0.05)  # NAIF: -5.9624e-8
    assert k2["K2"]["value"] == pytest.approx(2.74e-14, rel=0.3)  # NAIF: 2.7382e-14


def test_json_object_has_the_issue_keys_and_the_r0_comparison(result):
    """The issue's keys, plus (added later, nothing renamed) R0 and its comparison."""
    obj = json.loads(json.dumps(result))
    assert set(obj) == {"runs"} and list(obj["runs"]) == list(RUNS)
    issue_keys = {"parameters", "rms_px", "n_used", "n_discarded"}
    fit_keys = issue_keys | {"R0", "R0_paper_max_abs_diff", "R0_angle_to_paper_arcsec"}
    for entry in obj["runs"].values():
        assert set(entry) == {"paper", "replica", "corrected"}
        assert set(entry["paper"]) == issue_keys | {"R0"}
        assert set(entry["paper"]["parameters"]) == {"p4", "p5", "p6", "p7", "K1", "K2"}
        assert all(isinstance(v, float) for v in entry["paper"]["parameters"].values())
        assert set(entry["replica"]) == {"prediction_residual_px", "fit"}
        assert set(entry["replica"]["prediction_residual_px"]) == {"median", "max"}
        for fit in (entry["replica"]["fit"], entry["corrected"]):
            assert set(fit) == fit_keys and set(fit["parameters"]) == set(PARAMS)
            for p in fit["parameters"].values():
                assert set(p) == {"value", "sigma", "fixed"}


def test_format_report_from_the_result_and_from_plain_json(result):
    text = format_report(result)
    assert "PAPER DEFECT (a)" in text and "PAPER DEFECT (b)" in text
    for run in RUNS:
        assert f"Run {run}" in text
    assert "Assigned Blip Pos" in text and "corrected: discarded HR 4846 (line 54" in text
    plain = format_report(json.loads(json.dumps(result)))
    assert "Run A.4" in plain and "replica fit: RMS" in plain


def _angle_arcsec_by_trace(a, b):
    """Rotation angle between two proper rotations from the trace (independent formula)."""
    c = np.clip((np.trace(a @ b.T) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)) * 3600.0)


def _polar_rotation(m):
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def test_compare_rotation_of_a_sheared_matrix():
    """The angle ignores the symmetric stretch of a non-orthonormal matrix; the element
    difference does not."""
    rot = rotation_matrix_from_axis_angle(np.array([0.3, -0.5, 0.8]), 0.7)
    q = rotation_matrix_from_axis_angle(np.array([1.0, 2.0, 2.0]), 0.4)
    stretch = q @ np.diag([1.0066, 1.0, 0.9934]) @ q.T  # the paper's singular values
    paper = stretch @ rot
    c = compare_rotation(rot, paper)
    assert c["angle_arcsec"] < 1e-6
    assert c["max_abs_diff"] == pytest.approx(np.abs(rot - paper).max(), rel=1e-12)
    assert c["max_abs_diff"] > 1e-3
    tilt = rotation_matrix_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(10.0 / 3600))
    c = compare_rotation(tilt @ rot, paper)
    assert c["angle_arcsec"] == pytest.approx(10.0, rel=1e-6)
    assert compare_rotation(rot, rot) == {"max_abs_diff": 0.0, "angle_arcsec": 0.0}


def test_compare_rotation_rejects_a_wrong_shape():
    from alignest.errors import InputError

    with pytest.raises(InputError, match="3 x 3"):
        compare_rotation(np.eye(3), np.eye(2))


def test_r0_beside_the_printed_rotation_in_json(result):
    printed = load_printed()
    for run in RUNS:
        entry = result["runs"][run]
        paper_R = np.array(printed["runs"][run]["R"])
        np.testing.assert_array_equal(np.array(entry["paper"]["R0"]), paper_R)
        for label, fit, cal in (("replica", entry["replica"]["fit"], result.details[run].replica),
                                ("corrected", entry["corrected"], result.details[run].corrected)):
            ours = np.array(fit["R0"])
            np.testing.assert_array_equal(ours, cal.R0)
            assert fit["R0_paper_max_abs_diff"] == pytest.approx(
                np.abs(ours - paper_R).max(), rel=1e-12), (run, label)
            assert fit["R0_angle_to_paper_arcsec"] == pytest.approx(
                _angle_arcsec_by_trace(_polar_rotation(ours), _polar_rotation(paper_R)),
                rel=1e-4, abs=0.05), (run, label)
        # the replica's R0 is the printed matrix (B1 = A.1's, rotated by p1..p3)
        assert entry["replica"]["fit"]["R0_paper_max_abs_diff"] < 2e-5
        assert entry["replica"]["fit"]["R0_angle_to_paper_arcsec"] < 5.0
        cor = entry["corrected"]
        np.testing.assert_allclose(np.array(cor["R0"]) @ np.array(cor["R0"]).T, np.eye(3),
                                   atol=1e-12)
        # p7 near 600: within 0.1 deg of the paper's rotation; the paper's p7 of 480-488
        # turned its frame by 3.5-4.6 deg about the spin axis
        if run in ("A.1", "A.2"):
            assert 100.0 < cor["R0_angle_to_paper_arcsec"] < 360.0
        else:
            assert 3.0 * 3600 < cor["R0_angle_to_paper_arcsec"] < 5.0 * 3600


def _row_text(row):
    return "[" + "".join(f"{v:14.10f}" for v in row) + "]"


def test_report_prints_the_printed_rotation_beside_r0(result):
    printed = load_printed()
    for text in (format_report(result), format_report(json.loads(json.dumps(result)))):
        assert "paper p1 .. p3 print '-': Appendix A does not print them" in text
        for run in RUNS:
            block = text[text.index(f"Run {run}"):]
            block = block[:block.index("Run ", 5)] if "Run " in block[5:] else block
            paper_R = printed["runs"][run]["R"]
            for label, fit in (("replica fit", result["runs"][run]["replica"]["fit"]),
                               ("corrected", result["runs"][run]["corrected"])):
                part = block[block.index(f"{label}: RMS"):]
                for ours_row, paper_row in zip(fit["R0"], paper_R, strict=True):
                    assert f"{_row_text(ours_row)}   {_row_text(paper_row)}" in part, (run,
                                                                                      label)
                assert (f"largest |ours - paper| element {fit['R0_paper_max_abs_diff']:.3g}; "
                        f"angle between our R0 and the nearest rotation to the paper's "
                        f"{fit['R0_angle_to_paper_arcsec']:.3f} arcsec") in part


def test_with_the_papers_own_catalogue_the_refit_is_closer_still():
    """BSC5 cross-check: the paper's catalogue (with defect a) refits p4 to ~1e-9 rad."""
    from .conftest import SHARED

    path = SHARED / "catalogs" / "bsc5.dat"
    if not path.is_file():
        pytest.skip(f"reference catalog {path} not present (it is not shipped in the repo)")
    res = reproduce(catalog=f"bsc5:{path}", study=False)
    for run in RUNS:
        entry = res["runs"][run]
        paper, fit = entry["paper"], entry["replica"]["fit"]
        assert abs(fit["parameters"]["p4"]["value"] - paper["parameters"]["p4"]) < 5e-9
        assert abs(fit["rms_px"] - paper["rms_px"]) < 2e-4
        assert entry["replica"]["prediction_residual_px"]["max"] < 0.02
        assert entry["corrected"]["rms_px"] < 0.95  # BSC5 at the epoch, proper motion
