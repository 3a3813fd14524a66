"""The three threshold pairs of Algorithm 1: the paper's printed values and their derivation.

* epsilon ``(eps1, eps2)``: above it, the perception and the prediction are in conflict and the
  temporal fusion is dropped (Algorithm 1, step 3);
* eta ``(eta1, eta2)``: at or below it, the sensors agree (step 3);
* delta ``(delta1, delta2)``: at or below it, the evolution of the conflict pair (eq. 11) flags a
  dynamic cell (step 4).

Pairs are compared in the product order (READING.md convention 2).

References
----------
Hadj Henni et al., CASE 2019: Section IV-C and the appendix, eqs. (12)-(23).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from evgrid.belief import MAX_ELEMENTS
from evgrid.errors import ParameterError

__all__ = [
    "PAPER_ALPHA_PRED",
    "Thresholds",
    "check_alpha_pred",
    "derive_thresholds",
    "paper_thresholds",
]

Pair = tuple[float, float]

#: The prediction discount rate of the paper's experiments (Section V-A), the default everywhere.
PAPER_ALPHA_PRED = 0.2


@dataclass(frozen=True)
class Thresholds:
    """The threshold pairs of Algorithm 1.

    Attributes
    ----------
    epsilon : (float, float)
        Perception/prediction conflict: the fusion is kept while
        ``(m_temp(empty), DifBetP_apost) < epsilon``.
    eta : (float, float)
        Sensor agreement: ``(m_s1cap s2(empty), DifBetP_perc) <= eta``.
    delta : (float, float)
        Dynamic test on the evolution, eq. (11): ``Evol <= delta``.
    """

    epsilon: Pair
    eta: Pair
    delta: Pair

    def __post_init__(self) -> None:
        for name in ("epsilon", "eta", "delta"):
            value = getattr(self, name)
            try:
                pair = tuple(float(v) for v in value)
            except TypeError:
                raise ParameterError(
                    f"threshold {name} must be a pair of numbers, got {value!r}"
                ) from None
            if len(pair) != 2 or not all(abs(v) < float("inf") for v in pair):
                raise ParameterError(
                    f"threshold {name} must be a pair of finite numbers, got {value!r}"
                )
            object.__setattr__(self, name, pair)

    def as_dict(self) -> dict[str, list[float]]:
        """``{"epsilon": [e1, e2], "eta": [...], "delta": [...]}`` (the CLI's JSON)."""
        return {"epsilon": list(self.epsilon), "eta": list(self.eta), "delta": list(self.delta)}


def check_alpha_pred(alpha_pred: float) -> float:
    """Return ``alpha_pred`` as a float if it lies in the open interval (0, 0.5).

    Appendix step 5: the prediction of a cell that was ``D-bar`` has ``m_pred(Omega) = alpha_pred``,
    which must stay below 0.5 for the prediction to support ``D-bar`` (mass above 0.5) at all.
    """
    try:
        value = float(alpha_pred)
    except (TypeError, ValueError):
        raise ParameterError(
            f"alpha_pred must be a number in (0, 0.5), got {alpha_pred!r}"
        ) from None
    if not 0.0 < value < 0.5:
        raise ParameterError(
            "alpha_pred must be in the open interval (0, 0.5) (paper appendix, step 5), "
            f"got {value:g}"
        )
    return value


def _check_elements(n_elements: int) -> int:
    if isinstance(n_elements, bool) or int(n_elements) != n_elements:
        raise ParameterError(f"n_elements must be an integer, got {n_elements!r}")
    n = int(n_elements)
    if not 2 <= n <= MAX_ELEMENTS:
        raise ParameterError(
            f"thresholds need a frame of 2 to {MAX_ELEMENTS} elements (a sensor must be able to "
            f"support one element and the prediction another), got n_elements={n}"
        )
    return n


def paper_thresholds(alpha_pred: float = PAPER_ALPHA_PRED) -> Thresholds:
    """The thresholds printed in the paper, for the binary frame.

    * ``epsilon = (0.25, 0.25)``, "according to the computation method of [14]" (Section IV-C);
    * ``eta = (0, 0.25)``, eq. (14);
    * ``delta = (-0.375, -0.625 + alpha_pred / 2)``, eq. (23); ``(-0.375, -0.525)`` for
      ``alpha_pred = 0.2``.

    Parameters
    ----------
    alpha_pred : float
        The prediction's discount rate, in (0, 0.5) (appendix step 5).

    Returns
    -------
    Thresholds

    Examples
    --------
    >>> paper_thresholds(0.2).delta
    (-0.375, -0.525)
    """
    a = check_alpha_pred(alpha_pred)
    return Thresholds(epsilon=(0.25, 0.25), eta=(0.0, 0.25), delta=(-0.375, -0.625 + a / 2.0))


def derive_thresholds(
    alpha_pred: float = PAPER_ALPHA_PRED,
    n_elements: int = 2,
    *,
    prediction: Literal["categorical", "range"] = "categorical",
    agreement: Literal["paper", "coarse"] = "paper",
) -> Thresholds:
    """Thresholds derived in closed form from the paper's own stated conditions, for n elements.

    Every value is the exact extreme of its quantity over the condition region the paper states,
    with the masses of eq. (5)-(8): each sensor puts ``a_i`` on one element and ``1 - a_i`` on
    Omega; the perception is their Dempster combination; the prediction puts ``b`` on one element
    and ``1 - b`` on Omega. BetP spreads ``m(Omega)`` evenly over the ``n`` elements (eq. 3), so the
    distances depend on ``n``.

    **eta** (appendix steps 1-2, eqs. 12-14): the sensors agree on D, ``a_1, a_2 in [0.5, 1]``.
    Their conflict is 0 (eq. 12). Their pignistic vectors differ by ``(a_1 - a_2)(n - 1)/n`` on D
    and by ``(a_2 - a_1)/n`` on each other element, so
    ``DifBetP_perc = |a_1 - a_2| (n - 1) / n <= (n - 1) / (2n)``:

        ``eta = (0, (n - 1) / (2 n))``  -- ``(0, 0.25)`` for n = 2 (eq. 14), ``(0, 3/8)`` for n = 4.

    **epsilon** (Section IV-C's conditions): conflict starts when ``m_perc(D) >= 0.5`` and
    ``m_pred(E) >= 0.5`` for an element ``E != D``. Then
    ``m_temp(empty) = m_perc(D) m_pred(E) >= 0.25`` and ``DifBetP_apost``, increasing in both
    masses, is smallest at 0.5 / 0.5, where the pignistic
    vectors are ``(0.5 + 0.5/n)`` on D against ``0.5/n``, giving 0.5 for every n:

        ``epsilon = (0.25, 0.5)``.

    The paper prints ``(0.25, 0.25)``, citing a method ([14]) that is not in the paper. Its first
    component agrees; the second does not follow from the stated conditions: no pair with
    ``m_perc(D), m_pred(E) >= 0.5`` has a DifBetP below 0.5. The difference matters: with 0.25 a
    prediction of an occupied cell (BetP(O) = 0.9) and a vacuous perception (BetP = 0.5) are
    "in conflict" (0.4 >= 0.25), so an unobserved cell forgets its state at once; with 0.5 the
    memory is kept.

    **delta** (appendix steps 3-6, eqs. 15-23): the sensors agree on D (``a_1, a_2 > 0.5``, so
    ``p = m_perc(D) = a_1 + a_2 - a_1 a_2`` in (0.75, 1]) and the prediction supports another
    element with mass ``b``. Delta is the componentwise supremum of
    ``Evol = (0 - p b, DifBetP_perc - DifBetP_apost)`` over that region: the smallest pair that
    every such case is ``<=`` to. Both components are largest at the smallest ``b``;
    ``Evol_2`` is largest at ``a_1 -> 1, a_2 -> 0.5`` (where ``p = 1``), which gives

        ``delta = (-0.75 b_min, -(n - 1) / (2n) - b_min / n)``.

    ``prediction`` selects ``b_min``:

    * ``"categorical"`` (default): ``b = 1 - alpha_pred`` exactly, as appendix step 5 states and as
      evgrid's categorical decision (READING.md convention 4) always produces. For n = 2 and
      ``alpha_pred = 0.2``: ``delta = (-0.6, -0.65)``.
    * ``"range"``: ``b`` anywhere in step 4's interval ``(0.5, 1 - alpha_pred]``, the reading that
      also covers graded posteriors: ``delta = (-0.375, -0.5)`` for every n and ``alpha_pred``.

    The paper's ``delta = (-0.375, -0.625 + alpha_pred/2)`` mixes the two readings (step 4's
    interval for ``delta_1``, step 5's fixed value for ``delta_2``; READING.md) and bounds
    ``Evol_2`` by ``max DifBetP_perc - min DifBetP_apost`` taken at different points
    (``a_1 = 1, a_2 = 0.5`` for the first, ``a_1 = a_2 = 0.5`` for the second); the joint supremum
    is lower: -0.65 instead of -0.525 for n = 2, ``alpha_pred = 0.2``. Every threshold here is
    verified against dense sampling of its region in ``tests/test_thresholds.py``.

    Parameters
    ----------
    alpha_pred : float
        The prediction's discount rate, in (0, 0.5) (appendix step 5).
    n_elements : int
        Number of frame elements, 2 to 8.
    prediction : {"categorical", "range"}
        Which prediction masses the delta derivation ranges over (see above).
    agreement : {"paper", "coarse"}
        Where the sensors' agreement is measured (see above).

    Returns
    -------
    Thresholds

    Examples
    --------
    >>> derive_thresholds(0.2).epsilon
    (0.25, 0.5)
    >>> derive_thresholds(0.2, n_elements=4).eta
    (0.0, 0.375)
    """
    a = check_alpha_pred(alpha_pred)
    n = _check_elements(n_elements)
    if prediction == "categorical":
        b_min = 1.0 - a
    elif prediction == "range":
        b_min = 0.5
    else:
        raise ParameterError(f"prediction must be 'categorical' or 'range', got {prediction!r}")
    if agreement == "paper":
        eta2 = (n - 1) / (2.0 * n)
    elif agreement == "coarse":
        eta2 = 0.25
    else:
        raise ParameterError(f"agreement must be 'paper' or 'coarse', got {agreement!r}")
    return Thresholds(
        epsilon=(0.25, 0.5),
        eta=(0.0, eta2),
        delta=(-0.75 * b_min, eta2 - (n - 1) / n - b_min / n),
    )
