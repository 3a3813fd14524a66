"""``evgrid demo``: the paper's experiment (or another scenario) simulated, scored and drawn.

Writes, under ``--out`` (default ``evgrid-out/demo-SCENARIO``, e.g. ``evgrid-out/demo-paper``):

* ``frames/frame_NNN.png``: laser grid, camera grid, the paper's result and the ground truth;
* ``run.gif``: the frames as an animation;
* ``conflict_pairs.png``: the conflict pairs of the scenario's named cells and the evolution of
  every scored event;
* ``metrics.json``: per method, cell-level precision / recall / F1 of recently occupied (against
  "entered") and recently free (against "left"), with counts and object-level scores.

``--scenario classes`` runs the frame ``{free, human, robot, other}``: the laser reports only
occupied, the camera classifies. Its frames show the laser grid, the camera's labels, the paper's
agreement (``conflict_pair``), the coarse one (``conflict_pair_coarse``) and the ground truth, in
one colour per class (:mod:`evgrid.viz`); every method of ``metrics.json`` gets a ``per_class``
block (recently human, robot, other and free), and a per-class table is printed.

The folder follows evgrid's output contract (:mod:`evgrid.io.outputs`): only these outputs and a
manifest are written, a folder holding other files is refused (``--force`` writes beside them),
and the outputs appear all at once at the end, so an interrupted run leaves the previous output as
it was.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from evgrid.cli._progress import progress

if TYPE_CHECKING:
    from evgrid.sim import GridMode

DEFAULT_OUT_PARENT = Path("evgrid-out")
DEFAULT_SCENARIO = "paper"
#: What ``evgrid demo`` writes into ``--out`` (and nothing else, besides the manifest).
OUTPUTS = ("frames", "run.gif", "conflict_pairs.png", "metrics.json")


def register(subparsers) -> None:
    from evgrid.sim import MOVING_SCENARIOS, SCENARIOS

    p = subparsers.add_parser(
        "demo",
        help="simulate the paper's experiment, score the method against baselines, draw it",
        description=(
            "Simulate a scene with ground truth (default: the paper's experiment, Fig. 2), run the "
            "paper's method and four alternatives on the same laser and camera grids, and write "
            "frames, a GIF and metrics.json. The 'classes' scenario runs the frame {free, human, "
            "robot, other} (the laser reports only occupied, the camera classifies) and reports "
            "per-class metrics."
        ),
    )
    p.add_argument(
        "--scenario",
        choices=SCENARIOS + MOVING_SCENARIOS,
        default=DEFAULT_SCENARIO,
        help=f"scene to simulate (default: {DEFAULT_SCENARIO})",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"output folder (default: {DEFAULT_OUT_PARENT}/demo-SCENARIO, e.g. "
        f"{default_out(DEFAULT_SCENARIO)})",
    )
    p.add_argument(
        "--force", action="store_true",
        help="write into a folder that holds other files too (they are left alone; evgrid "
        "replaces only its own earlier outputs)",
    )
    p.add_argument(
        "--steps", type=int, default=None, help="number of steps (default: the scenario's, 40)"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="random seed of the scene and the sensor noise (default: 0)",
    )
    p.add_argument(
        "--mode",
        choices=("map", "scan"),
        default="map",
        help="sensor grids as persistent per-sensor maps like gmapping (default), "
        "or as the current scan only",
    )
    p.set_defaults(func=run)


def default_out(scenario: str) -> Path:
    """The default output folder of a scenario: ``evgrid-out/demo-<scenario>``."""
    return DEFAULT_OUT_PARENT / f"demo-{scenario}"


def _format(value: float | None) -> str:
    return (
        "   -  "
        if value is None or (isinstance(value, float) and math.isnan(value))
        else f"{value:6.3f}"
    )


def metrics_table(metrics: dict) -> str:
    """The methods x metrics table printed at the end of a demo."""
    header = (
        f"{'method':<20}  {'recently occupied':^22}  {'recently free':^22}  {'objects F1':^15}\n"
        f"{'':<20}  {'prec':>6} {'recall':>7} {'F1':>6}   {'prec':>6} {'recall':>7} {'F1':>6}"
        f"   {'occ':>6} {'free':>6}"
    )
    lines = [header]
    for name, m in metrics["methods"].items():
        ro, rf, ob = m["recently_occupied"], m["recently_free"], m["objects"]
        lines.append(
            f"{name:<20}  {_format(ro['precision'])} {_format(ro['recall']):>7} {_format(ro['f1'])}"
            f"   {_format(rf['precision'])} {_format(rf['recall']):>7} {_format(rf['f1'])}"
            f"   {_format(ob['recently_occupied']['f1'])} {_format(ob['recently_free']['f1'])}"
        )
    return "\n".join(lines)


def class_table(metrics: dict) -> str:
    """The methods x classes table printed for a frame with obstacle classes ("" without)."""
    rows = [(name, m["per_class"]) for name, m in metrics["methods"].items() if "per_class" in m]
    if not rows:
        return ""
    lines = [
        f"{'per class':<20}  {'recently':<9} {'prec':>6} {'recall':>7} {'F1':>6}"
        f"  {'tp':>5} {'fp':>5} {'fn':>5}"
    ]
    for name, classes in rows:
        for i, (element, v) in enumerate(classes.items()):
            lines.append(
                f"{name if i == 0 else '':<20}  {element:<9} {_format(v['precision'])}"
                f" {_format(v['recall']):>7} {_format(v['f1'])}  {v['tp']:>5} {v['fp']:>5}"
                f" {v['fn']:>5}"
            )
    return "\n".join(lines)


def run_demo(
    scenario_name: str, out: Path, *, steps: int | None, seed: int, mode: GridMode, stream=None,
    force: bool = False,
) -> dict:
    """Run one demo into ``out``; returns the metrics dict (as written to ``metrics.json``)."""
    from evgrid import viz
    from evgrid.errors import ParameterError
    from evgrid.evaluation import evaluate
    from evgrid.io.files import atomic_write
    from evgrid.io.outputs import OutputFolder
    from evgrid.sim import MOVING_SCENARIOS, scenario

    if steps is not None and steps < 1:
        raise ParameterError(f"--steps must be >= 1, got {steps}")
    if seed < 0:
        raise ParameterError(f"--seed must be a non-negative integer, got {seed}")
    stream = sys.stderr if stream is None else stream
    if scenario_name in MOVING_SCENARIOS:  # a moving robot: raw scans and odometry, scored apart
        from evgrid.cli.demo_moving import run_moving_demo

        return run_moving_demo(out, steps=steps, seed=seed, stream=stream, force=force)
    folder = OutputFolder(out, OUTPUTS, force=force, command="evgrid demo")
    folder.check()  # refuse an occupied folder before simulating anything
    sc = scenario(scenario_name, seed=seed)
    with folder:
        tmp = folder.staging
        assert tmp is not None  # entering the folder opened it
        (tmp / "frames").mkdir()
        view = viz.view_of(sc)
        classes = sc.frame is not None
        palette = viz.class_palette(sc.frame) if sc.frame is not None else viz.Palette()
        legend = palette.legend(truth=True, sensor_grids=classes)
        if classes:
            titles = [
                [
                    *(
                        f"{sensor.name} labels" if c is not None else f"{sensor.name} (occupied)"
                        for sensor, c in zip(sc.sensors, sc.classifiers)
                    ),
                    "conflict_pair (paper)",
                    "conflict_pair_coarse",
                    "ground truth",
                ]
            ]
        else:
            titles = [["laser grid", "camera grid", "result (conflict_pair)", "ground truth"]]
        results_at = len(sc.sensors)
        renderer = viz.FrameRenderer(
            titles,
            view,
            legend=legend,
            label_panels=tuple(range(results_at, len(titles[0]))),
        )
        gif_frames: list[np.ndarray] = []
        n_steps = sc.steps if steps is None else steps
        named = {v: k for k, v in sc.key_steps.items()}

        def on_step(record) -> None:
            k = record.sim.index
            res = record.result
            if classes:
                coarse = record.detections["conflict_pair_coarse"]
                panels = [
                    viz.occupancy_rgb(g, palette) if lab is None else viz.labels_rgb(lab, palette)
                    for g, lab in zip(record.sim.grids, record.sim.labels)
                ]
                panels += [
                    viz.state_rgb(res.state, res.dynamic, palette),
                    viz.state_rgb(coarse.state, coarse.element >= 0, palette),
                    viz.truth_rgb(record.sim.truth, palette),
                ]
            else:
                panels = [
                    viz.occupancy_rgb(record.sim.grids[0]),
                    viz.occupancy_rgb(record.sim.grids[1]),
                    viz.state_rgb(res.state, res.dynamic, palette),
                    viz.truth_rgb(record.sim.truth),
                ]
            label = f" ({named[k]})" if k in named else ""
            title = (
                f"{sc.name}: step {k}/{n_steps - 1}{label}, t = {record.sim.time:.1f} s, "
                f"{mode} mode"
            )
            pixels = renderer.render(panels, title=title)
            viz.save_image(tmp / "frames" / f"frame_{k:03d}.png", pixels)
            gif_frames.append(pixels)

        def bar(iterable, total):
            return progress(iterable, total=total, desc=f"demo {sc.name}", stream=stream)

        try:
            ev = evaluate(sc, steps=steps, seed=seed, mode=mode, on_step=on_step, progress=bar)
            legend_colours = renderer.legend_colours()
        finally:
            renderer.close()
        viz.save_gif(tmp / "run.gif", gif_frames, fps=1.0 / sc.dt, colours=legend_colours)
        viz.plot_conflict_pairs(
            tmp / "conflict_pairs.png",
            ev.cell_traces,
            ev.evolution_samples,
            ev.thresholds,
            dt=sc.dt,
            key_steps=sc.key_steps,
            title=f"{sc.name}: conflict pairs and their evolution",
        )
        metrics = ev.as_dict()
        metrics["description"] = sc.description
        atomic_write(tmp / "metrics.json", (json.dumps(metrics, indent=2) + "\n").encode())
    return metrics


def run(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = default_out(args.scenario)
    metrics = run_demo(args.scenario, args.out, steps=args.steps, seed=args.seed, mode=args.mode,
                       force=args.force)
    if "configs" in metrics:  # the moving robot
        print(f"scenario {metrics['scenario']}, {metrics['steps']} scans, seed {metrics['seed']}")
        print(metrics["table"])
        print(f"wrote {args.out}/summary.png, {args.out}/run.gif, {args.out}/metrics.json")
        return 0
    print(
        f"scenario {metrics['scenario']} ({metrics['mode']} mode), {metrics['steps']} steps, "
        f"seed {metrics['seed']}; scored: {metrics['n_scored_cells']} cells in both sensors' view"
    )
    print(metrics_table(metrics))
    per_class = class_table(metrics)
    if per_class:
        print(per_class)
    print(
        f"wrote {args.out}/frames/*.png, {args.out}/run.gif, {args.out}/conflict_pairs.png, "
        f"{args.out}/metrics.json"
    )
    return 0
