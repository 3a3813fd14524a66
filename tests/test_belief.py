"""evgrid.belief: hand-worked cells, an independent library (pyds), property tests."""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import evgrid
from conftest import random_masses
from evgrid.belief import (
    BINARY,
    Frame,
    combine_conjunctive,
    combine_dempster,
    conflict_pair,
    difbetp,
    discount,
    pignistic,
    vacuous,
    validate_masses,
)
from evgrid.errors import MassError, ParameterError

# ---- frames ----------------------------------------------------------------------------------


def test_binary_frame_layout():
    # READING.md convention 1: 0 = empty, 1 = {free}, 2 = {occupied}, 3 = Omega.
    assert evgrid.BINARY == Frame(("free", "occupied"))
    assert BINARY.subset("free") == 1 and BINARY.subset("occupied") == 2 and BINARY.omega == 3
    assert BINARY.subset_names(3) == ("free", "occupied")


@pytest.mark.parametrize("elements", [(), tuple("abcdefghi"), ("a", "a")])
def test_bad_frames_are_refused(elements):
    with pytest.raises(ParameterError):
        Frame(elements)


def test_frame_rejects_a_bare_string():
    with pytest.raises(ParameterError, match="tuple of names"):
        Frame("free")


# ---- hand-worked cells -----------------------------------------------------------------------


def test_conjunctive_hand_worked():
    # Table I case II's temporal fusion: perception m(O) = 0.9975, m(Omega) = 0.0025 against the
    # prediction m(F) = 0.8, m(Omega) = 0.2.
    perc = [0, 0, 0.9975, 0.0025]
    pred = [0, 0.8, 0, 0.2]
    out = combine_conjunctive(perc, pred)
    # empty: 0.9975 * 0.8; F: 0.0025 * 0.8; O: 0.9975 * 0.2; Omega: 0.0025 * 0.2
    np.testing.assert_allclose(out, [0.798, 0.002, 0.1995, 0.0005])


def test_dempster_normalises_and_reports_k():
    m, k = combine_dempster([0, 0.6, 0, 0.4], [0, 0, 0.5, 0.5])
    # K = 0.6 * 0.5 = 0.3; F = 0.3 / 0.7; O = 0.2 / 0.7; Omega = 0.2 / 0.7
    assert k == pytest.approx(0.3)
    np.testing.assert_allclose(m, [0, 0.3 / 0.7, 0.2 / 0.7, 0.2 / 0.7])


def test_total_conflict_gives_vacuous_and_k_one():
    m, k = combine_dempster([[0, 1, 0, 0], [0, 0.5, 0, 0.5]], [[0, 0, 1, 0], [0, 0, 1, 0]])
    assert k.tolist() == [1.0, 0.5]
    np.testing.assert_array_equal(m[0], [0, 0, 0, 1])
    assert np.all(np.isfinite(m))


def test_discount_eq2():
    np.testing.assert_allclose(discount([0, 0.3, 0.5, 0.2], 0.2), [0, 0.24, 0.4, 0.36])


@pytest.mark.parametrize("alpha", [-0.1, 1.5, np.nan])
def test_discount_refuses_bad_alpha(alpha):
    with pytest.raises(ParameterError, match="alpha"):
        discount([0, 1, 0, 0], alpha)


def test_pignistic_eq3_and_difbetp_table1():
    assert pignistic([0, 0, 0.95, 0.05]).tolist() == pytest.approx([0.025, 0.975])
    # Table I case I: DifBetP_perc = |0.975 - 0.5| = 0.475
    assert float(difbetp([0, 0, 0.95, 0.05], [0, 0, 0, 1])) == pytest.approx(0.475)


def test_difbetp_is_max_over_subsets_for_n3():
    frame = Frame(("free", "human", "robot"))
    m1 = np.array([0, 0.2, 0.3, 0.1, 0.0, 0.1, 0.2, 0.1])
    m2 = np.array([0, 0.1, 0.0, 0.4, 0.3, 0.0, 0.1, 0.1])
    d1, d2 = ref.to_dict(m1, frame.elements), ref.to_dict(m2, frame.elements)
    assert float(difbetp(m1, m2)) == pytest.approx(ref.difbetp(d1, d2, frame.elements))


def test_conflict_pair_eq4():
    pair = conflict_pair([0, 0.9, 0, 0.1], [0, 0, 0.7, 0.3])
    # m(empty) = 0.9 * 0.7; BetP1(F) = 0.95, BetP2(F) = 0.15
    np.testing.assert_allclose(pair, [0.63, 0.8])


def test_shapes_broadcast_over_leading_axes(rng):
    for n in (1, 2, 3, 5):
        a = random_masses(rng, (4, 3), n)
        b = random_masses(rng, (3,), n)
        assert combine_conjunctive(a, b).shape == (4, 3, 1 << n)
        assert pignistic(a).shape == (4, 3, n)
        assert conflict_pair(a, b).shape == (4, 3, 2)


# ---- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "masses, match",
    [
        ([0.2, 0.3, 0.4], "2\\*\\*n"),
        ([0, -0.1, 0.6, 0.5], ">= 0"),
        ([0, 0.5, 0.5, 0.5], "sum to 1"),
        ([0, np.nan, 0.5, 0.5], "finite"),
    ],
)
def test_validate_masses_errors(masses, match):
    with pytest.raises(MassError, match=match):
        validate_masses(masses)


def test_validate_masses_checks_the_frame():
    with pytest.raises(MassError, match="needs 8"):
        validate_masses(vacuous(3), frame=Frame(("a", "b", "c")))
    assert validate_masses(vacuous((2, 2))).dtype == np.float64


# ---- against an independent implementation: py-dempster-shafer ------------------------------


def _to_pyds(m, elements):
    pyds = pytest.importorskip("pyds")  # per test: the hand-worked and property tests never skip
    return pyds.MassFunction(
        {frozenset(s): v for s, v in ref.to_dict(m, elements).items() if s and v > 0}
    )


def _from_pyds(mf, elements):
    out = np.zeros(1 << len(elements))
    for s, v in mf.items():
        out[sum(1 << elements.index(e) for e in s)] += v
    return out


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_against_pyds(rng, n):
    elements = tuple(f"x{i}" for i in range(n))
    for _ in range(20):
        m1 = random_masses(rng, (), n)
        m2 = random_masses(rng, (), n)
        p1, p2 = _to_pyds(m1, elements), _to_pyds(m2, elements)
        conj = _from_pyds(p1.combine_conjunctive(p2, normalization=False), elements)
        np.testing.assert_allclose(combine_conjunctive(m1, m2), conj, atol=1e-12)
        k = conj[0]
        # pyds' conflict() is -ln(1 - K), not K.
        assert float(combine_dempster(m1, m2)[1]) == pytest.approx(k, abs=1e-12)
        assert np.log(1.0 / (1.0 - k)) == pytest.approx(p1.conflict(p2), rel=1e-9)
        dem = _from_pyds(p1.combine_conjunctive(p2), elements)
        np.testing.assert_allclose(combine_dempster(m1, m2)[0], dem, atol=1e-12)
        # pyds' pignistic renormalises by 1 - m(empty), like eq. (3).
        bet = p1.pignistic()
        expected = [bet[frozenset({e})] for e in elements]
        np.testing.assert_allclose(pignistic(m1), expected, atol=1e-12)


# ---- properties (hypothesis) -----------------------------------------------------------------


@st.composite
def mass_functions(draw, n: int, count: int = 1):
    size = 1 << n
    raw = draw(
        arrays(np.float64, (count, size), elements=st.floats(0.0, 1.0, allow_nan=False))
    )
    raw[:, 0] = 0.0
    raw[:, -1] += 1e-3
    return raw / raw.sum(axis=-1, keepdims=True)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5).flatmap(lambda n: mass_functions(n, 3)))
def test_combination_properties(ms):
    a, b, c = ms
    ab, _ = combine_dempster(a, b)
    np.testing.assert_allclose(ab, combine_dempster(b, a)[0], atol=1e-12)  # commutative
    np.testing.assert_allclose(combine_conjunctive(combine_conjunctive(a, b), c),
                               combine_conjunctive(a, combine_conjunctive(b, c)), atol=1e-12)
    abc_left = combine_dempster(ab, c)[0]
    abc_right = combine_dempster(a, combine_dempster(b, c)[0])[0]
    np.testing.assert_allclose(abc_left, abc_right, atol=1e-9)  # associative
    np.testing.assert_allclose(ab.sum(), 1.0, atol=1e-12)
    np.testing.assert_allclose(combine_conjunctive(a, b).sum(), 1.0, atol=1e-12)
    assert ab.min() >= -1e-12
    v = vacuous((), Frame(tuple(f"e{i}" for i in range(int(np.log2(a.size))))))
    np.testing.assert_allclose(combine_dempster(a, v)[0], a, atol=1e-12)  # vacuous is neutral
    np.testing.assert_allclose(discount(a, 0.0), a)
    np.testing.assert_allclose(discount(a, 1.0), v)
    np.testing.assert_allclose(discount(a, 0.3).sum(), 1.0)
    d = float(difbetp(a, b))
    assert 0.0 <= d <= 1.0 + 1e-12 and float(difbetp(a, a)) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 6).flatmap(lambda n: mass_functions(n, 2)))
def test_commonality_path_matches_reference_double_loop(ms):
    a, b = ms
    n = int(np.log2(a.size))
    elements = tuple(f"e{i}" for i in range(n))
    expected = ref.to_array(
        ref.conjunctive(ref.to_dict(a, elements), ref.to_dict(b, elements)), elements
    )
    np.testing.assert_allclose(combine_conjunctive(a, b), expected, atol=1e-12)
    expected_d = ref.difbetp(ref.to_dict(a, elements), ref.to_dict(b, elements), elements)
    assert float(difbetp(a, b)) == pytest.approx(expected_d, abs=1e-12)


def test_eight_element_frame_runs(rng):
    a = random_masses(rng, (5,), 8)
    b = random_masses(rng, (5,), 8)
    m, k = combine_dempster(a, b)
    assert m.shape == (5, 256) and np.allclose(m.sum(-1), 1.0)
