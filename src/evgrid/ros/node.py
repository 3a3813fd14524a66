"""``evgrid-ros``: the detector as a live ROS 2 node (``python -m evgrid.ros`` does the same).

The node subscribes to one or more sensor topics (sensor_msgs/LaserScan, sensor_msgs/PointCloud2
or nav_msgs/OccupancyGrid, with the sensor-data QoS) and optionally nav_msgs/Odometry and /tf,
runs :class:`evgrid.pipeline.Pipeline` (the engine of ``evgrid run``) on every synchronised set,
and publishes

- ``evgrid/state``, ``evgrid/recently_occupied``, ``evgrid/recently_free``: nav_msgs/OccupancyGrid
  (reliable, transient local, keep last ``grid_depth``, default 50; values as in ``evgrid run``'s
  output bag);
- ``evgrid/objects``: visualization_msgs/MarkerArray, one cylinder per moving object;
- ``evgrid/tracks``: visualization_msgs/MarkerArray, per confirmed track an arrow of its
  velocity (1 s) and its id as text (:func:`evgrid.ros.convert.track_markers`);
- ``evgrid/status``: std_msgs/String, a JSON line of counters (``published``: messages sent per
  output topic) and latencies.

The markers are reliable, volatile, keep last ``grid_depth``. **Why the depth:** each step sends
three ~60 KB grids back to back; a subscriber on the operating system's default receive buffer
(Linux: 208 KiB) drops datagrams of such a burst, and reliable delivery re-sends a lost sample
only while it is still in the publisher's history, after the subscriber has answered a
heartbeat. With the depth of 2 that evgrid had, a subscriber on evgrid's loopback profile
received 103 to 134 of 160 ``recently_free`` grids at the recording's rate (no extra load to
two busy cores; the table in ``docs/ROS.md``); 50 steps leave a subscriber seconds to ask again
(``benchmarks/ros_delivery.py``).

**Synchronisation** is ``evgrid run``'s (:func:`evgrid.pipeline.synchronise`): the first sensor is
the clock; each of its messages is paired, for every other sensor, with the message of nearest
stamp within ``sync_tolerance`` (ties to the earlier one), or with none (that sensor's grid is
then unknown). A clock message waits until the nearest message of every other sensor is known:
one stamped at or after it has come, or the next one, expected no sooner than 0.9 of that
sensor's period (median stamp step) after its newest, would be no nearer than the best so far;
it waits at most ``sync_timeout`` seconds (wall clock; a sensor that stopped). The rule looks at
stamps only, so late deliveries do not change the pairs: with messages that arrive in stamp order
per topic, within ``sync_timeout``, and stamp steps of at least 0.9 of the median (the shared
recordings' steps vary by less than 4 %), the pairs are exactly those of ``evgrid run``.

**Falling behind.** Complete sets go to a queue of ``queue_size`` (default 1) that a worker thread
empties; when a new set arrives while the queue is full, the oldest waiting set is dropped and
counted (``dropped``), so the node always works on the newest data instead of queueing (a
deeper queue makes every later output as late as it is long: ``docs/ROS.md``).
A message that cannot be converted (malformed) is logged, counted and skipped; an error while
processing a set is logged, counted (``failed``) and skipped. Neither stops the node.
The odometry and tf buffers are read and changed on the executor thread only (callbacks and
timers); the worker gets each set with its poses and what it needs of their source (the fixed
frame; whether the robot is static, for ``scan_matching``), so it reads no buffer that a
callback changes. The counters (:class:`NodeStats`), which both threads write, are written
under one lock, the one ``evgrid/status`` takes to read them all at once.

**Poses** are ``evgrid run``'s (:func:`evgrid.streams.pose_source` over what has been received):
with ``odom_topic``, the robot's odometry pose (interpolated at each scan's stamp plus its
``time_offsets``) times each sensor's extrinsic; else, when ``/tf`` has been received (only if
the ``tf2_msgs`` package is importable and ``use_tf`` is true), tf from the fixed frame to the
sensor frame (or to ``robot_frame`` times the extrinsic); else a robot standing at the fixed
frame's origin with each sensor at its extrinsic. A scan with no pose yet (odometry or tf not
started, a gap beyond ``pose_tolerance``) is skipped and counted per sensor (``no_pose_scans``;
a set whose clock scan has none: ``no_pose``), with one warning per sensor, as tf's message
filter does; static links re-published on /tf hold from their first stamp. The node keeps the
last ``cache_duration`` seconds (default 10, as tf2's buffer) of odometry and of each /tf edge
(:class:`evgrid.transforms.TfBuffer` with ``cache``), so its memory does not grow with the time
it runs; a scan stamped before what is kept has no pose. The
poses are then corrected by scan matching as ``evgrid run`` corrects them
(:class:`evgrid.registration.PoseCorrector`): by default when they come from odometry or tf
(``scan_matching`` not set), never with ``scan_matching: false``, and with ``scan_matching:
true`` also for a robot static by the above (laser odometry); the choice is made at the first
set, and ``evgrid/status`` reports ``scan_matching`` (its drift against the odometry). When a
later set is placed otherwise (tf or odometry that came after the first sets, a static
robot's; tf's root frame changed) the pipeline starts over in the new fixed frame with the
choice made anew (``pose_source_changes``, one log line each).

**Time.** A message stamped earlier than the previous one of its topic (a replay that loops or
restarts) drops what was buffered from the old timeline, and the first set stamped earlier than
the previous set resets the detector and the window (``resets``).

Parameters (all read once at start-up; see ``examples/ros/evgrid.params.yaml``) are generated
from the fields of :class:`~evgrid.streams.StreamParams`, :class:`~evgrid.pipeline.PipelineParams`
and :class:`evgrid.DetectorParams`, as ``evgrid run``'s options are
(:mod:`evgrid.ros.parameters`), plus the node's own
(:data:`~evgrid.ros.parameters.NODE_PARAMETERS`).
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from std_msgs.msg import String

from evgrid.errors import EvgridError, InputFormatError, ParameterError, PoseUnavailableError
from evgrid.ros import convert
from evgrid.ros.parameters import dynamic_type, from_ros, parameter_table

if TYPE_CHECKING:
    from evgrid.pipeline import Pipeline

__all__ = ["EvgridNode", "NodeStats", "main"]

SENSOR_TYPES = {
    "LaserScan": "sensor_msgs/msg/LaserScan",
    "PointCloud2": "sensor_msgs/msg/PointCloud2",
    "OccupancyGrid": "nav_msgs/msg/OccupancyGrid",
}

OBJECTS_TOPIC = "/evgrid/objects"
TRACKS_TOPIC = "/evgrid/tracks"

#: name: (default, description, field or None); generated from the parameter records
PARAMETERS = parameter_table()


@dataclass
class NodeStats:
    """The node's counters (published as JSON on ``evgrid/status``).

    The executor thread (callbacks, timers) and the worker thread both write them, always
    under the node's lock (``EvgridNode._count``); :meth:`as_dict` is read under it too.
    """

    received: dict[str, int] = field(default_factory=dict)
    malformed: int = 0
    sets: int = 0
    processed: int = 0
    dropped: int = 0
    failed: int = 0
    no_pose: int = 0  # sets skipped: the clock sensor's scan had no pose
    no_pose_scans: dict[str, int] = field(default_factory=dict)  # per sensor: scans without pose
    unpaired: int = 0
    resets: int = 0
    pose_source_changes: int = 0  # pipeline restarts: the sets' placing changed (tf came late)
    odometry_lag: dict | None = None  # evgrid.streams.estimate_pose_lag over recent scans
    scan_matching: dict | None = None  # PoseCorrector.summary() with scan_matching
    published: dict[str, int] = field(default_factory=dict)  # messages sent per output topic
    latencies: list[float] = field(default_factory=list)  # set complete -> published, seconds

    def as_dict(self) -> dict:
        lat = np.asarray(self.latencies[-1000:], dtype=np.float64) * 1e3
        # a snapshot: the counter dicts are copied, not shared with the node that counts on
        out = {k: dict(v) if isinstance(v, dict) else v for k, v in self.__dict__.items()
               if k != "latencies"}
        out["latency_ms"] = (
            {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
             "max": float(lat.max()), "last": float(lat[-1])} if lat.size else None
        )
        return out


class _Placing(NamedTuple):
    """What the worker needs of a set's pose source to start a pipeline, decided on the
    executor thread when the set was placed (the worker reads no pose buffer)."""

    fixed_frame: str  # the outputs' frame
    static: bool  # no odometry and no tf: scan matching is laser odometry


@dataclass
class _Input:
    record: object  # Scan or OccupancyGridRecord
    stamp: float
    arrival: float  # time.monotonic() when the callback got it
    header_stamp: object = None  # the message's builtin_interfaces/Time, for the outputs


def _tf_available() -> bool:
    try:
        import tf2_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True


class EvgridNode(Node):
    """The ``evgrid`` node; see the module docstring for topics, timing and parameters.

    Parameters
    ----------
    node_name : str, keyword-only
    **kwargs
        Passed to :class:`rclpy.node.Node` (for example ``parameter_overrides``).

    Raises
    ------
    ParameterError
        A parameter is out of range or the sensors cannot be placed (no extrinsic, no tf, no
        odometry for several sensors).
    """

    # set from the parameters of the same names by _read_parameters (seconds)
    sync_timeout: float
    marker_lifetime: float

    def __init__(self, *, node_name: str = "evgrid", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, (default, description, option) in PARAMETERS.items():
            self.declare_parameter(
                name, default, ParameterDescriptor(description=description, read_only=True,
                                                   dynamic_typing=dynamic_type(option))
            )
        self._read_parameters()
        self.stats = NodeStats(received={s.topic: 0 for s in self.specs},
                               no_pose_scans={s.topic: 0 for s in self.specs})
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._queue: deque = deque()
        self._stopping = False
        self._pipeline: Pipeline | None = None
        self._corrector = None
        self._placed: _Placing | None = None  # the placing the pipeline was started with
        self._last_stamp: float | None = None
        self._clock_pending: deque[_Input] = deque(maxlen=64)
        self._others: list[deque[_Input]] = [deque(maxlen=64) for _ in self.specs[1:]]
        # odometry and /tf: the last cache_duration seconds (tf2's buffer keeps 10 s)
        self._odom: deque = deque()  # (stamp, x, y, yaw), in arrival order
        self._odom_newest = -math.inf
        self._odom_frames: tuple[str, str] | None = None
        self._tf_records: deque = deque()  # /tf records, to rebuild after a jump back in time
        self._tf_newest = -math.inf
        self._tf_static: dict[str, object] = {}
        self._tf_buffer = self._new_tf_buffer()
        self._warned: dict[str, float] = {}
        self._lag_scans: deque = deque(maxlen=300)  # the clock laser's recent scans
        self._set_source = None  # the pose source of the set being placed
        self._newest: dict[int, float] = {}

        latched = QoSProfile(depth=self.grid_depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        from nav_msgs.msg import OccupancyGrid
        from visualization_msgs.msg import MarkerArray

        from evgrid.io import FLAG_TOPICS, STATE_TOPIC

        self._grid_pubs = {
            topic: self.create_publisher(OccupancyGrid, topic.lstrip("/"), latched)
            for topic in (STATE_TOPIC, *FLAG_TOPICS)
        }
        markers = QoSProfile(depth=self.grid_depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE,
                             history=HistoryPolicy.KEEP_LAST)
        self._marker_pub = self.create_publisher(MarkerArray, OBJECTS_TOPIC.lstrip("/"), markers)
        self._track_pub = self.create_publisher(MarkerArray, TRACKS_TOPIC.lstrip("/"), markers)
        self._status_pub = self.create_publisher(String, "evgrid/status", 10)

        self._warm_up()
        for index, (spec, msgtype) in enumerate(zip(self.specs, self.sensor_msgtypes)):
            cls = convert.message_class(msgtype)
            self.create_subscription(
                cls, spec.topic, lambda msg, i=index: self._on_sensor(i, msg),
                qos_profile_sensor_data,
            )
        if self.odom_topic:
            from nav_msgs.msg import Odometry

            self.create_subscription(Odometry, self.odom_topic, self._on_odom,
                                     qos_profile_sensor_data)
        self.tf_enabled = bool(self.get_parameter("use_tf").value) and _tf_available()
        if self.tf_enabled:
            from tf2_msgs.msg import TFMessage

            self.create_subscription(TFMessage, "/tf", lambda m: self._on_tf(m, False), 100)
            static_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.create_subscription(TFMessage, "/tf_static", lambda m: self._on_tf(m, True),
                                     static_qos)
        if (not self.odom_topic and not self.tf_enabled and len(self.specs) > 1
                and any(s.extrinsic is None for s in self.specs)):
            missing = [s.topic for s in self.specs if s.extrinsic is None]
            raise ParameterError(
                f"sensors {', '.join(missing)} have no extrinsic and there is no odometry or tf "
                "(tf2_msgs is not installed or use_tf is false); give each as TOPIC=x,y,yaw"
            )
        self.create_timer(0.02, self._on_timer)
        self.create_timer(1.0, self._publish_status)
        if self.odom_topic and self.sensor_kinds[0] == "LaserScan":
            # rclpy types a timer callback as returning None; it drops what estimate_lag returns
            # (unused-ignore: without the ros extra rclpy is untyped)
            self.create_timer(10.0, self.estimate_lag)  # type: ignore[arg-type, unused-ignore]
        self._worker = threading.Thread(target=self._work, name="evgrid-worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"evgrid: sensors {', '.join(s.topic for s in self.specs)}; poses from "
            + ("odometry " + self.odom_topic if self.odom_topic
               else "tf (or parameters)" if self.tf_enabled else "parameters")
        )

    # -- parameters ------------------------------------------------------------------------
    def _param(self, name: str):
        return self.get_parameter(name).value

    def _read_parameters(self) -> None:
        from evgrid.pipeline import pipeline_params, stream_params
        from evgrid.streams import parse_sensor

        texts = [t for t in self._param("sensors") if str(t).strip()]
        if not texts:
            raise ParameterError("parameter 'sensors' needs at least one topic")
        self.specs = tuple(parse_sensor(str(t)) for t in texts)
        kinds = [str(k) or "LaserScan" for k in self._param("sensor_types")] or ["LaserScan"]
        if len(kinds) == 1:
            kinds = kinds * len(self.specs)
        if len(kinds) != len(self.specs):
            raise ParameterError(
                f"sensor_types has {len(kinds)} values for {len(self.specs)} sensors; give one "
                "per sensor or a single one"
            )
        bad = [k for k in kinds if k not in SENSOR_TYPES]
        if bad:
            raise ParameterError(
                f"sensor_types {bad[0]!r} is not supported; allowed: {', '.join(SENSOR_TYPES)}"
            )
        self.sensor_kinds = tuple(kinds)
        self.grid_inputs = kinds[0] == "OccupancyGrid"
        if any((k == "OccupancyGrid") != self.grid_inputs for k in kinds):
            raise ParameterError(
                "sensor_types: OccupancyGrid sensors cannot be mixed with scan sensors "
                "(LaserScan, PointCloud2); use all of one kind"
            )
        self.sensor_msgtypes = tuple(SENSOR_TYPES[k] for k in kinds)
        for name in ("sync_timeout", "marker_lifetime"):
            value = float(self._param(name))
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"parameter {name!r} must be >= 0 seconds, got {value!r}")
            setattr(self, name, value)
        self.cache_duration = float(self._param("cache_duration"))
        if not (math.isfinite(self.cache_duration) and self.cache_duration > 0):
            raise ParameterError(
                f"parameter 'cache_duration' must be > 0 seconds, got {self.cache_duration!r}"
            )
        self.queue_size = int(self._param("queue_size"))
        if self.queue_size < 1:
            raise ParameterError(f"parameter 'queue_size' must be >= 1, got {self.queue_size}")
        self.grid_depth = int(self._param("grid_depth"))
        if self.grid_depth < 1:
            raise ParameterError(f"parameter 'grid_depth' must be >= 1, got {self.grid_depth}")
        # the records check every other parameter, once, as for evgrid run
        values = {option.name: from_ros(option, self._param(name))
                  for name, (_, _, option) in PARAMETERS.items() if option is not None}
        self.stream = stream_params(values)
        self.offsets = self.stream.offset_of(self.specs)
        self.odom_topic = self.stream.odom or ""
        self.sync_tolerance = self.stream.sync_tolerance
        self.pipeline_params = pipeline_params(values, self.specs,
                                               fixed_frame=self.stream.fixed_frame or "map")
        self.detector_params = self.pipeline_params.detector

    def _warm_up(self) -> None:
        """One throwaway step on synthetic input before subscribing, so that the compiled
        kernels are loaded (a few hundred ms the first time) before the first real message."""
        from evgrid.detector import DynamicGridDetector
        from evgrid.grid import GridGeometry
        from evgrid.pipeline import Pipeline, SensorSpec
        from evgrid.sensors import Scan

        started = time.monotonic()
        n = len(self.specs)
        if self.grid_inputs:
            grid = np.full((8, 8), -1, dtype=np.int8)
            grid[2:4, 2:4] = 100
            grid[5:, :] = 0
            detector = DynamicGridDetector(self.detector_params)
            for _ in range(2):
                result = detector.step([grid] * n)
            state, flags = result.state, result.dynamic
            geometry = GridGeometry(self.pipeline_params.resolution, (8, 8), frame_id="warm_up")
        else:
            resolution = self.pipeline_params.resolution
            pipeline = Pipeline(replace(
                self.pipeline_params, sensors=tuple(SensorSpec(f"/warm_up_{k}") for k in range(n)),
                size=40 * resolution, fixed_frame="warm_up", max_range=None,
            ))
            for step in range(2):
                scan = Scan(ranges=np.full(90, 0.5 + step * resolution * 3),
                            angle_min=-math.pi / 4, angle_increment=math.pi / 180,
                            range_min=0.01, range_max=15 * resolution, stamp=float(step))
                out = pipeline.step(float(step), [scan] * n, [(0.0, 0.0, 0.0)] * n)
            state, flags, geometry = out.state, out.recently_occupied, out.geometry
        convert.grid_messages(1.0, geometry, state, flags, flags)
        convert.object_markers(1.0, geometry.frame_id, [])
        convert.track_markers(1.0, geometry.frame_id, [])
        self.get_logger().debug(f"warm-up took {time.monotonic() - started:.3f} s")

    # -- callbacks (executor thread) -------------------------------------------------------
    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        with self._lock:  # the worker warns too (a set it skips)
            if now - self._warned.get(key, -1e9) < 2.0:  # one warning per key and 2 s
                return
            self._warned[key] = now
        self.get_logger().warning(text)

    def _convert_sensor(self, index: int, msg):
        record = convert.to_record(msg, topic=self.specs[index].topic)
        kind = self.sensor_kinds[index]
        if kind == "PointCloud2":
            from evgrid.streams import cloud_to_scan

            record = cloud_to_scan(record, self.stream.height_band)  # evgrid run's virtual scan
        if kind != "OccupancyGrid" and not np.isfinite(record.stamp):
            raise InputFormatError("the header stamp is not finite")
        return record

    def _on_sensor(self, index: int, msg) -> None:
        arrival = time.monotonic()
        topic = self.specs[index].topic
        try:
            record = self._convert_sensor(index, msg)
        except Exception as err:  # a bad message never stops the node
            self._count("malformed")
            self._warn(f"bad:{topic}", f"skipping a malformed message on {topic}: "
                       f"{' '.join(str(err).split()) or type(err).__name__}")
            return
        self._count("received", key=topic)
        item = _Input(record, float(record.stamp), arrival, msg.header.stamp)
        last = self._newest.get(index)
        if last is not None and item.stamp < last:
            self._forget_after(item.stamp + self.sync_tolerance)
        self._newest[index] = item.stamp
        if index == 0:
            self._clock_pending.append(item)
            if self.odom_topic and self.sensor_kinds[0] == "LaserScan":
                self._lag_scans.append(record)
        else:
            self._others[index - 1].append(item)
        self._assemble()

    def _forget_after(self, stamp: float) -> None:
        """Time went back (a replay restarted): drop what was buffered from the old timeline."""
        keep = [i for i in self._clock_pending if i.stamp <= stamp]
        self._clock_pending.clear()
        self._clock_pending.extend(keep)
        for buffer in self._others:
            keep = [i for i in buffer if i.stamp <= stamp]
            buffer.clear()
            buffer.extend(keep)
        keep_scans = [r for r in self._lag_scans if r.stamp <= stamp]
        self._lag_scans.clear()
        self._lag_scans.extend(keep_scans)
        keep_odom = [o for o in self._odom if o[0] <= stamp + 1.0]
        self._odom.clear()
        self._odom.extend(keep_odom)
        self._odom_newest = max((o[0] for o in keep_odom), default=-math.inf)
        keep_tf = [t for t in self._tf_records if t.stamp <= stamp + 1.0]
        self._tf_records.clear()
        self._tf_newest = -math.inf
        self._tf_buffer = self._new_tf_buffer()
        self.add_transforms([*self._tf_static.values(), *keep_tf])

    def _on_odom(self, msg) -> None:
        try:
            pose = convert.to_record(msg, topic=self.odom_topic)
            values = (pose.stamp, pose.x, pose.y, pose.yaw)
            if not all(math.isfinite(v) for v in values):
                raise InputFormatError("the pose or stamp is not finite")
        except Exception as err:
            self._count("malformed")
            self._warn("bad:odom", f"skipping a malformed odometry message: {err}")
            return
        if self._odom_frames is None:
            self._odom_frames = (pose.frame_id or "odom", pose.child_frame_id or "base_link")
        self._odom.append(values)
        self._odom_newest = max(self._odom_newest, values[0])
        while self._odom and self._odom[0][0] < self._odom_newest - self.cache_duration:
            self._odom.popleft()

    def _on_tf(self, msg, static: bool) -> None:
        try:
            records = convert.to_record(msg, topic="/tf_static" if static else "/tf")
        except Exception as err:
            self._count("malformed")
            self._warn("bad:tf", f"skipping a malformed tf message: {err}")
            return
        self.add_transforms(records)

    def _new_tf_buffer(self):
        from evgrid.transforms import TfBuffer

        return TfBuffer(tolerance=self.stream.pose_tolerance, cache=self.cache_duration)

    def add_transforms(self, records) -> None:
        """Add :class:`evgrid.transforms.Transform2D` records (what ``/tf`` messages become);
        each edge keeps its last ``cache_duration`` seconds."""
        for t in records:
            try:
                self._tf_buffer.add(t)
            except InputFormatError as err:  # not a tree: that transform is skipped
                self._count("malformed")
                self._warn("bad:tf", f"skipping a transform: {err}")
                continue
            if t.static:
                self._tf_static[t.child] = t
            else:
                self._tf_records.append(t)
                self._tf_newest = max(self._tf_newest, t.stamp)
        while self._tf_records and (
                self._tf_records[0].stamp < self._tf_newest - self.cache_duration):
            self._tf_records.popleft()

    @property
    def buffered(self) -> dict[str, int]:
        """Pose samples held now: odometry messages, /tf samples (in the tf buffer and kept
        for a jump back in time); each bounded by ``cache_duration``."""
        return {"odometry": len(self._odom), "tf": self._tf_buffer.samples,
                "tf_records": len(self._tf_records)}

    def _on_timer(self) -> None:
        self._assemble(now=time.monotonic())

    # -- synchronisation -------------------------------------------------------------------
    def _nearest(self, buffer: deque, stamp: float) -> _Input | None:
        best, best_gap = None, math.inf
        for item in buffer:  # ties go to the earlier message, as evgrid.pipeline.synchronise
            gap = abs(item.stamp - stamp)
            if gap < best_gap:
                best, best_gap = item, gap
        return best if best is not None and best_gap <= self.sync_tolerance else None

    def _period(self, buffer: deque) -> float | None:
        """The median stamp step of a sensor's recent messages (None with fewer than three)."""
        if len(buffer) < 3:
            return None
        steps = np.diff([item.stamp for item in list(buffer)[-21:]])
        steps = steps[steps > 0]
        return float(np.median(steps)) if steps.size else None

    def _decided(self, buffer: deque, stamp: float) -> bool:
        """Whether the nearest message to ``stamp`` is known: one stamped at or after it has
        come, or the next one (expected no sooner than 0.9 of the sensor's period after the
        newest) would be no nearer than the best so far (a tie goes to the earlier), or beyond
        the tolerance."""
        if not buffer:
            return False
        newest = buffer[-1].stamp
        if newest >= stamp:
            return True
        period = self._period(buffer)
        if period is None:
            return False
        next_gap = newest + 0.9 * period - stamp  # the smallest gap a later message can have
        best_gap = min(abs(item.stamp - stamp) for item in buffer)
        return next_gap > self.sync_tolerance or next_gap >= best_gap

    def _assemble(self, now: float | None = None) -> None:
        while self._clock_pending:
            clock = self._clock_pending[0]
            waited = (now if now is not None else time.monotonic()) - clock.arrival
            decided = all(self._decided(buffer, clock.stamp) for buffer in self._others)
            if not (decided or waited >= self.sync_timeout):
                return
            self._clock_pending.popleft()
            members = [clock] + [self._nearest(buffer, clock.stamp) for buffer in self._others]
            for buffer in self._others:  # keep what a later clock message may still pair with
                while buffer and buffer[0].stamp < clock.stamp - self.sync_tolerance - 1.0:
                    buffer.popleft()
            self._count("unpaired", sum(m is None for m in members[1:]))
            self._enqueue(members)

    def _enqueue(self, members: list) -> None:
        try:
            poses = self._poses(members)
        except EvgridError:
            self._count("no_pose")  # counted and logged per sensor by _poses
            return
        end_poses = self._end_poses(members, poses)
        placing = self._placing(members)
        complete = max(m.arrival for m in members if m is not None)
        with self._ready:
            self.stats.sets += 1
            while len(self._queue) >= self.queue_size:
                self._queue.popleft()
                self.stats.dropped += 1
            self._queue.append((members, poses, end_poses, placing, complete))
            self._ready.notify()

    # -- poses (executor thread: the callbacks change these buffers) -----------------------
    def _placing(self, members: list) -> _Placing | None:
        """The fixed frame and kind of the pose source that placed ``members`` (by
        :meth:`_poses`), for the worker; None for OccupancyGrid sensors (no pose source)."""
        source = self._set_source
        if self.grid_inputs or source is None:
            return None
        from evgrid.streams import StaticPoses

        return _Placing(source.fixed_frame, isinstance(source, StaticPoses))

    def _tf(self):
        return self._tf_buffer if self._tf_buffer.frames else None

    def _pose_source(self, frames: list[str]):
        """:func:`evgrid.streams.pose_source` over what has been received so far."""
        from evgrid.streams import Odometry, pose_source

        odometry = None
        if self.odom_topic:
            if not self._odom or self._odom_frames is None:
                raise PoseUnavailableError(f"no odometry on {self.odom_topic} yet")
            odom = np.asarray(self._odom, dtype=np.float64)
            odometry = Odometry(self.odom_topic, odom[:, 0], odom[:, 1:],
                                frame=self._odom_frames[0], child_frame=self._odom_frames[1])
        try:
            return pose_source(self.specs, frames, self.stream, odometry=odometry, tf=self._tf(),
                               grid_inputs=self.grid_inputs)
        except InputFormatError as err:  # a frame tf has not brought yet
            raise PoseUnavailableError(str(err)) from err

    def fixed_frame(self, clock_frame: str = "") -> str:
        """The frame of the outputs (see the ``fixed_frame`` parameter); ``clock_frame`` is the
        clock sensor's frame, whose tf root is the default when poses come from tf."""
        frames = [clock_frame] + [s.frame or "" for s in self.specs[1:]]
        try:
            return self._pose_source(frames).fixed_frame
        except EvgridError:
            return self.stream.fixed_frame or "map"

    def _poses(self, members: list) -> list:
        """Each member's sensor pose in the fixed frame (None for a missing member, or one
        without a pose yet); raises PoseUnavailableError when the clock sensor has none."""
        if self.grid_inputs:
            return [None] * len(members)
        frames = [
            spec.frame or (m.record.frame_id if m is not None else "")
            for spec, m in zip(self.specs, members)
        ]
        try:
            source = self._pose_source(frames)
        except PoseUnavailableError as err:
            self._no_pose(self.specs[0].topic, err)
            raise
        self._set_source = source  # for _end_poses of the same set
        poses: list[tuple[float, ...] | None] = []
        for k, member in enumerate(members):
            if member is None:
                poses.append(None)
                continue
            spec = self.specs[k]
            try:
                pose = source.sensor_pose(spec, frames[k], member.stamp + self.offsets[k])
            except InputFormatError as err:
                self._no_pose(spec.topic, err)
                if k == 0:
                    raise  # the clock sensor needs a pose, as in evgrid run
                pose = None
            poses.append(None if pose is None else tuple(float(v) for v in pose))
        return poses

    def _end_poses(self, members: list, poses: list) -> list | None:
        """Each scan's pose at its last beam (``Scan.end_stamp``), as ``evgrid run`` deskews;
        None where there is none yet (that scan is cast from its first pose)."""
        if self.grid_inputs:
            return None
        frames = [spec.frame or (m.record.frame_id if m is not None else "")
                  for spec, m in zip(self.specs, members)]
        source = self._set_source
        if source is None:
            return None
        ends: list = []
        for k, (member, pose) in enumerate(zip(members, poses)):
            if member is None or pose is None:
                ends.append(None)
                continue
            end = member.record.end_stamp
            if end == member.stamp:
                ends.append(pose)
                continue
            try:
                ends.append(tuple(float(v) for v in source.sensor_pose(
                    self.specs[k], frames[k], end + self.offsets[k])))
            except EvgridError:
                ends.append(None)
        return ends

    def _no_pose(self, topic: str, err: Exception) -> None:
        """Count a scan without a pose; the first of each sensor is logged, as ROS's tf message
        filter warns once about a transform it waits for."""
        if self._count("no_pose_scans", key=topic) == 0:
            self.get_logger().warning(
                f"sensor {topic}: skipping scans without a pose (counted in evgrid/status "
                f"no_pose_scans): {' '.join(str(err).split())}"
            )

    def estimate_lag(self) -> dict | None:
        """Measure how far the odometry lags the clock laser over the recent scans
        (:func:`evgrid.streams.estimate_pose_lag`, as ``evgrid run`` reports it); the result is
        in ``evgrid/status`` as ``odometry_lag`` (None while the robot has hardly turned)."""
        from evgrid.streams import Odometry, estimate_pose_lag

        if len(self._lag_scans) < 20 or len(self._odom) < 20:
            return None
        odom = np.asarray(sorted(self._odom), dtype=np.float64)
        found = estimate_pose_lag(sorted(self._lag_scans, key=lambda r: r.stamp),
                                  Odometry(self.odom_topic, odom[:, 0], odom[:, 1:]))
        if found is not None:
            with self._lock:
                self.stats.odometry_lag = found
        return found

    # -- processing (worker thread) --------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._ready:
                while not self._queue and not self._stopping:
                    self._ready.wait(0.5)
                if self._stopping:
                    return
                members, poses, end_poses, placing, complete = self._queue.popleft()
            try:
                out = self.process(members, poses, end_poses, placing=placing)
                self._publish(out, members[0].header_stamp)
                published = time.monotonic()
                with self._lock:
                    self.stats.processed += 1
                    self.stats.latencies.append(published - complete)
                    if len(self.stats.latencies) > 100_000:
                        del self.stats.latencies[:50_000]
            except Exception as err:  # a set that cannot be processed is skipped
                with self._lock:
                    self.stats.failed += 1
                self._warn("step", f"skipping the set at {members[0].stamp:.3f} s: "
                           f"{' '.join(str(err).split()) or type(err).__name__}")
                continue
            self._publish_status()

    def process(self, members: list, poses: list, end_poses: list | None = None, *,
                placing: _Placing | None = None):
        """Run one synchronised set through the pipeline (``end_poses``: each scan's pose at
        its last beam, for deskewing); returns its :class:`evgrid.pipeline.StepOutput`.

        ``placing``: the fixed frame and kind of the pose source that placed the set
        (:meth:`_placing`), as the worker thread gets it with each set: the odometry and tf
        buffers belong to the executor thread, whose callbacks change them while the worker
        runs. Without it (a caller on the executor thread) they are read here."""
        stamp = members[0].stamp
        if self._last_stamp is not None and stamp < self._last_stamp:
            self.get_logger().info(
                f"time went back from {self._last_stamp:.3f} to {stamp:.3f} s: starting over"
            )
            self._pipeline = None
            self._count("resets")
        self._last_stamp = stamp
        if self.grid_inputs:
            return self._process_grids(members)
        if placing is None:
            placing = self._placing_from_buffers(members)
        if self._pipeline is not None and placing != self._placed:
            self._pose_source_changed(self._placed, placing)
            self._pipeline = None
        if self._pipeline is None:
            from evgrid.pipeline import Pipeline

            self._pipeline = Pipeline(replace(self.pipeline_params,
                                              fixed_frame=placing.fixed_frame))
            self._corrector = self._pose_corrector(placing)
            self._placed = placing
        scans = [m.record if m is not None and p is not None else None
                 for m, p in zip(members, poses)]
        if self._corrector is not None:  # evgrid run's --scan-matching, one set at a time
            from evgrid.transforms import compose

            poses = self._corrector.correct(scans, poses, end_poses=end_poses)
            if end_poses is not None:
                end_poses = [None if e is None else tuple(compose(self._corrector.correction, e))
                             for e in end_poses]
            with self._lock:
                self.stats.scan_matching = self._corrector.summary()
        return self._pipeline.step(stamp, scans, poses, scan_end_poses=end_poses)

    def _placing_from_buffers(self, members: list) -> _Placing:
        """The set's :class:`_Placing` read from the pose buffers, for a caller of
        :meth:`process` on the executor thread that gives none (the worker always does)."""
        from evgrid.streams import StaticPoses

        frames = [spec.frame or (m.record.frame_id if m is not None else "")
                  for spec, m in zip(self.specs, members)]
        try:
            static = isinstance(self._pose_source(frames), StaticPoses)
        except EvgridError:
            static = False
        return _Placing(self.fixed_frame(frames[0]), static)

    def _pose_source_changed(self, before: _Placing | None, now: _Placing) -> None:
        """The sets are now placed otherwise than the pipeline's first (odometry or tf came
        after the first sets, a static robot's; or tf's root changed): the pipeline starts
        over in the new fixed frame, with scan matching decided anew; counted and logged."""
        def describe(placing: _Placing | None) -> str:
            if placing is None:
                return "none"
            kind = "a static robot" if placing.static else "odometry or tf"
            return f"{kind} in {placing.fixed_frame!r}"

        self._count("pose_source_changes")
        matching = "on" if self.stream.matches_scans(static=now.static) else "off"
        self.get_logger().info(
            f"poses now from {describe(now)}, were from {describe(before)}: starting over "
            f"(scan matching {matching}; counted in evgrid/status pose_source_changes)"
        )

    def _pose_corrector(self, placing: _Placing):
        """A :class:`evgrid.registration.PoseCorrector` when ``scan_matching`` applies
        (:meth:`evgrid.streams.StreamParams.matches_scans`, as in ``evgrid run``: by default
        when the poses come from odometry or tf, which it refines; ``true`` with neither, a
        static robot: laser odometry), else None. Decided when the pipeline starts: at the
        first set, after a reset and when the placing changes."""
        from evgrid.registration import PoseCorrector

        if not self.stream.matches_scans(static=placing.static):
            return None
        return PoseCorrector(laser_odometry=placing.static,
                             max_range=self.pipeline_params.max_range)

    def _process_grids(self, members: list):
        """OccupancyGrid sensors: :meth:`evgrid.pipeline.Pipeline.step_grids` (the first
        sensor's grid is the window, the others are aligned onto it)."""
        if self._pipeline is None:
            from evgrid.pipeline import Pipeline

            self._pipeline = Pipeline(self.pipeline_params)
        resets = self._pipeline.n_resets
        out = self._pipeline.step_grids(
            members[0].stamp, [m.record if m is not None else None for m in members]
        )
        if self._pipeline.n_resets > resets:
            self._count("resets", self._pipeline.n_resets - resets)
        return out

    def _publish(self, out, header_stamp=None) -> None:
        stamp = out.stamp if header_stamp is None else header_stamp
        grids = convert.grid_messages(stamp, out.geometry, out.state, out.recently_occupied,
                                      out.recently_free)
        for topic, msg in grids.items():
            self._grid_pubs[topic].publish(msg)
            self._count("published", key=topic)
        self._marker_pub.publish(convert.object_markers(
            stamp, out.geometry.frame_id, out.objects, lifetime=self.marker_lifetime,
        ))
        self._count("published", key=OBJECTS_TOPIC)
        self._track_pub.publish(convert.track_markers(
            stamp, out.geometry.frame_id, out.tracks, lifetime=self.marker_lifetime,
        ))
        self._count("published", key=TRACKS_TOPIC)

    def _count(self, name: str, n: int = 1, *, key: str | None = None) -> int:
        """Add ``n`` to the counter ``name`` of :attr:`stats` (with ``key``, to that entry
        of the counter dict ``name``) under ``_lock``, and return the count before.

        The executor's callbacks and the worker thread both count, and ``evgrid/status`` takes
        every counter at once under the same lock (from either thread); a read-modify-write
        outside it could lose an update or be seen half done. Never called holding the lock
        (it is not re-entrant): the few counts made inside a locked block (``sets``,
        ``dropped``, ``processed``, ``failed``) are written there directly.
        """
        with self._lock:
            if key is None:
                before = getattr(self.stats, name)
                setattr(self.stats, name, before + n)
            else:
                counts = getattr(self.stats, name)
                before = counts.get(key, 0)
                counts[key] = before + n
        return before

    def _publish_status(self) -> None:
        with self._lock:
            text = json.dumps(self.stats.as_dict(), sort_keys=True)
        msg = String()
        msg.data = text
        try:
            self._status_pub.publish(msg)
        except Exception:  # the context is going down
            pass

    def close(self) -> dict:
        """Stop the worker and return the final counters."""
        with self._ready:
            self._stopping = True
            self._ready.notify_all()
        self._worker.join(timeout=5.0)
        with self._lock:
            return self.stats.as_dict()


def _split_localhost(argv: list[str]) -> tuple[bool, list[str]]:
    if "--ros-args" in argv:
        head, tail = argv[: argv.index("--ros-args")], argv[argv.index("--ros-args"):]
    else:
        head, tail = argv, []
    return "--localhost" in head, [a for a in head if a != "--localhost"] + tail


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``evgrid-ros [--localhost] [--ros-args ...]``.

    ``--localhost`` keeps DDS on 127.0.0.1 (:func:`evgrid.ros.localhost_environment`, with the
    current ``ROS_DOMAIN_ID``). Parameters come as usual:
    ``--ros-args --params-file examples/ros/evgrid.params.yaml`` or ``-p name:=value``.
    At exit the node prints its counters as one JSON line on stdout.
    """
    from evgrid.ros import localhost_environment

    argv = list(sys.argv[1:] if argv is None else argv)
    if "-h" in argv[:1] or "--help" in argv[:1]:
        print(__doc__)
        print("parameters:")
        for name, (default, description, _) in PARAMETERS.items():
            print(f"  {name} (default {default!r}): {description}")
        return 0
    localhost, rest = _split_localhost(argv)
    if localhost:
        try:
            os.environ.update(localhost_environment(os.environ.get("ROS_DOMAIN_ID") or 0))
        except EvgridError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    rclpy.init(args=["evgrid-ros", *rest])
    node = None
    try:
        node = EvgridNode()
    except (EvgridError, ValueError) as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        if rclpy.ok():
            rclpy.shutdown()
        return 2
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        summary = node.close()
        print(json.dumps({"evgrid_ros": summary}, sort_keys=True), flush=True)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
