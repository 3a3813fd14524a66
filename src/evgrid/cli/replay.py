"""``evgrid replay``: publish a recording's topics live on ROS 2, with their original timing.

::

    evgrid replay BAG [--topics T [T ...]] [--rate R] [--loop] [--start S] [--duration S]
                      [--clock] [--localhost] [--wait-for-subscribers S]

Needs the ROS 2 extra (``pip install "evgrid[ros]"``); without it the command stops with a
one-line error. The messages go out through :class:`evgrid.ros.replay.BagPlayer`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

from evgrid.errors import ParameterError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "replay",
        help="publish a recording's topics live on ROS 2 (needs evgrid[ros])",
        description=(
            "Publish the topics of a ROS1 .bag, ROS2 bag folder or .mcap file on ROS 2 with their "
            "original timing, like 'ros2 bag play', so that evgrid-ros (or rviz2) can run on a "
            "recording without a robot. Header stamps are kept as recorded. Needs the ROS 2 "
            'extra: pip install "evgrid[ros]".'
        ),
    )
    p.add_argument("bag", help="a .bag, .mcap or ROS2 bag folder")
    p.add_argument("--topics", nargs="+", metavar="T",
                   help="topics to publish (default: every topic whose message type is installed)")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="speed factor: 2 plays twice as fast (default 1)")
    p.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the recording")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="play only S seconds of the recording")
    p.add_argument("--clock", action="store_true",
                   help="also publish /clock with the recording time (for use_sim_time)")
    p.add_argument("--localhost", action="store_true",
                   help="keep DDS traffic on 127.0.0.1 (Fast DDS loopback profile, "
                   "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); start evgrid-ros with "
                   "--localhost and the same ROS_DOMAIN_ID")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for a subscriber on every topic before starting")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from evgrid.ros import localhost_environment, require_ros

    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ParameterError(f"--rate must be a number > 0, got {args.rate}")
    if args.localhost:
        domain = os.environ.get("ROS_DOMAIN_ID") or "0"
        os.environ.update(localhost_environment(int(domain)))
    require_ros()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from evgrid.ros.replay import BagPlayer

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("evgrid_replay")
        player = BagPlayer(node, args.bag, topics=args.topics, rate=args.rate, start=args.start,
                           duration=args.duration, clock=args.clock)
        for topic, why in player.skipped.items():
            print(f"skipping {topic}: {why}", file=sys.stderr)
        print(f"publishing {', '.join(player.topics)} from {args.bag} at {args.rate:g}x"
              + (" (loop)" if args.loop else ""), file=sys.stderr)
        if args.wait_for_subscribers > 0 and not player.wait_for_subscribers(
            args.wait_for_subscribers
        ):
            print("warning: not every topic has a subscriber; playing anyway", file=sys.stderr)
        try:
            stats = player.play(loop=args.loop)
        except KeyboardInterrupt:
            print("stopped", file=sys.stderr)
            return 0
        sent = sum(stats.published.values())
        print(f"published {sent} messages in {stats.wall_time:.1f} s "
              f"(largest lag behind schedule {1e3 * stats.max_lag:.1f} ms)", file=sys.stderr)
        return 0
    finally:
        if rclpy.ok():
            rclpy.shutdown()
