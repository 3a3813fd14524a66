"""A dependency-free progress bar for long CLI work, drawn on stderr."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar("T")


def progress(
    iterable: Iterable[T],
    total: int | None = None,
    desc: str = "",
    *,
    stream: TextIO | None = None,
    width: int = 30,
) -> Iterator[T]:
    """Yield the items of ``iterable`` while drawing ``desc [####....] k/total  rate/s`` on stderr.

    The bar is redrawn at most ten times a second; on a stream that is not a terminal it prints
    one final line only, so logs stay readable.
    """
    stream = sys.stderr if stream is None else stream
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    interactive = hasattr(stream, "isatty") and stream.isatty()
    start = time.perf_counter()
    last_draw = 0.0
    count = 0

    def draw(final: bool = False) -> None:
        elapsed = max(time.perf_counter() - start, 1e-9)
        rate = count / elapsed
        if total:
            filled = int(width * min(count, total) / total)
            bar = "#" * filled + "." * (width - filled)
            text = f"{desc} [{bar}] {count}/{total}  {rate:.1f}/s"
        else:
            text = f"{desc} {count}  {rate:.1f}/s"
        end = "\n" if final else ""
        stream.write(("\r" if interactive else "") + text + end)
        stream.flush()

    for item in iterable:
        yield item
        count += 1
        now = time.perf_counter()
        if interactive and now - last_draw > 0.1:
            draw()
            last_draw = now
    draw(final=True)
