"""Files in and out: ROS recordings (rosbags), map_server maps, CARMEN logs.

The only part of evgrid that touches files besides the CLI and the pictures. Readers return plain
records (:class:`evgrid.sensors.Scan`, arrays, poses); the core never sees a rosbags type.

Readers: :class:`Recording` and :func:`read_topic` (rosbags: a ROS1 ``.bag``, a ROS2 bag
folder, an ``.mcap``); :func:`read_map` (map_server); :func:`read_carmen` (a CARMEN log whole, a
:class:`CarmenLog`), :func:`iter_carmen` (line by line: :class:`CarmenLaser` and
:class:`CarmenOdom` records) and :func:`index_carmen` (a :class:`CarmenIndex`: the stamps and
poses ``evgrid run`` reads first), with the rule that sorts in or drops late ODOM lines
(:func:`odom_out_of_order`, :data:`ODOM_CACHE_TIME`). Writers: :class:`GridBagWriter` (its
topics :data:`STATE_TOPIC` and :data:`FLAG_TOPICS`, its formats :data:`OutputFormat`),
:func:`write_map`.

Everything in the ``__all__`` of :mod:`~evgrid.io.bag`, :mod:`~evgrid.io.bag_writer`,
:mod:`~evgrid.io.carmen` and :mod:`~evgrid.io.mapserver` is exported here; the CLI's own
helpers (:mod:`~evgrid.io.outputs`, :mod:`~evgrid.io.files`, :mod:`~evgrid.io.playback`,
:mod:`~evgrid.io.system`, :mod:`~evgrid.io.tables`) are imported from their modules.
"""

from evgrid.io.bag import (
    CameraIntrinsics,
    DepthImage,
    OccupancyGridRecord,
    PointCloud,
    Recording,
    StampedPose,
    TopicInfo,
    convert_message,
    read_topic,
)
from evgrid.io.bag_writer import (
    FLAG_TOPICS,
    RECENTLY_FREE_TOPIC,
    RECENTLY_OCCUPIED_TOPIC,
    STATE_TOPIC,
    GridBagWriter,
    OutputFormat,
    flags_to_occupancy,
    output_format,
    state_to_occupancy,
)
from evgrid.io.carmen import (
    ODOM_CACHE_TIME,
    CarmenIndex,
    CarmenLaser,
    CarmenLog,
    CarmenOdom,
    index_carmen,
    iter_carmen,
    odom_out_of_order,
    read_carmen,
)
from evgrid.io.mapserver import read_map, write_map

__all__ = [
    "FLAG_TOPICS",
    "ODOM_CACHE_TIME",
    "RECENTLY_FREE_TOPIC",
    "RECENTLY_OCCUPIED_TOPIC",
    "STATE_TOPIC",
    "CameraIntrinsics",
    "CarmenIndex",
    "CarmenLaser",
    "CarmenLog",
    "CarmenOdom",
    "DepthImage",
    "GridBagWriter",
    "OccupancyGridRecord",
    "OutputFormat",
    "PointCloud",
    "Recording",
    "StampedPose",
    "TopicInfo",
    "convert_message",
    "flags_to_occupancy",
    "index_carmen",
    "iter_carmen",
    "odom_out_of_order",
    "output_format",
    "read_carmen",
    "read_map",
    "read_topic",
    "state_to_occupancy",
    "write_map",
]
