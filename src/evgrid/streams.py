"""From recorded streams to placed sensor inputs: the core ``evgrid run`` and ``evgrid-ros`` share.

A front end reads messages (from a bag, or from callbacks); this module decides everything else
about them, once for both:

- **which sensors** (:func:`parse_sensor`: ``TOPIC[@FRAME][=x,y,yaw]``, a :class:`SensorSpec`);
- **where each sensor is** at a scan's stamp, in the fixed frame: a :class:`PoseSource`.
  :func:`pose_source` picks one the way ROS users expect:

  1. with odometry: the robot's odometry pose (interpolated), times the sensor's extrinsic
     (``=x,y,yaw``, else tf from the odometry's child frame to the sensor frame)
     (:class:`OdometryPoses`);
  2. else with tf: tf from the fixed frame to the sensor frame, or to the robot frame times the
     explicit extrinsic (:class:`TfPoses`);
  3. else a robot standing still at the fixed frame's origin, each sensor at its extrinsic
     (:class:`StaticPoses`).

  A new pose source (scan matching, ``evgrid.registration``) implements the same
  :class:`PoseSource` protocol, usually by wrapping one of these as its prior;
- **the fixed frame** (the odometry's frame, the root of the tf tree, or ``"map"``);
- **which scans have no pose**: a stamp before the odometry or a tf link starts, or in a gap
  beyond ``pose_tolerance``, raises :class:`~evgrid.errors.PoseUnavailableError`; the front ends
  skip such a scan and count it per sensor (:func:`place_scans`), as ROS's tf message filter
  drops a message whose transform never comes;
- **time offsets** per sensor (``SENSOR=S``): a sensor's poses are looked up at its scans'
  stamps plus ``S`` seconds, for odometry that lags the scans (:func:`estimate_pose_lag`
  measures the lag);
- **the window size** (:func:`window_size`) and **the virtual scans** that point clouds and
  depth images become (:data:`CLOUD_SCAN`, :data:`DEPTH_SCAN`).

Everything here is pure: records and arrays in, poses out; no files.
"""

from __future__ import annotations

import bisect
import math
import re
from array import array
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypedDict

import numpy as np

from evgrid._params import option
from evgrid.errors import InputFormatError, ParameterError, PoseUnavailableError
from evgrid.transforms import PoseHistory, TfBuffer, _unwrap_step, compose

__all__ = [
    "CLOUD_SCAN",
    "DEPTH_SCAN",
    "MAX_WINDOW",
    "LazyPlacement",
    "Odometry",
    "OdometryIndex",
    "OdometryPoses",
    "OdometryReordered",
    "Placement",
    "PoseLagEstimator",
    "PoseSource",
    "SensorSpec",
    "StaticPoses",
    "StreamParams",
    "TfPoses",
    "cloud_to_scan",
    "depth_to_scan",
    "estimate_pose_lag",
    "parse_sensor",
    "place_scans",
    "pose_source",
    "scan_match",
    "synchronise",
    "window_size",
]

_SENSOR_RE = re.compile(r"^(?P<topic>[^@=]+)(?:@(?P<frame>[^=]+))?(?:=(?P<extrinsic>.+))?$")

#: The largest default window side, metres (a 30 m laser would otherwise ask for 61 m).
MAX_WINDOW = 30.0

#: The virtual scan a PointCloud2 becomes (``pointcloud_to_laserscan``'s settings, 0.5 degrees).
class _CloudScan(TypedDict):
    angle_min: float
    angle_max: float
    angle_increment: float
    range_min: float
    range_max: float


class _DepthScan(TypedDict):
    range_min: float
    range_max: float


CLOUD_SCAN: _CloudScan = {
    "angle_min": -math.pi, "angle_max": math.pi - math.radians(0.5),
    "angle_increment": math.radians(0.5), "range_min": 0.05, "range_max": 10.0,
}
#: The virtual scan a depth image becomes (``depthimage_to_laserscan``'s range limits).
DEPTH_SCAN: _DepthScan = {"range_min": 0.3, "range_max": 8.0}


# ---------------------------------------------------------------------------------------------
# sensors and the front ends' own options
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorSpec:
    """One sensor of a pipeline.

    Attributes
    ----------
    topic : str
        Where its scans come from (a topic, or ``"FLASER"`` for CARMEN logs).
    frame : str, optional
        Its tf frame; ``None``: the scans' ``frame_id``.
    extrinsic : (x, y, yaw), optional
        Its pose in the robot frame, given explicitly instead of looked up in tf.
    """

    topic: str
    frame: str | None = None
    extrinsic: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.topic, str) or not self.topic:
            raise ParameterError(f"sensor topic must be a non-empty str, got {self.topic!r}")
        if self.extrinsic is not None:
            try:
                values = tuple(float(v) for v in self.extrinsic)
            except (TypeError, ValueError):
                values = ()
            if len(values) != 3 or not all(math.isfinite(v) for v in values):
                raise ParameterError(
                    f"sensor {self.topic}: the extrinsic must be three numbers x,y,yaw (metres, "
                    f"metres, radians), finite, got {self.extrinsic!r}"
                )
            object.__setattr__(self, "extrinsic", values)


def parse_sensor(text: str) -> SensorSpec:
    """``TOPIC[@FRAME][=x,y,yaw]`` as a :class:`SensorSpec` (which checks the extrinsic).

    Examples
    --------
    >>> parse_sensor("/front_scan@laser=0.2,0,3.14")
    SensorSpec(topic='/front_scan', frame='laser', extrinsic=(0.2, 0.0, 3.14))
    """
    match = _SENSOR_RE.match(str(text).strip())
    if not match:
        raise ParameterError(f"sensor {text!r}: expected TOPIC[@FRAME][=x,y,yaw]")
    extrinsic = match["extrinsic"]
    return SensorSpec(
        topic=match["topic"], frame=match["frame"],
        extrinsic=None if extrinsic is None else tuple(extrinsic.split(",")),
    )


def _seconds(value, name: str) -> float:
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ParameterError(f"{name} must be >= 0 seconds, got {value!r}")
    return seconds


@dataclass(frozen=True)
class StreamParams:
    """How a recording's streams become a pipeline's inputs: the options both front ends share
    besides :class:`~evgrid.DetectorParams` and :class:`~evgrid.pipeline.PipelineParams`.

    Attributes
    ----------
    odom : str, optional
        nav_msgs/Odometry topic giving the robot pose.
    fixed_frame : str, optional
        Frame of the grid and the outputs; ``None``: the odometry's frame, the root of the tf
        tree, or ``"map"``.
    robot_frame : str, optional
        Frame explicit extrinsics are relative to with tf; ``None``: the odometry's child frame,
        or ``"base_link"``.
    sync_tolerance : float
        Largest stamp difference paired with the first sensor, seconds.
    pose_tolerance : float
        How far (s) a stamp may lie beyond the odometry or a tf link it needs.
    time_offsets : tuple of str
        ``SENSOR=S``: look the poses of SENSOR's scans up at their stamps plus ``S`` seconds.
    height_band : (float, float)
        z band (m) kept from point clouds and depth images.
    derived_thresholds : bool
        Use :func:`~evgrid.derive_thresholds` instead of the paper's printed thresholds.
    scan_matching : bool, optional
        Correct the poses by matching the first sensor's scans against a local map
        (:class:`evgrid.registration.PoseCorrector`, :func:`scan_match`). ``None`` (the
        default): on when the poses come from a pose source (odometry, tf, a CARMEN log's
        poses), which it refines, and off for a static robot (no odometry, no tf) and for
        OccupancyGrid sensors; ``True``: on, and with a static robot the scans are the only
        motion source (laser odometry); ``False``: off. :meth:`matches_scans` decides.
    """

    odom: str | None = option(None, metavar="TOPIC", ros_name="odom_topic",
                              help="nav_msgs/Odometry topic giving the robot pose")
    fixed_frame: str | None = option(
        None, metavar="F", help="frame of the grid and the outputs (default: the odometry's "
        "frame, the root of the tf tree, or 'map')",
    )
    robot_frame: str | None = option(
        None, metavar="F", help="frame that explicit extrinsics are relative to when poses come "
        "from tf (default: the odometry's child frame, or base_link)",
    )
    sync_tolerance: float = option(0.05, metavar="S",
                                   help="largest stamp difference paired with the first sensor, s")
    pose_tolerance: float = option(
        0.1, metavar="S", help="how far (s) a stamp may lie beyond the odometry or tf it needs; "
        "scans farther out have no pose and are skipped",
    )
    time_offsets: tuple[str, ...] = option(
        (), aliases=("--time-offset",), metavar="SENSOR=S",
        help="look the poses of SENSOR's scans up at stamp + S seconds (odometry or tf lagging "
        "the scans; run.json reports the measured lag); repeat for more sensors",
    )
    height_band: tuple[float, float] = option(
        (-0.5, 0.5), metavar="MIN,MAX",
        help="z band (m, in the cloud's or camera body frame) kept from point clouds and depth "
        "images",
    )
    derived_thresholds: bool = option(
        False, help="use derive_thresholds(alpha_pred) instead of the paper's printed thresholds"
    )
    scan_matching: bool | None = option(
        None, help="correct the poses by matching the first sensor's scans against a local map "
        "of recent scans; run.json reports the drift against the odometry. Not set (default): "
        "on when odometry or tf gives the poses (it refines them), off for a robot with "
        "neither; true: on, with neither the scans are the only motion (laser odometry); "
        "false: off",
    )

    def __post_init__(self) -> None:
        for name in ("odom", "fixed_frame", "robot_frame"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                raise ParameterError(f"{name} must be a str, got {value!r}")
            object.__setattr__(self, name, value or None)
        for name in ("sync_tolerance", "pose_tolerance"):
            object.__setattr__(self, name, _seconds(getattr(self, name), name))
        if self.scan_matching is not None:
            if self.scan_matching not in (True, False) or isinstance(self.scan_matching, str):
                raise ParameterError(
                    "scan_matching must be true, false or not set (None: on with odometry or "
                    f"tf), got {self.scan_matching!r}"
                )
            object.__setattr__(self, "scan_matching", bool(self.scan_matching))
        try:
            low, high = (float(v) for v in self.height_band)
        except (TypeError, ValueError):
            raise ParameterError(
                f"height_band must be MIN,MAX in metres, got {self.height_band!r}"
            ) from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ParameterError(f"height_band needs finite MIN < MAX, got {self.height_band!r}")
        object.__setattr__(self, "height_band", (low, high))
        texts = tuple(str(t) for t in self.time_offsets if str(t).strip())
        object.__setattr__(self, "time_offsets", texts)
        self.offsets  # noqa: B018 - parse once, so that a bad one fails here

    def matches_scans(self, *, static: bool, grid_inputs: bool = False) -> bool:
        """Whether the poses are corrected by scan matching (:attr:`scan_matching`).

        Parameters
        ----------
        static : bool, keyword-only
            The pose source is a static robot (:class:`StaticPoses`: no odometry, no tf).
        grid_inputs : bool, keyword-only
            The sensors are OccupancyGrid maps, which have no scans to match.

        Examples
        --------
        >>> StreamParams().matches_scans(static=False), StreamParams().matches_scans(static=True)
        (True, False)
        >>> StreamParams(scan_matching=True).matches_scans(static=True)
        True
        >>> StreamParams(scan_matching=False).matches_scans(static=False)
        False
        """
        if self.scan_matching is None:
            return not (static or grid_inputs)
        return self.scan_matching

    @property
    def offsets(self) -> dict[str, float]:
        """``{sensor topic: seconds}`` from :attr:`time_offsets`."""
        out: dict[str, float] = {}
        for text in self.time_offsets:
            topic, sep, value = text.rpartition("=")
            try:
                seconds = float(value)
            except ValueError:
                seconds = math.nan
            if not sep or not topic or not math.isfinite(seconds):
                raise ParameterError(
                    f"time offset {text!r}: expected SENSOR=S (a sensor topic and seconds)"
                )
            out[topic.strip()] = seconds
        return out

    def offset_of(self, specs: Sequence[SensorSpec]) -> tuple[float, ...]:
        """Each sensor's time offset, seconds (0 where none is given).

        Raises
        ------
        ParameterError
            An offset names a topic that is not one of the sensors.
        """
        offsets = self.offsets
        topics = [s.topic for s in specs]
        unknown = sorted(set(offsets) - set(topics))
        if unknown:
            raise ParameterError(
                f"time offset for {unknown[0]!r}, which is not a sensor; sensors: "
                + ", ".join(topics)
            )
        return tuple(offsets.get(t, 0.0) for t in topics)


def window_size(reach: float, max_range: float | None = None) -> float:
    """The default side of the rolling window: ``min(2 * reach + 1, 30)`` metres.

    Parameters
    ----------
    reach : float
        The largest ``range_max`` of the sensors, metres.
    max_range : float, optional
        A cap on the beams' use (:attr:`evgrid.pipeline.PipelineParams.max_range`).

    Examples
    --------
    >>> window_size(5.6), window_size(30.0), window_size(30.0, max_range=4.0)
    (12.2, 30.0, 9.0)
    """
    reach = float(reach)
    if max_range is not None:
        reach = min(reach, float(max_range))
    return float(min(2.0 * reach + 1.0, MAX_WINDOW))


def cloud_to_scan(record, height_band: tuple[float, float]):
    """A PointCloud2 record as the virtual scan of :data:`CLOUD_SCAN` (points in the band)."""
    from evgrid.sensors import points_to_scan

    low, high = height_band
    return points_to_scan(record.points, min_height=low, max_height=high, stamp=record.stamp,
                          frame_id=record.frame_id, **CLOUD_SCAN)


def depth_to_scan(record, height_band: tuple[float, float], intrinsics):
    """A depth Image record as the virtual scan of :data:`DEPTH_SCAN`, with its CameraInfo."""
    from evgrid.sensors import depth_image_to_scan

    low, high = height_band
    return depth_image_to_scan(
        record.depth, fx=intrinsics.fx, fy=intrinsics.fy, cx=intrinsics.cx, cy=intrinsics.cy,
        min_height=low, max_height=high, stamp=record.stamp, frame_id=record.frame_id,
        **DEPTH_SCAN,
    )


def synchronise(stamps: Sequence, *, tolerance: float) -> np.ndarray:
    """Pair the messages of several streams by nearest stamp, the first stream being the clock.

    Parameters
    ----------
    stamps : sequence of (N_k,) array_like of float
        Each stream's stamps in seconds, in any order.
    tolerance : float, keyword-only
        Largest allowed ``|stamp_k - stamp_0|`` (seconds, >= 0).

    Returns
    -------
    (N_0, K) ndarray of int64
        Row ``i`` holds, for every stream ``k``, the index (into ``stamps[k]``) of the message
        nearest to ``stamps[0][i]``, or -1 when none is within ``tolerance``. Column 0 is
        ``0..N_0-1``. Ties go to the earlier message.

    Examples
    --------
    >>> synchronise([[0.0, 0.1, 0.2], [0.04, 0.23]], tolerance=0.05).tolist()
    [[0, 0], [1, -1], [2, 1]]
    """
    if not stamps:
        raise ParameterError("synchronise needs at least one stream")
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ParameterError(f"tolerance must be finite and >= 0 seconds, got {tolerance!r}")
    clock = np.asarray(stamps[0], dtype=np.float64).reshape(-1)
    out = np.full((clock.size, len(stamps)), -1, dtype=np.int64)
    out[:, 0] = np.arange(clock.size)
    for k, stream in enumerate(stamps[1:], start=1):
        s = np.asarray(stream, dtype=np.float64).reshape(-1)
        if s.size == 0:
            continue
        if not (np.isfinite(s).all() and np.isfinite(clock).all()):
            raise InputFormatError(f"stream {k}: stamps must be finite")
        order = np.argsort(s, kind="stable")
        sorted_s = s[order]
        right = np.clip(np.searchsorted(sorted_s, clock, side="left"), 0, s.size - 1)
        left = np.clip(right - 1, 0, s.size - 1)
        pick = np.where(np.abs(sorted_s[left] - clock) <= np.abs(sorted_s[right] - clock),
                        left, right)
        ok = np.abs(sorted_s[pick] - clock) <= tolerance
        out[ok, k] = order[pick[ok]]
    return out


# ---------------------------------------------------------------------------------------------
# pose sources
# ---------------------------------------------------------------------------------------------


class PoseSource(Protocol):
    """Where each sensor is, in the fixed frame, at a stamp.

    Attributes
    ----------
    fixed_frame : str
        The frame of the poses (and of the grid).
    description : str
        What the poses come from, for ``run.json`` (``"odometry /odom"``, ``"tf"``, ...).
    """

    fixed_frame: str
    description: str

    def sensor_pose(self, spec: SensorSpec, frame: str, stamp: float) -> np.ndarray:
        """The pose ``(x, y, yaw)`` of sensor ``spec`` (tf frame ``frame``) at ``stamp``.

        Raises
        ------
        PoseUnavailableError
            No pose at this stamp (yet): the scan is skipped and counted.
        InputFormatError
            A mistake no later message can mend (an unknown or unconnected frame).
        """
        ...


@dataclass(frozen=True)
class Odometry:
    """An odometry stream: the robot's pose over time.

    Attributes
    ----------
    topic : str
    stamps : (N,) ndarray of float64
        Seconds, increasing.
    poses : (N, 3) ndarray of float64
        ``(x, y, yaw)`` of ``child_frame`` in ``frame``.
    frame, child_frame : str
    """

    topic: str
    stamps: np.ndarray = field(repr=False)
    poses: np.ndarray = field(repr=False)
    frame: str = "odom"
    child_frame: str = "base_link"

    @classmethod
    def from_records(cls, topic: str, records: Sequence) -> Odometry:
        """From :class:`evgrid.io.OdometryRecord`-like records (``stamp, x, y, yaw,
        frame_id, child_frame_id``), in any order."""
        if not records:
            raise InputFormatError(f"odometry {topic} has no messages")
        records = sorted(records, key=lambda o: o.stamp)
        return cls(
            topic=topic, stamps=np.array([o.stamp for o in records], dtype=np.float64),
            poses=np.array([[o.x, o.y, o.yaw] for o in records], dtype=np.float64),
            frame=records[0].frame_id or "odom",
            child_frame=records[0].child_frame_id or "base_link",
        )


class OdometryReordered(InputFormatError):
    """An odometry stream's stamps step back by more than an :class:`OdometryIndex` allows."""


class OdometryIndex:
    """What a first reading of an odometry stream keeps: its frames and a few numbers, never its
    samples, so that a second reading can place scans in a sliding window of samples
    (:class:`OdometryPoses`, :class:`PoseLagEstimator`) with the results of the whole stream.

    It keeps the earliest record's frames, the count, the time span, how far stamps step back,
    the exact median interval (what tells a stalled odometry, :class:`OdometryPoses`; intervals
    within ``2 * tolerance / 3`` are only counted, the longer ones kept: a stream slower than
    ``1.5 / tolerance`` Hz keeps 8 bytes a sample) and the largest heading rate
    (:class:`PoseLagEstimator`'s search bound), computed as ``np.gradient`` of ``np.unwrap``
    would over every sample in stamp order. Samples wait in stamp order until ``reorder``
    seconds of newer ones have come.

    Parameters
    ----------
    topic : str
    tolerance : float, keyword-only
        The pose tolerance (s) of the :class:`OdometryPoses` that will use it.
    reorder : float, keyword-only
        Seconds a stamp may lie before an earlier record's; beyond that :meth:`add` raises
        :class:`OdometryReordered` (read again with ``reorder=math.inf``: the index then holds
        every sample until :meth:`finish`).

    Examples
    --------
    >>> index = OdometryIndex("/odom", tolerance=0.1)
    >>> for t in range(5):
    ...     index.add(t * 0.5, x=0.0, y=0.0, yaw=0.1 * t)
    >>> index.finish()
    >>> index.count, index.span, index.max_gap, round(index.max_rate, 6)
    (5, (0.0, 2.0), 1.5, 0.2)
    """

    def __init__(self, topic: str, *, tolerance: float = 0.1, reorder: float = 2.0) -> None:
        self.topic = topic
        self.tolerance, self.reorder = float(tolerance), float(reorder)
        self.count = 0
        self.frame, self.child_frame = "odom", "base_link"
        self._first_stamp = math.inf  # of the earliest record (the stable sort's first)
        self.newest = -math.inf
        self.backstep = 0.0
        self._waiting = (array("d"), array("d"))  # stamps and yaws not committed, sorted
        self._committed = 0
        self._last: float | None = None  # the last committed stamp
        self._correction = 0.0  # np.unwrap's running correction
        self._recent: list[tuple[float, float]] = []  # the last 3 committed (stamp, unwrapped)
        self._raw_yaw: float | None = None  # the last committed raw yaw
        self._first_interval: float | None = None
        self.uniform = True  # every interval equals the first (np.gradient's scalar spacing)
        self._small, self._small_max, self._long = 0, -math.inf, array("d")
        self._rate_max = [-math.inf, -math.inf]  # non-uniform, uniform formulas
        self._rate_nan = [False, False]
        self.finished = False

    def add(self, stamp: float, *, x: float, y: float, yaw: float, frame_id: str = "",
            child_frame_id: str = "") -> None:
        """Add the next record (in the order they are read)."""
        stamp = float(stamp)
        if stamp < self._first_stamp:
            self._first_stamp = stamp
            self.frame, self.child_frame = frame_id or "odom", child_frame_id or "base_link"
        self.count += 1
        self.backstep = max(self.backstep, self.newest - stamp)
        self.newest = max(self.newest, stamp)
        if self._last is not None and stamp < self._last:
            raise OdometryReordered(
                f"odometry {self.topic}: a message stamped {stamp:.6f} s came after one stamped "
                f"{self.newest:.6f} s (more than {self.reorder} s later)"
            )
        stamps, yaws = self._waiting
        if not stamps or stamp >= stamps[-1]:
            stamps.append(stamp)
            yaws.append(float(yaw))
        else:  # after the equal ones: a stable sort's order
            position = bisect.bisect_right(stamps, stamp)
            stamps.insert(position, stamp)
            yaws.insert(position, float(yaw))
        ready = bisect.bisect_left(stamps, self.newest - self.reorder)
        if ready:
            for k in range(ready):
                self._commit(stamps[k], yaws[k])
            del stamps[:ready], yaws[:ready]

    def _commit(self, stamp: float, yaw: float) -> None:
        # Python floats: the same IEEE operations as NumPy's elementwise ones, bit for bit
        if self._raw_yaw is not None:
            assert self._last is not None
            self._correction = self._correction + _unwrap_step(yaw - self._raw_yaw)
            interval = stamp - self._last
            if self._first_interval is None:
                self._first_interval = interval
            elif interval != self._first_interval:
                self.uniform = False
            if 3.0 * interval <= 2.0 * self.tolerance:
                self._small += 1
                self._small_max = max(self._small_max, interval)
            else:
                self._long.append(interval)
        unwrapped = yaw + self._correction if self._raw_yaw is not None else yaw
        self._raw_yaw, self._last = yaw, stamp
        self._committed += 1
        self._recent = [*self._recent[-2:], (stamp, unwrapped)]
        if self._committed == 2:  # the first sample's one-sided rate
            self._note_rate(*_edge_rates(self._recent, self._first_interval))
        if self._committed >= 3:  # the central rate of the middle one of the last three
            (t0, f0), (t1, f1), (t2, f2) = self._recent
            self._note_rate(*_gradient_interior(t0, t1, t2, f0, f1, f2, self._first_interval))

    def _note_rate(self, nonuniform: float, uniform: float) -> None:
        for k, rate in enumerate((nonuniform, uniform)):
            if math.isnan(rate):
                self._rate_nan[k] = True
            else:
                self._rate_max[k] = max(self._rate_max[k], abs(rate))

    def finish(self) -> None:
        """Every record has been added."""
        if self.finished:
            return
        stamps, yaws = self._waiting
        for stamp, yaw in zip(stamps, yaws):
            self._commit(stamp, yaw)
        del stamps[:], yaws[:]
        if self._committed >= 2:  # the last sample's one-sided rate
            self._note_rate(*_edge_rates(self._recent[-2:], self._first_interval))
        self.finished = True

    @property
    def span(self) -> tuple[float, float]:
        """The first and last stamps, seconds."""
        return (self._first_stamp, self.newest)

    @property
    def max_gap(self) -> float:
        """:class:`OdometryPoses`' gap: ``max(2 * tolerance, 3 * the median interval)``."""
        if not self.finished:
            raise RuntimeError("OdometryIndex.max_gap before finish()")
        n = self._small + len(self._long)
        if n == 0:
            return max(2.0 * self.tolerance, 0.0)
        long = np.sort(np.asarray(self._long, dtype=np.float64))

        def ranked(rank: int) -> float | None:  # None: a short interval (3 d <= 2 tolerance)
            if rank < self._small:
                return self._small_max if rank == self._small - 1 else None
            return float(long[rank - self._small])

        middle = [n // 2] if n % 2 else [n // 2 - 1, n // 2]
        values = [ranked(r) for r in middle]
        if all(v is None or 3.0 * v <= 2.0 * self.tolerance for v in values):
            return 2.0 * self.tolerance  # 3 x the median is within 2 x the tolerance
        usual = float(np.median(np.asarray(values, dtype=np.float64)))
        return max(2.0 * self.tolerance, 3.0 * usual)

    @property
    def max_rate(self) -> float:
        """The largest ``|d yaw / dt|`` (rad/s), as ``np.abs(np.gradient(np.unwrap(yaw),
        stamps)).max()`` over every sample in stamp order (NaN if any is)."""
        if not self.finished:
            raise RuntimeError("OdometryIndex.max_rate before finish()")
        k = 1 if self.uniform else 0
        return math.nan if self._rate_nan[k] else self._rate_max[k]


def _divide(a: float, b: float) -> float:
    """``a / b`` as NumPy divides floats: no error for a zero ``b`` (inf, or NaN for 0 / 0)."""
    if b == 0.0:
        return math.nan if a == 0.0 or math.isnan(a) else math.copysign(math.inf, a) * (
            math.copysign(1.0, b))
    return a / b


def _edge_rates(two: list[tuple[float, float]], first_interval: float | None,
                ) -> tuple[float, float]:
    """``np.gradient``'s one-sided rate at an end, with its non-uniform and its uniform
    spacing."""
    (t0, f0), (t1, f1) = two
    rise = f1 - f0
    assert first_interval is not None  # two samples or more
    return _divide(rise, t1 - t0), _divide(rise, first_interval)


def _gradient_interior(t0, t1, t2, f0, f1, f2, dx) -> tuple[float, float]:
    """``np.gradient``'s central rate at the middle of three samples, with its non-uniform and
    its uniform (``dx``) spacing."""
    dx1, dx2 = t1 - t0, t2 - t1
    if dx1 == 0.0 or dx2 == 0.0 or dx1 + dx2 == 0.0:
        nonuniform = math.nan  # repeated stamps: NumPy's inf or NaN; either is no rate
    else:
        a = -(dx2) / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        nonuniform = a * f0 + b * f1 + c * f2
    return nonuniform, _divide(f2 - f0, 2. * dx)


def _window_rates(stamps: np.ndarray, unwrapped: np.ndarray, *, uniform: float | None,
                  starts: bool, ends: bool) -> np.ndarray:
    """``np.gradient(unwrapped, stamps)`` of the whole stream on a window of it: the interior
    rates, and the one-sided ones where the window is the stream's start or end (NaN where a
    neighbour is missing). ``uniform``: the stream's spacing when every interval is equal."""
    n = stamps.size
    out = np.full(n, np.nan)
    if n < 2:
        return out
    with np.errstate(divide="ignore", invalid="ignore"):
        if uniform is not None:
            out[1:-1] = (unwrapped[2:] - unwrapped[:-2]) / (2. * uniform)
            first, last = uniform, uniform
        else:
            dx = np.diff(stamps)
            dx1, dx2 = dx[0:-1], dx[1:]
            a = -(dx2) / (dx1 * (dx1 + dx2))
            b = (dx2 - dx1) / (dx1 * dx2)
            c = dx1 / (dx2 * (dx1 + dx2))
            out[1:-1] = a * unwrapped[:-2] + b * unwrapped[1:-1] + c * unwrapped[2:]
            first, last = dx[0], dx[-1]
        if starts:
            out[0] = (unwrapped[1] - unwrapped[0]) / first
        if ends:
            out[-1] = (unwrapped[-1] - unwrapped[-2]) / last
    return out


def _extrinsic(spec: SensorSpec, frame: str, robot_frame: str, tf: TfBuffer | None,
               stamp: float) -> np.ndarray:
    if spec.extrinsic is not None:
        return np.asarray(spec.extrinsic, dtype=np.float64)
    if tf is None:
        raise InputFormatError(
            f"sensor {spec.topic}: no tf to place frame {frame!r} on the robot; give its pose "
            f"as {spec.topic}=x,y,yaw"
        )
    return tf.lookup(robot_frame, frame, stamp)


class OdometryPoses:
    """Sensor poses from odometry (interpolated) times each sensor's extrinsic.

    Parameters
    ----------
    odometry : Odometry or OdometryIndex
        The whole stream, or a first reading's index of it: the samples then come one at a
        time (:meth:`add`), and lookups are final once :meth:`settled` (:class:`LazyPlacement`).
    tf : TfBuffer, optional
        For extrinsics not given explicitly, and to relate another fixed frame to the
        odometry's.
    fixed_frame, robot_frame : str, optional
        Default: the odometry's frame and child frame.
    tolerance : float
        How far (s) a stamp may lie beyond the odometry's span, or inside a gap of it (an
        interval longer than ``max(2 * tolerance, 3 * the median interval)``).
    """

    def __init__(self, odometry: Odometry | OdometryIndex, *, tf: TfBuffer | None = None,
                 fixed_frame: str | None = None, robot_frame: str | None = None,
                 tolerance: float = 0.1) -> None:
        self.odometry = odometry
        self.tf = tf
        self.fixed_frame = fixed_frame or odometry.frame
        self.robot_frame = robot_frame or odometry.child_frame
        self.tolerance = float(tolerance)
        what = f"odometry {odometry.topic}"
        if isinstance(odometry, OdometryIndex):
            if odometry.tolerance != self.tolerance:
                raise ParameterError(
                    f"odometry {odometry.topic}: indexed with tolerance {odometry.tolerance}, "
                    f"used with {self.tolerance}"
                )
            self.history = PoseHistory(ties="last", what=what, expected=odometry.count,
                                       backstep=odometry.backstep, last=odometry.newest)
            self.max_gap = odometry.max_gap
        else:
            self.history = PoseHistory.from_arrays(odometry.stamps, odometry.poses, what=what)
            # a stalled odometry: an interval well beyond its usual one and beyond the tolerance
            steps = np.diff(odometry.stamps)
            usual = float(np.median(steps)) if steps.size else 0.0
            self.max_gap = max(2.0 * self.tolerance, 3.0 * usual)
        self.description = f"odometry {odometry.topic}"
        if self.fixed_frame != odometry.frame and tf is None:
            raise InputFormatError(
                f"unknown frame {self.fixed_frame!r}: the odometry is in {odometry.frame!r} "
                "and there is no tf to relate them"
            )

    def add(self, stamp: float, x: float, y: float, yaw: float) -> None:
        """The next odometry sample (with an :class:`OdometryIndex`)."""
        self.history.add(stamp, x, y, yaw)

    def sensor_pose(self, spec: SensorSpec, frame: str, stamp: float) -> np.ndarray:
        robot = self.history.lookup(stamp, tolerance=self.tolerance, max_gap=self.max_gap)
        pose = compose(robot, _extrinsic(spec, frame, self.robot_frame, self.tf, stamp))
        if self.fixed_frame != self.odometry.frame:
            assert self.tf is not None
            pose = compose(self.tf.lookup(self.fixed_frame, self.odometry.frame, stamp), pose)
        return pose

    def settled(self, spec: SensorSpec, frame: str, stamp: float) -> bool:
        """Whether :meth:`sensor_pose` at ``stamp`` is final (no sample to come changes it)."""
        if not self.history.settled(stamp):
            return False
        if self.tf is None:
            return True
        if spec.extrinsic is None and not self.tf.settled(self.robot_frame, frame, stamp):
            return False
        return (self.fixed_frame == self.odometry.frame
                or self.tf.settled(self.fixed_frame, self.odometry.frame, stamp))

    def forget(self, before: float) -> None:
        """Drop the samples no lookup at ``before`` or later needs."""
        self.history.forget(before)
        if self.tf is not None:
            self.tf.forget(before)


class TfPoses:
    """Sensor poses from tf: the fixed frame to the sensor frame, or to the robot frame times an
    explicit extrinsic.

    Parameters
    ----------
    tf : TfBuffer
    fixed_frame : str
    robot_frame : str, optional
        Default ``"base_link"``.
    """

    description = "tf"

    def __init__(self, tf: TfBuffer, *, fixed_frame: str, robot_frame: str | None = None) -> None:
        self.tf = tf
        self.fixed_frame = fixed_frame
        self.robot_frame = robot_frame or "base_link"

    def sensor_pose(self, spec: SensorSpec, frame: str, stamp: float) -> np.ndarray:
        if spec.extrinsic is not None:
            return compose(self.tf.lookup(self.fixed_frame, self.robot_frame, stamp),
                           spec.extrinsic)
        return self.tf.lookup(self.fixed_frame, frame, stamp)

    def settled(self, spec: SensorSpec, frame: str, stamp: float) -> bool:
        """Whether :meth:`sensor_pose` at ``stamp`` is final (with a replayed tf)."""
        return self.tf.settled(self.fixed_frame,
                               self.robot_frame if spec.extrinsic is not None else frame, stamp)

    def forget(self, before: float) -> None:
        """Drop the tf samples no lookup at ``before`` or later needs."""
        self.tf.forget(before)


class StaticPoses:
    """A robot standing at the fixed frame's origin: each sensor at its extrinsic (identity
    without one)."""

    description = "static robot at the fixed frame's origin"

    def __init__(self, fixed_frame: str) -> None:
        self.fixed_frame = fixed_frame

    def sensor_pose(self, spec: SensorSpec, frame: str, stamp: float) -> np.ndarray:
        return np.asarray(spec.extrinsic or (0.0, 0.0, 0.0), dtype=np.float64)


def pose_source(
    specs: Sequence[SensorSpec],
    frames: Sequence[str],
    params: StreamParams,
    *,
    odometry: Odometry | OdometryIndex | None = None,
    tf: TfBuffer | None = None,
    grid_inputs: bool = False,
) -> PoseSource:
    """The pose source a front end uses: odometry, else tf, else a static robot (module
    docstring), with the fixed frame chosen.

    Parameters
    ----------
    specs : sequence of SensorSpec
    frames : sequence of str
        Each sensor's tf frame (``spec.frame`` or its messages' ``frame_id``).
    params : StreamParams
        ``fixed_frame``, ``robot_frame`` and ``pose_tolerance``.
    odometry : Odometry or OdometryIndex, optional, keyword-only
        The whole stream, or a first reading's index of it (the samples then come to the
        source one at a time: :class:`LazyPlacement`).
    tf : TfBuffer, optional, keyword-only
        ``None`` or empty: no tf (a :meth:`~evgrid.transforms.TfBuffer.replay` to fill lazily).
    grid_inputs : bool, keyword-only
        OccupancyGrid sensors: without odometry and tf, the fixed frame defaults to the first
        map's frame.

    Raises
    ------
    InputFormatError
        Several sensors that neither tf nor odometry can place and that have no extrinsic, or a
        fixed frame the odometry cannot be related to.
    """
    if tf is not None and not tf.frames:
        tf = None
    if odometry is not None:
        return OdometryPoses(odometry, tf=tf, fixed_frame=params.fixed_frame,
                             robot_frame=params.robot_frame, tolerance=params.pose_tolerance)
    if tf is not None:
        fixed = params.fixed_frame
        if fixed is None:
            # the root of the first sensor's tree: the most global frame it is connected to
            first = frames[0] if specs[0].extrinsic is None else (params.robot_frame or "base_link")
            fixed = tf.root(first)
        return TfPoses(tf, fixed_frame=fixed, robot_frame=params.robot_frame)
    if not grid_inputs:
        for spec, frame in zip(specs, frames):
            if spec.extrinsic is None and len(specs) > 1:
                raise InputFormatError(
                    f"sensor {spec.topic} (frame {frame!r}): there is no tf and no odometry; "
                    f"give each sensor's pose on the robot as --sensor {spec.topic}=x,y,yaw"
                )
    return StaticPoses(params.fixed_frame or (frames[0] if grid_inputs else "map"))


@dataclass
class Placement:
    """Every scan's sensor pose, and which scans have none.

    Attributes
    ----------
    poses : list of (N_k, 3) ndarray of float64
        Per sensor, the pose of each of its scans in the fixed frame; NaN rows: no pose.
    without_pose : list of int
        Per sensor, how many scans have no pose (skipped).
    first_gap : list of str or None
        Per sensor, why its first scan without a pose has none.
    end_poses : list of (N_k, 3) ndarray of float64, optional
        Per sensor, the pose at each scan's last beam (for deskewing); NaN rows: none there
        (the scan is then cast from its first pose alone).
    """

    poses: list[np.ndarray]
    without_pose: list[int]
    first_gap: list[str | None]
    end_poses: list[np.ndarray] | None = None

    def warnings(self, specs: Sequence[SensorSpec]) -> list[str]:
        """One line per sensor with skipped scans, as ROS's tf message filter warns."""
        return [
            f"warning: sensor {spec.topic}: {n} of {len(p)} scans have no pose and are skipped "
            f"(first: {why})"
            for spec, n, p, why in zip(specs, self.without_pose, self.poses, self.first_gap)
            if n
        ]


def place_scans(
    source: PoseSource,
    specs: Sequence[SensorSpec],
    frames: Sequence[str],
    stamps: Sequence[Sequence[float]],
    *,
    offsets: Sequence[float] | None = None,
    end_stamps: Sequence[Sequence[float]] | None = None,
) -> Placement:
    """Every scan's pose from ``source``, looked up at its stamp plus its sensor's offset.

    A scan whose pose is unavailable (:class:`~evgrid.errors.PoseUnavailableError`) gets a NaN
    row and is counted; any other error (an unknown frame) is raised.

    Parameters
    ----------
    source : PoseSource
    specs : sequence of SensorSpec
    frames : sequence of str
        Each sensor's tf frame.
    stamps : sequence of (N_k,) array_like of float
        Each sensor's scan stamps, seconds.
    offsets : sequence of float, optional, keyword-only
        Per sensor, seconds added to its stamps before the lookup (default 0).
    end_stamps : sequence of (N_k,) array_like of float, optional, keyword-only
        Each scan's last-beam stamp (:attr:`evgrid.sensors.Scan.end_stamp`): the poses there
        are looked up too (:attr:`Placement.end_poses`), for deskewing.

    Returns
    -------
    Placement
    """
    offsets = tuple(offsets) if offsets is not None else (0.0,) * len(specs)
    poses, missing, first, ends = [], [], [], []
    for k, (spec, frame, sensor_stamps, offset) in enumerate(zip(specs, frames, stamps, offsets)):
        rows = np.full((len(sensor_stamps), 3), np.nan)
        count, why = 0, None
        for i, stamp in enumerate(sensor_stamps):
            try:
                rows[i] = source.sensor_pose(spec, frame, float(stamp) + offset)
            except PoseUnavailableError as err:
                count += 1
                why = why or " ".join(str(err).split())
        poses.append(rows)
        missing.append(count)
        first.append(why)
        if end_stamps is not None:
            end_rows = np.full((len(sensor_stamps), 3), np.nan)
            for i, (stamp, end) in enumerate(zip(sensor_stamps, end_stamps[k])):
                if not np.isfinite(rows[i]).all():
                    continue
                if end == stamp:  # no time_increment: nothing to deskew
                    end_rows[i] = rows[i]
                    continue
                try:
                    end_rows[i] = source.sensor_pose(spec, frame, float(end) + offset)
                except PoseUnavailableError:
                    pass  # cast from the first pose alone
            ends.append(end_rows)
    return Placement(poses, missing, first, ends if end_stamps is not None else None)


class LazyPlacement:
    """:func:`place_scans` while the pose data is read: the source gets its odometry and tf
    samples one at a time (:meth:`OdometryPoses.add`, :meth:`TfBuffer.add
    <evgrid.transforms.TfBuffer.add>` on a :meth:`~evgrid.transforms.TfBuffer.replay`), each
    sensor's scans are placed in stamp order as soon as their poses are final (the source's
    ``settled``), and the samples no remaining scan needs are dropped (its ``forget``). Memory
    is the samples between the earliest scan not placed yet and the newest sample, not the
    recording's. The poses are :func:`place_scans`' bit for bit.

    Parameters
    ----------
    source, specs, frames, stamps, offsets, end_stamps
        As for :func:`place_scans`.

    Examples
    --------
    >>> index = OdometryIndex("/odom")
    >>> for t in range(4):
    ...     index.add(float(t), x=float(t), y=0.0, yaw=0.0)
    >>> index.finish()
    >>> source = OdometryPoses(index)
    >>> placing = LazyPlacement(source, [parse_sensor("/scan=0,0,0")], ["laser"], [[0.5, 2.5]])
    >>> for t in range(4):
    ...     source.add(float(t), float(t), 0.0, 0.0)
    ...     placing.advance()
    >>> placing.finish().poses[0].tolist()
    [[0.5, 0.0, 0.0], [2.5, 0.0, 0.0]]
    """

    def __init__(self, source: PoseSource, specs: Sequence[SensorSpec], frames: Sequence[str],
                 stamps: Sequence[Sequence[float]], *, offsets: Sequence[float] | None = None,
                 end_stamps: Sequence[Sequence[float]] | None = None) -> None:
        self.source, self.specs, self.frames = source, tuple(specs), tuple(frames)
        self.offsets = tuple(offsets) if offsets is not None else (0.0,) * len(specs)
        self._stamps = [np.asarray(s, dtype=np.float64).reshape(-1) for s in stamps]
        self._ends = None if end_stamps is None else [
            np.asarray(e, dtype=np.float64).reshape(-1) for e in end_stamps]
        self._order = [np.argsort(s, kind="stable") for s in self._stamps]
        self._earliest = []  # per sensor: the earliest lookup of its scans from each on
        for k, (order, sensor_stamps) in enumerate(zip(self._order, self._stamps)):
            looked = sensor_stamps[order] + self.offsets[k]
            if self._ends is not None:
                looked = np.minimum(looked, self._ends[k][order] + self.offsets[k])
            self._earliest.append(np.minimum.accumulate(looked[::-1])[::-1])
        self._next = [0] * len(self.specs)
        self.poses = [np.full((s.size, 3), np.nan) for s in self._stamps]
        self.end_poses = None if self._ends is None else [
            np.full((s.size, 3), np.nan) for s in self._stamps]
        self.without_pose = [0] * len(self.specs)
        self.first_gap: list[str | None] = [None] * len(self.specs)
        self._settled = getattr(source, "settled", None)
        self._forget = getattr(source, "forget", None)
        self._calls = 0

    @property
    def done(self) -> bool:
        """Whether every scan is placed."""
        return all(n >= s.size for n, s in zip(self._next, self._stamps))

    def _final(self, k: int, stamp: float) -> bool:
        return self._settled is None or self._settled(self.specs[k], self.frames[k], stamp)

    def advance(self, *, everything: bool = False) -> None:
        """Place every scan whose poses are final now (``everything``: all of them, the pose
        data being all read), then drop the samples no remaining scan needs."""
        placed = sum(self._next)
        for k, (spec, frame, offset) in enumerate(zip(self.specs, self.frames, self.offsets)):
            order, sensor_stamps = self._order[k], self._stamps[k]
            while self._next[k] < order.size:
                i = int(order[self._next[k]])
                stamp = float(sensor_stamps[i]) + offset
                end = None if self._ends is None else float(self._ends[k][i]) + offset
                if not everything and not (self._final(k, stamp) and (
                        end is None or self._final(k, end))):
                    break
                self._place(k, i, spec, frame, offset)
                self._next[k] += 1
        self._calls += 1
        # drop samples when scans were placed, else now and then (a few samples at a time)
        if self._forget is not None and not self.done and (
                sum(self._next) > placed or self._calls % 32 == 0):
            self._forget(min(float(self._earliest[k][n]) for k, n in enumerate(self._next)
                             if n < self._stamps[k].size))

    def _place(self, k: int, i: int, spec: SensorSpec, frame: str, offset: float) -> None:
        stamp = self._stamps[k][i]
        try:
            self.poses[k][i] = self.source.sensor_pose(spec, frame, float(stamp) + offset)
        except PoseUnavailableError as err:
            self.without_pose[k] += 1
            self.first_gap[k] = self.first_gap[k] or " ".join(str(err).split())
            return
        if self._ends is None or self.end_poses is None:
            return
        end = self._ends[k][i]
        if end == stamp:  # no time_increment: nothing to deskew
            self.end_poses[k][i] = self.poses[k][i]
            return
        try:
            self.end_poses[k][i] = self.source.sensor_pose(spec, frame, float(end) + offset)
        except PoseUnavailableError:
            pass  # cast from the first pose alone

    def finish(self) -> Placement:
        """Place what is left (the pose data is all read) and return the :class:`Placement`."""
        self.advance(everything=True)
        return Placement(self.poses, self.without_pose, self.first_gap, self.end_poses)


# ---------------------------------------------------------------------------------------------
# the lag between odometry and scans
# ---------------------------------------------------------------------------------------------


def _scan_rotation(previous: np.ndarray, current: np.ndarray, max_shift: int) -> float:
    """The shift ``s`` (beams, sub-beam by a parabola) for which ``current[i]`` best matches
    ``previous[i + s]``: a sensor that turns left by ``s`` beams sees each return ``s`` beams
    lower. NaN when too few beams return in both."""
    finite = np.isfinite(previous) & np.isfinite(current)
    if finite.mean() < 0.3:
        return math.nan
    a = np.where(np.isfinite(previous), previous, np.nan)
    b = np.where(np.isfinite(current), current, np.nan)
    costs = np.full(2 * max_shift + 1, np.inf)
    n = len(a)
    for k, shift in enumerate(range(-max_shift, max_shift + 1)):
        # current[i] sees what previous[i + shift] saw
        lo, hi = max(0, -shift), min(n, n - shift)
        diff = np.abs(b[lo:hi] - a[lo + shift:hi + shift])
        diff = diff[np.isfinite(diff)]
        if diff.size > 0.3 * n:
            costs[k] = float(np.mean(np.minimum(diff, 0.5)))
    best = int(np.argmin(costs))
    if not np.isfinite(costs[best]):
        return math.nan
    offset = 0.0
    if 0 < best < len(costs) - 1 and np.isfinite(costs[best - 1]) and np.isfinite(costs[best + 1]):
        left, mid, right = costs[best - 1], costs[best], costs[best + 1]
        curvature = left - 2 * mid + right
        if curvature > 0:
            offset = 0.5 * (left - right) / curvature
    return best - max_shift + offset


def estimate_pose_lag(
    scans: Sequence,
    odometry: Odometry,
    *,
    max_lag: float = 0.5,
    step: float = 0.01,
) -> dict[str, float] | None:
    """How far odometry lags a laser: the time shift that best aligns their heading rates.

    The laser's heading rate comes from the scans alone: the angular shift that best aligns
    consecutive range profiles is the sensor's rotation between them (a rotation about the
    sensor moves every return by the same angle; translation adds less at the scan rate), at
    the time of the scans' middle beams (``time_increment``). The
    odometry's heading rate is the derivative of its unwrapped yaw. The lag is the shift ``s``
    in ``[-max_lag, max_lag]`` that maximises the correlation of the scans' rate at ``t`` with
    the odometry's rate at ``t + s``: a positive lag means the odometry stamps a motion ``s``
    seconds after the scans see it, so poses are to be looked up at ``stamp + s``
    (``--time-offset SENSOR=s``). :class:`PoseLagEstimator` computes the same one scan at a
    time, for a recording read lazily.

    Parameters
    ----------
    scans : sequence of Scan
        One laser's scans in stamp order (same beam layout throughout).
    odometry : Odometry
    max_lag, step : float, keyword-only
        The searched shifts, seconds.

    Returns
    -------
    dict or None
        ``{"lag": s, "correlation": r, "scans": n}`` (seconds, Pearson r at the best shift, scan
        pairs used), or None when the robot hardly turns or too few scan pairs are usable.
    """
    estimator = PoseLagEstimator(odometry, [s.stamp for s in scans], max_lag=max_lag, step=step)
    for scan in scans:
        estimator.add(scan)
    return estimator.result()


class PoseLagEstimator:
    """:func:`estimate_pose_lag` fed one scan at a time: it keeps the previous scan, the pairs
    of scans whose odometry has not come yet, and per searched shift six running sums (the
    correlation's), never the scans.

    Given an :class:`OdometryIndex` (a first reading's), the odometry comes one sample at a time
    too (:meth:`add_odometry`) and only the samples around the scans are kept: memory is the
    window, not the recording. The heading rates are ``np.gradient`` of ``np.unwrap`` over the
    whole stream's, bit for bit; the correlations are summed as the pairs come (Welford's
    updates), so they may differ from ``np.corrcoef`` over whole arrays in the last bits.

    Parameters
    ----------
    odometry : Odometry or OdometryIndex
    stamps : (N,) array_like of float
        The stamps of every scan that will be added, in stamp order (they give the scan period
        that bounds the search, and the count).
    max_lag, step : float, keyword-only
        As for :func:`estimate_pose_lag`.
    end_stamps : (N,) array_like of float, keyword-only
        Those scans' last-beam stamps: with an :class:`OdometryIndex`, they tell which
        odometry no scan pair to come needs.

    Examples
    --------
    >>> still = Odometry("/odom", np.arange(20.0), np.zeros((20, 3)))
    >>> PoseLagEstimator(still, np.arange(5.0)).result() is None  # too few scans
    True
    """

    def __init__(self, odometry: Odometry | OdometryIndex, stamps, *, max_lag: float = 0.5,
                 step: float = 0.01, end_stamps=None) -> None:
        self.max_lag, self.step = float(max_lag), float(step)
        stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
        self._count = stamps.size
        self._added = 0
        self._future: np.ndarray | None = None  # after j scans: the earliest pair mid to come
        if isinstance(odometry, OdometryIndex):
            if end_stamps is None:
                raise ParameterError("PoseLagEstimator with an OdometryIndex needs end_stamps")
            # a scan stands for its middle beam's time; pair k (scans k-1, k) for their mean
            times = 0.5 * (stamps + np.asarray(end_stamps, dtype=np.float64).reshape(-1))
            mids = 0.5 * (times[:-1] + times[1:])
            self._future = np.append(np.minimum.accumulate(mids[::-1])[::-1], math.inf)
            index = odometry
            self._history = PoseHistory(ties="keep", what=f"odometry {index.topic}",
                                        expected=index.count, backstep=index.backstep)
            n_odometry, span = index.count, index.span
            uniform = index._first_interval if index.uniform else None
        else:
            self._history = PoseHistory.from_arrays(
                odometry.stamps, np.c_[np.zeros((odometry.stamps.size, 2)), odometry.poses[:, 2]],
                ties="keep", what=f"odometry {odometry.topic}")
            n_odometry = odometry.stamps.size
        self.odometry = odometry
        self._usable = self._count >= 10 and n_odometry >= 10
        if self._usable and not isinstance(odometry, OdometryIndex):
            stamps_all, _, _, unwrapped = self._history.arrays()
            with np.errstate(divide="ignore", invalid="ignore"):
                self._max_rate = float(np.abs(np.gradient(unwrapped, stamps_all)).max())
            span = (float(stamps_all[0]), float(stamps_all[-1]))
            steps = np.diff(stamps_all)
            uniform = float(steps[0]) if (steps == steps[0]).all() else None
        elif self._usable:
            self._max_rate = index.max_rate
        if self._usable and not math.isfinite(self._max_rate):  # repeated stamps: no rate
            self._usable = False
        if self._usable:
            self._span = span
            self._uniform = uniform
            # the fastest odometry turn over one scan period bounds the search
            self._period = float(np.median(np.diff(stamps)))
        self._lags = np.arange(-self.max_lag, self.max_lag + self.step / 2, self.step)
        # per lag: pairs, means and co-moments of (laser rate, odometry rate) (Welford)
        self._n = np.zeros(self._lags.size)
        self._mean = np.zeros((2, self._lags.size))
        self._m2 = np.zeros((3, self._lags.size))  # laser, odometry, cross
        self._pending: deque[tuple[float, float]] = deque()  # (laser rate, mid) waiting
        self._previous: tuple[np.ndarray, float] | None = None  # the last scan's (ranges, time)
        self._layout: tuple[float, int] | None = None  # (angle_increment, beams) of the first
        self._max_shift = 0

    def add_odometry(self, stamp: float, yaw: float) -> None:
        """The next odometry sample (with an :class:`OdometryIndex`), in the order read."""
        if not self._usable or (self._added >= self._count and not self._pending):
            return  # no pair to come needs it
        self._history.add(stamp, 0.0, 0.0, yaw)
        if self._pending or self._history.received % 32 == 0:
            self._drain()

    def add(self, scan) -> None:
        """Add the next scan (in stamp order)."""
        self._added += 1
        if not self._usable:
            return
        ranges = np.asarray(scan.ranges, float)
        if self._layout is None:
            increment, n_beams = float(scan.angle_increment), len(scan.ranges)
            self._layout = (increment, n_beams)
            if increment <= 0:
                self._usable = False
                return
            self._max_shift = int(min(
                n_beams // 4, math.ceil(self._max_rate * self._period / increment) + 3,
            ))
        elif len(scan.ranges) != self._layout[1]:
            self._usable = False  # the beam layout changed: no estimate
            return
        # a scan's returns are seen over its sweep: it stands for its middle beam's time
        time = 0.5 * (scan.stamp + scan.end_stamp)
        if self._previous is not None:
            previous, previous_time = self._previous
            dt = time - previous_time
            if 0 < dt < 3 * self._period:
                shift = _scan_rotation(previous, ranges, self._max_shift)
                if math.isfinite(shift):
                    self._pending.append((shift * self._layout[0] / dt,
                                          0.5 * (previous_time + time)))
        self._previous = (ranges, time)
        self._drain()

    def _drain(self, *, everything: bool = False) -> None:
        """Sum the waiting pairs whose odometry rates are final, then drop the odometry no
        pair to come needs (later pairs lie after the last scan)."""
        if not self._usable:
            return
        history = self._history
        while self._pending:
            rate, mid = self._pending[0]
            if not everything and not history.settled(mid + float(self._lags[-1]), after=2):
                break
            self._pending.popleft()
            self._accumulate(rate, mid)
        if self._future is None:
            return  # given whole: nothing to drop
        # pairs to come: those waiting, and those of scans to come (pair k needs scan k)
        oldest = float(self._future[max(self._added, 1) - 1])
        if self._pending:
            oldest = min(oldest, self._pending[0][1])
        history.forget(oldest + float(self._lags[0]), keep=2)

    def _accumulate(self, rate: float, mid: float) -> None:
        query = mid + self._lags
        inside = (query >= self._span[0]) & (query <= self._span[1])
        if not inside.any():
            return
        history = self._history
        stamps, _, _, unwrapped = history.arrays()
        rates = _window_rates(stamps, unwrapped, uniform=self._uniform,
                              starts=history.forgotten == 0, ends=history.complete)
        odom_at = np.interp(query[inside], stamps, rates)
        n = self._n[inside] + 1.0
        self._n[inside] = n
        mean, m2 = self._mean[:, inside], self._m2[:, inside]
        d_laser, d_odom = rate - mean[0], odom_at - mean[1]
        mean[0] += d_laser / n
        mean[1] += d_odom / n
        m2[0] += d_laser * (rate - mean[0])
        m2[1] += d_odom * (odom_at - mean[1])
        m2[2] += d_laser * (odom_at - mean[1])
        self._mean[:, inside], self._m2[:, inside] = mean, m2

    def result(self) -> dict[str, float] | None:
        """The estimate over the scans added (:func:`estimate_pose_lag`'s result); with an
        :class:`OdometryIndex`, once the odometry has all been added."""
        self._drain(everything=True)
        if not self._usable:
            return None
        best = None
        for k, lag in enumerate(self._lags):
            n = self._n[k]
            if n < 10:
                continue
            laser_var, odom_var, cross = self._m2[:, k] / n
            if math.sqrt(max(odom_var, 0.0)) < 1e-3 or math.sqrt(max(laser_var, 0.0)) < 1e-6:
                continue
            r = float(np.clip(cross / math.sqrt(laser_var * odom_var), -1.0, 1.0))
            if best is None or r > best[1]:
                best = (float(lag), r, int(n))
        if best is None or best[1] < 0.3:
            return None
        return {"lag": round(best[0], 6), "correlation": round(best[1], 4), "scans": best[2]}


# ---------------------------------------------------------------------------------------------
# scan matching: a pose stage after the pose source
# ---------------------------------------------------------------------------------------------


def scan_match(
    scans: Sequence[Any],
    poses: Sequence[np.ndarray],
    steps: np.ndarray,
    *,
    laser_odometry: bool,
    end_poses: Sequence[np.ndarray] | None = None,
    max_range: float | None = None,
    params=None,
) -> tuple[list[np.ndarray], list[np.ndarray] | None, dict]:
    """Correct every sensor's poses of the chosen steps by scan matching (``--scan-matching``).

    Each step's first-sensor scan is matched against the recent ones from its pose by the pose
    source, and the correction moves every sensor's pose of the step
    (:class:`evgrid.registration.PoseCorrector`); the node does the same one set at a time.

    Parameters
    ----------
    scans : sequence of sequence of Scan
        Per sensor, its scans by index: anything ``scans[k][i]`` indexes (a list, or a view
        that reads a recording lazily; they are asked for in step order, once per member).
    poses : sequence of (N_k, 3) ndarray of float64
        Per sensor, its scans' poses from the pose source (:func:`place_scans`; NaN: none).
    steps : (S, K) ndarray of int
        The steps, in order: per step, each sensor's scan index (-1: none), as
        :func:`synchronise` pairs them; the first sensor's scan must have a pose.
    laser_odometry : bool, keyword-only
        The pose source is a static robot (:class:`StaticPoses`): the scans are the only motion.
    end_poses : sequence of (N_k, 3) ndarray of float64, optional, keyword-only
        Per sensor, its scans' poses at their last beams (:attr:`Placement.end_poses`): the
        first sensor's returns are deskewed with them before matching, and they are corrected
        with their scans.
    max_range : float, optional, keyword-only
        Returns beyond this (m) are not matched (the pipeline's ``max_range``).
    params : ScanMatchParams, optional, keyword-only

    Returns
    -------
    poses : list of (N_k, 3) ndarray of float64
        New arrays: the corrected poses (rows of scans in no step are unchanged).
    end_poses : list of (N_k, 3) ndarray of float64, or None
        The same for ``end_poses`` (None when not given).
    summary : dict
        :meth:`evgrid.registration.PoseCorrector.summary`, for ``run.json``.
    """
    from evgrid.registration import PoseCorrector

    corrector = PoseCorrector(params, laser_odometry=laser_odometry, max_range=max_range)
    out = [np.array(p, dtype=np.float64, copy=True) for p in poses]
    ends = None if end_poses is None else [np.array(p, dtype=np.float64, copy=True)
                                           for p in end_poses]
    for row in np.asarray(steps).reshape(-1, len(scans)):
        members = [(k, int(i)) for k, i in enumerate(row)
                   if i >= 0 and np.isfinite(poses[k][int(i)]).all()]
        if not members or members[0][0] != 0:
            raise InputFormatError("scan matching needs the first sensor's scan in every step")
        step_scans = [scans[k][i] for k, i in members]
        first_end = None
        if end_poses is not None and np.isfinite(end_poses[0][members[0][1]]).all():
            first_end = [end_poses[0][members[0][1]]]
        corrected = corrector.correct(step_scans, [poses[k][i] for k, i in members],
                                      end_poses=first_end)
        for (k, i), pose in zip(members, corrected):
            out[k][i] = pose
            if ends is not None and end_poses is not None and np.isfinite(end_poses[k][i]).all():
                ends[k][i] = compose(corrector.correction, end_poses[k][i])
    return out, ends, corrector.summary()
