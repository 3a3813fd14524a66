"""Pictures: colour mapping, image files and figures; evgrid's only matplotlib importer.

- :mod:`~evgrid.viz.palette`: grids, labels and ground truth as RGB arrays in the paper's
  colours, and the legend of each palette (pure NumPy).
- :mod:`~evgrid.viz.images`: pixels to PNG and GIF files, written atomically (Pillow).
- :mod:`~evgrid.viz.record`: what a figure drew, read back from it
  (:class:`~evgrid.viz.record.FigureRecord`), so that a test can compare its colours with its
  legend.
- :mod:`~evgrid.viz.panels`: rows of side-by-side grid panels, the demo's and the paper's
  figures.
- :mod:`~evgrid.viz.conflict`: the demo's plot of conflict pairs and evolutions.
- :mod:`~evgrid.viz.run_gif` and :mod:`~evgrid.viz.run_summary`: ``run.gif`` and
  ``summary.png`` of ``evgrid run``.

The figure modules import matplotlib lazily, inside the functions that draw, with the Agg
backend (:mod:`evgrid.viz._backend`): ``import evgrid`` never pulls it in.
"""

from evgrid.viz.conflict import plot_conflict_pairs
from evgrid.viz.images import save_gif, save_image, save_png
from evgrid.viz.palette import (
    CLASS_COLORS,
    CLASS_RECENT,
    FREE,
    MOVING,
    OBSTACLE,
    OCCUPIED,
    RECENTLY_FREE,
    RECENTLY_OCCUPIED,
    ROBOT,
    TRACK,
    UNKNOWN,
    Palette,
    class_palette,
    colours_in,
    labels_rgb,
    legend_gaps,
    occupancy_rgb,
    state_rgb,
    truth_rgb,
)
from evgrid.viz.panels import FrameRenderer, View, save_panels, view_of
from evgrid.viz.record import FigureRecord, record_of
from evgrid.viz.run_gif import (
    RUN_FRAME_SIZE,
    RUN_MAX_CELLS,
    RunRenderer,
    RunStep,
    run_frame,
    save_run_gif,
)
from evgrid.viz.run_summary import SUMMARY_SIZE, save_run_summary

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
    "RUN_FRAME_SIZE",
    "RUN_MAX_CELLS",
    "SUMMARY_SIZE",
    "TRACK",
    "UNKNOWN",
    "FigureRecord",
    "FrameRenderer",
    "Palette",
    "RunRenderer",
    "RunStep",
    "View",
    "class_palette",
    "colours_in",
    "labels_rgb",
    "legend_gaps",
    "occupancy_rgb",
    "plot_conflict_pairs",
    "record_of",
    "run_frame",
    "save_gif",
    "save_image",
    "save_panels",
    "save_png",
    "save_run_gif",
    "save_run_summary",
    "state_rgb",
    "truth_rgb",
    "view_of",
]
