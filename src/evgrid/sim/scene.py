"""Scenes for the simulator: a floor plan of static objects, moving agents, and the ground truth.

Everything here is 2.5-D: an object is a polygon footprint on the floor plus a height interval
``(z_min, z_max)`` in metres above the floor, which is what decides which sensor sees it (a laser
sees only the objects that cross its plane; a camera sees a height band that grows with distance,
see :mod:`evgrid.sim.rangefinder`). Footprints are rasterised onto the scene's
:class:`~evgrid.grid.GridGeometry` by cell centre: a cell belongs to an object when its centre lies
inside the polygon.

Agents move along a :class:`Track` (keyframed poses, linear in between, held before the first and
after the last keyframe) and carry a class name ``kind`` ("human" by default) so that scenes with
several classes of moving objects share the same machinery. Static objects carry one too
("other" by default: walls and furniture are neither humans nor robots), which is what a
classifying camera (:class:`evgrid.sim.Classifier`) is asked to recognise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry

__all__ = [
    "Agent",
    "GroundTruth",
    "Scene",
    "StaticObject",
    "Track",
    "box",
    "circle",
    "ground_truth",
    "polygon_mask",
    "rectangle",
]


# --------------------------------------------------------------------------------------------
# Footprints
# --------------------------------------------------------------------------------------------


def _polygon(vertices, name: str) -> np.ndarray:
    poly = np.array(vertices, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3:
        raise GeometryError(
            f"{name} must be a polygon of >= 3 (x, y) vertices, got shape {poly.shape}"
        )
    if not np.isfinite(poly).all():
        raise GeometryError(f"{name} has non-finite vertices")
    poly.setflags(write=False)
    return poly


def rectangle(length: float, width: float) -> np.ndarray:
    """A ``length`` (along body x) by ``width`` rectangle centred on the origin: (4, 2) vertices."""
    hx, hy = 0.5 * float(length), 0.5 * float(width)
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def circle(radius: float, *, sides: int = 16) -> np.ndarray:
    """A regular polygon of ``sides`` vertices on a circle of ``radius`` around the origin."""
    a = np.arange(sides) * (2.0 * math.pi / sides)
    return float(radius) * np.column_stack((np.cos(a), np.sin(a)))


def box(x_min: float, y_min: float, x_max: float, y_max: float) -> np.ndarray:
    """An axis-aligned box in world coordinates, as (4, 2) vertices."""
    return np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]], dtype=float)


def polygon_mask(polygon: np.ndarray, geometry: GridGeometry) -> np.ndarray:
    """Cells whose centre lies inside a polygon (even-odd rule).

    Parameters
    ----------
    polygon : (K, 2) ndarray of float
        Vertices ``(x, y)`` in the geometry's frame, metres, in order (either orientation).
    geometry : GridGeometry

    Returns
    -------
    (H, W) ndarray of bool
    """
    mask = np.zeros(geometry.shape, dtype=bool)
    res = geometry.resolution
    ox, oy = geometry.origin
    # Only the cells in the polygon's bounding box can be inside.
    c0 = max(int(math.floor((polygon[:, 0].min() - ox) / res)), 0)
    c1 = min(int(math.ceil((polygon[:, 0].max() - ox) / res)), geometry.width)
    r0 = max(int(math.floor((polygon[:, 1].min() - oy) / res)), 0)
    r1 = min(int(math.ceil((polygon[:, 1].max() - oy) / res)), geometry.height)
    if c0 >= c1 or r0 >= r1:
        return mask
    x = ox + (np.arange(c0, c1) + 0.5) * res
    y = oy + (np.arange(r0, r1) + 0.5) * res
    px, py = np.meshgrid(x, y)
    inside = np.zeros(px.shape, dtype=bool)
    xs, ys = polygon[:, 0], polygon[:, 1]
    for i in range(len(polygon)):
        xa, ya, xb, yb = xs[i - 1], ys[i - 1], xs[i], ys[i]
        if ya == yb:
            continue  # a horizontal edge never crosses a horizontal ray
        crosses = (ya > py) != (yb > py)
        x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < x_cross)
    mask[r0:r1, c0:c1] = inside
    return mask


def _height(height, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in height)
    except (TypeError, ValueError):
        raise ParameterError(
            f"{name} must be a pair (z_min, z_max) of metres, got {height!r}"
        ) from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ParameterError(f"{name} must satisfy 0 <= z_min < z_max (metres), got {height!r}")
    return lo, hi


def _check_kind(kind, name: str) -> None:
    if not isinstance(kind, str) or not kind:
        raise ParameterError(f"kind of {name!r} must be a non-empty class name, got {kind!r}")


# --------------------------------------------------------------------------------------------
# Objects
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class StaticObject:
    """A wall or a piece of furniture: a world-frame polygon and a height interval.

    Attributes
    ----------
    footprint : (K, 2) ndarray of float
        Vertices in the scene's frame, metres.
    height : (float, float)
        ``(z_min, z_max)`` above the floor, metres. A table top is ``(0.70, 0.75)``: a laser at
        0.3 m passes under it, a camera sees it.
    name : str
    kind : str
        The object's class for a classifying sensor ("other" by default).
    """

    footprint: np.ndarray
    height: tuple[float, float] = (0.0, 2.5)
    name: str = ""
    kind: str = "other"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "footprint", _polygon(self.footprint, f"footprint of {self.name!r}")
        )
        object.__setattr__(self, "height", _height(self.height, f"height of {self.name!r}"))
        _check_kind(self.kind, self.name)


@dataclass(frozen=True, eq=False)
class Track:
    """Keyframed motion: poses and vertical lifts at given times, linear in between.

    Before the first keyframe the agent holds the first pose, after the last one the last pose.

    Attributes
    ----------
    times : (M,) ndarray of float
        Strictly increasing keyframe times, seconds.
    poses : (M, 3) ndarray of float
        ``(x, y, yaw)`` of the body frame in the scene's frame (metres, radians).
    lifts : (M,) ndarray of float
        Vertical offset added to the agent's height interval (a panel carried above the laser's
        plane has a lift; lowered to the floor, none).
    """

    times: np.ndarray
    poses: np.ndarray
    lifts: np.ndarray | None = None

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=np.float64).reshape(-1)
        poses = np.array(self.poses, dtype=np.float64).reshape(-1, 3)
        lifts = (
            np.zeros(len(times)) if self.lifts is None else np.array(self.lifts, float).reshape(-1)
        )
        if len(times) < 1 or len(poses) != len(times) or len(lifts) != len(times):
            raise ParameterError(
                f"a track needs as many poses and lifts as times, got {len(times)} times, "
                f"{len(poses)} poses, {len(lifts)} lifts"
            )
        if np.any(np.diff(times) <= 0.0):
            raise ParameterError("track keyframe times must be strictly increasing")
        if not (np.isfinite(times).all() and np.isfinite(poses).all() and np.isfinite(lifts).all()):
            raise ParameterError("track keyframes must be finite")
        poses[:, 2] = np.unwrap(poses[:, 2])
        for a in (times, poses, lifts):
            a.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "lifts", lifts)

    @classmethod
    def still(cls, x: float, y: float, yaw: float = 0.0, *, lift: float = 0.0) -> Track:
        """An agent that never moves (until it is given a longer track)."""
        return cls(np.array([0.0]), np.array([[x, y, yaw]]), np.array([lift]))

    @classmethod
    def from_path(
        cls,
        waypoints: ArrayLike,
        speed: float,
        *,
        start_time: float = 0.0,
        lift: float = 0.0,
    ) -> Track:
        """Walk through ``waypoints`` at a constant ``speed``, facing the direction of motion.

        Parameters
        ----------
        waypoints : (M, 2) array_like of float
            ``(x, y)`` in metres, M >= 2, consecutive points distinct.
        speed : float
            Metres per second, > 0.
        start_time : float
            Time at which the agent leaves the first waypoint (it waits there before).
        lift : float
            Constant vertical offset of the height interval.
        """
        pts = np.array(waypoints, dtype=np.float64).reshape(-1, 2)
        speed = float(speed)
        if len(pts) < 2:
            raise ParameterError(f"a path needs at least 2 waypoints, got {len(pts)}")
        if not (math.isfinite(speed) and speed > 0.0):
            raise ParameterError(f"speed must be > 0 metres per second, got {speed!r}")
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 0.0):
            raise ParameterError("consecutive path waypoints must differ")
        yaw = np.arctan2(seg[:, 1], seg[:, 0])
        yaw = np.append(yaw, yaw[-1])
        times = float(start_time) + np.concatenate(([0.0], np.cumsum(lengths) / speed))
        return cls(times, np.column_stack((pts, yaw)), np.full(len(pts), float(lift)))

    def at(self, time: float) -> tuple[float, float, float, float]:
        """``(x, y, yaw, lift)`` at ``time`` seconds."""
        t = float(time)
        x = float(np.interp(t, self.times, self.poses[:, 0]))
        y = float(np.interp(t, self.times, self.poses[:, 1]))
        yaw = float(np.interp(t, self.times, self.poses[:, 2]))
        assert self.lifts is not None  # __post_init__ replaces None with zeros
        lift = float(np.interp(t, self.times, self.lifts))
        return x, y, yaw, lift


@dataclass(frozen=True, eq=False)
class Agent:
    """A moving object: a body-frame footprint, a height interval, a track and a class.

    Attributes
    ----------
    footprint : (K, 2) ndarray of float
        Vertices in the body frame (x forward), metres.
    height : (float, float)
        ``(z_min, z_max)`` before the track's lift, metres.
    track : Track
    kind : str
        The agent's class ("human", "robot", "other", ...), for class-aware ground truth.
    name : str
    """

    footprint: np.ndarray
    height: tuple[float, float]
    track: Track
    kind: str = "human"
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "footprint", _polygon(self.footprint, f"footprint of {self.name!r}")
        )
        object.__setattr__(self, "height", _height(self.height, f"height of {self.name!r}"))
        if not isinstance(self.track, Track):
            raise ParameterError(
                f"track of {self.name!r} must be a Track, got {type(self.track).__name__}"
            )
        _check_kind(self.kind, self.name)

    def pose(self, time: float) -> tuple[np.ndarray, tuple[float, float]]:
        """The world footprint (K, 2) and height interval at ``time``."""
        x, y, yaw, lift = self.track.at(time)
        c, s = math.cos(yaw), math.sin(yaw)
        fp = self.footprint
        world = np.column_stack((x + c * fp[:, 0] - s * fp[:, 1], y + s * fp[:, 0] + c * fp[:, 1]))
        return world, (self.height[0] + lift, self.height[1] + lift)


@dataclass(frozen=True, eq=False)
class Scene:
    """A floor plan and its agents on one grid.

    Attributes
    ----------
    geometry : GridGeometry
        The grid everything is rasterised on (the paper's is 160 x 160 cells of 0.15 m).
    static : tuple of StaticObject
    agents : tuple of Agent
    """

    geometry: GridGeometry
    static: tuple[StaticObject, ...] = ()
    agents: tuple[Agent, ...] = ()
    _static_masks: list = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.geometry, GridGeometry):
            raise GeometryError(
                f"geometry must be a GridGeometry, got {type(self.geometry).__name__}"
            )
        object.__setattr__(self, "static", tuple(self.static))
        object.__setattr__(self, "agents", tuple(self.agents))
        for o in self.static:
            if not isinstance(o, StaticObject):
                raise ParameterError(f"static objects must be StaticObject, got {type(o).__name__}")
        for a in self.agents:
            if not isinstance(a, Agent):
                raise ParameterError(f"agents must be Agent, got {type(a).__name__}")
        self._static_masks.extend(polygon_mask(o.footprint, self.geometry) for o in self.static)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The class name of every agent, in agent order."""
        return tuple(a.kind for a in self.agents)

    @property
    def static_kinds(self) -> tuple[str, ...]:
        """The class name of every static object, in order."""
        return tuple(o.kind for o in self.static)

    def static_layers(self) -> list[tuple[np.ndarray, tuple[float, float]]]:
        """``(mask (H, W) bool, (z_min, z_max))`` of every static object."""
        return [(m, o.height) for m, o in zip(self._static_masks, self.static)]

    def agent_layers(self, time: float) -> list[tuple[np.ndarray, tuple[float, float]]]:
        """``(mask (H, W) bool, (z_min, z_max))`` of every agent at ``time``."""
        layers = []
        for a in self.agents:
            world, height = a.pose(time)
            layers.append((polygon_mask(world, self.geometry), height))
        return layers

    def static_occupancy(self) -> np.ndarray:
        """(H, W) bool: cells covered by a static object at any height."""
        occ = np.zeros(self.geometry.shape, dtype=bool)
        for m in self._static_masks:
            occ |= m
        return occ


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """What really is where at one step.

    A cell is occupied when an object covers it at any height (a panel carried at 1 m makes its
    cells non-navigable even if the laser passes under it).

    Attributes
    ----------
    static : (H, W) ndarray of bool
        Cells covered by static objects.
    moving : (H, W) ndarray of bool
        Cells covered by agents now.
    entered : (H, W) ndarray of bool
        Cells an agent has just occupied: ``moving`` now, and neither moving nor static at the
        previous step. Empty at the first step.
    left : (H, W) ndarray of bool
        Cells an agent has just freed: moving at the previous step, and neither moving nor static
        now. Empty at the first step.
    agent_index : (H, W) ndarray of int16
        Which agent covers the cell now (-1 none; the later agent where two overlap).
    previous_agent_index : (H, W) ndarray of int16
        The same at the previous step (all -1 at the first step).
    kinds : tuple of str
        Class name of every agent (index ``i`` of ``agent_index``).
    first : bool
        The first step (no previous step: no event).
    """

    static: np.ndarray
    moving: np.ndarray
    entered: np.ndarray
    left: np.ndarray
    agent_index: np.ndarray
    previous_agent_index: np.ndarray
    kinds: tuple[str, ...] = ()
    first: bool = False

    @property
    def occupied(self) -> np.ndarray:
        """(H, W) bool: static or moving."""
        return self.static | self.moving

    def agents_of(self, kind: str) -> tuple[int, ...]:
        """Indices of the agents of class ``kind``."""
        return tuple(i for i, k in enumerate(self.kinds) if k == kind)

    def moving_by(self, kind: str) -> np.ndarray:
        """(H, W) bool: cells an agent of class ``kind`` covers now."""
        return np.isin(self.agent_index, self.agents_of(kind))

    def entered_by(self, kind: str) -> np.ndarray:
        """(H, W) bool: cells that have just become ``kind``.

        An agent of class ``kind`` covers the cell now, none did at the previous step, and no
        static object covers it. This holds every ``entered`` cell of that class, and also the
        cells that change class without being free in between (a cart's cell taken over by the
        person pushing it has just become "human"), which the class-blind ``entered`` leaves out.
        Empty at the first step.
        """
        if self.first:
            return np.zeros(self.entered.shape, dtype=bool)
        agents = self.agents_of(kind)
        before = np.isin(self.previous_agent_index, agents)
        return np.isin(self.agent_index, agents) & ~before & ~self.static

    def event_elements(self, elements: Sequence[str], *, free: str = "free") -> np.ndarray:
        """(H, W) int8: the frame element each event cell has just become, -1 elsewhere.

        ``entered`` cells get the index of their agent's class in ``elements``, ``left`` cells
        the index of ``free``. An agent whose class is not in ``elements`` gives -1 (no event of
        the frame).

        Parameters
        ----------
        elements : sequence of str
            The frame's element names (``Frame.elements``).
        free : str
            The element a left cell becomes.
        """
        elements = tuple(elements)
        out = np.full(self.entered.shape, -1, dtype=np.int8)
        for k, name in enumerate(elements):
            if name == free:
                out[self.left] = k
            else:
                out[self.entered_by(name)] = k
        return out

    @property
    def entered_labels(self) -> np.ndarray:
        """(H, W) int16: the agent that entered each ``entered`` cell, -1 elsewhere."""
        return np.where(self.entered, self.agent_index, -1).astype(np.int16)

    @property
    def left_labels(self) -> np.ndarray:
        """(H, W) int16: the agent that left each ``left`` cell, -1 elsewhere."""
        return np.where(self.left, self.previous_agent_index, -1).astype(np.int16)


def _agent_index(masks: Sequence[np.ndarray], shape) -> np.ndarray:
    index = np.full(shape, -1, dtype=np.int16)
    for i, m in enumerate(masks):
        index[m] = i
    return index


def ground_truth(
    static: np.ndarray,
    agent_masks: Sequence[np.ndarray],
    previous_agent_masks: Sequence[np.ndarray] | None,
    *,
    kinds: tuple[str, ...] = (),
) -> GroundTruth:
    """Ground truth of one step from the static occupancy and the agents' cells now and before.

    Parameters
    ----------
    static : (H, W) ndarray of bool
    agent_masks : sequence of (H, W) ndarray of bool
        Cells of each agent now.
    previous_agent_masks : sequence of (H, W) ndarray of bool, or None
        Cells of each agent at the previous step; None at the first step.
    kinds : tuple of str
        Class name of each agent.

    Returns
    -------
    GroundTruth
    """
    shape = static.shape
    index = _agent_index(agent_masks, shape)
    moving = index >= 0
    if previous_agent_masks is None:
        empty = np.zeros(shape, dtype=bool)
        previous = np.full(shape, -1, dtype=np.int16)
        return GroundTruth(
            static, moving, empty, empty.copy(), index, previous, tuple(kinds), first=True
        )
    previous = _agent_index(previous_agent_masks, shape)
    was_moving = previous >= 0
    entered = moving & ~was_moving & ~static
    left = was_moving & ~moving & ~static
    return GroundTruth(static, moving, entered, left, index, previous, tuple(kinds))
