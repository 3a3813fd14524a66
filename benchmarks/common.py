"""What the benchmark scripts share: the commit they measured, how they time a call and how they
print a rate."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def git_commit(repo: Path = REPO) -> str:
    """The short hash of ``HEAD``, with " (+ uncommitted changes)" when the tracked files differ
    from it; "unknown" outside a git checkout or without git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo,
                                capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=repo, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + (" (+ uncommitted changes)" if dirty else "")


def median_time(fn, repeats: int, *, min_time: float = 0.0) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls (at least ``min_time`` s in all)."""
    times = []
    start = time.perf_counter()
    while len(times) < repeats or time.perf_counter() - start < min_time:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 10 * repeats:
            break
    return float(np.median(times))


def rate(x: float) -> str:
    """``x`` per second with a G, M or k prefix and 3 significant digits ("4.28 G"); the unit
    follows it."""
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if x >= scale:
            return f"{x / scale:.3g} {unit}"
    return f"{x:.3g} "
