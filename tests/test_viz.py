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


# --------------------------------------------------------------------------------------------
# One colour, one meaning; what a figure drew against its legend
# --------------------------------------------------------------------------------------------


def test_palette_module_is_pure():
    code = "import sys, evgrid.viz.palette; print(sorted({'matplotlib', 'PIL'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_a_palette_refuses_one_colour_for_two_meanings():
    with pytest.raises(ParameterError, match="more than once"):
        viz.Palette(elements=(viz.FREE, viz.UNKNOWN))
    with pytest.raises(ParameterError, match="more than once"):
        viz.Palette(moving=viz.OCCUPIED)
    # unnamed obstacle classes each get their own pair, the first the paper's
    palette = viz.Palette.for_frame(Frame(("free", "car", "bike", "cart")))
    assert palette.elements[1] == viz.OCCUPIED and palette.recent[1] == viz.RECENTLY_OCCUPIED
    assert len(set(palette.elements + palette.recent)) == 8


def test_a_laser_in_a_class_frame_is_drawn_as_an_obstacle_of_unknown_class():
    palette = viz.class_palette(sim.CLASS_FRAME)
    rgb = viz.occupancy_rgb(np.array([[-1, 0, 100]], np.int8), palette)
    assert [tuple(c) for c in rgb[0]] == [viz.UNKNOWN, viz.FREE, viz.OBSTACLE]
    assert viz.OBSTACLE not in palette.elements  # not "other"'s purple
    legend = {c: n for n, c in palette.legend(sensor_grids=True)}
    assert legend[viz.OBSTACLE].startswith("obstacle") and legend[viz.OCCUPIED] == "other"
    # the binary frame keeps purple for a sensor's occupied, and names the truth's light violet
    binary = viz.Palette()
    assert tuple(viz.occupancy_rgb(np.array([[100]], np.int8), binary)[0, 0]) == viz.OCCUPIED
    assert ("moving object (truth)", viz.MOVING) in binary.legend(truth=True)
    assert viz.MOVING not in dict(binary.legend()).values()


def test_colours_in_and_legend_gaps():
    image = np.zeros((2, 2, 3), np.uint8)
    image[0, 0] = viz.MOVING
    assert viz.colours_in(image) == {viz.FREE, viz.MOVING}
    assert viz.legend_gaps(viz.colours_in(image), viz.Palette().legend()) == [viz.MOVING]
    assert viz.legend_gaps(viz.colours_in(image), viz.Palette().legend(truth=True)) == []


def _paper_truth_panel():
    sc = sim.scenario("paper")
    keep = {}

    def on_step(record):
        keep["truth"] = viz.truth_rgb(record.sim.truth)

    from evgrid.evaluation import evaluate

    evaluate(sc, steps=sc.key_steps["t"] + 1, on_step=on_step)
    return sc, keep["truth"]


def test_a_figure_records_a_colour_its_legend_misses(tmp_path):
    sc, truth = _paper_truth_panel()
    assert viz.MOVING in viz.colours_in(truth)
    view = viz.view_of(sc)
    record = viz.save_panels(tmp_path / "a.png", [[truth]], [["truth"]], view,
                             legend=viz.Palette().legend(), label_panels=(0,))
    assert record.gaps() == [viz.MOVING]  # the old legend: light violet unexplained
    record = viz.save_panels(tmp_path / "b.png", [[truth]], [["truth"]], view,
                             legend=viz.Palette().legend(truth=True), label_panels=(0,))
    assert record.gaps() == []
    labels = [n for n, _ in record.legend]
    assert "robot (sensors)" in labels and "scored cells (both sensors see)" in labels
    assert record.size == Image.open(tmp_path / "b.png").size
    # outside the window a colour does not count: an all-cyan grid with a free window
    window = np.zeros_like(truth)
    window[:] = viz.RECENTLY_OCCUPIED
    r, c = sc.key_cells["1"]
    window[r - 2:r + 3, c - 2:c + 3] = viz.FREE
    x, y = (float(v) for v in sc.geometry.cell_to_world(r, c))
    small = viz.View(extent=view.extent, window=(x - 0.1, x + 0.1, y - 0.1, y + 0.1))
    record = viz.save_panels(tmp_path / "c.png", [[window]], [["w"]], small)
    assert record.used == (viz.FREE,)


def test_a_colour_mapped_image_needs_a_colour_bar():
    plt = viz._backend._pyplot()
    fig, ax = plt.subplots()
    try:
        ax.imshow(np.arange(4.0).reshape(2, 2), cmap="viridis")
        assert viz.record_of(fig).unexplained
        fig.colorbar(ax.get_images()[0], ax=ax, label="counts")
        record = viz.record_of(fig)
        assert record.unexplained == () and record.colourbars == ("counts",)
    finally:
        plt.close(fig)


# --------------------------------------------------------------------------------------------
# evgrid run's pictures, with synthetic tracks
# --------------------------------------------------------------------------------------------


def _run_step(k: int, pose=(1.0, 2.0, 0.5)) -> viz.RunStep:
    state = np.zeros((60, 80), np.int8)
    state[:, :5] = -1
    state[30, 40] = 1
    ro = np.zeros(state.shape, bool)
    ro[30, 40] = True
    rf = np.zeros(state.shape, bool)
    rf[30, 41] = True
    state[30, 41] = 0
    return viz.RunStep(k, 100.0 + 0.1 * k, state, ro, rf, (0.0, 4.0, 0.0, 3.0), np.array(pose))


def test_track_records_in_any_of_the_documented_forms():
    from types import SimpleNamespace

    table = viz._marks._track_table
    structured = np.array([(3, 1.0, 2.0, 0.5, 0.0)],
                          dtype=[("id", int), ("x", float), ("y", float), ("vx", float),
                                 ("vy", float)])
    forms = [
        structured,
        np.array([[3, 1.0, 2.0, 0.5, 0.0]]),
        [{"id": 3, "x": 1.0, "y": 2.0, "vx": 0.5, "vy": 0.0}],
        [SimpleNamespace(id=3, x=1.0, y=2.0, vx=0.5, vy=0.0)],
    ]
    for form in forms:
        ids, xy, v = table(form)
        assert ids.tolist() == [3] and xy.tolist() == [[1.0, 2.0]] and v.tolist() == [[0.5, 0.0]]
    assert table([])[0].shape == (0,)
    with pytest.raises(ParameterError, match="needs id"):
        table([{"id": 1, "x": 0.0}])
    with pytest.raises(ParameterError, match=r"\(K, 5\)"):
        table(np.zeros((2, 4)))
    with pytest.raises(ParameterError, match="finite"):
        table(np.array([[1, np.nan, 0, 0, 0]]))


def test_run_frame_has_title_legend_scale_pose_and_tracks():
    renderer = viz.RunRenderer(recording="rec.bag", frame_id="odom", n_steps=10, first_stamp=100.0,
                               tracks=True)
    try:
        bare = renderer.render(_run_step(4))
        tracks = np.array([[7, 2.5, 1.5, 0.6, 0.3]])
        pixels = renderer.render(_run_step(4), tracks)
        record = renderer.record
        texts = [t.get_text() for t in renderer.ax.texts]
        title = renderer.title.get_text()
        to_pixel = renderer.ax.transData.transform
        height = pixels.shape[0]
    finally:
        renderer.close()
    assert pixels.shape == (viz.RUN_FRAME_SIZE[1], viz.RUN_FRAME_SIZE[0], 3) == bare.shape
    assert title == "rec.bag: step 4/9, t = 0.4 s"
    assert record.gaps() == [] and record.unexplained == ()
    assert {viz.TRACK, viz.ROBOT, viz.RECENTLY_OCCUPIED, viz.RECENTLY_FREE} <= set(record.used)
    labels = [n for n, _ in record.legend]
    assert "first sensor: pose, heading" in labels and any("track" in n for n in labels)
    assert "7" in texts  # the track's id
    # the track's ring and the middle of its velocity arrow are white; without tracks they are not
    for x, y in ((2.5, 1.5), (2.5 + 0.3, 1.5 + 0.15)):
        px, py = to_pixel((x, y))
        r, c = int(height - py + 0.5), int(px + 0.5)
        near = pixels[r - 6:r + 7, c - 6:c + 7].reshape(-1, 3)
        assert (near == viz.TRACK).all(axis=1).any(), (x, y)
        assert not (bare[r - 6:r + 7, c - 6:c + 7].reshape(-1, 3) == viz.TRACK).all(axis=1).any()


def _moved(step: viz.RunStep, dx: float) -> viz.RunStep:
    x0, x1, y0, y1 = step.extent
    return viz.RunStep(step.step, step.stamp, step.state, step.recently_occupied,
                       step.recently_free, (x0 + dx, x1 + dx, y0, y1), step.pose + (dx, 0, 0))


def test_a_reused_renderer_draws_what_a_fresh_one_draws():
    # The renderer keeps the pixels of the texts around the map (tick and axis labels) and
    # copies them where a text repeats; every frame must still be the one a renderer that has
    # drawn nothing before draws: a standing window (every label repeats), a window moved by a
    # fraction of a tick (new places), and back (the kept pixels again)
    steps = [_run_step(1), _run_step(2), _moved(_run_step(3), 0.37), _run_step(4),
             _moved(_run_step(5), 0.37), _moved(_run_step(6), 1.0)]
    tracks = [None, np.array([[7, 2.5, 1.5, 0.6, 0.3]]), None, None, None, None]

    def renderer():
        return viz.RunRenderer(recording="rec.bag", frame_id="odom", n_steps=10,
                               first_stamp=100.0, tracks=True)

    reused = renderer()
    try:
        frames = [reused.render(s, t) for s, t in zip(steps, tracks)]
        kept = len(reused._texts._kept)
    finally:
        reused.close()
    for step, track, frame in zip(steps, tracks, frames):
        fresh = renderer()
        try:
            np.testing.assert_array_equal(frame, fresh.render(step, track))
        finally:
            fresh.close()
    # kept: the tick labels of the three places the window stood, the two axis labels once
    assert 0 < kept < 6 * 16


def test_save_run_gif_with_tracks(tmp_path):
    steps = [_run_step(k) for k in range(3)]
    tracks = [np.array([[1, 2.0, 1.0, 0.5, 0.0]]), np.zeros((0, 5)),
              [{"id": 1, "x": 2.1, "y": 1.0, "vx": 0.5, "vy": 0.1}]]
    record = viz.save_run_gif(tmp_path / "run.gif", steps, recording="r", frame_id="map",
                              tracks=tracks)
    assert record.gaps() == [] and viz.TRACK in record.used
    with Image.open(tmp_path / "run.gif") as gif:
        assert gif.n_frames == 3 and gif.size == viz.RUN_FRAME_SIZE
        gif.seek(1)
        frame = np.asarray(gif.convert("RGB"))
    # the fixed GIF palette keeps every legend colour exact
    present = viz.colours_in(frame)
    assert {viz.UNKNOWN, viz.FREE, viz.OCCUPIED, viz.RECENTLY_FREE, viz.RECENTLY_OCCUPIED,
            viz.ROBOT} <= present
    with pytest.raises(ParameterError, match="one entry per step"):
        viz.save_run_gif(tmp_path / "x.gif", steps, recording="r", frame_id="map",
                         tracks=tracks[:2])


def _summary(tmp_path, name, trajectory, tracks=None):
    canvas = np.full((40, 60), -1, np.int8)
    canvas[5:35, 10:50] = 0
    canvas[20, 10:50] = 1
    counts = np.zeros(canvas.shape, np.int32)
    counts[10:14, 20:24] = np.arange(16).reshape(4, 4)
    n = len(trajectory)
    return viz.save_run_summary(
        tmp_path / name, canvas_state=canvas, flag_counts=counts, extent=(0.0, 3.0, 0.0, 2.0),
        stamps=np.arange(n) * 0.1, occupied_flags=np.full(n, 5), free_flags=np.full(n, 5),
        objects_xy=np.array([[1.0, 1.0], [1.2, 1.1]]), objects_stamp=np.array([0.0, 0.3]),
        trajectory=trajectory, title="t", frame_id="map", tracks=tracks,
    )


def test_summary_shows_a_still_sensor_as_a_marker_and_a_moving_one_as_a_path(tmp_path):
    still = _summary(tmp_path, "still.png", np.tile([0.5, 1.0, 0.0], (5, 1)))
    moving = _summary(tmp_path, "moving.png", np.column_stack(
        [np.linspace(0.5, 2.5, 5), np.full(5, 1.0), np.zeros(5)]))
    for record, name in ((still, "still.png"), (moving, "moving.png")):
        assert record.size == viz.SUMMARY_SIZE == Image.open(tmp_path / name).size
        assert record.gaps() == [] and record.unexplained == ()
        assert set(record.colourbars) == {"steps flagged recently occupied", "object seen at [s]"}
    assert "first sensor (still), heading" in [n for n, _ in still.legend]
    assert {"first sensor's path", "start", "end"} <= {n for n, _ in moving.legend}
    # both time lines drawn, each in its own plot, each in the legend
    cyan, orange = (tuple(int(v * 0.8) for v in c) for c in (viz.RECENTLY_OCCUPIED,
                                                              viz.RECENTLY_FREE))
    assert {cyan, orange} <= set(still.used)
    assert ("recently occupied cells", cyan) in still.legend
    assert ("recently free cells", orange) in still.legend


def test_summary_draws_tracks_with_ids(tmp_path):
    trajectory = np.tile([0.5, 1.0, 0.0], (3, 1))
    tracks = [np.array([[4, 1.0, 1.0, 0.5, 0.0]]), np.array([[4, 1.05, 1.0, 0.5, 0.0]]),
              np.array([[4, 1.1, 1.0, 0.5, 0.0], [9, 2.0, 0.5, 0.0, 0.0]])]
    record = _summary(tmp_path, "tracks.png", trajectory, tracks)
    assert record.gaps() == [] and viz.TRACK in record.used
    assert any("track" in n for n, _ in record.legend)
    with pytest.raises(ParameterError, match="one entry per step"):
        _summary(tmp_path, "bad.png", trajectory, tracks[:1])


def test_run_pictures_take_the_trackers_records(tmp_path):
    from evgrid.tracks import Track

    steps = [_run_step(k) for k in range(2)]
    tracks = [[Track(5, 2.0, 1.0, 0.4, 0.2, 3, 3, 0, True)],
              [Track(5, 2.04, 1.02, 0.4, 0.2, 4, 4, 0, True)]]
    record = viz.save_run_gif(tmp_path / "run.gif", steps, recording="r", frame_id="map",
                              tracks=tracks)
    assert record.gaps() == [] and viz.TRACK in record.used
    ids, xy, v = viz._marks._track_table(tracks[1])
    assert ids.tolist() == [5] and xy.tolist() == [[2.04, 1.02]] and v.tolist() == [[0.4, 0.2]]


def test_a_large_window_keeps_every_flag_in_blocks():
    state = np.zeros((1201, 1000), np.int8)
    state[:, :100] = -1
    ro = np.zeros(state.shape, bool)
    rf = np.zeros(state.shape, bool)
    state[700, 500] = 1
    ro[700, 500] = True  # one recently occupied cell
    rf[10, 990] = True  # one recently free cell
    state[1200, 999] = 1  # one occupied cell in the last, padded block
    step = viz.RunStep(0, 0.0, state, ro, rf, (0.0, 50.0, 0.0, 60.05))
    assert step.state.shape == (401, 334)  # stride 3 = ceil(1201 / 576)
    assert max(step.state.shape) <= viz.RUN_MAX_CELLS
    assert step.recently_occupied.sum() == 1 and step.recently_occupied[233, 166]
    assert step.recently_free.sum() == 1 and step.recently_free[3, 330]
    assert step.state[233, 166] == 1 and step.state[3, 330] == 0 and step.state[400, 333] == 1
    assert step.state[0, 0] == -1 and step.state[0, 40] == 0  # cols 120-122: free
    # the padded blocks widen the extent by whole cells
    assert step.extent == pytest.approx((0.0, 50.0 * 1002 / 1000, 0.0, 60.05 * 1203 / 1201))
    small = viz.RunStep(0, 0.0, state[:500, :500], ro[:500, :500], rf[:500, :500], (0, 1, 0, 1))
    assert small.state.shape == (500, 500)  # cell by cell
