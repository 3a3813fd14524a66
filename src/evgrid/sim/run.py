"""Stepping a scenario: scans, sensor grids ("map" or "scan" mode) and ground truth per step."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan, scan_to_grid
from evgrid.sim.rangefinder import RangeSensor, blocked_cells, common_field_of_view, simulate_scan
from evgrid.sim.scene import GroundTruth, Scene, ground_truth

__all__ = ["GridMode", "Scenario", "SimStep", "accumulate_map", "simulate"]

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
    """

    index: int
    time: float
    scans: tuple[Scan, ...]
    scan_grids: tuple[np.ndarray, ...]
    grids: tuple[np.ndarray, ...]
    truth: GroundTruth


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
    """
    n_steps = scenario.steps if steps is None else int(steps)
    if n_steps < 1:
        raise ParameterError(f"steps must be >= 1, got {steps!r}")
    if mode not in ("map", "scan"):
        raise ParameterError(f"mode must be 'map' or 'scan', got {mode!r}")
    scene, geometry = scenario.scene, scenario.geometry
    rng = np.random.default_rng([int(seed), 1])
    static_layers = scene.static_layers()
    static_occ = scene.static_occupancy()
    # static objects block the same cells at every step
    static_blocked = [blocked_cells(s, geometry, static_layers) for s in scenario.sensors]
    maps: list[np.ndarray | None] = [None] * len(scenario.sensors)
    previous_masks = None
    for k in range(n_steps):
        time = k * scenario.dt
        agent_layers = scene.agent_layers(time)
        scans, scan_grids = [], []
        for s, sensor in enumerate(scenario.sensors):
            blocked = static_blocked[s] | blocked_cells(sensor, geometry, agent_layers)
            scan = simulate_scan(sensor, blocked, geometry, stamp=time, rng=rng)
            scans.append(scan)
            grid = scan_to_grid(scan, geometry, sensor.pose)
            scan_grids.append(grid)
            maps[s] = accumulate_map(maps[s], grid)
        masks = [m for m, _ in agent_layers]
        truth = ground_truth(static_occ, masks, previous_masks, kinds=scene.kinds)
        previous_masks = masks
        grids = tuple(scan_grids) if mode == "scan" else tuple(m.copy() for m in maps)
        yield SimStep(k, time, tuple(scans), tuple(scan_grids), grids, truth)
