"""The reconfiguration engine shared by TransforMARS (Algorithm 2) and the baselines.

The engine keeps a mutable world (the cell of every unit), evaluates candidate moves with a
cache of controllability margins, and emits a list of :class:`RawStep`. The public, frozen
result types and the entry points live in :mod:`transformars.planner`; what differs between
the methods is a :class:`Strategy`.

A *move* translates a connected group of units rigidly along a 4-connected path of free
cells. While it flies, the pieces are the group and the components of everything else; after
it lands, the components of the new state (it docks with whatever it touches). With safety
enforced, a move is admissible only when every one of those pieces that holds a faulty unit
has a CM above ``min_cm`` (the pieces without a faulty unit need no margin), and a group
with a faulty unit holds a normal unit too.

The phases of Algorithm 2, with the choices the paper leaves open (see
:func:`transformars.planner.plan` for the summary):

1. *VMCS construction* (lines 4-13). For each faulty unit, in turn, a member of ``C_k``
   (Algorithm 1, :func:`transformars.vmcs.vmcs_shapes`) is placed around the faulty unit's
   current cell. Placements that would cover another faulty unit or a unit already given to
   another VMCS are skipped, and so are those whose image at the faulty unit's target would
   overlap another VMCS's image or another faulty unit's target. By default
   (:attr:`Strategy.vmcs_choice` ``"attached-first"``) the paper's order: an attached member
   of ``C_k`` (Algorithm 2, line 6), else the best CM, then on target cells, then the fewest
   moves. With ``"fewest-moves"`` (the order described next): among the rest, a placement
   whose image lies on target cells is preferred (so that the VMCS lands on its final
   cells), then the fewest moves it implies (vacant cells to fill plus units standing on its
   image, each of which must be cleared), then the best CM. Every member of ``C_k`` here
   already has a CM above ``min_cm``, so the VMCS is safe whichever is taken; Algorithm 1's
   "best CM among equal k" is kept as the tie-break, and as the first criterion in the odd
   attempts (see :func:`variant_order`), where a weaker pair can need two steps fewer (the
   3x3 rotor fault: 3 steps with a pair of CM 0.7081 against 5 with the 0.7875 pair). The
   baselines keep the best CM first. If only larger members fit, ``C_{k+1}`` is tried;
   a faulty unit walled in by other faulty units gets its VMCS after they have been
   transferred. Normal units already on the placement join the VMCS where they are; each
   vacant cell ``p*`` (breadth-first from the faulty unit) is filled by the normal unit
   minimising (5a), ``c1 * dCM**2 - c2 * L`` (dCM: system CM after detaching the unit minus
   the target's CM; L: its A* path length), over the :data:`FILL_CANDIDATES` nearest units.
   A candidate whose move is not admissible is excluded, not penalised.
2. *Path clearance and transfer* (lines 14-25). Every VMCS not yet at its target gets a
   planned path in which movable normal units (blockers) may be crossed at a high cost and
   other VMCS at a higher one (they then move aside as a whole); the VMCS with the fewest
   blockers goes next. Its blockers move, one at a time, to the nearest waiting cell of
   ``W = P* \\ ((P n P*) u T)``, T the cells swept by the planned paths of every VMCS still
   to go. When W is empty (at the start of a same-shape plan every target cell is occupied),
   unreachable, inadmissible, or more than :data:`RELOCATION_SLACK` grid moves longer than
   the way out, the fallback is the free cells next to the assembly or the target, or one
   cell further out, outside ``P* u T``, those not next to a planned path first (a unit
   parked there could seal the exit of the next blocker); the nearest wins. The
   ``same-row`` rule sends blockers to the nearest free cell of their own row outside
   ``P* u T`` first (the paper's variant without the relocation rule). A blocker walled in
   by free units gets a tunnel: the units between it and the outside are cleared first,
   outermost first. Then the VMCS flies its path; its units stay.
3. *Conflict-free assembly* (lines 26-37). The virtual start point ``p_s`` is the free cell
   next to ``P u P*``, outside both and outside any enclosed pocket, nearest to the centroid
   of the units still to place; a vacant target cell on the A* path from ``p_s`` to another
   vacant target cell is discarded for this round; the rest are assigned to the normal units
   off the target by (6), scipy's ``linear_sum_assignment`` over A* path lengths, and the
   shortest admissible assigned move runs (an inadmissible pair is excluded and (6) solved
   again). A piece of free units that fits on vacant target cells docks in one move; an
   enclosed vacancy is bubbled outwards one unit at a time; when no unit off the target can
   fill a vacancy safely, a unit on the target relays. Repeated until ``P = P*``.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from transformars.astar import (
    STEP_COST,
    CellRegion,
    GroupPath,
    group_astar,
    path_cells,
    swept_cells,
)
from transformars.cm import controllability_margin, margin_and_normal, margins_for_normals
from transformars.grid import NEIGHBOURS, Cell, components
from transformars.model import PlannerParams, UnitType
from transformars.vmcs import VmcsShape, polyominoes_containing_origin, vmcs_shapes

__all__ = [
    "Strategy", "RawStep", "VmcsRecord", "EngineResult", "Stuck", "PlanTimeout", "World",
    "run_engine",
    "variant_order", "required_normals", "VMCS_CHOICES",
]

SOFT_COST = 60
"""A* cost per blocker cell covered at a position of a planned VMCS path."""

VMCS_SOFT_COST = 200
"""The same for a cell of another VMCS still to transfer (it must move aside as a whole)."""

DONE_SOFT_COST = 1000
"""The same for a VMCS already at its target (moved aside only when nothing else works)."""

RELOCATION_SLACK = 6
"""Grid moves a blocker's path to W may exceed its path out of the target before W loses."""

FILL_CANDIDATES = 16
"""Objective (5a) is evaluated for this many nearest (by A* path length) normal units."""

_BIG = 1e9

BOUND_MIN_UNITS = 24
"""Pieces of this many units or more are bounded before their exact CM is computed."""

BOUND_NORMALS = 8
"""Binding normals kept for the upper bounds (:meth:`World.margin_upper`)."""


class Stuck(Exception):
    """One attempt of the engine found no admissible next move (the reason is the message)."""


class PlanTimeout(Stuck):
    """The planning deadline passed (no further attempt is made)."""


@dataclass(frozen=True)
class Strategy:
    """What distinguishes a method.

    Attributes
    ----------
    name : str
        Method name.
    vmcs : str
        ``"virtual"`` (Algorithm 1 from any normal units), ``"attached"`` (the smallest
        controllable subassembly among the units attached to the faulty unit, ref [10]) or
        ``"single"`` (one attached functional unit, ref [9]).
    enforce_safety : bool
        Whether a move must keep every faulty piece above ``min_cm``.
    clearance : str
        ``"relocation"``, ``"same-row"`` or ``"outside"`` (waiting cells next to the assembly).
    assembly : str
        ``"conflict-free"`` (assignment (6)) or ``"max-cm"`` (the admissible move with the
        highest CM after it, ref [10]).
    fill_objective : str
        ``"5a"`` or ``"max-cm"``: how a unit is chosen to fill a vacant VMCS cell.
    group_blockers : bool
        Move blockers that touch each other together, as one subassembly (a disassembly into
        subassemblies, ref [10]), instead of one unit at a time.
    vmcs_choice : str
        How a ``virtual`` VMCS is placed. ``"attached-first"``: as written, an attached
        minimum controllable subassembly that already holds the faulty unit first
        (Algorithm 2, line 6: no unit moves), else Algorithm 1's VMCS, the highest CM among
        the members of the smallest ``C_k`` (lines 3-7), placed on target cells where it
        can be, then by the fewest moves. ``"best-cm"``: Algorithm 1's VMCS without line 6.
        ``"fewest-moves"``: the fewest construction moves first (fills plus units on its
        image at the target), the best CM second, and the CM first in the odd attempts (a
        weaker pair can need fewer steps: 3 against 5 on the 3x3 rotor fault).
    vmcs_at_target : bool
        Whether a faulty unit already on its target cell gets a VMCS (``virtual`` only).
        Without one it stays where it is and every move keeps its piece above the margin,
        which can leave no admissible move (the 3x2 with two dead units: the other VMCS
        cannot leave without splitting it off with a single partner).
    """

    name: str
    vmcs: str = "virtual"
    enforce_safety: bool = True
    clearance: str = "relocation"
    assembly: str = "conflict-free"
    fill_objective: str = "5a"
    group_blockers: bool = False
    vmcs_choice: str = "attached-first"
    vmcs_at_target: bool = True


VMCS_CHOICES = ("attached-first", "best-cm", "fewest-moves")
"""Values of :attr:`Strategy.vmcs_choice`."""


@dataclass(frozen=True)
class RawStep:
    """One move: kind, unit indices (first = reference), reference path, CMs."""

    kind: str
    units: tuple[int, ...]
    path: tuple[Cell, ...]
    transit_cm: float | None
    cm: float | None


@dataclass(frozen=True)
class VmcsRecord:
    """The VMCS built for one faulty unit: indices of its units (faulty first) and its CM."""

    faulty: int
    units: tuple[int, ...]
    cm: float


@dataclass
class EngineResult:
    """Steps, VMCS records and final cells of one engine run."""

    steps: list[RawStep]
    vmcs: list[VmcsRecord]
    cells: list[Cell]


@dataclass
class World:
    """Mutable planning state with a CM cache keyed by translation-normalised pieces."""

    cells: list[Cell]
    faulty: list[bool]
    eff: np.ndarray
    unit_type: UnitType
    min_cm: float
    enforce: bool = True
    steps: list[RawStep] = field(default_factory=list)
    region: CellRegion | None = None

    cache: dict[tuple, float] = field(default_factory=dict)
    normals: list[np.ndarray] = field(default_factory=list)
    deadline: float | None = None  # time.monotonic() past which no new CM is computed

    def __post_init__(self) -> None:
        self.n = len(self.cells)
        pats: dict[tuple[float, ...], int] = {}
        self.pat = [pats.setdefault(tuple(float(v) for v in row), len(pats)) for row in self.eff]
        self.occ = {c: k for k, c in enumerate(self.cells)}

    # ---- margins -------------------------------------------------------------------------
    def margin(self, idxs: Sequence[int], cells: Sequence[Cell] | None = None) -> float | None:
        """CM of the piece made of units ``idxs`` (None when none of them is faulty)."""
        if not any(self.faulty[k] for k in idxs):
            return None
        cells = self.cells if cells is None else cells
        mi = min(cells[k][0] for k in idxs)
        mj = min(cells[k][1] for k in idxs)
        items = sorted((cells[k][0] - mi, cells[k][1] - mj, self.pat[k], k) for k in idxs)
        key = tuple(it[:3] for it in items)
        v = self.cache.get(key)
        if v is None:
            if self.deadline is not None and time.monotonic() > self.deadline:
                raise PlanTimeout("the planning time limit ran out")
            order = [it[3] for it in items]
            m, xi = margin_and_normal(np.array([it[:2] for it in items]), self.eff[order],
                                      self.unit_type)
            v = self.cache[key] = float(m)
            if len(idxs) >= BOUND_MIN_UNITS:
                self.normals = [xi] + self.normals[:BOUND_NORMALS - 1]
        return v

    def margin_upper(self, idxs: Sequence[int]) -> float | None:
        """An upper bound on :meth:`margin` (exact when cached), cheap for a large piece.

        h(xi) bounds the CM from above for any unit direction xi (:mod:`transformars.cm`);
        the binding normals of the last large pieces evaluated are kept, since removing or
        adding a unit or two barely turns the binding facet.
        """
        if len(idxs) < BOUND_MIN_UNITS or not self.normals:
            return self.margin(idxs)
        if not any(self.faulty[k] for k in idxs):
            return None
        mi = min(self.cells[k][0] for k in idxs)
        mj = min(self.cells[k][1] for k in idxs)
        items = sorted((self.cells[k][0] - mi, self.cells[k][1] - mj, self.pat[k], k)
                       for k in idxs)
        v = self.cache.get(tuple(it[:3] for it in items))
        if v is not None:
            return v
        order = [it[3] for it in items]
        return float(margins_for_normals(np.array(self.normals), np.array(
            [it[:2] for it in items]), self.eff[order], self.unit_type).min())

    def transit_upper(self, group: Sequence[int]) -> float | None:
        """An upper bound on :meth:`transit` (exact for small pieces)."""
        g = set(group)
        rest = [k for k in range(self.n) if k not in g]
        vals = [self.margin(list(group))]
        if rest:
            vals += [self.margin_upper(p) for p in self.pieces(among=rest)]
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    def pieces(self, cells: Sequence[Cell] | None = None,
               among: Sequence[int] | None = None) -> list[list[int]]:
        """Components (unit indices) of the units ``among`` (all by default)."""
        cells = self.cells if cells is None else cells
        idx = list(range(self.n)) if among is None else list(among)
        comps = components([cells[k] for k in idx])
        return [[idx[m] for m in comp] for comp in comps]

    def system(self, cells: Sequence[Cell] | None = None) -> float | None:
        """System CM (eq. 4) of a state."""
        vals = [self.margin(p, cells) for p in self.pieces(cells)]
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    def piece_of(self, k: int) -> list[int]:
        """The piece holding unit ``k``."""
        for p in self.pieces():
            if k in p:
                return p
        raise KeyError(k)

    def transit(self, group: Sequence[int]) -> float | None:
        """Lowest CM, while ``group`` flies, of the group and the other faulty pieces."""
        g = set(group)
        rest = [k for k in range(self.n) if k not in g]
        vals = [self.margin(list(group))]
        if rest:
            vals += [self.margin(p) for p in self.pieces(among=rest)]
        vals = [v for v in vals if v is not None]
        return min(vals) if vals else None

    def after(self, group: Sequence[int], offset: Cell) -> float | None:
        """System CM once ``group`` has moved by ``offset`` and docked."""
        new = list(self.cells)
        for k in set(group):
            new[k] = (new[k][0] + offset[0], new[k][1] + offset[1])
        return self.system(new)

    def assess(self, group: Sequence[int], offset: Cell) -> tuple[float | None, float | None]:
        """(transit CM, CM after) of moving ``group`` by ``offset``."""
        return self.transit(group), self.after(group, offset)

    def ok(self, v: float | None) -> bool:
        """Whether a CM value is admissible (None: no faulty piece involved)."""
        return v is None or v > self.min_cm

    def admissible(self, group: Sequence[int], offset: Cell) -> tuple[bool, float | None,
                                                                          float | None]:
        """(admissible, transit CM, CM after) of a candidate move.

        With safety enforced, the after-state is not evaluated (None) when the transit
        already fails.
        """
        transit = self.transit(group)
        if not self.enforce:
            return True, transit, self.after(group, offset)
        if any(self.faulty[k] for k in group) and all(self.faulty[k] for k in group):
            return False, transit, None
        if not self.ok(transit):
            return False, transit, None
        after = self.after(group, offset)
        return self.ok(after), transit, after

    # ---- moves ---------------------------------------------------------------------------
    def obstacles(self, group: Sequence[int]) -> set[Cell]:
        """Occupied cells other than the group's."""
        g = set(group)
        return {c for c, k in self.occ.items() if k not in g}

    def path_for(self, group: Sequence[int], goals: set[Cell]) -> GroupPath | None:
        """A* path of the group (all other units obstacles) to any goal offset."""
        return group_astar([self.cells[k] for k in group], self.obstacles(group), goals,
                           region=self.region)

    def inside(self, cell: Cell) -> bool:
        """Whether a unit may visit ``cell`` (inside the geofence, when there is one)."""
        return self.region is None or cell in self.region

    def apply(self, kind: str, group: Sequence[int], path: GroupPath,
              transit: float | None, after: float | None) -> None:
        """Execute a move and log it."""
        off = path.goal
        ref = self.cells[group[0]]
        for k in group:
            del self.occ[self.cells[k]]
        for k in group:
            c = self.cells[k]
            self.cells[k] = (c[0] + off[0], c[1] + off[1])
        for k in group:
            if self.cells[k] in self.occ:
                raise RuntimeError("engine bug: a move landed on an occupied cell")
            self.occ[self.cells[k]] = k
        self.steps.append(RawStep(kind, tuple(group), tuple(path_cells(ref, path)),
                                  transit, after))


# ---- VMCS ----------------------------------------------------------------------------------
def _all_shapes(eff: tuple[float, ...], unit_type: UnitType, k: int) -> list[VmcsShape]:
    healthy = (1.0,) * unit_type.n_rotors
    key = (eff, unit_type, k)
    if key not in _ALL_SHAPES:
        out = []
        for shape in polyominoes_containing_origin(k + 1):
            e = np.array([eff if c == (0, 0) else healthy for c in shape])
            out.append(VmcsShape(shape, float(controllability_margin(shape, e, unit_type))))
        out.sort(key=lambda v: (-round(v.cm, 9), v.cells))
        _ALL_SHAPES[key] = out
    return _ALL_SHAPES[key]


_ALL_SHAPES: dict[tuple, list[VmcsShape]] = {}


def _shift(cells: Sequence[Cell], by: Cell) -> list[Cell]:
    return [(c[0] + by[0], c[1] + by[1]) for c in cells]


@dataclass
class _Ctx:
    world: World
    target: list[Cell]
    params: PlannerParams
    strategy: Strategy
    target_cm: float | None
    variant: int
    normal_targets: set[Cell] = field(default_factory=set)
    target_set: set[Cell] = field(default_factory=set)
    reserved: dict[int, int] = field(default_factory=dict)  # unit -> faulty owner
    vmcs: dict[int, list[int]] = field(default_factory=dict)  # faulty -> units (faulty first)
    vmcs_cm: dict[int, float] = field(default_factory=dict)
    done: set[int] = field(default_factory=set)  # faulty units whose VMCS reached the target
    vmcs_target_cells: set[Cell] = field(default_factory=set)
    faulty_targets: set[Cell] = field(default_factory=set)
    moved_aside: dict[int, int] = field(default_factory=dict)


def _choose_shape(ctx: _Ctx, f: int, shapes: Sequence[VmcsShape],
                  reserved_cells: set[Cell]) -> tuple[VmcsShape, list[Cell]] | None:
    w = ctx.world
    cur, tgt = w.cells[f], ctx.target[f]
    best = None
    for s in shapes:
        placed = _shift(s.cells, cur)
        bad = False
        fills = 0
        for c in placed:
            k = w.occ.get(c)
            if c in reserved_cells or (k is not None and k != f and (w.faulty[k]
                                                                     or k in ctx.reserved)):
                bad = True
                break
            if k is None:
                fills += 1
        if bad:
            continue
        if ctx.strategy.vmcs == "attached" and fills:
            continue
        at_target = _shift(s.cells, tgt)
        if not all(w.inside(c) for c in placed + at_target):
            continue  # the VMCS would be built or land outside the geofence
        if any(c in ctx.vmcs_target_cells or c in ctx.faulty_targets and c != tgt
               for c in at_target):
            continue  # two VMCS could never be at their targets together
        fits = all(c == tgt or c in ctx.normal_targets for c in at_target)
        # units now on the cells the VMCS will take at its target (other than its own) must
        # be cleared out of the way: count them with the construction moves
        own = set(placed)
        blockers = sum(1 for c in at_target if c in w.occ and c not in own)
        moves = fills + blockers
        if ctx.strategy.vmcs == "single":
            key = (fills, not fits, -round(s.cm, 9), s.cells)  # an attached unit first
        elif ctx.strategy.vmcs == "virtual" and ctx.strategy.vmcs_choice != "fewest-moves":
            # Alg. 2 l. 6: attached units that already form one; else Alg. 1's best CM
            attached = fills == 0 and ctx.strategy.vmcs_choice == "attached-first"
            key = (not attached, -round(s.cm, 9), not fits, moves, s.cells)
        elif ctx.variant % 2 == 0 and ctx.strategy.vmcs == "virtual":
            key = (not fits, moves, -round(s.cm, 9), s.cells)
        else:
            key = (not fits, -round(s.cm, 9), moves, s.cells)
        if best is None or key < best[0]:
            best = (key, s, placed)
    return None if best is None else (best[1], best[2])


def _build_vmcs(ctx: _Ctx, order: Sequence[int]) -> list[int]:
    """Place and build the VMCS of the faulty units ``order``; returns those with no room."""
    w = ctx.world
    mu = ctx.params.min_cm
    reserved_cells: set[Cell] = {w.cells[k] for k in ctx.reserved}
    deferred: list[int] = []
    for f in order:
        eff = tuple(float(v) for v in w.eff[f])
        choice = None
        if ctx.strategy.vmcs == "virtual":
            shapes = list(vmcs_shapes(eff, w.unit_type, min_cm=mu))
            choice = _choose_shape(ctx, f, shapes, reserved_cells)
            if choice is None:
                k = shapes[0].k + 1
                extra = [s for s in _all_shapes(eff, w.unit_type, k) if s.cm > mu]
                choice = _choose_shape(ctx, f, extra, reserved_cells)
        elif ctx.strategy.vmcs == "attached":
            piece = len(w.piece_of(f))
            for k in range(1, min(piece - 1, 6) + 1):
                shapes = [s for s in _all_shapes(eff, w.unit_type, k) if s.cm > mu]
                choice = _choose_shape(ctx, f, shapes, reserved_cells)
                if choice is not None:
                    break
        else:  # single: one functional unit, attached if possible (CM not checked)
            shapes = _all_shapes(eff, w.unit_type, 1)
            choice = _choose_shape(ctx, f, shapes, reserved_cells)
        if choice is None:
            deferred.append(f)  # built after the others have left (see run_engine)
            continue
        shape, placed = choice
        reserved_cells |= set(placed)
        ctx.vmcs_target_cells |= set(_shift(shape.cells, ctx.target[f]))
        members = [f]
        for c in placed:
            k = w.occ.get(c)
            if k is not None and k != f:
                ctx.reserved[k] = f
                members.append(k)
        ctx.reserved[f] = f
        # fill the vacant cells, breadth-first from the faulty unit
        cur = w.cells[f]
        vacant = sorted((c for c in placed if c not in w.occ),
                        key=lambda c: (abs(c[0] - cur[0]) + abs(c[1] - cur[1]), c))
        for p in vacant:
            k = _fill(ctx, p)
            ctx.reserved[k] = f
            members.append(k)
        ctx.vmcs[f] = members
        ctx.vmcs_cm[f] = shape.cm
    return deferred


def _fill(ctx: _Ctx, p: Cell) -> int:
    """Move the best free normal unit to the vacant VMCS cell ``p`` (objective (5a))."""
    w = ctx.world
    c1, c2 = ctx.params.c1, ctx.params.c2
    ref = ctx.target_cm if ctx.target_cm is not None else 0.0
    cands = []
    for k in range(w.n):
        if w.faulty[k] or k in ctx.reserved:
            continue
        c = w.cells[k]
        path = w.path_for([k], {(p[0] - c[0], p[1] - c[1])})
        if path is not None:
            cands.append((path.length, k, path))
    cands.sort(key=lambda t: (t[0], t[1]))
    if ctx.strategy.fill_objective == "max-cm":
        scored = []
        for _, k, path in cands[:FILL_CANDIDATES]:
            good, transit, after = w.admissible([k], path.goal)
            if good:
                score = -(after if after is not None else 0.0)
                scored.append(((round(score, 9), path.length, k), k, path, (transit, after)))
        for _, k, path, (transit, after) in sorted(scored, key=lambda t: t[0]):
            w.apply("vmcs", [k], path, transit, after)
            return k
        raise Stuck(f"no normal unit can safely fill VMCS cell {p}")
    # (5a) needs the CM after detaching only (the transit CM); the CM after docking is checked
    # for the best candidates, in order, until one is admissible. Lazily: a candidate's exact
    # transit CM (a tenth of a second for a 100-unit piece) is computed only once its lower
    # bound on the score (from an upper bound on the transit CM below the target's CM) is the
    # least left, so the order is the one evaluating every candidate would give.
    heap = []
    for _, k, path in cands[:FILL_CANDIDATES]:
        ub = w.transit_upper([k]) if c1 >= 0.0 else None
        lb = max(0.0, ref - ub) if ub is not None else 0.0
        low = c1 * lb * lb - c2 * path.length - 1e-9 if c1 >= 0.0 else -np.inf
        heapq.heappush(heap, (low, 0, path.length, k, path))
    while heap:
        score, exact, length, k, path = heapq.heappop(heap)
        if not exact:
            transit = w.transit([k])
            if w.enforce and not w.ok(transit):
                continue
            d = (transit if transit is not None else ref) - ref
            heapq.heappush(heap, (round(c1 * d * d - c2 * length, 9), 1, length, k, path))
            continue
        transit = w.transit([k])
        after = w.after([k], path.goal)
        if w.enforce and not w.ok(after):
            continue
        w.apply("vmcs", [k], path, transit, after)
        return k
    raise Stuck(f"no normal unit can safely fill VMCS cell {p}")


# ---- clearance and transfer ----------------------------------------------------------------
def _planned(ctx: _Ctx, f: int) -> tuple[GroupPath, list[tuple[int, ...]]] | None:
    """Planned path of VMCS f, and its blocker groups.

    Movable normal units are soft obstacles (:data:`SOFT_COST`), the VMCS of other faulty units
    still to transfer are dearer soft obstacles (they are moved aside as a whole), the VMCS
    already at their targets are hard obstacles.
    """
    w = ctx.world
    group = ctx.vmcs[f]
    gset = set(group)
    hard, soft = set(), {}
    for c, k in w.occ.items():
        if k in gset:
            continue
        owner = ctx.reserved.get(k)
        if owner is None and not w.faulty[k]:
            soft[c] = SOFT_COST
        elif owner is not None and owner not in ctx.done and owner in ctx.vmcs:
            soft[c] = VMCS_SOFT_COST
        elif owner is not None and owner in ctx.vmcs:
            soft[c] = DONE_SOFT_COST
        else:
            hard.add(c)
    cur, tgt = w.cells[f], ctx.target[f]
    goal = (tgt[0] - cur[0], tgt[1] - cur[1])
    path = group_astar([w.cells[k] for k in group], hard, {goal}, soft=soft, region=w.region)
    if path is None:
        return None
    swept = swept_cells([w.cells[k] for k in group], path)
    groups: list[tuple[int, ...]] = []
    free: list[int] = []
    for c in sorted(swept):
        k = w.occ.get(c)
        if k is None or k in gset:
            continue
        owner = ctx.reserved.get(k)
        if owner is not None:
            g = tuple(ctx.vmcs[owner])
            if g not in groups:
                groups.append(g)
        elif k not in free:
            free.append(k)
    if ctx.strategy.group_blockers:
        # blockers touching each other leave together, as one subassembly
        groups += [tuple(p) for p in w.pieces(among=free)]
    else:
        groups += [(k,) for k in free]
    return path, groups


def _ring(cells: set[Cell]) -> set[Cell]:
    return {(c[0] + d[0], c[1] + d[1]) for c in cells for d in NEIGHBOURS} - cells


def _waiting_cells(ctx: _Ctx, b: int, T: set[Cell]) -> list[list[Cell]]:
    """Waiting-cell tiers for the single blocker b, in order of preference."""
    w = ctx.world
    occupied = set(w.occ)
    outside = sorted(c for c in _ring(occupied | ctx.target_set) - ctx.target_set - T - occupied
                     if w.inside(c))
    rule = ctx.strategy.clearance
    # cells next to a planned path are kept for last: a unit parked there can seal the exit
    # of the blockers still to come
    near_t = _ring(T)
    tiers = []
    if rule == "relocation":
        tiers.append(sorted(ctx.normal_targets - occupied - T))
    elif rule == "same-row":
        row = w.cells[b][1]
        tiers.append([c for c in outside if c[1] == row and c not in near_t])
        tiers.append([c for c in outside if c[1] == row])
    # a cell one further out, away from every planned path, beats a detour to a cell next to
    # the assembly: the unit comes back by as short a way
    body = occupied | ctx.target_set
    second = sorted(c for c in _ring(body | _ring(body)) - body - T
                    if w.inside(c) and c not in near_t)
    tiers.append([c for c in outside if c not in near_t] + second)
    tiers.append(outside)
    return tiers


def _group_waiting(ctx: _Ctx, group: Sequence[int], T: set[Cell]) -> list[set[Cell]]:
    """Waiting offsets of a group (outside ``P* u T``), nearer-to-nothing tiers first."""
    w = ctx.world
    gset = set(group)
    others = {c for c, k in w.occ.items() if k not in gset}
    banned = others | ctx.target_set | T
    cells = [w.cells[k] for k in group]
    pts = list(w.occ) + list(ctx.target_set)
    span = max(max(c[0] for c in cells) - min(c[0] for c in cells),
               max(c[1] for c in cells) - min(c[1] for c in cells)) + 2
    x0 = min(c[0] for c in pts) - span
    x1 = max(c[0] for c in pts) + span
    y0 = min(c[1] for c in pts) - span
    y1 = max(c[1] for c in pts) + span
    ref = cells[0]
    near_t = _ring(T) | _ring(others)
    far, near = set(), set()
    for i in range(x0, x1 + 1):
        for j in range(y0, y1 + 1):
            off = (i - ref[0], j - ref[1])
            moved = [(c[0] + off[0], c[1] + off[1]) for c in cells]
            if any(m in banned or not w.inside(m) for m in moved):
                continue
            (near if any(m in near_t for m in moved) else far).add(off)
    return [far, near]


def _try_goals(ctx: _Ctx, group: Sequence[int], goals: set[Cell]
               ) -> tuple[GroupPath, float | None, float | None] | None:
    """Cheapest admissible move of ``group`` to one of ``goals`` (a few tries)."""
    w = ctx.world
    goals = set(goals)
    best_cm = ctx.strategy.assembly == "max-cm"  # ref [10]: the best CM among the nearest
    found = []
    for _ in range(8):
        if not goals:
            break
        path = w.path_for(list(group), goals)
        if path is None:
            break
        good, transit, after = w.admissible(list(group), path.goal)
        goals.discard(path.goal)
        if good:
            found.append((path, transit, after))
            if not best_cm or len(found) >= 4:
                break
    if not found:
        return None
    if best_cm:
        return min(found, key=lambda f: (-(f[2] if f[2] is not None else 0.0), f[0].cost))
    return found[0]


def _movable_cluster(ctx: _Ctx, b: int) -> list[int]:
    """The connected free normal units around b (b first): moved together when b is stuck."""
    w = ctx.world
    free = [k for k in w.piece_of(b) if not w.faulty[k] and k not in ctx.reserved]
    for comp in w.pieces(among=free):
        if b in comp:
            return [b] + [k for k in comp if k != b]
    return [b]


def _outside(ctx: _Ctx, margin: int = 2) -> set[Cell]:
    """Free cells connected to the outside of the window (flood fill from its border)."""
    w = ctx.world
    pts = list(w.occ) + list(ctx.target_set)
    x0 = min(c[0] for c in pts) - margin
    x1 = max(c[0] for c in pts) + margin
    y0 = min(c[1] for c in pts) - margin
    y1 = max(c[1] for c in pts) + margin
    seen = set()
    stack = [(x, y) for x in range(x0, x1 + 1) for y in (y0, y1)]
    stack += [(x, y) for y in range(y0, y1 + 1) for x in (x0, x1)]
    while stack:
        c = stack.pop()
        if c in seen or c in w.occ or not (x0 <= c[0] <= x1 and y0 <= c[1] <= y1):
            continue
        seen.add(c)
        stack.extend((c[0] + d[0], c[1] + d[1]) for d in NEIGHBOURS)
    return seen


def _tunnel(ctx: _Ctx, b: int) -> list[int]:
    """Free normal units to clear so that unit b can reach the outside, outermost first.

    A 0-1 breadth-first search from b's cell through free cells (cost 0) and cells of free
    normal units (cost 1) to the outside; returns [] when b can already get out or no tunnel
    exists.
    """
    from collections import deque

    w = ctx.world
    out = _outside(ctx)
    pts = list(w.occ) + list(ctx.target_set)
    x0, x1 = min(p[0] for p in pts) - 2, max(p[0] for p in pts) + 2
    y0, y1 = min(p[1] for p in pts) - 2, max(p[1] for p in pts) + 2
    start = w.cells[b]
    dist = {start: 0}
    parent: dict[Cell, Cell] = {}
    dq = deque([start])
    goal = None
    while dq:
        c = dq.popleft()
        if c in out:
            goal = c
            break
        for d in NEIGHBOURS:
            nb = (c[0] + d[0], c[1] + d[1])
            k = w.occ.get(nb)
            if k is not None and (w.faulty[k] or k in ctx.reserved):
                continue
            if not (x0 <= nb[0] <= x1 and y0 <= nb[1] <= y1) or not w.inside(nb):
                continue
            cost = dist[c] + (1 if k is not None else 0)
            if cost < dist.get(nb, 1 << 30):
                dist[nb] = cost
                parent[nb] = c
                (dq.appendleft if k is None else dq.append)(nb)
    if goal is None:
        return []
    cells = []
    c = goal
    while c != start:
        cells.append(c)
        c = parent[c]
    return [w.occ[c] for c in cells if c in w.occ]  # outermost first


def _clear(ctx: _Ctx, blockers: list[tuple[int, ...]], T: set[Cell]) -> None:
    w = ctx.world
    pending = list(blockers)
    tunnels = 0
    while pending:
        best = None
        for g in pending:
            if len(g) == 1:
                b = g[0]
                c = w.cells[b]
                tiers = [{(x[0] - c[0], x[1] - c[1]) for x in cand}
                         for cand in _waiting_cells(ctx, b, T)]
            else:
                tiers = _group_waiting(ctx, g, T)
            relocation = len(g) == 1 and ctx.strategy.clearance == "relocation"
            first = None
            for tier, goals in enumerate(tiers):
                found = _try_goals(ctx, g, goals)
                if found is None:
                    continue
                if first is None:
                    first = (tier, found)
                    if not relocation or tier > 0:
                        break
                    continue
                # a waiting cell of W far away loses to a near cell outside the target: the
                # unit would come back in one assembly move anyway
                if first[1][0].length > found[0].length + RELOCATION_SLACK:
                    first = (tier, found)
                break
            if first is not None:
                tier, (path, transit, after) = first
                key = (min(tier, 1), path.cost, g)
                if best is None or key < best[0]:
                    best = (key, g, path, transit, after)
        if best is None:
            # a blocker walled in by free normal units: open a tunnel to the outside by
            # clearing the units on it first, outermost first
            tunnel_units: list[int] = []
            for g in pending:
                if len(g) == 1:
                    tunnel_units = _tunnel(ctx, g[0])
                    if tunnel_units:
                        break
            fresh = [u for u in tunnel_units if not any(u in p for p in pending)]
            tunnels += 1
            if not fresh or tunnels > 4 * w.n:
                # last resort: the blocker goes out with the free units around it
                for g in pending:
                    if len(g) != 1:
                        continue
                    cl = _movable_cluster(ctx, g[0])
                    if len(cl) < 2:
                        continue
                    for goals in _group_waiting(ctx, cl, T):
                        found = _try_goals(ctx, cl, goals)
                        if found is not None:
                            path, transit, after = found
                            w.apply("clearance", cl, path, transit, after)
                            pending = [p for p in pending if not set(p) & set(cl)]
                            break
                    else:
                        continue
                    break
                else:
                    raise Stuck(f"blocker units {[list(g) for g in pending]} cannot be "
                                "cleared safely")
                continue
            T = T | {w.cells[u] for u in fresh}  # keep the tunnel open
            pending = [(u,) for u in fresh] + pending
            continue
        _, g, path, transit, after = best
        w.apply("clearance", list(g), path, transit, after)
        pending.remove(g)
        if len(g) > 1 and g[0] in ctx.done:
            ctx.done.discard(g[0])  # a VMCS moved aside has to be transferred again
            ctx.moved_aside[g[0]] = ctx.moved_aside.get(g[0], 0) + 1
            if ctx.moved_aside[g[0]] > 2:
                raise Stuck("the VMCS transfers keep displacing each other")


def _transfer_all(ctx: _Ctx, more_to_build: bool = False) -> None:
    """Clear the way for and fly every VMCS not yet at its target.

    ``more_to_build``: faulty units still wait for their VMCS (walled in until now). When every
    VMCS left is walled in, return instead of failing: one of those units may be what walls
    it in, and it gets its VMCS, and leaves, in the next round of :func:`run_engine`; the same
    when a transfer would strand one of them alone (its only normal neighbours are a VMCS).
    """
    w = ctx.world
    for _ in range(6 * len(ctx.vmcs) + 6):
        todo = [f for f in ctx.vmcs if f not in ctx.done]
        for f in todo:
            if w.cells[f] == ctx.target[f]:
                ctx.done.add(f)
        todo = [f for f in todo if f not in ctx.done]
        if not todo:
            return
        plans = {}
        for f in todo:
            pl = _planned(ctx, f)
            if pl is not None:
                plans[f] = pl
        if not plans:
            if more_to_build:
                return
            raise Stuck(
                f"the VMCS of faulty units {todo} are walled in by VMCS already in place")
        T: set[Cell] = set()
        for f, (path, _) in plans.items():
            T |= swept_cells([w.cells[k] for k in ctx.vmcs[f]], path)

        f = min(plans, key=lambda f, plans=plans: (
            sum(len(g) > 1 for g in plans[f][1]), len(plans[f][1]), plans[f][0].cost, f))
        _clear(ctx, plans[f][1], T)
        group = ctx.vmcs[f]
        cur, tgt = w.cells[f], ctx.target[f]
        goal = (tgt[0] - cur[0], tgt[1] - cur[1])
        path = w.path_for(group, {goal})
        if path is None:
            continue  # re-plan: something still blocks
        good, transit, after = w.admissible(group, goal)
        if not good:
            if more_to_build:
                return  # it may hold a walled-in faulty unit whose VMCS comes next
            raise Stuck(f"moving the VMCS of faulty unit #{f} would leave an unsafe piece")
        w.apply("transfer", group, path, transit, after)
        ctx.done.add(f)
    raise Stuck("the VMCS transfers did not converge")


# ---- assembly ------------------------------------------------------------------------------
def _virtual_start(ctx: _Ctx, movers: list[int]) -> Cell:
    w = ctx.world
    occupied = set(w.occ)
    ring = _ring(occupied | ctx.target_set) - occupied - ctx.target_set
    ring = {c for c in ring if w.inside(c)} or ring
    # outside the assembly: a cell in an enclosed pocket would see no target
    ring = sorted(ring & _outside(ctx)) or sorted(ring)
    pts = np.array([w.cells[k] for k in movers], dtype=float)
    cen = pts.mean(axis=0)
    return min(ring, key=lambda c: (round((c[0] - cen[0]) ** 2 + (c[1] - cen[1]) ** 2, 9), c))


def _conflict_free(ctx: _Ctx, targets: list[Cell], ps: Cell) -> list[Cell]:
    w = ctx.world
    tset = set(targets)
    discarded: set[Cell] = set()
    reachable = []
    for t in targets:
        path = group_astar([ps], set(w.occ), {(t[0] - ps[0], t[1] - ps[1])}, region=w.region)
        if path is None:
            continue
        reachable.append(t)
        for c in path_cells(ps, path)[:-1]:
            if c in tset and c != t:
                discarded.add(c)
    keep = [t for t in reachable if t not in discarded]
    return keep or reachable


def _depth(ctx: _Ctx, margin: int = 2) -> dict[Cell, int]:
    """For every cell of the window: how many occupied cells a way from the outside enters.

    Faulty units are walls (a vacancy can be bubbled through normal units only), so a cell
    behind them counts the normal units of the way around.
    """
    from collections import deque

    w = ctx.world
    pts = list(w.occ) + list(ctx.target_set)
    x0, x1 = min(p[0] for p in pts) - margin, max(p[0] for p in pts) + margin
    y0, y1 = min(p[1] for p in pts) - margin, max(p[1] for p in pts) + margin
    out = _outside(ctx, margin)
    depth = {c: 0 for c in out}
    dq = deque(sorted(out))
    while dq:
        c = dq.popleft()
        for d in NEIGHBOURS:
            nb = (c[0] + d[0], c[1] + d[1])
            if not (x0 <= nb[0] <= x1 and y0 <= nb[1] <= y1):
                continue
            k = w.occ.get(nb)
            if k is not None and w.faulty[k]:
                continue
            step = 1 if k is not None else 0
            if depth[c] + step < depth.get(nb, 1 << 30):
                depth[nb] = depth[c] + step
                (dq.append if step else dq.appendleft)(nb)
    return depth


def _bubble(ctx: _Ctx, vacant: list[Cell], ps: Cell) -> bool:
    """Move a unit next to an enclosed vacant target cell into it.

    The vacancy moves to the unit's old cell, one occupied cell nearer the outside (by the
    count of occupied cells a way from the outside must cross), until it can be reached.
    Free normal units are tried first, then VMCS units (non-faulty) if the move is still
    admissible. Returns False when no such move is admissible.
    """
    w = ctx.world
    depth = _depth(ctx)
    for allow_reserved in (False, True):
        cands = []
        for v in vacant:
            dv = depth.get(v, 1 << 30)
            if dv == 0:
                continue  # reachable already
            for d in NEIGHBOURS:
                c = (v[0] - d[0], v[1] - d[1])
                k = w.occ.get(c)
                if k is None or w.faulty[k] or (k in ctx.reserved and not allow_reserved):
                    continue
                if depth.get(c, 1 << 30) > dv:
                    continue  # the vacancy must come nearer the outside
                cands.append(((depth[c], abs(c[0] - ps[0]) + abs(c[1] - ps[1]), c, v), k, d))
        # the preferred admissible move: the CMs (the costly part) in order of preference
        for _, k, d in sorted(cands, key=lambda t: t[0]):
            good, transit, after = w.admissible([k], d)
            if good:
                w.apply("assembly", [k], GroupPath(((0, 0), d), STEP_COST), transit, after)
                return True
    return False


def _dock_group(ctx: _Ctx, movable: list[int], vacant: list[Cell]) -> bool:
    """Fly a whole piece of free normal units off the target onto vacant target cells.

    A piece of two or more such units that fits, translated, on vacant target cells docks in
    one move instead of one move per unit. Returns whether a move was made.
    """
    w = ctx.world
    free = set(movable) - set(ctx.reserved)
    vac = set(vacant)
    best = None
    for piece in w.pieces():
        if len(piece) < 2 or not set(piece) <= free:
            continue
        cells = [w.cells[k] for k in piece]
        ref = cells[0]
        goals = set()
        for v in vac:
            off = (v[0] - ref[0], v[1] - ref[1])
            if all((c[0] + off[0], c[1] + off[1]) in vac for c in cells):
                goals.add(off)
        if not goals:
            continue
        found = _try_goals(ctx, piece, goals)
        if found is not None:
            key = (found[0].cost, piece)
            if best is None or key < best[0]:
                best = (key, piece, found)
    if best is None:
        return False
    _, piece, (path, transit, after) = best
    w.apply("assembly", piece, path, transit, after)
    return True


def _relay(ctx: _Ctx, vacant: list[Cell], movable: list[int]) -> bool:
    """Two-move relay: a free unit already on the target fills a vacancy, then a unit off the
    target takes its cell.

    Used when no unit off the target can fill a vacancy directly (typically: detaching it
    would leave a faulty piece too weak, while the target minus some other cell is strong
    enough). Only the first move is made here; the assignment then finds the second.
    Returns whether a move was made.
    """
    w = ctx.world
    best = None
    on_target = [k for k in range(w.n) if not w.faulty[k] and k not in ctx.reserved
                 and w.cells[k] in ctx.target_set]
    for x in on_target:
        cx = w.cells[x]
        for v in vacant:
            path = w.path_for([x], {(v[0] - cx[0], v[1] - cx[1])})
            if path is None:
                continue
            good, transit, after = w.admissible([x], path.goal)
            if not good:
                continue
            # look ahead: can some unit off the target then take x's old cell?
            saved = (list(w.cells), dict(w.occ), len(w.steps))
            w.apply("assembly", [x], path, transit, after)
            follow = None
            for m in movable:
                cm_ = w.cells[m]
                p2 = w.path_for([m], {(cx[0] - cm_[0], cx[1] - cm_[1])})
                if p2 is not None and w.admissible([m], p2.goal)[0]:
                    follow = p2.length
                    break
            w.cells, w.occ = saved[0], saved[1]
            del w.steps[saved[2]:]
            if follow is None:
                continue
            key = (path.length + follow, x, v)
            if best is None or key < best[0]:
                best = (key, x, path, transit, after)
    if best is None:
        return False
    _, x, path, transit, after = best
    w.apply("assembly", [x], path, transit, after)
    return True


def _assemble(ctx: _Ctx) -> None:
    w = ctx.world
    for _ in range(6 * w.n + 12):
        vacant = sorted(ctx.target_set - set(w.occ))
        if not vacant:
            return
        movers = [k for k in range(w.n) if w.cells[k] not in ctx.target_set]
        movable = [k for k in movers if not w.faulty[k]]
        if not movable:
            raise Stuck("faulty units are off their target cells after the transfers")
        if _dock_group(ctx, movable, vacant):
            continue
        ps = _virtual_start(ctx, movable)
        cand_t = _conflict_free(ctx, vacant, ps)
        if not cand_t:
            if _bubble(ctx, vacant, ps):
                continue
            raise Stuck(f"the vacant target cells {vacant} cannot be reached")
        if ctx.strategy.assembly == "max-cm":
            info: dict[tuple[int, int], tuple] = {}
            for i, t in enumerate(cand_t):
                for j, k in enumerate(movable):
                    c = w.cells[k]
                    path = w.path_for([k], {(t[0] - c[0], t[1] - c[1])})
                    if path is None:
                        continue
                    good, transit, after = w.admissible([k], path.goal)
                    if good:
                        score = path.length - 1000.0 * (after if after is not None else 0.0)
                        info[(i, j)] = (round(score, 9), path, transit, after)
            if not info:
                if _bubble(ctx, vacant, ps) or _relay(ctx, vacant, movable):
                    continue
                raise Stuck(f"no admissible move fills the vacant target cells {cand_t}")
            i, j = min(info, key=lambda ij: (info[ij][0], ij))
            _, path, transit, after = info[(i, j)]
            w.apply("assembly", [movable[j]], path, transit, after)
            continue
        # assignment (6) over A* path lengths; the CM check runs on the assigned pairs only,
        # and an inadmissible pair is excluded and the assignment solved again
        paths: dict[tuple[int, int], GroupPath] = {}
        cost = np.full((len(cand_t), len(movable)), _BIG)
        for i, t in enumerate(cand_t):
            for j, k in enumerate(movable):
                c = w.cells[k]
                path = w.path_for([k], {(t[0] - c[0], t[1] - c[1])})
                if path is not None:
                    paths[(i, j)] = path
                    cost[i, j] = path.length
        moved = False
        for _ in range(len(cand_t) * len(movable) + 1):
            rows, cols = linear_sum_assignment(cost)
            pairs = sorted((cost[i, j], i, j) for i, j in zip(rows, cols) if cost[i, j] < _BIG)
            if not pairs:
                break
            _, i, j = pairs[0]
            k, t = movable[j], cand_t[i]
            good, transit, after = w.admissible([k], paths[(i, j)].goal)
            if not good:
                cost[i, j] = _BIG
                continue
            w.apply("assembly", [k], paths[(i, j)], transit, after)
            moved = True
            break
        if not moved:
            if _bubble(ctx, vacant, ps) or _relay(ctx, vacant, movable):
                continue
            raise Stuck("the assembly made no progress")
    raise Stuck("the assembly did not converge")


# ---- driver --------------------------------------------------------------------------------
def run_engine(
    cells: Sequence[Cell], faulty: Sequence[bool], efficiency: np.ndarray, unit_type: UnitType,
    target: Sequence[Cell], params: PlannerParams, strategy: Strategy, *,
    target_cm: float | None, variant: int = 0, region: CellRegion | None = None,
    cache: dict[tuple, float] | None = None, deadline: float | None = None,
) -> EngineResult:
    """Run one attempt of a method; raises :class:`Stuck` when it finds no next move.

    ``variant`` changes the order in which the faulty units get their VMCS and the
    preference between CM and construction moves (see :func:`transformars.planner.plan`).
    ``region`` holds the cells a unit may visit (the geofence); every path, waiting cell
    and virtual start point stays inside it. ``cache`` is a CM cache to share between runs
    on the same units (keyed by translation-normalised pieces and fault patterns).
    ``deadline`` (a :func:`time.monotonic` time) raises :class:`PlanTimeout` once passed.
    """
    world = World([tuple(int(v) for v in c) for c in cells], [bool(x) for x in faulty],
                  np.asarray(efficiency, dtype=float), unit_type, params.min_cm,
                  strategy.enforce_safety, region=region,
                  cache={} if cache is None else cache, deadline=deadline)
    tgt = [tuple(int(v) for v in c) for c in target]
    ctx = _Ctx(world, tgt, params, strategy, target_cm, variant)
    ctx.target_set = set(tgt)
    ctx.normal_targets = {tgt[k] for k in range(world.n) if not world.faulty[k]}
    ctx.faulty_targets = {tgt[k] for k in range(world.n) if world.faulty[k]}
    fidx = [k for k in range(world.n) if world.faulty[k]]
    order = list(variant_order(world.cells, world.faulty, tgt, variant))
    if strategy.vmcs == "virtual" and not strategy.vmcs_at_target:
        # our reading, not the paper's text: a faulty unit already on its target cell needs
        # no transfer, so no VMCS is built for it (it stays fixed; every move keeps its piece
        # above the margin)
        order = [f for f in order if world.cells[f] != tgt[f]]
    pending = order
    while pending:
        # a faulty unit walled in by other faulty units gets its VMCS once they have gone
        deferred = _build_vmcs(ctx, pending)
        if len(deferred) == len(pending):
            f = deferred[0]
            raise Stuck(f"no room to build a VMCS around faulty unit #{f} at {world.cells[f]}")
        _transfer_all(ctx, more_to_build=bool(deferred))
        pending = deferred
    _assemble(ctx)
    return EngineResult(world.steps, [
        VmcsRecord(f, tuple(ctx.vmcs[f]), ctx.vmcs_cm[f]) for f in fidx if f in ctx.vmcs
    ], list(world.cells))


def variant_order(cells: Sequence[Cell], faulty: Sequence[bool], target: Sequence[Cell],
                  variant: int) -> tuple[int, ...]:
    """The order in which attempt ``variant`` gives the faulty units their VMCS.

    Variants 0-1: input order; 2-3: farthest from its target cell first; 4-5: reverse input
    order (even variants place the VMCS by fewest construction moves, odd ones by CM).
    """
    fidx = [k for k in range(len(cells)) if faulty[k]]
    orders = [
        fidx,
        sorted(fidx, key=lambda f: (-abs(cells[f][0] - target[f][0])
                                    - abs(cells[f][1] - target[f][1]), f)),
        list(reversed(fidx)),
    ]
    return tuple(orders[(variant // 2) % len(orders)])


def required_normals(efficiency: np.ndarray, faulty: Sequence[bool], unit_type: UnitType,
                     min_cm: float) -> list[int]:
    """k of each faulty unit's VMCS (Algorithm 1), in the order of the faulty units."""
    out = []
    for k, f in enumerate(faulty):
        if f:
            eff = tuple(float(v) for v in np.asarray(efficiency)[k])
            out.append(vmcs_shapes(eff, unit_type, min_cm=min_cm)[0].k)
    return out

