"""``run.gif`` of ``evgrid run``: each shown step as one labelled frame of the window.

A frame is :data:`RUN_FRAME_SIZE` pixels (720 x 780); windows larger than :data:`RUN_MAX_CELLS`
cells a side are shown in blocks of cells (:class:`RunStep`). :func:`run_frame` gives a step's
bare pixels, one colour per cell.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from evgrid.errors import GeometryError, ParameterError
from evgrid.viz._backend import _LABELLED, _mpl, _pyplot
from evgrid.viz._marks import (
    _draw_tracks,
    _legend,
    _patches,
    _robot_handle,
    _track_handle,
    _track_table,
)
from evgrid.viz.images import _fixed_palette, _gif_bytes, _gif_image, _write
from evgrid.viz.palette import RGB, ROBOT, UNKNOWN, Palette, _state_index, state_rgb
from evgrid.viz.record import FigureRecord, _legend_entries, record_of

__all__ = ["RUN_FRAME_SIZE", "RUN_MAX_CELLS", "RunRenderer", "RunStep", "run_frame", "save_run_gif"]

#: (width, height) in pixels of one frame of ``run.gif`` (:class:`RunRenderer`).
RUN_FRAME_SIZE = (720, 780)
#: Largest window side, in cells, that a frame of ``run.gif`` shows cell by cell (:class:`RunStep`).
RUN_MAX_CELLS = 576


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


def _run_legend(palette: Palette, *, tracks: bool, pose: str) -> list:
    handles = _patches(palette.legend())
    handles.append(_robot_handle(pose))
    if tracks:
        handles.append(_track_handle())
    return handles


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
        # matplotlib's tick locators, asked once a frame (_fix_ticks)
        self._locators = (self.ax.xaxis.get_major_locator(), self.ax.yaxis.get_major_locator())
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
        # those two only, the panel's margin texts from the pixels they drew before where they
        # repeat (_MarginTexts).
        self._texts = _MarginTexts()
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
        index, table = _state_index(step.state, dynamic, self.palette)
        # The image artist holds the frame's colours (one pixel each) for :attr:`record`;
        # _paste draws the cells.
        shown = np.bincount(index.ravel(), minlength=len(table)) > 0
        self.image.set_data(table[shown][np.newaxis])
        self.image.set_extent(step.extent)
        x0, x1, y0, y1 = step.extent
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        self.ax.apply_aspect()
        self._fix_ticks()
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
        renderer = canvas.get_renderer()
        canvas.restore_region(self._background)
        self._paste(_opaque_words(table)[index])
        for axis in (self.ax.xaxis, self.ax.yaxis):
            for tick in axis.get_major_ticks(len(axis.get_majorticklocs())):
                self._texts.keep(tick.label1)
            self._texts.keep(axis.label)
        self.ax.draw(renderer)
        self.title.draw(renderer)
        self.record = record_of(self.fig, draw=False)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def _fix_ticks(self) -> None:
        """This frame's tick positions, asked of matplotlib's own locator once.

        The axes ask an axis for its ticks several times a draw (its label's position, the
        title's), each running the locator; a fixed locator holding its answer draws the same.
        """
        from matplotlib.ticker import FixedLocator

        for axis, locator in zip((self.ax.xaxis, self.ax.yaxis), self._locators):
            axis.set_major_locator(FixedLocator(locator()))

    def _paste(self, words: np.ndarray) -> None:
        """Put the grid's cells, ``(H, W)`` RGBA words (:func:`_opaque_words`), into the canvas
        under the panel, nearest cell per pixel.

        matplotlib's own resampling of the image is most of a frame's cost, so the image artist
        only holds the frame's colours (for :attr:`record`) and the axes draw their marks over
        these pixels.
        """
        buffer = np.asarray(self.fig.canvas.get_renderer().buffer_rgba())
        box = self.ax.get_window_extent()
        height = buffer.shape[0]
        c0, c1 = int(box.x0 + 0.5), int(box.x1 + 0.5)  # pixel edges: round half up
        r0, r1 = height - int(box.y1 + 0.5), height - int(box.y0 + 0.5)
        h, w = words.shape
        cols = np.floor((np.arange(c0, c1) + 0.5 - box.x0) / box.width * w).astype(np.intp)
        up = (height - np.arange(r0, r1) - 0.5 - box.y0) / box.height  # fraction from the bottom
        rows = np.floor(up * h).astype(np.intp)
        # Whole RGBA pixels as 32-bit words: one copy per pixel instead of four bytes.
        pixels = words.take(np.clip(rows, 0, h - 1), axis=0).take(np.clip(cols, 0, w - 1), axis=1)
        buffer.view(np.uint32)[r0:r1, c0:c1, 0] = pixels

    def legend_colours(self) -> list[RGB]:
        """The colours of the legend's marks (for :func:`save_gif`'s exact palette)."""
        return [c for leg in self.fig.legends for _, c in _legend_entries(leg)]

    def close(self) -> None:
        _pyplot().close(self.fig)


def _opaque_words(table: np.ndarray) -> np.ndarray:
    """``(K, 3)`` uint8 colours as opaque RGBA pixels, a 32-bit word each (the canvas layout)."""
    rgba = np.full((len(table), 4), 255, np.uint8)
    rgba[:, :3] = table
    return rgba.view(np.uint32)[:, 0]


class _MarginTexts:
    """The pixels that texts in the white margin (tick labels, axis labels) drew, kept by all that
    decides them, so that a text drawn again where it was is copied instead of typeset.

    :meth:`keep` routes a text's ``draw`` through :meth:`_draw`: the first time a text is drawn
    with a given string, place, font, colour and rotation, the pixels it changed are kept, with
    what was under them; a later identical text over identical pixels gets those pixels back
    (the same bytes matplotlib would draw), anything else is drawn by matplotlib. Typesetting is
    most of a frame's cost; a window that stands still repeats all its tick labels, a moving one
    its axis labels.
    """

    LIMIT = 4096  # texts kept; a long run of a moving window starts over when full

    def __init__(self) -> None:
        self._kept: dict[tuple, tuple] = {}
        self._routed: weakref.WeakSet = weakref.WeakSet()

    def keep(self, text) -> None:
        """Route ``text.draw`` through the kept pixels (once per text)."""
        if text in self._routed:
            return
        plain: Callable[[Any], None] = text.draw

        def draw(renderer) -> None:
            self._draw(text, plain, renderer)

        text.draw = draw
        self._routed.add(text)

    def _draw(self, text, plain: Callable[[Any], None], renderer) -> None:
        if not text.get_visible() or not text.get_text():
            plain(renderer)
            return
        box = text.get_window_extent(renderer)
        key = (text.get_text(), box.bounds, text.get_rotation(), str(text.get_color()),
               text.get_alpha(), hash(text.get_fontproperties()))
        buffer = np.asarray(renderer.buffer_rgba())
        height, width = buffer.shape[:2]
        c0, c1 = max(int(box.x0) - 2, 0), min(int(box.x1) + 3, width)
        r0, r1 = max(height - int(box.y1) - 3, 0), min(height - int(box.y0) + 2, height)
        region = buffer[r0:r1, c0:c1]
        kept = self._kept.get(key)
        if kept is not None:
            rect, changed, under, drawn = kept
            if rect == (r0, r1, c0, c1) and np.array_equal(region[changed], under):
                region[changed] = drawn
                return
        before = region.copy()
        plain(renderer)
        changed = (region != before).any(axis=-1)
        if len(self._kept) >= self.LIMIT:
            self._kept.clear()
        self._kept[key] = ((r0, r1, c0, c1), changed, before[changed], region[changed].copy())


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

