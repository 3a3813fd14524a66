"""evgrid replay's ROS-free part: options checked in one line before ROS is imported.

The timing options are the fields of :class:`evgrid.io.playback.PlaybackParams`, so a mistake
names the field, as ``evgrid run`` does for its records' fields, and reads the same as
:class:`evgrid.ros.replay.BagPlayer`'s.
"""

from __future__ import annotations

import sys

import pytest

from evgrid.cli import main

BAG = "obstacle_detector/scans_demo.bag"


@pytest.mark.parametrize("option, message", [
    (["--rate", "0"], "rate must be a number > 0, got 0.0"),
    (["--rate", "nan"], "rate must be a number > 0, got nan"),
    (["--start", "-1"], "start must be a number of seconds >= 0, got -1.0"),
    (["--duration", "0"], "duration must be a number of seconds > 0, got 0.0"),
    (["--duration", "inf"], "duration must be a number of seconds > 0, got inf"),
    (["--wait-for-subscribers", "-2"], "wait_for_subscribers must be a number of seconds >= 0"),
])
def test_bad_options_are_one_line_without_ros(monkeypatch, capsys, shared_data, option, message):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # `import rclpy` now raises ImportError
    assert main(["replay", str(shared_data / BAG), *option]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {message}") and err.count("\n") == 1


def test_a_bad_domain_id_is_one_line(monkeypatch, capsys, shared_data):
    monkeypatch.setitem(sys.modules, "rclpy", None)
    monkeypatch.setenv("ROS_DOMAIN_ID", "seven")
    assert main(["replay", str(shared_data / BAG), "--localhost"]) == 2
    err = capsys.readouterr().err
    assert err == "error: ROS_DOMAIN_ID must be a whole number 0..101, got 'seven'\n"


def test_good_options_reach_the_ros_part(monkeypatch, capsys, shared_data):
    monkeypatch.setitem(sys.modules, "rclpy", None)
    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert main(["replay", str(shared_data / BAG), "--localhost", "--start", "1",
                 "--duration", "2", "--rate", "4"]) == 2
    assert capsys.readouterr().err.startswith("error: ROS 2 is not available")


@pytest.mark.parametrize("timing, message", [
    ({"rate": 0.0}, "rate must be a number > 0, got 0.0"),
    ({"rate": float("inf")}, "rate must be a number > 0, got inf"),
    ({"start": float("nan")}, "start must be a number of seconds >= 0, got nan"),
    ({"duration": -1.0}, "duration must be a number of seconds > 0, got -1.0"),
    ({"wait_for_subscribers": -2.0}, "wait_for_subscribers must be a number of seconds >= 0"),
])
def test_the_player_and_the_command_share_one_check(monkeypatch, capsys, shared_data, timing,
                                                    message):
    """BagPlayer builds the same record, so the library and the command say the same."""
    from evgrid.errors import ParameterError
    from evgrid.io.playback import PlaybackParams

    with pytest.raises(ParameterError, match=f"^{message}"):
        PlaybackParams(**timing)
    flags = [part for name, value in timing.items()
             for part in ("--" + name.replace("_", "-"), str(value))]
    monkeypatch.setitem(sys.modules, "rclpy", None)
    assert main(["replay", str(shared_data / BAG), *flags]) == 2
    assert capsys.readouterr().err.startswith(f"error: {message}")


@pytest.mark.parametrize("timing, message", [
    ({"rate": -1.0}, "rate must be a number > 0, got -1.0"),
    ({"start": -0.5}, "start must be a number of seconds >= 0, got -0.5"),
    ({"duration": float("inf")}, "duration must be a number of seconds > 0, got inf"),
])
def test_the_player_rejects_bad_timing_with_the_same_words(shared_data, timing, message):
    pytest.importorskip("rclpy")
    from evgrid.errors import ParameterError
    from evgrid.ros.replay import BagPlayer

    # the check comes before any use of the node, so no rclpy context is needed
    with pytest.raises(ParameterError, match=f"^{message}$"):
        BagPlayer(None, shared_data / BAG, **timing)


def test_a_domain_id_out_of_range_is_one_line(monkeypatch, capsys, shared_data):
    monkeypatch.setitem(sys.modules, "rclpy", None)
    monkeypatch.setenv("ROS_DOMAIN_ID", "102")
    assert main(["replay", str(shared_data / BAG), "--localhost"]) == 2
    err = capsys.readouterr().err
    assert err == "error: ROS_DOMAIN_ID must be a whole number 0..101, got '102'\n"


def test_replay_help_shows_the_records_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["replay", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "speed factor: 2 plays twice as fast (default 1)" in out
    assert "--wait-for-subscribers S" in out
