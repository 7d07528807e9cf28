"""A* for rigid groups of units on the 4-connected grid.

A group is a set of cells that translates rigidly; a position of the group is the offset of
that translation from where it starts. A position is free when no cell of the translated
group is an obstacle (the group's own starting cells are never obstacles: the group leaves
them as it moves). The search runs on a bounded window around the obstacles, the group and
the goals, so that it stays small.

Costs are integers, for exact and deterministic comparisons:

- :data:`STEP_COST` per grid move;
- :data:`NEAR_COST` per obstacle cell 4-adjacent to the group at each intermediate position
  (neither the start nor the goal, where docking needs contact), so that paths keep a cell of
  clearance from other bodies where they can: the trajectories keep a gap, and squeezing
  between two bodies costs twice as much as passing one;
- ``soft`` cells (movable blockers, for path clearance) may be entered at a price per cell
  covered at each position.

An optional :class:`CellRegion` (the cells inside a geofence) bounds the search: a position
is free only when every cell of the translated group lies in the region.

Ties are broken by the heap order ``(f, h, offset)``, so the same input gives the same path.
"""

from __future__ import annotations

import heapq
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

from transformars.grid import NEIGHBOURS, Cell

__all__ = [
    "STEP_COST",
    "NEAR_COST",
    "CellRegion",
    "GroupPath",
    "group_astar",
    "unit_path",
    "path_cells",
    "swept_cells",
]

STEP_COST = 10
"""Cost of one grid move."""

NEAR_COST = 2
"""Cost of each obstacle cell next to the group at an intermediate position."""


@dataclass(frozen=True)
class CellRegion:
    """The cells a unit may visit: a box of cells plus a few extra cells.

    Attributes
    ----------
    box : (int, int, int, int)
        ``(i_min, i_max, j_min, j_max)``, inclusive; empty when ``i_min > i_max`` or
        ``j_min > j_max``.
    extra : frozenset of (int, int)
        Cells outside the box that are allowed as well.
    """

    box: tuple[int, int, int, int]
    extra: frozenset[Cell] = frozenset()

    def __contains__(self, cell: object) -> bool:
        i, j = cell  # type: ignore[misc]
        b = self.box
        return (b[0] <= i <= b[1] and b[2] <= j <= b[3]) or cell in self.extra


@dataclass(frozen=True)
class GroupPath:
    """A path of a rigid group.

    Attributes
    ----------
    offsets : tuple of (int, int)
        Translations from the start, first (0, 0), consecutive ones 4-adjacent.
    cost : int
        Total A* cost (moves times :data:`STEP_COST` plus proximity and soft costs).
    """

    offsets: tuple[Cell, ...]
    cost: int

    @property
    def length(self) -> int:
        """Number of grid moves."""
        return len(self.offsets) - 1

    @property
    def goal(self) -> Cell:
        """The final offset."""
        return self.offsets[-1]


def _window(
    cells: Iterable[Cell], margin: int
) -> tuple[int, int, int, int]:
    cells = list(cells)
    xs = [c[0] for c in cells]
    ys = [c[1] for c in cells]
    return min(xs) - margin, max(xs) + margin, min(ys) - margin, max(ys) + margin


def group_astar(
    group: Sequence[Cell],
    obstacles: Collection[Cell],
    goals: Collection[Cell],
    *,
    soft: Mapping[Cell, int] | None = None,
    margin: int = 2,
    near_cost: int = NEAR_COST,
    region: CellRegion | None = None,
) -> GroupPath | None:
    """Cheapest path of a rigid group to any of the goal offsets.

    Parameters
    ----------
    group : sequence of (int, int)
        Cells of the group at its start.
    obstacles : collection of (int, int)
        Occupied cells the group may not enter (cells of ``group`` are ignored).
    goals : collection of (int, int)
        Goal offsets (translations of the whole group); the first one reached by cost wins.
    soft : mapping of (int, int) to int, optional
        Cells that may be entered at the given cost per position covering them.
    margin : int
        Free cells around the bounding box of everything involved that the search may use.
    near_cost : int
        Cost per obstacle cell next to the group at an intermediate position.
    region : CellRegion, optional
        Cells the group may cover (a geofence): every position after the start keeps every
        cell of the group inside it. Goals outside it are never reached.

    Returns
    -------
    GroupPath or None
        None when no goal can be reached within the window.
    """
    own = set(group)
    obst = {c for c in obstacles if c not in own}
    soft = {c: w for c, w in (soft or {}).items() if c not in own}
    goals = set(goals)
    if region is not None:
        goals = {g for g in goals
                 if all((c[0] + g[0], c[1] + g[1]) in region for c in group)}
    if not goals:
        return None
    # window for the group's reference cell: the box of everything, grown by the margin
    ref = group[0]
    pts = list(own) + list(obst) + list(soft)
    pts += [(ref[0] + g[0], ref[1] + g[1]) for g in goals]
    x0, x1, y0, y1 = _window(pts, margin + 1)
    rel = [(c[0] - ref[0], c[1] - ref[1]) for c in group]
    rx0 = min(r[0] for r in rel)
    rx1 = max(r[0] for r in rel)
    ry0 = min(r[1] for r in rel)
    ry1 = max(r[1] for r in rel)
    # offset bounds so that the whole translated group stays in the window
    ox0, ox1 = x0 - (ref[0] + rx0), x1 - (ref[0] + rx1)
    oy0, oy1 = y0 - (ref[1] + ry0), y1 - (ref[1] + ry1)
    ring = {
        (c[0] + d[0], c[1] + d[1]) for c in group for d in NEIGHBOURS
    } - own

    def blocked(off: Cell) -> bool:
        for c in group:
            q = (c[0] + off[0], c[1] + off[1])
            if q in obst or (region is not None and q not in region):
                return True
        return False

    def near(off: Cell) -> int:
        return near_cost * sum((c[0] + off[0], c[1] + off[1]) in obst for c in ring)

    def soft_cost(off: Cell) -> int:
        return sum(soft.get((c[0] + off[0], c[1] + off[1]), 0) for c in group)

    goal_list = sorted(goals)
    many = len(goal_list) > 8

    def h(off: Cell) -> int:
        if many:
            return 0
        return STEP_COST * min(abs(off[0] - g[0]) + abs(off[1] - g[1]) for g in goal_list)

    start = (0, 0)
    if start in goals:
        return GroupPath((start,), 0)
    g_cost = {start: 0}
    parent: dict[Cell, Cell] = {}
    heap = [(h(start), h(start), start)]
    closed: set[Cell] = set()
    while heap:
        _, _, off = heapq.heappop(heap)
        if off in closed:
            continue
        if off in goals:
            path = [off]
            while path[-1] != start:
                path.append(parent[path[-1]])
            return GroupPath(tuple(reversed(path)), g_cost[off])
        closed.add(off)
        for d in NEIGHBOURS:
            nxt = (off[0] + d[0], off[1] + d[1])
            if nxt in closed or not (ox0 <= nxt[0] <= ox1 and oy0 <= nxt[1] <= oy1):
                continue
            if blocked(nxt):
                continue
            step = STEP_COST
            if soft:
                step += soft_cost(nxt)
            if near_cost and nxt not in goals:
                step += near(nxt)
            ng = g_cost[off] + step
            if ng < g_cost.get(nxt, 1 << 60):
                g_cost[nxt] = ng
                parent[nxt] = off
                hn = h(nxt)
                heapq.heappush(heap, (ng + hn, hn, nxt))
    return None


def unit_path(
    start: Cell, goal: Cell, obstacles: Collection[Cell], *, margin: int = 2,
    near_cost: int = NEAR_COST, region: CellRegion | None = None,
) -> GroupPath | None:
    """Cheapest path of a single unit from ``start`` to the cell ``goal`` (None if none)."""
    return group_astar(
        [start], obstacles, [(goal[0] - start[0], goal[1] - start[1])], margin=margin,
        near_cost=near_cost, region=region,
    )


def path_cells(ref: Cell, path: GroupPath) -> list[Cell]:
    """Cells visited by the group's reference cell ``ref`` along ``path``."""
    return [(ref[0] + o[0], ref[1] + o[1]) for o in path.offsets]


def swept_cells(group: Sequence[Cell], path: GroupPath) -> set[Cell]:
    """Every cell covered by the group at some position along ``path``."""
    return {(c[0] + o[0], c[1] + o[1]) for o in path.offsets for c in group}
