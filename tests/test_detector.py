"""Algorithm 1 over whole grids: Table I, all 27 categorical cases, random sequences vs the twin."""

from __future__ import annotations

import itertools
import weakref

import numpy as np
import pytest
import reference as ref

import evgrid
from conftest import random_masses
from evgrid import DetectorParams, DynamicGridDetector, Frame, Thresholds
from evgrid.errors import GeometryError, InputFormatError, MassError, ParameterError

FREE, OCC, UNK = 0, 100, -1
STATES = {"free": FREE, "occupied": OCC, "unknown": UNK}


def _paper_kwargs(alpha_pred=0.2, thresholds=None):
    t = thresholds or evgrid.paper_thresholds(alpha_pred)
    return dict(alpha_pred=alpha_pred, eps=t.epsilon, eta=t.eta, delta=t.delta)


# ---- Table I ---------------------------------------------------------------------------------


def _table1(camera_value):
    det = DynamicGridDetector(DetectorParams())  # the paper's alpha_s = 0.05, alpha_pred = 0.2
    det.step([np.array([[FREE]], np.int8)] * 2)  # the cell was free: prediction m(F) = 0.8
    return det.step([np.array([[OCC]], np.int8), np.array([[camera_value]], np.int8)])


def test_table1_case_I_is_not_dynamic():
    # Table I (Hadj Henni et al. 2019), case I: sensor 1 m(O) = 0.95, sensor 2 m(Omega) = 1,
    # prediction m(F) = 0.8: Evol = (-0.76, -0.4). Not <= delta = (-0.375, -0.525).
    res = _table1(UNK)
    np.testing.assert_allclose(res.evolution[0, 0], [-0.76, -0.4], atol=1e-12)
    assert not res.dynamic[0, 0]
    assert res.state[0, 0] == -1  # the sensors disagree: vacuous (step 3)


def test_table1_case_II_is_dynamic():
    # Case II: both sensors m(O) = 0.95. Evol = (-0.798, -0.89875); the paper truncates to
    # (-0.79, -0.89). m_temp(empty) = 0.9975 * 0.8; DifBetP_apost = 0.99875 - 0.1.
    res = _table1(OCC)
    np.testing.assert_allclose(res.evolution[0, 0], [-0.798, -0.89875], atol=1e-12)
    assert res.dynamic[0, 0] and res.state[0, 0] == 1
    assert res.recently_occupied[0, 0] and not res.recently_free[0, 0]


def test_table1_empty_set_alone_cannot_tell_the_cases_apart():
    # Section IV-D: Evol(m(empty)) < delta1 = -0.375 in both cases.
    delta1 = evgrid.paper_thresholds(0.2).delta[0]
    assert _table1(UNK).evolution[0, 0, 0] < delta1
    assert _table1(OCC).evolution[0, 0, 0] < delta1


# ---- the 27 categorical cases against the per-cell twin --------------------------------------


def _twin_sequence(steps, params: DetectorParams, elements=("free", "occupied"), masses=None,
                   occupied=None):
    """Run the per-cell reference over a sequence of lists of grids; returns per-step outputs."""
    thresholds = params.resolved_thresholds(len(elements))
    occupied = frozenset(occupied or [e for e in elements if e != "free"])
    omega = frozenset(elements)
    shape = (steps[0][0].shape[:2])
    priors = {c: {omega: 1.0} for c in itertools.product(*map(range, shape))}
    outs = []
    for grids in steps:
        out = {}
        for cell in priors:
            sensors = []
            for s, g in enumerate(grids):
                if g.ndim == 2:
                    sensors.append(ref.sensor_mass(int(g[cell]), params.alpha_sensors[s],
                                                   elements, occupied))
                else:
                    sensors.append(ref.to_dict(g[cell], elements))
            r = ref.algorithm1_cell(
                sensors, priors[cell], elements, alpha_pred=params.alpha_pred,
                eps=thresholds.epsilon, eta=thresholds.eta, delta=thresholds.delta,
                temporal_conflict=params.temporal_conflict,
                decision=params.decision, agreement=params.agreement, coverage=params.coverage,
            )
            out[cell] = r
            priors[cell] = r["posterior"]
        outs.append(out)
    return outs


def _assert_matches_twin(res, twin, elements, *, heavy=True):
    for cell, r in twin.items():
        assert res.state[cell] == r["state"], (cell, r)
        assert res.dynamic[cell] == r["dynamic"], (cell, r)
        if heavy:
            np.testing.assert_allclose(res.perception_pair[cell], r["perception_pair"], atol=1e-9)
            np.testing.assert_allclose(res.temporal_pair[cell], r["temporal_pair"], atol=1e-9)
            np.testing.assert_allclose(res.evolution[cell], r["evolution"], atol=1e-9)
            np.testing.assert_allclose(res.posterior[cell], ref.to_array(r["posterior"], elements),
                                       atol=1e-9)


def _all_27():
    combos = list(itertools.product(STATES.values(), repeat=3))  # laser, camera, previous
    laser = np.array([[c[0] for c in combos]], np.int8)
    camera = np.array([[c[1] for c in combos]], np.int8)
    prev = np.array([[c[2] for c in combos]], np.int8)
    return combos, laser, camera, prev


@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
@pytest.mark.parametrize("thresholds", ["paper", "derived"])
@pytest.mark.parametrize("inputs", ["occupancy", "masses"])
def test_all_27_combinations_against_twin(temporal_conflict, thresholds, inputs):
    t = None if thresholds == "paper" else evgrid.derive_thresholds(0.2)
    params = DetectorParams(temporal_conflict=temporal_conflict, thresholds=t)
    combos, laser, camera, prev = _all_27()
    # Step 1 sets the previous state: both sensors report it (unknown stays unknown).
    steps = [[prev, prev], [laser, camera]]
    if inputs == "masses":
        to_m = lambda g, a: evgrid.sensors.occupancy_to_masses(g, a)  # noqa: E731
        steps = [[to_m(g, a) for g, a in zip(s, params.alpha_sensors)] for s in steps]
    det = DynamicGridDetector(params)
    twin = _twin_sequence(steps, params)
    first = det.step(steps[0])
    assert first.state.tolist() == [[{FREE: 0, OCC: 1, UNK: -1}[v] for v in prev[0]]]
    res = det.step(steps[1])
    _assert_matches_twin(res, twin[1], BINARY_ELEMENTS)
    # The paper's reading: the only dynamic cases are "both sensors agree, previous state opposite".
    dynamic = {combos[j] for j in np.flatnonzero(res.dynamic[0])}
    assert dynamic == {(OCC, OCC, FREE), (FREE, FREE, OCC)}


BINARY_ELEMENTS = ("free", "occupied")


def test_fast_path_is_used_for_categorical_inputs_and_heavy_fields_are_lazy():
    det = DynamicGridDetector()
    combos, laser, camera, prev = _all_27()
    det.step([prev, prev])
    res = det.step([laser, camera])
    assert callable(res._heavy)  # nothing heavy computed yet
    _ = res.evolution
    assert isinstance(res._heavy, dict)
    state_table, dynamic_table = det.transition_table()
    assert state_table.shape == (3, 3, 3) and dynamic_table.sum() == 2


# ---- random sequences ------------------------------------------------------------------------


@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("n_sensors", [1, 2, 3])
def test_random_occupancy_sequences_against_twin(rng, n_sensors, coverage):
    params = DetectorParams(alpha_sensors=(0.05, 0.1, 0.2)[:n_sensors], coverage=coverage)
    values = np.array([-1, 0, 100, 100, 0, 30, 80, 10, 70, 99], np.int8)  # some 1..99 too
    steps = [[rng.choice(values, size=(6, 7)).astype(np.int8) for _ in range(n_sensors)]
             for _ in range(6)]
    det = DynamicGridDetector(params)
    twin = _twin_sequence([[evgrid.sensors.categorise_occupancy(g) for g in s] for s in steps],
                          params)
    for grids, expected in zip(steps, twin):
        _assert_matches_twin(det.step(grids), expected, BINARY_ELEMENTS)


@pytest.mark.parametrize("coverage", ["paper", "observed"])
@pytest.mark.parametrize("decision", ["categorical", "graded"])
@pytest.mark.parametrize("temporal_conflict", ["paper", "liu"])
def test_random_graded_masses_against_twin(rng, decision, temporal_conflict, coverage):
    params = DetectorParams(decision=decision, temporal_conflict=temporal_conflict,
                            coverage=coverage)
    steps = []
    for _ in range(5):
        # Mostly sensor-like masses (one singleton + Omega), some arbitrary ones.
        steps.append([random_masses(rng, (5, 6), 2, sparsity=0.4) for _ in range(2)])
    det = DynamicGridDetector(params)
    twin = _twin_sequence(steps, params)
    for grids, expected in zip(steps, twin):
        _assert_matches_twin(det.step(grids), expected, BINARY_ELEMENTS)


@pytest.mark.parametrize("agreement", ["paper", "coarse"])
@pytest.mark.parametrize("n", [3, 4])
def test_multiclass_random_masses_against_twin(rng, n, agreement):
    elements = ("free", "human", "robot", "other")[:n]
    frame = Frame(elements)
    params = DetectorParams(agreement=agreement)
    steps = [[random_masses(rng, (4, 5), n, sparsity=0.6) for _ in range(2)] for _ in range(4)]
    # Sharpen some cells into agreeing, sensor-like masses so that decisions happen.
    for grids in steps:
        for g in grids:
            k = rng.integers(0, n, size=(4, 5))
            sharp = rng.random((4, 5)) < 0.6
            g[sharp] = 0.0
            idx = np.nonzero(sharp)
            g[idx + ((1 << k[sharp]),)] = 0.95
            g[idx + ((1 << n) - 1,)] = 0.05
    det = DynamicGridDetector(params, frame=frame)
    assert det.thresholds == evgrid.derive_thresholds(0.2, n, agreement=agreement)
    twin = _twin_sequence(steps, params, elements=elements)
    for grids, expected in zip(steps, twin):
        _assert_matches_twin(det.step(grids), expected, elements)


def test_multiclass_occupancy_inputs_against_twin(rng):
    elements = ("free", "human", "robot", "other")
    params = DetectorParams()
    values = np.array([-1, 0, 100], np.int8)
    steps = [[rng.choice(values, size=(4, 4)) for _ in range(2)] for _ in range(4)]
    det = DynamicGridDetector(params, frame=Frame(elements))
    twin = _twin_sequence(steps, params, elements=elements)
    for grids, expected in zip(steps, twin):
        _assert_matches_twin(det.step(grids), expected, elements)


# ---- behaviour ------------------------------------------------------------------------------


def test_first_step_starts_vacuous_and_reset_forgets():
    det = DynamicGridDetector()
    occ = np.full((2, 2), OCC, np.int8)
    res = det.step([occ, occ])
    assert (res.state == 1).all() and not res.dynamic.any()  # convention 7: no prior, no change
    det.reset()
    assert det.posterior is None and det.n_steps == 0
    res = det.step([np.zeros((2, 2), np.int8)] * 2)
    assert not res.dynamic.any()


def test_object_leaving_gives_recently_free():
    det = DynamicGridDetector()
    occ = np.full((1, 1), OCC, np.int8)
    det.step([occ, occ])
    res = det.step([np.zeros((1, 1), np.int8)] * 2)
    assert res.recently_free[0, 0] and res.state[0, 0] == 0


def test_graded_decision_lets_memory_decay():
    occ = np.full((1, 1), OCC, np.int8)
    unk = np.full((1, 1), UNK, np.int8)
    graded = DynamicGridDetector(DetectorParams(decision="graded",
                                                thresholds=evgrid.derive_thresholds(0.2)))
    graded.step([occ, occ])
    states = [int(graded.step([unk, unk]).state[0, 0]) for _ in range(5)]
    # m(O) ~ 0.9975 * 0.8**k: above 0.5 for three unobserved steps, then unknown.
    assert states == [1, 1, 1, -1, -1]


def test_paper_epsilon_forgets_unobserved_cells_derived_keeps_them():
    occ = np.full((1, 1), OCC, np.int8)
    unk = np.full((1, 1), UNK, np.int8)
    paper = DynamicGridDetector()
    paper.step([occ, occ])
    assert paper.step([unk, unk]).state[0, 0] == -1  # DifBetP 0.4 >= eps2 = 0.25: fusion dropped
    derived = DynamicGridDetector(DetectorParams(thresholds=evgrid.derive_thresholds(0.2)))
    derived.step([occ, occ])
    assert derived.step([unk, unk]).state[0, 0] == 1


def test_inputs_are_not_modified(rng):
    det = DynamicGridDetector(DetectorParams(decision="graded"))
    a, b = random_masses(rng, (3, 3), 2), random_masses(rng, (3, 3), 2)
    a0, b0 = a.copy(), b.copy()
    det.step([a, b])
    det.step([a, b])
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(b, b0)


def test_shift_keeps_world_cells_aligned():
    det = DynamicGridDetector()
    g = np.zeros((3, 4), np.int8)
    g[1, 2] = OCC
    det.step([g, g])
    det.shift(1, 2)  # the window moved one row and two columns forward
    post = det.posterior
    assert post[0, 0, 2] == 1.0  # the occupied world cell is now at (0, 0)
    assert (post[2, :, 3] == 1.0).all() and (post[:, 2:, 3] == 1.0).all()  # new cells unknown


# ---- errors ---------------------------------------------------------------------------------


def test_errors_are_clear():
    det = DynamicGridDetector()
    g = np.zeros((3, 3), np.int8)
    with pytest.raises(InputFormatError, match="2 sensors"):
        det.step([g])
    with pytest.raises(GeometryError, match="share one shape"):
        det.step([g, np.zeros((3, 4), np.int8)])
    det.step([g, g])
    with pytest.raises(GeometryError, match="between steps"):
        det.step([np.zeros((4, 4), np.int8)] * 2)
    with pytest.raises(MassError, match="sensor 1.*sum to 1"):
        det.step([g, np.full((3, 3, 4), 0.3)])
    with pytest.raises(MassError, match="needs 2\\*\\*2"):
        det.step([g, evgrid.vacuous((3, 3), Frame(("a", "b", "c")))])
    with pytest.raises(InputFormatError, match="-1 \\(unknown\\) or 0..100"):
        det.step([g, np.full((3, 3), 101, np.int16)])
    with pytest.raises(InputFormatError, match="-1 \\(unknown\\) or 0..100"):
        det.step([g, np.full((3, 3), -5, np.int8)])
    with pytest.raises(InputFormatError, match="float mass array"):
        det.step([g, np.zeros((3, 3))])
    with pytest.raises(InputFormatError, match="list"):
        det.step(g)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(alpha_pred=0.6), r"\(0, 0.5\)"),
        (dict(alpha_sensors=(0.05, 1.2)), r"alpha_sensors\[1\]"),
        (dict(alpha_sensors=()), "one discount rate"),
        (dict(temporal_conflict="yager"), "temporal_conflict"),
        (dict(decision="soft"), "decision"),
        (dict(thresholds=(0.25, 0.25)), "Thresholds"),
    ],
)
def test_bad_params(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        DetectorParams(**kwargs)


def test_params_are_frozen_and_explicit_thresholds_allow_other_alpha():
    p = DetectorParams()
    with pytest.raises(AttributeError):
        p.alpha_pred = 0.3  # type: ignore[misc]
    t = Thresholds(epsilon=(0.3, 0.3), eta=(0, 0.25), delta=(-0.3, -0.3))
    assert DetectorParams(alpha_pred=0.6, thresholds=t).alpha_pred == 0.6


@pytest.mark.parametrize("params", [DetectorParams(), DetectorParams(decision="graded")])
def test_results_kept_by_the_caller_never_change_while_dropped_ones_are_reused(rng, params):
    det = DynamicGridDetector(params)
    kept, snapshots, views = [], [], []
    for k in range(8):
        grids = [rng.choice(np.array([-1, 0, 100], np.int8), (16, 16)) for _ in range(2)]
        if params.decision == "graded":
            grids = [evgrid.sensors.occupancy_to_masses(g, 0.05) for g in grids]
        res = det.step(grids)
        if k % 3 == 0:
            kept.append(res)
            snapshots.append((res.state.copy(), res.dynamic.copy(), res.posterior.copy()))
        if k == 1:
            views.append((res.state[2:5], res.state[2:5].copy()))  # only a view survives
        del res
    for res, (state, dynamic, posterior) in zip(kept, snapshots):
        np.testing.assert_array_equal(res.state, state)
        np.testing.assert_array_equal(res.dynamic, dynamic)
        np.testing.assert_array_equal(res.posterior, posterior)
    for view, copy in views:
        np.testing.assert_array_equal(view, copy)
    # Dropped results' arrays are reused: a steady loop cycles through three generations.
    det.reset()
    g = np.zeros((16, 16), np.int8)
    grids = ([g, g] if params.decision == "categorical"
             else [evgrid.sensors.occupancy_to_masses(g, 0.05)] * 2)
    refs = [weakref.ref(det.step(grids).state) for _ in range(10)]
    live = [r() for r in refs]
    assert all(a is not None for a in live) and len({id(a) for a in live}) <= 3


def test_observed_coverage_judges_a_cell_seen_by_one_sensor_alone():
    # Laser sees the cell (free, then occupied); the camera never sees it.
    unseen = np.full((1, 1), UNK, np.int8)
    for coverage, state in (("paper", -1), ("observed", 1)):
        det = DynamicGridDetector(DetectorParams(coverage=coverage))
        det.step([np.zeros((1, 1), np.int8), unseen])
        res = det.step([np.full((1, 1), OCC, np.int8), unseen])
        # Paper: DifBetP(laser, vacuous camera) = 0.975 - 0.5 = 0.475 > eta2 -> unknown.
        assert res.state[0, 0] == state
        assert res.dynamic[0, 0] == (coverage == "observed")
        if coverage == "observed":
            np.testing.assert_allclose(res.perception_pair[0, 0], [0.0, 0.0])


@pytest.mark.parametrize("params", [
    DetectorParams(), DetectorParams(occupancy_rule="graded"), DetectorParams(decision="graded"),
])
def test_posterior_is_read_without_running_the_numpy_twin(rng, params):
    """res.posterior is the kernel's (graded) or built from the state (categorical, convention
    4): reading it runs no NumPy twin, and it equals the posterior the twin gives for the step
    (categorical: bit for bit; graded: the twin's fused masses, which the decision keeps)."""
    det = DynamicGridDetector(params)
    for _ in range(4):
        grids = [rng.choice(np.array([-1, 0, 30, 100], np.int8), (12, 14)) for _ in range(2)]
        if params.decision == "graded":
            grids = [evgrid.sensors.occupancy_to_masses(g, 0.05) for g in grids]
        res = det.step(grids)
        posterior = res.posterior
        assert callable(res._heavy)  # the twin has not run
        assert posterior is res.posterior  # built once
        twin = res._fields()
        if params.decision == "graded":
            np.testing.assert_allclose(posterior, twin["fused"], rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(posterior, twin["posterior"])
