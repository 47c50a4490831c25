"""Issue 4's acceptance figures, measured on 2000 experiments of the paper scenario.

These reproduce Shuster & Lopes (1994), Figures 1-5: Method 1 (alternate
estimation of the alignment and the redundant 'full' distortion set) random-walks,
Methods 2 and 3 do not, and the Monte Carlo agrees with the linear covariance
propagation. Beyond the paper: at order 3 the 'orthogonal' set stops the walk
that 'shuster-lopes' still lets theta3 make.
"""

import numpy as np
import pytest

pytestmark = [pytest.mark.slow, pytest.mark.pool]


def std(run, method, q):
    return np.asarray(run.summary["methods"][method]["std"][q])


def pred(run, method, q):
    return np.asarray(run.summary["methods"][method]["predicted_std"][q])


def test_method1_random_walks(paper_2000):
    t1 = {m: std(paper_2000, m, "theta1") for m in ("Method 1", "Method 2", "Method 3")}
    assert t1["Method 1"][15] >= 1.9 * t1["Method 3"][15]
    assert t1["Method 1"][15] >= 3.5 * t1["Method 1"][0]
    for q in ("theta2", "theta3"):  # Figures 2 and 3: the same phenomenon
        assert std(paper_2000, "Method 1", q)[15] >= 1.9 * std(paper_2000, "Method 3", q)[15]


def test_figure5_b00_walks_but_b00_plus_theta1_does_not(paper_2000):
    b00 = std(paper_2000, "Method 1", "b00")
    s = std(paper_2000, "Method 1", "b00+theta1")
    assert b00[15] >= 1.9 * b00[1]
    assert abs(s[15] / s[1] - 1.0) <= 0.10


def test_methods_2_and_3_barely_differ(paper_2000):
    r = std(paper_2000, "Method 2", "theta1")[15] / std(paper_2000, "Method 3", "theta1")[15]
    assert 1.00 <= r <= 1.10


SPREAD = ("With the exact model Figure 4's spread of the a10 std over the three methods "
          "reaches 6.5 % at frame 15 (Method 1 28.33e-3, holding its frame-14 estimate, "
          "against Method 3's 26.61e-3 from frame 15), not 5 %: about 3 % is Method 1's "
          "genuine excess (theta walked by degrees, so its distortion steps fit the "
          "polynomial at shifted points; the prediction's spread is 3.1 %) and the rest "
          "the sampling error of a ratio of two independent stds (2.2 %). With 20,000 "
          "experiments the spread is 3.5 % (prediction 3.2 %) and under the paper's "
          "linearised model 4.7 % at 2000 (tests below); see "
          "docs/reproductions/shuster_lopes_1994.md")


@pytest.mark.xfail(strict=True, reason=SPREAD)
def test_figure4_a10_the_same_for_all_methods(paper_2000):
    a10 = np.array([std(paper_2000, m, "a10") for m in ("Method 1", "Method 2", "Method 3")])
    frames = a10[:, 1:16]  # frames 2-16 (on frame 1 Methods 1 and 2 have not estimated it)
    assert np.all(frames.max(axis=0) / frames.min(axis=0) <= 1.05)


def test_figure4_a10_nearly_the_same_for_all_methods(paper_2000):
    a10 = np.array([std(paper_2000, m, "a10") for m in ("Method 1", "Method 2", "Method 3")])
    assert np.all(a10[:2, 0] == 0.0)  # frame 1: not yet estimated by Methods 1 and 2
    m23 = a10[1:, 1:16]
    assert np.all(m23.max(axis=0) / m23.min(axis=0) <= 1.05)  # Methods 2 and 3: frames 2-16
    assert np.all(a10[:, 1:10].max(axis=0) / a10[:, 1:10].min(axis=0) <= 1.05)  # all: 2-10
    assert np.all(a10[:, 1:16].max(axis=0) / a10[:, 1:16].min(axis=0) <= 1.08)  # all: 2-16


def test_figure4_holds_in_expectation_with_the_exact_model(paper_20000):
    """With ten times the experiments the sampling error of the max-over-frames ratio
    shrinks by about 3 and the exact model's spread approaches its prediction
    (Method 1's genuine excess, about 3 %), inside Figure 4's 5 %: the 2000-experiment
    failure above is sampling on top of that excess."""
    ms = ("Method 1", "Method 2", "Method 3")
    a10 = np.array([std(paper_20000, m, "a10") for m in ms])[:, 1:16]
    p = np.array([pred(paper_20000, m, "a10") for m in ms])[:, 1:16]
    spread, spread_p = a10.max(axis=0) / a10.min(axis=0), p.max(axis=0) / p.min(axis=0)
    assert np.all(spread <= 1.05)
    assert spread_p.max() >= 1.02  # the excess is real, not only sampling
    assert np.all(np.abs(spread - spread_p) <= 0.02)


def test_figure4_holds_under_the_linearised_model(paper_2000_linearised):
    """With the paper's own measurement model (eq 53, H at the a priori point) every
    update is linear: Method 1's a10 does not grow and Figure 4's claim holds."""
    run = paper_2000_linearised
    a10 = np.array([std(run, m, "a10") for m in ("Method 1", "Method 2", "Method 3")])
    frames = a10[:, 1:16]
    assert np.all(frames.max(axis=0) / frames.min(axis=0) <= 1.05)
    assert run.info["iterations_per_update"] == {"Method 1": 1.0, "Method 2": 1.0,
                                                 "Method 3": 1.0}
    p = np.array([pred(run, m, "a10") for m in ("Method 1", "Method 2", "Method 3")])
    assert np.all(p[:, 1:16].max(axis=0) / p[:, 1:16].min(axis=0) <= 1.01)
    worst = _deviations(run)
    assert worst[0][0] <= 0.06, worst[:5]


def _deviations(run, key="predicted_std"):
    out = []
    for m, res in run.summary["methods"].items():
        for q in res["std"]:
            s, p = np.asarray(res["std"][q]), np.asarray(res[key][q])
            for k in np.flatnonzero(p > 0):
                out.append((abs(s[k] / p[k] - 1.0), m, q, int(k) + 1))
    return sorted(out, reverse=True)


def test_every_std_within_6_percent_of_prediction(paper_2000):
    worst = _deviations(paper_2000)
    assert len(worst) > 600
    assert worst[0][0] <= 0.06, worst[:5]


def test_prediction_is_second_order_consistent(paper_2000):
    """Why the reported prediction is the mean of the two linearisations.

    Method 1's a10 grows through second-order terms. Linearised at the truth the
    propagation misses them (6.9 % low at frames 14-15); linearised at each
    experiment's estimates (the extended Kalman filter's choice) it counts them
    twice (for s = g e + e^T H e / 2 with e ~ N(0, P): Var s = g P g^T + tr(HPHP) / 2,
    while E[A(e) P A(e)^T] with A(e) = g + e^T H gives g P g^T + tr(HPHP)). The
    tight statistic is the ratio of Methods 1 and 2 on the same data (bootstrap
    standard deviation 0.8 % at frame 16)."""
    def ratio(key):
        res = paper_2000.summary["methods"]
        return res["Method 1"][key]["a10"][15] / res["Method 2"][key]["a10"][15]

    mc = ratio("std")
    assert abs(ratio("predicted_std") / mc - 1.0) <= 0.01
    assert ratio("predicted_std_at_truth") / mc - 1.0 <= -0.025  # misses the growth
    assert ratio("predicted_std_at_estimates") / mc - 1.0 >= 0.025  # counts it twice
    assert _deviations(paper_2000, "predicted_std_at_truth")[0][1:3] == ("Method 1", "a10")


def test_order3_orthogonal_stops_the_walk(order3_2000):
    m2 = std(order3_2000, "Method 2 orthogonal", "theta3")
    m3 = std(order3_2000, "Method 3 orthogonal", "theta3")
    assert abs(m2[15] / m2[2] - 1.0) <= 0.10
    assert abs(m2[15] / m3[15] - 1.0) <= 0.10
    # with shuster-lopes theta3 still walks: 1.9-fold from frame 3 to frame 16
    # (docs/reproductions/shuster_lopes_1994.md; seed 1994 gives 1.936, the prediction
    # 1.931). The sampling std of a ratio of two stds from n = 2000 experiments is about
    # ratio * sqrt(1 / (n - 1)) = 0.043, so 1.75 lies more than 4 of them below both.
    sl = std(order3_2000, "Method 2 shuster-lopes", "theta3")
    sl_pred = pred(order3_2000, "Method 2 shuster-lopes", "theta3")
    growth = sl[15] / sl[2]
    assert growth >= 1.75
    assert abs(growth / (sl_pred[15] / sl_pred[2]) - 1.0) <= 0.10
