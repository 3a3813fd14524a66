"""When and how fast a recording is played back live: one record, one set of checks.

:class:`PlaybackParams` is shared by ``evgrid replay`` (its options are generated from the
record's fields) and :class:`evgrid.ros.replay.BagPlayer`, so that a bad rate, start, duration or
wait is the same one-line :class:`~evgrid.errors.ParameterError` from both. ``evgrid run``'s
``--start`` and ``--duration`` are its ``start`` and ``duration`` fields too
(:func:`window_options`, :meth:`PlaybackParams.window`), checked by the same code. This module
imports no ROS package: the commands check their options before ROS is imported.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

from evgrid._params import FrontEndOption, front_end_options, option
from evgrid.errors import ParameterError

__all__ = ["PlaybackParams", "window_options"]


@dataclass(frozen=True)
class PlaybackParams:
    """The timing of a live replay.

    Attributes
    ----------
    rate : float
        Speed factor, finite and > 0: 2 plays twice as fast.
    start : float
        Seconds of the recording to skip (finite, >= 0).
    duration : float, optional
        Seconds of recording time to play after ``start`` (finite, > 0); ``None``: to the end.
    wait_for_subscribers : float
        Seconds to wait for a subscriber on every topic before the first send (finite, >= 0).

    Raises
    ------
    ParameterError
        A value outside the ranges above, naming the field and what was given.

    Examples
    --------
    >>> PlaybackParams(rate=2.0).rate
    2.0
    >>> PlaybackParams(duration=0.0)
    Traceback (most recent call last):
    ...
    evgrid.errors.ParameterError: duration must be a number of seconds > 0, got 0.0
    """

    rate: float = option(1.0, metavar="R", help="speed factor: 2 plays twice as fast")
    start: float = option(0.0, metavar="S", help="skip the first S seconds of the recording")
    duration: float | None = option(None, metavar="S",
                                    help="play only S seconds of the recording")
    wait_for_subscribers: float = option(
        0.0, metavar="S",
        help="wait up to S seconds for a subscriber on every topic before starting",
    )

    def __post_init__(self) -> None:
        if not _finite(self.rate) or not self.rate > 0:
            raise ParameterError(f"rate must be a number > 0, got {self.rate!r}")
        if not _finite(self.start) or not self.start >= 0:
            raise ParameterError(f"start must be a number of seconds >= 0, got {self.start!r}")
        if self.duration is not None and (not _finite(self.duration) or not self.duration > 0):
            raise ParameterError(
                f"duration must be a number of seconds > 0, got {self.duration!r}"
            )
        if not _finite(self.wait_for_subscribers) or not self.wait_for_subscribers >= 0:
            raise ParameterError(
                f"wait_for_subscribers must be a number of seconds >= 0, got "
                f"{self.wait_for_subscribers!r}"
            )

    def window(self, first: float) -> tuple[float, float]:
        """The span ``[low, high)`` of stamps that ``start`` and ``duration`` select in a
        recording whose first stamp is ``first`` (``high`` is infinite without a duration).

        Examples
        --------
        >>> PlaybackParams(start=2.0, duration=3.0).window(100.0)
        (102.0, 105.0)
        """
        low = first + self.start
        return low, math.inf if self.duration is None else low + self.duration


def window_options(**help_lines: str) -> list[FrontEndOption]:
    """The ``start`` and ``duration`` fields as command-line options (``evgrid run``'s
    ``--start`` and ``--duration``), with the help lines given by field name where a command
    words them for itself; their values go to :class:`PlaybackParams`, which checks them."""
    options = [o for o in front_end_options(PlaybackParams) if o.name in ("start", "duration")]
    return [dataclasses.replace(o, help=help_lines.get(o.name, o.help)) for o in options]


def _finite(value: object) -> bool:
    """A real number that is not NaN or infinite (a text or None is not)."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(float(value)))
