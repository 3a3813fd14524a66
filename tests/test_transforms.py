"""evgrid.transforms: 2D poses, interpolation with yaw unwrapping, the tf buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from evgrid.errors import InputFormatError
from evgrid.transforms import (
    TfBuffer,
    Transform2D,
    compose,
    interpolate_poses,
    inverse,
    transform_points,
    wrap_angle,
    yaw_from_quaternion,
)

finite = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
poses = st.tuples(finite, finite, angle)


def test_compose_by_hand():
    # a robot at (1, 2) facing +y; a laser 0.5 m ahead of it, facing backwards
    robot = (1.0, 2.0, math.pi / 2)
    laser = (0.5, 0.0, math.pi)
    np.testing.assert_allclose(compose(robot, laser), [1.0, 2.5, -math.pi / 2], atol=1e-12)
    # a point 1 m ahead of the laser is 0.5 m behind the robot: (1, 1.5)
    np.testing.assert_allclose(transform_points(compose(robot, laser), [[1.0, 0.0]]),
                               [[1.0, 1.5]], atol=1e-12)


def test_inverse_by_hand():
    # the world origin, seen from a robot at (2, 0) facing +y, is 2 m to its left (y = +2)
    np.testing.assert_allclose(inverse((2.0, 0.0, math.pi / 2)), [0.0, 2.0, -math.pi / 2],
                               atol=1e-12)


@given(poses, poses)
def test_compose_with_inverse_is_identity(a, b):
    np.testing.assert_allclose(compose(a, inverse(a)), [0, 0, 0], atol=1e-9)
    back = compose(inverse(a), compose(a, b))
    np.testing.assert_allclose(back[:2], b[:2], atol=1e-8)
    assert abs(wrap_angle(back[2] - b[2])) < 1e-8


@given(poses, poses, poses)
def test_compose_is_associative(a, b, c):
    left, right = compose(compose(a, b), c), compose(a, compose(b, c))
    np.testing.assert_allclose(left[:2], right[:2], atol=1e-8)
    assert abs(wrap_angle(left[2] - right[2])) < 1e-8


def test_quaternion_yaw():
    assert yaw_from_quaternion(0, 0, math.sin(1.0), math.cos(1.0)) == pytest.approx(2.0)
    assert yaw_from_quaternion(0, 0, 1.0, 0.0) == pytest.approx(math.pi)


def test_interpolation_unwraps_yaw():
    # from 170 deg to -170 deg the short way is through 180 deg, not through 0
    stamps = [0.0, 1.0]
    out = interpolate_poses(stamps, [[0, 0, math.radians(170)], [2, 4, math.radians(-170)]], 0.5)
    np.testing.assert_allclose(out[:2], [1.0, 2.0])
    assert abs(wrap_angle(out[2] - math.pi)) < 1e-12
    many = interpolate_poses(stamps, [[0, 0, 0], [1, 0, 0]], [0.0, 0.25, 1.0])
    np.testing.assert_allclose(many[:, 0], [0.0, 0.25, 1.0])


def test_interpolation_span_and_tolerance():
    stamps, values = [1.0, 2.0], [[0, 0, 0], [1, 0, 0]]
    np.testing.assert_allclose(interpolate_poses(stamps, values, 2.05, tolerance=0.1), [1, 0, 0])
    span = r"outside the poses' time span \[1.000000, 2.000000\]"
    with pytest.raises(InputFormatError, match=span):
        interpolate_poses(stamps, values, 2.5, tolerance=0.1, what="odom")
    with pytest.raises(InputFormatError, match="finite"):
        interpolate_poses(stamps, [[0, 0, np.nan], [1, 0, 0]], 1.5)
    with pytest.raises(InputFormatError, match="one or more"):
        interpolate_poses([], np.zeros((0, 3)), 1.0)


def _tree():
    return TfBuffer([
        Transform2D(0.0, "map", "odom", 10.0, 0.0, 0.0, static=True),
        Transform2D(0.0, "odom", "base_link", 0.0, 0.0, 0.0),
        Transform2D(2.0, "odom", "base_link", 2.0, 0.0, math.pi / 2),
        Transform2D(0.0, "base_link", "laser", 0.5, 0.0, 0.0, static=True),
        Transform2D(0.0, "base_link", "camera", 0.0, 0.3, math.pi, static=True),
    ])


def test_tf_chain_by_hand():
    tf = _tree()
    # t = 1: base_link at (1, 0) in odom, yaw pi/4; laser 0.5 ahead; odom at x = 10 in map
    c = math.cos(math.pi / 4) * 0.5
    np.testing.assert_allclose(tf.lookup("map", "laser", 1.0), [11.0 + c, c, math.pi / 4],
                               atol=1e-12)
    # between two leaves: the camera seen from the laser (both static on base_link)
    np.testing.assert_allclose(tf.lookup("laser", "camera", 1.0), [-0.5, 0.3, -math.pi],
                               atol=1e-12)
    np.testing.assert_allclose(tf.lookup("laser", "laser", 1.0), [0, 0, 0])
    assert tf.roots() == ["map"] and tf.root("laser") == "map"
    assert tf.is_static("base_link", "camera") and not tf.is_static("map", "laser")


def test_tf_errors_are_one_line():
    tf = _tree()
    with pytest.raises(InputFormatError, match="unknown frame 'lidar' in tf; known frames: "
                       "base_link, camera, laser, map, odom") as err:
        tf.lookup("map", "lidar", 1.0)
    assert "\n" not in str(err.value)
    with pytest.raises(InputFormatError, match="outside"):
        tf.lookup("map", "laser", 5.0)
    tf.add(Transform2D(0.0, "world", "gps", 0, 0, 0, static=True))
    with pytest.raises(InputFormatError, match="not connected"):
        tf.lookup("map", "gps", 1.0)
    with pytest.raises(InputFormatError, match="two parents"):
        tf.add(Transform2D(0.0, "map", "laser", 0, 0, 0))


def test_leading_slashes_are_ignored():
    tf = TfBuffer([Transform2D(0.0, "/odom", "/base", 1.0, 0.0, 0.0, static=True)])
    np.testing.assert_allclose(tf.lookup("odom", "/base", 0.0), [1.0, 0.0, 0.0])
