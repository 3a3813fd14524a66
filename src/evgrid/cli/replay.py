"""``evgrid replay``: publish a recording's topics live on ROS 2, with their original timing.

::

    evgrid replay BAG [--topics T [T ...]] [--rate R] [--loop] [--start S] [--duration S]
                      [--clock] [--localhost] [--wait-for-subscribers S]

Needs the ROS 2 extra (``pip install "evgrid[ros]"``); without it the command stops with a
one-line error. Two parts: the options are parsed and checked, and the DDS environment prepared,
without ROS (:func:`register`, :func:`checked_environment`), so that a mistake is one line
whether or not the extra is installed; then :func:`_play` imports ROS and sends the messages
through :class:`evgrid.ros.replay.BagPlayer`.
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


def checked_environment(args: argparse.Namespace) -> dict[str, str]:
    """Check the options (no ROS needed) and return the variables to set before ``rclpy.init``.

    Raises
    ------
    ParameterError
        A rate that is not a finite number > 0, a negative start, a duration <= 0, a negative
        wait, or (with ``--localhost``) a ``ROS_DOMAIN_ID`` that is not a whole number 0..101.
    """
    if not (math.isfinite(args.rate) and args.rate > 0):
        raise ParameterError(f"--rate must be a number > 0, got {args.rate}")
    if not (math.isfinite(args.start) and args.start >= 0):
        raise ParameterError(f"--start must be a number of seconds >= 0, got {args.start}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError(f"--duration must be a number of seconds > 0, got {args.duration}")
    if not (math.isfinite(args.wait_for_subscribers) and args.wait_for_subscribers >= 0):
        raise ParameterError(
            f"--wait-for-subscribers must be a number of seconds >= 0, got "
            f"{args.wait_for_subscribers}"
        )
    if not args.localhost:
        return {}
    from evgrid.ros import localhost_environment  # ROS-free: environment variables only

    domain = os.environ.get("ROS_DOMAIN_ID") or "0"
    if not domain.isdigit():  # localhost_environment checks the range
        raise ParameterError(f"ROS_DOMAIN_ID must be a whole number 0..101, got {domain!r}")
    return localhost_environment(int(domain), base={})


def run(args: argparse.Namespace) -> int:
    os.environ.update(checked_environment(args))
    from evgrid.ros import require_ros

    require_ros()
    return _play(args)


def _play(args: argparse.Namespace) -> int:
    """The ROS part: publish the recording on a node of its own, then report what went out."""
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
