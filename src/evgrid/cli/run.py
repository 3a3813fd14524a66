"""``evgrid run``: a recording in, detections out (bag, objects.csv, pictures).

::

    evgrid run INPUT --sensor TOPIC[@FRAME][=x,y,yaw] [--sensor ...] [--odom TOPIC]
                     [--fixed-frame F] [--resolution R] [--size METRES] [--out DIR]

INPUT is a ROS1 ``.bag``, a ROS2 bag folder, an ``.mcap`` file, or a CARMEN ``.log``/``.log.gz``
(whose FLASER scans come with their poses; ``--sensor`` is then optional; ``--odom ODOM`` takes
the raw ODOM lines' poses instead). Laser scans are deskewed (``--deskew``): each scan's pose is
also looked up at its last beam (``time_increment``) and each beam cast from the pose between.

Where each sensor is, at each scan's stamp, in the fixed frame, is :mod:`evgrid.streams`'s
choice (odometry times the extrinsic, else tf, else a robot standing still); a scan with no pose
yet (odometry or tf not started, a gap beyond ``--pose-tolerance``) is skipped, counted per
sensor in run.json and reported in one warning line. The detector, pipeline and stream options
are generated from the fields of :class:`~evgrid.DetectorParams`,
:class:`~evgrid.pipeline.PipelineParams` and :class:`~evgrid.streams.StreamParams`.

The recording is read lazily, never held: a first pass keeps each message's stamps, and of the
odometry and tf a few numbers per stream (:class:`~evgrid.streams.OdometryIndex`, a
:class:`~evgrid.transforms.TfBuffer` that keeps no samples); a pose pass reads the odometry and
tf again into a sliding window that places every scan as soon as its pose is final
(:class:`~evgrid.streams.LazyPlacement`), from which the steps, the window and the canvas are
decided; the steps' pass converts only the messages a step uses and holds each from its arrival
to its last use (and the odometry around the scans, for the lag estimate); with
``--scan-matching`` a pass of its own corrects the poses first. The outputs are written as the
steps go; the GIF keeps at most ``--gif-frames`` frames. Memory thus grows with the window,
and with the recording's length only by a few numbers per step.

DIR follows evgrid's output contract (:mod:`evgrid.io.outputs`): only the outputs listed above
and a manifest are written into it; a folder holding other files is refused (``--force`` writes
beside them, never over them); the outputs are staged and appear all at once when everything is
written, so an error or a stop leaves DIR as it was. The memory a run needs is estimated before
anything is allocated (:mod:`evgrid.memory`) and a run that cannot fit is refused.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import heapq
import json
import math
import sys
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evgrid.errors import InputFormatError, ParameterError

if TYPE_CHECKING:
    from evgrid.io.bag_writer import OutputFormat
    from evgrid.io.playback import PlaybackParams
    from evgrid.pipeline import PipelineParams, StepOutput

_FORMAT_NAMES = {"bag": "evgrid.bag", "mcap": "evgrid.mcap", "rosbag2": "evgrid"}


def register(subparsers) -> None:
    from evgrid.cli._options import add_options
    from evgrid.io.playback import window_options
    from evgrid.pipeline import run_options

    p = subparsers.add_parser(
        "run",
        help="run the detector over a recording (ROS bag, MCAP or CARMEN log)",
        description=(
            "Process a recording end to end: laser scans (or point clouds / depth images as "
            "virtual scans) become evidential sensor grids in a window that follows the robot; "
            "Algorithm 1 flags recently occupied and recently free cells; the flags are "
            "clustered into objects. Writes DIR/evgrid.bag (or .mcap), DIR/objects.csv, "
            "DIR/summary.png, DIR/run.gif, DIR/map.yaml+pgm and DIR/run.json."
        ),
    )
    p.add_argument("input", help="a .bag, .mcap, ROS2 bag folder, or CARMEN .log/.log.gz")
    p.add_argument(
        "--sensor", action="append", default=[], metavar="TOPIC[@FRAME][=x,y,yaw]",
        help="a sensor topic (LaserScan, PointCloud2, depth Image, or OccupancyGrid maps as "
             "gmapping makes them); @FRAME overrides the "
        "messages' frame_id; =x,y,yaw is its pose in the robot frame (m, m, rad). Repeat for "
        "more sensors; the first one is the clock. CARMEN logs: FLASER (default)",
    )
    p.add_argument("--out", default="evgrid-run", metavar="DIR",
                   help="output folder (default: evgrid-run)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder that holds other files too (they are left alone; "
                   "evgrid replaces only its own earlier outputs)")
    p.add_argument("--format", choices=tuple(_FORMAT_NAMES), default="bag",
                   help="output recording: ROS1 evgrid.bag (default), evgrid.mcap, or a ROS2 "
                   "folder evgrid/")
    # the fields of evgrid.io.playback.PlaybackParams, as evgrid replay's (one check)
    add_options(p, window_options(start="skip the first S seconds of the first sensor",
                                  duration="process only S seconds"))
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="process at most N steps")
    p.add_argument("--gif-frames", type=int, default=80, metavar="N",
                   help="at most N frames in run.gif (default 80)")
    add_options(p.add_argument_group("detector, pipeline and stream options"), run_options())
    p.set_defaults(func=run)


def _is_carmen(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith(".log") or name.endswith(".log.gz") or name.endswith(".clf")


# ---------------------------------------------------------------------------------------------
# loading: a first pass keeps a few numbers per message (stamps, poses), never the messages;
# the steps read the recording a second time, lazily (_ScanStream)
# ---------------------------------------------------------------------------------------------


@dataclass
class _Sensor:
    """What the first pass keeps of one sensor: its messages' stamps, not the messages.

    Messages are numbered two ways: by *position*, the order the recording yields them, and by
    *index*, their order by stamp (CARMEN logs: the file's order), which steps and poses use.
    """

    kind: str  # "scan" (LaserScan or a virtual scan) or "grid" (OccupancyGrid maps)
    stamps: np.ndarray  # (N,) by index
    end_stamps: np.ndarray  # (N,) the last beam's stamps, by index (grids: the stamps)
    rank: np.ndarray  # (N,) int64: the index of the message at each position
    reach: float  # the largest range_max (scans)
    frame_id: str  # of the first message by index
    geometries: list = field(default_factory=list)  # grids: GridGeometry by index

    @property
    def count(self) -> int:
        return int(self.stamps.size)


class _SensorIndex:
    """Builds a :class:`_Sensor` from converted records seen one at a time, in position order."""

    def __init__(self, spec, kind: str) -> None:
        self.spec, self.kind = spec, kind
        self.stamps = array("d")
        self.end_stamps = array("d")
        self.geometries: list = []
        self.reach = 0.0
        self.valid = 0  # scans with any range that is not NaN
        self.first: tuple[float, str] | None = None  # (stamp, frame_id) of the earliest

    def add(self, record) -> None:
        stamp = float(record.stamp)
        if self.kind == "grid":
            self.geometries.append(record.geometry)
            self.end_stamps.append(stamp)
            frame = record.geometry.frame_id
        else:
            ranges = record.ranges
            self.valid += int(np.isfinite(ranges).any() or np.isinf(ranges).any())
            self.reach = max(self.reach, float(record.range_max)) if self.stamps else float(
                record.range_max)
            self.end_stamps.append(float(record.end_stamp))
            frame = record.frame_id
        if self.first is None or stamp < self.first[0]:  # the stable sort's first
            self.first = (stamp, frame)
        self.stamps.append(stamp)

    def finish(self, *, sort: bool = True) -> _Sensor:
        topic = self.spec.topic
        if not self.stamps:
            raise InputFormatError(f"sensor {topic} has no messages")
        if self.kind == "scan" and self.valid == 0:
            raise InputFormatError(
                f"sensor {topic}: every range of all {len(self.stamps)} scans is NaN (no "
                "measurement at all); check the driver or the topic"
            )
        stamps = np.asarray(self.stamps, dtype=np.float64)
        order = np.argsort(stamps, kind="stable") if sort else np.arange(stamps.size)
        rank = np.empty(stamps.size, dtype=np.int64)
        rank[order] = np.arange(stamps.size)
        assert self.first is not None
        return _Sensor(
            self.kind, stamps[order], np.asarray(self.end_stamps, dtype=np.float64)[order], rank,
            self.reach, self.first[1], [self.geometries[i] for i in order] if self.geometries
            else [],
        )


@dataclass
class _Loaded:
    specs: tuple  # SensorSpec per sensor
    sensors: list  # per sensor: _Sensor (stamps, not messages)
    poses: list  # per sensor: (N_k, 3) poses in the fixed frame (NaN rows: no pose)
    fixed_frame: str
    pose_source: str
    messages: Any  # () -> iterator of (topic, record): the recording read again, lazily
    convert: list  # per sensor: record -> Scan (or OccupancyGridRecord)
    without_pose: list = field(default_factory=list)  # per sensor: scans skipped for no pose
    lag: list = field(default_factory=list)  # per sensor: measured odometry lag, or None
    end_poses: list | None = None  # per sensor: (N_k, 3) poses at the last beam (NaN: none)
    static: bool = False  # the pose source is a robot standing still (no odometry, no tf)
    lag_odometry: Any = None  # the OdometryIndex to measure each sensor's lag against, or None
    odom_topic: str | None = None  # read again with the scans for the lag (lag_odometry)
    odom_order: dict | None = None  # CARMEN --odom ODOM: CarmenIndex.odom_order()
    indexed_messages: int = 0  # the reader's index entries while open (ROS1: every message)

    @property
    def grid_inputs(self) -> bool:
        return self.sensors[0].kind == "grid"


def _sensor_kind(rec, spec, band):
    """``(kind, convert)`` of one sensor topic: how its records become scans (or maps)."""
    from evgrid.io.bag import CAMERA_INFO, IMAGE, LASER_SCAN, OCCUPANCY_GRID, POINT_CLOUD2
    from evgrid.streams import cloud_to_scan, depth_to_scan

    msgtype = rec.topic_type(spec.topic)
    if msgtype == OCCUPANCY_GRID:  # a map per sensor (gmapping): the paper's own setup
        return "grid", _same
    if msgtype == LASER_SCAN:
        return "scan", _same
    if msgtype == POINT_CLOUD2:
        return "scan", lambda cloud: cloud_to_scan(cloud, band)
    if msgtype == IMAGE:
        infos = [t for t, i in rec.topics.items() if i.msgtype == CAMERA_INFO]
        parent = spec.topic.rsplit("/", 1)[0]
        candidates = [t for t in infos if t.rsplit("/", 1)[0] == parent] or infos
        if not candidates:
            raise InputFormatError(
                f"sensor {spec.topic}: a depth Image needs a sensor_msgs/CameraInfo topic in "
                "the recording for its intrinsics; there is none"
            )
        info_topic = sorted(candidates)[0]
        with contextlib.closing(rec.messages([info_topic])) as infos_read:
            first = next(infos_read, None)  # the first CameraInfo; the rest is never read
        if first is None:
            raise InputFormatError(f"sensor {spec.topic}: {info_topic} is empty")
        intrinsics = first[1]
        return "scan", lambda depth: depth_to_scan(depth, band, intrinsics)
    raise InputFormatError(
        f"sensor {spec.topic} has type {msgtype}; evgrid run reads sensor_msgs LaserScan, "
        "PointCloud2, depth Image and nav_msgs OccupancyGrid"
    )


def _same(record):
    return record


@dataclass(frozen=True)
class _BagIndex:
    """What :func:`_index_bag`'s one pass over a recording keeps, and how to read it again.

    Attributes
    ----------
    sensors : list of _Sensor
        Per sensor, in ``--sensor`` order: its stamps, not its messages.
    convert : list of callable
        Per sensor: record -> Scan (a virtual scan for a cloud or a depth image), or the
        OccupancyGridRecord itself.
    odometry : OdometryIndex or None
        The ``--odom`` topic's :class:`~evgrid.streams.OdometryIndex`; None without ``--odom``.
    tf : TfBuffer or None
        The tf tree, with no samples kept (:class:`~evgrid.transforms.TfBuffer`); None when the
        recording has no tf frames.
    messages, pose_messages : callable
        ``(extra=()) -> iterator of (topic, record)``: the recording read again, lazily, for
        the sensor topics (plus ``extra``), and for the tf and odometry topics.
    indexed_messages : int
        How many messages a reader of the recording holds an index entry for
        (:attr:`evgrid.io.Recording.indexed_messages`).
    """

    sensors: list
    convert: list
    odometry: Any
    tf: Any
    messages: Any
    pose_messages: Any
    indexed_messages: int


def _index_bag(path: Path, specs, stream, *, reorder: float = 2.0) -> _BagIndex:
    """One lazy pass over a recording (a :class:`_BagIndex`): each sensor's stamps and
    converter, the odometry's index, the tf tree, and readers of the recording again.

    ``reorder`` is the :class:`~evgrid.streams.OdometryIndex`'s (s); it raises
    :class:`~evgrid.streams.OdometryReordered` when odometry stamps go back further."""
    from evgrid.io.bag import ODOMETRY, Recording
    from evgrid.streams import OdometryIndex
    from evgrid.transforms import TfBuffer

    with Recording(path) as rec:
        indexed = rec.indexed_messages
        if not specs:
            lasers = sorted(t for t, i in rec.topics.items() if i.msgtype.endswith("LaserScan"))
            raise ParameterError(
                "give at least one --sensor TOPIC; LaserScan topics in the recording: "
                + (", ".join(lasers) or "none")
            )
        kinds = [_sensor_kind(rec, spec, stream.height_band) for spec in specs]
        if len({kind for kind, _ in kinds}) > 1:
            raise InputFormatError(
                "OccupancyGrid sensors cannot be mixed with scan sensors (LaserScan, "
                "PointCloud2, depth Image) in one run"
            )
        if stream.odom and rec.topic_type(stream.odom) != ODOMETRY:
            raise InputFormatError(
                f"--odom {stream.odom} has type {rec.topic_type(stream.odom)}, not "
                "nav_msgs/Odometry"
            )
        indexes = [_SensorIndex(spec, kind) for spec, (kind, _) in zip(specs, kinds)]
        by_topic: dict[str, list[int]] = {}
        for k, spec in enumerate(specs):
            by_topic.setdefault(spec.topic, []).append(k)
        tf_topics = sorted(rec.tf_topics())
        # the first pass keeps the tree and each edge's facts, no samples (cache 0)
        tf = TfBuffer(tolerance=stream.pose_tolerance, cache=0.0)
        odometry = OdometryIndex(stream.odom, tolerance=stream.pose_tolerance,
                                 reorder=reorder) if stream.odom else None
        topics = list(dict.fromkeys([*by_topic, *tf_topics,
                                     *([stream.odom] if stream.odom else [])]))
        for topic, record in rec.messages(topics):
            for k in by_topic.get(topic, ()):
                indexes[k].add(kinds[k][1](record))
            if topic in tf_topics:
                for transform in record:
                    tf.add(transform)
            if odometry is not None and topic == stream.odom:
                odometry.add(record.stamp, x=record.x, y=record.y, yaw=record.yaw,
                             frame_id=record.frame_id, child_frame_id=record.child_frame_id)
    sensors = [index.finish() for index in indexes]
    if odometry is not None:
        if odometry.count == 0:
            raise InputFormatError(f"odometry {stream.odom} has no messages")
        odometry.finish()
    sensor_topics = list(by_topic)
    pose_topics = [*tf_topics, *([stream.odom] if stream.odom else [])]

    def reader(topics):
        def messages(extra=()):
            with Recording(path) as again:
                yield from again.messages(list(dict.fromkeys([*topics, *extra])))
        return messages

    return _BagIndex(sensors, [convert for _, convert in kinds], odometry,
                     tf if tf.frames else None, reader(sensor_topics), reader(pose_topics),
                     indexed)


def _place(source, specs, frames, sensors, stream, pose_messages, *, grid_inputs: bool):
    """Every scan's pose: read the odometry and tf again, one message at a time, into the pose
    source's sliding window (:class:`~evgrid.streams.LazyPlacement`), and stop reading once
    every scan is placed."""
    from evgrid.streams import LazyPlacement, OdometryPoses, StaticPoses, place_scans

    stamps = [sensor.stamps for sensor in sensors]
    ends = None if grid_inputs else [sensor.end_stamps for sensor in sensors]
    offsets = stream.offset_of(specs)
    if isinstance(source, StaticPoses):
        return place_scans(source, specs, frames, stamps, offsets=offsets, end_stamps=ends)
    placing = LazyPlacement(source, specs, frames, stamps, offsets=offsets, end_stamps=ends)
    odometry = source if isinstance(source, OdometryPoses) else None
    tf = getattr(source, "tf", None)
    placing.advance()
    if not placing.done:
        with contextlib.closing(pose_messages()) as messages:
            for topic, record in messages:
                if odometry is not None and topic == stream.odom:
                    odometry.add(record.stamp, record.x, record.y, record.yaw)
                elif tf is not None and topic != stream.odom:
                    for transform in record:
                        tf.add(transform)
                placing.advance()
                if placing.done:
                    break
    return placing.finish()


def _load_bag(path: Path, stream, specs) -> _Loaded:
    from evgrid.streams import OdometryReordered, StaticPoses, pose_source

    try:
        index = _index_bag(path, specs, stream)
    except OdometryReordered:  # stamps far out of order: the index waits for every sample
        index = _index_bag(path, specs, stream, reorder=math.inf)
    sensors, odometry, tf = index.sensors, index.odometry, index.tf
    frames = [spec.frame or sensor.frame_id for spec, sensor in zip(specs, sensors)]
    grid_inputs = sensors[0].kind == "grid"
    source = pose_source(specs, frames, stream, odometry=odometry,
                         tf=None if tf is None else tf.replay(), grid_inputs=grid_inputs)
    placement = _place(source, specs, frames, sensors, stream, index.pose_messages,
                       grid_inputs=grid_inputs)
    for line in placement.warnings(specs):
        print(line, file=sys.stderr)
    return _Loaded(tuple(specs), sensors, placement.poses, source.fixed_frame, source.description,
                   index.messages, index.convert, placement.without_pose,
                   [None] * len(specs), placement.end_poses,
                   static=isinstance(source, StaticPoses),
                   lag_odometry=odometry if odometry is not None and not grid_inputs else None,
                   odom_topic=stream.odom, indexed_messages=index.indexed_messages)


def _load_carmen(path: Path, stream, specs) -> _Loaded:
    from evgrid.io.carmen import DEFAULT_MAX_RANGE, CarmenLaser, index_carmen, iter_carmen
    from evgrid.streams import SensorSpec

    if len(specs) > 1 or (specs and specs[0].topic != "FLASER"):
        raise ParameterError(
            "a CARMEN log has one sensor, FLASER (--sensor FLASER or no --sensor)"
        )
    if specs and specs[0].extrinsic is not None:
        raise ParameterError("CARMEN FLASER lines carry the laser's own pose; drop =x,y,yaw")
    if stream.odom not in (None, "ODOM"):
        raise ParameterError(
            f"--odom {stream.odom}: a CARMEN log's odometry is its ODOM lines (--odom ODOM); "
            "without --odom the FLASER lines' own poses are used"
        )
    log = index_carmen(path)  # stamps and poses of the FLASER lines; no ODOM line is kept
    spec = SensorSpec("FLASER", frame="laser")
    odom_order = None
    if stream.odom == "ODOM":
        poses, source = log.odometry_laser_poses(), "CARMEN ODOM lines (raw odometry)"
        odom_order = log.odom_order()
        if odom_order["late"] or odom_order["dropped"]:
            print(f"warning: CARMEN ODOM: {odom_order['late'] + odom_order['dropped']} of "
                  f"{odom_order['lines']} lines are stamped before a line above them; "
                  f"{odom_order['late']} by at most {odom_order['cache_time']:g} s are sorted in, "
                  f"{odom_order['dropped']} older ones are dropped (as tf2 does)", file=sys.stderr)
    else:
        poses, source = log.laser_poses, "CARMEN FLASER poses"
    stamps = log.stamps
    # Keep the file's order: CARMEN stamps can step back a little; steps follow the robot.
    sensor = _Sensor("scan", stamps, stamps, np.arange(stamps.size), DEFAULT_MAX_RANGE, "laser")

    def messages(extra=()):
        for record in iter_carmen(path):
            if isinstance(record, CarmenLaser):
                yield "FLASER", record.scan

    return _Loaded((spec,), [sensor], [poses], stream.fixed_frame or "map", source, messages,
                   [_same], [0], [None], odom_order=odom_order)


class _ScanStream:
    """The recording read again, lazily: each message is converted only if a step uses it, and
    held from its arrival until its last use. What is held at once is bounded by how far the
    messages' stamps stray from their reading order, not by the recording's length.

    Parameters
    ----------
    loaded : _Loaded
    uses : list of (N_k,) ndarray of int
        Per sensor, how many times each message (by index) will be asked for (:meth:`get`).
    lag : bool
        Also feed every scan, in stamp order, to a :class:`~evgrid.streams.PoseLagEstimator`
        per sensor (``loaded.lag_odometry``); :meth:`finish` stores the results in
        ``loaded.lag``.
    """

    def __init__(self, loaded: _Loaded, uses: list, *, lag: bool = False) -> None:
        from evgrid.streams import PoseLagEstimator

        self.loaded = loaded
        self._uses = [np.array(u, dtype=np.int64) for u in uses]
        self._by_topic: dict[str, list[int]] = {}
        for k, spec in enumerate(loaded.specs):
            self._by_topic.setdefault(spec.topic, []).append(k)
        self._position = [0] * len(loaded.specs)
        self._held: dict[tuple[int, int], Any] = {}
        self._estimators = [
            PoseLagEstimator(loaded.lag_odometry, sensor.stamps, end_stamps=sensor.end_stamps)
            if lag and loaded.lag_odometry is not None else None for sensor in loaded.sensors
        ]
        self._early: list[dict[int, Any]] = [{} for _ in loaded.specs]  # lag: ahead of order
        self._next = [0] * len(loaded.specs)  # lag: the next index each estimator needs
        # the lag estimators keep a window of the odometry, read again with the scans
        self._odom_topic = loaded.odom_topic if any(
            e is not None for e in self._estimators) else None
        self._messages = loaded.messages(extra=[self._odom_topic] if self._odom_topic else [])
        self.most_held = 0  # the most messages held at once

    @property
    def held(self) -> int:
        """Messages held now (converted, waiting for their use or their turn)."""
        return len(self._held) + sum(len(e) for e in self._early)

    def get(self, k: int, index: int):
        """Sensor ``k``'s message ``index``, read from the recording if it has not come yet."""
        key = (k, index)
        while key not in self._held:
            self._pull()
        record = self._held[key]
        self._uses[k][index] -= 1
        if self._uses[k][index] <= 0:
            del self._held[key]
        return record

    def _pull(self) -> bool:
        try:
            topic, record = next(self._messages)
        except StopIteration:
            return False
        if topic == self._odom_topic:
            for estimator in self._estimators:
                if estimator is not None:
                    estimator.add_odometry(record.stamp, record.yaw)
            return True
        for k in self._by_topic.get(topic, ()):
            position = self._position[k]
            self._position[k] += 1
            sensor = self.loaded.sensors[k]
            if position >= sensor.count:
                raise InputFormatError("the recording changed while it was being read")
            index = int(sensor.rank[position])
            needed = self._uses[k][index] > 0
            estimator = self._estimators[k]
            if not needed and estimator is None:
                continue
            scan = self.loaded.convert[k](record)
            if needed:
                self._held[(k, index)] = scan
            if estimator is not None:
                self._early[k][index] = scan
            self.most_held = max(self.most_held, self.held)
            if estimator is not None:
                while self._next[k] in self._early[k]:
                    estimator.add(self._early[k].pop(self._next[k]))
                    self._next[k] += 1
        return True

    def finish(self) -> None:
        """Read what the lag estimators still need, store their results, close the recording."""
        try:
            if any(e is not None for e in self._estimators):
                while self._pull():
                    pass
                self.loaded.lag = [None if e is None else e.result() for e in self._estimators]
        finally:
            self.close()

    def close(self) -> None:
        close = getattr(self._messages, "close", None)
        if close is not None:
            close()
        self._held.clear()


def _uses(loaded: _Loaded, pairs: np.ndarray) -> list[np.ndarray]:
    """Per sensor, how many steps use each of its scans (a step uses a scan with a pose)."""
    out = []
    for k, sensor in enumerate(loaded.sensors):
        index = pairs[:, k]
        index = index[index >= 0]
        index = index[np.isfinite(loaded.poses[k][index]).all(axis=1)]
        out.append(np.bincount(index, minlength=sensor.count))
    return out


class _LazyScans:
    """One sensor's scans by index, read from a :class:`_ScanStream` as they are asked for
    (what :func:`evgrid.streams.scan_match` indexes, in step order)."""

    def __init__(self, stream: _ScanStream, k: int) -> None:
        self._stream, self._k = stream, k

    def __getitem__(self, index: int):
        return self._stream.get(self._k, int(index))


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


def _window_size(size, max_range, loaded: _Loaded) -> float:
    from evgrid.streams import window_size

    if size is not None:
        return float(size)
    if loaded.grid_inputs:  # the maps define the window; this only sizes the canvas
        x_min, x_max, y_min, y_max = loaded.sensors[0].geometries[0].extent
        return float(max(x_max - x_min, y_max - y_min))
    reach = max(sensor.reach for sensor in loaded.sensors)
    if max_range is not None and not max_range > 0:
        max_range = None  # PipelineParams names the bad --max-range
    return window_size(reach, max_range)


def _window(args: argparse.Namespace) -> PlaybackParams:
    """``--start`` and ``--duration`` as the record that checks them (``evgrid replay``'s)."""
    from evgrid.cli._options import option_values
    from evgrid.io.playback import PlaybackParams, window_options

    return PlaybackParams(**option_values(args, window_options()))


def _select_steps(args, stream, loaded: _Loaded) -> np.ndarray:
    from evgrid.streams import synchronise

    stamps = [sensor.stamps for sensor in loaded.sensors]
    pairs = synchronise(stamps, tolerance=stream.sync_tolerance)
    clock = stamps[0]
    low, high = _window(args).window(float(clock.min()))
    keep = (clock >= low) & (clock < high)
    keep &= np.isfinite(loaded.poses[0]).all(axis=1)  # the clock sensor needs a pose
    pairs = pairs[keep]
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise ParameterError(f"--max-steps must be >= 1, got {args.max_steps}")
        pairs = pairs[: args.max_steps]
    if len(pairs) == 0:
        raise InputFormatError(
            f"no step to process: the first sensor {loaded.specs[0].topic} has {len(clock)} "
            "scans, none with a pose inside the chosen time window"
        )
    return pairs


@dataclass
class _Run:
    """What a run reads and how it is configured, before any step."""

    path: Path
    loaded: _Loaded
    params: PipelineParams
    pairs: np.ndarray  # (steps, sensors) scan index per sensor (-1: none)
    offsets: tuple  # per sensor: seconds added to its stamps for the pose lookup
    unpaired: list = field(default_factory=list)  # per sensor: steps without its scan
    scan_matching: dict | None = None  # PoseCorrector.summary() when scan matching ran
    most_held: int = 0  # the most scans the steps' reading held at once (_ScanStream)
    # run.json's pose_correction: whether scan matching ran, and the option that decided it
    pose_correction: dict = field(default_factory=dict)


def _prepare(args: argparse.Namespace) -> _Run:
    from evgrid.cli._options import option_values
    from evgrid.pipeline import pipeline_params, run_options, stream_params
    from evgrid.streams import parse_sensor

    _window(args)  # a bad --start or --duration is one line before anything is read
    path = Path(args.input)
    if not path.exists():
        raise InputFormatError(f"input {str(path)!r} does not exist")
    values = option_values(args, run_options())
    stream = stream_params(values)
    specs = [parse_sensor(text) for text in args.sensor]
    loaded = _load_carmen(path, stream, specs) if _is_carmen(path) else _load_bag(path, stream,
                                                                                  specs)
    pairs = _select_steps(args, stream, loaded)
    params = pipeline_params(
        values, loaded.specs, fixed_frame=loaded.fixed_frame,
        size=_window_size(values["size"], values["max_range"], loaded),
    )
    matched = None
    if stream.scan_matching and loaded.grid_inputs:
        raise ParameterError("--scan-matching needs scans; OccupancyGrid sensors are maps")
    if stream.matches_scans(static=loaded.static, grid_inputs=loaded.grid_inputs):
        from evgrid.streams import scan_match

        # a pass of its own: the canvas needs every corrected pose before the first step
        scans = _ScanStream(loaded, _uses(loaded, pairs))
        try:
            loaded.poses, loaded.end_poses, matched = scan_match(
                [_LazyScans(scans, k) for k in range(len(loaded.specs))], loaded.poses, pairs,
                end_poses=loaded.end_poses, laser_odometry=loaded.static,
                max_range=values["max_range"])
        finally:
            scans.close()
        loaded.pose_source += f", corrected by scan matching ({matched['mode']})"
    return _Run(path, loaded, params, pairs, stream.offset_of(loaded.specs),
                [0] * len(loaded.specs), matched, pose_correction={
                    "scan_matching": matched is not None,
                    "option": {None: "default", True: "on", False: "off"}[stream.scan_matching]})


@dataclass
class _Step:
    output: StepOutput
    clock_pose: np.ndarray  # the first sensor's pose (x, y, yaw)


def _steps(run: _Run):
    """Run the pipeline over the chosen steps, reading the scans lazily (:class:`_ScanStream`),
    counting sensors without a scan in ``run.unpaired``; at the end, the measured odometry lag
    goes to ``run.loaded.lag``."""
    from evgrid.cli._progress import progress
    from evgrid.pipeline import Pipeline

    loaded = run.loaded
    pipeline = Pipeline(run.params)
    grid_mode = loaded.grid_inputs
    stream = _ScanStream(loaded, _uses(loaded, run.pairs), lag=True)
    try:
        for row in progress(run.pairs, total=len(run.pairs), desc="evgrid run"):
            scans: list[Any] = []  # Scan or OccupancyGridRecord; None: no scan of that sensor
            poses: list[np.ndarray | None] = []
            ends: list[np.ndarray | None] = []
            for k in range(len(loaded.specs)):
                index = int(row[k])
                pose = loaded.poses[k][index] if index >= 0 else None
                if pose is None or not np.isfinite(pose).all():  # pose is None: index < 0
                    run.unpaired[k] += 1
                    scans.append(None)
                    poses.append(None)
                    ends.append(None)
                else:
                    scans.append(stream.get(k, index))
                    poses.append(pose)
                    end = None if loaded.end_poses is None else loaded.end_poses[k][index]
                    ends.append(end if end is not None and np.isfinite(end).all() else None)
            stamp = scans[0].stamp
            if grid_mode:
                output = pipeline.step_grids(stamp, scans)
            else:
                output = pipeline.step(stamp, scans, poses, scan_end_poses=ends)
            clock_pose = poses[0]
            assert clock_pose is not None  # the first sensor is in every step (its stamp)
            yield _Step(output, clock_pose)
        run.most_held = stream.most_held
        stream.finish()
    finally:
        stream.close()


def _canvas(run: _Run):
    """The world canvas of the pictures and the map: the first sensor's path plus half a window
    (OccupancyGrid sensors: the first map)."""
    from evgrid.grid import GridGeometry

    loaded, params = run.loaded, run.params
    if loaded.grid_inputs:
        return loaded.sensors[0].geometries[int(run.pairs[0, 0])]
    assert params.size is not None  # _prepare() sized the window
    return GridGeometry.around(loaded.poses[0][run.pairs[:, 0], :2],
                               margin=params.size / 2.0 + params.resolution,
                               resolution=params.resolution, frame_id=loaded.fixed_frame)


def run_outputs(fmt: str) -> tuple[str, ...]:
    """The names ``evgrid run`` writes into ``--out`` for ``--format fmt``."""
    return (_FORMAT_NAMES[fmt], "objects.csv", "tracks.csv", "summary.png", "run.gif", "map.yaml",
            "map.pgm", "run.json")


def output_folder(out, fmt: str, *, force: bool = False):
    """The :class:`~evgrid.io.outputs.OutputFolder` of one run into ``out``."""
    from evgrid.io.outputs import OutputFolder

    return OutputFolder(out, run_outputs(fmt), force=force, command="evgrid run")


def _check_memory(run: _Run, canvas_shape, *, gif_frames: int) -> None:
    """Refuse, before allocating, a run that would not fit in the memory available."""
    from evgrid.io.system import available_memory
    from evgrid.memory import check_memory, estimate_run_memory
    from evgrid.viz import RUN_MAX_CELLS

    params = run.params
    # _prepare() sized the window; PipelineParams fills in the default detector
    assert params.size is not None and params.detector is not None
    estimate = estimate_run_memory(
        params.shape, n_sensors=len(params.sensors), canvas_shape=canvas_shape,
        decision=params.detector.decision, gif_frames=gif_frames,
        gif_frame_shape=(min(params.shape[0], RUN_MAX_CELLS), min(params.shape[1], RUN_MAX_CELLS)),
        steps=len(run.pairs), indexed_messages=run.loaded.indexed_messages,
    )
    size, resolution = f"{params.size:g} m", f"{params.resolution:g} m"
    check_memory(estimate, available_memory(), what="evgrid run", lowered_by={
        "window": f"use a smaller --size (now {size}) or a coarser --resolution (now {resolution})",
        "canvas": f"use a coarser --resolution (now {resolution}) or a smaller --size (now "
                  f"{size}); the canvas spans the robot's path plus one window, so a shorter "
                  "--duration or --max-steps lowers it too",
        "pictures": "use fewer --gif-frames, a smaller --size or a coarser --resolution",
        "steps": "process fewer steps (--max-steps, --duration)",
        "index": f"convert {run.path.name} to MCAP with only the topics the run reads "
                 "(rosbags-convert --src BAG --dst DIR --dst-storage mcap --include-topic "
                 "TOPIC ...), whose reader keeps no entry per message",
    })


def _sensor_summary(run: _Run) -> list[dict]:
    loaded = run.loaded
    out = []
    for k, s in enumerate(loaded.specs):
        entry = {"topic": s.topic, "frame": s.frame, "extrinsic": s.extrinsic,
                 "scans": loaded.sensors[k].count, "steps_without_scan": run.unpaired[k],
                 "scans_without_pose": loaded.without_pose[k],
                 "time_offset": run.offsets[k]}
        if loaded.lag[k] is not None:
            entry["measured_odometry_lag"] = loaded.lag[k]
        out.append(entry)
    return out


_NO_TRACKS = np.zeros((0, 5), dtype=np.float64)


def _track_block(tracks) -> np.ndarray:
    """One step's tracks as the ``(K, 5)`` rows ``id, x, y, vx, vy`` the summary draws."""
    if not tracks:
        return _NO_TRACKS
    return np.array([[t.id, t.x, t.y, t.vx, t.vy] for t in tracks], dtype=np.float64)


def track_csv_row(step: int, stamp: float, track, to_sensor) -> list:
    """One ``tracks.csv`` row (``stamp,step,track_id,x,y,vx,vy,sensor_x,sensor_y,age``) of a
    :class:`evgrid.tracks.Track` at a step; ``to_sensor`` takes the fixed frame into the first
    sensor's frame at that step."""
    from evgrid.transforms import transform_points

    sx, sy = transform_points(to_sensor, [[track.x, track.y]])[0]
    return [f"{stamp:.9f}", step, track.id, f"{track.x:.4f}", f"{track.y:.4f}",
            f"{track.vx:.4f}", f"{track.vy:.4f}", f"{sx:.4f}", f"{sy:.4f}", track.age]


def write_outputs(out: Path, run: _Run, steps, *, fmt: str, gif_frames: int,
                  force: bool = False) -> dict:
    """Consume the steps and write every output of ``evgrid run`` into ``out``, under the output
    contract (:func:`output_folder`: staged, then moved in at once when complete). Returns
    run.json's content."""
    from evgrid import viz
    from evgrid.grid import paste
    from evgrid.io.bag_writer import GridBagWriter
    from evgrid.io.mapserver import write_map
    from evgrid.tracks import track_ids_for
    from evgrid.transforms import inverse, transform_points

    loaded, params, pairs = run.loaded, run.params, run.pairs
    folder = output_folder(out, fmt, force=force)
    folder.check()
    canvas = _canvas(run)
    _check_memory(run, canvas.shape, gif_frames=min(len(pairs), max(1, gif_frames)))
    canvas_state = np.full(canvas.shape, -1, dtype=np.int8)
    flag_counts = np.zeros(canvas.shape, dtype=np.int32)
    with folder:
        tmp = folder.staging
        gif_every = max(1, int(math.ceil(len(pairs) / max(1, gif_frames))))
        frames = []
        # per step and per object, a few numbers for the summary: 8 bytes each, not objects
        stamps, objects_xy, objects_stamp = array("d"), array("d"), array("d")
        ro_counts, rf_counts, occupied_counts = array("q"), array("q"), array("q")
        n_objects = {"recently_occupied": 0, "recently_free": 0}
        # the summary's track paths: one (K, 5) row block per step (id, x, y, vx, vy), not the
        # Track records; the GIF keeps the records of the frames it shows (at most gif_frames)
        step_tracks: list[np.ndarray] = []
        frame_tracks, track_ids, track_rows = [], set(), 0
        # tracks.csv rows wait in a heap (step, id, row) only as long as a backfilled row
        # (track_backfill_steps) may still come for their step: a tentative track's steps lie
        # at most track_max_tentative_steps + 1 back
        tracker = params.tracker
        assert tracker is not None  # PipelineParams fills in the default tracker
        horizon = tracker.track_max_tentative_steps + 2 if tracker.track_backfill_steps else 0
        pending: list[tuple[int, int, list]] = []
        to_sensors: dict[int, np.ndarray] = {}  # step: fixed frame -> first sensor, for backfill
        bag_path = tmp / _FORMAT_NAMES[fmt]
        bag_formats: dict[str, OutputFormat] = {
            "bag": "rosbag1", "mcap": "mcap", "rosbag2": "rosbag2"
        }
        bag_format = bag_formats[fmt]
        with open(tmp / "objects.csv", "w", newline="") as handle, \
                open(tmp / "tracks.csv", "w", newline="") as track_handle, \
                GridBagWriter(bag_path, format=bag_format) as bag:
            writer = csv.writer(handle)
            writer.writerow(["stamp", "step", "kind", "x", "y", "sensor_x", "sensor_y", "cells",
                             "track_id"])
            track_writer = csv.writer(track_handle)
            track_writer.writerow(["stamp", "step", "track_id", "x", "y", "vx", "vy", "sensor_x",
                                   "sensor_y", "age"])
            for item in steps:
                step, stamp = item.output, item.output.stamp
                geo = step.geometry
                bag.write_step(stamp, geo, step.state, step.recently_occupied, step.recently_free)
                to_sensor = inverse(item.clock_pose)
                on_track = track_ids_for([(o.x, o.y) for o in step.objects], step.tracks)
                for obj, track_id in zip(step.objects, on_track):
                    sx, sy = transform_points(to_sensor, [[obj.x, obj.y]])[0]
                    writer.writerow([f"{stamp:.9f}", step.step, obj.kind, f"{obj.x:.4f}",
                                     f"{obj.y:.4f}", f"{sx:.4f}", f"{sy:.4f}", obj.cells,
                                     "" if track_id is None else track_id])
                    n_objects[obj.kind] += 1
                    if obj.kind == "recently_occupied":
                        objects_xy.extend((obj.x, obj.y))
                        objects_stamp.append(stamp)
                to_sensors[step.step] = to_sensor
                to_sensors.pop(step.step - horizon - 1, None)
                placed = [(0, stamp, track) for track in step.tracks] + list(step.backfill)
                for back, track_stamp, track in placed:
                    number = step.step - back
                    heapq.heappush(pending, (number, track.id, track_csv_row(
                        number, track_stamp, track, to_sensors[number])))
                    track_ids.add(track.id)
                    track_rows += 1
                while pending and pending[0][0] <= step.step - horizon:
                    track_writer.writerow(heapq.heappop(pending)[2])
                step_tracks.append(_track_block(step.tracks))
                paste(canvas_state, canvas, step.state, geo, where=step.state >= 0)
                paste(flag_counts, canvas, step.recently_occupied, geo, add=True)
                stamps.append(stamp)
                ro_counts.append(int(step.recently_occupied.sum()))
                rf_counts.append(int(step.recently_free.sum()))
                occupied_counts.append(int((step.state == 1).sum()))
                if step.step % gif_every == 0:
                    frames.append(viz.RunStep(step.step, stamp, step.state,
                                              step.recently_occupied, step.recently_free,
                                              geo.extent, item.clock_pose))
                    frame_tracks.append(step.tracks)
            while pending:
                track_writer.writerow(heapq.heappop(pending)[2])
        viz.save_run_gif(tmp / "run.gif", frames, recording=run.path.name,
                         frame_id=loaded.fixed_frame, n_steps=len(pairs), first_stamp=stamps[0],
                         tracks=frame_tracks, fps=10)
        map_values = np.where(canvas_state == 1, 100, np.where(canvas_state == 0, 0, -1))
        write_map(tmp / "map.yaml", map_values, canvas)
        ro = np.asarray(ro_counts)
        occ = np.asarray(occupied_counts)
        viz.save_run_summary(
            tmp / "summary.png", canvas_state=canvas_state, flag_counts=flag_counts,
            extent=canvas.extent, stamps=np.asarray(stamps), occupied_flags=ro,
            free_flags=np.asarray(rf_counts), objects_xy=np.asarray(objects_xy).reshape(-1, 2),
            objects_stamp=np.asarray(objects_stamp),
            trajectory=loaded.poses[0][pairs[:, 0]], frame_id=loaded.fixed_frame,
            tracks=step_tracks, title=f"evgrid run {run.path.name}: {len(pairs)} steps, "
            f"{', '.join(s.topic for s in loaded.specs)}",
        )
        summary = {
            "input": str(run.path),
            "sensors": _sensor_summary(run),
            "fixed_frame": loaded.fixed_frame,
            "pose_source": loaded.pose_source,
            "pose_correction": run.pose_correction,
            **({"odom_order": loaded.odom_order} if loaded.odom_order is not None else {}),
            "steps": len(pairs),
            "first_stamp": float(stamps[0]),
            "last_stamp": float(stamps[-1]),
            "resolution": params.resolution,
            "window_shape": list(params.shape),
            "sensor_grid": params.sensor_grid,
            "recently_occupied_per_step": float(ro.mean()),
            "recently_free_per_step": float(np.mean(rf_counts)),
            "occupied_per_step": float(occ.mean()),
            "objects": n_objects,
            "tracks": {"confirmed": len(track_ids),
                       "rows": track_rows},
            **({"scan_matching": run.scan_matching} if run.scan_matching is not None else {}),
            "outputs": list(folder.outputs),
        }
        (tmp / "run.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    force = bool(getattr(args, "force", False))  # evgrid batch passes no --force per recording
    output_folder(out, args.format, force=force).check()  # before reading the recording
    prepared = _prepare(args)
    with contextlib.closing(_steps(prepared)) as steps:  # a stop closes the progress bar first
        summary = write_outputs(out, prepared, steps, fmt=args.format,
                                gif_frames=args.gif_frames, force=force)
    objects = summary["objects"]
    print(
        f"{summary['steps']} steps, {objects['recently_occupied']} recently occupied and "
        f"{objects['recently_free']} recently free objects, "
        f"{summary['tracks']['confirmed']} confirmed tracks; "
        f"{summary['recently_occupied_per_step']:.1f} recently occupied cells per step (of "
        f"{summary['occupied_per_step']:.0f} occupied); wrote {out}/",
        file=sys.stdout,
    )
    return 0
