"""A simulated moving robot with ground truth: raw laser scans and odometry, as recordings have.

The ``moving`` scenario is the simulated twin of a laser on a wheelchair driving corridors among
people (``../shared/data/leg_tracker_benchmarks``, issue 14). Its outputs are what a recording
gives (:class:`evgrid.sensors.Scan` messages of a laser and odometry poses) plus the truth
behind them, so that evgrid runs on it through the same code path as on a real bag
(:mod:`evgrid.sim.moving_eval`).

The world
    A corridor loop: an outer wall of 20 x 12 m around an inner block, corridors 3.2 m wide, two
    recesses in the inner block and a pillar. The outer wall is glazed between piers 0.3 m wide
    every 2.5 m: the laser sees through the glass into open space beyond (no return). Along the
    outer walls stand tables and chairs on thin legs (radius 12-20 mm, well under a 0.05 m cell),
    a coat stand and a cabinet. Only what crosses the laser's plane (0.4 m high) is cast: table
    and chair legs, not their tops.
People (:class:`Person`)
    Legs, not discs: two circles 0.11 m across, 0.1 m apart sideways, that walk: each foot
    stands still on the floor for 60 % of a 1.2 m gait cycle and swings to its next place in the
    rest, the two half a cycle apart; the scan plane cuts each leg (a line from foot to hip) 39 %
    of the way up, where a leg in stance moves at 0.39 times the body's speed and a swinging one
    at up to about 3 times it. A swinging leg returns nothing (its beams stop at it, with no
    range), so the laser sees the leg a walker stands on, as on the recording, where one leg of
    a walker is seen in 80 % of sightings (``docs/legs.py``). And the laser loses a walker for
    whole scans (no leg returns), in runs, more often beyond 3 m, as the recording's laser loses
    its walkers on 38 % of their scans (``Person.lost_after_seen``). Six walk, most of them
    towards the robot as on the recording (three oncoming, one overtaking, one crossing the
    corridor, one pacing up and down); two stand still where the robot only sees them after a
    corner, and must not be flagged.
The robot
    Drives the loop counter-clockwise at 1 m/s along the corridors' middle, through rounded
    corners of radius 1.2 m (0.83 rad/s), starting in the middle of the south corridor.
The laser (:class:`MovingLaser`)
    270 deg in 768 beams at 7.5 Hz, 0.03-11 m, 0.4 m above the floor, as the wheelchair's. Beams
    are taken one after the other (``time_increment``, the recording's: 0.05 s for the 768 beams),
    from the pose the sensor has at that instant: a scan taken while turning is skewed, and
    deskewing by the beam times undoes it. Three fixed sectors never return (+inf, as measured on
    the recording by ``docs/silent_sectors.py``: -135..-116.7 deg, 71..99.5 deg and the last
    beams from 133.9 deg); a surface returns nearly always up to ``dropout_from`` (5 m), beyond
    it a growing share of beams gives no return (+inf), to a quarter at ``range_max``, beyond
    which none returns; beams at grazing incidence drop more often; returns have Gaussian noise;
    a share of the beams without a return give NaN instead, more of them beside a near return
    (:meth:`MovingLaser.nan_probability`, fitted on the recording). With the glazed outer walls
    (below), 58 % of the beams return nothing and the median return is at 2.1 m, as on the
    recording (``docs/sim_vs_real.py``).
The odometry (:class:`OdometryModel`)
    ``base_link`` in ``odom`` at 50 Hz, starting at the origin: the true motion, integrated with a
    scale error and random-walk noise on every increment (so it drifts), and stamped ``lag``
    seconds late (the pose stamped ``t`` is the true pose of ``t - lag``, plus drift), as the real
    recording's odometry lags its scans by about 0.15 s.
Ground truth (:class:`PeopleTruth`, :meth:`MovingRun.static_distance`)
    Per scan: every person's id, world position, position in the true laser frame at the scan's
    stamp, speed, whether they walk (>= 0.3 m/s, the rule of :func:`evgrid.scoring.label_walking`)
    and how many beams hit them; the true robot and laser poses; and the static structure as
    polygons (distances and cell masks on any grid).

Everything is seeded: :func:`simulate_moving` with the same scenario and seed gives the same run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from evgrid.errors import ParameterError
from evgrid.grid import GridGeometry
from evgrid.sensors import Scan
from evgrid.sim.scene import StaticObject, Track, box, circle
from evgrid.transforms import compose, inverse, wrap_angle

__all__ = [
    "MOVING_SCENARIOS",
    "MovingLaser",
    "MovingRun",
    "MovingScenario",
    "OdometryModel",
    "PeopleTruth",
    "Person",
    "cast_scene",
    "moving_scenario",
    "simulate_moving",
]

#: Names of the moving-robot scenarios (``evgrid demo --scenario moving``).
MOVING_SCENARIOS = ("moving",)

#: Walking speed threshold, m/s (issue 14's rule, :func:`evgrid.scoring.label_walking`).
WALKING_SPEED = 0.3


# --------------------------------------------------------------------------------------------
# Sensor and odometry models
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MovingLaser:
    """A planar laser on a moving robot, with the failings of a real one.

    Attributes
    ----------
    extrinsic : (x, y, yaw)
        The laser's pose in ``base_link`` (metres, radians).
    fov : float
        Field of view, radians, centred on the laser's x axis.
    n_beams : int
    range_min, range_max : float
        Metres. Nothing beyond ``range_max`` returns.
    scan_period : float
        Seconds between scans (the header stamp is the first beam's time).
    time_increment : float
        Seconds between consecutive beams: the wheelchair's laser's 6.51e-5 s (1024 steps a
        turn at 15 turns a second; its 768 beams take 0.05 s, every other turn is published).
    height : float
        The scan plane above the floor, metres: the static objects crossing it are cast.
    never_return : tuple of (float, float)
        Laser-frame angle sectors (radians) that never return (+inf).
    dropout_from : float
        Beyond this true range (metres) the probability of no return grows linearly, to
        ``dropout_at_max`` at ``range_max``.
    dropout_at_max : float
    grazing_from : float
        Incidence (radians from the surface normal) beyond which a beam drops with probability
        ``grazing_dropout``.
    grazing_dropout : float
    range_noise : float
        Standard deviation of the range noise, metres.
    nan_rate : float
        Probability that a beam without a return (outside the never-returning sectors), far from
        any return of its scan, reports NaN (no measurement) instead of +inf. The wheelchair's
        laser reports NaN on 7 % of its beams outside its silent sectors (14 % of those without
        a return), but not evenly: 10.7 % of the beams without a return more than 10 beams from
        the scan's nearest return, 27 % of those 1-3 beams from one, the more the nearer that
        return (``python docs/legs.py``: NaN by the beams to the nearest return and its range).
    nan_near, nan_gap, nan_range : float
        Beside returns the NaN probability rises: a beam without a return ``g`` beams from the
        scan's nearest return, of range ``r``, reports NaN with probability
        ``nan_rate + nan_near * exp(-(g - 1) / nan_gap) * exp(-r / nan_range)``
        (:meth:`nan_probability`). The defaults are the maximum-likelihood fit on the
        wheelchair's 86 827 beams without a return outside its silent sectors (0.10, 0.50, 5.8
        beams, 3.8 m). A walker's returns are near returns like any other: on the recording 0.25
        of the beams without a return within 0.15 m across a walker are NaN (0.06 of the same
        beams 60 scans later), in the simulation with this fit 0.24 (``python docs/legs.py``);
        ``nan_near = 0`` gives NaN at the flat ``nan_rate``.
    """

    extrinsic: tuple[float, float, float] = (0.35, 0.0, 0.0)
    fov: float = math.radians(270.0)
    n_beams: int = 768
    range_min: float = 0.03
    range_max: float = 11.0
    scan_period: float = 1.0 / 7.5
    time_increment: float = 1.0 / 15.0 / 1024
    height: float = 0.4
    never_return: tuple[tuple[float, float], ...] = (
        (math.radians(-135.0), math.radians(-116.7)),
        (math.radians(71.0), math.radians(99.5)),
        (math.radians(133.9), math.radians(135.0)),
    )
    dropout_from: float = 5.0
    dropout_at_max: float = 0.25
    grazing_from: float = math.radians(75.0)
    grazing_dropout: float = 0.5
    range_noise: float = 0.01
    nan_rate: float = 0.10
    nan_near: float = 0.5
    nan_gap: float = 5.8
    nan_range: float = 3.8

    def __post_init__(self) -> None:
        checks = (
            ("fov", 0.0 < self.fov <= 2 * math.pi, "in (0, 2 pi]"),
            ("n_beams", int(self.n_beams) == self.n_beams and self.n_beams >= 2, "an integer >= 2"),
            ("range_min", 0.0 <= self.range_min < self.range_max, ">= 0 and < range_max"),
            ("range_max", math.isfinite(self.range_max), "finite"),
            ("scan_period", self.scan_period > 0.0, "> 0 seconds"),
            ("time_increment", 0.0 <= self.time_increment * (self.n_beams - 1)
             <= self.scan_period, ">= 0 and all beams within scan_period"),
            ("dropout_from", 0.0 <= self.dropout_from <= self.range_max, "in [0, range_max]"),
            ("dropout_at_max", 0.0 <= self.dropout_at_max <= 1.0, "in [0, 1]"),
            ("grazing_dropout", 0.0 <= self.grazing_dropout <= 1.0, "in [0, 1]"),
            ("range_noise", self.range_noise >= 0.0, ">= 0"),
            ("nan_rate", 0.0 <= self.nan_rate < 1.0, "in [0, 1)"),
            ("nan_near", 0.0 <= self.nan_near and self.nan_rate + self.nan_near <= 1.0,
             ">= 0 with nan_rate + nan_near <= 1"),
            ("nan_gap", self.nan_gap > 0.0, "> 0 beams"),
            ("nan_range", self.nan_range > 0.0, "> 0 metres"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise ParameterError(
                    f"MovingLaser.{name} must be {allowed}, got {getattr(self, name)!r}"
                )
        object.__setattr__(self, "extrinsic", tuple(float(v) for v in self.extrinsic))
        object.__setattr__(
            self, "never_return", tuple((float(a), float(b)) for a, b in self.never_return)
        )

    @property
    def angle_min(self) -> float:
        return -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        return self.fov / (self.n_beams - 1)

    def angles(self) -> np.ndarray:
        """(N,) laser-frame beam angles, radians."""
        return self.angle_min + np.arange(self.n_beams) * self.angle_increment

    def beam_offsets(self) -> np.ndarray:
        """(N,) time of each beam after the scan's stamp, seconds."""
        return np.arange(self.n_beams) * self.time_increment

    def nan_probability(self, ranges) -> np.ndarray:
        """(N,) the probability that each beam of a scan without a return reports NaN.

        Parameters
        ----------
        ranges : (N,) array_like
            The scan's ranges in beam order, finite where a beam returned.

        Returns
        -------
        (N,) ndarray
            ``nan_rate + nan_near * exp(-(g - 1) / nan_gap) * exp(-r / nan_range)`` for a beam
            without a return, ``g`` beams from the nearest returning beam, of range ``r``
            (``nan_rate`` in a scan without returns); 0 for a returning beam. The sectors that
            never return are the caller's to exclude.
        """
        r = np.asarray(ranges, dtype=np.float64)
        returned = np.flatnonzero(np.isfinite(r))
        out = np.where(np.isfinite(r), 0.0, self.nan_rate)
        if len(returned) == 0 or self.nan_near == 0.0:
            return out
        index = np.arange(len(r))
        j = np.searchsorted(returned, index)
        before = returned[np.clip(j - 1, 0, len(returned) - 1)]
        after = returned[np.clip(j, 0, len(returned) - 1)]
        nearest = np.where(np.abs(index - before) <= np.abs(after - index), before, after)
        gap = np.abs(index - nearest)
        excess = (self.nan_near * np.exp(-(gap - 1) / self.nan_gap)
                  * np.exp(-r[nearest] / self.nan_range))
        return np.where(np.isfinite(r), 0.0, self.nan_rate + excess)

    def never_returns(self, angles) -> np.ndarray:
        """Whether laser-frame ``angles`` lie in a sector that never returns."""
        a = np.asarray(angles, dtype=np.float64)
        out = np.zeros(a.shape, dtype=bool)
        for lo, hi in self.never_return:
            out |= (a >= lo) & (a <= hi)
        return out


@dataclass(frozen=True)
class OdometryModel:
    """Wheel odometry: drifting and late.

    Each increment of the true motion between two odometry samples, in the robot frame, is scaled
    by ``1 + scale_error`` (forward, heading) and gets Gaussian noise whose variance grows with the
    distance driven (a random walk): ``noise[0]`` metres and ``noise[1]`` radians per square root
    of a metre. The result is stamped ``lag`` seconds after the true motion it measured.

    Attributes
    ----------
    rate : float
        Samples per second.
    lag : float
        Seconds between the true motion and its stamp (>= 0).
    scale_error : (float, float)
        Relative error of the forward distance and of the heading change.
    noise : (float, float)
        Random-walk noise density: metres / sqrt(m), radians / sqrt(m).
    """

    rate: float = 50.0
    lag: float = 0.15
    scale_error: tuple[float, float] = (0.01, 0.015)
    noise: tuple[float, float] = (0.02, 0.008)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ParameterError(f"OdometryModel.rate must be > 0 per second, got {self.rate!r}")
        if not (math.isfinite(self.lag) and self.lag >= 0):
            raise ParameterError(f"OdometryModel.lag must be >= 0 seconds, got {self.lag!r}")
        for name in ("scale_error", "noise"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 2 or not all(math.isfinite(v) for v in values):
                raise ParameterError(f"OdometryModel.{name} must be two finite numbers")
            object.__setattr__(self, name, values)
        if min(self.noise) < 0:
            raise ParameterError(f"OdometryModel.noise must be >= 0, got {self.noise!r}")


# --------------------------------------------------------------------------------------------
# People
# --------------------------------------------------------------------------------------------


def _track_arrays(track: Track, times: np.ndarray) -> np.ndarray:
    """(..., 3) poses ``(x, y, yaw)`` of a track at an array of times (vectorised Track.at)."""
    t = np.asarray(times, dtype=np.float64)
    out = np.empty(t.shape + (3,))
    for k in range(3):
        out[..., k] = np.interp(t, track.times, track.poses[:, k])
    return out


def _track_distance(track: Track, times: np.ndarray) -> np.ndarray:
    """Path length travelled along a track by ``times`` (piecewise linear)."""
    steps = np.hypot(*np.diff(track.poses[:, :2], axis=0).T) if len(track.times) > 1 else []
    travelled = np.concatenate(([0.0], np.cumsum(steps)))
    return np.interp(np.asarray(times, dtype=np.float64), track.times, travelled)


def _track_speed(track: Track, times: np.ndarray) -> np.ndarray:
    """Speed along a track at ``times``, m/s (the segment's; 0 before and after it)."""
    t = np.asarray(times, dtype=np.float64)
    if len(track.times) < 2:
        return np.zeros(t.shape)
    seg = np.hypot(*np.diff(track.poses[:, :2], axis=0).T) / np.diff(track.times)
    index = np.searchsorted(track.times, t, side="right") - 1
    inside = (index >= 0) & (index < len(seg))
    return np.where(inside, seg[np.clip(index, 0, len(seg) - 1)], 0.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """``(1 - cos(pi x)) / 2`` on [0, 1]: a swing that starts and ends at rest."""
    return 0.5 - 0.5 * np.cos(math.pi * np.clip(x, 0.0, 1.0))


@dataclass(frozen=True, eq=False)
class Person:
    """A person seen at leg height: two legs, each alternately standing and swinging.

    The gait is parameterised by the distance walked along the track: in each cycle of
    ``stride`` metres a foot stands still on the floor for the ``stance`` share of the cycle
    (placed where the body passes over it halfway through its stance, on its side of the path),
    then swings to its next placement, ``stride`` metres on, while the body walks the rest of
    the cycle (about 2.5 times the body's speed); the two legs are half a cycle apart, so both
    stand at the turn of each step. The scan plane cuts the leg, a straight line from the foot to
    the hip (above the body, on the same side), at ``lean`` of the way up: a leg in stance stands
    nearly still there (``lean`` times the body's speed) and the swinging leg moves fast. A
    person who stops keeps their feet where they are; one who stands still from the start has
    both feet under the body.

    Attributes
    ----------
    track : Track
        The body's ``(x, y, yaw)`` over time (yaw: walking direction).
    name : str
    leg_radius : float
        Metres (a shin at the scan plane: 0.1-0.12 m across).
    leg_spread : float
        Lateral distance between the legs' centres, metres (a walker's step width: seen from
        ahead or behind, one leg partly hides the other).
    stride : float
        Distance walked per gait cycle (two steps), metres.
    stance : float
        Share of the cycle each foot stands on the floor, in (0.5, 1): both feet stand for
        ``stance - 0.5`` of each half cycle (0.6: human walking's 60 % stance).
    lean : float
        Where the scan plane cuts the leg, as a share of the way from the foot to the hip, in
        [0, 1]: for :class:`MovingLaser`'s plane 0.4 m above the floor, ankles at 0.08 m and
        hips at 0.9 m, ``(0.4 - 0.08) / (0.9 - 0.08) = 0.39``. There a leg in stance moves at
        0.39 times the body's speed.
    swing_returns : float
        Probability, in [0, 1], that a beam on a *swinging* leg returns its range. The rest
        return nothing (like the laser's other beams without a return: +inf, or NaN at the
        laser's ``nan_rate``) but do not pass through the leg. In swing the knee bends and the
        shank slopes steeply, so the laser meets it far from its surface normal and, on
        clothing, gets no echo back; a leg in stance stands nearly upright and returns. On the
        wheelchair recording a walker's visible leg stands still for several scans and then
        jumps a step ahead, and a swinging leg is hardly ever seen (``docs/legs.py``). 1 gives
        every leg's returns whatever its phase.
    lost_after_seen, lost_after_lost : (float, float)
        A walking person's legs return nothing at all in some scans (the laser loses the
        person; their beams still stop at the legs, with no range, as a swinging leg's). Whether
        a scan loses a walker is a two-state chain over the scans: the probability that a scan
        loses them after a scan that did not, and after one that did, each as ``(within,
        beyond)`` ``lost_from`` metres of the laser. On the wheelchair recording a walker
        within its annotated span shows a leg-sized run on 62 % of its scans (86 % within 3 m,
        46 % beyond; ``python docs/legs.py``, 93 scans of 6 walkers: 0.93 in the simulation
        before), and the beams at it on the other scans return nothing (386 of 414; 13 a nearer
        return: it is not hidden): the transitions there give the defaults, (0.16, 0.38) after
        a scan that saw the walker (of 31 and 21), (0.0, 0.76) after one that did not (of 6 and
        29).
        ``(0, 0)`` for both: the laser never loses a person. A person standing still is never
        lost.
    lost_from : float
        Metres from the laser (at the scan's stamp) beyond which the second values apply.
    lost_nan : float
        Probability that a beam stopped by the legs of a walker the laser lost in this scan
        reports NaN instead of +inf: on the recording, of the beams within 0.15 m across a lost
        walker 145 of 386 are NaN (0.38), where 0.11 of the beams far from any return are; the
        beams there that pass beside the legs dilute it, and 0.6 gives the simulation's lost
        walkers the recording's share (``python docs/legs.py``). A seen walker's swinging leg
        does not do so (the recording: 0.09 NaN and 0.73 inf a sighting among the beams
        between its first and last return, the laser's rate far from returns), and takes the
        laser's :meth:`MovingLaser.nan_probability`. NaN clears no free space, +inf does.
    """

    track: Track
    name: str = ""
    leg_radius: float = 0.055
    leg_spread: float = 0.1
    stride: float = 1.2
    stance: float = 0.6
    lean: float = 0.39
    swing_returns: float = 0.0
    lost_after_seen: tuple[float, float] = (0.16, 0.38)
    lost_after_lost: tuple[float, float] = (0.0, 0.76)
    lost_from: float = 3.0
    lost_nan: float = 0.6

    def __post_init__(self) -> None:
        for name in ("lost_after_seen", "lost_after_lost"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 2 or not all(0.0 <= v <= 1.0 for v in values):
                raise ParameterError(
                    f"Person.{name} must be two probabilities in [0, 1] (within, beyond "
                    f"lost_from), got {getattr(self, name)!r}")
            object.__setattr__(self, name, values)
        checks = (
            ("lost_from", self.lost_from >= 0.0, ">= 0 metres"),
            ("leg_radius", self.leg_radius > 0.0, "> 0 metres"),
            ("leg_spread", self.leg_spread >= 0.0, ">= 0 metres"),
            ("stride", self.stride > 0.0, "> 0 metres"),
            ("stance", 0.5 < self.stance < 1.0, "in (0.5, 1)"),
            ("lean", 0.0 <= self.lean <= 1.0, "in [0, 1]"),
            ("swing_returns", 0.0 <= self.swing_returns <= 1.0, "in [0, 1]"),
            ("lost_nan", 0.0 <= self.lost_nan <= 1.0, "in [0, 1]"),
        )
        for name, ok, allowed in checks:
            if not (ok and math.isfinite(getattr(self, name))):
                raise ParameterError(
                    f"Person.{name} must be {allowed}, got {getattr(self, name)!r}")

    def positions(self, times) -> np.ndarray:
        """(..., 2) body positions at ``times``."""
        return _track_arrays(self.track, times)[..., :2]

    def speeds(self, times) -> np.ndarray:
        """(...,) speeds at ``times``, m/s."""
        return _track_speed(self.track, times)

    @cached_property
    def _path(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The walked path by arc length: the moving segments' start arc lengths (S,), start
        points (S, 2), unit directions (S, 2), and the whole length (0-d)."""
        points = self.track.poses[:, :2]
        steps = np.diff(points, axis=0)
        lengths = np.hypot(steps[:, 0], steps[:, 1]) if len(points) > 1 else np.zeros(0)
        moving = lengths > 0.0
        arc = np.concatenate(([0.0], np.cumsum(lengths)))
        return (arc[:-1][moving], points[:-1][moving], steps[moving] / lengths[moving, None],
                np.asarray(arc[-1]))

    def _foot(self, arc: np.ndarray, side: float) -> np.ndarray:
        """(..., 2) where a foot stands when placed at arc length ``arc`` on its ``side``
        (+1 left, -1 right) of the path."""
        starts, points, directions, total = self._path
        if len(starts) == 0:  # never walks: the body's place and facing
            x, y, yaw = self.track.poses[0]
            base = np.broadcast_to(np.array([x, y]), np.shape(arc) + (2,))
            direction = np.broadcast_to(np.array([math.cos(yaw), math.sin(yaw)]),
                                        np.shape(arc) + (2,))
        else:
            a = np.clip(arc, 0.0, total)
            k = np.clip(np.searchsorted(starts, a, side="right") - 1, 0, len(starts) - 1)
            direction = directions[k]
            base = points[k] + (a - starts[k])[..., None] * direction
        normal = np.stack((-direction[..., 1], direction[..., 0]), axis=-1)
        return base + (side * 0.5 * self.leg_spread) * normal

    def swinging(self, times) -> np.ndarray:
        """(..., 2) bool: whether each leg (left, right) swings at ``times`` (its foot off the
        floor, the person walking)."""
        walked = _track_distance(self.track, times)
        moving = _track_speed(self.track, times) > 0.0
        out = np.empty(np.shape(walked) + (2,), dtype=bool)
        for leg, phase in enumerate((0.0, 0.5)):
            cycles = walked / self.stride + phase
            out[..., leg] = moving & (cycles - np.floor(cycles) > self.stance)
        return out

    def legs(self, times) -> np.ndarray:
        """(..., 2, 2) the two legs' centres in the scan plane at ``times`` (left, right; x, y)."""
        pose = _track_arrays(self.track, times)
        walked = _track_distance(self.track, times)
        c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
        out = np.empty(pose.shape[:-1] + (2, 2))
        for leg, (phase, side) in enumerate(((0.0, 1.0), (0.5, -1.0))):
            cycles = walked / self.stride + phase
            n = np.floor(cycles)
            within = cycles - n
            placed = (n + 0.5 * self.stance - phase) * self.stride
            here, there = self._foot(placed, side), self._foot(placed + self.stride, side)
            swing = _smoothstep((within - self.stance) / (1.0 - self.stance))
            foot = here + swing[..., None] * (there - here)
            hip = np.stack((pose[..., 0] - s * side * 0.5 * self.leg_spread,
                            pose[..., 1] + c * side * 0.5 * self.leg_spread), axis=-1)
            out[..., leg, :] = foot + self.lean * (hip - foot)
        return out


# --------------------------------------------------------------------------------------------
# The scenario
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MovingScenario:
    """A moving robot's world, path, laser and odometry.

    Attributes
    ----------
    name : str
    static : tuple of StaticObject
        Walls and furniture, world frame.
    people : tuple of Person
    robot : Track
        ``base_link`` in the world.
    laser : MovingLaser
    odometry : OdometryModel
    duration : float
        Seconds simulated from time 0.
    description : str
    """

    name: str
    static: tuple[StaticObject, ...]
    people: tuple[Person, ...]
    robot: Track
    laser: MovingLaser = field(default_factory=MovingLaser)
    odometry: OdometryModel = field(default_factory=OdometryModel)
    duration: float = 50.0
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "static", tuple(self.static))
        object.__setattr__(self, "people", tuple(self.people))
        if not (math.isfinite(self.duration) and self.duration >= self.laser.scan_period):
            raise ParameterError(
                f"duration must be at least one scan period ({self.laser.scan_period:.3f} s), "
                f"got {self.duration!r}"
            )

    @property
    def n_scans(self) -> int:
        return int(math.floor(self.duration / self.laser.scan_period + 1e-9))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the static structure, metres."""
        pts = np.concatenate([o.footprint for o in self.static])
        return (float(pts[:, 0].min()), float(pts[:, 0].max()), float(pts[:, 1].min()),
                float(pts[:, 1].max()))

    def in_plane(self) -> tuple[StaticObject, ...]:
        """The static objects that cross the laser's plane."""
        h = self.laser.height
        return tuple(o for o in self.static if o.height[0] <= h <= o.height[1])


# The corridor loop: outer wall 20 x 12 m, inner block 3.2..16.8 x 3.2..8.8.
_OUTER = (0.0, 0.0, 20.0, 12.0)
_INNER = (3.2, 3.2, 16.8, 8.8)
_WALL = 0.15
# The robot's centreline: a rounded rectangle in the corridors' middle (counter-clockwise).
_LOOP = (1.6, 1.6, 18.4, 10.4)
_CORNER = 1.2
# The outer walls' glazing: piers 0.3 m wide every 2.5 m, solid 1 m from each corner.
_PIER, _PIER_PITCH, _SOLID_END = 0.3, 2.5, 1.0


def _loop_length() -> float:
    x0, y0, x1, y1 = _LOOP
    return 2 * (x1 - x0 - 2 * _CORNER) + 2 * (y1 - y0 - 2 * _CORNER) + 2 * math.pi * _CORNER


def _loop_point(s: np.ndarray, offset: float) -> np.ndarray:
    """(n, 2) points at arc lengths ``s`` along the loop, ``offset`` metres towards its inside.

    The loop starts at the south corridor's west end heading +x and runs counter-clockwise.
    """
    x0, y0, x1, y1 = _LOOP
    r = _CORNER
    straight = (x1 - x0 - 2 * r, y1 - y0 - 2 * r)
    arc = 0.5 * math.pi * r
    # (start point, heading) of the four straights and the centres of the four corners after them
    pieces = [
        ((x0 + r, y0), 0.0, (x1 - r, y0 + r), straight[0]),
        ((x1, y0 + r), 0.5 * math.pi, (x1 - r, y1 - r), straight[1]),
        ((x1 - r, y1), math.pi, (x0 + r, y1 - r), straight[0]),
        ((x0, y1 - r), 1.5 * math.pi, (x0 + r, y0 + r), straight[1]),
    ]
    s = np.mod(np.asarray(s, dtype=np.float64), _loop_length())
    out = np.empty((s.size, 2))
    start = 0.0
    for (px, py), heading, (cx, cy), length in pieces:
        hx, hy = math.cos(heading), math.sin(heading)
        on = (s >= start) & (s < start + length)
        u = s[on] - start
        out[on, 0] = px + u * hx - offset * hy
        out[on, 1] = py + u * hy + offset * hx
        start += length
        on = (s >= start) & (s < start + arc)
        a = heading - 0.5 * math.pi + (s[on] - start) / r
        out[on, 0] = cx + (r - offset) * np.cos(a)
        out[on, 1] = cy + (r - offset) * np.sin(a)
        start += arc
    return out


def _loop_path(s0: float, length: float, offset: float, *, direction: int = 1) -> np.ndarray:
    """Waypoints every ~5 cm along the loop from arc length ``s0``, ``length`` metres."""
    n = max(2, int(math.ceil(abs(length) / 0.05)) + 1)
    return _loop_point(s0 + direction * np.linspace(0.0, length, n), offset)


def _walls() -> list[StaticObject]:
    x0, y0, x1, y1 = _OUTER
    w = _WALL
    # The outer walls are glazed from floor to ceiling between piers (_PIER wide, every
    # _PIER_PITCH metres, solid within _SOLID_END of the corners): a laser sees through the glass
    # and gets no return from the open space beyond, as the wheelchair's laser gets none on
    # half of its beams outside its silent sectors (docs/sim_vs_real.py). Only the piers are
    # structure.
    outer = []
    for name, horizontal, lo, hi, fixed in (("south", True, x0, x1, (y0, y0 + w)),
                                            ("north", True, x0, x1, (y1 - w, y1)),
                                            ("west", False, y0, y1, (x0, x0 + w)),
                                            ("east", False, y0, y1, (x1 - w, x1))):
        solid = [(lo, lo + _SOLID_END), (hi - _SOLID_END, hi)]
        centre = lo + _SOLID_END + 0.5 * _PIER
        while centre + 0.5 * _PIER <= hi - _SOLID_END:
            solid.append((centre - 0.5 * _PIER, centre + 0.5 * _PIER))
            centre += _PIER_PITCH
        for i, (a, b) in enumerate(sorted(solid)):
            footprint = (box(a, fixed[0], b, fixed[1]) if horizontal
                         else box(fixed[0], a, fixed[1], b))
            outer.append(StaticObject(footprint, (0.0, 2.5), f"wall {name} {i}", "wall"))
    ix0, iy0, ix1, iy1 = _INNER
    # The inner block with two recesses (doorways 1.0 m wide, 0.5 m deep) on its south and north
    # faces: wall ends and corners that beams graze.
    inner = [
        StaticObject(box(ix0, iy0 + 0.5, ix1, iy1 - 0.5), (0.0, 2.5), "inner block", "wall"),
        StaticObject(box(ix0, iy0, 9.5, iy0 + 0.5), (0.0, 2.5), "inner south a", "wall"),
        StaticObject(box(10.5, iy0, ix1, iy0 + 0.5), (0.0, 2.5), "inner south b", "wall"),
        StaticObject(box(ix0, iy1 - 0.5, 6.0, iy1), (0.0, 2.5), "inner north a", "wall"),
        StaticObject(box(7.0, iy1 - 0.5, ix1, iy1), (0.0, 2.5), "inner north b", "wall"),
    ]
    pillar = [StaticObject(box(19.3, 5.8, 19.6, 6.1), (0.0, 2.5), "pillar", "wall")]
    return outer + inner + pillar


def _legs_of(name: str, x: float, y: float, length: float, width: float, radius: float,
             top: float) -> list[StaticObject]:
    """Four legs of a table or chair centred at ``(x, y)``, inset 3 cm from its corners."""
    hx, hy = 0.5 * length - 0.03, 0.5 * width - 0.03
    legs = []
    for i, (dx, dy) in enumerate(((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))):
        fp = circle(radius, sides=8) + np.array([x + dx, y + dy])
        legs.append(StaticObject(fp, (0.0, top), f"{name} leg {i}", "furniture"))
    legs.append(StaticObject(box(x - 0.5 * length, y - 0.5 * width, x + 0.5 * length,
                                 y + 0.5 * width), (top, top + 0.03), f"{name} top", "furniture"))
    return legs


def _furniture() -> list[StaticObject]:
    items: list[StaticObject] = []
    # Tables (0.8 x 0.6, legs of 2 cm radius) with a chair (0.42 m, legs of 1.2 cm) beside each.
    tables = [(5.0, 0.55, 0.0), (12.0, 0.55, 0.0), (8.5, 11.45, 0.0), (14.5, 11.45, 0.0),
              (0.55, 7.5, 0.5 * math.pi), (19.45, 3.5, 0.5 * math.pi)]
    for i, (x, y, yaw) in enumerate(tables):
        length, width = (0.8, 0.6) if yaw == 0.0 else (0.6, 0.8)
        items += _legs_of(f"table {i}", x, y, length, width, 0.02, 0.72)
        cx, cy = (x + 0.7, y) if yaw == 0.0 else (x, y + 0.65)
        items += _legs_of(f"chair {i}", cx, cy, 0.42, 0.42, 0.012, 0.45)
    stand = circle(0.015, sides=8) + np.array([17.0, 11.6])
    items.append(StaticObject(stand, (0.0, 1.8), "coat stand", "furniture"))
    items.append(StaticObject(box(0.15, 3.0, 0.6, 4.2), (0.0, 1.0), "cabinet", "furniture"))
    return items


def _person(points, speed, start, name) -> Person:
    return Person(Track.from_path(points, speed, start_time=start), name=name)


def _pacing(a, b, speed: float, start: float, legs: int, name: str, *, turn: float = 0.5) -> Person:
    """Walk from ``a`` to ``b`` and back, ``legs`` times, stopping ``turn`` seconds to turn."""
    ends = (np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    length = float(np.hypot(*(ends[1] - ends[0])))
    times, poses, t = [], [], float(start)
    for k in range(legs):
        p, q = ends[k % 2], ends[(k + 1) % 2]
        yaw = math.atan2(q[1] - p[1], q[0] - p[0])
        times += [t, t + length / speed]
        poses += [(*p, yaw), (*q, yaw)]
        t += length / speed + turn
    return Person(Track(np.array(times), np.array(poses)), name=name)


def _people(rng: np.random.Generator, duration: float) -> tuple[Person, ...]:
    def jitter(scale: float = 1.0) -> float:
        return float(rng.uniform(-0.5, 0.5) * scale)

    far = 2.0 * duration  # long enough to outlast any run
    people = [
        # Oncoming along the loop on the inner side, from the south-east corner onwards.
        _person(_loop_path(15.0 + jitter(), 1.3 * far, 1.1, direction=-1), 1.3 + 0.1 * jitter(),
                0.0, "oncoming 1"),
        # Starts behind the robot and overtakes it on the outer side.
        _person(_loop_path(3.0 + jitter(), 1.5 * far, -0.45), 1.5 + 0.1 * jitter(), 0.5,
                "overtaker"),
        # Crosses the south corridor behind the robot, from the inner recess to the outer wall
        # and back.
        _pacing((10.0, 3.3), (10.3 + 0.2 * jitter(), 0.95), 1.0, 4.0 + jitter(), 40, "crossing"),
        # Oncoming in the north corridor, on the inner side.
        _person(_loop_path(35.0 + jitter(), 1.2 * far, 0.8, direction=-1), 1.1, 2.0 + jitter(),
                "oncoming 2"),
        # Paces up and down the west corridor.
        _pacing((2.3, 3.0), (2.3, 9.0 + jitter()), 0.8, 0.5 + jitter(), 40, "pacer"),
        # Oncoming on the outer side, from the north-east corner onwards.
        _person(_loop_path(29.0 + jitter(), 1.3 * far, -0.6, direction=-1), 1.3 + 0.1 * jitter(),
                3.0, "oncoming 3"),
    ]
    standing = [
        # In the east corridor by the inner wall: in view only after the south-east corner.
        Person(Track.still(17.0, 6.6 + 0.3 * jitter(), math.pi), name="standing 1"),
        # In the north corridor by the outer wall: in view only after the north-east corner.
        Person(Track.still(12.0 + jitter(), 11.0, -0.5 * math.pi), name="standing 2"),
    ]
    return tuple(people + standing)


def moving_scenario(*, seed: int = 0, duration: float | None = None) -> MovingScenario:
    """The ``moving`` scenario: a robot driving a corridor loop among walking and standing people.

    Parameters
    ----------
    seed : int
        Seeds the people's paths (the sensor noise and odometry are seeded by
        :func:`simulate_moving`).
    duration : float, optional
        Seconds to simulate; default one lap (about 47 s). A short run (``duration=12``) covers
        the south corridor and the first corner, with people walking and one standing person
        coming into view.

    Returns
    -------
    MovingScenario
    """
    rng = np.random.default_rng([int(seed), 14])
    speed = 1.0
    lap = _loop_length() / speed
    duration = lap if duration is None else float(duration)
    start = 0.5 * (_LOOP[2] - _LOOP[0] - 2 * _CORNER) - 2.0  # in the south corridor, west of middle
    robot = Track.from_path(_loop_path(start, speed * (duration + 2.0), 0.0), speed)
    return MovingScenario(
        name="moving",
        static=tuple(_walls() + _furniture()),
        people=_people(rng, duration),
        robot=robot,
        duration=duration,
        description=(
            "a robot drives a glazed corridor loop at 1 m/s among walls, furniture on thin legs, "
            "six walking people (on legs that stand and swing) and two standing ones; odometry "
            "drifts and lags 0.15 s; the laser has three never-returning sectors, long-range "
            "dropouts and beams taken one after the other"
        ),
    )


# --------------------------------------------------------------------------------------------
# Ray casting against polygons and circles (exact, per beam)
# --------------------------------------------------------------------------------------------


def _segments(objects) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of the objects' footprints: starts (M, 2), vectors (M, 2), object index (M,)."""
    starts, vectors, owner = [], [], []
    for i, o in enumerate(objects):
        fp = o.footprint
        starts.append(fp)
        vectors.append(np.roll(fp, -1, axis=0) - fp)
        owner.append(np.full(len(fp), i))
    if not starts:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    return np.concatenate(starts), np.concatenate(vectors), np.concatenate(owner)


def cast_scene(
    origins: np.ndarray,
    directions: np.ndarray,
    segments: tuple[np.ndarray, np.ndarray, np.ndarray],
    circles: np.ndarray,
    radius: float,
    max_range: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit of each beam on polygon edges and circles, with its incidence.

    Parameters
    ----------
    origins : (N, 2) ndarray
        Each beam's origin, metres.
    directions : (N,) ndarray
        Each beam's world direction, radians.
    segments : (starts (M, 2), vectors (M, 2), owner (M,))
        Polygon edges (:func:`_segments`); ``owner`` is the static object of each edge.
    circles : (N, C, 2) ndarray
        Centres of C circles of ``radius``, per beam (people's legs where each beam was taken).
    radius : float
    max_range : float

    Returns
    -------
    ranges : (N,) ndarray
        Distance to the first hit, ``inf`` where none within ``max_range``.
    hit : (N,) ndarray of int64
        What was hit: the ``owner`` of the edge (``>= 0``), ``-1 - c`` for circle ``c``
        (``-C <= hit <= -1``), ``-(C + 1)`` for nothing.
    cos_incidence : (N,) ndarray
        ``|cos|`` of the angle between the beam and the surface normal at the hit (1 head-on,
        0 grazing); 1 where nothing was hit.
    """
    n = len(directions)
    d = np.column_stack((np.cos(directions), np.sin(directions)))
    best = np.full(n, np.inf)
    hit = np.full(n, -(circles.shape[1] + 1), dtype=np.int64)
    cos_inc = np.ones(n)
    starts, vectors, owner = segments
    if len(starts):
        rel = starts[None, :, :] - origins[:, None, :]  # (N, M, 2)
        denom = d[:, None, 0] * vectors[None, :, 1] - d[:, None, 1] * vectors[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (rel[..., 0] * vectors[None, :, 1] - rel[..., 1] * vectors[None, :, 0]) / denom
            u = (rel[..., 0] * d[:, None, 1] - rel[..., 1] * d[:, None, 0]) / denom
        ok = (denom != 0.0) & (t > 0.0) & (u >= 0.0) & (u <= 1.0)
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, axis=1)
        t_best = t[np.arange(n), j]
        found = np.isfinite(t_best)
        best = np.where(found, t_best, best)
        hit = np.where(found, owner[j], hit)
        length = np.hypot(vectors[j, 0], vectors[j, 1])
        cos_inc = np.where(found, np.abs(denom[np.arange(n), j]) / length, cos_inc)
    if circles.shape[1]:
        f = origins[:, None, :] - circles  # (N, C, 2)
        b = f[..., 0] * d[:, None, 0] + f[..., 1] * d[:, None, 1]
        disc = b * b - (np.einsum("ncx,ncx->nc", f, f) - radius * radius)
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(disc)
        t = np.where((disc >= 0.0) & (t > 0.0), t, np.inf)
        c = np.argmin(t, axis=1)
        t_c = t[np.arange(n), c]
        nearer = t_c < best
        best = np.where(nearer, t_c, best)
        hit = np.where(nearer, -1 - c, hit)
        point = origins + np.where(nearer, t_c, 0.0)[:, None] * d
        normal = (point - circles[np.arange(n), c]) / radius
        cos_c = np.abs(normal[:, 0] * d[:, 0] + normal[:, 1] * d[:, 1])
        cos_inc = np.where(nearer, cos_c, cos_inc)
    best = np.where(best <= max_range, best, np.inf)
    return best, hit, cos_inc


# --------------------------------------------------------------------------------------------
# A simulated run
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PeopleTruth:
    """Where the people are at one scan.

    Attributes
    ----------
    ids : (P,) ndarray of int
        Index into :attr:`MovingScenario.people`.
    world : (P, 2) ndarray
        Body positions in the world at the time the scan saw them (the mean time of the beams that
        hit them; the scan's stamp for those not hit).
    sensor : (P, 2) ndarray
        The same positions in the laser frame at the scan's stamp (true pose): where an annotator
        would put them.
    speed : (P,) ndarray
        m/s.
    walking : (P,) ndarray of bool
        ``speed >= 0.3`` m/s.
    beams : (P,) ndarray of int
        Beams of the scan that hit the person's legs and returned.
    lost : (P,) ndarray of bool
        The laser lost the person in this scan: their legs returned nothing
        (:attr:`Person.lost_after_seen`).
    """

    ids: np.ndarray
    world: np.ndarray
    sensor: np.ndarray
    speed: np.ndarray
    walking: np.ndarray
    beams: np.ndarray
    lost: np.ndarray

    def visible(self, min_beams: int = 3) -> np.ndarray:
        """(P,) bool: hit by at least ``min_beams`` beams."""
        return self.beams >= min_beams


@dataclass(frozen=True, eq=False)
class MovingRun:
    """A simulated recording of the moving robot and its ground truth.

    Attributes
    ----------
    scenario : MovingScenario
    scans : tuple of Scan
        Frame ``"laser"``, stamped with their first beam's time, with the laser's
        ``time_increment`` (beam ``i`` taken at ``stamp + i * time_increment``).
    odometry_stamps : (M,) ndarray
        Seconds.
    odometry_poses : (M, 3) ndarray
        ``base_link`` in ``odom`` as reported (drift, lag).
    robot_poses : (K, 3) ndarray
        True ``base_link`` in the world at each scan's stamp.
    laser_poses : (K, 3) ndarray
        True laser pose in the world at each scan's stamp.
    people : tuple of PeopleTruth
        One per scan.
    """

    scenario: MovingScenario
    scans: tuple[Scan, ...]
    odometry_stamps: np.ndarray
    odometry_poses: np.ndarray
    robot_poses: np.ndarray
    laser_poses: np.ndarray
    people: tuple[PeopleTruth, ...]

    @property
    def extrinsic(self) -> tuple[float, float, float]:
        """The laser's pose in ``base_link``."""
        return self.scenario.laser.extrinsic

    @property
    def stamps(self) -> np.ndarray:
        return np.array([s.stamp for s in self.scans])

    @property
    def laser_end_poses(self) -> np.ndarray:
        """(K, 3) true laser pose in the world at each scan's last beam (``Scan.end_stamp``)."""
        ends = np.array([s.end_stamp for s in self.scans])
        return compose(self.true_robot(ends), self.extrinsic)

    def true_robot(self, times) -> np.ndarray:
        """(..., 3) the true ``base_link`` pose in the world at ``times``."""
        return _track_arrays(self.scenario.robot, times)

    def static_distance(self, points) -> np.ndarray:
        """Distance (metres) from world points to the nearest static structure (0 inside it).

        All static objects count, whatever their height (a table top is structure too).

        Parameters
        ----------
        points : (K, 2) array_like

        Returns
        -------
        (K,) ndarray
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        starts, vectors, length2, boxes = self._static_geometry
        if len(p) == 0:
            return np.zeros(0)
        rel = p[:, None, :] - starts[None, :, :]
        u = np.clip(np.einsum("kmx,mx->km", rel, vectors) / length2, 0.0, 1.0)
        nearest = starts[None] + u[..., None] * vectors[None]
        dist = np.hypot(*(p[:, None, :] - nearest).transpose(2, 0, 1)).min(axis=1)
        for o, (x0, y0, x1, y1) in zip(self.scenario.static, boxes):
            near = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
            if near.any():
                dist[near] = np.where(_inside(p[near], o.footprint), 0.0, dist[near])
        return dist

    @cached_property
    def _static_geometry(self):
        starts, vectors, _ = _segments(self.scenario.static)
        boxes = [(*o.footprint.min(axis=0), *o.footprint.max(axis=0)) for o in self.scenario.static]
        return starts, vectors, np.einsum("mx,mx->m", vectors, vectors), boxes

    def static_cells(self, geometry: GridGeometry) -> np.ndarray:
        """(H, W) bool: cells that hold part of the static structure (even a 2 cm leg).

        A cell counts when the structure comes within half its diagonal of its centre (the
        circle around the cell: a cell the structure touches always counts).
        """
        x, y = geometry.cell_centers()
        d = self.static_distance(np.column_stack((x.ravel(), y.ravel())))
        return (d <= geometry.resolution * math.sqrt(0.5)).reshape(geometry.shape)


def _inside(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    px, py = points[:, 0], points[:, 1]
    xs, ys = polygon[:, 0], polygon[:, 1]
    for i in range(len(polygon)):
        xa, ya, xb, yb = xs[i - 1], ys[i - 1], xs[i], ys[i]
        if ya == yb:
            continue
        crosses = (ya > py) != (yb > py)
        x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (px < x_cross)
    return inside


def _odometry(scenario: MovingScenario, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    model = scenario.odometry
    dt = 1.0 / model.rate
    n = int(math.ceil((scenario.duration + 1.0 + model.lag) / dt)) + 1
    measured = -model.lag - 0.5 + np.arange(n) * dt  # true times the samples measure
    true = _track_arrays(scenario.robot, measured)
    # increments in the robot frame
    c, s = np.cos(true[:-1, 2]), np.sin(true[:-1, 2])
    dxw, dyw = np.diff(true[:, 0]), np.diff(true[:, 1])
    forward = c * dxw + s * dyw
    lateral = -s * dxw + c * dyw
    turn = wrap_angle(np.diff(true[:, 2]))
    distance = np.hypot(forward, lateral)
    sigma = np.sqrt(distance)
    forward_noise = rng.normal(0.0, 1.0, n - 1) * model.noise[0] * sigma
    lateral_noise = rng.normal(0.0, 1.0, n - 1) * model.noise[0] * sigma
    turn_noise = rng.normal(0.0, 1.0, n - 1) * model.noise[1] * sigma
    forward = forward * (1.0 + model.scale_error[0]) + forward_noise
    lateral = lateral + lateral_noise
    turn = turn * (1.0 + model.scale_error[1]) + turn_noise
    poses = np.zeros((n, 3))
    for k in range(n - 1):
        poses[k + 1] = compose(poses[k], (forward[k], lateral[k], turn[k]))
    return measured + model.lag, poses


def simulate_moving(scenario: MovingScenario, *, seed: int = 0) -> MovingRun:
    """Simulate the scenario's scans, odometry and ground truth.

    Parameters
    ----------
    scenario : MovingScenario
    seed : int
        Seeds the laser's noise and dropouts and the odometry's drift.

    Returns
    -------
    MovingRun
    """
    rng = np.random.default_rng([int(seed), 15])
    odom_rng = np.random.default_rng([int(seed), 16])
    lost_rng = np.random.default_rng([int(seed), 17])  # which scans lose a walker
    laser = scenario.laser
    segments = _segments(scenario.in_plane())
    angles = laser.angles()
    offsets = laser.beam_offsets()
    never = laser.never_returns(angles)
    n_people = len(scenario.people)
    scans, robot_poses, laser_poses, truths = [], [], [], []
    lost = np.zeros(n_people, dtype=bool)
    for k in range(scenario.n_scans):
        stamp = k * laser.scan_period
        times = stamp + offsets
        robot = _track_arrays(scenario.robot, times)
        sensor = compose(robot, laser.extrinsic)
        legs = (
            np.concatenate([p.legs(times) for p in scenario.people], axis=1)
            if n_people else np.zeros((len(times), 0, 2))
        )
        radius = scenario.people[0].leg_radius if n_people else 0.0
        # which walkers the laser loses in this scan (Person.lost_after_seen): a chain per person
        draw = lost_rng.random(n_people)
        for j, person in enumerate(scenario.people):
            far = int(math.hypot(*(person.positions(stamp) - sensor[0, :2])) > person.lost_from)
            chance = (person.lost_after_lost if lost[j] else person.lost_after_seen)[far]
            lost[j] = bool(person.speeds(stamp) > 0.0) and draw[j] < chance
        ranges, hit, cos_inc = cast_scene(
            sensor[:, :2], sensor[:, 2] + angles, segments, legs, radius, laser.range_max
        )
        # beams on a swinging leg: most return nothing (Person.swing_returns)
        leg_of_beam = np.where((hit < 0) & (hit >= -2 * n_people), -1 - hit, -1)
        leg_beams = np.flatnonzero(leg_of_beam >= 0)
        unseen = np.zeros(len(ranges), dtype=bool)
        if len(leg_beams):
            swinging = np.concatenate([p.swinging(times[leg_beams]) for p in scenario.people],
                                      axis=1)  # (B, 2P)
            swings = swinging[np.arange(len(leg_beams)), leg_of_beam[leg_beams]]
            keep = np.array([scenario.people[c // 2].swing_returns
                             for c in leg_of_beam[leg_beams]])
            unseen[leg_beams] = swings & (rng.random(len(leg_beams)) >= keep)
            unseen[leg_beams] |= lost[leg_of_beam[leg_beams] // 2]
        # the laser's failings, in the order a real one has them
        noisy = ranges + rng.normal(0.0, laser.range_noise, ranges.shape)
        p_drop = laser.dropout_at_max * np.clip(
            (ranges - laser.dropout_from) / max(laser.range_max - laser.dropout_from, 1e-9), 0, 1
        )
        p_drop = np.where(np.isfinite(ranges), p_drop, 1.0)
        grazing = cos_inc < math.cos(laser.grazing_from)
        p_drop = np.where(grazing, 1.0 - (1.0 - p_drop) * (1.0 - laser.grazing_dropout), p_drop)
        drop = rng.random(ranges.shape) < p_drop
        out = np.where(drop | never | unseen, np.inf, np.maximum(noisy, laser.range_min))
        out = np.where(np.isfinite(out) & (out >= laser.range_max), np.inf, out)
        p_nan = laser.nan_probability(out)
        if len(leg_beams):  # the legs of a walker lost in this scan: Person.lost_nan
            stopped = leg_beams[lost[leg_of_beam[leg_beams] // 2]]
            p_nan[stopped] = [scenario.people[c // 2].lost_nan for c in leg_of_beam[stopped]]
        out = np.where(~never & (rng.random(ranges.shape) < p_nan), np.nan, out)
        scans.append(Scan(out, angle_min=laser.angle_min, angle_increment=laser.angle_increment,
                          range_min=laser.range_min, range_max=laser.range_max, stamp=stamp,
                          frame_id="laser", time_increment=laser.time_increment))
        robot_poses.append(robot[0])
        laser_poses.append(sensor[0])
        # ground truth: which person each returned beam hit
        returned = np.isfinite(out)
        on_leg = returned & (hit < 0) & (hit >= -2 * n_people)
        person_of_beam = np.where(on_leg, (-1 - hit) // 2, -1)  # two legs per person
        beams = np.bincount(person_of_beam[person_of_beam >= 0], minlength=n_people)
        seen_at = np.full(n_people, stamp)
        for i in np.flatnonzero(beams):
            seen_at[i] = times[person_of_beam == i].mean()
        world = np.array([p.positions(t) for p, t in zip(scenario.people, seen_at)]).reshape(-1, 2)
        speed = np.array([float(p.speeds(t)) for p, t in zip(scenario.people, seen_at)])
        to_sensor = inverse(sensor[0])
        c, s = math.cos(to_sensor[2]), math.sin(to_sensor[2])
        local = np.column_stack((to_sensor[0] + c * world[:, 0] - s * world[:, 1],
                                 to_sensor[1] + s * world[:, 0] + c * world[:, 1]))
        truths.append(PeopleTruth(np.arange(n_people), world, local, speed,
                                  speed >= WALKING_SPEED, beams, lost.copy()))
    odom_stamps, odom_poses = _odometry(scenario, odom_rng)
    return MovingRun(scenario, tuple(scans), odom_stamps, odom_poses, np.array(robot_poses),
                     np.array(laser_poses), tuple(truths))
