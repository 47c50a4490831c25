"""FITS WCS TAN-SIP export (alignest.export.sip), checked with astropy.wcs."""

import numpy as np
import pytest
from astropy.io import fits
from astropy.wcs import WCS

from alignest.errors import ConvergenceError, InputError
from alignest.export import DEFAULT_ATTITUDE, junocam_sip_header, sip_header
from alignest.geometry.focal_plane import unit_to_focal
from alignest.geometry.monomials import coefficient_names
from alignest.geometry.rotations import rotation_matrix
from alignest.instruments.junocam import JunoCamConfig, junocam_chain, parameter_vector
from alignest.instruments.shuster_lopes import sensor_chain

TOL_PX = 0.01  # stated accuracy of the header (pixel -> world and world -> pixel)

COEF = dict(a00=2e-4, b00=-1e-4, a10=1e-3, a01=-5e-4, b10=-5e-4, b01=8e-4,
            a20=3e-3, a11=-1e-3, a02=2e-3, b20=-1e-3, b11=2.5e-3, b02=1e-3,
            a30=-2e-2, a12=-2e-2, b21=-2e-2, b03=-2e-2)
THETA = (1e-3, -2e-3, 3e-3)
F_PX, CRPIX, SIZE = 2000.0, (512.5, 480.5), (1024, 960)
ATT = rotation_matrix([0.4, -1.1, 2.0])

# JunoCam: v03-like intrinsics (p7 placing the red framelet as NAIF does) and an attitude
P_JC = dict(p1=0.004, p2=-0.003, p3=0.002, p4=-0.0778356, p5=10.95637 / 0.0074, p6=814.21,
            p7=625.02, K1=-5.9624209455667325e-08, K2=2.7381910042256151e-14)
B1 = rotation_matrix([0.3, -1.0, 0.5])


def wcs_of(export) -> WCS:
    return WCS(fits.Header.fromstring(export.header_text, sep="\n"))


def radec_to_unit(ra_deg, dec_deg):
    ra, dec = np.radians(ra_deg), np.radians(dec_deg)
    return np.stack([np.cos(dec) * np.cos(ra), np.cos(dec) * np.sin(ra), np.sin(dec)], -1)


def unit_to_radec(d):
    return (np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0, np.degrees(np.arcsin(d[:, 2])))


def poly_forward(d, coef=COEF, theta=THETA, att=ATT, order=3,
                 composition="misalign-then-distort"):
    """The model itself: inertial direction -> FITS pixel."""
    lam = np.array([coef.get(n, 0.0) for n in coefficient_names(order)])
    xy, _, _ = unit_to_focal(d @ att.T)
    return np.array(CRPIX) + F_PX * sensor_chain(order, composition)(
        xy, np.concatenate([theta, lam]))


@pytest.fixture(scope="module")
def poly():
    return sip_header(COEF, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                      theta=THETA, attitude=ATT, sip_order=5, inverse_order=3)


@pytest.fixture(scope="module")
def juno():
    return junocam_sip_header(P_JC, subframe=3, B1=B1)


def juno_forward(d, s=3):
    sw = junocam_chain(JunoCamConfig(), subframe=s, B1=B1)(d, parameter_vector(P_JC))
    return sw + np.array([0.5, 0.5 - 128 * s])


# ------------------------------------------------------------------ polynomial model
def test_polynomial_pix2world_matches_model(poly):
    rng = np.random.default_rng(0)
    pix = rng.uniform(0.5, np.array(SIZE) + 0.5, size=(400, 2))
    ra, dec = wcs_of(poly).all_pix2world(pix[:, 0], pix[:, 1], 1)
    err = np.linalg.norm(poly_forward(radec_to_unit(ra, dec)) - pix, axis=-1)
    assert poly.fit_max_px < TOL_PX
    assert np.max(err) < TOL_PX
    assert np.max(err) <= 1.5 * poly.fit_max_px + 1e-9  # the reported error is honest


def test_polynomial_world2pix_matches_model(poly):
    rng = np.random.default_rng(1)
    w = wcs_of(poly)
    pix = rng.uniform(0.5, np.array(SIZE) + 0.5, size=(300, 2))
    ra, dec = w.all_pix2world(pix[:, 0], pix[:, 1], 1)
    d = radec_to_unit(ra, dec) + rng.normal(0, 1e-4, (300, 3))  # off the SIP's own points
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    truth = poly_forward(d)
    got = np.stack(w.all_world2pix(*unit_to_radec(d), 1, tolerance=1e-10, maxiter=50), -1)
    assert np.max(np.linalg.norm(got - truth, axis=-1)) < TOL_PX
    # AP/BP (world -> pixel polynomial) represent eq 29 exactly once AP_ORDER >= order
    iwc = w.wcs.s2p(np.stack(unit_to_radec(d), -1), 1)["imgcrd"]
    ap = w.sip_foc2pix(iwc @ np.linalg.inv(w.wcs.cd).T, 1)
    assert np.max(np.linalg.norm(ap - truth, axis=-1)) < 1e-8
    assert poly.inverse_fit_max_px < 1e-8


def test_theta_and_constants_are_absorbed_exactly(poly):
    # theta in the model == the same model with the corrected attitude R(theta) A
    other = sip_header(COEF, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                       attitude=rotation_matrix(THETA) @ ATT, sip_order=5, inverse_order=3)
    for key in ("CRVAL1", "CRVAL2", "CD1_1", "CD1_2", "CD2_1", "CD2_2", "CRPIX1", "CRPIX2"):
        assert other.keywords[key] == pytest.approx(poly.keywords[key], rel=1e-12, abs=1e-13)
    assert poly.keywords["CRPIX1"] == pytest.approx(CRPIX[0] + F_PX * COEF["a00"], abs=1e-9)
    assert poly.keywords["CRPIX2"] == pytest.approx(CRPIX[1] + F_PX * COEF["b00"], abs=1e-9)


def test_linear_terms_go_into_cd():
    c = dict(a10=1e-3, a01=-5e-4, b10=2e-4, b01=8e-4)
    ex = sip_header(c, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE, grid_step_px=64)
    # default attitude: boresight at RA = Dec = 0, x east, y north, so M = I
    jac = np.eye(2) + np.array([[c["a10"], c["a01"]], [c["b10"], c["b01"]]])
    cd = np.degrees(np.linalg.inv(jac)) / F_PX
    got = np.array([[ex.keywords["CD1_1"], ex.keywords["CD1_2"]],
                    [ex.keywords["CD2_1"], ex.keywords["CD2_2"]]])
    np.testing.assert_allclose(got, cd, rtol=1e-12)
    assert (ex.keywords["CRVAL1"], ex.keywords["CRVAL2"]) == (0.0, 0.0)
    assert ex.items() == ("a10", "a01", "b10", "b01")  # a linear model is exact: no fit note
    assert ex.fit_max_px < 1e-9 and ex.inverse_fit_max_px < 1e-9
    assert np.array_equal(DEFAULT_ATTITUDE @ DEFAULT_ATTITUDE.T, np.eye(3))


def test_unrepresented_list(poly):
    assert poly.items("absorbed") == ("theta1", "theta2", "theta3", "a00", "a10", "a01",
                                      "b00", "b10", "b01")
    assert poly.items("approximated") == ("pixel -> world",)
    assert poly.items("truncated") == ()
    notes = {n.item: n for n in poly.unrepresented}
    assert notes["theta3"].where == "CD1_1..CD2_2"
    assert "CRVAL1" in notes["theta1"].where
    assert notes["a00"].where == "CRPIX1" and notes["b00"].where == "CRPIX2"
    # terms beyond the orders
    low = sip_header(COEF, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                     sip_order=2, inverse_order=2, grid_step_px=64)
    assert low.items("truncated") == ("a30", "a12", "b21", "b03")
    assert "theta1" not in low.items()  # zero parameters are not listed
    assert low.sip_order == low.inverse_order == 2
    assert low.inverse_fit_max_px > 0.1  # a degree-3 term cannot be represented at order 2
    # eq 30: the rotation after the distortion is only approximated
    eq30 = sip_header({"a20": 1e-3}, theta=(2e-3, 0.0, 0.0), focal_length_px=F_PX,
                      crpix=CRPIX, detector_size=SIZE, composition="distort-then-misalign",
                      grid_step_px=64)
    assert eq30.items() == ("theta1", "pixel -> world")
    assert eq30.items("approximated") == ("theta1", "pixel -> world")


def test_eq30_header_matches_model():
    c, th = {"a20": 1e-3, "b02": -2e-3}, (2e-3, -1e-3, 5e-4)
    ex = sip_header(c, theta=th, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                    attitude=ATT, composition="distort-then-misalign", sip_order=4,
                    grid_step_px=32)
    rng = np.random.default_rng(5)
    pix = rng.uniform(0.5, np.array(SIZE) + 0.5, size=(200, 2))
    ra, dec = wcs_of(ex).all_pix2world(pix[:, 0], pix[:, 1], 1)
    back = poly_forward(radec_to_unit(ra, dec), coef=c, theta=th, order=2,
                        composition="distort-then-misalign")
    assert np.max(np.linalg.norm(back - pix, axis=-1)) < TOL_PX


def test_header_cards(poly):
    cards = poly.header_text.split("\n")
    assert all(len(c) == 80 for c in cards)
    assert cards[-1].rstrip() == "END"
    assert all(c[:8].rstrip() == c[:8].rstrip().upper() for c in cards)
    head = fits.Header.fromstring(poly.header_text, sep="\n")
    assert head["CTYPE1"] == "RA---TAN-SIP" and head["CTYPE2"] == "DEC--TAN-SIP"
    assert head["A_ORDER"] == head["B_ORDER"] == 5
    assert head["AP_ORDER"] == head["BP_ORDER"] == 3
    assert "A_1_0" not in head and "A_0_0" not in head and "AP_1_0" in head
    for key, value in poly.keywords.items():
        assert head[key] == pytest.approx(value, rel=1e-13, abs=1e-300) if isinstance(
            value, float) else head[key] == value
    block = poly.fits_block()
    assert len(block) % 2880 == 0
    assert fits.Header.fromstring(block)["CRVAL2"] == head["CRVAL2"]


def test_inputs_are_checked():
    kw = dict(focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE)
    with pytest.raises(InputError, match="not a distortion coefficient"):
        sip_header({"c20": 1.0}, **kw)
    with pytest.raises(InputError, match="sip_order"):
        sip_header(COEF, sip_order=1, **kw)
    with pytest.raises(InputError, match="sip_order"):
        sip_header(COEF, sip_order=10, **kw)
    with pytest.raises(InputError, match="focal_length_px"):
        sip_header(COEF, **{**kw, "focal_length_px": -1.0})
    with pytest.raises(InputError, match="rotation matrix"):
        sip_header(COEF, attitude=2 * np.eye(3), **kw)
    with pytest.raises(InputError, match="detector_size"):
        sip_header(COEF, **{**kw, "detector_size": (1024,)})
    with pytest.raises(InputError, match="degree 3 given for order 2"):
        sip_header(COEF, order=2, **kw)
    with pytest.raises(ConvergenceError, match="did not converge"):
        sip_header({"a20": 2.0}, **kw)  # folds over inside the detector
    with pytest.raises(InputError, match="subframe"):
        junocam_sip_header(P_JC, subframe=40)


# ------------------------------------------------------------------ JunoCam framelet
def test_junocam_pix2world_matches_model(juno):
    rng = np.random.default_rng(2)
    pix = rng.uniform([0.5, 0.5], [1648.5, 128.5], size=(400, 2))
    ra, dec = wcs_of(juno).all_pix2world(pix[:, 0], pix[:, 1], 1)
    err = np.linalg.norm(juno_forward(radec_to_unit(ra, dec)) - pix, axis=-1)
    assert juno.fit_max_px < TOL_PX
    assert np.max(err) < TOL_PX
    assert np.max(err) <= 1.5 * juno.fit_max_px + 1e-9


def test_junocam_world2pix_matches_model(juno):
    rng = np.random.default_rng(4)
    w = wcs_of(juno)
    pix = rng.uniform([0.5, 0.5], [1648.5, 128.5], size=(300, 2))
    d = radec_to_unit(*w.all_pix2world(pix[:, 0], pix[:, 1], 1)) + rng.normal(0, 1e-4, (300, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    truth = juno_forward(d)
    got = np.stack(w.all_world2pix(*unit_to_radec(d), 1, tolerance=1e-10, maxiter=50), -1)
    assert np.max(np.linalg.norm(got - truth, axis=-1)) < TOL_PX
    iwc = w.wcs.s2p(np.stack(unit_to_radec(d), -1), 1)["imgcrd"]
    ap = w.sip_foc2pix(iwc @ np.linalg.inv(w.wcs.cd).T, 1)
    assert np.max(np.linalg.norm(ap - truth, axis=-1)) < 1e-8  # K1, K2 exact at AP_ORDER 5
    assert juno.inverse_order == 5 and juno.sip_order == 9


def test_junocam_reference_pixel_and_notes(juno):
    cfg = JunoCamConfig()
    assert juno.keywords["CRPIX1"] == pytest.approx(P_JC["p6"] + 0.5, abs=1e-9)
    assert juno.keywords["CRPIX2"] == pytest.approx(
        P_JC["p7"] + (1 - cfg.tdi_steps) / 2 - cfg.readout_start_line + 0.5, abs=1e-9)
    assert juno.items("not representable") == ("subframes",)
    assert set(juno.items("absorbed")) == {"p1", "p2", "p3", "B1", "p4", "p5", "p6", "p7",
                                           "TDI"}
    assert juno.items("truncated") == ()
    low = junocam_sip_header(P_JC, subframe=3, B1=B1, sip_order=4, inverse_order=4,
                             grid_step_px=32)
    assert low.items("truncated") == ("K2",)


def test_junocam_subframes_differ_only_by_spin():
    a = junocam_sip_header(P_JC, subframe=0, sip_order=2, grid_step_px=64)
    b = junocam_sip_header({**P_JC, "p4": 0.0}, subframe=7, sip_order=2, grid_step_px=64)
    c = junocam_sip_header({**P_JC, "p4": 0.0}, subframe=0, sip_order=2, grid_step_px=64)
    # with no spin every framelet has the same geometry; with spin the pointing moves
    assert b.keywords["CRVAL1"] == pytest.approx(c.keywords["CRVAL1"], abs=1e-12)
    assert b.keywords["CD1_1"] == pytest.approx(c.keywords["CD1_1"], rel=1e-12)
    assert abs(a.keywords["CRVAL2"] - junocam_sip_header(
        P_JC, subframe=5, sip_order=2, grid_step_px=64).keywords["CRVAL2"]) > 1.0


# ------------------------------------------------------------------ default orders, NAXIS
def test_default_order_is_chosen_from_the_fit_error():
    """Order 3, the distortion's own, leaves > 0.01 px of pixel -> world error for a few
    px of cubic distortion (the inverse is not a polynomial); the default is the lowest
    order that meets 0.01 px, and the search is reported."""
    big = {n: v * 2.0 for n, v in COEF.items()}  # ~16 px of cubic distortion at the corners
    kw = dict(focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE, theta=THETA,
              attitude=ATT, grid_step_px=32)
    low = sip_header(big, sip_order=3, **kw)
    assert low.fit_max_px > 0.01 and low.order_search == ()
    assert len(low.warnings) == 1 and "pixel -> world (A/B) error reaches" in low.warnings[0]
    auto = sip_header(big, **kw)
    assert auto.fit_max_px <= 0.01 and auto.sip_order > 3 and auto.warnings == ()
    orders = [k for k, _ in auto.order_search]
    assert orders == list(range(3, auto.sip_order + 1))
    assert all(err > 0.01 for _, err in auto.order_search[:-1])
    assert auto.order_search[-1][1] == pytest.approx(auto.fit_max_px)
    assert auto.inverse_order == 3 and auto.inverse_fit_max_px < 1e-9  # exact from order 3
    assert "the lowest order from 3 whose largest error" in auto.order_choice()
    # the header says what the check says: astropy through the header against the model
    w = wcs_of(auto)
    rng = np.random.default_rng(5)
    pix = rng.uniform([0.5, 0.5], [SIZE[0] + 0.5, SIZE[1] + 0.5], size=(300, 2))
    ra, dec = w.all_pix2world(pix[:, 0], pix[:, 1], 1)
    back = poly_forward(radec_to_unit(ra, dec), coef=big)
    assert np.max(np.linalg.norm(back - pix, axis=-1)) <= 0.01


def test_order_that_cannot_reach_the_target_warns():
    huge = {n: v * 30.0 for n, v in COEF.items() if n[1:] in ("30", "12", "21", "03")}
    export = sip_header(huge, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                        sip_order=2, inverse_order=2, grid_step_px=64)
    assert export.fit_max_px > 0.01 and export.inverse_fit_max_px > 0.01
    assert [w.split(" error")[0] for w in export.warnings] == [
        "the SIP header's pixel -> world (A/B)", "the SIP header's world -> pixel (AP/BP)"]


def test_header_has_the_image_size():
    export = sip_header(COEF, focal_length_px=F_PX, crpix=CRPIX, detector_size=SIZE,
                        sip_order=3, grid_step_px=64)
    head = fits.Header.fromstring(export.header_text, sep="\n")
    assert (head["NAXIS"], head["NAXIS1"], head["NAXIS2"]) == (2, 1024, 960)
    foot = wcs_of(export).calc_footprint()
    assert foot is not None and foot.shape == (4, 2)
    juno = junocam_sip_header(P_JC, subframe=0, sip_order=2, grid_step_px=64)
    head = fits.Header.fromstring(juno.header_text, sep="\n")
    assert (head["NAXIS1"], head["NAXIS2"]) == (1648, 128)
