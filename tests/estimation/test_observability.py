"""The redundancy report (issue acceptance: eq 20 null space, full rank sets, inflation)."""

import json

import numpy as np
import pytest

from alignest.estimation.observability import format_combination, observability_report
from alignest.instruments.shuster_lopes import focal_plane_observability

PAPER = dict(fov_deg=20.0, stars=50, noise_deg=1.0, seed=0)


@pytest.mark.parametrize("order", [2, 3])
def test_full_set_has_exactly_the_three_null_directions_of_eq20(order):
    rep = focal_plane_observability(order, "full", **PAPER)
    assert rep.n_parameters - rep.rank == 3
    assert rep.condition_number is None
    expected = [
        {"theta1": 1.0, "b00": -1.0, "a11": -1.0, "b02": -1.0},
        {"theta2": 1.0, "a00": 1.0, "a20": 1.0, "b11": 1.0},
        {"theta3": 1.0, "a01": -1.0, "b10": 1.0},
    ]
    assert len(rep.null_space) == 3
    for got, want in zip(rep.null_space, expected, strict=True):
        assert set(got) == set(want)
        for k, v in want.items():
            assert got[k] == pytest.approx(v, abs=1e-9)
    for name in ("theta1", "b00", "a01", "b10", "a20"):
        assert rep.sigma[name] is None and rep.variance_inflation[name] is None
    for name in ("a10", "b01", "a02", "b20"):
        assert rep.sigma[name] > 0
    assert "theta1 - b00 - a11 - b02" in format_combination(
        {"theta1": 1.0, "b00": -1.0, "a11": -1.0, "b02": -1.0})


@pytest.mark.parametrize("name", ["shuster-lopes", "alternative"])
def test_constrained_sets_are_full_rank(name):
    rep = focal_plane_observability(2, name, **PAPER)
    assert rep.rank == rep.n_parameters == 12
    assert rep.null_space == []
    assert np.isfinite(rep.condition_number) and rep.condition_number > 1
    assert all(v is not None for v in rep.sigma.values())


def test_alternative_set_is_far_worse_conditioned_than_shuster_lopes():
    sl = focal_plane_observability(2, "shuster-lopes", **PAPER)
    alt = focal_plane_observability(2, "alternative", **PAPER)
    assert alt.condition_number > 100 * sl.condition_number


def test_theta3_variance_inflation_order3_vs_order2():
    """Eq 26 removes the redundancy only at the centre of the field."""
    o2 = focal_plane_observability(2, "shuster-lopes", **PAPER)
    o3 = focal_plane_observability(3, "shuster-lopes", **PAPER)
    assert o2.variance_inflation["theta3"] < 1.2
    assert o3.variance_inflation["theta3"] > 2.5


def test_sigma_scales_with_noise_and_inflation_definition():
    a = focal_plane_observability(2, "shuster-lopes", **{**PAPER, "noise_deg": 1.0})
    b = focal_plane_observability(2, "shuster-lopes", **{**PAPER, "noise_deg": 2.0})
    for n in a.names:
        assert b.sigma[n] == pytest.approx(2 * a.sigma[n], rel=1e-10)
    i = a.names.index("theta3")
    known = 1 / np.sqrt(a.information[i, i])
    assert a.variance_inflation["theta3"] == pytest.approx(a.sigma["theta3"] / known)


def test_fewer_measurements_than_parameters_is_reported_in_words():
    rep = focal_plane_observability(3, "shuster-lopes", **{**PAPER, "stars": 5})
    assert rep.n_measurements == 10 < rep.n_parameters == 20
    assert rep.rank <= 10
    assert any("only 10 scalar measurements for 20 parameters" in m for m in rep.messages)


def test_json_schema():
    rep = focal_plane_observability(2, "full", **PAPER)
    obj = json.loads(json.dumps(rep.to_json()))
    for key in ("rank", "n_parameters", "condition_number", "null_space", "sigma",
                "correlation", "tolerance"):
        assert key in obj
    assert obj["condition_number"] is None
    assert obj["null_space"][2] == {"combination": {"theta3": 1.0, "a01": -1.0, "b10": 1.0}}
    assert obj["sigma"]["theta1"] is None


def test_generic_report_on_a_hand_made_jacobian():
    j = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [0.0, 0.0, 3.0], [1.0, 1.0, 1.0]])
    rep = observability_report(j, ["u", "v", "w"], rotation_names=("u",))
    assert rep.rank == 2
    assert rep.null_space == [{"u": 1.0, "v": -1.0}]
    assert rep.sigma["w"] is not None and rep.sigma["u"] is None


def test_tiny_noise_gives_the_same_report():
    # issue 12, item 17: noise 1e-300 deg gave rank 0 and an empty "changes no measurement"
    # combination (the whitened Jacobian's norms overflowed)
    one = focal_plane_observability(2, "full", **{**PAPER, "noise_deg": 1.0})
    tiny = focal_plane_observability(2, "full", **{**PAPER, "noise_deg": 1e-300})
    assert tiny.rank == one.rank == 12
    assert tiny.null_space == one.null_space and len(tiny.null_space) == 3
    assert tiny.condition_number == one.condition_number
    np.testing.assert_allclose(tiny.singular_values, one.singular_values, rtol=1e-12)
    for n in one.names:
        if one.sigma[n] is None:
            assert tiny.sigma[n] is None
        else:  # sigmas scale with the noise, down to 1e-302 without underflow
            assert tiny.sigma[n] == pytest.approx(one.sigma[n] * 1e-300, rel=1e-10)
    text = " ".join(tiny.messages)
    assert "changes no measurement: (theta1 - a11 - b00 - b02)" in text
    assert "changes no measurement: \n" not in tiny.format()
    # and a hand-made null space that the echelon form drops is still written out
    rep = observability_report(np.zeros((4, 2)), ["u", "v"])
    assert rep.rank == 0 and all(c for c in rep.null_space) and "()" not in rep.messages[-1]


def test_no_free_parameter_is_an_empty_report():
    # issue 12, item 16: every global fixed raised "cannot reshape array of size 0"
    for j in (np.zeros((10, 0)), np.zeros((5, 2, 0))):
        rep = observability_report(j, [])
        assert rep.n_parameters == 0 and rep.rank == 0 and rep.full_rank
        assert rep.n_measurements == 10 and rep.sigma == {} and rep.null_space == []
        assert "no free parameter" in rep.messages[0]
        assert json.loads(json.dumps(rep.to_json()))["n_parameters"] == 0
        assert "parameters: 0" in rep.format()
