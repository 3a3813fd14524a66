"""Scan matching (evgrid.registration): accuracy and time per scan on the shared recordings.

Run from the repository root::

    python benchmarks/scanmatch.py          # about a minute
    python benchmarks/scanmatch.py --flags  # also the flags per scan on the CARMEN log (minutes)
    python benchmarks/scanmatch.py --streams  # also evgrid run's pass, on all four recordings
    python benchmarks/scanmatch.py --out FILE

Writes ``benchmarks/SCANMATCH.md`` (atomically). Two recordings from ``../shared/data``:

- the CARMEN Intel Research Lab log: 910 scans 3.35 s apart; the ODOM lines (raw odometry,
  interpolated at each scan's stamp) against the SLAM-corrected FLASER poses, which are the
  reference; scan matching starts from the ODOM poses;
- the moving wheelchair bag: 271 scans at 7.5 Hz; laser odometry (scans alone) and refined
  odometry, both against ``/odom`` through the laser's extrinsic. ``/odom`` is not ground truth:
  its own drift is unknown, so this says how far each estimate goes from the odometry.

``--streams`` also times :func:`evgrid.streams.scan_match`, the pass ``evgrid run`` makes when
it scan-matches (by default with odometry or tf; ``--scan-matching`` for laser odometry), on the
four shared recordings with the scans already read: its wall time over the scans, per scan. The
stationary and two-laser recordings have no odometry and no tf, so ``evgrid run`` matches them
only with ``--scan-matching`` (laser odometry, from the first sensor's scans, the ones matched:
the front laser of the two).

Errors are those of the relative poses between consecutive scans (and 5 scans apart), medians
and 90th percentiles; "drift" is the offset from the odometry at the last scan, both trajectories
starting together. Time is the median wall time of one ``ScanMatcher.match`` call, single thread.

Peer: kiss-icp (``pip install kiss-icp``; not an evgrid dependency), run on the same points with
z = 0, one thread, no deskewing, voxel 0.1 m, its adaptive threshold. With odometry its initial
guess is the odometry's motion since the last scan (set as ``KissICP.last_delta`` before each
``register_frame``: kiss-icp has no prior term); without, its own constant-velocity model.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
REPO = HERE.parent
DATA = REPO / ".." / "shared" / "data"
CARMEN = DATA / "carmen" / "intel-corrected.log.gz"
BAG = DATA / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag"
STATIONARY = DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = DATA / "obstacle_detector" / "scans_demo.bag"
FRONT_LASER = (0.23565, -0.0005, 0.0)  # SOURCES.md: robot -> front_scanner (x, y, yaw)
LASER_ON_CHAIR = (0.850326, 0.235214, 0.734547)  # tf base_link -> left_laser in the bag

from common import git_commit  # noqa: E402

from evgrid.io.files import atomic_write  # noqa: E402
from evgrid.registration import ScanMatcher, drift_summary, relative_pose_errors  # noqa: E402
from evgrid.sensors import scan_to_points  # noqa: E402
from evgrid.transforms import compose, interpolate_poses, inverse  # noqa: E402


def carmen_inputs():
    from evgrid.io.carmen import read_carmen

    log = read_carmen(CARMEN)
    odom = interpolate_poses(log.odom_stamps, log.odom, log.stamps, tolerance=10.0)
    return [scan_to_points(s) for s in log.scans], odom, log.laser_poses


def bag_inputs():
    from evgrid.io.bag import read_topic

    scans = read_topic(BAG, "/scan")
    odom = read_topic(BAG, "/odom")
    o_stamps = np.array([o.stamp for o in odom])
    scans = [s for s in scans if s.stamp >= o_stamps[0]]  # /odom starts after the first scans
    sensor = compose(interpolate_poses(o_stamps, [[o.x, o.y, o.yaw] for o in odom],
                                       [s.stamp for s in scans]), LASER_ON_CHAIR)
    return [scan_to_points(s) for s in scans], sensor


def run_evgrid(points, odom):
    matcher = ScanMatcher()
    poses, times = [], []
    for k, pts in enumerate(points):
        prior = None if odom is None else odom[k]
        t0 = time.perf_counter()
        poses.append(matcher.match(pts, prior).pose)
        times.append(time.perf_counter() - t0)
    return np.asarray(poses), times, matcher.n_rejected


def run_kiss(points, odom):
    try:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP
    except ImportError as err:
        return None, f"not measured: {err}"

    def matrix(pose):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        out = np.eye(4)
        out[:2, :2] = [[c, -s], [s, c]]
        out[:2, 3] = pose[:2]
        return out

    config = KISSConfig()
    config.mapping.voxel_size = 0.1
    config.data.deskew = False
    config.data.max_range = 100.0
    config.registration.max_num_threads = 1
    kiss = KissICP(config)
    poses, times = [], []
    for k, pts in enumerate(points):
        if odom is not None and k > 0:
            kiss.last_delta = matrix(compose(inverse(odom[k - 1]), odom[k]))
        cloud = np.column_stack((pts, np.zeros(len(pts))))
        t0 = time.perf_counter()
        kiss.register_frame(cloud, np.zeros(len(pts)))
        times.append(time.perf_counter() - t0)
        m = kiss.last_pose
        poses.append((m[0, 3], m[1, 3], math.atan2(m[1, 0], m[0, 0])))
    return (np.asarray(poses), times), None


def row(name, poses, reference, times=None, note=""):
    t1, r1 = relative_pose_errors(poses, reference)
    t5, r5 = relative_pose_errors(poses, reference, step=5)
    drift = drift_summary(poses, reference)
    ms = f"{1e3 * float(np.median(times)):.2f}" if times else "–"
    return (f"| {name} | {1e2 * np.median(t1):.2f} / {math.degrees(np.median(r1)):.2f} | "
            f"{1e2 * np.percentile(t1, 90):.2f} / {math.degrees(np.percentile(r1, 90)):.2f} | "
            f"{1e2 * np.median(t5):.2f} / {math.degrees(np.median(r5)):.2f} | "
            f"{drift['final_translation_m']:.3f} / {math.degrees(drift['final_rotation_rad']):.2f} "
            f"| {ms} | {note} |")


HEADER = ("| poses | step error, median (cm / °) | step error, p90 (cm / °) | "
          "5-step error, median (cm / °) | drift at the end (m / °) | ms a scan | notes |\n"
          "|---|---|---|---|---|---|---|")


def carmen_flags():
    """Objects flagged per scan on the CARMEN log (a static lab, so nearly all are false): the
    pipeline's defaults with a 20 m window and beams, from the corrected poses, the ODOM lines,
    and the ODOM lines corrected by scan matching."""
    from evgrid.io.carmen import read_carmen
    from evgrid.pipeline import Pipeline, PipelineParams
    from evgrid.registration import PoseCorrector
    from evgrid.streams import SensorSpec

    log = read_carmen(CARMEN)
    odom = interpolate_poses(log.odom_stamps, log.odom, log.stamps, tolerance=10.0)
    rows = []
    for name, poses, match in (("corrected FLASER poses", log.laser_poses, False),
                               ("ODOM lines", odom, False),
                               ("ODOM lines + ScanMatcher", odom, True)):
        pipe = Pipeline(PipelineParams((SensorSpec("FLASER"),), size=20.0, max_range=20.0))
        corrector = PoseCorrector(max_range=20.0) if match else None
        objects, cells = [], []
        for scan, pose in zip(log.scans, poses):
            if corrector is not None:
                pose = corrector.correct([scan], [pose])[0]
            out = pipe.step(scan.stamp, [scan], [pose])
            objects.append(len(out.objects))
            cells.append(int(out.recently_occupied.sum() + out.recently_free.sum()))
        rows.append(f"| {name} | {np.mean(objects[1:]):.2f} | {np.mean(cells[1:]):.1f} |")
    return rows


def stream_rows():
    """Wall time per scan of :func:`evgrid.streams.scan_match` on the four recordings, with the
    poses evgrid run gives it (the module docstring)."""
    from evgrid.io.bag import read_topic
    from evgrid.io.carmen import read_carmen
    from evgrid.streams import scan_match

    log = read_carmen(CARMEN)
    scans = read_topic(BAG, "/scan")
    odom = read_topic(BAG, "/odom")
    o_stamps = np.array([o.stamp for o in odom])
    scans = [s for s in scans if s.stamp >= o_stamps[0]]
    sensor = compose(interpolate_poses(o_stamps, [[o.x, o.y, o.yaw] for o in odom],
                                       [s.stamp for s in scans]), LASER_ON_CHAIR)
    stationary = read_topic(STATIONARY, "/scan")
    front = read_topic(TWO_LASERS, "/front_scan")
    cases = [
        ("CARMEN Intel log, ODOM lines (refined)", log.scans, log.odometry_laser_poses(), False),
        ("CARMEN Intel log, corrected poses (refined)", log.scans, log.laser_poses, False),
        ("moving wheelchair bag, /odom (refined)", scans, sensor, False),
        ("stationary bag, laser odometry (--scan-matching)", stationary,
         np.zeros((len(stationary), 3)), True),
        ("two-laser bag, front laser, laser odometry (--scan-matching)", front,
         np.tile(FRONT_LASER, (len(front), 1)), True),
    ]
    rows = []
    for name, recording, poses, laser_odometry in cases:
        start = time.perf_counter()
        scan_match([recording], [np.asarray(poses, dtype=np.float64)],
                   np.arange(len(recording))[:, None], laser_odometry=laser_odometry)
        per_scan = (time.perf_counter() - start) / len(recording)
        rows.append(f"| {name} | {len(recording)} | {1e3 * per_scan:.2f} |")
        print(rows[-1], flush=True)
    return rows


def provenance() -> str:
    """The commit the run measures (:func:`common.git_commit`) and the UTC time it starts."""
    return f"evgrid at {git_commit()}, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "SCANMATCH.md")
    parser.add_argument("--flags", action="store_true",
                        help="also count the flags per scan on the CARMEN log (a few minutes)")
    parser.add_argument("--streams", action="store_true",
                        help="also time evgrid run's scan-matching pass on the four recordings")
    args = parser.parse_args(argv)
    argv_shown = [a for a in ("--flags" if args.flags else "", "--streams" if args.streams else "")
                  if a]
    if not (CARMEN.is_file() and BAG.is_file()):
        print(f"error: the shared recordings are not at {DATA}", file=sys.stderr)
        return 2
    lines = ["# Scan matching: accuracy and time per scan", "",
             f"`python benchmarks/scanmatch.py{''.join(' ' + a for a in argv_shown)}` "
             f"({provenance()}) on {platform.processor() or platform.machine()}, "
             f"Python {platform.python_version()}, NumPy {np.__version__}; load average at start "
             f"{os.getloadavg()[0]:.2f}. See the script's docstring for what each number is.", ""]

    points, odom, corrected = carmen_inputs()
    lines += ["## CARMEN Intel Research Lab (910 scans, 3.35 s apart), against the corrected poses",
              "", HEADER, row("raw odometry (ODOM lines)", odom, corrected)]
    poses, times, rejected = run_evgrid(points, odom)
    lines.append(row("evgrid ScanMatcher from ODOM", poses, corrected, times,
                     f"{rejected} scans kept the prediction"))
    kiss, why = run_kiss(points, odom)
    lines.append(row("kiss-icp from ODOM", kiss[0], corrected, kiss[1]) if kiss
                 else f"| kiss-icp | {why} |||||")
    print("\n".join(lines[-4:]), flush=True)

    points, sensor = bag_inputs()
    lines += ["", "## Moving wheelchair bag (271 scans at 7.5 Hz), against /odom", "", HEADER]
    for label, prior in (("laser odometry (no odometry)", None), ("refined /odom", sensor)):
        poses, times, rejected = run_evgrid(points, prior)
        lines.append(row(f"evgrid ScanMatcher, {label}", poses, sensor, times,
                         f"{rejected} scans kept the prediction"))
        kiss, why = run_kiss(points, prior)
        lines.append(row(f"kiss-icp, {label}", kiss[0], sensor, kiss[1]) if kiss
                     else f"| kiss-icp | {why} |||||")
    print("\n".join(lines[-5:]), flush=True)
    if args.flags:
        lines += ["", "## Flags per scan on the CARMEN log (static lab: nearly all are false)", "",
                  "| poses | objects per scan | flagged cells per scan |", "|---|---|---|",
                  *carmen_flags()]
        print("\n".join(lines[-3:]), flush=True)
    if args.streams:
        lines += ["", "## evgrid run's scan-matching pass (`evgrid.streams.scan_match`)", "",
                  "| recording, poses | scans | ms a scan |", "|---|---|---|", *stream_rows()]
    atomic_write(args.out, ("\n".join(lines) + "\n").encode())
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
