"""
The Shuster & Lopes random walk, with few experiments
=====================================================

Shuster & Lopes (1994, "Numerical examples", Figures 1-5) compare three ways of
calibrating alignment and distortion frame after frame:

* **Method 1** -- two teams alternate (eqs 62-63): one estimates the alignment
  holding the distortion, the other the redundant (``full``) distortion set
  holding the alignment. The estimates random-walk (eqs 64-65).
* **Method 2** -- the same alternation with the non-redundant set of eq 26.
* **Method 3** -- alignment and the eq-26 set estimated together, from each frame.

This runs the paper's scenario (``scenarios/shuster_lopes_1994.toml``) with 200
experiments instead of the main job's 2000, so that it takes seconds; the lines
are the analytic predictions, the markers the Monte Carlo. The command-line
equivalent is
``alignest run scenarios/shuster_lopes_1994.toml --experiments 200``.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import alignest

# %%
# Load the scenario, override its size, and run it serially into a scratch
# directory (``run_scenario`` never overwrites another run's outputs).
root = Path(alignest.__file__).resolve().parents[1]
scenario = alignest.load_scenario(root / "scenarios" / "shuster_lopes_1994.toml")
scenario = scenario.with_overrides(experiments=200)
with tempfile.TemporaryDirectory() as tmp:
    outcome = alignest.run_scenario(scenario, Path(tmp) / "run", quiet=True)
summary = outcome.summary
print(f"{summary['experiments']} experiments of {summary['frames']} frames, "
      f"seed {summary['seed']}")

# %%
# Method 1's theta1 grows with the frame count (the random walk), Methods 2 and 3
# stay at the single-frame level; the sum ``b00 + theta1`` of Method 1, which the
# data do determine, does not walk (the paper's Figure 5).
frames = np.arange(1, summary["frames"] + 1)
deg = np.degrees(1.0)
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), constrained_layout=True)
for i, (method, res) in enumerate(summary["methods"].items()):
    c = f"C{i}"
    ax1.plot(frames, np.asarray(res["predicted_std"]["theta1"]) * deg, "-", color=c,
             label=f"{method}: predicted")
    ax1.plot(frames, np.asarray(res["std"]["theta1"]) * deg, "o", color=c,
             label=f"{method}: Monte Carlo")
ax1.set_xlabel("frame")
ax1.set_ylabel("std of theta1 [deg]")
ax1.set_title("Figure 1: theta1")
ax1.set_ylim(bottom=0)
ax1.legend(fontsize=7)
m1 = summary["methods"]["Method 1"]
for i, q in enumerate(("theta1", "b00", "b00+theta1")):
    c = f"C{i}"
    ax2.plot(frames, np.asarray(m1["predicted_std"][q]) * deg, "-", color=c,
             label=f"{q}: predicted")
    ax2.plot(frames, np.asarray(m1["std"][q]) * deg, "o", color=c, label=f"{q}: Monte Carlo")
ax2.set_xlabel("frame")
ax2.set_ylabel("std [deg]")
ax2.set_title("Figure 5: Method 1, theta1, b00 and their sum")
ax2.set_ylim(bottom=0)
ax2.legend(fontsize=7)
plt.show()

# %%
# The growth of Method 1's theta1 from frame 1 to frame 16, and the ratios the
# paper reads from its Figures, at this run's size (200 experiments: a sample
# standard deviation scatters by about 1/sqrt(2 * 200) = 5 %):
std = {m: np.asarray(r["std"]["theta1"]) for m, r in summary["methods"].items()}
pred = {m: np.asarray(r["predicted_std"]["theta1"]) for m, r in summary["methods"].items()}
print(f"Method 1 theta1, frame 16 / frame 1: Monte Carlo "
      f"{std['Method 1'][-1] / std['Method 1'][0]:.2f}, predicted "
      f"{pred['Method 1'][-1] / pred['Method 1'][0]:.2f}")
for m in ("Method 1", "Method 2"):
    print(f"{m} / Method 3 at frame 16: Monte Carlo {std[m][-1] / std['Method 3'][-1]:.2f}, "
          f"predicted {pred[m][-1] / pred['Method 3'][-1]:.2f}")
