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
from typing import NamedTuple

import numpy as np

from evgrid._kernels import detector as _kernels
from evgrid.sensors.occupancy import categorise_occupancy
from evgrid.thresholds import Thresholds

#: Category codes of OccupancyGrid values: 0 unknown, 1 free, 2 occupied, 3 invalid.
INVALID = 3
MASS_ATOL = 1e-6  # validate_masses' default tolerance
CODE_VALUE = np.array([-1, 0, 100], dtype=np.int8)  # category code -> OccupancyGrid value
_VALUE_CODE = np.full(256, INVALID, dtype=np.uint8)  # -1/0/100 (as uint8) -> category code
_VALUE_CODE[CODE_VALUE.view(np.uint8)] = (0, 1, 2)


class KernelConstants(NamedTuple):
    """Every scalar a fused float kernel reads, with the tolerance folded in.

    A numba-friendly record (a heterogeneous named tuple): the kernels read it by field name.
    """

    #: Discount rate of the prediction, eq. (8).
    alpha_pred: float
    #: ``epsilon - tol`` (paper) or ``epsilon + tol`` (Liu): step 3's test.
    eps0: float
    eps1: float
    #: ``eta + tol``: the sensors agree.
    eta0: float
    eta1: float
    #: ``delta + tol``: eq. (11)'s test.
    delta0: float
    delta1: float
    #: ``0.5 + tol``: the decision level of step 4.
    half_tol: float
    #: Step 3's reading (convention 3): Liu's "in conflict".
    liu: bool
    #: ``coverage="observed"``: DifBetP_perc only over pairs of sensors that both observe a cell.
    observed: bool
    #: ``1 - tol``: a sensor observes a cell where its ``m(Omega)`` is below this.
    observe_below: float
    #: Tolerance of the mass checks (validate_masses').
    atol: float


def kernel_constants(
    thresholds: Thresholds, *, alpha_pred: float, temporal_conflict: str, tolerance: float,
    coverage: str,
) -> KernelConstants:
    """The thresholds with the tolerance folded in, exactly as :func:`algorithm1` forms them."""
    t, tol = thresholds, tolerance
    liu = temporal_conflict == "liu"
    eps = (t.epsilon[0] + tol, t.epsilon[1] + tol) if liu else (t.epsilon[0] - tol, t.epsilon[1] - tol)
    return KernelConstants(
        alpha_pred=float(alpha_pred), eps0=eps[0], eps1=eps[1], eta0=t.eta[0] + tol,
        eta1=t.eta[1] + tol, delta0=t.delta[0] + tol, delta1=t.delta[1] + tol, half_tol=0.5 + tol,
        liu=liu, observed=coverage == "observed", observe_below=1.0 - tol, atol=MASS_ATOL,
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
    categories = categorise_occupancy(values, occupied_thresh=occupied_thresh, free_thresh=free_thresh)
    lut[values.astype(np.int8).view(np.uint8)] = _VALUE_CODE[categories.astype(np.int8).view(np.uint8)]
    lut.setflags(write=False)
    return lut


def packed_tables(
    state_table: np.ndarray, dynamic_table: np.ndarray, lut: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The transition table in the kernels' packed layout (see :mod:`evgrid._kernels.detector`).

    Parameters
    ----------
    state_table, dynamic_table : (n + 1, 3, ..., 3) ndarray of int8 and bool
        As :meth:`~evgrid.detector.DynamicGridDetector.transition_table` returns them.
    lut : (256,) uint8
        :func:`category_lut`.

    Returns
    -------
    general : ((n + 1) * 4**S,) uint8
        Indexed by category codes, invalid code 3 flagged.
    direct : uint8
        For one and two sensors, indexed by the raw values, the category look-up folded in
        (``(n + 1) * 256`` and ``(n + 1) * 65536`` entries); else ``general``.
    """
    n_sensors = state_table.ndim - 1
    general = np.full(state_table.shape[:1] + (4,) * n_sensors, _kernels.INVALID_BIT, np.uint8)
    general[(slice(None),) + (slice(0, 3),) * n_sensors] = (
        (state_table + 1).astype(np.uint8) | (dynamic_table.astype(np.uint8) << _kernels.DYNAMIC_SHIFT)
    )
    if n_sensors == 1:
        direct = general[:, lut]
    elif n_sensors == 2:
        direct = general[:, lut[:, None], lut[None, :]]
    else:
        direct = general
    return np.ascontiguousarray(general).ravel(), np.ascontiguousarray(direct).ravel()


def apply_table(
    tables: tuple[np.ndarray, np.ndarray], lut: np.ndarray, prev: np.ndarray,
    grids: Sequence[np.ndarray], pool: OutputPool,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Look every cell's case up in the transition table, in one compiled pass.

    Parameters
    ----------
    tables : (general, direct)
        :func:`packed_tables`.
    lut : (256,) uint8
    prev : (H, W) ndarray of int8
        The previous state.
    grids : sequence of (H, W) ndarray of int8
        OccupancyGrid values, one grid per sensor.
    pool : OutputPool

    Returns
    -------
    state : (H, W) int8
    dynamic : (H, W) bool
    invalid : bool
        Some input value was outside -1..100 (the outputs are then meaningless).
    """
    general, direct = tables
    shape = prev.shape
    state = pool.take(shape, np.int8)
    dynamic = pool.take(shape, np.bool_)
    flat = [np.ascontiguousarray(g).reshape(-1).view(np.uint8) for g in grids]
    prev_flat = np.ascontiguousarray(prev).reshape(-1).view(np.uint8)
    out_state, out_dynamic = state.reshape(-1).view(np.uint8), dynamic.reshape(-1).view(np.uint8)
    if len(flat) == 2:
        seen = _kernels.categorical_2(flat[0], flat[1], prev_flat, direct, out_state, out_dynamic)
    elif len(flat) == 1:
        seen = _kernels.categorical_1(flat[0], prev_flat, direct, out_state, out_dynamic)
    else:
        seen = _kernels.categorical_n(tuple(flat), prev_flat, lut, general, out_state, out_dynamic)
    return state, dynamic, bool(seen & _kernels.INVALID_BIT)


# --------------------------------------------------------------------------------------------
# Fused float kernels
# --------------------------------------------------------------------------------------------


def fused_float_step(
    masses: Sequence[np.ndarray], *, n: int, constants: KernelConstants, prior_state: np.ndarray | None,
    prior_masses: np.ndarray | None, graded: bool, coarse: bool, free_mask: int, pool: OutputPool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, int]:
    """Algorithm 1 on float64 masses in one compiled pass: ``state``, ``dynamic``, posterior.

    Parameters
    ----------
    masses : sequence of (H, W, 2**n) ndarray of float64
        One per sensor, discounted (eq. 5); checked by the kernel.
    n : int
        Frame size.
    constants : KernelConstants
    prior_state : (H, W) int8 or None
        The previous state (categorical decision), or None.
    prior_masses : (H, W, 2**n) float64 or None
        The stored posterior (graded decision), or None. Both None: the first step.
    graded : bool
        Write the posterior (the graded decision).
    coarse : bool
        ``agreement="coarse"`` (frames beyond the binary one).
    free_mask : int
    pool : OutputPool

    Returns
    -------
    state : (H, W) int8
    dynamic : (H, W) bool
    posterior : (H, W, 2**n) float64 or None
        For ``graded``.
    n_bad : int
        Number of sensor cells that fail the mass checks (the outputs are then meaningless).
    """
    size = 1 << n
    shape = masses[0].shape[:2]
    cells = shape[0] * shape[1]
    sensors = tuple(np.ascontiguousarray(m).reshape(cells, size) for m in masses)
    no_masses = _no_masses(size)
    state_in, masses_in = _NO_STATE, no_masses
    if prior_masses is not None:
        mode = _kernels.PRIOR_MASSES
        masses_in = np.ascontiguousarray(prior_masses).reshape(cells, size)
    elif prior_state is not None:
        mode = _kernels.PRIOR_STATE
        state_in = prior_state.reshape(-1)
    else:
        mode = _kernels.PRIOR_VACUOUS
    state = pool.take(shape, np.int8)
    dynamic = pool.take(shape, np.bool_)
    posterior = pool.take(shape + (size,), np.float64) if graded else None
    out_posterior = posterior.reshape(cells, size) if posterior is not None else no_masses
    out = (state.reshape(-1), dynamic.reshape(-1), out_posterior, graded)
    if n == 2 and len(sensors) == 2:
        n_bad = _kernels.binary_step_2(sensors[0], sensors[1], masses_in, state_in, mode, constants, *out)
    elif n == 2:
        n_bad = _kernels.binary_step(sensors, masses_in, state_in, mode, constants, *out)
    else:
        n_bad = _kernels.frame_step(sensors, masses_in, state_in, mode, n, subset_weights(n), coarse,
                                    coarse_targets(n, free_mask), constants, *out)
    return state, dynamic, posterior, int(n_bad)


_NO_STATE = np.empty(0, np.int8)  # placeholders for the kernels' unused arguments
_NO_MASSES: dict[int, np.ndarray] = {}
_SUBSET_WEIGHTS: dict[int, np.ndarray] = {}
_COARSE_TARGETS: dict[tuple[int, int], np.ndarray] = {}


def _no_masses(size: int) -> np.ndarray:
    empty = _NO_MASSES.get(size)
    if empty is None:
        empty = _NO_MASSES[size] = np.empty((0, size))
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

