"""The junocam scenario kind: scenario validation, the engine against solve_schur, and
the shipped scenario's Monte Carlo against its predicted standard deviations."""

import json
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration.junocam_multiswath import SwathData, multiswath_problem
from alignest.errors import InputError, InsufficientDataError, UnobservableError
from alignest.estimation.schur import solve_schur
from alignest.instruments.junocam_swaths import multiswath_layout
from alignest.simulation.junocam import JunoCamEngine, JunoCamKind
from alignest.simulation.montecarlo import run_scenario
from alignest.simulation.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "scenarios" / "junocam_single_vs_multi_swath.toml"

BASE = """
[scenario]
name = "jc"
kind = "junocam"
experiments = 4
seed = 5

[swaths]
filters = ["red", "blue"]

[stars]
epoch = "2014-02-07"
mag_limit = 3.5
noise_px = 0.5

[frames]
count = 2
attitude = "estimated"

[[method]]
name = "joint"
estimator = "batch"

[[method]]
name = "kalman"
estimator = "kalman"

[[method]]
name = "alone"
estimator = "simultaneous"
constraints = {fixed = {K2 = 2.7381910042256151e-14, p6 = 814.21}}
"""


def test_scenario_tables_and_names():
    sc = parse_scenario(BASE, "jc.toml")
    kind = JunoCamKind()
    names = kind.parameter_names(sc)
    assert names[:5] == ("p5", "p6", "p7", "K1", "K2") and names[5:9] == (
        "p1_s1", "p2_s1", "p3_s1", "p4_s1") and len(names) == 13
    assert kind.parameter_units(sc)["p4_s2"] == "rad/subframe"
    assert sc.methods[0].constraints == "default"  # the kind's default parameter set
    plans = kind.plans(sc)
    assert [len(p.free_g) for p in plans] == [4, 4, 3]
    assert kind.truth_values(sc)["p3_s2"] == 0.0
    assert [c.readout_start_line for c in sc.sensor.configs] == [306.0, 616.0]


@pytest.mark.parametrize("edit, message", [
    (("count = 2", "count = 3"), "count = 3 but \\[swaths\\] describes 2"),
    (('filters = ["red", "blue"]', 'filters = ["red", "cyan"]'), "'cyan' is not a filter"),
    (('filters = ["red", "blue"]', ""), "filters or readout_start_line"),
    (('estimator = "batch"', 'estimator = "alternating"'), "'alternating' has no meaning"),
    (('name = "joint"\nestimator = "batch"', 'name = "joint"\nestimator = "batch"\n'
      'constraints = "shuster-lopes"'), "unknown parameter set 'shuster-lopes'"),
    (("p6 = 814.21", "q6 = 814.21"), "unknown parameter 'q6'"),
    (('epoch = "2014-02-07"', ""), "\\[stars\\] epoch is required"),
    (("noise_px = 0.5", "noise_px = -1"), "noise_px must be > 0"),
    (("noise_px = 0.5", "noise_px = 0.5\ncolour = 1"), "\\[stars\\] unknown key 'colour'"),
    (("[frames]", '[[output.figure]]\nfile = "f"\nquantities = ["p9"]\n[frames]'),
     "unknown parameter 'p9'"),
])
def test_scenario_errors_name_file_table_and_key(edit, message):
    text = BASE.replace(*edit)
    with pytest.raises(InputError, match=message):
        parse_scenario(text, "jc.toml")


def test_too_few_stars_names_the_swath():
    sc = parse_scenario(BASE.replace("mag_limit = 3.5", "mag_limit = 0.0"), "jc.toml")
    with pytest.raises(InsufficientDataError, match="jc.toml: swath 1 .*readout line 306.* "
                                                    "at least 10"):
        JunoCamKind().engine(sc)


def test_engine_batch_equals_solve_schur_for_one_experiment():
    sc = parse_scenario(BASE, "jc.toml")
    eng = JunoCamKind().engine(sc)
    streams = [np.random.SeedSequence(sc.seed, spawn_key=(i,)) for i in range(3)]
    res = eng.run(streams)
    data = eng.simulate(streams)
    e = 1  # the second experiment, through the general problem and solve_schur
    swaths = [SwathData(sc.sensor.configs[k], d.B1[0, 0], d.v[0], d.z[e], d.s[0],
                        1.0 / d.w[0]) for k, d in enumerate(data)]
    truth = JunoCamKind().truth_values(sc)
    start = {n: truth[n] for n in ("p5", "p6", "p7", "K1", "K2")}
    start["p4"] = truth["p4_s1"]
    lay = multiswath_layout(start, 2, fixed={"K2": truth["K2"]})
    ref = solve_schur(multiswath_problem(swaths, lay), step_tolerance=1e-12,
                      cost_tolerance=1e-15)
    est = res.estimates[0, e, 1]  # method "joint" after swath 2
    names = eng.names
    sig = np.sqrt(np.diag(ref.covariance))
    for i, n in enumerate(("p5", "p6", "p7", "K1")):
        assert abs(est[names.index(n)] - ref.values[n]) < 1e-6 * sig[i], n
    fsig = np.sqrt(np.einsum("kii->ki", ref.frame_covariance))
    for k in range(2):
        for j, n in enumerate(("p1", "p2", "p3", "p4")):
            got = est[names.index(f"{n}_s{k + 1}")]
            assert abs(got - ref.frame_values[k, j]) < 1e-6 * fsig[k, j], (n, k)
    # predicted covariance of the batch after swath 2: the Schur covariance at the truth
    cov = res.covariance_sum[0, 1] / len(streams)
    idx = [names.index(n) for n in ("p5", "p6", "p7", "K1")]
    np.testing.assert_allclose(np.sqrt(np.diag(cov)[idx]), sig, rtol=0.02)
    # the fixed parameter of method "alone" reports its value
    assert np.all(res.estimates[2, :, :, names.index("p6")] == 814.21)
    assert res.not_converged.sum() == 0


@pytest.mark.slow
def test_shipped_scenario_200_experiments_std_within_15_percent(tmp_path):
    """Acceptance: the shipped scenario at 200 experiments (its default), summary and
    figures, every Monte Carlo std within 15 % of the predicted std."""
    sc = load_scenario(SHIPPED).with_overrides(experiments=200)
    out = run_scenario(sc, tmp_path / "run", quiet=True)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary == out.summary and summary["experiments"] == 200
    worst = 0.0
    for m, r in summary["methods"].items():
        for q, std in r["std"].items():
            std, pred = np.asarray(std), np.asarray(r["predicted_std"][q])
            ok = pred > 0
            # fixed (or not yet used) parameters: no spread (but for rounding), no prediction
            assert np.all(std[~ok] <= 1e-9 * np.abs(np.asarray(r["mean"][q]))[~ok]), (m, q)
            ratio = std[ok] / pred[ok]
            worst = max(worst, float(np.max(np.abs(ratio - 1.0))) if ok.any() else 0.0)
            assert np.all(np.abs(ratio - 1.0) < 0.15), (m, q, ratio)
    print(f"largest |MC std / predicted std - 1| = {worst:.3f}")
    joint = summary["methods"]["joint (batch)"]
    p7 = joint["predicted_std"]["p7"]
    assert p7[0] / p7[2] > 3.0  # one red swath vs red + green + blue
    assert summary["truth"]["p7"] == pytest.approx(625.02)
    bias = np.asarray(summary["methods"]["joint, p7 fixed at 600"]["mean"]["p3_s1"])
    assert np.all(bias > 0.01)  # p7 held 25 px off: the red swath's p3 absorbs it
    for f in ("junocam_p7", "junocam_p7_bias", "junocam_p5_bias"):
        assert (tmp_path / "run" / f"{f}.png").stat().st_size > 1000
        assert (tmp_path / "run" / f"{f}.pdf").exists()


def test_random_attitudes_pad_and_predict():
    """One random attitude per experiment (star sets of different sizes, padded with
    zero weights): finite estimates near the truth, per-experiment predictions."""
    text = BASE.replace('filters = ["red", "blue"]', 'filters = ["red", "blue"]\n'
                        'attitude = "random"').replace("mag_limit = 3.5", "mag_limit = 4.0")
    sc = parse_scenario(text, "jc.toml")
    assert sc.sensor.R0s is None
    eng = JunoCamKind().engine(sc)
    streams = [np.random.SeedSequence(7, spawn_key=(i,)) for i in range(4)]
    data = eng.simulate(streams)
    w = data[0].w
    assert w.shape[0] == 4 and len({int(np.count_nonzero(row)) for row in w}) > 1
    res = eng.run(streams)
    assert np.all(np.isfinite(res.estimates)) and res.not_converged.sum() == 0
    names = eng.names
    sig = np.sqrt(np.diag(res.covariance_sum[0, 1]) / 4)
    i = names.index("p7")
    assert np.all(np.abs(res.estimates[0, :, 1, i] - 625.02) < 5 * sig[i])
    again = eng.run(streams)  # the same streams, the same experiments
    np.testing.assert_array_equal(again.estimates, res.estimates)


@pytest.mark.pool
def test_serial_and_two_workers_give_identical_results(tmp_path):
    sc = parse_scenario(BASE, "jc.toml").with_overrides(experiments=12)
    a = run_scenario(sc, tmp_path / "a", quiet=True, chunk_size=5)
    b = run_scenario(sc, tmp_path / "b", quiet=True, chunk_size=5, workers=2)
    assert a.summary == b.summary
    assert set(a.summary) >= {"truth", "units", "methods"}
    with np.load(tmp_path / "a" / "estimates.npz") as ea, \
            np.load(tmp_path / "b" / "estimates.npz") as eb:
        for key in ea.files:
            np.testing.assert_array_equal(ea[key], eb[key])


def _same_chunk(a, b, E):
    """Two engines' ChunkEstimates agree: estimates to 1e-9 of each parameter's predicted
    sigma, covariance sums to 1e-9 relative, the same iteration counts."""
    sd = np.sqrt(np.einsum("mkii->mki", b.covariance_sum) / E)[:, None]
    ok = sd > 0
    assert np.all(np.abs(a.estimates - b.estimates)[np.broadcast_to(ok, a.estimates.shape)]
                  <= 1e-9 * np.broadcast_to(sd, a.estimates.shape)[np.broadcast_to(
                      ok, a.estimates.shape)])
    assert np.all(np.abs(a.estimates - b.estimates)[~np.broadcast_to(ok, a.estimates.shape)]
                  <= 1e-12 * np.abs(b.estimates)[~np.broadcast_to(ok, a.estimates.shape)])
    d = np.sqrt(np.einsum("mkii->mki", b.covariance_sum))
    d = np.where(d > 0, d, 1.0)
    np.testing.assert_array_less(np.abs(a.covariance_sum - b.covariance_sum)
                                 / (d[..., :, None] * d[..., None, :]), 1e-9)
    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_array_equal(a.not_converged, b.not_converged)


@pytest.mark.parametrize("attitude", ["paper", "random"])
def test_compiled_engine_equals_the_numpy_engine(attitude):
    """The compiled update (gauss_newton_fit, normal_stack) against the NumPy reference
    path (swath_pixels and Jacobian products), every method, fixed and random geometry."""
    text = BASE if attitude == "paper" else BASE.replace(
        'filters = ["red", "blue"]', 'filters = ["red", "blue"]\nattitude = "random"').replace(
        "mag_limit = 3.5", "mag_limit = 4.0")
    sc = parse_scenario(text, "jc.toml")
    kind = JunoCamKind()
    fast = JunoCamEngine(sc, kind.plans(sc))
    ref = JunoCamEngine(sc, kind.plans(sc), compiled=False)
    assert fast.compiled and not ref.compiled and kind.engine(sc).compiled
    streams = [np.random.SeedSequence(11, spawn_key=(i,)) for i in range(6)]
    _same_chunk(fast.run(streams), ref.run(streams), 6)


def test_compiled_update_errors_name_the_method():
    sc = parse_scenario(BASE, "jc.toml")
    eng = JunoCamKind().engine(sc)
    streams = [np.random.SeedSequence(1, spawn_key=(i,)) for i in range(2)]
    data = eng.simulate(streams)
    for d in data:
        d.w[:] = 0.0  # no information at all
    plan = eng.plans[0]
    g = np.broadcast_to(eng.truth[0, plan.free_g], (2, plan.ng)).copy()
    f = np.broadcast_to(eng.truth[:, plan.free_f], (2, eng.K, plan.nf)).copy()
    with pytest.raises(UnobservableError, match="method 'joint' after swath 1: a free "
                                                "parameter has no information"):
        eng._solve(plan, g, f, [0], data, label=" after swath 1", packed=eng._pack(data))
    data = eng.simulate(streams)
    data[0].v[...] *= -1.0  # every star behind the camera
    with pytest.raises(InputError, match="moved behind the camera"):
        eng._solve(plan, g, f, [0], data, packed=eng._pack(data))
