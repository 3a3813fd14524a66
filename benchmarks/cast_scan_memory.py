"""Does the ray-casting kernel keep memory per call? (issue 12, a suspected 400 B a call.)

Calls ``evgrid._kernels.raycast.cast_scan`` (numba; with ``beam_clear=None`` and with an array)
or the checked wrapper ``evgrid.sensors.scan_to_grid`` (deskewed, with dropout limits) N times
after 2000 warm-up calls, and prints, at each quarter, the growth per call of the memory
tracemalloc traces (Python and NumPy allocations) and of the resident set (numba's own too)::

    python benchmarks/cast_scan_memory.py 100000 none      # kernel, beam_clear=None
    python benchmarks/cast_scan_memory.py 100000 array     # kernel, beam_clear array
    python benchmarks/cast_scan_memory.py 100000 wrapper   # scan_to_grid
    TRACE=0 python benchmarks/cast_scan_memory.py 1000000 none   # resident set only
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
import tracemalloc

import numpy as np

from evgrid._kernels.raycast import cast_scan


def resident_kb() -> int:
    with open(f"/proc/{os.getpid()}/status") as status:
        for line in status:
            if line.startswith("VmRSS"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc/self/status")


def main(n: int, variant: str) -> None:
    out = np.full((40, 40), -1, dtype=np.int8)
    ranges = np.linspace(0.5, 1.5, 90)
    silent = np.zeros(90, dtype=np.bool_)
    clear = np.full(90, 1.0) if variant == "array" else None
    if variant == "wrapper":
        from evgrid.grid import GridGeometry
        from evgrid.sensors import Scan, scan_to_grid

        geometry = GridGeometry(0.05, (40, 40))
        scan = Scan(ranges, angle_min=-0.7, angle_increment=0.0157, range_min=0.05,
                    range_max=5.0, stamp=0.0, time_increment=1e-4)

    def call() -> None:
        if variant == "wrapper":
            scan_to_grid(scan, geometry, (1.0, 1.0, 0.1), end_pose=(1.01, 1.0, 0.11),
                         dropout_gap=3, hit_margin=0.1)
            return
        out.fill(-1)
        cast_scan(out, ranges, -0.7, 0.0157, 0.05, 5.0, 5.0, True, 20.0, 20.0, 0.1, 20.0,
                  math.inf, silent, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, clear)

    for _ in range(2000):
        call()
    gc.collect()
    traced = os.environ.get("TRACE", "1") == "1"
    if traced:
        tracemalloc.start()
    traced0 = tracemalloc.get_traced_memory()[0] if traced else 0
    resident0 = resident_kb()
    started = time.time()
    marks = []
    for k in range(1, n + 1):
        call()
        if k % max(1, n // 4) == 0:
            gc.collect()
            now = tracemalloc.get_traced_memory()[0] if traced else 0
            marks.append((k, now - traced0, resident_kb() - resident0))
    print(f"{variant}, {n} calls, {time.time() - started:.1f} s: " + "; ".join(
        f"{k}: traced {grown / k:.2f} B/call, resident {kb * 1024 / k:.2f} B/call ({kb} kB)"
        for k, grown, kb in marks))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000,
         sys.argv[2] if len(sys.argv) > 2 else "none")
