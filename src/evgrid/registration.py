"""Pose correction by scan matching: 2D point-to-line ICP against a local map of recent scans.

A moving robot's odometry drifts, and every centimetre or quarter degree of pose error between two
scans moves the walls in the sensor grids and flags them as recently occupied or free. A
:class:`ScanMatcher` refines each scan's pose by aligning the scan's returns to a *local map*: the
returns of the last ``local_map_scans`` key scans, placed in the fixed frame with their refined
poses. Given odometry, the matcher predicts each pose from the previous refined pose and the
odometry's motion since, and keeps the motion close to that prediction (a prior term); with no
odometry it predicts at constant velocity and is the only motion source (laser odometry).

**The alignment** (:func:`align_points`) minimises, over the sensor pose ``x = (t_x, t_y, θ)``,

.. math::

    \\sum_i \\rho\\big(d_i(x) / σ\\big) + (x - x_{prior})^\\top Λ (x - x_{prior})

where ``p_i`` is a return in the sensor frame and ``d_i`` its distance, once placed at
``R(θ) p_i + t``, to its nearest map point's line ``n_i^T (R(θ) p_i + t - q_i)`` (``q_i`` a point
on the line, ``n_i`` its unit normal), or to the map point itself where the map has no line there
(corners, clutter, chair legs: the features that fix the pose along a corridor). ``σ`` is the
returns' noise, ``ρ`` Huber's loss (quadratic up to ``huber`` σ, linear beyond, so that people and
new structure pull the pose less), and ``Λ = diag(σ_xy⁻², σ_xy⁻², σ_θ⁻²)`` the prior's information.
Gauss-Newton with the Huber weights recomputed (iteratively reweighted least squares) and the
correspondences searched again within ``max_correspondence`` at every iteration (the point-to-line
cost of Censi's PL-ICP, solved by linearising instead of in closed form). The prior keeps the pose
where the scan says nothing: along a featureless corridor, the odometry decides.

**The local map.** A scan becomes a key scan when the refined pose has moved more than
``keyframe_distance`` or turned more than ``keyframe_angle`` since the last one (a robot standing
still does not fill its map with copies of one scan). The key scans' points are thinned to the
centroid of each ``map_voxel`` square; each map point gets a line from the principal axis of its
map neighbours within ``normal_radius`` when they lie along one. A map point with fewer than 3
neighbours is never matched: the sparse samples of a wall seen at grazing incidence move with the
sensor, so matching them point to point would pull toward no motion.

Everything is pure NumPy/SciPy (``scipy.spatial.cKDTree`` for the neighbours) and deterministic:
the same scans and priors give the same poses, bit for bit.

References
----------
A. Censi, "An ICP variant using a point-to-line metric", ICRA 2008.
P. J. Huber, "Robust estimation of a location parameter", Ann. Math. Statist. 35(1), 1964.
I. Vizzo et al., "KISS-ICP: In Defense of Point-to-Point ICP", IEEE RA-L 2023 (the local map of
recent scans; evgrid measures kiss-icp as a peer in ``benchmarks/scanmatch.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from evgrid._params import option
from evgrid.errors import InputFormatError, ParameterError
from evgrid.transforms import compose, inverse, transform_points, wrap_angle

__all__ = [
    "AlignResult",
    "LocalMap",
    "MatchResult",
    "PoseCorrector",
    "ScanMatchParams",
    "ScanMatcher",
    "align_points",
    "drift_summary",
    "line_features",
    "relative_pose_errors",
    "voxel_downsample",
]


@dataclass(frozen=True)
class ScanMatchParams:
    """Configuration of a :class:`ScanMatcher` (see the module docstring for the cost).

    Attributes
    ----------
    local_map_scans : int
        Key scans kept in the local map (>= 1).
    keyframe_distance, keyframe_angle : float
        Motion (m, rad) since the last key scan that makes a scan a key scan (>= 0).
    map_voxel, scan_voxel : float
        Side (m) of the squares the map and the matched scan are thinned to (the centroid of each
        square).
    normal_radius : float
        Radius (m) of the neighbourhood a map point's line is fitted to.
    max_correspondence : float
        Largest distance (m) from a return to its map point (> 0).
    point_sigma : float
        Noise of a return along the normal, m (> 0).
    huber : float
        Huber threshold in units of ``point_sigma`` (> 0).
    prior_sigma_xy, prior_sigma_yaw : float
        Standard deviation of the odometry's motion between two scans (m, rad; > 0), the prior.
    motion_sigma_xy, motion_sigma_yaw : float
        The same for the constant-velocity prediction used without odometry.
    max_iterations : int
        Gauss-Newton iterations per scan (>= 1).
    min_matches : int
        Fewest matched returns to accept an alignment; below it the prediction is kept.
    max_range : float, optional
        Returns beyond this many metres are not matched (``None``: all returns).
    """

    local_map_scans: int = option(10, help="key scans kept in the scan matcher's local map")
    keyframe_distance: float = option(0.2, help="motion (m) after which a scan joins the local map")
    keyframe_angle: float = option(0.1, help="turn (rad) after which a scan joins the local map")
    map_voxel: float = option(0.05, help="side (m) of the squares the local map is thinned to")
    scan_voxel: float = option(0.05, help="side (m) of the squares a matched scan is thinned to")
    normal_radius: float = option(
        0.2, help="radius (m) of the map neighbourhood a line is fitted to"
    )
    max_correspondence: float = option(0.5, help="largest distance (m) of a scan point to the map")
    point_sigma: float = option(0.02, help="noise (m) of a return along the wall's normal")
    huber: float = option(2.0, help="Huber threshold of the ICP residuals, in point_sigma")
    prior_sigma_xy: float = option(0.01, help="std (m) of the odometry's motion between scans, "
                                   "plus prior_translation_noise times the distance")
    prior_sigma_yaw: float = option(0.005, help="std (rad) of the odometry's turn between scans, "
                                    "plus prior_rotation_noise times the turn")
    prior_translation_noise: float = option(0.1, help="odometry's translation error per metre")
    prior_rotation_noise: float = option(0.1, help="odometry's rotation error per radian turned")
    motion_sigma_xy: float = option(0.3, help="std (m) of constant-velocity motion (no odometry)")
    motion_sigma_yaw: float = option(0.3, help="std (rad) of constant-velocity turns (no odometry)")
    max_iterations: int = option(30, help="Gauss-Newton iterations per scan")
    min_matches: int = option(20, help="fewest matched points to accept a scan's alignment")
    max_range: float | None = option(None, help="returns beyond this (m) are not matched")

    def __post_init__(self) -> None:
        for name in ("local_map_scans", "max_iterations", "min_matches"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("keyframe_distance", "keyframe_angle", "prior_translation_noise",
                     "prior_rotation_noise"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, value)
        for name in ("map_voxel", "scan_voxel", "normal_radius", "max_correspondence",
                     "point_sigma", "huber", "prior_sigma_xy", "prior_sigma_yaw",
                     "motion_sigma_xy", "motion_sigma_yaw"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
            object.__setattr__(self, name, value)
        if self.max_range is not None:
            value = float(self.max_range)
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"max_range must be finite and > 0 metres, got {value!r}")
            object.__setattr__(self, "max_range", value)


def _check_points(points, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputFormatError(f"{what} must be an (N, 2) array of x, y, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise InputFormatError(f"{what} must be finite (drop no-return beams first)")
    return pts


def _check_pose(pose, what: str) -> np.ndarray:
    values = np.asarray(pose, dtype=np.float64).reshape(-1)
    if values.size != 3 or not np.isfinite(values).all():
        raise InputFormatError(f"{what} must be three finite numbers x, y, yaw, got {pose!r}")
    return values


def voxel_downsample(points, voxel: float) -> np.ndarray:
    """One point per ``voxel × voxel`` square: the centroid of the points in it.

    Centroids (rather than one kept point per square) stay on the wall the points sample, so a
    thinned map does not snap the walls to a grid of its own, which biases ICP along corridors.

    Parameters
    ----------
    points : (N, 2) array_like of float
    voxel : float
        Side of the squares, metres (> 0).

    Returns
    -------
    (M, 2) ndarray of float64
        ``M <= N`` centroids, ordered by square (by column of squares, then row).

    Examples
    --------
    >>> voxel_downsample([[0.01, 0.0], [0.03, 0.02], [0.3, 0.0]], 0.1).round(6).tolist()
    [[0.02, 0.01], [0.3, 0.0]]
    """
    pts = _check_points(points, "points")
    if not (math.isfinite(voxel) and voxel > 0.0):
        raise ParameterError(f"voxel must be finite and > 0 metres, got {voxel!r}")
    if pts.shape[0] == 0:
        return pts.copy()
    keys = np.floor(pts / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    flat = keys[:, 0] * (int(keys[:, 1].max()) + 1) + keys[:, 1]
    _, square, count = np.unique(flat, return_inverse=True, return_counts=True)
    square = square.reshape(-1)
    sums = np.column_stack((np.bincount(square, weights=pts[:, 0]),
                            np.bincount(square, weights=pts[:, 1])))
    return sums / count[:, None]


def line_features(points, radius: float, *, tree: cKDTree | None = None,
                  max_neighbours: int = 10, max_flatness: float = 0.2):
    """A local line through every point: the principal axis of its neighbours.

    Parameters
    ----------
    points : (N, 2) array_like of float
    radius : float
        Neighbours are the points within this distance (metres), the point itself included,
        at most ``max_neighbours`` of the nearest.
    tree : cKDTree, optional
        A tree already built on ``points``.
    max_neighbours : int, keyword-only
    max_flatness : float, keyword-only
        Largest ratio of the neighbourhood's standard deviations across and along its axis for a
        line to count.

    Returns
    -------
    centres : (N, 2) ndarray of float64
        The mean of each point's neighbours: the line passes through it.
    normals : (N, 2) ndarray of float64
        Unit normal of each line.
    valid : (N,) ndarray of bool
        Whether the point has a line (3 or more neighbours, flatness within ``max_flatness``).
    neighbours : (N,) ndarray of int64
        How many points (itself included) lie within ``radius``, at most ``max_neighbours``.
    """
    pts = _check_points(points, "points")
    n = pts.shape[0]
    centres = pts.copy()
    normals = np.zeros((n, 2))
    valid = np.zeros(n, dtype=bool)
    if n < 3:
        return centres, normals, valid, np.ones(n, dtype=np.int64)
    tree = cKDTree(pts) if tree is None else tree
    k = min(max_neighbours, n)
    dist, idx = tree.query(pts, k=k, distance_upper_bound=radius)
    found = np.isfinite(dist)
    safe = np.where(found, idx, 0)
    weights = found.astype(np.float64)
    count = weights.sum(axis=1)
    neighbours = pts[safe]  # (N, k, 2)
    centres = (neighbours * weights[..., None]).sum(axis=1) / count[:, None]
    d = (neighbours - centres[:, None, :]) * weights[..., None]
    sxx = (d[..., 0] ** 2).sum(axis=1) / count
    syy = (d[..., 1] ** 2).sum(axis=1) / count
    sxy = (d[..., 0] * d[..., 1]).sum(axis=1) / count
    # Eigen-decomposition of the 2x2 covariance in closed form: the axis is at angle phi.
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    mean = 0.5 * (sxx + syy)
    half = np.sqrt((0.5 * (sxx - syy)) ** 2 + sxy**2)
    along, across = mean + half, np.maximum(mean - half, 0.0)
    normals = np.column_stack((-np.sin(phi), np.cos(phi)))
    with np.errstate(divide="ignore", invalid="ignore"):
        valid = (count >= 3) & (along > 0) & (across <= max_flatness**2 * along)
    return centres, normals, valid, count.astype(np.int64)


@dataclass(frozen=True, eq=False)
class AlignResult:
    """The outcome of :func:`align_points`.

    Attributes
    ----------
    pose : (3,) ndarray of float64
        The sensor's refined ``(x, y, yaw)`` in the map's frame.
    matches : int
        Returns matched to a map line at the last iteration.
    iterations : int
        Gauss-Newton iterations run.
    converged : bool
        Whether the last step was below the tolerance (default 1e-4 m and 1e-5 rad).
    rms : float
        Root mean square of the matched returns' point-to-line distances (m) at the last
        iteration (NaN when none matched).
    information : (3, 3) ndarray of float64
        The Gauss-Newton matrix at the solution (the scan's and the prior's information).
    """

    pose: np.ndarray
    matches: int
    iterations: int
    converged: bool
    rms: float
    information: np.ndarray = field(repr=False)


def align_points(
    points,
    map_points,
    map_centres,
    map_normals,
    initial,
    *,
    prior=None,
    prior_information=None,
    max_correspondence: float = 0.5,
    point_sigma: float = 0.02,
    huber: float = 2.0,
    max_iterations: int = 30,
    tree: cKDTree | None = None,
    map_usable=None,
    tolerance: tuple[float, float] = (1e-4, 1e-5),
) -> AlignResult:
    """Point-to-line ICP of one scan against map lines, with a prior on the pose.

    Minimises the module docstring's cost by Gauss-Newton, searching each return's nearest map
    point again at every iteration.

    Parameters
    ----------
    points : (N, 2) array_like of float
        Returns in the sensor frame (no-return beams already removed).
    map_points : (M, 2) array_like of float
        Map points in the fixed frame (the nearest one is each return's correspondence).
    map_centres, map_normals : (M, 2) array_like of float
        The line through each map point: a point on it and its unit normal
        (:func:`line_features`). A map point whose normal is all zero has no line: a return
        matched to it counts by its distance to the point (point-to-point, two rows), which
        keeps corners, clutter and thin legs in the fit.
    initial : (3,) array_like
        The sensor pose to start from, ``(x, y, yaw)`` in the fixed frame.
    prior : (3,) array_like, optional, keyword-only
        The predicted pose the prior term pulls toward (default ``initial``).
    prior_information : (3, 3) array_like, optional, keyword-only
        The prior's information matrix (inverse covariance) on ``(x, y, yaw)``; default zero
        (no prior: plain ICP).
    max_correspondence : float, keyword-only
        Largest return-to-map-point distance (m) of a correspondence.
    point_sigma : float, keyword-only
        Noise (m) of the point-to-line residuals.
    huber : float, keyword-only
        Huber threshold in units of ``point_sigma``.
    max_iterations : int, keyword-only
    tree : cKDTree, optional, keyword-only
        A tree already built on ``map_points``.
    map_usable : (M,) array_like of bool, optional, keyword-only
        Map points that may be matched (default all). A return whose nearest map point is not
        usable is not matched: isolated points, such as the sparse samples of a wall seen at
        grazing incidence, would pull point-to-point toward the sensor's own sampling pattern,
        which moves with the sensor (a bias toward no motion).
    tolerance : (float, float), keyword-only
        Converged when a step moves less than this many metres and turns less than this many
        radians.

    Returns
    -------
    AlignResult

    Examples
    --------
    Two perpendicular walls seen from a pose 5 cm and 0.02 rad off:

    >>> wall = np.linspace(0.0, 2.0, 41)
    >>> world = np.vstack([np.column_stack((wall, np.full(41, 1.0))),
    ...                    np.column_stack((np.full(41, 2.0), wall - 1.0))])
    >>> centres, normals, valid, _ = line_features(world, 0.3)
    >>> truth = np.array([0.3, 0.1, 0.2])
    >>> scan = transform_points(inverse(truth), world)
    >>> res = align_points(scan, world, centres, np.where(valid[:, None], normals, 0.0),
    ...                    truth + [0.05, -0.03, 0.02])
    >>> bool(np.abs(res.pose - truth).max() < 1e-6), res.converged
    (True, True)
    """
    pts = _check_points(points, "points")
    mpts = _check_points(map_points, "map_points")
    centres = _check_points(map_centres, "map_centres")
    normals = _check_points(map_normals, "map_normals")
    if not (centres.shape == normals.shape == mpts.shape):
        raise InputFormatError(
            f"map_points, map_centres and map_normals must have one row each per map point, got "
            f"shapes {mpts.shape}, {centres.shape}, {normals.shape}"
        )
    pose = _check_pose(initial, "initial pose").copy()
    prior_pose = pose.copy() if prior is None else _check_pose(prior, "prior pose")
    info = np.zeros((3, 3)) if prior_information is None else np.asarray(
        prior_information, dtype=np.float64)
    if info.shape != (3, 3) or not np.isfinite(info).all():
        raise InputFormatError(f"prior_information must be a finite 3x3 matrix, got {info!r}")
    for name, value in (("max_correspondence", max_correspondence),
                        ("point_sigma", point_sigma), ("huber", huber)):
        if not (math.isfinite(value) and value > 0.0):
            raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    if int(max_iterations) != max_iterations or max_iterations < 1:
        raise ParameterError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
    has_line = np.any(normals != 0.0, axis=1)
    usable = np.ones(mpts.shape[0], dtype=bool) if map_usable is None else np.asarray(
        map_usable, dtype=bool).reshape(-1)
    if usable.shape[0] != mpts.shape[0]:
        raise InputFormatError(
            f"map_usable must have one flag per map point ({mpts.shape[0]}), got {usable.shape[0]}"
        )
    if tree is None and mpts.shape[0]:
        tree = cKDTree(mpts)
    inv_var = 1.0 / point_sigma**2
    threshold = huber * point_sigma
    matches, rms, converged, iterations = 0, math.nan, False, 0
    hessian = info.copy()
    for iterations in range(1, int(max_iterations) + 1):  # noqa: B007 -- returned after the loop
        cos_t, sin_t = math.cos(pose[2]), math.sin(pose[2])
        rotated = np.column_stack((cos_t * pts[:, 0] - sin_t * pts[:, 1],
                                   sin_t * pts[:, 0] + cos_t * pts[:, 1]))
        world = rotated + pose[:2]
        if tree is not None and pts.shape[0]:
            dist, idx = tree.query(world, k=1, distance_upper_bound=max_correspondence)
            found = np.isfinite(dist)
            found[found] = usable[idx[found]]
        else:
            found = np.zeros(pts.shape[0], dtype=bool)
            idx = np.zeros(pts.shape[0], dtype=np.int64)
        on_line = found.copy()
        on_line[found] = has_line[idx[found]]
        on_point = found & ~on_line
        # Point-to-line rows, then two point-to-point rows (x, y) for map points with no line.
        j_line, j_point = idx[on_line], idx[on_point]
        n = np.vstack((normals[j_line],
                       np.tile([1.0, 0.0], (j_point.size, 1)),
                       np.tile([0.0, 1.0], (j_point.size, 1))))
        rot = np.vstack((rotated[on_line], rotated[on_point], rotated[on_point]))
        offset = np.vstack((world[on_line] - centres[j_line], world[on_point] - mpts[j_point],
                            world[on_point] - mpts[j_point]))
        residual = np.einsum("ij,ij->i", n, offset)
        # d(R p)/d(theta) is R p turned by +90 degrees.
        d_theta = n[:, 0] * -rot[:, 1] + n[:, 1] * rot[:, 0]
        jac = np.column_stack((n, d_theta))
        distance = np.abs(residual)
        point_distance = np.hypot(*(world[on_point] - mpts[j_point]).T)
        distance[j_line.size:] = np.tile(point_distance, 2)
        weight = np.where(distance <= threshold, 1.0, threshold / np.maximum(distance, 1e-300))
        matches = int(found.sum())
        rms = (
            float(np.sqrt(np.mean(distance[: j_line.size + j_point.size] ** 2))) if matches
            else math.nan
        )
        error = pose - prior_pose
        error[2] = float(wrap_angle(error[2]))
        hessian = (jac.T * (weight * inv_var)) @ jac + info
        gradient = (jac.T * (weight * inv_var)) @ residual + info @ error
        try:
            step = -np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:
            break  # nothing constrains some direction (no matches and no prior)
        if not np.isfinite(step).all():
            break
        pose = pose + step
        pose[2] = float(wrap_angle(pose[2]))
        if math.hypot(step[0], step[1]) < tolerance[0] and abs(step[2]) < tolerance[1]:
            converged = True
            break
    return AlignResult(pose=pose, matches=matches, iterations=iterations, converged=converged,
                       rms=rms, information=hessian)


class LocalMap:
    """A rolling window of key scans' points in the fixed frame, with a line at every point.

    Parameters
    ----------
    max_scans : int
        Key scans kept; adding one more drops the oldest.
    voxel : float
        The map is thinned to one point per ``voxel`` square (:func:`voxel_downsample`).
    normal_radius : float
        :func:`line_features`'s radius.
    """

    def __init__(self, max_scans: int, *, voxel: float, normal_radius: float) -> None:
        self.max_scans = int(max_scans)
        self.voxel = float(voxel)
        self.normal_radius = float(normal_radius)
        self._scans: list[np.ndarray] = []
        self.points = np.zeros((0, 2))
        self.centres = np.zeros((0, 2))
        self.normals = np.zeros((0, 2))
        self.usable = np.zeros(0, dtype=bool)
        self.tree: cKDTree | None = None

    def __len__(self) -> int:
        return len(self._scans)

    def add(self, points_fixed) -> None:
        """Add one key scan's points (fixed frame) and rebuild the lines."""
        self._scans.append(_check_points(points_fixed, "key scan points"))
        del self._scans[: max(0, len(self._scans) - self.max_scans)]
        self.points = voxel_downsample(np.vstack(self._scans), self.voxel)
        self.tree = cKDTree(self.points) if self.points.shape[0] else None
        centres, normals, valid, neighbours = line_features(self.points, self.normal_radius,
                                                            tree=self.tree)
        self.centres = centres
        self.normals = np.where(valid[:, None], normals, 0.0)
        self.usable = neighbours >= 3

    def clear(self) -> None:
        """Forget every key scan."""
        type(self).__init__(
            self, self.max_scans, voxel=self.voxel, normal_radius=self.normal_radius
        )


@dataclass(frozen=True, eq=False)
class MatchResult:
    """One scan's refined pose from :meth:`ScanMatcher.match`.

    Attributes
    ----------
    pose : (3,) ndarray of float64
        The sensor's refined pose in the fixed frame.
    predicted : (3,) ndarray of float64
        The prediction (from odometry, or constant velocity) the prior pulled toward.
    matched : bool
        Whether the alignment was accepted; when False, ``pose`` is ``predicted``.
    matches : int
        Returns matched to the local map.
    rms : float
        Their RMS point-to-line distance, m.
    keyframe : bool
        Whether the scan joined the local map.
    """

    pose: np.ndarray
    predicted: np.ndarray
    matched: bool
    matches: int
    rms: float
    keyframe: bool


class ScanMatcher:
    """Refine sensor poses scan by scan against a local map (the module docstring's method).

    Parameters
    ----------
    params : ScanMatchParams, optional
    initial_pose : (3,) array_like, keyword-only
        Where laser odometry (no odometry pose at the first scan) starts; default the origin.

    Examples
    --------
    A sensor in a 4 m × 3 m room, odometry that drifts 2 cm and 0.01 rad a step:

    >>> def room_scan(pose):
    ...     angles = pose[2] + np.linspace(-np.pi, np.pi, 360, endpoint=False)
    ...     d = np.column_stack((np.cos(angles), np.sin(angles)))
    ...     with np.errstate(divide="ignore"):
    ...         tx = np.where(d[:, 0] > 0, (4 - pose[0]) / d[:, 0], -pose[0] / d[:, 0])
    ...         ty = np.where(d[:, 1] > 0, (3 - pose[1]) / d[:, 1], -pose[1] / d[:, 1])
    ...     r = np.minimum(np.abs(tx), np.abs(ty))
    ...     return np.column_stack((r * np.cos(angles - pose[2]), r * np.sin(angles - pose[2])))
    >>> matcher = ScanMatcher()
    >>> truth = [np.array([1.0 + 0.1 * k, 1.0 + 0.05 * k, 0.05 * k]) for k in range(6)]
    >>> odom = [t + [0.02 * k, 0.0, 0.01 * k] for k, t in enumerate(truth)]
    >>> out = [matcher.match(room_scan(t), o) for t, o in zip(truth, odom)]
    >>> err = compose(inverse(truth[0]), truth[5]) - compose(inverse(out[0].pose), out[5].pose)
    >>> bool(np.abs(err).max() < 5e-3)  # the 5 cm map squares blur the corners a little
    True
    """

    def __init__(self, params: ScanMatchParams | None = None, *,
                 initial_pose=(0.0, 0.0, 0.0)) -> None:
        params = ScanMatchParams() if params is None else params
        if not isinstance(params, ScanMatchParams):
            raise ParameterError(f"params must be a ScanMatchParams, got {type(params).__name__}")
        self.params = params
        self.initial_pose = _check_pose(initial_pose, "initial_pose")
        self.map = LocalMap(params.local_map_scans, voxel=params.map_voxel,
                            normal_radius=params.normal_radius)
        self.reset()

    def reset(self) -> None:
        """Forget the local map and the previous poses."""
        self.map.clear()
        self._last_pose: np.ndarray | None = None
        self._last_odom: np.ndarray | None = None
        self._last_delta = np.zeros(3)
        self._keyframe_pose: np.ndarray | None = None
        self.n_scans = 0
        self.n_rejected = 0

    def match(self, points, odom_pose=None) -> MatchResult:
        """Refine one scan's pose and update the local map.

        Parameters
        ----------
        points : (N, 2) array_like of float
            The scan's returns in the sensor frame (:func:`evgrid.sensors.scan_to_points`: no
            NaN, no no-return beams).
        odom_pose : (3,) array_like, optional
            The sensor's pose in the fixed frame by odometry (or tf) at this scan. The motion
            between two scans' odometry poses is the prior; the odometry's absolute pose is used
            only at the first scan. ``None`` for every scan: laser odometry, starting at
            ``initial_pose``.

        Returns
        -------
        MatchResult
        """
        p = self.params
        pts = _check_points(points, "scan points")
        odom = None if odom_pose is None else _check_pose(odom_pose, "odometry pose")
        if p.max_range is not None and pts.shape[0]:
            pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= p.max_range]
        if self._last_pose is None:
            predicted = self.initial_pose.copy() if odom is None else odom.copy()
            sigmas = (p.prior_sigma_xy, p.prior_sigma_yaw)
        elif odom is not None and self._last_odom is not None:
            motion = compose(inverse(self._last_odom), odom)
            predicted = compose(self._last_pose, motion)
            # The odometry's error grows with the motion (the odometry model of AMCL's alphas).
            sigmas = (p.prior_sigma_xy + p.prior_translation_noise * math.hypot(*motion[:2]),
                      p.prior_sigma_yaw + p.prior_rotation_noise * abs(float(motion[2])))
        else:
            predicted = compose(self._last_pose, self._last_delta)
            sigmas = (p.motion_sigma_xy, p.motion_sigma_yaw)
        pose, matched, matches, rms = predicted, False, 0, math.nan
        if len(self.map):
            source = voxel_downsample(pts, p.scan_voxel)
            info = np.diag([sigmas[0] ** -2, sigmas[0] ** -2, sigmas[1] ** -2])
            res = align_points(
                source, self.map.points, self.map.centres, self.map.normals, predicted,
                prior=predicted, prior_information=info,
                max_correspondence=p.max_correspondence, point_sigma=p.point_sigma,
                huber=p.huber, max_iterations=p.max_iterations, tree=self.map.tree,
                map_usable=self.map.usable,
            )
            matches, rms = res.matches, res.rms
            if res.matches >= p.min_matches and np.isfinite(res.pose).all():
                pose, matched = res.pose, True
            else:
                self.n_rejected += 1
        keyframe = self._keyframe_pose is None or not len(self.map)
        if not keyframe:
            moved = compose(inverse(self._keyframe_pose), pose)
            keyframe = (math.hypot(moved[0], moved[1]) > p.keyframe_distance
                        or abs(moved[2]) > p.keyframe_angle)
        if keyframe and pts.shape[0]:
            self.map.add(transform_points(pose, pts))
            self._keyframe_pose = pose.copy()
        if self._last_pose is not None:
            self._last_delta = compose(inverse(self._last_pose), pose)
        self._last_pose = pose.copy()
        self._last_odom = None if odom is None else odom.copy()
        self.n_scans += 1
        return MatchResult(pose=pose.copy(), predicted=np.asarray(predicted, dtype=np.float64),
                           matched=matched, matches=matches, rms=rms, keyframe=bool(keyframe))


def _deskewed_points(scan, start, end, max_range) -> np.ndarray:
    """A scan's returns in the sensor frame at beam 0, each beam placed from its own pose."""
    from evgrid.sensors import scan_to_points

    if end is None or scan.n_beams < 2:
        return scan_to_points(scan, max_range=max_range)
    motion = compose(inverse(start), end)
    keep = scan.returns(max_range=max_range)
    fraction = (np.arange(scan.n_beams) / (scan.n_beams - 1))[keep]
    r = scan.ranges[keep]
    yaw = fraction * motion[2]  # the shortest way: compose wraps the turn to [-pi, pi)
    angles = yaw + scan.angles[keep]
    return np.column_stack((fraction * motion[0] + r * np.cos(angles),
                            fraction * motion[1] + r * np.sin(angles)))


class PoseCorrector:
    """Scan matching as a pose stage of a pipeline: the first sensor's scan corrects every pose.

    Per synchronised step, the first sensor's scan is matched (:class:`ScanMatcher`) from its
    pose by the pose source, and the correction ``refined ∘ inverse(pose)`` (a rigid motion of
    the fixed frame) is applied to every sensor's pose of the step, so that sensors on one robot
    stay rigidly together. With ``laser_odometry`` the poses given are the sensors' fixed places
    on a robot that does not know it moves (a static pose source): the scans are then the only
    motion source, starting from the first sensor's given pose.

    Parameters
    ----------
    params : ScanMatchParams, optional
    laser_odometry : bool, keyword-only
        The poses carry no motion (see above).
    max_range : float, optional, keyword-only
        Returns beyond this (m) are not matched (the pipeline's own ``max_range``).

    Examples
    --------
    >>> from evgrid.sensors import Scan
    >>> ranges = np.full(360, 2.0)  # a round room of radius 2 m around the sensor
    >>> scan = Scan(ranges, angle_min=-np.pi, angle_increment=np.pi / 180, range_min=0.1,
    ...             range_max=10.0)
    >>> corrector = PoseCorrector(laser_odometry=True)
    >>> corrector.correct([scan], [(1.0, 2.0, 0.0)])[0].tolist()
    [1.0, 2.0, 0.0]
    >>> corrector.summary()["mode"], corrector.summary()["scans"]
    ('laser odometry', 1)
    """

    def __init__(self, params: ScanMatchParams | None = None, *, laser_odometry: bool = False,
                 max_range: float | None = None) -> None:
        self.matcher = ScanMatcher(params)
        self.laser_odometry = bool(laser_odometry)
        self.max_range = max_range
        self._first: tuple[np.ndarray, np.ndarray] | None = None  # (refined, given) at scan 0
        self._last_refined: np.ndarray | None = None
        self._path = 0.0
        self._final = (0.0, 0.0)
        self._max = (0.0, 0.0)
        self._matched = 0
        self.correction = np.zeros(3)

    def correct(self, scans, poses, *, end_poses=None) -> list:
        """Correct one step's poses.

        Parameters
        ----------
        scans : sequence of Scan or None
            The step's scans, the first sensor's first (it must be there).
        poses : sequence of (3,) array_like or None
            Each sensor's pose in the fixed frame from the pose source (None where no scan).
        end_poses : sequence of (3,) array_like or None, optional, keyword-only
            The poses at the scans' ends (``Scan.end_stamp``): the first sensor's returns are
            then deskewed before matching, each from the pose interpolated at its beam's time,
            as :func:`evgrid.sensors.scan_to_grid` casts them.

        Returns
        -------
        list of (3,) ndarray of float64 or None
            The corrected poses, in the same order. ``self.correction`` then holds the step's
            correction, for other poses of the step (the poses at the scans' ends, for
            deskewing): ``compose(corrector.correction, pose)``.
        """
        if not scans or scans[0] is None or poses[0] is None:
            raise InputFormatError("scan matching needs the first sensor's scan and pose each step")
        given = _check_pose(poses[0], "the first sensor's pose")
        end = None if end_poses is None or end_poses[0] is None else _check_pose(
            end_poses[0], "the first sensor's pose at the scan's end")
        points = _deskewed_points(scans[0], given, end, self.max_range)
        if self._first is None and self.laser_odometry:
            self.matcher.initial_pose = given.copy()
        result = self.matcher.match(points, None if self.laser_odometry else given)
        refined = result.pose
        self._matched += int(result.matched)
        correction = compose(refined, inverse(given))
        self.correction = correction
        if self._first is None:
            self._first = (refined.copy(), given.copy())
        else:
            assert self._last_refined is not None  # set with _first, at the first scan
            self._path += float(np.hypot(*(refined[:2] - self._last_refined[:2])))
        self._last_refined = refined.copy()
        # drift_summary's offset, one scan at a time
        placed = compose(compose(self._first[0], inverse(self._first[1])), given)
        offset = (float(np.hypot(*(refined[:2] - placed[:2]))),
                  float(abs(wrap_angle(refined[2] - placed[2]))))
        self._final = offset
        self._max = (max(self._max[0], offset[0]), max(self._max[1], offset[1]))
        return [None if pose is None else compose(correction, _check_pose(pose, "pose"))
                for pose in poses]

    def summary(self) -> dict:
        """What scan matching did, for ``run.json`` and the node's status.

        Returns
        -------
        dict
            ``mode`` (``"refined odometry"`` or ``"laser odometry"``), ``scans``, ``matched``
            (scans whose alignment was accepted; the others kept the prediction),
            ``path_length_m`` (of the first sensor's corrected path, which also sums its small
            jitter), and the offset from the pose source's poses as :func:`drift_summary`
            defines it: ``final_translation_m``, ``final_rotation_rad``, ``max_translation_m``,
            ``max_rotation_rad``, ``translation_per_metre``. When refining, that is the drift
            against the odometry (or tf); in laser odometry the pose source is a robot standing
            still, so it is how far the robot went from where it started.
        """
        return {
            "mode": "laser odometry" if self.laser_odometry else "refined odometry",
            "scans": self.matcher.n_scans,
            "matched": self._matched,
            "path_length_m": self._path,
            "final_translation_m": self._final[0], "final_rotation_rad": self._final[1],
            "max_translation_m": self._max[0], "max_rotation_rad": self._max[1],
            "translation_per_metre": self._final[0] / self._path if self._path > 1e-3 else 0.0,
        }


def relative_pose_errors(estimated, reference, *, step: int = 1):
    """Errors of the relative poses between scans ``k`` and ``k + step``, against a reference.

    The relative pose ``inverse(P_k) ∘ P_{k+step}`` does not depend on where each trajectory
    starts or how its frame is turned, so two trajectories in different frames compare directly.

    Parameters
    ----------
    estimated, reference : (N, 3) array_like
        Poses ``(x, y, yaw)`` of the same N scans.
    step : int, keyword-only
        Scans between the two poses of a pair (>= 1).

    Returns
    -------
    translation : (N - step,) ndarray of float64
        ``|Δt_est - Δt_ref|``, m.
    rotation : (N - step,) ndarray of float64
        ``|wrap(Δθ_est - Δθ_ref)|``, rad.

    Examples
    --------
    >>> ref = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    >>> t, r = relative_pose_errors(ref + [[0, 0, 0], [0.1, 0, 0.02]], ref)
    >>> t.round(6).tolist(), r.round(6).tolist()
    ([0.1], [0.02])
    """
    est = np.asarray(estimated, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    if est.shape != ref.shape:
        raise InputFormatError(
            f"estimated and reference must hold the same scans, got {est.shape} and {ref.shape}"
        )
    if int(step) != step or step < 1:
        raise ParameterError(f"step must be an integer >= 1, got {step!r}")
    d_est = compose(inverse(est[:-step]), est[step:])
    d_ref = compose(inverse(ref[:-step]), ref[step:])
    translation = np.hypot(d_est[:, 0] - d_ref[:, 0], d_est[:, 1] - d_ref[:, 1])
    rotation = np.abs(wrap_angle(d_est[:, 2] - d_ref[:, 2]))
    return translation, rotation


def drift_summary(refined, odometry) -> dict:
    """How far the scan-matched poses drifted from the odometry, for ``run.json``.

    The odometry trajectory is first placed on the refined one at the first scan (both start
    together), so the offsets measure what scan matching changed since.

    Parameters
    ----------
    refined, odometry : (N, 3) array_like
        The same scans' poses, scan-matched and by odometry.

    Returns
    -------
    dict
        ``scans``; ``path_length_m`` (of the refined trajectory); ``final_translation_m``,
        ``final_rotation_rad`` (the offset at the last scan); ``max_translation_m``,
        ``max_rotation_rad``; ``translation_per_metre`` (final translation over path length, 0
        for a path shorter than 1 mm); ``median_step_correction_m``, ``median_step_correction_rad``
        (of the relative poses between consecutive scans).

    Examples
    --------
    >>> odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    >>> d = drift_summary(odom + [[0, 0, 0], [0, 0.1, 0], [0, 0.2, 0]], odom)
    >>> round(d["final_translation_m"], 6), round(d["max_translation_m"], 6)
    (0.2, 0.2)
    """
    ref = np.asarray(refined, dtype=np.float64).reshape(-1, 3)
    odo = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
    if ref.shape != odo.shape or ref.shape[0] == 0:
        raise InputFormatError(
            f"refined and odometry must hold the same scans (one or more), got {ref.shape} and "
            f"{odo.shape}"
        )
    placed = compose(compose(ref[0], inverse(odo[0])), odo)
    offset_t = np.hypot(ref[:, 0] - placed[:, 0], ref[:, 1] - placed[:, 1])
    offset_r = np.abs(wrap_angle(ref[:, 2] - placed[:, 2]))
    length = float(np.hypot(*np.diff(ref[:, :2], axis=0).T).sum()) if ref.shape[0] > 1 else 0.0
    if ref.shape[0] > 1:
        step_t, step_r = relative_pose_errors(ref, odo)
        median_t, median_r = float(np.median(step_t)), float(np.median(step_r))
    else:
        median_t = median_r = 0.0
    return {
        "scans": int(ref.shape[0]),
        "path_length_m": length,
        "final_translation_m": float(offset_t[-1]),
        "final_rotation_rad": float(offset_r[-1]),
        "max_translation_m": float(offset_t.max()),
        "max_rotation_rad": float(offset_r.max()),
        "translation_per_metre": float(offset_t[-1] / length) if length > 1e-3 else 0.0,
        "median_step_correction_m": median_t,
        "median_step_correction_rad": median_r,
    }
