"""Cell-level and object-level scores on small hand-made masks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from evgrid import metrics
from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry


def masks(*rows):
    return np.array([[c == "x" for c in r] for r in rows])


def test_cell_counts_by_hand():
    predicted = masks("xx..", "..x.")
    truth = masks("x...", "..xx")
    s = metrics.cell_counts(predicted, truth)
    # tp: (0,0), (1,2); fp: (0,1); fn: (1,3)
    assert (s.tp, s.fp, s.fn) == (2, 1, 1)
    assert s.precision == pytest.approx(2 / 3) and s.recall == pytest.approx(2 / 3)
    assert s.f1 == pytest.approx(2 / 3)


def test_scored_cells_restrict_the_count():
    predicted = masks("xx..", "..x.")
    truth = masks("x...", "..xx")
    scored = masks("xxxx", "....")  # only the first row counts
    s = metrics.cell_counts(predicted, truth, scored)
    assert (s.tp, s.fp, s.fn) == (1, 1, 0)
    # a scored mask broadcasts over stacked steps
    stacked = metrics.cell_counts(np.stack([predicted] * 3), np.stack([truth] * 3), scored)
    assert (stacked.tp, stacked.fp, stacked.fn) == (3, 3, 0)


def test_scores_add_as_a_micro_average():
    a = metrics.Scores(3, 1, 0)
    b = metrics.Scores(1, 0, 4)
    total = a + b
    assert (total.tp, total.fp, total.fn) == (4, 1, 4)
    assert total.precision == pytest.approx(4 / 5) and total.recall == pytest.approx(4 / 8)
    # f1 = 2 tp / (2 tp + fp + fn) = 8 / 13
    assert total.f1 == pytest.approx(8 / 13)


def test_undefined_ratios_are_nan_and_null_in_json():
    none = metrics.Scores(0, 0, 5)  # never fires
    assert math.isnan(none.precision) and none.recall == 0.0 and none.f1 == 0.0
    quiet = metrics.Scores(0, 0, 0)  # nothing to find, nothing flagged
    assert math.isnan(quiet.precision) and math.isnan(quiet.recall) and math.isnan(quiet.f1)
    d = quiet.as_dict()
    assert json.loads(json.dumps(d)) == {
        "precision": None,
        "recall": None,
        "f1": None,
        "tp": 0,
        "fp": 0,
        "fn": 0,
    }
    assert metrics.cell_scores(masks("x."), masks("x."))["f1"] == 1.0


def test_shape_mismatch_is_refused():
    with pytest.raises(GeometryError):
        metrics.cell_counts(np.zeros((2, 2), bool), np.zeros((2, 3), bool))
    with pytest.raises(GeometryError):
        metrics.cell_counts(np.zeros((2, 2), bool), np.zeros((2, 2), bool), np.zeros((3, 3), bool))


def test_object_counts_match_within_radius_one_to_one():
    truth = np.full((8, 10), -1, np.int16)
    truth[1, 1:3] = 0  # agent 0 entered two cells, centroid (1, 1.5)
    truth[6, 7] = 3  # agent 3 entered one cell
    predicted = np.zeros((8, 10), bool)
    predicted[1, 2] = True  # 0.5 cells from agent 0
    predicted[1, 0] = True  # a second cluster? no: 8-connected to nothing -> separate, 1.5 away
    predicted[4, 4] = True  # far from everything
    s = metrics.object_counts(predicted, truth, geometry=GridGeometry(1.0, (8, 10)), radius=1.0)
    # clusters: {(1,0)} and {(1,2)} are not adjacent, {(4,4)}; agent 0 matches one of them
    assert (s.tp, s.fp, s.fn) == (1, 2, 1)
    # a larger radius lets the far cluster take agent 3 (distance hypot(2, 3) = 3.6)
    s = metrics.object_counts(predicted, truth, geometry=GridGeometry(1.0, (8, 10)), radius=4.0)
    assert (s.tp, s.fp, s.fn) == (2, 1, 0)


G15 = GridGeometry(0.15, (4, 4), origin=(-3.0, 7.0))  # an origin away from 0 changes nothing


def test_object_counts_resolution_scored_and_min_cells():
    truth = np.full((4, 4), -1, np.int16)
    truth[0, 0] = 1
    predicted = np.zeros((4, 4), bool)
    predicted[0, 1] = True  # one cell away: 0.15 m at 0.15 m per cell
    assert metrics.object_counts(predicted, truth, geometry=G15, radius=0.2).tp == 1
    assert metrics.object_counts(predicted, truth, geometry=G15, radius=0.1).tp == 0
    scored = np.ones((4, 4), bool)
    scored[0, 0] = False  # the event is outside the scored region: it does not count
    s = metrics.object_counts(predicted, truth, geometry=G15, radius=0.2, scored=scored)
    assert (s.tp, s.fp, s.fn) == (0, 1, 0)
    s = metrics.object_counts(predicted, truth, geometry=G15, radius=0.2, min_cells=2)
    assert (s.tp, s.fp, s.fn) == (0, 0, 1)  # a one-cell cluster is no detection
    assert metrics.object_scores(predicted, truth, geometry=G15)["precision"] == 1.0


def test_class_counts_by_hand():
    # elements: 0 free, 1 human, 2 robot. Row 0: a person entered cells 0-1 (flagged human,
    # robot), a robot entered cell 2 (not flagged), cell 3 was left and is flagged free.
    # Row 1: a false "recently human" at (1, 0), and (1, 3) outside the scored row.
    predicted = np.array([[1, 2, -1, 0], [1, -1, -1, 2]])
    truth = np.array([[1, 1, 2, 0], [-1, -1, -1, 2]])
    c = metrics.class_counts(predicted, truth, ("free", "human", "robot"))
    assert [(k, s.tp, s.fp, s.fn) for k, s in c.items()] == [
        ("free", 1, 0, 0),
        ("human", 1, 1, 1),  # tp (0,0); fp (1,0); fn (0,1), flagged as the wrong class
        ("robot", 1, 1, 1),  # tp (1,3); fp (0,1); fn (0,2)
    ]
    assert c["human"].precision == pytest.approx(0.5) and c["robot"].f1 == pytest.approx(0.5)
    scored = masks("xxxx", "xxx.")
    c = metrics.class_counts(predicted, truth, ("free", "human", "robot"), scored)
    assert (c["robot"].tp, c["robot"].fp, c["robot"].fn) == (0, 1, 1)
    # the class-blind score counts a person's cell flagged "robot" as a hit
    blind = metrics.cell_counts(predicted > 0, truth > 0)
    assert (blind.tp, blind.fp, blind.fn) == (3, 1, 1)


def test_class_counts_refuses_bad_grids():
    with pytest.raises(GeometryError):
        metrics.class_counts(np.zeros((2, 2), int), np.zeros((2, 3), int), ("free",))
    with pytest.raises(ParameterError, match="integers"):
        metrics.class_counts(np.zeros((2, 2), bool), np.zeros((2, 2), int), ("free",))
    with pytest.raises(GeometryError, match="scored"):
        metrics.class_counts(np.zeros((2, 2), int), np.zeros((2, 2), int), ("free",), np.ones(3))
