"""Layout: fixed, tied, scoped parameters and the free-to-full affine map."""

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.params import Layout, Param, Tie
from alignest.testing import numerical_jacobian


def test_affine_map_with_fixed_and_tied():
    lay = Layout((Param("a", 1.0), Param("b", 2.0, fixed=True),
                  Param("c", tie=Tie({"a": 2.0, "b": 1.0}, offset=0.5)), Param("d", 3.0)))
    assert lay.free_global == ("a", "d")
    full = lay.full(np.array([1.5, -1.0]))
    np.testing.assert_allclose(full, [1.5, 2.0, 2 * 1.5 + 2.0 + 0.5, -1.0])
    # the Jacobian with respect to free parameters is exactly J_full @ T
    jac = numerical_jacobian(lambda g: lay.full(g), np.array([1.5, -1.0]))
    np.testing.assert_allclose(jac, lay.T_global, atol=1e-12)


def test_chained_ties_and_cycle_detection():
    lay = Layout((Param("a"), Param("b", tie=Tie({"a": 1.0})), Param("c", tie=Tie({"b": 3.0}))))
    np.testing.assert_allclose(lay.full([2.0]), [2.0, 2.0, 6.0])
    with pytest.raises(InputError, match="circular tie"):
        Layout((Param("a", tie=Tie({"b": 1.0})), Param("b", tie=Tie({"a": 1.0}))))


def test_tie_to_missing_parameter_names_it():
    with pytest.raises(InputError, match="tied to 'zz', which does not exist"):
        Layout((Param("a"), Param("b", tie=Tie({"zz": 1.0}))))


def test_frame_parameters_and_per_frame_values():
    lay = Layout((Param("t", scope="frame"), Param("g", 1.0),
                  Param("fx", value=np.array([1.0, 2.0, 3.0]), scope="frame", fixed=True)))
    assert lay.n_frames == 3 and lay.free_frame == ("t",) and lay.free_global == ("g",)
    full = lay.full(np.array([0.5]), np.array([[0.1], [0.2], [0.3]]))
    np.testing.assert_allclose(full, [[0.1, 0.5, 1.0], [0.2, 0.5, 2.0], [0.3, 0.5, 3.0]])
    jg, jf = lay.split_jacobian(np.eye(3)[None])
    np.testing.assert_allclose(jg[0], [[0], [1], [0]])
    np.testing.assert_allclose(jf[0], [[1], [0], [0]])
    with pytest.raises(InputError, match="ties stay within one scope"):
        Layout((Param("t", scope="frame"), Param("g", tie=Tie({"t": 1.0}))))


def test_modifiers_and_priors():
    lay = Layout.from_names(["x", "y", "z"], values={"y": 2.0})
    lay2 = lay.fix("x", 5.0).tie("z", {"y": -1.0}).with_prior("y", 2.0, 0.1)
    assert lay2.free_global == ("y",)
    idx, mean, sig = lay2.priors()
    assert idx.tolist() == [0] and mean.tolist() == [2.0] and sig.tolist() == [0.1]
    np.testing.assert_allclose(lay2.full([3.0]), [5.0, 3.0, -3.0])
    assert lay2.free("x").free_global == ("x", "y")
    assert "tied" in lay2.describe()[2]
    with pytest.raises(InputError, match="unknown parameter 'w'"):
        lay.fix("w")
    with pytest.raises(InputError, match="duplicate"):
        Layout.from_names(["x", "x"])
    with pytest.raises(InputError, match="must be finite"):
        Param("x", np.nan)
    with pytest.raises(InputError, match="prior needs"):
        lay.with_prior("x", 0.0, -1.0)
