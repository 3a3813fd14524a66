"""2D rigid transforms: poses ``(x, y, yaw)``, composition, interpolation, and a small tf buffer.

A pose ``(x, y, yaw)`` places a child frame in a parent frame: a point ``p`` given in the child
frame is ``R(yaw) @ p + (x, y)`` in the parent frame. ``compose(a, b)`` is the pose of ``b``'s child
in ``a``'s parent (``a`` maps child→parent first, so ``compose(T_world_robot, T_robot_laser)`` is
``T_world_laser``), and ``inverse(a)`` swaps parent and child.

Everything here is pure: arrays in, arrays out, no files. The tf buffer resolves a chain of
transforms between two frames of a tree built from ``/tf`` and ``/tf_static`` messages (already
converted to plain :class:`Transform2D` records by :mod:`evgrid.io.bag`).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from evgrid.errors import InputFormatError, PoseUnavailableError

__all__ = [
    "TfBuffer",
    "Transform2D",
    "compose",
    "interpolate_poses",
    "inverse",
    "transform_points",
    "wrap_angle",
    "yaw_from_quaternion",
]

Pose2D = tuple[float, float, float]

#: A /tf edge whose samples differ by at most this (metres, radians) is a re-published static
#: link: held from its first stamp on, as ROS 1's tf treats it.
HELD_TOLERANCE = 1e-6


def wrap_angle(angle):
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    angle : float or ndarray
        Angles in radians.

    Returns
    -------
    float or ndarray
        The same angles in ``[-pi, pi)``.

    Examples
    --------
    >>> round(float(wrap_angle(3 * math.pi / 2)), 6)
    -1.570796
    """
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The rotation about z of a quaternion (the yaw of its ZYX Euler angles).

    Examples
    --------
    >>> round(yaw_from_quaternion(0.0, 0.0, math.sin(0.25), math.cos(0.25)), 6)
    0.5
    """
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def compose(a, b) -> np.ndarray:
    """The pose ``a ∘ b``: frame ``b``'s child expressed in frame ``a``'s parent.

    Parameters
    ----------
    a, b : (..., 3) array_like
        Poses ``(x, y, yaw)``; leading axes broadcast.

    Returns
    -------
    (..., 3) ndarray of float64
        ``(a.x + cos(a.yaw) b.x - sin(a.yaw) b.y, a.y + sin(a.yaw) b.x + cos(a.yaw) b.y,
        wrap(a.yaw + b.yaw))``.

    Examples
    --------
    >>> compose((1.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0)).round(6).tolist()
    [1.0, 1.0, 1.570796]
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cos_a, sin_a = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + cos_a * b[..., 0] - sin_a * b[..., 1]
    y = a[..., 1] + sin_a * b[..., 0] + cos_a * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a) -> np.ndarray:
    """The inverse pose: ``compose(a, inverse(a))`` is the identity.

    Parameters
    ----------
    a : (..., 3) array_like
        Poses ``(x, y, yaw)``.

    Returns
    -------
    (..., 3) ndarray of float64
    """
    a = np.asarray(a, dtype=np.float64)
    cos_a, sin_a = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(cos_a * a[..., 0] + sin_a * a[..., 1])
    y = sin_a * a[..., 0] - cos_a * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def transform_points(pose, points) -> np.ndarray:
    """Map points from a pose's child frame into its parent frame.

    Parameters
    ----------
    pose : (3,) array_like
        ``(x, y, yaw)`` of the child frame in the parent frame.
    points : (N, 2) array_like
        ``(x, y)`` in the child frame.

    Returns
    -------
    (N, 2) ndarray of float64
    """
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    cos_a, sin_a = math.cos(yaw), math.sin(yaw)
    return np.stack(
        [x + cos_a * pts[:, 0] - sin_a * pts[:, 1], y + sin_a * pts[:, 0] + cos_a * pts[:, 1]],
        axis=-1,
    )


def interpolate_poses(stamps, poses, query, *, tolerance: float = 0.0, what: str = "pose",
                      max_gap: float | None = None):
    """Linear interpolation of ``(x, y, yaw)`` at query stamps, with yaw unwrapped first.

    Parameters
    ----------
    stamps : (N,) array_like of float
        Strictly increasing times in seconds (equal stamps are merged, keeping the last).
    poses : (N, 3) array_like
        Poses at ``stamps``.
    query : float or (M,) array_like
        Times to evaluate.
    tolerance : float, keyword-only
        How far (s) outside ``[stamps[0], stamps[-1]]`` a query may lie; it then gets the
        nearest end pose (held, not extrapolated). Beyond that the query is refused.
    what : str, keyword-only
        Name used in the error message (for example the odometry topic).
    max_gap : float, optional, keyword-only
        Consecutive samples farther apart than this (s) leave a gap (a stalled odometry) that
        is not bridged: a query inside it farther than ``tolerance`` from both of its ends is
        refused. ``None``: interpolate across any interval.

    Returns
    -------
    (3,) or (M, 3) ndarray of float64
        Yaw wrapped to ``[-pi, pi)``. A 1-sample history returns that pose for queries within
        ``tolerance`` of it.

    Raises
    ------
    InputFormatError
        Empty history or NaN in it; :class:`~evgrid.errors.PoseUnavailableError` (a subclass)
        for a query outside the covered time span.

    Examples
    --------
    >>> interpolate_poses([0.0, 1.0], [[0, 0, 3.0], [2, 0, -3.0]], 0.5).round(4).tolist()
    [1.0, 0.0, -3.1416]
    """
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if stamps.size == 0 or stamps.size != poses.shape[0]:
        raise InputFormatError(
            f"{what}: need one or more stamped poses to interpolate, got {stamps.size} stamps "
            f"and {poses.shape[0]} poses"
        )
    if not (np.isfinite(stamps).all() and np.isfinite(poses).all()):
        raise InputFormatError(f"{what}: stamps and poses must be finite numbers (found NaN/inf)")
    order = np.argsort(stamps, kind="stable")
    stamps, poses = stamps[order], poses[order]
    keep = np.append(np.diff(stamps) > 0, True)  # equal stamps: the last one wins
    stamps, poses = stamps[keep], poses[keep]
    scalar = np.ndim(query) == 0
    q = np.atleast_1d(np.asarray(query, dtype=np.float64))
    if not np.isfinite(q).all():
        raise InputFormatError(f"{what}: query stamps must be finite (found NaN/inf)")
    low, high = stamps[0] - tolerance, stamps[-1] + tolerance
    outside = (q < low) | (q > high)
    if outside.any():
        bad = float(q[outside][0])
        raise PoseUnavailableError(
            f"{what}: stamp {bad:.6f} s is outside the poses' time span "
            f"[{stamps[0]:.6f}, {stamps[-1]:.6f}] s (tolerance {tolerance} s)"
        )
    if max_gap is not None and stamps.size > 1:
        right = np.clip(np.searchsorted(stamps, q), 1, stamps.size - 1)
        before, after = stamps[right - 1], stamps[right]
        gap = ((after - before > max_gap) & (q - before > tolerance) & (after - q > tolerance))
        if gap.any():
            k = int(np.argmax(gap))
            raise PoseUnavailableError(
                f"{what}: stamp {float(q[k]):.6f} s falls in a gap of the poses "
                f"[{float(before[k]):.6f}, {float(after[k]):.6f}] s (tolerance {tolerance} s)"
            )
    yaw = np.unwrap(poses[:, 2])
    qc = np.clip(q, stamps[0], stamps[-1])
    out = np.stack(
        [np.interp(qc, stamps, poses[:, 0]), np.interp(qc, stamps, poses[:, 1]),
         wrap_angle(np.interp(qc, stamps, yaw))],
        axis=-1,
    )
    return out[0] if scalar else out


@dataclass(frozen=True)
class Transform2D:
    """One stamped transform of a tf tree, projected to the plane.

    Attributes
    ----------
    stamp : float
        Seconds.
    parent : str
        ``header.frame_id`` of the tf message.
    child : str
        ``child_frame_id``.
    x, y, yaw : float
        Pose of ``child`` in ``parent``.
    static : bool
        From ``/tf_static`` (valid at all times).
    """

    stamp: float
    parent: str
    child: str
    x: float
    y: float
    yaw: float
    static: bool = False


def _strip(frame: str) -> str:
    # tf2 frame ids carry no leading slash; ROS1 tf sometimes did.
    return frame[1:] if frame.startswith("/") else frame


class TfBuffer:
    """A tf tree in the plane: each child frame has one parent, stamped or static.

    A ``/tf`` edge whose two or more samples are all equal (within :data:`HELD_TOLERANCE`) is
    a static link re-published on ``/tf`` (ROS 1 style): it holds from its first stamp on, with
    no end. Before its first stamp it has no pose yet
    (:class:`~evgrid.errors.PoseUnavailableError`).

    Parameters
    ----------
    transforms : iterable of Transform2D
        ``/tf`` and ``/tf_static`` contents, in any order.
    tolerance : float, keyword-only
        Seconds a lookup may lie outside an edge's recorded span (the end pose is then held).
    Examples
    --------
    >>> tf = TfBuffer([Transform2D(0.0, "odom", "base", 0, 0, 0),
    ...                Transform2D(1.0, "odom", "base", 1, 0, 0),
    ...                Transform2D(0.0, "base", "laser", 0.5, 0, 0, static=True)])
    >>> tf.lookup("odom", "laser", 0.5).round(6).tolist()
    [1.0, 0.0, 0.0]
    """

    def __init__(self, transforms: Iterable[Transform2D] = (), *, tolerance: float = 0.1) -> None:
        self.tolerance = float(tolerance)
        self._parent: dict[str, str] = {}
        self._static: dict[str, Pose2D] = {}
        # per child: (stamp, x, y, yaw) samples, 32 bytes each (a long recording's tf is held)
        self._samples: dict[str, array] = {}
        self._arrays: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
        for t in transforms:
            self.add(t)

    def add(self, t: Transform2D) -> None:
        """Add one transform; a child that changes parent is refused (tf requires a tree)."""
        parent, child = _strip(t.parent), _strip(t.child)
        if parent == child:
            raise InputFormatError(f"tf: frame {child!r} is its own parent")
        known = self._parent.get(child)
        if known is not None and known != parent:
            raise InputFormatError(
                f"tf: frame {child!r} has two parents, {known!r} and {parent!r}; tf needs a tree"
            )
        self._parent[child] = parent
        if t.static:
            self._static[child] = (float(t.x), float(t.y), float(t.yaw))
        else:
            self._samples.setdefault(child, array("d")).extend(
                (float(t.stamp), float(t.x), float(t.y), float(t.yaw))
            )
            self._arrays.pop(child, None)

    @property
    def frames(self) -> list[str]:
        """All frame names, sorted."""
        return sorted(set(self._parent) | set(self._parent.values()))

    def root(self, frame: str) -> str:
        """The top of ``frame``'s tree."""
        frame = self._check(frame)
        while frame in self._parent:
            frame = self._parent[frame]
        return frame

    def roots(self) -> list[str]:
        """Frames with no parent, sorted."""
        return sorted(set(self._parent.values()) - set(self._parent))

    def is_static(self, target: str, source: str) -> bool:
        """Whether every edge between the two frames is from ``/tf_static``."""
        to_source, to_target = self._paths(target, source)
        return all(child in self._static for child in to_source + to_target)

    def _check(self, frame: str) -> str:
        frame = _strip(frame)
        if frame not in self._parent and frame not in self._parent.values():
            known = ", ".join(self.frames) or "none"
            raise InputFormatError(f"unknown frame {frame!r} in tf; known frames: {known}")
        return frame

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent:
            chain.append(self._parent[chain[-1]])
            if len(chain) > len(self._parent) + 1:
                raise InputFormatError(f"tf: the parents of {frame!r} form a cycle")
        return chain

    def _paths(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """The child frames of the edges from the common ancestor down to source and target."""
        target, source = self._check(target), self._check(source)
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in set(up_target)), None)
        if common is None:
            raise InputFormatError(
                f"tf: frames {target!r} and {source!r} are not connected "
                f"(roots {up_target[-1]!r} and {up_source[-1]!r})"
            )
        return up_source[: up_source.index(common)], up_target[: up_target.index(common)]

    def _edge(self, child: str, stamp: float) -> np.ndarray:
        if child in self._static:
            return np.asarray(self._static[child], dtype=np.float64)
        if child not in self._arrays:
            samples = np.frombuffer(self._samples[child], dtype=np.float64).reshape(-1, 4)
            # by stamp, then x, y, yaw: the order of sorted() on (stamp, x, y, yaw) tuples
            samples = samples[np.lexsort(samples.T[::-1])]
            self._arrays[child] = (samples[:, 0], samples[:, 1:], self._is_held(samples[:, 1:]))
        stamps, poses, held = self._arrays[child]
        if held and stamp >= stamps[0] - self.tolerance:
            return poses[0].copy()
        return interpolate_poses(
            stamps, poses, stamp, tolerance=self.tolerance,
            what=f"tf {self._parent[child]!r} -> {child!r}",
        )

    @staticmethod
    def _is_held(poses: np.ndarray) -> bool:
        """Whether an edge's samples never change: a static link re-published on ``/tf``
        (ROS 1's ``static_transform_publisher``), valid from its first stamp on."""
        if len(poses) < 2:
            return False
        change = np.abs(poses - poses[0])
        change[:, 2] = np.abs(wrap_angle(poses[:, 2] - poses[0, 2]))
        return bool(change.max() <= HELD_TOLERANCE)

    def lookup(self, target: str, source: str, stamp: float) -> np.ndarray:
        """The pose of frame ``source`` in frame ``target`` at ``stamp``.

        Parameters
        ----------
        target, source : str
            Frame names (a leading ``/`` is ignored).
        stamp : float
            Seconds; each stamped edge is interpolated there (static edges hold at all times).

        Returns
        -------
        (3,) ndarray of float64
            ``(x, y, yaw)``.

        Raises
        ------
        InputFormatError
            An unknown frame or frames in different trees;
            :class:`~evgrid.errors.PoseUnavailableError` (a subclass) for a stamp outside an
            edge's span.
        """
        to_source, to_target = self._paths(target, source)
        source_in_common = np.zeros(3)
        for child in reversed(to_source):
            source_in_common = compose(source_in_common, self._edge(child, stamp))
        target_in_common = np.zeros(3)
        for child in reversed(to_target):
            target_in_common = compose(target_in_common, self._edge(child, stamp))
        return compose(inverse(target_in_common), source_in_common)
