"""Algorithm 1 over whole grids: parameters, the stateful detector and its step results.

One step of :class:`DynamicGridDetector` takes one grid per sensor and runs Algorithm 1 of
Hadj Henni et al. (CASE 2019) on every cell at once, as :func:`evgrid.algorithm.algorithm1`
states it (the paper's four steps), through the compiled fast paths of :mod:`evgrid._fastpath`
where the inputs allow. Readings of the paper's ambiguous points follow ``paper/READING.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from evgrid import _fastpath
from evgrid._params import check_choices, option
from evgrid.algorithm import (
    Agreement,
    Coverage,
    Decision,
    TemporalConflict,
    algorithm1,
    categorical_posterior,
    coarsen,
)
from evgrid.belief import BINARY, Frame, vacuous, validate_masses
from evgrid.errors import GeometryError, InputFormatError, MassError, ParameterError
from evgrid.grid import shift_array
from evgrid.sensors.occupancy import check_alpha, occupancy_to_masses, occupied_subset
from evgrid.thresholds import (
    PAPER_ALPHA_PRED,
    Thresholds,
    check_alpha_pred,
    derive_thresholds,
    paper_thresholds,
)

__all__ = ["DetectorParams", "DynamicGridDetector", "StepResult", "algorithm1"]

# algorithm1, coarsen and categorical_posterior live in evgrid.algorithm; importable from here too.
_REEXPORTED = (algorithm1, categorical_posterior, coarsen, Agreement, Coverage, Decision,
               TemporalConflict)

OccupancyRule = Literal["threshold", "graded"]
MassDtype = Literal["float64", "float32"]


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
    dtype : {"float64", "float32"}
        Of the float masses the compiled kernels read (float mass inputs of another dtype are
        converted) and of the graded posterior they store. ``"float32"`` halves the bytes a
        cell moves. The binary kernel of two sensors then computes in float32 (twice the cells
        per vector), with every threshold's slack widened to cover float32's rounding
        (``evgrid._fastpath.FLOAT32_SLACK``); the other kernels compute in float64. The masses
        agree with float64 to float32's rounding (about 1e-7) and a decision can differ where a
        value lies within that slack of a threshold (``benchmarks/RESULTS.md`` measures how
        often).
    threads : int, optional
        Threads the compiled kernels run on, over blocks of grid rows. ``None``: numba's thread
        count (``NUMBA_NUM_THREADS``, by default the machine's cores); larger counts are capped
        at it. Results are identical for any number of threads.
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
    dtype: MassDtype = option("float64", help="float dtype of the masses the compiled kernels "
                              "read and store: float64, or float32 (half the memory traffic)")
    threads: int | None = option(None, help="threads the compiled kernels run on (default: "
                                 "NUMBA_NUM_THREADS, the machine's cores); results do not depend "
                                 "on it")

    def __post_init__(self) -> None:
        try:
            alphas = tuple(self.alpha_sensors)
        except TypeError:
            alphas = (cast(float, self.alpha_sensors),)  # one number given for one sensor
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
                    "thresholds must be an evgrid.Thresholds or None, got "
                    f"{type(self.thresholds).__name__}"
                )
        check_choices(self)
        if not 0.0 <= self.free_thresh <= self.occupied_thresh <= 1.0:
            raise ParameterError(
                "need 0 <= free_thresh <= occupied_thresh <= 1, got "
                f"free_thresh={self.free_thresh:g}, occupied_thresh={self.occupied_thresh:g}"
            )
        if not 0.0 <= self.tolerance < 0.01:
            raise ParameterError(f"tolerance must be in [0, 0.01), got {self.tolerance!r}")
        if self.threads is not None and (
            isinstance(self.threads, bool) or not isinstance(self.threads, (int, np.integer))
            or self.threads < 1
        ):
            raise ParameterError(f"threads must be None or an integer >= 1, got {self.threads!r}")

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
# Step results
# --------------------------------------------------------------------------------------------


class StepResult:
    """What one detector step produced.

    ``state`` and ``dynamic`` are always computed. The heavy fields (the pairs, ``evolution``,
    and the intermediate masses) are computed on first access, by the NumPy twin
    :func:`algorithm1`: the compiled paths (the categorical fast path and the fused float kernels)
    write only ``state``, ``dynamic`` and, for the graded decision, ``posterior``. They are then
    derived from that step's inputs, which evgrid holds by reference and never writes to (so
    don't overwrite an input buffer before reading them). ``posterior`` alone never needs the
    twin: it is the kernel's (graded) or built once from ``state`` (categorical, convention 4).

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
        posterior: np.ndarray | Callable[[], np.ndarray] | None = None,
    ) -> None:
        self.state = state
        self.dynamic = dynamic
        self.frame = frame
        self._heavy = heavy
        self._posterior = posterior  # None: from the heavy fields

    def _fields(self) -> dict[str, np.ndarray]:
        if callable(self._heavy):
            self._heavy = self._heavy()
        return self._heavy

    def __getattr__(self, name: str):
        if name == "posterior" and self._posterior is not None:
            if callable(self._posterior):
                self._posterior = self._posterior()
            return self._posterior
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


@dataclass
class _Inputs:
    masses: list[np.ndarray] | None  # float inputs, converted (validated unless in `unchecked`)
    # categorical inputs: OccupancyGrid int8, checked by the kernel
    categories: list[np.ndarray] | None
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
            raise ParameterError(
                f"params must be a DetectorParams, got {type(self.params).__name__}"
            )
        if not isinstance(frame, Frame):
            frame = Frame(tuple(frame))
        self.frame = frame
        self.occupied = occupied
        self._free_mask, self._occupied_mask = occupied_subset(frame, occupied)
        self.thresholds = self.params.resolved_thresholds(frame.n)
        self._table: tuple[np.ndarray, np.ndarray] | None = None
        self._lut: np.ndarray | None = None
        self._packed: _fastpath.CategoricalTables | None = None
        self._constants = _fastpath.kernel_constants(
            self.thresholds, alpha_pred=self.params.alpha_pred,
            temporal_conflict=self.params.temporal_conflict, tolerance=self.params.tolerance,
            coverage=self.params.coverage,
        )
        self._pool = _fastpath.OutputPool()
        self.threads = _fastpath.threads_in_use(self.params.threads)
        self._dtype = np.dtype(self.params.dtype)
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
            # a categorical detector stores its state from the first step on
            return categorical_posterior(cast(np.ndarray, self._prev_state), self.frame.n)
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
                    f"(H, W, {self.frame.size}) float mass array, got dtype {a.dtype} "
                    f"shape {a.shape}"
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
            if a.ndim == 3 and a.dtype == self._dtype:
                masses.append(a)  # the fused kernel checks it in its single pass
                unchecked.append(i)
            elif a.ndim == 2:
                masses.append(self._occupancy_masses(a, i).astype(self._dtype, copy=False))
            else:
                try:
                    checked = validate_masses(a, frame=self.frame)
                except MassError as err:
                    raise MassError(f"sensor {i}: {err}") from None
                masses.append(checked.astype(self._dtype, copy=False))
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
            occupancy_to_masses(_fastpath.CODE_VALUE[c], p.alpha_sensors[i], frame=self.frame,
                                occupied=self.occupied)
            for i, c in enumerate(codes)
        ]

    @property
    def category_lut(self) -> np.ndarray:
        """(256,) uint8: an int8 OccupancyGrid value (viewed as uint8) to its category code.

        0 unknown, 1 free, 2 occupied (values 1..99 by map_server's thresholds), 3 invalid.
        """
        if self._lut is None:
            p = self.params
            self._lut = _fastpath.category_lut(occupied_thresh=p.occupied_thresh,
                                               free_thresh=p.free_thresh)
        return self._lut

    def _codes(self, grids: Sequence[np.ndarray]) -> list[np.ndarray]:
        lut = self.category_lut
        codes = [lut[g.view(np.uint8)] for g in grids]
        for i, c in enumerate(codes):
            if (c == _fastpath.INVALID).any():
                bad = np.unique(grids[i][c == _fastpath.INVALID])
                raise InputFormatError(
                    f"sensor {i}: occupancy values must be -1 (unknown) or 0..100, found "
                    f"{bad[:5].tolist()}"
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

    def _packed_tables(self) -> _fastpath.CategoricalTables:
        """The transition table in the kernels' packed layout (:func:`_fastpath.packed_tables`)."""
        if self._packed is None:
            self._packed = _fastpath.packed_tables(*self.transition_table(), self.category_lut)
        return self._packed

    def _apply_table(
        self, prev: np.ndarray, grids: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """The categorical fast path: look every cell's case up in the transition table.

        One compiled pass reads the int8 inputs and the previous state and writes only ``state``
        and ``dynamic``; it also flags invalid values, which then raise the one-line error.
        """
        state, dynamic, invalid = _fastpath.apply_table(
            self._packed_tables(), self.category_lut, prev, grids, self._pool, self.threads
        )
        if invalid:
            self._codes(grids)  # raises the error that names the sensor and the values
        return state, dynamic

    def _fused_float_step(
        self, masses: Sequence[np.ndarray], unchecked: Sequence[int], first: bool
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The float path in one compiled pass: ``state``, ``dynamic`` and (graded) the posterior.

        Same decisions as :func:`algorithm1`, same masses bit for bit in the binary frame and to
        rounding in larger frames (whose pignistic transform NumPy computes through BLAS).
        """
        p = self.params
        graded = p.decision == "graded"
        state, dynamic, posterior, n_bad = _fastpath.fused_float_step(
            masses, n=self.frame.n, constants=self._constants,
            prior_state=None if first or graded else self._prev_state,
            prior_masses=None if first or not graded else self._prev_posterior,
            graded=graded, coarse=p.agreement == "coarse", free_mask=self._free_mask,
            pool=self._pool, threads=self.threads, dtype=self._dtype,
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
            # after the first step the categorical state is stored
            prev = np.full(shape, -1, np.int8) if first else cast(np.ndarray, self._prev_state)
            raw = inputs.categories
            state, dynamic = self._apply_table(prev, raw)

            def heavy() -> dict[str, np.ndarray]:
                masses = self._category_masses(self._codes(raw))
                return self._float_step(masses, categorical_posterior(prev, n))

            result = StepResult(state, dynamic, self.frame, heavy,
                                lambda: categorical_posterior(state, n))
            self._prev_state = state
        else:
            masses = cast("list[np.ndarray]", inputs.masses)  # _convert: masses or categories
            shape = masses[0].shape[:2]
            if first:
                prior = None
            elif p.decision == "categorical":
                prior = self._prev_state
            else:
                prior = self._prev_posterior
            state, dynamic, posterior = self._fused_float_step(masses, inputs.unchecked, first)

            def heavy() -> dict[str, np.ndarray]:
                # The NumPy twin recomputes the heavy fields from the same inputs and prior.
                out = self._float_step(masses, self._prior_masses(prior, shape))
                if posterior is not None:
                    out["posterior"] = posterior  # the one stored for the next step
                return out

            result = StepResult(state, dynamic, self.frame, heavy,
                                posterior if posterior is not None
                                else lambda: categorical_posterior(state, n))
            if p.decision == "categorical":
                self._prev_state = state
            else:
                self._prev_posterior = posterior
        self._shape = shape
        self.n_steps += 1
        return result

    def __repr__(self) -> str:
        return f"DynamicGridDetector({self.params!r}, frame={self.frame.elements!r})"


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
