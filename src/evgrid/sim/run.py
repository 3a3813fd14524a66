"""Stepping a scenario: scans, sensor grids ("map" or "scan" mode) and ground truth per step.

A scenario with a :attr:`Scenario.frame` beyond the binary one has classifying sensors
(:class:`~evgrid.sim.Classifier`): each step then also gives their label grids, and
:func:`sensor_inputs` turns a step into the detector's inputs, the laser's occupancy as the union
of the obstacle classes and the camera's labels as singletons.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal, cast

import numpy as np

from evgrid.belief import Frame
from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan, labels_to_masses, occupancy_to_masses, scan_to_grid
from evgrid.sim.classifier import Classifier, label_grid
from evgrid.sim.rangefinder import (
    RangeSensor,
    blocked_cells,
    blocking_objects,
    common_field_of_view,
    simulate_scan,
)
from evgrid.sim.scene import GroundTruth, Scene, ground_truth

__all__ = ["GridMode", "Scenario", "SimStep", "accumulate_map", "sensor_inputs", "simulate"]

GridMode = Literal["map", "scan"]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A scene, its sensors and its clock.

    Attributes
    ----------
    name : str
    scene : Scene
    sensors : tuple of RangeSensor
        In the detector's sensor order (the laser first, then the camera).
    dt : float
        Seconds between steps.
    steps : int
        Default number of steps.
    description : str
    key_steps : dict of str to int
        Named steps (the paper scenario's ``"t"`` and ``"t+1"`` of Fig. 2).
    key_cells : dict of str to (int, int)
        Named cells ``(row, col)`` (the paper's cells 1-4).
    robot : (float, float)
        Where the robot stands, metres (drawn as the paper's yellow landmark).
    window : (float, float, float, float), optional
        ``(x_min, x_max, y_min, y_max)`` in metres that pictures show; default the sensors' common
        field of view.
    frame : Frame, optional
        The frame of discernment the detector runs on; None for the binary frame (every sensor
        gives an occupancy grid). With a frame, it must name a "free" element and every class
        of the scene's objects that a classifier reports.
    classifiers : tuple of (Classifier or None)
        One per sensor (empty: none classifies). A sensor with a classifier gives a label grid
        besides its occupancy grid.
    """

    name: str
    scene: Scene
    sensors: tuple[RangeSensor, ...]
    dt: float = 0.2
    steps: int = 40
    description: str = ""
    key_steps: dict[str, int] = field(default_factory=dict)
    key_cells: dict[str, tuple[int, int]] = field(default_factory=dict)
    robot: tuple[float, float] = (0.0, 0.0)
    window: tuple[float, float, float, float] | None = None
    frame: Frame | None = None
    classifiers: tuple[Classifier | None, ...] = ()

    def __post_init__(self) -> None:
        classifiers = tuple(self.classifiers)
        object.__setattr__(self, "classifiers", classifiers)
        if classifiers and len(classifiers) != len(self.sensors):
            raise ParameterError(
                f"scenario {self.name!r}: {len(classifiers)} classifiers for "
                f"{len(self.sensors)} sensors (give one per sensor, None where it cannot classify)"
            )
        if self.frame is None:
            if any(c is not None for c in classifiers):
                raise ParameterError(
                    f"scenario {self.name!r}: classifying sensors need a frame with their classes"
                )
            return
        if not isinstance(self.frame, Frame):
            raise ParameterError(f"scenario {self.name!r}: frame must be an evgrid.Frame")
        if "free" not in self.frame.elements:
            raise ParameterError(
                f"scenario {self.name!r}: the frame {self.frame.elements!r} needs a 'free' element"
            )
        kinds = set(self.scene.kinds) | set(self.scene.static_kinds)
        for c in classifiers:
            if c is None:
                continue
            missing = [k for k in c.classes if k not in self.frame.elements]
            unknown = sorted(kinds - set(c.classes))
            if missing or unknown:
                raise ParameterError(
                    f"scenario {self.name!r}: classifier classes {c.classes!r} must be elements "
                    f"of the frame {self.frame.elements!r} and cover the scene's classes "
                    f"{sorted(kinds)!r}"
                )

    @property
    def geometry(self) -> GridGeometry:
        return self.scene.geometry

    def scored_cells(self) -> np.ndarray:
        """(H, W) bool: the cells the evaluation scores, the sensors' common field of view.

        See :mod:`evgrid.metrics` for why.
        """
        return common_field_of_view(self.sensors, self.geometry)


@dataclass(frozen=True, eq=False)
class SimStep:
    """One simulated step.

    Attributes
    ----------
    index : int
    time : float
        Seconds.
    scans : tuple of Scan
        One per sensor.
    scan_grids : tuple of (H, W) ndarray of int8
        Each scan through :func:`evgrid.sensors.scan_to_grid`: what this step's scan sees.
    grids : tuple of (H, W) ndarray of int8
        The sensor grids of the chosen mode: ``scan_grids`` in "scan" mode, the accumulated
        per-sensor maps in "map" mode.
    truth : GroundTruth
    labels : tuple of ((H, W) ndarray of int8 or None)
        Per sensor, in the chosen mode: the label grid of a classifying sensor (-1 unknown, else
        the frame element), None for a sensor that cannot classify. Empty for a binary scenario.
    scan_labels : tuple of ((H, W) ndarray of int8 or None)
        The same for this step's scan only.
    """

    index: int
    time: float
    scans: tuple[Scan, ...]
    scan_grids: tuple[np.ndarray, ...]
    grids: tuple[np.ndarray, ...]
    truth: GroundTruth
    labels: tuple[np.ndarray | None, ...] = ()
    scan_labels: tuple[np.ndarray | None, ...] = ()


def accumulate_map(previous: np.ndarray | None, scan_grid: np.ndarray) -> np.ndarray:
    """A persistent sensor map: each cell's last observed state, unknown where never seen.

    This is what gmapping gives with a known pose and a static map: a cell keeps what the last
    scan that reached it said.

    Parameters
    ----------
    previous : (H, W) ndarray of int8, or None
        The map so far (None: nothing seen yet).
    scan_grid : (H, W) ndarray of int8
        This step's scan as OccupancyGrid values.

    Returns
    -------
    (H, W) ndarray of int8
    """
    scan_grid = np.asarray(scan_grid)
    if previous is None:
        return scan_grid.copy()
    if previous.shape != scan_grid.shape:
        raise GeometryError(f"map has shape {previous.shape}, scan grid {scan_grid.shape}")
    return np.where(scan_grid >= 0, scan_grid, previous).astype(np.int8)


def simulate(
    scenario: Scenario,
    *,
    steps: int | None = None,
    seed: int = 0,
    mode: GridMode = "map",
) -> Iterator[SimStep]:
    """Run a scenario step by step.

    Parameters
    ----------
    scenario : Scenario
    steps : int, optional
        Number of steps (default ``scenario.steps``); past the agents' last keyframes the scene
        holds still.
    seed : int
        Seeds the sensors' noise and dropouts (a scenario's own randomness is seeded when it is
        built, see :func:`evgrid.sim.scenario`).
    mode : {"map", "scan"}
        Sensor grids as persistent per-sensor maps (the paper's gmapping) or as the current scan.

    Yields
    ------
    SimStep

    Notes
    -----
    A classifying sensor's classifier labels every object once per step (see
    :mod:`evgrid.sim.classifier`); its draws come from a stream of their own, seeded by
    ``seed``, so that the scans are the same whatever the confusion matrix.
    """
    n_steps = scenario.steps if steps is None else int(steps)
    if n_steps < 1:
        raise ParameterError(f"steps must be >= 1, got {steps!r}")
    if mode not in ("map", "scan"):
        raise ParameterError(f"mode must be 'map' or 'scan', got {mode!r}")
    scene, geometry = scenario.scene, scenario.geometry
    rng = np.random.default_rng([int(seed), 1])
    classify_rng = np.random.default_rng([int(seed), 2])
    static_layers = scene.static_layers()
    static_occ = scene.static_occupancy()
    n_static = len(static_layers)
    classifiers = scenario.classifiers or (None,) * len(scenario.sensors)
    object_kinds = scene.static_kinds + scene.kinds  # static objects first, then agents
    frame = scenario.frame
    # static objects block the same cells at every step
    static_blocked = [blocked_cells(s, geometry, static_layers) for s in scenario.sensors]
    static_index = [
        blocking_objects(s, geometry, static_layers) if c is not None else None
        for s, c in zip(scenario.sensors, classifiers)
    ]
    maps: list[np.ndarray | None] = [None] * len(scenario.sensors)
    label_maps: list[np.ndarray | None] = [None] * len(scenario.sensors)
    previous_masks = None
    for k in range(n_steps):
        time = k * scenario.dt
        agent_layers = scene.agent_layers(time)
        scans: list[Scan] = []
        scan_grids: list[np.ndarray] = []
        scan_labels: list[np.ndarray | None] = []
        for s, sensor in enumerate(scenario.sensors):
            classifier = classifiers[s]
            if classifier is None:
                blocked = static_blocked[s] | blocked_cells(sensor, geometry, agent_layers)
                scan = simulate_scan(sensor, blocked, geometry, stamp=time, rng=rng)
            else:
                own = static_index[s]
                assert own is not None  # computed for every classifying sensor
                index = own.copy()
                agents = blocking_objects(sensor, geometry, agent_layers)
                index[agents >= 0] = n_static + agents[agents >= 0]
                scan, rows, cols = simulate_scan(
                    sensor, index >= 0, geometry, stamp=time, rng=rng, return_cells=True
                )
            scans.append(scan)
            grid = scan_to_grid(scan, geometry, sensor.pose)
            scan_grids.append(grid)
            maps[s] = accumulate_map(maps[s], grid)
            if classifier is None:
                scan_labels.append(None)
                continue
            assert frame is not None  # Scenario refuses classifiers without a frame
            reported = classifier.report(object_kinds, classify_rng)
            element = np.array(
                [frame.index(classifier.classes[r]) for r in reported] + [-1], dtype=np.int64
            )
            hit = rows >= 0
            beam_object = np.full(len(rows), -1, dtype=np.int64)
            beam_object[hit] = index[rows[hit], cols[hit]]
            labels = label_grid(
                grid,
                scan,
                sensor.pose,
                geometry,
                element[beam_object],  # -1 indexes the trailing "no object"
                free_label=frame.index("free"),
            )
            scan_labels.append(labels)
            label_maps[s] = accumulate_map(label_maps[s], labels)
        masks = [m for m, _ in agent_layers]
        truth = ground_truth(static_occ, masks, previous_masks, kinds=scene.kinds)
        previous_masks = masks
        # every sensor has added its scan to its map by now
        filled = cast("list[np.ndarray]", maps)
        grids = tuple(scan_grids) if mode == "scan" else tuple(m.copy() for m in filled)
        labels_out: tuple[np.ndarray | None, ...] = ()
        if frame is not None:
            labels_out = tuple(
                None if c is None else (
                    scan_labels[s] if mode == "scan"
                    # every classifying sensor has a label map by now
                    else cast("np.ndarray", label_maps[s]).copy()
                )
                for s, c in enumerate(classifiers)
            )
        yield SimStep(
            k,
            time,
            tuple(scans),
            tuple(scan_grids),
            grids,
            truth,
            labels_out,
            tuple(scan_labels) if frame is not None else (),
        )


def sensor_inputs(
    scenario: Scenario, step: SimStep, alpha_sensors: Sequence[float]
) -> list[np.ndarray]:
    """The detector's inputs for one simulated step.

    Binary scenarios give their occupancy grids as they are (the detector's categorical fast
    path reads them). With a frame, a sensor that cannot classify gives
    :func:`~evgrid.sensors.occupancy_to_masses` of its grid ("occupied" is the union of every
    element but "free": the laser supports ``{human, robot, other}`` and nothing finer), and a
    classifying one gives :func:`~evgrid.sensors.labels_to_masses` of its label grid (a singleton).

    Parameters
    ----------
    scenario : Scenario
    step : SimStep
    alpha_sensors : sequence of float
        Each sensor's discount rate (``DetectorParams.alpha_sensors``).

    Returns
    -------
    list of ndarray
        ``(H, W) int8`` occupancy grids (binary), or ``(H, W, 2**n) float64`` masses.
    """
    if len(alpha_sensors) != len(step.grids):
        raise ParameterError(
            f"{len(alpha_sensors)} discount rates for {len(step.grids)} sensors"
        )
    frame = scenario.frame
    if frame is None:
        return list(step.grids)
    labels = step.labels or (None,) * len(step.grids)
    out = []
    for grid, lab, alpha in zip(step.grids, labels, alpha_sensors):
        if lab is None:
            out.append(occupancy_to_masses(grid, alpha, frame=frame))
        else:
            out.append(labels_to_masses(lab, alpha, frame=frame))
    return out
