"""Ref [10]'s reconfiguration (Huang et al., ICRA 2025), as its public code does it.

Read from RuiHuangNUS/MARS-Reconfig (``Algorithm/single_arrangement.py``, the "full
disassembly" sequence, and ``quadrotor_graph.py``); re-implemented here on our grid, not
copied. The choices reproduced:

1. *Translated target.* The target is translated so that the faulty unit's target cell is
   its current cell: the faulty unit never flies (a same-shape target translated has the
   same CM).
2. *What stays.* Breadth-first from the faulty unit over docked neighbours, every unit
   whose cell is also a cell of the translated target stays where it is (the connected
   part of the overlap that holds the faulty unit).
3. *Single-unit moves.* Every other unit moves once, alone: a detach followed by an attach.
4. *Detach rule.* Only a unit with fewer than three docked neighbours may detach; among
   those, the one that leaves the highest CM of all the other units taken as one assembly
   (ref [10]'s code evaluates the remaining cells as one body) is detached, and only when
   that CM is positive (above ``min_cm``).
5. *Attach rule.* Among the vacant translated-target cells next to an occupied cell, the
   one where the unit gives the highest CM of the assembled part (the units that stayed and
   those already placed, plus this one) is taken, again only above ``min_cm``.

Ref [10] flies predefined trajectories; we give each move the A* path of the single unit
around the others (:mod:`transformars.astar`), so that the plan can be verified like any
other. The CMs reported per step are the true system CMs of the state (eq. 4), which the
verification recomputes; ref [10]'s choice metrics above are used only to choose.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from transformars.astar import CellRegion
from transformars.cm import controllability_margin
from transformars.engine import EngineResult, Stuck, VmcsRecord, World
from transformars.grid import NEIGHBOURS, Cell
from transformars.model import PlannerParams, UnitType

__all__ = ["translated_target", "plan_moves"]


def translated_target(cells: Sequence[Cell], faulty: Sequence[bool],
                      target: Sequence[Cell]) -> list[Cell]:
    """The target translated so that the (single) faulty unit's target is its current cell."""
    f = next(k for k, x in enumerate(faulty) if x)
    di, dj = cells[f][0] - target[f][0], cells[f][1] - target[f][1]
    return [(c[0] + di, c[1] + dj) for c in target]


def _docked(occ: dict[Cell, int], c: Cell) -> int:
    return sum((c[0] + d[0], c[1] + d[1]) in occ for d in NEIGHBOURS)


def plan_moves(
    cells: Sequence[Cell], faulty: Sequence[bool], efficiency: np.ndarray, unit_type: UnitType,
    target: Sequence[Cell], params: PlannerParams, *, region: CellRegion | None = None,
    cache: dict[tuple, float] | None = None,
) -> tuple[EngineResult, list[Cell]]:
    """Ref [10]'s sequence to ``target`` (translated); returns (the moves, the translated target).

    Raises
    ------
    Stuck
        No unit may detach or attach with a positive CM, or no path exists (the message
        says which).
    """
    cur = [tuple(int(v) for v in c) for c in cells]
    fl = [bool(x) for x in faulty]
    eff = np.asarray(efficiency, dtype=float)
    tgt = translated_target(cur, fl, target)
    w = World(list(cur), fl, eff, unit_type, params.min_cm, True, region=region,
              cache={} if cache is None else cache)
    f = next(k for k, x in enumerate(fl) if x)
    tset = set(tgt)
    if region is not None and any(c not in region for c in tset):
        raise Stuck("ref [10]'s translated target leaves the geofence")
    # 2. what stays: the part of the overlap connected to the faulty unit
    stay = {f}
    todo = [f]
    while todo:
        k = todo.pop()
        for d in NEIGHBOURS:
            c = (w.cells[k][0] + d[0], w.cells[k][1] + d[1])
            j = w.occ.get(c)
            if j is not None and j not in stay and c in tset:
                stay.add(j)
                todo.append(j)
    placed: list[int] = sorted(stay)
    detaching = [k for k in range(w.n) if k not in stay]
    vacant = tset - {w.cells[k] for k in stay}
    eta = eff.reshape(w.n, -1)

    def cm_of(idxs: Sequence[int], cells_of: Sequence[Cell]) -> float:
        return float(controllability_margin(np.array(cells_of), eta[list(idxs)], unit_type))

    while detaching:
        # 4. detach: fewer than three docked neighbours, highest CM of the others
        best_k, best_cm = None, params.min_cm
        for k in detaching:
            if _docked(w.occ, w.cells[k]) >= 3:
                continue
            others = [j for j in range(w.n) if j != k]
            v = cm_of(others, [w.cells[j] for j in others])
            if v > best_cm:
                best_k, best_cm = k, v
        if best_k is None:
            raise Stuck("ref [10]: no unit with fewer than three docked neighbours leaves "
                        "a controllable assembly")
        k = best_k
        # 5. attach: vacant target cell next to an occupied one, highest CM of the assembled
        occ_others = {c for c, j in w.occ.items() if j != k}
        best_c, best_cm = None, params.min_cm
        for c in sorted(vacant):
            if _docked({o: 0 for o in occ_others}, c) == 0:
                continue
            idxs = placed + [k]
            v = cm_of(idxs, [w.cells[j] for j in placed] + [c])
            if v > best_cm:
                best_c, best_cm = c, v
        if best_c is None:
            raise Stuck("ref [10]: no vacant target cell next to the assembly gives a "
                        "controllable assembly")
        off = (best_c[0] - w.cells[k][0], best_c[1] - w.cells[k][1])
        path = w.path_for([k], {off})
        if path is None:
            raise Stuck(f"ref [10]: no path for unit #{k} to {list(best_c)}")
        transit, after = w.assess([k], off)
        w.apply("assembly", [k], path, transit, after)
        detaching.remove(k)
        vacant.discard(best_c)
        placed.append(k)
    stay_units = tuple([f] + sorted(stay - {f}))
    rec = VmcsRecord(f, stay_units, cm_of(stay_units, [cur[j] for j in stay_units]))
    return EngineResult(w.steps, [rec], list(w.cells)), tgt
