"""evgrid.ros: message conversion, the node's synchronisation and drops, and the live node on the
two-laser recording over real rclpy (loopback only), checked against ``evgrid run``.

DDS stays on this machine: every ROS test runs with ``evgrid.ros.localhost_environment()``
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a random ``ROS_DOMAIN_ID``, and the Fast DDS profile
``src/evgrid/ros/fastdds_localhost.xml`` that allows only 127.0.0.1). The tests that need rclpy
skip when it is not importable (``pip install -e ".[ros]"`` brings it).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ET
from collections import deque
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import REPO

pytestmark = pytest.mark.filterwarnings(  # lark (rosidl's parser) on Python 3.11
    "ignore:module 'sre_(parse|constants)' is deprecated:DeprecationWarning")

BAG = Path("obstacle_detector") / "scans_demo.bag"
# SOURCES.md, from the recording's launch/demo.launch (x y z yaw pitch roll):
# robot->front_scanner = 0.23565 -0.0005 0.06795 0 0 0; robot->rear_scanner = -0.23832 0.00542
# 0.09888 3.141592 0 0; map->robot = identity.
FRONT = "/front_scan=0.23565,-0.0005,0.0"
REAR = "/rear_scan=-0.23832,0.00542,3.141592"
PARAMS_FILE = REPO / "examples" / "ros" / "evgrid.params.yaml"
PROFILE = REPO / "src" / "evgrid" / "ros" / "fastdds_localhost.xml"
LIVE_SECONDS = 16.0  # recording seconds replayed at 1x (the 4x pass replays all 33 s)
LIVE_QUEUE = 50  # the live node's queue_size: 5 s of sets at 1x, 1.25 s at 4x
STALL_SECONDS = 0.4  # the live node's process is stopped this long in the 1x pass


# ---------------------------------------------------------------------------------------------
# without ROS
# ---------------------------------------------------------------------------------------------


def test_localhost_profile_allows_only_loopback():
    ns = {"d": "http://www.eprosima.com"}
    root = ET.parse(PROFILE).getroot()
    transports = root.findall(".//d:transport_descriptor", ns)
    assert [t.findtext("d:type", namespaces=ns) for t in transports] == ["UDPv4"]
    allowed = [a.text for a in root.findall(".//d:interfaceWhiteList/d:address", ns)]
    assert allowed == ["127.0.0.1"]
    participant = root.find(".//d:participant", ns)
    assert participant.get("is_default_profile") == "true"
    assert participant.findtext(".//d:useBuiltinTransports", namespaces=ns) == "false"
    peers = [a.text for a in participant.findall(".//d:initialPeersList//d:address", ns)]
    unicast = [a.text for a in participant.findall(".//d:metatrafficUnicastLocatorList//d:address",
                                                   ns)]
    assert peers == ["127.0.0.1"] and unicast == ["127.0.0.1"]
    assert participant.find(".//d:metatrafficMulticastLocatorList", ns) is None


def test_localhost_environment():
    from evgrid.ros import LOCALHOST_PROFILE, localhost_environment

    env = localhost_environment(
        base={"ROS_LOCALHOST_ONLY": "1", "FASTRTPS_DEFAULT_PROFILES_FILE": "x"}
    )
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 10 <= int(env["ROS_DOMAIN_ID"]) <= 99
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(LOCALHOST_PROFILE)
    assert LOCALHOST_PROFILE.is_file()
    assert "ROS_LOCALHOST_ONLY" not in env and "FASTRTPS_DEFAULT_PROFILES_FILE" not in env


def test_commands_without_the_ros_extra_fail_in_one_line(monkeypatch, capsys, shared_data):
    import evgrid.ros
    from evgrid.cli import main

    monkeypatch.setitem(sys.modules, "rclpy", None)  # `import rclpy` now raises ImportError
    assert main(["replay", str(shared_data / BAG)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ROS 2 is not available") and err.count("\n") == 1
    assert 'pip install "evgrid[ros]"' in err
    assert evgrid.ros.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ROS 2 is not available") and err.count("\n") == 1


def test_a_malformed_ros_domain_id_is_one_line(monkeypatch, capsys):
    pytest.importorskip("rclpy")
    from evgrid.ros.node import main

    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    assert main(["--localhost"]) == 2
    err = capsys.readouterr().err
    assert err == "error: ROS_DOMAIN_ID must be a whole number 0..101, got 'seven'\n"


def test_core_never_imports_rclpy():
    code = ("import sys, evgrid, evgrid.io, evgrid.pipeline, evgrid.cli, evgrid.ros; "
            "import evgrid.cli.run, evgrid.cli.replay; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'sensor_msgs', 'nav_msgs', 'rosidl_parser')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------------------------------
# with rclpy, in this process
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ros():
    """rclpy initialised in a private context, with DDS on the loopback interface only."""
    rclpy = pytest.importorskip("rclpy")
    from evgrid.ros import localhost_environment

    env = localhost_environment()
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        yield SimpleNamespace(rclpy=rclpy, context=context, env=env)
    finally:
        rclpy.shutdown(context=context)
        os.environ.clear()
        os.environ.update(saved)


def _scan_msg(stamp: float, frame: str = "laser", *, ranges=None, angle_increment=0.01):
    from sensor_msgs.msg import LaserScan

    from evgrid.ros.convert import seconds_to_time

    msg = LaserScan()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = frame
    msg.angle_min, msg.angle_increment = -0.5, angle_increment
    msg.angle_max = msg.angle_min + 99 * angle_increment
    msg.range_min, msg.range_max = 0.05, 4.0
    msg.ranges = [1.5] * 100 if ranges is None else list(ranges)
    return msg


def test_to_ros_copies_recording_messages(ros, shared_data):
    from rosbags.highlevel import AnyReader

    from evgrid.io.bag import convert_message
    from evgrid.ros.convert import msgtype_of, to_record, to_ros

    with AnyReader([shared_data / BAG]) as reader:
        conn, receive_ns, raw = next(iter(reader.messages()))
        source = reader.deserialize(raw, conn.msgtype)  # a ROS1 message (its Header has seq)
    msg = to_ros(source, conn.msgtype)
    assert msgtype_of(msg) == "sensor_msgs/msg/LaserScan"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (
        source.header.stamp.sec, source.header.stamp.nanosec)
    assert msg.header.frame_id == source.header.frame_id
    np.testing.assert_array_equal(np.asarray(msg.ranges), source.ranges)
    expected = convert_message(source, conn.msgtype, topic=conn.topic, receive_ns=receive_ns)
    record = to_record(msg, topic=conn.topic)
    assert (record.stamp, record.frame_id, record.angle_min, record.angle_increment) == (
        expected.stamp, expected.frame_id, expected.angle_min, expected.angle_increment)
    np.testing.assert_array_equal(record.ranges, expected.ranges)


def test_to_ros_nested_fixed_arrays_and_ros1_names(ros):
    from evgrid.errors import InputFormatError
    from evgrid.ros.convert import to_record, to_ros

    def point(x, y, z):
        return SimpleNamespace(x=x, y=y, z=z)

    half = math.sin(0.25), math.cos(0.25)  # a quaternion of yaw 0.5
    odom = SimpleNamespace(
        header=SimpleNamespace(seq=7, stamp=SimpleNamespace(sec=12, nanosec=500_000_000),
                               frame_id="odom"),
        child_frame_id="base_link",
        pose=SimpleNamespace(
            pose=SimpleNamespace(position=point(1.0, 2.0, 0.0),
                                 orientation=SimpleNamespace(x=0.0, y=0.0, z=half[0], w=half[1])),
            covariance=np.arange(36, dtype=np.float64)),
    )
    msg = to_ros(odom, "nav_msgs/msg/Odometry")
    assert msg.pose.covariance.tolist() == list(range(36))
    pose = to_record(msg)
    assert (pose.stamp, pose.x, pose.y, pose.frame_id, pose.child_frame_id) == (
        12.5, 1.0, 2.0, "odom", "base_link")
    assert pose.yaw == pytest.approx(0.5)
    camera = SimpleNamespace(width=4, height=3, K=np.arange(9.0), distortion_model="plumb_bob")
    info = to_ros(camera, "sensor_msgs/msg/CameraInfo")  # ROS1 upper-case K -> ROS2 k
    assert info.k.tolist() == list(range(9)) and info.width == 4
    odom.pose.covariance = np.zeros(35)
    with pytest.raises(InputFormatError, match="covariance"):
        to_ros(odom, "nav_msgs/msg/Odometry")
    with pytest.raises(InputFormatError, match="pip install ros-no-such-msgs"):
        to_ros(odom, "no_such_msgs/msg/Thing")


def test_grid_messages_and_markers(ros):
    from visualization_msgs.msg import Marker

    from evgrid.grid import GridGeometry
    from evgrid.io.bag_writer import flags_to_occupancy, state_to_occupancy
    from evgrid.objects import find_objects
    from evgrid.ros.convert import grid_messages, object_markers, time_to_seconds

    geometry = GridGeometry(0.5, (3, 4), (-1.0, 2.0), "map")
    state = np.array([[-1, 0, 1, 1], [0, 0, 1, -1], [1, 0, 0, 0]], dtype=np.int8)
    occupied = np.zeros((3, 4), bool)
    occupied[0, 2:4] = occupied[1, 2] = True
    free = np.zeros((3, 4), bool)
    free[2, 1] = True
    grids = grid_messages(7.25, geometry, state, occupied, free)
    expected = {
        "/evgrid/state": state_to_occupancy(state),
        "/evgrid/recently_occupied": flags_to_occupancy(occupied, state),
        "/evgrid/recently_free": flags_to_occupancy(free, state),
    }
    for topic, msg in grids.items():
        assert (msg.info.height, msg.info.width, msg.info.resolution) == (3, 4, 0.5)
        assert (msg.info.origin.position.x, msg.info.origin.position.y) == (-1.0, 2.0)
        assert msg.header.frame_id == "map" and time_to_seconds(msg.header.stamp) == 7.25
        np.testing.assert_array_equal(np.frombuffer(msg.data, np.int8).reshape(3, 4),
                                      expected[topic])
    # the state row 0 [-1, 0, 1, 1] reads -1, 0, 100, 100; the flag grid there -1, 0, 100, 100
    assert list(grids["/evgrid/state"].data[:4]) == [-1, 0, 100, 100]
    assert list(grids["/evgrid/recently_occupied"].data[:4]) == [-1, 0, 100, 100]
    objects = find_objects(occupied, free, geometry, min_cells=1)
    markers = object_markers(7.25, "map", objects, lifetime=0.5).markers
    assert markers[0].action == Marker.DELETEALL
    assert [m.text for m in markers[1:]] == ["recently_occupied 3", "recently_free 1"]
    # 3 cells of 0.25 m^2: a disc of 0.75 m^2 has diameter 2 sqrt(0.75 / pi) = 0.977 m
    assert markers[1].scale.x == pytest.approx(2 * math.sqrt(0.75 / math.pi))
    assert markers[2].scale.x == pytest.approx(0.5642, abs=1e-4)  # one cell: 2 sqrt(0.25 / pi)
    assert (markers[1].pose.position.x, markers[1].pose.position.y) == pytest.approx(
        (objects[0].x, objects[0].y))
    assert markers[1].lifetime.nanosec == 500_000_000


def _node(ros, **overrides):
    from rclpy.parameter import Parameter

    from evgrid.ros.node import EvgridNode

    values = {"sensors": ["/t_front=0.2,0,0", "/t_rear=-0.2,0,3.14159"], **overrides}
    params = [Parameter(k, value=v) for k, v in values.items()]
    return EvgridNode(node_name=f"evgrid_test_{time.monotonic_ns()}", context=ros.context,
                      parameter_overrides=params)


def test_node_publishes_tracks(ros):
    from types import SimpleNamespace

    from evgrid.grid import GridGeometry
    from evgrid.tracks import Track

    node = _node(ros)
    published = []
    node._track_pub = SimpleNamespace(publish=published.append)
    try:
        geometry = GridGeometry(0.5, (3, 4), (-1.0, 2.0), "map")
        empty = np.zeros((3, 4), bool)
        out = SimpleNamespace(stamp=3.5, geometry=geometry, state=np.zeros((3, 4), np.int8),
                              recently_occupied=empty, recently_free=empty, objects=[],
                              tracks=[Track(5, 0.0, 2.5, 1.0, 0.0, 4, 4, 0, True)])
        node._publish(out)
    finally:
        node.destroy_node()
    (array,) = published
    assert [(m.ns, m.id, m.text) for m in array.markers[1:]] == [
        ("evgrid_tracks", 10, ""), ("evgrid_tracks", 11, "5")]
    assert array.markers[1].points[1].x == 1.0  # the velocity arrow: 1 s at 1 m/s


def test_node_pairs_like_synchronise_and_skips_malformed(ros):
    from evgrid.pipeline import synchronise

    node = _node(ros, sync_timeout=5.0)
    sets = []
    node._enqueue = lambda members: sets.append(
        [None if m is None else round(m.stamp, 6) for m in members])
    try:
        front, rear = [0.0, 0.1, 0.2], [0.04, 0.23]  # synchronise's docstring example
        arrivals = sorted([(s, 0) for s in front] + [(s, 1) for s in rear])
        for stamp, index in arrivals:
            node._on_sensor(index, _scan_msg(stamp))
        node._on_sensor(1, _scan_msg(0.3))  # decides nothing new: 0.2 already paired
        node._on_sensor(0, _scan_msg(0.35, angle_increment=0.0))  # malformed: skipped
        pairs = synchronise([front, rear], tolerance=0.05)
        expected = [[front[i], rear[j] if j >= 0 else None] for i, j in pairs]
        assert sets == expected  # [[0.0, 0.04], [0.1, None], [0.2, 0.23]]
        assert node.stats.malformed == 1 and node.stats.unpaired == 1
        assert node.stats.received == {"/t_front": 3, "/t_rear": 3}
    finally:
        node.close()
        node.destroy_node()


def test_node_drops_old_sets_when_behind_and_resets_on_time_jumps(ros):
    node = _node(ros, queue_size=1)
    gate, started = threading.Event(), threading.Event()
    processed = []
    real_process = node.process

    def slow_process(members, poses, end_poses=None, **placing):
        started.set()
        gate.wait(10.0)
        processed.append(members[0].stamp)
        return real_process(members, poses, end_poses, **placing)

    node.process = slow_process
    try:
        for k in range(5):  # 0.0 is taken by the worker; 0.1..0.3 are each pushed out by the next
            node._on_sensor(0, _scan_msg(0.1 * k))
            node._on_sensor(1, _scan_msg(0.1 * k + 0.01))
            if k == 0:
                assert started.wait(10.0)
        gate.set()
        deadline = time.monotonic() + 10.0
        while node.stats.processed < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert processed == pytest.approx([0.0, 0.4])
        assert (node.stats.sets, node.stats.dropped, node.stats.processed) == (5, 3, 2)
        node._on_sensor(0, _scan_msg(0.05))  # back in time: a replay started over
        node._on_sensor(1, _scan_msg(0.06))
        while node.stats.processed < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert node.stats.resets == 1 and node.stats.failed == 0
        assert processed[-1] == pytest.approx(0.05)
    finally:
        gate.set()
        node.close()
        node.destroy_node()


def test_node_counts_lose_no_update_across_threads(ros):
    """The executor's callbacks and the worker thread both count (``malformed``, ``received``
    on one, ``resets``, ``published`` on the other) while ``evgrid/status`` reads every counter
    under the node's lock: each count goes through ``EvgridNode._count``, a read-modify-write
    under that lock. Here each read hands the interpreter to another thread before the write,
    so that an unlocked count loses most of the concurrent updates."""
    from evgrid.ros.node import NodeStats

    class YieldingDict(dict):
        def get(self, *args):
            value = super().get(*args)
            time.sleep(1e-4)  # between the read and the write of a keyed count
            return value

    class Yielding(NodeStats):
        def __getattribute__(self, name):
            value = super().__getattribute__(name)
            if name in ("malformed", "resets"):
                time.sleep(1e-4)  # between the read and the write of a count
            return value

    node = _node(ros)
    node.stats = Yielding(received=YieldingDict(node.stats.received),
                          no_pose_scans=dict(node.stats.no_pose_scans),
                          published=YieldingDict())
    threads, rounds = 6, 40
    start = threading.Barrier(threads + 1)
    statuses = []

    def count():
        start.wait()
        for _ in range(rounds):
            node._count("malformed")
            node._count("resets", 2)
            node._count("received", key="/t_front")
            node._count("published", key="/evgrid/state")

    try:
        workers = [threading.Thread(target=count) for _ in range(threads)]
        for thread in workers:
            thread.start()
        start.wait()
        while any(thread.is_alive() for thread in workers):
            with node._lock:  # what _publish_status takes, meanwhile
                statuses.append(json.dumps(node.stats.as_dict(), sort_keys=True))
            time.sleep(1e-3)
        for thread in workers:
            thread.join()
        n = threads * rounds
        assert (node.stats.malformed, node.stats.resets) == (n, 2 * n)
        assert node.stats.received == {"/t_front": n, "/t_rear": 0}
        assert node.stats.published == {"/evgrid/state": n}
        for text in statuses:  # every snapshot is one whole count at a time
            status = json.loads(text)
            assert status["resets"] % 2 == 0
    finally:
        node.close()
        node.destroy_node()


def test_node_writes_its_counters_under_its_lock():
    """Every write to ``self.stats.<counter>`` in the node (an assignment, an augmented one, a
    subscript's, a mutating call) lies inside ``with self._lock`` or ``with self._ready`` (the
    condition on the same lock); ``_count`` is the helper for the others."""
    import ast

    tree = ast.parse((REPO / "src" / "evgrid" / "ros" / "node.py").read_text())

    def on_stats(node) -> bool:  # self.stats.X, self.stats.X[...], self.stats.X.Y
        while isinstance(node, ast.Attribute | ast.Subscript):
            inner = node.value
            if (isinstance(inner, ast.Attribute) and inner.attr == "stats"
                    and isinstance(inner.value, ast.Name) and inner.value.id == "self"):
                return True
            node = inner
        return False

    def locks(item: ast.withitem) -> bool:
        e = item.context_expr
        return (isinstance(e, ast.Attribute) and e.attr in ("_lock", "_ready")
                and isinstance(e.value, ast.Name) and e.value.id == "self")

    unlocked, writes = [], 0

    def visit(node, locked: bool) -> None:
        nonlocal writes
        if isinstance(node, ast.With) and any(locks(i) for i in node.items):
            locked = True
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, ast.AugAssign | ast.Delete):
            targets = [node.target] if isinstance(node, ast.AugAssign) else node.targets
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            targets = [node.func.value] if node.func.attr in (
                "append", "extend", "pop", "clear", "update", "setdefault") else []
        for target in targets:
            if on_stats(target):
                writes += 1
                if not locked:
                    unlocked.append(node.lineno)
        for child in ast.iter_child_nodes(node):
            visit(child, locked)

    visit(tree, False)
    assert writes >= 8 and unlocked == [], f"unlocked counter writes at lines {unlocked}"


def _capture_sets(node):
    sets = []
    node._enqueue = lambda members: sets.append((members, node._poses(members)))
    return sets


def test_node_poses_from_tf_records(ros):
    from evgrid.transforms import Transform2D

    node = _node(ros, sensors=["/t_scan"], robot_frame="base_link")
    sets = _capture_sets(node)
    try:
        node.add_transforms([
            Transform2D(0.0, "map", "base_link", 0.0, 0.0, 0.0),
            Transform2D(1.0, "map", "base_link", 1.0, 0.0, math.pi / 2),
            Transform2D(0.0, "base_link", "laser", 0.5, 0.0, 0.0, static=True),
        ])
        node._on_sensor(0, _scan_msg(0.5, frame="laser"))
        (members, poses), = sets
        # at 0.5 s the robot is at (0.5, 0) with yaw pi/4; the laser 0.5 m ahead of it
        r = 0.5 / math.sqrt(2)
        assert poses[0] == pytest.approx((0.5 + r, r, math.pi / 4))
        assert node.fixed_frame("laser") == "map"  # the tf tree's root
    finally:
        node.close()
        node.destroy_node()


def test_node_poses_from_odometry_and_extrinsics(ros):
    from nav_msgs.msg import Odometry

    from evgrid.ros.convert import seconds_to_time

    node = _node(ros, odom_topic="/t_odom")
    sets = _capture_sets(node)
    try:
        for stamp, x in ((0.0, 0.0), (1.0, 2.0)):
            odom = Odometry()
            odom.header.stamp = seconds_to_time(stamp)
            odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
            odom.pose.pose.position.x = x
            odom.pose.pose.orientation.w = 1.0
            node._on_odom(odom)
        node._on_sensor(0, _scan_msg(0.25))
        node._on_sensor(1, _scan_msg(0.26))
        (members, poses), = sets
        # each scan at its own stamp: the robot's x is 2 m/s * 0.25 s = 0.5 for the front scan
        # (+0.2 m ahead) and 2 * 0.26 = 0.52 for the rear one (0.2 m behind, turned by pi)
        assert poses[0] == pytest.approx((0.7, 0.0, 0.0))
        assert poses[1] == pytest.approx((0.32, 0.0, 3.14159))
        assert node.fixed_frame() == "odom"
    finally:
        node.close()
        node.destroy_node()


def test_node_pose_buffers_hold_the_cache_not_the_run(ros):
    """issue 12: a node that runs for long keeps cache_duration seconds (default 10, as tf2's
    buffer) of odometry and of each /tf edge, not everything it received: 30 s of 1 kHz
    odometry and of three 100 Hz /tf edges leave 10 s of each (main kept 2000 odometry
    messages, 2 s at 1 kHz, and 20000 /tf records)."""
    from nav_msgs.msg import Odometry

    from evgrid.errors import PoseUnavailableError
    from evgrid.ros.convert import seconds_to_time
    from evgrid.transforms import Transform2D

    node = _node(ros, sensors=["/t_scan"], odom_topic="/t_odom")
    try:
        assert node.cache_duration == 10.0
        most = {"odometry": 0, "tf": 0, "tf_records": 0}
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
        odom.pose.pose.orientation.w = 1.0
        node.add_transforms([Transform2D(0.0, "base_link", "laser", 0.2, 0.0, 0.0, static=True)])
        for k in range(30_000):
            t = k * 0.001
            odom.header.stamp = seconds_to_time(t)
            odom.pose.pose.position.x = 0.5 * t
            node._on_odom(odom)
            if k % 10 == 0:
                node.add_transforms([Transform2D(t, "odom", "base_link", 0.5 * t, 0.0, 0.0),
                                     Transform2D(t, "map", "odom", 0.0, 0.0, 0.0),
                                     Transform2D(t, "base_link", "wheel", 0.0, 0.1 * t, 0.0)])
            if k % 1000 == 0:
                most = {name: max(most[name], n) for name, n in node.buffered.items()}
        assert most["odometry"] <= 10_001 and most["tf_records"] <= 3 * 1001 + 3
        assert most["tf"] <= 3 * 1001 + 3  # (two kept before the cache's start, per edge)
        assert node.buffered["odometry"] >= 10_000  # the last 10 s are all there
        spec = node.specs[0]
        source = node._pose_source(["laser"])
        # 9 s back still has a pose (main: 2 s of 1 kHz odometry); 12 s back no longer
        assert source.sensor_pose(spec, "laser", 29.999 - 9.0)[0] == pytest.approx(
            0.5 * (29.999 - 9.0) + 0.2)
        with pytest.raises(PoseUnavailableError, match="outside the poses. time span"):
            source.sensor_pose(spec, "laser", 29.999 - 12.0)
    finally:
        node.close()
        node.destroy_node()


def test_node_worker_never_reads_the_pose_buffers_the_callbacks_change(ros):
    """The worker thread placed a set's pipeline (its fixed frame, laser odometry or not) by
    reading the odometry deque and the tf buffer while the executor's callbacks changed them
    (main: ``np.asarray(self._odom)`` in ``_pose_source``, from ``process`` ->
    ``fixed_frame`` on the first set and after each reset). Here the odometry buffer lets one
    odometry message in between the worker's reads, deterministically: on main the deque
    changed under the worker's iteration and the set failed ("deque mutated during
    iteration"). The worker now gets what it needs with the set, decided on the executor
    thread when the set was placed, and touches no pose buffer."""
    from nav_msgs.msg import Odometry

    from evgrid.ros.convert import seconds_to_time

    def odometry(stamp):
        msg = Odometry()
        msg.header.stamp = seconds_to_time(stamp)
        msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
        msg.pose.pose.position.x = 0.5 * stamp
        msg.pose.pose.orientation.w = 1.0
        return msg

    executor = threading.current_thread()
    paused, resumed = threading.Event(), threading.Event()
    readers: list[str] = []

    class Interleaving(deque):
        """Lets the executor add a message after the first item another thread reads."""

        def __iter__(self):
            inner = super().__iter__()
            if threading.current_thread() is executor:
                yield from inner
                return
            readers.append(threading.current_thread().name)
            yield next(inner)
            paused.set()
            resumed.wait(10.0)
            yield from inner

    node = _node(ros, odom_topic="/t_odom")
    try:
        for k in range(11):
            node._on_odom(odometry(0.1 * k))
        node._odom = Interleaving(node._odom)
        node._on_sensor(0, _scan_msg(0.25))
        node._on_sensor(1, _scan_msg(0.26))  # the set is complete: the worker takes it
        deadline = time.monotonic() + 20.0
        while (not paused.is_set() and node.stats.processed + node.stats.failed < 1
               and time.monotonic() < deadline):
            time.sleep(0.01)
        if paused.is_set():  # the worker is inside its read: a message comes, as at 100 Hz
            node._on_odom(odometry(1.1))
            resumed.set()
        while node.stats.processed + node.stats.failed < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert readers == [] and node.stats.failed == 0 and node.stats.processed == 1
        assert node._pipeline.params.fixed_frame == "odom"
    finally:
        resumed.set()
        node.close()
        node.destroy_node()


def test_node_refuses_unplaced_sensors(ros):
    from evgrid.errors import ParameterError

    with pytest.raises(ParameterError, match="no extrinsic"):
        _node(ros, sensors=["/a", "/b"], use_tf=False)
    with pytest.raises(ParameterError, match="sensor_types"):
        _node(ros, sensor_types=["LaserScan", "Sonar"])


# ---------------------------------------------------------------------------------------------
# the live node on the two-laser recording
# ---------------------------------------------------------------------------------------------


class _Listener:
    """Subscribes to the node's outputs and keeps them with their receive times."""

    def __init__(self, ros):
        from nav_msgs.msg import OccupancyGrid
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        from evgrid.ros.convert import time_to_seconds

        self.node = ros.rclpy.create_node("evgrid_test_listener", context=ros.context)
        self.grids: dict[str, list] = {t: [] for t in (
            "/evgrid/state", "/evgrid/recently_occupied", "/evgrid/recently_free")}
        self.markers: list = []
        self.tracks: list = []
        self.status: list = []
        self.sent: list = []
        # Reliable and volatile, as a plain subscriber; deep enough that this process's executor
        # falling behind loses nothing. No transport setting: Fast DDS's default socket buffers
        # (the loopback profile sets none).
        qos = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)

        def on_grid(topic):
            def callback(msg):
                now = time.monotonic()
                data = np.frombuffer(msg.data, np.int8).reshape(msg.info.height, msg.info.width)
                self.grids[topic].append((round(time_to_seconds(msg.header.stamp), 6), now,
                                          data.copy(), msg.info))
            return callback

        self.subs = [self.node.create_subscription(OccupancyGrid, t, on_grid(t), qos)
                     for t in self.grids]
        self.subs.append(self.node.create_subscription(
            MarkerArray, "/evgrid/objects",
            lambda m: self.markers.append(
                (round(time_to_seconds(m.markers[0].header.stamp), 6),
                 [(m_.text, m_.pose.position.x, m_.pose.position.y) for m_ in m.markers[1:]])),
            qos))
        self.subs.append(self.node.create_subscription(
            MarkerArray, "/evgrid/tracks",
            lambda m: self.tracks.append(round(time_to_seconds(m.markers[0].header.stamp), 6)),
            qos))
        self.subs.append(self.node.create_subscription(
            String, "/evgrid/status", lambda m: self.status.append(json.loads(m.data)), qos))
        self.executor = SingleThreadedExecutor(context=ros.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_publish(self, topic, msg, sent):
        from evgrid.ros.convert import time_to_seconds

        self.sent.append((topic, round(time_to_seconds(msg.header.stamp), 6), sent))

    def connected(self) -> bool:
        return all(s.get_publisher_count() > 0 for s in self.subs)

    def reset(self):
        for v in self.grids.values():
            v.clear()
        self.markers.clear()
        self.tracks.clear()
        self.sent.clear()

    def stamps(self) -> dict[str, list]:
        """The stamps received per output topic (each step's message once on each)."""
        out = {t: [stamp for stamp, *_ in v] for t, v in self.grids.items()}
        out["/evgrid/objects"] = [stamp for stamp, _ in self.markers]
        out["/evgrid/tracks"] = list(self.tracks)
        return out

    def wait_settled(self, before: dict, sent: dict[str, int], *, timeout: float = 120.0,
                     lost_after: float = 5.0) -> dict:
        """Wait until the node is done with what the player sent and this listener has every
        message the node published since ``before`` (a status), by the node's own counters;
        return the status that says so (the newest one at ``timeout``).

        Done: a status in which every sensor scan sent was received (or, for scans that never
        came, nothing changed for ``lost_after`` s: best-effort delivery may lose some), each
        clock scan received became a set or a counted ``no_pose``, each set was processed,
        dropped or failed (none waits in the queue), and this listener holds exactly the
        number of messages published on each output topic. The node sends a status after each
        set and every second."""
        def delta(status, key):
            return status[key] - before[key]

        deadline = time.monotonic() + timeout
        seen, since = None, time.monotonic()
        while True:
            status = self.status[-1]
            counts = {**{t: len(v) for t, v in self.grids.items()},
                      "/evgrid/objects": len(self.markers), "/evgrid/tracks": len(self.tracks)}
            received = {t: n - before["received"][t] for t, n in status["received"].items()}
            published = {t: n - before["published"].get(t, 0)
                         for t, n in status["published"].items()}
            clock = next(iter(received))  # the first sensor is the clock
            idle = (delta(status, "sets") == delta(status, "processed") + delta(status, "dropped")
                    + delta(status, "failed")
                    and received[clock] == delta(status, "sets") + delta(status, "no_pose"))
            delivered = published == counts
            everything = all(received[t] >= sent.get(t, 0) for t in received)
            now = time.monotonic()
            if (status, counts) != seen:
                seen, since = (status, counts), now
            if idle and delivered and (everything or now - since >= lost_after):
                return status
            if now >= deadline:
                return status
            time.sleep(0.05)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def _latencies(listener, tolerance=0.05):
    """Per output: receive time of /evgrid/state minus the send time of its clock (front) scan,
    and minus the send time of the later of the pair (when the set was complete)."""
    from evgrid.pipeline import synchronise

    sent = {(t, s): when for t, s, when in listener.sent}
    front = sorted({s for t, s, _ in listener.sent if t == "/front_scan"})
    rear = sorted({s for t, s, _ in listener.sent if t == "/rear_scan"})
    partner = {}
    for i, j in synchronise([front, rear], tolerance=tolerance):
        partner[front[i]] = rear[j] if j >= 0 else None
    from_clock, from_complete = [], []
    for stamp, received, _, _ in listener.grids["/evgrid/state"]:
        if ("/front_scan", stamp) not in sent:
            continue
        t_front = sent[("/front_scan", stamp)]
        t_rear = sent.get(("/rear_scan", partner.get(stamp)), t_front)
        from_clock.append(received - t_front)
        from_complete.append(received - max(t_front, t_rear))
    return np.asarray(from_clock) * 1e3, np.asarray(from_complete) * 1e3


def _run_reference(shared_data, out: Path) -> dict:
    """``evgrid run`` on the first LIVE_SECONDS of the recording: its bag and objects.csv."""
    import csv

    from evgrid.cli import main
    from evgrid.io.bag import Recording

    code = main(["run", str(shared_data / BAG), "--sensor", FRONT, "--sensor", REAR,
                 "--duration", str(LIVE_SECONDS), "--out", str(out), "--gif-frames", "2"])
    assert code == 0
    grids: dict[str, dict] = {}
    with Recording(out / "evgrid.bag") as rec:
        for topic in ("/evgrid/state", "/evgrid/recently_occupied", "/evgrid/recently_free"):
            grids[topic] = {round(r.stamp, 6): r for r in rec.read(topic)}
    objects: dict[float, list] = {}
    state_stamps = np.array(sorted(grids["/evgrid/state"]))
    with open(out / "objects.csv", newline="") as handle:
        for row in csv.DictReader(handle):  # objects.csv has the stamps to 1 ns, as text
            key = state_stamps[np.argmin(np.abs(state_stamps - float(row["stamp"])))]
            objects.setdefault(float(key), []).append(
                (f"{row['kind']} {row['cells']}", float(row["x"]), float(row["y"])))
    return {"grids": grids, "objects": objects}


def _compare(listener, reference, *, until: float = math.inf) -> tuple[int, list]:
    """Compare the node's outputs stamped before ``until`` with the reference's on the same stamp.

    Returns how many steps were compared and the (topic, stamp) of those that differ. Stamps
    match within 1 us: evgrid keeps stamps as float seconds, whose resolution near 1.48e9 s is
    0.24 us, and the node publishes its input's exact header stamp."""
    ref_stamps = np.array(sorted(reference["grids"]["/evgrid/state"]))

    def match(stamp):
        i = int(np.argmin(np.abs(ref_stamps - stamp)))
        return float(ref_stamps[i]) if abs(ref_stamps[i] - stamp) < 1e-6 else None

    compared, differ = 0, []
    for topic, received in listener.grids.items():
        for stamp, _, data, info in received:
            key = match(stamp)
            if key is None or stamp >= until:
                continue
            ref = reference["grids"][topic][key]
            same = ((info.height, info.width) == ref.geometry.shape
                    and info.resolution == pytest.approx(ref.geometry.resolution)
                    and (info.origin.position.x, info.origin.position.y)
                    == pytest.approx(ref.geometry.origin)
                    and np.array_equal(data, ref.data))
            if not same:
                differ.append((topic, stamp, int((data != ref.data).sum())))
            compared += topic == "/evgrid/state"
    for stamp, objects in listener.markers:
        key = match(stamp)
        if key is None or stamp >= until:
            continue
        expected = sorted(reference["objects"].get(key, []))
        got = sorted((text, round(x, 4), round(y, 4)) for text, x, y in objects)
        if [g[0] for g in got] != [e[0] for e in expected] or not np.allclose(
                np.reshape([g[1:] for g in got], (-1, 2)),
                np.reshape([e[1:] for e in expected], (-1, 2)), atol=1e-3):
            differ.append(("/evgrid/objects", stamp, got, expected))
    return compared, differ


def _first_missing(listener) -> float:
    """The stamp of the first clock scan sent whose step never came out (a dropped set)."""
    out = {stamp for stamp, *_ in listener.grids["/evgrid/state"]}
    missing = [s for t, s, _ in listener.sent if t == "/front_scan" and s not in out]
    return min(missing) if missing else math.inf


def _stall(pid: int, seconds: float) -> None:
    """Stop a process for ``seconds`` (SIGSTOP, then SIGCONT), as a loaded machine's scheduler
    may leave it without a CPU."""
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


@pytest.mark.realdata
@pytest.mark.slow
def test_live_node_on_the_two_laser_recording(ros, shared_data, tmp_path):
    from evgrid.ros.replay import BagPlayer

    log = tmp_path / "node.err"
    with open(log, "w") as err:  # the node starts (a few seconds) while evgrid run runs
        # queue_size: sets that may wait for the worker (the example's 1 drops a set whenever
        # the node's process is descheduled for about a scan period, as on a loaded machine)
        proc = subprocess.Popen(
            [sys.executable, "-m", "evgrid.ros", "--ros-args", "--params-file", str(PARAMS_FILE),
             "-p", f"queue_size:={LIVE_QUEUE}"],
            env=ros.env, stdout=subprocess.PIPE, stderr=err, text=True,
        )
    try:
        reference = _run_reference(shared_data, tmp_path / "run")
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    n_reference = len(reference["grids"]["/evgrid/state"])
    listener = _Listener(ros)
    player_node = ros.rclpy.create_node("evgrid_test_player", context=ros.context)
    results = {}
    try:
        first = BagPlayer(player_node, shared_data / BAG, duration=LIVE_SECONDS, rate=1.0)
        assert first.wait_for_subscribers(60.0), log.read_text()
        # both ways: this listener's readers see the node's writers, and a status came through
        # (the node sends one a second)
        deadline = time.monotonic() + 60.0
        while not (listener.connected() and listener.status) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert listener.connected() and listener.status, log.read_text()
        for name, player in (("1x", first),
                             ("4x", BagPlayer(player_node, shared_data / BAG, rate=4.0))):
            listener.reset()
            before = listener.status[-1]  # the node is idle: the previous pass has settled
            # 5 s into the 1x pass: what a loaded machine does now and then, here on purpose
            stall = (threading.Timer(5.0, _stall, args=(proc.pid, STALL_SECONDS))
                     if name == "1x" else None)
            if stall is not None:
                stall.start()
            stats = player.play(on_publish=listener.on_publish)
            if stall is not None:
                stall.join()
            n_front = stats.published["/front_scan"]
            status = listener.wait_settled(before, stats.published)
            from_clock, from_complete = _latencies(listener)
            dropped = status["dropped"] - before["dropped"]
            sets = status["sets"] - before["sets"]
            stamps = listener.stamps()
            published = {t: n - before["published"].get(t, 0)
                         for t, n in status["published"].items()}
            results[name] = {
                "front_scans": n_front, "outputs": len(listener.grids["/evgrid/state"]),
                "markers": len(listener.markers), "dropped": dropped, "sets": sets,
                "received_per_topic": {t: len(v) for t, v in stamps.items()},
                "published_per_topic": published,
                "steps_missing_on_a_topic": len(set().union(*map(set, stamps.values()))
                                                - set.intersection(*map(set, stamps.values()))),
                "duplicates": sum(len(v) - len(set(v)) for v in stamps.values()),
                "latency_ms_from_clock_scan": np.percentile(from_clock, [50, 95, 100]).round(1),
                "latency_ms_from_complete_set": np.percentile(from_complete, [50, 95, 100])
                .round(1),
                "node_latency_ms": status["latency_ms"], "player_max_lag_ms":
                round(1e3 * stats.max_lag, 1),
            }
            until = _first_missing(listener)
            results[name]["compared"], results[name]["differ"] = _compare(
                listener, reference, until=until)
            results[name]["first_missing"] = until
        print(json.dumps({k: {kk: (vv.tolist() if isinstance(vv, np.ndarray) else vv)
                               for kk, vv in v.items()} for k, v in results.items()}, indent=1))
    finally:
        player_node.destroy_node()
        listener.close()
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    summary = json.loads(out.strip().splitlines()[-1])["evgrid_ros"]
    print("node:", summary)
    for name in ("1x", "4x"):  # every step's message arrived on every one of the five topics
        result = results[name]
        assert set(result["published_per_topic"]) == set(result["received_per_topic"]), name
        assert result["received_per_topic"] == result["published_per_topic"], name
        assert len(set(result["received_per_topic"].values())) == 1, name
        assert result["steps_missing_on_a_topic"] == 0 and result["duplicates"] == 0, name
    one = results["1x"]
    # At the recording's rate the node keeps up: every front scan gives one step, none dropped
    # (the sets that complete while its process is stopped for STALL_SECONDS wait in its queue;
    # with the example's queue_size 1 two were dropped), and each step equals evgrid run's on
    # the same stamps (grids cell for cell, objects).
    assert one["dropped"] == 0
    assert one["outputs"] == one["front_scans"] == one["markers"]
    assert one["differ"] == []
    assert one["compared"] >= n_reference - 2  # the replay window and --duration may differ by
    # a scan at the end
    # Latency is printed above and measured, not asserted: timing belongs to benchmarks on a
    # quiet machine, and this one may be shared (README: "On a robot (ROS 2)").
    four = results["4x"]
    # At 4x every set is either published or counted as dropped, none is left in the queue: the
    # outputs plus the drops are the sets of that pass. The scans come with the sensor-data QoS
    # (best effort, as from a sensor), so on a loaded machine a few may not reach the node.
    assert four["outputs"] + four["dropped"] == four["sets"] <= four["front_scans"]
    # Up to the first dropped set (if any) the steps equal evgrid run's too.
    assert four["differ"] == []
    if four["dropped"] == 0:
        assert four["compared"] >= n_reference - 2
    assert summary["malformed"] == 0 and summary["failed"] == 0 and summary["resets"] == 1


def test_example_files_match_the_node():
    yaml = pytest.importorskip("yaml")  # PyYAML comes with the ros extra
    from evgrid.ros.parameters import parameter_table
    from evgrid.streams import parse_sensor

    params = yaml.safe_load(PARAMS_FILE.read_text())["evgrid"]["ros__parameters"]
    names = set(params)
    # the parameter names are the node's (its table needs no rclpy)
    table = parameter_table()
    assert names <= set(table), names - set(table)
    assert all(type(params[n]) is type(table[n][0]) for n in names), names
    # the example keeps the node's queue_size, the one README "On a robot (ROS 2)" explains (1)
    assert params["queue_size"] == table["queue_size"][0] == 1
    specs = [parse_sensor(s) for s in params["sensors"]]
    assert [s.extrinsic for s in specs] == [parse_sensor(FRONT).extrinsic,
                                            parse_sensor(REAR).extrinsic]
    rviz = yaml.safe_load((REPO / "examples" / "ros" / "evgrid.rviz").read_text())
    topics = {d["Topic"]["Value"] for d in rviz["Visualization Manager"]["Displays"]
              if d.get("Enabled") and "Topic" in d}
    assert topics == {"/evgrid/state", "/evgrid/recently_occupied", "/evgrid/recently_free",
                      "/evgrid/objects", "/evgrid/tracks"}
    assert rviz["Visualization Manager"]["Global Options"]["Fixed Frame"] == params["fixed_frame"]


def test_node_scan_matching_is_evgrid_runs(ros):
    """scan_matching: the node corrects each set's poses as evgrid run's scan_match does (here
    laser odometry: no odometry, no tf), and reports it in evgrid/status."""
    import dataclasses

    from test_registration import _walk, cast_scan, corridor

    from evgrid.ros.node import _Input
    from evgrid.streams import scan_match
    from evgrid.transforms import compose

    node = _node(ros, sensors=["/t_scan=0.3,0.1,0.2"], use_tf=False, scan_matching=True)
    try:
        walls = corridor(length=20.0)
        truth, _ = _walk(n=12)
        scans = [dataclasses.replace(cast_scan(walls, compose(t, (0.3, 0.1, 0.2))),
                                     stamp=0.1 * k, frame_id="laser")
                 for k, t in enumerate(truth)]
        placed = []
        for scan in scans:
            members = [_Input(record=scan, stamp=scan.stamp, arrival=time.monotonic())]
            out = node.process(members, node._poses(members))
            placed.append(out.sensor_poses[0])
        expected, _, summary = scan_match([scans],
                                          [np.array([[0.3, 0.1, 0.2]] * len(scans))],
                                          np.arange(len(scans))[:, None], laser_odometry=True)
        assert np.array_equal(np.array(placed), expected[0])
        status = json.loads(json.dumps(node.stats.as_dict()))
        assert status["scan_matching"] == summary
        assert summary["mode"] == "laser odometry" and summary["matched"] == len(scans) - 1
        assert summary["path_length_m"] == pytest.approx(11 * 0.13, rel=0.05)
    finally:
        node.close()
        node.destroy_node()


def test_node_scan_matching_by_default_with_odometry_and_not_without(ros):
    """scan_matching not set (the default): the node refines odometry poses by scan matching, as
    evgrid run does by default with --odom, and leaves a static robot's alone; false turns it
    off; true with no odometry and no tf is laser odometry."""
    import dataclasses

    from nav_msgs.msg import Odometry
    from test_registration import _walk, cast_scan, corridor

    from evgrid.ros.convert import seconds_to_time
    from evgrid.ros.node import _Input
    from evgrid.streams import scan_match

    walls = corridor(length=20.0)
    truth, odom = _walk(n=8)
    scans = [dataclasses.replace(cast_scan(walls, t), stamp=0.1 * k, frame_id="laser")
             for k, t in enumerate(truth)]
    modes = {}
    for name, overrides in (("default", {"odom_topic": "/t_odom"}),
                            ("off", {"odom_topic": "/t_odom", "scan_matching": False}),
                            ("static", {}), ("laser odometry", {"scan_matching": True})):
        node = _node(ros, sensors=["/t_scan=0,0,0"], use_tf=False, **overrides)
        try:
            for k, pose in enumerate(odom):
                msg = Odometry()
                msg.header.stamp = seconds_to_time(0.1 * k)
                msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
                msg.pose.pose.position.x, msg.pose.pose.position.y = pose[0], pose[1]
                msg.pose.pose.orientation.z = math.sin(pose[2] / 2)
                msg.pose.pose.orientation.w = math.cos(pose[2] / 2)
                node._on_odom(msg)
            placed = []
            for scan in scans:
                members = [_Input(record=scan, stamp=scan.stamp, arrival=time.monotonic())]
                placed.append(node.process(members, node._poses(members)).sensor_poses[0])
            summary = node.stats.as_dict()["scan_matching"]
            modes[name] = None if summary is None else summary["mode"]
            if name == "default":
                given = [np.array(node._poses([_Input(record=s, stamp=s.stamp, arrival=0.0)])[0])
                         for s in scans]
                expected, _, _ = scan_match([scans], [np.array(given)],
                                            np.arange(len(scans))[:, None], laser_odometry=False)
                assert np.array_equal(np.array(placed), expected[0])
                assert not np.array_equal(np.array(placed), np.array(given))
        finally:
            node.close()
            node.destroy_node()
    assert modes == {"default": "refined odometry", "off": None, "static": None,
                     "laser odometry": "laser odometry"}


def test_node_switches_to_tf_and_scan_matching_when_tf_starts_late(ros):
    """tf starts after the first scans (a robot whose tf comes up late): the first sets are a
    static robot's (fixed frame "map", no scan matching by default); once tf places the scans
    the node starts over in tf's frame and matches them as evgrid run does (main decided at
    the first set: the later sets stayed static, in "map", unmatched). Through the worker:
    each set goes with its placing, decided on the executor thread."""
    import dataclasses

    from test_registration import _walk, cast_scan, corridor

    from evgrid.ros.node import _Input
    from evgrid.streams import scan_match
    from evgrid.transforms import Transform2D

    walls = corridor(length=20.0)
    truth, odom = _walk(n=8)
    before = 3  # scans before tf, the robot standing; then it drives, placed by tf
    scans = [dataclasses.replace(cast_scan(walls, truth[0]), stamp=0.1 * k, frame_id="laser")
             for k in range(before)]
    scans += [dataclasses.replace(cast_scan(walls, t), stamp=0.1 * (before + k),
                                  frame_id="laser") for k, t in enumerate(truth)]
    node = _node(ros, sensors=["/t_scan"], robot_frame="base_link")
    outs: list = []
    node._publish = lambda out, header_stamp=None: outs.append(out)

    def through_the_worker(scan):
        node._enqueue([_Input(record=scan, stamp=scan.stamp, arrival=time.monotonic())])
        deadline = time.monotonic() + 20.0
        while (node.stats.processed + node.stats.failed < node.stats.sets
               and time.monotonic() < deadline):
            time.sleep(0.01)

    try:
        for scan in scans[:before]:
            through_the_worker(scan)
        assert node.stats.processed == before and node.stats.scan_matching is None
        assert node._pipeline.params.fixed_frame == "map"
        node.add_transforms(
            [Transform2D(0.0, "base_link", "laser", 0.0, 0.0, 0.0, static=True)]
            + [Transform2D(0.1 * (before + k), "odom", "base_link", *pose)
               for k, pose in enumerate(odom)])
        for scan in scans[before:]:
            through_the_worker(scan)
        status = json.loads(json.dumps(node.stats.as_dict()))
        assert status["failed"] == 0 and status["processed"] == len(scans)
        assert status["scan_matching"] is not None  # main: None, the later sets unmatched
        assert status["scan_matching"]["mode"] == "refined odometry"
        assert node._pipeline.params.fixed_frame == "odom"  # main: "map"
        assert status["pose_source_changes"] == 1 and status["resets"] == 0
        # the later sets are matched from a fresh start, as evgrid run matches tf's poses
        later = scans[before:]
        given = [node._poses([_Input(record=s, stamp=s.stamp, arrival=0.0)])[0] for s in later]
        expected, _, summary = scan_match([later], [np.array(given)],
                                          np.arange(len(later))[:, None], laser_odometry=False)
        placed = np.array([out.sensor_poses[0] for out in outs[before:]])
        assert np.array_equal(placed, expected[0])
        assert status["scan_matching"] == summary and summary["matched"] == len(later) - 1
        assert [out.geometry.frame_id for out in outs] == ["map"] * before + ["odom"] * len(later)
    finally:
        node.close()
        node.destroy_node()


def test_node_measures_the_odometry_lag(ros):
    """The laser turns back and forth; the odometry stamps each pose 0.15 s late (as on the
    shared moving recording). The node reports the lag evgrid run measures."""
    from nav_msgs.msg import Odometry
    from rosbag_factory import corridor_ranges

    from evgrid.ros.convert import seconds_to_time

    node = _node(ros, sensors=["/t_scan"], odom_topic="/t_odom", use_tf=False)
    node._enqueue = lambda members: None  # poses and processing are not what this test checks
    try:
        angles = -0.5 + 0.01 * np.arange(100)
        for k in range(500):
            t = k * 0.02
            odom = Odometry()
            odom.header.stamp = seconds_to_time(t + 0.15)
            odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
            yaw = 0.6 * math.sin(1.3 * t)
            odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = (math.sin(yaw / 2),
                                                                          math.cos(yaw / 2))
            node._on_odom(odom)
        for k in range(110):
            t = k / 12.0
            ranges = corridor_ranges((0.0, 0.2, 0.6 * math.sin(1.3 * t)), angles, half_width=1.0,
                                     max_range=4.0)
            node._on_sensor(0, _scan_msg(t, ranges=np.minimum(ranges, 3.9)))
        found = node.estimate_lag()
        assert found is not None and found["lag"] == pytest.approx(0.15, abs=0.03)
        assert node.stats.as_dict()["odometry_lag"] == found
    finally:
        node.close()
        node.destroy_node()
