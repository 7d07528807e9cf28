"""The SITL backend: a :class:`flight.transport.Transport` over Zenoh (eclipse-zenoh 1.x).

It speaks :mod:`sim_backend.protocol` (the one module both sides import) to a SITL server
(``python -m sim_backend`` / ``transformars sim``) in its own process, as a peer with
multicast scouting off on explicit endpoints (``tcp/127.0.0.1:<port>`` by default; a Zenoh
configuration file for a lab network). Heartbeat and ticks go at ``REAL_TIME`` priority,
commands at ``INTERACTIVE_HIGH``, uploads and the trajectory starts behind them at ``DATA``,
reliable (a start never overtakes its upload). A heartbeat thread also watches the SITL:
``link_timeout_s`` of wall-clock silence marks the link LOST with a ``link_lost`` event.
:func:`start_sitl` starts the SITL as a child process through :mod:`sim_backend.launch`;
docs/flight.md and docs/protocol.md have the details.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import threading
import time as _time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from flight.detection import DetectionParams, MotorSaturationWatch
from flight.errors import CommandRejectedError, LinkLostError
from flight.transport import (
    SITL_EVENT_KINDS,
    BufferedTransport,
    EventKind,
    LinkStatus,
    SetpointKind,
    StreamedSetpoint,
    TransportEvent,
    UnitState,
    close_quietly,
)
from sim_backend import protocol as P
from sim_backend.launch import ChildProcess, start_server
from transformars.vehicle_links.crtp import (
    NOMINAL_VBAT_V,
    TRAJECTORY_MEMORY_BYTES,
    PmState,
    SupervisorInfo,
)

log = logging.getLogger("flight.backends.zenoh_sim")

__all__ = [
    "ZenohSimTransport",
    "LOCKSTEP_LINK_TIMEOUT_S",
    "event_from_sitl",
    "start_sitl",
    "zenoh_config",
    "swarm_key_name",
    "create_transport",
    "piece_rows",
    "supervisor_info",
]


_EVENT_MAP: dict[int, EventKind] = {
    int(k): SITL_EVENT_KINDS[k.name.lower()] for k in P.EventKind
    if k.name.lower() in SITL_EVENT_KINDS}


def event_from_sitl(ev: P.Event) -> TransportEvent:
    """The transport event of a SITL event: ``data`` has ``sitl_kind`` (lower case) and, for a FAULT
    that failed rotors, ``fault`` (``"unit"`` or the sorted model rotor indices); no ``signature``
    (the simulator's own report)."""
    kind = _EVENT_MAP.get(int(ev.kind), EventKind.OTHER)
    data: dict[str, object] = {"sitl_kind": P.EventKind(ev.kind).name.lower()}
    fault = ev.failed_rotors()
    if fault is not None:
        data["fault"] = "unit" if fault == "unit" else list(fault)
    return TransportEvent(kind, ev.t, tuple(ev.units), ev.text, data)


def swarm_key_name(name: str) -> str:
    """A key-expression chunk for a swarm name (spaces and ``/*$?#@`` become ``_``)."""
    out = "".join("_" if (c in "/*$?#@ " or not c.isprintable()) else c for c in name.strip())
    return out or "swarm"


def zenoh_config(
    *,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | None = None,
) -> Any:
    """A Zenoh peer configuration: multicast scouting off, explicit ``connect`` and ``listen``
    endpoints (``tcp/127.0.0.1:7447``), set on top of ``config_file`` (a Zenoh JSON5 configuration:
    TLS, access control) if given."""
    import zenoh

    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen or not config_file:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    return conf


def piece_rows(pieces: Sequence[Any]) -> np.ndarray:
    """Poly4D rows, shape (n, 33) (x0..x7, y0..y7, z0..z7, yaw0..yaw7, duration s), of
    :class:`trajectories.pieces.Piece` ``pieces``."""
    rows = np.empty((len(pieces), P.PIECE_FLOATS))
    for k, p in enumerate(pieces):
        rows[k, :32] = np.asarray(p.coeffs, dtype=float).reshape(32)
        rows[k, 32] = float(p.duration)
    return rows


def _rotor_mask(rotors: Sequence[int] | None) -> int:
    """The bit mask of model ``rotors`` (None: 0, the whole unit)."""
    return sum({1 << int(k) for k in rotors or ()})


_AIRBORNE, _FAULTY = int(P.StateFlags.AIRBORNE), int(P.StateFlags.FAULTY)
_ROTOR_COMMANDS = int(P.StateFlags.ROTOR_COMMANDS)
_MODE_NAMES = {int(m): m.name.lower() for m in P.Mode}
_SUPERVISOR_FLAGS = int(P.StateFlags.ARMED | P.StateFlags.AIRBORNE | P.StateFlags.CRASHED
                        | P.StateFlags.EMERGENCY_STOPPED)
_HL_ACTIVE_MODES = frozenset(int(m) for m in (P.Mode.TAKEOFF, P.Mode.HOVER, P.Mode.GO_TO,
                                              P.Mode.TRAJECTORY, P.Mode.STREAM, P.Mode.LANDING))
_HL_DISABLED_MODES = frozenset(int(m) for m in (P.Mode.IDLE, P.Mode.LANDED, P.Mode.FALLING,
                                                P.Mode.CRASHED))


def supervisor_info(flags: int, mode: int) -> int:
    """The Crazyflie ``supervisor.info`` bits of a SITL unit with State ``flags`` and ``mode``, as
    the emulated Crazyflies report them (never auto-armed nor trajectory finished)."""
    return _supervisor_info(int(flags) & _SUPERVISOR_FLAGS, int(mode))


@functools.cache
def _supervisor_info(flags: int, mode: int) -> int:
    F, S = P.StateFlags, SupervisorInfo
    crashed = bool(flags & F.CRASHED) or mode == P.Mode.CRASHED
    locked = bool(flags & F.EMERGENCY_STOPPED)
    armed = bool(flags & F.ARMED)
    bits = S(0)
    if not (crashed or locked):
        bits |= S.CAN_BE_ARMED
        if armed:
            bits |= S.CAN_FLY
    if armed:
        bits |= S.IS_ARMED
    if flags & F.AIRBORNE:
        bits |= S.IS_FLYING
    if crashed:
        bits |= S.IS_TUMBLED | S.IS_CRASHED
    if locked:
        bits |= S.IS_LOCKED
    if mode in _HL_ACTIVE_MODES:
        bits |= S.HL_CONTROL_ACTIVE
    if mode in _HL_DISABLED_MODES:
        bits |= S.HL_CONTROL_DISABLED
    return int(bits)

LOCKSTEP_LINK_TIMEOUT_S = 5.0
"""Lock-step: wall s of silence from the SITL before the link counts as lost."""


class ZenohSimTransport(BufferedTransport):
    """Transport to a SITL server over Zenoh.

    Parameters
    ----------
    swarm_key : str
        The swarm's chunk in the key expressions (what the SITL serves).
    unit_ids : sequence of str
        The units, in swarm-file order.
    connect, listen : sequence of str
        Zenoh endpoints to connect to (``tcp/127.0.0.1:7447``) and listen on.
    config_file : str or None
        Zenoh configuration file to start from.
    link_timeout_s : float
        Wall-clock silence after which the link counts as lost, s (0.75: the SITL heartbeats at
        10 Hz). In lock-step the whole link is lost after at least
        :data:`LOCKSTEP_LINK_TIMEOUT_S`, and a unit whose states stop while the clock moves on
        after ``link_timeout_s`` of SITL time.
    heartbeat_hz : float
        Rate of the flight heartbeat, Hz (the SITL's units hold after 0.5 s without one).
    lockstep : bool
        Drive the SITL clock from :meth:`wait_until` (the SITL must run with ``--lockstep``).
    stall_timeout_s : float
        Lock-step: wall s a SITL that is heard but does not step may take before a wait fails.
    motor_watch : DetectionParams or None
        Read rotor faults from the allocated rotor commands in the states (a ``fault`` event
        with the ``motor_saturation`` signature, for a SITL that does not declare its faults);
        None: the SITL's own FAULT events only.
    """

    scheduled_start = True
    docking = True
    injects_faults = True
    declares_faults = True
    streaming_setpoints = True
    trajectory_memory_bytes = TRAJECTORY_MEMORY_BYTES  # as on a Crazyflie (31 pieces)

    def __init__(
        self,
        swarm_key: str,
        unit_ids: Sequence[str],
        *,
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        config_file: str | None = None,
        link_timeout_s: float = 0.75,
        heartbeat_hz: float = 20.0,
        lockstep: bool = False,
        stall_timeout_s: float = 30.0,
        motor_watch: DetectionParams | None = None,
    ) -> None:
        self._swarm = P.validate_name(swarm_key, "swarm name")
        self._init_buffers(threading.Lock(), [P.validate_name(u, "unit id") for u in unit_ids])
        self._id_set = frozenset(self._ids)
        self._connect_eps = tuple(connect)
        self._listen_eps = tuple(listen)
        self._config_file = config_file
        self.link_timeout_s = float(link_timeout_s)
        self._hb_period = 1.0 / float(heartbeat_hz)
        self.lockstep = bool(lockstep)
        self.stall_timeout_s = float(stall_timeout_s)
        self.tick_resend_s = 0.3  # lock-step: a tick not answered within this is sent again
        self.max_extrapolation_s = 0.02  # one state period of the SITL (50 Hz), s

        # faults read from the allocated rotor commands (a SITL that does not declare them)
        self._motor_watch = ({} if motor_watch is None else
                             {u: MotorSaturationWatch(u, 4, motor_watch)  # State.rotor_cmd: 4
                              for u in self._ids})
        self._clock_t = -1.0  # latest SITL time heard, s
        self._clock_wall = 0.0  # monotonic wall time when it was heard
        self._speed = 1.0
        self._dt = 0.01  # SITL integration step, s (learnt from its clock)
        self._last_heard = 0.0  # monotonic wall time of the last message from the SITL
        self._link_lost_at: float | None = None
        self._unit_heard: dict[str, float] = {}  # monotonic wall time of each unit's last state
        self._unit_silent: set[str] = set()  # units reported silent (until heard again)
        self._seq = 0
        self._sent = 0  # messages published on cmd, traj and broadcast keys (for Tick)
        self._control_sent = 0  # messages published on the sim-control key (Tick.control)
        # lock-step: the SITL's events, batches and clock travel on three keys, which Zenoh
        # does not order against each other; a batch is taken once the last event before it
        # is heard, a clock once that event and the last batch before it are (_take_ready)
        self.events_wait_s = 2.0  # wall s a batch or clock may wait for what it names
        self._batches: deque[tuple[int, P.StateBatch, float]] = deque()  # (seq, batch, arrival)
        self._clocks: deque[tuple[int, P.Clock, float]] = deque()  # (seq, clock, arrival)
        self._held: deque[tuple[int, TransportEvent]] = deque()  # SITL events not yet taken
        self._event_seq = 0  # header seq of the last SITL event heard
        self._batch_seq = 0  # header seq of the last batch taken
        self._batch_t = -1.0  # time of the latest batch taken, SITL s
        self._counted = False  # the first batch or clock seen: where this side starts counting
        self._failsafe_status = 0
        self._streamed: set[str] = set()  # units whose streamed setpoints have priority
        # unit -> (position reference m, yaw rad, SITL time s) of its last streamed setpoint
        self._stream_ref: dict[str, tuple[np.ndarray, float, float]] = {}
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self.sim_status: P.SimHeartbeat | None = None

    # ------------------------------------------------------------------ life cycle
    @property
    def swarm_key(self) -> str:
        """The swarm's chunk in the key expressions."""
        return self._swarm

    def _declare_keys(self) -> None:
        """The publishers and subscribers of the swarm's keys, with their QoS."""
        import zenoh

        s, sw = self._session, self._swarm
        cmd_qos = dict(
            priority=zenoh.Priority.INTERACTIVE_HIGH,
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        for u in self._ids:
            self._pubs["cmd/" + u] = s.declare_publisher(P.unit_cmd_key(sw, u), **cmd_qos)
            self._pubs["traj/" + u] = s.declare_publisher(
                P.unit_traj_key(sw, u),
                priority=zenoh.Priority.DATA,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
        self._pubs["all"] = s.declare_publisher(P.all_cmd_key(sw), **cmd_qos)
        self._pubs["control"] = s.declare_publisher(P.sim_control_key(sw), **cmd_qos)
        self._pubs["hb"] = s.declare_publisher(
            P.flight_heartbeat_key(sw),
            priority=zenoh.Priority.REAL_TIME,
            express=True,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self._pubs["tick"] = s.declare_publisher(
            P.sim_tick_key(sw),
            priority=zenoh.Priority.REAL_TIME,
            express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        for key in (
            P.states_key(sw),  # the batch: every unit at one time (not the per-unit keys)
            P.clock_key(sw),
            P.events_key(sw),
            P.sim_heartbeat_key(sw),
        ):
            self._subs.append(s.declare_subscriber(key, self._on_sample))

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the session, start the heartbeat and wait for every unit's state and for the SITL's
        subscribers to match every publisher (no first command lost); blocks. In lock-step, ticks
        the SITL one step until the states come.

        Raises
        ------
        LinkLostError
            Naming the units not heard within ``timeout_s`` wall s.
        """
        import zenoh

        if self._session is not None:
            return
        conf = zenoh_config(
            connect=self._connect_eps, listen=self._listen_eps, config_file=self._config_file
        )
        self._session = zenoh.open(conf)
        self._declare_keys()
        self._last_heard = _time.monotonic()
        self._status = LinkStatus.UP
        self._start_thread(self._heartbeat_loop, "flight-heartbeat")
        deadline = _time.monotonic() + timeout_s
        tick_target: float | None = None
        tick_sent_at = -1.0
        while True:
            routes = self._routes_ready()
            with self._cond:
                self._cond.wait_for(
                    lambda: self._clock_t >= 0 and len(self._states) == len(self._ids),
                    max(0.0, min(deadline - _time.monotonic(), 0.1)),
                )
                missing = [u for u in self._ids if u not in self._states]
                heard_clock = self._clock_t >= 0
                now_t = self._clock_t
            if (not missing and heard_clock and routes) or _time.monotonic() >= deadline:
                break
            if self.lockstep and heard_clock and routes and missing and \
                    _time.monotonic() - tick_sent_at > 0.25:
                # a lock-step SITL publishes states when it steps: ask for one step (the same
                # target again if a tick went before the SITL's subscriber was matched)
                if tick_target is None:
                    tick_target = now_t + self._dt
                self._tick(tick_target + 1e-3 * self._dt)
                tick_sent_at = _time.monotonic()
        if not missing and heard_clock and not routes:
            self.close()
            raise LinkLostError(
                f"the SITL for swarm {self._swarm!r} is heard but does not subscribe to the "
                f"command keys within {timeout_s:g} s (another protocol version?)"
            )
        if missing or self._clock_t < 0:
            self.close()
            what = f"units {', '.join(missing)}" if missing else "its clock"
            raise LinkLostError(
                f"no answer from the SITL for swarm {self._swarm!r} at "
                f"{', '.join(self._connect_eps) or 'the configured endpoints'} within "
                f"{timeout_s:g} s: {what} not heard"
            )

    def _routes_ready(self) -> bool:
        """True when the SITL's subscribers match every publisher (commands are routed)."""
        try:
            return all(pub.matching_status for key, pub in self._pubs.items()
                       if key != "control")
        except Exception:  # noqa: BLE001 - a zenoh without matching status: assume routed
            return True

    def close(self) -> None:
        """Stop the heartbeat and close the session (idempotent)."""
        self._closing.set()
        self._join_threads()
        session, self._session = self._session, None
        if session is not None:
            for sub in self._subs:
                close_quietly(sub.undeclare)
            self._subs.clear()
            self._pubs.clear()
            close_quietly(session.close)
        self._set_closed()

    # ------------------------------------------------------------------ receiving
    def _on_sample(self, sample: Any) -> None:
        try:
            data = sample.payload.to_bytes()
            msg = P.decode(data)
        except P.ProtocolError:
            return  # not ours to count: the SITL counts the garbage on its key space
        seq = P.HEADER.unpack_from(data)[3]
        now = _time.monotonic()
        new_states: list[UnitState] = []
        # lock-step: only a Clock moves the clock, once the batch and event it names are in
        # (_take_ready); free-running: whatever comes first
        free = not self.lockstep
        with self._cond:
            self._last_heard = now
            if isinstance(msg, P.StateBatch):
                if free:
                    new_states = self._take_states(msg.states, now)
                    self._advance_clock(msg.t, now)
                else:
                    self._batches.append((seq, msg, now))
                    new_states = self._take_ready(now)
            elif isinstance(msg, P.State):
                if msg.unit in self._id_set and free:
                    new_states = self._take_states((msg,), now)
                    self._advance_clock(msg.t, now)
            elif isinstance(msg, P.Clock):
                self._speed = float(msg.speed) if msg.speed > 0 else self._speed
                if msg.step > 0 and msg.t > 0:
                    # rounded, so that every tick target lands on the same step grid
                    self._dt = round(float(msg.t) / float(msg.step), 9)
                if free:
                    self._advance_clock(msg.t, now)
                else:
                    self._clocks.append((seq, msg, now))
                    new_states = self._take_ready(now)
            elif isinstance(msg, P.SimHeartbeat):
                self.sim_status = msg
                if free:
                    self._advance_clock(msg.t, now)
            elif isinstance(msg, P.Event):
                if free:
                    self._events.append(event_from_sitl(msg))
                else:
                    self._held.append((seq, event_from_sitl(msg)))
                    self._event_seq = max(self._event_seq, seq)
                    new_states = self._take_ready(now)
            listeners = self._store_states(new_states)
        for st in new_states:
            for fn in listeners:
                fn(st)

    def _take_states(self, states: Sequence[P.State], now: float) -> list[UnitState]:
        """The UnitStates of ``states`` (ours only), noted as heard and read by the motor
        watch (its fault events queued). Called with the lock held."""
        out = [self._convert(s) for s in states if s.unit in self._id_set]
        for st in out:
            self._unit_heard[st.unit] = now
            self._unit_silent.discard(st.unit)
            watch = self._motor_watch.get(st.unit)
            if watch is not None and len(st.rotor_cmd) == watch.n_rotors:
                found = watch.update(st.t, st.rotor_cmd, st.flying)
                if found is not None:
                    self._events.append(found.event())
        return out

    def _take_ready(self, now: float, *, force: bool = False) -> list[UnitState]:
        """Lock-step: take what has all it names, in the SITL's order.

        The SITL numbers all its messages from one counter (the header ``seq``). A batch is
        taken (oldest first) once the last event published before it
        (``StateBatch.last_event``) has been heard: the events up to that one become
        pollable, then its states are stored. A clock is taken once that event and the last
        batch before it (``Clock.last_event``, ``Clock.last_batch``) have been: the transport
        clock moves to its time. So when the clock reads t the flight side holds exactly what
        the SITL published up to t, whatever order Zenoh delivered the keys in. A batch or
        clock no later than the last one taken (the SITL repeats its last ones while it waits
        for a tick) is dropped, and the events it names stay held for the next step.
        ``force``: take everything waiting (the hang guard). Called with the lock held;
        returns the states taken, oldest first.
        """
        out: list[UnitState] = []
        if not self._counted and (self._batches or self._clocks):
            # what the SITL published before this side subscribed is never heard: count it
            # as heard from the first batch or clock on
            first = [q[0][1] for q in (self._batches, self._clocks) if q]
            self._event_seq = max([self._event_seq, *(m.last_event for m in first)])
            if self._clocks:
                self._batch_seq = self._clocks[0][1].last_batch
            self._counted = True
        while True:
            if self._batches and (force or self._batches[0][1].last_event <= self._event_seq):
                seq, batch, _ = self._batches.popleft()
                self._batch_seq = max(self._batch_seq, seq)
                if batch.t > self._batch_t:
                    self._release_events(batch.last_event)
                    out += self._take_states(batch.states, now)
                    self._batch_t = batch.t
                continue
            if self._clocks:
                _, clock, _ = self._clocks[0]
                if force or (clock.last_batch <= self._batch_seq
                             and clock.last_event <= self._event_seq):
                    self._clocks.popleft()
                    if clock.t > self._clock_t:
                        self._release_events(clock.last_event)
                        self._advance_clock(clock.t, now)
                    continue
            return out

    def _release_events(self, last: int) -> None:
        """Make the held SITL events up to header seq ``last`` pollable (lock held)."""
        while self._held and self._held[0][0] <= last:
            self._events.append(self._held.popleft()[1])

    def _take_late(self, now: float) -> None:
        """Lock-step hang guard: once a batch or clock has waited ``events_wait_s`` for what it
        names, take everything waiting, with a warning. Called with the lock held."""
        waiting = [q[0] for q in (self._batches, self._clocks) if q]
        if not waiting or now - min(a for _, _, a in waiting) < self.events_wait_s:
            return
        log.warning("lock-step: the SITL's %s waited %.1f s of wall clock for the messages "
                    "published before it (last event heard %d, last batch taken %d); going on "
                    "without them, so this run may not repeat", ", ".join(
                        f"{type(m).__name__} at t = {m.t:.3f} s" for _, m, _ in waiting),
                    self.events_wait_s, self._event_seq, self._batch_seq)
        held = [ev for _, ev in self._held]
        self._held.clear()
        states = self._take_ready(now, force=True)
        self._events.extend(held)
        listeners = self._store_states(states)
        if listeners:
            self._cond.release()
            try:
                for st in states:
                    for fn in listeners:
                        fn(st)
            finally:
                self._cond.acquire()

    def _advance_clock(self, t: float, now: float) -> None:
        if t > self._clock_t:
            self._clock_t = float(t)
            self._clock_wall = now

    @staticmethod
    def _convert(s: P.State) -> UnitState:
        # plain ints, not enum arithmetic: this runs for every unit of every state batch
        f = int(s.flags)
        mode = _MODE_NAMES.get(int(s.mode))
        return UnitState(
            unit=s.unit,
            t=float(s.t),
            position=np.array(s.pos, dtype=float),
            velocity=np.array(s.vel, dtype=float),
            yaw=float(s.yaw),
            flying=bool(f & _AIRBORNE),
            body=int(s.body),
            faulty=bool(f & _FAULTY),
            cm=float(s.cm),
            mode=P.Mode(s.mode).name.lower() if mode is None else mode,
            roll=float(s.roll),
            pitch=float(s.pitch),
            rotor_cmd=tuple(map(float, s.rotor_cmd)) if f & _ROTOR_COMMANDS else (),
            # the SITL models no battery: a charged Crazyflie battery, on battery power
            supervisor=supervisor_info(f, int(s.mode)),
            battery_v=NOMINAL_VBAT_V, pm_state=int(PmState.BATTERY),
        )

    def _heartbeat_loop(self) -> None:
        while not self._closing.wait(self._hb_period):
            pub = self._pubs.get("hb")
            if pub is not None:
                try:
                    pub.put(P.encode(P.FlightHeartbeat(_time.time(), self._failsafe_status)))
                except Exception:  # noqa: BLE001 - a closing session; the loop ends next turn
                    pass
            now = _time.monotonic()
            with self._cond:
                silence = now - self._last_heard
                timeout = (max(self.link_timeout_s, LOCKSTEP_LINK_TIMEOUT_S) if self.lockstep
                           else self.link_timeout_s)
                if self._status is LinkStatus.UP and silence > timeout:
                    self._status = LinkStatus.LOST
                    self._link_lost_at = now
                    self._events.append(
                        TransportEvent(
                            EventKind.LINK_LOST,
                            self._clock_t,
                            (),
                            f"nothing heard from the SITL for {silence:.2f} s of wall clock",
                            {"silence_s": round(silence, 3)},
                        )
                    )
                    self._cond.notify_all()
                elif self._status is LinkStatus.UP and not self.lockstep:
                    self._check_units_heard(now)

    def _check_units_heard(self, now: float) -> None:
        """A unit whose states no longer come while the SITL's clock moves on is reported once
        as a ``link_lost`` event naming it: free-running, once silent for ``link_timeout_s``
        of wall clock (checked by the watchdog thread); in lock-step, once the SITL's clock
        has run ``link_timeout_s`` past its last state (checked as each tick is reached, so
        at the same SITL time on any machine). Called with the lock held."""
        for u in self._ids:
            st = self._states.get(u)
            heard = self._unit_heard.get(u)
            if st is None or heard is None or u in self._unit_silent:
                continue
            lag = self._clock_t - st.t
            if self.lockstep:
                silence, clock = lag, "SITL time"
            else:
                silence, clock = (now - heard if lag > 0.1 else 0.0), "wall clock"
            if silence > self.link_timeout_s:
                self._unit_silent.add(u)
                self._events.append(
                    TransportEvent(
                        EventKind.LINK_LOST,
                        self._clock_t,
                        (u,),
                        f"unit {u} silent for {silence:.2f} s of {clock}",
                        {"silence_s": round(silence, 3)},
                    )
                )

    def silent_units(self) -> set[str]:
        """Units reported silent (no state for ``link_timeout_s`` while others came)."""
        with self._lock:
            return set(self._unit_silent)

    # ------------------------------------------------------------------ sending
    def _put(self, key: str, msg: Any, *, counted: bool = True) -> int:
        if self._session is None:
            raise LinkLostError("the SITL transport is not connected")
        if self._status is LinkStatus.LOST:
            raise LinkLostError(f"link to the SITL for swarm {self._swarm!r} is lost")
        with self._lock:
            self._seq += 1
            seq = self._seq
            if counted and key == "control":
                self._control_sent += 1
            elif counted:
                self._sent += 1
        try:
            data = P.encode(msg, seq)
        except P.ProtocolError as exc:
            raise CommandRejectedError(f"cannot send {type(msg).__name__}: {exc}") from None
        self._pubs[key].put(data)
        return seq

    def _send(self, units: Sequence[str], msg: Any) -> None:
        # one key per unit, always: Zenoh orders the messages of one key, not of two, so a
        # command to everyone must not overtake (or be overtaken by) one to a single unit
        for u in self._known(units):
            self._put("cmd/" + u, msg)

    def set_failsafe_status(self, active: bool) -> None:
        """Report in the heartbeat that the flight side is in fail-safe (status 1)."""
        self._failsafe_status = 1 if active else 0

    def arm(self, units: Sequence[str], armed: bool = True) -> None:
        self._send(units, P.Arm(armed))

    def _high_level(self, units: Sequence[str]) -> tuple[str, ...]:
        """The ``units`` a high-level command reaches: streamed setpoints outrank it until
        :meth:`notify_setpoints_stop` (a warning names the others)."""
        us = self._known(units)
        with self._lock:
            held = [u for u in us if u in self._streamed]
        if held:
            log.warning("high-level command to %s ignored: streamed setpoints have priority "
                        "until notify_setpoints_stop", ", ".join(held))
            return tuple(u for u in us if u not in held)
        return tuple(us)

    def takeoff(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        us = self._high_level(units)
        if us:
            self._send(us, P.Takeoff(float(height_m), float(duration_s)))

    def land(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """Land to ``height_m`` (m) in ``duration_s`` (s), then motors off. Returns at once."""
        us = self._high_level(units)
        if us:
            self._send(us, P.Land(float(duration_s), float(height_m)))

    def send_setpoint(self, unit: str, setpoint: StreamedSetpoint) -> None:
        """Stream one setpoint to ``unit`` as a SITL full-state setpoint; the velocity kinds
        integrate their position reference on the SITL clock."""
        (u,) = self._known([unit])
        now = self.time()
        sp = setpoint
        with self._lock:
            ref = self._stream_ref.get(u)
            st = self._states.get(u)
        if sp.kind in (SetpointKind.POSITION, SetpointKind.FULL_STATE):
            pos, vel, acc, yaw = sp.position, sp.velocity, sp.acceleration, sp.yaw
            if sp.kind is SetpointKind.POSITION:
                vel = acc = (0.0, 0.0, 0.0)
        else:
            if ref is None:
                p0 = st.position if st is not None else np.zeros(3)
                ref = (np.array(p0, float), float(st.yaw if st is not None else 0.0), now)
            p_ref, yaw_ref, t_ref = ref
            dt = max(0.0, now - t_ref)
            yaw = yaw_ref + sp.yaw_rate * dt
            if sp.kind is SetpointKind.HOVER:
                c, s_ = math.cos(yaw), math.sin(yaw)
                vx, vy = sp.velocity[0], sp.velocity[1]
                v = np.array([c * vx - s_ * vy, s_ * vx + c * vy, 0.0])
            else:
                v = np.array(sp.velocity, float)
            p = p_ref + v * dt
            if sp.kind is SetpointKind.HOVER:
                p[2] = sp.z
            pos, vel, acc = tuple(p), tuple(v), (0.0, 0.0, 0.0)
        with self._lock:
            self._streamed.add(u)
            self._stream_ref[u] = (np.array(pos, float), float(yaw), now)
        self._put("cmd/" + u, P.Setpoint(tuple(map(float, pos)), tuple(map(float, vel)),
                                         tuple(map(float, acc)), float(yaw)))

    def notify_setpoints_stop(self, units: Sequence[str], remain_valid_ms: int = 100) -> None:
        us = self._known(units)
        with self._lock:
            for u in us:
                self._streamed.discard(u)
                self._stream_ref.pop(u, None)

    def go_to(
        self,
        units: Sequence[str],
        goal: Sequence[float],
        yaw: float,
        duration_s: float,
        *,
        relative: bool = False,
    ) -> None:
        x, y, z = (float(v) for v in goal)
        us = self._high_level(units)
        if us:
            self._send(us, P.GoTo(x, y, z, float(yaw), float(duration_s), bool(relative)))

    def upload_trajectory(
        self, unit: str, trajectory_id: int, pieces: Sequence[Any], byte_offset: int = 0
    ) -> None:
        """Upload ``pieces`` as trajectory ``trajectory_id``; returns once sent (a refusal is a
        REJECTED event). ``byte_offset`` is only checked against the 4096-byte memory."""
        (u,) = self._known([unit])
        self._check_fit(u, len(pieces), byte_offset, P.MAX_PIECES)
        self._put("traj/" + u, P.UploadTrajectory(int(trajectory_id), 0, piece_rows(pieces)))

    def start_trajectory(
        self,
        units: Sequence[str],
        trajectory_id: int,
        *,
        start_time: float | None = None,
        time_scale: float = 1.0,
        relative: bool = False,
        reverse: bool = False,
    ) -> None:
        """Start trajectory ``trajectory_id`` at SITL time ``start_time`` (s; None: now), on the
        unit's trajectory key behind its uploads (never overtakes them). Returns at once."""
        us = self._high_level(units)
        t0 = -1.0 if start_time is None else float(start_time)
        msg = P.StartTrajectory(int(trajectory_id), float(time_scale), bool(relative), t0,
                                bool(reverse))
        for u in us:
            self._put("traj/" + u, msg)

    def dock(self, units: Sequence[str]) -> None:
        """Dock the bodies of ``units`` (the SITL checks adjacency and speed); a DOCK or REJECTED
        event follows."""
        us = self._known(self._contact_units(units, dock=True))
        self._put("cmd/" + us[0], P.Dock(tuple(us[1:])))

    def undock(self, units: Sequence[str]) -> None:
        """Split ``units`` off their body; an UNDOCK event follows."""
        us = self._known(self._contact_units(units, dock=False))
        self._put("cmd/" + us[0], P.Undock(tuple(us[1:])))

    def stop(self, units: Sequence[str]) -> None:
        self._send(units, P.Stop())

    def emergency_stop(self, units: Sequence[str] | None = None) -> None:
        """Motors off for ``units`` (None: all, on the key to all); airborne bodies fall."""
        if units is None:
            self._put("all", P.EmergencyStop())
        else:
            self._send(units, P.EmergencyStop())

    def inject_fault(
        self, unit: str, *, rotors: Sequence[int] | None = None, at_time: float | None = None
    ) -> None:
        """Simulation only: fail ``unit`` (``rotors=None``) or model ``rotors`` at SITL time
        ``at_time`` (s; None: now)."""
        (u,) = self._known([unit])
        kind = P.FaultKind.UNIT if rotors is None else P.FaultKind.ROTORS
        t = -1.0 if at_time is None else at_time
        self._put("control", P.InjectFault(u, kind, _rotor_mask(rotors), t))

    def declare_fault(self, unit: str, rotors: Sequence[int] | None = None) -> None:
        """A DeclareFault to ``unit``: its allocation leaves model ``rotors`` (None: all) out from
        when the SITL applies it."""
        (u,) = self._known([unit])
        kind = P.FaultKind.UNIT if rotors is None else P.FaultKind.ROTORS
        self._put("cmd/" + u, P.DeclareFault(kind, _rotor_mask(rotors)))

    def silence_unit(self, unit: str, *, at_time: float | None = None,
                     duration_s: float = 0.0) -> None:
        """Simulation only: cut ``unit``'s link at SITL time ``at_time`` (s; None: now) for
        ``duration_s`` (0: for good)."""
        (u,) = self._known([unit])
        self._put("control", P.SilenceUnit(u, -1.0 if at_time is None else float(at_time),
                                           float(duration_s)))

    # ------------------------------------------------------------------ state, link, time
    def silence_s(self) -> float:
        with self._lock:
            return _time.monotonic() - self._last_heard

    def time(self) -> float:
        """The SITL clock, s: the latest time heard (exact in lock-step); free-running, extrapolated
        by at most ``max_extrapolation_s`` (never ahead of a SITL that falls behind)."""
        with self._lock:
            return self._now_locked()

    def _now_locked(self) -> float:
        if self.lockstep:
            return self._clock_t
        ahead = self._speed * (_time.monotonic() - self._clock_wall)
        return self._clock_t + min(ahead, self.max_extrapolation_s)

    @property
    def speed(self) -> float:
        """SITL seconds per wall second (as the SITL's clock reports it)."""
        return self._speed

    def _tick(self, until: float) -> None:
        with self._lock:
            sent, control = self._sent, self._control_sent
        self._put("tick", P.Tick(float(until), sent, control), counted=False)

    def wait_until(self, t: float) -> None:
        """Block until the SITL clock reaches ``t`` (s): free-running in short sleeps, lock-step by
        ticking the SITL to ``t``; LinkLostError once the link is lost."""
        if self.lockstep:
            # the SITL steps whole integration steps: tick to the first step at or after t
            dt = self._dt
            tq = math.ceil(t / dt - 1e-6) * dt
            if tq <= self._clock_t + 1e-7:
                return
            # a little past the grid point: the SITL's clock sums its steps and may sit a
            # rounding error above the grid, where a tick exactly on it would step nothing
            self._tick(tq + 1e-3 * dt)
            give_up = _time.monotonic() + self.stall_timeout_s
            with self._cond:
                # a dead SITL is the watchdog's to report (LOST after link_timeout_s of
                # silence); a live one that does not step for stall_timeout_s is stuck. A
                # tick can be dropped (express, best effort): the same tick is sent again
                # every tick_resend_s until the clock gets there (the SITL keeps the latest)
                while True:
                    ok = self._cond.wait_for(
                        lambda: self._clock_t >= tq - 1e-7
                        or self._status is LinkStatus.LOST,
                        timeout=max(0.0, min(self.tick_resend_s,
                                             give_up - _time.monotonic())),
                    )
                    if ok or _time.monotonic() >= give_up:
                        break
                    self._take_late(_time.monotonic())
                    if self._clock_t >= tq - 1e-7:
                        ok = True
                        break
                    self._cond.release()
                    try:
                        self._tick(tq + 1e-3 * dt)
                    finally:
                        self._cond.acquire()
                if self._status is LinkStatus.LOST:
                    raise LinkLostError(
                        f"link to the SITL lost while waiting for t = {t:.3f} s (silent for "
                        f"{_time.monotonic() - self._last_heard:.2f} s)"
                    )
                if not ok:
                    raise LinkLostError(
                        f"the lock-step SITL did not reach t = {t:.3f} s within "
                        f"{self.stall_timeout_s:g} s of wall clock"
                    )
                if self._status is LinkStatus.UP:
                    self._check_units_heard(_time.monotonic())
            return
        self._sleep_until(t, lambda: self._speed, lambda: (
            f"link to the SITL lost (silent for {_time.monotonic() - self._last_heard:.2f} s)"))


# ---------------------------------------------------------------------- the SITL process


def start_sitl(
    swarm_path: str,
    *,
    speed: float = 1.0,
    lockstep: bool = False,
    seed: int | None = None,
    extra_args: Sequence[str] = (),
    ready_timeout_s: float = 60.0,
    attempts: int = 3,
    exit_on_idle_s: float | None = 5.0,
) -> ChildProcess:
    """Start ``python -m sim_backend SWARM --listen tcp/127.0.0.1:<free port>`` through
    :func:`sim_backend.launch.start_server` and wait for its READY line; blocks.

    Parameters
    ----------
    swarm_path : str
        The swarm file the SITL loads.
    speed : float
        SITL seconds per wall second (ignored in lock-step).
    lockstep : bool
        Run the SITL in lock-step (its clock advances on the flight side's ticks).
    seed : int or None
        Noise seed.
    extra_args : sequence of str
        More ``sim`` options.
    ready_timeout_s : float
        Wall s to wait for the READY line.
    attempts : int
        Tries with a new port if the chosen one was taken meanwhile.
    exit_on_idle_s : float or None
        The SITL exits once the flight side is silent this long (wall s) with every unit
        down: a killed flight process leaves no SITL behind.

    Returns
    -------
    sim_backend.launch.ChildProcess
        With ``.endpoint``, ``.swarm_key`` and a bounded ``.stop()``.

    Raises
    ------
    SitlStartError
        If the process exits or stays silent (quoting its last stderr line).
    """
    args = ["--lockstep"] if lockstep else ["--speed", repr(float(speed))]
    if seed is not None:
        args += ["--seed", str(int(seed))]
    if exit_on_idle_s is not None:
        args += ["--exit-on-idle", repr(float(exit_on_idle_s))]
    return start_server(str(swarm_path), [*args, *extra_args], timeout_s=ready_timeout_s,
                        attempts=attempts)


def create_transport(swarm: Any, **options: Any) -> ZenohSimTransport:
    """Registry entry: a SITL transport for ``swarm``; ``swarm_key`` defaults to the swarm's name,
    the rest are :class:`ZenohSimTransport`'s keywords."""
    key = options.pop("swarm_key", None) or swarm_key_name(swarm.name)
    return ZenohSimTransport(key, swarm.ids, **options)
