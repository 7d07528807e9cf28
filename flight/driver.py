"""The flight driver: one flight as a phase machine, with recovery split into its steps.

:func:`fly` (and :class:`FlightDriver`) flies one validated ground set (take-off, the
reconfiguration toward the requested target, landing) on a connected transport, then the mission
legs, then the ground set's landing. Every set generated in the air is dry-run first
(:meth:`FlightDriver.vet`); one that fails is never sent: the fleet holds and lands. Each set sent
is in the report's ``flown``.

On a fault, :meth:`FlightDriver.recover` runs the steps of a recovery, each a method: **record**,
**triage** (land what cannot hold or whose piece has CM <= 0), **hold** (settle, take the faults
that came meanwhile, :meth:`FlightDriver.check_down`, snap to the grid), **re-plan**
(:func:`flight.recovery.plan_recovery` toward the requested shape), **validate**, **fly**;
``recover=False`` (``--no-recover``) holds and lands at the first fault instead. Anything else that
ends a flight is the fail-safe (:func:`flight.failsafe.hold_and_land`). A flight problem never
raises: it is in the :class:`flight.report.FlightReport`. docs/flight.md ("The flight driver") and
docs/recovery.md have the details."""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flight.cm_watch import ModelCm
from flight.detection import Signature, TrackingWatch
from flight.errors import FlightError, LinkLostError
from flight.failsafe import hold, hold_and_land, land_all, land_units
from flight.mission import FaultSpec, Mission
from flight.params import DriverParams
from flight.recovery import (
    FaultRecord,
    FleetState,
    as_fault,
    assess_pieces,
    fault_from_event,
    fault_signature,
    merge_fault,
    plan_recovery,
    snap_to_grid,
    warm_up,
)
from flight.report import FlightReport, FlownSet, Outcome, build_report
from flight.segment import FaultPolicy, SegmentResult, fly_segment
from flight.session import FlightAborted, Session, Watch
from flight.transport import EventKind, Transport, TransportEvent
from transformars.errors import InfeasibleError, TransforMARSError

__all__ = ["GroundSet", "FlightDriver", "fly", "execute", "Unrecoverable", "DOWN_MODES"]

DOWN_MODES = frozenset({"falling", "crashed"})
"""Modes (:attr:`flight.transport.UnitState.mode`) of a unit that is coming or came down
against its commands (the SITL's; a vehicle reporting neither is judged by ``flying``)."""


@dataclass(frozen=True)
class GroundSet:
    """The validated set a flight starts with, and what it was made for.

    Attributes
    ----------
    tset : trajectories.trajectory_set.TrajectorySet
        Starts on the ground (take-off, reconfiguration, landing).
    sha256 : str
        Its hash (:func:`trajectories.trajectory_set.set_sha256`).
    swarm : transformars.model.Swarm or None
        The swarm it was planned for (unit type, limits, planner weights, mission); None:
        the set alone (no re-planning: a fault holds and lands).
    target : dict of str to (int, int)
        The requested target cells (the plan asked for).
    validated : bool
        It passed the dry run (:func:`flight.pipeline.prepare`); False for a set handed to
        :func:`execute` as it is.
    """

    tset: Any
    sha256: str
    swarm: Any
    target: dict
    validated: bool = True


class Unrecoverable(FlightError):
    """A fault left nothing to resume: the units still up are landed (reason in the text)."""


def _world(cells: Mapping[str, Sequence[int]], origin: Sequence[float], w: float
           ) -> dict[str, tuple[float, float, float]]:
    return {u: (float(origin[0] + c[0] * w), float(origin[1] + c[1] * w), float(origin[2]))
            for u, c in cells.items()}


class FlightDriver:
    """One flight of a ground set, its mission and its recoveries (module docstring).

    Parameters
    ----------
    transport : Transport
        Connected; the units on the ground at the set's start.
    ground : GroundSet
    mission : Mission or None
        What to fly after the ground set's reconfiguration (None: land at once).
    params : DriverParams or None
    inject : sequence of FaultSpec
        Faults the flight side injects at their mission times (``--inject``; needs a
        transport with ``injects_faults``).
    on_progress : callable or None
        Receives one line of text per phase and step.
    """

    def __init__(self, transport: Transport, ground: GroundSet, *,
                 mission: Mission | None = None, params: DriverParams | None = None,
                 inject: Sequence[FaultSpec] = (),
                 on_progress: Callable[[str], None] | None = None) -> None:
        self.ground, self.swarm = ground, ground.swarm
        self.params = params or DriverParams()
        self.mission = mission
        self.inject = list(inject)
        self.say = on_progress or (lambda _line: None)
        m = ground.tset.manifest
        faults = {u: as_fault(e.get("fault")) for u, e in (m.get("units") or {}).items()}
        origin = tuple(float(v) for v in m.get("origin", (0.0, 0.0, 0.0)))
        self.w = float(m.get("spacing", 1.0))
        model_cm = None
        if self.swarm is not None:
            faults = {u.id: u.fault for u in self.swarm.units}
            model_cm = ModelCm(self.swarm.unit_type, self.w,
                               {u.id: u.efficiency for u in self.swarm.units})
        self.session = Session(transport, self.params, faults=faults, model_cm=model_cm,
                               origin=origin, on_line=self.say)
        initial = {u: tuple(c) for u, c in (m.get("initial") or {}).items()}
        self.state = FleetState(cells=initial, faults=self.session.known_faults, origin=origin,
                                altitude=float(m.get("altitude", 1.0)),
                                shape=tuple(tuple(c) for c in ground.target.values()) or None)
        self.known_specs = list(mission.faults if mission else ()) + self.inject
        self.tracking = (TrackingWatch(self.params.detection)
                         if self.params.detect_tracking and self.swarm is not None else None)
        self.flown: list[FlownSet] = []
        self.records: list[FaultRecord] = []
        self.recoveries: list[tuple[float, float]] = []
        self.steps_total = self.steps_done = 0
        self.waypoints_left = list(mission.waypoints) if mission else []
        self.hover_left = float(mission.hover_s) if mission else 0.0
        if self.swarm is not None:
            warm_up()

    # ------------------------------------------------------------------ sets
    def vet(self, tset: Any, plan_doc: Mapping | None, what: str) -> tuple[str, float]:
        """Dry-run a set generated in the air before it is sent; its hash and the wall
        seconds the dry run took. Raises FlightAborted (the fail-safe) when it fails."""
        from trajectories.trajectory_set import trajectory_set_sha256
        from trajectories.validate import validate

        w = _time.perf_counter()
        rep = validate(tset, plan_doc)
        if not rep.ok:
            fails = "; ".join(f"{c.name}: {c.detail}" for c in rep.checks if not c.ok)
            self.session.record(EventKind.OTHER, f"{what} not flown: failed the dry run: "
                                f"{fails}")
            raise FlightAborted(f"{what} failed the dry run, not flown: {fails}")
        return trajectory_set_sha256(tset), _time.perf_counter() - w

    def fly_set(self, tset: Any, sha256: str, phase: str, *, policy: FaultPolicy,
                validated: bool = True) -> SegmentResult:
        """Send one set (validated, but for a set given to :func:`execute`) and watch it;
        recorded in ``flown``."""
        s = self.session
        n = len(tset.manifest.get("steps", ()))
        if not self.params.recover:
            policy = FaultPolicy.AT_ONCE
        entry = len(self.flown)
        self.flown.append(FlownSet(phase, sha256, validated, s.mission_time(),
                                   s.mission_time(), n))
        self.steps_total += n
        try:
            res = fly_segment(s, tset, phase=phase, from_ground=phase == "ground",
                              policy=policy, tracking=self.tracking,
                              on_clock=self._clock_started)
        finally:
            self.flown[entry] = replace(self.flown[entry], t1=s.mission_time())
        self.steps_done += res.steps_done
        return res

    def _clock_started(self, t0: float) -> None:
        """A set's clock started: its start time in ``flown``; the ``--inject`` faults go in
        with the first take-off."""
        self.flown[-1] = replace(self.flown[-1], t0=t0 - self.session.t_takeoff)
        for f in self.inject:
            rotors = None if f.fault == "unit" else list(f.fault)
            self.session.transport.inject_fault(f.unit, rotors=rotors,
                                                at_time=self.session.t_takeoff + f.t)
        self.inject = []

    # ------------------------------------------------------------------ phases
    def fly_ground(self) -> None:
        """Take off and fly the ground set's reconfiguration (without its landing)."""
        tr = self.session.transport
        if self.inject and not tr.injects_faults:
            raise FlightAborted(f"this transport ({type(tr).__name__}) cannot inject faults "
                                "(--inject needs a simulated vehicle or a backend that plays "
                                "faults)", Outcome.REFUSED)
        m = self.ground.tset.manifest
        self.say(f"ground set: {len(m.get('steps', ()))} steps, sha256 "
                 f"{self.ground.sha256[:12]}")
        res = self.fly_set(self.ground.tset, self.ground.sha256, "ground",
                           policy=FaultPolicy.END_OF_MOVE, validated=self.ground.validated)
        if res.completed:
            self.state = replace(self.state, cells={u: tuple(c) for u, c in
                                                    (m.get("target") or {}).items()})
            return
        self.state = replace(self.state, cells=res.cells_after(
            self.ground.tset, self.state.cells, self.session.now(), 0.05))
        self.recover(res, "ground")

    def fly_mission(self) -> None:
        """The mission legs with their recoveries, until the waypoints and the hover are
        flown."""
        from trajectories.generate import generate_mission_legs
        from trajectories.profiles import Limits

        while True:
            faults = self.session.take_faults()
            if faults:
                self.recover(SegmentResult(False, tuple(faults), self.session.now(),
                                           self.session.now(), 0, None), "mission")
                continue
            if self.mission is None or (not self.waypoints_left and self.hover_left <= 1e-3):
                return
            self.check_down(())
            self._measure_origin()
            fl = self.swarm.flight
            tset = generate_mission_legs(
                self.state.cells, spacing=self.w, origin=self.state.origin,
                altitude=self.state.altitude, waypoints=self.waypoints_left,
                speed=self.mission.speed, hover_s=self.hover_left,
                limits=Limits(fl.max_velocity, fl.max_acceleration, fl.max_jerk),
                clearance=fl.clearance,
                geofence=None if fl.geofence is None else [list(p) for p in fl.geofence],
                unit_type=self.swarm.unit_type.name)
            sha, _ = self.vet(tset, None, "mission leg")
            times = tset.manifest["waypoint_times"]
            self.say(f"mission: {len(self.waypoints_left)} waypoints, hover "
                     f"{self.hover_left:.1f} s")
            res = self.fly_set(tset, sha, "mission", policy=FaultPolicy.AT_ONCE)
            if not res.completed:
                el = max(0.0, (res.t_detected or self.session.now()) - res.t0)
                legs_end = times[-1] if times else 0.0
                self.waypoints_left = self.waypoints_left[sum(1 for t in times if t <= el):]
                self.hover_left = max(0.0, self.hover_left - max(0.0, el - legs_end))
                self.recover(res, "mission")
                continue
            self.waypoints_left, self.hover_left = [], 0.0
            dx, dy, dz = tset.manifest["displacement"]  # the assembly is where the legs end
            o = self.state.origin
            self.state = replace(self.state, origin=(o[0] + dx, o[1] + dy, o[2]),
                                 altitude=self.state.altitude + dz)

    def land(self) -> None:
        """Land every unit still up (the ground set's landing duration), then disarm."""
        self.say("landing")
        ld = self.ground.tset.manifest.get("land")
        land_all(self.session, None if ld is None else float(ld["t1"]) - float(ld["t0"]))
        self.session.transport.arm(list(self.session.transport.unit_ids), False)

    # ------------------------------------------------------------------ recovery steps
    def recover(self, res: SegmentResult, phase: str) -> None:
        """The recovery steps, until no fault is pending (module docstring). Raises
        Unrecoverable when nothing is left to resume, FlightAborted for the fail-safe."""
        chain: list[FaultRecord] = []
        while res is not None and res.faults:
            wall0 = _time.perf_counter()
            recs = self.record_faults(res.faults, res.t_detected or self.session.now(), phase)
            chain.extend(recs)
            self.triage(recs)
            if not self.params.recover:
                for r in recs:
                    r.decision, r.reason = "failsafe", "recovery disabled (--no-recover)"
                raise FlightAborted(f"fault {recs[-1].unit} with --no-recover")
            try:
                self.hold_fleet(res, recs, chain)
            except FlightAborted as exc:  # e.g. a crash read while holding: the fail-safe
                for r in recs:
                    if r.decision != "failsafe":
                        r.decision, r.reason = "failsafe", exc.reason
                raise
            rp = self.replan(recs, wall0)
            if rp.tset is None:
                self._recovered(recs, chain, self.session.now(), self.session.now())
                return
            try:
                sha, val_s = self.vet(rp.tset, rp.plan_doc, "the recovery set")
            except FlightAborted as exc:
                for r in recs:
                    r.decision, r.reason = "failsafe", exc.reason
                raise
            for r in recs:
                r.validate_s = val_s
            self.say(f"  re-planned: {len(rp.plan.steps)} steps (min CM "
                     f"{rp.plan.min_cm if rp.plan.min_cm is not None else float('nan'):.4f}) "
                     f"in {rp.plan_s:.3f} s, generated in {rp.generate_s:.3f} s, validated "
                     f"in {val_s:.3f} s")
            self.state = replace(self.state, shape=tuple(
                tuple(c) for c in rp.plan_doc["target"].values()))
            res, phase = self.fly_recovery(rp, sha, recs, chain), "recovery"

    def record_faults(self, events: Sequence[TransportEvent], t_detected: float,
                      phase: str, decision: str = "") -> list[FaultRecord]:
        """Step 1: a record per fault event; the known faults updated."""
        out = []
        for ev in events:
            unit, fault = fault_from_event(ev, self.known_specs)
            rec = FaultRecord(unit, fault, float(ev.t), t_detected,
                              float(ev.t) - self.session.t_takeoff, phase, fault_signature(ev),
                              decision=decision)
            self.records.append(rec)
            out.append(rec)
            self.state.faults[unit] = merge_fault(self.state.faults.get(unit, "none"), fault)
            if not decision:
                self.say(f"fault at mission t = {rec.mission_t:.2f} s: {ev.detail} (detected "
                         f"{t_detected - float(ev.t):.3f} s later)")
        return out

    def _land_apart(self, units: Sequence[str], why: str) -> None:
        up = self.session.airborne(units)
        if up:
            land_units(self.session, up)
        for u in units:
            self.state.cells.pop(u, None)
            self.session.given_up.add(u)
        self.say(f"  landing {', '.join(units)}: {why}")

    def triage(self, recs: Sequence[FaultRecord]) -> None:
        """Step 2: land the units that could not hold their setpoints (the rest re-plan
        without them), then every piece that holds a faulty unit with CM <= 0."""
        for r in recs:
            if r.signature != Signature.TRACKING.value or r.unit not in self.state.cells:
                continue
            why = f"{r.unit} cannot hold its setpoint: landed, the rest re-plan without it"
            r.landed_pieces.append({"units": [r.unit], "cm": None})
            r.reason = why
            self.session.record(EventKind.OTHER, why, [r.unit])
            self._land_apart([r.unit], why)
        if self.swarm is None:
            return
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
            self.session.record(EventKind.OTHER, why, piece.units)
            self._land_apart(piece.units, why)

    def hold_fleet(self, res: SegmentResult, recs: list[FaultRecord],
                   chain: list[FaultRecord]) -> None:
        """Step 3: stop and settle; wait out the starts already sent (and hold again); take
        the faults that came meanwhile into this recovery; snap the bodies onto grid cells."""
        s = self.session
        hold(s, s.airborne(), 0.0)
        if self.state.cells:
            s.settle(self._flying(), self.params.settle_s)
            t = res.uploads.latest_pending_start(res.t0, s.now()) if res.uploads else None
            if t is not None:
                s.wait(t + 0.05)
                hold(s, s.airborne(), self.params.settle_s)
        more = s.take_faults()
        if more:
            merged = self.record_faults(more, s.now(), "hold", decision="merged")
            recs.extend(merged)
            chain.extend(merged)
            self.triage(recs)
        if not self.state.cells:
            for r in recs:
                r.decision, r.reason = "landed", r.reason or "no controllable piece left"
            raise Unrecoverable(f"uncontrollable after the fault of {recs[-1].unit}: "
                                f"{recs[-1].reason or 'no piece left'}")
        self.check_down(recs)
        self.snap()

    def replan(self, recs: Sequence[FaultRecord], wall0: float) -> Any:
        """Step 4: plan from where the swarm is toward the requested shape; generate."""
        try:
            rp = plan_recovery(self.swarm, self.state, min_cm=self.params.min_cm,
                               concurrent=self.params.concurrent)
        except TransforMARSError as exc:
            for r in recs:
                r.decision, r.reason = "landed", f"no controllable plan: {exc}"
                r.compute_wall_s = _time.perf_counter() - wall0
            self.say(f"  no controllable plan: {exc}; landing")
            raise Unrecoverable(f"no controllable plan after the fault of {recs[-1].unit}: "
                                f"{exc}") from None
        for r in recs:
            r.plan_s, r.generate_s = rp.plan_s, rp.generate_s
            r.compute_wall_s = _time.perf_counter() - wall0
            r.steps = len(rp.plan.steps)
            r.planned_min_cm = rp.plan.min_cm
            r.decision = r.decision or "recover"
        return rp

    def fly_recovery(self, rp: Any, sha: str, recs: Sequence[FaultRecord],
                     chain: Sequence[FaultRecord]) -> SegmentResult | None:
        """Step 6: fly the validated recovery; the result if a fault ended it, else None."""
        t_start = recs[0].t_fault
        steps = rp.tset.manifest["steps"]
        res = self.fly_set(rp.tset, sha, "recovery", policy=FaultPolicy.END_OF_MOVE)
        now = self.session.now()
        first_move = res.t0 + (steps[0]["t0"] if steps else 0.0)
        for r in recs:
            r.t_first_move, r.t_end, r.flight_time_s = first_move, now, now - first_move
            r.measured_min_cm = self.session.cm.min_between(t_start, now)
        if not res.completed:
            self.state = replace(self.state, cells=res.cells_after(
                rp.tset, self.state.cells, now, self.params.dock_delay_s))
            for r in recs:
                r.reason = "interrupted by another fault; re-planned from there"
            self.recoveries.append((t_start - self.session.t_takeoff,
                                    now - self.session.t_takeoff))
            return res
        self.state = replace(self.state, cells={u: tuple(c) for u, c in
                                                rp.plan_doc["target"].items()})
        self._recovered(recs, chain, first_move, now)
        self.say(f"  recovery flown in {now - res.t0:.1f} s; resuming the mission")
        more = self.session.take_faults()
        if more:
            return SegmentResult(False, tuple(more), now, now, 0, None)
        return None

    def _recovered(self, recs: Sequence[FaultRecord], chain: Sequence[FaultRecord],
                   first_move: float, now: float) -> None:
        t_start = recs[0].t_fault
        for r in recs:
            if r.t_first_move is None:
                r.t_first_move, r.t_end, r.flight_time_s = first_move, now, now - first_move
                r.measured_min_cm = self.session.cm.min_between(t_start, now)
        for r in chain:
            r.resumed = True
        self.recoveries.append((t_start - self.session.t_takeoff, now - self.session.t_takeoff))

    # ------------------------------------------------------------------ where the fleet is
    def _flying(self) -> list[str]:
        return [u for u in self.session.transport.unit_ids if u in self.state.cells]

    def check_down(self, recs: Sequence[FaultRecord]) -> None:
        """Before anything is planned from the measured states: fail safe when a unit the
        plan counts on came down without being told to (not flying any more, or in a mode of
        :data:`DOWN_MODES`: it crashed, tumbled or fell, reported or not; a real vehicle
        reports no crash). No set is made from a piece on the ground: the rest hold and
        land, and ``recs`` and the report say why. Raises FlightAborted."""
        st = self.session.transport.states()
        down = [u for u in self._flying() if u in st and u not in self.session.gone()
                and (not st[u].flying or st[u].mode in DOWN_MODES)]
        if not down:
            return
        by_mode: dict[str, list[str]] = {}
        for u in down:
            by_mode.setdefault(st[u].mode or "not flying", []).append(u)
        how = "; ".join(f"{', '.join(us)} ({m})" for m, us in by_mode.items())
        top = max(float(st[u].position[2]) for u in down)
        why = (f"{how} came down without being told to (crashed, tumbled or fell; highest at "
               f"z = {top:.2f} m): nothing is re-planned from a piece on the ground; the rest "
               f"hold and land")
        for r in recs:
            r.decision, r.reason = "failsafe", why
        self.session.record(EventKind.CRASH, why, down, source="flight side")
        self.say(f"  {why}")
        raise FlightAborted(why)

    def _measure_origin(self) -> None:
        """Re-estimate the grid origin and hover height from the measured positions."""
        st = self.session.transport.states()
        ids = [u for u in self._flying() if u in st]
        if not ids:
            return
        d = np.mean([st[u].position[:2] - np.array(self.state.cells[u]) * self.w for u in ids],
                    axis=0)
        z = float(np.mean([st[u].position[2] for u in ids]))
        self.state = replace(self.state, origin=(float(d[0]), float(d[1]),
                                                 self.state.origin[2]), altitude=z)
        self.session.origin = self.state.origin

    def snap(self) -> None:
        """Put every body back on grid cells (after a fault in the middle of a move), one
        body at a time, and dock the bodies that became grid-adjacent."""
        s = self.session
        st = s.transport.states()
        ids = [u for u in self._flying() if u in st]
        bodies = {u: st[u].body for u in ids}
        if len({bodies[u] for u in ids}) == 1:
            self._measure_origin()
            return
        try:
            cells, moves, origin = snap_to_grid(
                {u: st[u].position for u in ids}, {u: self.state.cells[u] for u in ids},
                bodies, self.state.origin, self.w, tolerance=self.params.snap_tolerance_m)
        except InfeasibleError as exc:
            raise Unrecoverable(f"after a fault in the middle of a move: {exc}") from None
        z = float(np.mean([st[u].position[2] for u in ids]))
        o = np.array(origin[:2])
        for b, dist in moves:  # one body at a time, the others hold
            us = [u for u in ids if bodies[u] == b]
            dur = max(1.0, dist / self.params.snap_speed_mps)
            self.say(f"  moving {', '.join(us)} {dist:.2f} m onto grid cells")
            for u in us:
                s.transport.go_to([u], (*(o + np.array(cells[u]) * self.w), z), 0.0, dur)
            s.sleep(dur + 0.2)
            s.settle(us, 1.0)
        self._dock_adjacent(ids, cells, bodies)
        self.state = replace(self.state, origin=origin, cells={**self.state.cells, **cells},
                             altitude=z)
        s.origin = origin

    def _dock_adjacent(self, ids: Sequence[str], cells: Mapping[str, tuple[int, int]],
                       bodies: Mapping[str, int]) -> None:
        from transformars.grid import components

        for comp in components([cells[u] for u in ids]):
            us = [ids[k] for k in comp]
            if len({bodies[u] for u in us}) < 2:
                continue
            for v in us[1:]:
                if bodies[v] == bodies[us[0]]:
                    continue
                for a in us:
                    if bodies[a] != bodies[v] and abs(cells[a][0] - cells[v][0]) + abs(
                            cells[a][1] - cells[v][1]) == 1:
                        self.session.transport.dock([a, v])
                        break
            self.session.sleep(0.3)

    # ------------------------------------------------------------------ the whole flight
    def run(self) -> FlightReport:
        """Ground set, mission, landing; the fail-safe on trouble. Returns the report (a
        flight problem never raises: it is in the report)."""
        wall0, t_start = _time.monotonic(), self.session.now()
        outcome, reason = Outcome.COMPLETED, "flown to the end and landed"
        s = self.session
        try:
            self.fly_ground()
            self.fly_mission()
            self.land()
        except Unrecoverable as exc:
            outcome, reason = Outcome.LANDED, str(exc)
            try:
                land_all(s, watch=Watch.LANDING)
            except FlightAborted as exc2:
                outcome, reason = exc2.outcome, f"{reason}; then {exc2.reason}"
        except FlightAborted as exc:
            outcome, reason = exc.outcome, exc.reason
            if outcome is Outcome.FAILSAFE:
                outcome, reason = hold_and_land(s, reason)
        except LinkLostError as exc:  # a command found the link gone
            outcome, reason = Outcome.LINK_LOST, str(exc)
        except FlightError as exc:  # e.g. a command the transport refused
            outcome, reason = hold_and_land(s, str(exc))
        s.drain()
        return self.report(outcome, reason, t_start, wall0)

    def report(self, outcome: Outcome, reason: str, t_start: float, wall0: float
               ) -> FlightReport:
        """The :class:`FlightReport` of the flight so far."""
        s = self.session
        o = self.state.origin
        m = self.ground.tset.manifest
        if self.swarm is None:  # the set alone: where its trajectories end
            end = {u: tr.evaluate(tr.duration)[:2]
                   for u, tr in self.ground.tset.trajectories.items()}
            landing = {u: (float(p[0]), float(p[1]), float(s.ground.get(u, o[2])))
                       for u, p in end.items()}
        else:  # the cells the last plan flown ends on, where the assembly is
            landing = _world({u: c for u, c in self.state.cells.items()
                              if u not in s.given_up}, o, self.w)
        target = _world(self.ground.target, m.get("origin", o), self.w)
        why = "; ".join(dict.fromkeys(r.reason for r in self.records
                                      if r.landed_pieces and r.reason)) or "see the faults"
        unresolved = not all(r.resumed or r.decision == "merged" for r in self.records)
        trace = tuple((round(t - s.t_takeoff, 4), c) for t, c in s.cm.trace())
        return build_report(
            outcome=outcome, reason=reason, events=s.events, states=s.transport.states(),
            ids=s.transport.unit_ids, target=target, landing_target=landing,
            tolerance=self.params.target_tolerance_m, landed_apart=sorted(s.given_up),
            unresolved=unresolved, why_apart=why,
            max_tracking_error=s.max_tracking_error,
            duration=max(0.0, s.now() - t_start), wall_time=_time.monotonic() - wall0,
            steps_total=self.steps_total, steps_done=self.steps_done,
            min_faulty_cm=s.min_faulty_cm, flown=tuple(self.flown),
            faults=tuple(self.records), cm_trace=trace, recoveries=tuple(self.recoveries),
            mission=None if self.mission is None else self.mission.to_dict(),
            t_takeoff=s.t_takeoff)


def fly(transport: Transport, ground: GroundSet, *, mission: Mission | None = None,
        params: DriverParams | None = None, inject: Sequence[FaultSpec] = (),
        on_progress: Callable[[str], None] | None = None) -> FlightReport:
    """Fly ``ground`` (and ``mission``) on a connected transport; blocks until landed.

    See :class:`FlightDriver`. Returns the :class:`flight.report.FlightReport`;
    ``report.ok`` is the verdict.
    """
    return FlightDriver(transport, ground, mission=mission, params=params, inject=inject,
                        on_progress=on_progress).run()


def execute(transport: Transport, tset: Any, params: DriverParams | None = None, *,
            faulty: Sequence[str] = (), on_progress: Callable[[str], None] | None = None
            ) -> FlightReport:
    """Fly a set on its own, as it is (the caller has validated it: :func:`flight.pipeline.
    prepare` does); without a swarm file nothing can be re-planned: a fault holds and lands.

    Parameters
    ----------
    transport : Transport
        Connected.
    tset : trajectories.trajectory_set.TrajectorySet
        Starts on the ground.
    params : DriverParams or None
    faulty : sequence of str
        Units known faulty (for the CM watch).
    on_progress : callable or None
    """
    from trajectories.trajectory_set import trajectory_set_sha256

    params = replace(params or DriverParams(), recover=False)
    target = {u: tuple(c) for u, c in (tset.manifest.get("target") or {}).items()}
    ground = GroundSet(tset, trajectory_set_sha256(tset), None, target, validated=False)
    drv = FlightDriver(transport, ground, params=params, on_progress=on_progress)
    for u in faulty:
        if drv.session.known_faults.get(u, "none") == "none":
            drv.session.known_faults[u] = "unit"
    return drv.run()
