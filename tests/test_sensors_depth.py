"""Depth images and point clouds to virtual scans (pointcloud_to_laserscan's model)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evgrid.errors import InputFormatError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import (
    depth_image_to_points,
    depth_image_to_scan,
    points_to_scan,
    scan_to_grid,
)

BAND = {
    "min_height": -0.5,
    "max_height": 0.5,
    "angle_min": -math.pi / 4,
    "angle_max": math.pi / 4,
    "angle_increment": math.pi / 8,
    "range_min": 0.2,
    "range_max": 5.0,
}


def pointcloud_to_laserscan_loop(points, *, min_height, max_height, angle_min, angle_max,
                                 angle_increment, range_min, range_max):
    """Line-by-line transcription of PointCloudToLaserScanNode::cloudCallback (use_inf: true)."""
    ranges_size = math.ceil((angle_max - angle_min) / angle_increment)
    ranges = [math.inf] * ranges_size
    for x, y, z in points:
        if math.isnan(x) or math.isnan(y) or math.isnan(z):
            continue
        if z > max_height or z < min_height:
            continue
        rng = math.hypot(x, y)
        if rng < range_min or rng > range_max:
            continue
        angle = math.atan2(y, x)
        if angle < angle_min or angle > angle_max:
            continue
        index = int((angle - angle_min) / angle_increment)
        index = min(index, ranges_size - 1)  # the C++ would read past the end at angle_max
        if rng < ranges[index]:
            ranges[index] = rng
    return np.array(ranges)


# --- points_to_scan ----------------------------------------------------------------------------


def test_points_to_scan_by_hand():
    # Beams at -45, -22.5, 0, 22.5, 45 degrees (nearest binning: 5 beams).
    points = np.array(
        [
            [2.0, 0.0, 0.0],  # beam 2 (0 deg), r 2
            [3.0, 0.1, 0.2],  # beam 2 too (1.9 deg), farther: the closest point wins
            [1.0, 1.0, 0.0],  # beam 4 (45 deg, the angle_max edge), r sqrt 2
            [1.0, -0.4, 0.0],  # beam 1 (-21.8 deg), r 1.077
            [1.0, 0.0, 0.6],  # above the band
            [1.0, 0.0, -0.6],  # below the band
            [0.1, 0.0, 0.0],  # closer than range_min
            [6.0, 0.0, 0.0],  # beyond range_max
            [-1.0, 0.0, 0.0],  # behind, outside the angle range
            [np.nan, 0.0, 0.0],  # no measurement
        ]
    )
    scan = points_to_scan(points, stamp=4.5, frame_id="camera", **BAND)
    expected = [math.inf, math.hypot(1.0, 0.4), 2.0, math.inf, math.sqrt(2.0)]
    np.testing.assert_allclose(scan.ranges, expected)
    assert scan.angle_min == -math.pi / 4 and scan.angle_increment == math.pi / 8
    assert (scan.range_min, scan.range_max) == (0.2, 5.0)
    assert scan.stamp == 4.5 and scan.frame_id == "camera"
    np.testing.assert_allclose(scan.angle_max, math.pi / 4)


def test_points_to_scan_floor_binning_matches_pointcloud_to_laserscan():
    rng = np.random.default_rng(0)
    points = rng.uniform([-1.0, -6.0, -1.0], [7.0, 6.0, 1.0], size=(3000, 3))
    points[rng.random(3000) < 0.05, 1] = np.nan
    for params in (BAND, dict(BAND, angle_increment=0.01, angle_min=-1.0, angle_max=0.7)):
        scan = points_to_scan(points, binning="floor", **params)
        np.testing.assert_array_equal(scan.ranges, pointcloud_to_laserscan_loop(points, **params))
    # 4 = ceil(pi/2 / (pi/8)) beams in floor mode; 5 in nearest mode (beams at both ends).
    assert points_to_scan(points, binning="floor", **BAND).n_beams == 4
    assert points_to_scan(points, **BAND).n_beams == 5


def test_nearest_binning_puts_each_point_on_its_closest_beam():
    rng = np.random.default_rng(1)
    points = np.column_stack(
        (rng.uniform(0.5, 4.0, 500), rng.uniform(-3.0, 3.0, 500), np.zeros(500))
    )
    scan = points_to_scan(points, **BAND)
    bearings = np.arctan2(points[:, 1], points[:, 0])
    ranges = np.hypot(points[:, 0], points[:, 1])
    keep = (np.abs(bearings) <= math.pi / 4) & (ranges >= 0.2) & (ranges <= 5.0)
    for i, angle in enumerate(scan.angles):
        mine = keep & (np.abs(bearings - angle) <= math.pi / 16)
        assert scan.ranges[i] == (ranges[mine].min() if mine.any() else math.inf)


def test_empty_cloud_gives_no_returns():
    scan = points_to_scan(np.zeros((0, 3)), **BAND)
    assert np.isinf(scan.ranges).all() and scan.n_beams == 5


@pytest.mark.parametrize(
    ("change", "error", "message"),
    [
        ({"points": np.zeros((3, 2))}, InputFormatError, r"\(M, 3\)"),
        ({"min_height": 1.0}, ParameterError, "min_height must be <= max_height"),
        ({"angle_max": -math.pi / 4}, ParameterError, "angle_min must be < angle_max"),
        ({"angle_increment": 0.0}, ParameterError, "angle_increment must be > 0"),
        ({"range_min": 6.0}, ParameterError, "range_min < range_max"),
        ({"range_max": math.inf}, ParameterError, "range_max must be finite"),
        ({"max_height": "high"}, ParameterError, "max_height must be a number"),
        ({"binning": "round"}, ParameterError, "binning"),
    ],
)
def test_points_to_scan_refuses_bad_input(change, error, message):
    kwargs = dict(BAND, points=np.zeros((3, 3)))
    kwargs.update(change)
    points = kwargs.pop("points")
    with pytest.raises(error, match=message):
        points_to_scan(points, **kwargs)


# --- depth images ------------------------------------------------------------------------------

INTRINSICS = {"fx": 100.0, "fy": 100.0, "cx": 2.0, "cy": 1.0}


def test_depth_pixels_back_project_into_the_body_frame():
    depth = np.full((3, 5), np.nan, np.float32)
    depth[1, 2] = 2.0  # the principal point: straight ahead
    depth[1, 4] = 1.0  # two pixels right of it: to the right, y < 0
    depth[2, 2] = 3.0  # one pixel below it: below, z < 0
    depth[0, 0] = 0.0  # no measurement
    points = depth_image_to_points(depth, **INTRINSICS)
    # Row-major pixel order: (1, 2), (1, 4), (2, 2). Body (x, y, z) = (d, -(u - cx) d / fx,
    # -(v - cy) d / fy).
    np.testing.assert_allclose(points, [[2.0, 0.0, 0.0], [1.0, -0.02, 0.0], [3.0, 0.0, -0.03]])


def test_uint16_millimetres_and_scale_stride_transform():
    depth = np.zeros((3, 5), np.uint16)
    depth[1, 2] = 1500
    depth[2, 4] = 2000
    np.testing.assert_allclose(depth_image_to_points(depth, **INTRINSICS), [[1.5, 0, 0],
                                                                            [2.0, -0.04, -0.02]])
    np.testing.assert_allclose(
        depth_image_to_points(depth, depth_scale=0.002, **INTRINSICS)[0], [3.0, 0.0, 0.0]
    )
    # stride 2 keeps pixels (0, 0), (0, 2), (0, 4), (2, 0), (2, 2), (2, 4): only (2, 4) is set.
    np.testing.assert_allclose(depth_image_to_points(depth, stride=2, **INTRINSICS),
                               [[2.0, -0.04, -0.02]])
    # Camera 0.5 m above base_link, turned 90 degrees left: forward becomes +y.
    transform = np.array([[0.0, -1.0, 0.0, 0.1], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5],
                          [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(
        depth_image_to_points(depth, transform=transform, **INTRINSICS)[0], [0.1, 1.5, 0.5]
    )


@pytest.mark.parametrize(
    ("depth", "change", "error", "message"),
    [
        (np.zeros(4), {}, InputFormatError, r"\(H, W\)"),
        (np.zeros((2, 2), bool), {}, InputFormatError, "numeric"),
        (np.zeros((2, 2)), {"fx": 0.0}, ParameterError, "fx and fy must be > 0"),
        (np.zeros((2, 2)), {"depth_scale": -1.0}, ParameterError, "depth_scale must be > 0"),
        (np.zeros((2, 2)), {"stride": 0}, ParameterError, "stride"),
        (np.zeros((2, 2)), {"transform": np.eye(3)}, ParameterError, r"\(4, 4\)"),
    ],
)
def test_depth_image_to_points_refuses_bad_input(depth, change, error, message):
    with pytest.raises(error, match=message):
        depth_image_to_points(depth, **dict(INTRINSICS, **change))


def wall_image(distance, *, width=64, height=48, fx=50.0):
    """Depth image of a flat wall facing the camera: every pixel sees it at ``distance``."""
    return np.full((height, width), distance, np.float32), {
        "fx": fx, "fy": fx, "cx": (width - 1) / 2, "cy": (height - 1) / 2,
    }


def test_depth_image_of_a_wall_becomes_a_straight_line_of_returns():
    depth, intrinsics = wall_image(3.0)
    scan = depth_image_to_scan(depth, min_height=-0.05, max_height=0.05, range_min=0.3,
                               range_max=8.0, **intrinsics)
    # Default bearings: the image's horizontal field of view, one pixel apart at the centre.
    half_fov = math.atan(31.5 / 50.0)
    np.testing.assert_allclose(scan.angle_min, -half_fov)
    np.testing.assert_allclose(scan.angle_increment, math.atan(1 / 50.0))
    assert half_fov - scan.angle_increment < scan.angle_max <= half_fov
    assert np.isfinite(scan.ranges).all()
    # A wall at x = 3 is at range 3 / cos(bearing); each beam holds its closest pixel, which is
    # within half a pixel's bearing of the beam.
    lo = 3.0 / np.cos(np.maximum(np.abs(scan.angles) - scan.angle_increment / 2, 0.0))
    hi = 3.0 / np.cos(np.abs(scan.angles) + scan.angle_increment / 2)
    assert ((scan.ranges >= lo - 1e-6) & (scan.ranges <= hi + 1e-6)).all()
    grid = scan_to_grid(scan, GridGeometry(0.1, (60, 40), origin=(0.0, -3.0)), (0.0, 0.0, 0.0))
    # The return lies on the beam's bearing, up to half an increment from its pixel's, so its
    # x is 3 cos(beam) / cos(pixel) in [2.98, 3.01]: columns 29 and 30 of 0.1 m cells.
    occupied = np.argwhere(grid == 100)
    assert set(occupied[:, 1].tolist()) <= {29, 30} and len(occupied) >= 30
    assert (grid[:, :29][grid[:, :29] != -1] == 0).all()  # free in front of it


def test_depth_image_beyond_range_or_missing_clears_up_to_range_max():
    depth, intrinsics = wall_image(9.0)
    depth[:, :10] = np.nan
    scan = depth_image_to_scan(depth, min_height=-1.0, max_height=1.0, range_min=0.3,
                               range_max=8.0, **intrinsics)
    assert np.isinf(scan.ranges).all()
    grid = scan_to_grid(scan, GridGeometry(0.1, (60, 100), origin=(0.0, -3.0)), (0.0, 0.0, 0.0))
    assert (grid != 100).all() and (grid == 0).sum() > 0
    assert (grid[:, 81:] == -1).all()  # nothing beyond range_max = 8 m


def test_height_band_uses_the_transformed_frame():
    # A camera 1 m above the floor: a wall at 3 m seen by the middle rows is at z ~ 1, so a
    # band 0.9..1.1 around the camera's height keeps it and a band 0..0.5 drops it.
    depth, intrinsics = wall_image(3.0)
    lift = np.eye(4)
    lift[2, 3] = 1.0
    common = dict(range_min=0.3, range_max=8.0, transform=lift, **intrinsics)
    seen = depth_image_to_scan(depth, min_height=0.9, max_height=1.1, **common)
    assert np.isfinite(seen.ranges).all()
    low = depth_image_to_scan(depth, min_height=0.0, max_height=0.5, **common)
    # The image spans z = 1 -/+ 3 * 23.5 / 50 = -0.41 .. 2.41, so 0..0.5 holds the bottom rows.
    assert np.isfinite(low.ranges).all()
    floor_band = depth_image_to_scan(depth, min_height=-1.0, max_height=-0.5, **common)
    assert np.isinf(floor_band.ranges).all()
