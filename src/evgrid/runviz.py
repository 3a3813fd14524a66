"""Pictures of an ``evgrid run``: an animated GIF of the steps and a summary PNG.

Colours follow the paper's Fig. 2: grey unknown, black free, purple occupied, cyan recently
occupied; recently free is orange. Frames are RGB arrays with row 0 at the top (north up), so the
grid's rows (row 0 at the origin, ``y`` up) are flipped. The GIF goes through Pillow;
matplotlib, for the summary PNG only, is imported when that function runs.

(Kept apart from :mod:`evgrid.viz` to avoid editing it concurrently; it is meant to merge there.)
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["COLOURS", "render_step", "write_gif", "write_summary_png"]

COLOURS = {
    "unknown": (128, 128, 128),
    "free": (0, 0, 0),
    "occupied": (128, 0, 128),
    "recently_occupied": (0, 255, 255),
    "recently_free": (255, 140, 0),
}


def render_step(state, recently_occupied, recently_free, *, scale: int = 1) -> np.ndarray:
    """One step as an RGB image.

    Parameters
    ----------
    state : (H, W) array_like of int
        -1 unknown, 0 free, 1 occupied.
    recently_occupied, recently_free : (H, W) array_like of bool
    scale : int, keyword-only
        Pixels per cell.

    Returns
    -------
    (H * scale, W * scale, 3) ndarray of uint8
        Row 0 is the grid's last row (largest y).
    """
    state = np.asarray(state)
    image = np.empty(state.shape + (3,), dtype=np.uint8)
    image[...] = COLOURS["unknown"]
    image[state == 0] = COLOURS["free"]
    image[state == 1] = COLOURS["occupied"]
    image[np.asarray(recently_free, dtype=bool)] = COLOURS["recently_free"]
    image[np.asarray(recently_occupied, dtype=bool)] = COLOURS["recently_occupied"]
    image = image[::-1]
    if scale > 1:
        image = image.repeat(scale, axis=0).repeat(scale, axis=1)
    return np.ascontiguousarray(image)


def _replace_into(path: Path, write) -> None:
    tmp = path.parent / f".{path.name}.tmp-{uuid.uuid4().hex[:8]}{path.suffix}"
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_gif(path, frames: Sequence[np.ndarray], *, fps: float = 10.0) -> Path:
    """Write RGB frames (all the same shape) as a looping GIF, atomically."""
    from PIL import Image

    if not frames:
        raise ValueError("write_gif needs at least one frame")
    path = Path(path)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    duration = max(int(round(1000.0 / fps)), 20)

    def write(tmp: Path) -> None:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=duration, loop=0)

    _replace_into(path, write)
    return path


def write_summary_png(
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
) -> Path:
    """The run at a glance: the map with where flags fell, and the flags over time.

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
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    path = Path(path)
    fig, (ax_map, ax_time) = plt.subplots(
        1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.1, 1]}
    )
    base = np.where(canvas_state == 1, 2, np.where(canvas_state == 0, 1, 0))
    cmap = ListedColormap([np.array(COLOURS[k]) / 255 for k in ("unknown", "free", "occupied")])
    ax_map.imshow(base, origin="lower", extent=extent, cmap=cmap, vmin=0, vmax=2,
                  interpolation="nearest")
    flagged = np.ma.masked_where(flag_counts == 0, flag_counts)
    shown = ax_map.imshow(flagged, origin="lower", extent=extent, cmap="cool",
                          interpolation="nearest")
    fig.colorbar(shown, ax=ax_map, fraction=0.046, pad=0.04,
                 label="steps flagged recently occupied")
    if len(objects_xy):
        ax_map.scatter(objects_xy[:, 0], objects_xy[:, 1], s=2, c="yellow", alpha=0.3,
                       label="object centroids")
    if len(trajectory_xy) > 1:
        ax_map.plot(trajectory_xy[:, 0], trajectory_xy[:, 1], "-", color="lime", lw=1,
                    label="first sensor")
    ax_map.set_xlabel(f"x [m] ({frame_id})")
    ax_map.set_ylabel(f"y [m] ({frame_id})")
    ax_map.set_title("last known state, and where flags fell")
    ax_map.legend(loc="lower left", fontsize=8)
    t = np.asarray(stamps, dtype=np.float64) - (stamps[0] if len(stamps) else 0.0)
    ax_time.plot(t, occupied_flags, color=np.array(COLOURS["recently_occupied"]) / 255 * 0.8,
                 label="recently occupied cells")
    ax_time.plot(t, free_flags, color=np.array(COLOURS["recently_free"]) / 255,
                 label="recently free cells")
    ax_time.set_xlabel("time since first step [s]")
    ax_time.set_ylabel("cells per step")
    ax_time.legend()
    ax_time.set_title("flags over time")
    fig.suptitle(title)
    fig.tight_layout()

    def write(tmp: Path) -> None:
        fig.savefig(tmp, dpi=80, format="png")

    try:
        _replace_into(path, write)
    finally:
        plt.close(fig)
    return path
