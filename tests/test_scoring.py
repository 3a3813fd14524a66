"""evgrid.scoring: the walking / standing scoring rule, on hand-made scans."""

import numpy as np
import pytest

from evgrid.errors import EvgridError
from evgrid.scoring import label_walking, score_detections


def test_hand_worked_scans():
    # scan 1: a walker at (0,0) found, a standing person at (3,0) with a detection near it,
    # one false detection. scan 2: the walker missed, nothing else.
    people = [np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([[1.0, 0.0]])]
    walking = [np.array([True, False]), np.array([True])]
    detections = [np.array([[0.5, 0.5], [3.0, 0.7], [10.0, 0.0]]), np.zeros((0, 2))]
    s = score_detections(detections, people, walking)
    assert (s.scans, s.walking, s.found, s.standing) == (2, 2, 1, 1)
    assert (s.detections, s.true_detections, s.near_standing, s.false_detections) == (3, 1, 1, 1)
    assert s.recall == 0.5 and s.precision == 0.5 and s.false_per_scan == 0.5
    # 0.5**2 + 0.5**2 = 0.5 < 0.75**2: inside; at radius 0.7 it is outside (0.707 > 0.7)
    assert score_detections(detections, people, walking, radius=0.7).found == 0


def test_detection_near_walker_and_stander_is_true():
    s = score_detections([np.array([[1.0, 0.0]])], [np.array([[0.6, 0.0], [1.4, 0.0]])],
                         [np.array([True, False])])
    assert (s.true_detections, s.near_standing) == (1, 0)


def test_walking_labels_from_speed():
    t = np.arange(10) * 0.1
    ids = np.ones(10, int)
    walk = np.c_[0.5 * t, np.zeros(10)]    # 0.5 m/s
    stand = np.c_[0.1 * t, np.zeros(10)]   # 0.1 m/s
    assert label_walking(t, ids, walk).all()
    assert not label_walking(t, ids, stand).any()
    assert not label_walking([0.0], [7], [[1.0, 2.0]]).any()  # a lone sample has no speed


def test_bad_input_is_a_one_line_error():
    with pytest.raises(EvgridError, match="one entry per scan"):
        score_detections([np.zeros((0, 2))], [], [])
    with pytest.raises(EvgridError, match="finite"):
        score_detections([np.array([[np.nan, 0.0]])], [np.zeros((0, 2))], [np.zeros(0, bool)])
    with pytest.raises(EvgridError, match="radius"):
        score_detections([], [], [], radius=0)
