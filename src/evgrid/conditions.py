"""The paper's explicit "two conditions" rule (Section IV-D), spelled out for frames of n elements.

Section IV-D notes that the delta threshold rests on two conditions: (a) the sensors agree,
``m_s1(D) > 0.5`` and ``m_s2(D) > 0.5``; (b) the perception and the prediction disagree,
``m_perc(D) > 0.5`` and ``m_pred(D-bar) > 0.5``. With ``Theta = {F, O_1, ..., O_k}`` the rule has
to list every element the sensors may agree on and every other element the prediction may
support. The single test ``Evol <= delta`` replaces that list (the paper's claim, tested in
``tests/test_conditions.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["explicit_cases", "paper_listed_cases", "two_conditions"]


def two_conditions(
    sensor_masses: Sequence[np.ndarray],
    perception: np.ndarray,
    prediction: np.ndarray,
    *,
    tolerance: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """The explicit rule: some element D has (a) every sensor above 0.5 on D, and (b) the
    perception above 0.5 on D while the prediction is above 0.5 on another element.

    Parameters
    ----------
    sensor_masses : sequence of (..., 2**n) ndarray
        The sensors' (discounted) masses, eq. (5).
    perception : (..., 2**n) ndarray
        ``m_perc``, eq. (6).
    prediction : (..., 2**n) ndarray
        ``m_pred``, eq. (8).
    tolerance : float
        "Above 0.5" means ``> 0.5 + tolerance``, as the detector's step 4 reads it.

    Returns
    -------
    dynamic : (...) ndarray of bool
    element : (...) ndarray of int8
        The element D the cell recently became, -1 where the rule does not fire.

    Notes
    -----
    Written out, the rule is a disjunction of :func:`explicit_cases` ``(D, E)`` clauses, one
    for every element the sensors agree on and every other element the prediction supports.
    """
    n = int(perception.shape[-1]).bit_length() - 1
    singles = [1 << k for k in range(n)]
    above = 0.5 + tolerance
    agree = np.ones(perception.shape[:-1] + (n,), dtype=bool)
    for m in sensor_masses:
        agree &= m[..., singles] > above
    perc_supports = perception[..., singles] > above
    pred_supports = prediction[..., singles] > above
    dynamic = np.zeros(perception.shape[:-1], dtype=bool)
    element = np.full(perception.shape[:-1], -1, dtype=np.int8)
    for d in range(n):
        for e in range(n):
            if e == d:
                continue
            clause = agree[..., d] & perc_supports[..., d] & pred_supports[..., e]
            dynamic |= clause
            element[clause] = d
    return dynamic, element


def explicit_cases(n_elements: int) -> int:
    """Number of ``(D, E)`` clauses of the explicit rule: ``n (n - 1)``.

    Each element D the sensors may agree on, against each other element E the prediction may
    support (human -> robot as much as free -> human).
    """
    return n_elements * (n_elements - 1)


def paper_listed_cases(n_elements: int) -> int:
    """Clauses of the list Section IV-D writes out for ``{F, O_1, ..., O_k}``: ``2 k``.

    The paper lists agreement on every element and the disagreements ``F`` vs ``O_i`` only, so
    ``k = n - 1`` obstacle classes give ``2 (n - 1)`` free/obstacle clauses; obstacle-to-obstacle
    changes (a human replaced by a robot) are missing from that list but caught by the delta test.
    """
    return 2 * (n_elements - 1)
