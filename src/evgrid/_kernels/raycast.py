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
    no_return_limit=math.inf,
    silent=None,
    du=0.0,
    dv=0.0,
    dyaw=0.0,
    hit_margin=0.0,
    grazing_cos=0.0,
    normal_gap=0.0,
    beam_clear=None,
):
    """Mark the cells of every beam of one scan in ``out``, in place.

    Parameters
    ----------
    out : (H, W) ndarray of int8, C-contiguous
        Filled with -1 by the caller; crossed cells become 0, hit cells 100 (hits win).
    ranges : (N,) ndarray of float64
        The scan's ranges in metres (REP 117 values).
    angle_min, angle_increment : float
        Beam ``i`` points at ``yaw_i + angle_min + i * angle_increment`` (radians).
    range_min, range_max : float
        The scan's limits in metres.
    limit : float
        Longest usable beam in metres, ``<= range_max``; longer returns are "no return".
    free_on_no_return : bool
        Whether a beam with no return clears the cells up to ``min(limit, no_return_limit)``.
    u0, v0 : float
        Sensor position at beam 0 in cell units (``(x - ox) / res``, ``(y - oy) / res``).
    yaw : float
        Sensor heading at beam 0 in the grid frame, radians.
    cells_per_metre : float
        ``1 / resolution``.
    no_return_limit : float
        How far (metres) a beam with no return clears.
    silent : (N,) ndarray of bool or None
        Beams that clear nothing when they have no return (sectors that never return).
    du, dv, dyaw : float
        Pose change per beam (cell units, radians): beam ``i`` starts at ``(u0 + i du, v0 + i dv)``
        with heading ``yaw + i dyaw`` (deskewing).
    hit_margin : float
        Cells whose centre lies within this many cells of a return of this scan are not marked
        free (0: off).
    grazing_cos : float
        A return whose beam meets the surface at an angle ``theta`` from its normal with
        ``cos(theta) < grazing_cos`` frees its beam only up to ``max(hit_margin, 1) /
        cos(theta)`` cells before the return (0: off).
    normal_gap : float
        Neighbouring returns farther than this many cells from a return do not take part in
        its normal.
    beam_clear : (N,) ndarray of float64 or None
        A further limit (metres) on how far each beam with no return clears (dropouts between
        returns); ``inf`` where there is none.
    """
    height, width = out.shape
    flat = out.reshape(height * width)
    n_beams = ranges.shape[0]
    # Pass 1: each beam's origin, end point and whether it is a return.
    su = np.empty(n_beams)
    sv = np.empty(n_beams)
    eu = np.empty(n_beams)
    ev = np.empty(n_beams)
    kind = np.zeros(n_beams, dtype=np.int8)  # 0 nothing, 1 free only, 2 return
    clear = min(limit, no_return_limit)
    for i in range(n_beams):
        r = ranges[i]
        if not (r >= range_min):  # NaN, -inf and returns closer than range_min: no information
            continue
        hit = True
        if r >= range_max or r > limit:  # +inf or out of range: no return within the limit
            if not free_on_no_return or clear <= 0.0:
                continue
            if silent is not None and silent[i]:
                continue
            r = clear
            if beam_clear is not None and beam_clear[i] < r:
                r = beam_clear[i]
                if r <= 0.0:
                    continue
            hit = False
        angle = (yaw + i * dyaw) + (angle_min + i * angle_increment)
        su[i] = u0 + i * du
        sv[i] = v0 + i * dv
        eu[i] = su[i] + r * math.cos(angle) * cells_per_metre
        ev[i] = sv[i] + r * math.sin(angle) * cells_per_metre
        kind[i] = 2 if hit else 1
    # Pass 2: sweep the free part of every beam, shortened for grazing returns.
    margin = max(hit_margin, 1.0)
    for i in range(n_beams):
        if kind[i] == 0:
            continue
        bu, bv = su[i], sv[i]
        du_i = eu[i] - bu
        dv_i = ev[i] - bv
        t_free = 1.0
        if kind[i] == 2 and grazing_cos > 0.0:
            # Tangent of the surface from the neighbouring returns within normal_gap.
            tu = 0.0
            tv = 0.0
            for j in (i - 1, i + 1):
                if 0 <= j < n_beams and kind[j] == 2:
                    gu = eu[j] - eu[i]
                    gv = ev[j] - ev[i]
                    if gu * gu + gv * gv <= normal_gap * normal_gap:
                        if j < i:
                            gu, gv = -gu, -gv
                        tu += gu
                        tv += gv
            t_norm = math.sqrt(tu * tu + tv * tv)
            length = math.sqrt(du_i * du_i + dv_i * dv_i)
            if t_norm > 0.0 and length > 0.0:
                # cos(angle from the normal) = |sin(angle between beam and tangent)|
                cos_incidence = abs(du_i * tv - dv_i * tu) / (length * t_norm)
                if cos_incidence < grazing_cos:
                    stop = margin / cos_incidence if cos_incidence > 0.0 else math.inf
                    t_free = 1.0 - stop / length if stop < length else 0.0
        if t_free <= 0.0:
            continue
        du_i *= t_free
        dv_i *= t_free
        start_inside = 0.0 <= bu < width and 0.0 <= bv < height
        # Liang–Barsky clip of the segment bu + t du, bv + t dv, t in [0, 1], to the grid box.
        t0 = 0.0
        t1 = 1.0
        if not start_inside or not (0.0 <= bu + du_i < width and 0.0 <= bv + dv_i < height):
            rejected = False
            for side in range(4):
                if side == 0:
                    p, q = -du_i, bu
                elif side == 1:
                    p, q = du_i, width - bu
                elif side == 2:
                    p, q = -dv_i, bv
                else:
                    p, q = dv_i, height - bv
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
            pu, pv = bu, bv
        else:
            pu, pv = bu + t0 * du_i, bv + t0 * dv_i
        qu, qv = bu + t1 * du_i, bv + t1 * dv_i
        if abs(du_i) >= abs(dv_i):
            _sweep(flat, pu, pv, qu, qv, width, height, 1, width)
        else:
            _sweep(flat, pv, pu, qv, qu, height, width, width, 1)
    # Pass 3: no free cell within hit_margin of a return; then the returns, which win.
    if hit_margin > 0.0:
        reach = int(math.ceil(hit_margin)) + 1
        limit2 = hit_margin * hit_margin
        for i in range(n_beams):
            if kind[i] != 2:
                continue
            cu = _floor_snapped(eu[i])
            cv = _floor_snapped(ev[i])
            for row in range(max(cv - reach, 0), min(cv + reach + 1, height)):
                dy = row + 0.5 - ev[i]
                for col in range(max(cu - reach, 0), min(cu + reach + 1, width)):
                    dx = col + 0.5 - eu[i]
                    if dx * dx + dy * dy <= limit2 and flat[row * width + col] == FREE:
                        flat[row * width + col] = UNKNOWN
    for i in range(n_beams):
        if kind[i] == 2:
            end_u = _floor_snapped(eu[i])
            end_v = _floor_snapped(ev[i])
            if 0 <= end_u < width and 0 <= end_v < height:
                flat[end_v * width + end_u] = OCCUPIED
