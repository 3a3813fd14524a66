"""The detector's kernels compiled for the host's full instruction set against AVX2 only.

Run from the repository root::

    python benchmarks/codegen.py                 # 5 rounds, about two minutes
    python benchmarks/codegen.py --rounds 9 --out FILE

Writes ``benchmarks/CODEGEN.md`` (atomically). Numba compiles for the host CPU: on a CPU with
AVX-512 LLVM may vectorise a kernel on 512-bit registers, and for the 4-element frame kernel,
whose 16 masses a cell are interleaved in an (N, 16) array, it then loads them with gathers and
stores the posterior with scatters (``vgatherqpd``, ``vscatterqpd``), which some CPUs run slowly.
Numba's own ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` variables choose the target of every
kernel of a process; this script runs each kernel in fresh processes under two targets:

- ``host``: numba's default, the host CPU with all its features;
- ``avx2``: ``NUMBA_CPU_NAME=znver3`` (AVX2, no AVX-512: LLVM's Zen 3 cost model) and
  ``NUMBA_CPU_FEATURES`` the host's features with every ``avx512*`` one turned off.

Rounds alternate the two targets, so both see the same load; each figure is the median over
rounds of a round's median (7 calls). Kernels, one thread, outputs preallocated, on 2**18 cells
(the 4-element masses 32 MiB an input, out of cache): ``categorical_2``, ``binary_2`` (graded,
posterior written), the 4-element ``frame_kernel`` (graded, posterior written) and a numba copy
loop (``dst[i] = src[i]``, 256 MiB) over ``range(size)``, over a signed ``range(lo, hi)`` (the
form ``benchmarks/run.py`` measured its bound with before 2026-12-25) and over an unsigned one
(``range(np.uint64(lo), np.uint64(hi))``, as the kernels index, and run.py's bound now). The
report also counts
the gathers, scatters and register widths in each compilation. On a machine without AVX-512 both
targets compile the same code and the ratio is noise.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from common import git_commit, rate  # noqa: E402

KERNELS = ("categorical_2", "binary_2", "frame_kernel 4-element", "numba copy loop",
           "numba copy loop over signed lo:hi", "numba copy loop over unsigned lo:hi")

# What one subprocess runs: every kernel under the target its environment sets, printed as JSON.
CHILD = r'''
import json, re, sys
import numpy as np, numba
from common import median_time
from evgrid import DetectorParams, DynamicGridDetector, Frame
from evgrid._kernels import detector as kernels
from evgrid._kernels import frames

def timed(call, repeats=7):
    call()  # compiles
    return median_time(call, repeats)

def counts(kernel):
    asm = "\n".join(kernel.inspect_asm(sig) for sig in kernel.signatures)
    return {"gathers": len(re.findall(r"\bvgather\w+", asm)),
            "scatters": len(re.findall(r"\bvscatter\w+", asm)),
            "zmm": len(re.findall(r"%zmm", asm)), "ymm": len(re.findall(r"%ymm", asm))}

rng = np.random.default_rng(0)
cells = 1 << 18
state, dynamic = np.empty(cells, np.int8), np.empty(cells, np.bool_)
no_state = np.empty(0, np.int8)
out = {}

values = np.array([-1, 0, 100], np.int8)
raw = [rng.choice(values, cells).view(np.uint8) for _ in range(2)]
prior = rng.integers(-1, 2, cells).astype(np.int8).view(np.uint8)
tables = DynamicGridDetector(DetectorParams())._packed_tables()
k = numba.njit(nogil=True)(kernels.categorical_2.py_func)
outs = (np.empty(cells, np.uint8), np.empty(cells, np.uint8))
args = (raw[0], raw[1], prior, tables.rows, tables.ranges, *outs, 0, cells)
out["categorical_2"] = [cells / timed(lambda: k(*args)), counts(k)]

def masses(n):
    m = rng.random((cells, n)); m /= m.sum(axis=1, keepdims=True); return m.reshape(-1)

det = DynamicGridDetector(DetectorParams(decision="graded"))
k = numba.njit(nogil=True, error_model="numpy")(kernels.binary_2.py_func)
m0, m1, pm = masses(4), masses(4), masses(4)
post = np.empty_like(m0)
args = (m0, m1, pm, no_state, kernels.PRIOR_MASSES, det._constants, state, dynamic, post, True,
        0, cells)
out["binary_2"] = [cells / timed(lambda: k(*args)), counts(k)]

det = DynamicGridDetector(DetectorParams(decision="graded"),
                          frame=Frame(("free", "human", "robot", "other")))
k = numba.njit(nogil=True, error_model="numpy")(
    frames.frame_kernel(4, kernels.PRIOR_MASSES, True).py_func)
m0, m1, pm = masses(16), masses(16), masses(16)
post = np.empty_like(m0)
args = (m0, m1, pm, no_state, det._constants, state, dynamic, post, 0, cells)
out["frame_kernel 4-element"] = [cells / timed(lambda: k(*args)), counts(k)]

@numba.njit(nogil=True)
def copy(dst, src):
    for i in range(src.size):
        dst[i] = src[i]

src = np.ones(1 << 25)  # 256 MiB
dst = np.empty_like(src)
out["numba copy loop"] = [2 * src.nbytes / timed(lambda: copy(dst, src)), counts(copy)]

@numba.njit(nogil=True)
def copy_signed(src, dst, lo, hi):  # benchmarks/run.py's bound loop before 2026-12-25
    for i in range(lo, hi):
        dst[i] = src[i]

@numba.njit(nogil=True)
def copy_unsigned(src, dst, lo, hi):  # as the kernels index, and run.py's bound loop now
    for i in range(np.uint64(lo), np.uint64(hi)):
        dst[i] = src[i]

for name, k in (("signed", copy_signed), ("unsigned", copy_unsigned)):
    out[f"numba copy loop over {name} lo:hi"] = [
        2 * src.nbytes / timed(lambda: k(src, dst, 0, src.size)), counts(k)]
print(json.dumps({"cpu": numba.config.CPU_NAME, "results": out}))
'''


def avx2_environment() -> dict[str, str]:
    """The environment of the ``avx2`` target: the host's features without AVX-512."""
    from llvmlite import binding as llvm

    features = llvm.get_host_cpu_features().flatten().split(",")
    kept = [("-" + f[1:]) if f[1:].startswith("avx512") else f for f in features if f]
    return {"NUMBA_CPU_NAME": "znver3", "NUMBA_CPU_FEATURES": ",".join(kept)}


def run_child(extra: dict[str, str]) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", NUMBA_DISABLE_JIT="0")
    env.pop("NUMBA_CPU_NAME", None)
    env.pop("NUMBA_CPU_FEATURES", None)
    env.update(extra)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "src"), str(HERE),
                                                      env.get("PYTHONPATH")]))
    done = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True,
                          check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=HERE / "CODEGEN.md")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        print(f"error: --rounds must be >= 1, got {args.rounds}", file=sys.stderr)
        return 2
    from llvmlite import binding as llvm

    sys.path.insert(0, str(REPO / "src"))
    from evgrid.io.files import atomic_write

    commit = git_commit()
    started = datetime.now(timezone.utc)
    load = os.getloadavg()
    targets = {"host": {}, "avx2": avx2_environment()}
    rounds: dict[str, list[dict]] = {name: [] for name in targets}
    for i in range(args.rounds):
        for name, extra in targets.items():
            rounds[name].append(run_child(extra))
            print(f"round {i + 1}/{args.rounds} {name}: " + ", ".join(
                f"{k} {rate(v[0])}{'cells/s' if 'copy' not in k else 'B/s'}"
                for k, v in rounds[name][-1]["results"].items()), flush=True)
    host_name = llvm.get_host_cpu_name()
    has512 = bool(llvm.get_host_cpu_features().get("avx512f"))
    lines = ["# Kernels compiled for the host against AVX2 only", "",
             f"`python benchmarks/codegen.py --rounds {args.rounds}` (evgrid at {commit}, "
             f"{started:%Y-%m-%d %H:%M} UTC) on {platform.machine()}, LLVM host CPU "
             f"`{host_name}` ({'with' if has512 else 'without'} AVX-512), load average at start "
             f"{load[0]:.2f}. One thread, 2**18 cells, medians over {args.rounds} alternating "
             "rounds of fresh processes; see the script's docstring.", "",
             "| kernel | host | AVX2 only | host / AVX2 | host: gathers, scatters, zmm / ymm "
             "operands | AVX2 only: the same |", "|---|---|---|---|---|---|"]
    summary = {}
    for kernel in KERNELS:
        unit = "B/s" if "copy" in kernel else "cells/s"
        med = {n: statistics.median(r["results"][kernel][0] for r in rounds[n]) for n in targets}
        asm = {n: rounds[n][-1]["results"][kernel][1] for n in targets}
        summary[kernel] = {"host": med["host"], "avx2": med["avx2"], "asm": asm}
        lines.append(
            f"| {kernel} | {rate(med['host'])}{unit} | {rate(med['avx2'])}{unit} | "
            f"{med['host'] / med['avx2']:.2f}× | " + " | ".join(
                f"{asm[n]['gathers']}, {asm[n]['scatters']}, {asm[n]['zmm']} / {asm[n]['ymm']}"
                for n in targets) + " |")
    lines += ["", "The `avx2` target, for a whole process (numba reads these when it starts):", "",
              "```", "NUMBA_CPU_NAME=znver3 NUMBA_CPU_FEATURES="
              + targets["avx2"]["NUMBA_CPU_FEATURES"],
              "```", ""]
    atomic_write(args.out, ("\n".join(lines)).encode())
    atomic_write(args.out.with_suffix(".json"), json.dumps(
        {"commit": commit, "started": started.isoformat(), "load": load, "host_cpu": host_name,
         "rounds": rounds, "median": summary}, indent=1).encode())
    print("\n".join(lines[4:4 + 2 + len(KERNELS)]))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
