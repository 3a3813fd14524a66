"""Depth images and point clouds to virtual laser scans, as ROS ``pointcloud_to_laserscan`` does.

The points of a height band are binned by bearing and each bin keeps its closest point; the
resulting :class:`~evgrid.sensors.laser.Scan` then goes through the same inverse sensor model as a
real laser (:func:`~evgrid.sensors.laser.scan_to_grid`). Bins that receive no point are ``+inf``
(no return within ``range_max``, pointcloud_to_laserscan's ``use_inf: true``), so the free space
a depth camera sees up to ``range_max`` is cleared.

Frames. Depth images are in the camera *optical* frame (REP 103: x right, y down, z forward).
:func:`depth_image_to_points` returns points in the camera's *body* frame (REP 103: x forward,
y left, z up), optionally moved by a 4x4 transform into the robot's base frame, which is where a
height band and a bearing make sense.

References
----------
pointcloud_to_laserscan, ``PointCloudToLaserScanNode::cloudCallback``,
https://github.com/ros-perception/pointcloud_to_laserscan
REP 103, "Standard Units of Measure and Coordinate Conventions"; REP 118, "Depth Images".
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from evgrid.errors import InputFormatError, ParameterError
from evgrid.sensors.laser import Scan

__all__ = ["depth_image_to_points", "depth_image_to_scan", "points_to_scan"]


def _number(value, name: str, *, finite: bool = True) -> float:
    try:
        result = float(value)
    except (TypeError, ValueError) as err:
        raise ParameterError(f"{name} must be a number, got {value!r}") from err
    if math.isnan(result) or (finite and not math.isfinite(result)):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return result


def points_to_scan(
    points,
    *,
    min_height: float,
    max_height: float,
    angle_min: float,
    angle_max: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    stamp: float = 0.0,
    frame_id: str = "",
    binning: Literal["nearest", "floor"] = "nearest",
) -> Scan:
    """A virtual laser scan from 3-D points: the closest point of a height band per bearing.

    A point ``(x, y, z)`` counts when it is finite, ``min_height <= z <= max_height``,
    ``range_min <= hypot(x, y) <= range_max`` and ``angle_min <= atan2(y, x) <= angle_max``;
    each beam keeps the smallest range among its points, and beams with none are ``+inf``.

    Parameters
    ----------
    points : (M, 3) array_like of float
        Points in metres in a frame with z up (REP 103 body frame: x forward, y left), whose
        origin is the virtual scanner. NaN rows are ignored.
    min_height, max_height : float
        The height band in metres (``z``), ``min_height <= max_height``.
    angle_min, angle_max : float
        Bearing range in radians, ``angle_min < angle_max``.
    angle_increment : float
        Beam spacing in radians, > 0.
    range_min, range_max : float
        Range limits in metres, ``0 <= range_min < range_max < inf``.
    stamp : float, optional
        Stamp of the scan, seconds.
    frame_id : str, optional
        Frame of the scan.
    binning : {"nearest", "floor"}, optional
        How a bearing picks its beam. ``"nearest"`` (default): beam ``i`` at
        ``angle_min + i * angle_increment`` collects the bearings nearest to it, so the occupied
        cell lies where the point is; there are ``floor(span / increment) + 1`` beams.
        ``"floor"``: pointcloud_to_laserscan's rule, ``i = int((angle - angle_min) /
        angle_increment)`` over ``ceil(span / increment)`` beams, which puts each point up to one
        increment clockwise of its true bearing.

    Returns
    -------
    Scan
        ``Scan(ranges, angle_min, angle_increment, range_min, range_max, stamp, frame_id)``.

    Raises
    ------
    InputFormatError
        If ``points`` is not ``(M, 3)``.
    ParameterError
        If a limit is missing, not finite, or out of order.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputFormatError(f"points must be an (M, 3) array of x, y, z, got shape {pts.shape}")
    min_height = _number(min_height, "min_height")
    max_height = _number(max_height, "max_height")
    angle_min = _number(angle_min, "angle_min")
    angle_max = _number(angle_max, "angle_max")
    angle_increment = _number(angle_increment, "angle_increment")
    range_min = _number(range_min, "range_min")
    range_max = _number(range_max, "range_max")
    if min_height > max_height:
        raise ParameterError(
            f"min_height must be <= max_height, got {min_height!r} > {max_height!r}"
        )
    if not angle_min < angle_max:
        raise ParameterError(f"angle_min must be < angle_max, got {angle_min!r}, {angle_max!r}")
    if not angle_increment > 0.0:
        raise ParameterError(f"angle_increment must be > 0, got {angle_increment!r}")
    if not 0.0 <= range_min < range_max:
        raise ParameterError(
            f"need 0 <= range_min < range_max, got range_min={range_min!r}, "
            f"range_max={range_max!r}"
        )
    span = (angle_max - angle_min) / angle_increment
    # A span within 1e-9 of a whole number of increments counts as that number.
    whole = round(span)
    if abs(span - whole) <= 1e-9:
        span = float(whole)
    if binning == "nearest":
        n_beams = math.floor(span) + 1
    elif binning == "floor":
        n_beams = max(math.ceil(span), 1)
    else:
        raise ParameterError(f"binning must be 'nearest' or 'floor', got {binning!r}")

    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    with np.errstate(invalid="ignore"):
        ranges = np.hypot(x, y)
        angles = np.arctan2(y, x)
        keep = (
            (z >= min_height)
            & (z <= max_height)
            & (ranges >= range_min)
            & (ranges <= range_max)
            & (angles >= angle_min)
            & (angles <= angle_max)
        )
    ranges = ranges[keep]
    position = (angles[keep] - angle_min) / angle_increment
    if binning == "nearest":
        index = np.floor(position + 0.5).astype(np.int64)
    else:
        index = position.astype(np.int64)  # truncation, as the C++ int conversion
    # The bearing angle_max itself can index one past the last beam; it belongs to the last.
    np.minimum(index, n_beams - 1, out=index)
    out = np.full(n_beams, np.inf)
    np.minimum.at(out, index, ranges)
    return Scan(out, angle_min, angle_increment, range_min, range_max, stamp, frame_id)


def depth_image_to_points(
    depth,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    depth_scale: float | None = None,
    transform=None,
    stride: int = 1,
) -> np.ndarray:
    """Back-project a depth image into 3-D points in the camera's body frame (pinhole model).

    Pixel ``(v, u)`` (row, column) with depth ``d`` is the optical-frame point
    ``X = (u - cx) d / fx``, ``Y = (v - cy) d / fy``, ``Z = d``, returned in the REP 103 body
    frame as ``(x, y, z) = (Z, -X, -Y)``: x forward, y left, z up. Non-finite and non-positive
    depths are no measurement (REP 118: 0 in uint16 images, NaN in float images) and give no
    point.

    Parameters
    ----------
    depth : (H, W) array_like
        Depth along the optical axis: float metres (``32FC1``), or uint16 millimetres
        (``16UC1``).
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels (sensor_msgs/CameraInfo ``K``), ``fx, fy > 0``.
    depth_scale : float, optional
        Metres per depth unit. Default: 0.001 for integer images, 1.0 for float images.
    transform : (4, 4) array_like, optional
        Homogeneous transform applied to the body-frame points, for example the camera's
        extrinsics in ``base_link`` so that heights are above the floor.
    stride : int, optional
        Use every ``stride``-th row and column (default 1, every pixel).

    Returns
    -------
    (M, 3) ndarray of float64
        The valid pixels' points in metres, in row-major pixel order.
    """
    image = np.asarray(depth)
    if image.ndim != 2:
        raise InputFormatError(f"depth must be an (H, W) image, got shape {image.shape}")
    if not (np.issubdtype(image.dtype, np.integer) or np.issubdtype(image.dtype, np.floating)):
        raise InputFormatError(f"depth must be numeric, got dtype {image.dtype}")
    fx, fy = _number(fx, "fx"), _number(fy, "fy")
    cx, cy = _number(cx, "cx"), _number(cy, "cy")
    if not (fx > 0.0 and fy > 0.0):
        raise ParameterError(f"fx and fy must be > 0, got fx={fx!r}, fy={fy!r}")
    if depth_scale is None:
        scale = 0.001 if np.issubdtype(image.dtype, np.integer) else 1.0
    else:
        scale = _number(depth_scale, "depth_scale")
        if not scale > 0.0:
            raise ParameterError(f"depth_scale must be > 0, got {depth_scale!r}")
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ParameterError(f"stride must be an int >= 1, got {stride!r}")
    matrix = None
    if transform is not None:
        matrix = np.asarray(transform, dtype=np.float64)
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise ParameterError(f"transform must be a finite (4, 4) matrix, got {matrix.shape}")

    rows = np.arange(0, image.shape[0], stride)
    cols = np.arange(0, image.shape[1], stride)
    d = image[::stride, ::stride].astype(np.float64) * scale
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0.0)
    v_idx, u_idx = np.nonzero(valid)
    d = d[v_idx, u_idx]
    optical_x = (cols[u_idx] - cx) * d / fx
    optical_y = (rows[v_idx] - cy) * d / fy
    points = np.column_stack((d, -optical_x, -optical_y))
    if matrix is not None:
        points = points @ matrix[:3, :3].T + matrix[:3, 3]
    return points


def depth_image_to_scan(
    depth,
    *,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    min_height: float,
    max_height: float,
    range_min: float,
    range_max: float,
    angle_min: float | None = None,
    angle_max: float | None = None,
    angle_increment: float | None = None,
    depth_scale: float | None = None,
    transform=None,
    stride: int = 1,
    stamp: float = 0.0,
    frame_id: str = "",
    binning: Literal["nearest", "floor"] = "nearest",
) -> Scan:
    """A virtual laser scan from a depth image: :func:`depth_image_to_points` then
    :func:`points_to_scan`.

    Parameters
    ----------
    depth : (H, W) array_like
        Depth image, float metres or uint16 millimetres (see :func:`depth_image_to_points`).
    fx, fy, cx, cy : float
        Pinhole intrinsics in pixels.
    min_height, max_height : float
        Height band in metres, in the frame of ``transform`` (the camera body frame when
        ``transform`` is None, so heights are then relative to the camera).
    range_min, range_max : float
        Range limits of the virtual scan, metres.
    angle_min, angle_max, angle_increment : float, optional
        Bearings of the virtual scan. Defaults, valid for a camera looking along x of the
        transform's frame: the image's horizontal field of view, ``-atan((W - 1 - cx) / fx)`` to
        ``atan(cx / fx)``, and the angle of one pixel at the centre, ``atan(1 / fx)``.
    depth_scale, transform, stride
        As in :func:`depth_image_to_points`.
    stamp, frame_id, binning
        As in :func:`points_to_scan`.

    Returns
    -------
    Scan
    """
    points = depth_image_to_points(
        depth, fx=fx, fy=fy, cx=cx, cy=cy, depth_scale=depth_scale, transform=transform,
        stride=stride,
    )
    width = np.asarray(depth).shape[1]
    fx_value, cx_value = _number(fx, "fx"), _number(cx, "cx")
    if angle_min is None:
        angle_min = -math.atan2(width - 1 - cx_value, fx_value)
    if angle_max is None:
        angle_max = math.atan2(cx_value, fx_value)
    if angle_increment is None:
        angle_increment = math.atan2(1.0, fx_value)
    return points_to_scan(
        points,
        min_height=min_height,
        max_height=max_height,
        angle_min=angle_min,
        angle_max=angle_max,
        angle_increment=angle_increment,
        range_min=range_min,
        range_max=range_max,
        stamp=stamp,
        frame_id=frame_id,
        binning=binning,
    )
