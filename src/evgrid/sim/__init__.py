"""Seeded 2-D scenes with ground truth: floor plans, moving agents, simulated laser and RGB-D scans.

* :mod:`evgrid.sim.scene`: static objects and agents (footprint, height interval, track, class),
  rasterised on a :class:`~evgrid.grid.GridGeometry`, and the per-step ground truth;
* :mod:`evgrid.sim.rangefinder`: range sensors with a horizontal field of view, an angular step,
  range limits and a vertical model, cast exactly through the grid into
  :class:`evgrid.sensors.Scan` readings with optional noise and dropouts;
* :mod:`evgrid.sim.run`: stepping a scenario into scans, sensor grids ("map" or "scan" mode,
  through :func:`evgrid.sensors.scan_to_grid`) and ground truth;
* :mod:`evgrid.sim.classifier`: a camera's classifier (a confusion matrix) and its label grids;
* :mod:`evgrid.sim.scenarios`: the built-in ``paper``, ``crossing``, ``door``, ``random`` and
  ``classes``;
* :mod:`evgrid.sim.moving`: the ``moving`` scenario, a robot driving a corridor loop among people,
  simulated as raw laser scans and odometry with their truth; :mod:`evgrid.sim.moving_eval` runs
  evgrid's pipeline on it and scores configurations side by side.
"""

from evgrid.sim.classifier import DEFAULT_CLASSES, DEFAULT_CONFUSION, Classifier, label_grid
from evgrid.sim.moving import (
    MOVING_SCENARIOS,
    MovingLaser,
    MovingRun,
    MovingScenario,
    OdometryModel,
    PeopleTruth,
    Person,
    moving_scenario,
    simulate_moving,
)
from evgrid.sim.rangefinder import (
    RangeSensor,
    blocked_cells,
    blocking_objects,
    cast_ranges,
    common_field_of_view,
    field_of_view,
    laser,
    rgbd_camera,
    simulate_scan,
)
from evgrid.sim.run import GridMode, Scenario, SimStep, accumulate_map, sensor_inputs, simulate
from evgrid.sim.scenarios import CLASS_FRAME, PAPER_GEOMETRY, SCENARIOS, scenario
from evgrid.sim.scene import (
    Agent,
    GroundTruth,
    Scene,
    StaticObject,
    Track,
    box,
    circle,
    ground_truth,
    polygon_mask,
    rectangle,
)

__all__ = [
    "CLASS_FRAME",
    "DEFAULT_CLASSES",
    "DEFAULT_CONFUSION",
    "MOVING_SCENARIOS",
    "PAPER_GEOMETRY",
    "SCENARIOS",
    "Agent",
    "Classifier",
    "GridMode",
    "GroundTruth",
    "MovingLaser",
    "MovingRun",
    "MovingScenario",
    "OdometryModel",
    "PeopleTruth",
    "Person",
    "RangeSensor",
    "Scenario",
    "Scene",
    "SimStep",
    "StaticObject",
    "Track",
    "accumulate_map",
    "blocked_cells",
    "blocking_objects",
    "box",
    "cast_ranges",
    "circle",
    "common_field_of_view",
    "field_of_view",
    "ground_truth",
    "label_grid",
    "laser",
    "moving_scenario",
    "polygon_mask",
    "rectangle",
    "rgbd_camera",
    "scenario",
    "sensor_inputs",
    "simulate",
    "simulate_moving",
    "simulate_scan",
]
