"""Make the README's pictures: ``python docs/make_images.py`` (about 85 s here).

Writes into ``docs/images/`` (sizes in pixels, width x height):

* ``paper_fig2.png`` (1040 x 703): the paper's Fig. 2 reproduced, zoomed on cells 1-4 at steps t
  and t+1 (laser grid, camera grid, the conflict-pair result, the ground truth);
* ``crossing.png`` (1280 x 468): one frame of ``evgrid demo --scenario crossing``;
* ``conflict_pairs_paper.png`` (1200 x 550): the conflict pairs of cells 1-4 and the evolution of
  every scored event in the paper scenario;
* ``classes.png`` (1400 x 743): two frames of ``evgrid demo --scenario classes`` (laser grid,
  camera labels, the paper's agreement, the coarse one, the ground truth): all three classes
  moving, and a step where the camera calls the standing visitor a robot;
* ``run_stationary.png`` (1280 x 520): ``summary.png`` of ``evgrid run`` on the whole stationary
  recording (``../shared/data``);
* ``run_frame.png`` (720 x 780): frame 20 of that run's ``run.gif``.

The simulated figures' legends are checked against the colours they drew
(``FigureRecord.gaps``): a colour without a legend entry stops this script. ``tests/test_look.py``
checks every picture the README shows, the run pictures included.
"""

from __future__ import annotations

import dataclasses
import io
import tempfile
from pathlib import Path

from evgrid import sim, viz
from evgrid.evaluation import evaluate

OUT = Path(__file__).resolve().parent / "images"
DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
STATIONARY = DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TITLES = ("laser grid", "camera grid", "result (conflict_pair)", "ground truth")


def panels(record):
    res = record.result
    return [
        viz.occupancy_rgb(record.sim.grids[0]),
        viz.occupancy_rgb(record.sim.grids[1]),
        viz.state_rgb(res.state, res.dynamic),
        viz.truth_rgb(record.sim.truth),
    ]


def checked(name: str, record: viz.FigureRecord) -> None:
    """Stop if a colour of the picture has no legend entry."""
    gaps = record.gaps()
    if gaps or record.unexplained:
        raise SystemExit(f"{name}: colours {gaps} not in the legend, {record.unexplained} "
                         "without a colour bar")


def fig2(out: Path = OUT) -> None:
    sc = sim.scenario("paper")
    keep = {}
    wanted = {v: k for k, v in sc.key_steps.items()}

    def on_step(record):
        if record.sim.index in wanted:
            keep[wanted[record.sim.index]] = panels(record)

    ev = evaluate(sc, steps=sc.key_steps["t+1"] + 1, on_step=on_step)
    view = viz.view_of(sc)
    x, y = (float(v) for v in sc.geometry.cell_to_world(*sc.key_cells["2"]))
    view = dataclasses.replace(view, window=(x - 0.9, x + 0.9, y - 0.9, y + 0.9), robot=None)
    record = viz.save_panels(
        out / "paper_fig2.png",
        [keep["t"], keep["t+1"]],
        [[f"t: {t}" for t in TITLES], [f"t+1: {t}" for t in TITLES]],
        view,
        title="The paper's Fig. 2, simulated: person (cell 1), panel (cells 2-3); "
        "at t+1 she lowers it onto cell 4",
        legend=viz.Palette().legend(truth=True),
        label_panels=(2, 3),
        panel_inches=2.6,
    )
    checked("paper_fig2.png", record)
    viz.plot_conflict_pairs(
        out / "conflict_pairs_paper.png",
        ev.cell_traces,
        ev.evolution_samples,
        ev.thresholds,
        dt=sc.dt,
        key_steps=sc.key_steps,
        title="paper scenario: conflict pairs of cells 1-4 (map mode)",
    )


def crossing(out: Path = OUT, step: int = 14) -> None:
    sc = sim.scenario("crossing")
    keep = {}

    def on_step(record):
        if record.sim.index == step:
            keep["frame"] = panels(record)

    evaluate(sc, steps=step + 1, on_step=on_step)
    record = viz.save_panels(
        out / "crossing.png",
        [keep["frame"]],
        [list(TITLES)],
        viz.view_of(sc),
        title=f"crossing: step {step}, t = {step * sc.dt:.1f} s "
        "(dotted: the scored common field of view)",
        legend=viz.Palette().legend(truth=True),
        label_panels=(2, 3),
    )
    checked("crossing.png", record)


def class_panels(record, palette):
    res = record.result
    coarse = record.detections["conflict_pair_coarse"]
    out = [
        viz.occupancy_rgb(g, palette) if lab is None else viz.labels_rgb(lab, palette)
        for g, lab in zip(record.sim.grids, record.sim.labels)
    ]
    return out + [
        viz.state_rgb(res.state, res.dynamic, palette),
        viz.state_rgb(coarse.state, coarse.element >= 0, palette),
        viz.truth_rgb(record.sim.truth, palette),
    ]


def classes(out: Path = OUT, steps=(14, 33)) -> None:
    sc = sim.scenario("classes")
    palette = viz.class_palette(sc.frame)
    keep = {}

    def on_step(record):
        if record.sim.index in steps:
            keep[record.sim.index] = class_panels(record, palette)

    evaluate(sc, steps=max(steps) + 1, on_step=on_step)
    names = ("laser (occupied)", "camera labels", "conflict_pair", "conflict_pair_coarse", "truth")
    notes = {14: "all classes moving", 33: "camera calls the visitor a robot"}
    record = viz.save_panels(
        out / "classes.png",
        [keep[k] for k in steps],
        [[f"{k}: {n}" for n in names] for k in steps],
        viz.view_of(sc),
        title="classes: steps " + "; ".join(f"{k} ({notes.get(k, '')})" for k in steps),
        legend=palette.legend(truth=True, sensor_grids=True),
        label_panels=(2, 3, 4),
        panel_inches=2.8,
    )
    checked("classes.png", record)


def run_pictures(out: Path = OUT, *, frame: int = 20, max_steps: int | None = None) -> None:
    """``evgrid run`` on the stationary recording: its summary and one frame of its run.gif."""
    from PIL import Image

    from evgrid.cli import main
    from evgrid.io.files import atomic_write

    limit = [] if max_steps is None else ["--max-steps", str(max_steps)]
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "stationary"
        if main(["run", str(STATIONARY), "--sensor", "/scan", "--out", str(run), *limit]):
            raise SystemExit("evgrid run failed on the stationary recording")
        atomic_write(out / "run_stationary.png", (run / "summary.png").read_bytes())
        with Image.open(run / "run.gif") as gif:
            gif.seek(min(frame, gif.n_frames - 1))
            buf = io.BytesIO()
            gif.convert("RGB").save(buf, format="PNG")
        atomic_write(out / "run_frame.png", buf.getvalue())


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    fig2()
    crossing()
    classes()
    run_pictures()
    print(f"wrote {OUT}/paper_fig2.png, crossing.png, conflict_pairs_paper.png, classes.png, "
          "run_stationary.png, run_frame.png")
