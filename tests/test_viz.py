"""Pictures: colours, orientation, files, and that only evgrid.viz imports matplotlib."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from evgrid import sim, viz
from evgrid.belief import Frame
from evgrid.errors import ParameterError
from evgrid.thresholds import paper_thresholds


def test_state_rgb_uses_the_paper_colours():
    state = np.array([[-1, 0, 1], [0, 1, -1]], np.int8)
    dynamic = np.array([[False, False, False], [True, True, True]])
    rgb = viz.state_rgb(state, dynamic)
    assert rgb.shape == (2, 3, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 0]) == viz.UNKNOWN == (128, 128, 128)
    assert tuple(rgb[0, 1]) == viz.FREE == (0, 0, 0)
    assert tuple(rgb[0, 2]) == viz.OCCUPIED
    assert tuple(rgb[1, 0]) == viz.RECENTLY_FREE
    assert tuple(rgb[1, 1]) == viz.RECENTLY_OCCUPIED == (0, 255, 255)
    assert tuple(rgb[1, 2]) == viz.UNKNOWN  # a dynamic flag on an unknown cell cannot show


def test_palette_for_a_larger_frame_gives_each_class_a_colour():
    frame = Frame(("free", "human", "robot", "other"))
    palette = viz.Palette.for_frame(
        frame, colors={"human": (200, 0, 0)}, recent={"human": (255, 80, 80)}
    )
    state = np.array([[1, 2, 3]], np.int8)
    rgb = viz.state_rgb(state, np.array([[True, False, False]]), palette)
    assert tuple(rgb[0, 0]) == (255, 80, 80) and tuple(rgb[0, 1]) == viz.OCCUPIED
    assert [name for name, _ in palette.legend()][:5] == [
        "unknown",
        "free",
        "human",
        "robot",
        "other",
    ]
    with pytest.raises(ParameterError):
        viz.state_rgb(np.array([[4]], np.int8), np.array([[False]]), palette)
    with pytest.raises(ParameterError):
        viz.Palette(elements=(viz.FREE,), recent=(), names=("free",))


def test_occupancy_and_truth_rgb():
    rgb = viz.occupancy_rgb(np.array([[-1, 0, 100, 50]], np.int8))
    assert tuple(rgb[0, 0]) == viz.UNKNOWN and tuple(rgb[0, 1]) == viz.FREE
    assert tuple(rgb[0, 2]) == viz.OCCUPIED and tuple(rgb[0, 3]) == (64, 0, 64)
    static = np.array([[True, False, False, False, False]])
    truth = sim.ground_truth(
        static,
        [np.array([[False, True, True, False, False]])],
        [np.array([[False, False, True, True, False]])],
    )
    colours = [tuple(c) for c in viz.truth_rgb(truth)[0]]
    assert colours == [viz.OCCUPIED, viz.RECENTLY_OCCUPIED, viz.MOVING, viz.RECENTLY_FREE, viz.FREE]


def test_save_png_draws_y_up(tmp_path):
    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[0, 0] = viz.RECENTLY_OCCUPIED  # row 0 = smallest y: bottom-left of the picture
    viz.save_png(tmp_path / "g.png", rgb, scale=2)
    img = np.asarray(Image.open(tmp_path / "g.png").convert("RGB"))
    assert img.shape == (4, 6, 3)
    assert tuple(img[-1, 0]) == viz.RECENTLY_OCCUPIED and tuple(img[0, 0]) == viz.FREE
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind


def test_gif_has_every_frame(tmp_path):
    frames = [np.full((8, 8, 3), v, np.uint8) for v in (0, 120, 255)]
    viz.save_gif(tmp_path / "a.gif", frames, fps=5)
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 3 and im.info["duration"] == 200 and im.info.get("loop") == 0
    with pytest.raises(ParameterError):
        viz.save_gif(tmp_path / "b.gif", [])


def test_panels_and_conflict_pair_plot(tmp_path):
    sc = sim.scenario("paper")
    view = viz.view_of(sc)
    assert [t for t, *_ in view.labels] == ["1", "2", "3", "4"]
    h, w = sc.geometry.shape
    panel = np.zeros((h, w, 3), np.uint8)
    renderer = viz.FrameRenderer(
        [["a", "b"]], view, legend=viz.Palette().legend(), label_panels=(1,)
    )
    try:
        pixels = renderer.render([panel, panel], title="x")
        again = renderer.render([panel, panel + 255], title="y")
    finally:
        renderer.close()
    assert pixels.ndim == 3 and pixels.shape == again.shape and not np.array_equal(pixels, again)
    viz.save_panels(tmp_path / "p.png", [[panel, panel]], [["a", "b"]], view, title="t")
    assert Image.open(tmp_path / "p.png").size[0] > 300
    traces = {"1": np.zeros((5, 3, 2)), "4": np.ones((5, 3, 2)) * -0.5}
    samples = {
        "entered": np.array([[-0.8, -0.9]]),
        "left": np.zeros((0, 2)),
        "other": np.zeros((3, 2)),
    }
    viz.plot_conflict_pairs(
        tmp_path / "c.png", traces, samples, paper_thresholds(0.2), dt=0.2, key_steps={"t": 2}
    )
    viz.plot_conflict_pairs(tmp_path / "d.png", {}, samples, paper_thresholds(0.2))
    assert Image.open(tmp_path / "c.png").size == (1200, 550)
    assert (tmp_path / "d.png").stat().st_size > 1000


def test_only_viz_imports_matplotlib():
    code = (
        "import sys, evgrid, evgrid.sim, evgrid.metrics, evgrid.baselines, evgrid.evaluation, "
        "evgrid.cli; evgrid.cli.build_parser(); print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_class_palette_colours_are_distinct_and_documented():
    frame = sim.CLASS_FRAME
    palette = viz.class_palette(frame)
    colours = [palette.unknown, *palette.elements, *palette.recent, viz.ROBOT]
    assert len(set(colours)) == len(colours)
    # "other" keeps the paper's occupied pair, free the binary pair
    assert palette.elements[3] == viz.OCCUPIED and palette.recent[3] == viz.RECENTLY_OCCUPIED
    assert palette.elements[0] == viz.FREE and palette.recent[0] == viz.RECENTLY_FREE
    assert palette.elements[1] == viz.CLASS_COLORS["human"] == (170, 30, 30)
    assert palette.recent[2] == viz.CLASS_RECENT["robot"] == (60, 225, 60)
    labels = viz.labels_rgb(np.array([[-1, 0, 1, 2, 3]], np.int8), palette)
    assert [tuple(c) for c in labels[0]] == [palette.unknown, *palette.elements]


def test_truth_rgb_by_class():
    palette = viz.class_palette(sim.CLASS_FRAME)
    static = np.array([[True, False, False, False, False, False]])
    before = [np.zeros((1, 6), bool), np.array([[0, 0, 0, 1, 1, 0]], bool)]  # robot, person
    now = [np.array([[0, 1, 0, 0, 0, 0]], bool), np.array([[0, 0, 0, 0, 1, 1]], bool)]
    truth = sim.ground_truth(static, now, before, kinds=("robot", "human"))
    colours = [tuple(c) for c in viz.truth_rgb(truth, palette)[0]]
    assert colours == [
        viz.OCCUPIED,  # static: "other"
        viz.CLASS_RECENT["robot"],  # the robot has just entered
        viz.FREE,
        viz.RECENTLY_FREE,  # the person left it
        viz.CLASS_COLORS["human"],  # still the person
        viz.CLASS_RECENT["human"],  # the person has just entered
    ]
