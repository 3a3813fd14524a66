"""GridGeometry, alignment, array shifts and the rolling window."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evgrid.errors import GeometryError
from evgrid.grid import GridGeometry, RollingWindow, align, shift_array, unknown_fill

# --- GridGeometry ------------------------------------------------------------------------------


def test_fields_are_normalised():
    g = GridGeometry(resolution=1, shape=(np.int64(3), 4), origin=[1, -2], frame_id="odom")
    assert g.resolution == 1.0 and isinstance(g.resolution, float)
    assert g.shape == (3, 4) and type(g.shape[0]) is int
    assert g.origin == (1.0, -2.0) and isinstance(g.origin, tuple)
    assert (g.height, g.width) == (3, 4)
    assert g.extent == (1.0, 5.0, -2.0, 1.0)
    assert g == GridGeometry(1.0, (3, 4), (1.0, -2.0), "odom")  # hashable, comparable
    assert len({g, GridGeometry(1.0, (3, 4), (1.0, -2.0), "odom")}) == 1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"resolution": 0.0}, "resolution must be finite and > 0"),
        ({"resolution": -0.1}, "resolution must be finite and > 0"),
        ({"resolution": math.nan}, "resolution must be finite and > 0"),
        ({"resolution": "a"}, "resolution must be a number"),
        ({"shape": (3,)}, "shape must be a pair"),
        ({"shape": 3}, "shape must be a pair"),
        ({"shape": (3.0, 4)}, "two integers"),
        ({"shape": (True, 4)}, "two integers"),
        ({"shape": (0, 4)}, ">= 1"),
        ({"origin": (0.0, math.inf)}, "origin must be finite"),
        ({"origin": ("a", 0)}, "origin must be two numbers"),
        ({"frame_id": None}, "frame_id must be a str"),
    ],
)
def test_bad_geometry_is_refused(kwargs, message):
    fields = {"resolution": 0.5, "shape": (3, 4)}
    fields.update(kwargs)
    with pytest.raises(GeometryError, match=message):
        GridGeometry(**fields)


def test_world_to_cell_by_hand():
    g = GridGeometry(resolution=0.5, shape=(4, 6), origin=(-1.0, 2.0))
    # x = 0.2 is 1.2 m right of the origin: column floor(1.2 / 0.5) = 2; y = 2.7: row 1.
    row, col = g.world_to_cell([0.2, -1.0, -1.01, 1.99], [2.7, 2.0, 1.99, 3.99])
    assert row.tolist() == [1, 0, -1, 3] and col.tolist() == [2, 0, -1, 5]
    assert row.dtype == np.int64 and col.dtype == np.int64
    assert g.contains(row, col).tolist() == [True, True, False, True]
    assert g.contains_point([1.99, 2.0], [3.0, 3.0]).tolist() == [True, False]


def test_points_on_boundaries_go_to_the_larger_index_despite_rounding():
    g = GridGeometry(resolution=0.1, shape=(10, 10))
    # 0.3 / 0.1 = 2.9999999999999996 in floating point; the boundary x = 0.3 is column 3's.
    assert 0.3 / 0.1 < 3
    assert g.world_to_cell(0.3, 0.7)[1].item() == 3
    assert g.world_to_cell(0.3, 0.7)[0].item() == 7
    assert g.world_to_cell(0.3 - 1e-6, 0.0)[1].item() == 2


def test_cell_to_world_and_cell_centers():
    g = GridGeometry(resolution=0.5, shape=(2, 3), origin=(1.0, 10.0))
    x, y = g.cell_to_world(1, 2)
    assert (x.item(), y.item()) == (2.25, 10.75)
    xs, ys = g.cell_centers()
    assert xs.shape == ys.shape == (2, 3)
    np.testing.assert_array_equal(xs, [[1.25, 1.75, 2.25]] * 2)
    np.testing.assert_array_equal(ys, [[10.25] * 3, [10.75] * 3])
    rows, cols = g.world_to_cell(xs, ys)
    np.testing.assert_array_equal(rows, np.indices((2, 3))[0])
    np.testing.assert_array_equal(cols, np.indices((2, 3))[1])


def test_centered_at_and_shifted():
    g = GridGeometry.centered_at(3.0, -1.0, resolution=0.5, shape=(4, 5), frame_id="odom")
    assert g.frame_id == "odom" and g.shape == (4, 5)
    x, y = g.cell_to_world(2, 2)
    assert (x.item(), y.item()) == (3.0, -1.0)
    moved = g.shifted(1, -2)
    assert moved.origin == (g.origin[0] - 1.0, g.origin[1] + 0.5)
    assert moved.shape == g.shape and moved.frame_id == "odom"


@settings(max_examples=60, deadline=None)
@given(
    resolution=st.floats(0.01, 2.0),
    ox=st.floats(-100, 100),
    oy=st.floats(-100, 100),
    row=st.integers(-50, 50),
    col=st.integers(-50, 50),
)
def test_cell_centres_map_back_to_their_cells(resolution, ox, oy, row, col):
    g = GridGeometry(resolution, (10, 10), (ox, oy))
    x, y = g.cell_to_world(row, col)
    assert g.world_to_cell(x, y) == (row, col)


# --- align -------------------------------------------------------------------------------------


def test_align_onto_itself_is_a_copy():
    g = GridGeometry(0.5, (3, 4))
    grid = np.arange(12, dtype=np.int8).reshape(3, 4)
    aligned = align(grid, g, g)
    np.testing.assert_array_equal(aligned, grid)
    assert aligned is not grid and aligned.dtype == np.int8


def test_align_by_hand_upsample_and_offset():
    src = GridGeometry(1.0, (2, 2), origin=(0.0, 0.0))
    grid = np.array([[0, 100], [-1, 50]], np.int8)
    # Twice finer, one fine cell to the left and below: fine cell (r, c) has its centre at
    # x = -0.5 + (c + 0.5) / 2, so columns 1, 2 read source column 0, columns 3, 4 column 1.
    dst = GridGeometry(0.5, (5, 6), origin=(-0.5, -0.5))
    out = align(grid, src, dst)
    expected = np.full((5, 6), -1, np.int8)
    expected[1:3, 1:3] = 0
    expected[1:3, 3:5] = 100
    expected[3:5, 1:3] = -1
    expected[3:5, 3:5] = 50
    np.testing.assert_array_equal(out, expected)
    np.testing.assert_array_equal(align(grid, src, dst, fill=7)[0], [7] * 6)


def test_align_downsample_picks_the_cell_under_each_centre():
    src = GridGeometry(0.5, (4, 4))
    grid = np.arange(16, dtype=np.int16).reshape(4, 4)
    out = align(grid, src, GridGeometry(1.0, (2, 2)))
    # Coarse centres (0.5, 0.5), (1.5, 0.5), ... lie on fine corners: the larger index wins.
    np.testing.assert_array_equal(out, [[grid[1, 1], grid[1, 3]], [grid[3, 1], grid[3, 3]]])


def test_align_masses_fills_with_the_vacuous_mass():
    src = GridGeometry(1.0, (1, 1))
    masses = np.array([[[0.0, 0.7, 0.1, 0.2]]])
    out = align(masses, src, GridGeometry(1.0, (1, 2), origin=(-1.0, 0.0)))
    np.testing.assert_array_equal(out, [[[0.0, 0.0, 0.0, 1.0], [0.0, 0.7, 0.1, 0.2]]])
    with pytest.raises(GeometryError, match=r"shape \(4,\)"):
        align(masses, src, src, fill=[1.0, 0.0])


def test_align_equals_shift_array_for_whole_cell_moves():
    rng = np.random.default_rng(0)
    g = GridGeometry(0.25, (7, 9), origin=(1.0, -2.0))
    grid = rng.integers(-1, 101, size=(7, 9)).astype(np.int8)
    for drow, dcol in [(0, 0), (2, -3), (-6, 8), (1, 1)]:
        np.testing.assert_array_equal(
            align(grid, g, g.shifted(drow, dcol)), shift_array(grid, drow, dcol)
        )


def test_align_refuses_other_frames_and_wrong_shapes():
    g = GridGeometry(1.0, (2, 2), frame_id="map")
    with pytest.raises(GeometryError, match="frame 'map' onto frame 'odom'"):
        align(np.zeros((2, 2), np.int8), g, GridGeometry(1.0, (2, 2), frame_id="odom"))
    with pytest.raises(GeometryError, match=r"shape \(3, 2\) but its geometry says \(2, 2\)"):
        align(np.zeros((3, 2), np.int8), g, g)
    with pytest.raises(GeometryError, match=r"\(H, W\) or \(H, W, K\)"):
        align(np.zeros(4), g, g)


# --- shift_array -------------------------------------------------------------------------------


def test_shift_array_by_hand():
    a = np.arange(9, dtype=np.int8).reshape(3, 3)
    # Origin one row up, one column left: new[r, c] = old[r + 1, c - 1].
    np.testing.assert_array_equal(
        shift_array(a, 1, -1), [[-1, 3, 4], [-1, 6, 7], [-1, -1, -1]]
    )
    np.testing.assert_array_equal(shift_array(a, 0, 0), a)
    np.testing.assert_array_equal(shift_array(a, 3, 0), np.full((3, 3), -1))
    np.testing.assert_array_equal(shift_array(a, -1, 5, fill=9), np.full((3, 3), 9))


def test_shift_array_masses_bools_and_in_place():
    masses = np.zeros((2, 2, 4))
    masses[..., 1] = 1.0
    shifted = shift_array(masses, 0, 1)
    np.testing.assert_array_equal(shifted[:, 0], [[0, 1, 0, 0]] * 2)
    np.testing.assert_array_equal(shifted[:, 1], [[0, 0, 0, 1]] * 2)
    flags = np.ones((2, 3), bool)
    np.testing.assert_array_equal(shift_array(flags, -1, 0, fill=False), [[0, 0, 0], [1, 1, 1]])
    rng = np.random.default_rng(1)
    a = rng.random((6, 5, 4))
    expected = shift_array(a, -2, 3)
    out = shift_array(a, -2, 3, out=a)
    assert out is a
    np.testing.assert_array_equal(a, expected)


def test_shift_array_refuses_bad_input():
    with pytest.raises(GeometryError, match="whole number of cells"):
        shift_array(np.zeros((2, 2)), 1.5, 0)
    with pytest.raises(GeometryError, match=r"\(H, W\) or \(H, W, K\)"):
        shift_array(np.zeros(3), 1, 0)
    with pytest.raises(GeometryError, match="out must have shape"):
        shift_array(np.zeros((2, 2)), 1, 0, out=np.zeros((2, 3)))
    assert unknown_fill(np.zeros((1, 1), np.int8)) == -1
    np.testing.assert_array_equal(unknown_fill(np.zeros((1, 1, 8))), [0] * 7 + [1])


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(1, 8),
    cols=st.integers(1, 8),
    drow=st.integers(-10, 10),
    dcol=st.integers(-10, 10),
    seed=st.integers(0, 1000),
)
def test_shift_array_moves_each_world_cell_to_its_new_index(rows, cols, drow, dcol, seed):
    a = np.random.default_rng(seed).integers(0, 100, size=(rows, cols)).astype(np.int8)
    out = shift_array(a, drow, dcol)
    for r in range(rows):
        for c in range(cols):
            inside = 0 <= r + drow < rows and 0 <= c + dcol < cols
            assert out[r, c] == (a[r + drow, c + dcol] if inside else -1)
    back = shift_array(out, -drow, -dcol)
    kept = back != -1
    np.testing.assert_array_equal(back[kept], a[kept])


# --- RollingWindow -----------------------------------------------------------------------------


def test_rolling_window_by_hand():
    window = RollingWindow(GridGeometry.centered_at(0.0, 0.0, resolution=1.0, shape=(5, 5)))
    assert window.geometry.origin == (-2.5, -2.5)
    assert window.recenter(0.4, -0.4) == (0, 0)  # still in the centre cell
    assert window.recenter(2.2, -1.1) == (-1, 2)
    assert window.geometry.origin == (-0.5, -3.5)
    row, col = window.geometry.world_to_cell(2.2, -1.1)
    assert (row.item(), col.item()) == (2, 2)
    assert window.offset == (-1, 2)
    assert window.recenter(0.0, 0.0) == (1, -2)
    assert window.geometry == GridGeometry.centered_at(0.0, 0.0, resolution=1.0, shape=(5, 5))


def test_rolling_window_slack():
    window = RollingWindow(GridGeometry(1.0, (10, 10)), slack_cells=2)
    assert window.recenter(7.5, 5.5) == (0, 0)  # two columns off the centre cell (5, 5)
    assert window.recenter(8.5, 5.5) == (0, 3)
    assert window.geometry.origin == (3.0, 0.0)


def test_rolling_window_refuses_bad_input():
    with pytest.raises(GeometryError, match="GridGeometry"):
        RollingWindow((10, 10))
    with pytest.raises(GeometryError, match="slack_cells must be >= 0"):
        RollingWindow(GridGeometry(1.0, (2, 2)), slack_cells=-1)
    window = RollingWindow(GridGeometry(1.0, (2, 2)))
    with pytest.raises(GeometryError, match="finite"):
        window.recenter(math.nan, 0.0)
    with pytest.raises(GeometryError, match="geometry says"):
        window.shift(np.zeros((3, 3)), 0, 1)


def test_rolling_window_keeps_grids_aligned_along_a_path():
    # Along a random walk, each shift by the window's move equals aligning the previous grid onto
    # the new window (cells keep their world position), and every cell still known holds the
    # value the original grid had at that place in the world.
    rng = np.random.default_rng(2)
    start = GridGeometry.centered_at(0.3, -0.7, resolution=0.1, shape=(21, 31))
    window = RollingWindow(start)
    original = rng.integers(0, 101, size=start.shape).astype(np.int8)
    masses = rng.random(start.shape + (4,))
    shifted, shifted_masses = original, masses
    x, y = 0.3, -0.7
    for _ in range(40):
        x, y = x + rng.normal(0, 0.15), y + rng.normal(0, 0.15)
        previous = window.geometry
        drow, dcol = window.recenter(x, y)
        expected = align(shifted, previous, window.geometry)
        expected_masses = align(shifted_masses, previous, window.geometry)
        shifted = window.shift(shifted, drow, dcol)
        shifted_masses = window.shift(shifted_masses, drow, dcol)
        np.testing.assert_array_equal(shifted, expected)
        np.testing.assert_array_equal(shifted_masses, expected_masses)
        known = shifted != -1
        np.testing.assert_array_equal(
            shifted[known], align(original, start, window.geometry)[known]
        )
        row, col = window.geometry.world_to_cell(x, y)
        assert (row.item(), col.item()) == (10, 15)
    assert window.geometry.origin == start.shifted(*window.offset).origin
