"""Make the README's pictures from the simulator: ``python docs/make_images.py``.

Writes into ``docs/images/``:

* ``paper_fig2.png``: the paper's Fig. 2 reproduced, zoomed on cells 1-4 at steps t and t+1
  (laser grid, camera grid, the conflict-pair result, the ground truth);
* ``crossing.png``: one frame of ``evgrid demo --scenario crossing``;
* ``conflict_pairs_paper.png``: the conflict pairs of cells 1-4 and the evolution of every
  scored event in the paper scenario;
* ``classes.png``: two frames of ``evgrid demo --scenario classes`` (laser grid, camera labels,
  the paper's agreement, the coarse one, the ground truth): all three classes moving, and a step
  where the camera calls the standing visitor a robot.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from evgrid import sim, viz
from evgrid.evaluation import evaluate

OUT = Path(__file__).resolve().parent / "images"
TITLES = ("laser grid", "camera grid", "result (conflict_pair)", "ground truth")


def panels(record):
    res = record.result
    return [
        viz.occupancy_rgb(record.sim.grids[0]),
        viz.occupancy_rgb(record.sim.grids[1]),
        viz.state_rgb(res.state, res.dynamic),
        viz.truth_rgb(record.sim.truth),
    ]


def fig2() -> None:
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
    viz.save_panels(
        OUT / "paper_fig2.png",
        [keep["t"], keep["t+1"]],
        [[f"t: {t}" for t in TITLES], [f"t+1: {t}" for t in TITLES]],
        view,
        title="The paper's Fig. 2, simulated: person (cell 1) and panel (cells 2-4)",
        legend=viz.Palette().legend(),
        label_panels=(2, 3),
        panel_inches=2.6,
    )
    viz.plot_conflict_pairs(
        OUT / "conflict_pairs_paper.png",
        ev.cell_traces,
        ev.evolution_samples,
        ev.thresholds,
        dt=sc.dt,
        key_steps=sc.key_steps,
        title="paper scenario: conflict pairs of cells 1-4 (map mode)",
    )


def crossing(step: int = 14) -> None:
    sc = sim.scenario("crossing")
    keep = {}

    def on_step(record):
        if record.sim.index == step:
            keep["frame"] = panels(record)

    evaluate(sc, steps=step + 1, on_step=on_step)
    viz.save_panels(
        OUT / "crossing.png",
        [keep["frame"]],
        [list(TITLES)],
        viz.view_of(sc),
        title=f"crossing: step {step}, t = {step * sc.dt:.1f} s "
        "(dotted: the scored common field of view)",
        legend=viz.Palette().legend(),
        label_panels=(2, 3),
    )


def class_panels(record, palette):
    res = record.result
    coarse = record.detections["conflict_pair_coarse"]
    out = [
        viz.occupancy_rgb(g) if lab is None else viz.labels_rgb(lab, palette)
        for g, lab in zip(record.sim.grids, record.sim.labels)
    ]
    return out + [
        viz.state_rgb(res.state, res.dynamic, palette),
        viz.state_rgb(coarse.state, coarse.element >= 0, palette),
        viz.truth_rgb(record.sim.truth, palette),
    ]


def classes(steps=(14, 33)) -> None:
    sc = sim.scenario("classes")
    palette = viz.class_palette(sc.frame)
    keep = {}

    def on_step(record):
        if record.sim.index in steps:
            keep[record.sim.index] = class_panels(record, palette)

    evaluate(sc, steps=max(steps) + 1, on_step=on_step)
    names = ("laser (occupied)", "camera labels", "conflict_pair", "conflict_pair_coarse", "truth")
    notes = {14: "all classes moving", 33: "camera calls the visitor a robot"}
    viz.save_panels(
        OUT / "classes.png",
        [keep[k] for k in steps],
        [[f"{k}: {n}" for n in names] for k in steps],
        viz.view_of(sc),
        title="classes: steps " + "; ".join(f"{k} ({notes.get(k, '')})" for k in steps),
        legend=palette.legend(),
        label_panels=(2, 3, 4),
        panel_inches=2.8,
    )


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    fig2()
    crossing()
    classes()
    print(f"wrote {OUT}/paper_fig2.png, crossing.png, conflict_pairs_paper.png, classes.png")
