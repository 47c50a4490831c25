"""dumps_indented writes exactly what json.dumps(obj, indent=2) writes."""

from __future__ import annotations

import json
import math
from enum import IntEnum

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.calibration.json_text import dumps_indented

scalars = (st.none() | st.booleans() | st.integers(-10**20, 10**20)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8))
keys = st.text(max_size=6) | st.integers(-5, 5) | st.floats(allow_nan=False) | st.booleans()
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=5)
                      | st.tuples(inner, inner)
                      | st.dictionaries(keys, inner, max_size=4), max_leaves=30)


def records(draw_keys, inner):
    """Lists of like records: the column-at-a-time path."""
    return st.integers(1, 6).flatmap(lambda n: st.lists(
        st.fixed_dictionaries({k: inner for k in draw_keys}), min_size=n, max_size=n))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(values)
def test_random_objects(obj):
    assert dumps_indented(obj) == json.dumps(obj, indent=2)


@settings(max_examples=100, deadline=None)
@given(records(["frame", "x", "star", "m"], scalars | st.lists(scalars, min_size=3,
                                                                max_size=3)))
def test_lists_of_like_records(obj):
    assert dumps_indented(obj) == json.dumps(obj, indent=2)
    assert dumps_indented({"residuals": obj, "n": len(obj)}) == \
        json.dumps({"residuals": obj, "n": len(obj)}, indent=2)


def test_special_values_subclasses_and_refusals():
    class Level(IntEnum):
        LOW = 1

    obj = {"nan": [math.nan, math.inf, -math.inf, 1e-320, -0.0, 1e300],
           "np": [np.float64(0.1), np.float64(math.nan)], "enum": [Level.LOW, Level.LOW],
           "matrix": [[1.0, 2.0], [3.0, 4.0]], "ragged": [[1], [2, 3]], "empty": [[], {}],
           "text": ["é", "\u2603", "a\"b\\c\n", "\x00"], 3: "int key", 2.5: None,
           None: True, "mixed": [1, "a", None, 2.0, True]}
    assert dumps_indented(obj) == json.dumps(obj, indent=2)
    for bad in ({"a": np.int64(3)}, [np.arange(3)], {"s": {1, 2}}):
        with pytest.raises(TypeError):
            dumps_indented(bad)
    with pytest.raises(TypeError, match="keys must be"):
        dumps_indented({(1, 2): 3})


def test_known_texts_are_used_for_the_same_objects_only():
    xs = [0.1 * i for i in range(5)]
    rows = [{"x": x, "n": i} for i, x in enumerate(xs)]
    marked = [f"X{i}" for i in range(5)]  # not what repr gives: shows they were used
    out = dumps_indented({"rows": rows}, known=[(xs, marked)])
    assert '"x": X3' in out and out.replace("X3", repr(xs[3])) != out
    copies = [float(repr(x)) for x in xs]  # equal values, other objects: not used
    rows2 = [{"x": x, "n": i} for i, x in enumerate(copies)]
    assert dumps_indented({"rows": rows2}, known=[(xs, marked)]) == \
        json.dumps({"rows": rows2}, indent=2)
    nan = [math.nan, 1.0]  # texts made by repr for a CSV ('nan') become JSON's NaN
    assert dumps_indented([{"v": v} for v in nan], known=[(nan, ["nan", "1.0"])]) == \
        json.dumps([{"v": v} for v in nan], indent=2)


def test_records_with_equal_but_unlike_keys_and_circular_objects():
    # 1, True and 1.0 are one key to Python's equality, three to json
    obj = [{1: 0}, {True: 0}, {1.0: 0}]
    assert dumps_indented(obj) == json.dumps(obj, indent=2)
    assert dumps_indented({"r": obj * 3}) == json.dumps({"r": obj * 3}, indent=2)
    loop: list = [1]
    loop.append(loop)
    with pytest.raises(ValueError, match="Circular"):
        dumps_indented({"a": loop})
