"""The self-reconfiguration planner: Algorithm 2 of the paper and its entry points.

:func:`plan` is a pure function over plain data: the current cell of every unit (the MARS may
already be split into several pieces), which units are faulty and their rotor efficiencies,
the target cell of every unit, and the weights. It returns a frozen :class:`Plan`: a sequence
of moves, each a rigid translation of a connected group of units along a 4-connected grid
path, tagged with the phase of Algorithm 2 it belongs to (``vmcs``, ``clearance``,
``transfer``, ``assembly``) and the CMs in transit and after it. :func:`plan_swarm` does the
same from a loaded swarm file, with the optimal target of :mod:`transformars.target`.

How the paper's open points are settled (the details are in :mod:`transformars.engine`):

- Normal units are interchangeable: the plan's ``target`` holds the final cell of each unit;
  its cells are the requested target cells and every faulty unit ends on its own target cell.
- Every faulty unit gets a VMCS (Algorithm 1, :mod:`transformars.vmcs`), even one already on
  its target cell; the units of a VMCS are never used as blockers or fillers afterwards, so
  the faulty unit always keeps a controllable subassembly around it.
- A candidate move is excluded, not penalised, when the moving group or any piece left
  behind or formed on landing that holds a faulty unit would have a CM at or below
  ``min_cm``; a faulty unit never moves without a normal unit.
- Waiting cells: ``W = P* \\ ((P n P*) u T)``; when W is empty or useless (at the start of a
  same-shape plan every target cell is occupied) blockers go to the nearest free cell next
  to the assembly or the target, outside ``P* u T``.
- Geofence (:class:`GridFence`, optional): every cell a unit visits, in transit, waiting or
  parked, has its centre at least ``margin`` (by default half a spacing plus the flight
  clearance) inside the fence, so that the trajectories, which may shift a path by the
  clearance plus 2 cm around other bodies, stay inside too. The units' start cells and the
  target cells only need their centre inside the fence (the units are there already, or must
  end there). A request that cannot be planned inside the fence raises
  :class:`~transformars.errors.InfeasibleError` naming the fence.
- Attempts: the engine runs with the faulty units in three orders (input order, farthest
  from the target first, reverse input order), each with the VMCS placement preferring the
  fewest construction moves and then the best CM, or the best CM first; attempts that would
  repeat an earlier one (the same order) are skipped, and they share one CM cache. Up to
  :data:`BEST_OF_MAX_UNITS` units every attempt runs and the plan returned is the one with
  the fewest steps, then the shortest path, then the highest lowest CM, then the highest
  mean CM (then the earlier attempt) among those that pass
  :func:`transformars.verify.verify_plan`; a larger MARS takes the first attempt whose plan
  passes. The choice depends on the input only, so the same input gives the same plan. For
  the default method a plan that fails verification is never returned: when every attempt
  fails, :class:`~transformars.errors.InfeasibleError` says why.

The baselines (``gandhi2020``, ``huang2025``) run on the same engine with the strategies of
:mod:`transformars.baselines`; their plans are returned even when they fail verification
(``verified`` False, ``violations`` listed), so that the comparison can show it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from transformars.errors import InfeasibleError, PlanTimeLimitError, UnsupportedError
from transformars.geofence import GridFence
from transformars.grid import Cell, components, is_connected
from transformars.model import PlannerParams, Swarm, UnitType
from transformars.placement_search import SearchLimits

__all__ = ["METHODS", "CLEARANCE_RULES", "BEST_OF_MAX_UNITS", "PLAN_TIME_LIMIT_S", "GridFence",
           "PlanStep", "VmcsInfo", "Plan", "plan", "plan_swarm"]

METHODS: tuple[str, ...] = ("transformars", "gandhi2020", "huang2025")
"""Planning methods: the paper's and the two baselines (refs [9] and [10])."""

CLEARANCE_RULES: tuple[str, ...] = ("relocation", "same-row")
"""Where blockers wait: the path-clearance relocation rule, or the same row outside."""

PLAN_VMCS_CHOICES: tuple[str, ...] = ("algorithm1", "fewest-moves")
"""How the VMCS are chosen (:func:`plan`'s ``vmcs_choice``)."""

_ATTEMPTS = 6

TIE_PLAN_MAX = 4
"""Most tied target placements besides the first that :func:`plan_swarm` plans each of."""

PLAN_TIME_LIMIT_S = 300.0
"""Default bound on :func:`plan_swarm`'s reconfiguration search, s: a 10x10 with nine dead
units plans in about a minute and a half here (README performance table)."""
"""Most tied target placements besides the first that :func:`plan_swarm` plans each of."""

BEST_OF_MAX_UNITS = 30
"""Up to this many units every attempt runs and the shortest verified plan is returned; a
larger MARS takes the first verified one (each attempt costs seconds there)."""


@dataclass(frozen=True)
class PlanStep:
    """One move of a plan.

    Attributes
    ----------
    kind : str
        ``"vmcs"``, ``"clearance"``, ``"transfer"`` or ``"assembly"``.
    units : tuple of str
        Ids of the moved units; the first one is the path's reference.
    path : tuple of (int, int)
        Cells visited by the first unit, consecutive ones 4-adjacent; the others translate
        with it.
    transit_cm : float or None
        Lowest CM while the group flies, over the group and the pieces left behind that hold
        a faulty unit; None when no piece holds one.
    cm : float or None
        System CM (eq. 4) after the step.
    """

    kind: str
    units: tuple[str, ...]
    path: tuple[Cell, ...]
    transit_cm: float | None
    cm: float | None

    @property
    def path_length(self) -> int:
        """Grid moves of this step."""
        return len(self.path) - 1


@dataclass(frozen=True)
class VmcsInfo:
    """The VMCS of one faulty unit: its id, the ids of the VMCS units and the VMCS's CM."""

    faulty: str
    units: tuple[str, ...]
    cm: float


@dataclass(frozen=True)
class Plan:
    """A reconfiguration plan (plain frozen data).

    Attributes
    ----------
    method : str
    ids : tuple of str
        Unit ids; every per-unit tuple below is in this order.
    initial_cells : tuple of (int, int)
    faulty : tuple of bool
    efficiency : tuple of tuple of float
        Effective rotor efficiencies.
    unit_type : UnitType
    params : PlannerParams
    clearance_rule : str
    requested_target : tuple of (int, int)
        The target cell of each unit as requested.
    target : tuple of (int, int)
        Final cell of each unit (normal units may swap target cells).
    initial_cm, target_cm : float or None
        System CM before the first step and of the target assembly.
    steps : tuple of PlanStep
    vmcs : tuple of VmcsInfo
    verified : bool
        Whether :func:`transformars.verify.verify_plan` accepted the plan.
    violations : tuple of str
        What verification found wrong (empty when verified).
    attempt : int
        Which planning attempt produced it (0 = the first).
    geofence : GridFence or None
        The fence the plan keeps to (None: none).
    vmcs_choice : str
        How the VMCS were placed (:data:`transformars.engine.VMCS_CHOICES`).
    """

    method: str
    ids: tuple[str, ...]
    initial_cells: tuple[Cell, ...]
    faulty: tuple[bool, ...]
    efficiency: tuple[tuple[float, ...], ...]
    unit_type: UnitType
    params: PlannerParams
    clearance_rule: str
    requested_target: tuple[Cell, ...]
    target: tuple[Cell, ...]
    initial_cm: float | None
    target_cm: float | None
    steps: tuple[PlanStep, ...]
    vmcs: tuple[VmcsInfo, ...] = ()
    verified: bool = False
    violations: tuple[str, ...] = ()
    attempt: int = 0
    geofence: GridFence | None = None
    vmcs_choice: str = "algorithm1"

    @property
    def path_length(self) -> int:
        """Sum of the steps' path lengths, grid moves."""
        return sum(s.path_length for s in self.steps)

    @property
    def min_cm(self) -> float | None:
        """Lowest transit or after-step CM (the initial CM when there is no step)."""
        if not self.steps:
            return self.initial_cm
        vals = [v for s in self.steps for v in (s.transit_cm, s.cm) if v is not None]
        return min(vals) if vals else None

    @property
    def mean_cm(self) -> float | None:
        """Mean of the after-step CMs (the initial CM when there is no step)."""
        if not self.steps:
            return self.initial_cm
        vals = [s.cm for s in self.steps if s.cm is not None]
        return float(np.mean(vals)) if vals else None

    @property
    def mean_cm_all_states(self) -> float | None:
        """The paper's mean: over the initial CM, every step's transit CM and every step's CM
        after it (None values, states without a faulty piece, left out)."""
        vals = [self.initial_cm] + [v for s in self.steps for v in (s.transit_cm, s.cm)]
        vals = [v for v in vals if v is not None]
        return float(np.mean(vals)) if vals else None

    @property
    def operations(self) -> int:
        """Disassembly and assembly operations, counted separately: each step detaches its
        group (1) and docks it (1), so two per step."""
        return 2 * len(self.steps)

    @property
    def metrics(self) -> dict:
        """``{"steps", "min_cm", "mean_cm", "path_length", "mean_cm_all_states",
        "operations"}``."""
        return {"steps": len(self.steps), "min_cm": self.min_cm, "mean_cm": self.mean_cm,
                "path_length": self.path_length,
                "mean_cm_all_states": self.mean_cm_all_states, "operations": self.operations}


def _norm_cells(cells: object, n: int | None, what: str) -> list[Cell]:
    arr = np.asarray(cells)
    if arr.size == 0 and n == 0:
        return []
    arr = arr.reshape(-1, 2)
    if not np.all(np.equal(np.mod(arr, 1), 0)):
        raise InfeasibleError(f"{what} must be integer grid cells")
    out = [(int(c[0]), int(c[1])) for c in arr]
    if n is not None and len(out) != n:
        raise InfeasibleError(f"{what} has {len(out)} cells, expected {n}")
    return out


def _check_inputs(cells: list[Cell], faulty: list[bool], eff: np.ndarray, ut: UnitType,
                  target: list[Cell], ids: list[str], mu: float) -> tuple[float | None,
                                                                           float | None]:
    from transformars.cm import controllability_margin

    n = len(cells)
    if n == 0:
        raise InfeasibleError("there are no units to plan for")
    if len(set(cells)) != n:
        raise InfeasibleError("two units share a cell")
    if len(set(target)) != n:
        raise InfeasibleError("two units share a target cell")
    if not is_connected(target):
        raise InfeasibleError("the target is not one 4-connected assembly")
    initial = []
    for comp in components(cells):
        if any(faulty[k] for k in comp):
            cm = float(controllability_margin([cells[k] for k in comp], eff[comp], ut))
            if cm <= mu:
                names = ", ".join(ids[k] for k in comp)
                raise InfeasibleError(
                    f"the assembly cannot hover as given: the piece [{names}] has CM "
                    f"{cm:.4f}, not above min_cm {mu}")
            initial.append(cm)
    initial_cm = min(initial) if initial else None
    target_cm = None
    if any(faulty):
        target_cm = float(controllability_margin(target, eff, ut))
        if target_cm <= mu:
            raise InfeasibleError(
                f"the target assembly cannot hover: its CM {target_cm:.4f} is not above "
                f"min_cm {mu}")
    return initial_cm, target_cm


def _reached(cells: list[Cell], faulty: list[bool], target: list[Cell]) -> bool:
    return set(cells) == set(target) and all(
        cells[k] == target[k] for k in range(len(cells)) if faulty[k])


def _preference(p: Plan) -> tuple:
    """Sort key of the attempts' plans: fewer steps, then a shorter path, then a higher lowest
    CM, then a higher mean CM, then the earlier attempt."""
    lo = p.min_cm if p.min_cm is not None else 0.0
    mean = p.mean_cm if p.mean_cm is not None else 0.0
    return (len(p.steps), p.path_length, -round(lo, 9), -round(mean, 9), p.attempt)


def _verified(p: Plan) -> Plan:
    from transformars.verify import verify_plan

    rep = verify_plan(p)
    return replace(p, verified=rep.ok, violations=rep.violations)


def plan(
    cells: np.ndarray | Sequence[Cell],
    faulty: Sequence[bool],
    efficiency: np.ndarray,
    unit_type: UnitType,
    target_cells: np.ndarray | Sequence[Cell],
    params: PlannerParams,
    *,
    ids: Sequence[str],
    method: str = "transformars",
    clearance_rule: str = "relocation",
    geofence: GridFence | None = None,
    shortest: bool = True,
    vmcs_choice: str = "algorithm1",
    time_limit_s: float | None = None,
) -> Plan:
    """Plan the reconfiguration of a MARS (Algorithm 2, or a baseline).

    Parameters
    ----------
    cells : array_like, shape (n, 2)
        Current cell of each unit; the units may form several pieces.
    faulty : sequence of bool, length n
    efficiency : array_like, shape (n, n_rotors)
        Effective rotor efficiencies (0 for a failed rotor).
    unit_type : UnitType
    target_cells : array_like, shape (n, 2)
        Target cell of each unit (faulty units must end there; normal units may swap).
    params : PlannerParams
        Weights c1, c2 of (5a) and ``min_cm``, the margin every faulty piece keeps.
    ids : sequence of str
        Unit ids, used in the steps.
    method : str
        One of :data:`METHODS`.
    clearance_rule : str
        One of :data:`CLEARANCE_RULES` (TransforMARS only).
    geofence : GridFence, optional
        Keep every cell a unit visits inside this fence (see the module docstring); None: no
        fence.
    shortest : bool
        Run every attempt and return the shortest verified plan (up to
        :data:`BEST_OF_MAX_UNITS` units); False: the first attempt whose plan verifies
        (faster, for re-planning in flight).
    vmcs_choice : str
        ``"algorithm1"`` (default) or ``"fewest-moves"`` (the VMCS placement with the fewest
        construction moves first, CM first in every other attempt; the faulty units on their
        target cells get a VMCS too), see :class:`transformars.engine.Strategy`.
        ``"algorithm1"`` runs stages until one gives a verified plan: (1) Algorithm 2 line
        6's attached subassembly when there is one, else Algorithm 1's best-CM VMCS, with no
        VMCS for a faulty unit already on its target cell (our reading, not the paper's
        text); (2) the same with a VMCS for those units too (they need one when the others'
        moves would split them off); (3) Algorithm 1's VMCS without line 6. TransforMARS
        only; the baselines keep their own rules.
    time_limit_s : float, optional
        Bound on the reconfiguration search, s (TransforMARS; None: unbounded). When it runs
        out, :class:`InfeasibleError` says so: no partial plan, so that a plan never depends
        on the machine's speed.

    Returns
    -------
    Plan
        For ``transformars`` always verified. A baseline's plan may have ``verified`` False.

    Raises
    ------
    InfeasibleError
        The assembly cannot hover as given, the target cannot hover, there are too few
        normal units for the VMCS, a start or target cell lies outside the geofence, or no
        attempt found a plan that passes verification (inside the geofence: the message
        names it).
    UnsupportedError
        A baseline was asked for input outside its limits (see :mod:`transformars.baselines`).
    """
    from transformars.astar import CellRegion
    from transformars.baselines import check_supported, strategy_for
    from transformars.engine import required_normals

    if method not in METHODS:
        raise InfeasibleError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if vmcs_choice not in PLAN_VMCS_CHOICES:
        raise InfeasibleError(f"unknown VMCS choice {vmcs_choice!r}; choose one of "
                              f"{', '.join(PLAN_VMCS_CHOICES)}")
    if clearance_rule not in CLEARANCE_RULES:
        raise InfeasibleError(f"unknown clearance rule {clearance_rule!r}; choose one of "
                              f"{', '.join(CLEARANCE_RULES)}")
    ids = [str(i) for i in ids]
    n = len(ids)
    if len(set(ids)) != n:
        raise InfeasibleError("unit ids must be unique")
    cur = _norm_cells(cells, n, "cells")
    tgt = _norm_cells(target_cells, n, "target_cells")
    fl = [bool(x) for x in faulty]
    if len(fl) != n:
        raise InfeasibleError(f"faulty has {len(fl)} entries, expected {n}")
    eff = np.asarray(efficiency, dtype=float).reshape(n, unit_type.n_rotors)
    mu = float(params.min_cm)
    region = None
    if geofence is not None:
        for what, cs in (("starts at", cur), ("has its target at", tgt)):
            for k, c in enumerate(cs):
                if not geofence.contains(c, 0.0):
                    x, y = geofence.centre(c)
                    raise InfeasibleError(
                        f"unit {ids[k]} {what} cell {list(c)} ({x:.3f}, {y:.3f}) m, outside "
                        f"{geofence.describe()}")
        region = CellRegion(geofence.box(),
                            frozenset(c for c in cur + tgt if not geofence.contains(c)))
    initial_cm, target_cm = _check_inputs(cur, fl, eff, unit_type, tgt, ids, mu)
    check_supported(method, cur, fl, tgt)
    base = Plan(
        method=method, ids=tuple(ids), initial_cells=tuple(cur), faulty=tuple(fl),
        efficiency=tuple(tuple(float(v) for v in row) for row in eff), unit_type=unit_type,
        params=params, clearance_rule=clearance_rule, requested_target=tuple(tgt),
        target=tuple(cur), initial_cm=initial_cm, target_cm=target_cm, steps=(),
        geofence=geofence, vmcs_choice=vmcs_choice,
    )
    if _reached(cur, fl, tgt):
        return _verified(base)
    base_strategy = strategy_for(method, clearance_rule)
    if base_strategy.enforce_safety and base_strategy.vmcs == "virtual":
        need = required_normals(eff, fl, unit_type, mu)
        n_normal = n - sum(fl)
        if sum(need) > n_normal:
            raise InfeasibleError(
                f"too few normal units for a VMCS: the {sum(fl)} faulty units need "
                f"{sum(need)} normal units ({'+'.join(map(str, need))}), the MARS has "
                f"{n_normal}")
    if method != "transformars":
        stages = [base_strategy]
    elif vmcs_choice == "fewest-moves":
        stages = [replace(base_strategy, vmcs_choice="fewest-moves")]
    else:
        stages = [replace(base_strategy, vmcs_choice="attached-first", vmcs_at_target=False),
                  replace(base_strategy, vmcs_choice="attached-first"),
                  replace(base_strategy, vmcs_choice="best-cm")]
    first_reason = None
    cache: dict[tuple, float] = {}  # CMs of pieces, shared by the attempts
    deadline = None if time_limit_s is None else time.monotonic() + float(time_limit_s)
    for strategy in stages:
        found, reason = _run_attempts(base, strategy, cur, fl, eff, unit_type, tgt, params,
                                      ids, target_cm, region, cache, shortest, deadline)
        if found is not None:
            return found
        first_reason = first_reason or reason
    where = "" if geofence is None else f" inside {geofence.describe()}"
    raise InfeasibleError(f"{method}: no safe reconfiguration found{where}: {first_reason}")


def _result_fields(res: object, ids: list[str]) -> dict:
    """``target``, ``steps`` and ``vmcs`` of a :class:`Plan` from an engine result."""
    steps = tuple(
        PlanStep(s.kind, tuple(ids[k] for k in s.units), s.path, s.transit_cm, s.cm)
        for s in res.steps)
    vm = tuple(VmcsInfo(ids[v.faulty], tuple(ids[k] for k in v.units), v.cm)
               for v in res.vmcs)
    return {"target": tuple(res.cells), "steps": steps, "vmcs": vm}


def _run_attempts(base: Plan, strategy: object, cur: list[Cell], fl: list[bool],
                  eff: np.ndarray, unit_type: UnitType, tgt: list[Cell],
                  params: PlannerParams, ids: list[str], target_cm: float | None,
                  region: object, cache: dict, shortest: bool,
                  deadline: float | None = None) -> tuple[Plan | None, str | None]:
    """The attempts of one stage; returns (the preferred verified plan or None, a reason).

    A baseline's single attempt is returned verified or not. Raises :class:`InfeasibleError`
    when ``deadline`` (:func:`time.monotonic`) passes.
    """
    from transformars.engine import PlanTimeout, Stuck, run_engine, variant_order

    n = len(ids)
    method = base.method
    if method == "huang2025":
        from transformars.huang2025 import plan_moves

        try:
            res, moved_target = plan_moves(cur, fl, eff, unit_type, tgt, params, region=region,
                                           cache=cache)
        except Stuck as exc:
            return None, str(exc)
        return _verified(replace(base, requested_target=tuple(moved_target),
                                 **_result_fields(res, ids))), None
    first_reason = None
    attempts = _ATTEMPTS if method == "transformars" else 1
    seen: set[tuple] = set()
    cands: list[Plan] = []
    for attempt in range(attempts):
        if cands and (n > BEST_OF_MAX_UNITS or not shortest):
            # a large MARS: the first plan that verifies
            cand = _verified(cands.pop(0))
            if cand.verified:
                return cand, None
            first_reason = first_reason or "; ".join(cand.violations[:3])
        parity = attempt % 2 if strategy.vmcs_choice == "fewest-moves" else 0
        sig = (variant_order(cur, fl, tgt, attempt), parity)
        if sig in seen:
            continue  # the same faulty-unit order and VMCS preference as an earlier attempt
        seen.add(sig)
        try:
            res = run_engine(cur, fl, eff, unit_type, tgt, params, strategy,
                             target_cm=target_cm, variant=attempt, region=region, cache=cache,
                             deadline=deadline)
        except PlanTimeout:
            raise PlanTimeLimitError(
                f"{method}: no plan within the planning time limit ({n} units, "
                f"{sum(fl)} faulty; give more time with --plan-time-limit)") from None
        except Stuck as exc:
            first_reason = first_reason or str(exc)
            continue
        cands.append(replace(base, attempt=attempt, **_result_fields(res, ids)))
    if method != "transformars" and cands:
        return _verified(cands[0]), None
    # the shortest plan that passes verification (verified in order of preference)
    for cand in sorted(cands, key=_preference):
        cand = _verified(cand)
        if cand.verified:
            return cand, None
        first_reason = first_reason or "; ".join(cand.violations[:3])
    return None, first_reason


def plan_swarm(
    swarm: Swarm,
    *,
    method: str = "transformars",
    c1: float | None = None,
    c2: float | None = None,
    min_cm: float | None = None,
    clearance_rule: str | None = None,
    geofence: GridFence | None = None,
    limits: SearchLimits | None = None,
    vmcs_choice: str = "algorithm1",
    plan_time_limit_s: float | None = PLAN_TIME_LIMIT_S,
) -> Plan:
    """Plan a loaded swarm file to its optimal target (:func:`transformars.target`).

    ``limits`` bounds the target search (default :class:`SearchLimits`: 5 s, 2 GiB); when
    it stops early the plan goes to the best placement found. ``plan_time_limit_s`` bounds
    the reconfiguration search that follows, over all tied placements (:func:`plan`; None:
    unbounded).

    Ties by plan quality: when up to :data:`TIE_PLAN_MAX` other placements have the same CM
    (within 1e-9) and the search listed them all, each is planned and the plan with the
    fewest steps, then the shortest path, wins (then the nearest placement). With more ties
    (or a search that could not list them: the MILP path, free shapes) the proxy decides:
    the placement nearest to the faulty units' current cells (total grid distance).

    The keyword arguments override the swarm file's ``planner`` section; ``clearance_rule``
    defaults to ``"relocation"``. ``geofence`` None (the default) keeps to the swarm file's
    ``flight.geofence`` when it has one (:meth:`GridFence.for_swarm`); to plan without a
    fence, give a swarm whose ``flight.geofence`` is None.
    """
    from transformars.target import target_candidates_for_swarm

    if swarm.independent:
        raise UnsupportedError(
            f"{swarm.path}: the units are independent vehicles (positions, no cells): they "
            "form no assembly to reconfigure; fly them with a script (flight.crazyswarm, "
            "`transformars run`)")
    params = swarm.planner
    params = PlannerParams(
        c1=params.c1 if c1 is None else float(c1),
        c2=params.c2 if c2 is None else float(c2),
        min_cm=params.min_cm if min_cm is None else float(min_cm),
    )
    targets, complete = target_candidates_for_swarm(swarm, limits=limits,
                                                    max_ties=TIE_PLAN_MAX)
    if not complete:
        targets = targets[:1]
    fence = geofence if geofence is not None else GridFence.for_swarm(swarm)
    t_end = None if plan_time_limit_s is None else time.monotonic() + float(plan_time_limit_s)
    best: Plan | None = None
    first_error: InfeasibleError | None = None
    for target in targets:
        try:
            p = plan(swarm.cells(), swarm.faulty_mask(), swarm.efficiencies(), swarm.unit_type,
                     target.cells, params, ids=swarm.ids, method=method,
                     clearance_rule=clearance_rule or "relocation", geofence=fence,
                     vmcs_choice=vmcs_choice,
                     time_limit_s=None if t_end is None else max(0.0, t_end - time.monotonic()))
        except PlanTimeLimitError:
            raise  # never a plan that depends on how far the clock let the ties go
        except InfeasibleError as exc:
            if len(targets) == 1:
                raise
            first_error = first_error or exc
            continue
        key = (not p.verified, len(p.steps), p.path_length)
        if best is None or key < (not best.verified, len(best.steps), best.path_length):
            best = p
    if best is None:
        raise first_error  # type: ignore[misc]
    return best
