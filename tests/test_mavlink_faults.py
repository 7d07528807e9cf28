"""MAVLink fault telemetry: ESC_INFO / SYS_STATUS from the SITL endpoints, the backend's
detection and de-duplication, and fault injection over MAVLink.

The flight tests run the real SITL (``python -m sim_backend``) and its MAVLink endpoints
(``python -m sim_backend.mavlink``, or the bridge in this process), real pymavlink connections
over loopback, and an independent raw pymavlink reader on the endpoints' TCP ports to look
at what goes over the wire. No test asserts a wall-clock duration: waits are bounds.
"""

from __future__ import annotations

import importlib.util
import math
import os
import sys
import textwrap
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from conftest import poll_until

from flight.backends.mavlink_backend import MavlinkTransport, create_transport
from flight.errors import CommandRejectedError
from flight.transport import EventKind, TransportEvent
from sim_backend import protocol as P
from sim_backend.launch import free_udp_ports
from sim_backend.mavlink.bridge import run_mavlink_bridge
from sim_backend.mavlink.launch import start_mavlink_sitl
from transformars.model import MARS_QUAD
from transformars.swarmfile import load_swarm
from transformars.vehicle_links import esc_info as E
from transformars.vehicle_links import mavlink as C

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

PAIR = str(Path(__file__).parent / "data" / "mav_pair.yaml")

# PX4's quadrotor X airframe by position (body frame x forward, y left), from the PX4
# airframe reference: motor 1 front right, 2 back left, 3 front left, 4 back right.
PX4_QUAD_X_BY_POSITION = {("front", "right"): 1, ("back", "left"): 2,
                          ("front", "left"): 3, ("back", "right"): 4}


def px4_motor_at(rotor: int) -> int:
    """The PX4 motor that sits where model rotor ``rotor`` of the unit model is."""
    x, y = MARS_QUAD.rotor_offsets()[rotor]
    return PX4_QUAD_X_BY_POSITION[("front" if x > 0 else "back", "left" if y > 0 else "right")]


class WireReader:
    """A plain pymavlink ground station on one endpoint's TCP port, recording what the
    vehicle sends (independent of the backend under test)."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=254,
                                               source_component=190, dialect="common")
        self.lock = threading.Lock()
        self.msgs: list[object] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.1)
            except Exception:  # noqa: BLE001 - closing
                return
            if m is not None:
                with self.lock:
                    self.msgs.append(m)

    def of(self, ty: str) -> list:
        with self.lock:
            return [m for m in self.msgs if m.get_type() == ty]

    def close(self) -> None:
        self._stop.set()
        self._th.join(2.0)
        self.conn.close()


class SitlEvents:
    """A Zenoh peer recording the SITL's own events and clock (the truth to compare with)."""

    def __init__(self, endpoint: str, swarm_name: str) -> None:
        import zenoh

        from sim_backend.server import zenoh_config

        self.session = zenoh.open(zenoh_config((), (endpoint,), None, default_listen=()))
        self.lock = threading.Lock()
        self.events: list[P.Event] = []
        self.t = -1.0
        self._subs = [
            self.session.declare_subscriber(P.events_key(swarm_name), self._on_event),
            self.session.declare_subscriber(P.states_key(swarm_name), self._on_state),
        ]

    def _on_event(self, sample: object) -> None:
        msg = P.decode(sample.payload.to_bytes())
        with self.lock:
            self.events.append(msg)

    def _on_state(self, sample: object) -> None:
        msg = P.decode(sample.payload.to_bytes())
        with self.lock:
            self.t = max(self.t, msg.t)

    def faults(self) -> list[P.Event]:
        with self.lock:
            return [e for e in self.events if e.kind is P.EventKind.FAULT]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


class Events:
    """Every event the transport hands out, kept (poll_events empties the queue)."""

    def __init__(self, tr: MavlinkTransport) -> None:
        self.tr = tr
        self.all: list[TransportEvent] = []

    def faults(self, unit: str | None = None) -> list[TransportEvent]:
        self.all += self.tr.poll_events()
        return [e for e in self.all if e.kind is EventKind.FAULT
                and (unit is None or e.units == (unit,))]


@contextmanager
def mavlink_sitl(swarm_path: str, fault_telemetry: str) -> Iterator[tuple]:
    """SITL + endpoints through ``start_mavlink_sitl`` (the command line), TCP on as well;
    yields (sim, swarm, transport, sitl events)."""
    swarm = load_swarm(swarm_path)
    with start_mavlink_sitl(swarm_path, len(swarm.units), fault_telemetry=fault_telemetry,
                            bridge_args=["--tcp"]) as sim:
        truth = SitlEvents(sim.endpoint, swarm.name)
        tr = create_transport(swarm, base_port=sim.base_port)
        try:
            tr.connect(timeout_s=15.0)
            yield sim, swarm, tr, truth
        finally:
            tr.close()
            truth.close()


# ---------------------------------------------------------------------- pure parts


def test_esc_info_wire_format_is_pymavlinks_own(tmp_path: Path) -> None:
    """The ESC_INFO this project registers is byte for byte what pymavlink's generator makes
    of the MAVLink definition (layout, CRC_EXTRA), both ways."""
    from pymavlink.generator import mavgen, mavparse

    xml = tmp_path / "esc_info.xml"
    xml.write_text(E.ESC_INFO_XML)
    spec = mavparse.MAVXML(str(xml), "2.0").message[0]
    assert (spec.id, spec.crc_extra, spec.wire_length) == (290, E.ESC_INFO_CRC_EXTRA, 46)
    assert spec.ordered_fieldnames == E.MAVLink_esc_info_message.ordered_fieldnames
    out = tmp_path / "esc_dialect.py"
    mavgen.mavgen(mavgen.Opts(str(out), wire_protocol="2.0", language="Python3",
                              validate=False), [str(xml)])
    mod_spec = importlib.util.spec_from_file_location("esc_dialect", out)
    gen = importlib.util.module_from_spec(mod_spec)
    sys.modules["esc_dialect"] = gen
    try:
        mod_spec.loader.exec_module(gen)

        class Sink:
            def __init__(self) -> None:
                self.buf = b""

            def write(self, b: bytes) -> None:
                self.buf += bytes(b)

        ref = Sink()
        gen.MAVLink(ref, srcSystem=3, srcComponent=1).esc_info_send(
            0, 123456789, 7, 4, 5, 15, [0, 64, 0, 32], [0, 1, 0, 2], [100, -5, 32767, 0])
        ours = Sink()
        E.send_esc_info(mavlink2.MAVLink(ours, srcSystem=3, srcComponent=1), index=0,
                        time_usec=123456789, counter=7, count=4, info=15,
                        failure_flags=[0, 64, 0, 32], error_count=[0, 1, 0, 2],
                        temperature=[100, -5, 32767, 0])
        assert ours.buf == ref.buf  # same frame, CRC included
        (m,) = mavlink2.MAVLink(None).parse_buffer(ref.buf)
        assert m.get_type() == "ESC_INFO"
        assert list(m.failure_flags) == [0, 64, 0, 32] and m.time_usec == 123456789
        assert list(m.temperature) == [100, -5, 32767, 0] and (m.count, m.info) == (4, 15)
        (back,) = gen.MAVLink(None).parse_buffer(ours.buf)
        assert list(back.error_count) == [0, 1, 0, 2]
    finally:
        sys.modules.pop("esc_dialect", None)


def test_esc_flags_and_rotor_masks_round_trip() -> None:
    for mask in range(16):
        rotors = set(C.rotors_of_mask(mask))
        assert C.rotor_mask(rotors) == mask
        flags = C.esc_failure_flags(rotors)
        assert [i for i, f in enumerate(flags) if f] == sorted(px4_motor_at(k) - 1
                                                             for k in rotors)
        assert C.rotors_of_esc_flags(0, 4, flags) == rotors
    # ESCs beyond the vehicle's count, or without a rotor, are not failures of this unit
    assert C.rotors_of_esc_flags(0, 2, [0, 0, 64, 64]) == set()
    assert C.rotors_of_esc_flags(4, 8, [64, 0, 0, 0]) == set()
    with pytest.raises(ValueError, match="rotor 4"):
        C.rotor_mask([4])


def test_fault_texts_of_the_real_sitl_parse_to_their_rotors() -> None:
    from sim_backend.sim import Sim

    swarm = load_swarm(PAIR)
    sim = Sim(swarm)
    sim.inject_fault("a", [2])
    sim.advance(1)
    sim.inject_fault("a", [0, 3])
    sim.advance(1)
    sim.inject_fault("b", "unit")
    sim.advance(1)
    sim.silence("b")
    sim.advance(1)
    texts = [e.text for e in sim.pop_events() if e.kind is P.EventKind.FAULT]
    assert [C.parse_fault_text(t) for t in texts] == [(2,), (0, 3), "unit", None], texts


def _frames_to_messages(send: object) -> list:
    """Messages a vehicle (system 1) sends through ``send(mav)``, decoded from the wire."""
    class Sink:
        frames: list[bytes] = []

        def write(self, b: bytes) -> None:
            self.frames.append(bytes(b))

    sink = Sink()
    sink.frames = []
    send(mavlink2.MAVLink(sink, srcSystem=1, srcComponent=1))
    parser = mavlink2.MAVLink(None)
    return [m for f in sink.frames for m in parser.parse_buffer(f)]


def test_backend_reports_a_fault_once_whichever_report_comes_first() -> None:
    def esc(rotors: list[int]) -> object:
        return _frames_to_messages(lambda mav: E.send_esc_info(
            mav, index=0, time_usec=1_000_000, counter=1, count=4,
            failure_flags=C.esc_failure_flags(rotors)))[0]

    def text(s: str) -> object:
        assert len(s) <= 50
        return _frames_to_messages(lambda mav: mav.statustext_send(2, s.encode()))[0]

    tr = MavlinkTransport(["a", "b"], ["udpout:127.0.0.1:9", "udpout:127.0.0.1:10"],
                          known_faults={"b": (3,)})
    a, b = tr._links["a"], tr._links["b"]
    # the ESC first, then the simulator's text of the same fault: one event
    tr._on_message(a, esc([1]))
    tr._on_message(a, esc([1]))
    tr._on_message(a, text("sim:fault a: a: rotor 1 failed; CM 1.58 -> 0.71"))
    # the simulator first, then the ESC: one event; an added rotor is a new fault
    tr._on_message(a, text("sim:fault a: a: rotors 1, 2 failed; CM 0.7 -> 0.3"))
    tr._on_message(a, esc([1, 2]))
    # a declared fault is known: its ESC report is no news; the whole unit then is
    tr._on_message(b, esc([3]))
    tr._on_message(b, esc([0, 1, 2, 3]))
    tr._on_message(b, text("sim:fault b: b: whole unit failed; CM 0.3 -> -4"))
    # a cut link is a fault the ESCs know nothing of: passed on as the SITL said it
    tr._on_message(a, text("sim:fault a: a: link cut by fault injection"))
    got = [(e.units, e.data.get("fault"), e.data.get("signature"))
           for e in tr.poll_events() if e.kind is EventKind.FAULT]
    assert got == [(("a",), [1], "esc_failure"), (("a",), [2], "simulator"),
                   (("b",), "unit", "esc_failure"), (("a",), None, None)]
    assert a.esc.failed == {1, 2} and b.esc.failed == {0, 1, 2, 3}
    st = tr._unit_state(a, 0.0, 0.0)
    assert st.faulty


def test_bridge_learns_the_failed_rotors_from_the_sitl_and_falls_back_safely() -> None:
    from sim_backend.mavlink.bridge import BridgeOptions, MavlinkBridge, _Vehicle

    frames: list[bytes] = []

    class Sink:
        def write(self, b: bytes) -> None:
            frames.append(bytes(b))

    bridge = MavlinkBridge(load_swarm(PAIR), "tcp/127.0.0.1:9",
                           BridgeOptions(fault_telemetry="esc"))  # not opened: logic only
    va, vb = (_Vehicle(k, u, None, mav=mavlink2.MAVLink(Sink(), srcSystem=k + 1),
                       params=dict(C.PX4_PARAMS)) for k, u in enumerate("ab"))
    bridge.vehicles = [va, vb]

    def state(unit: str, t: float, flags: P.StateFlags) -> P.State:
        return P.State(unit, t, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1, flags)

    for v in (va, vb):
        bridge._on_state(v, state(v.uid, 0.0, P.StateFlags.NONE), 0.0)
    # b: the event names the rotors; FAULTY alone waits for it
    bridge._on_state(vb, state("b", 0.1, P.StateFlags.FAULTY), 0.1)
    bridge._on_event(P.Event(P.EventKind.FAULT, 0.1, ("b",), "b: rotors 1, 3 failed; CM 1 -> 0"))
    bridge._on_state(vb, state("b", 1.0, P.StateFlags.FAULTY), 1.0)
    assert vb.failed_rotors == {1, 3}
    # a: FAULTY rises and no readable event comes: every ESC failed (the safe reading)
    bridge._on_state(va, state("a", 0.1, P.StateFlags.FAULTY), 0.1)
    assert va.failed_rotors == set()
    bridge._on_state(va, state("a", 0.7, P.StateFlags.FAULTY), 0.7)
    assert va.failed_rotors == {0, 1, 2, 3}
    # in esc mode the fault text does not go out; ESC_INFO carries the PX4 numbering
    assert not frames
    bridge._send_esc_info(vb)
    (m,) = mavlink2.MAVLink(None).parse_buffer(frames[-1])
    assert {i + 1 for i, f in enumerate(m.failure_flags) if f} == {px4_motor_at(1),
                                                                  px4_motor_at(3)}


# ---------------------------------------------------------------------- over MAVLink


def _hover(tr: MavlinkTransport, units: list[str], height: float = 0.5) -> None:
    tr.arm(units)
    tr.takeoff(units, height, 1.0)
    tr.wait_until(tr.time() + 1.5)
    tr.stop(units)
    tr.wait_until(tr.time() + 0.3)
    assert poll_until(lambda: all(tr.states()[u].flying for u in units))


def _reports_after(tr: MavlinkTransport, unit: str, n: int) -> bool:
    """Wait until ``n`` more ESC_INFO reports of ``unit`` arrived."""
    lk = tr._links[unit]
    start = lk.esc_reports
    return poll_until(lambda: lk.esc_reports >= start + n)


@pytest.mark.integration
def test_esc_mode_faults_are_learnt_from_esc_telemetry_alone() -> None:
    with mavlink_sitl(PAIR, "esc") as (sim, swarm, tr, truth):
        wire = WireReader(sim.base_port)  # unit a's vehicle, on its TCP port
        ev = Events(tr)
        try:
            _hover(tr, ["a", "b"])
            assert not any(s.faulty for s in tr.states().values())
            assert poll_until(lambda: len(wire.of("ESC_INFO")) >= 2)
            assert all(not any(m.failure_flags) for m in wire.of("ESC_INFO"))

            # a rotor fault, scheduled 0.8 s ahead on the transport clock
            sitl_now = truth.t
            tr.inject_fault("a", rotors=[1], at_time=tr.time() + 0.8)
            assert poll_until(lambda: len(ev.faults("a")) == 1)
            assert poll_until(lambda: tr.states()["a"].faulty)
            assert not tr.states()["b"].faulty
            (f1,) = truth.faults()
            # the SITL failed it when asked, on its own clock, not at once
            assert f1.t >= sitl_now + 0.4, (f1.t, sitl_now)
            assert _reports_after(tr, "a", 4)  # the ESC keeps reporting: no new event
            # another rotor of the same unit is a new fault; the whole of b another one
            tr.inject_fault("a", rotors=[2])
            assert poll_until(lambda: len(ev.faults("a")) == 2)
            tr.inject_fault("b")
            assert poll_until(lambda: len(ev.faults("b")) == 1)
            assert _reports_after(tr, "a", 3) and _reports_after(tr, "b", 3)
            assert poll_until(lambda: tr.states()["b"].faulty)

            faults = ev.faults()
            assert [(e.units, e.data["fault"], e.data["signature"]) for e in faults] == [
                (("a",), [1], "esc_failure"), (("a",), [2], "esc_failure"),
                (("b",), "unit", "esc_failure")], [e.to_dict() for e in faults]
            assert all(e.data["signature"] == "esc_failure" for e in faults)
            assert len(truth.faults()) == 3
            # what the vehicle said: no simulator fault text, no FAULTY flag, ESC 2 and ESC 4
            # flagged (the PX4 motors where rotors 1 and 2 sit), propulsion unhealthy
            assert not [t for _, _, t in tr.texts if t.startswith("sim:fault")]
            assert not [m for m in wire.of("STATUSTEXT") if "fault" in m.text]
            flags = [m.value for m in wire.of("NAMED_VALUE_INT") if m.name == C.NV_FLAGS]
            assert flags and not any(v & P.StateFlags.FAULTY for v in flags)
            last = wire.of("ESC_INFO")[-1]
            assert (last.index, last.count) == (0, 4)
            flagged = {i + 1 for i, f in enumerate(last.failure_flags) if f}
            assert flagged == {px4_motor_at(1), px4_motor_at(2)} == {2, 4}
            assert all(f == C.ESC_FAILURE_GENERIC for f in last.failure_flags if f)
            prop = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_PROPULSION
            sys_status = wire.of("SYS_STATUS")
            assert sys_status and all(m.onboard_control_sensors_present & prop and
                                      m.onboard_control_sensors_enabled & prop
                                      for m in sys_status)
            assert sys_status[0].onboard_control_sensors_health & prop  # healthy at first
            assert poll_until(lambda: not wire.of("SYS_STATUS")[-1]
                               .onboard_control_sensors_health & prop, 5.0)
        finally:
            wire.close()


PAIR_AND_DECLARED = """\
name: mav_trio
unit_type: mars_quad
origin: [0.0, 0.0, 0.0]
units:
  - {id: a, cell: [0, 0], fault: none}
  - {id: b, cell: [1, 0], fault: none}
  - {id: c, cell: [2, 0], fault: [3]}
target: same_shape
flight:
  altitude: 0.5
  geofence: [[-2.0, -2.0, 0.0], [3.0, 2.0, 2.0]]
"""


@pytest.mark.integration
def test_both_mode_gives_one_event_per_fault_and_a_real_vehicle_refuses(
        tmp_path: Path) -> None:
    path = tmp_path / "trio.yaml"
    path.write_text(textwrap.dedent(PAIR_AND_DECLARED))
    with mavlink_sitl(str(path), "both") as (sim, swarm, tr, truth):
        ev = Events(tr)
        # c's declared fault is on the wire from the start, and known: no event, faulty
        assert _reports_after(tr, "c", 2)
        assert tr._links["c"].esc.failed == {3}
        assert poll_until(lambda: tr.states()["c"].faulty)
        assert not ev.faults()
        for unit, rotors, want in (("a", [0], [0]), ("b", None, "unit")):
            tr.inject_fault(unit, rotors=rotors)
            # both reports arrive: the simulator's text and the ESC failure flags
            assert poll_until(lambda u=unit: any(
                t.startswith(f"sim:fault {u}:") for _, _, t in tr.texts))
            assert poll_until(lambda u=unit: bool(tr._links[u].esc.failed))
            assert _reports_after(tr, unit, 3)
            got = ev.faults(unit)
            assert len(got) == 1, [e.to_dict() for e in got]
            assert got[0].data["fault"] == want
            assert got[0].data["signature"] in ("simulator", "esc_failure")
            assert tr.states()[unit].faulty
        assert len(ev.faults()) == 2 and len(truth.faults()) == 2

        # a vehicle without the simulator's injection (as a real PX4) refuses, named
        real = run_mavlink_bridge(swarm, sim.endpoint, base_port=free_udp_ports(3),
                                  fault_injection=False)
        try:
            tr2 = create_transport(swarm, base_port=real.options.base_port)
            tr2.connect(timeout_s=15.0)
            try:
                with pytest.raises(CommandRejectedError,
                                   match=r"on a .*a \(MAV_RESULT_UNSUPPORTED\)"):
                    tr2.inject_fault("a", rotors=[1])
                with pytest.raises(CommandRejectedError, match="rotor 7"):
                    tr2.inject_fault("a", rotors=[7])
            finally:
                tr2.close()
        finally:
            real.stop()
        assert len(truth.faults()) == 2  # nothing reached the SITL


def test_vehicle_time_maps_the_transport_clock_onto_the_sitl_clock() -> None:
    tr = MavlinkTransport(["u"], ["udpout:127.0.0.1:9"])
    lk = tr._links["u"]
    assert math.isnan(tr._vehicle_time(lk, 5.0))  # nothing stamped yet: now
    stamped = tr._stamp(lk, 12_000, tr._origin + 2.0)  # SITL t = 12 s heard at t = 2 s
    assert stamped == pytest.approx(2.0)
    assert tr._vehicle_time(lk, 3.5) == pytest.approx(13.5)
    assert np.isfinite(tr._vehicle_time(lk, 0.0))
