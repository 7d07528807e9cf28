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

The placement on a given shape is :func:`transformars.placement_search.best_placement`: an
anytime cutting-plane search that returns the best placement found with a proven upper bound
and stops at a time limit, a memory bound or a round budget (:class:`SearchLimits`). Ties are
broken deterministically (see there).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from transformars.cm import controllability_margin
from transformars.errors import InfeasibleError
from transformars.grid import GRID_SYMMETRIES, Cell, is_connected, neighbours, transform_cell
from transformars.model import Swarm, UnitType
from transformars.placement_search import Placement, SearchLimits, best_placement, yaw_bound

__all__ = [
    "Target",
    "Placement",
    "SearchLimits",
    "FREE_EXACT_MAX_UNITS",
    "best_placement",
    "fixed_polyominoes",
    "free_shape",
    "optimal_target",
    "target_candidates",
    "target_candidates_for_swarm",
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
        ``"exhaustive"`` (free shapes: every polyomino bounded and the best proved),
        ``"active-set"`` (the given shape, placements enumerated), ``"milp"`` (the given
        shape, too many placements to enumerate: :mod:`transformars.placement_search`), or
        ``"heuristic"`` (free shapes beyond :data:`FREE_EXACT_MAX_UNITS`).
    bound : float
        Proven upper bound on the CM of every target the specification allows (``>= cm``).
    status : str
        Why the search stopped: ``"optimal"``, ``"time-limit"``, ``"memory-limit"``,
        ``"round-limit"``, or ``"heuristic"`` (free shapes beyond the exhaustive size; the
        bound is then the shape-independent yaw bound).
    """

    cells: tuple[Cell, ...]
    cm: float
    exact: bool
    method: str
    bound: float
    status: str

    @property
    def gap(self) -> float:
        """``bound - cm``, >= 0; 0 when proven optimal."""
        return max(0.0, self.bound - self.cm)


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
    limits: SearchLimits | None = None,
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
    not beat the current best. Not guaranteed optimal. ``limits`` is the budget of the whole
    search (each placement search gets what remains; the hill-climb stops when time is up).
    """
    limits = SearchLimits() if limits is None else limits
    t0 = time.monotonic()

    def left() -> SearchLimits:
        if limits.time_limit_s is None:
            return limits
        return replace(limits, time_limit_s=max(0.0, limits.time_limit_s
                                                - (time.monotonic() - t0)))

    def out_of_time() -> bool:
        lim = left().time_limit_s
        return lim is not None and lim <= 0.0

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
        exact = True
        for q in order:
            if best is not None and bounds[q] <= best.cm + _TIE:
                break
            p = best_placement(shapes[q], pat, unit_type, limits=left())
            exact = exact and p.exact
            if best is None or p.cm > best.cm + _TIE:
                best = p
            if out_of_time():
                exact = False
                break
        if best is None:
            raise InfeasibleError(f"no polyomino of {n_units} cells")
        return best, exact

    starts: list[tuple[Cell, ...]] = []
    if start_shape is not None:
        starts.append(_normalise(start_shape))
    side = int(np.ceil(np.sqrt(n_units))) + 2
    for cx, cy in ((0.0, 0.0), (0.5, 0.0), (0.5, 0.5)):
        pts = [(i, j) for i in range(-side, side + 1) for j in range(-side, side + 1)]
        pts.sort(key=lambda c: ((c[0] - cx) ** 2 + (c[1] - cy) ** 2, c))
        starts.append(_normalise(pts[:n_units]))
    best = max((best_placement(s, pat, unit_type, limits=left())
                for s in dict.fromkeys(starts)),
               key=lambda p: (p.cm, [-v for c in p.shape for v in c]))
    for _ in range(max_rounds):
        if out_of_time():
            break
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
            if out_of_time():
                break
            p = best_placement(m, pat, unit_type, limits=left())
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
    unit_type: UnitType, spec: str | Sequence[Cell] = "same_shape", *,
    limits: SearchLimits | None = None,
) -> Target:
    """The optimal target configuration of a MARS (paper III-A), with a proven bound.

    See :func:`target_candidates` (this is its first target) for the parameters.
    """
    return target_candidates(cells, efficiency, faulty, unit_type, spec, limits=limits)[0][0]


def target_candidates(
    cells: np.ndarray | Sequence[Cell], efficiency: np.ndarray, faulty: Sequence[bool],
    unit_type: UnitType, spec: str | Sequence[Cell] = "same_shape", *,
    limits: SearchLimits | None = None, max_ties: int = 0,
) -> tuple[list[Target], bool]:
    """The optimal target and up to ``max_ties`` others of equal CM (within 1e-9).

    Returns (targets, complete): the first is :func:`optimal_target`'s, the others in
    order of total grid distance of the faulty units from their current cells; complete is
    True when every tied placement is listed (given shapes searched by enumeration only).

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
    limits : SearchLimits, optional
        Time, memory and round budget of the search (default: 5 s, 2 GiB, no round limit);
        when it runs out, the best placement found is returned with its bound and status.
    max_ties : int
        Most tied targets to list besides the first.

    Returns
    -------
    (list of Target, bool)
        Each: faulty units on their best cells found (optimal when ``status == "optimal"``);
        normal units on the remaining cells, assigned by minimum total grid (Manhattan)
        distance with scipy's linear_sum_assignment.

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
        placement, exact = free_shape(n, pat, unit_type, start_shape=cur, limits=limits)
        off = _best_offset(placement.shape, cur)
        shape = [(c[0] + off[0], c[1] + off[1]) for c in placement.shape]
        fcells = [(c[0] + off[0], c[1] + off[1]) for c in placement.fault_cells]
        method = "exhaustive" if exact else "heuristic"
        cm = placement.cm
        if exact:
            bound, status = cm, "optimal"
        else:
            bound, status = max(cm, yaw_bound(eff, unit_type)), (
                "heuristic" if n > FREE_EXACT_MAX_UNITS else "time-limit")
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
        placement = best_placement(shape, pat, unit_type, prefer=[cur[k] for k in fidx],
                                   limits=limits, max_ties=max_ties)
        fcells, exact, cm = list(placement.fault_cells), placement.exact, placement.cm
        method = "active-set" if placement.method == "enumeration" else "milp"
        bound, status = placement.bound, placement.status
    placements = [fcells] + ([list(t) for t in placement.ties] if not (
        isinstance(spec, str) and spec == "free") else [])
    complete = bool(placement.ties_complete) and not (isinstance(spec, str) and spec == "free")
    targets = [Target(_assign(cur, shape, fidx, fc, faulty), float(cm), exact, method,
                      float(bound), status) for fc in placements]
    return targets, complete


def _assign(cur: list[Cell], shape: Sequence[Cell], fidx: list[int], fcells: Sequence[Cell],
            faulty: Sequence[bool]) -> tuple[Cell, ...]:
    """Target cells: faulty units on ``fcells``, normal units on the rest by (6)-like
    minimum total grid distance (scipy's linear_sum_assignment)."""
    n = len(cur)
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
    return tuple(out)  # type: ignore[arg-type]


def target_candidates_for_swarm(swarm: Swarm, *, limits: SearchLimits | None = None,
                                max_ties: int = 0) -> tuple[list[Target], bool]:
    """:func:`target_candidates` of a loaded swarm file, with its ``target`` specification."""
    return target_candidates(swarm.cells(), swarm.efficiencies(), list(swarm.faulty_mask()),
                             swarm.unit_type, swarm.target, limits=limits, max_ties=max_ties)


def target_for_swarm(swarm: Swarm, *, limits: SearchLimits | None = None) -> Target:
    """:func:`optimal_target` of a loaded swarm file, with its ``target`` specification."""
    return optimal_target(swarm.cells(), swarm.efficiencies(), list(swarm.faulty_mask()),
                          swarm.unit_type, swarm.target, limits=limits)
