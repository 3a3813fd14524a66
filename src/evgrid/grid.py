"""Grid geometry: resolution, origin, shape and frame; world <-> cell, alignment, rolling windows.

Conventions (those of nav_msgs/OccupancyGrid and its MapMetaData):

- ``origin`` is the world ``(x, y)`` of the outer corner of cell ``(0, 0)``; the grid is
  axis-aligned in its frame (yaw 0).
- The row index grows with ``y`` and the column index grows with ``x``, so a grid is stored
  row-major exactly like ``OccupancyGrid.data`` reshaped to ``(height, width)``.
- Cell ``(row, col)`` covers ``x`` in ``[ox + col*res, ox + (col+1)*res)`` and ``y`` in
  ``[oy + row*res, oy + (row+1)*res)``.

Everywhere else in evgrid arrays are indexed by rows and columns; ``x`` and ``y`` appear only in
the conversions of this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evgrid.errors import GeometryError

__all__ = ["GridGeometry", "RollingWindow", "align", "paste", "shift_array", "unknown_fill"]

# Coordinates within this many cells of a cell boundary are snapped onto it before flooring, so
# that 0.3 / 0.1 = 2.9999999999999996 lands in cell 3 as intended rather than in cell 2.
_BOUNDARY_SNAP_CELLS = 1e-9


def _floor_cells(value: np.ndarray) -> np.ndarray:
    """Floor of coordinates in cell units, snapping values within 1e-9 cells of an integer."""
    nearest = np.rint(value)
    snapped = np.where(np.abs(value - nearest) <= _BOUNDARY_SNAP_CELLS, nearest, value)
    return np.asarray(np.floor(snapped), dtype=np.int64)


@dataclass(frozen=True)
class GridGeometry:
    """Where a grid lies in the world: resolution, shape, origin and frame.

    Parameters
    ----------
    resolution : float
        Side of one square cell in metres, finite and > 0.
    shape : tuple of int
        ``(rows, cols) = (H, W)``, both >= 1.
    origin : tuple of float, optional
        World ``(x, y)`` in metres of the outer corner of cell ``(0, 0)``, as
        ``nav_msgs/MapMetaData.origin`` (with yaw 0). Default ``(0.0, 0.0)``.
    frame_id : str, optional
        The tf frame the grid is expressed in. Default ``"map"``.

    Raises
    ------
    GeometryError
        When a field is outside the ranges above.

    Examples
    --------
    >>> g = GridGeometry(resolution=0.5, shape=(4, 6), origin=(-1.0, 2.0))
    >>> g.world_to_cell(0.2, 2.7)
    (array(1), array(2))
    >>> g.cell_to_world(1, 2)
    (array(0.25), array(2.75))
    """

    resolution: float
    shape: tuple[int, int]
    origin: tuple[float, float] = (0.0, 0.0)
    frame_id: str = "map"

    def __post_init__(self) -> None:
        try:
            resolution = float(self.resolution)
        except (TypeError, ValueError) as err:
            raise GeometryError(
                f"resolution must be a number of metres per cell, got {self.resolution!r}"
            ) from err
        if not (math.isfinite(resolution) and resolution > 0.0):
            raise GeometryError(f"resolution must be finite and > 0, got {self.resolution!r}")
        shape = _pair(self.shape, "shape")
        if not all(isinstance(n, (int, np.integer)) and not isinstance(n, bool) for n in shape):
            raise GeometryError(f"shape must be two integers (rows, cols), got {self.shape!r}")
        rows, cols = int(shape[0]), int(shape[1])
        if rows < 1 or cols < 1:
            raise GeometryError(f"shape must be two integers >= 1 (rows, cols), got {self.shape!r}")
        origin = _pair(self.origin, "origin")
        try:
            ox, oy = float(origin[0]), float(origin[1])
        except (TypeError, ValueError) as err:
            raise GeometryError(
                f"origin must be two numbers (x, y) in metres, got {self.origin!r}"
            ) from err
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise GeometryError(f"origin must be finite (x, y) in metres, got {self.origin!r}")
        if not isinstance(self.frame_id, str):
            raise GeometryError(f"frame_id must be a str, got {self.frame_id!r}")
        object.__setattr__(self, "resolution", resolution)
        object.__setattr__(self, "shape", (rows, cols))
        object.__setattr__(self, "origin", (ox, oy))

    @classmethod
    def centered_at(
        cls,
        x: float,
        y: float,
        *,
        resolution: float,
        shape: tuple[int, int],
        frame_id: str = "map",
    ) -> GridGeometry:
        """The geometry whose centre cell ``(H // 2, W // 2)`` has its centre at ``(x, y)``.

        Parameters
        ----------
        x, y : float
            World point in metres.
        resolution : float
            Metres per cell.
        shape : tuple of int
            ``(H, W)``.
        frame_id : str, optional
            Frame of the grid.

        Returns
        -------
        GridGeometry
        """
        rows, cols = _pair(shape, "shape")
        res = float(resolution)
        origin = (float(x) - (int(cols) // 2 + 0.5) * res, float(y) - (int(rows) // 2 + 0.5) * res)
        return cls(resolution=resolution, shape=shape, origin=origin, frame_id=frame_id)

    @classmethod
    def around(
        cls,
        points,
        *,
        margin: float,
        resolution: float,
        frame_id: str = "map",
    ) -> GridGeometry:
        """The smallest grid covering points plus ``margin`` metres on every side.

        Parameters
        ----------
        points : (N, 2) array_like
            World ``(x, y)``, N >= 1.
        margin : float, keyword-only
            Metres added around the points' bounding box.
        resolution : float, keyword-only
        frame_id : str, keyword-only

        Returns
        -------
        GridGeometry
            Origin at the box's lower corner; ``ceil(side / resolution)`` cells a side.

        Examples
        --------
        >>> GridGeometry.around([[0.0, 0.0], [2.0, 1.0]], margin=1.0, resolution=0.5).shape
        (6, 8)
        """
        xy = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        lo = xy.min(axis=0) - margin
        hi = xy.max(axis=0) + margin
        rows, cols = (int(v) for v in np.ceil((hi - lo) / resolution)[::-1])
        return cls(resolution, (rows, cols), (float(lo[0]), float(lo[1])), frame_id)

    @property
    def height(self) -> int:
        """Number of rows ``H`` (OccupancyGrid ``info.height``)."""
        return self.shape[0]

    @property
    def width(self) -> int:
        """Number of columns ``W`` (OccupancyGrid ``info.width``)."""
        return self.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` in metres of the area the grid covers."""
        ox, oy = self.origin
        return (ox, ox + self.width * self.resolution, oy, oy + self.height * self.resolution)

    def world_to_cell(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices of world points (floor); points outside the grid get indices outside it.

        Parameters
        ----------
        x, y : array_like of float
            World coordinates in metres, broadcast together.

        Returns
        -------
        row, col : ndarray of int64
            The broadcast shape of ``x`` and ``y``. Use :meth:`contains` to tell which lie in the
            grid. A point on a cell boundary (within 1e-9 cells) belongs to the cell with the
            larger index, as ``floor`` says.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        col = _floor_cells((x - self.origin[0]) / self.resolution)
        row = _floor_cells((y - self.origin[1]) / self.resolution)
        return row, col

    def cell_to_world(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates of cell centres.

        Parameters
        ----------
        row, col : array_like of int
            Cell indices (need not lie inside the grid), broadcast together.

        Returns
        -------
        x, y : ndarray of float64
            Centres in metres, in the broadcast shape of ``row`` and ``col``.
        """
        row = np.asarray(row)
        col = np.asarray(col)
        x = self.origin[0] + (col + 0.5) * self.resolution
        y = self.origin[1] + (row + 0.5) * self.resolution
        return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates of every cell centre.

        Returns
        -------
        x, y : (H, W) ndarray of float64
            ``x[row, col]`` and ``y[row, col]`` are the centre of cell ``(row, col)``.
        """
        rows, cols = np.indices(self.shape)
        return self.cell_to_world(rows, cols)

    def contains(self, row, col) -> np.ndarray:
        """Whether cell indices lie inside the grid.

        Parameters
        ----------
        row, col : array_like of int
            Cell indices, broadcast together.

        Returns
        -------
        ndarray of bool
            The broadcast shape of ``row`` and ``col``.
        """
        row = np.asarray(row)
        col = np.asarray(col)
        return (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])

    def contains_point(self, x, y) -> np.ndarray:
        """Whether world points lie inside the grid (same boundary rule as :meth:`world_to_cell`).

        Parameters
        ----------
        x, y : array_like of float
            World coordinates in metres, broadcast together.

        Returns
        -------
        ndarray of bool
        """
        return self.contains(*self.world_to_cell(x, y))

    def shifted(self, drow: int, dcol: int) -> GridGeometry:
        """The same grid with its origin moved by whole cells.

        Parameters
        ----------
        drow, dcol : int
            Cells to move the origin by, along ``y`` and ``x``.

        Returns
        -------
        GridGeometry
        """
        ox, oy = self.origin
        origin = (ox + int(dcol) * self.resolution, oy + int(drow) * self.resolution)
        return GridGeometry(self.resolution, self.shape, origin, self.frame_id)

    def shift_from(self, previous: GridGeometry) -> tuple[int, int] | None:
        """Whole cells this grid's origin moved since ``previous``, or None if it is not the
        same grid moved on its lattice (another shape, resolution or frame, or a fractional
        move).

        Returns
        -------
        (drow, dcol) or None
            For :func:`shift_array` and :meth:`evgrid.DynamicGridDetector.shift`.

        Examples
        --------
        >>> g = GridGeometry(0.5, (4, 4))
        >>> g.shifted(1, -2).shift_from(g), g.shifted(1, 0).shift_from(GridGeometry(0.5, (4, 5)))
        ((1, -2), None)
        """
        if (previous.shape != self.shape or previous.resolution != self.resolution
                or previous.frame_id != self.frame_id):
            return None
        drow = (self.origin[1] - previous.origin[1]) / self.resolution
        dcol = (self.origin[0] - previous.origin[0]) / self.resolution
        if abs(drow - round(drow)) >= 1e-6 or abs(dcol - round(dcol)) >= 1e-6:
            return None
        return int(round(drow)), int(round(dcol))

    def overlap(self, other: GridGeometry) -> tuple[tuple[slice, slice], tuple[slice, slice]]:
        """The cells two grids of one lattice share, as slices into each.

        ``other``'s cell ``(0, 0)`` is placed on the cell of this grid that holds its centre, so
        grids of the same resolution whose origins differ by whole cells overlap exactly.

        Returns
        -------
        mine, theirs : (slice, slice)
            ``array_of_self[mine]`` and ``array_of_other[theirs]`` cover the same cells (both
            empty when the grids do not meet).

        Raises
        ------
        GeometryError
            Different frames or resolutions.

        Examples
        --------
        >>> canvas = GridGeometry(1.0, (4, 4))
        >>> canvas.overlap(GridGeometry(1.0, (2, 2), origin=(3.0, -1.0)))
        ((slice(0, 1, None), slice(3, 4, None)), (slice(1, 2, None), slice(0, 1, None)))
        """
        if other.frame_id != self.frame_id or other.resolution != self.resolution:
            raise GeometryError(
                f"cannot overlap a grid in {other.frame_id!r} at {other.resolution} m onto one in "
                f"{self.frame_id!r} at {self.resolution} m"
            )
        r0, c0 = (int(v) for v in self.world_to_cell(*other.cell_to_world(0, 0)))
        rows = slice(max(r0, 0), max(min(r0 + other.shape[0], self.shape[0]), max(r0, 0)))
        cols = slice(max(c0, 0), max(min(c0 + other.shape[1], self.shape[1]), max(c0, 0)))
        theirs = (slice(rows.start - r0, rows.stop - r0), slice(cols.start - c0, cols.stop - c0))
        return (rows, cols), theirs


def paste(canvas: np.ndarray, canvas_geometry: GridGeometry, window, window_geometry: GridGeometry,
          *, where=None, add: bool = False) -> np.ndarray:
    """Write (or add) a window's cells into a larger canvas of the same lattice, in place.

    Parameters
    ----------
    canvas : (H, W) ndarray
        Changed in place (an accumulator, such as a run's world map) and returned.
    canvas_geometry, window_geometry : GridGeometry
        Where each lies (:meth:`GridGeometry.overlap`).
    window : (h, w) array_like
    where : (h, w) array_like of bool, optional, keyword-only
        Only these window cells are written (default all).
    add : bool, keyword-only
        Add the window's values instead of writing them.

    Returns
    -------
    ndarray
        ``canvas``.

    Examples
    --------
    >>> canvas = np.zeros((3, 3), int)
    >>> paste(canvas, GridGeometry(1.0, (3, 3)), np.ones((2, 2), int),
    ...       GridGeometry(1.0, (2, 2), origin=(2.0, 2.0)), add=True).tolist()
    [[0, 0, 0], [0, 0, 0], [0, 0, 1]]
    """
    window = _check_grid(window, window_geometry, "window")
    _check_grid(canvas, canvas_geometry, "canvas")
    mine, theirs = canvas_geometry.overlap(window_geometry)
    part = window[theirs]
    if add:
        if where is None:
            canvas[mine] += part
        else:
            canvas[mine] += np.where(np.asarray(where)[theirs], part, 0)
        return canvas
    if where is None:
        canvas[mine] = part
    else:
        keep = np.asarray(where, dtype=bool)[theirs]
        canvas[mine][keep] = part[keep]
    return canvas


def _pair(value, name: str) -> tuple:
    try:
        items = tuple(value)
    except TypeError as err:
        raise GeometryError(f"{name} must be a pair, got {value!r}") from err
    if len(items) != 2:
        raise GeometryError(f"{name} must be a pair, got {value!r}")
    return items


def unknown_fill(array: np.ndarray) -> np.ndarray:
    """The value of a cell that knows nothing, for a grid of this kind.

    Parameters
    ----------
    array : (H, W) or (H, W, K) ndarray
        An OccupancyGrid-valued grid (or a state grid), or a mass grid with ``K = 2**n``.

    Returns
    -------
    ndarray
        ``-1`` (0-d, the array's dtype) for an ``(H, W)`` grid; the vacuous mass ``(K,)``
        (``m(Ω) = 1`` at index ``K - 1``, READING.md convention 1) for an ``(H, W, K)`` grid.
    """
    if array.ndim == 2:
        return np.array(-1, dtype=array.dtype)
    if array.ndim == 3:
        vacuous = np.zeros(array.shape[2], dtype=array.dtype)
        vacuous[-1] = 1
        return vacuous
    raise GeometryError(f"a grid must be (H, W) or (H, W, K), got an array of shape {array.shape}")


def _fill_value(array: np.ndarray, fill) -> np.ndarray:
    if fill is None:
        return unknown_fill(array)
    value = np.asarray(fill, dtype=array.dtype)
    expected = () if array.ndim == 2 else (array.shape[2],)
    if value.shape not in {(), expected}:
        raise GeometryError(
            f"fill must be a scalar or of shape {expected} for a grid of shape {array.shape}, "
            f"got shape {value.shape}"
        )
    return value


def _check_grid(array, geometry: GridGeometry, name: str) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim not in (2, 3):
        raise GeometryError(
            f"{name} must be (H, W) or (H, W, K), got an array of shape {array.shape}"
        )
    if array.shape[:2] != geometry.shape:
        raise GeometryError(
            f"{name} has shape {array.shape[:2]} but its geometry says {geometry.shape}"
        )
    return array


def align(
    grid,
    src_geometry: GridGeometry,
    dst_geometry: GridGeometry,
    *,
    fill=None,
) -> np.ndarray:
    """Resample a grid from one geometry onto another (nearest cell).

    Each destination cell takes the value of the source cell that contains its centre, so
    OccupancyGrid values and mass vectors are copied, never blended. Destination cells whose
    centre falls outside the source grid get ``fill``. When a destination centre falls exactly on
    a source cell boundary (downsampling by an even factor), the cell with the larger index wins.

    Parameters
    ----------
    grid : (H, W) or (H, W, K) array_like
        Values on ``src_geometry``: OccupancyGrid int8 values, states, or masses.
    src_geometry, dst_geometry : GridGeometry
        Where ``grid`` lies and where it is wanted. Their ``frame_id`` must be equal: evgrid does
        not look transforms up, the caller brings both grids into one frame first.
    fill : scalar or (K,) array_like, optional
        Value of destination cells the source does not cover. ``None`` (default) means unknown:
        ``-1`` for an ``(H, W)`` grid, the vacuous mass (1 at index ``K - 1``) for ``(H, W, K)``.

    Returns
    -------
    (H', W') or (H', W', K) ndarray
        New array of ``grid``'s dtype, ``(H', W') = dst_geometry.shape``.

    Raises
    ------
    GeometryError
        If the frames differ, or ``grid`` does not have ``src_geometry``'s shape.
    """
    if src_geometry.frame_id != dst_geometry.frame_id:
        raise GeometryError(
            f"cannot align a grid in frame {src_geometry.frame_id!r} onto frame "
            f"{dst_geometry.frame_id!r}; transform it into one frame first"
        )
    grid = _check_grid(grid, src_geometry, "grid")
    fill_value = _fill_value(grid, fill)
    x, y = dst_geometry.cell_centers()
    rows, cols = src_geometry.world_to_cell(x, y)
    inside = src_geometry.contains(rows, cols)
    out = np.empty(dst_geometry.shape + grid.shape[2:], dtype=grid.dtype)
    out[...] = fill_value
    out[inside] = grid[rows[inside], cols[inside]]
    return out


def shift_array(array, drow: int, dcol: int, *, fill=None, out: np.ndarray | None = None):
    """Move a grid's contents to follow an origin shifted by whole cells.

    After the origin moves by ``(drow, dcol)`` cells (as :meth:`RollingWindow.recenter` returns),
    the world cell that was at index ``(r, c)`` is at ``(r - drow, c - dcol)``::

        new[r, c] = old[r + drow, c + dcol]   if that index is inside the grid, else fill

    Parameters
    ----------
    array : (H, W) or (H, W, K) array_like
        A grid of any dtype: OccupancyGrid values, states, flags, or masses.
    drow, dcol : int
        The origin's move in cells, along ``y`` (rows) and ``x`` (columns).
    fill : scalar or (K,) array_like, optional
        Value of the cells that enter the grid. ``None`` (default) means unknown: ``-1`` for an
        ``(H, W)`` grid, the vacuous mass (1 at index ``K - 1``) for ``(H, W, K)``. Pass
        ``fill=False`` for a boolean grid.
    out : ndarray, optional
        Where to write the result (same shape and dtype as ``array``); it may be ``array`` itself,
        which shifts in place without a second full-size buffer being kept.

    Returns
    -------
    ndarray
        ``out`` if given, else a new array of ``array``'s shape and dtype.

    Examples
    --------
    >>> a = np.arange(6, dtype=np.int8).reshape(2, 3)
    >>> shift_array(a, 0, 1)
    array([[ 1,  2, -1],
           [ 4,  5, -1]], dtype=int8)
    """
    array = np.asarray(array)
    if array.ndim not in (2, 3):
        raise GeometryError(
            f"array must be (H, W) or (H, W, K), got an array of shape {array.shape}"
        )
    drow, dcol = _whole_cells(drow, "drow"), _whole_cells(dcol, "dcol")
    fill_value = _fill_value(array, fill)
    if out is None:
        out = np.empty_like(array)
    elif out.shape != array.shape or out.dtype != array.dtype:
        raise GeometryError(
            f"out must have shape {array.shape} and dtype {array.dtype}, "
            f"got {out.shape} and {out.dtype}"
        )
    rows, cols = array.shape[:2]
    if abs(drow) >= rows or abs(dcol) >= cols:
        out[...] = fill_value
        return out
    dst_rows = slice(max(0, -drow), rows - max(0, drow))
    src_rows = slice(max(0, drow), rows - max(0, -drow))
    dst_cols = slice(max(0, -dcol), cols - max(0, dcol))
    src_cols = slice(max(0, dcol), cols - max(0, -dcol))
    # NumPy buffers overlapping copies, so out may be array itself.
    out[dst_rows, dst_cols] = array[src_rows, src_cols]
    if drow > 0:
        out[rows - drow :] = fill_value
    elif drow < 0:
        out[: -drow] = fill_value
    if dcol > 0:
        out[:, cols - dcol :] = fill_value
    elif dcol < 0:
        out[:, : -dcol] = fill_value
    return out


def _whole_cells(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise GeometryError(f"{name} must be a whole number of cells (int), got {value!r}")
    return int(value)


class RollingWindow:
    """A fixed-size, world-aligned grid window that follows the robot by whole cells.

    The window never rotates and its origin stays on the lattice of the initial geometry
    (``origin0 + k * resolution``), so cells keep their world position between steps and a
    posterior shifted with :func:`shift_array` stays aligned with the new sensor grids. This is
    the paper's requirement that the grids at t-1 and t be "adjusted to the same framework".

    Parameters
    ----------
    geometry : GridGeometry
        The initial window: its shape, resolution, frame and the lattice its origin moves on.
    slack_cells : int, optional
        The window moves only when the robot's cell is more than this many cells away from the
        centre cell ``(H // 2, W // 2)`` along rows or columns; it then re-centres fully.
        Default 0: re-centre whenever the robot leaves the centre cell.

    Examples
    --------
    >>> w = RollingWindow(GridGeometry.centered_at(0.0, 0.0, resolution=1.0, shape=(5, 5)))
    >>> w.recenter(2.2, -1.1)
    (-1, 2)
    >>> w.geometry.origin
    (-0.5, -3.5)
    """

    def __init__(self, geometry: GridGeometry, *, slack_cells: int = 0) -> None:
        if not isinstance(geometry, GridGeometry):
            raise GeometryError(f"geometry must be a GridGeometry, got {type(geometry).__name__}")
        slack = _whole_cells(slack_cells, "slack_cells")
        if slack < 0:
            raise GeometryError(f"slack_cells must be >= 0, got {slack_cells!r}")
        self._initial = geometry
        self._slack = slack
        self._offset = (0, 0)
        self._geometry = geometry

    @property
    def geometry(self) -> GridGeometry:
        """The window's current geometry."""
        return self._geometry

    @property
    def offset(self) -> tuple[int, int]:
        """``(rows, cols)`` the origin has moved in total since construction."""
        return self._offset

    def recenter(self, x: float, y: float) -> tuple[int, int]:
        """Move the window so that world point ``(x, y)`` is in (or near) its centre cell.

        Parameters
        ----------
        x, y : float
            The robot's position in the window's frame, in metres.

        Returns
        -------
        drow, dcol : int
            How many cells the origin moved (0, 0 when it stayed). Pass them to
            :func:`shift_array` for every grid kept between steps.
        """
        if not (math.isfinite(float(x)) and math.isfinite(float(y))):
            raise GeometryError(f"robot position must be finite, got ({x!r}, {y!r})")
        row, col = self._geometry.world_to_cell(x, y)
        drow = int(row) - self._geometry.shape[0] // 2
        dcol = int(col) - self._geometry.shape[1] // 2
        if abs(drow) <= self._slack and abs(dcol) <= self._slack:
            return 0, 0
        self._offset = (self._offset[0] + drow, self._offset[1] + dcol)
        # From the initial origin, so that many small moves do not accumulate rounding.
        self._geometry = self._initial.shifted(*self._offset)
        return drow, dcol

    def shift(self, array, drow: int, dcol: int, *, fill=None) -> np.ndarray:
        """:func:`shift_array` of ``array``, checked against the window's shape."""
        array = _check_grid(array, self._geometry, "array")
        return shift_array(array, drow, dcol, fill=fill)
