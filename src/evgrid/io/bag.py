"""Reading ROS recordings (ROS1 ``.bag``, ROS2 bag folders, ``.mcap``) into plain evgrid records.

Everything goes through :class:`rosbags.highlevel.AnyReader`, so no ROS install is needed and
message definitions come from the recording itself. Each supported message is converted on the
way out, so the rest of evgrid never sees a rosbags type:

========================================  ==============================================
message type                              record
========================================  ==============================================
sensor_msgs/LaserScan                     :class:`evgrid.sensors.Scan`
sensor_msgs/PointCloud2                   :class:`PointCloud` ``(N, 3)`` float64 points
sensor_msgs/Image (depth)                 :class:`DepthImage` ``(H, W)`` float64 metres
sensor_msgs/CameraInfo                    :class:`CameraIntrinsics`
nav_msgs/OccupancyGrid                    :class:`OccupancyGridRecord` (geometry + int8 data)
nav_msgs/Odometry                         :class:`StampedPose` ``(stamp, x, y, yaw)``
tf2_msgs/TFMessage (``/tf``, ``/tf_static``)  list of :class:`evgrid.transforms.Transform2D`
========================================  ==============================================

Stamps are the message header's, in seconds; a header stamp of exactly 0 (some drivers) falls back
to the recording's receive time. Every failure (a missing file or topic, a truncated or damaged
recording, an unsupported encoding) is an :class:`evgrid.errors.InputFormatError` with one line.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evgrid.errors import InputFormatError
from evgrid.transforms import Transform2D, yaw_from_quaternion

__all__ = [
    "CameraIntrinsics",
    "DepthImage",
    "OccupancyGridRecord",
    "PointCloud",
    "Recording",
    "StampedPose",
    "TopicInfo",
    "convert_message",
    "read_topic",
]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
SUPPORTED_TYPES = (
    LASER_SCAN, POINT_CLOUD2, IMAGE, CAMERA_INFO, OCCUPANCY_GRID, ODOMETRY, *TF_TYPES
)


@dataclass(frozen=True)
class StampedPose:
    """A planar pose ``(x, y, yaw)`` of ``child_frame_id`` in ``frame_id`` at ``stamp`` (s)."""

    stamp: float
    x: float
    y: float
    yaw: float
    frame_id: str = ""
    child_frame_id: str = ""


@dataclass(frozen=True)
class PointCloud:
    """The x, y, z of a sensor_msgs/PointCloud2, ``points`` of shape ``(N, 3)`` float64, in
    ``frame_id``. Non-finite points (NaN padding of organised clouds) are kept."""

    stamp: float
    frame_id: str
    points: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class DepthImage:
    """A depth image in metres, ``depth`` of shape ``(H, W)`` float64; NaN where the camera
    measured nothing (0 in ``16UC1``, NaN or 0 in ``32FC1``)."""

    stamp: float
    frame_id: str
    depth: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a sensor_msgs/CameraInfo (the K matrix; distortion is ignored)."""

    stamp: float
    frame_id: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


@dataclass(frozen=True)
class OccupancyGridRecord:
    """A nav_msgs/OccupancyGrid: its geometry and ``data`` of shape ``(H, W)`` int8, row 0 at the
    origin (the message's row-major order)."""

    stamp: float
    geometry: Any  # evgrid.grid.GridGeometry
    data: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class TopicInfo:
    """A topic of a recording: its message type and count."""

    topic: str
    msgtype: str
    count: int


def _stamp(header, fallback_ns: int) -> float:
    stamp = header.stamp
    seconds = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    return seconds if seconds != 0.0 else 1e-9 * fallback_ns


def _yaw(q) -> float:
    return yaw_from_quaternion(float(q.x), float(q.y), float(q.z), float(q.w))


def _scan(msg, fallback_ns: int):
    from evgrid.sensors import Scan

    return Scan(
        ranges=np.asarray(msg.ranges, dtype=np.float64),
        angle_min=float(msg.angle_min),
        angle_increment=float(msg.angle_increment),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
        stamp=_stamp(msg.header, fallback_ns),
        frame_id=msg.header.frame_id.lstrip("/"),
        time_increment=float(msg.time_increment) if math.isfinite(msg.time_increment) else 0.0,
    )


# sensor_msgs/PointField datatypes
_POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _point_cloud(msg, fallback_ns: int) -> PointCloud:
    offsets = {}
    for f in msg.fields:
        if f.name in ("x", "y", "z"):
            if f.datatype not in _POINT_FIELD_TYPES:
                raise InputFormatError(
                    f"PointCloud2 field {f.name!r} has unknown datatype {f.datatype}"
                )
            offsets[f.name] = (int(f.offset), _POINT_FIELD_TYPES[f.datatype])
    if set(offsets) != {"x", "y", "z"}:
        raise InputFormatError(
            f"PointCloud2 needs fields x, y and z, it has {[f.name for f in msg.fields]}"
        )
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({
        "names": ["x", "y", "z"],
        "formats": [order + offsets[k][1] for k in ("x", "y", "z")],
        "offsets": [offsets[k][0] for k in ("x", "y", "z")],
        "itemsize": int(msg.point_step),
    })
    data = np.asarray(msg.data, dtype=np.uint8)
    rows, cols = int(msg.height), int(msg.width)
    row_step = int(msg.row_step)
    if data.size < rows * row_step or cols * int(msg.point_step) > row_step:
        raise InputFormatError(
            f"PointCloud2 data has {data.size} bytes, its header needs {rows} rows of {row_step}"
        )
    points = np.empty((rows * cols, 3), dtype=np.float64)
    for r in range(rows):
        chunk = data[r * row_step : r * row_step + cols * int(msg.point_step)]
        structured = np.frombuffer(chunk.tobytes(), dtype=dtype, count=cols)
        for k, name in enumerate(("x", "y", "z")):
            points[r * cols : (r + 1) * cols, k] = structured[name]
    return PointCloud(_stamp(msg.header, fallback_ns), msg.header.frame_id.lstrip("/"), points)


def _depth_image(msg, fallback_ns: int) -> DepthImage:
    encoding = msg.encoding.upper()
    rows, cols, step = int(msg.height), int(msg.width), int(msg.step)
    order = ">" if msg.is_bigendian else "<"
    if encoding in ("16UC1", "MONO16"):
        dtype, scale = np.dtype(order + "u2"), 1e-3  # REP 118: millimetres
    elif encoding == "32FC1":
        dtype, scale = np.dtype(order + "f4"), 1.0
    else:
        raise InputFormatError(
            f"depth Image encoding {msg.encoding!r} is not supported; allowed: 16UC1, mono16, 32FC1"
        )
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < rows * step or cols * dtype.itemsize > step:
        raise InputFormatError(f"depth Image has {data.size} bytes, its header needs {rows}x{step}")
    raw = np.lib.stride_tricks.as_strided(
        np.frombuffer(data.tobytes(), dtype=dtype, count=(rows * step) // dtype.itemsize),
        shape=(rows, cols), strides=(step, dtype.itemsize),
    )
    depth = raw.astype(np.float64) * scale
    depth[~np.isfinite(depth) | (depth <= 0.0)] = np.nan
    return DepthImage(_stamp(msg.header, fallback_ns), msg.header.frame_id.lstrip("/"), depth)


def _camera_info(msg, fallback_ns: int) -> CameraIntrinsics:
    k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=np.float64)  # ROS2 k, ROS1 K
    return CameraIntrinsics(
        stamp=_stamp(msg.header, fallback_ns), frame_id=msg.header.frame_id.lstrip("/"),
        width=int(msg.width), height=int(msg.height),
        fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]),
    )


def _occupancy_grid(msg, fallback_ns: int) -> OccupancyGridRecord:
    from evgrid.grid import GridGeometry

    info = msg.info
    yaw = _yaw(info.origin.orientation)
    if abs(yaw) > 1e-6:
        raise InputFormatError(
            f"OccupancyGrid origin is rotated by {yaw:.6f} rad; only axis-aligned grids (yaw 0) "
            "are supported"
        )
    rows, cols = int(info.height), int(info.width)
    data = np.asarray(msg.data, dtype=np.int8)
    if data.size != rows * cols:
        raise InputFormatError(
            f"OccupancyGrid has {data.size} values, its info says {rows} x {cols}"
        )
    geometry = GridGeometry(
        resolution=float(info.resolution), shape=(rows, cols),
        origin=(float(info.origin.position.x), float(info.origin.position.y)),
        frame_id=msg.header.frame_id.lstrip("/") or "map",
    )
    return OccupancyGridRecord(_stamp(msg.header, fallback_ns), geometry, data.reshape(rows, cols))


def _odometry(msg, fallback_ns: int) -> StampedPose:
    pose = msg.pose.pose
    return StampedPose(
        stamp=_stamp(msg.header, fallback_ns), x=float(pose.position.x), y=float(pose.position.y),
        yaw=_yaw(pose.orientation), frame_id=msg.header.frame_id.lstrip("/"),
        child_frame_id=msg.child_frame_id.lstrip("/"),
    )


def _tf(msg, fallback_ns: int, *, static: bool) -> list[Transform2D]:
    out = []
    for t in msg.transforms:
        tr = t.transform
        out.append(Transform2D(
            stamp=_stamp(t.header, fallback_ns), parent=t.header.frame_id.lstrip("/"),
            child=t.child_frame_id.lstrip("/"), x=float(tr.translation.x),
            y=float(tr.translation.y), yaw=_yaw(tr.rotation), static=static,
        ))
    return out


_CONVERTERS = {
    LASER_SCAN: _scan,
    POINT_CLOUD2: _point_cloud,
    IMAGE: _depth_image,
    CAMERA_INFO: _camera_info,
    OCCUPANCY_GRID: _occupancy_grid,
    ODOMETRY: _odometry,
}


def convert_message(msg, msgtype: str, *, topic: str = "", receive_ns: int = 0):
    """Convert one deserialised ROS message to its evgrid record (see the module table).

    Parameters
    ----------
    msg : object
        A message as :class:`rosbags.highlevel.AnyReader` deserialises it.
    msgtype : str
        Its type, for example ``"sensor_msgs/msg/LaserScan"``.
    topic : str, keyword-only
        Its topic; ``/tf_static`` (or any topic ending in ``tf_static``) marks TF as static.
    receive_ns : int, keyword-only
        The recording's timestamp (ns), used when the header stamp is 0.

    Raises
    ------
    InputFormatError
        An unsupported message type or a malformed message.
    """
    # A damaged message can hold signalling NaNs or out-of-range values: casting them is no
    # error (they become NaN / inf, which the sensor models treat by REP 117), and no warning.
    with np.errstate(invalid="ignore", over="ignore"):
        if msgtype in TF_TYPES:
            return _tf(msg, receive_ns, static=topic.rstrip("/").endswith("tf_static"))
        try:
            converter = _CONVERTERS[msgtype]
        except KeyError:
            raise InputFormatError(
                f"topic {topic!r} has type {msgtype!r}; supported: {', '.join(SUPPORTED_TYPES)}"
            ) from None
        return converter(msg, receive_ns)


class Recording:
    """An open ROS recording: a ROS1 ``.bag``, a ROS2 bag folder, or an ``.mcap`` file.

    Use it as a context manager::

        with Recording("demo.bag") as rec:
            scans = rec.read("/scan")

    Parameters
    ----------
    path : str or Path
        The recording.

    Raises
    ------
    InputFormatError
        The path does not exist, or is not a readable recording (truncated, damaged, or of an
        unknown format).
    """

    def __init__(self, path) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        if not self.path.exists():
            raise InputFormatError(f"input {str(self.path)!r} does not exist")
        try:
            self._reader = AnyReader([self.path])
        except Exception as err:  # rosbags raises several unrelated types here
            raise InputFormatError(f"cannot read {str(self.path)!r}: {_one_line(err)}") from err
        self._open = False

    def __enter__(self) -> Recording:
        try:
            self._reader.open()
        except Exception as err:
            raise InputFormatError(
                f"cannot read {str(self.path)!r} (truncated or damaged?): {_one_line(err)}"
            ) from err
        self._open = True
        return self

    def __exit__(self, *exc) -> None:
        if self._open:
            self._open = False
            self._reader.close()

    @property
    def topics(self) -> dict[str, TopicInfo]:
        """Every topic with its message type and message count."""
        out: dict[str, TopicInfo] = {}
        for conn in self._reader.connections:
            prev = out.get(conn.topic)
            count = int(conn.msgcount) + (prev.count if prev else 0)
            out[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count)
        return out

    @property
    def indexed_messages(self) -> int:
        """Messages the open reader holds an index entry for: every message of every topic of
        a ROS1 bag (rosbags reads its index whole when it opens one, about 144 bytes a
        message, :data:`evgrid.memory.INDEX_BYTES_PER_MESSAGE`); 0 for a ROS2 bag folder or an
        MCAP file, which rosbags reads by query or by chunk."""
        if self._reader.is2:
            return 0
        return sum(int(conn.msgcount) for conn in self._reader.connections)

    @property
    def start_time(self) -> float:
        """Earliest receive time, seconds."""
        return 1e-9 * self._reader.start_time

    @property
    def start_ns(self) -> int:
        """Earliest receive time, integer nanoseconds (exact: a float of seconds is not)."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Latest receive time, integer nanoseconds."""
        return int(self._reader.end_time)

    @property
    def end_time(self) -> float:
        """Latest receive time, seconds."""
        return 1e-9 * self._reader.end_time

    def topic_type(self, topic: str) -> str:
        """The message type of ``topic``; a missing topic is an :class:`InputFormatError`."""
        topics = self.topics
        if topic not in topics:
            listing = ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(topics.items())) or "none"
            raise InputFormatError(f"topic {topic!r} is not in {self.path.name}; topics: {listing}")
        return topics[topic].msgtype

    def tf_topics(self) -> list[str]:
        """The topics carrying TF messages (``/tf``, ``/tf_static`` or others), sorted."""
        return sorted(t for t, i in self.topics.items() if i.msgtype in TF_TYPES)

    def messages(
        self,
        topics: Sequence[str],
        *,
        start: float | None = None,
        stop: float | None = None,
    ) -> Iterator[tuple[str, Any]]:
        """Yield ``(topic, record)`` for ``topics`` in receive-time order.

        Parameters
        ----------
        topics : sequence of str
            Topics to read; each must exist.
        start, stop : float, keyword-only
            Receive-time window in seconds (``stop`` exclusive).

        Raises
        ------
        InputFormatError
            A missing topic, an unsupported type, or a message that cannot be decoded.
        """
        for topic in topics:
            self.topic_type(topic)
        wanted = set(topics)
        connections = [c for c in self._reader.connections if c.topic in wanted]
        start_ns = None if start is None else int(round(start * 1e9))
        stop_ns = None if stop is None else int(round(stop * 1e9))
        try:
            for conn, receive_ns, raw in self._reader.messages(
                connections=connections, start=start_ns, stop=stop_ns
            ):
                msg = self._reader.deserialize(raw, conn.msgtype)
                yield conn.topic, convert_message(
                    msg, conn.msgtype, topic=conn.topic, receive_ns=receive_ns
                )
        except InputFormatError:
            raise
        except Exception as err:
            raise InputFormatError(
                f"cannot decode {str(self.path)!r} (truncated or damaged?): {_one_line(err)}"
            ) from err

    def read(self, topic: str, *, start: float | None = None, stop: float | None = None) -> list:
        """All records of one topic (TF topics give their transforms flattened)."""
        out: list = []
        for _, record in self.messages([topic], start=start, stop=stop):
            if isinstance(record, list):
                out.extend(record)
            else:
                out.append(record)
        return out

    def transforms(self) -> list[Transform2D]:
        """Every transform of every TF topic (static ones marked), in receive order."""
        topics = self.tf_topics()
        out: list[Transform2D] = []
        for _, record in self.messages(topics) if topics else ():
            out.extend(record)
        return out


def read_topic(path, topic: str, *, start: float | None = None, stop: float | None = None) -> list:
    """Open ``path``, read one topic's records (see :meth:`Recording.read`), close it."""
    with Recording(path) as rec:
        return rec.read(topic, start=start, stop=stop)


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__

