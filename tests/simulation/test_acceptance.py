"""Issue 4's acceptance figures, measured on 2000 experiments of the paper scenario.

These reproduce Shuster & Lopes (1994), Figures 1-5: Method 1 (alternate
estimation of the alignment and the redundant 'full' distortion set) random-walks,
Methods 2 and 3 do not, and the Monte Carlo agrees with the linear covariance
propagation. Beyond the paper: at order 3 the 'orthogonal' set stops the walk
that 'shuster-lopes' still lets theta3 make.
"""

import numpy as np
import pytest

pytestmark = pytest.mark.slow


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


LEAK = ("Method 1's a10 exceeds its linear prediction by 6.9 % at frames 14-15 (b01 by "
        "5.2 %), and Figure 4's spread reaches 6.5 %: Method 1 has walked theta3 to ~4 deg "
        "and the distortion coefficients of the "
        "rotation-like directions to the same size, and at that operating point the "
        "second-order terms raise the a10 error (linearising at each experiment's estimates "
        "instead of the truth predicts +7 % by frame 16); see "
        "docs/reproductions/shuster_lopes_1994.md")


@pytest.mark.xfail(strict=True, reason=LEAK)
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


def _deviations(run):
    out = []
    for m, res in run.summary["methods"].items():
        for q in res["std"]:
            s, p = np.asarray(res["std"][q]), np.asarray(res["predicted_std"][q])
            for k in np.flatnonzero(p > 0):
                out.append((abs(s[k] / p[k] - 1.0), m, q, int(k) + 1))
    return sorted(out, reverse=True)


@pytest.mark.xfail(strict=True, reason=LEAK)
def test_every_std_within_6_percent_of_prediction(paper_2000):
    worst = _deviations(paper_2000)
    assert worst[0][0] <= 0.06, worst[:5]


def test_std_within_6_percent_of_prediction_except_method1_a10_b01(paper_2000):
    dev = _deviations(paper_2000)
    leak = [d for d in dev if d[1] == "Method 1" and d[2] in ("a10", "b01")]
    rest = [d for d in dev if d not in leak]
    assert len(rest) > 500
    assert rest[0][0] <= 0.06, rest[:5]
    assert leak[0][0] <= 0.08, leak[:5]


def test_order3_orthogonal_stops_the_walk(order3_2000):
    m2 = std(order3_2000, "Method 2 orthogonal", "theta3")
    m3 = std(order3_2000, "Method 3 orthogonal", "theta3")
    assert abs(m2[15] / m2[2] - 1.0) <= 0.10
    assert abs(m2[15] / m3[15] - 1.0) <= 0.10
    sl = std(order3_2000, "Method 2 shuster-lopes", "theta3")
    assert sl[15] / sl[2] >= 1.5  # with shuster-lopes theta3 still walks
