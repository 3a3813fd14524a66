"""The compiled fast paths against the float path (``algorithm1``) and the per-cell reference.

The categorical fast path (transition table applied by a kernel) and the fused float kernels must
take the same decisions as :func:`evgrid.algorithm.algorithm1` and as ``tests/reference.py``,
cell for cell, and store the same masses within 1e-12.
"""

from __future__ import annotations

import itertools
import platform
import re

import llvmlite.binding as llvm
import numba
import numpy as np
import pytest
import reference as ref

import evgrid
from conftest import random_masses
from evgrid import DetectorParams, DynamicGridDetector, Frame, _fastpath
from evgrid._kernels import detector as kernels
from evgrid._kernels import frames
from evgrid.algorithm import algorithm1, categorical_posterior
from evgrid.errors import InputFormatError, MassError
from evgrid.sensors import categorise_occupancy, occupancy_to_masses

BINARY = ("free", "occupied")
BINARY_FRAME = Frame(BINARY)
FOUR = ("free", "human", "robot", "other")
VALUES = np.array([-1, 0, 100], np.int8)


def _float_twin(det: DynamicGridDetector, grids, prev_state):
    """The float path on the same categorical inputs: eq. (5) masses, categorical prior."""
    p = det.params
    cats = [categorise_occupancy(g, occupied_thresh=p.occupied_thresh, free_thresh=p.free_thresh)
            for g in grids]
    masses = [occupancy_to_masses(c, a, frame=det.frame, occupied=det.occupied)
              for c, a in zip(cats, p.alpha_sensors)]
    return det._float_step(masses, categorical_posterior(prev_state, det.frame.n))


def _reference_cells(det: DynamicGridDetector, grids, prev_state):
    """The per-cell reference (tests/reference.py) on every cell, as (state, dynamic) arrays."""
    p, elements = det.params, det.frame.elements
    t = det.thresholds
    occupied = frozenset(e for e in elements if e != "free")
    state = np.empty(prev_state.shape, np.int8)
    dynamic = np.empty(prev_state.shape, bool)
    for cell in np.ndindex(prev_state.shape):
        value = [int(c[cell]) for c in
                 (categorise_occupancy(g, occupied_thresh=p.occupied_thresh,
                                       free_thresh=p.free_thresh) for g in grids)]
        sensors = [ref.sensor_mass(v, a, elements, occupied)
                   for v, a in zip(value, p.alpha_sensors)]
        s = int(prev_state[cell])
        prior = {frozenset(elements) if s < 0 else frozenset({elements[s]}): 1.0}
        r = ref.algorithm1_cell(sensors, prior, elements, alpha_pred=p.alpha_pred, eps=t.epsilon,
                                eta=t.eta, delta=t.delta, temporal_conflict=p.temporal_conflict,
                                decision=p.decision)
        state[cell], dynamic[cell] = r["state"], r["dynamic"]
    return state, dynamic


# ---- the categorical fast path: every combination ---------------------------------------------


@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
@pytest.mark.parametrize("elements", [BINARY, FOUR], ids=["binary", "four"])
@pytest.mark.parametrize("n_sensors", [1, 2, 3])
def test_every_categorical_combination(n_sensors, elements, temporal_conflict):
    frame = Frame(elements)
    params = DetectorParams(alpha_sensors=(0.05, 0.1, 0.2)[:n_sensors],
                            temporal_conflict=temporal_conflict)
    det = DynamicGridDetector(params, frame=frame)
    # Every (previous state, sensor values...) case, once per cell of a 1-row grid. Values
    # 1..99 go through map_server's rule: 10 is free, 50 unknown, 80 occupied.
    inputs = np.array([-1, 0, 100, 10, 50, 80], np.int8)
    combos = list(itertools.product(range(-1, frame.n), *[inputs] * n_sensors))
    prev = np.array([[c[0] for c in combos]], np.int8)
    grids = [np.array([[c[1 + s] for c in combos]], np.int8) for s in range(n_sensors)]

    state, dynamic = det._apply_table(prev, grids)
    twin = _float_twin(det, grids, prev)
    np.testing.assert_array_equal(state, twin["state"])
    np.testing.assert_array_equal(dynamic, twin["dynamic"])
    ref_state, ref_dynamic = _reference_cells(det, grids, prev)
    np.testing.assert_array_equal(state, ref_state)
    np.testing.assert_array_equal(dynamic, ref_dynamic)
    assert state.dtype == np.int8 and dynamic.dtype == np.bool_


def test_register_kernels_agree_with_the_table_in_memory(rng):
    # The one- and two-sensor kernels select entries in registers; the general one reads the
    # packed table in memory. Every value -1..100, and invalid ones.
    for n_sensors in (1, 2):
        det = DynamicGridDetector(DetectorParams(alpha_sensors=(0.05,) * n_sensors))
        tables = det._packed_tables()
        assert tables.rows is not None
        grids = [rng.integers(-1, 101, size=5000).astype(np.int8) for _ in range(n_sensors)]
        prev = rng.integers(-1, 2, size=5000).astype(np.int8)
        out_fast = (np.empty(5000, np.uint8), np.empty(5000, np.uint8))
        out_general = (np.empty(5000, np.uint8), np.empty(5000, np.uint8))
        raw = [g.view(np.uint8) for g in grids]
        p = prev.view(np.uint8)
        if n_sensors == 1:
            invalid = kernels.categorical_1(raw[0], p, tables.rows, tables.ranges, *out_fast, 0,
                                            5000)
        else:
            invalid = kernels.categorical_2(raw[0], raw[1], p, tables.rows, tables.ranges,
                                            *out_fast, 0, 5000)
        invalid_general = kernels.categorical_n(tuple(raw), p, det.category_lut, tables.general,
                                                *out_general, 0, 5000)
        assert not invalid and not invalid_general
        np.testing.assert_array_equal(out_fast[0], out_general[0])
        np.testing.assert_array_equal(out_fast[1], out_general[1])
        for bad in (-2, 101, 127, -128):
            raw[0][1234] = np.int8(bad).view(np.uint8)
            if n_sensors == 1:
                assert kernels.categorical_1(raw[0], p, tables.rows, tables.ranges, *out_fast,
                                             0, 5000)
            else:
                assert kernels.categorical_2(raw[0], raw[1], p, tables.rows, tables.ranges,
                                             *out_fast, 0, 5000)
            assert kernels.categorical_n(tuple(raw), p, det.category_lut, tables.general,
                                         *out_general, 0, 5000)


@pytest.mark.parametrize("free_thresh, occupied_thresh", [(0.196, 0.65), (0.0, 1.0), (0.5, 0.5)])
def test_code_ranges_reproduce_the_category_lut(free_thresh, occupied_thresh):
    det = DynamicGridDetector(DetectorParams(free_thresh=free_thresh,
                                             occupied_thresh=occupied_thresh))
    lut = det.category_lut
    ranges = det._packed_tables().ranges
    values = np.arange(-1, 101).astype(np.int8).view(np.uint8)
    codes = [kernels._code(v, ranges) for v in values]
    np.testing.assert_array_equal(codes, lut[values])


@pytest.mark.parametrize("n_sensors", [1, 2, 3])
def test_random_categorical_sequences_match_the_float_path(rng, n_sensors):
    params = DetectorParams(alpha_sensors=(0.05, 0.1, 0.2)[:n_sensors])
    det = DynamicGridDetector(params)
    values = np.array([-1, 0, 100, 100, 0, 5, 30, 70, 99], np.int8)
    prev = np.full((40, 50), -1, np.int8)
    for _ in range(6):
        grids = [rng.choice(values, size=(40, 50)) for _ in range(n_sensors)]
        res = det.step(grids)
        twin = _float_twin(det, grids, prev)
        np.testing.assert_array_equal(res.state, twin["state"])
        np.testing.assert_array_equal(res.dynamic, twin["dynamic"])
        # The lazy heavy fields come from the same float path.
        np.testing.assert_array_equal(res.evolution, twin["evolution"])
        np.testing.assert_array_equal(res.posterior, twin["posterior"])
        prev = res.state


def test_fast_path_reads_wider_integers_and_strided_views(rng):
    det = DynamicGridDetector()
    base = rng.choice(VALUES, size=(30, 41))
    wide = base.astype(np.int32)
    strided = np.repeat(base, 2, axis=1)[:, ::2]  # a non-contiguous view of the same values
    a = det.step([base, base]).state
    det.reset()
    b = det.step([wide, strided]).state
    np.testing.assert_array_equal(a, b)


def test_invalid_values_raise_the_one_line_error(rng):
    det = DynamicGridDetector()
    good = rng.choice(VALUES, size=(20, 20))
    det.step([good, good])
    for bad_value in (-2, 101, 127, -128):
        bad = good.copy()
        bad[3, 4] = bad_value
        message = rf"sensor 1: .*-1 \(unknown\) or 0..100, found \[{bad_value}\]"
        with pytest.raises(InputFormatError, match=message):
            det.step([good, bad])
    assert det.n_steps == 1  # refused steps change nothing
    three = DynamicGridDetector(DetectorParams(alpha_sensors=(0.05,) * 3))
    with pytest.raises(InputFormatError, match="sensor 2"):
        three.step([good, good, np.full((20, 20), 120, np.int8)])


def test_results_never_alias(rng):
    det = DynamicGridDetector()
    grids = [rng.choice(VALUES, size=(16, 16)) for _ in range(2)]
    first = det.step(grids)
    kept_state, kept_dynamic = first.state.copy(), first.dynamic.copy()
    for _ in range(3):
        det.step([rng.choice(VALUES, size=(16, 16)) for _ in range(2)])
    np.testing.assert_array_equal(first.state, kept_state)
    np.testing.assert_array_equal(first.dynamic, kept_dynamic)


# ---- fused float kernels ------------------------------------------------------------------------


def _sequence(rng, n_steps, n_sensors, n, shape=(23, 29)):
    steps = []
    for _ in range(n_steps):
        grids = []
        for _ in range(n_sensors):
            g = random_masses(rng, shape, n, sparsity=0.5)
            # Sharpen half the cells into sensor-like masses so that decisions happen, and leave
            # a tenth unobserved (vacuous), as a sensor outside its field of view.
            k = rng.integers(0, n, size=shape)
            sharp = rng.random(shape) < 0.5
            g[sharp] = 0.0
            idx = np.nonzero(sharp)
            g[idx + ((1 << k[sharp]),)] = 0.95
            g[idx + ((1 << n) - 1,)] = 0.05
            unseen = rng.random(shape) < 0.1
            g[unseen] = 0.0
            g[unseen, -1] = 1.0
            grids.append(g)
        steps.append(grids)
    return steps


def _reference_step(det, grids, priors):
    """Tests/reference.py's Algorithm 1 on every cell: (state, dynamic, posterior) arrays.

    ``priors`` maps each cell to the reference's own posterior of the previous step (dicts);
    it is updated in place.
    """
    p, t, elements = det.params, det.thresholds, det.frame.elements
    shape = grids[0].shape[:2]
    state = np.empty(shape, np.int8)
    dynamic = np.empty(shape, bool)
    posterior = np.empty(shape + (det.frame.size,))
    for cell in np.ndindex(shape):
        r = ref.algorithm1_cell(
            [ref.to_dict(g[cell], elements) for g in grids],
            priors.get(cell, {frozenset(elements): 1.0}), elements, alpha_pred=p.alpha_pred,
            eps=t.epsilon, eta=t.eta, delta=t.delta, temporal_conflict=p.temporal_conflict,
            decision=p.decision, agreement=p.agreement, coverage=p.coverage)
        state[cell], dynamic[cell] = r["state"], r["dynamic"]
        posterior[cell] = ref.to_array(r["posterior"], elements)
        priors[cell] = r["posterior"]
    return state, dynamic, posterior


@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("decision", ["categorical", "graded"])
@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
@pytest.mark.parametrize("n_sensors", [1, 2, 3])
def test_binary_fused_kernel_matches_algorithm1_and_the_reference(rng, n_sensors, temporal_conflict,
                                                                  decision, coverage):
    params = DetectorParams(alpha_sensors=(0.05,) * n_sensors, decision=decision,
                            temporal_conflict=temporal_conflict, coverage=coverage)
    det = DynamicGridDetector(params)
    prior = evgrid.vacuous((23, 29))
    priors: dict = {}
    for grids in _sequence(rng, 4, n_sensors, 2):
        # Some cells in total conflict and some with m(empty) > 0, to reach every branch.
        grids[0][0, :3] = [0.0, 1.0, 0.0, 0.0]
        if n_sensors > 1:
            grids[1][0, :3] = [0.0, 0.0, 1.0, 0.0]
        grids[0][1, :4] = [0.3, 0.3, 0.2, 0.2]
        res = det.step(grids)
        twin = algorithm1(grids, prior, alpha_pred=params.alpha_pred, thresholds=det.thresholds,
                          temporal_conflict=temporal_conflict, decision=decision,
                          coverage=coverage)
        np.testing.assert_array_equal(res.state, twin["state"])
        np.testing.assert_array_equal(res.dynamic, twin["dynamic"])
        np.testing.assert_array_equal(res.posterior, twin["posterior"])  # bit for bit
        ref_state, ref_dynamic, ref_posterior = _reference_step(det, grids, priors)
        np.testing.assert_array_equal(res.state, ref_state)
        np.testing.assert_array_equal(res.dynamic, ref_dynamic)
        np.testing.assert_allclose(res.posterior, ref_posterior, rtol=0, atol=1e-12)
        if n_sensors > 1:
            # Total conflict between certain sensors: the perception is vacuous, nothing decided.
            assert (res.state[0, :3] == -1).all() and not res.dynamic[0, :3].any()
        # The inputs exercise decisions: more than a tenth of the cells are decided.
        assert (res.state >= 0).mean() > 0.1
        prior = twin["posterior"]


@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("agreement", ["paper", "coarse"])
@pytest.mark.parametrize("decision", ["categorical", "graded"])
@pytest.mark.parametrize("n", [3, 4])
def test_frame_fused_kernel_matches_algorithm1(rng, n, decision, agreement, coverage):
    frame = Frame(FOUR[:n])
    det = DynamicGridDetector(DetectorParams(decision=decision, agreement=agreement,
                                             coverage=coverage), frame=frame)
    prior = evgrid.vacuous((23, 29), frame)
    decided = 0
    for grids in _sequence(rng, 5, 2, n):
        res = det.step(grids)
        twin = det._float_step(grids, prior)
        np.testing.assert_array_equal(res.state, twin["state"])
        np.testing.assert_array_equal(res.dynamic, twin["dynamic"])
        np.testing.assert_allclose(res.posterior, twin["posterior"], rtol=0, atol=1e-12)
        decided += int((res.state >= 0).sum())
        prior = res.posterior
    assert decided > 100


@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("agreement", ["paper", "coarse"])
@pytest.mark.parametrize("n", [3, 4, 5])
def test_frame_fused_kernel_against_the_reference(rng, n, agreement, coverage):
    # Every frame size with a written-out kernel (frames.SIZES; agreement="coarse" takes the
    # general kernel).
    elements = _frame(n).elements
    params = DetectorParams(decision="graded", agreement=agreement, coverage=coverage)
    det = DynamicGridDetector(params, frame=Frame(elements))
    priors: dict = {}
    for grids in _sequence(rng, 4, 2, n, shape=(6, 7)):
        res = det.step(grids)
        ref_state, ref_dynamic, ref_posterior = _reference_step(det, grids, priors)
        np.testing.assert_array_equal(res.state, ref_state)
        np.testing.assert_array_equal(res.dynamic, ref_dynamic)
        np.testing.assert_allclose(res.posterior, ref_posterior, rtol=0, atol=1e-12)


def test_fused_kernel_heavy_fields_are_lazy_and_consistent(rng):
    det = DynamicGridDetector(DetectorParams(decision="graded"))
    steps = _sequence(rng, 2, 2, 2)
    det.step(steps[0])
    prior = det.posterior
    res = det.step(steps[1])
    assert callable(res._heavy)
    twin = algorithm1(steps[1], prior, alpha_pred=0.2, thresholds=det.thresholds, decision="graded")
    for name in ("perception_pair", "temporal_pair", "evolution", "perception", "fused"):
        np.testing.assert_array_equal(getattr(res, name), twin[name])
    assert res.posterior is det.posterior


@pytest.mark.parametrize(
    "value, match",
    [(np.nan, "finite"), (-0.1, ">= 0"), (0.3, "sum to 1"), (np.inf, "finite")],
)
def test_fused_kernel_refuses_bad_masses_with_validate_masses_error(rng, value, match):
    det = DynamicGridDetector(DetectorParams(decision="graded"))
    good = random_masses(rng, (6, 7), 2)
    det.step([good, good])
    bad = good.copy()
    bad[2, 3, 1] = value
    with pytest.raises(MassError, match=f"sensor 1: .*{match}"):
        det.step([good, bad])
    assert det.n_steps == 1
    # A tolerated rounding error (below validate_masses' 1e-6) passes.
    tiny = good.copy()
    tiny[2, 3, 3] += 5e-7
    det.step([good, tiny])


def test_float32_masses_take_the_checked_conversion(rng):
    det = DynamicGridDetector(DetectorParams(decision="graded"))
    m = random_masses(rng, (8, 9), 2)
    a = det.step([m, m]).state
    det.reset()
    b = det.step([m.astype(np.float32).astype(np.float64), m]).state
    det.reset()
    c = det.step([m.astype(np.float32), m]).state
    np.testing.assert_array_equal(b, c)
    assert a.shape == c.shape


# ---- threads, frame sizes, float32 --------------------------------------------------------------


def _run_sequence(params, frame, steps):
    det = DynamicGridDetector(params, frame=frame)
    out = []
    for grids in steps:
        res = det.step(grids)
        out.append((res.state.copy(), res.dynamic.copy(),
                    None if params.decision == "categorical" else res.posterior.copy()))
    return det, out


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here")
@pytest.mark.parametrize("path", ["categorical", "graded binary", "graded 3-element",
                                  "graded 4-element", "3 sensors"])
def test_results_are_bit_identical_for_any_number_of_threads(rng, path):
    # Grids large enough for several blocks per thread, with a ragged last block.
    shape = (301, 517)
    if path in ("categorical", "3 sensors"):
        n_sensors = 2 if path == "categorical" else 3
        frame = BINARY_FRAME
        steps = [[rng.choice(np.array([-1, 0, 100, 30, 70], np.int8), size=shape)
                  for _ in range(n_sensors)] for _ in range(3)]
        decision = "categorical"
    else:
        n_sensors, n = 2, {"graded binary": 2, "graded 3-element": 3}.get(path, 4)
        frame = BINARY_FRAME if n == 2 else Frame(FOUR[:n])
        steps = _sequence(rng, 3, n_sensors, n, shape=shape)
        decision = "graded"
    outs = []
    for threads in (1, 2):
        params = DetectorParams(alpha_sensors=(0.05,) * n_sensors, decision=decision,
                                threads=threads)
        det, out = _run_sequence(params, frame, steps)
        assert det.threads == threads
        outs.append(out)
    for (s1, d1, p1), (s2, d2, p2) in zip(*outs):
        assert s1.tobytes() == s2.tobytes() and d1.tobytes() == d2.tobytes()
        assert p1 is None or p1.tobytes() == p2.tobytes()


def test_threads_default_to_numba_and_are_capped():
    assert DynamicGridDetector().threads == numba.config.NUMBA_NUM_THREADS
    big = DynamicGridDetector(DetectorParams(threads=10_000))
    assert big.threads == numba.config.NUMBA_NUM_THREADS
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(evgrid.ParameterError, match="threads must be None or an integer >= 1"):
            DetectorParams(threads=bad)


@pytest.mark.parametrize("n", [5, 6, 7, 8])
def test_every_frame_size_matches_algorithm1(rng, n):
    # Frames 3..8 each get their own compiled frame kernel (3 and 4 are tested above; 3..5 are
    # written out, frames.SIZES); the binary frame has its closed-form kernels.
    frame = Frame(tuple(f"e{i}" for i in range(n - 1)) + ("free",))
    n_sensors = 2
    det = DynamicGridDetector(DetectorParams(alpha_sensors=(0.05,) * n_sensors, decision="graded"),
                              frame=frame)
    prior = evgrid.vacuous((7, 9), frame)
    for grids in _sequence(rng, 3, n_sensors, n, shape=(7, 9)):
        res = det.step(grids)
        twin = det._float_step(grids, prior)
        np.testing.assert_array_equal(res.state, twin["state"])
        np.testing.assert_array_equal(res.dynamic, twin["dynamic"])
        np.testing.assert_allclose(res.posterior, twin["posterior"], rtol=0, atol=1e-12)
        prior = res.posterior
    # Its own compiled kernel: written out for its size, or the general kernel, whose
    # signature has the frame size.
    if n in frames.SIZES:
        assert frames.frame_kernel(n, kernels.PRIOR_MASSES, True).signatures
    else:
        assert any(f"UniTuple(int64 x {n})" in str(sig) or f"UniTuple(int64, {n})" in str(sig)
                   for sig in kernels.frame.signatures)


@pytest.mark.parametrize("n", [2, 4])
def test_float32_masses_agree_with_float64(rng, n):
    frame = BINARY_FRAME if n == 2 else Frame(FOUR)
    steps = _sequence(rng, 4, 2, n, shape=(40, 50))
    out = {}
    for dtype in ("float64", "float32"):
        params = DetectorParams(decision="graded", dtype=dtype)
        single = [[g.astype(dtype) for g in grids] for grids in steps]
        _, out[dtype] = _run_sequence(params, frame, single)
    for (s64, d64, p64), (s32, d32, p32) in zip(out["float64"], out["float32"]):
        assert p32.dtype == np.float32
        # float32 rounding of the inputs and of the stored posterior, carried over 4 steps.
        np.testing.assert_allclose(p32, p64, rtol=0, atol=2e-5)
        # Decisions differ only where a value lies within float32's rounding of a threshold:
        # none in these inputs.
        np.testing.assert_array_equal(s32, s64)
        np.testing.assert_array_equal(d32, d64)


def test_float32_option_converts_float64_inputs(rng):
    m = random_masses(rng, (8, 9), 2)
    det = DynamicGridDetector(DetectorParams(decision="graded", dtype="float32"))
    res = det.step([m, m])
    assert res.posterior.dtype == np.float32
    with pytest.raises(MassError, match="sensor 0"):
        det.step([np.full_like(m, 0.5), m])
    with pytest.raises(evgrid.ParameterError, match="dtype must be one of 'float64', 'float32'"):
        DetectorParams(dtype="float16")


# ---- compilation cache ------------------------------------------------------------------------


def test_kernels_are_cached_on_disk():
    # cache=True: the compiled machine code is written next to the module (or NUMBA_CACHE_DIR),
    # so the CLI's first frame does not recompile.
    from numba.core.caching import NullCache

    dispatchers = [kernels.categorical_1, kernels.categorical_2, kernels.categorical_n,
                   kernels.binary_step, kernels.binary_2, kernels.frame]
    graded = ((kernels.PRIOR_VACUOUS, True), (kernels.PRIOR_MASSES, True))
    dispatchers += [frames.frame_kernel(n, mode, write) for n in frames.SIZES
                    for mode, write in graded]
    for f in dispatchers:
        assert f.targetoptions.get("cache") is True or not isinstance(f._cache, NullCache), f
        assert not isinstance(f._cache, NullCache), f"{f.py_func.__name__} is not cached"


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 assembly")
def test_binary_kernel_is_vectorised():
    # A fresh compilation (numba shows no assembly for code loaded from its cache): the cell
    # loop must use packed divisions (divpd / vdivpd), not only scalar ones; in float32, packed
    # single divisions, 8 lanes wide where the CPU has AVX2.
    det = DynamicGridDetector(DetectorParams(decision="graded"))
    for dtype, constants, packed in (
        (np.float64, det._constants, r"\bv?divpd\b"),
        (np.float32, _fastpath.float32_constants(det._constants), r"\bv?divps\b"),
    ):
        kernel = numba.njit(nogil=True, error_model="numpy")(kernels.binary_2.py_func)
        m = np.full(64 * 4, 0.25, dtype)
        kernel(m, m, m, np.empty(0, np.int8), kernels.PRIOR_MASSES, constants,
               np.empty(64, np.int8), np.empty(64, np.bool_), m.copy(), True, 0, 64)
        asm = "\n".join(kernel.inspect_asm(sig) for sig in kernel.signatures)
        assert re.search(packed, asm), dtype
        if dtype == np.float32 and llvm.get_host_cpu_features().get("avx2"):
            assert re.search(r"\bvdivps\s+[^\n]*%[yz]mm", asm)


@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
@pytest.mark.parametrize("coverage", ["paper", "observed"])
def test_binary_2_matches_the_general_binary_kernel_in_every_mode(rng, temporal_conflict, coverage):
    # binary_2 specialises its loop per prior mode and posterior write: each of the six loops
    # against binary_step on the same cells, bit for bit, on a range that starts and ends inside.
    cells, lo, hi = 203, 5, 190
    det = DynamicGridDetector(DetectorParams(decision="graded", temporal_conflict=temporal_conflict,
                                             coverage=coverage))
    m0, m1, prior = (random_masses(rng, (cells,), 2) for _ in range(3))
    prior_state = rng.integers(-1, 2, size=cells).astype(np.int8)
    for mode in (kernels.PRIOR_VACUOUS, kernels.PRIOR_STATE, kernels.PRIOR_MASSES):
        for write in (False, True):
            outs = []
            for fused in (True, False):
                state, dynamic = np.zeros(cells, np.int8), np.zeros(cells, np.bool_)
                posterior = np.zeros((cells, 4))
                if fused:
                    n_bad = kernels.binary_2(m0.reshape(-1), m1.reshape(-1), prior.reshape(-1),
                                             prior_state, mode, det._constants, state, dynamic,
                                             posterior.reshape(-1), write, lo, hi)
                else:
                    n_bad = kernels.binary_step((m0, m1), prior, prior_state, mode, det._constants,
                                                state, dynamic, posterior, write, lo, hi)
                outs.append((state, dynamic, posterior, bool(n_bad)))
            for a, b in zip(*outs):
                np.testing.assert_array_equal(a, b)
            assert outs[0][2][:lo].sum() == 0 and outs[0][2][hi:].sum() == 0
            assert write or outs[0][2].sum() == 0


# ---- frame kernels written out per frame size ---------------------------------------------------


def _frame(n):
    return Frame(FOUR[:n] if n <= 4 else FOUR + tuple(f"class{k}" for k in range(4, n)))


def _frame_kernels_both(rng, n, det, mode, write, cells=203, lo=5, hi=190, dtype=np.float64):
    """The written-out kernel and the general frame kernel on the same cells ``lo:hi``."""
    size = 1 << n
    m0, m1, prior = (random_masses(rng, (cells,), n).astype(dtype) for _ in range(3))
    m0[:40] = 0.0  # sensor-like cells (one element and Omega), so that decisions happen
    m0[np.arange(40), 1 << rng.integers(0, n, 40)] = 0.9
    m0[:40, -1] += 0.1
    m1[:20] = m0[:20]
    m0[40, :] = 0.0  # total conflict between two certain sensors
    m0[40, 1], m1[40, :] = 1.0, 0.0
    m1[40, 2] = 1.0
    m1[41, -1] = 1.0  # an unobserved cell (coverage="observed")
    m1[41, :-1] = 0.0
    prior_state = rng.integers(-1, n, size=cells).astype(np.int8)
    outs = []
    for written_out in (True, False):
        state, dynamic = np.zeros(cells, np.int8), np.zeros(cells, np.bool_)
        posterior = np.zeros((cells, size), dtype)
        if written_out:
            bad = frames.frame_kernel(n, mode, write)(
                m0.reshape(-1), m1.reshape(-1), prior.reshape(-1), prior_state, det._constants,
                state, dynamic, posterior.reshape(-1), lo, hi)
        else:
            bad = kernels.frame((m0, m1), prior, prior_state, mode, (0,) * n,
                                _fastpath.subset_weights(n), False,
                                _fastpath.coarse_targets(n, det._free_mask), det._constants,
                                state, dynamic, posterior, write, lo, hi)
        outs.append((state, dynamic, posterior, bool(bad)))
    return outs


@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("n", frames.SIZES)
def test_written_out_frame_kernels_match_the_general_one_bit_for_bit(rng, n, temporal_conflict,
                                                                    coverage):
    # The same operations in the same order: every prior mode the detector uses, with and without
    # the posterior, equal to kernels.frame bit for bit on a range that starts and ends inside.
    det = DynamicGridDetector(DetectorParams(decision="graded", temporal_conflict=temporal_conflict,
                                             coverage=coverage), frame=_frame(n))
    lo, hi = 5, 190
    for mode, write in ((kernels.PRIOR_VACUOUS, True), (kernels.PRIOR_MASSES, True),
                        (kernels.PRIOR_VACUOUS, False), (kernels.PRIOR_STATE, False)):
        written, general = _frame_kernels_both(rng, n, det, mode, write, lo=lo, hi=hi)
        for a, b in zip(written, general):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (mode, write)
        state, _, posterior, bad = written
        assert not bad
        assert (state[lo:hi] >= 0).sum() > 10
        assert (state[:lo] == 0).all() and (state[hi:] == 0).all()
        assert write or not posterior.any()
        assert not posterior[:lo].any() and not posterior[hi:].any()


@pytest.mark.parametrize("n", frames.SIZES)
@pytest.mark.parametrize("value, match", [(np.nan, "finite"), (-0.1, ">= 0"), (0.3, "sum to 1")])
def test_written_out_frame_kernels_flag_bad_masses(rng, n, value, match):
    det = DynamicGridDetector(DetectorParams(decision="graded"), frame=_frame(n))
    good = random_masses(rng, (6, 7), n)
    det.step([good, good])
    bad = good.copy()
    bad[2, 3, 1] = value
    with pytest.raises(MassError, match=f"sensor 0: .*{match}"):
        det.step([bad, good])
    tiny = good.copy()
    tiny[2, 3, -1] += 5e-7  # within validate_masses' 1e-6
    det.step([good, tiny])


@pytest.mark.parametrize("n", frames.SIZES)
def test_written_out_frame_kernels_in_float32_compute_in_float32(rng, n):
    # float32 masses with float32 constants, against float64 on the same (float32) inputs: the
    # same decisions here (no value within float32's rounding of a threshold), masses within a
    # few float32 roundings.
    det = DynamicGridDetector(DetectorParams(decision="graded"), frame=_frame(n))
    constants32 = _fastpath.float32_constants(det._constants)
    size, cells = 1 << n, 203
    m0, m1, prior = (random_masses(rng, (cells,), n).astype(np.float32) for _ in range(3))
    kernel = frames.frame_kernel(n, kernels.PRIOR_MASSES, True)
    outs = {}
    for dtype, constants in ((np.float64, det._constants), (np.float32, constants32)):
        state, dynamic = np.zeros(cells, np.int8), np.zeros(cells, np.bool_)
        posterior = np.zeros(cells * size, dtype)
        kernel(*(m.astype(dtype).reshape(-1) for m in (m0, m1, prior)), _NO_STATE, constants,
               state, dynamic, posterior, 0, cells)
        outs[dtype] = (state, dynamic, posterior)
    assert outs[np.float32][2].dtype == np.float32
    np.testing.assert_array_equal(outs[np.float32][0], outs[np.float64][0])
    np.testing.assert_array_equal(outs[np.float32][1], outs[np.float64][1])
    np.testing.assert_allclose(outs[np.float32][2], outs[np.float64][2], rtol=0, atol=1e-5)
    assert any("float32" in str(sig) for sig in kernel.signatures)


_NO_STATE = np.empty(0, np.int8)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 assembly")
@pytest.mark.skipif(not llvm.get_host_cpu_features().get("avx2"), reason="needs AVX2")
def test_written_out_frame_kernel_is_vectorised():
    # A fresh compilation (numba shows no assembly for cached code): the cell loop multiplies
    # and divides whole vector registers, ymm (4 cells) or zmm (8 cells) as the host's LLVM
    # cost model prefers: ymm on the Intel AVX-512 machines and on AMD Zen 3 (znver3, no
    # AVX-512), zmm on AMD Zen 5 (znver5: 136 vmulpd and 5 vdivpd on zmm, none on ymm). Its
    # loads depend on the cost model too: gathered (vgatherqpd: 48 on znver5) on the Intel and
    # Zen 5 machines, assembled from 128-bit halves (vinsertf128, 48 of them) on Zen 3, whose
    # model prices gathers high.
    det = DynamicGridDetector(DetectorParams(decision="graded"), frame=Frame(FOUR))
    kernel = numba.njit(nogil=True, error_model="numpy")(
        frames.frame_kernel(4, kernels.PRIOR_MASSES, True).py_func)
    m = np.zeros(64 * 16)
    m[15::16] = 1.0
    kernel(m, m, m, _NO_STATE, det._constants, np.empty(64, np.int8), np.empty(64, np.bool_),
           m.copy(), 0, 64)
    asm = kernel.inspect_asm(kernel.signatures[0])
    assert re.search(r"\bvdivpd\s+[^\n]*%[yz]mm", asm)
    assert len(re.findall(r"\bvmulpd\s+[^\n]*%[yz]mm", asm)) > 50
    assert (re.search(r"\bvgatherqpd\b", asm)
            or len(re.findall(r"\bvinsertf128\s+[^\n]*%ymm", asm)) >= 16)


def test_written_out_frame_kernels_refuse_strided_arrays():
    # Their loads address data + index: a strided view must not compile.
    det = DynamicGridDetector(DetectorParams(decision="graded"), frame=Frame(FOUR[:3]))
    m = np.zeros(2 * 8 * 8)
    m[7::8] = 1.0
    with pytest.raises(numba.core.errors.TypingError):
        frames.frame_kernel(3, kernels.PRIOR_VACUOUS, False)(
            m[::2], m[::2], m[::2], _NO_STATE, det._constants, np.empty(8, np.int8),
            np.empty(8, np.bool_), m[::2], 0, 8)
