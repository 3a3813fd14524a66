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
    no_return_range: float | None = None,
    silent=None,
    dropout_gap: int = 0,
    hit_margin: float = 0.0,
    grazing_angle: float | None = None,
    normal_gap: float = 0.5,
    end_pose=None,
) -> np.ndarray:
    """Per-beam, per-cell twin of :func:`evgrid.sensors.scan_to_grid`, with the real-laser options.

    Each beam's pose is interpolated between ``pose`` and ``end_pose``; its end point is found;
    the surface's normal at a return comes from the chord of its neighbouring returns within
    ``normal_gap``; a grazing return's free segment stops ``max(hit_margin, res) / cos(theta)``
    before it; every cell the free segment's interior crosses is free unless its centre lies
    within ``hit_margin`` of a return; returns are occupied.
    """
    x, y, yaw = (float(v) for v in pose)
    n = scan.n_beams
    if end_pose is None or n < 2:
        x1, y1, turn = x, y, 0.0
    else:
        x1, y1 = float(end_pose[0]), float(end_pose[1])
        turn = math.remainder(float(end_pose[2]) - yaw, 2 * math.pi)
    limit = scan.range_max if max_range is None else min(float(max_range), scan.range_max)
    clear = limit if no_return_range is None else min(limit, float(no_return_range))
    silent = np.zeros(n, bool) if silent is None else np.asarray(silent, bool)
    returns = [not (math.isnan(r) or r < scan.range_min) and r < scan.range_max and r <= limit
               for r in scan.ranges]
    starts, ends, is_hit, used = [], [], [], []
    for i, (r, angle) in enumerate(zip(scan.ranges, scan.angles)):
        f = i / (n - 1) if n > 1 else 0.0
        start = (x + f * (x1 - x), y + f * (y1 - y))
        heading = yaw + f * turn + angle
        starts.append(start)
        is_return = not (math.isnan(r) or r < scan.range_min) and r < scan.range_max and r <= limit
        ok = not (math.isnan(r) or r == -math.inf or r < scan.range_min)  # REP 117
        if ok and not is_return and (no_return == "ignore" or silent[i] or clear <= 0):
            ok = False
        length = r if is_return else clear
        if not is_return and dropout_gap > 0:
            # the returns on either side of beam i, if any, and the run between them
            left = next((j for j in range(i - 1, -1, -1) if returns[j]), None)
            right = next((j for j in range(i + 1, n) if returns[j]), None)
            if left is not None and right is not None and right - left - 1 <= dropout_gap:
                stop = max(hit_margin, geometry.resolution)
                length = min(length, max(min(scan.ranges[left], scan.ranges[right]) - stop, 0.0))
                if length <= 0.0:
                    ok = False
        ends.append((start[0] + length * math.cos(heading), start[1] + length * math.sin(heading))
                    if ok else (math.nan, math.nan))
        is_hit.append(ok and is_return)
        used.append(ok)
    starts, ends = np.asarray(starts), np.asarray(ends)
    res = geometry.resolution
    margin = max(hit_margin, res)
    free = np.zeros(geometry.shape, dtype=bool)
    occupied = np.zeros(geometry.shape, dtype=bool)
    for i in range(n):
        if not used[i]:
            continue
        start, end = starts[i], ends[i]
        beam = end - start
        fraction = 1.0
        if is_hit[i] and grazing_angle is not None and grazing_angle < 90:
            chord = np.zeros(2)
            for j in (i - 1, i + 1):
                if 0 <= j < n and is_hit[j] and np.hypot(*(ends[j] - end)) <= normal_gap:
                    chord += (ends[j] - end) * (1 if j > i else -1)
            length = np.hypot(*beam)
            if np.hypot(*chord) > 0 and length > 0:
                cos_incidence = abs(beam[0] * chord[1] - beam[1] * chord[0]) / (
                    length * np.hypot(*chord))
                if cos_incidence < math.cos(math.radians(grazing_angle)):
                    stop = margin / cos_incidence if cos_incidence > 0 else math.inf
                    fraction = 1.0 - stop / length if stop < length else 0.0
        if fraction > 0.0:
            free |= segment_crosses_cells(geometry, tuple(start), tuple(start + fraction * beam))
        if is_hit[i]:
            row, col = geometry.world_to_cell(end[0], end[1])
            if geometry.contains(row, col):
                occupied[row, col] = True
    if hit_margin > 0:
        rows, cols = np.indices(geometry.shape)
        cx = geometry.origin[0] + (cols + 0.5) * res
        cy = geometry.origin[1] + (rows + 0.5) * res
        for i in range(n):
            if is_hit[i]:
                free &= np.hypot(cx - ends[i][0], cy - ends[i][1]) > hit_margin
    out = np.full(geometry.shape, -1, dtype=np.int8)
    out[free] = 0
    out[occupied] = 100
    return out
