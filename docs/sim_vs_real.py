"""The simulated moving robot against the real one, side by side: ``python docs/sim_vs_real.py``.

::

    python docs/sim_vs_real.py [--seed N] [--duration S] [--person FIELD=VALUE ...]
                               [--true-poses]

The same statistics on the shared moving wheelchair bag
(``../shared/data/leg_tracker_benchmarks/general_tracking_moving_1_first36s.bag``, SOURCES.md §4)
and on the simulated lap (``evgrid.sim.simulate_moving(moving_scenario(seed=N), seed=N)``), each
run through :class:`evgrid.pipeline.Pipeline` with ``evgrid run``'s defaults from its odometry
as given (``evgrid run --odom /odom --no-scan-matching``: the odometry interpolated at each
scan's stamp and its end, times the laser's extrinsic; ``evgrid run --odom`` refines it by scan
matching by default):

- the laser: the share of beams without a return, the median finite range, the beams that never
  return in the whole run (the silent sectors), and the odometry's lag behind the scans
  (:func:`evgrid.streams.estimate_pose_lag`);
- step pose noise: per pair of consecutive scans, how far the odometry's relative motion (read at
  the stamps plus the measured lag) is from the one scan matching finds
  (:func:`evgrid.streams.scan_match`, ``--scan-matching``), median and 90th percentile; in the
  simulation also the odometry's step error against the true poses;
- per walking person and scan (on the bag the annotated walking people, by issue 14's rule
  (``docs/score_moving.py``); in the simulation the ground truth's walking people that at least 3
  beams hit, between 1 and 7.5 m from the laser, the annotations' span), medians (10th-90th
  percentile):

  - the person's distance from the laser; the scan's returns within 0.4 m of the person: how
    many, how far apart the farthest two are (the person's extent in the scan), the legs seen
    (runs of at least two consecutive returns no more than 5 cm apart) and each one's width, end
    to end; how far each leg is from the nearest run of at most 0.2 m in the next scan (a leg
    in stance hardly moves, a swinging one moves far);
  - in the pipeline's grid after the step, within 0.5 m of the person: the occupied cells, those
    of them that no return of this scan lies in or beside (within one cell): the trail left
    behind, and the flags (recently occupied cells);
  - the blob: the 8-connected occupied cells joined to a cell within 0.25 m of the person, its
    cells and its extent (the longer side of its bounding box, metres);
  - the tracker's structure memory (:attr:`evgrid.tracks.Tracker.long_occupied`): its cells
    within 0.5 m, and the share of sightings whose blob lies within ``track_static_margin`` of
    it, the blobs that ``--track-touching drop`` loses;
  - where the person walks and whose those long-occupied cells are: the person's distance to
    the structure the laser sees (:func:`returns_map`: cells that return in scans at least 2 s
    apart, which a walker's standing leg, 0.5-0.7 s in its cells, is not; the same map on both
    recordings, and in the simulation also the distance to the true structure), and the
    long-occupied cells within 0.5 m, and those beside a blob ``drop`` loses, split into the
    person's own trail (within 0.25 m of where the same person was in the last 2 s: the
    annotations, interpolated between annotated scans, or the truth), the seen structure and
    the rest (:func:`whose`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent))

from score_moving import BAG, LASER_ON_BASE, read_annotations  # noqa: E402

from evgrid.io.bag import Recording  # noqa: E402
from evgrid.pipeline import Pipeline, PipelineParams  # noqa: E402
from evgrid.sim import moving_scenario, simulate_moving  # noqa: E402
from evgrid.sim.moving import Person  # noqa: E402
from evgrid.streams import (  # noqa: E402
    Odometry,
    OdometryPoses,
    SensorSpec,
    StreamParams,
    estimate_pose_lag,
    place_scans,
    scan_match,
    window_size,
)
from evgrid.transforms import compose, inverse, transform_points, wrap_angle  # noqa: E402

RETURNS_NEAR = 0.4  # m: a scan's returns on a person
CELLS_NEAR = 0.5  # m: a person's cells in the grid
BLOB_SEED = 0.25  # m: the blob joined to the person
LEG_GAP = 0.05  # m: consecutive returns farther apart start another leg
SPAN = (1.0, 7.5)  # m: the annotated people's distances on the bag (1.14..7.27)
# The structure as the laser sees it, from the raw scans: a cell (0.05 m) that returns in scans
# at least STATIC_SPAN seconds apart (3 returns or more). A walker's leg stands in its cells for
# 0.5-0.7 s, so a walker leaves none (a person who walks the same line again, as the simulated
# pacer does, can); the never-returning glass of the simulation is no structure to it.
STATIC_SPAN = 2.0  # s
STATIC_RES = 0.05  # m
# A walker's own trail: within OWN_NEAR of where the same person was in the last OWN_TRAIL s.
OWN_TRAIL = 2.0  # s
OWN_NEAR = 0.25  # m
_EIGHT = ndimage.generate_binary_structure(2, 2)


@dataclass
class Inputs:
    """One recording, real or simulated: scans, odometry, the laser's place, walking people."""

    name: str
    scans: list
    odometry: Odometry
    spec: SensorSpec
    frame: str
    people: dict  # scan index -> (P, 2) laser-frame positions of walking people
    ids: dict  # scan index -> (P,) the people's ids (annotation id, or index into the truth)
    paths: dict  # person id -> {scan index: (2,) laser-frame position}, walking or not
    true_poses: np.ndarray | None = None  # (K, 3) the true laser poses (simulation only)
    true_end_poses: np.ndarray | None = None  # (K, 3) at each scan's last beam
    static_distance: Callable | None = None  # world points -> distance to the structure (sim)
    world: dict | None = None  # scan index -> (P, 2) true world positions of ``people`` (sim)


def recording() -> Inputs:
    with Recording(BAG) as rec:
        scans = sorted(rec.read("/scan"), key=lambda s: s.stamp)
        odometry = Odometry.from_records("/odom", list(rec.read("/odom")))
    annotations = read_annotations(BAG)
    index = {s.stamp: k for k, s in enumerate(scans)}
    people: dict[int, list] = {}
    ids: dict[int, list] = {}
    paths: dict[int, dict] = {}
    for stamp, pid, xy, walking in zip(annotations.stamps, annotations.ids, annotations.laser_xy,
                                       annotations.walking):
        k = index[float(stamp)]
        paths.setdefault(int(pid), {})[k] = np.asarray(xy, dtype=float)
        if walking:
            people.setdefault(k, []).append(xy)
            ids.setdefault(k, []).append(int(pid))
    return Inputs("bag", scans, odometry,
                  SensorSpec("/scan", frame=scans[0].frame_id, extrinsic=LASER_ON_BASE),
                  scans[0].frame_id, {k: np.array(v) for k, v in people.items()},
                  {k: np.array(v) for k, v in ids.items()}, paths)


def person_changes(items) -> dict:
    """``FIELD=VALUE`` strings (``--person``) as :class:`evgrid.sim.moving.Person` field
    changes."""
    fields = {f.name: f.type for f in dataclasses.fields(Person)}
    out = {}
    for item in items or ():
        name, _, value = item.partition("=")
        if name not in fields or name in ("track", "name") or not value:
            raise SystemExit(f"error: --person wants FIELD=NUMBER with FIELD one of "
                             f"{', '.join(n for n in fields if n not in ('track', 'name'))}, "
                             f"got {item!r}")
        out[name] = float(value)
    return out


def simulation(seed: int, duration: float | None, person: dict | None = None) -> Inputs:
    scenario = moving_scenario(seed=seed, duration=duration)
    if person:
        scenario = dataclasses.replace(scenario, people=tuple(
            dataclasses.replace(p, **person) for p in scenario.people))
    run = simulate_moving(scenario, seed=seed)
    people, ids, world = {}, {}, {}
    paths: dict[int, dict] = {}
    for k, truth in enumerate(run.people):
        distance = np.hypot(*truth.sensor.T)
        keep = truth.visible(3) & truth.walking & (distance >= SPAN[0]) & (distance <= SPAN[1])
        for i in truth.ids:
            paths.setdefault(int(i), {})[k] = truth.sensor[i]
        if keep.any():
            people[k] = truth.sensor[keep]
            ids[k] = truth.ids[keep]
            world[k] = truth.world[keep]
    odometry = Odometry("/odom", run.odometry_stamps, run.odometry_poses, "odom", "base_link")
    return Inputs("sim", list(run.scans), odometry,
                  SensorSpec("/scan", frame="laser", extrinsic=run.extrinsic), "laser", people,
                  ids, paths, true_poses=run.laser_poses, true_end_poses=run.laser_end_poses,
                  static_distance=run.static_distance, world=world)


def _placed(inputs: Inputs, offset: float = 0.0):
    source = OdometryPoses(inputs.odometry, tolerance=StreamParams().pose_tolerance)
    placement = place_scans(source, [inputs.spec], [inputs.frame],
                            [[s.stamp for s in inputs.scans]], offsets=[offset],
                            end_stamps=[[s.end_stamp for s in inputs.scans]])
    return placement.poses[0], placement.end_poses[0]


def _step_errors(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per consecutive pair with both poses: translation (m) and rotation (rad) between the
    relative motions of two pose sequences."""
    trans, rot = [], []
    for k in range(1, len(a)):
        if not (np.isfinite(a[k - 1:k + 1]).all() and np.isfinite(b[k - 1:k + 1]).all()):
            continue
        da = compose(inverse(a[k - 1]), a[k])
        db = compose(inverse(b[k - 1]), b[k])
        diff = compose(inverse(da), db)
        trans.append(math.hypot(diff[0], diff[1]))
        rot.append(abs(wrap_angle(diff[2])))
    return np.array(trans), np.array(rot)


def _runs(points: np.ndarray) -> list[np.ndarray]:
    """Runs of at least two consecutive points (in beam order) no more than LEG_GAP apart."""
    if len(points) == 0:
        return []
    gaps = np.hypot(*np.diff(points, axis=0).T) > LEG_GAP
    return [r for r in np.split(points, np.flatnonzero(gaps) + 1) if len(r) >= 2]


def _legs(points: np.ndarray) -> list[float]:
    """End-to-end widths of the runs of ``points`` (:func:`_runs`)."""
    return [float(np.hypot(*(r[-1] - r[0]))) for r in _runs(points)]


def _scan_points(scan) -> np.ndarray:
    """(M, 2) the returns of a scan in its laser frame, in beam order."""
    hit = scan.returns()
    return np.column_stack((scan.ranges[hit] * np.cos(scan.angles[hit]),
                            scan.ranges[hit] * np.sin(scan.angles[hit])))


def _leg_steps(scans, poses, k: int, person: np.ndarray) -> list[float]:
    """How far each leg near ``person`` at scan ``k`` is from the nearest leg-sized run of scan
    ``k + 1`` (within 0.8 m), in the fixed frame of ``poses``."""
    if k + 1 >= len(scans) or not np.isfinite(poses[k:k + 2]).all():
        return []
    out = []
    centres = []
    for j in (k, k + 1):
        runs = [r for r in _runs(_scan_points(scans[j])) if np.hypot(*(r[-1] - r[0])) <= 0.2]
        centres.append(transform_points(poses[j], np.array([r.mean(axis=0) for r in runs])
                                        .reshape(-1, 2)))
    here = transform_points(poses[k], person[None])[0]
    now = centres[0][np.hypot(*(centres[0] - here).T) <= RETURNS_NEAR]
    later = centres[1][np.hypot(*(centres[1] - here).T) <= 0.8]
    for leg in now:
        if len(later):
            out.append(float(np.hypot(*(later - leg).T).min()))
    return out


def returns_map(scans, poses, *, span: float = STATIC_SPAN, count: int = 3,
                resolution: float = STATIC_RES) -> Callable:
    """The structure the laser sees, from the raw scans placed by ``poses`` (fixed frame): the
    cells that returned in scans at least ``span`` seconds apart, ``count`` returns or more.

    Returns a function of ``(K, 2)`` fixed-frame points: the distance (m) from each to the
    nearest such cell's centre (0 in one).
    """
    points, stamps = [], []
    for scan, pose in zip(scans, poses):
        if np.isfinite(pose).all():
            hits = transform_points(pose, _scan_points(scan))
            points.append(hits)
            stamps.append(np.full(len(hits), scan.stamp))
    p, t = np.concatenate(points), np.concatenate(stamps)
    origin = p.min(axis=0) - 1.0
    ij = np.floor((p - origin) / resolution).astype(int)
    shape = tuple(ij.max(axis=0) + 3)
    key = ij[:, 0] * shape[1] + ij[:, 1]
    first = np.full(shape[0] * shape[1], np.inf)
    last = np.full(shape[0] * shape[1], -np.inf)
    n = np.zeros(shape[0] * shape[1])
    np.minimum.at(first, key, t)
    np.maximum.at(last, key, t)
    np.add.at(n, key, 1)
    static = ((last - first >= span) & (n >= count)).reshape(shape)
    distance = ndimage.distance_transform_edt(~static) * resolution

    def nearest(world) -> np.ndarray:
        q = np.floor((np.asarray(world, dtype=float).reshape(-1, 2) - origin) / resolution)
        q = np.clip(q.astype(int), 0, np.array(shape) - 1)
        return distance[q[:, 0], q[:, 1]]

    return nearest


def own_path(paths: dict, person: int, k: int, poses: np.ndarray, scan_period: float) -> np.ndarray:
    """(M, 2) fixed-frame places of ``person`` over the scans of the last :data:`OWN_TRAIL`
    seconds up to scan ``k``: where it was seen (annotated, or the truth), and between two such
    scans on a line, as ``docs/legs.py --sequences`` interpolates the bag's walkers."""
    mine = paths.get(person, {})
    ks = np.array(sorted(j for j in mine if np.isfinite(poses[j]).all()), dtype=int)
    if len(ks) == 0:
        return np.zeros((0, 2))
    world = np.array([transform_points(poses[j], mine[j][None])[0] for j in ks])
    lo = k - int(round(OWN_TRAIL / scan_period))
    steps = np.arange(max(lo, ks[0]), min(k, ks[-1]) + 1)
    return np.column_stack((np.interp(steps, ks, world[:, 0]), np.interp(steps, ks, world[:, 1])))


def whose(cells: np.ndarray, trail: np.ndarray, structure_distance: Callable
          ) -> tuple[int, int, int]:
    """Whose the fixed-frame cell centres ``cells`` (M, 2) are: how many lie within
    :data:`OWN_NEAR` of the person's own ``trail`` (:func:`own_path`), how many of the rest on
    the structure the laser sees (:func:`returns_map`), and how many are neither."""
    own = np.zeros(len(cells), dtype=bool)
    if len(trail) and len(cells):
        own = (np.hypot(cells[:, None, 0] - trail[None, :, 0],
                        cells[:, None, 1] - trail[None, :, 1]) <= OWN_NEAR).any(axis=1)
    seen = structure_distance(cells) <= STATIC_RES if len(cells) else own
    return int(own.sum()), int((~own & seen).sum()), int((~own & ~seen).sum())


def statistics(inputs: Inputs, *, true_poses: bool = False) -> dict:
    """The statistics of one recording (``true_poses``: the simulation's pipeline on the true
    laser poses, to tell the pose error's share)."""
    scans = inputs.scans
    returns = np.array([s.returns() for s in scans])
    finite = np.concatenate([s.ranges[r] for s, r in zip(scans, returns)])
    never = ~returns.any(axis=0)
    degrees = np.degrees(scans[0].angles)
    runs = np.split(np.flatnonzero(never),
                    np.flatnonzero(np.diff(np.flatnonzero(never)) > 1) + 1)
    sectors = [(float(degrees[r[0]]), float(degrees[r[-1]])) for r in runs if len(r) >= 3]
    lag = estimate_pose_lag(scans, inputs.odometry)
    out = {
        "scans": len(scans),
        "no return": float(1.0 - returns.mean()),
        "no return outside the silent sectors": float(1.0 - returns[:, ~never].mean()),
        "median finite range": float(np.median(finite)),
        "silent sectors": sectors,
        "lag": None if lag is None else lag["lag"],
    }
    shift = 0.0 if lag is None else lag["lag"]
    starts, ends = _placed(inputs, shift)
    valid = np.flatnonzero(np.isfinite(starts).all(axis=1))
    matched, _, _ = scan_match([scans], [starts], valid[:, None], laser_odometry=False,
                               end_poses=[ends])
    out["odometry vs scan matching"] = _step_errors(starts, matched[0])
    if inputs.true_poses is not None:
        odometry_lagged, _ = _placed(inputs, 0.0)
        out["odometry vs truth"] = _step_errors(odometry_lagged, inputs.true_poses)
        out["scan matching vs truth"] = _step_errors(matched[0], inputs.true_poses)

    # the pipeline, as evgrid run --odom runs it (no lag undone)
    starts, ends = _placed(inputs, 0.0)
    if true_poses and inputs.true_poses is not None:
        starts, ends = inputs.true_poses, inputs.true_end_poses
    params = PipelineParams((inputs.spec,), size=window_size(scans[0].range_max, None),
                            fixed_frame="odom")
    pipe = Pipeline(params)
    per: dict[str, list] = {k: [] for k in ("distance", "returns", "extent", "legs", "runs",
                                            "leg step",
                                            "occupied", "trail",
                                            "flags", "blob cells", "blob extent", "structure",
                                            "structure off static", "touching",
                                            "to structure", "to true structure",
                                            "structure own", "structure static",
                                            "structure other", "touch own", "touch static",
                                            "touch other")}
    # the structure the laser sees, on the poses the pipeline takes
    structure_distance = returns_map(scans, starts)
    period = float(np.median(np.diff([s.stamp for s in scans])))
    # on the true poses the grid is in the simulation's world frame: the structure memory's
    # cells can be told apart by the truth
    known = bool(true_poses and inputs.static_distance is not None)
    for k, scan in enumerate(scans):
        if not (np.isfinite(starts[k]).all() and np.isfinite(ends[k]).all()):
            continue
        step = pipe.step(scan.stamp, [scan], [starts[k]], scan_end_poses=[ends[k]])
        if k not in inputs.people:
            continue
        g = step.geometry
        points = _scan_points(scan)
        world_hits = transform_points(starts[k], points)
        hit_rows, hit_cols = g.world_to_cell(world_hits[:, 0], world_hits[:, 1])
        lit = np.zeros(g.shape, dtype=bool)
        inside = g.contains(hit_rows, hit_cols)
        lit[hit_rows[inside], hit_cols[inside]] = True
        lit = ndimage.binary_dilation(lit, structure=_EIGHT)
        occupied = step.state == 1
        labels, _ = ndimage.label(occupied, structure=_EIGHT)
        x, y = g.cell_centers()
        for person, pid, i in zip(inputs.people[k], inputs.ids[k], range(len(inputs.ids[k]))):
            near = np.hypot(*(points - person).T) <= RETURNS_NEAR
            on = points[near]
            per["returns"].append(len(on))
            per["extent"].append(float(max((np.hypot(*(on[:, None] - on[None]).transpose(2, 0, 1))
                                            .max() if len(on) else 0.0), 0.0)))
            widths = _legs(on)
            per["legs"].extend(widths)
            per["runs"].append(len(widths))
            per["leg step"].extend(_leg_steps(scans, starts, k, person))
            per["distance"].append(float(np.hypot(*person)))
            wx, wy = transform_points(starts[k], person[None])[0]
            d = np.hypot(x - wx, y - wy)
            disc = d <= CELLS_NEAR
            per["occupied"].append(int((occupied & disc).sum()))
            per["trail"].append(int((occupied & disc & ~lit).sum()))
            per["flags"].append(int((step.recently_occupied & disc).sum()))
            seeds = np.unique(labels[occupied & (d <= BLOB_SEED)])
            blob = np.isin(labels, seeds[seeds > 0])
            per["blob cells"].append(int(blob.sum()))
            # the tracker's view: long-occupied cells (its structure memory) near the person,
            # and whether the person's blob lies within its margin of them (`drop` loses it)
            structure = pipe.tracker.long_occupied
            per["structure"].append(int((structure & disc).sum()))
            if known:
                held = structure & disc
                off = inputs.static_distance(np.column_stack((x[held], y[held])))
                per["structure off static"].append(int((off > 1.5 * g.resolution).sum()))
            margin = max(1, round(pipe.tracker.params.track_static_margin / g.resolution))
            grown = ndimage.binary_dilation(structure, iterations=margin, structure=_EIGHT)
            touches = bool((grown & blob).any())
            per["touching"].append(float(touches))
            # where the person walks: the distance to the structure the laser sees (and in the
            # simulation to the true structure), and whose the long-occupied cells are: the
            # person's own trail of the last 2 s, the seen structure, or other (another
            # person's, a wall end's, a cell the memory holds from a pose error)
            per["to structure"].append(float(structure_distance(np.array([[wx, wy]]))[0]))
            if inputs.static_distance is not None and inputs.world is not None:
                per["to true structure"].append(
                    float(inputs.static_distance(inputs.world[k][i][None])[0]))
            trail = own_path(inputs.paths, int(pid), k, starts, period)
            own, seen, other = whose(np.column_stack((x[structure & disc],
                                                      y[structure & disc])),
                                     trail, structure_distance)
            per["structure own"].append(own)
            per["structure static"].append(seen)
            per["structure other"].append(other)
            if touches:
                beside = structure & ndimage.binary_dilation(blob, iterations=margin,
                                                             structure=_EIGHT)
                own, seen, other = whose(np.column_stack((x[beside], y[beside])), trail,
                                         structure_distance)
                per["touch own"].append(own)
                per["touch static"].append(seen)
                per["touch other"].append(other)
            if blob.any():
                rows, cols = np.nonzero(blob)
                per["blob extent"].append(
                    g.resolution * float(max(np.ptp(rows), np.ptp(cols)) + 1))
            else:
                per["blob extent"].append(0.0)
    out["sightings"] = len(per["returns"])
    out["per person"] = {k: np.array(v, dtype=float) for k, v in per.items()}
    return out


def _dist(values: np.ndarray, scale: float = 1.0, digits: int = 2) -> str:
    if values.size == 0:
        return "–"
    p10, p50, p90 = np.percentile(values * scale, [10, 50, 90])
    return f"{p50:.{digits}f} ({p10:.{digits}f}-{p90:.{digits}f})"


def table(real: dict, sim: dict) -> str:
    def sectors(s):
        return ", ".join(f"{a:.1f}..{b:.1f}°" for a, b in s["silent sectors"]) or "none"

    def lag(s):
        return "–" if s["lag"] is None else f"{s['lag']:.2f} s"

    def pose(s, key):
        if key not in s:
            return "–"
        t, r = s[key]
        return (f"{np.median(t) * 100:.1f} cm / {np.degrees(np.median(r)):.2f}° "
                f"(90 %: {np.percentile(t, 90) * 100:.1f} cm / "
                f"{np.degrees(np.percentile(r, 90)):.2f}°)")

    rows = [
        ("scans; walking-person sightings", f"{real['scans']}; {real['sightings']}",
         f"{sim['scans']}; {sim['sightings']}"),
        ("beams without a return", f"{real['no return']:.2f}", f"{sim['no return']:.2f}"),
        ("... outside the silent sectors", f"{real['no return outside the silent sectors']:.2f}",
         f"{sim['no return outside the silent sectors']:.2f}"),
        ("median finite range", f"{real['median finite range']:.2f} m",
         f"{sim['median finite range']:.2f} m"),
        ("beams that never return", sectors(real), sectors(sim)),
        ("odometry lag (`estimate_pose_lag`)", lag(real), lag(sim)),
        ("step pose noise: odometry vs scan matching, median", pose(real, "odometry vs scan "
                                                                    "matching"),
         pose(sim, "odometry vs scan matching")),
        ("step pose noise: odometry vs truth (sim)", "–", pose(sim, "odometry vs truth")),
        ("step pose noise: scan matching vs truth (sim)", "–",
         pose(sim, "scan matching vs truth")),
    ]
    labels = {
        "distance": ("distance of a walking person from the laser", 1.0, 2, " m"),
        "returns": ("returns within 0.4 m of a walking person", 1.0, 0, ""),
        "extent": ("their extent (farthest two)", 1.0, 2, " m"),
        "legs": ("width of a leg (a run of returns)", 100.0, 1, " cm"),
        "runs": ("legs seen (runs of at least 2 returns)", 1.0, 0, ""),
        "leg step": ("a leg's move to the next scan (nearest leg-sized run)", 100.0, 1, " cm"),
        "occupied": ("occupied cells within 0.5 m", 1.0, 0, ""),
        "trail": ("... of them no return of the scan is in or beside (trail)", 1.0, 0, ""),
        "flags": ("flags (recently occupied) within 0.5 m", 1.0, 0, ""),
        "blob cells": ("blob: occupied cells joined to the person", 1.0, 0, ""),
        "blob extent": ("blob extent (longer side)", 1.0, 2, " m"),
        "structure": ("tracker's long-occupied cells within 0.5 m", 1.0, 0, ""),
    }
    for key, (label, scale, digits, unit) in labels.items():
        rows.append((label + (f", {unit.strip()}" if unit else ""),
                     _dist(real["per person"][key], scale, digits),
                     _dist(sim["per person"][key], scale, digits)))
    rows.append(("share of sightings whose blob is within 0.2 m of long-occupied cells "
                 "(`--track-touching drop` drops it)",
                 f"{real['per person']['touching'].mean():.2f}",
                 f"{sim['per person']['touching'].mean():.2f}"))

    def mean3(s, prefix):
        v = [s["per person"][f"{prefix} {kind}"] for kind in ("own", "static", "other")]
        if not v[0].size:
            return "–"
        return " / ".join(f"{x.mean():.2f}" for x in v) + f" ({v[0].size})"

    def near(s, key, limit):
        v = s["per person"][key]
        return "–" if not v.size else f"{(v < limit).mean():.2f}"

    rows += [
        ("a walking person's distance to the structure the laser sees (cells returning in "
         f"scans {STATIC_SPAN:.0f} s apart), m", _dist(real["per person"]["to structure"]),
         _dist(sim["per person"]["to structure"])),
        ("... to the true structure (sim), m", "–",
         _dist(sim["per person"]["to true structure"])),
        ("... share within 0.5 m / 1 m of the seen structure",
         f"{near(real, 'to structure', 0.5)} / {near(real, 'to structure', 1.0)}",
         f"{near(sim, 'to structure', 0.5)} / {near(sim, 'to structure', 1.0)}"),
        ("the long-occupied cells within 0.5 m, mean: the person's own trail (last 2 s) / "
         "seen structure / other", mean3(real, "structure"), mean3(sim, "structure")),
        ("... beside a dropped blob (within the margin; sightings)", mean3(real, "touch"),
         mean3(sim, "touch")),
    ]
    lines = ["| statistic | bag | simulation |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds simulated (default: one lap)")
    parser.add_argument("--person", action="append", metavar="FIELD=VALUE",
                        help="change a field of every simulated Person (repeatable), e.g. "
                        "leg_spread=0")
    parser.add_argument("--true-poses", action="store_true",
                        help="run the simulation's pipeline on the true poses, and count the "
                        "structure memory's cells near walkers that lie off the true structure")
    args = parser.parse_args(argv)
    changes = person_changes(args.person)
    real = statistics(recording())
    sim = statistics(simulation(args.seed, args.duration, changes), true_poses=args.true_poses)
    print(table(real, sim))
    off = sim["per person"]["structure off static"]
    if off.size:
        print(f"\nsimulation, true poses: the tracker's long-occupied cells within 0.5 m of a "
              f"walker, mean {sim['per person']['structure'].mean():.2f} a sighting, "
              f"{off.mean():.2f} of them off the static structure (farther than 1.5 cells)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
