"""evgrid.thresholds: the paper's printed values, and every derived bound against dense sampling."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from evgrid.belief import combine_dempster, conflict_pair, discount
from evgrid.cli import main
from evgrid.errors import ParameterError
from evgrid.thresholds import Thresholds, derive_thresholds, paper_thresholds

GRID = np.linspace(0.5, 1.0, 41)  # includes both ends: the suprema sit at corners


def _one_element(n: int, element: int, mass) -> np.ndarray:
    """Masses ``mass`` on singleton ``element`` and the rest on Omega, shape (len(mass), 2**n)."""
    mass = np.atleast_1d(np.asarray(mass, dtype=float))
    out = np.zeros(mass.shape + (1 << n,))
    out[..., 1 << element] = mass
    out[..., -1] += 1.0 - mass
    return out


# ---- the paper's values ---------------------------------------------------------------------


def test_paper_thresholds_are_the_printed_ones():
    # Section IV-C: epsilon = (0.25, 0.25), eta = (0, 0.25) (eq. 14),
    # delta = (-0.375, -0.625 + alpha_pred / 2) (eq. 23) = (-0.375, -0.525) for alpha_pred = 0.2.
    t = paper_thresholds(0.2)
    assert t.epsilon == (0.25, 0.25)
    assert t.eta == (0.0, 0.25)
    assert t.delta == pytest.approx((-0.375, -0.525))
    assert paper_thresholds(0.1).delta == pytest.approx((-0.375, -0.575))


@pytest.mark.parametrize("alpha", [0.0, 0.5, -0.2, 0.7, float("nan"), "x"])
def test_alpha_pred_outside_open_interval_is_refused(alpha):
    # Appendix step 5: alpha_pred in ]0, 0.5[.
    with pytest.raises(ParameterError, match=r"\(0, 0.5\)"):
        paper_thresholds(alpha)
    with pytest.raises(ParameterError, match=r"\(0, 0.5\)"):
        derive_thresholds(alpha)


@pytest.mark.parametrize("n", [1, 9, 2.5])
def test_bad_frame_sizes_are_refused(n):
    with pytest.raises(ParameterError, match="n_elements"):
        derive_thresholds(0.2, n)


def test_thresholds_record_checks_pairs():
    with pytest.raises(ParameterError, match="pair"):
        Thresholds(epsilon=(0.1,), eta=(0, 0), delta=(0, 0))


# ---- eta: sensors that agree (appendix steps 1-2, eqs. 12-14) --------------------------------


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_eta_is_the_largest_perception_pair_of_agreeing_sensors(n):
    a1, a2 = np.meshgrid(GRID, GRID)
    pair = conflict_pair(_one_element(n, 0, a1.ravel()), _one_element(n, 0, a2.ravel()))
    eta = derive_thresholds(0.2, n).eta
    assert pair[:, 0].max() == pytest.approx(eta[0], abs=1e-12)  # eq. (12): no conflict
    assert pair[:, 1].max() == pytest.approx(eta[1], abs=1e-12)  # eq. (13), n = 2: 0.25
    if n == 4:
        assert eta == (0.0, 0.375)  # 3/8, issue 6's reference value
    if n == 2:
        assert eta == paper_thresholds(0.2).eta


# ---- epsilon: perception against prediction (Section IV-C's conditions) ----------------------


@pytest.mark.parametrize("n", [2, 3, 5])
def test_epsilon_is_the_smallest_temporal_pair_in_conflict(n):
    a, b = np.meshgrid(GRID, GRID)
    # m_perc(D) = a >= 0.5 and m_pred(E) = b >= 0.5, E != D.
    pair = conflict_pair(_one_element(n, 0, a.ravel()), _one_element(n, 1, b.ravel()))
    eps = derive_thresholds(0.2, n).epsilon
    assert pair[:, 0].min() == pytest.approx(eps[0], abs=1e-12)
    assert pair[:, 1].min() == pytest.approx(eps[1], abs=1e-12)
    # The paper's eps2 = 0.25 lies below every DifBetP of that region.
    assert pair[:, 1].min() > paper_thresholds(0.2).epsilon[1]


# ---- delta: the evolution when the sensors agree and the prediction disagrees (steps 3-6) ----


def _evolutions(n: int, a1, a2, b) -> np.ndarray:
    s1, s2 = _one_element(n, 0, a1), _one_element(n, 0, a2)
    perception_pair = conflict_pair(s1, s2)
    perception = combine_dempster(s1, s2)[0]
    prediction = _one_element(n, 1, b)
    return perception_pair - conflict_pair(perception, prediction)  # eq. (11)


@pytest.mark.parametrize("n", [2, 3, 4, 8])
@pytest.mark.parametrize("alpha_pred", [0.05, 0.2, 0.3, 0.45])
def test_delta_categorical_is_the_supremum_of_the_evolution(n, alpha_pred):
    a1, a2 = (x.ravel() for x in np.meshgrid(GRID, GRID))
    # Step 5: the prediction of a cell decided D-bar is exactly 1 - alpha_pred on D-bar.
    evol = _evolutions(n, a1, a2, np.full(a1.shape, 1.0 - alpha_pred))
    delta = derive_thresholds(alpha_pred, n).delta
    assert evol[:, 0].max() == pytest.approx(delta[0], abs=1e-12)
    assert evol[:, 1].max() == pytest.approx(delta[1], abs=1e-12)


@pytest.mark.parametrize("n", [2, 4])
@pytest.mark.parametrize("alpha_pred", [0.1, 0.3])
def test_delta_range_is_the_supremum_over_step4_interval(n, alpha_pred):
    bs = np.linspace(0.5, 1.0 - alpha_pred, 21)
    a1, a2, b = (x.ravel() for x in np.meshgrid(GRID, GRID, bs))
    evol = _evolutions(n, a1, a2, b)
    delta = derive_thresholds(alpha_pred, n, prediction="range").delta
    assert delta == pytest.approx((-0.375, -0.5))
    assert evol[:, 0].max() == pytest.approx(delta[0], abs=1e-12)
    assert evol[:, 1].max() == pytest.approx(delta[1], abs=1e-12)


def test_paper_delta_is_a_looser_bound_than_the_joint_supremum():
    # Eq. (22) takes max DifBetP_perc (a1 = 1, a2 = 0.5) and min DifBetP_apost (a1 = a2 = 0.5) at
    # different points; the joint supremum is lower, so the paper's delta2 still admits every
    # dynamic case of the region but also some evolutions no such case produces.
    a1, a2 = (x.ravel() for x in np.meshgrid(GRID, GRID))
    evol = _evolutions(2, a1, a2, np.full(a1.shape, 0.8))
    assert evol[:, 1].max() == pytest.approx(-0.65)
    assert evol[:, 1].max() < paper_thresholds(0.2).delta[1]
    assert (evol <= np.array(paper_thresholds(0.2).delta)).all()


def test_derivation_reproduces_paper_intermediate_bounds():
    # Eqs. (15)-(16): 0.75 <= m_perc(D) <= 1 and 0.875 <= BetP_perc(D) <= 1 when sensors agree.
    a1, a2 = (x.ravel() for x in np.meshgrid(GRID, GRID))
    perc = combine_dempster(_one_element(2, 0, a1), _one_element(2, 0, a2))[0]
    assert perc[:, 1].min() == pytest.approx(0.75) and perc[:, 1].max() == pytest.approx(1.0)
    bet = perc[:, 1] + perc[:, 3] / 2
    assert bet.min() == pytest.approx(0.875) and bet.max() == pytest.approx(1.0)
    # Eq. (18): BetP_pred(D) = alpha_pred / 2 for a prediction discounted from D-bar.
    pred = discount(np.array([0, 0, 1.0, 0]), 0.2)
    assert pred[1] + pred[3] / 2 == pytest.approx(0.1)


# ---- the CLI ---------------------------------------------------------------------------------


def test_cli_json_gives_the_papers_delta(capsys):
    assert main(["thresholds", "--alpha-pred", "0.2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"epsilon", "eta", "delta"}
    assert data["delta"] == pytest.approx([-0.375, -0.525])
    assert all(len(v) == 2 for v in data.values())


def test_cli_derived_elements(capsys):
    argv = ["thresholds", "--alpha-pred", "0.2", "--elements", "4", "--derived", "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["eta"] == [0.0, 0.375]


@pytest.mark.parametrize(
    "argv",
    [["--alpha-pred", "0.7"], ["--alpha-pred", "0"], ["--elements", "4"],
     ["--derived", "--elements", "12"]],
)
def test_cli_bad_values_give_one_line_and_exit_2(capsys, argv):
    assert main(["thresholds", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err


def test_console_script_runs_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "evgrid", "thresholds", "--alpha-pred", "0.9"],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: alpha_pred") and "Traceback" not in proc.stderr


@pytest.mark.parametrize("n", [3, 4, 6])
@pytest.mark.parametrize("alpha_pred", [0.1, 0.2, 0.4])
def test_coarse_agreement_thresholds_against_sampling(n, alpha_pred):
    from evgrid.detector import coarsen

    a1, a2 = (x.ravel() for x in np.meshgrid(GRID, GRID))
    for d in range(n):  # agreement on free (d = 0) or on an obstacle class
        s1, s2 = _one_element(n, d, a1), _one_element(n, d, a2)
        pair = conflict_pair(coarsen(s1), coarsen(s2))
        t = derive_thresholds(alpha_pred, n, agreement="coarse")
        assert pair[:, 0].max() == pytest.approx(t.eta[0], abs=1e-12)
        assert pair[:, 1].max() == pytest.approx(t.eta[1], abs=1e-12)
        perception = combine_dempster(s1, s2)[0]
        prediction = _one_element(n, (d + 1) % n, np.full(a1.shape, 1.0 - alpha_pred))
        evol = pair - conflict_pair(perception, prediction)
        assert evol[:, 0].max() == pytest.approx(t.delta[0], abs=1e-12)
        assert evol[:, 1].max() == pytest.approx(t.delta[1], abs=1e-12)
    assert derive_thresholds(alpha_pred, 2, agreement="coarse") == derive_thresholds(alpha_pred, 2)
