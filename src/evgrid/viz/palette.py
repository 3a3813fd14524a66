"""Colour mapping: grids, labels and ground truth as RGB arrays, and the colour key of each.

Pure NumPy: no matplotlib, no Pillow, no files. The figure modules of :mod:`evgrid.viz` draw
these arrays.

Colours (the paper's, Fig. 1 and 2, plus one for recently free, which the paper never shows):

===================  =============  ==========================================================
cell                 colour         RGB
===================  =============  ==========================================================
unknown              grey           (128, 128, 128)
free                 black          (0, 0, 0)
occupied             purple         (128, 0, 128)
recently occupied    cyan           (0, 255, 255)
recently free        orange         (255, 140, 0): warm, so that it stands apart from cyan,
                                    and bright on the black of free cells around it
moving (truth)       light violet   (205, 150, 235): a cell a moving object covers, in ground
                                    truth only
===================  =============  ==========================================================

Marks drawn over the grids: the robot (or first sensor) gold :data:`ROBOT`, tracked objects
white :data:`TRACK` (with their ids and velocity arrows).

Colours are per frame element (:class:`Palette`): a frame with several obstacle classes gives each
class its own colour and its own "recently" colour. Grids are drawn with rows growing upwards
(y up, x to the right), as rviz shows a map.

The frame ``{free, human, robot, other}`` (:func:`class_palette`, :data:`CLASS_COLORS`,
:data:`CLASS_RECENT`) keeps the paper's pair for "other" (walls and furniture are "other", so a
map looks as in the binary pictures) and gives the two new classes a dark colour when decided and
a bright one when recent, each far from the others' and from the robot's gold marker:

===========  =======================  =================================
element      decided                  recently
===========  =======================  =================================
free         black (0, 0, 0)          orange (255, 140, 0)
human        dark red (170, 30, 30)   pink (255, 70, 190)
robot        blue (40, 80, 210)       green (60, 225, 60)
other        purple (128, 0, 128)     cyan (0, 255, 255)
===========  =======================  =================================

A sensor that reports only "occupied" in such a frame (a laser) says "an obstacle of some class":
its grid is drawn in tan :data:`OBSTACLE` (200, 170, 120), not in the purple of "other".
Class-aware ground truth (:func:`truth_rgb` with such a palette) draws each moving agent in its
class's decided colour (a pushed cart is "other", purple like the furniture), the cells that have
just become a class in its "recently" colour, and the cells just left in orange, so that one
legend reads both the result and the truth.

One colour means one thing: a :class:`Palette`'s colours are distinct, and :meth:`Palette.legend`
names every colour its mapping functions paint. :func:`legend_gaps` says which colours of an
image a legend does not name (the figures record what they drew, and the tests compare).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from evgrid.belief import BINARY, Frame
from evgrid.errors import GeometryError, ParameterError

__all__ = [
    "CLASS_COLORS",
    "CLASS_RECENT",
    "FREE",
    "MOVING",
    "OBSTACLE",
    "OCCUPIED",
    "RECENTLY_FREE",
    "RECENTLY_OCCUPIED",
    "ROBOT",
    "TRACK",
    "UNKNOWN",
    "Palette",
    "class_palette",
    "colours_in",
    "labels_rgb",
    "legend_gaps",
    "occupancy_rgb",
    "state_rgb",
    "truth_rgb",
]

RGB = tuple[int, int, int]

UNKNOWN: RGB = (128, 128, 128)
FREE: RGB = (0, 0, 0)
OCCUPIED: RGB = (128, 0, 128)
RECENTLY_OCCUPIED: RGB = (0, 255, 255)
RECENTLY_FREE: RGB = (255, 140, 0)
MOVING: RGB = (205, 150, 235)
OBSTACLE: RGB = (200, 170, 120)
ROBOT: RGB = (255, 215, 0)
TRACK: RGB = (255, 255, 255)

#: Decided colours of the ``{free, human, robot, other}`` frame's elements.
CLASS_COLORS: dict[str, RGB] = {
    "free": FREE,
    "human": (170, 30, 30),
    "robot": (40, 80, 210),
    "other": OCCUPIED,
}
#: "Recently" colours of the same elements.
CLASS_RECENT: dict[str, RGB] = {
    "free": RECENTLY_FREE,
    "human": (255, 70, 190),
    "robot": (60, 225, 60),
    "other": RECENTLY_OCCUPIED,
}

# Decided / recently colours for obstacle elements a palette is not told about, in turn: the
# paper's pair first, then pairs far from each other and from every colour above.
_FALLBACK: tuple[tuple[RGB, RGB], ...] = (
    (OCCUPIED, RECENTLY_OCCUPIED),
    ((0, 110, 110), (170, 255, 120)),
    ((120, 70, 20), (255, 240, 140)),
    ((0, 60, 140), (140, 200, 255)),
    ((100, 100, 0), (255, 190, 200)),
    ((80, 0, 40), (200, 255, 255)),
    ((0, 90, 30), (255, 160, 90)),
)


@dataclass(frozen=True)
class Palette:
    """Colours of a frame's states: one per element, one per "recently" element, and unknown.

    Attributes
    ----------
    elements : tuple of RGB
        Colour of a cell decided as element ``i``.
    recent : tuple of RGB
        Colour of a cell that has just become element ``i``.
    unknown : RGB
    names : tuple of str
        Element names, for legends.
    moving : RGB
        Ground truth, binary frame: a cell a moving object covers.
    obstacle : RGB or None
        A sensor grid's "occupied" when the frame has several obstacle classes (the sensor does
        not say which); None: the binary frame's occupied colour.

    Raises
    ------
    ParameterError
        If the counts differ, or two meanings share a colour.
    """

    elements: tuple[RGB, ...] = (FREE, OCCUPIED)
    recent: tuple[RGB, ...] = (RECENTLY_FREE, RECENTLY_OCCUPIED)
    unknown: RGB = UNKNOWN
    names: tuple[str, ...] = ("free", "occupied")
    moving: RGB = MOVING
    obstacle: RGB | None = None

    def __post_init__(self) -> None:
        if not (len(self.elements) == len(self.recent) == len(self.names)):
            raise ParameterError(
                f"a palette needs one colour, one recent colour and one name per element, got "
                f"{len(self.elements)}, {len(self.recent)}, {len(self.names)}"
            )
        colours = [tuple(c) for c, _ in self._all()]
        if len(set(colours)) != len(colours):
            twice = sorted({c for c in colours if colours.count(c) > 1})
            raise ParameterError(
                f"a palette gives each meaning its own colour; {twice} are used more than once"
            )

    def _all(self) -> list[tuple[RGB, str]]:
        out = [(self.unknown, "unknown")]
        out += [(c, n) for c, n in zip(self.elements, self.names)]
        out += [(c, f"recently {n}") for c, n in zip(self.recent, self.names)]
        out.append((self.moving, "moving"))
        if self.obstacle is not None:
            out.append((self.obstacle, "obstacle"))
        return out

    @property
    def occupied(self) -> RGB:
        """The colour of a sensor grid's "occupied" (:func:`occupancy_rgb`)."""
        if self.obstacle is not None:
            return self.obstacle
        return self.elements[1] if len(self.elements) > 1 else OCCUPIED

    @classmethod
    def for_frame(
        cls,
        frame: Frame = BINARY,
        colors: Mapping[str, RGB] | None = None,
        recent: Mapping[str, RGB] | None = None,
    ) -> Palette:
        """A palette for ``frame``: the paper's colours for free/occupied, given ones for others.

        Parameters
        ----------
        frame : Frame
        colors, recent : mapping of element name to RGB, optional
            Colours of decided and of recently decided cells. "free" falls back to black /
            orange; the first other element not named to the paper's purple / cyan, later ones
            to further distinct pairs. A frame of more than two elements also gets the
            :data:`OBSTACLE` colour for sensor grids that do not classify.
        """
        colors, recent = dict(colors or {}), dict(recent or {})
        taken = set(colors.values()) | set(recent.values())
        fallback = iter(p for p in _FALLBACK if p[0] not in taken and p[1] not in taken)
        elements, recents = [], []
        for name in frame.elements:
            if name == "free":
                pair = (FREE, RECENTLY_FREE)
            elif name in colors and name in recent:
                pair = (colors[name], recent[name])
            else:
                try:
                    pair = next(fallback)
                except StopIteration:
                    raise ParameterError(
                        f"frame {frame.elements} has more elements than evgrid has colours "
                        f"for; give them colors= and recent="
                    ) from None
            elements.append(colors.get(name, pair[0]))
            recents.append(recent.get(name, pair[1]))
        obstacle = OBSTACLE if len(frame.elements) > 2 else None
        return cls(
            tuple(elements), tuple(recents), UNKNOWN, tuple(frame.elements), MOVING, obstacle
        )

    def legend(self, *, truth: bool = False, sensor_grids: bool = False) -> list[tuple[str, RGB]]:
        """``(label, colour)`` for every colour the mapping functions paint with this palette.

        Parameters
        ----------
        truth : bool
            Also the colours :func:`truth_rgb` adds (binary frame: moving objects).
        sensor_grids : bool
            Also the colour :func:`occupancy_rgb` adds (a frame with obstacle classes: an
            obstacle of unknown class).

        Returns
        -------
        list of (str, RGB)
            Unknown, each element (then the sensor grids' obstacle), each recently element
            (then the truth's moving objects).
        """
        out = [("unknown", self.unknown)]
        out += [(n, c) for n, c in zip(self.names, self.elements)]
        if sensor_grids and self.obstacle is not None:
            out.append(("obstacle, class unknown (laser)", self.obstacle))
        out += [(f"recently {n}", c) for n, c in zip(self.names, self.recent)]
        if truth and len(self.names) <= 2:
            out.append(("moving object (truth)", self.moving))
        return out


def state_rgb(state, dynamic, palette: Palette | None = None) -> np.ndarray:
    """A detector result as an image.

    Parameters
    ----------
    state : (H, W) array_like of int
        -1 unknown, else the element index (``res.state``).
    dynamic : (H, W) array_like of bool
        ``res.dynamic``.
    palette : Palette, optional
        Default: the binary frame's.

    Returns
    -------
    (H, W, 3) ndarray of uint8
        Row 0 is the grid's row 0 (flip it to draw with y up).

    Examples
    --------
    >>> state_rgb([[-1, 0, 1]], [[False, True, True]]).tolist()
    [[[128, 128, 128], [255, 140, 0], [0, 255, 255]]]
    """
    index, table = _state_index(state, dynamic, Palette() if palette is None else palette)
    return table[index]


def _state_index(state, dynamic, palette: Palette) -> tuple[np.ndarray, np.ndarray]:
    """:func:`state_rgb` as a colour table and each cell's row in it.

    Returns
    -------
    index : (H, W) ndarray of intp
    table : (2 * n + 2, 3) ndarray of uint8
        Unknown, the ``n`` elements, unknown again (never flagged), the ``n`` recent colours.
    """
    state = np.asarray(state)
    dynamic = np.asarray(dynamic, dtype=bool)
    if state.shape != dynamic.shape or state.ndim != 2:
        raise GeometryError(f"state {state.shape} and dynamic {dynamic.shape} must be one (H, W)")
    n = len(palette.elements)
    if state.size and (state.min() < -1 or state.max() >= n):
        raise ParameterError(
            f"state values must be -1..{n - 1} for this palette, got {state.min()}..{state.max()}"
        )
    table = np.array(
        [palette.unknown, *palette.elements, palette.unknown, *palette.recent], np.uint8
    )
    index = state.astype(np.intp) + 1 + np.where(dynamic & (state >= 0), n + 1, 0)
    return index, table


def class_palette(frame: Frame) -> Palette:
    """The palette of a frame with obstacle classes: :data:`CLASS_COLORS`, :data:`CLASS_RECENT`.

    Elements not named there fall back as :meth:`Palette.for_frame` says.
    """
    return Palette.for_frame(frame, CLASS_COLORS, CLASS_RECENT)


def labels_rgb(labels, palette: Palette) -> np.ndarray:
    """A label grid (a classifying sensor's) as an image: -1 grey, element ``k`` its colour.

    Parameters
    ----------
    labels : (H, W) array_like of int
        -1 unknown, else a frame element index.
    palette : Palette

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    labels = np.asarray(labels)
    if labels.ndim != 2:
        raise GeometryError(f"a label grid must be (H, W), got shape {labels.shape}")
    return state_rgb(labels, np.zeros(labels.shape, dtype=bool), palette)


def occupancy_rgb(grid, palette: Palette | None = None) -> np.ndarray:
    """A sensor grid (OccupancyGrid values) as an image: -1 grey, 0 black, 100 occupied, blends.

    Parameters
    ----------
    grid : (H, W) array_like of int
    palette : Palette, optional
        Its :attr:`Palette.occupied` colour draws 100: purple in the binary frame, tan
        (:data:`OBSTACLE`) in a frame with obstacle classes.

    Returns
    -------
    (H, W, 3) ndarray of uint8
        Values 1..99 blend linearly between free and occupied.
    """
    g = np.asarray(grid)
    if g.ndim != 2:
        raise GeometryError(f"an occupancy grid must be (H, W), got shape {g.shape}")
    palette = Palette() if palette is None else palette
    p = np.clip(g, 0, 100)[..., None] / 100.0
    rgb = (1.0 - p) * np.array(palette.elements[0]) + p * np.array(palette.occupied)
    rgb = np.where((g < 0)[..., None], np.array(palette.unknown), rgb)
    return np.rint(rgb).astype(np.uint8)


def truth_rgb(truth, palette: Palette | None = None) -> np.ndarray:
    """Ground truth (:class:`evgrid.sim.GroundTruth`) as an image in the same colour code.

    Parameters
    ----------
    truth : evgrid.sim.GroundTruth
    palette : Palette, optional
        With a palette of more than two elements (:func:`class_palette`), the agents are drawn
        by class: each in its class's colour, the cells that have just become a class
        (:meth:`~evgrid.sim.GroundTruth.entered_by`) in its "recently" colour.

    Returns
    -------
    (H, W, 3) ndarray of uint8
        Binary: free black, static purple, moving light violet, entered cyan, left orange.
    """
    palette = Palette() if palette is None else palette
    names = palette.names
    free = names.index("free") if "free" in names else 0
    obstacle = 1 if free == 0 else 0
    rgb = np.zeros(truth.static.shape + (3,), np.uint8)
    rgb[...] = palette.elements[free]
    if len(names) <= 2:
        rgb[truth.static] = palette.elements[obstacle]
        rgb[truth.moving] = palette.moving
        rgb[truth.entered] = palette.recent[obstacle]
        rgb[truth.left] = palette.recent[free]
        return rgb
    other = names.index("other") if "other" in names else obstacle
    rgb[truth.static] = palette.elements[other]
    for k, name in enumerate(names):
        if k != free:
            rgb[truth.moving_by(name)] = palette.elements[k]
    for k, name in enumerate(names):
        if k != free:
            rgb[truth.entered_by(name)] = palette.recent[k]
    rgb[truth.left] = palette.recent[free]
    return rgb


def colours_in(image) -> set[RGB]:
    """The distinct colours of an (..., 3) uint8 image.

    Examples
    --------
    >>> sorted(colours_in(np.array([[[0, 0, 0], [9, 9, 9], [0, 0, 0]]], np.uint8)))
    [(0, 0, 0), (9, 9, 9)]
    """
    flat = np.asarray(image, np.uint8).reshape(-1, 3)
    if not len(flat):
        return set()
    packed = np.unique((flat[:, 0].astype(np.uint32) << 16) | (flat[:, 1].astype(np.uint32) << 8)
                       | flat[:, 2])
    return {(int(v >> 16), int((v >> 8) & 255), int(v & 255)) for v in packed}


def legend_gaps(used: Iterable[Sequence[int]], legend: Iterable[tuple[str, Sequence[int]]]
                ) -> list[RGB]:
    """The colours in ``used`` that no legend entry shows, sorted.

    Parameters
    ----------
    used : iterable of RGB
    legend : iterable of (str, RGB)

    Examples
    --------
    >>> legend_gaps([(0, 0, 0), (1, 2, 3)], [("free", (0, 0, 0))])
    [(1, 2, 3)]
    """
    shown = {_rgb3(c) for _, c in legend}
    return sorted({_rgb3(c) for c in used} - shown)


def _rgb3(colour: Sequence[int]) -> RGB:
    return (int(colour[0]), int(colour[1]), int(colour[2]))
