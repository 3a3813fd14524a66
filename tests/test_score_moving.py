"""docs/score_moving.py: the scorer of evgrid run's detections on the annotated moving bag."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from evgrid.scoring import label_walking

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "score_moving.py"
spec = importlib.util.spec_from_file_location("score_moving", SCRIPT)
score_moving = importlib.util.module_from_spec(spec)
spec.loader.exec_module(score_moving)

BAG = ("leg_tracker_benchmarks", "general_tracking_moving_1_first36s.bag")
HEADER = ["stamp", "step", "kind", "x", "y", "sensor_x", "sensor_y", "cells"]


def write_objects(path: Path, rows) -> Path:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(HEADER)
        for stamp, kind, sx, sy in rows:
            writer.writerow([f"{stamp:.9f}", 0, kind, 0.0, 0.0, f"{sx:.4f}", f"{sy:.4f}", 3])
    return path


def hand_annotations():
    # scan 10.0: a walker at (1, 0) and a person standing at (4, 0); scan 10.5: the walker.
    stamps = np.array([10.0, 10.0, 10.5])
    ids = np.array([1, 2, 1])
    laser = np.array([[1.0, 0.0], [4.0, 0.0], [1.5, 0.0]])
    return score_moving.Annotations(stamps, ids, laser, laser, np.array([True, False, True]))


def test_hand_made_objects_are_scored_per_annotated_scan(tmp_path):
    path = write_objects(tmp_path / "objects.csv", [
        (10.0, "recently_occupied", 1.2, 0.3),   # true (0.36 m from the walker)
        (10.0, "recently_free", 4.5, 0.0),       # near the standing person only
        (10.0, "recently_free", 8.0, 0.0),       # false
        (10.2, "recently_occupied", 9.0, 9.0),   # not an annotated scan: not scored
        (10.5, "recently_free", 2.4, 0.0),       # 0.9 m from the walker: false, walker missed
    ])
    s = score_moving.score_file(path, hand_annotations())
    assert (s.scans, s.walking, s.found, s.standing) == (2, 2, 1, 1)
    assert (s.true_detections, s.near_standing, s.false_detections) == (1, 1, 2)
    assert s.false_per_scan == 1.0
    only = score_moving.score_file(path, hand_annotations(), kinds=("recently_occupied",))
    assert (only.found, only.true_detections, only.false_detections) == (1, 1, 0)


def test_read_detections_groups_by_stamp(tmp_path):
    path = write_objects(tmp_path / "objects.csv",
                         [(1.0000000004, "recently_occupied", 1, 2), (1.0, "recently_free", 3, 4)])
    found = score_moving.read_detections(path)
    assert list(found) == [1.0]
    np.testing.assert_array_equal(found[1.0], [[1, 2], [3, 4]])
    assert list(score_moving.read_detections(path, kinds=("recently_free",))[1.0][0]) == [3, 4]


def test_the_annotations_of_the_moving_bag(shared_data, tmp_path, capsys):
    bag = shared_data.joinpath(*BAG)
    ann = score_moving.read_annotations(bag)
    # SOURCES.md §4: 57 annotations on 43 scans; issue 14: 55 of them walk.
    assert len(ann.stamps) == 57 and len(ann.scans()) == 43
    assert int(ann.walking.sum()) == 55
    np.testing.assert_array_equal(ann.walking, label_walking(ann.stamps, ann.ids, ann.world_xy))
    # the laser and world positions are one rigid transform apart per scan
    for stamp in ann.scans():
        sel = ann.stamps == stamp
        if sel.sum() >= 2:
            a, b = ann.laser_xy[sel], ann.world_xy[sel]
            assert np.hypot(*(a[0] - a[1])) == pytest.approx(np.hypot(*(b[0] - b[1])), abs=1e-9)
    # A detection on every walker plus one far away per scan: recall 1, one false per scan.
    rows = [(s, "recently_occupied", x, y) for s, (x, y), w in
            zip(ann.stamps, ann.laser_xy, ann.walking) if w]
    rows += [(s, "recently_free", 50.0, 50.0) for s in ann.scans()]
    run = tmp_path / "run"
    run.mkdir()
    write_objects(run / "objects.csv", rows)
    s = score_moving.score_file(run / "objects.csv", ann)
    assert (s.recall, s.true_detections, s.false_per_scan) == (1.0, 55, 1.0)
    assert score_moving.main([str(run), "--bag", str(bag)]) == 0
    assert "recall 1.000 (55/55)" in capsys.readouterr().out
    assert score_moving.main([str(tmp_path), "--bag", str(bag)]) == 2  # no objects.csv there


def test_lost_sightings_finds_what_score_moving_finds(monkeypatch):
    """docs/lost_sightings.py matches detections to walking sightings as score_moving does
    (the same radius, frame and scans), so its counts are score_moving's recall counts."""
    import sys

    path = SCRIPT.parent / "lost_sightings.py"
    spec = importlib.util.spec_from_file_location("lost_sightings", path)
    lost = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "lost_sightings", lost)  # for its dataclass
    spec.loader.exec_module(lost)
    annotations = hand_annotations()
    nothing = np.zeros((0, 2))
    pose = np.array([2.0, 1.0, 0.5])  # the laser's pose: detections are in its frame
    cases = [  # per scan, detections (sensor_x, sensor_y); the walker at (1, 0), then (1.5, 0)
        {10.0: [(1.7, 0.0)], 10.5: [(1.5, 0.8)]},  # 0.70 m: found; 0.80 m: not
        {10.0: [(4.0, 0.0)], 10.5: [(2.0, 0.5)]},  # near the standing person only; 0.71 m
        {10.0: [], 10.5: [(9.0, 9.0)]},
    ]
    for case in cases:
        steps = [lost.Step(stamp, pose, [("recently_occupied", 3, x, y) for x, y in dets],
                           nothing, nothing) for stamp, dets in case.items()]
        found = lost.found_per_sighting(steps, annotations)
        expected = score_moving.score_found(
            {stamp: np.asarray(dets, dtype=np.float64).reshape(-1, 2)
             for stamp, dets in case.items()}, annotations)
        assert set(found) == {0, 2}  # the two walking sightings, each on its scan
        assert sum(bool(v) for v in found.values()) == expected.found
    assert [d for _, _, d in found[2]] == []
