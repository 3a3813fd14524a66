"""Compiled kernels of :class:`evgrid.detector.DynamicGridDetector`: no checks, no I/O.

Private. The checked wrapper is :meth:`evgrid.detector.DynamicGridDetector.step` (through
:mod:`evgrid._fastpath`); the plain NumPy twin is :func:`evgrid.algorithm.algorithm1` and the
per-cell reference is ``tests/reference.py``. Grids arrive flattened: ``(N,)`` int8 for
categorical grids and states, ``(N, 2**n)`` float64 or float32 for masses, all C-contiguous.

Every kernel updates the cells ``lo:hi`` only and releases the GIL (``nogil=True``), so that
:mod:`evgrid._fastpath` runs it on blocks of grid rows in several threads at once. Cells are
independent, so the results are the same for any number of threads and any block size.

Two families:

* **The categorical fast path.** A cell's update is a pure function of its sensor categories and
  its previous state, tabulated once from the float path. Entries are packed
  ``state + 1 | dynamic << 4`` (``| invalid << 7`` in the in-memory table of
  :func:`categorical_n`); the kernels return whether some input value was invalid (the wrapper
  then raises).
* **Fused float kernels.** Algorithm 1 on mass arrays, one cell at a time in registers. They
  return the number of sensor cells that failed the mass checks (the wrapper then raises
  through :func:`evgrid.belief.validate_masses`).
"""

from __future__ import annotations

import numpy as np
from numba import literal_unroll, njit
from numba.extending import overload

#: Packed-entry layout of the categorical tables.
STATE_MASK = 0x0F
DYNAMIC_SHIFT = 4
INVALID_BIT = 0x80

#: Below this, ``1 - K`` counts as 0 (keep equal to ``evgrid.belief.TOTAL_CONFLICT_TOL``).
_TOTAL = 1e-12

# Prior modes of the float kernels.
PRIOR_VACUOUS = 0  # the first step (convention 7)
PRIOR_STATE = 1  # categorical decision: the previous state says it all (convention 4)
PRIOR_MASSES = 2  # graded decision: the stored posterior


def _like(value, x):
    """``value`` in the float type of ``x``: compiled code only (numba types a float literal as
    float64, and float64 with float32 as float64)."""
    raise NotImplementedError("compiled code only")


@overload(_like, inline="always")
def _like_overload(value, x):
    target = x

    def impl(value, x):
        return target(value)

    return impl


# --------------------------------------------------------------------------------------------
# The categorical fast path
# --------------------------------------------------------------------------------------------
#
# For one and two sensors the transition table is small ((n + 1) * 3**S entries), so each cell
# picks its entry with branch-free selects over the table held in registers, in uint8 lanes:
# LLVM vectorises the cell loop (32 cells per AVX2 register; see benchmarks/RESULTS.md for
# what the assembly shows). More sensors read the packed table in memory (``categorical_n``).


@njit(cache=True, inline="always")
def _code(v, ranges):
    # Category code of an OccupancyGrid value v (int8 viewed as uint8): 1 free, 2 occupied,
    # 0 unknown (-1 is 255); ranges = (free_lo, free_span, occupied_lo, occupied_span).
    free = np.uint8(v - ranges[0]) <= ranges[1]
    occupied = np.uint8(v - ranges[2]) <= ranges[3]
    return np.uint8(1) if free else (np.uint8(2) if occupied else np.uint8(0))


@njit(cache=True, inline="always")
def _invalid(v):
    # Outside -1..100: v + 1 (mod 256) outside 0..101.
    return np.uint8(v + np.uint8(1)) > np.uint8(101)


@njit(cache=True, inline="always")
def _pick3(t, c):
    return t[0] if c == 0 else (t[1] if c == 1 else t[2])


@njit(cache=True, inline="always")
def _pick9(t, c0, c1):
    r0 = t[0] if c1 == 0 else (t[1] if c1 == 1 else t[2])
    r1 = t[3] if c1 == 0 else (t[4] if c1 == 1 else t[5])
    r2 = t[6] if c1 == 0 else (t[7] if c1 == 1 else t[8])
    return r0 if c0 == 0 else (r1 if c0 == 1 else r2)


@njit(cache=True, nogil=True)
def categorical_1(x, prev, rows, ranges, state, dynamic, lo, hi):
    """One sensor, cells ``lo:hi``: the entry ``rows[prev + 1][code(x)]``.

    Parameters
    ----------
    x : (N,) uint8
        The sensor grid's int8 OccupancyGrid values, viewed as uint8.
    prev : (N,) uint8
        The previous state (int8 -1..n-1) viewed as uint8.
    rows : tuple of (n + 1) tuples of 3 uint8
        Packed entries ``state + 1 | dynamic << 4`` per previous state and category code.
    ranges : tuple of 4 uint8
        ``(free_lo, free_span, occupied_lo, occupied_span)``: value v is free when
        ``uint8(v - free_lo) <= free_span`` (an empty range has ``free_lo = 101``).
    state, dynamic : (N,) uint8
        Outputs: the new state (int8 viewed as uint8) and the dynamic flag (bool viewed as uint8).
    lo, hi : int
        The cells to update.

    Returns
    -------
    bool
        Some input value was outside -1..100.
    """
    xs, ps, out_state, out_dynamic = x[lo:hi], prev[lo:hi], state[lo:hi], dynamic[lo:hi]
    invalid = False
    for i in range(xs.size):
        v = xs[i]
        invalid = invalid | _invalid(v)
        c = _code(v, ranges)
        s = np.uint8(ps[i] + np.uint8(1))
        e = np.uint8(0)
        p = 0
        for row in literal_unroll(rows):
            e = _pick3(row, c) if s == p else e
            p += 1
        out_state[i] = (e & np.uint8(STATE_MASK)) - np.uint8(1)
        out_dynamic[i] = e >> np.uint8(DYNAMIC_SHIFT)
    return invalid


@njit(cache=True, nogil=True)
def categorical_2(x0, x1, prev, rows, ranges, state, dynamic, lo, hi):
    """Two sensors, cells ``lo:hi``: the entry ``rows[prev + 1][3 * code(x0) + code(x1)]``.

    ``rows`` holds (n + 1) tuples of 9 packed entries; see :func:`categorical_1` for the rest.
    """
    a0, a1, ps = x0[lo:hi], x1[lo:hi], prev[lo:hi]
    out_state, out_dynamic = state[lo:hi], dynamic[lo:hi]
    invalid = False
    for i in range(a0.size):
        v0, v1 = a0[i], a1[i]
        invalid = invalid | _invalid(v0) | _invalid(v1)
        c0, c1 = _code(v0, ranges), _code(v1, ranges)
        s = np.uint8(ps[i] + np.uint8(1))
        e = np.uint8(0)
        p = 0
        for row in literal_unroll(rows):
            e = _pick9(row, c0, c1) if s == p else e
            p += 1
        out_state[i] = (e & np.uint8(STATE_MASK)) - np.uint8(1)
        out_dynamic[i] = e >> np.uint8(DYNAMIC_SHIFT)
    return invalid


@njit(cache=True, nogil=True)
def categorical_n(sensors, prev, category_lut, table, state, dynamic, lo, hi):
    """Any number of sensors, cells ``lo:hi``: ``table[prev + 1, code_0, ..., code_{S-1}]``.

    Parameters
    ----------
    sensors : tuple of (N,) uint8
        The sensor grids' int8 values viewed as uint8.
    prev : (N,) uint8
    category_lut : (256,) uint8
        Value to category code: 0 unknown, 1 free, 2 occupied, 3 invalid.
    table : ((n + 1) * 4**S,) uint8
        Packed entries ``state + 1 | dynamic << 4 | invalid << 7`` in base 4; every entry
        with a code 3 has the invalid bit.
    state, dynamic : (N,) uint8
    lo, hi : int

    Returns
    -------
    bool
        Some input value was outside -1..100.
    """
    seen = np.uint8(0)
    for i in range(np.uint64(lo), np.uint64(hi)):
        index = np.uint32((prev[i] + np.uint8(1)) & np.uint8(0xFF))
        for s in sensors:
            index = (index << np.uint32(2)) | np.uint32(category_lut[s[i]])
        e = table[index]
        seen |= e
        state[i] = (e & np.uint8(STATE_MASK)) - np.uint8(1)
        dynamic[i] = (e >> np.uint8(DYNAMIC_SHIFT)) & np.uint8(1)
    return (seen & np.uint8(INVALID_BIT)) != 0


# --------------------------------------------------------------------------------------------
# Fused float kernels: the binary frame in closed form
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _conjunctive2(e1, f1, o1, u1, e2, f2, o2, u2):
    # The closed form of evgrid.belief._conjunctive_binary, in its operation order.
    c1 = f1 * (f2 + u2) + u1 * f2
    c2 = o1 * (o2 + u2) + u1 * o2
    c3 = u1 * u2
    c0 = e1 * (e2 + f2 + o2 + u2) + e2 * (f1 + o1 + u1) + f1 * o2 + o1 * f2
    return c0, c1, c2, c3


@njit(cache=True, inline="always")
def _pignistic2(e, f, o, u):
    # In the float type of the masses (float64, or float32 in binary_2).
    one, half_ = _like(1.0, e), _like(0.5, e)
    half = half_ * u
    denom = one - e
    empty = denom <= _like(_TOTAL, e)
    inverse = one / (one if empty else denom)
    bf, bo = (f + half) * inverse, (o + half) * inverse
    return (half_ if empty else bf), (half_ if empty else bo)


@njit(cache=True, inline="always")
def _difbetp2(e1, f1, o1, u1, e2, f2, o2, u2):
    pf1, po1 = _pignistic2(e1, f1, o1, u1)
    pf2, po2 = _pignistic2(e2, f2, o2, u2)
    return _like(0.5, e1) * (abs(pf1 - pf2) + abs(po1 - po2))


@njit(cache=True, inline="always")
def _mass_bad(m, atol, k_size):
    # validate_masses' tests on one cell: finite, >= -atol, sums to 1 within atol (NaN fails).
    total = 0.0
    bad = False
    for k in range(k_size):
        v = m[k]
        if not v >= -atol:
            bad = True
        total += v
    if not abs(total - 1.0) <= atol:
        bad = True
    return bad


@njit(cache=True, inline="always")
def _normalise2(c0, c1, c2, c3):
    # Branch-free (selects), so that the cell loop has no unpredictable jumps; in the float
    # type of the masses.
    zero, one = _like(0.0, c0), _like(1.0, c0)
    denom = one - c0
    total = denom <= _like(_TOTAL, c0)
    inverse = one / (one if total else denom)  # one division, as evgrid.algorithm.normalise
    a1, a2, a3 = c1 * inverse, c2 * inverse, c3 * inverse
    return zero, (zero if total else a1), (zero if total else a2), (one if total else a3)


@njit(cache=True, nogil=True)
def binary_step(sensors, prior_masses, prior_state, prior_mode, const, state, dynamic, posterior,
                write_posterior, lo, hi):
    """Algorithm 1 on binary-frame masses of any number of sensors, cells ``lo:hi``, fused.

    Eqs. (6)-(11) in one pass, no temporaries, in :func:`evgrid.algorithm.algorithm1`'s
    operation order (bit for bit). The frame kernel compiled for n = 2 does the same work 2.2x
    slower (benchmarks/RESULTS.md), so this closed form stays.

    Parameters
    ----------
    sensors : tuple of (N, 4) float64 or float32
        Discounted sensor masses (eq. 5).
    prior_masses : (N, 4) float64
        The stored posterior (``prior_mode == PRIOR_MASSES``); otherwise unused.
    prior_state : (N,) int8
        The previous state (``prior_mode == PRIOR_STATE``); otherwise unused.
    prior_mode : int
        PRIOR_VACUOUS, PRIOR_STATE or PRIOR_MASSES.
    const : evgrid._fastpath.KernelConstants
        The thresholds with the tolerance folded in (``const.eps0``, ``const.eta1``, ...),
        ``const.liu`` (step 3's reading), ``const.observed`` (``coverage="observed"``) and
        ``const.atol`` (the mass checks' tolerance).
    state : (N,) int8
    dynamic : (N,) bool
    posterior : (N, 4) float64
        Written when ``write_posterior``: the masses after step 3 (graded decision).
    write_posterior : bool
    lo, hi : int
        The cells to update.

    Returns
    -------
    int
        Number of sensor cells that fail the mass checks.
    """
    n_sensors = len(sensors)
    alpha_pred, atol = const.alpha_pred, const.atol
    keep_pred = 1.0 - alpha_pred
    n_bad = 0
    for i in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no negative-index test
        # Step 1: perception, eqs. (6)-(7) (convention 8 for S sensors).
        m = sensors[0]
        e, f = np.float64(m[i, 0]), np.float64(m[i, 1])  # float32 masses: computed in float64
        o, u = np.float64(m[i, 2]), np.float64(m[i, 3])
        n_bad += _mass_bad(m[i], atol, 4)
        for s in range(1, n_sensors):
            q = sensors[s]
            n_bad += _mass_bad(q[i], atol, 4)
            e, f, o, u = _conjunctive2(e, f, o, u, np.float64(q[i, 0]), np.float64(q[i, 1]),
                                       np.float64(q[i, 2]), np.float64(q[i, 3]))
        k_perc = e if n_sensors > 1 else 0.0
        pe, pf, po, pu = _normalise2(e, f, o, u)
        dif_perc = 0.0
        for s in range(n_sensors):
            a = sensors[s]
            for t in range(s + 1, n_sensors):
                b = sensors[t]
                if const.observed and not (a[i, 3] < const.observe_below
                                           and b[i, 3] < const.observe_below):
                    continue
                d = _difbetp2(np.float64(a[i, 0]), np.float64(a[i, 1]), np.float64(a[i, 2]),
                              np.float64(a[i, 3]), np.float64(b[i, 0]), np.float64(b[i, 1]),
                              np.float64(b[i, 2]), np.float64(b[i, 3]))
                if d > dif_perc:
                    dif_perc = d
        # Step 2: prediction, eq. (8); temporal fusion, eq. (9); pair, eq. (10).
        if prior_mode == PRIOR_MASSES:
            r0, r1, r2, r3 = (prior_masses[i, 0], prior_masses[i, 1], prior_masses[i, 2],
                              prior_masses[i, 3])
        else:
            r0, r1, r2, r3 = 0.0, 0.0, 0.0, 1.0
            if prior_mode == PRIOR_STATE:
                if prior_state[i] == 0:
                    r1, r3 = 1.0, 0.0
                elif prior_state[i] == 1:
                    r2, r3 = 1.0, 0.0
        de, df, do, du = r0 * keep_pred, r1 * keep_pred, r2 * keep_pred, r3 * keep_pred + alpha_pred
        t0, t1, t2, t3 = _conjunctive2(pe, pf, po, pu, de, df, do, du)
        dif_apost = _difbetp2(pe, pf, po, pu, de, df, do, du)
        # Step 3.
        if const.liu:
            keep = not (t0 > const.eps0 and dif_apost > const.eps1)
        else:
            keep = t0 < const.eps0 and dif_apost < const.eps1
        if keep:
            g0, g1, g2, g3 = _normalise2(t0, t1, t2, t3)
        elif k_perc <= const.eta0 and dif_perc <= const.eta1:
            g0, g1, g2, g3 = pe, pf, po, pu
        else:
            g0, g1, g2, g3 = 0.0, 0.0, 0.0, 1.0
        # Step 4: decide; eq. (11) against delta.
        if g1 > const.half_tol:
            cell = 0
        elif g2 > const.half_tol:
            cell = 1
        else:
            cell = -1
        state[i] = cell
        dynamic[i] = (cell >= 0 and k_perc - t0 <= const.delta0
                      and dif_perc - dif_apost <= const.delta1)
        if write_posterior:
            posterior[i, 0] = g0
            posterior[i, 1] = g1
            posterior[i, 2] = g2
            posterior[i, 3] = g3
    return n_bad


# Unsigned offsets of a cell's masses in a flattened (N * 4,) array: with unsigned indices numba
# emits no negative-index test, and LLVM can bound the accesses for its run-time alias checks
# (a signed or Python-int offset defeats both: the loop then stays scalar).
_U1, _U2, _U3, _U4 = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)


@njit(cache=True, nogil=True, error_model="numpy")
def binary_2(m0, m1, prior_masses, prior_state, prior_mode, const, state, dynamic, posterior,
             write_posterior, lo, hi):
    """:func:`binary_step` for exactly two sensors ``m0``, ``m1``, cells ``lo:hi``, vectorised.

    One loop per prior mode (and posterior write), each with that choice a constant, so that the
    cell body has no branch: selects only, no inner loop, and ``error_model="numpy"`` (no
    zero-division test). LLVM then vectorises the loop over cells (4 cells per 256-bit
    register in float64, 8 in float32; see benchmarks/RESULTS.md for what the assembly shows).
    In the operation order of :func:`evgrid.algorithm.algorithm1`, whose masses it reproduces
    bit for bit in float64; no fast-math. It computes in the float type of ``const``: float64,
    or float32 with the float32 constants of :func:`evgrid._fastpath.float32_constants`.

    Parameters
    ----------
    m0, m1 : (N * 4,) float64 or float32
        Discounted sensor masses (eq. 5), cell after cell (the (N, 4) arrays flattened).
    prior_masses : (N * 4,) float64 or float32
        The stored posterior, flattened (``prior_mode == PRIOR_MASSES``); otherwise unused.
    prior_state, prior_mode, const, state, dynamic, write_posterior, lo, hi
        As :func:`binary_step`.
    posterior : (N * 4,) float64 or float32
        Written when ``write_posterior``: the masses after step 3 (graded decision), flattened.

    Returns
    -------
    int
        1 when some sensor cell fails the mass checks, else 0 (an OR over the cells: a count
        would take an int64 lane per cell and cap float32 at 4 cells per vector).
    """
    if write_posterior:
        if prior_mode == PRIOR_MASSES:
            return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_MASSES, const, state,
                                   dynamic, posterior, True, lo, hi)
        if prior_mode == PRIOR_STATE:
            return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_STATE, const, state,
                                   dynamic, posterior, True, lo, hi)
        return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_VACUOUS, const, state,
                               dynamic, posterior, True, lo, hi)
    if prior_mode == PRIOR_MASSES:
        return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_MASSES, const, state,
                               dynamic, posterior, False, lo, hi)
    if prior_mode == PRIOR_STATE:
        return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_STATE, const, state,
                               dynamic, posterior, False, lo, hi)
    return _binary_2_cells(m0, m1, prior_masses, prior_state, PRIOR_VACUOUS, const, state,
                           dynamic, posterior, False, lo, hi)


@njit(cache=True, inline="always", error_model="numpy")
def _binary_2_cells(m0, m1, prior_masses, prior_state, prior_mode, const, state, dynamic,
                    posterior, write_posterior, lo, hi):
    # binary_2's loop; inlined at each of its call sites, where prior_mode and write_posterior
    # are constants that LLVM folds away.
    # Arithmetic in the constants' float type (float32 masses come with float32 constants),
    # the mass checks included: a float32 sum of 4 float32 masses is within 2.4e-7 of 1 where
    # the float64 sum is (a cell it flags wrongly is only re-checked by validate_masses).
    alpha_pred, atol = const.alpha_pred, _like(const.atol, const.alpha_pred)
    zero, one = _like(0.0, alpha_pred), _like(1.0, alpha_pred)
    keep_pred = one - alpha_pred
    bad = False  # an OR, not a count (see the docstring)
    for i in range(np.uint64(lo), np.uint64(hi)):
        j = _U4 * i
        e1, f1, o1, u1 = m0[j], m0[j + _U1], m0[j + _U2], m0[j + _U3]
        e2, f2, o2, u2 = m1[j], m1[j + _U1], m1[j + _U2], m1[j + _U3]
        ok = ((e1 >= -atol) & (f1 >= -atol) & (o1 >= -atol) & (u1 >= -atol)
              & (abs(((e1 + f1) + o1) + u1 - one) <= atol)
              & (e2 >= -atol) & (f2 >= -atol) & (o2 >= -atol) & (u2 >= -atol)
              & (abs(((e2 + f2) + o2) + u2 - one) <= atol))
        bad = bad | (not ok)
        # Step 1: perception, eqs. (6)-(7).
        k_perc, f, o, u = _conjunctive2(e1, f1, o1, u1, e2, f2, o2, u2)
        pe, pf, po, pu = _normalise2(k_perc, f, o, u)
        dif_perc = _difbetp2(e1, f1, o1, u1, e2, f2, o2, u2)
        # coverage="observed": only where both sensors observe the cell.
        seen = (u1 < const.observe_below) & (u2 < const.observe_below)
        dif_perc = dif_perc if (seen | (not const.observed)) else zero
        dif_perc = dif_perc if dif_perc > zero else zero  # np.maximum(0, d)
        # Step 2: prediction, eq. (8); temporal fusion, eq. (9); pair, eq. (10).
        if prior_mode == PRIOR_MASSES:
            r0, r1 = prior_masses[j], prior_masses[j + _U1]
            r2, r3 = prior_masses[j + _U2], prior_masses[j + _U3]
        elif prior_mode == PRIOR_STATE:
            previous = prior_state[i]
            r0 = zero
            r1 = one if previous == 0 else zero
            r2 = one if previous == 1 else zero
            r3 = one if previous < 0 else zero
        else:
            r0, r1, r2, r3 = zero, zero, zero, one
        de, df, do, du = r0 * keep_pred, r1 * keep_pred, r2 * keep_pred, r3 * keep_pred + alpha_pred
        t0, t1, t2, t3 = _conjunctive2(pe, pf, po, pu, de, df, do, du)
        dif_apost = _difbetp2(pe, pf, po, pu, de, df, do, du)
        # Step 3 (both readings computed, one selected: no branch).
        paper = (t0 < const.eps0) & (dif_apost < const.eps1)
        liu = ~((t0 > const.eps0) & (dif_apost > const.eps1))
        keep = liu if const.liu else paper
        agree = (k_perc <= const.eta0) & (dif_perc <= const.eta1)
        a0, a1, a2, a3 = _normalise2(t0, t1, t2, t3)
        g1 = a1 if keep else (pf if agree else zero)
        g2 = a2 if keep else (po if agree else zero)
        g3 = a3 if keep else (pu if agree else one)
        # Step 4: decide; eq. (11) against delta.
        free = g1 > const.half_tol
        occupied = g2 > const.half_tol
        state[i] = np.int8(0) if free else (np.int8(1) if occupied else np.int8(-1))
        dynamic[i] = ((free | occupied) & (k_perc - t0 <= const.delta0)
                      & (dif_perc - dif_apost <= const.delta1))
        if write_posterior:
            posterior[j] = 0.0
            posterior[j + _U1] = g1
            posterior[j + _U2] = g2
            posterior[j + _U3] = g3
    return np.int64(bad)


# --------------------------------------------------------------------------------------------
# Fused float kernels: frames of n elements, through commonalities
# --------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _zeta(q, n):
    # Superset sums in place, in evgrid.belief._commonality's order. Each pass visits the
    # subsets without bit i by inserting a 0 bit into j: no test, no branch.
    half = 1 << (n - 1)
    for bit_i in range(n):
        bit = 1 << bit_i
        low = bit - 1
        for j in range(half):
            k = ((j & ~low) << 1) | (j & low)
            q[k] += q[k | bit]


@njit(cache=True, inline="always")
def _moebius(q, n):
    half = 1 << (n - 1)
    for bit_i in range(n):
        bit = 1 << bit_i
        low = bit - 1
        for j in range(half):
            k = ((j & ~low) << 1) | (j & low)
            q[k] -= q[k | bit]


@njit(cache=True, inline="always")
def _normalise_n(conj, out, size):
    denom = 1.0 - conj[0]
    if denom <= _TOTAL:
        for k in range(size):
            out[k] = 0.0
        out[size - 1] = 1.0
        return
    out[0] = 0.0
    inverse = 1.0 / denom
    for k in range(1, size):
        out[k] = conj[k] * inverse


@njit(cache=True, inline="always")
def _pignistic_n(m, weight, share, bet, n):
    # BetP(x) = sum over A containing x of m(A) / |A|, then / (1 - m(empty)), eq. (3); the
    # subsets containing x are enumerated by inserting a 1 bit into j, in increasing order.
    size = 1 << n
    for a in range(size):
        share[a] = m[a] * weight[a]
    half = 1 << (n - 1)
    for x in range(n):
        bit = 1 << x
        low = bit - 1
        total = 0.0
        for j in range(half):
            total += share[((j & ~low) << 1) | bit | (j & low)]
        bet[x] = total
    denom = 1.0 - m[0]
    if denom <= _TOTAL:
        for x in range(n):
            bet[x] = 1.0 / n
    elif denom != 1.0:
        inverse = 1.0 / denom
        for x in range(n):
            bet[x] = bet[x] * inverse


@njit(cache=True, inline="always")
def _difbetp_n(m1, m2, weight, share, bet1, bet2, n):
    # Half the L1 distance between the pignistic vectors (READING.md convention 6).
    _pignistic_n(m1, weight, share, bet1, n)
    _pignistic_n(m2, weight, share, bet2, n)
    total = 0.0
    for x in range(n):
        total += abs(bet1[x] - bet2[x])
    return 0.5 * total


@njit(cache=True, inline="always")
def _numpy_sum(values, length):
    # np.add.reduce's order on a contiguous run: sequential below 8, else 8-way pairwise.
    if length < 8:
        total = 0.0
        for k in range(length):
            total += values[k]
        return total
    r0, r1, r2, r3 = values[0], values[1], values[2], values[3]
    r4, r5, r6, r7 = values[4], values[5], values[6], values[7]
    k = 8
    while k < length - length % 8:
        r0 += values[k]
        r1 += values[k + 1]
        r2 += values[k + 2]
        r3 += values[k + 3]
        r4 += values[k + 4]
        r5 += values[k + 5]
        r6 += values[k + 6]
        r7 += values[k + 7]
        k += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while k < length:
        total += values[k]
        k += 1
    return total


@njit(cache=True, inline="always")
def _coarsen(m, coarse_target, gather, out):
    # evgrid.algorithm.coarsen on one cell: masses on {free, obstacle} in the binary layout.
    size = m.size
    out[0] = m[0]
    for b in range(1, 4):
        length = 0
        for k in range(1, size):
            if coarse_target[k] == b:
                gather[length] = m[k]
                length += 1
        out[b] = _numpy_sum(gather, length)


@njit(cache=True, nogil=True)
def frame(sensors, prior_masses, prior_state, prior_mode, elements, weight, coarse, coarse_target,
          const, state, dynamic, posterior, write_posterior, lo, hi):
    """Algorithm 1 on masses of an n-element frame, cells ``lo:hi``, fused, per-cell scratch.

    Two sensors with ``agreement="paper"`` and ``n`` in :data:`evgrid._kernels.frames.SIZES`
    take the kernel written out for that ``n`` instead (:func:`evgrid._kernels.frames.frame_kernel`:
    the same operations, vectorised over cells); this one serves the rest.

    Compiled once per frame size ``n``, and cached on disk: ``elements`` is a tuple of ``n``
    zeros, whose length is part of its type, so ``n`` is a compile-time constant and the loops
    over the 2**n subsets have known trip counts (``numba.literally`` would do the same but
    re-enter the compiler on every call from Python). Combination goes
    through commonality products (O(n 2**n) per cell), DifBetP through the pignistic vectors.
    Arguments as :func:`binary_2`, with sensor masses ``(N, 2**n)`` in a tuple (any number of
    sensors), plus ``elements`` (the frame size, as above), ``weight`` ``(2**n,)``: ``1 / |A|``
    per subset (0 for the empty set), and ``coarse``: measure the perception pair on the coarsening
    ``{free, obstacle}`` (``agreement="coarse"``), whose binary-layout index per subset is
    ``coarse_target`` ``(2**n,)``.

    Returns
    -------
    int
        Number of sensor cells that fail the mass checks.
    """
    n = len(elements)
    size = 1 << n
    n_sensors = len(sensors)
    alpha_pred, atol = const.alpha_pred, const.atol
    keep_pred = 1.0 - alpha_pred
    conj = np.empty(size)
    other = np.empty(size)
    perc = np.empty(size)
    pred = np.empty(size)
    fused = np.empty(size)
    bet1 = np.empty(n)
    bet2 = np.empty(n)
    gather = np.empty(size)
    share = np.empty(size)
    coarse_masses = np.empty((n_sensors, 4))
    n_bad = 0
    for i in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no negative-index test per access
        # Step 1: perception.
        first = sensors[0]
        n_bad += _mass_bad(first[i], atol, size)
        for k in range(size):
            conj[k] = first[i, k]
        for s in range(1, n_sensors):
            m = sensors[s]
            n_bad += _mass_bad(m[i], atol, size)
            for k in range(size):
                other[k] = m[i, k]
            _zeta(conj, n)
            _zeta(other, n)
            for k in range(size):
                conj[k] *= other[k]
            _moebius(conj, n)
        k_perc = conj[0] if n_sensors > 1 else 0.0
        _normalise_n(conj, perc, size)
        dif_perc = 0.0
        if coarse:
            for s in range(n_sensors):
                _coarsen(sensors[s][i], coarse_target, gather, coarse_masses[s])
            e, f = coarse_masses[0, 0], coarse_masses[0, 1]
            o, u = coarse_masses[0, 2], coarse_masses[0, 3]
            for s in range(1, n_sensors):
                c = coarse_masses[s]
                e, f, o, u = _conjunctive2(e, f, o, u, c[0], c[1], c[2], c[3])
            k_perc = e if n_sensors > 1 else 0.0
            for s in range(n_sensors):
                a = coarse_masses[s]
                for t in range(s + 1, n_sensors):
                    b = coarse_masses[t]
                    if const.observed and not (a[3] < const.observe_below
                                               and b[3] < const.observe_below):
                        continue
                    d = _difbetp2(a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3])
                    if d > dif_perc:
                        dif_perc = d
        else:
            for s in range(n_sensors):
                for t in range(s + 1, n_sensors):
                    if const.observed and not (sensors[s][i, size - 1] < const.observe_below
                                           and sensors[t][i, size - 1] < const.observe_below):
                        continue
                    d = _difbetp_n(sensors[s][i], sensors[t][i], weight, share, bet1, bet2, n)
                    if d > dif_perc:
                        dif_perc = d
        # Step 2: prediction and temporal fusion.
        if prior_mode == PRIOR_MASSES:
            for k in range(size):
                pred[k] = prior_masses[i, k] * keep_pred
        else:
            for k in range(size):
                pred[k] = 0.0
            if prior_mode == PRIOR_STATE and prior_state[i] >= 0:
                pred[1 << prior_state[i]] = keep_pred
            else:
                pred[size - 1] = keep_pred
        pred[size - 1] += alpha_pred
        dif_apost = _difbetp_n(perc, pred, weight, share, bet1, bet2, n)
        for k in range(size):
            conj[k] = perc[k]
            other[k] = pred[k]
        _zeta(conj, n)
        _zeta(other, n)
        for k in range(size):
            conj[k] *= other[k]
        _moebius(conj, n)
        t0 = conj[0]
        # Step 3.
        if const.liu:
            keep = not (t0 > const.eps0 and dif_apost > const.eps1)
        else:
            keep = t0 < const.eps0 and dif_apost < const.eps1
        if keep:
            _normalise_n(conj, fused, size)
        elif k_perc <= const.eta0 and dif_perc <= const.eta1:
            for k in range(size):
                fused[k] = perc[k]
        else:
            for k in range(size):
                fused[k] = 0.0
            fused[size - 1] = 1.0
        # Step 4.
        cell = -1
        for x in range(n):
            if fused[1 << x] > const.half_tol:
                cell = x
                break
        state[i] = cell
        dynamic[i] = (cell >= 0 and k_perc - t0 <= const.delta0
                      and dif_perc - dif_apost <= const.delta1)
        if write_posterior:
            for k in range(size):
                posterior[i, k] = fused[k]
    return n_bad
