"""Algorithm 1 over whole grids: parameters, the stateful detector and its step results.

One step of :class:`DynamicGridDetector` takes one grid per sensor and runs Algorithm 1 of
Hadj Henni et al. (CASE 2019) on every cell at once:

1. fuse the sensors (eq. 6) and measure their conflict pair (eq. 7);
2. discount the previous posterior into the prediction (eq. 8), fuse (eq. 9) and measure the
   temporal conflict pair (eq. 10);
3. keep the temporal fusion, or fall back to the perception or to the vacuous mass (thresholds
   epsilon and eta);
4. decide the cell's state and flag it dynamic when the evolution of the conflict pair (eq. 11) is
   at or below delta.

Readings of the paper's ambiguous points follow ``paper/READING.md`` (cited as "convention N").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import sys

import numpy as np

from evgrid._kernels import detector as _kernels
from evgrid._params import check_choices, option
from evgrid.belief import (
    BINARY,
    Frame,
    _normalise,
    combine_conjunctive,
    difbetp,
    discount,
    vacuous,
    validate_masses,
)
from evgrid.errors import GeometryError, InputFormatError, MassError, ParameterError
from evgrid.grid import shift_array
from evgrid.sensors.occupancy import (
    categorise_occupancy,
    check_alpha,
    occupancy_to_masses,
    occupied_subset,
)
from evgrid.thresholds import (
    PAPER_ALPHA_PRED,
    Thresholds,
    check_alpha_pred,
    derive_thresholds,
    paper_thresholds,
)

__all__ = ["DetectorParams", "DynamicGridDetector", "StepResult", "algorithm1"]

TemporalConflict = Literal["paper", "liu"]
Decision = Literal["categorical", "graded"]
OccupancyRule = Literal["threshold", "graded"]
Agreement = Literal["paper", "coarse"]
Coverage = Literal["paper", "observed"]


@dataclass(frozen=True)
class DetectorParams:
    """Parameters of Algorithm 1. The defaults are the paper's (Section V-A).

    Attributes
    ----------
    alpha_sensors : tuple of float
        One discount rate ``alpha_s`` in [0, 1] per sensor, eq. (5). Any number of sensors
        (READING.md convention 8). Applied to occupancy-grid inputs; mass-array inputs are taken
        as already discounted.
    alpha_pred : float
        Discount rate of the prediction, eq. (8), in (0, 0.5) (appendix step 5).
    thresholds : Thresholds, optional
        ``None``: the paper's thresholds for ``alpha_pred`` in the binary frame
        (:func:`~evgrid.thresholds.paper_thresholds`), and
        :func:`~evgrid.thresholds.derive_thresholds` for larger frames.
    temporal_conflict : {"paper", "liu"}
        Step 3's test (convention 3). ``"paper"``: the fusion is kept only when
        ``(m_temp(empty), DifBetP_apost) < epsilon`` in the product order. ``"liu"``: Liu's "in
        conflict" needs both components above epsilon; the fusion is kept otherwise.
    decision : {"categorical", "graded"}
        Step 4 (convention 4). ``"categorical"``: a decided cell stores ``m(D) = 1``, an
        undecided one the vacuous mass. ``"graded"`` (an extension): the fused masses are stored
        as they are, so that an unobserved cell's memory decays by ``1 - alpha_pred`` a step.
    occupancy_rule : {"threshold", "graded"}
        How OccupancyGrid values 1..99 are read (:mod:`evgrid.sensors.occupancy`).
    occupied_thresh, free_thresh : float
        map_server's thresholds for ``occupancy_rule="threshold"``.
    agreement : {"paper", "coarse"}
        Where the sensors' agreement (the perception pair, eq. 7) is measured. ``"paper"``: on
        the full frame. ``"coarse"`` (an extension for frames beyond the binary one): on the
        coarsening ``{free, obstacle}``, so that a laser that reports "some obstacle" (the union
        of the classes) agrees with a camera that reports "human". Under ``"paper"`` their
        DifBetP is large (0.633 for four elements: BetP spreads the laser's mass over the three
        classes), the sensors "disagree", and a person entering a free cell becomes unknown
        instead of recently human. Identical to ``"paper"`` for the binary frame.
    coverage : {"paper", "observed"}
        Sensors whose fields of view differ. ``"paper"``: every sensor enters the perception
        pair, so a cell that one sensor sees free and another does not see at all has
        ``DifBetP_perc = 0.475 > eta_2``: the sensors "disagree" and the cell stays unknown
        (the paper's Fig. 2, cells 2 and 3, "camera only"). ``"observed"`` (an extension): the
        DifBetP is taken over the pairs of sensors that both observe the cell (non-vacuous
        masses), so where only one sensor sees, it is judged alone, as convention 8 treats a
        single sensor. Where several sensors see a cell, both readings agree.
    tolerance : float
        Slack of every threshold comparison (``a <= b`` is ``a <= b + tolerance``, ``a < b`` is
        ``a < b - tolerance``), so that rounding never flips a decision taken on an exact value.
    """

    alpha_sensors: tuple[float, ...] = option(
        (0.05, 0.05), per_sensor=True, aliases=("--alpha-sensor",), metavar="A[,A...]",
        help="discount rate alpha_s of each sensor, eq. 5 (one value: every sensor)",
    )
    alpha_pred: float = option(PAPER_ALPHA_PRED, help="discount rate of the prediction, eq. 8")
    thresholds: Thresholds | None = option(None, front_end=False,
                                           help="epsilon, eta, delta; None: the paper's")
    temporal_conflict: TemporalConflict = option(
        "paper", help="step 3's test: the paper's product order or Liu's 'in conflict'"
    )
    decision: Decision = option(
        "categorical", help="step 4: categorical posterior, or the fused masses kept (graded)"
    )
    occupancy_rule: OccupancyRule = option(
        "threshold", help="how OccupancyGrid values 1..99 are read"
    )
    occupied_thresh: float = option(0.65, help="map_server's occupied threshold (rule threshold)")
    free_thresh: float = option(0.196, help="map_server's free threshold (rule threshold)")
    agreement: Agreement = option(
        "paper", help="where the sensors' agreement is measured: full frame or {free, obstacle}"
    )
    coverage: Coverage = option(
        "paper", help="with several sensors: 'paper' decides only cells every sensor sees; "
        "'observed' judges a cell by the sensors that see it"
    )
    tolerance: float = option(1e-9, help="slack of every threshold comparison")

    def __post_init__(self) -> None:
        try:
            alphas = tuple(self.alpha_sensors)
        except TypeError:
            alphas = (self.alpha_sensors,)
        if not alphas:
            raise ParameterError("alpha_sensors needs one discount rate per sensor, got none")
        alphas = tuple(check_alpha(a, f"alpha_sensors[{i}]") for i, a in enumerate(alphas))
        object.__setattr__(self, "alpha_sensors", alphas)
        if self.thresholds is None:
            object.__setattr__(self, "alpha_pred", check_alpha_pred(self.alpha_pred))
        else:
            # Explicit thresholds: any discount rate is allowed, the user owns the thresholds.
            object.__setattr__(self, "alpha_pred", check_alpha(self.alpha_pred, "alpha_pred"))
            if not isinstance(self.thresholds, Thresholds):
                raise ParameterError(
                    f"thresholds must be an evgrid.Thresholds or None, got {type(self.thresholds).__name__}"
                )
        check_choices(self)
        if not 0.0 <= self.free_thresh <= self.occupied_thresh <= 1.0:
            raise ParameterError(
                "need 0 <= free_thresh <= occupied_thresh <= 1, got "
                f"free_thresh={self.free_thresh:g}, occupied_thresh={self.occupied_thresh:g}"
            )
        if not 0.0 <= self.tolerance < 0.01:
            raise ParameterError(f"tolerance must be in [0, 0.01), got {self.tolerance!r}")

    @property
    def n_sensors(self) -> int:
        return len(self.alpha_sensors)

    def resolved_thresholds(self, n_elements: int = 2) -> Thresholds:
        """The thresholds in force for a frame of ``n_elements``."""
        if self.thresholds is not None:
            return self.thresholds
        if n_elements == 2:
            return paper_thresholds(self.alpha_pred)
        return derive_thresholds(self.alpha_pred, n_elements, agreement=self.agreement)


# --------------------------------------------------------------------------------------------
# The float path: Algorithm 1 on mass arrays, plain vectorised NumPy
# --------------------------------------------------------------------------------------------


def _perception(
    sensor_masses: Sequence[np.ndarray], coverage: Coverage = "paper", tolerance: float = 1e-9
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eqs. (6)-(7) for any number of sensors (convention 8).

    Returns the conjunctive combination of all sensors (its index 0 is ``m_{s1 cap s2}(empty)``),
    the perception masses (Dempster) and ``DifBetP_perc`` (largest pairwise; with
    ``coverage="observed"``, over the pairs of sensors that both observe the cell).
    """
    conj = sensor_masses[0]
    for m in sensor_masses[1:]:
        conj = combine_conjunctive(conj, m)
    perception = _dempster_from_conjunctive(conj)
    dif = np.zeros(sensor_masses[0].shape[:-1])
    if coverage == "observed":
        observes = [m[..., -1] < 1.0 - tolerance for m in sensor_masses]
    for i in range(len(sensor_masses)):
        for j in range(i + 1, len(sensor_masses)):
            pair = difbetp(sensor_masses[i], sensor_masses[j])
            if coverage == "observed":
                pair = np.where(observes[i] & observes[j], pair, 0.0)
            dif = np.maximum(dif, pair)
    if len(sensor_masses) == 1:
        conj = conj.copy()
        conj[..., 0] = 0.0
    return conj, perception, dif


def _dempster_from_conjunctive(conj: np.ndarray) -> np.ndarray:
    return _normalise(conj)[0]


def algorithm1(
    sensor_masses: Sequence[np.ndarray],
    prior: np.ndarray,
    *,
    alpha_pred: float,
    thresholds: Thresholds,
    temporal_conflict: TemporalConflict = "paper",
    decision: Decision = "categorical",
    tolerance: float = 1e-9,
    agreement: Agreement = "paper",
    free_mask: int = 1,
    coverage: Coverage = "paper",
) -> dict[str, np.ndarray]:
    """One step of Algorithm 1 on mass arrays, every cell at once (the float path).

    Parameters
    ----------
    sensor_masses : sequence of (..., 2**n) ndarray of float64
        One evidential grid per sensor, already discounted (eq. 5).
    prior : (..., 2**n) ndarray of float64
        The posterior stored at the previous step (vacuous before the first, convention 7).
    alpha_pred : float
        Discount rate of the prediction, eq. (8).
    thresholds : Thresholds
    temporal_conflict : {"paper", "liu"}
    decision : {"categorical", "graded"}
    tolerance : float
    agreement : {"paper", "coarse"}
        Where the perception pair (eq. 7) is measured: on the full frame (the paper), or on the
        coarsening ``{free, obstacle}`` of it (:func:`coarsen`), for sensors that cannot all
        tell the obstacle classes apart.
    free_mask : int
        Subset index of the free element (for ``agreement="coarse"``).
    coverage : {"paper", "observed"}
        Whether a sensor that does not observe a cell (vacuous mass there) still enters the
        perception's DifBetP (the paper), or is left out of it (``DetectorParams.coverage``).

    Returns
    -------
    dict of ndarray
        ``state`` (...) int8, ``dynamic`` (...) bool, ``posterior`` (..., 2**n),
        ``perception_pair`` (..., 2), ``temporal_pair`` (..., 2), ``evolution`` (..., 2),
        ``perception`` (..., 2**n), ``prediction`` (..., 2**n), ``fused`` (..., 2**n): the
        masses after step 3.

    References
    ----------
    Hadj Henni et al. 2019, Algorithm 1 and eqs. (6)-(11).
    """
    n = int(prior.shape[-1]).bit_length() - 1
    eps, eta, delta = thresholds.epsilon, thresholds.eta, thresholds.delta
    tol = tolerance

    # Step 1: perception, eqs. (6)-(7).
    conj_sensors, perception, dif_perc = _perception(sensor_masses, coverage, tol)
    if agreement == "coarse" and n > 2:
        coarse = [coarsen(m, free_mask) for m in sensor_masses]
        coarse_conj, _, dif_perc = _perception(coarse, coverage, tol)
        perception_pair = np.stack((coarse_conj[..., 0], dif_perc), axis=-1)
    else:
        perception_pair = np.stack((conj_sensors[..., 0], dif_perc), axis=-1)

    # Step 2: prediction, eq. (8); temporal fusion, eq. (9); temporal conflict pair, eq. (10).
    prediction = discount(prior, alpha_pred)
    conj_temp = combine_conjunctive(perception, prediction)
    apost = _dempster_from_conjunctive(conj_temp)
    temporal_pair = np.stack((conj_temp[..., 0], difbetp(perception, prediction)), axis=-1)

    # Step 3: keep the temporal fusion, or trust agreeing sensors, or know nothing.
    m_temp, dif_apost = temporal_pair[..., 0], temporal_pair[..., 1]
    if temporal_conflict == "paper":
        keep = (m_temp < eps[0] - tol) & (dif_apost < eps[1] - tol)
    else:  # "liu": in conflict only when both components exceed epsilon
        keep = ~((m_temp > eps[0] + tol) & (dif_apost > eps[1] + tol))
    agree = (perception_pair[..., 0] <= eta[0] + tol) & (perception_pair[..., 1] <= eta[1] + tol)
    fused = np.where(
        keep[..., None], apost, np.where(agree[..., None], perception, vacuous(keep.shape, _frame(n)))
    )

    # Step 4: decide; eq. (11) against delta.
    evolution = perception_pair - temporal_pair
    singletons = fused[..., [1 << k for k in range(n)]]
    decided = singletons > 0.5 + tol
    is_decided = decided.any(axis=-1)
    state = np.where(is_decided, np.argmax(decided, axis=-1), -1).astype(np.int8)
    dynamic = (
        is_decided & (evolution[..., 0] <= delta[0] + tol) & (evolution[..., 1] <= delta[1] + tol)
    )
    if decision == "categorical":
        posterior = categorical_posterior(state, n)
    else:
        posterior = fused
    return {
        "state": state,
        "dynamic": dynamic,
        "posterior": posterior,
        "perception_pair": perception_pair,
        "temporal_pair": temporal_pair,
        "evolution": evolution,
        "perception": perception,
        "prediction": prediction,
        "fused": fused,
    }


def coarsen(m: np.ndarray, free_mask: int = 1) -> np.ndarray:
    """Masses on the coarsening ``{free, obstacle}`` of a frame (outer reduction).

    Each subset ``A`` goes to ``{free}`` if it is ``{free}``, to ``{obstacle}`` if it holds only
    obstacle classes, to Omega if it holds both, and the empty set stays empty. A laser that
    reports the union of the obstacle classes and a camera that reports "human" both become
    ``m(obstacle) = 0.95`` there: they agree on what both can see.

    Parameters
    ----------
    m : (..., 2**n) ndarray
    free_mask : int
        Subset index of the free element.

    Returns
    -------
    (..., 4) ndarray of float64
        In the binary layout: 0 empty, 1 free, 2 obstacle, 3 both.
    """
    size = m.shape[-1]
    target = np.zeros(size, dtype=np.intp)
    for subset in range(1, size):
        target[subset] = (1 if subset & free_mask else 0) | (2 if subset & ~free_mask else 0)
    out = np.zeros(m.shape[:-1] + (4,))
    for b in range(4):
        cols = np.flatnonzero(target == b)
        if b == 0:
            cols = cols[:1]  # only the empty set itself
        out[..., b] = m[..., cols].sum(axis=-1)
    return out


def _frame(n: int) -> Frame:
    return BINARY if n == 2 else Frame(tuple(f"e{i}" for i in range(n)))


def categorical_posterior(state: np.ndarray, n: int) -> np.ndarray:
    """The stored posterior of the categorical decision (convention 4) from a state grid.

    Parameters
    ----------
    state : (...) ndarray of int
        -1 unknown, else the element index.
    n : int
        Number of frame elements.

    Returns
    -------
    (..., 2**n) ndarray of float64
        ``m({state}) = 1``, or ``m(Omega) = 1`` where the state is unknown.
    """
    size = 1 << n
    index = np.where(state >= 0, np.left_shift(1, np.maximum(state, 0).astype(np.int64)), size - 1)
    posterior = np.zeros(state.shape + (size,))
    np.put_along_axis(posterior, index[..., None], 1.0, axis=-1)
    return posterior


# --------------------------------------------------------------------------------------------
# Step results
# --------------------------------------------------------------------------------------------


class StepResult:
    """What one detector step produced.

    ``state`` and ``dynamic`` are always computed. The heavy fields (``posterior``, the pairs,
    ``evolution``, and the intermediate masses) are computed on first access, by the NumPy twin
    :func:`algorithm1`: the compiled paths (the categorical fast path and the fused float kernels)
    write only ``state``, ``dynamic`` and, for the graded decision, ``posterior``. They are then
    derived from that step's inputs, which evgrid holds by reference and never writes to (so
    don't overwrite an input buffer before reading them).

    Attributes
    ----------
    state : (H, W) ndarray of int8
        -1 unknown, else the index of the decided frame element (binary: 0 free, 1 occupied).
    dynamic : (H, W) ndarray of bool
        The cell has just become ``state``: recently free / recently occupied (binary frame),
        recently "that element" in general.
    posterior : (H, W, 2**n) ndarray of float64
        The posterior stored after step 4.
    perception_pair : (H, W, 2) ndarray of float64
        ``(m_{s1 cap s2}(empty), DifBetP_perc)``, eq. (7).
    temporal_pair : (H, W, 2) ndarray of float64
        ``(m_temp(empty), DifBetP_apost)``, eq. (10).
    evolution : (H, W, 2) ndarray of float64
        ``perception_pair - temporal_pair``, eq. (11).
    perception, prediction, fused : (H, W, 2**n) ndarray of float64
        ``m_perc`` (eq. 6), ``m_pred`` (eq. 8) and the masses after step 3.
    frame : Frame
    """

    _HEAVY = ("posterior", "perception_pair", "temporal_pair", "evolution", "perception",
              "prediction", "fused")

    def __init__(
        self,
        state: np.ndarray,
        dynamic: np.ndarray,
        frame: Frame,
        heavy: dict[str, np.ndarray] | Callable[[], dict[str, np.ndarray]],
    ) -> None:
        self.state = state
        self.dynamic = dynamic
        self.frame = frame
        self._heavy = heavy

    def _fields(self) -> dict[str, np.ndarray]:
        if callable(self._heavy):
            self._heavy = self._heavy()
        return self._heavy

    def __getattr__(self, name: str):
        if name in StepResult._HEAVY:
            return self._fields()[name]
        raise AttributeError(f"{type(self).__name__!s} has no attribute {name!r}")

    @property
    def recently_occupied(self) -> np.ndarray:
        """(H, W) bool: dynamic cells whose state is an obstacle (any element but "free")."""
        free = self.frame.index("free") if "free" in self.frame.elements else 0
        return self.dynamic & (self.state >= 0) & (self.state != free)

    @property
    def recently_free(self) -> np.ndarray:
        """(H, W) bool: dynamic cells whose state is "free"."""
        free = self.frame.index("free") if "free" in self.frame.elements else 0
        return self.dynamic & (self.state == free)

    def __repr__(self) -> str:
        h, w = self.state.shape[:2]
        return (
            f"StepResult({h}x{w}, frame={self.frame.elements}, "
            f"dynamic={int(self.dynamic.sum())} cells)"
        )


# --------------------------------------------------------------------------------------------
# The detector
# --------------------------------------------------------------------------------------------


class _OutputPool:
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


@dataclass
class _Inputs:
    masses: list[np.ndarray] | None  # float inputs, converted (validated unless in `unchecked`)
    categories: list[np.ndarray] | None  # categorical inputs: OccupancyGrid int8, checked by the kernel
    unchecked: tuple[int, ...] = ()  # float64 mass inputs whose checks the fused kernel does


class DynamicGridDetector:
    """Algorithm 1 over whole grids, step after step, keeping the posterior between steps.

    Parameters
    ----------
    params : DetectorParams
    frame : Frame
        Frame of discernment (``evgrid.BINARY`` by default).
    occupied : tuple of str, optional
        For frames beyond the binary one: the elements whose union an occupancy grid's "occupied"
        stands for (default: all but "free").

    Examples
    --------
    >>> import numpy as np, evgrid
    >>> det = evgrid.DynamicGridDetector(evgrid.DetectorParams())
    >>> free = np.zeros((2, 2), np.int8)
    >>> _ = det.step([free, free])                  # both sensors see free cells
    >>> busy = free.copy(); busy[0, 0] = 100         # a person walks into cell (0, 0)
    >>> res = det.step([busy, busy])
    >>> res.state.tolist(), res.dynamic.tolist()
    ([[1, 0], [0, 0]], [[True, False], [False, False]])
    """

    def __init__(
        self,
        params: DetectorParams | None = None,
        *,
        frame: Frame = BINARY,
        occupied: tuple[str, ...] | None = None,
    ) -> None:
        self.params = DetectorParams() if params is None else params
        if not isinstance(self.params, DetectorParams):
            raise ParameterError(f"params must be a DetectorParams, got {type(self.params).__name__}")
        if not isinstance(frame, Frame):
            frame = Frame(tuple(frame))
        self.frame = frame
        self.occupied = occupied
        self._free_mask, self._occupied_mask = occupied_subset(frame, occupied)
        self.thresholds = self.params.resolved_thresholds(frame.n)
        self._table: tuple[np.ndarray, np.ndarray] | None = None
        self._lut: np.ndarray | None = None
        self._packed: tuple[np.ndarray, ...] | None = None
        self._constants: tuple | None = None
        self._pool = _OutputPool()
        self.reset()

    # ---- state -------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the posterior: the next step starts from the vacuous mass (convention 7)."""
        self._shape: tuple[int, int] | None = None
        self._prev_state: np.ndarray | None = None  # categorical decision: the state says it all
        self._prev_posterior: np.ndarray | None = None  # graded decision
        self.n_steps = 0
        if hasattr(self, "_pool"):
            self._pool.clear()

    @property
    def shape(self) -> tuple[int, int] | None:
        """(H, W) of the grids this detector has seen since the last reset, or None."""
        return self._shape

    @property
    def posterior(self) -> np.ndarray | None:
        """(H, W, 2**n) the stored posterior, or None before the first step."""
        if self._shape is None:
            return None
        if self.params.decision == "categorical":
            return categorical_posterior(self._prev_state, self.frame.n)
        return self._prev_posterior

    def _prior_masses(self, prior: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
        """The previous step's posterior as masses: vacuous, categorical from a state, or graded."""
        if prior is None:
            return vacuous(shape, self.frame)
        if self.params.decision == "categorical":
            return categorical_posterior(prior, self.frame.n)
        return prior

    def shift(self, drow: int, dcol: int) -> None:
        """Move the stored posterior by whole cells, for a grid window that follows the robot.

        Content moves to ``(row - drow, col - dcol)``: after the window's origin moved by
        ``(drow, dcol)`` cells, the same world cell keeps its posterior. Cells entering the
        window start unknown (vacuous).
        """
        if self._shape is None or (drow == 0 and dcol == 0):
            return
        if self.params.decision == "categorical":
            self._prev_state = shift_array(self._prev_state, int(drow), int(dcol))
        else:
            self._prev_posterior = shift_array(self._prev_posterior, int(drow), int(dcol))

    # ---- inputs ------------------------------------------------------------------------------

    def _convert(self, grids: Sequence) -> _Inputs:
        p = self.params
        if isinstance(grids, np.ndarray) or not isinstance(grids, Sequence):
            raise InputFormatError(
                "step() takes a list with one grid per sensor, e.g. det.step([laser, camera])"
            )
        if len(grids) != p.n_sensors:
            raise InputFormatError(
                f"step() got {len(grids)} sensor grids but the detector has {p.n_sensors} sensors "
                f"(one per alpha_sensors entry)"
            )
        arrays = [np.asarray(g) for g in grids]
        shapes = []
        for i, a in enumerate(arrays):
            if a.ndim == 2 and a.dtype.kind in "iu":
                shapes.append(a.shape)
            elif a.ndim == 3 and a.dtype.kind == "f":
                if a.shape[-1] != self.frame.size:
                    raise MassError(
                        f"sensor {i}: mass array has last axis {a.shape[-1]} but the frame "
                        f"{self.frame.elements!r} needs 2**{self.frame.n} = {self.frame.size}"
                    )
                shapes.append(a.shape[:2])
            else:
                raise InputFormatError(
                    f"sensor {i}: expected an (H, W) integer OccupancyGrid array or an "
                    f"(H, W, {self.frame.size}) float mass array, got dtype {a.dtype} shape {a.shape}"
                )
        if len(set(shapes)) != 1:
            raise GeometryError(f"sensor grids must share one shape, got {shapes}")
        shape = shapes[0]
        if self._shape is not None and shape != self._shape:
            raise GeometryError(
                f"grid shape changed from {self._shape} to {shape} between steps; call reset() "
                "or align the grids on one GridGeometry"
            )
        categorical = (
            all(a.ndim == 2 for a in arrays)
            and p.occupancy_rule == "threshold"
            and p.decision == "categorical"
        )
        if categorical:
            return _Inputs(masses=None, categories=[_as_int8(a, i) for i, a in enumerate(arrays)])
        masses = []
        unchecked = []
        for i, a in enumerate(arrays):
            if a.ndim == 3 and a.dtype == np.float64:
                masses.append(a)  # the fused kernel checks it in its single pass
                unchecked.append(i)
            elif a.ndim == 2:
                masses.append(self._occupancy_masses(a, i))
            else:
                try:
                    masses.append(validate_masses(a, frame=self.frame))
                except MassError as err:
                    raise MassError(f"sensor {i}: {err}") from None
        return _Inputs(masses=masses, categories=None, unchecked=tuple(unchecked))

    def _occupancy_masses(self, grid: np.ndarray, sensor: int) -> np.ndarray:
        p = self.params
        return occupancy_to_masses(
            grid,
            p.alpha_sensors[sensor],
            frame=self.frame,
            occupied=self.occupied,
            rule=p.occupancy_rule,
            occupied_thresh=p.occupied_thresh,
            free_thresh=p.free_thresh,
        )

    def sensor_masses(self, grids: Sequence) -> list[np.ndarray]:
        """The sensors' evidential grids (eq. 5) this detector builds from one step's inputs.

        Parameters
        ----------
        grids : sequence of ndarray
            As :meth:`step` takes them.

        Returns
        -------
        list of (H, W, 2**n) ndarray of float64
            Occupancy grids converted with the sensor's ``alpha_s``; mass arrays as given.
        """
        out = []
        for i, g in enumerate(grids):
            g = np.asarray(g)
            out.append(g if g.ndim == 3 else self._occupancy_masses(g, i))
        return out

    def _check_masses(self, masses: Sequence[np.ndarray], unchecked: Sequence[int]) -> None:
        """Raise :func:`~evgrid.belief.validate_masses`' error for the first bad float input."""
        for i in unchecked:
            try:
                validate_masses(masses[i], frame=self.frame)
            except MassError as err:
                raise MassError(f"sensor {i}: {err}") from None

    def _category_masses(self, codes: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Eq. (5) masses of category codes (0 unknown, 1 free, 2 occupied)."""
        p = self.params
        return [
            occupancy_to_masses(_CODE_VALUE[c], p.alpha_sensors[i], frame=self.frame, occupied=self.occupied)
            for i, c in enumerate(codes)
        ]

    @property
    def category_lut(self) -> np.ndarray:
        """(256,) uint8: an int8 OccupancyGrid value (viewed as uint8) to its category code.

        0 unknown, 1 free, 2 occupied (values 1..99 by map_server's thresholds), 3 invalid.
        """
        if self._lut is None:
            p = self.params
            lut = np.full(256, _INVALID, dtype=np.uint8)
            values = np.arange(-1, 101)
            lut[values.astype(np.int8).view(np.uint8)] = _VALUE_CODE[
                categorise_occupancy(values, occupied_thresh=p.occupied_thresh, free_thresh=p.free_thresh)
                .astype(np.int8).view(np.uint8)
            ]
            lut.setflags(write=False)
            self._lut = lut
        return self._lut

    def _codes(self, grids: Sequence[np.ndarray]) -> list[np.ndarray]:
        lut = self.category_lut
        codes = [lut[g.view(np.uint8)] for g in grids]
        for i, c in enumerate(codes):
            if (c == _INVALID).any():
                bad = np.unique(grids[i][c == _INVALID])
                raise InputFormatError(
                    f"sensor {i}: occupancy values must be -1 (unknown) or 0..100, found {bad[:5].tolist()}"
                )
        return codes

    # ---- the step ----------------------------------------------------------------------------

    def _float_step(self, masses: Sequence[np.ndarray], prior: np.ndarray) -> dict[str, np.ndarray]:
        p = self.params
        return algorithm1(
            masses,
            prior,
            alpha_pred=p.alpha_pred,
            thresholds=self.thresholds,
            temporal_conflict=p.temporal_conflict,
            decision=p.decision,
            tolerance=p.tolerance,
            agreement=p.agreement,
            free_mask=self._free_mask,
            coverage=p.coverage,
        )

    def transition_table(self) -> tuple[np.ndarray, np.ndarray]:
        """The categorical fast path's finite transition table, computed once from the float path.

        With categorical inputs (unknown / free / occupied per sensor) and the categorical
        decision, a cell's update depends only on its sensor categories and previous state:
        ``3**S * (n + 1)`` cases for ``S`` sensors.

        Returns
        -------
        state : (n + 1, 3, ..., 3) ndarray of int8
            Indexed ``[previous + 1, category_0, ..., category_{S-1}]`` with categories
            0 unknown, 1 free, 2 occupied; values -1 or an element index.
        dynamic : same shape, ndarray of bool
        """
        if self._table is None:
            n_sensors, n = self.params.n_sensors, self.frame.n
            grid = np.indices((n + 1,) + (3,) * n_sensors).reshape(n_sensors + 1, -1)
            prev = grid[0] - 1
            masses = self._category_masses([grid[1 + s][:, None] for s in range(n_sensors)])
            out = self._float_step(masses, categorical_posterior(prev[:, None], n))
            shape = (n + 1,) + (3,) * n_sensors
            self._table = (out["state"].reshape(shape), out["dynamic"].reshape(shape))
        return self._table

    def _packed_tables(self) -> tuple[np.ndarray, ...]:
        """The transition table in the kernels' packed layout (see :mod:`evgrid._kernels.detector`).

        ``general``: ``(n + 1, 4, ..., 4)`` indexed by category codes, invalid code 3 flagged;
        for one and two sensors also ``direct``: indexed by the raw values, the category look-up
        folded in (``(n + 1) * 256`` and ``(n + 1) * 65536`` entries).
        """
        if self._packed is None:
            state_table, dynamic_table = self.transition_table()
            n_sensors = self.params.n_sensors
            general = np.full((self.frame.n + 1,) + (4,) * n_sensors, _kernels.INVALID_BIT, np.uint8)
            general[(slice(None),) + (slice(0, 3),) * n_sensors] = (
                (state_table + 1).astype(np.uint8) | (dynamic_table.astype(np.uint8) << _kernels.DYNAMIC_SHIFT)
            )
            lut = self.category_lut
            if n_sensors == 1:
                direct = general[:, lut]
            elif n_sensors == 2:
                direct = general[:, lut[:, None], lut[None, :]]
            else:
                direct = general
            self._packed = (np.ascontiguousarray(general).ravel(), np.ascontiguousarray(direct).ravel())
        return self._packed

    def _apply_table(
        self, prev: np.ndarray, grids: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The categorical fast path: look every cell's case up in the transition table.

        One compiled pass reads the int8 inputs and the previous state and writes only ``state``
        and ``dynamic``; it also flags invalid values, which then raise the one-line error.
        """
        general, direct = self._packed_tables()
        shape = prev.shape
        state = self._pool.take(shape, np.int8)
        dynamic = self._pool.take(shape, np.bool_)
        flat = [np.ascontiguousarray(g).reshape(-1).view(np.uint8) for g in grids]
        prev_flat = np.ascontiguousarray(prev).reshape(-1).view(np.uint8)
        out_state, out_dynamic = state.reshape(-1).view(np.uint8), dynamic.reshape(-1).view(np.uint8)
        if len(flat) == 2:
            seen = _kernels.categorical_2(flat[0], flat[1], prev_flat, direct, out_state, out_dynamic)
        elif len(flat) == 1:
            seen = _kernels.categorical_1(flat[0], prev_flat, direct, out_state, out_dynamic)
        else:
            seen = _kernels.categorical_n(
                tuple(flat), prev_flat, self.category_lut, general, out_state, out_dynamic
            )
        if seen & _kernels.INVALID_BIT:
            self._codes(grids)  # raises the error that names the sensor and the values
        return state, dynamic

    def _kernel_constants(self) -> tuple:
        """Thresholds with the tolerance folded in, exactly as :func:`algorithm1` forms them."""
        p, t = self.params, self.thresholds
        key = (t, p.temporal_conflict, p.tolerance, p.alpha_pred)
        if self._constants is None or self._constants[0] != key:
            tol = p.tolerance
            liu = p.temporal_conflict == "liu"
            eps = (t.epsilon[0] + tol, t.epsilon[1] + tol) if liu else (t.epsilon[0] - tol, t.epsilon[1] - tol)
            values = (float(p.alpha_pred), eps[0], eps[1], t.eta[0] + tol, t.eta[1] + tol,
                      t.delta[0] + tol, t.delta[1] + tol, 0.5 + tol, liu)
            self._constants = (key, values)
        return self._constants[1]

    def _fused_float_step(
        self, masses: Sequence[np.ndarray], unchecked: Sequence[int], first: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The float path in one compiled pass: ``state``, ``dynamic`` and (graded) the posterior.

        Same results as :func:`algorithm1` (bit for bit in the binary frame; to rounding in
        larger frames, whose pignistic transform NumPy computes through BLAS).
        """
        p, n, size = self.params, self.frame.n, self.frame.size
        shape = masses[0].shape[:2]
        cells = shape[0] * shape[1]
        sensors = tuple(np.ascontiguousarray(m).reshape(cells, size) for m in masses)
        no_masses = _NO_MASSES.get(size)
        if no_masses is None:
            no_masses = _NO_MASSES[size] = np.empty((0, size))
        prior_masses, prior_state = no_masses, _NO_STATE
        if first:
            mode = _kernels.PRIOR_VACUOUS
        elif p.decision == "categorical":
            mode = _kernels.PRIOR_STATE
            prior_state = self._prev_state.reshape(-1)
        else:
            mode = _kernels.PRIOR_MASSES
            prior_masses = np.ascontiguousarray(self._prev_posterior).reshape(cells, size)
        state = self._pool.take(shape, np.int8)
        dynamic = self._pool.take(shape, np.bool_)
        graded = p.decision == "graded"
        posterior = self._pool.take(shape + (size,), np.float64) if graded else None
        out_posterior = posterior.reshape(cells, size) if graded else no_masses
        constants = self._kernel_constants()
        if n == 2 and len(sensors) == 2:
            n_bad = _kernels.binary_step_2(
                sensors[0], sensors[1], prior_masses, prior_state, mode, *constants, _MASS_ATOL,
                state.reshape(-1), dynamic.reshape(-1), out_posterior, graded,
            )
        elif n == 2:
            n_bad = _kernels.binary_step(
                sensors, prior_masses, prior_state, mode, *constants, _MASS_ATOL,
                state.reshape(-1), dynamic.reshape(-1), out_posterior, graded,
            )
        else:
            n_bad = _kernels.frame_step(
                sensors, prior_masses, prior_state, mode, n, _subset_weights(n),
                p.agreement == "coarse", _coarse_targets(n, self._free_mask), *constants,
                _MASS_ATOL, state.reshape(-1), dynamic.reshape(-1), out_posterior, graded,
            )
        if n_bad:
            self._check_masses(masses, unchecked)
        return state, dynamic, posterior

    def step(self, grids: Sequence) -> StepResult:
        """Run Algorithm 1 on one grid per sensor.

        Parameters
        ----------
        grids : sequence of ndarray
            One per sensor, in the order of ``params.alpha_sensors``: each an ``(H, W)`` integer
            array of nav_msgs/OccupancyGrid values (-1 unknown, 0 free, 100 occupied, 1..99 per
            ``params.occupancy_rule``) or an ``(H, W, 2**n)`` float mass array.

        Returns
        -------
        StepResult
        """
        inputs = self._convert(grids)
        p = self.params
        n = self.frame.n
        first = self._shape is None
        if inputs.categories is not None:
            shape = inputs.categories[0].shape
            prev = np.full(shape, -1, np.int8) if first else self._prev_state
            raw = inputs.categories
            state, dynamic = self._apply_table(prev, raw)

            def heavy() -> dict[str, np.ndarray]:
                masses = self._category_masses(self._codes(raw))
                return self._float_step(masses, categorical_posterior(prev, n))

            result = StepResult(state, dynamic, self.frame, heavy)
            self._prev_state = state
        else:
            shape = inputs.masses[0].shape[:2]
            masses = inputs.masses
            if first:
                prior = None
            elif p.decision == "categorical":
                prior = self._prev_state
            else:
                prior = self._prev_posterior
            if p.coverage == "observed":
                # No fused kernel for this option: the NumPy path, eagerly.
                self._check_masses(masses, inputs.unchecked)
                out = self._float_step(masses, self._prior_masses(prior, shape))
                result = StepResult(out["state"], out["dynamic"], self.frame, out)
                posterior = out["posterior"] if p.decision == "graded" else None
                state = out["state"]
            else:
                state, dynamic, posterior = self._fused_float_step(masses, inputs.unchecked, first)

                def heavy() -> dict[str, np.ndarray]:
                    # The NumPy twin recomputes the heavy fields from the same inputs and prior.
                    out = self._float_step(masses, self._prior_masses(prior, shape))
                    if posterior is not None:
                        out["posterior"] = posterior  # the one stored for the next step
                    return out

                result = StepResult(state, dynamic, self.frame, heavy)
            if p.decision == "categorical":
                self._prev_state = state
            else:
                self._prev_posterior = posterior
        self._shape = shape
        self.n_steps += 1
        return result

    def __repr__(self) -> str:
        return f"DynamicGridDetector({self.params!r}, frame={self.frame.elements!r})"


_INVALID = 3
_MASS_ATOL = 1e-6  # validate_masses' default tolerance
_NO_STATE = np.empty(0, np.int8)  # placeholders for the kernels' unused arguments
_NO_MASSES: dict[int, np.ndarray] = {}


def _subset_weights(n: int) -> np.ndarray:
    """(2**n,) float64: ``1 / |A|`` per subset ``A`` (0 for the empty set), eq. (3)'s weights."""
    weights = _SUBSET_WEIGHTS.get(n)
    if weights is None:
        sizes = np.array([bin(a).count("1") for a in range(1 << n)], dtype=np.float64)
        weights = np.divide(1.0, sizes, out=np.zeros_like(sizes), where=sizes > 0)
        _SUBSET_WEIGHTS[n] = weights
    return weights


_SUBSET_WEIGHTS: dict[int, np.ndarray] = {}


def _coarse_targets(n: int, free_mask: int) -> np.ndarray:
    """(2**n,) int64: each subset's index in the coarsening {free, obstacle} (as :func:`coarsen`)."""
    key = (n, free_mask)
    targets = _COARSE_TARGETS.get(key)
    if targets is None:
        subsets = np.arange(1 << n)
        targets = np.where(subsets & free_mask, 1, 0) | np.where(subsets & ~free_mask, 2, 0)
        targets = targets.astype(np.int64)
        _COARSE_TARGETS[key] = targets
    return targets


_COARSE_TARGETS: dict[tuple[int, int], np.ndarray] = {}
_CODE_VALUE = np.array([-1, 0, 100], dtype=np.int8)  # category code -> OccupancyGrid value
_VALUE_CODE = np.full(256, _INVALID, dtype=np.uint8)  # -1/0/100 (as uint8) -> category code
_VALUE_CODE[_CODE_VALUE.view(np.uint8)] = (0, 1, 2)


def _as_int8(a: np.ndarray, i: int) -> np.ndarray:
    """An integer OccupancyGrid array as int8 (values outside -1..100 are refused)."""
    if a.dtype == np.int8:
        return a
    if a.size and (a.min() < -1 or a.max() > 100):
        raise InputFormatError(
            f"sensor {i}: occupancy values must be -1 (unknown) or 0..100, found values in "
            f"[{int(a.min())}, {int(a.max())}]"
        )
    return a.astype(np.int8)
