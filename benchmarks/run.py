"""evgrid's speed, against its peers and against the machine's memory bandwidth.

Run from the repository root::

    python benchmarks/run.py            # full run, a few minutes
    python benchmarks/run.py --quick    # fewer repeats, no 4096^2 float grids

Writes ``benchmarks/RESULTS.md`` (``--out`` to change). Each detector path is measured on one
thread (``DetectorParams(threads=1)``) and on all of numba's threads (``NUMBA_NUM_THREADS``, by
default the machine's cores), against the copy bandwidth on one thread and on all; BLAS and
torch run on one thread. Every figure is the median of repeats. See ``benchmarks/README.md`` for
what each row means.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import textwrap  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import peers  # noqa: E402
from common import git_commit, median_time  # noqa: E402
from common import rate as _rate  # noqa: E402

import evgrid  # noqa: E402
from evgrid import DetectorParams, DynamicGridDetector, Frame, _fastpath  # noqa: E402
from evgrid._kernels import detector as kernels  # noqa: E402

FOUR = Frame(("free", "human", "robot", "other"))
CATEGORICAL_VALUES = np.array([-1, 0, 100], np.int8)

# Bytes each path must move per cell (two sensors), reads + writes:
BYTES_PER_CELL = {
    # 2 sensor bytes + 1 previous-state byte read; 1 state + 1 dynamic byte written.
    "categorical": 2 + 1 + 1 + 1,
    # 2 sensors x 4 x 8 B + prior 4 x 8 B read; posterior 4 x 8 B + state + dynamic written.
    "graded binary": 2 * 4 * 8 + 4 * 8 + 4 * 8 + 1 + 1,
    # 2 sensors x 16 x 8 B + prior 16 x 8 B read; posterior 16 x 8 B + state + dynamic written.
    "graded 4-element": 2 * 16 * 8 + 16 * 8 + 16 * 8 + 1 + 1,
    # The same with float32 masses (DetectorParams(dtype="float32")).
    "graded binary float32": 2 * 4 * 4 + 4 * 4 + 4 * 4 + 1 + 1,
    "graded 4-element float32": 2 * 16 * 4 + 16 * 4 + 16 * 4 + 1 + 1,
}
PATHS = tuple(BYTES_PER_CELL)
#: Threads of the "all cores" columns: numba's (NUMBA_NUM_THREADS, by default the cores).
ALL_THREADS = _fastpath.threads_in_use(None)


# --------------------------------------------------------------------------------------------
# Machine, versions, bandwidth
# --------------------------------------------------------------------------------------------


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "unknown"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 2**20:.1f} GiB"
    except OSError:
        pass
    commit = git_commit()
    import numba

    try:
        load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        load = "unknown"
    return {
        "CPU": cpu,
        "cores": str(os.cpu_count()),
        "memory": mem,
        "load average (1/5/15 min) at start": load,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "evgrid": evgrid.__version__,
        "git commit": commit,
        "threads": f"1, and all: {ALL_THREADS} (NUMBA_NUM_THREADS; DetectorParams(threads=...))",
    }


def _numba_copy():
    from numba import njit

    @njit(cache=False, nogil=True)
    def copy(src, dst, lo, hi):
        # Unsigned, as the kernels index: a signed range(lo, hi) compiles to a gather and a
        # scatter per vector for an AVX-512 host whose LLVM cost model allows them (znver5), and
        # measured 7.2 GB/s there instead of 27 (benchmarks/CODEGEN.md).
        for i in range(np.uint64(lo), np.uint64(hi)):
            dst[i] = src[i]

    return copy


def bandwidth(repeats: int) -> dict:
    """Copy bandwidth, (bytes read + bytes written) / s, on 256 MiB arrays.

    The numba loop runs on one thread, and on ``ALL_THREADS`` threads over blocks the way the
    detector runs its kernels (``evgrid._fastpath``): the all-core bound.
    """
    src = np.ones(256 << 20, np.uint8)
    dst = np.empty_like(src)
    np.copyto(dst, src)
    numpy_bw = 2 * src.nbytes / median_time(lambda: np.copyto(dst, src), repeats)
    copy = _numba_copy()
    s64, d64 = src.view(np.float64), dst.view(np.float64)
    copy(s64, d64, 0, 8)
    numba_bw = 2 * src.nbytes / median_time(lambda: copy(s64, d64, 0, s64.size), repeats)
    rows = 4096
    args = (s64, d64)
    shape = (rows, s64.size // rows)
    multi = 2 * src.nbytes / median_time(
        lambda: _fastpath._run("frame", copy, args, shape, ALL_THREADS), repeats)
    return {"numpy": numpy_bw, "numba": numba_bw, "numba_all": multi, "threads": ALL_THREADS}


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def categorical_inputs(rng, side):
    return [rng.choice(CATEGORICAL_VALUES, size=(side, side)) for _ in range(2)]


def _tile(tile: np.ndarray, side: int) -> np.ndarray:
    reps = -(-side // tile.shape[0])
    return np.ascontiguousarray(np.tile(tile, (reps, reps, 1))[:side, :side])


def mass_inputs(rng, side, n):
    """Two sensors' graded masses: sensor-like cells (a singleton + Omega) and arbitrary ones."""
    out = []
    tile_side = min(side, 512)
    for _ in range(2):
        size = 1 << n
        m = rng.dirichlet(np.ones(size), size=(tile_side, tile_side))
        m[..., 0] = 0.0
        sharp = rng.random((tile_side, tile_side)) < 0.6
        k = rng.integers(0, n, size=(tile_side, tile_side))
        m[sharp] = 0.0
        idx = np.nonzero(sharp)
        m[idx + ((1 << k[sharp]),)] = 0.95
        m[idx + (size - 1,)] += 0.05
        m /= m.sum(-1, keepdims=True)
        out.append(_tile(m, side))
    return out


def mem_available() -> float:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable"):
                return int(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float("inf")


# --------------------------------------------------------------------------------------------
# Measurements
# --------------------------------------------------------------------------------------------


def measure_categorical(rng, sides, repeats):
    rows = []
    for side in sides:
        grids = categorical_inputs(rng, side)
        row = {"side": side}
        for label, threads in (("step_s", 1), ("step_all_s", None)):
            det = DynamicGridDetector(DetectorParams(threads=threads))
            det.step(grids)
            det.step(grids)
            row[label] = median_time(partial(det.step, grids), repeats, min_time=0.3)
        # The kernel alone, one thread, outputs preallocated (no page faults, no Python).
        tables = det._packed_tables()
        prev = det.step(grids).state.reshape(-1).view(np.uint8)
        raw = [g.reshape(-1).view(np.uint8) for g in grids]
        st, dy = np.empty_like(raw[0]), np.empty_like(raw[0])
        n = raw[0].size
        row["kernel_s"] = median_time(
            partial(kernels.categorical_2, raw[0], raw[1], prev, tables.rows, tables.ranges, st,
                    dy, 0, n), repeats, min_time=0.3)
        rows.append(row)
    return rows


def categorical_assembly() -> dict:
    """What LLVM made of the two-sensor categorical kernel: vector instructions in its assembly.

    In a fresh interpreter with an empty numba cache: numba shows no assembly for code it loaded
    from its cache.
    """
    return _fresh("_categorical_assembly")


def binary_assembly() -> dict:
    """What LLVM made of the two-sensor binary kernel in float64 and float32 (fresh, as above)."""
    return _fresh("_binary_assembly")


def frame_assembly() -> dict:
    """What LLVM made of the two-sensor 4-element frame kernel in float64 and float32 (fresh)."""
    return _fresh("_frame_assembly")


def _fresh(function: str) -> dict:
    code = (f"import json, sys; sys.path.insert(0, {str(HERE)!r}); import run; "
            f"print(json.dumps(run.{function}()))")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _count_asm(asm: str, names) -> dict:
    lines = [line.strip() for line in asm.splitlines()]
    instructions = [line.split()[0] for line in lines if line and not line.startswith((".", "#"))
                    and not line.endswith(":")]
    counts = {
        "instructions": len(instructions),
        "on ymm (256-bit) registers": sum("ymm" in line for line in lines),
        "on zmm (512-bit) registers": sum("zmm" in line for line in lines),
        "on xmm (128-bit) registers": sum("xmm" in line for line in lines),
    }
    for name in names:
        n = sum(1 for ins in instructions if ins == name)
        if n:
            counts[name] = n
    return counts


def _binary_assembly() -> dict:
    from numba import njit

    det = DynamicGridDetector(DetectorParams(decision="graded"))
    out = {}
    for dtype in ("float64", "float32"):
        kernel = njit(cache=False, nogil=True, error_model="numpy")(kernels.binary_2.py_func)
        constants = (det._constants if dtype == "float64"
                     else _fastpath.float32_constants(det._constants))
        m = np.full(64 * 4, 0.25, dtype)
        kernel(m, m, m, np.empty(0, np.int8), kernels.PRIOR_MASSES, constants,
               np.empty(64, np.int8), np.empty(64, np.bool_), m.copy(), True, 0, 64)
        asm = "\n".join(kernel.inspect_asm(sig) for sig in kernel.signatures)
        counts = _count_asm(asm, ("vdivpd", "vdivsd", "vdivps", "vdivss", "vmulpd", "vmulsd",
                                  "vmulps", "vmulss", "vpermt2pd", "vpermt2ps", "vgatherqpd",
                                  "vgatherdps"))
        counts["vdivpd/vdivps on ymm"] = sum(
            1 for line in asm.splitlines()
            if line.strip().startswith(("vdivpd", "vdivps")) and "ymm" in line)
        out[dtype] = counts
    return out


def _frame_assembly() -> dict:
    from numba import njit

    from evgrid._kernels import frames

    det = DynamicGridDetector(DetectorParams(decision="graded"), frame=FOUR)
    out = {}
    for dtype in ("float64", "float32"):
        kernel = njit(cache=False, nogil=True, error_model="numpy")(
            frames.frame_kernel(4, kernels.PRIOR_MASSES, True).py_func)
        constants = (det._constants if dtype == "float64"
                     else _fastpath.float32_constants(det._constants))
        m = np.zeros(64 * 16, dtype)
        m[15::16] = 1.0
        kernel(m, m, m, np.empty(0, np.int8), constants, np.empty(64, np.int8),
               np.empty(64, np.bool_), m.copy(), 0, 64)
        asm = "\n".join(kernel.inspect_asm(sig) for sig in kernel.signatures)
        counts = _count_asm(asm, ("vdivpd", "vdivsd", "vdivps", "vdivss", "vmulpd", "vmulsd",
                                  "vmulps", "vmulss", "vaddpd", "vaddsd", "vaddps", "vaddss",
                                  "vgatherqpd", "vgatherqps", "vgatherdps", "vscatterqpd",
                                  "vscatterqps", "vscatterdps", "vinsertf128"))
        counts["packed mul/div on ymm"] = sum(
            1 for line in asm.splitlines()
            if line.strip().startswith(("vmulpd", "vmulps", "vdivpd", "vdivps")) and "ymm" in line)
        out[dtype] = counts
    return out


def _categorical_assembly() -> dict:
    import re

    from numba import njit

    # A fresh, uncached compilation of the same function: numba shows no assembly for code it
    # loaded from its cache.
    kernel = njit(cache=False, nogil=True)(kernels.categorical_2.py_func)
    det = DynamicGridDetector()
    tables = det._packed_tables()
    x = np.zeros(64, np.uint8)
    kernel(x, x, x, tables.rows, tables.ranges, x.copy(), x.copy(), 0, 64)
    asm = "\n".join(kernel.inspect_asm(sig) for sig in kernel.signatures)
    counts = _count_asm(asm, ("vpcmpeqb", "vpcmpub", "vpcmpnleub", "vpminub", "vpmaxub",
                              "vpblendvb", "vmovdqu8", "vpternlogq", "vpternlogd", "vpsubb",
                              "vpaddb", "vpshufb"))
    lines = asm.splitlines()
    masked = re.compile(r"\{%k[1-7]\}")
    counts["masked byte ops ({k1..k7})"] = sum(bool(masked.search(line)) for line in lines)
    return counts


def measure_twin_categorical(rng, side, repeats):
    """The NumPy twin on the same categorical inputs: eq. (5) masses, then algorithm1."""
    grids = categorical_inputs(rng, side)
    det = DynamicGridDetector()
    prev = det.step(grids).state

    def twin():
        masses = det._category_masses(det._codes(grids))
        det._float_step(masses, evgrid.algorithm.categorical_posterior(prev, 2))

    return median_time(twin, repeats)


def measure_float(rng, sides, repeats, n, *, twin_max_side, dtype="float64"):
    frame = evgrid.BINARY if n == 2 else FOUR
    itemsize = np.dtype(dtype).itemsize
    rows = []
    for side in sides:
        need = (side * side) * (1 << n) * 8 * 6
        if need > 0.6 * mem_available():
            rows.append({"side": side, "skipped": f"needs ~{need / 2**30:.1f} GiB"})
            continue
        masses = [m.astype(dtype) for m in mass_inputs(rng, side, n)]
        if side * side * (1 << n) * itemsize > 1 << 31:  # seconds per step: keep the run in minutes
            repeats = 3
        row = {"side": side}
        for label, threads in (("step_s", 1), ("step_all_s", None)):
            det = DynamicGridDetector(
                DetectorParams(decision="graded", dtype=dtype, threads=threads), frame=frame
            )
            det.step(masses)
            row[label] = median_time(partial(det.step, masses), repeats, min_time=0.3)
        # The kernel alone, one thread, outputs preallocated.
        cells, size = side * side, 1 << n
        flat = [m.reshape(cells, size) for m in masses]
        prior = det.posterior.reshape(cells, size)
        st, dy = np.empty(cells, np.int8), np.empty(cells, np.bool_)
        post = np.empty((cells, size), dtype)
        _, kernel, args = _fastpath.float_kernel(
            flat, n=n, constants=det._constants, prior_state=None, prior_masses=prior,
            coarse=False, free_mask=det._free_mask, state=st, dynamic=dy, posterior=post,
            dtype=dtype)
        row["kernel_s"] = median_time(partial(kernel, *args, 0, cells), repeats, min_time=0.3)
        if side <= twin_max_side and dtype == "float64":
            prior_grid = det.posterior
            row["twin_s"] = median_time(partial(det._float_step, masses, prior_grid),
                                        max(3, repeats // 3))
        rows.append(row)
        del masses, det, flat, prior, st, dy, post
    return rows


def measure_float32_agreement(rng, n, side=512, steps=10):
    """float32 masses against float64 over a sequence: same decisions, cells within 1e-5 in
    every mass, largest mass difference."""
    frame = evgrid.BINARY if n == 2 else FOUR
    sequence = [mass_inputs(rng, side, n) for _ in range(steps)]
    dets = {dt: DynamicGridDetector(DetectorParams(decision="graded", dtype=dt), frame=frame)
            for dt in ("float64", "float32")}
    same, close, cells, worst = 0, 0, 0, 0.0
    for masses in sequence:
        r64 = dets["float64"].step(masses)
        r32 = dets["float32"].step([m.astype(np.float32) for m in masses])
        same += int(((r64.state == r32.state) & (r64.dynamic == r32.dynamic)).sum())
        diff = np.abs(r64.posterior - r32.posterior).max(axis=-1)
        close += int((diff <= 1e-5).sum())
        cells += r64.state.size
        worst = max(worst, float(diff.max()))
    return {"side": side, "steps": steps, "same_fraction": same / cells,
            "close_fraction": close / cells, "max_mass_diff": worst}


def measure_binary_fold(rng, side, repeats):
    """Binary frame, 1 and 3 sensors: ``binary_step`` against the frame kernel compiled for n = 2.

    Whether ``binary_step`` could be folded into the frame kernel at no cost (issue 11).
    """
    cells = side * side
    base = mass_inputs(rng, side, 2)
    out = {}
    for n_sensors in (1, 3):
        masses = (base * 2)[:n_sensors]
        det = DynamicGridDetector(DetectorParams(alpha_sensors=(0.05,) * n_sensors,
                                                 decision="graded", threads=1))
        det.step(masses)
        flat = tuple(m.reshape(cells, 4) for m in masses)
        prior = det.posterior.reshape(cells, 4)
        st, dy, post = np.empty(cells, np.int8), np.empty(cells, np.bool_), np.empty((cells, 4))
        c, no_state = det._constants, np.empty(0, np.int8)
        weights, targets = _fastpath.subset_weights(2), _fastpath.coarse_targets(2, 1)
        out[n_sensors] = {
            "binary_step": median_time(partial(
                kernels.binary_step, flat, prior, no_state, kernels.PRIOR_MASSES, c, st, dy, post,
                True, 0, cells), repeats, min_time=0.3),
            "frame, n = 2": median_time(partial(
                kernels.frame, flat, prior, no_state, kernels.PRIOR_MASSES, (0, 0), weights, False,
                targets, c, st, dy, post, True, 0, cells), repeats, min_time=0.3),
        }
    return {"side": side, "kernel_s": out}


def measure_frame_written_out(rng, side, repeats):
    """4-element, two sensors, graded: the kernel written out for n = 4 (``evgrid._kernels.frames``)
    against the general frame kernel (``kernels.frame``, the one it replaced), kernels alone, one
    thread, the same inputs, calls alternating so that both see the same load."""
    cells, size = side * side, 16
    out = {}
    for dtype in ("float64", "float32"):
        masses = [m.astype(dtype) for m in mass_inputs(rng, side, 4)]
        det = DynamicGridDetector(DetectorParams(decision="graded", dtype=dtype, threads=1),
                                  frame=FOUR)
        det.step(masses)
        flat = [m.reshape(cells, size) for m in masses]
        prior = det.posterior.reshape(cells, size)
        st, dy = np.empty(cells, np.int8), np.empty(cells, np.bool_)
        post = np.empty((cells, size), dtype)
        _, written, args = _fastpath.float_kernel(
            flat, n=4, constants=det._constants, prior_state=None, prior_masses=prior, coarse=False,
            free_mask=det._free_mask, state=st, dynamic=dy, posterior=post, dtype=dtype)
        general_args = (tuple(flat), prior, np.empty(0, np.int8), kernels.PRIOR_MASSES, (0,) * 4,
                        _fastpath.subset_weights(4), False,
                        _fastpath.coarse_targets(4, det._free_mask), det._constants, st, dy, post,
                        True)
        calls = {"written out": partial(written, *args, 0, cells),
                 "general": partial(kernels.frame, *general_args, 0, cells)}
        times: dict[str, list[float]] = {k: [] for k in calls}
        for call in calls.values():
            call()
        for _ in range(repeats):
            for label, call in calls.items():
                t0 = time.perf_counter()
                call()
                times[label].append(time.perf_counter() - t0)
        out[dtype] = {k: float(np.median(v)) for k, v in times.items()}
    return {"side": side, "kernel_s": out}


def measure_pyds(rng, side, repeats):
    grids = categorical_inputs(rng, side)
    prev = rng.integers(-1, 2, size=(side, side)).astype(np.int8)
    params = DetectorParams()
    kw = dict(alpha_sensors=params.alpha_sensors, alpha_pred=params.alpha_pred,
              thresholds=evgrid.paper_thresholds(params.alpha_pred))
    state, dynamic = peers.pyds_step(grids, prev, **kw)
    det = DynamicGridDetector()
    ours = det._apply_table(prev, grids)
    agree = bool((state == ours[0]).all() and (dynamic == ours[1]).all())
    t = median_time(lambda: peers.pyds_step(grids, prev, **kw), repeats)
    return {"side": side, "time_s": t, "agrees": agree}


def measure_torchbelief(rng, sides, repeats, n):
    reason = peers.torchbelief_available()
    if reason is not None:
        return {"unavailable": reason}
    import torch

    torch.set_num_threads(1)
    frame = evgrid.BINARY if n == 2 else FOUR
    rows = []
    for side in sides:
        masses = mass_inputs(rng, side, n)
        det = DynamicGridDetector(DetectorParams(decision="graded"), frame=frame)
        det.step(masses)
        prior = det.posterior
        res = det.step(masses)
        t_masses = [torch.from_numpy(m) for m in masses]
        t_prior = torch.from_numpy(prior)
        kw = dict(alpha_pred=0.2, thresholds=det.thresholds, n=n)
        state, dynamic, _ = peers.torchbelief_step(t_masses, t_prior, **kw)
        agree = float(((state.numpy() == res.state) & (dynamic.numpy() == res.dynamic)).mean())
        t = median_time(partial(peers.torchbelief_step, t_masses, t_prior, **kw), repeats)
        rows.append({"side": side, "time_s": t, "agree_fraction": agree})
    return {"rows": rows, "version": f"torch {torch.__version__}, torchbelief "
            + __import__("importlib.metadata").metadata.version("torchbelief")}


def measure_raycast(rng, repeats):
    from evgrid.grid import GridGeometry
    from evgrid.sensors import Scan, scan_to_grid

    n_beams, max_range, resolution = 1081, 30.0, 0.05
    side = int(round(2 * max_range / resolution))
    geometry = GridGeometry(resolution=resolution, shape=(side, side),
                            origin=(-max_range, -max_range))
    ranges = rng.uniform(0.5, max_range, n_beams)
    ranges[rng.random(n_beams) < 0.1] = np.inf  # some beams without a return
    scan = Scan(ranges=ranges, angle_min=-3 * np.pi / 4,
                angle_increment=1.5 * np.pi / (n_beams - 1), range_min=0.05, range_max=max_range)
    pose = (0.0, 0.0, 0.1)
    scan_to_grid(scan, geometry, pose)
    t = median_time(lambda: scan_to_grid(scan, geometry, pose), repeats, min_time=0.5)
    return {"beams": n_beams, "grid": side, "time_s": t}


_SUBPROCESS_COLD = textwrap.dedent(
    """
    import os, time, json
    t0 = time.perf_counter()
    import numpy as np, evgrid
    t1 = time.perf_counter()
    det = evgrid.DynamicGridDetector()
    g = np.zeros((160, 160), np.int8)
    det.step([g, g])
    t2 = time.perf_counter()
    m = evgrid.vacuous((160, 160))
    evgrid.DynamicGridDetector(evgrid.DetectorParams(decision="graded")).step([m, m])
    t3 = time.perf_counter()
    print(json.dumps({"import_s": t1 - t0, "first_categorical_s": t2 - t1,
                      "first_graded_s": t3 - t2}))
    """
)


def measure_cold_start() -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = {}
        for label in ("empty cache", "warm cache"):
            proc = subprocess.run([sys.executable, "-c", _SUBPROCESS_COLD], env=env,
                                  capture_output=True, text=True, check=True)
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
        out["cache files"] = sum(1 for _ in Path(cache).rglob("*.nbc"))
    return out


_SUBPROCESS_MEMORY = textwrap.dedent(
    """
    import json, tracemalloc, numpy as np, evgrid
    from evgrid import DetectorParams, DynamicGridDetector
    kind, side = {kind!r}, {side}
    rng = np.random.default_rng(0)
    if kind == "categorical":
        det = DynamicGridDetector()
        grids = [rng.choice(np.array([-1, 0, 100], np.int8), size=(side, side)) for _ in range(2)]
    else:
        det = DynamicGridDetector(DetectorParams(decision="graded"))
        tile = rng.dirichlet(np.ones(4), size=(256, 256))
        grids = [np.ascontiguousarray(np.tile(tile, (side // 256, side // 256, 1)))
                 for _ in range(2)]
    det.step(grids)
    inputs = sum(g.nbytes for g in grids)
    tracemalloc.start()
    res = det.step(grids)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # VmHWM: this process's peak RSS (ru_maxrss would include the forking parent's).
    rss = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM")][0]
    print(json.dumps({{"step_peak_bytes": peak, "inputs_bytes": inputs, "max_rss_bytes": rss}}))
    """
)


def measure_memory(kind: str, side: int) -> dict:
    code = _SUBPROCESS_MEMORY.format(kind=kind, side=side)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


_SUBPROCESS_PIPELINE = textwrap.dedent(
    """
    import json, sys, time
    import evgrid.pipeline as pipeline
    times = []
    original = pipeline.Pipeline.step
    def timed(self, *args, **kwargs):
        t0 = time.perf_counter()
        out = original(self, *args, **kwargs)
        times.append(time.perf_counter() - t0)
        return out
    pipeline.Pipeline.step = timed
    from evgrid.cli import main
    t0 = time.perf_counter()
    rc = main(sys.argv[1:])
    total = time.perf_counter() - t0
    print(json.dumps({{"rc": rc, "steps": len(times), "total_s": total,
                      "step_median_s": sorted(times)[len(times) // 2] if times else None}}))
    """
)


def measure_pipeline(bag: Path) -> dict:
    if not (REPO / "src" / "evgrid" / "pipeline.py").exists():
        return {"skipped": "src/evgrid/pipeline.py does not exist"}
    if not bag.exists():
        return {"skipped": f"{bag} not found"}
    with tempfile.TemporaryDirectory() as out:
        args = ["run", str(bag), "--sensor", "/front_scan@front_scanner=0.23565,-0.0005,0",
                "--sensor", "/rear_scan@rear_scanner=-0.23832,0.00542,3.141592", "--out", out]
        proc = subprocess.run([sys.executable, "-c", _SUBPROCESS_PIPELINE.format(), *args],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            last = (proc.stderr.strip().splitlines() or ["?"])[-1]
            return {"skipped": "evgrid run failed: " + last}
        result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["command"] = "evgrid " + " ".join(a if a != out else "OUT" for a in args)
    return result


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def _t(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.1f} µs"
    if seconds < 1:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def _report_bound_and_steps(results: dict, quick: bool) -> list[str]:
    bw = results["bandwidth"]
    bound_bw, bound_all = bw["numba"], bw["numba_all"]
    t = bw["threads"]
    lines = ["# evgrid benchmark results", "",
             f"Produced by `python benchmarks/run.py{' --quick' if quick else ''}` on "
             f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(results['started']))}; "
             f"{results['elapsed']:.0f} s. Medians over repeats; 1 thread and all {t} threads. "
             "See `benchmarks/README.md` for what each row means.", "",
             "## Machine and versions", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in results["machine"].items()]
    lines += ["", "## Memory bandwidth (the bound)", "",
              "Copy of a 256 MiB array, counted as bytes read + bytes written per second.", "",
              "| copy | GB/s |", "|---|---|",
              "| `np.copyto` (glibc memcpy, non-temporal stores), 1 thread | "
              f"{bw['numpy'] / 1e9:.2f} |",
              f"| numba loop (`dst[i] = src[i]`, ordinary stores, as the kernels), 1 thread | "
              f"{bound_bw / 1e9:.2f} |",
              f"| numba loop on {t} threads over row blocks (as the kernels) | "
              f"{bound_all / 1e9:.2f} |",
              "",
              "A path's **bound** is numba-loop bandwidth / bytes per cell (the kernels use "
              "ordinary stores, like that loop): the 1-thread copy for 1-thread rates, the "
              "all-thread copy for all-thread rates.", "",
              "| path (2 sensors) | bytes per cell | bound, 1 thread, cells/s | "
              "bound, all threads |",
              "|---|---|---|---|"]
    for path, b in BYTES_PER_CELL.items():
        lines.append(f"| {path} | {b} | {_rate(bound_bw / b)} | {_rate(bound_all / b)} |")
    lines += ["", "## Detector step, cells/s", "",
              "`step` is `DynamicGridDetector.step` in a steady loop (the public call: checks, "
              "output arrays from the detector's pool, kernel), with `DetectorParams(threads=1)` "
              f"and with all {t} threads; `kernel` is the compiled kernel alone, one thread, "
              "outputs preallocated. Fractions are of the path's bound (1-thread bound for "
              "1-thread rates, all-thread bound for all-thread rates).", "",
              "| path | grid | step, 1 thread | cells/s | fraction of bound | step, all threads | "
              "cells/s | fraction of bound | speed-up | kernel cells/s (fraction) | NumPy twin "
              "cells/s | step / twin |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    twin_cat = results.get("twin_categorical")
    for path in PATHS:
        b = BYTES_PER_CELL[path]
        for row in results[path]:
            side = row["side"]
            cells = side * side
            if "skipped" in row:
                lines.append(f"| {path} | {side}² | not measured ({row['skipped']}) |" + " |" * 9)
                continue
            rate, rate_all = cells / row["step_s"], cells / row["step_all_s"]
            krate = cells / row["kernel_s"]
            twin = ratio = ""
            twin_s = row.get("twin_s")
            if path == "categorical" and twin_cat and twin_cat["side"] == side:
                twin_s = twin_cat["time_s"]
            if twin_s:
                twin = _rate(cells / twin_s)
                ratio = f"{twin_s / row['step_s']:.0f}×"
            lines.append(
                f"| {path} | {side}² | {_t(row['step_s'])} | {_rate(rate)} | "
                f"{rate * b / bound_bw:.2f} | "
                f"{_t(row['step_all_s'])} | {_rate(rate_all)} | {rate_all * b / bound_all:.2f} | "
                f"{rate_all / rate:.2f}× | {_rate(krate)} ({krate * b / bound_bw:.2f}) | {twin} | "
                f"{ratio} |")
    asm = results.get("categorical_assembly")
    if asm:
        lines += ["", "### What the compiler made of the categorical kernel", "",
                  "`evgrid._kernels.detector.categorical_2.inspect_asm(...)`, counted:", "",
                  "| | count |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in asm.items()]
    lines += _assembly_by_dtype(
        results.get("binary_assembly"), "the binary kernel",
        "`evgrid._kernels.detector.binary_2.inspect_asm(...)` (graded, the posterior "
        "carried over), counted: the six specialised cell loops (one per prior mode "
        "and posterior write) of one compilation; a packed division (`vdivpd`, "
        "`vdivps`) divides 4 float64 or 8 float32 cells at once on ymm registers.")
    lines += _assembly_by_dtype(
        results.get("frame_assembly"), "the 4-element frame kernel",
        "`evgrid._kernels.frames.frame_kernel(4, PRIOR_MASSES, True).inspect_asm(...)` "
        "(two sensors, graded, the posterior carried over; one cell loop), counted: "
        "packed ops on ymm registers work on 4 float64 or 8 float32 cells at once; "
        "each cell's 16 masses are gathered (`vgather*`) from the (N, 16) layout, or "
        "assembled from 128-bit halves (`vinsertf128`) where LLVM's cost model for the host "
        "prices gathers high (AMD Zen), and the posterior scattered (`vscatter*`, AVX-512) "
        "or stored in halves; the scalar ops are the loop's remainder.")
    agree = results.get("float32_agreement")
    if agree:
        lines += ["", "### float32 masses against float64", "",
                  "`DetectorParams(dtype=\"float32\")` against the float64 default on the same "
                  "inputs (graded decision, a sequence of steps, the posterior carried over). The "
                  "binary and 4-element kernels (two sensors) compute in float32, with every "
                  f"threshold's slack widened by {_fastpath.FLOAT32_SLACK:g} "
                  "(`_fastpath.float32_constants`). A cell whose step-3 outcome differs (a value "
                  "within the "
                  "slack of a threshold) differs in its masses by up to 1, and the difference is "
                  "carried over with its posterior:", "",
                  "| frame | grid × steps | cells with the same state and dynamic flag | "
                  "cells within 1e-5 in every mass | largest mass difference |",
                  "|---|---|---|---|---|"]
        for frame, r in agree.items():
            close = r.get("close_fraction")
            close_text = "" if close is None else f"{close * 100:.4f} %"
            lines.append(f"| {frame} | {r['side']}² × {r['steps']} | "
                         f"{r['same_fraction'] * 100:.4f} % | "
                         f"{close_text} | {r['max_mass_diff']:.2g} |")
    written = results.get("frame_written_out")
    if written:
        cells = written["side"] ** 2
        lines += ["", "### 4-element: the kernel written out for n = 4 against the general one", "",
                  f"Kernels alone, two sensors, graded, one thread, {written['side']}², calls "
                  "alternating (medians): `evgrid._kernels.frames.frame_kernel(4, ...)` against "
                  "`evgrid._kernels.detector.frame` (the general frame kernel, which served n = 4 "
                  "before and still serves 1 or 3+ sensors, `agreement=\"coarse\"` and n ≥ 5). "
                  "In float32 the general kernel computes in float64.", "",
                  "| masses | general cells/s | written out cells/s | written out / general |",
                  "|---|---|---|---|"]
        for dtype, t in written["kernel_s"].items():
            g, w = t["general"], t["written out"]
            lines.append(f"| {dtype} | {_rate(cells / g)} | {_rate(cells / w)} | {g / w:.2f} |")
    fold = results.get("binary_fold")
    if fold:
        lines += ["", "### Binary frame with 1 or 3 sensors: `binary_step` or the frame kernel", "",
                  "Kernels alone, graded, one thread, "
                  f"{fold['side']}²: could `binary_step` be folded into the frame kernel compiled "
                  "for n = 2 at no cost?", "", "| sensors | `binary_step` cells/s | frame kernel, "
                  "n = 2, cells/s | frame / binary_step |", "|---|---|---|---|"]
        for n_sensors, t in fold["kernel_s"].items():
            b, f = t["binary_step"], t["frame, n = 2"]
            lines.append(f"| {n_sensors} | {_rate(fold['side'] ** 2 / b)} | "
                         f"{_rate(fold['side'] ** 2 / f)} | "
                         f"{b / f:.2f} |")
    return lines


def _assembly_by_dtype(counts: dict | None, kernel: str, text: str) -> list:
    """The report section "What the compiler made of ``kernel``": ``text``, then a table of the
    instruction counts by dtype (``counts``: {"float64": {op: n}, "float32": {...}}); none
    when the run has no counts."""
    if not counts:
        return []
    keys = list(dict.fromkeys(k for by_op in counts.values() for k in by_op))
    return (["", f"### What the compiler made of {kernel}", "", text, "",
             "| | float64 | float32 |", "|---|---|---|"]
            + [f"| {k} | {counts.get('float64', {}).get(k, 0)} | "
               f"{counts.get('float32', {}).get(k, 0)} |" for k in keys])


def report(results: dict, quick: bool) -> str:
    bw = results["bandwidth"]
    bound_bw = bw["numba"]
    lines = _report_bound_and_steps(results, quick)

    # Peers.
    lines += ["", "## Peers", ""]
    py = results["pyds"]
    pyds_rate = py["side"] ** 2 / py["time_s"]
    cat_rows = {r["side"]: r["side"] ** 2 / r["step_s"] for r in results["categorical"]}
    lines += ["| peer | what | grid | cells/s | evgrid path | evgrid cells/s | evgrid / peer | "
              "agrees |",
              "|---|---|---|---|---|---|---|---|"]
    for side, rate in cat_rows.items():
        lines.append(f"| py-dempster-shafer {results['pyds_version']} | per-cell Algorithm 1, "
                     "categorical inputs (`benchmarks/peers.py`) | "
                     f"{py['side']}² | {_rate(pyds_rate)} | "
                     f"categorical {side}² | {_rate(rate)} | {rate / pyds_rate:,.0f}× | "
                     f"{'yes' if py['agrees'] else 'NO'} |")
    tb = results["torchbelief"]
    if "unavailable" in tb:
        lines.append(f"| torchbelief | not measured: {tb['unavailable']} | | | | | | |")
    else:
        for n_label, key in (("binary", "graded binary"), ("4-element", "graded 4-element")):
            ours = {r["side"]: r for r in results[key] if "skipped" not in r}
            for row in tb[n_label]["rows"]:
                side = row["side"]
                if side not in ours:
                    continue
                rate = side ** 2 / row["time_s"]
                our = side ** 2 / ours[side]["step_s"]
                lines.append(f"| torchbelief ({tb[n_label]['version']}, CPU, 1 thread) | "
                             f"vectorised Algorithm 1, graded {n_label} | {side}² | "
                             f"{_rate(rate)} | graded {n_label} {side}² | {_rate(our)} | "
                             f"{our / rate:.1f}× | {row['agree_fraction'] * 100:.2f} % of cells |")
    lines += ["", "The NumPy twin (`evgrid.algorithm1`, plain vectorised NumPy) is in the step "
                  "table above."]

    # Ray casting, pipeline, memory, cold start.
    rc = results["raycast"]
    lines += ["", "## Ray casting", "",
              f"`evgrid.sensors.scan_to_grid`: one {rc['beams']}-beam scan, ranges uniform in "
              f"0.5..30 m (10 % no return, cleared to 30 m), into a {rc['grid']}² grid at 0.05 m.",
              "", "| time per scan | beams/s | target |", "|---|---|---|",
              f"| {_t(rc['time_s'])} | {_rate(rc['beams'] / rc['time_s'])} | ≤ 1 ms: "
              f"{'met' if rc['time_s'] <= 1e-3 else 'MISSED'} |"]
    pl = results["pipeline"]
    lines += ["", "## `evgrid run` pipeline", ""]
    if "skipped" in pl:
        lines.append(f"Not measured: {pl['skipped']}.")
    else:
        lines += [f"`{pl['command']}` (two lasers, 10 Hz): {pl['steps']} steps.", "",
                  "| per scan, `Pipeline.step` (median) | per scan, whole command (reading, "
                  "writing, pictures) | steps/s of the whole command |", "|---|---|---|",
                  f"| {_t(pl['step_median_s'])} | {_t(pl['total_s'] / pl['steps'])} | "
                  f"{pl['steps'] / pl['total_s']:.0f} |"]
    lines += ["", "## Memory peak of one 4096² step", "",
              "`tracemalloc` peak during one `step` (NumPy's allocations, inputs excluded), and "
              "the process's peak RSS (`VmHWM`: interpreter, NumPy, numba and the inputs "
              "included).", "", "| path | inputs | step peak | max RSS |", "|---|---|---|---|"]
    for kind, m in results["memory"].items():
        if "skipped" in m:
            lines.append(f"| {kind} | not measured ({m['skipped']}) | | |")
            continue
        lines.append(f"| {kind} | {m['inputs_bytes'] / 2**20:.0f} MiB | "
                     f"{m['step_peak_bytes'] / 2**20:.0f} MiB | "
                     f"{m['max_rss_bytes'] / 2**20:.0f} MiB |")
    cs = results["cold_start"]
    lines += ["", "## JIT cold start", "",
              "A fresh interpreter: `import evgrid`, then a first 160² step, with "
              "`NUMBA_CACHE_DIR` pointing to an empty temporary folder, then again with the cache "
              "it left "
              f"({cs['cache files']} compiled kernels). With a warm cache, the first step's time "
              "is numba's one-off start-up in a process (its target registries: "
              "`numba.core.cpu.load_additional_registries` imports `numba.np.*`, ~0.4 s under "
              "cProfile), not compilation.", "",
              "| cache | import evgrid | first categorical step | first graded step |",
              "|---|---|---|---|"]
    for label in ("empty cache", "warm cache"):
        c = cs[label]
        lines.append(f"| {label} | {_t(c['import_s'])} | {_t(c['first_categorical_s'])} | "
                     f"{_t(c['first_graded_s'])} |")

    # Targets.
    lines += ["", "## Targets", "", "| target | measured | met |", "|---|---|---|"]
    cat = {r["side"]: r for r in results["categorical"]}
    graded = {r["side"]: r for r in results["graded binary"] if "skipped" not in r}

    def frac(row, path):
        return row["side"] ** 2 / row["step_s"] * BYTES_PER_CELL[path] / bound_bw

    for path, target in (("categorical", 0.7), ("graded binary", 0.75), ("graded 4-element", 0.4)):
        rows = {r["side"]: r for r in results[path] if "skipped" not in r}
        if not rows:
            continue
        big = rows[max(rows)]
        f = frac(big, path)
        kf = big["side"] ** 2 / big["kernel_s"] * BYTES_PER_CELL[path] / bound_bw
        lines.append(f"| {path} ≥ {target} of its bound, 1 thread | {f:.2f} at {big['side']}² "
                     f"({_rate(big['side'] ** 2 / big['step_s'])}cells/s; kernel alone {kf:.2f}) | "
                     f"{'yes' if f >= target else 'no'} |")
    for path, target in (("graded 4-element", 1.7), ("graded binary", None), ("categorical", None)):
        rows = {r["side"]: r for r in results[path] if "skipped" not in r}
        if not rows:
            continue
        big = rows[max(rows)]
        speedup = big["step_s"] / big["step_all_s"]
        goal = f"≥ {target}×" if target else "(reported)"
        met = ("yes" if speedup >= target else "no") if target else ""
        lines.append(f"| {path}: all {bw['threads']} threads vs 1, {goal} | {speedup:.2f}× at "
                     f"{big['side']}² | {met} |")
    twin_rows = [r for r in graded.values() if "twin_s" in r]
    if twin_rows:
        r = max(twin_rows, key=lambda r: r["side"])
        ratio = r["twin_s"] / r["step_s"]
        lines.append(f"| graded binary ≥ 10× the NumPy twin | {ratio:.1f}× at {r['side']}² | "
                     f"{'yes' if ratio >= 10 else 'no'} |")
    if 160 in cat:
        lines.append(f"| 160² step ≤ 100 µs | {_t(cat[160]['step_s'])} | "
                     f"{'yes' if cat[160]['step_s'] <= 1e-4 else 'no'} |")
    lines.append(f"| 1081-beam scan ≤ 1 ms | {_t(rc['time_s'])} | "
                 f"{'yes' if rc['time_s'] <= 1e-3 else 'no'} |")
    if 4096 in cat:
        ratio = cat_rows[4096] / pyds_rate
        lines.append(f"| categorical ≥ 1000× pyds | {ratio:,.0f}× (4096²) | "
                     f"{'yes' if ratio >= 1000 else 'no'} |")
    # What bounds each path: a kernel whose in-cache rate (160², inputs in L1/L2) is no better
    # than its rate at 4096² (inputs in DRAM) is bound by its arithmetic, not by memory.
    # These notes are derived here, never stored in ``results``: report() changes nothing it is
    # given, so a second call (or a rebuild from RESULTS.json) gives the same text.
    notes = list(results.get("notes", ()))
    for path in PATHS:
        rows = {r["side"]: r for r in results[path] if "skipped" not in r}
        if 160 in rows and len(rows) > 1:
            big = rows[max(rows)]
            small_rate = 160 ** 2 / rows[160]["kernel_s"]
            big_rate = big["side"] ** 2 / big["kernel_s"]
            fraction = big_rate * BYTES_PER_CELL[path] / bound_bw
            if fraction >= 0.7:
                kind = "bandwidth-bound at the large grid"
            elif small_rate < 1.3 * big_rate:
                kind = "arithmetic-bound (the in-cache rate is not higher than the DRAM one)"
            else:
                kind = (f"slower out of cache yet at {fraction:.2f} of the bandwidth bound: "
                        "arithmetic plus cache/TLB misses, not bandwidth")
            extra = big["step_s"] - big["kernel_s"]
            if extra > 0.05 * big["kernel_s"]:
                overhead = (f"the step's extra time over the kernel at {big['side']}² "
                            f"({_t(extra)}) "
                            "is the Python wrapper and any output array the pool could not reuse")
            else:
                overhead = (f"the step costs the kernel's time at {big['side']}² (within 5 %): its "
                            "outputs come from the detector's pool of dropped results, not from "
                            "freshly paged memory")
            note = (f"{path}: kernel {_rate(small_rate)}cells/s at 160² (in cache) vs "
                    f"{_rate(big_rate)}cells/s at {big['side']}²: {kind}; {overhead}.")
            if note not in notes:  # a RESULTS.json written before holds them already
                notes.append(note)
    if notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats; no 4096² float grids")
    parser.add_argument("--out", type=Path, default=HERE / "RESULTS.md")
    parser.add_argument(
        "--bag", type=Path,
        default=REPO / ".." / "shared" / "data" / "obstacle_detector" / "scans_demo.bag",
    )
    args = parser.parse_args(argv)
    repeats = 5 if args.quick else 11
    rng = np.random.default_rng(2019)
    started = time.time()
    results = {"started": started, "machine": machine(), "notes": []}

    def log(msg):
        print(f"[{time.time() - started:6.1f} s] {msg}", file=sys.stderr, flush=True)

    log("bandwidth")
    results["bandwidth"] = bandwidth(repeats)
    log("categorical path")
    results["categorical"] = measure_categorical(rng, (160, 1024, 4096), repeats)
    results["categorical_assembly"] = categorical_assembly()
    results["binary_assembly"] = binary_assembly()
    results["frame_assembly"] = frame_assembly()
    results["twin_categorical"] = {"side": 1024, "time_s": measure_twin_categorical(rng, 1024, 3)}
    float_sides = (160, 1024) if args.quick else (160, 1024, 4096)
    for dtype in ("float64", "float32"):
        suffix = "" if dtype == "float64" else " float32"
        log(f"graded binary{suffix}")
        results["graded binary" + suffix] = measure_float(rng, float_sides, repeats, 2,
                                                          twin_max_side=1024, dtype=dtype)
        log(f"graded 4-element{suffix}")
        results["graded 4-element" + suffix] = measure_float(
            rng, float_sides, max(3, repeats // 2), 4, twin_max_side=1024, dtype=dtype)
    log("float32 agreement")
    results["float32_agreement"] = {"binary": measure_float32_agreement(rng, 2),
                                    "4-element": measure_float32_agreement(rng, 4)}
    log("4-element: written-out kernel against the general one")
    results["frame_written_out"] = measure_frame_written_out(rng, 1024, repeats)
    log("binary frame, 1 and 3 sensors")
    results["binary_fold"] = measure_binary_fold(rng, 1024, repeats)
    log("pyds peer")
    import importlib.metadata

    results["pyds_version"] = importlib.metadata.version("py-dempster-shafer")
    results["pyds"] = measure_pyds(rng, 32, 3)
    log("torchbelief peer")
    tb = {}
    for n, label in ((2, "binary"), (4, "4-element")):
        got = measure_torchbelief(rng, (160, 1024), max(3, repeats // 2), n)
        if "unavailable" in got:
            tb = got
            break
        tb[label] = got
    results["torchbelief"] = tb
    log("ray casting")
    results["raycast"] = measure_raycast(rng, repeats)
    log("pipeline")
    results["pipeline"] = measure_pipeline(args.bag.resolve())
    log("memory")
    results["memory"] = {"categorical": measure_memory("categorical", 4096)}
    if mem_available() > 6 * 2**30:
        results["memory"]["graded binary"] = measure_memory("graded", 4096)
    else:
        results["memory"]["graded binary"] = {"skipped": "less than 6 GiB available"}
    log("cold start")
    results["cold_start"] = measure_cold_start()
    results["elapsed"] = time.time() - started
    text = report(results, args.quick)
    tmp = args.out.with_suffix(".md.tmp")
    tmp.write_text(text)
    os.replace(tmp, args.out)
    raw = args.out.with_suffix(".json")
    raw.write_text(json.dumps(results, indent=1, default=str))
    log(f"wrote {args.out}")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
