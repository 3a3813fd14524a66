"""Why standing people are flagged on the simulated moving robot: ``python docs/flag_causes.py``.

For every recently occupied cell within 0.5 m of a standing person (who must never be flagged),
it looks one step back: the posterior state and the sensor grid of that cell, and, in the last
three scans, the latest scan whose own grid marked the cell free, and the beams of that scan
whose free segment crossed the cell (a beam with a return, one in a sector that never returns,
or one that dropped out). It prints the counts by cause.

    python docs/flag_causes.py [--config NAME] [--set FIELD=VALUE ...] [--seed S]

``--config`` is a configuration of :data:`evgrid.sim.moving_eval.CONFIGS` (default ``defaults,
true poses``); ``--set`` overrides a :class:`~evgrid.pipeline.PipelineParams` field (a Python
literal, ``None`` or ``inf``), for example ``--set silent_turn=None --set dropout_gap=0`` for the
laser model before those two.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import math
import sys
from collections import Counter

import numpy as np

from evgrid import sim
from evgrid.pipeline import PipelineParams
from evgrid.sensors import SilentBeams, scan_to_grid
from evgrid.sim import moving_eval
from evgrid.streams import SensorSpec
from evgrid.transforms import compose, inverse, transform_points


def _beams_crossing(run, k, pose, end_pose, cell_xy, resolution):
    """Indices of the beams of scan ``k`` (cast from ``pose`` .. ``end_pose``) whose free segment
    (to the return, or 8 m without one) crosses the cell square around ``cell_xy``, sampled."""
    scan = run.scans[k]
    n = scan.n_beams
    f = np.arange(n) / (n - 1)
    turn = math.remainder(end_pose[2] - pose[2], 2 * math.pi)
    ox = pose[0] + f * (end_pose[0] - pose[0])
    oy = pose[1] + f * (end_pose[1] - pose[1])
    heading = pose[2] + f * turn + scan.angles
    r = scan.ranges
    returned = scan.returns()
    length = np.where(returned, r, np.where(np.isinf(r), 8.0, np.nan))
    t = np.linspace(0.0, 1.0, 2000)[None, :]
    px = ox[:, None] + t * (length * np.cos(heading))[:, None]
    py = oy[:, None] + t * (length * np.sin(heading))[:, None]
    half = resolution / 2
    inside = (np.abs(px - cell_xy[0]) < half) & (np.abs(py - cell_xy[1]) < half)
    crossing = inside.any(axis=1) & np.isfinite(length)
    return np.flatnonzero(crossing), returned


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="defaults, true poses")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.set:
        name, _, text = item.partition("=")
        overrides[name] = math.inf if text == "inf" else ast.literal_eval(text)
    cfg = moving_eval.config(args.config)
    cfg = dataclasses.replace(cfg, pipeline={**cfg.pipeline, **overrides})
    run = sim.simulate_moving(sim.moving_scenario(seed=args.seed), seed=args.seed)
    laser = run.scenario.laser
    never = laser.never_returns(laser.angles())
    people = run.scenario.people
    standing = [i for i, p in enumerate(people) if not np.ptp(p.track.poses[:, :2], axis=0).any()]
    params = PipelineParams((SensorSpec("/scan", frame="laser", extrinsic=run.extrinsic),),
                            **dict(cfg.pipeline))
    silent = (SilentBeams(params.silent_window, turn=params.silent_turn)
              if params.silent_window is not None or params.silent_turn is not None else None)
    _, end_poses = moving_eval.scan_poses(run, cfg)
    history: dict[int, tuple] = {}
    causes: Counter = Counter()
    before: Counter = Counter()

    def on_step(name, k, out, recently_occupied, pose):
        geometry = out.geometry
        to_fixed = compose(pose, inverse(run.laser_poses[k]))
        rows, cols = np.nonzero(recently_occupied)
        for person in standing:
            if rows.size == 0:
                break
            where = transform_points(to_fixed, run.people[k].world[person][None])[0]
            x, y = geometry.cell_to_world(rows, cols)
            for r, c in zip(*(a[np.hypot(x - where[0], y - where[1]) < 0.5] for a in (rows,
                                                                                        cols))):
                cell = geometry.cell_to_world(r, c)
                if k - 1 in history:
                    g1, state1, grid1, _, _, _ = history[k - 1]
                    r1, c1 = g1.world_to_cell(*cell)
                    before[("state", int(state1[r1, c1]), "sensor grid", int(grid1[r1, c1]))] += 1
                cause = "not freed by any of the last 3 scans"
                for back in (1, 2, 3):
                    if k - back not in history:
                        break
                    g, _, _, raw, p, e = history[k - back]
                    rr, cc = g.world_to_cell(*cell)
                    if raw[rr, cc] == 0:
                        beams, returned = _beams_crossing(run, k - back, p, e, cell,
                                                          g.resolution)
                        kinds = sorted({"a beam with a return" if returned[b] else
                                        "a never-return sector" if never[b] else "a dropout"
                                        for b in beams})
                        cause = "freed by " + " + ".join(kinds) if kinds else "freed (unresolved)"
                        break
                causes[cause] += 1
        mask = silent.update(run.scans[k], heading=pose[2]) if silent is not None else None
        end = end_poses[k] if params.deskew else None
        raw = scan_to_grid(run.scans[k], geometry, pose, max_range=params.max_range,
                           no_return=params.no_return, no_return_range=params.no_return_range,
                           silent=mask, dropout_gap=params.dropout_gap,
                           hit_margin=params.hit_margin, grazing_angle=params.grazing_angle,
                           end_pose=end)
        history[k] = (geometry, out.state.copy(), out.sensor_grids[0].copy(), raw, pose, end
                      if end is not None else pose)
        history.pop(k - 4, None)

    score = moving_eval.run_config(run, cfg, on_step=on_step)
    p = score.people
    print(f"{args.config} {overrides or ''}: recall {p.recall:.3f}, {p.false_per_scan:.2f} false "
          f"per scan, {p.near_standing} detections near standing people, "
          f"{score.static_per_step:.2f} objects per step on static structure")
    total = sum(causes.values())
    print(f"{total} recently occupied cells within 0.5 m of a standing person")
    print("one step before (state -1 unknown, 0 free, 1 occupied; sensor grid -1/0/100):")
    for key, count in before.most_common():
        print(f"  {key[1]:>2} / {key[3]:>3}: {count}")
    print("the latest of the last 3 scans that marked the cell free:")
    for cause, count in causes.most_common():
        print(f"  {cause}: {count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
