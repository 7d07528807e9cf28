"""The TransforMARS SITL wire protocol: Zenoh key expressions and a compact binary encoding.

Imported by both sides (``sim_backend`` serves, ``flight`` flies); pure Python and
:mod:`struct`, no Zenoh import, so importing it is cheap. The byte layouts are documented in
``docs/protocol.md``; this module is their single implementation.

Every message is ``HEADER + payload``. The header is 8 bytes, little-endian::

    magic  2s  b"TM"
    version u8 PROTOCOL_VERSION
    type   u8  one of :class:`MsgType`
    seq    u32 sender's sequence number (free use; echoed in :class:`Ack`)

Decoding is strict: a wrong magic, another version, an unknown type, a short or over-long
payload, a non-finite number where one is required, or a bad string raises
:class:`ProtocolError` (never another exception), so a receiver can count and drop it.

Units: metres, seconds, radians, SI; world frame ENU (z up). Times named ``*_time`` or ``t``
are SITL (simulation) seconds unless they are ``wall_time`` (seconds since the Unix epoch on the
sender's clock).
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum, IntFlag

__all__ = [
    "PROTOCOL_VERSION",
    "MAGIC",
    "HEADER",
    "KEY_ROOT",
    "MAX_PIECES",
    "PIECE_FLOATS",
    "MAX_TRAJECTORIES",
    "DOCK_WINDOW",
    "WHOLE_UNIT_MASK",
    "ProtocolError",
    "MsgType",
    "Mode",
    "StateFlags",
    "EventKind",
    "AckStatus",
    "FaultKind",
    # key expressions
    "validate_name",
    "unit_cmd_key",
    "unit_traj_key",
    "unit_state_key",
    "unit_link_key",
    "unit_ack_key",
    "all_cmd_key",
    "states_key",
    "clock_key",
    "events_key",
    "flight_heartbeat_key",
    "sim_heartbeat_key",
    "sim_control_key",
    "sim_tick_key",
    "unit_id_from_key",
    # messages
    "Arm",
    "Takeoff",
    "Land",
    "GoTo",
    "UploadTrajectory",
    "StartTrajectory",
    "Setpoint",
    "Dock",
    "Undock",
    "Stop",
    "EmergencyStop",
    "DeclareFault",
    "FlightHeartbeat",
    "Tick",
    "InjectFault",
    "SilenceUnit",
    "Shutdown",
    "State",
    "StateBatch",
    "Clock",
    "Event",
    "SimHeartbeat",
    "UnitLink",
    "Ack",
    "Command",
    "Message",
    "COMMAND_TYPES",
    "encode",
    "decode",
    "decode_header",
    "decode_command",
    "decode_control",
]

PROTOCOL_VERSION = 6
"""Version byte of every message; a receiver rejects any other value (2: Dock and Undock
carry ``at_time``; 3: Event carries ``rotor_mask``; 4: State carries ``roll``, ``pitch`` and
``rotor_cmd``; 5: the DeclareFault command; 6: StateBatch carries ``last_event``, Clock
``last_batch`` and ``last_event``, Tick ``control``, so that lock-step ordering across keys holds by
construction)."""

WHOLE_UNIT_MASK = 0xFFFF
"""``Event.rotor_mask`` of a whole-unit FAULT event."""

MAGIC = b"TM"
HEADER = struct.Struct("<2sBBI")
"""magic, version, type, seq (8 bytes)."""

KEY_ROOT = "transformars"
"""First chunk of every key expression."""

MAX_PIECES = 31
"""Pieces of one trajectory (and of one upload): 4096 bytes / 132 bytes, as on a Crazyflie."""

PIECE_FLOATS = 33
"""float32 values of one Poly4D piece: x[0..7], y[0..7], z[0..7], yaw[0..7], duration."""

MAX_TRAJECTORIES = 8
"""Trajectory ids a unit stores (ids 0 .. MAX_TRAJECTORIES - 1)."""

DOCK_WINDOW = 0.5
"""How long a scheduled dock keeps trying for its units to be in place, SITL s."""


class ProtocolError(ValueError):
    """Bytes that are not a valid message of this protocol version (or a bad name).

    Attributes
    ----------
    reason : str
        Short machine-friendly reason (``magic``, ``version``, ``type``, ``length``,
        ``value``, ``string``, ``name``).
    """

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


class MsgType(IntEnum):
    """Message type byte."""

    # flight -> SITL, per unit (unit cmd key) or to all (all cmd key)
    ARM = 0x01
    TAKEOFF = 0x02
    LAND = 0x03
    GO_TO = 0x04
    UPLOAD_TRAJECTORY = 0x05  # on the unit traj key
    START_TRAJECTORY = 0x06
    SETPOINT = 0x07
    DOCK = 0x08
    UNDOCK = 0x09
    STOP = 0x0A
    EMERGENCY_STOP = 0x0B
    DECLARE_FAULT = 0x0C
    # flight -> SITL, swarm-wide
    FLIGHT_HEARTBEAT = 0x20
    TICK = 0x21
    # anyone -> SITL: simulation control
    INJECT_FAULT = 0x30
    SILENCE_UNIT = 0x31
    SHUTDOWN = 0x32
    # SITL -> flight
    STATE = 0x40
    STATE_BATCH = 0x41
    CLOCK = 0x42
    EVENT = 0x43
    SIM_HEARTBEAT = 0x44
    UNIT_LINK = 0x45
    ACK = 0x46


class Mode(IntEnum):
    """What a unit's setpoint source is doing (State.mode)."""

    IDLE = 0  # on the ground, motors off
    TAKEOFF = 1
    HOVER = 2  # holding the last goal
    GO_TO = 3
    TRAJECTORY = 4
    STREAM = 5  # streamed setpoints
    LANDING = 6
    LANDED = 7  # on the ground after a landing
    FALLING = 8  # no lift: the body is not airworthy, motors stopped or CM <= 0
    CRASHED = 9  # hit the ground without landing; stays there


class StateFlags(IntFlag):
    """Bits of State.flags."""

    NONE = 0
    ARMED = 1
    AIRBORNE = 2  # z above the ground contact height
    CRASHED = 4
    CM_NONPOSITIVE = 8  # the unit's body has CM <= 0 (not airworthy)
    FAULTY = 16  # the unit has a rotor or whole-unit fault
    LINK_LOST = 32  # the unit no longer hears the flight side's heartbeat
    FAILSAFE = 64  # holding or landing because of link loss
    GEOFENCE = 128  # outside the geofence
    EMERGENCY_STOPPED = 256
    SILENCED = 512  # unit's link cut by fault injection (no state seen normally)
    DOCKED = 1024  # in a body of two or more units
    ROTOR_COMMANDS = 2048  # State.rotor_cmd carries the allocated rotor commands (rigid)


class EventKind(IntEnum):
    """Event.kind."""

    COLLISION = 1
    CRASH = 2
    DOCK = 3
    UNDOCK = 4
    GEOFENCE = 5
    LINK_LOSS = 6  # a unit lost the flight side's heartbeat (it holds, then lands)
    FAULT = 7
    MALFORMED = 8  # a message on the key space was rejected by the decoder
    LINK_RESTORED = 9
    REJECTED = 10  # a well-formed command that cannot be carried out (text says why)
    FAILSAFE_LAND = 11  # a unit began landing by itself after link loss
    LANDED = 12
    WATCHDOG = 13  # the commander watchdog acted: streamed setpoints stopped coming


class AckStatus(IntEnum):
    """Ack.status."""

    OK = 0
    REJECTED = 1


class FaultKind(IntEnum):
    """InjectFault.kind."""

    ROTORS = 0  # the rotors in rotor_mask fail
    UNIT = 1  # the whole unit fails (every rotor)


# --------------------------------------------------------------------------- key expressions

_FORBIDDEN = set("/*$?#@ ")


def validate_name(name: str, what: str = "name") -> str:
    """Check that ``name`` can be one key-expression chunk; return it.

    Raises
    ------
    ProtocolError
        (reason ``name``) when it is empty, longer than 255 bytes, or holds ``/ * $ ? # @``
        or a space.
    """
    if not isinstance(name, str) or not name:
        raise ProtocolError("name", f"{what} must be a non-empty string, got {name!r}")
    if len(name.encode("utf-8")) > 255:
        raise ProtocolError("name", f"{what} {name[:40]!r}... is longer than 255 bytes")
    bad = _FORBIDDEN.intersection(name)
    if bad:
        raise ProtocolError(
            "name", f"{what} {name!r} holds {''.join(sorted(bad))!r}, not allowed in a key"
        )
    return name


def _k(swarm: str, *rest: str) -> str:
    return "/".join((KEY_ROOT, validate_name(swarm, "swarm name"), *rest))


def unit_cmd_key(swarm: str, unit: str) -> str:
    """Commands to one unit (flight -> SITL): ``transformars/{swarm}/unit/{unit}/cmd``.

    ``unit`` may be ``*`` to subscribe to every unit.
    """
    return _k(swarm, "unit", unit if unit == "*" else validate_name(unit, "unit id"), "cmd")


def unit_traj_key(swarm: str, unit: str) -> str:
    """Trajectory upload to one unit: ``transformars/{swarm}/unit/{unit}/traj``."""
    return _k(swarm, "unit", unit if unit == "*" else validate_name(unit, "unit id"), "traj")


def unit_state_key(swarm: str, unit: str) -> str:
    """State of one unit (SITL -> flight): ``transformars/{swarm}/unit/{unit}/state``."""
    return _k(swarm, "unit", unit if unit == "*" else validate_name(unit, "unit id"), "state")


def unit_link_key(swarm: str, unit: str) -> str:
    """Per-unit heartbeat/link status (SITL -> flight): ``.../unit/{unit}/link``."""
    return _k(swarm, "unit", unit if unit == "*" else validate_name(unit, "unit id"), "link")


def unit_ack_key(swarm: str, unit: str) -> str:
    """Acknowledgements of one unit's commands (SITL -> flight): ``.../unit/{unit}/ack``."""
    return _k(swarm, "unit", unit if unit == "*" else validate_name(unit, "unit id"), "ack")


def all_cmd_key(swarm: str) -> str:
    """Broadcast commands, applied to every unit: ``transformars/{swarm}/all/cmd``."""
    return _k(swarm, "all", "cmd")


def states_key(swarm: str) -> str:
    """All units' states in one message (StateBatch): ``transformars/{swarm}/states``."""
    return _k(swarm, "states")


def clock_key(swarm: str) -> str:
    """The SITL clock (Clock): ``transformars/{swarm}/clock``."""
    return _k(swarm, "clock")


def events_key(swarm: str) -> str:
    """Events (Event): ``transformars/{swarm}/events``."""
    return _k(swarm, "events")


def flight_heartbeat_key(swarm: str) -> str:
    """The flight side's heartbeat (FlightHeartbeat): ``transformars/{swarm}/flight/heartbeat``."""
    return _k(swarm, "flight", "heartbeat")


def sim_heartbeat_key(swarm: str) -> str:
    """The SITL's heartbeat and status (SimHeartbeat): ``transformars/{swarm}/sim/heartbeat``."""
    return _k(swarm, "sim", "heartbeat")


def sim_control_key(swarm: str) -> str:
    """Simulation control (InjectFault, SilenceUnit, Shutdown): ``.../sim/control``."""
    return _k(swarm, "sim", "control")


def sim_tick_key(swarm: str) -> str:
    """Lock-step ticks (Tick, flight -> SITL): ``transformars/{swarm}/sim/tick``."""
    return _k(swarm, "sim", "tick")


def unit_id_from_key(key: str) -> str | None:
    """The unit id of a ``transformars/{swarm}/unit/{unit}/...`` key, else None."""
    parts = str(key).split("/")
    if len(parts) >= 5 and parts[0] == KEY_ROOT and parts[2] == "unit":
        return parts[3]
    return None


# --------------------------------------------------------------------------- primitives


_VALID_NAMES: dict[bytes, str] = {}
"""Length-prefixed unit ids already decoded and validated by :meth:`_Reader.name`."""


class _Reader:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes, pos: int) -> None:
        self.buf = buf
        self.pos = pos

    def take(self, st: struct.Struct) -> tuple:
        end = self.pos + st.size
        if end > len(self.buf):
            raise ProtocolError(
                "length", f"message truncated: needs {end} bytes, has {len(self.buf)}"
            )
        vals = st.unpack_from(self.buf, self.pos)
        self.pos = end
        return vals

    def string(self, wide: bool = False) -> str:
        (n,) = self.take(_U16 if wide else _U8)
        end = self.pos + n
        if end > len(self.buf):
            raise ProtocolError("length", f"string of {n} bytes runs past the message end")
        raw = self.buf[self.pos : end]
        self.pos = end
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError("string", f"string is not UTF-8: {exc}") from None

    def name(self) -> str:
        # a receiver decodes the same few unit ids in every state batch: those already found
        # valid are looked up by their bytes (the length byte included) instead of decoded and
        # checked again
        end = self.pos + 1 + (self.buf[self.pos] if self.pos < len(self.buf) else 0)
        raw = self.buf[self.pos:end]
        s = _VALID_NAMES.get(raw)
        if s is not None:
            self.pos = end
            return s
        s = self.string()
        validate_name(s, "unit id")
        if len(_VALID_NAMES) >= 4096:
            _VALID_NAMES.clear()
        _VALID_NAMES[raw] = s
        return s

    def names(self) -> tuple[str, ...]:
        (n,) = self.take(_U8)
        return tuple(self.name() for _ in range(n))

    def done(self) -> None:
        if self.pos != len(self.buf):
            raise ProtocolError(
                "length", f"{len(self.buf) - self.pos} unexpected trailing bytes"
            )


_U8 = struct.Struct("<B")
_U16 = struct.Struct("<H")


def _str(s: str, wide: bool = False) -> bytes:
    raw = s.encode("utf-8")
    limit = 65535 if wide else 255
    if len(raw) > limit:
        raw = raw[:limit]
        # never cut inside a UTF-8 sequence
        raw = raw.decode("utf-8", errors="ignore").encode("utf-8")
    return (_U16 if wide else _U8).pack(len(raw)) + raw


def _names(names: Sequence[str]) -> bytes:
    if len(names) > 255:
        raise ProtocolError("value", f"at most 255 unit ids in one message, got {len(names)}")
    return _U8.pack(len(names)) + b"".join(_str(validate_name(n, "unit id")) for n in names)


def _finite(name: str, *vals: float) -> None:
    for v in vals:
        if not math.isfinite(v):
            raise ProtocolError("value", f"{name} must be finite, got {v}")


# --------------------------------------------------------------------------- messages
# Each message class has TYPE, _pack(self) -> bytes (payload) and _unpack(reader) -> instance.


@dataclass(frozen=True)
class Arm:
    """Arm (``armed=True``) or disarm a unit. Commands other than Arm need an armed unit.

    Payload: ``armed u8``.
    """

    armed: bool = True
    TYPE = MsgType.ARM
    _S = struct.Struct("<B")

    def _pack(self) -> bytes:
        return self._S.pack(1 if self.armed else 0)

    @classmethod
    def _unpack(cls, r: _Reader) -> Arm:
        (a,) = r.take(cls._S)
        if a > 1:
            raise ProtocolError("value", f"arm flag must be 0 or 1, got {a}")
        return cls(bool(a))


@dataclass(frozen=True)
class Takeoff:
    """Take off vertically to ``height`` m above the ground in ``duration`` s.

    Payload: ``height f32, duration f32`` (duration > 0).
    """

    height: float
    duration: float
    TYPE = MsgType.TAKEOFF
    _S = struct.Struct("<ff")

    def _pack(self) -> bytes:
        return self._S.pack(self.height, self.duration)

    @classmethod
    def _unpack(cls, r: _Reader) -> Takeoff:
        h, d = r.take(cls._S)
        _finite("takeoff", h, d)
        if d <= 0:
            raise ProtocolError("value", f"takeoff duration must be > 0 s, got {d}")
        return cls(h, d)


@dataclass(frozen=True)
class Land:
    """Land vertically to ``height`` m (normally 0) in ``duration`` s, then motors off.

    Payload: ``height f32, duration f32``.
    """

    duration: float
    height: float = 0.0
    TYPE = MsgType.LAND
    _S = struct.Struct("<ff")

    def _pack(self) -> bytes:
        return self._S.pack(self.height, self.duration)

    @classmethod
    def _unpack(cls, r: _Reader) -> Land:
        h, d = r.take(cls._S)
        _finite("land", h, d)
        if d <= 0:
            raise ProtocolError("value", f"land duration must be > 0 s, got {d}")
        return cls(d, h)


@dataclass(frozen=True)
class GoTo:
    """Fly smoothly to (x, y, z) m with yaw rad in ``duration`` s (relative: from here).

    Payload: ``x f32, y f32, z f32, yaw f32, duration f32, relative u8``.
    """

    x: float
    y: float
    z: float
    yaw: float
    duration: float
    relative: bool = False
    TYPE = MsgType.GO_TO
    _S = struct.Struct("<fffffB")

    def _pack(self) -> bytes:
        return self._S.pack(self.x, self.y, self.z, self.yaw, self.duration, int(self.relative))

    @classmethod
    def _unpack(cls, r: _Reader) -> GoTo:
        x, y, z, yaw, d, rel = r.take(cls._S)
        _finite("go_to", x, y, z, yaw, d)
        if d <= 0 or rel > 1:
            raise ProtocolError("value", f"go_to needs duration > 0 and relative 0/1, got {d}")
        return cls(x, y, z, yaw, d, bool(rel))


_PIECE = struct.Struct("<" + "f" * PIECE_FLOATS)


@dataclass(frozen=True)
class UploadTrajectory:
    """Write Poly4D pieces into a unit's trajectory memory.

    Payload: ``trajectory_id u8, piece_offset u8, total_pieces u8, n u8`` then ``n`` pieces
    of 33 float32 (x0..x7, y0..y7, z0..z7, yaw0..yaw7 ascending, duration s). The pieces go
    to positions ``piece_offset .. piece_offset + n - 1`` of trajectory ``trajectory_id``,
    whose length becomes ``total_pieces``; an upload with ``piece_offset == 0`` clears the
    trajectory first. Limits: ``n >= 1``, ``piece_offset + n <= total_pieces <= MAX_PIECES``,
    ``trajectory_id < MAX_TRAJECTORIES``, every duration > 0.

    ``pieces`` is a sequence of 33-float rows (a numpy array of shape (n, 33) works).
    """

    trajectory_id: int
    piece_offset: int
    pieces: tuple[tuple[float, ...], ...]
    total_pieces: int | None = None
    TYPE = MsgType.UPLOAD_TRAJECTORY
    _S = struct.Struct("<BBBB")

    def __post_init__(self) -> None:
        rows = tuple(tuple(float(v) for v in p) for p in self.pieces)
        object.__setattr__(self, "pieces", rows)
        if self.total_pieces is None:
            object.__setattr__(self, "total_pieces", self.piece_offset + len(rows))

    def _pack(self) -> bytes:
        rows = self.pieces
        total = int(self.total_pieces)
        _check_upload(self.trajectory_id, self.piece_offset, total, rows)
        return self._S.pack(self.trajectory_id, self.piece_offset, total, len(rows)) + b"".join(
            _PIECE.pack(*p) for p in rows
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> UploadTrajectory:
        tid, off, total, n = r.take(cls._S)
        rows = tuple(r.take(_PIECE) for _ in range(n))
        _check_upload(tid, off, total, rows)
        return cls(tid, off, rows, total)


def _check_upload(tid: int, off: int, total: int, rows: Sequence[Sequence[float]]) -> None:
    n = len(rows)
    if not 0 <= tid < MAX_TRAJECTORIES:
        raise ProtocolError("value", f"trajectory id {tid} outside 0..{MAX_TRAJECTORIES - 1}")
    if n < 1 or n > MAX_PIECES:
        raise ProtocolError("value", f"an upload holds 1..{MAX_PIECES} pieces, got {n}")
    if not (0 <= off and off + n <= total <= MAX_PIECES):
        raise ProtocolError(
            "value",
            f"pieces {off}..{off + n - 1} do not fit a trajectory of {total} pieces "
            f"(at most {MAX_PIECES})",
        )
    for k, p in enumerate(rows):
        if len(p) != PIECE_FLOATS:
            raise ProtocolError("value", f"piece {k} has {len(p)} values, not {PIECE_FLOATS}")
        _finite(f"piece {k}", *p)
        if p[-1] <= 0:
            raise ProtocolError("value", f"piece {k} has duration {p[-1]} s, must be > 0")


@dataclass(frozen=True)
class StartTrajectory:
    """Start trajectory ``trajectory_id`` at SITL time ``start_time`` (< 0: at once).

    ``time_scale`` > 0 stretches time (2.0 flies twice as slow); ``relative`` shifts the
    trajectory so that it starts at the unit's current setpoint position; ``reverse`` flies
    it backwards. Payload: ``trajectory_id u8, relative u8, reverse u8, time_scale f32,
    start_time f64``.
    """

    trajectory_id: int
    time_scale: float = 1.0
    relative: bool = False
    start_time: float = -1.0
    reverse: bool = False
    TYPE = MsgType.START_TRAJECTORY
    _S = struct.Struct("<BBBfd")

    def _pack(self) -> bytes:
        return self._S.pack(
            self.trajectory_id, int(self.relative), int(self.reverse), self.time_scale,
            self.start_time,
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> StartTrajectory:
        tid, rel, rev, ts, t0 = r.take(cls._S)
        _finite("start_trajectory", ts, t0)
        if tid >= MAX_TRAJECTORIES or rel > 1 or rev > 1 or ts <= 0:
            raise ProtocolError(
                "value", f"start_trajectory: bad id {tid}, flags or time scale {ts}"
            )
        return cls(tid, ts, bool(rel), t0, bool(rev))


@dataclass(frozen=True)
class Setpoint:
    """One streamed full-state setpoint (position m, velocity m/s, acceleration m/s^2, yaw rad).

    Payload: ``px py pz vx vy vz ax ay az yaw`` as 10 f32.
    """

    pos: tuple[float, float, float]
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    TYPE = MsgType.SETPOINT
    _S = struct.Struct("<10f")

    def _pack(self) -> bytes:
        return self._S.pack(*self.pos, *self.vel, *self.acc, self.yaw)

    @classmethod
    def _unpack(cls, r: _Reader) -> Setpoint:
        v = r.take(cls._S)
        _finite("setpoint", *v)
        return cls(tuple(v[0:3]), tuple(v[3:6]), tuple(v[6:9]), v[9])


_AT = struct.Struct("<d")


@dataclass(frozen=True)
class Dock:
    """Dock the addressed unit's body with the bodies of ``with_units`` at SITL time
    ``at_time`` (< 0: at once).

    The SITL merges them if the addressed unit and each partner are grid-adjacent within its
    tolerance and moving at low relative speed; otherwise it answers REJECTED (ack and event).
    A dock scheduled for a later time is acknowledged at once ("scheduled") and, at that time,
    retried on every step for up to ``DOCK_WINDOW`` s until the units are in place; a REJECTED
    event says so if they never are. Payload: ``n u8``, ``n`` unit ids (``u8 length +
    UTF-8``), ``at_time f64``.
    """

    with_units: tuple[str, ...]
    at_time: float = -1.0
    TYPE = MsgType.DOCK

    def _pack(self) -> bytes:
        return _names(self.with_units) + _AT.pack(self.at_time)

    @classmethod
    def _unpack(cls, r: _Reader) -> Dock:
        names = r.names()
        (t,) = r.take(_AT)
        _finite("dock at_time", t)
        return cls(names, t)


@dataclass(frozen=True)
class Undock:
    """Split the addressed unit's body into ``group`` (plus the addressed unit) and the rest,
    at SITL time ``at_time`` (< 0: at once).

    Both parts are then split into their 4-connected components. Payload as :class:`Dock`.
    """

    group: tuple[str, ...] = ()
    at_time: float = -1.0
    TYPE = MsgType.UNDOCK

    def _pack(self) -> bytes:
        return _names(self.group) + _AT.pack(self.at_time)

    @classmethod
    def _unpack(cls, r: _Reader) -> Undock:
        names = r.names()
        (t,) = r.take(_AT)
        _finite("undock at_time", t)
        return cls(names, t)


@dataclass(frozen=True)
class Stop:
    """Abandon the current motion and hold the current position (hover). Empty payload."""

    TYPE = MsgType.STOP

    def _pack(self) -> bytes:
        return b""

    @classmethod
    def _unpack(cls, r: _Reader) -> Stop:
        return cls()


@dataclass(frozen=True)
class EmergencyStop:
    """Motors off at once: the unit's body falls (and crashes if airborne). Empty payload."""

    TYPE = MsgType.EMERGENCY_STOP

    def _pack(self) -> bytes:
        return b""

    @classmethod
    def _unpack(cls, r: _Reader) -> EmergencyStop:
        return cls()


@dataclass(frozen=True)
class DeclareFault:
    """The flight side declares that the addressed unit's rotors have failed (its detection
    read it from telemetry): the vehicle's controller leaves them out of its allocation from
    now on, as it does once the SITL declares a fault itself.

    ``kind`` UNIT declares every rotor; ROTORS the rotors whose bits are set in ``rotor_mask``
    (bit k = rotor k). Nothing else changes: a rotor declared failed that still works is
    simply no longer used. Payload: ``kind u8, rotor_mask u16``.
    """

    kind: FaultKind = FaultKind.UNIT
    rotor_mask: int = 0
    TYPE = MsgType.DECLARE_FAULT
    _S = struct.Struct("<BH")

    def _pack(self) -> bytes:
        return self._S.pack(int(self.kind), self.rotor_mask)

    @classmethod
    def _unpack(cls, r: _Reader) -> DeclareFault:
        k, m = r.take(cls._S)
        try:
            kind = FaultKind(k)
        except ValueError:
            raise ProtocolError("value", f"unknown fault kind {k}") from None
        if kind is FaultKind.ROTORS and m == 0:
            raise ProtocolError("value", "a rotor fault needs a non-zero rotor mask")
        return cls(kind, m)

    def rotors(self, n_rotors: int) -> tuple[int, ...]:
        """The declared rotor indices of a unit of ``n_rotors`` rotors."""
        if self.kind is FaultKind.UNIT:
            return tuple(range(n_rotors))
        return tuple(k for k in range(n_rotors) if self.rotor_mask >> k & 1)


@dataclass(frozen=True)
class FlightHeartbeat:
    """The flight side is alive. Publish at 10 Hz or more; the SITL's units hold after 0.5 s
    without one and land after a further hold time.

    Payload: ``wall_time f64, status u8`` (0 flying normally, 1 in fail-safe).
    """

    wall_time: float
    status: int = 0
    TYPE = MsgType.FLIGHT_HEARTBEAT
    _S = struct.Struct("<dB")

    def _pack(self) -> bytes:
        return self._S.pack(self.wall_time, self.status)

    @classmethod
    def _unpack(cls, r: _Reader) -> FlightHeartbeat:
        t, s = r.take(cls._S)
        _finite("heartbeat", t)
        return cls(t, s)


@dataclass(frozen=True)
class Tick:
    """Lock-step: advance the SITL clock to ``until`` s of SITL time (idempotent).

    ``sent`` counts every message the flight side has published so far on the command,
    trajectory and broadcast keys, ``control`` those on the sim-control key (InjectFault,
    SilenceUnit); the SITL applies at least that many of each before stepping, so a run
    repeats exactly (Zenoh orders the samples of one key, not those of two). Payload:
    ``until f64, sent u64, control u64``.
    """

    until: float
    sent: int = 0
    control: int = 0
    TYPE = MsgType.TICK
    _S = struct.Struct("<dQQ")

    def _pack(self) -> bytes:
        return self._S.pack(self.until, self.sent, self.control)

    @classmethod
    def _unpack(cls, r: _Reader) -> Tick:
        t, n, c = r.take(cls._S)
        _finite("tick", t)
        return cls(t, n, c)


@dataclass(frozen=True)
class InjectFault:
    """Inject a fault on ``unit`` at SITL time ``at_time`` (< 0: at once).

    ``kind`` UNIT fails every rotor; ROTORS fails the rotors whose bits are set in
    ``rotor_mask`` (bit k = rotor k). Payload: ``unit str, at_time f64, kind u8,
    rotor_mask u16``.
    """

    unit: str
    kind: FaultKind = FaultKind.UNIT
    rotor_mask: int = 0
    at_time: float = -1.0
    TYPE = MsgType.INJECT_FAULT
    _S = struct.Struct("<dBH")

    def _pack(self) -> bytes:
        return _str(validate_name(self.unit, "unit id")) + self._S.pack(
            self.at_time, int(self.kind), self.rotor_mask
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> InjectFault:
        u = r.name()
        t, k, m = r.take(cls._S)
        _finite("inject_fault", t)
        try:
            kind = FaultKind(k)
        except ValueError:
            raise ProtocolError("value", f"unknown fault kind {k}") from None
        if kind is FaultKind.ROTORS and m == 0:
            raise ProtocolError("value", "a rotor fault needs a non-zero rotor mask")
        return cls(u, kind, m, t)


@dataclass(frozen=True)
class SilenceUnit:
    """Cut one unit's link at SITL time ``at_time`` (< 0: at once) for ``duration`` s (0:
    for good): the SITL stops publishing its state and link status and ignores its commands;
    the unit itself behaves as on heartbeat loss (holds, then lands).

    Payload: ``unit str, at_time f64, duration f64``.
    """

    unit: str
    at_time: float = -1.0
    duration: float = 0.0
    TYPE = MsgType.SILENCE_UNIT
    _S = struct.Struct("<dd")

    def _pack(self) -> bytes:
        return _str(validate_name(self.unit, "unit id")) + self._S.pack(
            self.at_time, self.duration
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> SilenceUnit:
        u = r.name()
        t, d = r.take(cls._S)
        _finite("silence_unit", t, d)
        return cls(u, t, max(0.0, d))


@dataclass(frozen=True)
class Shutdown:
    """Stop the SITL server (it exits with status 0). Empty payload."""

    TYPE = MsgType.SHUTDOWN

    def _pack(self) -> bytes:
        return b""

    @classmethod
    def _unpack(cls, r: _Reader) -> Shutdown:
        return cls()


_STATE_BODY = struct.Struct("<3f3fffIHBff4H")
_MODES = {int(m): m for m in Mode}
_STATE_FLAGS: dict[int, StateFlags] = {}
ROTOR_CMD_SCALE = 65535
"""``State.rotor_cmd`` on the wire: u16, command / max rotor thrust times this."""


@dataclass(frozen=True)
class State:
    """Measured state of one unit.

    Attributes
    ----------
    unit : str
    t : float
        SITL time of the measurement, s.
    pos, vel : tuple of 3 float
        World position m and velocity m/s (noise included).
    yaw : float
        rad.
    cm : float
        Controllability margin of the unit's body, N (mixed units, transformars.cm).
    body : int
        Id of the rigid body the unit belongs to (units with the same id fly docked).
    flags : StateFlags
    mode : Mode
    roll, pitch : float
        Attitude of the unit's body (ZYX Euler angles with ``yaw``), rad; 0 under point
        physics.
    rotor_cmd : tuple of 4 float
        Thrust command the body's controller allocated to the unit's rotors 0..3, as a
        fraction of the rotor's maximum thrust (0..1); valid when ``flags`` has
        ``ROTOR_COMMANDS`` (rigid physics), else 0.

    Payload: ``unit str, t f64`` then ``px py pz vx vy vz yaw cm`` (8 f32), ``body u32,
    flags u16, mode u8``, ``roll pitch`` (2 f32), ``rotor_cmd`` (4 u16, fraction x 65535).
    """

    unit: str
    t: float
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    body: int
    flags: StateFlags = StateFlags.NONE
    yaw: float = 0.0
    cm: float = 0.0
    mode: Mode = Mode.IDLE
    roll: float = 0.0
    pitch: float = 0.0
    rotor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    TYPE = MsgType.STATE
    _T = struct.Struct("<d")

    def _pack(self) -> bytes:
        return _str(self.unit) + self._T.pack(self.t) + self._pack_body()

    def _pack_body(self) -> bytes:
        return _STATE_BODY.pack(
            *self.pos, *self.vel, self.yaw, self.cm, self.body, int(self.flags), int(self.mode),
            self.roll, self.pitch,
            *(int(round(min(max(c, 0.0), 1.0) * ROTOR_CMD_SCALE)) for c in self.rotor_cmd),
        )

    @classmethod
    def _unpack_body(cls, r: _Reader, unit: str, t: float) -> State:
        v = r.take(_STATE_BODY)
        mode = _MODES.get(v[10])
        if mode is None:
            raise ProtocolError("value", f"unknown mode {v[10]}")
        flags = _STATE_FLAGS.get(v[9])
        if flags is None:  # an IntFlag call costs microseconds; the values seen are few
            if len(_STATE_FLAGS) >= 4096:
                _STATE_FLAGS.clear()
            flags = _STATE_FLAGS[v[9]] = StateFlags(v[9])
        k = ROTOR_CMD_SCALE
        return cls(unit, t, v[0:3], v[3:6], v[8], flags, v[6], v[7], mode, v[11], v[12],
                   (v[13] / k, v[14] / k, v[15] / k, v[16] / k))

    @classmethod
    def _unpack(cls, r: _Reader) -> State:
        u = r.name()
        (t,) = r.take(cls._T)
        return cls._unpack_body(r, u, t)


@dataclass(frozen=True)
class StateBatch:
    """Every unit's state at one SITL time, in one message (cheap fan-out).

    ``last_event`` is the header ``seq`` of the last Event the SITL published (on the events
    key) before this batch, 0 if none: a lock-step receiver that holds the batch until it has
    heard that event sees every event published before these states with them, whatever
    order Zenoh delivered the two keys in (the SITL numbers all its messages from one counter).

    Payload: ``t f64, n u16, last_event u32`` then ``n`` records ``unit str`` + the State
    fields after ``t``.
    """

    t: float
    states: tuple[State, ...]
    last_event: int = 0
    TYPE = MsgType.STATE_BATCH
    _S = struct.Struct("<dHI")

    def _pack(self) -> bytes:
        if len(self.states) > 65535:
            raise ProtocolError("value", "at most 65535 states in a batch")
        return self._S.pack(self.t, len(self.states), self.last_event & 0xFFFFFFFF) + b"".join(
            _str(s.unit) + s._pack_body() for s in self.states
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> StateBatch:
        t, n, ev = r.take(cls._S)
        return cls(t, tuple(State._unpack_body(r, r.name(), t) for _ in range(n)), ev)


@dataclass(frozen=True)
class Clock:
    """The SITL clock.

    ``last_batch`` and ``last_event`` are the header ``seq`` of the last StateBatch and of the
    last Event the SITL published before this clock (0: none): a lock-step receiver that
    holds the clock until it has both holds, when its clock reads ``t``, every state and
    event the SITL published up to ``t``, whatever order Zenoh delivered the three keys in.

    Payload: ``t f64`` (SITL s), ``wall_time f64`` (sender's epoch s), ``speed f32``
    (SITL seconds per wall second; 0 in lock-step), ``lockstep u8``, ``step u64`` (integration
    steps done), ``last_batch u32``, ``last_event u32``.
    """

    t: float
    wall_time: float
    speed: float
    lockstep: bool
    step: int
    last_batch: int = 0
    last_event: int = 0
    TYPE = MsgType.CLOCK
    _S = struct.Struct("<ddfBQII")

    def _pack(self) -> bytes:
        return self._S.pack(self.t, self.wall_time, self.speed, int(self.lockstep), self.step,
                            self.last_batch & 0xFFFFFFFF, self.last_event & 0xFFFFFFFF)

    @classmethod
    def _unpack(cls, r: _Reader) -> Clock:
        t, w, s, ls, st, nb, ne = r.take(cls._S)
        return cls(t, w, s, bool(ls), st, nb, ne)


@dataclass(frozen=True)
class Event:
    """Something happened in the SITL.

    Payload: ``kind u8, t f64, n u8, n unit ids, text (u16 length + UTF-8), rotor_mask u16``.

    ``rotor_mask`` says which rotors a FAULT event's fault failed, so that no receiver has to
    read ``text``: bit k set when rotor k of the unit type (the model's rotor index) failed
    with this fault, :data:`WHOLE_UNIT_MASK` (0xFFFF) when the whole unit failed, 0 when the
    fault failed no rotor (a link cut by fault injection, rotors that had failed already). It
    is 0 for every other kind (encoding or decoding anything else is a ProtocolError). A unit
    type with 16 rotors that loses all of them with one rotor fault reads as a whole-unit
    fault, which it is.
    """

    kind: EventKind
    t: float
    units: tuple[str, ...] = ()
    text: str = ""
    rotor_mask: int = 0
    TYPE = MsgType.EVENT
    _S = struct.Struct("<Bd")

    def _pack(self) -> bytes:
        try:
            mask = operator.index(self.rotor_mask)
        except TypeError:
            raise ProtocolError(
                "value", f"event rotor_mask must be an integer, got {self.rotor_mask!r}"
            ) from None
        if not 0 <= mask <= 0xFFFF:
            raise ProtocolError("value", f"event rotor_mask must be a u16, got {mask}")
        if mask and self.kind != EventKind.FAULT:
            raise ProtocolError(
                "value", f"only a FAULT event has a rotor_mask, not event kind {self.kind!r}"
            )
        return self._S.pack(int(self.kind), self.t) + _names(self.units[:255]) + _str(
            self.text, wide=True
        ) + _U16.pack(mask)

    @classmethod
    def _unpack(cls, r: _Reader) -> Event:
        k, t = r.take(cls._S)
        try:
            kind = EventKind(k)
        except ValueError:
            raise ProtocolError("value", f"unknown event kind {k}") from None
        units = r.names()
        text = r.string(wide=True)
        (mask,) = r.take(_U16)
        if mask and kind is not EventKind.FAULT:
            raise ProtocolError("value", f"a {kind.name} event with rotor_mask 0x{mask:04x}")
        return cls(kind, t, units, text, mask)

    def failed_rotors(self) -> str | tuple[int, ...] | None:
        """The fault ``rotor_mask`` reports: ``"unit"``, the sorted rotor indices, or None
        (no rotor failed with this event, or not a FAULT event)."""
        if self.kind != EventKind.FAULT or not self.rotor_mask:
            return None
        if self.rotor_mask == WHOLE_UNIT_MASK:
            return "unit"
        return tuple(k for k in range(16) if self.rotor_mask >> k & 1)


@dataclass(frozen=True)
class SimHeartbeat:
    """The SITL is alive (published at 10 Hz; none for 1 s means a dead SITL).

    Payload: ``wall_time f64, t f64, malformed u32, rejected u32, n_units u16,
    flight_alive u8, status u8`` (status 0 running, 1 shutting down).
    ``malformed`` counts messages on the key space that failed to decode; ``rejected``
    well-formed commands that could not be carried out.
    """

    wall_time: float
    t: float
    malformed: int
    rejected: int
    n_units: int
    flight_alive: bool
    status: int = 0
    TYPE = MsgType.SIM_HEARTBEAT
    _S = struct.Struct("<ddIIHBB")

    def _pack(self) -> bytes:
        return self._S.pack(
            self.wall_time, self.t, self.malformed & 0xFFFFFFFF, self.rejected & 0xFFFFFFFF,
            self.n_units, int(self.flight_alive), self.status,
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> SimHeartbeat:
        w, t, m, rj, n, fa, st = r.take(cls._S)
        return cls(w, t, m, rj, n, bool(fa), st)


@dataclass(frozen=True)
class UnitLink:
    """Per-unit link status published by the SITL (a unit's own heartbeat).

    Payload: ``unit str, t f64, since_heartbeat f32`` (wall s since the unit last heard the
    flight side; negative: never), ``hears_flight u8, failsafe u8``.
    """

    unit: str
    t: float
    since_heartbeat: float
    hears_flight: bool
    failsafe: bool
    TYPE = MsgType.UNIT_LINK
    _S = struct.Struct("<dfBB")

    def _pack(self) -> bytes:
        return _str(self.unit) + self._S.pack(
            self.t, self.since_heartbeat, int(self.hears_flight), int(self.failsafe)
        )

    @classmethod
    def _unpack(cls, r: _Reader) -> UnitLink:
        u = r.name()
        t, s, h, f = r.take(cls._S)
        return cls(u, t, s, bool(h), bool(f))


@dataclass(frozen=True)
class Ack:
    """Answer of a unit to a command or upload (reliable, on the unit's ack key).

    Payload: ``unit str, seq u32`` (the command's header seq), ``type u8`` (its MsgType),
    ``status u8`` (AckStatus), ``t f64``, ``text str``.
    """

    unit: str
    seq: int
    acked_type: int
    status: AckStatus
    t: float
    text: str = ""
    TYPE = MsgType.ACK
    _S = struct.Struct("<IBBd")

    def _pack(self) -> bytes:
        return _str(self.unit) + self._S.pack(
            self.seq & 0xFFFFFFFF, int(self.acked_type), int(self.status), self.t
        ) + _str(self.text)

    @classmethod
    def _unpack(cls, r: _Reader) -> Ack:
        u = r.name()
        s, ty, st, t = r.take(cls._S)
        try:
            status = AckStatus(st)
        except ValueError:
            raise ProtocolError("value", f"unknown ack status {st}") from None
        return cls(u, s, ty, status, t, r.string())


Command = (
    Arm | Takeoff | Land | GoTo | UploadTrajectory | StartTrajectory | Setpoint | Dock | Undock
    | Stop | EmergencyStop | DeclareFault
)
"""Messages accepted on a unit's cmd/traj key or the broadcast key."""

Message = (
    Command | FlightHeartbeat | Tick | InjectFault | SilenceUnit | Shutdown | State | StateBatch
    | Clock | Event | SimHeartbeat | UnitLink | Ack
)

_CLASSES: dict[int, type] = {
    c.TYPE: c
    for c in (
        Arm, Takeoff, Land, GoTo, UploadTrajectory, StartTrajectory, Setpoint, Dock, Undock,
        Stop, EmergencyStop, DeclareFault, FlightHeartbeat, Tick, InjectFault, SilenceUnit,
        Shutdown, State, StateBatch, Clock, Event, SimHeartbeat, UnitLink, Ack,
    )
}

COMMAND_TYPES = frozenset(
    t for t in MsgType if t <= MsgType.DECLARE_FAULT
)
"""Types accepted as unit commands."""

_CONTROL_TYPES = frozenset((MsgType.INJECT_FAULT, MsgType.SILENCE_UNIT, MsgType.SHUTDOWN))


def encode(msg: Message, seq: int = 0) -> bytes:
    """The bytes of ``msg`` (header + payload).

    Parameters
    ----------
    msg : Message
        Any message dataclass of this module.
    seq : int
        Sequence number for the header (taken modulo 2**32).

    Raises
    ------
    ProtocolError
        When a field cannot be encoded (bad unit id, too many pieces, ...).
    """
    try:
        payload = msg._pack()
    except struct.error as exc:
        raise ProtocolError("value", f"cannot encode {type(msg).__name__}: {exc}") from None
    return HEADER.pack(MAGIC, PROTOCOL_VERSION, int(msg.TYPE), seq & 0xFFFFFFFF) + payload


def decode_header(data: bytes | bytearray | memoryview) -> tuple[MsgType, int]:
    """(type, seq) of a message, after checking magic, version and type."""
    buf = bytes(data)
    if len(buf) < HEADER.size:
        raise ProtocolError("length", f"{len(buf)} bytes, shorter than the 8-byte header")
    magic, ver, ty, seq = HEADER.unpack_from(buf, 0)
    if magic != MAGIC:
        raise ProtocolError("magic", f"bad magic {magic!r}, expected {MAGIC!r}")
    if ver != PROTOCOL_VERSION:
        raise ProtocolError(
            "version", f"protocol version {ver}, this side speaks {PROTOCOL_VERSION}"
        )
    if ty not in _CLASSES:
        raise ProtocolError("type", f"unknown message type 0x{ty:02x}")
    return MsgType(ty), seq


def decode(data: bytes | bytearray | memoryview, expect: Iterable[MsgType] | None = None
           ) -> Message:
    """Decode one message.

    Parameters
    ----------
    data : bytes
        Header + payload.
    expect : iterable of MsgType, optional
        Accepted types; another type raises ProtocolError (reason ``type``).

    Returns
    -------
    Message
        The message dataclass (its header ``seq`` is available through :func:`decode_header`).

    Raises
    ------
    ProtocolError
        On any malformed, truncated, over-long or out-of-version input.
    """
    buf = bytes(data)
    ty, _ = decode_header(buf)
    if expect is not None and ty not in set(expect):
        raise ProtocolError("type", f"message type {ty.name} is not accepted here")
    r = _Reader(buf, HEADER.size)
    try:
        msg = _CLASSES[ty]._unpack(r)
    except ProtocolError:
        raise
    except (struct.error, ValueError, TypeError, OverflowError, IndexError, KeyError) as exc:
        raise ProtocolError("value", f"bad {ty.name} payload: {exc}") from None
    r.done()
    return msg


def decode_command(data: bytes | bytearray | memoryview) -> Command:
    """Decode a unit command (types ARM .. DECLARE_FAULT); anything else raises."""
    return decode(data, COMMAND_TYPES)  # type: ignore[return-value]


def decode_control(data: bytes | bytearray | memoryview) -> InjectFault | SilenceUnit | Shutdown:
    """Decode a sim-control message (InjectFault, SilenceUnit, Shutdown)."""
    return decode(data, _CONTROL_TYPES)  # type: ignore[return-value]


# ---------------------------------------------------------------- encode_* / decode_* helpers


def _mk_decoder(cls: type) -> object:
    def dec(data: bytes | bytearray | memoryview) -> object:
        return decode(data, (cls.TYPE,))

    dec.__name__ = f"decode_{_snake(cls.__name__)}"
    dec.__doc__ = f"Decode a {cls.__name__} message; any other input raises ProtocolError."
    return dec


def _mk_encoder(cls: type) -> object:
    def enc(*args: object, seq: int = 0, **kwargs: object) -> bytes:
        return encode(cls(*args, **kwargs), seq)

    enc.__name__ = f"encode_{_snake(cls.__name__)}"
    enc.__doc__ = (
        f"Bytes of ``{cls.__name__}(*args, **kwargs)`` with header sequence ``seq``; "
        f"see :class:`{cls.__name__}` for the fields."
    )
    return enc


def _snake(name: str) -> str:
    out = []
    for i, ch in enumerate(name):
        if ch.isupper() and i:
            out.append("_")
        out.append(ch.lower())
    return "".join(out)


for _cls in list(_CLASSES.values()):
    _n = _snake(_cls.__name__)
    globals()[f"encode_{_n}"] = _mk_encoder(_cls)
    globals()[f"decode_{_n}"] = _mk_decoder(_cls)
    __all__ += [f"encode_{_n}", f"decode_{_n}"]
del _cls, _n
