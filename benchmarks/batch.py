"""Throughput of ``evgrid batch``: recordings per minute with 1 and 2 local workers.

Runs the same batch (copies of the stationary leg_tracker recording under different names, each
``--max-steps N`` steps, single-sensor ``/scan``) with ``--workers 1`` and ``--workers 2``,
``repeats`` times each, and reports the medians, cluster start-up included (what a user waits
for), into ``benchmarks/BATCH.md``.

    python benchmarks/batch.py [--recordings 6] [--steps 300] [--repeats 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / ".." / "shared" / "data" / "leg_tracker" / "demo_stationary_simple_environment.bag"


def one_batch(inputs: list[str], workers: int, steps: int, out: Path) -> float:
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "evgrid", "batch", *inputs, "--sensor", "/scan", "--max-steps",
         str(steps), "--workers", str(workers), "--out", str(out), "--gif-frames", "10"],
        capture_output=True, text=True, env={**os.environ, "TQDM_DISABLE": "1"},
    )
    if done.returncode != 0:
        raise SystemExit(f"evgrid batch failed: {done.stderr.strip().splitlines()[-1:]}")
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=int, default=6)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "BATCH.md")
    args = parser.parse_args()
    if not BAG.exists():
        raise SystemExit(f"needs {BAG}")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        inputs = []
        for k in range(args.recordings):
            link = Path(tmp) / f"stationary-{k}.bag"
            os.symlink(BAG.resolve(), link)
            inputs.append(str(link))
        seconds = {1: [], 2: []}
        for r in range(args.repeats):
            for workers in (1, 2):
                seconds[workers].append(one_batch(inputs, workers, args.steps,
                                                  Path(tmp) / f"out-{workers}-{r}"))
        for workers, values in seconds.items():
            median = statistics.median(values)
            rows.append((workers, median, 60.0 * args.recordings / median))
    load = os.getloadavg()
    lines = [
        "# evgrid batch throughput",
        "",
        f"`python benchmarks/batch.py --recordings {args.recordings} --steps {args.steps} "
        f"--repeats {args.repeats}`: {args.recordings} recordings of {args.steps} steps each "
        f"(the stationary leg_tracker bag, `--sensor /scan`), a LocalCluster started per batch "
        f"(start-up included); medians of {args.repeats} runs; {os.cpu_count()} cores, load "
        f"average at the end {load[0]:.2f}.",
        "",
        "| workers | seconds per batch | recordings per minute | vs 1 worker |",
        "|---|---|---|---|",
    ]
    base = rows[0][2]
    for workers, median, rate in rows:
        lines.append(f"| {workers} | {median:.1f} | {rate:.1f} | {rate / base:.2f}x |")
    text = "\n".join(lines) + "\n"
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
