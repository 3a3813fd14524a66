"""``evgrid demo --scenario moving``: the simulated moving robot, run through the pipeline, scored.

Writes, under ``--out``:

* ``metrics.json``: per configuration of :data:`DEMO_CONFIGS`, the people scores (walking people
  found, detections true / near standing / false) and the objects per step on static structure
  (:class:`evgrid.sim.moving_eval.MovingScore`);
* ``summary.png``: the true floor plan, where the recently occupied cells of the laser
  model's defaults on the raw odometry fell (taken to their true place), its detections and
  the laser's path;
* ``run.gif``: that run's grid window step by step.

``docs/evaluate_scenarios.py`` runs every configuration of :data:`evgrid.sim.moving_eval.CONFIGS`;
the demo runs the plain paper method, the laser model's defaults on the raw odometry (``evgrid
run --no-scan-matching``; ``evgrid run`` refines odometry by scan matching by default), and those
on the true poses (what pose error costs).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

#: What the moving demo writes into its output folder.
MOVING_OUTPUTS = ("summary.png", "run.gif", "metrics.json")

#: The configurations the demo runs (all of them: ``python docs/evaluate_scenarios.py``).
DEMO_CONFIGS = ("paper, plain", "defaults", "defaults, true poses")


def run_moving_demo(out: Path, *, steps: int | None, seed: int, stream=None,
                    force: bool = False) -> dict:
    """Simulate, run and score the moving robot into ``out``; returns the metrics dict.

    The outputs go through :class:`evgrid.io.outputs.OutputFolder`, as every demo's do.
    """
    from evgrid import viz
    from evgrid.grid import GridGeometry
    from evgrid.io.files import atomic_write
    from evgrid.io.outputs import OutputFolder
    from evgrid.sim.moving import moving_scenario, simulate_moving
    from evgrid.sim.moving_eval import config, format_table, run_configs
    from evgrid.transforms import compose, inverse, transform_points

    # --steps and --seed are checked by run_demo, the one caller
    stream = sys.stderr if stream is None else stream
    folder = OutputFolder(out, MOVING_OUTPUTS, force=force, command="evgrid demo")
    folder.check()  # refuse an occupied folder before simulating anything
    base = moving_scenario(seed=seed)
    duration = None if steps is None else steps * base.laser.scan_period
    scenario = base if duration is None else moving_scenario(seed=seed, duration=duration)
    print(f"demo moving: simulating {scenario.n_scans} scans ({scenario.duration:.1f} s)",
          file=stream)
    run = simulate_moving(scenario, seed=seed)
    x0, x1, y0, y1 = scenario.bounds
    canvas = GridGeometry(0.05, (int(math.ceil((y1 - y0 + 2) / 0.05)),
                                 int(math.ceil((x1 - x0 + 2) / 0.05))), (x0 - 1.0, y0 - 1.0),
                          "world")
    flags = np.zeros(canvas.shape, dtype=np.int32)
    objects_xy: list[np.ndarray] = []
    frames: list[np.ndarray] = []
    occupied_counts: list[int] = []
    free_counts: list[int] = []
    gif_every = max(1, len(run.scans) // 80)

    def on_step(name, k, step, recently_occupied, pose) -> None:
        if name != "defaults":
            return
        to_world = compose(run.laser_poses[k], inverse(pose))
        rows, cols = np.nonzero(recently_occupied)
        x, y = step.geometry.cell_to_world(rows, cols)
        world = transform_points(to_world, np.column_stack((x, y)))
        r, c = canvas.world_to_cell(world[:, 0], world[:, 1])
        inside = (r >= 0) & (r < canvas.shape[0]) & (c >= 0) & (c < canvas.shape[1])
        np.add.at(flags, (r[inside], c[inside]), 1)
        objects_xy.append(transform_points(to_world, [[o.x, o.y] for o in step.objects
                                                       if o.kind == "recently_occupied"]))
        occupied_counts.append(int(recently_occupied.sum()))
        free_counts.append(int(step.recently_free.sum()))
        if k % gif_every == 0:
            frames.append(viz.run_frame(step.state, recently_occupied, step.recently_free))

    print(f"demo moving: running {', '.join(DEMO_CONFIGS)}", file=stream)
    scores = run_configs(run, [config(name) for name in DEMO_CONFIGS], on_step=on_step)
    metrics = {
        "scenario": scenario.name,
        "description": scenario.description,
        "seed": seed,
        "steps": len(run.scans),
        "duration": scenario.duration,
        "configs": {s.config: s.as_dict() for s in scores},
        "table": format_table(scores),
    }
    with folder:
        tmp = folder.staging
        assert tmp is not None  # entering the folder opened it
        truth = run.static_cells(canvas)
        state = np.where(truth, 1, 0).astype(np.int8)
        drawn = scores[DEMO_CONFIGS.index("defaults")]
        viz.save_run_summary(
            tmp / "summary.png", canvas_state=state, flag_counts=flags, extent=canvas.extent,
            stamps=run.stamps[: len(occupied_counts)], occupied_flags=np.array(occupied_counts),
            free_flags=np.array(free_counts),
            objects_xy=np.concatenate(objects_xy + [np.zeros((0, 2))]),
            trajectory=run.laser_poses[: len(occupied_counts)], frame_id="world, true",
            title=(f"moving robot, the laser model on raw odometry: {drawn.people.found} of "
                   f"{drawn.people.walking} walking people found, "
                   f"{drawn.static_per_step:.1f} objects per step on walls and furniture"),
        )
        viz.save_gif(tmp / "run.gif", frames, fps=7.5 / gif_every)
        atomic_write(tmp / "metrics.json", (json.dumps(metrics, indent=2) + "\n").encode())
    return metrics
