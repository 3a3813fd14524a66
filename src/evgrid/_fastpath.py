"""The detector's compiled fast paths: tables, kernel constants, output pool, module caches.

Private. :class:`evgrid.detector.DynamicGridDetector` checks its inputs and calls the functions
here, which lay the arrays out for :mod:`evgrid._kernels.detector` and run the kernels:

* :func:`apply_table`: the categorical fast path (OccupancyGrid inputs, categorical decision),
  one look-up per cell in the transition table that :func:`packed_tables` lays out;
* :func:`fused_float_step`: Algorithm 1 on float masses in one compiled pass per cell.

The kernels' thresholds travel as one :class:`KernelConstants` record, formed by
:func:`kernel_constants` exactly as :func:`evgrid.algorithm.algorithm1` forms them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numba
import numpy as np

from evgrid._kernels import detector as _kernels
from evgrid._kernels import frames as _frames
from evgrid.sensors.occupancy import categorise_occupancy
from evgrid.thresholds import Thresholds

#: Category codes of OccupancyGrid values: 0 unknown, 1 free, 2 occupied, 3 invalid.
INVALID = 3
MASS_ATOL = 1e-6  # validate_masses' default tolerance
CODE_VALUE = np.array([-1, 0, 100], dtype=np.int8)  # category code -> OccupancyGrid value
_VALUE_CODE = np.full(256, INVALID, dtype=np.uint8)  # -1/0/100 (as uint8) -> category code
_VALUE_CODE[CODE_VALUE.view(np.uint8)] = (0, 1, 2)


#: A kernel constant: a Python float (float64 kernels) or np.float32 (float32 kernels).
Real = float | np.float32


class KernelConstants(NamedTuple):
    """Every scalar a fused float kernel reads, with the tolerance folded in.

    A numba-friendly record (a heterogeneous named tuple): the kernels read it by field name.
    """

    #: Discount rate of the prediction, eq. (8).
    alpha_pred: Real
    #: ``epsilon - tol`` (paper) or ``epsilon + tol`` (Liu): step 3's test.
    eps0: Real
    eps1: Real
    #: ``eta + tol``: the sensors agree.
    eta0: Real
    eta1: Real
    #: ``delta + tol``: eq. (11)'s test.
    delta0: Real
    delta1: Real
    #: ``0.5 + tol``: the decision level of step 4.
    half_tol: Real
    #: Step 3's reading (convention 3): Liu's "in conflict".
    liu: bool
    #: ``coverage="observed"``: DifBetP_perc only over pairs of sensors that both observe a cell.
    observed: bool
    #: ``1 - tol``: a sensor observes a cell where its ``m(Omega)`` is below this.
    observe_below: Real
    #: Tolerance of the mass checks (validate_masses').
    atol: float


def kernel_constants(
    thresholds: Thresholds, *, alpha_pred: float, temporal_conflict: str, tolerance: float,
    coverage: str,
) -> KernelConstants:
    """The thresholds with the tolerance folded in, exactly as :func:`algorithm1` forms them."""
    t, tol = thresholds, tolerance
    liu = temporal_conflict == "liu"
    eps = (
        (t.epsilon[0] + tol, t.epsilon[1] + tol) if liu
        else (t.epsilon[0] - tol, t.epsilon[1] - tol)
    )
    return KernelConstants(
        alpha_pred=float(alpha_pred), eps0=eps[0], eps1=eps[1], eta0=t.eta[0] + tol,
        eta1=t.eta[1] + tol, delta0=t.delta[0] + tol, delta1=t.delta[1] + tol, half_tol=0.5 + tol,
        liu=liu, observed=coverage == "observed", observe_below=1.0 - tol, atol=MASS_ATOL,
    )


#: The least slack of a threshold comparison computed in float32: about 8 units of float32's
#: rounding at 1 (2**-23 = 1.2e-7), a few times what a binary step's arithmetic can lose.
FLOAT32_SLACK = 1e-6


def float32_constants(constants: KernelConstants) -> KernelConstants:
    """``constants`` for a kernel computing in float32: float32 values, every threshold's slack
    widened by :data:`FLOAT32_SLACK`, so that float32 rounding of an exact value never flips a
    decision (the tolerance does the same for float64). The mass checks' ``atol`` is kept."""
    c, slack = constants, FLOAT32_SLACK
    sign = 1.0 if c.liu else -1.0  # Liu: eps + tol; the paper: eps - tol
    f = np.float32
    return KernelConstants(
        alpha_pred=f(c.alpha_pred), eps0=f(c.eps0 + sign * slack), eps1=f(c.eps1 + sign * slack),
        eta0=f(c.eta0 + slack), eta1=f(c.eta1 + slack), delta0=f(c.delta0 + slack),
        delta1=f(c.delta1 + slack), half_tol=f(c.half_tol + slack), liu=c.liu,
        observed=c.observed, observe_below=f(c.observe_below - slack), atol=c.atol,
    )


class OutputPool:
    """Output arrays of earlier steps, handed out again once nothing else references them.

    A steady loop (``res = det.step(...)``) drops each result after the next step; reusing its
    arrays saves the kernel from page-faulting fresh memory every step (at 4096**2 that is a
    quarter of the categorical step's time). An array is reused only when the pool holds the
    last reference to it, so a result a caller keeps, or any view of it, never changes.
    """

    def __init__(self, per_kind: int = 3) -> None:
        self.per_kind = per_kind
        self._arrays: list[np.ndarray] = []

    def take(self, shape: tuple[int, ...], dtype) -> np.ndarray:
        """An uninitialised array of ``shape`` and ``dtype``, reused when one is free."""
        dtype = np.dtype(dtype)
        same = [i for i, a in enumerate(self._arrays) if a.shape == shape and a.dtype == dtype]
        for i in same:
            # Free when the only references are the pool's list and getrefcount's argument.
            if sys.getrefcount(self._arrays[i]) <= 2:
                array = self._arrays.pop(i)
                self._arrays.append(array)
                return array
        if len(same) >= self.per_kind:
            del self._arrays[same[0]]  # all in use: forget the oldest, the caller keeps it
        array = np.empty(shape, dtype)
        self._arrays.append(array)
        return array

    def clear(self) -> None:
        self._arrays.clear()


# --------------------------------------------------------------------------------------------
# The categorical fast path
# --------------------------------------------------------------------------------------------


def category_lut(*, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """(256,) uint8: an int8 OccupancyGrid value (viewed as uint8) to its category code.

    0 unknown, 1 free, 2 occupied (values 1..99 by map_server's thresholds), 3 invalid.
    """
    lut = np.full(256, INVALID, dtype=np.uint8)
    values = np.arange(-1, 101)
    categories = categorise_occupancy(
        values, occupied_thresh=occupied_thresh, free_thresh=free_thresh
    )
    lut[values.astype(np.int8).view(np.uint8)] = (
        _VALUE_CODE[categories.astype(np.int8).view(np.uint8)]
    )
    lut.setflags(write=False)
    return lut


class CategoricalTables(NamedTuple):
    """The transition table laid out for the categorical kernels."""

    #: ((n + 1) * 4**S,) uint8: indexed by category codes in base 4, code 3 flagged invalid.
    general: np.ndarray
    #: For one and two sensors: (n + 1) tuples of 3**S packed entries, selected in registers;
    #: None for more sensors, or for thresholds whose categories are not value ranges.
    rows: tuple | None
    #: (free_lo, free_span, occupied_lo, occupied_span) uint8: the value ranges of the codes.
    ranges: tuple | None


def packed_tables(
    state_table: np.ndarray, dynamic_table: np.ndarray, lut: np.ndarray
) -> CategoricalTables:
    """The transition table in the kernels' packed layout (see :mod:`evgrid._kernels.detector`).

    Parameters
    ----------
    state_table, dynamic_table : (n + 1, 3, ..., 3) ndarray of int8 and bool
        As :meth:`~evgrid.detector.DynamicGridDetector.transition_table` returns them.
    lut : (256,) uint8
        :func:`category_lut`.

    Returns
    -------
    CategoricalTables
    """
    n_sensors = state_table.ndim - 1
    packed = (
        (state_table + 1).astype(np.uint8)
        | (dynamic_table.astype(np.uint8) << _kernels.DYNAMIC_SHIFT)
    )
    general: np.ndarray = np.full(
        state_table.shape[:1] + (4,) * n_sensors, _kernels.INVALID_BIT, np.uint8
    )
    general[(slice(None),) + (slice(0, 3),) * n_sensors] = packed
    general = np.ascontiguousarray(general).ravel()
    ranges = _code_ranges(lut)
    if n_sensors > 2 or ranges is None:
        return CategoricalTables(general, None, None)
    rows = tuple(tuple(np.uint8(v) for v in row.ravel()) for row in packed)
    return CategoricalTables(general, rows, ranges)


def _code_ranges(lut: np.ndarray) -> tuple | None:
    """The value ranges of the free and occupied codes, or None when they are not ranges."""
    values = np.arange(256, dtype=np.uint8)
    spans = []
    for code in (1, 2):
        members = np.flatnonzero(lut == code)
        if members.size == 0:
            spans += [np.uint8(101), np.uint8(0)]  # 101 is invalid anyway: an empty range
            continue
        low, high = int(members.min()), int(members.max())
        if members.size != high - low + 1:
            return None
        spans += [np.uint8(low), np.uint8(high - low)]
    free = (values - spans[0]).astype(np.uint8) <= spans[1]
    occupied = (values - spans[2]).astype(np.uint8) <= spans[3]
    rebuilt = np.where(free, 1, np.where(occupied, 2, 0))
    valid = lut != INVALID
    if not (rebuilt[valid] == lut[valid]).all():
        return None
    return tuple(spans)


def threads_in_use(threads: int | None) -> int:
    """The number of threads the kernels run on: ``threads``, or numba's thread count
    (``NUMBA_NUM_THREADS``, by default the machine's cores) when None; capped at numba's."""
    # numba.config creates its settings at import time, so they are not in numba's types
    available = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    return available if threads is None else max(1, min(int(threads), available))


#: The fewest cells worth spreading over threads (below, one call on the calling thread).
_PARALLEL_MIN_CELLS = {"categorical": 1 << 17, "binary": 1 << 13, "frame": 1 << 11}
#: Row blocks per thread: a few, so that a thread slowed by other load is caught up by the rest.
_BLOCKS_PER_THREAD = 4
_EXECUTORS: dict[int, ThreadPoolExecutor] = {}


def _executor(threads: int) -> ThreadPoolExecutor:
    pool = _EXECUTORS.get(threads)
    if pool is None:
        pool = _EXECUTORS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="evgrid-kernel")
    return pool


def _run(kind: str, kernel, args: tuple, shape: tuple[int, int], threads: int) -> list:
    """``kernel(*args, lo, hi)`` over blocks of grid rows on ``threads`` threads.

    The kernels release the GIL, so the blocks run at once. Returns each block's result.
    """
    rows, width = shape
    cells = rows * width
    if threads <= 1 or cells < _PARALLEL_MIN_CELLS[kind] or rows < 2:
        return [kernel(*args, 0, cells)]
    per_block = -(-rows // (threads * _BLOCKS_PER_THREAD))
    bounds = [(r * width, min(rows, r + per_block) * width) for r in range(0, rows, per_block)]
    return list(_executor(threads).map(lambda b: kernel(*args, *b), bounds))


def apply_table(
    tables: CategoricalTables, lut: np.ndarray, prev: np.ndarray, grids: Sequence[np.ndarray],
    pool: OutputPool, threads: int = 1,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Look every cell's case up in the transition table, in one compiled pass.

    Parameters
    ----------
    tables : CategoricalTables
        :func:`packed_tables`.
    lut : (256,) uint8
    prev : (H, W) ndarray of int8
        The previous state.
    grids : sequence of (H, W) ndarray of int8
        OccupancyGrid values, one grid per sensor.
    pool : OutputPool
    threads : int

    Returns
    -------
    state : (H, W) int8
    dynamic : (H, W) bool
    invalid : bool
        Some input value was outside -1..100 (the outputs are then meaningless).
    """
    shape = prev.shape
    state = pool.take(shape, np.int8)
    dynamic = pool.take(shape, np.bool_)
    flat = [np.ascontiguousarray(g).reshape(-1).view(np.uint8) for g in grids]
    prev_flat = np.ascontiguousarray(prev).reshape(-1).view(np.uint8)
    outputs = (state.reshape(-1).view(np.uint8), dynamic.reshape(-1).view(np.uint8))
    kernel: Any  # numba dispatchers with different signatures
    args: tuple[Any, ...]
    if tables.rows is not None and len(flat) == 2:
        kernel = _kernels.categorical_2
        args = (flat[0], flat[1], prev_flat, tables.rows, tables.ranges, *outputs)
    elif tables.rows is not None:
        kernel = _kernels.categorical_1
        args = (flat[0], prev_flat, tables.rows, tables.ranges, *outputs)
    else:
        kernel = _kernels.categorical_n
        args = (tuple(flat), prev_flat, lut, tables.general, *outputs)
    invalid = any(_run("categorical", kernel, args, shape, threads))
    return state, dynamic, invalid


# --------------------------------------------------------------------------------------------
# Fused float kernels
# --------------------------------------------------------------------------------------------


def fused_float_step(
    masses: Sequence[np.ndarray], *, n: int, constants: KernelConstants,
    prior_state: np.ndarray | None, prior_masses: np.ndarray | None, graded: bool, coarse: bool,
    free_mask: int, pool: OutputPool, threads: int = 1, dtype=np.float64,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, int]:
    """Algorithm 1 on float masses in one compiled pass: ``state``, ``dynamic``, posterior.

    Parameters
    ----------
    masses : sequence of (H, W, 2**n) ndarray of ``dtype``
        One per sensor, discounted (eq. 5); checked by the kernel.
    n : int
        Frame size.
    constants : KernelConstants
    prior_state : (H, W) int8 or None
        The previous state (categorical decision), or None.
    prior_masses : (H, W, 2**n) ``dtype`` or None
        The stored posterior (graded decision), or None. Both None: the first step.
    graded : bool
        Write the posterior (the graded decision).
    coarse : bool
        ``agreement="coarse"`` (frames beyond the binary one).
    free_mask : int
    pool : OutputPool
    threads : int
    dtype : float64 or float32
        Of the masses in and the posterior out (the two-sensor kernels of the binary frame and
        of the frames in :data:`evgrid._kernels.frames.SIZES` compute in float32 for float32,
        see :func:`float32_constants`; the others in float64).

    Returns
    -------
    state : (H, W) int8
    dynamic : (H, W) bool
    posterior : (H, W, 2**n) ``dtype`` or None
        For ``graded``.
    n_bad : int
        Nonzero when some sensor cell fails the mass checks (the outputs are then meaningless).
    """
    size = 1 << n
    shape = masses[0].shape[:2]
    cells = shape[0] * shape[1]
    state = pool.take(shape, np.int8)
    dynamic = pool.take(shape, np.bool_)
    posterior = pool.take(shape + (size,), dtype) if graded else None
    kind, kernel, args = float_kernel(
        [np.ascontiguousarray(m).reshape(cells, size) for m in masses], n=n, constants=constants,
        prior_state=None if prior_state is None else prior_state.reshape(-1),
        prior_masses=None if prior_masses is None else (
            np.ascontiguousarray(prior_masses).reshape(cells, size)),
        coarse=coarse, free_mask=free_mask, state=state.reshape(-1), dynamic=dynamic.reshape(-1),
        posterior=None if posterior is None else posterior.reshape(cells, size), dtype=dtype)
    n_bad = sum(_run(kind, kernel, args, shape, threads))
    return state, dynamic, posterior, int(n_bad)


def float_kernel(
    sensors: Sequence[np.ndarray], *, n: int, constants: KernelConstants,
    prior_state: np.ndarray | None, prior_masses: np.ndarray | None, coarse: bool, free_mask: int,
    state: np.ndarray, dynamic: np.ndarray, posterior: np.ndarray | None, dtype=np.float64,
) -> tuple[str, Any, tuple[Any, ...]]:
    """The fused float kernel for these inputs and its arguments but the cell range ``lo, hi``.

    Parameters
    ----------
    sensors : sequence of (N, 2**n) C-contiguous ndarray of ``dtype``
    n : int
    constants : KernelConstants
    prior_state : (N,) int8 or None
    prior_masses : (N, 2**n) C-contiguous ``dtype`` or None
    coarse : bool
    free_mask : int
    state : (N,) int8
    dynamic : (N,) bool
    posterior : (N, 2**n) C-contiguous ``dtype`` or None
        Written when given (the graded decision).
    dtype : float64 or float32

    Returns
    -------
    kind : str
        ``"binary"`` or ``"frame"`` (for :func:`_run`'s thresholds).
    kernel : numba dispatcher
    args : tuple
        ``kernel(*args, lo, hi)`` updates the cells ``lo:hi``.
    """
    size = 1 << n
    no_masses = _no_masses(size, dtype)
    state_in = _NO_STATE if prior_state is None else prior_state
    masses_in = no_masses if prior_masses is None else prior_masses
    if prior_masses is not None:
        mode = _kernels.PRIOR_MASSES
    elif prior_state is not None:
        mode = _kernels.PRIOR_STATE
    else:
        mode = _kernels.PRIOR_VACUOUS
    out_posterior = no_masses if posterior is None else posterior
    out = (state, dynamic, out_posterior, posterior is not None)
    if n == 2 and len(sensors) == 2:
        # Flattened: binary_2 indexes a cell's masses at unsigned constant offsets (vectorised);
        # with float32 masses it computes in float32 (twice the cells per vector).
        if np.dtype(dtype) == np.float32:
            constants = float32_constants(constants)
        return "binary", _kernels.binary_2, (
            sensors[0].reshape(-1), sensors[1].reshape(-1), masses_in.reshape(-1), state_in, mode,
            constants, state, dynamic, out_posterior.reshape(-1), posterior is not None)
    if n == 2:
        return "binary", _kernels.binary_step, (tuple(sensors), masses_in, state_in, mode,
                                                constants, *out)
    if n in _frames.SIZES and len(sensors) == 2 and not coarse:
        # Written out for this n and vectorised over cells; float32 computed in float32.
        if np.dtype(dtype) == np.float32:
            constants = float32_constants(constants)
        return "frame", _frames.frame_kernel(n, mode, posterior is not None), (
            sensors[0].reshape(-1), sensors[1].reshape(-1), masses_in.reshape(-1), state_in,
            constants, state, dynamic, out_posterior.reshape(-1))
    return "frame", _kernels.frame, (
        tuple(sensors), masses_in, state_in, mode, (0,) * n, subset_weights(n), coarse,
        coarse_targets(n, free_mask), constants, *out)


_NO_STATE = np.empty(0, np.int8)  # placeholders for the kernels' unused arguments
_NO_MASSES: dict[tuple[int, str], np.ndarray] = {}
_SUBSET_WEIGHTS: dict[int, np.ndarray] = {}
_COARSE_TARGETS: dict[tuple[int, int], np.ndarray] = {}


def _no_masses(size: int, dtype) -> np.ndarray:
    key = (size, np.dtype(dtype).name)
    empty = _NO_MASSES.get(key)
    if empty is None:
        empty = _NO_MASSES[key] = np.empty((0, size), dtype)
    return empty


def subset_weights(n: int) -> np.ndarray:
    """(2**n,) float64: ``1 / |A|`` per subset ``A`` (0 for the empty set), eq. (3)'s weights."""
    weights = _SUBSET_WEIGHTS.get(n)
    if weights is None:
        sizes = np.array([bin(a).count("1") for a in range(1 << n)], dtype=np.float64)
        weights = np.divide(1.0, sizes, out=np.zeros_like(sizes), where=sizes > 0)
        _SUBSET_WEIGHTS[n] = weights
    return weights


def coarse_targets(n: int, free_mask: int) -> np.ndarray:
    """(2**n,) int64: each subset's index in the coarsening {free, obstacle} (as ``coarsen``)."""
    key = (n, free_mask)
    targets = _COARSE_TARGETS.get(key)
    if targets is None:
        subsets = np.arange(1 << n)
        targets = np.where(subsets & free_mask, 1, 0) | np.where(subsets & ~free_mask, 2, 0)
        targets = targets.astype(np.int64)
        _COARSE_TARGETS[key] = targets
    return targets

