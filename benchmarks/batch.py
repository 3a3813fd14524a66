"""Throughput of ``evgrid batch``: recordings per minute with 1 and 2 local workers; and the
memory of one worker's task against the recording's length (``--memory``).

Throughput: runs the same batch (copies of the stationary leg_tracker recording under different
names, each ``--max-steps N`` steps, single-sensor ``/scan``) with ``--workers 1`` and
``--workers 2``, ``repeats`` times each, and reports the medians, cluster start-up included (what
a user waits for), into ``benchmarks/BATCH.md``.

Memory: runs ``evgrid run`` (what each batch task runs) in a fresh process on the stationary
recording and on a recording ``N`` times as long (its scans repeated with shifted stamps, written
with rosbags in a temporary folder), and reports each process's peak resident set size
(``getrusage``'s ``ru_maxrss``, what ``/usr/bin/time -v`` prints), into its own section of
``benchmarks/BATCH.md``. ``--python`` measures another checkout's interpreter (``before``).

    python benchmarks/batch.py [--recordings 6] [--steps 300] [--repeats 3] [--out FILE]
    python benchmarks/batch.py --memory [--copies 1,10] [--python PY --label before]
"""

from __future__ import annotations

import argparse
import os
import re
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


MEMORY_HEADING = "## Memory per worker against the recording's length"


def _peak_rss(argv: list[str], python: str) -> tuple[int, float]:
    """Peak resident set size (bytes) and wall time (s) of ``python -m evgrid ARGV``."""
    start = time.perf_counter()
    child = subprocess.Popen([python, "-m", "evgrid", *argv], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, env={**os.environ, "TQDM_DISABLE": "1"})
    _, status, usage = os.wait4(child.pid, 0)
    seconds = time.perf_counter() - start
    stderr = child.stderr.read().decode() if child.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"evgrid failed: {stderr.strip().splitlines()[-1:]}")
    return int(usage.ru_maxrss) * 1024, seconds  # Linux: kilobytes


def memory(args) -> None:
    sys.path.insert(0, str(REPO / "tests"))
    from rosbag_factory import repeat_recording

    copies = [int(c) for c in args.copies.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in copies:
            bag = BAG.resolve() if n == 1 else repeat_recording(
                BAG, Path(tmp) / f"x{n}.bag", topics={"/scan"}, copies=n)
            rss, seconds = _peak_rss(["run", str(bag), "--sensor", "/scan", "--out",
                                      str(Path(tmp) / f"out-{n}")], args.python)
            rows.append((n, 1265 * n, rss, seconds))
            print(f"{args.label}: {n} x ({1265 * n} scans): {rss / 1e6:.1f} MB, {seconds:.1f} s",
                  flush=True)
    load = os.getloadavg()
    command = "python benchmarks/batch.py --memory --copies " + args.copies
    if args.python != sys.executable:
        command += f" --python {args.python} --label {args.label}"
    lines = [
        f"`{command}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
        f"{load[0]:.1f}): `evgrid run REC --sensor /scan` on the stationary recording (1265 "
        "scans) and on it repeated; peak resident set size of the process.",
        "",
        "| evgrid | copies | scans | peak RSS | more than 1 copy, per extra scan | wall s |",
        "|---|---|---|---|---|---|",
    ]
    base = rows[0]
    for n, scans, rss, seconds in rows:
        extra = "" if scans == base[1] else f"{(rss - base[2]) / (scans - base[1]):.0f} B"
        lines.append(f"| {args.label} | {n} | {scans} | {rss / 1e6:.1f} MB | {extra} | "
                     f"{seconds:.0f} |")
    _write_section(args.out, f"{MEMORY_HEADING} ({args.label})", lines)
    print("\n".join(lines))


def _write_section(path: Path, heading: str, lines: list[str]) -> None:
    """Replace (or append) the section ``heading`` of ``path``, keeping the others."""
    text = path.read_text() if path.exists() else ""
    section = heading + "\n\n" + "\n".join(lines) + "\n"
    pattern = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text).rstrip("\n") + "\n"
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=int, default=6)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "BATCH.md")
    parser.add_argument("--memory", action="store_true",
                        help="measure peak memory against recording length instead")
    parser.add_argument("--copies", default="1,10", help="--memory: lengths, in copies")
    parser.add_argument("--python", default=sys.executable,
                        help="--memory: the interpreter whose evgrid runs (another checkout)")
    parser.add_argument("--label", default="this checkout", help="--memory: its table label")
    args = parser.parse_args()
    if not BAG.exists():
        raise SystemExit(f"needs {BAG}")
    if args.memory:
        memory(args)
        return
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
    old = args.out.read_text() if args.out.exists() else ""
    kept = old[old.index(MEMORY_HEADING):] if MEMORY_HEADING in old else ""
    args.out.write_text(text + ("\n" + kept if kept else ""))
    print(text)


if __name__ == "__main__":
    main()
