"""Writing one file atomically: the single place evgrid's writers put bytes on disk.

A file is written to a hidden temporary name beside its target and renamed over it, so a reader
never sees half a file and a failure leaves nothing behind. Whole output folders (the contract
with the user's disk) build on this in :mod:`evgrid.io` as well.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "current_umask"]


def current_umask() -> int:
    """The process's umask (read without changing it for longer than one call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically, with the permissions a plain ``open`` would give.

    Parameters
    ----------
    path : path-like
        The target; its folder must exist.
    data : bytes
        The whole content.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
