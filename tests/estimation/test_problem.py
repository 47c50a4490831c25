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


def test_correlated_covariance_chi2_is_the_mahalanobis_sum_and_weights_the_fit():
    """With correlated per-point covariances C_i, chi2 = sum r_i^T C_i^-1 r_i (not the
    diagonal-only sum), and the batch estimate is the generalised least-squares one."""
    from alignest.estimation.batch import solve_batch

    sp = focal_plane_problem(np.random.default_rng(5), n_frames=2, stars_per_frame=20, order=1)
    base = sp.problem
    rng = np.random.default_rng(6)
    a = rng.normal(0.0, 1e-3, (base.n_rows, 2, 2))
    cov = a @ np.swapaxes(a, 1, 2) + 1e-8 * np.eye(2)          # correlated, SPD
    prob = MeasurementProblem(base.model, base.layout, base.inputs, base.measurements,
                              frame=base.frame, n_frames=base.n_frames, covariance=cov)
    g = sp.truth_global + 1e-4
    raw = base.measurements - base.model.evaluate(
        base.inputs, base.full_params(g, None), jacobians=False).y
    expected = np.einsum("ni,nij,nj->", raw, np.linalg.inv(cov), raw)
    assert prob.chi2(g) == pytest.approx(expected, rel=1e-10)
    diag_only = np.sum(raw**2 / np.diagonal(cov, axis1=1, axis2=2))
    assert abs(diag_only - expected) > 1e-3 * expected      # the correlation matters here
    # the estimate minimises that Mahalanobis sum: its gradient (computed here from the
    # explicit C_i^-1, by differences) vanishes, in chi2 per posterior sigma
    res = solve_batch(prob, step_tolerance=1e-12, cost_tolerance=1e-15)
    w = np.linalg.inv(cov)

    def chi2_explicit(gg):
        r = base.measurements - base.model.evaluate(
            base.inputs, base.full_params(gg, None), jacobians=False).y
        return np.einsum("ni,nij,nj->", r, w, r)

    grad = numerical_jacobian(chi2_explicit, res.x, step=1e-3 * res.x_sigma)
    assert res.converged and np.max(np.abs(grad * res.x_sigma)) < 1e-6
    # and it is not the fit that ignores the correlations
    diag = MeasurementProblem(base.model, base.layout, base.inputs, base.measurements,
                              frame=base.frame, n_frames=base.n_frames,
                              sigma=np.sqrt(np.diagonal(cov, axis1=1, axis2=2)))
    assert np.max(np.abs(solve_batch(diag).x - res.x) / res.x_sigma) > 0.05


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
