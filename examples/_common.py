"""Where the gallery scripts put their pictures: ``argv[1]``, else ``evgrid-out/examples/``."""

from __future__ import annotations

import io
import sys
from pathlib import Path

from evgrid.io.files import atomic_write


def output_path(name: str) -> Path:
    """The picture's path: the script's first argument, or ``evgrid-out/examples/NAME``."""
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("evgrid-out/examples") / name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def save(fig, name: str) -> Path:
    """Save a matplotlib figure as PNG atomically and say where."""
    path = output_path(name)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    atomic_write(path, buf.getvalue())
    print(f"wrote {path}")
    return path
