"""The optimal target configuration (paper III-A): where the faulty units should sit.

Among the configurations with the same units, the target maximises the CM of the assembly as a
whole. Three target specifications:

``same_shape``
    Keep the occupied cells; choose the cells of the faulty units.
``cells``
    The same on a given shape of n cells.
``free``
    Search the shapes of n cells too: exhaustively over every fixed polyomino up to
    :data:`FREE_EXACT_MAX_UNITS` units, by a stated heuristic beyond (see :func:`free_shape`).

The placement search is exact. Every candidate normal ``xi`` gives an upper bound ``h(xi)`` on
the CM, and ``h`` is affine in the rotor efficiencies inside its two absolute values, so the
bound of one normal is cheap to evaluate for every placement at once. The search keeps a small
active set of normals: bound every placement with it, evaluate the best-bounded placement
exactly (:func:`transformars.cm.margin_and_normal`), and either stop (its exact CM reaches its
bound, so no other placement can beat it) or add the normal that bound it to the active set.
A handful of rounds settles a search over tens of thousands of placements.

Ties are broken deterministically: the first placement in lexicographic order of the faulty
units' cell indices (shape cells sorted by (i, j)) among those within 1e-9 of the best CM.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations, permutations

import numpy as np
from scipy.optimize import linear_sum_assignment

from transformars.cm import (
    allocation_matrix,
    controllability_margin,
    margin_and_normal,
    projection_margin,
)
from transformars.errors import InfeasibleError
from transformars.grid import GRID_SYMMETRIES, Cell, is_connected, neighbours, transform_cell
from transformars.model import Swarm, UnitType

__all__ = [
    "Target",
    "Placement",
    "FREE_EXACT_MAX_UNITS",
    "best_placement",
    "fixed_polyominoes",
    "free_shape",
    "optimal_target",
    "target_for_swarm",
]

FREE_EXACT_MAX_UNITS = 8
"""Largest n for which ``free`` enumerates every fixed polyomino of n cells (2725 at n = 8)."""

_TIE = 1e-9


@dataclass(frozen=True)
class Target:
    """An optimal target configuration.

    Attributes
    ----------
    cells : tuple of (int, int)
        Target cell of each unit, in the input order.
    cm : float
        CM of the target assembly (one connected piece), N / N m.
    exact : bool
        True when the search proved optimality.
    method : str
        ``"exhaustive"`` (every placement bounded and the best proved), ``"active-set"``
        (the same search on the given shape), or ``"heuristic"`` (free shapes beyond
        :data:`FREE_EXACT_MAX_UNITS`).
    """

    cells: tuple[Cell, ...]
    cm: float
    exact: bool
    method: str


@dataclass(frozen=True)
class Placement:
    """Best cells for the faulty units on one shape.

    Attributes
    ----------
    shape : tuple of (int, int)
        The shape's cells, sorted.
    fault_cells : tuple of (int, int)
        Cell of each faulty unit, in the order the efficiencies were given.
    cm : float
        The CM of the shape with the faulty units there.
    rounds : int
        Exact CM evaluations the search needed.
    candidates : int
        Placements considered.
    """

    shape: tuple[Cell, ...]
    fault_cells: tuple[Cell, ...]
    cm: float
    rounds: int
    candidates: int


def _placements(n_cells: int, patterns: np.ndarray) -> np.ndarray:
    """All injective maps of the faulty units to cell indices, lexicographic, shape (M, nf).

    Faulty units with identical efficiency patterns are interchangeable: only increasing
    index tuples are kept among them.
    """
    nf = len(patterns)
    if nf == 0:
        return np.zeros((1, 0), dtype=np.int64)
    # group identical patterns
    groups: list[list[int]] = []
    for f in range(nf):
        for g in groups:
            if np.array_equal(patterns[g[0]], patterns[f]):
                g.append(f)
                break
        else:
            groups.append([f])
    if len(groups) == 1:
        arr = np.array(list(combinations(range(n_cells), nf)), dtype=np.int64)
        return arr.reshape(-1, nf)
    arr = np.array(list(permutations(range(n_cells), nf)), dtype=np.int64).reshape(-1, nf)
    keep = np.ones(len(arr), dtype=bool)
    for g in groups:
        for a, b in zip(g, g[1:]):
            keep &= arr[:, a] < arr[:, b]
    return arr[keep]


def best_placement(
    shape: Sequence[Cell], fault_efficiency: np.ndarray, unit_type: UnitType,
    prefer: Sequence[Cell] | None = None,
) -> Placement:
    """Cells of the faulty units on ``shape`` that maximise the CM (exact active-set search).

    Among placements within 1e-9 of the best CM, the one with the smallest total grid distance
    from ``prefer`` (the faulty units' current cells, when given) wins, then the first in
    lexicographic order: an assembly whose faulty units already sit on optimal cells keeps
    them there.

    Parameters
    ----------
    shape : sequence of (int, int)
        The target shape's cells (n of them, distinct).
    fault_efficiency : array_like, shape (nf, n_rotors)
        Effective rotor efficiencies of the faulty units (all other units healthy).
    unit_type : UnitType

    Returns
    -------
    Placement
    """
    cells = sorted(tuple(int(v) for v in c) for c in shape)
    n, nr = len(cells), unit_type.n_rotors
    pat = np.asarray(fault_efficiency, dtype=float).reshape(-1, nr)
    nf = len(pat)
    if nf > n:
        raise InfeasibleError(f"{nf} faulty units do not fit in a shape of {n} cells")
    cand = _placements(n, pat)
    carr = np.array(cells, dtype=int)

    def eta_of(row: np.ndarray) -> np.ndarray:
        eta = np.ones((n, nr))
        eta[row] = pat
        return eta

    if nf == 0:
        cm = controllability_margin(carr, np.ones((n, nr)), unit_type)
        return Placement(tuple(cells), (), cm, 1, 1)

    F2 = 0.5 * unit_type.max_rotor_thrust
    W = n * unit_type.weight
    B1 = allocation_matrix(carr, np.ones((n, nr)), unit_type)  # healthy columns (4, R)
    deficit = 1.0 - pat  # (nf, nr)
    # Per active normal: base sums and per (fault, cell) decrements of the two affine parts.
    abs_base: list[float] = []
    lin_base: list[float] = []
    g_part: list[float] = []
    d_abs: list[np.ndarray] = []
    d_lin: list[np.ndarray] = []

    def add_normal(xi: np.ndarray) -> np.ndarray:
        p = (xi @ B1).reshape(n, nr)  # (n cells, nr)
        abs_base.append(F2 * np.abs(p).sum())
        lin_base.append(F2 * p.sum())
        g_part.append(xi[0] * W)
        da = F2 * deficit @ np.abs(p).T  # (nf, n)
        dl = F2 * deficit @ p.T
        d_abs.append(da)
        d_lin.append(dl)
        fi = np.arange(nf)[None, :]
        a = abs_base[-1] - da[fi, cand].sum(axis=1)
        lin = lin_base[-1] - dl[fi, cand].sum(axis=1) - g_part[-1]
        return a - np.abs(lin)

    k = unit_type.yaw_torque_coeff
    ub = np.full(len(cand), np.inf)
    for s in (1.0, -1.0):
        ub = np.minimum(ub, add_normal(np.array([-s * k, 0, 0, 1.0]) / np.hypot(k, 1.0)))
    exact: dict[int, float] = {}
    rounds = 0
    while True:
        top = float(ub.max())
        # first placement whose bound is within the tie tolerance of the best bound
        i = int(np.flatnonzero(ub >= top - _TIE)[0])
        if i not in exact:
            rounds += 1
            val, xi = _h_min(carr, eta_of(cand[i]), unit_type)
            exact[i] = val
            ub = np.minimum(ub, add_normal(xi))
            ub[i] = min(ub[i], val)
        if exact[i] >= top - _TIE:
            break
    best_val = exact[i]
    sigma = list(range(nf))  # slot f of a placement goes to faulty unit sigma[f]
    if prefer is not None:
        pref = np.array(prefer, dtype=int).reshape(nf, 2)
        # identical fault patterns are interchangeable: measure the best matching of them
        perms = [q for q in permutations(range(nf))
                 if all(np.array_equal(pat[f], pat[q[f]]) for f in range(nf))]
        per = np.stack([np.abs(carr[cand] - pref[list(q)][None]).sum(axis=(1, 2))
                        for q in perms])
        dist = per.min(axis=0)
        for j in sorted(np.flatnonzero(ub >= best_val - _TIE), key=lambda q: (dist[q], q)):
            if ub[j] < best_val - _TIE:
                continue
            if j not in exact:
                rounds += 1
                val, xi = _h_min(carr, eta_of(cand[j]), unit_type)
                exact[j] = val
                ub = np.minimum(ub, add_normal(xi))
            if exact[j] >= best_val - _TIE:
                i = j
                break
        best_val = exact[i]
        sigma = list(perms[int(per[:, i].argmin())])
    cm = best_val if best_val > _TIE else projection_margin(
        allocation_matrix(carr, eta_of(cand[i]), unit_type),
        np.array([W, 0, 0, 0.0]), unit_type.max_rotor_thrust)
    fault_cells: list[Cell] = [cells[0]] * nf
    for f in range(nf):
        fault_cells[sigma[f]] = cells[cand[i][f]]
    return Placement(tuple(cells), tuple(fault_cells), float(cm), rounds, len(cand))


def _h_min(cells: np.ndarray, eta: np.ndarray, unit_type: UnitType) -> tuple[float, np.ndarray]:
    """Upper bound used by the search: the facet minimum (the CM when positive)."""
    val, xi = margin_and_normal(cells, eta, unit_type)
    return val, xi


def _normalise(shape: Sequence[Cell]) -> tuple[Cell, ...]:
    mi = min(c[0] for c in shape)
    mj = min(c[1] for c in shape)
    return tuple(sorted((c[0] - mi, c[1] - mj) for c in shape))


def fixed_polyominoes(n: int) -> list[tuple[Cell, ...]]:
    """Every fixed polyomino of n cells (translation-normalised, sorted), by Redelmeier's method.

    1, 2, 6, 19, 63, 216, 760, 2725 shapes for n = 1..8.
    """
    if n < 1:
        return []
    out: list[tuple[Cell, ...]] = []

    def inside(c: Cell) -> bool:
        return c[1] > 0 or (c[1] == 0 and c[0] >= 0)

    def grow(poly: list[Cell], untried: list[Cell], seen: set[Cell]) -> None:
        while untried:
            c = untried.pop()
            poly.append(c)
            if len(poly) == n:
                out.append(_normalise(poly))
            else:
                new = [nb for nb in neighbours(c) if inside(nb) and nb not in seen]
                grow(poly, untried + new, seen | set(new))
            poly.pop()

    grow([], [(0, 0)], {(0, 0)})
    return sorted(out)


def _canonical(shape: Sequence[Cell]) -> tuple[Cell, ...]:
    return min(_normalise([transform_cell(c, r, m) for c in shape]) for _, r, m in GRID_SYMMETRIES)


def free_shape(
    n_units: int, fault_efficiency: np.ndarray, unit_type: UnitType,
    start_shape: Sequence[Cell] | None = None, *, max_rounds: int = 30,
) -> tuple[Placement, bool]:
    """Best shape of n cells and placement of the faulty units; returns (placement, exact).

    For n up to :data:`FREE_EXACT_MAX_UNITS` every fixed polyomino is considered, in order of
    decreasing healthy CM (an upper bound of the faulty CM, since faults only shrink Omega),
    stopping once no remaining shape's bound beats the best found: exact. Ties go to the shape
    with the higher healthy CM, then to ``start_shape``, then to the smaller bounding box, then
    to the lexicographically first. Beyond, a heuristic:
    start from the given shape and from compact shapes (the n cells nearest to a few centre
    points), then hill-climb by moving one boundary cell to another free neighbouring cell
    while the CM improves (at most ``max_rounds`` moves), pruning moves whose healthy CM does
    not beat the current best. Not guaranteed optimal.
    """
    pat = np.asarray(fault_efficiency, dtype=float).reshape(-1, unit_type.n_rotors)
    healthy_cache: dict[tuple[Cell, ...], float] = {}

    def healthy(shape: Sequence[Cell]) -> float:
        key = _canonical(shape)
        if key not in healthy_cache:
            arr = np.array(key, dtype=int)
            healthy_cache[key] = controllability_margin(
                arr, np.ones((len(arr), unit_type.n_rotors)), unit_type)
        return healthy_cache[key]

    if n_units <= FREE_EXACT_MAX_UNITS:
        shapes = fixed_polyominoes(n_units)
        bounds = [healthy(s) for s in shapes]
        start = _normalise(start_shape) if start_shape is not None else None

        def pref(q: int) -> tuple:
            s = shapes[q]
            w = 1 + max(c[0] for c in s) + 1 + max(c[1] for c in s)
            return (-round(bounds[q], 9), s != start, w, s)

        order = sorted(range(len(shapes)), key=pref)
        best: Placement | None = None
        for q in order:
            if best is not None and bounds[q] <= best.cm + _TIE:
                break
            p = best_placement(shapes[q], pat, unit_type)
            if best is None or p.cm > best.cm + _TIE:
                best = p
        assert best is not None
        return best, True

    starts: list[tuple[Cell, ...]] = []
    if start_shape is not None:
        starts.append(_normalise(start_shape))
    side = int(np.ceil(np.sqrt(n_units))) + 2
    for cx, cy in ((0.0, 0.0), (0.5, 0.0), (0.5, 0.5)):
        pts = [(i, j) for i in range(-side, side + 1) for j in range(-side, side + 1)]
        pts.sort(key=lambda c: ((c[0] - cx) ** 2 + (c[1] - cy) ** 2, c))
        starts.append(_normalise(pts[:n_units]))
    best = max((best_placement(s, pat, unit_type) for s in dict.fromkeys(starts)),
               key=lambda p: (p.cm, [-v for c in p.shape for v in c]))
    for _ in range(max_rounds):
        shape = set(best.shape)
        improved: Placement | None = None
        moves: list[tuple[Cell, ...]] = []
        for c in sorted(shape):
            rest = shape - {c}
            if not is_connected(rest):
                continue
            for nb in sorted({nb for r in rest for nb in neighbours(r)} - shape):
                moves.append(_normalise(rest | {nb}))
        for m in sorted(set(moves)):
            if healthy(m) <= best.cm + _TIE:
                continue
            p = best_placement(m, pat, unit_type)
            if p.cm > (improved.cm if improved else best.cm) + _TIE:
                improved = p
        if improved is None:
            break
        best = improved
    return best, False


def _best_offset(shape: Sequence[Cell], current: Sequence[Cell]) -> tuple[int, int]:
    """Translation of a normalised shape that overlaps the current cells most."""
    cur = {tuple(c) for c in current}
    ci = np.mean([c[0] for c in current])
    cj = np.mean([c[1] for c in current])
    si = np.mean([c[0] for c in shape])
    sj = np.mean([c[1] for c in shape])
    best_key, best_off = None, (0, 0)
    for c in cur:
        for s in shape:
            off = (c[0] - s[0], c[1] - s[1])
            overlap = sum((s2[0] + off[0], s2[1] + off[1]) in cur for s2 in shape)
            dist = abs(si + off[0] - ci) + abs(sj + off[1] - cj)
            key = (-overlap, dist, off)
            if best_key is None or key < best_key:
                best_key, best_off = key, off
    return best_off


def optimal_target(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, faulty: Sequence[bool],
    unit_type: UnitType, spec: str | Sequence[Cell] = "same_shape",
) -> Target:
    """The optimal target configuration of a MARS (paper III-A).

    Parameters
    ----------
    cells : array_like, shape (n, 2)
        Current cells of the units (the assembly may be split into pieces).
    efficiency : array_like, shape (n, n_rotors)
        Effective rotor efficiencies.
    faulty : sequence of bool, length n
    unit_type : UnitType
    spec : "same_shape", "free" or a sequence of n cells
        The target specification (module docstring).

    Returns
    -------
    Target
        Faulty units on their optimal cells; normal units on the remaining cells, assigned
        by minimum total grid (Manhattan) distance with scipy's linear_sum_assignment.

    Raises
    ------
    InfeasibleError
        When the given shape has the wrong number of cells or is not 4-connected.
    """
    cur = [tuple(int(v) for v in c) for c in np.asarray(cells, dtype=int).reshape(-1, 2)]
    n = len(cur)
    eff = np.asarray(efficiency, dtype=float).reshape(n, unit_type.n_rotors)
    fidx = [k for k in range(n) if faulty[k]]
    pat = eff[fidx]
    if isinstance(spec, str) and spec == "free":
        placement, exact = free_shape(n, pat, unit_type, start_shape=cur)
        off = _best_offset(placement.shape, cur)
        shape = [(c[0] + off[0], c[1] + off[1]) for c in placement.shape]
        fcells = [(c[0] + off[0], c[1] + off[1]) for c in placement.fault_cells]
        method = "exhaustive" if exact else "heuristic"
        cm = placement.cm
    else:
        if isinstance(spec, str):
            if spec != "same_shape":
                raise InfeasibleError(f"unknown target specification {spec!r}")
            shape = cur
        else:
            shape = [tuple(int(v) for v in c) for c in spec]
        if len(set(shape)) != n:
            raise InfeasibleError(
                f"the target shape needs {n} distinct cells, got {len(set(shape))}")
        if not is_connected(shape):
            raise InfeasibleError("the target shape is not one 4-connected assembly")
        placement = best_placement(shape, pat, unit_type, prefer=[cur[k] for k in fidx])
        fcells, exact, method, cm = list(placement.fault_cells), True, "active-set", placement.cm
    out: list[Cell | None] = [None] * n
    for k, c in zip(fidx, fcells):
        out[k] = c
    free_cells = sorted(set(shape) - set(fcells))
    normals = [k for k in range(n) if not faulty[k]]
    if normals:
        cost = np.array([[abs(cur[k][0] - c[0]) + abs(cur[k][1] - c[1]) for c in free_cells]
                         for k in normals], dtype=float)
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols):
            out[normals[r]] = free_cells[c]
    return Target(tuple(out), float(cm), exact, method)  # type: ignore[arg-type]


def target_for_swarm(swarm: Swarm) -> Target:
    """:func:`optimal_target` of a loaded swarm file, with its ``target`` specification."""
    return optimal_target(swarm.cells(), swarm.efficiencies(), list(swarm.faulty_mask()),
                          swarm.unit_type, swarm.target)
