"""The two front ends expose the same options, from the parameter records' fields alone."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from typing import Literal

import pytest

from conftest import REPO
from evgrid._params import check_choices, front_end_options, option
from evgrid.cli import build_parser
from evgrid.cli._options import add_options, option_values
from evgrid.errors import ParameterError
from evgrid.pipeline import FRONT_END_RECORDS, pipeline_params, run_options, stream_params
from evgrid.ros.parameters import from_ros, parameter_table


def _run_parser():
    parser = build_parser()
    return parser, parser.parse_args(["run", "input.bag"])


def test_every_field_is_a_cli_option_and_a_node_parameter_with_the_same_default():
    _, args = _run_parser()
    table = parameter_table()
    options = run_options()
    exposed = {f.name for cls in FRONT_END_RECORDS for f in dataclasses.fields(cls)
               if f.metadata.get("front_end", True)}
    assert {o.name for o in options} == exposed
    cli_values = option_values(args, options)
    for o in options:
        cli, node = cli_values[o.name], from_ros(o, table[o.parameter][0])
        if o.per_sensor:  # one value for every sensor: the default's (0.05, 0.05) for two
            assert o.for_sensors(cli, 2) == o.for_sensors(node, 2) == o.default, o.name
        else:
            assert cli == node == o.default, o.name
    # the values the issue names are there, with the records' defaults
    assert args.temporal_conflict == "paper" and args.decision == "categorical"
    assert table["coverage"][0] == "paper" and table["alpha_pred"][0] == 0.2
    assert table["resolution"][0] == 0.05 and args.resolution == 0.05


def test_documented_cli_spellings_still_work():
    parser = build_parser()
    args = parser.parse_args(["run", "x.bag", "--alpha-sensor", "0.1", "--alpha-pred", "0.3",
                              "--sensor-grid", "scan", "--height-band=-1,2",
                              "--time-offset", "/scan=0.15", "--coverage", "observed"])
    values = option_values(args, run_options())
    stream = stream_params(values)
    from evgrid.streams import SensorSpec

    params = pipeline_params(values, [SensorSpec("/scan"), SensorSpec("/b")], fixed_frame="odom")
    assert params.detector.alpha_sensors == (0.1, 0.1) and params.detector.alpha_pred == 0.3
    assert params.detector.coverage == "observed" and params.sensor_grid == "scan"
    assert stream.height_band == (-1.0, 2.0) and stream.offsets == {"/scan": 0.15}
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "x.bag", "--decision", "fuzzy"])


def test_scan_matching_is_not_set_by_default_and_each_front_end_can_set_it():
    """Not set: the record decides from the pose source (StreamParams.matches_scans); evgrid run
    and evgrid batch take --scan-matching and --no-scan-matching, the node true, false or ""."""
    parser = build_parser()
    for command in (["run", "x.bag"], ["batch", "x.bag"]):
        got = [stream_params(option_values(parser.parse_args([*command, *extra]),
                                           run_options())).scan_matching
               for extra in ([], ["--scan-matching"], ["--no-scan-matching"])]
        assert got == [None, True, False], command
    table = parameter_table()
    option = table["scan_matching"][2]
    assert table["scan_matching"][0] == ""
    assert [from_ros(option, v) for v in ("", True, False, "true", "false")] == [
        None, True, False, True, False]
    with pytest.raises(ParameterError, match="--scan-matching must be true or false"):
        from_ros(option, "maybe")
    with pytest.raises(ParameterError, match="scan_matching must be true, false or not set"):
        stream_params({"scan_matching": "yes"})
    default, on, off = (stream_params({"scan_matching": v}) for v in (None, True, False))
    assert [default.matches_scans(static=s) for s in (False, True)] == [True, False]
    assert not default.matches_scans(static=False, grid_inputs=True)
    assert [on.matches_scans(static=s) for s in (False, True)] == [True, True]
    assert [off.matches_scans(static=s) for s in (False, True)] == [False, False]


def test_checks_live_in_the_records():
    values = {"sync_tolerance": -1.0}
    with pytest.raises(ParameterError, match="sync_tolerance must be >= 0"):
        stream_params(values)
    with pytest.raises(ParameterError, match="time offset 'x': expected SENSOR=S"):
        stream_params({"time_offsets": ("x",)})
    from evgrid.streams import SensorSpec

    with pytest.raises(ParameterError, match="decision must be one of"):
        pipeline_params({"decision": "fuzzy"}, [SensorSpec("/a")], fixed_frame="map")
    with pytest.raises(ParameterError, match="one value for every sensor or one per sensor"):
        pipeline_params({"alpha_sensors": (0.1, 0.2, 0.3)}, [SensorSpec("/a"), SensorSpec("/b")],
                        fixed_frame="map")


def test_a_new_field_needs_no_front_end_code():
    @dataclasses.dataclass(frozen=True)
    class Extra:
        threads: int = option(1, help="worker threads")
        model: Literal["beam", "likelihood"] = option("beam", help="laser model")
        limit: float | None = option(None, help="a cap")

        def __post_init__(self):
            check_choices(self)

    options = front_end_options(Extra)
    parser = argparse.ArgumentParser()
    add_options(parser, options)
    args = parser.parse_args(["--threads", "4", "--model", "likelihood"])
    assert option_values(args, options) == {"threads": 4, "model": "likelihood", "limit": None}
    from evgrid.ros.parameters import to_ros

    assert [to_ros(o) for o in options] == [1, "beam", 0.0]
    assert [from_ros(o, to_ros(o)) for o in options] == [1, "beam", None]


def test_no_front_end_imports_another():
    code = ("import sys, evgrid.cli, evgrid.cli.run, evgrid.cli.replay, evgrid.cli.demo, "
            "evgrid.cli.thresholds; print(sorted(m for m in sys.modules "
            "if m.startswith('evgrid.ros')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=60)
    assert out.stdout.strip() == "[]"
    node = (REPO / "src" / "evgrid" / "ros" / "node.py").read_text()
    assert "evgrid.cli" not in node


@pytest.mark.parametrize("argv, message", [
    (["run", "x.bag", "--sensor", "/scan", "--hit-margin", "abc"],
     "argument --hit-margin: --hit-margin must be a number, got 'abc'"),
    (["run", "x.bag", "--sensor", "/scan", "--dropout-gap", "2.5"],
     "argument --dropout-gap: --dropout-gap must be an integer, got '2.5'"),
    (["replay", "x.bag", "--rate", "fast"], "argument --rate: --rate must be a number, got 'fast'"),
])
def test_a_malformed_option_value_is_one_line_naming_the_option(argv, message, capsys):
    """argparse reports a type error as ``invalid <type name> value``; evgrid's options say
    what the option needs instead (ParameterError is a ValueError, so argparse would catch it
    and print ``invalid parse_text value: 'abc'``)."""
    parser = build_parser()
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "parse_text" not in err
    if message is not None:
        assert err.endswith(message), err


@pytest.mark.parametrize("option, message", [
    (["--start", "-1"], "error: start must be a number of seconds >= 0, got -1.0"),
    (["--start", "nan"], "error: start must be a number of seconds >= 0, got nan"),
    (["--duration", "0"], "error: duration must be a number of seconds > 0, got 0.0"),
    (["--duration", "-2"], "error: duration must be a number of seconds > 0, got -2.0"),
    (["--duration", "inf"], "error: duration must be a number of seconds > 0, got inf"),
    (["--start", "soon"], "argument --start: --start must be a number, got 'soon'"),
    (["--duration", "1s"], "argument --duration: --duration must be a number, got '1s'"),
])
def test_run_and_replay_check_start_and_duration_alike(option, message, monkeypatch, capsys,
                                                       shared_data, tmp_path):
    """``evgrid run --start/--duration`` are the fields of
    :class:`evgrid.io.playback.PlaybackParams`, as ``evgrid replay``'s: one check, one line,
    the same words, before the recording is read (main: run had its own check of --duration
    only, after reading; a negative or NaN --start and an infinite --duration passed)."""
    from evgrid.cli import main

    monkeypatch.setitem(sys.modules, "rclpy", None)  # replay: the check comes before ROS
    bag = str(shared_data / "obstacle_detector" / "scans_demo.bag")
    lines = []
    for command in (["run", bag, "--sensor", "/front_scan", "--out", str(tmp_path / "o")],
                    ["replay", bag]):
        try:
            code = main([*command, *option])
        except SystemExit as exit:  # argparse's error
            code = exit.code
        assert code == 2, command[0]
        err = capsys.readouterr().err
        assert err.count("\n") == 1 or err.startswith("usage:"), err
        lines.append(err.strip().splitlines()[-1])
        assert lines[-1].endswith(message), (command[0], lines[-1])
    assert not (tmp_path / "o").exists()  # nothing was written
