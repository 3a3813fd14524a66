"""The simulator: footprints, tracks, ray casting, sensors, grids, ground truth, scenarios.

The paper scenario is checked cell by cell against the outcomes of the paper's Fig. 2 (Section V-B).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import evgrid
from evgrid import sim
from evgrid.errors import GeometryError, ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan, scan_to_grid

G = GridGeometry(resolution=1.0, shape=(6, 8))


# --------------------------------------------------------------------------------------------
# Footprints and tracks
# --------------------------------------------------------------------------------------------


def test_polygon_mask_box_covers_cells_by_centre():
    # cells (row 1..2, col 2..4) have centres (2.5..4.5, 1.5..2.5) inside [2, 5] x [1, 3]
    mask = sim.polygon_mask(sim.box(2.0, 1.0, 5.0, 3.0), G)
    expected = np.zeros(G.shape, bool)
    expected[1:3, 2:5] = True
    np.testing.assert_array_equal(mask, expected)


def test_polygon_mask_rotated_square_and_clipping():
    # a diamond of "radius" 1.01 around the centre of cell (2, 3): the cell and its 4 neighbours
    c = np.array([3.5, 2.5])
    diamond = c + np.array([[1.01, 0], [0, 1.01], [-1.01, 0], [0, -1.01]])
    mask = sim.polygon_mask(diamond, G)
    assert sorted(zip(*np.nonzero(mask))) == [(1, 3), (2, 2), (2, 3), (2, 4), (3, 3)]
    # partly outside the grid: clipped, no error
    assert sim.polygon_mask(sim.box(-3.0, -3.0, 1.0, 1.0), G).sum() == 1
    assert sim.polygon_mask(sim.box(20.0, 20.0, 30.0, 30.0), G).sum() == 0


def test_track_interpolates_and_holds():
    track = sim.Track([1.0, 3.0], [[0.0, 0.0, 0.0], [2.0, 4.0, math.pi]], [0.0, 1.0])
    assert track.at(0.0) == (0.0, 0.0, 0.0, 0.0)  # before the first keyframe: held
    assert track.at(2.0) == pytest.approx((1.0, 2.0, math.pi / 2, 0.5))
    assert track.at(10.0) == pytest.approx((2.0, 4.0, math.pi, 1.0))


def test_track_from_path_walks_at_speed():
    track = sim.Track.from_path([(0.0, 0.0), (3.0, 0.0), (3.0, 4.0)], speed=2.0, start_time=1.0)
    np.testing.assert_allclose(track.times, [1.0, 2.5, 4.5])  # 3 m then 4 m at 2 m/s
    x, y, yaw, _ = track.at(3.5)
    assert (x, y) == pytest.approx((3.0, 2.0)) and yaw == pytest.approx(math.pi / 2, abs=1e-9)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: sim.Track([0.0, 0.0], [[0, 0, 0], [1, 1, 0]]), "strictly increasing"),
        (lambda: sim.Track.from_path([(0, 0), (0, 0)], 1.0), "differ"),
        (lambda: sim.Track.from_path([(0, 0), (1, 0)], 0.0), "speed"),
        (lambda: sim.StaticObject(sim.box(0, 0, 1, 1), (1.0, 0.5)), "z_min < z_max"),
        (lambda: sim.Agent(sim.circle(0.2), (0, 1), sim.Track.still(0, 0), kind=""), "kind"),
    ],
)
def test_bad_scene_input_is_refused(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_agent_pose_rotates_and_lifts_the_footprint():
    agent = sim.Agent(
        sim.rectangle(2.0, 0.2), (0.0, 0.5), sim.Track.still(4.0, 3.0, math.pi / 2, lift=0.8)
    )
    world, height = agent.pose(0.0)
    assert height == pytest.approx((0.8, 1.3))
    np.testing.assert_allclose(world[:, 0].min(), 3.9, atol=1e-12)  # 2 m long along y now
    np.testing.assert_allclose(world[:, 1].max(), 4.0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Ray casting against a slow twin
# --------------------------------------------------------------------------------------------


def reference_cast(blocked, geometry, origin, angles, max_range):
    """Every blocked cell's slab entry / exit along every beam; the nearest chord's middle."""
    res = geometry.resolution
    out = np.full(len(angles), np.inf)
    rows, cols = np.nonzero(blocked)
    for i, a in enumerate(angles):
        d = np.array([math.cos(a), math.sin(a)])
        best = None
        for r, c in zip(rows, cols):
            lo = np.array([geometry.origin[0] + c * res, geometry.origin[1] + r * res])
            t0, t1 = 0.0, max_range
            for k in range(2):
                if abs(d[k]) < 1e-15:
                    if not lo[k] < origin[k] < lo[k] + res:
                        t0, t1 = 1.0, 0.0
                    continue
                ta, tb = (lo[k] - origin[k]) / d[k], (lo[k] + res - origin[k]) / d[k]
                t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
            if t1 - t0 > 1e-9 * res and (best is None or t0 < best[0]):
                best = (t0, t1)
        if best is not None:
            out[i] = 0.5 * (best[0] + best[1])
    return out


def test_cast_ranges_matches_the_slab_twin_on_random_grids():
    rng = np.random.default_rng(7)
    geometry = GridGeometry(resolution=0.25, shape=(14, 18), origin=(-1.0, 0.5))
    for _ in range(3):
        blocked = rng.random(geometry.shape) < 0.12
        origin = (rng.uniform(-0.9, 3.4), rng.uniform(0.6, 3.9))
        blocked[geometry.world_to_cell(*origin)] = False
        angles = rng.uniform(-math.pi, math.pi, 120)
        got = sim.cast_ranges(blocked, geometry, origin, angles, max_range=3.0)
        want = reference_cast(blocked, geometry, np.array(origin), angles, 3.0)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        np.testing.assert_allclose(got[np.isfinite(got)], want[np.isfinite(want)], atol=1e-9)


def test_cast_ranges_hand_case():
    blocked = np.zeros(G.shape, bool)
    blocked[2, 6] = True  # x in [6, 7]
    r = sim.cast_ranges(
        blocked, G, (0.5, 2.5), np.array([0.0, math.pi, math.pi / 2]), max_range=20.0
    )
    assert r[0] == pytest.approx(6.0)  # middle of the chord [5.5, 6.5]
    assert np.isinf(r[1]) and np.isinf(r[2])  # leaves the grid without a hit
    _, rows, cols = sim.cast_ranges(
        blocked, G, (0.5, 2.5), np.array([0.0, math.pi]), max_range=20.0, return_cells=True
    )
    assert rows.tolist() == [2, -1] and cols.tolist() == [6, -1]
    # cut at max_range: the chord through the cell ends at the limit
    assert sim.cast_ranges(blocked, G, (0.5, 2.5), np.array([0.0]), max_range=6.0)[
        0
    ] == pytest.approx(5.75)
    assert np.isinf(sim.cast_ranges(blocked, G, (0.5, 2.5), np.array([0.0]), max_range=5.4)[0])


# --------------------------------------------------------------------------------------------
# Sensors
# --------------------------------------------------------------------------------------------


def test_laser_sees_its_plane_only_and_camera_band_grows_with_distance():
    geometry = GridGeometry(resolution=0.1, shape=(20, 60))
    laser = sim.laser((0.05, 1.05, 0.0))
    camera = sim.rgbd_camera((0.05, 1.05, 0.0))
    high = np.zeros(geometry.shape, bool)
    high[10, 20] = True  # 2 m ahead
    high_far = np.zeros(geometry.shape, bool)
    high_far[10, 40] = True  # 4 m ahead
    layers = [(high, (1.9, 2.0)), (high_far, (1.9, 2.0))]
    # 0.45 + d tan(25 deg) reaches 1.9 m at d = 3.11 m: the near object is above the camera's view
    seen = sim.blocked_cells(camera, geometry, layers)
    assert not seen[10, 20] and seen[10, 40]
    assert not sim.blocked_cells(laser, geometry, layers).any()
    low = np.zeros(geometry.shape, bool)
    low[10, 30] = True
    assert sim.blocked_cells(laser, geometry, [(low, (0.0, 0.5))])[10, 30]
    assert not sim.blocked_cells(laser, geometry, [(low, (0.8, 1.3))])[10, 30]  # a carried panel


def test_field_of_view_angles_and_ranges():
    geometry = GridGeometry(resolution=0.1, shape=(200, 200), origin=(-10.0, -10.0))
    camera = sim.rgbd_camera((0.0, 0.0, 0.0))
    fov = sim.field_of_view(camera, geometry)

    def at(distance, bearing_deg):
        b = math.radians(bearing_deg)
        r, c = geometry.world_to_cell(distance * math.cos(b), distance * math.sin(b))
        return fov[r, c]

    assert at(3.0, 0.0) and at(3.0, 28.5) and at(3.0, -28.5)
    assert not at(3.0, 31.5) and not at(3.0, -31.5) and not at(0.3, 0.0) and not at(8.5, 0.0)
    laser = sim.laser((0.0, 0.0, 0.0))
    lfov = sim.field_of_view(laser, geometry)
    r, c = geometry.world_to_cell(3 * math.cos(math.radians(120)), 3 * math.sin(math.radians(120)))
    assert not lfov[r, c]  # the masked sector
    r, c = geometry.world_to_cell(
        3 * math.cos(math.radians(-120)), 3 * math.sin(math.radians(-120))
    )
    assert lfov[r, c]
    common = sim.common_field_of_view([laser, camera], geometry)
    np.testing.assert_array_equal(common, fov & lfov)


def test_simulated_scan_follows_rep117():
    geometry = GridGeometry(resolution=0.1, shape=(40, 40), origin=(-2.0, -2.0))
    blocked = np.zeros(geometry.shape, bool)
    blocked[:, 35] = True  # a wall at x = 1.5 .. 1.6
    laser = sim.laser((0.0, 0.0, 0.0), range_max=10.0)
    scan = sim.simulate_scan(laser, blocked, geometry, stamp=1.5)
    assert isinstance(scan, Scan) and scan.stamp == 1.5 and scan.frame_id == "laser"
    assert scan.n_beams == 1081 and scan.angle_min == pytest.approx(-math.radians(135))
    ahead = np.abs(scan.angles) < 1e-9
    assert scan.ranges[ahead][0] == pytest.approx(1.55)  # middle of the wall cell
    masked = laser.is_masked(scan.angles)
    assert masked.sum() > 0 and np.all(scan.ranges[masked] < scan.range_min)
    behind = np.abs(np.abs(scan.angles) - math.pi) < math.radians(40)
    assert np.all(np.isinf(scan.ranges[behind & ~masked]))  # leaves the grid: no return


def test_noise_and_dropouts_are_seeded():
    geometry = GridGeometry(resolution=0.1, shape=(40, 40), origin=(-2.0, -2.0))
    blocked = np.zeros(geometry.shape, bool)
    blocked[:, 35] = True
    noisy = sim.laser((0.0, 0.0, 0.0), range_noise=0.02, dropout=0.2)
    a = sim.simulate_scan(noisy, blocked, geometry, rng=np.random.default_rng(3))
    b = sim.simulate_scan(noisy, blocked, geometry, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(a.ranges, b.ranges)
    exact = sim.simulate_scan(sim.laser((0.0, 0.0, 0.0)), blocked, geometry)
    hit = np.isfinite(exact.ranges) & (exact.ranges > 0.5) & ~np.isnan(a.ranges)
    assert np.std(a.ranges[hit] - exact.ranges[hit]) == pytest.approx(0.02, rel=0.25)
    assert np.isnan(a.ranges).mean() == pytest.approx(0.2, abs=0.05)
    with pytest.raises(ParameterError, match="rng"):
        sim.simulate_scan(noisy, blocked, geometry)


# --------------------------------------------------------------------------------------------
# Scans to grids, map and scan modes
# --------------------------------------------------------------------------------------------


def test_hand_made_scan_through_the_simulators_sensor():
    """A hand-made scan of three beams at the laser's pose, through scan_to_grid."""
    geometry = GridGeometry(resolution=1.0, shape=(5, 7))
    pose = (0.5, 2.5, 0.0)
    scan = Scan(
        np.array([np.nan, 3.2, np.inf]),
        angle_min=-math.pi / 2,
        angle_increment=math.pi / 2,
        range_min=0.1,
        range_max=5.0,
    )
    grid = scan_to_grid(scan, geometry, pose)
    expected = np.full(geometry.shape, -1, np.int8)
    expected[2, 0:3] = 0  # beam 1: free up to the return in cell (2, 3)
    expected[2, 3] = 100
    expected[3:5, 0] = 0  # beam 2 (+90 deg, no return): free to the grid's edge
    expected[2, 0] = 0
    np.testing.assert_array_equal(grid, expected)
    # map mode keeps what was seen; a later scan that sees nothing changes nothing
    blind = Scan(np.array([np.nan, np.nan, np.nan]), -math.pi / 2, math.pi / 2, 0.1, 5.0)
    kept = sim.accumulate_map(grid, scan_to_grid(blind, geometry, pose))
    np.testing.assert_array_equal(kept, grid)
    # ... and a later scan overrides what it sees again: the obstacle has gone
    gone = Scan(np.array([np.nan, np.inf, np.nan]), -math.pi / 2, math.pi / 2, 0.1, 5.0)
    updated = sim.accumulate_map(grid, scan_to_grid(gone, geometry, pose))
    # free up to range_max = 5 m, i.e. x = 5.5: cells 0..5 of the row; (4, 0) kept from before
    assert updated[2, 3] == 0 and updated[2, 5] == 0 and updated[2, 6] == -1 and updated[4, 0] == 0


def test_simulated_wall_through_scan_to_grid():
    geometry = GridGeometry(resolution=0.1, shape=(40, 40), origin=(-2.0, -2.0))
    wall = sim.StaticObject(sim.box(1.5, -2.0, 1.6, 2.0), (0.0, 2.5), "wall")
    scene = sim.Scene(geometry, (wall,))
    laser = sim.laser((0.05, 0.05, 0.0), range_max=10.0)
    blocked = sim.blocked_cells(laser, geometry, scene.static_layers())
    grid = scan_to_grid(sim.simulate_scan(laser, blocked, geometry), geometry, laser.pose)
    row = geometry.world_to_cell(0.05, 0.05)[0]
    col = geometry.world_to_cell(1.55, 0.0)[1]
    assert (
        grid[row, col] == 100
        and np.all(grid[row, 20:col] == 0)
        and np.all(grid[row, col + 1 :] == -1)
    )
    # every occupied cell is a wall cell: the simulated returns land in the cells they hit
    assert np.all(scene.static_occupancy()[grid == 100])


def test_accumulate_map_refuses_other_shapes():
    with pytest.raises(GeometryError):
        sim.accumulate_map(np.zeros((2, 2), np.int8), np.zeros((3, 2), np.int8))


# --------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------


def test_ground_truth_entered_and_left():
    static = np.zeros((1, 6), bool)
    static[0, 5] = True
    before = [np.array([[1, 1, 0, 0, 0, 0]], bool), np.array([[0, 0, 0, 1, 0, 0]], bool)]
    after = [np.array([[0, 1, 1, 0, 0, 0]], bool), np.array([[0, 0, 0, 0, 1, 1]], bool)]
    truth = sim.ground_truth(static, after, before, kinds=("human", "robot"))
    assert truth.entered.tolist() == [[False, False, True, False, True, False]]  # not the wall cell
    assert truth.left.tolist() == [[True, False, False, True, False, False]]
    assert truth.entered_labels.tolist() == [[-1, -1, 0, -1, 1, -1]]
    assert truth.left_labels.tolist() == [[0, -1, -1, 1, -1, -1]]
    assert truth.kinds == ("human", "robot")
    first = sim.ground_truth(static, after, None)
    assert not first.entered.any() and not first.left.any() and first.moving.sum() == 4


# --------------------------------------------------------------------------------------------
# The paper's experiment, Fig. 2
# --------------------------------------------------------------------------------------------


def _paper_run(mode):
    sc = sim.scenario("paper")
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams())
    out = {}
    for step in sim.simulate(sc, steps=sc.key_steps["t+1"] + 1, mode=mode):
        res = det.step(list(step.grids))
        out[step.index] = (step, res)
    return sc, out


@pytest.mark.parametrize("mode", ["map", "scan"])
def test_paper_scenario_reproduces_fig2(mode):
    sc, out = _paper_run(mode)
    cells = sc.key_cells
    OCC, UNK = 1, -1

    def cell(step, name):
        _, res = out[sc.key_steps[step]]
        return int(res.state[cells[name]]), bool(res.dynamic[cells[name]])

    # Fig. 2 (b), at t: the person's cell 1 is recently occupied; the panel's cells 2 and 3,
    # seen by the camera only, are unknown.
    assert cell("t", "1") == (OCC, True)
    assert cell("t", "2") == (UNK, False)
    assert cell("t", "3") == (UNK, False)
    # Fig. 2 (d), at t+1: cell 1 occupied (not recent), the lowered panel's cell 3 occupied (not
    # recent: it was unknown at t), the new panel cell 4 recently occupied; cell 2, hidden behind
    # the lowered panel, stays unknown (the paper blames gmapping; here both maps keep their stale,
    # disagreeing states of t).
    assert cell("t+1", "1") == (OCC, False)
    assert cell("t+1", "3") == (OCC, False)
    assert cell("t+1", "4") == (OCC, True)
    assert cell("t+1", "2") == (UNK, False)


def test_paper_scenario_premise_laser_misses_the_carried_panel():
    sc, out = _paper_run("map")
    step, _ = out[sc.key_steps["t"]]
    laser, camera = step.grids
    c1, c2, c3 = (sc.key_cells[k] for k in "123")
    assert laser[c1] == 100 and camera[c1] == 100  # the person: both sensors
    assert laser[c2] == 0 and laser[c3] == 0  # the panel is above the laser's plane ...
    assert camera[c2] == 100 and camera[c3] == 100  # ... and in the camera's view
    truth = step.truth
    assert truth.entered[c1] and truth.moving[c2] and truth.moving[c3]
    # the scored region holds the action: the key cells are in both fields of view
    scored = sc.scored_cells()
    assert all(scored[c] for c in sc.key_cells.values())


def test_paper_scenario_is_deterministic_and_other_scenarios_are_seeded():
    a = [s.grids[1] for s in sim.simulate(sim.scenario("paper"), steps=3, seed=0)]
    b = [s.grids[1] for s in sim.simulate(sim.scenario("paper"), steps=3, seed=5)]
    np.testing.assert_array_equal(a[-1], b[-1])  # no noise in the paper scenario
    r0 = [s.scans[0].ranges for s in sim.simulate(sim.scenario("random", seed=1), steps=2, seed=1)]
    r1 = [s.scans[0].ranges for s in sim.simulate(sim.scenario("random", seed=1), steps=2, seed=1)]
    r2 = [s.scans[0].ranges for s in sim.simulate(sim.scenario("random", seed=2), steps=2, seed=2)]
    np.testing.assert_array_equal(r0[1], r1[1])
    assert not np.array_equal(np.nan_to_num(r0[1]), np.nan_to_num(r2[1]))


@pytest.mark.parametrize("name", ["crossing", "door", "random"])
def test_scenarios_have_events_in_the_scored_region(name):
    sc = sim.scenario(name)
    scored = sc.scored_cells()
    entered = left = 0
    for step in sim.simulate(sc, steps=30):
        entered += int((step.truth.entered & scored).sum())
        left += int((step.truth.left & scored).sum())
        assert step.grids[0].dtype == np.int8 and step.grids[0].shape == sc.geometry.shape
    assert entered > 20 and left > 20


def test_scan_mode_sees_only_the_current_scan():
    sc = sim.scenario("crossing")
    steps = list(sim.simulate(sc, steps=12, mode="scan"))
    maps = list(sim.simulate(sc, steps=12, mode="map"))
    for s, m in zip(steps, maps):
        np.testing.assert_array_equal(s.grids[1], s.scan_grids[1])
        seen = s.scan_grids[1] >= 0
        np.testing.assert_array_equal(m.grids[1][seen], s.scan_grids[1][seen])
    assert (maps[-1].grids[1] >= 0).sum() > (steps[-1].grids[1] >= 0).sum()


def test_unknown_scenario_and_bad_options():
    with pytest.raises(ParameterError, match="unknown scenario"):
        sim.scenario("nope")
    with pytest.raises(ParameterError, match="mode"):
        next(sim.simulate(sim.scenario("paper"), mode="both"))
    with pytest.raises(ParameterError, match="steps"):
        next(sim.simulate(sim.scenario("paper"), steps=0))
