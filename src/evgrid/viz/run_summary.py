"""``summary.png`` of ``evgrid run``: a recording at a glance, :data:`SUMMARY_SIZE` pixels.

Where flags fell on the last known map, the recently occupied objects over time with the tracks,
and the flagged cells per step (:func:`save_run_summary`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from evgrid.errors import ParameterError
from evgrid.viz._backend import _mpl, _pyplot
from evgrid.viz._marks import _draw_tracks, _legend, _patches, _track_handle, _track_table
from evgrid.viz.images import _write
from evgrid.viz.palette import (
    FREE,
    OCCUPIED,
    RECENTLY_FREE,
    RECENTLY_OCCUPIED,
    ROBOT,
    TRACK,
    UNKNOWN,
)
from evgrid.viz.record import FigureRecord, record_of

__all__ = ["SUMMARY_SIZE", "save_run_summary"]

#: (width, height) in pixels of ``summary.png`` (:func:`save_run_summary`).
SUMMARY_SIZE = (1280, 520)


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

