"""How many legs of a walking person the laser sees, on the moving bag and in the simulation:
``python docs/legs.py``.

::

    python docs/legs.py [--seed N] [--duration S] [--sequences] [--person FIELD=VALUE ...]
    python docs/legs.py --steps [--person FIELD=VALUE ...]

Per walking-person sighting (on the bag the annotated walking people, by issue 14's rule
(``docs/score_moving.py``), with the walking direction fitted as
:func:`evgrid.scoring.label_walking` does; in the simulation the truth's walking people that 3
or more beams hit between 1 and 7.5 m, once as simulated and once with the swinging legs
returning, ``Person.swing_returns=1``), from the raw scan only:

- the returns within 0.4 m of the person and how they split: runs of consecutive returns at most
  5 cm apart (``docs/sim_vs_real.py``'s legs, which step over beams without a return), runs of
  consecutive *beams* (a beam without a return, or a return off the person, ends a run), and
  clusters 0.13 m apart (leg_tracker's ``cluster_dist``); by distance and by walking direction;
- the beams without a return between the first and the last return on the person (NaN, 0, inf:
  returns that may be dropped where a second leg is), what the beam next to each side of the
  person returned, and the NaN share of the beams without a return near the person against the
  same beams 60 scans later;
- the walking direction against the line of sight (``|cos|``: 1 walking straight towards or
  away from the laser, where one leg stands behind the other, 0 across it), the distance, the
  beam spacing there, and the person's lateral extent in the scan (first to last return, across
  the line of sight);
- where the annotation (or the truth) lies against the nearest run: across the line of sight and
  along it (behind the run: positive);
- how often the laser loses a walker: over each walker's span (first to last sighting, the
  bag's walkers interpolated between annotations), the share of scans showing a leg-sized
  run, the transitions between scans that show and lose it, within 3 m and beyond, and what
  the beams at a lost walker returned (:func:`visibility`);
- the gait: how far each run moved since the scan before, in the odometry frame (the scans
  placed from the odometry, as ``evgrid run --odom`` places them), in the simulation also on the
  true poses;
- in the simulation also the truth: whether the two legs' silhouettes overlap as the laser sees
  them (the far leg hidden behind the near one), how far apart the legs are across the line of
  sight, and the share of runs on a swinging leg;
- the laser: invalid values and range noise over the whole recording, and where its NaN lies:
  the NaN share of the beams without a return by the beams to the scan's nearest return and
  that return's range (:func:`nan_by_gap`).

Then the unannotated scans: the moving returns (:func:`found_people`) in the annotators' sector,
checked against the annotations on the annotated scans, and on the other scans told from the
walls' ends that slide along a wall as the robot drives by.

``--steps`` prints only the length of a walker's step as the tracker sees it (the measurement
model of ``evgrid.tracks``' ``track_step_length``): on the bag, the moves of 35 cm or more of the
annotated persons' runs scan by scan from their first annotation to their last (the scans of
``--sequences``: the visible leg stands, then the next foot is seen a step ahead); in the
simulation, from the :class:`evgrid.sim.moving.Person` model alone (no laser), the span and the
standard deviation of the stance leg's offset from the body along the walking direction (a
uniform offset over a step of L has standard deviation ``L / sqrt(12)``).

``--sequences`` prints each annotated person's runs scan by scan, between annotations too (the
gait phase). ``--person FIELD=VALUE`` changes a field of every simulated
:class:`evgrid.sim.moving.Person`.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from score_moving import BAG, LASER_ON_BASE, read_annotations  # noqa: E402
from sim_vs_real import Inputs, _placed, person_changes  # noqa: E402

from evgrid.io.bag import Recording  # noqa: E402
from evgrid.sim import moving_scenario, simulate_moving  # noqa: E402
from evgrid.sim.moving import MovingRun  # noqa: E402
from evgrid.streams import Odometry, SensorSpec  # noqa: E402
from evgrid.transforms import compose, interpolate_poses, inverse, transform_points  # noqa: E402

NEAR = 0.4  # m: a scan's returns on a person (docs/sim_vs_real.py)
LEG_GAP = 0.05  # m: consecutive returns farther apart start another leg (docs/sim_vs_real.py)
CLUSTER = 0.13  # m: leg_tracker's cluster_dist
SPAN = (1.0, 7.5)  # m: the annotated people's distances on the bag
SECTOR = (-48.0, 23.0)  # degrees: the annotated people's bearings on the bag (score_moving.py)


@dataclass
class Sighting:
    """One walking person on one scan."""

    k: int  # scan index
    person: int  # id (bag) or index into the scenario's people (simulation)
    xy: np.ndarray  # (2,) laser frame, metres
    heading: np.ndarray | None  # (2,) unit walking direction in the laser frame
    legs: np.ndarray | None = None  # (2, 2) the true legs in the laser frame (simulation)
    source: str = "annotated"
    stats: dict = field(default_factory=dict)


def _points(scan) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bool returns and (N, 2) their laser-frame points (NaN elsewhere)."""
    valid = scan.returns()
    r = np.where(valid, scan.ranges, np.nan)
    return valid, np.column_stack((r * np.cos(scan.angles), r * np.sin(scan.angles)))


def _split(points: np.ndarray, breaks: np.ndarray) -> list[np.ndarray]:
    return [g for g in np.split(np.arange(len(points)), np.flatnonzero(breaks) + 1) if len(g) >= 2]


def leg_statistics(scan, xy: np.ndarray, heading: np.ndarray | None,
                   legs: np.ndarray | None = None, leg_radius: float = 0.055) -> dict:
    """The statistics of the module docstring for one person at ``xy`` on ``scan``."""
    valid, pts = _points(scan)
    d = float(np.hypot(*xy))
    los = xy / d
    perp = np.array([-los[1], los[0]])
    on = valid & (np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1]) <= NEAR)
    idx = np.flatnonzero(on)
    out: dict = {"distance": d, "spacing": d * scan.angle_increment, "returns": len(idx)}
    if heading is not None:
        out["aspect"] = abs(float(heading @ los))
    if legs is not None:
        # the true legs' silhouettes: angular half-widths and centres, near and far
        rng = np.hypot(*legs.T)
        near, far = np.argsort(rng)
        bearing = np.arctan2(legs[:, 1], legs[:, 0])
        half = np.arcsin(np.clip(leg_radius / rng, 0.0, 1.0))
        gap = abs(math.remainder(bearing[far] - bearing[near], 2 * math.pi))
        # share of the far leg's silhouette behind the near one
        lo = max(bearing[far] - half[far], bearing[near] - half[near])
        hi = min(bearing[far] + half[far], bearing[near] + half[near])
        out["hidden"] = max(0.0, hi - lo) / (2 * half[far])
        out["true across"] = abs(float((legs[far] - legs[near]) @ perp))
        out["true along"] = abs(float((legs[far] - legs[near]) @ los))
        out["true gap"] = gap * d - leg_radius * 2  # edge to edge across the line of sight
    if len(idx) == 0:
        out.update({"runs": 0, "beam runs": 0, "clusters": 0})
        return out
    p = pts[idx]
    steps = np.hypot(*np.diff(p, axis=0).T)
    runs = _split(p, steps > LEG_GAP)
    beam_runs = _split(p, (np.diff(idx) > 1) | (steps > LEG_GAP))
    clusters = _split(p, steps > CLUSTER)
    out["runs"] = len(runs)
    out["beam runs"] = len(beam_runs)
    out["clusters"] = len(clusters)
    out["widths"] = [float(np.hypot(*(p[g[-1]] - p[g[0]]))) for g in runs]
    out["lateral extent"] = float(d * (scan.angles[idx[-1]] - scan.angles[idx[0]]))
    inner = np.arange(idx[0], idx[-1] + 1)
    inner = inner[~on[inner]]
    r = scan.ranges[inner]
    out["inner NaN"] = int(np.isnan(r).sum())
    out["inner 0"] = int((r == 0).sum())
    out["inner inf"] = int(np.isinf(r).sum())
    out["inner other"] = int(np.isfinite(r).sum() - (r == 0).sum())
    sides = []
    for j in (idx[0] - 1, idx[-1] + 1):
        if 0 <= j < len(scan.ranges):
            v = scan.ranges[j]
            sides.append("NaN" if np.isnan(v) else "0" if v == 0 else "inf" if np.isinf(v)
                         else "nearer" if v < d else "farther")
    out["sides"] = sides
    if runs:
        centres = np.array([p[g].mean(axis=0) for g in runs])
        rel = xy - centres
        j = int(np.argmin(np.hypot(*rel.T)))
        out["across"] = abs(float(rel[j] @ perp))
        out["behind"] = float(rel[j] @ los)
        # a run's range profile: its nearest return against its ends (a cylinder bulges)
        g = runs[j]
        rr = np.hypot(*p[g].T)
        out["bulge"] = float(0.5 * (rr[0] + rr[-1]) - rr.min())
    return out


# --------------------------------------------------------------------------------------------
# The bag
# --------------------------------------------------------------------------------------------


def _bag_poses(scans) -> np.ndarray:
    with Recording(BAG) as rec:
        odom = sorted(rec.read("/odom"), key=lambda o: o.stamp)
    stamps = np.array([o.stamp for o in odom])
    poses = np.array([[o.x, o.y, o.yaw] for o in odom])
    out = np.full((len(scans), 3), np.nan)
    for k, s in enumerate(scans):
        if stamps[0] - 0.1 <= s.stamp <= stamps[-1] + 0.1:
            robot = interpolate_poses(stamps, poses, s.stamp, tolerance=0.1, what="/odom")
            out[k] = compose(robot, LASER_ON_BASE)
    return out


def bag_sightings(scans, poses) -> list[Sighting]:
    """The annotated walking people, with their walking direction (the same fit over +-0.6 s
    as :func:`evgrid.scoring.label_walking`)."""
    ann = read_annotations(BAG)
    index = {s.stamp: k for k, s in enumerate(scans)}
    out = []
    for i in np.flatnonzero(ann.walking):
        st, pid = float(ann.stamps[i]), int(ann.ids[i])
        k = index[st]
        same = (ann.ids == pid) & (np.abs(ann.stamps - st) <= 0.6)
        v = np.array([np.polyfit(ann.stamps[same] - st, ann.world_xy[same, j], 1)[0]
                      for j in range(2)])
        yaw = poses[k, 2]
        c, s = math.cos(-yaw), math.sin(-yaw)
        h = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
        out.append(Sighting(k, pid, ann.laser_xy[i].copy(), h / np.hypot(*h)))
    return out


# --------------------------------------------------------------------------------------------
# People found on every scan: returns where other scans see through
# --------------------------------------------------------------------------------------------


def moving_returns(scans, poses, k: int, *, window: int = 4, margin: float = 0.3,
                   needed: int = 3) -> np.ndarray:
    """(N,) bool: the returns of scan ``k`` that at least ``needed`` of the scans within
    ``window`` before or after it see through (their beam at that bearing returns more than
    ``margin`` farther, or not at all while a surface at that range would return): the returns
    on things that moved, whatever the annotators looked at."""
    valid, pts = _points(scans[k])
    world = transform_points(poses[k], pts[valid])
    through = np.zeros(len(world), dtype=int)
    for j in range(max(0, k - window), min(len(scans), k + window + 1)):
        if j == k or not np.isfinite(poses[j]).all():
            continue
        scan = scans[j]
        local = transform_points(inverse(poses[j]), world)
        rng = np.hypot(*local.T)
        beam = np.rint((np.arctan2(local[:, 1], local[:, 0]) - scan.angle_min)
                       / scan.angle_increment).astype(int)
        inside = (beam >= 0) & (beam < len(scan.ranges))
        r = scan.ranges[np.clip(beam, 0, len(scan.ranges) - 1)]
        seen = inside & (np.isinf(r) | (np.isfinite(r) & (r > 0) & (r > rng + margin)))
        through += seen
    out = np.zeros(len(valid), dtype=bool)
    out[np.flatnonzero(valid)] = through >= needed
    return out


def found_people(scans, poses, *, skip=(), sector=SECTOR) -> list[Sighting]:
    """On every scan but those in ``skip``, the clusters of moving returns
    (:func:`moving_returns`, joined when within 0.6 m) of 3 or more returns, at most 0.8 m
    across, between 1 and 7.5 m and at bearings within ``sector`` (degrees), that a cluster of
    the scan before or after lies within 0.8 m of in the odometry frame (a person is seen on
    consecutive scans)."""
    centres = []
    for k in range(len(scans)):
        if not np.isfinite(poses[k]).all():
            centres.append(np.zeros((0, 2)))
            continue
        moving = moving_returns(scans, poses, k)
        _, pts = _points(scans[k])
        p = pts[moving]
        here = []
        if len(p):
            steps = np.hypot(*np.diff(p, axis=0).T)
            for g in np.split(np.arange(len(p)), np.flatnonzero(steps > 0.6) + 1):
                q = p[g]
                size = float(np.hypot(*(q.max(axis=0) - q.min(axis=0))))
                c = q.mean(axis=0)
                bearing = math.degrees(math.atan2(c[1], c[0]))
                if len(g) >= 3 and size <= 0.8 and SPAN[0] <= np.hypot(*c) <= SPAN[1] \
                        and sector[0] <= bearing <= sector[1]:
                    here.append(c)
        centres.append(np.array(here).reshape(-1, 2))
    out = []
    for k, here in enumerate(centres):
        for c in here:
            w = transform_points(poses[k], c[None])[0]
            linked = False
            for j in (k - 1, k + 1):
                if 0 <= j < len(scans) and len(centres[j]):
                    wj = transform_points(poses[j], centres[j])
                    linked |= bool((np.hypot(*(wj - w).T) <= 0.8).any())
            if linked and k not in skip:
                out.append(Sighting(k, -1, c, None, source="found"))
    return out


def other_scans(scans, poses, annotated: list[Sighting]) -> str:
    """What :func:`found_people` finds: on the annotated scans, against the annotations; on the
    other scans, how many candidates have no leg-sized run (returns at most 5 cm apart, at most
    0.2 m end to end) or a run longer than 0.25 m within 0.4 m (a wall's end, which slides along
    the wall as the robot drives by and looks moving), and the legs of the rest."""
    from score_moving import read_annotations

    ann = read_annotations(BAG)
    index = {s.stamp: k for k, s in enumerate(scans)}
    marked: dict[int, list] = {}
    for stamp, xy in zip(ann.stamps, ann.laser_xy):
        marked.setdefault(index[float(stamp)], []).append(xy)
    every = found_people(scans, poses)
    on_marked = [f for f in every if f.k in marked]
    near = sum(bool((np.hypot(*(np.array(marked[f.k]) - f.xy).T) <= 0.75).any())
               for f in on_marked)
    other = [f for f in every if f.k not in marked]
    rest = []
    for f in other:
        widths = [float(np.hypot(*(r[-1] - r[0]))) for r in _runs_near(scans[f.k], f.xy)]
        if widths and max(widths) <= 0.25 and min(widths) <= 0.2:
            f.stats = leg_statistics(scans[f.k], f.xy, None)
            rest.append(f)
    single = np.mean([f.stats["runs"] == 1 for f in rest]) if rest else float("nan")
    return (f"moving returns (found_people, the annotators' sector {SECTOR[0]:.0f}..{SECTOR[1]:.0f}"
            f" deg): on the {len(marked)} annotated scans {len(on_marked)} candidates, {near} "
            f"within 0.75 m of an annotation; on the other {len(scans) - len(marked)} scans "
            f"{len(other)} candidates, {len(other) - len(rest)} without a leg-sized run or with "
            f"a run longer than 0.25 m (walls' ends), the other {len(rest)} on "
            f"{len({f.k for f in rest})} scans: one run in {single:.2f} of them, "
            f"{_median([f.stats['returns'] for f in rest], 1, 0)} returns, at "
            f"{_median([f.stats['distance'] for f in rest])} m")


# --------------------------------------------------------------------------------------------
# The simulation
# --------------------------------------------------------------------------------------------


def sim_sightings(run: MovingRun) -> list[Sighting]:
    out = []
    laser = run.scenario.laser
    for k, truth in enumerate(run.people):
        distance = np.hypot(*truth.sensor.T)
        keep = truth.visible(3) & truth.walking & (distance >= SPAN[0]) & (distance <= SPAN[1])
        stamp = run.scans[k].stamp
        to_laser = inverse(run.laser_poses[k])
        for i in np.flatnonzero(keep):
            person = run.scenario.people[i]
            t = stamp + 0.5 * laser.time_increment * laser.n_beams
            a, b = person.positions(t - 0.05), person.positions(t + 0.05)
            v = transform_points(to_laser, np.array([b])) - transform_points(to_laser,
                                                                              np.array([a]))
            legs = transform_points(to_laser, person.legs(np.array([t]))[0])
            out.append(Sighting(k, int(i), truth.sensor[i].copy(), v[0] / np.hypot(*v[0]),
                                legs=legs, source="truth"))
    return out


def _runs_near(scan, xy: np.ndarray, near: float = NEAR) -> list[np.ndarray]:
    """The runs (:data:`LEG_GAP`) of the returns within ``near`` of ``xy``: (n, 2) points."""
    valid, pts = _points(scan)
    p = pts[valid & (np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1]) <= near)]
    if len(p) < 2:
        return []
    return [p[g] for g in _split(p, np.hypot(*np.diff(p, axis=0).T) > LEG_GAP)]


def leg_moves(scans, poses, sightings: list[Sighting]) -> np.ndarray:
    """Per run seen on a person: how far (fixed frame of ``poses``) it lies from the nearest run
    within 0.9 m of the person on the scan before: a leg in stance hardly moves, a swinging leg
    moves far, and a jump of a step (0.35 m or more) is another leg seen in its place."""
    out = []
    for s in sightings:
        if s.k == 0 or not np.isfinite(poses[s.k - 1:s.k + 1]).all():
            continue
        here = [transform_points(poses[s.k], r.mean(axis=0)[None])[0]
                for r in _runs_near(scans[s.k], s.xy)]
        world = transform_points(poses[s.k], s.xy[None])
        before_xy = transform_points(inverse(poses[s.k - 1]), world)[0]
        before = [transform_points(poses[s.k - 1], r.mean(axis=0)[None])[0]
                  for r in _runs_near(scans[s.k - 1], before_xy, 0.9)]
        if before:
            b = np.array(before)
            out += [float(np.hypot(*(b - c).T).min()) for c in here]
    return np.array(out)


def spans_bag(poses, sightings: list[Sighting]) -> list[list[tuple[int, np.ndarray]]]:
    """Each annotated walker from its first annotation to its last, scan by scan: ``(k, xy)``
    with ``xy`` in the laser frame, interpolated in the odometry frame between annotations (as
    :func:`sequences` does)."""
    out = []
    for pid in sorted({s.person for s in sightings}):
        mine = sorted((s for s in sightings if s.person == pid), key=lambda s: s.k)
        ks = np.array([s.k for s in mine])
        world = np.array([transform_points(poses[s.k], s.xy[None])[0] for s in mine])
        span = []
        for k in range(ks[0], ks[-1] + 1):
            w = np.array([np.interp(k, ks, world[:, 0]), np.interp(k, ks, world[:, 1])])
            span.append((k, transform_points(inverse(poses[k]), w[None])[0]))
        out.append(span)
    return out


def spans_sim(run: MovingRun, sightings: list[Sighting]) -> list[list[tuple[int, np.ndarray]]]:
    """The same for the simulation's walkers: from a walking sighting (:func:`sim_sightings`) to
    the last one before a gap of more than 10 scans, the truth's place at every scan."""
    out = []
    for pid in sorted({s.person for s in sightings}):
        ks = sorted(s.k for s in sightings if s.person == pid)
        for group in np.split(np.array(ks), np.flatnonzero(np.diff(ks) > 10) + 1):
            out.append([(k, run.people[k].sensor[pid].copy())
                        for k in range(group[0], group[-1] + 1)])
    return out


def visibility(scans, spans: list[list[tuple[int, np.ndarray]]], near: float = 3.0) -> dict:
    """Over the walkers' spans (:func:`spans_bag`, :func:`spans_sim`): the share of scans that
    show a leg-sized run within 0.4 m of the walker (within ``near`` metres of the laser and
    beyond), the transitions between seen and lost scans (the scan transitioned into within or
    beyond ``near``), and what the beams within 0.15 m across a lost walker returned (nearer
    than the walker by more than 0.3 m: hidden; within 0.3 m; farther; NaN; +inf)."""
    seen = {"within": [], "beyond": []}
    moves = {"within": np.zeros((2, 2), int), "beyond": np.zeros((2, 2), int)}
    beams = dict.fromkeys(("nearer", "at the walker", "farther", "NaN", "inf"), 0)
    for span in spans:
        before = None
        for k, xy in span:
            d = float(np.hypot(*xy))
            side = "within" if d < near else "beyond"
            shown = len(_runs_near(scans[k], xy)) > 0
            seen[side].append(shown)
            if before is not None:
                moves[side][int(before), int(shown)] += 1
            before = shown
            if not shown:
                scan = scans[k]
                b = math.atan2(xy[1], xy[0])
                r = scan.ranges[np.abs(scan.angles - b) <= math.atan2(0.15, d)]
                f = r[np.isfinite(r)]
                beams["NaN"] += int(np.isnan(r).sum())
                beams["inf"] += int(np.isinf(r).sum())
                beams["nearer"] += int((f < d - 0.3).sum())
                beams["farther"] += int((f > d + 0.3).sum())
                beams["at the walker"] += int((np.abs(f - d) <= 0.3).sum())
    every = seen["within"] + seen["beyond"]
    return {"seen": float(np.mean(every)) if every else float("nan"), "scans": len(every),
            "seen within": float(np.mean(seen["within"])) if seen["within"] else float("nan"),
            "seen beyond": float(np.mean(seen["beyond"])) if seen["beyond"] else float("nan"),
            "moves": moves, "beams": beams}


def visibility_rows(v: dict) -> dict[str, str]:
    def lost(m: np.ndarray, after: int) -> str:
        n = int(m[after].sum())
        return f"{m[after, 0] / n:.2f} ({n})" if n else "–"

    return {
        "walker's scans showing a leg (first to last sighting): all / within 3 m / beyond (scans)":
            f"{v['seen']:.2f} / {v['seen within']:.2f} / {v['seen beyond']:.2f} ({v['scans']})",
        "a scan loses the walker after a scan that showed it: within 3 m / beyond":
            f"{lost(v['moves']['within'], 1)} / {lost(v['moves']['beyond'], 1)}",
        "... after one that lost it: within 3 m / beyond":
            f"{lost(v['moves']['within'], 0)} / {lost(v['moves']['beyond'], 0)}",
        "beams within 0.15 m across a lost walker: nearer / at it / farther / NaN / inf":
            " / ".join(str(v["beams"][k]) for k in ("nearer", "at the walker", "farther", "NaN",
                                                     "inf")),
    }


def swinging_runs(run: MovingRun, sightings: list[Sighting]) -> float:
    """The share of the runs seen on the simulated walkers that lie on a swinging leg."""
    laser = run.scenario.laser
    swung = []
    for s in sightings:
        person = run.scenario.people[s.person]
        t = np.array([run.scans[s.k].stamp + 0.5 * laser.time_increment * laser.n_beams])
        legs, swinging = person.legs(t)[0], person.swinging(t)[0]
        for r in _runs_near(run.scans[s.k], s.xy):
            c = transform_points(run.laser_poses[s.k], r.mean(axis=0)[None])[0]
            swung.append(bool(swinging[int(np.argmin(np.hypot(*(legs - c).T)))]))
    return float(np.mean(swung)) if swung else float("nan")


def nan_near(scans, sightings: list[Sighting], half: float = 0.15, *, later: int = 0) -> float:
    """Of the beams without a return (outside the never-returning sectors) within ``half``
    metres across the line of sight of each person, the share that are NaN; ``later``: the
    same beams ``later`` scans on (where the person no longer is)."""
    never = ~np.array([s.returns() for s in scans]).any(axis=0)
    nan = none = 0
    for s in sightings:
        scan = scans[(s.k + later) % len(scans)]
        d, b = float(np.hypot(*s.xy)), math.atan2(s.xy[1], s.xy[0])
        r = scan.ranges[(np.abs(scan.angles - b) <= math.atan2(half, d)) & ~never]
        nan += int(np.isnan(r).sum())
        none += int((np.isnan(r) | np.isinf(r)).sum())
    return nan / none if none else float("nan")


# --------------------------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------------------------


def nan_by_gap(scans) -> dict[str, float]:
    """Of the beams without a return outside the never-returning sectors, the share that are
    NaN, by how many beams away the scan's nearest return is (1-3, 4-10, more) and, 1-3 beams
    from one, by that return's range (below 3 m, 3-8 m, 8 m or more): the laser's NaN lies
    beside near returns (:meth:`evgrid.sim.moving.MovingLaser.nan_probability` models it)."""
    never = ~np.array([s.returns() for s in scans]).any(axis=0)
    gaps, near, nan = [], [], []
    for scan in scans:
        valid = scan.returns()
        returned = np.flatnonzero(valid)
        none = ~valid & ~never
        if not none.any():
            continue
        index = np.flatnonzero(none)
        if len(returned):
            j = np.searchsorted(returned, index)
            before = returned[np.clip(j - 1, 0, len(returned) - 1)]
            after = returned[np.clip(j, 0, len(returned) - 1)]
            nearest = np.where(np.abs(index - before) <= np.abs(after - index), before, after)
            gaps.append(np.abs(index - nearest))
            near.append(scan.ranges[nearest])
        else:
            gaps.append(np.full(len(index), len(valid)))
            near.append(np.full(len(index), np.inf))
        nan.append(np.isnan(scan.ranges[index]))
    g, r, y = np.concatenate(gaps), np.concatenate(near), np.concatenate(nan)

    def share(mask) -> float:
        return float(y[mask].mean()) if mask.any() else float("nan")

    beside = g <= 3
    return {"1-3": share(beside), "4-10": share((g > 3) & (g <= 10)), ">10": share(g > 10),
            "< 3 m": share(beside & (r < 3)), "3-8 m": share(beside & (r >= 3) & (r < 8)),
            ">= 8 m": share(beside & (r >= 8))}


def laser_rows(scans) -> dict[str, str]:
    """The whole recording's invalid values outside the never-returning sectors, and its range
    noise (the spread of second differences of consecutive returns, on smooth surfaces)."""
    r = np.array([s.ranges for s in scans])
    never = ~np.array([s.returns() for s in scans]).any(axis=0)
    out = r[:, ~never]
    below = np.isfinite(out) & (out > 0) & (out < scans[0].range_min)
    second = []
    for s in scans:
        v = np.where(s.returns(), s.ranges, np.nan)
        d2 = v[:-2] - 2 * v[1:-1] + v[2:]
        second.append(d2[np.isfinite(d2) & (np.abs(d2) < 0.05)])
    d2 = np.concatenate(second)
    noise = 1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6)
    nan = nan_by_gap(scans)
    return {"NaN share of the beams without a return, 1-3 / 4-10 / > 10 beams from the scan's "
            "nearest return": f"{nan['1-3']:.3f} / {nan['4-10']:.3f} / {nan['>10']:.3f}",
            "... 1-3 beams from a return at < 3 / 3-8 / >= 8 m": (
                f"{nan['< 3 m']:.3f} / {nan['3-8 m']:.3f} / {nan['>= 8 m']:.3f}"),
            "beams outside the never-return sectors: NaN / 0 / below range_min / inf": (
                f"{np.isnan(out).mean():.3f} / {(out == 0).mean():.3f} / {below.mean():.3f} / "
                f"{np.isinf(out).mean():.3f}"),
            "range noise (robust, from second differences), mm": f"{noise * 1000:.1f}"}


def moves_row(moves: np.ndarray) -> str:
    bins = (0.0, 0.05, 0.10, 0.35, np.inf)
    h = np.histogram(moves, bins)[0] / max(len(moves), 1)
    return " / ".join(f"{v:.2f}" for v in h) + f" ({len(moves)})"


def _share(values, test) -> str:
    values = [v for v in values if v is not None]
    if not values:
        return "–"
    return f"{np.mean([bool(test(v)) for v in values]):.2f}"


def _median(values, scale=1.0, digits=2) -> str:
    values = np.array([v for v in values if v is not None], dtype=float)
    if values.size == 0:
        return "–"
    p10, p50, p90 = np.percentile(values * scale, [10, 50, 90])
    return f"{p50:.{digits}f} ({p10:.{digits}f}-{p90:.{digits}f})"


def summary(sightings: list[Sighting]) -> dict[str, str]:
    s = [x.stats for x in sightings if x.stats.get("returns", 0) >= 2]
    get = lambda key: [x.get(key) for x in s]  # noqa: E731
    rows = {
        "sightings (2 or more returns)": str(len(s)),
        "distance, m": _median(get("distance")),
        "beam spacing there, cm": _median(get("spacing"), 100, 1),
        "returns within 0.4 m": _median(get("returns"), 1, 0),
        "one run (5 cm, stepping over beams without a return)": _share(get("runs"),
                                                                       lambda v: v == 1),
        "two runs or more": _share(get("runs"), lambda v: v >= 2),
        "one run of consecutive beams": _share(get("beam runs"), lambda v: v == 1),
        "one cluster (0.13 m)": _share(get("clusters"), lambda v: v == 1),
        "a run's width, cm": _median([w for x in s for w in x.get("widths", [])], 100, 1),
        "lateral extent (first to last return), cm": _median(get("lateral extent"), 100, 1),
        "a run's bulge (ends against nearest return), cm": _median(get("bulge"), 100, 1),
        "beams without a return inside the person (NaN / 0 / inf)": (
            f"{np.mean(get('inner NaN')):.2f} / {np.mean(get('inner 0')):.2f} / "
            f"{np.mean(get('inner inf')):.2f}"),
        "sightings with NaN or 0 inside": _share(
            [x["inner NaN"] + x["inner 0"] for x in s], lambda v: v > 0),
        "beam beside the person: NaN / 0 / inf / nearer / farther": " / ".join(
            f"{np.mean([side == kind for x in s for side in x.get('sides', [])]):.2f}"
            for kind in ("NaN", "0", "inf", "nearer", "farther")),
        "person across the line of sight from its nearest run, cm": _median(get("across"),
                                                                            100, 1),
        "person behind its nearest run, cm": _median(get("behind"), 100, 1),
    }
    aspect = [x for x in s if "aspect" in x]
    if aspect:
        rows["walking along the line of sight (|cos| >= 0.7): share"] = _share(
            get("aspect"), lambda v: v >= 0.7)
        for name, test in (("along (|cos| >= 0.7)", lambda v: v >= 0.7),
                           ("across (|cos| < 0.7)", lambda v: v < 0.7)):
            sel = [x for x in aspect if test(x["aspect"])]
            rows[f"one run, walking {name}"] = (
                f"{_share([x['runs'] for x in sel], lambda v: v == 1)} of {len(sel)}")
    for name, lo, hi in (("1-3 m", 1.0, 3.0), ("3-7.5 m", 3.0, 7.5)):
        sel = [x for x in s if lo <= x["distance"] < hi]
        rows[f"one run at {name}"] = f"{_share([x['runs'] for x in sel], lambda v: v == 1)} " \
                                     f"of {len(sel)}"
    if any("hidden" in x for x in s):
        rows["truth: far leg at least half hidden behind the near one"] = _share(
            get("hidden"), lambda v: v >= 0.5)
        rows["truth: legs apart across the line of sight, cm"] = _median(get("true across"),
                                                                          100, 1)
        rows["truth: legs' edge-to-edge gap across the line of sight, cm"] = _median(
            get("true gap"), 100, 1)
        rows["truth: one run where the far leg is not hidden (< 0.5)"] = _share(
            [x["runs"] for x in s if x["hidden"] < 0.5], lambda v: v == 1)
    return rows


def table(columns: dict[str, dict[str, str]]) -> str:
    keys = list(dict.fromkeys(k for c in columns.values() for k in c))
    lines = ["| statistic | " + " | ".join(columns) + " |",
             "|---|" + "---|" * len(columns)]
    for key in keys:
        lines.append(f"| {key} | " + " | ".join(c.get(key, "–") for c in columns.values())
                     + " |")
    return "\n".join(lines)


def sequences(scans, poses, sightings: list[Sighting]) -> str:
    """Each annotated person scan by scan from the first annotation to the last (the body
    interpolated in the odometry frame between annotations): the runs within 0.4 m and how far
    each moved since the scan before (cm; ``*`` annotated scans)."""
    lines = []
    pids = sorted({s.person for s in sightings})
    for pid, span in zip(pids, spans_bag(poses, sightings)):
        mine = sorted((s for s in sightings if s.person == pid), key=lambda s: s.k)
        ks = {s.k for s in mine}
        cells = []
        for k, xy in span:
            moves = leg_moves(scans, poses, [Sighting(k, pid, xy, None)])
            runs = len(_runs_near(scans[k], xy))
            mark = "*" if k in ks else ""
            cells.append(f"{k}{mark}:{runs}" + (f"[{','.join(f'{m * 100:.0f}' for m in moves)}]"
                                               if len(moves) else ""))
        lines.append(f"person {pid} ({mine[0].stats['distance']:.1f} to "
                     f"{mine[-1].stats['distance']:.1f} m): " + " ".join(cells))
    return "\n".join(lines)


STEP = 0.35  # m: a run's move since the scan before of this much or more is a step (a new foot)


def sequence_moves(scans, poses, sightings: list[Sighting]) -> np.ndarray:
    """The moves (:func:`leg_moves`) of each annotated person's runs on every scan from the
    person's first annotation to the last (the body interpolated in the odometry frame between
    annotations, as :func:`sequences` does)."""
    out: list[float] = []
    for pid in sorted({s.person for s in sightings}):
        mine = sorted((s for s in sightings if s.person == pid), key=lambda s: s.k)
        ks = np.array([s.k for s in mine])
        world = np.array([transform_points(poses[s.k], s.xy[None])[0] for s in mine])
        for k in range(ks[0], ks[-1] + 1):
            w = np.array([np.interp(k, ks, world[:, 0]), np.interp(k, ks, world[:, 1])])
            xy = transform_points(inverse(poses[k]), w[None])[0]
            out += list(leg_moves(scans, poses, [Sighting(k, pid, xy, None)]))
    return np.array(out)


def person_offsets(person, speed: float = 1.3, seconds: float = 60.0) -> np.ndarray:
    """Along the walking direction, where the simulated ``person``'s leg in stance lies from
    the body (metres, sampled every millisecond while walking straight at ``speed``): in double
    support the leg placed last (the one seen next)."""
    from evgrid.sim.scene import Track

    walker = dataclasses.replace(person, track=Track(
        np.array([0.0, seconds]), np.array([[0.0, 0.0, 0.0], [speed * seconds, 0.0, 0.0]])))
    t = np.arange(5.0, seconds - 5.0, 1e-3)
    legs, swing = walker.legs(t), walker.swinging(t)
    along = legs[..., 0] - walker.positions(t)[:, :1]
    return np.where(~swing, along, -np.inf).max(axis=1)


def steps_report(scans, poses, annotated: list[Sighting], people) -> str:
    moves = sequence_moves(scans, poses, annotated)
    steps, others = moves[moves >= STEP], moves[moves < STEP]
    lines = [f"bag: runs' moves scan by scan between a person's annotations: {len(moves)}; "
             f"steps (>= {STEP * 100:.0f} cm): {len(steps)}, median {np.median(steps):.2f} m "
             f"(10-90 %: {np.percentile(steps, 10):.2f}-{np.percentile(steps, 90):.2f}), mean "
             f"{steps.mean():.2f} m; the other moves' median {np.median(others):.2f} m"]
    for speed in (1.1, 1.5):
        offsets = person_offsets(people[0], speed)
        spread = offsets.std()
        lines.append(f"simulation (Person model, {speed} m/s): the stance leg's offset from the "
                     f"body along the walk spans {np.ptp(offsets):.3f} m, standard deviation "
                     f"{spread:.4f} m (sqrt(12) of it: {math.sqrt(12) * spread:.3f} m)")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds simulated (default: one lap)")
    parser.add_argument("--steps", action="store_true",
                        help="print only the length of a walker's step (bag; Person model)")
    parser.add_argument("--sequences", action="store_true",
                        help="print each annotated person's runs scan by scan")
    parser.add_argument("--person", action="append", metavar="FIELD=VALUE",
                        help="change a field of every simulated Person (repeatable), e.g. "
                        "leg_spread=0")
    args = parser.parse_args(argv)
    changes = person_changes(args.person)

    with Recording(BAG) as rec:
        scans = sorted(rec.read("/scan"), key=lambda s: s.stamp)
    poses = _bag_poses(scans)
    annotated = bag_sightings(scans, poses)
    if args.steps:
        people = moving_scenario(seed=args.seed).people
        if changes:
            people = tuple(dataclasses.replace(p, **changes) for p in people)
        print(steps_report(scans, poses, annotated, people))
        return 0
    for s in annotated:
        s.stats = leg_statistics(scans[s.k], s.xy, s.heading)
    columns = {"bag, annotated": summary(annotated)}
    extra = {"bag, annotated": {
        "a run's move since the scan before: < 5 / 5-10 / 10-35 / >= 35 cm (runs)":
            moves_row(leg_moves(scans, poses, annotated)),
        "NaN share of the beams without a return within 0.15 m across": (
            f"{nan_near(scans, annotated):.2f} (the same beams 60 scans later: "
            f"{nan_near(scans, annotated, later=60):.2f})")}}
    extra["bag, annotated"].update(laser_rows(scans))
    extra["bag, annotated"].update(visibility_rows(visibility(scans,
                                                              spans_bag(poses, annotated))))
    found_lines = other_scans(scans, poses, annotated)

    scenario = moving_scenario(seed=args.seed, duration=args.duration)
    if changes:
        scenario = dataclasses.replace(scenario, people=tuple(
            dataclasses.replace(p, **changes) for p in scenario.people))
    every_leg = dataclasses.replace(scenario, people=tuple(
        dataclasses.replace(p, swing_returns=1.0) for p in scenario.people))
    for name, sc in (("simulation", scenario),
                     ("simulation, swinging legs returning (swing_returns=1)", every_leg)):
        run = simulate_moving(sc, seed=args.seed)
        truth = sim_sightings(run)
        radius = run.scenario.people[0].leg_radius
        for s in truth:
            s.stats = leg_statistics(run.scans[s.k], s.xy, s.heading, s.legs, radius)
        columns[name] = summary(truth)
        # the scans placed from the odometry as the bag's are (evgrid run --odom)
        placed, _ = _placed(Inputs(
            "sim", list(run.scans), Odometry("/odom", run.odometry_stamps, run.odometry_poses,
                                             "odom", "base_link"),
            SensorSpec("/scan", frame="laser", extrinsic=run.extrinsic), "laser", {}, {}, {}))
        extra[name] = {
            "a run's move since the scan before: < 5 / 5-10 / 10-35 / >= 35 cm (runs)":
                moves_row(leg_moves(list(run.scans), placed, truth)),
            "... on the true poses (simulation)":
                moves_row(leg_moves(list(run.scans), run.laser_poses, truth)),
            "NaN share of the beams without a return within 0.15 m across": (
                f"{nan_near(list(run.scans), truth):.2f} (the same beams 60 scans later: "
                f"{nan_near(list(run.scans), truth, later=60):.2f})"),
            "truth: runs seen on a swinging leg": f"{swinging_runs(run, truth):.2f}"}
        extra[name].update(laser_rows(list(run.scans)))
        extra[name].update(visibility_rows(visibility(list(run.scans),
                                                      spans_sim(run, truth))))
    for name, rows in extra.items():
        columns[name].update(rows)
    print(table(columns))
    print()
    print(found_lines)
    if args.sequences:
        print()
        print(sequences(scans, poses, annotated))
    return 0


if __name__ == "__main__":
    sys.exit(main())
