"""The pixel-integrated Gaussian star model, its analytic Jacobian, and the batched fit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr

from alignest.images import _psf_kernels as kern
from alignest.images.psf import N_PARAMS, fit_gaussians, gaussian_model
from alignest.testing import numerical_jacobian

SHAPE = (11, 11)


def _params(rng, n):
    p = np.empty((n, N_PARAMS))
    p[:, 0] = rng.uniform(3.0, 7.0, n)
    p[:, 1] = rng.uniform(3.0, 7.0, n)
    p[:, 2] = rng.uniform(100.0, 5000.0, n)
    p[:, 3] = rng.uniform(-20.0, 20.0, n)
    p[:, 4] = np.log(rng.uniform(0.4, 2.0, n))
    p[:, 5] = np.log(rng.uniform(0.4, 2.0, n))
    return p


def test_model_is_the_pixel_integral_of_a_gaussian():
    """m(j, i) - B = F (Phi((j+1/2-x0)/sx) - Phi((j-1/2-x0)/sx)) (same in y), and a star
    far from the edges puts all its flux in the stamp."""
    p = np.array([[5.3, 4.6, 1000.0, 7.0, np.log(0.7), np.log(1.3)]])
    m = gaussian_model(p, SHAPE, jacobian=False)[0]
    j, i = 8, 3
    ex = ndtr((j + 0.5 - 5.3) / 0.7) - ndtr((j - 0.5 - 5.3) / 0.7)
    ey = ndtr((i + 0.5 - 4.6) / 1.3) - ndtr((i - 0.5 - 4.6) / 1.3)
    assert m[i, j] == pytest.approx(7.0 + 1000.0 * ex * ey, rel=1e-12)
    big = gaussian_model(np.array([[15.0, 15.0, 1000.0, 0.0, 0.0, 0.0]]), (31, 31),
                         jacobian=False)[0]
    assert big.sum() == pytest.approx(1000.0, rel=1e-9)


def test_jacobian_matches_central_differences():
    rng = np.random.default_rng(1)
    p = _params(rng, 12)
    _, jac = gaussian_model(p, SHAPE)
    for k in range(p.shape[0]):
        num = numerical_jacobian(
            lambda q: gaussian_model(q[None, :], SHAPE, jacobian=False)[0], p[k],
            step=[1e-4, 1e-4, 1e-2, 1e-3, 1e-4, 1e-4])
        err = np.max(np.abs(jac[k] - num)) / np.max(np.abs(num))
        assert err < 1e-7, (k, err)


def test_compiled_model_and_jacobian_equal_numpy_and_differences():
    """The compiled kernel evaluates the same model and the same analytic Jacobian."""
    rng = np.random.default_rng(2)
    p = _params(rng, 6)
    h, w = 9, 13
    m_ref, j_ref = gaussian_model(p, (h, w))
    work = np.empty((6, max(h, w)))
    for k in range(p.shape[0]):
        m = np.empty((h, w))
        jac = np.empty((h, w, N_PARAMS))
        kern.star_model(p[k].copy(), h, w, m, jac, work, True)
        np.testing.assert_allclose(m, m_ref[k], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(jac, j_ref[k], rtol=1e-10, atol=1e-9)

        def compiled(q):
            out = np.empty((h, w))
            kern.star_model(np.ascontiguousarray(q), h, w, out, np.empty((h, w, N_PARAMS)),
                            work, False)
            return out

        num = numerical_jacobian(compiled, p[k], step=[1e-4, 1e-4, 1e-2, 1e-3, 1e-4, 1e-4])
        assert np.max(np.abs(jac - num)) / np.max(np.abs(num)) < 1e-7


def test_fit_recovers_noiseless_stars_exactly():
    rng = np.random.default_rng(3)
    truth = _params(rng, 40)
    stamps = gaussian_model(truth, SHAPE, jacobian=False)
    start = truth.copy()
    start[:, 0] += rng.uniform(-0.5, 0.5, 40)
    start[:, 1] += rng.uniform(-0.5, 0.5, 40)
    start[:, 2] *= 1.5
    start[:, 3] = 0.0
    start[:, 4:] = 0.0
    fit = fit_gaussians(stamps, np.ones_like(stamps), start, tol=1e-9, max_iterations=100)
    assert fit.converged.all()
    np.testing.assert_allclose(fit.params[:, :2], truth[:, :2], atol=1e-6)
    np.testing.assert_allclose(fit.params[:, 2], truth[:, 2], rtol=1e-6)
    np.testing.assert_allclose(fit.params[:, 4:], truth[:, 4:], atol=1e-6)
    assert fit.chi2.max() < 1e-6


def test_covariance_predicts_the_scatter_over_noise_realisations():
    """Pulls of the fitted centre over 400 noise draws of one star: the formal
    covariance is right when the weights are the true inverse variances."""
    rng = np.random.default_rng(4)
    truth = np.array([5.2, 4.7, 3000.0, 10.0, np.log(0.8), np.log(1.1)])
    n = 400
    expected = gaussian_model(np.tile(truth, (n, 1)), SHAPE, jacobian=False)
    noise_var = 25.0 ** 2 + expected  # background noise and photon noise (gain 1)
    stamps = expected + rng.normal(size=expected.shape) * np.sqrt(noise_var)
    start = np.tile([5.0, 5.0, 2000.0, 0.0, 0.0, 0.0], (n, 1))
    fit = fit_gaussians(stamps, 1.0 / noise_var, start)
    assert fit.converged.all()
    d = fit.params[:, :2] - truth[:2]
    chi2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(fit.position_covariance), d)
    assert np.mean(chi2) / 2 == pytest.approx(1.0, abs=0.12)
    sd = np.sqrt(np.median(fit.position_covariance[:, [0, 1], [0, 1]], axis=0))
    np.testing.assert_allclose(d.std(axis=0), sd, rtol=0.12)
    assert np.all(np.abs(d.mean(axis=0)) < 4 * sd / np.sqrt(n))


def test_zero_weight_pixels_are_left_out():
    """A pixel with weight 0 (saturated, outside the image, another star) has no say."""
    truth = np.array([[5.0, 5.0, 2000.0, 0.0, np.log(0.9), np.log(0.9)]])
    stamp = gaussian_model(truth, SHAPE, jacobian=False)
    spoilt = stamp.copy()
    spoilt[0, 5, 5] = 1e6  # a flat-topped, saturated core would be anything
    spoilt[0, 0, :] = 5e4
    w = np.ones_like(stamp)
    w[0, 5, 5] = 0.0
    w[0, 0, :] = 0.0
    fit = fit_gaussians(spoilt, w, np.array([[4.6, 5.4, 1000.0, 0.0, 0.0, 0.0]]), tol=1e-9,
                        max_iterations=100)
    np.testing.assert_allclose(fit.params[0], truth[0], atol=1e-6, rtol=1e-6)
    assert fit.dof[0] == 121 - 12 - N_PARAMS


def test_width_bounds_and_prior():
    """A lone bright pixel drives the widths to the lower bound (a hot pixel, for the
    caller to cut); a prior keeps a faint star's widths near the image's PSF."""
    hot = np.zeros((1,) + SHAPE)
    hot[0, 5, 5] = 1000.0
    fit = fit_gaussians(hot, np.ones_like(hot), np.array([[5.0, 5.0, 800.0, 0.0, 0.0, 0.0]]),
                        width_bounds=(0.2, np.inf))
    assert np.exp(fit.params[0, 4:]).max() == pytest.approx(0.2, rel=1e-6)
    rng = np.random.default_rng(5)
    truth = np.array([[5.0, 5.0, 150.0, 0.0, np.log(0.8), np.log(0.8)]])
    stamps = gaussian_model(np.repeat(truth, 200, 0), SHAPE, jacobian=False)
    stamps = stamps + rng.normal(0.0, 10.0, stamps.shape)
    start = np.repeat(truth, 200, 0)
    free = fit_gaussians(stamps, np.full(stamps.shape, 0.01), start)
    held = fit_gaussians(stamps, np.full(stamps.shape, 0.01), start,
                         width_prior=(np.log([0.8, 0.8]), 0.05))
    spread_free = np.std(free.params[:, 4:])
    spread_held = np.std(held.params[:, 4:])
    assert spread_held < 0.5 * spread_free
    # the posterior covariance holds the prior: ln-width variance at most tau^2
    assert np.all(held.covariance[:, 4, 4] <= 0.05 ** 2 * (1 + 1e-9))


def test_shape_errors():
    with pytest.raises(ValueError, match="one shape"):
        fit_gaussians(np.zeros((2, 5, 5)), np.ones((2, 5, 6)), np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"p0 must have shape \(2, 6\)"):
        fit_gaussians(np.zeros((2, 5, 5)), np.ones((2, 5, 5)), np.zeros((3, 6)))
