"""Section IV-D's claim: the single delta test takes the two-conditions rule's decisions."""

from __future__ import annotations

import numpy as np
import pytest

from evgrid import DetectorParams, DynamicGridDetector, Frame
from evgrid.conditions import explicit_cases, paper_listed_cases, two_conditions
from evgrid.sensors import labels_to_masses

ELEMENTS = ("free", "human", "robot", "other", "cart", "door", "dog", "box")


@pytest.mark.parametrize("n", [2, 3, 4, 5, 8])
@pytest.mark.parametrize("n_sensors", [2, 3])
def test_delta_test_equals_explicit_rule_on_random_categorical_inputs(rng, n, n_sensors):
    frame = Frame(ELEMENTS[:n])
    params = DetectorParams(alpha_sensors=(0.05, 0.1, 0.02)[:n_sensors])
    det = DynamicGridDetector(params, frame=frame)
    fired = 0
    for _ in range(6):
        # Labels -1 (unknown) or an element; correlated between sensors so that they often agree.
        truth = rng.integers(-1, n, size=(12, 12))
        grids = []
        for s in range(n_sensors):
            flipped = rng.random(truth.shape) < 0.25
            noisy = np.where(flipped, rng.integers(-1, n, truth.shape), truth)
            grids.append(labels_to_masses(noisy, params.alpha_sensors[s], frame=frame))
        res = det.step(grids)
        rule, element = two_conditions(grids, res.perception, res.prediction)
        np.testing.assert_array_equal(res.dynamic, rule)
        np.testing.assert_array_equal(res.state[rule], element[rule])
        fired += int(rule.sum())
    assert fired > 0  # the comparison is not vacuous


def test_case_counts_grow_with_the_frame():
    # n (n - 1) explicit clauses; the paper's free/obstacle list has 2 (n - 1).
    assert [explicit_cases(n) for n in range(2, 9)] == [2, 6, 12, 20, 30, 42, 56]
    assert [paper_listed_cases(n) for n in range(2, 9)] == [2, 4, 6, 8, 10, 12, 14]


def test_obstacle_to_obstacle_change_is_caught_by_delta():
    # A robot's cell is taken by a human: outside the paper's free/obstacle list, inside delta.
    frame = Frame(("free", "human", "robot"))
    det = DynamicGridDetector(frame=frame)
    robot = labels_to_masses(np.array([[2]]), 0.05, frame=frame)
    human = labels_to_masses(np.array([[1]]), 0.05, frame=frame)
    det.step([robot, robot])
    res = det.step([human, human])
    assert res.state[0, 0] == 1 and res.dynamic[0, 0]


def test_hand_worked_n3_cell():
    # Frame {free, human, robot}; both sensors m(human) = 0.95; the cell was robot: m_pred(robot)
    # = 0.8, m_pred(Omega) = 0.2. Perception m(human) = 1 - 0.05**2 = 0.9975, pair (0, 0).
    # m_temp(empty) = 0.9975 * 0.8 = 0.798.
    # BetP_perc(human) = 0.9975 + 0.0025 / 3, BetP_pred(human) = 0.2 / 3: the only positive
    # difference, so DifBetP_apost = 0.9975 + 0.0025/3 - 0.2/3 = 0.9316667.
    frame = Frame(("free", "human", "robot"))
    det = DynamicGridDetector(frame=frame)
    det.step([labels_to_masses(np.array([[2]]), 0.05, frame=frame)] * 2)
    res = det.step([labels_to_masses(np.array([[1]]), 0.05, frame=frame)] * 2)
    np.testing.assert_allclose(res.perception_pair[0, 0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.temporal_pair[0, 0], [0.798, 0.9975 + 0.0025 / 3 - 0.2 / 3])
    # Derived delta for n = 3: (-0.75 * 0.8, -(2/6) - 0.8/3) = (-0.6, -0.6).
    assert det.thresholds.delta == pytest.approx((-0.6, -0.6))
    assert res.state[0, 0] == 1 and res.dynamic[0, 0]


def test_single_obstacle_class_frame_equals_binary(rng):
    # Frame ("free", "human") is the binary frame under another name: identical results.
    values = np.array([-1, 0, 100], np.int8)
    binary = DynamicGridDetector()
    renamed = DynamicGridDetector(frame=Frame(("free", "human")))
    for _ in range(5):
        grids = [rng.choice(values, (8, 8)) for _ in range(2)]
        a, b = binary.step(grids), renamed.step(grids)
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.dynamic, b.dynamic)
        np.testing.assert_array_equal(a.evolution, b.evolution)
