"""Faults of Crazyflies that play MARS units: the CRTP emulation's motor log, the swarm file's
mission faults played by the bridge, their detection in the cflib transport (motor
saturation) and faults played by the transport itself (``inject_fault``). Real cflib, the real
bridge and a real SITL process on loopback."""

from __future__ import annotations

import logging
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import pytest
import yaml
from conftest import crtp_sitl, poll_until

from flight.backends.cflib_backend import CflibTransport
from flight.transport import EventKind, TransportEvent, UnitState
from sim_backend import protocol as P
from sim_backend.crtp import firmware as F
from sim_backend.crtp.bridge import crazyflie_swarm, played_faults_of
from sim_backend.crtp.launch import start_crtp_sitl
from transformars.rotor_numbering import CRAZYFLIE_MOTOR_OF_ROTOR
from transformars.swarmfile import load_swarm

# with pytest-xdist, one worker runs this module's tests (the quartet flight is shared)
pytestmark = pytest.mark.xdist_group("cflib_quartet")

DATA = os.path.join(os.path.dirname(__file__), "data")
TRIO = os.path.join(DATA, "cf_trio_udp.yaml")
HEIGHT = 0.4
FAULT_T = 1.5  # mission s
INJECT_T = 2.0  # mission s


def expected_hover(swarm: Any) -> float:
    """Hover command of one rotor, from the unit model: weight over the rotors' full thrust."""
    ut = swarm.unit_type
    return ut.mass * ut.gravity / (ut.n_rotors * ut.max_rotor_thrust)


def write_swarm(tmp: Any, name: str, extra_units: list[dict], faults: list[dict]) -> str:
    with open(TRIO) as fh:
        doc = yaml.safe_load(fh)
    doc["name"] = name
    doc["units"] += extra_units
    doc["mission"] = {"hover": 3.0, "faults": faults}
    path = os.path.join(str(tmp), f"{name}.yaml")
    with open(path, "w") as fh:
        yaml.safe_dump(doc, fh, sort_keys=False)
    return path


@dataclass
class Flight:
    """What one hover flight through the cflib transport showed."""

    swarm: Any
    events: list[TransportEvent] = field(default_factory=list)
    on_ground: dict[str, tuple[float, ...] | None] = field(default_factory=dict)
    hover: dict[str, list[tuple[float, ...]]] = field(default_factory=dict)
    final: dict[str, UnitState] = field(default_factory=dict)
    t_cmd: float = 0.0
    takeoff_t: float | None = None
    played: list[tuple[float, str, tuple[int, ...]]] = field(default_factory=list)
    detection: dict[str, bool] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    log_lines: list[str] = field(default_factory=list)
    firmware_motors: dict[str, int] = field(default_factory=dict)

    def faults(self, unit: str | None = None) -> list[TransportEvent]:
        return [e for e in self.events if e.kind is EventKind.FAULT
                and (unit is None or e.units == (unit,))]


class _Lines(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def hover_flight(swarm: Any, cache: str, *, hover_until: float,
                 inject: Callable[[CflibTransport, float], None] | None = None,
                 env: Any = None) -> Flight:
    """Connect, arm, take off to HEIGHT, hover until mission time ``hover_until`` while
    reading the motor log, then land and close."""
    out = Flight(swarm)
    handler = _Lines()
    logger = logging.getLogger("flight.cflib")
    old_level = logger.level
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    tr = CflibTransport(swarm, cache_dir=cache)
    try:
        tr.connect(timeout_s=25)
        ids = list(swarm.ids)
        out.detection = {u: tr.motor_detection(u) for u in ids}
        out.notes = {u: tr.motor_note(u) for u in ids}
        watched = [u for u in ids if out.detection[u]]
        poll_until(lambda: all(tr.motor_commands(u) is not None for u in watched), 5.0,
                   "the first motor log samples")
        out.on_ground = {u: tr.motor_commands(u) for u in ids}
        tr.arm(ids)
        out.t_cmd = tr.time()
        tr.takeoff(ids, HEIGHT, 1.0)
        if inject is not None:
            inject(tr, out.t_cmd)
        while tr.time() < out.t_cmd + hover_until:
            out.events += tr.poll_events()
            st = tr.states()
            if tr.time() > out.t_cmd + 1.2:  # up and hovering
                for u in watched:
                    if st[u].flying:
                        out.hover.setdefault(u, []).append(tr.motor_commands(u))
            time.sleep(0.05)
        out.events += tr.poll_events()
        out.final = tr.states()
        if env is not None:
            out.takeoff_t = env.bridge.takeoff_t
            out.played = list(env.bridge.played)
            out.firmware_motors = {u: env.bridge.firmware[u].motor_pwm(1) for u in ids}
    finally:
        tr.close()
        logger.removeHandler(handler)
        logger.setLevel(old_level)
    out.events += tr.poll_events()
    out.log_lines = handler.lines
    return out


@pytest.fixture(scope="module")
def toc_cache(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One cflib TOC cache for the module (a firmware without motor log has its own CRC)."""
    return str(tmp_path_factory.mktemp("cflib-toc"))


@pytest.fixture(scope="module")
def quartet_flight(tmp_path_factory: pytest.TempPathFactory, toc_cache: str) -> Flight:
    """Four Crazyflies in a row (in-process bridge): c1 loses rotor 0 at mission 1.5 s (the
    swarm file's mission fault, played by the bridge), c2 stays healthy, c3 gets rotors 1 and 2
    played by the transport at 2.0 s, c4 runs a firmware without the motor log and has a
    whole-unit mission fault at 1.5 s that nothing can see."""
    path = write_swarm(tmp_path_factory.mktemp("swarm"), "cf_quartet",
                       [{"id": "c4", "cell": [3, 0], "uri": "udp://127.0.0.1:19853"}],
                       [{"t": FAULT_T, "unit": "c1", "fault": [0]},
                        {"t": FAULT_T, "unit": "c4", "fault": "unit"}])
    swarm = load_swarm(path)

    def inject(tr: CflibTransport, t_cmd: float) -> None:
        tr.inject_fault("c3", rotors=[2, 1], at_time=t_cmd + INJECT_T)

    with crtp_sitl(swarm, speed=1.0, no_motor_log=("c4",)) as env:
        return hover_flight(env.swarm, toc_cache, hover_until=3.0, inject=inject, env=env)


# ---------------------------------------------------------------- pure parts (no processes)

def test_motor_log_of_the_emulated_firmware() -> None:
    """0 with the motors off, the hover command while they run, full scale for a failed motor
    from its failure time (judged at the time of the state the packet is stamped with)."""
    sent: list[P.Command] = []
    fw = F.CrazyflieFirmware("c1", sent.append, hover_ratio=0.5)
    st = P.State("c1", 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, P.StateFlags.NONE,
                 mode=P.Mode.IDLE)
    fw.on_state(st)
    assert [fw.motor_pwm(m) for m in (1, 2, 3, 4)] == [0, 0, 0, 0]
    fw.on_state(replace(st, mode=P.Mode.TAKEOFF))
    assert [fw.motor_pwm(m) for m in (1, 2, 3, 4)] == [32768] * 4  # round(0.5 * 65535)
    fw.fail_motors([4], at_t=2.0)
    assert fw.motor_pwm(4) == 32768  # the state held is of t = 1.0 s
    fw.on_state(replace(st, t=2.0, pos=(0.0, 0.0, 0.3), flags=P.StateFlags.AIRBORNE,
                        mode=P.Mode.HOVER))
    assert [fw.motor_pwm(m) for m in (1, 2, 3, 4)] == [32768, 32768, 32768, 65535]
    fw.on_state(replace(st, t=3.0, mode=P.Mode.LANDED))
    assert fw.motor_pwm(4) == 0  # motors off
    fw.on_state(replace(st, t=4.0, mode=P.Mode.HOVER))
    fw.locked = True  # emergency stop
    assert fw.motor_pwm(1) == 0
    with pytest.raises(ValueError):
        fw.fail_motors([5], at_t=0.0)


def test_motor_variables_are_uint16_and_a_firmware_without_them_has_its_own_toc_crc() -> None:
    names = {f"{v.group}.{v.name}": v.type_id for v in F.LOG_TOC}
    assert all(names[n] == 2 for n in F.MOTOR_LOG_NAMES)  # LOG_UINT16 (motors.c)
    assert not {f"{v.group}.{v.name}" for v in F.LOG_TOC_NO_MOTORS} & set(F.MOTOR_LOG_NAMES)
    entries = [(v.group, v.name, v.type_id) for v in F.LOG_TOC_NO_MOTORS]
    assert F.toc_crc(entries) == F.LOG_TOC_NO_MOTORS_CRC != F.LOG_TOC_CRC
    old = F.CrazyflieFirmware("c1", lambda c: None, motor_log=False)
    info = old.handle(bytes([F.header(F.PORT_LOG, 0), 3]))[0]
    _, count, crc = struct.unpack_from("<BHI", info, 1)
    assert (count, crc) == (len(F.LOG_TOC_NO_MOTORS), F.LOG_TOC_NO_MOTORS_CRC)


def test_the_sitl_behind_crtp_gets_no_mission_faults_and_the_bridge_plays_them(
        tmp_path: Any) -> None:
    path = write_swarm(tmp_path, "cf_faults", [],
                       [{"t": 2.0, "unit": "c2", "fault": [0, 3]},
                        {"t": 1.0, "unit": "c1", "fault": "unit"}])
    swarm = load_swarm(path)
    served = crazyflie_swarm(swarm)
    assert served.mission is not None and not served.mission.get("faults")
    assert served.mission["hover"] == swarm.mission["hover"]
    assert all(u.fault == "none" for u in served.units)
    played = played_faults_of(swarm)
    assert [(f.t, f.unit) for f in played] == [(1.0, "c1"), (2.0, "c2")]
    assert played[0].motors() == (1, 2, 3, 4)
    # rotor k is motor 4 - k
    assert played[1].motors() == tuple(sorted(CRAZYFLIE_MOTOR_OF_ROTOR[k] for k in (0, 3)))
    assert played_faults_of(served) == ()


# ---------------------------------------------------------------- one flight, several checks

@pytest.mark.integration
def test_a_played_rotor_fault_is_detected_once_from_the_motor_log(quartet_flight: Flight
                                                                  ) -> None:
    fl = quartet_flight
    (ev,) = fl.faults("c1")
    assert ev.data["signature"] == "motor_saturation"
    assert ev.data["fault"] == [0]
    # onset: within 0.3 s after the SITL time from which the bridge played it
    (at,) = [a for a, u, _ in fl.played if u == "c1"]
    assert fl.takeoff_t is not None and at == pytest.approx(fl.takeoff_t + FAULT_T)
    assert at <= ev.t <= at + 0.3, (at, ev.t)
    assert float(ev.data["confirmed_t"]) - ev.t >= 0.25 - 1e-6  # the detection hold
    assert fl.final["c1"].faulty
    # the Crazyflie flies on: only its motor log shows the fault
    assert fl.final["c1"].flying and abs(float(fl.final["c1"].position[2]) - HEIGHT) < 0.05
    hover = expected_hover(fl.swarm)
    last = fl.hover["c1"][-1]
    assert last[0] == pytest.approx(1.0)
    assert last[1:] == pytest.approx([hover] * 3, abs=1.0 / 65535)


@pytest.mark.integration
def test_healthy_units_read_the_hover_command_and_nothing_on_the_ground(
        quartet_flight: Flight) -> None:
    fl = quartet_flight
    hover = expected_hover(fl.swarm)
    assert 0.5 < hover < 0.6  # cf21: about 0.56
    assert fl.on_ground["c2"] == (0.0, 0.0, 0.0, 0.0)
    assert len(fl.hover["c2"]) >= 10
    for cmds in fl.hover["c2"]:
        assert cmds == pytest.approx([hover] * 4, abs=1.0 / 65535)
    assert not fl.faults("c2") and not fl.final["c2"].faulty


@pytest.mark.integration
def test_inject_fault_plays_the_fault_at_its_time(quartet_flight: Flight) -> None:
    fl = quartet_flight
    (ev,) = fl.faults("c3")
    assert ev.data["signature"] == "played"
    assert ev.data["fault"] == [1, 2]
    assert ev.t == pytest.approx(fl.t_cmd + INJECT_T)
    assert "played by the flight side" in ev.detail
    assert fl.final["c3"].faulty
    # the vehicle was not touched: its motors read the hover command
    hover = expected_hover(fl.swarm)
    assert fl.hover["c3"][-1] == pytest.approx([hover] * 4, abs=1.0 / 65535)


@pytest.mark.integration
def test_a_firmware_without_motor_log_only_disables_the_signature(quartet_flight: Flight
                                                                  ) -> None:
    fl = quartet_flight
    assert fl.detection == {"c1": True, "c2": True, "c3": True, "c4": False}
    assert "motor.m1" in fl.notes["c4"] and "signature is off" in fl.notes["c4"]
    assert any(line.startswith("c4: no motor.m1") for line in fl.log_lines)
    assert fl.on_ground["c4"] is None
    # its whole-unit mission fault was played but cannot be seen; the unit flew on
    assert any(u == "c4" for _, u, _ in fl.played)
    assert not fl.faults("c4") and not fl.final["c4"].faulty and fl.final["c4"].flying
    kinds = {e.kind for e in fl.events}
    assert EventKind.CRASH not in kinds and EventKind.LINK_LOST not in kinds
    assert len(fl.faults()) == 2  # c1 detected, c3 played: nothing else


# ---------------------------------------------------------------- child processes

@pytest.mark.integration
def test_start_crtp_sitl_plays_a_whole_unit_fault_seen_as_unit(tmp_path: Any,
                                                               toc_cache: str) -> None:
    path = write_swarm(tmp_path, "cf_trio_unit", [],
                       [{"t": FAULT_T, "unit": "c2", "fault": "unit"}])
    swarm = load_swarm(path)
    sim = start_crtp_sitl(swarm)
    try:
        assert "udp://127.0.0.1:" in sim.description
        assert [u.uri for u in sim.swarm.units] == [
            f"udp://127.0.0.1:{sim.base_port + k}" for k in range(3)]
        fl = hover_flight(sim.swarm, toc_cache, hover_until=2.5)
    finally:
        sim.stop()
    sim.stop()  # idempotent
    assert not sim.sitl.alive() and not sim.bridge.alive()
    (ev,) = fl.faults()
    assert ev.units == ("c2",)
    assert ev.data["signature"] == "motor_saturation" and ev.data["fault"] == "unit"
    # mission time 0 is the bridge's first take-off command, a link's latency after ours
    assert fl.t_cmd + FAULT_T - 0.05 <= ev.t <= fl.t_cmd + FAULT_T + 0.3
    assert fl.final["c2"].faulty and fl.final["c2"].flying  # the SITL did not fail it
    assert not fl.final["c1"].faulty and not fl.final["c3"].faulty
