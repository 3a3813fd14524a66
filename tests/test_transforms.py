"""evgrid.transforms: 2D poses, interpolation with yaw unwrapping, the tf buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from evgrid.errors import InputFormatError, PoseUnavailableError
from evgrid.transforms import (
    PoseHistory,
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


# ---------------------------------------------------------------------------------------------
# sliding windows of samples (issue 12): the results of every sample, bit for bit
# ---------------------------------------------------------------------------------------------


def _outcome(lookup, *args, **kwargs):
    """A lookup's pose, or its error's class and message (for comparing two lookups)."""
    try:
        return lookup(*args, **kwargs).tolist()
    except InputFormatError as err:  # PoseUnavailableError too
        return type(err).__name__, str(err)


def _random_stream(rng, n):
    """Stamps with repeats, long gaps and small disorder; yaw that wraps around often."""
    stamps = np.cumsum(rng.choice([0.01, 0.02, 0.0, 0.4], n, p=[0.5, 0.3, 0.1, 0.1]))
    arrival = np.argsort(stamps + rng.uniform(0, 0.03, n), kind="stable")
    yaw = wrap_angle(np.cumsum(rng.normal(0, 2.0, n)))
    return stamps, np.stack([rng.normal(size=n), rng.normal(size=n), yaw], -1), arrival


@pytest.mark.parametrize("seed", range(40))
def test_pose_history_is_interpolate_poses_over_every_sample(seed):
    rng = np.random.default_rng(seed)
    stamps, poses, arrival = _random_stream(rng, int(rng.integers(1, 300)))
    history = PoseHistory(what="odometry")
    for i in arrival:
        history.add(stamps[i], *poses[i])
    for query in np.sort(rng.uniform(stamps[0] - 0.3, stamps[-1] + 0.3, 60)):
        history.forget(query - rng.uniform(0, 0.05))  # what is kept: the samples from query on
        expected = _outcome(interpolate_poses, stamps[arrival], poses[arrival], query,
                            tolerance=0.1, max_gap=0.2, what="odometry")
        assert _outcome(history.lookup, query, tolerance=0.1, max_gap=0.2) == expected
    assert len(history) <= max(2, np.sum(stamps >= query - 0.05) + 1)


def test_pose_history_refuses_what_it_dropped():
    history = PoseHistory(what="odom")
    for t in range(10):
        history.add(float(t), float(t), 0.0, 0.0)
    history.forget(6.5)
    assert len(history) == 4  # 6 (the newest before 6.5), 7, 8, 9
    with pytest.raises(PoseUnavailableError, match="older than the samples kept"):
        history.lookup(5.0, tolerance=0.1)
    with pytest.raises(InputFormatError, match="came after the history before"):
        history.add(3.0, 0.0, 0.0, 0.0)
    assert not history.accepts(6.0) and history.accepts(6.5)


def _old_tf_edge(samples, stamp, tolerance, what):
    """The tf edge as evgrid read it before issue 12: every sample, sorted by (stamp, x, y,
    yaw); a re-published static link (every sample equal) holds from its first stamp."""
    samples = np.asarray(samples, dtype=np.float64)
    samples = samples[np.lexsort(samples.T[::-1])]
    change = np.abs(samples[:, 1:] - samples[0, 1:])
    change[:, 2] = np.abs(wrap_angle(samples[:, 3] - samples[0, 3]))
    if len(samples) >= 2 and change.max() <= 1e-6 and stamp >= samples[0, 0] - tolerance:
        return samples[0, 1:].copy()
    return interpolate_poses(samples[:, 0], samples[:, 1:], stamp, tolerance=tolerance, what=what)


@pytest.mark.parametrize("seed", range(12))
def test_tf_buffer_in_a_window_is_the_whole_buffer(seed):
    # a moving edge (disorder, repeats, wrapping yaw), a static link re-published on /tf with
    # float noise, and /tf_static: the whole buffer is the old one, and a replay fed one
    # message at a time and forgetting behind the lookups gives the same bits
    rng = np.random.default_rng(seed)
    stamps, poses, arrival = _random_stream(rng, 200)
    moving = [Transform2D(float(stamps[i]), "odom", "base", *poses[i]) for i in arrival]
    held = [Transform2D(float(t), "base", "laser", 0.5 + 1e-8 * rng.normal(), 0.1, -math.pi)
            for t in np.arange(stamps[0] + 0.05, stamps[-1] - 0.5, 0.1)]
    static = [Transform2D(0.0, "laser", "sonar", 0.1, 0.0, 0.3, static=True)]
    messages = sorted(moving + held, key=lambda t: t.stamp + rng.uniform(0, 0.02)) + static
    whole = TfBuffer(messages, tolerance=0.1)
    queries = np.sort(rng.uniform(stamps[0] - 0.3, stamps[-1] + 0.3, 80))
    for query in queries[::4]:
        base = _outcome(_old_tf_edge, [(t.stamp, t.x, t.y, t.yaw) for t in moving], query, 0.1,
                        "tf 'odom' -> 'base'")
        laser = _outcome(_old_tf_edge, [(t.stamp, t.x, t.y, t.yaw) for t in held], query, 0.1,
                         "tf 'base' -> 'laser'")
        assert _outcome(whole._edge, "base", query) == base
        assert _outcome(whole._edge, "laser", query) == laser
    first = TfBuffer(messages, tolerance=0.1, cache=0.0)  # a first reading keeps no samples
    assert first.samples <= 4
    replay, pending, most = first.replay(), list(queries), 0
    for t in [*static, *messages]:
        replay.add(t)
        while pending and replay.settled("odom", "sonar", pending[0]):
            query = pending.pop(0)
            assert _outcome(replay.lookup, "odom", "sonar", query) == _outcome(
                whole.lookup, "odom", "sonar", query)
            if pending:
                replay.forget(pending[0])
        most = max(most, replay.samples)
    assert not pending
    assert most < 0.5 * len(moving)  # a window, not the edge


def test_tf_buffer_cache_keeps_seconds_per_edge():
    tf = TfBuffer(tolerance=0.1, cache=2.0)
    for k in range(1000):
        tf.add(Transform2D(k * 0.01, "odom", "base", k * 0.01, 0.0, 0.0))
        tf.add(Transform2D(k * 0.1, "base", "wheel", 0.0, k * 0.1, 0.0))
    assert tf.samples <= (201 + 1) + (21 + 1)  # 2 s of each edge, and one before
    assert tf.lookup("odom", "base", 9.0)[0] == pytest.approx(9.0)
    with pytest.raises(PoseUnavailableError, match="older than the samples kept"):
        tf.lookup("odom", "base", 5.0)
