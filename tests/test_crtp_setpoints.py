"""The emulated Crazyflie's streaming setpoints and supervisor arming, packets in and SITL
commands out (no sockets): the generic commander's packet types, the priorities of
``commander.c`` against the high-level commander, the commander watchdog, and the automatic
arming of a Crazyflie 2.1 with default settings."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from sim_backend import protocol as P
from sim_backend.crtp import firmware as F
from sim_backend.crtp import setpoints as SP
from transformars.vehicle_links.crtp import SupervisorInfo

GEN = 0x7  # generic commander port


def pk(port: int, ch: int, data: bytes) -> bytes:
    return bytes([F.header(port, ch)]) + data


def make_fw(**kw: object) -> tuple[F.CrazyflieFirmware, list[P.Command]]:
    sent: list[P.Command] = []
    fw = F.CrazyflieFirmware("u1", sent.append, **kw)
    fw.on_state(P.State("u1", 1.0, (0.1, 0.2, 0.0), (0.0, 0.0, 0.0), 0))
    return fw, sent


def fly_state(fw: F.CrazyflieFirmware, t: float, pos: tuple[float, float, float]) -> None:
    fw.on_state(P.State("u1", t, pos, (0.0, 0.0, 0.0), 0, flags=int(P.StateFlags.AIRBORNE),
                        mode=int(P.Mode.STREAM)))


def setpoints(sent: list[P.Command]) -> list[P.Setpoint]:
    return [c for c in sent if isinstance(c, P.Setpoint)]


def test_a_default_crazyflie_2_1_arms_by_itself_and_takes_off_without_a_request() -> None:
    fw, sent = make_fw()
    assert sent == [P.Arm(True)]  # pre-flight checks passed: the supervisor arms
    bits = SupervisorInfo(fw.supervisor_bits())
    assert SupervisorInfo.IS_AUTO_ARMED in bits and SupervisorInfo.CAN_FLY in bits
    takeoff = struct.pack("<BBff?f", 7, 0, 0.5, 0.0, True, 2.0)
    (reply,) = fw.handle(pk(F.PORT_HL, 0, takeoff))
    assert reply[4] == 0 and sent[-1] == P.Takeoff(0.5, 2.0)
    # a disarm request is granted, and the supervisor arms again on its next run
    fw.handle(pk(F.PORT_SUPERVISOR, 1, b"\x01\x00"))
    assert sent[-1] == P.Arm(False)
    fw.tick(1.01)
    assert sent[-1] == P.Arm(True) and fw.arming
    # a firmware that requires arming does not
    fw2, sent2 = make_fw(arming="required")
    assert sent2 == [] and SupervisorInfo.IS_AUTO_ARMED not in SupervisorInfo(
        fw2.supervisor_bits())


def test_position_setpoints_preempt_the_high_level_commander_until_notified() -> None:
    fw, sent = make_fw()
    sent.clear()
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.POSITION, 0.5, -0.2, 0.8, 90.0)), t=1.0)
    (sp,) = setpoints(sent)
    assert sp.pos == pytest.approx((0.5, -0.2, 0.8)) and sp.yaw == pytest.approx(math.pi / 2)
    assert fw.priority == F.PRIORITY_CRTP
    # a go-to now is answered but does nothing (its setpoints rank below the streamed ones)
    goto = struct.pack("<BBBBfffff", 12, 0, 0, 0, 0.0, 0.0, 1.0, 0.0, 2.0)
    sent.clear()
    (reply,) = fw.handle(pk(F.PORT_HL, 0, goto))
    assert reply[4] == 0 and sent == []
    # notifySetpointsStop hands the setpoints back: a land flies
    fw.handle(pk(GEN, 1, struct.pack("<BI", SP.META_NOTIFY_SETPOINTS_STOP, 100)))
    land = struct.pack("<BBff?f", 8, 0, 0.0, 0.0, True, 2.0)
    (reply,) = fw.handle(pk(F.PORT_HL, 0, land))
    assert reply[4] == 0 and sent == [P.Land(2.0, 0.0)]
    assert fw.stream is None


def test_velocity_world_reference_advances_with_the_sitl_clock() -> None:
    fw, sent = make_fw()
    sent.clear()
    fly_state(fw, 1.0, (0.1, 0.2, 1.0))
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.VELOCITY_WORLD, 0.3, 0.0, -0.1, 0.0)), t=1.0)
    first = setpoints(sent)[0]
    assert first.pos == pytest.approx((0.1, 0.2, 1.0)) and first.vel == pytest.approx(
        (0.3, 0.0, -0.1))
    for k in range(1, 21):  # 0.2 s in 10 ms ticks (within the watchdog's 0.5 s)
        fw.tick(1.0 + 0.01 * k)
    last = setpoints(sent)[-1]
    # the reference moved by v * 0.2 s (float32 on the wire: 1e-6 m)
    assert last.pos == pytest.approx((0.1 + 0.06, 0.2, 1.0 - 0.02), abs=1e-5)


def test_hover_setpoint_turns_body_velocity_with_the_yaw() -> None:
    fw, sent = make_fw()
    fly_state(fw, 1.0, (0.0, 0.0, 0.5))
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.POSITION, 0.0, 0.0, 0.5, 90.0)), t=1.0)
    sent.clear()
    # body-frame forward 0.2 m/s at yaw 90 degrees is world +y; z held absolute at 0.7 m
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.HOVER, 0.2, 0.0, 0.0, 0.7)), t=1.0)
    for k in range(1, 11):
        fw.tick(1.0 + 0.01 * k)
    last = setpoints(sent)[-1]
    assert last.vel == pytest.approx((0.0, 0.2, 0.0), abs=1e-6)
    assert last.pos == pytest.approx((0.0, 0.02, 0.7), abs=1e-5)


def test_full_state_packet_as_cflib_packs_it() -> None:
    from cflib.utils.encoding import compress_quaternion

    yaw = 0.7
    quat = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]  # x, y, z, w
    data = struct.pack("<BhhhhhhhhhIhhh", SP.FULL_STATE, 512, -250, 1000, 100, 0, -30,
                       0, 2000, 0, compress_quaternion(quat), 0, 0, 0)
    sp = SP.decode(data)
    assert sp is not None and sp.kind == SP.FULL_STATE
    assert sp.pos == pytest.approx([0.512, -0.25, 1.0]) and sp.vel == pytest.approx(
        [0.1, 0.0, -0.03]) and sp.acc == pytest.approx([0.0, 2.0, 0.0])
    # 9 bits on [0, 1/sqrt 2] per component: 1.4e-3 each, a few mrad of yaw
    assert sp.yaw == pytest.approx(yaw, abs=5e-3)
    # every largest-component index round-trips
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = SP.decompress_quaternion(compress_quaternion(list(q)))
        assert abs(float(np.dot(back, q))) == pytest.approx(1.0, abs=1e-4)


def test_the_commander_watchdog_levels_out_then_stops_the_motors() -> None:
    fw, sent = make_fw()
    fly_state(fw, 1.0, (0.0, 0.0, 1.0))
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.VELOCITY_WORLD, 0.5, 0.0, 0.0, 0.0)), t=1.0)
    fly_state(fw, 1.55, (0.27, 0.0, 1.0))
    sent.clear()
    fw.tick(1.55)  # 0.55 s without a setpoint: level out (held where it is)
    (hold,) = setpoints(sent)
    assert hold.pos == pytest.approx((0.27, 0.0, 1.0)) and hold.vel == (0.0, 0.0, 0.0)
    assert fw.level_out and not fw.locked
    fw.tick(3.05)  # 2.05 s: motors off, locked
    assert isinstance(sent[-1], P.EmergencyStop) and fw.locked


def test_the_stop_setpoint_cuts_the_motors() -> None:
    fw, sent = make_fw()
    fly_state(fw, 1.0, (0.0, 0.0, 0.02))
    fw.handle(pk(GEN, 0, struct.pack("<Bffff", SP.POSITION, 0.0, 0.0, 0.02, 0.0)), t=1.0)
    fw.handle(pk(GEN, 0, bytes([SP.STOP])), t=1.1)
    assert isinstance(sent[-1], P.EmergencyStop) and fw.stream is None
