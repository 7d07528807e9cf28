"""The clock and the events of one flight: one wait loop, one event dispatch.

A :class:`Session` wraps a connected transport for the flight driver. Every wait of a flight is
:meth:`Session.wait`, and every event read goes through :meth:`Session.dispatch`, which records it
and decides what it means: a lost link ends the flight (``LINK_LOST``); a unit gone silent is left
out of the waits (while flying, the rest fail safe); a ``fault`` is queued in :attr:`Session.faults`
for the driver (and, read from telemetry with rotors named, declared to the vehicle where it can be:
:meth:`Transport.declare_fault`); a crash, collision, geofence breach, heartbeat loss or refused
command is the fail-safe (``FAILSAFE``), except for units already given up; while landing
(:attr:`Watch.LANDING`) only a lost link stops the wait. Each tick also reads the states (with the
model CM where the vehicles report none), keeps the lowest CM of a faulty body and prints progress.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from flight.cm_watch import CmRecorder, ModelCm
from flight.detection import vehicle_declaration
from flight.errors import FlightError, LinkLostError
from flight.params import DriverParams
from flight.report import Outcome
from flight.transport import EventKind, Transport, TransportEvent, UnitState

__all__ = ["Watch", "FlightAborted", "Session", "ENDING_EVENTS", "T_EPS"]

T_EPS = 1e-6
"""Clock tolerance, s: a lock-step clock sums integration steps, so it lands within rounding
of a requested time."""

ENDING_EVENTS = frozenset({EventKind.COLLISION, EventKind.CRASH, EventKind.GEOFENCE,
                           EventKind.HEARTBEAT_LOST, EventKind.REJECTED})
"""Events that end a flight in the fail-safe whatever the fault policy."""


class Watch(enum.Enum):
    """What a wait watches."""

    FLIGHT = "flight"
    """Every event counts (see the module docstring)."""
    LANDING = "landing"
    """Only a lost link stops the wait; everything else is recorded."""


class FlightAborted(FlightError):
    """The flight cannot go on as planned: the fail-safe, a lost link, or a refusal.

    Attributes
    ----------
    reason : str
    outcome : Outcome
    """

    def __init__(self, reason: str, outcome: Outcome = Outcome.FAILSAFE) -> None:
        super().__init__(reason)
        self.reason = reason
        self.outcome = outcome


class Session:
    """One flight on a connected transport: its clock, its events, its progress.

    Parameters
    ----------
    transport : Transport
        Connected.
    params : DriverParams
    faults : mapping of str to fault
        What the flight side knows of every unit (``"none"``, ``"unit"`` or rotors); the
        driver updates it (:attr:`known_faults`).
    model_cm : ModelCm or None
        Fills in the CM of vehicles that report none.
    origin : (float, float, float)
        World position of grid cell (0, 0), m, for the model CM's cells (the driver moves it
        with the assembly); its z is the ground of units without a measured one.
    on_line : callable or None
        Receives the progress lines.

    Attributes
    ----------
    events : list of TransportEvent
        Everything read or recorded, in order.
    faults : list of TransportEvent
        Fault events read and not yet taken by the driver.
    given_up : set of str
        Units landed apart on purpose (a piece given up, a straying unit).
    t_takeoff : float
        Transport time of mission time 0 (the first take-off command), s.
    """

    def __init__(self, transport: Transport, params: DriverParams, *,
                 faults: Mapping[str, object] | None = None, model_cm: ModelCm | None = None,
                 origin: Sequence[float] = (0.0, 0.0, 0.0),
                 on_line: Callable[[str], None] | None = None) -> None:
        self.transport = transport
        self.params = params
        self.known_faults: dict[str, object] = dict(faults or {})
        self.model_cm = model_cm
        self.origin = tuple(float(v) for v in origin)
        self.say = on_line or (lambda _line: None)
        self.events: list[TransportEvent] = []
        self.faults: list[TransportEvent] = []
        self.given_up: set[str] = set()
        self.silent: set[str] = set()
        self.ground: dict[str, float] = {}
        self.t_takeoff = transport.time()
        self.max_tracking_error = 0.0
        self.min_faulty_cm: float | None = None
        self.cm = CmRecorder()
        transport.add_state_listener(self.cm)
        self._uncontrollable: set[str] = set()
        self._progress: tuple[str, int, int] | None = None
        self.phase, self.step, self.n_steps = "preflight", 0, 0

    # ------------------------------------------------------------------ clock and records
    def now(self) -> float:
        """The transport clock, s."""
        return self.transport.time()

    def mission_time(self) -> float:
        """Seconds since the first take-off command."""
        return self.transport.time() - self.t_takeoff

    def record(self, kind: EventKind, detail: str, units: Sequence[str] = (),
               **data: object) -> TransportEvent:
        """Add the driver's own event (now)."""
        ev = TransportEvent(kind, self.transport.time(), tuple(units), detail, dict(data))
        self.events.append(ev)
        return ev

    def set_progress(self, phase: str, step: int = 0, n_steps: int = 0) -> None:
        """What is being flown (for the progress lines)."""
        self.phase, self.step, self.n_steps = phase, step, n_steps

    def _print_progress(self) -> None:
        key = (self.phase, self.step, self.n_steps)
        if key == self._progress:
            return
        self._progress = key
        self.say(f"  {self.phase:<9} step {self.step} of {self.n_steps}  t = "
                 f"{self.mission_time():7.2f} s  worst tracking error "
                 f"{self.max_tracking_error:.3f} m")

    # ------------------------------------------------------------------ events
    def dispatch(self, ev: TransportEvent, watch: Watch) -> None:
        """Record one event and act on it (module docstring)."""
        self.events.append(ev)
        if ev.kind is EventKind.LINK_LOST and not ev.units:
            raise FlightAborted(ev.detail, Outcome.LINK_LOST)
        if watch is Watch.LANDING:
            if ev.kind is EventKind.LINK_LOST:
                self.silent.update(ev.units)
            return
        if ev.kind is EventKind.FAULT:
            self.faults.append(ev)
            self._declare(ev)
            return
        if ev.kind in (EventKind.CRASH, EventKind.REJECTED) and ev.units \
                and set(ev.units) <= self.given_up:
            return  # a piece given up (landed apart) came down or refused: already reported
        if ev.kind is EventKind.LINK_LOST:  # one unit went silent: it lands by itself
            self.silent.update(ev.units)
        if ev.kind in ENDING_EVENTS or ev.kind is EventKind.LINK_LOST:
            who = f" ({', '.join(ev.units)})" if ev.units else ""
            raise FlightAborted(f"{ev.kind.value}{who} at t = {ev.t:.2f} s: "
                                f"{ev.detail}".rstrip(": "))

    def _declare(self, ev: TransportEvent) -> None:
        """A fault read from telemetry: tell the vehicle at once, where its protocol can
        (:func:`flight.detection.vehicle_declaration`), so that its controller stops
        allocating to the failed rotors while the driver decides what to do."""
        decl = vehicle_declaration(ev)
        if decl is None or not self.transport.declares_faults:
            return
        unit, rotors = decl
        self.transport.declare_fault(unit, rotors)
        self.say(f"  declared to {unit}: " + ("every rotor" if rotors is None else "rotor"
                 + ("s " if len(rotors) > 1 else " ") + ", ".join(map(str, rotors)))
                 + " failed")

    def drain(self) -> None:
        """Record the events still queued, acting on none (after the end)."""
        self.events.extend(self.transport.poll_events())

    def take_faults(self) -> list[TransportEvent]:
        """The queued fault events (the queue is emptied)."""
        out, self.faults = self.faults, []
        return out

    # ------------------------------------------------------------------ states
    def states(self) -> dict[str, UnitState]:
        """The transport's states, with the model CM where the vehicles report none."""
        st = self.transport.states()
        if self.model_cm is None:
            return st
        st, filled = self.model_cm.fill(st, self.known_faults, self.origin,
                                        exclude=self.given_up)
        for s in filled:
            self.cm(s)
        return st

    def _watch_cm(self, states: Mapping[str, UnitState]) -> None:
        for u, s in states.items():
            if not (s.faulty or self.known_faults.get(u, "none") != "none") or not s.flying \
                    or s.cm is None or not np.isfinite(s.cm) or u in self.given_up:
                continue
            if self.min_faulty_cm is None or s.cm < self.min_faulty_cm:
                self.min_faulty_cm = float(s.cm)
            if s.cm <= 0 and u not in self._uncontrollable:
                self._uncontrollable.add(u)
                self.record(EventKind.UNCONTROLLABLE,
                            f"faulty unit {u} in a body with CM {s.cm:.4f} <= 0", [u],
                            cm=round(float(s.cm), 6))

    def gone(self) -> set[str]:
        """Units not heard any more (lost-link events, the transport's ``lost_units``)."""
        return self.silent | set(self.transport.lost_units())

    def airborne(self, units: Iterable[str] | None = None) -> list[str]:
        """The units (default: every unit) flying now, except those gone silent or given up."""
        st = self.transport.states()
        gone = self.gone() | self.given_up
        ids = self.transport.unit_ids if units is None else units
        return [u for u in ids if u in st and st[u].flying and u not in gone]

    def landed(self, units: Iterable[str]) -> bool:
        """True when every one of ``units`` (but the silent) is down and at rest."""
        st = self.transport.states()
        gone = self.gone()
        for u in units:
            s = st.get(u)
            if u in gone:
                continue
            if s is None or s.flying or float(np.linalg.norm(s.velocity)) > 0.05:
                return False
        return True

    # ------------------------------------------------------------------ the wait loop
    def wait(self, until: float, *, watch: Watch = Watch.FLIGHT,
             on_tick: Callable[[dict[str, UnitState]], None] | None = None) -> None:
        """Let the transport clock run to ``until`` (s) in ticks of ``tick_s``; each tick
        dispatches the events, reads the states, watches the CM, calls ``on_tick(states)``
        and prints progress. Raises :class:`FlightAborted` (see :meth:`dispatch`)."""
        tick = self.params.tick_s
        while self.transport.time() < until - T_EPS:
            try:
                self.transport.wait_until(min(until, self.transport.time() + tick))
            except LinkLostError as exc:
                self.drain()
                raise FlightAborted(str(exc), Outcome.LINK_LOST) from None
            for ev in self.transport.poll_events():
                self.dispatch(ev, watch)
            states = self.states()
            self._watch_cm(states)
            if on_tick is not None:
                on_tick(states)
            self._print_progress()

    def sleep(self, duration_s: float, *, watch: Watch = Watch.FLIGHT) -> None:
        """:meth:`wait` for ``duration_s`` from now."""
        self.wait(self.transport.time() + duration_s, watch=watch)

    def settle(self, units: Sequence[str], longest_s: float) -> None:
        """Wait until every one of ``units`` is slower than ``settle_speed_mps``, at most
        ``longest_s``."""
        end = self.transport.time() + longest_s
        while self.transport.time() < end - T_EPS:
            st = self.transport.states()
            if all(float(np.linalg.norm(st[u].velocity)) < self.params.settle_speed_mps
                   for u in units if u in st):
                return
            self.sleep(self.params.tick_s)
