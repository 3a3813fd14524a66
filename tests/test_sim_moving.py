"""The simulated moving robot (evgrid.sim.moving): its ground truth, its odometry, its laser, and
evgrid run on it end to end through the pipeline (evgrid.sim.moving_eval)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from evgrid.errors import ParameterError
from evgrid.sim import moving_eval
from evgrid.sim.moving import (
    MovingLaser,
    OdometryModel,
    cast_scene,
    moving_scenario,
    simulate_moving,
)
from evgrid.transforms import compose, interpolate_poses, inverse, transform_points, wrap_angle

SHORT = 12.0  # seconds: the south corridor, the first corner and a standing person behind it


@pytest.fixture(scope="module")
def short_run():
    return simulate_moving(moving_scenario(duration=SHORT), seed=0)


@pytest.fixture(scope="module")
def perfect_run():
    """The same run with a laser that always returns, exactly (same seeds, same geometry)."""
    sc = moving_scenario(duration=SHORT)
    perfect = dataclasses.replace(sc.laser, never_return=(), dropout_at_max=0.0,
                                  grazing_dropout=0.0, range_noise=0.0, nan_rate=0.0,
                                  nan_near=0.0)
    return simulate_moving(dataclasses.replace(sc, laser=perfect), seed=0)


def test_seeded(short_run):
    again = simulate_moving(moving_scenario(duration=SHORT), seed=0)
    assert len(again.scans) == len(short_run.scans) == 90
    for a, b in zip(again.scans[::10], short_run.scans[::10]):
        np.testing.assert_array_equal(a.ranges, b.ranges)
    np.testing.assert_array_equal(again.odometry_poses, short_run.odometry_poses)
    other = simulate_moving(moving_scenario(duration=SHORT), seed=1)
    assert not np.array_equal(other.odometry_poses, short_run.odometry_poses)


def test_cast_scene_hits_segment_and_circle():
    # one wall edge at x = 2 (from y=-1 to 1) and a circle of radius 0.5 at (1, 3)
    segments = (np.array([[2.0, -1.0]]), np.array([[0.0, 2.0]]), np.array([7]))
    origins = np.zeros((3, 2))
    directions = np.array([0.0, math.atan2(3.0, 1.0), math.pi])
    circles = np.tile(np.array([[[1.0, 3.0]]]), (3, 1, 1))
    ranges, hit, cos_inc = cast_scene(origins, directions, segments, circles, 0.5, 10.0)
    np.testing.assert_allclose(ranges[:2], [2.0, math.sqrt(10.0) - 0.5])
    assert ranges[2] == np.inf
    assert hit.tolist() == [7, -1, -2]
    np.testing.assert_allclose(cos_inc, [1.0, 1.0, 1.0])


def test_a_beam_towards_a_person_returns_at_the_persons_range(short_run):
    sc = short_run.scenario
    laser = sc.laser
    checked = matched = farther = 0
    for k in range(0, len(short_run.scans), 3):
        scan, truth = short_run.scans[k], short_run.people[k]
        times = scan.stamp + laser.beam_offsets()
        sensor = compose(short_run.true_robot(times), laser.extrinsic)
        directions = sensor[:, 2] + scan.angles
        for i in np.flatnonzero(truth.visible()):
            person = sc.people[i]
            legs = person.legs(times)  # (N, 2, 2)
            for leg in range(2):
                rel = legs[:, leg] - sensor[:, :2]
                distance = np.hypot(rel[:, 0], rel[:, 1])
                off = np.abs(wrap_angle(np.arctan2(rel[:, 1], rel[:, 0]) - directions))
                # beams aimed within half the leg's angular radius at its centre
                aimed = off * distance < 0.5 * person.leg_radius
                aimed &= np.isfinite(scan.ranges)
                for b in np.flatnonzero(aimed):
                    chord = math.sqrt(person.leg_radius**2 - (off[b] * distance[b]) ** 2)
                    checked += 1
                    expected = distance[b] - chord
                    matched += abs(scan.ranges[b] - expected) < 0.05
                    farther += scan.ranges[b] > expected + 0.05  # through a leg: never
        # the annotation: the body position in the true laser frame at the scan's stamp
        local = transform_points(inverse(short_run.laser_poses[k]), truth.world)
        np.testing.assert_allclose(truth.sensor, local, atol=1e-9)
    assert checked > 150  # 200 on this short run (more before the laser lost walkers)
    # the others are nearer: beams the other leg (a step width beside it, or a step ahead) or
    # another person intercepts first
    assert farther == 0
    assert matched / checked > 0.75, (matched, checked)


def test_walking_and_standing_truth(short_run):
    walking = np.array([t.walking for t in short_run.people])
    names = [p.name for p in short_run.scenario.people]
    standing = [i for i, n in enumerate(names) if n.startswith("standing")]
    assert not walking[:, standing].any()
    assert walking.sum() > 0
    seen = np.array([t.visible() for t in short_run.people])
    # standing 1 comes into view after the first corner, not before
    first_seen = np.flatnonzero(seen[:, standing[0]])
    assert first_seen.size and first_seen[0] > 40
    speeds = np.array([t.speed for t in short_run.people])
    assert np.all(speeds[walking] >= 0.3) and np.all(speeds[~walking] < 0.3)


def _lag(run, max_lag=0.4):
    """Odometry lag: the shift that best aligns its heading rate with the true one."""
    t = np.arange(1.0, run.scenario.duration - 1.0, 0.01)
    true_yaw = np.unwrap(run.true_robot(t)[:, 2])
    best, best_err = 0.0, np.inf
    for lag in np.arange(0.0, max_lag, 0.01):
        odom = interpolate_poses(run.odometry_stamps, run.odometry_poses, t + lag)
        rate = np.gradient(np.unwrap(odom[:, 2]), t)
        err = np.mean((rate - np.gradient(true_yaw, t)) ** 2)
        if err < best_err:
            best, best_err = lag, err
    return best


def test_odometry_lags_and_drifts(short_run):
    from evgrid.streams import Odometry, estimate_pose_lag

    assert _lag(short_run) == pytest.approx(0.15, abs=0.015)
    # evgrid run's estimate, from the scans and the odometry alone: measured 0.11 s here and on
    # one lap (0.14 s before the outer walls were glazed: fewer returns to align the scans by)
    odometry = Odometry("/odom", short_run.odometry_stamps, short_run.odometry_poses)
    assert estimate_pose_lag(short_run.scans, odometry)["lag"] == pytest.approx(0.13, abs=0.03)
    # drift: the odometry (read at its lag) against the truth, both relative to their start
    t = np.array([0.5, SHORT - 1.0])
    odom = interpolate_poses(short_run.odometry_stamps, short_run.odometry_poses, t + 0.15)
    true = short_run.true_robot(t)
    moved_odom = compose(inverse(odom[0]), odom[1])
    moved_true = compose(inverse(true[0]), true[1])
    error = np.hypot(*(moved_odom[:2] - moved_true[:2]))
    assert 0.03 < error < 0.5, error  # 10.5 m driven with a 1 % scale error and noise
    # no drift, no lag: the odometry is the truth
    sc = moving_scenario(duration=4.0)
    exact = dataclasses.replace(sc, odometry=OdometryModel(lag=0.0, scale_error=(0, 0),
                                                           noise=(0, 0)))
    run = simulate_moving(exact)
    t = np.arange(0.5, 3.5, 0.1)
    got = compose(inverse(run.true_robot(0.0)), run.true_robot(t))
    odom = interpolate_poses(run.odometry_stamps, run.odometry_poses, t)
    np.testing.assert_allclose(odom, got, atol=1e-9)


def test_laser_never_return_sectors_and_long_range_dropouts(short_run, perfect_run):
    laser = short_run.scenario.laser
    ranges = np.array([s.ranges for s in short_run.scans])
    exact = np.array([s.ranges for s in perfect_run.scans])
    sectors = laser.never_returns(short_run.scans[0].angles)
    assert sectors.sum() > 20
    assert not np.isfinite(ranges[:, sectors]).any()  # never a return there
    assert np.isposinf(ranges[:, sectors]).mean() > 0.95  # +inf; the rest NaN (no measurement)
    # beyond range_max nothing returns; within it, the farther the more no-returns
    assert not np.any(np.isfinite(ranges) & (ranges >= laser.range_max))
    outside = ~sectors[None, :] & np.isfinite(exact)
    near = outside & (exact < laser.dropout_from)
    far = outside & (exact > 0.5 * (laser.dropout_from + laser.range_max))
    near_lost = np.isposinf(ranges[near]).mean()
    far_lost = np.isposinf(ranges[far]).mean()
    # as the recording's surfaces (docs/sim_vs_real.py): under 2 % lost within 5 m, a fifth at
    # 8-11 m
    assert near_lost < 0.05 and 0.08 < far_lost < 0.3, (near_lost, far_lost)
    # NaN only where no return came, with MovingLaser.nan_probability of those beams outside
    # the sectors: more of them beside a near return
    lost = ~sectors[None, :] & ~np.isfinite(ranges)
    assert not np.isnan(ranges[np.isfinite(exact) & (exact < laser.dropout_from)
                               & np.isfinite(ranges)]).any()
    expected = np.array([laser.nan_probability(np.where(np.isnan(r), np.inf, r))
                         for r in ranges])
    # a beam stopped by the legs of a walker lost in this scan reports NaN with
    # Person.lost_nan
    checked = np.zeros(ranges.shape, dtype=bool)
    for k, on, _, _ in _leg_beams(short_run):  # every other scan
        checked[k] = True
        hit = _leg_beams_lost(short_run, k, on)
        expected[k, on[hit]] = short_run.scenario.people[0].lost_nan
    lost &= checked
    assert np.isnan(ranges[lost]).mean() == pytest.approx(expected[lost].mean(), abs=0.02)
    beside = lost & (expected > laser.nan_rate + 0.2)
    far = lost & (expected < laser.nan_rate + 0.01)
    assert beside.sum() > 500 and far.sum() > 500
    assert np.isnan(ranges[beside]).mean() > 0.3 > 0.15 > np.isnan(ranges[far]).mean()
    # returns carry the range noise (1 cm)
    both = np.isfinite(ranges) & np.isfinite(exact)
    assert np.std(ranges[both] - exact[both]) == pytest.approx(laser.range_noise, rel=0.2)


def test_nan_probability_by_the_nearest_return():
    laser = MovingLaser(nan_rate=0.1, nan_near=0.5, nan_gap=2.0, nan_range=4.0)
    inf = math.inf
    r = np.array([inf, 2.0, inf, inf, inf, 8.0, inf])
    p = laser.nan_probability(r)
    near2, near8 = 0.5 * math.exp(-0.5), 0.5 * math.exp(-2.0)
    assert p[1] == 0.0 and p[5] == 0.0  # returns report their range
    assert p[0] == pytest.approx(0.1 + near2)  # 1 beam from the return at 2 m
    assert p[2] == pytest.approx(0.1 + near2)
    assert p[3] == pytest.approx(0.1 + near2 * math.exp(-0.5))  # 2 beams from it (a tie: the
    # nearer beam first, the earlier one)
    assert p[4] == pytest.approx(0.1 + near8)  # 1 beam from the return at 8 m
    assert p[6] == pytest.approx(0.1 + near8)
    # a scan without returns, or without the rise, gives the flat rate
    np.testing.assert_allclose(laser.nan_probability(np.full(4, inf)), 0.1)
    flat = MovingLaser(nan_rate=0.1, nan_near=0.0)
    np.testing.assert_allclose(flat.nan_probability(r), [0.1, 0, 0.1, 0.1, 0.1, 0, 0.1])
    with pytest.raises(ParameterError, match="nan_near"):
        MovingLaser(nan_rate=0.6, nan_near=0.5)
    with pytest.raises(ParameterError, match="nan_gap"):
        MovingLaser(nan_gap=0.0)


def test_beams_are_taken_over_the_scan_period():
    sc = moving_scenario(duration=SHORT)
    laser = sc.laser
    # the recording's 6.51e-5 s a beam: 0.05 s for the 768 beams
    assert laser.time_increment * (laser.n_beams - 1) == pytest.approx(0.05, abs=0.001)
    still = dataclasses.replace(sc, laser=dataclasses.replace(laser, time_increment=0.0))
    run, skewless = simulate_moving(sc), simulate_moving(still)
    # in the corner the robot turns by about 0.04 rad during one scan
    k = int(10.0 / laser.scan_period)
    yaw = run.true_robot(run.scans[k].stamp + laser.beam_offsets())[:, 2]
    assert abs(yaw[-1] - yaw[0]) > 0.035
    a, b = run.scans[k].ranges, skewless.scans[k].ranges
    both = np.isfinite(a) & np.isfinite(b)
    assert abs(a[both][0] - b[both][0]) < 0.05  # the first beam: the same pose
    assert np.mean(np.abs(a[both] - b[both]) > 0.1) > 0.1  # later beams: another pose


def test_static_structure(short_run):
    # a point on a table leg (2 cm radius) and one in the middle of the corridor
    leg = next(o for o in short_run.scenario.static if o.name == "table 0 leg 0")
    centre = leg.footprint.mean(axis=0)
    d = short_run.static_distance([centre, [8.0, 1.6], [10.0, 6.0]])
    assert d[0] == 0.0 and d[2] == 0.0  # inside a leg, inside the inner block
    assert d[1] == pytest.approx(1.6 - 0.15 - 0.0, abs=0.8)
    from evgrid.grid import GridGeometry

    geo = GridGeometry(0.05, (60, 120), (4.0, 0.0))
    cells = short_run.static_cells(geo)
    r, c = geo.world_to_cell(*centre)
    assert cells[int(r), int(c)]  # the sub-cell leg holds its cell
    # the south wall's rows: a pier (x 6.0..6.3) is structure, the glass between piers is not
    assert cells[0:3, 41:45].all()
    assert not cells[0:3, 60:80].any()


def test_pipeline_finds_walking_people(short_run):
    plain, defaults, truth = moving_eval.run_configs(
        short_run, [moving_eval.config(n) for n in ("paper, plain", "defaults",
                                                     "defaults, true poses")])
    assert plain.steps == defaults.steps == len(short_run.scans)
    # measured 0.94 (63 of 67) plain, 0.93 with the defaults, at seed 0 (95 sightings before
    # the laser lost walkers for whole scans, Person.lost_after_seen)
    assert plain.people.walking > 55
    assert plain.people.recall >= 0.85 and defaults.people.recall >= 0.85
    # the laser model keeps walls from being flagged: measured 3.87 -> 1.97 objects per step
    assert plain.static_per_step > 1.0
    assert defaults.static_per_step < 0.6 * plain.static_per_step
    # the drifting, late odometry puts walls where they were not: measured 1.97 -> 1.04
    assert truth.static_per_step < 0.75 * defaults.static_per_step


def test_scan_poses_go_through_the_odometry(short_run):
    cfg = moving_eval.config("defaults")
    poses, ends = moving_eval.scan_poses(short_run, cfg)
    k = 40
    scan = short_run.scans[k]
    assert scan.time_increment == short_run.scenario.laser.time_increment > 0
    for got, stamp in ((poses[k], scan.stamp), (ends[k], scan.end_stamp)):
        odom = interpolate_poses(short_run.odometry_stamps, short_run.odometry_poses, stamp)
        np.testing.assert_allclose(got, compose(odom, short_run.extrinsic))
    truth, truth_ends = moving_eval.scan_poses(short_run,
                                               moving_eval.config("defaults, true poses"))
    np.testing.assert_allclose(truth, short_run.laser_poses)
    np.testing.assert_allclose(
        truth_ends[k], compose(short_run.true_robot(scan.end_stamp), short_run.extrinsic))


def test_config_checks():
    with pytest.raises(ParameterError, match="method"):
        moving_eval.MovingConfig("x", "y", method="nope")
    with pytest.raises(ParameterError, match="PipelineParams"):
        moving_eval.MovingConfig("x", "y", pipeline={"resolutoin": 0.1})
    with pytest.raises(ParameterError, match="unknown configuration"):
        moving_eval.config("nope")
    with pytest.raises(ParameterError, match="n_beams"):
        MovingLaser(n_beams=1)
    with pytest.raises(ParameterError, match="lag"):
        OdometryModel(lag=-1.0)
    names = [c.name for c in moving_eval.CONFIGS]
    assert len(set(names)) == len(names) and names[0] == "paper, plain"


def test_table_lists_every_config(short_run):
    scores = [moving_eval.run_config(short_run, moving_eval.config("paper, plain"))]
    table = moving_eval.format_table(scores)
    assert table.count("\n") == 2 and "| paper, plain (" in table
    json.dumps(scores[0].as_dict())


def test_demo_moving_writes_metrics_and_pictures(tmp_path, capsys):
    from PIL import Image

    from evgrid.cli import main
    from evgrid.cli.demo_moving import DEMO_CONFIGS

    out = tmp_path / "demo"
    assert main(["demo", "--scenario", "moving", "--out", str(out), "--steps", "8"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert (metrics["scenario"], metrics["steps"], metrics["seed"]) == ("moving", 8, 0)
    assert list(metrics["configs"]) == list(DEMO_CONFIGS)
    for scores in metrics["configs"].values():
        assert scores["steps"] == 8 and set(scores["people"]) >= {"recall", "precision"}
    assert (out / "summary.png").stat().st_size > 1000
    with Image.open(out / "run.gif") as gif:
        assert gif.n_frames == 8
    assert "| paper, plain (" in capsys.readouterr().out
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]
    assert main(["demo", "--scenario", "moving", "--out", str(out), "--steps", "0"]) == 2


def _relative_errors(poses, truth):
    from evgrid.transforms import compose, inverse

    err = np.array([compose(inverse(poses[k]), poses[k + 1])
                    - compose(inverse(truth[k]), truth[k + 1]) for k in range(len(poses) - 1)])
    return np.hypot(err[:, 0], err[:, 1]).mean(), np.abs(wrap_angle(err[:, 2])).mean()


def test_scan_matching_corrects_the_odometry_between_scans(short_run):
    truth = short_run.laser_poses

    def errors(name):
        return _relative_errors(moving_eval.scan_poses(short_run, moving_eval.config(name))[0],
                                truth)

    odom_xy, odom_yaw = errors("defaults")
    matched_xy, matched_yaw = errors("defaults + scan matching")
    laser_xy, laser_yaw = errors("defaults, laser odometry")
    # measured per scan: odometry 12.1 mm and 0.30 deg, --scan-matching 6.8 mm and 0.13 deg,
    # laser odometry 3.8 mm and 0.07 deg
    assert matched_yaw < 0.9 * odom_yaw and matched_xy < odom_xy
    assert laser_yaw < 0.75 * odom_yaw and laser_xy < 0.8 * odom_xy


def test_standing_people_are_flagged_through_beams_without_a_return(short_run, perfect_run):
    # The short run ends after the first corner, where a standing person comes into view. With
    # the laser model before silent_turn and dropout_gap, beams of the never-return sectors and
    # dropouts pass through her unseen, free her cells, and the next scan flags them; with a
    # laser whose beams always return (same world, same true poses) that cause is gone.
    # Measured at seed 0: near standing 13 -> 0, on structure 1.12 -> 0.07 per step, and recall
    # 0.92 -> 0.91: some walking people too were "found" through beams that passed through them.
    old = dataclasses.replace(moving_eval.config("defaults, no silent turn"),
                              pipeline={"silent_turn": None, "dropout_gap": 0}, poses="truth")
    new = moving_eval.config("defaults, true poses")
    old_real, new_real = moving_eval.run_configs(short_run, [old, new])
    (old_perfect,) = moving_eval.run_configs(perfect_run, [old])
    assert old_real.people.near_standing >= 5
    assert old_perfect.people.near_standing <= 0.2 * old_real.people.near_standing
    assert old_perfect.static_per_step < 0.1 * old_real.static_per_step
    assert old_perfect.people.recall < old_real.people.recall
    # the defaults take some of it away before the robot has turned through 45 degrees
    # (measured 1.06 per step on structure, 13 near standing, recall 0.92)
    assert new_real.static_per_step < old_real.static_per_step
    assert new_real.people.near_standing <= old_real.people.near_standing
    assert new_real.people.recall >= 0.8


def test_legs_stand_and_swing():
    from evgrid.sim.moving import Person
    from evgrid.sim.scene import Track

    # walking +x at 1.2 m/s: one 1.2 m gait cycle a second
    walker = Person(Track.from_path(np.array([[0.0, 0.0], [20.0, 0.0]]), 1.2), lean=0.0)
    t = np.arange(2.0, 6.0, 0.01)
    legs = walker.legs(t)  # (T, 2, 2)
    speed = np.hypot(*np.diff(legs, axis=0).transpose(2, 0, 1)) / 0.01  # (T - 1, 2)
    for leg in range(2):
        standing = speed[:, leg] < 1e-9
        # a foot stands for the stance share of the cycle (60 %) and swings in the rest, at
        # 2.5 times the body's speed on average and pi / 2 of that at its fastest
        assert standing.mean() == pytest.approx(walker.stance, abs=0.02)
        assert speed[~standing, leg].mean() == pytest.approx(1.2 / (1 - walker.stance), rel=0.05)
        assert speed[:, leg].max() == pytest.approx(0.5 * math.pi * 3.0, rel=0.05)
    # the feet a step width apart sideways, half a cycle apart: at most a 0.6 m step between them
    np.testing.assert_allclose(np.abs(legs[:, 0, 1] - legs[:, 1, 1]), walker.leg_spread)
    assert np.abs(legs[:, 0, 0] - legs[:, 1, 0]).max() == pytest.approx(0.6, abs=0.01)
    # the scan plane lean of the way up to the hip: a stance leg moves at lean times the body
    leaning = Person(walker.track, lean=0.39).legs(t)
    slow = np.hypot(*np.diff(leaning, axis=0).transpose(2, 0, 1)) / 0.01
    assert slow.min() == pytest.approx(0.39 * 1.2, rel=0.01)
    # standing still from the start: both feet under the body
    still = Person(Track.still(3.0, 4.0, 0.5))
    np.testing.assert_allclose(still.legs(np.array([0.0, 7.0])).mean(axis=1), [[3.0, 4.0]] * 2)
    with pytest.raises(ParameterError, match="stance"):
        Person(walker.track, stance=0.4)


def test_the_stance_legs_offset_spans_a_step_of_the_scan_plane():
    """``docs/legs.py --steps``' Person model: the leg in stance lies ``(1 - lean)`` of the way
    from its foot to the body, the foot standing while the body walks the stance share of a
    1.2 m cycle; with the next foot taken over when it lands (the leg placed last in double
    support), the offset from the body runs over ``(1 - lean) * stride / 2`` (0.61 * 0.6 =
    0.366 m), uniformly: standard deviation ``0.366 / sqrt(12) = 0.106 m``."""
    import sys
    from pathlib import Path

    from evgrid.sim.moving import Person
    from evgrid.sim.scene import Track

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs"))
    import legs

    person = Person(Track.still(0.0, 0.0, 0.0))
    for speed in (1.1, 1.5):
        offsets = legs.person_offsets(person, speed)
        assert np.ptp(offsets) == pytest.approx(0.61 * 0.6, abs=2e-3)
        assert offsets.std() == pytest.approx(0.61 * 0.6 / math.sqrt(12), abs=2e-3)
    offsets = legs.person_offsets(dataclasses.replace(person, lean=0.0, stride=1.0), 1.3)
    assert np.ptp(offsets) == pytest.approx(0.5, abs=2e-3)


def test_legs_swing_in_the_rest_of_the_cycle():
    from evgrid.sim.moving import Person
    from evgrid.sim.scene import Track

    walker = Person(Track.from_path(np.array([[0.0, 0.0], [20.0, 0.0]]), 1.2), lean=0.0)
    t = np.arange(2.0, 6.0, 0.01)
    swinging = walker.swinging(t)  # (T, 2)
    speed = np.hypot(*np.diff(walker.legs(t), axis=0).transpose(2, 0, 1)) / 0.01
    for leg in range(2):
        # a leg swings exactly while its foot moves: the share of the cycle off the floor
        assert swinging[:, leg].mean() == pytest.approx(1.0 - walker.stance, abs=0.02)
        # a foot on the floor stands still; a foot in the air moves (but for the instants it
        # lifts and sets down, where the swing starts and ends at rest)
        step_swings = swinging[:-1, leg] & swinging[1:, leg]
        assert (speed[~swinging[:-1, leg] & ~swinging[1:, leg], leg] < 1e-9).all()
        assert (speed[step_swings, leg] > 0.05).mean() > 0.95
    assert not (swinging[:, 0] & swinging[:, 1]).any()  # one foot always on the floor
    assert not Person(Track.still(3.0, 4.0)).swinging(t).any()
    with pytest.raises(ParameterError, match="swing_returns"):
        Person(walker.track, swing_returns=1.5)


def _leg_beams(run):
    """Per scan: the beams whose first hit is a leg, and whether that leg returns nothing (it
    swings, or the laser lost its walker in this scan)."""
    from evgrid.sim.moving import _segments

    sc = run.scenario
    laser = sc.laser
    segments = _segments(sc.in_plane())
    out = []
    for k in range(0, len(run.scans), 2):
        times = run.scans[k].stamp + laser.beam_offsets()
        sensor = compose(run.true_robot(times), laser.extrinsic)
        legs = np.concatenate([p.legs(times) for p in sc.people], axis=1)
        swinging = np.concatenate([p.swinging(times) for p in sc.people], axis=1)
        ranges, hit, _ = cast_scene(sensor[:, :2], sensor[:, 2] + run.scans[k].angles,
                                    segments, legs, sc.people[0].leg_radius, laser.range_max)
        on = np.flatnonzero((hit < 0) & (hit >= -legs.shape[1]) & ~laser.never_returns(
            run.scans[k].angles))
        leg = -1 - hit[on]
        out.append((k, on, ranges[on], swinging[on, leg] | run.people[k].lost[leg // 2]))
    return out


def _leg_beams_lost(run, k, on):
    """Of the leg beams ``on`` of scan ``k`` (:func:`_leg_beams`), those on a lost walker."""
    from evgrid.sim.moving import _segments

    sc = run.scenario
    times = run.scans[k].stamp + sc.laser.beam_offsets()
    sensor = compose(run.true_robot(times), sc.laser.extrinsic)
    legs = np.concatenate([p.legs(times) for p in sc.people], axis=1)
    _, hit, _ = cast_scene(sensor[:, :2], sensor[:, 2] + run.scans[k].angles,
                           _segments(sc.in_plane()), legs, sc.people[0].leg_radius,
                           sc.laser.range_max)
    return run.people[k].lost[(-1 - hit[on]) // 2]


def _one_leg_share(run):
    """Share of the walking people's sightings (3 beams or more, 1-7.5 m) whose returns within
    0.4 m form one run (consecutive returns at most 5 cm apart), as docs/sim_vs_real.py counts."""
    single = total = 0
    for scan, truth in zip(run.scans, run.people):
        hit = scan.returns()
        points = np.column_stack((scan.ranges[hit] * np.cos(scan.angles[hit]),
                                  scan.ranges[hit] * np.sin(scan.angles[hit])))
        distance = np.hypot(*truth.sensor.T)
        for i in np.flatnonzero(truth.visible(3) & truth.walking & (distance >= 1.0)
                                & (distance <= 7.5)):
            on = points[np.hypot(*(points - truth.sensor[i]).T) <= 0.4]
            gaps = np.hypot(*np.diff(on, axis=0).T) > 0.05
            runs = [r for r in np.split(on, np.flatnonzero(gaps) + 1) if len(r) >= 2]
            total += 1
            single += len(runs) == 1
    return single / total, total


def test_a_swinging_leg_returns_nothing_and_hides_what_is_behind(short_run):
    swung = stood = stood_returned = 0
    for k, beams, ranges, swinging in _leg_beams(short_run):
        got = short_run.scans[k].ranges[beams]
        # on a swinging leg (or a lost walker's): no return (inf or NaN), never a range from
        # behind it
        assert not np.isfinite(got[swinging]).any()
        swung += int(swinging.sum())
        # on a leg in stance: its range, up to the noise (the rest: dropouts)
        standing = ~swinging
        stood += int(standing.sum())
        with np.errstate(invalid="ignore"):  # inf - inf
            stood_returned += int((np.abs(got[standing] - ranges[standing]) < 0.05).sum())
    assert swung > 100 and stood > 100
    assert stood_returned / stood > 0.9
    share, sightings = _one_leg_share(short_run)
    assert sightings > 30  # 50 on this short run (more before the laser lost walkers)
    assert share > 0.6, share  # the recording: 0.80 (docs/legs.py)


def test_swing_returns_one_gives_both_legs():
    sc = moving_scenario(duration=SHORT)
    both = dataclasses.replace(sc, people=tuple(dataclasses.replace(
        p, swing_returns=1.0, lost_after_seen=(0.0, 0.0)) for p in sc.people))
    run = simulate_moving(both, seed=0)
    returned = total = 0
    for k, beams, ranges, swinging in _leg_beams(run):
        got = run.scans[k].ranges[beams][swinging]
        total += len(got)
        with np.errstate(invalid="ignore"):  # inf - inf
            returned += int((np.abs(got - ranges[swinging]) < 0.05).sum())
    assert total > 100 and returned / total > 0.9
    share, _ = _one_leg_share(run)
    assert share < 0.4, share  # both legs seen in most sightings (the simulation before)


def _with_people(duration, **changes):
    sc = moving_scenario(duration=duration)
    return simulate_moving(dataclasses.replace(sc, people=tuple(
        dataclasses.replace(p, **changes) for p in sc.people)), seed=0)


def test_a_lost_walker_returns_nothing_and_hides_what_is_behind():
    # always lost: no walking person returns a beam, a standing one does; a lost walker's legs
    # still stop their beams, which report NaN (lost_nan 1) instead of what lies behind
    run = _with_people(SHORT, lost_after_seen=(1.0, 1.0), lost_after_lost=(1.0, 1.0),
                       lost_nan=1.0)
    walking = np.array([t.speed > 0 for t in run.people])
    lost = np.array([t.lost for t in run.people])
    beams = np.array([t.beams for t in run.people])
    np.testing.assert_array_equal(lost, walking)
    assert walking.sum() > 100 and (beams[walking] == 0).all()
    assert beams[~walking].sum() > 20  # the standing person behind the corner is seen
    stopped = 0
    for k, on, _, unseen in _leg_beams(run):
        got = run.scans[k].ranges[on]
        assert np.isnan(got[unseen]).all()
        stopped += int(unseen.sum())
    assert stopped > 100


def test_a_scan_loses_a_walker_by_a_chain_over_the_scans():
    # never lost twice in a row, else lost with 0.5: a third of the walking scans (the chain's
    # stationary share a / (1 + a) for a = 0.5), and a person standing still never
    run = _with_people(30.0, lost_after_seen=(0.5, 0.5), lost_after_lost=(0.0, 0.0))
    lost = np.array([t.lost for t in run.people])  # (K, P)
    walking = np.array([t.speed > 0 for t in run.people])
    assert not (lost[1:] & lost[:-1]).any()
    assert not lost[~walking].any()
    assert lost[walking].mean() == pytest.approx(1 / 3, abs=0.04)
    # lost only beyond lost_from: exactly the walking scans of a person farther from the laser
    far = _with_people(8.0, lost_after_seen=(0.0, 1.0), lost_after_lost=(0.0, 1.0),
                       lost_from=4.0)
    distance = np.array([np.hypot(*t.sensor.T) for t in far.people])
    moving = np.array([t.speed > 0 for t in far.people])
    got = np.array([t.lost for t in far.people])
    np.testing.assert_array_equal(got, moving & (distance > 4.0))
    assert got.any() and (moving & ~got).any()
    # never lost: the laser's beams are those of a run whose chain never fires, draw for draw
    base = _with_people(4.0, lost_after_seen=(0.0, 0.0))
    again = _with_people(4.0, lost_after_seen=(0.0, 0.0), lost_after_lost=(1.0, 1.0))
    for a, b in zip(base.scans, again.scans):
        np.testing.assert_array_equal(a.ranges, b.ranges)
    assert not np.array([t.lost for t in base.people]).any()
    with pytest.raises(ParameterError, match="lost_after_seen"):
        dataclasses.replace(base.scenario.people[0], lost_after_seen=(0.5,))
    with pytest.raises(ParameterError, match="lost_nan"):
        dataclasses.replace(base.scenario.people[0], lost_nan=2.0)
