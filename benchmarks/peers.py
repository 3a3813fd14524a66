"""Peers of evgrid's detector for the benchmarks: Algorithm 1 as others would write it.

* :func:`pyds_step`: per cell, on py-dempster-shafer (``pyds``) mass functions — what a researcher
  would write from the paper with the best-known Python Dempster-Shafer library.
* :func:`torchbelief_step`: vectorised over the grid with torchbelief's tensor operations, on the
  CPU (needs ``torch`` and ``torchbelief``; neither is an evgrid dependency).

Both implement READING.md's conventions (the same reading as ``evgrid.algorithm1``) so that the
benchmark can check that they agree with evgrid before it times them.
"""

from __future__ import annotations

import numpy as np

FREE, OCC = "f", "o"
OMEGA = (FREE, OCC)


def pyds_step(sensor_values, prev_state, *, alpha_sensors, alpha_pred, thresholds, tol=1e-9):
    """One step of Algorithm 1, cell by cell, with pyds (binary frame, categorical decision).

    Parameters
    ----------
    sensor_values : list of (H, W) int8
        OccupancyGrid values -1 / 0 / 100, one grid per sensor.
    prev_state : (H, W) int8
        -1 unknown, 0 free, 1 occupied.

    Returns
    -------
    state : (H, W) int8
    dynamic : (H, W) bool
    """
    from pyds import MassFunction

    eps, eta, delta = thresholds.epsilon, thresholds.eta, thresholds.delta
    state = np.full(prev_state.shape, -1, np.int8)
    dynamic = np.zeros(prev_state.shape, bool)
    for cell in np.ndindex(prev_state.shape):
        sensors = []
        for grid, alpha in zip(sensor_values, alpha_sensors):
            v = int(grid[cell])
            if v == 0:
                sensors.append(MassFunction({(FREE,): 1 - alpha, OMEGA: alpha}))
            elif v == 100:
                sensors.append(MassFunction({(OCC,): 1 - alpha, OMEGA: alpha}))
            else:
                sensors.append(MassFunction({OMEGA: 1.0}))
        # Step 1: eqs. (6)-(7).
        conj = sensors[0]
        for m in sensors[1:]:
            conj = conj.combine_conjunctive(m, normalization=False)
        k_perc = conj[()] if len(sensors) > 1 else 0.0
        perc = conj.copy()
        if perc[()] >= 1.0 - 1e-12:
            perc = MassFunction({OMEGA: 1.0})
        else:
            perc.normalize()
        dif_perc = 0.0
        for i in range(len(sensors)):
            for j in range(i + 1, len(sensors)):
                p, q = sensors[i].pignistic(), sensors[j].pignistic()
                dif_perc = max(dif_perc, max(abs(p[(e,)] - q[(e,)]) for e in OMEGA))
        # Step 2: eqs. (8)-(10).
        s = int(prev_state[cell])
        prior = {-1: {OMEGA: 1.0}, 0: {(FREE,): 1.0}, 1: {(OCC,): 1.0}}[s]
        pred = MassFunction({k: (1 - alpha_pred) * v for k, v in prior.items()})
        pred[OMEGA] += alpha_pred
        conj_t = perc.combine_conjunctive(pred, normalization=False)
        k_temp = conj_t[()]
        p, q = perc.pignistic(), pred.pignistic()
        dif_apost = max(abs(p[(e,)] - q[(e,)]) for e in OMEGA)
        # Step 3.
        if k_temp < eps[0] - tol and dif_apost < eps[1] - tol:
            fused = conj_t.copy()
            if fused[()] >= 1.0 - 1e-12:
                fused = MassFunction({OMEGA: 1.0})
            else:
                fused.normalize()
        elif k_perc <= eta[0] + tol and dif_perc <= eta[1] + tol:
            fused = perc
        else:
            fused = MassFunction({OMEGA: 1.0})
        # Step 4.
        for index, e in enumerate(OMEGA):
            if fused[(e,)] > 0.5 + tol:
                state[cell] = index
                dynamic[cell] = (k_perc - k_temp <= delta[0] + tol
                                 and dif_perc - dif_apost <= delta[1] + tol)
    return state, dynamic


def torchbelief_available() -> str | None:
    """None if torch and torchbelief import, else the reason they don't."""
    try:
        import torch  # noqa: F401
        import torchbelief  # noqa: F401
    except Exception as err:  # noqa: BLE001 - any import failure is a reason to report
        return f"{type(err).__name__}: {err}"
    return None


def torchbelief_step(sensor_masses, prior, *, alpha_pred, thresholds, n, tol=1e-9):
    """One step of Algorithm 1 over whole grids with torchbelief tensors (graded decision).

    Parameters
    ----------
    sensor_masses : list of (H, W, 2**n) torch.float64 tensors
        Discounted sensor masses (bitmask layout, as evgrid's).
    prior : (H, W, 2**n) torch.float64 tensor

    Returns
    -------
    state : (H, W) torch.int8
    dynamic : (H, W) torch.bool
    posterior : (H, W, 2**n) torch.float64
    """
    import torch
    import torchbelief as tb

    frame = tb.Frame(n)
    eps, eta, delta = thresholds.epsilon, thresholds.eta, thresholds.delta

    def normalise(conj):
        denom = 1.0 - conj[..., :1]
        total = denom <= 1e-12
        out = conj / torch.where(total, torch.ones_like(denom), denom)
        out[..., 0] = 0.0
        vac = tb.vacuous(frame, conj.shape[:-1], dtype=conj.dtype)
        return torch.where(total, vac, out)

    def difbetp(a, b):
        return 0.5 * (tb.pignistic(a, frame) - tb.pignistic(b, frame)).abs().sum(-1)

    conj = sensor_masses[0]
    for m in sensor_masses[1:]:
        conj = tb.conjunctive(conj, m, frame)
    k_perc = conj[..., 0]
    perc = normalise(conj)
    dif_perc = torch.zeros_like(k_perc)
    for i in range(len(sensor_masses)):
        for j in range(i + 1, len(sensor_masses)):
            dif_perc = torch.maximum(dif_perc, difbetp(sensor_masses[i], sensor_masses[j]))
    pred = tb.discount(prior, 1.0 - alpha_pred, frame)  # torchbelief's alpha is the reliability
    conj_t = tb.conjunctive(perc, pred, frame)
    k_temp = conj_t[..., 0]
    dif_apost = difbetp(perc, pred)
    keep = (k_temp < eps[0] - tol) & (dif_apost < eps[1] - tol)
    agree = (k_perc <= eta[0] + tol) & (dif_perc <= eta[1] + tol)
    vac = tb.vacuous(frame, k_perc.shape, dtype=perc.dtype)
    fused = torch.where(keep[..., None], normalise(conj_t),
                        torch.where(agree[..., None], perc, vac))
    singletons = fused[..., [1 << k for k in range(n)]]
    decided = singletons > 0.5 + tol
    is_decided = decided.any(-1)
    state = torch.where(is_decided, decided.to(torch.int8).argmax(-1), -1).to(torch.int8)
    dynamic = (is_decided & (k_perc - k_temp <= delta[0] + tol)
               & (dif_perc - dif_apost <= delta[1] + tol))
    return state, dynamic, fused
