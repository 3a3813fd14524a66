"""Tracks of moving objects (evgrid.tracks): hand-made sequences, a simulated scene, the moving bag."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from evgrid.errors import GeometryError, InputFormatError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.tracks import Measurement, Track, Tracker, TrackerParams, track_ids_for

RES = 0.05
GEO = GridGeometry(RES, (80, 160), (0.0, 0.0), "odom")


def _blob(state, dynamic, x, y, *, radius=0.1, flag=True):
    """Occupy a disc of cells around (x, y) and flag it."""
    xs, ys = GEO.cell_centers()
    disc = np.hypot(xs - x, ys - y) <= radius
    state[disc] = 1
    if flag:
        dynamic[disc] = True
    return disc


def _free():
    return np.zeros(GEO.shape, np.int8), np.zeros(GEO.shape, bool)


def _walk(tracker, steps, *, dt=0.1, speed=1.0, start=(1.0, 2.0), skip=(), flag_every=1):
    """A 0.2 m blob walking +x at ``speed`` over free space; returns the tracks per step."""
    out = []
    for k in range(steps):
        state, dynamic = _free()
        if k not in skip:
            _blob(state, dynamic, start[0] + speed * dt * k, start[1], flag=k % flag_every == 0)
        out.append(tracker.update(dt * k, GEO, state, dynamic))
    return out


def test_constant_velocity_blob_is_confirmed_with_its_velocity():
    steps = _walk(Tracker(), 20)
    confirmed_at = next(k for k, tracks in enumerate(steps) if tracks)
    # min_hits 3, 0.3 m from birth at 0.1 m a step, two steps into confident free space
    assert 3 <= confirmed_at <= 6
    last = steps[-1]
    assert [t.id for t in last] == [1]
    t = last[0]
    assert t.confirmed and t.hits == 20 and t.missed == 0 and t.age == 19
    assert abs(t.vx - 1.0) < 0.05 and abs(t.vy) < 0.05
    assert abs(t.x - (1.0 + 1.9)) < 0.05 and abs(t.y - 2.0) < 0.05
    assert {t.id for tracks in steps[confirmed_at:] for t in tracks} == {1}


def test_intermittent_flags_are_enough_once_a_track_exists():
    # flags only every third scan, as on a walking person's legs: the occupied blob is tracked
    steps = _walk(Tracker(), 20, flag_every=3)
    assert [t.id for t in steps[-1]] == [1]
    assert abs(steps[-1][0].vx - 1.0) < 0.05


def test_static_blob_is_never_confirmed():
    tracker = Tracker()
    for k in range(30):
        state, dynamic = _free()
        # flagged at every step (a flickering clutter blob), jittering by a cell
        _blob(state, dynamic, 3.0 + RES * (k % 2), 2.0)
        assert tracker.update(0.1 * k, GEO, state, dynamic) == []
    # it becomes long occupied: no blob is measured there any more
    assert tracker.long_occupied[GEO.world_to_cell(3.0, 2.0)]
    assert tracker.measurements == []


def test_blob_missing_for_two_scans_keeps_its_id():
    steps = _walk(Tracker(), 20, skip=(10, 11))
    ids = [[t.id for t in tracks] for tracks in steps]
    assert ids[9] == ids[10] == ids[11] == ids[12] == ids[19] == [1]
    coasting = steps[11][0]
    assert coasting.missed == 2
    assert abs(coasting.x - (1.0 + 1.1)) < 0.05  # predicted at constant velocity
    assert steps[12][0].missed == 0


def test_blob_that_vanishes_ends_after_max_missed():
    tracker = Tracker(TrackerParams(max_missed=3))
    steps = _walk(tracker, 14, skip=range(10, 14))
    assert [t.id for t in steps[12]] == [1]  # three misses: still coasting
    assert steps[13] == []  # the fourth ends it
    assert [t.id for t in tracker.ended] == [1]  # ended at the last update
    assert tracker.tracks == []


def test_track_that_stops_ends():
    tracker = Tracker(TrackerParams(stop_steps=5))
    ids = []
    for k in range(40):
        state, dynamic = _free()
        x = 1.0 + 0.1 * min(k, 15)  # walks 1.5 m, then stands still
        _blob(state, dynamic, x, 2.0, flag=k <= 15)
        ids.append([t.id for t in tracker.update(0.1 * k, GEO, state, dynamic)])
    assert ids[15] == [1]
    assert ids[-1] == []


def test_flickering_wall_is_rejected():
    """A wall whose cells flicker free/occupied, flagged each time they come back."""
    tracker = Tracker()
    rng = np.random.default_rng(3)
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]
    confirmed = []
    for k in range(60):
        state, dynamic = _free()
        state[wall_row, 20:140] = 1
        flicker = rng.random(120) < 0.3
        state[wall_row, 20:140][flicker] = 0
        back = rng.random(120) < 0.3
        dynamic[wall_row, 20:140] = back & ~flicker
        confirmed += tracker.update(0.1 * k, GEO, state, dynamic)
    assert confirmed == []


def test_wall_end_sliding_into_free_space_is_rejected_by_the_long_occupied_memory():
    """The visible end of a wall sliding along it (a robot driving by): new cells were free.

    It moves at 1 m/s into confidently free, flagged cells, like a person; only its being joined
    to long-occupied cells tells it apart. With ``touching="cut"`` (blobs only cut at the margin
    of long-occupied cells) it is confirmed: the mechanism is what rejects it.
    """
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]

    def run(params):
        tracker = Tracker(params)
        found = []
        for k in range(30):
            state, dynamic = _free()
            end = 20 + 2 * k  # 2 cells = 0.1 m per 0.1 s step
            state[wall_row, 10:end] = 1
            dynamic[wall_row, end - 2:end] = True
            found += tracker.update(0.1 * k, GEO, state, dynamic)
        return found

    assert run(TrackerParams()) == []
    assert run(TrackerParams(touching="cut")) != []


def test_person_beside_a_wall_is_still_tracked():
    tracker = Tracker()
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]
    for k in range(20):
        state, dynamic = _free()
        state[wall_row, 10:150] = 1
        _blob(state, dynamic, 1.0 + 0.1 * k, 3.0 - 0.45)  # legs 0.35 m from the wall
        tracks = tracker.update(0.1 * k, GEO, state, dynamic)
    assert len(tracks) == 1 and abs(tracks[0].vx - 1.0) < 0.1


def test_two_crossing_walkers_keep_their_ids():
    tracker = Tracker()
    seen = []
    for k in range(21):
        state, dynamic = _free()
        _blob(state, dynamic, 1.0 + 0.1 * k, 1.5)
        # converges to 0.6 m apart (nearer, the two blobs link into one, like a person's legs)
        _blob(state, dynamic, 1.0 + 0.1 * k, 2.9 - 0.04 * k)
        tracks = tracker.update(0.1 * k, GEO, state, dynamic)
        seen.append({t.id: t for t in tracks})
    last = seen[-1]
    assert sorted(last) == [1, 2]
    assert last[1].y < last[2].y
    assert abs(last[2].vy + 0.4) < 0.1


def test_memories_follow_a_rolling_window():
    # the same walk, the window moving by whole cells each step: same track, same velocity
    tracker = Tracker()
    for k in range(20):
        geo = GEO.shifted(k // 3, k // 2)
        xs, ys = geo.cell_centers()
        state = np.zeros(geo.shape, np.int8)
        disc = np.hypot(xs - (2.0 + 0.1 * k), ys - 2.5) <= 0.1
        state[disc] = 1
        tracks = tracker.update(0.1 * k, geo, state, disc)
    assert [t.id for t in tracks] == [1]
    assert abs(tracks[0].vx - 1.0) < 0.05


def test_max_range_ignores_far_blobs():
    tracker = Tracker(TrackerParams(max_range=1.0))
    for k in range(15):
        state, dynamic = _free()
        _blob(state, dynamic, 3.0 + 0.1 * k, 2.0)
        tracks = tracker.update(0.1 * k, GEO, state, dynamic, sensor_pose=(0.0, 2.0, 0.0))
    assert tracks == [] and tracker.measurements == []


def test_bad_input_is_refused():
    tracker = Tracker()
    state, dynamic = _free()
    with pytest.raises(GeometryError, match="state has shape"):
        tracker.update(0.0, GEO, state[:10], dynamic)
    tracker.update(1.0, GEO, state, dynamic)
    with pytest.raises(InputFormatError, match="must increase"):
        tracker.update(1.0, GEO, state, dynamic)
    with pytest.raises(ParameterError, match="touching must be one of"):
        TrackerParams(touching="keep")
    with pytest.raises(ParameterError, match="occupied_decay"):
        TrackerParams(occupied_decay=1.0)
    with pytest.raises(ParameterError, match="min_hits"):
        TrackerParams(min_hits=1.5)
    with pytest.raises(ParameterError, match="params must be a TrackerParams"):
        Tracker({"gate": 3})


def test_track_ids_for_and_records():
    t = Track(3, 1.0, 1.0, 0.3, 0.4, 5, 5, 0, True)
    assert t.speed == pytest.approx(0.5)
    assert track_ids_for([[1.0, 1.4], [1.0, 1.6]], [t], radius=0.5) == [3, None]
    assert track_ids_for([[0.0, 0.0]], []) == [None]
    assert Measurement(0.0, 0.0, cells=4, flagged=1, entered_free=3).motion_evidence == 0.75


# ---------------------------------------------------------------------------------------------
# a simulated scene with ground truth
# ---------------------------------------------------------------------------------------------


def test_simulated_crossing_people_velocity_and_no_false_tracks():
    """``crossing``: five people cross at 2-7 m, 0.9-1.5 m/s, before a still robot (scan mode)."""
    import evgrid
    from evgrid.sim import scenario, simulate

    sc = scenario("crossing", seed=0)
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams(alpha_sensors=(0.05, 0.05)))
    tracker = Tracker()
    speed_errors, false_rows, people_ids = [], 0, {}
    for st in simulate(sc, mode="scan", steps=50):
        res = det.step(list(st.grids))
        tracks = tracker.update(st.time, sc.geometry, res.state, res.recently_occupied)
        truth = []
        for agent in sc.scene.agents:
            x, y, _, _ = agent.track.at(st.time)
            x2, y2, _, _ = agent.track.at(st.time + 1e-3)
            truth.append((x, y, (x2 - x) / 1e-3, (y2 - y) / 1e-3))
        truth = np.array(truth)
        for t in tracks:
            d = np.hypot(truth[:, 0] - t.x, truth[:, 1] - t.y)
            k = int(np.argmin(d))
            if d[k] > 0.75:
                false_rows += 1
                continue
            people_ids.setdefault(k, set()).add(t.id)
            speed_errors.append(math.hypot(truth[k, 2] - t.vx, truth[k, 3] - t.vy))
    assert false_rows == 0
    assert len(people_ids) >= 3  # of five; the farthest ones cover few cells at 0.15 m
    # measured: median 0.16 m/s, 90th percentile 0.45 m/s (walkers at 0.9-1.5 m/s)
    assert np.median(speed_errors) < 0.25
    assert np.percentile(speed_errors, 90) < 0.6


# ---------------------------------------------------------------------------------------------
# the real moving recording, scored as issue 14 says
# ---------------------------------------------------------------------------------------------

MOVING_BAG = "leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag"
EXTRINSIC = (0.850326, 0.235214, 0.734547)  # base_link -> left_laser (SOURCES.md §4)


def _score_moving_module():
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "docs" / "score_moving.py"
    spec = importlib.util.spec_from_file_location("score_moving", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def moving_run(request):
    from tests.conftest import SHARED_DATA

    path = SHARED_DATA / MOVING_BAG
    if not path.exists():
        pytest.skip(f"{path} not found")
    from evgrid.io import Recording
    from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec
    from evgrid.transforms import compose, interpolate_poses, inverse, transform_points

    with Recording(path) as rec:
        scans = rec.read("/scan")
        odom = sorted(rec.read("/odom"), key=lambda o: o.stamp)
    stamps = np.array([o.stamp for o in odom])
    poses = np.array([[o.x, o.y, o.yaw] for o in odom])
    pipe = Pipeline(PipelineParams((SensorSpec("/scan", extrinsic=EXTRINSIC),), size=23.0,
                                   fixed_frame="odom"))
    tracker = Tracker()
    detections, rows = {}, []
    for scan in scans:
        try:
            robot = interpolate_poses(stamps, poses, scan.stamp, tolerance=0.1)
        except InputFormatError:
            continue
        pose = compose(robot, EXTRINSIC)
        out = pipe.step(scan.stamp, [scan], [pose])
        tracks = tracker.update(out.stamp, out.geometry, out.state, out.recently_occupied,
                                sensor_pose=pose)
        local = transform_points(inverse(pose), [[t.x, t.y] for t in tracks]).reshape(-1, 2)
        detections[scan.stamp] = local
        rows += tracks
    return detections, rows, _score_moving_module().read_annotations(path, extrinsic=EXTRINSIC)


def test_moving_bag_walking_people_are_tracked(moving_run):
    """Issue 14's rule (evgrid.scoring): walking people found within 0.75 m, per annotated scan."""
    from evgrid.scoring import score_detections

    detections, rows, annotations = moving_run
    scans = annotations.scans()
    by_scan = [annotations.stamps == s for s in scans]
    scores = score_detections(
        [detections.get(s, np.zeros((0, 2))) for s in scans],
        [annotations.laser_xy[sel] for sel in by_scan],
        [annotations.walking[sel] for sel in by_scan],
    )
    assert scores.walking == 55 and scores.scans == 43  # issue 14
    # measured: recall 0.71 (39 of 55), precision 0.44, 1.16 false detections per scan, of
    # which most lie outside the sector that the annotations cover (see the README)
    assert scores.recall >= 0.6
    assert scores.precision >= 0.35
    assert scores.false_per_scan <= 1.5
    speeds = np.array([t.speed for t in rows])
    assert np.median(speeds) > 0.5  # confirmed tracks move
