"""Figures: side-by-side grid panels, animated GIFs, conflict-pair plots, a run at a glance.

The only module of evgrid that imports matplotlib, and it does so lazily, inside the functions
that draw, with the non-interactive Agg backend: ``import evgrid`` never pulls it in. The colours
come from :mod:`evgrid.viz.palette`; files are written through :func:`evgrid.io.files.atomic_write`.

Every figure reports what it drew as a :class:`FigureRecord`, read back from the matplotlib figure
after drawing: the colours in its data areas (image pixels in view, lines, markers, patches) and
the colours of its legend's marks, so that a test can check that every colour has a legend entry
(:meth:`FigureRecord.gaps`). Marks that carry their own text (a scale bar, a labelled time line)
are left out of the record.

Sizes, in pixels: a frame of ``evgrid run``'s ``run.gif`` is :data:`RUN_FRAME_SIZE`
(720 x 780), its ``summary.png`` :data:`SUMMARY_SIZE` (1280 x 520).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evgrid.errors import GeometryError, ParameterError
from evgrid.viz.palette import (
    FREE,
    OCCUPIED,
    RECENTLY_FREE,
    RECENTLY_OCCUPIED,
    RGB,
    ROBOT,
    TRACK,
    UNKNOWN,
    Palette,
    colours_in,
    legend_gaps,
    state_rgb,
)

__all__ = [
    "RUN_FRAME_SIZE",
    "RUN_MAX_CELLS",
    "SUMMARY_SIZE",
    "FigureRecord",
    "FrameRenderer",
    "RunRenderer",
    "RunStep",
    "View",
    "plot_conflict_pairs",
    "record_of",
    "run_frame",
    "save_gif",
    "save_image",
    "save_panels",
    "save_png",
    "save_run_gif",
    "save_run_summary",
    "view_of",
]

#: (width, height) in pixels of one frame of ``run.gif`` (:class:`RunRenderer`).
RUN_FRAME_SIZE = (720, 780)
#: Largest window side, in cells, that a frame of ``run.gif`` shows cell by cell (:class:`RunStep`).
RUN_MAX_CELLS = 576
#: (width, height) in pixels of ``summary.png`` (:func:`save_run_summary`).
SUMMARY_SIZE = (1280, 520)

# A mark with this gid explains itself (a scale bar, a labelled line): not a legend matter.
_LABELLED = "evgrid-labelled"


def _mpl(rgb: Sequence[int]) -> tuple[float, float, float]:
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0)


def _write(path, data: bytes) -> None:
    from evgrid.io.files import atomic_write

    atomic_write(Path(path), data)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------------------------
# What a figure drew
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _png_bytes(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def save_png(path, rgb: np.ndarray, *, scale: int = 1) -> None:
    """Write an (H, W, 3) uint8 grid image as PNG (atomically), rows drawn bottom-up (y up).

    Parameters
    ----------
    path : str or Path
    rgb : (H, W, 3) ndarray of uint8
        In grid order (row 0 = smallest y).
    scale : int
        Each cell becomes ``scale x scale`` pixels.
    """
    img = np.asarray(rgb, dtype=np.uint8)[::-1]
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    _write(path, _png_bytes(img))


def save_image(path, pixels: np.ndarray) -> None:
    """Write display-oriented pixels (as :meth:`FrameRenderer.render` gives) as PNG, atomically."""
    _write(path, _png_bytes(pixels))


def _fixed_palette(colours: Sequence[RGB]) -> Any:
    """A GIF palette holding ``colours`` exactly, plus greys and tints for text and edges."""
    from PIL import Image

    exact = list(dict.fromkeys((int(r), int(g), int(b)) for r, g, b in (*colours, (255, 255, 255))))
    extra = [(v, v, v) for v in range(0, 256, 9)]
    for r, g, b in exact:  # halfway to white and to black: antialiased edges
        extra.append(((r + 255) // 2, (g + 255) // 2, (b + 255) // 2))
        extra.append((r // 2, g // 2, b // 2))
    # Pillow maps pixels through a coarse colour cache: an extra entry close to an exact colour
    # could take that colour's pixels, so none may come within 12 of one.
    table = list(exact)
    for c in extra:
        if all(max(abs(a - b) for a, b in zip(c, e)) > 12 for e in table):
            table.append(c)
    table = table[:256]
    flat = [v for c in table for v in c] + [0] * (3 * (256 - len(table)))
    image = Image.new("P", (1, 1))
    image.putpalette(flat)
    return image


def _gif_image(frame: np.ndarray, palette_image=None):
    from PIL import Image

    image = Image.fromarray(np.asarray(frame, np.uint8))
    if palette_image is None:
        return image.convert("P", palette=Image.Palette.ADAPTIVE, colors=64)
    return image.quantize(palette=palette_image, dither=Image.Dither.NONE)


def _gif_bytes(images: list, fps: float) -> bytes:
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000.0 / fps),
        loop=0,
        optimize=False,
    )
    return buf.getvalue()


def save_gif(
    path, frames: Sequence[np.ndarray], *, fps: float = 5.0, colours: Sequence[RGB] = ()
) -> None:
    """Write images (each (H, W, 3) uint8, display orientation) as a looping GIF, atomically.

    Parameters
    ----------
    path : str or Path
    frames : sequence of (H, W, 3) ndarray of uint8
    fps : float
    colours : sequence of RGB, optional
        Colours kept exactly (a legend's): the frames are mapped, without dithering, onto one
        palette of these plus greys and their tints. Default: 64 adaptive colours per frame.
    """
    if not frames:
        raise ParameterError("a GIF needs at least one frame")
    palette_image = _fixed_palette(colours) if len(colours) else None
    _write(path, _gif_bytes([_gif_image(f, palette_image) for f in frames], fps))


# --------------------------------------------------------------------------------------------
# Panels of grids
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class View:
    """Which part of the grid a panel shows, and what is drawn over it (metres)."""

    extent: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max of the whole grid
    window: tuple[float, float, float, float] | None = None  # the part shown; None: everything
    robot: tuple[float, float] | None = None
    outline: np.ndarray | None = None  # (H, W) bool: region outlined (the scored cells)
    labels: tuple[tuple[str, float, float], ...] = ()  # (text, x, y) on result / truth panels


def view_of(scenario, *, margin: float = 1.0, labels: bool = True) -> View:
    """The view of a simulated scenario: its sensors' common field of view plus ``margin`` metres.

    Parameters
    ----------
    scenario : evgrid.sim.Scenario
    margin : float
        Metres added around the field of view's bounding box (the robot is always inside).
    labels : bool
        Label the scenario's named cells (the paper's cells 1-4).
    """
    geometry = scenario.geometry
    scored = scenario.scored_cells()
    rows, cols = np.nonzero(scored)
    x0, y0 = geometry.origin
    res = geometry.resolution
    xs = [x0 + cols.min() * res, x0 + (cols.max() + 1) * res, scenario.robot[0]]
    ys = [y0 + rows.min() * res, y0 + (rows.max() + 1) * res, scenario.robot[1]]
    window: tuple[float, float, float, float] = (
        min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin)
    if scenario.window is not None:
        x_min, x_max, y_min, y_max = (float(v) for v in scenario.window)
        window = (x_min, x_max, y_min, y_max)
    # square, so that cells stay square in square panels
    cx, cy = 0.5 * (window[0] + window[1]), 0.5 * (window[2] + window[3])
    half = 0.5 * max(window[1] - window[0], window[3] - window[2])
    window = (cx - half, cx + half, cy - half, cy + half)
    names: tuple[tuple[str, float, float], ...] = ()
    if labels:
        names = tuple(
            (name, *(float(v) for v in geometry.cell_to_world(r, c)))
            for name, (r, c) in scenario.key_cells.items()
        )
    return View(
        extent=geometry.extent, window=window, robot=scenario.robot, outline=scored, labels=names
    )


def _label_positions(labels, distance: float = 0.6):
    """Place labels ``distance`` metres from their centroid, so that neighbours do not overlap."""
    if not labels:
        return []
    xy = np.array([(x, y) for _, x, y in labels])
    centre = xy.mean(axis=0)
    out = []
    for k, (text, x, y) in enumerate(labels):
        d = np.array((x, y)) - centre
        norm = np.hypot(*d)
        angle = math.atan2(d[1], d[0]) if norm > 1e-9 else 2 * math.pi * k / len(labels)
        out.append((text, x, y, x + distance * math.cos(angle), y + distance * math.sin(angle)))
    return out



def _patches(entries: Sequence[tuple[str, RGB]]) -> list:
    from matplotlib.patches import Patch

    return [Patch(facecolor=_mpl(c), edgecolor="0.5", label=n) for n, c in entries]


def _robot_handle(label: str):
    from matplotlib.lines import Line2D

    return Line2D([], [], color=_mpl(ROBOT), marker="o", markersize=7, ls="none",
                  markeredgecolor="k", markeredgewidth=0.5, label=label)


def _outline_handle():
    from matplotlib.lines import Line2D

    return Line2D([], [], color="white", lw=1.2, ls=":", label="scored cells (both sensors see)")


def _on_black():
    """A legend handler drawing a line mark on a black swatch (for white marks)."""
    from matplotlib.legend_handler import HandlerLine2D
    from matplotlib.patches import Rectangle

    class OnBlack(HandlerLine2D):
        def legend_artist(self, legend, orig_handle, fontsize, handlebox):
            handlebox.add_artist(Rectangle(
                (-handlebox.xdescent, -handlebox.ydescent), handlebox.width, handlebox.height,
                facecolor="black", edgecolor="0.5", lw=0.8, transform=handlebox.get_transform()))
            return super().legend_artist(legend, orig_handle, fontsize, handlebox)

    return OnBlack()


def _legend(fig, handles: list, *, ncol: int, fontsize: float = 8, **kwargs) -> None:
    """A legend under the panels that reads row by row (matplotlib fills columns first)."""
    from matplotlib.lines import Line2D

    rows = math.ceil(len(handles) / ncol)
    ordered = [handles[r * ncol + c] for c in range(ncol) for r in range(rows)
               if r * ncol + c < len(handles)]
    white = [h for h in ordered if isinstance(h, Line2D) and _line_colours(h)
             and _line_colours(h)[0] == TRACK]
    fig.legend(handles=ordered, ncol=ncol, fontsize=fontsize, frameon=False, handlelength=1.6,
               columnspacing=1.2, borderaxespad=0.3, handler_map={h: _on_black() for h in white},
               **kwargs)


class FrameRenderer:
    """Draw rows of side-by-side grid panels with one reused matplotlib figure (fast for GIFs).

    The legend shows the given colours and, when drawn, the robot's marker and the outline of
    the scored cells. After each :meth:`render`, :attr:`record` holds what that frame drew.

    Parameters
    ----------
    titles : sequence of sequence of str
        One row of panel titles per figure row, e.g. ``[["laser", "camera", "result", "truth"]]``.
    view : View
    legend : sequence of (str, RGB)
        Colour key drawn under the panels (:meth:`Palette.legend`).
    panel_inches : float
        Size of one panel.
    dpi : int
    label_panels : sequence of int
        Column indices whose panels get the view's labels and outline.
    """

    def __init__(
        self,
        titles: Sequence[Sequence[str]],
        view: View,
        *,
        legend: Sequence[tuple[str, RGB]] = (),
        panel_inches: float = 3.2,
        dpi: int = 100,
        label_panels: Sequence[int] = (),
    ) -> None:
        plt = _pyplot()
        from matplotlib.patches import Circle

        rows, cols = len(titles), max(len(r) for r in titles)
        handles = _patches(legend)
        if view.robot is not None:
            handles.append(_robot_handle("robot (sensors)"))
        if label_panels and view.outline is not None:
            handles.append(_outline_handle())
        rows_needed = math.ceil(len(handles) / max(1, int(cols * panel_inches / 1.75)))
        ncol = max(1, math.ceil(len(handles) / max(1, rows_needed)))
        legend_h = 0.25 + 0.24 * rows_needed if handles else 0.0
        self.fig = plt.figure(
            figsize=(cols * panel_inches, rows * (panel_inches + 0.35) + 0.4 + legend_h), dpi=dpi
        )
        self.fig.patch.set_facecolor("white")
        self.view = view
        self.images: list = []
        self.titles: list = []
        self.record: FigureRecord | None = None
        bottom = (legend_h + 0.05) / self.fig.get_figheight()
        top = 1.0 - 0.45 / self.fig.get_figheight()
        grid = self.fig.add_gridspec(
            rows, cols, left=0.01, right=0.99, bottom=bottom, top=top, wspace=0.04, hspace=0.18
        )
        blank = np.zeros((2, 2, 3), np.uint8)
        for r, row in enumerate(titles):
            for c, title in enumerate(row):
                ax = self.fig.add_subplot(grid[r, c])
                im = ax.imshow(blank, origin="lower", extent=view.extent, interpolation="nearest")
                if view.window is not None:
                    ax.set_xlim(view.window[0], view.window[1])
                    ax.set_ylim(view.window[2], view.window[3])
                ax.set_xticks([])
                ax.set_yticks([])
                self.titles.append(ax.set_title(title, fontsize=9))
                if view.robot is not None:
                    ax.add_patch(Circle(view.robot, 0.18, facecolor=_mpl(ROBOT), edgecolor="k",
                                        lw=0.5, zorder=3))
                if c in label_panels:
                    self._label(ax)
                self.images.append(im)
        self.suptitle = self.fig.suptitle(
            "", fontsize=10, y=1.0 - 0.12 / self.fig.get_figheight(), va="top"
        )
        if handles:
            _legend(self.fig, handles, ncol=ncol, loc="lower center")

    def _label(self, ax) -> None:
        """The view's outline (scored cells) and cell labels on one panel."""
        import matplotlib.patheffects as effects

        view = self.view
        if view.outline is not None:
            x0, x1, y0, y1 = view.extent
            h, w = view.outline.shape
            xs = np.linspace(x0, x1, w + 1)
            ys = np.linspace(y0, y1, h + 1)
            xc, yc = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
            ax.contour(xc, yc, view.outline.astype(float), levels=[0.5], colors=["white"],
                       linewidths=0.6, linestyles="dotted")
        for text, x, y, tx, ty in _label_positions(view.labels):
            ax.annotate(
                text, (x, y), xytext=(tx, ty), color="white", fontsize=8, weight="bold",
                zorder=4, ha="center", va="center",
                arrowprops={"arrowstyle": "-", "color": "white", "lw": 0.6},
                path_effects=[effects.withStroke(linewidth=2, foreground="k")],
            )

    def render(
        self, panels: Sequence[np.ndarray], *, title: str = "", titles: Sequence[str] | None = None
    ) -> np.ndarray:
        """Draw the panels (each (H, W, 3) uint8 in grid order) and return the figure's pixels.

        Returns
        -------
        (Hf, Wf, 3) ndarray of uint8
            Also sets :attr:`record`.
        """
        if len(panels) != len(self.images):
            raise ParameterError(
                f"this renderer draws {len(self.images)} panels, got {len(panels)}"
            )
        for im, rgb in zip(self.images, panels):
            im.set_data(np.asarray(rgb, np.uint8))
        if titles is not None:
            for t, text in zip(self.titles, titles):
                t.set_text(text)
        self.suptitle.set_text(title)
        self.record = record_of(self.fig)
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def legend_colours(self) -> list[RGB]:
        """The colours of the legend's marks (for :func:`save_gif`'s exact palette)."""
        return [c for leg in self.fig.legends for _, c in _legend_entries(leg)]

    def close(self) -> None:
        _pyplot().close(self.fig)


def save_panels(
    path,
    panels: Sequence[Sequence[np.ndarray]],
    titles: Sequence[Sequence[str]],
    view: View,
    *,
    title: str = "",
    legend: Sequence[tuple[str, RGB]] = (),
    label_panels: Sequence[int] = (),
    panel_inches: float = 3.2,
    dpi: int = 100,
) -> FigureRecord:
    """Draw rows of side-by-side panels (laser grid, camera grid, result, ground truth) to a PNG.

    Parameters
    ----------
    path : str or Path
    panels : sequence of sequence of (H, W, 3) ndarray of uint8
        One row of images per figure row, in grid order.
    titles : sequence of sequence of str
        Same layout as ``panels``.
    view : View
    title : str
    legend : sequence of (str, RGB)
    label_panels : sequence of int
        Columns that get the view's labels and outline.

    Returns
    -------
    FigureRecord
        What the picture shows.
    """
    renderer = FrameRenderer(
        titles, view, legend=legend, label_panels=label_panels, panel_inches=panel_inches, dpi=dpi
    )
    try:
        pixels = renderer.render([p for row in panels for p in row], title=title)
        record = renderer.record
    finally:
        renderer.close()
    save_image(path, pixels)
    assert record is not None
    return record



def plot_conflict_pairs(
    path,
    cell_traces: Mapping[str, np.ndarray],
    evolution_samples: Mapping[str, np.ndarray],
    thresholds,
    *,
    dt: float = 1.0,
    key_steps: Mapping[str, int] | None = None,
    title: str = "",
) -> None:
    """Plot the conflict pairs of named cells over time and the evolution of all scored events.

    Left (if ``cell_traces`` is not empty), one panel per named cell: the perception pair (eq. 7,
    dotted), the temporal pair (eq. 10, dashed) and their evolution (eq. 11, solid), both
    components, with delta. Right: the evolution pairs of decided cells in the scored region,
    grouped by ground truth (entered, left, no event), each distinct value drawn once with a size
    and a label for how many cells had it, and the box ``Evol <= delta`` that flags a cell.

    Parameters
    ----------
    path : str or Path
        PNG output.
    cell_traces : mapping of str to (T, 3, 2) ndarray
        From :class:`evgrid.evaluation.Evaluation`.
    evolution_samples : mapping of str to (M, 2) ndarray
    thresholds : Thresholds
    dt : float
        Seconds per step (for the time axis).
    key_steps : mapping of str to int, optional
        Steps marked with a vertical line.
    title : str
    """
    plt = _pyplot()
    n_cells = min(len(cell_traces), 6)
    fig = plt.figure(figsize=(12 if n_cells else 6, 5.5), dpi=100)
    delta = thresholds.delta
    comp_colour = ("tab:blue", "tab:red")
    comp_name = ("m(∅)", "DifBetP")
    if n_cells:
        left = fig.add_gridspec(
            n_cells, 1, left=0.07, right=0.52, top=0.9, bottom=0.15, hspace=0.15
        )
        for i, (name, trace) in enumerate(list(cell_traces.items())[:n_cells]):
            ax = fig.add_subplot(left[i, 0])
            t = np.arange(len(trace)) * dt
            for comp in range(2):
                c = comp_colour[comp]
                ax.plot(t, trace[:, 0, comp], color=c, lw=0.8, ls=":")
                ax.plot(t, trace[:, 1, comp], color=c, lw=0.8, ls="--")
                ax.plot(t, trace[:, 2, comp], color=c, lw=1.5)
                ax.axhline(delta[comp], color=c, lw=0.6, alpha=0.6)
            for j, (key, step) in enumerate((key_steps or {}).items()):
                ax.axvline(step * dt, color="0.5", lw=0.6)
                if i == 0:
                    ax.text(
                        step * dt,
                        1.02,
                        f" {key} ",
                        fontsize=7,
                        va="bottom",
                        ha="right" if j % 2 == 0 else "left",
                        transform=ax.get_xaxis_transform(),
                    )
            ax.set_ylim(-1.05, 1.05)
            ax.set_ylabel(f"cell {name}", fontsize=8)
            ax.tick_params(labelsize=7)
            if i < n_cells - 1:
                ax.set_xticklabels([])
        ax.set_xlabel("time (s)", fontsize=8)
        from matplotlib.lines import Line2D

        handles = [
            Line2D([], [], color="k", ls=":", lw=0.8, label="perception pair (7)"),
            Line2D([], [], color="k", ls="--", lw=0.8, label="temporal pair (10)"),
            Line2D([], [], color="k", lw=1.5, label="evolution (11)"),
        ]
        handles += [
            Line2D(
                [],
                [],
                color=comp_colour[c],
                lw=1.5,
                label=f"{comp_name[c]}; δ{c + 1} = {delta[c]:.3f}",
            )
            for c in range(2)
        ]
        fig.legend(
            handles=handles,
            loc="lower left",
            ncol=5,
            fontsize=7,
            frameon=False,
            bbox_to_anchor=(0.05, 0.0),
        )
        ax_scatter = fig.add_axes((0.6, 0.15, 0.37, 0.75))
    else:
        ax_scatter = fig.add_axes((0.13, 0.12, 0.8, 0.76))
    ax = ax_scatter
    style = {
        "other": ("0.55", "no event"),
        "left": (_mpl(RECENTLY_FREE), "left"),
        "entered": ("tab:cyan", "entered"),
    }
    ax.fill_between([-1.1, delta[0]], -1.1, delta[1], color="tab:cyan", alpha=0.1, lw=0)
    for g, group in enumerate(("other", "left", "entered")):
        values = np.asarray(evolution_samples.get(group, np.zeros((0, 2)))).reshape(-1, 2)
        colour, label = style[group]
        if len(values) == 0:
            ax.scatter([], [], color=colour, label=f"{label} (0)")
            continue
        points, counts = np.unique(np.round(values, 2), axis=0, return_counts=True)
        sizes = 12 + 60 * np.sqrt(counts / counts.max())
        ax.scatter(
            points[:, 0],
            points[:, 1],
            s=sizes,
            color=colour,
            alpha=0.7,
            lw=0,
            label=f"{label} ({len(values)} cells)",
        )
        for (x, y), n in sorted(zip(points.tolist(), counts.tolist()), key=lambda v: -v[1])[:4]:
            ax.annotate(
                str(n),
                (x, y),
                xytext=(4, 3 + 8 * g),
                textcoords="offset points",
                fontsize=7,
                color=colour,
            )
    ax.axvline(delta[0], color="k", lw=0.8)
    ax.axhline(delta[1], color="k", lw=0.8)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_xlabel("Evol m(∅)", fontsize=8)
    ax.set_ylabel("Evol DifBetP", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title(
        "evolution (eq. 11) of decided scored cells; flagged in the shaded box", fontsize=8
    )
    ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    _write(path, buf.getvalue())


# --------------------------------------------------------------------------------------------
# evgrid run: the recording at a glance
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RunStep:
    """One step of a run, as :class:`RunRenderer` draws it (the arrays are copied).

    A window of more than :data:`RUN_MAX_CELLS` cells a side is kept as square blocks of cells,
    each showing the most telling state among its cells (recently occupied, then recently free,
    occupied, free, unknown): every flag stays visible at the frame's size, and a frame holds
    at most about 3 x 576² bytes however large the window.

    Attributes
    ----------
    step : int
    stamp : float
        Seconds.
    state : (H, W) ndarray of int8
        -1 unknown, 0 free, 1 occupied.
    recently_occupied, recently_free : (H, W) ndarray of bool
    extent : (x_min, x_max, y_min, y_max)
        The window in the fixed frame, metres.
    pose : (3,) ndarray of float or None
        The first sensor's ``(x, y, yaw)`` in the fixed frame.
    """

    step: int
    stamp: float
    state: np.ndarray
    recently_occupied: np.ndarray
    recently_free: np.ndarray
    extent: tuple[float, float, float, float]
    pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        state = np.array(self.state, dtype=np.int8)
        ro = np.array(self.recently_occupied, dtype=bool)
        rf = np.array(self.recently_free, dtype=bool)
        if state.ndim != 2 or ro.shape != state.shape or rf.shape != state.shape:
            raise GeometryError(
                f"state {state.shape}, recently_occupied {ro.shape} and recently_free "
                f"{rf.shape} must be one (H, W)"
            )
        extent = tuple(float(v) for v in self.extent)
        stride = -(-max(state.shape) // RUN_MAX_CELLS)
        if stride > 1:
            state, ro, rf, extent = _blocks(state, ro, rf, extent, stride)
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "recently_occupied", ro)
        object.__setattr__(self, "recently_free", rf)
        object.__setattr__(self, "extent", extent)
        if self.pose is not None:
            object.__setattr__(self, "pose", np.array(self.pose, dtype=np.float64).reshape(3))


def _blocks(state, ro, rf, extent, stride: int):
    """``stride x stride`` blocks of a step: flags first, then occupied, free, unknown."""
    h, w = state.shape
    hb, wb = -(-h // stride), -(-w // stride)

    def block_any(mask):
        padded = np.zeros((hb * stride, wb * stride), bool)
        padded[:h, :w] = mask
        return padded.reshape(hb, stride, wb, stride).any(axis=(1, 3))

    ro_b, rf_b = block_any(ro), block_any(rf)
    rf_b &= ~ro_b
    occupied, free = block_any(state == 1), block_any(state == 0)
    state_b = np.where(ro_b | (occupied & ~rf_b), 1, np.where(rf_b | free, 0, -1)).astype(np.int8)
    x0, x1, y0, y1 = extent
    extent_b = (x0, x0 + (x1 - x0) * wb * stride / w, y0, y0 + (y1 - y0) * hb * stride / h)
    return state_b, ro_b, rf_b, extent_b


_TRACK_FIELDS = ("id", "x", "y", "vx", "vy")


def _track_table(tracks) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tracks of one step as ``ids (K,)``, ``xy (K, 2)``, ``v (K, 2)``.

    Accepts a structured array with fields ``id, x, y, vx, vy``, a ``(K, 5)`` array in that
    order, or a sequence of records (attributes or keys of those names).
    """
    if tracks is None:
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2))
    if isinstance(tracks, np.ndarray) and tracks.dtype.names:
        missing = [f for f in _TRACK_FIELDS if f not in tracks.dtype.names]
        if missing:
            raise ParameterError(f"tracks need fields {_TRACK_FIELDS}, missing {missing}")
        rows = np.stack([np.asarray(tracks[f], np.float64) for f in _TRACK_FIELDS], axis=-1)
    elif isinstance(tracks, np.ndarray):
        if tracks.size and (tracks.ndim != 2 or tracks.shape[1] != 5):
            raise ParameterError(f"a track array must be (K, 5): id, x, y, vx, vy; got "
                                 f"{tracks.shape}")
        rows = np.asarray(tracks, np.float64).reshape(-1, 5)
    else:
        out = []
        for t in tracks:
            get = (lambda k, t=t: t[k]) if isinstance(t, Mapping) else (
                lambda k, t=t: getattr(t, k))
            try:
                out.append([float(get(k)) for k in _TRACK_FIELDS])
            except (KeyError, AttributeError) as err:
                raise ParameterError(
                    f"a track needs {', '.join(_TRACK_FIELDS)}; got {t!r}"
                ) from err
        rows = np.array(out, np.float64).reshape(-1, 5)
    if not np.isfinite(rows).all():
        raise ParameterError("track ids, positions and velocities must be finite")
    return rows[:, 0].astype(np.int64), rows[:, 1:3], rows[:, 3:5]


def _track_handle():
    from matplotlib.lines import Line2D

    return Line2D([], [], color=_mpl(TRACK), marker="o", markerfacecolor="none", markersize=7,
                  lw=1.2, label="track: id, velocity (arrow: 1 s)")


def _run_legend(palette: Palette, *, tracks: bool, pose: str) -> list:
    handles = _patches(palette.legend())
    handles.append(_robot_handle(pose))
    if tracks:
        handles.append(_track_handle())
    return handles


def _draw_tracks(ax, ids, xy, v, *, fontsize: float = 8) -> list:
    """Each track as a ring, its id and an arrow of 1 s of its velocity; returns the artists."""
    import matplotlib.patheffects as effects

    colour = _mpl(TRACK)
    artists = [ax.scatter(xy[:, 0], xy[:, 1], s=60, facecolors="none", edgecolors=[colour],
                          linewidths=1.2, zorder=5)]
    stroke = [effects.withStroke(linewidth=2, foreground="k")]
    for k, (x, y), (vx, vy) in zip(ids.tolist(), xy.tolist(), v.tolist()):
        if vx or vy:
            artists.append(ax.annotate(
                "", xy=(x + vx, y + vy), xytext=(x, y), zorder=5,
                arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.4, "shrinkA": 0,
                           "shrinkB": 0},
            ))
        artists.append(ax.text(x + 0.15, y + 0.15, str(k), color=colour, fontsize=fontsize,
                               weight="bold", zorder=6, path_effects=stroke))
    return artists


def _scale_bar(ax, *, colour: str = "white") -> None:
    """A 1 m bar in the lower left corner (drawn in data units, so it stays 1 m)."""
    import matplotlib.patheffects as effects
    from matplotlib.offsetbox import AnchoredOffsetbox, AuxTransformBox, TextArea, VPacker
    from matplotlib.patches import Rectangle

    bar = AuxTransformBox(ax.transData)
    bar.add_artist(Rectangle((0, 0), 1.0, 0.06, facecolor=colour, edgecolor="k", lw=0.5))
    text = TextArea("1 m", textprops={
        "color": colour, "fontsize": 9, "weight": "bold",
        "path_effects": [effects.withStroke(linewidth=2, foreground="k")],
    })
    box = AnchoredOffsetbox(loc="lower left", child=VPacker(children=[text, bar], align="center",
                            pad=0, sep=3), pad=0.4, borderpad=0.6, frameon=False)
    box.set_gid(_LABELLED)
    ax.add_artist(box)


class RunRenderer:
    """Draw steps of ``evgrid run`` as frames of :data:`RUN_FRAME_SIZE` pixels, one figure reused.

    Each frame shows the window (unknown grey, free black, occupied purple, recently free
    orange, recently occupied cyan), a title with the recording, the step and the time since
    the first step, a legend of every colour, a 1 m scale bar, the first sensor's pose and
    heading (a gold dot and arrow) and, when given, the tracks: a white ring per track, its id
    and an arrow of its velocity times 1 s. After each :meth:`render`, :attr:`record` holds what
    that frame drew.

    Parameters
    ----------
    recording : str
        Shown in the title (the input's file name).
    frame_id : str
        The fixed frame, for the axes' labels.
    n_steps : int
        Steps of the whole run (the title says "step k/n").
    first_stamp : float
        Time zero of the title.
    tracks : bool
        Whether frames will carry tracks (adds their legend entry).
    palette : Palette, optional
        Default: the binary frame's.
    """

    def __init__(
        self,
        *,
        recording: str,
        frame_id: str,
        n_steps: int,
        first_stamp: float = 0.0,
        tracks: bool = False,
        palette: Palette | None = None,
    ) -> None:
        plt = _pyplot()
        self.palette = Palette() if palette is None else palette
        self.recording, self.n_steps, self.first_stamp = recording, int(n_steps), first_stamp
        dpi = 100
        self.fig = plt.figure(figsize=(RUN_FRAME_SIZE[0] / dpi, RUN_FRAME_SIZE[1] / dpi), dpi=dpi)
        self.fig.patch.set_facecolor("white")
        self.ax = self.fig.add_axes((0.1, 0.17, 0.86, 0.76))
        self.ax.set_facecolor(_mpl(UNKNOWN))
        self.ax.set_xlabel(f"x [m] ({frame_id})", fontsize=9)
        self.ax.set_ylabel(f"y [m] ({frame_id})", fontsize=9)
        self.ax.tick_params(labelsize=8)
        self.image = self.ax.imshow(np.zeros((2, 2, 3), np.uint8), origin="lower",
                                    extent=(0, 1, 0, 1), interpolation="nearest")
        self.image.set_visible(False)  # drawn by _paste
        self.ax.patch.set_visible(False)
        # the title stands apart from the axes, so that placing it costs no tick layout
        self.title = self.fig.suptitle("", x=0.53, y=0.965, fontsize=11, va="top")
        _scale_bar(self.ax)
        pose_label = "first sensor: pose, heading"
        handles = _run_legend(self.palette, tracks=tracks, pose=pose_label)
        _legend(self.fig, handles, ncol=4, fontsize=8.5, loc="lower center")
        self._marks: list = []
        self.record: FigureRecord | None = None
        # Everything but the map panel and the title (the legend) is drawn once; frames redraw
        # those two only.
        self.ax.set_visible(False)
        self.title.set_visible(False)
        self.fig.canvas.draw()
        self._background = self.fig.canvas.copy_from_bbox(self.fig.bbox)
        self.ax.set_visible(True)
        self.title.set_visible(True)

    def render(self, step: RunStep, tracks=None) -> np.ndarray:
        """Draw one step (with its tracks, see :func:`save_run_gif`); returns the pixels.

        Returns
        -------
        (780, 720, 3) ndarray of uint8
            :data:`RUN_FRAME_SIZE`; also sets :attr:`record`.
        """
        from matplotlib.patches import FancyArrow

        for artist in self._marks:
            artist.remove()
        self._marks = []
        dynamic = step.recently_occupied | step.recently_free
        grid = state_rgb(step.state, dynamic, self.palette)
        self.image.set_data(grid)
        self.image.set_extent(step.extent)
        x0, x1, y0, y1 = step.extent
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self.ax.apply_aspect()
        if step.pose is not None:
            x, y, yaw = (float(v) for v in step.pose)
            size = 0.02 * max(x1 - x0, y1 - y0)
            self._marks.append(self.ax.add_patch(FancyArrow(
                x, y, 3 * size * math.cos(yaw), 3 * size * math.sin(yaw), width=0.35 * size,
                head_width=1.2 * size, head_length=1.0 * size, length_includes_head=True,
                facecolor=_mpl(ROBOT), edgecolor="k", lw=0.5, zorder=4)))
            self._marks += self.ax.plot([x], [y], "o", color=_mpl(ROBOT), markersize=7,
                                        markeredgecolor="k", markeredgewidth=0.5, zorder=4)
        ids, xy, v = _track_table(tracks)
        if len(ids):
            self._marks += _draw_tracks(self.ax, ids, xy, v)
        self.title.set_text(
            f"{self.recording}: step {step.step}/{self.n_steps - 1}, "
            f"t = {step.stamp - self.first_stamp:.1f} s"
        )
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        self._paste(grid)
        self.ax.draw(canvas.get_renderer())
        self.title.draw(canvas.get_renderer())
        self.record = record_of(self.fig, draw=False)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _paste(self, grid: np.ndarray) -> None:
        """Put the grid's cells into the canvas under the panel, nearest cell per pixel.

        matplotlib's own resampling of the image is most of a frame's cost, so the image artist
        only holds the data (for :attr:`record`) and the axes draw their marks over these pixels.
        """
        buffer = np.asarray(self.fig.canvas.get_renderer().buffer_rgba())
        box = self.ax.get_window_extent()
        height = buffer.shape[0]
        c0, c1 = int(box.x0 + 0.5), int(box.x1 + 0.5)  # pixel edges: round half up
        r0, r1 = height - int(box.y1 + 0.5), height - int(box.y0 + 0.5)
        h, w = grid.shape[:2]
        cols = np.floor((np.arange(c0, c1) + 0.5 - box.x0) / box.width * w).astype(np.intp)
        up = (height - np.arange(r0, r1) - 0.5 - box.y0) / box.height  # fraction from the bottom
        rows = np.floor(up * h).astype(np.intp)
        buffer[r0:r1, c0:c1, :3] = grid[np.clip(rows, 0, h - 1)][:, np.clip(cols, 0, w - 1)]
        buffer[r0:r1, c0:c1, 3] = 255

    def legend_colours(self) -> list[RGB]:
        """The colours of the legend's marks (for :func:`save_gif`'s exact palette)."""
        return [c for leg in self.fig.legends for _, c in _legend_entries(leg)]

    def close(self) -> None:
        _pyplot().close(self.fig)


def save_run_gif(
    path,
    steps: Sequence[RunStep],
    *,
    recording: str,
    frame_id: str,
    n_steps: int | None = None,
    first_stamp: float | None = None,
    tracks: Sequence[Any] | None = None,
    fps: float = 10.0,
    palette: Palette | None = None,
) -> FigureRecord:
    """``run.gif``: the steps drawn by :class:`RunRenderer`, written atomically.

    Parameters
    ----------
    path : str or Path
    steps : sequence of RunStep
        The steps to show, in order.
    recording, frame_id : str
    n_steps : int, optional
        Steps of the whole run (default: the last step's index + 1).
    first_stamp : float, optional
        Time zero (default: the first step's stamp).
    tracks : sequence, optional
        One entry per element of ``steps``: that step's tracks in the fixed frame, as a
        structured array with fields ``id, x, y, vx, vy`` (metres, m/s), a ``(K, 5)`` array in
        that order, or a sequence of records with those attributes or keys.
    fps : float
    palette : Palette, optional

    Returns
    -------
    FigureRecord
        What the frames drew, merged.
    """
    if not steps:
        raise ParameterError("a GIF needs at least one frame")
    if tracks is not None and len(tracks) != len(steps):
        raise ParameterError(
            f"tracks need one entry per step shown, got {len(tracks)} for {len(steps)} steps"
        )
    renderer = RunRenderer(
        recording=recording,
        frame_id=frame_id,
        n_steps=steps[-1].step + 1 if n_steps is None else n_steps,
        first_stamp=steps[0].stamp if first_stamp is None else first_stamp,
        tracks=tracks is not None,
        palette=palette,
    )
    record: FigureRecord | None = None
    try:
        palette_image = _fixed_palette(renderer.legend_colours())
        images = []
        for k, step in enumerate(steps):
            pixels = renderer.render(step, None if tracks is None else tracks[k])
            assert renderer.record is not None
            record = renderer.record if record is None else record.merged(renderer.record)
            images.append(_gif_image(pixels, palette_image))
    finally:
        renderer.close()
    _write(path, _gif_bytes(images, fps))
    assert record is not None
    return record


def run_frame(state, recently_occupied, recently_free, *, scale: int = 1) -> np.ndarray:
    """One step of a run as bare display pixels (y up), one colour per cell, no labels.

    Parameters
    ----------
    state : (H, W) array_like of int
        -1 unknown, 0 free, 1 occupied.
    recently_occupied, recently_free : (H, W) array_like of bool
    scale : int
        Pixels per cell.

    Returns
    -------
    (H * scale, W * scale, 3) ndarray of uint8
    """
    dynamic = np.asarray(recently_occupied, bool) | np.asarray(recently_free, bool)
    image = state_rgb(state, dynamic)[::-1]
    if scale > 1:
        image = image.repeat(scale, axis=0).repeat(scale, axis=1)
    return np.ascontiguousarray(image)


def _track_paths(tracks: Sequence[Any], stamps: np.ndarray):
    """Per track id: its positions over the steps, and its last velocity."""
    paths: dict[int, list] = {}
    last: dict[int, tuple] = {}
    for entry in tracks:
        ids, xy, v = _track_table(entry)
        for k, p, vel in zip(ids.tolist(), xy, v):
            paths.setdefault(k, []).append(p)
            last[k] = (p, vel)
    return {k: (np.array(p), last[k][0], last[k][1]) for k, p in paths.items()}


def save_run_summary(
    path,
    *,
    canvas_state: np.ndarray,
    flag_counts: np.ndarray,
    extent: tuple[float, float, float, float],
    stamps: np.ndarray,
    occupied_flags: np.ndarray,
    free_flags: np.ndarray,
    objects_xy: np.ndarray,
    trajectory: np.ndarray,
    title: str,
    frame_id: str,
    objects_stamp: np.ndarray | None = None,
    tracks: Sequence[Any] | None = None,
) -> FigureRecord:
    """``summary.png``, :data:`SUMMARY_SIZE` pixels: where flags fell, the objects, flags over time.

    Left: the last known state of every cell the run saw (legend) with, over it, how many steps
    flagged each cell recently occupied (a colour bar). Middle: the centroids of every recently
    occupied object, small and translucent, coloured by time (a colour bar), over the same map,
    and the tracks when given (a white path per id, its id and an arrow of its last velocity
    times 1 s). Both maps show the first sensor: its path with start and end marks when it
    moved, else a marker with its heading. Right: recently occupied and recently free cells
    per step, each in its own plot so that neither hides the other.

    Parameters
    ----------
    canvas_state : (H, W) ndarray of int
        Last known state of every world cell the run saw (-1, 0, 1), row 0 at the bottom.
    flag_counts : (H, W) ndarray of int
        How many steps flagged each cell recently occupied.
    extent : (x_min, x_max, y_min, y_max)
        The canvas in the fixed frame, metres.
    stamps, occupied_flags, free_flags : (N,) ndarray
        Per step: stamp and the number of recently occupied / recently free cells.
    objects_xy : (M, 2) ndarray
        Centroids of every recently occupied object of the run.
    trajectory : (N, 2) or (N, 3) ndarray
        The first sensor's positions (and headings) per step.
    title, frame_id : str
    objects_stamp : (M,) ndarray, optional
        The stamp of each object; without it the objects are drawn in one colour.
    tracks : sequence, optional
        One entry per step, as :func:`save_run_gif` takes them.

    Returns
    -------
    FigureRecord
    """
    plt = _pyplot()
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.lines import Line2D
    from matplotlib.ticker import ScalarFormatter

    stamps = np.asarray(stamps, dtype=np.float64)
    t0 = float(stamps[0]) if len(stamps) else 0.0
    trajectory = np.asarray(trajectory, dtype=np.float64).reshape(len(trajectory), -1)
    objects_xy = np.asarray(objects_xy, dtype=np.float64).reshape(-1, 2)
    if tracks is not None and len(tracks) != len(stamps):
        raise ParameterError(
            f"tracks need one entry per step, got {len(tracks)} for {len(stamps)} steps"
        )
    dpi = 80
    fig = plt.figure(figsize=(SUMMARY_SIZE[0] / dpi, SUMMARY_SIZE[1] / dpi), dpi=dpi)
    try:
        grid = fig.add_gridspec(2, 3, left=0.045, right=0.985, top=0.86, bottom=0.15,
                                width_ratios=[1, 1, 1.05], wspace=0.32, hspace=0.12)
        ax_map, ax_obj = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[:, 1])
        ax_ro = fig.add_subplot(grid[0, 2])
        ax_rf = fig.add_subplot(grid[1, 2], sharex=ax_ro)
        base = np.where(canvas_state == 1, 2, np.where(canvas_state == 0, 1, 0))
        cmap = ListedColormap([_mpl(c) for c in (UNKNOWN, FREE, OCCUPIED)])
        for ax in (ax_map, ax_obj):
            ax.imshow(base, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=2,
                      interpolation="nearest")
            ax.set_xlabel(f"x [m] ({frame_id})")
            ax.set_aspect("equal")
        ax_map.set_ylabel(f"y [m] ({frame_id})")
        if flag_counts.max() > 0:
            flagged = np.ma.masked_where(flag_counts == 0, flag_counts)
            shown = ax_map.imshow(flagged, origin="lower", extent=extent, cmap="cool",
                                  norm=LogNorm(1, max(2, int(flag_counts.max()))),
                                  interpolation="nearest")
            bar = fig.colorbar(shown, ax=ax_map, fraction=0.046, pad=0.02,
                               label="steps flagged recently occupied")
            top = int(flag_counts.max())
            bar.set_ticks([v for v in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000)
                           if v <= top] or [1])
            bar.ax.minorticks_off()
            bar.ax.yaxis.set_major_formatter(ScalarFormatter())
        ax_map.set_title("last known state, and where flags fell", fontsize=10)
        if len(objects_xy):
            if objects_stamp is not None:
                when = np.asarray(objects_stamp, np.float64) - t0
                dots = ax_obj.scatter(objects_xy[:, 0], objects_xy[:, 1], s=5, c=when,
                                      cmap="viridis", alpha=0.6, lw=0)
                fig.colorbar(dots, ax=ax_obj, fraction=0.046, pad=0.02,
                             label="object seen at [s]")
            else:
                ax_obj.scatter(objects_xy[:, 0], objects_xy[:, 1], s=5, color=_mpl(
                    RECENTLY_OCCUPIED), alpha=0.6, lw=0, label="recently occupied object")
        ax_obj.set_title(f"{len(objects_xy)} recently occupied objects (centroids)", fontsize=10)
        handles = _patches([("unknown", UNKNOWN), ("free", FREE), ("occupied", OCCUPIED)])
        handles += _draw_sensor(ax_map, trajectory)
        _draw_sensor(ax_obj, trajectory)
        if len(objects_xy) and objects_stamp is None:
            handles.append(Line2D([], [], marker="o", ls="none", color=_mpl(RECENTLY_OCCUPIED),
                                  label="recently occupied object"))
        if tracks is not None:
            colour = _mpl(TRACK)
            for k, (path_xy, p, vel) in sorted(_track_paths(tracks, stamps).items()):
                ax_obj.plot(path_xy[:, 0], path_xy[:, 1], "-", color=colour, lw=0.8, alpha=0.8)
                _draw_tracks(ax_obj, np.array([k]), p[None], vel[None], fontsize=7)
            handles.append(_track_handle())
        view = _known_window(canvas_state, extent, trajectory)
        for ax in (ax_map, ax_obj):
            ax.set_xlim(view[0], view[1])
            ax.set_ylim(view[2], view[3])
        t = stamps - t0
        for ax, counts, colour, label in (
            (ax_ro, occupied_flags, RECENTLY_OCCUPIED, "recently occupied cells"),
            (ax_rf, free_flags, RECENTLY_FREE, "recently free cells"),
        ):
            shade = tuple(int(v * 0.8) for v in colour)  # cyan and orange, darkened for white
            ax.plot(t, np.asarray(counts), color=_mpl(shade), lw=0.8, label=label)
            ax.set_ylabel("cells per step")
            ax.legend(loc="upper right", fontsize=8)
            ax.set_ylim(bottom=0)
        ax_ro.set_title("flags over time", fontsize=10)
        ax_ro.tick_params(labelbottom=False)
        ax_rf.set_xlabel("time since first step [s]")
        _legend(fig, handles, ncol=len(handles), fontsize=9, loc="lower left",
                bbox_to_anchor=(0.03, 0.0))
        fig.suptitle(title, fontsize=12)
        record = record_of(fig)
        buf = io.BytesIO()
        fig.savefig(buf, dpi=dpi, format="png")
        _write(path, buf.getvalue())
    finally:
        plt.close(fig)
    return record


def _known_window(canvas_state, extent, trajectory, margin: float = 0.5):
    """The part of the canvas with known cells and the sensor, plus ``margin`` metres."""
    h, w = canvas_state.shape
    x0, x1, y0, y1 = extent
    rows, cols = np.nonzero(np.asarray(canvas_state) >= 0)
    if not len(rows):
        return extent
    xs = [x0 + cols.min() * (x1 - x0) / w, x0 + (cols.max() + 1) * (x1 - x0) / w]
    ys = [y0 + rows.min() * (y1 - y0) / h, y0 + (rows.max() + 1) * (y1 - y0) / h]
    if len(trajectory):
        xs += [float(np.min(trajectory[:, 0])), float(np.max(trajectory[:, 0]))]
        ys += [float(np.min(trajectory[:, 1])), float(np.max(trajectory[:, 1]))]
    return (max(x0, min(xs) - margin), min(x1, max(xs) + margin),
            max(y0, min(ys) - margin), min(y1, max(ys) + margin))


def _draw_sensor(ax, trajectory: np.ndarray) -> list:
    """The first sensor: its path (moved more than 5 cm) or a marker with its heading."""
    from matplotlib.lines import Line2D

    if not len(trajectory):
        return []
    colour = _mpl(ROBOT)
    xy = trajectory[:, :2]
    if np.ptp(xy, axis=0).max() > 0.05:
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=1.2, zorder=4)
        ax.plot(*xy[0], "o", color=colour, markeredgecolor="k", markersize=6, zorder=4)
        ax.plot(*xy[-1], "s", color=colour, markeredgecolor="k", markersize=6, zorder=4)
        return [
            Line2D([], [], color=colour, lw=1.2, label="first sensor's path"),
            Line2D([], [], color=colour, marker="o", ls="none", markeredgecolor="k",
                   label="start"),
            Line2D([], [], color=colour, marker="s", ls="none", markeredgecolor="k",
                   label="end"),
        ]
    x, y = xy[0]
    if trajectory.shape[1] >= 3:
        yaw = float(trajectory[0, 2])
        ax.annotate("", xy=(x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw)), xytext=(x, y),
                    arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.5}, zorder=4)
    ax.plot([x], [y], "o", color=colour, markeredgecolor="k", markersize=8, zorder=5)
    return [Line2D([], [], color=colour, marker="o", ls="none", markeredgecolor="k",
                   markersize=8, label="first sensor (still), heading")]
