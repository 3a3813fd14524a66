"""evgrid.io.carmen: FLASER and ODOM lines, plain and gzip; the Intel Research Lab log."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from conftest import SHARED_DATA
from evgrid.errors import InputFormatError, ParameterError
from evgrid.io import index_carmen, read_carmen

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


# ODOM stamps that go back, by hand: the late line (stamp 101.5, written after 102.0) is 0.5 s
# behind and sorted in; the stray one (105.0, written after 120.0) is 15 s behind and dropped,
# as tf2's buffer refuses a transform older than its 10 s cache
OUT_OF_ORDER = """PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 0.0 0 0 0 0 0 100.0 host 100.0
ODOM 1.0 0 0 0 0 0 101.0 host 101.0
ODOM 2.0 0 0 0 0 0 102.0 host 102.0
ODOM 1.6 0 0 0 0 0 101.5 host 101.5
FLASER 180 {ranges} 0 0 0 0 0 0 101.75 host 101.75
ODOM 3.0 0 0 0 0 0 120.0 host 120.0
ODOM 50.0 0 0 0 0 0 105.0 host 105.0
FLASER 180 {ranges} 0 0 0 0 0 0 111.0 host 111.0
ODOM 4.0 0 0 0 0 0 121.0 host 121.0
"""


def test_odom_lines_out_of_order_are_sorted_in_or_dropped(tmp_path):
    from evgrid.io.carmen import ODOM_CACHE_TIME, odom_out_of_order

    path = tmp_path / "back.log"
    path.write_text(OUT_OF_ORDER.format(ranges=_ranges()))
    log = read_carmen(path)
    assert ODOM_CACHE_TIME == 10.0
    assert log.odom_late.nonzero()[0].tolist() == [3]
    assert log.odom_dropped.nonzero()[0].tolist() == [5]
    assert log.odom_order() == {"lines": 7, "late": 1, "dropped": 1, "cache_time": 10.0}
    # scan at 101.75: between the sorted-in 1.6 at 101.5 and 2.0 at 102.0, halfway: 1.8;
    # scan at 111.0: between 2.0 at 102 and 3.0 at 120, 9/18 of the way: 2.5 (sorting the
    # stray line in instead would give 50 - 47 * 6/15 = 31.2)
    np.testing.assert_allclose(log.odometry_laser_poses()[:, 0], [1.8, 2.5])
    # the boundary: exactly cache_time behind is still sorted in
    late, dropped = odom_out_of_order([5.0, 20.0, 10.0, 9.99])
    assert late.tolist() == [False, False, True, False]
    assert dropped.tolist() == [False, False, False, True]
    assert [a.size for a in odom_out_of_order([])] == [0, 0]


@pytest.mark.parametrize("cache_time", [0.0, -1.0, math.nan, math.inf])
def test_odom_out_of_order_refuses_a_cache_time_not_finite_and_positive(cache_time):
    from evgrid.io.carmen import odom_out_of_order

    # without the check 0 and -1 drop every late line, NaN marks none late or dropped, inf sorts
    # every one in
    with pytest.raises(ParameterError, match="cache_time must be finite and > 0 seconds, got"):
        odom_out_of_order([5.0, 20.0, 10.0], cache_time=cache_time)
    with pytest.raises(ParameterError, match="cache_time"):
        odom_out_of_order([], cache_time=cache_time)


@pytest.mark.realdata
def test_intel_odom_lines_out_of_order():
    if not INTEL.exists():
        pytest.skip("../shared/data is absent")
    log = read_carmen(INTEL, ranges=False)
    # measured: 1602 lines up to 0.9 s late (IPC jitter); the 910 dropped are the line after
    # each FLASER line, stamped 0 (841) or a stray small value (69)
    assert log.odom_order() == {"lines": 14541, "late": 1602, "dropped": 910,
                                "cache_time": 10.0}
    assert (log.odom_stamps[log.odom_dropped] == 0).sum() == 841
    newest_above = np.maximum.accumulate(log.odom_stamps)[np.flatnonzero(log.odom_late) - 1]
    assert (newest_above - log.odom_stamps[log.odom_late]).max() == pytest.approx(0.9, abs=0.01)


def test_evgrid_run_counts_and_warns_about_odom_lines_out_of_order(tmp_path, capsys):
    import json

    from evgrid.cli import main

    path = tmp_path / "back.log"
    path.write_text(OUT_OF_ORDER.format(ranges=_ranges()))
    out = tmp_path / "run"
    assert main(["run", str(path), "--odom", "ODOM", "--size", "10", "--out", str(out)]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines()
                if line.startswith("warning:")]
    assert warnings == ["warning: CARMEN ODOM: 2 of 7 lines are stamped before a line above "
                        "them; 1 by at most 10 s are sorted in, 1 older ones are dropped (as "
                        "tf2 does)"]
    summary = json.loads((out / "run.json").read_text())
    assert summary["steps"] == 2
    assert summary["odom_order"] == {"lines": 7, "late": 1, "dropped": 1, "cache_time": 10.0}
    # the FLASER poses need no ODOM line: no count, no warning
    assert main(["run", str(path), "--size", "10", "--out", str(tmp_path / "own")]) == 0
    assert "warning" not in capsys.readouterr().err
    assert "odom_order" not in json.loads((tmp_path / "own" / "run.json").read_text())


def _odometry_log(path, *, seconds: float, rate: float = 50.0, scans: int = 12,
                  backwards: bool = True) -> None:
    """A CARMEN log with ``scans`` FLASER lines over ``seconds`` of ODOM lines at ``rate`` Hz:
    yaw winding through +-pi, lines stamped up to 0.3 s late (sorted in), a stray line stamped 0
    after each FLASER line (dropped, as in the Intel log), repeated stamps (the later wins), a
    FLASER line stamped before the one above it, and scans before the first ODOM line and
    after the last."""
    rng = np.random.default_rng(7)
    ranges = " ".join(["2.0"] * 180)
    t0 = 100.0
    n = int(seconds * rate)
    odom = [(t0 + k / rate, 0.5 * k / rate, 0.1 * math.sin(k / rate),
             (0.9 * k / rate + math.pi) % (2 * math.pi) - math.pi) for k in range(n)]
    order = list(range(n))
    for k in rng.choice(n - 20, size=n // 20, replace=False):  # late by up to 0.3 s
        j = int(k + rng.integers(1, 16))
        order[k], order[j] = order[j], order[k]
    flaser = [float(s) for s in np.linspace(t0 - 0.5, t0 + seconds + 0.5, scans)]
    if backwards:
        flaser[5], flaser[6] = flaser[6], flaser[5]
    lines = ["PARAM robot_frontlaser_offset 0.2 nohost 0"]
    pending = list(flaser)
    for position, k in enumerate(order):
        t, x, y, yaw = odom[k]
        while pending and pending[0] <= odom[order[max(position - 1, 0)]][0]:
            s = pending.pop(0)
            lines.append(f"FLASER 180 {ranges} 0 0 0 0 0 0 {s!r} host {s!r}")
            if position:  # the stray line after it, stamped 0: dropped
                lines.append(f"ODOM 9.0 9.0 0 0 0 0 0 host {s!r}")
        lines.append(f"ODOM {x!r} {y!r} {yaw!r} 0 0 0 {t!r} host {t!r}")
        if k % 97 == 0:  # the same stamp again, another pose: the later line wins
            lines.append(f"ODOM {x + 0.01!r} {y!r} {yaw!r} 0 0 0 {t!r} host {t!r}")
    for s in pending:
        lines.append(f"FLASER 180 {ranges} 0 0 0 0 0 0 {s!r} host {s!r}")
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("seconds", [3.0, 40.0])
def test_the_index_places_scans_as_the_whole_log(tmp_path, seconds):
    """index_carmen keeps no ODOM line (a second pass places the scans in a sliding window of
    them) and gives what read_carmen's whole log gives, bit for bit."""
    path = tmp_path / "odom.log"
    _odometry_log(path, seconds=seconds)
    whole = read_carmen(path, ranges=False)
    order = whole.odom_order()
    assert order["late"] > 0 and order["dropped"] > 0
    kept = whole.odom_stamps[~whole.odom_dropped]
    assert whole.stamps[0] < kept.min() and whole.stamps[-1] > kept.max()
    index = index_carmen(path)
    np.testing.assert_array_equal(index.stamps, whole.stamps)
    np.testing.assert_array_equal(index.laser_poses, whole.laser_poses)
    assert index.params == whole.params and index.odom_order() == whole.odom_order()
    assert index.odometry_laser_poses().tobytes() == whole.odometry_laser_poses().tobytes()


def test_the_index_refuses_what_the_whole_log_refuses(tmp_path):
    path = tmp_path / "a.log"
    text = LOG.format(ranges=_ranges())
    for body, match in (
        ("\n".join(line for line in text.splitlines() if not line.startswith("ODOM")),
         "no ODOM line"),
        (text.replace("robot_frontlaser_offset 0.0", "robot_frontlaser_offset far"),
         "robot_frontlaser_offset must be a number"),
        (text.replace("ODOM 0.6 0.25", "ODOM nan 0.25"), "must be finite"),
    ):
        path.write_text(body)
        with pytest.raises(InputFormatError, match=match) as whole:
            read_carmen(path, ranges=False).odometry_laser_poses()
        with pytest.raises(InputFormatError, match=match) as index:
            index_carmen(path).odometry_laser_poses()
        assert str(index.value) == str(whole.value)
    path.write_text("ODOM 0 0 0 0 0 0 1.0 host 1.0\n")
    with pytest.raises(InputFormatError, match="no FLASER line"):
        index_carmen(path)


@pytest.mark.realdata
def test_intel_index_is_the_whole_log():
    if not INTEL.exists():
        pytest.skip("../shared/data is absent")
    whole, index = read_carmen(INTEL, ranges=False), index_carmen(INTEL)
    np.testing.assert_array_equal(index.stamps, whole.stamps)
    np.testing.assert_array_equal(index.laser_poses, whole.laser_poses)
    assert index.odom_order() == whole.odom_order()
    assert index.odometry_laser_poses().tobytes() == whole.odometry_laser_poses().tobytes()


def test_evgrid_io_exports_the_carmen_readers():
    """evgrid.io exports each CARMEN reader and the records it returns, as it does the rosbags
    and map_server readers; every name in evgrid.io's __all__ is there."""
    import evgrid.io
    from evgrid.io import carmen

    for name in ("read_carmen", "iter_carmen", "index_carmen", "CarmenLog", "CarmenIndex",
                 "CarmenLaser", "CarmenOdom"):
        assert name in evgrid.io.__all__ and name in carmen.__all__, name
        assert getattr(evgrid.io, name) is getattr(carmen, name), name
    for name in evgrid.io.__all__:
        assert hasattr(evgrid.io, name), name


def test_evgrid_io_exports_every_public_name_of_its_readers_and_writers():
    """The ``__all__`` of each reader and writer module (rosbags, the grid bag writer, CARMEN,
    map_server) is in evgrid.io's, as the same objects: the names the node and users import
    (FLAG_TOPICS, OutputFormat, ODOM_CACHE_TIME, odom_out_of_order) among them. The CLI's
    helpers (outputs, files, playback, system, tables) are not re-exported."""
    import evgrid.io
    from evgrid.io import bag, bag_writer, carmen, files, mapserver, outputs

    for module in (bag, bag_writer, carmen, mapserver):
        for name in module.__all__:
            assert name in evgrid.io.__all__, f"{module.__name__}.{name}"
            assert getattr(evgrid.io, name) is getattr(module, name), name
    for name in ("FLAG_TOPICS", "OutputFormat", "ODOM_CACHE_TIME", "odom_out_of_order"):
        assert name in evgrid.io.__all__, name
    assert len(set(evgrid.io.__all__)) == len(evgrid.io.__all__)
    for module in (files, outputs):
        assert not set(module.__all__) & set(evgrid.io.__all__), module.__name__
