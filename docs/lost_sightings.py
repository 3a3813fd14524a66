"""Which walking sightings one ``evgrid run`` configuration flags and another does not, and why.

::

    python docs/lost_sightings.py [--a "OPTIONS"] [--b "OPTIONS"] [--tracks]

Both configurations run ``evgrid run``'s own reading and pipeline on the annotated moving bag
(``--sensor /scan --odom /odom`` plus each one's options; default ``--a ""``: the defaults,
scan matching on; ``--b "--no-scan-matching"``: the odometry as given), scored as
``docs/score_moving.py`` scores ``objects.csv`` (both kinds; ``--tracks``: ``tracks.csv``'s
confirmed tracks instead). For every walking sighting (an annotation, :mod:`score_moving`) that
one finds and the other does not, it prints, per configuration:

- the detections within the match radius (0.75 m) of the sighting: kind, cells, distance;
- the sighting's own recently occupied / recently free cells (within 0.3 m of it) and the
  window's at that step: what the walker made, and what the whole scan made;
- the motion of the laser from the step before (x, y in its frame, yaw) and how far the
  sighting moved in the fixed frame over that step (placed by each configuration's poses);

and, between the two, the difference of their scan-to-scan rotations at that step and the
step before (B - A, mrad) and where that difference puts the sighting's range (cm at its
range, 5 cm a cell by default). Writes nothing.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from score_moving import BAG, read_annotations  # noqa: E402

from evgrid.transforms import compose, inverse, transform_points  # noqa: E402

RADIUS = 0.75  # score_moving's match radius
OWN = 0.3  # cells this near a sighting are the walker's own


@dataclass
class Step:
    stamp: float
    pose: np.ndarray  # the first sensor's pose in the fixed frame
    detections: list  # (kind, cells, sensor_x, sensor_y)
    occupied: np.ndarray  # (k, 2) fixed-frame centres of the recently occupied cells
    free: np.ndarray  # the same, recently free


def run_steps(options: list[str], *, tracks: bool) -> list[Step]:
    """Each step of ``evgrid run BAG --sensor /scan --odom /odom OPTIONS``, as it ran."""
    from evgrid.cli import build_parser
    from evgrid.cli.run import _prepare, _steps

    args = build_parser().parse_args(["run", str(BAG), "--sensor", "/scan", "--odom", "/odom",
                                      *options])
    out = []
    for item in _steps(_prepare(args)):
        o = item.output
        pose = np.asarray(o.sensor_poses[0], dtype=np.float64)
        to_sensor = inverse(pose)
        if tracks:
            found = [("track", 0, t.x, t.y) for t in o.tracks]
        else:
            found = [(d.kind, d.cells, d.x, d.y) for d in o.objects]
        detections = [(kind, cells, *transform_points(to_sensor, np.array([[x, y]]))[0])
                      for kind, cells, x, y in found]
        cells = []
        for mask in (o.recently_occupied, o.recently_free):
            rows, cols = np.nonzero(mask)
            cells.append(np.stack(o.geometry.cell_to_world(rows, cols), axis=1))
        out.append(Step(o.stamp, pose, detections, cells[0], cells[1]))
    return out


def _found(step: Step, xy: np.ndarray) -> list:
    return [(kind, cells, float(np.hypot(sx - xy[0], sy - xy[1])))
            for kind, cells, sx, sy in step.detections
            if math.hypot(sx - xy[0], sy - xy[1]) <= RADIUS]


def found_per_sighting(steps: list[Step], annotations) -> dict[int, list]:
    """Per walking sighting (its index in ``annotations``) on a step of ``steps``: the
    detections within the match radius, ``(kind, cells, distance)`` (score_moving's rule)."""
    at = {round(s.stamp, 6): s for s in steps}
    out = {}
    for i in np.flatnonzero(annotations.walking):
        step = at.get(round(float(annotations.stamps[i]), 6))
        if step is not None:
            out[int(i)] = _found(step, annotations.laser_xy[i])
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", default="", help="evgrid run options of configuration A")
    parser.add_argument("--b", default="--no-scan-matching",
                        help="evgrid run options of configuration B")
    parser.add_argument("--tracks", action="store_true",
                        help="score the confirmed tracks instead of objects.csv's objects")
    args = parser.parse_args(argv)
    annotations = read_annotations(BAG)
    runs = {name: run_steps(shlex.split(opts), tracks=args.tracks)
            for name, opts in (("A", args.a), ("B", args.b))}
    index = {name: {round(s.stamp, 6): k for k, s in enumerate(steps)}
             for name, steps in runs.items()}
    first = annotations.stamps.min()
    hits = {name: found_per_sighting(steps, annotations) for name, steps in runs.items()}
    found = {name: sum(bool(h) for h in hits[name].values()) for name in runs}
    differing = [i for i in hits["A"] if bool(hits["A"][i]) != bool(hits["B"].get(i))]
    print(f"A: {args.a or '(defaults)'}; B: {args.b or '(defaults)'}; "
          f"{'tracks' if args.tracks else 'objects'}")
    print(f"walking sightings found: A {found['A']}, B {found['B']} of "
          f"{int(annotations.walking.sum())}; found by one only: {len(differing)}")
    for i in differing:
        key = round(float(annotations.stamps[i]), 6)
        xy = annotations.laser_xy[i]
        pid = int(annotations.ids[i])
        before = [j for j in np.flatnonzero(annotations.ids == pid)
                  if annotations.stamps[j] < annotations.stamps[i]]
        rng = float(np.hypot(*xy))
        print(f"\nsighting {i}: person {pid} at {annotations.stamps[i] - first:.2f} s, laser "
              f"({xy[0]:.2f}, {xy[1]:.2f}), {rng:.2f} m")
        turns = {}
        for name, steps in runs.items():
            k = index[name][key]
            step, prev = steps[k], steps[k - 1]
            motion = compose(inverse(prev.pose), step.pose)
            back = compose(inverse(steps[k - 2].pose), prev.pose)
            turns[name] = (motion[2], back[2])
            world = transform_points(step.pose, xy[None, :])[0]
            own_o = int((np.hypot(*(step.occupied - world).T) <= OWN).sum())
            own_f = int((np.hypot(*(step.free - world).T) <= OWN).sum())
            moved = ""
            if before and round(float(annotations.stamps[before[-1]]), 6) in index[name]:
                j = before[-1]
                earlier = steps[index[name][round(float(annotations.stamps[j]), 6)]]
                was = transform_points(earlier.pose, annotations.laser_xy[j][None, :])[0]
                moved = (f"; moved {np.hypot(*(world - was)):.3f} m in "
                         f"{annotations.stamps[i] - annotations.stamps[j]:.3f} s")
            near = ", ".join(f"{kind} {cells} cells at {d:.2f} m" for kind, cells, d in
                             sorted(_found(step, xy), key=lambda h: h[2])) or "none"
            print(f"  {name} step {k}: detections within {RADIUS} m: {near}")
            print(f"    own cells (<= {OWN} m): {own_o} recently occupied, {own_f} recently "
                  f"free; window: {len(step.occupied)} and {len(step.free)}")
            print(f"    laser moved ({motion[0]:+.4f}, {motion[1]:+.4f}) m, "
                  f"{1e3 * motion[2]:+.1f} mrad{moved}")
        for lag, label in ((0, "this step"), (1, "the step before")):
            diff = turns["B"][lag] - turns["A"][lag]
            print(f"  rotation B - A, {label}: {1e3 * diff:+.1f} mrad "
                  f"({100 * abs(diff) * rng:.1f} cm at {rng:.2f} m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
