"""The paper's method and the alternatives it argues against, run side by side on the same inputs.

===================== ===========================================================================
method                what flags a cell as recently D
===================== ===========================================================================
``conflict_pair``     the paper: Algorithm 1 with its printed thresholds, ``Evol <= delta`` (eq. 11)
``empty_set_only``    Moras-style: the first component alone, ``Evol(m(empty)) <= delta_1``, with D
                      the element the perception supports (the argument of Table I)
``two_conditions``    Section IV-D spelled out: every sensor gives ``m(D) > 0.5`` and the prediction
                      gives ``m(E) > 0.5`` to another element E while ``m_perc(D) > 0.5``
``liu``               Algorithm 1 with step 3 read as Liu (2006): ``temporal_conflict="liu"``
``derived_thresholds`` Algorithm 1 with :func:`~evgrid.thresholds.derive_thresholds` instead of the
                      printed values
``conflict_pair_coarse`` Algorithm 1 with ``agreement="coarse"``: the sensors' agreement (eq. 7)
                      measured on ``{free, obstacle}``, for frames with several obstacle classes
===================== ===========================================================================

**Frames of n elements.** :data:`METHODS` are the binary frame's five. For a frame with several
obstacle classes (``{free, human, robot, other}``) :func:`methods_for` gives
:data:`CLASS_METHODS`: the paper's agreement and the coarse one side by side, and the baselines
that keep a meaning there: ``empty_set_only`` (its D is the perception's largest singleton),
``two_conditions`` (every (D, E) clause of :func:`evgrid.conditions.two_conditions`) and ``liu``.
``derived_thresholds`` is left out: beyond the binary frame the detector's default thresholds
*are* :func:`~evgrid.thresholds.derive_thresholds`, so it would repeat ``conflict_pair``.

A method is a detector configuration (a :class:`~evgrid.DetectorParams` derived from the base
parameters) plus a read-out of its step result. Methods that share a configuration share one
detector: ``empty_set_only`` and ``two_conditions`` read the conflict-pair detector's own result
fields (the evolution, the perception and the prediction), so they differ from ``conflict_pair``
only in the dynamic test and see exactly the same history.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from evgrid.belief import BINARY, Frame
from evgrid.conditions import two_conditions as explicit_rule
from evgrid.detector import DetectorParams, DynamicGridDetector, StepResult
from evgrid.errors import ParameterError
from evgrid.thresholds import Thresholds, derive_thresholds

__all__ = [
    "CLASS_METHODS",
    "METHODS",
    "Detection",
    "Method",
    "MethodRunner",
    "empty_set_only",
    "method",
    "methods_for",
    "two_conditions",
]

Readout = Literal["detector", "empty_set_only", "two_conditions"]


@dataclass(frozen=True, eq=False)
class Detection:
    """What one method says about one step.

    Attributes
    ----------
    state : (H, W) ndarray of int8
        -1 unknown, else the frame element index.
    recently_occupied, recently_free : (H, W) ndarray of bool
        The dynamic cells, split by the element they became.
    element : (H, W) ndarray of int8
        The element a dynamic cell recently became (-1 where not dynamic), for frames with
        several obstacle classes.
    """

    state: np.ndarray
    recently_occupied: np.ndarray
    recently_free: np.ndarray
    element: np.ndarray


@dataclass(frozen=True)
class Method:
    """A named method: how to configure the detector it reads, and how to read it.

    Attributes
    ----------
    name : str
    configure : callable
        ``(base DetectorParams, frame) -> DetectorParams`` of the detector this method reads.
    readout : {"detector", "empty_set_only", "two_conditions"}
        ``"detector"`` takes the detector's ``dynamic``; the others recompute the dynamic test from
        the result fields.
    summary : str
    """

    name: str
    configure: Callable[[DetectorParams, Frame], DetectorParams]
    readout: Readout
    summary: str


def _same(base: DetectorParams, frame: Frame) -> DetectorParams:
    return base


def _liu(base: DetectorParams, frame: Frame) -> DetectorParams:
    return dataclasses.replace(base, temporal_conflict="liu")


def _derived(base: DetectorParams, frame: Frame) -> DetectorParams:
    return dataclasses.replace(base, thresholds=derive_thresholds(base.alpha_pred, frame.n))


def _coarse(base: DetectorParams, frame: Frame) -> DetectorParams:
    return dataclasses.replace(base, agreement="coarse")


_METHODS = {
    m.name: m
    for m in (
        Method("conflict_pair", _same, "detector", "the paper: Evol(m(empty), DifBetP) <= delta"),
        Method("empty_set_only", _same, "empty_set_only", "Moras-style: Evol(m(empty)) <= delta_1"),
        Method("two_conditions", _same, "two_conditions", "sensors agree, prediction disagrees"),
        Method("liu", _liu, "detector", "step 3 read as Liu: conflict needs both components"),
        Method(
            "derived_thresholds",
            _derived,
            "detector",
            "derive_thresholds() instead of the printed ones",
        ),
        Method(
            "conflict_pair_coarse",
            _coarse,
            "detector",
            "agreement measured on {free, obstacle}: a laser's union agrees with a class",
        ),
    )
}

#: The binary frame's five methods, the paper's first.
METHODS = (
    "conflict_pair",
    "empty_set_only",
    "two_conditions",
    "liu",
    "derived_thresholds",
)

#: The methods scored on frames with several obstacle classes (see the module docstring).
CLASS_METHODS = (
    "conflict_pair",
    "conflict_pair_coarse",
    "empty_set_only",
    "two_conditions",
    "liu",
)


def methods_for(frame: Frame) -> tuple[str, ...]:
    """:data:`METHODS` for the binary frame (2 elements), :data:`CLASS_METHODS` beyond it."""
    return METHODS if frame.n == 2 else CLASS_METHODS


def method(name: str) -> Method:
    """The :class:`Method` called ``name`` (one of :data:`METHODS` or :data:`CLASS_METHODS`)."""
    if name not in _METHODS:
        raise ParameterError(f"unknown method {name!r}; choose from {', '.join(_METHODS)}")
    return _METHODS[name]


def _singletons(masses: np.ndarray, n: int) -> np.ndarray:
    return masses[..., [1 << k for k in range(n)]]


def _split(element: np.ndarray, dynamic: np.ndarray, free: int, state: np.ndarray) -> Detection:
    element = np.where(dynamic, element, -1).astype(np.int8)
    return Detection(
        state=state,
        recently_occupied=dynamic & (element != free),
        recently_free=dynamic & (element == free),
        element=element,
    )


def _free_index(frame: Frame) -> int:
    return frame.index("free") if "free" in frame.elements else 0


def empty_set_only(
    result: StepResult, thresholds: Thresholds, *, tolerance: float = 1e-9
) -> Detection:
    """Flag cells from the evolution of the empty set's mass alone (Moras et al.'s conflict).

    A cell is recently D when ``m_{s1 cap s2}(empty) - m_temp(empty) <= delta_1`` and D is the
    element the perception supports most (``m_perc(D)`` the unique largest singleton mass). A large
    temporal conflict then means the perception moved away from the prediction, towards D, as
    Moras et al.'s "conflict from free to occupied" does. The state is D where flagged, the
    detector's state elsewhere. This is the test Table I argues against: its case I (one sensor
    sees an obstacle, the other nothing) passes it.

    Parameters
    ----------
    result : StepResult
        A step of the conflict-pair detector (its ``evolution`` and ``perception`` are read).
    thresholds : Thresholds
        ``delta[0]`` is used.
    tolerance : float
        Slack of the comparison, as :class:`~evgrid.DetectorParams` has it.

    Returns
    -------
    Detection
    """
    n = result.frame.n
    singles = _singletons(result.perception, n)
    best = np.argmax(singles, axis=-1)
    top = np.take_along_axis(singles, best[..., None], axis=-1)[..., 0]
    unique = np.count_nonzero(singles >= top[..., None] - tolerance, axis=-1) == 1
    dynamic = (result.evolution[..., 0] <= thresholds.delta[0] + tolerance) & unique & (top > 0.0)
    state = np.where(dynamic, best, result.state).astype(np.int8)
    return _split(best, dynamic, _free_index(result.frame), state)


def two_conditions(
    result: StepResult, sensor_masses: Sequence[np.ndarray], *, tolerance: float = 1e-9
) -> Detection:
    """Flag cells with the paper's two conditions (Section IV-D) instead of the delta test.

    A cell is recently D when (a) every sensor gives ``m_si(D) > 0.5`` and (b) the perception
    gives ``m_perc(D) > 0.5`` while the prediction gives ``m_pred(E) > 0.5`` to some element
    ``E != D``. For the binary frame these are the paper's four cases; for n elements the rule
    enumerates every (D, E) pair (:func:`evgrid.conditions.two_conditions`), which is what the
    paper calls exponentially complex. The state is the detector's.

    Parameters
    ----------
    result : StepResult
        A step of the conflict-pair detector (its ``perception`` and ``prediction`` are read).
    sensor_masses : sequence of (H, W, 2**n) ndarray of float
        The discounted sensor masses of this step (eq. 5).
    tolerance : float

    Returns
    -------
    Detection
    """
    dynamic, element = explicit_rule(
        sensor_masses, result.perception, result.prediction, tolerance=tolerance
    )
    return _split(element, dynamic, _free_index(result.frame), result.state)


class MethodRunner:
    """Run several methods over one sequence of sensor grids, one detector per configuration.

    Parameters
    ----------
    methods : sequence of str, optional
        Method names (default: :func:`methods_for` the frame).
    params : DetectorParams, optional
        The base parameters (the paper's by default); each method derives its own from them.
    frame : Frame
        The detectors' frame.
    occupied : tuple of str, optional
        For frames beyond the binary one: the elements an occupancy grid's "occupied" stands for
        (as :class:`~evgrid.DynamicGridDetector` takes it).

    Examples
    --------
    >>> import numpy as np
    >>> runner = MethodRunner(["conflict_pair", "empty_set_only"])
    >>> free = np.zeros((1, 2), np.int8); laser = free.copy(); laser[0, 0] = 100
    >>> _ = runner.step([free, free])
    >>> out = runner.step([laser, np.full((1, 2), -1, np.int8)])   # Table I, case I
    >>> out["conflict_pair"].recently_occupied.tolist()
    [[False, False]]
    >>> out["empty_set_only"].recently_occupied.tolist()
    [[True, False]]
    """

    def __init__(
        self,
        methods: Sequence[str] | None = None,
        *,
        params: DetectorParams | None = None,
        frame: Frame = BINARY,
        occupied: tuple[str, ...] | None = None,
    ) -> None:
        self.params = DetectorParams() if params is None else params
        self.frame = frame
        self.occupied = occupied
        if methods is None:
            methods = methods_for(frame)
        self.methods = tuple(method(name) for name in methods)
        if not self.methods:
            raise ParameterError("MethodRunner needs at least one method")
        self._detectors: dict[DetectorParams, DynamicGridDetector] = {}
        self._read: dict[str, DetectorParams] = {}
        for m in self.methods:
            p = m.configure(self.params, frame)
            if p not in self._detectors:
                self._detectors[p] = DynamicGridDetector(p, frame=frame, occupied=occupied)
            self._read[m.name] = p
        self.last_results: dict[str, StepResult] = {}

    def detector(self, name: str) -> DynamicGridDetector:
        """The detector that method ``name`` reads."""
        return self._detectors[self._read[name]]

    def reset(self) -> None:
        """Reset every detector."""
        for d in self._detectors.values():
            d.reset()
        self.last_results = {}

    def step(self, grids: Sequence[np.ndarray]) -> dict[str, Detection]:
        """One step of every method.

        Parameters
        ----------
        grids : sequence of ndarray
            One sensor grid per sensor, as :meth:`DynamicGridDetector.step` takes them.

        Returns
        -------
        dict of str to Detection
            In the order of ``methods``.
        """
        results = {p: d.step(grids) for p, d in self._detectors.items()}
        free = _free_index(self.frame)
        out: dict[str, Detection] = {}
        for m in self.methods:
            p = self._read[m.name]
            res = results[p]
            self.last_results[m.name] = res
            if m.readout == "detector":
                out[m.name] = _split(res.state, res.dynamic, free, res.state)
            elif m.readout == "empty_set_only":
                thresholds = self._detectors[p].thresholds
                out[m.name] = empty_set_only(res, thresholds, tolerance=p.tolerance)
            else:
                out[m.name] = two_conditions(
                    res, self._detectors[p].sensor_masses(grids), tolerance=p.tolerance
                )
        return out
