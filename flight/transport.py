"""The transport abstraction: what the flight side needs from a set of vehicles.

A :class:`Transport` connects to the units of one swarm (a SITL over Zenoh, Crazyflie radios
through cflib, MAVLink vehicles through pymavlink), sends them high-level commands shaped after
the Crazyflie high-level commander (take-off, land, go-to, upload and start a polynomial
trajectory, dock, undock, stop (hold in place), emergency stop), and hands back their measured
states, the events they report, the link status and the transport's clock.

Every command returns at once (it is *sent*, not *completed*): the caller waits on the
transport's clock with :meth:`Transport.wait_until`, which is also what drives a lock-step SITL.
Positions are metres in the ENU world frame, yaw radians, times seconds on the transport clock
(the SITL's simulated clock, or the wall clock for real radios).

A connected transport sends heartbeats by itself; a unit (or the SITL) that stops hearing them
holds and then lands on its own, so a dead flight process leaves no vehicle in the air.
"""

from __future__ import annotations

import abc
import enum
import threading
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from flight.errors import CommandRejectedError, LinkLostError
from transformars.errors import UnsupportedError
from transformars.vehicle_links.crtp import PIECE_BYTES

__all__ = [
    "LinkStatus",
    "EventKind",
    "UnitState",
    "TransportEvent",
    "Transport",
    "BufferedTransport",
    "StateListener",
    "FAILSAFE_EVENTS",
    "SetpointKind",
    "StreamedSetpoint",
    "SITL_EVENT_KINDS",
    "close_quietly",
]


class LinkStatus(enum.Enum):
    """State of the link to the vehicles, as seen by the flight side."""

    DISCONNECTED = "disconnected"
    """Not connected yet, or closed."""
    UP = "up"
    """Every unit (or the SITL) was heard within the link timeout."""
    LOST = "lost"
    """Silent for longer than the link timeout (wall clock)."""


class EventKind(enum.Enum):
    """Kinds of events a transport reports (values are the stable names used in reports)."""

    COLLISION = "collision"
    """Two bodies' footprints overlapped."""
    CRASH = "crash"
    """A body hit the ground too fast, or fell because it was not airworthy."""
    GEOFENCE = "geofence"
    """A body left the geofence."""
    FAULT = "fault"
    """A rotor or a whole unit failed (injected in simulation)."""
    DOCK = "dock"
    """Bodies merged."""
    UNDOCK = "undock"
    """A body split."""
    HEARTBEAT_LOST = "heartbeat_lost"
    """The vehicles stopped hearing the flight side and are landing on their own."""
    LINK_LOST = "link_lost"
    """The flight side stopped hearing the vehicles (reported by the transport itself)."""
    LANDED = "landed"
    """A body touched down gently."""
    REJECTED = "rejected"
    """A vehicle refused a command (the detail says why)."""
    OTHER = "other"
    """Anything else a backend reports (kept in the report, no action)."""
    # raised by the flight side itself (flight.session, flight.segment, flight.failsafe),
    # never by a transport
    TRACKING_ERROR = "tracking_error"
    """A unit strayed from its planned position by more than the bound."""
    DOCK_FAILED = "dock_failed"
    """A commanded dock or undock did not happen in time."""
    FAILSAFE = "failsafe"
    """The driver started its fail-safe (hold, then land)."""
    UNCONTROLLABLE = "uncontrollable"
    """A faulty unit was in a body whose CM was not positive."""


FAILSAFE_EVENTS: frozenset[EventKind] = frozenset(
    {
        EventKind.COLLISION,
        EventKind.CRASH,
        EventKind.GEOFENCE,
        EventKind.FAULT,
        EventKind.HEARTBEAT_LOST,
        EventKind.LINK_LOST,
        EventKind.REJECTED,
    }
)
"""Events after which a flight without in-flight recovery must stop safely."""


@dataclass(frozen=True)
class UnitState:
    """One measured state of one unit.

    Attributes
    ----------
    unit : str
        Unit id.
    t : float
        Time of the measurement on the transport clock, s.
    position : ndarray, shape (3,)
        World position of the unit's centre, m (ENU).
    velocity : ndarray, shape (3,)
        World velocity, m/s.
    yaw : float
        Yaw, rad.
    flying : bool
        True while the unit is off the ground (or its motors run).
    body : int
        Id of the rigid body the unit is part of (docked units share it); -1 if unknown.
    faulty : bool
        True once the unit has a failed rotor or failed entirely, as the vehicle reports it.
    cm : float or None
        Controllability margin of the unit's body as the vehicle computes it (SITL), or None.
    mode : str
        What the unit's setpoint source does (``idle``, ``takeoff``, ``trajectory``, ...).
    roll, pitch : float
        Attitude of the unit's body, rad (0 where the vehicle does not report it).
    rotor_cmd : tuple of float
        The rotor commands the unit's controller allocated, as fractions of full thrust, in
        model rotor order; empty where the vehicle does not report them (point physics).
    supervisor : int or None
        The Crazyflie supervisor's ``supervisor.info`` bit field
        (:class:`transformars.vehicle_links.crtp.SupervisorInfo`): logged by a Crazyflie,
        derived from the SITL's flags and mode; None where there is none (MAVLink).
    battery_v : float or None
        Battery voltage, V (``pm.vbat``; MAVLink ``SYS_STATUS``); None where not reported.
    pm_state : int or None
        The power manager's state (``pm.state``,
        :class:`transformars.vehicle_links.crtp.PmState`); None where there is none.
    """

    unit: str
    t: float
    position: np.ndarray
    velocity: np.ndarray
    yaw: float = 0.0
    flying: bool = False
    body: int = -1
    faulty: bool = False
    cm: float | None = None
    mode: str = ""
    roll: float = 0.0
    pitch: float = 0.0
    rotor_cmd: tuple[float, ...] = ()
    supervisor: int | None = None
    battery_v: float | None = None
    pm_state: int | None = None


@dataclass(frozen=True)
class TransportEvent:
    """An event reported by the vehicles or the transport.

    Attributes
    ----------
    kind : EventKind
    t : float
        Transport clock, s.
    units : tuple of str
        Units involved (may be empty).
    detail : str
        Human-readable sentence.
    data : dict
        Extra values (plain JSON types), backend specific.
    """

    kind: EventKind
    t: float
    units: tuple[str, ...] = ()
    detail: str = ""
    data: Mapping[str, object] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """Plain-JSON form used in REPORT.json."""
        return {
            "kind": self.kind.value,
            "t": round(float(self.t), 6),
            "units": list(self.units),
            "detail": self.detail,
            **({"data": dict(self.data)} if self.data else {}),
        }


class SetpointKind(enum.Enum):
    """What a streamed setpoint commands (the Crazyflie's generic-commander setpoint types)."""

    POSITION = "position"
    """Absolute position and yaw."""
    VELOCITY_WORLD = "velocity_world"
    """World-frame velocity and yaw rate (the position follows)."""
    HOVER = "hover"
    """Body-frame horizontal velocity, yaw rate and an absolute height."""
    FULL_STATE = "full_state"
    """Position, velocity, acceleration, yaw and body rates."""


@dataclass(frozen=True)
class StreamedSetpoint:
    """One streamed setpoint for :meth:`Transport.send_setpoint`.

    Attributes
    ----------
    kind : SetpointKind
    position : tuple of float
        m, world frame (POSITION, FULL_STATE).
    velocity : tuple of float
        m/s: world frame (VELOCITY_WORLD, FULL_STATE), body frame (HOVER; z unused).
    acceleration : tuple of float
        m/s^2 (FULL_STATE).
    yaw : float
        rad (POSITION, FULL_STATE).
    yaw_rate : float
        rad/s (VELOCITY_WORLD, HOVER).
    omega : tuple of float
        Body rates, rad/s (FULL_STATE).
    z : float
        Height, m (HOVER).
    """

    kind: SetpointKind
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acceleration: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    yaw_rate: float = 0.0
    omega: tuple[float, float, float] = (0.0, 0.0, 0.0)
    z: float = 0.0


StateListener = Callable[[UnitState], None]
"""Called with every state the transport receives (from the transport's own thread)."""


class Transport(abc.ABC):
    """Abstract link to the units of one swarm.

    Units are addressed by their ids from the swarm file. Commands return once sent; use
    :meth:`wait_until` to let the transport clock run. All methods may raise
    :class:`flight.errors.LinkLostError` once the link is lost and
    :class:`flight.errors.CommandRejectedError` for an unknown unit or a bad argument.
    """

    #: Size of one unit's trajectory memory, bytes (Crazyflie: 4096).
    trajectory_memory_bytes: int = 4096
    #: True when :meth:`start_trajectory` honours ``start_time`` exactly (one clock for all).
    scheduled_start: bool = False
    #: True when the vehicles can physically dock (Crazyflies only fly in formation).
    docking: bool = False
    #: True when :meth:`upload_trajectory` only queues the write and :meth:`wait_uploads`
    #: blocks until it is done (a slow CRTP radio link): the flight driver then writes the
    #: first uploads of a set and waits for them before the set's clock starts.
    slow_uploads: bool = False
    #: True when :meth:`inject_fault` works (the SITL fails the unit; Crazyflies play it).
    injects_faults: bool = False
    #: True when :meth:`declare_fault` tells the vehicle's controller (the SITL's
    #: DeclareFault); the Crazyflie and PX4 protocols carry no such command.
    declares_faults: bool = False
    #: True when :meth:`send_setpoint` and :meth:`notify_setpoints_stop` work (streamed
    #: setpoints, as a Crazyflie's generic commander takes them).
    streaming_setpoints: bool = False
    #: True when :meth:`set_param` and :meth:`get_param` reach the vehicles' parameters.
    parameters: bool = False

    # --- life cycle -------------------------------------------------------------------------
    @property
    @abc.abstractmethod
    def unit_ids(self) -> tuple[str, ...]:
        """Ids of the units this transport talks to, in swarm-file order."""

    @abc.abstractmethod
    def connect(self, timeout_s: float = 10.0) -> None:
        """Open the link and wait (``timeout_s`` wall s at most) until every unit reported a state;
        blocks.

        Raises
        ------
        LinkLostError
            When a unit was not heard within ``timeout_s`` (the message names it).
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the heartbeats and close the link (idempotent). Returns at once."""

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- commands (all return once sent) ----------------------------------------------------
    @abc.abstractmethod
    def arm(self, units: Sequence[str], armed: bool = True) -> None:
        """Arm (or with ``armed=False`` disarm) the motors of ``units``; required before any
        flight command."""

    @abc.abstractmethod
    def takeoff(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """Rise vertically to ``height_m`` (m above the ground) in ``duration_s`` (s)."""

    @abc.abstractmethod
    def land(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """Descend vertically to ``height_m`` (m, normally 0) in ``duration_s``, then idle."""

    @abc.abstractmethod
    def go_to(
        self,
        units: Sequence[str],
        goal: Sequence[float],
        yaw: float,
        duration_s: float,
        *,
        relative: bool = False,
    ) -> None:
        """Fly a smooth path to ``goal`` (m, world frame; an offset if ``relative``) and yaw (rad)
        in ``duration_s`` (s), then hover there."""

    @abc.abstractmethod
    def upload_trajectory(
        self, unit: str, trajectory_id: int, pieces: Sequence[object], byte_offset: int = 0
    ) -> None:
        """Write polynomial pieces into a unit's trajectory memory.

        Parameters
        ----------
        unit : str
        trajectory_id : int
            Id under which :meth:`start_trajectory` finds it (1..255).
        pieces : sequence of trajectories.pieces.Piece
            Local-time pieces (duration s, coefficients (4, 8) for x, y, z, yaw, ascending).
        byte_offset : int
            Where in the memory the pieces start, bytes (Poly4D: 132 bytes a piece).

        Raises
        ------
        CommandRejectedError
            When the pieces do not fit in :attr:`trajectory_memory_bytes` from ``byte_offset``.
        """

    @abc.abstractmethod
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
        """Start flying an uploaded trajectory.

        Parameters
        ----------
        units : sequence of str
        trajectory_id : int
        start_time : float or None
            Transport-clock time (s) at which local time 0 of the trajectory is flown; None
            means now. Backends without :attr:`scheduled_start` start on receipt.
        time_scale : float
            Local time runs ``1 / time_scale`` as fast (2 = twice as slow).
        relative : bool
            Shift the trajectory so that it starts at the unit's current position.
        reverse : bool
            Fly it backwards.
        """

    @abc.abstractmethod
    def dock(self, units: Sequence[str]) -> None:
        """Latch the docking mechanisms of ``units`` (bodies merge if adjacent and slow)."""

    @abc.abstractmethod
    def undock(self, units: Sequence[str]) -> None:
        """Release ``units`` from their body (it splits into the released and the rest)."""

    @abc.abstractmethod
    def stop(self, units: Sequence[str]) -> None:
        """Abandon the current motion, come to rest and hover there (hold); a backend that streams
        setpoints brakes along a limited stop, never a velocity step. Not the Crazyflie high-level
        ``stop`` (motors off): that is ``arm(units, armed=False)`` on the ground, or
        :meth:`emergency_stop`."""

    @abc.abstractmethod
    def emergency_stop(self, units: Sequence[str] | None = None) -> None:
        """Cut the motors of ``units`` now (None: every unit), latched until reconnect (a
        Crazyflie: until reboot). The others fly on. Returns at once."""

    # --- optional capabilities (declared by the flags above; the defaults do nothing) ----
    def wait_uploads(self, timeout_s: float | None = None) -> None:
        """Block until every queued upload is written (at most ``timeout_s`` wall s; None: the
        backend's timeout); at once unless :attr:`slow_uploads`.

        Raises
        ------
        CommandRejectedError
            When an upload failed or did not finish in time.
        """
        return None

    def inject_fault(self, unit: str, *, rotors: Sequence[int] | None = None,
                     at_time: float | None = None) -> None:
        """Fail ``unit`` entirely (``rotors=None``) or the given model rotors at transport
        time ``at_time`` (s; None: now). Returns at once. Only where :attr:`injects_faults`.

        Raises
        ------
        UnsupportedError
            On a transport that cannot inject faults (the default).
        """
        raise self._unsupported("cannot inject faults (--inject needs a simulated vehicle or "
                                "a backend that plays faults)")

    def declare_fault(self, unit: str, rotors: Sequence[int] | None = None) -> None:
        """Tell ``unit``'s controller that the given model rotors (None: every rotor) have
        failed, so that its allocation leaves them out (the flight side detected the fault
        from telemetry). Returns at once. Only where :attr:`declares_faults`.

        Raises
        ------
        UnsupportedError
            On a transport whose vehicles cannot be told (the default).
        """
        raise self._unsupported("cannot declare a fault to its vehicles")

    def send_setpoint(self, unit: str, setpoint: StreamedSetpoint) -> None:
        """Stream one setpoint to ``unit`` (only where :attr:`streaming_setpoints`); streamed
        setpoints outrank the high-level commands until :meth:`notify_setpoints_stop` (a Crazyflie
        levels out after 0.5 s without one, stops its motors after 2 s). Returns at once.

        Raises
        ------
        UnsupportedError
            On a transport without streamed setpoints (the default).
        """
        raise self._unsupported("cannot stream setpoints")

    def notify_setpoints_stop(self, units: Sequence[str], remain_valid_ms: int = 100) -> None:
        """Hand ``units`` back to the high-level commands (the last setpoint stays valid
        ``remain_valid_ms`` ms where honoured). Returns at once; the default does nothing."""
        return None

    def set_param(self, unit: str, name: str, value: float) -> None:
        """Set vehicle parameter ``name`` (``group.name``) of ``unit``; a name the vehicle lacks
        warns once and is ignored. Only where :attr:`parameters`; returns once sent.

        Raises
        ------
        UnsupportedError
            On a transport without vehicle parameters (the default).
        """
        raise self._unsupported("has no vehicle parameters")

    def get_param(self, unit: str, name: str) -> float | None:
        """The vehicle parameter ``name`` of ``unit`` (None, with a warning once, when the
        vehicle lacks it). Only where :attr:`parameters`; blocks until read.

        Raises
        ------
        UnsupportedError
            On a transport without vehicle parameters (the default).
        """
        raise self._unsupported("has no vehicle parameters")

    def _unsupported(self, what: str) -> Exception:
        """The UnsupportedError of a capability this transport lacks (``what`` it cannot do)."""
        return UnsupportedError(f"this transport ({type(self).__name__}) {what}")

    def lost_units(self) -> tuple[str, ...]:
        """Units silent past the link timeout (they fail safe on their own); default none."""
        return ()

    def set_failsafe_status(self, active: bool) -> None:
        """Tell the vehicles that the flight side is in its fail-safe (the SITL's heartbeat
        carries it). Default: nothing to tell."""
        return None

    # --- what comes back --------------------------------------------------------------------
    @abc.abstractmethod
    def states(self) -> dict[str, UnitState]:
        """The latest state of every unit heard so far (a copy)."""

    @abc.abstractmethod
    def add_state_listener(self, listener: StateListener) -> None:
        """Call ``listener`` with every state received from now on."""

    @abc.abstractmethod
    def poll_events(self) -> list[TransportEvent]:
        """Events received since the previous call, oldest first. Returns at once."""

    @abc.abstractmethod
    def link_status(self) -> LinkStatus:
        """The link as seen now (LOST once silent for longer than the link timeout)."""

    @abc.abstractmethod
    def silence_s(self) -> float:
        """Wall-clock seconds since anything was last heard from the vehicles."""

    # --- time -------------------------------------------------------------------------------
    @abc.abstractmethod
    def time(self) -> float:
        """The transport clock now, s (the SITL clock, or the wall clock for real radios)."""

    @abc.abstractmethod
    def wait_until(self, t: float) -> None:
        """Block until the transport clock reaches ``t`` (s); in lock-step this advances the SITL.
        LinkLostError once the link is lost (never waits forever)."""


SITL_EVENT_KINDS: Mapping[str, EventKind] = {
    "collision": EventKind.COLLISION,
    "crash": EventKind.CRASH,
    "dock": EventKind.DOCK,
    "undock": EventKind.UNDOCK,
    "geofence": EventKind.GEOFENCE,
    "link_loss": EventKind.HEARTBEAT_LOST,
    "fault": EventKind.FAULT,
    "rejected": EventKind.REJECTED,
    "failsafe_land": EventKind.HEARTBEAT_LOST,
    "landed": EventKind.LANDED,
}
"""The transport event kind of each SITL event kind (its lower-case name); others are OTHER."""


def close_quietly(close: Callable[[], object]) -> None:
    """Call ``close`` (a link's or session's close) and ignore what it raises: closing anyway."""
    try:
        close()
    except Exception:  # noqa: BLE001 - closing anyway
        pass


class BufferedTransport(Transport):
    """A Transport whose receive threads fill the latest states, the pending events and the
    link status, under one lock; subclasses call :meth:`_init_buffers` in their constructor."""

    def _init_buffers(self, lock: threading.Lock | threading.RLock, ids: Sequence[str]) -> None:
        """The lock, its condition and the buffers of a transport of units ``ids`` (swarm-file
        order), not connected yet."""
        self._ids = tuple(ids)
        self._lock = lock
        self._cond = threading.Condition(lock)
        self._states: dict[str, UnitState] = {}
        self._events: list[TransportEvent] = []
        self._listeners: list[StateListener] = []
        self._status = LinkStatus.DISCONNECTED
        self._closing = threading.Event()
        self._threads: list[threading.Thread] = []

    @property
    def unit_ids(self) -> tuple[str, ...]:
        return self._ids

    def states(self) -> dict[str, UnitState]:
        with self._lock:
            return dict(self._states)

    def add_state_listener(self, listener: StateListener) -> None:
        with self._lock:
            self._listeners.append(listener)

    def poll_events(self) -> list[TransportEvent]:
        with self._lock:
            out, self._events = self._events, []
        return out

    def link_status(self) -> LinkStatus:
        with self._lock:
            return self._status

    def _set_closed(self) -> None:
        """The status after :meth:`close`: DISCONNECTED, unless the link was LOST."""
        with self._lock:
            if self._status is not LinkStatus.LOST:
                self._status = LinkStatus.DISCONNECTED

    def _wait_all(self, pending: Callable[[], list], deadline: float,
                  slice_s: float = 0.05) -> list:
        """Wait on the condition until ``pending()`` (called with the lock held) is empty or
        the monotonic ``deadline`` passed (s); what is still pending."""
        with self._cond:
            while True:
                left = deadline - _time.monotonic()
                waiting = pending()
                if not waiting or left <= 0:
                    return waiting
                self._cond.wait(min(left, slice_s))

    def _emit(self, kind: EventKind, units: Sequence[str], detail: str,
              data: Mapping[str, object] | None = None, *, t: float | None = None) -> None:
        """Queue an event at transport time ``t`` (None: now) and wake the waiters."""
        ev = TransportEvent(kind, self.time() if t is None else t, tuple(units), detail,
                            dict(data or {}))
        with self._cond:
            self._events.append(ev)
            self._cond.notify_all()

    def _store_states(self, states: Sequence[UnitState]) -> list[StateListener]:
        """Keep ``states`` as the latest and wake the waiters (lock held); the listeners to
        call with them once the lock is released."""
        for st in states:
            self._states[st.unit] = st
        self._cond.notify_all()
        return list(self._listeners) if states else []

    def _known(self, units: Sequence[str]) -> list[str]:
        """``units`` as a list; CommandRejectedError naming those that are not ours."""
        us = list(units)
        ids = set(self.unit_ids)
        bad = [u for u in us if u not in ids]
        if bad:
            raise CommandRejectedError(f"unknown unit(s) {', '.join(map(str, bad))}")
        return us

    def _check_fit(self, unit: str, n_pieces: int, byte_offset: int,
                   max_pieces: int | None = None) -> None:
        """CommandRejectedError unless ``n_pieces`` Poly4D pieces (1..``max_pieces``) fit the
        unit's trajectory memory from ``byte_offset`` (bytes)."""
        if n_pieces < 1 or (max_pieces is not None and n_pieces > max_pieces):
            most = "" if max_pieces is None else f" and at most {max_pieces}"
            raise CommandRejectedError(f"an upload to {unit} holds at least one piece{most}, "
                                       f"got {n_pieces}")
        if byte_offset < 0 or byte_offset + n_pieces * PIECE_BYTES > self.trajectory_memory_bytes:
            raise CommandRejectedError(
                f"{n_pieces} Poly4D pieces ({PIECE_BYTES * n_pieces} bytes) at byte "
                f"{byte_offset} do not fit {unit}'s {self.trajectory_memory_bytes}-byte "
                "trajectory memory")

    @staticmethod
    def _contact_units(units: Sequence[str], dock: bool) -> list[str]:
        """The units of a dock (at least two) or an undock (at least one), else
        CommandRejectedError."""
        us = list(units)
        if len(us) < (2 if dock else 1):
            raise CommandRejectedError("a dock needs at least two units" if dock
                                       else "an undock needs at least one unit")
        return us

    def _sleep_until(self, t: float, rate: Callable[[], float],
                     lost: Callable[[], str]) -> None:
        """Sleep in wall-clock slices of at most 10 ms until :meth:`time` reaches ``t`` (s),
        the clock running ``rate()`` transport seconds per wall second; LinkLostError with
        the message ``lost()`` once the status is LOST."""
        while True:
            if self._status is LinkStatus.LOST:
                raise LinkLostError(lost())
            left = t - self.time()
            if left <= 0:
                return
            _time.sleep(min(left / max(rate(), 1e-6), 0.01))

    def _start_thread(self, target: Callable[..., None], name: str, *args: object
                      ) -> threading.Thread:
        """Start a daemon worker thread, joined by :meth:`_join_threads`."""
        th = threading.Thread(target=target, args=args, daemon=True, name=name)
        th.start()
        self._threads.append(th)
        return th

    def _join_threads(self, timeout_s: float = 1.0) -> None:
        """Join the worker threads (each for at most ``timeout_s`` wall s) and forget them."""
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=timeout_s)
        self._threads.clear()
