"""``evgrid-ros``: the detector as a live ROS 2 node (``python -m evgrid.ros`` does the same).

The node subscribes to one or more sensor topics (sensor_msgs/LaserScan, sensor_msgs/PointCloud2
or nav_msgs/OccupancyGrid, with the sensor-data QoS) and optionally nav_msgs/Odometry and /tf,
runs :class:`evgrid.pipeline.Pipeline` (the engine of ``evgrid run``) on every synchronised set,
and publishes

- ``evgrid/state``, ``evgrid/recently_occupied``, ``evgrid/recently_free``: nav_msgs/OccupancyGrid
  (reliable, transient local, depth 2; values as in ``evgrid run``'s output bag);
- ``evgrid/objects``: visualization_msgs/MarkerArray, one cylinder per moving object;
- ``evgrid/status``: std_msgs/String, a JSON line of counters and latencies.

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
counted (``dropped``), so the node always works on the newest data instead of queueing.
A message that cannot be converted (malformed) is logged, counted and skipped; an error while
processing a set is logged, counted (``failed``) and skipped. Neither stops the node.

**Poses** follow ``evgrid run``: with ``odom_topic``, the robot's odometry pose (interpolated at
each scan's stamp) times each sensor's extrinsic; else, when ``/tf`` has been received (only if
the ``tf2_msgs`` package is importable and ``use_tf`` is true), tf from the fixed frame to the
sensor frame (or to ``robot_frame`` times the extrinsic); else a robot standing at the fixed
frame's origin with each sensor at its extrinsic.

**Time.** A message stamped earlier than the previous one of its topic (a replay that loops or
restarts) drops what was buffered from the old timeline, and the first set stamped earlier than
the previous set resets the detector and the window (``resets``).

Parameters (all read once at start-up; see ``examples/ros/evgrid.params.yaml``) mirror
``evgrid run``'s options and :class:`evgrid.DetectorParams`.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field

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

from evgrid.errors import EvgridError, InputFormatError, ParameterError
from evgrid.ros import convert

__all__ = ["EvgridNode", "NodeStats", "main"]

SENSOR_TYPES = {
    "LaserScan": "sensor_msgs/msg/LaserScan",
    "PointCloud2": "sensor_msgs/msg/PointCloud2",
    "OccupancyGrid": "nav_msgs/msg/OccupancyGrid",
}

# name: (default, description); the type follows the default
PARAMETERS: dict[str, tuple[object, str]] = {
    "sensors": (["/scan"], "sensor topics as TOPIC[@FRAME][=x,y,yaw] (evgrid run --sensor); "
                "the first is the clock"),
    "sensor_types": ([""], "message type per sensor: LaserScan, PointCloud2 or OccupancyGrid; "
                     "one value applies to all; empty: LaserScan"),
    "odom_topic": ("", "nav_msgs/Odometry topic giving the robot pose (empty: none)"),
    "use_tf": (True, "read /tf and /tf_static when tf2_msgs is importable"),
    "fixed_frame": ("", "frame of the grids and markers (empty: the odometry's frame, the tf "
                    "root, or 'map')"),
    "robot_frame": ("", "frame the extrinsics are relative to with tf (empty: base_link, or the "
                    "odometry's child frame)"),
    "resolution": (0.05, "metres per cell"),
    "size": (0.0, "side of the square window that follows the robot, metres; 0: twice the "
             "largest range_max of the first set plus 1 m, at most 30 m"),
    "sensor_grid": ("memory", "'memory' (short-memory hit/miss map) or 'scan' (raw scan grid)"),
    "memory_decay": (0.7, "forgetting factor of the hit/miss memory per scan"),
    "alpha_sensor": (0.05, "discount rate of every sensor, eq. 5"),
    "alpha_sensors": ([0.0], "per-sensor discount rates (overrides alpha_sensor when it has one "
                      "value per sensor)"),
    "alpha_pred": (0.2, "discount rate of the prediction, eq. 8"),
    "temporal_conflict": ("paper", "step 3's test: 'paper' or 'liu'"),
    "decision": ("categorical", "step 4: 'categorical' or 'graded'"),
    "derived_thresholds": (False, "use derive_thresholds(alpha_pred) instead of the paper's"),
    "min_object_cells": (2, "smallest cluster of dynamic cells reported as an object"),
    "sync_tolerance": (0.05, "largest stamp difference paired with the clock sensor, seconds"),
    "sync_timeout": (0.2, "longest wait for the other sensors' messages, seconds"),
    "max_range": (0.0, "use beams only up to this range, metres; 0: each scan's range_max"),
    "height_band": ([-0.5, 0.5], "z band kept from point clouds, metres (min, max)"),
    "queue_size": (1, "complete sets waiting for the worker; older ones are dropped"),
    "marker_lifetime": (0.5, "seconds a marker stays without a newer MarkerArray"),
    "pose_tolerance": (0.1, "how far (s) a stamp may lie beyond the odometry or tf it needs"),
}


@dataclass
class NodeStats:
    """The node's counters (published as JSON on ``evgrid/status``)."""

    received: dict[str, int] = field(default_factory=dict)
    malformed: int = 0
    sets: int = 0
    processed: int = 0
    dropped: int = 0
    failed: int = 0
    no_pose: int = 0
    unpaired: int = 0
    resets: int = 0
    latencies: list[float] = field(default_factory=list)  # set complete -> published, seconds

    def as_dict(self) -> dict:
        lat = np.asarray(self.latencies[-1000:], dtype=np.float64) * 1e3
        out = {k: v for k, v in self.__dict__.items() if k != "latencies"}
        out["latency_ms"] = (
            {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
             "max": float(lat.max()), "last": float(lat[-1])} if lat.size else None
        )
        return out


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

    def __init__(self, *, node_name: str = "evgrid", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        for name, (default, description) in PARAMETERS.items():
            self.declare_parameter(
                name, default, ParameterDescriptor(description=description, read_only=True)
            )
        self._read_parameters()
        self.stats = NodeStats(received={s.topic: 0 for s in self.specs})
        self._lock = threading.Lock()
        self._ready = threading.Condition(self._lock)
        self._queue: deque = deque()
        self._stopping = False
        self._pipeline = None
        self._last_stamp: float | None = None
        self._clock_pending: deque[_Input] = deque(maxlen=64)
        self._others: list[deque[_Input]] = [deque(maxlen=64) for _ in self.specs[1:]]
        self._odom: deque = deque(maxlen=2000)
        self._odom_frames: tuple[str, str] | None = None
        self._tf_records: deque = deque(maxlen=20000)
        self._tf_static: dict[str, object] = {}
        self._tf_buffer = None
        self._tf_dirty = False
        self._warned: dict[str, float] = {}
        self._newest: dict[int, float] = {}

        latched = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             history=HistoryPolicy.KEEP_LAST)
        from evgrid.io.bag_writer import FLAG_TOPICS, STATE_TOPIC
        from nav_msgs.msg import OccupancyGrid
        from visualization_msgs.msg import MarkerArray

        self._grid_pubs = {
            topic: self.create_publisher(OccupancyGrid, topic.lstrip("/"), latched)
            for topic in (STATE_TOPIC, *FLAG_TOPICS)
        }
        self._marker_pub = self.create_publisher(MarkerArray, "evgrid/objects", 10)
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
        from evgrid.cli.run import parse_sensor
        from evgrid.detector import DetectorParams
        from evgrid.thresholds import derive_thresholds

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
        self.odom_topic = str(self._param("odom_topic"))
        n = len(self.specs)
        alphas = [float(a) for a in self._param("alpha_sensors")]
        if len(alphas) != n:
            alphas = [float(self._param("alpha_sensor"))] * n
        alpha_pred = float(self._param("alpha_pred"))
        thresholds = derive_thresholds(alpha_pred) if self._param("derived_thresholds") else None
        self.detector_params = DetectorParams(
            alpha_sensors=tuple(alphas), alpha_pred=alpha_pred, thresholds=thresholds,
            temporal_conflict=str(self._param("temporal_conflict")),
            decision=str(self._param("decision")),
        )
        for name in ("sync_tolerance", "sync_timeout", "pose_tolerance", "marker_lifetime"):
            value = float(self._param(name))
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"parameter {name!r} must be >= 0 seconds, got {value!r}")
            setattr(self, name, value)
        self.queue_size = int(self._param("queue_size"))
        if self.queue_size < 1:
            raise ParameterError(f"parameter 'queue_size' must be >= 1, got {self.queue_size}")
        band = [float(v) for v in self._param("height_band")]
        if len(band) != 2 or not band[0] < band[1]:
            raise ParameterError(f"parameter 'height_band' must be [min, max], got {band!r}")
        self.height_band = (band[0], band[1])
        max_range = float(self._param("max_range"))
        self.max_range = max_range if max_range > 0 else None
        self.size = float(self._param("size"))
        self.resolution = float(self._param("resolution"))
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ParameterError(f"parameter 'resolution' must be > 0, got {self.resolution!r}")
        self.fixed_frame_param = str(self._param("fixed_frame"))
        self.robot_frame_param = str(self._param("robot_frame"))
        self.sensor_grid = str(self._param("sensor_grid"))
        self.memory_decay = float(self._param("memory_decay"))
        self.min_object_cells = int(self._param("min_object_cells"))
        # check the pipeline's own constraints now rather than at the first message
        from evgrid.pipeline import PipelineParams

        PipelineParams(sensors=self.specs, resolution=self.resolution,
                       size=self.size if self.size > 0 else 2 * self.resolution + 1.0,
                       detector=self.detector_params, sensor_grid=self.sensor_grid,
                       memory_decay=self.memory_decay, min_object_cells=self.min_object_cells,
                       max_range=self.max_range)

    def _warm_up(self) -> None:
        """One throwaway step on synthetic input before subscribing, so that the compiled
        kernels are loaded (a few hundred ms the first time) before the first real message."""
        from evgrid.detector import DynamicGridDetector
        from evgrid.grid import GridGeometry
        from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec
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
            geometry = GridGeometry(self.resolution, (8, 8), frame_id="warm_up")
        else:
            pipeline = Pipeline(PipelineParams(
                sensors=tuple(SensorSpec(f"/warm_up_{k}") for k in range(n)),
                resolution=self.resolution, size=40 * self.resolution,
                detector=self.detector_params, sensor_grid=self.sensor_grid,
                memory_decay=self.memory_decay, min_object_cells=self.min_object_cells,
            ))
            for step in range(2):
                scan = Scan(ranges=np.full(90, 0.5 + step * self.resolution * 3),
                            angle_min=-math.pi / 4, angle_increment=math.pi / 180,
                            range_min=0.01, range_max=15 * self.resolution, stamp=float(step))
                out = pipeline.step(float(step), [scan] * n, [(0.0, 0.0, 0.0)] * n)
            state, flags, geometry = out.state, out.recently_occupied, out.geometry
        convert.grid_messages(1.0, geometry, state, flags, flags)
        convert.object_markers(1.0, geometry.frame_id, [])
        self.get_logger().debug(f"warm-up took {time.monotonic() - started:.3f} s")

    # -- callbacks (executor thread) -------------------------------------------------------
    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -1e9) >= 2.0:  # at most one warning per key and 2 s
            self._warned[key] = now
            self.get_logger().warning(text)

    def _convert_sensor(self, index: int, msg):
        record = convert.to_record(msg, topic=self.specs[index].topic)
        kind = self.sensor_kinds[index]
        if kind == "PointCloud2":
            from evgrid.sensors import points_to_scan

            low, high = self.height_band
            record = points_to_scan(  # the virtual scan of evgrid run
                record.points, min_height=low, max_height=high, angle_min=-math.pi,
                angle_max=math.pi - math.radians(0.5), angle_increment=math.radians(0.5),
                range_min=0.05, range_max=10.0, stamp=record.stamp, frame_id=record.frame_id,
            )
        if kind != "OccupancyGrid" and not np.isfinite(record.stamp):
            raise InputFormatError("the header stamp is not finite")
        return record

    def _on_sensor(self, index: int, msg) -> None:
        arrival = time.monotonic()
        topic = self.specs[index].topic
        try:
            record = self._convert_sensor(index, msg)
        except Exception as err:  # a bad message never stops the node
            self.stats.malformed += 1
            self._warn(f"bad:{topic}", f"skipping a malformed message on {topic}: "
                       f"{' '.join(str(err).split()) or type(err).__name__}")
            return
        self.stats.received[topic] += 1
        item = _Input(record, float(record.stamp), arrival, msg.header.stamp)
        last = self._newest.get(index)
        if last is not None and item.stamp < last:
            self._forget_after(item.stamp + self.sync_tolerance)
        self._newest[index] = item.stamp
        if index == 0:
            self._clock_pending.append(item)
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
        keep_odom = [o for o in self._odom if o[0] <= stamp + 1.0]
        self._odom.clear()
        self._odom.extend(keep_odom)
        keep_tf = [t for t in self._tf_records if t.stamp <= stamp + 1.0]
        self._tf_records.clear()
        self._tf_records.extend(keep_tf)
        self._tf_dirty = True

    def _on_odom(self, msg) -> None:
        try:
            pose = convert.to_record(msg, topic=self.odom_topic)
            values = (pose.stamp, pose.x, pose.y, pose.yaw)
            if not all(math.isfinite(v) for v in values):
                raise InputFormatError("the pose or stamp is not finite")
        except Exception as err:
            self.stats.malformed += 1
            self._warn("bad:odom", f"skipping a malformed odometry message: {err}")
            return
        if self._odom_frames is None:
            self._odom_frames = (pose.frame_id or "odom", pose.child_frame_id or "base_link")
        self._odom.append(values)

    def _on_tf(self, msg, static: bool) -> None:
        try:
            records = convert.to_record(msg, topic="/tf_static" if static else "/tf")
        except Exception as err:
            self.stats.malformed += 1
            self._warn("bad:tf", f"skipping a malformed tf message: {err}")
            return
        self.add_transforms(records)

    def add_transforms(self, records) -> None:
        """Add :class:`evgrid.transforms.Transform2D` records (what ``/tf`` messages become)."""
        for t in records:
            if t.static:
                self._tf_static[t.child] = t
            else:
                self._tf_records.append(t)
        self._tf_dirty = True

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
            self.stats.unpaired += sum(m is None for m in members[1:])
            self._enqueue(members)

    def _enqueue(self, members: list) -> None:
        try:
            poses = self._poses(members)
        except EvgridError as err:
            self.stats.no_pose += 1
            self._warn("pose", f"skipping the set at {members[0].stamp:.3f} s: {err}")
            return
        complete = max(m.arrival for m in members if m is not None)
        with self._ready:
            self.stats.sets += 1
            while len(self._queue) >= self.queue_size:
                self._queue.popleft()
                self.stats.dropped += 1
            self._queue.append((members, poses, complete))
            self._ready.notify()

    # -- poses -----------------------------------------------------------------------------
    def _tf(self):
        if self._tf_dirty:
            from evgrid.transforms import TfBuffer

            self._tf_buffer = TfBuffer([*self._tf_static.values(), *self._tf_records],
                                       tolerance=self.pose_tolerance)
            self._tf_dirty = False
        return self._tf_buffer

    def fixed_frame(self, clock_frame: str = "") -> str:
        """The frame of the outputs (see the ``fixed_frame`` parameter); ``clock_frame`` is the
        clock sensor's frame, whose tf root is the default when poses come from tf."""
        if self.fixed_frame_param:
            return self.fixed_frame_param
        if self.odom_topic and self._odom_frames is not None:
            return self._odom_frames[0]
        tf = self._tf() if (self._tf_static or self._tf_records) else None
        if tf is not None:
            spec = self.specs[0]
            start = (clock_frame if spec.extrinsic is None
                     else (self.robot_frame_param or "base_link"))
            try:
                return tf.root(start)
            except InputFormatError:
                pass
        return "map"

    def _poses(self, members: list) -> list:
        """Each member's sensor pose in the fixed frame (None for a missing member)."""
        from evgrid.transforms import compose, interpolate_poses

        if self.grid_inputs:
            return [None] * len(members)
        frames = [
            spec.frame or (m.record.frame_id if m is not None else "")
            for spec, m in zip(self.specs, members)
        ]
        fixed = self.fixed_frame(frames[0])
        tf = self._tf() if (self._tf_static or self._tf_records) else None
        poses = []
        for k, member in enumerate(members):
            if member is None:
                poses.append(None)
                continue
            spec, stamp = self.specs[k], member.stamp
            try:
                if self.odom_topic:
                    if not self._odom:
                        raise InputFormatError(f"no odometry on {self.odom_topic} yet")
                    odom = np.asarray(self._odom, dtype=np.float64)
                    robot = interpolate_poses(odom[:, 0], odom[:, 1:], stamp,
                                              tolerance=self.pose_tolerance,
                                              what=f"odometry {self.odom_topic}")
                    odom_frame, child = self._odom_frames
                    robot_frame = self.robot_frame_param or child
                    if spec.extrinsic is not None:
                        extrinsic = np.asarray(spec.extrinsic)
                    elif tf is not None:
                        extrinsic = tf.lookup(robot_frame, frames[k], stamp)
                    else:
                        raise InputFormatError(
                            f"sensor {spec.topic}: no tf to place frame {frames[k]!r} on the "
                            f"robot; give its pose as {spec.topic}=x,y,yaw"
                        )
                    pose = compose(robot, extrinsic)
                    if fixed != odom_frame:
                        if tf is None:
                            raise InputFormatError(
                                f"fixed_frame {fixed!r} differs from the odometry's "
                                f"{odom_frame!r} and there is no tf to relate them"
                            )
                        pose = compose(tf.lookup(fixed, odom_frame, stamp), pose)
                elif tf is not None:
                    if spec.extrinsic is not None:
                        robot_frame = self.robot_frame_param or "base_link"
                        pose = compose(tf.lookup(fixed, robot_frame, stamp), spec.extrinsic)
                    else:
                        pose = tf.lookup(fixed, frames[k], stamp)
                else:
                    pose = np.asarray(spec.extrinsic or (0.0, 0.0, 0.0), dtype=np.float64)
            except InputFormatError:
                if k == 0:
                    raise  # the clock sensor needs a pose, as in evgrid run
                pose = None
            poses.append(None if pose is None else tuple(float(v) for v in pose))
        return poses

    # -- processing (worker thread) --------------------------------------------------------
    def _work(self) -> None:
        while True:
            with self._ready:
                while not self._queue and not self._stopping:
                    self._ready.wait(0.5)
                if self._stopping:
                    return
                members, poses, complete = self._queue.popleft()
            try:
                out = self.process(members, poses)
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

    def process(self, members: list, poses: list):
        """Run one synchronised set through the pipeline; returns its
        :class:`evgrid.pipeline.StepOutput`."""
        stamp = members[0].stamp
        if self._last_stamp is not None and stamp < self._last_stamp:
            self.get_logger().info(
                f"time went back from {self._last_stamp:.3f} to {stamp:.3f} s: starting over"
            )
            self._pipeline = None
            self.stats.resets += 1
        self._last_stamp = stamp
        if self.grid_inputs:
            return self._process_grids(members)
        if self._pipeline is None:
            from evgrid.pipeline import Pipeline, PipelineParams

            size = self.size
            if size <= 0:  # evgrid run's default window
                reach = max(m.record.range_max for m in members if m is not None)
                if self.max_range is not None:
                    reach = min(reach, self.max_range)
                size = float(min(2.0 * reach + 1.0, 30.0))
            self._pipeline = Pipeline(PipelineParams(
                sensors=self.specs, resolution=self.resolution, size=size,
                fixed_frame=self.fixed_frame(self.specs[0].frame or members[0].record.frame_id),
                detector=self.detector_params,
                sensor_grid=self.sensor_grid, memory_decay=self.memory_decay,
                min_object_cells=self.min_object_cells, max_range=self.max_range,
            ))
        scans = [m.record if m is not None and p is not None else None
                 for m, p in zip(members, poses)]
        return self._pipeline.step(stamp, scans, poses)

    def _process_grids(self, members: list):
        """OccupancyGrid sensors: :meth:`evgrid.pipeline.Pipeline.step_grids` (the first
        sensor's grid is the window, the others are aligned onto it)."""
        if self._pipeline is None:
            from evgrid.pipeline import Pipeline, PipelineParams

            self._pipeline = Pipeline(PipelineParams(
                sensors=self.specs, detector=self.detector_params,
                min_object_cells=self.min_object_cells,
            ))
        resets = self._pipeline.n_resets
        out = self._pipeline.step_grids(
            members[0].stamp, [m.record if m is not None else None for m in members]
        )
        self.stats.resets += self._pipeline.n_resets - resets
        return out

    def _publish(self, out, header_stamp=None) -> None:
        stamp = out.stamp if header_stamp is None else header_stamp
        grids = convert.grid_messages(stamp, out.geometry, out.state, out.recently_occupied,
                                      out.recently_free)
        for topic, msg in grids.items():
            self._grid_pubs[topic].publish(msg)
        self._marker_pub.publish(convert.object_markers(
            stamp, out.geometry.frame_id, out.objects, lifetime=self.marker_lifetime,
        ))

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
        for name, (default, description) in PARAMETERS.items():
            print(f"  {name} (default {default!r}): {description}")
        return 0
    localhost, rest = _split_localhost(argv)
    if localhost:
        os.environ.update(localhost_environment(int(os.environ.get("ROS_DOMAIN_ID") or 0)))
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
