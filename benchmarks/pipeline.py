"""Where ``evgrid run``'s time per scan goes: reading, the pipeline, writing, the pictures.

Runs ``evgrid run`` on the shared recordings (the moving wheelchair, the stationary laser, the two
lasers), each in a fresh interpreter with a warm numba cache, and times its phases: reading and
pairing the recording (``_prepare``), each ``Pipeline.step`` (and inside it the detector step,
``find_objects`` and the tracker), the pictures (``run.gif``, ``summary.png``), and the rest of
``write_outputs`` (the output bag, the CSVs, the map). Medians per scan over the steps; phases as
totals divided by the scans. Also times the graded detector's ``res.posterior`` at 512².

    python benchmarks/pipeline.py [--repeats 3] [--only moving,stationary,two] [--out FILE]
    python benchmarks/pipeline.py --against OLD/src      # the same, alternating with another tree

``--against SRC`` runs every measurement twice per repeat, alternating this tree and the
evgrid package under ``SRC`` (e.g. ``git archive COMMIT src | tar -x -C /tmp/old``), so that
both see the same load; the table then gives both medians and their ratio. Written to
``benchmarks/PIPELINE.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"

RECORDINGS = {
    "moving": (DATA / "leg_tracker_benchmarks" / "general_tracking_moving_1_first36s.bag",
               ["--sensor", "/scan", "--odom", "/odom"]),
    "stationary": (DATA / "leg_tracker" / "demo_stationary_simple_environment.bag",
                   ["--sensor", "/scan"]),
    "two": (DATA / "obstacle_detector" / "scans_demo.bag",
            ["--sensor", "/front_scan=0.23565,-0.0005,0",
             "--sensor", "/rear_scan=-0.23832,0.00542,3.141592", "--fixed-frame", "robot"]),
}

# The child: evgrid run in-process, its phases timed by wrapping the functions that do them.
_CHILD_RUN = textwrap.dedent(
    """
    import json, sys, time
    import evgrid.cli.run as run_cli
    import evgrid.detector as detector
    import evgrid.pipeline as pipeline
    import evgrid.tracks as tracks
    from evgrid import viz

    times = {}

    def timed(owner, name, key):
        original = getattr(owner, name)
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                times.setdefault(key, []).append(time.perf_counter() - t0)
        setattr(owner, name, wrapper)

    timed(run_cli, "_prepare", "read")
    timed(pipeline.Pipeline, "step", "pipeline")
    timed(detector.DynamicGridDetector, "step", "detector")
    timed(pipeline, "find_objects", "find_objects")
    timed(tracks.Tracker, "update", "tracker")
    timed(viz, "save_run_gif", "run_gif")
    timed(viz, "save_run_summary", "summary")
    timed(run_cli, "write_outputs", "write_outputs")
    from evgrid.cli import main
    t0 = time.perf_counter()
    rc = main(sys.argv[1:])
    times["total"] = [time.perf_counter() - t0]
    print(json.dumps({"rc": rc, "times": times}))
    """
)

# The graded detector at 512²: one step, then the first read of res.posterior.
_CHILD_POSTERIOR = textwrap.dedent(
    """
    import json, time
    import numpy as np
    import evgrid
    rng = np.random.default_rng(0)
    det = evgrid.DynamicGridDetector(evgrid.DetectorParams(decision="graded"))
    steps, reads = [], []
    for k in range(8):
        grids = [evgrid.sensors.occupancy_to_masses(
            rng.choice(np.array([-1, 0, 100], np.int8), (512, 512)), 0.05) for _ in range(2)]
        t0 = time.perf_counter()
        res = det.step(grids)
        t1 = time.perf_counter()
        res.posterior
        t2 = time.perf_counter()
        if k:  # the first step compiles or loads the kernel
            steps.append(t1 - t0)
            reads.append(t2 - t1)
    print(json.dumps({"times": {"graded_step": steps, "posterior_read": reads}}))
    """
)


def _child(code: str, args: list[str], src: Path | None) -> dict:
    env = {**os.environ, "TQDM_DISABLE": "1", "MPLBACKEND": "Agg"}
    env.setdefault("NUMBA_CACHE_DIR", str(REPO / ".numba-cache"))
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=env)
    if proc.returncode != 0:
        raise SystemExit(f"child failed: {(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def measure_run(name: str, src: Path | None) -> dict:
    bag, options = RECORDINGS[name]
    with tempfile.TemporaryDirectory() as out:
        result = _child(_CHILD_RUN, ["run", str(bag), *options, "--out", out], src)
    t = result["times"]
    scans = len(t["pipeline"])
    pictures = t["run_gif"][0] + t["summary"][0]
    row = {
        "scans": scans,
        "pipeline_median": statistics.median(t["pipeline"]),
        "detector_median": statistics.median(t["detector"]),
        "find_objects_median": statistics.median(t["find_objects"]),
        "tracker_median": statistics.median(t["tracker"]),
        "read_per_scan": t["read"][0] / scans,
        # write_outputs consumes the steps: the pipeline runs inside it
        "write_per_scan": (t["write_outputs"][0] - sum(t["pipeline"]) - pictures) / scans,
        "pictures_per_scan": pictures / scans,
        "gif_s": t["run_gif"][0],
        "summary_s": t["summary"][0],
        "total_per_scan": t["total"][0] / scans,
        "total_s": t["total"][0],
    }
    return row


def measure_posterior(src: Path | None) -> dict:
    t = _child(_CHILD_POSTERIOR, [], src)["times"]
    return {"graded_step": statistics.median(t["graded_step"]),
            "posterior_read": statistics.median(t["posterior_read"])}


def _medians(rows: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def _ms(seconds: float) -> str:
    ms = seconds * 1e3
    return f"{ms:.3f}" if ms < 0.1 else f"{ms:.2f}" if ms < 10 else f"{ms:.1f}"


RUN_COLUMNS = (
    ("pipeline_median", "`Pipeline.step`"),
    ("detector_median", "detector step"),
    ("find_objects_median", "`find_objects`"),
    ("tracker_median", "tracker"),
    ("read_per_scan", "reading"),
    ("write_per_scan", "writing"),
    ("pictures_per_scan", "pictures"),
    ("total_per_scan", "whole command"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", default=",".join(RECORDINGS))
    parser.add_argument("--against", type=Path, default=None,
                        help="another tree's src/ folder, measured alternately with this one")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "PIPELINE.md")
    args = parser.parse_args()
    names = [n for n in args.only.split(",") if n]
    for name in names:
        if not RECORDINGS[name][0].exists():
            raise SystemExit(f"needs {RECORDINGS[name][0]}")
    trees: dict[str, Path | None] = {"this tree": None}
    if args.against is not None:
        trees = {"against": args.against.resolve(), "this tree": None}
    load = os.getloadavg()[0]
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    runs: dict[str, dict[str, list]] = {t: {n: [] for n in names} for t in trees}
    posterior: dict[str, list] = {t: [] for t in trees}
    for _ in range(args.repeats):
        for name in names:
            for tree, src in trees.items():
                runs[tree][name].append(measure_run(name, src))
        for tree, src in trees.items():
            posterior[tree].append(measure_posterior(src))
    load_end = os.getloadavg()[0]

    lines = ["# `evgrid run`: time per scan, by phase", "",
             f"Measured by `python benchmarks/pipeline.py --repeats {args.repeats}"
             + (f" --against {args.against}" if args.against else "") + f"` on {started}, "
             f"{os.cpu_count()} cores, load average {load:.2f} at the start and {load_end:.2f} at "
             "the end. Each figure is the median over the repeats; within a run, `Pipeline.step`, "
             "the detector step, `find_objects` and the tracker are medians over the scans, the "
             "other phases totals divided by the scans. Milliseconds per scan.", ""]
    header = "| recording | scans | tree | " + " | ".join(c for _, c in RUN_COLUMNS) + " |"
    lines += [header, "|" + "---|" * (3 + len(RUN_COLUMNS))]
    for name in names:
        medians = {t: _medians(runs[t][name]) for t in trees}
        for tree in trees:
            m = medians[tree]
            lines.append(f"| {name} | {m['scans']:.0f} | {tree} | "
                         + " | ".join(_ms(m[k]) for k, _ in RUN_COLUMNS) + " |")
        if len(trees) == 2:
            old, new = medians["against"], medians["this tree"]
            lines.append(f"| {name} | | against / this | "
                         + " | ".join(f"{old[k] / new[k]:.2f}×" if new[k] > 0 else "" for k, _ in
                                      RUN_COLUMNS) + " |")
    lines += ["", "`pictures` is `run.gif` (at most 80 frames, default `--gif-frames`) and "
              "`summary.png` together; `writing` is the output bag, the CSVs, the map and "
              "`run.json`; `whole command` includes the imports.", "",
              "| graded detector, two sensors, 512² | tree | step "
              "| first read of `res.posterior` |",
              "|---|---|---|---|"]
    for tree in trees:
        m = _medians(posterior[tree])
        lines.append(f"| | {tree} | {_ms(m['graded_step'])} ms | {_ms(m['posterior_read'])} ms |")
    raw = {"runs": runs, "posterior": posterior, "load": [load, load_end], "started": started,
           "against": str(args.against) if args.against else None}
    args.out.write_text("\n".join(lines) + "\n")
    args.out.with_suffix(".json").write_text(json.dumps(raw, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
