"""Every picture the README shows, rendered as ``docs/make_images.py`` makes it, and looked at.

For each: the image is not blank, its size is the one documented (``docs/make_images.py``'s
docstring, and the README for ``evgrid run``'s pictures), and every colour the figure drew has a
legend entry (read back from the figure, :class:`evgrid.viz.FigureRecord`). The run pictures use
a short slice of the shared stationary recording to stay fast.
"""

from __future__ import annotations

import importlib.util
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from evgrid import viz

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")
DATA = REPO.parent / "shared" / "data"
STATIONARY = DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"


def _make_images():
    spec = importlib.util.spec_from_file_location("make_images", REPO / "docs" / "make_images.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


make_images = _make_images()
#: name -> (width, height), as make_images.py's docstring documents them
SIZES = {
    name: (int(w), int(h))
    for name, w, h in re.findall(r"``([\w.]+\.png)`` \((\d+) x (\d+)\)", make_images.__doc__)
}
README_PICTURES = re.findall(r"!\[[^\]]*\]\(docs/images/([^)]+)\)", README)
LOOKED_AT = {"paper_fig2.png", "classes.png", "run_stationary.png", "run_frame.png"}


@pytest.fixture
def records(monkeypatch):
    """What each figure drew, by file name, captured from viz's drawing functions."""
    seen: dict[str, viz.FigureRecord] = {}
    for name in ("save_panels", "save_run_summary", "save_run_gif"):
        original = getattr(viz, name)

        def capture(path, *args, _original=original, **kwargs):
            record = _original(path, *args, **kwargs)
            seen[Path(path).name] = record
            return record

        monkeypatch.setattr(viz, name, capture)
    return seen


def _assert_looks_drawn(path: Path, size: tuple[int, int]) -> np.ndarray:
    with Image.open(path) as image:
        assert image.size == size, f"{path.name}: {image.size}, documented {size}"
        pixels = np.asarray(image.convert("RGB"))
    flat = pixels.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    assert len(colours) >= 8, f"{path.name} has only {len(colours)} colours"
    assert counts.max() < 0.9 * len(flat), f"{path.name} is mostly one colour"
    return pixels


def _assert_legend_complete(record: viz.FigureRecord, name: str) -> None:
    assert record.gaps() == [], f"{name}: colours {record.gaps()} are not in its legend"
    assert record.unexplained == (), f"{name}: {record.unexplained} have no colour bar"
    colours = [c for _, c in record.legend]
    assert len(set(colours)) == len({n for n, _ in record.legend}), f"{name}: a colour twice"


def test_every_readme_picture_is_looked_at_and_documented():
    assert set(README_PICTURES) <= LOOKED_AT, set(README_PICTURES) - LOOKED_AT
    for name in README_PICTURES:
        with Image.open(REPO / "docs" / "images" / name) as image:
            assert image.size == SIZES[name], name  # the committed picture is the documented one


def test_paper_fig2_and_its_caption_agree(tmp_path, records):
    make_images.fig2(tmp_path)
    _assert_looks_drawn(tmp_path / "paper_fig2.png", SIZES["paper_fig2.png"])
    record = records["paper_fig2.png"]
    _assert_legend_complete(record, "paper_fig2.png")
    assert ("moving object (truth)", viz.MOVING) in record.legend
    assert viz.MOVING in record.used
    title = record.titles[0]
    caption = README[README.index("docs/images/paper_fig2.png"):][:700]
    # both say: the panel is cells 2-3, cell 4 is where it goes at t+1
    assert "panel (cells 2-3)" in title and "cell 4" in title and "2-4" not in title
    assert "(cells 2-3)" in caption and "new cell 4" in caption and "light violet" in caption


def test_classes_frames(tmp_path, records):
    make_images.classes(tmp_path)
    _assert_looks_drawn(tmp_path / "classes.png", SIZES["classes.png"])
    record = records["classes.png"]
    _assert_legend_complete(record, "classes.png")
    legend = {c: n for n, c in record.legend}
    # the laser's occupied is its own colour, not "other"'s purple
    assert viz.OBSTACLE in record.used and legend[viz.OBSTACLE].startswith("obstacle")
    assert legend[viz.OCCUPIED] == "other"
    assert "tan" in README[README.index("Colours: human dark red"):][:300]


@pytest.mark.skipif(not STATIONARY.exists(), reason="shared recordings not present")
def test_run_pictures_on_the_stationary_recording(tmp_path, records):
    make_images.run_pictures(tmp_path, max_steps=60)
    summary = _assert_looks_drawn(tmp_path / "run_stationary.png", SIZES["run_stationary.png"])
    frame = _assert_looks_drawn(tmp_path / "run_frame.png", SIZES["run_frame.png"])
    assert SIZES["run_stationary.png"] == viz.SUMMARY_SIZE
    assert SIZES["run_frame.png"] == viz.RUN_FRAME_SIZE
    for size in (viz.SUMMARY_SIZE, viz.RUN_FRAME_SIZE):
        assert f"{size[0]} × {size[1]} px" in README
    for name in ("summary.png", "run.gif"):
        _assert_legend_complete(records[name], name)
    gif = records["run.gif"]
    assert gif.titles[0].startswith("demo_stationary_simple_environment.bag: step 0/59, t = 0.0")
    assert {viz.RECENTLY_OCCUPIED, viz.RECENTLY_FREE, viz.ROBOT} <= set(gif.used)
    # the GIF keeps each legend colour exactly, and the frame shows flags
    assert {viz.UNKNOWN, viz.FREE, viz.OCCUPIED, viz.ROBOT} <= viz.colours_in(frame)
    assert viz.RECENTLY_OCCUPIED in viz.colours_in(frame)
    # a still laser: a marker, not a path; both time lines in the summary
    labels = [n for n, _ in records["summary.png"].legend]
    assert "first sensor (still), heading" in labels and "first sensor's path" not in labels
    assert {"recently occupied cells", "recently free cells"} <= set(labels)
    assert summary.shape[:2] == viz.SUMMARY_SIZE[::-1]


@pytest.mark.parametrize("scenario", ["paper", "classes"])
def test_demo_frames_and_gif(tmp_path, monkeypatch, scenario):
    from evgrid.cli.demo import run_demo

    drawn = []
    render = viz.FrameRenderer.render

    def recorded(self, *args, **kwargs):
        pixels = render(self, *args, **kwargs)
        drawn.append(self.record)
        return pixels

    monkeypatch.setattr(viz.FrameRenderer, "render", recorded)
    out = tmp_path / "demo"
    run_demo(scenario, out, steps=3, seed=0, mode="map", stream=io.StringIO())
    assert len(drawn) == 3
    for record in drawn:
        _assert_legend_complete(record, f"{scenario} frame")
    with Image.open(out / "frames" / "frame_000.png") as png:
        size = png.size
        first = np.asarray(png.convert("RGB"))
    _assert_looks_drawn(out / "frames" / "frame_000.png", size)
    with Image.open(out / "run.gif") as gif:
        assert gif.size == size and gif.n_frames == 3  # full size, no longer halved
        frame = np.asarray(gif.convert("RGB"))
    assert size[0] >= 1280
    for _, colour in drawn[0].legend:
        if (first == colour).all(axis=-1).any():  # what the frame shows, the GIF shows exactly
            assert (frame == colour).all(axis=-1).any(), colour


def test_every_default_output_folder_is_in_help_and_readme():
    def help_of(command):
        code = f"from evgrid.cli import main; main([{command!r}, '--help'])"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env={**os.environ, "COLUMNS": "200"})
        return " ".join(out.stdout.split())

    from evgrid.cli.demo import default_out

    assert default_out("classes") == Path("evgrid-out") / "demo-classes"
    assert "default: evgrid-out/demo-SCENARIO" in help_of("demo")
    assert "`evgrid-out/demo-<scenario>`" in README and "evgrid-out/demo-paper/" in README
    assert "(default: evgrid-run)" in help_of("run")
    assert "`evgrid-run/`" in README
    assert "(default evgrid-out/batch)" in help_of("batch")
    assert "`evgrid-out/batch/`" in README
