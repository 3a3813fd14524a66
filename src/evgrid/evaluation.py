"""Score the methods of :mod:`evgrid.baselines` on a simulated scenario against its ground truth.

:func:`evaluate` steps a :class:`~evgrid.sim.Scenario`, runs every method on the same sensor
grids, and sums cell-level and object-level counts (:mod:`evgrid.metrics`) over the run, on the
sensors' common field of view. It also keeps the small traces the pictures need: the conflict
pairs of the scenario's named cells and the evolution of the scored cells' events.

A scenario with a frame of several obstacle classes (``classes``) runs the detectors on that
frame, with the inputs :func:`evgrid.sim.sensor_inputs` makes (the laser's union, the camera's
classes), and is scored per class too (:func:`evgrid.metrics.class_counts`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from evgrid.baselines import Detection, MethodRunner, methods_for
from evgrid.belief import BINARY
from evgrid.detector import DetectorParams, StepResult
from evgrid.metrics import Scores, cell_counts, class_counts, object_counts
from evgrid.sim import GridMode, Scenario, SimStep, sensor_inputs, simulate

__all__ = ["Evaluation", "MethodScores", "StepRecord", "evaluate"]

KINDS = ("recently_occupied", "recently_free")


@dataclass
class MethodScores:
    """Counts of one method, summed over a run: cells and objects, for both kinds.

    ``classes`` holds the per-element cell counts of a frame with several obstacle classes
    (empty for the binary frame), obstacle classes first and "free" last.
    """

    cells: dict[str, Scores] = field(default_factory=lambda: {k: Scores() for k in KINDS})
    objects: dict[str, Scores] = field(default_factory=lambda: {k: Scores() for k in KINDS})
    classes: dict[str, Scores] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """``{"recently_occupied": {...}, "recently_free": {...}, "objects": {kind: {...}}}``.

        With per-class counts also ``"per_class": {"human": {...}, ..., "free": {...}}``.
        """
        out: dict = {k: self.cells[k].as_dict() for k in KINDS}
        out["objects"] = {k: self.objects[k].as_dict() for k in KINDS}
        if self.classes:
            out["per_class"] = {k: v.as_dict() for k, v in self.classes.items()}
        return out


@dataclass(frozen=True, eq=False)
class StepRecord:
    """What :func:`evaluate` hands its ``on_step`` callback for one step."""

    sim: SimStep
    detections: dict[str, Detection]
    result: StepResult  # the conflict-pair detector's step


@dataclass
class Evaluation:
    """The outcome of :func:`evaluate`.

    Attributes
    ----------
    scenario : Scenario
    steps, seed : int
    mode : {"map", "scan"}
    scored : (H, W) ndarray of bool
        The cells scored (the sensors' common field of view).
    scores : dict of str to MethodScores
    cell_traces : dict of str to (T, 3, 2) ndarray
        For each named cell of the scenario: perception pair, temporal pair and evolution per step
        (conflict-pair detector).
    evolution_samples : dict of str to (M, 2) ndarray
        Evolution pairs of scored cells whose state was decided, grouped by ground truth:
        ``"entered"``, ``"left"`` and ``"other"`` (at most 100 random cells a step).
    thresholds : Thresholds of the conflict-pair detector.
    """

    scenario: Scenario
    steps: int
    seed: int
    mode: GridMode
    scored: np.ndarray
    scores: dict[str, MethodScores]
    cell_traces: dict[str, np.ndarray]
    evolution_samples: dict[str, np.ndarray]
    thresholds: object

    def as_dict(self) -> dict:
        """The ``metrics.json`` contract: scenario, steps, seed and per-method scores.

        A scenario with a frame adds ``"frame"`` (the element names) and ``"classifiers"`` (each
        classifying sensor's classes and confusion matrix, rows the true class).
        """
        out = {
            "scenario": self.scenario.name,
            "steps": self.steps,
            "seed": self.seed,
            "mode": self.mode,
            "scored_cells": "common field of view of all sensors",
            "n_scored_cells": int(self.scored.sum()),
        }
        sc = self.scenario
        if sc.frame is not None:
            out["frame"] = list(sc.frame.elements)
            out["classifiers"] = {
                sensor.name: {
                    "classes": list(c.classes),
                    "confusion": np.round(c.confusion, 6).tolist(),
                }
                for sensor, c in zip(sc.sensors, sc.classifiers)
                if c is not None
            }
        out["methods"] = {name: s.as_dict() for name, s in self.scores.items()}
        return out


def evaluate(
    scenario: Scenario,
    *,
    steps: int | None = None,
    seed: int = 0,
    mode: GridMode = "map",
    methods: Sequence[str] | None = None,
    params: DetectorParams | None = None,
    object_radius: float = 0.5,
    on_step: Callable[[StepRecord], None] | None = None,
    progress: Callable[[Iterable, int], Iterable] | None = None,
) -> Evaluation:
    """Run every method on a scenario and score it.

    Parameters
    ----------
    scenario : Scenario
    steps : int, optional
        Default ``scenario.steps``.
    seed : int
        The sensors' noise seed (:func:`evgrid.sim.simulate`).
    mode : {"map", "scan"}
    methods : sequence of str, optional
        Method names (default :func:`evgrid.baselines.methods_for` the scenario's frame);
        ``"conflict_pair"`` is always run (the traces come from it).
    params : DetectorParams, optional
        Base parameters; one alpha per sensor of the scenario. Default: the paper's.
    object_radius : float
        Matching radius of the object-level scores, metres.
    on_step : callable, optional
        Called with a :class:`StepRecord` after each step (the demo renders frames there).
    progress : callable, optional
        ``progress(iterable, total)`` wrapping the step loop (a progress bar).

    Returns
    -------
    Evaluation
    """
    n_steps = scenario.steps if steps is None else int(steps)
    frame = BINARY if scenario.frame is None else scenario.frame
    if methods is None:
        methods = methods_for(frame)
    names = tuple(dict.fromkeys(("conflict_pair", *methods)))
    if params is None:
        params = DetectorParams(alpha_sensors=(0.05,) * len(scenario.sensors))
    runner = MethodRunner(names, params=params, frame=frame)
    per_class = frame.n > 2
    free = frame.index("free") if "free" in frame.elements else 0
    # obstacle classes first, "free" last, as the metrics report them
    class_order = [e for k, e in enumerate(frame.elements) if k != free] + [frame.elements[free]]
    scored = scenario.scored_cells()
    scores = {name: MethodScores() for name in names}
    if per_class:
        for s in scores.values():
            s.classes = {e: Scores() for e in class_order}
    traces: dict[str, list[np.ndarray]] = {c: [] for c in scenario.key_cells}
    samples: dict[str, list[np.ndarray]] = {"entered": [], "left": [], "other": []}
    rng = np.random.default_rng(0)
    iterator: Iterable[SimStep] = simulate(scenario, steps=n_steps, seed=seed, mode=mode)
    if progress is not None:
        iterator = progress(iterator, n_steps)
    for sim_step in iterator:
        detections = runner.step(sensor_inputs(scenario, sim_step, params.alpha_sensors))
        truth = sim_step.truth
        entered_labels, left_labels = truth.entered_labels, truth.left_labels
        became = truth.event_elements(frame.elements) if per_class else None
        for name, det in detections.items():
            s = scores[name]
            for kind, flags, events, labels in (
                ("recently_occupied", det.recently_occupied, truth.entered, entered_labels),
                ("recently_free", det.recently_free, truth.left, left_labels),
            ):
                s.cells[kind] = s.cells[kind] + cell_counts(flags, events, scored)
                s.objects[kind] = s.objects[kind] + object_counts(
                    flags, labels, geometry=scenario.geometry, radius=object_radius,
                    scored=scored,
                )
            if per_class:
                counts = class_counts(det.element, became, frame.elements, scored)
                for e in class_order:
                    s.classes[e] = s.classes[e] + counts[e]
        result = runner.last_results["conflict_pair"]
        if traces:
            stack = np.stack(
                (result.perception_pair, result.temporal_pair, result.evolution), axis=-2
            )
            for cell_name, (r, c) in scenario.key_cells.items():
                traces[cell_name].append(stack[r, c])
        decided = scored & (result.state >= 0)
        evolution = result.evolution
        for group, mask in (
            ("entered", decided & truth.entered),
            ("left", decided & truth.left),
            ("other", decided & ~truth.entered & ~truth.left),
        ):
            values = evolution[mask]
            if group == "other" and len(values) > 100:
                values = values[rng.choice(len(values), 100, replace=False)]
            samples[group].append(values)
        if on_step is not None:
            on_step(StepRecord(sim_step, detections, result))
    return Evaluation(
        scenario=scenario,
        steps=n_steps,
        seed=int(seed),
        mode=mode,
        scored=scored,
        scores={name: scores[name] for name in names},
        cell_traces={c: np.array(v) for c, v in traces.items()},
        evolution_samples={
            g: np.concatenate(v) if v else np.zeros((0, 2)) for g, v in samples.items()
        },
        thresholds=runner.detector("conflict_pair").thresholds,
    )
