"""Memory of ``evgrid run`` against :func:`evgrid.memory.estimate_run_memory`.

Runs ``evgrid run`` in a fresh process per case under ``tracemalloc`` (NumPy's arrays are
traced) on synthetic recordings: a robot driving fast down a corridor, so the world canvas grows
with the path while the window stays small, and a still robot with a growing window. Prints the
measured peak beside the estimate, and the bytes per cell the differences between cases give::

    python benchmarks/memory.py

``--reading`` measures instead what an open recording holds, per message it contains: each pass
of ``evgrid run`` reads through one :class:`evgrid.io.Recording` (rosbags' ``AnyReader``) at a
time, open for that pass. In a fresh process per recording, the memory allocated by opening it
(``tracemalloc``, after minus before, split into rosbags' files and the rest) for the same
synthetic robot (``tests/rosbag_factory.py``'s ``moving_robot_messages``: a scan, two odometry
and two /tf messages per step) of ``--steps`` and of 10 times as many steps, as a ROS1 bag, a
ROS2 bag (SQLite3) and an MCAP file; the growth per message is the difference over the extra
messages::

    python benchmarks/memory.py --reading [--steps 300] [RECORDING ...]

and, for each RECORDING given, what opening it holds and its messages.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, tracemalloc
tracemalloc.start()
from evgrid.cli import main
rc = main(sys.argv[1:])
print(json.dumps({"rc": rc, "peak": tracemalloc.get_traced_memory()[1]}))
"""


def _peak(argv: list[str]) -> int:
    done = subprocess.run([sys.executable, "-c", _CHILD, *argv], capture_output=True, text=True,
                          check=True)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["rc"] == 0, done.stderr
    return int(result["peak"])


_OPEN_CHILD = r"""
import json, sys, tracemalloc
from pathlib import Path
tracemalloc.start(8)  # 8 frames: what rosbags' code allocated, called from it too
from evgrid.io import Recording
import rosbags.highlevel, rosbags.rosbag1, rosbags.rosbag2  # imported before the baseline
before = tracemalloc.take_snapshot()
with Recording(sys.argv[1]) as rec:
    after = tracemalloc.take_snapshot()
    messages = sum(info.count for info in rec.topics.values())
held = {"rosbags": 0, "other": 0}
for stat in after.compare_to(before, "traceback"):
    inside = any("rosbags" in Path(f.filename).parts for f in stat.traceback)
    held["rosbags" if inside else "other"] += stat.size_diff
print(json.dumps({"messages": messages, **held}))
"""


def _held_open(path: Path) -> dict:
    done = subprocess.run([sys.executable, "-c", _OPEN_CHILD, str(path)], capture_output=True,
                          text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def reading(steps: int, recordings=()) -> None:
    """``--reading``: what an open recording holds per message, per storage format; then what
    each of ``recordings`` holds open."""
    sys.path.insert(0, str(REPO / "tests"))
    from rosbag_factory import moving_robot_messages, write_recording

    print(f"{'format':>16}  {'messages':>15}  {'held open (rosbags + other)':>31}  "
          f"{'per extra message':>17}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, suffix in (("ROS1 bag", ".bag"), ("ROS2 bag, SQLite3", ""),
                             ("MCAP", ".mcap")):
            held = []
            for n in (steps, 10 * steps):
                path = Path(tmp) / f"{name.split()[0].lower()}_{n}{suffix}"
                write_recording(path, moving_robot_messages(path, steps=n)[0])
                held.append(_held_open(path))
            short, long = held
            extra = long["messages"] - short["messages"]
            per = {k: (long[k] - short[k]) / extra for k in ("rosbags", "other")}
            print(f"{name:>16}  {short['messages']:>6} / {long['messages']:<6}  "
                  f"{short['rosbags'] + short['other']:>12} / "
                  f"{long['rosbags'] + long['other']:<12} B    "
                  f"{per['rosbags']:>6.1f} + {per['other']:.1f} B")
    for path in recordings:
        held = _held_open(Path(path))
        total = held["rosbags"] + held["other"]
        print(f"{path}: {held['messages']} messages, {total} B held open "
              f"({held['rosbags']} by rosbags), {total / held['messages']:.1f} B a message")


def main() -> None:
    if "--reading" in sys.argv[1:]:
        args = [a for a in sys.argv[1:] if a != "--reading"]
        steps = 300
        if "--steps" in args:
            at = args.index("--steps")
            steps = int(args[at + 1])
            del args[at:at + 2]
        reading(steps, args)
        return
    sys.path.insert(0, str(REPO / "tests"))
    from rosbag_factory import moving_robot_messages, write_recording

    from evgrid.memory import estimate_run_memory, format_bytes

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for speed, size, resolution in ((5.0, 8, 0.02), (20.0, 8, 0.02), (60.0, 8, 0.02),
                                        (0.0, 20, 0.05), (0.0, 40, 0.05), (0.0, 80, 0.05)):
            bag = tmp / f"robot_{speed:g}.bag"
            if not bag.exists():
                messages, _ = moving_robot_messages(bag, steps=40, speed=speed)
                write_recording(bag, messages)
            out = tmp / f"out_{speed:g}_{size}"
            peak = _peak(["run", str(bag), "--sensor", "/scan", "--odom", "/odom", "--size",
                          str(size), "--resolution", str(resolution), "--gif-frames", "1",
                          "--out", str(out)])
            summary = json.loads((out / "run.json").read_text())
            from evgrid.io import read_map

            canvas = read_map(out / "map.yaml")[0].shape
            window = tuple(summary["window_shape"])
            estimate = estimate_run_memory(window, n_sensors=1, canvas_shape=canvas,
                                           gif_frames=1, gif_frame_shape=(640, 640))
            rows.append((speed, window, canvas, peak, estimate.total))
    print(f"{'speed m/s':>9}  {'window':>11}  {'canvas':>12}  {'measured peak':>13}  "
          f"{'estimate':>9}")
    for speed, window, canvas, peak, total in rows:
        print(f"{speed:9g}  {window[0]:>5} x {window[1]:<5}{canvas[0]:>6} x {canvas[1]:<6}"
              f"{format_bytes(peak):>13}  {format_bytes(total):>9}")
    moving, still = rows[:3], rows[3:]
    per_canvas = (moving[2][3] - moving[0][3]) / (
        moving[2][2][0] * moving[2][2][1] - moving[0][2][0] * moving[0][2][1])
    both = (still[2][3] - still[0][3]) / (
        still[2][1][0] * still[2][1][1] - still[0][1][0] * still[0][1][1])
    print(f"bytes per world-canvas cell (moving robot, window fixed): {per_canvas:.0f}")
    print(f"bytes per window cell with its canvas cell (still robot): {both:.0f}; "
          f"window alone: {both - per_canvas:.0f}")


if __name__ == "__main__":
    main()
