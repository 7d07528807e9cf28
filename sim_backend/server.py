"""The SITL server: a :class:`~sim_backend.sim.Sim` served over Zenoh (the protocol's key space).

One thread does everything with the simulation (decode, apply, step, publish); Zenoh's
callbacks only push ``(key, bytes)`` into an inbox queue, so no lock is needed and the order
in which messages arrived is the order in which they act. Malformed or out-of-version messages
are counted (``malformed`` in the SITL heartbeat), logged and published as MALFORMED events,
those at most :data:`COMPLAINTS_PER_S` a second (every one is counted); a message larger than
:data:`MAX_MESSAGE_BYTES` is refused unread, and a flood is handled in batches so that the
clock keeps stepping. Nothing on the key space can stop the server except a Shutdown message
or a signal.

``run_server(swarm, options)`` is the Python entry; ``python -m sim_backend SWARM ...`` and
``transformars sim SWARM ...`` are the command-line ones. Once subscribed, the server prints one
readiness line on stdout::

    READY transformars-sim swarm=<name> units=<n> listen=<endpoints> connect=<endpoints>

so that a parent process (``transformars fly``) knows when to connect.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from sim_backend import protocol as p
from sim_backend.brake import BRAKE_ACCELERATION, BRAKE_JERK
from sim_backend.complaints import Complaints
from sim_backend.dynamics import PHYSICS
from sim_backend.ready import SitlKind
from sim_backend.sim import Sim, SimOptions
from sim_backend.world import WorldConfig
from transformars.model import Swarm

__all__ = ["ServerOptions", "SimServer", "run_server", "zenoh_config", "DEFAULT_LISTEN",
           "LOCKSTEP_HEARTBEAT_TIMEOUT_S"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"

log = logging.getLogger("sim_backend")

MAX_MESSAGE_BYTES = 64 * 1024
"""Largest message read, bytes (the largest the protocol holds, a 31-piece upload, is 4 KiB)."""

INBOX_LIMIT = 100_000
"""Messages waiting to be handled beyond which new ones are refused unread (and counted)."""

DRAIN_BATCH = 5_000
"""Messages handled in one go before the loop steps the clock again."""

COMPLAINTS_PER_S = 5
"""Log lines (and MALFORMED / REJECTED events) per kind and second at most; every one is
counted in the heartbeat."""


LOCKSTEP_HEARTBEAT_TIMEOUT_S = 5.0
"""Lock-step: wall s without the flight heartbeat before the units hold (then land, the clock
freed). The SITL clock stands still while the flight side is silent, so nothing flies on
meanwhile; a busy flight process (a long plan in the air on a loaded machine) must not count
as a dead one, which the real-time 0.5 s would."""

@dataclass(frozen=True)
class ServerOptions:
    """Options of the SITL server (the CLI's flags).

    Attributes
    ----------
    speed : float
        SITL seconds per wall second (1 real time; 0 or inf as fast as possible). Ignored in
        lock-step.
    listen, connect : tuple of str
        Zenoh endpoints (default: listen on ``tcp/127.0.0.1:7447``, no multicast scouting).
    zenoh_config : str or None
        A Zenoh JSON5 configuration file (TLS, access control, ...); ``listen`` and
        ``connect`` override its endpoints when given.
    lockstep : bool
        The flight side's Tick messages drive the clock.
    seed : int
        Noise seed.
    latency : float
        One-way link latency, s.
    noise : float
        Position measurement noise (standard deviation), m.
    dt : float
        Integration step, s.
    state_rate : float
        States published per SITL second (per unit and as one batch).
    unit_states : bool
        Publish the per-unit state keys (the batch key is always published).
    heartbeat_rate : float
        SITL heartbeats per wall second.
    link_rate : float
        Per-unit link status messages per wall second.
    duration : float or None
        Stop after this much SITL time (None: run until shut down).
    exit_on_idle : float or None
        Exit once the flight side, heard at least once, has been silent this many wall seconds
        and no unit is airborne or running its motors (for a SITL started by
        ``transformars fly``).
    log_file : str or None
        Write the event log there instead of stderr.
    print_ready : bool
        Print the readiness line on stdout.
    heartbeat_timeout, failsafe_hold : float
        Link watchdog (see :class:`~sim_backend.sim.SimOptions`). In lock-step the heartbeat
        timeout is at least :data:`LOCKSTEP_HEARTBEAT_TIMEOUT_S`.
    physics : str
        ``point`` or ``rigid`` body dynamics.
    wind : tuple of 3 float
        Mean wind, m/s (rigid physics).
    gust : float
        Gust strength, m/s (rigid physics).
    fault_declare_delay : float
        SITL seconds from a fault to the SITL's own declaration (rigid physics; inf: never;
        see :class:`~sim_backend.sim.SimOptions`).
    stream_watchdog : bool
        The Crazyflie's commander watchdog on streamed setpoints (see
        :class:`~sim_backend.sim.SimOptions`).
    brake_acceleration, brake_jerk : float
        Limits of the hold's braking setpoint, m/s^2 and m/s^3 (see
        :class:`~sim_backend.sim.SimOptions`; very large: the hold steps the velocity to 0).
    world : WorldConfig or None
        Full physics configuration (overrides ``dt``, ``noise``, ``seed``, ``physics``,
        ``wind`` and ``gust`` when given).
    """

    speed: float = 1.0
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: str | None = None
    lockstep: bool = False
    seed: int = 0
    latency: float = 0.0
    noise: float = 0.0
    dt: float = 0.01
    state_rate: float = 50.0
    unit_states: bool = True
    heartbeat_rate: float = 10.0
    link_rate: float = 5.0
    duration: float | None = None
    exit_on_idle: float | None = None
    log_file: str | None = None
    print_ready: bool = True
    heartbeat_timeout: float = 0.5
    failsafe_hold: float = 0.5
    physics: str = "point"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust: float = 0.0
    fault_declare_delay: float = 0.1
    stream_watchdog: bool = False
    brake_acceleration: float = BRAKE_ACCELERATION
    brake_jerk: float = BRAKE_JERK
    world: WorldConfig | None = field(default=None)

    def __post_init__(self) -> None:
        if not self.speed >= 0:
            raise ValueError(f"speed must be >= 0 (0 or inf: as fast as possible), got "
                             f"{self.speed}")
        if math.isinf(self.speed):
            object.__setattr__(self, "speed", 0.0)
        if self.state_rate <= 0 or self.heartbeat_rate <= 0 or self.link_rate <= 0:
            raise ValueError("publication rates must be > 0 Hz")
        if self.physics not in PHYSICS:
            raise ValueError(f"physics is one of {', '.join(PHYSICS)}, got {self.physics!r}")


def zenoh_config(listen: Sequence[str] = (), connect: Sequence[str] = (),
                 config_file: str | None = None, *,
                 default_listen: Sequence[str] = (DEFAULT_LISTEN,)) -> object:
    """A ``zenoh.Config`` in peer mode on explicit endpoints, multicast scouting off.

    Parameters
    ----------
    listen, connect : sequence of str
        Endpoints such as ``tcp/127.0.0.1:7447``; with neither and no file,
        ``default_listen`` is used.
    config_file : str, optional
        A Zenoh JSON5 configuration; then mode and scouting are left as the file says and
        only the endpoints given here are overridden.
    """
    import json

    import zenoh

    if config_file is not None:
        try:
            cfg = zenoh.Config.from_file(config_file)
        except Exception as exc:  # zenoh raises its own error type for bad files
            from transformars.errors import SwarmFileError

            text = " ".join(str(exc).split())
            raise SwarmFileError(config_file, None, "zenoh-config",
                                 f"not a valid Zenoh configuration: {text}") from None
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')
        cfg.insert_json5("scouting/multicast/enabled", "false")
        if not listen and not connect:
            listen = default_listen
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


def _endpoints(cfg: object, which: str) -> list[str]:
    """The ``listen`` or ``connect`` endpoints of a zenoh.Config (empty if none or unreadable)."""
    import json

    try:
        val = json.loads(cfg.get_json(f"{which}/endpoints"))
    except Exception:  # not set, or a zenoh version that answers otherwise
        return []
    if isinstance(val, dict):  # per-role endpoints: {"router": [...], "peer": [...]}
        val = val.get("peer") or next(iter(val.values()), [])
    return [str(v) for v in val] if isinstance(val, list) else []


class SimServer:
    """A :class:`Sim` bound to a Zenoh session (see the module docstring).

    Parameters
    ----------
    swarm : Swarm
    options : ServerOptions
    session : zenoh.Session, optional
        An open session to use (default: open one from the options).
    """

    def __init__(self, swarm: Swarm, options: ServerOptions | None = None,
                 session: object | None = None) -> None:
        import zenoh

        self.options = o = options or ServerOptions()
        wc = o.world or WorldConfig(dt=o.dt, noise=o.noise, seed=o.seed, physics=o.physics,
                                    wind=tuple(o.wind), gust=o.gust)
        hb_timeout = (max(o.heartbeat_timeout, LOCKSTEP_HEARTBEAT_TIMEOUT_S) if o.lockstep
                      else o.heartbeat_timeout)
        self.sim = Sim(swarm, wc, SimOptions(latency=o.latency, heartbeat_timeout=hb_timeout,
                                             failsafe_hold=o.failsafe_hold,
                                             fault_declare_delay=o.fault_declare_delay,
                                             stream_watchdog=o.stream_watchdog,
                                             brake_acceleration=o.brake_acceleration,
                                             brake_jerk=o.brake_jerk))
        self.name = p.validate_name(swarm.name, "swarm name")
        self._own_session = session is None
        self._listen, self._connect = list(o.listen), list(o.connect)
        if session is None:
            cfg = zenoh_config(o.listen, o.connect, o.zenoh_config)
            self._listen = _endpoints(cfg, "listen") or self._listen
            self._connect = _endpoints(cfg, "connect") or self._connect
            session = zenoh.open(cfg)
        self.session = session
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.dropped = 0  # messages refused before decoding (oversized, inbox full)
        self._complaints = Complaints(burst=COMPLAINTS_PER_S, period_s=1.0)
        self._stop = threading.Event()
        self.received_cmds = 0
        self.received_control = 0  # well-formed InjectFault / SilenceUnit (against Tick.control)
        # header seq of the last Event and StateBatch published (StateBatch.last_event,
        # Clock.last_batch, Clock.last_event)
        self.last_event = 0
        self.last_batch = 0
        self.tick_until = 0.0
        self.tick_sent = 0
        self.tick_control = 0
        self.lockstep = o.lockstep
        self._seq = 0
        Z = zenoh
        rt = dict(priority=Z.Priority.REAL_TIME, express=True,
                  congestion_control=Z.CongestionControl.DROP)
        ih = dict(priority=Z.Priority.INTERACTIVE_HIGH,
                  congestion_control=Z.CongestionControl.BLOCK,
                  reliability=Z.Reliability.RELIABLE)
        s = self.session
        name = self.name
        self._pub_state = {}
        if o.unit_states:
            self._pub_state = {u: s.declare_publisher(p.unit_state_key(name, u), **rt)
                               for u in self.sim.ids}
        self._pub_link = {u: s.declare_publisher(p.unit_link_key(name, u), **rt)
                          for u in self.sim.ids}
        self._pub_ack = {u: s.declare_publisher(p.unit_ack_key(name, u), **ih)
                         for u in self.sim.ids}
        # the batch, clock and heartbeat tell the flight side where the SITL is: free-running,
        # a late one is worth less than the next (dropped when the queue is full); in
        # lock-step, where the flight side paces the clock, none may be lost (a loaded
        # receiver that fell behind saw the clock move on without a unit's states)
        # (and batched: express costs a write of its own per sample; a lock-step heart_11
        # flight took 5.5 s of the SITL's CPU batched, 6.0-7.1 s express)
        clock_qos = dict(rt, congestion_control=Z.CongestionControl.BLOCK,
                         reliability=Z.Reliability.RELIABLE,
                         express=False) if o.lockstep else rt
        self._pub_states = s.declare_publisher(p.states_key(name), **clock_qos)
        self._pub_clock = s.declare_publisher(p.clock_key(name), **clock_qos)
        self._pub_hb = s.declare_publisher(p.sim_heartbeat_key(name), **clock_qos)
        self._pub_events = s.declare_publisher(p.events_key(name), **ih)
        self._subs = []
        for key, kind in (
            (p.unit_cmd_key(name, "*"), "cmd"),
            (p.unit_traj_key(name, "*"), "cmd"),
            (p.all_cmd_key(name), "all"),
            (p.flight_heartbeat_key(name), "hb"),
            (p.sim_control_key(name), "control"),
            (p.sim_tick_key(name), "tick"),
        ):
            self._subs.append(s.declare_subscriber(key, self._callback(kind)))

    # ------------------------------------------------------------------ inbox

    def _callback(self, kind: str) -> Callable[[object], None]:
        inbox = self.inbox

        def cb(sample: object) -> None:
            try:
                data = sample.payload.to_bytes()
                if len(data) > MAX_MESSAGE_BYTES or inbox.qsize() >= INBOX_LIMIT:
                    # refused unread: counted as malformed by the loop, never queued whole
                    inbox.put((kind, str(sample.key_expr), None, len(data)))
                    return
                inbox.put((kind, str(sample.key_expr), data, time.monotonic()))
            except Exception:  # noqa: BLE001 - never let a callback raise into zenoh
                inbox.put((kind, "?", b"", time.monotonic()))

        return cb

    def _malformed(self, key: str, exc: Exception | str) -> None:
        """Count a malformed message; an event and a log line only at a bounded rate."""
        sim = self.sim
        held = self._complaints.allow("malformed")
        if held is None:
            sim.malformed += 1
            return
        sim.note_malformed(key, exc)
        more = f" ({held} more not logged)" if held else ""
        log.warning("malformed message on %s (%d so far): %s%s", key, sim.malformed, exc, more)

    def _handle(self, kind: str, key: str, data: bytes | None, arrival: float) -> None:
        sim = self.sim
        if data is None:  # refused in the callback; ``arrival`` holds its length
            self.dropped += 1
            self._malformed(key, f"{int(arrival)} bytes refused unread (at most "
                                 f"{MAX_MESSAGE_BYTES}, or the inbox was full)")
            return
        try:
            if kind in ("cmd", "all"):
                msg = p.decode_command(data)
                _, seq = p.decode_header(data)
                # only well-formed commands count against Tick.sent: garbage on a command
                # key must not let a lock-step SITL step before the flight's commands arrive
                self.received_cmds += 1
                uid = None if kind == "all" else p.unit_id_from_key(key)
                if kind == "cmd" and uid not in sim._index:
                    sim.rejected += 1
                    if self._complaints.allow("rejected") is not None:
                        sim._emit(p.EventKind.REJECTED, (),
                                  f"command for unknown unit {uid!r} on {key}")
                    return
                sim.submit(uid, msg, seq)
            elif kind == "hb":
                p.decode(data, (p.MsgType.FLIGHT_HEARTBEAT,))
                sim.heartbeat(arrival)
            elif kind == "control":
                msg = p.decode_control(data)
                if isinstance(msg, p.Shutdown):
                    log.info("shutdown requested on %s", key)
                    self._stop.set()
                else:
                    # counted before it is applied, as commands are: one that is refused
                    # (an unknown unit) arrived all the same
                    self.received_control += 1
                    sim.control(msg)
            elif kind == "tick":
                tick = p.decode(data, (p.MsgType.TICK,))
                self.tick_until = max(self.tick_until, tick.until)
                self.tick_sent = max(self.tick_sent, tick.sent)
                self.tick_control = max(self.tick_control, tick.control)
        except p.ProtocolError as exc:
            self._malformed(key, exc)
        except (KeyError, ValueError) as exc:  # e.g. a fault for an unknown unit
            sim.rejected += 1
            held = self._complaints.allow("rejected")
            if held is not None:
                sim._emit(p.EventKind.REJECTED, (), f"message on {key} refused: {exc}")
                more = f" ({held} more not logged)" if held else ""
                log.warning("refused message on %s: %s%s", key, exc, more)

    def _drain(self, timeout: float) -> None:
        try:
            item = self.inbox.get(timeout=max(0.0, timeout)) if timeout > 0 else \
                self.inbox.get_nowait()
        except queue.Empty:
            return
        self._handle(*item)
        for _ in range(DRAIN_BATCH):  # then step: a flood never starves the clock
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            self._handle(*item)

    # ------------------------------------------------------------------ output

    def _put(self, pub: object, msg: p.Message) -> None:
        self._seq += 1
        pub.put(p.encode(msg, self._seq))

    def publish_states(self) -> None:
        """Publish the events and acks not yet published, then every unit's measured state (per
        unit and as one batch, which counts the events published before it) and the clock."""
        self._publish_events()
        self.last_batch = self._seq + 1
        batch, singles = self.sim.encode_states(self.last_batch, self.last_event,
                                                singles=self.options.unit_states)
        # the per-unit states are numbered whether published or not (Clock.last_batch and the
        # flight side's counting of the SITL's messages rely on one numbering)
        self._seq += 1 + self.sim.n_reporting
        for uid, data in singles:
            pub = self._pub_state.get(uid)
            if pub is not None:
                pub.put(data)
        self._pub_states.put(batch)
        self.publish_clock()

    def publish_clock(self) -> None:
        """Publish the SITL clock (with the batches and events published before it)."""
        o = self.options
        self._put(self._pub_clock, p.Clock(self.sim.t, time.time(),
                                           0.0 if self.lockstep else o.speed, self.lockstep,
                                           self.sim.world.n_steps, self.last_batch,
                                           self.last_event))

    def _publish_events(self) -> None:
        for ev in self.sim.pop_events():
            log.info("t=%.3f %s %s: %s", ev.t, ev.kind.name, ",".join(ev.units) or "-", ev.text)
            self._put(self._pub_events, ev)
            self.last_event = self._seq
        for ack in self.sim.pop_acks():
            pub = self._pub_ack.get(ack.unit)
            if pub is not None:
                self._put(pub, ack)

    def publish_heartbeat(self, status: int = 0) -> None:
        """Publish the SITL heartbeat with its counters."""
        sim = self.sim
        self._put(self._pub_hb, p.SimHeartbeat(time.time(), sim.t, sim.malformed, sim.rejected,
                                               sim.n_units, sim.flight_alive, status))

    def _publish_links(self) -> None:
        for ul in self.sim.unit_links(time.monotonic()):
            self._put(self._pub_link[ul.unit], ul)

    def _behind_ticks(self) -> bool:
        """Lock-step: the last Tick counts commands or control messages not yet arrived."""
        return (self.received_cmds < self.tick_sent
                or self.received_control < self.tick_control)

    # ------------------------------------------------------------------ loop

    def stop(self) -> None:
        """Ask the loop to end (thread-safe)."""
        self._stop.set()

    def ready_line(self) -> str:
        """The readiness line."""
        return (f"{SitlKind.SERVER.prefix} swarm={self.name} units={self.sim.n_units} "
                f"listen={','.join(self._listen) or '-'} "
                f"connect={','.join(self._connect) or '-'} lockstep={int(self.lockstep)}")

    def run(self) -> int:
        """Serve until Shutdown, a signal, ``duration`` or ``exit_on_idle``; returns 0."""
        o = self.options
        sim = self.sim
        dt = sim.dt
        if o.print_ready:
            print(self.ready_line(), flush=True)
        log.info("%s", self.ready_line())
        anchor_wall, anchor_t = time.monotonic(), sim.t
        state_period = 1.0 / o.state_rate
        next_state = sim.t
        hb_period, link_period = 1.0 / o.heartbeat_rate, 1.0 / o.link_rate
        next_hb = next_link = time.monotonic()
        waiting_since: float | None = None
        heard_once = False
        silent_since: float | None = None
        self.publish_states()
        next_state += state_period
        max_batch = max(1, int(0.05 / dt))  # keep the inbox and heartbeats responsive
        last_check = time.monotonic()
        while not self._stop.is_set():
            # handle what arrived (heartbeats included) before judging the link
            self._drain(0.0)
            now = time.monotonic()
            if now - last_check < 0.25 * o.heartbeat_timeout:
                sim.check_link(now)
            # else this loop stalled (a loaded machine, a long CM): give the callbacks one
            # more round to stamp the heartbeats that arrived meanwhile before judging
            last_check = now
            if self.lockstep and sim.link_lost.all() and heard_once:
                log.warning("flight heartbeat lost in lock-step: running in real time so that "
                            "the units can land")
                self.lockstep = False
                anchor_wall, anchor_t = now, sim.t
            # how far to step
            if self.lockstep:
                target = self.tick_until
                if self._behind_ticks():
                    waiting_since = waiting_since or now
                    if now - waiting_since < 2.0:
                        target = sim.t  # wait for the messages the tick says were sent
                    else:
                        log.warning("tick says %d commands and %d control messages were sent, "
                                    "%d and %d arrived; stepping on", self.tick_sent,
                                    self.tick_control, self.received_cmds,
                                    self.received_control)
                else:
                    waiting_since = None
            elif o.speed == 0:
                target = sim.t + max_batch * dt
            else:
                target = anchor_t + (now - anchor_wall) * o.speed
            n = int(math.floor((target - sim.t) / dt + 1e-9))
            if n > max_batch:
                if not self.lockstep and o.speed > 0 and n > 10 * max_batch:
                    # far behind: do not try to catch up later at a burst
                    anchor_wall, anchor_t = now, sim.t + max_batch * dt
                n = max_batch
            if o.duration is not None:
                n = min(n, int(math.floor((o.duration - sim.t) / dt + 1e-9)))
            for _ in range(max(n, 0)):
                sim.advance(1)
                if sim.t >= next_state - 1e-9:
                    self.publish_states()
                    next_state += state_period
            if self.lockstep and n > 0 and sim.t + dt > self.tick_until + 1e-9:
                self.publish_states()  # the flight side waits for this clock
            self._publish_events()
            now = time.monotonic()
            if now >= next_hb:
                self.publish_heartbeat()
                next_hb = now + hb_period
                if self.lockstep and n <= 0:
                    # waiting for a tick: repeat the last states and clock, since express
                    # samples may be dropped and the flight side waits for this clock
                    self.publish_states()
            if now >= next_link:
                self._publish_links()
                next_link = now + link_period
            if o.duration is not None and sim.t >= o.duration - dt / 2:
                break
            if sim.flight_alive:
                heard_once, silent_since = True, None
            if o.exit_on_idle is not None:
                if heard_once and not sim.flight_alive:
                    silent_since = silent_since or now
                    if (now - silent_since >= o.exit_on_idle
                            and not sim.world.airborne.any() and not sim.world.active.any()):
                        log.info("flight side gone and every unit on the ground: exiting")
                        break
            # sleep until the next step is due, waking for messages
            if self.lockstep:
                wait = 0.005 if sim.t + dt > self.tick_until + 1e-9 or \
                    self._behind_ticks() else 0.0
            elif o.speed == 0:
                wait = 0.0
            else:
                due = anchor_wall + (sim.t + dt - anchor_t) / o.speed
                wait = min(due - time.monotonic(), hb_period / 2)
            self._drain(wait)
        self.publish_states()  # the events and acks still pending go first
        self.publish_heartbeat(status=1)
        log.info("stopped at t=%.3f s after %d steps; %d malformed, %d rejected messages",
                 sim.t, sim.world.n_steps, sim.malformed, sim.rejected)
        return 0

    def close(self) -> None:
        """Undeclare everything and close the session if this server opened it."""
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # already closed
                pass
        if self._own_session:
            self.session.close()


def _setup_logging(log_file: str | None) -> logging.Handler:
    handler: logging.Handler = (logging.FileHandler(log_file) if log_file
                                else logging.StreamHandler(sys.stderr))
    handler.setFormatter(logging.Formatter("%(asctime)s sim %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False
    return handler


SHUTDOWN_GRACE_S = 8.0
"""Wall seconds a signalled server may take to close before the process exits regardless."""


def _force_exit() -> None:
    log.error("shutdown did not finish within %.0f s (transport close hung); exiting",
              SHUTDOWN_GRACE_S)
    for h in log.handlers:
        h.flush()
    os._exit(0)


def run_server(swarm: Swarm, options: ServerOptions | None = None) -> int:
    """Run the SITL server for ``swarm`` until it is shut down; returns the exit status (0).

    SIGINT and SIGTERM stop it cleanly (when called from the main thread).
    """
    options = options or ServerOptions()
    handler = _setup_logging(options.log_file)
    server = SimServer(swarm, options)
    old = {}

    def on_signal(*_: object) -> None:
        server.stop()
        # A stop must not depend on the transport library: should closing the Zenoh session
        # hang (seen once on a loaded machine), leave anyway once SHUTDOWN_GRACE_S has passed.
        timer = threading.Timer(SHUTDOWN_GRACE_S, _force_exit)
        timer.daemon = True
        timer.start()

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, on_signal)
    try:
        return server.run()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        server.close()
        log.removeHandler(handler)
        handler.close()
