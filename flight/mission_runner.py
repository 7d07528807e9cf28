"""Fault-triggered reconfiguration in flight: detect, hold, re-plan, fly the recovery, resume.

A mission (:mod:`flight.mission`) is flown as a sequence of trajectory sets that start and
end in the air: the swarm file's own reconfiguration (if its faults need one), then the
mission legs (:func:`trajectories.generate.generate_mission_legs`). On a fault:

1. **Detect**: the transport's ``fault`` event (the SITL's; on real units a telemetry
   signature reported the same way). The detection latency is the transport time at which
   the flight side read it minus the fault's own time.
2. **Hold**: every airborne unit stops in place; the assembly settles.
3. **Assess** (:func:`assess_pieces`): the pieces (4-connected components of the current
   cells) are re-evaluated with the new fault set. A piece that holds a faulty unit and has
   CM <= 0 cannot be kept in the air: it is landed at once and the report says so (in the
   SITL it falls anyway: the best a real stack can do is try).
4. **Re-plan** (:func:`plan_recovery`) from the current configuration of the units still
   flying (cells recovered from the measured positions; the grid origin follows the assembly
   wherever the mission took it) with :func:`transformars.planner.plan` to the optimal
   same-shape target (:func:`transformars.target.optimal_target`); generate the trajectories
   from the current hover positions (no take-off, no landing) and dry-run them
   (:func:`trajectories.validate.validate`). A fault that leaves no controllable plan
   (too few normal units, a target that cannot hover) lands the assembly and says why.
5. **Fly** the recovery with the executor (docks and undocks at the manifest's instants,
   the executor's watch), then **resume** the mission from where it stopped (the waypoints
   not reached yet, the hover time left).

A fault that arrives during a recovery is handled from wherever the swarm then is: hold,
snap every body to the nearest grid cells (a slow go-to) and dock bodies that became
grid-adjacent, then assess and re-plan again.

With ``recover=False`` a fault gets the stop-safely response of the SITL issue: hold, land,
``ok`` false.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from flight.air_executor import AirExecutor, FaultDetected
from flight.cm_watch import CmRecorder, ModelCm
from flight.detection import Signature, TrackingWatch
from flight.executor import Outcome, _Abort
from flight.mission import FaultSpec, Mission
from flight.recovery import (
    FaultRecord,
    FleetState,
    MissionReport,
    RecoveryParams,
    assess_pieces,
    fault_from_event,
    fault_signature,
    merge_fault,
    plan_recovery,
    snap_to_grid,
    warm_up,
)
from flight.transport import FAILSAFE_EVENTS, EventKind, Transport, TransportEvent, UnitState

__all__ = ["MissionRunner", "fly_mission", "plot_cm", "fault_lines", "configure", "run",
           "main"]


_BAD = {EventKind.CRASH, EventKind.COLLISION, EventKind.GEOFENCE, EventKind.FAILSAFE,
        EventKind.UNCONTROLLABLE, EventKind.LINK_LOST, EventKind.HEARTBEAT_LOST,
        EventKind.REJECTED, EventKind.TRACKING_ERROR, EventKind.DOCK_FAILED}


class _Landed(Exception):
    """Internal: the mission ended with a landing (reason in args[0])."""


class MissionRunner:
    """Flies a swarm file's mission on a connected transport, recovering from faults.

    Parameters
    ----------
    transport : Transport
        Connected; the units on the ground at their cells.
    swarm : transformars.model.Swarm
    mission : Mission
    params : RecoveryParams or None
    inject : sequence of FaultSpec
        Faults the flight side injects (``--inject``; needs a transport with
        ``inject_fault``). The swarm file's ``mission.faults`` are injected by the SITL.
    on_progress : callable or None
        Called with one line of text at every phase change.
    """

    def __init__(self, transport: Transport, swarm: Any, mission: Mission,
                 params: RecoveryParams | None = None, *, inject: Sequence[FaultSpec] = (),
                 on_progress: Callable[[str], None] | None = None) -> None:
        self.transport = transport
        self.swarm = swarm
        self.mission = mission
        self.params = params or RecoveryParams()
        self.inject = list(inject)
        self.say = on_progress or (lambda _line: None)
        self.events: list[TransportEvent] = []
        self.records: list[FaultRecord] = []
        self.recoveries: list[tuple[float, float]] = []
        self.cm = CmRecorder()
        self.transport.add_state_listener(self.cm)
        self.max_tracking_error = 0.0
        self.min_faulty_cm: float | None = None
        self.t_takeoff = 0.0
        self.initial_plan: dict | None = None
        self.pending: list[TransportEvent] = []
        self.landed: set[str] = set()
        self.steps_total = 0
        self.steps_done = 0
        w = swarm.unit_type.spacing
        self.w = w
        self.state = FleetState(
            cells={u.id: tuple(u.cell) for u in swarm.units},
            faults={u.id: u.fault for u in swarm.units},
            origin=tuple(float(v) for v in swarm.origin),
            altitude=float(swarm.flight.altitude),
            shape=tuple(tuple(u.cell) for u in swarm.units),
        )
        self.base_eff = {u.id: None for u in swarm.units}
        self.known_faults = list(mission.faults) + self.inject
        self.waypoints_left = list(mission.waypoints)
        self.hover_left = float(mission.hover_s)
        self.tracking = (TrackingWatch(self.params.detection) if self.params.detect_tracking
                         else None)
        self.model_cm = ModelCm(swarm.unit_type, w, {u.id: u.efficiency for u in swarm.units})
        warm_up()

    # ------------------------------------------------------------------ small helpers
    def _record(self, kind: EventKind, detail: str, units: Sequence[str] = ()) -> None:
        self.events.append(TransportEvent(kind, self.transport.time(), tuple(units), detail))

    def mission_time(self) -> float:
        """Transport time since the take-off command, s."""
        return self.transport.time() - self.t_takeoff

    def _states(self) -> dict[str, UnitState]:
        """The transport's states, with the model CM where the vehicles report none (those
        states also go to the CM trace)."""
        st, filled = self.model_cm.fill(self.transport.states(), self.state.faults,
                                        self.state.origin, exclude=self.landed)
        for s in filled:
            self.cm(s)
        return st

    def _flying_ids(self) -> list[str]:
        return [u for u in self.swarm.ids if u in self.state.cells]

    def _faulty_ids(self) -> list[str]:
        return [u for u, f in self.state.faults.items() if f != "none"]

    def _poll(self) -> None:
        """Read events: faults are queued, trouble ends the mission in a fail-safe."""
        for ev in self.transport.poll_events():
            self.events.append(ev)
            if ev.kind is EventKind.FAULT:
                self.pending.append(ev)
            elif ev.kind is EventKind.LINK_LOST:
                raise _Abort(ev.detail, Outcome.LINK_LOST)
            elif ev.kind is EventKind.CRASH and ev.units and set(ev.units) <= self.landed:
                continue  # a piece given up as uncontrollable came down: already reported
            elif ev.kind in FAILSAFE_EVENTS and ev.kind is not EventKind.REJECTED:
                raise _Abort(f"{ev.kind.value} ({', '.join(ev.units)}): {ev.detail}")
        st = self._states()
        for s in st.values():
            if s.faulty and s.flying and s.cm is not None and np.isfinite(s.cm):
                if self.min_faulty_cm is None or s.cm < self.min_faulty_cm:
                    self.min_faulty_cm = float(s.cm)

    def _wait(self, until: float) -> None:
        from flight.errors import LinkLostError

        tick = self.params.executor.tick_s
        # in lock-step the SITL clock stops on its integration grid, which may sit a rounding
        # error below ``until`` (wait_until then returns at once): such an until is reached
        while self.transport.time() < until - 1e-6:
            try:
                self.transport.wait_until(min(until, self.transport.time() + tick))
            except LinkLostError as exc:
                raise _Abort(str(exc), Outcome.LINK_LOST) from None
            self._poll()

    def _settle(self, units: Sequence[str], longest: float) -> None:
        end = self.transport.time() + longest
        tick = self.params.executor.tick_s
        while self.transport.time() < end:
            st = self.transport.states()
            if all(float(np.linalg.norm(st[u].velocity)) < self.params.settle_speed_mps
                   for u in units if u in st):
                return
            self._wait(self.transport.time() + tick)

    def _airborne(self) -> list[str]:
        st = self.transport.states()
        return [u for u in self.swarm.ids if u in st and st[u].flying]

    # ------------------------------------------------------------------ stages
    def takeoff(self) -> None:
        """Arm, take off to the hover height, inject the ``--inject`` faults; blocks."""
        ids = list(self.swarm.ids)
        st = self.transport.states()
        ground = float(self.swarm.origin[2])
        far = [u for u in ids if u in st and float(np.linalg.norm(
            st[u].position[:2] - (np.array(self.swarm.origin[:2])
                                  + np.array(self.state.cells[u]) * self.w))) > 0.1]
        if far:
            raise _Abort(f"units away from their cells: {', '.join(far)}", Outcome.REFUSED)
        if self.inject and not callable(getattr(self.transport, "inject_fault", None)):
            raise _Abort(f"this transport ({type(self.transport).__name__}) cannot inject "
                         "faults (--inject needs a simulated vehicle or a backend that plays "
                         "faults)", Outcome.REFUSED)
        self.transport.arm(ids)
        z = self.state.altitude
        dur = max(1.0, (z - ground) / self.params.takeoff_speed_mps)
        self.t_takeoff = self.transport.time()
        self.transport.takeoff(ids, z, dur)
        for f in self.inject:
            rotors = None if f.fault == "unit" else list(f.fault)
            self.transport.inject_fault(f.unit, rotors=rotors, at_time=self.t_takeoff + f.t)
        self.say(f"take-off to {z:.2f} m in {dur:.1f} s")
        self._wait(self.t_takeoff + dur + 0.5)
        self._settle(ids, 1.0)

    def _fly_set(self, tset: Any, *, phase: str) -> float:
        """Fly one in-air set with the executor; returns its transport start time. Raises
        FaultDetected on a fault (at the end of the move in progress for a reconfiguration),
        _Abort on trouble."""
        faulty = self._faulty_ids()
        ex = AirExecutor(self.transport, tset, self.params.executor, faulty=faulty,
                          lead_s=self.params.start_lead_s,
                          defer_faults=phase in ("recovery", "initial"),
                          states_fn=self._states, tracking=self.tracking)
        ex.given_up = set(self.landed)
        self._current_ex = ex
        n_steps = len(tset.manifest.get("steps", ()))
        self.steps_total += n_steps
        ex.preflight()
        plans = ex._plan_uploads()
        self._current_plans = plans
        # a slow CRTP link: the first parts are written while the fleet hovers, and the
        # set's clock starts once they are (a start waiting for its upload would leave its
        # group behind its plan)
        ex._preload(plans, timeout_s=self.params.upload_timeout_s, when="in the air",
                    outcome=Outcome.FAILSAFE)
        ex.takeoff()
        t0 = ex.t0
        self._current_t0 = t0
        try:
            ex.fly(plans)
            self.steps_done += n_steps
        except FaultDetected:
            m = self.transport.time() - t0
            self.steps_done += sum(1 for st in tset.manifest.get("steps", ())
                                   if float(st["t1"]) <= m)
            raise
        finally:
            self.events.extend(ex.events)
            self.max_tracking_error = max(self.max_tracking_error, ex.max_tracking_error)
            if ex.min_faulty_cm is not None and (self.min_faulty_cm is None
                                                 or ex.min_faulty_cm < self.min_faulty_cm):
                self.min_faulty_cm = ex.min_faulty_cm
        return t0

    def _pending_start(self) -> float | None:
        """Latest start time (transport clock) of a trajectory start already sent but not due
        yet: the vehicles would start it after the hold, so the hold is repeated after it."""
        plans = getattr(self, "_current_plans", None)
        if not plans:
            return None
        t0 = self._current_t0
        held = getattr(getattr(self, "_current_ex", None), "held_back", set())
        times = [t0 + p.uploads[k].start_time for u, p in plans.items() for k in p.started
                 if k < len(p.uploads) and (u, k) not in held]
        later = [t for t in times if t > self.transport.time()]
        return max(later) if later else None

    def _hold_again_after_pending_starts(self) -> None:
        t = self._pending_start()
        self._current_plans = None
        if t is None:
            return
        self._wait(t + 0.05)
        up = [u for u in self._airborne() if u not in self.landed]
        if up:
            self.transport.stop(up)
        self._settle(up, self.params.settle_s)

    def _apply_done_steps(self, manifest: Mapping[str, Any]) -> None:
        """Cells after the steps of an interrupted set that were flown (and docked)."""
        m = self.transport.time() - self._current_t0
        cells = dict(self.state.cells)
        delay = getattr(self._current_ex, "dock_delay_s", 0.3)
        for st in manifest.get("steps", ()):
            if float(st["t1"]) + delay <= m:
                cells.update({u: tuple(c) for u, c in st["end_cells"].items() if u in cells})
        self.state = replace(self.state, cells=cells)

    def _measure_origin(self) -> None:
        """Re-estimate the grid origin and hover height of a one-body assembly from the
        measured positions (it has moved with the mission)."""
        st = self.transport.states()
        ids = [u for u in self._flying_ids() if u in st]
        if not ids:
            return
        d = np.mean([st[u].position[:2] - np.array(self.state.cells[u]) * self.w for u in ids],
                    axis=0)
        z = float(np.mean([st[u].position[2] for u in ids]))
        self.state = replace(self.state, origin=(float(d[0]), float(d[1]),
                                                 float(self.swarm.origin[2])), altitude=z)

    def _snap(self) -> None:
        """Put every body back on grid cells (after a fault in the middle of a move)."""
        from transformars.grid import components

        st = self.transport.states()
        ids = [u for u in self._flying_ids() if u in st]
        bodies = {u: st[u].body for u in ids}
        if len({bodies[u] for u in ids}) == 1:
            self._measure_origin()
            return
        try:
            cells, moves, origin = snap_to_grid({u: st[u].position for u in ids},
                                        {u: self.state.cells[u] for u in ids}, bodies,
                                        self.state.origin, self.w,
                                        tolerance=self.params.snap_tolerance_m)
        except Exception as exc:  # noqa: BLE001 - InfeasibleError only, re-raised otherwise
            from transformars.errors import InfeasibleError

            if not isinstance(exc, InfeasibleError):
                raise
            raise _Landed(f"after a fault in the middle of a move: {exc}") from None
        z = float(np.mean([st[u].position[2] for u in ids]))
        self.state = replace(self.state, origin=origin)
        o = np.array(origin[:2])
        for b, dist in moves:  # one body at a time, the others hold
            us = [u for u in ids if bodies[u] == b]
            dur = max(1.0, dist / self.params.snap_speed_mps)
            self.say(f"  moving {', '.join(us)} {dist:.2f} m onto grid cells")
            for u in us:
                goal = (*(o + np.array(cells[u]) * self.w), z)
                self.transport.go_to([u], goal, 0.0, dur)
            self._wait(self.transport.time() + dur + 0.2)
            self._settle(us, 1.0)
        # bodies that became grid-adjacent are docked, so the SITL's bodies are the pieces
        for comp in components([cells[u] for u in ids]):
            us = [ids[k] for k in comp]
            bs = {bodies[u] for u in us}
            if len(bs) < 2:
                continue
            first = us[0]
            for v in us[1:]:
                if bodies[v] == bodies[first]:
                    continue
                for a in us:
                    if bodies[a] != bodies[v] and abs(cells[a][0] - cells[v][0]) + abs(
                            cells[a][1] - cells[v][1]) == 1:
                        self.transport.dock([a, v])
                        break
            self._wait(self.transport.time() + 0.3)
        self.state = replace(self.state, cells={**self.state.cells, **cells}, altitude=z)

    def _land_uncontrollable(self, recs: Sequence[FaultRecord]) -> None:
        base = {u.id: u.efficiency for u in self.swarm.units}
        for piece in assess_pieces(self.state.cells, self.state.faults, self.swarm.unit_type,
                                   base_efficiency=base):
            if piece.controllable:
                continue
            why = (f"piece [{', '.join(piece.units)}] has CM {piece.cm:.4f} <= 0 with the "
                   f"fault: uncontrollable, landed at once")
            for r in recs:
                r.landed_pieces.append({"units": list(piece.units),
                                        "cm": round(float(piece.cm), 6)})
                r.reason = why
            self._record(EventKind.OTHER, why, piece.units)
            self._land_units(piece.units, why)

    def _land_straying(self, recs: Sequence[FaultRecord]) -> None:
        """Land the units that could not hold their setpoints (not carried by a body: a
        docked unit cannot stray from it); the rest re-plan without them."""
        for r in recs:
            if r.signature != Signature.TRACKING.value or r.unit not in self.state.cells:
                continue
            why = f"{r.unit} cannot hold its setpoint: landed, the rest re-plan without it"
            r.landed_pieces.append({"units": [r.unit], "cm": None})
            r.reason = why
            self._record(EventKind.OTHER, why, [r.unit])
            self._land_units([r.unit], why)

    def _landed_why(self) -> str:
        """The reasons units were landed during the mission, one per fault."""
        return "; ".join(dict.fromkeys(r.reason for r in self.records
                                        if r.landed_pieces and r.reason)) or "see the faults"

    def _land_units(self, units: Sequence[str], why: str) -> None:
        up = [u for u in units if u in self._airborne()]
        if up:
            z = self.state.altitude - float(self.swarm.origin[2])
            self.transport.land(up, float(self.swarm.origin[2]),
                                max(1.0, z / self.params.executor.land_speed_mps))
        for u in units:
            self.state.cells.pop(u, None)
            self.landed.add(u)
        self.say(f"  landing {', '.join(units)}: {why}")

    def _land_all(self) -> None:
        up = [u for u in self._airborne() if u not in self.landed]
        if up:
            z = self.state.altitude - float(self.swarm.origin[2])
            dur = max(1.0, z / self.params.executor.land_speed_mps)
            self.transport.land(up, float(self.swarm.origin[2]), dur)
            self._wait(self.transport.time() + dur)
        deadline = self.transport.time() + self.params.executor.settle_timeout_s
        while self._airborne() and self.transport.time() < deadline:
            self._wait(self.transport.time() + self.params.executor.tick_s)
        self._wait(self.transport.time() + 0.3)

    # ------------------------------------------------------------------ the recovery
    def recover(self, events: Sequence[TransportEvent], t_detected: float, phase: str) -> None:
        """Handle fault events: hold, assess, land what cannot fly, re-plan, fly, until no
        fault is pending. Raises _Landed when nothing is left to resume."""
        queue = list(events)
        chain: list[FaultRecord] = []  # every fault of this recovery, interrupted ones too
        while queue:
            wall0 = _time.perf_counter()
            recs = []
            for ev in queue:
                unit, fault = fault_from_event(ev, self.known_faults)
                rec = FaultRecord(unit, fault, float(ev.t), t_detected,
                                  float(ev.t) - self.t_takeoff, phase, fault_signature(ev))
                self.records.append(rec)
                recs.append(rec)
                chain.append(rec)
                self.state.faults[unit] = merge_fault(self.state.faults.get(unit, "none"),
                                                      fault)
                self.say(f"fault at mission t = {rec.mission_t:.2f} s: {ev.detail} "
                         f"(detected {t_detected - float(ev.t):.3f} s later)")
            queue = []
            rec = recs[-1]
            t_start = recs[0].t_fault
            self._land_straying(recs)
            # a piece that cannot fly any more with the fault is landed at once
            self._land_uncontrollable(recs)
            up = self._airborne()
            up = [u for u in up if u not in self.landed]
            if up:
                self.transport.stop(up)
            if not self.params.recover:
                for r in recs:
                    r.decision, r.reason = "failsafe", "recovery disabled (--no-recover)"
                self._record(EventKind.FAILSAFE, "hold then land: fault with --no-recover")
                self._wait(self.transport.time() + self.params.executor.hold_s)
                raise _Landed(f"fault {rec.unit}: stopped safely (recovery disabled)")
            if self.state.cells:
                self._settle(self._flying_ids(), self.params.settle_s)
                self._hold_again_after_pending_starts()
            self.pending, more = [], self.pending
            for ev in more:
                queue.append(ev)
            if queue:
                # faults that arrived during the hold are handled in the same recovery
                for ev in queue:
                    unit, fault = fault_from_event(ev, self.known_faults)
                    self.state.faults[unit] = merge_fault(
                        self.state.faults.get(unit, "none"), fault)
                    r = FaultRecord(unit, fault, float(ev.t), self.transport.time(),
                                    float(ev.t) - self.t_takeoff, "hold", fault_signature(ev))
                    r.decision = "merged"
                    self.records.append(r)
                    recs.append(r)
                    chain.append(r)
                queue = []
                self._land_uncontrollable(recs)
            if self.state.cells:
                self._snap()
            if not self.state.cells:
                for r in recs:
                    r.decision = "landed"
                    r.reason = r.reason or "no controllable piece left"
                raise _Landed(f"uncontrollable after the fault of {rec.unit}: "
                              f"{rec.reason or 'no piece left'}")
            try:
                rp = plan_recovery(self.swarm, self.state, min_cm=self.params.min_cm,
                                   concurrent=self.params.concurrent)
            except Exception as exc:  # noqa: BLE001 - typed errors only, re-raised otherwise
                from transformars.errors import TransforMARSError

                if not isinstance(exc, TransforMARSError):
                    raise
                for r in recs:
                    r.decision, r.reason = "landed", f"no controllable plan: {exc}"
                    r.compute_wall_s = _time.perf_counter() - wall0
                self.say(f"  no controllable plan: {exc}; landing")
                raise _Landed(f"no controllable plan after the fault of {rec.unit}: {exc}"
                              ) from None
            compute = _time.perf_counter() - wall0
            for r in recs:
                r.plan_s, r.generate_s, r.validate_s = rp.plan_s, rp.generate_s, rp.validate_s
                r.compute_wall_s = compute
                r.steps = len(rp.plan.steps)
                r.planned_min_cm = rp.plan.min_cm
                r.decision = r.decision or "recover"
            self.say(f"  re-planned: {len(rp.plan.steps)} steps (min CM "
                     f"{rp.plan.min_cm if rp.plan.min_cm is not None else float('nan'):.4f}) in "
                     f"{rp.plan_s:.3f} s, generated in {rp.generate_s:.3f} s, validated in "
                     f"{rp.validate_s:.3f} s")
            if rp.tset is None:
                now = self.transport.time()
                for r in recs:
                    r.t_first_move, r.t_end, r.flight_time_s = now, now, 0.0
                    r.measured_min_cm = self.cm.min_between(t_start, now)
                for r in chain:
                    r.resumed = True
                self.recoveries.append((t_start - self.t_takeoff, now - self.t_takeoff))
                return
            self.state = replace(self.state, shape=tuple(
                tuple(c) for c in rp.plan_doc["target"].values()))
            steps = rp.tset.manifest["steps"]
            try:
                t0 = self._fly_set(rp.tset, phase="recovery")
            except FaultDetected as fd:
                self._apply_done_steps(rp.tset.manifest)
                now = self.transport.time()
                for r in recs:
                    r.t_first_move = self._current_t0 + (steps[0]["t0"] if steps else 0.0)
                    r.t_end = now
                    r.flight_time_s = now - r.t_first_move
                    r.measured_min_cm = self.cm.min_between(t_start, now)
                    r.reason = "interrupted by another fault; re-planned from there"
                self.recoveries.append((t_start - self.t_takeoff, now - self.t_takeoff))
                queue, t_detected, phase = fd.events, fd.t_detected, "recovery"
                continue
            now = self.transport.time()
            self.state = replace(self.state, cells={u: tuple(c) for u, c in
                                                    rp.plan_doc["target"].items()})
            for r in recs:
                r.t_first_move = t0 + (steps[0]["t0"] if steps else 0.0)
                r.t_end = now
                r.flight_time_s = now - t0
                r.measured_min_cm = self.cm.min_between(t_start, now)
            for r in chain:
                r.resumed = True
            self.recoveries.append((t_start - self.t_takeoff, now - self.t_takeoff))
            self.say(f"  recovery flown in {now - t0:.1f} s; resuming the mission")
            self._poll()
            if self.pending:
                queue, self.pending = self.pending, []
                t_detected, phase = self.transport.time(), "recovery"

    # ------------------------------------------------------------------ the mission
    def _initial(self) -> None:
        from transformars.errors import TransforMARSError

        if self.pending:  # a fault during the take-off: re-plan for every fault at once
            evs, self.pending = self.pending, []
            self.recover(evs, self.transport.time(), "takeoff")
            return
        if not self._faulty_ids():
            return
        try:
            rp = plan_recovery(self.swarm, self.state, min_cm=self.params.min_cm,
                               concurrent=self.params.concurrent, shortest=True)
        except TransforMARSError as exc:
            raise _Landed(f"the swarm file's faults have no controllable plan: {exc}"
                          ) from None
        self.initial_plan = {"steps": len(rp.plan.steps), "plan_s": rp.plan_s,
                             "generate_s": rp.generate_s, "validate_s": rp.validate_s,
                             "min_cm": rp.plan.min_cm}
        if rp.tset is None:
            return
        self.say(f"reconfiguring for the swarm file's faults: {len(rp.plan.steps)} steps")
        try:
            self._fly_set(rp.tset, phase="initial")
        except FaultDetected as fd:
            self._apply_done_steps(rp.tset.manifest)
            self.recover(fd.events, fd.t_detected, "initial")
            return
        self.state = replace(self.state, cells={u: tuple(c) for u, c in
                                                rp.plan_doc["target"].items()})

    def _legs(self) -> None:
        from trajectories.generate import generate_mission_legs
        from trajectories.profiles import Limits

        fl = self.swarm.flight
        while True:
            if self.pending:
                evs, self.pending = self.pending, []
                self.recover(evs, self.transport.time(), "mission")
                continue
            if not self.waypoints_left and self.hover_left <= 1e-3:
                return
            self._measure_origin()
            tset = generate_mission_legs(
                self.state.cells, spacing=self.w, origin=self.state.origin,
                altitude=self.state.altitude, waypoints=self.waypoints_left,
                speed=self.mission.speed, hover_s=self.hover_left,
                limits=Limits(fl.max_velocity, fl.max_acceleration, fl.max_jerk),
                clearance=fl.clearance,
                geofence=None if fl.geofence is None else [list(p) for p in fl.geofence],
                unit_type=self.swarm.unit_type.name)
            times = tset.manifest["waypoint_times"]
            legs_end = times[-1] if times else 0.0
            self.say(f"mission: {len(self.waypoints_left)} waypoints, hover "
                     f"{self.hover_left:.1f} s")
            try:
                self._fly_set(tset, phase="mission")
            except FaultDetected as fd:
                el = max(0.0, fd.t_detected - self._current_t0)
                done = sum(1 for t in times if t <= el)
                self.waypoints_left = self.waypoints_left[done:]
                self.hover_left = max(0.0, self.hover_left - max(0.0, el - legs_end))
                self.recover(fd.events, fd.t_detected, "mission")
                continue
            self.waypoints_left, self.hover_left = [], 0.0
            dx, dy, dz = tset.manifest["displacement"]  # the assembly is where the legs end
            o = self.state.origin
            self.state = replace(self.state, origin=(o[0] + dx, o[1] + dy, o[2]),
                                 altitude=self.state.altitude + dz)

    def run(self) -> MissionReport:
        """Take off, reconfigure for the swarm file's faults, fly the mission with recoveries,
        land; never raises for a flight problem (it is in the report)."""
        wall0 = _time.monotonic()
        t_start = self.transport.time()
        outcome, reason = "completed", "mission flown, every fault recovered, landed"
        try:
            self.takeoff()
            self._initial()
            self._legs()
            self.say("landing")
            self._land_all()
            self.transport.arm(list(self.swarm.ids), False)
        except _Landed as exc:
            outcome, reason = "landed", str(exc)
            try:
                self._land_all()
            except _Abort as exc2:
                outcome, reason = exc2.outcome.value, f"{reason}; then {exc2.reason}"
        except _Abort as exc:
            outcome, reason = exc.outcome.value, exc.reason
            if exc.outcome is Outcome.FAILSAFE:
                self._record(EventKind.FAILSAFE, f"hold then land: {exc.reason}")
                try:
                    up = self._airborne()
                    if up:
                        self.transport.stop(up)
                    self._wait(self.transport.time() + self.params.executor.hold_s)
                    self._land_all()
                except _Abort as exc2:
                    outcome, reason = exc2.outcome.value, f"{reason}; then {exc2.reason}"
        for ev in self.transport.poll_events():
            self.events.append(ev)
        return self._report(outcome, reason, t_start, wall0)

    def _report(self, outcome: str, reason: str, t_start: float, wall0: float) -> MissionReport:
        st = self.transport.states()
        final = {u: tuple(float(v) for v in st[u].position) for u in self.swarm.ids if u in st}
        target = {}
        o = np.array(self.state.origin)
        for u, c in self.state.cells.items():
            target[u] = (float(o[0] + c[0] * self.w), float(o[1] + c[1] * self.w), float(o[2]))
        errs = [float(np.linalg.norm(np.subtract(final[u], target[u]))) for u in target
                if u in final]
        target_error = max(errs) if errs else None
        bad = [e for e in self.events if e.kind in _BAD]
        resumed = all(r.resumed or r.decision == "merged" for r in self.records)
        tol = self.params.executor.target_tolerance_m
        ok = (outcome == "completed" and not bad and resumed and target_error is not None
              and target_error <= tol and not self.landed)
        if outcome == "completed" and not ok:
            if self.landed and not bad:
                reason = (f"mission flown without {', '.join(sorted(self.landed))}, landed "
                          f"during it: {self._landed_why()}")
            elif bad:
                reason = f"landed, but {bad[0].kind.value}: {bad[0].detail}"
            elif target_error is None or target_error > tol:
                reason = (f"landed {target_error if target_error is not None else float('nan'):.3f}"
                          f" m from the planned positions (tolerance {tol:g} m)")
        trace = tuple((round(t - self.t_takeoff, 4), c) for t, c in self.cm.trace())
        return MissionReport(
            ok=ok, outcome=outcome, reason=reason, events=tuple(self.events), final=final,
            target=target, target_error=target_error,
            max_tracking_error=self.max_tracking_error,
            duration=max(0.0, self.transport.time() - t_start),
            wall_time=_time.monotonic() - wall0, initial_plan=self.initial_plan,
            faults=tuple(self.records), cm_trace=trace, mission=self.mission.to_dict(),
            recoveries=tuple(self.recoveries), min_faulty_cm=self.min_faulty_cm,
            steps_total=self.steps_total, steps_done=self.steps_done)


def fly_mission(
    swarm_path: str, *, mission: Mission | None = None, inject: Sequence[FaultSpec] = (),
    params: RecoveryParams | None = None, backend: str = "sim", speed: float = 1.0,
    lockstep: bool = False, seed: int | None = None, connect: Sequence[str] = (),
    zenoh_config: str | None = None, sitl_args: Sequence[str] | None = None,
    endpoint_args: Sequence[str] = (), no_sim: bool = False, vehicle_faults: bool = False,
    connect_timeout_s: float = 30.0, transport_options: Mapping[str, Any] | None = None,
    on_progress: Callable[[str], None] | None = None, recorder: Any = None,
) -> MissionReport:
    """Load a swarm file, start the SITL it needs (unless ``connect`` names one, or
    ``no_sim`` for real vehicles), fly the mission with recoveries; blocks until landed.

    Parameters
    ----------
    swarm_path : str
    mission : Mission or None
        Default: the swarm file's (with ``inject`` added); a file without one hovers
        :data:`flight.mission.DEFAULT_HOVER_S`.
    inject : sequence of FaultSpec
        Faults injected by the flight side at their mission times (the transport's
        ``inject_fault``: the SITL fails the unit; Crazyflies play the fault).
    params : RecoveryParams or None
    backend : str
        ``sim`` (Zenoh SITL), ``cflib`` or ``mavlink`` (their vehicles, or the SITL's CRTP /
        MAVLink endpoints for a swarm file with simulated addresses, started here: see
        :func:`flight.pipeline.open_flight`).
    speed, lockstep, seed, connect, zenoh_config, no_sim
        As :func:`flight.pipeline.fly_prepared`.
    sitl_args : sequence of str or None
        Options of the embedded SITL. Default for ``sim``: ``--no-unit-states`` (the batch
        state only: half the messages to decode, so that faster than real time on a loaded
        machine decoding does not starve the heartbeat thread).
    endpoint_args : sequence of str
        Options of the CRTP or MAVLink endpoint process.
    vehicle_faults : bool
        The embedded endpoints report faults only as real vehicles do (MAVLink: ESC
        telemetry; Crazyflies always: the motor log), so that they are detected from
        telemetry.
    connect_timeout_s, transport_options
        As :func:`flight.pipeline.open_flight`.
    on_progress : callable or None
        Receives progress lines.
    recorder : callable or None
        A state listener (for LOG.csv).

    Returns
    -------
    MissionReport
    """
    from flight.mission import Mission as _M
    from flight.mission import mission_from_swarm, with_injected
    from flight.pipeline import open_flight
    from transformars.swarmfile import load_swarm

    swarm = load_swarm(swarm_path)
    if mission is None:
        mission = with_injected(mission_from_swarm(swarm), inject) or _M()
    if sitl_args is None:
        sitl_args = ("--no-unit-states",) if backend == "sim" else ()
    with open_flight(swarm, backend=backend, speed=speed, lockstep=lockstep, seed=seed,
                     connect=connect, zenoh_config=zenoh_config, sitl_args=sitl_args,
                     no_sim=no_sim, endpoint_args=endpoint_args,
                     vehicle_faults=vehicle_faults, connect_timeout_s=connect_timeout_s,
                     transport_options=transport_options) as transport:
        if recorder is not None:
            transport.add_state_listener(recorder)
        runner = MissionRunner(transport, swarm, mission, params, inject=inject,
                               on_progress=on_progress)
        return runner.run()


def plot_cm(report: MissionReport, path: str, *, title: str | None = None) -> None:
    """Draw the lowest CM of an airborne body holding a faulty unit over mission time, with
    the faults (vertical lines) and the recoveries (shaded) marked; writes ``path`` (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if report.cm_trace:
        t, c = zip(*report.cm_trace)
        ax.plot(t, c, lw=1.2, color="tab:blue", label="lowest CM of a faulty body")
    for k, (a, b) in enumerate(report.recoveries):
        ax.axvspan(a, b, color="tab:green", alpha=0.2, label="recovery" if k == 0 else None)
    for k, f in enumerate(report.faults):
        ax.axvline(f.mission_t, color="tab:red", ls="--",
                   label="fault" if k == 0 else None)
        what = "unit" if f.fault == "unit" else "rotor " + "+".join(map(str, f.fault))
        ax.annotate(f"{f.unit}: {what}",
                    (f.mission_t, 0), rotation=90, fontsize=7, va="bottom")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("CM (N, N m)")
    ax.set_title(title or f"{report.outcome}: {report.reason}"[:90], fontsize=9)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def fault_lines(report: MissionReport) -> list[str]:
    """One progress line per fault of ``report``: decision, detection and first-move
    latencies (s), steps and lowest CM along the recovery."""
    def fmt(v: float | None, digits: int = 3) -> str:
        return "n/a" if v is None else f"{v:.{digits}f}"

    out = []
    for f in report.faults:
        d = f.to_dict()
        out.append(f"fault {f.unit} ({d['fault']}) at mission t = {f.mission_t:.2f} s: "
                   f"{f.decision}{' (' + f.reason + ')' if f.reason else ''}; detected after "
                   f"{fmt(d['detection_latency_s'])} s, first recovery move after "
                   f"{fmt(d['first_move_latency_s'])} s, {f.steps} steps, min CM "
                   f"{fmt(d['measured_min_cm'], 4)}")
    return out


def configure(parser: Any) -> None:
    """Options of the mission flight (``python -m flight.mission_runner``; the ``fly`` command's
    mission options)."""
    parser.add_argument("swarm", metavar="SWARM", help="swarm file (YAML)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="SITL seconds per wall second for the embedded SITL (default 1)")
    parser.add_argument("--seed", type=int, default=None, help="noise seed of the SITL")
    parser.add_argument("--connect", metavar="ENDPOINT", action="append", default=[],
                        help="fly against a SITL already running at ENDPOINT")
    parser.add_argument("--inject", metavar="SPEC", action="append", default=[],
                        help='inject a fault at a mission time: "t=12,unit=u4,fault=unit" or '
                             '"...,fault=0+1" (rotors); repeatable')
    parser.add_argument("--no-recover", action="store_true",
                        help="on a fault, stop safely (hold, land) instead of recovering")
    parser.add_argument("--report", metavar="REPORT.json", default=None,
                        help="write the mission report (JSON) here")
    parser.add_argument("--log", metavar="LOG.csv", default=None,
                        help="write the measured states (t,unit,x,y,z,vx,vy,vz,roll,pitch,yaw)")
    parser.add_argument("--plot", metavar="FIG.png", default=None,
                        help="draw the CM over mission time with the faults and recoveries")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def run(args: Any) -> int:
    """Fly the mission; exit status 0 only when the report is ``ok``."""
    import sys

    from flight.log import StateRecorder, verdict_line, write_outputs
    from flight.mission import parse_inject
    from transformars.errors import UnsupportedError
    from transformars.swarmfile import load_swarm

    if args.speed <= 0:
        raise UnsupportedError(f"--speed must be positive, got {args.speed:g}")
    swarm = load_swarm(args.swarm)
    inject = [parse_inject(t, swarm.ids, swarm.unit_type.n_rotors) for t in args.inject]
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    recorder = StateRecorder() if args.log else None
    rep = fly_mission(args.swarm, inject=inject, speed=args.speed, seed=args.seed,
                      connect=tuple(args.connect),
                      params=RecoveryParams(recover=not args.no_recover),
                      on_progress=say, recorder=recorder)
    write_outputs(rep, report_path=args.report, recorder=recorder, log_path=args.log)
    if args.plot:
        plot_cm(rep, args.plot, title=f"{swarm.name}: {rep.outcome}")
    for line in fault_lines(rep):
        say(line)
    print(verdict_line(rep), file=sys.stdout if rep.ok else sys.stderr)
    return 0 if rep.ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m flight.mission_runner SWARM ...``: typed errors are one line and status
    1 or 2."""
    import argparse
    import sys

    from transformars.errors import SwarmFileError, TransforMARSError

    parser = argparse.ArgumentParser(prog="python -m flight.mission_runner",
                                     description="fly a swarm file's mission with in-flight "
                                                 "recovery from faults (embedded SITL)")
    configure(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except SwarmFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except TransforMARSError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

