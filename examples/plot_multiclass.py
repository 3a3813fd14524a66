"""A multi-class frame: a laser that sees "something" and a camera that says "human".

The laser's occupied mass goes to the union {human, robot, other}; the camera classifies. With
``agreement="coarse"`` the sensors agree on {free, obstacle}, Dempster's rule refines the union
into the camera's class, and the cell a person walks into becomes *recently human*. The figure
shows, per step, the decided state and the dynamic cells.

Run: ``python examples/plot_multiclass.py [OUT.png]``
"""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _common import save

import evgrid
from evgrid.sensors import labels_to_masses, occupancy_to_masses

frame = evgrid.Frame(("free", "human", "robot", "other"))
det = evgrid.DynamicGridDetector(evgrid.DetectorParams(agreement="coarse"), frame=frame)
H, W, steps = 12, 20, 4
fig, axes = plt.subplots(1, steps, figsize=(3 * steps, 2.6))
colours = np.array([[0.95, 0.95, 0.95], [0.1, 0.1, 0.1], [0.55, 0.1, 0.1], [0.1, 0.3, 0.8],
                    [0.5, 0.2, 0.6]])  # unknown, free, human, robot, other
for t, ax in enumerate(axes):
    occupancy = np.zeros((H, W), np.int8)
    labels = np.zeros((H, W), np.int64)  # 0 = free
    occupancy[2:4, 15:17] = 100
    labels[2:4, 15:17] = 2  # a robot parked at the top right
    if t > 0:
        col = 3 + 3 * t  # a person walking to the right
        occupancy[6:8, col:col + 2] = 100
        labels[6:8, col:col + 2] = 1
    laser = occupancy_to_masses(occupancy, 0.05, frame=frame, occupied=("human", "robot", "other"))
    camera = labels_to_masses(labels, 0.05, frame=frame)
    res = det.step([laser, camera])
    image = colours[res.state + 1]
    image[res.dynamic] = [1.0, 0.5, 0.8]  # recently <class>: pink
    ax.imshow(image, origin="lower", interpolation="nearest")
    ax.set_title(f"step {t}: {int(res.dynamic.sum())} dynamic cells", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    if t == steps - 1:
        human = frame.elements.index("human") if hasattr(frame, "elements") else 1
        cells = np.argwhere(res.dynamic & (res.state == human)).tolist()
        print(f"step {t}: recently human cells {cells}")
handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in [*colours, [1.0, 0.5, 0.8]]]
fig.legend(handles, ["unknown", "free", "human", "robot", "other", "recently human"],
           loc="lower center", ncol=6, fontsize=8, frameon=False)
fig.suptitle("Four classes, coarse agreement: the walking person is recently human")
fig.subplots_adjust(bottom=0.2)
save(fig, "multiclass.png")
