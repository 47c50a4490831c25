"""LinearMap: Eichstädt's initial linear transformation B1 (eqs 50-52)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.testing import assert_jacobian
from alignest.transforms.linear import LinearMap


def test_values_and_constant_jacobian_for_a_non_orthonormal_matrix():
    m = np.array([[1.0, 2.0, 0.5], [0.0, 3.0, -1.0], [0.2, 0.0, 0.9]])  # not orthonormal
    x = np.array([[1.0, 0.0, 0.0], [0.3, -0.4, 2.0]])
    ev = LinearMap(m).evaluate(x, second=True)
    np.testing.assert_allclose(ev.y, x @ m.T, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(ev.dy_dx, np.broadcast_to(m, (2, 3, 3)))  # eq 52
    assert ev.dy_dp.shape == (2, 3, 0)
    assert ev.d2y_dx2.shape == (2, 3, 3, 3) and not ev.d2y_dx2.any()
    assert ev.d2y_dxdp.shape == (2, 3, 3, 0) and ev.d2y_dp2.shape == (2, 3, 0, 0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    m = rng.normal(size=(3, 3))
    x = rng.normal(size=(6, 3))
    assert_jacobian(LinearMap(m), x, second=True, rtol=1e-6)


def test_broadcasts_over_leading_axes():
    m = np.diag([1.0, 2.0, 3.0])
    x = np.ones((4, 5, 3))
    assert LinearMap(m)(x).shape == (4, 5, 3)


@pytest.mark.parametrize("bad", [np.eye(3)[0], np.zeros((0, 3)), [[1.0, np.nan], [0.0, 1.0]]])
def test_rejects_bad_matrices(bad):
    with pytest.raises(InputError):
        LinearMap(bad)
