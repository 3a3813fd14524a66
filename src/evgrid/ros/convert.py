"""Between rclpy messages, rosbags messages and evgrid records.

- :func:`to_ros` copies a message that :mod:`rosbags` deserialised (ROS1 or ROS2 definitions) into
  the rclpy class of the same type, field by field, following the rclpy class's own slot types.
  ROS1-only fields (``Header.seq``) are dropped; ROS1 upper-case names (``CameraInfo.K``) map to
  the ROS2 lower-case ones.
- :func:`to_record` turns an rclpy message into the evgrid record :mod:`evgrid.io.bag` gives for
  the same message in a recording, through the very same converter, so that the node and
  ``evgrid run`` read messages identically.
- :func:`occupancy_grid`, :func:`grid_messages`, :func:`object_markers` and
  :func:`track_markers` build the node's outputs; the grid values are those
  :class:`evgrid.io.bag_writer.GridBagWriter` writes.

Importing this module needs the ROS 2 message packages (``pip install "evgrid[ros]"``).
"""

from __future__ import annotations

import array
import importlib
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from rosidl_parser import definition as rosidl

from evgrid.errors import InputFormatError
from evgrid.io.bag import convert_message
from evgrid.io.bag_writer import (
    RECENTLY_FREE_TOPIC,
    RECENTLY_OCCUPIED_TOPIC,
    STATE_TOPIC,
    flags_to_occupancy,
    state_to_occupancy,
)

__all__ = [
    "grid_messages",
    "message_class",
    "msgtype_of",
    "object_markers",
    "occupancy_grid",
    "seconds_to_time",
    "time_to_seconds",
    "to_record",
    "to_ros",
    "track_markers",
]

# rosidl basic type name -> (numpy dtype, array.array typecode, python type)
_BASIC = {
    "float": (np.float32, "f", float),
    "double": (np.float64, "d", float),
    "long double": (np.float64, "d", float),
    "int8": (np.int8, "b", int),
    "uint8": (np.uint8, "B", int),
    "int16": (np.int16, "h", int),
    "uint16": (np.uint16, "H", int),
    "int32": (np.int32, "i", int),
    "uint32": (np.uint32, "I", int),
    "int64": (np.int64, "q", int),
    "uint64": (np.uint64, "Q", int),
    "boolean": (np.bool_, None, bool),
    "octet": (np.uint8, None, bytes),
    "char": (np.uint8, None, str),
    "wchar": (None, None, str),
}


def message_class(msgtype: str):
    """The rclpy class of a message type such as ``"sensor_msgs/msg/LaserScan"``.

    ``"pkg/Name"`` (ROS1 style) is read as ``"pkg/msg/Name"``.

    Raises
    ------
    InputFormatError
        The type's package is not installed (``ros-<pkg>`` on PyPI) or has no such message.
    """
    parts = msgtype.strip("/").split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise InputFormatError(f"message type {msgtype!r} is not of the form pkg/msg/Name")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise InputFormatError(
            f"message type {msgtype!r} is not available to rclpy; install its package "
            f"(pip install ros-{package.replace('_', '-')})"
        ) from None


def msgtype_of(msg) -> str:
    """``"pkg/msg/Name"`` of an rclpy message (instance or class)."""
    cls = msg if isinstance(msg, type) else type(msg)
    package = cls.__module__.split(".")[0]
    return f"{package}/msg/{cls.__name__}"


def _namespaced_class(slot: rosidl.NamespacedType):
    return message_class("/".join([*slot.namespaces, slot.name]))


def _source_field(source, name: str):
    if hasattr(source, name):
        return getattr(source, name), True
    upper = name.upper()  # ROS1 CameraInfo D/K/R/P, RegionOfInterest is the same
    if hasattr(source, upper):
        return getattr(source, upper), True
    return None, False


def _convert_basic(value, type_name: str):
    _, _, python = _BASIC.get(type_name, (None, None, None))
    if python is bytes:
        return bytes([int(value)]) if not isinstance(value, bytes) else value
    if python is str:
        return chr(int(value)) if not isinstance(value, str) else value
    if python is None:
        return value
    return python(value.item() if isinstance(value, np.generic) else value)


def _convert_array(value, slot, default):
    """A fixed array or sequence: numpy for fixed arrays, array.array for numeric sequences."""
    item = slot.value_type
    if isinstance(item, rosidl.NamespacedType):
        cls = _namespaced_class(item)
        return [to_ros(v, cls) for v in value]
    if isinstance(item, (rosidl.AbstractString, rosidl.AbstractWString)):
        return [str(v) for v in value]
    dtype, typecode, python = _BASIC[item.typename]
    if isinstance(default, np.ndarray):
        return np.asarray(value, dtype=default.dtype).reshape(default.shape)
    if isinstance(default, array.array):
        data = np.ascontiguousarray(np.asarray(value, dtype=dtype))
        return array.array(default.typecode, data.tobytes())
    if isinstance(default, bytes):
        return bytes(np.asarray(value, dtype=np.uint8).tobytes())
    return [_convert_basic(v, item.typename) for v in value]


def to_ros(source, cls):
    """Copy a message into a new instance of the rclpy message class ``cls``.

    Parameters
    ----------
    source : object
        A message with the same fields, for example one that
        :meth:`rosbags.highlevel.AnyReader.deserialize` returned (ROS1 or ROS2 definition).
        Fields ``cls`` lacks are ignored; fields ``source`` lacks keep ``cls``'s defaults.
    cls : type or str
        The rclpy message class, or its type name (``"sensor_msgs/msg/LaserScan"``).

    Returns
    -------
    object
        An instance of ``cls``.

    Raises
    ------
    InputFormatError
        A value does not fit its field (wrong length of a fixed array, out of range).
    """
    if isinstance(cls, str):
        cls = message_class(cls)
    target = cls()
    for name, slot in zip(cls.get_fields_and_field_types(), cls.SLOT_TYPES):
        value, present = _source_field(source, name)
        if not present:
            continue
        default = getattr(target, name)
        try:
            if isinstance(slot, rosidl.NamespacedType):
                converted = to_ros(value, _namespaced_class(slot))
            elif isinstance(slot, rosidl.AbstractNestedType):
                converted = _convert_array(value, slot, default)
            elif isinstance(slot, (rosidl.AbstractString, rosidl.AbstractWString)):
                converted = str(value)
            else:
                converted = _convert_basic(value, slot.typename)
            setattr(target, name, converted)
        except InputFormatError:
            raise
        except (AssertionError, TypeError, ValueError, OverflowError) as err:
            raise InputFormatError(
                f"{msgtype_of(cls)}.{name}: cannot take {type(value).__name__} value "
                f"({' '.join(str(err).split()) or 'out of range or wrong size'})"
            ) from err
    return target


def to_record(msg, *, topic: str = "", receive_ns: int = 0):
    """The evgrid record of an rclpy message, exactly as :func:`evgrid.io.bag.convert_message`
    gives it for the same message read from a recording.

    Parameters
    ----------
    msg : rclpy message
        LaserScan, PointCloud2, depth Image, CameraInfo, OccupancyGrid, Odometry or TFMessage.
    topic : str, keyword-only
        Its topic (``.../tf_static`` marks transforms static).
    receive_ns : int, keyword-only
        Receive time (ns), used when the header stamp is 0.

    Raises
    ------
    InputFormatError
        An unsupported type or a malformed message.
    """
    return convert_message(msg, msgtype_of(msg), topic=topic, receive_ns=receive_ns)


def seconds_to_time(seconds: float):
    """A ``builtin_interfaces/Time`` of ``seconds`` (>= 0), nanoseconds rounded."""
    from builtin_interfaces.msg import Time

    if not (math.isfinite(seconds) and seconds >= 0):
        raise InputFormatError(f"a ROS time must be finite seconds >= 0, got {seconds!r}")
    total = int(round(float(seconds) * 1e9))
    return Time(sec=total // 1_000_000_000, nanosec=total % 1_000_000_000)


def _as_time(stamp):
    """A ``builtin_interfaces/Time`` as it is, or one made from float seconds."""
    if hasattr(stamp, "sec") and hasattr(stamp, "nanosec"):
        from builtin_interfaces.msg import Time

        return Time(sec=int(stamp.sec), nanosec=int(stamp.nanosec))
    return seconds_to_time(float(stamp))


def time_to_seconds(stamp) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def occupancy_grid(stamp, geometry, data: np.ndarray):
    """A ``nav_msgs/OccupancyGrid`` of int8 ``data`` (shape ``geometry.shape``) on ``geometry``.

    The header's frame is ``geometry.frame_id`` and its stamp ``stamp`` (float seconds, or a
    ``builtin_interfaces/Time`` kept exactly, as the node does with its input's header stamp);
    ``info.origin`` is the outer corner of cell ``(0, 0)`` with yaw 0 and ``map_load_time`` is the
    stamp too, as in
    :class:`evgrid.io.bag_writer.GridBagWriter`.
    """
    from nav_msgs.msg import OccupancyGrid

    data = np.ascontiguousarray(data, dtype=np.int8)
    if data.shape != tuple(geometry.shape):
        raise InputFormatError(f"grid data has shape {data.shape}, the geometry {geometry.shape}")
    msg = OccupancyGrid()
    time = _as_time(stamp)
    msg.header.stamp = time
    msg.header.frame_id = geometry.frame_id
    msg.info.map_load_time = time
    msg.info.resolution = float(geometry.resolution)
    msg.info.height, msg.info.width = (int(v) for v in geometry.shape)
    msg.info.origin.position.x = float(geometry.origin[0])
    msg.info.origin.position.y = float(geometry.origin[1])
    msg.info.origin.orientation.w = 1.0
    msg.data = array.array("b", data.tobytes())
    return msg


def grid_messages(stamp, geometry, state, recently_occupied, recently_free) -> dict:
    """The node's three grids of one step, keyed by topic (``/evgrid/state`` and the flags).

    Values: state 0 free, 100 occupied, -1 unknown; flags 100 flagged, 0 known and not flagged,
    -1 unknown (:func:`evgrid.io.bag_writer.flags_to_occupancy`).
    """
    return {
        STATE_TOPIC: occupancy_grid(stamp, geometry, state_to_occupancy(state)),
        RECENTLY_OCCUPIED_TOPIC: occupancy_grid(
            stamp, geometry, flags_to_occupancy(recently_occupied, state)
        ),
        RECENTLY_FREE_TOPIC: occupancy_grid(
            stamp, geometry, flags_to_occupancy(recently_free, state)
        ),
    }


def _marker_array(stamp, frame_id: str, namespace: str, lifetime: float):
    """A MarkerArray that starts with a ``DELETEALL`` of ``namespace``, and a function that
    appends a new ``ADD`` marker with the array's stamp, frame, namespace and ``lifetime``
    (seconds) and returns it."""
    from visualization_msgs.msg import Marker, MarkerArray

    time = _as_time(stamp)
    life_sec = int(math.floor(lifetime))
    life_nsec = int(round((lifetime - life_sec) * 1e9))
    out = MarkerArray()

    def new_marker(action: int = Marker.ADD):
        m = Marker()
        m.header.stamp = time
        m.header.frame_id = frame_id
        m.ns = namespace
        m.action = action
        if action == Marker.ADD:
            m.lifetime.sec, m.lifetime.nanosec = life_sec, life_nsec
        out.markers.append(m)
        return m

    new_marker(Marker.DELETEALL)
    return out, new_marker


#: Marker colours (r, g, b): the paper's cyan for recently occupied; orange for recently free.
MARKER_COLOURS = {"recently_occupied": (0.0, 1.0, 1.0), "recently_free": (1.0, 0.55, 0.0)}
MARKER_NAMESPACE = "evgrid_objects"


def object_markers(
    stamp,
    frame_id: str,
    objects: Sequence[Any],
    *,
    lifetime: float = 0.5,
    height: float = 0.3,
):
    """The moving objects of one step as a ``visualization_msgs/MarkerArray``.

    The array starts with a ``DELETEALL`` marker (so objects of earlier steps disappear), then one
    cylinder per object: centred on its centroid, with the diameter of a disc of the object's area
    (``2 sqrt(area / pi)``; one cell of side ``r`` gives ``1.13 r``), ``height`` tall, coloured
    by kind (:data:`MARKER_COLOURS`), ``ns`` ``evgrid_objects`` and ``id`` its index in
    ``objects``. ``text`` holds the kind and the number of cells.

    Parameters
    ----------
    stamp : float or builtin_interfaces/Time
        The step's stamp.
    frame_id : str
        The fixed frame the centroids are in.
    objects : sequence of evgrid.objects.DynamicObject
    lifetime : float, keyword-only
        Seconds a marker stays when no newer array replaces it.
    height : float, keyword-only
        Cylinder height, metres.
    """
    from visualization_msgs.msg import Marker

    out, new_marker = _marker_array(stamp, frame_id, MARKER_NAMESPACE, lifetime)
    for index, obj in enumerate(objects):
        m = new_marker()
        m.id = index
        m.type = Marker.CYLINDER
        m.pose.position.x = float(obj.x)
        m.pose.position.y = float(obj.y)
        m.pose.position.z = height / 2.0
        m.pose.orientation.w = 1.0
        diameter = 2.0 * math.sqrt(float(obj.area) / math.pi)
        m.scale.x = m.scale.y = diameter
        m.scale.z = float(height)
        r, g, b = MARKER_COLOURS[obj.kind]
        m.color.r, m.color.g, m.color.b, m.color.a = r, g, b, 0.8
        m.text = f"{obj.kind} {int(obj.cells)}"
    return out


TRACK_NAMESPACE = "evgrid_tracks"
#: Track marker colour (r, g, b): white, as the tracks in run.gif and summary.png.
TRACK_COLOUR = (1.0, 1.0, 1.0)


def track_markers(
    stamp,
    frame_id: str,
    tracks: Sequence[Any],
    *,
    lifetime: float = 0.5,
    height: float = 0.3,
    arrow_seconds: float = 1.0,
):
    """The confirmed tracks of one step as a ``visualization_msgs/MarkerArray``.

    The array starts with a ``DELETEALL`` marker of namespace ``evgrid_tracks`` (tracks that
    ended disappear), then two markers per track: an ``ARROW`` from the track's position to
    where it will be in ``arrow_seconds`` at its velocity (``id = 2 * track.id``), and a
    ``TEXT_VIEW_FACING`` with the track's id above it (``id = 2 * track.id + 1``). So a track keeps
    its marker ids from step to step.

    Parameters
    ----------
    stamp : float or builtin_interfaces/Time
        The step's stamp.
    frame_id : str
        The fixed frame the tracks are in.
    tracks : sequence of evgrid.tracks.Track
    lifetime : float, keyword-only
        Seconds a marker stays when no newer array replaces it.
    height : float, keyword-only
        Height of the arrow above the ground, metres (the text is ``height`` above it).
    arrow_seconds : float, keyword-only
        The arrow is the velocity times this.
    """
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker

    out, new_marker = _marker_array(stamp, frame_id, TRACK_NAMESPACE, lifetime)
    r, g, b = TRACK_COLOUR
    for track in tracks:
        x, y = float(track.x), float(track.y)
        arrow = new_marker()
        arrow.type = Marker.ARROW
        arrow.id = 2 * int(track.id)
        tail, head = Point(), Point()
        tail.x, tail.y, tail.z = x, y, float(height)
        head.x = x + float(track.vx) * arrow_seconds
        head.y = y + float(track.vy) * arrow_seconds
        head.z = float(height)
        arrow.points = [tail, head]
        arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.05, 0.12, 0.12  # shaft, head width, length
        text = new_marker()
        text.type = Marker.TEXT_VIEW_FACING
        text.id = 2 * int(track.id) + 1
        text.pose.position.x, text.pose.position.y = x, y
        text.pose.position.z = 2.0 * float(height)
        text.scale.z = 0.3  # letter height, metres
        text.text = str(int(track.id))
        for m in (arrow, text):
            m.pose.orientation.w = 1.0
            m.color.r, m.color.g, m.color.b, m.color.a = r, g, b, 1.0
    return out
