"""Frame kernels written out per frame size: Algorithm 1 for two sensors, vectorised over cells.

Private; no checks, no I/O. The general frame kernel (:func:`evgrid._kernels.detector.frame`)
keeps a cell's 2**n masses in scratch arrays and loops over subsets, so LLVM compiles its cell
loop to scalar code (about 400 cycles a cell at n = 4, benchmarks/RESULTS.md). Here the same
arithmetic, in the same order, is generated as straight-line Python source for one frame size
``n``: every mass a local variable, every index of the commonality transforms (eqs. 1-2 through
the zeta / Moebius transforms) and of the pignistic transform (eq. 3) a constant, every choice a
select. The cell loop then has no inner loop and no memory temporaries, and LLVM's loop
vectoriser runs it on 4 cells per 256-bit register (8 in float32), loading each cell's masses
with gathers (``vgatherqpd``) and writing the posterior with scatters (``vscatterqpd``).

Two details make that happen:

* Loads and stores go through :func:`_load` / :func:`_store`, which address the element with an
  ``inbounds`` getelementptr. numba's own indexing emits a plain one, for which LLVM must assume
  at run time that each of the 48 + 16 strided addresses does not wrap; past 16 such assumptions
  it gives up vectorising ("Too many SCEV assumptions").
* Each (prior mode, posterior write) pair is its own function, and every choice in the cell is
  an LLVM select (:func:`_select`), so the cell body has no branch.

The source is compiled with this file as its file name, so that numba's on-disk cache
(``cache=True``) can key it: the generated text is a function of this file, whose content hash
numba checks (as for any cached numba function, a change only in the helpers it imports from
:mod:`evgrid._kernels.detector` needs the cache cleared). Each function is generated, compiled
and cached on first use (:func:`frame_kernel`). Above :data:`SIZES` the written-out code is no
longer vectorised: at n = 6 (30 s to compile) LLVM would need more run-time alias checks between
the 4 x 64 strided accesses than it allows, and the scalar code is only 1.3x the general kernel;
larger frames stay with the general kernel.

Results: the same operations in the same order as the general kernel, so float64 results are bit
for bit its results (tests/test_kernels.py). float32 masses are computed in float32, with the
constants of :func:`evgrid._fastpath.float32_constants`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from evgrid._kernels.detector import _TOTAL, PRIOR_MASSES, PRIOR_STATE, PRIOR_VACUOUS, _like

#: Frame sizes with a written-out kernel (two sensors, ``agreement="paper"``).
SIZES = (3, 4, 5)


def _flat(array, index) -> bool:
    # The element address is data + index: only right for a contiguous 1-D array.
    return (isinstance(array, types.Array) and array.ndim == 1 and array.layout == "C"
            and isinstance(index, types.Integer))


@intrinsic
def _load(typingctx, array, index):
    """``array[index]`` through an inbounds getelementptr (1-D C array, unsigned index)."""
    if not _flat(array, index):
        return None

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        pointer = builder.gep(data, [args[1]], inbounds=True)
        return context.unpack_value(builder, signature.args[0].dtype, pointer)

    return array.dtype(array, index), codegen


@intrinsic
def _store(typingctx, array, index, value):
    """``array[index] = value`` through an inbounds getelementptr."""
    if not _flat(array, index):
        return None

    def codegen(context, builder, signature, args):
        array_type, _, value_type = signature.args
        data = context.make_array(array_type)(context, builder, args[0]).data
        pointer = builder.gep(data, [args[1]], inbounds=True)
        stored = context.cast(builder, args[2], value_type, array_type.dtype)
        context.pack_value(builder, array_type.dtype, stored, pointer)
        return context.get_dummy_value()

    return types.void(array, index, value), codegen


@intrinsic
def _select(typingctx, condition, if_true, if_false):
    """``if_true if condition else if_false`` as one LLVM select: no branch, and no basic blocks
    for numba to type (a ternary makes three; with them the n = 4 kernel took 8.4 s to compile,
    n = 5 26 s; with this 3.2 s and 8.5 s, at a load average of 5)."""
    result = typingctx.unify_pairs(if_true, if_false)

    def codegen(context, builder, signature, args):
        condition_type, true_type, false_type = signature.args
        chosen = context.cast(builder, args[0], condition_type, types.boolean)
        return builder.select(chosen, context.cast(builder, args[1], true_type, result),
                              context.cast(builder, args[2], false_type, result))

    return result(condition, if_true, if_false), codegen


# --------------------------------------------------------------------------------------------
# Source generation: each helper appends lines for one cell, on names ``{prefix}{subset}``.
# --------------------------------------------------------------------------------------------


def _names(prefix: str, size: int) -> list[str]:
    return [f"{prefix}{k}" for k in range(size)]


def _transform(lines: list[str], names: list[str], sign: str) -> None:
    """Superset sums (``+``, the zeta transform) or their inverse (``-``, Moebius) in place, in
    evgrid.belief._commonality's order: one pass per bit, over the subsets without it."""
    size = len(names)
    for bit_index in range(size.bit_length() - 1):
        bit = 1 << bit_index
        for k in range(size):
            if not k & bit:
                lines.append(f"{names[k]} = {names[k]} {sign} {names[k | bit]}")


def _conjunctive(lines: list[str], first: str, second: str, out: str, size: int) -> None:
    """Eq. (1) through commonalities: zeta of each, pointwise product, Moebius."""
    for prefix in (first, second):
        lines += [f"q{prefix}{k} = {prefix}{k}" for k in range(size)]
        _transform(lines, _names(f"q{prefix}", size), "+")
    lines += [f"{out}{k} = q{first}{k} * q{second}{k}" for k in range(size)]
    _transform(lines, _names(out, size), "-")


def _normalise(lines: list[str], conj: str, out: str, size: int) -> None:
    """Eq. (2)'s normalisation, vacuous in total conflict; ``{out}0`` is left out (it is 0)."""
    lines += [f"{out}_denom = one - {conj}0", f"{out}_total = {out}_denom <= total_conflict",
              f"{out}_inverse = one / _select({out}_total, one, {out}_denom)"]
    lines += [f"{out}{k} = _select({out}_total, zero, {conj}{k} * {out}_inverse)"
              for k in range(1, size - 1)]
    lines.append(f"{out}{size - 1} = _select({out}_total, one, {conj}{size - 1} * {out}_inverse)")


def _pignistic(lines: list[str], masses: str, n: int) -> list[str]:
    """Eq. (3): BetP(x) = sum over A containing x of m(A) / |A|, / (1 - m(empty))."""
    size = 1 << n
    bet = _names(f"{masses}_bet", n)
    for x in range(n):
        terms = [f"{masses}{a}" if a.bit_count() == 1 else f"{masses}{a} * weight{a.bit_count()}"
                 for a in range(1, size) if a >> x & 1]
        lines.append(f"{bet[x]} = " + " + ".join(terms))
    lines += [f"{masses}_denom = one - {masses}0",
              f"{masses}_empty = {masses}_denom <= total_conflict",
              f"{masses}_inverse = one / _select({masses}_empty, one, {masses}_denom)"]
    lines += [f"{b} = _select({masses}_empty, uniform, {b} * {masses}_inverse)" for b in bet]
    return bet


def _difbetp(lines: list[str], first: str, second: str, out: str, n: int) -> None:
    """Half the L1 distance between the pignistic vectors (READING.md convention 6)."""
    bet1, bet2 = _pignistic(lines, first, n), _pignistic(lines, second, n)
    lines.append(f"{out} = half * (" + " + ".join(f"abs({p} - {q})" for p, q in zip(bet1, bet2))
                 + ")")


def _at(k: int) -> str:
    """The index of the cell's mass ``k``: unsigned, so no negative-index test."""
    return f"j + offset{k}" if k else "j"


def _checks(lines: list[str], masses: str, size: int) -> None:
    """validate_masses' tests on one cell: >= -atol (NaN fails), sums to 1 within atol."""
    names = _names(masses, size)
    lines.append(f"{masses}_ok = " + " & ".join(f"({m} >= low)" for m in names))
    lines.append(f"{masses}_sum = " + " + ".join(names))
    lines.append(f"bad = bad | (not ({masses}_ok & (abs({masses}_sum - one) <= atol)))")


def _cell_body(n: int, prior_mode: int, write_posterior: bool) -> list[str]:
    """One cell of Algorithm 1, cell index ``i`` and mass offset ``j``, as
    :func:`evgrid._kernels.detector.frame` computes it for two sensors."""
    size, last = 1 << n, (1 << n) - 1
    lines: list[str] = []
    for prefix, array in (("a", "m0"), ("b", "m1")):
        lines += [f"{prefix}{k} = _load({array}, {_at(k)})" for k in range(size)]
        _checks(lines, prefix, size)
    # Step 1: perception, eqs. (6)-(7).
    _conjunctive(lines, "a", "b", "c", size)
    lines.append("k_perc = c0")
    _normalise(lines, "c", "p", size)
    lines.append("p0 = zero")
    _difbetp(lines, "a", "b", "dif_perc", n)
    # coverage="observed": only where both sensors observe the cell.
    lines += [f"seen = (a{last} < observe_below) & (b{last} < observe_below)",
              "dif_perc = _select(seen | (not observed), dif_perc, zero)"]
    # Step 2: prediction, eq. (8); temporal fusion, eq. (9); pair, eq. (10).
    if prior_mode == PRIOR_MASSES:
        lines += [f"d{k} = _load(prior_masses, {_at(k)}) * keep_pred" for k in range(size)]
        lines.append(f"d{last} = d{last} + alpha_pred")
    else:
        lines.append("previous = prior_state[i]" if prior_mode == PRIOR_STATE else "previous = -1")
        for k in range(last):
            singleton = k and not k & (k - 1)
            lines.append(f"d{k} = _select(previous == {k.bit_length() - 1}, keep_pred, zero)"
                         if singleton else f"d{k} = zero")
        lines.append(f"d{last} = _select(previous < 0, keep_pred, zero) + alpha_pred")
    _difbetp(lines, "p", "d", "dif_apost", n)
    _conjunctive(lines, "p", "d", "t", size)
    # Step 3 (both readings computed, one selected: no branch).
    lines += ["paper = (t0 < eps0) & (dif_apost < eps1)",
              "liu_keep = not ((t0 > eps0) & (dif_apost > eps1))",
              "keep = _select(liu, liu_keep, paper)",
              "agree = (k_perc <= eta0) & (dif_perc <= eta1)"]
    _normalise(lines, "t", "f", size)
    lines += [f"g{k} = _select(keep, f{k}, _select(agree, p{k}, zero))" for k in range(1, last)]
    lines.append(f"g{last} = _select(keep, f{last}, _select(agree, p{last}, one))")
    # Step 4: decide (the first element above 1/2); eq. (11) against delta.
    lines.append("cell = np.int64(-1)")
    lines += [f"cell = _select(g{1 << x} > half_tol, np.int64({x}), cell)"
              for x in reversed(range(n))]
    lines += ["_store(state, i, np.int8(cell))",
              "_store(dynamic, i, (cell >= 0) & (k_perc - t0 <= delta0)"
              " & (dif_perc - dif_apost <= delta1))"]
    if write_posterior:
        lines.append(f"_store(posterior, {_at(0)}, zero)")
        lines += [f"_store(posterior, {_at(k)}, g{k})" for k in range(1, size)]
    return lines


_PROLOGUE = """\
def {name}(m0, m1, prior_masses, prior_state, const, state, dynamic, posterior, lo, hi):
    alpha_pred = const.alpha_pred
    zero, one, half = _like(0.0, alpha_pred), _like(1.0, alpha_pred), _like(0.5, alpha_pred)
    uniform, total_conflict = _like({uniform!r}, alpha_pred), _like({total!r}, alpha_pred)
{weights}
    atol = _like(const.atol, alpha_pred)
    low = -atol
    keep_pred = one - alpha_pred
    eps0, eps1, eta0, eta1 = const.eps0, const.eps1, const.eta0, const.eta1
    delta0, delta1, half_tol = const.delta0, const.delta1, const.half_tol
    liu, observed, observe_below = const.liu, const.observed, const.observe_below
{offsets}
    bad = False  # an OR, not a count: an int64 lane per cell would halve float32's vector width
    for i in range(np.uint64(lo), np.uint64(hi)):
        j = offset{size} * i
"""

_MODE_NAMES = {PRIOR_VACUOUS: "vacuous", PRIOR_STATE: "state", PRIOR_MASSES: "masses"}


def frame_source(n: int, prior_mode: int, write_posterior: bool) -> tuple[str, str]:
    """The generated kernel's name and Python source (see :func:`frame_kernel`)."""
    size = 1 << n
    name = f"frame_{n}_{_MODE_NAMES[prior_mode]}{'_posterior' if write_posterior else ''}"
    weights = "\n".join(f"    weight{c} = _like({1.0 / c!r}, alpha_pred)" for c in range(2, n + 1))
    offsets = "\n".join(f"    offset{k} = np.uint64({k})" for k in range(1, size + 1))
    head = _PROLOGUE.format(name=name, uniform=1.0 / n, total=_TOTAL, weights=weights,
                            offsets=offsets, size=size)
    body = "".join(f"        {line}\n" for line in _cell_body(n, prior_mode, write_posterior))
    return name, head + body + "    return np.int64(bad)\n"


_KERNELS: dict[tuple[int, int, bool], Any] = {}  # numba dispatchers


def frame_kernel(n: int, prior_mode: int, write_posterior: bool):
    """The two-sensor kernel of an ``n``-element frame, generated and compiled on first use.

    ``kernel(m0, m1, prior_masses, prior_state, const, state, dynamic, posterior, lo, hi)``
    updates the cells ``lo:hi``. Arguments as :func:`evgrid._kernels.detector.binary_2`: the
    masses ``(N * 2**n,)`` flattened, float64 or float32 (computed in the constants' type);
    ``prior_masses`` read for ``PRIOR_MASSES``, ``prior_state`` for ``PRIOR_STATE``, ``posterior``
    written when ``write_posterior``. Returns 1 when some sensor cell fails the mass checks,
    else 0. The dispatcher is kept per ``(n, prior_mode, write_posterior)`` and caches its
    machine code on disk.
    """
    key = (n, prior_mode, bool(write_posterior))
    kernel = _KERNELS.get(key)
    if kernel is None:
        name, source = frame_source(*key)
        # __name__: numba's cache rebuilds the function's environment from this module.
        namespace = {"__name__": __name__, "np": np, "_like": _like, "_load": _load,
                     "_store": _store, "_select": _select}
        exec(compile(source, __file__, "exec"), namespace)  # noqa: S102 - our own generated text
        kernel = njit(cache=True, nogil=True, error_model="numpy")(namespace[name])
        _KERNELS[key] = kernel
    return kernel
