"""The compiled JunoCam model against the transform chain (the reference), row by row.

Every block -- values, both Jacobians, the three second-derivative blocks, the
valid mask -- must equal the chain's to 1e-12 relative to the block's largest
entry, with the parameters rescaled so that every column is O(1) px (as in
``test_junocam_model.py``: unscaled, the K2 column, ~1e15 px per unit, would
hide everything else), on every row of the Appendix A list and at random
parameters, configurations and shapes.
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import BehindSensorError, InputError
from alignest.instruments import _junocam_kernels as kernels
from alignest.instruments.junocam import JunoCamConfig, JunoCamModel, junocam_chain
from alignest.instruments.junocam_compiled import CompiledJunoCamModel
from alignest.instruments.junocam_swaths import MultiSwathModel
from alignest.testing import assert_jacobian

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "junocam"
R_A3 = np.array([[0.2506242196, 0.8307643699, 0.4859616074],
                 [-0.6347046579, -0.2466465099, 0.7355383620],
                 [0.7309839244, -0.4989950509, 0.4720430427]])
NAMES = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")
#: parameter scales that make every Jacobian column O(1) px
SCALE = np.array([1e-3, 1e-3, 1e-3, 1e-4, 1.0, 1.0, 1.0, 1e-8, 1e-14])
BLOCKS = ("y", "dy_dx", "dy_dp", "d2y_dx2", "d2y_dxdp", "d2y_dp2")
RTOL = 1e-12
TAYLOR = JunoCamConfig(distortion="taylor", taylor_powers=(1, 2, 3))


def _scales(cfg: JunoCamConfig, p: np.ndarray) -> np.ndarray:
    k = np.abs(p[..., 7:]).reshape(-1, len(cfg.param_names) - 7).max(axis=0)
    return np.r_[SCALE[:7], np.where(k > 0, k, 1.0)]


def assert_same(got, ref, scale, rtol=RTOL):
    """Every block of ``got`` equals ``ref``'s to ``rtol`` times the block's largest
    entry, parameter axes multiplied by ``scale``; NaN where ``ref`` is NaN; same mask."""
    if ref.valid is None:
        assert got.valid is None
    else:
        np.testing.assert_array_equal(got.valid, ref.valid)
    for name in BLOCKS:
        a, b = getattr(got, name), getattr(ref, name)
        if b is None:
            assert a is None, name
            continue
        assert a is not None and a.shape == b.shape, name
        if name in ("dy_dp", "d2y_dxdp"):
            a, b = a * scale, b * scale
        elif name == "d2y_dp2":
            a, b = a * scale[:, None] * scale, b * scale[:, None] * scale
        nan = np.isnan(b)
        np.testing.assert_array_equal(np.isnan(a), nan, err_msg=name)
        top = np.max(np.abs(b[~nan]), initial=0.0)
        err = np.max(np.abs(a - b)[~nan], initial=0.0)
        assert err <= rtol * max(top, 1e-300), f"{name}: error {err:.3g} of {top:.3g}"


def evaluations(model, v, p, **kw):
    """The model's evaluations of every kind: values, parameter Jacobian, both, second."""
    return [model.evaluate(v, p, jacobians=False, **kw),
            model.evaluate(v, p, input_jacobian=False, **kw),
            model.evaluate(v, p, **kw),
            model.evaluate(v, p, second=True, **kw)]


def compare_all(cfg, subframe, b1, v, p, **kw):
    chain = junocam_chain(cfg, subframe, b1)
    model = CompiledJunoCamModel(cfg, subframe, b1)
    scale = _scales(cfg, np.asarray(p))
    for got, ref in zip(evaluations(model, v, p, **kw), evaluations(chain, v, p, **kw),
                        strict=True):
        if ref.dy_dx is not None and got.dy_dx is None:  # parameter-Jacobian path
            ref = type(ref)(y=ref.y, dy_dp=ref.dy_dp, valid=ref.valid)
        assert_same(got, ref, scale)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def stars(rng, n, p, b1, n_sub=40, spread=0.55):
    """Random J2000 directions in the field of view, with their subframes."""
    s = rng.integers(0, n_sub, size=n)
    cam = np.column_stack([rng.uniform(-spread, spread, n), rng.uniform(-0.25, 0.1, n),
                           -np.ones(n)])
    full = np.stack([_rx(si * p[3]) @ _rx(p[2]) @ _ry(p[1]) @ _rz(p[0]) @ b1 for si in s])
    v = np.linalg.solve(full, cam[..., None])[..., 0]
    return v / np.linalg.norm(v, axis=-1, keepdims=True), s


def random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


# --- the Appendix A list ---------------------------------------------------------------
@pytest.fixture(scope="module")
def appendix_a():
    """Every row of the Appendix A list in the corrected calibration (used and discarded),
    its catalogue directions, subframes, B1 and fitted parameters; and the paper's
    printed (non-orthonormal) B1 with the replica's defective directions."""
    from alignest.calibration.junocam import calibrate_junocam
    from alignest.calibration.junocam_settings import load_settings
    from alignest.stars.defects import replica_unit_vectors
    from alignest.stars.readers import read_hipparcos
    from alignest.stars.starlist import read_starlist

    sl = read_starlist(SCENARIO / "JNCE_2014038_00R117_V01.csv")
    st_ = load_settings(SCENARIO / "JNCE_2014038_00R117_V01.toml")
    cat = read_hipparcos()
    cal = calibrate_junocam(sl, st_, catalog=cat)
    idx = cat.lookup([r.catalog_id for r in cal.residuals])
    v = cat.unit_vectors(cal.epoch, indices=idx)
    s = np.array([r.subframe for r in cal.residuals])
    p = np.array([cal.values[n] for n in NAMES])
    rep = calibrate_junocam(sl, st_, catalog=cat, replica=True)
    v_rep = replica_unit_vectors(cat, cat.lookup([r.catalog_id for r in rep.residuals]))
    s_rep = np.array([r.subframe for r in rep.residuals])
    p_rep = np.array([rep.values[n] for n in NAMES])
    return dict(config=st_.config, v=v, s=s, B1=cal.B1, p=p, v_rep=v_rep, s_rep=s_rep,
                B1_rep=rep.B1, p_rep=p_rep, n=len(sl))


def test_every_appendix_a_row_equals_the_chain(appendix_a):
    a = appendix_a
    assert len(a["v"]) == 78 and len(a["v_rep"]) >= 70  # every row that enters the fit
    cfg = a["config"]
    compare_all(cfg, a["s"], a["B1"], a["v"], a["p"])
    # K2 freed (non-zero), the paper's printed B1 and defective catalogue directions
    p = a["p"].copy()
    p[8] = 3e-14
    compare_all(cfg, a["s"], a["B1"], a["v"], p)
    compare_all(cfg, a["s_rep"], a["B1_rep"], a["v_rep"], a["p_rep"])


def test_appendix_a_with_per_row_parameters(appendix_a):
    a = appendix_a
    rng = np.random.default_rng(3)
    p = a["p"] + rng.normal(size=(len(a["v"]), 9)) * SCALE * [1, 1, 1, 1, 5, 5, 5, 1, 1]
    compare_all(a["config"], a["s"], a["B1"], a["v"], p)


# --- random parameters, configurations, shapes -----------------------------------------
@settings(max_examples=25, deadline=None)
@given(angles=st.tuples(*[st.floats(-0.05, 0.05)] * 3), p4=st.floats(-0.0785, -0.0775),
       p5=st.floats(1400.0, 1600.0), p6=st.floats(780.0, 850.0), p7=st.floats(450.0, 650.0),
       k1=st.floats(-8e-8, 2e-8), k2=st.floats(-2e-14, 6e-14), seed=st.integers(0, 2**32 - 1),
       form=st.sampled_from(["brown", "k1", "taylor"]))
def test_random_parameters_equal_the_chain(angles, p4, p5, p6, p7, k1, k2, seed, form):
    rng = np.random.default_rng(seed)
    b1 = random_rotation(rng)
    if form == "brown":
        cfg, tail = JunoCamConfig(), [k1, k2]
    elif form == "k1":
        cfg, tail = JunoCamConfig(k2=False), [k1]
    else:
        cfg, tail = TAYLOR, [1e-5 * k1 / 8e-8, k1, 1e3 * k2]
    p = np.array([*angles, p4, p5, p6, p7, *tail])
    v, s = stars(rng, 30, p, b1)
    compare_all(cfg, s, b1, v, p)
    # a non-orthonormal B1 (the paper's printed kind)
    compare_all(cfg, s, b1 + 0.01 * rng.normal(size=(3, 3)), v, p)


def test_broadcast_shapes_equal_the_chain():
    """Subframes (n_sub, 1) against directions (1, m, 3), a scalar subframe, per-row
    parameters of several experiments (E, m, n_p)."""
    rng = np.random.default_rng(8)
    cfg = JunoCamConfig()
    p = np.array([0.01, -0.02, 0.005, -0.0778, 1490.0, 814.0, 600.0, -6e-8, 3e-14])
    v, _ = stars(rng, 12, p, R_A3, n_sub=1)
    subs = np.arange(0, 40, 7)[:, None]
    chain = junocam_chain(cfg, subs, R_A3)
    model = CompiledJunoCamModel(cfg, subs, R_A3)
    scale = _scales(cfg, p)
    ev_ref = chain.evaluate(v[None], p, second=True, on_invalid="mask")
    ev = model.evaluate(v[None], p, second=True, on_invalid="mask")
    assert ev.y.shape == (len(subs), 12, 2)
    assert_same(ev, ev_ref, scale)
    compare_all(cfg, 5, R_A3, v, p)
    pe = p + np.zeros((3, 12, 9))
    pe[:, :, 6] += np.array([-20.0, 0.0, 20.0])[:, None]
    s = rng.integers(0, 40, 12)
    ref = junocam_chain(cfg, s, R_A3).evaluate(v, pe, second=True, on_invalid="mask")
    got = CompiledJunoCamModel(cfg, s, R_A3).evaluate(v, pe, second=True, on_invalid="mask")
    assert got.d2y_dp2.shape == (3, 12, 2, 9, 9)
    assert_same(got, ref, scale)


def test_rows_behind_the_camera_masked_and_raised_like_the_chain():
    rng = np.random.default_rng(2)
    cfg = JunoCamConfig()
    p = np.array([0.0, 0.0, 0.0, -0.0778, 1490.0, 814.0, 600.0, -6e-8, 3e-14])
    v, s = stars(rng, 10, p, R_A3)
    v[[2, 7]] *= -1.0  # behind the camera
    compare_all(cfg, s, R_A3, v, p, on_invalid="mask")
    ev = CompiledJunoCamModel(cfg, s, R_A3).evaluate(v, p, second=True, on_invalid="mask")
    assert np.array_equal(np.flatnonzero(~ev.valid), [2, 7])
    for name in BLOCKS:
        blk = getattr(ev, name)
        assert np.all(np.isnan(blk[[2, 7]])) and np.all(np.isfinite(np.delete(blk, [2, 7], 0)))
    for kw in ({"jacobians": False}, {"input_jacobian": False}, {}, {"second": True}):
        with pytest.raises(BehindSensorError) as ref:
            junocam_chain(cfg, s, R_A3).evaluate(v, p, **kw)
        with pytest.raises(BehindSensorError) as got:
            CompiledJunoCamModel(cfg, s, R_A3).evaluate(v, p, **kw)
        assert str(got.value) == str(ref.value) and "point (2,)" in str(got.value)


def test_finite_differences_of_the_compiled_model():
    """check_jacobian on the compiled model itself (first and second derivatives)."""
    rng = np.random.default_rng(5)
    p = np.array([0.004, -0.003, 0.002, -0.0778356, 1492.5, 814.3, 487.66, -7.16e-8, 5.02e-14])
    v, s = stars(rng, 15, p, R_A3)
    steps = np.array([1e-4, 1e-4, 1e-4, 1e-5, 0.1, 0.05, 0.05, 1e-10, 1e-16])
    res = assert_jacobian(CompiledJunoCamModel(JunoCamConfig(), s, R_A3), v, p, second=True,
                          step_p=steps, rtol=1e-6)
    assert res.worst < 1e-6


def test_model_interface():
    cfg = JunoCamConfig()
    s = np.array([3, 10, 20, 39])
    m = CompiledJunoCamModel(cfg, s, R_A3)
    assert isinstance(m, JunoCamModel) and m.param_names == NAMES
    sub = m.select_rows([1, 3])
    assert isinstance(sub, CompiledJunoCamModel) and sub.subframe.tolist() == [10, 39]
    assert isinstance(m.with_subframe([0, 1]), CompiledJunoCamModel)
    sf, off, b1, bidx, powers = m.kernel_rows(4)
    assert sf.tolist() == [3.0, 10.0, 20.0, 39.0] and powers.tolist() == [2, 4]
    np.testing.assert_array_equal(off, 128 * s - 306 - 39.5)
    assert b1.shape == (1, 3, 3) and bidx.tolist() == [0, 0, 0, 0]
    with pytest.raises(InputError, match="do not broadcast"):
        m.evaluate(np.tile([0.0, 0.0, -1.0], (3, 1)), np.zeros(9))
    with pytest.raises(InputError, match="non-finite"):
        m.evaluate(np.array([[0.0, np.nan, -1.0]] * 4), np.zeros(9))


def test_multiswath_model_second_derivatives_equal_each_swaths_chain():
    rng = np.random.default_rng(6)
    configs = [JunoCamConfig(readout_start_line=L) for L in (306.0, 461.0, 616.0)]
    b1 = np.stack([random_rotation(rng) for _ in configs])
    p0 = np.array([0.0, 0.0, 0.0, -0.0778, 1490.0, 814.0, 600.0, -6e-8, 3e-14])
    parts = [stars(rng, 8, p0, b1[k]) for k in range(3)]
    v = np.concatenate([pt[0] for pt in parts])
    sf = np.concatenate([pt[1] for pt in parts])
    sw = np.repeat(np.arange(3), 8)
    p = p0 + rng.normal(size=(24, 9)) * SCALE
    full = MultiSwathModel(configs, sw, sf, b1).evaluate(v, p, second=True)
    for k in range(3):
        rows = np.flatnonzero(sw == k)
        ref = junocam_chain(configs[k], sf[rows], b1[k]).evaluate(v[rows], p[rows], second=True)
        got = type(full)(**{n: getattr(full, n)[rows] for n in BLOCKS})
        assert_same(got, ref, _scales(configs[k], p))


# --- the kernels' own checks -------------------------------------------------------------
def test_kernel_wrappers_refuse_bad_arguments_by_name():
    x = np.array([[0.0, 0.0, -1.0]])
    b1 = np.eye(3)[None]
    args = dict(s=np.zeros(1), off=np.zeros(1), b1=b1, bidx=np.zeros(1, dtype=np.int64),
                powers=np.array([2, 4]))
    p = np.array([[0.0, 0.0, 0.0, 0.0, 1000.0, 800.0, 600.0, 0.0, 0.0]])
    out = kernels.evaluate_rows(x, p, **args)
    np.testing.assert_allclose(out["y"], [[800.0, 600.0 - 0.0]], atol=1e-12)
    with pytest.raises(ValueError, match="inconsistent shapes"):
        kernels.evaluate_rows(x, p[:, :8], **args)
    with pytest.raises(ValueError, match="B1 index"):
        kernels.evaluate_rows(x, p, **{**args, "bidx": np.array([1])})
    with pytest.raises(InputError, match="parameters contains non-finite"):
        kernels.evaluate_rows(x, np.where(np.arange(9) == 4, np.inf, p), **args)
    with pytest.raises(InputError, match="directions contains non-finite"):
        kernels.normal_stack(np.full((1, 1, 3), np.nan), np.zeros((1, 1)), np.zeros((1, 1)),
                             b1, np.ones((1, 1)), p, np.array([2, 4]))
    with pytest.raises(ValueError, match="normal_stack"):
        kernels.normal_stack(x[None], np.zeros((1, 2)), np.zeros((1, 1)), b1, np.ones((1, 1)),
                             p, np.array([2, 4]))
    with pytest.raises(BehindSensorError, match="problem 0 of the stack"):
        kernels.normal_stack(-x[None], np.zeros((1, 1)), np.zeros((1, 1)), b1, np.ones((1, 1)),
                             p, np.array([2, 4]))
    with pytest.raises(ValueError, match="unknown kernel group"):
        kernels.warm_up("everything")


def test_normal_stack_equals_the_products_of_the_chain_jacobian():
    rng = np.random.default_rng(9)
    p0 = np.array([0.001, 0.002, -0.001, -0.0778, 1490.0, 814.0, 600.0, -6e-8, 3e-14])
    v, s = stars(rng, 20, p0, R_A3)
    p = p0 + rng.normal(size=(4, 9)) * SCALE
    w = rng.uniform(0.5, 2.0, size=(1, 20))
    w[0, 3] = 0.0  # a padding row
    z = rng.normal(size=(4, 20, 2)) + 800.0
    info, grad = kernels.normal_stack(v[None], s[None].astype(float),
                                      (128 * s - 306 - 39.5)[None], R_A3[None], w, p,
                                      np.array([2, 4]), z=z)
    for e in range(4):
        ev = junocam_chain(JunoCamConfig(), s, R_A3).evaluate(v, p[e])
        j = ev.dy_dp * w[0][:, None, None] * SCALE
        r = (z[e] - ev.y) * w[0][:, None]
        ref_n = np.einsum("roi,roj->ij", j, j)
        ref_b = np.einsum("roi,ro->i", j, r)
        got_n = info[e] * SCALE[:, None] * SCALE
        np.testing.assert_allclose(got_n, ref_n, rtol=0, atol=1e-11 * np.abs(ref_n).max())
        np.testing.assert_allclose(grad[e] * SCALE, ref_b, rtol=0,
                                   atol=1e-11 * np.abs(ref_b).max())
