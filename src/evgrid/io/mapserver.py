"""map_server maps: a YAML file naming an image (PGM, PNG, ...) plus its metadata.

Reading follows ROS map_server (``map_server/src/image_loader.cpp``): a pixel's value ``v`` in
0..255 (the mean of the colour channels) gives ``p = (255 - v) / 255`` (or ``v / 255`` when
``negate: 1``). In ``mode: trinary`` (the default) ``p > occupied_thresh`` is occupied (100),
``p < free_thresh`` is free (0) and anything else is unknown (-1). ``mode: scale`` maps the
values in between linearly to 1..99 (``1 + 98 * (p - free) / (occupied - free)``), and ``mode: raw``
keeps ``v`` as the value. Image row 0 is the top of the map (largest y), so rows are flipped to
evgrid's convention (row 0 at the origin). An alpha channel, if any, is ignored.

Writing follows map_saver: free is 254, occupied 0, unknown 205 in an 8-bit binary PGM (P5);
values 1..99 are written as occupied when above ``occupied_thresh * 100``, free when below
``free_thresh * 100`` and unknown otherwise. Both files appear atomically.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np

from evgrid.errors import InputFormatError, ParameterError
from evgrid.io.files import atomic_write

__all__ = ["read_map", "write_map"]

MapMode = Literal["trinary", "scale", "raw"]
_REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")


def _parse_yaml(text: str, path: Path) -> dict:
    """map_server's YAML, read with ruamel.yaml in safe mode (comments, quotes, block lists)."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        meta = YAML(typ="safe", pure=True).load(text)
    except YAMLError as err:
        where = getattr(err, "problem_mark", None)
        line = f" line {where.line + 1}" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise InputFormatError(f"{path.name}{line}: not valid YAML ({problem})") from None
    if not isinstance(meta, dict):
        raise InputFormatError(
            f"{path.name}: expected a mapping of 'key: value' lines, got {type(meta).__name__}"
        )
    return meta


def read_map(yaml_path, *, mode: MapMode | None = None):
    """Read a map_server map.

    Parameters
    ----------
    yaml_path : str or Path
        The map's YAML file; its ``image`` is relative to the YAML's folder unless absolute.
    mode : {"trinary", "scale", "raw"}, optional, keyword-only
        Overrides the YAML's ``mode`` (default "trinary" when the YAML has none).

    Returns
    -------
    geometry : GridGeometry
        Resolution, shape and origin from the YAML, ``frame_id="map"``.
    data : (H, W) ndarray of int8
        OccupancyGrid values, row 0 at the origin (raw mode: uint8 pixel values).

    Raises
    ------
    InputFormatError
        A missing file or key, a rotated origin, thresholds outside [0, 1], or an unreadable image.
    """
    from PIL import Image

    from evgrid.grid import GridGeometry

    path = Path(yaml_path)
    if not path.is_file():
        raise InputFormatError(f"map YAML {str(path)!r} does not exist")
    meta = _parse_yaml(path.read_text(), path)
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise InputFormatError(
            f"{path.name} lacks {', '.join(missing)}; map_server needs {_REQUIRED}"
        )
    mode = mode or meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise InputFormatError(f"{path.name}: mode must be trinary, scale or raw, got {mode!r}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise InputFormatError(f"{path.name}: origin must be [x, y, yaw], got {origin!r}")
    try:
        ox, oy, yaw = (float(v) for v in origin)
        resolution = float(meta["resolution"])
        occupied, free = float(meta["occupied_thresh"]), float(meta["free_thresh"])
        negate = int(meta.get("negate", 0))
    except (TypeError, ValueError) as err:
        raise InputFormatError(f"{path.name}: a numeric field is not a number ({err})") from None
    if abs(yaw) > 1e-9:
        raise InputFormatError(
            f"{path.name}: origin yaw {yaw} is not supported; evgrid grids are axis-aligned (yaw 0)"
        )
    if not (0.0 <= free <= occupied <= 1.0):
        raise InputFormatError(
            f"{path.name}: need 0 <= free_thresh <= occupied_thresh <= 1, got {free}, {occupied}"
        )
    image_path = Path(str(meta["image"]))
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        with Image.open(image_path) as image:
            image.load()
            pixels = np.asarray(image)
    except Image.DecompressionBombError as err:
        raise InputFormatError(
            f"map image {str(image_path)!r} is too large to decode safely ({err})"
        ) from None
    except (OSError, ValueError) as err:
        raise InputFormatError(f"cannot read map image {str(image_path)!r}: {err}") from None
    if pixels.ndim == 3:
        channels = pixels.shape[2]
        colour = pixels[..., : 3 if channels >= 3 else 1]  # map_server ignores alpha
        value = colour.astype(np.float64).mean(axis=2)
    else:
        value = pixels.astype(np.float64)
    if pixels.dtype == np.uint16:  # 16-bit PGMs: map_server works on 8-bit values
        value = value / 257.0
    value = np.flipud(value)  # image row 0 is the map's top (largest y)
    geometry = GridGeometry(
        resolution=resolution, shape=value.shape, origin=(ox, oy), frame_id="map"
    )
    if mode == "raw":
        return geometry, np.rint(value).astype(np.uint8)
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    data = np.full(value.shape, -1, dtype=np.int8)
    data[p > occupied] = 100
    data[p < free] = 0
    if mode == "scale" and occupied > free:
        between = (p >= free) & (p <= occupied)
        scaled = 1.0 + 98.0 * (p[between] - free) / (occupied - free)
        data[between] = np.clip(scaled, 1, 99).astype(np.int8)  # map_server truncates
    return geometry, data


def write_map(
    yaml_path,
    data,
    geometry,
    *,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
    image_name: str | None = None,
) -> Path:
    """Write OccupancyGrid values as a map_server map (trinary PGM + YAML), atomically.

    Parameters
    ----------
    yaml_path : str or Path
        The YAML to write; the PGM goes beside it (``image_name``, default the YAML's stem +
        ``.pgm``).
    data : (H, W) array_like of int
        OccupancyGrid values (-1 unknown, 0..100), row 0 at the origin.
    geometry : GridGeometry
        Resolution and origin written to the YAML (shape must be ``(H, W)``).
    occupied_thresh, free_thresh : float, keyword-only
        Written to the YAML; map_saver's defaults.

    Returns
    -------
    Path
        The YAML path.
    """
    data = np.asarray(data)
    if data.ndim != 2 or data.shape != tuple(geometry.shape):
        raise ParameterError(f"data must be (H, W) = {tuple(geometry.shape)}, got {data.shape}")
    if not (0.0 <= free_thresh <= occupied_thresh <= 1.0):
        raise ParameterError(
            f"need 0 <= free_thresh <= occupied_thresh <= 1, got {free_thresh}, {occupied_thresh}"
        )
    bad = (data < -1) | (data > 100)
    if bad.any():
        raise ParameterError(f"data must hold -1 or 0..100, found {data[bad].flat[0]}")
    yaml_path = Path(yaml_path)
    image_name = image_name or yaml_path.stem + ".pgm"
    pixels = np.full(data.shape, 205, dtype=np.uint8)
    known = data >= 0
    pixels[known & (data > occupied_thresh * 100)] = 0
    pixels[known & (data < free_thresh * 100)] = 254
    pixels = np.flipud(pixels)
    height, width = pixels.shape
    pgm = f"P5\n# evgrid map, {geometry.resolution:g} m/pix\n{width} {height}\n255\n".encode()
    ox, oy = geometry.origin
    yaml_text = (
        f"image: {image_name}\n"
        f"resolution: {_fmt(geometry.resolution)}\n"
        f"origin: [{_fmt(ox)}, {_fmt(oy)}, 0.0]\n"
        f"negate: 0\n"
        f"occupied_thresh: {_fmt(occupied_thresh)}\n"
        f"free_thresh: {_fmt(free_thresh)}\n"
        f"mode: trinary\n"
    )
    atomic_write(yaml_path.parent / image_name, pgm + pixels.tobytes())
    atomic_write(yaml_path, yaml_text.encode())
    return yaml_path


def _fmt(value: float) -> str:
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"map metadata must be finite, got {value}")
    return repr(value)
