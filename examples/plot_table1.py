"""The API on arrays: the paper's Table I, cell by cell.

Two sensors and a prediction on a tiny grid, stepped through ``DynamicGridDetector``. Cell (0, 0)
is Table I's case II (both sensors see a person where the prediction says free: recently
occupied); cell (0, 1) is case I (the laser sees it, the camera does not see the cell at all:
the sensors disagree, so it is unknown and not dynamic, although m(empty) alone would flag it).
The figure plots each cell's evolution ``<Delta m(empty), Delta DifBetP>`` (eq. 11) against the
threshold delta of Section IV-C: a cell is dynamic when both components are below it.

Run: ``python examples/plot_table1.py [OUT.png]``
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import save

import evgrid

det = evgrid.DynamicGridDetector(evgrid.DetectorParams(alpha_sensors=(0.05, 0.05), alpha_pred=0.2))
laser = np.zeros((1, 3), np.int8)  # OccupancyGrid values: 0 free, 100 occupied, -1 unknown
camera = laser.copy()
det.step([laser, camera])  # t-1: the prediction becomes "free" everywhere
laser[0, 0] = camera[0, 0] = 100  # case II: both sensors see the person
laser[0, 1], camera[0, 1] = 100, -1  # case I: the laser sees something, the camera sees nothing
res = det.step([laser, camera])

delta = det.thresholds.delta
labels = ["(0, 0): case II", "(0, 1): case I", "(0, 2): nothing changed"]
print("cell            evolution            dynamic")
for col, label in enumerate(labels):
    e = res.evolution[0, col]
    print(f"{label:<22} ({e[0]:+.4f}, {e[1]:+.4f})  {bool(res.dynamic[0, col])}")

fig, ax = plt.subplots(figsize=(5.5, 4.5))
ax.axvspan(-1.05, delta[0], ymin=0, ymax=(delta[1] + 1.05) / 2.1, color="tab:cyan", alpha=0.25,
           label=f"dynamic: both below delta = {delta}")
for col, (label, marker) in enumerate(zip(labels, "o^s")):
    e = res.evolution[0, col]
    verdict = "dynamic" if res.dynamic[0, col] else "not dynamic"
    ax.plot(*e, marker, ms=10, label=f"{label}: {verdict}")
ax.set(xlim=(-1.05, 1.05), ylim=(-1.05, 1.05), xlabel="evolution of m(empty)",
       ylabel="evolution of DifBetP", title="Table I through the API (eq. 11 against delta)")
ax.axhline(0, color="0.8", lw=0.8)
ax.axvline(0, color="0.8", lw=0.8)
ax.legend(loc="upper left", fontsize=8)
save(fig, "table1.png")
