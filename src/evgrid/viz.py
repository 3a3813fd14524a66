"""Pictures: grids in the paper's colours, side-by-side panels, animated GIFs, conflict-pair plots.

The only module of evgrid that imports matplotlib, and it does so lazily, inside the functions
that draw, with the non-interactive Agg backend: ``import evgrid`` never pulls it in.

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
===================  =============  ==========================================================

Colours are per frame element (:class:`Palette`): a frame with several obstacle classes gives each
class its own colour and its own "recently" colour. Ground truth uses the same code: free black,
static objects purple, moving objects light purple, cells just entered cyan, just left orange.
Grids are drawn with rows growing upwards (y up, x to the right), as rviz shows a map.

The frame ``{free, human, robot, other}`` (:func:`class_palette`, :data:`CLASS_COLORS`,
:data:`CLASS_RECENT`) keeps the paper's pair for "other" (walls and furniture are "other", so a
map looks as in the binary pictures) and gives the two new classes a dark colour when decided and
a bright one when recent, each far from the others' and from the robot's yellow marker:

===========  =======================  =================================
element      decided                  recently
===========  =======================  =================================
free         black (0, 0, 0)          orange (255, 140, 0)
human        dark red (170, 30, 30)   pink (255, 70, 190)
robot        blue (40, 80, 210)       green (60, 225, 60)
other        purple (128, 0, 128)     cyan (0, 255, 255)
===========  =======================  =================================

Class-aware ground truth (:func:`truth_rgb` with such a palette) draws each moving agent in its
class's decided colour (a pushed cart is "other", purple like the furniture), the cells that have
just become a class in its "recently" colour, and the cells just left in orange, so that one
legend reads both the result and the truth.
"""

from __future__ import annotations

import io
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evgrid.belief import BINARY, Frame
from evgrid.errors import GeometryError, ParameterError

__all__ = [
    "CLASS_COLORS",
    "CLASS_RECENT",
    "FrameRenderer",
    "Palette",
    "View",
    "class_palette",
    "labels_rgb",
    "occupancy_rgb",
    "plot_conflict_pairs",
    "run_frame",
    "save_gif",
    "save_image",
    "save_panels",
    "save_png",
    "save_run_summary",
    "state_rgb",
    "truth_rgb",
    "view_of",
]

RGB = tuple[int, int, int]

UNKNOWN: RGB = (128, 128, 128)
FREE: RGB = (0, 0, 0)
OCCUPIED: RGB = (128, 0, 128)
RECENTLY_OCCUPIED: RGB = (0, 255, 255)
RECENTLY_FREE: RGB = (255, 140, 0)
MOVING: RGB = (205, 150, 235)
ROBOT: RGB = (255, 215, 0)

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
    """

    elements: tuple[RGB, ...] = (FREE, OCCUPIED)
    recent: tuple[RGB, ...] = (RECENTLY_FREE, RECENTLY_OCCUPIED)
    unknown: RGB = UNKNOWN
    names: tuple[str, ...] = ("free", "occupied")

    def __post_init__(self) -> None:
        if not (len(self.elements) == len(self.recent) == len(self.names)):
            raise ParameterError(
                f"a palette needs one colour, one recent colour and one name per element, got "
                f"{len(self.elements)}, {len(self.recent)}, {len(self.names)}"
            )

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
            Colours of decided and of recently decided cells; elements not named fall back to the
            binary colours ("free" black / orange, anything else purple / cyan).
        """
        colors, recent = dict(colors or {}), dict(recent or {})
        elements, recents = [], []
        for name in frame.elements:
            is_free = name == "free"
            elements.append(colors.get(name, FREE if is_free else OCCUPIED))
            recents.append(recent.get(name, RECENTLY_FREE if is_free else RECENTLY_OCCUPIED))
        return cls(tuple(elements), tuple(recents), UNKNOWN, tuple(frame.elements))

    def legend(self) -> list[tuple[str, RGB]]:
        """``(label, colour)`` entries: unknown, each element, each recently element."""
        out = [("unknown", self.unknown)]
        out += [(n, c) for n, c in zip(self.names, self.elements)]
        out += [(f"recently {n}", c) for n, c in zip(self.names, self.recent)]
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
    """
    palette = Palette() if palette is None else palette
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
    index = state.astype(np.int64) + 1 + np.where(dynamic & (state >= 0), n + 1, 0)
    return table[index]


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


def occupancy_rgb(grid) -> np.ndarray:
    """A sensor grid (OccupancyGrid values) as an image: -1 grey, 0 black, 100 purple, blends.

    Parameters
    ----------
    grid : (H, W) array_like of int

    Returns
    -------
    (H, W, 3) ndarray of uint8
    """
    g = np.asarray(grid)
    if g.ndim != 2:
        raise GeometryError(f"an occupancy grid must be (H, W), got shape {g.shape}")
    p = np.clip(g, 0, 100)[..., None] / 100.0
    rgb = (1.0 - p) * np.array(FREE) + p * np.array(OCCUPIED)
    rgb = np.where((g < 0)[..., None], np.array(UNKNOWN), rgb)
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
        Binary: free black, static purple, moving light purple, entered cyan, left orange.
    """
    rgb = np.zeros(truth.static.shape + (3,), np.uint8)
    rgb[truth.static] = OCCUPIED
    if palette is None or len(palette.names) <= 2:
        rgb[truth.moving] = MOVING
        rgb[truth.entered] = RECENTLY_OCCUPIED
        rgb[truth.left] = RECENTLY_FREE
        return rgb
    free = palette.names.index("free") if "free" in palette.names else 0
    for k, name in enumerate(palette.names):
        if k != free:
            rgb[truth.moving_by(name)] = palette.elements[k]
    for k, name in enumerate(palette.names):
        if k != free:
            rgb[truth.entered_by(name)] = palette.recent[k]
    rgb[truth.left] = palette.recent[free]
    return rgb


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, data: bytes) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_png(path, rgb: np.ndarray, *, scale: int = 1) -> None:
    """Write an (H, W, 3) uint8 image as PNG (atomically), rows drawn bottom-up (y up).

    Parameters
    ----------
    path : str or Path
    rgb : (H, W, 3) ndarray of uint8
        In grid order (row 0 = smallest y).
    scale : int
        Each cell becomes ``scale x scale`` pixels.
    """
    from PIL import Image

    img = np.asarray(rgb, dtype=np.uint8)[::-1]
    if scale > 1:
        img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    _atomic_write(Path(path), buf.getvalue())


def save_gif(path, frames: Sequence[np.ndarray], *, fps: float = 5.0) -> None:
    """Write images (each (H, W, 3) uint8, already in display orientation) as a looping GIF."""
    from PIL import Image

    if not frames:
        raise ParameterError("a GIF needs at least one frame")
    images = [
        Image.fromarray(np.asarray(f, np.uint8)).convert("P", palette=Image.ADAPTIVE, colors=64)
        for f in frames
    ]
    buf = io.BytesIO()
    images[0].save(
        buf,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=int(round(1000.0 / fps)),
        loop=0,
        optimize=False,
    )
    _atomic_write(Path(path), buf.getvalue())


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
    window = (min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin)
    if scenario.window is not None:
        window = tuple(float(v) for v in scenario.window)
    # square, so that cells stay square in square panels
    cx, cy = 0.5 * (window[0] + window[1]), 0.5 * (window[2] + window[3])
    half = 0.5 * max(window[1] - window[0], window[3] - window[2])
    window = (cx - half, cx + half, cy - half, cy + half)
    names = ()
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

    Parameters
    ----------
    titles : sequence of sequence of str
        One row of panel titles per figure row, e.g. ``[["laser", "camera", "result", "truth"]]``.
    view : View
    legend : sequence of (str, RGB)
        Colour key drawn under the panels.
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
        from matplotlib.patches import Circle, Patch

        rows, cols = len(titles), max(len(r) for r in titles)
        legend_h = 0.45 if legend else 0.0
        self.fig = plt.figure(
            figsize=(cols * panel_inches, rows * (panel_inches + 0.35) + 0.4 + legend_h), dpi=dpi
        )
        self.fig.patch.set_facecolor("white")
        self.view = view
        self.images = []
        self.titles = []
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
                    ax.add_patch(Circle(view.robot, 0.18, color=np.array(ROBOT) / 255, zorder=3))
                if c in label_panels:
                    if view.outline is not None:
                        x0, x1, y0, y1 = view.extent
                        h, w = view.outline.shape
                        xs = np.linspace(x0, x1, w + 1)
                        ys = np.linspace(y0, y1, h + 1)
                        xc, yc = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])
                        ax.contour(
                            xc,
                            yc,
                            view.outline.astype(float),
                            levels=[0.5],
                            colors=["white"],
                            linewidths=0.6,
                            linestyles="dotted",
                        )
                    for text, x, y, tx, ty in _label_positions(view.labels):
                        ax.annotate(
                            text,
                            (x, y),
                            xytext=(tx, ty),
                            color="white",
                            fontsize=8,
                            weight="bold",
                            zorder=4,
                            ha="center",
                            va="center",
                            arrowprops=dict(arrowstyle="-", color="white", lw=0.6),
                        )
                self.images.append(im)
        self.suptitle = self.fig.suptitle(
            "", fontsize=10, y=1.0 - 0.12 / self.fig.get_figheight(), va="top"
        )
        if legend:
            handles = [
                Patch(facecolor=np.array(c) / 255, edgecolor="0.5", label=n) for n, c in legend
            ]
            self.fig.legend(
                handles=handles,
                loc="lower center",
                ncol=len(handles),
                fontsize=8,
                frameon=False,
                handlelength=1.2,
                columnspacing=1.0,
            )

    def render(
        self, panels: Sequence[np.ndarray], *, title: str = "", titles: Sequence[str] | None = None
    ) -> np.ndarray:
        """Draw the panels (each (H, W, 3) uint8 in grid order) and return the figure's pixels.

        Returns
        -------
        (Hf, Wf, 3) ndarray of uint8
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
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        _pyplot().close(self.fig)


def _png_bytes(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(rgb, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def save_image(path, pixels: np.ndarray) -> None:
    """Write display-oriented pixels (as :meth:`FrameRenderer.render` gives) as PNG, atomically."""
    _atomic_write(Path(path), _png_bytes(pixels))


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
) -> None:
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
    """
    renderer = FrameRenderer(
        titles, view, legend=legend, label_panels=label_panels, panel_inches=panel_inches, dpi=dpi
    )
    try:
        pixels = renderer.render([p for row in panels for p in row], title=title)
    finally:
        renderer.close()
    save_image(path, pixels)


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
        "left": (np.array(RECENTLY_FREE) / 255, "left"),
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
    _atomic_write(Path(path), buf.getvalue())


# --------------------------------------------------------------------------------------------
# evgrid run: the recording at a glance
# --------------------------------------------------------------------------------------------


def run_frame(state, recently_occupied, recently_free, *, scale: int = 1) -> np.ndarray:
    """One step of a run as display pixels (y up), for :func:`save_gif`.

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
    trajectory_xy: np.ndarray,
    title: str,
    frame_id: str,
) -> None:
    """The run at a glance: the map with where flags fell, and the flags over time (PNG).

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
    trajectory_xy : (N, 2) ndarray
        The first sensor's positions.
    title, frame_id : str
    """
    plt = _pyplot()
    from matplotlib.colors import ListedColormap

    fig, (ax_map, ax_time) = plt.subplots(
        1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.1, 1]}
    )
    try:
        base = np.where(canvas_state == 1, 2, np.where(canvas_state == 0, 1, 0))
        cmap = ListedColormap([np.array(c) / 255 for c in (UNKNOWN, FREE, OCCUPIED)])
        ax_map.imshow(base, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=2,
                      interpolation="nearest")
        flagged = np.ma.masked_where(flag_counts == 0, flag_counts)
        shown = ax_map.imshow(flagged, origin="lower", extent=extent, cmap="cool",
                              vmin=1, vmax=max(2, int(flag_counts.max())), interpolation="nearest")
        fig.colorbar(shown, ax=ax_map, fraction=0.046, pad=0.04,
                     label="steps flagged recently occupied")
        if len(objects_xy):
            ax_map.scatter(objects_xy[:, 0], objects_xy[:, 1], s=4, c="yellow", alpha=0.5,
                           label="recently occupied objects")
        if len(trajectory_xy) > 1:
            ax_map.plot(trajectory_xy[:, 0], trajectory_xy[:, 1], "-", color="lime", lw=1,
                        label="first sensor")
        ax_map.set_xlabel(f"x [m] ({frame_id})")
        ax_map.set_ylabel(f"y [m] ({frame_id})")
        ax_map.set_title("last known state, and where flags fell")
        if len(objects_xy) or len(trajectory_xy) > 1:
            ax_map.legend(loc="lower left", fontsize=8)
        t = np.asarray(stamps, dtype=np.float64) - (stamps[0] if len(stamps) else 0.0)
        ax_time.plot(t, occupied_flags, color=np.array(RECENTLY_OCCUPIED) / 255 * 0.8,
                     label="recently occupied cells")
        ax_time.plot(t, free_flags, color=np.array(RECENTLY_FREE) / 255,
                     label="recently free cells")
        ax_time.set_xlabel("time since first step [s]")
        ax_time.set_ylabel("cells per step")
        ax_time.legend()
        ax_time.set_title("flags over time")
        fig.suptitle(title)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, dpi=80, format="png")
        _atomic_write(Path(path), buf.getvalue())
    finally:
        plt.close(fig)
