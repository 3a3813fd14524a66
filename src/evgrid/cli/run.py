"""``evgrid run``: a recording in, detections out (bag, objects.csv, pictures).

::

    evgrid run INPUT --sensor TOPIC[@FRAME][=x,y,yaw] [--sensor ...] [--odom TOPIC]
                     [--fixed-frame F] [--resolution R] [--size METRES] [--out DIR]

INPUT is a ROS1 ``.bag``, a ROS2 bag folder, an ``.mcap`` file, or a CARMEN ``.log``/``.log.gz``
(whose FLASER scans come with their poses; ``--sensor`` is then optional; ``--odom ODOM`` takes
the raw ODOM lines' poses instead). Laser scans are deskewed (``--deskew``): each scan's pose is
also looked up at its last beam (``time_increment``) and each beam cast from the pose between.

Where each sensor is, at each scan's stamp, in the fixed frame, is :mod:`evgrid.streams`'s
choice (odometry times the extrinsic, else tf, else a robot standing still); a scan with no pose
yet (odometry or tf not started, a gap beyond ``--pose-tolerance``) is skipped, counted per
sensor in run.json and reported in one warning line. The detector, pipeline and stream options
are generated from the fields of :class:`~evgrid.DetectorParams`,
:class:`~evgrid.pipeline.PipelineParams` and :class:`~evgrid.streams.StreamParams`.

DIR follows evgrid's output contract (:mod:`evgrid.io.outputs`): only the outputs listed above
and a manifest are written into it; a folder holding other files is refused (``--force`` writes
beside them, never over them); the outputs are staged and appear all at once when everything is
written, so an error or a stop leaves DIR as it was. The memory a run needs is estimated before
anything is allocated (:mod:`evgrid.memory`) and a run that cannot fit is refused.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from evgrid.errors import InputFormatError, ParameterError

if TYPE_CHECKING:
    from evgrid.io.bag_writer import OutputFormat
    from evgrid.pipeline import PipelineParams, StepOutput

_FORMAT_NAMES = {"bag": "evgrid.bag", "mcap": "evgrid.mcap", "rosbag2": "evgrid"}


def register(subparsers) -> None:
    from evgrid.cli._options import add_options
    from evgrid.pipeline import run_options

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
    p.add_argument("--out", default="evgrid-run", metavar="DIR",
                   help="output folder (default: evgrid-run)")
    p.add_argument("--force", action="store_true",
                   help="write into a folder that holds other files too (they are left alone; "
                   "evgrid replaces only its own earlier outputs)")
    p.add_argument("--format", choices=tuple(_FORMAT_NAMES), default="bag",
                   help="output recording: ROS1 evgrid.bag (default), evgrid.mcap, or a ROS2 "
                   "folder evgrid/")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the first sensor")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="process only S seconds")
    p.add_argument("--max-steps", type=int, default=None, metavar="N",
                   help="process at most N steps")
    p.add_argument("--gif-frames", type=int, default=80, metavar="N",
                   help="at most N frames in run.gif (default 80)")
    add_options(p.add_argument_group("detector, pipeline and stream options"), run_options())
    p.set_defaults(func=run)


def _is_carmen(path: Path) -> bool:
    name = path.name.lower()
    return name.endswith(".log") or name.endswith(".log.gz") or name.endswith(".clf")


# ---------------------------------------------------------------------------------------------
# loading: scans per sensor and each scan's pose in the fixed frame
# ---------------------------------------------------------------------------------------------


@dataclass
class _Loaded:
    specs: tuple  # SensorSpec per sensor
    scans: list  # per sensor: list of Scan (or OccupancyGridRecord), sorted by stamp
    poses: list  # per sensor: (N_k, 3) poses in the fixed frame (NaN rows: no pose)
    fixed_frame: str
    pose_source: str
    without_pose: list = field(default_factory=list)  # per sensor: scans skipped for no pose
    lag: list = field(default_factory=list)  # per sensor: measured odometry lag, or None
    end_poses: list | None = None  # per sensor: (N_k, 3) poses at the last beam (NaN: none)
    static: bool = False  # the pose source is a robot standing still (no odometry, no tf)


def _read_sensor(rec, spec, band) -> list:
    from evgrid.io.bag import CAMERA_INFO, IMAGE, LASER_SCAN, OCCUPANCY_GRID, POINT_CLOUD2
    from evgrid.streams import cloud_to_scan, depth_to_scan

    msgtype = rec.topic_type(spec.topic)
    if msgtype == OCCUPANCY_GRID:  # a map per sensor (gmapping): the paper's own setup
        grids = sorted(rec.read(spec.topic), key=lambda g: g.stamp)
        if not grids:
            raise InputFormatError(f"sensor {spec.topic} has no messages")
        return grids
    if msgtype == LASER_SCAN:
        scans = rec.read(spec.topic)
    elif msgtype == POINT_CLOUD2:
        scans = [cloud_to_scan(c, band) for c in rec.read(spec.topic)]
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
        scans = [depth_to_scan(d, band, intrinsics[0]) for d in rec.read(spec.topic)]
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


def _read_bag(path: Path, specs, stream):
    """The sensors' records, the odometry (or None) and the tf tree (or None) of a recording."""
    from evgrid.io.bag import ODOMETRY, Recording
    from evgrid.streams import Odometry
    from evgrid.transforms import TfBuffer

    with Recording(path) as rec:
        if not specs:
            lasers = sorted(t for t, i in rec.topics.items() if i.msgtype.endswith("LaserScan"))
            raise ParameterError(
                "give at least one --sensor TOPIC; LaserScan topics in the recording: "
                + (", ".join(lasers) or "none")
            )
        scans = [_read_sensor(rec, spec, stream.height_band) for spec in specs]
        if len({_is_grid(sensor) for sensor in scans}) > 1:
            raise InputFormatError(
                "OccupancyGrid sensors cannot be mixed with scan sensors (LaserScan, "
                "PointCloud2, depth Image) in one run"
            )
        transforms = rec.transforms()
        odometry = None
        if stream.odom:
            if rec.topic_type(stream.odom) != ODOMETRY:
                raise InputFormatError(
                    f"--odom {stream.odom} has type {rec.topic_type(stream.odom)}, not "
                    "nav_msgs/Odometry"
                )
            odometry = Odometry.from_records(stream.odom, rec.read(stream.odom))
    tf = TfBuffer(transforms, tolerance=stream.pose_tolerance) if transforms else None
    return scans, odometry, tf


def _load_bag(path: Path, stream, specs) -> _Loaded:
    from evgrid.streams import StaticPoses, estimate_pose_lag, place_scans, pose_source

    scans, odometry, tf = _read_bag(path, specs, stream)
    frames = [spec.frame or _frame_id(s[0]) for spec, s in zip(specs, scans)]
    grid_inputs = _is_grid(scans[0])
    source = pose_source(specs, frames, stream, odometry=odometry, tf=tf,
                         grid_inputs=grid_inputs)
    placement = place_scans(
        source, specs, frames, [[s.stamp for s in sensor] for sensor in scans],
        offsets=stream.offset_of(specs),
        end_stamps=None if grid_inputs else [[s.end_stamp for s in sensor] for sensor in scans],
    )
    for line in placement.warnings(specs):
        print(line, file=sys.stderr)
    lag: list[dict[str, float] | None] = [None] * len(specs)
    if odometry is not None and not grid_inputs:
        lag = [estimate_pose_lag(sensor, odometry) for sensor in scans]
    return _Loaded(tuple(specs), scans, placement.poses, source.fixed_frame, source.description,
                   placement.without_pose, lag, placement.end_poses,
                   static=isinstance(source, StaticPoses))


def _load_carmen(path: Path, stream, specs) -> _Loaded:
    from evgrid.io.carmen import read_carmen
    from evgrid.streams import SensorSpec

    if len(specs) > 1 or (specs and specs[0].topic != "FLASER"):
        raise ParameterError(
            "a CARMEN log has one sensor, FLASER (--sensor FLASER or no --sensor)"
        )
    if specs and specs[0].extrinsic is not None:
        raise ParameterError("CARMEN FLASER lines carry the laser's own pose; drop =x,y,yaw")
    if stream.odom not in (None, "ODOM"):
        raise ParameterError(
            f"--odom {stream.odom}: a CARMEN log's odometry is its ODOM lines (--odom ODOM); "
            "without --odom the FLASER lines' own poses are used"
        )
    log = read_carmen(path)
    spec = SensorSpec("FLASER", frame="laser")
    if stream.odom == "ODOM":
        poses, source = log.odometry_laser_poses(), "CARMEN ODOM lines (raw odometry)"
    else:
        poses, source = log.laser_poses, "CARMEN FLASER poses"
    # Keep the file's order: CARMEN stamps can step back a little; steps follow the robot.
    return _Loaded((spec,), [list(log.scans)], [poses], stream.fixed_frame or "map", source,
                   [0], [None])


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------


def _window_size(size, max_range, loaded: _Loaded) -> float:
    from evgrid.streams import window_size

    if size is not None:
        return float(size)
    if _is_grid(loaded.scans[0]):  # the maps define the window; this only sizes the canvas
        x_min, x_max, y_min, y_max = loaded.scans[0][0].geometry.extent
        return float(max(x_max - x_min, y_max - y_min))
    reach = max(max(s.range_max for s in sensor) for sensor in loaded.scans)
    if max_range is not None and not max_range > 0:
        max_range = None  # PipelineParams names the bad --max-range
    return window_size(reach, max_range)


def _select_steps(args, stream, loaded: _Loaded) -> np.ndarray:
    from evgrid.streams import synchronise

    stamps = [np.array([s.stamp for s in sensor]) for sensor in loaded.scans]
    pairs = synchronise(stamps, tolerance=stream.sync_tolerance)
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


@dataclass
class _Run:
    """What a run reads and how it is configured, before any step."""

    path: Path
    loaded: _Loaded
    params: PipelineParams
    pairs: np.ndarray  # (steps, sensors) scan index per sensor (-1: none)
    offsets: tuple  # per sensor: seconds added to its stamps for the pose lookup
    unpaired: list = field(default_factory=list)  # per sensor: steps without its scan
    scan_matching: dict | None = None  # PoseCorrector.summary() with --scan-matching


def _prepare(args: argparse.Namespace) -> _Run:
    from evgrid.cli._options import option_values
    from evgrid.pipeline import pipeline_params, run_options, stream_params
    from evgrid.streams import parse_sensor

    path = Path(args.input)
    if not path.exists():
        raise InputFormatError(f"input {str(path)!r} does not exist")
    values = option_values(args, run_options())
    stream = stream_params(values)
    specs = [parse_sensor(text) for text in args.sensor]
    loaded = _load_carmen(path, stream, specs) if _is_carmen(path) else _load_bag(path, stream,
                                                                                  specs)
    pairs = _select_steps(args, stream, loaded)
    params = pipeline_params(
        values, loaded.specs, fixed_frame=loaded.fixed_frame,
        size=_window_size(values["size"], values["max_range"], loaded),
    )
    matched = None
    if stream.scan_matching:
        from evgrid.streams import scan_match

        if _is_grid(loaded.scans[0]):
            raise ParameterError("--scan-matching needs scans; OccupancyGrid sensors are maps")
        loaded.poses, loaded.end_poses, matched = scan_match(
            loaded.scans, loaded.poses, pairs, end_poses=loaded.end_poses,
            laser_odometry=loaded.static, max_range=values["max_range"])
        loaded.pose_source += f", corrected by scan matching ({matched['mode']})"
    return _Run(path, loaded, params, pairs, stream.offset_of(loaded.specs),
                [0] * len(loaded.specs), matched)


@dataclass
class _Step:
    output: StepOutput
    clock_pose: np.ndarray  # the first sensor's pose (x, y, yaw)


def _steps(run: _Run):
    """Run the pipeline over the chosen steps, counting sensors without a scan in
    ``run.unpaired``."""
    from evgrid.cli._progress import progress
    from evgrid.pipeline import Pipeline

    loaded = run.loaded
    pipeline = Pipeline(run.params)
    grid_mode = _is_grid(loaded.scans[0])
    for row in progress(run.pairs, total=len(run.pairs), desc="evgrid run"):
        scans: list[Any] = []  # Scan or OccupancyGridRecord; None: no scan of that sensor
        poses: list[np.ndarray | None] = []
        ends: list[np.ndarray | None] = []
        for k in range(len(loaded.specs)):
            index = int(row[k])
            pose = loaded.poses[k][index] if index >= 0 else None
            if pose is None or not np.isfinite(pose).all():  # pose is None: index < 0
                run.unpaired[k] += 1
                scans.append(None)
                poses.append(None)
                ends.append(None)
            else:
                scans.append(loaded.scans[k][index])
                poses.append(pose)
                end = None if loaded.end_poses is None else loaded.end_poses[k][index]
                ends.append(end if end is not None and np.isfinite(end).all() else None)
        stamp = scans[0].stamp
        if grid_mode:
            output = pipeline.step_grids(stamp, scans)
        else:
            output = pipeline.step(stamp, scans, poses, scan_end_poses=ends)
        clock_pose = poses[0]
        assert clock_pose is not None  # the first sensor is in every step (its stamp, above)
        yield _Step(output, clock_pose)


def _canvas(run: _Run):
    """The world canvas of the pictures and the map: the first sensor's path plus half a window
    (OccupancyGrid sensors: the first map)."""
    from evgrid.grid import GridGeometry

    loaded, params = run.loaded, run.params
    if _is_grid(loaded.scans[0]):
        return loaded.scans[0][int(run.pairs[0, 0])].geometry
    assert params.size is not None  # _prepare() sized the window
    return GridGeometry.around(loaded.poses[0][run.pairs[:, 0], :2],
                               margin=params.size / 2.0 + params.resolution,
                               resolution=params.resolution, frame_id=loaded.fixed_frame)


def run_outputs(fmt: str) -> tuple[str, ...]:
    """The names ``evgrid run`` writes into ``--out`` for ``--format fmt``."""
    return (_FORMAT_NAMES[fmt], "objects.csv", "tracks.csv", "summary.png", "run.gif", "map.yaml",
            "map.pgm", "run.json")


def output_folder(out, fmt: str, *, force: bool = False):
    """The :class:`~evgrid.io.outputs.OutputFolder` of one run into ``out``."""
    from evgrid.io.outputs import OutputFolder

    return OutputFolder(out, run_outputs(fmt), force=force, command="evgrid run")


def _check_memory(run: _Run, canvas_shape, *, gif_frames: int) -> None:
    """Refuse, before allocating, a run that would not fit in the memory available."""
    from evgrid.io.system import available_memory
    from evgrid.memory import check_memory, estimate_run_memory
    from evgrid.viz import RUN_MAX_CELLS

    params = run.params
    # _prepare() sized the window; PipelineParams fills in the default detector
    assert params.size is not None and params.detector is not None
    estimate = estimate_run_memory(
        params.shape, n_sensors=len(params.sensors), canvas_shape=canvas_shape,
        decision=params.detector.decision, gif_frames=gif_frames,
        gif_frame_shape=(min(params.shape[0], RUN_MAX_CELLS), min(params.shape[1], RUN_MAX_CELLS)),
    )
    size, resolution = f"{params.size:g} m", f"{params.resolution:g} m"
    check_memory(estimate, available_memory(), what="evgrid run", lowered_by={
        "window": f"use a smaller --size (now {size}) or a coarser --resolution (now {resolution})",
        "canvas": f"use a coarser --resolution (now {resolution}) or a smaller --size (now "
                  f"{size}); the canvas spans the robot's path plus one window, so a shorter "
                  "--duration or --max-steps lowers it too",
        "pictures": "use fewer --gif-frames, a smaller --size or a coarser --resolution",
    })


def _sensor_summary(run: _Run) -> list[dict]:
    loaded = run.loaded
    out = []
    for k, s in enumerate(loaded.specs):
        entry = {"topic": s.topic, "frame": s.frame, "extrinsic": s.extrinsic,
                 "scans": len(loaded.scans[k]), "steps_without_scan": run.unpaired[k],
                 "scans_without_pose": loaded.without_pose[k],
                 "time_offset": run.offsets[k]}
        if loaded.lag[k] is not None:
            entry["measured_odometry_lag"] = loaded.lag[k]
        out.append(entry)
    return out


def write_outputs(out: Path, run: _Run, steps, *, fmt: str, gif_frames: int,
                  force: bool = False) -> dict:
    """Consume the steps and write every output of ``evgrid run`` into ``out``, under the output
    contract (:func:`output_folder`: staged, then moved in at once when complete). Returns
    run.json's content."""
    from evgrid import viz
    from evgrid.grid import paste
    from evgrid.io.bag_writer import GridBagWriter
    from evgrid.io.mapserver import write_map
    from evgrid.tracks import track_ids_for
    from evgrid.transforms import inverse, transform_points

    loaded, params, pairs = run.loaded, run.params, run.pairs
    folder = output_folder(out, fmt, force=force)
    folder.check()
    canvas = _canvas(run)
    _check_memory(run, canvas.shape, gif_frames=min(len(pairs), max(1, gif_frames)))
    canvas_state = np.full(canvas.shape, -1, dtype=np.int8)
    flag_counts = np.zeros(canvas.shape, dtype=np.int32)
    with folder:
        tmp = folder.staging
        gif_every = max(1, int(math.ceil(len(pairs) / max(1, gif_frames))))
        frames, stamps, ro_counts, rf_counts, occupied_counts = [], [], [], [], []
        objects_xy: list[tuple[float, float]] = []
        objects_stamp: list[float] = []
        n_objects = {"recently_occupied": 0, "recently_free": 0}
        step_tracks, frame_tracks, track_ids = [], [], set()
        track_rows: list[tuple[int, int, list]] = []  # (step, track id, tracks.csv row)
        seen_steps: dict[int, np.ndarray] = {}  # step: the fixed frame to the first sensor's
        bag_path = tmp / _FORMAT_NAMES[fmt]
        bag_formats: dict[str, OutputFormat] = {
            "bag": "rosbag1", "mcap": "mcap", "rosbag2": "rosbag2"
        }
        bag_format = bag_formats[fmt]
        with open(tmp / "objects.csv", "w", newline="") as handle, \
                open(tmp / "tracks.csv", "w", newline="") as track_handle, \
                GridBagWriter(bag_path, format=bag_format) as bag:
            writer = csv.writer(handle)
            writer.writerow(["stamp", "step", "kind", "x", "y", "sensor_x", "sensor_y", "cells",
                             "track_id"])
            track_writer = csv.writer(track_handle)
            track_writer.writerow(["stamp", "step", "track_id", "x", "y", "vx", "vy", "sensor_x",
                                   "sensor_y", "age"])
            for item in steps:
                step, stamp = item.output, item.output.stamp
                geo = step.geometry
                bag.write_step(stamp, geo, step.state, step.recently_occupied, step.recently_free)
                to_sensor = inverse(item.clock_pose)
                on_track = track_ids_for([(o.x, o.y) for o in step.objects], step.tracks)
                for obj, track_id in zip(step.objects, on_track):
                    sx, sy = transform_points(to_sensor, [[obj.x, obj.y]])[0]
                    writer.writerow([f"{stamp:.9f}", step.step, obj.kind, f"{obj.x:.4f}",
                                     f"{obj.y:.4f}", f"{sx:.4f}", f"{sy:.4f}", obj.cells,
                                     "" if track_id is None else track_id])
                    n_objects[obj.kind] += 1
                    if obj.kind == "recently_occupied":
                        objects_xy.append((obj.x, obj.y))
                        objects_stamp.append(stamp)
                # rows are sorted at the end: backfilled rows (track_backfill_steps) belong to
                # earlier steps
                seen_steps[step.step] = to_sensor
                placed = [(0, stamp, track) for track in step.tracks] + list(step.backfill)
                for back, track_stamp, track in placed:
                    number = step.step - back
                    into_sensor = seen_steps[number]
                    sx, sy = transform_points(into_sensor, [[track.x, track.y]])[0]
                    track_rows.append((number, track.id, [
                        f"{track_stamp:.9f}", number, track.id, f"{track.x:.4f}",
                        f"{track.y:.4f}", f"{track.vx:.4f}", f"{track.vy:.4f}", f"{sx:.4f}",
                        f"{sy:.4f}", track.age]))
                    track_ids.add(track.id)
                step_tracks.append(step.tracks)
                paste(canvas_state, canvas, step.state, geo, where=step.state >= 0)
                paste(flag_counts, canvas, step.recently_occupied, geo, add=True)
                stamps.append(stamp)
                ro_counts.append(int(step.recently_occupied.sum()))
                rf_counts.append(int(step.recently_free.sum()))
                occupied_counts.append(int((step.state == 1).sum()))
                if step.step % gif_every == 0:
                    frames.append(viz.RunStep(step.step, stamp, step.state,
                                              step.recently_occupied, step.recently_free,
                                              geo.extent, item.clock_pose))
                    frame_tracks.append(step.tracks)
            track_writer.writerows(row for _, _, row in sorted(track_rows, key=lambda r: r[:2]))
        viz.save_run_gif(tmp / "run.gif", frames, recording=run.path.name,
                         frame_id=loaded.fixed_frame, n_steps=len(pairs), first_stamp=stamps[0],
                         tracks=frame_tracks, fps=10)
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
            tracks=step_tracks, title=f"evgrid run {run.path.name}: {len(pairs)} steps, "
            f"{', '.join(s.topic for s in loaded.specs)}",
        )
        summary = {
            "input": str(run.path),
            "sensors": _sensor_summary(run),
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
            "tracks": {"confirmed": len(track_ids),
                       "rows": len(track_rows)},
            **({"scan_matching": run.scan_matching} if run.scan_matching is not None else {}),
            "outputs": list(folder.outputs),
        }
        (tmp / "run.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    force = bool(getattr(args, "force", False))  # evgrid batch passes no --force per recording
    output_folder(out, args.format, force=force).check()  # before reading the recording
    prepared = _prepare(args)
    with contextlib.closing(_steps(prepared)) as steps:  # a stop closes the progress bar first
        summary = write_outputs(out, prepared, steps, fmt=args.format,
                                gif_frames=args.gif_frames, force=force)
    objects = summary["objects"]
    print(
        f"{summary['steps']} steps, {objects['recently_occupied']} recently occupied and "
        f"{objects['recently_free']} recently free objects, "
        f"{summary['tracks']['confirmed']} confirmed tracks; "
        f"{summary['recently_occupied_per_step']:.1f} recently occupied cells per step (of "
        f"{summary['occupied_per_step']:.0f} occupied); wrote {out}/",
        file=sys.stdout,
    )
    return 0
