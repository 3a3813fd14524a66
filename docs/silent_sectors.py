"""Which beams of the moving wheelchair's laser fall silent: ``python docs/silent_sectors.py``.

Runs :class:`evgrid.sensors.SilentBeams` over the scans of the shared moving bag, with the
laser's heading from ``/odom`` (as ``evgrid run --odom /odom`` places it), for windows of scans
and for turns, and prints, for each: how many beams besides the sectors that never return in the
whole recording are silent on average, and from which scan on 90 % of those sectors are silent.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from evgrid.errors import EvgridError
from evgrid.io.bag import Recording
from evgrid.sensors import SilentBeams
from evgrid.transforms import compose, interpolate_poses

MOVING = (Path(__file__).resolve().parent.parent / ".." / "shared" / "data"
          / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag")
LASER_ON_BASE = (0.850326, 0.235214, 0.734547)  # SOURCES.md: base_link -> left_laser


def main() -> int:
    with Recording(MOVING) as rec:
        scans = sorted(rec.read("/scan"), key=lambda s: s.stamp)
        odom = sorted(rec.read("/odom"), key=lambda o: o.stamp)
    stamps = np.array([o.stamp for o in odom])
    poses = np.array([[o.x, o.y, o.yaw] for o in odom])
    placed = []
    for scan in scans:
        try:
            pose = interpolate_poses(stamps, poses, scan.stamp, tolerance=0.1)
        except EvgridError:
            continue  # before the odometry starts: evgrid run skips the scan
        placed.append((scan, compose(pose, LASER_ON_BASE)[2]))
    never = ~np.any([s.returns() for s, _ in placed], axis=0)
    degrees = np.degrees(placed[0][0].angles)
    runs = np.split(np.flatnonzero(never), np.flatnonzero(np.diff(np.flatnonzero(never)) > 1) + 1)
    print(f"{len(placed)} scans with a pose; beams that never return: " + ", ".join(
        f"{degrees[r[0]]:.1f}..{degrees[r[-1]]:.1f} deg ({len(r)})" for r in runs if len(r)))
    for label, finder in (("window 10 scans", SilentBeams(10)),
                          ("window 50 scans", SilentBeams(50)),
                          ("turn 30 deg", SilentBeams(turn=30.0)),
                          ("turn 45 deg", SilentBeams(turn=45.0)),
                          ("turn 90 deg", SilentBeams(turn=90.0))):
        extra, found = [], None
        for k, (scan, heading) in enumerate(placed):
            silent = finder.update(scan, heading=heading)
            extra.append(int((silent & ~never).sum()))
            if found is None and silent[never].mean() >= 0.9:
                found = k
        print(f"{label}: {np.mean(extra):.1f} other beams silent on average (at most "
              f"{max(extra)}); the never-returning beams silent from scan {found}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
