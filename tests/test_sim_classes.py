"""Classes in the simulator: a camera that classifies, a laser that knows only "occupied".

How the two are fused: the laser's grid becomes ``m({human, robot, other}) = 1 - alpha``, the
camera's label ``m({k}) = 1 - alpha``; Dempster's rule refines the union into the class with no
conflict (tests/test_multiclass.py works the masses by hand). Whether the detector then *accepts*
the fusion depends on where the sensors' agreement is measured: on the full frame (the paper's
agreement) a union and a singleton disagree (DifBetP 0.633 > eta_2 = 3/8) and the cell is
unknown; on ``{free, obstacle}`` (``agreement="coarse"``) they agree and the cell gets the class.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from evgrid import DetectorParams, DynamicGridDetector, sim
from evgrid.errors import ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan

FRAME = sim.CLASS_FRAME
FREE, HUMAN, ROBOT, OTHER = range(4)
G = GridGeometry(resolution=0.15, shape=(40, 60))  # 9 m x 6 m, no walls
POSE = (0.3, 3.0, 0.0)


def small_scenario(classifier: sim.Classifier, *, steps: int = 16) -> sim.Scenario:
    """A person walks into both views 3.7 m ahead of the sensors and stands there from t = 2 s."""
    person = sim.Agent(
        sim.circle(0.22),
        (0.0, 1.75),
        sim.Track.from_path([(4.0, 5.4), (4.0, 3.0)], 1.2),  # starts outside the camera's 60 deg
        kind="human",
        name="person",
    )
    return sim.Scenario(
        name="small",
        scene=sim.Scene(G, (), (person,)),
        sensors=(sim.laser(POSE), sim.rgbd_camera(POSE)),
        dt=0.2,
        steps=steps,
        frame=FRAME,
        classifiers=(None, classifier),
    )


def run(scenario, agreement, *, mode="map"):
    """(sim step, detector result) per step of one detector on the scenario's inputs."""
    params = DetectorParams(agreement=agreement)
    det = DynamicGridDetector(params, frame=FRAME)
    out = []
    for step in sim.simulate(scenario, mode=mode):
        out.append((step, det.step(sim.sensor_inputs(scenario, step, params.alpha_sensors))))
    return out


def seen_by_both(step) -> np.ndarray:
    """Cells both sensors' current scans hit."""
    return (step.scan_grids[0] == 100) & (step.scan_grids[1] == 100)


def always(reported: str) -> sim.Classifier:
    m = np.eye(3)
    m[0] = 0.0
    m[0, sim.DEFAULT_CLASSES.index(reported)] = 1.0
    return sim.Classifier(sim.DEFAULT_CLASSES, m)


# --------------------------------------------------------------------------------------------
# The classifier and its label grids
# --------------------------------------------------------------------------------------------


def test_default_confusion_is_documented_and_draws_follow_it():
    c = sim.Classifier()
    assert c.classes == ("human", "robot", "other")
    np.testing.assert_allclose(c.confusion[0], [0.90, 0.04, 0.06])
    np.testing.assert_allclose(c.confusion.sum(axis=1), 1.0)
    reported = c.report(["human"] * 20000, np.random.default_rng(1))
    freq = np.bincount(reported, minlength=3) / 20000
    # binomial standard error at p = 0.9, n = 20000 is 0.002; 0.01 is 5 of them
    np.testing.assert_allclose(freq, c.confusion[0], atol=0.01)
    a = c.report(["robot", "other"] * 50, np.random.default_rng(7))
    b = c.report(["robot", "other"] * 50, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)  # seeded
    perfect = sim.Classifier.perfect()
    reported = perfect.report(["other", "human", "robot"], np.random.default_rng(0))
    assert reported.tolist() == [2, 0, 1]


@pytest.mark.parametrize(
    "classes, matrix, match",
    [
        (("human", "robot"), np.eye(3), "must be 2 x 2"),
        (("human", "robot"), [[0.5, 0.4], [0.0, 1.0]], "sum to 1"),
        (("human", "robot"), [[1.5, -0.5], [0.0, 1.0]], ">= 0"),
        (("human", "human"), np.eye(2), "distinct"),
    ],
)
def test_bad_classifiers_are_refused(classes, matrix, match):
    with pytest.raises(ParameterError, match=match):
        sim.Classifier(classes, matrix)


def test_unknown_class_cannot_be_classified():
    with pytest.raises(ParameterError, match="'dog' cannot be classified"):
        sim.Classifier().report(["dog"], np.random.default_rng(0))


def test_label_grid_hand_case():
    # One beam along row 0 of a 1 x 5 grid of 1 m cells, returning at 3 m: cells 0-2 free, 3 hit.
    g = GridGeometry(resolution=1.0, shape=(1, 5))
    scan = Scan(np.array([3.0]), angle_min=0.0, angle_increment=0.1, range_min=0.1, range_max=10)
    occupancy = np.array([[0, 0, 0, 100, -1]], np.int8)
    labels = sim.label_grid(occupancy, scan, (0.5, 0.5, 0.0), g, np.array([ROBOT]), free_label=0)
    assert labels.tolist() == [[0, 0, 0, ROBOT, -1]]
    # a beam without a label leaves its occupied cell unknown (no class, no free)
    labels = sim.label_grid(occupancy, scan, (0.5, 0.5, 0.0), g, np.array([-1]), free_label=0)
    assert labels.tolist() == [[0, 0, 0, -1, -1]]


def test_scenario_refuses_classifiers_it_cannot_use():
    sc = small_scenario(sim.Classifier())
    with pytest.raises(ParameterError, match="need a frame"):
        dataclasses.replace(sc, frame=None)
    with pytest.raises(ParameterError, match="one per sensor"):
        dataclasses.replace(sc, classifiers=(sim.Classifier(),))
    with pytest.raises(ParameterError, match="cover the scene's classes"):
        dataclasses.replace(sc, classifiers=(None, sim.Classifier.perfect(("robot", "other"))))


def test_classes_scenario_labels_what_the_camera_hits():
    sc = sim.scenario("classes")
    perfect = dataclasses.replace(sc, classifiers=(None, sim.Classifier.perfect()))
    seen = {HUMAN: 0, ROBOT: 0, OTHER: 0}
    for step in sim.simulate(perfect, steps=20):
        assert step.labels[0] is None and step.scan_labels[0] is None
        labels, occupancy = step.scan_labels[1], step.scan_grids[1]
        # labelled exactly where the camera's grid is known; free where it is free
        np.testing.assert_array_equal(labels >= 0, occupancy >= 0)
        np.testing.assert_array_equal(labels == FREE, occupancy == 0)
        truth = step.truth
        # a perfect classifier labels each hit cell with the class of what is there
        assert (truth.moving_by("human")[labels == HUMAN]).all()
        assert (truth.moving_by("robot")[labels == ROBOT]).all()
        assert (truth.static | truth.moving_by("other"))[labels == OTHER].all()
        for k in seen:
            seen[k] += int((labels == k).sum())
        # map mode keeps the last label seen
        np.testing.assert_array_equal(step.labels[1][labels >= 0], labels[labels >= 0])
    assert min(seen.values()) > 20, seen


def test_sensor_inputs_give_the_laser_a_union_and_the_camera_a_class():
    sc = small_scenario(sim.Classifier.perfect())
    step = list(sim.simulate(sc, steps=14))[-1]
    laser, camera = sim.sensor_inputs(sc, step, (0.05, 0.1))
    cells = seen_by_both(step)
    assert cells.any()
    union = FRAME.subset("human", "robot", "other")
    np.testing.assert_allclose(laser[cells][:, union], 0.95)
    np.testing.assert_allclose(camera[cells][:, FRAME.subset("human")], 0.9)
    np.testing.assert_allclose(camera[cells][:, FRAME.omega], 0.1)
    # a binary scenario's inputs are its occupancy grids, untouched (the fast path reads them)
    paper = sim.scenario("paper")
    step = next(sim.simulate(paper, steps=1))
    assert all(a is b for a, b in zip(sim.sensor_inputs(paper, step, (0.05, 0.05)), step.grids))
    with pytest.raises(ParameterError, match="discount rates"):
        sim.sensor_inputs(paper, step, (0.05,))


def test_ground_truth_per_class_counts_a_change_of_class():
    static = np.zeros((1, 5), bool)
    before = [np.array([[1, 1, 0, 0, 0]], bool), np.zeros((1, 5), bool)]  # cart, person
    now = [np.array([[0, 0, 1, 0, 0]], bool), np.array([[0, 1, 0, 0, 0]], bool)]
    truth = sim.ground_truth(static, now, before, kinds=("other", "human"))
    # cell 2: the cart entered it; cell 1: the cart left it and the person took it over, which is
    # no event of the class-blind truth but has just become "human"; cell 0 was left.
    assert truth.entered.tolist() == [[False, False, True, False, False]]
    assert truth.entered_by("human").tolist() == [[False, True, False, False, False]]
    assert truth.entered_by("other").tolist() == [[False, False, True, False, False]]
    assert truth.event_elements(FRAME.elements).tolist() == [[FREE, HUMAN, OTHER, -1, -1]]
    first = sim.ground_truth(static, now, None, kinds=("other", "human"))
    assert not first.entered_by("human").any() and first.first


# --------------------------------------------------------------------------------------------
# Fusion of a sensor that knows only "occupied" with one that classifies
# --------------------------------------------------------------------------------------------


def test_person_seen_by_both_becomes_human_when_the_camera_is_right():
    sc = small_scenario(sim.Classifier.perfect())
    coarse = run(sc, "coarse")
    paper = run(sc, "paper")
    entered = flagged = 0
    for step, res in coarse:
        new = step.truth.entered_by("human") & seen_by_both(step)
        entered += int(new.sum())
        flagged += int((res.dynamic & (res.state == HUMAN) & new).sum())
    assert entered > 5 and flagged == entered  # every cell she enters, seen by both: recently human
    (last, res_c), (_, res_p) = coarse[-1], paper[-1]
    cells = seen_by_both(last)
    assert cells.sum() >= 2
    assert (res_c.state[cells] == HUMAN).all() and not res_c.dynamic[cells].any()  # standing
    # the paper's agreement: laser union vs camera "human" is a disagreement, the cell is unknown
    assert (res_p.state[cells] == -1).all() and not res_p.dynamic.any()
    # ... while free space is decided the same by both
    free_both = (last.scan_grids[0] == 0) & (last.scan_grids[1] == 0)
    assert (res_p.state[free_both] == FREE).all() and (res_c.state[free_both] == FREE).all()


def test_a_wrong_but_consistent_camera_makes_the_person_a_robot():
    # The laser cannot contradict a class, only occupancy: the fusion is m(robot) = 0.95.
    coarse = run(small_scenario(always("robot")), "coarse")
    last, res = coarse[-1]
    cells = seen_by_both(last)
    assert (res.state[cells] == ROBOT).all()


def test_a_flipping_label_is_read_as_a_change_of_class():
    # Under confusion the delta test sees every change of label on a standing person as a cell that
    # has just become the new class (the prediction says human, the perception robot): each flip
    # is flagged, each repeat is not.
    flip = sim.Classifier(sim.DEFAULT_CLASSES, [[0.5, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    coarse = run(small_scenario(flip, steps=30), "coarse")
    flips = repeats = 0
    for (before, res_before), (step, res) in zip(coarse[11:], coarse[12:]):  # standing still
        cells = seen_by_both(step) & seen_by_both(before)
        label = step.scan_labels[1][cells]
        changed = label != res_before.state[cells]
        np.testing.assert_array_equal(res.dynamic[cells], changed)
        np.testing.assert_array_equal(res.state[cells], label)
        flips += int(changed.sum())
        repeats += int((~changed).sum())
    assert flips > 5 and repeats > 5
