"""
A star tracker calibrated from a simulated star list
====================================================

A framing sensor of the Shuster & Lopes kind (``scenarios/star_tracker/example.toml``:
a 2048 x 2048 px detector behind a 20-degree square field, cubic distortion, an
alignment error, 30 random pointings over the Hipparcos sky) is simulated, its
star list and attitude file written as a user would receive them, and the
alignment and the distortion calibrated together with the ``shuster-lopes``
constraint set (eq 26) and the attitudes known. Every estimate is then compared
with the truth in units of its own 1-sigma.

The command-line equivalent (docs/star_tracker_calibration.md) is::

    alignest simulate-starlist scenarios/star_tracker/example.toml \\
        --out runs/example/st.csv --attitude-out runs/example/st_attitude.csv
    alignest calibrate runs/example/st.csv --model focal-plane --order 3 \\
        --epoch 2025-01-01 --attitude known --attitude-file runs/example/st_attitude.csv \\
        --focal-px 5807.6 --centre 1023.5,1023.5
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import alignest
from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.simulation.star_tracker import load_starlist_scenario, simulate_starlist
from alignest.stars.attitude_file import read_attitude_file, write_attitude_file
from alignest.stars.starlist import read_starlist, write_starlist

root = Path(alignest.__file__).resolve().parents[1]
scenario = load_starlist_scenario(root / "scenarios" / "star_tracker" / "example.toml")

# %%
# Simulate, and write the star list and the a priori attitudes to files.
sim = simulate_starlist(scenario)
truth = sim.truth_json()
scratch = tempfile.TemporaryDirectory()
tmp = Path(scratch.name)
write_starlist(tmp / "st.csv", sim.starlist)
write_attitude_file(tmp / "st_attitude.csv", sim.labels, sim.apriori)
print(f"{len(sim.labels)} frames, {len(sim.starlist)} stars, noise "
      f"{truth['sigma']:.4g} {truth['units']} per axis")

# %%
# Calibrate from the files: the distortion order, the epoch of the catalog
# positions (proper motion) and the pixel geometry are what a user supplies.
cal = calibrate_focal_plane(
    read_starlist(tmp / "st.csv"), order=truth["order"], attitude="known",
    attitude_file=read_attitude_file(tmp / "st_attitude.csv"), epoch=truth["epoch"],
    pixels=PixelGeometry(truth["focal_px"], tuple(truth["centre_px"])))
scratch.cleanup()
print(f"RMS {cal.rms:.4f} {cal.units} ({cal.rms_arcsec:.2f} arcsec) over {cal.n_used} rows, "
      f"{cal.n_discarded} discarded")

# %%
# Estimate minus truth, in sigmas, for every free parameter (tied and fixed ones
# follow from the free ones). With the stated noise being the noise they scatter
# like a standard normal.
free = [n for n in cal.names if cal.status[n] == "free"]
z = np.array([(cal.values[n] - truth["parameters"][n]) / cal.sigma[n] for n in free])
print(f"{'param':>7} {'estimate':>14} {'truth':>14} {'1-sigma':>10} {'z':>6}")
for n, zi in zip(free, z, strict=True):
    print(f"{n:>7} {cal.values[n]:>14.6g} {truth['parameters'][n]:>14.6g} "
          f"{cal.sigma[n]:>10.3g} {zi:>+6.2f}")
print(f"chi2 of the z = {np.sum(z**2):.1f} for {z.size} parameters")

# %%
# The z-scores, and the residual vectors over the detector (scaled so that the
# RMS draws as 25 px).
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
ax1.bar(free, z)
ax1.axhspan(-2, 2, color="0.9", zorder=0)
ax1.set_ylabel("(estimate - truth) / sigma")
ax1.tick_params(axis="x", rotation=90)
ax1.set_title("every free parameter against the truth")
xy = np.array([(r.x, r.y) for r in cal.residuals])
d = np.array([(r.x - r.x_model, r.y - r.y_model) for r in cal.residuals])
scale = 25.0 / cal.rms
ax2.quiver(xy[:, 0], xy[:, 1], d[:, 0] * scale, d[:, 1] * scale, angles="xy",
           scale_units="xy", scale=1, width=0.003)
ax2.set_aspect("equal")
ax2.set_xlim(0, truth["detector_px"][0])
ax2.set_ylim(0, truth["detector_px"][1])
ax2.set_xlabel("x [px]")
ax2.set_ylabel("y [px]")
ax2.set_title(f"residuals of {cal.n_used} stars (x{scale:.0f})")
plt.show()
