"""docs/replay_tracks.py: the tracker replayed over recorded steps gives evgrid run's tracks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from evgrid.cli import main
from evgrid.tracks import TrackerParams

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "replay_tracks.py"
sys.path.insert(0, str(SCRIPT.parent))
spec = importlib.util.spec_from_file_location("replay_tracks", SCRIPT)
replay_tracks = importlib.util.module_from_spec(spec)
sys.modules["replay_tracks"] = replay_tracks  # its dataclass looks its module up
spec.loader.exec_module(replay_tracks)

BAG = ("leg_tracker_benchmarks", "general_tracking_moving_1_first36s.bag")


@pytest.mark.slow
def test_a_replay_gives_evgrid_runs_tracks_csv_byte_for_byte(shared_data, tmp_path, capsys):
    bag = shared_data.joinpath(*BAG)
    # the bag's first 120 steps; with backfill, rows come out of step order and are sorted
    argv = [str(bag), "--sensor", "/scan", "--odom", "/odom", "--max-steps", "120"]
    rec, run = replay_tracks.recorded("bag", tmp_path / "cache", argv=argv)
    assert run is None and len(rec.stamps) == 120 and rec.hit is not None
    for options, params in (([], TrackerParams()),
                            (["--track-backfill-steps", "2"],
                             TrackerParams(track_backfill_steps=2))):
        out = tmp_path / f"run{len(options)}"
        assert main(["run", *argv, *options, "--out", str(out)]) == 0
        rows = replay_tracks.tracks_csv_rows(rec, replay_tracks.replay(rec, params))
        assert len(rows) > 10
        assert (out / "tracks.csv").read_bytes() == replay_tracks._csv_text(rows).encode()
    # a second call reads the cache (the same file, nothing recorded)
    cached = list((tmp_path / "cache").iterdir())
    assert len(cached) == 1
    again, _ = replay_tracks.recorded("bag", tmp_path / "cache", argv=argv)
    assert (again.states == rec.states).all() and (again.dynamic == rec.dynamic).all()
    assert list((tmp_path / "cache").iterdir()) == cached


def test_overrides_are_typed_by_the_field_and_bad_ones_are_named():
    over = replay_tracks.parse_overrides(["track_max_missed=4", "track-gate=inf",
                                          "track_touching=cut_moving", "track_max_range=none",
                                          "track_reacquire=true"])
    assert over == {"track_max_missed": 4, "track_gate": float("inf"),
                    "track_touching": "cut_moving", "track_max_range": None,
                    "track_reacquire": True}
    with pytest.raises(SystemExit, match="track_nonsense"):
        replay_tracks.parse_overrides(["track_nonsense=1"])


def test_the_cache_may_not_lie_in_the_repository(capsys):
    assert replay_tracks.main(["--cache", str(SCRIPT.parent / "cache")]) == 2
    assert "outside the repository" in capsys.readouterr().err


def test_miss_causes_tell_what_lay_near_a_lost_confirmed_track():
    """A 0.2 m blob walks +x at 1 m/s over free space (0.05 m cells, 0.1 s steps) 0.4 m beside
    a wall (farther than the 0.35 m link: its own blob) and is confirmed. At step 12 nothing is
    there; at step 13 it is back 0.15 m nearer the wall, joins the wall's blob (long occupied
    by then) and is dropped whole as structure; then nothing again, for good: the track coasts
    to its fourth miss and ends. Steps 12 and 14 had nothing occupied within 0.4 m of the
    prediction, step 13 occupied cells, no blob, and long-occupied cells within 0.6 m. That is
    with a confirmed track's blob dropped as any (``track_confirmed_touching="drop"``); by
    default the blob of step 13 is cut at the margin for the confirmed track and measures it:
    that step is no miss."""
    shape, res = (80, 160), 0.05
    n = 18
    states = np.zeros((n, *shape), np.int8)  # 0: free
    dynamic = np.zeros((n, *shape), bool)
    xs = (np.arange(shape[1]) + 0.5) * res
    ys = (np.arange(shape[0]) + 0.5) * res
    X, Y = np.meshgrid(xs, ys)
    states[:, int(2.45 / res), 30:60] = 1  # a wall at y = 2.475 m, x 1.5-3.0 m
    for k in [*range(12), 13]:
        disc = np.hypot(X - (1.0 + 0.1 * k), Y - (2.15 if k == 13 else 2.0)) <= 0.1
        states[k][disc] = 1
        dynamic[k][disc] = True
    rec = replay_tracks.Recorded(
        stamps=0.1 * np.arange(n), steps=np.arange(n), origins=np.zeros((n, 2)), resolution=res,
        frame_id="odom", states=states, dynamic=dynamic, hit=None, poses=np.zeros((n, 3)),
        scans=-np.ones(n, np.int64))
    drop = TrackerParams(track_confirmed_touching="drop")
    replayed = replay_tracks.replay(rec, drop)
    assert [bool(tracks) for _, tracks, _ in replayed][5:16] == [False] + [True] * 8 + [False] * 2
    counts = replay_tracks.miss_causes(rec, drop)
    assert counts == {"a blob within 1 m": 0,
                      "occupied cells, no blob, long-occupied cells near": 1,
                      "occupied cells, no blob": 0, "nothing occupied": 2}
    # the track ended at its fourth miss (step 15); the wall, never flagged, started none
    assert replay_tracks.end_causes(rec, drop) == {
        "confirmed": {"missed": 1, "stopped": 0, "not confirmed in time": 0},
        "tentative": {"missed": 0, "stopped": 0, "not confirmed in time": 0}}
    replayed = replay_tracks.replay(rec, TrackerParams())
    assert [t.missed for t in replayed[13][1]] == [0]  # step 13 measured the track


def test_trace_tells_why_each_missed_walking_sighting_is_missed():
    """Four annotated walkers on a hand-made source (0.05 m cells, 0.1 s steps, the sensor at
    the origin of the fixed frame), flagged 0.1 m discs over free space: person 1 walks +x at
    1 m/s and vanishes at step 9; person 2 is two legs 0.6 m apart (farther than the birth
    separation: two tentative tracks) walking together, annotated between them; person 3's
    leg stands; person 4 is annotated beside an unflagged disc (a blob that starts no track,
    long occupied from its fourth step on, then dropped as structure)."""
    from score_moving import Annotations

    shape, res, n = (100, 120), 0.05, 12
    states = np.zeros((n, *shape), np.int8)  # 0: free
    dynamic = np.zeros((n, *shape), bool)
    X, Y = np.meshgrid((np.arange(shape[1]) + 0.5) * res, (np.arange(shape[0]) + 0.5) * res)
    rows = []
    for k in range(n):
        discs = [(1.0 + 0.1 * k, 2.5), (1.6 + 0.1 * k, 2.5), (1.0, 4.0)]
        if k < 9:
            discs.append((1.0 + 0.1 * k, 1.0))
        for cx, cy in discs:
            disc = np.hypot(X - cx, Y - cy) <= 0.1
            states[k][disc] = 1
            dynamic[k][disc] = True
        states[k][np.hypot(X - 4.5, Y - 3.7) <= 0.1] = 1
        for person, xy in ((1, (1.0 + 0.1 * k, 1.0)), (2, (1.3 + 0.1 * k, 2.5)),
                           (3, (1.0, 4.0)), (4, (4.5, 4.0))):
            rows.append((0.1 * k, person, *xy))
    table = np.array(rows)
    annotations = Annotations(table[:, 0], table[:, 1].astype(np.int64), table[:, 2:4],
                              table[:, 2:4], np.ones(len(table), bool))
    rec = replay_tracks.Recorded(
        stamps=0.1 * np.arange(n), steps=np.arange(n), origins=np.zeros((n, 2)), resolution=res,
        frame_id="odom", states=states, dynamic=dynamic, hit=None, poses=np.zeros((n, 3)),
        scans=-np.ones(n, np.int64))
    misses = replay_tracks.trace_misses("bag", rec, None, TrackerParams(), annotations)
    causes = {p: [(m["step"], m["cause"]) for m in misses if m["id"] == p] for p in (1, 2, 3, 4)}
    # person 1: seen first at step 0, tentative until its track confirms at step 6; coasting
    # after it vanished, reported through 2 misses, live but unreported at the third
    assert causes[1] == ([(0, "first scan")] + [(k, "tentative, moving") for k in range(1, 6)]
                         + [(11, "confirmed, unreported")])
    assert causes[2] == [(0, "first scan")] + [(k, "split over tentative tracks")
                                               for k in range(1, 6)]
    split = [m["near"] for m in misses if m["id"] == 2 and m["step"] == 3][0]
    assert [t[0] for t in split] == [2, 3] and all(0.25 < t[6] < 0.35 for t in split)
    assert causes[3] == ([(0, "first scan")] + [(k, "stance") for k in range(1, 6)]
                         + [(k, "no track, no blob") for k in range(6, 12)])
    assert causes[4] == ([(k, "no track, a blob near") for k in range(3)]
                         + [(k, "no track, no blob") for k in range(3, 12)])
    # the confirmation conditions of the tentative track near (Tracker.confirmation): person
    # 1's track has 3 blobs from step 2 on but its filtered position is not yet 0.5 m from its
    # birth, and its first blob (step 0, the memory's first step) entered no confident free
    # space, so the early rule is out; the displacement alone would confirm it from step 3
    checks = {(m["id"], m["step"]): m["checks"] for m in misses}
    assert [replay_tracks.failing(checks[1, k][0][1]) for k in (1, 3)] == [
        ["hits", "displacement", "free_steps", "every_free", "chi2"],
        ["displacement", "every_free", "chi2"]]
    assert [replay_tracks.sole_blockers(checks[1, k][0][1]) for k in range(1, 6)] == [
        [], [], ["displacement"], ["displacement"], ["displacement"]]
    # person 3's standing leg moves neither fast enough nor off its cells
    assert all({"speed", "vacated"} <= set(replay_tracks.failing(checks[3, k][0][1]))
               and not replay_tracks.sole_blockers(checks[3, k][0][1]) for k in range(1, 6))
    counts = replay_tracks.confirmation_counts(misses)
    assert counts["tentative, moving"] == {
        "sightings": 5, "moving": 5,
        "fails": dict.fromkeys(replay_tracks.CONDITIONS, 0) | {
            "hits": 1, "displacement": 5, "free_steps": 2, "every_free": 5, "chi2": 5},
        "alone": dict.fromkeys(replay_tracks.CONDITIONS, 0) | {"displacement": 3}}
    assert counts["stance"]["sightings"] == 5 and counts["stance"]["moving"] == 0
    assert counts["stance"]["fails"]["speed"] == counts["stance"]["fails"]["vacated"] == 5
    assert counts["stance"]["alone"] == dict.fromkeys(replay_tracks.CONDITIONS, 0)


def test_trace_tells_a_stance_leg_dropped_as_structure_before_confirmation():
    """A one-leg walker (a 0.06 m disc, 0.05 m cells, 7.5 Hz) lands from free space (flagged)
    and stands in the same cells for four scans: the long-occupied memory makes them structure
    after three (1 + 0.95 + 0.90 >= 2), so at the fourth its blob is dropped whole beside them
    and its tentative track has no blob. Annotated walking on every scan, it is missed on each
    (a tentative track is not reported): first scan, then stance; at the fourth the dropped
    blob is noted, with no piece the confirmed cut would keep (the blob is its stance cells)
    and no motion evidence (its second and third blobs entered no free space, its cells left
    behind are none). With the other leg landing 0.33 m ahead at that scan (one blob with the
    stance leg, beyond the 0.2 m margin, entered from free space) the cut keeps that piece."""
    from score_moving import Annotations

    shape, res, dt, n = (80, 80), 0.05, 0.1333, 4
    xs = (np.arange(shape[1]) + 0.5) * res
    X, Y = np.meshgrid(xs, xs)
    stance = np.hypot(X - 1.0, Y - 2.0) <= 0.06
    swing = np.hypot(X - 1.33, Y - 2.0) <= 0.06
    annotations = Annotations(dt * np.arange(n), np.ones(n, np.int64), np.tile([1.0, 2.0], (n, 1)),
                              np.tile([1.0, 2.0], (n, 1)), np.ones(n, bool))
    for other_leg in (False, True):
        states = np.zeros((n, *shape), np.int8)  # 0: free
        dynamic = np.zeros((n, *shape), bool)
        states[:, stance] = 1
        dynamic[0][stance] = True
        if other_leg:
            states[3][swing] = 1
        rec = replay_tracks.Recorded(
            stamps=dt * np.arange(n), steps=np.arange(n), origins=np.zeros((n, 2)),
            resolution=res, frame_id="odom", states=states, dynamic=dynamic, hit=None,
            poses=np.zeros((n, 3)), scans=-np.ones(n, np.int64))
        misses = replay_tracks.trace_misses("bag", rec, None, TrackerParams(), annotations)
        assert [m["cause"] for m in misses] == ["first scan"] + ["stance"] * 3
        assert [m["dropped"] for m in misses] == [[], [], [], [(1, int(other_leg), False, 0.0)]]
        assert list(replay_tracks.dropped_counts(misses, 0.5).values()) == [1, int(other_leg), 0, 0]
    # a sighting counts once when any of its near tentative tracks meets a key's conditions
    hand = [{"dropped": [(5, 2, True, 0.6)]}, {"dropped": [(6, 1, True, 0.2), (7, 0, False, 0.9)]},
            {"dropped": []}]
    assert list(replay_tracks.dropped_counts(hand, 0.5).values()) == [2, 2, 2, 1]
