"""What a figure drew, read back from matplotlib, so that a test can compare colours and legend.

Every figure of :mod:`evgrid.viz` reports a :class:`FigureRecord`, read back from the matplotlib
figure after drawing: the colours in its data areas (image pixels in view, lines, markers,
patches) and the colours of its legend's marks, so that a test can check that every colour has a
legend entry (:meth:`FigureRecord.gaps`). Marks that carry their own text (a scale bar, a
labelled time line) are left out of the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from evgrid.viz._backend import _LABELLED
from evgrid.viz.palette import RGB, colours_in, legend_gaps

__all__ = ["FigureRecord", "record_of"]


@dataclass(frozen=True)
class FigureRecord:
    """What a figure shows, read back from it after drawing.

    Attributes
    ----------
    size : (int, int)
        Width and height in pixels.
    legend : tuple of (str, RGB)
        Each legend entry's label and the colours of its mark (one entry per colour).
    used : tuple of RGB
        Colours drawn in the data areas: pixels of RGB images inside the axes' limits, the
        listed colours of categorical images, lines, markers and patches.
    colourbars : tuple of str
        Labels of the colour bars that explain the colour-mapped images and markers.
    unexplained : tuple of str
        Colour-mapped artists with no colour bar (empty in a readable figure).
    titles : tuple of str
        The figure's title, then each panel's.
    """

    size: tuple[int, int]
    legend: tuple[tuple[str, RGB], ...]
    used: tuple[RGB, ...]
    colourbars: tuple[str, ...] = ()
    unexplained: tuple[str, ...] = ()
    titles: tuple[str, ...] = ()

    def gaps(self) -> list[RGB]:
        """Colours drawn that no legend entry shows."""
        return legend_gaps(self.used, self.legend)

    def merged(self, other: FigureRecord) -> FigureRecord:
        """The record of two frames of one animation: the union of what both drew."""
        legend = tuple(dict.fromkeys(self.legend + other.legend))
        return FigureRecord(
            self.size if self.size == other.size else (-1, -1),
            legend,
            tuple(sorted(set(self.used) | set(other.used))),
            tuple(dict.fromkeys(self.colourbars + other.colourbars)),
            tuple(dict.fromkeys(self.unexplained + other.unexplained)),
            self.titles + other.titles,
        )


def _rgb(colour) -> RGB:
    from matplotlib.colors import to_rgba

    r, g, b, _ = to_rgba(colour)
    return (int(r * 255 + 0.5), int(g * 255 + 0.5), int(b * 255 + 0.5))


def _visible(colour) -> bool:
    from matplotlib.colors import to_rgba

    return to_rgba(colour)[3] > 0


def _line_colours(line) -> list[RGB]:
    out = []
    if line.get_linestyle() not in ("None", "none", "", " ") and line.get_linewidth() > 0:
        out.append(_rgb(line.get_color()))
    if line.get_marker() not in (None, "None", "none", "", " "):
        face = line.get_markerfacecolor()
        if _visible(face):
            out.append(_rgb(face))
        elif _visible(line.get_markeredgecolor()):
            out.append(_rgb(line.get_markeredgecolor()))
    return out


def _collection_colours(coll) -> list[RGB]:
    faces = [c for c in np.atleast_2d(coll.get_facecolor()) if len(c) and c[3] > 0]
    if faces:
        return [_rgb(c) for c in faces]
    return [_rgb(c) for c in np.atleast_2d(coll.get_edgecolor()) if len(c) and c[3] > 0]


def _image_colours(ax, im) -> list[RGB]:
    """Colours of an image's pixels inside the axes' limits (RGB or a small listed colour map)."""
    data = np.ma.asarray(im.get_array())
    x0, x1, y0, y1 = im.get_extent()
    h, w = data.shape[:2]
    (lx0, lx1), (ly0, ly1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    c0 = int(np.clip(math.floor((lx0 - x0) / (x1 - x0) * w), 0, w))
    c1 = int(np.clip(math.ceil((lx1 - x0) / (x1 - x0) * w), 0, w))
    r0 = int(np.clip(math.floor((ly0 - y0) / (y1 - y0) * h), 0, h))
    r1 = int(np.clip(math.ceil((ly1 - y0) / (y1 - y0) * h), 0, h))
    if im.origin != "lower":
        r0, r1 = h - r1, h - r0
    data = data[r0:r1, c0:c1]
    if data.ndim == 3:
        return sorted(colours_in(np.asarray(data)[..., :3]))
    if not _categorical(im.get_cmap()):
        return []
    rgba = im.get_cmap()(im.norm(np.unique(data.compressed())))
    return sorted({_rgb(c) for c in np.atleast_2d(rgba) if c[3] > 0})


def _categorical(cmap) -> bool:
    """A colour map of a few listed colours (a legend's), not a colour scale (a colour bar's)."""
    from matplotlib.colors import ListedColormap

    return isinstance(cmap, ListedColormap) and cmap.N <= 16


def _legend_entries(legend) -> list[tuple[str, RGB]]:
    from matplotlib.collections import Collection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    out = []
    for handle, text in zip(legend.legend_handles, legend.get_texts()):
        label = text.get_text()
        if isinstance(handle, Line2D):
            colours = _line_colours(handle)
        elif isinstance(handle, Patch):
            colours = [_rgb(handle.get_facecolor())] if handle.get_fill() else [
                _rgb(handle.get_edgecolor())]
        elif isinstance(handle, Collection):
            colours = _collection_colours(handle)
        else:
            colours = []
        out += [(label, c) for c in dict.fromkeys(colours)]
    return out


def record_of(fig, *, draw: bool = True) -> FigureRecord:
    """Read back what ``fig`` shows (:class:`FigureRecord`), drawing it first unless told not to."""
    from matplotlib.contour import ContourSet

    if draw:
        fig.canvas.draw()
    width, height = fig.canvas.get_width_height()
    used: set[RGB] = set()
    legend: list[tuple[str, RGB]] = []
    bars: list[str] = []
    unexplained: list[str] = []

    def mapped(artist, what: str) -> None:
        bar = getattr(artist, "colorbar", None)
        if bar is None:
            unexplained.append(what)
        else:
            bars.append(bar.ax.get_ylabel() or bar.ax.get_xlabel())

    for leg in fig.legends:
        legend += _legend_entries(leg)
    for ax in fig.axes:
        if getattr(ax, "_colorbar", None) is not None:
            continue
        if ax.get_legend() is not None:
            legend += _legend_entries(ax.get_legend())
        for im in ax.get_images():
            if np.ndim(im.get_array()) == 2 and not _categorical(im.get_cmap()):
                mapped(im, f"image in {ax.get_title()!r}")
            else:
                used.update(_image_colours(ax, im))
        for line in ax.get_lines():
            if line.get_gid() != _LABELLED and line.get_visible() and len(line.get_xdata()):
                used.update(_line_colours(line))
        for coll in ax.collections:
            if coll.get_gid() == _LABELLED or not coll.get_visible():
                continue
            if isinstance(coll, ContourSet):  # drawn in fixed colours, its levels aside
                used.update(_rgb(c) for c in np.atleast_2d(coll.get_edgecolor()) if c[3] > 0)
            elif coll.get_array() is not None:
                mapped(coll, f"markers in {ax.get_title()!r}")
            else:
                used.update(_collection_colours(coll))
        for patch in ax.patches:
            if patch.get_gid() != _LABELLED and patch.get_visible():
                face = patch.get_facecolor()
                used.add(_rgb(face) if patch.get_fill() and _visible(face)
                         else _rgb(patch.get_edgecolor()))
    titles = [fig._suptitle.get_text()] if fig._suptitle is not None else []
    titles += [ax.get_title() for ax in fig.axes if ax.get_title()]
    return FigureRecord(
        (int(width), int(height)),
        tuple(dict.fromkeys(legend)),
        tuple(sorted(used)),
        tuple(dict.fromkeys(bars)),
        tuple(unexplained),
        tuple(t for t in titles if t),
    )

