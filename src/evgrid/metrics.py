"""Detections against ground truth: cell-level and object-level precision, recall and F1.

**Cell level.** A recently occupied cell is scored against the ground truth's ``entered`` mask (a
moving object has just covered the cell), a recently free cell against ``left`` (it has just
uncovered it). Counts are summed over the steps of a run (micro-average) before the ratios are
taken, so a step with many events weighs more than a quiet one.

**Which cells are scored.** Only the sensors' *common field of view*: the cells whose centre is
inside every sensor's horizontal field of view and range limits
(:func:`evgrid.sim.common_field_of_view`), occluded or not. The reasons:

* the method needs the sensors to agree (threshold eta), so outside the camera's 60 deg a cell can
  never be flagged; scoring those cells would measure the camera's field of view, not the method,
  and would do so identically for every method;
* inside it, occlusion is part of the problem: a person hides the cell she just left, and a method
  that keeps a stale "occupied" there, or flags it late, is a method that misses, so occluded cells
  stay in;
* the region is fixed per run (it does not depend on what a method outputs), so every method is
  scored on the same cells.

Passing ``scored=None`` scores every cell.

**Per class.** With a frame of several obstacle classes (``{free, human, robot, other}``) each
element ``k`` is scored on its own (:func:`class_counts`): a cell flagged "recently k" is a true
positive when the ground truth says it has just become k (an agent of class k covers it now and
none did before, :meth:`evgrid.sim.GroundTruth.entered_by`; for "free": left), a false positive
otherwise, and a cell that has just become k but is not flagged
"recently k" is a false negative. A person's cell flagged "recently robot" is so a false positive
of "robot" *and* a false negative of "human", while the class-blind ``recently_occupied`` score
counts it as a hit.

**Object level.** The dynamic cells of one kind are clustered into 8-connected components
(:func:`evgrid.objects.find_objects`); the ground-truth objects are the agents, each represented by
the centroid of the cells it entered (or left) in the scored region. A detection and an object
match when their centroids are within ``radius`` metres; matching is one-to-one, minimising the
total distance (Hungarian algorithm). Matched detections are true positives, unmatched ones false
positives, unmatched objects false negatives.

**Undefined ratios.** Precision with no detection, recall with no event, and F1 when both are
undefined or zero-over-zero are NaN (written as ``null`` in JSON): a method that never fires has no
precision, and "no event" has no recall. The raw counts are always reported with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.objects import find_objects

__all__ = [
    "Scores",
    "cell_counts",
    "cell_scores",
    "class_counts",
    "object_counts",
    "object_scores",
    "static_scene_figures",
]


@dataclass(frozen=True)
class Scores:
    """True positives, false positives, false negatives and the ratios they give.

    Scores add: ``Scores(...) + Scores(...)`` sums the counts (micro-average).
    """

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: Scores) -> Scores:
        return Scores(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)

    @property
    def precision(self) -> float:
        """``tp / (tp + fp)``; NaN without detections."""
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else math.nan

    @property
    def recall(self) -> float:
        """``tp / (tp + fn)``; NaN without events."""
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else math.nan

    @property
    def f1(self) -> float:
        """``2 tp / (2 tp + fp + fn)``, the harmonic mean of precision and recall; NaN if all 0."""
        denominator = 2 * self.tp + self.fp + self.fn
        return 2 * self.tp / denominator if denominator else math.nan

    def as_dict(self) -> dict[str, float | int | None]:
        """``{"precision", "recall", "f1", "tp", "fp", "fn"}``, NaN as None (JSON null)."""

        def clean(v: float) -> float | None:
            return None if math.isnan(v) else round(v, 6)

        return {
            "precision": clean(self.precision),
            "recall": clean(self.recall),
            "f1": clean(self.f1),
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
        }


def _scored_mask(scored, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``scored`` as a bool mask that broadcasts against ``shape``, or a GeometryError."""
    s = np.asarray(scored, dtype=bool)
    try:
        np.broadcast_shapes(s.shape, shape)
    except ValueError:
        raise GeometryError(
            f"scored mask of shape {s.shape} does not fit {what} of shape {shape}"
        ) from None
    return s


def _masks(predicted, truth, scored) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    p = np.asarray(predicted, dtype=bool)
    t = np.asarray(truth, dtype=bool)
    if p.shape != t.shape:
        raise GeometryError(f"predicted mask has shape {p.shape}, truth {t.shape}")
    if scored is None:
        return p, t, None
    return p, t, _scored_mask(scored, p.shape, "masks")


def cell_counts(predicted, truth, scored=None) -> Scores:
    """Cell-level counts of one mask against another, over the scored cells.

    Parameters
    ----------
    predicted, truth : (..., H, W) array_like of bool
        Flagged cells and event cells, for one step or stacked steps.
    scored : (H, W) or (..., H, W) array_like of bool, optional
        Cells that count (broadcast against the masks); all cells when None.

    Returns
    -------
    Scores

    Examples
    --------
    >>> p = np.array([[1, 1, 0, 0]], bool); t = np.array([[1, 0, 1, 0]], bool)
    >>> s = cell_counts(p, t)
    >>> s.tp, s.fp, s.fn, s.precision, s.recall
    (1, 1, 1, 0.5, 0.5)
    """
    p, t, s = _masks(predicted, truth, scored)
    if s is not None:
        p, t = p & s, t & s
    return Scores(
        int(np.count_nonzero(p & t)), int(np.count_nonzero(p & ~t)), int(np.count_nonzero(~p & t))
    )


def cell_scores(predicted, truth, scored=None) -> dict[str, float | int | None]:
    """:func:`cell_counts` as a dict of precision, recall, F1 and the counts."""
    return cell_counts(predicted, truth, scored).as_dict()


def class_counts(predicted, truth, elements, scored=None) -> dict[str, Scores]:
    """Cell-level counts per frame element: "recently k" flags against cells that became k.

    Parameters
    ----------
    predicted : (..., H, W) array_like of int
        The element each dynamic cell has just become, -1 where not dynamic
        (:attr:`evgrid.baselines.Detection.element`).
    truth : (..., H, W) array_like of int
        The element each event cell has just become, -1 elsewhere
        (:meth:`evgrid.sim.GroundTruth.event_elements`).
    elements : sequence of str
        Element names; index ``k`` names element ``k``.
    scored : (H, W) or (..., H, W) array_like of bool, optional
        Cells that count (broadcast); all cells when None.

    Returns
    -------
    dict of str to Scores
        One entry per element, in ``elements`` order.

    Examples
    --------
    >>> p = np.array([[1, 2, -1, 0]]); t = np.array([[1, 1, 2, 0]])
    >>> c = class_counts(p, t, ("free", "human", "robot"))
    >>> [(k, s.tp, s.fp, s.fn) for k, s in c.items()]
    [('free', 1, 0, 0), ('human', 1, 0, 1), ('robot', 0, 1, 1)]
    """
    p = np.asarray(predicted)
    t = np.asarray(truth)
    if p.shape != t.shape:
        raise GeometryError(f"predicted elements have shape {p.shape}, truth {t.shape}")
    if p.dtype.kind not in "iu" or t.dtype.kind not in "iu":
        raise ParameterError(
            f"element grids must hold integers (-1 none, k an element), got {p.dtype}, {t.dtype}"
        )
    if scored is not None:
        s = _scored_mask(scored, p.shape, "grids")
        p = np.where(s, p, -1)
        t = np.where(s, t, -1)
    out = {}
    for k, name in enumerate(elements):
        pk, tk = p == k, t == k
        out[name] = Scores(
            int(np.count_nonzero(pk & tk)),
            int(np.count_nonzero(pk & ~tk)),
            int(np.count_nonzero(~pk & tk)),
        )
    return out


def _centroids(labels: np.ndarray, geometry: GridGeometry) -> np.ndarray:
    """(K, 2) world ``(x, y)`` of each labelled object's mean cell centre."""
    ids = np.unique(labels[labels >= 0])
    out = np.empty((len(ids), 2))
    for k, i in enumerate(ids):
        rows, cols = np.nonzero(labels == i)
        out[k] = geometry.cell_to_world(rows.mean(), cols.mean())
    return out


def object_counts(
    predicted,
    truth_labels,
    *,
    geometry: GridGeometry,
    radius: float = 0.5,
    scored=None,
    min_cells: int = 1,
) -> Scores:
    """Object-level counts of one step: clusters of flagged cells matched to ground-truth objects.

    Parameters
    ----------
    predicted : (H, W) array_like of bool
        The step's flagged cells of one kind.
    truth_labels : (H, W) array_like of int
        The agent behind each event cell, -1 elsewhere
        (:attr:`evgrid.sim.GroundTruth.entered_labels` or ``left_labels``).
    geometry : GridGeometry
        Where the grids lie (centroids are compared in metres).
    radius : float
        Largest centroid distance of a match, metres.
    scored : (H, W) array_like of bool, optional
        Cells that count; flags and events elsewhere are dropped first.
    min_cells : int
        Smallest cluster of flagged cells that counts as a detection.

    Returns
    -------
    Scores
    """
    p = np.asarray(predicted, dtype=bool)
    labels = np.asarray(truth_labels)
    if p.ndim != 2 or p.shape != labels.shape:
        raise GeometryError(
            f"predicted mask {p.shape} and truth labels {labels.shape} must be one (H, W)"
        )
    if p.shape != geometry.shape:
        raise GeometryError(f"predicted mask {p.shape} does not fit the geometry {geometry.shape}")
    if not radius >= 0:
        raise ParameterError(f"need radius >= 0 metres, got {radius!r}")
    if scored is not None:
        s = np.asarray(scored, dtype=bool)
        p = p & s
        labels = np.where(s, labels, -1)
    found = find_objects(p, np.zeros_like(p), geometry, min_cells=min_cells)
    detections = np.array([(o.x, o.y) for o in found]).reshape(-1, 2)
    objects = _centroids(labels, geometry)
    if len(detections) == 0 or len(objects) == 0:
        return Scores(0, len(detections), len(objects))
    distance = np.hypot(*(detections[:, None, :] - objects[None, :, :]).transpose(2, 0, 1))
    big = 1e9
    rows, cols = linear_sum_assignment(np.where(distance <= radius, distance, big))
    matched = int(np.count_nonzero(distance[rows, cols] <= radius))
    return Scores(matched, len(detections) - matched, len(objects) - matched)


def object_scores(predicted, truth_labels, **options) -> dict[str, float | int | None]:
    """:func:`object_counts` as a dict of precision, recall, F1 and the counts."""
    return object_counts(predicted, truth_labels, **options).as_dict()


def static_scene_figures(outputs, *, wall_margin_cells: int = 6) -> dict[str, float | int]:
    """Figures of merit for a recording without ground truth, whose static scene is known.

    Walls are the cells occupied in the majority of steps. A recently occupied object whose
    centre lies more than ``wall_margin_cells`` from any wall is taken as a mover (a person
    walking past); one within that margin as a wall flag. This is how the tests and the README
    score the shared real recordings.

    Parameters
    ----------
    outputs : sequence of objects with ``state`` (H, W) int, ``recently_occupied`` (H, W) bool
        and ``objects`` (each with ``kind``, ``row``, ``col``), such as
        :class:`evgrid.pipeline.StepOutput`, all on one grid (a still robot).
    wall_margin_cells : int
        How far from a wall a flag still counts as on it.

    Returns
    -------
    dict
        ``wall_cells``; ``wall_flag_rate`` (flags per wall cell and step);
        ``steps_with_mover`` (fraction of steps with an object off the walls);
        ``off_wall_objects`` and ``on_wall_objects`` (recently occupied objects).
    """
    from scipy import ndimage

    if not len(outputs):
        raise ParameterError("static_scene_figures needs at least one step")
    state = np.array([o.state for o in outputs])
    flags = np.array([o.recently_occupied for o in outputs])
    wall = (state == 1).sum(axis=0) > len(outputs) / 2
    near_wall = ndimage.binary_dilation(wall, iterations=wall_margin_cells) if wall.any() else wall
    off_wall, on_wall = [], []
    for out in outputs:
        near = [bool(near_wall[int(o.row + 0.5), int(o.col + 0.5)])
                for o in out.objects if o.kind == "recently_occupied"]
        on_wall.append(sum(near))
        off_wall.append(len(near) - sum(near))
    return {
        "wall_cells": int(wall.sum()),
        "wall_flag_rate": float(flags[:, wall].mean()) if wall.any() else 0.0,
        "steps_with_mover": float(np.mean(np.array(off_wall) > 0)),
        "off_wall_objects": int(np.sum(off_wall)),
        "on_wall_objects": int(np.sum(on_wall)),
    }
