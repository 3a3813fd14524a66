"""Simulated range sensors: a planar laser and an RGB-D camera's virtual scan, by exact ray casting.

A :class:`RangeSensor` has a pose, a horizontal field of view, an angular step, range limits and a
vertical model. The vertical model says which heights the sensor sees at a distance ``d``:

* a planar laser at height ``z`` sees only the plane ``z`` (``vertical_fov = 0``);
* an RGB-D camera at height ``z`` with vertical field of view ``v`` sees
  ``[z - d tan(v/2), z + d tan(v/2)]``, clipped to the height band its virtual scan keeps (as
  ``pointcloud_to_laserscan``'s ``min_height``/``max_height``), so the band it sees grows with
  distance.

A cell blocks a sensor's beam when an object covers it with a height interval that meets the band
the sensor sees at that cell's distance (measured to the cell centre). Beams are traversed exactly
through the grid (every cell whose interior a beam crosses, in order), so the simulated range is
the distance to the middle of the beam's chord through the first blocking cell: objects are sets
of cells, and a surface somewhere inside the cell is best placed at the chord's middle (placing it
on the cell's boundary would let any negative range noise, however small, move the return into the
free cell in front).

Readings follow REP 117 like a real driver: ``+inf`` when nothing is hit within ``range_max``, NaN
for a dropout (no measurement), and the true (too short) distance for an object closer than
``range_min`` and for the masked sector (the robot's own body), which readers treat as invalid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from evgrid.errors import ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan

__all__ = [
    "RangeSensor",
    "blocked_cells",
    "blocking_objects",
    "cast_ranges",
    "common_field_of_view",
    "field_of_view",
    "laser",
    "rgbd_camera",
    "simulate_scan",
]


@dataclass(frozen=True)
class RangeSensor:
    """A range sensor in the scene: where it is, what it covers and what it sees in height.

    Attributes
    ----------
    name : str
        Also the scan's ``frame_id``.
    pose : (float, float, float)
        ``(x, y, yaw)`` in the scene's frame (metres, radians); the field of view is centred on yaw.
    fov : float
        Horizontal field of view, radians, in (0, 2 pi].
    angle_increment : float
        Angle between beams, radians, > 0.
    range_min, range_max : float
        Valid range interval, metres.
    height : float
        Mounting height above the floor, metres.
    vertical_fov : float
        Vertical field of view, radians; 0 for a planar laser.
    band : (float, float)
        Heights the scan keeps (``pointcloud_to_laserscan`` min/max height), metres.
    masked : tuple of (float, float)
        Sensor-frame angle intervals (radians) hidden by the robot's body: those beams return
        a range below ``range_min``.
    range_noise : float
        Standard deviation of Gaussian range noise, metres (0: exact).
    dropout : float
        Probability that a beam returns NaN (no measurement).
    """

    name: str
    pose: tuple[float, float, float]
    fov: float
    angle_increment: float
    range_min: float
    range_max: float
    height: float
    vertical_fov: float = 0.0
    band: tuple[float, float] = (0.0, math.inf)
    masked: tuple[tuple[float, float], ...] = ()
    range_noise: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        try:
            x, y, yaw = (float(v) for v in self.pose)
        except (TypeError, ValueError):
            raise ParameterError(
                f"sensor {self.name!r}: pose must be (x, y, yaw), got {self.pose!r}"
            ) from None
        object.__setattr__(self, "pose", (x, y, yaw))
        checks = (
            ("fov", 0.0 < self.fov <= 2 * math.pi + 1e-12, "in (0, 2 pi]"),
            ("angle_increment", 0.0 < self.angle_increment < self.fov, "in (0, fov)"),
            ("range_min", 0.0 <= self.range_min < self.range_max, ">= 0 and < range_max"),
            ("range_max", math.isfinite(self.range_max), "finite"),
            ("vertical_fov", 0.0 <= self.vertical_fov < math.pi, "in [0, pi)"),
            ("range_noise", self.range_noise >= 0.0, ">= 0"),
            ("dropout", 0.0 <= self.dropout < 1.0, "in [0, 1)"),
        )
        for field_name, ok, allowed in checks:
            if not ok:
                raise ParameterError(
                    f"sensor {self.name!r}: {field_name} must be {allowed}, "
                    f"got {getattr(self, field_name)!r}"
                )
        lo, hi = (float(v) for v in self.band)
        if not lo <= hi:
            raise ParameterError(
                f"sensor {self.name!r}: band must be (low, high), got {self.band!r}"
            )
        object.__setattr__(self, "band", (lo, hi))
        object.__setattr__(self, "masked", tuple((float(a), float(b)) for a, b in self.masked))

    @property
    def n_beams(self) -> int:
        """Number of beams: the field of view divided by the step, end beams included."""
        return int(math.floor(self.fov / self.angle_increment + 1e-9)) + 1

    @property
    def angle_min(self) -> float:
        """Sensor-frame angle of the first beam (the field of view is centred on the heading)."""
        return -0.5 * (self.n_beams - 1) * self.angle_increment

    def angles(self) -> np.ndarray:
        """(N,) sensor-frame beam angles, radians."""
        return self.angle_min + np.arange(self.n_beams) * self.angle_increment

    def seen_band(self, distance) -> tuple[np.ndarray, np.ndarray]:
        """The height interval ``(low, high)`` the sensor sees at ``distance`` metres.

        Parameters
        ----------
        distance : array_like of float

        Returns
        -------
        low, high : ndarray of float
            Empty where ``low > high``.
        """
        d = np.asarray(distance, dtype=np.float64)
        half = d * math.tan(0.5 * self.vertical_fov)
        return np.maximum(self.height - half, self.band[0]), np.minimum(
            self.height + half, self.band[1]
        )

    def is_masked(self, angles) -> np.ndarray:
        """Whether sensor-frame ``angles`` fall in a masked sector."""
        a = np.asarray(angles, dtype=np.float64)
        out = np.zeros(a.shape, dtype=bool)
        for lo, hi in self.masked:
            out |= (a >= lo) & (a <= hi)
        return out


def laser(
    pose: tuple[float, float, float],
    *,
    name: str = "laser",
    fov: float = math.radians(270.0),
    angle_increment: float = math.radians(0.25),
    range_min: float = 0.1,
    range_max: float = 30.0,
    height: float = 0.3,
    masked: tuple[tuple[float, float], ...] = ((math.radians(100.0), math.radians(135.0)),),
    range_noise: float = 0.0,
    dropout: float = 0.0,
) -> RangeSensor:
    """The paper's laser: a Hokuyo UTM-30LX, 270 deg in a plane 0.3 m high, part of it masked.

    The default masked sector (100 to 135 deg, to the rear left) stands for the robot's mast.
    """
    return RangeSensor(
        name=name,
        pose=pose,
        fov=fov,
        angle_increment=angle_increment,
        range_min=range_min,
        range_max=range_max,
        height=height,
        vertical_fov=0.0,
        band=(0.0, math.inf),
        masked=masked,
        range_noise=range_noise,
        dropout=dropout,
    )


def rgbd_camera(
    pose: tuple[float, float, float],
    *,
    name: str = "camera",
    fov: float = math.radians(60.0),
    angle_increment: float = math.radians(60.0) / 320,
    range_min: float = 0.5,
    range_max: float = 8.0,
    height: float = 0.45,
    vertical_fov: float = math.radians(50.0),
    band: tuple[float, float] = (0.05, 2.0),
    range_noise: float = 0.0,
    dropout: float = 0.0,
) -> RangeSensor:
    """The paper's RGB-D camera (an Orbbec Astra) as a virtual scan: 60 deg, 0.5-8 m, 50 deg tall.

    Its virtual scan (``pointcloud_to_laserscan``) keeps points between 0.05 m (above the floor)
    and 2 m; within that band the camera sees ``height +- d tan(25 deg)`` at distance ``d``.
    """
    return RangeSensor(
        name=name,
        pose=pose,
        fov=fov,
        angle_increment=angle_increment,
        range_min=range_min,
        range_max=range_max,
        height=height,
        vertical_fov=vertical_fov,
        band=band,
        range_noise=range_noise,
        dropout=dropout,
    )


def _cell_distances(sensor: RangeSensor, geometry: GridGeometry) -> tuple[np.ndarray, np.ndarray]:
    x, y = geometry.cell_centers()
    dx, dy = x - sensor.pose[0], y - sensor.pose[1]
    bearing = np.angle(np.exp(1j * (np.arctan2(dy, dx) - sensor.pose[2])))
    return np.hypot(dx, dy), bearing


def field_of_view(sensor: RangeSensor, geometry: GridGeometry) -> np.ndarray:
    """Cells whose centre lies in the sensor's horizontal field of view and range limits.

    Occlusion is not taken into account: this is where the sensor *could* see.

    Returns
    -------
    (H, W) ndarray of bool
    """
    distance, bearing = _cell_distances(sensor, geometry)
    half = 0.5 * (sensor.n_beams - 1) * sensor.angle_increment
    return (
        (np.abs(bearing) <= half)
        & ~sensor.is_masked(bearing)
        & (distance >= sensor.range_min)
        & (distance <= sensor.range_max)
    )


def common_field_of_view(sensors: Sequence[RangeSensor], geometry: GridGeometry) -> np.ndarray:
    """(H, W) bool: cells in every sensor's :func:`field_of_view`."""
    out = np.ones(geometry.shape, dtype=bool)
    for s in sensors:
        out &= field_of_view(s, geometry)
    return out


def blocked_cells(
    sensor: RangeSensor,
    geometry: GridGeometry,
    layers: Sequence[tuple[np.ndarray, tuple[float, float]]],
) -> np.ndarray:
    """Cells that stop the sensor's beams: an object there meets the height band the sensor sees.

    Parameters
    ----------
    sensor : RangeSensor
    geometry : GridGeometry
    layers : sequence of ((H, W) bool, (z_min, z_max))
        Objects' cells and height intervals (:meth:`Scene.static_layers`,
        :meth:`Scene.agent_layers`).

    Returns
    -------
    (H, W) ndarray of bool
    """
    return blocking_objects(sensor, geometry, layers) >= 0


def blocking_objects(
    sensor: RangeSensor,
    geometry: GridGeometry,
    layers: Sequence[tuple[np.ndarray, tuple[float, float]]],
) -> np.ndarray:
    """Which object stops the sensor's beams in each cell (:func:`blocked_cells`, with names).

    Parameters
    ----------
    sensor : RangeSensor
    geometry : GridGeometry
    layers : sequence of ((H, W) bool, (z_min, z_max))
        Objects' cells and height intervals; a later layer wins where two overlap.

    Returns
    -------
    (H, W) ndarray of int16
        Index into ``layers`` of the object that blocks the cell, -1 where nothing does.
        ``blocking_objects(...) >= 0`` equals :func:`blocked_cells`.
    """
    distance, _ = _cell_distances(sensor, geometry)
    low, high = sensor.seen_band(distance)
    index = np.full(geometry.shape, -1, dtype=np.int16)
    for i, (mask, (z_lo, z_hi)) in enumerate(layers):
        index[mask & (z_lo <= high) & (z_hi >= low)] = i
    return index


def cast_ranges(
    blocked: np.ndarray,
    geometry: GridGeometry,
    origin: tuple[float, float],
    angles: np.ndarray,
    max_range: float,
    *,
    return_cells: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from ``origin`` to the first blocked cell along each direction (exact traversal).

    Every beam is cut at the grid lines it crosses (all at once, vectorised); the cell of each
    piece is the one containing the piece's midpoint, so cells a beam only touches at a corner
    are never counted as crossed.

    Parameters
    ----------
    blocked : (H, W) ndarray of bool
    geometry : GridGeometry
    origin : (float, float)
        Beam origin ``(x, y)`` in metres.
    angles : (N,) ndarray of float
        World-frame beam directions, radians.
    max_range : float
        Longest beam, metres.
    return_cells : bool
        Also return the hit cells (to look up what was hit, e.g. a classifier's label).

    Returns
    -------
    ranges : (N,) ndarray of float64
        Metres to the middle of the beam's chord through the first blocked cell, ``inf`` where
        none is hit within ``max_range`` or inside the grid.
    rows, cols : (N,) ndarray of int64
        Only with ``return_cells``: the hit cell of each beam, -1 where none.
    """
    res = geometry.resolution
    h, w = geometry.shape
    u0 = (origin[0] - geometry.origin[0]) / res
    v0 = (origin[1] - geometry.origin[1]) / res
    t_max = max_range / res
    angles = np.asarray(angles, dtype=np.float64)
    du, dv = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tu = (np.arange(w + 1)[None, :] - u0) / du[:, None]
        tv = (np.arange(h + 1)[None, :] - v0) / dv[:, None]
    t = np.concatenate(
        (np.zeros((len(angles), 1)), tu, tv, np.full((len(angles), 1), t_max)), axis=1
    )
    beyond = t_max + 1.0  # finite stand-in for crossings outside [0, t_max]
    t = np.where((t >= 0.0) & (t <= t_max), t, beyond)  # NaN and inf compare False
    t.sort(axis=1)
    start, end = t[:, :-1], t[:, 1:]
    piece = (end <= t_max) & (end - start > 1e-12)
    mid = 0.5 * (start + end)
    col = np.floor(u0 + mid * du[:, None]).astype(np.int64)
    row = np.floor(v0 + mid * dv[:, None]).astype(np.int64)
    inside = piece & (row >= 0) & (row < h) & (col >= 0) & (col < w)
    hit = inside & blocked[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)]
    first = np.argmax(hit, axis=1)
    beams = np.arange(len(angles))
    any_hit = hit[beams, first]
    t_hit = 0.5 * (start[beams, first] + end[beams, first])
    ranges = np.where(any_hit, t_hit * res, np.inf)
    if not return_cells:
        return ranges
    hit_rows = np.where(any_hit, row[beams, first], -1)
    hit_cols = np.where(any_hit, col[beams, first], -1)
    return ranges, hit_rows, hit_cols


@overload
def simulate_scan(
    sensor: RangeSensor,
    blocked: np.ndarray,
    geometry: GridGeometry,
    *,
    stamp: float = ...,
    rng: np.random.Generator | None = ...,
    return_cells: Literal[False] = ...,
) -> Scan: ...


@overload
def simulate_scan(
    sensor: RangeSensor,
    blocked: np.ndarray,
    geometry: GridGeometry,
    *,
    stamp: float = ...,
    rng: np.random.Generator | None = ...,
    return_cells: Literal[True],
) -> tuple[Scan, np.ndarray, np.ndarray]: ...


def simulate_scan(
    sensor: RangeSensor,
    blocked: np.ndarray,
    geometry: GridGeometry,
    *,
    stamp: float = 0.0,
    rng: np.random.Generator | None = None,
    return_cells: bool = False,
) -> Scan | tuple[Scan, np.ndarray, np.ndarray]:
    """One scan of ``sensor`` through the blocking cells, with its noise and dropouts.

    Parameters
    ----------
    sensor : RangeSensor
    blocked : (H, W) ndarray of bool
        From :func:`blocked_cells`.
    geometry : GridGeometry
    stamp : float
        The scan's stamp, seconds.
    rng : numpy.random.Generator, optional
        Source of the noise and dropouts; required when the sensor has either.
    return_cells : bool
        Also return the cell each beam really hit (before noise), to look up what it hit.

    Returns
    -------
    Scan
        REP 117 values: ``+inf`` no return within ``range_max``, NaN dropout, below ``range_min``
        for an object too close or a masked beam.
    rows, cols : (N,) ndarray of int64
        Only with ``return_cells``: the hit cell of each beam, -1 where none (whatever the
        beam's reading then says).
    """
    local = sensor.angles()
    ranges, rows, cols = cast_ranges(
        blocked,
        geometry,
        sensor.pose[:2],
        local + sensor.pose[2],
        sensor.range_max,
        return_cells=True,
    )
    if sensor.range_noise > 0.0 or sensor.dropout > 0.0:
        if rng is None:
            raise ParameterError(f"sensor {sensor.name!r} has noise or dropouts: pass rng=")
        finite = np.isfinite(ranges)
        if sensor.range_noise > 0.0:
            noisy = ranges + rng.normal(0.0, sensor.range_noise, size=ranges.shape)
            ranges = np.where(finite, np.maximum(noisy, 0.0), ranges)
        if sensor.dropout > 0.0:
            ranges = np.where(rng.random(ranges.shape) < sensor.dropout, np.nan, ranges)
    ranges = np.where(ranges >= sensor.range_max, np.inf, ranges)
    body = 0.5 * sensor.range_min if sensor.range_min > 0.0 else np.nan  # the robot's own body
    ranges = np.where(sensor.is_masked(local), body, ranges)
    scan = Scan(
        ranges=ranges,
        angle_min=sensor.angle_min,
        angle_increment=sensor.angle_increment,
        range_min=sensor.range_min,
        range_max=sensor.range_max,
        stamp=stamp,
        frame_id=sensor.name,
    )
    return (scan, rows, cols) if return_cells else scan
