"""Belief functions on arrays: frames, mass layouts, combination, discounting, pignistic, conflict.

Every function is vectorised over any leading axes. A mass array has shape ``(..., 2**n)`` for a
frame of ``n`` elements (1 <= n <= 8), in the layout of READING.md convention 1: index ``k`` is the
subset whose bits are set, bit ``i`` standing for frame element ``i``; index 0 is the empty set and
index ``2**n - 1`` is Omega. For the binary frame: 0 = empty, 1 = {free}, 2 = {occupied}, 3 = Omega.

General frames combine through commonality functions (the fast Moebius transform, O(n 2**n) per
cell); the binary frame has closed forms.

Every public function checks its input by default (``check=True``): numbers, a last axis of
``2**n``, finite non-negative masses summing to 1 (:func:`validate_masses`), leading axes that
broadcast; a bad input raises :class:`~evgrid.errors.MassError` or
:class:`~evgrid.errors.GeometryError` in one line. Inner loops whose masses are valid by
construction (Algorithm 1 after the detector's own input check) pass ``check=False`` to skip the
validation; ``python benchmarks/run.py`` measures what it costs.

References
----------
.. [1] A. Hadj Henni, A. Soriano, R. Lopez, N. Ramdani, "Improved dynamic object detection within
   evidential grids framework", IEEE CASE 2019. Equations (1)-(4).
.. [2] W. Liu, "Analyzing the degree of conflict among belief functions", Artificial Intelligence
   170 (2006) 909-924 (the paper's ref. [12]): DifBetP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from evgrid.errors import GeometryError, MassError, ParameterError

__all__ = [
    "BINARY",
    "Frame",
    "combine_conjunctive",
    "combine_dempster",
    "conflict_pair",
    "difbetp",
    "discount",
    "frame_size",
    "normalise_conjunctive",
    "pignistic",
    "vacuous",
    "validate_masses",
]

MAX_ELEMENTS = 8
#: Below this, 1 - K is treated as 0: the combination is in total conflict.
TOTAL_CONFLICT_TOL = 1e-12


@dataclass(frozen=True)
class Frame:
    """A frame of discernment: an ordered tuple of element names.

    Parameters
    ----------
    elements : tuple of str
        Distinct names, 1 to 8 of them. Element ``i`` is bit ``i`` of a subset index.

    Examples
    --------
    >>> f = Frame(("free", "human", "robot"))
    >>> f.n, f.size, f.omega
    (3, 8, 7)
    >>> f.subset("human", "robot")
    6
    >>> f.subset_names(6)
    ('human', 'robot')
    """

    elements: tuple[str, ...]

    def __post_init__(self) -> None:
        elements = tuple(self.elements)
        if isinstance(self.elements, str):
            raise ParameterError(
                f"Frame elements must be a tuple of names, got the string {self.elements!r}"
            )
        if not 1 <= len(elements) <= MAX_ELEMENTS:
            raise ParameterError(
                f"a Frame has 1 to {MAX_ELEMENTS} elements, got {len(elements)}: {elements!r}"
            )
        if len(set(elements)) != len(elements):
            raise ParameterError(f"Frame element names must be distinct, got {elements!r}")
        if not all(isinstance(e, str) and e for e in elements):
            raise ParameterError(f"Frame elements must be non-empty strings, got {elements!r}")
        object.__setattr__(self, "elements", elements)

    @property
    def n(self) -> int:
        """Number of elements."""
        return len(self.elements)

    @property
    def size(self) -> int:
        """Number of subsets, ``2**n``: the length of a mass array's last axis."""
        return 1 << self.n

    @property
    def omega(self) -> int:
        """Index of the whole frame (total ignorance)."""
        return self.size - 1

    def index(self, name: str) -> int:
        """Position of element ``name`` in the frame."""
        try:
            return self.elements.index(name)
        except ValueError:
            raise ParameterError(
                f"{name!r} is not an element of the frame; elements are {self.elements!r}"
            ) from None

    def subset(self, *names: str) -> int:
        """Bitmask index of the subset made of ``names``."""
        mask = 0
        for name in names:
            mask |= 1 << self.index(name)
        return mask

    def singleton(self, i: int) -> int:
        """Bitmask index of the singleton ``{elements[i]}``."""
        return 1 << i

    def subset_names(self, index: int) -> tuple[str, ...]:
        """Names of the elements in subset ``index``."""
        return tuple(e for i, e in enumerate(self.elements) if index >> i & 1)

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        return iter(self.elements)


BINARY = Frame(("free", "occupied"))


def frame_size(size: int) -> int:
    """Number of elements ``n`` of a mass array whose last axis has length ``size == 2**n``."""
    n = int(size).bit_length() - 1
    if size < 2 or 1 << n != size or n > MAX_ELEMENTS:
        raise MassError(
            f"the last axis of a mass array must have length 2**n with 1 <= n <= {MAX_ELEMENTS} "
            f"(2, 4, 8, ..., 256), got {size}"
        )
    return n


def validate_masses(m, *, frame: Frame | None = None, atol: float = 1e-6) -> np.ndarray:
    """Check that ``m`` is a mass array and return it as float64.

    Parameters
    ----------
    m : (..., 2**n) array_like
        Masses in the layout of READING.md convention 1.
    frame : Frame, optional
        If given, the last axis must be ``frame.size``.
    atol : float
        Tolerance on negativity and on the sum to 1.

    Returns
    -------
    (..., 2**n) ndarray of float64

    Raises
    ------
    MassError
        Wrong last axis, non-finite or negative masses, or masses that do not sum to 1.
    """
    arr = _as_float(m, "masses")
    if arr.ndim == 0:
        raise MassError("masses must be an array with a last axis of length 2**n, got a scalar")
    n = frame_size(arr.shape[-1])
    if frame is not None and n != frame.n:
        raise MassError(
            f"masses have last axis {arr.shape[-1]} (a frame of {n} elements) but the frame "
            f"{frame.elements!r} needs {frame.size}"
        )
    if arr.size == 0:
        return arr
    if not np.all(np.isfinite(arr)):
        raise MassError(
            f"masses must be finite; found {np.count_nonzero(~np.isfinite(arr))} NaN/inf"
        )
    low = arr.min()
    if low < -atol:
        raise MassError(f"masses must be >= 0; the smallest is {low:.6g}")
    sums = arr.sum(axis=-1)
    worst = np.abs(sums - 1.0).max()
    if worst > atol:
        bad = np.unravel_index(np.argmax(np.abs(sums - 1.0)), sums.shape)
        raise MassError(
            f"masses must sum to 1 over the last axis (tolerance {atol:g}); "
            f"the sum at index {tuple(int(i) for i in bad)} is {sums[bad]:.6g}"
        )
    return arr


def vacuous(shape: Sequence[int] | int, frame: Frame = BINARY) -> np.ndarray:
    """The vacuous mass function (``m(Omega) = 1``) on an array of cells.

    Returns
    -------
    (*shape, 2**n) ndarray of float64
    """
    shape = (shape,) if isinstance(shape, int | np.integer) else tuple(shape)
    m = np.zeros(shape + (frame.size,))
    m[..., frame.omega] = 1.0
    return m


# --------------------------------------------------------------------------------------------
# Moebius transforms between masses and commonalities
# --------------------------------------------------------------------------------------------


def _bit_view(x: np.ndarray, n: int) -> np.ndarray:
    """View ``(..., 2**n)`` as ``(..., 2, ..., 2)``; bit ``i`` is axis ``-(i + 1)``."""
    return x.reshape(x.shape[:-1] + (2,) * n)


def _commonality(m: np.ndarray, n: int) -> np.ndarray:
    """q(A) = sum over B superset of A of m(B): the superset-sum (zeta) transform."""
    q = _bit_view(m.copy(), n)
    for i in range(n):
        axis = q.ndim - 1 - i
        without: list[slice | int] = [slice(None)] * q.ndim
        with_bit: list[slice | int] = [slice(None)] * q.ndim
        without[axis], with_bit[axis] = 0, 1
        q[tuple(without)] += q[tuple(with_bit)]
    return q.reshape(m.shape)


def _mass_from_commonality(q: np.ndarray, n: int) -> np.ndarray:
    """Inverse of :func:`_commonality` (Moebius inversion over supersets)."""
    m = _bit_view(q.copy(), n)
    for i in range(n):
        axis = m.ndim - 1 - i
        without: list[slice | int] = [slice(None)] * m.ndim
        with_bit: list[slice | int] = [slice(None)] * m.ndim
        without[axis], with_bit[axis] = 0, 1
        m[tuple(without)] -= m[tuple(with_bit)]
    return m.reshape(q.shape)


def _conjunctive_binary(m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """Closed form of the unnormalised conjunctive rule on {free, occupied}."""
    e1, f1, o1, u1 = (m1[..., k] for k in range(4))
    e2, f2, o2, u2 = (m2[..., k] for k in range(4))
    out = np.empty(np.broadcast_shapes(m1.shape, m2.shape))
    out[..., 1] = f1 * (f2 + u2) + u1 * f2
    out[..., 2] = o1 * (o2 + u2) + u1 * o2
    out[..., 3] = u1 * u2
    # The empty set collects every pair with an empty intersection.
    out[..., 0] = e1 * (e2 + f2 + o2 + u2) + e2 * (f1 + o1 + u1) + f1 * o2 + o1 * f2
    return out


def _as_float(m, name: str) -> np.ndarray:
    """``m`` as a float64 array, or a one-line MassError for what is not numbers."""
    try:
        return np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise MassError(
            f"{name} must be an array of numbers, got {type(m).__name__} ({err})"
        ) from None


def _as_masses(m, check: bool) -> tuple[np.ndarray, int]:
    if check:
        arr = validate_masses(m)
    else:
        arr = np.asarray(m, dtype=np.float64)
    return arr, frame_size(arr.shape[-1] if arr.ndim else 0)


def _as_pair(m1, m2, check: bool = True) -> tuple[np.ndarray, np.ndarray, int]:
    if check:
        a, b = _as_float(m1, "m1"), _as_float(m2, "m2")
    else:
        a, b = np.asarray(m1, dtype=np.float64), np.asarray(m2, dtype=np.float64)
    if a.ndim == 0 or b.ndim == 0 or a.shape[-1] != b.shape[-1]:
        raise MassError(
            "both mass arrays need the same last axis 2**n; got shapes "
            f"{np.shape(m1)} and {np.shape(m2)}"
        )
    n = frame_size(a.shape[-1])
    if check:
        try:
            np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
        except ValueError:
            raise GeometryError(
                f"mass arrays of shapes {a.shape} and {b.shape} cover different cells: their "
                "leading axes must be equal or broadcast"
            ) from None
        for arr, name in ((a, "m1"), (b, "m2")):
            try:
                validate_masses(arr)
            except MassError as err:
                raise MassError(f"{name}: {err}") from None
    return a, b, n


def combine_conjunctive(m1, m2, *, check: bool = True) -> np.ndarray:
    """Unnormalised conjunctive combination ``m_{1 cap 2}``; the conflict stays at index 0.

    ``m_{1 cap 2}(A) = sum over B cap C = A of m1(B) m2(C)``, the numerator of eq. (1), computed
    as the product of commonalities (binary frame: a closed form).

    Parameters
    ----------
    m1, m2 : (..., 2**n) array_like
        Mass arrays; leading axes broadcast.
    check : bool, keyword-only
        Validate both inputs (default); ``False`` for inner loops on valid masses.

    Returns
    -------
    (..., 2**n) ndarray of float64

    Raises
    ------
    MassError
        Not numbers, different last axes, or masses that are not finite, non-negative and
        summing to 1.
    GeometryError
        Leading axes that do not broadcast.

    References
    ----------
    Hadj Henni et al. 2019, eq. (1) (the conjunctive part, ``m_{1 cap 2}``).

    Examples
    --------
    >>> combine_conjunctive([0, 0.95, 0, 0.05], [0, 0, 0.8, 0.2]).round(4).tolist()
    [0.76, 0.19, 0.04, 0.01]
    """
    a, b, n = _as_pair(m1, m2, check)
    if n == 2:
        return _conjunctive_binary(a, b)
    q = _commonality(a, n) * _commonality(b, n)
    return _mass_from_commonality(q, n)


def normalise_conjunctive(conj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dempster's normalisation of a conjunctive result, eq. (1)'s ``1 / (1 - K)``.

    Total conflict (``1 - K <= TOTAL_CONFLICT_TOL``) gives the vacuous mass. No input check: the
    input is the output of :func:`combine_conjunctive`.

    Parameters
    ----------
    conj : (..., 2**n) ndarray of float64

    Returns
    -------
    masses : (..., 2**n) ndarray of float64
        With ``m(empty) = 0``.
    conflict : (...) ndarray of float64
        ``K``, the conjunctive result's ``m(empty)``.
    """
    conflict = conj[..., 0].copy()
    denom = 1.0 - conflict
    total = denom <= TOTAL_CONFLICT_TOL
    # One reciprocal per cell, then products: the compiled kernels do the same, bit for bit.
    inverse = 1.0 / np.where(total, 1.0, denom)
    out = conj * inverse[..., None]
    out[..., 0] = 0.0
    if np.any(total):
        out[total] = 0.0
        out[total, -1] = 1.0
    return out, conflict


def combine_dempster(m1, m2, *, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Dempster's rule, eq. (1): the normalised conjunctive combination and its conflict.

    Parameters
    ----------
    m1, m2 : (..., 2**n) array_like
    check : bool, keyword-only
        Validate both inputs (default; see :func:`combine_conjunctive`).

    Returns
    -------
    masses : (..., 2**n) ndarray of float64
        ``m_{1 oplus 2}``, with ``m(empty) = 0``.
    conflict : (...) ndarray of float64
        ``K = m_{1 cap 2}(empty)`` per cell.

    Notes
    -----
    Total conflict (``K = 1``, within 1e-12) leaves Dempster's rule undefined. evgrid then returns
    the vacuous mass (``m(Omega) = 1``) for that cell, with ``conflict = 1``: two sources that
    contradict each other completely support nothing. No error is raised and no NaN appears.

    References
    ----------
    Hadj Henni et al. 2019, eq. (1).

    Examples
    --------
    >>> m, k = combine_dempster([0, 1, 0, 0], [0, 0, 1, 0])   # free vs occupied, both certain
    >>> m.tolist(), float(k)
    ([0.0, 0.0, 0.0, 1.0], 1.0)
    """
    return normalise_conjunctive(combine_conjunctive(m1, m2, check=check))


def discount(m, alpha, *, check: bool = True) -> np.ndarray:
    """Shafer's discounting, eq. (2): ``(1 - alpha) m(A)`` for ``A != Omega``; the rest on Omega.

    Parameters
    ----------
    m : (..., 2**n) array_like
    alpha : float or array_like broadcastable to ``m.shape[:-1]``
        Discount rate in [0, 1]; 0 keeps ``m``, 1 gives the vacuous mass.
    check : bool, keyword-only
        Validate ``m`` (default); ``alpha`` is always checked.

    Returns
    -------
    (..., 2**n) ndarray of float64

    References
    ----------
    Hadj Henni et al. 2019, eq. (2) (and eq. (8) for the prediction).

    Examples
    --------
    >>> discount([0, 1, 0, 0], 0.2).tolist()
    [0.0, 0.8, 0.0, 0.2]
    """
    arr, _ = _as_masses(m, check)
    a = _as_float(alpha, "alpha")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0) or np.any(a > 1.0):
        raise ParameterError(f"discount rate alpha must be in [0, 1], got {alpha!r}")
    out = arr * (1.0 - a)[..., None]
    out[..., -1] += a
    return out


@cache
def _pignistic_matrix(n: int) -> np.ndarray:
    """W[A, x] = [x in A] / |A| (row 0, the empty set, is zero): BetP = m @ W / (1 - m(empty))."""
    size = 1 << n
    w = np.zeros((size, n))
    for subset in range(1, size):
        members = [i for i in range(n) if subset >> i & 1]
        w[subset, members] = 1.0 / len(members)
    w.setflags(write=False)
    return w


def pignistic(m, *, check: bool = True) -> np.ndarray:
    """Pignistic probabilities of the singletons, eq. (3).

    ``BetP(x) = 1 / (1 - m(empty)) * sum over A containing x of m(A) / |A|``.

    Parameters
    ----------
    m : (..., 2**n) array_like
    check : bool, keyword-only
        Validate ``m`` (default).

    Returns
    -------
    (..., n) ndarray of float64
        Column ``i`` is ``BetP({elements[i]})``. A mass wholly on the empty set (``m(empty) = 1``)
        has no pignistic transform; evgrid returns the uniform ``1/n`` there.

    References
    ----------
    Hadj Henni et al. 2019, eq. (3).

    Examples
    --------
    >>> pignistic([0, 0.95, 0, 0.05]).tolist()
    [0.975, 0.025]
    """
    arr, n = _as_masses(m, check)
    if n == 2:
        half = 0.5 * arr[..., 3]
        bet = np.stack((arr[..., 1] + half, arr[..., 2] + half), axis=-1)
    else:
        bet = arr @ _pignistic_matrix(n)
    denom = 1.0 - arr[..., 0]
    empty = denom <= TOTAL_CONFLICT_TOL
    out = bet * (1.0 / np.where(empty, 1.0, denom))[..., None]
    if np.any(empty):
        out[empty] = 1.0 / n
    return out


def difbetp(m1, m2, *, check: bool = True) -> np.ndarray:
    """Distance between betting commitments (READING.md convention 6).

    ``DifBetP = max over subsets A of |BetP1(A) - BetP2(A)|``, which equals half the L1 distance
    between the two pignistic vectors (the best subset collects every singleton where
    ``BetP1 > BetP2``). For the binary frame it is the paper's max over singletons.

    Parameters
    ----------
    m1, m2 : (..., 2**n) array_like
    check : bool, keyword-only
        Validate both inputs (default).

    Returns
    -------
    (...) ndarray of float64, in [0, 1]

    References
    ----------
    Hadj Henni et al. 2019, eq. (4); Liu 2006, Definition 6.

    Examples
    --------
    >>> float(difbetp([0, 0, 0.95, 0.05], [0, 0.8, 0, 0.2]))  # Table I case II: 0.975 - 0.1
    0.875
    """
    a, b, _ = _as_pair(m1, m2, check)
    return 0.5 * np.abs(pignistic(a, check=False) - pignistic(b, check=False)).sum(axis=-1)


def conflict_pair(m1, m2, *, check: bool = True) -> np.ndarray:
    """The conflict pair ``<m_{1 cap 2}(empty), DifBetP>`` of eq. (4).

    Parameters
    ----------
    m1, m2 : (..., 2**n) array_like
    check : bool, keyword-only
        Validate both inputs (default).

    Returns
    -------
    (..., 2) ndarray of float64
        ``[..., 0]`` is the conjunctive mass of the empty set, ``[..., 1]`` the DifBetP.

    References
    ----------
    Hadj Henni et al. 2019, eq. (4); Liu 2006.
    """
    a, b, _ = _as_pair(m1, m2, check)
    return np.stack((combine_conjunctive(a, b, check=False)[..., 0],
                     difbetp(a, b, check=False)), axis=-1)
