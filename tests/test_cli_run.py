"""``evgrid run`` end to end: real recordings, a synthetic moving robot, bad input."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from rosbag_factory import (
    LASER_SCAN,
    POINT_CLOUD2,
    cloud_msg,
    moving_robot_messages,
    repeat_recording,
    scan_msg,
    typestore_for,
    write_recording,
)

from conftest import SHARED_DATA
from evgrid.cli import main
from evgrid.io import RECENTLY_FREE_TOPIC, RECENTLY_OCCUPIED_TOPIC, STATE_TOPIC, Recording, read_map
from evgrid.transforms import inverse, transform_points

STATIONARY = SHARED_DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = SHARED_DATA / "obstacle_detector" / "scans_demo.bag"
INTEL = SHARED_DATA / "carmen" / "intel-corrected.log.gz"
needs_data = pytest.mark.skipif(not TWO_LASERS.exists(), reason="../shared/data is absent")
COLUMNS = ["stamp", "step", "kind", "x", "y", "sensor_x", "sensor_y", "cells", "track_id"]
FRONT = "0.23565,-0.0005,0"  # SOURCES.md
REAR = "-0.23832,0.00542,3.141592"


def _rows(out):
    with open(out / "objects.csv", newline="") as handle:
        reader = csv.reader(handle)
        assert next(reader) == COLUMNS
        return [dict(zip(COLUMNS, row)) for row in reader]


def _leftovers(folder):
    """Temporary or staging entries beside the outputs and inside every output folder."""
    found = [p.name for p in folder.iterdir() if ".tmp-" in p.name or "staging" in p.name]
    for sub in folder.iterdir():
        if sub.is_dir():
            found += [f"{sub.name}/{p.name}" for p in sub.iterdir()
                      if ".tmp-" in p.name or "staging" in p.name]
    return found


@needs_data
@pytest.mark.realdata
def test_stationary_bag_subset(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["run", str(STATIONARY), "--sensor", "/scan", "--max-steps", "60", "--start", "10",
               "--out", str(out)])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == [
        ".evgrid-manifest.json", "evgrid.bag", "map.pgm", "map.yaml", "objects.csv", "run.gif",
        "run.json", "summary.png", "tracks.csv"]
    assert _leftovers(tmp_path) == []
    summary = json.loads((out / "run.json").read_text())
    assert summary["steps"] == 60 and summary["fixed_frame"] == "map"
    with Recording(out / "evgrid.bag") as rec:
        assert {t: i.count for t, i in rec.topics.items()} == {
            STATE_TOPIC: 60, RECENTLY_OCCUPIED_TOPIC: 60, RECENTLY_FREE_TOPIC: 60}
        states = rec.read(STATE_TOPIC)
        flags = rec.read(RECENTLY_OCCUPIED_TOPIC)
    scans = Recording(STATIONARY)
    with scans:
        stamps = [s.stamp for s in scans.read("/scan")]
    first = int(np.searchsorted(stamps, stamps[0] + 10.0))
    # header stamp = the step's sensor stamp (to the nanosecond)
    np.testing.assert_allclose([s.stamp for s in states], stamps[first:first + 60], atol=2e-9)
    assert states[0].geometry.frame_id == "map"
    rows = _rows(out)
    # people walk in front of the laser from about 5 s on: every object row is well formed and
    # the flagged cells of the bag are those of objects.csv's steps
    assert len(rows) > 30
    assert {r["kind"] for r in rows} == {"recently_occupied", "recently_free"}
    for r in rows[:50]:
        # the laser is the fixed frame's origin here, so sensor coordinates equal fixed ones
        assert float(r["sensor_x"]) == pytest.approx(float(r["x"]), abs=1e-4)
        assert int(r["cells"]) >= 2
        step = int(r["step"])
        assert float(r["stamp"]) == pytest.approx(stamps[first + step], abs=1e-8)
        assert (flags[step].data == 100).sum() >= 1 or r["kind"] == "recently_free"
    assert "60 steps" in capsys.readouterr().out


@needs_data
@pytest.mark.realdata
def test_two_laser_bag_to_mcap(tmp_path):
    out = tmp_path / "two"
    rc = main(["run", str(TWO_LASERS), "--sensor", f"/front_scan={FRONT}",
               "--sensor", f"/rear_scan={REAR}", "--fixed-frame", "robot", "--format", "mcap",
               "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "run.json").read_text())
    assert summary["steps"] == 331
    assert [s["topic"] for s in summary["sensors"]] == ["/front_scan", "/rear_scan"]
    with Recording(out / "evgrid.mcap") as rec:
        assert rec.topics[STATE_TOPIC].count == 331
    rows = [r for r in _rows(out) if r["kind"] == "recently_occupied"]
    # measured: 14 recently occupied objects, all in the two lasers' common view (see
    # test_pipeline.test_two_laser_bag_flags_the_moving_object)
    assert len(rows) >= 8
    front = tuple(float(v) for v in FRONT.split(","))
    for r in rows:
        sx, sy = transform_points(inverse(front), [[float(r["x"]), float(r["y"])]])[0]
        assert (float(r["sensor_x"]), float(r["sensor_y"])) == (pytest.approx(sx, abs=2e-4),
                                                                pytest.approx(sy, abs=2e-4))
        assert math.hypot(float(r["x"]), float(r["y"])) < 3.0  # the object, not the far walls


@pytest.fixture
def moving_bag(tmp_path):
    path = tmp_path / "moving.bag"
    messages, track = moving_robot_messages(path, steps=40)
    write_recording(path, messages)
    return path, track


@pytest.mark.parametrize("pose_args", [["--odom", "/odom"], [], ["--odom", "/odom",
                                                                  "--fixed-frame", "odom"]])
def test_moving_robot_with_odometry_and_tf(tmp_path, moving_bag, pose_args):
    path, track = moving_bag
    out = tmp_path / "moving"
    # the poses as odometry and tf give them: scan matching, on by default with either, would
    # slide along this endless corridor with the crossing person (tests/test_registration.py)
    rc = main(["run", str(path), "--sensor", "/scan", *pose_args, "--resolution", "0.1",
               "--size", "8", "--no-scan-matching", "--out", str(out)])
    assert rc == 0
    summary = json.loads((out / "run.json").read_text())
    assert summary["fixed_frame"] == "odom"
    assert summary["pose_source"] == ("tf" if not pose_args else "odometry /odom")
    with Recording(out / "evgrid.bag") as rec:
        origins = [s.geometry.origin for s in rec.read(STATE_TOPIC)]
    # the robot drives 0.5 m/s for 3.9 s: the window's origin follows it along x
    assert origins[-1][0] - origins[0][0] == pytest.approx(1.95, abs=0.15)
    assert origins[-1][1] == origins[0][1]
    rows = [r for r in _rows(out) if r["kind"] == "recently_occupied"]
    near = 0
    for r in rows:
        k = int(r["step"])
        if math.hypot(float(r["x"]) - track[k, 1], float(r["y"]) - track[k, 2]) < 0.5:
            near += 1
            # the laser is 0.2 m ahead of base_link, which is at x = 0.5 t: sensor_x is the
            # person's distance ahead of the laser
            laser_x = 0.5 * (track[k, 0] - 1000.0) + 0.2
            assert float(r["sensor_x"]) == pytest.approx(float(r["x"]) - laser_x, abs=0.01)
    assert near >= 10  # the crossing person, in the fixed frame, step after step


def test_explicit_extrinsic_with_odometry(tmp_path, moving_bag):
    path, _ = moving_bag
    out = tmp_path / "explicit"
    assert main(["run", str(path), "--sensor", "/scan@laser=0.2,0,0", "--odom", "/odom",
                 "--resolution", "0.1", "--size", "8", "--max-steps", "5", "--out",
                 str(out)]) == 0
    assert json.loads((out / "run.json").read_text())["sensors"][0]["extrinsic"] == [0.2, 0, 0]


def test_odometry_far_out_of_order_is_indexed_again_and_places_the_same(tmp_path, monkeypatch,
                                                                         moving_bag):
    """The odometry arriving newest first (its stamps step back by up to 4 s, beyond the
    index's 2 s): the first pass stops with OdometryReordered, the second waits for every
    sample, and the run's results are those of the same odometry in order."""
    from evgrid.cli import run as run_command
    from evgrid.io.bag import ODOMETRY

    path, _ = moving_bag
    messages, _ = moving_robot_messages(path, steps=40)
    odom = [m for m in messages if m[1] == ODOMETRY]
    late = [(topic, kind, m[2], msg) for m, (topic, kind, _, msg) in zip(odom, reversed(odom))]
    reordered = write_recording(tmp_path / "reordered.bag", sorted(
        [m for m in messages if m[1] != ODOMETRY] + late, key=lambda m: m[2]))
    real, reorders = run_command._index_bag, []

    def index_bag(*args, **kwargs):
        reorders.append(kwargs.get("reorder", 2.0))
        return real(*args, **kwargs)

    monkeypatch.setattr(run_command, "_index_bag", index_bag)
    argv = ["--sensor", "/scan", "--odom", "/odom", "--resolution", "0.1", "--size", "8",
            "--no-scan-matching", "--gif-frames", "2"]
    assert main(["run", str(path), *argv, "--out", str(tmp_path / "in-order")]) == 0
    assert reorders == [2.0]
    assert main(["run", str(reordered), *argv, "--out", str(tmp_path / "reordered")]) == 0
    assert reorders == [2.0, 2.0, math.inf]
    assert _rows(tmp_path / "reordered") == _rows(tmp_path / "in-order")
    summaries = [json.loads((tmp_path / name / "run.json").read_text())
                 for name in ("in-order", "reordered")]
    assert {k: v for k, v in summaries[0].items() if k != "input"} == {
        k: v for k, v in summaries[1].items() if k != "input"}


def test_point_cloud_sensor_becomes_a_virtual_scan(tmp_path):
    path = tmp_path / "cloud.mcap"
    ts = typestore_for(path)
    wall = [[2.0, y, 0.0] for y in np.linspace(-1, 1, 41)]
    msgs = []
    for k in range(6):
        box = [[1.0, -0.5 + 0.1 * k + d, 0.1] for d in (0.0, 0.03, 0.06)]
        high = [[1.5, 0.0, 2.0]]  # above the height band: not seen
        msgs.append(("/points", POINT_CLOUD2, 1.0 + 0.1 * k,
                     cloud_msg(ts, 1.0 + 0.1 * k, "lidar", wall + box + high)))
    write_recording(path, msgs)
    out = tmp_path / "cloud_out"
    assert main(["run", str(path), "--sensor", "/points", "--resolution", "0.05", "--size", "6",
                 "--out", str(out)]) == 0
    with Recording(out / "evgrid.bag") as rec:
        last = rec.read(STATE_TOPIC)[-1]
    x, y = last.geometry.cell_to_world(*np.nonzero(last.data == 100))
    # the wall at x = 2 and the box at x = 1 are occupied; nothing at the high point (1.5, 0)
    assert np.any(np.abs(x - 2.0) < 0.1) and np.any(np.abs(x - 1.0) < 0.1)
    assert not np.any((np.abs(x - 1.5) < 0.1) & (np.abs(y) < 0.1))


@pytest.mark.realdata
@pytest.mark.skipif(not INTEL.exists(), reason="../shared/data is absent")
def test_carmen_log_writes_a_map(tmp_path):
    out = tmp_path / "intel"
    assert main(["run", str(INTEL), "--max-steps", "30", "--resolution", "0.1", "--size", "20",
                 "--out", str(out)]) == 0
    geometry, data = read_map(out / "map.yaml")
    assert geometry.resolution == pytest.approx(0.1)
    assert (data == 100).sum() > 500 and (data == 0).sum() > 10 * (data == 100).sum()


@pytest.mark.realdata
@pytest.mark.skipif(not INTEL.exists(), reason="../shared/data is absent")
def test_carmen_log_with_its_odom_lines(tmp_path, capsys):
    out = tmp_path / "odom"
    assert main(["run", str(INTEL), "--odom", "ODOM", "--max-steps", "5", "--resolution", "0.1",
                 "--size", "20", "--out", str(out)]) == 0
    assert "ODOM lines" in json.loads((out / "run.json").read_text())["pose_source"]
    capsys.readouterr()
    assert main(["run", str(INTEL), "--odom", "/odom", "--out", str(tmp_path / "x")]) == 2
    assert "ODOM lines" in capsys.readouterr().err


# ---- bad input: one line, exit 2, nothing left behind -----------------------------------------


def _bad_run(tmp_path, capsys, argv):
    out = tmp_path / "never"
    rc = main(["run", *argv, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len([line for line in err if line.startswith("error:")]) == 1
    assert not out.exists() and _leftovers(tmp_path) == []
    return next(line for line in err if line.startswith("error:"))


def _nan_bag(path, *, angle_increment=0.01, ranges=np.nan):
    ts = typestore_for(path)
    msgs = [("/scan", LASER_SCAN, 5.0 + 0.1 * k,
             scan_msg(ts, 5.0 + 0.1 * k, "laser", np.full(50, ranges), angle_min=-0.25,
                      angle_increment=angle_increment)) for k in range(3)]
    return write_recording(path, msgs)


@needs_data
def test_missing_topic(tmp_path, capsys):
    line = _bad_run(tmp_path, capsys, [str(STATIONARY), "--sensor", "/laser"])
    assert "'/laser' is not in demo_stationary_simple_environment.bag; topics: /scan" in line


@needs_data
def test_truncated_bag(tmp_path, capsys):
    cut = tmp_path / "cut.bag"
    data = STATIONARY.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert "truncated or damaged" in _bad_run(tmp_path, capsys, [str(cut), "--sensor", "/scan"])


def test_unknown_frame(tmp_path, capsys, moving_bag):
    path, _ = moving_bag
    line = _bad_run(tmp_path, capsys, [str(path), "--sensor", "/scan", "--fixed-frame", "map"])
    assert "unknown frame 'map' in tf; known frames: base_link, laser, odom" in line
    line = _bad_run(tmp_path, capsys, [str(path), "--sensor", "/scan@lidar", "--odom", "/odom"])
    assert "unknown frame 'lidar'" in line


def test_nan_ranges(tmp_path, capsys):
    line = _bad_run(tmp_path, capsys, [str(_nan_bag(tmp_path / "nan.bag")), "--sensor", "/scan"])
    assert "every range of all 3 scans is NaN" in line
    bad_angles = _nan_bag(tmp_path / "angles.bag", angle_increment=np.nan, ranges=1.0)
    line = _bad_run(tmp_path, capsys, [str(bad_angles), "--sensor", "/scan"])
    assert "angle_increment must be finite" in line


@needs_data
def test_two_sensors_without_tf_need_extrinsics_and_old_output_survives(tmp_path, capsys):
    out = tmp_path / "kept"
    out.mkdir()
    (out / "notes.txt").write_text("old\n")
    rc = main(["run", str(TWO_LASERS), "--sensor", "/front_scan", "--sensor", "/rear_scan",
               "--out", str(out), "--force"])
    assert rc == 2
    assert "no tf and no odometry" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"] and _leftovers(tmp_path) == []
    line = _bad_run(tmp_path, capsys, [str(TWO_LASERS), "--sensor", "/front_scan=1,2"])
    assert "three numbers x,y,yaw" in line


def _map_recording(path, steps=6):
    """Two sensors that publish maps (gmapping-like OccupancyGrids): a laser map and a camera map
    whose right half is unseen. A person enters cell (5, 3) at step 3 and stays."""
    from rosbag_factory import OCCUPANCY_GRID, grid_msg

    ts = typestore_for(path)
    messages = []
    for k in range(steps):
        laser = np.zeros((10, 12), np.int8)
        camera = laser.copy()
        camera[:, 8:] = -1
        if k >= 3:
            laser[5, 3] = camera[5, 3] = 100
        stamp = 100.0 + 0.5 * k
        for topic, data in (("/laser_map", laser), ("/camera_map", camera)):
            messages.append((topic, OCCUPANCY_GRID, stamp,
                             grid_msg(ts, stamp, "map", data, resolution=0.15,
                                      origin=(-0.9, -0.75))))
    return write_recording(path, messages)


def test_occupancy_grid_sensors_the_papers_setup(tmp_path):
    bag = _map_recording(tmp_path / "maps.bag")
    out = tmp_path / "run"
    assert main(["run", str(bag), "--sensor", "/laser_map", "--sensor", "/camera_map",
                 "--min-object-cells", "1", "--out", str(out)]) == 0
    rows = _rows(out)
    assert [(r["step"], r["kind"], r["cells"]) for r in rows] == [("3", "recently_occupied", "1")]
    # cell (row 5, col 3): centre x = -0.9 + 3.5 * 0.15, y = -0.75 + 5.5 * 0.15
    assert float(rows[0]["x"]) == pytest.approx(-0.9 + 3.5 * 0.15, abs=1e-6)
    assert float(rows[0]["y"]) == pytest.approx(-0.75 + 5.5 * 0.15, abs=1e-6)
    with Recording(out / "evgrid.bag") as rec:
        assert {t: i.count for t, i in rec.topics.items()} == {
            STATE_TOPIC: 6, RECENTLY_OCCUPIED_TOPIC: 6, RECENTLY_FREE_TOPIC: 6}
        state = rec.read(STATE_TOPIC)[-1]
        assert state.data[5, 3] == 100 and state.data[0, 0] == 0
        assert (state.data[:, 8:] == -1).all()  # camera-only-unknown cells stay unknown (paper)


def test_occupancy_grids_and_scans_cannot_be_mixed(tmp_path, capsys):
    from rosbag_factory import OCCUPANCY_GRID, grid_msg

    path = tmp_path / "mixed.bag"
    ts = typestore_for(path)
    write_recording(path, [
        ("/map", OCCUPANCY_GRID, 1.0, grid_msg(ts, 1.0, "map", np.zeros((4, 4)), resolution=0.1,
                                               origin=(0.0, 0.0))),
        ("/scan", LASER_SCAN, 1.0, scan_msg(ts, 1.0, "laser", np.full(5, 1.0), angle_min=-0.2,
                                            angle_increment=0.1)),
    ])
    out = tmp_path / "run"
    assert main(["run", str(path), "--sensor", "/map", "--sensor", "/scan=0,0,0",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: OccupancyGrid sensors cannot be mixed") and err.count("\n") == 1
    assert not out.exists() and _leftovers(tmp_path) == []


def test_depth_image_sensor_end_to_end(tmp_path):
    """A depth camera (16UC1 + CameraInfo) seeing a wall 3 m ahead; from step 3 a person stands
    2 m ahead in the middle columns. The virtual scan flags her, not the wall."""
    from rosbag_factory import CAMERA_INFO, IMAGE, camera_info_msg, depth_msg

    path = tmp_path / "depth.bag"
    ts = typestore_for(path)
    width, height, fx, cx = 64, 48, 50.0, 31.5
    messages = []
    for k in range(8):
        stamp = 10.0 + 0.1 * k
        depth = np.full((height, width), 3000, dtype=np.uint16)  # millimetres
        if k >= 3:
            depth[:, 28:36] = 2000
        messages.append(("/camera/camera_info", CAMERA_INFO, stamp,
                         camera_info_msg(ts, stamp, "camera", width=width, height=height,
                                         fx=fx, fy=fx, cx=cx, cy=23.5)))
        messages.append(("/camera/depth", IMAGE, stamp, depth_msg(ts, stamp, "camera", depth)))
    write_recording(path, messages)
    out = tmp_path / "run"
    assert main(["run", str(path), "--sensor", "/camera/depth=0,0,0", "--resolution", "0.1",
                 "--size", "8", "--out", str(out)]) == 0
    rows = [r for r in _rows(out) if r["kind"] == "recently_occupied"]
    assert rows, "the person was not flagged"
    assert {r["step"] for r in rows} == {"3"}  # she arrives at step 3 and then stays
    for r in rows:  # on the optical axis, 2 m ahead (x forward in the body frame)
        assert 1.8 < float(r["x"]) < 2.3 and abs(float(r["y"])) < 0.4
        assert float(r["sensor_x"]) == pytest.approx(float(r["x"]))


def test_a_recording_never_stops_for_want_of_a_transform(tmp_path, capsys):
    """ROS 1 style: base_link -> laser re-published on /tf from 0.52 s after the first scan, and
    a 0.6 s gap in the odometry. The scans without a pose are skipped and counted, with one
    warning line; every other scan is processed."""
    from rosbag_factory import TF, tf_msg

    path = tmp_path / "ros1.bag"
    ts = typestore_for(path)
    messages, _ = moving_robot_messages(path, steps=40)
    first_scan = min(m[2] for m in messages if m[0] == "/scan")
    kept = [m for m in messages if m[0] != "/tf_static"
            and not (m[0] == "/odom" and 1002.0 < m[2] < 1002.6)]
    for k in range(40):
        t = first_scan + 0.52 + 0.1 * k
        kept.append(("/tf", TF, t, tf_msg(ts, [(t, "base_link", "laser", 0.2, 0.0, 0.0)])))
    write_recording(path, sorted(kept, key=lambda m: m[2]))
    out = tmp_path / "run"
    assert main(["run", str(path), "--sensor", "/scan", "--odom", "/odom", "--resolution", "0.1",
                 "--size", "8", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "scans have no pose and are skipped" in warnings[0]
    summary = json.loads((out / "run.json").read_text())
    stamps = first_scan + np.arange(40) / 10.0
    # before the laser link (tolerance 0.1 s), or farther than 0.1 s from the odometry
    # around its gap (last sample before it at 1002.0 s, first after it at 1002.6 s)
    expected = int(np.sum((stamps < first_scan + 0.42) | ((stamps > 1002.1) & (stamps < 1002.5))))
    assert expected == 9  # 5 before the link, 4 in the gap
    assert summary["sensors"][0]["scans_without_pose"] == expected
    assert summary["steps"] == 40 - expected


@needs_data
@pytest.mark.realdata
def test_memory_is_the_window_not_the_recording(tmp_path, monkeypatch):
    # issue 12: evgrid run reads the recording lazily, so the memory its steps need hardly grows
    # with the recording's length. 100 and 1000 scans of the stationary bag (the first 100,
    # repeated with shifted stamps; 64 kB chunks, so that both bags hold several): each scan's
    # 512 ranges are 4096 bytes as float64, which a reader that holds the recording keeps for
    # every scan (main: 5673 bytes more per scan). What still grows is a few numbers per
    # scan and step (stamps, poses, counts, the output bag's index): 1178 bytes here.
    import tracemalloc

    from evgrid import viz

    short = repeat_recording(STATIONARY, tmp_path / "x1.bag", topics={"/scan"}, copies=1,
                             limit=100, chunk_bytes=1 << 16)
    long = repeat_recording(STATIONARY, tmp_path / "x10.bag", topics={"/scan"}, copies=10,
                            limit=100, chunk_bytes=1 << 16)
    argv = ["--sensor", "/scan", "--size", "6", "--gif-frames", "2"]
    assert main(["run", str(short), *argv, "--out", str(tmp_path / "warm")]) == 0  # imports
    after_steps = []  # the peak when the steps are done and the pictures begin
    save_run_gif = viz.save_run_gif
    monkeypatch.setattr(viz, "save_run_gif", lambda *a, **k: (
        after_steps.append(tracemalloc.get_traced_memory()[1]), save_run_gif(*a, **k))[1])
    for name, bag in (("short", short), ("long", long)):
        tracemalloc.start()
        try:
            assert main(["run", str(bag), *argv, "--out", str(tmp_path / name)]) == 0
        finally:
            tracemalloc.stop()
    assert json.loads((tmp_path / "long" / "run.json").read_text())["steps"] == 1000
    per_scan = (after_steps[1] - after_steps[0]) / 900
    assert per_scan < 2500, f"{per_scan:.0f} bytes more per scan ({after_steps})"


@needs_data
@pytest.mark.realdata
def test_scans_are_held_from_arrival_to_last_use():
    # two lasers paired by stamp: the steps' reading holds a few scans at a time, not the bag
    import argparse

    from evgrid.cli import run as run_command

    parser = argparse.ArgumentParser()
    run_command.register(parser.add_subparsers())
    args = parser.parse_args(["run", str(TWO_LASERS), "--sensor", f"/front_scan={FRONT}",
                              "--sensor", f"/rear_scan={REAR}", "--fixed-frame", "robot",
                              "--max-steps", "150"])
    prepared = run_command._prepare(args)
    steps = sum(1 for _ in run_command._steps(prepared))
    assert steps == 150
    assert 2 <= prepared.most_held <= 4


def _fast_odometry_bag(path, *, seconds: float, scans: int = 12, rate: float = 1000.0):
    """A robot driving and turning, with ``rate`` Hz odometry and 100 Hz /tf (odom ->
    base_link, and base_link -> laser re-published as ROS 1 did) over ``seconds``, and the same
    ``scans`` scans spread over the span: only the odometry and tf grow with ``seconds``."""
    from rosbag_factory import ODOMETRY, TF, corridor_ranges, odom_msg, tf_msg

    ts = typestore_for(path)
    angles = np.linspace(-2.0, 2.0, 181)

    def pose(t):
        return 0.3 * t, 0.0, 0.4 * math.sin(0.8 * t)

    msgs = []
    for k in range(int(seconds * rate)):
        t = 100.0 + k / rate
        msgs.append(("/odom", ODOMETRY, t, odom_msg(ts, t, "odom", "base_link", *pose(t - 100))))
        if k % int(rate / 100) == 0:
            msgs.append(("/tf", TF, t, tf_msg(ts, [(t, "odom", "base_link", *pose(t - 100)),
                                                   (t, "base_link", "laser", 0.2, 0.0, 0.0)])))
    for k in range(scans):
        t = 100.2 + k * (seconds - 0.5) / scans
        x, y, yaw = pose(t - 100)
        ranges = corridor_ranges((x + 0.2 * math.cos(yaw), y + 0.2 * math.sin(yaw), yaw), angles,
                                 half_width=1.5)
        msgs.append(("/scan", LASER_SCAN, t, scan_msg(ts, t, "laser", ranges,
                                                      angle_min=angles[0],
                                                      angle_increment=angles[1] - angles[0])))
    msgs.sort(key=lambda m: m[2])
    return write_recording(path, msgs)


def _most_pose_samples(monkeypatch) -> list[int]:
    """Patch ``PoseHistory.add`` to keep, in the returned one-item list, the most samples any
    pose history has held since."""
    from evgrid.transforms import PoseHistory

    most = [0]
    add = PoseHistory.add

    def counting(self, *a):
        add(self, *a)
        most[0] = max(most[0], len(self))

    monkeypatch.setattr(PoseHistory, "add", counting)
    return most


def test_memory_does_not_grow_with_the_odometry(tmp_path, monkeypatch):
    # issue 12: odometry and tf are read into a sliding window of samples, not held whole. Two
    # recordings with the same 12 scans, 1 kHz odometry and 100 Hz tf over 2 s and over 8 s
    # (6000 more odometry messages): what evgrid keeps after reading and placing (tracemalloc,
    # allocations made in evgrid's code) does not grow with them. main kept every odometry
    # sample for the lag estimate: 32 bytes a message, 192 kB here.
    import argparse
    import tracemalloc

    from evgrid.cli import run as run_command

    bags = {name: _fast_odometry_bag(tmp_path / f"{name}.bag", seconds=seconds)
            for name, seconds in (("short", 2.0), ("long", 8.0))}
    parser = argparse.ArgumentParser()
    run_command.register(parser.add_subparsers())
    kept = {}
    for name, bag in bags.items():
        args = parser.parse_args(["run", str(bag), "--sensor", "/scan", "--odom", "/odom"])
        tracemalloc.start()
        try:
            prepared = run_command._prepare(args)
            snapshot = tracemalloc.take_snapshot()
        finally:
            tracemalloc.stop()
        ours = snapshot.filter_traces([tracemalloc.Filter(True, "*/evgrid/*")])
        kept[name] = sum(stat.size for stat in ours.statistics("filename"))
        assert np.isfinite(prepared.loaded.poses[0]).all()
        del prepared
    per_message = (kept["long"] - kept["short"]) / 6000
    assert per_message < 2, f"{per_message:.1f} bytes kept per odometry message ({kept})"
    # and the whole run, the odometry lag included, holds a window of samples: about what
    # comes between two scans (0.625 s of odometry here), never the recording's 8000
    most = _most_pose_samples(monkeypatch)
    argv = ["run", str(bags["long"]), "--sensor", "/scan", "--odom", "/odom", "--gif-frames", "2"]
    assert main([*argv, "--out", str(tmp_path / "long")]) == 0
    assert 0 < most[0] <= 1500, most
    assert json.loads((tmp_path / "long" / "run.json").read_text())["steps"] == 12


def test_memory_does_not_grow_with_the_carmen_odom_lines(tmp_path, monkeypatch):
    # the same for a CARMEN log with --odom ODOM: two logs with the same 12 FLASER lines over
    # 20 s and over 80 s of 100 Hz ODOM lines (6000 more). The most evgrid holds while reading
    # and placing (tracemalloc's peak) does not grow with them; main read the ODOM lines whole
    # (read_carmen's lists: its peak grew by 390 bytes a line).
    import argparse
    import tracemalloc

    from test_io_carmen import _odometry_log

    from evgrid.cli import run as run_command

    logs = {}
    for name, seconds in (("short", 20.0), ("long", 80.0)):
        logs[name] = tmp_path / f"{name}.log"
        _odometry_log(logs[name], seconds=seconds, rate=100.0, backwards=False)
    parser = argparse.ArgumentParser()
    run_command.register(parser.add_subparsers())
    peak = {}
    for name, log in (("warm-up", logs["short"]), *logs.items()):  # imports come first
        # reading and placing alone: scan matching, on by default with --odom, is a pass of
        # its own over the 12 scans, whose ICP arrays follow the scans' poses (20 s or 80 s of
        # driving), not the ODOM lines
        args = parser.parse_args(["run", str(log), "--odom", "ODOM", "--size", "10",
                                  "--no-scan-matching"])
        tracemalloc.start()
        try:
            prepared = run_command._prepare(args)
            peak[name] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert np.isfinite(prepared.loaded.poses[0]).all()
        del prepared
    per_line = (peak["long"] - peak["short"]) / 6000
    assert per_line < 20, f"{per_line:.1f} bytes held per ODOM line ({peak})"
    # the placing holds a window of lines: tf2's 10 s that a late line may lie back, and the
    # lines between two scans (7 s), never the log's 8000
    most = _most_pose_samples(monkeypatch)
    out = tmp_path / "long"
    assert main(["run", str(logs["long"]), "--odom", "ODOM", "--size", "10", "--gif-frames",
                 "2", "--out", str(out)]) == 0
    assert 0 < most[0] <= 2000, most
    assert json.loads((out / "run.json").read_text())["steps"] == 12
