"""Run evgrid on the simulated moving robot as on a recording, and score it against the truth.

The scans and odometry of a :class:`~evgrid.sim.moving.MovingRun` go through
:class:`evgrid.pipeline.Pipeline` exactly as ``evgrid run`` feeds a bag: each scan's pose is the
odometry interpolated at the scan's stamp (:func:`evgrid.transforms.interpolate_poses`, the
tolerance ``evgrid run`` uses) composed with the laser's extrinsic, in the odometry's frame; the
pipeline casts the raw scan into its rolling window, keeps its hit/miss memory and runs the
detector. Nothing is handed over from the simulator but the scans and the odometry (the ``truth``
poses, a configuration of their own, replace the odometry by the true laser poses).

**Configurations.** A row of the evaluation is a :class:`MovingConfig`: a method of
:mod:`evgrid.baselines` read on the pipeline's own sensor grids,
:class:`~evgrid.pipeline.PipelineParams` overrides (laser-model options, sensor grids), the pose
source (odometry as recorded, odometry read ``odometry_delay`` seconds later to undo its lag, or
the true poses), and whether the confirmed tracks of :class:`evgrid.tracks.Tracker` are scored
instead of the objects. :data:`CONFIGS` lists them; adding one is one line.

**Scores** (:class:`MovingScore`), on every step:

- people: :func:`evgrid.scoring.score_detections` with the recently occupied objects' centroids (or
  the tracks' positions) as detections and the people that at least ``min_beams`` beams hit as
  annotations, both in the laser frame at the scan's stamp (a detection through the pose the
  pipeline used, a person through the true pose, as a recording's annotations are); walking is
  >= 0.3 m/s;
- static structure: the recently occupied objects with a cell within one cell of a wall or piece of
  furniture at its true place (the cell taken into the laser frame with the pose the pipeline
  used, then into the world with the true pose), per step, and the same for recently free
  objects; for tracks, those within :data:`TRACK_ON_STATIC` of the structure.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, cast

import numpy as np
from scipy import ndimage

from evgrid._params import check_choices
from evgrid.baselines import METHODS, MethodRunner
from evgrid.errors import ParameterError
from evgrid.pipeline import Pipeline, PipelineParams
from evgrid.registration import ScanMatchParams
from evgrid.scoring import DetectionScore, score_detections
from evgrid.sim.moving import MovingRun
from evgrid.streams import (
    Odometry,
    OdometryPoses,
    SensorSpec,
    StreamParams,
    place_scans,
    scan_match,
    window_size,
)
from evgrid.tracks import Tracker, TrackerParams
from evgrid.transforms import compose, inverse, transform_points

__all__ = [
    "CONFIGS",
    "TRACKS_BEFORE",
    "MovingConfig",
    "MovingScore",
    "config",
    "format_table",
    "run_config",
    "run_configs",
    "scan_poses",
    "score_tracks",
]

PoseSource = Literal["odometry", "scan matching", "laser odometry", "truth"]
#: A track this near (metres) to a wall or piece of furniture, at its true place, is on it.
TRACK_ON_STATIC = 0.15
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True)
class MovingConfig:
    """One way of running evgrid on the moving robot.

    Attributes
    ----------
    name : str
    summary : str
        One line for the tables.
    method : str
        A method of :data:`evgrid.baselines.METHODS`, read on the pipeline's sensor grids
        (``conflict_pair``: the pipeline's own detector).
    pipeline : mapping of str to object
        :class:`~evgrid.pipeline.PipelineParams` fields to override.
    poses : {"odometry", "scan matching", "laser odometry", "truth"}
        Where the scans' poses come from (:func:`scan_poses`).
    odometry_delay : float
        Read the odometry this many seconds after each scan's stamp (its lag, undone).
    tracking : bool
        Score the confirmed tracks of :class:`evgrid.tracks.Tracker` (run on the method's state
        and recently occupied cells) instead of the objects.
    tracker : mapping of str to object
        :class:`~evgrid.tracks.TrackerParams` fields to override.
    scan_matching : mapping of str to object
        :class:`~evgrid.registration.ScanMatchParams` fields to override.
    """

    name: str
    summary: str
    method: str = "conflict_pair"
    pipeline: Mapping[str, Any] = field(default_factory=dict)
    poses: PoseSource = "odometry"
    odometry_delay: float = 0.0
    tracking: bool = False
    tracker: Mapping[str, Any] = field(default_factory=dict)
    scan_matching: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ParameterError(
                f"config {self.name!r}: method must be one of {', '.join(METHODS)}, "
                f"got {self.method!r}"
            )
        check_choices(self)
        known = {f.name for f in dataclasses.fields(PipelineParams)} - {"sensors", "fixed_frame"}
        unknown = sorted(set(self.pipeline) - known)
        if unknown:
            raise ParameterError(
                f"config {self.name!r}: {', '.join(unknown)} not PipelineParams fields "
                f"({', '.join(sorted(known))})"
            )
        for record, overrides in ((TrackerParams, self.tracker),
                                  (ScanMatchParams, self.scan_matching)):
            unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(record)})
            if unknown:
                raise ParameterError(
                    f"config {self.name!r}: {', '.join(unknown)} not {record.__name__} fields"
                )


#: The paper's inverse sensor model, none of the laser model's options
#: (:class:`~evgrid.pipeline.PipelineParams`' defaults turn them on).
PLAIN = {"no_return_range": math.inf, "silent_turn": None, "dropout_gap": 0, "hit_margin": 0.0,
         "grazing_angle": 90.0, "deskew": False}


#: The tracker's settings before 2026-12 (every blob near structure dropped whole, confirmed
#: tracks' too; 0.3 m to confirm; coasting reported through 3 misses), which the README's first
#: tracks rows (since replaced) measured. Its row: "defaults, tracks as before" in
#: docs/MOVING_SIM.md's one-lap table, "defaults, tracks, drop whole" in docs/EVALUATION.md.
TRACKS_BEFORE = {"track_touching": "drop", "track_confirmed_touching": "drop",
                 "track_min_displacement": 0.3, "track_report_missed": 3}

#: The tracker's settings before a confirmed track's blob was cut at the margin
#: (``track_confirmed_touching="cut_moving"``): every blob near structure dropped whole.
TRACKS_CONFIRMED_DROP = {"track_confirmed_touching": "drop"}


def _plain(**changes) -> dict:
    return {**PLAIN, **changes}


#: The evaluated configurations: the plain paper method first, then the laser model's defaults
#: on the odometry as given (``evgrid run --no-scan-matching``); ``evgrid run --odom`` refines
#: the odometry by scan matching by default, which the ``defaults + scan matching`` rows are.
CONFIGS: tuple[MovingConfig, ...] = (
    MovingConfig("paper, plain", "the paper's method, raw scans and odometry, no laser model",
                 pipeline=PLAIN),
    MovingConfig("defaults", "the laser model's defaults (no-return 8 m, silent turn 45 deg, "
                 "dropout gap 5 beams, hit margin 0.075 m, grazing 75 deg, deskew) on the "
                 "odometry as given (evgrid run --no-scan-matching)"),
    MovingConfig("empty_set_only", "defaults, Moras-style m(empty) alone",
                 method="empty_set_only"),
    MovingConfig("two_conditions", "defaults, Section IV-D's two conditions",
                 method="two_conditions"),
    MovingConfig("liu", "defaults, step 3 read as Liu (2006)", method="liu"),
    MovingConfig("derived_thresholds", "defaults, derived thresholds",
                 method="derived_thresholds"),
    MovingConfig("plain + deskew", "plain, each beam cast from its own pose",
                 pipeline=_plain(deskew=True)),
    MovingConfig("plain + hit margin", "plain, nothing freed within 0.075 m of a return",
                 pipeline=_plain(hit_margin=0.075)),
    MovingConfig("plain + grazing", "plain, grazing returns (> 75 deg) free less",
                 pipeline=_plain(grazing_angle=75.0)),
    MovingConfig("plain + no-return 8 m", "plain, beams without a return clear 8 m",
                 pipeline=_plain(no_return_range=8.0)),
    MovingConfig("plain + no-return 3 m", "plain, beams without a return clear 3 m",
                 pipeline=_plain(no_return_range=3.0)),
    MovingConfig("plain + no-return ignored", "plain, beams without a return clear nothing",
                 pipeline=_plain(no_return="ignore")),
    MovingConfig("plain + silent turn", "plain, beams silent while the laser turned 45 deg "
                 "clear nothing", pipeline=_plain(silent_turn=45.0)),
    MovingConfig("plain + dropout gap", "plain, dropouts of up to 5 beams clear only to "
                 "their neighbours' returns", pipeline=_plain(dropout_gap=5)),
    MovingConfig("defaults, no silent turn", "defaults without silent_turn",
                 pipeline={"silent_turn": None}),
    MovingConfig("defaults, no dropout gap", "defaults without dropout_gap",
                 pipeline={"dropout_gap": 0}),
    MovingConfig("defaults, silent window", "defaults, beams silent for 10 scans clear nothing "
                 "(silent_window 10), instead of silent_turn",
                 pipeline={"silent_window": 10, "silent_turn": None}),
    MovingConfig("defaults, no deskew", "defaults, every beam cast from the scan's first pose",
                 pipeline={"deskew": False}),
    MovingConfig("defaults + lag undone", "defaults, odometry read 0.15 s later (--time-offset)",
                 odometry_delay=0.15),
    MovingConfig("defaults + scan matching", "defaults, odometry refined by scan matching "
                 "(evgrid run --odom's default)", poses="scan matching"),
    MovingConfig("defaults, laser odometry", "defaults, scan matching and no odometry",
                 poses="laser odometry"),
    MovingConfig("defaults, true poses", "defaults, the true laser poses instead of odometry",
                 poses="truth"),
    MovingConfig("defaults, tracks", "defaults, confirmed tracks of evgrid.tracks",
                 tracking=True),
    MovingConfig("defaults + scan matching, tracks", "defaults, odometry refined by scan "
                 "matching (evgrid run --odom's default), tracks", poses="scan matching",
                 tracking=True),
    MovingConfig("defaults, tracks, confirmed drop", "defaults, tracks, a confirmed track's "
                 "blob near structure dropped whole as any (the defaults before the confirmed "
                 "cut)", tracking=True, tracker=TRACKS_CONFIRMED_DROP),
    MovingConfig("defaults + scan matching, tracks, confirmed drop", "defaults, --scan-matching, "
                 "tracks, confirmed drop", poses="scan matching", tracking=True,
                 tracker=TRACKS_CONFIRMED_DROP),
    MovingConfig("defaults, tracks, drop whole", "defaults, tracks as before 2026-12: blobs "
                 "near structure dropped whole, 0.3 m to confirm, reported through 3 misses",
                 tracking=True, tracker=TRACKS_BEFORE),
    MovingConfig("defaults, tracks, cut and keep", "defaults, tracks, blobs near structure cut "
                 "at the margin and kept when what is left entered free space", tracking=True,
                 tracker={"track_touching": "cut_moving"}),
    MovingConfig("defaults + scan matching, tracks, cut and keep", "defaults, --scan-matching, "
                 "tracks, cut and keep", poses="scan matching", tracking=True,
                 tracker={"track_touching": "cut_moving"}),
    MovingConfig("defaults, tracks, fresh 4", "defaults, tracks, cells entered from free space "
                 "kept out of the structure memory for 4 steps", tracking=True,
                 tracker={"track_fresh_steps": 4}),
    MovingConfig("defaults, tracks, backfill 2", "defaults, tracks, offline: 2 measured steps "
                 "before each confirmation written too", tracking=True,
                 tracker={"track_backfill_steps": 2}),
    MovingConfig("defaults + scan matching, tracks, backfill 2", "defaults, --scan-matching, "
                 "tracks, offline backfill of 2 steps", poses="scan matching", tracking=True,
                 tracker={"track_backfill_steps": 2}),
)


def config(name: str) -> MovingConfig:
    """The configuration of :data:`CONFIGS` called ``name``."""
    for c in CONFIGS:
        if c.name == name:
            return c
    raise ParameterError(f"unknown configuration {name!r}; choose from "
                         + ", ".join(c.name for c in CONFIGS))


@dataclass(frozen=True)
class MovingScore:
    """The scores of one configuration on one run.

    Attributes
    ----------
    config : str
    people : DetectionScore
        Walking people found, detections true / near standing people / false.
    steps : int
    objects_per_step : float
        Recently occupied objects per step.
    static_per_step : float
        Recently occupied objects touching the static structure, per step.
    static_free_per_step : float
        Recently free objects touching the static structure, per step.
    seconds : float
        Wall time of the pipeline and the scoring (not of the simulation); configurations that
        share a pass share its time equally.
    """

    config: str
    people: DetectionScore
    steps: int
    objects_per_step: float
    static_per_step: float
    static_free_per_step: float
    seconds: float

    def as_dict(self) -> dict:
        return {
            "config": self.config,
            "people": self.people.as_dict(),
            "steps": self.steps,
            "objects_per_step": self.objects_per_step,
            "static_per_step": self.static_per_step,
            "static_free_per_step": self.static_free_per_step,
            "seconds": self.seconds,
        }


def _odometry_source(run: MovingRun) -> tuple[OdometryPoses, SensorSpec]:
    """The simulated odometry as ``evgrid run --odom /odom`` makes it a pose source."""
    odometry = Odometry("/odom", run.odometry_stamps, run.odometry_poses, "odom", "base_link")
    return OdometryPoses(odometry, tolerance=StreamParams().pose_tolerance), SensorSpec(
        "/scan", frame="laser", extrinsic=run.extrinsic)


def scan_poses(run: MovingRun, cfg: MovingConfig) -> tuple[np.ndarray, np.ndarray]:
    """Each scan's laser pose in the fixed frame at its first and at its last beam.

    ``odometry`` and ``scan matching``: the poses :func:`evgrid.streams.place_scans` gives
    ``evgrid run --odom`` (:class:`evgrid.streams.OdometryPoses`: the odometry interpolated at
    the stamp plus ``odometry_delay``, the time offset, composed with the extrinsic, in
    ``odom``); scan matching then corrects them as ``--scan-matching`` does
    (:func:`evgrid.streams.scan_match`, the odometry as the prior). ``laser odometry``: scan
    matching from a static robot's poses (``--scan-matching`` without odometry or tf).
    ``truth``: the true laser poses, in the world. A scan with no pose gets NaN (``evgrid run``
    skips it).

    Returns
    -------
    start, end : (K, 3) ndarray
        At ``Scan.stamp`` and at ``Scan.end_stamp`` (the pipeline deskews between the two).
    """
    if cfg.poses == "truth":
        return run.laser_poses.copy(), run.laser_end_poses
    source, spec = _odometry_source(run)
    placement = place_scans(source, [spec], ["laser"], [[s.stamp for s in run.scans]],
                            offsets=[cfg.odometry_delay],
                            end_stamps=[[s.end_stamp for s in run.scans]])
    # end_stamps given: place_scans returns the end poses too
    starts, ends = placement.poses[0], cast("list[np.ndarray]", placement.end_poses)[0]
    if cfg.poses == "odometry":
        return starts, ends
    # scan matching as evgrid run --scan-matching does it (evgrid.streams.scan_match); laser
    # odometry: the static pose source's poses (the extrinsic) and the scans alone
    laser_odometry = cfg.poses == "laser odometry"
    if laser_odometry:
        starts = np.tile(np.asarray(run.extrinsic, dtype=np.float64), (len(run.scans), 1))
        ends = starts.copy()
    valid = np.flatnonzero(np.isfinite(starts).all(axis=1))
    poses, end_poses, _ = scan_match(
        [run.scans], [starts], valid[:, None], laser_odometry=laser_odometry, end_poses=[ends],
        max_range=cfg.pipeline.get("max_range"), params=ScanMatchParams(**dict(cfg.scan_matching)),
    )
    return poses[0], cast("list[np.ndarray]", end_poses)[0]  # end_poses given: returned


def _components(mask: np.ndarray, min_cells: int) -> list[np.ndarray]:
    """Cells (rows, cols) of each 8-connected component of at least ``min_cells`` cells: the
    objects :func:`evgrid.objects.find_objects` reports, with their cells."""
    labels, count = ndimage.label(mask, structure=_EIGHT)
    out = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        rows, cols = np.nonzero(labels[sl] == k)
        if rows.size >= min_cells:
            out.append(np.column_stack((rows + sl[0].start, cols + sl[1].start)))
    return out


def _centroids(components, geometry) -> np.ndarray:
    """(n, 2) centroids of the components' cell centres in the grid's frame (find_objects's)."""
    means = np.array([c.mean(axis=0) for c in components]).reshape(-1, 2)
    x, y = geometry.cell_to_world(means[:, 0], means[:, 1])
    return np.column_stack((x, y)).reshape(-1, 2)


def _on_static(run: MovingRun, components, geometry, to_world: np.ndarray) -> int:
    """How many components have a cell within one cell of the static structure (true world)."""
    if not components:
        return 0
    cells = np.concatenate(components)
    owner = np.repeat(np.arange(len(components)), [len(c) for c in components])
    x, y = geometry.cell_to_world(cells[:, 0], cells[:, 1])
    world = transform_points(to_world, np.column_stack((x, y)))
    near = run.static_distance(world) <= 1.5 * geometry.resolution
    return int(np.unique(owner[near]).size)


class _Tally:
    """One configuration's counts while a run goes."""

    def __init__(self, min_beams: int) -> None:
        self.min_beams = min_beams
        self.detections: list[np.ndarray] = []
        self.people: list[np.ndarray] = []
        self.walking: list[np.ndarray] = []
        self.objects = self.static = self.steps = 0
        self._placed: list[tuple[int, np.ndarray]] = []  # per scored step: scan index, pose
        self.static_free: float = 0  # NaN where it is not measured

    def add(self, run: MovingRun, k: int, ro, rf, geometry, pose, min_cells: int) -> None:
        objects = _components(ro, min_cells)
        to_sensor = inverse(pose)
        self.detections.append(transform_points(to_sensor, _centroids(objects, geometry)))
        truth = run.people[k]
        seen = truth.visible(self.min_beams)
        self.people.append(truth.sensor[seen])
        self.walking.append(truth.walking[seen])
        to_world = compose(run.laser_poses[k], to_sensor)
        self.objects += len(objects)
        self.static += _on_static(run, objects, geometry, to_world)
        self.static_free += _on_static(run, _components(rf, min_cells), geometry, to_world)
        self.steps += 1

    def add_tracks(self, run: MovingRun, k: int, tracks, pose, backfill=()) -> None:
        """A step's confirmed tracks as detections (positions in the fixed frame), and the
        ``(steps back, stamp, Track)`` of :attr:`evgrid.tracks.Tracker.backfill` as detections
        of those earlier steps."""
        truth = run.people[k]
        seen = truth.visible(self.min_beams)
        self.people.append(truth.sensor[seen])
        self.walking.append(truth.walking[seen])
        self.detections.append(np.zeros((0, 2)))
        self._placed.append((k, pose))
        self.steps += 1
        self.static_free = math.nan
        for back, record in [(0, t) for t in tracks] + [(b, t) for b, _, t in backfill]:
            index = len(self.detections) - 1 - back
            scan, at = self._placed[index]
            point = transform_points(inverse(at), [[record.x, record.y]])
            self.detections[index] = np.vstack((self.detections[index], point))
            world = transform_points(run.laser_poses[scan], point)
            self.objects += 1
            self.static += int((run.static_distance(world) <= TRACK_ON_STATIC).sum())

    def score(self, name: str, seconds: float) -> MovingScore:
        per = 1.0 / max(self.steps, 1)
        return MovingScore(name, score_detections(self.detections, self.people, self.walking),
                           self.steps, self.objects * per, self.static * per,
                           self.static_free * per, seconds)


def run_configs(
    run: MovingRun,
    configs: Sequence[MovingConfig] = CONFIGS,
    *,
    resolution: float = 0.05,
    min_beams: int = 3,
    on_step: Callable | None = None,
) -> list[MovingScore]:
    """Run configurations over a simulated run and score them, in the order given.

    Configurations that differ only in their method share one pipeline pass: the other methods
    run (:class:`evgrid.baselines.MethodRunner`) on that pass's sensor grids, their detectors
    shifted with its window.

    Parameters
    ----------
    run : MovingRun
    configs : sequence of MovingConfig
    resolution : float
        Metres per cell (``evgrid run``'s default).
    min_beams : int
        Beams that must hit a person for the person to be annotated.
    on_step : callable, optional
        Called with ``(config name, scan index, StepOutput, recently occupied mask, pose used)``
        after each step of each configuration (pictures).

    Returns
    -------
    list of MovingScore
    """
    groups: dict[tuple, list[MovingConfig]] = {}
    for c in configs:
        key = (tuple(sorted(dict(c.pipeline).items())), c.poses, c.odometry_delay,
               tuple(sorted(dict(c.scan_matching).items())))
        groups.setdefault(key, []).append(c)
    scores: dict[str, MovingScore] = {}
    for members in groups.values():
        start = time.perf_counter()
        first = members[0]
        params = PipelineParams(
            (SensorSpec("/scan", frame="laser", extrinsic=run.extrinsic),),
            resolution=resolution,
            size=window_size(run.scenario.laser.range_max, first.pipeline.get("max_range")),
            fixed_frame="world" if first.poses == "truth" else "odom", **dict(first.pipeline),
        )
        pipe = Pipeline(params)
        others = [c.method for c in members if c.method != "conflict_pair"]
        runner = MethodRunner(others, params=params.detector) if others else None
        tallies = {c.name: _Tally(min_beams) for c in members}
        # the pipeline tracks its own detections; another method's, or other tracker settings,
        # get a tracker of their own
        trackers = {c.name: Tracker(TrackerParams(**dict(c.tracker))) for c in members
                    if c.tracking and (c.method != "conflict_pair" or c.tracker)}
        poses, end_poses = scan_poses(run, first)
        previous = None
        for k, scan in enumerate(run.scans):
            pose, end_pose = poses[k], end_poses[k]
            if not (np.isfinite(pose).all() and np.isfinite(end_pose).all()):
                continue  # no odometry at this stamp: evgrid run skips the scan too
            out = pipe.step(scan.stamp, [scan], [pose], scan_end_poses=[end_pose])
            geometry = out.geometry
            detections = {}
            if runner is not None:
                if previous is not None and previous != geometry:
                    drow = round((geometry.origin[1] - previous.origin[1]) / geometry.resolution)
                    dcol = round((geometry.origin[0] - previous.origin[0]) / geometry.resolution)
                    shared = {id(d): d for d in (runner.detector(m) for m in others)}
                    for detector in shared.values():
                        detector.shift(int(drow), int(dcol))
                detections = runner.step(list(out.sensor_grids))
            previous = geometry
            for c in members:
                if c.method == "conflict_pair":
                    state, ro, rf = out.state, out.recently_occupied, out.recently_free
                else:
                    d = detections[c.method]
                    state, ro, rf = d.state, d.recently_occupied, d.recently_free
                if c.tracking and c.method == "conflict_pair" and not c.tracker:
                    # the pipeline's own tracker, as evgrid run's
                    tallies[c.name].add_tracks(run, k, out.tracks, pose, out.backfill)
                elif c.tracking:
                    tracks = trackers[c.name].update(scan.stamp, geometry, state, ro,
                                                     sensor_pose=pose, hit=out.hit)
                    tallies[c.name].add_tracks(run, k, tracks, pose, trackers[c.name].backfill)
                else:
                    tallies[c.name].add(run, k, ro, rf, geometry, pose, params.min_object_cells)
                if on_step is not None:
                    on_step(c.name, k, out, ro, pose)
        seconds = (time.perf_counter() - start) / len(members)
        for c in members:
            scores[c.name] = tallies[c.name].score(c.name, seconds)
    return [scores[c.name] for c in configs]


def score_tracks(run: MovingRun, steps, *, name: str = "tracks",
                 min_beams: int = 3) -> MovingScore:
    """Score confirmed tracks given step by step, as :func:`run_configs` scores a tracking
    configuration (a tracker replayed over a pass's recorded steps, ``docs/replay_tracks.py``).

    Parameters
    ----------
    run : MovingRun
    steps : iterable of (int, list of Track, (x, y, yaw), list)
        Per step: the scan index, the confirmed tracks, the laser pose the pipeline used, and
        :attr:`evgrid.tracks.Tracker.backfill` (``(steps back, stamp, Track)``).
    name : str, keyword-only
    min_beams : int, keyword-only
        Beams that must hit a person for the person to be annotated.

    Returns
    -------
    MovingScore
        ``seconds`` is 0 (nothing was timed).
    """
    tally = _Tally(min_beams)
    for k, tracks, pose, backfill in steps:
        tally.add_tracks(run, k, tracks, pose, backfill)
    return tally.score(name, 0.0)


def run_config(run: MovingRun, cfg: MovingConfig, **kwargs) -> MovingScore:
    """:func:`run_configs` of one configuration."""
    return run_configs(run, [cfg], **kwargs)[0]


def _rate(value: float) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.2f}"


def format_table(scores: Sequence[MovingScore], configs: Sequence[MovingConfig] = CONFIGS) -> str:
    """A Markdown table of the scores, one row per configuration."""
    summaries = {c.name: c.summary for c in configs}
    lines = [
        "| configuration | walking people found (recall) | precision | false per scan "
        "| near standing | objects (tracks) per step | on static structure per step "
        "(recently occupied / free) |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in scores:
        p = s.people
        name = s.config + (f" ({summaries[s.config]})" if s.config in summaries else "")
        lines.append(
            f"| {name} | {p.found} / {p.walking} ({_rate(p.recall)}) | {_rate(p.precision)} | "
            f"{_rate(p.false_per_scan)} | {p.near_standing} | {s.objects_per_step:.2f} | "
            f"{s.static_per_step:.2f} / {_rate(s.static_free_per_step)} |"
        )
    return "\n".join(lines)
