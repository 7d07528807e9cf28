"""The SITL server over real Zenoh on loopback, in its own process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass

import pytest
from conftest import poll_until

from sim_backend import protocol as p
from sim_backend.launch import start_server
from sim_backend.probe import Probe as Client
from sim_backend.server import COMPLAINTS_PER_S

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SWARM = os.path.join(ROOT, "swarm_configs", "3x3_fault_pos8_unit.yaml")
NAME = "3x3_fault_pos8_unit"


@pytest.fixture
def server():
    sitl = start_server(SWARM, ["--speed", "4"])
    client = Client(sitl.endpoint, NAME)
    client.wait(lambda c: c.heartbeat is not None, what="the SITL heartbeat")
    yield sitl.proc, client, sitl.endpoint
    client.close()
    sitl.stop(timeout_s=20.0)


@pytest.mark.integration
def test_garbage_on_the_key_space_is_counted_and_the_server_keeps_serving(server):
    proc, c, _ = server
    good = p.encode(p.Takeoff(1.0, 2.0))
    garbage = [
        (p.unit_cmd_key(NAME, "u1"), b""),
        (p.unit_cmd_key(NAME, "u1"), b"\x00" * 40),
        (p.unit_cmd_key(NAME, "u2"), good[:2] + bytes([p.PROTOCOL_VERSION + 1]) + good[3:]),
        (p.unit_cmd_key(NAME, "u2"), good[:-1]),
        (p.unit_cmd_key(NAME, "u3"), p.encode(p.Shutdown())),  # a control message on cmd
        (p.unit_traj_key(NAME, "u3"), b"TM" + bytes([p.PROTOCOL_VERSION, 5]) + os.urandom(300)),
        (p.all_cmd_key(NAME), os.urandom(64)),
        (p.flight_heartbeat_key(NAME), b"hello"),
        (p.sim_control_key(NAME), good),  # a command on the control key
        (p.sim_tick_key(NAME), b"TM" + bytes([p.PROTOCOL_VERSION, 0x21, 0])),
    ]
    for key, data in garbage:
        c.put(key, data)
    c.wait(lambda c: c.heartbeat.malformed >= len(garbage), what="the malformed count")
    assert c.heartbeat.malformed == len(garbage)
    # every one counted; events (and log lines) at most COMPLAINTS_PER_S a second
    c.wait(lambda c: c.kinds().count(p.EventKind.MALFORMED) >= COMPLAINTS_PER_S,
           what="MALFORMED events")
    assert c.kinds().count(p.EventKind.MALFORMED) <= len(garbage)
    # well-formed but impossible: a unit that does not exist, as key or as dock partner
    c.put(p.unit_cmd_key(NAME, "nobody"), p.encode(p.Arm()))
    c.command("u1", p.Dock(("ghost",)))
    c.wait(lambda c: c.heartbeat.rejected >= 2, what="the rejected count")
    # still alive and still obeying well-formed commands
    for u in ("u1", "u2"):
        c.command(u, p.Arm(), seq=1)
        c.command(u, p.Takeoff(0.8, 1.0), seq=2)
    c.wait(lambda c: all(c.states[u].pos[2] > 0.7 for u in ("u1", "u2")),
           what="u1 and u2 airborne")
    assert proc.poll() is None
    with c.lock:
        oks = [(a.unit, a.acked_type, a.status) for a in c.acks]
    assert ("u1", p.MsgType.TAKEOFF, p.AckStatus.OK) in oks


@pytest.mark.integration
def test_refused_commands_are_acked_with_the_reason(server):
    _, c, _ = server
    c.command("u1", p.GoTo(1, 1, 1, 0, 1.0), seq=42)  # not armed
    c.wait(lambda c: any(a.seq == 42 for a in c.acks), what="the ack")
    ack = next(a for a in c.acks if a.seq == 42)
    assert ack.status == p.AckStatus.REJECTED and "armed" in ack.text
    c.wait(lambda c: c.heartbeat.rejected >= 1, what="the rejected count")


@pytest.mark.integration
def test_fault_injection_and_shutdown_over_the_wire(server):
    proc, c, _ = server
    c.command(None, p.Arm())
    c.command(None, p.Takeoff(1.0, 1.0))
    c.wait(lambda c: len(c.states) == 9 and all(s.pos[2] > 0.9 for s in c.states.values()),
           what="the swarm airborne")
    c.put(p.sim_control_key(NAME), p.encode(p.InjectFault("u5", p.FaultKind.ROTORS, 0b11)))
    c.wait(lambda c: p.EventKind.FAULT in c.kinds(), what="the fault event")
    c.wait(lambda c: c.states["u5"].flags & p.StateFlags.FAULTY, what="u5 flagged faulty")
    assert p.EventKind.CRASH not in c.kinds()
    c.put(p.sim_control_key(NAME), p.encode(p.Shutdown()))
    assert proc.wait(timeout=30) == 0


def _fault_events(tr, n: int, timeout: float = 60.0) -> list:
    """The first ``n`` FAULT transport events ``tr`` reports (waiting up to ``timeout`` wall
    seconds for them: a liveness bound, not a timing check)."""
    from flight.transport import EventKind

    got: list = []

    def enough() -> bool:
        got.extend(e for e in tr.poll_events() if e.kind is EventKind.FAULT)
        return len(got) >= n

    poll_until(enough, timeout, f"{n} fault events")
    return got


@pytest.mark.integration
def test_injected_faults_reach_the_flight_transport_as_structured_data(server):
    """Through the real Zenoh transport: each FAULT event says which rotors failed in
    ``data["fault"]`` (from the wire's rotor mask, not its text), "unit" for a whole unit."""
    from flight.backends.zenoh_sim import ZenohSimTransport
    from flight.recovery import fault_from_event

    _, _, endpoint = server
    tr = ZenohSimTransport(NAME, [f"u{k}" for k in range(1, 10)], connect=[endpoint])
    tr.connect(timeout_s=60.0)
    try:
        tr.inject_fault("u5", rotors=[2, 0])
        (ev,) = _fault_events(tr, 1)
        assert ev.units == ("u5",) and ev.data["fault"] == [0, 2]
        assert "signature" not in ev.data and ev.data["sitl_kind"] == "fault"
        assert fault_from_event(ev) == ("u5", (0, 2))
        # rotor 2 has failed already: the event reports rotor 3 only, the one this fault stopped
        tr.inject_fault("u5", rotors=[3, 2])
        (ev,) = _fault_events(tr, 1)
        assert ev.units == ("u5",) and ev.data["fault"] == [3]
        tr.inject_fault("u1")
        (ev,) = _fault_events(tr, 1)
        assert ev.units == ("u1",) and ev.data["fault"] == "unit"
        assert fault_from_event(ev) == ("u1", "unit")
        # a cut link is a FAULT event that failed no rotor: no fault data
        tr.silence_unit("u3")
        (ev,) = _fault_events(tr, 1)
        assert ev.units == ("u3",) and "fault" not in ev.data
    finally:
        tr.close()


FLIGHT_SCRIPT = textwrap.dedent("""
    import time
    from sim_backend.probe import Probe as Client
    from sim_backend import protocol as p
    c = Client({endpoint!r}, {name!r})
    c.command(None, p.Arm())
    c.command(None, p.Takeoff(1.0, 1.0))
    print("flying", flush=True)
    while True:
        c.put(p.flight_heartbeat_key({name!r}), p.encode(p.FlightHeartbeat(time.time())))
        time.sleep(0.05)
""")


@pytest.mark.integration
def test_units_land_by_themselves_when_the_flight_process_dies(server):
    _, c, endpoint = server
    flight = subprocess.Popen(
        [sys.executable, "-c", FLIGHT_SCRIPT.format(endpoint=endpoint, name=NAME)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert flight.stdout.readline().strip() == "flying"
        c.wait(lambda c: len(c.states) == 9 and all(s.pos[2] > 0.95 for s in c.states.values())
               and c.heartbeat.flight_alive, what="the swarm airborne with the flight side alive")
    finally:
        flight.send_signal(signal.SIGKILL)
        flight.wait(timeout=10)
        flight.stdout.close()
    c.wait(lambda c: p.EventKind.LINK_LOSS in c.kinds(), what="LINK_LOSS")
    c.wait(lambda c: p.EventKind.FAILSAFE_LAND in c.kinds(), what="FAILSAFE_LAND")
    c.wait(lambda c: all(s.mode == p.Mode.LANDED and s.pos[2] < 0.01 for s in c.states.values()),
           what="every unit landed")
    assert p.EventKind.CRASH not in c.kinds()
    assert all(s.flags & p.StateFlags.LINK_LOST for s in c.states.values())
    assert not any(s.flags & p.StateFlags.ARMED for s in c.states.values())
    assert not c.heartbeat.flight_alive


def _heartbeats(c, stop):
    while not stop.is_set():
        c.put(p.flight_heartbeat_key(NAME), p.encode(p.FlightHeartbeat(time.time())))
        time.sleep(0.05)


def _tick(c, until, timeout=30.0):
    """Send Tick(until) and wait for the clock; ticks are idempotent, so resend if a sample
    was lost on the way (as a flight side should)."""
    deadline = time.monotonic() + timeout
    while True:
        c.put(p.sim_tick_key(NAME), p.encode(p.Tick(until, c.sent)))
        try:
            c.wait(lambda c: c.clock is not None and c.clock.t >= until - 1e-9, timeout=0.5)
            return
        except AssertionError:
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for the SITL clock at {until}") from None


def _lockstep_run(seed: int, flood: dict | None = None, extra: tuple = ()):
    """A lock-step flight; with ``flood`` (a dict counting what was sent), garbage alongside,
    and the result holds the batch, the malformed count and the elapsed wall time."""
    sitl = start_server(SWARM, ["--lockstep", "--seed", str(seed), "--noise", "0.005", *extra])
    c = Client(sitl.endpoint, NAME)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeats, args=(c, stop), daemon=True)
    flooder = noise = None
    if flood is not None:
        noise = Client(sitl.endpoint, NAME)
        flooder = threading.Thread(target=_flood, args=(noise, stop, flood), daemon=True)
    t_start = time.monotonic()
    try:
        c.wait(lambda c: c.heartbeat is not None, what="the SITL heartbeat")
        beat.start()
        if flooder is not None:
            flooder.start()
        c.command(None, p.Arm())
        c.command(None, p.Takeoff(1.0, 1.5))
        t = 0.0
        for k in range(40):
            if k == 20:
                c.command(None, p.GoTo(0.3, 0.1, 0.0, 0.0, 1.0, relative=True))
            t = round(t + 0.1, 6)
            _tick(c, t)
        c.wait(lambda c, t=t: c.batch is not None and c.batch.t >= t - 1e-9, what="the states")
        with c.lock:
            assert c.clock.lockstep and abs(c.clock.t - t) < 1e-9
            batch = c.batch
        if flood is None:
            return batch
        stop.set()
        flooder.join()
        sent = flood["sent"]
        # Zenoh may drop part of a flood on the way (its default congestion control drops
        # best-effort samples under load); what arrives is counted
        c.wait(lambda c: c.heartbeat.malformed >= 0.1 * sent, what="the malformed count")
        return _Flooded(batch, c.heartbeat.malformed, time.monotonic() - t_start)
    finally:
        stop.set()
        if beat.is_alive():
            beat.join()
        if flooder is not None and flooder.is_alive():
            flooder.join()
        if noise is not None:
            noise.close()
        c.close()
        assert sitl.stop(timeout_s=20.0) == 0


@dataclass
class _Flooded:
    batch: object
    malformed: int
    elapsed_s: float


@pytest.mark.lockstep
@pytest.mark.integration
def test_lockstep_run_repeats_exactly_for_a_seed():
    a = _lockstep_run(7)
    b = _lockstep_run(7)
    assert a.t == pytest.approx(4.0)
    # the same time and states (last_event is a header seq, which heartbeats also advance)
    assert (a.t, a.states) == (b.t, b.states)
    z = [s.pos[2] for s in a.states]
    assert min(z) > 0.9


class _Numbered:
    """Every batch, clock and event a SITL publishes, with its header seq (a test's own
    subscriber: the probe keeps the latest only)."""

    def __init__(self, session, name):
        self.lock = threading.Lock()
        self.heard: list[tuple[int, object]] = []
        self.subs = [session.declare_subscriber(k, self._on) for k in (
            p.states_key(name), p.clock_key(name), p.events_key(name))]

    def _on(self, sample):
        data = sample.payload.to_bytes()
        with self.lock:
            self.heard.append((p.decode_header(data)[1], p.decode(data)))

    def of(self, cls):
        with self.lock:
            return sorted((seq, m) for seq, m in self.heard if isinstance(m, cls))


@pytest.mark.lockstep
@pytest.mark.integration
def test_lockstep_outputs_name_what_came_before_them_and_ticks_count_control_messages():
    """The SITL's batches, clock and events travel on three keys, which Zenoh does not order
    against each other: each batch names the last event published before it, each clock the
    last batch and event, so that a lock-step receiver can wait for them. A fault injected on
    the control key is counted by the next Tick (``control``), so the SITL applies it before
    it steps, at the same SITL time however late the message arrives."""
    sitl = start_server(SWARM, ["--lockstep"])
    c = Client(sitl.endpoint, NAME)
    rec = _Numbered(c.session, NAME)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeats, args=(c, stop), daemon=True)
    try:
        c.wait(lambda c: c.heartbeat is not None, what="the SITL heartbeat")
        beat.start()
        c.command(None, p.Arm())
        c.command(None, p.Takeoff(1.0, 1.0))
        _tick(c, 1.0)
        c.put(p.sim_control_key(NAME), p.encode(p.InjectFault("u2", p.FaultKind.UNIT)))
        c.put(p.sim_tick_key(NAME), p.encode(p.Tick(1.5, c.sent, 1)))
        c.wait(lambda c: c.clock is not None and c.clock.t >= 1.5 - 1e-9, what="the clock at 1.5 s")
        _tick(c, 2.0)
    finally:
        stop.set()
        if beat.is_alive():
            beat.join()
        c.close()
        assert sitl.stop(timeout_s=20.0) == 0
    events, batches, clocks = rec.of(p.Event), rec.of(p.StateBatch), rec.of(p.Clock)
    faults = [e for _, e in events if e.kind is p.EventKind.FAULT and e.units == ("u2",)]
    # applied at the step boundary where the SITL stood when the tick came: the 100th
    # (1.0 s = 100 steps of 0.01 s, summed, so within rounding of 1.0)
    assert len(faults) == 1 and faults[0].t == pytest.approx(1.0, abs=1e-9), faults
    event_seqs = [seq for seq, _ in events]
    batch_seqs = [seq for seq, _ in batches]
    assert len(batches) > 50 and len(clocks) > 50

    def last_before(seqs, seq):
        return max((s for s in seqs if s < seq), default=0)

    for seq, b in batches:
        assert b.last_event == last_before(event_seqs, seq), (seq, b.t)
    for seq, clk in clocks:
        assert clk.last_batch == last_before(batch_seqs, seq), (seq, clk.t)
        assert clk.last_event == last_before(event_seqs, seq), (seq, clk.t)


@pytest.mark.integration
def test_lockstep_sitl_frees_its_clock_on_heartbeat_loss_lands_and_exits_when_idle():
    sitl = start_server(SWARM, ["--lockstep", "--exit-on-idle", "0.5"])
    c = Client(sitl.endpoint, NAME)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeats, args=(c, stop), daemon=True)
    try:
        c.wait(lambda c: c.heartbeat is not None, what="the SITL heartbeat")
        beat.start()
        c.command(None, p.Arm())
        c.command(None, p.Takeoff(1.0, 1.0))
        t = 0.0
        for _ in range(20):
            t = round(t + 0.1, 6)
            _tick(c, t)
        c.wait(lambda c: len(c.states) == 9 and all(s.pos[2] > 0.9 for s in c.states.values()),
               what="the swarm airborne")
        assert c.clock.lockstep
        # the flight side goes silent: no heartbeat, no tick
        stop.set()
        beat.join()
        c.wait(lambda c: p.EventKind.FAILSAFE_LAND in c.kinds(), what="FAILSAFE_LAND")
        c.wait(lambda c: all(s.mode == p.Mode.LANDED for s in c.states.values()),
               what="every unit landed without ticks")
        assert not c.clock.lockstep
        assert sitl.proc.wait(timeout=60) == 0  # exits by itself once idle
    finally:
        stop.set()
        if beat.is_alive():
            beat.join()
        c.close()
        sitl.stop(timeout_s=20.0)


@pytest.mark.integration
def test_cli_refuses_a_bad_swarm_file_with_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nunit_type: mars_quad\nunits: 3\n")
    out = subprocess.run([sys.executable, "-m", "transformars.cli", "sim", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "bad.yaml:3" in out.stderr
    assert "Traceback" not in out.stderr


def test_cli_options_reach_the_server_options():
    import argparse

    from sim_backend import cli

    ap = argparse.ArgumentParser()
    cli.configure(ap)
    args = ap.parse_args([SWARM, "--speed", "inf", "--listen", "tcp/127.0.0.1:1", "--lockstep",
                          "--seed", "3", "--latency", "0.1", "--noise", "0.01"])
    o = cli.options_from_args(args)
    assert o.speed == 0.0 and o.lockstep and o.seed == 3 and o.latency == 0.1
    assert o.listen == ("tcp/127.0.0.1:1",) and o.noise == 0.01


@pytest.mark.integration
def test_cli_refuses_a_bad_zenoh_configuration_with_one_line(tmp_path):
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{ mode: ")
    out = subprocess.run([sys.executable, "-m", "sim_backend", SWARM, "--zenoh-config",
                          str(bad)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "zenoh.json5" in out.stderr


def _flood(c, stop, counts):
    """Garbage on every key the SITL reads until ``stop``: random bytes, wrong lengths,
    oversized messages, NaN setpoints, good headers on bad payloads (never a valid message)."""
    import random
    import struct

    rng = random.Random(3)
    head = p.HEADER.pack(p.MAGIC, p.PROTOCOL_VERSION, int(p.MsgType.SETPOINT), 1)
    nan_sp = head + struct.pack("<10f", *([float("nan")] * 10))
    keys = [p.unit_cmd_key(NAME, "u1"), p.unit_cmd_key(NAME, "u5"), p.unit_traj_key(NAME, "u2"),
            p.all_cmd_key(NAME), p.flight_heartbeat_key(NAME), p.sim_tick_key(NAME),
            p.sim_control_key(NAME), p.unit_cmd_key(NAME, "nobody")]
    while not stop.is_set():
        k = counts["sent"]
        kind = k % 5
        if kind == 0:
            data = rng.randbytes(rng.randrange(0, 200))
        elif kind == 1:
            data = nan_sp
        elif kind == 2:
            data = nan_sp[: rng.randrange(0, len(nan_sp))]  # a wrong length
        elif kind == 3:
            data = head + rng.randbytes(rng.randrange(41, 90))  # too long for a setpoint
        else:
            data = rng.randbytes(100_000) if k % 500 == 4 else b"TM" + rng.randbytes(12)
        key = keys[k % len(keys)] if kind != 1 else p.unit_cmd_key(NAME, f"u{1 + k % 9}")
        if key.endswith("/nobody"):
            data = nan_sp  # malformed on an unknown unit too
        c.put(key, data)
        counts["sent"] += 1


@pytest.mark.lockstep
@pytest.mark.integration
def test_a_garbage_flood_leaves_a_lockstep_flight_unchanged(tmp_path):
    """The lock-step flight with a flood of garbage alongside ends exactly as without one (the
    clock is the flight's, so only what is applied matters): garbage is counted and dropped,
    never applied, and the log stays bounded."""
    clean = _lockstep_run(7)
    log_path = tmp_path / "sim.log"
    counts = {"sent": 0}
    t0 = time.monotonic()
    flooded = _lockstep_run(7, flood=counts, extra=("--log", str(log_path)))
    print(f"flood: {counts['sent']} messages in {time.monotonic() - t0:.1f} s, "
          f"{flooded.malformed} counted malformed")
    assert counts["sent"] >= 2000, counts  # the flood ran alongside the whole flight
    # the same time and states; the batch's event count holds the flood's MALFORMED events
    assert (flooded.batch.t, flooded.batch.states) == (clean.t, clean.states)
    assert flooded.malformed >= 0.1 * counts["sent"]  # zenoh may drop some on its way
    lines = log_path.read_text().count("\n")
    # at most COMPLAINTS_PER_S lines per complaint kind and second, plus the normal ones
    assert lines <= 2 * COMPLAINTS_PER_S * (flooded.elapsed_s + 2) + 50, lines
