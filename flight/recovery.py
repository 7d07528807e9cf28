"""In-flight recovery, the plain data and the pure parts: what a fault event says failed,
which pieces can still fly, the re-plan from where the swarm is, snapping bodies to the grid.

* :func:`fault_from_event`, :func:`merge_fault`, :func:`fault_signature`: what failed, and how
  it was told (the SITL's event, or a telemetry signature: :mod:`flight.detection`).
* :func:`assess_pieces`: the CM of every piece of the flying units under the new faults (a
  piece holding a faulty unit with CM <= 0 cannot be kept in the air).
* :func:`plan_recovery`: :func:`transformars.planner.plan` from the current cells (several
  pieces allowed) toward the requested shape (:func:`recovery_target_spec`), then the in-air
  trajectories (the driver dry-runs them before they are sent).
* :func:`snap_to_grid`: where bodies stopped between cells go.
* :class:`FleetState`, :class:`FaultRecord`: the values the flight driver
  (:mod:`flight.driver`) keeps and reports.
"""

from __future__ import annotations

import re
import time as _time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flight.detection import Signature
from flight.mission import FaultSpec
from flight.transport import TransportEvent

__all__ = [
    "FleetState",
    "PieceAssessment",
    "RecoveryPlan",
    "FaultRecord",
    "RECOVERY_DWELL_S",
    "fault_from_event",
    "fault_signature",
    "merge_fault",
    "as_fault",
    "unit_efficiency",
    "assess_pieces",
    "plan_recovery",
    "recovery_target_spec",
    "snap_to_grid",
    "warm_up",
]


# ---------------------------------------------------------------------------- plain data


@dataclass(frozen=True)
class FleetState:
    """Where the swarm is, as the planner sees it.

    Attributes
    ----------
    cells : dict of str to (int, int)
        Grid cell of every unit still flying.
    faults : dict of str to fault
        ``"none"``, ``"unit"`` or failed rotor indices, for every unit of the swarm.
    origin : (float, float, float)
        World position of cell (0, 0), m; its z is the ground.
    altitude : float
        Hover height (world z), m.
    shape : tuple of (int, int) or None
        The cells the assembly is meant to fill (the requested target, then the last plan's
        target): the target shape of a re-plan (None: the current cells).
    """

    cells: dict[str, tuple[int, int]]
    faults: dict[str, object]
    origin: tuple[float, float, float]
    altitude: float
    shape: tuple[tuple[int, int], ...] | None = None


@dataclass(frozen=True)
class PieceAssessment:
    """One piece of the flying units after a fault.

    Attributes
    ----------
    units : tuple of str
    cm : float or None
        Its CM with the current faults (None when it holds no faulty unit).
    controllable : bool
        False when it holds a faulty unit and its CM is not positive.
    """

    units: tuple[str, ...]
    cm: float | None
    controllable: bool


@dataclass(frozen=True)
class RecoveryPlan:
    """A re-plan from the current configuration, generated (not yet dry-run).

    Attributes
    ----------
    plan : transformars.planner.Plan
    plan_doc : dict
    tset : trajectories.trajectory_set.TrajectorySet or None
        None when the plan has no step (the assembly is already where it should be).
    plan_s, generate_s : float
        Wall seconds.
    """

    plan: Any
    plan_doc: dict
    tset: Any
    plan_s: float
    generate_s: float


@dataclass
class FaultRecord:
    """What happened on one fault (filled in as the recovery goes; see :meth:`to_dict`)."""

    unit: str
    fault: object
    t_fault: float
    t_detected: float
    mission_t: float
    phase: str
    signature: str = "simulator"
    decision: str = ""
    reason: str = ""
    landed_pieces: list[dict] = field(default_factory=list)
    plan_s: float | None = None
    generate_s: float | None = None
    validate_s: float | None = None
    compute_wall_s: float | None = None
    steps: int | None = None
    planned_min_cm: float | None = None
    measured_min_cm: float | None = None
    t_first_move: float | None = None
    t_end: float | None = None
    flight_time_s: float | None = None
    resumed: bool = False

    def to_dict(self) -> dict:
        """Plain JSON for REPORT.json."""
        def r(v: float | None) -> float | None:
            return None if v is None else round(float(v), 6)
        return {
            "unit": self.unit,
            "fault": self.fault if self.fault in ("unit", "none") else list(self.fault),
            "t_fault": r(self.t_fault), "t_detected": r(self.t_detected),
            "mission_t": r(self.mission_t), "phase": self.phase,
            "signature": self.signature,
            "detection_latency_s": r(self.t_detected - self.t_fault),
            "decision": self.decision, "reason": self.reason,
            "landed_pieces": self.landed_pieces,
            "plan_s": r(self.plan_s), "generate_s": r(self.generate_s),
            "validate_s": r(self.validate_s), "compute_wall_s": r(self.compute_wall_s),
            "steps": self.steps, "planned_min_cm": r(self.planned_min_cm),
            "measured_min_cm": r(self.measured_min_cm),
            "first_move_latency_s": (None if self.t_first_move is None
                                     else r(self.t_first_move - self.t_fault)),
            "flight_time_s": r(self.flight_time_s), "resumed": self.resumed,
        }


# ---------------------------------------------------------------------------- pure parts

RECOVERY_DWELL_S = 1.0
"""Hover between the moves of a recovery, s: the docks are commanded 0.3 s after arrival."""

_ROTORS = re.compile(r"rotors?\s+([0-9][0-9,\s]*)\s+failed")


def fault_from_event(ev: TransportEvent, known: Sequence[FaultSpec] = ()) -> tuple[str, object]:
    """The unit and fault a ``fault`` event reports: ``(unit, "unit" | rotor tuple)``.

    Uses the event's ``data`` (``fault`` key) when the transport gives it, else the SITL's
    text (``"u4: whole unit failed; ..."``, ``"u4: rotors 0, 1 failed; ..."``), else the
    injected fault of that unit closest in time; a fault that cannot be told is taken as the
    whole unit (the conservative choice).
    """
    unit = ev.units[0] if ev.units else ""
    data = dict(ev.data or {})
    if "fault" in data:
        f = data["fault"]
        return unit, "unit" if f == "unit" else tuple(int(r) for r in f)
    text = ev.detail or ""
    if "whole unit" in text:
        return unit, "unit"
    m = _ROTORS.search(text)
    if m:
        return unit, tuple(sorted(int(x) for x in re.findall(r"\d+", m.group(1))))
    mine = [f for f in known if f.unit == unit]
    if mine:
        return unit, min(mine, key=lambda f: abs(f.t - ev.t)).fault
    return unit, "unit"


def fault_signature(ev: TransportEvent) -> str:
    """How a fault event was detected (``simulator`` when the event does not say)."""
    return str((ev.data or {}).get("signature", Signature.SIMULATOR.value))


def as_fault(value: object) -> object:
    """A fault as ``"none"``, ``"unit"`` or a tuple of rotor indices (from None, a list or a
    tuple)."""
    if value in (None, "none", "unit"):
        return value or "none"
    return tuple(int(k) for k in value)


def merge_fault(old: object, new: object) -> object:
    """The fault of a unit after another one: a whole-unit fault wins, rotors add up."""
    from transformars.model import combine_faults

    return combine_faults(as_fault(old), as_fault(new))


def unit_efficiency(fault: object, base: Sequence[float] | None, n_rotors: int
                    ) -> tuple[float, ...]:
    """Per-rotor thrust efficiency of a unit after ``fault`` (``"none"``, ``"unit"`` or rotor
    indices, as a list or tuple), from its declared efficiencies ``base`` (None: all 1)."""
    from transformars.model import effective_efficiency

    f = fault if fault in ("none", "unit") else tuple(fault)
    return effective_efficiency(f, tuple(base) if base is not None else None, n_rotors)


def assess_pieces(cells: Mapping[str, tuple[int, int]], faults: Mapping[str, object],
                  unit_type: Any, *, base_efficiency: Mapping[str, Sequence[float]] | None = None
                  ) -> list[PieceAssessment]:
    """CM of every piece of the flying units under the current faults (pure).

    Parameters
    ----------
    cells : mapping of str to (int, int)
        The flying units' cells.
    faults : mapping of str to fault
        ``"none"``, ``"unit"`` or rotor indices per unit.
    unit_type : transformars.model.UnitType
    base_efficiency : mapping, optional
        Declared per-rotor efficiencies (before the faults).

    Returns
    -------
    list of PieceAssessment
        In the order of :func:`transformars.grid.components` over ``cells``.
    """
    from transformars.cm import controllability_margin
    from transformars.grid import components

    ids = list(cells)
    n = unit_type.n_rotors
    base = base_efficiency or {}
    eff = {u: unit_efficiency(faults.get(u, "none"), base.get(u), n) for u in ids}
    out = []
    for comp in components([tuple(cells[u]) for u in ids]):
        us = tuple(ids[k] for k in comp)
        if not any(faults.get(u, "none") != "none" or min(eff[u]) < 1 for u in us):
            out.append(PieceAssessment(us, None, True))
            continue
        cm = float(controllability_margin([cells[u] for u in us], np.array([eff[u] for u in us]),
                                          unit_type))
        out.append(PieceAssessment(us, cm, cm > 0.0))
    return out


def _sub_swarm(swarm: Any, state: FleetState, ids: Sequence[str]) -> Any:
    """The swarm restricted to ``ids``, at their current cells and with the current faults."""
    n = swarm.unit_type.n_rotors
    units = []
    for u in swarm.units:
        if u.id not in ids:
            continue
        f = state.faults.get(u.id, "none")
        fault = f if f in ("none", "unit") else tuple(f)
        units.append(replace(u, cell=tuple(state.cells[u.id]), fault=fault,
                             efficiency=unit_efficiency(fault, u.efficiency, n)))
    return replace(swarm, units=tuple(units), origin=tuple(state.origin))


def recovery_target_spec(requested: Any, state: FleetState, connected: bool) -> Any:
    """The target specification of a re-plan: toward the requested shape.

    ``free`` stays ``free`` (from the current cells); otherwise the shape the assembly is
    meant to fill (:attr:`FleetState.shape`: the requested target's cells, or the last plan's)
    when it has the flying units' number of cells; else, with units landed apart, the
    current cells when they form one piece (``same_shape``).

    Raises
    ------
    InfeasibleError
        Several pieces and no shape of their number known.
    """
    from transformars.errors import InfeasibleError

    if requested == "free":
        return "free"
    if state.shape is not None and len(state.shape) == len(state.cells):
        return [tuple(c) for c in state.shape]
    if connected:
        return "same_shape"
    raise InfeasibleError("the flying units form several pieces and no target shape of their "
                          "number is known")


def plan_recovery(swarm: Any, state: FleetState, *, min_cm: float | None = None,
                  concurrent: bool = False, shortest: bool = False) -> RecoveryPlan:
    """Re-plan the flying units from their current cells and faults toward the requested
    shape (:func:`recovery_target_spec`); generate the in-air trajectories.

    Parameters
    ----------
    swarm : transformars.model.Swarm
        The swarm file (unit type, planner weights, flight limits, geofence, ``target``).
    state : FleetState
        Where the units are (the planner accepts several pieces) and their faults.
    min_cm : float or None
        Margin of the plan (default: the swarm file's).
    concurrent : bool
        Fly non-conflicting steps together (the trajectory generator's concurrent mode).
    shortest : bool
        The planner's ``shortest``: run every attempt for the shortest plan; False (in
        flight, after a fault): the first attempt whose plan verifies, faster.

    Returns
    -------
    RecoveryPlan
        Its set is not dry-run yet: the driver validates it before it is sent.

    Raises
    ------
    InfeasibleError
        No controllable plan (too few normal units for the VMCS, a target that cannot
        hover, no safe sequence), or a hover height not above the ground (a fleet measured
        on the ground: nothing to re-plan from in the air): the message says why.
    """
    from transformars.errors import InfeasibleError

    if not state.altitude > state.origin[2]:
        raise InfeasibleError(f"the units are measured at z = {state.altitude:.3f} m, not above "
                              f"the ground at z = {state.origin[2]:.3f} m: no re-plan in the "
                              "air from there")
    from trajectories.generate import generate
    from transformars.geofence import GridFence
    from transformars.grid import is_connected
    from transformars.model import PlannerParams
    from transformars.plan_io import plan_document
    from transformars.planner import plan
    from transformars.target import optimal_target

    ids = [u.id for u in swarm.units if u.id in state.cells]
    sub = _sub_swarm(swarm, state, ids)
    params = sub.planner if min_cm is None else PlannerParams(sub.planner.c1, sub.planner.c2,
                                                              float(min_cm))
    w = _time.perf_counter()
    spec = recovery_target_spec(swarm.target, state,
                                is_connected([tuple(c) for c in sub.cells()]))
    target = optimal_target(sub.cells(), sub.efficiencies(), list(sub.faulty_mask()),
                            sub.unit_type, spec)
    # the planner keeps every visited cell inside the fence
    fence = GridFence.from_flight(sub.flight, state.origin[:2], sub.unit_type.spacing)
    pl = plan(sub.cells(), sub.faulty_mask(), sub.efficiencies(), sub.unit_type, target.cells,
              params, ids=sub.ids, shortest=shortest, geofence=fence)
    doc = plan_document(sub, pl)
    plan_s = _time.perf_counter() - w
    if not pl.steps:
        return RecoveryPlan(pl, doc, None, plan_s, 0.0)
    w = _time.perf_counter()
    tset = generate(doc, takeoff=False, land=False, origin=state.origin,
                    altitude=state.altitude, concurrent=concurrent, dwell=RECOVERY_DWELL_S,
                    source="recovery")
    return RecoveryPlan(pl, doc, tset, plan_s, _time.perf_counter() - w)


def warm_up() -> None:
    """Import the planning, generation and validation stack now (about 1 s on a loaded
    machine), so that the first fault does not pay for it."""
    import trajectories.generate  # noqa: F401
    import trajectories.validate  # noqa: F401
    import transformars.plan_io  # noqa: F401
    import transformars.planner  # noqa: F401
    import transformars.target  # noqa: F401
    from transformars import baselines, engine, verify, vmcs  # noqa: F401


def snap_to_grid(positions: Mapping[str, Sequence[float]], cells: Mapping[str, tuple[int, int]],
                 bodies: Mapping[str, int], origin: Sequence[float], spacing: float, *,
                 tolerance: float = 0.03) -> tuple[dict[str, tuple[int, int]],
                                                   list[tuple[int, float]],
                                                   tuple[float, float, float]]:
    """Grid cells for every body from measured positions, and the moves that get them there
    one body at a time without coming too close to another (pure).

    Each body (units sharing a body id) keeps its units' relative cells. The largest body
    (the lowest id among equals) defines the grid: the origin is shifted so that it sits
    exactly on its cells, and it does not move. Every other body within ``tolerance`` of grid
    cells stays too; the others, nearest to the grid first, each take the best of the four
    surrounding whole-cell translations (:func:`_grid_move`; the moves are flown one after
    the other).

    Parameters
    ----------
    positions : mapping of str to (x, y, z)
        Measured positions, m.
    cells : mapping of str to (int, int)
        The cells the units had (their offsets within a body are kept).
    bodies : mapping of str to int
        Body id of every unit.
    origin : (x, y, z)
        World position of cell (0, 0), m.
    spacing, tolerance : float
        m.

    Returns
    -------
    cells : dict of str to (int, int)
    moves : list of (body id, distance m)
        The bodies to move, in order.
    origin : (x, y, z)
        The grid origin, m (shifted onto the largest body).

    Raises
    ------
    InfeasibleError
        When a body has no free, reachable cells next to it.
    """
    from transformars.errors import InfeasibleError

    by_body: dict[int, list[str]] = {}
    for u in cells:
        by_body.setdefault(int(bodies.get(u, -1)), []).append(u)
    o = np.asarray(origin, dtype=float)[:2].copy()
    pos = {u: np.asarray(positions[u], dtype=float)[:2] for u in cells}

    def offsets() -> dict[int, np.ndarray]:
        return {b: np.mean([(pos[u] - o) / spacing - np.asarray(cells[u], dtype=float)
                            for u in us], axis=0) for b, us in by_body.items()}

    f = offsets()[min(by_body, key=lambda b: (-len(by_body[b]), sorted(by_body[b])))]
    o = o + (f - np.round(f)) * spacing  # the largest body sits exactly on its cells
    frac = offsets()
    out: dict[str, tuple[int, int]] = {}
    moves: list[tuple[int, float]] = []
    still = [b for b in by_body if np.linalg.norm(frac[b] - np.round(frac[b])) * spacing
             <= tolerance]
    for b in still:  # on the grid already
        k = np.round(frac[b]).astype(int)
        for u in by_body[b]:
            out[u] = (int(cells[u][0] + k[0]), int(cells[u][1] + k[1]))
    order = sorted((b for b in by_body if b not in still),
                   key=lambda b: np.linalg.norm(frac[b] - np.round(frac[b])))
    for b in order:
        us = by_body[b]
        chosen = _grid_move(us, frac[b], cells, pos, out, o, spacing)
        if chosen is None:
            raise InfeasibleError(
                f"the body of {', '.join(sorted(us))}, held off the grid, has no free cells "
                f"next to it that it can reach without coming too close to another body")
        k, new = chosen
        out.update(new)
        for u in us:  # later bodies are checked against where this one ends
            pos[u] = o + np.asarray(new[u], dtype=float) * spacing
        moves.append((b, float(np.hypot(frac[b][0] - k[0], frac[b][1] - k[1]) * spacing)))
    return out, moves, (float(o[0]), float(o[1]), float(np.asarray(origin, dtype=float)[2]))


def _grid_move(us: Sequence[str], d: np.ndarray, cells: Mapping[str, tuple[int, int]],
               pos: Mapping[str, np.ndarray], taken_by: Mapping[str, tuple[int, int]],
               o: np.ndarray, spacing: float) -> tuple[Any, dict] | None:
    """The whole-cell translation of one body (units ``us``, fractional grid offset ``d``)
    onto free cells whose straight path keeps the largest gap (up to 1.1 spacings) to every
    other unit, never closer than one spacing (less 1 cm) nor closer than it already is; the
    nearest among equal gaps. None when no translation will do."""
    need = spacing - 0.01
    cands = {(int(np.floor(d[0]) + a), int(np.floor(d[1]) + c)) for a in (0, 1)
             for c in (0, 1)}
    others = [u for u in cells if u not in us]
    taken = {taken_by[v] for v in others if v in taken_by}
    chosen, best = None, None
    for k in sorted(cands):
        new = {u: (int(cells[u][0] + k[0]), int(cells[u][1] + k[1])) for u in us}
        if taken & set(new.values()):
            continue
        ok, least = True, np.inf
        for u in us:
            goal = o + np.asarray(new[u], dtype=float) * spacing
            path = pos[u][None, :] + np.linspace(0, 1, 21)[:, None] * (goal - pos[u])[None]
            for v in others:
                gap = np.linalg.norm(path - pos[v][None, :], axis=1)
                least = min(least, float(np.min(gap)))
                # never closer than one spacing, nor closer than it already is
                if np.min(gap) < min(need, float(gap[0]) - 1e-9):
                    ok = False
            if not ok:
                break
        if ok:
            key = (-round(min(least, 1.1 * spacing), 3),
                   float(np.hypot(d[0] - k[0], d[1] - k[1])))
            if best is None or key < best:
                best, chosen = key, (k, new)
    return chosen
