"""Moving objects: connected components of a step's dynamic cells.

A detector step flags cells as recently occupied (``state == occupied`` and ``dynamic``) or
recently free (``state == free`` and ``dynamic``). Each kind is clustered on its own into
8-connected (or 4-connected) components with :func:`scipy.ndimage.label`; components smaller than
``min_cells`` are dropped as noise. Pure: arrays in, records out. The work grows with the flagged
cells and their bounding box, not with the grid.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry

__all__ = ["DynamicObject", "find_objects", "objects_from_state"]

ObjectKind = Literal["recently_occupied", "recently_free"]

_STRUCTURES = {
    4: ndimage.generate_binary_structure(2, 1),
    8: ndimage.generate_binary_structure(2, 2),
}


@dataclass(frozen=True)
class DynamicObject:
    """One cluster of dynamic cells.

    Attributes
    ----------
    kind : {"recently_occupied", "recently_free"}
    x, y : float
        Centroid of the cells' centres, in the grid's frame (metres).
    row, col : float
        The same centroid in (fractional) cell indices.
    cells : int
        Number of cells.
    area : float
        ``cells * resolution**2`` in square metres.
    """

    kind: ObjectKind
    x: float
    y: float
    row: float
    col: float
    cells: int
    area: float


def find_objects(
    recently_occupied,
    recently_free,
    geometry: GridGeometry,
    *,
    min_cells: int = 3,
    connectivity: Literal[4, 8] = 8,
) -> list[DynamicObject]:
    """Cluster two boolean masks of dynamic cells into objects.

    Parameters
    ----------
    recently_occupied, recently_free : (H, W) array_like of bool
        The step's dynamic cells of each kind.
    geometry : GridGeometry
        Their grid (``shape == (H, W)``), for the centroid in metres.
    min_cells : int, keyword-only
        Smallest component kept (>= 1).
    connectivity : {4, 8}, keyword-only
        Cells touching by an edge (4) or also by a corner (8) belong together.

    Returns
    -------
    list of DynamicObject
        Recently occupied objects first, then recently free; within a kind, largest first
        (ties by row, then column of the centroid).

    Raises
    ------
    GeometryError
        A mask's shape differs from ``geometry.shape``.
    ParameterError
        ``min_cells < 1`` or a connectivity other than 4 or 8.

    Examples
    --------
    >>> geo = GridGeometry(resolution=0.5, shape=(4, 4))
    >>> occ = np.zeros((4, 4), bool); occ[0, 0:2] = True
    >>> [(o.kind, o.x, o.y, o.cells) for o in find_objects(occ, np.zeros((4, 4), bool), geo,
    ...                                                      min_cells=2)]
    [('recently_occupied', 0.5, 0.25, 2)]
    """
    if connectivity not in _STRUCTURES:
        raise ParameterError(f"connectivity must be 4 or 8, got {connectivity!r}")
    if int(min_cells) != min_cells or min_cells < 1:
        raise ParameterError(f"min_cells must be an integer >= 1, got {min_cells!r}")
    shape = tuple(int(v) for v in geometry.shape)
    resolution = float(geometry.resolution)
    objects: list[DynamicObject] = []
    layers: tuple[tuple[ObjectKind, np.ndarray], ...] = (
        ("recently_occupied", recently_occupied), ("recently_free", recently_free)
    )
    for kind, mask in layers:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != shape:
            raise GeometryError(f"{kind} mask has shape {mask.shape}, the grid has {shape}")
        flat = np.flatnonzero(mask)  # the flagged cells, in raster order
        if flat.size == 0:
            continue
        rows, cols = np.divmod(flat, shape[1])
        # Label only the flagged cells' bounding box and sum only over the flagged cells: a
        # step flags a few dozen of the window's 10**5 cells. Labels are numbered in raster
        # order in the box as in the whole grid, and the centroids are sums of whole cell
        # indices (exact in float64) divided by the count, as ndimage.center_of_mass gives.
        r0, c0 = int(rows[0]), int(cols.min())
        box = mask[r0:int(rows[-1]) + 1, c0:int(cols.max()) + 1]
        labels, count = ndimage.label(box, structure=_STRUCTURES[connectivity])
        label_of = labels[rows - r0, cols - c0]
        sizes = np.bincount(label_of, minlength=count + 1)[1:]
        counts = sizes.astype(np.float64)
        centres = np.stack([
            np.bincount(label_of, weights=rows.astype(np.float64), minlength=count + 1)[1:],
            np.bincount(label_of, weights=cols.astype(np.float64), minlength=count + 1)[1:],
        ], axis=-1) / counts[:, None]
        found = []
        for size, (row, col) in zip(sizes, centres.reshape(-1, 2)):
            if size < min_cells:
                continue
            x, y = geometry.cell_to_world(col=col, row=row)
            found.append(DynamicObject(
                kind=kind,
                x=float(x), y=float(y),
                row=float(row), col=float(col), cells=int(size),
                area=float(size) * resolution * resolution,
            ))
        found.sort(key=lambda o: (-o.cells, o.row, o.col))
        objects.extend(found)
    return objects


def objects_from_state(
    state,
    dynamic,
    geometry: GridGeometry,
    *,
    min_cells: int = 3,
    connectivity: Literal[4, 8] = 8,
    free_index: int = 0,
    occupied_index: int = 1,
) -> list[DynamicObject]:
    """:func:`find_objects` on a detector result: ``dynamic`` split by the binary ``state``.

    Parameters
    ----------
    state : (H, W) array_like of int
        ``res.state`` (-1 unknown, 0 free, 1 occupied in the binary frame).
    dynamic : (H, W) array_like of bool
        ``res.dynamic``.
    geometry, min_cells, connectivity
        As in :func:`find_objects`.
    free_index, occupied_index : int, keyword-only
        The frame elements read as "free" and "occupied".
    """
    state = np.asarray(state)
    dynamic = np.asarray(dynamic, dtype=bool)
    if state.shape != dynamic.shape:
        raise GeometryError(f"state has shape {state.shape}, dynamic has {dynamic.shape}")
    return find_objects(
        dynamic & (state == occupied_index), dynamic & (state == free_index), geometry,
        min_cells=min_cells, connectivity=connectivity,
    )
