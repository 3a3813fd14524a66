"""A recording end to end: two lasers on a robot that stands still (obstacle_detector's demo bag).

Reads the two LaserScan topics with ``evgrid.io.read_topic`` (rosbags, no ROS install), places
each laser by its extrinsic, runs (for 12 s) the pipeline (ray casting, hit/miss memory,
Algorithm 1, clustering) and draws the last step's grid with every recently occupied object of
the run.
``evgrid run`` does the same from the command line, with outputs for rviz.

Run: ``python examples/plot_recording.py [OUT.png] [BAG]`` (default: ../shared/data/...)
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import save

from evgrid import DetectorParams
from evgrid.io import read_topic
from evgrid.pipeline import PipelineParams, SensorSpec, run_still

here = Path(__file__).resolve().parent
default_bag = here / "../../shared/data/obstacle_detector/scans_demo.bag"
bag = Path(sys.argv[2]) if len(sys.argv) > 2 else default_bag
if not bag.exists():
    bag = here / "../shared/data/obstacle_detector/scans_demo.bag"
extrinsics = {"/front_scan": (0.23565, -0.0005, 0.0), "/rear_scan": (-0.23832, 0.00542, 3.141592)}
streams = [read_topic(bag, topic, stop=read_topic(bag, topic)[0].stamp + 12.0)
           for topic in extrinsics]
params = PipelineParams(sensors=tuple(SensorSpec(topic) for topic in extrinsics),
                        resolution=0.05, size=12.0, fixed_frame="robot",
                        # the lasers overlap only at the robot's sides: judge each cell by the
                        # lasers that see it (the paper's coverage leaves the rest unknown)
                        detector=DetectorParams(alpha_sensors=(0.05, 0.05), coverage="observed"))
steps = run_still(params, streams, list(extrinsics.values()))
last = steps[-1]
movers = np.array([(o.x, o.y) for s in steps for o in s.objects if o.kind == "recently_occupied"])
print(f"{bag.name}: {len(steps)} steps, {len(movers)} recently occupied objects")

geo = last.geometry
x0, y0 = geo.origin
extent = (x0, x0 + geo.shape[1] * geo.resolution, y0, y0 + geo.shape[0] * geo.resolution)
image = np.choose(last.state + 1, [0.85, 1.0, 0.1])  # unknown grey, free white, occupied black
fig, ax = plt.subplots(figsize=(6, 6))
ax.imshow(image, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1)
if len(movers):
    ax.scatter(movers[:, 0], movers[:, 1], s=6, c="tab:cyan", alpha=0.5,
               label=f"recently occupied objects, all {len(steps)} steps")
ax.plot(0, 0, "r^", ms=9, label="robot")
ax.set(xlabel="x (m, robot frame)", ylabel="y (m)",
       title=f"{bag.name}: the last step and every mover")
ax.legend(loc="upper right", fontsize=8)
save(fig, "recording.png")
