"""Tables of a batch run: every recording's ``objects.csv`` gathered into one Parquet file.

``objects.parquet`` has the columns of ``objects.csv`` (``stamp, step, kind, x, y, sensor_x,
sensor_y, cells`` and any later ones such as ``track_id``) plus ``recording``, the name of the
recording's output folder, first. Needs the ``batch`` extra (pyarrow).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

from evgrid.errors import InputFormatError, ParameterError
from evgrid.io.files import atomic_write

__all__ = ["gather_objects"]


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        raise ParameterError(
            "objects.parquet needs pyarrow: pip install 'evgrid[batch]'"
        ) from None
    return pa, pacsv, pq


def gather_objects(sources: Sequence[tuple[str, Path]], target: Path) -> int:
    """Concatenate ``objects.csv`` files into one Parquet table, written atomically.

    Parameters
    ----------
    sources : sequence of (recording, path)
        The recording's name (the ``recording`` column) and its ``objects.csv``.
    target : Path
        The Parquet file to write.

    Returns
    -------
    int
        Rows written.
    """
    pa, pacsv, pq = _pyarrow()
    tables = []
    convert = pacsv.ConvertOptions(column_types={"stamp": pa.float64(), "step": pa.int64(),
                                                 "kind": pa.string(), "cells": pa.int64()})
    for name, path in sources:
        try:
            table = pacsv.read_csv(path, convert_options=convert)
        except (OSError, pa.ArrowInvalid) as err:
            raise InputFormatError(f"cannot read {path}: {err}") from None
        tables.append(table.add_column(0, "recording", pa.array([name] * table.num_rows,
                                                                 pa.string())))
    if tables:
        table = pa.concat_tables(tables, promote_options="default")
    else:
        table = pa.table({"recording": pa.array([], pa.string())})
    buf = io.BytesIO()
    pq.write_table(table, buf)
    atomic_write(target, buf.getvalue())
    return table.num_rows
