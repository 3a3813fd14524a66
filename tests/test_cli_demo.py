"""`evgrid demo` end to end, into tmp_path."""

from __future__ import annotations

import json

import pytest
from PIL import Image

from evgrid import baselines
from evgrid.cli import main


def test_demo_writes_frames_gif_and_metrics(tmp_path, capsys):
    out = tmp_path / "demo"
    assert (
        main(["demo", "--scenario", "crossing", "--out", str(out), "--steps", "4", "--seed", "3"])
        == 0
    )
    frames = sorted((out / "frames").glob("frame_*.png"))
    assert [f.name for f in frames] == [f"frame_{k:03d}.png" for k in range(4)]
    with Image.open(out / "run.gif") as gif:
        assert gif.n_frames == 4
    assert (out / "conflict_pairs.png").stat().st_size > 1000
    metrics = json.loads((out / "metrics.json").read_text())
    assert (metrics["scenario"], metrics["steps"], metrics["seed"]) == ("crossing", 4, 3)
    assert list(metrics["methods"]) == list(baselines.METHODS)
    for scores in metrics["methods"].values():
        for kind in ("recently_occupied", "recently_free"):
            assert set(scores[kind]) >= {"precision", "recall", "f1"}
    captured = capsys.readouterr()
    table = captured.out
    assert "conflict_pair" in table and "derived_thresholds" in table and "recall" in table
    assert "demo crossing" in captured.err  # the progress bar
    # nothing but the output folder is left beside it
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]


def test_demo_replaces_previous_output_and_keeps_it_on_failure(tmp_path, monkeypatch, capsys):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "stale.txt").write_text("old")
    assert main(["demo", "--scenario", "paper", "--out", str(out), "--steps", "2"]) == 0
    assert not (out / "stale.txt").exists() and (out / "metrics.json").exists()
    before = (out / "metrics.json").read_text()

    from evgrid import viz

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(viz, "save_gif", broken)
    with pytest.raises(OSError):
        main(["demo", "--scenario", "door", "--out", str(out), "--steps", "2"])
    assert (out / "metrics.json").read_text() == before  # the previous run is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]  # no half-written folder left


def test_demo_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "x"), "--steps", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--steps" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit):
        main(["demo", "--scenario", "nope"])
    assert "invalid choice" in capsys.readouterr().err
