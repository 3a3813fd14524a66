"""docs/replay_tracks.py: the tracker replayed over recorded steps gives evgrid run's tracks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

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
