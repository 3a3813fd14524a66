"""Occupancy-grid values and label grids to evidential masses (eq. 5 and its extensions).

A nav_msgs/OccupancyGrid cell holds -1 (unknown), 0 (free), 100 (occupied), or a value in 1..99.
gmapping writes only -1/0/100; other producers (map_server with ``mode: scale``, costmaps,
Bayesian mappers) write intermediate values, for which two rules are offered:

* ``"threshold"`` (default): map_server's trinary rule. With ``p = value / 100``, ``p >
  occupied_thresh`` is occupied, ``p < free_thresh`` is free, anything between is unknown
  (map_server's defaults: 0.65 and 0.196). The result stays categorical.
* ``"graded"``: the value is read as an occupancy probability and spread over the two singletons
  before discounting: ``m(O) = (1 - alpha) p``, ``m(F) = (1 - alpha)(1 - p)``,
  ``m(Omega) = alpha``. For 0 and 100 this is exactly eq. (5).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from evgrid.belief import BINARY, Frame
from evgrid.errors import InputFormatError, ParameterError

__all__ = [
    "OCCUPANCY_FREE",
    "OCCUPANCY_OCCUPIED",
    "OCCUPANCY_UNKNOWN",
    "categorise_occupancy",
    "check_alpha",
    "labels_to_masses",
    "occupancy_to_masses",
    "occupied_subset",
]

OCCUPANCY_UNKNOWN = -1
OCCUPANCY_FREE = 0
OCCUPANCY_OCCUPIED = 100


def check_alpha(alpha: float, name: str = "alpha") -> float:
    """Return a sensor discount rate as float if it lies in [0, 1]."""
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in [0, 1], got {alpha!r}") from None
    if not 0.0 <= value <= 1.0:
        raise ParameterError(f"{name} must be in [0, 1], got {value:g}")
    return value


def occupied_subset(frame: Frame, occupied: tuple[str, ...] | None = None) -> tuple[int, int]:
    """Subset indices ``(free, occupied)`` that an occupancy grid's two states map to.

    The free state is the element named ``"free"`` (element 0 if the frame has none). The
    occupied state is the union ``occupied`` of named elements; by default every element but the
    free one. For the binary frame: ``(1, 2)``.
    """
    free_index = frame.index("free") if "free" in frame.elements else 0
    free_mask = 1 << free_index
    if occupied is None:
        occ_mask = frame.omega & ~free_mask
    else:
        occ_mask = frame.subset(*occupied)
        if occ_mask & free_mask:
            raise ParameterError(
                f"the occupied union {occupied!r} must not contain the free element"
            )
    if occ_mask == 0:
        raise ParameterError(f"the frame {frame.elements!r} has no element left for 'occupied'")
    return free_mask, occ_mask


def _check_values(grid) -> np.ndarray:
    arr = np.asarray(grid)
    if arr.dtype.kind not in "iu":
        raise InputFormatError(
            f"an occupancy grid must hold integers (-1 unknown, 0..100), got dtype {arr.dtype}"
        )
    if arr.size:
        low, high = int(arr.min()), int(arr.max())
        if low < -1 or high > 100:
            raise InputFormatError(
                f"occupancy values must be -1 (unknown) or 0..100, found values in [{low}, {high}]"
            )
    return arr


def categorise_occupancy(
    grid, *, occupied_thresh: float = 0.65, free_thresh: float = 0.196
) -> np.ndarray:
    """map_server's trinary rule: OccupancyGrid values to -1 / 0 / 100.

    Parameters
    ----------
    grid : (H, W) array_like of int
        Values -1 or 0..100.

    Returns
    -------
    (H, W) ndarray of int8
        -1 unknown, 0 free, 100 occupied.
    """
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise ParameterError(
            "need 0 <= free_thresh <= occupied_thresh <= 1, got "
            f"free_thresh={free_thresh:g}, occupied_thresh={occupied_thresh:g}"
        )
    arr = _check_values(grid)
    lut = np.full(102, OCCUPANCY_UNKNOWN, dtype=np.int8)  # index value + 1
    p = np.arange(0, 101) / 100.0
    lut[1:][p > occupied_thresh] = OCCUPANCY_OCCUPIED
    lut[1:][p < free_thresh] = OCCUPANCY_FREE
    lut[1:][0] = OCCUPANCY_FREE
    lut[1:][100] = OCCUPANCY_OCCUPIED
    return lut[arr.astype(np.int16) + 1]


def occupancy_to_masses(
    grid,
    alpha: float,
    *,
    frame: Frame = BINARY,
    occupied: tuple[str, ...] | None = None,
    rule: Literal["threshold", "graded"] = "threshold",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> np.ndarray:
    """An occupancy grid as a discounted evidential grid, eq. (5).

    An occupied cell gives ``m(O) = 1 - alpha``, ``m(Omega) = alpha``; a free cell
    ``m(F) = 1 - alpha``, ``m(Omega) = alpha``; an unknown cell is vacuous (READING.md
    convention 5). ``O`` is the subset :func:`occupied_subset` names: ``{occupied}`` in the binary
    frame, the union of the obstacle classes in a larger one (a laser cannot tell a human from a
    robot, so it supports their union; Dempster's rule then refines it with a classifying sensor).

    Parameters
    ----------
    grid : (H, W) array_like of int
        nav_msgs/OccupancyGrid values: -1 unknown, 0 free, 100 occupied, 1..99 per ``rule``.
    alpha : float
        The sensor's discount rate ``alpha_s`` in [0, 1].
    frame : Frame
        Frame of discernment of the output.
    occupied : tuple of str, optional
        Elements whose union "occupied" stands for; default all but ``"free"``.
    rule : {"threshold", "graded"}
        How values 1..99 are read (module docstring).
    occupied_thresh, free_thresh : float
        map_server thresholds for the ``"threshold"`` rule.

    Returns
    -------
    (H, W, 2**n) ndarray of float64

    References
    ----------
    Hadj Henni et al. 2019, eq. (5).
    """
    a = check_alpha(alpha, "alpha (sensor discount)")
    free_mask, occ_mask = occupied_subset(frame, occupied)
    arr = _check_values(grid)
    out = np.zeros(arr.shape + (frame.size,))
    if rule == "threshold":
        cat = categorise_occupancy(arr, occupied_thresh=occupied_thresh, free_thresh=free_thresh)
        out[..., free_mask] = np.where(cat == OCCUPANCY_FREE, 1.0 - a, 0.0)
        out[..., occ_mask] = np.where(cat == OCCUPANCY_OCCUPIED, 1.0 - a, 0.0)
        out[..., frame.omega] += np.where(cat == OCCUPANCY_UNKNOWN, 1.0, a)
    elif rule == "graded":
        known = arr >= 0
        p = np.where(known, arr, 0) / 100.0
        out[..., free_mask] = np.where(known, (1.0 - a) * (1.0 - p), 0.0)
        out[..., occ_mask] = np.where(known, (1.0 - a) * p, 0.0)
        out[..., frame.omega] += np.where(known, a, 1.0)
    else:
        raise ParameterError(f"occupancy rule must be 'threshold' or 'graded', got {rule!r}")
    return out


def labels_to_masses(labels, alpha: float, *, frame: Frame) -> np.ndarray:
    """A label grid (one class per cell) as a discounted evidential grid.

    Parameters
    ----------
    labels : (H, W) array_like of int
        -1 unknown, ``k`` in ``0..n-1`` the index of a frame element (for example the output of a
        camera's classifier projected on the grid).
    alpha : float
        The sensor's discount rate in [0, 1].
    frame : Frame

    Returns
    -------
    (H, W, 2**n) ndarray of float64
        ``m({element k}) = 1 - alpha``, ``m(Omega) = alpha``; vacuous where the label is -1.
    """
    a = check_alpha(alpha, "alpha (sensor discount)")
    arr = np.asarray(labels)
    if arr.dtype.kind not in "iu":
        raise InputFormatError(f"a label grid must hold integers, got dtype {arr.dtype}")
    if arr.size and (arr.min() < -1 or arr.max() >= frame.n):
        raise InputFormatError(
            f"labels must be -1 (unknown) or 0..{frame.n - 1} (elements of {frame.elements!r}), "
            f"found values in [{int(arr.min())}, {int(arr.max())}]"
        )
    out = np.zeros(arr.shape + (frame.size,))
    known = arr >= 0
    singleton = np.where(known, 1 << np.where(known, arr, 0), 0).astype(np.int64)
    rows = np.nonzero(known)
    out[rows + (singleton[rows],)] = 1.0 - a
    out[..., frame.omega] += np.where(known, a, 1.0)
    return out
