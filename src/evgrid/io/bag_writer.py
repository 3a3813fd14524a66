"""Writing detector results to a ROS recording that rviz and Foxglove open.

The output's name chooses the format (or pass ``format=`` explicitly):

==============  ============================================================
name            format
==============  ============================================================
``*.bag``       ROS1 bag (v2.0), ROS1 Noetic message definitions
``*.mcap``      a single MCAP file with ROS2 (CDR) messages, Humble definitions
no suffix       a ROS2 bag folder (``metadata.yaml`` + sqlite3 ``.db3``)
==============  ============================================================

Each step becomes three ``nav_msgs/OccupancyGrid`` messages with the same header (stamp = the step's
sensor stamp, ``frame_id`` = the grid's fixed frame) and the same ``info`` (the step's geometry;
the grid can move with a rolling window):

- ``/evgrid/state``: 0 free, 100 occupied, -1 unknown;
- ``/evgrid/recently_occupied`` and ``/evgrid/recently_free``: 100 where the cell is flagged,
  0 where it is not flagged but its state is known (free or occupied), -1 where the state is
  unknown. rviz's "map" colour scheme thus shows flags black on a light known area.

Writing is atomic: everything goes to a temporary sibling of the output (same folder, hence same
file system), which replaces the output only when the writer closes without an error. On an error
the temporary is removed and any previous output is left untouched.
"""

from __future__ import annotations

import os
import shutil
import uuid
from dataclasses import fields as dataclass_fields
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from evgrid.errors import GeometryError, InputFormatError, ParameterError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys.store import Typestore

__all__ = [
    "FLAG_TOPICS",
    "RECENTLY_FREE_TOPIC",
    "RECENTLY_OCCUPIED_TOPIC",
    "STATE_TOPIC",
    "GridBagWriter",
    "OutputFormat",
    "flags_to_occupancy",
    "output_format",
    "state_to_occupancy",
]

#: The formats a :class:`GridBagWriter` writes (the module table; :func:`output_format`).
OutputFormat = Literal["rosbag1", "rosbag2", "mcap"]
STATE_TOPIC = "/evgrid/state"
RECENTLY_OCCUPIED_TOPIC = "/evgrid/recently_occupied"
RECENTLY_FREE_TOPIC = "/evgrid/recently_free"
#: The two flag topics, in the order a step writes them (the ROS node publishes the same).
FLAG_TOPICS = (RECENTLY_OCCUPIED_TOPIC, RECENTLY_FREE_TOPIC)
_GRID_TYPE = "nav_msgs/msg/OccupancyGrid"


def output_format(path, format: OutputFormat | None = None) -> OutputFormat:
    """The format an output path asks for (see the module table), or ``format`` if given.

    Parameters
    ----------
    path : path-like
        The output: a ``.bag`` file, an ``.mcap`` file, or a folder name with no suffix.
    format : {"rosbag1", "rosbag2", "mcap"}, optional
        Overrides the suffix.

    Returns
    -------
    OutputFormat
        ``"rosbag1"``, ``"rosbag2"`` or ``"mcap"``.

    Raises
    ------
    ParameterError
        An unknown ``format``, or a suffix other than ``.bag``, ``.mcap`` or none.

    Examples
    --------
    >>> output_format("run.bag"), output_format("run"), output_format("run.bag", "mcap")
    ('rosbag1', 'rosbag2', 'mcap')
    """
    if format is not None:
        if format not in ("rosbag1", "rosbag2", "mcap"):
            raise ParameterError(
                f"format must be 'rosbag1', 'rosbag2' or 'mcap', got {format!r}"
            )
        return format
    suffix = Path(path).suffix.lower()
    if suffix == ".bag":
        return "rosbag1"
    if suffix == ".mcap":
        return "mcap"
    if suffix == "":
        return "rosbag2"
    raise ParameterError(
        f"output {str(path)!r}: the name must end in .bag (ROS1) or .mcap, or have no suffix "
        "(a ROS2 bag folder)"
    )


def state_to_occupancy(state) -> np.ndarray:
    """Detector states (-1 unknown, 0 free, 1 occupied) as OccupancyGrid values (-1, 0, 100).

    Parameters
    ----------
    state : (H, W) array_like of int

    Returns
    -------
    (H, W) ndarray of int8
    """
    state = np.asarray(state)
    bad = ~np.isin(state, (-1, 0, 1))
    if bad.any():
        raise ParameterError(
            f"state must hold -1 (unknown), 0 (free) or 1 (occupied), found {state[bad].flat[0]!r}"
        )
    out = np.full(state.shape, -1, dtype=np.int8)
    out[state == 0] = 0
    out[state == 1] = 100
    return out


def flags_to_occupancy(flags, state) -> np.ndarray:
    """A flag mask as OccupancyGrid values: 100 flagged, 0 known and not flagged, -1 unknown.

    Parameters
    ----------
    flags : (H, W) array_like of bool
    state : (H, W) array_like of int
        Detector states; -1 marks unknown cells.

    Returns
    -------
    (H, W) ndarray of int8
    """
    flags = np.asarray(flags, dtype=bool)
    state = np.asarray(state)
    if flags.shape != state.shape:
        raise GeometryError(f"flags have shape {flags.shape}, state has {state.shape}")
    out = np.where(state >= 0, np.int8(0), np.int8(-1)).astype(np.int8)
    out[flags] = 100
    return out


class GridBagWriter:
    """Write evgrid steps as three OccupancyGrid topics (see the module docstring).

    Use it as a context manager; the output appears only when the block ends without an error::

        with GridBagWriter(out / "evgrid.bag") as bag:
            bag.write_step(stamp, geometry, state, recently_occupied, recently_free)

    Parameters
    ----------
    path : str or Path
        Output ``.bag``, ``.mcap`` or ROS2 folder.
    format : {"rosbag1", "rosbag2", "mcap"}, optional, keyword-only
        Overrides the choice by name.
    overwrite : bool, keyword-only
        Replace an existing output (default: refuse).
    compress : bool, keyword-only
        Compress the chunks (default): LZ4 for ROS1 bags, zstd chunks for MCAP (both read by
        ROS, rviz's tools and Foxglove); ROS2 sqlite3 folders are written uncompressed. Grids
        compress about 50-fold.
    """

    def __init__(self, path, *, format: OutputFormat | None = None, overwrite: bool = False,
                 compress: bool = True):
        self.path = Path(path)
        self.format: OutputFormat = output_format(self.path, format)
        self.overwrite = bool(overwrite)
        self.compress = bool(compress)
        if self.path.exists() and not self.overwrite:
            raise ParameterError(f"output {str(self.path)!r} exists; pass overwrite=True")
        if not self.path.parent.is_dir():
            raise ParameterError(f"output folder {str(self.path.parent)!r} does not exist")
        self._tmp: Path | None = None
        self._writer: Writer1 | Writer2 | None = None
        self._connections: dict[str, Connection] = {}
        self._typestore: Typestore | None = None
        self._seq = 0
        self.steps_written = 0

    # -- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> GridBagWriter:
        from rosbags.typesys import Stores, get_typestore

        tag = f".{self.path.name}.tmp-{uuid.uuid4().hex[:8]}"
        if self.format == "rosbag1":
            from rosbags.rosbag1 import Writer as Writer1

            self._tmp = self.path.parent / (tag + ".bag")
            self._typestore = get_typestore(Stores.ROS1_NOETIC)
            self._writer = Writer1(self._tmp)
            if self.compress:
                self._writer.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2
            from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

            # rosbags names the data file after its folder: write evgrid/evgrid.db3 (or
            # evgrid.mcap) inside a hidden container, so the names are final from the start.
            self._tmp = self.path.parent / tag
            self._tmp.mkdir()
            stem = self.path.stem if self.format == "mcap" else self.path.name
            self._typestore = get_typestore(Stores.ROS2_HUMBLE)
            plugin = StoragePlugin.MCAP if self.format == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(self._tmp / stem, version=8, storage_plugin=plugin)
            if self.compress and self.format == "mcap":
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        for topic in (STATE_TOPIC, *FLAG_TOPICS):
            self._connections[topic] = self._writer.add_connection(
                topic, _GRID_TYPE, typestore=self._typestore
            )
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def close(self) -> None:
        """Finish the recording and move it into place."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            writer.close()
            self._commit()
        except BaseException:
            self._remove_tmp()
            raise

    def abort(self) -> None:
        """Drop everything written so far; the output is not created or changed."""
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.close()
            except Exception:  # the temporary goes anyway
                pass
        self._remove_tmp()

    def _remove_tmp(self) -> None:
        if self._tmp is not None and self._tmp.exists():
            if self._tmp.is_dir():
                shutil.rmtree(self._tmp, ignore_errors=True)
            else:
                self._tmp.unlink()
        self._tmp = None

    def _commit(self) -> None:
        assert self._tmp is not None
        if self.format == "mcap":
            source = self._tmp / self.path.stem / f"{self.path.stem}.mcap"
        elif self.format == "rosbag2":
            source = self._tmp / self.path.name
        else:
            source = self._tmp
        if self.path.is_dir() and not self.path.is_symlink():
            # os.replace cannot put a folder over a non-empty folder: set the old one aside first
            trash = self.path.parent / f".{self.path.name}.old-{uuid.uuid4().hex[:8]}"
            os.replace(self.path, trash)
            os.replace(source, self.path)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(source, self.path)
        self._remove_tmp()

    # -- messages --------------------------------------------------------------------------
    def _grid_message(self, stamp: float, geometry, data: np.ndarray):
        ts = self._typestore
        assert ts is not None  # set by __enter__, before any message is built
        types = ts.types
        sec = int(np.floor(stamp))
        nanosec = int(round((stamp - sec) * 1e9))
        if nanosec >= 1_000_000_000:
            sec, nanosec = sec + 1, nanosec - 1_000_000_000
        time = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        header_cls = types["std_msgs/msg/Header"]
        # rosbags builds its message classes as dataclasses but types them as a MsgType Protocol
        header_fields = {f.name for f in dataclass_fields(header_cls)}  # type: ignore[arg-type]
        header_args = {"stamp": time, "frame_id": geometry.frame_id}
        if "seq" in header_fields:  # ROS1 headers carry a sequence number
            header_args["seq"] = self._seq
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](
                x=float(geometry.origin[0]), y=float(geometry.origin[1]), z=0.0
            ),
            orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        info = types["nav_msgs/msg/MapMetaData"](
            map_load_time=time, resolution=float(geometry.resolution),
            width=int(geometry.shape[1]), height=int(geometry.shape[0]), origin=pose,
        )
        return types[_GRID_TYPE](
            header=header_cls(**header_args), info=info,
            data=np.ascontiguousarray(data, dtype=np.int8).reshape(-1),
        )

    def write_step(self, stamp: float, geometry, state, recently_occupied, recently_free) -> None:
        """Append one step.

        Parameters
        ----------
        stamp : float
            The step's sensor header stamp, seconds (>= 0).
        geometry : GridGeometry
            The step's grid; ``frame_id`` is the fixed frame.
        state : (H, W) array_like of int
            Detector states (-1 unknown, 0 free, 1 occupied).
        recently_occupied, recently_free : (H, W) array_like of bool
            The step's flags.
        """
        if self._writer is None:
            raise InputFormatError("GridBagWriter is not open; use it in a with block")
        stamp = float(stamp)
        if not (np.isfinite(stamp) and stamp >= 0.0):
            raise ParameterError(f"stamp must be finite seconds >= 0, got {stamp!r}")
        state = np.asarray(state)
        if state.shape != tuple(geometry.shape):
            raise GeometryError(f"state has shape {state.shape}, the geometry {geometry.shape}")
        grids = {
            STATE_TOPIC: state_to_occupancy(state),
            RECENTLY_OCCUPIED_TOPIC: flags_to_occupancy(recently_occupied, state),
            RECENTLY_FREE_TOPIC: flags_to_occupancy(recently_free, state),
        }
        timestamp = int(round(stamp * 1e9))
        ts = self._typestore
        assert ts is not None  # set by __enter__ together with the writer
        serialize = ts.serialize_ros1 if self.format == "rosbag1" else ts.serialize_cdr
        for topic, data in grids.items():
            msg = self._grid_message(stamp, geometry, data)
            self._writer.write(self._connections[topic], timestamp, serialize(msg, _GRID_TYPE))
        self._seq += 1
        self.steps_written += 1
