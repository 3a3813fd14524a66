"""A classifying camera: which class it reports for what it sees, drawn from a confusion matrix.

A laser cannot classify: its grid says only free or occupied, and "occupied" becomes the union of
the obstacle classes (:func:`evgrid.sensors.occupancy_to_masses`). A camera with a classifier
reports one class per cell it sees occupied, as a label grid (-1 unknown, ``k`` the index of a
frame element, the "free" element for cells its beams cross), which
:func:`evgrid.sensors.labels_to_masses` turns into masses. Dempster's rule then refines the
laser's union with the camera's class: ``m({human, robot, other}) = 0.95`` and
``m({human}) = 0.95`` fuse into ``m({human}) = 0.95``, ``m({human, robot, other}) = 0.0475``,
``m(Omega) = 0.0025`` with no conflict, and nothing is invented about how the laser's mass splits
between the classes.

**The classifier's mistakes.** A :class:`Classifier` labels each *object* it sees (an agent or a
static object), once per step and per sensor: the reported class is drawn from the confusion
matrix row of the object's true class, and every cell of the object the camera's beams hit gets
that label, as an object detector labels a whole detection. The draws come from their own seeded
stream, so a scenario with a perfect classifier sees exactly the same scans as with a noisy one.

The default matrix (:data:`DEFAULT_CONFUSION`; rows: true class, columns: reported class, in the
order human, robot, other):

=========  =====  =====  =====
true       human  robot  other
=========  =====  =====  =====
human      0.90   0.04   0.06
robot      0.04   0.92   0.04
other      0.03   0.03   0.94
=========  =====  =====  =====

"other" is everything that is neither a human nor a robot: walls and furniture as well as a cart.
The numbers are of the order a person detector on RGB-D data reaches indoors; they are a choice
for the simulation, not a measurement.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan

__all__ = ["DEFAULT_CLASSES", "DEFAULT_CONFUSION", "Classifier", "label_grid"]

#: The classes of :data:`DEFAULT_CONFUSION`, in its row and column order.
DEFAULT_CLASSES = ("human", "robot", "other")

#: Rows: true class, columns: reported class (:data:`DEFAULT_CLASSES` order); rows sum to 1.
DEFAULT_CONFUSION = np.array(
    [
        [0.90, 0.04, 0.06],
        [0.04, 0.92, 0.04],
        [0.03, 0.03, 0.94],
    ]
)
DEFAULT_CONFUSION.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Classifier:
    """What class a camera reports for an object of each true class.

    Attributes
    ----------
    classes : tuple of str
        The classes it knows, in the order of the matrix's rows and columns.
    confusion : (K, K) ndarray of float
        ``confusion[i, j]`` is the probability that an object of class ``classes[i]`` is
        reported as ``classes[j]``; every row sums to 1.

    Examples
    --------
    >>> c = Classifier.perfect()
    >>> c.report(["robot", "human"], np.random.default_rng(0)).tolist()
    [1, 0]
    """

    classes: tuple[str, ...] = DEFAULT_CLASSES
    confusion: np.ndarray = field(default_factory=lambda: DEFAULT_CONFUSION)

    def __post_init__(self) -> None:
        classes = tuple(self.classes)
        if not classes or len(set(classes)) != len(classes) or not all(
            isinstance(c, str) and c for c in classes
        ):
            raise ParameterError(f"classifier classes must be distinct names, got {classes!r}")
        matrix = np.array(self.confusion, dtype=np.float64)
        k = len(classes)
        if matrix.shape != (k, k):
            raise ParameterError(
                f"the confusion matrix of {k} classes must be {k} x {k}, got shape {matrix.shape}"
            )
        if not np.isfinite(matrix).all() or (matrix < 0).any():
            raise ParameterError("confusion matrix entries must be finite and >= 0")
        sums = matrix.sum(axis=1)
        if not np.allclose(sums, 1.0, atol=1e-9):
            raise ParameterError(
                f"every row of the confusion matrix must sum to 1, got sums {sums.tolist()}"
            )
        matrix.setflags(write=False)
        object.__setattr__(self, "classes", classes)
        object.__setattr__(self, "confusion", matrix)

    @classmethod
    def perfect(cls, classes: Sequence[str] = DEFAULT_CLASSES) -> Classifier:
        """A classifier that is always right (the identity matrix)."""
        return cls(tuple(classes), np.eye(len(classes)))

    def index(self, kind: str) -> int:
        """Row of class ``kind``."""
        try:
            return self.classes.index(kind)
        except ValueError:
            raise ParameterError(
                f"the classifier knows {', '.join(self.classes)}; an object of class {kind!r} "
                "cannot be classified"
            ) from None

    def report(self, kinds: Sequence[str], rng: np.random.Generator) -> np.ndarray:
        """Draw the reported class of each object, one draw per object.

        Parameters
        ----------
        kinds : sequence of str
            True class of each object.
        rng : numpy.random.Generator

        Returns
        -------
        (M,) ndarray of int64
            Index into :attr:`classes` of each object's reported class.
        """
        rows = np.array([self.index(k) for k in kinds], dtype=np.int64)
        if len(rows) == 0:
            return rows
        cumulative = np.cumsum(self.confusion, axis=1)[rows]
        u = rng.random(len(rows))
        reported = np.count_nonzero(cumulative <= u[:, None], axis=1)
        return np.minimum(reported, len(self.classes) - 1)


def label_grid(
    occupancy: np.ndarray,
    scan: Scan,
    pose: tuple[float, float, float],
    geometry: GridGeometry,
    beam_labels: np.ndarray,
    *,
    free_label: int,
) -> np.ndarray:
    """A classifying sensor's label grid from its scan grid and the label of each beam's return.

    Parameters
    ----------
    occupancy : (H, W) ndarray of int8
        The scan through :func:`evgrid.sensors.scan_to_grid` (-1 / 0 / 100).
    scan : Scan
        The scan itself (its returns say which cell each beam marked occupied).
    pose : (float, float, float)
        The sensor's ``(x, y, yaw)``.
    geometry : GridGeometry
    beam_labels : (N,) ndarray of int
        The frame element the classifier reports for each beam's return (-1: none).
    free_label : int
        The frame element of free cells.

    Returns
    -------
    (H, W) ndarray of int8
        -1 unknown, ``free_label`` where the scan grid is free, the return's label where it is
        occupied. The occupied cell of a return is the one that contains its end point, as
        :func:`~evgrid.sensors.scan_to_grid` marks it; where beams of two labels end in one cell,
        the later beam's label is kept. An occupied cell no labelled return ends in stays -1.
    """
    occupancy = np.asarray(occupancy)
    if occupancy.shape != geometry.shape:
        raise GeometryError(f"scan grid has shape {occupancy.shape}, geometry {geometry.shape}")
    labels = np.asarray(beam_labels)
    if labels.shape != scan.ranges.shape:
        raise GeometryError(f"{labels.shape[0]} beam labels for a scan of {len(scan.ranges)} beams")
    out = np.where(occupancy == 0, free_label, -1).astype(np.int8)
    r = scan.ranges
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(r) & (r >= scan.range_min) & (r < scan.range_max) & (labels >= 0)
    if not valid.any():
        return out
    angle = pose[2] + scan.angle_min + np.arange(len(r))[valid] * scan.angle_increment
    x = pose[0] + r[valid] * np.cos(angle)
    y = pose[1] + r[valid] * np.sin(angle)
    rows, cols = geometry.world_to_cell(x, y)
    inside = geometry.contains(rows, cols)
    rows, cols, lab = rows[inside], cols[inside], labels[valid][inside]
    marked = occupancy[rows, cols] == 100
    out[rows[marked], cols[marked]] = lab[marked]
    return out
