"""Rows of side-by-side grid panels (sensor grids, result, truth): the demo's and paper's figures.

:class:`FrameRenderer` reuses one figure for every frame of an animation; :func:`save_panels`
draws one picture. The view (:class:`View`, :func:`view_of`) says which part of a simulated
scene a panel shows and what is drawn over it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from evgrid.errors import ParameterError
from evgrid.viz._backend import _mpl, _pyplot
from evgrid.viz._marks import _legend, _outline_handle, _patches, _robot_handle
from evgrid.viz.images import save_image
from evgrid.viz.palette import RGB, ROBOT
from evgrid.viz.record import FigureRecord, _legend_entries, record_of

__all__ = ["FrameRenderer", "View", "save_panels", "view_of"]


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

