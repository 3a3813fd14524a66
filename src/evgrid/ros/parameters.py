"""The ``evgrid-ros`` node's parameter table, generated from the parameter records' fields.

Every front-end field of :class:`~evgrid.streams.StreamParams`,
:class:`~evgrid.pipeline.PipelineParams` and :class:`~evgrid.DetectorParams`
(:func:`evgrid.pipeline.run_options`) is one parameter, with the field's default and help line,
next to the few parameters that only a live node has (:data:`NODE_PARAMETERS`). ROS parameters
cannot be ``None`` or empty lists, so a field whose default is ``None`` is declared as ``0.0`` or
``""`` ("not set") and a list as ``[""]`` or ``[value]``; :func:`from_ros` maps them back. A
boolean field that may be unset (``scan_matching``) is declared ``""`` and takes ``true`` and
``false`` too (:func:`dynamic_type`: the node declares it with dynamic typing).

This module imports no ROS package, so that the table can be listed and tested without rclpy.
"""

from __future__ import annotations

from typing import Any

from evgrid._params import FrontEndOption

__all__ = ["NODE_PARAMETERS", "dynamic_type", "from_ros", "parameter_table", "to_ros"]

#: name: (default, description) of the parameters only the node has
NODE_PARAMETERS: dict[str, tuple[object, str]] = {
    "sensors": (["/scan"], "sensor topics as TOPIC[@FRAME][=x,y,yaw] (evgrid run --sensor); "
                "the first is the clock"),
    "sensor_types": ([""], "message type per sensor: LaserScan, PointCloud2 or OccupancyGrid; "
                     "one value applies to all; empty: LaserScan"),
    "use_tf": (True, "read /tf and /tf_static when tf2_msgs is importable"),
    "sync_timeout": (0.2, "longest wait for the other sensors' messages, seconds"),
    "queue_size": (1, "complete sets waiting for the worker; older ones are dropped"),
    "marker_lifetime": (0.5, "seconds a marker stays without a newer MarkerArray"),
    "cache_duration": (10.0, "seconds of /tf and odometry samples kept behind the newest, as "
                       "tf2's buffer keeps 10 s; a scan stamped earlier has no pose"),
    "grid_depth": (50, "history depth (keep last) of the reliable grid and marker publishers: "
                   "the steps a lost message can still be re-sent in"),
}

_UNSET = {"float": 0.0, "int": 0, "str": "", "bool": ""}


def dynamic_type(option: FrontEndOption | None) -> bool:
    """Whether the node declares the parameter with dynamic typing: a boolean field whose
    default is ``None`` is declared ``""`` (not set) and may be given as ``true`` or ``false``."""
    return option is not None and option.kind == "bool" and option.default is None


def to_ros(option: FrontEndOption) -> Any:
    """The parameter's declared default: the field's default in a type ROS can hold."""
    if option.per_sensor:
        return [float(option.sensor_default)]
    if option.kind == "strs":
        return [str(v) for v in option.default] or [""]
    if option.kind in ("floats", "pair"):
        return [float(v) for v in option.default]
    if option.default is None:
        kind = "str" if option.kind == "choice" else option.kind
        return _UNSET[kind]
    return option.default


def from_ros(option: FrontEndOption, value: Any) -> Any:
    """A parameter's value as the field's: "not set" (``0.0``, ``""``) becomes ``None`` for a
    field whose default is None, lists become tuples."""
    if option.kind == "strs":
        return tuple(str(v) for v in value if str(v).strip())
    if option.kind in ("floats", "pair"):
        return tuple(float(v) for v in value)
    if dynamic_type(option):
        if isinstance(value, bool):
            return value
        if str(value).strip() == "":
            return None
        return option.parse_text(str(value).strip())
    if option.default is None and value == _UNSET.get(option.kind, ""):
        return None
    if option.kind == "float":
        return float(value)
    if option.kind == "int":
        return int(value)
    return value


def parameter_table() -> dict[str, tuple[object, str, FrontEndOption | None]]:
    """name: (declared default, description, the field it sets or None) for every parameter."""
    from evgrid.pipeline import run_options

    table: dict[str, tuple[object, str, FrontEndOption | None]] = {
        name: (default, description, None) for name, (default, description) in
        NODE_PARAMETERS.items()
    }
    for option in run_options():
        description = option.help
        if option.default is None:
            description += " (empty: not set)" if isinstance(to_ros(option), str) else (
                " (0: not set)")
        table[option.parameter] = (to_ros(option), description, option)
    return table
