"""The JunoCam camera model as a Chain (Eichstädt 2016, section 3) and its inverse."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alignest.errors import BehindSensorError, ConvergenceError, InputError
from alignest.instruments.junocam import (
    DEFAULT_INVERSE_TOL_PX,
    JunoCamConfig,
    invert_swath,
    junocam_chain,
    parameter_vector,
    reference_rotation,
    subframe_of,
    swath_to_direction,
)
from alignest.testing import assert_jacobian
from alignest.transforms.base import Evaluation, Transform

# "Rotation of frame 0" and parameters of run A.3 (Eichstädt 2016, Appendix A.3.1 and 4.1.7)
R_A3 = np.array([[0.2506242196, 0.8307643699, 0.4859616074],
                 [-0.6347046579, -0.2466465099, 0.7355383620],
                 [0.7309839244, -0.4989950509, 0.4720430427]])
P_A3 = dict(p1=0.0, p2=0.0, p3=0.0, p4=-0.077835602103, p5=1498.58917556739,
            p6=814.276331289716, p7=480.496273868451, K1=-3.687397612268e-08)
# K1 and K2 of run A.4 (section 4.1.5) with otherwise A.3-like values and small p1..p3
P_K2 = dict(p1=0.004, p2=-0.003, p3=0.002, p4=-0.0778356, p5=1492.5, p6=814.3, p7=487.66,
            K1=-7.157963248833e-08, K2=5.017409363776e-14)
# a Taylor series with an odd power (i = 1, 3) instead of K1
P_TAYLOR = {**{k: v for k, v in P_A3.items() if k != "K1"},
            "p8_1": 1e-5, "p8_2": -4e-8, "p8_3": 2e-11}
NAMES = ("p1", "p2", "p3", "p4", "p5", "p6", "p7", "K1", "K2")
STEP_P = [1e-4, 1e-4, 1e-4, 1e-5, 0.1, 0.05, 0.05, 1e-10, 1e-16]
SCALE = np.array([1e-3, 1e-3, 1e-3, 1e-4, 1.0, 1.0, 1.0, 1e-8, 1e-14])


class Rescaled(Transform):
    """``t`` with parameters ``p = scale * q`` so that every column of dy/dq is O(1 px).

    check_jacobian measures a block against its largest entry; without rescaling the
    K2 column (~r^5 ~ 1e15 px per unit) would hide errors in all the other columns.
    """

    def __init__(self, t, scale):
        self.t = t
        self.scale = np.asarray(scale, dtype=float)
        self.n_in, self.n_out = t.n_in, t.n_out
        self.param_names = t.param_names
        self.supports_second = t.supports_second

    def _evaluate(self, x, q, jacobians, second, on_invalid):
        sc = self.scale
        ev = self.t._evaluate(x, q * sc, jacobians, second, on_invalid)
        if not jacobians:
            return ev
        return Evaluation(
            y=ev.y, dy_dx=ev.dy_dx, dy_dp=ev.dy_dp * sc, d2y_dx2=ev.d2y_dx2,
            d2y_dxdp=None if ev.d2y_dxdp is None else ev.d2y_dxdp * sc,
            d2y_dp2=None if ev.d2y_dp2 is None else ev.d2y_dp2 * sc[:, None] * sc,
            valid=ev.valid)


# --- an independent, explicit implementation of the paper's formulas ---------------------
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # eq 53


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])  # eq 60, as printed


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # eqs 66, 72


def reference_pixel(v, p, s, b1, cfg=None):
    """Swath pixel of each direction, one star at a time, straight from eqs 50-99."""
    cfg = JunoCamConfig() if cfg is None else cfg
    p = dict(zip(NAMES, p, strict=False))
    out = []
    for vi, si in zip(v, np.broadcast_to(s, len(v)), strict=True):
        cam = _rx(si * p["p4"]) @ _rx(p["p3"]) @ _ry(p["p2"]) @ _rz(p["p1"]) @ b1 @ vi
        x, y, z = cam
        assert z < 0
        u = -p["p5"] / z * np.array([x, y]) + [p["p6"], p["p7"]]  # eq 78
        d = u - [p["p6"], p["p7"]]
        r2 = d @ d
        f = 1 + p["K1"] * r2 + p.get("K2", 0.0) * r2**2  # eq 87, Brown
        u = d * f + [p["p6"], p["p7"]]
        u[1] += (1 - cfg.tdi_steps) / 2  # eq 98
        out.append([u[0], cfg.framelet_lines * si + u[1] - cfg.readout_start_line])
    return np.array(out)


def stars(rng, n, p, b1, n_sub=40):
    """Random J2000 directions that land near the red readout region, with their subframes."""
    s = rng.integers(0, n_sub, size=n)
    cam = np.column_stack([rng.uniform(-0.55, 0.55, n), rng.uniform(-0.2, 0.05, n),
                           -np.ones(n)])
    full = np.stack([_rx(si * p[3]) @ _rx(p[2]) @ _ry(p[1]) @ _rz(p[0]) @ b1 for si in s])
    v = np.linalg.solve(full, cam[..., None])[..., 0]
    return v / np.linalg.norm(v, axis=-1, keepdims=True), s


def pvec(d):
    return np.array([d[n] for n in NAMES if n in d])


# --- configuration and structure ------------------------------------------------------
def test_config_defaults_and_public_names():
    cfg = JunoCamConfig()
    assert (cfg.readout_start_line, cfg.framelet_lines, cfg.subframes, cfg.tdi_steps,
            cfg.width_px, cfg.distortion, cfg.k2) == (306, 128, 40, 80, 1648, "brown", True)
    assert cfg.swath_height_px == 5120
    chain = junocam_chain(cfg, np.arange(3), R_A3)
    assert chain.param_names == NAMES
    assert cfg.param_names == NAMES
    assert [s.name for s in chain.stages] == ["B1", "B2", "B3", "B4", "B5", "U6", "U7", "TDI",
                                              "swath"]
    # p6, p7 are one parameter shared by the pinhole and the distortion
    assert chain.public_name("U6.p6") == chain.public_name("U7.p6") == "p6"
    assert chain.public_name("U7.p7") == "p7"
    assert junocam_chain(JunoCamConfig(k2=False)).param_names == NAMES[:-1]
    tay = JunoCamConfig(distortion="taylor", taylor_powers=(1, 2, 3))
    assert junocam_chain(tay).param_names == NAMES[:7] + ("p8_1", "p8_2", "p8_3")


@pytest.mark.parametrize("kw", [dict(framelet_lines=0), dict(subframes=-1), dict(tdi_steps=1.5),
                                dict(distortion="poly"), dict(readout_start_line=np.inf),
                                dict(distortion="taylor", taylor_powers=(0, 2)),
                                dict(width_px=True)])
def test_config_rejects_bad_values(kw):
    with pytest.raises(InputError):
        JunoCamConfig(**kw)


def test_subframes_outside_the_swath_are_rejected():
    with pytest.raises(InputError, match="outside"):
        junocam_chain(JunoCamConfig(), [0, 40])


# --- values -----------------------------------------------------------------------------
@pytest.mark.parametrize("params,b1", [(P_A3, R_A3), (P_K2, R_A3),
                                       (P_K2, R_A3 + 0.01 * np.arange(9).reshape(3, 3))])
def test_chain_values_match_the_explicit_formulas(params, b1):
    cfg = JunoCamConfig(k2="K2" in params)
    p = pvec(params)
    v, s = stars(np.random.default_rng(0), 30, p, b1)
    got = junocam_chain(cfg, s, b1)(v, p)
    np.testing.assert_allclose(got, reference_pixel(v, p, s, b1, cfg), rtol=0, atol=1e-9)


def test_camera_vector_is_b5_r0_v():
    p = pvec(P_K2)
    r0 = reference_rotation(p, R_A3)
    np.testing.assert_allclose(r0, _rx(p[2]) @ _ry(p[1]) @ _rz(p[0]) @ R_A3, atol=1e-15)
    v, s = stars(np.random.default_rng(1), 5, p, R_A3)
    chain = junocam_chain(JunoCamConfig(), s, R_A3)
    cam = v
    for st_ in chain.stages[:5]:  # B1 .. B5
        cam = st_.transform(cam, p[[chain.param_names.index(n) for n in st_.public_names]])
    expected = np.stack([_rx(si * p[3]) @ r0 @ vi for si, vi in zip(s, v, strict=True)])
    np.testing.assert_allclose(cam, expected, atol=1e-15)


def test_star_behind_the_camera_raises_or_masks():
    p = pvec(P_A3)
    v, s = stars(np.random.default_rng(2), 4, p, R_A3)
    v[2] = -v[2]
    chain = junocam_chain(JunoCamConfig(k2=False), s, R_A3)
    with pytest.raises(BehindSensorError, match=r"point \(2,\)"):
        chain(v, p)
    ev = chain.evaluate(v, p, second=True, on_invalid="mask")
    np.testing.assert_array_equal(ev.valid, [True, True, False, True])
    assert np.all(np.isnan(ev.y[2])) and np.all(np.isfinite(np.delete(ev.y, 2, axis=0)))
    assert np.all(np.isnan(ev.d2y_dp2[2]))


# --- derivatives --------------------------------------------------------------------------
@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(angles=st.tuples(*[st.floats(-0.05, 0.05)] * 3), p4=st.floats(-0.0785, -0.0775),
       p5=st.floats(1480.0, 1500.0), p6=st.floats(805.0, 825.0), p7=st.floats(470.0, 610.0),
       k1=st.floats(-7.5e-8, -2.5e-8), k2=st.floats(0.0, 6e-14),
       seed=st.integers(0, 2**32 - 1))
def test_chain_jacobians_realistic(angles, p4, p5, p6, p7, k1, k2, seed):
    p = np.array([*angles, p4, p5, p6, p7, k1, k2])
    v, s = stars(np.random.default_rng(seed), 10, p, R_A3)
    chain = junocam_chain(JunoCamConfig(), s, R_A3)
    assert_jacobian(chain, v, p, second=True, step_p=STEP_P, rtol=1e-6)
    assert_jacobian(Rescaled(chain, SCALE), v, p / SCALE, second=True,
                    step_p=np.array(STEP_P) / SCALE, rtol=1e-6)


@pytest.mark.parametrize("params,cfg", [
    (P_A3, JunoCamConfig(k2=False)),
    (P_K2, JunoCamConfig()),
    (P_TAYLOR,
     JunoCamConfig(distortion="taylor", taylor_powers=(1, 2, 3))),
])
def test_chain_jacobians_deterministic(params, cfg):
    p = np.array([params[n] for n in cfg.param_names])
    v, s = stars(np.random.default_rng(11), 25, p, R_A3)
    chain = junocam_chain(cfg, s, R_A3)
    n = len(p)
    scale = np.r_[SCALE[:7], np.abs(p[7:])]
    steps = np.r_[STEP_P[:7], 1e-2 * np.abs(p[7:])]
    res = assert_jacobian(Rescaled(chain, scale), v, p / scale, second=True,
                          step_p=steps / scale, rtol=1e-6)
    assert res.worst < 1e-7
    assert_jacobian(chain, v, p, second=True, step_p=steps, rtol=1e-6)
    assert chain.evaluate(v, p, second=True).d2y_dp2.shape == (25, 2, n, n)


def test_chain_broadcasts_over_experiments():
    rng = np.random.default_rng(4)
    p0 = pvec(P_K2)
    v, s = stars(rng, 6, p0, R_A3)
    p = p0 + np.zeros((3, 1, 9))
    p[:, 0, 6] = [480.0, 500.0, 600.0]  # three p7 hypotheses
    ev = junocam_chain(JunoCamConfig(), s, R_A3).evaluate(v, p, second=True)
    assert ev.y.shape == (3, 6, 2) and ev.d2y_dp2.shape == (3, 6, 2, 9, 9)
    for e in range(3):
        np.testing.assert_allclose(ev.y[e], reference_pixel(v, p[e, 0], s, R_A3), atol=1e-9)


# --- inverse map --------------------------------------------------------------------------
def frame_grid(cfg, nx=60, ny=400):
    gx, gy = np.meshgrid(np.linspace(0.0, cfg.width_px - 1e-9, nx),
                         np.linspace(0.0, cfg.swath_height_px - 1e-9, ny))
    return np.column_stack([gx.ravel(), gy.ravel()])


@pytest.mark.parametrize("params,cfg,b1", [
    (P_A3, JunoCamConfig(k2=False), R_A3),
    (P_K2, JunoCamConfig(), R_A3),
    (P_K2, JunoCamConfig(), R_A3 + 0.02 * np.arange(9).reshape(3, 3)),  # B1 not orthonormal
    (P_TAYLOR,
     JunoCamConfig(distortion="taylor", taylor_powers=(1, 2, 3)), np.eye(3)),
])
def test_forward_of_inverse_is_identity_across_the_frame(params, cfg, b1):
    xy = frame_grid(cfg)
    inv = invert_swath(xy, params, cfg, b1)
    assert inv.tol == DEFAULT_INVERSE_TOL_PX == 1e-10
    assert np.all(inv.converged) and np.all(inv.residual_px <= 1e-10)
    assert inv.iterations.max() <= 8
    np.testing.assert_array_equal(inv.subframe, np.floor(xy[:, 1] / 128))
    np.testing.assert_allclose(np.linalg.norm(inv.directions, axis=-1), 1.0, atol=1e-15)
    back = junocam_chain(cfg, inv.subframe, b1)(inv.directions, parameter_vector(params, cfg))
    assert np.max(np.abs(back - xy)) <= 1e-8


@settings(max_examples=25, deadline=None)
@given(angles=st.tuples(*[st.floats(-0.05, 0.05)] * 3), p4=st.floats(-0.0785, -0.0775),
       p5=st.floats(1480.0, 1500.0), p6=st.floats(805.0, 825.0), p7=st.floats(470.0, 610.0),
       k1=st.floats(-7.5e-8, -2.5e-8), k2=st.floats(0.0, 6e-14),
       seed=st.integers(0, 2**32 - 1))
def test_round_trip_random_parameters(angles, p4, p5, p6, p7, k1, k2, seed):
    rng = np.random.default_rng(seed)
    cfg = JunoCamConfig()
    xy = rng.uniform([0.0, 0.0], [cfg.width_px, cfg.swath_height_px], size=(200, 2))
    p = np.array([*angles, p4, p5, p6, p7, k1, k2])
    v = swath_to_direction(xy, p, cfg, R_A3)
    back = junocam_chain(cfg, subframe_of(xy[:, 1]), R_A3)(v, p)
    assert np.max(np.abs(back - xy)) <= 1e-8


def test_inverse_then_forward_of_catalog_like_directions():
    """direction -> pixel -> direction, with the star's own subframe given explicitly."""
    p = pvec(P_K2)
    v, s = stars(np.random.default_rng(8), 50, p, R_A3)
    xy = junocam_chain(JunoCamConfig(), s, R_A3)(v, p)
    # predicted positions may lie outside their own framelet: pass the subframe
    v2 = swath_to_direction(xy, P_K2, JunoCamConfig(), R_A3, subframe=s)
    np.testing.assert_allclose(v2, v, atol=1e-13)


def test_inverse_broadcasts_over_parameter_sets():
    cfg = JunoCamConfig()
    xy = frame_grid(cfg, 5, 7)
    p = pvec(P_K2) + np.zeros((2, 1, 9))
    p[1, 0, 5] = 820.0
    v = swath_to_direction(xy, p, cfg, R_A3)
    assert v.shape == (2, 35, 3)
    np.testing.assert_allclose(v[1], swath_to_direction(xy, p[1, 0], cfg, R_A3), atol=1e-15)


def test_non_convergence_is_reported_not_hidden():
    # K1 = -1e-6 px^-2: r f(r) = r - 1e-6 r^3 peaks at 385 px, so distant pixels have no
    # undistorted position
    params = {**P_A3, "K1": -1e-6}
    cfg = JunoCamConfig(k2=False)
    xy = np.array([[814.0, 100.0], [0.0, 100.0], [1600.0, 4000.0]])
    with pytest.raises(ConvergenceError, match=r"point \(1,\)"):
        swath_to_direction(xy, params, cfg, R_A3)
    inv = invert_swath(xy, params, cfg, R_A3, on_invalid="mask")
    np.testing.assert_array_equal(inv.converged, [True, False, False])
    assert np.all(np.isnan(inv.directions[1:])) and np.all(np.isnan(inv.undistorted[1:]))
    back = junocam_chain(cfg, inv.subframe[:1], R_A3)(inv.directions[:1], pvec(params))
    assert np.max(np.abs(back - xy[:1])) <= 1e-8


def test_inverse_argument_errors():
    cfg = JunoCamConfig()
    with pytest.raises(InputError, match="missing"):
        swath_to_direction([[1.0, 1.0]], P_A3, cfg)  # no K2
    with pytest.raises(InputError, match="unknown"):
        swath_to_direction([[1.0, 1.0]], {**P_K2, "K3": 0.0}, cfg)
    with pytest.raises(InputError, match="singular"):
        swath_to_direction([[1.0, 1.0]], P_K2, cfg, np.zeros((3, 3)))
    with pytest.raises(InputError, match="below the swath"):
        swath_to_direction([[1.0, -1.0]], P_K2, cfg)
    with pytest.raises(InputError, match="outside"):
        swath_to_direction([[1.0, 5120.0]], P_K2, cfg)
    with pytest.raises(InputError, match="tol"):
        swath_to_direction([[1.0, 1.0]], P_K2, cfg, tol=0.0)
    with pytest.raises(InputError, match="p5"):
        swath_to_direction([[1.0, 1.0]], {**P_K2, "p5": 0.0}, cfg)


def test_subframe_of():
    np.testing.assert_array_equal(subframe_of([0.0, 127.999, 128.0, 5119.5]), [0, 0, 1, 39])
    np.testing.assert_array_equal(subframe_of([200.0], framelet_lines=100), [2])
    with pytest.raises(InputError):
        subframe_of([-0.5])
    with pytest.raises(InputError):
        subframe_of([5120.0], n_subframes=40)
    with pytest.raises(InputError):
        subframe_of([np.nan])
