"""Legend handles and track marks that several figures share (matplotlib, imported lazily)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from evgrid.errors import ParameterError
from evgrid.viz._backend import _mpl
from evgrid.viz.palette import RGB, ROBOT, TRACK
from evgrid.viz.record import _line_colours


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

