"""Slow, obviously-correct twins of evgrid's kernels, for the tests to compare against.

Everything here works on one cell at a time with mass functions as ``{frozenset: mass}`` dicts and
the double loops of the textbook definitions. It shares no code with ``evgrid`` except the layout
convention used to convert to and from arrays (READING.md convention 1).
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

TOL = 1e-9


def to_dict(m, elements) -> dict[frozenset, float]:
    """Array in the bitmask layout -> {frozenset of element names: mass}."""
    out = {}
    for k, v in enumerate(np.asarray(m, dtype=float)):
        out[frozenset(e for i, e in enumerate(elements) if k >> i & 1)] = float(v)
    return out


def to_array(d: dict[frozenset, float], elements) -> np.ndarray:
    out = np.zeros(1 << len(elements))
    for s, v in d.items():
        out[sum(1 << elements.index(e) for e in s)] += v
    return out


def conjunctive(m1: dict, m2: dict) -> dict:
    """m(A) = sum over B, C with B & C == A of m1(B) m2(C): the double loop of eq. (1)."""
    out: dict[frozenset, float] = {}
    for b, x in m1.items():
        for c, y in m2.items():
            a = b & c
            out[a] = out.get(a, 0.0) + x * y
    return out


def dempster(m1: dict, m2: dict, omega: frozenset) -> tuple[dict, float]:
    conj = conjunctive(m1, m2)
    k = conj.get(frozenset(), 0.0)
    if 1.0 - k <= 1e-12:
        return {omega: 1.0}, k
    return {a: v / (1.0 - k) for a, v in conj.items() if a}, k


def discount(m: dict, alpha: float, omega: frozenset) -> dict:
    out = {a: (1.0 - alpha) * v for a, v in m.items()}
    out[omega] = out.get(omega, 0.0) + alpha
    return out


def betp(m: dict, elements) -> dict[str, float]:
    empty = m.get(frozenset(), 0.0)
    out = {e: 0.0 for e in elements}
    for a, v in m.items():
        for e in a:
            out[e] += v / len(a)
    return {e: p / (1.0 - empty) for e, p in out.items()}


def difbetp(m1: dict, m2: dict, elements) -> float:
    """max over every subset A of |BetP1(A) - BetP2(A)| (Liu 2006), by enumeration."""
    p1, p2 = betp(m1, elements), betp(m2, elements)
    best = 0.0
    for r in range(1, len(elements) + 1):
        for subset in combinations(elements, r):
            best = max(best, abs(sum(p1[e] - p2[e] for e in subset)))
    return best


def coarsen(m: dict) -> dict:
    """Each focal set to its image on {free, obstacle}: "free" stays, any class is "obstacle"."""
    out: dict[frozenset, float] = {}
    for a, v in m.items():
        image = frozenset(("free" if e == "free" else "obstacle") for e in a)
        out[image] = out.get(image, 0.0) + v
    return out


def sensor_mass(value: int, alpha: float, elements, occupied: frozenset) -> dict:
    """Eq. (5): -1 unknown, 0 free, 100 occupied (the union `occupied`)."""
    omega = frozenset(elements)
    if value == -1:
        return {omega: 1.0}
    target = frozenset({"free"}) if value == 0 else occupied
    return {target: 1.0 - alpha, omega: alpha}


def algorithm1_cell(
    sensors: list[dict],
    prior: dict,
    elements,
    *,
    alpha_pred: float,
    eps,
    eta,
    delta,
    temporal_conflict: str = "paper",
    decision: str = "categorical",
    agreement: str = "paper",
    coverage: str = "paper",
) -> dict:
    """Algorithm 1 for one cell, written out step by step."""
    omega = frozenset(elements)
    perc_pair = None
    if agreement == "coarse" and len(elements) > 2:
        coarse = [coarsen(m) for m in sensors]
        r = algorithm1_cell(coarse, {frozenset({"free", "obstacle"}): 1.0}, ("free", "obstacle"),
                            alpha_pred=alpha_pred, eps=eps, eta=eta, delta=delta, coverage=coverage)
        perc_pair = r["perception_pair"]
    # Step 1: perception (eqs. 6-7), conventions 8 for several sensors.
    conj = sensors[0]
    for m in sensors[1:]:
        conj = conjunctive(conj, m)
    k_perc = conj.get(frozenset(), 0.0) if len(sensors) > 1 else 0.0
    if 1.0 - conj.get(frozenset(), 0.0) <= 1e-12:
        perc = {omega: 1.0}
    else:
        perc = {a: v / (1.0 - conj.get(frozenset(), 0.0)) for a, v in conj.items() if a}
    def observes(m: dict) -> bool:
        return m.get(omega, 0.0) < 1.0 - TOL

    dif_perc = 0.0
    for i in range(len(sensors)):
        for j in range(i + 1, len(sensors)):
            if coverage == "observed" and not (observes(sensors[i]) and observes(sensors[j])):
                continue
            dif_perc = max(dif_perc, difbetp(sensors[i], sensors[j], elements))
    if perc_pair is not None:
        k_perc, dif_perc = perc_pair
    # Step 2: prediction (eq. 8), temporal fusion (eq. 9), pair (eq. 10).
    pred = discount(prior, alpha_pred, omega)
    apost, k_temp = dempster(perc, pred, omega)
    dif_apost = difbetp(perc, pred, elements)
    # Step 3.
    if temporal_conflict == "paper":
        keep = k_temp < eps[0] - TOL and dif_apost < eps[1] - TOL
    else:
        keep = not (k_temp > eps[0] + TOL and dif_apost > eps[1] + TOL)
    if keep:
        fused = apost
    elif k_perc <= eta[0] + TOL and dif_perc <= eta[1] + TOL:
        fused = perc
    else:
        fused = {omega: 1.0}
    # Step 4.
    evol = (k_perc - k_temp, dif_perc - dif_apost)
    state, dynamic = -1, False
    for i, e in enumerate(elements):
        if fused.get(frozenset({e}), 0.0) > 0.5 + TOL:
            state = i
            dynamic = evol[0] <= delta[0] + TOL and evol[1] <= delta[1] + TOL
    if decision == "categorical":
        posterior = {frozenset({elements[state]}): 1.0} if state >= 0 else {omega: 1.0}
    else:
        posterior = fused
    return {
        "state": state,
        "dynamic": dynamic,
        "posterior": posterior,
        "perception_pair": (k_perc, dif_perc),
        "temporal_pair": (k_temp, dif_apost),
        "evolution": evol,
    }


def align_points_reference(points, map_points, map_centres, map_normals, initial, *, prior,
                           prior_information, max_correspondence, point_sigma, huber,
                           max_iterations, map_usable):
    """Twin of ``evgrid.registration.align_points``: one point at a time, brute-force neighbours.

    Each iteration places every return with the current pose, finds its nearest map point by
    trying them all, and adds its rows to the 3x3 normal equations: one row along the map line's
    normal, or two rows (x and y) to the map point where it has no line, each weighted by Huber's
    weight of the return's distance. The prior adds ``information @ (pose - prior)``.
    Returns ``(pose, matches)``.
    """
    import math

    pose = [float(v) for v in initial]
    matches = 0
    threshold = huber * point_sigma
    for _ in range(max_iterations):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        hessian = [[float(prior_information[i][k]) for k in range(3)] for i in range(3)]
        error = [pose[0] - prior[0], pose[1] - prior[1],
                 (pose[2] - prior[2] + math.pi) % (2 * math.pi) - math.pi]
        gradient = [sum(prior_information[i][k] * error[k] for k in range(3)) for i in range(3)]
        matches = 0
        for px, py in points:
            rx, ry = c * px - s * py, s * px + c * py
            wx, wy = rx + pose[0], ry + pose[1]
            best, best_d = -1, math.inf
            for j, (mx, my) in enumerate(map_points):
                d = math.hypot(wx - mx, wy - my)
                if d < best_d:
                    best, best_d = j, d
            if best < 0 or best_d >= max_correspondence or not map_usable[best]:
                continue
            matches += 1
            nx, ny = map_normals[best]
            if nx != 0.0 or ny != 0.0:
                cx, cy = map_centres[best]
                rows = [((nx, ny), nx * (wx - cx) + ny * (wy - cy))]
            else:
                mx, my = map_points[best]
                rows = [((1.0, 0.0), wx - mx), ((0.0, 1.0), wy - my)]
            distance = abs(rows[0][1]) if len(rows) == 1 else best_d
            weight = 1.0 if distance <= threshold else threshold / distance
            for (ax, ay), r in rows:
                jac = (ax, ay, -ax * ry + ay * rx)
                for i in range(3):
                    gradient[i] += weight * jac[i] * r / point_sigma**2
                    for k in range(3):
                        hessian[i][k] += weight * jac[i] * jac[k] / point_sigma**2
        step = -np.linalg.solve(np.array(hessian), np.array(gradient))
        pose = [pose[0] + step[0], pose[1] + step[1],
                (pose[2] + step[2] + math.pi) % (2 * math.pi) - math.pi]
        if math.hypot(step[0], step[1]) < 1e-4 and abs(step[2]) < 1e-5:
            break
    return np.array(pose), matches


def objects_reference(mask, geometry, *, min_cells: int = 3, connectivity: int = 8):
    """``evgrid.objects.find_objects`` on one mask, over the whole grid with scipy's measurements.

    Returns ``(cells, x, y, row, col)`` tuples, largest first (ties by row, then column), as the
    library orders its objects.
    """
    from scipy import ndimage

    structure = ndimage.generate_binary_structure(2, 1 if connectivity == 4 else 2)
    labels, count = ndimage.label(mask, structure=structure)
    if count == 0:
        return []
    index = np.arange(1, count + 1)
    sizes = ndimage.sum_labels(mask, labels, index).astype(np.int64)
    centres = np.asarray(ndimage.center_of_mass(mask, labels, index), dtype=np.float64)
    out = []
    for size, (row, col) in zip(sizes, centres.reshape(-1, 2)):
        if size >= min_cells:
            x, y = geometry.cell_to_world(col=col, row=row)
            out.append((int(size), float(x), float(y), float(row), float(col)))
    return sorted(out, key=lambda o: (-o[0], o[3], o[4]))
