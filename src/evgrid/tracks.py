"""Moving objects over time: tracks of the occupied blobs behind the dynamic flags.

The detector's flags on a walking person are intermittent: a leg is flagged *recently occupied*
in the scan it lands in, then it is simply occupied, and the flags come back at the next stride.
Tracking the flags alone breaks. :class:`Tracker` therefore tracks the **occupied blob** behind the
flags, lets the flags only start tracks, and confirms a track when the evidential grid says the
blob moved:

1. **Per-cell memories** (shifted with the rolling window): ``free_run``, the number of
   consecutive steps a cell has been decided free, and ``occupied_weight``, a decayed count of
   the steps it has been decided occupied (``w <- decay * w + occupied`` on every step the cell is
   observed). A cell with ``occupied_weight >= static_weight`` is **long occupied**: static
   structure. A walking person never stays long enough in a cell to reach it.
2. **Measurements.** Occupied cells (``state == occupied``, which under the categorical decision
   is the posterior's decided mass) farther than ``static_margin`` from long-occupied cells are
   linked within ``link_radius`` (a person's two legs) and labelled; blobs larger than
   ``max_extent`` are structure and dropped. Each blob carries its centroid, its number of flagged
   cells (``dynamic``: the conflict pairs' decision) and its number of **cells entered from
   confidently free space**: cells decided free for at least ``free_steps`` consecutive steps
   before this one. A wall that comes into view enters unknown cells, and a flickering wall
   re-enters cells that were occupied most of the time; only a moving object enters free space.
3. **Motion model.** A constant-velocity Kalman filter per track, state ``(x, y, vx, vy)`` in the
   fixed frame, transition ``x' = x + vx dt``; process noise is white acceleration with spectral
   density ``process_noise`` (m² s⁻³): per axis ``Q = q [[dt³/3, dt²/2], [dt²/2, dt]]``;
   measurement noise is isotropic, ``R = measurement_sigma² I`` (the blob centroid moves with the
   legs). A new track starts at its blob with zero velocity and standard deviation
   ``initial_speed_sigma`` on each velocity component.
4. **Association.** Predicted tracks and blobs are paired by
   :func:`scipy.optimize.linear_sum_assignment` on the squared Mahalanobis distance of the
   innovation, plus ``evidence_weight * (1 - motion_evidence)``, where a blob's motion evidence
   is the fraction of its cells that are flagged or entered free space: of two blobs equally near
   a prediction, the one that moved is the continuation. Pairs beyond the chi-square gate
   ``gate`` (2 degrees of freedom) or ``max_distance`` are not allowed.
5. **Births** only from unpaired blobs with at least one flagged cell, farther than
   ``birth_separation`` from every track (a person's second leg does not start a second track).
6. **Confirmation** once a track has ``min_hits`` measurements, has moved ``min_displacement``
   from where it was born, moves at ``min_speed`` or more, and its blob entered free space in
   ``min_free_steps`` steps. A confirmed track stays confirmed.
7. **Ends.** A track without a measurement coasts on its prediction (reported while confirmed)
   and ends after ``max_missed`` consecutive misses; a confirmed track whose speed stays below
   ``min_speed`` for ``stop_steps`` updates has stopped and ends; a tentative track not confirmed
   within ``max_tentative_steps`` ends.

Why not norfair, stonesoup or motpy: the association and the confirmation here read per-cell
evidence of the grid (free-space entry, long-occupied structure, flags), which none of them takes;
the filter itself is the textbook four-state Kalman filter, a few lines of NumPy. Pure: arrays in,
records out; no file is read or written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from evgrid._params import check_choices, option
from evgrid.errors import GeometryError, InputFormatError, ParameterError
from evgrid.grid import GridGeometry, shift_array

__all__ = ["Measurement", "Track", "Tracker", "TrackerParams", "track_ids_for"]

_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True)
class TrackerParams:
    """Configuration of a :class:`Tracker` (see the module docstring for each mechanism)."""

    static_weight: float = option(
        2.0, help="decayed count of occupied steps from which a cell is long occupied (static)")
    occupied_decay: float = option(
        0.95, help="decay per observed step of the long-occupied memory, in (0, 1)")
    static_margin: float = option(
        0.2, help="metres around long-occupied cells where no blob is measured")
    touching: Literal["drop", "cut"] = option(
        "drop", help="a blob joined to long-occupied cells: dropped whole, or cut at the margin")
    forget: Literal["observed", "always"] = option(
        "always", help="the long-occupied memory decays every step, or only when observed")
    free_steps: int = option(
        2, help="consecutive free steps after which a cell is confidently free")
    link_radius: float = option(
        0.15, help="metres within which occupied cells join one blob (a person's legs)")
    max_extent: float = option(
        1.2, help="largest side of a blob's bounding box in metres; larger blobs are structure")
    measurement_sigma: float = option(
        0.1, help="standard deviation of a blob centroid, metres (R = sigma^2 I)")
    process_noise: float = option(
        2.0, help="white-acceleration spectral density q, m^2/s^3")
    initial_speed_sigma: float = option(
        1.0, help="standard deviation of each velocity component of a new track, m/s")
    gate: float = option(
        9.21, help="chi-square gate on the squared Mahalanobis distance (2 dof; 9.21 = 99 %)")
    max_distance: float = option(
        1.0, help="largest distance from a prediction to its blob, metres")
    evidence_weight: float = option(
        2.0, help="association cost added for a blob without motion evidence")
    birth_separation: float = option(
        0.5, help="metres from an existing track within which no track is born")
    min_hits: int = option(3, help="measurements a track needs before it can be confirmed")
    min_displacement: float = option(
        0.3, help="metres a track must move from its birth to be confirmed")
    min_speed: float = option(0.3, help="speed (m/s) below which a track is not moving")
    min_free_steps: int = option(
        2, help="steps whose blob entered confidently free cells, needed to confirm")
    max_missed: int = option(3, help="consecutive steps without a blob after which a track ends")
    stop_steps: int = option(
        5, help="consecutive updates below min_speed after which a confirmed track ends")
    max_tentative_steps: int = option(
        15, help="steps a tentative track may live without being confirmed")
    max_range: float | None = option(
        None, help="ignore blobs farther than this from the sensor, metres (None: no limit)")

    def __post_init__(self) -> None:
        check_choices(self)
        positive = ("static_weight", "measurement_sigma", "process_noise", "initial_speed_sigma",
                    "gate", "max_distance", "max_extent")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
        non_negative = ("static_margin", "link_radius", "evidence_weight", "birth_separation",
                        "min_displacement", "min_speed")
        for name in non_negative:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ParameterError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0.0 < self.occupied_decay < 1.0:
            raise ParameterError(f"occupied_decay must be in (0, 1), got {self.occupied_decay!r}")
        counts = ("free_steps", "min_hits", "min_free_steps", "max_missed", "stop_steps",
                  "max_tentative_steps")
        for name in counts:
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 0:
                raise ParameterError(f"{name} must be an integer >= 0, got {value!r}")
        if self.max_range is not None and not (math.isfinite(self.max_range)
                                                and self.max_range > 0):
            raise ParameterError(f"max_range must be > 0 metres or None, got {self.max_range!r}")


@dataclass(frozen=True)
class Measurement:
    """One blob of occupied cells seen at a step.

    Attributes
    ----------
    x, y : float
        Centroid of the cells' centres in the fixed frame, metres.
    cells : int
        Number of occupied cells.
    flagged : int
        Cells flagged dynamic (recently occupied) in the blob or next to it.
    entered_free : int
        Cells that were confidently free before this step.
    """

    x: float
    y: float
    cells: int
    flagged: int
    entered_free: int

    @property
    def motion_evidence(self) -> float:
        """Fraction of the blob's cells that are flagged or entered free space, in [0, 1]."""
        return min(1.0, max(self.flagged, self.entered_free) / max(self.cells, 1))


@dataclass(frozen=True)
class Track:
    """A tracked object at one step.

    Attributes
    ----------
    id : int
        Unique within a :class:`Tracker`, from 1, never reused.
    x, y : float
        Position in the fixed frame, metres (the filtered estimate).
    vx, vy : float
        Velocity in the fixed frame, m/s.
    age : int
        Steps since the track was born (0 at birth).
    hits : int
        Steps it had a blob.
    missed : int
        Consecutive steps without a blob (0: measured this step).
    confirmed : bool
        Whether it has been confirmed as moving.
    """

    id: int
    x: float
    y: float
    vx: float
    vy: float
    age: int
    hits: int
    missed: int
    confirmed: bool

    @property
    def speed(self) -> float:
        """``hypot(vx, vy)``, m/s."""
        return math.hypot(self.vx, self.vy)


@dataclass(eq=False)
class _State:
    id: int
    mean: np.ndarray  # (4,) x, y, vx, vy
    cov: np.ndarray  # (4, 4)
    born_xy: tuple[float, float]
    age: int = 0
    hits: int = 1
    missed: int = 0
    free_steps: int = 0
    slow_steps: int = 0
    confirmed: bool = False
    max_displacement: float = 0.0
    ended: bool = field(default=False)

    def record(self) -> Track:
        x, y, vx, vy = (float(v) for v in self.mean)
        return Track(self.id, x, y, vx, vy, self.age, self.hits, self.missed, self.confirmed)


def _disk(radius_cells: int) -> np.ndarray:
    r = int(radius_cells)
    rows, cols = np.ogrid[-r:r + 1, -r:r + 1]
    return rows * rows + cols * cols <= r * r


class Tracker:
    """Tracks of moving objects from a detector's steps (see the module docstring).

    Parameters
    ----------
    params : TrackerParams, optional

    Examples
    --------
    A 2 x 2-cell blob that walks one cell (0.1 m) per 0.1 s step across free space:

    >>> geo = GridGeometry(0.1, (20, 40))
    >>> tracker = Tracker()
    >>> for k in range(8):
    ...     state = np.zeros(geo.shape, np.int8)
    ...     state[9:11, 5 + k:7 + k] = 1
    ...     dynamic = np.zeros(geo.shape, bool); dynamic[9:11, 6 + k] = True
    ...     tracks = tracker.update(0.1 * k, geo, state, dynamic)
    >>> [(t.id, round(t.vx, 1), round(t.vy, 1), t.confirmed) for t in tracks]
    [(1, 1.0, 0.0, True)]
    """

    def __init__(self, params: TrackerParams | None = None) -> None:
        if params is None:
            params = TrackerParams()
        if not isinstance(params, TrackerParams):
            raise ParameterError(f"params must be a TrackerParams, got {type(params).__name__}")
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Forget every track and every per-cell memory (ids keep counting up)."""
        self._tracks: list[_State] = []
        self._geometry: GridGeometry | None = None
        self._free_run: np.ndarray | None = None
        self._occupied_weight: np.ndarray | None = None
        self._stamp: float | None = None
        self.measurements: list[Measurement] = []
        self.ended: list[Track] = []
        if not hasattr(self, "_next_id"):
            self._next_id = 1

    @property
    def tracks(self) -> list[Track]:
        """Every live track, tentative or confirmed, by id."""
        return [t.record() for t in self._tracks]

    @property
    def long_occupied(self) -> np.ndarray | None:
        """(H, W) bool: the cells the tracker holds for static structure (None before a step)."""
        if self._occupied_weight is None:
            return None
        return self._occupied_weight >= self.params.static_weight

    # -- per-cell memories ------------------------------------------------------------------

    def _follow(self, geometry: GridGeometry) -> None:
        """Keep the memories on the world cells when the window moves by whole cells."""
        previous = self._geometry
        self._geometry = geometry
        if previous is None or self._free_run is None:
            self._free_run = np.zeros(geometry.shape, np.int32)
            self._occupied_weight = np.zeros(geometry.shape, np.float32)
            return
        if previous == geometry:
            return
        drow = (geometry.origin[1] - previous.origin[1]) / geometry.resolution
        dcol = (geometry.origin[0] - previous.origin[0]) / geometry.resolution
        whole = abs(drow - round(drow)) < 1e-6 and abs(dcol - round(dcol)) < 1e-6
        if (previous.shape == geometry.shape and previous.resolution == geometry.resolution
                and previous.frame_id == geometry.frame_id and whole):
            self._free_run = shift_array(self._free_run, int(round(drow)), int(round(dcol)),
                                         fill=0)
            self._occupied_weight = shift_array(self._occupied_weight, int(round(drow)),
                                                int(round(dcol)), fill=0.0)
        else:  # a new lattice: the memories start over, the tracks (in metres) go on
            self._free_run = np.zeros(geometry.shape, np.int32)
            self._occupied_weight = np.zeros(geometry.shape, np.float32)

    # -- measurements -----------------------------------------------------------------------

    def _measure(self, geometry, occupied, dynamic, was_free, sensor_pose) -> list[Measurement]:
        p = self.params
        res = geometry.resolution
        assert self._occupied_weight is not None  # step() has called _follow()
        static = self._occupied_weight >= p.static_weight
        candidate = occupied.copy()
        near = np.zeros_like(static)
        if static.any():
            margin = int(math.ceil(p.static_margin / res - 1e-9))
            near = ndimage.binary_dilation(static, _disk(margin)) if margin else static
            if p.touching == "cut":
                candidate &= ~near
        if not candidate.any():
            return []
        link = int(math.ceil(p.link_radius / res - 1e-9))
        linked = ndimage.binary_dilation(candidate, _disk(link)) if link else candidate
        labels, count = ndimage.label(linked, structure=_EIGHT)
        if p.touching == "drop" and count:
            touched = np.unique(labels[near & candidate])
            labels[np.isin(labels, touched[touched > 0])] = 0
        labels = np.where(candidate, labels, 0)
        flag_near = ndimage.binary_dilation(dynamic, _EIGHT)
        found = []
        objects = ndimage.find_objects(labels)
        max_cells = int(math.ceil(p.max_extent / res))
        for index, box in enumerate(objects, start=1):
            if box is None:
                continue
            mask = labels[box] == index
            rows, cols = np.nonzero(mask)
            if rows.size == 0:
                continue
            if ((rows.max() - rows.min() + 1) > max_cells
                    or (cols.max() - cols.min() + 1) > max_cells):
                continue
            x, y = geometry.cell_to_world(rows.mean() + box[0].start, cols.mean() + box[1].start)
            if sensor_pose is not None and p.max_range is not None:
                if math.hypot(float(x) - sensor_pose[0], float(y) - sensor_pose[1]) > p.max_range:
                    continue
            found.append(Measurement(
                x=float(x), y=float(y), cells=int(rows.size),
                flagged=int(flag_near[box][mask].sum()),
                entered_free=int(was_free[box][mask].sum()),
            ))
        return found

    # -- the step ---------------------------------------------------------------------------

    def update(
        self,
        stamp: float,
        geometry: GridGeometry,
        state,
        dynamic,
        *,
        sensor_pose=None,
        occupied_index: int = 1,
        free_index: int = 0,
    ) -> list[Track]:
        """Take one detector step and return the confirmed tracks.

        Parameters
        ----------
        stamp : float
            The step's stamp, seconds; must increase from step to step.
        geometry : GridGeometry
            The step's window in the fixed frame (a rolling window moves by whole cells; the
            memories follow it).
        state : (H, W) array_like of int
            The detector's decided state (``res.state``: -1 unknown, else the element index).
            Under the categorical decision (the paper's, READING.md convention 4) this is the
            posterior exactly: the decided element has mass 1.
        dynamic : (H, W) array_like of bool
            The step's recently occupied cells (``res.recently_occupied``): the conflict pairs'
            decision, which alone may start a track.
        sensor_pose : (x, y, yaw), optional, keyword-only
            The first sensor's pose in the fixed frame, for ``max_range``.
        occupied_index, free_index : int, keyword-only
            The frame elements read as occupied and free.

        Returns
        -------
        list of Track
            The confirmed tracks after this step (coasting ones included), by id.

        Raises
        ------
        GeometryError
            ``state`` or ``dynamic`` does not have ``geometry.shape``.
        InputFormatError
            A stamp that does not increase, or a non-finite one.
        """
        p = self.params
        state = np.asarray(state)
        dynamic = np.asarray(dynamic, dtype=bool)
        shape = tuple(geometry.shape)
        for name, array in (("state", state), ("dynamic", dynamic)):
            if array.shape != shape:
                raise GeometryError(f"{name} has shape {array.shape}, the geometry says {shape}")
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise InputFormatError(f"tracker stamp must be finite, got {stamp!r}")
        if self._stamp is not None and stamp <= self._stamp:
            raise InputFormatError(
                f"tracker stamps must increase: {stamp:.6f} s after {self._stamp:.6f} s"
            )
        dt = 0.0 if self._stamp is None else stamp - self._stamp
        self._stamp = stamp
        self._follow(geometry)
        assert self._free_run is not None and self._occupied_weight is not None  # _follow set them
        occupied = state == occupied_index
        free = state == free_index
        observed = state >= 0
        was_free = self._free_run >= max(p.free_steps, 1)
        measurements = self._measure(geometry, occupied, dynamic, was_free, sensor_pose)
        self.measurements = measurements
        # the memories take this step after it was measured against them
        self._free_run = np.where(free, self._free_run + 1, 0).astype(np.int32)
        weight = self._occupied_weight
        decayed = p.occupied_decay * weight + occupied
        if p.forget == "observed":
            decayed = np.where(observed, decayed, weight)
        self._occupied_weight = decayed.astype(np.float32)

        for track in self._tracks:
            track.age += 1
            self._predict(track, dt)
        pairs = self._associate(measurements)
        assigned = set()
        for ti, mi in pairs:
            self._correct(self._tracks[ti], measurements[mi])
            assigned.add(ti)
        for ti, track in enumerate(self._tracks):
            if ti not in assigned:
                track.missed += 1
        used = {mi for _, mi in pairs}
        for mi, m in enumerate(measurements):
            if mi in used or m.flagged == 0:
                continue
            if any(math.hypot(m.x - t.mean[0], m.y - t.mean[1]) < p.birth_separation
                   for t in self._tracks):
                continue
            self._tracks.append(self._birth(m))
        self._confirm_and_end()
        return [t.record() for t in self._tracks if t.confirmed]

    def _predict(self, track: _State, dt: float) -> None:
        q = self.params.process_noise
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q1 = q * np.array([[dt ** 3 / 3.0, dt ** 2 / 2.0], [dt ** 2 / 2.0, dt]])
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = Q1
        Q[np.ix_([1, 3], [1, 3])] = Q1
        track.mean = F @ track.mean
        track.cov = F @ track.cov @ F.T + Q

    def _innovation(self, track: _State, m: Measurement):
        r = self.params.measurement_sigma ** 2
        innovation = np.array([m.x - track.mean[0], m.y - track.mean[1]])
        S = track.cov[:2, :2] + r * np.eye(2)
        return innovation, S

    def _associate(self, measurements: list[Measurement]) -> list[tuple[int, int]]:
        p = self.params
        if not self._tracks or not measurements:
            return []
        big = 1e9
        cost = np.full((len(self._tracks), len(measurements)), big)
        for ti, track in enumerate(self._tracks):
            for mi, m in enumerate(measurements):
                innovation, S = self._innovation(track, m)
                if math.hypot(*innovation) > p.max_distance:
                    continue
                d2 = float(innovation @ np.linalg.solve(S, innovation))
                if d2 > p.gate:
                    continue
                cost[ti, mi] = d2 + p.evidence_weight * (1.0 - m.motion_evidence)
        rows, cols = linear_sum_assignment(cost)
        return [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] < big]

    def _correct(self, track: _State, m: Measurement) -> None:
        innovation, S = self._innovation(track, m)
        H = np.zeros((2, 4))
        H[0, 0] = H[1, 1] = 1.0
        gain = track.cov @ H.T @ np.linalg.inv(S)
        track.mean = track.mean + gain @ innovation
        track.cov = (np.eye(4) - gain @ H) @ track.cov
        track.cov = 0.5 * (track.cov + track.cov.T)
        track.hits += 1
        track.missed = 0
        if m.entered_free > 0:
            track.free_steps += 1
        track.max_displacement = max(
            track.max_displacement,
            math.hypot(track.mean[0] - track.born_xy[0], track.mean[1] - track.born_xy[1]),
        )
        speed = math.hypot(track.mean[2], track.mean[3])
        track.slow_steps = track.slow_steps + 1 if speed < self.params.min_speed else 0

    def _birth(self, m: Measurement) -> _State:
        p = self.params
        cov = np.diag([p.measurement_sigma ** 2] * 2 + [p.initial_speed_sigma ** 2] * 2)
        track = _State(self._next_id, np.array([m.x, m.y, 0.0, 0.0]), cov, (m.x, m.y))
        if m.entered_free > 0:
            track.free_steps = 1
        self._next_id += 1
        return track

    def _confirm_and_end(self) -> None:
        p = self.params
        kept = []
        self.ended = []
        for track in self._tracks:
            speed = math.hypot(track.mean[2], track.mean[3])
            if (not track.confirmed and track.hits >= p.min_hits
                    and track.max_displacement >= p.min_displacement and speed >= p.min_speed
                    and track.free_steps >= p.min_free_steps):
                track.confirmed = True
                track.slow_steps = 0
            over = (track.missed > p.max_missed
                    or (track.confirmed and track.slow_steps >= p.stop_steps)
                    or (not track.confirmed and track.age > p.max_tentative_steps))
            if over:
                self.ended.append(track.record())
            else:
                kept.append(track)
        self._tracks = kept


def track_ids_for(points, tracks, *, radius: float = 0.5) -> list[int | None]:
    """The id of the nearest track within ``radius`` of each point (None: none that near).

    Parameters
    ----------
    points : (N, 2) array_like of float
        Positions in the tracks' frame (for example objects' centroids).
    tracks : sequence of Track
    radius : float, keyword-only
        Metres.

    Returns
    -------
    list of int or None, length N

    Examples
    --------
    >>> t = Track(7, 1.0, 0.0, 0.5, 0.0, 4, 4, 0, True)
    >>> track_ids_for([[1.2, 0.1], [3.0, 0.0]], [t])
    [7, None]
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if not tracks:
        return [None] * len(pts)
    where = np.array([[t.x, t.y] for t in tracks])
    ids = [t.id for t in tracks]
    out: list[int | None] = []
    for x, y in pts:
        d = np.hypot(where[:, 0] - x, where[:, 1] - y)
        k = int(np.argmin(d))
        out.append(ids[k] if d[k] <= radius else None)
    return out
