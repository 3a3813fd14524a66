"""Score every method on every simulated scenario: ``python docs/evaluate_scenarios.py``.

Writes ``docs/EVALUATION.md``: cell-level F1 of recently occupied / recently free per scenario
and sensor-grid mode (40 steps, seed 0), the table the README quotes. Each row is what
``evgrid demo --scenario S --mode M`` prints, without the pictures.

Then the moving robot (``evgrid demo --scenario moving``): one lap of the corridor loop (seed 0),
every configuration of :data:`evgrid.sim.moving_eval.CONFIGS` run through the pipeline on the same
simulated scans and odometry and scored on people found and objects on static structure; then
the same lap with the laser's beams without a return (never-return sectors, dropouts) taken away
one failing at a time, which shows where the flags on standing people and structure come from.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

from evgrid import sim
from evgrid.baselines import METHODS
from evgrid.evaluation import evaluate
from evgrid.sim import moving_eval

OUT = Path(__file__).resolve().parent / "EVALUATION.md"
SCENARIOS = ("paper", "crossing", "door", "random")
MODES = ("map", "scan")


def _f1(scores, kind: str) -> str:
    value = scores[kind]["f1"]
    return "–" if value is None else f"{value:.3f}"


def main() -> int:
    start = time.perf_counter()
    rows = []
    for name in SCENARIOS:
        for mode in MODES:
            ev = evaluate(sim.scenario(name), steps=40, seed=0, mode=mode).as_dict()
            methods = ev["methods"]
            cells = [f"{_f1(methods[m], 'recently_occupied')} / {_f1(methods[m], 'recently_free')}"
                     for m in METHODS]
            events = methods["conflict_pair"]["recently_occupied"]
            n_entered = events["tp"] + events["fn"]
            rows.append(f"| {name} | {mode} | {n_entered} | " + " | ".join(cells) + " |")
            print(rows[-1], file=sys.stderr)
    static_seconds = time.perf_counter() - start
    moving = _moving()
    header = ("| scenario | mode | entered cells | " + " | ".join(METHODS) + " |\n"
              + "|---|---|---|" + "---|" * len(METHODS))
    text = (
        "# Evaluation on the simulated scenarios\n\n"
        "Produced by `python docs/evaluate_scenarios.py` "
        f"({time.perf_counter() - start:.0f} s in all). Cell-level F1 of *recently occupied* / "
        "*recently free* against the ground truth's \"entered\" / \"left\" masks, summed over 40 "
        "steps (seed 0), on the cells in both sensors' field of view. `map`: gmapping-like "
        "persistent sensor grids (the paper's setup); `scan`: each step's scan alone. "
        "\"entered cells\" counts the ground-truth events scored.\n\n"
        + header + "\n" + "\n".join(rows) + "\n"
        + f"\nThe static scenarios took {static_seconds:.0f} s.\n\n" + moving
    )
    tmp = OUT.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, OUT)
    print(f"wrote {OUT}", file=sys.stderr)
    return 0


def _moving() -> str:
    start = time.perf_counter()
    run = sim.simulate_moving(sim.moving_scenario(seed=0), seed=0)
    simulated = time.perf_counter() - start
    scores = moving_eval.run_configs(run)
    n_walking = scores[0].people.walking
    table = moving_eval.format_table(scores)
    print(table, file=sys.stderr)
    causes = _causes()
    return (
        "## The moving robot\n\n"
        f"`evgrid.sim.moving_scenario(seed=0)`: one lap of the corridor loop, {len(run.scans)} "
        f"scans in {run.scenario.duration:.1f} s (simulated in {simulated:.0f} s; the "
        f"configurations ran in {time.perf_counter() - start - simulated:.0f} s). Every "
        "configuration gets the same raw scans and odometry through `evgrid.pipeline.Pipeline`. "
        "People: recently occupied objects' centroids against the people that at least 3 beams "
        f"hit, in the laser frame, within 0.75 m (`evgrid.scoring.score_detections`; "
        f"{n_walking} walking-person sightings); \"near standing\": detections near a standing "
        "person only, which must not be there. Static structure: objects with a cell within one "
        "cell (0.05 m) of a wall or piece of furniture, at their true place.\n\n"
        + table + "\n\n" + causes
    )


#: The laser's no-return beams, taken away one failing at a time (same seeds, same world).
LASERS = (
    ("as simulated", {}),
    ("no never-return sectors", {"never_return": ()}),
    ("no dropouts (long range, grazing)", {"dropout_at_max": 0.0, "grazing_dropout": 0.0}),
    ("neither", {"never_return": (), "dropout_at_max": 0.0, "grazing_dropout": 0.0}),
)
#: The configurations scored on each laser.
CAUSE_CONFIGS = ("defaults, no silent turn", "defaults, true poses")


def _causes() -> str:
    """Where the flags on standing people and structure come from: the same lap with a laser
    whose beams without a return are taken away one failing at a time."""
    start = time.perf_counter()
    lines = [
        "### Where the flags come from: the laser's beams without a return", "",
        "The same lap (seed 0) with the laser's failings taken away one at a time: a beam in a "
        "never-return sector, or one that dropped out, passes through a person or a wall "
        "unseen and, read as free space, frees the cells the next scan hits.", "",
        "| laser | configuration | walking found (recall) | false per scan | near standing "
        "| on static structure per step (occupied / free) |",
        "|---|---|---|---|---|---|",
    ]
    configs = [moving_eval.config(name) for name in CAUSE_CONFIGS]
    for label, changes in LASERS:
        scenario = sim.moving_scenario(seed=0)
        scenario = dataclasses.replace(scenario,
                                       laser=dataclasses.replace(scenario.laser, **changes))
        run = sim.simulate_moving(scenario, seed=0)
        for score in moving_eval.run_configs(run, configs):
            p = score.people
            lines.append(f"| {label} | {score.config} | {p.found} ({p.recall:.2f}) | "
                         f"{p.false_per_scan:.2f} | {p.near_standing} | "
                         f"{score.static_per_step:.2f} / {score.static_free_per_step:.2f} |")
            print(lines[-1], file=sys.stderr)
    lines += ["", f"({time.perf_counter() - start:.0f} s.)"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
