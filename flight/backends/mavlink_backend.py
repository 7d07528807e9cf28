"""The MAVLink backend: a :class:`flight.transport.Transport` over pymavlink.

One pymavlink connection (MAVLink 2, system 255, component 190) per unit, addressed by its ``uri``
(``udpout:``, ``udpin:``, ``udp:``, ``tcp:``, ``tcpin:``, ``serial:DEV[:BAUD]``, ``/dev/...``,
``COMn``; none: ``udpout:127.0.0.1:(14560 + k)``, the SITL endpoints' default), with PX4
conventions: heartbeats both ways (a silent unit is lost, all silent is LOST); arming, take-off,
landing, offboard and the simulator's dock and fault commands as ``COMMAND_LONG`` with their
``COMMAND_ACK`` awaited and retried; trajectories kept in this process and streamed by one thread as
``SET_POSITION_TARGET_LOCAL_NED`` (ENU to NED, sampled half a round trip ahead); telemetry stamped
on the transport clock (the wall clock) through ``TIMESYNC``; faults from ``ESC_INFO`` failure flags
and the SITL's report, through one :class:`~flight.detection.EscFailureWatch` per unit. With a
signing key every message sent is MAVLink 2 signed and unsigned ones received are dropped.
NAV_TAKEOFF / NAV_LAND param7 is an AMSL altitude from the vehicle's GLOBAL_POSITION_INT (NaN and
MIS_TAKEOFF_ALT before one came). docs/mavlink.md ("Architecture", "Fault telemetry", "Signing") has
the details."""

from __future__ import annotations

import math
import os
import select
import threading
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flight.detection import EscFailureWatch
from flight.errors import CommandRejectedError, LinkLostError
from flight.transport import (
    SITL_EVENT_KINDS,
    BufferedTransport,
    EventKind,
    LinkStatus,
    StateListener,
    TransportEvent,
    UnitState,
    close_quietly,
)
from trajectories.pieces import Piece, PiecewisePolynomial, hold_piece
from trajectories.profiles import brake_to_rest
from transformars.rotor_numbering import PX4_QUAD_X_MOTOR_OF_ROTOR
from transformars.vehicle_links import mavlink as C

__all__ = ["MavlinkTransport", "create_transport", "default_uri", "check_uri", "Setpoint",
           "TrajectorySource", "hold_source", "goto_source", "brake_source",
           "HOLD_ACCELERATION", "HOLD_JERK"]

_MAVLINK_PREFIXES = ("udpout:", "udpin:", "udp:", "udpbcast:", "tcp:", "tcpin:", "serial:")
_GCS_SYSID, _GCS_COMPID = 255, 190

def default_uri(index: int, base_port: int = C.DEFAULT_BASE_PORT,
                host: str = "127.0.0.1") -> str:
    """The URI of unit ``index`` (swarm-file order) on the SITL endpoints."""
    return f"udpout:{host}:{base_port + int(index)}"


def check_uri(uri: str) -> str:
    """``uri`` if it is a MAVLink address (see the module docstring), else ValueError."""
    u = str(uri).strip()
    if "://" not in u and u.startswith(_MAVLINK_PREFIXES) or u.startswith("/dev/") or (
            u.upper().startswith("COM") and u[3:].split(":")[0].isdigit()):
        return u
    raise ValueError(f"{uri!r} is not a MAVLink address (udpout:, udpin:, udp:, tcp:, tcpin:, "
                     "serial:DEVICE[:BAUD], /dev/..., COMn)")


def _open_connection(uri: str, signing_key: bytes | None = None, link_id: int = 0) -> Any:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    from transformars.vehicle_links import esc_info as esc

    esc.install()  # ESC_INFO, which some pymavlink releases do not decode

    baud = 57600
    dev = uri
    if uri.startswith("serial:"):
        dev = uri[len("serial:"):]
    if uri.startswith("serial:") or uri.startswith("/dev/") or uri.upper().startswith("COM"):
        head, _, tail = dev.rpartition(":")
        if head and tail.isdigit():
            dev, baud = head, int(tail)
    conn = mavutil.mavlink_connection(dev, baud=baud, source_system=_GCS_SYSID,
                                      source_component=_GCS_COMPID, dialect="common",
                                      autoreconnect=True)
    if signing_key is not None:
        # no callback for unsigned messages: pymavlink refuses them (and counts them)
        conn.setup_signing(bytes(signing_key), sign_outgoing=True, link_id=link_id & 0xFF)
    return conn


# ---------------------------------------------------------------------- setpoint sources


@dataclass(frozen=True)
class Setpoint:
    """A full-state setpoint in ENU: position m, velocity m/s, acceleration m/s^2, yaw rad."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float


class TrajectorySource:
    """Samples a piecewise polynomial on the transport clock; holds its start before ``t0`` and its
    end after.

    Parameters
    ----------
    poly : trajectories.pieces.PiecewisePolynomial
        x, y, z (m) and yaw (rad) over local time (s).
    t0 : float
        Transport time of local time 0, s.
    time_scale : float
        Local time runs ``1 / time_scale`` as fast.
    offset : ndarray, shape (3,)
        Added to the positions (relative trajectories), m.
    reverse : bool
        Flown backwards.
    """

    def __init__(self, poly: PiecewisePolynomial, t0: float, time_scale: float = 1.0,
                 offset: Sequence[float] = (0.0, 0.0, 0.0), reverse: bool = False) -> None:
        self.poly = poly
        self.total = poly.duration
        self.t0 = float(t0)
        self.scale = float(time_scale) if time_scale > 0 else 1.0
        self.offset = np.asarray(offset, dtype=float).reshape(3)
        self.reverse = bool(reverse)

    def sample(self, t: float) -> Setpoint:
        """The setpoint at transport time ``t`` (s)."""
        s = (t - self.t0) / self.scale
        local = min(max(self.total - s if self.reverse else s, 0.0), self.total)
        p = self.poly.evaluate(local)
        v, a = np.zeros(4), np.zeros(4)
        if 0.0 <= s <= self.total:  # moving (held before and after)
            sign = -1.0 if self.reverse else 1.0
            v = self.poly.evaluate(local, 1) * sign / self.scale
            a = self.poly.evaluate(local, 2) / (self.scale * self.scale)
        return Setpoint(p[:3] + self.offset, v[:3], a[:3], float(p[3]))

    @property
    def end_time(self) -> float:
        """Transport time at which the trajectory ends, s."""
        return self.t0 + self.total * self.scale


def hold_source(pos: Sequence[float], yaw: float) -> TrajectorySource:
    """A source that holds ``pos`` (m) and ``yaw`` (rad)."""
    pose = (*(float(v) for v in pos), float(yaw))
    return TrajectorySource(PiecewisePolynomial((hold_piece(pose, 1.0),)), 0.0)


HOLD_ACCELERATION = 2.0
"""Largest acceleration of the hold's braking setpoint, m/s^2 (PX4's MPC_ACC_HOR defaults to 3;
the SITL's own hold brakes within the same 2 m/s^2, docs/sim.md "The hold brakes")."""

HOLD_JERK = 5.0
"""Largest jerk of the hold's braking setpoint, m/s^3 (PX4's MPC_JERK_AUTO defaults to 4,
ArduPilot's horizontal position controller to 5; the SITL's hold uses 5)."""


def brake_source(sp: Setpoint, t0: float, max_acceleration: float = HOLD_ACCELERATION,
                 max_jerk: float = HOLD_JERK) -> TrajectorySource:
    """A hold that brakes from ``sp`` at transport time ``t0`` (s) to rest along ruckig's
    time-optimal jerk-limited stop (:func:`trajectories.profiles.brake_to_rest`), then holds there
    at ``sp``'s yaw.

    Acceleration stays within ``max_acceleration`` (m/s^2) and jerk within ``max_jerk`` (m/s^3)
    (norms over x, y, z) from a setpoint whose acceleration is at most half the limit or along its
    velocity; position, velocity and acceleration are continuous at ``t0`` (no velocity step to tilt
    a piece short of torque). From 0.3 m/s: 0.49 s and 7.3 cm with the defaults."""
    pieces = brake_to_rest(sp.pos, sp.vel, sp.acc, max_acceleration, max_jerk, yaw=sp.yaw)
    if not pieces:
        return hold_source(sp.pos, sp.yaw)
    return TrajectorySource(PiecewisePolynomial(pieces), t0)


def goto_source(start: Sequence[float], start_yaw: float, goal: Sequence[float], goal_yaw: float,
                duration: float, t0: float) -> TrajectorySource:
    """A rest-to-rest 7th-order path from ``start`` to ``goal`` (m) in ``duration`` s from transport
    time ``t0``; yaw turns the short way."""
    T = max(float(duration), 1e-3)
    p0 = np.r_[np.asarray(start, dtype=float), float(start_yaw)]
    d = np.r_[np.asarray(goal, dtype=float), float(goal_yaw)] - p0
    d[3] = C.wrap_pi(d[3])
    c = np.zeros((4, 8))
    c[:, 0] = p0
    for k, w in ((4, 35.0), (5, -84.0), (6, 70.0), (7, -20.0)):
        c[:, k] = w * d / T**k
    return TrajectorySource(PiecewisePolynomial((Piece(T, c),)), t0)


# ---------------------------------------------------------------------- per-unit link


@dataclass
class _Link:
    uid: str
    index: int
    uri: str
    conn: Any = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    sysid: int | None = None
    compid: int = 1
    last_heard: float | None = None
    heard_position: bool = False
    lost: bool = False
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    armed: bool = False
    mode: str = ""
    system_status: int = 0
    landed_state: int | None = None
    body: int = -1
    flags: int | None = None
    cm: float | None = None
    acks: dict[int, int] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    rtt: float = 0.0
    ts_sent: int = 0
    boot_offset: float | None = None
    source: TrajectorySource | None = None
    want_offboard: bool = False
    setpoints_sent: int = 0
    esc: EscFailureWatch | None = None
    propulsion_ok: bool | None = None
    battery_v: float | None = None  # SYS_STATUS voltage_battery, V (None: not reported)
    esc_reports: int = 0
    amsl_offset: float | None = None  # AMSL altitude minus world z, m (GLOBAL_POSITION_INT)


class MavlinkTransport(BufferedTransport):
    """Transport to MAVLink vehicles (PX4 conventions) through pymavlink.

    Parameters
    ----------
    unit_ids, uris : sequence of str
        The units in swarm-file order and one MAVLink address each.
    link_timeout_s : float
        Wall-clock silence after which a unit is lost, s.
    heartbeat_hz : float
        Ground-station heartbeat rate, Hz (PX4 needs one at least every COM_DL_LOSS_T).
    setpoint_hz : float
        Setpoint streaming rate, Hz (>= 20; PX4 needs > 2).
    ack_timeout_s : float
        Base wait for one acknowledgement, s (plus twice the measured round trip).
    retries : int
        Attempts per command before a unit is declared silent.
    timesync : bool
        Measure the round trip with TIMESYNC (1 Hz) to stamp states and lead setpoints.
    n_rotors : int
        Rotors per unit (ESC numbering: PX4 quad X for 4, else ESC ``k + 1`` for rotor k).
    known_faults : mapping of str to fault, optional
        Unit -> ``"unit"`` or failed rotor indices already known (the swarm file's): not
        reported again when the ESCs report them.
    signing_key : bytes or None
        The swarm's 32-byte MAVLink 2 signing key (None: unsigned links).
    brake_acceleration, brake_jerk : float
        Limits of the braking setpoint of :meth:`stop`, m/s^2 and m/s^3.
    """

    scheduled_start = True
    docking = True
    injects_faults = True  # the simulator-only fault command (SITL vehicles)
    trajectory_memory_bytes = 1 << 20  # the trajectories live in this process

    def __init__(self, unit_ids: Sequence[str], uris: Sequence[str], *,
                 link_timeout_s: float = 0.5, heartbeat_hz: float = 2.0,
                 setpoint_hz: float = 50.0, ack_timeout_s: float = 0.25, retries: int = 6,
                 timesync: bool = True, n_rotors: int = 4,
                 known_faults: Mapping[str, object] | None = None,
                 signing_key: bytes | None = None,
                 brake_acceleration: float = HOLD_ACCELERATION,
                 brake_jerk: float = HOLD_JERK) -> None:
        if len(unit_ids) != len(uris):
            raise ValueError("one URI per unit")
        if not (brake_acceleration > 0 and brake_jerk > 0
                and math.isfinite(brake_acceleration) and math.isfinite(brake_jerk)):
            raise ValueError(f"brake limits must be positive and finite, got "
                             f"{brake_acceleration:g} m/s^2, {brake_jerk:g} m/s^3")
        self.brake_acceleration, self.brake_jerk = float(brake_acceleration), float(brake_jerk)
        if setpoint_hz < 20:
            raise ValueError(f"setpoint_hz must be >= 20 Hz, got {setpoint_hz:g}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"a signing key is 32 bytes, got {len(signing_key)}")
        self._signing_key = None if signing_key is None else bytes(signing_key)
        self._links = {u: _Link(u, k, check_uri(uri)) for k, (u, uri) in
                       enumerate(zip(unit_ids, uris, strict=True))}
        self.link_timeout_s = float(link_timeout_s)
        self._hb_period = 1.0 / float(heartbeat_hz)
        self._sp_period = 1.0 / float(setpoint_hz)
        self.ack_timeout_s = float(ack_timeout_s)
        self.retries = max(1, int(retries))
        self._timesync = bool(timesync)
        self._init_buffers(threading.Lock(), unit_ids)
        self._origin = _time.monotonic()
        self.texts: list[tuple[str, int, str]] = []
        """(unit, severity, text) of every STATUSTEXT received."""
        self.stream_ticks = 0
        """Ticks of the streaming thread so far."""
        self._memory: dict[str, dict[int, PiecewisePolynomial]] = {}
        self._chunks: dict[tuple[str, int], dict[int, str]] = {}
        self._texts_done: dict[tuple[str, int], float] = {}
        self._rx_alive = _time.monotonic()  # last turn of the receive loop
        self.n_rotors = int(n_rotors)
        self.esc_numbering: tuple[int, ...] = PX4_QUAD_X_MOTOR_OF_ROTOR \
            if self.n_rotors == 4 else tuple(range(1, self.n_rotors + 1))
        """PX4 ESC number (1-based) of each model rotor."""
        known = dict(known_faults or {})
        bad = [u for u in known if u not in self._links]
        if bad:
            raise ValueError(f"known faults of unknown unit(s) {', '.join(map(str, bad))}")
        for u, lk in self._links.items():
            lk.esc = EscFailureWatch(u, self.n_rotors)
            f = known.get(u, "none")
            if f == "unit":
                lk.esc.failed.update(range(self.n_rotors))
            elif f not in ("none", None):
                lk.esc.failed.update(int(k) for k in f)

    # ------------------------------------------------------------------ life cycle
    @property
    def uris(self) -> dict[str, str]:
        """The MAVLink address of each unit."""
        return {u: lk.uri for u, lk in self._links.items()}

    def connect(self, timeout_s: float = 10.0) -> None:
        """Open every connection, send heartbeats and wait until each unit sent a HEARTBEAT and a
        LOCAL_POSITION_NED; blocks.

        Raises
        ------
        LinkLostError
            Naming (with URIs) the units not heard within ``timeout_s``; all is closed again.
        """
        if self._status is not LinkStatus.DISCONNECTED:
            return
        try:
            for lk in self._links.values():
                lk.conn = _open_connection(lk.uri, self._signing_key, lk.index)
        except OSError as exc:
            self.close()
            raise LinkLostError(f"cannot open a MAVLink connection: {exc}") from None
        self._origin = _time.monotonic()
        self._closing.clear()
        self._status = LinkStatus.UP
        self._start_thread(self._receive_loop, "mavlink-rx")
        self._start_thread(self._stream_loop, "mavlink-stream")
        deadline = _time.monotonic() + timeout_s
        missing = self._wait_all(lambda: [lk for lk in self._links.values()
                                          if lk.sysid is None or not lk.heard_position], deadline)
        if missing:
            self.close()
            raise LinkLostError(
                f"no answer within {timeout_s:g} s from "
                + ", ".join(f"{lk.uid} ({lk.uri})" for lk in missing)
                + ": nothing was armed or flown")

    def close(self) -> None:
        """Stop streaming and heartbeats, close the connections (idempotent)."""
        self._closing.set()
        self._join_threads()
        for lk in self._links.values():
            if lk.conn is not None:
                close_quietly(lk.conn.close)
                lk.conn = None
        self._set_closed()

    # ------------------------------------------------------------------ receiving
    def _receive_loop(self) -> None:
        while not self._closing.is_set():
            self._rx_alive = _time.monotonic()
            conns = {lk.conn.fd: lk for lk in self._links.values()
                     if lk.conn is not None and getattr(lk.conn, "fd", None) is not None}
            if not conns:
                _time.sleep(0.01)
                continue
            try:
                ready, _, _ = select.select(list(conns), [], [], 0.02)
            except (OSError, ValueError):
                if self._closing.is_set():
                    return
                _time.sleep(0.01)
                continue
            for fd in ready:
                lk = conns[fd]
                for _ in range(200):
                    try:
                        msg = lk.conn.recv_msg() if lk.conn is not None else None
                    except Exception:  # noqa: BLE001 - a broken link shows as silence
                        msg = None
                    if msg is None:
                        break
                    self._on_message(lk, msg)

    def _on_message(self, lk: _Link, msg: Any) -> None:
        ty = msg.get_type()
        if ty == "BAD_DATA":
            return
        now = _time.monotonic()
        state: UnitState | None = None
        event: TransportEvent | None = None
        with self._cond:
            if ty == "HEARTBEAT":
                if msg.type == 6:  # another ground station
                    return
                lk.sysid, lk.compid = msg.get_srcSystem(), msg.get_srcComponent()
                lk.armed = bool(msg.base_mode & 128)
                prev = lk.mode
                lk.mode = C.px4_mode_name(msg.custom_mode) if msg.autopilot == 12 else \
                    f"mode {msg.custom_mode}"
                lk.system_status = int(msg.system_status)
                if lk.want_offboard and prev == "offboard" and lk.mode != "offboard":
                    lk.want_offboard = False
                    lk.source = None
                    event = TransportEvent(
                        EventKind.HEARTBEAT_LOST, self._now(now), (lk.uid,),
                        f"{lk.uid} left offboard on its own (now {lk.mode}): it stopped "
                        "hearing the setpoint stream")
            elif ty == "LOCAL_POSITION_NED":
                lk.pos = C.ned_to_enu((msg.x, msg.y, msg.z))
                lk.vel = C.ned_to_enu((msg.vx, msg.vy, msg.vz))
                lk.heard_position = True
                state = self._unit_state(lk, now, self._stamp(lk, msg.time_boot_ms, now))
            elif ty == "GLOBAL_POSITION_INT":
                # NED down of the same instant is -z; the vehicle's own map of local to AMSL
                lk.amsl_offset = msg.alt * 1e-3 - float(lk.pos[2])
            elif ty == "ATTITUDE":
                lk.yaw = C.yaw_ned_to_enu(msg.yaw)
            elif ty == "EXTENDED_SYS_STATE":
                lk.landed_state = int(msg.landed_state)
            elif ty == "NAMED_VALUE_INT":
                name = _text(msg.name)
                if name == C.NV_BODY:
                    lk.body = int(msg.value)
                elif name == C.NV_FLAGS:
                    lk.flags = int(msg.value)
            elif ty == "NAMED_VALUE_FLOAT" and _text(msg.name) == C.NV_CM:
                lk.cm = float(msg.value)
            elif ty == "ESC_INFO":
                event = self._on_esc_info(lk, msg, now)
            elif ty == "SYS_STATUS":
                mv = int(msg.voltage_battery)  # UINT16_MAX: not known
                lk.battery_v = None if mv == 0xFFFF else mv / 1000.0
                prop = 1 << 30  # MAV_SYS_STATUS_SENSOR_PROPULSION
                if msg.onboard_control_sensors_present & prop and \
                        msg.onboard_control_sensors_enabled & prop:
                    lk.propulsion_ok = bool(msg.onboard_control_sensors_health & prop)
            elif ty == "COMMAND_ACK":
                lk.acks[int(msg.command)] = int(msg.result)
            elif ty == "PARAM_VALUE":
                lk.params[_text(msg.param_id)] = float(msg.param_value)
            elif ty == "TIMESYNC":
                if msg.tc1 != 0 and msg.ts1 == lk.ts_sent and lk.ts_sent:
                    rtt = (_time.monotonic_ns() - msg.ts1) * 1e-9
                    lk.rtt = rtt if lk.rtt == 0.0 else 0.8 * lk.rtt + 0.2 * rtt
            elif ty == "STATUSTEXT":
                text = self._join_chunks(lk, msg)
                if text is None:
                    return
                self.texts.append((lk.uid, int(msg.severity), text))
                sim = C.parse_sim_event(text)
                if sim is not None:
                    kind, units, detail = sim
                    event = TransportEvent(SITL_EVENT_KINDS.get(kind, EventKind.OTHER),
                                           self._now(now), units or (lk.uid,), detail,
                                           {"sitl_kind": kind})
                    if event.kind is EventKind.FAULT:
                        event = self._sim_fault(event)
                elif msg.severity <= 2:
                    event = TransportEvent(EventKind.OTHER, self._now(now), (lk.uid,), text)
            listeners = self._heard(lk, now, event, state)
        if state is not None:
            for fn in listeners:
                fn(state)

    def _heard(self, lk: _Link, now: float, event: TransportEvent | None,
               state: UnitState | None) -> list[StateListener]:
        """Book a message of ``lk`` (lock held); the listeners to call with ``state``."""
        lk.last_heard = now
        if lk.lost:
            lk.lost = False
            self._events.append(TransportEvent(EventKind.OTHER, self._now(now), (lk.uid,),
                                               f"{lk.uid} heard again"))
        if event is not None:
            self._events.append(event)
        return self._store_states([] if state is None else [state])

    def _on_esc_info(self, lk: _Link, msg: Any, now: float) -> TransportEvent | None:
        """An ESC_INFO's failed rotors through the unit's watch (lock held)."""
        lk.esc_reports += 1
        try:
            failed = C.rotors_of_esc_flags(int(msg.index), int(msg.count),
                                           list(msg.failure_flags), self.esc_numbering)
        except (TypeError, ValueError):
            return None
        if not failed:
            return None
        escs = sorted(self.esc_numbering[k] for k in failed)
        found = lk.esc.update(self._now(now), failed, detail=(
            f"ESC_INFO failure flags on ESC {', '.join(map(str, escs))}"))
        return found.event() if found is not None else None

    def _sim_fault(self, event: TransportEvent) -> TransportEvent | None:
        """The SITL's fault report through the unit's watch; None when the ESCs reported those
        rotors already (lock held)."""
        uid = event.units[0] if event.units else ""
        lk = self._links.get(uid)
        fault = C.parse_fault_text(event.detail, self.n_rotors)
        if lk is None or fault is None:
            return event  # not a rotor fault (a cut link): passed on as it is
        rotors = range(self.n_rotors) if fault == "unit" else fault
        found = lk.esc.update(event.t, rotors, detail=event.detail)
        if found is None:
            return None
        f = "unit" if found.fault == "unit" else [int(k) for k in found.fault]
        return TransportEvent(EventKind.FAULT, event.t, event.units, event.detail,
                              {**event.data, "fault": f, "signature": "simulator"})

    def _join_chunks(self, lk: _Link, msg: Any) -> str | None:
        """The whole text of a STATUSTEXT, or None while MAVLink 2 chunks are missing."""
        part = _text(msg.text, strip=False)  # chunks may start or end with a space
        cid = int(getattr(msg, "id", 0) or 0)
        if cid == 0:
            return part.strip()
        key = (lk.uid, cid)
        now = _time.monotonic()
        if now - self._texts_done.get(key, -1e9) < 30.0:
            return None  # a repeated copy of a text already delivered
        got = self._chunks.setdefault(key, {})
        seq = int(getattr(msg, "chunk_seq", 0))
        got[seq] = part
        if len(part) < 50:
            got[-1] = str(seq)  # the last chunk is the first one shorter than 50 bytes
        last = int(got[-1]) if -1 in got else None
        if last is None or any(k not in got for k in range(last + 1)):
            return None  # wait for the missing chunks (a repeated copy may bring them)
        self._chunks.pop(key, None)
        self._texts_done[key] = now
        if len(self._texts_done) > 4096:
            self._texts_done = {k: t for k, t in self._texts_done.items() if now - t < 30.0}
        return "".join(got[k] for k in range(last + 1)).strip()

    def _stamp(self, lk: _Link, boot_ms: int, now: float) -> float:
        """Transport time of a measurement stamped ``boot_ms`` on the vehicle's clock: the offset is
        the smallest ``arrival - boot`` (less half the round trip), drifting slowly, reset on a
        clock jump (a reboot)."""
        boot = boot_ms / 1000.0
        v = self._now(now) - boot
        if lk.boot_offset is None or v < lk.boot_offset or v - lk.boot_offset > 1.0:
            lk.boot_offset = v
        else:
            lk.boot_offset += 0.002 * (v - lk.boot_offset)
        return min(boot + lk.boot_offset - lk.rtt / 2.0, self._now(now))

    def _unit_state(self, lk: _Link, now: float, t: float) -> UnitState:
        if lk.landed_state is not None:
            flying = lk.landed_state in (2, 3, 4)  # IN_AIR, TAKEOFF, LANDING
        else:
            flying = lk.system_status == 4  # MAV_STATE_ACTIVE
        faulty = bool(lk.flags & 16) if lk.flags is not None else lk.system_status in (5, 6)
        faulty = faulty or bool(lk.esc is not None and lk.esc.failed) or \
            lk.propulsion_ok is False
        return UnitState(
            unit=lk.uid, t=t, position=lk.pos.copy(),
            velocity=lk.vel.copy(), yaw=lk.yaw, flying=flying, body=lk.body, faulty=faulty,
            cm=lk.cm, mode=lk.mode, battery_v=lk.battery_v)

    def _now(self, mono: float) -> float:
        return mono - self._origin

    # ------------------------------------------------------------------ the one clock
    def _stream_loop(self) -> None:
        next_hb = next_ts = _time.monotonic()
        tick = _time.monotonic()
        while not self._closing.is_set():
            now = _time.monotonic()
            t = self._now(now)
            for lk in self._links.values():
                src = lk.source
                if src is not None and not lk.lost and lk.conn is not None:
                    self._send_setpoint(lk, src.sample(t + lk.rtt / 2.0))
            self.stream_ticks += 1
            if now >= next_hb:
                next_hb = now + self._hb_period
                for lk in self._links.values():
                    self._send(lk, "heartbeat_send", 6, 8, 0, 0, 4)  # GCS, invalid, ACTIVE
            if self._timesync and now >= next_ts:
                next_ts = now + 1.0
                for lk in self._links.values():
                    lk.ts_sent = _time.monotonic_ns()
                    self._send(lk, "timesync_send", 0, lk.ts_sent)
            self._watchdog(now)
            tick += self._sp_period
            delay = tick - _time.monotonic()
            if delay < -self._sp_period:
                tick = _time.monotonic()  # fell behind: do not burst to catch up
            elif delay > 0:
                self._closing.wait(delay)

    def _pending_input(self, lk: _Link) -> bool:
        conn = lk.conn
        fd = getattr(conn, "fd", None) if conn is not None else None
        if fd is None:
            return False
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def _watchdog(self, now: float) -> None:
        if now - self._rx_alive > min(0.1, self.link_timeout_s / 2):
            return  # the receive thread is behind (this process was not scheduled): wait
        with self._cond:
            if self._status is not LinkStatus.UP:
                return
            fresh = []
            for lk in self._links.values():
                if lk.last_heard is None or lk.lost:
                    continue
                silence = now - lk.last_heard
                if silence > self.link_timeout_s and not self._pending_input(lk):
                    lk.lost = True
                    fresh.append((lk, silence))
            if not fresh:
                return
            if all(lk.lost for lk in self._links.values()):
                self._status = LinkStatus.LOST
                worst = max(s for _, s in fresh)
                self._events.append(TransportEvent(
                    EventKind.LINK_LOST, self._now(now), tuple(self._ids),
                    f"no MAVLink message from any unit for {worst:.2f} s of wall clock",
                    {"silence_s": round(worst, 3)}))
            else:
                for lk, s in fresh:
                    self._events.append(TransportEvent(
                        EventKind.HEARTBEAT_LOST, self._now(now), (lk.uid,),
                        f"no MAVLink message from {lk.uid} ({lk.uri}) for {s:.2f} s: link "
                        "lost; the vehicle fails safe on its own (offboard loss)",
                        {"silence_s": round(s, 3)}))
            self._cond.notify_all()

    # ------------------------------------------------------------------ sending
    def _send(self, lk: _Link, method: str, *args: Any) -> None:
        conn = lk.conn
        if conn is None:
            return
        with lk.lock:
            try:
                getattr(conn.mav, method)(*args)
            except Exception:  # noqa: BLE001 - a write error shows as silence
                pass

    def _send_setpoint(self, lk: _Link, sp: Setpoint) -> None:
        p, v, a = C.enu_to_ned(sp.pos), C.enu_to_ned(sp.vel), C.enu_to_ned(sp.acc)
        ms = int(self._now(_time.monotonic()) * 1000.0) & 0xFFFFFFFF
        self._send(lk, "set_position_target_local_ned_send", ms, lk.sysid or 1, lk.compid,
                   1, 2048,  # MAV_FRAME_LOCAL_NED; ignore yaw rate only
                   p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2],
                   C.yaw_enu_to_ned(sp.yaw), 0.0)
        lk.setpoints_sent += 1

    def _check_units(self, units: Sequence[str]) -> list[_Link]:
        if self._status is LinkStatus.DISCONNECTED:
            raise LinkLostError("the MAVLink transport is not connected")
        if self._status is LinkStatus.LOST:
            raise LinkLostError("the MAVLink link is lost (no unit heard)")
        return [self._links[u] for u in self._known(units)]

    def _await(self, links: Sequence[_Link], send: Callable[[_Link, int], None],
               answered: Callable[[_Link], int | None], what: str,
               retry_results: tuple[int, ...] = (1,)) -> None:
        """Send to every link, wait for the answers, retry the silent ones; raise
        CommandRejectedError on refusal, LinkLostError on silence."""
        pending = {lk.uid: lk for lk in links if not lk.lost}
        refused: dict[str, int] = {}
        for attempt in range(self.retries):
            if not pending:
                break
            for lk in pending.values():
                send(lk, attempt)
            rtt = max((lk.rtt for lk in pending.values()), default=0.0)
            deadline = _time.monotonic() + self.ack_timeout_s + 2.0 * rtt
            with self._cond:
                while True:
                    for uid, lk in list(pending.items()):
                        res = answered(lk)
                        if res is None:
                            continue
                        if res in (0, 5):  # ACCEPTED, IN_PROGRESS
                            del pending[uid]
                        elif res not in retry_results or attempt == self.retries - 1:
                            refused[uid] = res
                            del pending[uid]
                    left = deadline - _time.monotonic()
                    if not pending or left <= 0 or self._closing.is_set():
                        break
                    self._cond.wait(min(left, 0.02))
        if refused:
            names = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                     4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
            raise CommandRejectedError(
                f"{what} refused by " + ", ".join(f"{u} (MAV_RESULT_{names.get(r, r)})"
                                                  for u, r in refused.items()))
        if pending:
            who = ", ".join(f"{u} ({lk.uri})" for u, lk in pending.items())
            raise LinkLostError(f"{what}: no answer from {who} after {self.retries} tries")

    def _command(self, links: Sequence[_Link], cmd: int, params: Callable[[_Link], Sequence[float]],
                 what: str, retry_results: tuple[int, ...] = (1,)) -> None:
        def send(lk: _Link, attempt: int) -> None:
            with self._lock:
                lk.acks.pop(cmd, None)
            p = [float(x) for x in params(lk)] + [0.0] * 7
            self._send(lk, "command_long_send", lk.sysid or 1, lk.compid, cmd, attempt,
                       *p[:7])

        def answered(lk: _Link) -> int | None:
            return lk.acks.get(cmd)

        self._await(links, send, answered, what, retry_results)

    def _set_param(self, links: Sequence[_Link], name: str, values: Mapping[str, float]) -> None:
        todo = [lk for lk in links if not (
            name in lk.params and abs(lk.params[name] - values[lk.uid]) <= 1e-6 * max(
                1.0, abs(values[lk.uid])))]
        if not todo:
            return

        def send(lk: _Link, attempt: int) -> None:
            with self._lock:
                lk.params.pop(name, None)
            self._send(lk, "param_set_send", lk.sysid or 1, lk.compid, name.encode(),
                       float(values[lk.uid]), 9)  # MAV_PARAM_TYPE_REAL32

        def answered(lk: _Link) -> int | None:
            v = lk.params.get(name)
            if v is None:
                return None
            return 0 if abs(v - np.float32(values[lk.uid])) <= 1e-5 * max(
                1.0, abs(values[lk.uid])) else 2

        self._await(todo, send, answered, f"setting {name}")

    def _refuse_lost(self, links: Sequence[_Link], what: str) -> None:
        lost = [lk for lk in links if lk.lost]
        if lost:
            who = ", ".join(f"{lk.uid} ({lk.uri})" for lk in lost)
            raise LinkLostError(f"{what} refused: no link to {who}; nothing was sent")

    def _current(self, lk: _Link) -> Setpoint:
        src = lk.source
        if src is not None:
            return src.sample(self.time())
        return Setpoint(lk.pos.copy(), np.zeros(3), np.zeros(3), lk.yaw)

    def _fly(self, links: Sequence[_Link], sources: Mapping[str, TrajectorySource]) -> None:
        """Give each link its source; switch those not in offboard yet to offboard."""
        with self._lock:
            for lk in links:
                lk.source = sources[lk.uid]
        todo = [lk for lk in links if not lk.lost and not lk.want_offboard]
        for lk in todo:  # one setpoint before the mode switch, as PX4 requires
            self._send_setpoint(lk, lk.source.sample(self.time()))
        if todo:
            main, sub = C.PX4_MODES["offboard"]
            self._command(todo, 176, lambda lk: (1, main, sub), "switching to offboard",
                          retry_results=(1,))
            with self._lock:
                for lk in todo:
                    lk.want_offboard = True

    # ------------------------------------------------------------------ commands
    def arm(self, units: Sequence[str], armed: bool = True) -> None:
        """Arm (or disarm) ``units``; blocks until acknowledged. On a refusal or silence the units
        armed by this call are disarmed again and the error names the culprit."""
        links = self._check_units(units)
        if armed:
            self._refuse_lost(links, "arming")
        try:
            self._command(links, 400, lambda lk: (1.0 if armed else 0.0,),
                          "arming" if armed else "disarming")
        except (CommandRejectedError, LinkLostError):
            if armed:
                try:
                    self._command(links, 400, lambda lk: (0.0,), "disarming")
                except (CommandRejectedError, LinkLostError):
                    pass
            raise

    def takeoff(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """Take off to ``height_m`` (m, world z) in about ``duration_s`` s (NAV_TAKEOFF,
        MPC_TKO_SPEED to match); blocks until acknowledged."""
        links = self._check_units(units)
        self._refuse_lost(links, "take-off")
        self._vertical(links, height_m, duration_s, "MPC_TKO_SPEED", 22, "take-off")

    def land(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """Land to ``height_m`` (m) in about ``duration_s`` s (NAV_LAND, MPC_LAND_SPEED to match);
        lost units are skipped (they land on their own)."""
        links = [lk for lk in self._check_units(units) if not lk.lost]
        self._vertical(links, height_m, duration_s, "MPC_LAND_SPEED", 21, "landing")

    def _vertical(self, links: Sequence[_Link], height_m: float, duration_s: float,
                  speed_param: str, cmd: int, what: str) -> None:
        """Take-off or landing ``cmd`` to ``height_m`` (m, world z) in about ``duration_s`` s:
        ``speed_param`` set to match, streams stopped, param7 the AMSL altitude (NaN, with
        MIS_TAKEOFF_ALT for a take-off, when no GLOBAL_POSITION_INT came yet)."""
        dur = max(float(duration_s), 1e-3)
        speeds = {lk.uid: max(abs(float(height_m) - float(lk.pos[2])) / dur, 0.05)
                  for lk in links}
        self._set_param(links, speed_param, speeds)
        blind = [lk for lk in links if lk.amsl_offset is None]
        if cmd == 22 and blind:
            self._set_param(blind, "MIS_TAKEOFF_ALT",
                            {lk.uid: float(height_m) - float(lk.pos[2]) for lk in blind})
        with self._lock:
            for lk in links:
                lk.source, lk.want_offboard = None, False

        def params(lk: _Link) -> tuple[float, ...]:
            alt = math.nan if lk.amsl_offset is None else float(height_m) + lk.amsl_offset
            return (0, 0, 0, math.nan, math.nan, math.nan, alt)

        self._command(links, cmd, params, what)

    def go_to(self, units: Sequence[str], goal: Sequence[float], yaw: float, duration_s: float,
              *, relative: bool = False) -> None:
        """Stream a smooth path to ``goal`` (m; an offset if ``relative``) and ``yaw`` (rad) in
        ``duration_s`` s, in offboard."""
        links = [lk for lk in self._check_units(units) if not lk.lost]
        t0 = self.time()
        g = np.asarray(goal, dtype=float).reshape(3)
        srcs = {}
        for lk in links:
            cur = self._current(lk)
            target = cur.pos + g if relative else g
            srcs[lk.uid] = goto_source(cur.pos, cur.yaw, target, float(yaw), duration_s, t0)
        self._fly(links, srcs)

    def upload_trajectory(self, unit: str, trajectory_id: int, pieces: Sequence[Any],
                          byte_offset: int = 0) -> None:
        """Keep ``pieces`` in this process as trajectory ``trajectory_id`` of ``unit`` (streamed
        when started)."""
        (lk,) = self._check_units([unit])
        self._check_fit(unit, len(pieces), byte_offset)
        try:
            poly = PiecewisePolynomial(tuple(
                Piece(float(p.duration), np.asarray(p.coeffs, dtype=float).reshape(4, 8))
                for p in pieces))
        except ValueError:
            raise CommandRejectedError(f"trajectory {trajectory_id} for {unit} is not finite") \
                from None
        with self._lock:
            self._memory.setdefault(unit, {})[int(trajectory_id)] = poly

    def start_trajectory(self, units: Sequence[str], trajectory_id: int, *,
                         start_time: float | None = None, time_scale: float = 1.0,
                         relative: bool = False, reverse: bool = False) -> None:
        """Stream trajectory ``trajectory_id`` from transport time ``start_time`` (s; None: now) in
        offboard, holding its first point before."""
        links = [lk for lk in self._check_units(units) if not lk.lost]
        t0 = self.time() if start_time is None else float(start_time)
        srcs = {}
        for lk in links:
            entry = self._memory.get(lk.uid, {}).get(int(trajectory_id))
            if entry is None:
                raise CommandRejectedError(
                    f"trajectory {trajectory_id} was never uploaded to {lk.uid}")
            src = TrajectorySource(entry, t0, time_scale, reverse=reverse)
            if relative:
                first = src.sample(t0 - 1.0).pos
                src.offset = self._current(lk).pos - first
            srcs[lk.uid] = src
        self._fly(links, srcs)

    def dock(self, units: Sequence[str]) -> None:
        """Ask the first unit to dock with the others (simulator extension; a real vehicle's refusal
        is a ``rejected`` event)."""
        self._contact(self._check_units(self._contact_units(units, dock=True)), C.DOCK, "dock")

    def undock(self, units: Sequence[str]) -> None:
        """Release ``units`` from their body (simulator extension, as :meth:`dock`)."""
        self._contact(self._check_units(self._contact_units(units, dock=False)), C.UNDOCK,
                      "undock")

    def _contact(self, links: Sequence[_Link], action: int, what: str) -> None:
        head = links[0]
        mask = C.unit_mask_params([lk.index for lk in links[1:]])
        try:
            self._command([head], C.CMD_SIM_DOCK, lambda lk: (action, *mask),
                          f"{what} of {', '.join(lk.uid for lk in links)}")
        except CommandRejectedError as exc:
            self._emit(EventKind.REJECTED, [lk.uid for lk in links], str(exc))

    def inject_fault(self, unit: str, *, rotors: Sequence[int] | None = None,
                     at_time: float | None = None) -> None:
        """Simulation only: fail ``unit`` (``rotors=None``) or model ``rotors`` at transport time
        ``at_time`` (s; None: now) with the simulator's
        :data:`~transformars.vehicle_links.mavlink.CMD_SIM_FAULT` (param1 the rotor mask, param2 the
        time on the vehicle's clock), acknowledged (bounded); telemetry reports the fault later.

        Raises
        ------
        CommandRejectedError
            For an unknown unit or rotor, or a refusal (a real vehicle: MAV_RESULT_UNSUPPORTED).
        LinkLostError
            When the unit's link is lost or it does not answer.
        """
        (lk,) = self._check_units([unit])
        self._refuse_lost([lk], f"fault injection on {unit}")
        if rotors is None:
            mask = 0
        else:
            try:
                mask = C.rotor_mask(rotors, self.n_rotors)
            except (TypeError, ValueError) as exc:
                raise CommandRejectedError(f"fault injection on {unit}: {exc}") from None
            if mask == 0:
                raise CommandRejectedError(f"fault injection on {unit}: no rotor given "
                                           "(rotors=None fails the whole unit)")
        with self._lock:
            at_vehicle = math.nan if at_time is None else self._vehicle_time(lk, at_time)
        what = "whole unit" if mask == 0 else f"rotors {list(C.rotors_of_mask(mask))}"
        self._command([lk], C.CMD_SIM_FAULT, lambda _lk: (float(mask), at_vehicle),
                      f"fault injection ({what}) on {unit}")

    def _vehicle_time(self, lk: _Link, t: float) -> float:
        """Transport time ``t`` (s) on the vehicle's clock, the inverse of :meth:`_stamp` (lock
        held)."""
        if lk.boot_offset is None:
            return math.nan  # nothing stamped yet: no mapping, fail now
        return max(float(t) - lk.boot_offset + lk.rtt / 2.0, 0.0)

    def stop(self, units: Sequence[str]) -> None:
        """Hold in offboard (lost units skipped): each unit brakes from its current setpoint (or
        measured state) to rest along :func:`brake_source`, then holds."""
        links = [lk for lk in self._check_units(units) if not lk.lost]
        now = self.time()
        srcs = {}
        for lk in links:
            t = now + lk.rtt / 2.0
            src = lk.source
            sp = (src.sample(t) if src is not None
                  else Setpoint(lk.pos.copy(), lk.vel.copy(), np.zeros(3), lk.yaw))
            srcs[lk.uid] = brake_source(sp, t, self.brake_acceleration, self.brake_jerk)
        self._fly(links, srcs)

    def emergency_stop(self, units: Sequence[str] | None = None) -> None:
        """Forced disarm (param2 21196) of ``units`` (None: all), sent three times, not awaited."""
        links = (list(self._links.values()) if units is None
                 else [self._links[u] for u in self._known(units)])
        with self._lock:
            for lk in links:
                lk.source, lk.want_offboard = None, False
        for _ in range(3):
            for lk in links:
                self._send(lk, "command_long_send", lk.sysid or 1, lk.compid, 400, 0,
                           0.0, 21196.0, 0, 0, 0, 0, 0)

    # ------------------------------------------------------------------ state, link, time
    def lost_units(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(u for u, lk in self._links.items() if lk.lost)

    def silence_s(self) -> float:
        with self._lock:
            heard = [lk.last_heard for lk in self._links.values() if lk.last_heard is not None]
            return _time.monotonic() - max(heard) if heard else _time.monotonic() - self._origin

    def round_trip_s(self) -> dict[str, float]:
        """The TIMESYNC round trip of each unit, s (0 until measured)."""
        return {u: lk.rtt for u, lk in self._links.items()}

    def setpoints_sent(self) -> dict[str, int]:
        """SET_POSITION_TARGET_LOCAL_NED messages sent per unit so far."""
        return {u: lk.setpoints_sent for u, lk in self._links.items()}

    def time(self) -> float:
        """Wall s since :meth:`connect`."""
        return _time.monotonic() - self._origin

    def wait_until(self, t: float) -> None:
        self._sleep_until(t, lambda: 1.0,
                          lambda: f"MAVLink link lost (silent for {self.silence_s():.2f} s)")


def _text(raw: Any, strip: bool = True) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    out = str(raw).split("\x00", 1)[0]
    return out.strip() if strip else out


def create_transport(swarm: Any, **options: Any) -> MavlinkTransport:
    """Registry entry: a MAVLink transport for ``swarm``.

    Options: ``uris`` (unit -> URI, over the swarm file), ``base_port`` and ``host`` (for units
    without one: ``udpout:127.0.0.1:14560 + k``), ``signing_key_file`` (default the swarm file's
    ``mavlink.signing_key_file``) and :class:`MavlinkTransport`'s keywords (``n_rotors`` and
    ``known_faults`` default to the swarm's); ``connect``, ``config_file``, ``lockstep`` and
    ``swarm_key`` are ignored. A URI that is not a MAVLink address raises SwarmFileError."""
    from transformars.errors import SwarmFileError

    for k in ("connect", "config_file", "lockstep", "swarm_key"):
        options.pop(k, None)
    overrides = dict(options.pop("uris", None) or {})
    base = int(options.pop("base_port", C.DEFAULT_BASE_PORT))
    host = str(options.pop("host", "127.0.0.1"))
    uris = []
    for k, u in enumerate(swarm.units):
        uri = overrides.get(u.id) or u.uri or default_uri(k, base, host)
        try:
            uris.append(check_uri(uri))
        except ValueError as exc:
            raise SwarmFileError(getattr(swarm, "path", "<swarm>"), None, f"units[{k}].uri",
                                 f"unit {u.id}: {exc}") from None
    options.setdefault("n_rotors", int(swarm.unit_type.n_rotors))
    known: dict[str, object] = {}
    for u in swarm.units:  # declared faults: the rotors with no thrust left
        dead = tuple(k for k, e in enumerate(u.efficiency) if e <= 0.0)
        if u.fault == "unit" or len(dead) >= swarm.unit_type.n_rotors:
            known[u.id] = "unit"
        elif dead or u.fault != "none":
            known[u.id] = tuple(sorted(set(dead) | set(() if u.fault == "none" else u.fault)))
    options.setdefault("known_faults", known)
    key_file = options.pop("signing_key_file", None) or getattr(
        getattr(swarm, "mavlink", None), "signing_key_file", None)
    if key_file and options.get("signing_key") is None:
        from transformars.vehicle_links.signing import read_signing_key

        options["signing_key"] = read_signing_key(key_file)
    return MavlinkTransport(swarm.ids, uris, **options)
