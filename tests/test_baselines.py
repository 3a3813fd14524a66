"""The baselines against the paper's method, on hand-worked cells and on a scenario."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import evgrid
from evgrid import baselines, metrics, sim
from evgrid.errors import ParameterError
from evgrid.evaluation import evaluate

U, F, OC = -1, 0, 100
FREE, OCC = 0, 1


def run(methods, *steps):
    """Run methods over steps of (laser, camera) single-cell values; return the last detections."""
    runner = baselines.MethodRunner(methods)
    for laser, camera in steps:
        out = runner.step([np.array([[laser]], np.int8), np.array([[camera]], np.int8)])
    return {
        name: (int(d.state[0, 0]), bool(d.recently_occupied[0, 0]), bool(d.recently_free[0, 0]))
        for name, d in out.items()
    }


def test_table1_case_i_passes_the_empty_set_test_only():
    # Table I, case I: sensor 1 m(O) = 0.95, sensor 2 vacuous, prediction m(F) = 0.8 (previous
    # state free). Evol = (-0.76, -0.4): m(empty) alone says dynamic, the pair does not.
    out = run(baselines.METHODS, (F, F), (OC, U))
    assert out["conflict_pair"] == (-1, False, False)
    assert out["empty_set_only"] == (OCC, True, False)
    assert out["two_conditions"] == (-1, False, False)
    assert out["liu"] == (-1, False, False)
    assert out["derived_thresholds"] == (-1, False, False)


def test_table1_case_ii_is_dynamic_for_every_method():
    out = run(baselines.METHODS, (F, F), (OC, OC))
    assert all(v == (OCC, True, False) for v in out.values()), out


def test_recently_free_direction():
    out = run(baselines.METHODS, (OC, OC), (F, F))
    assert all(v == (FREE, False, True) for v in out.values()), out


def test_liu_keeps_an_unobserved_cell_the_paper_forgets():
    # Prediction m(O) = 0.8 against a vacuous perception: (m_temp, DifBetP) = (0, 0.4). The paper's
    # "< epsilon = (0.25, 0.25)" fails (0.4), so the fusion is dropped and the cell becomes
    # unknown; Liu's reading needs both components above epsilon, so the fusion is kept.
    out = run(["conflict_pair", "liu", "derived_thresholds"], (OC, OC), (U, U))
    assert out["conflict_pair"][0] == -1
    assert out["liu"][0] == OCC
    assert out["derived_thresholds"][0] == OCC  # derived epsilon_2 = 0.5 > 0.4
    # ... so when the cell is seen free again, only the methods that remembered flag it
    out = run(["conflict_pair", "liu"], (OC, OC), (U, U), (F, F))
    assert out["conflict_pair"] == (FREE, False, False)
    assert out["liu"] == (FREE, False, True)


def test_two_conditions_equal_the_delta_test_on_all_27_categorical_cases():
    """Section IV-D's claim for the binary frame, under READING.md's literal step 3."""
    values = (U, F, OC)
    extra = []
    for prev, laser, camera in itertools.product(values, repeat=3):
        history = [] if prev == U else [(prev, prev)]
        out = run(["conflict_pair", "two_conditions", "empty_set_only"], *history, (laser, camera))
        assert out["two_conditions"] == out["conflict_pair"], (prev, laser, camera)
        paper, moras = out["conflict_pair"], out["empty_set_only"]
        if paper[1] or paper[2]:
            assert moras == paper
        elif moras[1] or moras[2]:
            extra.append((prev, laser, camera))
    # m(empty) alone also flags exactly Table I's case I and its mirrors: one sensor sees the
    # opposite of the previous state, the other sees nothing.
    assert sorted(extra) == sorted([(F, OC, U), (F, U, OC), (OC, F, U), (OC, U, F)])


def test_derived_method_uses_derive_thresholds_and_shares_nothing_it_should_not():
    runner = baselines.MethodRunner()
    assert runner.detector("derived_thresholds").thresholds == evgrid.derive_thresholds(0.2)
    assert runner.detector("conflict_pair").thresholds == evgrid.paper_thresholds(0.2)
    assert runner.detector("liu").params.temporal_conflict == "liu"
    assert runner.detector("empty_set_only") is runner.detector("conflict_pair")
    assert runner.detector("two_conditions") is runner.detector("conflict_pair")
    assert len({id(runner.detector(m)) for m in baselines.METHODS}) == 3
    with pytest.raises(ParameterError, match="unknown method"):
        baselines.MethodRunner(["nope"])


def test_graded_masses_inputs():
    # Mass-array inputs go through the same read-outs: sensor masses are taken as given.
    free = np.zeros((1, 1, 4))
    free[..., 1] = 0.9
    free[..., 3] = 0.1
    occ = np.zeros((1, 1, 4))
    occ[..., 2] = 0.6
    occ[..., 3] = 0.4
    runner = baselines.MethodRunner()
    runner.step([free, free])
    out = runner.step([occ, occ])
    # both sensors m(O) = 0.6 > 0.5, perception m(O) = 0.84, prediction m(F) = 0.8
    assert out["two_conditions"].recently_occupied[0, 0]
    assert out["conflict_pair"].recently_occupied[0, 0]


def test_evaluation_on_the_paper_scenario():
    sc = sim.scenario("paper")
    ev = evaluate(sc, steps=27)
    scores = ev.scores
    assert list(scores) == list(baselines.METHODS)
    # With categorical gmapping-like maps the two conditions and the delta test agree everywhere.
    for kind in ("recently_occupied", "recently_free"):
        assert scores["two_conditions"].cells[kind] == scores["conflict_pair"].cells[kind]
    # The counts are those of a plain detector loop scored by hand.
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams())
    scored = sc.scored_cells()
    total = metrics.Scores()
    for step in sim.simulate(sc, steps=27):
        res = det.step(list(step.grids))
        total = total + metrics.cell_counts(res.recently_occupied, step.truth.entered, scored)
    assert scores["conflict_pair"].cells["recently_occupied"] == total
    assert total.tp >= 20  # the person's cells while walking in, and cell 4 at t+1
    d = ev.as_dict()
    assert d["scenario"] == "paper" and d["steps"] == 27
    assert set(d["methods"]["liu"]) >= {"recently_occupied", "recently_free"}
    trace = ev.cell_traces["4"]
    # cell 4 at t+1: both sensors see the lowered panel, the prediction says free (Table I, II)
    np.testing.assert_allclose(trace[sc.key_steps["t+1"], 2], (-0.798, -0.89875))


def test_scan_mode_costs_the_literal_step3_recall():
    # When the person walks away, the cells she enters lie behind where she stood: unseen by the
    # current scan at the step before, they are unknown under the literal step 3 (the prediction of
    # "free" conflicts with a vacuous perception), so entering them is not "recent".
    sc = sim.scenario("paper")
    ev = evaluate(sc, mode="scan", methods=["conflict_pair", "liu"])
    paper = ev.scores["conflict_pair"].cells["recently_occupied"]
    liu = ev.scores["liu"].cells["recently_occupied"]
    assert liu.recall > paper.recall


def test_methods_for_frames_of_several_classes():
    frame = sim.CLASS_FRAME
    assert baselines.methods_for(evgrid.BINARY) == baselines.METHODS
    assert baselines.methods_for(frame) == baselines.CLASS_METHODS
    assert baselines.CLASS_METHODS[:2] == ("conflict_pair", "conflict_pair_coarse")
    assert "derived_thresholds" not in baselines.CLASS_METHODS  # the n > 2 default already
    runner = baselines.MethodRunner(frame=frame)
    assert [m.name for m in runner.methods] == list(baselines.CLASS_METHODS)
    assert runner.detector("conflict_pair_coarse").params.agreement == "coarse"
    assert runner.detector("conflict_pair").thresholds == evgrid.derive_thresholds(0.2, 4)


def test_laser_union_and_camera_human_per_method():
    """A person enters a free cell: the laser says "occupied" (the union), the camera "human"."""
    frame = sim.CLASS_FRAME
    from evgrid.sensors import labels_to_masses, occupancy_to_masses

    def inputs(occupancy, label):
        return [
            occupancy_to_masses(np.array([[occupancy]], np.int8), 0.05, frame=frame),
            labels_to_masses(np.array([[label]]), 0.05, frame=frame),
        ]

    runner = baselines.MethodRunner(frame=frame)
    runner.step(inputs(F, 0))
    out = runner.step(inputs(OC, 1))
    got = {name: (int(d.state[0, 0]), int(d.element[0, 0])) for name, d in out.items()}
    # the paper's agreement: DifBetP(union, {human}) = 0.633 > eta_2 = 3/8, the cell is unknown;
    # Liu's step 3 does not change that (the perception pair decides it)
    assert got["conflict_pair"] == (-1, -1) and got["liu"] == (-1, -1)
    # measured on {free, obstacle} the sensors agree: recently human
    assert got["conflict_pair_coarse"] == (1, 1)
    # Moras-style: the empty set's evolution and the perception's largest singleton: human
    assert got["empty_set_only"] == (1, 1)
    # the explicit rule needs every sensor above 0.5 on one class: the laser has no class
    assert got["two_conditions"] == (-1, -1)
