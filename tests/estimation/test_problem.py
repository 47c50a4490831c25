"""MeasurementProblem: whitening, free-parameter Jacobians, validation."""

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.estimation.problem import MeasurementProblem
from alignest.instruments.shuster_lopes import sensor_chain, sensor_layout
from alignest.simulation.synthetic import focal_plane_problem
from alignest.testing import numerical_jacobian


def test_linearization_matches_numerical_derivatives_of_the_residuals():
    sp = focal_plane_problem(np.random.default_rng(2), n_frames=3, stars_per_frame=6,
                             attitude="estimated", order=2)
    p = sp.problem
    g, f = sp.truth_global, sp.truth_frame
    lin = p.linearize(g, f, second=True)
    num_g = numerical_jacobian(lambda gg: -p.residuals(gg, f), g, step=1e-6)
    np.testing.assert_allclose(lin.jg, num_g, rtol=1e-6, atol=1e-6)
    # frame Jacobian: each row depends only on its own frame's block
    for k in range(p.n_frames):
        rows = p.frame_rows(k)

        def res_k(fk, k=k, rows=rows):
            ff = f.copy()
            ff[k] = fk
            return -p.residuals(g, ff, rows)

        num = numerical_jacobian(res_k, f[k], step=1e-7)
        np.testing.assert_allclose(lin.jf[rows], num, rtol=1e-6, atol=1e-5)
    # second-order term: derivative of the whitened Jacobian contracted with r
    assert lin.sgg.shape == (p.n_rows, 9, 9)


def test_whitening_with_full_covariance_equals_sigma():
    chain = sensor_chain(1)
    lay = sensor_layout(1, "full")
    x = np.array([[0.1, 0.2], [0.0, -0.1]])
    z = x + 1e-3
    a = MeasurementProblem(chain, lay, x, z, sigma=np.array([1e-3, 2e-3]))
    cov = np.array([np.eye(2) * 1e-6, np.eye(2) * 4e-6])
    b = MeasurementProblem(chain, lay, x, z, covariance=cov)
    np.testing.assert_allclose(a.residuals(), b.residuals(), rtol=1e-12)
    np.testing.assert_allclose(a.residuals(), [[1, 1], [0.5, 0.5]], rtol=1e-12)


def test_validation_messages():
    chain = sensor_chain(1)
    lay = sensor_layout(1, "full")
    x = np.zeros((2, 2))
    with pytest.raises(InputError, match="measurements contains"):
        MeasurementProblem(chain, lay, x, [[0, 0], [np.nan, 0]])
    with pytest.raises(InputError, match="sigma must be > 0"):
        MeasurementProblem(chain, lay, x, x, sigma=[1.0, 0.0])
    with pytest.raises(InputError, match="do not match"):
        MeasurementProblem(chain, sensor_layout(2, "full"), x, x)
    with pytest.raises(InputError, match="not positive definite"):
        MeasurementProblem(chain, lay, x, x, covariance=np.zeros((2, 2, 2)))
    with pytest.raises(InputError, match="frame index 3 >= n_frames = 2"):
        MeasurementProblem(chain, lay, x, x, frame=[0, 3], n_frames=2)
