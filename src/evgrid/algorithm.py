"""Algorithm 1 of Hadj Henni et al. (CASE 2019) on mass arrays, as the paper's four steps.

This is the plain NumPy statement of the method, every cell at once; the stateful
:class:`~evgrid.detector.DynamicGridDetector` runs it (or its compiled twins in
:mod:`evgrid._kernels.detector`) step after step. One step:

1. **Perception**: fuse the sensors (eq. 6) and measure their conflict pair (eq. 7);
2. **Prediction and temporal fusion**: discount the previous posterior into the prediction
   (eq. 8), fuse it with the perception (eq. 9) and measure the temporal conflict pair (eq. 10);
3. **Choice of the masses**: keep the temporal fusion, or fall back to the perception or to the
   vacuous mass (thresholds epsilon and eta);
4. **Decision**: decide the cell's state and flag it dynamic when the evolution of the conflict
   pair (eq. 11) is at or below delta.

Readings of the paper's ambiguous points follow ``paper/READING.md`` (cited as "convention N").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from evgrid.belief import (
    BINARY,
    Frame,
    combine_conjunctive,
    difbetp,
    discount,
    normalise_conjunctive,
    vacuous,
)
from evgrid.thresholds import Thresholds

__all__ = ["algorithm1", "categorical_posterior", "coarsen"]

TemporalConflict = Literal["paper", "liu"]
Decision = Literal["categorical", "graded"]
Agreement = Literal["paper", "coarse"]
Coverage = Literal["paper", "observed"]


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
        Step 3's test (convention 3).
    decision : {"categorical", "graded"}
        What step 4 stores (convention 4).
    tolerance : float
        Slack of every threshold comparison.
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

    Examples
    --------
    Table I, case II: both sensors see the cell occupied, the cell was free.

    >>> import numpy as np, evgrid
    >>> occupied = np.array([0.0, 0.0, 0.95, 0.05])
    >>> out = algorithm1([occupied, occupied], np.array([0.0, 1.0, 0.0, 0.0]), alpha_pred=0.2,
    ...                  thresholds=evgrid.paper_thresholds(0.2))
    >>> int(out["state"]), bool(out["dynamic"]), np.round(out["evolution"], 5).tolist()
    (1, True, [-0.798, -0.89875])
    """
    n = int(prior.shape[-1]).bit_length() - 1
    tol = tolerance
    perception, perception_pair = _perception_step(sensor_masses, agreement, free_mask, coverage,
                                                   tol)
    prediction, apost, temporal_pair = _temporal_step(perception, prior, alpha_pred)
    fused = _choose_masses(perception, apost, perception_pair, temporal_pair, thresholds,
                           temporal_conflict, tol)
    state, dynamic, evolution = _decide(fused, perception_pair, temporal_pair, thresholds, tol)
    posterior = categorical_posterior(state, n) if decision == "categorical" else fused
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


def _perception_step(
    sensor_masses: Sequence[np.ndarray], agreement: Agreement, free_mask: int, coverage: Coverage,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Step 1: the perception ``m_perc`` (eq. 6) and the perception pair (eq. 7)."""
    n = int(sensor_masses[0].shape[-1]).bit_length() - 1
    conj_sensors, perception, dif_perc = _perception(sensor_masses, coverage, tol)
    if agreement == "coarse" and n > 2:
        coarse = [coarsen(m, free_mask) for m in sensor_masses]
        coarse_conj, _, dif_perc = _perception(coarse, coverage, tol)
        perception_pair = np.stack((coarse_conj[..., 0], dif_perc), axis=-1)
    else:
        perception_pair = np.stack((conj_sensors[..., 0], dif_perc), axis=-1)
    return perception, perception_pair


def _temporal_step(
    perception: np.ndarray, prior: np.ndarray, alpha_pred: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 2: prediction (eq. 8), temporal fusion (eq. 9) and the temporal pair (eq. 10)."""
    # check=False: the masses are valid by construction (the detector checked its inputs)
    prediction = discount(prior, alpha_pred, check=False)
    conj_temp = combine_conjunctive(perception, prediction, check=False)
    apost = normalise_conjunctive(conj_temp)[0]
    temporal_pair = np.stack(
        (conj_temp[..., 0], difbetp(perception, prediction, check=False)), axis=-1
    )
    return prediction, apost, temporal_pair


def _choose_masses(
    perception: np.ndarray, apost: np.ndarray, perception_pair: np.ndarray,
    temporal_pair: np.ndarray, thresholds: Thresholds, temporal_conflict: TemporalConflict,
    tol: float,
) -> np.ndarray:
    """Step 3: keep the temporal fusion, or trust agreeing sensors, or know nothing."""
    eps, eta = thresholds.epsilon, thresholds.eta
    m_temp, dif_apost = temporal_pair[..., 0], temporal_pair[..., 1]
    if temporal_conflict == "paper":
        keep = (m_temp < eps[0] - tol) & (dif_apost < eps[1] - tol)
    else:  # "liu": in conflict only when both components exceed epsilon
        keep = ~((m_temp > eps[0] + tol) & (dif_apost > eps[1] + tol))
    agree = (perception_pair[..., 0] <= eta[0] + tol) & (perception_pair[..., 1] <= eta[1] + tol)
    n = int(perception.shape[-1]).bit_length() - 1
    fallback = np.where(agree[..., None], perception, vacuous(keep.shape, _frame(n)))
    return np.where(keep[..., None], apost, fallback)


def _decide(
    fused: np.ndarray, perception_pair: np.ndarray, temporal_pair: np.ndarray,
    thresholds: Thresholds, tol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 4: the state (a singleton above 0.5) and the dynamic flag, eq. (11) against delta."""
    delta = thresholds.delta
    n = int(fused.shape[-1]).bit_length() - 1
    evolution = perception_pair - temporal_pair
    singletons = fused[..., [1 << k for k in range(n)]]
    decided = singletons > 0.5 + tol
    is_decided = decided.any(axis=-1)
    state = np.where(is_decided, np.argmax(decided, axis=-1), -1).astype(np.int8)
    dynamic = (
        is_decided & (evolution[..., 0] <= delta[0] + tol) & (evolution[..., 1] <= delta[1] + tol)
    )
    return state, dynamic, evolution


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
        conj = combine_conjunctive(conj, m, check=False)
    perception = normalise_conjunctive(conj)[0]
    dif = np.zeros(sensor_masses[0].shape[:-1])
    if coverage == "observed":
        observes = [m[..., -1] < 1.0 - tolerance for m in sensor_masses]
    for i in range(len(sensor_masses)):
        for j in range(i + 1, len(sensor_masses)):
            pair = difbetp(sensor_masses[i], sensor_masses[j], check=False)
            if coverage == "observed":
                pair = np.where(observes[i] & observes[j], pair, 0.0)
            dif = np.maximum(dif, pair)
    if len(sensor_masses) == 1:
        conj = conj.copy()
        conj[..., 0] = 0.0
    return conj, perception, dif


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
