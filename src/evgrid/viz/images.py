"""Pixels to PNG and GIF files, written atomically (Pillow; no matplotlib).

Files go through :func:`evgrid.io.files.atomic_write`. A GIF with a legend keeps the legend's
colours exactly (:func:`save_gif`'s ``colours``).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from evgrid.errors import ParameterError
from evgrid.viz.palette import RGB

__all__ = ["save_gif", "save_image", "save_png"]


def _write(path, data: bytes) -> None:
    from evgrid.io.files import atomic_write

    atomic_write(Path(path), data)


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

