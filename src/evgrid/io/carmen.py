"""CARMEN text logs (plain or gzip): ``FLASER`` scans with their poses, and ``ODOM``.

Line formats (the old CARMEN front-laser format that the Radish logs use)::

    FLASER num_readings r_0 .. r_{n-1} x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp
    PARAM name value ...

``x y theta`` of FLASER is the laser's pose in the world; in a "corrected" log (such as the Intel
Research Lab one in ``../shared/data/carmen``) these are the SLAM-corrected poses, and
``odom_*`` the raw odometry. Beam geometry follows CARMEN's guess for old logs
(``carmen_laser_guess_fov`` / ``..._angle_increment``): 180 or 181 readings span the front
half-plane from -90° in steps of 1° (so 180 readings end at +89°); for other counts the readings
are spread evenly over 180°. SICK scanners report "no return" as their maximum reading (81.83 m in
the Intel log), so readings at or above ``max_range`` become ``+inf`` (REP 117: no return within
range_max). Other lines (NEFF, SYNC, RLASER, comments) are skipped. Lines keep the file's order;
their IPC stamps can go backwards (FLASER four times in the Intel log, ODOM 2512 times).

ODOM lines out of order are handled as ROS's tf2 buffer handles late transforms
(``tf2::TimeCache::insertData``): a line stamped at most :data:`ODOM_CACHE_TIME` before the
newest line above it is sorted in by its stamp; an older one is dropped
(:attr:`CarmenLog.odom_dropped`). In the Intel log the 1602 late lines are IPC jitter (at most
0.9 s); the 910 dropped ones are the line that follows each FLASER line, which repeats the
corrected pose with a stamp of 0 (841 of them) or another stray value (69: 1.51, 81.83, ...).

:func:`read_carmen` holds a log whole; :func:`index_carmen` (what ``evgrid run`` reads) keeps a
few numbers per FLASER line and none per ODOM line, and places the scans on the ODOM lines in a
second pass over a sliding window of them, with the same poses bit for bit.
"""  # noqa: E501 -- the FLASER record format above is quoted verbatim, on one line

from __future__ import annotations

import gzip
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evgrid.errors import InputFormatError, ParameterError

#: Readings at or above this (m) mean no return; each scan's ``range_max`` (the Intel log's
#: no-return value is 81.83 m).
DEFAULT_MAX_RANGE = 80.0

#: How far (s) an ODOM line's stamp may lie before the newest stamp above it and still be sorted
#: in; older lines are dropped. tf2's rule, with its buffer's default cache time (10 s).
ODOM_CACHE_TIME = 10.0

__all__ = [
    "ODOM_CACHE_TIME",
    "CarmenIndex",
    "CarmenLaser",
    "CarmenLog",
    "CarmenOdom",
    "index_carmen",
    "iter_carmen",
    "odom_out_of_order",
    "read_carmen",
]


@dataclass(frozen=True)
class CarmenLog:
    """A CARMEN log's laser scans and odometry.

    Attributes
    ----------
    scans : tuple of Scan
        One per FLASER line, in file order, ``frame_id="laser"`` (none when read with
        ``ranges=False``).
    laser_poses : (N, 3) ndarray of float64
        ``(x, y, theta)`` of the laser in the world frame at each scan (FLASER's ``x y theta``).
    odom_poses : (N, 3) ndarray of float64
        FLASER's ``odom_x odom_y odom_theta``.
    odom_stamps : (M,) ndarray of float64
        Stamps of the ODOM lines, in file order (they can go backwards:
        :attr:`odom_dropped`).
    odom : (M, 3) ndarray of float64
        ``(x, y, theta)`` of the ODOM lines.
    params : dict of str to str
        PARAM lines.
    scan_stamps : (N,) ndarray of float64, optional
        Stamps of the FLASER lines (:attr:`stamps`; from the scans when not given).
    """

    scans: tuple
    laser_poses: np.ndarray = field(repr=False)
    odom_poses: np.ndarray = field(repr=False)
    odom_stamps: np.ndarray = field(repr=False)
    odom: np.ndarray = field(repr=False)
    params: dict = field(default_factory=dict)
    scan_stamps: np.ndarray | None = field(default=None, repr=False)

    @property
    def stamps(self) -> np.ndarray:
        """``(N,)`` stamps of the FLASER lines (of the scans)."""
        if self.scan_stamps is not None:
            return self.scan_stamps
        return np.asarray([s.stamp for s in self.scans], dtype=np.float64)

    @property
    def odom_late(self) -> np.ndarray:
        """``(M,)`` bool: ODOM lines stamped before a line above them, but by at most
        :data:`ODOM_CACHE_TIME`: sorted in by :meth:`odometry_laser_poses`."""
        return odom_out_of_order(self.odom_stamps)[0]

    @property
    def odom_dropped(self) -> np.ndarray:
        """``(M,)`` bool: ODOM lines stamped more than :data:`ODOM_CACHE_TIME` before a line
        above them: left out by :meth:`odometry_laser_poses`."""
        return odom_out_of_order(self.odom_stamps)[1]

    def odom_order(self) -> dict:
        """How the ODOM lines' stamps keep their order, for a run's summary.

        Returns
        -------
        dict
            ``lines`` (ODOM lines), ``late`` (:attr:`odom_late`, sorted in), ``dropped``
            (:attr:`odom_dropped`) and ``cache_time`` (:data:`ODOM_CACHE_TIME`, s).
        """
        late, dropped = odom_out_of_order(self.odom_stamps)
        return {"lines": int(self.odom_stamps.size), "late": int(late.sum()),
                "dropped": int(dropped.sum()), "cache_time": ODOM_CACHE_TIME}

    def odometry_laser_poses(self) -> np.ndarray:
        """The laser's pose at each scan from the raw ``ODOM`` lines, in the odometry's frame.

        The ODOM lines that are not :attr:`odom_dropped` are interpolated by stamp (late ones
        sorted in) at each scan's stamp (held at the log's ends) and moved
        forward by ``PARAM robot_frontlaser_offset`` (metres ahead of the robot's centre, 0 when
        absent). In a corrected log these are the poses before correction: the pose source a
        robot without SLAM has.

        Returns
        -------
        (N, 3) ndarray of float64

        Raises
        ------
        InputFormatError
            When the log has no ODOM line.
        """
        from evgrid.transforms import interpolate_poses

        if self.odom.shape[0] == 0:
            raise InputFormatError(_NO_ODOM)
        offset = _frontlaser_offset(self.params)
        kept = ~self.odom_dropped
        robot = interpolate_poses(self.odom_stamps[kept], self.odom[kept], self.stamps,
                                  tolerance=np.inf, what=_ODOM_WHAT).reshape(-1, 3)
        return _laser_poses(robot, offset)


_NO_ODOM = "the CARMEN log has no ODOM line to take poses from"
_ODOM_WHAT = "CARMEN ODOM lines"


def _frontlaser_offset(params: dict) -> float:
    """``PARAM robot_frontlaser_offset`` (m, 0 when absent)."""
    try:
        return float(params.get("robot_frontlaser_offset", 0.0))
    except ValueError:
        raise InputFormatError(
            "PARAM robot_frontlaser_offset must be a number of metres, got "
            f"{params['robot_frontlaser_offset']!r}"
        ) from None


def _laser_poses(robot: np.ndarray, offset: float) -> np.ndarray:
    """The robot's poses moved ``offset`` metres forward: the front laser's."""
    from evgrid.transforms import compose

    return np.array([compose(pose, (offset, 0.0, 0.0)) for pose in robot]).reshape(-1, 3)


class _OdomOrder:
    """:func:`odom_out_of_order` one stamp at a time (the same comparisons, NaN included)."""

    def __init__(self, cache_time: float = ODOM_CACHE_TIME) -> None:
        self.cache_time = cache_time
        self.newest = -math.inf  # np.maximum.accumulate of the stamps so far
        self.lines = self.late = self.dropped = 0

    def add(self, stamp: float) -> bool:
        """Count one line; whether it is kept (not dropped)."""
        behind = self.newest - stamp
        late, dropped = 0 < behind <= self.cache_time, behind > self.cache_time
        self.lines += 1
        self.late += late
        self.dropped += dropped
        # np.maximum: a NaN stays
        self.newest = math.nan if math.isnan(stamp) else max(self.newest, stamp)
        return not dropped


@dataclass(frozen=True)
class CarmenIndex:
    """What one pass over a CARMEN log keeps for a run: per FLASER line its stamp and poses,
    the PARAM lines, and how the ODOM lines keep their order; no ODOM line itself, so its
    memory grows with the scans, not with the odometry (:func:`index_carmen`).

    Attributes
    ----------
    path : Path
        The log, read again by :meth:`odometry_laser_poses`.
    stamps, laser_poses, odom_poses, params
        As :class:`CarmenLog`'s ``stamps``, ``laser_poses``, ``odom_poses`` and ``params``.
    odom_lines, odom_late, odom_dropped : int
        ODOM lines in all, sorted in and dropped (:func:`odom_out_of_order`).
    """

    path: Path
    stamps: np.ndarray = field(repr=False)
    laser_poses: np.ndarray = field(repr=False)
    odom_poses: np.ndarray = field(repr=False)
    params: dict = field(default_factory=dict)
    odom_lines: int = 0
    odom_late: int = 0
    odom_dropped: int = 0

    def odom_order(self) -> dict:
        """:meth:`CarmenLog.odom_order`: ``lines``, ``late``, ``dropped``, ``cache_time``."""
        return {"lines": self.odom_lines, "late": self.odom_late, "dropped": self.odom_dropped,
                "cache_time": ODOM_CACHE_TIME}

    def odometry_laser_poses(self) -> np.ndarray:
        """:meth:`CarmenLog.odometry_laser_poses`, bit for bit, from a second pass over the
        ODOM lines that holds a sliding window of them.

        The kept lines go to a :class:`evgrid.transforms.PoseHistory` (a later line wins a
        tie, as :func:`~evgrid.transforms.interpolate_poses` keeps it); a scan is placed once
        no line to come can change its pose: a kept line lies at most
        :data:`ODOM_CACHE_TIME` before the newest one above it (the history's ``backstep``),
        so a line at or after the scan's stamp, older than the newest by more than that, is
        final. The lines no remaining scan needs are dropped. The window is thus the lines of
        ODOM_CACHE_TIME seconds and of the time between two scans.

        Returns
        -------
        (N, 3) ndarray of float64

        Raises
        ------
        InputFormatError
            No ODOM line, a bad ``robot_frontlaser_offset``, a line that is not finite, or the
            log changed since it was indexed.
        """
        from evgrid.transforms import PoseHistory

        if self.odom_lines == 0:
            raise InputFormatError(_NO_ODOM)
        offset = _frontlaser_offset(self.params)
        kept = self.odom_lines - self.odom_dropped
        history = PoseHistory(ties="last", what=_ODOM_WHAT, expected=kept,
                              backstep=ODOM_CACHE_TIME)
        order = np.argsort(self.stamps, kind="stable")
        queries = self.stamps[order].tolist()
        robot = np.full((len(queries), 3), np.nan)
        placed = 0

        def place() -> None:
            nonlocal placed
            start = placed
            while placed < len(queries) and history.settled(queries[placed]):
                robot[order[placed]] = history.lookup(queries[placed], tolerance=math.inf)
                placed += 1
            if placed > start and placed < len(queries):
                history.forget(queries[placed])

        lines = _OdomOrder()
        for record in iter_carmen(self.path, ranges=False):
            if isinstance(record, CarmenOdom) and lines.add(record.stamp):
                history.add(record.stamp, *record.pose.tolist())
                place()
        if lines.lines != self.odom_lines or history.received != kept:
            raise InputFormatError(
                f"CARMEN log {str(self.path)!r} changed since it was indexed: "
                f"{lines.lines} ODOM lines, {self.odom_lines} before"
            )
        place()
        return _laser_poses(robot, offset)


def index_carmen(path) -> CarmenIndex:
    """One pass over a CARMEN log, keeping what :class:`CarmenIndex` says (no ranges, no ODOM
    line): the index ``evgrid run`` reads before its steps.

    Parameters
    ----------
    path : str or Path
        A ``.log`` or ``.log.gz``, as for :func:`read_carmen`.

    Returns
    -------
    CarmenIndex
        Per FLASER line its stamp and poses (``(N,)``, ``(N, 3)``), the PARAM lines, and the
        ODOM lines' count and order (:func:`odom_out_of_order`).

    Raises
    ------
    InputFormatError
        As :func:`read_carmen` with ``ranges=False``.
    """
    from array import array

    path = Path(path)
    stamps = array("d")
    laser_poses, odom_poses = array("d"), array("d")
    params: dict[str, str] = {}
    lines = _OdomOrder()
    for record in iter_carmen(path, ranges=False):
        if isinstance(record, CarmenLaser):
            stamps.append(record.stamp)
            laser_poses.extend(record.laser_pose.tolist())
            odom_poses.extend(record.odom_pose.tolist())
        elif isinstance(record, CarmenOdom):
            lines.add(record.stamp)
        else:
            params[record[1]] = record[2]
    if not stamps:
        raise InputFormatError(_NO_FLASER.format(name=path.name))
    return CarmenIndex(
        path=path,
        stamps=np.array(stamps, dtype=np.float64),
        laser_poses=np.array(laser_poses, dtype=np.float64).reshape(-1, 3),
        odom_poses=np.array(odom_poses, dtype=np.float64).reshape(-1, 3),
        params=params, odom_lines=lines.lines, odom_late=lines.late,
        odom_dropped=lines.dropped,
    )


def odom_out_of_order(stamps, *, cache_time: float = ODOM_CACHE_TIME):
    """Which stamps, in reading order, go back before the newest one above them.

    tf2's rule for a late sample (``tf2::TimeCache::insertData``): one at most ``cache_time``
    older than the newest sample so far is sorted in, an older one is refused. A stray stamp
    in the past (the Intel log's 0) thus costs its own line only; one far in the future would,
    as in tf2, drop the lines after it until their stamps catch up.

    Parameters
    ----------
    stamps : (M,) array_like of float
        Seconds, in reading order.
    cache_time : float, keyword-only
        Seconds, finite and > 0.

    Returns
    -------
    late, dropped : (M,) ndarray of bool
        ``late``: earlier than the newest stamp above, by at most ``cache_time``;
        ``dropped``: by more.

    Examples
    --------
    >>> late, dropped = odom_out_of_order([1.0, 3.0, 2.5, 30.0, 0.0, 29.5, 40.0, 20.0])
    >>> late.nonzero()[0].tolist(), dropped.nonzero()[0].tolist()
    ([2, 5], [4, 7])
    """
    if not (math.isfinite(cache_time) and cache_time > 0):
        raise ParameterError(f"cache_time must be finite and > 0 seconds, got {cache_time!r}")
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    if stamps.size == 0:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    newest_above = np.concatenate([[-np.inf], np.maximum.accumulate(stamps)[:-1]])
    behind = newest_above - stamps
    return (behind > 0) & (behind <= cache_time), behind > cache_time


_NO_FLASER = "{name} has no FLASER line; evgrid reads CARMEN front lasers"


def _beam_geometry(count: int) -> tuple[float, float]:
    if count in (180, 181):
        return -math.pi / 2.0, math.pi / 180.0
    return -math.pi / 2.0, math.pi / max(count - 1, 1)


@dataclass(frozen=True)
class CarmenLaser:
    """One FLASER line: its scan (``None`` when read without ranges) and its two poses.

    Attributes
    ----------
    stamp : float
        The line's IPC stamp, seconds.
    scan : Scan or None
        The readings as a scan (``frame_id="laser"``); ``None`` from
        :func:`iter_carmen` with ``ranges=False``.
    laser_pose, odom_pose : (3,) ndarray of float64
        FLASER's ``x y theta`` and ``odom_x odom_y odom_theta``.
    """

    stamp: float
    scan: object
    laser_pose: np.ndarray = field(repr=False)
    odom_pose: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class CarmenOdom:
    """One ODOM line: its stamp (s) and ``(x, y, theta)``."""

    stamp: float
    pose: np.ndarray = field(repr=False)


def iter_carmen(path, *, max_range: float = DEFAULT_MAX_RANGE, range_min: float = 0.0,
                limit: int | None = None, ranges: bool = True):
    """Read a CARMEN log lazily, one line at a time: memory does not grow with the log.

    Parameters
    ----------
    path : str or Path
        A ``.log`` or ``.log.gz`` (gzip is recognised by its magic bytes, not the name).
    max_range, range_min, limit : keyword-only
        As for :func:`read_carmen`.
    ranges : bool, keyword-only
        Parse the readings into scans; ``False`` yields FLASER lines with ``scan=None`` (their
        stamps and poses only, for a first pass over a long log).

    Yields
    ------
    CarmenLaser, CarmenOdom or tuple
        In file order: a :class:`CarmenLaser` per FLASER line, a :class:`CarmenOdom` per ODOM
        line, ``("PARAM", name, value)`` per PARAM line.

    Raises
    ------
    InputFormatError
        A missing file or a malformed line (its number is in the message), raised when that
        line is reached.
    """
    from evgrid.sensors import Scan

    path = Path(path)
    if not path.is_file():
        raise InputFormatError(f"CARMEN log {str(path)!r} does not exist")
    with open(path, "rb") as handle:
        gzipped = handle.read(2) == b"\x1f\x8b"
    opener = gzip.open if gzipped else open
    lasers = 0
    try:
        with opener(path, "rt", encoding="ascii", errors="replace") as lines:
            for number, line in enumerate(lines, start=1):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                kind = tokens[0]
                try:
                    if kind == "FLASER":
                        count = int(tokens[1])
                        if count < 1 or len(tokens) < 2 + count + 7:
                            raise ValueError(f"{len(tokens)} fields for {count} readings")
                        if ranges:
                            readings = np.asarray(tokens[2 : 2 + count], dtype=np.float64)
                        rest = np.asarray(tokens[2 + count : 2 + count + 7], dtype=np.float64)
                        if not np.isfinite(rest).all():
                            raise ValueError("pose or stamp is not finite")
                        scan = None
                        if ranges:
                            readings = np.where(readings >= max_range, np.inf, readings)
                            angle_min, increment = _beam_geometry(count)
                            scan = Scan(
                                ranges=readings, angle_min=angle_min, angle_increment=increment,
                                range_min=float(range_min), range_max=float(max_range),
                                stamp=float(rest[6]), frame_id="laser",
                            )
                        record: object = CarmenLaser(float(rest[6]), scan, rest[0:3], rest[3:6])
                        lasers += 1
                    elif kind == "ODOM":
                        values = np.asarray(tokens[1:8], dtype=np.float64)
                        if values.size != 7:
                            raise ValueError(f"{len(tokens)} fields")
                        record = CarmenOdom(float(values[6]), values[0:3])
                    elif kind == "PARAM" and len(tokens) >= 3:
                        record = ("PARAM", tokens[1], tokens[2])
                    else:
                        continue
                except (ValueError, IndexError) as err:
                    raise InputFormatError(
                        f"{path.name} line {number}: malformed {kind} line ({err})"
                    ) from None
                yield record
                if limit is not None and lasers >= limit:
                    return
    except (OSError, EOFError, zlib.error) as err:  # a truncated or damaged gzip stream
        raise InputFormatError(f"cannot read CARMEN log {str(path)!r}: {err}") from None


def read_carmen(path, *, max_range: float = DEFAULT_MAX_RANGE, range_min: float = 0.0,
                limit: int | None = None, ranges: bool = True):
    """Read a CARMEN log whole (:func:`iter_carmen` reads it line by line).

    Parameters
    ----------
    path : str or Path
        A ``.log`` or ``.log.gz`` (gzip is recognised by its magic bytes, not the name).
    max_range : float, keyword-only
        Readings ``>= max_range`` mean no return and become ``+inf``; it is also each scan's
        ``range_max``. Default :data:`DEFAULT_MAX_RANGE`, 80 m.
    range_min : float, keyword-only
        Each scan's ``range_min``; readings below it are invalid (REP 117).
    limit : int, optional, keyword-only
        Stop after this many FLASER lines.
    ranges : bool, keyword-only
        ``False``: keep no scans (``scans`` is empty), only the poses, stamps and ODOM lines:
        the index of a log, in memory that grows by a few numbers a line
        (:func:`index_carmen` keeps none per ODOM line).

    Returns
    -------
    CarmenLog

    Raises
    ------
    InputFormatError
        A missing file, no FLASER line, or a malformed line (its number is in the message).
    """
    path = Path(path)
    scans, stamps, laser_poses, odom_poses, odom_stamps, odom, params = [], [], [], [], [], [], {}
    for record in iter_carmen(path, max_range=max_range, range_min=range_min, limit=limit,
                              ranges=ranges):
        if isinstance(record, CarmenLaser):
            if record.scan is not None:
                scans.append(record.scan)
            stamps.append(record.stamp)
            laser_poses.append(record.laser_pose)
            odom_poses.append(record.odom_pose)
        elif isinstance(record, CarmenOdom):
            odom.append(record.pose)
            odom_stamps.append(record.stamp)
        else:
            params[record[1]] = record[2]
    if not stamps:
        raise InputFormatError(_NO_FLASER.format(name=path.name))
    return CarmenLog(
        scans=tuple(scans),
        laser_poses=np.asarray(laser_poses, dtype=np.float64).reshape(-1, 3),
        odom_poses=np.asarray(odom_poses, dtype=np.float64).reshape(-1, 3),
        odom_stamps=np.asarray(odom_stamps, dtype=np.float64),
        odom=np.asarray(odom, dtype=np.float64).reshape(-1, 3),
        params=params,
        scan_stamps=np.asarray(stamps, dtype=np.float64),
    )
