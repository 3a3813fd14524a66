"""`evgrid demo` end to end, into tmp_path."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from evgrid import baselines, viz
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


def test_demo_replaces_its_own_output_and_keeps_it_on_failure(tmp_path, monkeypatch, capsys):
    out = tmp_path / "demo"
    out.mkdir()
    (out / "stale.txt").write_text("old")  # not evgrid's: refused, then kept beside with --force
    assert main(["demo", "--scenario", "paper", "--out", str(out), "--steps", "2"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["demo", "--scenario", "paper", "--out", str(out), "--steps", "2", "--force"]) == 0
    assert (out / "stale.txt").read_text() == "old" and (out / "metrics.json").exists()
    before = (out / "metrics.json").read_text()

    from evgrid import viz

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(viz, "save_gif", broken)
    with pytest.raises(OSError):
        main(["demo", "--scenario", "door", "--out", str(out), "--steps", "2", "--force"])
    assert (out / "metrics.json").read_text() == before  # the previous run is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]  # nothing left beside it
    assert sorted(p.name for p in out.iterdir()) == [
        ".evgrid-manifest.json", "conflict_pairs.png", "frames", "metrics.json", "run.gif",
        "stale.txt",
    ]  # nor inside it


def test_demo_bad_arguments_are_one_line_errors(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "x"), "--steps", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "--steps" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SystemExit):
        main(["demo", "--scenario", "nope"])
    assert "invalid choice" in capsys.readouterr().err


def test_demo_classes_reports_per_class_metrics(tmp_path, capsys):
    out = tmp_path / "classes"
    assert main(["demo", "--scenario", "classes", "--out", str(out), "--steps", "6"]) == 0
    assert len(list((out / "frames").glob("frame_*.png"))) == 6
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenario"] == "classes" and metrics["steps"] == 6
    assert metrics["frame"] == ["free", "human", "robot", "other"]
    assert metrics["classifiers"]["camera"]["confusion"][0] == [0.9, 0.04, 0.06]
    assert list(metrics["methods"]) == list(baselines.CLASS_METHODS)
    for scores in metrics["methods"].values():
        for kind in ("recently_occupied", "recently_free"):  # the issue-3 contract keys stay
            assert set(scores[kind]) >= {"precision", "recall", "f1"}
        assert list(scores["per_class"]) == ["human", "robot", "other", "free"]
        for v in scores["per_class"].values():
            assert set(v) >= {"precision", "recall", "f1", "tp", "fp", "fn"}
        # "free" per class is recently free against "left"
        assert scores["per_class"]["free"] == scores["recently_free"]
    coarse = metrics["methods"]["conflict_pair_coarse"]["per_class"]
    assert sum(coarse[c]["tp"] for c in ("human", "robot", "other")) > 0
    paper = metrics["methods"]["conflict_pair"]["per_class"]
    assert all(paper[c]["tp"] == 0 for c in ("human", "robot", "other"))
    table = capsys.readouterr().out
    assert "conflict_pair_coarse" in table and "per class" in table and "robot" in table
    # one colour per class in the frames: the coarse result shows recently human somewhere
    pixels = np.asarray(Image.open(out / "frames" / "frame_005.png").convert("RGB"))
    assert (pixels == viz.CLASS_RECENT["human"]).all(axis=-1).any()
