"""The JunoCam settings TOML file."""

from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam_settings import (
    DEFAULT_INITIAL,
    load_settings,
    settings_beside,
)
from alignest.errors import InputError
from alignest.stars.catalog import julian_year

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "junocam"


def test_shipped_settings():
    st = load_settings(SCENARIO / "JNCE_2014038_00R117_V01.toml")
    c = st.config
    assert (c.readout_start_line, c.framelet_lines, c.subframes, c.tdi_steps, c.width_px) == \
        (306, 128, 40, 80, 1648)
    assert st.epoch == pytest.approx(julian_year("2014-02-07"))
    assert set(st.initial) == {"p4", "p5", "p6", "p7", "K1", "K2"}
    assert st.initial["K1"] == -3.839251e-8 and st.initial["p7"] == 600.0
    assert st.seam_margin_px == 4.0
    b1 = st.replica.B1
    assert b1.shape == (3, 3) and st.replica.discard_note == "paper-discarded"
    cols = b1 / np.linalg.norm(b1, axis=0)
    assert np.degrees(np.arccos(cols[:, 1] @ cols[:, 2])) == pytest.approx(90.7589, abs=1e-3)
    assert settings_beside(SCENARIO / "JNCE_2014038_00R117_V01.csv") == \
        SCENARIO / "JNCE_2014038_00R117_V01.toml"


def test_defaults_without_a_file(tmp_path):
    st = load_settings(None)
    assert st.epoch is None and st.replica is None and st.initial == DEFAULT_INITIAL
    assert settings_beside(tmp_path / "x.csv") is None


@pytest.mark.parametrize("text, message", [
    ("[camera]\nframelets = 128\n", "unknown key 'framelets' in \\[camera\\]"),
    ("[cam]\n", "unknown section \\[cam\\]"),
    ("[camera]\nsubframes = 0\n", "\\[camera\\] subframes must be > 0"),
    ("[camera]\ntdi_steps = 80.5\n", "tdi_steps must be an integer"),
    ("[initial]\np5 = nan\n", "\\[initial\\] p5 must be finite"),
    ("[initial]\np5 = 0\n", "p5 must be non-zero"),
    ("[initial]\nK1 = 'x'\n", "\\[initial\\] K1 must be a number"),
    ("[observation]\nepoch = 'yesterday'\n", "\\[observation\\] epoch: cannot read epoch"),
    ("[observation]\nvelocity_km_s = [1.0, 2.0]\n",
     "\\[observation\\] velocity_km_s must be three numbers"),
    ("[observation]\nvelocity_km_s = [1.0, 2.0, nan]\n",
     "\\[observation\\] velocity_km_s must be finite"),
    ("[observation]\nvelocity_km_s = [0.0, 3.1e5, 0.0]\n", "not slower than light"),
    ("[replica]\ndiscard_note = 'x'\n", "\\[replica\\] needs B1"),
    ("[replica]\nB1 = [[1, 0], [0, 1]]\n", "finite 3x3"),
    ("[assignment]\nseam_margin_px = 64\n", "below half a framelet"),
    ("[camera\n", "not a valid TOML file"),
])
def test_errors_name_the_file_and_key(tmp_path, text, message):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(InputError, match=message) as exc:
        load_settings(p)
    assert str(p) in str(exc.value)


def test_velocity_is_read(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[observation]\nepoch = 2014.1\nvelocity_km_s = [10, -20.5, 30]\n")
    assert load_settings(p).velocity_km_s == (10.0, -20.5, 30.0)
    p.write_text("[observation]\nepoch = 2014.1\n")
    assert load_settings(p).velocity_km_s is None


def test_toml_dates_and_julian_years(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[observation]\nepoch = 2014-02-07\n")
    assert load_settings(p).epoch == pytest.approx(julian_year("2014-02-07"))
    p.write_text("[observation]\nepoch = 2014.1\n")
    assert load_settings(p).epoch == 2014.1
