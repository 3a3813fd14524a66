"""matplotlib for evgrid's figures: imported lazily with the Agg backend, colours in its terms.

``import evgrid`` never pulls matplotlib in: every figure module calls :func:`_pyplot` inside
the functions that draw.
"""

from __future__ import annotations

from collections.abc import Sequence

# A mark with this gid explains itself (a scale bar, a labelled line): not a legend matter.
_LABELLED = "evgrid-labelled"


def _mpl(rgb: Sequence[int]) -> tuple[float, float, float]:
    return (rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

