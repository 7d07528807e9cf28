"""Plan to trajectories: one piecewise polynomial per unit on one clock.

The flight, for a PLAN.json document (issue 3's format):

1. **Take-off** of the whole assembly: every unit rises together from the ground (z = the
   origin's z) at its initial cell to ``flight.altitude`` (world z), one ruckig profile.
2. For every plan step, in order: the moving group's reference unit flies the legs of
   :func:`trajectories.routes.route` (detach = back off from the structure, transfer along the
   grid path one clearance away from what it passes, docking approach, attach), each leg a
   ruckig rest-to-rest motion; contact legs (detach, approach, gap passes) use the limits
   times ``contact_factor``. Every unit of the group flies the same pieces offset by its fixed
   position in the group; every other unit holds. ``dwell`` seconds of hover separate moves.
3. **Landing** of the whole final assembly, the take-off profile in reverse.

With ``concurrent=True`` a step may start while earlier ones fly (steps start in plan order;
each is tried at the end of every earlier step, plus ``dwell``, from the earliest), when (a) it
shares no unit with them, none of them docks onto a unit it moves, and it does not start docked
to a unit one of them brings; (b) sampled at 50 Hz, its group keeps ``spacing + clearance + 5
mm`` from every earlier group for as long as that one still flies (holding its end pose if it
is done first). Its route was made for the earlier steps' end positions, so once they have
landed in place nothing changes for it; a step that needs an earlier one in place (it docks to
it, or flies through the cells it leaves) fails (b) until then. And (c) for every interval of
the new schedule, every flying group and every piece left standing that holds a faulty unit
keeps a CM above ``min_cm`` (the plan verification's rules, with
:func:`transformars.cm.controllability_margin`). Otherwise the step waits for the next end; at
the latest it starts where the sequential order would. The validator then checks the result
like any other.

A move whose pieces would not fit one half of the Crazyflie trajectory memory is refitted
with fewer, longer 7th-order pieces within 1 mm of the ruckig profile and within the limits
(:func:`trajectories.profiles.fit_pieces`); what still does not fit is split into several
uploads (:func:`trajectories.uploads.split_uploads`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from trajectories.pieces import Piece, PiecewisePolynomial, hold_piece, offset_piece
from trajectories.profiles import Limits, fit_pieces, rest_to_rest
from trajectories.routes import Segment, route, segment_distance
from trajectories.trajectory_set import TrajectorySet
from trajectories.uploads import MEMORY_BYTES, pieces_per_half, split_uploads
from transformars.errors import InfeasibleError, SwarmFileError, UnsupportedError
from transformars.grid import components
from transformars.model import BUILTIN_UNIT_TYPES, UnitType, effective_efficiency

__all__ = ["generate", "generate_mission_legs", "PlanSpec", "parse_plan", "FORMAT"]

FORMAT = "transformars-trajectories/1"
"""Value of the manifest's ``format`` key."""

_EPS = 1e-9


@dataclass(frozen=True)
class PlanSpec:
    """The parts of a PLAN.json document the generator uses (validated, plain values)."""

    ids: tuple[str, ...]
    initial: dict[str, tuple[int, int]]
    target: dict[str, tuple[int, int]]
    faults: dict[str, object]
    efficiency: dict[str, tuple[float, ...] | None]
    steps: tuple[dict, ...]
    spacing: float
    origin: tuple[float, float, float]
    altitude: float
    limits: Limits
    clearance: float
    geofence: list | None
    unit_type_name: str
    unit_type: UnitType | None
    min_cm: float
    method: str
    verified: bool | None


def _bad(source: str, field: str, message: str) -> SwarmFileError:
    return SwarmFileError(source, None, field, message)


def _cell(value: object, source: str, field: str) -> tuple[int, int]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise _bad(source, field, f"must be a cell [i, j] of two integers, got {value!r}")
    return (int(value[0]), int(value[1]))


def _number(d: Mapping, key: str, source: str, field: str, default: float | None = None,
            positive: bool = True) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise _bad(source, f"{field}.{key}", f"must be a number, got {v!r}")
    if positive and v <= 0:
        raise _bad(source, f"{field}.{key}", f"must be positive, got {v!r}")
    return float(v)


def _unit_type(doc: Mapping) -> tuple[str, UnitType | None]:
    ut = doc.get("unit_type", "mars_quad")
    params = doc.get("unit_type_params")
    if isinstance(params, Mapping):
        ut = params
    if isinstance(ut, Mapping):
        try:
            t = UnitType(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in ut.items()})
        except TypeError:
            return str(ut.get("name", "custom")), None
        return t.name, t
    return str(ut), BUILTIN_UNIT_TYPES.get(str(ut))


def parse_plan(doc: Mapping, source: str = "<plan>") -> PlanSpec:
    """Check a PLAN.json document and extract what the generator needs.

    Raises
    ------
    SwarmFileError
        Naming the field that is missing or malformed.
    """
    if not isinstance(doc, Mapping):
        raise _bad(source, "plan", "must be a JSON object")
    units = doc.get("units")
    if not isinstance(units, Mapping) or not units:
        raise _bad(source, "units", "must map unit ids to {cell, fault}")
    ids = tuple(str(u) for u in units)
    initial, faults, eff = {}, {}, {}
    for uid, entry in units.items():
        if not isinstance(entry, Mapping):
            raise _bad(source, f"units.{uid}", "must be an object with a cell")
        initial[str(uid)] = _cell(entry.get("cell"), source, f"units.{uid}.cell")
        f = entry.get("fault", "none")
        faults[str(uid)] = tuple(f) if isinstance(f, list) else f
        e = entry.get("efficiency")
        eff[str(uid)] = tuple(float(x) for x in e) if isinstance(e, list) else None
    if len(set(initial.values())) != len(initial):
        raise _bad(source, "units", "two units share a cell")
    tgt = doc.get("target")
    if not isinstance(tgt, Mapping):
        raise _bad(source, "target", "must map every unit id to its target cell")
    target = {}
    for uid in ids:
        if uid not in tgt:
            raise _bad(source, f"target.{uid}", "missing target cell")
        target[uid] = _cell(tgt[uid], source, f"target.{uid}")
    flight = doc.get("flight", {})
    if not isinstance(flight, Mapping):
        raise _bad(source, "flight", "must be an object")
    limits = Limits(
        _number(flight, "max_velocity", source, "flight", 0.5),
        _number(flight, "max_acceleration", source, "flight", 1.0),
        _number(flight, "max_jerk", source, "flight", 2.0),
    )
    steps = doc.get("steps", [])
    if not isinstance(steps, list):
        raise _bad(source, "steps", "must be a list")
    clean = []
    for k, s in enumerate(steps):
        if not isinstance(s, Mapping):
            raise _bad(source, f"steps[{k}]", "must be an object")
        us = s.get("units")
        if not isinstance(us, list) or not us or any(str(u) not in initial for u in us):
            raise _bad(source, f"steps[{k}].units", f"must list known unit ids, got {us!r}")
        if len(set(us)) != len(us):
            raise _bad(source, f"steps[{k}].units", "lists a unit twice")
        path = s.get("path")
        if not isinstance(path, list) or not path:
            raise _bad(source, f"steps[{k}].path", "must be a non-empty list of cells")
        cells = [_cell(c, source, f"steps[{k}].path[{m}]") for m, c in enumerate(path)]
        for m in range(1, len(cells)):
            if abs(cells[m][0] - cells[m - 1][0]) + abs(cells[m][1] - cells[m - 1][1]) != 1:
                raise _bad(source, f"steps[{k}].path[{m}]",
                           f"{list(cells[m])} is not 4-adjacent to {list(cells[m - 1])}")
        clean.append({"kind": str(s.get("kind", "move")), "units": [str(u) for u in us],
                      "path": cells, "transit_cm": s.get("transit_cm"), "cm": s.get("cm")})
    spacing_default = None
    name, ut = _unit_type(doc)
    if ut is not None:
        spacing_default = ut.spacing
    spacing = _number(doc, "spacing", source, "plan", spacing_default)
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    if (not isinstance(origin, list) or len(origin) != 3
            or not all(isinstance(v, (int, float)) for v in origin)):
        raise _bad(source, "origin", f"must be [x, y, z] in m, got {origin!r}")
    planner = doc.get("planner", {}) if isinstance(doc.get("planner"), Mapping) else {}
    min_cm = float(planner.get("min_cm", doc.get("min_cm", 0.0)) or 0.0)
    fence = flight.get("geofence")
    if fence is not None and (not isinstance(fence, list) or len(fence) != 2):
        raise _bad(source, "flight.geofence", "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    altitude = _number(flight, "altitude", source, "flight", 1.0)
    if altitude <= float(origin[2]):
        raise _bad(source, "flight.altitude", f"{altitude} m is not above the ground "
                   f"(origin z = {origin[2]} m)")
    return PlanSpec(
        ids=ids, initial=initial, target=target, faults=faults, efficiency=eff,
        steps=tuple(clean), spacing=spacing, origin=tuple(float(v) for v in origin),
        altitude=altitude, limits=limits,
        clearance=_number(flight, "clearance", source, "flight", 0.05, positive=False),
        geofence=fence, unit_type_name=name, unit_type=ut, min_cm=min_cm,
        method=str(doc.get("method", "")), verified=doc.get("verified"),
    )


@dataclass(frozen=True)
class _Motion:
    """One plan step flown alone: the reference unit's pieces and what happens when."""

    index: int
    kind: str
    units: tuple[str, ...]
    offsets: dict[str, tuple[int, int]]
    start_cells: dict[str, tuple[int, int]]
    end_cells: dict[str, tuple[int, int]]
    pieces: tuple[Piece, ...]
    duration: float
    windows: tuple[tuple[float, float, tuple[str, ...]], ...]
    leaves: tuple[str, ...]
    joins: tuple[str, ...]
    plan_step: dict


def _adjacent_units(cells: dict[str, tuple[int, int]], group: Sequence[str],
                    others: dict[str, tuple[int, int]]) -> tuple[str, ...]:
    gcells = {cells[u] for u in group}
    out = []
    for v, c in others.items():
        if any(abs(c[0] - g[0]) + abs(c[1] - g[1]) == 1 for g in gcells):
            out.append(v)
    return tuple(sorted(out))


def _build_motion(k: int, step: dict, state: dict[str, tuple[int, int]], spec: PlanSpec,
                  contact_limits: Limits, cap: int, source: str) -> _Motion:
    group = step["units"]
    lead = group[0]
    path = step["path"]
    if tuple(path[0]) != state[lead]:
        raise InfeasibleError(f"{source}: step {k}: path starts at {list(path[0])} but "
                              f"{lead} is at {list(state[lead])}")
    offsets = {u: (state[u][0] - state[lead][0], state[u][1] - state[lead][1]) for u in group}
    others = {v: c for v, c in state.items() if v not in group}
    occupied = set(others.values())
    for p in path:
        for o in offsets.values():
            c = (p[0] + o[0], p[1] + o[1])
            if c in occupied:
                who = next(v for v, cc in others.items() if cc == c)
                raise InfeasibleError(f"{source}: step {k}: the group {group} would fly through "
                                      f"cell {list(c)}, occupied by {who}")
    bounds = None
    if spec.geofence is not None:
        # the reference unit's box: the fence less the group's extent on each side
        offs = np.array(list(offsets.values()), dtype=float).reshape(-1, 2) * spec.spacing
        org = np.array(spec.origin[:2])
        bounds = (np.array(spec.geofence[0][:2], dtype=float) - org - offs.min(axis=0),
                  np.array(spec.geofence[1][:2], dtype=float) - org - offs.max(axis=0))
    legs = route(path, list(offsets.values()), list(others.values()), spec.spacing,
                 spec.clearance, bounds=bounds)
    w = spec.spacing
    ox, oy, _ = spec.origin
    z = spec.altitude
    pieces: list[Piece] = []
    per_leg: list[tuple[Segment, tuple[Piece, ...]]] = []
    for leg in legs:
        a = (ox + leg.start[0], oy + leg.start[1], z)
        b = (ox + leg.end[0], oy + leg.end[1], z)
        lp = rest_to_rest(a, b, contact_limits if leg.contact else spec.limits)
        per_leg.append((leg, lp))
    if sum(len(lp) for _, lp in per_leg) > cap:
        per_leg = [(leg, fit_pieces(lp, spec.limits)) for leg, lp in per_leg]
    windows = []
    t = 0.0
    R = w + spec.clearance
    other_xy = np.array(list(others.values()), dtype=float).reshape(-1, 2) * w
    other_ids = list(others)
    for leg, lp in per_leg:
        d = float(sum(p.duration for p in lp))
        if leg.contact and d > 0:
            near = set(group)
            for o in offsets.values():
                oo = np.array(o, dtype=float) * w
                for m, q in enumerate(other_xy):
                    if segment_distance(leg.start + oo, leg.end + oo, q[None]) < R + 0.02:
                        near.add(other_ids[m])
            if windows and abs(windows[-1][1] - t) < _EPS:
                t0, _, us = windows[-1]
                windows[-1] = (t0, t + d, tuple(sorted(set(us) | near)))
            else:
                windows.append((t, t + d, tuple(sorted(near))))
        pieces.extend(lp)
        t += d
    end_cells = {u: (path[-1][0] + offsets[u][0], path[-1][1] + offsets[u][1]) for u in group}
    after = dict(state)
    after.update(end_cells)
    return _Motion(
        index=k, kind=step["kind"], units=tuple(group), offsets=offsets,
        start_cells={u: state[u] for u in group}, end_cells=end_cells, pieces=tuple(pieces),
        duration=t, windows=tuple(windows),
        leaves=_adjacent_units(state, group, others),
        joins=_adjacent_units(after, group, {v: c for v, c in after.items() if v not in group}),
        plan_step=step,
    )


class _CMChecker:
    """CM rules of the plan verification on a configuration, with a cache."""

    def __init__(self, spec: PlanSpec) -> None:
        if spec.unit_type is None:
            raise UnsupportedError(
                f"the concurrent mode needs the unit type's parameters to re-verify the CM; "
                f"unit type {spec.unit_type_name!r} is not built in")
        self.ut = spec.unit_type
        self.min_cm = spec.min_cm
        n = self.ut.n_rotors
        self.eff = {}
        for u in spec.ids:
            f = spec.faults[u]
            fault = f if f in ("none", "unit") else tuple(int(x) for x in f)
            self.eff[u] = effective_efficiency(fault, spec.efficiency[u], n)
        self.faulty = {u: (spec.faults[u] != "none" or any(e < 1 for e in self.eff[u]))
                       for u in spec.ids}
        self.cache: dict = {}

    def piece_ok(self, cells: dict[str, tuple[int, int]]) -> bool:
        from transformars.cm import controllability_margin

        ids = sorted(cells)
        if not any(self.faulty[u] for u in ids):
            return True
        mi = min(c[0] for c in cells.values())
        mj = min(c[1] for c in cells.values())
        key = tuple(sorted(((cells[u][0] - mi, cells[u][1] - mj), self.eff[u]) for u in ids))
        if key not in self.cache:
            cm = controllability_margin([k[0] for k in key], np.array([k[1] for k in key]),
                                        self.ut)
            self.cache[key] = cm > self.min_cm
        return self.cache[key]

    def config_ok(self, static: dict[str, tuple[int, int]], flying: Sequence[dict]) -> bool:
        ids = list(static)
        for comp in components([static[u] for u in ids]):
            if not self.piece_ok({ids[m]: static[ids[m]] for m in comp}):
                return False
        return all(self.piece_ok(g) for g in flying)


def _state_at(tm: float, spec: PlanSpec, motions: Sequence[_Motion], starts: Sequence[float]
              ) -> tuple[dict, list[dict], list[int]]:
    """Static cells, flying groups (their cells at the start) and flying step indices at tm."""
    cells = dict(spec.initial)
    flying_idx = []
    for m, s in zip(motions, starts):
        end = s + m.duration
        if end <= tm:
            cells.update(m.end_cells)
        elif s <= tm:
            flying_idx.append(m.index)
    flying_units = {u for i in flying_idx for u in motions[i].units}
    static = {u: c for u, c in cells.items() if u not in flying_units}
    groups = [{u: cells[u] for u in motions[i].units} for i in flying_idx]
    return static, groups, flying_idx


def _ref_poly(m: _Motion) -> PiecewisePolynomial | None:
    return PiecewisePolynomial(m.pieces) if m.pieces else None


def _separated(p: _Motion, sp: float, m: _Motion, sm: float, spec: PlanSpec) -> bool:
    """Sampled check that step ``m``, started at ``sm``, keeps away from the earlier step ``p``.

    ``m``'s route was made for ``p``'s end position, so only the time ``p`` still flies
    matters: from ``m``'s start until ``p`` ends, with ``m`` holding its end pose if it is
    done first. Both groups must keep ``spacing + clearance + 5 mm`` centre to centre.
    """
    lo, hi = max(sp, sm), sp + p.duration
    if hi <= lo:
        return True
    pp, pm = _ref_poly(p), _ref_poly(m)
    if pp is None or pm is None:
        return True
    ts = np.linspace(lo, hi, max(2, int((hi - lo) * 50) + 1))
    rp = pp.evaluate(ts - sp)[:, :2]
    rm = pm.evaluate(ts - sm)[:, :2]
    w = spec.spacing
    need = w + spec.clearance + 0.005
    lp, lm = p.start_cells[p.units[0]], m.start_cells[m.units[0]]
    for u in p.units:
        ou = np.subtract(p.start_cells[u], lp) * w
        for v in m.units:
            ov = np.subtract(m.start_cells[v], lm) * w
            if np.min(np.linalg.norm((rp + ou) - (rm + ov), axis=1)) < need:
                return False
    return True


def _schedule(spec: PlanSpec, motions: Sequence[_Motion], base: float, dwell: float,
              concurrent: bool) -> list[float]:
    starts: list[float] = []
    if not concurrent:
        t = base
        for m in motions:
            starts.append(t)
            t += m.duration + dwell
        return starts
    checker = _CMChecker(spec)
    for j, m in enumerate(motions):
        prev = motions[:j]
        ends = [s + p.duration + dwell for s, p in zip(starts, prev)]
        seq = max([base] + ends)
        hard = max([base] + ([starts[-1]] if starts else []))
        for p, e in zip(prev, ends):
            # the same units; or an earlier step docks onto units this one moves, or this one
            # starts docked to units an earlier step brings: wait for it to end
            if (set(p.units) & set(m.units) or set(p.joins) & set(m.units)
                    or set(m.leaves) & set(p.units)):
                hard = max(hard, e)
        cands = sorted({hard, seq} | {e for e in ends if hard < e < seq})
        chosen = seq
        for c in cands:
            if c >= seq - _EPS:
                break
            trial = list(starts) + [c]
            if not all(_separated(p, s, m, c, spec) for p, s in zip(prev, starts)):
                continue
            events = sorted({c} | {s for s in trial if s >= c}
                            | {s + q.duration for s, q in zip(trial, motions[:j + 1])
                               if s + q.duration >= c})
            ok = True
            for a, b in zip(events[:-1], events[1:]):
                if b - a < _EPS:
                    continue
                static, groups, fl = _state_at(0.5 * (a + b), spec, motions[:j + 1], trial)
                if fl and not checker.config_ok(static, groups):
                    ok = False
                    break
            if ok:
                chosen = c
                break
        starts.append(chosen)
    return starts


def _bodies(static: dict, groups: Sequence[dict]) -> list[list[str]]:
    ids = sorted(static)
    out = [sorted(ids[m] for m in comp) for comp in components([static[u] for u in ids])]
    out += [sorted(g) for g in groups]
    return sorted(out)


def _limits_json(lim: Limits) -> dict:
    return {"max_velocity": lim.max_velocity, "max_acceleration": lim.max_acceleration,
            "max_jerk": lim.max_jerk}


def generate(
    plan_doc: Mapping, *, concurrent: bool = False, dwell: float = 0.5,
    contact_factor: float = 0.5, memory_bytes: int = MEMORY_BYTES, halves: int = 2,
    source: str = "<plan>", takeoff: bool = True, land: bool = True,
    origin: Sequence[float] | None = None, altitude: float | None = None,
) -> TrajectorySet:
    """Trajectories for every unit of a plan, on one clock (t = 0 at take-off).

    With ``takeoff=False`` the flight starts in the air (in-flight re-planning): every unit
    hovers at rest at ``altitude`` over its initial cell at t = 0, the first step starts at
    once, and the manifest's ``takeoff`` is null. With ``land=False`` the set ends hovering
    over the target cells ``dwell`` after the last step (``land`` null).

    Parameters
    ----------
    plan_doc : mapping
        A PLAN.json document (issue 3's format).
    concurrent : bool
        Run non-conflicting steps at the same time (see the module docstring).
    dwell : float
        Hover between moves (after take-off, after each dock), s.
    contact_factor : float
        Limits of the contact legs (detach, docking approach, gap passes) relative to the
        plan's limits, in (0, 1].
    memory_bytes, halves : int
        Trajectory memory and its split, for the upload table and the refitting of moves.
    source : str
        Name of the plan for error messages.
    takeoff, land : bool
        Start on the ground with a take-off (default) or hovering; end with a landing
        (default) or hovering.
    origin : sequence of 3 float, optional
        World position of cell (0, 0), m, instead of the plan's (the assembly has moved,
        e.g. along a mission's waypoints); its z is the ground.
    altitude : float, optional
        Hover height (world z), m, instead of the plan's ``flight.altitude``.

    Returns
    -------
    TrajectorySet

    Raises
    ------
    SwarmFileError
        The document is malformed (names the field).
    InfeasibleError
        A step does not start where its units are, flies through an occupied cell, or the
        plan does not end at its target.
    UnsupportedError
        ``concurrent`` with a unit type whose parameters the plan does not carry.
    """
    if not 0 < contact_factor <= 1:
        raise ValueError(f"contact_factor must be in (0, 1], got {contact_factor}")
    if dwell < 0:
        raise ValueError(f"dwell must be non-negative, got {dwell}")
    spec = parse_plan(plan_doc, source)
    if origin is not None or altitude is not None:
        o = spec.origin if origin is None else tuple(float(v) for v in origin)
        a = spec.altitude if altitude is None else float(altitude)
        if len(o) != 3 or not a > o[2]:
            raise ValueError(f"origin must be [x, y, z] with the altitude {a} m above its z")
        spec = replace(spec, origin=o, altitude=a)
    cap = pieces_per_half(memory_bytes, halves)
    contact_limits = spec.limits.scaled(contact_factor)
    w = spec.spacing
    ox, oy, oz = spec.origin
    ground, hover = oz, spec.altitude

    state = dict(spec.initial)
    motions: list[_Motion] = []
    for k, step in enumerate(spec.steps):
        m = _build_motion(k, step, state, spec, contact_limits, cap, source)
        motions.append(m)
        state.update(m.end_cells)
    wrong = [u for u in spec.ids if state[u] != spec.target[u]]
    if wrong:
        u = wrong[0]
        raise InfeasibleError(f"{source}: the steps leave {u} at {list(state[u])}, not at its "
                              f"target {list(spec.target[u])} ({len(wrong)} unit(s) off target)")

    with_takeoff, with_land = bool(takeoff), bool(land)
    takeoff = rest_to_rest((0.0, 0.0, ground), (0.0, 0.0, hover), spec.limits) \
        if with_takeoff else ()
    landing = rest_to_rest((0.0, 0.0, hover), (0.0, 0.0, ground), spec.limits) \
        if with_land else ()
    t_to = float(sum(p.duration for p in takeoff))
    t_land = float(sum(p.duration for p in landing))
    base = t_to + dwell if with_takeoff else 0.0
    starts = _schedule(spec, motions, base, dwell, concurrent)
    ends = [s + m.duration for s, m in zip(starts, motions)]
    land0 = max([base] + [e + dwell for e in ends])
    land1 = land0 + t_land

    def xy(cell: tuple[int, int]) -> tuple[float, float]:
        return (ox + cell[0] * w, oy + cell[1] * w)

    # per-unit timelines: (start time, pieces) of each motion, holds in between
    trajectories: dict[str, PiecewisePolynomial] = {}
    for u in spec.ids:
        x0, y0 = xy(spec.initial[u])
        events: list[tuple[float, tuple[Piece, ...]]] = [
            (0.0, tuple(offset_piece(p, (x0, y0, 0, 0)) for p in takeoff))]
        start_pose = (x0, y0, hover if not with_takeoff else ground, 0.0)
        cell = spec.initial[u]
        for m, s in zip(motions, starts):
            if u in m.units and m.pieces:
                lead0 = m.start_cells[m.units[0]]
                d = ((cell[0] - lead0[0]) * w, (cell[1] - lead0[1]) * w, 0.0, 0.0)
                events.append((s, tuple(offset_piece(p, d) for p in m.pieces)))
            if u in m.units:
                cell = m.end_cells[u]
        xe, ye = xy(cell)
        events.append((land0, tuple(offset_piece(p, (xe, ye, 0, 0)) for p in landing)))
        if land1 - land0 < _EPS:
            events.append((land1, ()))  # ends hovering: hold to the end of the set
        pieces: list[Piece] = []
        t = 0.0
        for s, ps in events:
            if s - t > _EPS:
                pose = pieces[-1].evaluate(pieces[-1].duration) if pieces else start_pose
                pieces.append(hold_piece(pose, s - t))
            pieces.extend(ps)
            t = s + sum(p.duration for p in ps)
        if not pieces:
            raise InfeasibleError(f"{source}: nothing to fly (no step, no take-off, no landing)")
        trajectories[u] = PiecewisePolynomial(_merge_holds(pieces))

    # bodies over time
    times = sorted({0.0, t_to, land0, land1, *starts, *ends})
    timeline: list[dict] = []
    for a, b in zip(times[:-1], times[1:]):
        if b - a < _EPS:
            continue
        static, groups, _ = _state_at(0.5 * (a + b), spec, motions, starts)
        bodies = _bodies(static, list(groups))
        if timeline and timeline[-1]["bodies"] == bodies:
            timeline[-1]["t1"] = b
        else:
            timeline.append({"t0": a, "t1": b, "bodies": bodies})

    steps_json, windows_json = [], []
    for m, s in zip(motions, starts):
        e = s + m.duration
        static, groups, _ = _state_at(s + 0.5 * m.duration if m.duration > 0 else s,
                                      spec, motions, starts)
        ws = [(s + a, s + b, us) for a, b, us in m.windows]
        for a, b, us in ws:
            windows_json.append({"units": list(us), "t0": a, "t1": b, "step": m.index})
        steps_json.append({
            "index": m.index, "kind": m.kind, "units": list(m.units),
            "path": [list(c) for c in m.plan_step["path"]], "t0": s, "t1": e,
            "undock": s if m.leaves else None, "dock": e if m.joins else None,
            "detached": ws[0][1] if ws and abs(ws[0][0] - s) < _EPS else s,
            "approach": ws[-1][0] if ws and abs(ws[-1][1] - e) < _EPS else e,
            "leaves": list(m.leaves), "joins": list(m.joins),
            "start_cells": {u: list(c) for u, c in m.start_cells.items()},
            "end_cells": {u: list(c) for u, c in m.end_cells.items()},
            "bodies": _bodies(static, groups),
            "transit_cm": m.plan_step.get("transit_cm"), "cm": m.plan_step.get("cm"),
        })

    uploads = {}
    for u, traj in trajectories.items():
        moves = [("takeoff", 0.0, t_to)] if with_takeoff else []
        moves += [(f"step {m.index}", s, s + m.duration) for m, s in zip(motions, starts)
                  if u in m.units and m.duration > 0]
        if with_land:
            moves.append(("land", land0, land1))
        table = []
        for name, a, b in moves:
            for up in split_uploads(traj, a, b, memory_bytes=memory_bytes, halves=halves):
                table.append({"move": name, "start_time": up.start_time,
                              "end_time": up.end_time, "n_pieces": len(up.pieces),
                              "n_bytes": up.n_bytes, "byte_offset": up.byte_offset})
        uploads[u] = table

    manifest = {
        "format": FORMAT,
        "method": spec.method, "verified": spec.verified, "unit_type": spec.unit_type_name,
        "spacing": w, "origin": list(spec.origin), "clearance": spec.clearance,
        "altitude": hover, "ground_z": ground,
        "limits": _limits_json(spec.limits), "contact_limits": _limits_json(contact_limits),
        "geofence": spec.geofence, "concurrent": bool(concurrent), "dwell": dwell,
        "min_cm": spec.min_cm,
        "takeoff": {"t0": 0.0, "t1": t_to} if with_takeoff else None,
        "land": {"t0": land0, "t1": land1} if with_land else None,
        "duration": land1,
        "units": {u: {"file": f"{u}.csv", "initial_cell": list(spec.initial[u]),
                      "target_cell": list(spec.target[u]),
                      "fault": list(spec.faults[u]) if isinstance(spec.faults[u], tuple)
                      else spec.faults[u]} for u in spec.ids},
        "initial": {u: list(spec.initial[u]) for u in spec.ids},
        "target": {u: list(spec.target[u]) for u in spec.ids},
        "steps": steps_json, "contact_windows": windows_json, "bodies": timeline,
        "memory": {"bytes": memory_bytes, "halves": halves},
        "uploads": uploads,
    }
    if isinstance(plan_doc.get("swarm_file"), Mapping):
        manifest["swarm_file"] = dict(plan_doc["swarm_file"])  # validate checks against it
    return TrajectorySet(trajectories, manifest)


def _merge_holds(pieces: Sequence[Piece]) -> list[Piece]:
    """Join consecutive constant pieces that hold the same pose."""
    out: list[Piece] = []
    for p in pieces:
        const = not np.any(p.coeffs[:, 1:])
        if out and const and not np.any(out[-1].coeffs[:, 1:]) and np.array_equal(
                out[-1].coeffs[:, 0], p.coeffs[:, 0]):
            out[-1] = hold_piece(p.coeffs[:, 0], out[-1].duration + p.duration)
        else:
            out.append(p)
    return out


def generate_mission_legs(
    cells: Mapping[str, Sequence[int]], *, spacing: float, origin: Sequence[float],
    altitude: float, waypoints: Sequence[Sequence[float]], speed: float | None,
    hover_s: float, limits: Limits, clearance: float = 0.05, geofence: list | None = None,
    unit_type: str = "", memory_bytes: int = MEMORY_BYTES, halves: int = 2,
) -> TrajectorySet:
    """The mission legs of an assembly in the air: fly the waypoints as one rigid body, hover.

    The reference point of a waypoint is the assembly's centre: the mean of its units' cell
    centres in the horizontal plane, at hover height. Each leg is one ruckig rest-to-rest
    motion of that point with the per-axis velocity limit ``min(speed, limits.max_velocity)``;
    every unit flies the same pieces offset by its place in the assembly, then all hover for
    ``hover_s``. The set starts hovering at rest (no take-off) and ends hovering (no landing):
    its manifest has null ``takeoff`` and ``land``, no steps, and ``displacement`` (m), the
    translation of the assembly from start to end, with ``waypoint_times`` (s), when each
    waypoint is reached.

    Parameters
    ----------
    cells : mapping of str to (int, int)
        The flying units and their grid cells; several pieces fly together without changing
        their relative positions.
    spacing : float
        Grid spacing, m.
    origin : sequence of 3 float
        World position of cell (0, 0) at the start (z: the ground), m.
    altitude : float
        Hover height (world z) at the start, m.
    waypoints : sequence of (x, y, z)
        Where the centre goes, m, in order (may be empty).
    speed : float or None
        Cruise speed cap per axis, m/s (None: the limits').
    hover_s : float
        Hover after the last waypoint, s (>= 0).
    limits : Limits
    clearance : float
        Gap between bodies beyond one spacing, m (for the manifest).
    geofence : list or None
        ``[[xmin, ymin, zmin], [xmax, ymax, zmax]]`` for the manifest and the dry run.
    unit_type : str
        Its name, for the manifest.
    memory_bytes, halves : int
        Trajectory memory for the upload table.

    Returns
    -------
    TrajectorySet

    Raises
    ------
    InfeasibleError
        When there is nothing to fly (no waypoint and no hover).
    """
    ids = tuple(str(u) for u in cells)
    cl = {u: (int(cells[u][0]), int(cells[u][1])) for u in ids}
    if not ids:
        raise InfeasibleError("no unit to fly the mission legs")
    if hover_s < 0:
        raise ValueError(f"hover_s must be >= 0, got {hover_s}")
    w = float(spacing)
    ox, oy, oz = (float(v) for v in origin)
    z0 = float(altitude)
    xy = np.array([(ox + cl[u][0] * w, oy + cl[u][1] * w) for u in ids])
    centre = np.array([*xy.mean(axis=0), z0])
    lim = limits if speed is None else Limits(min(float(speed), limits.max_velocity),
                                               limits.max_acceleration, limits.max_jerk)
    ref: list[Piece] = []
    arrivals = []
    here = centre.copy()
    t = 0.0
    for wp in waypoints:
        goal = np.asarray(wp, dtype=float).reshape(3)
        legs = rest_to_rest(tuple(here), tuple(goal), lim)
        ref.extend(legs)
        t += float(sum(p.duration for p in legs))
        arrivals.append(t)
        here = goal
    if hover_s > _EPS:
        ref.append(hold_piece((*here, 0.0), float(hover_s)))
        t += float(hover_s)
    if not ref:
        raise InfeasibleError("the mission legs have no waypoint and no hover")
    disp = here - centre
    trajectories = {}
    for k, u in enumerate(ids):
        off = (xy[k, 0] - centre[0], xy[k, 1] - centre[1], 0.0, 0.0)
        trajectories[u] = PiecewisePolynomial(
            _merge_holds([offset_piece(p, off) for p in ref]))
    bodies = [sorted(ids[m] for m in comp) for comp in components([cl[u] for u in ids])]
    uploads = {}
    for u, traj in trajectories.items():
        uploads[u] = [{"move": "mission", "start_time": up.start_time, "end_time": up.end_time,
                       "n_pieces": len(up.pieces), "n_bytes": up.n_bytes,
                       "byte_offset": up.byte_offset}
                      for up in split_uploads(traj, 0.0, t, memory_bytes=memory_bytes,
                                              halves=halves)]
    manifest = {
        "format": FORMAT, "method": "mission", "verified": None, "unit_type": unit_type,
        "spacing": w, "origin": [ox, oy, oz], "clearance": float(clearance),
        "altitude": z0, "ground_z": oz, "limits": _limits_json(limits),
        "contact_limits": _limits_json(limits), "geofence": geofence, "concurrent": False,
        "dwell": 0.0, "min_cm": 0.0, "takeoff": None, "land": None, "duration": t,
        "units": {u: {"file": f"{u}.csv", "initial_cell": list(cl[u]),
                      "target_cell": list(cl[u]), "fault": "none"} for u in ids},
        "initial": {u: list(cl[u]) for u in ids}, "target": {u: list(cl[u]) for u in ids},
        "steps": [], "contact_windows": [],
        "bodies": [{"t0": 0.0, "t1": t, "bodies": sorted(bodies)}],
        "displacement": [float(v) for v in disp], "waypoint_times": arrivals,
        "memory": {"bytes": memory_bytes, "halves": halves}, "uploads": uploads,
    }
    return TrajectorySet(trajectories, manifest)
