"""How much memory a run will need, estimated from its geometry before anything is allocated.

Pure arithmetic on shapes: no file, no allocation. The front ends compare the estimate with the
memory the machine has (:func:`evgrid.io.system.available_memory`) and refuse a run that cannot
fit, with one line naming the estimate, the limit and the option that lowers it
(:func:`check_memory`), instead of letting the kernel's OOM killer end it (or the machine).

The bytes per cell are measured, not guessed: ``python benchmarks/memory.py`` runs ``evgrid run``
at several window and canvas sizes under ``tracemalloc`` and prints each estimate next to the
measured peak. The world canvas (the summary picture and the map, which grow with the robot's
path, not with the window) costs about 135 bytes a cell there (matplotlib's copies of the
canvas); the categorical detector and its sensor grids about 15 bytes a window cell.

The recording itself is not held: ``evgrid run`` reads it lazily, twice (a first pass keeps each
message's stamps, a second feeds the steps), so what grows with its length is a few numbers per
step (stamps, poses, counts, the output bag's index, the summary's plots): :data:`STEP_BYTES`.
And, for a ROS1 bag, rosbags' index of its messages, which its reader reads whole when it opens
the bag and holds while it is open: :data:`INDEX_BYTES_PER_MESSAGE` for every message of every
topic (ROS2 bags and MCAP files keep none per message).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

from evgrid.errors import ParameterError

__all__ = ["MemoryEstimate", "check_memory", "estimate_run_memory", "format_bytes"]

#: The interpreter with NumPy, Numba, rosbags and matplotlib loaded, before any grid.
BASE_BYTES = 150 * 10**6
#: Per window cell, categorical decision: state, prior, flags and the pool of outputs (the
#: measured 15 bytes with one sensor, with room for the transient arrays of one step).
WINDOW_BYTES_PER_CELL = 40
#: Per window cell and sensor: its scan grid, its hit/miss memory (two float32) and their shifts.
SENSOR_BYTES_PER_CELL = 24
#: Per window cell and subset of the frame, graded decision: float64 masses of the posterior,
#: the perception, the prediction and the fused masses, and their temporaries.
GRADED_BYTES_PER_MASS = 8 * 6
#: Per world-canvas cell: the canvas state, its flag counts, the map and the summary picture
#: (measured 135 bytes a cell; see the module docstring).
CANVAS_BYTES_PER_CELL = 140
#: Per GIF pixel kept until the GIF is written (RGB).
GIF_BYTES_PER_PIXEL = 3
#: Per step of the recording: its stamps and poses, the per-step counts, the output bag's index
#: and the summary's plots. Measured (``tests/test_cli_run.py``, ``benchmarks/BATCH.md``):
#: tracemalloc peaks grew by 1.0-2.8 kB a scan from 100 to 1000 scans of the stationary bag,
#: the resident set by 0.7 kB a scan from 1265 to 12650 (the messages are not held).
STEP_BYTES = 3000
#: Per message of a ROS1 bag, read or not: rosbags' index entry (its reader's ``IndexData``,
#: stamp, chunk and offset, in a list per topic), read when the bag is opened and held until
#: it is closed. Measured 143-144 bytes with rosbags 0.11.9 (``python benchmarks/memory.py
#: --reading``: what opening a recording holds, per extra message); ROS2 bags (SQLite3) and
#: MCAP files hold under a byte a message.
INDEX_BYTES_PER_MESSAGE = 150


def format_bytes(n: float) -> str:
    """``n`` bytes as a short decimal figure: ``'23.8 GB'``."""
    for unit, size in (
        ("EB", 1e18), ("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)
    ):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a run needs, by part.

    Attributes
    ----------
    base, window, canvas, pictures : int
        The loaded program; the rolling window (detector and sensor grids); the world canvas
        (summary picture and map); the pictures kept during the run (GIF frames).
    steps : int
        What grows with the recording's length: a few numbers per step (:data:`STEP_BYTES`).
    window_shape, canvas_shape : (int, int)
        The shapes the parts were estimated for.
    index : int
        rosbags' index of a ROS1 bag's messages, held while the bag is open
        (:data:`INDEX_BYTES_PER_MESSAGE`); 0 for other recordings.
    """

    base: int
    window: int
    canvas: int
    pictures: int
    window_shape: tuple[int, int]
    canvas_shape: tuple[int, int]
    steps: int = 0
    index: int = 0

    @property
    def total(self) -> int:
        return self.base + self.window + self.canvas + self.pictures + self.steps + self.index

    def largest(self) -> str:
        """The name of the largest part besides the base: ``"window"``, ``"canvas"``,
        ``"pictures"``, ``"steps"`` or ``"index"``."""
        parts = {"window": self.window, "canvas": self.canvas, "pictures": self.pictures,
                 "steps": self.steps, "index": self.index}
        return max(parts, key=parts.__getitem__)


def _cells(shape) -> int:
    rows, cols = (int(v) for v in shape)
    if rows < 0 or cols < 0:
        raise ParameterError(f"a grid shape must be non-negative, got {tuple(shape)!r}")
    return rows * cols  # Python ints: no overflow for absurd sizes


def estimate_run_memory(
    window_shape: tuple[int, int],
    *,
    n_sensors: int,
    canvas_shape: tuple[int, int] = (0, 0),
    frame_size: int = 4,
    decision: str = "categorical",
    gif_frames: int = 0,
    gif_frame_shape: tuple[int, int] = (0, 0),
    steps: int = 0,
    indexed_messages: int = 0,
) -> MemoryEstimate:
    """Estimate the memory of one run from its geometry, its frame and its outputs.

    Parameters
    ----------
    window_shape : (H, W)
        The rolling window, cells.
    n_sensors : int, keyword-only
    canvas_shape : (H, W), keyword-only
        The world canvas of the summary picture and the map (the path's bounding box plus half
        a window on each side), cells; (0, 0) without one.
    frame_size : int, keyword-only
        ``2**n`` for a frame of ``n`` elements (4: free, occupied).
    decision : {"categorical", "graded"}, keyword-only
        The detector's decision (graded keeps float masses per cell).
    gif_frames : int, keyword-only
        Frames kept for the GIF.
    gif_frame_shape : (H, W), keyword-only
        Pixels of one GIF frame.
    steps : int, keyword-only
        Steps of the run (the recording's length; its messages are read lazily, not held).
    indexed_messages : int, keyword-only
        Messages the recording's reader holds an index entry for while it is open: every
        message of a ROS1 bag (:attr:`evgrid.io.Recording.indexed_messages`), 0 otherwise.

    Returns
    -------
    MemoryEstimate

    Examples
    --------
    >>> e = estimate_run_memory((40000, 40000), n_sensors=1, canvas_shape=(40002, 40002))
    >>> format_bytes(e.total), e.largest()
    ('327 GB', 'canvas')
    """
    window_cells = _cells(window_shape)
    per_cell = WINDOW_BYTES_PER_CELL + SENSOR_BYTES_PER_CELL * int(n_sensors)
    if decision == "graded":
        per_cell += GRADED_BYTES_PER_MASS * int(frame_size)
    return MemoryEstimate(
        base=BASE_BYTES,
        window=window_cells * per_cell,
        canvas=_cells(canvas_shape) * CANVAS_BYTES_PER_CELL,
        pictures=int(gif_frames) * _cells(gif_frame_shape) * GIF_BYTES_PER_PIXEL,
        # the shapes are (rows, cols) pairs (see the signature); tuple() loses their length
        window_shape=cast("tuple[int, int]", tuple(int(v) for v in window_shape)),
        canvas_shape=cast("tuple[int, int]", tuple(int(v) for v in canvas_shape)),
        steps=max(0, int(steps)) * STEP_BYTES,
        index=max(0, int(indexed_messages)) * INDEX_BYTES_PER_MESSAGE,
    )


def check_memory(estimate: MemoryEstimate, limit: int | None, *, lowered_by: dict[str, str],
                 what: str = "this run") -> None:
    """Refuse a run whose grids would not fit in ``limit`` bytes (no check when it is None).

    The base (the loaded program) is already allocated when a front end checks, so only the
    rest of the estimate is compared with the memory still available.

    Parameters
    ----------
    estimate : MemoryEstimate
    limit : int or None
        The memory available to the process, bytes.
    lowered_by : dict of str to str, keyword-only
        For each part (``"window"``, ``"canvas"``, ``"pictures"``, ``"steps"``, ``"index"``), the
        options that lower it, named in the message for the largest part.
    what : str, keyword-only
        How the message names the run.

    Raises
    ------
    ParameterError
        One line: the estimate (and its largest part), the limit, and the options that lower it.
    """
    need = estimate.total - estimate.base
    if limit is None or need <= limit:
        return
    part = estimate.largest()
    shape = {"window": estimate.window_shape, "canvas": estimate.canvas_shape}.get(part)
    described = {
        "window": "the rolling window",
        "canvas": "the world canvas of the summary picture and the map",
        "pictures": "the GIF frames",
        "steps": "the per-step records of a long recording",
        "index": "rosbags' index of every message of the ROS1 bag",
    }[part]
    cells = f", {shape[0]} x {shape[1]} cells" if shape else ""
    amount = getattr(estimate, part)
    raise ParameterError(
        f"{what} would need about {format_bytes(need)} more memory ({described}{cells}: "
        f"{format_bytes(amount)}), more than the {format_bytes(limit)} available; "
        f"{lowered_by.get(part, 'use a smaller grid')}"
    )


def window_cells_for(size: float, resolution: float) -> int:
    """Cells a side of a square window of ``size`` metres: ``ceil(size / resolution)``.

    Computed without allocating, and without overflow for absurd sizes.
    """
    if not (math.isfinite(size) and math.isfinite(resolution) and size > 0 and resolution > 0):
        raise ParameterError(
            f"size and resolution must be finite and > 0 metres, got {size!r} and {resolution!r}"
        )
    return int(math.ceil(size / resolution - 1e-9))
