"""``evgrid run``: a recording in, detections out (bag, objects.csv, pictures).

::

    evgrid run INPUT --sensor TOPIC[@FRAME][=x,y,yaw] [--sensor ...] [--odom TOPIC]
                     [--fixed-frame F] [--resolution R] [--size METRES] [--out DIR]

INPUT is a ROS1 ``.bag``, a ROS2 bag folder, an ``.mcap`` file, or a CARMEN ``.log``/``.log.gz``
(whose FLASER scans come with their poses; ``--sensor`` is then optional).

Where each sensor is, at each scan's stamp, in the fixed frame:

- with ``--odom``: the robot's pose from odometry (interpolated), times the sensor's extrinsic
  (``=x,y,yaw``, else tf from the odometry's child frame to the sensor frame);
- else with tf in the recording: tf from the fixed frame to the sensor frame (or to
  ``--robot-frame`` times the explicit extrinsic);
- else the robot stands still at the fixed frame's origin and each sensor is at its extrinsic
  (identity for a single sensor without one).

Outputs go to a temporary folder beside DIR and are moved into DIR only when everything is
written, so an error leaves no half-written output behind.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shutil
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evgrid.errors import InputFormatError, ParameterError

_SENSOR_RE = re.compile(r"^(?P<topic>[^@=]+)(?:@(?P<frame>[^=]+))?(?:=(?P<extrinsic>.+))?$")
_FORMAT_NAMES = {"bag": "evgrid.bag", "mcap": "evgrid.mcap", "rosbag2": "evgrid"}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        help="run the detector over a recording (ROS bag, MCAP or CARMEN log)",
        description=(
            "Process a recording end to end: laser scans (or point clouds / depth images as "
            "virtual scans) become evidential sensor grids in a window that follows the robot; "
            "Algorithm 1 flags recently occupied and recently free cells; the flags are "
            "clustered into objects. Writes DIR/evgrid.bag (or .mcap), DIR/objects.csv, "
            "DIR/summary.png, DIR/run.gif, DIR/map.yaml+pgm and DIR/run.json."
        ),
    )
    p.add_argument("input", help="a .bag, .mcap, ROS2 bag folder, or CARMEN .log/.log.gz")
    p.add_argument(
        "--sensor", action="append", default=[], metavar="TOPIC[@FRAME][=x,y,yaw]",
        help="a sensor topic (LaserScan, PointCloud2, depth Image, or OccupancyGrid maps as "
             "gmapping makes them); @FRAME overrides the "
        "messages' frame_id; =x,y,yaw is its pose in the robot frame (m, m, rad). Repeat for "
        "more sensors; the first one is the clock. CARMEN logs: FLASER (default)",
    )
    p.add_argument("--odom", metavar="TOPIC", help="nav_msgs/Odometry topic giving the robot pose")
    p.add_argument("--fixed-frame", metavar="F",
                   help="frame of the grid and the outputs (default: the odometry's frame, the "
                   "root of the tf tree, or 'map')")
    p.add_argument("--robot-frame", metavar="F",
                   help="frame that explicit extrinsics are relative to when poses come from tf "
                   "(default: base_link, or the odometry's child frame)")
    p.add_argument("--resolution", type=float, default=0.05, metavar="R",
                   help="metres per cell (default 0.05)")
    p.add_argument("--size", type=float, default=None, metavar="METRES",
                   help="side of the square window that follows the robot (default: twice the "
                   "largest range_max plus 1 m, at most 30 m)")
    p.add_argument("--out", default="evgrid-run", metavar="DIR",
                   help="output folder (default: evgrid-run)")
    p.add_argument("--format", choices=tuple(_FORMAT_NAMES), default="bag",
                   help="output recording: ROS1 evgrid.bag (default), evgrid.mcap, or a ROS2 "
                   "folder evgrid/")
    p.add_argument("--sensor-grid", choices=("memory", "scan"), default="memory",
                   help="sensor grid per scan: a short-memory hit/miss map (default) or the raw "
                   "scan grid")
    p.add_argument("--memory-decay", type=float, default=0.7,
                   help="forgetting factor of the hit/miss memory per scan (default 0.7)")
    p.add_argument("--alpha-sensor", type=float, default=0.05,
                   help="discount rate of every sensor, eq. 5 (default 0.05)")
    p.add_argument("--alpha-pred", type=float, default=0.2,
                   help="discount rate of the prediction, eq. 8 (default 0.2)")
    p.add_argument("--coverage", choices=("paper", "observed"), default="paper",
                   help="with several sensors: 'paper' decides only cells every sensor sees (a "
                        "cell one sensor misses stays unknown); 'observed' judges a cell by the "
                        "sensors that see it (DetectorParams.coverage)")
    p.add_argument("--min-object-cells", type=int, default=2,
                   help="smallest cluster of dynamic cells reported as an object (default 2)")
    p.add_argument("--sync-tolerance", type=float, default=0.05, metavar="S",
                   help="largest stamp difference paired with the first sensor (default 0.05 s)")
    p.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="use beams only up to this range (default: each scan's range_max)")
    p.add_argument("--height-band", default="-0.5,0.5", metavar="MIN,MAX",
                   help="z band (m, in the cloud's or camera body frame) kept from point clouds "
                   "and depth images (default -0.5,0.5)")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the first sensor")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="process only S seconds")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="process at most N steps")
    p.add_argument("--gif-frames", type=int, default=80, metavar="N",
                   help="at most N frames in run.gif (default 80)")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------------------------------
# arguments
# ---------------------------------------------------------------------------------------------


def parse_sensor(text: str):
    """``TOPIC[@FRAME][=x,y,yaw]`` as a :class:`evgrid.pipeline.SensorSpec`."""
    from evgrid.pipeline import SensorSpec

    match = _SENSOR_RE.match(text.strip())
    if not match:
        raise ParameterError(f"--sensor {text!r}: expected TOPIC[@FRAME][=x,y,yaw]")
    extrinsic = None
    if match["extrinsic"] is not None:
        parts = match["extrinsic"].split(",")
        try:
            extrinsic = tuple(float(v) for v in parts)
        except ValueError:
            extrinsic = ()
        if len(extrinsic) != 3 or not all(math.isfinite(v) for v in extrinsic):
            raise ParameterError(
                f"--sensor {text!r}: the extrinsic must be three numbers x,y,yaw "
                f"(metres, metres, radians), got {match['extrinsic']!r}"
            )
    return SensorSpec(topic=match["topic"], frame=match["frame"], extrinsic=extrinsic)


def _height_band(text: str) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"--height-band must be MIN,MAX in metres, got {text!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ParameterError(f"--height-band needs finite MIN < MAX, got {text!r}")
    return low, high


def _is_carmen(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith(".log") or name.endswith(".log.gz") or name.endswith(".clf")


# ---------------------------------------------------------------------------------------------
# loading: scans per sensor and each scan's pose in the fixed frame
# ---------------------------------------------------------------------------------------------


@dataclass
class _Loaded:
    specs: tuple  # SensorSpec per sensor
    scans: list  # per sensor: list of Scan, sorted by stamp
    poses: list  # per sensor: (N_k, 3) poses in the fixed frame (NaN rows: no pose)
    fixed_frame: str
    pose_source: str


def _virtual_scan(record, kind: str, band, intrinsics):
    from evgrid.sensors import depth_image_to_scan, points_to_scan

    low, high = band
    if kind == "cloud":
        return points_to_scan(
            record.points, min_height=low, max_height=high, angle_min=-math.pi,
            angle_max=math.pi - math.radians(0.5), angle_increment=math.radians(0.5),
            range_min=0.05, range_max=10.0, stamp=record.stamp, frame_id=record.frame_id,
        )
    return depth_image_to_scan(
        record.depth, fx=intrinsics.fx, fy=intrinsics.fy, cx=intrinsics.cx, cy=intrinsics.cy,
        min_height=low, max_height=high, range_min=0.3, range_max=8.0, stamp=record.stamp,
        frame_id=record.frame_id,
    )


def _read_sensor(rec, spec, band) -> list:
    from evgrid.io.bag import CAMERA_INFO, IMAGE, LASER_SCAN, OCCUPANCY_GRID, POINT_CLOUD2

    msgtype = rec.topic_type(spec.topic)
    if msgtype == OCCUPANCY_GRID:  # a map per sensor (gmapping): the paper's own setup
        grids = sorted(rec.read(spec.topic), key=lambda g: g.stamp)
        if not grids:
            raise InputFormatError(f"sensor {spec.topic} has no messages")
        return grids
    if msgtype == LASER_SCAN:
        scans = rec.read(spec.topic)
    elif msgtype == POINT_CLOUD2:
        scans = [_virtual_scan(c, "cloud", band, None) for c in rec.read(spec.topic)]
    elif msgtype == IMAGE:
        infos = [t for t, i in rec.topics.items() if i.msgtype == CAMERA_INFO]
        parent = spec.topic.rsplit("/", 1)[0]
        candidates = [t for t in infos if t.rsplit("/", 1)[0] == parent] or infos
        if not candidates:
            raise InputFormatError(
                f"sensor {spec.topic}: a depth Image needs a sensor_msgs/CameraInfo topic in "
                "the recording for its intrinsics; there is none"
            )
        intrinsics = rec.read(sorted(candidates)[0])
        if not intrinsics:
            raise InputFormatError(f"sensor {spec.topic}: {sorted(candidates)[0]} is empty")
        scans = [_virtual_scan(d, "depth", band, intrinsics[0]) for d in rec.read(spec.topic)]
    else:
        raise InputFormatError(
            f"sensor {spec.topic} has type {msgtype}; evgrid run reads sensor_msgs LaserScan, "
            "PointCloud2, depth Image and nav_msgs OccupancyGrid"
        )
    if not scans:
        raise InputFormatError(f"sensor {spec.topic} has no messages")
    valid = sum(int(np.isfinite(s.ranges).any() or np.isinf(s.ranges).any()) for s in scans)
    if valid == 0:
        raise InputFormatError(
            f"sensor {spec.topic}: every range of all {len(scans)} scans is NaN (no measurement "
            "at all); check the driver or the topic"
        )
    scans.sort(key=lambda s: s.stamp)
    return scans


def _is_grid(records) -> bool:
    """Whether a sensor's records are OccupancyGrid maps (not scans)."""
    return bool(records) and hasattr(records[0], "geometry")


def _frame_id(record) -> str:
    return record.geometry.frame_id if hasattr(record, "geometry") else record.frame_id


def _load_bag(path: Path, args, specs) -> _Loaded:
    from evgrid.io.bag import Recording
    from evgrid.transforms import TfBuffer, compose, interpolate_poses

    band = _height_band(args.height_band)
    with Recording(path) as rec:
        if not specs:
            lasers = sorted(t for t, i in rec.topics.items() if i.msgtype.endswith("LaserScan"))
            raise ParameterError(
                "give at least one --sensor TOPIC; LaserScan topics in the recording: "
                + (", ".join(lasers) or "none")
            )
        scans = [_read_sensor(rec, spec, band) for spec in specs]
        kinds = {_is_grid(sensor) for sensor in scans}
        if len(kinds) > 1:
            raise InputFormatError(
                "OccupancyGrid sensors cannot be mixed with scan sensors (LaserScan, "
                "PointCloud2, depth Image) in one run"
            )
        transforms = rec.transforms()
        odom = None
        if args.odom:
            from evgrid.io.bag import ODOMETRY

            if rec.topic_type(args.odom) != ODOMETRY:
                raise InputFormatError(
                    f"--odom {args.odom} has type {rec.topic_type(args.odom)}, not nav_msgs/Odometry"
                )
            odom = rec.read(args.odom)
            if not odom:
                raise InputFormatError(f"--odom {args.odom} has no messages")
    tf = TfBuffer(transforms) if transforms else None
    frames = [spec.frame or _frame_id(s[0]) for spec, s in zip(specs, scans)]
    poses: list[np.ndarray] = []

    def extrinsic_of(k: int, robot_frame: str, stamp: float):
        if specs[k].extrinsic is not None:
            return np.asarray(specs[k].extrinsic)
        if tf is None:
            raise InputFormatError(
                f"sensor {specs[k].topic}: no tf in the recording to place frame {frames[k]!r} "
                f"on the robot; give its pose as --sensor {specs[k].topic}=x,y,yaw"
            )
        return tf.lookup(robot_frame, frames[k], stamp)

    if odom is not None:
        odom.sort(key=lambda o: o.stamp)
        odom_frame = odom[0].frame_id or "odom"
        robot_frame = args.robot_frame or odom[0].child_frame_id or "base_link"
        fixed = args.fixed_frame or odom_frame
        o_stamps = np.array([o.stamp for o in odom])
        o_poses = np.array([[o.x, o.y, o.yaw] for o in odom])
        if fixed != odom_frame and tf is None:
            raise InputFormatError(
                f"unknown frame {fixed!r}: the odometry is in {odom_frame!r} and the recording "
                "has no tf to relate them"
            )
        for k, sensor_scans in enumerate(scans):
            rows = []
            for s in sensor_scans:
                try:
                    robot = interpolate_poses(o_stamps, o_poses, s.stamp, tolerance=0.1,
                                              what=f"odometry {args.odom}")
                except InputFormatError:
                    rows.append((np.nan,) * 3)  # outside the odometry: no pose for this scan
                    continue
                pose = compose(robot, extrinsic_of(k, robot_frame, s.stamp))
                if fixed != odom_frame:
                    pose = compose(tf.lookup(fixed, odom_frame, s.stamp), pose)
                rows.append(pose)
            poses.append(np.asarray(rows, dtype=np.float64).reshape(-1, 3))
        source = f"odometry {args.odom}"
    elif tf is not None:
        fixed = args.fixed_frame
        if fixed is None:
            # the root of the first sensor's tree: the most global frame it is connected to
            first = frames[0] if specs[0].extrinsic is None else (args.robot_frame or "base_link")
            fixed = tf.root(first)
        robot_frame = args.robot_frame or "base_link"
        for k, sensor_scans in enumerate(scans):
            rows = []
            for s in sensor_scans:
                try:
                    if specs[k].extrinsic is not None:
                        pose = compose(tf.lookup(fixed, robot_frame, s.stamp), specs[k].extrinsic)
                    else:
                        pose = tf.lookup(fixed, frames[k], s.stamp)
                except InputFormatError as err:
                    if "outside" not in str(err):
                        raise  # unknown or unconnected frame: a user mistake, not a gap
                    pose = (np.nan,) * 3
                rows.append(pose)
            poses.append(np.asarray(rows, dtype=np.float64).reshape(-1, 3))
        source = "tf"
    else:
        fixed = args.fixed_frame or (frames[0] if _is_grid(scans[0]) else "map")
        for k, sensor_scans in enumerate(scans):
            if specs[k].extrinsic is None and len(specs) > 1 and not _is_grid(sensor_scans):
                raise InputFormatError(
                    f"sensor {specs[k].topic} (frame {frames[k]!r}): the recording has no tf and "
                    f"no odometry; give each sensor's pose on the robot as "
                    f"--sensor {specs[k].topic}=x,y,yaw"
                )
            pose = specs[k].extrinsic or (0.0, 0.0, 0.0)
            poses.append(np.tile(np.asarray(pose, dtype=np.float64), (len(sensor_scans), 1)))
        source = "static robot at the fixed frame's origin"
    return _Loaded(tuple(specs), scans, poses, fixed, source)


def _load_carmen(path: Path, args, specs) -> _Loaded:
    from evgrid.io.carmen import read_carmen
    from evgrid.pipeline import SensorSpec

    if len(specs) > 1 or (specs and specs[0].topic != "FLASER"):
        raise ParameterError(
            "a CARMEN log has one sensor, FLASER (--sensor FLASER or no --sensor)"
        )
    if specs and specs[0].extrinsic is not None:
        raise ParameterError("CARMEN FLASER lines carry the laser's own pose; drop =x,y,yaw")
    log = read_carmen(path)
    spec = SensorSpec("FLASER", frame="laser")
    # Keep the file's order: CARMEN stamps can step back a little; steps follow the robot.
    return _Loaded((spec,), [list(log.scans)], [log.laser_poses], args.fixed_frame or "map",
                   "CARMEN FLASER poses")


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


def _window_size(args, loaded: _Loaded) -> float:
    if args.size is not None:
        return float(args.size)
    if _is_grid(loaded.scans[0]):  # the maps define the window; this only sizes the canvas
        x_min, x_max, y_min, y_max = loaded.scans[0][0].geometry.extent
        return float(max(x_max - x_min, y_max - y_min))
    reach = max(max(s.range_max for s in sensor) for sensor in loaded.scans)
    if args.max_range is not None:
        reach = min(reach, float(args.max_range))
    return float(min(2.0 * reach + 1.0, 30.0))


def _select_steps(args, loaded: _Loaded) -> np.ndarray:
    from evgrid.pipeline import synchronise

    if args.sync_tolerance < 0 or not math.isfinite(args.sync_tolerance):
        raise ParameterError(f"--sync-tolerance must be >= 0 seconds, got {args.sync_tolerance}")
    stamps = [np.array([s.stamp for s in sensor]) for sensor in loaded.scans]
    pairs = synchronise(stamps, tolerance=args.sync_tolerance)
    clock = stamps[0]
    keep = np.ones(len(clock), dtype=bool)
    t0 = clock.min()
    if args.start:
        keep &= clock >= t0 + args.start
    if args.duration is not None:
        if args.duration <= 0:
            raise ParameterError(f"--duration must be > 0 seconds, got {args.duration}")
        keep &= clock < t0 + args.start + args.duration
    keep &= np.isfinite(loaded.poses[0]).all(axis=1)  # the clock sensor needs a pose
    pairs = pairs[keep]
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise ParameterError(f"--max-steps must be >= 1, got {args.max_steps}")
        pairs = pairs[: args.max_steps]
    if len(pairs) == 0:
        raise InputFormatError(
            f"no step to process: the first sensor {loaded.specs[0].topic} has {len(clock)} "
            "scans, none with a pose inside the chosen time window"
        )
    return pairs


def _commit(tmp: Path, out: Path) -> list[Path]:
    out.mkdir(parents=False, exist_ok=True)
    placed = []
    for entry in sorted(tmp.iterdir()):
        target = out / entry.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(entry, target)
        placed.append(target)
    tmp.rmdir()
    return placed


def run(args: argparse.Namespace) -> int:
    from evgrid import viz
    from evgrid.cli._progress import progress
    from evgrid.detector import DetectorParams
    from evgrid.io.bag_writer import GridBagWriter
    from evgrid.io.mapserver import write_map
    from evgrid.pipeline import Pipeline, PipelineParams
    from evgrid.transforms import inverse, transform_points

    path = Path(args.input)
    if not path.exists():
        raise InputFormatError(f"input {str(path)!r} does not exist")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {str(out)!r} exists and is not a folder")
    specs = [parse_sensor(text) for text in args.sensor]
    loaded = _load_carmen(path, args, specs) if _is_carmen(path) else _load_bag(path, args, specs)
    pairs = _select_steps(args, loaded)
    n_sensors = len(loaded.specs)
    params = PipelineParams(
        sensors=loaded.specs, resolution=args.resolution, size=_window_size(args, loaded),
        fixed_frame=loaded.fixed_frame,
        detector=DetectorParams(alpha_sensors=(args.alpha_sensor,) * n_sensors,
                                alpha_pred=args.alpha_pred, coverage=args.coverage),
        sensor_grid=args.sensor_grid, memory_decay=args.memory_decay,
        min_object_cells=args.min_object_cells, max_range=args.max_range,
    )
    pipeline = Pipeline(params)

    # A world canvas for the pictures and the map: the first sensor's path plus half a window.
    first_xy = loaded.poses[0][pairs[:, 0], :2]
    half = params.size / 2.0 + params.resolution
    from evgrid.grid import GridGeometry

    grid_mode = _is_grid(loaded.scans[0])
    if grid_mode:  # OccupancyGrid sensors: the first sensor's map is the canvas
        canvas = loaded.scans[0][int(pairs[0, 0])].geometry
    else:
        lo = first_xy.min(axis=0) - half
        hi = first_xy.max(axis=0) + half
        canvas_shape = tuple(int(v) for v in np.ceil((hi - lo) / params.resolution)[::-1])
        canvas = GridGeometry(params.resolution, canvas_shape, (float(lo[0]), float(lo[1])),
                              loaded.fixed_frame)
    canvas_state = np.full(canvas.shape, -1, dtype=np.int8)
    flag_counts = np.zeros(canvas.shape, dtype=np.int32)

    out.resolve().parent.mkdir(parents=True, exist_ok=True)
    tmp = out.resolve().parent / f".{out.resolve().name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        gif_every = max(1, int(math.ceil(len(pairs) / max(1, args.gif_frames))))
        frames, stamps, ro_counts, rf_counts, occupied_counts = [], [], [], [], []
        objects_xy: list[tuple[float, float]] = []
        objects_stamp: list[float] = []
        n_objects = {"recently_occupied": 0, "recently_free": 0}
        unpaired = [0] * n_sensors
        bag_path = tmp / _FORMAT_NAMES[args.format]
        fmt = {"bag": "rosbag1", "mcap": "mcap", "rosbag2": "rosbag2"}[args.format]
        with open(tmp / "objects.csv", "w", newline="") as handle, \
                GridBagWriter(bag_path, format=fmt) as bag:
            writer = csv.writer(handle)
            writer.writerow(["stamp", "step", "kind", "x", "y", "sensor_x", "sensor_y", "cells"])
            for row in progress(pairs, total=len(pairs), desc="evgrid run"):
                scans, poses = [], []
                for k in range(n_sensors):
                    index = int(row[k])
                    pose = loaded.poses[k][index] if index >= 0 else None
                    if index < 0 or not np.isfinite(pose).all():
                        unpaired[k] += 1
                        scans.append(None)
                        poses.append(None)
                    else:
                        scans.append(loaded.scans[k][index])
                        poses.append(pose)
                stamp = scans[0].stamp
                if grid_mode:
                    step = pipeline.step_grids(stamp, scans)
                else:
                    step = pipeline.step(stamp, scans, poses)
                geo = step.geometry
                bag.write_step(stamp, geo, step.state, step.recently_occupied, step.recently_free)
                to_sensor = inverse(poses[0])
                for obj in step.objects:
                    sx, sy = transform_points(to_sensor, [[obj.x, obj.y]])[0]
                    writer.writerow([f"{stamp:.9f}", step.step, obj.kind, f"{obj.x:.4f}",
                                     f"{obj.y:.4f}", f"{sx:.4f}", f"{sy:.4f}", obj.cells])
                    n_objects[obj.kind] += 1
                    if obj.kind == "recently_occupied":
                        objects_xy.append((obj.x, obj.y))
                        objects_stamp.append(stamp)
                # paste the window into the world canvas (same lattice, whole-cell offset)
                r0, c0 = canvas.world_to_cell(*geo.cell_to_world(0, 0))
                r0, c0 = int(r0), int(c0)
                rs = slice(max(r0, 0), min(r0 + geo.shape[0], canvas.shape[0]))
                cs = slice(max(c0, 0), min(c0 + geo.shape[1], canvas.shape[1]))
                ws = (slice(rs.start - r0, rs.stop - r0), slice(cs.start - c0, cs.stop - c0))
                window_state = step.state[ws]
                known = window_state >= 0
                canvas_state[rs, cs][known] = window_state[known]
                flag_counts[rs, cs] += step.recently_occupied[ws]
                stamps.append(stamp)
                ro_counts.append(int(step.recently_occupied.sum()))
                rf_counts.append(int(step.recently_free.sum()))
                occupied_counts.append(int((step.state == 1).sum()))
                if step.step % gif_every == 0:
                    frames.append(viz.RunStep(step.step, stamp, step.state,
                                              step.recently_occupied, step.recently_free,
                                              geo.extent, poses[0]))
        viz.save_run_gif(tmp / "run.gif", frames, recording=path.name,
                         frame_id=loaded.fixed_frame, n_steps=len(pairs), first_stamp=stamps[0],
                         fps=10)
        map_values = np.where(canvas_state == 1, 100, np.where(canvas_state == 0, 0, -1))
        write_map(tmp / "map.yaml", map_values, canvas)
        ro = np.asarray(ro_counts)
        occ = np.asarray(occupied_counts)
        viz.save_run_summary(
            tmp / "summary.png", canvas_state=canvas_state, flag_counts=flag_counts,
            extent=canvas.extent, stamps=np.asarray(stamps), occupied_flags=ro,
            free_flags=np.asarray(rf_counts), objects_xy=np.asarray(objects_xy).reshape(-1, 2),
            objects_stamp=np.asarray(objects_stamp),
            trajectory=loaded.poses[0][pairs[:, 0]], frame_id=loaded.fixed_frame,
            title=f"evgrid run {path.name}: {len(pairs)} steps, "
            f"{', '.join(s.topic for s in loaded.specs)}",
        )
        summary = {
            "input": str(path),
            "sensors": [
                {"topic": s.topic, "frame": s.frame, "extrinsic": s.extrinsic,
                 "scans": len(loaded.scans[k]), "steps_without_scan": unpaired[k]}
                for k, s in enumerate(loaded.specs)
            ],
            "fixed_frame": loaded.fixed_frame,
            "pose_source": loaded.pose_source,
            "steps": len(pairs),
            "first_stamp": float(stamps[0]),
            "last_stamp": float(stamps[-1]),
            "resolution": params.resolution,
            "window_shape": list(params.shape),
            "sensor_grid": params.sensor_grid,
            "recently_occupied_per_step": float(ro.mean()),
            "recently_free_per_step": float(np.mean(rf_counts)),
            "occupied_per_step": float(occ.mean()),
            "objects": n_objects,
            "outputs": [_FORMAT_NAMES[args.format], "objects.csv", "summary.png", "run.gif",
                        "map.yaml", "map.pgm", "run.json"],
        }
        (tmp / "run.json").write_text(json.dumps(summary, indent=2) + "\n")
        _commit(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(
        f"{len(pairs)} steps, {n_objects['recently_occupied']} recently occupied and "
        f"{n_objects['recently_free']} recently free objects; "
        f"{ro.mean():.1f} recently occupied cells per step (of {occ.mean():.0f} occupied); "
        f"wrote {out}/",
        file=sys.stdout,
    )
    return 0
