"""Small synthetic ROS recordings written with rosbags, for the I/O and ``evgrid run`` tests.

``write_recording(path, messages)`` writes ``(topic, msgtype, stamp, msg)`` tuples to a ROS1 bag
(``*.bag``), an MCAP file (``*.mcap``) or a ROS2 folder (no suffix). The ``*_msg`` builders make
messages of the right typestore. ``moving_robot_messages`` simulates a robot driving along a
corridor past a person who crosses it, with odometry and tf.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"


def typestore_for(path) -> object:
    if Path(path).suffix != ".bag":
        return get_typestore(Stores.ROS2_HUMBLE)
    from rosbags.typesys import get_types_from_msg

    ts = get_typestore(Stores.ROS1_NOETIC)  # it lacks tf2_msgs: register ROS1's definition
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    return ts


def _time(ts, stamp: float):
    sec = int(math.floor(stamp))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((stamp - sec) * 1e9)))


def header(ts, stamp: float, frame: str):
    cls = ts.types["std_msgs/msg/Header"]
    args = {"stamp": _time(ts, stamp), "frame_id": frame}
    if "seq" in cls.__dataclass_fields__:
        args["seq"] = 0
    return cls(**args)


def _quaternion(ts, yaw: float):
    return ts.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def scan_msg(ts, stamp, frame, ranges, *, angle_min, angle_increment, range_min=0.05,
             range_max=10.0):
    ranges = np.asarray(ranges, dtype=np.float32)
    return ts.types[LASER_SCAN](
        header=header(ts, stamp, frame), angle_min=float(angle_min),
        angle_max=float(angle_min + (len(ranges) - 1) * angle_increment),
        angle_increment=float(angle_increment), time_increment=0.0, scan_time=0.1,
        range_min=float(range_min), range_max=float(range_max), ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )


def odom_msg(ts, stamp, frame, child, x, y, yaw):
    t = ts.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=_quaternion(ts, yaw),
    )
    twist = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return t[ODOMETRY](
        header=header(ts, stamp, frame), child_frame_id=child,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def tf_msg(ts, transforms):
    """``transforms``: (stamp, parent, child, x, y, yaw) tuples."""
    t = ts.types
    items = []
    for stamp, parent, child, x, y, yaw in transforms:
        items.append(t["geometry_msgs/msg/TransformStamped"](
            header=header(ts, stamp, parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0),
                rotation=_quaternion(ts, yaw),
            ),
        ))
    return t[TF](transforms=items)


def cloud_msg(ts, stamp, frame, points):
    t = ts.types
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    field = t["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")]
    # a 4-byte pad per point checks that point_step, not 12, is used
    data = np.zeros((len(points), 4), dtype=np.float32)
    data[:, :3] = points
    return t[POINT_CLOUD2](
        header=header(ts, stamp, frame), height=1, width=len(points), fields=fields,
        is_bigendian=False, point_step=16, row_step=16 * len(points),
        data=data.view(np.uint8).reshape(-1), is_dense=True,
    )


def depth_msg(ts, stamp, frame, depth_mm):
    depth_mm = np.asarray(depth_mm, dtype="<u2")
    rows, cols = depth_mm.shape
    return ts.types[IMAGE](
        header=header(ts, stamp, frame), height=rows, width=cols, encoding="16UC1",
        is_bigendian=0, step=2 * cols, data=depth_mm.view(np.uint8).reshape(-1),
    )


def camera_info_msg(ts, stamp, frame, *, width, height, fx, fy, cx, cy):
    t = ts.types
    cls = t[CAMERA_INFO]
    k = np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], dtype=np.float64)
    names = cls.__dataclass_fields__
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    args = dict(header=header(ts, stamp, frame), height=height, width=width,
                distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
    if "k" in names:
        args.update(d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=np.zeros(12))
    else:
        args.update(D=np.zeros(5), K=k, R=np.eye(3).ravel(), P=np.zeros(12))
    return cls(**args)


def grid_msg(ts, stamp, frame, data, *, resolution, origin):
    t = ts.types
    data = np.asarray(data, dtype=np.int8)
    info = t["nav_msgs/msg/MapMetaData"](
        map_load_time=_time(ts, stamp), resolution=float(resolution), width=data.shape[1],
        height=data.shape[0],
        origin=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=origin[0], y=origin[1], z=0.0),
            orientation=_quaternion(ts, 0.0),
        ),
    )
    return t[OCCUPANCY_GRID](header=header(ts, stamp, frame), info=info, data=data.reshape(-1))


def write_recording(path, messages) -> Path:
    """Write ``(topic, msgtype, stamp, msg)`` tuples (messages from ``typestore_for(path)``)."""
    path = Path(path)
    ts = typestore_for(path)
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Writer

        writer, serialize = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        folder = path.with_suffix("") if path.suffix == ".mcap" else path
        plugin = StoragePlugin.MCAP if path.suffix == ".mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer(folder, version=8, storage_plugin=plugin), ts.serialize_cdr
    connections = {}
    with writer:
        for topic, msgtype, stamp, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(connections[topic], int(round(stamp * 1e9)), serialize(msg, msgtype))
    if path.suffix == ".mcap":
        shutil.move(folder / f"{folder.name}.mcap", path)
        shutil.rmtree(folder)
    return path


def corridor_ranges(pose, angles, *, half_width=1.5, person=None, person_radius=0.25,
                    max_range=10.0):
    """Exact ranges from a laser at ``pose`` in a corridor ``|y| <= half_width`` (infinite along
    x), with an optional round person at ``person = (x, y)``."""
    x, y, yaw = pose
    out = np.full(len(angles), np.inf)
    for i, a in enumerate(angles):
        dx, dy = math.cos(yaw + a), math.sin(yaw + a)
        best = np.inf
        if dy > 1e-9:
            best = (half_width - y) / dy
        elif dy < -1e-9:
            best = (-half_width - y) / dy
        if person is not None:
            px, py = person[0] - x, person[1] - y
            along = px * dx + py * dy
            miss = px * px + py * py - along * along
            if along > 0 and miss < person_radius**2:
                best = min(best, along - math.sqrt(person_radius**2 - miss))
        out[i] = best if best < max_range else np.inf
    return out


def moving_robot_messages(path, *, steps=40, rate=10.0, speed=0.5, extrinsic=(0.2, 0.0, 0.0)):
    """A robot drives along +x in a corridor at ``speed``; a person crosses it 3 m ahead.

    Odometry ``odom -> base_link`` at twice the scan rate, ``/tf`` with the same transform,
    ``/tf_static`` ``base_link -> laser`` = ``extrinsic``, and ``/scan`` from the laser frame.
    Returns the messages and the person's track ``(stamp, x, y)``.
    """
    ts = typestore_for(path)
    angles = np.linspace(-2.0, 2.0, 361)
    inc = float(angles[1] - angles[0])
    msgs, track = [], []
    t0 = 1000.0
    msgs.append(("/tf_static", TF, t0, tf_msg(ts, [(t0, "base_link", "laser", *extrinsic)])))
    for k in range(2 * steps + 2):
        t = t0 + k / (2 * rate)
        x = speed * (t - t0)
        msgs.append(("/odom", ODOMETRY, t, odom_msg(ts, t, "odom", "base_link", x, 0.0, 0.0)))
        msgs.append(("/tf", TF, t, tf_msg(ts, [(t, "odom", "base_link", x, 0.0, 0.0)])))
    ex, ey, eyaw = extrinsic
    for k in range(steps):
        t = t0 + 0.05 + k / rate
        x = speed * (t - t0)
        laser = (x + ex * math.cos(0.0) - ey * math.sin(0.0), ey, eyaw)
        person = (3.5, -1.2 + 0.8 * (t - t0))  # crosses the corridor at 0.8 m/s
        track.append((t, *person))
        ranges = corridor_ranges(laser, angles, person=person)
        msgs.append(("/scan", LASER_SCAN, t, scan_msg(ts, t, "laser", ranges,
                                                      angle_min=angles[0], angle_increment=inc)))
    msgs.sort(key=lambda m: m[2])
    return msgs, np.asarray(track)


def repeat_recording(source, path, *, topics, copies: int, limit: int | None = None,
                     chunk_bytes: int = 1 << 20) -> Path:
    """A longer recording: the first ``limit`` messages of each of ``topics`` in ``source`` (a
    ROS1 bag), ``copies`` times one after the other, header stamps and receive times shifted by
    the span of one copy plus one message interval. Written as a ROS1 bag at ``path`` in chunks
    of ``chunk_bytes`` (rosbags' default: 1 MiB; a reader holds one chunk at a time)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    path = Path(path)
    with AnyReader([Path(source)]) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        messages, counts = [], {}
        for conn, receive_ns, raw in reader.messages(connections=connections):
            if limit is not None and counts.get(conn.topic, 0) >= limit:
                continue
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            messages.append((conn, receive_ns, reader.deserialize(raw, conn.msgtype)))
        ts = reader.typestore
        first, last = messages[0][1], messages[-1][1]
        period = (last - first) + (last - first) // max(1, len(messages) - 1)
        writer = Writer(path)
        writer.chunk_threshold = chunk_bytes
        with writer:
            out = {}
            for copy in range(copies):
                shift = copy * period
                for conn, receive_ns, msg in messages:
                    if conn.topic not in out:
                        out[conn.topic] = writer.add_connection(conn.topic, conn.msgtype,
                                                                typestore=ts)
                    stamp = msg.header.stamp
                    ns = stamp.sec * 10**9 + stamp.nanosec + shift
                    stamp.sec, stamp.nanosec = ns // 10**9, ns % 10**9
                    writer.write(out[conn.topic], receive_ns + shift,
                                 ts.serialize_ros1(msg, conn.msgtype))
                    ns -= shift
                    stamp.sec, stamp.nanosec = ns // 10**9, ns % 10**9
    return path
