"""Publish a recording's topics live, with their original timing (like ``ros2 bag play``).

:mod:`rosbags` reads the recording (ROS1 ``.bag``, ROS2 folder or ``.mcap``; no ROS install needed
for that part) and deserialises each message; :func:`evgrid.ros.convert.to_ros` copies it into the
rclpy class of its type, and an rclpy publisher sends it when its receive time comes (scaled by
``rate``). Header stamps are kept as recorded. Topics whose message package is not installed are
skipped and listed in :attr:`BagPlayer.skipped`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from evgrid.errors import InputFormatError
from evgrid.io.playback import PlaybackParams
from evgrid.ros.convert import message_class, to_ros

__all__ = ["BagPlayer", "PlayStats"]


@dataclass
class PlayStats:
    """What one :meth:`BagPlayer.play` did.

    Attributes
    ----------
    published : dict of str to int
        Messages sent per topic.
    max_lag : float
        Largest delay of a send behind its schedule, seconds (wall clock).
    loops : int
        Passes over the recording.
    wall_time : float
        Seconds from the first to the last send.
    """

    published: dict[str, int] = field(default_factory=dict)
    max_lag: float = 0.0
    loops: int = 0
    wall_time: float = 0.0


class BagPlayer:
    """Publishes a recording's topics on an rclpy node.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the publishers.
    path : str or Path
        ROS1 ``.bag``, ROS2 bag folder or ``.mcap``.
    topics : sequence of str, optional, keyword-only
        Topics to publish (default: every topic whose type rclpy has). Naming a topic that is
        not in the recording, or whose type is not installed, is an error.
    rate : float, keyword-only
        Speed factor (finite, > 0): 2 plays twice as fast.
    start : float, keyword-only
        Skip the first ``start`` seconds of the recording (finite, >= 0).
    duration : float, optional, keyword-only
        Play only this many seconds (of recording time) after ``start`` (finite, > 0).
    clock : bool, keyword-only
        Also publish ``/clock`` (rosgraph_msgs/Clock) with the recording time, for nodes that
        run with ``use_sim_time``.
    qos_depth : int, keyword-only
        History depth of the (reliable, volatile) publishers; ``/tf_static`` is transient local.

    Raises
    ------
    InputFormatError
        The recording cannot be read, a named topic is missing or has no rclpy type.
    ParameterError
        A bad rate, start or duration: the checks of :class:`evgrid.io.playback.PlaybackParams`,
        the same as ``evgrid replay``'s.
    """

    def __init__(
        self,
        node,
        path,
        *,
        topics: Sequence[str] | None = None,
        rate: float = 1.0,
        start: float = 0.0,
        duration: float | None = None,
        clock: bool = False,
        qos_depth: int = 10,
    ) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from evgrid.io.bag import Recording

        timing = PlaybackParams(rate=rate, start=start, duration=duration)
        self.node = node
        self.path = Path(path)
        self.rate = float(timing.rate)
        with Recording(self.path) as rec:
            available = rec.topics
            t0_ns = rec.start_ns
        # Integer nanoseconds end to end: seconds since the epoch as a float are ~100 ns coarse,
        # and a start rebuilt from them lands after the first message, which was then lost.
        self._start_ns = t0_ns + int(round(timing.start * 1e9))
        self._stop_ns = (None if timing.duration is None
                         else self._start_ns + int(round(timing.duration * 1e9)))
        wanted = list(topics) if topics else sorted(available)
        missing = [t for t in wanted if t not in available]
        if missing:
            listing = ", ".join(f"{t} ({i.msgtype})" for t, i in sorted(available.items()))
            raise InputFormatError(
                f"topic(s) {', '.join(missing)} not in {self.path.name}; topics: {listing}"
            )
        self.skipped: dict[str, str] = {}
        self._classes: dict[str, type] = {}
        for topic in wanted:
            msgtype = available[topic].msgtype
            try:
                self._classes[topic] = message_class(msgtype)
            except InputFormatError as err:
                if topics:
                    raise
                self.skipped[topic] = str(err)
        if not self._classes:
            raise InputFormatError(
                f"{self.path.name}: no topic can be published; "
                + "; ".join(f"{t}: {why}" for t, why in self.skipped.items())
            )
        self.publishers = {}
        for topic, cls in self._classes.items():
            latched = topic.rstrip("/").endswith("tf_static")
            qos = QoSProfile(
                depth=int(qos_depth), reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                else DurabilityPolicy.VOLATILE,
            )
            self.publishers[topic] = node.create_publisher(cls, topic, qos)
        self._clock = None
        if clock:
            from rosgraph_msgs.msg import Clock

            self._clock = node.create_publisher(Clock, "/clock", 10)

    @property
    def topics(self) -> list[str]:
        """The topics this player publishes, sorted."""
        return sorted(self.publishers)

    def wait_for_subscribers(self, timeout: float, topics: Sequence[str] | None = None) -> bool:
        """Wait until each publisher (of ``topics``, default all) has a subscriber; True if so."""
        deadline = time.monotonic() + float(timeout)
        pubs = [self.publishers[t] for t in (topics or self.publishers)]
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            time.sleep(0.02)
        return all(p.get_subscription_count() > 0 for p in pubs)

    def _messages(self, reader):
        connections = [c for c in reader.connections if c.topic in self._classes]
        stream = reader.messages(connections=connections, start=self._start_ns, stop=self._stop_ns)
        while True:
            try:
                conn, receive_ns, raw = next(stream)
                msg = reader.deserialize(raw, conn.msgtype)
            except StopIteration:
                return
            except Exception as err:  # rosbags raises several unrelated types on damaged input
                raise InputFormatError(
                    f"cannot decode {str(self.path)!r} (truncated or damaged?): "
                    f"{' '.join(str(err).split()) or type(err).__name__}"
                ) from err
            yield conn.topic, receive_ns, to_ros(msg, self._classes[conn.topic])

    def play(
        self,
        *,
        loop: bool = False,
        on_publish: Callable[[str, object, float], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> PlayStats:
        """Publish the messages at their recorded pace; returns when done (or stopped).

        Parameters
        ----------
        loop : bool, keyword-only
            Start over at the end, until ``should_stop`` says so (or Ctrl-C).
        on_publish : callable, optional, keyword-only
            Called as ``on_publish(topic, message, monotonic_time)`` right after each send.
        should_stop : callable, optional, keyword-only
            Polled before each message; True ends the play.

        Raises
        ------
        InputFormatError
            The recording is damaged, or a message does not fit its rclpy type.
        """
        from rosbags.highlevel import AnyReader

        stats = PlayStats(published={t: 0 for t in self.publishers})
        first_send = last_send = None
        while True:
            wall0 = None
            bag0 = None
            with AnyReader([self.path]) as reader:
                for topic, receive_ns, msg in self._messages(reader):
                    if should_stop is not None and should_stop():
                        return self._finish(stats, first_send, last_send)
                    if wall0 is None:
                        wall0, bag0 = time.monotonic(), receive_ns
                    due = wall0 + (receive_ns - bag0) * 1e-9 / self.rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    stats.max_lag = max(stats.max_lag, time.monotonic() - due)
                    if self._clock is not None:
                        self._publish_clock(receive_ns)
                    self.publishers[topic].publish(msg)
                    sent = time.monotonic()
                    first_send = sent if first_send is None else first_send
                    last_send = sent
                    stats.published[topic] += 1
                    if on_publish is not None:
                        on_publish(topic, msg, sent)
            stats.loops += 1
            if not loop or wall0 is None:
                return self._finish(stats, first_send, last_send)

    def _publish_clock(self, receive_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(receive_ns), 1_000_000_000)
        assert self._clock is not None  # called only when the /clock publisher exists
        self._clock.publish(msg)

    @staticmethod
    def _finish(stats: PlayStats, first_send, last_send) -> PlayStats:
        if first_send is not None:
            stats.wall_time = float(last_send - first_send)
        return stats
