"""What the moving bag's "false" tracks are, from the raw scans: ``python docs/false_tracks.py``.

::

    python docs/false_tracks.py RUN_DIR [--bag BAG]

``RUN_DIR`` is an ``evgrid run`` output of the moving wheelchair recording
(``../shared/data/leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag``, see
``docs/score_moving.py``). Every row of its ``tracks.csv`` on an annotated scan is scored by
issue 14's rule; a row with no annotated person within 0.75 m is *false*. For each track with
false rows this prints:

- whether the same track was, on another annotated scan, within 0.75 m of an annotated person
  (the person then walked on where the annotators did not look: all annotations lie between
  -48 and +23 degrees in the laser frame);
- the bearings of its false rows in the laser frame and in the wheelchair's (``base_link``:
  the laser's yaw, 0.7345 rad, added; 0 is ahead, 180 behind), their ranges, and its speed in
  the odometry frame against the wheelchair's;
- from the raw scan of every step the track is reported on: the returns within 0.3 m of the
  track (a person's legs give a few), the largest distance between two of them (a pair of legs
  spans 0.1-0.6 m; a wall runs on), and whether the ring 0.3-0.8 m around it holds no return
  (free space around it, as around a person, not a wall or a piece of furniture);
- how many of its false rows have a raw return within 0.3 m (the laser sees something there
  at that scan) and how many of those without one lie at bearings 65-100 degrees, at the sector
  that never returns (71-99.5 degrees): a track that runs on cells the grid remembers.

Pure reading and arithmetic; nothing is written.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from score_moving import BAG, LASER_ON_BASE, read_annotations  # noqa: E402

from evgrid.errors import EvgridError  # noqa: E402
from evgrid.io.bag import Recording  # noqa: E402
from evgrid.transforms import interpolate_poses  # noqa: E402

NEAR, RING = 0.3, 0.8  # metres: a person's legs within NEAR of the track, free space to RING


def _tracks(path: Path) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = {}
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            out.setdefault(int(row["track_id"]), []).append(
                {k: float(v) for k, v in row.items()})
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir")
    parser.add_argument("--bag", default=str(BAG))
    args = parser.parse_args(argv)
    tracks = _tracks(Path(args.run_dir) / "tracks.csv")
    annotations = read_annotations(Path(args.bag))
    scans_annotated = {round(s, 6) for s in annotations.scans()}
    with Recording(Path(args.bag)) as rec:
        scans = {round(s.stamp, 6): s for s in rec.read("/scan")}
        odom = sorted(rec.read("/odom"), key=lambda o: o.stamp)
    odom_stamps = np.array([o.stamp for o in odom])
    odom_poses = np.array([[o.x, o.y, o.yaw] for o in odom])

    def chair_speed(stamp: float) -> float:
        a = interpolate_poses(odom_stamps, odom_poses, stamp - 0.25, tolerance=0.1)
        b = interpolate_poses(odom_stamps, odom_poses, stamp + 0.25, tolerance=0.1)
        return math.hypot(b[0] - a[0], b[1] - a[1]) / 0.5

    def nearest_return(row) -> float:
        scan = scans.get(round(row["stamp"], 6))
        if scan is None:
            return math.nan
        hit = scan.returns()
        xs = scan.ranges[hit] * np.cos(scan.angles[hit])
        ys = scan.ranges[hit] * np.sin(scan.angles[hit])
        return float(np.min(np.hypot(xs - row["sensor_x"], ys - row["sensor_y"]), initial=np.inf))

    total_false = total_on_person = total_seen = total_blind = 0
    print("track: false rows (annotated scans) | true rows, annotated ids | bearing deg, range m "
          "of false rows | track / chair speed m/s | raw returns within 0.3 m (median), their "
          "span m (median), steps with a free ring 0.3-0.8 m | false rows with a return within "
          "0.3 m, without one at 65-100 deg")
    for tid, rows in sorted(tracks.items()):
        false, true_ids, n_true, where, seen, blind = 0, set(), 0, [], 0, 0
        for r in rows:
            key = round(r["stamp"], 6)
            if key not in scans_annotated:
                continue
            sel = np.abs(annotations.stamps - r["stamp"]) < 1e-6
            d = np.hypot(annotations.laser_xy[sel, 0] - r["sensor_x"],
                         annotations.laser_xy[sel, 1] - r["sensor_y"])
            if (d <= 0.75).any():
                n_true += 1
                true_ids |= set(annotations.ids[sel][d <= 0.75].tolist())
            else:
                false += 1
                bearing = math.degrees(math.atan2(r["sensor_y"], r["sensor_x"]))
                where.append((bearing, math.hypot(r["sensor_x"], r["sensor_y"])))
                if nearest_return(r) <= NEAR:
                    seen += 1
                elif 65.0 <= bearing <= 100.0:
                    blind += 1
        if not false:
            continue
        total_false += false
        total_on_person += false if true_ids else 0
        total_seen += seen
        total_blind += blind
        counts, spans, ringed = [], [], 0
        for r in rows:
            scan = scans.get(round(r["stamp"], 6))
            if scan is None:
                continue
            hit = scan.returns()
            angles, ranges = scan.angles[hit], scan.ranges[hit]
            px, py = ranges * np.cos(angles), ranges * np.sin(angles)
            d = np.hypot(px - r["sensor_x"], py - r["sensor_y"])
            near = d <= NEAR
            counts.append(int(near.sum()))
            if near.sum() >= 2:
                pts = np.column_stack((px[near], py[near]))
                spans.append(float(np.max(np.hypot(*(pts[:, None, :] - pts[None, :, :])
                                                    .transpose(2, 0, 1)))))
            ringed += int(near.any() and not ((d > NEAR) & (d <= RING)).any())
        speeds = [math.hypot(r["vx"], r["vy"]) for r in rows]
        try:
            chair = float(np.median([chair_speed(r["stamp"]) for r in rows]))
        except EvgridError:
            chair = math.nan
        bearings = [b for b, _ in where]
        ranges_ = [g for _, g in where]
        yaw = math.degrees(LASER_ON_BASE[2])
        base = [((b + yaw + 180.0) % 360.0) - 180.0 for b in bearings]
        print(f"{tid}: {false} | {n_true}, {sorted(true_ids) or '-'} | "
              f"{min(bearings):.0f}..{max(bearings):.0f} (chair {min(base):.0f}..{max(base):.0f})"
              f", {min(ranges_):.1f}..{max(ranges_):.1f} | {np.median(speeds):.2f} / {chair:.2f}"
              f" | {np.median(counts):.0f}, {np.median(spans) if spans else math.nan:.2f}, "
              f"{ringed} of {len(rows)} | {seen}, {blind}")
    print(f"{total_false} false rows on annotated scans; {total_on_person} of them on tracks that "
          "were within 0.75 m of an annotated person on another annotated scan; "
          f"{total_seen} with a raw return within {NEAR} m; of the others {total_blind} at "
          "65-100 deg (the never-return sector)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
