"""TDIShift (Eichstädt eqs 98-100) and SwathMapping (Appendix A swath geometry)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import InputError
from alignest.testing import assert_jacobian
from alignest.transforms.detector import SwathMapping, TDIShift


def test_tdi_shift_is_one_minus_w_over_two():
    ev = TDIShift(80).evaluate(np.array([[100.0, 400.0], [5.0, 0.0]]), second=True)
    np.testing.assert_array_equal(ev.y, [[100.0, 360.5], [5.0, -39.5]])  # (1 - 80)/2
    np.testing.assert_array_equal(ev.dy_dx, np.broadcast_to(np.eye(2), (2, 2, 2)))  # eq 100
    assert ev.dy_dp.shape == (2, 2, 0)
    assert TDIShift(1).shift == 0.0


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "80"])
def test_tdi_rejects_bad_steps(bad):
    with pytest.raises(InputError):
        TDIShift(bad)


def test_swath_mapping_red_readout_region():
    # swath y = 128 s + (CCD y after TDI - 306)
    s = np.array([0, 0, 3, 39])
    ccd = np.array([[10.0, 306.0], [10.0, 433.9], [800.0, 400.0], [1647.0, 306.5]])
    y = SwathMapping(306, 128, s)(ccd)
    np.testing.assert_allclose(y, [[10.0, 0.0], [10.0, 127.9], [800.0, 478.0],
                                   [1647.0, 4992.5]], rtol=0, atol=1e-12)


def test_swath_mapping_other_readout_region_is_configuration():
    y = SwathMapping(readout_start_line=610, framelet_lines=128, subframe=2)([[1.0, 620.0]])
    np.testing.assert_allclose(y, [[1.0, 266.0]])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), steps=st.integers(1, 128))
def test_detector_jacobians(seed, steps):
    rng = np.random.default_rng(seed)
    xy = rng.uniform([0.0, 200.0], [1648.0, 500.0], size=(7, 2))
    s = rng.integers(0, 40, size=7)
    assert_jacobian(TDIShift(steps), xy, second=True)
    assert_jacobian(SwathMapping(306, 128, s), xy, second=True)


def test_swath_per_point_subframe_broadcasts_against_leading_axes():
    s = np.array([0, 1, 2])
    x = np.zeros((4, 3, 2))  # 4 experiments x 3 stars
    y = SwathMapping(306, 128, s)(x)
    assert y.shape == (4, 3, 2)
    np.testing.assert_array_equal(y[..., 1], np.broadcast_to(128.0 * s - 306.0, (4, 3)))
    with pytest.raises(InputError, match="broadcast"):
        SwathMapping(306, 128, np.arange(5))(np.zeros((3, 2)))


@pytest.mark.parametrize("bad", [[-1, 0], [0.5, 1.0], [True, False]])
def test_swath_rejects_bad_subframes(bad):
    with pytest.raises(InputError):
        SwathMapping(306, 128, np.array(bad))


def test_swath_checks_number_of_subframes():
    SwathMapping(306, 128, [0, 39], n_subframes=40)
    with pytest.raises(InputError, match="40 subframes"):
        SwathMapping(306, 128, [0, 40], n_subframes=40)
