"""Scan matching (evgrid.registration): the ICP against its twin and known transforms, the matcher
on simulated corridors, and on the CARMEN log (raw odometry against SLAM-corrected poses)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from reference import align_points_reference

from evgrid.errors import InputFormatError, ParameterError
from evgrid.registration import (
    LocalMap,
    PoseCorrector,
    ScanMatcher,
    ScanMatchParams,
    align_points,
    drift_summary,
    line_features,
    relative_pose_errors,
    voxel_downsample,
)
from evgrid.transforms import compose, interpolate_poses, inverse, transform_points

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
CARMEN = DATA / "carmen" / "intel-corrected.log.gz"
MOVING_BAG = DATA / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag"


def corridor(length=60.0, period=3.0):
    """Wall segments ((x0, y0), (x1, y1)) of a 2.2 m corridor along x with a recess every
    ``period`` m on one side and a pillar edge on the other: the only features along the axis."""
    segments = [((-5.0, -1.0), (length, -1.0)), ((-5.0, 1.2), (length, 1.2))]
    for x in np.arange(0.0, length, period):
        segments += [((x, -1.0), (x, -1.3)), ((x, -1.3), (x + 0.8, -1.3)),
                     ((x + 0.8, -1.3), (x + 0.8, -1.0)), ((x + 1.5, 1.2), (x + 1.5, 1.0))]
    return np.asarray(segments, dtype=np.float64)


def cast(segments, pose, *, beams=768, fov=1.5 * math.pi, range_max=11.0, noise=0.0,
         rng=None, ranges_only=False):
    """Ray-cast a laser at ``pose`` against wall segments: returns (sensor frame), no-returns
    dropped, as :func:`evgrid.sensors.scan_to_points` gives them."""
    pose = np.asarray(pose, dtype=np.float64)
    angles = pose[2] + np.linspace(-fov / 2, fov / 2, beams)
    d = np.column_stack((np.cos(angles), np.sin(angles)))
    start, edge = segments[:, 0], segments[:, 1] - segments[:, 0]
    w = start[None] - pose[:2]
    den = d[:, None, 0] * edge[None, :, 1] - d[:, None, 1] * edge[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * edge[None, :, 1] - w[..., 1] * edge[None, :, 0]) / den
        u = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    r = np.where((u >= 0) & (u <= 1) & (t > 0), t, np.inf).min(axis=1)
    if noise:
        r = r + rng.normal(0.0, noise, r.shape)
    keep = r < range_max
    if ranges_only:
        return np.where(keep, r, np.inf)
    local = angles[keep] - pose[2]
    return np.column_stack((r[keep] * np.cos(local), r[keep] * np.sin(local)))


def cast_scan(segments, pose, *, beams=768, fov=1.5 * math.pi, range_max=11.0):
    """The same laser as an :class:`evgrid.sensors.Scan` (+inf: no return)."""
    from evgrid.sensors import Scan

    ranges = cast(segments, pose, beams=beams, fov=fov, range_max=range_max, ranges_only=True)
    return Scan(ranges, angle_min=-fov / 2, angle_increment=fov / (beams - 1), range_min=0.05,
                range_max=range_max)


def room_map(voxel=0.02):
    """Points of three walls that are not parallel, with their lines."""
    wall = np.arange(0.0, 4.0, 0.01)
    world = np.vstack([
        np.column_stack((wall, np.full(wall.size, 2.0))),
        np.column_stack((np.full(wall.size, 4.0), wall - 1.0)),
        np.column_stack((wall * 0.6 - 1.0, wall * 0.8 - 2.0)),
    ])
    points = voxel_downsample(world, voxel)
    centres, normals, valid, neighbours = line_features(points, 0.2)
    return points, centres, np.where(valid[:, None], normals, 0.0), neighbours >= 3


# --- parameters and small pieces -----------------------------------------------------------

def test_params_defaults_and_checks():
    p = ScanMatchParams()
    assert p.local_map_scans == 10 and p.max_range is None
    for bad in (dict(local_map_scans=0), dict(max_iterations=1.5), dict(point_sigma=0.0),
                dict(huber=-1.0), dict(max_correspondence=math.inf), dict(keyframe_angle=-0.1),
                dict(max_range=0.0), dict(prior_translation_noise=math.nan)):
        with pytest.raises(ParameterError, match=next(iter(bad))):
            ScanMatchParams(**bad)
    with pytest.raises(ParameterError, match="ScanMatchParams"):
        ScanMatcher(params={"huber": 1.0})


def test_voxel_downsample_takes_centroids():
    pts = np.array([[0.01, 0.01], [0.03, 0.05], [0.5, 0.5], [0.52, 0.54], [0.99, 0.0]])
    out = voxel_downsample(pts, 0.1)
    # squares (0, 0), (5, 5), (9, 0): means of (0.01, 0.01)+(0.03, 0.05) and (0.5, 0.5)+(0.52, 0.54)
    assert np.allclose(out, [[0.02, 0.03], [0.51, 0.52], [0.99, 0.0]])
    assert voxel_downsample(np.zeros((0, 2)), 0.1).shape == (0, 2)
    with pytest.raises(ParameterError, match="voxel"):
        voxel_downsample(pts, 0.0)
    with pytest.raises(InputFormatError, match="finite"):
        voxel_downsample([[np.inf, 0.0]], 0.1)


def test_line_features_on_a_line_and_a_blob():
    t = np.linspace(0.0, 1.0, 21)
    line = np.column_stack((t, 0.5 * t))  # direction (2, 1)/sqrt(5): normal ±(-1, 2)/sqrt(5)
    centres, normals, valid, neighbours = line_features(line, 0.2)
    assert valid.all() and (neighbours >= 3).all()
    assert np.abs(normals @ np.array([2.0, 1.0])).max() < 1e-12
    assert np.allclose(np.abs(normals @ (np.array([-1.0, 2.0]) / math.sqrt(5))), 1.0)
    assert np.allclose(centres[10], line[10])  # a symmetric neighbourhood's mean is the point
    blob = np.random.default_rng(1).normal(0.0, 0.05, (30, 2))
    _, _, valid, _ = line_features(blob, 0.2)
    assert not valid.any()  # no direction dominates
    _, _, valid, neighbours = line_features([[0.0, 0.0], [5.0, 5.0], [9.0, 0.0]], 0.2)
    assert not valid.any() and neighbours.tolist() == [1, 1, 1]


# --- the alignment -------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_align_points_equals_its_twin(seed):
    rng = np.random.default_rng(seed)
    points, centres, normals, usable = room_map(voxel=0.15)
    usable = usable & (rng.random(usable.size) > 0.1)
    normals = np.where(rng.random(usable.size)[:, None] > 0.3, normals, 0.0)  # some point rows
    truth = np.array([1.5, 0.2, 0.3])
    scan = transform_points(inverse(truth), points[rng.choice(points.shape[0], 40, replace=False)])
    scan = scan + rng.normal(0.0, 0.01, scan.shape)
    initial = truth + rng.normal(0.0, [0.05, 0.05, 0.03])
    prior = truth + rng.normal(0.0, [0.05, 0.05, 0.03])
    info = np.diag([1.0 / 0.1**2, 1.0 / 0.1**2, 1.0 / 0.05**2])
    kw = dict(prior=prior, prior_information=info, max_correspondence=0.4, point_sigma=0.02,
              huber=1.5, max_iterations=25, map_usable=usable)
    res = align_points(scan, points, centres, normals, initial, **kw)
    pose, matches = align_points_reference(scan, points, centres, normals, initial, **kw)
    assert res.matches == matches
    assert np.abs(res.pose - pose).max() < 1e-9


def test_align_points_recovers_known_transforms():
    points, _, normals, usable = room_map()
    rng = np.random.default_rng(3)
    for _ in range(10):
        truth = np.array([rng.uniform(0.5, 2.5), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1)])
        scan = transform_points(inverse(truth), points)
        start = truth + rng.uniform(-1, 1, 3) * [0.1, 0.1, 0.05]
        # Lines through the map points themselves: at the truth every residual is then zero
        # (the neighbourhood centres near a corner sit a few micrometres off the wall).
        res = align_points(scan, points, points, normals, start, map_usable=usable,
                           tolerance=(1e-10, 1e-11), max_iterations=100)
        assert res.converged and res.matches == scan.shape[0]
        # The scan is the map moved by a known rigid transform, so the answer is that transform.
        assert np.abs(res.pose - truth).max() < 1e-7
        assert res.rms < 1e-7


def test_align_points_keeps_the_prior_where_the_scan_says_nothing():
    x = np.arange(-3.0, 3.0, 0.02)
    wall = np.column_stack((x, np.full(x.size, 1.0)))  # one wall: nothing fixes x
    centres, normals, valid, neighbours = line_features(wall, 0.2)
    normals = np.where(valid[:, None], normals, 0.0)
    truth = np.array([0.0, 0.0, 0.0])
    scan = transform_points(inverse(truth), wall[(wall[:, 0] > -2) & (wall[:, 0] < 2)])
    prior = np.array([0.07, 0.04, 0.0])
    info = np.diag([100.0, 100.0, 400.0])
    res = align_points(scan, wall, centres, normals, prior, prior=prior, prior_information=info,
                       map_usable=neighbours >= 3)
    assert res.pose[0] == pytest.approx(0.07, abs=1e-9)  # along the wall: the prior's
    assert abs(res.pose[1]) < 1e-5  # across it: the scan's (2500 per point against 100)
    plain = align_points(scan, wall, centres, normals, prior, map_usable=neighbours >= 3)
    assert plain.pose[0] == pytest.approx(0.07, abs=1e-9)  # no information along: no move


def test_align_points_resists_a_cluster_of_outliers():
    points, centres, normals, usable = room_map()
    truth = np.array([2.0, 0.0, 0.1])
    scan = transform_points(inverse(truth), points)
    person = np.random.default_rng(0).normal([2.5, 1.7], 0.05, (60, 2))  # near the top wall
    cluttered = np.vstack((scan, transform_points(inverse(truth), person)))
    start = truth + [0.05, 0.05, 0.02]
    res = align_points(cluttered, points, centres, normals, start, map_usable=usable)
    plain = align_points(cluttered, points, centres, normals, start, map_usable=usable,
                         huber=1e6)  # least squares: the person pulls with all her weight
    error = np.abs(res.pose - truth)
    assert error[:2].max() < 0.02 and error[2] < 0.005
    assert error[:2].max() < 0.5 * np.abs(plain.pose - truth)[:2].max()


def test_align_points_checks_its_inputs():
    points, centres, normals, _ = room_map()
    with pytest.raises(InputFormatError, match="points must be an"):
        align_points(np.zeros((3, 3)), points, centres, normals, (0, 0, 0))
    with pytest.raises(InputFormatError, match="one row each"):
        align_points(points, points, centres[:-1], normals, (0, 0, 0))
    with pytest.raises(InputFormatError, match="initial pose"):
        align_points(points, points, centres, normals, (0, math.nan, 0))
    with pytest.raises(InputFormatError, match="prior_information"):
        align_points(points, points, centres, normals, (0, 0, 0), prior_information=np.eye(2))
    with pytest.raises(InputFormatError, match="map_usable"):
        align_points(points, points, centres, normals, (0, 0, 0), map_usable=[True])
    with pytest.raises(ParameterError, match="huber"):
        align_points(points, points, centres, normals, (0, 0, 0), huber=0.0)
    empty = align_points(points, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)),
                         (1.0, 2.0, 0.5), prior_information=np.eye(3))
    assert empty.matches == 0 and empty.pose.tolist() == [1.0, 2.0, 0.5]


# --- the matcher ---------------------------------------------------------------------------

def _walk(n=120, step=0.13):
    """A robot driving the corridor, weaving a little, and odometry 3 % long that turns
    0.1 degree too many each scan."""
    k = np.arange(n)
    truth = np.column_stack((step * k, 0.1 * np.sin(k / 15.0), 0.05 * np.cos(k / 10.0)))
    motion = compose(inverse(truth[:-1]), truth[1:])
    motion[:, :2] *= 1.03
    motion[:, 2] += math.radians(0.1)
    odom = [truth[0]]
    for m in motion:
        odom.append(compose(odom[-1], m))
    return truth, np.asarray(odom)


def test_matcher_refines_drifting_odometry_in_a_corridor():
    walls = corridor()
    rng = np.random.default_rng(0)
    truth, odom = _walk()
    matcher = ScanMatcher()
    out = [matcher.match(cast(walls, t, noise=0.01, rng=rng), o) for t, o in zip(truth, odom)]
    est = np.array([r.pose for r in out])
    assert all(r.matched for r in out[1:]) and matcher.n_rejected == 0
    drift_odom = drift_summary(odom, truth)
    drift_est = drift_summary(est, truth)
    assert drift_odom["final_translation_m"] > 0.4 and drift_odom["final_rotation_rad"] > 0.2
    assert drift_est["final_translation_m"] < 0.05 and drift_est["final_rotation_rad"] < 0.005


def test_matcher_alone_is_laser_odometry():
    walls = corridor()
    rng = np.random.default_rng(1)
    truth, _ = _walk()
    matcher = ScanMatcher()
    est = np.array([matcher.match(cast(walls, t, noise=0.01, rng=rng)).pose for t in truth])
    assert est[0].tolist() == [0.0, 0.0, 0.0]  # laser odometry starts at the origin
    placed = compose(truth[0], est)  # the true start, to compare in the world
    assert np.abs(placed[:, :2] - truth[:, :2]).max() < 0.1
    t, r = relative_pose_errors(est, truth)
    assert np.median(t) < 0.01 and np.median(r) < math.radians(0.2)


def test_matcher_is_deterministic_and_resets():
    walls = corridor(length=20.0)
    truth, odom = _walk(n=30)
    scans = [cast(walls, t, noise=0.01, rng=np.random.default_rng(k)) for k, t in
             enumerate(truth)]
    runs = []
    matcher = ScanMatcher()
    for _ in range(2):
        matcher.reset()
        runs.append(np.array([matcher.match(s, o).pose for s, o in zip(scans, odom)]))
    assert np.array_equal(runs[0], runs[1])
    assert np.array_equal(runs[0], np.array([ScanMatcher().match(scans[0], odom[0]).pose] +
                                            list(runs[0][1:])))


def test_a_robot_standing_still_keeps_one_key_scan():
    walls = corridor(length=20.0)
    rng = np.random.default_rng(2)
    matcher = ScanMatcher()
    pose = np.array([3.0, 0.0, 0.2])
    out = [matcher.match(cast(walls, pose, noise=0.01, rng=rng), pose) for _ in range(20)]
    assert [r.keyframe for r in out] == [True] + [False] * 19
    assert len(matcher.map) == 1
    assert np.abs(np.array([r.pose for r in out]) - pose).max() < 0.005


def test_local_map_keeps_the_newest_scans():
    local = LocalMap(2, voxel=0.05, normal_radius=0.2)
    for x in (0.0, 10.0, 20.0):
        local.add(np.column_stack((np.linspace(x, x + 1, 50), np.zeros(50))))
    assert len(local) == 2 and local.points[:, 0].min() >= 10.0
    assert local.usable.all() and np.allclose(np.abs(local.normals[:, 1]), 1.0)
    local.clear()
    assert len(local) == 0 and local.points.shape == (0, 2) and local.tree is None


def test_matcher_checks_its_inputs():
    matcher = ScanMatcher()
    with pytest.raises(InputFormatError, match="scan points"):
        matcher.match(np.array([[0.0, np.nan]]))
    with pytest.raises(InputFormatError, match="odometry pose"):
        matcher.match(np.zeros((5, 2)), (0.0, 0.0))


def test_matcher_max_range_drops_far_returns():
    walls = corridor(length=20.0)
    scan = cast(walls, (2.0, 0.0, 0.0))
    matcher = ScanMatcher(ScanMatchParams(max_range=3.0))
    matcher.match(scan, (2.0, 0.0, 0.0))
    assert np.hypot(*(matcher.map.points - [2.0, 0.0]).T).max() <= 3.0 + 0.05


# --- the pose stage of the front ends ------------------------------------------------------

def test_pose_corrector_moves_every_sensor_rigidly_and_reports_the_drift():
    walls = corridor(length=20.0)
    truth, odom = _walk(n=40)
    rear = (-0.5, 0.0, 3.0)  # a second sensor, 0.5 m behind the first, turned nearly around
    corrector = PoseCorrector()
    refined, given = [], []
    for t, o in zip(truth, odom):
        poses = [o, compose(o, rear)]
        out = corrector.correct([cast_scan(walls, t), None], [poses[0], None])
        assert out[1] is None
        refined.append(out[0])
        given.append(o)
    # A fresh corrector on the same scans gives the same first-sensor poses, and the second
    # sensor keeps its place on the robot.
    again = PoseCorrector()
    for k, (t, o) in enumerate(zip(truth, odom)):
        out = again.correct([cast_scan(walls, t), cast_scan(walls, compose(t, rear))],
                            [o, compose(o, rear)])
        assert np.array_equal(out[0], refined[k])
        assert np.allclose(compose(inverse(out[0]), out[1]), rear)
        assert np.allclose(compose(again.correction, compose(o, rear)), out[1])
    summary = corrector.summary()
    expected = drift_summary(np.array(refined), np.array(given))
    assert summary["mode"] == "refined odometry" and summary["scans"] == 40
    assert summary["matched"] == 39  # the first scan starts the map
    for key in ("final_translation_m", "final_rotation_rad", "max_translation_m",
                "max_rotation_rad", "path_length_m", "translation_per_metre"):
        assert summary[key] == pytest.approx(expected[key], abs=1e-12), key
    # the odometry ran 3 % long and turned 0.1 degree too many per scan; the drift says so
    assert summary["final_rotation_rad"] == pytest.approx(math.radians(0.1) * 39, rel=0.1)


def test_pose_corrector_alone_is_laser_odometry_from_the_static_places():
    walls = corridor(length=20.0)
    truth, _ = _walk(n=30)
    place = (0.3, 0.1, 0.2)  # the sensor on a robot that stands at the origin, as far as it knows
    corrector = PoseCorrector(laser_odometry=True)
    out = np.array([corrector.correct([cast_scan(walls, compose(t, place))], [place])[0]
                    for t in truth])
    assert out[0].tolist() == pytest.approx(list(place))
    moved = compose(inverse(out[0]), out)
    expected = compose(inverse(compose(truth[0], place)), compose(truth, place))
    assert np.abs(moved - expected)[:, :2].max() < 0.03
    summary = corrector.summary()
    assert summary["mode"] == "laser odometry"
    # against the static place: how far the robot went (29 steps of about 0.13 m along x)
    went = compose(inverse(compose(truth[0], place)), compose(truth[-1], place))
    assert summary["final_translation_m"] == pytest.approx(math.hypot(*went[:2]), abs=0.03)
    with pytest.raises(InputFormatError, match="first sensor"):
        corrector.correct([None], [place])


def test_pose_corrector_deskews_the_first_sensors_returns():
    from evgrid.sensors import Scan

    walls = corridor(length=20.0)
    beams, fov = 768, 1.5 * math.pi
    angles = np.linspace(-fov / 2, fov / 2, beams)

    def swept(start, end):
        """A scan taken while the sensor moves from start (beam 0) to end (the last beam)."""
        motion = compose(inverse(start), end)
        ranges = np.full(beams, np.inf)
        for i, a in enumerate(angles):
            f = i / (beams - 1)
            pose = compose(start, f * motion)
            ray = cast(walls, compose(pose, (0.0, 0.0, a)), beams=1, fov=0.0, ranges_only=True)
            ranges[i] = ray[0]
        return Scan(ranges, angle_min=-fov / 2, angle_increment=fov / (beams - 1),
                    range_min=0.05, range_max=11.0, time_increment=0.1 / beams)

    poses = [np.array([2.0 + 0.3 * k, 0.0, 0.4 * k]) for k in range(4)]  # 0.3 m and 23° a sweep
    ends = [compose(p, (0.3, 0.0, 0.4)) for p in poses]
    scans = [swept(p, e) for p, e in zip(poses, ends)]
    with_ends, without = PoseCorrector(), PoseCorrector()
    for scan, pose, end in zip(scans, poses, ends):
        fixed = with_ends.correct([scan], [pose], end_poses=[end])[0]
        skewed = without.correct([scan], [pose])[0]
    # Exact poses stay where they are (to the 5 cm map squares' millimetres); matching the
    # skewed returns moves them by about 10 cm and 5 degrees.
    assert np.abs(fixed - poses[-1])[:2].max() < 0.005 and abs(fixed[2] - poses[-1][2]) < 1e-3
    assert np.abs(skewed - poses[-1])[:2].max() > 0.05 and abs(skewed[2] - poses[-1][2]) > 0.05


# --- summaries -----------------------------------------------------------------------------

def test_relative_pose_errors_ignore_the_frame():
    truth, odom = _walk(n=20)
    moved = compose(np.array([5.0, -3.0, 1.0]), odom)  # the same trajectory in another frame
    t1, r1 = relative_pose_errors(odom, truth)
    t2, r2 = relative_pose_errors(moved, truth)
    assert np.allclose(t1, t2) and np.allclose(r1, r2)
    # each step is 3 % long: 0.03 * 0.13 m (the sideways weave adds a little)
    assert np.median(t1) == pytest.approx(0.03 * 0.13, rel=0.05)
    assert np.allclose(r1, math.radians(0.1))
    t5, _ = relative_pose_errors(odom, truth, step=5)
    assert t5.shape == (15,)
    with pytest.raises(InputFormatError, match="same scans"):
        relative_pose_errors(odom[:-1], truth)
    with pytest.raises(ParameterError, match="step"):
        relative_pose_errors(odom, truth, step=0)


def test_drift_summary_by_hand():
    odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    refined = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1], [2.0, 0.3, 0.1]])
    d = drift_summary(compose((1.0, 1.0, 0.5), refined), compose((-4.0, 2.0, -1.0), odom))
    assert d["scans"] == 3
    # refined path: 1 + hypot(1, 0.3); final offset (0, 0.3) and 0.1 rad; largest the same
    assert d["path_length_m"] == pytest.approx(1.0 + math.hypot(1.0, 0.3))
    assert d["final_translation_m"] == pytest.approx(0.3)
    assert d["final_rotation_rad"] == pytest.approx(0.1)
    assert d["max_translation_m"] == pytest.approx(0.3)
    assert d["translation_per_metre"] == pytest.approx(0.3 / (1.0 + math.hypot(1.0, 0.3)))
    one = drift_summary([[1.0, 2.0, 0.0]], [[0.0, 0.0, 0.0]])
    assert one["final_translation_m"] == 0.0 and one["path_length_m"] == 0.0
    with pytest.raises(InputFormatError, match="same scans"):
        drift_summary(np.zeros((0, 3)), np.zeros((0, 3)))


# --- real recordings -----------------------------------------------------------------------

@pytest.mark.realdata
@pytest.mark.slow
def test_carmen_odometry_moves_toward_the_corrected_poses():
    """Intel Research Lab: scan matching from the raw ODOM poses halves (at least) the error of
    the relative poses between consecutive scans against the SLAM-corrected FLASER poses."""
    if not CARMEN.is_file():
        pytest.skip("../shared/data/carmen is absent")
    from evgrid.io.carmen import read_carmen
    from evgrid.sensors import scan_to_points

    log = read_carmen(CARMEN, limit=300)
    # The ODOM lines at each scan's stamp (the robot frame: the front laser's offset is 0 here).
    odom = interpolate_poses(log.odom_stamps, log.odom, log.stamps, tolerance=10.0)
    matcher = ScanMatcher()
    est = np.array([matcher.match(scan_to_points(s), o).pose for s, o in zip(log.scans, odom)])
    t_raw, r_raw = relative_pose_errors(odom, log.laser_poses)
    t_est, r_est = relative_pose_errors(est, log.laser_poses)
    assert np.median(t_est) < 0.5 * np.median(t_raw)
    assert np.median(r_est) < 0.5 * np.median(r_raw)
    assert np.percentile(t_est, 90) < np.percentile(t_raw, 90)
    assert matcher.n_rejected <= 3


@pytest.mark.realdata
@pytest.mark.slow
def test_moving_bag_laser_odometry_follows_the_odometry():
    """The wheelchair: laser odometry alone, against /odom (not ground truth: its own drift is
    unknown), step by step."""
    if not MOVING_BAG.is_file():
        pytest.skip("../shared/data/leg_tracker_benchmarks is absent")
    from evgrid.io.bag import read_topic
    from evgrid.sensors import scan_to_points

    scans = read_topic(MOVING_BAG, "/scan")[:150]
    odom = read_topic(MOVING_BAG, "/odom")
    o_stamps = np.array([o.stamp for o in odom])
    stamps = np.array([s.stamp for s in scans])
    scans = [s for s, t in zip(scans, stamps) if t >= o_stamps[0]]
    laser_on_robot = (0.850326, 0.235214, 0.734547)  # tf base_link -> left_laser
    sensor = compose(interpolate_poses(o_stamps, [[o.x, o.y, o.yaw] for o in odom],
                                       [s.stamp for s in scans]), laser_on_robot)
    matcher = ScanMatcher()
    est = np.array([matcher.match(scan_to_points(s)).pose for s in scans])
    t, r = relative_pose_errors(est, sensor)
    assert np.median(t) < 0.02 and np.median(r) < math.radians(0.3)


# --- the front ends: evgrid run --scan-matching (the node: tests/test_ros.py) ----------------

def test_scan_match_corrects_the_steps_of_every_sensor():
    from evgrid.streams import scan_match

    walls = corridor(length=20.0)
    truth, odom = _walk(n=20)
    rear = (-0.5, 0.0, 3.0)
    front_scans = [cast_scan(walls, t) for t in truth]
    rear_scans = [cast_scan(walls, compose(t, rear)) for t in truth[::2]]  # at half the rate
    poses = [odom.copy(), compose(odom[::2], rear)]
    poses[1][3] = np.nan  # a rear scan without a pose: not used, not changed
    steps = np.column_stack((np.arange(20), np.where(np.arange(20) % 2 == 0,
                                                     np.arange(20) // 2, -1)))
    corrected, ends, summary = scan_match([front_scans, rear_scans], poses, steps,
                                          laser_odometry=False)
    assert ends is None
    assert corrected[0] is not poses[0] and np.isnan(corrected[1][3]).all()
    expected = np.array([PoseCorrector().correct([s], [o])[0] for s, o in
                         zip(front_scans[:1], odom[:1])])
    assert np.array_equal(corrected[0][:1], expected)
    for k in (0, 2, 4, 8):  # the rear sensor keeps its place on the robot
        assert np.allclose(compose(inverse(corrected[0][2 * k // 2]), corrected[1][k // 2]),
                           rear)
    assert summary["mode"] == "refined odometry" and summary["scans"] == 20
    assert drift_summary(corrected[0], truth)["final_translation_m"] < 0.02
    # the poses at the scans' ends move with their scans
    end_poses = [compose(p, (0.01, 0.0, 0.002)) for p in poses]
    moved, ends, _ = scan_match([front_scans, rear_scans], poses, steps, end_poses=end_poses,
                                laser_odometry=False)
    for k in (0, 1):
        ok = np.isfinite(moved[k]).all(axis=1)
        assert np.allclose(compose(inverse(moved[k][ok]), ends[k][ok]), (0.01, 0.0, 0.002))
    with pytest.raises(InputFormatError, match="first sensor"):
        scan_match([front_scans, rear_scans], poses, np.array([[-1, 0]]), laser_odometry=False)


def test_evgrid_run_scan_matching_on_a_synthetic_robot(tmp_path):
    """With a pose source (odometry or tf) scan matching refines it by default, exactly as
    --scan-matching does; --no-scan-matching turns it off; a laser-only recording (no odometry,
    no tf) is not matched unless asked, and then the scans are the only motion source."""
    from rosbag_factory import moving_robot_messages, write_recording

    from evgrid.cli import main
    from evgrid.io import STATE_TOPIC, Recording

    path = tmp_path / "moving.bag"
    messages, _ = moving_robot_messages(path, steps=30)
    write_recording(path, messages)
    laser_only = tmp_path / "laser.bag"
    write_recording(laser_only, [m for m in messages if m[0] == "/scan"])
    runs = {}
    for name, bag, extra in (("default", path, ["--odom", "/odom"]),
                             ("matched", path, ["--odom", "/odom", "--scan-matching"]),
                             ("off", path, ["--odom", "/odom", "--no-scan-matching"]),
                             ("tf", path, []),
                             ("laser", laser_only, []),
                             ("laser odometry", laser_only, ["--scan-matching"])):
        out = tmp_path / name
        assert main(["run", str(bag), "--sensor", "/scan", "--resolution", "0.1", "--size", "8",
                     *extra, "--out", str(out)]) == 0
        runs[name] = json.loads((out / "run.json").read_text())
    matched = runs["matched"]
    assert "scan_matching" not in runs["off"]
    assert runs["off"]["pose_source"] == "odometry /odom"
    assert runs["off"]["pose_correction"] == {"scan_matching": False, "option": "off"}
    assert matched["pose_source"] == ("odometry /odom, corrected by scan matching "
                                      "(refined odometry)")
    assert matched["pose_correction"] == {"scan_matching": True, "option": "on"}
    # the default with odometry is --scan-matching, output for output
    assert runs["default"]["pose_correction"] == {"scan_matching": True, "option": "default"}
    assert runs["default"]["pose_source"] == matched["pose_source"]
    assert runs["default"]["scan_matching"] == matched["scan_matching"]
    for name in ("objects.csv", "tracks.csv", "evgrid.bag"):
        assert (tmp_path / "default" / name).read_bytes() == (
            tmp_path / "matched" / name).read_bytes(), name
    assert (tmp_path / "default" / "objects.csv").read_bytes() != (
        tmp_path / "off" / "objects.csv").read_bytes()
    # tf alone is a pose source too
    assert runs["tf"]["pose_source"] == "tf, corrected by scan matching (refined odometry)"
    assert runs["tf"]["pose_correction"] == {"scan_matching": True, "option": "default"}
    assert runs["tf"]["scan_matching"]["mode"] == "refined odometry"
    # no odometry, no tf: a static robot, not matched by default (laser-only runs unchanged)
    assert runs["laser"]["pose_source"] == "static robot at the fixed frame's origin"
    assert runs["laser"]["pose_correction"] == {"scan_matching": False, "option": "default"}
    assert "scan_matching" not in runs["laser"]
    assert runs["laser odometry"]["scan_matching"]["mode"] == "laser odometry"
    assert runs["laser odometry"]["pose_correction"] == {"scan_matching": True, "option": "on"}
    drift = matched["scan_matching"]
    assert drift["mode"] == "refined odometry" and drift["scans"] == 30
    assert drift["matched"] == 29
    # The factory's corridor is the same everywhere along x: the crossing person is the only
    # feature along it, and the match follows her (a limit of scan matching the README states).
    # Across the corridor and in heading the walls hold the exact odometry.
    assert drift["final_rotation_rad"] < 0.005
    with Recording(tmp_path / "matched" / "evgrid.bag") as rec:
        origins = np.array([s.geometry.origin for s in rec.read(STATE_TOPIC)])
    assert np.all(origins[:, 1] == origins[0, 1]) and origins[-1, 0] > origins[0, 0]


@pytest.mark.realdata
def test_evgrid_run_laser_odometry_on_a_robot_standing_still(tmp_path):
    """The two-laser recording: no odometry, no tf (a static robot): scan matching is laser
    odometry, and the robot stays where it stands."""
    from evgrid.cli import main

    two_lasers = DATA / "obstacle_detector" / "scans_demo.bag"
    if not two_lasers.is_file():
        pytest.skip("../shared/data is absent")
    out = tmp_path / "two"
    assert main(["run", str(two_lasers), "--sensor", "/front_scan=0.23565,-0.0005,0",
                 "--sensor", "/rear_scan=-0.23832,0.00542,3.141592", "--fixed-frame", "robot",
                 "--scan-matching", "--max-steps", "40", "--out", str(out)]) == 0
    drift = json.loads((out / "run.json").read_text())["scan_matching"]
    assert drift["mode"] == "laser odometry" and drift["scans"] == 40
    assert drift["matched"] == 39
    # a person walks past; the robot does not move (the path sums a millimetre of jitter a step)
    assert drift["final_translation_m"] < 0.02 and drift["max_translation_m"] < 0.05
    assert drift["path_length_m"] < 0.15


@pytest.mark.realdata
@pytest.mark.slow
def test_evgrid_run_scan_matching_flags_less_on_the_moving_bag(tmp_path):
    """The wheelchair: scan-matched odometry (the default with --odom) flags fewer objects than
    /odom alone (--no-scan-matching; the README quotes the whole file)."""
    from evgrid.cli import main

    if not MOVING_BAG.is_file():
        pytest.skip("../shared/data/leg_tracker_benchmarks is absent")
    objects = {}
    for name, extra in (("plain", ["--no-scan-matching"]), ("matched", [])):
        out = tmp_path / name
        assert main(["run", str(MOVING_BAG), "--sensor", "/scan", "--odom", "/odom",
                     "--max-steps", "60", *extra, "--out", str(out)]) == 0
        summary = json.loads((out / "run.json").read_text())
        objects[name] = summary["objects"]["recently_occupied"]
    assert objects["matched"] < 0.85 * objects["plain"]
    assert summary["scan_matching"]["max_translation_m"] < 0.3


@pytest.mark.realdata
@pytest.mark.slow
def test_evgrid_run_scan_matching_on_the_carmen_odometry(tmp_path):
    """The Intel lab from its raw ODOM lines: scan matching removes most of the false flags
    (measured on the first 150 steps: 88 recently occupied objects against 676)."""
    from evgrid.cli import main

    if not CARMEN.is_file():
        pytest.skip("../shared/data/carmen is absent")
    objects = {}
    for name, extra in (("odom", ["--no-scan-matching"]), ("matched", [])):
        out = tmp_path / name
        assert main(["run", str(CARMEN), "--odom", "ODOM", "--max-steps", "150", *extra,
                     "--out", str(out)]) == 0
        summary = json.loads((out / "run.json").read_text())
        objects[name] = summary["objects"]["recently_occupied"]
    assert objects["matched"] < 0.3 * objects["odom"]
    assert summary["scan_matching"]["mode"] == "refined odometry"
    assert summary["scan_matching"]["matched"] == 149
