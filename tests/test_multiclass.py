"""Frames beyond the binary one: a laser that knows only "occupied" fused with a classifier."""

from __future__ import annotations

import numpy as np
import pytest

from evgrid import DetectorParams, DynamicGridDetector, Frame
from evgrid.sensors import labels_to_masses, occupancy_to_masses

FRAME = Frame(("free", "human", "robot", "other"))


def test_laser_union_and_camera_class_fuse_exactly():
    # Laser: m({human, robot, other}) = 0.95; camera: m({human}) = 0.95. Dempster's rule gives
    # m(human) = 0.95 * 0.95 + 0.05 * 0.95 = 0.95, m(union) = 0.95 * 0.05, m(Omega) = 0.05**2,
    # with no conflict and no made-up split of the laser's mass between the classes.
    laser = occupancy_to_masses(np.array([[100]], np.int8), 0.05, frame=FRAME)
    camera = labels_to_masses(np.array([[1]]), 0.05, frame=FRAME)
    assert laser[0, 0, FRAME.subset("human", "robot", "other")] == pytest.approx(0.95)
    det = DynamicGridDetector(frame=FRAME)
    res = det.step([laser, camera])
    m = res.perception[0, 0]
    assert m[FRAME.subset("human")] == pytest.approx(0.95)
    assert m[FRAME.subset("human", "robot", "other")] == pytest.approx(0.0475)
    assert m[FRAME.omega] == pytest.approx(0.0025)
    assert res.perception_pair[0, 0, 0] == pytest.approx(0.0)


@pytest.mark.parametrize("agreement, expected_state, expected_dynamic", [
    # Paper's agreement: DifBetP(laser, camera) = 0.9625 - (0.95/3 + 0.05/4) = 0.633 > eta2 = 3/8:
    # the sensors "disagree", the temporal fusion is in conflict with the free prediction, the
    # cell becomes unknown.
    ("paper", -1, False),
    # Coarse agreement: both are m(obstacle) = 0.95 on {free, obstacle}: they agree, the cell is
    # recently human.
    ("coarse", 1, True),
])
def test_person_entering_free_cell_seen_by_laser_and_camera(agreement, expected_state,
                                                             expected_dynamic):
    det = DynamicGridDetector(DetectorParams(agreement=agreement), frame=FRAME)
    free_l = occupancy_to_masses(np.array([[0]], np.int8), 0.05, frame=FRAME)
    free_c = labels_to_masses(np.array([[0]]), 0.05, frame=FRAME)
    det.step([free_l, free_c])
    laser = occupancy_to_masses(np.array([[100]], np.int8), 0.05, frame=FRAME)
    camera = labels_to_masses(np.array([[1]]), 0.05, frame=FRAME)
    res = det.step([laser, camera])
    if agreement == "paper":
        assert res.perception_pair[0, 0, 1] == pytest.approx(0.9625 - (0.95 / 3 + 0.05 / 4))
    assert res.state[0, 0] == expected_state
    assert res.dynamic[0, 0] == expected_dynamic


def test_coarse_agreement_still_refuses_a_laser_camera_contradiction():
    det = DynamicGridDetector(DetectorParams(agreement="coarse"), frame=FRAME)
    det.step([occupancy_to_masses(np.array([[0]], np.int8), 0.05, frame=FRAME)] * 2)
    laser_free = occupancy_to_masses(np.array([[0]], np.int8), 0.05, frame=FRAME)
    camera_human = labels_to_masses(np.array([[1]]), 0.05, frame=FRAME)
    res = det.step([laser_free, camera_human])
    assert not res.dynamic[0, 0] and res.state[0, 0] != 1


def test_occupied_union_can_be_named():
    laser = occupancy_to_masses(np.array([[100]], np.int8), 0.1, frame=FRAME,
                                occupied=("human", "robot"))
    assert laser[0, 0, FRAME.subset("human", "robot")] == pytest.approx(0.9)
