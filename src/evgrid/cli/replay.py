"""``evgrid replay``: publish a recording's topics live on ROS 2, with their original timing.

::

    evgrid replay BAG [--topics T [T ...]] [--rate R] [--loop] [--start S] [--duration S]
                      [--clock] [--localhost] [--wait-for-subscribers S]

Needs the ROS 2 extra (``pip install "evgrid[ros]"``); without it the command stops with a
one-line error. Two parts: the options are parsed and checked, and the DDS environment prepared,
without ROS (:func:`register`, :func:`checked_environment`), so that a mistake is one line
whether or not the extra is installed; then :func:`_play` imports ROS and sends the messages
through :class:`evgrid.ros.replay.BagPlayer`. The timing options are the fields of
:class:`evgrid.io.playback.PlaybackParams`, the record whose checks ``BagPlayer`` makes too.
"""

from __future__ import annotations

import argparse
import os
import sys

from evgrid._params import front_end_options
from evgrid.cli._options import add_options, option_values
from evgrid.io.playback import PlaybackParams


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
    p.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    p.add_argument("--clock", action="store_true",
                   help="also publish /clock with the recording time (for use_sim_time)")
    p.add_argument("--localhost", action="store_true",
                   help="keep DDS traffic on 127.0.0.1 (Fast DDS loopback profile, "
                   "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); start evgrid-ros with "
                   "--localhost and the same ROS_DOMAIN_ID")
    add_options(p, front_end_options(PlaybackParams))
    p.set_defaults(func=run)


def playback(args: argparse.Namespace) -> PlaybackParams:
    """The parsed timing options as the record that checks them (no ROS needed).

    Raises
    ------
    ParameterError
        From :class:`~evgrid.io.playback.PlaybackParams`: a rate that is not a finite number
        > 0, a negative start, a duration <= 0, a negative wait.
    """
    return PlaybackParams(**option_values(args, front_end_options(PlaybackParams)))


def checked_environment(args: argparse.Namespace) -> dict[str, str]:
    """Check the options (no ROS needed) and return the variables to set before ``rclpy.init``.

    Raises
    ------
    ParameterError
        A bad timing option (:func:`playback`), or (with ``--localhost``) a ``ROS_DOMAIN_ID``
        that is not a whole number 0..101 (:func:`evgrid.ros.localhost_environment`).
    """
    playback(args)
    if not args.localhost:
        return {}
    from evgrid.ros import localhost_environment  # ROS-free: environment variables only

    return localhost_environment(os.environ.get("ROS_DOMAIN_ID") or "0", base={})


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
        timing = playback(args)
        player = BagPlayer(node, args.bag, topics=args.topics, rate=timing.rate,
                           start=timing.start, duration=timing.duration, clock=args.clock)
        for topic, why in player.skipped.items():
            print(f"skipping {topic}: {why}", file=sys.stderr)
        print(f"publishing {', '.join(player.topics)} from {args.bag} at {args.rate:g}x"
              + (" (loop)" if args.loop else ""), file=sys.stderr)
        if timing.wait_for_subscribers > 0 and not player.wait_for_subscribers(
            timing.wait_for_subscribers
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
