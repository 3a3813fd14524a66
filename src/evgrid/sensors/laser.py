"""Laser scans and their inverse sensor model: from a sensor_msgs/LaserScan to a sensor grid.

The model is the one gmapping and costmap_2d use, with exact ray traversal: every cell a beam
crosses on its way to the return is free (0), the cell of the return is occupied (100), and the
cells beyond it, or never crossed by any beam, stay unknown (-1). The output is an int8 grid in
nav_msgs/OccupancyGrid values, which :mod:`evgrid.sensors` turns into masses (paper eq. 5).

Return values are read as REP 117 defines them:

==============================  ==========================================================
range value ``r``               meaning and effect on the grid
==============================  ==========================================================
``range_min <= r < range_max``  a return: free up to it, the cell of the return occupied
``+inf``                        no return within ``range_max``: free up to ``range_max``,
                                nothing occupied (``no_return="free"``, the default)
finite ``r >= range_max``       out of range, read as no return (as laser_geometry drops
                                ``r >= range_max`` from its point clouds): same as ``+inf``
``NaN``                         no measurement: the beam contributes nothing
finite ``r < range_min``        invalid reading: the beam contributes nothing
``-inf``                        an object closer than ``range_min``: its position is not
                                known, so the beam contributes nothing
==============================  ==========================================================

When beams of one scan disagree about a cell, occupied wins over free: a thin obstacle that one
beam hits and its neighbour grazes past stays an obstacle.

References
----------
REP 117, "Informational Distance Measurements", https://ros.org/reps/rep-0117.html
J. Amanatides and A. Woo, "A Fast Voxel Traversal Algorithm for Ray Tracing", Eurographics 1987.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np

from evgrid._kernels.raycast import cast_scan
from evgrid.errors import GeometryError, InputFormatError, ParameterError
from evgrid.grid import GridGeometry

__all__ = ["Scan", "SilentBeams", "dropout_limits", "scan_to_grid", "scan_to_points"]


@dataclass(frozen=True, eq=False)
class Scan:
    """One laser scan, with the fields and meaning of sensor_msgs/LaserScan (REP 117).

    Parameters
    ----------
    ranges : (N,) array_like of float
        Range of beam ``i`` in metres, at angle ``angle_min + i * angle_increment`` in the
        sensor frame (x forward, y left, counter-clockwise positive). NaN = no measurement,
        ``+inf`` = no return within ``range_max``, values below ``range_min`` are invalid.
        Stored as a read-only float64 copy.
    angle_min : float
        Angle of the first beam, radians.
    angle_increment : float
        Angle between beams, radians, non-zero (negative for a clockwise scanner).
    range_min, range_max : float
        Valid range interval in metres: ``0 <= range_min < range_max < inf``.
    stamp : float, optional
        Acquisition time in seconds (the header stamp): the time of beam 0.
    frame_id : str, optional
        The sensor's tf frame.
    time_increment : float, optional
        Seconds between beams (LaserScan's ``time_increment``; 0: all beams at ``stamp``).
        Beam ``i`` is taken at ``stamp + i * time_increment``.

    Raises
    ------
    InputFormatError
        When a field is malformed (wrong shape, non-finite angles or limits, zero increment).

    Notes
    -----
    Comparison is by identity (``eq=False``): a scan holds an array.
    """

    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    stamp: float = 0.0
    frame_id: str = ""
    time_increment: float = 0.0

    def __post_init__(self) -> None:
        try:
            ranges = np.array(self.ranges, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InputFormatError(f"scan ranges must be numbers, got {self.ranges!r}") from err
        if ranges.ndim != 1:
            raise InputFormatError(
                f"scan ranges must be a 1-D array (one range per beam), got shape {ranges.shape}"
            )
        ranges.setflags(write=False)
        fields = {}
        for name in ("angle_min", "angle_increment", "range_min", "range_max", "stamp",
                     "time_increment"):
            value = getattr(self, name)
            try:
                fields[name] = float(value)
            except (TypeError, ValueError) as err:
                raise InputFormatError(f"scan {name} must be a number, got {value!r}") from err
            if not math.isfinite(fields[name]):
                raise InputFormatError(f"scan {name} must be finite, got {value!r}")
        if fields["angle_increment"] == 0.0:
            raise InputFormatError("scan angle_increment must be non-zero, got 0")
        if fields["range_min"] < 0.0:
            raise InputFormatError(f"scan range_min must be >= 0, got {self.range_min!r}")
        if not fields["range_max"] > fields["range_min"]:
            raise InputFormatError(
                f"scan range_max must be > range_min, got range_min={self.range_min!r}, "
                f"range_max={self.range_max!r}"
            )
        if not isinstance(self.frame_id, str):
            raise InputFormatError(f"scan frame_id must be a str, got {self.frame_id!r}")
        object.__setattr__(self, "ranges", ranges)
        for name, value in fields.items():
            object.__setattr__(self, name, value)

    @property
    def n_beams(self) -> int:
        """Number of beams ``N``."""
        return int(self.ranges.shape[0])

    @property
    def angle_max(self) -> float:
        """Angle of the last beam, radians (``angle_min + (N - 1) * angle_increment``)."""
        return self.angle_min + (self.n_beams - 1) * self.angle_increment

    @property
    def end_stamp(self) -> float:
        """Time of the last beam: ``stamp + (N - 1) * time_increment``, seconds."""
        return self.stamp + (self.n_beams - 1) * self.time_increment

    @property
    def angles(self) -> np.ndarray:
        """``(N,)`` float64: the angle of every beam in the sensor frame, radians."""
        return self.angle_min + np.arange(self.n_beams) * self.angle_increment

    def returns(self, *, max_range: float | None = None) -> np.ndarray:
        """Which beams have a return: ``range_min <= r < range_max`` (and ``r <= max_range``).

        Parameters
        ----------
        max_range : float, optional
            A further cap in metres; returns beyond it count as no return.

        Returns
        -------
        (N,) ndarray of bool
        """
        limit = _limit(self, max_range)
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return (r >= self.range_min) & (r < self.range_max) & (r <= limit)


def _limit(scan: Scan, max_range: float | None) -> float:
    if max_range is None:
        return scan.range_max
    try:
        value = float(max_range)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"max_range must be a number of metres, got {max_range!r}") from err
    if not (math.isfinite(value) and value > 0.0):
        raise ParameterError(f"max_range must be finite and > 0, got {max_range!r}")
    return min(value, scan.range_max)


def _check_pose(pose) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in pose)
    except (TypeError, ValueError) as err:
        raise GeometryError(f"pose must be (x, y, yaw) numbers, got {pose!r}") from err
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
        raise GeometryError(f"pose must be finite (x, y, yaw), got {pose!r}")
    return x, y, yaw


def _check_scan(scan) -> Scan:
    if not isinstance(scan, Scan):
        raise InputFormatError(f"scan must be an evgrid.sensors.Scan, got {type(scan).__name__}")
    return scan


@overload
def _non_negative(name: str, value, *, allow_none: Literal[False] = ...,
                  allow_inf: bool = ...) -> float: ...


@overload
def _non_negative(name: str, value, *, allow_none: bool, allow_inf: bool = ...) -> float | None: ...


def _non_negative(name: str, value, *, allow_none: bool = False,
                  allow_inf: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"{name} must be a number, got {value!r}") from err
    if not (number >= 0.0 and (math.isfinite(number) or allow_inf)):
        raise ParameterError(f"{name} must be {'' if allow_inf else 'finite and '}>= 0, "
                             f"got {value!r}")
    return number


def scan_to_grid(
    scan: Scan,
    geometry: GridGeometry,
    pose: tuple[float, float, float],
    *,
    max_range: float | None = None,
    no_return: Literal["free", "ignore"] = "free",
    no_return_range: float | None = None,
    silent: np.ndarray | None = None,
    dropout_gap: int = 0,
    hit_margin: float = 0.0,
    grazing_angle: float | None = None,
    normal_gap: float = 0.5,
    end_pose: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """Cast one laser scan into a sensor grid (inverse sensor model with exact ray traversal).

    Each beam is traversed exactly from the sensor's position (the cells of an Amanatides–Woo
    traversal, one major-axis step at a time): every cell whose interior the beam crosses before
    its return is free, the cell that contains the return
    is occupied, and the cells beyond are untouched. Returns are read per REP 117 (see the module
    docstring). Within one scan occupied wins over free. Beams are clipped to the grid: parts
    outside it are dropped and a return outside it marks nothing occupied. The sensor may lie
    outside the grid.

    The options beyond ``no_return`` model real lasers on a moving robot; with their defaults
    the grid is the plain model above. In the order they act:

    - ``end_pose`` deskews: beam ``i`` of ``N`` is cast from the pose interpolated linearly
      (position and shortest-way heading) between ``pose`` (beam 0) and ``end_pose`` (beam
      ``N - 1``), as the laser moved while it swept;
    - ``no_return_range`` and ``silent`` limit what beams without a return clear, and
      ``dropout_gap`` reads a short run of them between two returns as a dropout of the surface
      those returns lie on (:func:`dropout_limits`): they clear only up to ``max(hit_margin, one
      cell)`` before the nearer of the two;
    - ``grazing_angle``: a return whose beam meets the surface more than this angle from the
      surface's normal frees its beam only up to where the beam comes within ``max(hit_margin,
      one cell)`` of the surface, ``max(hit_margin, res) / cos(theta)`` before the return (the
      whole beam once that exceeds its length). The surface's direction at a return is the
      chord between its neighbouring returns (beams ``i - 1`` and ``i + 1``) that lie within
      ``normal_gap`` of it, or the one such neighbour; a return with neither (a chair leg, a
      wall's end) has no normal and is not grazing;
    - ``hit_margin``: no cell whose centre lies within this distance of a return of the scan is
      marked free (it stays unknown unless a return is in it).

    Parameters
    ----------
    scan : Scan
        The scan; its angles and range limits are used as given.
    geometry : GridGeometry
        The output grid.
    pose : tuple of float
        The sensor's ``(x, y, yaw)`` in ``geometry``'s frame at the scan's stamp (metres, radians).
    max_range : float, optional
        Use beams only up to this many metres: returns beyond it count as no return, and a beam
        with no return clears up to ``min(max_range, scan.range_max)``. Default: ``range_max``.
    no_return : {"free", "ignore"}, optional
        What a beam with no return (``+inf``, or a value ``>= range_max`` or ``> max_range``) does:
        ``"free"`` (default, REP 117's meaning) clears the cells up to the limit; ``"ignore"``
        drops the beam, for sensors whose missing returns are unreliable (glass, black surfaces).
    no_return_range : float, optional
        With ``no_return="free"``: a beam with no return clears only this many metres (capped by
        the limit above). Default (None, or ``inf``): up to the limit. 0 is
        ``no_return="ignore"``.
    silent : (N,) array_like of bool, optional
        Beams that clear nothing when they have no return: sectors of the scanner that never
        return (a mount, a window; :class:`SilentBeams` finds them). Their returns still count.
    dropout_gap : int, optional
        Beams, >= 0 (default 0: off): the longest run of beams without a return between two
        returns that is read as a dropout.
    hit_margin : float, optional
        Metres, >= 0 (default 0: off).
    grazing_angle : float, optional
        Degrees from the normal, in (0, 90] (default None, or 90: off).
    normal_gap : float, optional
        Metres, > 0: how near a neighbouring return must be to take part in a normal.
    end_pose : tuple of float, optional
        The sensor's ``(x, y, yaw)`` at ``scan.end_stamp`` (default: ``pose``, no deskewing).

    Returns
    -------
    (H, W) ndarray of int8
        nav_msgs/OccupancyGrid values: -1 unknown, 0 free, 100 occupied.

    Raises
    ------
    InputFormatError
        If ``scan`` is not a :class:`Scan`, or ``silent`` does not have one flag per beam.
    GeometryError
        If ``geometry`` is not a :class:`~evgrid.grid.GridGeometry` or ``pose`` (``end_pose``) is
        not finite.
    ParameterError
        If ``max_range`` is not finite and positive, ``no_return`` is not one of the choices, or
        another option is out of its range.

    Notes
    -----
    Ties (measure-zero cases the reference twin does not count as crossings): a point on a cell
    boundary belongs to the cell with the larger index, as :meth:`GridGeometry.world_to_cell`
    says. So a beam through an exact cell corner also frees the cell beside the corner on the
    larger-index side of its minor axis (rows for a beam closer to the x axis, columns for one
    closer to the y axis), and a beam running exactly along a cell boundary frees the cells on
    its larger-index side.

    Speed: one iteration per cell along the beam's major axis (at most two writes), compiled with
    Numba; a 1081-beam, 30 m scan into a 1300 x 1300 grid at 0.05 m takes about 0.6 ms on one
    core after the first call has compiled (or loaded from cache) the kernel.

    Examples
    --------
    >>> g = GridGeometry(resolution=1.0, shape=(1, 5))
    >>> scan = Scan(np.array([3.0]), angle_min=0.0, angle_increment=0.1, range_min=0.1,
    ...             range_max=10.0)
    >>> scan_to_grid(scan, g, (0.5, 0.5, 0.0))
    array([[  0,   0,   0, 100,  -1]], dtype=int8)
    >>> scan_to_grid(scan, g, (0.5, 0.5, 0.0), hit_margin=1.5)  # no free within 1.5 m of x = 3.5
    array([[  0,   0,  -1, 100,  -1]], dtype=int8)
    """
    scan = _check_scan(scan)
    if not isinstance(geometry, GridGeometry):
        raise GeometryError(f"geometry must be a GridGeometry, got {type(geometry).__name__}")
    x, y, yaw = _check_pose(pose)
    limit = _limit(scan, max_range)
    if no_return not in ("free", "ignore"):
        raise ParameterError(f"no_return must be 'free' or 'ignore', got {no_return!r}")
    clear = _non_negative("no_return_range", no_return_range, allow_none=True, allow_inf=True)
    margin = _non_negative("hit_margin", hit_margin)
    grazing_cos = 0.0
    if grazing_angle is not None:
        angle = _non_negative("grazing_angle", grazing_angle)
        if not 0.0 < angle <= 90.0:
            raise ParameterError(f"grazing_angle must be in (0, 90] degrees, got {grazing_angle!r}")
        if angle < 90.0:  # nothing meets a surface beyond 90 degrees: 90 is off
            grazing_cos = math.cos(math.radians(angle))
    gap = _non_negative("normal_gap", normal_gap)
    if not (isinstance(dropout_gap, (int, np.integer)) and dropout_gap >= 0):
        raise ParameterError(f"dropout_gap must be an integer >= 0 beams, got {dropout_gap!r}")
    beam_clear = (dropout_limits(scan, int(dropout_gap), max(margin, geometry.resolution),
                                 max_range=limit) if dropout_gap else None)
    if silent is None:
        silent_beams = np.zeros(scan.n_beams, dtype=np.bool_)
    else:
        silent_beams = np.ascontiguousarray(silent, dtype=np.bool_)
        if silent_beams.shape != (scan.n_beams,):
            raise InputFormatError(
                f"silent needs one flag per beam ({scan.n_beams}), got shape {silent_beams.shape}"
            )
    du = dv = dyaw = 0.0
    if end_pose is not None and scan.n_beams > 1:
        x1, y1, yaw1 = _check_pose(end_pose)
        steps = scan.n_beams - 1
        du, dv = (x1 - x) / steps, (y1 - y) / steps
        dyaw = float(math.remainder(yaw1 - yaw, 2.0 * math.pi)) / steps
    elif end_pose is not None:
        _check_pose(end_pose)
    out = np.full(geometry.shape, -1, dtype=np.int8)
    cells_per_metre = 1.0 / geometry.resolution
    cast_scan(
        out,
        scan.ranges,
        scan.angle_min,
        scan.angle_increment,
        scan.range_min,
        scan.range_max,
        limit,
        no_return == "free",
        (x - geometry.origin[0]) * cells_per_metre,
        (y - geometry.origin[1]) * cells_per_metre,
        yaw,
        cells_per_metre,
        math.inf if clear is None else clear,
        silent_beams,
        du * cells_per_metre,
        dv * cells_per_metre,
        dyaw,
        margin * cells_per_metre,
        grazing_cos,
        gap * cells_per_metre,
        beam_clear,
    )
    return out


def dropout_limits(scan: Scan, gap: int, stop: float, *,
                   max_range: float | None = None) -> np.ndarray:
    """How far each beam without a return may clear when it lies in a dropout between returns.

    A real laser loses returns on dark, shiny or distant surfaces, a few beams at a time, and
    reports them as ``+inf`` (no return). REP 117 reads them as free up to ``range_max``; but a
    run of at most ``gap`` such beams between two beams that return (beams ``i`` and ``j``,
    ``j - i - 1 <= gap``) most likely lost the surface its neighbours hit, so the beams of the
    run clear only up to ``min(r_i, r_j) - stop``. Without the limit, a dropout on a person, a
    chair or a wall frees cells that are occupied, and the next scan that hits them flags them
    recently occupied. NaN and invalid beams in the run count as beams without a return. Runs
    longer than ``gap`` (a doorway, a corridor's axis, a sector that never returns) are not
    limited.

    Parameters
    ----------
    scan : Scan
    gap : int
        Beams, >= 0 (0: no limits).
    stop : float
        Metres kept clear of the nearer return.
    max_range : float, optional
        Returns beyond it count as no return (as in :func:`scan_to_grid`).

    Returns
    -------
    (N,) ndarray of float64
        The limit in metres for each beam of a dropout (0 or more), ``inf`` for every other beam.

    Examples
    --------
    >>> scan = Scan(np.array([2.0, np.inf, np.inf, 3.0, np.inf, 1.0]), angle_min=0.0,
    ...             angle_increment=0.01, range_min=0.1, range_max=10.0)
    >>> dropout_limits(scan, 2, 0.5).tolist()
    [inf, 1.5, 1.5, inf, 0.5, inf]
    >>> dropout_limits(scan, 1, 0.5).tolist()  # the run of two is longer than the gap
    [inf, inf, inf, inf, 0.5, inf]
    """
    scan = _check_scan(scan)
    out = np.full(scan.n_beams, np.inf)
    if gap <= 0 or scan.n_beams < 3:
        return out
    hit = scan.returns(max_range=max_range)
    index = np.arange(scan.n_beams)
    before = np.maximum.accumulate(np.where(hit, index, -1))
    after = np.minimum.accumulate(np.where(hit, index, scan.n_beams)[::-1])[::-1]
    inside = ~hit & (before >= 0) & (after < scan.n_beams) & (after - before - 1 <= gap)
    nearer = np.minimum(scan.ranges[np.clip(before, 0, None)],
                        scan.ranges[np.clip(after, None, scan.n_beams - 1)])
    out[inside] = np.maximum(nearer[inside] - stop, 0.0)
    return out


class SilentBeams:
    """Finds a scanner's silent sectors: beams that have not returned for a while.

    A real laser often has sectors that never return (the robot's own frame in view, a window,
    the sky through a doorway); REP 117 reads their ``+inf`` as free space to ``range_max``, a
    wedge of "free" that sweeps across walls, furniture and people as the robot turns. The mask
    from :meth:`update` is ``scan_to_grid``'s ``silent``. "A while" is either or both of

    - ``window``: the last ``window`` scans had no return on the beam;
    - ``turn``: the sensor's heading swept through at least ``turn`` degrees (the span of its
      headings, unwrapped) since the beam's last return. A beam along a corridor's axis may not
      return for many scans while the robot drives straight, but it returns once the robot
      turns; a beam that meets the robot's own frame never does. A robot that does not turn
      never marks a beam silent this way.

    The counts restart when the number of beams changes.

    Parameters
    ----------
    window : int, optional
        Scans, >= 1.
    turn : float, optional, keyword-only
        Degrees, > 0; :meth:`update` then needs each scan's heading.

    Examples
    --------
    >>> finder = SilentBeams(window=2)
    >>> scan = lambda r: Scan(r, angle_min=0.0, angle_increment=0.1, range_min=0.1, range_max=5.0)
    >>> finder.update(scan([np.inf, 1.0])).tolist()
    [False, False]
    >>> finder.update(scan([np.inf, np.inf])).tolist()
    [True, False]
    >>> turning = SilentBeams(turn=45.0)
    >>> turning.update(scan([np.inf, 1.0]), heading=0.0).tolist()
    [False, False]
    >>> turning.update(scan([np.inf, 1.0]), heading=math.radians(30)).tolist()
    [False, False]
    >>> turning.update(scan([np.inf, np.inf]), heading=math.radians(50)).tolist()  # 50 and 20
    [True, False]
    """

    def __init__(self, window: int | None = None, *, turn: float | None = None) -> None:
        if window is None and turn is None:
            raise ParameterError("SilentBeams needs a window (scans) or a turn (degrees)")
        if window is not None and (int(window) != window or window < 1):
            raise ParameterError(f"window must be an integer >= 1 scans, got {window!r}")
        if turn is not None and not (isinstance(turn, (int, float)) and 0.0 < turn < math.inf):
            raise ParameterError(f"turn must be a number of degrees > 0, got {turn!r}")
        self.window = None if window is None else int(window)
        self.turn = None if turn is None else float(turn)
        self._since = np.zeros(0, dtype=np.int64)
        self._low = np.zeros(0)
        self._high = np.zeros(0)
        self._heading: float | None = None  # unwrapped
        self._last: float = 0.0

    def update(self, scan: Scan, *, heading: float | None = None) -> np.ndarray:
        """Count this scan and return the ``(N,)`` bool mask of silent beams.

        Parameters
        ----------
        scan : Scan
        heading : float, optional, keyword-only
            The sensor's heading at the scan, radians (needed with ``turn``).
        """
        scan = _check_scan(scan)
        if self.turn is not None:
            if heading is None or not math.isfinite(float(heading)):
                raise ParameterError(f"SilentBeams with turn needs a finite heading, got "
                                     f"{heading!r}")
            if self._heading is None:
                self._heading = float(heading)
            else:
                self._heading += math.remainder(float(heading) - self._last, 2.0 * math.pi)
            self._last = float(heading)
        if self._since.shape != (scan.n_beams,):
            self._since = np.zeros(scan.n_beams, dtype=np.int64)
            self._low = np.full(scan.n_beams, self._heading or 0.0)
            self._high = self._low.copy()
        returned = scan.returns()
        self._since += 1
        self._since[returned] = 0
        silent = np.zeros(scan.n_beams, dtype=np.bool_)
        if self.window is not None:
            silent |= self._since >= self.window
        if self.turn is not None:
            assert self._heading is not None  # set above
            np.minimum(self._low, self._heading, out=self._low)
            np.maximum(self._high, self._heading, out=self._high)
            self._low[returned] = self._high[returned] = self._heading
            silent |= self._high - self._low >= math.radians(self.turn)
        return silent


def scan_to_points(
    scan: Scan,
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    *,
    max_range: float | None = None,
) -> np.ndarray:
    """The returns of a scan as points in the pose's frame.

    Only beams with a return count (``range_min <= r < range_max``, and ``r <= max_range``);
    NaN, infinite and out-of-range values are dropped.

    Parameters
    ----------
    scan : Scan
        The scan.
    pose : tuple of float, optional
        The sensor's ``(x, y, yaw)`` in the target frame; default the sensor frame itself.
    max_range : float, optional
        Drop returns beyond this many metres.

    Returns
    -------
    (M, 2) ndarray of float64
        ``(x, y)`` of the M returns in metres, in beam order.
    """
    scan = _check_scan(scan)
    x, y, yaw = _check_pose(pose)
    keep = scan.returns(max_range=max_range)
    r = scan.ranges[keep]
    angles = yaw + scan.angles[keep]
    return np.column_stack((x + r * np.cos(angles), y + r * np.sin(angles)))
