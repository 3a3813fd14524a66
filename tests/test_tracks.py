"""evgrid.tracks: hand-made sequences, a simulated scene with ground truth, the moving bag."""

from __future__ import annotations

import json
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
    tracker = Tracker(TrackerParams(track_max_missed=3, track_report_missed=3))
    steps = _walk(tracker, 14, skip=range(10, 14))
    assert [t.id for t in steps[12]] == [1]  # three misses: still coasting
    assert steps[13] == []  # the fourth ends it
    assert [t.id for t in tracker.ended] == [1]  # ended at the last update
    assert tracker.tracks == []


def test_track_that_stops_ends():
    tracker = Tracker(TrackerParams(track_stop_steps=5))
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


def test_wall_end_sliding_into_free_space_is_rejected_by_two_mechanisms():
    """The visible end of a wall sliding along it (a robot driving by): new cells were free.

    It moves at 1 m/s into confidently free, flagged cells, like a person. Two things tell it
    apart: it is joined to long-occupied cells (``track_touching="drop"``), and the cells it
    held before are still occupied, not free (``track_min_vacated``). Either alone rejects it;
    with neither it is confirmed.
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
    assert run(TrackerParams(track_min_vacated=0.0)) == []
    assert run(TrackerParams(track_touching="cut")) == []
    assert run(TrackerParams(track_touching="cut", track_min_vacated=0.0)) != []
    # cut and kept because what is left entered free space: the vacated cells still reject it
    assert run(TrackerParams(track_touching="cut_moving")) == []
    assert run(TrackerParams(track_touching="cut_moving", track_min_vacated=0.0)) != []


def test_person_beside_a_wall_is_still_tracked():
    tracker = Tracker()
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]
    for k in range(20):
        state, dynamic = _free()
        state[wall_row, 10:150] = 1
        _blob(state, dynamic, 1.0 + 0.1 * k, 3.0 - 0.45)  # legs 0.35 m from the wall
        tracks = tracker.update(0.1 * k, GEO, state, dynamic)
    assert len(tracks) == 1 and abs(tracks[0].vx - 1.0) < 0.1


def test_walker_within_the_margin_of_a_wall_is_kept_only_when_cut():
    """Legs 0.15 m from a wall: ``drop`` loses the blob whole, ``cut_moving`` keeps what lies
    beyond the margin, because it entered free space; ``cut_moving`` keeps no cut part that
    did not (the same blob, standing in cells that were never free, is not measured)."""
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]

    def run(params, *, free_before=True):
        tracker = Tracker(params)
        kept = []
        for k in range(20):
            state, dynamic = _free()
            if not free_before:
                state[:] = -1  # unknown: nothing was confidently free
            state[wall_row, 10:150] = 1
            # the disc's cells reach 0.15 m from the wall: within the 0.2 m margin
            _blob(state, dynamic, 1.0 + 0.1 * k, 3.0 - 0.25)
            tracks = tracker.update(0.1 * k, GEO, state, dynamic)
            kept.append(len(tracker.measurements))
        return tracks, kept

    tracks, kept = run(TrackerParams(track_touching="drop"))
    assert tracks == [] and max(kept) == 0
    tracks, kept = run(TrackerParams(track_touching="cut_moving"))
    assert len(tracks) == 1 and abs(tracks[0].vx - 1.0) < 0.1
    # what is left beyond the margin: the disc's cells 0.2 m or more from the wall
    assert abs(tracks[0].y - (3.0 - 0.25 - 0.025)) < 0.05
    tracks, kept = run(TrackerParams(track_touching="cut_moving"), free_before=False)
    assert tracks == [] and max(kept) == 0
    tracks, kept = run(TrackerParams(track_touching="cut"), free_before=False)
    assert max(kept) == 1  # plain cut keeps it even so


def _beside_the_wall(params, *, x0, steps=40, y=2.75):
    """A flagged 0.2 m blob walking +x at 1 m/s, 0.1 s steps, at ``y`` beside a wall that runs
    from x = 3 m (long occupied from its third step on; at y = 2.75 the blob's cells come
    within 0.175 m of it, inside the 0.2 m margin, from x = 2.9 m on). Returns the confirmed
    tracks and the measurements per step."""
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]
    tracker = Tracker(params)
    tracks, measured = [], []
    for k in range(steps):
        state, dynamic = _free()
        state[wall_row, 60:150] = 1
        _blob(state, dynamic, x0 + 0.1 * k, y)
        tracks.append(tracker.update(0.1 * k, GEO, state, dynamic))
        measured.append(list(tracker.measurements))
    return tracks, measured


def test_a_confirmed_walker_beside_a_wall_keeps_its_cut_blob():
    """Confirmed in the open, the walker comes within the margin of the wall: ``drop`` (the
    rule before) loses its blob whole and the track ends; the default cuts the blob at the
    margin for the confirmed track, and what is left (it entered free space, the gate holds
    it) carries the track on to the end, a little off the wall."""
    tracks, _ = _beside_the_wall(TrackerParams(), x0=0.5)
    assert [t.id for t in tracks[-1]] == [1] and {t.id for s in tracks for t in s} == {1}
    last = tracks[-1][0]
    assert last.missed == 0 and abs(last.vx - 1.0) < 0.1 and abs(last.x - 4.4) < 0.05
    assert 2.65 < last.y < 2.75  # the cells beyond the margin: below the blob's centre
    tracks, _ = _beside_the_wall(TrackerParams(track_confirmed_touching="drop"), x0=0.5)
    assert [t.id for t in tracks[10]] == [1] and tracks[-1] == []
    # plain cut: the same here (what is left entered free space)
    tracks, _ = _beside_the_wall(TrackerParams(track_confirmed_touching="cut"), x0=0.5)
    assert [t.id for t in tracks[-1]] == [1]


def test_the_same_blob_with_no_confirmed_track_near_it_starts_nothing():
    """Births and tentative tracks keep the drop: the same walker beside the wall from its
    first step starts nothing and is not measured at all; one born in the open just before the
    wall is tentative when it reaches the margin, loses its blob there and is never
    confirmed."""
    for params in (TrackerParams(), TrackerParams(track_confirmed_touching="cut"),
                   TrackerParams(track_confirmed_coasting="trail")):
        tracks, measured = _beside_the_wall(params, x0=3.5, steps=30)
        assert all(s == [] for s in tracks) and all(m == [] for m in measured)
        tracks, measured = _beside_the_wall(params, x0=2.6, steps=20)
        assert all(s == [] for s in tracks)
        assert all(m == [] for m in measured[4:])


def test_a_wall_end_sliding_along_the_wall_is_not_kept_alive():
    """A confirmed walker vanishes where a wall comes into view 0.275 m beside its path; the
    wall's visible end slides on at the walker's speed into free, flagged cells. The track
    takes the new wall's blob as any (it is not long occupied yet), then the cut end of it.
    But the cells it leaves behind stay wall: its free fraction falls below
    ``track_min_vacated``, the cut serves it no more and it ends, as with ``drop``. Without
    that condition (``track_min_vacated=0``) the wall end would carry it on for good."""
    wall_row = GEO.world_to_cell(0.0, 3.0)[0]

    def run(params, steps=45):
        tracker = Tracker(params)
        out = []
        for k in range(steps):
            state, dynamic = _free()
            x = 0.5 + 0.1 * k
            if k < 15:
                _blob(state, dynamic, x, 2.75)
            else:
                end = int(round(x / RES))
                state[wall_row, 30:end] = 1
                dynamic[wall_row, end - 2:end] = True
            out.append(tracker.update(0.1 * k, GEO, state, dynamic))
        return out

    for params in (TrackerParams(), TrackerParams(track_confirmed_touching="drop"),
                   TrackerParams(track_confirmed_coasting="trail"),
                   TrackerParams(track_confirmed_coasting="none")):
        out = run(params)
        assert [t.id for t in out[14]] == [1]
        assert all(s == [] for s in out[30:])
    kept = run(TrackerParams(track_min_vacated=0.0))
    assert [t.id for t in kept[-1]] == [1] and kept[-1][0].missed == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_the_confirmed_cut_only_adds_measurements_for_confirmed_tracks(seed):
    """Property: the cut for confirmed tracks changes nothing else. On random scenes (walkers
    in the open that come beside a wall ahead of them, at random offsets, speeds and flags,
    and a wall across the scene), the default's measurements begin with exactly ``drop``'s
    every step (the per-cell memories never read the tracks), any more of them come only while
    a confirmed track lives, and until the first such step both give the same tracks."""
    rng = np.random.default_rng(seed)
    scene = []
    for lane in range(3):  # per lane: a wall from x0 on, a walker starting well before it
        y_wall = 0.6 + 1.2 * lane + rng.uniform(-0.1, 0.1)
        scene.append((GEO.world_to_cell(0.0, y_wall)[0], int(rng.integers(50, 90)),
                      y_wall - rng.uniform(0.2, 0.4), rng.uniform(0.2, 0.8),
                      rng.uniform(0.8, 1.4)))
    cross = GEO.world_to_cell(0.0, 3.9)[0]
    cut, drop = Tracker(), Tracker(TrackerParams(track_confirmed_touching="drop"))
    same, extra_steps = True, 0
    for k in range(50):
        state, dynamic = _free()
        state[cross, :] = 1
        for wall_row, wall_col, y, x, speed in scene:
            state[wall_row, wall_col:] = 1
            _blob(state, dynamic, x + 0.1 * k * speed, y, flag=rng.random() < 0.7)
        a = cut.update(0.1 * k, GEO, state, dynamic)
        b = drop.update(0.1 * k, GEO, state, dynamic)
        n = len(drop.measurements)
        assert cut.measurements[:n] == drop.measurements
        if len(cut.measurements) > n:
            assert any(t.confirmed for t in cut.tracks)
            extra_steps += 1
            same = False
        if same:
            assert a == b and cut.tracks == drop.tracks
    assert extra_steps > 0  # the scene does exercise the cut


def test_the_confirmed_cut_is_a_cli_option_and_a_node_parameter():
    from evgrid.cli import build_parser
    from evgrid.cli._options import option_values
    from evgrid.pipeline import pipeline_params, run_options
    from evgrid.ros.parameters import from_ros, parameter_table
    from evgrid.streams import SensorSpec

    parser = build_parser()
    for command in ("run", "batch"):
        args = parser.parse_args([command, "x.bag", "--track-confirmed-touching", "drop",
                                  "--track-confirmed-coasting", "trail"])
        tracker = pipeline_params(option_values(args, run_options()), [SensorSpec("/scan")],
                                  fixed_frame="odom").tracker
        assert tracker.track_confirmed_touching == "drop"
        assert tracker.track_confirmed_coasting == "trail"
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "x.bag", "--track-confirmed-touching", "keep"])
    table = parameter_table()
    assert table["track_confirmed_touching"][0] == "cut_moving"
    assert table["track_confirmed_coasting"][0] == "all"
    assert from_ros(table["track_confirmed_coasting"][2], "none") == "none"


def test_a_walkers_own_trail_is_no_structure_with_fresh_steps():
    """A blob whose cells stay occupied for three steps after it passed (the sensor grid's
    memory smears a leg): its trail becomes long occupied (decay 0.95: 1 + 0.95 + 0.9 >= 2 in
    three steps) and, with ``track_touching="drop"``, the blob joined to it is lost.
    ``track_fresh_steps`` keeps cells entered from confident free space out of the memory."""

    def run(params):
        tracker = Tracker(params)
        confirmed = []
        for k in range(-3, 25):  # three empty steps first: the floor is confidently free
            state, dynamic = _free()
            for back in (3, 2, 1):  # the trail, unflagged
                if k - back >= 0:
                    _blob(state, dynamic, 1.0 + 0.1 * (k - back), 2.0, flag=False)
            if k >= 0:
                _blob(state, dynamic, 1.0 + 0.1 * k, 2.0)
            confirmed += tracker.update(0.1 * k, GEO, state, dynamic)
        return confirmed, tracker

    confirmed, tracker = run(TrackerParams(track_touching="drop"))
    assert confirmed == []
    assert tracker.long_occupied[GEO.world_to_cell(1.0 + 0.1 * 21, 2.0)]
    confirmed, tracker = run(TrackerParams(track_touching="drop", track_fresh_steps=4))
    assert {t.id for t in confirmed} == {1}
    assert abs(confirmed[-1].vx - 1.0) < 0.1
    assert not tracker.long_occupied.any()


def _leap(tracker, step, *, dt=0.25, unknown_second=False):
    """Two free steps (the memory learns the free space), then a blob at x = 1.0 and one at
    1.0 + step, ``dt`` apart; returns the tracks after each blob. ``unknown_second``: the
    second blob lands in cells that were unknown, not free, before."""
    out = []
    for k in range(4):
        state, dynamic = _free()
        if unknown_second and k < 3:
            xs, ys = GEO.cell_centers()
            state[np.hypot(xs - (1.0 + step), ys - 2.0) <= 0.15] = -1
        if k >= 2:
            _blob(state, dynamic, 1.0 + step * (k - 2), 2.0)
        tracks = tracker.update(dt * k, GEO, state, dynamic)
        if k >= 2:
            out.append(tracks)
    return out


def test_early_confirmation_by_a_significant_velocity():
    """Hand-worked, per axis (x; y sees no motion): after the first blob P = diag(0.1^2, 1^2)
    (measurement sigma, initial speed sigma). Predicting dt = 0.25 s with q = 2:
    P_xx = 0.01 + 0.0625 + 2 * 0.25^3 / 3 = 0.082917, P_xv = 0.25 + 2 * 0.25^2 / 2 = 0.3125,
    P_vv = 1 + 2 * 0.25 = 1.5; S = P_xx + 0.01 = 0.092917. The second blob d metres on gives
    v = (P_xv / S) d = 3.3632 d and P_v = P_vv - P_xv^2 / S = 0.44900, so
    chi2 = v^2 / P_v = 25.19 d^2: 6.30 for d = 0.5 m (>= 5.99, confirmed at the second blob),
    5.10 for d = 0.45 m (not yet)."""
    tracks = _leap(Tracker(), 0.5)
    assert [t.id for t in tracks[0]] == []
    assert [(t.id, t.hits, t.confirmed) for t in tracks[1]] == [(1, 2, True)]
    assert tracks[1][0].vx == pytest.approx(3.3632 * 0.5, abs=1e-3)
    # the same two blobs 0.45 m apart: the test fails, and the fixed rule needs 3 blobs
    assert _leap(Tracker(), 0.45)[1] == []
    # off: the fixed rule alone
    assert _leap(Tracker(TrackerParams(track_early_chi2=math.inf)), 0.5)[1] == []
    # a lower bar lets the 0.45 m step through (chi2 5.10)
    assert _leap(Tracker(TrackerParams(track_early_chi2=5.0)), 0.45)[1] != []


def test_early_confirmation_needs_every_blob_to_enter_free_space():
    # the second blob enters cells that were unknown (a wall coming into view does this):
    # no evidence of motion from the grid, however fast the centroid moved
    tracks = _leap(Tracker(), 0.5, unknown_second=True)
    assert tracks[1] == []
    # a fixed-rule confirmation (3 blobs, 0.5 m) is unaffected
    steps = _walk(Tracker(TrackerParams(track_early_chi2=math.inf)), 20)
    assert steps == _walk(Tracker(), 20)


def test_confirmation_tells_the_conditions_the_step_tested():
    """:meth:`Tracker.confirmation` is the test :meth:`Tracker.update` confirms by: on the
    0.45 m leap (chi2 25.19 * 0.45^2 = 5.10, hand-worked above) the second blob fails the
    early rule's test alone, and the fixed rule's hits (2 of 3) and displacement (its
    filtered position moved less than 0.5 m); on the 0.5 m leap it confirms early."""
    tracker = Tracker()
    _leap(tracker, 0.45)
    (track,) = tracker.tracks
    check = tracker.confirmation(track.id)
    assert not check.confirms and not track.confirmed
    assert check.chi2 == pytest.approx(25.19 * 0.45 ** 2, abs=0.01)
    assert (check.speed, check.vacated, check.two_hits, check.measured, check.every_free) == (
        True, True, True, True, True)
    assert (check.hits, check.displacement, check.free_steps) == (False, False, True)
    assert not check.fixed and not check.early
    tracker = Tracker()
    _leap(tracker, 0.5)
    (track,) = tracker.tracks
    check = tracker.confirmation(track.id)
    assert track.confirmed and check.early and not check.fixed and check.confirms
    # the second blob entered unknown cells: no early rule, whatever the velocity
    tracker = Tracker()
    _leap(tracker, 0.5, unknown_second=True)
    check = tracker.confirmation(tracker.tracks[0].id)
    assert not check.every_free and check.chi2 >= 5.99 and not check.confirms
    with pytest.raises(ParameterError, match="no live track has id 99"):
        tracker.confirmation(99)


def test_confirmation_agrees_with_update_on_a_static_and_a_walking_blob():
    """Every step, a tentative track is confirmed by the step exactly when the conditions the
    step tested (read after it) say so: a walker confirms, a static flickering blob never."""
    for move in (0.1, 0.0):
        tracker = Tracker()
        was = set()
        for k in range(12):
            state, dynamic = _free()
            _blob(state, dynamic, 1.0 + move * k + (RES * (k % 2) if not move else 0), 2.0)
            tracker.update(0.1 * k, GEO, state, dynamic)
            for t in tracker.tracks:
                if t.id not in was:
                    assert t.confirmed == tracker.confirmation(t.id).confirms
                if t.confirmed:
                    was.add(t.id)
        assert bool(was) == bool(move)


def test_coasting_is_reported_for_report_missed_steps_only():
    tracker = Tracker(TrackerParams(track_report_missed=1, track_max_missed=3))
    steps = _walk(tracker, 20, skip=(10, 11, 12))
    ids = [[t.id for t in tracks] for tracks in steps]
    assert ids[9] == [1]
    assert steps[10][0].missed == 1  # one missed step: reported, on its prediction
    assert ids[11] == ids[12] == []  # coasting on, unreported
    assert ids[13] == ids[19] == [1]  # the blob is back: the same track


def _turn(tracker, *, unknown_before=False, dy=0.7):
    """The walk of ``_walk`` to step 9, no blob at step 10, and at step 11 the blob ``dy`` off
    the constant-velocity prediction, sideways (``unknown_before``: those cells were unknown
    until then, so the blob enters no free space)."""
    out = _walk(tracker, 10)
    state, dynamic = _free()
    if unknown_before:
        xs, ys = GEO.cell_centers()
        state[np.hypot(xs - 2.1, ys - (2.0 + dy)) <= 0.2] = -1
    out.append(tracker.update(1.0, GEO, state, dynamic))
    state, dynamic = _free()
    _blob(state, dynamic, 2.1, 2.0 + dy)
    out.append(tracker.update(1.1, GEO, state, dynamic))
    return out


def test_a_lost_confirmed_track_is_reacquired_under_the_manoeuvre_gate():
    """Hand-worked (the numbers the filter holds): after the 10th blob (at x = 1.9 m, 1 m/s)
    the position variance is 0.00612 m^2 per axis; two predictions of 0.1 s without a blob
    make it 0.03617 at step 11, so S = 0.03617 + 0.1^2 = 0.04617. The blob 0.7 m beside the
    prediction (2.1022, 2.0) gives d2 = 0.7^2 / 0.04617 = 10.61 > 9.21: out of the gate, and
    0.7 m > 0.5 m from the track, so a new track starts there. Re-acquisition does not trust
    the velocity since the last blob (0.2 s): an unknown change of 1 m/s per component adds
    1^2 * 0.2^2 = 0.04 m^2, S = 0.08617, d2 = 5.69 <= 9.21: the blob, flagged and entering free
    space, continues track 1, confirmed, reported at once."""
    plain = Tracker()
    without = _turn(plain)
    assert [(t.id, t.missed) for t in without[10]] == [(1, 1)]
    assert [(t.id, t.missed) for t in without[11]] == [(1, 2)]  # coasting, reported
    assert [(t.id, t.confirmed) for t in plain.tracks] == [(1, True), (2, False)]
    tracker = Tracker(TrackerParams(track_reacquire=True))
    steps = _turn(tracker)
    assert [(t.id, t.missed, t.hits) for t in steps[11]] == [(1, 0, 11)]
    assert [t.id for t in tracker.tracks] == [1]  # no second track
    assert steps[11][0].y > 2.3  # corrected towards the blob
    # nearer (0.4 m: d2 3.47) the ordinary association takes it, with or without the option
    assert [(t.id, t.missed) for t in _turn(Tracker(), dy=0.4)[11]] == [(1, 0)]


def test_reacquisition_needs_motion_evidence_and_a_confirmed_track():
    # the blob enters cells that were unknown: no free-space entry, no re-acquisition
    tracker = Tracker(TrackerParams(track_reacquire=True))
    steps = _turn(tracker, unknown_before=True)
    assert [(t.id, t.missed) for t in steps[11]] == [(1, 2)]
    # a tentative track is not re-acquired: it must confirm on its own blobs
    tentative = TrackerParams(track_reacquire=True, track_min_hits=50, track_early_chi2=math.inf)
    tracker = Tracker(tentative)
    _turn(tracker)
    assert [t.id for t in tracker.tracks] == [1, 2]
    # beyond the manoeuvre gate too (0.95 m: d2 10.47 > 9.21): a new track starts
    tracker = Tracker(TrackerParams(track_reacquire=True))
    steps = _turn(tracker, dy=0.95)
    assert [(t.id, t.missed) for t in steps[11]] == [(1, 2)]
    assert [t.id for t in tracker.tracks] == [1, 2]


def _walk_unseen(tracker, *, unseen_from=10, steps=14, mask=True, seen_cells=0):
    """The walk of ``_walk``, every cell of the blob hit by a beam until ``unseen_from``; from
    then on the blob goes on but no beam hits it (the grid's memory after the person left the
    beams' reach), except ``seen_cells`` of its cells. ``mask=False`` passes no hit mask."""
    out = []
    for k in range(steps):
        state, dynamic = _free()
        disc = _blob(state, dynamic, 1.0 + 0.1 * k, 2.0)
        hit = disc.copy()
        if k >= unseen_from:
            hit[:] = False
            hit[tuple(np.argwhere(disc)[:seen_cells].T)] = True
        out.append(tracker.update(0.1 * k, GEO, state, dynamic, hit=hit if mask else None))
    return out


def test_a_blob_no_beam_hit_is_memory_and_the_track_coasts():
    tracker = Tracker(TrackerParams(track_unhit_steps=1))
    steps = _walk_unseen(tracker)
    assert [t.id for t in steps[9]] == [1] and steps[9][0].missed == 0
    hits = steps[9][0].hits
    # no cell hit: the blob is measured but unhit, and the track coasts (reported 2 missed
    # steps), then ends
    assert [m.hit for m in tracker.measurements] == [0]
    assert [(t.id, t.missed, t.hits) for t in steps[10]] == [(1, 1, hits)]
    assert [(t.id, t.missed, t.hits) for t in steps[11]] == [(1, 2, hits)]
    assert steps[12] == [] and steps[13] == []
    assert tracker.tracks == [] and [t.id for t in tracker.ended] == [1]  # 4 misses > 3


def test_a_blob_with_one_hit_cell_updates_the_track():
    tracker = Tracker(TrackerParams(track_unhit_steps=1))
    steps = _walk_unseen(tracker, seen_cells=1)
    assert [(t.id, t.missed, t.hits) for t in steps[13]] == [(1, 0, 14)]
    assert steps == _walk(Tracker(), 14)  # exactly the walk seen in full


def test_without_the_option_or_the_mask_every_blob_measures():
    walked = _walk(Tracker(), 14)
    assert [(t.id, t.missed, t.hits) for t in walked[13]] == [(1, 0, 14)]
    assert _walk_unseen(Tracker()) == walked  # option off (the default): the mask is unread
    assert _walk_unseen(Tracker(TrackerParams(track_unhit_steps=1)), mask=False) == walked


def test_unhit_steps_tolerates_that_many_minus_one_unhit_scans():
    # track_unhit_steps 2: one scan's unhit blob still updates (a leg hidden behind the other
    # for a scan), the second in a row does not: the track coasts from there
    steps = _walk_unseen(Tracker(TrackerParams(track_unhit_steps=2)))
    assert [(t.missed, t.hits) for t in steps[10]] == [(0, 11)]
    assert [(t.missed, t.hits) for t in steps[11]] == [(1, 11)]
    assert [(t.missed, t.hits) for t in steps[12]] == [(2, 11)]
    assert steps[13] == []
    # a hit in between starts the count again
    tracker = Tracker(TrackerParams(track_unhit_steps=2))
    for k in range(14):
        state, dynamic = _free()
        disc = _blob(state, dynamic, 1.0 + 0.1 * k, 2.0)
        unseen = k >= 8 and k % 2 == 0  # every other scan unhit from step 8
        hit = np.zeros(GEO.shape, bool) if unseen else disc
        tracks = tracker.update(0.1 * k, GEO, state, dynamic, hit=hit)
    assert [(t.missed, t.hits) for t in tracks] == [(0, 14)]


def test_an_unhit_flagged_blob_starts_no_track():
    tracker = Tracker(TrackerParams(track_unhit_steps=1))
    state, dynamic = _free()
    disc = _blob(state, dynamic, 1.0, 2.0)
    tracker.update(0.0, GEO, state, dynamic, hit=np.zeros(GEO.shape, bool))
    assert tracker.tracks == [] and [m.hit for m in tracker.measurements] == [0]
    tracker.update(0.1, GEO, state, dynamic, hit=disc)
    assert [t.id for t in tracker.tracks] == [1]
    assert [m.hit for m in tracker.measurements] == [int(disc.sum())]


def test_backfill_reports_the_measured_steps_before_confirmation():
    """Offline: at the step a track is confirmed, ``Tracker.backfill`` holds ``(steps back,
    stamp, record)`` of its last ``track_backfill_steps`` measured steps; the present tracks
    are the same with or without it."""
    causal, offline = Tracker(), Tracker(TrackerParams(track_backfill_steps=2))
    filled = {}
    for k in range(20):
        state, dynamic = _free()
        _blob(state, dynamic, 1.0 + 0.1 * k, 2.0)
        a = causal.update(0.1 * k, GEO, state, dynamic)
        b = offline.update(0.1 * k, GEO, state, dynamic)
        assert a == b
        assert causal.backfill == []
        if offline.backfill:
            filled[k] = offline.backfill
    (confirmed_at, entries), = filled.items()  # once, at the confirmation
    assert [back for back, _, _ in entries] == [2, 1]
    for back, stamp, record in entries:
        assert stamp == pytest.approx(0.1 * (confirmed_at - back))
        assert record.id == 1 and record.confirmed and record.missed == 0
        assert record.age == confirmed_at - back
        # the filtered position at that step, near the blob then
        assert abs(record.x - (1.0 + 0.1 * (confirmed_at - back))) < 0.1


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


def test_a_stamp_that_steps_back_predicts_nothing():
    tracker = Tracker()
    steps = _walk(tracker, 10)
    before = steps[-1][0]
    state, dynamic = _free()
    _blob(state, dynamic, before.x, before.y)
    (after,) = tracker.update(0.85, GEO, state, dynamic)  # 0.05 s before the last step
    assert after.id == before.id and after.x == pytest.approx(before.x, abs=0.02)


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
    tracker = Tracker(TrackerParams(track_max_range=1.0))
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
    with pytest.raises(InputFormatError, match="stamp must be finite"):
        tracker.update(float("nan"), GEO, state, dynamic)
    with pytest.raises(GeometryError, match="hit has shape"):
        tracker.update(0.0, GEO, state, dynamic, hit=dynamic[:, :10])
    with pytest.raises(ParameterError, match="track_unhit_steps must be an integer"):
        TrackerParams(track_unhit_steps=-1)
    with pytest.raises(ParameterError, match="track_touching must be one of"):
        TrackerParams(track_touching="keep")
    with pytest.raises(ParameterError, match="track_confirmed_touching must be one of"):
        TrackerParams(track_confirmed_touching="keep")
    with pytest.raises(ParameterError, match="track_confirmed_coasting must be one of"):
        TrackerParams(track_confirmed_coasting="trails")
    with pytest.raises(ParameterError, match="track_static_decay"):
        TrackerParams(track_static_decay=1.0)
    with pytest.raises(ParameterError, match="track_min_hits"):
        TrackerParams(track_min_hits=1.5)
    with pytest.raises(ParameterError, match="track_backfill_steps"):
        TrackerParams(track_backfill_steps=-1)
    with pytest.raises(ParameterError, match="track_report_missed"):
        TrackerParams(track_report_missed=0.5)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError, match="track_early_chi2 must be > 0"):
            TrackerParams(track_early_chi2=bad)
    with pytest.raises(ParameterError, match="params must be a TrackerParams"):
        Tracker({"track_gate": 3})


def test_track_ids_for_and_records():
    t = Track(3, 1.0, 1.0, 0.3, 0.4, 5, 5, 0, True)
    assert t.speed == pytest.approx(0.5)
    assert track_ids_for([[1.0, 1.4], [1.0, 1.6]], [t], radius=0.5) == [3, None]
    assert track_ids_for([[0.0, 0.0]], []) == [None]
    assert Measurement(0.0, 0.0, cells=4, flagged=1, entered_free=3).motion_evidence == 0.75


def test_track_markers():
    pytest.importorskip("visualization_msgs")
    from visualization_msgs.msg import Marker

    from evgrid.ros.convert import time_to_seconds, track_markers

    tracks = [Track(4, 1.0, 2.0, 0.5, -0.25, 6, 6, 0, True),
              Track(9, 3.0, 0.0, 0.0, 0.0, 3, 3, 1, True)]
    markers = track_markers(7.25, "odom", tracks, lifetime=0.5).markers
    assert markers[0].action == Marker.DELETEALL and markers[0].ns == "evgrid_tracks"
    assert [(m.type, m.id) for m in markers[1:]] == [
        (Marker.ARROW, 8), (Marker.TEXT_VIEW_FACING, 9), (Marker.ARROW, 18),
        (Marker.TEXT_VIEW_FACING, 19)]
    arrow = markers[1]
    # one second of (0.5, -0.25) m/s from (1, 2)
    assert [(p.x, p.y) for p in arrow.points] == [(1.0, 2.0), (1.5, 1.75)]
    assert markers[2].text == "4" and markers[4].text == "9"
    assert {m.header.frame_id for m in markers} == {"odom"}
    assert time_to_seconds(markers[3].header.stamp) == 7.25
    assert markers[1].lifetime.nanosec == 500_000_000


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
    # measured: median 0.16 m/s, 90th percentile 0.44 m/s (walkers at 0.9-1.5 m/s)
    assert np.median(speed_errors) < 0.25
    assert np.percentile(speed_errors, 90) < 0.6


def test_moving_robot_simulation_tracks_against_ground_truth():
    """``evgrid.sim.moving``'s first 12 s (90 scans, 67 sightings of walking people, seed 0),
    through the pipeline as ``evgrid run --odom`` (``evgrid.sim.moving_eval``), scored per
    sighting with the truth (walking people within 0.75 m in the laser frame)."""
    from evgrid.sim import moving_eval
    from evgrid.sim.moving import moving_scenario, simulate_moving

    run = simulate_moving(moving_scenario(duration=12.0), seed=0)
    names = ("defaults, tracks", "defaults, tracks, confirmed drop", "defaults, tracks, drop whole",
             "defaults, tracks, cut and keep", "defaults, tracks, backfill 2")
    scores = moving_eval.run_configs(run, [moving_eval.config(n) for n in names])
    now, dropped, before, cut, backfill = (s.people for s in scores)
    assert now.walking == 67
    # measured on the simulation whose swinging legs return nothing (one leg seen in most
    # sightings, as on the recording: docs/legs.py) and whose laser loses a walker for whole
    # scans as the recording's does (Person.lost_after_seen): recall 0.64 (43 found),
    # precision 0.66, 0.23 false per scan
    assert now.recall >= 0.55 and now.precision >= 0.55 and now.false_per_scan <= 0.3
    # the settings before (0.3 m to confirm, reported through 3 misses): 0.33 false per scan
    assert now.false_per_scan < 0.75 * before.false_per_scan
    # a walker's blob still touches cells the short memory holds for structure at times (a
    # stance leg's own cells): cutting it at the margin for confirmed tracks only (the default)
    # keeps more of them than dropping it (measured 34 found, precision 0.64, 0.21 false per
    # scan) at a little more false tracks; cutting every blob (cut and keep) finds about as
    # many as the default at twice its false tracks. Measured: 44 found, precision 0.49, 0.48
    # false per scan
    assert now.found >= dropped.found + 6
    assert now.false_per_scan <= dropped.false_per_scan + 0.05
    assert cut.found > dropped.found and cut.precision < now.precision
    assert cut.false_per_scan > 1.5 * now.false_per_scan
    # offline backfill of 2 steps: 51 found against 43
    assert backfill.found > now.found
    assert now.near_standing == cut.near_standing == 0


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


def _run_moving_bag(tmp_path_factory, name, *options):
    from evgrid.cli import main
    from tests.conftest import SHARED_DATA

    path = SHARED_DATA / MOVING_BAG
    if not path.exists():
        pytest.skip(f"{path} not found")
    out = tmp_path_factory.mktemp(name) / "run"
    assert main(["run", str(path), "--sensor", "/scan", "--odom", "/odom", "--out", str(out),
                 *options]) == 0
    return path, out


@pytest.fixture(scope="module")
def moving_run(tmp_path_factory):
    """``evgrid run`` on the moving bag, as issue 14 runs it (tf places the laser)."""
    return _run_moving_bag(tmp_path_factory, "moving")


@pytest.fixture(scope="module")
def moving_run_backfill(tmp_path_factory):
    """The same, offline backfill of 2 steps (``--track-backfill-steps 2``)."""
    return _run_moving_bag(tmp_path_factory, "backfill", "--track-backfill-steps", "2")


def _rows(path):
    import csv

    with open(path, newline="") as handle:
        reader = csv.reader(handle)
        header = next(reader)
        return header, [dict(zip(header, row)) for row in reader]


@pytest.mark.parametrize("which", ["moving_run", "moving_run_backfill"])
def test_moving_bag_tracks_csv_is_the_contract(which, request):
    _, out = request.getfixturevalue(which)
    header, rows = _rows(out / "tracks.csv")
    assert header == ["stamp", "step", "track_id", "x", "y", "vx", "vy", "sensor_x", "sensor_y",
                      "age"]
    assert rows
    keys = [(r["step"], r["track_id"]) for r in rows]
    assert len(set(keys)) == len(keys)  # one row per confirmed track per step
    by_track = {}
    for r in rows:
        by_track.setdefault(int(r["track_id"]), []).append(r)
    for track_rows in by_track.values():
        steps = [int(r["step"]) for r in track_rows]
        ages = [int(r["age"]) for r in track_rows]
        assert steps == sorted(steps)
        # age counts the steps since birth: it grows by the steps between two rows
        assert np.all(np.diff(ages) == np.diff(steps))
    # the sensor-frame position is the fixed-frame one seen from the laser: same distances
    # between two tracks of one step
    by_step = {}
    for r in rows:
        by_step.setdefault(r["step"], []).append(r)
    pairs = [v[:2] for v in by_step.values() if len(v) >= 2]
    assert pairs
    for a, b in pairs:
        fixed = math.hypot(float(a["x"]) - float(b["x"]), float(a["y"]) - float(b["y"]))
        local = math.hypot(float(a["sensor_x"]) - float(b["sensor_x"]),
                           float(a["sensor_y"]) - float(b["sensor_y"]))
        assert fixed == pytest.approx(local, abs=2e-4)
    # objects.csv gained track_id: only ids of tracks confirmed at that step
    header, objects = _rows(out / "objects.csv")
    assert header[-1] == "track_id"
    on_track = [(o["step"], o["track_id"]) for o in objects if o["track_id"]]
    assert on_track and set(on_track) <= set(keys)
    summary = json.loads((out / "run.json").read_text())
    assert summary["tracks"] == {"confirmed": len(by_track), "rows": len(rows)}


def test_moving_bag_walking_people_are_tracked(moving_run):
    """Issue 14's rule (evgrid.scoring): walking people found within 0.75 m, per annotated scan."""
    path, out = moving_run
    scorer = _score_moving_module()
    annotations = scorer.read_annotations(path, extrinsic=EXTRINSIC)
    tracks = scorer.score_file(out / "tracks.csv", annotations)
    objects = scorer.score_file(out / "objects.csv", annotations)
    assert tracks.walking == 55 and tracks.scans == 43  # issue 14
    # measured (scan matching on, the confirmed cut): recall 0.78 (43 of 55), precision 0.55,
    # 0.88 false detections per scan, most of them outside the sector that the annotations
    # cover (see the README)
    assert tracks.recall >= 0.6
    assert tracks.precision >= 0.4
    assert tracks.false_per_scan <= 1.2
    # inside the sector the annotators covered (-48..23 degrees): precision 0.86, 0.19 false
    ahead = scorer.score_file(out / "tracks.csv", annotations, sector=(-50.0, 25.0))
    assert ahead.recall == tracks.recall
    assert ahead.precision >= 0.7 and ahead.false_per_scan <= 0.3
    # against the flag clusters of objects.csv: recall 0.98, precision 0.18, 10.5 false per scan
    assert tracks.precision > 2 * objects.precision
    assert tracks.false_per_scan < objects.false_per_scan / 5


def test_moving_bag_backfill_finds_the_first_steps(moving_run, moving_run_backfill):
    """Offline backfill (2 measured steps before each confirmation) against the causal run:
    measured (scan matching on, the confirmed cut) recall 0.85 (47 of 55) against 0.78 (43),
    1.09 false per scan against 0.88 (inside the annotated sector 0.28 against 0.19)."""
    path, causal = moving_run
    _, offline = moving_run_backfill
    scorer = _score_moving_module()
    annotations = scorer.read_annotations(path, extrinsic=EXTRINSIC)
    now = scorer.score_file(causal / "tracks.csv", annotations)
    filled = scorer.score_file(offline / "tracks.csv", annotations)
    assert filled.found >= now.found + 3 and filled.recall >= 0.75
    assert filled.false_per_scan <= 1.6
    # every causal row is in the backfilled file too, unchanged
    _, causal_rows = _rows(causal / "tracks.csv")
    _, offline_rows = _rows(offline / "tracks.csv")
    assert {tuple(r.values()) for r in causal_rows} <= {tuple(r.values()) for r in offline_rows}
    assert len(offline_rows) > len(causal_rows)


@pytest.fixture(scope="module")
def moving_run_fixed_rule(tmp_path_factory):
    """The moving bag with the early confirmation off (``--track-early-chi2 inf``)."""
    return _run_moving_bag(tmp_path_factory, "fixed", "--track-early-chi2", "inf")


def test_moving_bag_early_confirmation_finds_more_at_no_cost(moving_run, moving_run_fixed_rule):
    """The early confirmation by a significant velocity against the fixed rule alone: measured
    43 of 55 walking people against 42, 0.88 false per scan both (0.19 in the annotated
    sector both; scan matching on, the confirmed cut)."""
    path, early = moving_run
    _, fixed = moving_run_fixed_rule
    scorer = _score_moving_module()
    annotations = scorer.read_annotations(path, extrinsic=EXTRINSIC)
    now = scorer.score_file(early / "tracks.csv", annotations)
    before = scorer.score_file(fixed / "tracks.csv", annotations)
    assert now.found > before.found
    assert now.false_per_scan <= before.false_per_scan + 0.05
    ahead = scorer.score_file(early / "tracks.csv", annotations, sector=(-50.0, 25.0))
    assert ahead.false_per_scan <= 0.2


@pytest.fixture(scope="module")
def moving_run_reacquire(tmp_path_factory):
    """The moving bag with re-acquisition of lost confirmed tracks (``--track-reacquire``)."""
    return _run_moving_bag(tmp_path_factory, "reacquire", "--track-reacquire")


def test_moving_bag_reacquisition_finds_more_at_no_cost_in_the_sector(moving_run,
                                                                      moving_run_reacquire):
    """Re-acquisition against the defaults, scan matching on (the default with odometry):
    measured 44 of 55 walking people against 43, 1.05 false per scan against 0.88 over the whole
    field, 0.19 in the annotated sector both (on the odometry as given, --no-scan-matching: 43
    against 39, 1.23 both). Before the confirmed cut (track_confirmed_touching="drop"): 44
    against 42, 0.88 against 0.72, 0.16 both."""
    path, plain = moving_run
    _, reacquired = moving_run_reacquire
    scorer = _score_moving_module()
    annotations = scorer.read_annotations(path, extrinsic=EXTRINSIC)
    now = scorer.score_file(reacquired / "tracks.csv", annotations)
    before = scorer.score_file(plain / "tracks.csv", annotations)
    assert now.found >= before.found + 1
    assert now.false_per_scan <= before.false_per_scan + 0.2
    ahead = scorer.score_file(reacquired / "tracks.csv", annotations, sector=(-50.0, 25.0))
    was = scorer.score_file(plain / "tracks.csv", annotations, sector=(-50.0, 25.0))
    assert ahead.false_per_scan <= was.false_per_scan + 0.02


def test_the_pipeline_passes_the_scans_hit_cells_to_the_tracker():
    """``Pipeline.step`` hands the tracker the cells its scans' beams ended in (two scans: the
    union), not the memory's occupied cells."""
    from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec
    from evgrid.sensors import Scan

    def scan(ranges):
        return Scan(np.asarray(ranges, float), angle_min=-math.pi / 2,
                    angle_increment=math.pi / (len(ranges) - 1), range_min=0.05, range_max=8.0,
                    stamp=0.0, frame_id="laser")

    def seen(params, steps):
        pipe = Pipeline(params)
        given = []
        update = pipe.tracker.update
        pipe.tracker.update = lambda *a, **kw: given.append(kw["hit"]) or update(*a, **kw)
        outs = [steps(pipe, k) for k in range(2)]
        return outs, given

    one = PipelineParams((SensorSpec("/a"),), resolution=0.1, size=8.0, sensor_grid="scan")
    outs, given = seen(one, lambda pipe, k: pipe.step(0.1 * k, [scan(np.full(19, 1.0 + k))],
                                                      [(0, 0, 0)]))
    for out, hit in zip(outs, given):  # the raw scan grid: the hit cells are its occupied ones
        np.testing.assert_array_equal(hit, out.sensor_grids[0] == 100)
        assert hit.sum() > 10
    memory = PipelineParams((SensorSpec("/a"), SensorSpec("/b")), resolution=0.1, size=8.0)
    outs, given = seen(memory, lambda pipe, k: pipe.step(
        0.1 * k, [scan(np.full(19, 1.0 + k)), scan(np.full(19, 3.0))], [(0, 0, 0), (0, 0, 0)]))
    raw = [Pipeline(one).step(0.1, [scan(np.full(19, r))], [(0, 0, 0)]).sensor_grids[0] == 100
           for r in (2.0, 3.0)]
    np.testing.assert_array_equal(given[1], raw[0] | raw[1])
    # the memory still holds the first scan's returns at 1 m: occupied, not hit
    assert ((outs[1].sensor_grids[0] == 100) & ~given[1]).any()
    # and StepOutput.hit is that mask, for callers that run trackers of their own
    # (evgrid.sim.moving_eval's per-configuration trackers)
    for out, hit in zip(outs, given):
        assert out.hit is hit
