"""One Crazyflie's firmware, as far as a ground station sees it over CRTP (pure, no I/O).

:class:`CrazyflieFirmware` takes CRTP packets (header byte + up to 30 data bytes, the datagram
layout of cflib's UDP driver) and returns the packets the firmware would send back. What the
packets ask of the vehicle is handed to ``send_command`` as :mod:`sim_backend.protocol`
commands (Arm, Takeoff, Land, GoTo, UploadTrajectory + StartTrajectory, EmergencyStop) for the
SITL body of the unit; the SITL's states come back through :meth:`CrazyflieFirmware.on_state`
and feed the log variables and the supervisor.

Behaviour follows bitcraze/crazyflie-firmware (CRTP protocol version 12), read from
``crtpservice.c``, ``platformservice.c``, ``log.c``, ``param_logic.c``, ``crtp_mem.c``,
``crtp_commander_high_level.c``, ``crtp_supervisor.c``, ``supervisor.c`` and
``crtp_localization_service.c``:

- link port 15: echo (channel 0), source "Bitcraze Crazyflie" (1), sink (2); a null packet
  (header 0xFF) is answered with a null packet so that cflib's UDP scan finds the unit;
- platform port 13: protocol version, firmware version, device type name; the deprecated
  arming/recovery commands of channel 0;
- log port 5 and param port 2: the V2 TOC commands (info with count and CRC, items), log
  blocks (create, append, start with 10 ms or 1 ms periods, stop, delete, reset) with the
  firmware's error codes (EEXIST, ENOMEM, E2BIG, ENOENT, ENOEXEC), log data packets with a
  24-bit millisecond timestamp (here the SITL time of the state the values come from),
  parameter read/write/misc;
- memory port 4: one memory, the trajectory memory (type 0x12, 4096 bytes); a write or read
  past its end is answered with status EIO and leaves the memory unchanged, as
  ``crtpCommanderHighLevelWriteTrajectory`` does;
- high-level commander port 8: every command is answered with its first three bytes and the
  return code; take-off, land, go-to and start-trajectory return EBUSY while the supervisor
  does not allow flight (not armed, locked, crashed); a command whose group mask does not
  match the unit's (``hlCommander.groupmask``) is ignored (``isInGroup``); define-trajectory
  stores (offset in bytes, number of pieces); a start reads the Poly4D pieces from the memory;
- supervisor port 9: the state bit field and its single bits, arming and crash-recovery
  requests with their answers, emergency stop and its watchdog (1 s);
- localization port 6: the legacy emergency stop and watchdog;
- streaming setpoints (generic commander port 7, :mod:`sim_backend.crtp.setpoints`):
  position, velocity world, hover and full state (the velocity modes' reference advanced in
  SITL time and handed to the SITL as full-state setpoints), stop, and the meta command
  ``notifySetpointsStop``; the priorities of ``commander.c`` (a streamed setpoint stops the
  high-level planner, high-level commands then have no effect until ``notifySetpointsStop``)
  and the supervisor's commander watchdog (no setpoint for 0.5 s: level out, here a hold
  where the vehicle is; 2 s: motors off, locked);
- the supervisor's arming (``arming``): a Crazyflie 2.1 with default settings arms by itself
  once it may (``auto``: a take-off needs no arming request; a disarm request is followed by
  the automatic arming again; bit ``IS_AUTO_ARMED``), or waits for an arming request
  (``required``, builds with ``CONFIG_MOTORS_REQUIRE_ARMING``).

Motor log (``motor.m1`` .. ``motor.m4``, ``uint16_t`` as ``motors.c`` declares them, the PWM
ratio 0..65535 the motors get): 0 while the motors are off; while they run, the hover command
of the unit type (``hover_ratio``, :func:`hover_motor_ratio`: the share of full thrust each
rotor gives to hold the unit's weight) or, from a rigid-body SITL (``--physics rigid``; states
with ``ROTOR_COMMANDS``), the command its allocation gave the rotor, and 65535 on a motor failed
by :meth:`fail_motors` (what the attitude loop does to a motor whose propeller is gone: it asks
for more and more).
A firmware built without them (``motor_log=False``) lists a TOC without the ``motor`` group,
with its own CRC.

Anything else is ignored as the firmware ignores it, and counted in
:attr:`CrazyflieFirmware.unsupported` and logged. Deviations: the Poly4D pieces are handed to
the SITL when the trajectory starts (the firmware evaluates them from memory while flying, so a
memory write during the flight would change the flight); compressed trajectories, spirals,
attitude and thrust setpoints other than "motors off" and memory-mapped log variables are
refused or ignored (logged); the parameters of the decks and the LEDs (``usd``, ``ring``,
``led``) are plain values that change nothing.
"""

from __future__ import annotations

import errno
import logging
import math
import struct
import zlib
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_backend import protocol as P
from sim_backend.crtp import setpoints as SP
from transformars.rotor_numbering import CRAZYFLIE_MOTOR_OF_ROTOR, rotor_of_motor
from transformars.vehicle_links.crtp import (
    MOTOR_FULL_SCALE,
    NOMINAL_VBAT_V,
    PIECE_BYTES,
    PM_BAT_LOW_TIMEOUT_S,
    PM_BAT_LOW_VOLTAGE_V,
    TRAJECTORY_MEMORY_BYTES,
    PmState,
    SupervisorInfo,
)

__all__ = [
    "PROTOCOL_VERSION",
    "TRAJECTORY_MEMORY_ID",
    "MEM_TYPE_TRAJ",
    "NUM_TRAJECTORY_DEFINITIONS",
    "LOG_TYPES",
    "LogVar",
    "ParamVar",
    "TrajectoryDefinition",
    "StartedTrajectory",
    "CrazyflieFirmware",
    "header",
    "split_header",
    "toc_crc",
    "LOG_TOC",
    "LOG_TOC_CRC",
    "LOG_TOC_NO_MOTORS",
    "LOG_TOC_NO_MOTORS_CRC",
    "MOTOR_LOG_NAMES",
    "hover_motor_ratio",
]

log = logging.getLogger("sim_backend.crtp")

PROTOCOL_VERSION = 12
"""CRTP protocol version reported (``CRTP_PROTOCOL_VERSION`` of the firmware)."""
FIRMWARE_TAG = "2025.02+sitl"
DEVICE_TYPE = "CF21SITL"
TRAJECTORY_MEMORY_ID = 0
"""Memory id of the trajectory memory (the only memory listed)."""
MEM_TYPE_TRAJ = 0x12
NUM_TRAJECTORY_DEFINITIONS = 31
LOG_MAX_LEN = 26
LOG_MAX_BLOCKS = 16
LOG_MAX_OPS = 128
ESTOP_WATCHDOG_S = 1.0
PREFLIGHT_TIMEOUT_MS = 30000
LANDED_TIMEOUT_MS = 3000
ARMING_MODES = ("auto", "required")
"""``auto``: the supervisor arms by itself once the pre-flight checks pass (a Crazyflie 2.1
with default settings: firmware built without ``CONFIG_MOTORS_REQUIRE_ARMING``); ``required``:
an arming request is needed first (brushless builds, or that option set)."""
PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 1, 2
"""``commander.h``: setpoints of a priority below the active one are dropped; a streamed
(CRTP) setpoint stops the high-level planner, ``notifySetpointsStop`` relaxes the priority."""
WDT_LEVEL_OUT_S = 0.5
"""``COMMANDER_WDT_TIMEOUT_STABILIZE``: a setpoint older than this makes the supervisor level
the vehicle out (state ``WarningLevelOut``)."""
WDT_SHUTDOWN_S = 2.0
"""``COMMANDER_WDT_TIMEOUT_SHUTDOWN``: older than this, motors off and locked (free fall)."""
STREAM_RESEND_S = 0.02
"""How often (SITL s) the advanced reference of a velocity mode is handed to the SITL."""

# ports
PORT_CONSOLE, PORT_PARAM, PORT_SETPOINT, PORT_MEM, PORT_LOG = 0x0, 0x2, 0x3, 0x4, 0x5
PORT_LOC, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 0x6, 0x7, 0x8, 0x9
PORT_PLATFORM, PORT_LINK = 0xD, 0xF

LOG_TYPES: dict[int, tuple[str, str]] = {
    1: ("uint8_t", "<B"), 2: ("uint16_t", "<H"), 3: ("uint32_t", "<I"), 4: ("int8_t", "<b"),
    5: ("int16_t", "<h"), 6: ("int32_t", "<i"), 7: ("float", "<f"), 8: ("FP16", "<e"),
}
"""Log type id -> (C name, struct format), as in the firmware's ``log.h``."""

_PARAM_FMT = {0x08: "<B", 0x09: "<H", 0x0A: "<I", 0x0B: "<Q", 0x00: "<b", 0x01: "<h",
              0x02: "<i", 0x03: "<q", 0x06: "<f", 0x07: "<d"}
_PARAM_RONLY = 0x40
_PARAM_CORE = 0x20
_GROUP, _START = 0x80, 0x01


def header(port: int, channel: int) -> int:
    """The CRTP header byte of ``port`` and ``channel`` (link bits set as cflib sets them)."""
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def split_header(h: int) -> tuple[int, int]:
    """(port, channel) of a header byte."""
    return (h >> 4) & 0x0F, h & 0x03


@dataclass(frozen=True)
class LogVar:
    """A log variable: ``group.name`` of log type ``type_id``; ``get(fw)`` reads its value."""

    group: str
    name: str
    type_id: int
    get: Callable[[CrazyflieFirmware], float]


@dataclass(frozen=True)
class ParamVar:
    """A parameter ``group.name`` with its type byte (param.h) and default value."""

    group: str
    name: str
    type_byte: int
    default: float

    @property
    def fmt(self) -> str:
        return _PARAM_FMT[self.type_byte & 0x0F]

    @property
    def read_only(self) -> bool:
        return bool(self.type_byte & _PARAM_RONLY)


@dataclass(frozen=True)
class TrajectoryDefinition:
    """A define-trajectory entry: location (1 = memory), type (0 = Poly4D), byte offset and
    number of pieces."""

    location: int
    type: int
    offset: int
    n_pieces: int


@dataclass(frozen=True)
class StartedTrajectory:
    """A trajectory start as the firmware saw it (kept for tests and the event log).

    Attributes
    ----------
    trajectory_id : int
    offset, n_pieces : int
        From its definition, bytes and pieces.
    pieces : ndarray, shape (n, 33)
        The Poly4D records read from the memory (float32 values as float64).
    t : float
        SITL time of the start, s.
    """

    trajectory_id: int
    offset: int
    n_pieces: int
    pieces: np.ndarray
    t: float


def _deg(rad: float) -> float:
    return math.degrees(rad)


def _pos(k: int) -> Callable[[CrazyflieFirmware], float]:
    return lambda fw: fw.position[k]


def _vel(k: int) -> Callable[[CrazyflieFirmware], float]:
    return lambda fw: fw.velocity[k]


def _motor(m: int) -> Callable[[CrazyflieFirmware], float]:
    return lambda fw: fw.motor_pwm(m)


_BASE_LOG_TOC: tuple[LogVar, ...] = (
    LogVar("stateEstimate", "x", 7, _pos(0)),
    LogVar("stateEstimate", "y", 7, _pos(1)),
    LogVar("stateEstimate", "z", 7, _pos(2)),
    LogVar("stateEstimate", "vx", 7, _vel(0)),
    LogVar("stateEstimate", "vy", 7, _vel(1)),
    LogVar("stateEstimate", "vz", 7, _vel(2)),
    LogVar("stateEstimate", "yaw", 7, lambda fw: _deg(fw.yaw)),
    LogVar("pm", "vbat", 7, lambda fw: fw.vbat),
    LogVar("pm", "state", 4, lambda fw: int(fw.pm_state())),
    LogVar("pm", "batteryLevel", 1, lambda fw: fw.battery_level()),
    LogVar("supervisor", "info", 2, lambda fw: fw.supervisor_bits()),
    LogVar("sys", "canfly", 1, lambda fw: int(fw.can_fly)),
    LogVar("sys", "isFlying", 1, lambda fw: int(fw.is_flying)),
    LogVar("sys", "isTumbled", 1, lambda fw: int(fw.crashed)),
    LogVar("kalman", "varPX", 7, lambda fw: fw.position_variance()),
    LogVar("kalman", "varPY", 7, lambda fw: fw.position_variance()),
    LogVar("kalman", "varPZ", 7, lambda fw: fw.position_variance()),
)

_MOTOR_LOG: tuple[LogVar, ...] = tuple(LogVar("motor", f"m{m}", 2, _motor(m))
                                       for m in (1, 2, 3, 4))

MOTOR_LOG_NAMES: tuple[str, ...] = tuple(f"{v.group}.{v.name}" for v in _MOTOR_LOG)
"""``motor.m1`` .. ``motor.m4``: the actual PWM ratio of each motor (``motor_ratios``)."""

LOG_TOC: tuple[LogVar, ...] = _BASE_LOG_TOC + _MOTOR_LOG
"""The log table of contents, in TOC order (names and types of the real firmware; the motor
variables are ``LOG_UINT16`` as in bitcraze/crazyflie-firmware ``src/drivers/src/motors.c``,
where ``motor_ratios`` is ``uint16_t``; some earlier releases declared them ``LOG_UINT32``,
which a ground station reads from the TOC)."""

LOG_TOC_NO_MOTORS: tuple[LogVar, ...] = _BASE_LOG_TOC
"""The log TOC of a firmware without the ``motor`` group (``motor_log=False``)."""

PARAM_TOC: tuple[ParamVar, ...] = (
    ParamVar("crtpsrv", "echoDelay", 0x09, 0),
    ParamVar("commander", "enHighLevel", 0x08 | _PARAM_CORE, 1),
    ParamVar("firmware", "revision0", 0x0A | _PARAM_CORE | _PARAM_RONLY, 0x5175A7E),
    ParamVar("firmware", "modified", 0x08 | _PARAM_CORE | _PARAM_RONLY, 0),
    ParamVar("hlCommander", "vtoff", 0x06 | _PARAM_CORE, 0.5),
    ParamVar("hlCommander", "vland", 0x06 | _PARAM_CORE, 0.5),
    ParamVar("hlCommander", "groupmask", 0x08 | _PARAM_CORE, 0),
    ParamVar("kalman", "resetEstimation", 0x08 | _PARAM_CORE, 0),
    ParamVar("led", "bitmask", 0x08, 0),
    ParamVar("ring", "effect", 0x08 | _PARAM_CORE, 6),
    ParamVar("ring", "solidRed", 0x08, 20),
    ParamVar("ring", "solidGreen", 0x08, 20),
    ParamVar("ring", "solidBlue", 0x08, 20),
    ParamVar("stabilizer", "estimator", 0x08 | _PARAM_CORE, 2),
    ParamVar("stabilizer", "controller", 0x08 | _PARAM_CORE, 1),
    ParamVar("stabilizer", "stop", 0x08 | _PARAM_CORE, 0),
    ParamVar("supervisor", "prefltTimeout", 0x09, PREFLIGHT_TIMEOUT_MS),
    ParamVar("supervisor", "landedTimeout", 0x09, LANDED_TIMEOUT_MS),
    ParamVar("usd", "logging", 0x08, 0),
)
"""The parameter table of contents, in TOC order (names and types of the real firmware; the
supervisor timeouts are persistent there, plain here)."""


def toc_crc(entries: Sequence[tuple[str, str, int]], group_flag: int = _GROUP) -> int:
    """The firmware's TOC hash: CRC-32 chained over every entry of the linker table.

    For each group the table holds a group-start entry (type ``0x81``, the group name), its
    variables (type byte, name) and a group-stop entry (type ``0x80``, no name); each step
    hashes ``previous CRC (u32 LE) + type byte + name`` (``logInit``/``paramInit``).

    Parameters
    ----------
    entries : sequence of (group, name, type byte)
        The variables in TOC order (consecutive variables of one group share its entries).
    """
    crc = 0
    rows: list[tuple[int, bytes]] = []
    current: str | None = None
    for group, name, type_byte in entries:
        if group != current:
            if current is not None:
                rows.append((group_flag, b""))
            rows.append((group_flag | _START, group.encode()))
            current = group
        rows.append((type_byte, name.encode()))
    if current is not None:
        rows.append((group_flag, b""))
    for type_byte, name in rows:
        crc = zlib.crc32(struct.pack("<IB", crc, type_byte & 0xFF) + name) & 0xFFFFFFFF
    return crc


LOG_TOC_CRC = toc_crc([(v.group, v.name, v.type_id) for v in LOG_TOC])
LOG_TOC_NO_MOTORS_CRC = toc_crc([(v.group, v.name, v.type_id) for v in LOG_TOC_NO_MOTORS])


def hover_motor_ratio(unit_type: object) -> float:
    """The motor command that holds one unit in hover, as a fraction of full scale.

    ``mass * g / (n_rotors * max_rotor_thrust)`` of the unit type, clipped to [0, 1] (about
    0.56 for ``cf21``: 34 g on four 0.15 N rotors).

    Parameters
    ----------
    unit_type : transformars.model.UnitType
    """
    ut = unit_type
    share = float(ut.mass) * float(ut.gravity) / (int(ut.n_rotors) * float(ut.max_rotor_thrust))
    return min(1.0, max(0.0, share))
PARAM_TOC_CRC = toc_crc([(v.group, v.name, v.type_byte) for v in PARAM_TOC])


@dataclass
class _LogBlock:
    ops: list[tuple[int, int]] = field(default_factory=list)  # (variable index, fetch type)
    period_ms: int = 0
    running: bool = False
    next_due: float = 0.0  # SITL s
    single_shot: bool = False

    def length(self) -> int:
        return sum(struct.calcsize(LOG_TYPES[t][1]) for _, t in self.ops)


_FLYING_MODES = {P.Mode.TAKEOFF, P.Mode.HOVER, P.Mode.GO_TO, P.Mode.TRAJECTORY, P.Mode.STREAM,
                 P.Mode.LANDING}


class CrazyflieFirmware:
    """The CRTP side of one Crazyflie 2.1 running on a SITL body.

    Parameters
    ----------
    unit : str
        Unit id (for log lines).
    send_command : callable
        Receives each :mod:`sim_backend.protocol` command for this unit's SITL body.
    vbat : float
        Battery voltage reported in ``pm.vbat``, V (a value, not a battery model: set it to
        play a draining battery; below 3.2 V for 5 s, ``pm.state`` reads LOW_POWER).
    sitl_trajectory_ids : int
        Trajectory ids used on the SITL side (``cf id % this``).
    hover_ratio : float
        Motor command of every healthy motor while the motors run, fraction of full scale
        (:func:`hover_motor_ratio` of the swarm's unit type; the default is ``cf21``'s).
    motor_log : bool
        List ``motor.m1`` .. ``motor.m4`` in the log TOC (False: a firmware without them,
        with the TOC CRC of that table).
    arming : str
        ``auto`` (default: a Crazyflie 2.1's supervisor arms by itself) or ``required``
        (:data:`ARMING_MODES`).

    Attributes
    ----------
    memory : bytearray
        The 4096-byte trajectory memory, exactly as written over CRTP.
    definitions : dict
        Trajectory id -> :class:`TrajectoryDefinition`.
    started : list of StartedTrajectory
        Every trajectory start handed to the SITL, in order.
    unsupported : collections.Counter
        What was ignored or refused because it is not emulated, by short description.
    toc_item_requests : collections.Counter
        TOC items asked for, by port name (``log``, ``param``): zero on a connection that
        found both TOCs in cflib's cache.
    log_toc : tuple of LogVar
        This firmware's log TOC (:data:`LOG_TOC` or :data:`LOG_TOC_NO_MOTORS`).
    motor_failures : dict
        Motor number (1..4) -> SITL time (s) from which it reads full scale.
    """

    def __init__(self, unit: str, send_command: Callable[[P.Command], None], *,
                 vbat: float = NOMINAL_VBAT_V, sitl_trajectory_ids: int = P.MAX_TRAJECTORIES,
                 hover_ratio: float | None = None, motor_log: bool = True,
                 arming: str = "auto") -> None:
        if arming not in ARMING_MODES:
            raise ValueError(f"arming must be one of {', '.join(ARMING_MODES)}, not {arming!r}")
        self.auto_arming = arming == "auto"
        self.unit = unit
        self._send = send_command
        self.vbat = float(vbat)
        self._sitl_ids = int(sitl_trajectory_ids)
        self.memory = bytearray(TRAJECTORY_MEMORY_BYTES)
        self.definitions: dict[int, TrajectoryDefinition] = {}
        self.started: list[StartedTrajectory] = []
        self.unsupported: Counter[str] = Counter()
        self.toc_item_requests: Counter[str] = Counter()
        self.params: dict[str, float] = {f"{v.group}.{v.name}": v.default for v in PARAM_TOC}
        self._param_index = {f"{v.group}.{v.name}": k for k, v in enumerate(PARAM_TOC)}
        self._blocks: dict[int, _LogBlock] = {}
        self.log_toc = LOG_TOC if motor_log else LOG_TOC_NO_MOTORS
        self.log_toc_crc = LOG_TOC_CRC if motor_log else LOG_TOC_NO_MOTORS_CRC
        if hover_ratio is None:
            from transformars.model import CF21

            hover_ratio = hover_motor_ratio(CF21)
        if not 0.0 <= float(hover_ratio) <= 1.0:
            raise ValueError(f"hover_ratio must be in [0, 1], not {hover_ratio}")
        self.hover_ratio = float(hover_ratio)
        self.motor_failures: dict[int, float] = {}
        # SITL state
        self.t = 0.0  # latest SITL time known, s
        self.have_state = False
        self.state_t = 0.0  # SITL time of the state held, s
        self.position = (0.0, 0.0, 0.0)
        self.velocity = (0.0, 0.0, 0.0)
        self.yaw = 0.0
        self.flags = P.StateFlags.NONE
        self.mode = P.Mode.IDLE
        self.rotor_cmd = (0.0, 0.0, 0.0, 0.0)  # allocated commands (rigid SITL), fraction
        # supervisor
        self.arming = False  # isArmingActivated
        self.locked = False
        self._armed_at: float | None = None
        self._landed_at: float | None = None
        self._was_flying = False
        self._estop_watchdog: float | None = None
        self._reset_at = -1e9  # SITL time of the last estimator reset
        self._vbat_low_since: float | None = None  # SITL time vbat fell below 3.2 V, s
        self._hl_started = False
        self.emergency_stops = 0
        # commander: whose setpoints fly (commander.c priorities) and the streamed setpoint
        self.priority = PRIORITY_HIGHLEVEL
        self.stream: SP.StreamSetpoint | None = None
        self._ref: SP.Reference | None = None
        self._stream_rx_t = 0.0  # SITL time of the last streamed setpoint, s
        self._ref_t = 0.0  # SITL time the reference was last advanced and sent, s
        self.level_out = False

    # ------------------------------------------------------------------ state in
    def on_state(self, st: P.State) -> None:
        """Take the SITL's latest state of this unit."""
        self.have_state = True
        self.state_t = float(st.t)
        self.t = max(self.t, float(st.t))
        self.position = tuple(float(v) for v in st.pos)
        self.velocity = tuple(float(v) for v in st.vel)
        self.yaw = float(st.yaw)
        self.flags = P.StateFlags(st.flags)
        self.mode = P.Mode(st.mode)
        self.rotor_cmd = tuple(float(c) for c in st.rotor_cmd)
        self._auto_arm()

    @property
    def crashed(self) -> bool:
        return bool(self.flags & P.StateFlags.CRASHED) or self.mode == P.Mode.CRASHED

    @property
    def is_flying(self) -> bool:
        return bool(self.flags & P.StateFlags.AIRBORNE)

    @property
    def can_arm(self) -> bool:
        return self.have_state and not self.locked and not self.crashed

    @property
    def can_fly(self) -> bool:
        return self.arming and self.can_arm

    def pm_state(self) -> PmState:
        """``pm.state``: LOW_POWER once ``vbat`` has been below 3.2 V for 5 s of SITL time
        (``pmUpdateState``; no USB, so never charging), else BATTERY."""
        since = self._vbat_low_since
        if since is not None and self.t - since > PM_BAT_LOW_TIMEOUT_S:
            return PmState.LOW_POWER
        return PmState.BATTERY

    def battery_level(self) -> int:
        """Battery level 0..100 % from the voltage (3.0 V empty, 4.2 V full)."""
        return int(max(0.0, min(100.0, (self.vbat - 3.0) / 1.2 * 100.0)))

    def position_variance(self) -> float:
        """Kalman position variance, m^2: converged (1e-4) except just after a reset, when
        it starts at 1 and decays with a 0.1 s time constant."""
        age = self.t - self._reset_at
        return 1e-4 + (math.exp(-age / 0.1) if age >= 0 else 0.0)

    @property
    def motors_running(self) -> bool:
        """True while the motors spin: a flight mode, not locked or crashed."""
        return self.mode in _FLYING_MODES and not self.locked and not self.crashed

    def fail_motors(self, motors: Sequence[int], at_t: float) -> None:
        """Motors ``motors`` (1..4) read full scale from SITL time ``at_t`` (s) on while the
        motors run (a propeller gone: the attitude loop saturates its motor). The vehicle
        flies on: only the motor log shows it."""
        for m in motors:
            if not 1 <= int(m) <= 4:
                raise ValueError(f"{self.unit}: motor {m} out of range 1..4")
            prev = self.motor_failures.get(int(m))
            self.motor_failures[int(m)] = float(at_t) if prev is None else min(prev, float(at_t))

    def motor_pwm(self, motor: int) -> int:
        """``motor.mN``: the PWM ratio of motor ``motor`` (1..4), 0..65535, at the time of the
        state held (the time its log packet is stamped with)."""
        if not self.motors_running:
            return 0
        failed = self.motor_failures.get(int(motor))
        now = self.state_t if self.have_state else self.t
        if failed is not None and now + 1e-9 >= failed:
            return MOTOR_FULL_SCALE
        if self.have_state and self.flags & P.StateFlags.ROTOR_COMMANDS:
            # rigid-body SITL: the command its allocation gave the rotor of this motor
            rotor = rotor_of_motor(int(motor), CRAZYFLIE_MOTOR_OF_ROTOR)
            return int(round(min(max(self.rotor_cmd[rotor], 0.0), 1.0) * MOTOR_FULL_SCALE))
        return int(round(self.hover_ratio * MOTOR_FULL_SCALE))

    def supervisor_bits(self) -> int:
        """The supervisor's info bit field (``supervisor.info``)."""
        S = SupervisorInfo
        bits = S(0)
        if self.can_arm:
            bits |= S.CAN_BE_ARMED
        if self.arming:
            bits |= S.IS_ARMED
        if self.auto_arming:
            bits |= S.IS_AUTO_ARMED
        if self.can_fly:
            bits |= S.CAN_FLY
        if self.is_flying:
            bits |= S.IS_FLYING
        if self.crashed:
            bits |= S.IS_TUMBLED | S.IS_CRASHED
        if self.locked:
            bits |= S.IS_LOCKED
        if self.mode in _FLYING_MODES:
            bits |= S.HL_CONTROL_ACTIVE
        if self._hl_started and self.mode in (P.Mode.HOVER, P.Mode.LANDED):
            bits |= S.HL_TRAJECTORY_FINISHED
        if self.mode in (P.Mode.IDLE, P.Mode.LANDED, P.Mode.FALLING, P.Mode.CRASHED):
            bits |= S.HL_CONTROL_DISABLED
        return int(bits)

    def tick(self, t: float) -> None:
        """Run the supervisor's timers at SITL time ``t`` (preflight and landed timeouts,
        emergency-stop watchdog)."""
        self.t = max(self.t, float(t))
        if self.vbat > PM_BAT_LOW_VOLTAGE_V:
            self._vbat_low_since = None
        elif self._vbat_low_since is None:
            self._vbat_low_since = self.t
        if self._estop_watchdog is not None and self.t > self._estop_watchdog + ESTOP_WATCHDOG_S:
            self._estop_watchdog = None
            self._emergency_stop("emergency-stop watchdog not refreshed for 1 s")
        flying = self.is_flying
        if flying:
            self._armed_at = None
            self._landed_at = None
        elif self._was_flying:
            self._landed_at = self.t
        self._was_flying = flying
        self._stream_tick()
        self._auto_arm()
        if not self.arming or flying or self.auto_arming:
            # auto-arming: a timeout disarms and the supervisor arms again at once
            return
        pre = self.params["supervisor.prefltTimeout"] / 1000.0
        landed = self.params["supervisor.landedTimeout"] / 1000.0
        if self._armed_at is not None and self.t - self._armed_at > pre:
            self._disarm("preflight timeout: armed but not flying")
        elif self._landed_at is not None and self.t - self._landed_at > landed:
            self._disarm("landed timeout")

    # ------------------------------------------------------------------ helpers
    def _note(self, what: str) -> None:
        self.unsupported[what] += 1
        if self.unsupported[what] == 1:
            log.info("%s: %s (ignored as the firmware does, or not emulated)", self.unit, what)

    def _disarm(self, why: str) -> None:
        self.arming = False
        self._armed_at = None
        self._landed_at = None
        log.info("%s: supervisor disarms: %s", self.unit, why)
        self._send(P.Arm(False))

    def _emergency_stop(self, why: str) -> None:
        self.stream = self._ref = None
        self.emergency_stops += 1
        self.locked = True
        self.arming = False
        log.warning("%s: emergency stop (%s): locked, reboot required", self.unit, why)
        self._send(P.EmergencyStop())

    def _motors_off(self, why: str) -> None:
        self.stream = self._ref = None
        if self.is_flying:
            log.warning("%s: %s while flying: motors off", self.unit, why)
            self._send(P.EmergencyStop())

    def request_arming(self, do_arm: bool) -> bool:
        """``supervisorRequestArming``: True when granted."""
        if do_arm == self.arming:
            return True
        if do_arm and not self.can_arm:
            return False
        if not do_arm and self.is_flying:
            self._motors_off("disarmed")
        if not do_arm:
            self.stream = self._ref = None
        self.arming = bool(do_arm)
        self._armed_at = self.t if do_arm else None
        self._landed_at = None
        self._send(P.Arm(bool(do_arm)))
        return True

    # ------------------------------------------------------------------ packets
    def handle(self, data: bytes, t: float | None = None) -> list[bytes]:
        """Process one CRTP packet (header byte + data) at SITL time ``t``; the replies.

        Returns
        -------
        list of bytes
            The packets the firmware sends back (header byte + data each).
        """
        if t is not None:
            self.t = max(self.t, float(t))
        if not data:
            return []
        h = data[0]
        d = bytes(data[1:])
        if h == 0xFF and not d:  # null packet (link keep-alive / scan probe)
            return [b"\xff"]
        port, ch = split_header(h)
        try:
            handler = _HANDLERS.get(port)
            if handler is None:
                self._note(f"port {port} channel {ch}")
                return []
            return handler(self, ch, d)
        except (struct.error, IndexError, ValueError) as exc:
            self._note(f"malformed packet on port {port} channel {ch}: {exc}")
            return []

    # link port -------------------------------------------------------------
    def _link(self, ch: int, d: bytes) -> list[bytes]:
        if ch == 0:  # echo
            return [bytes([header(PORT_LINK, 0)]) + d]
        if ch == 1:  # source
            return [bytes([header(PORT_LINK, 1)]) + b"Bitcraze Crazyflie".ljust(30, b"\0")]
        if ch == 2:
            return []
        self._note(f"link channel {ch}")
        return []

    # platform port -----------------------------------------------------------
    def _platform(self, ch: int, d: bytes) -> list[bytes]:
        hd = bytes([header(PORT_PLATFORM, ch)])
        if ch == 0:
            cmd = d[0]
            if cmd == 0:  # continuous wave: echoed
                return [hd + d]
            if cmd == 1:  # deprecated arming
                ok = self.request_arming(bool(d[1])) if len(d) >= 2 else False
                return [hd + bytes([1, int(ok), int(self.arming)])]
            if cmd == 2:  # deprecated crash recovery
                return [hd + bytes([2, int(self._recover()), int(not self.crashed)])]
            if cmd == 3:  # user notification: LEDs; empty answer
                return [hd]
            self._note(f"platform command {cmd}")
            return [hd + d]
        if ch == 1:
            cmd = d[0]
            if cmd == 0:
                return [hd + struct.pack("<Bi", 0, PROTOCOL_VERSION)]
            if cmd == 1:
                return [hd + bytes([1]) + FIRMWARE_TAG.encode()[:29]]
            if cmd == 2:
                return [hd + bytes([2]) + DEVICE_TYPE.encode()[:29]]
            return []
        self._note(f"platform channel {ch} (app channel)")
        return []

    def _recover(self) -> bool:
        return not self.crashed and not self.locked

    # log port ----------------------------------------------------------------
    def _log(self, ch: int, d: bytes) -> list[bytes]:
        if ch == 0:
            return self._log_toc(d)
        if ch == 1:
            return self._log_control(d)
        self._note(f"log channel {ch}")
        return []

    def _log_toc(self, d: bytes) -> list[bytes]:
        hd = bytes([header(PORT_LOG, 0)])
        cmd = d[0]
        if cmd == 3:
            return [hd + struct.pack("<BHIBB", 3, len(self.log_toc), self.log_toc_crc,
                                     LOG_MAX_BLOCKS, LOG_MAX_OPS)]
        if cmd == 2:
            (ident,) = struct.unpack_from("<H", d, 1)
            self.toc_item_requests["log"] += 1
            if ident >= len(self.log_toc):
                return [hd + bytes([2])]
            v = self.log_toc[ident]
            return [hd + struct.pack("<BHB", 2, ident, v.type_id) + v.group.encode() + b"\0"
                    + v.name.encode() + b"\0"]
        self._note(f"log TOC command {cmd} (V1 TOC, removed from the firmware)")
        return []

    def _log_control(self, d: bytes) -> list[bytes]:
        cmd = d[0]
        block_id = d[1] if len(d) > 1 else 0
        ret = errno.ENOEXEC
        if cmd == 6:  # create block V2
            if block_id in self._blocks:
                ret = errno.EEXIST
            elif len(self._blocks) >= LOG_MAX_BLOCKS:
                ret = errno.ENOMEM
            else:
                self._blocks[block_id] = _LogBlock()
                ret = self._append(block_id, d[2:])
                if ret not in (0,):
                    pass  # the firmware keeps the (partly filled) block
        elif cmd == 7:
            ret = self._append(block_id, d[2:])
        elif cmd == 2:  # delete
            ret = 0 if self._blocks.pop(block_id, None) is not None else errno.ENOENT
        elif cmd in (3, 8):  # start: period in 10 ms (V1 byte) or ms (V2 u16)
            b = self._blocks.get(block_id)
            if b is None:
                ret = errno.ENOENT
            else:
                period = d[2] * 10 if cmd == 3 else struct.unpack_from("<H", d, 2)[0]
                b.period_ms = int(period)
                b.running = True
                b.single_shot = period == 0
                b.next_due = self.t
                ret = 0
        elif cmd == 4:  # stop
            b = self._blocks.get(block_id)
            if b is None:
                ret = errno.ENOENT
            else:
                b.running = False
                ret = 0
        elif cmd == 5:  # reset
            self._blocks.clear()
            ret = 0
        else:
            self._note(f"log control command {cmd}")
        return [bytes([header(PORT_LOG, 1), cmd, block_id, ret])]

    def _append(self, block_id: int, settings: bytes) -> int:
        b = self._blocks.get(block_id)
        if b is None:
            return errno.ENOENT
        n_ops = sum(len(x.ops) for x in self._blocks.values())
        for k in range(len(settings) // 3):
            log_type, ident = struct.unpack_from("<BH", settings, 3 * k)
            fetch = log_type & 0x0F
            if fetch not in LOG_TYPES:
                return errno.EINVAL
            if b.length() + struct.calcsize(LOG_TYPES[fetch][1]) > LOG_MAX_LEN:
                return errno.E2BIG
            if n_ops >= LOG_MAX_OPS:
                return errno.ENOMEM
            if ident == 0xFFFF:
                self._note("memory-mapped log variable")
                return errno.ENOENT
            if ident >= len(self.log_toc):
                return errno.ENOENT
            b.ops.append((ident, fetch))
            n_ops += 1
        return 0

    def due_log_packets(self, t: float) -> list[bytes]:
        """The log data packets due at SITL time ``t`` (each running block at its period)."""
        self.t = max(self.t, float(t))
        out = []
        # stamped with the time the values were measured (the SITL state's time), so that a
        # late state never goes out with a newer time than it has
        ts = int(round((self.state_t if self.have_state else self.t) * 1000.0)) & 0xFFFFFF
        for block_id, b in self._blocks.items():
            if not b.running or self.t + 1e-9 < b.next_due:
                continue
            payload = bytearray([header(PORT_LOG, 2), block_id, ts & 0xFF, (ts >> 8) & 0xFF,
                                 (ts >> 16) & 0xFF])
            for ident, fetch in b.ops:
                payload += _pack_value(LOG_TYPES[fetch][1], self.log_toc[ident].get(self))
            out.append(bytes(payload))
            if b.single_shot:
                b.running = False
            else:
                period = b.period_ms / 1000.0
                b.next_due += period
                if b.next_due <= self.t:  # fell behind (a pause): no burst
                    b.next_due = self.t + period
        return out

    # param port ----------------------------------------------------------------
    def _param(self, ch: int, d: bytes) -> list[bytes]:
        hd = bytes([header(PORT_PARAM, ch)])
        if ch == 0:
            cmd = d[0]
            if cmd == 3:
                return [hd + struct.pack("<BHI", 3, len(PARAM_TOC), PARAM_TOC_CRC)]
            if cmd == 2:
                (ident,) = struct.unpack_from("<H", d, 1)
                self.toc_item_requests["param"] += 1
                if ident >= len(PARAM_TOC):
                    return [hd + bytes([2])]
                v = PARAM_TOC[ident]
                return [hd + struct.pack("<BHB", 2, ident, v.type_byte) + v.group.encode()
                        + b"\0" + v.name.encode() + b"\0"]
            self._note(f"param TOC command {cmd} (V1 TOC, removed from the firmware)")
            return []
        if ch == 1:  # read
            (ident,) = struct.unpack_from("<H", d, 0)
            if ident >= len(PARAM_TOC):
                return [hd + d[:2] + bytes([errno.ENOENT])]
            v = PARAM_TOC[ident]
            return [hd + d[:2] + b"\0" + _pack_value(v.fmt, self._get(v))]
        if ch == 2:  # write
            (ident,) = struct.unpack_from("<H", d, 0)
            if ident >= len(PARAM_TOC):
                return [hd + d[:2] + bytes([2])]  # PARAM_NOT_FOUND
            v = PARAM_TOC[ident]
            if v.read_only:
                self._note(f"write to read-only parameter {v.group}.{v.name}")
                return []
            (value,) = struct.unpack_from(v.fmt, d, 2)
            self._set(v, value)
            return [hd + d[: 2 + struct.calcsize(v.fmt)]]
        return self._param_misc(hd, d)

    def _param_misc(self, hd: bytes, d: bytes) -> list[bytes]:
        cmd = d[0]
        if cmd == 0:  # set by name
            parts = d[1:].split(b"\0", 2)
            if len(parts) < 3 or not parts[2]:
                return []
            group, name, rest = parts[0].decode(errors="replace"), \
                parts[1].decode(errors="replace"), parts[2]
            key = f"{group}.{name}"
            head = d[: 1 + len(parts[0]) + 1 + len(parts[1]) + 1]
            k = self._param_index.get(key)
            if k is None:
                err = errno.ENOENT
            else:
                v = PARAM_TOC[k]
                if rest[0] != (v.type_byte & 0x0F):
                    err = errno.EINVAL
                elif v.read_only:
                    err = errno.EACCES
                else:
                    (value,) = struct.unpack_from(v.fmt, rest, 1)
                    self._set(v, value)
                    err = 0
            return [hd + head + bytes([err])]
        if len(d) >= 3 and cmd in (2, 7, 3, 4, 5):
            # no parameter here is extended (persistent): ENOENT as for a plain parameter
            return [hd + d[:3] + bytes([errno.ENOENT])]
        if len(d) >= 3 and cmd in (6, 8):
            (ident,) = struct.unpack_from("<H", d, 1)
            if ident >= len(PARAM_TOC) or PARAM_TOC[ident].read_only:
                return [hd + d[:3] + bytes([errno.ENOENT if cmd == 8 else 2])]
            v = PARAM_TOC[ident]
            value = _pack_value(v.fmt, v.default)
            return [hd + d[:3] + (b"\0" + value if cmd == 8 else value)]
        self._note(f"param misc command {cmd}")
        return []

    def _get(self, v: ParamVar) -> float:
        return self.params[f"{v.group}.{v.name}"]

    def _set(self, v: ParamVar, value: float) -> None:
        key = f"{v.group}.{v.name}"
        self.params[key] = value
        if key == "kalman.resetEstimation" and value:
            self._reset_at = self.t
            self.params[key] = 0  # the estimator task clears the flag once reset
        elif key == "stabilizer.stop" and value:
            self._emergency_stop("parameter stabilizer.stop")

    @property
    def group_mask(self) -> int:
        """``hlCommander.groupmask``: groups this unit belongs to (0: none)."""
        return int(self.params["hlCommander.groupmask"]) & 0xFF

    # memory port ---------------------------------------------------------------
    def _mem(self, ch: int, d: bytes) -> list[bytes]:
        if ch == 0:
            hd = bytes([header(PORT_MEM, 0)])
            cmd = d[0]
            if cmd == 1:
                return [hd + bytes([1, 1])]
            if cmd == 2:
                mem_id = d[1]
                if mem_id != TRAJECTORY_MEMORY_ID:
                    return [hd + bytes([2, mem_id])]
                return [hd + struct.pack("<BBBI", 2, mem_id, MEM_TYPE_TRAJ,
                                         TRAJECTORY_MEMORY_BYTES) + bytes(8)]
            self._note(f"memory settings command {cmd}")
            return []
        if ch == 1:  # read
            mem_id, addr, n = struct.unpack_from("<BIB", d, 0)
            hd = bytes([header(PORT_MEM, 1)]) + d[:5]
            if mem_id != TRAJECTORY_MEMORY_ID or addr + n > TRAJECTORY_MEMORY_BYTES:
                return [hd + bytes([errno.EIO])]
            return [hd + b"\0" + bytes(self.memory[addr : addr + n])]
        if ch == 2:  # write
            mem_id, addr = struct.unpack_from("<BI", d, 0)
            chunk = d[5:]
            hd = bytes([header(PORT_MEM, 2)]) + d[:5]
            if mem_id != TRAJECTORY_MEMORY_ID or addr + len(chunk) > TRAJECTORY_MEMORY_BYTES:
                log.info("%s: memory write of %d bytes at %d refused (EIO): past the end of "
                         "the %d-byte trajectory memory", self.unit, len(chunk), addr,
                         TRAJECTORY_MEMORY_BYTES)
                return [hd + bytes([errno.EIO])]
            self.memory[addr : addr + len(chunk)] = chunk
            return [hd + b"\0"]
        self._note(f"memory channel {ch}")
        return []

    # high-level commander ------------------------------------------------------
    def _hl(self, ch: int, d: bytes) -> list[bytes]:
        cmd = d[0]
        body = d[1:]
        ret = self._hl_command(cmd, body)
        reply = (d + b"\0\0\0")[:3]
        return [bytes([header(PORT_HL, ch)]) + reply + bytes([ret & 0xFF])]

    def in_group(self, mask: int) -> bool:
        """``isInGroup``: mask 0 addresses everyone, else a common bit is needed."""
        return mask == 0 or (mask & self.group_mask) != 0

    def _hl_command(self, cmd: int, b: bytes) -> int:
        blocked = not self.can_fly
        if cmd == 0:  # set group mask (deprecated in favour of the parameter)
            self.params["hlCommander.groupmask"] = b[0]
            return 0
        if cmd == 6:
            tid, loc, typ, offset, n = struct.unpack_from("<BBBIB", b, 0)
            if tid >= NUM_TRAJECTORY_DEFINITIONS:
                return errno.ENOEXEC
            self.definitions[tid] = TrajectoryDefinition(loc, typ, offset, n)
            return 0
        if cmd == 3:  # stop: the planner stops and the motors go off
            if self.in_group(b[0]):
                self._motors_off("high-level stop")
                self._hl_started = False
            return 0
        if cmd in (1, 2, 7, 8, 9, 10, 4, 12, 5, 13, 11) and blocked:
            return errno.EBUSY
        if cmd in (1, 2, 7, 8, 9, 10, 4, 12, 5, 13) and self.priority > PRIORITY_HIGHLEVEL:
            # the planner plans, but its setpoints rank below the streamed ones: no effect
            # until notifySetpointsStop
            self._note("high-level command while streamed setpoints have priority (no effect "
                       "until notifySetpointsStop)")
            return 0
        if cmd in (1, 2):  # deprecated takeoff/land
            g, height, duration = struct.unpack_from("<Bff", b, 0)
            return self._vertical(cmd == 1, g, height, duration)
        if cmd in (7, 8):
            g, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", b, 0)
            if not use_current and abs(yaw - self.yaw) > 1e-3:
                self._note("take-off/land with a new yaw (the yaw is kept)")
            return self._vertical(cmd == 7, g, height, duration)
        if cmd in (9, 10):
            g, height, relative, velocity, yaw, use_current = struct.unpack_from("<Bf?ff?", b, 0)
            target = self.position[2] + height if relative else height
            if velocity <= 0:
                return errno.EINVAL
            duration = max(abs(target - self.position[2]) / velocity, 0.1)
            return self._vertical(cmd == 9, g, target, duration)
        if cmd in (4, 12):
            if cmd == 4:
                g, relative, x, y, z, yaw, duration = struct.unpack_from("<BBfffff", b, 0)
                linear = 0
            else:
                g, relative, linear, x, y, z, yaw, duration = struct.unpack_from(
                    "<BBBfffff", b, 0)
            if not self.in_group(g):
                return 0
            if linear:
                self._note("linear go-to (flown as a smooth one)")
            if not (duration > 0 and all(map(math.isfinite, (x, y, z, yaw, duration)))):
                return errno.EINVAL
            self._send(P.GoTo(x, y, z, yaw, duration, bool(relative)))
            self._hl_took_over()
            return 0
        if cmd in (5, 13):
            if cmd == 5:
                g, relative, reversed_, tid, scale = struct.unpack_from("<BBBBf", b, 0)
                rel_yaw = 0
            else:
                g, relative, rel_yaw, reversed_, tid, scale = struct.unpack_from(
                    "<BBBBBf", b, 0)
            if not self.in_group(g):
                return 0
            if rel_yaw:
                self._note("relative yaw on start-trajectory (not emulated)")
            return self._start(tid, scale, bool(relative), bool(reversed_))
        if cmd == 11:
            self._note("spiral (not emulated): refused")
            return errno.ENOEXEC
        self._note(f"high-level command {cmd}")
        return errno.ENOEXEC

    def _hl_took_over(self) -> None:
        """The high-level planner's setpoints fly from now on (the streamed one is gone)."""
        self._hl_started = True
        self.stream = self._ref = None
        self.level_out = False

    def _vertical(self, up: bool, group: int, height: float, duration: float) -> int:
        if not self.in_group(group):
            return 0
        if not (duration > 0 and math.isfinite(height) and math.isfinite(duration)):
            return errno.EINVAL
        self._send(P.Takeoff(height, duration) if up else P.Land(duration, height))
        self._hl_took_over()
        return 0

    def _start(self, tid: int, scale: float, relative: bool, reverse: bool) -> int:
        if tid >= NUM_TRAJECTORY_DEFINITIONS:
            return 0
        desc = self.definitions.get(tid)
        if desc is None or desc.location != 1:
            self._note("start of an undefined trajectory (nothing happens)")
            return 0
        if desc.type != 0:
            self._note("compressed trajectory (not emulated): refused")
            return errno.ENOEXEC
        end = desc.offset + PIECE_BYTES * desc.n_pieces
        if desc.n_pieces < 1 or end > TRAJECTORY_MEMORY_BYTES or desc.n_pieces > P.MAX_PIECES:
            self._note("trajectory definition outside the memory: refused")
            return errno.ENOEXEC
        raw = bytes(self.memory[desc.offset : end])
        rows = np.frombuffer(raw, dtype="<f4").reshape(desc.n_pieces, 33).astype(float)
        if not np.all(np.isfinite(rows)) or np.any(rows[:, 32] <= 0):
            self._note("trajectory with non-finite values or a duration <= 0: refused")
            return errno.EINVAL
        if not (scale > 0 and math.isfinite(scale)):
            return errno.EINVAL
        sid = tid % self._sitl_ids
        self._send(P.UploadTrajectory(sid, 0, rows))
        # the firmware starts at the time it handles the packet: pass that SITL time, so that
        # the way to the SITL does not delay the start (a past start time is caught up)
        self._send(P.StartTrajectory(sid, float(scale), relative, max(self.t, 0.0), reverse))
        self.started.append(StartedTrajectory(tid, desc.offset, desc.n_pieces, rows, self.t))
        self._hl_took_over()
        return 0

    # supervisor port -------------------------------------------------------------
    def _supervisor(self, ch: int, d: bytes) -> list[bytes]:
        if not d:
            return []
        cmd = d[0]
        if ch == 0:
            hd = bytes([header(PORT_SUPERVISOR, 0), 0x80 | cmd])
            bits = self.supervisor_bits()
            if cmd == 0x0C:
                return [hd + struct.pack("<H", bits)]
            if 1 <= cmd <= 11:
                return [hd + bytes([(bits >> (cmd - 1)) & 1])]
            return []
        if ch == 1:
            hd = bytes([header(PORT_SUPERVISOR, 1), 0x80 | cmd])
            if cmd == 1:
                ok = self.request_arming(bool(d[1]) if len(d) > 1 else False)
                return [hd + bytes([int(ok), int(self.arming)])]
            if cmd == 2:
                return [hd + bytes([int(self._recover()), int(not self.crashed)])]
            if cmd == 3:
                self._emergency_stop("supervisor emergency stop")
                return []
            if cmd == 4:
                self._estop_watchdog = self.t
                return []
        self._note(f"supervisor channel {ch} command {cmd}")
        return []

    # localization -------------------------------------------------------------------
    def _localization(self, ch: int, d: bytes) -> list[bytes]:
        if ch == 1 and d:
            if d[0] == 3:
                self._emergency_stop("localization emergency stop")
                return []
            if d[0] == 4:
                self._estop_watchdog = self.t
                return []
            self._note(f"localization packet type {d[0]}")
            return []
        self._note("external position (the SITL measures the position itself)")
        return []

    # setpoints ----------------------------------------------------------------------
    def _setpoint(self, ch: int, d: bytes) -> list[bytes]:
        if ch == 0 and len(d) >= 14:
            _, _, _, thrust = struct.unpack_from("<fffH", d, 0)
            if thrust == 0:
                self._take_priority()
                self._motors_off("zero-thrust setpoint")
                return []
        self._note("low-level attitude setpoint (not emulated)")
        return []

    def _generic(self, ch: int, d: bytes) -> list[bytes]:
        if not d:
            return []
        if ch == 1:
            if d[0] == SP.META_NOTIFY_SETPOINTS_STOP:
                self.notify_setpoints_stop()
            else:
                self._note(f"generic commander meta command {d[0]}")
            return []
        if ch != 0:
            self._note(f"generic commander channel {ch}")
            return []
        if d[0] == SP.STOP:  # stop setpoint
            self._take_priority()
            self._motors_off("stop setpoint")
            return []
        sp = SP.decode(d)
        if sp is None:
            self._note(f"streaming setpoint type {d[0]} (attitude or thrust: not emulated)")
            return []
        self.stream_setpoint(sp)
        return []

    # streaming setpoints (commander.c, crtp_commander.c, supervisor.c) ----------------
    def _take_priority(self) -> None:
        """A streamed setpoint takes over: the high-level planner stops (forgets its plan)."""
        self.priority = PRIORITY_CRTP
        self._hl_started = False

    def stream_setpoint(self, sp: SP.StreamSetpoint) -> None:
        """Take one streamed setpoint (what a generic-commander packet carries) at ``self.t``.

        It preempts the high-level commander; a vehicle on the ground that may fly takes off
        towards it (the motors start with the first setpoint); a locked or crashed one ignores
        it, as do the motors of a disarmed one.
        """
        if self.locked or self.crashed or not self.arming:
            self._note("streamed setpoint while the supervisor does not allow flight (no "
                       "effect)")
            return
        self._take_priority()
        previous = self._ref if self.stream is not None and not self.level_out else None
        self.stream = sp
        self.level_out = False
        self._ref = SP.start(sp, previous, np.asarray(self.position), self.yaw)
        self._stream_rx_t = self.t
        self._send_ref()

    def notify_setpoints_stop(self) -> None:
        """``commanderRelaxPriority``: high-level commands fly again, from where the vehicle
        is. The last streamed setpoint stays the setpoint until one comes (its age runs on:
        the watchdog levels the vehicle out after 0.5 s and stops it after 2 s)."""
        self.priority = PRIORITY_HIGHLEVEL

    def _send_ref(self) -> None:
        ref = self._ref
        if ref is None:
            return
        self._ref_t = self.t
        self._send(P.Setpoint(tuple(float(v) for v in ref.pos),
                              tuple(float(v) for v in ref.vel),
                              tuple(float(v) for v in ref.acc), float(ref.yaw)))

    def _stream_tick(self) -> None:
        """The commander watchdog, and the velocity modes' reference advanced in time."""
        sp, ref = self.stream, self._ref
        if sp is None or ref is None:
            return
        age = self.t - self._stream_rx_t
        if age > WDT_SHUTDOWN_S:
            self.stream = self._ref = None
            if self.is_flying:
                self._emergency_stop(f"commander watchdog: no setpoint for {WDT_SHUTDOWN_S:g} "
                                     "s (free fall)")
            return
        if age > WDT_LEVEL_OUT_S:
            if not self.level_out and self.is_flying:
                # the firmware levels out (attitude 0) and sinks; the SITL holds where the
                # vehicle is, a deviation that keeps its position (log says so)
                self.level_out = True
                log.info("%s: commander watchdog: no setpoint for %g s, levelling out", self.unit,
                         WDT_LEVEL_OUT_S)
                self._ref = SP.Reference(np.asarray(self.position, float), np.zeros(3),
                                         np.zeros(3), self.yaw)
                self._send_ref()
            return
        if sp.integrates and self.t - self._ref_t >= STREAM_RESEND_S - 1e-9:
            self._ref = SP.advance(sp, ref, self.t - self._ref_t)
            self._send_ref()

    def _auto_arm(self) -> None:
        if self.auto_arming and not self.arming and self.can_arm:
            self.arming = True
            self._armed_at = self.t
            self._landed_at = None
            log.info("%s: supervisor arms by itself (pre-flight checks passed)", self.unit)
            self._send(P.Arm(True))

    def _console(self, ch: int, d: bytes) -> list[bytes]:
        self._note("console packet")
        return []


def _pack_value(fmt: str, value: float) -> bytes:
    if fmt in ("<f", "<d", "<e"):
        return struct.pack(fmt, float(value))
    size = struct.calcsize(fmt)
    signed = fmt[1].islower()
    lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else \
        (0, (1 << (8 * size)) - 1)
    v = float(value)
    iv = int(v) if math.isfinite(v) else 0
    return struct.pack(fmt, max(lo, min(hi, iv)))


_HANDLERS: dict[int, Callable[[CrazyflieFirmware, int, bytes], list[bytes]]] = {
    PORT_CONSOLE: CrazyflieFirmware._console,
    PORT_PARAM: CrazyflieFirmware._param,
    PORT_SETPOINT: CrazyflieFirmware._setpoint,
    PORT_MEM: CrazyflieFirmware._mem,
    PORT_LOG: CrazyflieFirmware._log,
    PORT_LOC: CrazyflieFirmware._localization,
    PORT_GENERIC: CrazyflieFirmware._generic,
    PORT_HL: CrazyflieFirmware._hl,
    PORT_SUPERVISOR: CrazyflieFirmware._supervisor,
    PORT_PLATFORM: CrazyflieFirmware._platform,
    PORT_LINK: CrazyflieFirmware._link,
}
