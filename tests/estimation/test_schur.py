"""Schur elimination of the frame blocks equals the dense solve to 1e-10."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError, UnobservableError
from alignest.estimation._common import priors_of, stack, start_values
from alignest.estimation._iterate import ILL_CONDITIONED, SingularInformationError
from alignest.estimation.batch import solve_batch
from alignest.estimation.checks import check_observability
from alignest.estimation.problem import MeasurementProblem
from alignest.estimation.schur import (
    DEFAULT_CHUNK_ROWS,
    _cholesky_solve,
    _SchurBackend,
    solve_schur,
)
from alignest.instruments.shuster_lopes import sensor_chain
from alignest.simulation.synthetic import focal_plane_problem

RTOL = 1e-10


def estimated(seed=0, **kw):
    kw = dict(n_frames=5, stars_per_frame=20, order=2, attitude="estimated") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw)


def assert_same(a, b, rtol=RTOL):
    """Estimates and covariances equal to ``rtol`` relative (to each parameter's sigma
    for values near zero, to the diagonal scale for covariances)."""
    sg = b.x_sigma
    assert np.max(np.abs(a.x - b.x) / np.maximum(np.abs(b.x), sg)) < rtol
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=rtol,
                               atol=rtol * np.abs(b.covariance).max())
    if b.frame_values.size:
        sf = np.sqrt(np.diagonal(b.frame_covariance, axis1=1, axis2=2))
        assert np.max(np.abs(a.frame_values - b.frame_values)
                      / np.maximum(np.abs(b.frame_values), sf)) < rtol
        np.testing.assert_allclose(a.frame_covariance, b.frame_covariance, rtol=rtol,
                                   atol=rtol * np.abs(b.frame_covariance).max())
    assert a.chi2 == pytest.approx(b.chi2, rel=rtol)
    assert a.dof == b.dof
    assert a.iterations == b.iterations and a.status == b.status


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("method", ["gauss-newton", "levenberg-marquardt"])
def test_schur_equals_dense(order, method):
    sp = estimated(order, order=order)
    s = solve_schur(sp.problem, method=method)
    d = solve_batch(sp.problem, method=method)
    assert s.converged and s.method == f"schur-{method}"
    assert_same(s, d)


def test_schur_equals_dense_after_each_iteration():
    sp = estimated(7, order=3)
    for it in (1, 2):
        s = solve_schur(sp.problem, max_iterations=it)
        d = solve_batch(sp.problem, max_iterations=it)
        assert s.status == d.status == "max-iterations"
        assert_same(s, d)


def test_schur_with_priors_equals_dense():
    sp = estimated(3, frame_prior_sigma=3e-3)
    p = sp.problem
    lay = p.layout.with_prior("a20", 1e-3, 2e-4)
    prob = MeasurementProblem(p.model, lay, p.inputs, p.measurements, frame=p.frame,
                              sigma=1e-3, frame_prior_mean=p.frame_prior_mean,
                              frame_prior_cov=p.frame_prior_cov)
    assert_same(solve_schur(prob), solve_batch(prob))


def test_uneven_frames_unsorted_rows_and_chunks():
    """Frames of different sizes, rows interleaved, per-row sigma: the reduceat path."""
    sp = estimated(4, n_frames=6, stars_per_frame=25)
    p = sp.problem
    rng = np.random.default_rng(1)
    keep = np.sort(rng.choice(p.n_rows, 110, replace=False))
    perm = rng.permutation(len(keep))
    rows = keep[perm]
    sig = rng.uniform(0.8e-3, 1.5e-3, (len(rows), 2))
    prob = MeasurementProblem(p.model, p.layout, p.inputs[rows], p.measurements[rows],
                              frame=p.frame[rows], n_frames=p.n_frames, sigma=sig)
    d = solve_batch(prob)
    for chunk in (1, 23, 4096):
        assert_same(solve_schur(prob, chunk_rows=chunk), d)


def test_general_model_path_equals_dense():
    """A chain without the fused fast path (distort-then-misalign) and full covariances."""
    sp = estimated(5)
    p = sp.problem
    model = sensor_chain(2, "distort-then-misalign")
    cov = np.broadcast_to(np.array([[1.0, 0.3], [0.3, 2.0]]) * 1e-6, (p.n_rows, 2, 2))
    prob = MeasurementProblem(model, p.layout, p.inputs, p.measurements, frame=p.frame,
                              covariance=cov)
    assert_same(solve_schur(prob), solve_batch(prob))


def test_known_attitude_no_frame_parameters():
    sp = focal_plane_problem(np.random.default_rng(6), n_frames=3, stars_per_frame=30, order=3)
    s, d = solve_schur(sp.problem), solve_batch(sp.problem)
    assert s.frame_values.shape == (3, 0)
    assert_same(s, d)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_equals_dense(loss):
    sp = estimated(8)
    p = sp.problem
    z = p.measurements.copy()
    z[[4, 33, 61]] += 0.02
    prob = MeasurementProblem(p.model, p.layout, p.inputs, z, frame=p.frame, sigma=1e-3)
    s = solve_schur(prob, loss=loss, loss_scale=2.0)
    d = solve_batch(prob, loss=loss, loss_scale=2.0)
    assert_same(s, d, rtol=1e-9)
    np.testing.assert_allclose(s.extra["weights"], d.extra["weights"], rtol=1e-9)


def test_block_observability_check_names_the_combination():
    sp = estimated(9, constraints="full", n_frames=4)
    with pytest.raises(UnobservableError) as dense:
        check_observability(sp.problem)
    with pytest.raises(UnobservableError) as blocks:
        check_observability(sp.problem, dense_limit=0)
    for info in (dense, blocks):
        assert "theta1[all frames] - a11 - b00 - b02" in str(info.value)
        assert len(info.value.combinations) == 3
    with pytest.raises(UnobservableError):
        solve_schur(sp.problem)


def test_block_check_finds_a_singular_frame():
    sp = estimated(10, n_frames=3, stars_per_frame=10)
    p = sp.problem
    # frame 2: two stars at the same point cannot fix its roll about that point
    x = p.inputs.copy()
    rows2 = np.flatnonzero(p.frame == 2)
    keep = np.concatenate([np.flatnonzero(p.frame != 2), rows2[:2]])
    x[rows2[1]] = x[rows2[0]]
    prob = MeasurementProblem(p.model, p.layout, x[keep], p.measurements[keep],
                              frame=p.frame[keep], n_frames=3, sigma=1e-3)
    with pytest.raises(UnobservableError, match=r"frame 2"):
        check_observability(prob, dense_limit=0)


def test_cholesky_solve_matches_numpy_and_rejects_indefinite():
    rng = np.random.default_rng(0)
    for m in (1, 2, 3, 5, 8):
        a = rng.normal(size=(7, m, m))
        a = a @ np.swapaxes(a, 1, 2) + 0.1 * np.eye(m)
        b = rng.normal(size=(7, m, 4))
        np.testing.assert_allclose(_cholesky_solve(a, b), np.linalg.solve(a, b), rtol=1e-9,
                                   atol=1e-12)
        a[2] = -np.eye(m)
        with pytest.raises(np.linalg.LinAlgError):
            _cholesky_solve(a, b)
        a[2] = np.eye(m)
        a[2, -1, -1] = -1.0  # leading minors positive except the last
        with pytest.raises(np.linalg.LinAlgError):
            _cholesky_solve(a, b)


# ------------------------------------------------ the covariance of a singular fit
def backend_and_state(sp):
    """The Schur backend of a problem and its state at the true values (as solve_schur
    builds them, without the observability check)."""
    p = sp.problem
    backend = _SchurBackend(p, priors_of(p), "linear", 1.0, DEFAULT_CHUNK_ROWS, False)
    g0, f0 = start_values(p, None, None)
    return backend, backend.evaluate(stack(g0, f0), initial=True)


def _cut_global(bl, j: int) -> None:
    """Global j measured by nothing: its rows and columns of V and W^T zeroed."""
    bl.V[j, :] = 0.0
    bl.V[:, j] = 0.0
    bl.WT[:, :, j] = 0.0


def test_covariance_names_a_global_not_positive_definite():
    sp = estimated(11)
    backend, state = backend_and_state(sp)
    _cut_global(state.data["blocks"], 4)
    with pytest.raises(SingularInformationError) as err:
        backend.covariance(state)
    assert str(err.value) == (
        "the final information matrix (frame parameters eliminated first) is not positive "
        "definite (leading minor 5): free parameter 'a02' is not determined by the data "
        "given the parameters before it (fix it, or add measurements that constrain it)")
    assert err.value.index == 4 and isinstance(err.value, UnobservableError)


def test_covariance_names_a_global_lost_to_rounding_after_a_solve():
    """Global b20 made a copy of b01 but for 1e-14 of its information: the step's
    factorisation succeeds, and the covariance, reusing the elimination, refuses it by
    name (its variance would have no correct digit)."""
    sp = estimated(12)
    backend, state = backend_and_state(sp)
    bl = state.data["blocks"]
    i, j = 5, 6
    bl.V[j, :] = bl.V[i, :]
    bl.V[:, j] = bl.V[:, i]
    bl.V[j, j] = bl.V[i, i] * (1.0 + 1e-14)
    bl.WT[:, :, j] = bl.WT[:, :, i]
    assert 1e-14 < ILL_CONDITIONED
    backend.solve(state, 0.0, hessian=False)
    assert "elimination" in state.data
    with pytest.raises(SingularInformationError, match=(
            r"^the final information matrix \(frame parameters eliminated first\) is "
            r"singular to working precision: free parameter 'b20' keeps \S+ of its "
            r"information given the parameters before it")) as err:
        backend.covariance(state)
    assert err.value.index == 6


def test_covariance_names_a_frame_parameter():
    sp = estimated(13)
    backend, state = backend_and_state(sp)
    bl = state.data["blocks"]
    bl.U[2, 1, :] = 0.0  # theta2 of frame 2 measured by nothing
    bl.U[2, :, 1] = 0.0
    bl.WT[2, 1, :] = 0.0
    with pytest.raises(SingularInformationError) as err:
        backend.covariance(state)
    assert str(err.value) == (
        "the final information matrix (frame parameters eliminated first) is not positive "
        "definite (leading minor 2): free parameter 'theta2 of frame 2' is not determined "
        "by the data given the parameters before it (fix it, or add measurements that "
        "constrain it)")
    assert err.value.index == 9 + 2 * 3 + 1


def test_covariance_through_the_solve_equals_a_fresh_elimination():
    sp = estimated(14)
    backend, state = backend_and_state(sp)
    fresh = backend.covariance(state)
    backend.solve(state, 0.0, hessian=False)
    reused = backend.covariance(state)
    for a, b in zip(fresh, reused, strict=True):
        assert np.array_equal(a, b)
    g_inv = np.linalg.inv(state.data["elimination"][1])
    np.testing.assert_allclose(reused[0], g_inv, rtol=1e-9, atol=1e-12 * np.abs(g_inv).max())


def test_newton_is_not_a_schur_method():
    with pytest.raises(InputError, match="method"):
        solve_schur(estimated().problem, method="newton")
    with pytest.raises(InputError, match="chunk_rows"):
        solve_schur(estimated().problem, chunk_rows=0)


def test_correlated_row_covariance_equals_dense():
    """A full per-row covariance mixes the outputs when whitening, so each whitened
    output depends on the parameters of both (the structural-zero skip must not apply)."""
    sp = estimated(11, n_frames=4)
    p = sp.problem
    rng = np.random.default_rng(11)
    sig = rng.uniform(0.8e-3, 1.3e-3, (p.n_rows, 2))
    rho = rng.uniform(-0.6, 0.6, p.n_rows)
    cov = np.einsum("ni,nj->nij", sig, sig)
    cov[:, 0, 1] *= rho
    cov[:, 1, 0] *= rho
    prob = MeasurementProblem(p.model, p.layout, p.inputs, p.measurements, frame=p.frame,
                              covariance=cov)
    assert_same(solve_schur(prob), solve_batch(prob), rtol=1e-9)
