"""evgrid replay's ROS-free part: options checked in one line before ROS is imported."""

from __future__ import annotations

import sys

import pytest

from evgrid.cli import main

BAG = "obstacle_detector/scans_demo.bag"


@pytest.mark.parametrize("option, message", [
    (["--rate", "0"], "--rate must be a number > 0, got 0.0"),
    (["--rate", "nan"], "--rate must be a number > 0, got nan"),
    (["--start", "-1"], "--start must be a number of seconds >= 0, got -1.0"),
    (["--duration", "0"], "--duration must be a number of seconds > 0, got 0.0"),
    (["--duration", "inf"], "--duration must be a number of seconds > 0, got inf"),
    (["--wait-for-subscribers", "-2"], "--wait-for-subscribers must be a number of seconds >= 0"),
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
