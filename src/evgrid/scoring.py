"""Scoring detections of moving people against annotated positions, scan by scan.

The rule is the one evgrid uses on annotated recordings (leg_tracker's benchmarks annotate every
person, walking or standing, while evgrid looks for what moves):

- each annotation is labelled *walking* when its speed in the world, fitted over the same id's
  annotations within +-``window`` seconds, is at least ``min_speed`` (:func:`label_walking`);
- a walking person is *found* in a scan when a detection lies within ``radius`` of it (recall);
- a detection within ``radius`` of a walking person is true; one near a standing person only is
  neither true nor false and is counted apart; any other detection is false.

Pure functions over arrays; the readers of annotations live with their recordings.

Examples
--------
>>> import numpy as np
>>> people = [np.array([[1.0, 0.0], [4.0, 0.0]])]
>>> walking = [np.array([True, False])]
>>> detections = [np.array([[1.2, 0.1], [4.3, 0.0], [9.0, 9.0]])]
>>> s = score_detections(detections, people, walking)
>>> (s.found, s.walking, s.true_detections, s.near_standing, s.false_detections)
(1, 1, 1, 1, 1)
>>> s.recall, s.precision, s.false_per_scan
(1.0, 0.5, 1.0)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from evgrid.errors import GeometryError, ParameterError

__all__ = ["DetectionScore", "label_walking", "score_detections"]


@dataclass(frozen=True)
class DetectionScore:
    """Counts and rates of one scoring run (see the module docstring for the rule).

    Attributes
    ----------
    scans : int
        Scans scored (those with annotations).
    walking, found : int
        Walking annotations, and those with a detection within the radius.
    standing : int
        Standing annotations (neither counted in recall nor as misses).
    detections, true_detections, near_standing, false_detections : int
        All detections on the scored scans, and their split.
    """

    scans: int
    walking: int
    found: int
    standing: int
    detections: int
    true_detections: int
    near_standing: int
    false_detections: int

    @property
    def recall(self) -> float:
        """Found walking people over walking people (NaN when none walk)."""
        return self.found / self.walking if self.walking else float("nan")

    @property
    def precision(self) -> float:
        """True detections over true plus false ones (near-standing ones left out)."""
        judged = self.true_detections + self.false_detections
        return self.true_detections / judged if judged else float("nan")

    @property
    def false_per_scan(self) -> float:
        """False detections per scored scan."""
        return self.false_detections / self.scans if self.scans else float("nan")

    def as_dict(self) -> dict:
        """The counts and the three rates, for JSON."""
        out = asdict(self)
        out.update(recall=self.recall, precision=self.precision,
                   false_per_scan=self.false_per_scan)
        return out


def _points(a, what: str) -> np.ndarray:
    p = np.asarray(a, dtype=float).reshape(-1, 2) if np.size(a) else np.zeros((0, 2))
    if not np.all(np.isfinite(p)):
        raise GeometryError(f"{what} must be finite (x, y) positions")
    return p


def score_detections(
    detections: Sequence[np.ndarray],
    people: Sequence[np.ndarray],
    walking: Sequence[np.ndarray],
    *,
    radius: float = 0.75,
) -> DetectionScore:
    """Score detections against annotated people, scan by scan.

    Parameters
    ----------
    detections : sequence of (k_i, 2) arrays
        Detected positions per scored scan, in the same frame as ``people``.
    people : sequence of (p_i, 2) arrays
        Annotated positions per scored scan.
    walking : sequence of (p_i,) bool arrays
        Which annotations walk (:func:`label_walking`).
    radius : float
        Match distance, metres (0.75: leg_tracker's CLEAR-MOT scoring).

    Returns
    -------
    DetectionScore
    """
    if not (len(detections) == len(people) == len(walking)):
        raise ParameterError(
            f"detections, people and walking need one entry per scan, got "
            f"{len(detections)}, {len(people)}, {len(walking)}"
        )
    if not (np.isfinite(radius) and radius > 0):
        raise ParameterError(f"radius must be > 0 metres, got {radius!r}")
    counts = dict(walking=0, found=0, standing=0, detections=0, true_detections=0,
                  near_standing=0, false_detections=0)
    for dets, ppl, walk in zip(detections, people, walking):
        d, p = _points(dets, "detections"), _points(ppl, "people")
        w = np.asarray(walk, dtype=bool).reshape(-1)
        if w.shape[0] != p.shape[0]:
            raise ParameterError(f"walking has {w.shape[0]} flags for {p.shape[0]} people")
        near = np.hypot(*(d[:, None, :] - p[None, :, :]).transpose(2, 0, 1)) <= radius
        counts["walking"] += int(w.sum())
        counts["standing"] += int((~w).sum())
        counts["found"] += int((near[:, w].any(axis=0)).sum())
        true = near[:, w].any(axis=1)
        standing_only = ~true & near[:, ~w].any(axis=1)
        counts["detections"] += d.shape[0]
        counts["true_detections"] += int(true.sum())
        counts["near_standing"] += int(standing_only.sum())
        counts["false_detections"] += int((~true & ~standing_only).sum())
    return DetectionScore(scans=len(people), **counts)


def label_walking(
    stamps: np.ndarray,
    ids: np.ndarray,
    positions: np.ndarray,
    *,
    window: float = 0.6,
    min_speed: float = 0.3,
) -> np.ndarray:
    """Label annotations as walking by their speed in the world frame.

    Parameters
    ----------
    stamps : (N,) array of float
        Time of each annotation, seconds.
    ids : (N,) array of int
        The annotated person's id.
    positions : (N, 2) array of float
        Positions in a world-fixed frame (odometry), metres.
    window : float
        Half-width of the time window, seconds; the speed is the least-squares slope of the
        same id's positions within it.
    min_speed : float
        Walking speed threshold, m/s.

    Returns
    -------
    (N,) bool ndarray
        ``True`` where the fitted speed is at least ``min_speed``. An annotation with no other
        sample of its id in the window has no speed and is labelled standing.

    Examples
    --------
    >>> t = np.array([0.0, 0.2, 0.4, 0.0, 0.2])
    >>> ids = np.array([1, 1, 1, 2, 2])
    >>> xy = np.array([[0, 0], [0.2, 0], [0.4, 0], [5, 5], [5.01, 5]])
    >>> label_walking(t, ids, xy).tolist()
    [True, True, True, False, False]
    """
    stamps = np.asarray(stamps, dtype=float).reshape(-1)
    ids = np.asarray(ids).reshape(-1)
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    if not (stamps.shape[0] == ids.shape[0] == positions.shape[0]):
        raise ParameterError("stamps, ids and positions need one row per annotation")
    out = np.zeros(stamps.shape[0], dtype=bool)
    for i in range(stamps.shape[0]):
        sel = (ids == ids[i]) & (np.abs(stamps - stamps[i]) <= window)
        t = stamps[sel]
        if t.size < 2 or np.ptp(t) == 0:
            continue
        tc = t - t.mean()
        velocity = (
            (tc[:, None] * (positions[sel] - positions[sel].mean(axis=0))).sum(0) / (tc**2).sum()
        )
        out[i] = bool(np.hypot(*velocity) >= min_speed)
    return out
