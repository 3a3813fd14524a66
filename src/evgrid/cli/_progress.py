"""The CLI's progress bar: tqdm on stderr (ETA, rate, ``TQDM_DISABLE``, notebook-safe)."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(
    iterable: Iterable[T],
    total: int | None = None,
    desc: str = "",
    *,
    stream: TextIO | None = None,
    unit: str = "step",
) -> Iterator[T]:
    """Yield the items of ``iterable`` while tqdm draws ``desc`` with count, rate and ETA.

    On a stream that is not a terminal tqdm redraws rarely (``mininterval`` 1 s), so logs stay
    readable; ``TQDM_DISABLE=1`` turns the bar off.
    """
    stream = sys.stderr if stream is None else stream
    interactive = hasattr(stream, "isatty") and stream.isatty()
    with tqdm(
        iterable,
        total=total,
        desc=desc,
        file=stream,
        unit=unit,
        dynamic_ncols=interactive,
        mininterval=0.1 if interactive else 1.0,
        leave=True,
    ) as bar:
        yield from bar
