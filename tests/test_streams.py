"""evgrid.streams: sensor specs, pose sources, scans without a pose, the odometry lag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbag_factory import corridor_ranges

from evgrid.errors import InputFormatError, ParameterError, PoseUnavailableError
from evgrid.sensors import Scan
from evgrid.streams import (
    LazyPlacement,
    Odometry,
    OdometryIndex,
    OdometryPoses,
    PoseLagEstimator,
    StaticPoses,
    StreamParams,
    TfPoses,
    estimate_pose_lag,
    parse_sensor,
    place_scans,
    pose_source,
    window_size,
)
from evgrid.transforms import TfBuffer, Transform2D


def test_parse_sensor_checks_the_extrinsic_once():
    spec = parse_sensor(" /scan@laser=0.5,-1,3.14 ")
    assert (spec.topic, spec.frame, spec.extrinsic) == ("/scan", "laser", (0.5, -1.0, 3.14))
    assert parse_sensor("/scan").extrinsic is None
    for bad in ("/scan=1,2", "/scan=1,2,x", "/scan=1,2,nan"):
        with pytest.raises(ParameterError, match="three numbers x,y,yaw"):
            parse_sensor(bad)


def test_window_rule():
    # min(2 * reach + 1, 30) with the reach capped by max_range
    assert window_size(5.6) == 12.2
    assert window_size(20.0) == 30.0
    assert window_size(20.0, 3.0) == 7.0


def _ros1_tf(start, end, rate=10.0):
    """odom -> base_link moving along x from 0 s; base_link -> laser re-published on /tf
    (ROS 1 style, identical values) from ``start`` to ``end``."""
    out = [Transform2D(t, "odom", "base_link", 0.5 * t, 0.0, 0.0) for t in np.arange(0, 10, 0.05)]
    out += [Transform2D(t, "base_link", "laser", 0.2, 0.0, 0.0)
            for t in np.arange(start, end, 1 / rate)]
    return out


def test_static_links_republished_on_tf_hold_from_their_first_stamp():
    tf = TfBuffer(_ros1_tf(2.0, 3.0), tolerance=0.1)
    # long after the link's last stamp it still holds (as ROS 1's tf treats it)
    assert tf.lookup("odom", "laser", 8.0).round(9).tolist() == [4.2, 0.0, 0.0]
    with pytest.raises(PoseUnavailableError, match="outside the poses' time span"):
        tf.lookup("odom", "laser", 1.0)  # before its first stamp: no pose yet
    # a moving link is still refused beyond its span
    with pytest.raises(PoseUnavailableError):
        tf.lookup("odom", "base_link", 12.0)


def test_scans_without_a_pose_are_counted_not_fatal():
    tf = TfBuffer(_ros1_tf(2.0, 9.0), tolerance=0.1)
    spec = parse_sensor("/scan")
    source = pose_source([spec], ["laser"], StreamParams(), tf=tf)
    assert isinstance(source, TfPoses) and source.fixed_frame == "odom"
    stamps = np.arange(1.0, 11.0, 0.5)  # before the laser link (2 s) and after odom (10 s)
    placed = place_scans(source, [spec], ["laser"], [stamps])
    missing = ~np.isfinite(placed.poses[0]).all(axis=1)
    assert missing.tolist() == [bool(s < 2.0 - 0.1 or s > 9.95 + 0.1) for s in stamps]
    assert placed.without_pose == [int(missing.sum())] == [3]  # 1.0, 1.5 and 10.5 s
    (line,) = placed.warnings([spec])
    assert line.startswith("warning: sensor /scan: 3 of 20 scans have no pose and are skipped")
    # an unknown frame is a mistake, not a gap
    with pytest.raises(InputFormatError, match="unknown frame 'lidar'"):
        place_scans(source, [spec], ["lidar"], [stamps])


def test_odometry_times_extrinsic_with_a_time_offset():
    t = np.arange(0.0, 2.001, 0.05)
    odom = Odometry("/odom", t, np.stack([t, 0 * t, 0 * t], -1))  # x = t
    spec = parse_sensor("/scan=0.5,0,0")
    params = StreamParams(time_offsets=("/scan=0.25",))
    source = pose_source([spec], ["laser"], params, odometry=odom)
    assert isinstance(source, OdometryPoses) and source.fixed_frame == "odom"
    placed = place_scans(source, [spec], ["laser"], [[0.5, 1.0, 2.5]],
                         offsets=params.offset_of([spec]))
    assert placed.poses[0][:2, 0] == pytest.approx([1.25, 1.75])  # odometry at 0.75, 1.25 s
    assert placed.without_pose == [1]  # 2.75 s is beyond the odometry
    # 20 Hz odometry that stalls from 0.45 s to 1.0 s: not bridged beyond the tolerance
    stalled = np.r_[np.arange(0.0, 0.46, 0.05), 1.0]
    source = pose_source([spec], ["laser"], StreamParams(),
                         odometry=Odometry("/odom", stalled, np.zeros((len(stalled), 3))))
    with pytest.raises(PoseUnavailableError, match="falls in a gap"):
        source.sensor_pose(spec, "laser", 0.7)
    assert source.sensor_pose(spec, "laser", 0.52)[0] == 0.5  # within 0.1 s of the last sample
    # sparse odometry (1 Hz) is its usual interval, not a gap
    sparse = Odometry("/odom", np.array([0.0, 1.0, 2.0]), np.zeros((3, 3)))
    assert pose_source([spec], ["laser"], StreamParams(), odometry=sparse).sensor_pose(
        spec, "laser", 0.5)[0] == 0.5
    with pytest.raises(ParameterError, match="not a sensor"):
        StreamParams(time_offsets=("/other=0.1",)).offset_of([spec])


def test_a_static_robot_needs_extrinsics_for_several_sensors():
    a, b = parse_sensor("/a"), parse_sensor("/b=0,0,3.14")
    assert isinstance(pose_source([a], ["la"], StreamParams()), StaticPoses)
    with pytest.raises(InputFormatError, match="no tf and no odometry"):
        pose_source([a, b], ["la", "lb"], StreamParams())


def _turning_corridor_scans(time_increment: float = 0.0):
    """120 scans at 12 Hz of a laser in a corridor turning back and forth (yaw = 0.6 sin(1.3 t),
    x = 0.1 t): the beams' angles and the scans."""
    angles = np.linspace(-2.0, 2.0, 361)
    scans = []
    for k in range(120):
        t = k / 12.0
        yaw = 0.6 * math.sin(1.3 * t)
        ranges = corridor_ranges((0.1 * t, 0.2, yaw), angles, half_width=1.5)
        scans.append(Scan(ranges, angle_min=-2.0, angle_increment=float(angles[1] - angles[0]),
                          range_min=0.05, range_max=10.0, stamp=t,
                          time_increment=time_increment))
    return angles, scans


def test_odometry_lag_is_measured_from_heading_rates():
    """A laser in a corridor turning back and forth (yaw = 0.6 sin(1.3 t)); the odometry stamps
    each pose 0.15 s late. The scans' rotation against the odometry's gives the lag back."""
    lag = 0.15
    angles, scans = _turning_corridor_scans()
    t_odom = np.arange(0.0, 10.0, 0.02)
    poses = np.stack([0.1 * t_odom, np.full_like(t_odom, 0.2), 0.6 * np.sin(1.3 * t_odom)], -1)
    found = estimate_pose_lag(scans, Odometry("/odom", t_odom + lag, poses))
    assert found is not None and found["correlation"] > 0.9
    assert found["lag"] == pytest.approx(lag, abs=0.03)
    # a robot that never turns has no measurable lag
    still = Odometry("/odom", t_odom, poses * [1, 1, 0])
    straight = [Scan(corridor_ranges((0.1 * s.stamp, 0.2, 0.0), angles), angle_min=-2.0,
                     angle_increment=s.angle_increment, range_min=0.05, range_max=10.0,
                     stamp=s.stamp) for s in scans]
    assert estimate_pose_lag(straight, still) is None


def test_end_poses_for_deskewing():
    t = np.arange(0.0, 2.001, 0.05)
    odom = Odometry("/odom", t, np.stack([t, 0 * t, 0 * t], -1))  # x = t
    spec = parse_sensor("/scan=0.5,0,0")
    source = pose_source([spec], ["laser"], StreamParams(), odometry=odom)
    placed = place_scans(source, [spec], ["laser"], [[0.5, 1.0, 1.95]],
                         end_stamps=[[0.6, 1.0, 2.5]])
    ends = placed.end_poses[0]
    assert ends[0, 0] == pytest.approx(1.1) and ends[1, 0] == placed.poses[0][1, 0]
    assert np.isnan(ends[2]).all() and placed.without_pose == [0]  # the end alone is missing


# ---------------------------------------------------------------------------------------------
# odometry and tf read in a sliding window (issue 12): the whole stream's results, bit for bit
# ---------------------------------------------------------------------------------------------


def _stream(rng, kind, n):
    if kind == "uneven":
        stamps = np.cumsum(rng.uniform(0.001, 0.3, n))
    elif kind == "uniform":  # np.gradient then takes its scalar-spacing branch
        stamps = np.arange(n) * 0.25
    elif kind == "stalls":  # repeated stamps and gaps
        stamps = np.cumsum(rng.choice([0.01, 0.5, 0.0], n, p=[0.6, 0.3, 0.1]))
    else:  # slow: most intervals beyond 2/3 of the tolerance, kept for the median
        stamps = np.cumsum(rng.uniform(0.05, 0.15, n))
    yaw = np.cumsum(rng.normal(0, 1.5, n))
    return stamps, (yaw + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("kind", ["uneven", "uniform", "stalls", "slow"])
def test_odometry_index_is_numpy_over_every_sample(kind):
    rng = np.random.default_rng(len(kind))
    for _ in range(25):
        stamps, yaw = _stream(rng, kind, int(rng.integers(2, 200)))
        arrival = np.argsort(stamps + rng.uniform(0, 0.5, stamps.size), kind="stable")
        index = OdometryIndex("/odom", tolerance=0.1)
        for i in arrival:
            index.add(stamps[i], x=0.0, y=0.0, yaw=yaw[i])
        index.finish()
        order = np.argsort(stamps[arrival], kind="stable")  # Odometry.from_records' order
        t, y = stamps[arrival][order], yaw[arrival][order]
        usual = float(np.median(np.diff(t)))
        assert index.max_gap == max(2.0 * 0.1, 3.0 * usual)  # OdometryPoses' gap, main
        with np.errstate(divide="ignore", invalid="ignore"):
            rate = np.abs(np.gradient(np.unwrap(y), t)).max()
        assert index.max_rate == rate or not (math.isfinite(rate) or math.isfinite(index.max_rate))
        assert index.span == (t[0], t[-1]) and index.count == t.size


def test_odometry_index_asks_to_wait_for_far_reordered_stamps():
    from evgrid.streams import OdometryReordered

    index = OdometryIndex("/odom", reorder=1.0)
    for t in (0.0, 1.0, 2.0, 3.0):
        index.add(t, x=0.0, y=0.0, yaw=0.0)
    with pytest.raises(OdometryReordered, match="came after one stamped 3.0"):
        index.add(0.5, x=0.0, y=0.0, yaw=0.0)


def _records(stamps, poses):
    from evgrid.io.bag import StampedPose

    return [StampedPose(float(t), float(x), float(y), float(yaw), "odom", "base_link")
            for t, (x, y, yaw) in zip(stamps, poses)]


@pytest.mark.parametrize("seed", range(6))
def test_lazy_placement_is_place_scans(seed):
    # odometry with stalls, repeats and disorder, tf for the extrinsic and a map frame, two
    # sensors with offsets and end stamps: placing while the samples come, and dropping them
    # behind, gives place_scans' poses over the whole streams, bit for bit
    rng = np.random.default_rng(seed)
    n = 3000
    stamps = np.cumsum(rng.choice([0.01, 0.0, 0.35], n, p=[0.93, 0.02, 0.05]))
    poses = np.stack([np.cumsum(rng.normal(0, 0.01, n)), np.cumsum(rng.normal(0, 0.01, n)),
                      (np.cumsum(rng.normal(0, 0.3, n)) + np.pi) % (2 * np.pi) - np.pi], -1)
    received = stamps + rng.uniform(0, 0.05, n)  # when each message comes
    arrival = np.argsort(received, kind="stable")
    tf_messages = [Transform2D(float(t), "map", "odom", 0.1 * t, 0.0, 0.01 * t)
                   for t in np.arange(stamps[0] - 0.5, stamps[-1], 0.05)]
    tf_messages += [Transform2D(0.0, "base_link", "laser", 0.2, 0.1, 0.5, static=True)]
    specs = [parse_sensor("/front"), parse_sensor("/rear=-0.2,0,3.14159")]
    frames = ["laser", "rear"]
    scan_stamps = [np.sort(rng.uniform(stamps[0] - 1, stamps[-1] + 1, 200)) for _ in specs]
    end_stamps = [s + rng.choice([0.0, 0.05], s.size) for s in scan_stamps]
    stream = StreamParams(fixed_frame="map", time_offsets=("/rear=0.03",))
    offsets = stream.offset_of(specs)
    whole = pose_source(specs, frames, stream, tf=TfBuffer(tf_messages),
                        odometry=Odometry.from_records(
                            "/odom", _records(stamps[arrival], poses[arrival])))
    expected = place_scans(whole, specs, frames, scan_stamps, offsets=offsets,
                           end_stamps=end_stamps)
    index, first = OdometryIndex("/odom"), TfBuffer(tf_messages, cache=0.0)
    for i in arrival:
        index.add(stamps[i], x=poses[i, 0], y=poses[i, 1], yaw=poses[i, 2],
                  frame_id="odom", child_frame_id="base_link")
    index.finish()
    source = pose_source(specs, frames, stream, odometry=index, tf=first.replay())
    placing = LazyPlacement(source, specs, frames, scan_stamps, offsets=offsets,
                            end_stamps=end_stamps)
    feed = sorted([(float(received[i]), k, ("odom", i)) for k, i in enumerate(arrival)]
                  + [(t.stamp + 0.02, n + k, ("tf", t)) for k, t in enumerate(tf_messages)])
    most = 0
    for _, _, (what, item) in feed:
        if what == "odom":
            source.add(stamps[item], *poses[item])
        else:
            source.tf.add(item)
        placing.advance()
        most = max(most, len(source.history))
    got = placing.finish()
    for k in range(2):
        np.testing.assert_array_equal(got.poses[k], expected.poses[k])
        np.testing.assert_array_equal(got.end_poses[k], expected.end_poses[k])
    assert got.without_pose == expected.without_pose and got.without_pose[0] > 0
    assert got.first_gap == expected.first_gap
    assert most < n / 4  # the window: samples between the scans being placed


def test_the_lazy_lag_estimate_is_the_whole_one():
    """As in the test above, the odometry 0.15 s late; fed one odometry message and one scan at
    a time (each scan 20 ms after its last beam) it keeps a window of the odometry and finds
    the estimate the whole stream gives."""
    lag = 0.15
    _, scans = _turning_corridor_scans(time_increment=1e-4)
    t_odom = np.arange(-1.0, 11.0, 0.01) + lag
    t_odom[::7] += 0.003  # uneven
    yaw = 0.6 * np.sin(1.3 * (t_odom - lag))
    whole = estimate_pose_lag(scans, Odometry("/odom", t_odom, np.c_[0 * t_odom, 0 * t_odom, yaw]))
    index = OdometryIndex("/odom")
    for t, y in zip(t_odom, yaw):
        index.add(t, x=0.0, y=0.0, yaw=y)
    index.finish()
    lazy = PoseLagEstimator(index, [s.stamp for s in scans],
                            end_stamps=[s.end_stamp for s in scans])
    events = sorted([(t, 0, k) for k, t in enumerate(t_odom)]
                    + [(s.end_stamp + 0.02, 1, k) for k, s in enumerate(scans)])
    most = 0
    for _, kind, k in events:
        if kind == 0:
            lazy.add_odometry(t_odom[k], yaw[k])
        else:
            lazy.add(scans[k])
        most = max(most, len(lazy._history))
    assert whole is not None and lazy.result() == whole
    assert whole["lag"] == pytest.approx(lag, abs=0.03)
    assert most < 150  # about max_lag + a scan period of 100 Hz odometry, not its 1200
