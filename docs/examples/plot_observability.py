"""
Observability of a focal-plane sensor
=====================================

Which alignment and distortion combinations can one frame of stars determine?
Shuster & Lopes (1994, eq 20) show that the three rotation angles act like
combinations of the distortion coefficients: with the redundant ``full``
coefficient set, the information matrix of a calibration is singular and the
individual estimates are meaningless. The ``shuster-lopes`` set (eq 26: ``a00 =
b00 = 0`` and ``b10 = a01``) removes exactly those three directions.

The command-line equivalent is
``alignest observability --order 2 --constraints full,shuster-lopes``.
"""

import matplotlib.pyplot as plt
import numpy as np

from alignest.estimation.observability import format_combination
from alignest.instruments.shuster_lopes import focal_plane_observability

# %%
# The paper's geometry: order-2 distortion, a 20-degree square field, 50 stars,
# 1 degree of noise per axis, linearised at the truth (identity attitude, zero
# distortion).
reports = {
    name: focal_plane_observability(2, name, fov_deg=20.0, stars=50, noise_deg=1.0, seed=0)
    for name in ("full", "shuster-lopes")
}
for name, rep in reports.items():
    print(f"{name}: {rep.n_parameters} parameters, rank {rep.rank}")
    for combination in rep.null_space:
        print("    undeterminable:", format_combination(combination))

# %%
# The ``full`` set has rank 12 of 15: the three null directions are eq 20's
# ``theta1 ~ b00 + a11 + b02``, ``theta2 ~ -(a00 + a20 + b11)`` and
# ``theta3 ~ a01 - b10``. The full report, as ``alignest observability`` prints it:
print(reports["shuster-lopes"].format(title="constraint set 'shuster-lopes'"))

# %%
# The singular values of the column-scaled information matrix show the three
# zero directions of ``full`` (at round-off) and a well-conditioned
# ``shuster-lopes`` set; the variance inflation of each parameter (its sigma with
# the others free over its sigma with the others known) is infinite for every
# parameter in a null direction.
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
for name, rep in reports.items():
    s = np.asarray(rep.singular_values)
    ax1.semilogy(np.arange(1, s.size + 1), np.maximum(s / s[0], 1e-18), "o-", label=name)
ax1.set_xlabel("index")
ax1.set_ylabel("singular value / largest")
ax1.set_title("column-scaled information matrix")
ax1.legend()
rep = reports["shuster-lopes"]
names = list(rep.variance_inflation)
ax2.bar(names, [rep.variance_inflation[n] for n in names])
ax2.set_ylabel("variance inflation")
ax2.set_title("'shuster-lopes': sigma(others free) / sigma(others known)")
ax2.tick_params(axis="x", rotation=90)
plt.show()
