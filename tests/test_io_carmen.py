"""evgrid.io.carmen: FLASER and ODOM lines, plain and gzip; the Intel Research Lab log."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest
from conftest import SHARED_DATA

from evgrid.errors import InputFormatError
from evgrid.io import read_carmen

INTEL = SHARED_DATA / "carmen" / "intel-corrected.log.gz"

LOG = """# CARMEN Logfile
PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 0.5 0.25 0.1 0 0 0 10.0 host 10.0
FLASER 180 {ranges} 1.0 2.0 0.5 1.1 2.1 0.6 10.5 host 10.5
NEFF 15
ODOM 0.6 0.25 0.1 0 0 0 10.7 host 10.7
"""


def _ranges():
    values = [f"{1.0 + 0.01 * i:.2f}" for i in range(180)]
    values[3] = "81.83"  # SICK no-return value
    values[4] = "nan"
    return " ".join(values)


@pytest.mark.parametrize("gz", [False, True])
def test_small_log_by_hand(tmp_path, gz):
    text = LOG.format(ranges=_ranges())
    path = tmp_path / ("a.log.gz" if gz else "a.log")
    if gz:
        with gzip.open(path, "wt") as handle:
            handle.write(text)
    else:
        path.write_text(text)
    log = read_carmen(path)
    assert len(log.scans) == 1
    scan = log.scans[0]
    # 180 readings: -90 deg in 1 deg steps, the last at +89 deg (CARMEN's guess for old logs)
    assert scan.n_beams == 180
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_increment == pytest.approx(math.radians(1.0))
    assert scan.angle_max == pytest.approx(math.radians(89.0))
    assert scan.stamp == 10.5 and scan.range_max == 80.0 and scan.frame_id == "laser"
    assert np.isposinf(scan.ranges[3]) and np.isnan(scan.ranges[4])
    assert scan.ranges[0] == 1.0 and scan.ranges[179] == pytest.approx(2.79)
    np.testing.assert_allclose(log.laser_poses, [[1.0, 2.0, 0.5]])
    np.testing.assert_allclose(log.odom_poses, [[1.1, 2.1, 0.6]])
    np.testing.assert_allclose(log.odom_stamps, [10.0, 10.7])
    np.testing.assert_allclose(log.odom, [[0.5, 0.25, 0.1], [0.6, 0.25, 0.1]])
    assert log.params == {"robot_frontlaser_offset": "0.0"}


def test_malformed_lines_name_their_number(tmp_path):
    path = tmp_path / "bad.log"
    path.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\nFLASER 180 1 2 3\n")
    with pytest.raises(InputFormatError, match="bad.log line 2: malformed FLASER"):
        read_carmen(path)
    path.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(InputFormatError, match="no FLASER line"):
        read_carmen(path)
    with pytest.raises(InputFormatError, match="does not exist"):
        read_carmen(tmp_path / "none.log")


def test_truncated_gzip_is_an_input_error(tmp_path):
    if not INTEL.exists():
        pytest.skip("../shared/data is absent")
    cut = tmp_path / "cut.log.gz"
    data = INTEL.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputFormatError, match="cannot read CARMEN log"):
        read_carmen(cut)


def test_intel_log_reads_as_sources_md_describes():
    if not INTEL.exists():
        pytest.skip("../shared/data is absent")
    log = read_carmen(INTEL)
    # SOURCES.md: 910 FLASER lines with 180 beams, 14541 ODOM lines, about 2650 s
    assert len(log.scans) == 910 and {s.n_beams for s in log.scans} == {180}
    assert len(log.odom) == 14541
    stamps = log.stamps
    assert stamps[-1] - stamps[0] == pytest.approx(2650, abs=50)
    ranges = np.concatenate([s.ranges for s in log.scans])
    # measured: 2.5 % of the readings are the 81.83 m no-return value
    assert np.isposinf(ranges).mean() == pytest.approx(0.0255, abs=0.002)
    assert not np.isnan(ranges).any() and ranges.min() == pytest.approx(0.23)
    assert log.params["robot_frontlaser_offset"] == "0.0"
    # corrected log: the laser poses and the odometry columns are the same here
    np.testing.assert_allclose(log.laser_poses, log.odom_poses)


def test_odometry_laser_poses_interpolate_the_odom_lines(tmp_path):
    path = tmp_path / "a.log"
    text = LOG.format(ranges=_ranges()).replace("robot_frontlaser_offset 0.0",
                                                "robot_frontlaser_offset 0.2")
    path.write_text(text)
    log = read_carmen(path)
    # scan at 10.5 s: 5/7 of the way from ODOM (0.5, 0.25) at 10.0 to (0.6, 0.25) at 10.7,
    # heading 0.1; the laser sits 0.2 m ahead along it
    x = 0.5 + 0.1 * 5 / 7 + 0.2 * math.cos(0.1)
    np.testing.assert_allclose(log.odometry_laser_poses(), [[x, 0.25 + 0.2 * math.sin(0.1), 0.1]])
    no_odom = tmp_path / "b.log"
    no_odom.write_text("\n".join(line for line in text.splitlines() if not line.startswith("ODOM")))
    with pytest.raises(InputFormatError, match="no ODOM line"):
        read_carmen(no_odom).odometry_laser_poses()


def test_intel_odometry_differs_from_the_corrected_poses_as_sources_md_says():
    if not INTEL.exists():
        pytest.skip("../shared/data is absent")
    log = read_carmen(INTEL)
    odom = log.odometry_laser_poses()
    assert odom.shape == (910, 3) and np.isfinite(odom).all()
    # not the corrected poses: SOURCES.md measured a median of 5.3 cm between them (nearest
    # earlier ODOM line; interpolated: 5.2 cm); the steps between scans stay close (median
    # 0.63 m against 0.67 m, differing by 3.3 cm)
    assert 0.02 < np.median(np.hypot(*(odom - log.laser_poses)[:, :2].T)) < 0.2
    step_odom = np.hypot(*np.diff(odom[:, :2], axis=0).T)
    step_corrected = np.hypot(*np.diff(log.laser_poses[:, :2], axis=0).T)
    assert np.median(np.abs(step_odom - step_corrected)) < 0.1
    assert np.median(step_corrected) == pytest.approx(np.median(step_odom), rel=0.1)


def test_iter_carmen_reads_line_by_line(tmp_path):
    # evgrid run reads a log twice, lazily: once without ranges (stamps, poses, ODOM), once
    # for the scans; neither holds the log
    from evgrid.io import iter_carmen
    from evgrid.io.carmen import CarmenLaser, CarmenOdom

    path = tmp_path / "a.log"
    path.write_text(LOG.format(ranges=_ranges()) + "FLASER 2 1.0 nope\n")  # malformed, last
    records = iter_carmen(path)
    assert next(records) == ("PARAM", "robot_frontlaser_offset", "0.0")
    assert isinstance(next(records), CarmenOdom)
    laser = next(records)  # read before the malformed line is reached
    assert isinstance(laser, CarmenLaser) and laser.scan.n_beams == 180
    assert laser.stamp == 10.5 and laser.laser_pose.tolist() == [1.0, 2.0, 0.5]
    assert isinstance(next(records), CarmenOdom)
    with pytest.raises(InputFormatError, match="line 7: malformed FLASER"):
        next(records)


@pytest.mark.skipif(not INTEL.exists(), reason="../shared/data is absent")
def test_read_without_ranges_is_the_same_index():
    full, index = read_carmen(INTEL, limit=300), read_carmen(INTEL, limit=300, ranges=False)
    assert index.scans == () and len(full.scans) == 300
    np.testing.assert_array_equal(index.stamps, full.stamps)
    np.testing.assert_array_equal(index.laser_poses, full.laser_poses)
    np.testing.assert_array_equal(index.odom, full.odom)
    np.testing.assert_array_equal(index.odometry_laser_poses(), full.odometry_laser_poses())
