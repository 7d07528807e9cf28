"""The Crazyflie backend: a :class:`flight.transport.Transport` over real cflib.

Every unit is a Crazyflie addressed by its swarm-file ``uri`` (``radio://...``, ``usb://0`` or
``udp://127.0.0.1:PORT`` for the SITL's CRTP endpoints), driven through cflib's own
:class:`cflib.crazyflie.Crazyflie`; only the optional broadcast link uses cflib's link driver
directly. :meth:`CflibTransport.connect` opens every link at once, starts the log blocks and runs
the pre-flight checks; commands go through the supervisor and the high-level commander; trajectories
are written in the background into the 4096-byte trajectory memory. Link loss marks the silent units
(and lands the others after a grace time if nobody commands them); docking is emulated; faults come
from the motor-saturation signature (:mod:`flight.detection`) or are played by
:meth:`CflibTransport.inject_fault`. The clock is the wall clock or the vehicles' log timestamps.
Details: docs/crtp.md ("Architecture", "Faults of Crazyflies")."""

from __future__ import annotations

import errno as _errno
import heapq
import itertools
import logging
import math
import os
import queue
import threading
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from flight.detection import (
    DetectedFault,
    DetectionParams,
    MotorSaturationWatch,
    Signature,
)
from flight.errors import CommandRejectedError, FlightError, LinkLostError
from flight.transport import (
    BufferedTransport,
    EventKind,
    LinkStatus,
    SetpointKind,
    StreamedSetpoint,
    TransportEvent,
    UnitState,
    close_quietly,
)
from transformars.vehicle_links.crtp import (
    MOTOR_FULL_SCALE,
    MOTOR_LOG_VARIABLES,
    TRAJECTORY_MEMORY_BYTES,
)
from transformars.vehicle_links.crtp import SupervisorInfo as _S

__all__ = ["CflibTransport", "PreflightError", "create_transport", "default_cache_dir",
           "supervisor_states"]

log = logging.getLogger("flight.cflib")


_ERRNO_NAMES = {v: k for k, v in vars(_errno).items() if k.startswith("E") and isinstance(v, int)}
_HL_NAMES = {0: "set_group_mask", 1: "takeoff", 2: "land", 3: "stop", 4: "go_to",
             5: "start_trajectory", 6: "define_trajectory", 7: "takeoff", 8: "land",
             9: "takeoff", 10: "land", 11: "spiral", 12: "go_to", 13: "start_trajectory"}


class PreflightError(FlightError):
    """A unit failed a pre-flight check; nothing took off (the message names the units)."""


def default_cache_dir() -> str:
    """Where cflib's TOC cache goes by default (``$XDG_CACHE_HOME/transformars/cflib-toc``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "transformars", "cflib-toc")


def supervisor_states(bits: int) -> list[str]:
    """Names of the supervisor states set in ``bits`` (cflib's ``Supervisor.STATES``)."""
    from cflib.crazyflie.supervisor import Supervisor

    return [name for k, name in enumerate(Supervisor.STATES) if bits & (1 << k)]


PARAM_ANSWER_S = 2.0
"""Wall s :meth:`CflibTransport.set_param` waits for the firmware's answer to a write."""

_drivers_lock = threading.Lock()


def _init_drivers() -> None:
    import cflib.crtp

    with _drivers_lock:
        if not cflib.crtp.CLASSES:
            cflib.crtp.init_drivers()


class _VehicleClock:
    """Transport time from the vehicles' log timestamps (s), run on between samples."""

    def __init__(self) -> None:
        self.ts: float | None = None
        self.at = 0.0
        self.first: tuple[float, float] | None = None
        self.rate = 1.0
        self.last_out = -math.inf

    def sample(self, ts: float, arrival: float) -> None:
        if self.first is None:
            self.first = (ts, arrival)
        if self.ts is None or ts > self.ts:
            self.ts, self.at = ts, arrival
            t0, a0 = self.first
            if arrival - a0 > 1.0:
                self.rate = max(1e-3, (ts - t0) / (arrival - a0))

    def now(self, mono: float) -> float:
        if self.ts is None:
            return 0.0
        t = self.ts + self.rate * max(0.0, mono - self.at)
        self.last_out = max(self.last_out, t)
        return self.last_out


@dataclass
class _Upload:
    trajectory_id: int
    byte_offset: int
    pieces: tuple[Any, ...]
    done: threading.Event = field(default_factory=threading.Event)
    ok: bool = False
    error: str = ""


@dataclass
class _Link:
    uid: str
    uri: str
    index: int
    home: np.ndarray
    faulty: bool
    cf: Any = None
    connected: threading.Event = field(default_factory=threading.Event)
    finished: threading.Event = field(default_factory=threading.Event)
    failed: str | None = None
    lost: str | None = None
    last_heard: float = 0.0
    ts_raw: int | None = None
    ts_wraps: int = 0
    pos: np.ndarray | None = None
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float = 0.0
    bits: int = 0
    vbat: float | None = None
    pm_state: int | None = None
    var: list[tuple[float, float, float, float]] = field(default_factory=list)
    group_mask: int = 0
    uploads: dict[int, _Upload] = field(default_factory=dict)
    jobs: queue.Queue = field(default_factory=queue.Queue)
    writer: threading.Thread | None = None
    mem: Any = None
    reported: set[str] = field(default_factory=set)
    ground_z: float = 0.0
    quality: float | None = None
    motor_watch: MotorSaturationWatch | None = None
    motors: tuple[float, ...] | None = None  # latest command per model rotor, 0..1
    motor_note: str = ""


class _Shim:
    """What cflib's HighLevelCommander needs of a Crazyflie, for the broadcast link."""

    class _Platform:
        def __init__(self, version: int) -> None:
            self.version = version

        def get_protocol_version(self) -> int:
            return self.version

    def __init__(self, link: Any, version: int) -> None:
        self.link = link
        self.platform = self._Platform(version)
        self.lock = threading.Lock()

    def send_packet(self, pk: Any) -> None:
        with self.lock:
            self.link.send_packet(pk)


class CflibTransport(BufferedTransport):
    """Crazyflies (real or the SITL's CRTP endpoints) through cflib.

    Parameters
    ----------
    swarm : transformars.model.Swarm
        Units with their ``uri``; cells give the expected start positions.
    cache_dir : str or None
        TOC cache directory (None: :func:`default_cache_dir`; ``""``: no cache).
    link_timeout_s : float
        Wall s without any packet from a unit before its link counts as lost.
    log_period_ms, motor_log_period_ms : int
        Periods of the position and motor log blocks, ms (10 ms steps).
    preflight : bool
        Run the pre-flight checks in :meth:`connect`.
    battery_min_v : float
        Lowest battery voltage accepted at pre-flight, V.
    position_tolerance_m : float
        Largest distance between a unit's position estimate and its cell, m.
    reset_estimator : bool
        Reset the Kalman estimator at pre-flight and wait (``estimator_timeout_s`` wall s at
        most) until it settles.
    estimator_timeout_s : float
    clock : str
        ``auto`` (vehicle on udp:// links, else wall), ``wall`` or ``vehicle``.
    broadcast_uri : str or None
        A CRTP link whose packets reach every unit (the SITL bridge's broadcast endpoint); moves
        then start on one packet with a group mask.
    latency_compensation : bool
        Send timed starts half the measured round trip early.
    upload_timeout_s : float
        Wall s a start waits for its trajectory upload.
    hold_s, land_speed_mps : float
        The transport's own fail-safe after a link loss: hold s, then land at m/s.
    failsafe_on_link_loss : bool
        Land the units still reachable when a link is lost, unless the caller commands them
        within ``failsafe_grace_s`` wall s.
    failsafe_grace_s : float
    link_quality_warn : float
        Radio link quality (%) below which an ``other`` event warns once per unit.
    detection : flight.detection.DetectionParams or None
        Thresholds of the motor-saturation signature (None: the defaults).
    motor_signature : bool
        Log the motors and detect saturated rotors.
    """

    trajectory_memory_bytes = TRAJECTORY_MEMORY_BYTES
    scheduled_start = True  # starts are sent at their start time on the transport clock
    docking = False
    slow_uploads = True  # memory writes over the radio: wait_uploads blocks until done
    injects_faults = True  # played on the flight side (inject_fault)
    streaming_setpoints = True  # the generic commander's setpoints (cflib's Commander)
    parameters = True  # the firmware's parameter table (cflib's Param)

    def __init__(
        self,
        swarm: Any,
        *,
        cache_dir: str | None = None,
        link_timeout_s: float = 0.9,
        log_period_ms: int = 20,
        preflight: bool = True,
        battery_min_v: float = 3.7,
        position_tolerance_m: float = 0.10,
        reset_estimator: bool = True,
        estimator_timeout_s: float = 5.0,
        clock: str = "auto",
        broadcast_uri: str | None = None,
        latency_compensation: bool = True,
        upload_timeout_s: float = 10.0,
        hold_s: float = 1.0,
        land_speed_mps: float = 0.3,
        failsafe_on_link_loss: bool = True,
        link_quality_warn: float = 25.0,
        failsafe_grace_s: float = 1.0,
        detection: DetectionParams | None = None,
        motor_log_period_ms: int = 50,
        motor_signature: bool = True,
        **ignored: Any,
    ) -> None:
        if ignored:
            log.info("cflib backend: options %s are not used", ", ".join(sorted(ignored)))
        self.swarm = swarm
        self._init_buffers(threading.RLock(), [u.id for u in swarm.units])
        missing = [u.id for u in swarm.units if not u.uri]
        if missing:
            raise CommandRejectedError(
                f"units {', '.join(missing)} have no uri in {swarm.path}: the cflib backend "
                "needs radio://, usb:// or udp:// addresses")
        starts = swarm.start_positions()  # cell centres, or independent vehicles' positions
        self._links: dict[str, _Link] = {}
        for k, u in enumerate(swarm.units):
            self._links[u.id] = _Link(u.id, str(u.uri), k, starts[k], bool(u.faulty))
        self.cache_dir = default_cache_dir() if cache_dir is None else cache_dir
        self.link_timeout_s = float(link_timeout_s)
        self.log_period_ms = int(log_period_ms)
        self.preflight_checks = bool(preflight)
        self.battery_min_v = float(battery_min_v)
        self.position_tolerance_m = float(position_tolerance_m)
        self.reset_estimator = bool(reset_estimator)
        self.estimator_timeout_s = float(estimator_timeout_s)
        if clock == "auto":
            clock = "vehicle" if all(lk.uri.startswith("udp://")
                                     for lk in self._links.values()) else "wall"
        if clock not in ("wall", "vehicle"):
            raise CommandRejectedError(f"clock must be auto, wall or vehicle, not {clock!r}")
        self.clock = clock
        self.broadcast_uri = broadcast_uri
        self.latency_compensation = bool(latency_compensation)
        self.upload_timeout_s = float(upload_timeout_s)
        self.hold_s = float(hold_s)
        self.land_speed_mps = float(land_speed_mps)
        self.failsafe_on_link_loss = bool(failsafe_on_link_loss)
        self.link_quality_warn = float(link_quality_warn)
        self.failsafe_grace_s = float(failsafe_grace_s)
        self.detection = detection or DetectionParams()
        self.motor_log_period_ms = int(motor_log_period_ms)
        self.motor_signature = bool(motor_signature)
        self._n_rotors = int(swarm.unit_type.n_rotors)

        self._init_state()

    def _init_state(self) -> None:
        """The locks, scheduler and bodies (grid-adjacent cells) of a transport not connected."""
        self._origin = _time.monotonic()
        self._vclock = _VehicleClock()
        self._sched: list[tuple[float, int, Callable[[], None]]] = []
        self._sched_cond = threading.Condition()
        self._order = itertools.count()
        self._bodies: dict[str, int] = {}
        self._next_body = 0
        self._bcast: Any = None
        self._bcast_hlc: Any = None
        self._group_bits: dict[frozenset[str], int] = {}
        self._failsafe_started = False
        self._lost_at = 0.0
        self._last_command = 0.0
        self._param_warned: set[tuple[str, str]] = set()
        self.connect_times: dict[str, float] = {}
        from transformars.grid import components

        cells = [tuple(u.cell) for u in self.swarm.units]
        for comp in components(cells):
            for k in comp:
                self._bodies[self._ids[k]] = self._next_body
            self._next_body += 1

    # ------------------------------------------------------------------ life cycle
    def connect(self, timeout_s: float = 30.0) -> None:
        """Open every link at once, start the logs, run the pre-flight checks; blocks.

        Raises
        ------
        LinkLostError
            Naming the units not reached within ``timeout_s`` wall s.
        PreflightError
            Naming the units that failed a pre-flight check and why.
        """
        if self._status is LinkStatus.UP:
            return
        from cflib.crazyflie import Crazyflie

        _init_drivers()
        t_start = _time.monotonic()
        deadline = t_start + float(timeout_s)
        cache = self.cache_dir or None
        for lk in self._links.values():
            lk.cf = Crazyflie(ro_cache=None, rw_cache=cache)
            self._hook(lk)
        for lk in self._links.values():
            lk.last_heard = _time.monotonic()
            lk.cf.open_link(lk.uri)
        for lk in self._links.values():
            while not lk.finished.is_set() and lk.failed is None:
                left = deadline - _time.monotonic()
                if left <= 0:
                    break
                lk.finished.wait(min(left, 0.05))
            if lk.finished.is_set():
                self.connect_times[lk.uid] = _time.monotonic() - t_start
        bad = [f"{lk.uid} ({lk.uri}: {lk.failed or 'no answer'})"
               for lk in self._links.values() if not lk.finished.is_set()]
        if bad:
            self._abort_connect()
            raise LinkLostError(
                f"flight refused, nothing took off: could not reach {', '.join(bad)} within "
                f"{timeout_s:g} s")
        try:
            # the high-level commander flies again: a streamed setpoint outranks it until
            # notifySetpointsStop, and the last link's close_link sent one (zero thrust)
            for lk in self._links.values():
                lk.cf.commander.send_notify_setpoint_stop()
            self._start_logs(deadline)
            if self.broadcast_uri:
                self._open_broadcast()
            with self._lock:
                self._status = LinkStatus.UP
                for lk in self._links.values():
                    lk.last_heard = _time.monotonic()
            if self.preflight_checks:
                self._preflight(deadline)
        except BaseException:
            self._abort_connect()
            raise
        self._start_thread(self._watchdog, "cflib-watchdog")
        self._start_thread(self._scheduler, "cflib-scheduler")
        for lk in self._links.values():
            lk.writer = threading.Thread(target=self._writer, args=(lk,), daemon=True,
                                         name=f"cflib-upload-{lk.uid}")
            lk.writer.start()

    def _abort_connect(self) -> None:
        self._status = LinkStatus.DISCONNECTED
        self._close_links()

    def _hook(self, lk: _Link) -> None:
        cf = lk.cf

        def heard(_pk: Any) -> None:
            lk.last_heard = _time.monotonic()

        def failed(uri: str, msg: str) -> None:
            lk.failed = (msg or "connection failed").strip().splitlines()[0]

        def lost(uri: str, msg: str) -> None:
            self._mark_lost([lk], (msg or "connection lost").strip().splitlines()[0])

        def quality(q: float) -> None:  # radio links only (cflib's link statistics)
            lk.quality = float(q)
            if q < self.link_quality_warn and "quality" not in lk.reported:
                lk.reported.add("quality")
                self._emit(EventKind.OTHER, (lk.uid,),
                           f"radio link quality of {lk.uid} down to {q:.0f} %")

        cf.packet_received.add_callback(heard)
        cf.link_statistics.link_quality_updated.add_callback(quality)
        cf.connected.add_callback(lambda uri: lk.connected.set())
        cf.fully_connected.add_callback(lambda uri: lk.finished.set())
        cf.connection_failed.add_callback(failed)
        cf.connection_lost.add_callback(lost)
        cf.add_port_callback(0x08, lambda pk: self._on_hl_reply(lk, pk))
        cf.add_port_callback(0x09, lambda pk: self._on_supervisor(lk, pk))

    def _start_logs(self, deadline: float) -> None:
        from cflib.crazyflie.log import LogConfig
        from cflib.crazyflie.mem import MemoryElement

        for lk in self._links.values():
            mems = lk.cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
            if not mems:
                raise PreflightError(f"{lk.uid} ({lk.uri}) has no trajectory memory: flight "
                                     "refused, nothing took off")
            lk.mem = mems[0]
            fast = LogConfig(name="tm_state", period_in_ms=self.log_period_ms)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
                         "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"):
                fast.add_variable(name, "float")
            fast.add_variable("supervisor.info", "uint16_t")
            slow = LogConfig(name="tm_status", period_in_ms=100)
            for name in ("pm.vbat", "stateEstimate.yaw", "kalman.varPX", "kalman.varPY",
                         "kalman.varPZ"):
                slow.add_variable(name, "float")
            slow.add_variable("pm.state", "int8_t")
            try:
                lk.cf.log.add_config(fast)
                lk.cf.log.add_config(slow)
            except (KeyError, AttributeError) as exc:
                raise PreflightError(f"{lk.uid} ({lk.uri}) cannot log what the flight needs: "
                                     f"{exc}; flight refused, nothing took off") from None
            fast.data_received_cb.add_callback(lambda ts, d, c, lk=lk: self._on_state(lk, ts, d))
            slow.data_received_cb.add_callback(lambda ts, d, c, lk=lk: self._on_status(lk, ts, d))
            fast.start()
            slow.start()
            if self.motor_signature:
                self._start_motor_log(lk)
        waiting = self._wait_all(lambda: [lk.uid for lk in self._links.values()
                                          if lk.pos is None or lk.vbat is None], deadline)
        if waiting:
            raise LinkLostError(f"flight refused, nothing took off: no position log from "
                                f"{', '.join(waiting)}")

    def _start_motor_log(self, lk: _Link) -> None:
        """Start the motor log and saturation watch of ``lk``, or note why the signature is off."""
        from cflib.crazyflie.log import LogConfig

        from transformars.rotor_numbering import CRAZYFLIE_MOTOR_OF_ROTOR

        if self._n_rotors != len(CRAZYFLIE_MOTOR_OF_ROTOR):
            lk.motor_note = (f"unit type has {self._n_rotors} rotors, a Crazyflie 4 motors: "
                             "no motor-saturation signature")
        else:
            toc = lk.cf.log.toc
            missing = [n for n in MOTOR_LOG_VARIABLES
                       if toc is None or toc.get_element(*n.split(".")) is None]
            if missing:
                lk.motor_note = (f"no {', '.join(missing)} in its log TOC (older firmware?): "
                                 "the motor-saturation signature is off for this unit")
        if lk.motor_note:
            log.info("%s: %s", lk.uid, lk.motor_note)
            return
        block = LogConfig(name="tm_motor", period_in_ms=self.motor_log_period_ms)
        for name in MOTOR_LOG_VARIABLES:
            block.add_variable(name, "uint16_t")
        try:
            lk.cf.log.add_config(block)
        except (KeyError, AttributeError) as exc:
            lk.motor_note = f"cannot log the motors ({exc}): motor-saturation signature off"
            log.info("%s: %s", lk.uid, lk.motor_note)
            return
        watch = MotorSaturationWatch(lk.uid, self._n_rotors, self.detection)
        if lk.faulty:
            # the swarm file's own fault is known: never reported again
            fault = next(u.fault for u in self.swarm.units if u.id == lk.uid)
            watch.failed.update(range(self._n_rotors) if fault == "unit" else fault)
        lk.motor_watch = watch
        # motor N -> model rotor k
        order = [CRAZYFLIE_MOTOR_OF_ROTOR[k] for k in range(self._n_rotors)]
        block.data_received_cb.add_callback(
            lambda ts, d, c, lk=lk, order=order: self._on_motors(lk, ts, d, order))
        block.start()

    def _on_motors(self, lk: _Link, ts: int, d: dict[str, float], order: list[int]) -> None:
        now = _time.monotonic()
        with self._cond:
            t = self._stamp(lk, ts, now)
            cmds = tuple(min(1.0, max(0.0, float(d[f"motor.m{m}"]) / MOTOR_FULL_SCALE))
                         for m in order)
            lk.motors = cmds
            watch = lk.motor_watch
            if watch is None:
                return
            found = watch.update(t, cmds, bool(lk.bits & _S.IS_FLYING))
            if found is not None:
                self._fault_found(lk, found)

    def _fault_found(self, lk: _Link, found: DetectedFault) -> None:
        """Queue the fault event and mark the unit faulty (call with the lock held)."""
        lk.faulty = True
        self._events.append(found.event())
        st = self._states.get(lk.uid)
        if st is not None and not st.faulty:
            self._states[lk.uid] = replace(st, faulty=True)
        log.info("%s", found.detail)
        self._cond.notify_all()

    def _open_broadcast(self) -> None:
        import cflib.crtp
        from cflib.crazyflie.high_level_commander import HighLevelCommander

        link = cflib.crtp.get_link_driver(self.broadcast_uri, None, lambda msg: None)
        if link is None:
            raise LinkLostError(f"no cflib driver for the broadcast link {self.broadcast_uri}")
        version = min(lk.cf.platform.get_protocol_version() for lk in self._links.values())
        self._bcast = _Shim(link, version)
        self._bcast_hlc = HighLevelCommander(self._bcast)

    def close(self) -> None:
        """Land the reachable airborne units (bounded wait: cflib's ``close_link`` sends zero
        thrust), then close every link (idempotent)."""
        if self._closing.is_set():
            return
        try:
            up = [u for u, s in self.states().items() if s.flying
                  and self._links[u].lost is None and self._links[u].cf is not None]
            if up and self._status is not LinkStatus.DISCONNECTED:
                self._land_now(up)
                end = _time.monotonic() + 5.0 + max(
                    (float(self._states[u].position[2]) for u in up), default=0.0
                ) / self.land_speed_mps
                while _time.monotonic() < end and any(
                        self.states()[u].flying for u in up if self._links[u].lost is None):
                    _time.sleep(0.05)
        finally:
            self._closing.set()
            with self._sched_cond:
                self._sched.clear()  # pending timed starts and played faults are dropped
                self._sched_cond.notify_all()
            for lk in self._links.values():
                lk.jobs.put(None)
            self._join_threads()
            self._close_links()
            self._set_closed()

    def _close_links(self) -> None:
        def close_one(lk: _Link) -> None:
            try:
                if lk.cf is not None:
                    lk.cf.close_link()
            except Exception as exc:  # noqa: BLE001 - closing anyway
                log.info("closing %s: %s", lk.uid, exc)

        ths = [threading.Thread(target=close_one, args=(lk,), daemon=True)
               for lk in self._links.values()]
        for th in ths:
            th.start()
        for th in ths:
            th.join(timeout=3.0)
        if self._bcast is not None:
            close_quietly(self._bcast.link.close)
            self._bcast = None

    # ------------------------------------------------------------------ pre-flight
    def _preflight(self, deadline: float) -> None:
        problems: list[str] = []
        links = list(self._links.values())
        for lk in links:
            bits = lk.bits
            why = []
            if bits & _S.IS_LOCKED:
                why.append("supervisor locked (reboot required)")
            if bits & (_S.IS_CRASHED | _S.IS_TUMBLED):
                why.append("crashed or tumbled")
            if not bits & _S.CAN_BE_ARMED and not bits & _S.IS_ARMED:
                why.append(f"supervisor says it cannot be armed ({supervisor_states(bits)})")
            if lk.vbat is not None and lk.vbat < self.battery_min_v:
                why.append(f"battery {lk.vbat:.2f} V below {self.battery_min_v:.2f} V")
            if why:
                problems.append(f"{lk.uid}: {'; '.join(why)}")
        if not problems and self.reset_estimator:
            for lk in links:
                lk.cf.param.set_value("kalman.resetEstimation", "1")
            _time.sleep(0.1)
            t_reset = _time.monotonic()
            for lk in links:
                lk.cf.param.set_value("kalman.resetEstimation", "0")
                with self._lock:
                    lk.var = []
            end = min(deadline, t_reset + self.estimator_timeout_s)
            waiting = list(links)
            while waiting and _time.monotonic() < end:
                waiting = [lk for lk in waiting if not self._settled(lk)]
                if waiting:
                    _time.sleep(0.05)
            for lk in waiting:
                problems.append(f"{lk.uid}: the position estimate did not settle within "
                                f"{self.estimator_timeout_s:g} s of the estimator reset")
        if not problems:
            for lk in links:
                with self._lock:
                    pos = None if lk.pos is None else lk.pos.copy()
                if pos is None:
                    problems.append(f"{lk.uid}: no position estimate")
                    continue
                d = float(np.linalg.norm(pos - lk.home))
                if d > self.position_tolerance_m:
                    problems.append(
                        f"{lk.uid}: position estimate ({pos[0]:.2f}, {pos[1]:.2f}, "
                        f"{pos[2]:.2f}) m is {d:.2f} m from its cell at ({lk.home[0]:.2f}, "
                        f"{lk.home[1]:.2f}, {lk.home[2]:.2f}) m (tolerance "
                        f"{self.position_tolerance_m:g} m)")
                lk.ground_z = float(pos[2])
        if problems:
            raise PreflightError("flight refused before take-off, nothing took off: "
                                 + "; ".join(problems))

    def _settled(self, lk: _Link, threshold: float = 1e-3, samples: int = 10) -> bool:
        with self._lock:
            var = list(lk.var[-samples:])
        if len(var) < samples:
            return False
        arr = np.asarray([v[1:] for v in var])
        return bool(np.all(arr.max(axis=0) - arr.min(axis=0) < threshold))

    # ------------------------------------------------------------------ receiving
    def _stamp(self, lk: _Link, ts: int, arrival: float) -> float:
        if lk.ts_raw is not None and ts < lk.ts_raw and lk.ts_raw - ts > 0x800000:
            lk.ts_wraps += 1
        lk.ts_raw = ts
        t = (ts + lk.ts_wraps * 0x1000000) / 1000.0
        if self.clock == "vehicle":
            self._vclock.sample(t, arrival)
            return t
        return arrival - self._origin

    def _on_state(self, lk: _Link, ts: int, d: dict[str, float]) -> None:
        with self._cond:
            t = self._stamp(lk, ts, _time.monotonic())
            lk.pos = np.array([d["stateEstimate.x"], d["stateEstimate.y"], d["stateEstimate.z"]])
            lk.vel = np.array([d["stateEstimate.vx"], d["stateEstimate.vy"],
                               d["stateEstimate.vz"]])
            bits = int(d["supervisor.info"])
            self._note_bits(lk, bits, t)
            lk.bits = bits
            st = UnitState(
                unit=lk.uid, t=t, position=lk.pos.copy(), velocity=lk.vel.copy(), yaw=lk.yaw,
                flying=bool(bits & _S.IS_FLYING), body=self._bodies.get(lk.uid, -1),
                faulty=lk.faulty, cm=None, mode=self._mode(bits), supervisor=bits,
                battery_v=lk.vbat, pm_state=lk.pm_state,
            )
            listeners = self._store_states([st])
        for fn in listeners:
            fn(st)

    def _on_status(self, lk: _Link, ts: int, d: dict[str, float]) -> None:
        with self._cond:
            lk.vbat = float(d["pm.vbat"])
            lk.pm_state = int(d["pm.state"])
            lk.yaw = math.radians(float(d["stateEstimate.yaw"]))
            lk.var.append((_time.monotonic(), float(d["kalman.varPX"]),
                           float(d["kalman.varPY"]), float(d["kalman.varPZ"])))
            del lk.var[:-50]
            self._cond.notify_all()

    @staticmethod
    def _mode(bits: int) -> str:
        if bits & _S.IS_CRASHED:
            return "crashed"
        if bits & _S.IS_LOCKED:
            return "locked"
        if bits & _S.IS_FLYING:
            return "flying"
        return "armed" if bits & _S.IS_ARMED else "idle"

    def _note_bits(self, lk: _Link, bits: int, t: float) -> None:
        if bits & (_S.IS_CRASHED | _S.IS_TUMBLED) and "crash" not in lk.reported:
            lk.reported.add("crash")
            self._emit(EventKind.CRASH, (lk.uid,), f"{lk.uid}'s supervisor reports a crash",
                       {"supervisor": supervisor_states(bits)}, t=t)
        if bits & _S.IS_LOCKED and "locked" not in lk.reported:
            lk.reported.add("locked")
            self._emit(EventKind.OTHER, (lk.uid,), f"{lk.uid}'s supervisor is locked "
                       "(emergency stop; reboot required)", t=t)
        if lk.bits & _S.IS_FLYING and not bits & _S.IS_FLYING:
            self._emit(EventKind.LANDED, (lk.uid,), f"{lk.uid} is on the ground", t=t)

    def _on_hl_reply(self, lk: _Link, pk: Any) -> None:
        data = bytes(pk.data)
        if len(data) < 4 or data[3] == 0:
            return
        what = _HL_NAMES.get(data[0], f"command {data[0]}")
        code = _ERRNO_NAMES.get(data[3], str(data[3]))
        hint = " (the supervisor does not allow flight: not armed, locked or crashed)" \
            if data[3] == _errno.EBUSY else ""
        self._emit(EventKind.REJECTED, (lk.uid,), f"{lk.uid} refused high-level {what}: "
                   f"{code}{hint}", {"errno": int(data[3])})

    def _on_supervisor(self, lk: _Link, pk: Any) -> None:
        data = bytes(pk.data)
        if pk.channel == 1 and len(data) >= 3 and data[0] == 0x81 and not data[1]:
            self._emit(EventKind.REJECTED, (lk.uid,),
                       f"{lk.uid} refused to arm (supervisor: {supervisor_states(lk.bits)})")

    # ------------------------------------------------------------------ link watchdog
    def _mark_lost(self, links: Sequence[_Link], reason: str) -> None:
        """A ``link_lost`` event naming ``links``' units; once every link is lost the status is LOST
        and the event names no unit."""
        fresh = []
        with self._cond:
            for lk in links:
                if lk.lost is None:
                    lk.lost = reason
                    fresh.append(lk)
            if not fresh or self._status is not LinkStatus.UP:
                return
            names = tuple(lk.uid for lk in fresh)
            everyone = all(lk.lost is not None for lk in self._links.values())
            if everyone:
                self._status = LinkStatus.LOST
            self._events.append(TransportEvent(
                EventKind.LINK_LOST, self.time(), () if everyone else names,
                f"link to {'every unit' if everyone else ', '.join(names)} lost "
                f"({', '.join(names)}): {reason}", {"reason": reason, "units": list(names)}))
            self._cond.notify_all()
            start = (self.failsafe_on_link_loss and not everyone and not self._failsafe_started
                     and not self._closing.is_set())
            self._failsafe_started = self._failsafe_started or start
            self._lost_at = _time.monotonic()
        if start:
            th = threading.Thread(target=self._link_failsafe, daemon=True,
                                  name="cflib-failsafe")
            th.start()

    def _watchdog(self) -> None:
        period = 0.05
        prev = _time.monotonic()
        while not self._closing.wait(period):
            now = _time.monotonic()
            late, prev = now - prev > 4 * period, now
            if late:
                # this process was starved (CPU, GIL): the links' receive threads were too, so
                # silence measured now says nothing about the vehicles; look again next turn
                continue
            silent = [lk for lk in self._links.values()
                      if lk.lost is None and now - lk.last_heard > self.link_timeout_s]
            if silent:
                worst = max(now - lk.last_heard for lk in silent)
                self._mark_lost(silent, f"nothing heard for {worst:.2f} s (timeout "
                                        f"{self.link_timeout_s:g} s)")

    def _link_failsafe(self) -> None:
        """Hold, then land, the reachable airborne units unless the caller commands them within
        ``failsafe_grace_s`` of the loss."""
        lost_at = self._lost_at
        _time.sleep(self.failsafe_grace_s)
        if self._last_command > lost_at or self._closing.is_set():
            return  # someone is flying them
        up = [u for u, s in self.states().items() if s.flying and self._links[u].lost is None]
        if not up:
            return
        self._emit(EventKind.OTHER, up, f"transport fail-safe after link loss: "
                   f"{', '.join(up)} hold {self.hold_s:g} s, then land")
        self._hold_now(up)
        _time.sleep(self.hold_s)
        self._land_now([u for u in up if self._links[u].lost is None])

    # ------------------------------------------------------------------ sending helpers
    def _check(self, units: Sequence[str]) -> tuple[list[str], list[str]]:
        """(reachable, lost) among ``units``; raises for unknown units or a closed link."""
        us = self._known(units)
        if self._status is LinkStatus.DISCONNECTED:
            raise LinkLostError("the cflib transport is not connected")
        if self._status is LinkStatus.LOST:
            raise LinkLostError("the links to every unit are lost")
        self._last_command = _time.monotonic()
        live = [u for u in us if self._links[u].lost is None]
        return live, [u for u in us if self._links[u].lost is not None]

    @staticmethod
    def _raise_lost(lost: Sequence[str], live: Sequence[str]) -> None:
        if lost:
            sent = f"; sent to {', '.join(live)}" if live else ""
            raise LinkLostError(f"link to {', '.join(lost)} is lost{sent}")

    def _group_mask(self, units: Sequence[str]) -> int | None:
        """A group mask addressing exactly ``units`` on the broadcast link, or None."""
        if self._bcast_hlc is None:
            return None
        key = frozenset(units)
        if key == frozenset(self._ids) and all(lk.lost is None for lk in self._links.values()):
            return 0  # everyone; once a link is lost, group bits keep the lost unit out
        if key in self._group_bits:
            return self._group_bits[key]
        used = set(self._group_bits.values())
        free = [1 << b for b in range(8) if (1 << b) not in used]
        if not free:
            return None
        bit = free[0]
        # give the members the new bit; wait for their answers so the broadcast is not early
        waits = []
        for u in units:
            lk = self._links[u]
            lk.group_mask |= bit
            ev = threading.Event()

            def done(pk: Any, ev: threading.Event = ev, mask: int = lk.group_mask) -> None:
                d = bytes(pk.data)
                if len(d) >= 2 and d[0] == 0 and d[1] == mask:
                    ev.set()

            waits.append((lk, ev, done))
            lk.cf.add_port_callback(0x08, done)
            lk.cf.high_level_commander.set_group_mask(lk.group_mask)
        ok = all(ev.wait(1.0) for _, ev, _ in waits)
        for lk, _, done in waits:
            lk.cf.remove_port_callback(0x08, done)
        if not ok:
            return None
        self._group_bits[key] = bit
        return bit

    def _hl_send(self, units: Sequence[str], fn: Callable[[Any, int], None]) -> None:
        """Call ``fn(high_level_commander, group_mask)`` on one broadcast or on each unit."""
        mask = self._group_mask(units) if len(units) > 1 else None
        if mask is not None and self._bcast_hlc is not None:
            fn(self._bcast_hlc, mask)
            return
        for u in units:
            lk = self._links[u]
            if lk.lost is None:
                fn(lk.cf.high_level_commander, 0)

    def _reachable(self, units: Sequence[str]) -> list[tuple[_Link, UnitState]]:
        """The links and latest states of those of ``units`` reachable and heard."""
        st = self.states()
        return [(self._links[u], st[u]) for u in units
                if u in st and self._links[u].lost is None]

    def _hold_now(self, units: Sequence[str]) -> None:
        for lk, s in self._reachable(units):
            x, y, z = (float(v) for v in s.position)
            lk.cf.high_level_commander.go_to(x, y, z, s.yaw, 1.0)

    def _land_now(self, units: Sequence[str]) -> None:
        for lk, s in self._reachable(units):
            h = max(0.0, float(s.position[2]) - lk.ground_z)
            lk.cf.high_level_commander.land(lk.ground_z, max(1.0, h / self.land_speed_mps),
                                            yaw=None)

    # ------------------------------------------------------------------ commands
    def arm(self, units: Sequence[str], armed: bool = True) -> None:
        """Arming request to each supervisor; a refusal comes back as a ``rejected`` event."""
        us, lost = self._check(units)
        for u in us:
            self._links[u].cf.supervisor.send_arming_request(bool(armed))
        self._raise_lost(lost, us)

    def _hl_command(self, units: Sequence[str], fn: Callable[[Any, int], None]) -> None:
        """``fn(hlc, group_mask)`` to the reachable ``units``, then raise for the lost ones."""
        us, lost = self._check(units)
        self._hl_send(us, fn)
        self._raise_lost(lost, us)

    def takeoff(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """High-level take-off to ``height_m`` (absolute z, m) in ``duration_s`` s."""
        self._hl_command(units, lambda hlc, g: hlc.takeoff(float(height_m), float(duration_s),
                                                            group_mask=g, yaw=None))

    def land(self, units: Sequence[str], height_m: float, duration_s: float) -> None:
        """High-level landing to ``height_m`` (absolute z, m) in ``duration_s`` s."""
        self._hl_command(units, lambda hlc, g: hlc.land(float(height_m), float(duration_s),
                                                         group_mask=g, yaw=None))

    def go_to(self, units: Sequence[str], goal: Sequence[float], yaw: float,
              duration_s: float, *, relative: bool = False) -> None:
        """High-level go-to ``goal`` (m) and ``yaw`` (rad) in ``duration_s`` s."""
        x, y, z = (float(v) for v in goal)
        self._hl_command(units, lambda hlc, g: hlc.go_to(
            x, y, z, float(yaw), float(duration_s), relative=bool(relative), group_mask=g))

    def send_setpoint(self, unit: str, setpoint: StreamedSetpoint) -> None:
        """Stream one setpoint through cflib's commander (outranks the high-level commander)."""
        us, lost = self._check([unit])
        self._raise_lost(lost, us)
        cmd = self._links[unit].cf.commander
        sp = setpoint
        deg = math.degrees
        if sp.kind is SetpointKind.POSITION:
            cmd.send_position_setpoint(*sp.position, deg(sp.yaw))
        elif sp.kind is SetpointKind.VELOCITY_WORLD:
            cmd.send_velocity_world_setpoint(*sp.velocity, deg(sp.yaw_rate))
        elif sp.kind is SetpointKind.HOVER:
            cmd.send_hover_setpoint(sp.velocity[0], sp.velocity[1], deg(sp.yaw_rate), sp.z)
        else:
            # a yaw-only attitude (the thrust direction follows from the acceleration); the
            # firmware reads the rates as milliradians/s after cflib's x1000: pass rad/s
            q = (0.0, 0.0, math.sin(sp.yaw / 2.0), math.cos(sp.yaw / 2.0))
            cmd.send_full_state_setpoint(sp.position, sp.velocity, sp.acceleration, q,
                                         *sp.omega)

    def notify_setpoints_stop(self, units: Sequence[str], remain_valid_ms: int = 100) -> None:
        """``notifySetpointsStop`` to each unit: its high-level commander flies again."""
        us, lost = self._check(units)
        for u in us:
            self._links[u].cf.commander.send_notify_setpoint_stop(int(remain_valid_ms))
        self._raise_lost(lost, us)

    def set_param(self, unit: str, name: str, value: float) -> None:
        """Set firmware parameter ``name`` and wait (``PARAM_ANSWER_S`` wall s at most, then a
        warning) for the answer; a name the TOC lacks, or a read-only one, warns once and is
        ignored."""
        us, lost = self._check([unit])
        self._raise_lost(lost, us)
        param = self._links[unit].cf.param
        group, _, short = name.partition(".")
        answered = threading.Event()

        def on_answer(_name: str, _value: str) -> None:
            answered.set()

        param.add_update_callback(group=group, name=short or None, cb=on_answer)
        try:
            param.set_value(name, value)
        except KeyError:
            self._warn_param(unit, name)
            return
        except AttributeError:
            self._warn_param(unit, name, "is read-only")
            return
        else:
            if not answered.wait(PARAM_ANSWER_S):
                log.warning("%s: no answer to setting %s within %g s", unit, name,
                            PARAM_ANSWER_S)
        finally:
            param.remove_update_callback(group, short or None, on_answer)

    def get_param(self, unit: str, name: str) -> float | None:
        """cflib's copy of firmware parameter ``name`` (None, warned once, if the TOC lacks it)."""
        us, lost = self._check([unit])
        self._raise_lost(lost, us)
        try:
            value = self._links[unit].cf.param.get_value(name)
        except KeyError:
            self._warn_param(unit, name)
            return None
        return float(value)

    def _warn_param(self, unit: str, name: str, why: str = "is not in its firmware") -> None:
        if (unit, name) not in self._param_warned:
            self._param_warned.add((unit, name))
            log.warning("%s: parameter %s %s (ignored)", unit, name, why)

    def upload_trajectory(self, unit: str, trajectory_id: int, pieces: Sequence[Any],
                          byte_offset: int = 0) -> None:
        """Queue ``pieces`` for the memory at ``byte_offset`` (bytes) as trajectory
        ``trajectory_id``; returns at once (starts and :meth:`wait_uploads` wait for it)."""
        live, lost = self._check([unit])
        self._raise_lost(lost, ())
        (u,) = live
        self._check_fit(u, len(pieces), int(byte_offset))
        if not 0 <= int(trajectory_id) < 31:
            raise CommandRejectedError(f"trajectory id {trajectory_id} outside 0..30")
        job = _Upload(int(trajectory_id), int(byte_offset), tuple(pieces))
        lk = self._links[u]
        with self._lock:
            lk.uploads[job.trajectory_id] = job
        lk.jobs.put(job)

    def _writer(self, lk: _Link) -> None:
        from cflib.crazyflie.mem import Poly4D

        while True:
            job = lk.jobs.get()
            if job is None or self._closing.is_set():
                return
            try:
                traj = []
                for p in job.pieces:
                    c = np.asarray(p.coeffs, dtype=float)
                    traj.append(Poly4D(float(p.duration), Poly4D.Poly(list(c[0])),
                                       Poly4D.Poly(list(c[1])), Poly4D.Poly(list(c[2])),
                                       Poly4D.Poly(list(c[3]))))
                written = self._write_memory(lk, traj, job.byte_offset)
                if written is None:
                    job.error = f"memory write not acknowledged within {self.upload_timeout_s:g} s"
                elif not written:
                    job.error = ("the trajectory memory refused the write (EIO: past its "
                                 f"{self.trajectory_memory_bytes} bytes)")
                else:
                    lk.cf.high_level_commander.define_trajectory(
                        job.trajectory_id, job.byte_offset, len(job.pieces))
                    job.ok = True
            except Exception as exc:  # noqa: BLE001 - reported to the start that needs it
                job.error = f"upload failed: {exc}"
            if job.error:
                self._emit(EventKind.REJECTED, (lk.uid,), f"upload of trajectory "
                           f"{job.trajectory_id} to {lk.uid} at byte {job.byte_offset}: "
                           f"{job.error}")
            job.done.set()

    def _write_memory(self, lk: _Link, traj: list[Any], offset: int) -> bool | None:
        """Write Poly4D records: True written, False refused, None no answer in time."""
        done = threading.Event()
        result: list[bool] = []

        def ok(mem: Any, addr: int) -> None:
            result.append(True)
            done.set()

        def fail(mem: Any, addr: int) -> None:
            result.append(False)
            done.set()

        lk.mem.trajectory = traj
        lk.mem.write_data(ok, write_failed_cb=fail, start_addr=offset)
        if not done.wait(self.upload_timeout_s):
            return None
        return result[0]

    def wait_uploads(self, timeout_s: float | None = None) -> None:
        end = _time.monotonic() + (self.upload_timeout_s if timeout_s is None else timeout_s)
        with self._lock:
            jobs = [(lk.uid, j) for lk in self._links.values() for j in lk.uploads.values()]
        for uid, j in jobs:
            self._wait_job(uid, j, end)

    def _wait_job(self, uid: str, job: _Upload, end: float) -> None:
        """Wait until monotonic ``end`` for ``job``; CommandRejectedError if unfinished or
        failed."""
        if not job.done.wait(max(0.0, end - _time.monotonic())):
            raise CommandRejectedError(f"upload of trajectory {job.trajectory_id} to {uid} not "
                                       "finished in time")
        if not job.ok:
            raise CommandRejectedError(
                f"upload of trajectory {job.trajectory_id} to {uid} failed: {job.error}")

    def start_trajectory(self, units: Sequence[str], trajectory_id: int, *,
                         start_time: float | None = None, time_scale: float = 1.0,
                         relative: bool = False, reverse: bool = False) -> None:
        """Start trajectory ``trajectory_id`` at transport time ``start_time`` (s; None: now), once
        its uploads are written (bounded: CommandRejectedError), half a round trip early with
        latency compensation, on one broadcast when possible."""
        us, lost = self._check(units)
        tid = int(trajectory_id)
        for u in us:
            job = self._links[u].uploads.get(tid)
            if job is None:
                raise CommandRejectedError(f"trajectory {tid} was never uploaded to {u}")
            self._wait_job(u, job, _time.monotonic() + self.upload_timeout_s)

        def fire() -> None:
            if self._status is not LinkStatus.UP:
                return
            live = [u for u in us if self._links[u].lost is None]
            self._hl_send(live, lambda hlc, g: hlc.start_trajectory(
                tid, float(time_scale), relative_position=bool(relative),
                reversed=bool(reverse), group_mask=g))

        due = None if start_time is None else float(start_time) - (
            self._half_rtt(us) if self.latency_compensation else 0.0)
        self._at(due, fire)
        self._raise_lost(lost, us)

    def _at(self, due: float | None, fn: Callable[[], None]) -> None:
        """Call ``fn`` at transport time ``due`` (s; None or past: now) from the scheduler."""
        if due is None or due <= self.time():
            fn()
            return
        with self._sched_cond:
            heapq.heappush(self._sched, (due, next(self._order), fn))
            self._sched_cond.notify_all()

    def _half_rtt(self, units: Sequence[str]) -> float:
        """Half the largest cflib latency of ``units``, transport s."""
        worst = 0.0
        for u in units:
            cf = self._links[u].cf
            try:
                worst = max(worst, float(cf.link_statistics.latency.latency))
            except Exception:  # noqa: BLE001 - no statistics yet
                pass
        return worst / 2000.0 * self._rate()

    def _scheduler(self) -> None:
        while not self._closing.is_set():
            with self._sched_cond:
                if not self._sched:
                    self._sched_cond.wait(0.05)
                    continue
                due = self._sched[0][0]
                now = self.time()
                if now < due:
                    self._sched_cond.wait(min((due - now) / self._rate(), 0.002))
                    continue
                _, _, fn = heapq.heappop(self._sched)
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - reported as an event
                self._emit(EventKind.REJECTED, (), f"timed start failed: {exc}")

    def inject_fault(self, unit: str, *, rotors: Sequence[int] | None = None,
                     at_time: float | None = None) -> None:
        """Play a fault on the flight side (the Crazyflie flies on): at transport time ``at_time``
        (s; None: now) the unit's ``fault`` event (signature ``played``) is queued and it is
        ``faulty`` from then on; dropped by :meth:`close` while pending.

        Raises
        ------
        CommandRejectedError
            For an unknown unit or a rotor index out of range.
        LinkLostError
            When the transport is not connected.
        """
        if unit not in self._links:
            raise CommandRejectedError(f"unknown unit {unit!r}")
        if rotors is None:
            fault: object = "unit"
        else:
            rs = sorted({int(k) for k in rotors})
            bad = [k for k in rs if not 0 <= k < self._n_rotors]
            if not rs or bad:
                raise CommandRejectedError(
                    f"rotors {list(rotors)} of {unit}: expected indices in "
                    f"0..{self._n_rotors - 1}")
            fault = tuple(rs)
        if self._status is LinkStatus.DISCONNECTED or self._closing.is_set():
            raise LinkLostError("the cflib transport is not connected")
        lk = self._links[unit]
        due = self.time() if at_time is None else float(at_time)

        def fire() -> None:
            if self._closing.is_set():
                return
            with self._cond:
                watch = lk.motor_watch
                if watch is not None:
                    watch.failed.update(range(self._n_rotors) if fault == "unit" else fault)
                what = "whole unit failed" if fault == "unit" else (
                    f"rotor{'s' if len(fault) > 1 else ''} "
                    f"{', '.join(map(str, fault))} failed")
                self._fault_found(lk, DetectedFault(
                    unit, fault, due, self.time(), Signature.PLAYED,
                    f"{unit}: {what} (played by the flight side: the Crazyflie itself is "
                    "healthy and flies on)"))

        self._at(due, fire)

    def dock(self, units: Sequence[str]) -> None:
        """Emulated: the units' bodies become one formation (no docking hardware)."""
        us = self._contact_units(units, dock=True)
        self._check(us)
        with self._lock:
            old = {self._bodies[u] for u in us}
            new = self._next_body
            self._next_body += 1
            for u, b in self._bodies.items():
                if b in old:
                    self._bodies[u] = new
        self._emit(EventKind.DOCK, us, "emulated: Crazyflies have no docking hardware; they "
                   "fly on as one formation")

    def undock(self, units: Sequence[str]) -> None:
        """Emulated: ``units`` leave their formation and form their own (no hardware)."""
        us = self._contact_units(units, dock=False)
        self._check(us)
        with self._lock:
            new = self._next_body
            self._next_body += 1
            for u in us:
                self._bodies[u] = new
        self._emit(EventKind.UNDOCK, us, "emulated: Crazyflies have no docking hardware; the "
                   "group flies on alone")

    def stop(self, units: Sequence[str]) -> None:
        """Hold: a 1 s go-to to each unit's measured position (high-level ``stop`` cuts motors)."""
        us, lost = self._check(units)
        self._hold_now(us)
        self._raise_lost(lost, us)

    def emergency_stop(self, units: Sequence[str] | None = None) -> None:
        """Supervisor emergency stop to the reachable ``units`` (None: all; locked until reboot); a
        failing link is logged, not raised."""
        links = (list(self._links.values()) if units is None
                 else [self._links[u] for u in self._known(units)])
        for lk in links:
            try:
                if lk.cf is not None and lk.cf.link is not None:
                    lk.cf.supervisor.send_emergency_stop()
            except Exception as exc:  # noqa: BLE001 - best effort on every link
                log.warning("emergency stop to %s: %s", lk.uid, exc)

    # ------------------------------------------------------------------ state, link, time
    def silence_s(self) -> float:
        """Wall s since the least recently heard unit was heard."""
        now = _time.monotonic()
        return max((now - lk.last_heard for lk in self._links.values()), default=0.0)

    def time(self) -> float:
        """The transport clock, s (wall or the vehicles', see ``clock``)."""
        if self.clock == "vehicle":
            with self._lock:
                return self._vclock.now(_time.monotonic())
        return _time.monotonic() - self._origin

    def wait_until(self, t: float) -> None:
        self._sleep_until(t, self._rate, lambda: "the links to every unit are lost")

    def _rate(self) -> float:
        """Transport seconds per wall second (the vehicles' clock may run faster)."""
        return self._vclock.rate if self.clock == "vehicle" else 1.0

    # ------------------------------------------------------------------ introspection
    def crazyflie(self, unit: str) -> Any:
        """The unit's :class:`cflib.crazyflie.Crazyflie` (connected)."""
        return self._links[unit].cf

    def supervisor_bits(self, unit: str) -> int:
        """The unit's latest ``supervisor.info`` bit field."""
        return self._links[unit].bits

    def motor_commands(self, unit: str) -> tuple[float, ...] | None:
        """Latest motor commands per model rotor, 0..1 of full scale (None: no motor log yet)."""
        with self._lock:
            return self._links[unit].motors

    def motor_detection(self, unit: str) -> bool:
        """True when the motor-saturation signature watches ``unit``."""
        return self._links[unit].motor_watch is not None

    def motor_note(self, unit: str) -> str:
        """Why the motor-saturation signature is off for ``unit`` ("" when it is on)."""
        return self._links[unit].motor_note


def create_transport(swarm: Any, **options: Any) -> CflibTransport:
    """Registry entry: :class:`CflibTransport` for ``swarm`` with ``options``."""
    return CflibTransport(swarm, **options)
