"""Ray casting of laser scans into int8 occupancy grids (exact supercover traversal).

Private: the checked wrapper is :func:`evgrid.sensors.scan_to_grid`, the reference twin is
``tests/reference_raycast.py``. Coordinates here are in cell units: ``u`` along columns (x),
``v`` along rows (y), with the grid covering ``[0, W) x [0, H)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

UNKNOWN = np.int8(-1)
FREE = np.int8(0)
OCCUPIED = np.int8(100)

# Coordinates within this many cells of a cell boundary snap onto it (as GridGeometry does).
_SNAP = 1e-9


@njit(cache=True, inline="always")
def _floor_snapped(value):
    nearest = math.floor(value + 0.5)
    if abs(value - nearest) <= _SNAP:
        return np.int64(nearest)
    return np.int64(math.floor(value))


@njit(cache=True, inline="always")
def _clamp(value, upper):
    return min(max(value, 0), upper)


@njit(cache=True, inline="always")
def _sweep(flat, a0, b0, a1, b1, n_major, n_minor, stride_major, stride_minor):
    """Mark free every cell the segment (a0, b0) -> (a1, b1) crosses, one major cell at a time.

    ``a`` is the major axis (``|a1 - a0| >= |b1 - b0|``), so within one major-axis cell (a
    "column") the minor coordinate moves by at most one cell, and the crossed cells of the
    column are those of the minor coordinate where the segment enters and where it leaves it
    (one or two cells). This visits exactly the cells of an Amanatides–Woo traversal, with one
    iteration per column instead of one per cell and no data-dependent branch. The segment lies
    in the grid box up to rounding, which the clamps absorb, so every write is in bounds.
    """
    slope = (b1 - b0) / (a1 - a0) if a1 != a0 else 0.0
    # Truncation is floor for coordinates >= 0; the clamps catch -0.x from rounding.
    col = _clamp(np.int64(a0), n_major - 1)
    last = _clamp(np.int64(a1), n_major - 1)
    row_in = _clamp(np.int64(b0), n_minor - 1)
    if last >= col:
        step = 1
        n_steps = last - col
        b = b0 + ((col + 1) - a0) * slope  # minor coordinate where the segment leaves col
    else:
        step = -1
        n_steps = col - last
        b = b0 + (col - a0) * slope
    # Accumulated rounding: about n_steps * |b| * 1e-16 cells, 1e-10 for a 30 m, 0.05 m beam.
    b_step = step * slope
    # Unsigned indices: NumPy-style negative-index wrapping would cost a test per write.
    base = np.uint64(col * stride_major)
    base_step = np.int64(step * stride_major)
    minor = np.uint64(stride_minor)
    for _ in range(n_steps):
        row_out = _clamp(np.int64(b), n_minor - 1)
        flat[base + np.uint64(row_in) * minor] = FREE
        flat[base + np.uint64(row_out) * minor] = FREE
        row_in = row_out
        base = np.uint64(np.int64(base) + base_step)
        b += b_step
    row_out = _clamp(np.int64(b1), n_minor - 1)
    flat[base + np.uint64(row_in) * minor] = FREE
    flat[base + np.uint64(row_out) * minor] = FREE


@njit(cache=True)
def cast_scan(
    out,
    ranges,
    angle_min,
    angle_increment,
    range_min,
    range_max,
    limit,
    free_on_no_return,
    u0,
    v0,
    yaw,
    cells_per_metre,
):
    """Mark the cells of every beam of one scan in ``out``, in place.

    Parameters
    ----------
    out : (H, W) ndarray of int8, C-contiguous
        Filled with -1 by the caller; crossed cells become 0, hit cells 100 (hits win).
    ranges : (N,) ndarray of float64
        The scan's ranges in metres (REP 117 values).
    angle_min, angle_increment : float
        Beam ``i`` points at ``yaw + angle_min + i * angle_increment`` (radians).
    range_min, range_max : float
        The scan's limits in metres.
    limit : float
        Longest usable beam in metres, ``<= range_max``; longer returns are "no return".
    free_on_no_return : bool
        Whether a beam with no return clears the cells up to ``limit``.
    u0, v0 : float
        Sensor position in cell units (``(x - ox) / res``, ``(y - oy) / res``).
    yaw : float
        Sensor heading in the grid frame, radians.
    cells_per_metre : float
        ``1 / resolution``.
    """
    height, width = out.shape
    flat = out.reshape(height * width)
    n_beams = ranges.shape[0]
    hits = np.empty(n_beams, dtype=np.int64)
    n_hits = 0
    start_inside = 0.0 <= u0 < width and 0.0 <= v0 < height
    for i in range(n_beams):
        r = ranges[i]
        if not (r >= range_min):  # NaN, -inf and returns closer than range_min: no information
            continue
        hit = True
        if r >= range_max or r > limit:  # +inf or out of range: no return within the limit
            if not free_on_no_return:
                continue
            r = limit
            hit = False
        angle = yaw + (angle_min + i * angle_increment)
        du = r * math.cos(angle) * cells_per_metre
        dv = r * math.sin(angle) * cells_per_metre
        # Liang–Barsky clip of the segment u0 + t du, v0 + t dv, t in [0, 1], to the grid box.
        t0 = 0.0
        t1 = 1.0
        if not start_inside or not (0.0 <= u0 + du < width and 0.0 <= v0 + dv < height):
            rejected = False
            for side in range(4):
                if side == 0:
                    p, q = -du, u0
                elif side == 1:
                    p, q = du, width - u0
                elif side == 2:
                    p, q = -dv, v0
                else:
                    p, q = dv, height - v0
                if p == 0.0:
                    if q < 0.0:
                        rejected = True
                        break
                else:
                    t = q / p
                    if p < 0.0:
                        if t > t0:
                            t0 = t
                    elif t < t1:
                        t1 = t
            if rejected or t0 > t1 or (t0 == t1 and not (t0 == 0.0 and start_inside)):
                continue
        if t0 == 0.0:
            pu, pv = u0, v0
        else:
            pu, pv = u0 + t0 * du, v0 + t0 * dv
        qu, qv = u0 + t1 * du, v0 + t1 * dv
        if abs(du) >= abs(dv):
            _sweep(flat, pu, pv, qu, qv, width, height, 1, width)
        else:
            _sweep(flat, pv, pu, qv, qu, height, width, width, 1)
        if hit and t1 == 1.0:
            end_u = _floor_snapped(qu)
            end_v = _floor_snapped(qv)
            if 0 <= end_u < width and 0 <= end_v < height:
                hits[n_hits] = end_v * width + end_u
                n_hits += 1
    for k in range(n_hits):
        flat[hits[k]] = OCCUPIED
