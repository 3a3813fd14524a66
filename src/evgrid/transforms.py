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

import bisect
import math
from array import array
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from evgrid.errors import InputFormatError, PoseUnavailableError

__all__ = [
    "PoseHistory",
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


def _outside(what: str, stamp: float, first: float, last: float, tolerance: float):
    return PoseUnavailableError(
        f"{what}: stamp {stamp:.6f} s is outside the poses' time span "
        f"[{first:.6f}, {last:.6f}] s (tolerance {tolerance} s)"
    )


def _unwrap_corrections(yaw: np.ndarray) -> np.ndarray:
    """``np.unwrap``'s per-step corrections (``up[1:] = yaw[1:] + cumsum(corrections)``),
    computed as ``np.unwrap`` computes them, so that a running sum continues its cumsum bit for
    bit."""
    dd = np.diff(yaw)
    ddmod = np.mod(dd + np.pi, 2 * np.pi) - np.pi
    np.copyto(ddmod, np.pi, where=(ddmod == -np.pi) & (dd > 0))
    corrections = ddmod - dd
    np.copyto(corrections, 0, where=np.abs(dd) < np.pi)
    return corrections


def _unwrap_step(dd: float) -> float:
    """``np.unwrap``'s correction for one step ``dd`` of yaw, in Python floats (the same IEEE
    operations as NumPy's, bit for bit)."""
    ddmod = (dd + math.pi) % (2 * math.pi) - math.pi
    if ddmod == -math.pi and dd > 0:
        ddmod = math.pi
    return 0.0 if abs(dd) < math.pi else ddmod - dd


class PoseHistory:
    """One stamped pose stream (an odometry topic, one tf edge) as a sliding window of samples.

    A lookup gives what :func:`interpolate_poses` gives over *every* sample ever added, bit for
    bit, as long as the samples around it are kept: :meth:`forget` drops those older than a
    stamp but the newest of them, and the unwrapping of yaw continues across what was dropped
    (``np.unwrap``'s running correction, summed in the same order). Memory is the window, not
    the stream's length.

    Parameters
    ----------
    ties : {"last", "largest", "keep"}, keyword-only
        Samples of equal stamps: the one added last wins (odometry: a stable sort, then
        :func:`interpolate_poses` keeps the last), the largest ``(x, y, yaw)`` wins (tf: sorted
        by stamp, x, y, yaw), or all are kept (:class:`evgrid.streams.PoseLagEstimator`'s
        rates).
    what : str, keyword-only
        Name used in error messages.
    expected : int, optional, keyword-only
        How many samples the stream has in all (known from a first reading), with ``backstep``:
        :meth:`settled` then knows when a lookup can no longer change.
    backstep : float, keyword-only
        The most (s) a sample's stamp lies before an earlier-added one's.
    last : float, optional, keyword-only
        The stream's last stamp, when known from a first reading (for the time span that
        lookups are refused beyond, before the last sample has come).

    Examples
    --------
    >>> h = PoseHistory()
    >>> for t in range(5):
    ...     h.add(float(t), float(t), 0.0, 0.0)
    >>> h.forget(2.5)
    >>> len(h), h.lookup(3.5, tolerance=0.0).tolist()
    (3, [3.5, 0.0, 0.0])
    """

    def __init__(self, *, ties: str = "last", what: str = "pose", expected: int | None = None,
                 backstep: float = 0.0, last: float | None = None) -> None:
        if ties not in ("last", "largest", "keep"):
            raise ValueError(f"ties must be 'last', 'largest' or 'keep', got {ties!r}")
        self.ties, self.what = ties, what
        self.expected, self.backstep = expected, float(backstep)
        self.last = last
        self.received = 0  # samples added, duplicates included
        self.first = math.inf  # the earliest stamp ever added
        self.newest = -math.inf  # the latest stamp ever added
        self.forgotten = 0  # samples dropped by forget()
        self._t, self._x, self._y, self._yaw = array("d"), array("d"), array("d"), array("d")
        self._base = 0.0  # np.unwrap's running correction at the first kept sample
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._t)

    @classmethod
    def from_arrays(cls, stamps, poses, *, ties: str = "last", what: str = "pose") -> PoseHistory:
        """A history holding a whole stream given as arrays (in any order)."""
        stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if stamps.size != poses.shape[0]:
            raise InputFormatError(
                f"{what}: got {stamps.size} stamps and {poses.shape[0]} poses"
            )
        history = cls(ties=ties, what=what)
        if not (np.isfinite(stamps).all() and np.isfinite(poses).all()):
            raise InputFormatError(
                f"{what}: stamps and poses must be finite numbers (found NaN/inf)"
            )
        if ties == "largest":
            for t, (x, y, yaw) in zip(stamps.tolist(), poses.tolist()):
                history.add(t, x, y, yaw)
            return history
        order = np.argsort(stamps, kind="stable")
        stamps, poses = stamps[order], poses[order]
        history.received = int(stamps.size)
        if stamps.size:
            history.first, history.newest = float(stamps[0]), float(stamps[-1])
        if ties == "last":  # equal stamps: the last one wins
            keep = np.append(np.diff(stamps) > 0, True)
            stamps, poses = stamps[keep], poses[keep]
        history._t = array("d", stamps.tolist())
        history._x, history._y, history._yaw = (array("d", poses[:, k].tolist()) for k in range(3))
        return history

    def add(self, stamp: float, x: float, y: float, yaw: float) -> None:
        """Add one sample (in any order, but never before what :meth:`forget` dropped)."""
        stamp, x, y, yaw = float(stamp), float(x), float(y), float(yaw)
        if not all(math.isfinite(v) for v in (stamp, x, y, yaw)):
            raise InputFormatError(
                f"{self.what}: stamps and poses must be finite numbers (found NaN/inf)"
            )
        self.received += 1
        self.first, self.newest = min(self.first, stamp), max(self.newest, stamp)
        self._cache = None
        t = self._t
        if not t or stamp > t[-1]:
            position = len(t)
        else:
            if not self.accepts(stamp):
                raise InputFormatError(
                    f"{self.what}: a sample stamped {stamp:.6f} s came after the history "
                    f"before {t[0]:.6f} s was dropped"
                )
            position = bisect.bisect_right(t, stamp)
            if position and t[position - 1] == stamp and self.ties != "keep":
                old = (self._x[position - 1], self._y[position - 1], self._yaw[position - 1])
                if self.ties == "last" or (x, y, yaw) > old:
                    self._x[position - 1], self._y[position - 1] = x, y
                    self._yaw[position - 1] = yaw
                return
        for column, value in zip((t, self._x, self._y, self._yaw), (stamp, x, y, yaw)):
            column.insert(position, value)

    def accepts(self, stamp: float) -> bool:
        """Whether a sample at ``stamp`` can still be added (it is not within or before what
        :meth:`forget` dropped)."""
        return not (self.forgotten and self._t and stamp <= self._t[0])

    def forget(self, before: float, *, keep: int = 1) -> None:
        """Drop the samples stamped before ``before`` but the newest ``keep`` of them (and
        never the last two, nor, while samples are to come, one that a later sample could still
        land before: ``backstep``)."""
        if not self.complete:
            before = min(before, self.newest - self.backstep)
        t = self._t
        drop = min(bisect.bisect_left(t, before) - keep, len(t) - 2)
        if drop <= 0:
            return
        yaw, base = self._yaw, self._base
        for k in range(drop):  # the same sum, in the same order, as np.unwrap's cumsum
            base = base + _unwrap_step(yaw[k + 1] - yaw[k])
        self._base = base
        for column in (t, self._x, self._y, self._yaw):
            del column[:drop]
        self.forgotten += drop
        self._cache = None

    @property
    def complete(self) -> bool:
        """Whether every sample has come (always, without ``expected``)."""
        return self.expected is None or self.received >= self.expected

    def settled(self, stamp: float, *, after: int = 1) -> bool:
        """Whether no sample still to come can change a lookup at ``stamp``: every sample has
        come (``expected``), or ``after`` samples stamped at or after ``stamp`` have, earlier
        than any later sample can be (``backstep``)."""
        if self.complete:
            return True
        limit = self.newest - self.backstep
        position = bisect.bisect_left(self._t, stamp) + after - 1
        return position < len(self._t) and self._t[position] < limit

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The kept samples: stamps, x, y and unwrapped yaw (as ``np.unwrap`` of every sample
        would give them), each ``(M,)`` float64."""
        if self._cache is None:
            # copies: a view would pin the arrays' buffers (no resizing while it lives)
            stamps = np.array(self._t, dtype=np.float64)
            yaw = np.array(self._yaw, dtype=np.float64)
            running = np.cumsum(np.concatenate([[self._base], _unwrap_corrections(yaw)]))
            self._cache = (stamps, np.array(self._x, dtype=np.float64),
                           np.array(self._y, dtype=np.float64), yaw + running)
        return self._cache

    def lookup(self, stamp: float, *, tolerance: float = 0.0,
               max_gap: float | None = None) -> np.ndarray:
        """The pose at ``stamp``: :func:`interpolate_poses` over every sample added (its
        ``tolerance`` and ``max_gap``).

        Returns
        -------
        (3,) ndarray of float64
        """
        if not self._t:
            raise InputFormatError(f"{self.what}: need one or more stamped poses to interpolate, "
                                   "got 0 stamps and 0 poses")
        stamp = float(stamp)
        if not math.isfinite(stamp):
            raise InputFormatError(f"{self.what}: query stamps must be finite (found NaN/inf)")
        last = self.newest if self.last is None else self.last
        if stamp < self.first - tolerance or stamp > last + tolerance:
            raise _outside(self.what, stamp, self.first, last, tolerance)
        if self.forgotten and stamp < self._t[0]:
            raise PoseUnavailableError(
                f"{self.what}: stamp {stamp:.6f} s is older than the samples kept (from "
                f"{self._t[0]:.6f} s on)"
            )
        stamps, xs, ys, unwrapped = self.arrays()
        if max_gap is not None and stamps.size > 1:
            right = min(max(int(np.searchsorted(stamps, stamp)), 1), stamps.size - 1)
            before, after = float(stamps[right - 1]), float(stamps[right])
            if (after - before > max_gap and stamp - before > tolerance
                    and after - stamp > tolerance):
                raise PoseUnavailableError(
                    f"{self.what}: stamp {stamp:.6f} s falls in a gap of the poses "
                    f"[{before:.6f}, {after:.6f}] s (tolerance {tolerance} s)"
                )
        clipped = min(max(stamp, self.first), self.newest)
        return np.array([np.interp(clipped, stamps, xs), np.interp(clipped, stamps, ys),
                         wrap_angle(np.interp(clipped, stamps, unwrapped))], dtype=np.float64)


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


class _Edge:
    """One stamped tf edge: its samples (a :class:`PoseHistory`) and what tells a re-published
    static link, kept as the samples come, so that dropping old samples changes nothing."""

    __slots__ = ("backstep", "bad", "box", "change", "count", "first", "history", "newest",
                 "parent")

    def __init__(self, parent: str, child: str) -> None:
        self.parent = parent
        self.history = PoseHistory(ties="largest", what=f"tf {parent!r} -> {child!r}")
        self.first: tuple[float, float, float, float] | None = None  # smallest (t, x, y, yaw)
        self.count = 0
        self.box = [math.inf, -math.inf] * 3  # x, y, yaw ranges
        self.change = 0.0  # the largest |change| of x, y, yaw from the first sample
        self.newest = -math.inf
        self.backstep = 0.0  # the most a sample's stamp lies before an earlier one's
        self.bad = False  # a sample is not finite: every lookup through the edge fails

    @property
    def held(self) -> bool:
        """Whether every sample equals the first (a static link re-published on ``/tf``)."""
        return self.count >= 2 and self.change <= HELD_TOLERANCE

    def note(self, sample: tuple[float, float, float, float]) -> None:
        if not all(math.isfinite(v) for v in sample):
            self.bad = True
            return
        self.count += 1
        self.backstep = max(self.backstep, self.newest - sample[0])
        self.newest = max(self.newest, sample[0])
        box = self.box
        for k, value in enumerate(sample[1:]):
            box[2 * k], box[2 * k + 1] = min(box[2 * k], value), max(box[2 * k + 1], value)
        if self.first is None:
            self.first = sample
        elif sample < self.first:  # a new first: measure the change from it over the range
            self.first = sample
            x0, y0, yaw0 = sample[1:]
            self.change = max(box[1] - x0, x0 - box[0], box[3] - y0, y0 - box[2],
                              abs(float(wrap_angle(box[5] - yaw0))),
                              abs(float(wrap_angle(box[4] - yaw0))))
        else:
            _, x0, y0, yaw0 = self.first
            self.change = max(self.change, abs(sample[1] - x0), abs(sample[2] - y0),
                              abs(float(wrap_angle(sample[3] - yaw0))))


class TfBuffer:
    """A tf tree in the plane: each child frame has one parent, stamped or static.

    A ``/tf`` edge whose two or more samples are all equal (within :data:`HELD_TOLERANCE`) is
    a static link re-published on ``/tf`` (ROS 1 style): it holds from its first stamp on, with
    no end. Before its first stamp it has no pose yet
    (:class:`~evgrid.errors.PoseUnavailableError`).

    Each edge keeps its samples in a :class:`PoseHistory`; with ``cache`` only the last
    ``cache`` seconds of them (as tf2's buffer keeps 10 s), and :meth:`forget` drops the
    samples before a stamp: what tells a held link, and each edge's time span, are kept as the
    samples come, so lookups inside the kept window are those of a buffer that kept everything.

    Parameters
    ----------
    transforms : iterable of Transform2D
        ``/tf`` and ``/tf_static`` contents, in any order.
    tolerance : float, keyword-only
        Seconds a lookup may lie outside an edge's recorded span (the end pose is then held).
    cache : float, optional, keyword-only
        Seconds of samples each edge keeps behind its newest (``None``: all of them).

    Examples
    --------
    >>> tf = TfBuffer([Transform2D(0.0, "odom", "base", 0, 0, 0),
    ...                Transform2D(1.0, "odom", "base", 1, 0, 0),
    ...                Transform2D(0.0, "base", "laser", 0.5, 0, 0, static=True)])
    >>> tf.lookup("odom", "laser", 0.5).round(6).tolist()
    [1.0, 0.0, 0.0]
    """

    def __init__(self, transforms: Iterable[Transform2D] = (), *, tolerance: float = 0.1,
                 cache: float | None = None) -> None:
        self.tolerance = float(tolerance)
        self.cache = None if cache is None else float(cache)
        self._parent: dict[str, str] = {}
        self._static: dict[str, Pose2D] = {}
        self._edges: dict[str, _Edge] = {}
        self._replay = False  # a second reading: the edges' facts are known, only samples come
        for t in transforms:
            self.add(t)

    def add(self, t: Transform2D) -> None:
        """Add one transform; a child that changes parent is refused (tf requires a tree)."""
        parent, child = _strip(t.parent), _strip(t.child)
        if self._replay:
            if t.static:
                self._static[child] = (float(t.x), float(t.y), float(t.yaw))
                return
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent:
                raise InputFormatError("tf: the recording changed while it was being read")
            if not (edge.held or edge.bad):  # a held link's pose is its first sample's
                edge.history.add(t.stamp, t.x, t.y, t.yaw)
            return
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
            edge = self._edges.get(child)
            if edge is None:
                edge = self._edges[child] = _Edge(parent, child)
            sample = (float(t.stamp), float(t.x), float(t.y), float(t.yaw))
            edge.note(sample)
            if not edge.bad and edge.history.accepts(sample[0]):  # else older than the cache
                edge.history.add(*sample)
            if self.cache is not None:
                edge.history.forget(edge.newest - self.cache)

    def replay(self) -> TfBuffer:
        """An empty buffer that knows this one's tree, static links and edges (their spans,
        which are held links, how far their stamps step back), to be filled again from a
        second reading of the same messages, in any window: :meth:`settled` tells when a
        lookup is final, and lookups are those of this buffer."""
        other = TfBuffer(tolerance=self.tolerance, cache=self.cache)
        other._parent = dict(self._parent)
        other._static = dict(self._static)
        for child, edge in self._edges.items():
            copy = _Edge(edge.parent, child)
            copy.first, copy.count, copy.box = edge.first, edge.count, list(edge.box)
            copy.change, copy.newest, copy.backstep = edge.change, edge.newest, edge.backstep
            copy.bad = edge.bad
            copy.history.expected, copy.history.backstep = edge.count, edge.backstep
            copy.history.last = edge.newest
            other._edges[child] = copy
        other._replay = True
        return other

    def forget(self, before: float) -> None:
        """Drop every edge's samples stamped before ``before`` but the newest of them: lookups
        at ``before`` or later are unchanged."""
        for edge in self._edges.values():
            edge.history.forget(before)

    @property
    def samples(self) -> int:
        """The stamped samples kept now, all edges together."""
        return sum(len(edge.history) for edge in self._edges.values())

    def settled(self, target: str, source: str, stamp: float) -> bool:
        """Whether a lookup from ``target`` to ``source`` at ``stamp`` is final: no sample
        still to come (:meth:`replay`) can change it."""
        try:
            to_source, to_target = self._paths(target, source)
        except InputFormatError:
            return True  # the lookup raises what no sample mends
        for child in to_source + to_target:
            edge = self._edges.get(child)
            if child in self._static or edge is None or edge.held or edge.bad:
                continue
            if not edge.history.settled(stamp):
                return False
        return True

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
        edge = self._edges[child]
        if edge.bad:
            raise InputFormatError(
                f"{edge.history.what}: stamps and poses must be finite numbers (found NaN/inf)"
            )
        if edge.held:
            assert edge.first is not None
            if stamp >= edge.first[0] - self.tolerance:
                return np.array(edge.first[1:], dtype=np.float64)
            raise _outside(edge.history.what, stamp, edge.first[0], edge.newest, self.tolerance)
        return edge.history.lookup(stamp, tolerance=self.tolerance)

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
