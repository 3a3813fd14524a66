"""Laser scans and the inverse sensor model: hand-made scans, the reference twin, properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference_raycast import reference_scan_to_grid, segment_crosses_cells

from evgrid.errors import GeometryError, InputFormatError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan, SilentBeams, dropout_limits, scan_to_grid, scan_to_points

U, F, OCC = -1, 0, 100  # unknown, free, occupied (nav_msgs/OccupancyGrid values)


def one_beam(r, *, angle=0.0, range_min=0.1, range_max=20.0):
    return Scan(np.array([r]), angle_min=angle, angle_increment=0.01, range_min=range_min,
                range_max=range_max)


# Cell (row, col) spans x in [col, col + 1) and y in [row, row + 1).
UNIT = GridGeometry(resolution=1.0, shape=(3, 6))


# --- Scan --------------------------------------------------------------------------------------


def test_scan_fields_are_normalised_and_read_only():
    source = [1.0, 2.0, np.nan]
    scan = Scan(source, angle_min=-1, angle_increment=0.5, range_min=0, range_max=4, stamp=3,
                frame_id="laser")
    assert scan.ranges.dtype == np.float64 and scan.ranges.shape == (3,)
    assert isinstance(scan.angle_min, float) and isinstance(scan.stamp, float)
    source[0] = 9.0
    assert scan.ranges[0] == 1.0
    with pytest.raises(ValueError):
        scan.ranges[0] = 5.0
    np.testing.assert_allclose(scan.angles, [-1.0, -0.5, 0.0])
    assert scan.angle_max == 0.0 and scan.n_beams == 3


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"ranges": np.ones((2, 2))}, "1-D"),
        ({"ranges": ["a"]}, "numbers"),
        ({"angle_increment": 0.0}, "non-zero"),
        ({"angle_min": math.nan}, "angle_min must be finite"),
        ({"angle_increment": math.inf}, "angle_increment must be finite"),
        ({"range_min": -0.1}, "range_min must be >= 0"),
        ({"range_max": 0.1}, "range_max must be > range_min"),
        ({"range_max": math.inf}, "range_max must be finite"),
        ({"stamp": math.nan}, "stamp must be finite"),
        ({"frame_id": 3}, "frame_id"),
    ],
)
def test_scan_refuses_malformed_fields(kwargs, message):
    fields = {"ranges": np.ones(3), "angle_min": 0.0, "angle_increment": 0.1,
              "range_min": 0.1, "range_max": 5.0}
    fields.update(kwargs)
    with pytest.raises(InputFormatError, match=message):
        Scan(**fields)


def test_returns_follow_rep_117():
    scan = Scan([1.0, np.nan, np.inf, -np.inf, 0.05, 5.0, 6.0, 4.0], angle_min=0.0,
                angle_increment=0.1, range_min=0.1, range_max=5.0)
    assert scan.returns().tolist() == [True, False, False, False, False, False, False, True]
    assert scan.returns(max_range=2.0).tolist() == [True] + [False] * 7


# --- hand-made scans ---------------------------------------------------------------------------


def test_single_beam_along_x():
    # Sensor at the centre of cell (1, 0); the return at x = 3.7 lies in column 3.
    grid = scan_to_grid(one_beam(3.2), UNIT, (0.5, 1.5, 0.0))
    expected = np.full((3, 6), U, np.int8)
    expected[1, :3] = F
    expected[1, 3] = OCC
    np.testing.assert_array_equal(grid, expected)
    assert grid.dtype == np.int8


def test_single_beam_along_minus_x_and_along_y():
    grid = scan_to_grid(one_beam(2.7), UNIT, (4.5, 1.5, math.pi))  # return at x = 1.8
    assert grid[1].tolist() == [U, OCC, F, F, F, U]
    assert (grid[[0, 2]] == U).all()
    grid = scan_to_grid(one_beam(1.6), UNIT, (2.5, 0.5, math.pi / 2))  # return at y = 2.1
    assert grid[:, 2].tolist() == [F, F, OCC]
    assert (np.delete(grid, 2, axis=1) == U).all()


def test_slanted_beam_worked_by_hand():
    # From (0.5, 0.5) along slope 1/2 to (5.3, 2.9): y = 0.5 + (x - 0.5) / 2 crosses
    # x = 1, 2, 3, 4, 5 at y = 0.75, 1.25, 1.75, 2.25, 2.75, so column 0 holds row 0,
    # column 1 rows 0 and 1, column 2 row 1, column 3 rows 1 and 2, column 4 row 2, and the
    # return (5.3, 2.9) is in cell (2, 5).
    geometry = GridGeometry(resolution=1.0, shape=(4, 7))
    scan = one_beam(math.hypot(4.8, 2.4), angle=math.atan2(1.0, 2.0))
    grid = scan_to_grid(scan, geometry, (0.5, 0.5, 0.0))
    free = {(0, 0), (0, 1), (1, 1), (1, 2), (1, 3), (2, 3), (2, 4)}
    assert set(map(tuple, np.argwhere(grid == F))) == free
    assert set(map(tuple, np.argwhere(grid == OCC))) == {(2, 5)}


def test_diagonal_beam_through_cell_corners():
    # Through the corners (1, 1), (2, 2), (3, 3): the diagonal cells are free, and rounding may
    # add at most one of the two cells that touch the beam only at each corner.
    geometry = GridGeometry(resolution=1.0, shape=(5, 5))
    scan = one_beam(3.2 * math.sqrt(2.0), angle=math.pi / 4)
    grid = scan_to_grid(scan, geometry, (0.5, 0.5, 0.0))
    assert [grid[k, k] for k in range(5)] == [F, F, F, OCC, U]
    side = {tuple(c) for c in np.argwhere(grid == F)} - {(0, 0), (1, 1), (2, 2)}
    assert all(abs(r - c) == 1 for r, c in side)
    assert len(side) <= 3 and len({min(r, c) for r, c in side}) == len(side)


def test_beam_along_a_cell_boundary_frees_the_larger_index_side():
    # y = 1.0 exactly: the documented tie rule (floor) puts the beam in row 1.
    grid = scan_to_grid(one_beam(2.2), UNIT, (0.5, 1.0, 0.0))
    assert grid[1].tolist() == [F, F, OCC, U, U, U]
    assert (grid[[0, 2]] == U).all()


def test_return_on_a_cell_boundary_is_in_the_larger_index_cell():
    grid = scan_to_grid(one_beam(2.5), UNIT, (0.5, 1.5, 0.0))  # return at x = 3.0 exactly
    assert grid[1].tolist() == [F, F, F, OCC, U, U]


@pytest.mark.parametrize("r", [np.nan, -np.inf, 0.05, 0.0])
def test_no_measurement_too_close_and_invalid_beams_contribute_nothing(r):
    # NaN: no measurement; -inf: closer than range_min; 0.05 and 0 < range_min = 0.1: invalid.
    grid = scan_to_grid(one_beam(r), UNIT, (0.5, 1.5, 0.0))
    assert (grid == U).all()


@pytest.mark.parametrize("r", [np.inf, 3.2, 50.0])
def test_no_return_clears_up_to_range_max(r):
    # +inf, r == range_max and r > range_max all mean no return within range_max = 3.2:
    # free up to x = 0.5 + 3.2 = 3.7 (column 3), nothing occupied.
    grid = scan_to_grid(one_beam(r, range_max=3.2), UNIT, (0.5, 1.5, 0.0))
    assert grid[1].tolist() == [F, F, F, F, U, U]
    assert (grid[[0, 2]] == U).all()


def test_no_return_ignore_drops_the_beam():
    grid = scan_to_grid(one_beam(np.inf), UNIT, (0.5, 1.5, 0.0), no_return="ignore")
    assert (grid == U).all()


def test_max_range_caps_the_beams():
    pose = (0.5, 1.5, 0.0)
    # 3.0 > max_range 2.2: no return, free up to x = 2.7 (column 2).
    grid = scan_to_grid(one_beam(3.0), UNIT, pose, max_range=2.2)
    assert grid[1].tolist() == [F, F, F, U, U, U]
    grid = scan_to_grid(one_beam(2.0), UNIT, pose, max_range=2.2)
    assert grid[1].tolist() == [F, F, OCC, U, U, U]
    # A cap above range_max changes nothing.
    np.testing.assert_array_equal(
        scan_to_grid(one_beam(np.inf, range_max=3.2), UNIT, pose, max_range=100.0),
        scan_to_grid(one_beam(np.inf, range_max=3.2), UNIT, pose),
    )


def test_occupied_wins_over_free_whatever_the_beam_order():
    # Two beams in (almost) the same direction: one returns in column 2, the other passes through
    # it and returns in column 4.
    for ranges in ([2.0, 4.0], [4.0, 2.0]):
        scan = Scan(ranges, angle_min=0.0, angle_increment=1e-9, range_min=0.1, range_max=20.0)
        grid = scan_to_grid(scan, UNIT, (0.5, 1.5, 0.0))
        assert grid[1].tolist() == [F, F, OCC, F, OCC, U]


def test_sensor_outside_the_grid_and_returns_outside_it():
    grid = scan_to_grid(one_beam(4.0), UNIT, (-2.5, 1.5, 0.0))  # enters at x = 0, returns at 1.5
    assert grid[1].tolist() == [F, OCC, U, U, U, U]
    grid = scan_to_grid(one_beam(np.inf), UNIT, (-2.5, 1.5, 0.0))  # crosses the whole grid
    assert grid[1].tolist() == [F] * 6
    grid = scan_to_grid(one_beam(10.0), UNIT, (0.5, 1.5, 0.0))  # returns beyond the grid
    assert grid[1].tolist() == [F] * 6
    grid = scan_to_grid(one_beam(10.0), UNIT, (-2.5, 1.5, math.pi))  # points away
    assert (grid == U).all()
    grid = scan_to_grid(one_beam(10.0), UNIT, (-2.5, 5.5, 0.0))  # passes above
    assert (grid == U).all()


def test_return_at_the_sensor_with_range_min_zero():
    grid = scan_to_grid(one_beam(0.0, range_min=0.0), UNIT, (0.5, 1.5, 0.0))
    assert grid[1, 0] == OCC and (grid == U).sum() == 17


def test_origin_and_resolution_are_used():
    geometry = GridGeometry(resolution=0.5, shape=(3, 6), origin=(-1.0, 2.0))
    # Sensor (0.25, 2.75) is cell (1, 2); the return at x = 1.25 is column 4.
    grid = scan_to_grid(one_beam(1.0), geometry, (0.25, 2.75, 0.0))
    assert grid[1].tolist() == [U, U, F, F, OCC, U]


def test_negative_angle_increment():
    scan = Scan([1.6, 2.2, 0.6], angle_min=math.pi / 2, angle_increment=-math.pi / 2,
                range_min=0.1, range_max=20.0)
    grid = scan_to_grid(scan, GridGeometry(1.0, (3, 4)), (0.5, 1.5, 0.0))
    # up to y = 3.1 (outside), right to x = 2.7, down to y = 0.9
    expected = np.array([[OCC, U, U, U], [F, F, OCC, U], [F, U, U, U]], np.int8)
    np.testing.assert_array_equal(grid, expected)


@pytest.mark.parametrize(
    ("call", "error", "message"),
    [
        (lambda s, g: scan_to_grid(s.ranges, g, (0, 0, 0)), InputFormatError, "Scan"),
        (lambda s, g: scan_to_grid(s, (3, 6), (0, 0, 0)), GeometryError, "GridGeometry"),
        (lambda s, g: scan_to_grid(s, g, (0, np.nan, 0)), GeometryError, "finite"),
        (lambda s, g: scan_to_grid(s, g, (0, 0)), GeometryError, "x, y, yaw"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), max_range=0), ParameterError, "max_range"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), max_range=np.inf), ParameterError, "finite"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), no_return="clear"), ParameterError, "free"),
        (lambda s, g: scan_to_points(s, (0, 0, np.inf)), GeometryError, "finite"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), hit_margin=-1), ParameterError, "hit_margin"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), no_return_range=np.nan), ParameterError,
         "no_return_range"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), grazing_angle=91), ParameterError,
         "must be in"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), hit_margin=np.inf), ParameterError, "finite"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), grazing_angle="x"), ParameterError, "number"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), silent=[True, False]), InputFormatError,
         "one flag per beam"),
        (lambda s, g: scan_to_grid(s, g, (0, 0, 0), end_pose=(0, 0, np.nan)), GeometryError,
         "finite"),
    ],
)
def test_bad_arguments_are_refused(call, error, message):
    with pytest.raises(error, match=message):
        call(one_beam(1.0), UNIT)


# --- scan_to_points ----------------------------------------------------------------------------


def test_scan_to_points_keeps_returns_only():
    scan = Scan([1.0, np.nan, np.inf, 0.01, 5.0, 2.0], angle_min=0.0,
                angle_increment=math.pi / 2, range_min=0.1, range_max=4.0)
    # Beams 0 (angle 0, r 1) and 5 (angle 5 pi / 2, r 2) survive; the pose turns them by pi / 2.
    points = scan_to_points(scan, (1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(points, [[1.0, 3.0], [-1.0, 2.0]], atol=1e-12)
    assert scan_to_points(scan, max_range=1.5).shape == (1, 2)
    assert scan_to_points(Scan([np.nan], 0.0, 0.1, 0.1, 4.0)).shape == (0, 2)


# --- against the reference twin ----------------------------------------------------------------


def random_case(rng):
    rows, cols = (int(n) for n in rng.integers(1, 25, size=2))
    res = float(rng.uniform(0.05, 1.0))
    geometry = GridGeometry(res, (rows, cols), origin=tuple(rng.uniform(-3.0, 3.0, size=2)))
    x_min, x_max, y_min, y_max = geometry.extent
    pad = 5 * res
    # Mostly inside the grid, sometimes outside it.
    pose = (float(rng.uniform(x_min - pad, x_max + pad)),
            float(rng.uniform(y_min - pad, y_max + pad)), float(rng.uniform(-4.0, 4.0)))
    n_beams = int(rng.integers(1, 60))
    range_max = float(rng.uniform(0.5, 30 * res))
    range_min = float(rng.uniform(0.0, range_max / 4))
    ranges = rng.uniform(0.0, 1.2 * range_max, size=n_beams)
    kind = rng.integers(0, 10, size=n_beams)
    ranges[kind == 0] = np.nan
    ranges[kind == 1] = np.inf
    ranges[kind == 2] = -np.inf
    increment = float(rng.choice([-1.0, 1.0]) * rng.uniform(1e-3, 0.3))
    scan = Scan(ranges, float(rng.uniform(-4.0, 4.0)), increment, range_min, range_max)
    options = {}
    if rng.random() < 0.3:
        options["max_range"] = float(rng.uniform(0.1, range_max))
    if rng.random() < 0.2:
        options["no_return"] = "ignore"
    return scan, geometry, pose, options


@pytest.mark.parametrize("seed", range(6))
def test_random_scans_match_the_reference_twin(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        scan, geometry, pose, options = random_case(rng)
        np.testing.assert_array_equal(
            scan_to_grid(scan, geometry, pose, **options),
            reference_scan_to_grid(scan, geometry, pose, **options),
        )


def test_a_real_sized_scan_matches_the_reference_twin():
    # 271 beams over 270 degrees, 8 m, into 0.05 m cells (160 x 160, 8 m square).
    rng = np.random.default_rng(7)
    ranges = rng.uniform(0.2, 9.0, size=271)
    ranges[rng.random(271) < 0.1] = np.inf
    scan = Scan(ranges, -3 * math.pi / 4, 1.5 * math.pi / 270, 0.1, 8.0)
    geometry = GridGeometry(0.05, (160, 160), origin=(-4.0, -4.0))
    pose = (0.123, -0.456, 0.789)
    grid = scan_to_grid(scan, geometry, pose)
    np.testing.assert_array_equal(grid, reference_scan_to_grid(scan, geometry, pose))
    assert (grid == F).sum() > 5000 and (grid == OCC).sum() > 100


def test_twin_slab_test_by_hand():
    geometry = GridGeometry(1.0, (2, 3))
    crossed = segment_crosses_cells(geometry, (0.5, 0.5), (2.5, 1.5))
    # y = 0.5 + (x - 0.5) / 2: x = 1 at y = 0.75, x = 2 at y = 1.25: cells (0,0) (0,1) (1,1) (1,2)
    assert set(map(tuple, np.argwhere(crossed))) == {(0, 0), (0, 1), (1, 1), (1, 2)}
    corner = segment_crosses_cells(geometry, (0.5, 0.5), (1.5, 1.5))  # exactly through (1, 1)
    assert set(map(tuple, np.argwhere(corner))) == {(0, 0), (1, 1)}


# --- properties --------------------------------------------------------------------------------


def test_turning_the_pose_and_the_scan_the_other_way_gives_the_same_grid():
    rng = np.random.default_rng(11)
    for _ in range(20):
        scan, geometry, pose, options = random_case(rng)
        turn = float(rng.uniform(-3.0, 3.0))
        turned = Scan(scan.ranges, scan.angle_min - turn, scan.angle_increment, scan.range_min,
                      scan.range_max)
        np.testing.assert_array_equal(
            scan_to_grid(scan, geometry, pose, **options),
            scan_to_grid(turned, geometry, (pose[0], pose[1], pose[2] + turn), **options),
        )


def test_moving_the_grid_and_the_pose_by_whole_cells_gives_the_same_grid():
    rng = np.random.default_rng(12)
    for _ in range(20):
        scan, geometry, pose, options = random_case(rng)
        geometry = GridGeometry(0.25, geometry.shape, origin=(0.0, 0.0))  # exact multiples
        d_row, d_col = (int(k) for k in rng.integers(-8, 9, size=2))
        moved = geometry.shifted(d_row, d_col)
        moved_pose = (pose[0] + d_col * 0.25, pose[1] + d_row * 0.25, pose[2])
        np.testing.assert_array_equal(
            scan_to_grid(scan, geometry, pose, **options),
            scan_to_grid(scan, moved, moved_pose, **options),
        )


def test_occupied_cells_are_the_cells_of_the_returns():
    rng = np.random.default_rng(13)
    for _ in range(30):
        scan, geometry, pose, options = random_case(rng)
        options.pop("no_return", None)
        grid = scan_to_grid(scan, geometry, pose, **options)
        rows, cols = geometry.world_to_cell(*scan_to_points(scan, pose, **options).T)
        inside = geometry.contains(rows, cols)
        assert set(zip(rows[inside], cols[inside])) == set(map(tuple, np.argwhere(grid == OCC)))


def test_marked_cells_lie_within_reach_of_the_sensor():
    rng = np.random.default_rng(14)
    for _ in range(30):
        scan, geometry, pose, options = random_case(rng)
        grid = scan_to_grid(scan, geometry, pose, **options)
        x, y = geometry.cell_centers()
        reach = min(scan.range_max, options.get("max_range", np.inf))
        distance = np.hypot(x - pose[0], y - pose[1])
        assert (distance[grid != U] <= reach + geometry.resolution / math.sqrt(2) + 1e-9).all()


# --- the real-laser options --------------------------------------------------------------------


def test_time_increment_gives_the_last_beam_time():
    scan = Scan(np.ones(5), 0.0, 0.1, 0.1, 4.0, stamp=10.0, time_increment=0.01)
    assert scan.end_stamp == pytest.approx(10.04)
    assert Scan(np.ones(5), 0.0, 0.1, 0.1, 4.0, stamp=10.0).end_stamp == 10.0
    with pytest.raises(InputFormatError, match="time_increment must be finite"):
        Scan(np.ones(5), 0.0, 0.1, 0.1, 4.0, time_increment=np.inf)


def test_no_return_range_limits_what_a_beam_without_return_clears():
    pose = (0.5, 1.5, 0.0)
    grid = scan_to_grid(one_beam(np.inf), UNIT, pose, no_return_range=2.2)  # clears to x = 2.7
    np.testing.assert_array_equal(grid[1], [F, F, F, U, U, U])
    assert (grid[[0, 2]] == U).all()
    # returns are not limited by it, and 0 m is "ignore"
    np.testing.assert_array_equal(scan_to_grid(one_beam(4.2), UNIT, pose, no_return_range=1.0)[1],
                                  [F, F, F, F, OCC, U])
    assert (scan_to_grid(one_beam(np.inf), UNIT, pose, no_return_range=0.0) == U).all()
    np.testing.assert_array_equal(
        scan_to_grid(one_beam(np.inf), UNIT, pose, no_return_range=np.inf),
        scan_to_grid(one_beam(np.inf), UNIT, pose),
    )


def test_silent_beams_clear_nothing_but_keep_their_returns():
    scan = Scan([np.inf, np.inf], angle_min=0.0, angle_increment=math.pi / 2, range_min=0.1,
                range_max=20.0)
    grid = scan_to_grid(scan, UNIT, (0.5, 0.5, 0.0), silent=[True, False])
    assert (grid[0, 1:] == U).all() and (grid[:, 0] == F).all()  # only the beam along +y clears
    hit = Scan([2.2, np.inf], 0.0, math.pi / 2, 0.1, 20.0)
    grid = scan_to_grid(hit, UNIT, (0.5, 0.5, 0.0), silent=[True, True])
    np.testing.assert_array_equal(grid[0], [F, F, OCC, U, U, U])


def test_dropouts_between_returns_clear_only_up_to_the_nearer_return():
    # Beams at 0, 1e-12, ... rad: all along +x from (0.5, 1.5). Returns at 4.2 m (x = 4.7) and
    # 3.2 m (x = 3.7) around two dropouts; with a 1 m cell and no margin they stop one cell
    # before the nearer return: 3.2 - 1 = 2.2 m, x = 2.7, so cells 0..2 free, 3 occupied.
    geometry = GridGeometry(1.0, (3, 7))
    scan = Scan([4.2, np.inf, np.inf, 3.2], 0.0, 1e-12, 0.1, 20.0)
    plain = scan_to_grid(scan, geometry, (0.5, 1.5, 0.0))
    np.testing.assert_array_equal(plain[1], [F, F, F, OCC, OCC, F, F])  # the dropouts free x >= 5
    grid = scan_to_grid(scan, geometry, (0.5, 1.5, 0.0), dropout_gap=2)
    np.testing.assert_array_equal(grid[1], [F, F, F, OCC, OCC, U, U])
    # a run longer than the gap is free space (a doorway, a corridor's axis)
    np.testing.assert_array_equal(scan_to_grid(scan, geometry, (0.5, 1.5, 0.0), dropout_gap=1),
                                  plain)
    # a run at the scan's end has a return on one side only: not a dropout
    edge = Scan([3.2, np.inf], 0.0, 1e-12, 0.1, 20.0)
    np.testing.assert_array_equal(scan_to_grid(edge, geometry, (0.5, 1.5, 0.0), dropout_gap=5),
                                  scan_to_grid(edge, geometry, (0.5, 1.5, 0.0)))
    # the stop is max(hit_margin, one cell): 3.2 - 2.5 = 0.7 m reaches x = 1.2, cells 0..1;
    # the margin keeps cells 1 and 2 (centres 2.2 and 1.2 m from x = 3.7) unknown
    grid = scan_to_grid(scan, geometry, (0.5, 1.5, 0.0), dropout_gap=2, hit_margin=2.5)
    np.testing.assert_array_equal(grid[1], [F, U, U, OCC, OCC, U, U])


def test_dropout_limits_worked_by_hand():
    scan = Scan([np.nan, 2.0, np.inf, np.nan, 3.0, 12.0, 1.0, np.inf], 0.0, 0.01, 0.1, 10.0)
    # beams 2-3 lie between returns 1 (2.0) and 4 (3.0): a run of 2; beam 5 (12 m, beyond
    # range_max, no return) between 4 (3.0) and 6 (1.0): a run of 1; beams 0 and 7 are outside.
    limits = dropout_limits(scan, 2, 0.25)
    np.testing.assert_array_equal(limits, [np.inf, np.inf, 1.75, 1.75, np.inf, 0.75, np.inf,
                                           np.inf])
    np.testing.assert_array_equal(dropout_limits(scan, 1, 0.25)[[2, 3, 5]], [np.inf, np.inf,
                                                                             0.75])
    assert np.isinf(dropout_limits(scan, 0, 0.25)).all()
    # max_range: the 3.0 m return counts as none, so beams 2..5 form a run of 4 between 2.0 and
    # 1.0
    np.testing.assert_array_equal(dropout_limits(scan, 4, 0.25, max_range=2.5)[2:6], [0.75] * 4)
    # a stop beyond the nearer return clears nothing
    assert dropout_limits(scan, 2, 5.0)[5] == 0.0


@pytest.mark.parametrize("value", [-1, 1.5, "two", None])
def test_dropout_gap_must_be_a_whole_number_of_beams(value):
    with pytest.raises(ParameterError, match="dropout_gap must be an integer"):
        scan_to_grid(Scan([1.0], 0.0, 0.1, 0.1, 2.0), UNIT, (0.5, 0.5, 0.0), dropout_gap=value)


def test_hit_margin_keeps_free_space_off_the_returns_of_the_scan():
    # The return at x = 3.7, y = 1.5.
    geometry = GridGeometry(1.0, (3, 6))
    plain = scan_to_grid(Scan([3.2], 0.0, 0.1, 0.1, 5.0), geometry, (0.5, 1.5, 0.0))
    np.testing.assert_array_equal(plain[1], [F, F, F, OCC, U, U])
    grid = scan_to_grid(Scan([3.2], 0.0, 0.1, 0.1, 5.0), geometry, (0.5, 1.5, 0.0),
                        hit_margin=1.25)
    # centres x = 2.5 (1.2 m from x = 3.7) not free; x = 1.5 (2.2 m) free
    np.testing.assert_array_equal(grid[1], [F, F, U, OCC, U, U])
    two = Scan([3.2, 5.0], 0.0, 0.0 + 1e-12, 0.1, 6.0)
    grid = scan_to_grid(two, geometry, (0.5, 1.5, 0.0), hit_margin=1.25)
    # the second beam's free cells near the first's return stay unknown too
    np.testing.assert_array_equal(grid[1], [F, F, U, OCC, U, OCC])


WALL_FOV = math.radians(160)


def wall_scan(n=41, distance=1.0, fov=WALL_FOV):
    """Beams from (0, 0) onto the wall y = distance, seen over a fan of angles around +y."""
    angles = math.pi / 2 - fov / 2 + np.arange(n) * fov / (n - 1)
    ranges = distance / np.sin(angles)
    return Scan(ranges, angles[0], fov / (n - 1), 0.05, 50.0)


def test_grazing_returns_free_less_of_their_beams():
    geometry = GridGeometry(0.1, (30, 120), origin=(-6.0, -1.0))
    scan = wall_scan()
    plain = scan_to_grid(scan, geometry, (0.0, 0.0, 0.0))
    grazing = scan_to_grid(scan, geometry, (0.0, 0.0, 0.0), grazing_angle=70, normal_gap=10.0)
    assert ((grazing == F) <= (plain == F)).all() and ((grazing == OCC) == (plain == OCC)).all()
    lost = (plain == F) & (grazing != F)
    x, y = geometry.cell_centers()
    # Beam k is 80° - 4k° from the wall's normal at most: the outer beams (beyond 70°) lose
    # their last 0.1 / cos(theta) m, which lies within 0.1 m of the wall (y > 0.9 - 0.1 / 2).
    assert lost.any() and (y[lost] > 0.8).all() and (np.abs(x[lost]) > 1.0).all()
    # Beams near the normal (|x| < tan(70°)) keep all their free cells.
    near = np.abs(x) < math.tan(math.radians(70)) - 0.2
    assert not lost[near].any()
    # 90 degrees is off (nothing meets a surface beyond it), as is None
    np.testing.assert_array_equal(
        scan_to_grid(scan, geometry, (0.0, 0.0, 0.0), grazing_angle=90, normal_gap=10.0), plain)
    # Without neighbours near enough there is no normal, so nothing is grazing.
    np.testing.assert_array_equal(
        scan_to_grid(scan, geometry, (0.0, 0.0, 0.0), grazing_angle=70, normal_gap=0.01), plain)


def test_a_beam_along_its_surface_frees_nothing():
    # Three returns on the line y = x from a sensor on that line: the beam meets it at 90°.
    scan = Scan([1.0, 2.0 * math.sqrt(2)], angle_min=math.pi / 4, angle_increment=1e-12,
                range_min=0.05, range_max=10.0)
    geometry = GridGeometry(0.5, (8, 8))
    grid = scan_to_grid(scan, geometry, (0.1, 0.1, 0.0), grazing_angle=80, normal_gap=5.0)
    assert (grid != F).all() and (grid == OCC).sum() == 2


def test_deskewing_casts_each_beam_from_its_own_pose():
    rng = np.random.default_rng(21)
    geometry = GridGeometry(0.1, (60, 60), origin=(-3.0, -3.0))
    ranges = rng.uniform(0.3, 3.5, size=30)
    ranges[::7] = np.inf
    scan = Scan(ranges, -2.0, 0.12, 0.1, 3.0, time_increment=0.001)
    start, end = (0.2, -0.1, 0.3), (0.5, 0.2, 0.3 + 0.4)
    grid = scan_to_grid(scan, geometry, start, end_pose=end)
    union = np.full(geometry.shape, U, np.int8)
    for i, r in enumerate(ranges):
        f = i / (len(ranges) - 1)
        pose = tuple(a + f * (b - a) for a, b in zip(start, end))
        one = scan_to_grid(Scan([r], scan.angles[i], 0.1, 0.1, 3.0), geometry, pose)
        union[(one == F) & (union == U)] = F
        union[one == OCC] = OCC
    np.testing.assert_array_equal(grid, union)
    # the end pose the same as the start: no change; headings wrap the shortest way
    np.testing.assert_array_equal(scan_to_grid(scan, geometry, start, end_pose=start),
                                  scan_to_grid(scan, geometry, start))
    wrapped = (end[0], end[1], end[2] - 2 * math.pi)
    np.testing.assert_array_equal(scan_to_grid(scan, geometry, start, end_pose=wrapped), grid)


def random_laser_options(rng, scan, pose, geometry):
    options = {}
    if rng.random() < 0.5:
        options["end_pose"] = (pose[0] + float(rng.normal(0, 0.3)),
                               pose[1] + float(rng.normal(0, 0.3)),
                               pose[2] + float(rng.normal(0, 0.5)))
    if rng.random() < 0.5:
        options["no_return_range"] = float(rng.uniform(0.0, scan.range_max))
    if rng.random() < 0.4:
        options["silent"] = rng.random(scan.n_beams) < 0.3
    if rng.random() < 0.4:
        options["dropout_gap"] = int(rng.integers(0, 6))
    if rng.random() < 0.6:
        options["hit_margin"] = float(rng.uniform(0.0, 3.0 * geometry.resolution))
    if rng.random() < 0.6:
        options["grazing_angle"] = float(rng.uniform(5.0, 89.0))
        options["normal_gap"] = float(rng.uniform(0.0, 10.0 * geometry.resolution))
    return options


@pytest.mark.parametrize("seed", range(6))
def test_real_laser_options_match_the_reference_twin(seed):
    rng = np.random.default_rng(100 + seed)
    for case in range(60):
        scan, geometry, pose, options = random_case(rng)
        if case % 2:  # smooth ranges (a wall or a room), so that normals exist
            rho = scan.range_max * float(rng.uniform(0.2, 0.9))
            ranges = rho * (1 + 0.3 * np.sin(np.arange(scan.n_beams) * float(rng.uniform(0, 0.5))))
            ranges[rng.random(scan.n_beams) < 0.15] = np.inf
            scan = Scan(ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                        scan.range_max)
        options.update(random_laser_options(rng, scan, pose, geometry))
        np.testing.assert_array_equal(
            scan_to_grid(scan, geometry, pose, **options),
            reference_scan_to_grid(scan, geometry, pose, **options),
            err_msg=f"case {case}: {options}",
        )


def test_real_laser_options_on_a_real_sized_scan_match_the_reference_twin():
    rng = np.random.default_rng(8)
    ranges = 2.0 + np.cumsum(rng.normal(0, 0.03, size=271))  # a wavy room, mostly smooth
    ranges[rng.random(271) < 0.1] = np.inf
    scan = Scan(ranges, -3 * math.pi / 4, 1.5 * math.pi / 270, 0.1, 8.0, time_increment=1e-4)
    geometry = GridGeometry(0.05, (160, 160), origin=(-4.0, -4.0))
    pose = (0.123, -0.456, 0.789)
    options = dict(end_pose=(0.15, -0.44, 0.82), no_return_range=2.5, hit_margin=0.075,
                   grazing_angle=75.0, normal_gap=0.3, dropout_gap=3,
                   silent=np.arange(271) % 50 < 5)
    grid = scan_to_grid(scan, geometry, pose, **options)
    np.testing.assert_array_equal(grid, reference_scan_to_grid(scan, geometry, pose, **options))
    assert (grid == F).sum() > 2000 and (grid == OCC).sum() > 100
    assert (grid == F).sum() < (scan_to_grid(scan, geometry, pose) == F).sum()


def test_silent_beams_are_those_without_a_return_in_the_window():
    finder = SilentBeams(window=3)
    scan = lambda r: Scan(r, 0.0, 0.1, 0.1, 5.0)  # noqa: E731
    masks = [finder.update(scan(r)).tolist() for r in
             ([np.inf, 1.0, np.nan], [np.inf, np.inf, np.nan], [np.inf, np.inf, 2.0],
              [np.inf, np.inf, np.inf], [1.0, np.inf, np.inf])]
    assert masks == [[False, False, False], [False, False, False], [True, False, False],
                     [True, True, False], [False, True, False]]
    assert finder.update(scan([np.inf] * 4)).tolist() == [False] * 4  # a new beam count restarts
    with pytest.raises(ParameterError, match="window"):
        SilentBeams(window=0)


def test_silent_beams_by_turn_are_those_that_did_not_return_while_the_sensor_turned():
    finder = SilentBeams(turn=40.0)
    scan = lambda r: Scan(r, 0.0, 0.1, 0.1, 5.0)  # noqa: E731
    # headings in degrees; beam 0 never returns, beam 1 returns at 0 and 30 degrees, beam 2 at
    # -20 degrees
    steps = [(0.0, [np.inf, 1.0, np.inf]), (30.0, [np.inf, 1.0, np.inf]),
             (-20.0, [np.inf, np.inf, 1.0]), (15.0, [np.inf, np.inf, np.inf]),
             (25.0, [np.inf, np.inf, np.inf])]
    masks = [finder.update(scan(r), heading=math.radians(h)).tolist() for h, r in steps]
    # spans since the last return: beam 0 0, 30, 50, 50, 50; beam 1 0, 0, 50, 50, 50 (its last
    # return at 30, then -20); beam 2 0, 30, 0, 35, 45
    assert masks == [[False, False, False], [False, False, False], [True, True, False],
                     [True, True, False], [True, True, True]]
    # the span is of the unwrapped heading: 170 -> -170 degrees is a turn of 20, not 340
    wrap = SilentBeams(turn=30.0)
    assert not wrap.update(scan([np.inf]), heading=math.radians(170)).any()
    assert not wrap.update(scan([np.inf]), heading=math.radians(-170)).any()
    assert wrap.update(scan([np.inf]), heading=math.radians(-155)).all()  # 35 degrees
    # a robot that does not turn marks nothing; window and turn together: either
    still = SilentBeams(turn=10.0)
    assert not any(still.update(scan([np.inf]), heading=1.0).any() for _ in range(50))
    both = SilentBeams(2, turn=90.0)
    both.update(scan([np.inf]), heading=0.0)
    assert both.update(scan([np.inf]), heading=0.0).all()
    with pytest.raises(ParameterError, match="finite heading"):
        SilentBeams(turn=10.0).update(scan([1.0]))
    for kwargs in ({"turn": 0.0}, {"turn": -5.0}, {}):
        with pytest.raises(ParameterError):
            SilentBeams(**kwargs)


# --- the laser model in the pipeline -----------------------------------------------------------


def test_pipeline_refuses_bad_laser_options():
    from evgrid.pipeline import PipelineParams, SensorSpec

    spec = (SensorSpec("/scan"),)
    for kwargs, message in [({"hit_margin": -0.1}, "hit_margin"),
                            ({"grazing_angle": 95.0}, "grazing_angle"),
                            ({"no_return_range": -1.0}, "no_return_range"),
                            ({"silent_window": 0}, "silent_window"),
                            ({"silent_window": 2.5}, "silent_window"),
                            ({"dropout_gap": -1}, "dropout_gap"),
                            ({"dropout_gap": 1.5}, "dropout_gap"),
                            ({"silent_turn": 0.0}, "silent_turn"),
                            ({"silent_turn": np.nan}, "silent_turn")]:
        with pytest.raises(ParameterError, match=message):
            PipelineParams(spec, **kwargs)
    assert PipelineParams(spec, silent_turn=np.inf).silent_turn is None  # inf: off


def test_pipeline_passes_the_laser_model_to_each_scan():
    from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec

    ranges = np.r_[np.full(10, 1.5), np.full(10, np.inf)]
    ranges[4:6] = np.inf  # a dropout of two beams
    scan = Scan(ranges, -1.0, 0.1, 0.1, 3.0, time_increment=0.01)
    pose, end = (0.0, 0.0, 0.0), (0.1, 0.0, 0.3)
    options = dict(no_return_range=2.0, hit_margin=0.2, grazing_angle=70.0, dropout_gap=2)
    params = PipelineParams((SensorSpec("/scan"),), resolution=0.1, size=8.0, sensor_grid="scan",
                            silent_window=2, **options)
    pipe = Pipeline(params)
    geometry = None
    for step in range(3):
        out = pipe.step(1.0 + step, [scan], [pose], scan_end_poses=[end])
        geometry = out.geometry
        silent = np.isinf(ranges) & (step >= 1)
        np.testing.assert_array_equal(
            out.sensor_grids[0],
            scan_to_grid(scan, geometry, pose, end_pose=end, silent=silent, **options))
    still = Pipeline(PipelineParams((SensorSpec("/scan"),), resolution=0.1, size=8.0,
                                    sensor_grid="scan", deskew=False))
    out = still.step(1.0, [scan], [pose], scan_end_poses=[end])
    q = still.params
    np.testing.assert_array_equal(
        out.sensor_grids[0],
        scan_to_grid(scan, out.geometry, pose, no_return_range=q.no_return_range,
                     hit_margin=q.hit_margin, grazing_angle=q.grazing_angle,
                     dropout_gap=q.dropout_gap))
    with pytest.raises(InputFormatError, match="end pose per sensor"):
        pipe.step(5.0, [scan], [pose], scan_end_poses=[end, end])


def test_pipeline_finds_silent_beams_from_the_sensors_turn():
    from evgrid.pipeline import Pipeline, PipelineParams, SensorSpec

    ranges = np.r_[np.full(10, 1.5), np.full(10, np.inf)]
    scan = Scan(ranges, -1.0, 0.1, 0.1, 3.0)
    params = PipelineParams((SensorSpec("/scan"),), resolution=0.1, size=8.0, sensor_grid="scan",
                            silent_turn=25.0)
    pipe = Pipeline(params)
    model = dict(no_return_range=params.no_return_range, hit_margin=params.hit_margin,
                 grazing_angle=params.grazing_angle, dropout_gap=params.dropout_gap)
    # the sensor turns 10 degrees a scan: the beams without a return fall silent once it has
    # turned through 25 degrees, at the fourth scan (30 degrees)
    for step in range(5):
        pose = (0.0, 0.0, math.radians(10.0 * step))
        out = pipe.step(1.0 + step, [scan], [pose])
        silent = np.isinf(ranges) & (step >= 3)
        np.testing.assert_array_equal(
            out.sensor_grids[0], scan_to_grid(scan, out.geometry, pose, silent=silent, **model))
        assert (out.sensor_grids[0] == F).sum() < (
            scan_to_grid(scan, out.geometry, pose, **model) == F).sum() or step < 3
