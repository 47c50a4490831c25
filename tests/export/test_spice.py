"""JunoCam SPICE IK export and the kernel-pool reader (alignest.export.spice)."""

from pathlib import Path

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.export import (
    NAIF_IDS,
    junocam_ik_keywords,
    junocam_params_from_ik,
    junocam_swaths_ik_keywords,
    read_ik_keywords,
)
from alignest.instruments.junocam import JunoCamConfig, junocam_chain, parameter_vector

GOLDEN = Path(__file__).parent / "data" / "naif_junocam_v03_values.ti"
# Eichstädt-model values that reproduce the v03 red keywords (p7 from DISTORTION_Y = -151.52
# with L + H = 434 and the 39.5-line TDI shift folded in)
P_V03 = dict(p5=10.95637 / 0.0074, p6=814.21, p7=434.0 + 39.5 + 151.52,
             K1=-5.9624209455667325e-08, K2=2.7381910042256151e-14)


def golden() -> dict:
    return read_ik_keywords(GOLDEN.read_text(), source=GOLDEN.name)


# ---------------------------------------------------------------------------- reader
def test_reader_kernel_pool_syntax():
    text = "\n".join([
        "KPL/IK",
        "comment text before the first data block, = ( ignored",
        "   \\begindata   ",
        "A = 1.0D-8",
        "B = ( 1, 2.5d3",
        "      -3E2 , +.5 )",
        "B += 7",
        "C = 'it''s'",
        "D = ( 'x', 'y' )",
        "\\begintext",
        "E = 99 is a comment again",
        "\\begindata",
        "A = 2",
        "F+= 1",
        "F += ( 2 3 )",
        "",
    ])
    kw = read_ik_keywords(text)
    assert kw == {"A": 2.0, "B": (1.0, 2500.0, -300.0, 0.5, 7.0), "C": "it's",
                  "D": ("x", "y"), "F": (1.0, 2.0, 3.0)}
    assert isinstance(kw["A"], float)


def test_reader_d_exponents_of_golden_file():
    kw = golden()
    assert kw["INS-61503_DISTORTION_K1"] == -5.9624209455667325e-08
    assert kw["INS-61503_DISTORTION_K2"] == 2.7381910042256151e-14
    assert kw["INS-61503_DISTORTION_X"] == 814.21


@pytest.mark.parametrize("data, message", [
    ("A = ( 1 2", "not closed"),
    ("A = ( 1 'x' )", "mixes numeric and string"),
    ("A = 1\nA += 'x'", "mixes numeric and string"),
    ("A" * 33 + " = 1", "at most 32"),
    ("A = " + "1 " * 70, "at most 132"),
    ("A = @2019-08-07", "@-date"),
    ("A = 1.2.3", "not a number"),
    ("A 1", "expected '=' or '\\+='"),
    ("= 1", "expected a variable name"),
    ("A =\tB", "TAB"),
    ("A = 'open", "unterminated string"),
    ("A = ()", "empty vector"),
])
def test_reader_rejects_bad_data_naming_the_line(data, message):
    text = "KPL/IK\n\\begindata\n" + data + "\n\\begintext\n"
    with pytest.raises(InputError, match=message) as err:
        read_ik_keywords(text, source="bad.ti")
    assert "bad.ti, line 3" in str(err.value) or "bad.ti, line 4" in str(err.value)


# ---------------------------------------------------------------------------- writer
def test_fragment_is_valid_kernel_text():
    text = junocam_ik_keywords(P_V03, sigmas={"p5": 0.5, "K1": 1e-10}, source="unit test")
    lines = text.split("\n")
    assert lines[0] == "KPL/IK"
    assert lines.count("\\begindata") == 1 and lines.count("\\begintext") == 1
    assert lines.index("\\begindata") < lines.index("\\begintext")
    assert "\t" not in text
    assert max(len(s) for s in lines) <= 80
    assert "Source of the calibration: unit test" in text
    kw = read_ik_keywords(text)
    assert all(len(k) <= 32 for k in kw)
    assert set(kw) == {f"INS{i}_{k}" for i in (-61500, -61503) for k in (
        "FOCAL_LENGTH", "PIXEL_SIZE", "DISTORTION_K1", "DISTORTION_K2", "DISTORTION_X")} | {
        "INS-61503_DISTORTION_Y"}
    # sigmas: propagated into the comments only (sigma of FOCAL_LENGTH = 0.5 px * 0.0074 mm)
    assert "FOCAL_LENGTH   +/- 0.0037" in text
    assert "DISTORTION_K1  +/- 1e-10" in text


def test_golden_v03_values():
    ref = golden()
    p = junocam_params_from_ik(ref, filter="RED")
    assert p["p5"] == pytest.approx(1480.5905405405405, rel=1e-14)  # 10.95637 mm / 7.4 um
    assert p["p6"] == 814.21
    assert p["p7"] == pytest.approx(625.02, abs=1e-12)
    kw = read_ik_keywords(junocam_ik_keywords(p, filter="RED"))
    for name, value in ref.items():
        if name.startswith(("INS-61500", "INS-61503")):
            assert kw[name] == pytest.approx(value, rel=1e-13, abs=1e-12), name
    assert kw["INS-61503_FOCAL_LENGTH"] == pytest.approx(10.95637, rel=1e-15)
    assert kw["INS-61503_PIXEL_SIZE"] == 0.0074
    assert "INS-61500_DISTORTION_Y" not in kw


def test_golden_filter_spacing_is_one_shift_of_readout_region():
    # v03: the four filters differ only in DISTORTION_Y; with the readout regions 155,
    # 310 and 467 lines above red's the export reproduces all four values
    ref = golden()
    p = junocam_params_from_ik(ref, filter="RED")
    text = junocam_ik_keywords(p, other_filters={"GREEN": 306 + 155, "BLUE": 306 + 310,
                                                 "METHANE": 306 + 467})
    kw = read_ik_keywords(text)
    for f in ("GREEN", "BLUE", "METHANE"):
        name = f"INS{NAIF_IDS[f]}_DISTORTION_Y"
        assert kw[name] == pytest.approx(ref[name], abs=1e-12)
        assert kw[f"INS{NAIF_IDS[f]}_DISTORTION_K1"] == ref["INS-61503_DISTORTION_K1"]


@pytest.mark.parametrize("fold_tdi", [True, False])
def test_round_trip_random(fold_tdi):
    rng = np.random.default_rng(7)
    config = JunoCamConfig(readout_start_line=461.0, tdi_steps=40)
    for _ in range(20):
        p = dict(p5=rng.uniform(1400, 1600), p6=rng.uniform(800, 830), p7=rng.uniform(400, 700),
                 K1=rng.uniform(-8e-8, -3e-8), K2=rng.uniform(0, 6e-14))
        text = junocam_ik_keywords(p, filter="GREEN", config=config, fold_tdi=fold_tdi,
                                   pixel_size_mm=rng.uniform(0.005, 0.01))
        back = junocam_params_from_ik(read_ik_keywords(text), filter="GREEN", config=config,
                                      fold_tdi=fold_tdi)
        for k in p:
            assert back[k] == pytest.approx(p[k], rel=1e-14, abs=1e-25)


def _naif_recipe(kw: dict, naif: int, v: np.ndarray) -> np.ndarray:
    """The IK's camera model as its text states it: vector in JUNO_JUNOCAM -> framelet x, y."""
    fl = kw[f"INS{naif}_FOCAL_LENGTH"] / kw[f"INS{naif}_PIXEL_SIZE"]
    k1, k2 = kw[f"INS{naif}_DISTORTION_K1"], kw[f"INS{naif}_DISTORTION_K2"]
    cx, cy = kw[f"INS{naif}_DISTORTION_X"], kw[f"INS{naif}_DISTORTION_Y"]
    alpha = v[:, 2] / fl
    cam = v[:, :2] / alpha[:, None]
    r2 = np.sum(cam * cam, axis=-1)
    cam = cam * (1 + k1 * r2 + k2 * r2 * r2)[:, None]
    return cam + np.array([cx, cy])


@pytest.mark.parametrize("fold_tdi", [True, False])
def test_naif_recipe_reproduces_eichstaedt_framelet_positions(fold_tdi):
    """The exported keywords in NAIF's recipe give alignest's swath positions, y flipped."""
    rng = np.random.default_rng(3)
    config = JunoCamConfig()
    params = dict(p1=0.0, p2=0.0, p3=0.0, p4=-0.0778356, p5=1492.5, p6=814.3, p7=487.66,
                  K1=-7.157963248833e-08, K2=5.017409363776e-14)
    # camera-frame directions (subframe 0, B1 = I, p1..p3 = 0: camera frame = J2000)
    # spread over the whole CCD, including far outside the red framelet
    xy = rng.uniform([-0.55, -0.4], [0.55, 0.4], size=(500, 2))
    c = np.concatenate([xy, -np.ones((500, 1))], axis=-1)
    c *= rng.uniform(0.5, 2.0, size=(500, 1))
    swath = junocam_chain(config, subframe=0)(c, parameter_vector(params, config))
    kw = read_ik_keywords(junocam_ik_keywords(params, fold_tdi=fold_tdi))
    v = c * np.array([1.0, -1.0, -1.0])  # JUNO_JUNOCAM = camera frame turned 180 deg about x
    naif = _naif_recipe(kw, -61503, v)
    t = 39.5 if fold_tdi else 0.0
    np.testing.assert_allclose(naif[:, 0], swath[:, 0], atol=1e-9)
    # framelet y: NAIF's origin at the framelet's top edge (CCD line 434), y downward
    np.testing.assert_allclose(naif[:, 1], config.framelet_lines - swath[:, 1] - 39.5 + t,
                               atol=1e-9)


def test_inputs_are_checked():
    with pytest.raises(InputError, match=r"needs \['p5'\]"):
        junocam_ik_keywords({k: v for k, v in P_V03.items() if k != "p5"})
    with pytest.raises(InputError, match="unknown JunoCam parameter"):
        junocam_ik_keywords({**P_V03, "p8_3": 1.0})
    with pytest.raises(InputError, match="Taylor"):
        junocam_ik_keywords(P_V03, config=JunoCamConfig(distortion="taylor"))
    with pytest.raises(InputError, match="unknown JunoCam filter"):
        junocam_ik_keywords(P_V03, filter="UV")
    with pytest.raises(InputError, match="pixel_size_mm"):
        junocam_ik_keywords(P_V03, pixel_size_mm=0.0)
    with pytest.raises(InputError, match="K1 must be finite"):
        junocam_ik_keywords({**P_V03, "K1": float("nan")})
    with pytest.raises(InputError, match="given twice"):
        junocam_ik_keywords(P_V03, other_filters={"red": 306})
    with pytest.raises(InputError, match="INS-61501_PIXEL_SIZE is missing"):
        junocam_params_from_ik(golden(), filter="BLUE")


def test_k2_absent_is_written_as_zero_and_attitude_is_ignored():
    p = {k: v for k, v in P_V03.items() if k != "K2"} | dict(p1=0.1, p2=0.2, p3=0.3, p4=-0.07)
    text = junocam_ik_keywords(p, camera_keywords=False)
    kw = read_ik_keywords(text)
    assert kw["INS-61503_DISTORTION_K2"] == 0.0
    assert "K2 = not estimated" in text
    assert not any(k.startswith("INS-61500") for k in kw)


# ------------------------------------------------------------------------ several swaths
@pytest.mark.parametrize("fold_tdi", [True, False])
def test_swaths_round_trip_with_their_own_readout_regions(fold_tdi):
    rng = np.random.default_rng(11)
    cfgs = {"RED": JunoCamConfig(), "GREEN": JunoCamConfig(readout_start_line=461.0,
                                                           tdi_steps=40),
            "METHANE": JunoCamConfig(readout_start_line=773.0, framelet_lines=120)}
    for _ in range(10):
        p = dict(p5=rng.uniform(1400, 1600), p6=rng.uniform(800, 830),
                 p7=rng.uniform(400, 700), K1=rng.uniform(-8e-8, -3e-8),
                 K2=rng.uniform(0, 6e-14))
        text = junocam_swaths_ik_keywords(
            p, [(f"{f.lower()}.csv", f, c) for f, c in cfgs.items()], fold_tdi=fold_tdi)
        kw = read_ik_keywords(text)
        for f, c in cfgs.items():
            back = junocam_params_from_ik(kw, filter=f, config=c, fold_tdi=fold_tdi)
            for k in p:
                assert back[k] == pytest.approx(p[k], rel=1e-14, abs=1e-25), (f, k)
            # the same block as the single-swath export of that swath
            one = read_ik_keywords(junocam_ik_keywords(p, filter=f, config=c,
                                                       fold_tdi=fold_tdi))
            naif = NAIF_IDS[f]
            assert {k: v for k, v in kw.items() if k.startswith(f"INS{naif}_")} == \
                {k: v for k, v in one.items() if k.startswith(f"INS{naif}_")}
    assert "INS-61500_DISTORTION_Y" not in kw and "INS-61500_FOCAL_LENGTH" in kw


def test_swaths_of_one_filter_and_bad_input():
    red, red2 = ("a.csv", "RED", JunoCamConfig()), ("b.csv", "red", JunoCamConfig())
    text = junocam_swaths_ik_keywords(P_V03, [red, red2, ("c.csv", "BLUE", JunoCamConfig(
        readout_start_line=616.0))], sigmas={"p7": 1.5}, fixed=["K2"])
    assert text.count("INS-61503_DISTORTION_Y") == 1
    assert "RED (INS-61503) is written once for the 2 swaths of that filter" in text
    assert "      a.csv\n      b.csv\n" in text
    assert "K2 = 2.738191004225615e-14 px^-4 (held fixed)" in text
    assert "DISTORTION_Y   +/- 1.5" in text
    assert read_ik_keywords(text)["INS-61503_DISTORTION_Y"] == pytest.approx(-151.52, abs=1e-9)
    # one filter, two readout regions: both star lists named
    with pytest.raises(InputError, match=r"a\.csv and b\.csv are both filter RED but their "
                                         r"readout regions differ \(L = 306, H = 128, w = 80 "
                                         r"against L = 306, H = 128, w = 40\)"):
        junocam_swaths_ik_keywords(P_V03, [red, ("b.csv", "RED", JunoCamConfig(tdi_steps=40))])
    # ... unless the TDI shift is not folded in (then only L and H matter)
    junocam_swaths_ik_keywords(P_V03, [red, ("b.csv", "RED", JunoCamConfig(tdi_steps=40))],
                               fold_tdi=False)
    with pytest.raises(InputError, match=r"b\.csv \(swath 2\): the NAIF JunoCam model has K1"):
        junocam_swaths_ik_keywords(P_V03, [red, ("b.csv", "GREEN",
                                                 JunoCamConfig(distortion="taylor"))])
    with pytest.raises(InputError, match="unknown JunoCam filter 'ORANGE'"):
        junocam_swaths_ik_keywords(P_V03, [("a.csv", "ORANGE", JunoCamConfig())])
    with pytest.raises(InputError, match="at least one swath"):
        junocam_swaths_ik_keywords(P_V03, [])
    with pytest.raises(InputError, match=r"swath 1: expected \(label, filter, config\)"):
        junocam_swaths_ik_keywords(P_V03, ["RED"])
    with pytest.raises(InputError, match="JunoCam IK export needs"):
        junocam_swaths_ik_keywords({"p5": 1.0}, [red])
    # a non-ASCII file name stays within the ASCII kernel text
    text = junocam_swaths_ik_keywords(P_V03, [("r\u00f6t.csv", "RED", JunoCamConfig())])
    text.encode("ascii")
