"""The simulated swarm's firmware and clock: a Python API over the world, without any I/O.

:class:`Sim` owns a :class:`~sim_backend.world.World` and plays the part of every unit's
firmware: it takes the protocol's commands (arm, take-off, land, go-to, trajectory memory and
start, streamed setpoints, dock, undock, stop, emergency stop), schedules them (command latency,
start times in the future, injected faults, the swarm file's mission faults), runs the link
watchdog (hold, then land, when the flight side's heartbeat stops), steps the world with its
fixed step, and hands back measured states, events and acknowledgements as protocol messages.

The Zenoh server (:mod:`sim_backend.server`) is one front end; the CRTP and MAVLink endpoints of
later issues are others, mapped onto the same :class:`Sim`.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_backend import protocol as p
from sim_backend import world as W
from sim_backend.brake import AT_REST, BRAKE_ACCELERATION, BRAKE_JERK, brake_piece
from sim_backend.protocol import EventKind, Mode, StateFlags
from transformars.model import Swarm, effective_efficiency

__all__ = ["SimOptions", "CommandResult", "Sim", "parse_fault"]


@dataclass(frozen=True)
class SimOptions:
    """Firmware-side options of the SITL.

    Attributes
    ----------
    latency : float
        One-way link latency, s of SITL time: every command takes effect that much later and
        the published states are that old.
    heartbeat_timeout : float
        Wall seconds without the flight side's heartbeat after which a unit holds (as the
        Crazyflie supervisor's 500 ms setpoint watchdog).
    failsafe_hold : float
        Wall seconds of that hold before the unit lands by itself.
    failsafe_land_speed : float
        Descent speed of the fail-safe landing, m/s.
    mission_faults : bool
        Inject the swarm file's ``mission.faults`` (times from the first take-off).
    event_log_size : int
        Events kept in :attr:`Sim.event_log`.
    stream_watchdog : bool
        The Crazyflie's commander watchdog on streamed setpoints (:class:`~sim_backend.
        protocol.Setpoint`): a flying unit whose latest one is older than
        :data:`STREAM_LEVEL_OUT_S` (SITL s) holds where it is (a Crazyflie levels out and
        sinks), older than :data:`STREAM_SHUTDOWN_S` its motors stop (emergency-stopped: it
        falls), each with a WATCHDOG event; a high-level command ends the watch. Off: the
        latest setpoint holds (PX4-like vehicles of the MAVLink endpoints have their own
        offboard rules).
    fault_declare_delay : float
        Rigid physics: SITL seconds from a fault to its declaration (the FAULT event), before
        which the body's controller does not know it and keeps allocating to the failed rotors
        (point physics has no allocation: the event comes at once). ``inf``: the SITL never
        declares a fault (nor sends its FAULT event), as a real vehicle that does not detect
        it; only the flight side's :class:`~sim_backend.protocol.DeclareFault` does.
    brake_acceleration, brake_jerk : float
        Limits of the hold's stop (a Stop command, the link watchdog's hold) for a unit whose
        setpoint moves, m/s^2 and m/s^3 (:mod:`sim_backend.brake`).
    """

    latency: float = 0.0
    heartbeat_timeout: float = 0.5
    failsafe_hold: float = 0.5
    failsafe_land_speed: float = 0.3
    mission_faults: bool = True
    event_log_size: int = 10000
    fault_declare_delay: float = 0.1
    brake_acceleration: float = BRAKE_ACCELERATION
    brake_jerk: float = BRAKE_JERK
    stream_watchdog: bool = False

    def __post_init__(self) -> None:
        if self.latency < 0 or not math.isfinite(self.latency):
            raise ValueError(f"latency must be >= 0 s, got {self.latency}")
        if self.heartbeat_timeout <= 0 or self.failsafe_hold < 0:
            raise ValueError("heartbeat_timeout must be > 0 s and failsafe_hold >= 0 s")
        if not self.fault_declare_delay >= 0:
            raise ValueError(f"fault_declare_delay must be >= 0 s, got "
                             f"{self.fault_declare_delay}")
        if self.failsafe_land_speed <= 0:
            raise ValueError("failsafe_land_speed must be > 0 m/s")
        if not (self.brake_acceleration > 0 and self.brake_jerk > 0
                and math.isfinite(self.brake_acceleration) and math.isfinite(self.brake_jerk)):
            raise ValueError("brake_acceleration and brake_jerk must be finite and > 0")


@dataclass(frozen=True)
class CommandResult:
    """Outcome of one command: ``ok`` and, when refused, why."""

    ok: bool
    text: str = ""


def parse_fault(fault: object, n_rotors: int) -> tuple[p.FaultKind, int]:
    """(kind, rotor mask) of a swarm-file style fault: ``"unit"`` or a list of rotor indices."""
    if fault == "unit":
        return p.FaultKind.UNIT, 0
    if isinstance(fault, (list, tuple)) and fault:
        mask = 0
        for k in fault:
            k = int(k)
            if not 0 <= k < n_rotors:
                raise ValueError(f"rotor {k} outside 0..{n_rotors - 1}")
            mask |= 1 << k
        return p.FaultKind.ROTORS, mask
    raise ValueError(f"a fault is 'unit' or a list of rotor indices, got {fault!r}")


@dataclass
class _Memory:
    pieces: np.ndarray  # (total, 33)
    filled: np.ndarray  # (total,) bool


_FLYING = W.FLYING_MODES
_CRASHED, _LANDED = int(Mode.CRASHED), int(Mode.LANDED)
_FLAG_BITS = np.array([int(f) for f in (
    StateFlags.ARMED, StateFlags.AIRBORNE, StateFlags.CRASHED, StateFlags.CM_NONPOSITIVE,
    StateFlags.FAULTY, StateFlags.LINK_LOST, StateFlags.FAILSAFE, StateFlags.GEOFENCE,
    StateFlags.EMERGENCY_STOPPED, StateFlags.SILENCED, StateFlags.DOCKED)], dtype=np.int64)
"""The flag of each row of the boolean table ``Sim._flags`` builds, in its order."""

STREAM_LEVEL_OUT_S = 0.5
"""``COMMANDER_WDT_TIMEOUT_STABILIZE``: SITL s without a streamed setpoint before the
watchdog holds the unit (:attr:`SimOptions.stream_watchdog`)."""
STREAM_SHUTDOWN_S = 2.0
"""``COMMANDER_WDT_TIMEOUT_SHUTDOWN``: SITL s without one before its motors stop."""
_HIGH_LEVEL = (p.Takeoff, p.Land, p.GoTo, p.StartTrajectory, p.Stop, p.EmergencyStop)
"""Commands after which the unit's setpoints are no longer streamed (the watch ends)."""

_STATE_DTYPE = np.dtype([("pos", "<f4", (3,)), ("vel", "<f4", (3,)), ("yaw", "<f4"),
                         ("cm", "<f4"), ("body", "<u4"), ("flags", "<u2"), ("mode", "u1"),
                         ("roll", "<f4"), ("pitch", "<f4"), ("rotor_cmd", "<u2", (4,))])
"""One State record after its id and time (protocol ``<3f3fffIHBff4H``, 55 bytes, packed)."""


class Sim:
    """The SITL swarm: world, firmware, scheduler and link watchdog (no I/O).

    Parameters
    ----------
    swarm : Swarm
        The swarm file (unit type, cells, faults, geofence, mission).
    config : WorldConfig, optional
        Physics (step, gains, noise, seed, tolerances).
    options : SimOptions, optional
        Latency, link watchdog and mission faults.

    Notes
    -----
    Unit commands are given by unit id (``None`` for every unit). :meth:`submit` queues a
    protocol command as the link delivers it (after the latency) and answers with an
    :class:`~sim_backend.protocol.Ack` in :meth:`pop_acks`; the direct methods (:meth:`arm`,
    :meth:`takeoff`, ...) apply at once and return a :class:`CommandResult`. Time advances
    only through :meth:`advance` / :meth:`run_until`.
    """

    def __init__(self, swarm: Swarm, config: W.WorldConfig | None = None,
                 options: SimOptions | None = None) -> None:
        self.swarm = swarm
        self.options = options or SimOptions()
        self.world = W.make_world(swarm, config)
        n = self.world.n_units
        self.ids = self.world.ids
        self._index = {u: k for k, u in enumerate(self.ids)}
        self._id_prefix = [p._str(u) for u in self.ids]
        self._declared_faulty = swarm.faulty_mask().copy()
        self.memory: list[dict[int, _Memory]] = [dict() for _ in range(n)]
        self._queue: list[tuple[float, int, str, tuple]] = []
        self._order = itertools.count()
        self._events: list[p.Event] = []
        self._acks: list[p.Ack] = []
        self.event_log: deque[p.Event] = deque(maxlen=self.options.event_log_size)
        self.malformed = 0
        self.rejected = 0
        # link
        self.last_heard = np.full(n, np.nan)  # wall time each unit last heard the flight side
        self.link_lost = np.zeros(n, dtype=bool)
        self.failsafe = np.zeros(n, dtype=bool)  # holding or landing because of link loss
        self._failsafe_since = np.full(n, np.nan)  # wall time the hold began
        self._failsafe_landing = np.zeros(n, dtype=bool)
        self.silenced = np.zeros(n, dtype=bool)
        # commander watchdog: SITL time of each unit's latest streamed setpoint (NaN: none
        # streamed since the last high-level command), and whether it holds for lack of one
        self._stream_rx = np.full(n, np.nan)
        self._stream_held = np.zeros(n, dtype=bool)
        self._took_off = False
        self._history: deque[tuple] = deque(
            maxlen=max(1, int(math.ceil(self.options.latency / self.world.config.dt)) + 1)
        )
        self._snapshot()

    # -------------------------------------------------------------- basics

    @property
    def t(self) -> float:
        """SITL time, s."""
        return self.world.t

    @property
    def dt(self) -> float:
        """Integration step, s."""
        return self.world.config.dt

    @property
    def n_units(self) -> int:
        """Number of units."""
        return self.world.n_units

    def index(self, uid: str) -> int:
        """Index of unit ``uid`` (KeyError with the id if unknown)."""
        try:
            return self._index[uid]
        except KeyError:
            raise KeyError(f"no unit has id {uid!r}") from None

    def positions(self) -> np.ndarray:
        """True unit positions, shape (n, 3), m."""
        return W.unit_positions(self.world)

    def faulty(self, world: W.World | None = None) -> np.ndarray:
        """Units with a declared or injected fault, shape (n,), by the rotors ``world`` (None:
        the current one) knows failed."""
        w = self.world if world is None else world
        return self._declared_faulty | (w.known < 1.0).any(axis=1)

    def unit_cm(self) -> np.ndarray:
        """CM of each unit's body, shape (n,) (NaN: large healthy body, not computed)."""
        return self.world.bcm[self.world.ubody]

    # -------------------------------------------------------------- events

    def _emit(self, kind: EventKind, units: Sequence[int] | Sequence[str], text: str = "",
              t: float | None = None, rotor_mask: int = 0) -> None:
        names = tuple(self.ids[u] if isinstance(u, (int, np.integer)) else str(u) for u in units)
        ev = p.Event(kind, self.t if t is None else t, names[:255], text, int(rotor_mask))
        self._events.append(ev)
        self.event_log.append(ev)

    def pop_events(self) -> list[p.Event]:
        """Events since the last call (oldest first)."""
        out, self._events = self._events, []
        return out

    def pop_acks(self) -> list[p.Ack]:
        """Acknowledgements of submitted commands since the last call."""
        out, self._acks = self._acks, []
        return out

    def note_malformed(self, key: str, error: Exception | str) -> None:
        """Count a message that failed to decode and publish a MALFORMED event."""
        self.malformed += 1
        self._emit(EventKind.MALFORMED, (), f"rejected message on {key}: {error}")

    # -------------------------------------------------------------- scheduling

    def _schedule(self, at: float, kind: str, payload: tuple) -> None:
        heapq.heappush(self._queue, (at, next(self._order), kind, payload))

    def submit(self, uid: str | None, msg: p.Command, seq: int = 0) -> None:
        """Deliver a protocol command to unit ``uid`` (``None``: every unit) over the link.

        It takes effect after the configured latency, at a step boundary; the unit answers
        with an Ack (see :meth:`pop_acks`). Commands to a silenced unit are lost, as on a cut
        link.
        """
        if uid is not None:
            k = self.index(uid)
            if self.silenced[k]:
                return
        self._schedule(self.t + self.options.latency, "cmd", (uid, msg, seq))

    def inject_fault(self, uid: str, fault: object, at_time: float | None = None) -> None:
        """Fail rotors (a list of rotor indices) or the whole unit (``"unit"``) at SITL time
        ``at_time`` (default: now, at the next step)."""
        kind, mask = parse_fault(fault, self.world.unit_type.n_rotors)
        self.index(uid)
        self._schedule(self.t if at_time is None or at_time < 0 else at_time, "fault",
                       (uid, kind, mask))

    def silence(self, uid: str, at_time: float | None = None, duration: float = 0.0) -> None:
        """Cut unit ``uid``'s link at ``at_time`` for ``duration`` s (0: for good)."""
        self.index(uid)
        self._schedule(self.t if at_time is None or at_time < 0 else at_time, "silence",
                       (uid, float(duration)))

    def control(self, msg: p.InjectFault | p.SilenceUnit) -> None:
        """Apply a sim-control message (Shutdown is the server's business)."""
        if isinstance(msg, p.InjectFault):
            if msg.kind is p.FaultKind.UNIT:
                fault: object = "unit"
            else:
                fault = [k for k in range(16) if msg.rotor_mask >> k & 1]
            self.inject_fault(msg.unit, fault, msg.at_time)
        elif isinstance(msg, p.SilenceUnit):
            self.silence(msg.unit, msg.at_time, msg.duration)

    def _run_due(self) -> None:
        while self._queue and self._queue[0][0] <= self.t + 1e-12:
            _, _, kind, payload = heapq.heappop(self._queue)
            if kind == "cmd":
                uid, msg, seq = payload
                targets = range(self.n_units) if uid is None else [self.index(uid)]
                for k in targets:
                    if self.silenced[k]:
                        continue
                    res = self.execute(k, msg)
                    self._acks.append(p.Ack(
                        self.ids[k], seq, int(msg.TYPE),
                        p.AckStatus.OK if res.ok else p.AckStatus.REJECTED, self.t,
                        res.text[:255],
                    ))
            elif kind == "fault":
                self._apply_fault(*payload)
            elif kind == "declare":
                k, text, failed = payload
                self.world = W.declare_faults(self.world, k)
                self._emit(EventKind.FAULT, [k], text, rotor_mask=failed)
            elif kind == "silence":
                uid, duration = payload
                k = self.index(uid)
                self.silenced[k] = True
                self._emit(EventKind.FAULT, [k], f"{uid}: link cut by fault injection"
                           + (f" for {duration:g} s" if duration > 0 else ""))
                if duration > 0:
                    self._schedule(self.t + duration, "unsilence", (uid,))
            elif kind == "unsilence":
                k = self.index(payload[0])
                self.silenced[k] = False
                self._emit(EventKind.LINK_RESTORED, [k], f"{payload[0]}: link back")
            elif kind == "start":
                k, args = payload
                self._start_now(k, *args)
            elif kind == "dock":
                self._scheduled_dock(*payload)
            elif kind == "release":
                self.world = W.begin_release(self.world, list(payload[0]))
            elif kind == "undock":
                self.world, evs = W.undock(self.world, list(payload[0]))
                self._world_events(evs)

    def _scheduled_dock(self, k: int, partners: tuple[int, ...], at_time: float) -> None:
        try:
            self.world, evs = W.dock(self.world, k, list(partners))
        except W.DockRejected as exc:
            if self.t + self.dt <= at_time + p.DOCK_WINDOW + 1e-9:
                # not in place yet: try again on the next step
                self._schedule(self.t + self.dt, "dock", (k, partners, at_time))
            else:
                self.rejected += 1
                self._emit(EventKind.REJECTED, [k, *partners],
                           f"scheduled dock (t={at_time:.3f} s) refused after "
                           f"{p.DOCK_WINDOW:g} s: {exc}")
            return
        self._world_events(evs)

    # -------------------------------------------------------------- faults

    def _apply_fault(self, uid: str, kind: p.FaultKind, mask: int) -> None:
        k = self.index(uid)
        n_r = self.world.unit_type.n_rotors
        if kind is p.FaultKind.UNIT:
            fault: object = "unit"
            what = "whole unit failed"
        else:
            fault = tuple(r for r in range(n_r) if mask >> r & 1)
            what = "rotor" + ("s " if len(fault) > 1 else " ") + ", ".join(map(str, fault)) + \
                " failed"
        before = float(self.world.bcm[self.world.ubody[k]])
        old_eff = tuple(float(e) for e in self.world.eff[k])
        eff = effective_efficiency(fault, old_eff, n_r)
        delay = self.options.fault_declare_delay
        later = self.world.config.physics == "rigid" and delay > 0
        self.world = W.set_efficiency(self.world, k, np.array(eff), declared=not later)
        after = float(self.world.bcm[self.world.ubody[k]])
        if kind is p.FaultKind.UNIT:
            failed = p.WHOLE_UNIT_MASK
        else:  # the rotors this fault stopped (one that had failed already is no news)
            failed = sum(1 << r for r in range(n_r) if old_eff[r] > 0.0 and eff[r] == 0.0)
        text = f"{uid}: {what}; body CM {before:.4f} -> {after:.4f}"
        if later:  # the controller learns of it when the SITL declares it (never: inf)
            if math.isfinite(delay):
                self._schedule(self.t + delay, "declare", (k, text, failed))
            return
        self._emit(EventKind.FAULT, [k], text, rotor_mask=failed)

    def _schedule_mission_faults(self) -> None:
        mission = self.swarm.mission or {}
        for f in mission.get("faults") or ():
            self.inject_fault(str(f["unit"]), f["fault"], self.t + float(f["t"]))

    # -------------------------------------------------------------- commands

    def _setpoint4(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Current setpoint (x, y, z, yaw), velocity and acceleration of unit k."""
        w = self.world
        if _FLYING[w.mode[k]] and not w.estop[k]:
            sp = w.sp[k]
            return (np.r_[sp[0:3], sp[9]], np.r_[sp[3:6], 0.0], np.r_[sp[6:9], 0.0])
        pos = W.unit_positions(w)[k]
        return np.r_[pos, w.byaw[w.ubody[k]]], np.zeros(4), np.zeros(4)

    def _flying(self, k: int) -> bool:
        w = self.world
        return bool(_FLYING[w.mode[k]] and not w.estop[k])

    def _motion_check(self, k: int, need_flying: bool = True) -> CommandResult | None:
        w = self.world
        if self.link_lost[k]:
            return CommandResult(False, "link lost: fail-safe in progress")
        if w.mode[k] == Mode.CRASHED:
            return CommandResult(False, "crashed")
        if w.estop[k]:
            return CommandResult(False, "emergency-stopped: re-arm on the ground first")
        if not w.armed[k]:
            return CommandResult(False, "not armed")
        if w.mode[k] == Mode.FALLING:
            return CommandResult(False, "falling (body not airworthy)")
        if need_flying and not self._flying(k):
            return CommandResult(False, "not flying: take off first")
        return None

    def _plan(self, k: int, goal: np.ndarray, duration: float, mode: Mode) -> None:
        p0, v0, a0 = self._setpoint4(k)
        goal = np.asarray(goal, dtype=float).copy()
        goal[3] = p0[3] + float(W._wrap(goal[3] - p0[3]))
        coef = W.smooth_piece(p0, goal, duration, v0, a0)
        self.world = W.start_plan(self.world, [k], coef[None], np.array([duration]), mode)
        self.failsafe[k] = False

    def execute(self, unit: int | str, msg: p.Command) -> CommandResult:
        """Apply one protocol command to one unit now; the result says whether it was done."""
        k = self.index(unit) if isinstance(unit, str) else int(unit)
        try:
            res = self._execute(k, msg)
        except W.DockRejected as exc:
            res = CommandResult(False, str(exc))
        except KeyError as exc:  # a partner or group member that does not exist
            res = CommandResult(False, str(exc.args[0]) if exc.args else "unknown unit")
        if not res.ok:
            self.rejected += 1
            self._emit(EventKind.REJECTED, [k], f"{type(msg).__name__} refused: {res.text}")
        elif isinstance(msg, p.Setpoint):
            self._stream_rx[k] = self.t
            self._stream_held[k] = False
        elif isinstance(msg, _HIGH_LEVEL):
            self._stream_rx[k] = np.nan
        return res

    def _execute(self, k: int, msg: p.Command) -> CommandResult:
        w = self.world
        if isinstance(msg, p.Arm):
            if msg.armed:
                if w.mode[k] == Mode.CRASHED:
                    return CommandResult(False, "crashed")
                if w.estop[k] and w.airborne[w.ubody[k]]:
                    return CommandResult(False, "emergency-stopped in the air")
                self.world = W.set_mode(w, [k], Mode(int(w.mode[k])), armed=True, estop=False)
                return CommandResult(True)
            if self._flying(k):
                return CommandResult(False, "flying: land first")
            self.world = W.set_mode(w, [k], Mode(int(w.mode[k])), armed=False)
            return CommandResult(True)
        if isinstance(msg, p.UploadTrajectory):
            return self._upload(k, msg)
        if isinstance(msg, p.DeclareFault):  # the flight side's detection: rotors to leave out
            rotors = msg.rotors(w.unit_type.n_rotors)
            self.world = W.declare_rotors(w, k, rotors)
            return CommandResult(True, "declared rotor" + ("s " if len(rotors) > 1 else " ")
                                 + ", ".join(map(str, rotors)) + " failed")
        if isinstance(msg, p.EmergencyStop):
            b = w.ubody[k]
            mode = Mode.FALLING if w.airborne[b] else Mode.IDLE
            self.world = W.set_mode(w, [k], mode, armed=False, estop=True)
            return CommandResult(True)
        if isinstance(msg, p.Stop):
            if self.link_lost[k]:
                return CommandResult(False, "link lost: fail-safe in progress")
            if self._flying(k):
                self._hold_here(k)
            return CommandResult(True)
        if isinstance(msg, p.Dock):
            if self.swarm.independent:
                return CommandResult(False, "independent vehicles (units with positions) never "
                                            "dock")
            idx = [self.index(u) for u in msg.with_units]
            if msg.at_time > self.t + 1e-12:
                self._schedule(msg.at_time, "dock", (k, tuple(idx), float(msg.at_time)))
                return CommandResult(True, f"scheduled at t={msg.at_time:.3f} s")
            self.world, evs = W.dock(self.world, k, idx)
            self._world_events(evs)
            return CommandResult(True)
        if isinstance(msg, p.Undock):
            # rigid bodies release first (each piece's rotors take over its weight), then
            # split: at ``at_time``, or release_time after a command for at once
            group = tuple([k] + [self.index(u) for u in msg.group])
            rel = W.release_time(w)
            if msg.at_time > self.t + 1e-12:
                self._schedule(max(msg.at_time - rel, self.t), "release", (group,))
                self._schedule(msg.at_time, "undock", (group,))
                return CommandResult(True, f"scheduled at t={msg.at_time:.3f} s")
            if rel > 0:
                self.world = W.begin_release(w, group)
                self._schedule(self.t + rel, "undock", (group,))
                return CommandResult(True, f"released, splits at t={self.t + rel:.3f} s")
            self.world, evs = W.undock(w, list(group))
            self._world_events(evs)
            return CommandResult(True)
        if isinstance(msg, p.Takeoff):
            bad = self._motion_check(k, need_flying=False)
            if bad:
                return bad
            cm = float(w.bcm[w.ubody[k]])
            if cm <= 0 and w.config.physics == "point":  # rigid bodies: the physics decides
                return CommandResult(False, f"body CM {cm:.4f} <= 0: cannot take off")
            p0, _, _ = self._setpoint4(k)
            goal = np.r_[p0[0:2], msg.height, p0[3]]
            self._plan(k, goal, msg.duration, Mode.TAKEOFF)
            if not self._took_off:
                self._took_off = True
                if self.options.mission_faults:
                    self._schedule_mission_faults()
            return CommandResult(True)
        if isinstance(msg, p.Land):
            bad = self._motion_check(k)
            if bad:
                return bad
            p0, _, _ = self._setpoint4(k)
            self._plan(k, np.r_[p0[0:2], msg.height, p0[3]], msg.duration, Mode.LANDING)
            return CommandResult(True)
        if isinstance(msg, p.GoTo):
            bad = self._motion_check(k)
            if bad:
                return bad
            p0, _, _ = self._setpoint4(k)
            goal = np.array([msg.x, msg.y, msg.z, msg.yaw], dtype=float)
            if msg.relative:
                goal = goal + p0
            self._plan(k, goal, msg.duration, Mode.GO_TO)
            return CommandResult(True)
        if isinstance(msg, p.StartTrajectory):
            bad = self._motion_check(k)
            if bad:
                return bad
            mem = self.memory[k].get(msg.trajectory_id)
            if mem is None:
                return CommandResult(False, f"trajectory {msg.trajectory_id} was never uploaded")
            if not mem.filled.all():
                missing = np.nonzero(~mem.filled)[0]
                return CommandResult(
                    False, f"trajectory {msg.trajectory_id} misses pieces {missing.tolist()}"
                )
            pieces = mem.pieces.copy()
            args = (pieces, msg.time_scale, msg.relative, msg.reverse,
                    self.t if msg.start_time < 0 else float(msg.start_time))
            if msg.start_time > self.t + 1e-12:
                self._schedule(msg.start_time, "start", (k, args))
                return CommandResult(True, f"scheduled at t={msg.start_time:.3f} s")
            self._start_now(k, *args)
            return CommandResult(True)
        if isinstance(msg, p.Setpoint):
            bad = self._motion_check(k, need_flying=False)
            if bad:
                return bad
            if not self._flying(k):
                cm = float(w.bcm[w.ubody[k]])
                if cm <= 0 and w.config.physics == "point":
                    return CommandResult(False, f"body CM {cm:.4f} <= 0: cannot take off")
            self.world = W.set_stream(self.world, [k], np.r_[msg.pos, msg.vel, msg.acc, msg.yaw])
            self.failsafe[k] = False
            return CommandResult(True)
        return CommandResult(False, f"unsupported command {type(msg).__name__}")

    def _start_now(self, k: int, pieces: np.ndarray, scale: float, relative: bool,
                   reverse: bool, t0: float) -> None:
        if not self._flying(k) or self.link_lost[k]:
            self._emit(EventKind.REJECTED, [k], "scheduled trajectory start dropped: unit is "
                       "no longer flying or its link is lost")
            self.rejected += 1
            return
        coef = pieces[:, :32].reshape(-1, 4, 8)
        dur = pieces[:, 32]
        shift = np.zeros(4)
        if relative:
            p0, _, _ = self._setpoint4(k)
            first = coef[-1] if reverse else coef[0]
            if reverse:
                tl = dur[-1]
                start = first @ (tl ** np.arange(8))
            else:
                start = first[:, 0]
            shift[:3] = p0[:3] - start[:3]
        self.world = W.start_plan(self.world, [k], coef, dur, Mode.TRAJECTORY, t0=t0,
                                  scale=scale, reverse=reverse, shift=shift)
        self.failsafe[k] = False

    def _upload(self, k: int, msg: p.UploadTrajectory) -> CommandResult:
        total = int(msg.total_pieces)
        mem = self.memory[k].get(msg.trajectory_id)
        if msg.piece_offset == 0 or mem is None:
            mem = _Memory(np.zeros((total, p.PIECE_FLOATS)), np.zeros(total, dtype=bool))
        elif len(mem.filled) != total:
            pieces = np.zeros((total, p.PIECE_FLOATS))
            filled = np.zeros(total, dtype=bool)
            m = min(total, len(mem.filled))
            pieces[:m], filled[:m] = mem.pieces[:m], mem.filled[:m]
            mem = _Memory(pieces, filled)
        rows = np.asarray(msg.pieces, dtype=float)
        a = msg.piece_offset
        mem.pieces[a : a + len(rows)] = rows
        mem.filled[a : a + len(rows)] = True
        self.memory[k][msg.trajectory_id] = mem
        return CommandResult(True)

    def _hold_here(self, k: int) -> None:
        """Hold: where the unit is measured if its setpoint is at rest, else brake from the
        setpoint along a smooth, limited stop and hold where it ends (:mod:`sim_backend.brake`;
        a velocity step would ask for the whole tilt at once)."""
        w = self.world
        p0, v0, a0 = self._setpoint4(k)
        if max(np.abs(v0[:3]).max(), np.abs(a0[:3]).max()) < AT_REST:
            pos = w.meas_pos[k]
            self.world = W.set_hold(w, [k], np.r_[pos, w.byaw[w.ubody[k]]])
            return
        o = self.options
        _, duration, coef = brake_piece(p0, v0, a0, o.brake_acceleration, o.brake_jerk)
        self.world = W.start_plan(self.world, [k], coef[None], np.array([duration]),
                                  Mode.GO_TO)

    # convenience wrappers (immediate) ------------------------------------

    def arm(self, uid: str, armed: bool = True) -> CommandResult:
        """Arm (or disarm) a unit now."""
        return self.execute(uid, p.Arm(armed))

    def takeoff(self, uid: str, height: float, duration: float) -> CommandResult:
        """Take off to ``height`` m (absolute z) in ``duration`` s, now."""
        return self.execute(uid, p.Takeoff(height, duration))

    def land(self, uid: str, duration: float, height: float = 0.0) -> CommandResult:
        """Land to ``height`` m in ``duration`` s, now; motors off at the end."""
        return self.execute(uid, p.Land(duration, height))

    def go_to(self, uid: str, goal: Sequence[float], yaw: float, duration: float,
              relative: bool = False) -> CommandResult:
        """Fly to ``goal`` (x, y, z) m, ``yaw`` rad, in ``duration`` s, now."""
        return self.execute(uid, p.GoTo(*map(float, goal), yaw, duration, relative))

    def upload_trajectory(self, uid: str, trajectory_id: int, pieces: np.ndarray,
                          piece_offset: int = 0) -> CommandResult:
        """Write Poly4D pieces (rows of 33 floats) into the unit's trajectory memory."""
        return self.execute(uid, p.UploadTrajectory(trajectory_id, piece_offset, pieces))

    def start_trajectory(self, uid: str, trajectory_id: int, *, time_scale: float = 1.0,
                         relative: bool = False, start_time: float = -1.0,
                         reverse: bool = False) -> CommandResult:
        """Start an uploaded trajectory at SITL time ``start_time`` (< 0: now)."""
        return self.execute(uid, p.StartTrajectory(trajectory_id, time_scale, relative,
                                                   start_time, reverse))

    def dock(self, uid: str, with_units: Sequence[str]) -> CommandResult:
        """Dock ``uid``'s body with the bodies of ``with_units`` now."""
        return self.execute(uid, p.Dock(tuple(with_units)))

    def undock(self, uid: str, group: Sequence[str] = ()) -> CommandResult:
        """Split ``uid`` (and ``group``) from the rest of their body now."""
        return self.execute(uid, p.Undock(tuple(group)))

    # -------------------------------------------------------------- link watchdog

    def heartbeat(self, wall_time: float) -> None:
        """The flight side's heartbeat arrived at ``wall_time`` (receiver's wall clock, s)."""
        hear = ~self.silenced
        self.last_heard[hear] = wall_time
        back = hear & self.link_lost
        if back.any():
            self.link_lost[back] = False
            self._emit(EventKind.LINK_RESTORED, np.nonzero(back)[0].tolist(),
                       "flight heartbeat heard again")

    @property
    def flight_alive(self) -> bool:
        """True while at least one unit hears the flight side."""
        return bool((~self.link_lost & ~np.isnan(self.last_heard)).any())

    def check_link(self, wall_now: float) -> None:
        """Run the link watchdog at ``wall_now`` (wall clock, s): hold, then land.

        A unit that has heard a heartbeat once and then none for ``heartbeat_timeout`` s
        loses the link: if flying, it holds where it is (LINK_LOSS); ``failsafe_hold`` s
        later it lands by itself (FAILSAFE_LAND) and disarms once down.
        """
        o = self.options
        age = wall_now - self.last_heard  # NaN for never heard
        lost = (age > o.heartbeat_timeout) & ~self.link_lost
        if self.silenced.any():
            # a silenced unit that never heard anything still loses its link
            lost |= self.silenced & np.isnan(self.last_heard) & ~self.link_lost
        if lost.any():
            idx = np.nonzero(lost)[0]
            self.link_lost[idx] = True
            hold = [int(k) for k in idx if self._flying(k)]
            for k in hold:
                self._hold_here(k)
                self._stream_rx[k] = np.nan  # the link fail-safe flies it now
                self.failsafe[k] = True
                self._failsafe_since[k] = wall_now
                self._failsafe_landing[k] = False
            self._emit(EventKind.LINK_LOSS, idx.tolist(),
                       f"no flight heartbeat for {o.heartbeat_timeout:g} s: "
                       + ("holding" if hold else "on the ground"))
        due = (self.failsafe & ~self._failsafe_landing & self.link_lost
               & (wall_now - self._failsafe_since >= o.failsafe_hold))
        if due.any():
            land = []
            for k in np.nonzero(due)[0]:
                k = int(k)
                self._failsafe_landing[k] = True
                if not self._flying(k):
                    continue
                p0, _, _ = self._setpoint4(k)
                height = max(p0[2] - self.world.config.ground_z, 0.0)
                dur = max(1.0, height / o.failsafe_land_speed)
                self._plan(k, np.r_[p0[0:2], self.world.config.ground_z, p0[3]], dur,
                           Mode.LANDING)
                self.failsafe[k] = True
                land.append(k)
            if land:
                self._emit(EventKind.FAILSAFE_LAND, land, "landing by itself after link loss")

    # -------------------------------------------------------------- time

    def advance(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` fixed integration steps."""
        for _ in range(int(n_steps)):
            self._run_due()
            self.world, evs = W.step(self.world)
            self._world_events(evs)
            done = self.failsafe & (self.world.mode == _LANDED) if self.failsafe.any() else None
            if done is not None and done.any():
                self.world = W.set_mode(self.world, np.nonzero(done)[0], Mode.LANDED,
                                        armed=False)
                self.failsafe[done] = False
            if self.options.stream_watchdog:
                self._stream_watchdog()
            if self.options.latency > 0:
                self._snapshot()

    def _stream_watchdog(self) -> None:
        """The commander watchdog (``supervisor.c``): hold a flying unit whose streamed
        setpoints stopped 0.5 s ago, stop its motors after 2 s."""
        age = self.t - self._stream_rx  # NaN where nothing is streamed
        if not (age > STREAM_LEVEL_OUT_S).any():
            return
        w = self.world
        for k in np.nonzero(age > STREAM_SHUTDOWN_S)[0]:
            k = int(k)
            self._stream_rx[k] = np.nan
            if self._flying(k):
                b = w.ubody[k]
                mode = Mode.FALLING if w.airborne[b] else Mode.IDLE
                self.world = w = W.set_mode(w, [k], mode, armed=False, estop=True)
                self._emit(EventKind.WATCHDOG, [k], f"no streamed setpoint for "
                           f"{STREAM_SHUTDOWN_S:g} s: motors off (emergency stop)")
        for k in np.nonzero((age > STREAM_LEVEL_OUT_S) & ~self._stream_held)[0]:
            k = int(k)
            if np.isnan(self._stream_rx[k]):
                continue
            self._stream_held[k] = True
            if self._flying(k):
                self._hold_here(k)
                self._emit(EventKind.WATCHDOG, [k], f"no streamed setpoint for "
                           f"{STREAM_LEVEL_OUT_S:g} s: holding where it is (a Crazyflie "
                           "levels out)")

    def run_until(self, t: float) -> int:
        """Step until the SITL time reaches ``t`` s (never beyond); returns the steps done."""
        n = int(math.floor((t - self.t) / self.dt + 1e-9))
        if n > 0:
            self.advance(n)
        return max(n, 0)

    def _world_events(self, evs: list[W.WorldEvent]) -> None:
        for e in evs:
            self._emit(e.kind, list(e.units), e.text, e.t)

    # -------------------------------------------------------------- states

    def _flags(self, w: W.World, link_lost: np.ndarray, failsafe: np.ndarray,
               silenced: np.ndarray) -> np.ndarray:
        """The StateFlags of every unit of world ``w`` with the link flags given, (n,)."""
        ub = w.ubody
        bits = np.empty((len(_FLAG_BITS), w.n_units), dtype=bool)
        bits[0] = w.armed
        bits[1] = w.airborne[ub]
        bits[2] = w.mode == _CRASHED
        bits[3] = w.bcm[ub] <= 0
        bits[4] = self.faulty(w)
        bits[5] = link_lost
        bits[6] = failsafe
        bits[7] = w.outside
        bits[8] = w.estop
        bits[9] = silenced
        bits[10] = w.bcount[ub] > 1
        f = _FLAG_BITS @ bits
        if w.config.physics == "rigid":
            f |= int(StateFlags.ROTOR_COMMANDS)
        return f

    def _snapshot(self) -> None:
        # what the link will deliver ``latency`` s from now: the world (never modified once
        # stepped) and copies of the link flags; made into arrays only if it is delivered
        # (measured(): the states are published at a fraction of the step rate)
        self._history.append([self.world, self.link_lost.copy(), self.failsafe.copy(),
                              self.silenced.copy(), None])

    def _measure(self, snap: list) -> tuple:
        """The arrays of a snapshot (computed once, on first use)."""
        if snap[4] is None:
            w, link_lost, failsafe, silenced, _ = snap
            ub = w.ubody
            rigid = w.config.physics == "rigid"
            rp = W.attitudes(w)[:, :2] if rigid else np.zeros((w.n_units, 2))
            rc = np.zeros((w.n_units, 4))
            if rigid:  # the first four rotors' allocated commands, as fractions of full thrust
                k = min(4, w.cmd.shape[1])
                rc[:, :k] = w.cmd[:, :k] / w.unit_type.max_rotor_thrust
            snap[4] = (w.t, w.meas_pos, w.meas_vel, w.byaw[ub], w.bcm[ub], w.bid[ub],
                       self._flags(w, link_lost, failsafe, silenced), w.mode, rp, rc)
        return snap[4]

    def measured(self) -> tuple:
        """The measured snapshot the link delivers now (``latency`` s old).

        Returns ``(t, pos (n, 3), vel (n, 3), yaw (n,), cm (n,), body id (n,), flags (n,),
        mode (n,), roll and pitch (n, 2), rotor commands (n, 4) as fractions of full thrust)``
        (not to be written to).
        """
        if self.options.latency == 0:
            self._snapshot()
            return self._measure(self._history[-1])
        target = self.t - self.options.latency
        for snap in self._history:
            if snap[0].t >= target - 1e-9:
                return self._measure(snap)
        return self._measure(self._history[-1])

    def states(self, include_silenced: bool = False) -> list[p.State]:
        """Measured states of every unit as protocol messages (silenced units left out)."""
        t, pos, vel, yaw, cm, bid, flags, mode, rp, rc = self.measured()
        out = []
        for k, uid in enumerate(self.ids):
            if self.silenced[k] and not include_silenced:
                continue
            out.append(p.State(
                uid, t, (float(pos[k, 0]), float(pos[k, 1]), float(pos[k, 2])),
                (float(vel[k, 0]), float(vel[k, 1]), float(vel[k, 2])), int(bid[k]) & 0xFFFFFFFF,
                StateFlags(int(flags[k]) & 0xFFFF), float(yaw[k]),
                float(cm[k]), Mode(int(mode[k])), float(rp[k, 0]), float(rp[k, 1]),
                tuple(float(c) for c in rc[k]),
            ))
        return out

    def encode_states(self, seq: int = 0, last_event: int = 0, *, singles: bool = True
                      ) -> tuple[bytes, list[tuple[str, bytes]]]:
        """The measured states, encoded at once: (StateBatch bytes, [(unit, State bytes)]).

        Byte for byte what ``protocol.encode`` gives for :meth:`states` (silenced units left
        out), built with numpy for large swarms. The batch has header ``seq`` and
        ``StateBatch.last_event`` ``last_event`` (the seq of the last event published before
        it), unit k of the list ``seq + 1 + k``. ``singles=False``: the batch only (the list
        empty), for a server that publishes no per-unit states.
        """
        t, pos, vel, yaw, cm, bid, flags, mode, rp, rc = self.measured()
        keep = np.nonzero(~self.silenced)[0]
        sel = keep if len(keep) < self.n_units else slice(None)  # no copies when all report
        rec = np.empty(len(keep), dtype=_STATE_DTYPE)
        rec["pos"] = pos[sel]
        rec["vel"] = vel[sel]
        rec["yaw"] = yaw[sel]
        rec["cm"] = cm[sel]
        rec["body"] = bid[sel] & 0xFFFFFFFF
        rec["flags"] = flags[sel] & 0xFFFF
        rec["mode"] = mode[sel]
        rec["roll"] = rp[sel, 0]
        rec["pitch"] = rp[sel, 1]
        rec["rotor_cmd"] = np.rint(np.clip(rc[sel], 0.0, 1.0) * p.ROTOR_CMD_SCALE)
        raw = rec.tobytes()
        size = _STATE_DTYPE.itemsize
        bodies = [raw[i * size:(i + 1) * size] for i in range(len(keep))]
        prefix = self._id_prefix
        batch = b"".join([
            p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, int(p.MsgType.STATE_BATCH),
                          seq & 0xFFFFFFFF),
            p.StateBatch._S.pack(t, len(keep), last_event & 0xFFFFFFFF),
            *(x for i, k in enumerate(keep) for x in (prefix[k], bodies[i])),
        ])
        if not singles:
            return batch, []
        tb = p.State._T.pack(t)
        return batch, [
            (self.ids[k], p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, int(p.MsgType.STATE),
                                        (seq + 1 + i) & 0xFFFFFFFF) + prefix[k] + tb
             + bodies[i])
            for i, k in enumerate(keep)
        ]

    @property
    def n_reporting(self) -> int:
        """Units whose states are published (the silenced ones are not)."""
        return self.n_units - int(np.count_nonzero(self.silenced))

    def unit_links(self, wall_now: float) -> list[p.UnitLink]:
        """Per-unit link status (silenced units left out)."""
        out = []
        for k, uid in enumerate(self.ids):
            if self.silenced[k]:
                continue
            age = wall_now - self.last_heard[k]
            out.append(p.UnitLink(uid, self.t, -1.0 if np.isnan(age) else float(age),
                                  not self.link_lost[k] and not np.isnan(age),
                                  bool(self.failsafe[k])))
        return out
