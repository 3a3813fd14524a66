"""Score ``evgrid run``'s detections on the annotated moving-robot bag.

::

    python docs/score_moving.py RUN_DIR [--bag BAG] [--kinds recently_occupied,recently_free]
                                [--json]

The recording is ``../shared/data/leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag``
(SOURCES.md §4). Its ``/ground_truth_people_tracks`` messages (``leg_tracker/Person``: ``pose``
and ``id``, no header) give people's positions in the laser frame ``left_laser``; each message's
bag time lies between scan k and scan k+1 and it belongs to scan k, so it takes scan k's header
stamp. The rule is the one of issue 14 (:mod:`evgrid.scoring`):

- each annotation is labelled walking (>= 0.3 m/s, fitted over +-0.6 s of the same id) from its
  position in the odometry frame: odometry at the scan's stamp, times the laser's extrinsic on
  ``base_link`` (SOURCES.md: t = (0.850326, 0.235214), yaw 0.734547 rad), times the annotation;
- a detection is a row of ``RUN_DIR/objects.csv`` (and, scored apart, of ``RUN_DIR/tracks.csv``
  when it exists) on an annotated scan, placed by its ``sensor_x, sensor_y`` columns (the first
  sensor's frame at the scan's stamp, which is ``left_laser`` for ``--sensor /scan``);
- recall is over walking people; a detection within 0.75 m of a walking person is true, one near
  a standing person only is counted apart, any other is false.

Run ``evgrid run BAG --sensor /scan --odom /odom --out RUN_DIR`` first (with the laser's
extrinsic ``--sensor "/scan=0.850326,0.235214,0.734547"`` where tf does not reach it; scan
matching refines ``/odom`` by default, ``--no-scan-matching`` takes it as given).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evgrid.scoring import DetectionScore, label_walking, score_detections
from evgrid.transforms import compose, interpolate_poses, transform_points

BAG = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "leg_tracker_benchmarks"
       / "general_tracking_moving_1_first36s.bag")
LASER_ON_BASE = (0.850326, 0.235214, 0.734547)  # SOURCES.md §4: base_link -> left_laser
KINDS = ("recently_occupied", "recently_free")


@dataclass(frozen=True)
class Annotations:
    """The annotated people of a recording, one row per annotation.

    Attributes
    ----------
    stamps : (N,) float64
        Header stamp of the scan each annotation belongs to, seconds.
    ids : (N,) int64
        The person's id.
    laser_xy : (N, 2) float64
        Position in the laser frame at that scan, metres.
    world_xy : (N, 2) float64
        Position in the odometry frame, metres.
    walking : (N,) bool
        :func:`evgrid.scoring.label_walking` on ``world_xy``.
    """

    stamps: np.ndarray
    ids: np.ndarray
    laser_xy: np.ndarray
    world_xy: np.ndarray
    walking: np.ndarray

    def scans(self) -> list[float]:
        """The annotated scans' stamps, sorted."""
        return sorted(set(self.stamps.tolist()))


def read_annotations(bag: Path = BAG, *, extrinsic=LASER_ON_BASE, scan_topic: str = "/scan",
                     odom_topic: str = "/odom",
                     people_topic: str = "/ground_truth_people_tracks") -> Annotations:
    """Read a leg_tracker benchmark bag's annotations and label them walking or standing."""
    from rosbags.highlevel import AnyReader

    scan_bag_ns, scan_stamps, odom_stamps, odom_poses, people = [], [], [], [], []
    with AnyReader([Path(bag)]) as reader:
        connections = [c for c in reader.connections
                       if c.topic in (scan_topic, odom_topic, people_topic)]
        for conn, bag_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == scan_topic:
                scan_bag_ns.append(bag_ns)
                scan_stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            elif conn.topic == odom_topic:
                q = msg.pose.pose.orientation
                yaw = np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y**2 + q.z**2))
                odom_stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
                odom_poses.append((msg.pose.pose.position.x, msg.pose.pose.position.y, yaw))
            else:
                people.append((bag_ns, int(msg.id), msg.pose.position.x, msg.pose.position.y))
    scan_bag_ns = np.asarray(scan_bag_ns)
    order = np.argsort(odom_stamps)
    odom_stamps = np.asarray(odom_stamps)[order]
    odom_poses = np.asarray(odom_poses)[order]
    stamps, ids, laser_xy, world_xy = [], [], [], []
    for bag_ns, person, x, y in people:
        k = int(np.searchsorted(scan_bag_ns, bag_ns, side="right")) - 1  # the scan before it
        if k < 0:
            continue
        stamp = scan_stamps[k]
        robot = interpolate_poses(odom_stamps, odom_poses, stamp, tolerance=0.1, what="odometry")
        laser = compose(robot, extrinsic)
        stamps.append(stamp)
        ids.append(person)
        laser_xy.append((x, y))
        world_xy.append(transform_points(laser, [[x, y]])[0])
    stamps = np.asarray(stamps, dtype=np.float64)
    ids = np.asarray(ids, dtype=np.int64)
    world = np.asarray(world_xy, dtype=np.float64).reshape(-1, 2)
    return Annotations(stamps, ids, np.asarray(laser_xy, dtype=np.float64).reshape(-1, 2), world,
                       label_walking(stamps, ids, world))


def read_detections(path: Path, *, kinds=None) -> dict[float, np.ndarray]:
    """``sensor_x, sensor_y`` of an objects.csv or tracks.csv, per stamp (rounded to 1 µs).

    ``kinds`` keeps only objects.csv rows of those kinds (tracks.csv has no ``kind``).
    """
    out: dict[float, list] = {}
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            if kinds is not None and "kind" in row and row["kind"] not in kinds:
                continue
            key = round(float(row["stamp"]), 6)
            out.setdefault(key, []).append((float(row["sensor_x"]), float(row["sensor_y"])))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def score_file(path: Path, annotations: Annotations, *, kinds=None,
               radius: float = 0.75, sector=None) -> DetectionScore:
    """Score one detection file on the annotated scans (see the module docstring).

    ``sector``: ``(min, max)`` degrees; only detections whose bearing in the laser frame lies
    within it are scored (the annotations of the shared bag all lie within -48..23 degrees).
    """
    return score_found(read_detections(path, kinds=kinds), annotations, radius=radius,
                       sector=sector)


def score_found(found: dict, annotations: Annotations, *, radius: float = 0.75,
                sector=None) -> DetectionScore:
    """:func:`score_file` of detections already read (:func:`read_detections`' dict)."""
    detections, people, walking = [], [], []
    for stamp in annotations.scans():
        sel = annotations.stamps == stamp
        here = found.get(round(stamp, 6), np.zeros((0, 2)))
        if sector is not None:
            bearing = np.degrees(np.arctan2(here[:, 1], here[:, 0]))
            here = here[(bearing >= sector[0]) & (bearing <= sector[1])]
        detections.append(here)
        people.append(annotations.laser_xy[sel])
        walking.append(annotations.walking[sel])
    return score_detections(detections, people, walking, radius=radius)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="an evgrid run output folder (objects.csv, tracks.csv)")
    parser.add_argument("--bag", default=str(BAG), help="the annotated recording")
    parser.add_argument("--kinds", default=",".join(KINDS),
                        help="objects.csv kinds to score (default both)")
    parser.add_argument("--sector", metavar="MIN,MAX", default=None,
                        help="score only detections at bearings MIN..MAX degrees in the laser "
                        "frame (where the annotators looked)")
    parser.add_argument("--json", action="store_true", help="print the scores as JSON")
    args = parser.parse_args(argv)
    run_dir = Path(args.run_dir)
    kinds = tuple(k for k in args.kinds.split(",") if k)
    sector = None if args.sector is None else tuple(float(v) for v in args.sector.split(","))
    if not (run_dir / "objects.csv").is_file():
        print(f"error: {run_dir}/objects.csv does not exist", file=sys.stderr)
        return 2
    annotations = read_annotations(Path(args.bag))
    scores = {"objects.csv": score_file(run_dir / "objects.csv", annotations, kinds=kinds,
                                        sector=sector)}
    if (run_dir / "tracks.csv").is_file():
        scores["tracks.csv"] = score_file(run_dir / "tracks.csv", annotations, sector=sector)
    if args.json:
        print(json.dumps({k: v.as_dict() for k, v in scores.items()}, indent=2))
        return 0
    n_walk = int(annotations.walking.sum())
    print(f"{len(annotations.stamps)} annotations on {len(annotations.scans())} scans, "
          f"{n_walk} walking")
    for name, s in scores.items():
        print(f"{name}: recall {s.recall:.3f} ({s.found}/{s.walking}), precision "
              f"{s.precision:.3f}, {s.false_per_scan:.2f} false per scan, "
              f"{s.near_standing} near standing, {s.detections} detections")
    return 0


if __name__ == "__main__":
    sys.exit(main())
