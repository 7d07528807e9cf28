"""Separated transfer routes: where a moving group flies between the cells of its grid path.

A plan step moves a rigid group along a 4-connected path of cells. Flying through the cell
centres would graze every structure the group passes (a neighbour cell's centre is one
spacing ``w`` away, and the trajectories must keep ``w + clearance``). The route here treats the
group's reference unit as a point among discs: every unit ``q`` of another body and every group
offset ``o`` give a disc of radius ``R = w + clearance`` around ``q - o`` (the configuration-space
obstacle). Then:

1. Each path cell gets the smallest shift from ``{0, +-delta}^2`` (``delta = clearance + 2 margin``)
   that puts the reference at least ``R + margin`` from every disc centre ("clear"); a cell with
   no clear shift (a gap between two bodies, or a docked start or end) is flown through its
   centre.
2. Consecutive nodes are joined by straight segments. A segment is *free* when both ends are
   clear and the whole segment keeps ``R + margin / 2`` from every disc centre. Otherwise it is a
   *contact* segment, flown slowly between cell centres along one grid axis (the nodes next to
   it are moved back to their cell centres): the detach, the docking approach and any pass
   through a gap the plan could not avoid. Along such a segment no unit comes closer than ``w``
   to another body's unit (the cells are lattice points and the path cells are free).
3. Out-and-back excursions (backing off a cell only to return to its centre for a contact
   leg) are dropped, and runs of free segments are shortened by string pulling: a node
   connects straight to the farthest later node of the run that it reaches with a free
   segment.

Positions are in metres relative to the grid origin (cell (i, j) at ``(i w, j w)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Segment", "route", "point_distance", "segment_distance"]


@dataclass(frozen=True, eq=False)
class Segment:
    """A straight leg of a route.

    Attributes
    ----------
    start, end : ndarray, shape (2,)
        Reference positions, m (relative to the grid origin).
    contact : bool
        True for a slow contact leg (detach, docking approach, gap pass).
    """

    start: np.ndarray
    end: np.ndarray
    contact: bool

    @property
    def length(self) -> float:
        """Length, m."""
        return float(np.linalg.norm(self.end - self.start))


def point_distance(p: np.ndarray, centres: np.ndarray) -> float:
    """Distance (m) from point ``p`` (2,) to the nearest of ``centres`` (k, 2); inf if none."""
    if len(centres) == 0:
        return float("inf")
    return float(np.min(np.linalg.norm(centres - p, axis=1)))


def segment_distance(a: np.ndarray, b: np.ndarray, centres: np.ndarray) -> float:
    """Smallest distance (m) from the segment a-b to any of ``centres`` (k, 2); inf if none."""
    if len(centres) == 0:
        return float("inf")
    d = b - a
    L2 = float(d @ d)
    if L2 == 0.0:
        return point_distance(a, centres)
    t = np.clip((centres - a) @ d / L2, 0.0, 1.0)
    closest = a + t[:, None] * d
    return float(np.min(np.linalg.norm(centres - closest, axis=1)))


@dataclass
class _Node:
    pos: np.ndarray
    cell: int
    centre: bool


def route(
    path: Sequence[Sequence[int]], offsets: Sequence[Sequence[int]],
    obstacles: Sequence[Sequence[int]], spacing: float, clearance: float, *,
    margin: float = 0.01, bounds: tuple[Sequence[float], Sequence[float]] | None = None,
) -> tuple[Segment, ...]:
    """The legs flown by a group's reference unit along a grid path.

    Parameters
    ----------
    path : sequence of (int, int)
        Cells visited by the reference unit, consecutive cells 4-adjacent.
    offsets : sequence of (int, int)
        Cell offsets of every group unit from the reference (including (0, 0)).
    obstacles : sequence of (int, int)
        Cells of the units of other bodies (they hold still during the move).
    spacing : float
        Grid spacing w, m.
    clearance : float
        Gap to keep beyond one spacing, m.
    margin : float
        Extra room the free legs keep, m.
    bounds : ((xmin, ymin), (xmax, ymax)), optional
        Horizontal geofence relative to the grid origin, m: shifted positions stay inside.

    Returns
    -------
    tuple of Segment
        Consecutive legs from the start cell's centre to the end cell's centre; empty when the
        path has a single cell.
    """
    cells = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(cells) < 2:
        return ()
    offs = np.asarray(offsets, dtype=float).reshape(-1, 2)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 2)
    centres = (obs[:, None, :] - offs[None, :, :]).reshape(-1, 2) * spacing
    pts = cells * spacing
    R = spacing + clearance
    need = R + margin
    seg_need = R + margin / 2.0
    delta = min(clearance + 2.0 * margin, 0.45 * spacing)
    cands = [np.array(s, dtype=float) * delta for s in
             ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))]

    lo = hi = None
    if bounds is not None:
        lo, hi = np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float)

    def clear_pos(k: int) -> np.ndarray | None:
        for s in cands:
            q = pts[k] + s
            if lo is not None and (np.any(q < lo) or np.any(q > hi)):
                continue
            if point_distance(q, centres) >= need:
                return q
        return None

    nodes = [_Node(pts[0], 0, True)]
    for k in range(len(pts)):
        q = clear_pos(k)
        nodes.append(_Node(pts[k], k, True) if q is None else _Node(q, k, False))
    nodes.append(_Node(pts[-1], len(pts) - 1, True))

    def is_clear(n: _Node) -> bool:
        return point_distance(n.pos, centres) >= need

    def free(a: _Node, b: _Node) -> bool:
        return is_clear(a) and is_clear(b) and segment_distance(a.pos, b.pos, centres) >= seg_need

    # contact legs between different cells run centre to centre: pull their ends back
    expanded: list[_Node] = [nodes[0]]
    for b in nodes[1:]:
        a = expanded[-1]
        if np.allclose(a.pos, b.pos):
            continue
        if a.cell != b.cell and not free(a, b):
            if not a.centre:
                expanded.append(_Node(pts[a.cell], a.cell, True))
            if not b.centre:
                expanded.append(_Node(pts[b.cell], b.cell, True))
        expanded.append(b)
    dedup: list[_Node] = []
    for n in expanded:
        if dedup and np.allclose(n.pos, dedup[-1].pos):
            continue
        if len(dedup) >= 2 and np.allclose(n.pos, dedup[-2].pos):
            dedup.pop()  # an out-and-back excursion (back off, then return to the centre)
            continue
        dedup.append(n)

    # string pulling over runs of free legs
    legs: list[Segment] = []
    i = 0
    while i < len(dedup) - 1:
        if not free(dedup[i], dedup[i + 1]):
            legs.append(Segment(dedup[i].pos, dedup[i + 1].pos, True))
            i += 1
            continue
        j = i + 1
        while j + 1 < len(dedup) and free(dedup[j], dedup[j + 1]) and free(dedup[i], dedup[j + 1]):
            j += 1
        legs.append(Segment(dedup[i].pos, dedup[j].pos, False))
        i = j

    # merge collinear consecutive contact legs (a long gap is one slow pass)
    merged: list[Segment] = []
    for leg in legs:
        if merged and merged[-1].contact and leg.contact:
            prev = merged[-1]
            d1, d2 = prev.end - prev.start, leg.end - leg.start
            if abs(d1[0] * d2[1] - d1[1] * d2[0]) < 1e-12 and float(d1 @ d2) > 0:
                merged[-1] = Segment(prev.start, leg.end, True)
                continue
        merged.append(leg)
    return tuple(merged)
