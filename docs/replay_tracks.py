"""Replay the tracker over recorded pipeline steps: ``python docs/replay_tracks.py``.

::

    python docs/replay_tracks.py [--cache DIR] [--sources bag,bag-sm,sim,sim-sm,carmen,...]
                                 [--set track_X=V ...] [--try "track_X=V,track_Y=W" ...]
                                 [--check RUN_DIR] [--tracks-out CSV] [--misses] [--ends]
                                 [--trace]

:class:`evgrid.tracks.Tracker` is the last stage of a pipeline step and nothing before it reads
what it did, so its inputs can be recorded once and the tracker alone replayed with other
:class:`~evgrid.tracks.TrackerParams`. Per source, the pipeline runs once and each step's
tracker inputs go into ``DIR/SOURCE-KEY.npz`` (default ``DIR``: ``/tmp/evgrid-replay``; it is
never the repository): the stamp, the window (geometry), the decided state, the recently
occupied cells, the raw-return (hit) mask and the first sensor's pose. ``KEY`` hashes the
source's arguments (paths relative to the checkout, so worktrees share the cache) and the code
of every evgrid source file but ``tracks.py`` (docstrings and comments left out): a change to
the pipeline's code records anew, a change to the tracker or a docstring does not. The sources:

- ``bag``, ``bag-sm``: the moving wheelchair recording
  (``../shared/data/leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag``) through
  ``evgrid run``'s own reading and pipeline (``--sensor /scan --odom /odom --no-scan-matching``:
  the odometry as given, and with ``--scan-matching``, which ``evgrid run`` does by default with
  odometry), scored as ``docs/score_moving.py`` scores ``tracks.csv`` (its functions),
  over the full field and in the annotated sector (-50..25 degrees);
- ``sim``, ``sim-sm``: the simulated moving lap (``simulate_moving(moving_scenario(seed=0),
  seed=0)``), :mod:`evgrid.sim.moving_eval`'s ``defaults, tracks`` and ``defaults + scan
  matching, tracks`` configurations, scored by its :func:`~evgrid.sim.moving_eval.score_tracks`;
- ``carmen``, ``carmen-odom``: the CARMEN Intel log with its corrected poses and with
  ``--odom ODOM``, each as given (``--no-scan-matching``), where nearly every track is false:
  confirmed-track rows per scan (run.json's ``tracks.rows`` over its ``steps``);
  ``carmen-sm``, ``carmen-odom-sm``: the same with ``evgrid run``'s defaults, which match the
  scans (scan matching is on by default with a pose source).

The rows of ``tracks.csv`` are made as ``evgrid run`` makes them
(:func:`evgrid.cli.run.track_csv_row`, backfill included); ``--check RUN_DIR`` compares the
replayed rows of the first source, byte for byte, with ``RUN_DIR/tracks.csv`` of an
``evgrid run`` with the same options (``tests/test_replay_tracks.py`` does so on the bag's first
steps). The first row of the table is always the tracker's defaults; ``--set`` makes one more
configuration, each ``--try`` another. ``--misses`` also prints, per configuration and source,
what lay near each confirmed track's prediction on the steps it found no blob
(:func:`miss_causes`); ``--ends`` how the tracks ended, confirmed and tentative apart
(:func:`end_causes`: missed too long, stopped, not confirmed in time); ``--trace`` why each
walking sighting that no reported track finds is missed, on the bag (its walking annotations)
and in the simulation (the truth's walking people), by the live tracks, tentative or confirmed,
near it (:func:`trace_misses`), with one line per missed sighting of the bag, and how many had
a tentative track near whose blob was dropped beside long-occupied cells (its stance cells
become structure after 3 scans) and whether the confirmed cut would have kept that track a
piece; and, for the sightings with one tentative track near (a stance, or a tentative track
that moves), which confirmation conditions that track failed at that step, which of them, met
alone, would have confirmed it, and how many met the moving conditions (speed, vacated)
(:func:`confirmation_counts`, read from :meth:`evgrid.tracks.Tracker.confirmation`, the test
the tracker confirms by). Writes only into
the cache folder (and ``--tracks-out``).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import math
import os
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from score_moving import BAG, read_annotations, score_found  # noqa: E402

from evgrid.grid import GridGeometry  # noqa: E402
from evgrid.tracks import Tracker, TrackerParams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CARMEN = ROOT / ".." / "shared" / "data" / "carmen" / "intel-corrected.log.gz"
SECTOR = (-50.0, 25.0)
#: ``evgrid run`` arguments of the recorded sources (``sim`` is the simulation).
SOURCES: dict[str, list[str]] = {
    "bag": [str(BAG), "--sensor", "/scan", "--odom", "/odom", "--no-scan-matching"],
    "bag-sm": [str(BAG), "--sensor", "/scan", "--odom", "/odom", "--scan-matching"],
    "sim": [],
    "sim-sm": [],
    "carmen": [str(CARMEN), "--no-scan-matching"],
    "carmen-odom": [str(CARMEN), "--odom", "ODOM", "--no-scan-matching"],
    "carmen-sm": [str(CARMEN)],
    "carmen-odom-sm": [str(CARMEN), "--odom", "ODOM"],
}


#: The :mod:`evgrid.sim.moving_eval` configuration of each simulated source.
SIM_CONFIGS = {"sim": "defaults, tracks", "sim-sm": "defaults + scan matching, tracks"}


@dataclasses.dataclass
class Recorded:
    """One source's tracker inputs, step by step (what :meth:`Tracker.update` takes)."""

    stamps: np.ndarray  # (N,)
    steps: np.ndarray  # (N,) the pipeline's step numbers
    origins: np.ndarray  # (N, 2)
    resolution: float
    frame_id: str
    states: np.ndarray  # (N, H, W) int8
    dynamic: np.ndarray  # (N, H, W) bool
    hit: np.ndarray | None  # (N, H, W) bool
    poses: np.ndarray  # (N, 3) the first sensor's pose (the tracker's and tracks.csv's)
    scans: np.ndarray  # (N,) the simulation's scan index (-1 for recordings)

    def geometry(self, i: int) -> GridGeometry:
        return GridGeometry(self.resolution, tuple(self.states.shape[1:]),
                            (float(self.origins[i, 0]), float(self.origins[i, 1])),
                            self.frame_id)


def _code(text: str) -> str:
    """A module's code without its docstrings or comments (:func:`ast.dump`, no positions)."""
    tree = ast.parse(text)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                body[0] = ast.Pass()
    return ast.dump(tree)


def _key(name: str, argv: list[str]) -> str:
    """The cache key of a source: its arguments, paths relative to the checkout (every worktree
    shares a recording), and the code of every evgrid module but ``tracks.py`` (a docstring or
    a comment does not record anew)."""
    root = str(ROOT)
    digest = hashlib.sha256("\0".join([name, *(a.replace(root, "<root>") for a in argv)]).encode())
    for path in sorted((ROOT / "src" / "evgrid").rglob("*.py")):
        if path.name != "tracks.py":
            digest.update(path.relative_to(ROOT).as_posix().encode())
            digest.update(_code(path.read_text(encoding="utf-8")).encode())
    return digest.hexdigest()[:12]


def _collect(outputs) -> Recorded:
    stamps, steps, origins, states, dynamic, hits, poses, scans = ([] for _ in range(8))
    geometry = None
    for out, pose, scan in outputs:
        geometry = out.geometry
        stamps.append(out.stamp)
        steps.append(out.step)
        origins.append(geometry.origin)
        states.append(np.asarray(out.state, np.int8))
        dynamic.append(np.asarray(out.recently_occupied, bool))
        hits.append(out.hit)
        poses.append(pose)
        scans.append(scan)
    assert geometry is not None, "no step"
    hit = None if any(h is None for h in hits) else np.stack(hits)
    return Recorded(np.asarray(stamps, np.float64), np.asarray(steps, np.int64),
                    np.asarray(origins, np.float64), float(geometry.resolution),
                    geometry.frame_id, np.stack(states), np.stack(dynamic), hit,
                    np.asarray(poses, np.float64), np.asarray(scans, np.int64))


def record_run(argv: list[str]) -> Recorded:
    """The tracker inputs of ``evgrid run ARGV``, through its own reading and pipeline."""
    from evgrid.cli import build_parser
    from evgrid.cli.run import _prepare, _steps

    args = build_parser().parse_args(["run", *argv])
    prepared = _prepare(args)
    return _collect((item.output, item.clock_pose, -1) for item in _steps(prepared))


def record_sim(name: str = "defaults, tracks"):
    """The tracker inputs of a pass of the simulated lap (:data:`SIM_CONFIGS`), and the run."""
    from evgrid.sim import moving_scenario, simulate_moving
    from evgrid.sim.moving_eval import config, run_configs

    run = simulate_moving(moving_scenario(seed=0), seed=0)
    seen = []
    run_configs(run, [config(name)],
                on_step=lambda name, k, out, ro, pose: seen.append((out, pose, k)))
    return _collect(seen), run


def _save(path: Path, rec: Recorded, run=None) -> None:
    """Atomically: a temporary file in the cache folder, then renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f.name: getattr(rec, f.name) for f in dataclasses.fields(Recorded)
              if getattr(rec, f.name) is not None}
    arrays["dynamic"] = np.packbits(rec.dynamic, axis=-1)
    if rec.hit is not None:
        arrays["hit"] = np.packbits(rec.hit, axis=-1)
    arrays["run"] = np.frombuffer(pickle.dumps(run), np.uint8)
    handle, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.part")
    os.close(handle)
    try:
        with open(tmp, "wb") as out:
            np.savez_compressed(out, **arrays)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _load(path: Path):
    with np.load(path) as data:
        width = data["states"].shape[-1]
        unpack = lambda a: np.unpackbits(a, axis=-1, count=width).astype(bool)  # noqa: E731
        rec = Recorded(data["stamps"], data["steps"], data["origins"],
                       float(data["resolution"]), str(data["frame_id"]), data["states"],
                       unpack(data["dynamic"]), unpack(data["hit"]) if "hit" in data else None,
                       data["poses"], data["scans"])
        run = pickle.loads(data["run"].tobytes())
    return rec, run


def recorded(name: str, cache: Path, *, argv: list[str] | None = None):
    """``(Recorded, MovingRun or None)`` of a source, from the cache or recorded into it."""
    argv = SOURCES[name] if argv is None else argv
    path = Path(cache) / f"{name}-{_key(name, argv)}.npz"
    if not path.is_file():
        start = time.perf_counter()
        rec, run = (record_sim(SIM_CONFIGS[name]) if name in SIM_CONFIGS
                    else (record_run(argv), None))
        _save(path, rec, run)
        print(f"recorded {name}: {len(rec.stamps)} steps in {time.perf_counter() - start:.0f} s "
              f"-> {path}", file=sys.stderr)
    return _load(path)


def replay(rec: Recorded, params: TrackerParams) -> list[tuple[int, list, list]]:
    """Per step ``(index, confirmed tracks, backfill)`` of a fresh :class:`Tracker`."""
    tracker = Tracker(params)
    out = []
    for i in range(len(rec.stamps)):
        tracks = tracker.update(float(rec.stamps[i]), rec.geometry(i), rec.states[i],
                                rec.dynamic[i], sensor_pose=rec.poses[i],
                                hit=None if rec.hit is None else rec.hit[i])
        out.append((i, tracks, list(tracker.backfill)))
    return out


#: What lay near a confirmed track's prediction on a step it found no blob (``--misses``).
MISS_CAUSES = ("a blob within 1 m", "occupied cells, no blob, long-occupied cells near",
               "occupied cells, no blob", "nothing occupied")


def miss_causes(rec: Recorded, params: TrackerParams) -> dict[str, int]:
    """Per step and confirmed track that found no blob (still live, ``missed`` >= 1): what lay
    near its prediction. A blob within 1 m (the association did not pair it; re-acquisition may
    take it); occupied cells within 0.4 m but no blob within 1 m, with long-occupied cells
    (:attr:`Tracker.long_occupied`, after the step) within 0.6 m: the blob was dropped as
    structure; ... without them (dropped as too large); no occupied cell within 0.4 m."""
    tracker = Tracker(params)
    counts = dict.fromkeys(MISS_CAUSES, 0)
    for i in range(len(rec.stamps)):
        geometry = rec.geometry(i)
        tracker.update(float(rec.stamps[i]), geometry, rec.states[i], rec.dynamic[i],
                       sensor_pose=rec.poses[i], hit=None if rec.hit is None else rec.hit[i])
        lost = [t for t in tracker.tracks if t.confirmed and t.missed >= 1]
        if not lost:
            continue
        xs, ys = geometry.cell_centers()
        for t in lost:
            occupied, long_occupied = _cells_near(xs, ys, rec.states[i], tracker, t)
            if any(np.hypot(m.x - t.x, m.y - t.y) <= 1.0 for m in tracker.measurements):
                cause = MISS_CAUSES[0]
            elif occupied:
                cause = MISS_CAUSES[1] if long_occupied else MISS_CAUSES[2]
            else:
                cause = MISS_CAUSES[3]
            counts[cause] += 1
    return counts


def _cells_near(xs, ys, state, tracker: Tracker, track) -> tuple[bool, bool]:
    """Whether occupied cells (``state == 1``) lie within 0.4 m of the track's position, and
    long-occupied cells (:attr:`Tracker.long_occupied`, after the step) within 0.6 m: both, and
    no blob, is a blob dropped as structure (:func:`miss_causes`). ``xs, ys``: the window's
    cell centres (:meth:`GridGeometry.cell_centers`)."""
    distance = np.hypot(xs - track.x, ys - track.y)
    long_occupied = tracker.long_occupied
    return (bool((state == 1)[distance <= 0.4].any()),
            long_occupied is not None and bool(long_occupied[distance <= 0.6].any()))


#: How a track ended (``--ends``), in :meth:`Tracker._confirm_and_end`'s order.
END_CAUSES = ("missed", "stopped", "not confirmed in time")


def end_causes(rec: Recorded, params: TrackerParams) -> dict[str, dict[str, int]]:
    """How the tracks that ended during the replay ended, ``{"confirmed": counts,
    "tentative": counts}``: more than ``track_max_missed`` steps without a blob; a confirmed
    track ``track_stop_steps`` updates below ``track_min_speed`` (stopped); a tentative one
    older than ``track_max_tentative_steps``. Tracks still live at the end are not counted."""
    tracker = Tracker(params)
    counts = {kind: dict.fromkeys(END_CAUSES, 0) for kind in ("confirmed", "tentative")}
    for i in range(len(rec.stamps)):
        tracker.update(float(rec.stamps[i]), rec.geometry(i), rec.states[i], rec.dynamic[i],
                       sensor_pose=rec.poses[i], hit=None if rec.hit is None else rec.hit[i])
        for t in tracker.ended:
            if t.missed > params.track_max_missed:
                cause = END_CAUSES[0]
            elif t.confirmed:
                cause = END_CAUSES[1]
            else:
                cause = END_CAUSES[2]
            counts["confirmed" if t.confirmed else "tentative"][cause] += 1
    return counts


class _Probe(Tracker):
    """A :class:`Tracker` that also notes, each step, what the confirmed cut
    (:meth:`Tracker._cut_pieces`) would have given its tentative tracks, and their evidence
    then: ``probe[id] = (pieces, every blob entered free space, vacated fraction)``, the pieces
    that entered free space within the track's gate. It tracks as :class:`Tracker` does, exactly
    (the pieces are not measured)."""

    def update(self, *args, **kwargs):
        self.probe: dict[int, tuple[int, bool, float]] = {}
        return super().update(*args, **kwargs)

    def _cut_for_confirmed(self, geometry, cells, labels, near, static, dynamic, was_free, hit,
                           sensor_pose, found):
        super()._cut_for_confirmed(geometry, cells, labels, near, static, dynamic, was_free, hit,
                                   sensor_pose, found)
        tentative = [t for t in self._tracks if not t.confirmed]
        if not tentative:
            return
        pieces = self._cut_pieces(geometry, cells, labels, near, static, dynamic, was_free, hit,
                                  sensor_pose, tentative)
        count = dict.fromkeys((t.id for t in tentative), 0)
        for _, _, ids in pieces.values():
            for i in ids:
                count[i] += 1
        self.probe = {t.id: (count[t.id], t.free_steps >= t.hits, t.vacated) for t in tentative}


#: Why a walking sighting that no reported track found was missed (``--trace``).
TRACE_CAUSES = ("first scan", "split over tentative tracks", "stance", "tentative, moving",
                "confirmed, unreported", "no track, a blob near", "no track, no blob")
TRACE_RADIUS = 0.75  # metres: the scoring's match distance (docs/score_moving.py, score_tracks)


def _sightings(name: str, rec: Recorded, run, annotations, i: int):
    """The walking sightings of step ``i``: ``(ids, (n, 2) positions in the first sensor's
    frame)``, the bag's walking annotations or the simulation's walking truth (3 beams)."""
    if name.startswith("bag"):
        sel = ((np.round(annotations.stamps, 6) == round(float(rec.stamps[i]), 6))
               & annotations.walking)
        return annotations.ids[sel], annotations.laser_xy[sel]
    truth = run.people[int(rec.scans[i])]
    sel = truth.visible(3) & truth.walking
    return truth.ids[sel], truth.sensor[sel]


def trace_misses(name: str, rec: Recorded, run, params: TrackerParams,
                 annotations=None) -> list[dict]:
    """Why each walking sighting that no reported track lies within 0.75 m of (the scoring's
    rule; the present only, no backfill) is missed, by the live tracks within 0.75 m of the
    person after the step.

    The cause, the first that holds: a confirmed track is near but not reported (coasting
    beyond ``track_report_missed``); every near track is tentative and was born this step,
    and no track was near the person the step before (``first scan``: no causal tracker
    reports it); two or more tentative tracks are near (the person's evidence is split over
    them); one is, and it moved from its birth at less than ``track_min_speed`` on average
    (``stance``: its blobs stood in their cells), or faster (not confirmed yet); no track is
    near, with a blob (a measurement) within 0.75 m or without.

    Parameters
    ----------
    name : str
        A ``bag`` or ``sim`` source of :data:`SOURCES`.
    rec : Recorded
    run : MovingRun or None
        The simulated run (``sim`` sources: its truth).
    params : TrackerParams
    annotations : score_moving.Annotations, optional
        The bag's annotations (``bag`` sources).

    Returns
    -------
    list of dict
        Per missed sighting: ``step`` (index into ``rec``), ``id`` (the person), ``range``
        (metres from the sensor), ``cause`` (of :data:`TRACE_CAUSES`), ``near``: per near
        track ``(id, age, hits, missed, metres moved from its birth, speed, metres from the
        person)``, and ``dropped``: per near tentative track with no blob this step, occupied
        cells within 0.4 m of its prediction and long-occupied cells within 0.6 m (its blob was
        dropped as structure, :func:`miss_causes`' test), ``(id, pieces, every blob entered
        free space, vacated fraction)``: the pieces that entered free space within its gate
        that the confirmed cut would have kept it (:meth:`evgrid.tracks.Tracker._cut_pieces`)
        and its evidence before the step (:class:`_Probe`), and ``checks``: per near tentative
        track ``(id, Confirmation)``, the confirmation conditions it met or failed at that step
        (:meth:`evgrid.tracks.Tracker.confirmation`; :func:`failing`).
    """
    from evgrid.transforms import inverse, transform_points

    tracker = _Probe(params)
    born: dict[int, tuple[float, float, float]] = {}  # id: stamp, x, y at its birth
    out: list[dict] = []
    had_near: set = set()  # the persons with a track near them at the step before
    for i in range(len(rec.stamps)):
        stamp = float(rec.stamps[i])
        reported = tracker.update(stamp, rec.geometry(i), rec.states[i], rec.dynamic[i],
                                  sensor_pose=rec.poses[i],
                                  hit=None if rec.hit is None else rec.hit[i])
        live = tracker.tracks
        for t in live:
            born.setdefault(t.id, (stamp, t.x, t.y))
        ids, people = _sightings(name, rec, run, annotations, i)
        to_sensor = inverse(rec.poses[i])
        where = transform_points(to_sensor, np.array([[t.x, t.y] for t in live]).reshape(-1, 2))
        blobs = transform_points(to_sensor, np.array(
            [[m.x, m.y] for m in tracker.measurements]).reshape(-1, 2))
        shown = {t.id for t in reported}
        near_now = set()
        for person, xy in zip(ids.tolist(), people):
            near = [(t, float(d)) for t, d in zip(live, np.hypot(*(where - xy).T))
                    if d <= TRACE_RADIUS]
            if near:
                near_now.add(person)
            if any(t.id in shown for t, _ in near):
                continue
            moved = {t.id: math.hypot(t.x - born[t.id][1], t.y - born[t.id][2]) for t, _ in near}
            tentative = [t for t, _ in near if not t.confirmed]
            if len(tentative) < len(near):
                cause = "confirmed, unreported"
            elif near and all(t.age == 0 for t in tentative) and person not in had_near:
                cause = "first scan"
            elif len(tentative) >= 2:
                cause = "split over tentative tracks"
            elif tentative:
                t = tentative[0]
                elapsed = stamp - born[t.id][0]
                slow = moved[t.id] < params.track_min_speed * elapsed
                cause = "stance" if slow else "tentative, moving"
            elif len(blobs) and (np.hypot(*(blobs - xy).T) <= TRACE_RADIUS).any():
                cause = "no track, a blob near"
            else:
                cause = "no track, no blob"
            dropped = []
            for t in tentative:
                if t.missed and _beside_structure(tracker, rec, i, t):
                    dropped.append((t.id, *tracker.probe.get(t.id, (0, False, 0.0))))
            out.append({"step": i, "id": int(person), "range": float(np.hypot(*xy)),
                        "cause": cause,
                        "near": [(t.id, t.age, t.hits, t.missed, moved[t.id], t.speed, d)
                                 for t, d in near], "dropped": dropped,
                        "checks": [(t.id, tracker.confirmation(t.id)) for t in tentative]})
        had_near = near_now
    return out


#: :func:`dropped_counts`' keys: missed sightings with a tentative track near whose blob was
#: dropped beside long-occupied cells; of them, those the confirmed cut would have kept a piece
#: (that entered free space within its gate), that with every blob entered free space as well,
#: and that with ``track_min_vacated`` of its cells left behind free too.
DROPPED = ("a tentative track near, its blob dropped beside long-occupied cells",
           "the cut keeps it a piece", "and every blob entered free space", "and vacated")


def dropped_counts(misses: list[dict], min_vacated: float) -> dict[str, int]:
    """:data:`DROPPED`'s counts over :func:`trace_misses`' sightings (a sighting counts when
    one of its near tentative tracks meets the conditions)."""
    tests = (lambda d: True, lambda d: d[1] > 0, lambda d: d[1] > 0 and d[2],
             lambda d: d[1] > 0 and d[2] and d[3] >= min_vacated)
    return {key: sum(any(test(d) for d in m["dropped"]) for m in misses)
            for key, test in zip(DROPPED, tests)}


def _beside_structure(tracker: Tracker, rec: Recorded, i: int, track) -> bool:
    """Occupied cells within 0.4 m of the track and long-occupied cells within 0.6 m, after
    step ``i`` (:func:`miss_causes`' test of a blob dropped as structure, :func:`_cells_near`)."""
    xs, ys = rec.geometry(i).cell_centers()
    return all(_cells_near(xs, ys, rec.states[i], tracker, track))


#: The confirmation conditions (:class:`evgrid.tracks.Confirmation`) that ``--trace`` counts:
#: both rules' (``speed``, ``vacated``), the fixed rule's, then the early rule's.
CONDITIONS = ("speed", "vacated", "hits", "displacement", "free_steps",
              "two_hits", "measured", "every_free", "chi2")


def failing(check) -> list[str]:
    """The :data:`CONDITIONS` a :class:`~evgrid.tracks.Confirmation` fails (``chi2``: below
    ``track_early_chi2``)."""
    return [c for c in CONDITIONS
            if not (check.chi2 >= check.early_chi2 if c == "chi2" else getattr(check, c))]


def sole_blockers(check) -> list[str]:
    """The :data:`CONDITIONS` each of which, met alone, would have confirmed the track."""
    out = []
    for c in failing(check):
        met = dataclasses.replace(check, **({"chi2": math.inf} if c == "chi2" else {c: True}))
        if met.confirms:
            out.append(c)
    return out


#: The :data:`TRACE_CAUSES` of a sighting with one tentative track near, which
#: :func:`confirmation_counts` counts.
ONE_TENTATIVE = ("stance", "tentative, moving")


def confirmation_counts(misses: list[dict]) -> dict[str, dict]:
    """Per cause of :data:`ONE_TENTATIVE`, over :func:`trace_misses`' sightings: how many
    there are (``"sightings"``), how many fail each of :data:`CONDITIONS` (``"fails"``), how
    many each would have confirmed, met alone (``"alone"``), and how many meet both rules'
    ``speed`` and ``vacated`` (``"moving"``: only the fixed or the early rule's own conditions,
    the evidence gathered over the track's life, stand between the track and confirmation)."""
    out: dict[str, dict] = {}
    for cause in ONE_TENTATIVE:
        counts: dict = {"sightings": 0, "fails": dict.fromkeys(CONDITIONS, 0),
                        "alone": dict.fromkeys(CONDITIONS, 0), "moving": 0}
        for m in misses:
            if m["cause"] != cause:
                continue
            (_, check), = m["checks"]
            counts["sightings"] += 1
            counts["moving"] += check.speed and check.vacated
            for c in failing(check):
                counts["fails"][c] += 1
            for c in sole_blockers(check):
                counts["alone"][c] += 1
        out[cause] = counts
    return out


def tracks_csv_rows(rec: Recorded, replayed) -> list[list]:
    """The rows ``evgrid run`` writes into ``tracks.csv`` for these steps, in its order."""
    from evgrid.cli.run import track_csv_row
    from evgrid.transforms import inverse

    index = {int(s): i for i, s in enumerate(rec.steps)}
    keyed = []
    for i, tracks, backfill in replayed:
        step = int(rec.steps[i])
        for back, stamp, track in [(0, float(rec.stamps[i]), t) for t in tracks] + backfill:
            to_sensor = inverse(rec.poses[index[step - back]])
            keyed.append(((step - back, track.id),
                          track_csv_row(step - back, stamp, track, to_sensor)))
    return [row for _, row in sorted(keyed, key=lambda item: item[0])]


def _found(rows) -> dict[float, np.ndarray]:
    """``docs/score_moving.py``'s ``read_detections`` of these rows (the CSV's text)."""
    out: dict[float, list] = {}
    for row in rows:
        out.setdefault(round(float(row[0]), 6), []).append((float(row[7]), float(row[8])))
    return {k: np.asarray(v, dtype=np.float64) for k, v in out.items()}


def score(name: str, rec: Recorded, run, replayed, annotations=None) -> dict:
    """The source's scores of the replayed tracks."""
    rows = tracks_csv_rows(rec, replayed)
    if name.startswith("bag"):
        full = score_found(_found(rows), annotations)
        sector = score_found(_found(rows), annotations, sector=SECTOR)
        return {"recall": full.recall, "found": full.found, "precision": full.precision,
                "false": full.false_per_scan, "sector_precision": sector.precision,
                "sector_false": sector.false_per_scan}
    if name.startswith("sim"):
        from evgrid.sim.moving_eval import score_tracks

        s = score_tracks(run, [(int(rec.scans[i]), tracks, rec.poses[i], backfill)
                               for i, tracks, backfill in replayed]).people
        return {"recall": s.recall, "found": s.found, "precision": s.precision,
                "false": s.false_per_scan, "near_standing": s.near_standing}
    return {"rows_per_scan": len(rows) / len(rec.stamps)}


def _cell(name: str, s: dict) -> str:
    if name.startswith("bag"):
        return (f"{s['recall']:.3f} ({s['found']}), {s['precision']:.3f}, {s['false']:.2f} | "
                f"{s['sector_precision']:.3f}, {s['sector_false']:.2f}")
    if name.startswith("sim"):
        return (f"{s['found']} ({s['recall']:.3f}), {s['precision']:.3f}, {s['false']:.3f}, "
                f"{s['near_standing']}")
    return f"{s['rows_per_scan']:.3f}"


_HEADS = {"bag": "bag: recall (found), precision, false/scan | sector: precision, false/scan",
          "sim": "sim: found (recall), precision, false/scan, near standing",
          "carmen": "CARMEN rows/scan"}


def parse_overrides(items) -> dict:
    """``track_X=V`` strings as :class:`TrackerParams` overrides, typed by the field."""
    known = {f.name: f for f in dataclasses.fields(TrackerParams)}
    out: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in known:
            raise SystemExit(f"error: --set/--try take track_X=V with X a TrackerParams field, "
                             f"got {item!r}")
        default = known[key].default
        if text.strip().lower() == "none" and default is None:
            out[key] = None
        elif isinstance(default, bool):
            words = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
            if text.strip().lower() not in words:
                raise SystemExit(f"error: {key} takes true or false, got {text!r}")
            out[key] = words[text.strip().lower()]
        elif isinstance(default, int) and not isinstance(default, bool):
            out[key] = int(text)
        elif isinstance(default, float) or default is None:
            out[key] = float(text)
        else:
            out[key] = text.strip()
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache", default="/tmp/evgrid-replay", help="the cache folder")
    parser.add_argument("--sources", default=",".join(SOURCES),
                        help=f"comma-separated, of {', '.join(SOURCES)}")
    parser.add_argument("--set", action="append", default=[], metavar="track_X=V",
                        help="a TrackerParams override of one more configuration (repeatable)")
    parser.add_argument("--try", dest="tries", action="append", default=[],
                        metavar="track_X=V,...", help="one more configuration (repeatable)")
    parser.add_argument("--check", metavar="RUN_DIR", default=None,
                        help="compare the first source's replayed rows (the --set configuration, "
                        "else the defaults) with RUN_DIR/tracks.csv")
    parser.add_argument("--misses", action="store_true",
                        help="also print, per configuration and source, what lay near each "
                        "confirmed track's prediction on the steps it found no blob")
    parser.add_argument("--ends", action="store_true",
                        help="also print, per configuration and source, how the tracks ended "
                        "(missed, stopped, not confirmed in time), confirmed and tentative")
    parser.add_argument("--trace", action="store_true",
                        help="also print, per configuration and source (bag and simulation), "
                        "why each missed walking sighting is missed (the tracks near it)")
    parser.add_argument("--tracks-out", metavar="CSV", default=None,
                        help="write the first source's replayed tracks.csv there")
    args = parser.parse_args(argv)
    cache = Path(args.cache).resolve()
    if cache == ROOT or ROOT in cache.parents:
        print(f"error: --cache must lie outside the repository ({ROOT}), got {cache}",
              file=sys.stderr)
        return 2
    names = [n for n in args.sources.split(",") if n]
    unknown = [n for n in names if n not in SOURCES]
    if unknown or not names:
        print(f"error: --sources takes {', '.join(SOURCES)}, got {args.sources!r}",
              file=sys.stderr)
        return 2
    configs = [("defaults", {})]
    if args.set:
        configs.append((" ".join(args.set), parse_overrides(args.set)))
    configs += [(t, parse_overrides(t.split(","))) for t in args.tries]
    params = [(label, TrackerParams(**over)) for label, over in configs]
    annotations = read_annotations() if any(n.startswith("bag") for n in names) else None
    table = {label: {} for label, _ in params}
    for n, name in enumerate(names):
        rec, run = recorded(name, cache)
        for k, (label, p) in enumerate(params):
            replayed = replay(rec, p)
            table[label][name] = score(name, rec, run, replayed, annotations)
            chosen = k == (1 if args.set else 0)
            if n == 0 and chosen and (args.check or args.tracks_out):
                text = _csv_text(tracks_csv_rows(rec, replayed))
                if args.tracks_out:
                    with open(args.tracks_out, "w", newline="") as handle:
                        handle.write(text)
                if args.check:
                    same = (Path(args.check) / "tracks.csv").read_bytes() == text.encode()
                    print(f"{name}, {label}: replayed tracks.csv "
                          f"{'is' if same else 'is NOT'} {args.check}/tracks.csv")
    heads = [_HEADS[n.split("-")[0]] + f" [{n}]" for n in names]
    print("| configuration | " + " | ".join(heads) + " |")
    for label, _ in params:
        print(f"| {label} | " + " | ".join(_cell(n, table[label][n]) for n in names) + " |")
    if args.misses:
        print("\nconfirmed tracks' missed steps, what lay near the prediction: "
              + "; ".join(MISS_CAUSES))
        for label, p in params:
            for name in names:
                counts = miss_causes(recorded(name, cache)[0], p)
                print(f"{label} [{name}]: {sum(counts.values())} = "
                      + " + ".join(str(counts[c]) for c in MISS_CAUSES))
    if args.ends:
        print("\ntracks ended, confirmed / tentative: " + "; ".join(END_CAUSES))
        for label, p in params:
            for name in names:
                ends = end_causes(recorded(name, cache)[0], p)
                print(f"{label} [{name}]: " + "; ".join(
                    f"{ends['confirmed'][c]} / {ends['tentative'][c]}" for c in END_CAUSES))
    if args.trace:
        print("\nmissed walking sightings, why (the live tracks within 0.75 m): "
              + "; ".join(TRACE_CAUSES))
        for label, p in params:
            for name in names:
                if not name.startswith(("bag", "sim")):
                    continue
                rec, run = recorded(name, cache)
                misses = trace_misses(name, rec, run, p, annotations)
                print(f"{label} [{name}]: {len(misses)} = " + " + ".join(
                    str(sum(m["cause"] == c for m in misses)) for c in TRACE_CAUSES))
                counts = dropped_counts(misses, p.track_min_vacated)
                print("  " + "; ".join(f"{k} {v}" for k, v in counts.items()))
                for cause, counts in confirmation_counts(misses).items():
                    print(f"  {cause} ({counts['sightings']}), the track fails: " + ", ".join(
                        f"{c} {counts['fails'][c]}" for c in CONDITIONS)
                        + "; met alone, would confirm it: " + (", ".join(
                            f"{c} {counts['alone'][c]}" for c in CONDITIONS
                            if counts["alone"][c]) or "none")
                        + f"; speed and vacated met: {counts['moving']}")
                if name.startswith("bag"):
                    for m in misses:
                        checks = dict(m["checks"])
                        tracks = "; ".join(
                            f"track {tid} age {age} hits {hits} missed {missed} moved "
                            f"{moved:.2f} m at {speed:.2f} m/s, {dd:.2f} m away"
                            + (f", fails {' '.join(failing(checks[tid]))} "
                               f"(chi2 {checks[tid].chi2:.1f})" if tid in checks else "")
                            for tid, age, hits, missed, moved, speed, dd in m["near"])
                        print(f"  step {m['step']} person {m['id']} at {m['range']:.1f} m: "
                              f"{m['cause']}" + (f" ({tracks})" if tracks else ""))
    return 0


def _csv_text(rows) -> str:
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["stamp", "step", "track_id", "x", "y", "vx", "vy", "sensor_x", "sensor_y",
                     "age"])
    writer.writerows(rows)
    return buffer.getvalue()


if __name__ == "__main__":
    sys.exit(main())
