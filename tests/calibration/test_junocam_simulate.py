"""simulate-swath: configuration, files, determinism and the calibrate round trip."""

import json

import numpy as np
import pytest

from alignest.calibration.junocam_simulate import parse_swath_config, simulate_swath
from alignest.cli import main
from alignest.errors import InputError
from alignest.simulation.junocam_sky import (
    attitude_from_spin_axis,
    paper_attitude,
    random_attitude,
)
from alignest.stars.starlist import read_starlist

CONFIG = """
[camera]
filter = "green"

[truth]
p7 = 610.0

[attitude]
spin_axis_radec_deg = [73.1, 29.1]
phase_deg = 40.0

[observation]
epoch = "2016-08-27"

[stars]
mag_limit = 3.8
unidentified_fraction = 0.1

[noise]
sigma_px = 0.4
seed = 9
"""


def test_configuration_and_simulation():
    sim = parse_swath_config(CONFIG, "c.toml")
    assert sim.config.readout_start_line == 461.0 and sim.truth["p7"] == 610.0
    assert sim.truth["p5"] == pytest.approx(1480.5905405)
    assert sim.initial["K2"] == sim.truth["K2"]  # held at the truth by default
    R0 = sim.R0
    np.testing.assert_allclose(R0 @ R0.T, np.eye(3), atol=1e-12)
    a = R0[0]  # the spin axis
    ra, dec = np.degrees(np.arctan2(a[1], a[0])), np.degrees(np.arcsin(a[2]))
    assert (ra, dec) == pytest.approx((73.1, 29.1))
    one, two = simulate_swath(sim), simulate_swath(sim)
    np.testing.assert_array_equal(one.starlist.xy, two.starlist.xy)  # same seed, same list
    sl, truth = one.starlist, one.truth
    assert truth["n_blips"] == len(sl) > 30 and 0 < truth["n_unidentified"] < len(sl) / 4
    assert np.all(sl.sigma == 0.4)
    err = sl.xy - np.array(truth["true_xy"])
    assert 0.3 < np.std(err) < 0.5
    assert np.all(np.floor(np.array(truth["true_xy"])[:, 1] / 128) == truth["subframe"])
    # duplicate blips in the framelet overlaps, noted
    dup = [n for n in sl.note if n == "overlap"]
    assert len(dup) >= 2
    nodup = simulate_swath(parse_swath_config(
        CONFIG.replace("mag_limit = 3.8", "mag_limit = 3.8\nduplicates = false"), "c.toml"))
    assert len(nodup.starlist) == len(sl) - len(dup) // 2


def test_attitudes():
    R = attitude_from_spin_axis(10.0, 89.9999999, 0.0)  # near the pole
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert np.linalg.det(paper_attitude()) == pytest.approx(1.0)
    Q = random_attitude(np.random.default_rng(1))
    np.testing.assert_allclose(Q @ Q.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("edit, message", [
    (('filter = "green"', 'filter = "cyan"'), "\\[camera\\] filter must be one of"),
    (('filter = "green"', 'filter = "green"\nreadout_start_line = 5'), "alternatives"),
    (("p7 = 610.0", "p9 = 610.0"), "\\[truth\\] unknown key 'p9'"),
    (("p7 = 610.0", "p5 = -3.0"), "p5 must be > 0"),
    (('epoch = "2016-08-27"', ""), "\\[observation\\] epoch is required"),
    (('epoch = "2016-08-27"', 'epoch = "next week"'), "epoch is not a date"),
    (("sigma_px = 0.4", "sigma_px = 0.0"), "write_sigma needs sigma_px > 0"),
    (("seed = 9", "seed = -1"), "seed must be >= 0"),
    (("spin_axis_radec_deg = [73.1, 29.1]", "spin_axis_radec_deg = [73.1]"),
     "list of 2 finite numbers"),
    (("spin_axis_radec_deg = [73.1, 29.1]", "R0 = [[1, 0, 0], [0, 1, 0], [0, 0, 2]]"),
     "R0 must be a rotation"),
    (("[noise]", "[noisy]"), "unknown key 'noisy'"),
])
def test_configuration_errors_name_file_table_and_key(edit, message):
    with pytest.raises(InputError, match=message):
        parse_swath_config(CONFIG.replace(*edit), "c.toml")


def test_empty_swath_is_an_error():
    sim = parse_swath_config(CONFIG.replace("mag_limit = 3.8", "mag_limit = -5"), "c.toml")
    with pytest.raises(InputError, match="c.toml: no catalog star brighter than magnitude -5"):
        simulate_swath(sim)


@pytest.mark.slow
def test_round_trip_through_the_command_line(tmp_path, capsys):
    """simulate-swath, then `alignest calibrate STARLIST.csv --model junocam`: the truth
    within 4 sigma (the unidentified blips identified on the way)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "sim" / "green.csv"
    assert main(["simulate-swath", str(cfg), "--out", str(out)]) == 0
    assert "blips of" in capsys.readouterr().out
    truth = json.loads((tmp_path / "sim" / "green.truth.json").read_text())
    assert (tmp_path / "sim" / "green.toml").exists()
    assert main(["calibrate", str(out), "--model", "junocam", "--out", str(tmp_path / "cal"),
                 "--json"]) == 0
    cal = json.loads(capsys.readouterr().out)
    for n in ("p4", "p5", "p6", "p7", "K1"):
        par = cal["parameters"][n]
        assert abs(par["value"] - truth["parameters"][n]) < 4 * par["sigma"], n
    d = np.array(cal["R0"]) @ np.array(truth["R0"]).T
    angle = np.arccos(np.clip((np.trace(d) - 1) / 2, -1, 1))
    assert angle < 4 * cal["parameters"]["p3"]["sigma"]
    assert cal["n_used"] == len(read_starlist(out))  # every blip used, identified ones too
    # --seed overrides, bad --out
    assert main(["simulate-swath", str(cfg), "--out", str(tmp_path / "b.csv"),
                 "--seed", "2"]) == 0
    assert main(["simulate-swath", str(cfg), "--out", str(tmp_path / "b.txt")]) == 2
    assert "must be a .csv file" in capsys.readouterr().err
    assert main(["simulate-swath", str(tmp_path / "missing.toml"), "--out",
                 str(tmp_path / "m.csv")]) == 2
    assert "configuration file not found" in capsys.readouterr().err


@pytest.mark.parametrize("value, message", [
    ("[30.0, 0.0]", "three numbers"),
    ('[30.0, 0.0, "x"]', "three numbers"),
    ("[3e5, 0.0, 0.0]", "not slower than light"),
])
def test_velocity_errors_name_file_and_key(value, message):
    text = CONFIG.replace('epoch = "2016-08-27"', f'epoch = "2016-08-27"\nvelocity_km_s = {value}')
    with pytest.raises(InputError, match=rf"c.toml: \[observation\] velocity_km_s.*{message}"):
        parse_swath_config(text, "c.toml")


def test_aberration_round_trip_needs_the_velocity(tmp_path, capsys):
    """A swath simulated with stellar aberration (a large velocity, so that the
    differential aberration over the field, ~0.5 beta, is tens of px) calibrates to the
    truth when the settings carry the velocity, and fails to fit without it."""
    vel = [3000.0, -2000.0, 1500.0]            # km/s: beta ~ 0.013, 0.7 deg of aberration
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.replace('epoch = "2016-08-27"',
                                  f'epoch = "2016-08-27"\nvelocity_km_s = {vel}')
                   .replace("unidentified_fraction = 0.1", "unidentified_fraction = 0.0"))
    out = tmp_path / "sim" / "green.csv"
    assert main(["simulate-swath", str(cfg), "--out", str(out)]) == 0
    capsys.readouterr()
    truth = json.loads((tmp_path / "sim" / "green.truth.json").read_text())
    assert truth["velocity_km_s"] == vel
    settings = (tmp_path / "sim" / "green.toml").read_text()
    assert "velocity_km_s = [3000.0, -2000.0, 1500.0]" in settings
    assert main(["calibrate", str(out), "--model", "junocam", "--out", str(tmp_path / "cal"),
                 "--json", "--no-reject"]) == 0
    cal = json.loads(capsys.readouterr().out)
    for n in ("p4", "p5", "p6", "p7", "K1"):
        par = cal["parameters"][n]
        assert abs(par["value"] - truth["parameters"][n]) < 4 * par["sigma"], n
    assert cal["rms_px"] < 0.8          # the blips' noise is 0.4 px per axis
    assert "stellar aberration for v = (3000, -2000, 1500) km/s" in \
        (tmp_path / "cal" / "report.txt").read_text()
    # the same star list with the velocity removed from its settings: the model lacks
    # the aberration, the attitude and intrinsics cannot absorb it
    (tmp_path / "sim" / "green.toml").write_text(
        "\n".join(ln for ln in settings.splitlines() if not ln.startswith("velocity_km_s")))
    assert main(["calibrate", str(out), "--model", "junocam", "--out", str(tmp_path / "cal2"),
                 "--json", "--no-reject"]) == 0
    bad = json.loads(capsys.readouterr().out)
    assert bad["rms_px"] > 3 * cal["rms_px"]


@pytest.mark.slow
def test_aberration_in_a_joint_calibration_of_two_swaths(tmp_path, capsys):
    """Each swath's settings carry its own velocity into the joint fit."""
    paths = []
    for name, filt, seed, vel in (("red", "red", 3, [2500.0, 1000.0, -500.0]),
                                  ("blue", "blue", 4, [-1500.0, 2500.0, 800.0])):
        cfg = tmp_path / f"{name}.toml"
        cfg.write_text(CONFIG.replace('filter = "green"', f'filter = "{filt}"')
                       .replace('epoch = "2016-08-27"',
                                f'epoch = "2016-08-27"\nvelocity_km_s = {vel}')
                       .replace("unidentified_fraction = 0.1", "unidentified_fraction = 0.0")
                       .replace("seed = 9", f"seed = {seed}"))
        out = tmp_path / "sim" / f"{name}.csv"
        assert main(["simulate-swath", str(cfg), "--out", str(out)]) == 0
        paths.append(str(out))
    capsys.readouterr()
    truth = json.loads((tmp_path / "sim" / "red.truth.json").read_text())
    assert main(["calibrate", *paths, "--model", "junocam", "--out", str(tmp_path / "j"),
                 "--json", "--no-reject"]) == 0
    cal = json.loads(capsys.readouterr().out)
    assert cal["rms_px"] < 0.8
    for n in ("p5", "p6", "p7", "K1"):
        par = cal["parameters"][n]
        assert abs(par["value"] - truth["parameters"][n]) < 4 * par["sigma"], n
    for sw, name in zip(cal["swaths"], ("red", "blue"), strict=True):
        t = json.loads((tmp_path / "sim" / f"{name}.truth.json").read_text())
        p4 = sw["parameters"]["p4"]
        assert abs(p4["value"] - t["parameters"]["p4"]) < 4 * p4["sigma"], name
    report = (tmp_path / "j" / "report.txt").read_text()
    assert "stellar aberration for v = (2500, 1000, -500) km/s" in report
    assert "stellar aberration for v = (-1500, 2500, 800) km/s" in report
    # control: the red swath's settings without its velocity spoil the joint fit
    red_toml = tmp_path / "sim" / "red.toml"
    red_toml.write_text("\n".join(ln for ln in red_toml.read_text().splitlines()
                                   if not ln.startswith("velocity_km_s")))
    assert main(["calibrate", *paths, "--model", "junocam", "--out", str(tmp_path / "j2"),
                 "--json", "--no-reject"]) == 0
    assert json.loads(capsys.readouterr().out)["rms_px"] > 3 * cal["rms_px"]
