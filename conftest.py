"""Repository-level pytest settings: the docstring examples of ``src/evgrid`` run as doctests;
the ROS 2 modules are skipped when the ``ros`` extra (rclpy) is not installed."""

import importlib.util

collect_ignore_glob = [] if importlib.util.find_spec("rclpy") else ["src/evgrid/ros/*"]
