"""Scenario files: TOML -> validated dataclasses, errors naming file, table and key."""

from pathlib import Path

import pytest

from alignest.errors import InputError
from alignest.simulation.scenario import load_scenario, parse_quantity, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "shuster_lopes_1994.toml"

MINIMAL = """
[scenario]
name = "tiny"
experiments = 4

[sensor]
fov_deg = 20.0
stars_per_frame = 20
noise_deg = 1.0
distortion_order = 2

[frames]
count = 3

[[method]]
name = "M"
estimator = "simultaneous"
constraints = "shuster-lopes"
"""


def test_paper_scenario_matches_the_paper():
    sc = load_scenario(PAPER)
    assert sc.name == "shuster-lopes-1994" and sc.kind == "focal-plane"
    assert sc.experiments == 2000 and sc.frames == 16 and sc.attitude == "known"  # paper: 10
    s = sc.sensor
    assert (s.fov_deg, s.stars_per_frame, s.noise_deg, s.distortion_order) == (20.0, 50, 1.0, 2)
    assert s.star_distribution == "uniform-angle"
    assert sc.truth.theta_deg == (0.0, 0.0, 0.0) and sc.truth.distortion == ()
    got = [(m.name, m.estimator, m.constraints) for m in sc.methods]
    assert got == [("Method 1", "alternating", "full"),
                   ("Method 2", "alternating", "shuster-lopes"),
                   ("Method 3", "simultaneous", "shuster-lopes")]
    assert sc.methods[0].schedule == (("theta",), ("distortion",))
    assert "b00+theta1" in sc.output.quantities
    assert len(sc.output.figures) == 5


def test_defaults():
    sc = parse_scenario(MINIMAL, "tiny.toml")
    assert sc.kind == "focal-plane" and sc.seed == 0 and sc.attitude == "known"
    assert sc.sensor.star_distribution == "uniform-angle"
    assert sc.solver.tolerance == 1e-10
    assert sc.solver.model == "exact"


def test_solver_model():
    sc = parse_scenario(MINIMAL + '\n[solver]\nmodel = "linearised"\n', "tiny.toml")
    assert sc.solver.model == "linearised"
    with pytest.raises(InputError, match=r"tiny.toml: \[solver\] model must be one of "
                                         r"\['exact', 'linearised'\], got 'linear'"):
        parse_scenario(MINIMAL + '\n[solver]\nmodel = "linear"\n', "tiny.toml")


@pytest.mark.parametrize("old,new,message", [
    ("fov_deg = 20.0", "fov_deg = 'abc'",
     "x.toml: [sensor] fov_deg must be a number, got 'abc'"),
    ("stars_per_frame = 20", "stars_per_frame = 2.5",
     "x.toml: [sensor] stars_per_frame must be an integer, got 2.5"),
    ("noise_deg = 1.0", "noise_deg = 1.0\ncolour = 'red'",
     "x.toml: [sensor] unknown key 'colour'"),
    ("count = 3", "count = 3\nattitude = 'wobbly'",
     "x.toml: [frames] attitude must be one of ['known', 'estimated'], got 'wobbly'"),
    ('estimator = "simultaneous"', 'estimator = "guess"',
     "x.toml: [[method]] #1 estimator must be one of"),
    ('constraints = "shuster-lopes"', 'constraints = "nonsense"',
     "x.toml: [[method]] 'M' constraints: unknown constraint set 'nonsense'"),
    ('estimator = "simultaneous"', 'estimator = "simultaneous"\nschedule = [["theta"]]',
     "x.toml: [[method]] #1 schedule applies only to estimator 'alternating'"),
    ("experiments = 4", "experiments = 4\nkind = 'telescope'",
     "x.toml: [scenario] kind unknown scenario kind 'telescope'"),
    ("experiments = 4", "experiments = 1", "x.toml: [scenario] experiments must be >= 2"),
    ("[frames]", "[truth.distortion]\nq77 = 1.0\n\n[frames]",
     "x.toml: [truth.distortion] unknown key 'q77'"),
    ("[frames]", "[output]\nquantities = ['b00+zeta']\n\n[frames]",
     "x.toml: [output] quantity 'b00+zeta': unknown parameter 'zeta'"),
    ("[frames]", "[output]\nquantities = ['b00 theta1']\n\n[frames]",
     "x.toml: [output] quantities entry 'b00 theta1'"),
])
def test_errors_name_file_table_and_key(old, new, message):
    text = MINIMAL.replace(old, new, 1)
    assert text != MINIMAL
    with pytest.raises(InputError) as exc:
        parse_scenario(text, "x.toml")
    assert str(exc.value).startswith(message), str(exc.value)


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(InputError, match=r"x.toml: invalid TOML"):
        parse_scenario("[scenario\n", "x.toml")
    with pytest.raises(InputError, match="scenario file not found"):
        load_scenario(tmp_path / "nope.toml")


def test_schedule_names_must_be_free_parameters():
    text = MINIMAL.replace('estimator = "simultaneous"',
                           'estimator = "alternating"\nschedule = [["theta"], ["b10"]]')
    with pytest.raises(InputError, match="'b10', which the method's constraint set keeps tied"):
        parse_scenario(text, "x.toml")
    text = MINIMAL.replace('estimator = "simultaneous"',
                           'estimator = "alternating"\nschedule = [["theta1"], ["a10", "a01"]]')
    sc = parse_scenario(text, "x.toml")
    assert sc.methods[0].schedule == (("theta1",), ("a10", "a01"))


def test_user_constraint_set_inline():
    text = MINIMAL.replace('constraints = "shuster-lopes"',
                           'constraints = {fixed = {a00 = 0.0, b00 = 0.0}, '
                           'ties = {b10 = {a01 = 1.0}}}')
    sc = parse_scenario(text, "x.toml")
    assert sc.methods[0].constraints["fixed"] == {"a00": 0.0, "b00": 0.0}


def test_duplicate_method_names():
    text = MINIMAL + '\n[[method]]\nname = "M"\nestimator = "batch"\n'
    with pytest.raises(InputError, match="name 'M' is used twice"):
        parse_scenario(text, "x.toml")


def test_overrides():
    sc = parse_scenario(MINIMAL).with_overrides(experiments=100, seed=7)
    assert (sc.experiments, sc.seed) == (100, 7)
    with pytest.raises(InputError, match="--experiments"):
        parse_scenario(MINIMAL).with_overrides(experiments=1)


def test_parse_quantity():
    assert parse_quantity("b00+theta1") == {"b00": 1.0, "theta1": 1.0}
    assert parse_quantity("a01 - b10") == {"a01": 1.0, "b10": -1.0}
    assert parse_quantity("-2*a20+0.5*b02") == {"a20": -2.0, "b02": 0.5}
    for bad in ("", "b00++", "3", "b00 theta1"):
        with pytest.raises(InputError):
            parse_quantity(bad)
