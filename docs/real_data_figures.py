"""Figures of the shared real recordings: ``python docs/real_data_figures.py [--only PART,...]``.

Runs the pipeline of ``evgrid run`` over the recordings in ``../shared/data`` and writes
``docs/REAL_DATA.md``. Parts (``--only`` picks some; the others keep their last section):

- ``static``: the stationary-laser and two-laser recordings, scored with
  :func:`evgrid.metrics.static_scene_figures` (walls are cells occupied in most steps; a flagged
  object more than 0.3 m from any wall is a mover; these recordings have no ground truth);
- ``moving``: the annotated moving-wheelchair bag, scored by ``docs/score_moving.py``'s rule
  (walking people found; detections true, near a standing person, or false); the poses are
  ``/odom`` interpolated at each scan's stamp (and at its last beam's, for deskewing) times the
  laser's extrinsic, as ``evgrid run --sensor "/scan=0.850326,0.235214,0.734547" --odom /odom``
  computes them;
- ``carmen``: the Intel Research Lab log, with its corrected poses and with its raw ODOM lines:
  recently occupied cells per scan on static structure (cells within one cell of the map built
  from every scan with the corrected poses, where at least two scans hit and more than 30 % of
  the scans that saw the cell hit it), flags taken into the corrected frame at their scan;
- ``scan_matching``: the same log and count, the laser model's defaults from the corrected poses
  and from the ODOM lines, each as given and refined by scan matching (``--scan-matching``), with
  the pipeline's confirmed tracks per scan and the matching's time per scan.

Each part compares the plain inverse sensor model (every laser-model option of
:class:`~evgrid.pipeline.PipelineParams` off: what evgrid did before issue 14) with the model's
defaults, and each mechanism alone.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from evgrid.detector import DetectorParams
from evgrid.errors import EvgridError
from evgrid.io import read_carmen, read_topic
from evgrid.io.files import atomic_write
from evgrid.metrics import static_scene_figures
from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec, run_still

DOCS = Path(__file__).resolve().parent
DATA = DOCS.parent / ".." / "shared" / "data"
OUT = DOCS / "REAL_DATA.md"
STATIONARY = DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = DATA / "obstacle_detector" / "scans_demo.bag"
MOVING = DATA / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag"
INTEL = DATA / "carmen" / "intel-corrected.log.gz"
FRONT = (0.23565, -0.0005, 0.0)  # SOURCES.md: robot -> front_scanner (x, y, yaw)
REAR = (-0.23832, 0.00542, 3.141592)

#: Every laser-model option off: the plain inverse sensor model.
PLAIN = dict(no_return_range=None, silent_window=None, silent_turn=None, dropout_gap=0,
             hit_margin=0.0, grazing_angle=None, deskew=False)
_DEFAULTS = PipelineParams((SensorSpec("x"),))
#: The laser model's defaults, as PipelineParams declares them.
MODEL = {name: getattr(_DEFAULTS, name) for name in PLAIN}


def _describe(options: dict) -> str:
    changed = [f"{k}={v}" for k, v in options.items()]
    return ", ".join(changed) if changed else "defaults"


def _score_moving_module():
    spec = importlib.util.spec_from_file_location("score_moving", DOCS / "score_moving.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --- static robots -------------------------------------------------------------------------------


def static_part() -> list[str]:
    def run(specs, streams, poses, *, coverage="paper", sensor_grid="memory", laser=None):
        params = PipelineParams(
            tuple(specs), size=12.0, sensor_grid=sensor_grid,
            detector=DetectorParams(alpha_sensors=(0.05,) * len(specs), coverage=coverage),
            **(laser or {}),
        )
        return run_still(params, streams, poses)

    rows = []
    scan = read_topic(STATIONARY, "/scan")
    front, rear = read_topic(TWO_LASERS, "/front_scan"), read_topic(TWO_LASERS, "/rear_scan")
    specs = [SensorSpec("/front_scan", extrinsic=FRONT), SensorSpec("/rear_scan", extrinsic=REAR)]
    for model, laser in (("laser model (defaults)", None), ("plain model", PLAIN)):
        for grid in ("memory", "scan"):
            outs = run([SensorSpec("/scan")], [scan], [(0, 0, 0)], sensor_grid=grid, laser=laser)
            rows.append(("stationary, /scan", f"sensor grid {grid}", model, len(outs),
                         static_scene_figures(outs)))
        for coverage in ("paper", "observed"):
            outs = run(specs, [front, rear], [FRONT, REAR], coverage=coverage, laser=laser)
            rows.append(("two lasers, front + rear", f"coverage {coverage}", model, len(outs),
                         static_scene_figures(outs)))
        outs = run(specs[1:], [rear], [REAR], laser=laser)
        rows.append(("two lasers, rear only", "single sensor", model, len(outs),
                     static_scene_figures(outs)))
    lines = [
        "The pipeline of `evgrid run` (0.05 m cells, a 12 m window, alpha_s = 0.05, "
        "alpha_pred = 0.2) over every scan. Walls are the cells occupied in most steps; a "
        "recently occupied object more than 0.3 m from any wall counts as a mover. No ground "
        "truth exists for these recordings.",
        "",
        "| recording | setting | laser model | steps | wall cells | wall flag rate (per cell "
        "and step) | steps with a mover | movers | flags on walls |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, setting, model, steps, f in rows:
        lines.append(f"| {name} | {setting} | {model} | {steps} | {f['wall_cells']} | "
                     f"{100 * f['wall_flag_rate']:.2f} % | {100 * f['steps_with_mover']:.0f} % | "
                     f"{f['off_wall_objects']} | {f['on_wall_objects']} |")
    return lines


# --- the moving wheelchair -----------------------------------------------------------------------


def moving_configs():
    """(name, PipelineParams overrides, DetectorParams overrides, odometry offset in s)."""
    return [
        ("plain model (the paper's method as evgrid ran it before issue 14)", PLAIN, {}, 0.0),
        ("laser model (defaults)", {}, {}, 0.0),
        ("defaults, odometry read 0.15 s later (its lag)", {}, {}, 0.15),
        ("plain + deskew", {**PLAIN, "deskew": True}, {}, 0.0),
        ("plain + hit_margin 0.075 m", {**PLAIN, "hit_margin": 0.075}, {}, 0.0),
        ("plain + grazing_angle 75°", {**PLAIN, "grazing_angle": 75.0}, {}, 0.0),
        ("plain + no_return_range 8 m", {**PLAIN, "no_return_range": 8.0}, {}, 0.0),
        ("plain + silent_window 50", {**PLAIN, "silent_window": 50}, {}, 0.0),
        ("plain + silent_turn 45°", {**PLAIN, "silent_turn": 45.0}, {}, 0.0),
        ("plain + dropout_gap 5", {**PLAIN, "dropout_gap": 5}, {}, 0.0),
        ("defaults without silent_turn", {"silent_turn": None}, {}, 0.0),
        ("defaults without dropout_gap", {"dropout_gap": 0}, {}, 0.0),
        ("defaults, silent_window 10 instead of silent_turn",
         {"silent_window": 10, "silent_turn": None}, {}, 0.0),
        ("defaults, temporal_conflict liu", {}, {"temporal_conflict": "liu"}, 0.0),
        ("defaults, decision graded", {}, {"decision": "graded"}, 0.0),
        ("defaults, liu + graded", {}, {"temporal_conflict": "liu", "decision": "graded"}, 0.0),
        ("plain, temporal_conflict liu", PLAIN, {"temporal_conflict": "liu"}, 0.0),
    ]


def moving_part() -> list[str]:
    from evgrid.io.bag import Recording
    from evgrid.scoring import score_detections
    from evgrid.transforms import compose, interpolate_poses, inverse, transform_points

    sm = _score_moving_module()
    ann = sm.read_annotations(MOVING)
    with Recording(MOVING) as rec:
        scans = sorted(rec.read("/scan"), key=lambda s: s.stamp)
        odom = sorted(rec.read("/odom"), key=lambda o: o.stamp)
    o_stamps = np.array([o.stamp for o in odom])
    o_poses = np.array([[o.x, o.y, o.yaw] for o in odom])
    annotated = {round(s, 6) for s in ann.scans()}
    rows = []
    for name, laser, detector, offset in moving_configs():
        params = PipelineParams(
            (SensorSpec("/scan", extrinsic=sm.LASER_ON_BASE),), size=23.0, fixed_frame="odom",
            detector=DetectorParams(alpha_sensors=(0.05,), **detector), **laser,
        )
        pipe = Pipeline(params)
        found: dict[str, dict] = {"all": {}, "recently_occupied": {}}
        n_steps = n_objects = 0
        for s in scans:
            try:
                start = interpolate_poses(o_stamps, o_poses, s.stamp + offset, tolerance=0.1)
                end = interpolate_poses(o_stamps, o_poses, s.end_stamp + offset, tolerance=0.1)
            except EvgridError:
                continue  # outside the odometry: evgrid run skips the scan too
            pose, end_pose = compose(start, sm.LASER_ON_BASE), compose(end, sm.LASER_ON_BASE)
            out = pipe.step(s.stamp, [s], [pose], scan_end_poses=[end_pose])
            n_steps += 1
            n_objects += len(out.objects)
            key = round(s.stamp, 6)
            if key in annotated:
                to_laser = inverse(pose)
                for kind in found:
                    xy = [[o.x, o.y] for o in out.objects if kind in ("all", o.kind)]
                    found[kind][key] = (transform_points(to_laser, xy) if xy
                                        else np.zeros((0, 2)))
        scores = {}
        for kind, per_scan in found.items():
            dets, people, walking = [], [], []
            for stamp in ann.scans():
                sel = ann.stamps == stamp
                dets.append(per_scan.get(round(stamp, 6), np.zeros((0, 2))))
                people.append(ann.laser_xy[sel])
                walking.append(ann.walking[sel])
            scores[kind] = score_detections(dets, people, walking)
        rows.append((name, scores, n_objects / n_steps))
        print(f"moving: {name}: recall {scores['all'].recall:.3f}, "
              f"{scores['all'].false_per_scan:.2f} false per scan", file=sys.stderr)
    n_walk = int(ann.walking.sum())
    lines = [
        f"`general_tracking_moving_1_first36s.bag` ({len(scans)} scans; {len(ann.stamps)} "
        f"annotations on {len(ann.scans())} scans, {n_walk} walking). Detections are all the "
        "objects of `objects.csv` (recently occupied and recently free), and apart the "
        "recently occupied ones alone, scored on the annotated scans within 0.75 m in the laser "
        "frame. 0.05 m cells, a 23 m window (`evgrid run`'s default for range_max 11 m).",
        "",
        "| configuration | recall (walking) | precision | false per scan | near standing "
        "| recently occupied only: recall / precision / false per scan | objects per step |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, scores, per_step in rows:
        a, ro = scores["all"], scores["recently_occupied"]
        lines.append(f"| {name} | {a.found}/{a.walking} = {a.recall:.3f} | {a.precision:.3f} | "
                     f"{a.false_per_scan:.2f} | {a.near_standing} | {ro.recall:.3f} / "
                     f"{ro.precision:.3f} / {ro.false_per_scan:.2f} | {per_step:.2f} |")
    return lines


# --- the Intel Research Lab log --------------------------------------------------------------


def carmen_configs():
    return [
        ("plain model", PLAIN),
        ("laser model (defaults)", {}),
        ("plain + hit_margin 0.075 m", {**PLAIN, "hit_margin": 0.075}),
        ("plain + grazing_angle 75°", {**PLAIN, "grazing_angle": 75.0}),
        ("plain + no_return_range 8 m", {**PLAIN, "no_return_range": 8.0}),
        ("plain + dropout_gap 5", {**PLAIN, "dropout_gap": 5}),
    ]


def static_structure(log, poses, canvas):
    """Cells within one cell of the map built from every scan at ``poses`` (see the docstring)."""
    from scipy import ndimage

    from evgrid.sensors import scan_to_grid

    hits = np.zeros(canvas.shape, np.int32)
    misses = np.zeros(canvas.shape, np.int32)
    for scan, pose in zip(log.scans, poses):
        grid = scan_to_grid(scan, canvas, pose, max_range=15.0, no_return="ignore")
        hits += grid == 100
        misses += grid == 0
    static = (hits >= 2) & (hits > 0.3 * (hits + misses))
    return ndimage.binary_dilation(static, iterations=1)


def _static_canvas(log, corrected):
    """The Intel lab's map canvas (0.05 m cells, 20 m around the corrected path) and its
    static structure (:func:`static_structure`)."""
    from evgrid.grid import GridGeometry

    low = corrected[:, :2].min(axis=0) - 20.0
    high = corrected[:, :2].max(axis=0) + 20.0
    shape = tuple(int(v) for v in np.ceil((high - low) / 0.05)[::-1])
    canvas = GridGeometry(0.05, shape, (float(low[0]), float(low[1])), "map")
    return canvas, static_structure(log, corrected, canvas)


def _count_flags(log, pipe, poses, corrected, canvas, near):
    """Run ``pipe`` over the log's scans placed at ``poses``; return the recently occupied
    cells that fall on static structure once moved to the corrected poses, every recently
    occupied cell, the recently occupied objects and the confirmed-track rows, summed."""
    from evgrid.transforms import compose, inverse, transform_points

    on = flags = objects = tracks = 0
    for k, scan in enumerate(log.scans):
        out = pipe.step(scan.stamp, [scan], [poses[k]])
        objects += sum(o.kind == "recently_occupied" for o in out.objects)
        tracks += len(out.tracks)
        rows_, cols = np.nonzero(out.recently_occupied)
        flags += rows_.size
        if rows_.size:
            xy = np.column_stack(out.geometry.cell_to_world(rows_, cols))
            world = transform_points(compose(corrected[k], inverse(poses[k])), xy)
            r, c = canvas.world_to_cell(world[:, 0], world[:, 1])
            inside = canvas.contains(r, c)
            on += int(near[r[inside], c[inside]].sum())
    return on, flags, objects, tracks


def carmen_part() -> list[str]:

    log = read_carmen(INTEL)
    corrected = log.laser_poses
    sources = {"corrected": corrected, "ODOM lines": log.odometry_laser_poses()}
    canvas, near = _static_canvas(log, corrected)
    rows = []
    for name, laser in carmen_configs():
        for source, poses in sources.items():
            pipe = Pipeline(PipelineParams((SensorSpec("FLASER"),), size=30.0, **laser))
            on, flags, objects, _ = _count_flags(log, pipe, poses, corrected, canvas, near)
            n = len(log.scans)
            rows.append((name, source, on / n, flags / n, objects / n))
            print(f"carmen: {name}, {source}: {on / n:.2f} static flags per scan",
                  file=sys.stderr)
    lines = [
        f"`intel-corrected.log.gz` ({len(log.scans)} scans, 3.35 s apart): recently occupied "
        "cells per scan on static structure, all recently occupied cells per scan, and recently "
        "occupied objects per scan; 0.05 m cells, a 30 m window.",
        "",
        "| configuration | poses | flags on static structure per scan | flags per scan "
        "| recently occupied objects per scan |",
        "|---|---|---|---|---|",
    ]
    for name, source, on, flags, objects in rows:
        lines.append(f"| {name} | {source} | {on:.2f} | {flags:.2f} | {objects:.2f} |")
    return lines


def scan_matching_part() -> list[str]:
    """The laser model's defaults on the Intel log from four pose sources: the corrected poses
    and the ODOM lines, each as given and refined by scan matching as ``evgrid run
    --scan-matching`` refines them (:func:`evgrid.streams.scan_match`, the poses as the prior);
    flags on static structure as :func:`carmen_part` counts them, and the pipeline's confirmed
    tracks per scan."""
    from evgrid.streams import scan_match

    log = read_carmen(INTEL)
    corrected = log.laser_poses
    n = len(log.scans)
    given = {"corrected": corrected, "ODOM lines": log.odometry_laser_poses()}
    sources = {}
    for name, poses in given.items():
        sources[name] = (poses, math.nan)
        start = time.perf_counter()
        matched = scan_match([log.scans], [poses], np.arange(n)[:, None],
                             laser_odometry=False)[0][0]
        sources[f"{name} + scan matching"] = (matched, (time.perf_counter() - start) / n)
    canvas, near = _static_canvas(log, corrected)
    lines = [
        f"`intel-corrected.log.gz` ({n} scans): the laser model's defaults (the pipeline's "
        "tracker included) from each pose source; flags as in the section above (0.05 m cells, "
        "a 30 m window); confirmed-track rows per scan (`StepOutput.tracks`, coasting ones "
        "included, as `tracks.csv` counts them); the scan matching's wall time per scan.",
        "",
        "| poses | flags on static structure per scan | flags per scan "
        "| recently occupied objects per scan | track rows per scan | scan matching, ms a scan |",
        "|---|---|---|---|---|---|",
    ]
    for source, (poses, seconds) in sources.items():
        pipe = Pipeline(PipelineParams((SensorSpec("FLASER"),), size=30.0))
        on, flags, objects, tracks = _count_flags(log, pipe, poses, corrected, canvas, near)
        ms = "–" if math.isnan(seconds) else f"{1e3 * seconds:.1f}"
        lines.append(f"| {source} | {on / n:.2f} | {flags / n:.2f} | {objects / n:.2f} | "
                     f"{tracks / n:.3f} | {ms} |")
        print(f"scan matching: {lines[-1]}", file=sys.stderr)
    return lines


PARTS = {"static": ("Static robots", static_part),
         "moving": ("A moving robot: the annotated wheelchair bag", moving_part),
         "carmen": ("A moving robot in a static world: the Intel Research Lab log", carmen_part),
         "scan_matching": ("Scan-matched poses on the Intel Research Lab log",
                           scan_matching_part)}


def _old_sections() -> dict[str, str]:
    if not OUT.exists():
        return {}
    text = OUT.read_text(encoding="utf-8")
    found = {}
    for key, (title, _) in PARTS.items():
        match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
        if match:
            found[key] = match.group(1).strip("\n")
    return found


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default=",".join(PARTS),
                        help=f"parts to measure, comma-separated ({', '.join(PARTS)})")
    args = parser.parse_args(argv)
    only = [p for p in args.only.split(",") if p]
    unknown = sorted(set(only) - set(PARTS))
    if unknown:
        print(f"error: unknown part {unknown[0]!r}; choose from {', '.join(PARTS)}",
              file=sys.stderr)
        return 2
    if not DATA.is_dir():
        print(f"error: the shared recordings are not at {DATA}", file=sys.stderr)
        return 2
    measured = {}
    for key in only:
        start = time.perf_counter()
        body = PARTS[key][1]()
        seconds = time.perf_counter() - start
        measured[key] = "\n".join(
            [f"Measured by `python docs/real_data_figures.py --only {key}` ({seconds:.0f} s).", ""]
            + body)
    # the other parts as the file holds them now (another run may have measured them meanwhile)
    sections = {**_old_sections(), **measured}
    lines = [
        "# Figures on the shared real recordings",
        "",
        "Produced by `python docs/real_data_figures.py` (parts: `--only "
        + ",".join(PARTS) + "`). The laser model's defaults are "
        + _describe(MODEL) + "; the plain model is " + _describe(PLAIN) + ".",
    ]
    for key, (title, _) in PARTS.items():
        if key in sections:
            lines += ["", f"## {title}", "", sections[key]]
    atomic_write(OUT, ("\n".join(lines) + "\n").encode("utf-8"))
    print(OUT.read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
