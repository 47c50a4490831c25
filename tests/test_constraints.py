"""Named constraint sets (eqs 22-26, 50)."""

import numpy as np
import pytest

from alignest.constraints import ConstraintSet, constraint_set, constraint_set_names
from alignest.errors import InputError
from alignest.instruments.shuster_lopes import sensor_layout


def test_shuster_lopes_set_is_eq26():
    lay = sensor_layout(2, "shuster-lopes")
    assert lay.param("a00").fixed and lay.param("b00").fixed
    assert lay.param("b10").tie.terms == {"a01": 1.0}
    full = lay.full(np.arange(lay.n_free_global) + 1.0)
    assert full[lay.index("b10")] == full[lay.index("a01")]
    assert full[lay.index("a00")] == 0.0 == full[lay.index("b00")]


def test_alternative_set_is_eq25_and_full_is_unconstrained():
    lay = sensor_layout(2, "alternative")
    assert lay.param("a20").fixed and lay.param("b02").fixed
    assert not lay.param("a00").fixed
    assert sensor_layout(2, "full").free_global == sensor_layout(2, "full").names
    with pytest.raises(InputError, match="order >= 2"):
        sensor_layout(1, "alternative")


def test_user_defined_set():
    spec = {"fixed": {"a00": 0.0}, "ties": {"b10": {"a01": -1.0, "offset": 0.0}}}
    lay = sensor_layout(2, spec)
    assert lay.param("b10").tie.terms == {"a01": -1.0}
    cs = ConstraintSet.from_mapping(spec, "mine")
    assert cs.name == "mine"
    with pytest.raises(InputError, match="unknown key"):
        ConstraintSet.from_mapping({"fix": {}})


def test_errors_name_the_offending_set_or_parameter():
    with pytest.raises(InputError, match="unknown constraint set 'nope'"):
        constraint_set("nope", 2)
    with pytest.raises(InputError, match="ties 'b10' to 'a99', which does not exist"):
        sensor_layout(2, {"ties": {"b10": {"a99": 1.0}}})
    with pytest.raises(InputError, match="constrains 'a30'"):
        sensor_layout(2, {"fixed": {"a30": 0.0}})
    assert {"full", "shuster-lopes", "alternative"} <= set(constraint_set_names())
