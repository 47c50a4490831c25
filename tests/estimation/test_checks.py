"""The observability check works on the normal matrix, never on the tall Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import UnobservableError
from alignest.estimation import checks
from alignest.estimation._common import priors_of
from alignest.estimation.checks import (
    DENSE_LIMIT,
    check_observability,
    frame_parameter_names,
    information_root,
    normal_matrix,
)
from alignest.estimation.observability import observability_report
from alignest.estimation.schur import _accumulate, _plan, solve_schur
from alignest.simulation.synthetic import focal_plane_problem


def estimated(seed=0, **kw):
    kw = dict(n_frames=5, stars_per_frame=20, order=2, attitude="estimated") | kw
    return focal_plane_problem(np.random.default_rng(seed), **kw)


def dense_jacobian(problem):
    """The whitened Jacobian of every row, columns globals then frame by frame."""
    lin = problem.linearize()
    lay = problem.layout
    ng, nf, no = lay.n_free_global, lay.n_free_frame, problem.model.n_out
    m = problem.n_rows * no
    jac = np.zeros((m, ng + problem.n_frames * nf))
    jac[:, :ng] = lin.jg.reshape(m, ng)
    fr = np.repeat(problem.frame, no)
    for j in range(nf):
        jac[np.arange(m), ng + fr * nf + j] = lin.jf.reshape(m, nf)[:, j]
    return jac


def test_normal_matrix_from_the_blocks_is_the_dense_information_matrix():
    p = estimated(1, n_frames=4).problem
    lay = p.layout
    blocks = _accumulate(p, lay.initial_global(), lay.initial_frame(p.n_frames), _plan(p),
                         priors_of(p), "linear", 1.0)
    info = normal_matrix(blocks, lay.n_free_global, lay.n_free_frame, p.n_frames)
    jac = dense_jacobian(p)
    want = jac.T @ jac
    np.testing.assert_allclose(info, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    root = information_root(info)
    np.testing.assert_allclose(root.T @ root, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())
    names = list(lay.free_global) + frame_parameter_names(p)
    a, b = observability_report(root, names), observability_report(jac, names)
    assert a.rank == b.rank == len(names)
    np.testing.assert_allclose(a.singular_values, b.singular_values, rtol=1e-6)


def test_small_check_names_the_null_space_in_every_parameter():
    sp = estimated(9, constraints="full", n_frames=4)
    with pytest.raises(UnobservableError) as info:
        check_observability(sp.problem)
    assert "theta1[all frames] - a11 - b00 - b02" in str(info.value)
    assert len(info.value.combinations) == 3
    # the same directions as the report of the dense Jacobian
    names = list(sp.problem.layout.free_global) + frame_parameter_names(sp.problem)
    rep = observability_report(dense_jacobian(sp.problem), names,
                               rotation_names=[n for n in names if n.startswith("theta")])
    assert rep.rank == 4 * 3 + sp.problem.layout.n_free_global - 3
    for got, want in zip(info.value.combinations, rep.null_space, strict=True):
        assert got.keys() == want.keys()
        np.testing.assert_allclose([got[n] for n in want], list(want.values()), rtol=1e-6)


@pytest.mark.slow
def test_the_check_decomposes_no_tall_matrix(monkeypatch):
    """Just under the dense limit (the former cost cliff) the check runs no SVD and
    no eigen-analysis of anything taller than the normal matrix."""
    n_frames = (DENSE_LIMIT - 12) // 3
    sp = focal_plane_problem(np.random.default_rng(2), n_frames=n_frames, stars_per_frame=25,
                             order=2, attitude="estimated")
    assert sp.problem.n_free <= DENSE_LIMIT
    shapes = []
    for name in ("svd", "qr", "eigh", "eigvalsh"):
        real = getattr(np.linalg, name)

        def spy(a, *args, _real=real, **kw):
            shapes.append(np.shape(a))
            return _real(a, *args, **kw)

        monkeypatch.setattr(np.linalg, name, spy)
    check_observability(sp.problem)
    assert shapes, "the check tested nothing"
    assert max(s[-2] for s in shapes) <= sp.problem.n_free
    # a singular problem of the same size is found and named, still without a tall matrix
    shapes.clear()
    bad = focal_plane_problem(np.random.default_rng(2), n_frames=n_frames, stars_per_frame=25,
                              order=2, attitude="estimated", constraints="full")
    with pytest.raises(UnobservableError, match=r"theta1\[all frames\] - a11 - b00 - b02"):
        check_observability(bad.problem)
    assert max(s[-2] for s in shapes) <= bad.problem.n_free


def test_schur_solve_checks_the_first_linearisation_only_once(monkeypatch):
    """The small check uses the blocks the iteration forms anyway (no second
    linearisation of all rows for it)."""
    sp = estimated(3, n_frames=6)
    calls = []
    real = checks._check_whole

    def spy(*args, **kw):
        calls.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(checks, "_check_whole", spy)
    seen = []
    cls = sp.problem.__class__
    for name in ("_linearize_full_scaled", "linearize"):
        real_lin = getattr(cls, name)

        def count(self, *args, _real=real_lin, **kw):
            seen.append(1)
            return _real(self, *args, **kw)

        monkeypatch.setattr(cls, name, count)
    res = solve_schur(sp.problem)
    assert calls == [1]
    assert res.extra["evaluations"] == len(seen)


def test_frame_parameters_only_above_the_dense_limit():
    """No global parameter and more frame parameters than the dense limit: the frame
    blocks decide (the reduced matrix is empty), and a frame short of data is named."""
    sp = focal_plane_problem(np.random.default_rng(4), n_frames=(DENSE_LIMIT // 3) + 5,
                             stars_per_frame=6, order=1, attitude="estimated")
    p = sp.problem
    lay = p.layout
    for name in lay.free_global:
        lay = lay.fix(name)
    prob = type(p)(p.model, lay, p.inputs, p.measurements, frame=p.frame, sigma=1e-3)
    assert lay.n_free_global == 0 and prob.n_free > DENSE_LIMIT
    check_observability(prob)
    res = solve_schur(prob)
    assert res.converged and res.frame_values.shape == (prob.n_frames, 3)
