"""evgrid.pipeline: synchronisation, the hit/miss memory, the rolling window, real recordings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbag_factory import corridor_ranges

from conftest import SHARED_DATA
from evgrid.errors import InputFormatError, ParameterError
from evgrid.io import read_carmen, read_topic
from evgrid.metrics import static_scene_figures
from evgrid.pipeline import (
    HitMissMemory,
    Pipeline,
    PipelineParams,
    SensorSpec,
    run_still,
    synchronise,
)
from evgrid.sensors import Scan

STATIONARY = SHARED_DATA / "leg_tracker" / "demo_stationary_simple_environment.bag"
TWO_LASERS = SHARED_DATA / "obstacle_detector" / "scans_demo.bag"
INTEL = SHARED_DATA / "carmen" / "intel-corrected.log.gz"
# SOURCES.md, from obstacle_detector's launch/demo.launch (x y yaw)
FRONT = (0.23565, -0.0005, 0.0)
REAR = (-0.23832, 0.00542, 3.141592)


# ---- synchronisation --------------------------------------------------------------------------


def test_synchronise_by_hand():
    clock = [0.00, 0.10, 0.20, 0.30]
    other = [0.31, 0.02, 0.14, 0.16]  # unsorted on purpose
    pairs = synchronise([clock, other], tolerance=0.05)
    # 0.00 -> 0.02 (index 1); 0.10 -> 0.14 (index 2, 0.04 away); 0.20 -> 0.16 (index 3);
    # 0.30 -> 0.31 (index 0)
    np.testing.assert_array_equal(pairs, [[0, 1], [1, 2], [2, 3], [3, 0]])
    tight = synchronise([clock, other], tolerance=0.015)
    np.testing.assert_array_equal(tight[:, 1], [-1, -1, -1, 0])
    # ties go to the earlier message; an empty stream pairs nothing
    np.testing.assert_array_equal(synchronise([[1.0], [0.9, 1.1]], tolerance=0.2)[:, 1], [0])
    np.testing.assert_array_equal(synchronise([[1.0], []], tolerance=1.0)[:, 1], [-1])
    with pytest.raises(ParameterError, match="tolerance"):
        synchronise([clock], tolerance=-1.0)


# ---- hit/miss memory --------------------------------------------------------------------------


def _memory_twin(grids, decay, ratio, min_weight):
    """Per cell, the obvious loop: decayed counts of 100s and 0s."""
    out = []
    hits = np.zeros(grids[0].shape)
    misses = np.zeros(grids[0].shape)
    for g in grids:
        o = np.full(g.shape, -1, np.int8)
        for idx in np.ndindex(g.shape):
            hits[idx] = hits[idx] * decay + (g[idx] == 100)
            misses[idx] = misses[idx] * decay + (g[idx] == 0)
            w = hits[idx] + misses[idx]
            if w > min_weight:
                o[idx] = 100 if hits[idx] / w > ratio else 0
        out.append(o)
    return out


def test_memory_against_its_twin(rng):
    grids = [rng.choice(np.array([-1, 0, 100], np.int8), size=(6, 5)) for _ in range(12)]
    mem = HitMissMemory((6, 5), decay=0.7, occupied_ratio=0.25, min_weight=0.5)
    for got, want in zip([mem.update(g) for g in grids], _memory_twin(grids, 0.7, 0.25, 0.5)):
        np.testing.assert_array_equal(got, want)


def test_memory_keeps_a_wall_through_one_grazing_miss():
    mem = HitMissMemory((1, 1), decay=0.7, occupied_ratio=0.25, min_weight=0.5)
    seq = [100, 100, 100, 0, 100]
    # after three hits (2.19), one miss: 1.533 / 2.533 = 0.61 > 0.25, still occupied
    assert [int(mem.update(np.array([[v]], np.int8))[0, 0]) for v in seq] == [100] * 5
    person = HitMissMemory((1, 1), decay=0.7, occupied_ratio=0.25, min_weight=0.5)
    out = [int(person.update(np.array([[v]], np.int8))[0, 0]) for v in [0] * 10 + [100]]
    # steady misses 1 / (1 - 0.7) = 3.33: one hit gives 1 / (1 + 0.7 * 3.33) = 0.30 > 0.25
    assert out[-2:] == [0, 100]


# ---- the pipeline on synthetic scenes ---------------------------------------------------------


def _scan(ranges, stamp=0.0, *, angle_min=-math.pi / 2, inc=None, range_max=8.0):
    ranges = np.asarray(ranges, dtype=np.float64)
    inc = math.pi / (len(ranges) - 1) if inc is None else inc
    return Scan(ranges, angle_min=angle_min, angle_increment=inc, range_min=0.05,
                range_max=range_max, stamp=stamp, frame_id="laser")


def test_moving_robot_in_a_corridor_flags_the_crossing_person_not_the_walls():
    # The robot drives 0.05 m per step along a corridor (walls at y = +-1.5); the window must
    # shift under it; a person crosses 3.5 m down the corridor.
    params = PipelineParams((SensorSpec("/scan"),), resolution=0.1, size=8.0, fixed_frame="odom")
    pipe = Pipeline(params)
    angles = np.linspace(-2.0, 2.0, 361)
    origins, wall_flags, wall_occupied, person_hits = [], 0, 0, 0
    for k in range(40):
        pose = (0.05 * k, 0.0, 0.0)
        person = (3.5, -1.2 + 0.08 * k)
        scan = _scan(corridor_ranges(pose, angles, person=person), 0.1 * k,
                     angle_min=-2.0, inc=float(angles[1] - angles[0]), range_max=10.0)
        out = pipe.step(0.1 * k, [scan], [pose])
        origins.append(out.geometry.origin)
        x, y = out.geometry.cell_centers()
        wall = np.abs(np.abs(y) - 1.5) < 0.15
        wall_flags += int((out.recently_occupied & wall).sum())
        wall_occupied += int(((out.state == 1) & wall).sum())
        for obj in out.objects:
            if obj.kind == "recently_occupied" and math.hypot(obj.x - person[0],
                                                              obj.y - person[1]) < 0.5:
                person_hits += 1
                break
    assert len({o for o in origins}) > 5  # the window followed the robot
    assert origins[-1][0] - origins[0][0] == pytest.approx(0.05 * 39, abs=0.1)
    # the person is inside the corridor (|y| < 1.25) for 31 steps; measured: 19 flagged
    assert person_hits >= 15
    # measured: 12 wall flags against 3908 occupied wall cell-steps (0.3 %)
    assert wall_occupied > 3000
    assert wall_flags / wall_occupied < 0.01


def test_nan_ranges_are_no_measurement():
    params = PipelineParams((SensorSpec("/scan"),), resolution=0.1, size=6.0,
                            sensor_grid="scan")

    def grid(ranges):
        return Pipeline(params).step(0.0, [_scan(ranges)], [(0, 0, 0)]).sensor_grids[0]

    ranges = np.full(91, 2.0)
    with_nan, invalid = ranges.copy(), ranges.copy()
    with_nan[40:50] = np.nan
    invalid[40:50] = 0.01  # below range_min: REP 117's other "contributes nothing"
    np.testing.assert_array_equal(grid(with_nan), grid(invalid))
    assert (grid(with_nan) >= 0).sum() < (grid(ranges) >= 0).sum()


def test_missing_scan_is_unknown_and_bad_steps_are_refused():
    params = PipelineParams((SensorSpec("/a"), SensorSpec("/b")), resolution=0.5, size=4.0)
    pipe = Pipeline(params)
    out = pipe.step(0.0, [_scan(np.full(9, 1.0)), None], [(0, 0, 0), None])
    assert (out.sensor_grids[1] == -1).all()
    with pytest.raises(InputFormatError, match="one scan and one pose per sensor"):
        pipe.step(0.1, [_scan(np.full(9, 1.0))], [(0, 0, 0)])
    with pytest.raises(InputFormatError, match="has no pose"):
        pipe.step(0.1, [_scan(np.full(9, 1.0)), _scan(np.full(9, 1.0))], [(0, 0, 0), None])
    with pytest.raises(InputFormatError, match="must be finite"):
        pipe.step(0.1, [_scan(np.full(9, 1.0)), None], [(0, np.nan, 0), None])
    with pytest.raises(ParameterError, match="alpha_sensors"):
        from evgrid.detector import DetectorParams

        PipelineParams((SensorSpec("/a"),), detector=DetectorParams(alpha_sensors=(0.1, 0.1)))


# ---- real recordings --------------------------------------------------------------------------


def _run(specs, streams, poses, steps, **kw):
    return run_still(PipelineParams(tuple(specs), size=12.0, **kw), streams, poses, max_steps=steps)


def _figures(outs):
    figures = static_scene_figures(outs)
    figures["steps_with_person"] = figures["steps_with_mover"]
    return figures


@pytest.mark.realdata
@pytest.mark.skipif(not STATIONARY.exists(), reason="../shared/data is absent")
def test_stationary_bag_flags_walking_people_and_almost_no_wall():
    scans = read_topic(STATIONARY, "/scan")
    spec = SensorSpec("/scan")
    # the plain inverse model (the laser model of issue 14 off), memory against raw scan grids
    plain = dict(no_return_range=None, hit_margin=0.0, grazing_angle=None, deskew=False)
    memory = _figures(_run([spec], [scans], [(0, 0, 0)], 300, **plain))
    raw = _figures(_run([spec], [scans], [(0, 0, 0)], 300, sensor_grid="scan", **plain))
    model = _figures(_run([spec], [scans], [(0, 0, 0)], 300))
    # The laser model's defaults (hit margin, grazing incidence) cut the wall flags further,
    # keeping the people (measured: 0.29 % of the steps, 77 % of the steps with a mover).
    assert model["wall_flag_rate"] < 0.5 * memory["wall_flag_rate"]
    assert model["steps_with_person"] > 0.7
    # Measured on the first 300 steps (30 s): memory grids flag a wall cell in 1.6 % of the
    # steps (raw scan grids 3.2 %), 79 % of the steps have a recently occupied object more
    # than 0.3 m from any wall (one or two people walk there from about 5 s on), and such
    # objects outnumber those near walls 621 to 176 (raw scan grids: 594 to 488).
    assert memory["wall_cells"] >= 80  # the two walls on the right and the one ahead
    assert memory["wall_flag_rate"] < 0.025
    assert memory["wall_flag_rate"] < 0.7 * raw["wall_flag_rate"]
    assert memory["steps_with_person"] > 0.7
    assert memory["off_wall_objects"] > 2.5 * memory["on_wall_objects"]
    assert raw["off_wall_objects"] < 2 * raw["on_wall_objects"]


@pytest.mark.realdata
@pytest.mark.skipif(not TWO_LASERS.exists(), reason="../shared/data is absent")
def test_two_laser_bag_flags_the_moving_object():
    front = read_topic(TWO_LASERS, "/front_scan")
    rear = read_topic(TWO_LASERS, "/rear_scan")
    specs = [SensorSpec("/front_scan", extrinsic=FRONT), SensorSpec("/rear_scan", extrinsic=REAR)]
    both = _figures(_run(specs, [front, rear], [FRONT, REAR], 331))
    # Algorithm 1 decides only cells both lasers see (one informative and one vacuous sensor
    # disagree by DifBetP 0.475 > eta2 = 0.25), so with both sensors the object is flagged only
    # in the overlap of their views, to the robot's right: measured 14 objects, none on a wall.
    assert both["off_wall_objects"] >= 8
    assert both["on_wall_objects"] <= 1
    rear_only = _figures(_run(specs[1:], [rear], [REAR], 330))
    # the rear laser alone follows the object through its whole view: 41 % of the steps
    assert rear_only["steps_with_person"] > 0.3


@pytest.mark.realdata
@pytest.mark.skipif(not INTEL.exists(), reason="../shared/data is absent")
def test_carmen_log_builds_a_static_map_with_few_flags():
    log = read_carmen(INTEL)
    pipe = Pipeline(PipelineParams((SensorSpec("FLASER"),), resolution=0.1, size=20.0))
    flagged = occupied = 0
    for scan, pose in zip(log.scans[:200], log.laser_poses[:200]):
        out = pipe.step(scan.stamp, [scan], [pose])
        flagged += int(out.recently_occupied.sum())
        occupied += int((out.state == 1).sum())
    # measured: 18 recently occupied cells per step against 234 occupied (7.8 %), on a log
    # whose scans are about 3 s and up to a metre apart
    assert occupied / 200 > 150
    assert flagged / occupied < 0.12
