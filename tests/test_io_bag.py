"""evgrid.io.bag and evgrid.io.bag_writer: conversions, round trips, bad input, real recordings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbag_factory import (
    CAMERA_INFO,
    IMAGE,
    LASER_SCAN,
    OCCUPANCY_GRID,
    ODOMETRY,
    POINT_CLOUD2,
    TF,
    camera_info_msg,
    cloud_msg,
    depth_msg,
    grid_msg,
    odom_msg,
    scan_msg,
    tf_msg,
    typestore_for,
    write_recording,
)

from conftest import SHARED_DATA
from evgrid.errors import InputFormatError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.io import (
    RECENTLY_FREE_TOPIC,
    RECENTLY_OCCUPIED_TOPIC,
    STATE_TOPIC,
    GridBagWriter,
    Recording,
    flags_to_occupancy,
    output_format,
    read_topic,
    state_to_occupancy,
)
from evgrid.sensors import Scan
from evgrid.transforms import Transform2D

STATIONARY = SHARED_DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = SHARED_DATA / "obstacle_detector" / "scans_demo.bag"
needs_data = pytest.mark.skipif(not TWO_LASERS.exists(), reason="../shared/data is absent")


def _every_type(path: Path):
    ts = typestore_for(path)
    depth = np.array([[0, 1500], [2000, 65535]], dtype=np.uint16)
    return [
        ("/scan", LASER_SCAN, 10.0, scan_msg(ts, 10.0, "laser", [1.0, np.nan, np.inf, 0.01],
                                             angle_min=-0.3, angle_increment=0.2,
                                             range_min=0.05, range_max=8.0)),
        ("/odom", ODOMETRY, 10.0, odom_msg(ts, 10.0, "odom", "base_link", 1.5, -2.0, 0.75)),
        ("/tf", TF, 10.0, tf_msg(ts, [(10.0, "odom", "base_link", 1.5, -2.0, 0.75)])),
        ("/tf_static", TF, 10.0, tf_msg(ts, [(10.0, "base_link", "laser", 0.2, 0.0, math.pi)])),
        ("/cloud", POINT_CLOUD2, 10.1, cloud_msg(ts, 10.1, "lidar", [[1, 2, 3], [4, 5, 6]])),
        ("/camera/depth", IMAGE, 10.2, depth_msg(ts, 10.2, "camera", depth)),
        ("/camera/camera_info", CAMERA_INFO, 10.2,
         camera_info_msg(ts, 10.2, "camera", width=2, height=2, fx=500, fy=510, cx=0.5, cy=0.4)),
        ("/map", OCCUPANCY_GRID, 10.3,
         grid_msg(ts, 10.3, "map", [[0, 100, -1], [50, 0, 0]], resolution=0.1,
                  origin=(-1.0, 2.0))),
    ]


@pytest.mark.parametrize("name", ["every.bag", "every.mcap", "every_ros2"])
def test_every_message_type_converts_to_plain_records(tmp_path, name):
    path = write_recording(tmp_path / name, _every_type(tmp_path / name))
    with Recording(path) as rec:
        assert set(rec.topics) == {"/scan", "/odom", "/tf", "/tf_static", "/cloud",
                                   "/camera/depth", "/camera/camera_info", "/map"}
        (scan,) = rec.read("/scan")
        assert isinstance(scan, Scan)
        assert scan.frame_id == "laser" and scan.stamp == pytest.approx(10.0)
        assert scan.angle_min == pytest.approx(-0.3) and scan.angle_increment == pytest.approx(0.2)
        assert scan.range_max == pytest.approx(8.0)
        np.testing.assert_array_equal(np.isnan(scan.ranges), [False, True, False, False])
        assert scan.ranges[0] == pytest.approx(1.0) and np.isposinf(scan.ranges[2])
        (odom,) = rec.read("/odom")
        assert (odom.x, odom.y) == pytest.approx((1.5, -2.0)) and odom.yaw == pytest.approx(0.75)
        assert (odom.frame_id, odom.child_frame_id) == ("odom", "base_link")
        transforms = rec.transforms()
        assert {(t.parent, t.child, t.static) for t in transforms} == {
            ("odom", "base_link", False), ("base_link", "laser", True)}
        static = next(t for t in transforms if t.static)
        assert abs(abs(static.yaw) - math.pi) < 1e-6 and static.x == pytest.approx(0.2)
        (cloud,) = rec.read("/cloud")
        np.testing.assert_allclose(cloud.points, [[1, 2, 3], [4, 5, 6]])
        (depth,) = rec.read("/camera/depth")
        # 16UC1 is millimetres (REP 118); 0 is no measurement
        assert np.isnan(depth.depth[0, 0])
        np.testing.assert_allclose(depth.depth.ravel()[1:], [1.5, 2.0, 65.535])
        (info,) = rec.read("/camera/camera_info")
        assert (info.fx, info.fy, info.cx, info.cy) == (500, 510, 0.5, 0.4)
        (grid,) = rec.read("/map")
        assert grid.geometry.shape == (2, 3) and grid.geometry.origin == pytest.approx((-1.0, 2.0))
        assert grid.geometry.frame_id == "map"
        np.testing.assert_array_equal(grid.data, [[0, 100, -1], [50, 0, 0]])


def test_missing_topic_names_the_topics_that_exist(tmp_path):
    path = write_recording(tmp_path / "a.bag", _every_type(tmp_path / "a.bag")[:1])
    with pytest.raises(InputFormatError, match=r"'/nope' is not in a.bag; topics: /scan") as err:
        read_topic(path, "/nope")
    assert "\n" not in str(err.value)


def test_missing_file_and_garbage_are_input_format_errors(tmp_path):
    with pytest.raises(InputFormatError, match="does not exist"):
        Recording(tmp_path / "nothing.bag")
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    with pytest.raises(InputFormatError, match="cannot read"):
        with Recording(junk):
            pass


@needs_data
def test_truncated_real_bag_is_refused_in_one_line(tmp_path):
    cut = tmp_path / "cut.bag"
    data = TWO_LASERS.read_bytes()
    cut.write_bytes(data[: len(data) * 3 // 4])
    with pytest.raises(InputFormatError, match="truncated or damaged") as err:
        read_topic(cut, "/front_scan")
    assert "\n" not in str(err.value)


@needs_data
def test_real_recordings_read_as_sources_md_describes():
    # SOURCES.md: 1265 /scan at 10 Hz, 512 beams, -1.5708..1.5647 rad, inc 0.00614, 5.6 m
    scans = read_topic(STATIONARY, "/scan")
    assert len(scans) == 1265
    first = scans[0]
    assert first.n_beams == 512 and first.frame_id == "laser"
    assert first.angle_min == pytest.approx(-1.5708, abs=1e-4)
    assert first.angle_max == pytest.approx(1.5647, abs=1e-4)
    assert first.range_max == pytest.approx(5.6, abs=1e-6)
    stamps = np.array([s.stamp for s in scans])
    assert np.median(np.diff(stamps)) == pytest.approx(0.1, abs=0.005)
    # SOURCES.md: /front_scan 331 and /rear_scan 330 messages, 726 beams, -2.3562..2.0923 rad
    with Recording(TWO_LASERS) as rec:
        assert {t: i.count for t, i in rec.topics.items()} == {"/front_scan": 331,
                                                              "/rear_scan": 330}
        front = rec.read("/front_scan")
    assert front[0].n_beams == 726 and front[0].frame_id == "front_scanner"
    assert front[0].angle_max == pytest.approx(2.0923, abs=1e-4)


@needs_data
@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_messages_are_read_lazily(tmp_path, monkeypatch, suffix):
    # evgrid run reads a recording a message at a time (memory: the window, not the recording):
    # taking the first record decodes one message, not the topic
    import evgrid.io.bag as bag

    path = STATIONARY
    if suffix == ".mcap":
        ts = typestore_for(tmp_path / "x.mcap")
        path = write_recording(tmp_path / "x.mcap", [
            ("/scan", LASER_SCAN, 10.0 + 0.1 * i, scan_msg(ts, 10.0 + 0.1 * i, "laser",
                                                           [1.0] * 8, angle_min=0.0,
                                                           angle_increment=0.1))
            for i in range(50)])
    decoded = []
    convert = bag.convert_message
    monkeypatch.setattr(bag, "convert_message",
                        lambda *a, **k: decoded.append(1) or convert(*a, **k))
    with Recording(path) as rec:
        assert rec.topics["/scan"].count >= 50
        messages = rec.messages(["/scan"])
        topic, first = next(messages)
        assert topic == "/scan" and isinstance(first, Scan)
        assert len(decoded) == 1
        next(messages)
        assert len(decoded) == 2
        messages.close()


# ---- writing ----------------------------------------------------------------------------------


def test_output_format_by_name():
    assert output_format("x/evgrid.bag") == "rosbag1"
    assert output_format("x/evgrid.mcap") == "mcap"
    assert output_format("x/evgrid") == "rosbag2"
    assert output_format("x/evgrid.bag", "mcap") == "mcap"
    with pytest.raises(ParameterError, match="must end in .bag"):
        output_format("x/evgrid.db3")


def test_value_conventions_of_the_three_topics():
    state = np.array([[-1, 0, 1], [1, 0, -1]])
    flags = np.array([[False, True, True], [False, False, False]])
    np.testing.assert_array_equal(state_to_occupancy(state), [[-1, 0, 100], [100, 0, -1]])
    np.testing.assert_array_equal(flags_to_occupancy(flags, state), [[-1, 100, 100], [0, 0, -1]])
    with pytest.raises(ParameterError, match="state must hold"):
        state_to_occupancy(np.array([[2]]))


def _steps(n=4):
    rng = np.random.default_rng(7)
    geometries = [GridGeometry(0.25, (3, 4), (1.0 + 0.25 * k, -2.0), "odom") for k in range(n)]
    states = [rng.integers(-1, 2, size=(3, 4)) for _ in range(n)]
    occupied = [rng.random((3, 4)) < 0.3 for _ in range(n)]
    free = [rng.random((3, 4)) < 0.3 for _ in range(n)]
    stamps = [100.0 + 0.1 * k for k in range(n)]
    return stamps, geometries, states, occupied, free


@pytest.mark.parametrize("name", ["out.bag", "out.mcap", "out_ros2"])
def test_written_bag_round_trips(tmp_path, name):
    stamps, geometries, states, occupied, free = _steps()
    path = tmp_path / name
    with GridBagWriter(path) as bag:
        for args in zip(stamps, geometries, states, occupied, free):
            bag.write_step(*args)
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary left
    with Recording(path) as rec:
        assert {t: (i.msgtype, i.count) for t, i in rec.topics.items()} == {
            topic: ("nav_msgs/msg/OccupancyGrid", 4)
            for topic in (STATE_TOPIC, RECENTLY_OCCUPIED_TOPIC, RECENTLY_FREE_TOPIC)}
        got = {topic: rec.read(topic) for topic in rec.topics}
    for k in range(4):
        for topic, expected in (
            (STATE_TOPIC, state_to_occupancy(states[k])),
            (RECENTLY_OCCUPIED_TOPIC, flags_to_occupancy(occupied[k], states[k])),
            (RECENTLY_FREE_TOPIC, flags_to_occupancy(free[k], states[k])),
        ):
            record = got[topic][k]
            np.testing.assert_array_equal(record.data, expected)
            assert record.stamp == pytest.approx(stamps[k], abs=1e-9)
            assert record.geometry.frame_id == "odom"
            assert record.geometry.origin == pytest.approx(geometries[k].origin)
            # the message stores float32 resolution
            assert record.geometry.resolution == pytest.approx(0.25, rel=1e-7)


def test_an_error_while_writing_leaves_nothing(tmp_path):
    stamps, geometries, states, occupied, free = _steps()
    path = tmp_path / "out.bag"
    with pytest.raises(RuntimeError):
        with GridBagWriter(path) as bag:
            bag.write_step(stamps[0], geometries[0], states[0], occupied[0], free[0])
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_is_kept_unless_overwrite(tmp_path):
    stamps, geometries, states, occupied, free = _steps(1)
    path = tmp_path / "out.mcap"
    path.write_bytes(b"old")
    with pytest.raises(ParameterError, match="exists"):
        GridBagWriter(path)
    with GridBagWriter(path, overwrite=True) as bag:
        bag.write_step(stamps[0], geometries[0], states[0], occupied[0], free[0])
    assert read_topic(path, STATE_TOPIC)[0].data.shape == (3, 4)


def test_transform_records_are_plain():
    record = Transform2D(1.0, "odom", "base_link", 1.0, 2.0, 0.5)
    assert (record.parent, record.child, record.static) == ("odom", "base_link", False)


@pytest.mark.parametrize("suffix", [".bag", ".mcap", ""])
def test_an_open_recording_holds_an_index_entry_per_ros1_message_only(tmp_path, suffix):
    """rosbags' ROS1 reader reads one index entry per message of every topic when it opens a
    bag and holds them while it is open; its ROS2 (SQLite3) and MCAP readers keep none per
    message. Recording.indexed_messages says which, and evgrid.memory's estimate counts
    INDEX_BYTES_PER_MESSAGE for each: here what opening holds grows by no more than that from
    1005 to 10005 messages (about 144 bytes with rosbags 0.11.9), and by under 5 bytes a
    message for the other two."""
    import tracemalloc

    from rosbag_factory import moving_robot_messages

    from evgrid.io import Recording
    from evgrid.memory import INDEX_BYTES_PER_MESSAGE

    held, counts = [], []
    for steps in (200, 2000):
        path = tmp_path / f"robot_{steps}{suffix or '_ros2'}"
        write_recording(path, moving_robot_messages(path, steps=steps)[0])
        with Recording(path):  # what the first open of a kind allocates once (types, caches)
            pass
        tracemalloc.start()
        try:
            before = tracemalloc.get_traced_memory()[0]
            with Recording(path) as rec:
                held.append(tracemalloc.get_traced_memory()[0] - before)
                counts.append(sum(i.count for i in rec.topics.values()))
                indexed = rec.indexed_messages
        finally:
            tracemalloc.stop()
        assert indexed == (counts[-1] if suffix == ".bag" else 0)
    per_message = (held[1] - held[0]) / (counts[1] - counts[0])
    assert counts == [1005, 10005]
    if suffix == ".bag":
        assert 100 <= per_message <= INDEX_BYTES_PER_MESSAGE, per_message
    else:
        assert per_message < 5, per_message
