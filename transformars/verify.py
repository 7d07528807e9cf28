"""Independent verification of a reconfiguration plan.

The check re-simulates the moves from the initial cells with nothing but the grid helpers and
:func:`transformars.cm.controllability_margin`; it does not trust the planner's bookkeeping
(reported CMs are recomputed and compared). A plan is valid when

- every step moves a non-empty set of distinct, existing units that forms one 4-connected
  group, along a path that starts at the first listed unit's cell and whose consecutive cells
  are 4-adjacent, and at every position of the path no cell of the translated group is held
  by a unit outside the group;
- a group holding a faulty unit also holds a normal unit;
- while the group flies, the group and every other piece (4-connected component of the
  units not in the group) that holds a faulty unit have a CM above ``min_cm``;
- after every step (and before the first) every subassembly holding a faulty unit does too;
- the reported ``transit_cm`` and ``cm`` of each step match the recomputed ones;
- the final cells equal the plan's ``target``, which covers the requested target cells with
  every faulty unit on its own requested cell;
- with a geofence (a plan's ``geofence``, a document's ``flight.geofence``), every cell a
  unit covers at any position of any path has its centre the fence's margin inside the
  fence (a document's margin is ``planner.geofence_margin``, else half a spacing plus
  ``flight.clearance``), except the start cells and the requested target cells, whose
  centres need only be inside it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from transformars.cm import controllability_margin
from transformars.geofence import GridFence
from transformars.grid import Cell, components, is_connected
from transformars.model import BUILTIN_UNIT_TYPES, UnitType

__all__ = ["VerificationReport", "verify_moves", "verify_plan", "unit_type_from_doc"]

_CM_TOL = 1e-6


@dataclass(frozen=True)
class VerificationReport:
    """Outcome of :func:`verify_plan`.

    Attributes
    ----------
    ok : bool
        True when there is no violation.
    violations : tuple of str
        One sentence per violation, naming the step (1-based) and the units.
    min_cm : float or None
        Lowest recomputed transit or after-step CM over the steps (the initial CM when the
        plan has no step); None when no piece ever holds a faulty unit.
    mean_cm : float or None
        Mean of the recomputed after-step CMs (the initial CM when there is no step).
    transit_cms, cms : tuple of (float or None)
        Recomputed CMs of each step.
    path_length : int
        Sum of the path lengths, grid moves.
    final_cells : tuple of (int, int)
        Cells after the last step, in the unit order.
    """

    ok: bool
    violations: tuple[str, ...]
    min_cm: float | None
    mean_cm: float | None
    transit_cms: tuple[float | None, ...]
    cms: tuple[float | None, ...]
    path_length: int
    final_cells: tuple[Cell, ...]

    @property
    def steps(self) -> int:
        """Number of steps."""
        return len(self.cms)


def _piece_cm(cells: Sequence[Cell], units: Sequence[int], eff: np.ndarray,
              unit_type: UnitType, memo: dict) -> float:
    """CM of one piece; ``memo`` holds pieces already seen at the same place."""
    key = tuple(sorted((cells[k], k) for k in units))
    if key not in memo:
        memo[key] = float(controllability_margin([cells[k] for k in units], eff[list(units)],
                                                 unit_type))
    return memo[key]


def _margins(cells: Sequence[Cell], idx: Sequence[int], faulty: Sequence[bool],
             eff: np.ndarray, unit_type: UnitType, memo: dict
             ) -> list[tuple[list[int], float]]:
    """(units, CM) of each component of the units ``idx`` that holds a faulty unit."""
    out = []
    for comp in components([cells[k] for k in idx]):
        units = [idx[m] for m in comp]
        if any(faulty[k] for k in units):
            out.append((units, _piece_cm(cells, units, eff, unit_type, memo)))
    return out


def verify_moves(
    cells: Sequence[Cell], faulty: Sequence[bool], efficiency: np.ndarray, unit_type: UnitType,
    steps: Sequence[tuple[Sequence[int], Sequence[Cell]]], final: Sequence[Cell],
    requested: Sequence[Cell], *, min_cm: float = 0.0, ids: Sequence[str] | None = None,
    reported: Sequence[tuple[float | None, float | None]] | None = None,
    geofence: GridFence | None = None,
) -> VerificationReport:
    """Re-simulate moves given as (unit indices, reference path) and check them.

    Parameters
    ----------
    cells : sequence of (int, int)
        Initial cell of each unit.
    faulty : sequence of bool
    efficiency : ndarray, shape (n, n_rotors)
    unit_type : UnitType
    steps : sequence of (unit indices, path)
        ``path`` is the cells visited by the first listed unit.
    final : sequence of (int, int)
        The cells the plan claims to reach, per unit.
    requested : sequence of (int, int)
        The requested target cell of each unit (normal units are interchangeable).
    min_cm : float
        Margin every faulty piece must exceed.
    ids : sequence of str, optional
        Names for the messages.
    reported : sequence of (transit_cm, cm), optional
        The plan's own figures, compared with the recomputed ones.
    geofence : GridFence, optional
        The fence every visited cell must keep to (see the module docstring).
    """
    n = len(cells)
    ids = [str(k) for k in range(n)] if ids is None else list(ids)
    eff = np.asarray(efficiency, dtype=float).reshape(n, -1)
    cur = [tuple(int(v) for v in c) for c in cells]
    viol: list[str] = []
    memo: dict = {}  # exact pieces (same units on the same cells) seen before
    transit_cms: list[float | None] = []
    cms: list[float | None] = []
    total = 0

    def name(units: Sequence[int]) -> str:
        return "[" + ", ".join(ids[k] for k in units) + "]"

    if len(set(cur)) != n:
        viol.append("initial state: two units share a cell")
    req = [tuple(int(v) for v in c) for c in requested]
    fixed = set(cur) | set(req)

    def outside(c: Cell) -> bool:
        if geofence is None:
            return False
        return not (geofence.contains(c) or (c in fixed and geofence.contains(c, 0.0)))

    def fence_msg(k: int, c: Cell) -> str:
        if geofence is None:
            return ""
        x, y = geofence.centre(c)
        return (f"unit {ids[k]} at cell {list(c)} ({x:.3f}, {y:.3f}) m is outside "
                f"{geofence.describe()}")

    for k, c in enumerate(cur):
        if outside(c):
            viol.append(f"initial state: {fence_msg(k, c)}")
    initial = _margins(cur, list(range(n)), faulty, eff, unit_type, memo)
    for units, cm in initial:
        if cm <= min_cm:
            viol.append(f"initial state: piece {name(units)} has CM {cm:.4f} <= {min_cm}")
    initial_cm = min((cm for _, cm in initial), default=None)
    for s, (units, path) in enumerate(steps, start=1):
        units = [int(k) for k in units]
        path = [tuple(int(v) for v in c) for c in path]
        where = f"step {s}"
        if not units or len(set(units)) != len(units) or any(not 0 <= k < n for k in units):
            viol.append(f"{where}: the moved units {units} are empty, repeated or unknown")
            transit_cms.append(None)
            cms.append(None)
            continue
        if not path or path[0] != cur[units[0]]:
            viol.append(f"{where}: the path does not start at the cell of {ids[units[0]]}")
            transit_cms.append(None)
            cms.append(None)
            continue
        group_cells = [cur[k] for k in units]
        if not is_connected(group_cells):
            viol.append(f"{where}: the group {name(units)} is not one connected piece")
        if any(faulty[k] for k in units) and all(faulty[k] for k in units):
            viol.append(f"{where}: faulty units {name(units)} move without a normal unit")
        gset = set(units)
        others = {cur[k] for k in range(n) if k not in gset}
        for a, b in zip(path, path[1:]):
            if abs(a[0] - b[0]) + abs(a[1] - b[1]) != 1:
                viol.append(f"{where}: path cells {list(a)} and {list(b)} are not 4-adjacent")
                break
        for p in path:
            off = (p[0] - path[0][0], p[1] - path[0][1])
            hit = [(c[0] + off[0], c[1] + off[1]) for c in group_cells]
            if any(h in others for h in hit):
                viol.append(f"{where}: the group {name(units)} collides at path cell {list(p)}")
                break
        for p in path:
            off = (p[0] - path[0][0], p[1] - path[0][1])
            bad = [(k, (cur[k][0] + off[0], cur[k][1] + off[1])) for k in units
                   if outside((cur[k][0] + off[0], cur[k][1] + off[1]))]
            if bad:
                viol.append(f"{where}: {fence_msg(*bad[0])}")
                break
        total += len(path) - 1
        rest = [k for k in range(n) if k not in gset]
        pieces = _margins(cur, rest, faulty, eff, unit_type, memo) if rest else []
        if any(faulty[k] for k in units):
            pieces.append((units, _piece_cm(cur, units, eff, unit_type, memo)))
        transit = min((cm for _, cm in pieces), default=None)
        for pu, cm in pieces:
            if cm <= min_cm:
                viol.append(f"{where}: in transit, piece {name(pu)} has CM {cm:.4f} <= {min_cm}")
        off = (path[-1][0] - path[0][0], path[-1][1] - path[0][1])
        for k in units:
            cur[k] = (cur[k][0] + off[0], cur[k][1] + off[1])
        if len(set(cur)) != n:
            viol.append(f"{where}: the group {name(units)} lands on an occupied cell")
        after_pieces = _margins(cur, list(range(n)), faulty, eff, unit_type, memo)
        after = min((cm for _, cm in after_pieces), default=None)
        for pu, cm in after_pieces:
            if cm <= min_cm:
                viol.append(f"{where}: after the step, piece {name(pu)} has CM {cm:.4f} "
                            f"<= {min_cm}")
        if reported is not None and s - 1 < len(reported):
            for label, mine, theirs in (("transit_cm", transit, reported[s - 1][0]),
                                        ("cm", after, reported[s - 1][1])):
                if (mine is None) != (theirs is None) or (
                        mine is not None and abs(mine - float(theirs)) > _CM_TOL):
                    viol.append(f"{where}: reported {label} {theirs} but recomputed {mine}")
        transit_cms.append(transit)
        cms.append(after)
    final = [tuple(int(v) for v in c) for c in final]
    if cur != final:
        wrong = [ids[k] for k in range(n) if cur[k] != final[k]]
        viol.append(f"final state: units {wrong} are not on their plan target cells")
    if set(final) != set(req):
        viol.append("final state: the plan target does not cover the requested target cells")
    bad_f = [ids[k] for k in range(n) if faulty[k] and final[k] != req[k]]
    if bad_f:
        viol.append(f"final state: faulty units {bad_f} are not on their target cells")
    values = [v for pair in zip(transit_cms, cms) for v in pair if v is not None]
    if steps:
        min_v = min(values) if values else None
        mean_vals = [v for v in cms if v is not None]
        mean_v = float(np.mean(mean_vals)) if mean_vals else None
    else:
        min_v = mean_v = initial_cm
    return VerificationReport(not viol, tuple(viol), min_v, mean_v, tuple(transit_cms),
                              tuple(cms), total, tuple(cur))


def unit_type_from_doc(doc: Mapping[str, Any]) -> UnitType:
    """The unit type of a PLAN.json document (``unit_type_params`` first, else built-in)."""
    params = doc.get("unit_type_params")
    if isinstance(params, Mapping):
        return UnitType(
            name=str(params["name"]), mass=float(params["mass"]),
            spacing=float(params["spacing"]), arm_length=float(params["arm_length"]),
            rotor_angles_deg=tuple(float(v) for v in params["rotor_angles_deg"]),
            rotor_spins=tuple(int(v) for v in params["rotor_spins"]),
            max_rotor_thrust=float(params["max_rotor_thrust"]),
            yaw_torque_coeff=float(params["yaw_torque_coeff"]),
            gravity=float(params.get("gravity", 9.8)),
            inertia=(None if params.get("inertia") is None
                     else tuple(float(v) for v in params["inertia"])),
            motor_time_constant=float(params.get("motor_time_constant",
                                                 UnitType.motor_time_constant)),
        )
    return BUILTIN_UNIT_TYPES[str(doc["unit_type"])]


def verify_plan(plan_or_doc: Any, *, unit_type: UnitType | None = None,
                min_cm: float | None = None) -> VerificationReport:
    """Verify a :class:`transformars.planner.Plan` or a PLAN.json document (a dict).

    Parameters
    ----------
    plan_or_doc : Plan or dict
        The plan. A document must hold ``units`` (with ``cell`` and ``efficiency``),
        ``target``, ``steps`` and, for the requested cells, ``requested_target`` (the plan's
        ``target`` is used when absent).
    unit_type : UnitType, optional
        Overrides the plan's unit type.
    min_cm : float, optional
        Overrides the plan's margin (``planner.min_cm`` of a document, default 0).

    Returns
    -------
    VerificationReport

    Raises
    ------
    transformars.plan_io.PlanFileError
        When a document lacks a key or holds a malformed one.
    """
    if isinstance(plan_or_doc, Mapping):
        from transformars.plan_io import validate_document

        doc = plan_or_doc
        validate_document(doc)
        ids = list(doc.get("ids") or list(doc["units"]))
        units = doc["units"]
        cells = [tuple(units[i]["cell"]) for i in ids]
        ut = unit_type or unit_type_from_doc(doc)
        eff = np.array([units[i].get("efficiency", [1.0] * ut.n_rotors) for i in ids],
                       dtype=float)
        faulty = [bool(units[i].get("faulty", any(e < 1.0 for e in eff[k])))
                  for k, i in enumerate(ids)]
        pos = {i: k for k, i in enumerate(ids)}
        steps = [([pos[u] for u in st["units"]], [tuple(c) for c in st["path"]])
                 for st in doc["steps"]]
        reported = [(st.get("transit_cm"), st.get("cm")) for st in doc["steps"]]
        final = [tuple(doc["target"][i]) for i in ids]
        req_map = doc.get("requested_target") or doc["target"]
        requested = [tuple(req_map[i]) for i in ids]
        mu = min_cm if min_cm is not None else float(
            (doc.get("planner") or {}).get("min_cm", 0.0))
        fence = _doc_fence(doc)
    else:
        p = plan_or_doc
        ids = list(p.ids)
        cells = list(p.initial_cells)
        ut = unit_type or p.unit_type
        eff = np.asarray(p.efficiency, dtype=float)
        faulty = list(p.faulty)
        pos = {i: k for k, i in enumerate(ids)}
        steps = [([pos[u] for u in st.units], list(st.path)) for st in p.steps]
        reported = [(st.transit_cm, st.cm) for st in p.steps]
        final = list(p.target)
        requested = list(p.requested_target)
        mu = min_cm if min_cm is not None else p.params.min_cm
        fence = getattr(p, "geofence", None)
    return verify_moves(cells, faulty, eff, ut, steps, final, requested, min_cm=mu, ids=ids,
                        reported=reported, geofence=fence)


def _doc_fence(doc: Mapping[str, Any]) -> GridFence | None:
    """The geofence of a PLAN.json document on its grid (None without one)."""
    from transformars.plan_io import PlanFileError

    flight = doc.get("flight") or {}
    fence = flight.get("geofence")
    if fence is None:
        return None
    try:
        lo, hi = fence
        spacing = float(doc["spacing"])
        origin = doc.get("origin") or (0.0, 0.0, 0.0)
        margin = (doc.get("planner") or {}).get("geofence_margin")
        if margin is None:
            margin = 0.5 * spacing + float(flight.get("clearance", 0.0))
        return GridFence((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])),
                         (float(origin[0]), float(origin[1])), spacing, float(margin))
    except (TypeError, ValueError, IndexError) as exc:
        raise PlanFileError("<plan>", "flight.geofence",
                            f"must be [[xmin, ymin, zmin], [xmax, ymax, zmax]] ({exc})") from None
