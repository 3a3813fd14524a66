"""Figures of the shared real recordings: ``python docs/real_data_figures.py``.

Runs the pipeline of ``evgrid run`` over the whole stationary-laser and two-laser recordings in
``../shared/data`` and writes ``docs/REAL_DATA.md`` with
:func:`evgrid.metrics.static_scene_figures`: walls are cells occupied in most steps; a flagged
object more than 0.3 m from any wall is a mover (the recordings have no ground truth).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from evgrid.detector import DetectorParams
from evgrid.io import read_topic
from evgrid.metrics import static_scene_figures
from evgrid.pipeline import PipelineParams, SensorSpec, run_still

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
OUT = Path(__file__).resolve().parent / "REAL_DATA.md"
STATIONARY = DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = DATA / "obstacle_detector" / "scans_demo.bag"
FRONT = (0.23565, -0.0005, 0.0)  # SOURCES.md: robot -> front_scanner (x, y, yaw)
REAR = (-0.23832, 0.00542, 3.141592)


def run(specs, streams, poses, *, coverage="paper", sensor_grid="memory"):
    params = PipelineParams(
        tuple(specs), size=12.0, sensor_grid=sensor_grid,
        detector=DetectorParams(alpha_sensors=(0.05,) * len(specs), coverage=coverage),
    )
    return run_still(params, streams, poses)


def main() -> int:
    if not DATA.is_dir():
        print(f"error: the shared recordings are not at {DATA}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    rows = []
    scan = read_topic(STATIONARY, "/scan")
    for grid in ("memory", "scan"):
        outs = run([SensorSpec("/scan")], [scan], [(0, 0, 0)], sensor_grid=grid)
        rows.append(("stationary, /scan", f"sensor grid {grid}", len(outs), static_scene_figures(outs)))
    front, rear = read_topic(TWO_LASERS, "/front_scan"), read_topic(TWO_LASERS, "/rear_scan")
    specs = [SensorSpec("/front_scan", extrinsic=FRONT), SensorSpec("/rear_scan", extrinsic=REAR)]
    for coverage in ("paper", "observed"):
        outs = run(specs, [front, rear], [FRONT, REAR], coverage=coverage)
        rows.append(("two lasers, front + rear", f"coverage {coverage}", len(outs),
                     static_scene_figures(outs)))
    outs = run(specs[1:], [rear], [REAR])
    rows.append(("two lasers, rear only", "single sensor", len(outs), static_scene_figures(outs)))
    lines = [
        "# Figures on the shared real recordings",
        "",
        f"Produced by `python docs/real_data_figures.py` ({time.perf_counter() - start:.0f} s): the "
        "pipeline of `evgrid run` (0.05 m cells, a 12 m window, alpha_s = 0.05, alpha_pred = 0.2) "
        "over every scan. Walls are the cells occupied in most steps; a recently occupied object "
        "more than 0.3 m from any wall counts as a mover. No ground truth exists for these "
        "recordings.",
        "",
        "| recording | setting | steps | wall cells | wall flag rate (per cell and step) "
        "| steps with a mover | movers | flags on walls |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, setting, steps, f in rows:
        lines.append(f"| {name} | {setting} | {steps} | {f['wall_cells']} | "
                     f"{100 * f['wall_flag_rate']:.2f} % | {100 * f['steps_with_mover']:.0f} % | "
                     f"{f['off_wall_objects']} | {f['on_wall_objects']} |")
    tmp = OUT.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    os.replace(tmp, OUT)
    print("\n".join(lines[-len(rows):]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
