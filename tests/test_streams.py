"""evgrid.streams: sensor specs, pose sources, scans without a pose, the odometry lag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbag_factory import corridor_ranges

from evgrid.errors import InputFormatError, ParameterError, PoseUnavailableError
from evgrid.sensors import Scan
from evgrid.streams import (
    Odometry,
    OdometryPoses,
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


def test_odometry_lag_is_measured_from_heading_rates():
    """A laser in a corridor turning back and forth (yaw = 0.6 sin(1.3 t)); the odometry stamps
    each pose 0.15 s late. The scans' rotation against the odometry's gives the lag back."""
    lag, rate = 0.15, 12.0
    angles = np.linspace(-2.0, 2.0, 361)
    scans = []
    for k in range(120):
        t = k / rate
        yaw = 0.6 * math.sin(1.3 * t)
        ranges = corridor_ranges((0.1 * t, 0.2, yaw), angles, half_width=1.5)
        scans.append(Scan(ranges, angle_min=-2.0, angle_increment=float(angles[1] - angles[0]),
                          range_min=0.05, range_max=10.0, stamp=t))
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
