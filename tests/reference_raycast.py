"""Slow, obviously-correct twin of the ray-casting kernel (``evgrid._kernels.raycast``).

For every beam it tests every cell of the grid directly: a cell is crossed when the beam's
segment meets the cell's open interior (a slab test in world coordinates). Crossed cells are
free, the cell that contains the return (``GridGeometry.world_to_cell``) is occupied, and
occupied wins over free. No traversal, no clipping: cells outside the grid are never looked at.

It agrees with the kernel except at ties the kernel documents: a beam through an exact cell
corner (the kernel marks one of the two cells beside the corner, this twin neither) or along an
exact cell boundary.
"""

from __future__ import annotations

import math

import numpy as np

from evgrid.grid import GridGeometry
from evgrid.sensors import Scan


def segment_crosses_cells(geometry: GridGeometry, start, end) -> np.ndarray:
    """``(H, W)`` bool: cells whose open interior the segment ``start -> end`` meets."""
    rows, cols = np.indices(geometry.shape)
    res = geometry.resolution
    lows = (geometry.origin[0] + cols * res, geometry.origin[1] + rows * res)
    highs = (lows[0] + res, lows[1] + res)
    t_enter = np.zeros(geometry.shape)
    t_exit = np.ones(geometry.shape)
    for axis in range(2):
        p, d = start[axis], end[axis] - start[axis]
        if d == 0.0:
            # Parallel to this axis' slab: inside it for all t, or never.
            outside = ~((lows[axis] < p) & (p < highs[axis]))
            t_exit = np.where(outside, -1.0, t_exit)
        else:
            t_a = (lows[axis] - p) / d
            t_b = (highs[axis] - p) / d
            t_enter = np.maximum(t_enter, np.minimum(t_a, t_b))
            t_exit = np.minimum(t_exit, np.maximum(t_a, t_b))
    return t_enter < t_exit


def reference_scan_to_grid(
    scan: Scan,
    geometry: GridGeometry,
    pose,
    *,
    max_range: float | None = None,
    no_return: str = "free",
) -> np.ndarray:
    """Per-beam, per-cell twin of :func:`evgrid.sensors.scan_to_grid`."""
    x, y, yaw = (float(v) for v in pose)
    limit = scan.range_max if max_range is None else min(float(max_range), scan.range_max)
    free = np.zeros(geometry.shape, dtype=bool)
    occupied = np.zeros(geometry.shape, dtype=bool)
    for r, angle in zip(scan.ranges, scan.angles):
        if math.isnan(r) or r == -math.inf or r < scan.range_min:
            continue  # REP 117: no measurement, too close, or invalid
        is_return = r < scan.range_max and r <= limit
        if not is_return:
            if no_return == "ignore":
                continue
            r = limit
        heading = yaw + angle
        end = (x + r * math.cos(heading), y + r * math.sin(heading))
        crossed = segment_crosses_cells(geometry, (x, y), end)
        if is_return:
            row, col = geometry.world_to_cell(end[0], end[1])
            if geometry.contains(row, col):
                occupied[row, col] = True
                crossed[row, col] = False
        free |= crossed
    out = np.full(geometry.shape, -1, dtype=np.int8)
    out[free] = 0
    out[occupied] = 100
    return out
