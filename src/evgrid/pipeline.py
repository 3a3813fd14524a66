"""From stamped scans and poses to detections, one step at a time: the engine of ``evgrid run``.

The pipeline is pure and incremental, so that ``evgrid run`` (over a recording) and a live ROS 2
node (over callbacks) share it. Per step it

1. re-centres a :class:`~evgrid.grid.RollingWindow` on the robot (fixed in the world, moved by
   whole cells) and shifts everything it keeps between steps by the same cells;
2. casts each sensor's scan into that window from the sensor's pose in the fixed frame
   (:func:`evgrid.sensors.scan_to_grid`), and turns the scan grid into the sensor grid that
   Algorithm 1 takes (see ``sensor_grid`` below);
3. runs :class:`~evgrid.DynamicGridDetector` on the sensor grids (one sensor: READING.md
   convention 8);
4. clusters the dynamic cells into objects (:func:`evgrid.objects.find_objects`);
5. tracks the moving objects: the occupied blobs behind the flags (:class:`evgrid.tracks.Tracker`).

**Sensor grids from raw scans.** The paper feeds Algorithm 1 with gmapping maps, not raw scans.
Raw scans of a wall at grazing angles put the return one cell nearer or farther from scan to scan,
so a cell in front of a wall flips between free and occupied, and every flip is a "recently
occupied" flag. ``sensor_grid="memory"`` (the default) keeps, per sensor, a short-memory hit/miss
map in the style of gmapping: each scan adds 1 to a cell's hits (occupied) or misses (free) after
both were multiplied by ``memory_decay``; a cell whose weight ``hits + misses`` exceeds
``memory_min_weight`` is occupied when ``hits / (hits + misses) > occupied_ratio`` (gmapping's
``occ_thresh``, 0.25) and free otherwise, and unknown below that weight. With the defaults
(decay 0.7) a person stepping into a free cell is occupied at once (``1 / (1 + 0.7 * 3.3) > 0.25``,
3.3 being the steady-state misses), while a wall cell that a beam grazes past once stays occupied.
On the stationary recording of ``../shared/data/leg_tracker`` (1265 steps; wall = cells occupied
in the majority of steps) this cuts the flags per wall cell and step from 3.2 %
(``sensor_grid="scan"``) to 1.1 % with the plain inverse sensor model, while 87 % of the steps
(90 % with raw scans) still have a recently occupied object more than 0.3 m from any wall: the
walking people. The laser model's defaults (``hit_margin`` and the others below; see
``docs/REAL_DATA.md``) cut them further, to 0.22 % and 0.09 % (86 % of the steps with a mover).
``sensor_grid="scan"`` passes each scan grid as it is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from evgrid._params import FrontEndOption, check_choices, front_end_options, option
from evgrid.detector import DetectorParams, DynamicGridDetector
from evgrid.errors import InputFormatError, ParameterError
from evgrid.grid import GridGeometry, RollingWindow, align, shift_array
from evgrid.objects import DynamicObject, find_objects
from evgrid.sensors import Scan, SilentBeams, scan_to_grid
from evgrid.streams import MAX_WINDOW, SensorSpec, StreamParams, synchronise, window_size
from evgrid.thresholds import derive_thresholds
from evgrid.tracks import Track, Tracker, TrackerParams

__all__ = [
    "HitMissMemory",
    "Pipeline",
    "PipelineParams",
    "SensorSpec",
    "StepOutput",
    "pipeline_params",
    "run_options",
    "run_still",
    "stream_params",
    "synchronise",
]

SensorGridMode = Literal["memory", "scan"]
NoReturn = Literal["free", "ignore"]
_ALPHA_SENSORS = next(o for o in front_end_options(DetectorParams) if o.name == "alpha_sensors")


@dataclass(frozen=True)
class PipelineParams:
    """Configuration of a :class:`Pipeline`.

    Attributes
    ----------
    sensors : tuple of SensorSpec
        One or more; their order is the detector's sensor order.
    resolution : float
        Metres per cell.
    size : float, optional
        Side of the square rolling window, metres. ``None``: sized at the first step by
        :func:`evgrid.streams.window_size` from the largest ``range_max`` of that step's scans.
    fixed_frame : str
        The frame the window (and every output) is in.
    detector : DetectorParams, optional
        ``None``: the paper's parameters with ``alpha_s = 0.05`` for every sensor.
    sensor_grid : {"memory", "scan"}
        How a scan becomes a sensor grid (see the module docstring).
    memory_decay, occupied_ratio, memory_min_weight : float
        The hit/miss memory's forgetting factor in (0, 1), occupied threshold on the hit ratio in
        (0, 1), and the weight a cell needs to be known (>= 0).
    min_object_cells : int
        Smallest cluster of dynamic cells reported as an object.
    max_range : float, optional
        Cap on the beams' use, metres (``None``: each scan's ``range_max``).
    no_return : {"free", "ignore"}
        What a beam without a return does (:func:`evgrid.sensors.scan_to_grid`).
    no_return_range, silent_window, silent_turn, dropout_gap, hit_margin, grazing_angle, deskew
        The laser model for real lasers (:func:`evgrid.sensors.scan_to_grid`,
        :class:`evgrid.sensors.SilentBeams`); each field's help says what it does.
    """

    sensors: tuple[SensorSpec, ...] = option(front_end=False, help="the sensors, in order")
    resolution: float = option(0.05, metavar="R", help="metres per cell")
    size: float | None = option(
        None, metavar="METRES", help="side of the square window that follows the robot, "
        f"metres (default: twice the largest range_max plus 1 m, at most {MAX_WINDOW:g} m)",
    )
    fixed_frame: str = option("map", front_end=False, help="the frame of the window")
    detector: DetectorParams | None = option(None, front_end=False, help="Algorithm 1's")
    tracker: TrackerParams | None = option(
        None, front_end=False, help="the tracker of moving objects (None: its defaults)")
    sensor_grid: SensorGridMode = option(
        "memory", help="sensor grid per scan: a short-memory hit/miss map or the raw scan grid"
    )
    memory_decay: float = option(0.7, help="forgetting factor of the hit/miss memory per scan")
    occupied_ratio: float = option(
        0.25, help="hit ratio above which the hit/miss memory says occupied (gmapping's 0.25)"
    )
    memory_min_weight: float = option(
        0.5, help="weight hits + misses a cell needs in the hit/miss memory to be known"
    )
    min_object_cells: int = option(
        2, help="smallest cluster of dynamic cells reported as an object"
    )
    max_range: float | None = option(
        None, metavar="M", help="use beams only up to this range, metres (default: each scan's "
        "range_max)",
    )
    no_return: NoReturn = option("free", help="what a beam without a return does")
    no_return_range: float | None = option(
        8.0, help="metres a beam without a return clears at most (inf: up to its range limit)")
    silent_window: int | None = option(
        None, help="beams with no return in any of the last N scans clear nothing (a silent "
        "sector); default off")
    silent_turn: float | None = option(
        45.0, metavar="DEG", help="beams with no return while the sensor turned through DEG "
        "degrees clear nothing (a sector that never returns, such as the robot's own frame; "
        "inf: off)")
    dropout_gap: int = option(
        5, metavar="BEAMS", help="a run of at most this many beams without a return between two "
        "returns is a dropout: it clears only up to max(hit_margin, resolution) before the "
        "nearer return (0: off)")
    hit_margin: float = option(
        0.075, help="metres around each return of a scan where that scan marks nothing free "
        "(0: off)")
    grazing_angle: float | None = option(
        75.0, help="degrees from the surface normal beyond which a return frees its beam only "
        "up to max(hit_margin, resolution) / cos(angle) before it (90: off)")
    deskew: bool = option(
        True, help="cast each beam from the pose at its own time (LaserScan time_increment), "
        "when the poses at scan end are given")

    def __post_init__(self) -> None:
        sensors = tuple(self.sensors)
        if not sensors or not all(isinstance(s, SensorSpec) for s in sensors):
            raise ParameterError("sensors must be one or more SensorSpec")
        object.__setattr__(self, "sensors", sensors)
        check_choices(self)
        names = ("resolution",) if self.size is None else ("resolution", "size")
        for name in names:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be finite and > 0 metres, got {value!r}")
            object.__setattr__(self, name, value)
        if self.size is not None and self.size < 2 * self.resolution:
            raise ParameterError(
                f"size {self.size} m must be at least two cells of {self.resolution} m"
            )
        if self.max_range is not None:
            value = float(self.max_range)
            if not (value > 0):
                raise ParameterError(f"max_range must be > 0 metres or None, got {value!r}")
            object.__setattr__(self, "max_range", value)
        if self.detector is None:
            object.__setattr__(
                self, "detector",
                DetectorParams(alpha_sensors=_ALPHA_SENSORS.for_sensors(None, len(sensors))),
            )
        elif self.detector.n_sensors != len(sensors):
            raise ParameterError(
                f"detector has {self.detector.n_sensors} alpha_sensors for {len(sensors)} sensors"
            )
        if self.tracker is None:
            object.__setattr__(self, "tracker", TrackerParams())
        elif not isinstance(self.tracker, TrackerParams):
            raise ParameterError(f"tracker must be a TrackerParams, got {self.tracker!r}")
        if not 0.0 < self.memory_decay < 1.0:
            raise ParameterError(f"memory_decay must be in (0, 1), got {self.memory_decay!r}")
        if not 0.0 < self.occupied_ratio < 1.0:
            raise ParameterError(f"occupied_ratio must be in (0, 1), got {self.occupied_ratio!r}")
        if not self.memory_min_weight >= 0.0:
            raise ParameterError(
                f"memory_min_weight must be >= 0, got {self.memory_min_weight!r}"
            )
        if int(self.min_object_cells) != self.min_object_cells or self.min_object_cells < 1:
            raise ParameterError(
                f"min_object_cells must be an integer >= 1, got {self.min_object_cells!r}"
            )
        if self.silent_window is not None and (
                int(self.silent_window) != self.silent_window or self.silent_window < 1):
            raise ParameterError(
                f"silent_window must be an integer >= 1 scans or None, got {self.silent_window!r}"
            )
        if self.silent_turn is not None:
            value = float(self.silent_turn)
            if not value > 0.0:  # NaN too
                raise ParameterError(
                    f"silent_turn must be > 0 degrees, inf or None (off), got {self.silent_turn!r}")
            object.__setattr__(self, "silent_turn", value if math.isfinite(value) else None)
        # the laser model's own checks, at construction rather than at the first scan
        scan_to_grid(Scan(np.array([1.0]), 0.0, 0.1, 0.1, 2.0), GridGeometry(1.0, (1, 1)),
                     (0, 0, 0), no_return_range=self.no_return_range, hit_margin=self.hit_margin,
                     grazing_angle=self.grazing_angle, dropout_gap=self.dropout_gap)

    @property
    def shape(self) -> tuple[int, int]:
        """The window's ``(H, W)``: ``ceil(size / resolution)`` cells a side.

        Raises
        ------
        ParameterError
            ``size`` is None (the pipeline sizes its window at its first step).
        """
        if self.size is None:
            raise ParameterError("size is None: the window is sized at the first step")
        return window_shape(self.size, self.resolution)


def window_shape(size: float, resolution: float) -> tuple[int, int]:
    """``(n, n)`` with ``n = ceil(size / resolution)`` cells a side."""
    n = int(math.ceil(size / resolution - 1e-9))
    return (n, n)


class HitMissMemory:
    """A per-sensor short-memory occupancy map (see the module docstring).

    Parameters
    ----------
    shape : (H, W)
    decay : float
        Forgetting factor per update, in (0, 1).
    occupied_ratio : float
        Occupied when ``hits / (hits + misses) > occupied_ratio``.
    min_weight : float
        Known when ``hits + misses > min_weight``.

    Examples
    --------
    >>> mem = HitMissMemory((1, 2), decay=0.5, occupied_ratio=0.25, min_weight=0.5)
    >>> mem.update(np.array([[0, 0]], np.int8)).tolist()
    [[0, 0]]
    >>> mem.update(np.array([[100, -1]], np.int8)).tolist()  # right: weight 0.5, not above 0.5
    [[100, -1]]
    >>> mem.update(np.array([[-1, -1]], np.int8)).tolist()   # weights 0.75 and 0.25
    [[100, -1]]
    """

    def __init__(self, shape, *, decay: float, occupied_ratio: float, min_weight: float) -> None:
        self.hits = np.zeros(shape, dtype=np.float32)
        self.misses = np.zeros(shape, dtype=np.float32)
        self.decay = float(decay)
        self.occupied_ratio = float(occupied_ratio)
        self.min_weight = float(min_weight)

    def update(self, scan_grid: np.ndarray) -> np.ndarray:
        """Add one scan grid (-1/0/100) and return the sensor grid (int8 -1/0/100)."""
        self.hits *= self.decay
        self.misses *= self.decay
        self.hits += scan_grid == 100
        self.misses += scan_grid == 0
        weight = self.hits + self.misses
        out = np.full(self.hits.shape, -1, dtype=np.int8)
        known = weight > self.min_weight
        occupied = self.hits > self.occupied_ratio * weight
        out[known] = 0
        out[known & occupied] = 100
        return out

    def shift(self, drow: int, dcol: int) -> None:
        """Follow a window move of ``(drow, dcol)`` cells; entering cells have no history."""
        self.hits = shift_array(self.hits, drow, dcol, fill=0.0)
        self.misses = shift_array(self.misses, drow, dcol, fill=0.0)


@dataclass(frozen=True, eq=False)
class StepOutput:
    """What one pipeline step produced.

    Attributes
    ----------
    stamp : float
        The step's sensor stamp (seconds).
    step : int
        0-based step index.
    geometry : GridGeometry
        The window of this step, in the fixed frame.
    state : (H, W) ndarray of int8
        -1 unknown, 0 free, 1 occupied.
    recently_occupied, recently_free : (H, W) ndarray of bool
    objects : list of DynamicObject
        Centroids in the fixed frame.
    sensor_grids : tuple of (H, W) ndarray of int8
        The grids the detector got, one per sensor.
    sensor_poses : tuple of (x, y, yaw) or None
        Each sensor's pose in the fixed frame (None when it had no scan this step).
    tracks : list of Track
        The confirmed tracks after this step (:class:`evgrid.tracks.Tracker`), in the fixed
        frame.
    backfill : list of (int, float, Track)
        Offline only (``track_backfill_steps``): ``(steps back, stamp, record)`` of earlier
        steps of the tracks confirmed at this step (:attr:`evgrid.tracks.Tracker.backfill`);
        empty when off.
    hit : (H, W) ndarray of bool or None
        Cells a beam of this step's scans ended in (raw returns, before the hit/miss memory):
        the mask the tracker's ``track_unhit_steps`` reads. None for :meth:`Pipeline.step_grids`
        (maps have no beams).
    """

    stamp: float
    step: int
    geometry: GridGeometry
    state: np.ndarray = field(repr=False)
    recently_occupied: np.ndarray = field(repr=False)
    recently_free: np.ndarray = field(repr=False)
    objects: list[DynamicObject] = field(default_factory=list)
    sensor_grids: tuple = field(default=(), repr=False)
    sensor_poses: tuple = ()
    tracks: list[Track] = field(default_factory=list)
    backfill: list[tuple[int, float, Track]] = field(default_factory=list)
    hit: np.ndarray | None = field(default=None, repr=False)


class Pipeline:
    """Scans and poses in, detector results and objects out, step by step.

    Parameters
    ----------
    params : PipelineParams

    Examples
    --------
    >>> spec = SensorSpec("/scan")
    >>> pipe = Pipeline(PipelineParams((spec,), resolution=0.5, size=4.0))
    >>> scan = Scan(np.full(3, 1.2), angle_min=-0.1, angle_increment=0.1, range_min=0.1,
    ...             range_max=5.0, stamp=1.0)
    >>> out = pipe.step(1.0, [scan], [(0.0, 0.0, 0.0)])
    >>> out.geometry.shape, int((out.state == 1).sum())
    ((8, 8), 1)
    """

    def __init__(self, params: PipelineParams) -> None:
        if not isinstance(params, PipelineParams):
            raise ParameterError(f"params must be a PipelineParams, got {type(params).__name__}")
        self.params = params
        self.detector = DynamicGridDetector(params.detector)
        self.tracker = Tracker(params.tracker)
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next step starts a new window and a vacuous posterior."""
        self.detector.reset()
        self.tracker.reset()
        self._window: RollingWindow | None = None
        self._memories: list[HitMissMemory] | None = None
        p = self.params
        self._silent = ([SilentBeams(p.silent_window, turn=p.silent_turn) for _ in p.sensors]
                        if p.silent_window is not None or p.silent_turn is not None else None)
        self._grid_geometry: GridGeometry | None = None
        self.n_steps = 0
        self.n_resets = 0  # times step_grids had to start over on a new grid geometry

    @property
    def geometry(self) -> GridGeometry | None:
        """The current window, or None before the first step."""
        return None if self._window is None else self._window.geometry

    def step(
        self,
        stamp: float,
        scans: Sequence[Scan | None],
        sensor_poses: Sequence,
        *,
        robot_xy: tuple[float, float] | None = None,
        scan_end_poses: Sequence | None = None,
    ) -> StepOutput:
        """Process one synchronised set of scans.

        Parameters
        ----------
        stamp : float
            The step's stamp (the first sensor's header stamp), seconds.
        scans : sequence of Scan or None
            One per sensor, in ``params.sensors`` order; None when a sensor has no scan within
            the synchronisation tolerance (its grid is then all unknown).
        sensor_poses : sequence of (x, y, yaw) or None
            Each sensor's pose in the fixed frame at its scan's stamp.
        robot_xy : (x, y), optional, keyword-only
            Where the window centres; default the first available sensor pose.
        scan_end_poses : sequence of (x, y, yaw) or None, optional, keyword-only
            Each sensor's pose at its scan's last beam (``Scan.end_stamp``); with
            ``params.deskew`` each beam is cast from the pose interpolated between the two.

        Returns
        -------
        StepOutput

        Raises
        ------
        InputFormatError
            A wrong number of scans or poses, a scan without a pose, or a non-finite pose.
        """
        p = self.params
        n = len(p.sensors)
        if len(scans) != n or len(sensor_poses) != n:
            raise InputFormatError(
                f"step needs one scan and one pose per sensor ({n}), got {len(scans)} scans and "
                f"{len(sensor_poses)} poses"
            )
        poses: list[tuple[float, float, float] | None] = []
        for spec, scan, pose in zip(p.sensors, scans, sensor_poses):
            if scan is None:
                poses.append(None)
                continue
            if pose is None:
                raise InputFormatError(f"sensor {spec.topic}: a scan at {stamp:.6f} s has no pose")
            values = tuple(float(v) for v in np.asarray(pose, dtype=np.float64).reshape(-1))
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise InputFormatError(
                    f"sensor {spec.topic}: pose at {stamp:.6f} s must be finite (x, y, yaw), "
                    f"got {pose!r}"
                )
            poses.append(values)
        if robot_xy is None:
            first = next((q for q in poses if q is not None), None)
            if first is None:
                raise InputFormatError(f"step at {stamp:.6f} s has no scan from any sensor")
            robot_xy = (first[0], first[1])
        if self._window is None:
            size = p.size
            if size is None:
                size = window_size(max(s.range_max for s in scans if s is not None), p.max_range)
            shape = window_shape(size, p.resolution)
            geometry = GridGeometry.centered_at(
                float(robot_xy[0]), float(robot_xy[1]), resolution=p.resolution, shape=shape,
                frame_id=p.fixed_frame,
            )
            self._window = RollingWindow(geometry)
            if p.sensor_grid == "memory":
                self._memories = [
                    HitMissMemory(shape, decay=p.memory_decay, occupied_ratio=p.occupied_ratio,
                                  min_weight=p.memory_min_weight)
                    for _ in p.sensors
                ]
        else:
            drow, dcol = self._window.recenter(float(robot_xy[0]), float(robot_xy[1]))
            if drow or dcol:
                self.detector.shift(drow, dcol)
                for memory in self._memories or ():
                    memory.shift(drow, dcol)
        geometry = self._window.geometry
        grids = []
        hit = np.zeros(geometry.shape, dtype=bool)  # cells a beam ended in this step
        ends = list(scan_end_poses) if scan_end_poses is not None and p.deskew else [None] * n
        if len(ends) != n:
            raise InputFormatError(
                f"step needs one scan end pose per sensor ({n}), got {len(ends)}"
            )
        for i, (scan, pose) in enumerate(zip(scans, poses)):
            if scan is None:
                grid = np.full(geometry.shape, -1, dtype=np.int8)
            else:
                assert pose is not None  # step() refuses a scan without a pose
                silent = (self._silent[i].update(scan, heading=pose[2])
                          if self._silent is not None else None)
                grid = scan_to_grid(scan, geometry, pose, max_range=p.max_range,
                                    no_return=p.no_return, no_return_range=p.no_return_range,
                                    silent=silent, dropout_gap=p.dropout_gap,
                                    hit_margin=p.hit_margin,
                                    grazing_angle=p.grazing_angle, end_pose=ends[i])
                hit |= grid == 100
            if self._memories is not None:
                grid = self._memories[i].update(grid)
            grids.append(grid)
        return self._detect(stamp, geometry, grids, poses, hit)


    def step_grids(self, stamp: float, grids: Sequence) -> StepOutput:
        """Process one synchronised set of occupancy grids (nav_msgs/OccupancyGrid sensors).

        The paper's setup: each sensor already gives a map (gmapping). The first sensor's grid
        defines the step's geometry; the others are aligned onto it (:func:`evgrid.grid.align`,
        which refuses grids in other frames). When that geometry moves by whole cells between
        steps the posterior follows (``DynamicGridDetector.shift``); any other change (a map
        that grows, a new resolution) starts the detector over, counted in ``n_resets``.

        Parameters
        ----------
        stamp : float
            The step's stamp, seconds.
        grids : sequence of grid records or None
            One per sensor: objects with ``geometry`` (GridGeometry) and ``data`` ((H, W) int8
            OccupancyGrid values), such as :class:`evgrid.io.OccupancyGridRecord`; None when a
            sensor has nothing within the synchronisation tolerance (all unknown). The first
            must be present.

        Returns
        -------
        StepOutput
        """
        p = self.params
        if len(grids) != len(p.sensors):
            raise InputFormatError(
                f"step_grids needs one grid per sensor ({len(p.sensors)}), got {len(grids)}"
            )
        if grids[0] is None:
            raise InputFormatError(f"step at {stamp:.6f} s has no grid from the first sensor")
        geometry = grids[0].geometry
        previous = self._grid_geometry
        if previous is not None and previous != geometry:
            moved = geometry.shift_from(previous)
            if moved is not None:
                self.detector.shift(*moved)
            else:
                self.detector.reset()
                self.n_resets += 1
        self._grid_geometry = geometry
        aligned = [
            np.full(geometry.shape, -1, dtype=np.int8) if g is None
            else align(np.asarray(g.data), g.geometry, geometry)
            for g in grids
        ]
        return self._detect(stamp, geometry, aligned, (None,) * len(grids))

    def _detect(self, stamp: float, geometry: GridGeometry, grids: list, poses,
                hit=None) -> StepOutput:
        p = self.params
        result = self.detector.step(grids)
        recently_occupied = result.recently_occupied
        recently_free = result.recently_free
        objects = find_objects(recently_occupied, recently_free, geometry,
                               min_cells=p.min_object_cells)
        first_pose = next((q for q in poses if q is not None), None)
        tracks = self.tracker.update(stamp, geometry, result.state, recently_occupied,
                                     sensor_pose=first_pose, hit=hit)
        out = StepOutput(
            stamp=float(stamp), step=self.n_steps, geometry=geometry, state=result.state,
            recently_occupied=recently_occupied, recently_free=recently_free, objects=objects,
            sensor_grids=tuple(grids), sensor_poses=tuple(poses), tracks=tracks,
            backfill=list(self.tracker.backfill), hit=hit,
        )
        self.n_steps += 1
        return out


def run_still(
    params: PipelineParams,
    streams: Sequence[Sequence[Scan]],
    sensor_poses: Sequence[tuple[float, float, float]],
    *,
    tolerance: float = 0.05,
    max_steps: int | None = None,
) -> list[StepOutput]:
    """Run a :class:`Pipeline` over whole scan streams from sensors that do not move.

    Parameters
    ----------
    params : PipelineParams
    streams : sequence of sequence of Scan
        One stream per sensor of ``params.sensors``, each in stamp order.
    sensor_poses : sequence of (x, y, yaw)
        Each sensor's fixed pose in the fixed frame.
    tolerance : float
        Synchronisation tolerance, seconds (:func:`synchronise`).
    max_steps : int, optional
        Stop after this many steps of the first sensor.

    Returns
    -------
    list of StepOutput
    """
    pairs = synchronise([[s.stamp for s in st] for st in streams], tolerance=tolerance)
    pipe = Pipeline(params)
    outs = []
    for row in pairs[:max_steps]:
        scans = [streams[k][i] if i >= 0 else None for k, i in enumerate(row)]
        poses = [p if s is not None else None for p, s in zip(sensor_poses, scans)]
        first = scans[0]
        assert first is not None  # synchronise's column 0 is every scan of the first stream
        outs.append(pipe.step(first.stamp, scans, poses))
    return outs


# ---------------------------------------------------------------------------------------------
# the front ends' options: every field of the three records, built back into the records
# ---------------------------------------------------------------------------------------------

#: The records whose fields ``evgrid run`` and ``evgrid-ros`` expose, in the order they list them.
FRONT_END_RECORDS = (StreamParams, PipelineParams, DetectorParams, TrackerParams)


def run_options() -> list[FrontEndOption]:
    """Every front-end option of :data:`FRONT_END_RECORDS`.

    Built by :func:`evgrid._params.front_end_options`.

    Raises
    ------
    TypeError
        Two records expose a field of the same name.
    """
    options = front_end_options(*FRONT_END_RECORDS)
    names = [o.name for o in options]
    if len(set(names)) != len(names):
        raise TypeError(f"front-end option names must be unique, got {names}")
    return options


def _values_for(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
    return {o.name: values[o.name] for o in front_end_options(cls) if o.name in values}


def stream_params(values: Mapping[str, Any]) -> StreamParams:
    """The :class:`~evgrid.streams.StreamParams` of front-end ``values`` (missing: defaults)."""
    return StreamParams(**_values_for(StreamParams, values))


def pipeline_params(
    values: Mapping[str, Any],
    sensors: Sequence[SensorSpec],
    *,
    fixed_frame: str,
    size: float | None = None,
) -> PipelineParams:
    """The :class:`PipelineParams` (and its :class:`~evgrid.DetectorParams` and
    :class:`~evgrid.tracks.TrackerParams`) of front-end ``values`` (missing names: the fields'
    defaults).

    Parameters
    ----------
    values : mapping of option name to value
        As the front ends parse them: a per-sensor option may hold one value for every sensor
        or one per sensor (``None``: its default); ``derived_thresholds`` picks
        :func:`~evgrid.derive_thresholds` of ``alpha_pred``.
    sensors : sequence of SensorSpec
    fixed_frame : str, keyword-only
        The pose source's fixed frame (:func:`evgrid.streams.pose_source`).
    size : float, optional, keyword-only
        Overrides ``values["size"]`` when that is None (the window the front end measured).
    """
    detector = _values_for(DetectorParams, values)
    for per_sensor in front_end_options(DetectorParams):
        if per_sensor.per_sensor:
            detector[per_sensor.name] = per_sensor.for_sensors(detector.get(per_sensor.name),
                                                               len(sensors))
    if values.get("derived_thresholds"):
        detector["thresholds"] = derive_thresholds(
            detector.get("alpha_pred", DetectorParams.alpha_pred)
        )
    pipeline = _values_for(PipelineParams, values)
    if pipeline.get("size") is None:
        pipeline["size"] = size
    return PipelineParams(sensors=tuple(sensors), fixed_frame=fixed_frame,
                          detector=DetectorParams(**detector),
                          tracker=TrackerParams(**_values_for(TrackerParams, values)), **pipeline)
