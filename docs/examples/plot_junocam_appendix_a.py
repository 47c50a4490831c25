"""
JunoCam: calibrating the star list of Eichstädt (2016), Appendix A
===================================================================

Eichstädt (2016) calibrates JunoCam, the push-frame camera of Juno, from the 78
star blips of one swath of image JNCE_2014038_00R117_V01 (red filter), and
prints the results in Appendix A. The blips and the camera settings are in
``scenarios/junocam/``. This fits run A.3 (``p7`` free, ``K1``): once as the paper
did it (``replica``: its two defects and its discard set) and once corrected
(Hipparcos at the observation epoch, the camera's own subframe assignment,
outliers rejected at 3 sigma); see ``docs/reproductions/eichstaedt_2016.md``.

The command-line equivalent is
``alignest calibrate scenarios/junocam/JNCE_2014038_00R117_V01.csv --model junocam``
(add ``--replica-paper`` for the paper's setup).
"""

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import alignest
from alignest.calibration.junocam import calibrate_junocam
from alignest.calibration.junocam_settings import load_settings
from alignest.stars.starlist import read_starlist

root = Path(alignest.__file__).resolve().parents[1]
folder = root / "scenarios" / "junocam"
starlist = read_starlist(folder / "JNCE_2014038_00R117_V01.csv")
settings = load_settings(folder / "JNCE_2014038_00R117_V01.toml")
paper = json.loads((folder / "eichstaedt2016_appendixA.json").read_text())["runs"]["A.3"]

# %%
# The two fits (the default free set is ``p1 .. p7, K1``: run A.3).
replica = calibrate_junocam(starlist, settings, replica=True)
corrected = calibrate_junocam(starlist, settings)

# %%
# Paper beside ours. The replica reproduces the printed numbers; the corrected
# fit has a quarter of the RMS and keeps 76 of the 78 blips.
print(f"{'':>8} {'paper A.3':>14} {'replica':>14} {'corrected':>14} {'1-sigma':>10}")
for name in ("p4", "p5", "p6", "p7", "K1"):
    print(f"{name:>8} {paper['parameters'][name]:>14.6g} {replica.values[name]:>14.6g} "
          f"{corrected.values[name]:>14.6g} {corrected.sigma[name]:>10.2g}")
print(f"{'RMS px':>8} {paper['rms_px']:>14.4f} {replica.rms_px:>14.4f} "
      f"{corrected.rms_px:>14.4f}")
print(f"{'used':>8} {paper['n_used']:>14d} {replica.n_used:>14d} {corrected.n_used:>14d}")

# %%
# What the corrected fit says about its own observability, in words:
for line in corrected.observability_words:
    print("*", line)

# %%
# Residual vectors (measured - model) of the corrected fit over the swath,
# scaled so that the RMS draws as 60 px; the discarded blips in red.
used = np.array([not r.discarded for r in corrected.residuals])
xy = np.array([(r.x, r.y) for r in corrected.residuals])
d = np.array([(r.x - r.x_model, r.y - r.y_model) for r in corrected.residuals])
scale = 60.0 / corrected.rms_px
fig, ax = plt.subplots(figsize=(5, 8), constrained_layout=True)
ax.quiver(xy[used, 0], xy[used, 1], d[used, 0] * scale, d[used, 1] * scale,
          angles="xy", scale_units="xy", scale=1, color="C0", label="used")
if (~used).any():
    ax.plot(xy[~used, 0], xy[~used, 1], "x", color="C3", label="discarded")
ax.set_xlim(0, settings.config.width_px)
ax.set_aspect("equal")
ax.set_xlabel("x [px]")
ax.set_ylabel("swath y [px]")
ax.set_title(f"corrected A.3: RMS {corrected.rms_px:.3f} px (arrows x{scale:.0f})")
ax.legend(loc="upper right")
plt.show()
