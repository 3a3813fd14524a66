"""Score every method on every simulated scenario: ``python docs/evaluate_scenarios.py``.

Writes ``docs/EVALUATION.md``: cell-level F1 of recently occupied / recently free per scenario
and sensor-grid mode (40 steps, seed 0), the table the README quotes. Each row is what
``evgrid demo --scenario S --mode M`` prints, without the pictures.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from evgrid import sim
from evgrid.baselines import METHODS
from evgrid.evaluation import evaluate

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
    header = ("| scenario | mode | entered cells | " + " | ".join(METHODS) + " |\n"
              + "|---|---|---|" + "---|" * len(METHODS))
    text = (
        "# Evaluation on the simulated scenarios\n\n"
        "Produced by `python docs/evaluate_scenarios.py` "
        f"({time.perf_counter() - start:.0f} s). Cell-level F1 of *recently occupied* / "
        "*recently free* against the ground truth's \"entered\" / \"left\" masks, summed over 40 "
        "steps (seed 0), on the cells in both sensors' field of view. `map`: gmapping-like "
        "persistent sensor grids (the paper's setup); `scan`: each step's scan alone. "
        "\"entered cells\" counts the ground-truth events scored.\n\n"
        + header + "\n" + "\n".join(rows) + "\n"
    )
    tmp = OUT.with_suffix(".md.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, OUT)
    print(f"wrote {OUT}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
