"""Soak: the detector for many steps, the node under a flood of malformed messages, the algebra's
input checks (issue 10).

::

    python benchmarks/soak.py [--steps 100000] [--graded-steps N] [--side 512]
                              [--full-check-every 10] [--sample-cells 1024]
                              [--malformed 10000] [--out FILE]

1. ``--steps`` steps of :class:`evgrid.DynamicGridDetector` at ``side``² cells, categorical and
   graded decision, two sensors, on a scene of moving and flickering objects. The stored
   posterior's masses must sum to 1 within 1e-12: after every graded step on ``--sample-cells``
   cells drawn at random once (every step), and on every cell after every ``--full-check-every``
   th graded step (default 10) and every 100th categorical one (its posterior is one-hot, built
   from the state on each read). A full check costs about as much as a graded step (NumPy reads
   the (H, W, 4) posterior and sums its trailing axis of 4), so checking every cell after every
   step doubled the soak's time; the time spent checking is reported apart from the steps'.
   Resident memory (``/proc/self/statm``) is read every step; the first and last 10 % of the
   steps are reported, so a leak shows as a difference.
2. ``--malformed`` malformed LaserScans into :class:`evgrid.ros.node.EvgridNode` (in this
   process, through its subscription callback), then valid scans: the node must still process
   them. Its counters are reported. Needs the ``ros`` extra; skipped without it.
3. The cost of ``check=True`` against ``check=False`` in the public algebra at ``side``² cells.

Results go to stdout and, as JSON, to ``--out`` (default ``benchmarks/SOAK.json``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

import evgrid  # noqa: E402
from evgrid import DetectorParams, DynamicGridDetector  # noqa: E402

PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096
SUM_TOLERANCE = 1e-12


def rss_bytes() -> int:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * PAGE


def scene(side: int, period: int, seed: int = 0) -> list[list[np.ndarray]]:
    """``period`` steps of two sensors' OccupancyGrid values: walls, movers, a blind region."""
    rng = np.random.default_rng(seed)
    base = np.zeros((side, side), np.int8)
    base[:4], base[-4:], base[:, :4], base[:, -4:] = 100, 100, 100, 100
    base[rng.random((side, side)) < 0.002] = 100
    camera_blind = np.zeros((side, side), bool)
    camera_blind[:, int(side * 0.8):] = True
    movers = rng.integers(8, side - 24, size=(12, 2))
    velocity = rng.integers(-3, 4, size=(12, 2))
    frames = []
    for k in range(period):
        laser = base.copy()
        for (r, c), (vr, vc) in zip(movers, velocity):
            rr = int(8 + (r + vr * k) % (side - 32))
            cc = int(8 + (c + vc * k) % (side - 32))
            laser[rr:rr + 8, cc:cc + 8] = 100
        laser[rng.random((side, side)) < 0.01] = -1  # dropouts
        camera = laser.copy()
        camera[camera_blind] = -1
        flicker = rng.random((side, side)) < 0.001
        camera[flicker] = 100 - camera[flicker].clip(0, 100)
        frames.append([laser, camera])
    return frames


def _worst_sum_error(masses: np.ndarray) -> float:
    """max |sum of masses - 1| over the cells of an (..., 2**n) mass array."""
    total = masses[..., 0].copy()
    for k in range(1, masses.shape[-1]):
        total += masses[..., k]
    total -= 1.0
    worst = float(np.abs(total).max()) if total.size else 0.0
    return worst if worst == worst else math.inf  # a NaN mass fails the check


def soak_detector(decision: str, steps: int, side: int, *, full_every: int = 10,
                  sample_cells: int = 1024, progress: int = 10_000) -> dict:
    frames = scene(side, period=97 if decision == "categorical" else 8)
    if decision == "graded":  # float masses (eq. 5): the fused graded kernel, as in run.py
        from evgrid.sensors import occupancy_to_masses

        frames = [[occupancy_to_masses(g, 0.05) for g in pair] for pair in frames]
    det = DynamicGridDetector(DetectorParams(alpha_sensors=(0.05, 0.05), decision=decision))
    rss = np.empty(steps, np.int64)
    worst_full = worst_sample = 0.0
    full_checks = sample_checks = 0
    flagged = 0
    graded = decision == "graded"
    every = full_every if graded else 100
    cells = np.random.default_rng(7).choice(side * side, size=min(sample_cells, side * side),
                                            replace=False)
    rows, cols = np.divmod(cells, side)
    step_s = check_s = 0.0
    start = time.perf_counter()
    for k in range(steps):
        t0 = time.perf_counter()
        res = det.step(frames[k % len(frames)])
        flagged += int(np.count_nonzero(res.dynamic))
        t1 = time.perf_counter()
        if graded:  # the stored posterior, the next step's prior, on the sampled cells
            worst_sample = max(worst_sample, _worst_sum_error(det.posterior[rows, cols]))
            sample_checks += 1
        if k % every == 0 or k == steps - 1:
            worst_full = max(worst_full, _worst_sum_error(det.posterior))
            full_checks += 1
        t2 = time.perf_counter()
        step_s += t1 - t0
        check_s += t2 - t1
        del res
        rss[k] = rss_bytes()
        if progress and (k + 1) % progress == 0:
            print(f"{decision}: {k + 1} steps, {time.perf_counter() - start:.0f} s, "
                  f"RSS {rss[k] / 1e6:.1f} MB, worst |sum - 1| {max(worst_full, worst_sample):.1e}",
                  flush=True)
    elapsed = time.perf_counter() - start
    tenth = max(1, steps // 10)
    first, last = rss[:tenth], rss[-tenth:]
    worst = max(worst_full, worst_sample)
    return {
        "decision": decision, "steps": steps, "side": side, "seconds": elapsed,
        "ms_per_step": 1e3 * elapsed / steps, "step_ms": 1e3 * step_s / steps,
        "check_seconds": check_s, "flagged_cells": flagged,
        "full_checks": full_checks, "full_check_every": every,
        "sample_checks": sample_checks, "sample_cells": int(rows.size) if graded else 0,
        "max_abs_sum_minus_1": worst, "max_abs_sum_minus_1_full": worst_full,
        "max_abs_sum_minus_1_sampled": worst_sample,
        "sums_within_1e-12": worst <= SUM_TOLERANCE,
        "rss_first_10pct_MB": {"min": first.min() / 1e6, "max": first.max() / 1e6,
                               "mean": first.mean() / 1e6},
        "rss_last_10pct_MB": {"min": last.min() / 1e6, "max": last.max() / 1e6,
                              "mean": last.mean() / 1e6},
        "rss_growth_MB": (last.mean() - first.mean()) / 1e6,
    }


def _valid_scan(stamp: float):
    """A well-formed 100-beam LaserScan on frame ``laser`` (ranges left empty)."""
    from sensor_msgs.msg import LaserScan

    from evgrid.ros.convert import seconds_to_time

    msg = LaserScan()
    msg.header.stamp = seconds_to_time(stamp)
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_increment = -0.5, 0.01
    msg.angle_max = msg.angle_min + 99 * 0.01
    msg.range_min, msg.range_max = 0.05, 4.0
    return msg


def _malformed_scans(count: int, seed: int = 1):
    """LaserScans a broken driver, a damaged bag or a hostile publisher could send."""
    rng = np.random.default_rng(seed)
    kinds = ("nan_increment", "zero_increment", "inf_increment", "huge_beam_count", "no_ranges",
             "nan_range_max", "negative_range_max", "range_min_above_max", "inf_angle_min",
             "nan_stamp_like", "reversed_limits")
    counts = dict.fromkeys(kinds, 0)
    for k in range(count):
        kind = kinds[k % len(kinds)]
        counts[kind] += 1
        msg = _valid_scan(100.0 + 0.01 * k)
        ranges = rng.uniform(0.1, 4.0, 100)
        if kind == "nan_increment":
            msg.angle_increment = float("nan")
        elif kind == "zero_increment":
            msg.angle_increment = 0.0
        elif kind == "inf_increment":
            msg.angle_increment = float("inf")
        elif kind == "huge_beam_count":
            msg.angle_increment = 1e-12
        elif kind == "no_ranges":
            ranges = ranges[:0]
        elif kind == "nan_range_max":
            msg.range_max = float("nan")
        elif kind == "negative_range_max":
            msg.range_max = -1.0
        elif kind == "range_min_above_max":
            msg.range_min, msg.range_max = 5.0, 1.0
        elif kind == "inf_angle_min":
            msg.angle_min = float("-inf")
        elif kind == "nan_stamp_like":
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 0
            msg.angle_min = float("nan")
        elif kind == "reversed_limits":
            msg.angle_max = msg.angle_min - 1.0
            msg.angle_increment = -0.01
            ranges = np.full(100, np.nan)
        msg.ranges = ranges.astype(np.float32).tolist()
        yield msg
    yield counts


def soak_node(count: int) -> dict:
    try:
        import rclpy
        from rclpy.parameter import Parameter
    except ImportError as err:
        return {"skipped": f"rclpy not importable ({err})"}
    from evgrid.ros import localhost_environment
    from evgrid.ros.node import EvgridNode

    os.environ.update(localhost_environment())
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = EvgridNode(node_name="evgrid_soak", context=context, parameter_overrides=[
            Parameter("sensors", value=["/soak_scan=0,0,0"]),
            Parameter("resolution", value=0.1), Parameter("size", value=8.0)])
        rss0 = rss_bytes()
        start = time.perf_counter()
        generator = _malformed_scans(count)
        kinds = None
        for msg in generator:
            if isinstance(msg, dict):
                kinds = msg
                break
            node._on_sensor(0, msg)
        flood_s = time.perf_counter() - start
        before = node.stats.processed
        for k in range(20):  # valid scans after the flood, at a sensor's pace
            msg = _valid_scan(1000.0 + 0.1 * k)
            msg.ranges = [1.5] * 100
            node._on_sensor(0, msg)
            time.sleep(0.05)
        deadline = time.monotonic() + 30
        while node.stats.processed < before + 19 and time.monotonic() < deadline:
            time.sleep(0.05)  # the worker thread processes the sets
        stats = node.close()
        node.destroy_node()
        return {
            "malformed_sent": count, "kinds": kinds, "flood_seconds": flood_s,
            "counted_malformed": stats["malformed"], "received": stats["received"],
            "processed_after_flood": stats["processed"] - before, "failed": stats["failed"],
            "dropped": stats["dropped"], "processed": stats["processed"],
            "alive": stats["processed"] - before >= 19,
            "rss_growth_MB": (rss_bytes() - rss0) / 1e6,
        }
    finally:
        rclpy.shutdown(context=context)


def check_cost(side: int, repeats: int = 7) -> dict:
    from conftest import random_masses

    rng = np.random.default_rng(3)
    a = random_masses(rng, (side, side), 2, empty=True)
    b = random_masses(rng, (side, side), 2)
    out = {}
    for name, call in (("combine_dempster", lambda c: evgrid.combine_dempster(a, b, check=c)),
                       ("conflict_pair", lambda c: evgrid.conflict_pair(a, b, check=c)),
                       ("discount", lambda c: evgrid.discount(a, 0.2, check=c)),
                       ("pignistic", lambda c: evgrid.pignistic(a, check=c))):
        times = {}
        for check in (True, False):
            call(check)
            samples = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                call(check)
                samples.append(time.perf_counter() - t0)
            times[check] = float(np.median(samples))
        out[name] = {"checked_ms": 1e3 * times[True], "unchecked_ms": 1e3 * times[False],
                     "ratio": times[True] / times[False]}
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="detector steps (default 1e5)")
    parser.add_argument("--graded-steps", type=int, default=None,
                        help="steps of the graded detector (default: --steps)")
    parser.add_argument("--side", type=int, default=512, help="grid side, cells (default 512)")
    parser.add_argument("--full-check-every", type=int, default=10,
                        help="graded: check every cell's masses after every N-th step (default "
                        "10; the sampled cells are checked after every step)")
    parser.add_argument("--sample-cells", type=int, default=1024,
                        help="graded: cells checked after every step (default 1024)")
    parser.add_argument("--malformed", type=int, default=10_000,
                        help="malformed messages into the node (default 1e4)")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "SOAK.json")
    parser.add_argument("--only", choices=("detector", "node", "checks"), action="append",
                        help="run only these parts (repeatable)")
    args = parser.parse_args(argv)
    parts = args.only or ["checks", "node", "detector"]
    sys.path.insert(0, str(REPO / "tests"))
    result = {"command": "python benchmarks/soak.py " + " ".join(argv or sys.argv[1:]),
              "machine": {"cpu": platform.processor() or platform.machine(),
                          "cores": os.cpu_count(), "python": platform.python_version(),
                          "numpy": np.__version__, "evgrid": evgrid.__version__}}
    if "checks" in parts:
        result["check_cost"] = check_cost(args.side)
        print(json.dumps({"check_cost": result["check_cost"]}, indent=1), flush=True)
    if "node" in parts:
        result["node"] = soak_node(args.malformed)
        print(json.dumps({"node": result["node"]}, indent=1), flush=True)
    if "detector" in parts:
        result["detector"] = []
        for decision in ("categorical", "graded"):
            steps = args.steps if decision == "categorical" else (args.graded_steps or args.steps)
            row = soak_detector(decision, steps, args.side, full_every=args.full_check_every,
                                sample_cells=args.sample_cells)
            result["detector"].append(row)
            print(json.dumps(row, indent=1), flush=True)
            args.out.write_text(json.dumps(result, indent=1) + "\n")
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    ok = all(r["sums_within_1e-12"] for r in result.get("detector", []))
    ok &= result.get("node", {}).get("alive", True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
