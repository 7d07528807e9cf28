"""Where the faulty units go on a given shape: an anytime search with a proven upper bound.

The target configuration (paper III-A) puts the faulty units on the cells of a shape that
maximise the CM of the whole assembly. Every candidate normal ``xi`` gives an upper bound
``h(xi)`` on the CM (:mod:`transformars.cm`), and with the shape fixed ``h`` is affine in
the rotor efficiencies inside its two absolute values: for a placement ``x`` (``x[g, c] = 1``
when a faulty unit of fault pattern ``g`` sits on cell ``c``)

    h_xi(x) = A - sum a[g, c] x[g, c] - |L - sum l[g, c] x[g, c]|,

so ``min over an active set of normals of h_xi`` is a cheap upper bound of every placement at
once. The search is a cutting-plane method on that bound: find the placement whose bound is
highest, evaluate it exactly (:func:`transformars.cm.margin_and_normal`), and either stop
(its exact CM reaches the highest bound: no placement can beat it) or add the normal that
bound it to the active set. Two ways to find the highest bound:

``enumeration``
    every placement held in one array (used while there are at most
    :data:`ENUMERATE_MAX_PLACEMENTS` of them and they fit a quarter of the memory bound):
    exact to 1e-9, ties broken as documented in :func:`best_placement`;
``milp``
    the mixed-integer linear program ``max t`` s.t. ``t <= A - L - sum (a - l) x`` and
    ``t <= A + L - sum (a + l) x`` for every active normal, each pattern's count placed, at
    most one faulty unit per cell, solved by HiGHS (:func:`scipy.optimize.milp`, relative
    gap 0). Memory stays at a few megabytes whatever the number of placements (a 10x10 with
    nine dead units has C(100, 9) = 1.9e12 of them). Its optimality is to HiGHS's feasibility
    tolerance: a gap below :data:`MILP_OPTIMALITY_RTOL` times the CM counts as proven.

Both are anytime: the search stops at its time limit (checked before each exact evaluation,
which is not interrupted: the last one may overrun by its own duration, about 2 s at 10x10 on
a loaded 2-core machine), at its memory bound (the process's resident memory, read after each
round), or after ``max_rounds`` exact evaluations (a budget that does not depend on the
machine's speed). It then returns the best placement evaluated, the proven upper bound (the
highest bound of any placement under the active normals, never below the CM of the returned
placement) and ``status`` saying why it stopped. A search stopped by time depends on the
machine's speed; one that reports ``"optimal"`` does not.

The two yaw normals ``(-s k_u, 0, 0, 1)`` give the first bound: it depends only on the rotor
efficiencies and the number of units, not on the shape or the placement
(:func:`yaw_bound`), which is why large assemblies, whose CM is yaw-limited, are settled in
one or two rounds.
"""

from __future__ import annotations

import math
import os
import resource
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations, permutations

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, linear_sum_assignment, milp

from transformars.cm import allocation_matrix, margin_and_normal, projection_margin
from transformars.errors import InfeasibleError
from transformars.grid import Cell
from transformars.model import UnitType

__all__ = [
    "DEFAULT_MEMORY_LIMIT_BYTES",
    "DEFAULT_TIME_LIMIT_S",
    "ENUMERATE_MAX_PLACEMENTS",
    "MILP_OPTIMALITY_RTOL",
    "OFFLINE_TIME_LIMIT_S",
    "Placement",
    "SearchLimits",
    "best_placement",
    "placement_count",
    "resident_memory_bytes",
    "yaw_bound",
]

DEFAULT_TIME_LIMIT_S = 5.0
"""Time limit of a library call without limits, s: keeps an in-flight re-plan fast."""

OFFLINE_TIME_LIMIT_S = 30.0
"""Default of the CLI's ``--time-limit`` (``target``, ``plan``), s: an offline plan of a
10x10 assembly stays under a minute."""

DEFAULT_MEMORY_LIMIT_BYTES = 2 * 1024**3
"""Default memory bound, bytes (2 GiB): the search stops when the process holds more."""

ENUMERATE_MAX_PLACEMENTS = 200_000
"""Largest number of placements searched by explicit enumeration (above: the MILP)."""

MILP_OPTIMALITY_RTOL = 1e-6
"""Relative gap the MILP path counts as proven optimal (HiGHS's feasibility tolerance)."""

TIE_NODE_LIMIT = 1000
"""Branch-and-bound nodes each program of the nearest-tie search may take (HiGHS
``node_limit``)."""

_TIE = 1e-9

_TIE_EVALUATIONS = 64
"""Most exact evaluations spent listing tied placements beyond the first."""


@dataclass(frozen=True)
class SearchLimits:
    """Budget of one target search.

    Attributes
    ----------
    time_limit_s : float or None
        Wall-clock budget, s (None: none). Checked before each exact CM evaluation.
    memory_limit_bytes : int or None
        Bound on the process's resident memory, bytes (None: none), checked after each round;
        it also keeps the enumeration to a quarter of it.
    max_rounds : int or None
        Most exact CM evaluations (None: no limit; at least one is always made): a budget
        independent of the machine's speed.
    """

    time_limit_s: float | None = DEFAULT_TIME_LIMIT_S
    memory_limit_bytes: int | None = DEFAULT_MEMORY_LIMIT_BYTES
    max_rounds: int | None = None


@dataclass(frozen=True)
class Placement:
    """Best cells found for the faulty units on one shape.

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
        Placements in the search space.
    bound : float
        Proven upper bound on the CM of every placement on the shape (``>= cm``; equal to
        ``cm`` when ``status == "optimal"``).
    status : str
        ``"optimal"``, ``"time-limit"``, ``"memory-limit"`` or ``"round-limit"``.
    method : str
        ``"enumeration"`` or ``"milp"`` (module docstring).
    elapsed_s : float
        Wall-clock time of the search, s.
    ties : tuple of tuple of (int, int)
        Other placements whose CM equals ``cm`` within 1e-9 (``fault_cells`` each), nearest
        to the current cells first; at most ``max_ties`` (:func:`best_placement`).
    ties_complete : bool
        True when ``ties`` lists every tied placement.
    """

    shape: tuple[Cell, ...]
    fault_cells: tuple[Cell, ...]
    cm: float
    rounds: int
    candidates: int
    bound: float
    status: str
    method: str
    elapsed_s: float = field(compare=False)
    ties: tuple[tuple[Cell, ...], ...] = ()
    ties_complete: bool = False

    @property
    def gap(self) -> float:
        """``bound - cm`` (>= 0; 0 when proven optimal)."""
        return max(0.0, self.bound - self.cm)

    @property
    def exact(self) -> bool:
        """True when the search proved optimality."""
        return self.status == "optimal"


def resident_memory_bytes() -> int:
    """Resident memory of this process now, bytes (Linux ``/proc``; elsewhere the peak)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def _groups(patterns: np.ndarray) -> list[list[int]]:
    """Indices of the faulty units grouped by identical efficiency pattern, in input order."""
    groups: list[list[int]] = []
    for f in range(len(patterns)):
        for g in groups:
            if np.array_equal(patterns[g[0]], patterns[f]):
                g.append(f)
                break
        else:
            groups.append([f])
    return groups


def placement_count(n_cells: int, fault_efficiency: np.ndarray) -> int:
    """Distinct placements of the faulty units on n cells (identical patterns interchangeable)."""
    pat = np.asarray(fault_efficiency, dtype=float)
    nf = len(pat)
    if nf > n_cells:
        return 0
    total = math.perm(n_cells, nf)
    for g in _groups(pat.reshape(nf, -1)):
        total //= math.factorial(len(g))
    return total


def yaw_bound(efficiency: np.ndarray, unit_type: UnitType) -> float:
    """h of the two yaw normals: an upper bound on the CM of any shape with these units.

    ``xi = (-s k_u, 0, 0, 1) / |.|`` is orthogonal to the columns of spin ``s`` and meets the
    others in ``-2 s k_u eta``, whatever their positions, so the bound depends only on the
    efficiencies (all units, shape (n, n_rotors)) and their number.
    """
    eta = np.asarray(efficiency, dtype=float).reshape(-1, unit_type.n_rotors)
    n = len(eta)
    spins = np.asarray(unit_type.rotor_spins, dtype=float)
    k = unit_type.yaw_torque_coeff
    f2 = 0.5 * unit_type.max_rotor_thrust
    norm = math.hypot(k, 1.0)
    out = math.inf
    for s in (1.0, -1.0):
        other = float(eta[:, spins == -s].sum())
        proj = -2.0 * s * k * other / norm  # sum of xi . b over the other spin's rotors
        val = f2 * abs(proj) - abs(f2 * proj + s * k * n * unit_type.weight / norm)
        out = min(out, val)
    return out


def _placements(n_cells: int, patterns: np.ndarray) -> np.ndarray:
    """All injective maps of the faulty units to cell indices, lexicographic, shape (M, nf).

    Faulty units with identical efficiency patterns are interchangeable: only increasing
    index tuples are kept among them.
    """
    nf = len(patterns)
    if nf == 0:
        return np.zeros((1, 0), dtype=np.int64)
    groups = _groups(patterns)
    if len(groups) == 1:
        arr = np.array(list(combinations(range(n_cells), nf)), dtype=np.int64)
        return arr.reshape(-1, nf)
    arr = np.array(list(permutations(range(n_cells), nf)), dtype=np.int64).reshape(-1, nf)
    keep = np.ones(len(arr), dtype=bool)
    for g in groups:
        for a, b in zip(g, g[1:]):
            keep &= arr[:, a] < arr[:, b]
    return arr[keep]


class _Budget:
    """Time, memory and round budget of one search (a small stateful helper)."""

    def __init__(self, limits: SearchLimits) -> None:
        self.limits = limits
        self.t0 = time.monotonic()
        self.rounds = 0
        self.last_eval_s = 0.0
        self.status = "optimal"

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def remaining(self) -> float | None:
        if self.limits.time_limit_s is None:
            return None
        return self.limits.time_limit_s - self.elapsed()

    def may_evaluate(self, *, rounds: bool = True) -> bool:
        """False (and the reason kept) when the next exact evaluation breaks the budget.

        ``rounds=False`` checks time and memory only (before a bound computation).
        """
        lim = self.limits
        if self.rounds == 0:  # a search always evaluates one placement
            return True
        if rounds and lim.max_rounds is not None and self.rounds >= lim.max_rounds:
            self.status = "round-limit"
            return False
        rem = self.remaining()
        if rem is not None and rem < self.last_eval_s:
            self.status = "time-limit"
            return False
        if (lim.memory_limit_bytes is not None
                and resident_memory_bytes() > lim.memory_limit_bytes):
            self.status = "memory-limit"
            return False
        return True

    def evaluate(self, cells: np.ndarray, eta: np.ndarray,
                 unit_type: UnitType) -> tuple[float, np.ndarray]:
        t = time.monotonic()
        val, xi = margin_and_normal(cells, eta, unit_type)
        self.last_eval_s = time.monotonic() - t
        self.rounds += 1
        return float(val), xi


def best_placement(
    shape: Sequence[Cell], fault_efficiency: np.ndarray, unit_type: UnitType,
    prefer: Sequence[Cell] | None = None, *, limits: SearchLimits | None = None,
    method: str = "auto", max_ties: int = 0,
) -> Placement:
    """Cells of the faulty units on ``shape`` that maximise the CM, with a proven bound.

    Among placements within the tie tolerance of the best CM (1e-9; the MILP's tolerance on
    its path), the one with the smallest total grid distance from ``prefer`` (the faulty
    units' current cells, when given) wins, then (enumeration) the first in lexicographic
    order of the cell indices: an assembly whose faulty units already sit on optimal cells
    keeps them there. The tie-break runs only once optimality is proven.

    Parameters
    ----------
    shape : sequence of (int, int)
        The target shape's cells (n of them, distinct).
    fault_efficiency : array_like, shape (nf, n_rotors)
        Effective rotor efficiencies of the faulty units (all other units healthy).
    unit_type : UnitType
    prefer : sequence of (int, int), optional
        Current cells of the faulty units, in the same order.
    limits : SearchLimits, optional
        Time, memory and round budget (default :class:`SearchLimits`: 5 s, 2 GiB).
    method : "auto", "enumeration" or "milp"
        ``auto`` enumerates up to :data:`ENUMERATE_MAX_PLACEMENTS` placements (and a quarter
        of the memory bound), else the MILP.
    max_ties : int
        List up to this many other tied placements in ``Placement.ties`` (enumeration with
        ``prefer`` only; the MILP path lists none and says the list is incomplete).

    Returns
    -------
    Placement
    """
    limits = SearchLimits() if limits is None else limits
    cells = sorted(tuple(int(v) for v in c) for c in shape)
    n, nr = len(cells), unit_type.n_rotors
    pat = np.asarray(fault_efficiency, dtype=float).reshape(-1, nr)
    nf = len(pat)
    if nf > n:
        raise InfeasibleError(f"{nf} faulty units do not fit in a shape of {n} cells")
    budget = _Budget(limits)
    carr = np.array(cells, dtype=int)
    if nf == 0:
        cm = float(margin_and_normal(carr, np.ones((n, nr)), unit_type)[0])
        return Placement(tuple(cells), (), cm, 1, 1, cm, "optimal", "enumeration",
                         budget.elapsed())
    count = placement_count(n, pat)
    if method == "auto":
        need = count * (nf + 4) * 8 * 3  # candidates, bounds and a temporary per normal
        fits = limits.memory_limit_bytes is None or need < limits.memory_limit_bytes // 4
        method = "enumeration" if count <= ENUMERATE_MAX_PLACEMENTS and fits else "milp"
    if method not in ("enumeration", "milp"):
        raise ValueError(f"unknown placement search method {method!r}")
    geo = _Geometry(carr, pat, unit_type)
    if method == "enumeration":
        return _enumerate(geo, cells, prefer, budget, count, max_ties)
    return _milp_search(geo, cells, prefer, budget, count)


class _Geometry:
    """The shape's healthy allocation and, per normal, the affine parts of its bound."""

    def __init__(self, cells: np.ndarray, patterns: np.ndarray, unit_type: UnitType) -> None:
        n, nr = len(cells), unit_type.n_rotors
        self.cells, self.patterns, self.unit_type = cells, patterns, unit_type
        self.n, self.nf = n, len(patterns)
        self.f2 = 0.5 * unit_type.max_rotor_thrust
        self.weight = n * unit_type.weight
        self.B1 = allocation_matrix(cells, np.ones((n, nr)), unit_type)
        self.deficit = 1.0 - patterns  # (nf, nr)
        k = unit_type.yaw_torque_coeff
        self.yaw_normals = [np.array([-s * k, 0, 0, 1.0]) / np.hypot(k, 1.0) for s in (1, -1)]

    def parts(self, xi: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
        """``A``, ``L`` and per (faulty unit, cell) ``a``, ``l`` of ``h_xi`` (module doc)."""
        p = (xi @ self.B1).reshape(self.n, -1)
        big_a = self.f2 * float(np.abs(p).sum())
        big_l = self.f2 * float(p.sum()) - float(xi[0]) * self.weight
        a = self.f2 * self.deficit @ np.abs(p).T  # (nf, n)
        lin = self.f2 * self.deficit @ p.T
        return big_a, big_l, a, lin

    def eta(self, fault_idx: Sequence[int]) -> np.ndarray:
        """Efficiencies of all cells with faulty unit f on cell index fault_idx[f]."""
        eta = np.ones((self.n, self.unit_type.n_rotors))
        eta[list(fault_idx)] = self.patterns
        return eta

    def exact_cm(self, fault_idx: Sequence[int], val: float) -> float:
        """The CM from an evaluation (``margin_and_normal`` already projects when <= 0)."""
        if val > _TIE:
            return val
        return projection_margin(allocation_matrix(self.cells, self.eta(fault_idx),
                                                   self.unit_type),
                                 np.array([self.weight, 0, 0, 0.0]),
                                 self.unit_type.max_rotor_thrust)


def _enumerate(geo: _Geometry, cells: list[Cell], prefer: Sequence[Cell] | None,
               budget: _Budget, count: int, max_ties: int = 0) -> Placement:
    """The active-set search over every placement held in one array."""
    nf = geo.nf
    cand = _placements(geo.n, geo.patterns)
    fi = np.arange(nf)[None, :]

    def bound_of(xi: np.ndarray) -> np.ndarray:
        big_a, big_l, a, lin = geo.parts(xi)
        return big_a - a[fi, cand].sum(axis=1) - np.abs(big_l - lin[fi, cand].sum(axis=1))

    ub = np.full(len(cand), np.inf)
    for xi in geo.yaw_normals:
        ub = np.minimum(ub, bound_of(xi))
    exact: dict[int, float] = {}
    i = 0
    while True:
        top = float(ub.max())
        # first placement whose bound is within the tie tolerance of the best bound
        i = int(np.flatnonzero(ub >= top - _TIE)[0])
        if i not in exact:
            if not budget.may_evaluate():
                break
            val, xi = budget.evaluate(geo.cells, geo.eta(cand[i]), geo.unit_type)
            exact[i] = val
            ub = np.minimum(ub, bound_of(xi))
            ub[i] = min(ub[i], val)
        if exact[i] >= top - _TIE:
            break
    if budget.status != "optimal":
        i = max(exact, key=lambda q: (exact[q], -q))
        bound = max(float(ub.max()), exact[i])
        return _result(geo, cells, cand[i], list(range(nf)), exact[i], bound, budget,
                       "enumeration", count)
    best_val = exact[i]
    sigma = list(range(nf))  # slot f of a placement goes to faulty unit sigma[f]
    if prefer is not None:
        pref = np.array(prefer, dtype=int).reshape(nf, 2)
        carr = geo.cells
        pat = geo.patterns
        # identical fault patterns are interchangeable: measure the best matching of them
        perms = [q for q in permutations(range(nf))
                 if all(np.array_equal(pat[f], pat[q[f]]) for f in range(nf))]
        per = np.stack([np.abs(carr[cand] - pref[list(q)][None]).sum(axis=(1, 2))
                        for q in perms])
        dist = per.min(axis=0)
        tied: list[int] = []
        complete = True
        spent = 0
        for j in sorted(np.flatnonzero(ub >= best_val - _TIE), key=lambda q: (dist[q], q)):
            if ub[j] < best_val - _TIE:
                continue
            if j not in exact:
                if tied and spent >= _TIE_EVALUATIONS:
                    complete = False
                    break
                val, xi = budget.evaluate(geo.cells, geo.eta(cand[j]), geo.unit_type)
                spent += 1
                exact[j] = val
                ub = np.minimum(ub, bound_of(xi))
            if exact[j] >= best_val - _TIE:
                tied.append(j)
                if len(tied) > max_ties:
                    complete = max_ties == 0 and complete
                    break
        i = tied[0]
        best_val = exact[i]
        sigma = list(perms[int(per[:, i].argmin())])
        others = []
        for j in tied[1:max_ties + 1]:
            sj = list(perms[int(per[:, j].argmin())])
            fc: list[Cell] = [cells[0]] * nf
            for f in range(nf):
                fc[sj[f]] = cells[int(cand[j][f])]
            others.append(tuple(fc))
        res = _result(geo, cells, cand[i], sigma, best_val, best_val, budget, "enumeration",
                      count)
        return replace(res, ties=tuple(others),
                       ties_complete=complete and len(tied) <= max_ties)
    return _result(geo, cells, cand[i], sigma, best_val, best_val, budget, "enumeration",
                   count)


def _result(geo: _Geometry, cells: list[Cell], row: Sequence[int], sigma: list[int],
            val: float, bound: float, budget: _Budget, method: str, count: int) -> Placement:
    cm = geo.exact_cm(row, val)
    fault_cells: list[Cell] = [cells[0]] * geo.nf
    for f in range(geo.nf):
        fault_cells[sigma[f]] = cells[int(row[f])]
    status = budget.status
    bound = max(float(bound), float(cm)) if status != "optimal" else float(cm)
    return Placement(tuple(cells), tuple(fault_cells), float(cm), budget.rounds, count,
                     bound, status, method, budget.elapsed())


def _milp_options(budget: _Budget) -> dict:
    opts: dict = {"mip_rel_gap": 0.0, "presolve": True}
    rem = budget.remaining()
    if rem is not None:
        opts["time_limit"] = max(0.05, rem)
    return opts


def _milp_search(geo: _Geometry, cells: list[Cell], prefer: Sequence[Cell] | None,
                 budget: _Budget, count: int) -> Placement:
    """The cutting-plane search with the highest bound found by HiGHS (module docstring)."""
    n, nf = geo.n, geo.nf
    groups = _groups(geo.patterns)
    ng = len(groups)
    nvar = ng * n + 1  # x[g, c] row-major, then t
    rows: list[np.ndarray] = []
    rhs: list[float] = []

    def add_normal(xi: np.ndarray) -> None:
        big_a, big_l, a, lin = geo.parts(xi)
        ga = np.concatenate([a[g[0]] for g in groups])
        gl = np.concatenate([lin[g[0]] for g in groups])
        rows.append(np.r_[ga - gl, 1.0])
        rhs.append(big_a - big_l)
        rows.append(np.r_[ga + gl, 1.0])
        rhs.append(big_a + big_l)

    structural_a = []
    structural_lo = []
    structural_hi = []
    for gi, g in enumerate(groups):
        r = np.zeros(nvar)
        r[gi * n:(gi + 1) * n] = 1.0
        structural_a.append(r)
        structural_lo.append(len(g))
        structural_hi.append(len(g))
    if ng > 1:
        for c in range(n):
            r = np.zeros(nvar)
            r[[gi * n + c for gi in range(ng)]] = 1.0
            structural_a.append(r)
            structural_lo.append(0.0)
            structural_hi.append(1.0)
    struct = LinearConstraint(np.array(structural_a), structural_lo, structural_hi)
    integrality = np.r_[np.ones(ng * n), 0.0]
    scale = geo.weight + 1.0
    bounds = Bounds(np.r_[np.zeros(ng * n), -10.0 * scale], np.r_[np.ones(ng * n), 10 * scale])
    objective = np.r_[np.zeros(ng * n), -1.0]
    for xi in geo.yaw_normals:
        add_normal(xi)
    nogood: list[np.ndarray] = []  # placements whose own cut did not remove them
    evaluated: dict[tuple[int, ...], float] = {}
    best_row: tuple[int, ...] | None = None
    best_val = -np.inf
    bound = np.inf
    proven = False

    def row_of(x: np.ndarray) -> tuple[int, ...]:
        """Cell index of each faulty unit (input order) from a group solution."""
        out = [0] * nf
        for gi, g in enumerate(groups):
            idx = np.flatnonzero(x[gi * n:(gi + 1) * n] > 0.5)
            for f, c in zip(g, idx):
                out[f] = int(c)
        return tuple(out)

    res = None
    while budget.may_evaluate(rounds=False):
        cons = [struct, LinearConstraint(np.array(rows), -np.inf, np.array(rhs))]
        if nogood:
            cons.append(LinearConstraint(np.array(nogood), -np.inf, nf - 1.0))
        res = milp(objective, constraints=cons, integrality=integrality, bounds=bounds,
                   options=_milp_options(budget))
        if res.x is None:
            if res.status == 2:  # infeasible: every placement has been excluded
                bound = best_val
                proven = best_row is not None
            else:
                budget.status = "time-limit"
            break
        top = -float(res.fun)
        dual = getattr(res, "mip_dual_bound", None)
        top_bound = top
        if dual is not None and np.isfinite(dual):
            top_bound = max(top, -float(dual))
        # excluded placements are bounded by their own exact CM, at most best_val
        bound = min(bound, max(top_bound, best_val))
        tol = MILP_OPTIMALITY_RTOL * max(1.0, abs(bound))
        if best_val >= bound - tol:
            proven = res.status == 0
            break
        row = row_of(res.x)
        if row in evaluated:
            # its own normal did not cut it below the others' bound: exclude it explicitly
            ng_row = np.zeros(nvar)
            for gi, g in enumerate(groups):
                for f in g:
                    ng_row[gi * n + row[f]] = 1.0
            nogood.append(ng_row)
            continue
        if not budget.may_evaluate():
            break
        val, xi = budget.evaluate(geo.cells, geo.eta(row), geo.unit_type)
        evaluated[row] = val
        if val > best_val:
            best_val, best_row = val, row
        if res.status == 0 and val >= top_bound - tol:
            proven = True
            break
        add_normal(xi)
    if best_row is None:  # stopped before the first evaluation
        best_row = row_of(res.x) if res is not None and res.x is not None else tuple(range(nf))
        best_val, _ = budget.evaluate(geo.cells, geo.eta(best_row), geo.unit_type)
        evaluated[best_row] = best_val
        bound = max(best_val, min(bound, yaw_bound(geo.eta(best_row), geo.unit_type)))
    if proven:
        row = best_row
        if prefer is not None:
            tie = _milp_nearest_tie(geo, prefer, best_val, budget, rows, rhs, evaluated)
            if tie is not None and (_distance(geo, tie, prefer)
                                    < _distance(geo, best_row, prefer)):
                row = tie
        budget.status = "optimal"
        return _result(geo, cells, row, list(range(nf)), evaluated[tuple(row)], best_val,
                       budget, "milp", count)
    if budget.status == "optimal":
        budget.status = "time-limit"
    return _result(geo, cells, best_row, list(range(nf)), best_val, bound, budget, "milp",
                   count)


def _distance(geo: _Geometry, row: Sequence[int], prefer: Sequence[Cell]) -> int:
    """Total grid distance of a placement from the current cells, identical units matched."""
    pref = np.array(prefer, dtype=int).reshape(geo.nf, 2)
    total = 0
    for g in _groups(geo.patterns):
        cost = np.abs(geo.cells[[row[f] for f in g]][:, None, :]
                      - pref[g][None, :, :]).sum(axis=2)
        r, c = linear_sum_assignment(cost)
        total += int(cost[r, c].sum())
    return total


def _milp_nearest_tie(geo: _Geometry, prefer: Sequence[Cell], best_val: float,
                      budget: _Budget, rows: list[np.ndarray], rhs: list[float],
                      evaluated: dict[tuple[int, ...], float]) -> tuple[int, ...] | None:
    """Among placements tied with the best, one near the faulty units' current cells.

    A second cutting-plane loop: minimise the total grid distance from the current cells
    (identical units matched by a transport problem ``z[f, c]``, integral once the placement
    ``x[g, c]`` is) subject to every active normal's bound reaching ``best - tol``; accept the
    first placement whose exact CM does too. Each program stops after :data:`TIE_NODE_LIMIT`
    branch-and-bound nodes (deterministic, unlike a share of the time left) and its best point
    is used when HiGHS stops early, so the result is near, not always nearest. Returns None
    when the budget runs out first (the caller keeps the best placement).
    """
    n, nf = geo.n, geo.nf
    groups = _groups(geo.patterns)
    ng = len(groups)
    tol = MILP_OPTIMALITY_RTOL * max(1.0, abs(best_val))
    pref = np.array(prefer, dtype=int).reshape(nf, 2)
    cost = np.abs(geo.cells[None, :, :] - pref[:, None, :]).sum(axis=2).astype(float)
    nx = ng * n
    nvar = nx + nf * n  # x[g, c], then z[f, c]
    struct_a, lo, hi = [], [], []
    for gi, g in enumerate(groups):
        r = np.zeros(nvar)
        r[gi * n:(gi + 1) * n] = 1.0
        struct_a.append(r)
        lo.append(len(g))
        hi.append(len(g))
        for c in range(n):
            r = np.zeros(nvar)
            r[gi * n + c] = -1.0
            r[[nx + f * n + c for f in g]] = 1.0
            struct_a.append(r)
            lo.append(0.0)
            hi.append(0.0)
    for f in range(nf):
        r = np.zeros(nvar)
        r[nx + f * n:nx + (f + 1) * n] = 1.0
        struct_a.append(r)
        lo.append(1.0)
        hi.append(1.0)
    if ng > 1:
        for c in range(n):
            r = np.zeros(nvar)
            r[[gi * n + c for gi in range(ng)]] = 1.0
            struct_a.append(r)
            lo.append(0.0)
            hi.append(1.0)
    struct = LinearConstraint(np.array(struct_a), lo, hi)
    objective = np.r_[np.zeros(nx), cost.reshape(-1)]
    integrality = np.r_[np.ones(nx), np.zeros(nf * n)]
    cut_rows: list[np.ndarray] = []
    cut_rhs: list[float] = []

    def add_rows(grow: np.ndarray, ghs: float) -> None:
        # a row over (x[g, c], t) with t fixed to best - tol
        cut_rows.append(np.r_[grow[:nx], np.zeros(nf * n)])
        cut_rhs.append(ghs - (best_val - tol))

    for grow, ghs in zip(rows, rhs):
        add_rows(grow, ghs)
    while budget.may_evaluate():
        # a node limit, not a share of the time left, stops each program early: the same
        # input gives the same placement on any machine (the time limit stays as a guard)
        opts = dict(_milp_options(budget), node_limit=TIE_NODE_LIMIT)
        res = milp(objective, constraints=[struct, LinearConstraint(
            np.array(cut_rows), -np.inf, np.array(cut_rhs))], integrality=integrality,
            bounds=Bounds(0, 1), options=opts)
        if res.x is None:
            return None
        x = res.x[:nx]
        row_l = [0] * nf
        for gi, g in enumerate(groups):
            idx = np.flatnonzero(x[gi * n:(gi + 1) * n] > 0.5)
            for f, c in zip(g, idx):
                row_l[f] = int(c)
        row = tuple(row_l)
        if row in evaluated:
            val = evaluated[row]
        else:
            if not budget.may_evaluate():
                return None
            val, xi = budget.evaluate(geo.cells, geo.eta(row), geo.unit_type)
            evaluated[row] = val
            if val < best_val - tol:
                big_a, big_l, a, lin = geo.parts(xi)
                for sign in (-1.0, 1.0):
                    grow = np.r_[np.concatenate([a[g[0]] + sign * lin[g[0]] for g in groups]),
                                 1.0]
                    add_rows(grow, big_a + sign * big_l)
                continue
        return row if val >= best_val - tol else None
    return None
