"""Memory of ``evgrid run`` against :func:`evgrid.memory.estimate_run_memory`.

Runs ``evgrid run`` in a fresh process per case under ``tracemalloc`` (NumPy's arrays are
traced) on synthetic recordings: a robot driving fast down a corridor, so the world canvas grows
with the path while the window stays small, and a still robot with a growing window. Prints the
measured peak beside the estimate, and the bytes per cell the differences between cases give::

    python benchmarks/memory.py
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


def main() -> None:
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
