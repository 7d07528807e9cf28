"""The CRTP/UDP bridge: one Crazyflie endpoint per unit, mapped onto the SITL over Zenoh.

:class:`CrtpBridge` opens, for unit ``k`` of the swarm file, a UDP socket on
``host:base_port + k`` (one datagram = one CRTP packet, cflib's ``udp://`` wire format) and a
broadcast socket on ``broadcast_port`` (``base_port - 1`` by default) that plays the
Crazyradio's broadcast: a high-level-commander packet sent there reaches every unit, which
acts on it if its group mask matches, and nothing is answered (radio broadcasts are not
acknowledged). Each unit's :class:`~sim_backend.crtp.firmware.CrazyflieFirmware` turns what
arrives into :mod:`sim_backend.protocol` commands published on the unit's Zenoh command key,
and the SITL's state batch feeds it back. The bridge is the flight side for the SITL: it
publishes the flight heartbeat (a Crazyflie flies its high-level plan without the radio, so
the SITL must not land the units as long as the bridge runs).

Threads: one I/O thread does everything with the firmware objects (UDP, the delay line, log
blocks, supervisor timers, heartbeat); the Zenoh callbacks only queue what they receive.

Faults of the CRTP link (``latency_s``, ``silent_units``): latency delays every packet in both
directions by that much wall time; a silenced unit stops answering and sending from its SITL
time on (it keeps flying its plan, as a Crazyflie does that lost its radio). There is no packet
loss: cflib's UDP driver never resends, so a lost packet would hang cflib where the radio's
acknowledgements would have resent it. A unit whose state the SITL stopped publishing
(``SilenceUnit``) goes silent too.

By default (``individual=True``) the bridge undocks every unit in the SITL at start:
Crazyflies have no docking hardware and fly as separate vehicles; serve the SITL a fault-free
swarm (:func:`crazyflie_swarm`: no rotor faults, no mission faults) since a Crazyflie's fault
is emulated by the plan, not by its rotors.

Played faults (``played_faults``, :func:`played_faults_of` a swarm's ``mission.faults``): the
bridge, not the SITL, plays them. From the SITL time of the first take-off command any unit
accepted (:attr:`CrtpBridge.takeoff_t`), a fault at mission time ``t`` makes the unit's failed
rotors read full scale in its motor log (``motor.mN``, rotor k is motor
``CRAZYFLIE_MOTOR_OF_ROTOR[k]``; a whole-unit fault: all four) from SITL time
``takeoff_t + t`` on, while the vehicle flies on unharmed: the flight side can only learn of
it from the telemetry, as it would from a real Crazyflie that lost a propeller.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import logging
import queue
import selectors
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from sim_backend import protocol as P
from sim_backend.complaints import Complaints
from sim_backend.crtp import BASE_PORT
from sim_backend.crtp.firmware import (
    PORT_HL,
    CrazyflieFirmware,
    hover_motor_ratio,
    split_header,
)
from sim_backend.ready import SitlKind
from transformars.model import Swarm

__all__ = [
    "CrtpBridge",
    "BridgeError",
    "run_crtp_bridge",
    "crazyflie_swarm",
    "PlayedFault",
    "played_faults_of",
]

log = logging.getLogger("sim_backend.crtp")

MAX_DATAGRAM_BYTES = 64
"""Largest datagram taken as a CRTP packet (one header byte + at most 31 data bytes, as
cflib's udp:// driver sends them; room to spare); longer ones are counted and dropped."""

OWNERSHIP = "last-well-formed"
"""A unit's endpoint answers the address of the last *well-formed* packet (one its firmware
handles without a complaint; a link that connects anew, as cflib does after a scan, takes
over at its first packet). A malformed packet from another address is counted
(``dropped_foreign``) and never answered, so a stray sender of garbage never takes the
ground station's replies away; CRTP over UDP carries no identity, so a stray sender of
well-formed CRTP packets cannot be told from a ground station that reconnected."""


class BridgeError(RuntimeError):
    """The bridge could not start (ports taken, SITL not answering)."""


def crazyflie_swarm(swarm: Swarm) -> Swarm:
    """The swarm as a SITL should simulate it behind Crazyflie endpoints: no rotor faults and
    no mission faults.

    A Crazyflie swarm flies its faulty units as healthy vehicles that play the fault (they
    follow their group's trajectory); only the plan knows about the fault. The mission's
    faults are played by the bridge in the motor log (``played_faults``), never by the SITL:
    the world would make a lone Crazyflie with a failed rotor fall.
    """
    n = swarm.unit_type.n_rotors
    units = tuple(dataclasses.replace(u, fault="none", efficiency=(1.0,) * n)
                  for u in swarm.units)
    mission = swarm.mission
    if mission is not None and mission.get("faults"):
        mission = {**mission, "faults": []}
    return dataclasses.replace(swarm, units=units, mission=mission)


@dataclasses.dataclass(frozen=True)
class PlayedFault:
    """A fault the bridge plays in a unit's motor log.

    Attributes
    ----------
    t : float
        Mission time, s from the first take-off command (>= 0).
    unit : str
    fault : str or tuple of int
        ``"unit"`` or the model indices of the failed rotors.
    """

    t: float
    unit: str
    fault: str | tuple[int, ...]

    def motors(self, n_rotors: int = 4) -> tuple[int, ...]:
        """Crazyflie motor numbers (1..4) that read full scale."""
        from transformars.rotor_numbering import CRAZYFLIE_MOTOR_OF_ROTOR, motor_of_rotor

        rotors = range(n_rotors) if self.fault == "unit" else self.fault
        return tuple(sorted(motor_of_rotor(int(k), CRAZYFLIE_MOTOR_OF_ROTOR) for k in rotors))


def played_faults_of(swarm: Swarm) -> tuple[PlayedFault, ...]:
    """The swarm's ``mission.faults`` as faults to play (by time; empty without a mission)."""
    mission = swarm.mission or {}
    out = []
    for f in mission.get("faults") or ():
        fault = f["fault"]
        out.append(PlayedFault(float(f["t"]), str(f["unit"]),
                               "unit" if fault == "unit" else tuple(int(k) for k in fault)))
    return tuple(sorted(out, key=lambda f: f.t))


class CrtpBridge:
    """CRTP endpoints for every unit of ``swarm``, bridged to a SITL over Zenoh.

    Parameters
    ----------
    swarm : Swarm
        Units in swarm-file order (unit k gets ``base_port + k``).
    zenoh_endpoint : str or sequence of str
        Where the SITL listens, e.g. ``tcp/127.0.0.1:7447``.
    base_port : int
        UDP port of the first unit.
    host : str
        Address to bind (loopback by default: nothing listens beyond it unless asked).
    broadcast_port : int or None
        UDP port of the broadcast endpoint (None: ``base_port - 1``; negative: none).
    latency_s : float
        One-way latency added to every CRTP packet, wall s.
    silent_units : mapping of str to float
        Unit id -> SITL time (s) from which it stops answering (0: from the start).
    vbat : float or mapping
        Battery voltage reported (per unit if a mapping), V.
    individual : bool
        Undock every unit in the SITL at start (Crazyflies fly as separate vehicles).
    swarm_key : str or None
        The swarm's chunk in the key expressions (default: the swarm name).
    zenoh_config_file : str or None
        Zenoh configuration file (TLS, access control).
    heartbeat_hz : float
        Rate of the flight heartbeat published to the SITL, Hz.
    state_timeout_s : float
        Wall time without a state of a unit after which it counts as silenced by the SITL.
    played_faults : sequence of PlayedFault
        Faults to play in the motor logs, at mission times from the first take-off.
    no_motor_log : collection of str
        Units whose firmware has no ``motor.m1..m4`` log variables (an older firmware).
    arming : str
        The supervisor's arming: ``auto`` (a Crazyflie 2.1 with default settings arms by
        itself) or ``required`` (an arming request first).

    Attributes
    ----------
    firmware : dict
        Unit id -> :class:`CrazyflieFirmware` (its ``memory`` is the raw trajectory memory).
    ports : dict
        Unit id -> UDP port.
    takeoff_t : float or None
        SITL time of the first take-off command a unit accepted (mission time 0), s.
    played : list of (float, str, tuple of int)
        Faults played: (SITL time from which they show, unit, motor numbers).
    """

    def __init__(
        self,
        swarm: Swarm,
        zenoh_endpoint: str | Sequence[str],
        *,
        base_port: int = BASE_PORT,
        host: str = "127.0.0.1",
        broadcast_port: int | None = None,
        latency_s: float = 0.0,
        silent_units: Mapping[str, float] | None = None,
        vbat: float | Mapping[str, float] = 4.1,
        individual: bool = True,
        swarm_key: str | None = None,
        zenoh_config_file: str | None = None,
        heartbeat_hz: float = 20.0,
        state_timeout_s: float = 1.0,
        played_faults: Sequence[PlayedFault] = (),
        no_motor_log: Sequence[str] = (),
        arming: str = "auto",
    ) -> None:
        self.swarm = swarm
        self.ids = swarm.ids
        self.endpoints = (zenoh_endpoint,) if isinstance(zenoh_endpoint, str) else tuple(
            zenoh_endpoint)
        self.host = host
        self.base_port = int(base_port)
        self.ports = {u: self.base_port + k for k, u in enumerate(self.ids)}
        bp = self.base_port - 1 if broadcast_port is None else int(broadcast_port)
        self.broadcast_port: int | None = bp if bp > 0 else None
        if latency_s < 0:
            raise ValueError(f"latency must be >= 0 s, got {latency_s}")
        self.latency_s = float(latency_s)
        silent = dict(silent_units or {})
        bad = [u for u in silent if u not in self.ids]
        if bad:
            raise ValueError(f"unknown unit(s) to silence: {', '.join(bad)}")
        self.silent_units = silent
        self.individual = bool(individual)
        self.swarm_key = P.validate_name(swarm_key or swarm.name, "swarm name")
        self.zenoh_config_file = zenoh_config_file
        self.heartbeat_period = 1.0 / float(heartbeat_hz)
        self.state_timeout_s = float(state_timeout_s)
        n_rotors = swarm.unit_type.n_rotors
        self.played_faults = tuple(played_faults)
        for f in self.played_faults:
            if f.unit not in self.ids:
                raise ValueError(f"unknown unit {f.unit!r} in a fault to play (units: "
                                 f"{', '.join(self.ids)})")
            if n_rotors != 4:
                raise ValueError(f"faults are played on Crazyflie motors (4 a unit); unit type "
                                 f"{swarm.unit_type.name!r} has {n_rotors} rotors")
            f.motors(n_rotors)  # rotor indices in range, else ValueError
        self.no_motor_log = frozenset(no_motor_log)
        bad = sorted(self.no_motor_log - set(self.ids))
        if bad:
            raise ValueError(f"unknown unit(s) without motor log: {', '.join(bad)}")
        self.takeoff_t: float | None = None
        self.played: list[tuple[float, str, tuple[int, ...]]] = []
        hover = hover_motor_ratio(swarm.unit_type)
        self.firmware: dict[str, CrazyflieFirmware] = {}
        for u in self.ids:
            v = vbat.get(u, 4.1) if isinstance(vbat, Mapping) else vbat
            self.firmware[u] = CrazyflieFirmware(u, self._sender(u), vbat=float(v),
                                                 hover_ratio=hover,
                                                 motor_log=u not in self.no_motor_log,
                                                 arming=arming)
        self._outbox: list[tuple[str, P.Command]] = []
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._delay: list[tuple[float, int, str, str, bytes]] = []
        self._order = itertools.count()
        self._socks: dict[str, socket.socket] = {}
        self._bsock: socket.socket | None = None
        self._client: dict[str, tuple[str, int]] = {}
        self._last_state: dict[str, float] = {}
        self._sel: selectors.BaseSelector | None = None
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._clock_t = 0.0
        self._clock_wall = time.monotonic()
        self._speed = 1.0
        self._seq = 0
        self.packets_in = 0
        self.packets_out = 0
        self.dropped_silent = 0
        self.dropped_malformed = 0  # oversized datagrams, packets the firmware choked on
        self.dropped_foreign = 0  # packets from an address other than the unit's owner
        self._complaints = Complaints(burst=5, period_s=1.0)
        self.sitl_rejections: list[str] = []
        self.error: BaseException | None = None

    # ---------------------------------------------------------------- life cycle
    def _sender(self, uid: str) -> Any:
        def send(cmd: P.Command) -> None:
            if isinstance(cmd, P.Takeoff) and self.takeoff_t is None:
                # the SITL clock now (the latest time heard, run on at its speed), not the
                # time of the last state this unit holds: that one lags by the state stream's
                # delay, more so on a loaded machine, and would play the faults early
                self._mission_start(self.sitl_time())
            self._outbox.append((uid, cmd))
        return send

    def _mission_start(self, t: float) -> None:
        """The first take-off at SITL time ``t``: schedule the played faults in the motor
        logs (each firmware shows them from its state of that time on)."""
        self.takeoff_t = float(t)
        n = self.swarm.unit_type.n_rotors
        for f in self.played_faults:
            at = self.takeoff_t + f.t
            motors = f.motors(n)
            self.firmware[f.unit].fail_motors(motors, at)
            self.played.append((at, f.unit, motors))
            what = "whole unit" if f.fault == "unit" else \
                "rotors " + ", ".join(map(str, f.fault))
            log.info("%s: played fault (%s) from SITL t = %.3f s (mission t = %g s): motors %s "
                     "at full scale in its motor log", f.unit, what, at, f.t,
                     ", ".join(f"m{m}" for m in motors))

    def start(self, timeout_s: float = 30.0) -> None:
        """Connect to the SITL, wait for every unit's state, bind the ports, start the thread.

        Raises
        ------
        BridgeError
            When the SITL does not publish every unit's state within ``timeout_s`` wall s, or
            a port is taken.
        """
        import zenoh

        from sim_backend.server import zenoh_config

        conf = zenoh_config(connect=self.endpoints, config_file=self.zenoh_config_file,
                            default_listen=())
        self._session = s = zenoh.open(conf)
        sw = self.swarm_key
        cmd_qos = dict(priority=zenoh.Priority.INTERACTIVE_HIGH, express=True,
                       congestion_control=zenoh.CongestionControl.BLOCK,
                       reliability=zenoh.Reliability.RELIABLE)
        for u in self.ids:
            self._pubs[u] = s.declare_publisher(P.unit_cmd_key(sw, u), **cmd_qos)
        self._pubs["hb"] = s.declare_publisher(
            P.flight_heartbeat_key(sw), priority=zenoh.Priority.REAL_TIME, express=True,
            congestion_control=zenoh.CongestionControl.DROP)
        for key in (P.states_key(sw), P.clock_key(sw), P.unit_ack_key(sw, "*")):
            self._subs.append(s.declare_subscriber(key, self._on_sample))
        deadline = time.monotonic() + timeout_s
        seen: set[str] = set()
        while time.monotonic() < deadline and len(seen) < len(self.ids):
            self._publish_heartbeat()
            try:
                kind, msg, now = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            self._take(kind, msg, now)
            seen = {u for u in self.ids if u in self._last_state}
        if len(seen) < len(self.ids):
            missing = [u for u in self.ids if u not in seen]
            self.close()
            raise BridgeError(
                f"the SITL at {', '.join(self.endpoints)} published no state for "
                f"{', '.join(missing)} of swarm {sw!r} within {timeout_s:g} s")
        if self.individual:
            for u in self.ids:
                self._publish(u, P.Undock(()))
        try:
            self._bind()
        except OSError as exc:
            self.close()
            raise BridgeError(f"cannot bind the CRTP ports {self.port_range()}: {exc}") from None
        self._thread = threading.Thread(target=self._run, name="crtp-bridge", daemon=True)
        self._thread.start()

    def _bind(self) -> None:
        self._sel = selectors.DefaultSelector()
        for u in self.ids:
            sk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sk.bind((self.host, self.ports[u]))
            sk.setblocking(False)
            self._socks[u] = sk
            self._sel.register(sk, selectors.EVENT_READ, u)
        if self.broadcast_port is not None:
            sk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sk.bind((self.host, self.broadcast_port))
            sk.setblocking(False)
            self._bsock = sk
            self._sel.register(sk, selectors.EVENT_READ, None)

    def port_range(self) -> str:
        """``first-last`` UDP ports of the units."""
        return f"{self.base_port}-{self.base_port + len(self.ids) - 1}"

    def uri(self, uid: str) -> str:
        """The cflib URI of a unit's endpoint."""
        return f"udp://{self.host}:{self.ports[uid]}"

    def ready_line(self) -> str:
        """The readiness line printed by the command-line entry."""
        b = self.broadcast_port if self.broadcast_port is not None else "-"
        return (f"{SitlKind.CRTP.prefix} swarm={self.swarm_key} units={len(self.ids)} "
                f"host={self.host} ports={self.port_range()} broadcast={b} "
                f"connect={','.join(self.endpoints)} latency={self.latency_s:g}")

    def stop(self) -> None:
        """Stop the thread and close the sockets and the session (idempotent)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.close()

    def close(self) -> None:
        for sk in list(self._socks.values()) + ([self._bsock] if self._bsock else []):
            try:
                sk.close()
            except OSError:
                pass
        self._socks.clear()
        self._bsock = None
        if self._sel is not None:
            try:
                self._sel.close()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self._sel = None
        session, self._session = self._session, None
        if session is not None:
            for sub in self._subs:
                try:
                    sub.undeclare()
                except Exception:  # noqa: BLE001 - closing anyway
                    pass
            self._subs.clear()
            self._pubs.clear()
            try:
                session.close()
            except Exception:  # noqa: BLE001 - closing anyway
                pass

    def __enter__(self) -> CrtpBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- Zenoh side
    def _on_sample(self, sample: Any) -> None:
        try:
            msg = P.decode(sample.payload.to_bytes())
        except P.ProtocolError:
            return
        self._inbox.put((type(msg).__name__, msg, time.monotonic()))

    def _take(self, kind: str, msg: Any, now: float) -> None:
        if kind == "StateBatch":
            for st in msg.states:
                fw = self.firmware.get(st.unit)
                if fw is not None:
                    fw.on_state(st)
                    self._last_state[st.unit] = now
            self._advance(msg.t, now)
        elif kind == "Clock":
            if msg.speed > 0:
                self._speed = float(msg.speed)
            self._advance(msg.t, now)
        elif kind == "Ack" and msg.status is P.AckStatus.REJECTED:
            text = f"{msg.unit}: SITL rejected {msg.acked_type:#x}: {msg.text}"
            self.sitl_rejections.append(text)
            log.info("%s", text)

    def _advance(self, t: float, now: float) -> None:
        if t >= self._clock_t:
            self._clock_t = float(t)
            self._clock_wall = now

    def sitl_time(self) -> float:
        """The SITL clock now, s (the latest time heard, run on at the SITL's speed)."""
        return self._clock_t + self._speed * max(0.0, time.monotonic() - self._clock_wall)

    def _publish(self, uid: str, cmd: P.Command) -> None:
        pub = self._pubs.get(uid)
        if pub is None:
            return
        self._seq += 1
        try:
            pub.put(P.encode(cmd, self._seq))
        except Exception as exc:  # noqa: BLE001 - a closing session
            log.warning("could not publish %s for %s: %s", type(cmd).__name__, uid, exc)

    def _publish_heartbeat(self) -> None:
        pub = self._pubs.get("hb")
        if pub is not None:
            try:
                pub.put(P.encode(P.FlightHeartbeat(time.time(), 0)))
            except Exception:  # noqa: BLE001 - a closing session
                pass

    # ---------------------------------------------------------------- CRTP side
    def is_silent(self, uid: str, now: float | None = None) -> bool:
        """True when the unit does not answer now (silenced, or no state from the SITL)."""
        at = self.silent_units.get(uid)
        if at is not None and self.sitl_time() >= at:
            return True
        last = self._last_state.get(uid)
        now = time.monotonic() if now is None else now
        return last is None or now - last > self.state_timeout_s

    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - reported, the bridge stops
            self.error = exc
            log.exception("the CRTP bridge stopped")

    def _loop(self) -> None:
        sel = self._sel
        assert sel is not None
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            timeout = 0.005
            if self._delay:
                timeout = max(0.0, min(timeout, self._delay[0][0] - now))
            for key, _ in sel.select(timeout):
                self._receive(key.fileobj, key.data)
            now = time.monotonic()
            while True:
                try:
                    kind, msg, at = self._inbox.get_nowait()
                except queue.Empty:
                    break
                self._take(kind, msg, at)
            t = self.sitl_time()
            # the delay line: packets due now
            while self._delay and self._delay[0][0] <= now:
                _, _, direction, uid, data = heapq.heappop(self._delay)
                if direction == "in":
                    self._process(uid, *data, t)
                elif direction == "bin":
                    self._process_broadcast(data, t)
                else:
                    self._send_now(uid, data)
            for uid, fw in self.firmware.items():
                fw.tick(t)
                for pk in fw.due_log_packets(t):
                    self._send(uid, pk)
            self._flush_commands()
            if now >= next_hb:
                self._publish_heartbeat()
                next_hb = now + self.heartbeat_period

    def _receive(self, sock: Any, uid: str | None) -> None:
        for _ in range(64):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.packets_in += 1
            if len(data) > MAX_DATAGRAM_BYTES:
                self.dropped_malformed += 1
                self._complain("oversized", f"a datagram of more than {MAX_DATAGRAM_BYTES} "
                                            f"bytes from {addr} dropped")
                continue
            if uid is None:  # broadcast
                self._later("bin", "", data)
                continue
            if self.is_silent(uid):
                self.dropped_silent += 1
                continue
            self._later("in", uid, (data, addr))

    def _complain(self, kind: str, text: str) -> None:
        held = self._complaints.allow(kind)
        if held is not None:
            log.warning("%s%s", text, f" ({held} more not logged)" if held else "")

    def _later(self, direction: str, uid: str, data: Any) -> None:
        if self.latency_s <= 0:
            t = self.sitl_time()
            if direction == "in":
                self._process(uid, *data, t)
            elif direction == "bin":
                self._process_broadcast(data, t)
            else:
                self._send_now(uid, data)
            return
        heapq.heappush(self._delay, (time.monotonic() + self.latency_s, next(self._order),
                                     direction, uid, data))

    def _process(self, uid: str, data: bytes, addr: tuple[str, int], t: float) -> None:
        fw = self.firmware[uid]
        noted = sum(fw.unsupported.values())
        try:
            replies = fw.handle(data, t)
            clean = bool(data) and sum(fw.unsupported.values()) == noted
        except Exception as exc:  # noqa: BLE001 - a bad packet never stops the endpoints
            self.dropped_malformed += 1
            self._complain("malformed", f"{uid}: packet {data[:8].hex()}... not handled: "
                                        f"{type(exc).__name__}: {exc}")
            replies, clean = [], False
        owner = self._client.get(uid)
        if addr != owner:
            if not clean:  # garbage from elsewhere: never answered, never takes the link
                self.dropped_foreign += 1
                self._complain("foreign", f"{uid}: malformed packet from {addr} not answered "
                                          f"(the endpoint answers {owner})")
                self._flush_commands()
                return
            self._client[uid] = addr  # a well-formed packet: this link is the vehicle's now
        for reply in replies:
            self._send(uid, reply)
        self._flush_commands()

    def _process_broadcast(self, data: bytes, t: float) -> None:
        if not data:
            return
        port, _ = split_header(data[0])
        if port != PORT_HL:
            self._complain("broadcast", f"broadcast packet on port {port} ignored (only the "
                                        "high-level commander listens to broadcasts here)")
            return
        for uid, fw in self.firmware.items():
            if not self.is_silent(uid):
                try:
                    fw.handle(data, t)  # broadcasts are not answered
                except Exception as exc:  # noqa: BLE001 - as _process
                    self.dropped_malformed += 1
                    self._complain("malformed", f"broadcast {data[:8].hex()}... not handled: "
                                                f"{type(exc).__name__}: {exc}")
        self._flush_commands()

    def _send(self, uid: str, data: bytes) -> None:
        if self.latency_s > 0:
            self._later("out", uid, data)
        else:
            self._send_now(uid, data)

    def _send_now(self, uid: str, data: bytes) -> None:
        addr = self._client.get(uid)
        sk = self._socks.get(uid)
        if addr is None or sk is None or self.is_silent(uid):
            return
        try:
            sk.sendto(data, addr)
            self.packets_out += 1
        except OSError:
            pass

    def _flush_commands(self) -> None:
        out, self._outbox = self._outbox, []
        for uid, cmd in out:
            self._publish(uid, cmd)


def run_crtp_bridge(
    swarm: Swarm,
    zenoh_endpoint: str | Sequence[str],
    *,
    base_port: int = BASE_PORT,
    latency_s: float = 0.0,
    silent_units: Mapping[str, float] | None = None,
    stop_event: threading.Event | None = None,
    print_ready: bool = True,
    **options: Any,
) -> int:
    """Run a :class:`CrtpBridge` until ``stop_event`` is set (or SIGINT); returns 0.

    Prints the readiness line (``READY transformars-crtp ...``) once the ports are open.
    Other keyword arguments go to :class:`CrtpBridge`.
    """
    bridge = CrtpBridge(swarm, zenoh_endpoint, base_port=base_port, latency_s=latency_s,
                        silent_units=silent_units, **options)
    bridge.start()
    if print_ready:
        print(bridge.ready_line(), flush=True)
    log.info("%s", bridge.ready_line())
    stop_event = stop_event or threading.Event()
    try:
        while not stop_event.wait(0.2):
            if bridge.error is not None:
                raise BridgeError(f"the CRTP bridge stopped: {bridge.error}")
    except KeyboardInterrupt:
        pass
    finally:
        bridge.stop()
    return 0
