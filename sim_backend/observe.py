"""Watching a SITL's Zenoh traffic: states, clock, events and the flight side's setpoints.

An :class:`Observer` opens its own Zenoh session (listening on a loopback port, so that a
SITL started with ``--connect`` to it, and the flight side through the SITL's gossip, reach
it), subscribes to one swarm's keys, decodes every message with :mod:`sim_backend.protocol`
and keeps the latest picture (:class:`Snapshot`); listeners get every decoded message as it
arrives (the MCAP recorder writes them). It sends nothing: any number of observers may
watch one flight. The live view (:mod:`sim_backend.view`) and the recorder
(:mod:`sim_backend.record`) are observers.

Setpoints: the flight side's commands are mirrored per unit: a GoTo's goal, a streamed
Setpoint's position, or the position of the last started trajectory at the SITL clock (its
uploaded Poly4D pieces evaluated, time scale and reverse applied; a relative trajectory is
shown from the unit's position when it started).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_backend import protocol as p

__all__ = ["Observer", "Snapshot", "free_tcp_endpoint", "reference_position"]


def free_tcp_endpoint() -> str:
    """``tcp/127.0.0.1:PORT`` on a port free at the time of the call."""
    from sim_backend.launch import free_tcp_port

    return f"tcp/127.0.0.1:{free_tcp_port()}"


def reference_position(pieces: np.ndarray, tau: float, *, time_scale: float = 1.0,
                       reverse: bool = False) -> np.ndarray:
    """Position (m) of a Poly4D trajectory ``tau`` seconds after its start.

    Parameters
    ----------
    pieces : ndarray, shape (P, 33)
        Rows ``x[0..7] y[0..7] z[0..7] yaw[0..7] duration``, coefficients in ascending powers
        of the piece's local time (s).
    tau : float
        Time since the start, s (clamped to the trajectory).
    time_scale : float
        > 1 flies slower.
    reverse : bool
        Flown backwards.
    """
    coef = pieces[:, :32].reshape(-1, 4, 8)
    dur = pieces[:, 32]
    total = float(dur.sum())
    s = min(max(tau / time_scale, 0.0), total)
    if reverse:
        s = total - s
    ends = np.cumsum(dur)
    k = min(int(np.searchsorted(ends, s, side="right")), len(dur) - 1)
    local = s - (ends[k] - dur[k])
    return coef[k, :3] @ (local ** np.arange(8))


@dataclass
class Snapshot:
    """The latest of everything an observer heard (a copy: safe to read).

    Attributes
    ----------
    t : float or None
        SITL clock, s (None before the first Clock or state).
    clock : protocol.Clock or None
    states : dict of str to protocol.State
    setpoints : dict of str to ndarray, shape (3,)
        Mirrored setpoint position per unit, m.
    events : list of protocol.Event
        Every event so far, in arrival order.
    """

    t: float | None = None
    clock: p.Clock | None = None
    states: dict[str, p.State] = field(default_factory=dict)
    setpoints: dict[str, np.ndarray] = field(default_factory=dict)
    events: list[p.Event] = field(default_factory=list)


class Observer:
    """Subscribes to one swarm's Zenoh keys and keeps the latest picture.

    Parameters
    ----------
    swarm_name : str
        The SITL's swarm name (its key space).
    listen : sequence of str, optional
        Endpoints to listen on (default: one free loopback port, :attr:`endpoints`).
    connect : sequence of str
        Endpoints to connect to (a SITL's ``--listen``).
    zenoh_config : str, optional
        A Zenoh JSON5 configuration file.
    """

    def __init__(self, swarm_name: str, *, listen: Sequence[str] | None = None,
                 connect: Sequence[str] = (), zenoh_config: str | None = None) -> None:
        import zenoh

        from sim_backend.server import zenoh_config as make_config

        self.name = p.validate_name(swarm_name, "swarm name")
        self.endpoints = list(listen) if listen is not None else [free_tcp_endpoint()]
        self._lock = threading.Lock()
        self._snap = Snapshot()
        self._memory: dict[tuple[str, int], np.ndarray] = {}
        self._running: dict[str, tuple[np.ndarray, float, float, bool, np.ndarray]] = {}
        self._listeners: list[Callable[[str, object], None]] = []
        self.malformed = 0
        self.session = zenoh.open(make_config(self.endpoints, list(connect), zenoh_config))
        n = self.name
        self._subs = [self.session.declare_subscriber(k, self._on_sample) for k in (
            p.states_key(n), p.clock_key(n), p.events_key(n), p.unit_cmd_key(n, "*"),
            p.unit_traj_key(n, "*"), p.all_cmd_key(n))]

    def add_listener(self, fn: Callable[[str, object], None]) -> None:
        """Call ``fn(key, message)`` for every decoded message (from Zenoh's thread)."""
        self._listeners.append(fn)

    def snapshot(self) -> Snapshot:
        """A copy of the latest picture, with the running trajectories evaluated."""
        with self._lock:
            s = self._snap
            snap = Snapshot(s.t, s.clock, dict(s.states), {}, list(s.events))
        if snap.t is not None:
            snap.setpoints = self.setpoints(snap.t)
        return snap

    def setpoints(self, t: float) -> dict[str, np.ndarray]:
        """Mirrored setpoint position (m) of every unit that has one, at SITL time ``t``."""
        with self._lock:
            out = dict(self._snap.setpoints)
            running = dict(self._running)
        for u, (pieces, t0, scale, rev, shift) in running.items():
            out[u] = reference_position(pieces, t - t0, time_scale=scale, reverse=rev) + shift
        return out

    def close(self) -> None:
        """Undeclare and close the session (idempotent)."""
        subs, self._subs = self._subs, []
        for s in subs:
            s.undeclare()
        if subs:
            self.session.close()

    # ------------------------------------------------------------------ messages

    def _on_sample(self, sample: object) -> None:
        key = str(sample.key_expr)
        try:
            msg = p.decode(sample.payload.to_bytes())
        except p.ProtocolError:
            self.malformed += 1
            return
        unit = p.unit_id_from_key(key)
        with self._lock:
            self._apply(unit, msg)
        for fn in self._listeners:
            fn(key, msg)

    def _units(self, unit: str | None) -> list[str]:
        return [unit] if unit is not None else list(self._snap.states)

    def _apply(self, unit: str | None, msg: object) -> None:
        s = self._snap
        if isinstance(msg, p.StateBatch):
            s.t = msg.t
            for st in msg.states:
                s.states[st.unit] = st
        elif isinstance(msg, p.State):
            s.states[msg.unit] = msg
        elif isinstance(msg, p.Clock):
            s.clock, s.t = msg, msg.t
        elif isinstance(msg, p.Event):
            s.events.append(msg)
        elif isinstance(msg, p.UploadTrajectory) and unit is not None:
            key = (unit, msg.trajectory_id)
            total = int(msg.total_pieces or len(msg.pieces))
            mem = self._memory.get(key)
            if mem is None or msg.piece_offset == 0 or len(mem) != total:
                mem = np.zeros((total, p.PIECE_FLOATS))
            rows = np.asarray(msg.pieces, dtype=float)
            mem[msg.piece_offset:msg.piece_offset + len(rows)] = rows
            self._memory[key] = mem
        elif isinstance(msg, p.StartTrajectory):
            t_now = s.t or 0.0
            for u in self._units(unit):
                pieces = self._memory.get((u, msg.trajectory_id))
                if pieces is None:
                    continue
                t0 = msg.start_time if msg.start_time >= 0 else t_now
                shift = np.zeros(3)
                if msg.relative and u in s.states:
                    start = reference_position(pieces, 0.0, time_scale=msg.time_scale,
                                               reverse=msg.reverse)
                    shift = np.asarray(s.states[u].pos) - start
                self._running[u] = (pieces, t0, msg.time_scale, msg.reverse, shift)
        elif isinstance(msg, p.GoTo):
            for u in self._units(unit):
                self._running.pop(u, None)
                goal = np.array([msg.x, msg.y, msg.z], dtype=float)
                if msg.relative and u in s.states:
                    goal = goal + np.asarray(s.states[u].pos)
                s.setpoints[u] = goal
        elif isinstance(msg, p.Setpoint):
            for u in self._units(unit):
                self._running.pop(u, None)
                s.setpoints[u] = np.asarray(msg.pos, dtype=float)
        elif isinstance(msg, (p.Takeoff, p.Land)):
            for u in self._units(unit):
                self._running.pop(u, None)
                if u in s.states:
                    x, y, _ = s.states[u].pos
                    s.setpoints[u] = np.array([x, y, float(msg.height)])
