"""MAVLink endpoints for the SITL: one emulated PX4-like vehicle per unit, bridged onto Zenoh.

The SITL server speaks only the Zenoh wire protocol (:mod:`sim_backend.protocol`). A
:class:`MavlinkBridge` connects to it as a Zenoh peer and opens, for unit ``k`` of the swarm
file, a UDP socket on ``127.0.0.1:(base_port + k)`` (14560, 14561, ...). Each socket is one
vehicle with system id ``k + 1``, component 1 (the autopilot), speaking MAVLink 2 through
pymavlink (``pymavlink.dialects.v20.common``):

Sent by the vehicle (streams, each rate changeable with ``SET_MESSAGE_INTERVAL``; see
:meth:`MavlinkBridge.default_periods`)
    ``HEARTBEAT`` (1 Hz; quadrotor, PX4 autopilot, armed flag, PX4 custom mode, STANDBY /
    ACTIVE / CRITICAL), ``LOCAL_POSITION_NED`` (``telemetry_hz``, default 50 Hz;
    ``time_boot_ms`` is the SITL clock; its origin is the world origin), at ``status_hz``
    (5 Hz) ``GLOBAL_POSITION_INT``, ``ATTITUDE``, ``EXTENDED_SYS_STATE`` (landed state),
    ``ESC_INFO`` (see
    below), ``SERVO_OUTPUT_RAW`` (rigid physics) and the simulator's ``NAMED_VALUE_INT`` body /
    flags and ``NAMED_VALUE_FLOAT`` cm; ``SYS_STATUS`` (1 Hz; every sensor, controller, the
    battery and the pre-arm check present, enabled and healthy unless a fault says
    otherwise, so that MAVSDK's ``health_all_ok`` holds), ``BATTERY_STATUS``,
    ``GPS_RAW_INT`` (3D fix, 12 satellites), ``ALTITUDE``, ``VFR_HUD`` (1 Hz each),
    ``HOME_POSITION`` (0.5 Hz and at once when it moves: where the vehicle was first seen or
    last armed on the ground, or ``DO_SET_HOME``). The geodetic positions map the world ENU
    frame onto the Earth about the swarm's ``mavlink.home``
    (:mod:`transformars.vehicle_links.geodetic`). Answers: ``COMMAND_ACK``, ``PARAM_VALUE``,
    ``TIMESYNC``, ``AUTOPILOT_VERSION`` (on request); ``STATUSTEXT`` (fail-safes, refusals'
    reasons, SITL events as ``sim:<kind> <units>: <text>``), one per text, in MAVLink 2 chunks
    with a non-zero id only when longer than 50 bytes.
Accepted
    ``HEARTBEAT`` from the ground station; ``COMMAND_LONG`` and ``COMMAND_INT`` (every one
    answered by exactly one ``COMMAND_ACK``: ACCEPTED, DENIED, TEMPORARILY_REJECTED,
    UNSUPPORTED or, for a handler that raised, FAILED, each refusal with its reason in a
    STATUSTEXT; NaN in a parameter means "not given", as MAVLink allows for unused ones):
    ``COMPONENT_ARM_DISARM`` (21196 in
    param2 with param1 = 0 is the in-flight kill, mapped to the SITL's emergency stop),
    ``NAV_TAKEOFF`` (param7 as PX4 reads it: an AMSL altitude, m, or above home from a
    COMMAND_INT in a relative frame; NaN: ``MIS_TAKEOFF_ALT`` above home; climb at
    ``MPC_TKO_SPEED``), ``NAV_LAND`` (param7: the ground's AMSL altitude, NaN for the unit's
    start height; descent at ``MPC_LAND_SPEED``), ``DO_SET_MODE`` (PX4 custom main / sub
    mode: offboard, hold, land, position, mission, return), ``SET_MESSAGE_INTERVAL``
    (param1 message id, param2 interval us, -1 off, 0 default), ``REQUEST_MESSAGE`` (any
    streamed message, ``AUTOPILOT_VERSION``),
    ``GET_HOME_POSITION``, ``REQUEST_AUTOPILOT_CAPABILITIES``, ``DO_SET_HOME`` (param1 1: here;
    else latitude, longitude, altitude), ``DO_REPOSITION`` (fly to a latitude, longitude,
    altitude, then hold), ``MISSION_START``, ``NAV_RETURN_TO_LAUNCH``, the mission protocol
    (:mod:`sim_backend.mavlink.mission`), the simulator's dock command
    (:data:`~transformars.vehicle_links.mavlink.CMD_SIM_DOCK`) and fault injection
    (:data:`~transformars.vehicle_links.mavlink.CMD_SIM_FAULT`, mapped to the
    SITL's :class:`~sim_backend.protocol.InjectFault`; UNSUPPORTED with
    ``fault_injection=False``, as on a real vehicle);
    ``SET_MODE``; ``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_LOCAL_NED`` (position,
    velocity, acceleration and yaw, each honouring its ``type_mask`` bits);
    ``PARAM_SET``, ``PARAM_REQUEST_READ``, ``PARAM_REQUEST_LIST`` for
    :data:`~transformars.vehicle_links.mavlink.PX4_PARAMS` (a parameter the vehicle lacks is
    answered as PX4 answers it: the STATUSTEXT ``[pm] unknown param: NAME``, no
    PARAM_VALUE); ``TIMESYNC``. Anything else is counted.
    Unknown commands are answered ``MAV_RESULT_UNSUPPORTED``, as an autopilot does. A
    retransmitted ``COMMAND_LONG`` (``confirmation`` > 0, same parameters within 3 s) is
    answered with the first copy's result and not carried out twice.

Commands become :mod:`sim_backend.protocol` messages on the unit's ``cmd`` key (NED converted to
ENU: ``x_enu = y_ned, y_enu = x_ned, z_enu = -z_ned``, ``yaw_enu = pi/2 - yaw_ned``); the
vehicle's ``COMMAND_ACK`` carries the SITL's :class:`~sim_backend.protocol.Ack` (ACCEPTED or
DENIED). Telemetry comes from the SITL's state batches.

PX4's offboard rules are emulated: switching to offboard is refused (TEMPORARILY_REJECTED)
unless a setpoint arrived within ``COM_OF_LOSS_T``; setpoints outside offboard are remembered
but not flown; in offboard, no setpoint for ``COM_OF_LOSS_T`` (1 s) switches to hold, and
``SIM_FS_HOLD_T`` (1 s) later to land (as ``COM_OBL_RC_ACT`` hold followed by a landing); no
ground-station heartbeat for ``COM_DL_LOSS_T`` (3 s) while airborne lands. A landed vehicle
disarms after ``COM_DISARM_LAND``.

Fault injection (seeded, reproducible): ``latency_s`` delays every datagram in both directions;
``loss`` drops each datagram in either direction with that probability; ``silent_units`` maps a
unit to the SITL time from which its endpoint neither sends nor hears anything (the emulated
vehicle then fails safe on its own, since no setpoint reaches it). When the SITL stops
publishing for 1 s the endpoints stop sending telemetry (a dead vehicle is silent).

Fault telemetry (``fault_telemetry``): the endpoints learn which rotors of which unit failed
from the SITL's fault events (their ``rotor_mask``; the text, ``"u: rotors 0, 1 failed; ..."``,
``"u: whole unit failed; ..."``, only for an event without one; a ``FAULTY`` flag that rises
without a readable event fails all four, the conservative reading) and from the swarm file's
declared faults. With ``"esc"`` or ``"both"`` every vehicle streams ``ESC_INFO`` (index 0,
count 4, at ``status_hz``) with
``ESC_FAILURE_GENERIC`` in ``failure_flags`` for the ESCs of its failed rotors (model rotor
``k`` is PX4 ESC ``PX4_QUAD_X_MOTOR_OF_ROTOR[k]``, array index that minus 1; a whole-unit fault
flags all four), and ``SYS_STATUS`` reports ``MAV_SYS_STATUS_SENSOR_PROPULSION`` present and
enabled, unhealthy once a rotor failed. ``"esc"`` is what a real PX4 vehicle sends: no
``sim:fault`` STATUSTEXT, and the ``FAULTY`` bit cleared in the simulator's flags. ``"sim"``
sends the simulator's messages only (no ESC_INFO; SYS_STATUS as before).

The bridge publishes the flight side's :class:`~sim_backend.protocol.FlightHeartbeat` to the
SITL at 20 Hz while it runs, so the SITL's own watchdog lands the units if the bridge dies.

One thread serves every endpoint (``selectors`` over the sockets); Zenoh callbacks only queue
what they receive.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import os
import queue
import random
import selectors
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_backend import protocol as P
from sim_backend.complaints import Complaints
from sim_backend.mavlink import px4_messages as X
from sim_backend.mavlink.mission import Leg, MissionServer, mission_legs, rtl_legs
from sim_backend.ready import SitlKind
from transformars.rotor_numbering import motor_of_rotor
from transformars.vehicle_links import esc_info as E
from transformars.vehicle_links import mavlink as C
from transformars.vehicle_links.geodetic import geodetic_to_enu, home_problem
from transformars.vehicle_links.signing import KEY_BYTES

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["BridgeOptions", "MavlinkBridge", "run_mavlink_bridge", "BridgeStats", "remote_port"]

log = logging.getLogger("sim_backend.mavlink")

M = mavlink2
_SIM_DEAD_S = 1.0

MAX_DATAGRAM_BYTES = 2048
"""Largest datagram parsed (a MAVLink 2 frame is at most 280 bytes; a few per datagram)."""

OWNER_TIMEOUT_S = 3.0
"""A vehicle answers the address that spoke to it first (its owner) until that has been
silent this long (wall s; a ground station sends a heartbeat every second); datagrams from
other addresses meanwhile are parsed apart (the owner's parse stream stays clean) and
dropped, counted (``foreign``), unless they come from the owner's own MAVLink system id (the
ground station reconnected from a new port), so that a stray sender never takes the ground
station's telemetry away."""
_IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
_FORCE_KILL = 21196
_GLOBAL_FRAMES = frozenset((0, 3, 5, 6, 10, 11))  # MAV_FRAME_GLOBAL*, x/y are deg * 1e7
_RELATIVE_FRAMES = frozenset((3, 6))  # MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT): z above home
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY
            | M.MAV_SYS_STATUS_PREARM_CHECK)
"""SYS_STATUS sensors present, enabled and (unless a fault says otherwise) healthy: the
simulated IMU, magnetometer, barometer, GPS and position estimate, PX4's controllers, the
battery and the pre-arm checks (what MAVSDK's ``health_all_ok`` reads)."""
_FAULT_TEXT_WAIT_S = 0.5
"""A FAULTY flag with no readable fault event after this much SITL time fails every ESC (the
SITL's clock, not the wall clock: an endpoints process the machine did not schedule for a
while has not waited for the event, it has not read it yet)."""


@dataclass(frozen=True)
class BridgeOptions:
    """Options of the MAVLink endpoints.

    Attributes
    ----------
    base_port : int
        UDP port of the first unit (unit k: base_port + k), on ``host``.
    host : str
        Address the sockets bind to (loopback unless asked).
    latency_s : float
        One-way delay added to every datagram, s (wall clock).
    loss : float
        Probability of dropping a datagram, each direction (0 .. 1).
    seed : int
        Seed of the loss draws.
    silent_units : mapping of str to float
        Unit id -> SITL time (s) from which its endpoint is silent (for good).
    telemetry_hz : float
        LOCAL_POSITION_NED rate per unit, Hz (wall clock).
    status_hz : float
        Rate of ATTITUDE, EXTENDED_SYS_STATE and the body values, Hz.
    heartbeat_hz : float
        Vehicle HEARTBEAT rate, Hz (PX4: 1).
    remote_base_port : int or None
        If set, vehicle k sends to ``127.0.0.1:(remote_base_port + k)`` until a ground station
        talks to it (so that a ``udpin:`` ground station hears it first, as PX4 SITL does).
    params : mapping of str to float
        Overrides of :data:`~transformars.vehicle_links.mavlink.PX4_PARAMS`.
    tcp : bool
        Also listen on TCP ``host:(base_port + k)`` for ``tcp:`` ground stations (latency
        applies to TCP too; loss does not, TCP resends).
    fault_telemetry : str
        ``"both"`` (default), ``"sim"`` or ``"esc"`` (see the module docstring).
    fault_injection : bool
        Accept the simulator's fault-injection command (False: answer UNSUPPORTED, as a real
        vehicle does).
    home : tuple of float or None
        ``(lat_deg, lon_deg, alt_m)`` of the world origin (None: the swarm file's
        ``mavlink.home``).
    px4_remote_ports : bool
        PX4 SITL's remote ports: vehicle k sends to ``remote_base_port + min(k, 9)`` (PX4
        gives the 11th vehicle on the same port as the 10th) instead of ``+ k``.
    signing_key : bytes or None
        The swarm's 32-byte MAVLink 2 signing key (None: unsigned links): every message the
        vehicles send is signed, and an unsigned or badly signed message received (a
        ``RADIO_STATUS`` of a local radio excepted, as the MAVLink signing guide allows)
        is dropped and counted (:class:`BridgeStats` ``unsigned``, ``bad_signature``,
        SYS_STATUS ``errors_count1``, the log).
    """

    base_port: int = C.DEFAULT_BASE_PORT
    host: str = "127.0.0.1"
    latency_s: float = 0.0
    loss: float = 0.0
    seed: int = 0
    silent_units: Mapping[str, float] = field(default_factory=dict)
    telemetry_hz: float = 50.0
    status_hz: float = 5.0
    heartbeat_hz: float = 1.0
    remote_base_port: int | None = None
    params: Mapping[str, float] = field(default_factory=dict)
    tcp: bool = False
    fault_telemetry: str = "both"
    fault_injection: bool = True
    home: tuple[float, float, float] | None = None
    px4_remote_ports: bool = False
    signing_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.signing_key is not None and len(self.signing_key) != KEY_BYTES:
            raise ValueError(f"a signing key is {KEY_BYTES} bytes, got {len(self.signing_key)}")
        if self.home is not None and home_problem(tuple(self.home)):
            raise ValueError(f"home: {home_problem(tuple(self.home))}")
        if self.fault_telemetry not in C.FAULT_TELEMETRY:
            raise ValueError(f"fault_telemetry must be one of {', '.join(C.FAULT_TELEMETRY)}, "
                             f"not {self.fault_telemetry!r}")
        if not (0.0 <= self.loss < 1.0):
            raise ValueError(f"loss must be in [0, 1), got {self.loss}")
        if not (self.latency_s >= 0.0 and math.isfinite(self.latency_s)):
            raise ValueError(f"latency must be >= 0 s, got {self.latency_s}")
        if min(self.telemetry_hz, self.status_hz, self.heartbeat_hz) <= 0:
            raise ValueError("rates must be > 0 Hz")
        if not 0 < self.base_port < 65536:
            raise ValueError(f"bad base port {self.base_port}")
        unknown = set(self.params) - set(C.PX4_PARAMS)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)}")


@dataclass
class BridgeStats:
    """Counters of one endpoint (read them from :attr:`MavlinkBridge.stats`)."""

    rx: int = 0
    tx: int = 0
    rx_dropped: int = 0
    tx_dropped: int = 0
    setpoints: int = 0
    setpoints_flown: int = 0
    commands: int = 0
    unhandled: int = 0
    bad_frame: int = 0
    duplicates: int = 0
    foreign: int = 0  # datagrams from an address other than the vehicle's owner, dropped
    oversized: int = 0  # datagrams over MAX_DATAGRAM_BYTES, dropped unparsed
    failed: int = 0  # commands whose handling raised (answered MAV_RESULT_FAILED)
    unsigned: int = 0  # unsigned messages refused (signing on)
    bad_signature: int = 0  # messages with a wrong signature (key, or a replayed timestamp)


class _Writer:
    """File-like sink for pymavlink: each packed message becomes one datagram."""

    def __init__(self, bridge: MavlinkBridge, veh: _Vehicle) -> None:
        self.bridge, self.veh = bridge, veh

    def write(self, buf: bytes) -> None:
        self.bridge._send_datagram(self.veh, bytes(buf))


@dataclass
class _Vehicle:
    index: int
    uid: str
    sock: socket.socket
    mav: Any = None
    peer: tuple[str, int] | None = None
    peer_heard: float = -1e9  # monotonic time the owner (peer) was last heard
    peer_sysid: int | None = None  # MAVLink system id of the owner
    foreign_mav: Any = None  # parser of datagrams from other addresses
    stats: BridgeStats = field(default_factory=BridgeStats)
    mode: str = "hold"
    armed: bool = False
    airborne: bool = False
    sitl_mode: int = 0
    flags: int = 0
    state: P.State | None = None
    home_z: float | None = None
    last_gcs_hb: float | None = None
    last_sp: float | None = None
    last_sp_msg: Any = None
    failsafe: str = ""  # "", "hold", "land"
    landing: bool = False  # a landing the vehicle was told (or chose) to make is under way
    failsafe_since: float = 0.0
    landed_since: float | None = None
    params: dict[str, float] = field(default_factory=dict)
    silent_at: float | None = None
    silent: bool = False
    tcp_listen: socket.socket | None = None
    tcp_clients: dict[socket.socket, Any] = field(default_factory=dict)
    last_cmds: dict[tuple[int, int, int], list] = field(default_factory=dict)
    failed_rotors: set[int] = field(default_factory=set)
    faulty_since: float | None = None  # FAULTY rose with no rotor set known yet (SITL time)
    declared_faulty: bool = False  # the swarm file declares a fault or a degraded rotor
    esc_counter: int = 0
    home_enu: tuple[float, float, float] | None = None  # the vehicle's home, world ENU m
    periods: dict[int, float] = field(default_factory=dict)  # stream msgid -> period s (0 off)
    mission: MissionServer = field(default_factory=lambda: MissionServer(M))
    auto: list[Leg] = field(default_factory=list)  # legs left of a mission or a return
    auto_issued: bool = False  # the first leg's command was sent to the SITL
    mission_done: bool = False  # the mission's last item was reached
    due: dict[int, float] = field(default_factory=dict)  # stream msgid -> next send (wall)


class MavlinkBridge:
    """The MAVLink endpoints of one swarm, bridged to a SITL over Zenoh.

    Parameters
    ----------
    swarm : transformars.model.Swarm
        The swarm file the SITL serves (unit order gives the ports).
    zenoh_endpoint : str or sequence of str
        The SITL's Zenoh endpoint(s) to connect to, e.g. ``tcp/127.0.0.1:7447``.
    options : BridgeOptions
    swarm_key : str or None
        The swarm's key chunk (default: the swarm's name, as the SITL uses it).
    zenoh_config : str or None
        A Zenoh JSON5 configuration file to start from.

    Use :meth:`start` / :meth:`stop` (or ``with``); :meth:`run` serves in the calling thread.
    """

    def __init__(self, swarm: Any, zenoh_endpoint: str | Sequence[str],
                 options: BridgeOptions | None = None, *, swarm_key: str | None = None,
                 zenoh_config: str | None = None) -> None:
        self.swarm = swarm
        self.options = o = options or BridgeOptions()
        self.ids: tuple[str, ...] = tuple(swarm.ids)
        self.name = P.validate_name(swarm_key or swarm.name, "swarm name")
        self._index = {u: k for k, u in enumerate(self.ids)}
        bad = [u for u in o.silent_units if u not in self._index]
        if bad:
            raise ValueError(f"unknown unit(s) to silence: {', '.join(bad)}")
        eps = [zenoh_endpoint] if isinstance(zenoh_endpoint, str) else list(zenoh_endpoint)
        self._endpoints = tuple(eps)
        self._zenoh_config = zenoh_config
        self._rng = random.Random(o.seed)
        self._complaints = Complaints(burst=5, period_s=1.0)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._heap: list[tuple[float, int, str, _Vehicle, bytes, Any]] = []
        self._order = itertools.count()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._seq = 0
        self._text_id = 0
        self._warned_speed = False
        self._pending: dict[int, tuple[_Vehicle, int, int, int]] = {}
        self._next_due = 0.0  # monotonic s when the next stream of any vehicle is due
        self._sel = selectors.DefaultSelector()
        self.sim_t = -1.0
        self._sim_heard = 0.0
        self.sim_alive = False
        self.ready = threading.Event()
        self.vehicles: list[_Vehicle] = []
        self.error: BaseException | None = None
        self.n_rotors = int(swarm.unit_type.n_rotors)
        self.esc_numbering: tuple[int, ...] = C.PX4_QUAD_X_MOTOR_OF_ROTOR \
            if self.n_rotors == 4 else tuple(range(1, self.n_rotors + 1))
        """PX4 ESC number (1-based) of each model rotor."""
        self.origin_geo: tuple[float, float, float] = tuple(
            o.home if o.home is not None else swarm.mavlink.home)
        """(lat_deg, lon_deg, alt_m) of the world origin: the local NED origin's place."""
        ut = swarm.unit_type
        self.hover_throttle = min(100, int(round(
            100.0 * ut.mass * ut.gravity / (ut.n_rotors * ut.max_rotor_thrust))))
        """VFR_HUD throttle of a hovering unit (point physics), %: weight over full thrust."""
        self._senders = {
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._send_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_global,
            M.MAVLINK_MSG_ID_ATTITUDE: self._send_attitude,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._send_actuator_outputs,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_ext_state,
            M.MAVLINK_MSG_ID_NAMED_VALUE_INT: self._send_sim_values,
            E.ESC_INFO_ID: self._send_esc_info,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._send_gps,
            M.MAVLINK_MSG_ID_ALTITUDE: self._send_altitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self._send_vfr_hud,
            M.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._send_battery,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._send_home,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._send_mission_current,
        }
        """The streamed messages, in sending order (each also on REQUEST_MESSAGE)."""

    # ------------------------------------------------------------------ life cycle
    @property
    def ports(self) -> tuple[int, ...]:
        """The UDP port of each unit, in swarm-file order."""
        return tuple(self.options.base_port + k for k in range(len(self.ids)))

    def default_periods(self) -> dict[int, float]:
        """Period (s) of each streamed message by id before any SET_MESSAGE_INTERVAL:
        LOCAL_POSITION_NED at ``telemetry_hz``; GLOBAL_POSITION_INT, ATTITUDE,
        EXTENDED_SYS_STATE, the simulator's named values, ESC_INFO (not in ``sim`` fault
        telemetry) and SERVO_OUTPUT_RAW (rigid physics only) at ``status_hz``; HEARTBEAT at
        ``heartbeat_hz``; SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT, ALTITUDE, VFR_HUD and
        MISSION_CURRENT at 1 Hz (a ground station's map and instruments; each costs both
        sides a message per vehicle); HOME_POSITION at 0.5 Hz (and at once when it
        changes)."""
        o = self.options
        tel, st = 1.0 / o.telemetry_hz, 1.0 / o.status_hz
        out = {mid: st for mid in self._senders}
        out[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] = tel
        out[M.MAVLINK_MSG_ID_HEARTBEAT] = 1.0 / o.heartbeat_hz
        for mid in (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_BATTERY_STATUS,
                    M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_ALTITUDE,
                    M.MAVLINK_MSG_ID_VFR_HUD):
            out[mid] = 1.0
        out[M.MAVLINK_MSG_ID_HOME_POSITION] = 2.0
        out[M.MAVLINK_MSG_ID_MISSION_CURRENT] = 1.0
        if o.fault_telemetry == "sim":
            out[E.ESC_INFO_ID] = 0.0
        return out

    @property
    def stats(self) -> dict[str, BridgeStats]:
        """Counters per unit (live objects)."""
        return {v.uid: v.stats for v in self.vehicles}

    def open(self) -> None:
        """Bind the sockets and open the Zenoh session (raises OSError if a port is taken)."""
        import zenoh

        from sim_backend.server import zenoh_config

        o = self.options
        self.vehicles = []
        try:
            for k, uid in enumerate(self.ids):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    s.bind((o.host, o.base_port + k))
                except OSError as exc:
                    s.close()
                    raise OSError(exc.errno, f"cannot open the MAVLink endpoint of {uid} on "
                                  f"{o.host}:{o.base_port + k}: {exc.strerror}") from None
                s.setblocking(False)
                v = _Vehicle(k, uid, s, params={**C.PX4_PARAMS, **o.params},
                             silent_at=o.silent_units.get(uid), periods=self.default_periods())
                unit = self.swarm.units[k]
                v.failed_rotors = {r for r, e in enumerate(unit.efficiency) if e <= 0.0}
                if unit.fault == "unit":
                    v.failed_rotors = set(range(self.n_rotors))
                v.declared_faulty = bool(unit.faulty)
                if o.remote_base_port is not None:
                    v.peer = ("127.0.0.1", remote_port(o, k))
                v.mav = self._parser(_Writer(self, v), k)
                v.foreign_mav = self._parser(None, k)
                self.vehicles.append(v)
                self._sel.register(s, selectors.EVENT_READ, ("udp", v, None))
                if o.tcp:
                    t = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                    t.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    try:
                        t.bind((o.host, o.base_port + k))
                    except OSError as exc:
                        t.close()
                        raise OSError(exc.errno, f"cannot open the TCP endpoint of {uid} on "
                                      f"{o.host}:{o.base_port + k}: {exc.strerror}") from None
                    t.listen(4)
                    t.setblocking(False)
                    v.tcp_listen = t
                    self._sel.register(t, selectors.EVENT_READ, ("listen", v, None))
            conf = zenoh_config((), self._endpoints, self._zenoh_config, default_listen=())
            conf.insert_json5("listen/endpoints", "[]")  # a client of the SITL: listen nowhere
            # nobody can connect to it, so access control is the SITL's job: with the SITL's
            # own file (transformars sim --mavlink --zenoh-config), its rules would deny the
            # SITL itself here
            conf.insert_json5("access_control/enabled", "false")
            self._session = zenoh.open(conf)
        except BaseException:
            self._close_sockets()
            raise
        s, name = self._session, self.name
        cmd_qos = dict(priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                       congestion_control=zenoh.CongestionControl.BLOCK,
                       reliability=zenoh.Reliability.RELIABLE)
        for u in self.ids:
            self._pubs[u] = s.declare_publisher(P.unit_cmd_key(name, u), **cmd_qos)
            # streamed setpoints: the newest supersedes, so drop rather than block when congested
            self._pubs["sp/" + u] = s.declare_publisher(
                P.unit_cmd_key(name, u), priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                congestion_control=zenoh.CongestionControl.DROP)
        self._pubs["control"] = s.declare_publisher(P.sim_control_key(name), **cmd_qos)
        self._pubs["hb"] = s.declare_publisher(
            P.flight_heartbeat_key(name), priority=zenoh.Priority.REAL_TIME, express=True,
            congestion_control=zenoh.CongestionControl.DROP)
        inbox = self._inbox

        def cb(sample: Any) -> None:
            try:
                inbox.put(sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - never raise into zenoh
                pass

        for key in (P.states_key(name), P.events_key(name), P.unit_ack_key(name, "*"),
                    P.sim_heartbeat_key(name), P.clock_key(name)):
            self._subs.append(s.declare_subscriber(key, cb))

    def _parser(self, sink: Any, k: int) -> Any:
        """A robust pymavlink MAVLink 2 object of vehicle ``k`` (system ``k + 1``), signing
        with the swarm's key when there is one (link id ``k``; timestamps in 10 us since
        2015-01-01 UTC, from the wall clock, as the signing guide asks)."""
        mav = mavlink2.MAVLink(sink, srcSystem=k + 1, srcComponent=1)
        mav.robust_parsing = True
        key = self.options.signing_key
        if key is not None:
            mav.signing.secret_key = bytes(key)
            mav.signing.sign_outgoing = sink is not None
            mav.signing.link_id = k & 0xFF
            mav.signing.timestamp = int(max(time.time() - _SIGNING_EPOCH, 0.0) * 1e5)
            mav.signing.allow_unsigned_callback = _allow_unsigned
        return mav

    def start(self) -> MavlinkBridge:
        """Open (if needed) and serve in a background thread; returns self."""
        if self._session is None:
            self.open()
        self._thread = threading.Thread(target=self._run_safe, daemon=True,
                                        name="mavlink-bridge")
        self._thread.start()
        return self

    def _run_safe(self) -> None:
        try:
            self.run()
        except BaseException as exc:  # noqa: BLE001 - reported through .error and the log
            self.error = exc
            log.exception("MAVLink bridge stopped")

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop serving and close everything (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self.close()

    def close(self) -> None:
        """Close the sockets and the Zenoh session."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        self._subs.clear()
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        self._close_sockets()

    def _close_sockets(self) -> None:
        for v in self.vehicles:
            for sock in (v.sock, v.tcp_listen, *v.tcp_clients):
                if sock is None:
                    continue
                try:
                    self._sel.unregister(sock)
                except (KeyError, ValueError):
                    pass
                sock.close()
            v.tcp_clients.clear()

    def __enter__(self) -> MavlinkBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def ready_line(self) -> str:
        """The readiness line."""
        o = self.options
        return (f"{SitlKind.MAVLINK.prefix} swarm={self.name} units={len(self.ids)} host={o.host} "
                f"ports={o.base_port}-{o.base_port + len(self.ids) - 1} "
                f"sitl={','.join(self._endpoints)}")

    def silence(self, uid: str, at_time: float | None = None) -> None:
        """Make ``uid``'s endpoint silent from SITL time ``at_time`` (None: now). Thread-safe."""
        v = self.vehicles[self._index[uid]]
        v.silent_at = -1.0 if at_time is None else float(at_time)

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        """Serve until :meth:`stop` (blocks). :meth:`open` first (or use :meth:`start`)."""
        if self._session is None:
            self.open()
        hb = threading.Thread(target=self._flight_heartbeat_loop, daemon=True,
                              name="mavlink-bridge-heartbeat")
        hb.start()
        self.ready.set()
        while not self._stop.is_set():
            now = time.monotonic()
            wait = self._next_due - now
            if self._heap:
                wait = min(wait, self._heap[0][0] - now)
            wait = max(0.0, min(wait, 0.005))
            for key, _ in self._sel.select(wait):
                kind, veh, _ = key.data
                if kind == "udp":
                    self._read_socket(veh)
                elif kind == "listen":
                    self._accept(veh)
                else:
                    self._read_tcp(veh, key.fileobj)
            self._drain_inbox()
            now = time.monotonic()
            self._flush_delayed(now)
            self.sim_alive = self.sim_t >= 0 and now - self._sim_heard < _SIM_DEAD_S
            for v in self.vehicles:
                if v.silent_at is not None and not v.silent and self.sim_t >= v.silent_at:
                    v.silent = True
                    log.warning("endpoint of %s silent from t=%.3f s", v.uid, self.sim_t)
                self._failsafe(v, now)
                self._auto_step(v, now)
                v.mission.tick(v.mav, now)
            if now >= self._next_due:
                self._next_due = min((self._stream(v, now) for v in self.vehicles),
                                     default=now + 0.005)

    def _stream(self, v: _Vehicle, now: float) -> float:
        """Send each of the vehicle's streams that is due (none while the SITL is silent:
        a dead vehicle is silent; a late stream is not sent twice to catch up); returns
        when the next one is due (monotonic s)."""
        talk = self.sim_alive and not v.silent and (v.peer is not None or bool(v.tcp_clients))
        nxt = now + 1.0
        for mid, period in v.periods.items():
            if period <= 0:
                continue
            due = v.due.get(mid, now)
            if not self.sim_alive:
                due = v.due[mid] = now + period
            elif now >= due:
                due = v.due[mid] = max(due + period, now)
                if talk:
                    self._senders[mid](v)
            nxt = min(nxt, due)
        return nxt

    def _flight_heartbeat_loop(self) -> None:
        # its own thread, so that a busy endpoint loop never starves the SITL's watchdog
        while not self._stop.wait(0.05):
            pub = self._pubs.get("hb")
            if pub is None:
                continue
            try:
                pub.put(P.encode(P.FlightHeartbeat(time.time(), 0)))
            except Exception:  # noqa: BLE001 - a closing session
                pass

    # ------------------------------------------------------------------ datagrams
    def _read_socket(self, v: _Vehicle) -> None:
        while True:
            try:
                data, addr = v.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return  # e.g. ECONNREFUSED from an earlier send to a closed port
            if v.silent or (self.options.loss and self._rng.random() < self.options.loss):
                v.stats.rx_dropped += 1
                continue
            if len(data) > MAX_DATAGRAM_BYTES:
                v.stats.oversized += 1
                self._complain("oversized", f"{v.uid}: a datagram of {len(data)} bytes from "
                                            f"{addr} dropped (at most {MAX_DATAGRAM_BYTES})")
                continue
            if self.options.latency_s > 0:
                heapq.heappush(self._heap, (time.monotonic() + self.options.latency_s,
                                            next(self._order), "in", v, data, addr))
            else:
                self._receive(v, data, addr)

    def _accept(self, v: _Vehicle) -> None:
        try:
            c, _ = v.tcp_listen.accept()
        except OSError:
            return
        c.setblocking(False)
        v.tcp_clients[c] = self._parser(None, v.index)
        self._sel.register(c, selectors.EVENT_READ, ("tcp", v, None))

    def _drop_client(self, v: _Vehicle, c: socket.socket) -> None:
        v.tcp_clients.pop(c, None)
        try:
            self._sel.unregister(c)
        except (KeyError, ValueError):
            pass
        c.close()

    def _read_tcp(self, v: _Vehicle, c: socket.socket) -> None:
        try:
            data = c.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client(v, c)
            return
        if v.silent:
            v.stats.rx_dropped += 1
            return
        if self.options.latency_s > 0:
            heapq.heappush(self._heap, (time.monotonic() + self.options.latency_s,
                                        next(self._order), "in-tcp", v, data, c))
        else:
            self._receive(v, data, None, v.tcp_clients.get(c))

    def _send_datagram(self, v: _Vehicle, buf: bytes) -> None:
        if v.silent:
            return
        for c in list(v.tcp_clients):
            if self.options.latency_s > 0:
                heapq.heappush(self._heap, (time.monotonic() + self.options.latency_s,
                                            next(self._order), "out-tcp", v, buf, c))
            else:
                self._send_tcp(v, c, buf)
        if v.peer is None:
            return
        if self.options.loss and self._rng.random() < self.options.loss:
            v.stats.tx_dropped += 1
            return
        if self.options.latency_s > 0:
            heapq.heappush(self._heap, (time.monotonic() + self.options.latency_s,
                                        next(self._order), "out", v, buf, v.peer))
        else:
            self._sendto(v, buf, v.peer)

    def _sendto(self, v: _Vehicle, buf: bytes, addr: tuple[str, int]) -> None:
        try:
            v.sock.sendto(buf, addr)
            v.stats.tx += 1
        except OSError:
            v.stats.tx_dropped += 1

    def _send_tcp(self, v: _Vehicle, c: socket.socket, buf: bytes) -> None:
        if c not in v.tcp_clients:
            return
        try:
            c.sendall(buf)
            v.stats.tx += 1
        except OSError:
            self._drop_client(v, c)

    def _flush_delayed(self, now: float) -> None:
        h = self._heap
        while h and h[0][0] <= now:
            _, _, way, v, data, addr = heapq.heappop(h)
            if v.sock.fileno() < 0 or v.silent:
                continue
            if way == "in":
                self._receive(v, data, addr)
            elif way == "out":
                self._sendto(v, data, addr)
            elif way == "in-tcp":
                if addr in v.tcp_clients:
                    self._receive(v, data, None, v.tcp_clients[addr])
            else:
                self._send_tcp(v, addr, data)

    def _receive(self, v: _Vehicle, data: bytes, addr: tuple[str, int] | None,
                 parser: Any = None) -> None:
        now = time.monotonic()
        if addr is not None and v.peer is not None and addr != v.peer and \
                now - v.peer_heard < OWNER_TIMEOUT_S:
            # another address while the owner is alive: parsed apart (the owner's stream
            # stays clean); only the owner's own system id reconnecting takes over. A
            # datagram that does not start a MAVLink frame is dropped before parsing (cheap,
            # so that a flood of garbage cannot busy the endpoints' one thread)
            msgs = []
            if data[:1] in (b"\xfd", b"\xfe"):
                msgs = self._parse(v, v.foreign_mav, data, addr) or []
            good = [m for m in msgs if m.get_type() != "BAD_DATA"]
            if not good or any(m.get_srcSystem() != v.peer_sysid for m in good):
                v.stats.foreign += 1
                self._complain("foreign", f"{v.uid}: datagram from {addr} dropped (the "
                                          f"vehicle answers {v.peer}, system {v.peer_sysid})")
                return
        else:
            msgs = self._parse(v, parser or v.mav, data, addr)
            if msgs is None:
                v.stats.bad_frame += 1
                return
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        if addr is not None and good:
            v.peer, v.peer_heard, v.peer_sysid = addr, now, good[0].get_srcSystem()
        for msg in msgs:
            v.stats.rx += 1
            try:
                self._handle(v, msg)
            except Exception as exc:  # noqa: BLE001 - a bad message never stops the endpoints
                v.stats.unhandled += 1
                self._complain("unhandled", f"MAVLink message {msg.get_type()} from {addr} not "
                                            f"handled: {type(exc).__name__}: {exc}")

    def _parse(self, v: _Vehicle, mav: Any, data: bytes, addr: Any) -> list | None:
        """Parse one datagram (None if pymavlink raised); counts and logs what signing
        refused. A refused message is dropped here, so it is never a bad frame, never
        handled, and never makes its sender the vehicle's owner."""
        sg = mav.signing
        rejected, bad = sg.reject_count, sg.badsig_count
        try:
            msgs = mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            return None
        n_bad = sg.badsig_count - bad
        n_unsigned = max(sg.reject_count - rejected - n_bad, 0)
        if n_bad or n_unsigned:
            v.stats.bad_signature += n_bad
            v.stats.unsigned += n_unsigned
            self._complain("signature", f"{v.uid}: refused {n_unsigned} unsigned and {n_bad} "
                                        f"badly signed message(s) from {addr or 'TCP'} "
                                        f"(signing on; {v.stats.unsigned} unsigned and "
                                        f"{v.stats.bad_signature} bad so far)")
            msgs = [m for m in msgs if not (m.get_type() == "BAD_DATA"
                                            and "signature" in str(m.reason))]
        return msgs

    def _complain(self, kind: str, text: str) -> None:
        held = self._complaints.allow(kind)
        if held is not None:
            log.warning("%s%s", text, f" ({held} more not logged)" if held else "")

    # ------------------------------------------------------------------ MAVLink in
    def _handle(self, v: _Vehicle, msg: Any) -> None:
        ty = msg.get_type()
        now = time.monotonic()
        if ty == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                v.last_gcs_hb = now
            return
        if ty == "BAD_DATA":
            v.stats.bad_frame += 1
            return
        target = getattr(msg, "target_system", 0)
        if target not in (0, v.index + 1):
            return
        if ty == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(v, msg, now)
        elif ty == "COMMAND_LONG":
            v.stats.commands += 1
            key = (msg.get_srcSystem(), msg.get_srcComponent(), int(msg.command))
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
            last = v.last_cmds.get(key)
            if msg.confirmation > 0 and last is not None and now - last[0] < 3.0 and \
                    _same(last[1], params) and last[2] != M.MAV_RESULT_TEMPORARILY_REJECTED:
                # a retransmission (its ack was lost or is still coming): answer, do not redo;
                # a temporary refusal is decided anew (retrying later is what it asks for)
                v.stats.duplicates += 1
                if last[2] is not None:
                    self._ack(v, key[2], last[2], msg, record=False)
                return
            v.last_cmds[key] = [now, params, None]
            self._on_command(v, msg, now)
        elif ty == "COMMAND_INT":
            v.stats.commands += 1
            self._on_command(v, msg, now)
        elif ty == "SET_MODE":
            v.stats.commands += 1
            main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
            res = self._set_mode(v, main, sub, now)
            self._ack(v, M.MAV_CMD_DO_SET_MODE, res, msg)
        elif ty == "PARAM_SET":
            pid = _param_id(msg.param_id)
            if pid in v.params and math.isfinite(msg.param_value):
                v.params[pid] = float(msg.param_value)
            self._param_value(v, pid)
        elif ty == "PARAM_REQUEST_READ":
            pid = _param_id(msg.param_id)
            if msg.param_index >= 0:
                names = list(v.params)
                if msg.param_index >= len(names):
                    self._text(v, M.MAV_SEVERITY_INFO, f"[pm] unknown param ID: "
                                                       f"{msg.param_index}")
                    return
                pid = names[msg.param_index]
            self._param_value(v, pid)
        elif ty == "PARAM_REQUEST_LIST":
            for pid in v.params:
                self._param_value(v, pid)
        elif ty.startswith("MISSION_"):
            if not v.mission.on_message(v.mav, msg, now):
                v.stats.unhandled += 1
            elif v.mission.changed:
                v.mission.changed, v.mission_done = False, False
                if v.mode == "mission":  # a new plan while flying one: hold, as PX4 does
                    self._set_mode(v, *C.PX4_MODES["hold"], now)
        elif ty == "TIMESYNC":
            if msg.tc1 == 0:
                v.mav.timesync_send(time.monotonic_ns(), msg.ts1)
        else:
            v.stats.unhandled += 1

    def _param_value(self, v: _Vehicle, pid: str) -> None:
        """PARAM_VALUE of ``pid``; for a parameter the vehicle lacks, PX4's answer: the
        STATUSTEXT ``[pm] unknown param: NAME`` (and no PARAM_VALUE)."""
        if pid not in v.params:
            self._text(v, M.MAV_SEVERITY_INFO, f"[pm] unknown param: {pid}")
            return
        names = list(v.params)
        v.mav.param_value_send(pid.encode(), v.params[pid], M.MAV_PARAM_TYPE_REAL32,
                               len(names), names.index(pid))

    def _on_setpoint(self, v: _Vehicle, msg: Any, now: float) -> None:
        v.stats.setpoints += 1
        if msg.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            self._text(v, M.MAV_SEVERITY_WARNING, "setpoint frame not supported")
            return
        v.last_sp, v.last_sp_msg = now, msg
        if v.mode == "offboard":
            self._fly_setpoint(v, msg)

    def _fly_setpoint(self, v: _Vehicle, msg: Any) -> None:
        mask = int(msg.type_mask)
        st = v.state
        cur = np.array(st.pos if st is not None else (0.0, 0.0, 0.0))
        pos = cur if mask & _IGNORE_POS else C.ned_to_enu((msg.x, msg.y, msg.z))
        vel = np.zeros(3) if mask & _IGNORE_VEL else C.ned_to_enu((msg.vx, msg.vy, msg.vz))
        acc = np.zeros(3) if mask & _IGNORE_ACC else C.ned_to_enu((msg.afx, msg.afy, msg.afz))
        if mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE or not math.isfinite(msg.yaw):
            yaw = float(st.yaw) if st is not None else 0.0
        else:
            yaw = C.yaw_ned_to_enu(msg.yaw)
        vals = np.r_[pos, vel, acc]
        if not np.all(np.isfinite(vals)):
            self._text(v, M.MAV_SEVERITY_WARNING, "non-finite setpoint ignored")
            return
        self._publish(v, P.Setpoint(tuple(vals[0:3]), tuple(vals[3:6]), tuple(vals[6:9]), yaw))
        v.stats.setpoints_flown += 1

    def _on_command(self, v: _Vehicle, msg: Any, now: float) -> None:
        """A COMMAND_LONG or COMMAND_INT: always answered with one COMMAND_ACK (a handler
        that raises is answered FAILED and counted, never left silent)."""
        cmd = int(msg.command)
        if msg.get_type() == "COMMAND_INT":
            frame = int(msg.frame)
            glob = frame in _GLOBAL_FRAMES
            scale = 1e-7 if glob else 1.0
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * scale, msg.y * scale,
                 msg.z)
            rel = frame in _RELATIVE_FRAMES
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                 msg.param7)
            rel = False
        try:
            self._run_command(v, msg, cmd, tuple(float(x) for x in p), rel, now)
        except Exception as exc:  # noqa: BLE001 - answered FAILED, the endpoints go on
            v.stats.failed += 1
            self._complain("failed", f"{v.uid}: command {cmd} failed: "
                                     f"{type(exc).__name__}: {exc}")
            self._ack(v, cmd, M.MAV_RESULT_FAILED, msg,
                      reason=f"command {cmd} failed: {type(exc).__name__}")

    def _run_command(self, v: _Vehicle, msg: Any, cmd: int, p: tuple[float, ...],
                     rel: bool, now: float) -> None:
        """Carry out one command; ``p`` its seven parameters (NaN: not given, as MAVLink
        allows for unused ones), ``rel`` True when a COMMAND_INT altitude is above home."""
        fin = [math.isfinite(x) for x in p]
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not fin[0]:
                self._ack(v, cmd, M.MAV_RESULT_DENIED, msg,
                          reason="arm/disarm: param1 must be 1 (arm) or 0 (disarm)")
            elif p[0] < 0.5 and fin[1] and int(round(p[1])) == _FORCE_KILL:
                v.mode, v.failsafe = "hold", ""
                self._publish(v, P.EmergencyStop(), ack=(cmd, msg))
                self._text(v, M.MAV_SEVERITY_CRITICAL, "Emergency stop: motors killed")
            else:
                self._publish(v, P.Arm(p[0] >= 0.5), ack=(cmd, msg))
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            z0 = float(v.state.pos[2]) if v.state is not None else 0.0
            ground = self._home_z(v) if v.home_enu is not None else z0
            h = self._world_z(v, p[6], rel) if fin[6] else ground + v.params["MIS_TAKEOFF_ALT"]
            dur = max(abs(h - z0) / max(v.params["MPC_TKO_SPEED"], 1e-3), 0.1)
            v.mode, v.failsafe, v.landing = "takeoff", "", False
            self._publish(v, P.Takeoff(float(h), float(dur)), ack=(cmd, msg))
        elif cmd == M.MAV_CMD_NAV_LAND:
            if v.airborne:
                self._land(v, self._world_z(v, p[6], rel) if fin[6] else math.nan,
                           ack=(cmd, msg))
            else:  # already down: nothing to do, as an autopilot answers
                self._ack(v, cmd, M.MAV_RESULT_ACCEPTED, msg)
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            if not (fin[1] and (fin[2] or p[1] != 4)):
                self._ack(v, cmd, M.MAV_RESULT_DENIED, msg,
                          reason="set mode: param2 (PX4 main mode) missing")
                return
            res = self._set_mode(v, int(round(p[1])), int(round(p[2])) if fin[2] else 0, now)
            self._ack(v, cmd, res, msg)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._set_interval(v, msg, p, now)
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     M.MAV_CMD_GET_HOME_POSITION):
            mid = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}.get(
                       cmd, int(p[0]) if fin[0] else -1)
            self._request_message(v, msg, cmd, mid)
        elif cmd == M.MAV_CMD_DO_SET_HOME:
            self._do_set_home(v, msg, p, rel)
        elif cmd == M.MAV_CMD_MISSION_START:
            first = int(p[0]) if fin[0] and 0 <= p[0] < len(v.mission.items) else None
            if first is not None:
                v.mission.current = first
            res = self._start_auto(v, "mission", now)
            self._ack(v, cmd, res, msg)
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(v, cmd, self._start_auto(v, "rtl", now), msg)
        elif cmd == M.MAV_CMD_DO_REPOSITION:
            self._reposition(v, msg, p, rel)
        elif cmd == C.CMD_SIM_DOCK:
            others = [self.ids[k] for k in C.unit_mask_indices(p[1:7])
                      if k < len(self.ids) and k != v.index]
            op = int(round(p[0])) if fin[0] else -1
            if op == C.DOCK and others:
                self._publish(v, P.Dock(tuple(others)), ack=(cmd, msg))
            elif op == C.UNDOCK:
                self._publish(v, P.Undock(tuple(others)), ack=(cmd, msg))
            else:
                self._ack(v, cmd, M.MAV_RESULT_DENIED, msg,
                          reason="dock: param1 must be 1 (dock) or 2 (undock) with partners")
        elif cmd == C.CMD_SIM_FAULT and self.options.fault_injection:
            self._inject_fault(v, p[0], p[1], msg)
        else:
            v.stats.unhandled += 1
            self._ack(v, cmd, M.MAV_RESULT_UNSUPPORTED, msg,
                      reason=f"command {cmd} unsupported", severity=M.MAV_SEVERITY_INFO)

    def _set_interval(self, v: _Vehicle, msg: Any, p: tuple[float, ...], now: float) -> None:
        """SET_MESSAGE_INTERVAL: param1 the message id, param2 the interval (us; -1 stops
        the stream, 0 restores its default rate)."""
        cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if mid not in self._senders or not math.isfinite(p[1]):
            self._ack(v, cmd, M.MAV_RESULT_DENIED, msg,
                      reason=f"message interval: message {mid} is not streamed"
                      if mid not in self._senders else "message interval: param2 missing")
            return
        if p[1] < 0:
            period = 0.0
        elif p[1] == 0:
            period = self.default_periods()[mid]
        else:
            period = max(p[1] * 1e-6, 1e-3)  # at most 1 kHz
        v.periods[mid] = period
        v.due[mid] = now
        self._next_due = 0.0
        self._ack(v, cmd, M.MAV_RESULT_ACCEPTED, msg)

    def _request_message(self, v: _Vehicle, msg: Any, cmd: int, mid: int) -> None:
        """REQUEST_MESSAGE (and the older GET_HOME_POSITION, REQUEST_AUTOPILOT_CAPABILITIES):
        acknowledged, then the message sent once."""
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            send = self._send_autopilot_version
        elif mid == M.MAVLINK_MSG_ID_HOME_POSITION and v.home_enu is None:
            self._ack(v, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED, msg,
                      reason="home position not set yet")
            return
        elif mid in self._senders:
            send = self._senders[mid]
        else:
            self._ack(v, cmd, M.MAV_RESULT_UNSUPPORTED, msg,
                      reason=f"message {mid} cannot be requested",
                      severity=M.MAV_SEVERITY_INFO)
            return
        self._ack(v, cmd, M.MAV_RESULT_ACCEPTED, msg)
        send(v)

    def _reposition(self, v: _Vehicle, msg: Any, p: tuple[float, ...], rel: bool) -> None:
        """DO_REPOSITION (MAVSDK's goto_location, QGroundControl's "go to"): fly to latitude,
        longitude (param5, param6; NaN: stay) and altitude (param7 AMSL, or above home in a
        relative COMMAND_INT frame; NaN: keep) at param1 m/s (<= 0 or NaN: MPC_XY_CRUISE),
        yaw param4 (NaN: keep), then hold there, as PX4's hold mode does."""
        cmd = M.MAV_CMD_DO_REPOSITION
        s = v.state
        if s is None or not v.airborne:
            self._ack(v, cmd, M.MAV_RESULT_DENIED, msg, reason="Reposition denied: not flying")
            return
        x, y, z = (float(c) for c in s.pos)
        if math.isfinite(p[4]) and math.isfinite(p[5]):
            x, y, _ = geodetic_to_enu((p[4], p[5], 0.0), self.origin_geo)
        if math.isfinite(p[6]):
            z = p[6] + self._home_z(v) if rel else p[6] - self.origin_geo[2]
        yaw = C.yaw_ned_to_enu(p[3]) if math.isfinite(p[3]) else float(s.yaw)
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else v.params["MPC_XY_CRUISE"]
        dist = math.dist((x, y, z), s.pos)
        v.mode, v.failsafe, v.landing = "hold", "", False
        self._publish(v, P.GoTo(x, y, z, yaw, max(dist / speed, 0.1)), ack=(cmd, msg))

    def _do_set_home(self, v: _Vehicle, msg: Any, p: tuple[float, ...], rel: bool) -> None:
        """DO_SET_HOME: param1 1 = here; else latitude, longitude (deg) and altitude (AMSL,
        or above the current home from a COMMAND_INT in a relative frame) in param5..7."""
        cmd = M.MAV_CMD_DO_SET_HOME
        if math.isfinite(p[0]) and p[0] >= 0.5:
            if v.state is None:
                self._ack(v, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED, msg,
                          reason="set home: no position yet")
                return
            self._set_home(v, v.state.pos)
        else:
            if not all(math.isfinite(x) for x in p[4:7]):
                self._ack(v, cmd, M.MAV_RESULT_DENIED, msg,
                          reason="set home: latitude, longitude and altitude needed")
                return
            alt = p[6] + (self.origin_geo[2] + self._home_z(v) if rel else 0.0)
            problem = home_problem((p[4], p[5], alt))
            if problem:
                self._ack(v, cmd, M.MAV_RESULT_DENIED, msg, reason=f"set home: {problem}")
                return
            self._set_home(v, geodetic_to_enu((p[4], p[5], alt), self.origin_geo))
        self._ack(v, cmd, M.MAV_RESULT_ACCEPTED, msg)

    def _inject_fault(self, v: _Vehicle, mask_param: float, at_param: float, msg: Any) -> None:
        """CMD_SIM_FAULT: rotor bit mask (0: the whole unit) at SITL time (NaN: now)."""
        cmd = C.CMD_SIM_FAULT
        ok = math.isfinite(mask_param) and mask_param >= 0 and \
            float(mask_param).is_integer() and int(mask_param) < (1 << self.n_rotors)
        if not ok or math.isinf(at_param):
            self._text(v, M.MAV_SEVERITY_WARNING, f"fault injection refused: mask "
                       f"{mask_param!r}, time {at_param!r}")
            self._ack(v, cmd, M.MAV_RESULT_DENIED, msg)
            return
        mask = int(mask_param)
        at = float(at_param) if math.isfinite(at_param) and at_param >= 0 else -1.0
        fault = P.InjectFault(v.uid, P.FaultKind.UNIT, 0, at) if mask == 0 else \
            P.InjectFault(v.uid, P.FaultKind.ROTORS, mask, at)
        try:
            self._pubs["control"].put(P.encode(fault))
        except Exception:  # noqa: BLE001 - a closing session
            self._ack(v, cmd, M.MAV_RESULT_FAILED, msg)
            return
        log.info("%s: fault injected (%s) at SITL t=%s", v.uid,
                 "whole unit" if mask == 0 else f"rotors {C.rotors_of_mask(mask)}",
                 "now" if at < 0 else f"{at:.3f} s")
        self._ack(v, cmd, M.MAV_RESULT_ACCEPTED, msg)

    def _land(self, v: _Vehicle, height: float, ack: tuple[int, Any] | None = None) -> None:
        z0 = float(v.state.pos[2]) if v.state is not None else 0.0
        ground = float(height) if math.isfinite(height) else (
            v.home_z if v.home_z is not None else 0.0)
        dur = max(abs(z0 - ground) / max(v.params["MPC_LAND_SPEED"], 1e-3), 0.1)
        v.mode, v.landing = "land", True
        self._publish(v, P.Land(float(dur), ground), ack=ack)

    def _set_mode(self, v: _Vehicle, main: int, sub: int, now: float) -> int:
        name = C.px4_mode_name((main << 16) | (sub << 24))
        if name == "offboard":
            if v.last_sp is None or now - v.last_sp > v.params["COM_OF_LOSS_T"]:
                self._text(v, M.MAV_SEVERITY_WARNING, "Offboard refused: no setpoint stream")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            v.mode, v.failsafe = "offboard", ""
            v.landing = v.landing and not v.airborne  # a landing given up in the air
            self._fly_setpoint(v, v.last_sp_msg)
            return M.MAV_RESULT_ACCEPTED
        if name in ("hold", "position"):
            v.mode, v.failsafe = name, ""
            if v.airborne:
                v.landing = False
                self._publish(v, P.Stop())
            return M.MAV_RESULT_ACCEPTED
        if name == "land":
            self._land(v, float("nan"))
            return M.MAV_RESULT_ACCEPTED
        if name in ("mission", "rtl"):
            return self._start_auto(v, name, now)
        self._text(v, M.MAV_SEVERITY_WARNING, f"{name} mode not supported")
        return M.MAV_RESULT_UNSUPPORTED

    # ------------------------------------------------------------------ missions, return
    def _start_auto(self, v: _Vehicle, kind: str, now: float) -> int:
        """Fly the stored mission from its current item (``"mission"``) or return home
        (``"rtl"``): the MAV_RESULT. A mission starts on the ground too (as on PX4, it
        flies once the vehicle is armed, taking off first to the first leg's height or
        MIS_TAKEOFF_ALT above home, whichever is higher); a return needs the vehicle in the
        air."""
        s = v.state
        if s is None or v.home_enu is None:
            self._text(v, M.MAV_SEVERITY_WARNING, f"{kind}: no position or home yet")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        prm = v.params
        speed = prm["MPC_XY_CRUISE"]
        if kind == "rtl":
            if not v.airborne:
                self._text(v, M.MAV_SEVERITY_WARNING, "Return denied: not in the air")
                return M.MAV_RESULT_DENIED
            legs = rtl_legs(s.pos, v.home_enu, prm["RTL_RETURN_ALT"], speed)
        else:
            if not v.mission.items:
                self._text(v, M.MAV_SEVERITY_WARNING, "Mission denied: no mission")
                return M.MAV_RESULT_DENIED
            if v.mission_done:
                v.mission.current, v.mission_done = 0, False
            legs = mission_legs(v.mission.items, v.mission.current, s.pos, self.origin_geo,
                                v.home_enu, speed=speed, takeoff_alt_m=prm["MIS_TAKEOFF_ALT"],
                                return_alt_m=prm["RTL_RETURN_ALT"])
            if not v.airborne and (not legs or legs[0].kind != "takeoff"):
                z = max([v.home_enu[2] + prm["MIS_TAKEOFF_ALT"]]
                        + [leg.target[2] for leg in legs[:1] if leg.kind == "goto"])
                legs.insert(0, Leg("takeoff", (s.pos[0], s.pos[1], z), speed))
        v.mode, v.failsafe, v.auto, v.auto_issued, v.landing = kind, "", legs, False, False
        v.due[M.MAVLINK_MSG_ID_MISSION_CURRENT] = now
        self._next_due = 0.0
        return M.MAV_RESULT_ACCEPTED

    def _auto_step(self, v: _Vehicle, now: float) -> None:
        """Issue the current leg of a mission or return, and move on once it is flown
        (the SITL hovers at its goal, within the leg's acceptance radius)."""
        if v.mode not in ("mission", "rtl"):
            v.auto = []
            return
        s = v.state
        if not v.auto or s is None or not (v.armed or v.airborne):
            return  # a mission started on the ground waits for the arming
        while v.auto and v.auto[0].kind == "item":
            self._reached(v, v.auto.pop(0).seq)
        if not v.auto:
            return
        leg = v.auto[0]
        if not v.auto_issued:
            v.auto_issued = True
            if leg.kind == "land":
                kind = v.mode
                self._land(v, float("nan"))
                v.mode, v.auto = kind, []  # PX4 stays in its mission or return mode
                if leg.seq is not None:
                    self._reached(v, leg.seq)
                return
            dist = float(np.linalg.norm(np.subtract(leg.target, s.pos)))
            dur = max(dist / max(leg.speed, 1e-3), 0.1)
            cmd = P.Takeoff(leg.target[2], dur) if leg.kind == "takeoff" else \
                P.GoTo(*leg.target, float(s.yaw), dur)
            self._publish(v, cmd, own=True)
            return
        if s.mode != P.Mode.HOVER or \
                float(np.linalg.norm(np.subtract(leg.target, s.pos))) > max(leg.radius, 0.05):
            return
        v.auto.pop(0)
        v.auto_issued = False
        if leg.seq is not None:
            self._reached(v, leg.seq)

    def _reached(self, v: _Vehicle, seq: int) -> None:
        v.mav.mission_item_reached_send(seq)
        last = seq >= len(v.mission.items) - 1
        v.mission.current = min(seq + 1, len(v.mission.items) - 1)
        v.mission_done = last
        self._send_mission_current(v)

    def _ack(self, v: _Vehicle, cmd: int, result: int, msg: Any, record: bool = True, *,
             reason: str | None = None, severity: int = M.MAV_SEVERITY_WARNING) -> None:
        """COMMAND_ACK to the sender of ``msg``; ``reason`` (a refusal's why) also goes out
        as a STATUSTEXT, after the ack."""
        self._ack_to(v, cmd, result, msg.get_srcSystem(), msg.get_srcComponent(), record)
        if reason:
            self._text(v, severity, reason)

    def _ack_to(self, v: _Vehicle, cmd: int, result: int, sysid: int, comp: int,
                record: bool = True) -> None:
        if record:
            last = v.last_cmds.get((sysid, comp, cmd))
            if last is not None:
                last[2] = result
        v.mav.command_ack_send(cmd, result, 0, 0, sysid, comp)

    def _text(self, v: _Vehicle, severity: int, text: str) -> None:
        """Send one STATUSTEXT: a text of at most 50 bytes in one message with id 0, a
        longer one (up to 500 bytes) in MAVLink 2 chunks of 50 sharing a non-zero id
        (``chunk_seq`` 0, 1, ...; an empty chunk ends a text of a multiple of 50 bytes)."""
        raw = text.encode()[:500]
        if len(raw) <= 50:
            v.mav.statustext_send(severity, raw)
            return
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for k, chunk in enumerate(chunks):
            v.mav.statustext_send(severity, chunk, self._text_id, k)

    # ------------------------------------------------------------------ Zenoh
    def _publish(self, v: _Vehicle, cmd: P.Command, ack: tuple[int, Any] | None = None, *,
                 own: bool = False) -> None:
        """Publish ``cmd`` on the unit's key; ``ack`` (command id, MAVLink message): answer
        it with a COMMAND_ACK once the SITL acknowledges; ``own``: a move of the vehicle's
        own (a refusal holds and says why)."""
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        if own:
            self._pending[self._seq] = (v, -1, 0, 0)
        if ack is not None:
            self._pending[self._seq] = (v, ack[0], ack[1].get_srcSystem(),
                                        ack[1].get_srcComponent())
        key = ("sp/" + v.uid) if isinstance(cmd, P.Setpoint) else v.uid
        try:
            self._pubs[key].put(P.encode(cmd, self._seq))
        except Exception:  # noqa: BLE001 - a closing session
            if ack is not None:
                self._pending.pop(self._seq, None)
                self._ack(v, ack[0], M.MAV_RESULT_FAILED, ack[1])

    def _drain_inbox(self) -> None:
        while True:
            try:
                data = self._inbox.get_nowait()
            except queue.Empty:
                return
            try:
                msg = P.decode(data)
            except P.ProtocolError:
                continue
            now = time.monotonic()
            if isinstance(msg, P.StateBatch):
                self._sim_heard = now
                self.sim_t = max(self.sim_t, msg.t)
                for s in msg.states:
                    k = self._index.get(s.unit)
                    if k is not None and k < len(self.vehicles):
                        self._on_state(self.vehicles[k], s, now)
            elif isinstance(msg, (P.SimHeartbeat, P.Clock)):
                self._sim_heard = now
                self.sim_t = max(self.sim_t, msg.t)
                if isinstance(msg, P.Clock) and not self._warned_speed and (
                        msg.lockstep or abs(msg.speed - 1.0) > 0.05):
                    self._warned_speed = True
                    log.warning("the SITL runs %s: MAVLink vehicles live in wall-clock time, "
                                "run the SITL in real time (--speed 1) for MAVLink flights",
                                "in lock-step" if msg.lockstep else f"at speed {msg.speed:g}")
            elif isinstance(msg, P.Ack):
                pend = self._pending.pop(msg.seq, None)
                if pend is not None:
                    v, cmd, sysid, comp = pend
                    ok = msg.status is P.AckStatus.OK
                    if cmd < 0:  # the vehicle's own move (a mission or return leg)
                        if not ok and v.mode in ("mission", "rtl"):
                            self._text(v, M.MAV_SEVERITY_WARNING,
                                       f"{v.mode} leg denied: {msg.text}; holding")
                            self._set_mode(v, *C.PX4_MODES["hold"], now)
                        continue
                    self._ack_to(v, cmd, M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED,
                                 sysid, comp)
                    if not ok:
                        if cmd in (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND):
                            v.mode = "hold"
                        self._text(v, M.MAV_SEVERITY_WARNING, f"denied: {msg.text}")
            elif isinstance(msg, P.Event):
                self._on_event(msg)

    def _on_state(self, v: _Vehicle, s: P.State, now: float) -> None:
        v.state = s
        f = P.StateFlags(s.flags)
        if f & P.StateFlags.FAULTY and not v.flags & P.StateFlags.FAULTY and \
                not v.failed_rotors and (v.home_z is not None or not v.declared_faulty):
            v.faulty_since = float(s.t)  # FAULTY rose (not declared): its event is due
        if v.faulty_since is not None and (v.failed_rotors or not f & P.StateFlags.FAULTY):
            v.faulty_since = None
        elif v.faulty_since is not None and float(s.t) - v.faulty_since > _FAULT_TEXT_WAIT_S:
            log.warning("%s: FAULTY with no readable fault event: every ESC reported failed",
                        v.uid)
            v.failed_rotors = set(range(self.n_rotors))
            v.faulty_since = None
        if v.home_z is None:
            v.home_z = float(s.pos[2])
        if v.home_enu is None or (f & P.StateFlags.ARMED and not v.armed
                                  and not f & P.StateFlags.AIRBORNE):
            self._set_home(v, s.pos)  # as PX4: home is where the vehicle is armed
        v.armed = bool(f & P.StateFlags.ARMED)
        v.airborne = bool(f & P.StateFlags.AIRBORNE)
        if v.landing and not v.armed and not v.airborne:
            # a landing ends with the disarm: no auto-disarm after a re-arm
            v.mode, v.landing = "hold", False
        prev, v.sitl_mode, v.flags = v.sitl_mode, int(s.mode), int(f)
        if v.mode == "takeoff" and s.mode == P.Mode.HOVER and prev == P.Mode.TAKEOFF:
            v.mode = "hold"
        if not v.airborne and s.mode in (P.Mode.LANDED, P.Mode.IDLE, P.Mode.CRASHED):
            if v.landed_since is None:
                v.landed_since = now
            if v.landing and v.armed and \
                    now - v.landed_since >= v.params["COM_DISARM_LAND"]:
                self._publish(v, P.Arm(False))
                v.mode, v.failsafe, v.landing = "hold", "", False
        else:
            v.landed_since = None

    def _set_home(self, v: _Vehicle, pos: Sequence[float]) -> None:
        """Move the vehicle's home (world ENU, m) and send HOME_POSITION at once."""
        v.home_enu = (float(pos[0]), float(pos[1]), float(pos[2]))
        v.due[M.MAVLINK_MSG_ID_HOME_POSITION] = 0.0
        self._next_due = 0.0

    def _on_event(self, ev: P.Event) -> None:
        if not ev.units or ev.kind is P.EventKind.MALFORMED:
            return
        k = self._index.get(ev.units[0])
        if k is None or k >= len(self.vehicles):
            return
        if ev.kind is P.EventKind.FAULT:
            v = self.vehicles[k]
            fault = self._event_fault(ev)
            if fault is not None:
                v.failed_rotors |= set(range(self.n_rotors)) if fault == "unit" else set(fault)
                v.faulty_since = None
            if self.options.fault_telemetry == "esc":
                return  # a real vehicle sends no such text: its ESCs tell
        sev = M.MAV_SEVERITY_INFO if ev.kind in (
            P.EventKind.DOCK, P.EventKind.UNDOCK, P.EventKind.LANDED,
            P.EventKind.LINK_RESTORED) else M.MAV_SEVERITY_CRITICAL
        kind = P.EventKind(ev.kind).name.lower()
        self._text(self.vehicles[k], sev, C.format_sim_event(kind, ev.units, ev.text))

    def _event_fault(self, ev: P.Event) -> str | tuple[int, ...] | None:
        """The rotors a FAULT event failed: its ``rotor_mask`` (``"unit"`` or model rotor
        indices; bits beyond the unit type's rotors are ignored), else, for a mask of 0 (an
        event made in-process without one, or a fault that failed no new rotor), its text."""
        fault = ev.failed_rotors()
        if fault is None:
            return C.parse_fault_text(ev.text, self.n_rotors)
        if fault == "unit":
            return fault
        rotors = tuple(r for r in fault if r < self.n_rotors)
        if len(rotors) < len(fault):
            log.warning("%s: fault event names rotors %s, the unit type has %d",
                        ",".join(ev.units), list(fault), self.n_rotors)
        return rotors or None

    # ------------------------------------------------------------------ periodic
    def _failsafe(self, v: _Vehicle, now: float) -> None:
        prm = v.params
        if v.mode == "offboard" and (v.last_sp is None or now - v.last_sp > prm["COM_OF_LOSS_T"]):
            if prm["COM_OBL_RC_ACT"] >= 3.5:  # 4: land at once
                v.failsafe = "land"
                self._text(v, M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard lost, landing")
                self._land(v, float("nan"))
            else:
                v.mode, v.failsafe, v.failsafe_since = "hold", "hold", now
                self._text(v, M.MAV_SEVERITY_CRITICAL, "Failsafe: offboard lost, hold")
                if v.airborne:
                    self._publish(v, P.Stop())
            log.warning("%s: offboard setpoints lost, %s", v.uid, v.failsafe)
        elif v.failsafe == "hold" and v.mode == "hold" and \
                now - v.failsafe_since >= prm["SIM_FS_HOLD_T"]:
            v.failsafe = "land"
            self._text(v, M.MAV_SEVERITY_CRITICAL, "Failsafe: landing")
            if v.airborne:
                self._land(v, float("nan"))
            else:
                v.mode, v.landing = "land", True
        if v.airborne and not v.landing and v.last_gcs_hb is not None and \
                now - v.last_gcs_hb > prm["COM_DL_LOSS_T"]:
            v.failsafe = "land"
            self._text(v, M.MAV_SEVERITY_CRITICAL, "Failsafe: no GCS heartbeat, landing")
            log.warning("%s: ground station heartbeat lost, landing", v.uid)
            self._land(v, float("nan"))

    def _boot_ms(self) -> int:
        return int(max(self.sim_t, 0.0) * 1000.0) & 0xFFFFFFFF

    def _send_position(self, v: _Vehicle) -> None:
        s = v.state
        if s is None or v.silent or (v.peer is None and not v.tcp_clients):
            return
        p, vel = C.enu_to_ned(s.pos), C.enu_to_ned(s.vel)
        v.mav.local_position_ned_send(int(s.t * 1000.0) & 0xFFFFFFFF, p[0], p[1], p[2],
                                      vel[0], vel[1], vel[2])

    def _send_attitude(self, v: _Vehicle) -> None:
        s = v.state
        if s is None:
            return
        # FLU to FRD: roll keeps its sign, pitch changes it
        v.mav.attitude_send(int(s.t * 1000.0) & 0xFFFFFFFF, float(s.roll), -float(s.pitch),
                            C.yaw_enu_to_ned(s.yaw), 0.0, 0.0, 0.0)

    def _send_ext_state(self, v: _Vehicle) -> None:
        if v.state is not None:
            v.mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, self._landed_state(v))

    def _send_sim_values(self, v: _Vehicle) -> None:
        """The simulator's NAMED_VALUE_INT body and flags and NAMED_VALUE_FLOAT cm."""
        s = v.state
        if s is None:
            return
        ms = int(s.t * 1000.0) & 0xFFFFFFFF
        v.mav.named_value_int_send(ms, C.NV_BODY.encode(), int(s.body) & 0x7FFFFFFF)
        flags = int(s.flags)
        if self.options.fault_telemetry == "esc":
            flags &= ~int(P.StateFlags.FAULTY)
        v.mav.named_value_int_send(ms, C.NV_FLAGS.encode(), flags)
        v.mav.named_value_float_send(ms, C.NV_CM.encode(), float(s.cm))

    def _home_z(self, v: _Vehicle) -> float:
        return v.home_enu[2] if v.home_enu is not None else 0.0

    def _world_z(self, v: _Vehicle, alt: float, rel: bool) -> float:
        """World z (m) of a command's altitude: AMSL, or above home (``rel``)."""
        return float(alt) + self._home_z(v) if rel else float(alt) - self.origin_geo[2]

    def _send_global(self, v: _Vehicle) -> None:
        s = v.state
        if s is not None:
            X.send_global_position(v.mav, int(s.t * 1000.0) & 0xFFFFFFFF, s.pos, s.vel, s.yaw,
                                   self.origin_geo, self._home_z(v))

    def _send_gps(self, v: _Vehicle) -> None:
        s = v.state
        if s is not None:
            X.send_gps_raw(v.mav, int(max(s.t, 0.0) * 1e6), s.pos, s.vel, self.origin_geo,
                           M.GPS_FIX_TYPE_3D_FIX)

    def _send_altitude(self, v: _Vehicle) -> None:
        s = v.state
        if s is not None:
            X.send_altitude(v.mav, int(max(s.t, 0.0) * 1e6), s.pos, self.origin_geo,
                            self._home_z(v))

    def _send_vfr_hud(self, v: _Vehicle) -> None:
        s = v.state
        if s is None:
            return
        if s.flags & P.StateFlags.ROTOR_COMMANDS:
            throttle = int(round(100.0 * sum(s.rotor_cmd[:self.n_rotors]) / self.n_rotors))
        else:
            throttle = self.hover_throttle if v.airborne else 0
        X.send_vfr_hud(v.mav, s.pos, s.vel, s.yaw, self.origin_geo, throttle)

    def _send_battery(self, v: _Vehicle) -> None:
        X.send_battery(v.mav, M)

    def _send_home(self, v: _Vehicle) -> None:
        if v.home_enu is not None:
            X.send_home(v.mav, v.home_enu, self.origin_geo)

    def _send_autopilot_version(self, v: _Vehicle) -> None:
        X.send_autopilot_version(v.mav, X.capabilities(M, mission=True), v.index + 1)

    def _send_mission_current(self, v: _Vehicle) -> None:
        if not v.mission.items:
            state = M.MISSION_STATE_NO_MISSION
        elif v.mission_done:
            state = M.MISSION_STATE_COMPLETE
        elif v.mode == "mission":
            state = M.MISSION_STATE_ACTIVE
        else:
            state = M.MISSION_STATE_NOT_STARTED
        v.mission.send_current(v.mav, state)

    def _send_actuator_outputs(self, v: _Vehicle) -> None:
        """SERVO_OUTPUT_RAW: the rotors' allocated commands as PWM 1000..2000 us on the
        vehicle's outputs (ESC numbering), as PX4 reports its actuator outputs (rigid SITL
        only: the point-mass SITL allocates none)."""
        s = v.state
        if s is None or not s.flags & P.StateFlags.ROTOR_COMMANDS:
            return
        pwm = [0] * 8
        for rotor, frac in enumerate(s.rotor_cmd[:len(self.esc_numbering)]):
            out = motor_of_rotor(rotor, self.esc_numbering) - 1
            if 0 <= out < 8:
                pwm[out] = int(round(1000.0 + 1000.0 * min(max(frac, 0.0), 1.0)))
        v.mav.servo_output_raw_send(int(max(s.t, 0.0) * 1e6) & 0xFFFFFFFF, 0, *pwm)

    def _send_esc_info(self, v: _Vehicle) -> None:
        """ESC_INFO of every ESC of the unit (4 per message), failed rotors flagged."""
        s = v.state
        if s is None:
            return
        flags = C.esc_failure_flags(v.failed_rotors, self.esc_numbering)
        n = len(flags)
        us = int(max(s.t, 0.0) * 1e6)
        for index in range(0, n, 4):
            part = list(flags[index:index + 4]) + [0] * (4 - len(flags[index:index + 4]))
            v.esc_counter = (v.esc_counter + 1) & 0xFFFF
            E.send_esc_info(v.mav, index=index, time_usec=us, counter=v.esc_counter, count=n,
                            failure_flags=part, error_count=[1 if f else 0 for f in part])

    @staticmethod
    def _landed_state(v: _Vehicle) -> int:
        """PX4's land detector: TAKEOFF / LANDING while those run (a landing is over only
        when the SITL says so, not at the first touch), IN_AIR when airborne, else ON_GROUND."""
        if v.sitl_mode == P.Mode.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if v.sitl_mode == P.Mode.LANDING:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR if v.airborne else M.MAV_LANDED_STATE_ON_GROUND

    def _send_heartbeat(self, v: _Vehicle) -> None:
        if v.silent or (v.peer is None and not v.tcp_clients):
            return
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | \
            M.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if v.flags & (P.StateFlags.CRASHED | P.StateFlags.FAULTY):
            status = M.MAV_STATE_CRITICAL if v.airborne else M.MAV_STATE_EMERGENCY
        elif v.failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_STANDBY if self._landed_state(v) == \
                M.MAV_LANDED_STATE_ON_GROUND else M.MAV_STATE_ACTIVE
        v.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                             C.px4_custom_mode(v.mode), status)

    def _send_sys_status(self, v: _Vehicle) -> None:
        if v.silent or (v.peer is None and not v.tcp_clients):
            return
        sensors = _SENSORS
        if self.options.fault_telemetry == "sim":
            health = sensors if not v.flags & P.StateFlags.FAULTY else \
                sensors & ~M.MAV_SYS_STATUS_SENSOR_3D_GYRO
        else:  # PX4: the propulsion health bit goes with the ESCs' failure reports
            sensors |= M.MAV_SYS_STATUS_SENSOR_PROPULSION
            health = sensors & ~M.MAV_SYS_STATUS_SENSOR_PROPULSION if v.failed_rotors \
                else sensors
        if v.flags & P.StateFlags.CRASHED:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK  # a crashed vehicle cannot be armed
        n = v.stats.rx + v.stats.rx_dropped
        drop = int(10000 * v.stats.rx_dropped / n) if n else 0
        v.mav.sys_status_send(sensors, sensors, health, 0,
                              X.BATTERY_CELLS * X.BATTERY_CELL_MV, -1, 100, min(drop, 10000),
                              v.stats.bad_frame & 0xFFFF,
                              (v.stats.unsigned + v.stats.bad_signature) & 0xFFFF, 0, 0, 0)


_SIGNING_EPOCH = 1420070400.0  # 2015-01-01 00:00 UTC, the MAVLink signing timestamp's zero


def _allow_unsigned(mav: Any, msg_id: int) -> bool:
    """What a signing vehicle accepts unsigned: only a local radio's RADIO_STATUS."""
    return msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS


def remote_port(options: BridgeOptions, k: int) -> int:
    """The port vehicle ``k`` sends to before a ground station talks to it (needs
    ``options.remote_base_port``): ``+ k``, or PX4's ``+ min(k, 9)``."""
    return int(options.remote_base_port) + (min(k, 9) if options.px4_remote_ports else k)


def _same(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip()


def run_mavlink_bridge(
    swarm: Any,
    zenoh_endpoint: str | Sequence[str],
    *,
    base_port: int = C.DEFAULT_BASE_PORT,
    latency_s: float = 0.0,
    loss: float = 0.0,
    seed: int = 0,
    silent_units: Mapping[str, float] | None = None,
    stop_event: threading.Event | None = None,
    swarm_key: str | None = None,
    print_ready: bool = False,
    **options: Any,
) -> MavlinkBridge:
    """Serve the MAVLink endpoints of ``swarm`` against the SITL at ``zenoh_endpoint``.

    Parameters
    ----------
    swarm : transformars.model.Swarm
    zenoh_endpoint : str or sequence of str
        The SITL's Zenoh endpoint(s), e.g. ``tcp/127.0.0.1:7447``.
    base_port : int
        UDP port of the first unit (unit k: base_port + k).
    latency_s, loss, seed : float, float, int
        Fault injection (see :class:`BridgeOptions`).
    silent_units : mapping of str to float, optional
        Unit -> SITL time (s) from which its endpoint is silent.
    stop_event : threading.Event, optional
        With it, serve in the calling thread until it is set, then close and return the
        (stopped) bridge; without it, start a background thread and return the running bridge
        (call ``stop()``).
    swarm_key : str, optional
        The swarm's key chunk on Zenoh (default: its name).
    print_ready : bool
        Print the readiness line on stdout once the endpoints are open.
    **options
        More :class:`BridgeOptions` fields (``telemetry_hz``, ``remote_base_port``, ...).

    Returns
    -------
    MavlinkBridge
    """
    opts = BridgeOptions(base_port=base_port, latency_s=latency_s, loss=loss, seed=seed,
                         silent_units=dict(silent_units or {}), **options)
    bridge = MavlinkBridge(swarm, zenoh_endpoint, opts, swarm_key=swarm_key)
    bridge.open()
    if print_ready:
        print(bridge.ready_line(), flush=True)
    if stop_event is None:
        return bridge.start()
    bridge.start()
    try:
        while not stop_event.wait(0.1):
            if bridge.error is not None:
                break
    finally:
        bridge.stop()
    if bridge.error is not None:
        raise bridge.error
    return bridge
